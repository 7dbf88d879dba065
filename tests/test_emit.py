"""Flames placed from a USD layout stage (``[emit]``): where they stand, how they follow the stage's animation,
the scatter over a mesh, the parameter overrides, the errors, and the command line end to end."""

import hashlib
import re
from pathlib import Path

import numpy as np
import pytest

pxr = pytest.importorskip("pxr")
from pxr import Gf, Sdf, Usd, UsdGeom, Vt  # noqa: E402

import silkflame_warp as sf  # noqa: E402
from silkflame_warp.core.emit import Emit  # noqa: E402
from silkflame_warp.core.transforms import euler_xyz, quat_euler_xyz, quat_matrix, quat_rotate, slerp  # noqa: E402
from silkflame_warp.io.layout import read_layout  # noqa: E402

END = 48  # time codes: 2 s at 24 per second
Y = np.array([0.0, 1.0, 0.0])


def _author(path: Path) -> None:
    """The test's shot: a torch carried on an animated Xform under an animated parent, two static braziers, a
    rippling log (time-sampled points), a spinning arm, and prims that cannot carry flames."""
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetTimeCodesPerSecond(24)
    stage.SetStartTimeCode(0)
    stage.SetEndTimeCode(END)
    UsdGeom.Xform.Define(stage, "/World")
    carrier = UsdGeom.Xform.Define(stage, "/World/Carrier")  # walks; turned 20 degrees about Z
    walk = carrier.AddTranslateOp()
    for c in range(0, END + 1, 12):
        walk.Set(Gf.Vec3d(0.25 * c, 0.1 * (c % 24 == 0), -0.1 * c), c)
    carrier.AddRotateZOp().Set(20.0)
    torch = UsdGeom.Xform.Define(stage, "/World/Carrier/Torch")  # carried along a path, turning about its Y
    lift, turn = torch.AddTranslateOp(), torch.AddRotateYOp()
    for c in range(0, END + 1, 6):
        lift.Set(Gf.Vec3d(1.0, 1.5 + 0.5 * np.sin(c / 8.0), 0.0), c)
        turn.Set(15.0 * c, c)
    for name, x, tilt in (("A", -4.0, 0.0), ("B", 4.0, 30.0)):
        brazier = UsdGeom.Xform.Define(stage, f"/World/Braziers/{name}")
        brazier.AddTranslateOp().Set(Gf.Vec3d(x, 0.5, 2.0))
        brazier.AddRotateXYZOp().Set(Gf.Vec3f(tilt, 45.0, 0.0))
        brazier.GetPrim().CreateAttribute("silkflame:emit", Sdf.ValueTypeNames.Bool).Set(True)
    braziers = [stage.GetPrimAtPath(f"/World/Braziers/{n}") for n in "AB"]
    braziers[0].CreateAttribute("silkflame:params:buoyancy", Sdf.ValueTypeNames.Double).Set(9.0)
    wind = braziers[1].CreateAttribute("silkflame:params:wind", Sdf.ValueTypeNames.Float3)
    wind.Set(Gf.Vec3f(0.0, 0.0, -2.0), 0)
    wind.Set(Gf.Vec3f(3.0, 0.0, -2.0), 24)
    _log(stage)
    spinner = UsdGeom.Xform.Define(stage, "/World/Spinner")  # two turns in 2 s, keyed at its ends only
    spin = spinner.AddRotateYOp()
    spin.Set(0.0, 0)
    spin.Set(720.0, END)
    arm = UsdGeom.Xform.Define(stage, "/World/Spinner/Arm")
    arm.AddTranslateOp().Set(Gf.Vec3d(2.0, 0.0, 0.0))
    arm.AddRotateXOp().Set(30.0)
    UsdGeom.Scope.Define(stage, "/World/Looks")
    empty = UsdGeom.Mesh.Define(stage, "/World/Empty")
    empty.CreatePointsAttr([Gf.Vec3f(0, 0, 0), Gf.Vec3f(1, 0, 0)])
    stage.GetRootLayer().Save()


