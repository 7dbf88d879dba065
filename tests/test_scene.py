"""Scenes: layout, loading the packaged files, and clear errors for bad input."""

import logging

import numpy as np
import pytest
import warp as wp

from silkflame_warp import Cloth, Collider, FlameParams, ParamError, Scene, Simulator, builtin_scenes, resolve_device


def test_packaged_scenes_load():
    assert {"torch", "grid144", "variety"} <= set(builtin_scenes())
    torch = Scene.load("torch")
    assert torch.n_flames == 1 and torch.cloth == Cloth() and torch.frame_dt == 0.01 and torch.substeps == 1
    p = torch.params.resolve(1, torch.cloth)
    assert (p["stiffness"], p["damping"], p["mass"], p["wind_on"], p["wind_off"]) == (100, 0.1, 10, 1, 5)
    np.testing.assert_array_equal(p["wind"], [[0, 0, -10]])
    assert Scene.load("grid144").n_flames == 144


def test_random_per_flame_values_are_seeded_and_in_range():
    a, b = Scene.load("variety"), Scene.load("variety")
    for name in ("stiffness", "buoyancy", "phase", "wind"):
        np.testing.assert_array_equal(getattr(a.params, name), getattr(b.params, name))
    assert a.params.stiffness.shape == (16,) and a.params.wind.shape == (16, 3)
    assert 70 <= a.params.stiffness.min() and a.params.stiffness.max() <= 140
    assert np.ptp(a.params.stiffness) > 20  # they really vary
    assert (a.params.wind[:, 2] <= -6).all() and (a.params.wind[:, 2] >= -12).all()
    assert not np.allclose(a.params.stiffness, a.params.buoyancy)  # each field its own stream


def test_grid_layout_is_square_and_centred():
    s = Scene.grid(144, separation=12.0)
    xs, zs = np.unique(s.offsets[:, 0]), np.unique(s.offsets[:, 2])
    assert len(xs) == len(zs) == 12 and np.allclose(np.diff(xs), 12.0) and np.allclose(np.diff(zs), 12.0)
    np.testing.assert_allclose(s.offsets.mean(axis=0), 0.0, atol=1e-9)
    assert (s.offsets[:, 1] == 0).all()
    five = Scene.grid(5)
    assert len(np.unique(five.offsets[:, 0])) == 3 and len(np.unique(five.offsets[:, 2])) == 2
    assert np.diff(np.unique(five.offsets[:, 0]))[0] == pytest.approx(12.0)  # default: cloth width + 3


def write(tmp_path, text):
    path = tmp_path / "bad.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    "text,message",
    [
        ("frames = 10\nstifness = 3\n", r"unknown key 'stifness'"),
        ("[params]\nstifness = 3\n", r"unknown key 'params\.stifness'; allowed: .*buoyancy"),
        ("[cloth]\nwidth = 1\n", r"cloth\.width = 1: must be an integer >= 2"),
        ("[cloth]\ncolour = 1\n", r"unknown key 'cloth\.colour'"),
        ("[layout]\nflames = 3\n[params]\nmass = [1.0, -2.0, 3.0]\n", r"params\.mass = -2\.0 for flame 1: must be > 0"),
        ("[layout]\nflames = 3\n[params]\nmass = [1.0, 2.0]\n", r"params\.mass has shape \(2,\)"),
        ("[params]\nwind = [1.0, 2.0]\n", r"params\.wind has shape"),
        ("[params]\nbuoyancy = 'up'\n", r"params\.buoyancy = 'up'"),
        ("[params]\nphase = { min = 3.0, max = 1.0 }\n", r"params\.phase: range .*min <= max"),
        ("[params]\nphase = { min = 3.0 }\n", r"params\.phase: a random range needs both"),
        ("[params]\nwind_on = 0.0\nwind_off = 0.0\n", r"wind_on \+ wind_off = 0"),
        ("frame_dt = -0.01\n", r"frame_dt = -0\.01: must be"),
        ("substeps = 0\n", r"substeps = 0: must be an integer >= 1"),
        ("frames = 2.5\n", r"frames = 2\.5"),
        ("[layout]\nflames = 0\n", r"layout\.flames = 0"),
        ("[layout]\nflames = 2\noffsets = [[0, 0, 0]]\n", r"layout\.flames = 2 but layout\.offsets lists 1"),
        ("[layout]\noffsets = [[0, 0]]\n", r"layout\.offsets has shape"),
        ("[layout]\nseparation = 5\noffsets = [[0, 0, 0]]\n", r"either offsets or separation"),
        ("[params]\nstiffness = 1e7\n", r"unstable for flame 0 .*substeps >="),
        ("frames = \n", r"not valid TOML"),
    ],
)
def test_scene_file_errors_name_the_field(tmp_path, text, message):
    with pytest.raises(ParamError, match=message) as err:
        Scene.load(write(tmp_path, text))
    assert str(err.value).startswith("bad.toml: ")
    assert "\n" not in str(err.value)


