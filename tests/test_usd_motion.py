"""Moving flames in the files: each flame's base transform as time-sampled xform ops in USD, and as
pose arrays in .npz, places the points where the simulator has them in the world."""

from __future__ import annotations

import numpy as np
import pytest

pxr = pytest.importorskip("pxr")
from pxr import Usd, UsdGeom  # noqa: E402

import silkflame_warp as sf  # noqa: E402
from silkflame_warp.core.params import ParamError  # noqa: E402
from silkflame_warp.core.transforms import quat_conjugate, quat_rotate  # noqa: E402
from silkflame_warp.io.npz import load_npz  # noqa: E402
from silkflame_warp.io.usd import flame_names  # noqa: E402
from silkflame_warp.io.usd_lights import LIGHT_TOLERANCE  # noqa: E402
from silkflame_warp.pipeline.export import open_writer, simulate  # noqa: E402

FRAMES = 12
SAMPLED = (0, 1, 5, 12)
CLOTH = sf.Cloth(width=4, height=5)


def carried(n_flames: int = 3, **kwargs) -> sf.Scene:
    """Flames carried along a curve and turned more than a full turn about Y, each at its own rest
    orientation, with drag on."""
    motion = sf.Motion(path=[[0.0, 0, 0, 0], [0.06, 3.0, 1.0, -2.0], [0.12, 0.5, 2.0, 1.0]],
                       rotate=[[0.0, 0, 0, 0], [0.12, 30.0, 400.0, -20.0]], interp="smooth")
    orient = np.linspace([0.0, 0.0, 0.0], [20.0, 45.0, -30.0], n_flames)
    return sf.Scene.grid(n_flames, sf.FlameParams(drag=0.5), cloth=CLOTH, motion=motion, orient=orient, **kwargs)


def stepped(scene: sf.Scene, frames: int) -> list[np.ndarray]:
    """World positions (float64) of a simulator stepped one frame at a time, frames 0 .. ``frames``."""
    sim = sf.Simulator(scene, device="cpu")
    world = [sim.positions().astype(np.float64)]
    for _ in range(frames):
        sim.step()
        world.append(sim.positions().astype(np.float64))
    return world


def flames(stage: Usd.Stage) -> list[UsdGeom.Mesh]:
    return [UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh) and p.GetName().startswith("flame_")]


def usd_world(mesh: UsdGeom.Mesh, frame: int) -> np.ndarray:
    """The mesh's points at ``frame`` placed in the world by USD's own composition of its xform ops."""
    matrix = np.array(mesh.ComputeLocalToWorldTransform(Usd.TimeCode(frame)))  # row vectors: p M
    points = np.array(mesh.GetPointsAttr().Get(frame), dtype=np.float64)
    return points @ matrix[:3, :3] + matrix[3, :3]


def values(path) -> dict:
    """Every attribute's value at every time code, by (attribute path, frame)."""
    stage = Usd.Stage.Open(str(path))
    out = {}
    for prim in stage.Traverse():
        for attr in prim.GetAttributes():
            for t in range(int(stage.GetEndTimeCode()) + 1):
                value = attr.Get(t)
                out[str(attr.GetPath()), t] = np.array(value).tobytes() if hasattr(value, "__len__") \
                    and not isinstance(value, str) else repr(value)
    return out


@pytest.fixture(scope="module")
def world():
    return stepped(carried(), FRAMES)


@pytest.mark.parametrize("suffix, clip_frames", [(".usda", None), (".usdc", 5)])
def test_usd_places_the_carried_turning_flames_where_the_simulator_has_them(tmp_path, world, suffix, clip_frames):
    scene = carried()
    sim = sf.Simulator(scene, device="cpu")
    path = simulate(sim, FRAMES, out=tmp_path / f"m{suffix}", clip_frames=clip_frames).path
    stage = Usd.Stage.Open(str(path))
    meshes = flames(stage)
    assert len(meshes) == scene.n_flames
    for i, mesh in enumerate(meshes):
        translate, orient = mesh.GetOrderedXformOps()
        assert translate.GetOpType() == UsdGeom.XformOp.TypeTranslate
        assert translate.GetPrecision() == UsdGeom.XformOp.PrecisionDouble
        assert orient.GetOpType() == UsdGeom.XformOp.TypeOrient
        for op in (translate, orient):
            assert op.GetAttr().GetTimeSamples() == [float(f) for f in range(FRAMES + 1)]
        for frame in SAMPLED:
            np.testing.assert_allclose(usd_world(mesh, frame), world[frame][i], rtol=0, atol=1e-5)
    if clip_frames:
        root = stage.GetRootLayer().GetAttributeAtPath(meshes[0].GetPrim().GetAttribute("xformOp:orient").GetPath())
        assert not root.HasInfo("timeSamples") and not root.HasInfo("default")  # the samples live in the clips