def _log(stage) -> None:
    """A strip of 16 triangles whose points ripple, sampled at every time code, under a translated Xform."""
    UsdGeom.Xform.Define(stage, "/World/Log").AddTranslateOp().Set(Gf.Vec3d(0.0, 0.3, 4.0))
    mesh = UsdGeom.Mesh.Define(stage, "/World/Log/mesh")
    xs, zs = np.meshgrid(np.linspace(-2.0, 2.0, 5), np.linspace(-0.5, 0.5, 3))
    rest = np.stack([xs.ravel(), np.zeros(xs.size), zs.ravel()], -1)
    triangles = [t for r in range(2) for c in range(4)
                 for t in ([5 * r + c, 5 * r + c + 5, 5 * r + c + 1], [5 * r + c + 1, 5 * r + c + 5, 5 * r + c + 6])]
    mesh.CreateFaceVertexCountsAttr([3] * len(triangles))
    mesh.CreateFaceVertexIndicesAttr([i for t in triangles for i in t])
    points = mesh.CreatePointsAttr()
    for c in range(END + 1):
        p = rest.copy()
        p[:, 1] = 0.4 * np.sin(2.0 * p[:, 0] - c / 3.0) + 0.1 * p[:, 2] * np.cos(c / 5.0)
        points.Set(Vt.Vec3fArray.FromNumpy(p.astype(np.float32)), c)


@pytest.fixture(scope="module")
def shot(tmp_path_factory) -> Path:
    """The authored shot's file."""
    path = tmp_path_factory.mktemp("layout") / "shot.usda"
    _author(path)
    return path


def _scene_file(folder: Path, emit: str, extra: str = "") -> Path:
    """A scene file of small flames in ``folder`` whose ``[emit]`` table holds ``emit`` (TOML lines)."""
    path = folder / "scene.toml"
    path.write_text(f"seed = 3\n{extra}\n[cloth]\nwidth = 3\nheight = 3\n\n[emit]\n{emit}\n")
    return path


def _world(stage, path: str, code: float) -> np.ndarray:
    return np.array(UsdGeom.Xformable(stage.GetPrimAtPath(path)).ComputeLocalToWorldTransform(Usd.TimeCode(code)))


def _frames(scene: sf.Scene):
    """A simulator of ``scene`` at each of its frames in turn, with the stage's time code of that frame."""
    sim = sf.Simulator(scene, device="cpu")
    for frame in range(scene.frames + 1):
        yield sim, float(scene.shot.time_code(sim.time))
        if frame < scene.frames:
            sim.step()


def test_flames_sit_and_move_where_the_prims_are_at_every_frame(shot):
    """The carried torch (under an animated parent) and the braziers: every frame's base pose is the prim's world
    transform at that frame's time code, its origin to 1e-5 m and its axes to 1e-5."""
    path = _scene_file(shot.parent, 'stage = "shot.usda"\nprims = ["/World/Carrier/Torch", "/World/Braziers/*"]\n'
                                    "follow = true")
    scene = sf.load_scene(path)
    stage = Usd.Stage.Open(str(shot))
    assert scene.shot.prims == ("/World/Carrier/Torch", "/World/Braziers/A", "/World/Braziers/B")
    assert scene.frames == 200 and scene.motion[0] is not None and scene.motion[1:] == (None, None)
    travelled = 0.0
    for sim, code in _frames(scene):
        translation, rotation = sim.base_poses()
        for f, prim in enumerate(scene.shot.prims):
            world = _world(stage, prim, code)
            np.testing.assert_allclose(translation[f], world[3, :3], atol=1e-5, rtol=0)
            np.testing.assert_allclose(quat_matrix(rotation[f]), world[:3, :3].T, atol=1e-5, rtol=0)
        travelled = max(travelled, np.linalg.norm(translation[0] - scene.offsets[0]))
    assert travelled > 10.0  # it really went somewhere


def _on_face(point: np.ndarray, corners: np.ndarray) -> tuple[int, np.ndarray]:
    """The triangle of ``corners (T, 3, 3)`` that ``point`` lies on, and its barycentric weights there."""
    best = (np.inf, -1, None)
    for i, (a, b, c) in enumerate(corners):
        uv, *_ = np.linalg.lstsq(np.stack([b - a, c - a], -1), point - a, rcond=None)
        weights = np.array([1.0 - uv.sum(), *uv])
        gap = np.linalg.norm(a + (b - a) * uv[0] + (c - a) * uv[1] - point)
        if weights.min() > -1e-9 and gap < best[0]:
            best = (gap, i, weights)
    assert best[0] < 1e-6
    return best[1], best[2]