def test_offsets_layout_and_missing_scene(tmp_path):
    s = Scene.load(write(tmp_path, "[layout]\noffsets = [[0, 0, 0], [3, 1, 2]]\n"))
    np.testing.assert_array_equal(s.offsets, [[0, 0, 0], [3, 1, 2]])
    with pytest.raises(ParamError, match=r"scene 'no_such_scene' not found: .*torch"):
        Scene.load("no_such_scene")


@pytest.mark.parametrize(
    "params,message",
    [
        (FlameParams(stiffness=0.0), r"stiffness = 0\.0 for flame 0: must be > 0"),
        (FlameParams(damping=-1.0), r"damping = -1\.0 for flame 0: must be >= 0"),
        (FlameParams(mass=float("nan")), r"mass = nan for flame 0"),
        (FlameParams(rest_length=[1.0, 0.0]), r"rest_length = 0\.0 for flame 1"),
        (FlameParams(wind=[[0, 0, 1], [0, float("inf"), 0]]),
         r"wind = \[0\.0, inf, 0\.0\] for flame 1: must be a finite number"),
        (FlameParams(phase=[0.0, 1.0, 2.0]), r"phase has shape \(3,\)"),
    ],
)
def test_param_errors_name_field_flame_and_range(params, message):
    with pytest.raises(ParamError, match=message):
        Scene.grid(2, params)


def test_set_params_rejects_unknown_and_bad_values():
    sim = Simulator(Scene.grid(2), device="cpu")
    with pytest.raises(ParamError, match="unknown parameter 'stifness'"):
        sim.set_params(stifness=1.0)
    with pytest.raises(ParamError, match="mass = -1.0 for flame 0"):
        sim.set_params(mass=[-1.0, 2.0])
    np.testing.assert_array_equal(sim.params.mass, [10.0, 10.0])


def test_devices(caplog):
    assert resolve_device("cpu").alias == "cpu"
    with pytest.raises(ParamError, match=r"device 'cuda:7' is not available; available devices: .*cpu"):
        resolve_device("cuda:7")
    for name in ("tpu", "gpu", "cuda0", "CPU"):
        unknown = rf"device '{name}' is unknown: use cpu, cuda or cuda:N \(devices here: .*cpu"
        with pytest.raises(ParamError, match=unknown):
            resolve_device(name)
    with caplog.at_level(logging.INFO, logger="silkflame_warp"):
        auto = resolve_device(None)
    if wp.is_cuda_available():
        assert auto.is_cuda
    else:
        assert auto.alias == "cpu"
        assert [r.getMessage() for r in caplog.records] == ["no CUDA device available; running on the CPU"]


def test_scene_file_reference_lists_exactly_the_keys_the_loader_accepts():
    """The generated reference (docs and `silkflame scenes --keys`) against the validator's key lists."""
    import dataclasses

    from silkflame_warp.core import scene as scene_module
    from silkflame_warp.core.params import Cloth, FlameParams
    from silkflame_warp.core.scene_keys import SECTIONS, scene_file_keys, scene_file_markdown

    keys = scene_file_keys()
    documented = {section: tuple(k.name for k in keys if k.section == section) for section in SECTIONS}
    assert documented[""] == scene_module._TOP_KEYS  # in the validator's order, which is the files' order
    assert documented["layout"] == scene_module._LAYOUT_KEYS
    assert documented["look"] == scene_module._LOOK_KEYS
    assert documented["colliders"] == scene_module._COLLIDER_KEYS
    assert documented["cloth"] == tuple(f.name for f in dataclasses.fields(Cloth))
    assert documented["params"] == tuple(FlameParams.field_names())
    assert all(len(k.doc) > 10 for k in keys), [k for k in keys if len(k.doc) <= 10]
    page = scene_file_markdown()
    assert all(f"| `{k.name}` |" in page for k in keys if not (k.section == "" and k.name in SECTIONS))


