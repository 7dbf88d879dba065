"""USD over a shot: the layer that sublayers onto the layout stage (flames under their prims, the rest under
/Fire), at the shot's rate or the simulation's, the stage that composes both, one mesh per material for crowds,
and a farm shard of an [emit] scene against one process.

A stand-alone export is placed here from its samples in double precision (translate, orient and points
interpolated as USD interpolates them), not by USD's own matrix of a sampled ``quatf`` orient, which is off by
up to ~4e-5 m at a flame's tip for the near-upright flames of a mesh (USD turns the quaternion into a rotation
in float precision); the over layer's transforms are double matrices, placed by USD itself.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

import numpy as np
import pytest

pxr = pytest.importorskip("pxr")
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux, UsdUtils, Vt  # noqa: E402

import silkflame_warp as sf  # noqa: E402
from silkflame_warp.app.cli import main  # noqa: E402
from silkflame_warp.core.transforms import quat_rotate, slerp  # noqa: E402
from silkflame_warp.io.usd import flame_names  # noqa: E402
from silkflame_warp.io.usd_merge import MERGED_LIGHTS  # noqa: E402
from silkflame_warp.io.usd_shot import write_composition  # noqa: E402
from silkflame_warp.pipeline.export import simulate  # noqa: E402
from silkflame_warp.pipeline.shot import UsdOutput  # noqa: E402

END = 24  # time codes of the authored shot: 1 s at 24 a second, from code 1
FRAMES = 30  # 0.3 s: time codes 1 .. 8.2
PRIMS = ["/World/Rig/Torch", "/World/Braziers/*", "/World/Lamp", "/World/Busy", "/World/Set/Post"]
UNDER = {0: "/World/Rig/Torch", 1: "/World/Braziers/A", 2: "/World/Braziers/B"}
"""The flames that go under their prims (the others: the Lamp, a Mesh; Busy, which has a child flame_0004; the
Post, inside an instance; the log's three)."""


def _author(path: Path) -> None:
    """A shot from code 1: a torch turning under a rig that walks, turns and is scaled, two braziers (one
    tilted), a Mesh and a busy Xform that carry flames, an instanced post, a rippling log."""
    stage = Usd.Stage.CreateNew(str(path))
    stage.SetTimeCodesPerSecond(24)
    stage.SetStartTimeCode(1)
    stage.SetEndTimeCode(END)
    UsdGeom.Xform.Define(stage, "/World")
    rig = UsdGeom.Xform.Define(stage, "/World/Rig")
    walk, turn = rig.AddTranslateOp(), rig.AddRotateYOp()
    for c in (1, 12, END):
        walk.Set(Gf.Vec3d(0.1 * c, 0.02 * c, -0.05 * c), c)
        turn.Set(4.0 * c, c)
    rig.AddScaleOp().Set(Gf.Vec3f(2.0, 2.0, 2.0))
    torch = UsdGeom.Xform.Define(stage, "/World/Rig/Torch")
    torch.AddTranslateOp().Set(Gf.Vec3d(0.2, 0.6, 0.0))
    swing = torch.AddRotateXOp()
    for c in range(1, END + 1, 4):
        swing.Set(10.0 * np.sin(c / 4.0), c)
    for name, x, tilt in (("A", -2.0, 0.0), ("B", 2.0, 25.0)):
        brazier = UsdGeom.Xform.Define(stage, f"/World/Braziers/{name}")
        brazier.AddTranslateOp().Set(Gf.Vec3d(x, 0.5, 1.0))
        brazier.AddRotateXYZOp().Set(Gf.Vec3f(tilt, 30.0, 0.0))
    lamp = UsdGeom.Mesh.Define(stage, "/World/Lamp")
    lamp.AddTranslateOp().Set(Gf.Vec3d(0.0, 1.0, 3.0))
    busy = UsdGeom.Xform.Define(stage, "/World/Busy")
    busy.AddTranslateOp().Set(Gf.Vec3d(3.0, 0.0, 3.0))
    UsdGeom.Xform.Define(stage, "/World/Busy/flame_0004")
    UsdGeom.Xform.Define(stage, "/Prototype/Post").AddTranslateOp().Set(Gf.Vec3d(0.0, 1.0, 0.0))
    placed = UsdGeom.Xform.Define(stage, "/World/Set")
    placed.AddTranslateOp().Set(Gf.Vec3d(-3.0, 0.0, 3.0))
    placed.GetPrim().GetReferences().AddInternalReference("/Prototype")
    placed.GetPrim().SetInstanceable(True)
    mesh = UsdGeom.Mesh.Define(stage, "/World/Log")
    mesh.CreateFaceVertexCountsAttr([3, 3])
    mesh.CreateFaceVertexIndicesAttr([0, 1, 2, 0, 2, 3])
    points = mesh.CreatePointsAttr()
    for c in range(1, END + 1):
        y = 0.2 * np.sin(c / 3.0 + np.arange(4))
        points.Set(Vt.Vec3fArray([Gf.Vec3f(-1, y[0], 4), Gf.Vec3f(1, y[1], 4), Gf.Vec3f(1, y[2], 5),
                                  Gf.Vec3f(-1, y[3], 5)]), c)
    stage.GetRootLayer().Save()


@pytest.fixture(scope="module")
def shot(tmp_path_factory) -> Path:
    path = tmp_path_factory.mktemp("over") / "shot.usda"
    _author(path)
    return path


def _scene(folder: Path) -> sf.Scene:
    (folder / "fire.toml").write_text(
        f'seed = 5\nframes = {FRAMES}\n[cloth]\nwidth = 3\nheight = 4\nspacing = 0.1\n[params]\nbuoyancy = 1.0\n'
        f'[emit]\nstage = "shot.usda"\nprims = {PRIMS!r}\nsurface = "/World/Log"\ncount = 3\nupright = 0.3\n'
        'follow = true\n'.replace("'", '"'))
    return sf.load_scene(folder / "fire.toml")


def _digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _bracket(attribute, code: float):
    """The samples around ``code`` and the fraction of the way between them (a default value: itself, twice)."""
    times = attribute.GetTimeSamples()
    if not times:
        value = attribute.Get()
        return value, value, 0.0
    i = min(max(int(np.searchsorted(times, code, side="right")) - 1, 0), len(times) - 2)
    return attribute.Get(times[i]), attribute.Get(times[i + 1]), (code - times[i]) / (times[i + 1] - times[i])


def _stand_alone(stage: Usd.Stage, name: str, code: float) -> np.ndarray:
    """Flame ``name``'s world points in a stand-alone export at (fractional) time code ``code``, in double: its
    translate and points interpolated linearly and its orient by slerp, as USD interpolates them."""
    prim = stage.GetPrimAtPath(f"/Flames/{name}")
    a, b, s = _bracket(prim.GetAttribute("points"), code)
    points = (1.0 - s) * np.asarray(a, np.float64) + s * np.asarray(b, np.float64)
    a, b, s = _bracket(prim.GetAttribute("xformOp:translate"), code)
    translation = (1.0 - s) * np.asarray(a) + s * np.asarray(b)
    if not prim.HasAttribute("xformOp:orient"):
        return translation + points
    turns = [np.array([*q.GetImaginary(), q.GetReal()], np.float64) for q in _bracket(prim.GetAttribute(
        "xformOp:orient"), code)[:2]]
    return translation + quat_rotate(slerp(*(q / np.linalg.norm(q) for q in turns), s), points)


def _placed(stage: Usd.Stage, path, code: float) -> np.ndarray:
    """A mesh's world points at ``code`` as USD composes them."""
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath(path))
    matrix = np.array(mesh.ComputeLocalToWorldTransform(Usd.TimeCode(code)))
    return np.asarray(mesh.GetPointsAttr().Get(code), np.float64) @ matrix[:3, :3] + matrix[3, :3]