def _corners(stage, code: float) -> np.ndarray:
    """``(T, 3, 3)`` world corners of the log's triangles at ``code``."""
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/World/Log/mesh"))
    points = np.asarray(mesh.GetPointsAttr().Get(Usd.TimeCode(code)), dtype=np.float64)
    world = _world(stage, "/World/Log/mesh", code)
    points = points @ world[:3, :3] + world[3, :3]
    return points[np.asarray(mesh.GetFaceVertexIndicesAttr().Get()).reshape(-1, 3)]


def test_a_flame_on_the_deforming_mesh_stays_on_its_face_and_turns_with_it(shot):
    """Each flame's base is the barycentric point of its face's current vertices at every frame (to 1e-5 m), and
    with upright = 0 it stands along the face's current normal at every time code the stage samples."""
    path = _scene_file(shot.parent, 'stage = "shot.usda"\nsurface = "/World/Log/mesh"\ncount = 6\nseed = 7\n'
                                    "follow = true")
    scene = sf.load_scene(path)
    stage = Usd.Stage.Open(str(shot))
    faces = [_on_face(p, _corners(stage, 0.0)) for p in scene.offsets]
    assert len({f for f, _ in faces}) > 2
    turned, start = 0.0, quat_rotate(sf.Simulator(scene, device="cpu").base_poses()[1], Y)
    for sim, code in _frames(scene):
        translation, rotation = sim.base_poses()
        corners = _corners(stage, code)
        for f, (face, weights) in enumerate(faces):
            np.testing.assert_allclose(translation[f], weights @ corners[face], atol=1e-5, rtol=0)
            if abs(code - round(code)) < 1e-9:
                a, b, c = corners[face]
                normal = np.cross(b - a, c - a)
                np.testing.assert_allclose(quat_rotate(rotation[f], Y), normal / np.linalg.norm(normal), atol=1e-5)
        cosines = np.sum(quat_rotate(rotation, Y) * start, axis=-1)
        turned = max(turned, np.degrees(np.arccos(np.clip(cosines, -1.0, 1.0))).max())
    assert turned > 20.0  # the faces really turn


def test_a_24_fps_shot_drives_100_hz_frames_by_lerp_and_slerp_between_its_time_codes(shot):
    """An arm spun twice round by its parent, keyed at the shot's ends only: every frame's pose is the world
    transforms at the time codes either side, translation linear and rotation slerped between them, and its Euler
    keys are continuous, so the steps between frames turn as the slerp does."""
    scene = sf.load_scene(_scene_file(shot.parent, 'stage = "shot.usda"\nprims = ["/World/Spinner/Arm"]\n'
                                                   "follow = true"))
    stage = Usd.Stage.Open(str(shot))
    poses = {}
    for code in range(END + 1):
        world = Gf.Matrix4d(_world(stage, "/World/Spinner/Arm", code).tolist())
        q = world.ExtractRotationQuat()
        poses[code] = (np.array(world.ExtractTranslation()), np.array([*q.GetImaginary(), q.GetReal()]))
    off_circle = 0.0
    for sim, code in _frames(scene):
        (t0, q0), (t1, q1) = poses[int(np.floor(code + 1e-9))], poses[min(END, int(np.floor(code + 1e-9)) + 1)]
        s = code - np.floor(code + 1e-9)
        translation, rotation = sim.base_poses()
        np.testing.assert_allclose(translation[0], t0 + s * (t1 - t0), atol=1e-9, rtol=0)
        np.testing.assert_allclose(quat_matrix(rotation[0]), quat_matrix(slerp(q0, q1, s)), atol=1e-6)
        off_circle = max(off_circle, abs(np.linalg.norm(translation[0][[0, 2]]) - 2.0))
    assert 1e-3 < off_circle < 0.02  # chords of 15 degrees, not the circle: it is interpolated, not evaluated
    keys = scene.motion[0].rotate.values
    assert np.abs(np.diff(keys, axis=0)).max() < 10.0  # continuous: never wrapped round
    np.testing.assert_allclose(quat_matrix(euler_xyz(keys[-1])), np.eye(3), atol=1e-6)  # two whole turns, back