def test_a_clipped_export_reads_back_as_the_unclipped_one(tmp_path):
    scene = carried(2)
    plain = simulate(sf.Simulator(scene, device="cpu"), 7, out=tmp_path / "plain.usda").path
    clipped = simulate(sf.Simulator(scene, device="cpu"), 7, out=tmp_path / "clipped.usda", clip_frames=3).path
    a, b = values(plain), values(clipped)
    assert a.keys() == b.keys()
    assert [k for k in a if "Looks" not in k[0] and a[k] != b[k]] == []  # texture paths name their export


def test_the_lights_follow_the_carried_flames(tmp_path, world, usd_flames):
    path = simulate(sf.Simulator(carried(), device="cpu"), FRAMES, out=tmp_path / "l.usda").path
    stage = Usd.Stage.Open(str(path))
    for i, (_, light) in enumerate(usd_flames(stage)):
        names = [op.GetOpName() for op in light.GetOrderedXformOps()]
        assert names == ["xformOp:translate", "xformOp:orient", "xformOp:translate:centroid"]
        for frame in SAMPLED:
            seen = np.array(light.ComputeLocalToWorldTransform(Usd.TimeCode(frame)).ExtractTranslation())
            np.testing.assert_allclose(seen, world[frame][i].mean(axis=0), rtol=0,
                                       atol=LIGHT_TOLERANCE["light_translate"] + 1e-5)


def test_still_upright_flames_write_one_translate_and_no_samples(tmp_path):
    scene = sf.Scene.grid(2, cloth=CLOTH)
    path = simulate(sf.Simulator(scene, device="cpu"), 3, out=tmp_path / "s.usda").path
    stage = Usd.Stage.Open(str(path))
    for mesh, offset in zip(flames(stage), scene.offsets):
        (op,) = mesh.GetOrderedXformOps()
        assert op.GetAttr().GetTimeSamples() == [] and tuple(op.Get()) == tuple(offset)
    with np.load(simulate(sf.Simulator(scene, device="cpu"), 3, out=tmp_path / "s.npz").path) as archive:
        assert sorted(archive.files) == ["faces", "offsets", "positions", "time", "uvs"]


def test_still_turned_flames_carry_their_orientation(tmp_path):
    scene = sf.Scene.grid(2, cloth=CLOTH, orient=[[0.0, 0.0, 0.0], [90.0, 0.0, 30.0]])
    assert not scene.directed
    world = stepped(scene, 4)
    path = simulate(sf.Simulator(scene, device="cpu"), 4, out=tmp_path / "o.usdc").path
    stage = Usd.Stage.Open(str(path))
    meshes = flames(stage)
    for i, mesh in enumerate(meshes):
        assert [op.GetOpType() for op in mesh.GetOrderedXformOps()] == [UsdGeom.XformOp.TypeTranslate,
                                                                        UsdGeom.XformOp.TypeOrient]
        for frame in (0, 4):
            np.testing.assert_allclose(usd_world(mesh, frame), world[frame][i], rtol=0, atol=1e-5)
    tilted = np.array(meshes[1].GetPointsAttr().Get(4))
    assert np.ptp(tilted[:, 1]) > 1.0  # in the flame's own frame the cloth still stands up along its Y