def test_scene_file_reference_defaults_are_the_loaders_defaults(tmp_path):
    from silkflame_warp.core.scene_keys import scene_file_keys

    empty = tmp_path / "empty.toml"
    empty.write_text("")
    scene = Scene.load(empty)
    defaults = {(k.section, k.name): k.default for k in scene_file_keys()}
    for name in ("frames", "frame_dt", "substeps", "seed"):
        assert defaults[("", name)] == repr(getattr(scene, name))
    assert defaults[("", "heat")] == "false" and scene.heat is False
    assert float(defaults[("look", "light_intensity")]) == scene.light_intensity
    assert scene.n_flames == int(defaults[("layout", "flames")])
    for name in ("width", "height"):
        assert int(defaults[("cloth", name)]) == getattr(scene.cloth, name)
    assert float(defaults[("params", "stiffness")]) == float(scene.params.stiffness)

def test_parameters_are_validated_once_on_the_way_in(monkeypatch):
    import silkflame_warp.core.scene as scene_module
    from silkflame_warp.core.params import FlameParams as Params

    calls = {"resolve": 0, "stability": 0}
    resolve, stability = Params.resolve, scene_module.check_stability

    def counting_resolve(self, *args):
        calls["resolve"] += 1
        return resolve(self, *args)

    def counting_stability(*args):
        calls["stability"] += 1
        return stability(*args)

    monkeypatch.setattr(Params, "resolve", counting_resolve)
    monkeypatch.setattr(scene_module, "check_stability", counting_stability)
    sim = Simulator(Scene.load("variety"), device="cpu")
    assert calls == {"resolve": 1, "stability": 1}
    sim.set_params(stiffness=90.0)  # a change is validated, as it comes in
    assert calls == {"resolve": 2, "stability": 2}
    scene = Scene.grid(2)
    scene.params = FlameParams(mass=-1.0)  # a replaced field is validated before it is used
    with pytest.raises(ParamError, match="mass = -1.0 for flame 0"):
        Simulator(scene, device="cpu")


def test_messages_read_as_sentences(tmp_path):
    """A missing collider point, a count of one, and a folder given as a scene are said plainly."""
    with pytest.raises(ParamError, match=r"^center is missing: must be three finite numbers") as err:
        Collider(type="sphere")
    assert "None" not in str(err.value)
    (tmp_path / "one.toml").write_text("[layout]\nflames = 2\noffsets = [[0, 0, 0]]\n")
    with pytest.raises(ParamError, match=r"layout\.offsets lists 1 flame$"):
        Scene.load(tmp_path / "one.toml")
    (tmp_path / "shot.toml").mkdir()
    with pytest.raises(ParamError, match=r"is a folder, not a file: give a \.toml file"):
        Scene.load(tmp_path / "shot.toml")


def test_scene_key_reference_names_each_section_once_and_the_cloth_limit():
    """``silkflame scenes --keys``: one heading per section, and the largest cloth as a number."""
    from silkflame_warp.core.params import MAX_CLOTH_POINTS
    from silkflame_warp.core.scene_keys import scene_file_markdown, scene_file_text

    text = scene_file_text()
    assert text.count("[[colliders]]") == 1
    assert f"{MAX_CLOTH_POINTS:,}" in text and f"{MAX_CLOTH_POINTS:,}" in scene_file_markdown()


def test_a_scene_of_scalar_parameters_holds_no_per_flame_values_until_a_simulator_has_checked_memory(monkeypatch):
    """Validating one value per field costs next to nothing per flame, so a simulator too large for
    memory is refused before the 20 per-flame parameter arrays (160 bytes a flame) are made."""
    import tracemalloc

    import silkflame_warp.core.memory as memory

    monkeypatch.setattr(memory, "available_bytes", lambda device=None: 2**30)  # the scene fits, a simulator not
    n = 10**6
    tracemalloc.start()
    try:
        scene = Scene.grid(n, FlameParams(stiffness=120.0, wind=(1.0, 0.0, -8.0)))
        with pytest.raises(ParamError, match=r"^simulating 1,000,000 flames of 100 points needs about 6\.8 GiB "
                                             r"of host memory, but only 1\.0 GiB is free"):
            Simulator(scene, device="cpu")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 100 * n  # the offsets (24 bytes a flame, and their copy) and textures (4)
    values = scene.validated_params()  # made when asked for: as FlameParams.resolve makes them
    for name, expected in scene.params.resolve(n, scene.cloth).items():
        assert values[name].dtype == np.float64 and values[name].flags.c_contiguous
        np.testing.assert_array_equal(values[name], expected, strict=True)
    assert values["wind"].shape == (n, 3) and (values["stiffness"] == 120.0).all()