def test_the_scatter_is_area_weighted_uniform_and_reproducible_from_the_seed(tmp_path):
    """Two quads of areas 1 and 3 m^2: a quarter of the flames on the first, spread evenly over each; the same seed
    gives the same flames, another seed others, and a scene's seed is the scatter's when [emit] gives none."""
    path = tmp_path / "two.usda"
    stage = Usd.Stage.CreateNew(str(path))
    mesh = UsdGeom.Mesh.Define(stage, "/Ground")
    mesh.CreatePointsAttr([(0, 0, 0), (1, 0, 0), (1, 0, 1), (0, 0, 1), (2, 0, 0), (5, 0, 0), (5, 0, 1), (2, 0, 1)])
    mesh.CreateFaceVertexCountsAttr([4, 4])
    mesh.CreateFaceVertexIndicesAttr([0, 3, 2, 1, 4, 7, 6, 5])
    stage.GetRootLayer().Save()
    placed = read_layout(Emit(stage=path, surface="/Ground", count=4000, seed=11), 0.01)
    x = placed.offsets[:, 0]
    small = x <= 1.0
    assert np.all((x <= 1.0) | (x >= 2.0)) and np.all(placed.offsets[:, 1] == 0.0)
    assert small.mean() == pytest.approx(0.25, abs=0.03)
    for inside in (x[small], (x[~small] - 2.0) / 3.0, placed.offsets[:, 2]):  # uniform on [0, 1]: mean, spread
        assert inside.mean() == pytest.approx(0.5, abs=0.03) and inside.var() == pytest.approx(1 / 12, abs=0.01)
    np.testing.assert_allclose(quat_rotate(euler_xyz(placed.orient), Y), np.tile(Y, (4000, 1)), atol=1e-12)
    again = read_layout(Emit(stage=path, surface="/Ground", count=4000, seed=11), 0.01)
    np.testing.assert_array_equal(again.offsets, placed.offsets)
    assert not np.allclose(read_layout(Emit(stage=path, surface="/Ground", count=4000, seed=12), 0.01).offsets,
                           placed.offsets)
    scene = sf.load_scene(_scene_file(tmp_path, 'stage = "two.usda"\nsurface = "/Ground"\ncount = 50'))
    np.testing.assert_array_equal(scene.offsets, read_layout(Emit(stage=path, surface="/Ground", count=50, seed=3),
                                                             0.01).offsets)


def test_upright_blends_the_face_normal_with_world_up(shot):
    """upright = 1 stands every flame on the log straight up; 0.5 halfway between its face's normal and +Y."""
    def ups(upright):
        placed = read_layout(Emit(stage=shot, surface="/World/Log/mesh", count=8, seed=1, upright=upright), 0.01)
        return quat_rotate(euler_xyz(placed.orient), Y)

    normal, half = ups(0.0), ups(0.5)
    np.testing.assert_allclose(ups(1.0), np.tile(Y, (8, 1)), atol=1e-9)
    blend = normal + Y
    np.testing.assert_allclose(half, blend / np.linalg.norm(blend, axis=1, keepdims=True), atol=1e-9)
    assert (normal @ Y).min() < 0.95  # the faces really lean


def test_without_follow_the_flames_stand_where_the_start_time_code_has_them(shot):
    """follow = false: still flames at the start's poses; the scene keeps the shot's clock, and its frames default
    to the shot's length (a file's frames stand)."""
    path = _scene_file(shot.parent, 'stage = "shot.usda"\nprims = ["/World/Carrier/Torch"]')
    scene = sf.load_scene(path)
    stage = Usd.Stage.Open(str(shot))
    assert scene.motion is None and not scene.directed
    np.testing.assert_allclose(scene.offsets[0], _world(stage, "/World/Carrier/Torch", 0.0)[3, :3], atol=1e-12)
    shot_clock = scene.shot
    assert (shot_clock.time_codes_per_second, shot_clock.start, shot_clock.end) == (24.0, 0.0, 48.0)
    assert shot_clock.stage == str(shot) and shot_clock.seconds == 2.0 and scene.frames == 200
    assert float(shot_clock.time_code(0.5)) == 12.0
    assert sf.load_scene(_scene_file(shot.parent, 'stage = "shot.usda"\nprims = ["/World/Carrier/Torch"]',
                                     "frames = 7")).frames == 7
    assert scene.slice(0, 1).shot == shot_clock