def test_npz_holds_the_poses_and_they_place_the_points(tmp_path, world):
    scene = carried()
    sim = sf.Simulator(scene, device="cpu")
    path = simulate(sim, FRAMES, out=tmp_path / "m.npz").path
    replay = sf.Simulator(scene, device="cpu")
    with np.load(path) as archive:
        translation, rotation = archive["base_translation"], archive["base_rotation"]
        assert translation.shape == (FRAMES + 1, 3, 3) and rotation.shape == (FRAMES + 1, 3, 4)
        assert translation.dtype == rotation.dtype == np.float64
        for frame in SAMPLED:
            replay.step(frame - replay.frame)
            expected_t, expected_r = replay.base_poses()
            np.testing.assert_array_equal(translation[frame], expected_t)
            np.testing.assert_array_equal(rotation[frame], expected_r)
            placed = translation[frame][:, None, :] + quat_rotate(rotation[frame][:, None, :],
                                                                  replay.positions(local=True))
            np.testing.assert_allclose(placed, world[frame], rtol=0, atol=1e-5)
            np.testing.assert_allclose(archive["positions"][frame], world[frame], rtol=0, atol=1e-5)
    assert np.array_equal(load_npz(path, name="base_rotation"), rotation)
    with pytest.raises(ParamError, match=r"^\S+: no array .velocities.: this archive holds .*positions"):
        load_npz(path, name="velocities")


def test_velocities_of_moving_flames_are_relative_to_their_base(tmp_path):
    """USD velocities are in the mesh's own frame, as its points are: the base's own motion is its xform's."""
    u = np.array([2.0, 0.5, -1.0])  # a steady carry, at a fixed tilt: the base's velocity is u exactly
    steady = sf.Scene.grid(1, cloth=CLOTH, motion=sf.Motion(path=[[0.0, 0, 0, 0], [1.0, *u]]), orient=[0.0, 0.0, 30.0])
    turning = carried(1)
    for scene in (steady, turning):
        sim = sf.Simulator(scene, device="cpu")
        recorded = []
        simulate(sim, 6, out=tmp_path / "v.usda", velocities=True,
                 sinks=[lambda index, frame: recorded.append((frame["velocities"], frame["bases"][1]))])
        stage = Usd.Stage.Open(str(tmp_path / "v.usda"))
        (mesh,) = flames(stage)
        pinned = sim.model.topology.pinned
        for frame in (3, 6):
            local = np.array(mesh.GetVelocitiesAttr().Get(frame))
            world, rotation = recorded[frame][0][0], recorded[frame][1][0]
            assert np.abs(local[pinned]).max() < 1e-3 * np.abs(world[pinned]).max()  # the pinned row rides the base
            if scene is steady:
                np.testing.assert_allclose(local, quat_rotate(quat_conjugate(rotation), world - u), rtol=0, atol=1e-4)


def test_a_shard_of_a_moving_scene_is_those_flames_of_the_whole(tmp_path):
    """What a farm shard runs: the scene's slice, its flames' global names, the same writer."""
    scene = carried(4)
    whole = values(simulate(sf.Simulator(scene, device="cpu"), 5, out=tmp_path / "whole.usdc", clip_frames=2).path)
    part = values(simulate(sf.Simulator(scene.slice(1, 3), device="cpu"), 5, out=tmp_path / "part.usdc",
                           clip_frames=2, names=flame_names(1, 3), clip_set="shard_1").path)
    flame_keys = [k for k in part if any(f"/{n}" in k[0] for n in flame_names(1, 3)) and "Looks" not in k[0]]
    assert len(flame_keys) > 30 and any("xformOp:orient" in k[0] for k in flame_keys)
    assert [k for k in flame_keys if part[k] != whole[k]] == []


def test_bases_must_come_with_moving_flames_only(tmp_path):
    moving, still = sf.Simulator(carried(2), device="cpu"), sf.Simulator(sf.Scene.grid(2, cloth=CLOTH), device="cpu")
    for suffix in (".usda", ".npz"):
        with open_writer(tmp_path / f"m{suffix}", moving, 1) as writer:
            with pytest.raises(ParamError, match=r"bases: .*moving=True.*every frame needs"):
                writer.write(moving.positions(local=True))
            with pytest.raises(ParamError, match=r"bases: translation must be finite of shape \(2, 3\)"):
                writer.write(moving.positions(local=True), bases=(np.zeros((1, 3)), np.zeros((2, 4))))
            writer.write(moving.positions(local=True), bases=moving.base_poses())
        with open_writer(tmp_path / f"s{suffix}", still, 1) as writer:
            with pytest.raises(ParamError, match=r"bases: .*stand still"):
                writer.write(still.positions(local=True), bases=still.base_poses())
            writer.write(still.positions(local=True))