def test_random_textures_are_the_seeds_draws():
    """Each flame's texture is the seed's draw in 0..7, as an int32 array (drawn as int32, the same
    numbers as int64 draws)."""
    for seed, n in ((0, 1), (3, 144), (12345, 1001)):
        textures = Scene.grid(n, seed=seed).textures
        assert textures.dtype == np.int32
        np.testing.assert_array_equal(textures, np.random.default_rng(seed).integers(0, 8, size=n))


def _tip_from_base(sim: Simulator, width: int) -> np.ndarray:
    """Each flame's top row centre from its base row centre, world metres, ``(n_flames, 3)``."""
    x = sim.positions().astype(np.float64)
    return x[:, -width:].mean(axis=1) - x[:, :width].mean(axis=1)


def test_ring_scene_faces_every_flame_outward_with_its_wind_on_its_face():
    scene = Scene.load("ring")
    w, h = scene.cloth.width, scene.cloth.height
    outward = scene.offsets / np.linalg.norm(scene.offsets, axis=1, keepdims=True)
    assert scene.n_flames == 12 and np.allclose(np.linalg.norm(scene.offsets, axis=1), 18.0)
    assert np.allclose(outward[:, 1], 0.0) and len(np.unique(np.round(np.arctan2(*outward[:, [0, 2]].T), 6))) == 12
    grid = Simulator(scene, device="cpu").positions().reshape(12, h, w, 3).astype(np.float64)
    across, up = grid[:, 0, -1] - grid[:, 0, 0], grid[:, -1, 0] - grid[:, 0, 0]  # the cloth's local +X and +Y
    face = np.cross(across, up)
    np.testing.assert_allclose(face / np.linalg.norm(face, axis=1, keepdims=True), outward, atol=1e-6)
    np.testing.assert_allclose(scene.params.wind, -10.0 * outward, atol=1e-4)  # toward the centre, as the torch's


def test_gusts_scene_leans_the_row_with_the_keyed_wind_and_stands_it_up_again():
    scene = Scene.load("gusts")
    wind = scene.params.wind
    assert (scene.params.wind_on, scene.params.wind_off) == (1.0, 0.0)  # the schedule is always on
    assert wind.interp == "smooth" and not wind(0.0).any() and not wind(scene.frames * scene.frame_dt).any()
    sim = Simulator(scene, device="cpu")
    lean = {}
    for t in (0.5, 5.5, 10.0):
        sim.step(round(t / scene.frame_dt) - sim.frame)
        tip = _tip_from_base(sim, scene.cloth.width)
        lean[t] = np.degrees(np.arctan2(tip[:, 0], tip[:, 1]))  # toward +X, the gust's main direction
    assert np.abs(lean[0.5]).max() < 1.0
    assert lean[5.5].min() > 35.0  # every flame blown over, downwind
    assert np.abs(lean[10.0]).max() < 10.0  # and upright again once it has passed


def test_carried_scene_trails_its_silk_behind_the_moving_base():
    scene = Scene.load("carried")
    path = scene.motion.path
    assert scene.directed and scene.params.drag > 0.0 and path.interp == "smooth"
    end = path.times[-1]
    assert not path(0.0).any() and not path(end).any() and not path.slopes()[[0, -1]].any()  # from rest to rest
    sim = Simulator(scene, device="cpu")
    velocity, trail = [], []
    while sim.time < end:
        sim.step(10)
        translation, _ = sim.base_poses()
        np.testing.assert_allclose(translation[0], scene.offsets[0] + path(sim.time), atol=1e-9)
        velocity.append((path(sim.time + 1e-3) - path(sim.time - 1e-3)) / 2e-3)
        trail.append(_tip_from_base(sim, scene.cloth.width)[0])
    velocity, trail = np.array(velocity), np.array(trail)
    assert np.ptp(velocity[:, 0]) > 10.0  # swung both ways, fast (over 5 m/s each way)
    assert np.corrcoef(velocity[:, 0], trail[:, 0])[0, 1] < -0.5  # the tip lags behind the way the base goes
    assert np.isfinite(trail).all() and trail[:, 1].min() > 0.0  # and the flame never folds under its base