def test_prim_patterns_glob_within_and_across_path_segments(shot):
    def matched(*patterns):
        return read_layout(Emit(stage=shot, prims=list(patterns)), 0.01).shot.prims

    assert matched("/World/Braziers/?") == ("/World/Braziers/A", "/World/Braziers/B")
    assert matched("/World/*/B", "/World/Braziers/*") == ("/World/Braziers/B", "/World/Braziers/A")  # each once
    assert matched("/World/**/Torch") == ("/World/Carrier/Torch",)
    assert matched("/**/[!B]rm") == ("/World/Spinner/Arm",)
    assert matched("/World/Carrier") == ("/World/Carrier",)  # not its children


def test_attributes_override_each_flames_parameters(shot):
    """silkflame:params:buoyancy on brazier A, a time-sampled silkflame:params:wind on B (keyed with follow, its
    start value without); the other flames keep the file's values."""
    emit = 'stage = "shot.usda"\nprims = ["/World/Carrier/Torch", "/World/Braziers/*"]\n'
    params = "[params]\nbuoyancy = 5.0\nwind = [0.0, 0.0, -1.0]\n"
    still = sf.load_scene(_scene_file(shot.parent, emit, params))
    np.testing.assert_array_equal(still.params.buoyancy, [5.0, 9.0, 5.0])
    np.testing.assert_array_equal(still.params.wind, [[0, 0, -1], [0, 0, -1], [0, 0, -2]])
    keyed = sf.load_scene(_scene_file(shot.parent, emit + "follow = true", params))
    torch, a, b = keyed.params.wind
    assert torch(5.0).tolist() == a(0.0).tolist() == [0.0, 0.0, -1.0]
    assert b(0.0).tolist() == [0.0, 0.0, -2.0] and b(0.5).tolist() == [1.5, 0.0, -2.0] and b(9.0)[0] == 3.0
    assert keyed.validated_params()["buoyancy"].tolist() == [5.0, 9.0, 5.0] and keyed.directed


def _error(path: Path, **kwargs) -> str:
    with pytest.raises(sf.ParamError) as err:
        sf.load_scene(path, **kwargs)
    message = str(err.value)
    assert "\n" not in message and message.startswith(f"{path.name}: ")
    return message


@pytest.mark.parametrize("emit,extra,expected", [
    ('stage = "missing.usda"\nprims = ["/World"]', "", r"emit\.stage: no such file .*missing\.usda$"),
    ('stage = "scene.toml"\nprims = ["/World"]', "", r"emit\.stage: cannot open .*scene\.toml as a USD stage"),
    ('stage = "shot.usda"\nprims = ["/World/Nope/*"]', "", r"emit\.prims: '/World/Nope/\*' matches no prim of "
                                                           r".*shot\.usda$"),
    ('stage = "shot.usda"\nprims = ["/World/Looks"]', "", r"emit\.prims: /World/Looks of .*shot\.usda is a Scope, "
                                                          "not Xformable"),
    ('stage = "shot.usda"\nsurface = "/World/Empty"\ncount = 3', "", r"emit\.surface: the Mesh /World/Empty of "
                                                                    r".*shot\.usda has no faces"),
    ('stage = "shot.usda"\nsurface = "/World/Braziers/A"\ncount = 3', "", r"emit\.surface: /World/Braziers/A of "
                                                                         r".*shot\.usda is a Xform, not a Mesh"),
    ('stage = "shot.usda"\nsurface = "/World/Nowhere"\ncount = 3', "", r"emit\.surface: no prim /World/Nowhere in "),
    ('stage = "shot.usda"\nsurface = "/World/Log/mesh"', "", r"emit\.count is missing: give the number of flames"),
    ('stage = "shot.usda"\nprims = ["/World/Braziers/A"]\ncount = 3', "", r"emit\.count = 3 applies to emit\.surface"),
    ('stage = "shot.usda"\nprims = "World"', "", r"emit\.prims = 'World': must be a list of prim path patterns"),
    ('stage = "shot.usda"\nprims = ["/World/Braziers/A"]\nupright = 2', "", r"emit\.upright = 2: must be a finite "
                                                                           r"number >= 0 and <= 1"),
    ('stage = "shot.usda"\nprims = ["/World/Braziers/A"]\nfollw = true', "", r"unknown key 'emit\.follw'; allowed: "),
    ('stage = "shot.usda"\nprims = ["/World/Braziers/A"]', "[layout]\nflames = 2",
     r"layout: \[emit\] places the flames .*give \[layout\] or \[emit\], not both"),
])
def test_a_bad_emit_table_or_stage_says_what_in_one_line(shot, emit, extra, expected):
    message = _error(_scene_file(shot.parent, emit, extra))
    assert re.search(expected, message), message