def _flames(stage: Usd.Stage) -> dict[str, Sdf.Path]:
    return {p.GetName(): p.GetPath() for p in stage.Traverse()
            if p.IsA(UsdGeom.Mesh) and UsdGeom.PrimvarsAPI(p).HasPrimvar("silkflame:texture")}


@pytest.fixture(scope="module")
def runs(shot):
    """The scene's stand-alone export at the simulation's rate, and its layer over the shot at each rate, with the
    stage that composes it over the shot; the shot's bytes before."""
    folder, before = shot.parent, _digest(shot)
    scene = _scene(folder)
    plain = simulate(sf.Simulator(scene, device="cpu"), FRAMES, out=folder / "plain.usdc").path
    out = {"scene": scene, "plain": plain, "before": before}
    for rate in ("shot", "sim"):
        fire = simulate(sf.Simulator(scene, device="cpu"), FRAMES, out=folder / f"fire_{rate}.usdc",
                        usd=UsdOutput(over=True, rate=rate)).path
        out[rate] = (fire, write_composition(folder / f"with_{rate}.usda", fire, scene.shot))
    return out


@pytest.mark.parametrize("rate", ["shot", "sim"])
def test_the_over_layer_composes_each_flame_where_the_stand_alone_export_has_it(runs, shot, rate):
    """At every time code the layer holds (the shot's, or every simulated frame's), through the composed stage;
    the flames of fitting prims are their children, the rest under /Fire; the shot keeps its bytes."""
    scene, (fire, composed) = runs["scene"], runs[rate]
    plain, stage = Usd.Stage.Open(str(runs["plain"])), Usd.Stage.Open(str(composed))
    where = _flames(stage)
    names = flame_names(0, scene.n_flames)
    assert sorted(where) == names and scene.n_flames == 9
    for i, name in enumerate(names):
        assert str(where[name].GetParentPath()) == UNDER.get(i, "/Fire"), name
    codes = np.arange(1.0, 1.0 + FRAMES * 0.24 + 1e-9, 1.0 if rate == "shot" else 0.24)
    assert Usd.Stage.Open(str(fire)).GetStartTimeCode() == 1.0
    for code in codes[[0, 1, 2, len(codes) // 2, -1]]:
        frame = (code - 1.0) / 24.0 / scene.frame_dt  # the stand-alone export's time code: its frame
        for name in names:
            np.testing.assert_allclose(_placed(stage, where[name], code), _stand_alone(plain, name, frame),
                                       rtol=0, atol=1e-5, err_msg=f"{name} at {code}")
    assert _digest(shot) == runs["before"]


def test_the_over_layer_authors_overs_only_and_refers_to_its_own_files(runs, shot):
    """The prims the flames go under, and their ancestors, are over specs with nothing of their own; the file is a
    layer over its frames (the shot's start as offset) and refers to nothing outside its assets; the composing
    stage has the shot's clock and axes and relative paths to both."""
    fire, composed = runs["shot"]
    top = Sdf.Layer.FindOrOpen(str(fire))
    assert top.customLayerData["silkflame:rate"] == "shot" and top.customLayerData["silkflame:layout"] == "over"
    assert (top.timeCodesPerSecond, top.startTimeCode, top.defaultPrim) == (24.0, 1.0, "")
    (frames,) = top.subLayerPaths
    assert top.subLayerOffsets[0] == Sdf.LayerOffset(1.0, 1.0) and frames.startswith(f"./{fire.name}.assets/")
    data = Sdf.Layer.FindOrOpen(str(fire.parent / frames))
    flame_specs = set()
    for path in ("/World", "/World/Rig", *UNDER.values()):
        spec = data.GetPrimAtPath(path)
        assert spec.specifier == Sdf.SpecifierOver and not spec.properties and not spec.typeName, path
        flame_specs |= {c.path for c in spec.nameChildren if c.specifier == Sdf.SpecifierDef}
    assert len(flame_specs) == 6  # three flames and their lights
    assert data.GetPrimAtPath("/Fire").typeName == "Scope" and not data.GetPrimAtPath("/Flames")
    assert not data.GetPrimAtPath("/Fire/ground")
    layers, assets, unresolved = UsdUtils.ComputeAllDependencies(str(fire))
    assert not unresolved and len(layers) == 2 and assets
    assert all(Path(a).resolve().is_relative_to((fire.parent / f"{fire.name}.assets").resolve()) for a in assets)
    stage_layer = Sdf.Layer.FindOrOpen(str(composed))
    assert list(stage_layer.subLayerPaths) == [f"./{fire.name}", "./shot.usda"]
    source = Sdf.Layer.FindOrOpen(str(shot))
    for key in ("timeCodesPerSecond", "startTimeCode", "endTimeCode"):
        assert stage_layer.pseudoRoot.GetInfo(key) == source.pseudoRoot.GetInfo(key)
    assert Usd.Stage.Open(str(composed)).GetPrimAtPath("/World/Log").IsA(UsdGeom.Mesh)


def test_merged_points_are_the_per_flame_exports_and_its_lights_a_few(tmp_path):
    """--merge: one mesh per material, whose points (world, from a double origin) are the per-flame export's, and
    at most MERGED_LIGHTS lights carrying the flames' summed intensity."""
    motion = sf.Motion(path=[[0.0, 0, 0, 0], [0.1, 2.0, 1.0, -1.0]], rotate=[[0.0, 0, 0, 0], [0.1, 20.0, 90.0, 0]])
    scene = sf.Scene.grid(12, cloth=sf.Cloth(width=3, height=4), separation=30.0, textures=[0, 1, 2] * 4,
                          motion=[motion, None] * 6, orient=[10.0, 0.0, 0.0], frames=10)
    plain = Usd.Stage.Open(str(simulate(sf.Simulator(scene, device="cpu"), 10, out=tmp_path / "plain.usda").path))
    merged = Usd.Stage.Open(str(simulate(sf.Simulator(scene, device="cpu"), 10, out=tmp_path / "merged.usdc",
                                         usd=UsdOutput(merge=True)).path))
    meshes = [p for p in merged.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert sorted(p.GetName() for p in meshes) == [f"merged_flame_texture_{k}_flame_000{k}" for k in range(3)]
    for prim in meshes:
        names = list(prim.GetCustomDataByKey("silkflame:flames"))
        primvars = UsdGeom.PrimvarsAPI(prim)
        assert len(names) == 4 and primvars.GetPrimvar("silkflame:texture").GetInterpolation() == "uniform"
        assert len(set(primvars.GetPrimvar("silkflame:texture").Get())) == 1
        assert list(np.unique(primvars.GetPrimvar("silkflame:flame").Get())) == [0, 1, 2, 3]
        for frame in (0, 4, 10):
            points = _placed(merged, prim.GetPath(), frame).reshape(len(names), -1, 3)
            for name, flame in zip(names, points):
                np.testing.assert_allclose(flame, _stand_alone(plain, name, frame), rtol=0, atol=1e-5)
    lights = [UsdLux.SphereLight(p) for p in merged.Traverse() if p.IsA(UsdLux.SphereLight)]
    assert 1 < len(lights) <= MERGED_LIGHTS
    each = [UsdLux.SphereLight(p) for p in plain.Traverse() if p.IsA(UsdLux.SphereLight)]
    assert sum(light.GetIntensityAttr().Get(0) for light in lights) == pytest.approx(
        sum(light.GetIntensityAttr().Get(0) for light in each), rel=1e-6)


def test_merged_shards_compose_into_every_flame(tmp_path):
    """Merged files of two flame ranges (a farm's shards, their flames' global names) sublayered into one stage:
    their meshes and lights keep apart, and every flame is there once, where one process puts it."""
    scene = sf.Scene.grid(8, cloth=sf.Cloth(width=3, height=3), textures=[0, 1] * 4, frames=4)
    whole = Usd.Stage.Open(str(simulate(sf.Simulator(scene, device="cpu"), 4, out=tmp_path / "whole.usda").path))
    parts = [simulate(sf.Simulator(scene.slice(a, b), device="cpu"), 4, out=tmp_path / f"part_{a}.usdc",
                      names=flame_names(a, b), usd=UsdOutput(merge=True)).path for a, b in ((0, 3), (3, 8))]
    layer = Sdf.Layer.CreateNew(str(tmp_path / "farm.usda"))
    layer.subLayerPaths[:] = [f"./{p.name}" for p in reversed(parts)]
    layer.Save()
    stage = Usd.Stage.Open(layer)
    meshes = [p for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)]
    assert len(meshes) == 4 and sum(p.IsA(UsdLux.SphereLight) for p in stage.Traverse()) == 8
    seen = []
    for prim in meshes:
        names = list(prim.GetCustomDataByKey("silkflame:flames"))
        for name, flame in zip(names, _placed(stage, prim.GetPath(), 4.0).reshape(len(names), -1, 3)):
            np.testing.assert_allclose(flame, _stand_alone(whole, name, 4.0), rtol=0, atol=1e-5)
        seen += names
    assert sorted(seen) == flame_names(0, 8)


def test_merged_over_the_shot_sits_under_fire_in_world_space(runs, shot):
    scene = runs["scene"]
    fire = simulate(sf.Simulator(scene, device="cpu"), FRAMES, out=shot.parent / "crowd.usdc",
                    usd=UsdOutput(over=True, merge=True)).path
    stage = Usd.Stage.Open(str(write_composition(shot.parent / "crowd_shot.usda", fire, scene.shot)))
    plain = Usd.Stage.Open(str(runs["plain"]))
    meshes = [p for p in stage.Traverse() if p.GetName().startswith("merged_")]
    assert meshes and all(str(p.GetParent().GetPath()) == "/Fire" for p in meshes)
    for prim in meshes:
        names = list(prim.GetCustomDataByKey("silkflame:flames"))
        points = _placed(stage, prim.GetPath(), 5.0).reshape(len(names), -1, 3)
        for name, flame in zip(names, points):
            np.testing.assert_allclose(flame, _stand_alone(plain, name, 4.0 / 24.0 / scene.frame_dt), rtol=0,
                                       atol=1e-5)


def _values(path: Path, names: list[str]) -> dict:
    """Every attribute value of the named flames (and their lights) at every time code of the composed file."""
    stage = Usd.Stage.Open(str(path))
    out = {}
    for prim in stage.Traverse():
        if prim.GetName().removesuffix("_light") in names:
            for attribute in prim.GetAttributes():
                for code in attribute.GetTimeSamples() or [None]:
                    value = attribute.Get() if code is None else attribute.Get(code)
                    out[str(attribute.GetPath()), code] = repr(value) if not hasattr(value, "__len__") \
                        or isinstance(value, str) else np.asarray(value).tobytes()
    return out


def test_a_shard_of_an_emit_scene_is_those_flames_of_one_process(runs, shot):
    """What a farm shard runs: the scene's slice (its shot sliced with it), the flames' global names, the same
    writer: its layer over the shot holds those flames exactly as the whole scene's does."""
    scene = runs["scene"]
    names = flame_names(1, 4)
    part = simulate(sf.Simulator(scene.slice(1, 4), device="cpu"), FRAMES, out=shot.parent / "part.usdc",
                    names=names, usd=UsdOutput(over=True)).path
    whole, shard = _values(runs["shot"][0], names), _values(part, names)
    assert len(shard) > 40 and any("xformOp:transform" in k[0] for k in shard)
    assert whole.keys() == shard.keys()
    assert [k for k in shard if "Looks" not in k[0] and shard[k] != whole[k]] == []


def test_run_over_and_compose_on_the_command_line(shot, capsys):
    folder = shot.parent
    _scene(folder)
    before = _digest(shot)
    args = ["run", str(folder / "fire.toml"), "--device", "cpu", "--frames", "12", "--out", str(folder / "cli.usda")]
    assert main([*args, "--over", "--compose", str(folder / "cli_shot.usda")]) == 0
    said = capsys.readouterr().out
    assert "(over the shot, at the shot's 24 time codes a second)" in said and "cli_shot.usda" in said
    assert sorted(_flames(Usd.Stage.Open(str(folder / "cli_shot.usda")))) == flame_names(0, 9)
    assert main([*args, "--merge", "--rate", "sim"]) == 0
    assert "(stand-alone, merged, every simulated frame)" in capsys.readouterr().out
    assert _digest(shot) == before
    torch = folder / "torch.usda"
    assert main(["run", "torch", "--device", "cpu", "--frames", "3", "--out", str(torch), "--over"]) == 0
    assert "(a layer of /Fire alone, every simulated frame)" in capsys.readouterr().out
    stage = Usd.Stage.Open(str(torch))  # no shot: every flame under /Fire, its transform the world's
    assert [str(p) for p in _flames(stage).values()] == ["/Fire/flame_0000"]
    ops = UsdGeom.Xformable(stage.GetPrimAtPath("/Fire/flame_0000")).GetOrderedXformOps()
    assert [op.GetOpName() for op in ops] == ["xformOp:transform"]
    assert [p.GetName() for p in stage.GetPseudoRoot().GetChildren()] == ["Fire"]


@pytest.mark.parametrize("extra, message", [
    (["--over", "--clip-frames", "4"], "--clip-frames applies to the per-flame stand-alone file, not with --over"),
    (["--compose", "c.usda"], "--compose c.usda: applies with --over"),
    (["--over", "--compose", "c.png"], "--compose"),
    (["--out", "x.npz", "--over"], "--over applies to USD output"),
    (["--jobs", "2"], "--jobs 2 writes the plain file only: not with --over, --merge or the shot's rate"),
    (["--over", "--rate", "sim", "--jobs", "2"], "--jobs 2 writes the plain file only: not with --over, --merge"),
    (["--merge", "--rate", "sim", "--jobs", "3"], "--jobs 3 writes the plain file only: not with --over, --merge"),
])
def test_shot_flags_are_refused_in_one_line_and_write_nothing(shot, capsys, extra, message):
    folder = shot.parent
    _scene(folder)
    out = [] if "--out" in extra else ["--out", str(folder / "refused.usdc")]
    assert main(["run", str(folder / "fire.toml"), "--device", "cpu", *out, *extra]) == 2
    captured = capsys.readouterr()
    (line,) = captured.err.strip().splitlines()
    assert line.startswith("silkflame: error: ") and message in line and captured.out == ""
    assert not (folder / "refused.usdc").exists() and not (folder / "c.usda").exists()


def test_parallel_writing_is_refused_for_a_file_over_the_shot_or_merged(tmp_path):
    sim = sf.Simulator(sf.load_scene("torch"), device="cpu")
    for usd in (UsdOutput(over=True), UsdOutput(merge=True)):
        with pytest.raises(sf.ParamError, match=r"^jobs = 2 writes the plain USD file only, not one over the shot"):
            simulate(sim, 2, out=tmp_path / "x.usdc", jobs=2, usd=usd)
    assert sim.frame == 0 and list(tmp_path.iterdir()) == []


def test_rate_shot_needs_a_shot_and_merge_refuses_sequencing(tmp_path, capsys):
    (tmp_path / "seq.toml").write_text("[look]\nsequencing = true\nmerge = true\n")
    assert main(["run", "torch", "--out", str(tmp_path / "a.usdc"), "--rate", "shot"]) == 2
    assert "--rate shot: the scene has no shot" in capsys.readouterr().err
    assert main(["run", str(tmp_path / "seq.toml"), "--out", str(tmp_path / "b.usdc")]) == 2
    assert "[look] merge: the scene's texture sequencing" in capsys.readouterr().err
    assert not list(tmp_path.glob("*.usdc"))


def test_the_crowd_scene_of_the_docs_is_merged_on_the_packaged_log():
    """docs/layout.md's crowd: docs/crowd.toml, beside the repository's scenes, places 400 merged flames."""
    scene = sf.load_scene(Path(__file__).parents[1] / "docs" / "crowd.toml")
    assert scene.n_flames == 400 and scene.merge and set(scene.shot.prims) == {"/World/Log/mesh"}