def test_a_bad_attribute_is_named_with_its_prim(tmp_path):
    path = tmp_path / "bad.usda"
    stage = Usd.Stage.CreateNew(str(path))
    prim = UsdGeom.Xform.Define(stage, "/Torch").GetPrim()
    scale = prim.CreateAttribute("silkflame:scale", Sdf.ValueTypeNames.Double)
    scale.Set(2.0)
    stage.GetRootLayer().Save()
    scene = _scene_file(tmp_path, 'stage = "bad.usda"\nprims = ["/Torch"]')
    assert re.search(r"bad\.usda: /Torch\.silkflame:scale: not an attribute silkflame reads; it reads "
                     r"silkflame:emit and silkflame:params:<field> .*; a flame's size is the scene's \[cloth\]$",
                     _error(scene))
    prim.RemoveProperty("silkflame:scale")
    prim.CreateAttribute("silkflame:params:wind", Sdf.ValueTypeNames.Double).Set(1.0)
    stage.GetRootLayer().Save()
    assert _error(scene).endswith("bad.usda: /Torch.silkflame:params:wind = 1.0: must be a 3-vector")
    prim.RemoveProperty("silkflame:params:wind")
    prim.CreateAttribute("silkflame:params:mass", Sdf.ValueTypeNames.Double).Set(-1.0)
    stage.GetRootLayer().Save()
    assert _error(scene).endswith("bad.usda: /Torch.silkflame:params:mass: mass = -1.0: must be > 0")
    assert _error(_scene_file(tmp_path, 'stage = "bad.usda"')).endswith(
        "emit: no prim of " + str(path) + " has silkflame:emit = true; name emit.prims or emit.surface")


def test_scene_load_reads_no_stage_and_says_what_does(shot):
    path = _scene_file(shot.parent, 'stage = "shot.usda"\nprims = ["/World/Braziers/A"]')
    with pytest.raises(sf.ParamError, match=r"^scene\.toml: emit: \[emit\] places the flames from a USD stage, "
                                            r"which silkflame_warp\.load_scene reads"):
        sf.Scene.load(path)
    assert sf.load_scene("torch").n_flames == sf.Scene.load("torch").n_flames == 1  # and it reads the others


def test_emit_from_places_a_scene_at_the_prims_a_stage_marks(shot):
    """--emit-from: the torch scene's own flame is replaced by one at each brazier (marked silkflame:emit)."""
    scene = sf.load_scene("torch", emit_from=shot)
    assert scene.shot.prims == ("/World/Braziers/A", "/World/Braziers/B") and scene.name == "torch"
    np.testing.assert_allclose(scene.offsets, [[-4.0, 0.5, 2.0], [4.0, 0.5, 2.0]])
    replaced = sf.load_scene(_scene_file(shot.parent, 'stage = "nowhere.usda"\nprims = ["/World/Spinner/Arm"]'),
                             emit_from=shot)
    assert replaced.shot.prims == ("/World/Spinner/Arm",)


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_run_writes_the_flames_of_an_emit_scene_and_leaves_the_stage_as_it_was(silkflame, shot):
    """`silkflame run SCENE --out x.usda` end to end, and with --emit-from; the input stage keeps its bytes, and a
    bad [emit] writes nothing."""
    folder = shot.parent
    before = _digest(shot)
    _scene_file(folder, 'stage = "shot.usda"\nprims = ["/World/Carrier/Torch", "/World/Braziers/*"]\n'
                        'surface = "/World/Log/mesh"\ncount = 4\nfollow = true')
    result = silkflame(folder, "run", "scene.toml", "--out", "fire.usda", "--frames", "30", "--device", "cpu")
    assert result.returncode == 0, result.stderr
    assert "scene: 7 flames, 30 frames" in result.stdout and "wrote" in result.stdout
    fire = Usd.Stage.Open(str(folder / "fire.usda"))
    assert sum(p.IsA(UsdGeom.Mesh) and p.HasAttribute("primvars:silkflame:texture") for p in fire.Traverse()) == 7
    marked = silkflame(folder, "run", "torch", "--emit-from", "shot.usda", "--frames", "5", "--device", "cpu")
    assert marked.returncode == 0 and "torch: 2 flames, 5 frames" in marked.stdout, marked.stderr
    assert _digest(shot) == before
    (folder / "bad.toml").write_text('[emit]\nstage = "shot.usda"\nprims = ["/World/Nope"]\n')
    bad = silkflame(folder, "run", "bad.toml", "--out", "bad.usda")
    assert bad.returncode == 2 and bad.stdout == ""
    assert bad.stderr.strip().splitlines()[-1].startswith("silkflame: error: bad.toml: emit.prims: '/World/Nope' "
                                                          "matches no prim of ")
    assert not (folder / "bad.usda").exists() and _digest(shot) == before


def test_the_packaged_shot_runs_by_name_and_ships_its_stage():
    """`shot` reads scenes/layout/shot.usda, which the package data holds (pyproject's patterns match it)."""
    import tomllib
    from fnmatch import fnmatch
    from importlib import resources

    scene = sf.load_scene("shot")
    assert scene.n_flames == 15 and scene.frames == 300 and scene.directed
    assert scene.shot.prims[:3] == ("/World/Carrier/Hand/Torch", "/World/Braziers/Left", "/World/Braziers/Right")
    packaged = Path(str(resources.files("silkflame_warp.scenes")))
    assert Path(scene.shot.stage).resolve() == (packaged / "layout" / "shot.usda").resolve()
    setuptools = tomllib.loads((Path(__file__).parents[1] / "pyproject.toml").read_text())["tool"]["setuptools"]
    assert "silkflame_warp.scenes.layout" in setuptools["packages"]
    assert any(fnmatch("shot.usda", p) for p in setuptools["package-data"]["silkflame_warp.scenes.layout"])
    sim = sf.Simulator(scene, device="cpu")
    sim.step(10)
    assert np.isfinite(sim.positions()).all()


def test_quat_euler_xyz_inverts_euler_xyz_gimbal_lock_included(rng):
    q = rng.normal(size=(1000, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    angles = quat_euler_xyz(q)
    assert np.abs(angles[:, 1]).max() <= 90.0 and np.abs(angles[:, [0, 2]]).max() <= 180.0
    np.testing.assert_allclose(np.abs(np.sum(euler_xyz(angles) * q, axis=1)), 1.0, atol=1e-12)
    locked = euler_xyz([[30.0, 90.0, 50.0], [-120.0, -90.0, 10.0]])
    np.testing.assert_allclose(quat_matrix(euler_xyz(quat_euler_xyz(locked))), quat_matrix(locked), atol=1e-9)
    np.testing.assert_allclose(quat_euler_xyz(euler_xyz([10.0, -20.0, 30.0])), [10.0, -20.0, 30.0], atol=1e-12)


def test_the_scene_file_reference_lists_every_emit_key():
    from silkflame_warp.core import scene as scene_module
    from silkflame_warp.core.scene_keys import scene_file_keys, scene_file_markdown

    assert tuple(k.name for k in scene_file_keys() if k.section == "emit") == scene_module._EMIT_KEYS
    assert "### `[emit]`" in scene_file_markdown()


def test_the_layout_pages_scene_file_loads_beside_the_packaged_stage(tmp_path):
    """docs/layout.md: its scene file, beside a copy of scenes/layout/shot.usda, places the flames it says."""
    import shutil
    from importlib import resources

    shutil.copy(str(resources.files("silkflame_warp.scenes") / "layout" / "shot.usda"), tmp_path / "shot.usda")
    page = (Path(__file__).parents[1] / "docs" / "layout.md").read_text()
    (block,) = re.findall(r"```toml\n(.*?)```", page, flags=re.S)
    (tmp_path / "shot.toml").write_text(block)
    scene = sf.load_scene(tmp_path / "shot.toml")
    assert scene.n_flames == 15 and scene.shot.prims[0] == "/World/Carrier/Hand/Torch" and scene.frames == 300
