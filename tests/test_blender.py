"""The exported USD as Blender sees it: imported with Blender itself, compared with the simulator.

Blender runs in its own process: a ``blender`` executable or a Python 3.11 with the ``bpy`` wheel
(``pip install "bpy==4.5.*"``), named by ``SILKFLAME_BLENDER`` or found as
:func:`silkflame_warp.io.blender.find_blender` finds it. Without one these tests are skipped.
Blender runs three times in all: twice through ``silkflame blender-import`` (the torch, and a torch
carried and turned), once to probe every file.
"""

from __future__ import annotations

import dataclasses
import json
import subprocess
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

pxr = pytest.importorskip("pxr")
from pxr import Usd, UsdGeom  # noqa: E402

import silkflame_warp as sf  # noqa: E402
from silkflame_warp import Scene, Simulator  # noqa: E402
from silkflame_warp.app.cli import main  # noqa: E402
from silkflame_warp.core.transforms import quat_rotate  # noqa: E402
from silkflame_warp.io.blender import SCRIPT, blender_command, blender_keys, find_blender  # noqa: E402
from silkflame_warp.io.usd_lights import LIGHT_TOLERANCE  # noqa: E402
from silkflame_warp.io.usd_looks import ATLAS_COLUMNS, SEQUENCE_RATE  # noqa: E402
from silkflame_warp.pipeline.export import open_writer, write_frame  # noqa: E402
from silkflame_warp.textures import N_FLAME_TEXTURES  # noqa: E402

FRAMES = 24
CHECKED = [0, 7, 15, 24]
PROBE = Path(__file__).with_name("blender_probe.py")
SCENES = {  # job name: (scene, file suffix)
    "torch": ("torch", ".usdc"),
    "torch_usdz": ("torch", ".usdz"),
    "variety": ("variety", ".usdc"),
    "hearth": ("hearth", ".usdc"),
    "colliders": ("torch_sphere", ".usda"),
    "sequenced": ("variety", ".usdc"),
    "carried": ("torch", ".usdc"),
}
CARRY = sf.Motion(path=[[0.0, 0, 0, 0], [0.06, 3.0, 0.5, 1.0], [0.12, 0.0, 1.0, 2.0], [0.18, -3.0, 0.5, 1.0],
                         [0.24, 0.0, 0.0, 0.0]],
                   rotate=[[0.0, 0, 0, 0], [0.12, 25.0, 90.0, -10.0], [0.24, 0.0, 180.0, 0.0]], interp="smooth")
"""The carried torch: swung through a loop, turned half round about Y and tilted on the way."""


def to_blender(points):
    """USD Y-up world coordinates as Blender's Z-up world coordinates (its importer turns the stage)."""
    points = np.asarray(points, dtype=np.float64)
    return np.stack([points[..., 0], -points[..., 2], points[..., 1]], axis=-1)


@pytest.fixture(scope="module")
def blender():
    exe = find_blender()
    if exe is None:
        pytest.skip("no Blender: set SILKFLAME_BLENDER to a blender executable or a Python with bpy==4.5.*")
    return exe


@dataclasses.dataclass
class Export:
    path: Path
    scene: Scene
    world: list  # per frame, (n_flames, n_points, 3) world positions as simulated


def export(folder: Path, name: str) -> Export:
    scene_name, suffix = SCENES[name]
    scene = Scene.load(scene_name)
    if name == "sequenced":
        scene = dataclasses.replace(scene, sequencing=True)
    if name == "carried":  # drag on, so the silk trails
        scene = dataclasses.replace(scene, motion=CARRY, orient=[10.0, 0.0, 0.0],
                                    params=dataclasses.replace(scene.params, drag=0.5))
    sim = Simulator(scene, device="cpu")
    path = folder / f"{name}{suffix}"
    writer = open_writer(path, sim, FRAMES + 1)
    world = []
    for frame in range(FRAMES + 1):
        if frame:
            sim.step(1)
        write_frame(writer, sim)
        translation, rotation = sim.base_poses()  # still flames: their offsets, unturned
        world.append(translation[:, None, :] + quat_rotate(rotation[:, None, :], sim.positions(local=True)))
    writer.close()
    return Export(path, scene, world)


@pytest.fixture(scope="module")
def seen(blender, tmp_path_factory):
    """Every export, and what Blender saw of it: ``(exports, results)``."""
    folder = tmp_path_factory.mktemp("blender")
    exports = {name: export(folder, name) for name in SCENES}
    # the import helper, end to end: the command line writes a .blend for the torch
    for name in ("torch", "carried"):
        assert main(["blender-import", str(exports[name].path), "--out", str(folder / f"{name}.blend"),
                     "--blender", blender]) == 0
    jobs = [{"name": name, "usd": str(e.path), "frames": CHECKED} for name, e in exports.items()]
    jobs.append({"name": "colliders_guides", "usd": str(exports["colliders"].path), "frames": [0],
                 "options": {"import_guide": True}})
    for name in ("hearth", "sequenced"):
        keys = folder / f"{name}.keys.json"
        keys.write_text(json.dumps(blender_keys(exports[name].path)))
        jobs.append({"name": f"{name}_helper", "usd": str(exports[name].path), "keys": str(keys), "frames": CHECKED})
    jobs.append({"name": "carried_blend", "blend": str(folder / "carried.blend"), "frames": CHECKED})
    jobs.append({"name": "torch_blend", "blend": str(folder / "torch.blend"), "frames": CHECKED,
                 "render": {"out": str(folder / "torch.png"), "size": [48, 64], "samples": 8, "frame": FRAMES,
                            "camera": [0.0, -30.0, 5.5], "lens": 50.0}})
    jobs_path, result_path = folder / "jobs.json", folder / "result.json"
    jobs_path.write_text(json.dumps({"script": str(SCRIPT), "jobs": jobs}))
    command = blender_command(blender, str(jobs_path), str(result_path))
    command[command.index(str(SCRIPT))] = str(PROBE)
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:] + done.stdout[-3000:]
    return exports, json.loads(result_path.read_text()), folder


def flame_names(e: Export) -> list[str]:
    return [f"flame_{i:04d}" for i in range(e.scene.n_flames)]


@pytest.mark.parametrize("name", list(SCENES))
def test_vertices_move_and_match_the_simulation(seen, name):
    exports, results, _ = seen
    e, got = exports[name], results[name]
    for i, flame in enumerate(flame_names(e)):
        assert got["objects"][flame]["modifiers"] == ["MESH_SEQUENCE_CACHE"]
        for frame in CHECKED:
            vertices = np.array(got["frames"][str(frame)]["meshes"][flame]["vertices"])
            np.testing.assert_allclose(vertices, to_blender(e.world[frame][i]), rtol=0, atol=2e-5)
        moved = np.abs(np.array(got["frames"][str(FRAMES)]["meshes"][flame]["vertices"])
                       - np.array(got["frames"]["0"]["meshes"][flame]["vertices"])).max()
        assert moved > 0.01, f"{flame} does not move in Blender"


@pytest.mark.parametrize("name", list(SCENES))
def test_uvs_image_and_alpha_for_every_flame(seen, name):
    exports, results, _ = seen
    e, got = exports[name], results[name]
    stage = Usd.Stage.Open(str(e.path))
    meshes = {p.GetName(): UsdGeom.Mesh(p) for p in stage.Traverse() if p.IsA(UsdGeom.Mesh)}
    for flame in flame_names(e):
        st = UsdGeom.PrimvarsAPI(meshes[flame]).GetPrimvar("st")
        for frame in CHECKED:
            uv = np.array(got["frames"][str(frame)]["meshes"][flame]["uv"])
            np.testing.assert_allclose(uv, np.array(st.Get(frame)), rtol=0, atol=1e-6)
        (material,) = got["objects"][flame]["materials"]
        (image,) = material["images"]
        assert image["loaded"] and image["channels"] == 4
        assert image["size"] == ([256 * ATLAS_COLUMNS, 512 * 2] if e.scene.sequencing else [256, 512])
        if name != "torch_usdz":  # a .usdz's images are unpacked where Blender chooses
            expected = "atlas.png" if e.scene.sequencing else f"flame_{e.scene.textures[int(flame[-4:])]}.png"
            assert Path(image["file"]).name == expected and Path(image["file"]).is_file()
        for socket in ("base_color", "emission", "alpha"):
            feeding = [(kind, output) for kind, _, output, _ in material[socket]]
            assert ("ShaderNodeTexImage", "Alpha" if socket == "alpha" else "Color") in feeding, socket


def test_a_carried_torch_imported_with_the_helper_is_where_the_usd_puts_it(seen):
    """``silkflame blender-import`` of a moving flame: Blender reads the base's time-sampled translate and
    orient into the objects' transforms (a Transform Cache constraint), so the vertices are where USD's
    own composition of the xform ops puts them, frame by frame."""
    exports, results, _ = seen
    e, got = exports["carried"], results["carried_blend"]
    stage = Usd.Stage.Open(str(e.path))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/Flames/flame_0000"))
    assert [op.GetOpName() for op in mesh.GetOrderedXformOps()] == ["xformOp:translate", "xformOp:orient"]
    for name in ("flame_0000", "flame_0000_light"):
        assert got["objects"][name]["constraints"] == ["TRANSFORM_CACHE"]
    for frame in CHECKED:
        matrix = np.array(mesh.ComputeLocalToWorldTransform(Usd.TimeCode(frame)))  # row vectors: p M
        usd = np.array(mesh.GetPointsAttr().Get(frame), dtype=np.float64) @ matrix[:3, :3] + matrix[3, :3]
        vertices = np.array(got["frames"][str(frame)]["meshes"]["flame_0000"]["vertices"])
        np.testing.assert_allclose(vertices, to_blender(usd), rtol=0, atol=1e-5)
    base = [np.array(got["frames"][str(f)]["meshes"]["flame_0000"]["vertices"])[:10].mean(axis=0) for f in CHECKED]
    assert np.linalg.norm(base[1] - base[0]) > 1.0  # carried, not left standing


def test_the_atlas_cell_follows_the_sequence(seen):
    exports, results, _ = seen
    e, got = exports["sequenced"], results["sequenced"]
    rows = N_FLAME_TEXTURES // ATLAS_COLUMNS
    for i, flame in enumerate(flame_names(e)):
        cells = []
        for frame in CHECKED:
            uv = np.array(got["frames"][str(frame)]["meshes"][flame]["uv"])
            column = np.floor(uv[:, 0] * ATLAS_COLUMNS)
            row = rows - 1 - np.floor(uv[:, 1] * rows)  # from the top of the image
            assert np.ptp(column) == np.ptp(row) == 0  # inside one cell
            cells.append(int(row[0] * ATLAS_COLUMNS + column[0]))
        expected = [(e.scene.textures[i] + int(f * e.scene.frame_dt * SEQUENCE_RATE + 1e-9)) % N_FLAME_TEXTURES
                    for f in CHECKED]
        assert cells == expected and len(set(cells)) == 3


@pytest.mark.parametrize("name", list(SCENES))
def test_lights_follow_the_flames_and_every_name_is_unique(seen, name):
    exports, results, _ = seen
    e, got = exports[name], results[name]
    stage = Usd.Stage.Open(str(e.path))
    usd_names = {p.GetName() for p in stage.Traverse() if p.IsA(UsdGeom.Imageable) and
                 UsdGeom.Imageable(p).ComputePurpose() != UsdGeom.Tokens.guide}
    assert set(got["objects"]) == usd_names  # one object per prim, each under its own name (no ".001")
    for i, flame in enumerate(flame_names(e)):
        light = f"{flame}_light"
        assert got["objects"][light]["type"] == "LIGHT"
        for frame in CHECKED:
            seen_light = got["frames"][str(frame)]["lights"][light]
            assert seen_light["type"] == "POINT"
            np.testing.assert_allclose(seen_light["position"], to_blender(e.world[frame][i].mean(axis=0)),
                                       rtol=0, atol=LIGHT_TOLERANCE["light_translate"] + 1e-4)  # USD's key reduction


def test_colliders_are_guides_and_the_ground_is_there(seen):
    exports, results, _ = seen
    plain, guides = results["colliders"], results["colliders_guides"]
    assert "collider_00" not in plain["objects"]  # a guide: not imported unless asked for
    assert guides["objects"]["collider_00"]["type"] == "MESH"
    for got in (plain, results["hearth"]):
        ground = np.array(got["frames"]["0"]["meshes"]["ground"]["vertices"])
        assert np.abs(ground[:, 2]).max() < 1e-5 and np.ptp(ground[:, 0]) > 20.0  # Y = 0 in USD
        (material,) = got["objects"]["ground"]["materials"]
        assert material["base_color"] == [] and material["images"] == []  # a plain colour


@pytest.mark.parametrize("name", ["hearth_helper", "torch_blend"])
def test_the_import_helper_keys_lights_and_fps(seen, name):
    exports, results, _ = seen
    e = exports[name.split("_")[0]]
    got, plain = results[name], results[name.split("_")[0]]
    assert got["fps"] == pytest.approx(1.0 / e.scene.frame_dt) and plain["fps"] == 24.0  # Blender's default
    assert got["frame_range"] == [0, FRAMES]
    keys = blender_keys(e.path)
    assert keys["fps"] == pytest.approx(100.0)
    for flame in flame_names(e):
        light = keys["lights"][f"{flame}_light"]
        assert got["objects"][f"{flame}_light"]["keys"] == {
            f"{path}[{i}]": [FRAMES + 1, ["LINEAR"]] for path, n in (("energy", 1), ("color", 3)) for i in range(n)}
        assert plain["objects"][f"{flame}_light"]["keys"] == {}
        intensity, colour = np.array(light["intensity"]), np.array(light["color"])
        assert light["frames"] == list(range(FRAMES + 1))
        assert np.ptp(intensity) > 0.01 * intensity.max()  # worth keying: it changes
        watts = plain["frames"]["0"]["lights"][f"{flame}_light"]["energy"] / intensity[0]  # Blender's own rule
        for frame in CHECKED:
            lit = got["frames"][str(frame)]["lights"][f"{flame}_light"]
            assert lit["energy"] == pytest.approx(watts * intensity[frame], rel=1e-5)
            np.testing.assert_allclose(lit["color"], colour[frame], rtol=1e-5)
            before = plain["frames"][str(frame)]["lights"][f"{flame}_light"]
            assert before["energy"] == plain["frames"]["0"]["lights"][f"{flame}_light"]["energy"]  # unkeyed


def test_the_import_helper_wires_heat_and_opacity(seen):
    _, results, _ = seen
    hearth, sequenced = results["hearth_helper"], results["sequenced_helper"]
    for got, tint, fades in ((hearth, ["displayColor"], {"displayOpacity"}), (sequenced, [], {"silkflame:opacity"})):
        assert got["done"]["wired_materials"]
        flames = [o for n, o in got["objects"].items() if n.startswith("flame") and o["type"] == "MESH"]
        for flame in flames:
            (material,) = flame["materials"]
            assert set(attributes(material, "alpha")) == fades
            assert attributes(material, "base_color") == attributes(material, "emission") == tint
            assert fades <= set(flame["attributes"])


def attributes(material, socket):
    """The attributes (Attribute nodes) that feed a material's socket."""
    return [name for kind, _, _, name in material[socket] if kind == "ShaderNodeAttribute"]


def test_cycles_render_of_the_torch(seen):
    exports, results, folder = seen
    image = iio.imread(folder / "torch.png").astype(np.float64) / 255.0
    assert image.shape == (64, 48, 4)
    alpha = image[..., 3]
    (x0, y0), (x1, y1) = np.min(results["torch_blend"]["render"]["projected"], axis=0), \
        np.max(results["torch_blend"]["render"]["projected"], axis=0)
    card = np.zeros_like(alpha, dtype=bool)
    card[int(np.ceil(y0)):int(y1), int(np.ceil(x0)):int(x1)] = True
    assert card.sum() > 200, "the flame is too small in the picture to judge"
    assert alpha[~card].max() < 0.05  # nothing outside the flame's card
    flame = alpha > 0.1
    assert 0.2 < flame[card].mean() < 0.9  # not a solid card: the texture's alpha cuts the flame out
    partial = (alpha > 0.05) & (alpha < 0.95)
    assert partial[card].mean() > 0.05  # soft, partly transparent edges
    rgb = image[..., :3][flame]
    red, green, blue = rgb.mean(axis=0)
    assert red > green > blue and red > 0.3  # warm


def test_blender_import_errors_are_one_line_and_leave_nothing(tmp_path, monkeypatch, capsys):
    usd = export(tmp_path, "torch").path
    assert main(["blender-import", str(tmp_path / "missing.usdc")]) == 2
    assert "no such file" in capsys.readouterr().err
    assert main(["blender-import", str(usd), "-o", str(tmp_path / "out.txt")]) == 2
    assert "must end in .blend" in capsys.readouterr().err
    monkeypatch.setenv("SILKFLAME_BLENDER", str(tmp_path / "nowhere" / "blender"))
    assert main(["blender-import", str(usd)]) == 2
    assert "SILKFLAME_BLENDER" in capsys.readouterr().err
    monkeypatch.delenv("SILKFLAME_BLENDER")
    monkeypatch.setenv("PATH", str(tmp_path))
    if find_blender() is None:  # this Python has no bpy
        assert main(["blender-import", str(usd)]) == 2
        err = capsys.readouterr().err
        assert "no Blender found" in err and "silkflame-warp[dcc]" in err and err.count("\n") == 1
    failing = tmp_path / "blender"
    failing.write_text("#!/bin/sh\necho 'Error: cannot open display' >&2\nexit 3\n")
    failing.chmod(0o755)
    before = sorted(p.name for p in tmp_path.iterdir())
    assert main(["blender-import", str(usd), "--blender", str(failing)]) == 2
    err = capsys.readouterr().err
    assert "failed (exit 3): Error: cannot open display" in err and err.count("\n") == 1
    assert sorted(p.name for p in tmp_path.iterdir()) == before  # no .blend, nothing half-written


LAYOUT = Path(__file__).with_name("blender_layout.py")
LAYOUT_FRAMES = [1, 8, 16, 23]
"""Frames of the layout checked: the shot's last, 24, is 95.8 simulated frames in, where the flame stands between
its last frame before the end and the next, held at the end, so short of its prim by the blend of the two."""


@pytest.fixture(scope="module")
def layout(blender, tmp_path_factory):
    """A layout made in Blender (an animated empty and a mesh) and exported by Blender's own USD exporter, read by
    silkflame through [emit] (a flame at the empty), written as a layer over the shot with the stage that composes
    both, and that stage imported back with ``silkflame blender-import``: (folder, the empty's world matrices by
    frame, what Blender sees of the import)."""
    folder = tmp_path_factory.mktemp("layout")
    command = blender_command(blender, str(folder))
    command[command.index(str(SCRIPT))] = str(LAYOUT)
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:] + done.stdout[-3000:]
    (folder / "fire.toml").write_text('[cloth]\nwidth = 4\nheight = 5\nspacing = 0.1\n\n[emit]\nstage = "shot.usda"\n'
                                      'prims = ["/root/Torch"]\nfollow = true\n')
    assert main(["run", str(folder / "fire.toml"), "--device", "cpu", "--out", str(folder / "fire.usdc"), "--over",
                 "--compose", str(folder / "shot_with_fire.usda")]) == 0
    assert main(["blender-import", str(folder / "shot_with_fire.usda"), "--out", str(folder / "shot.blend"),
                 "--blender", blender]) == 0
    jobs = {"script": str(SCRIPT), "jobs": [{"name": "layout", "blend": str(folder / "shot.blend"),
                                             "frames": LAYOUT_FRAMES}]}
    (folder / "jobs.json").write_text(json.dumps(jobs))
    command = blender_command(blender, str(folder / "jobs.json"), str(folder / "result.json"))
    command[command.index(str(SCRIPT))] = str(PROBE)
    done = subprocess.run(command, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-3000:] + done.stdout[-3000:]
    empty = {int(f): np.array(m) for f, m in json.loads((folder / "empty.json").read_text()).items()}
    return folder, empty, json.loads((folder / "result.json").read_text())["layout"]


def test_flames_placed_from_a_blender_layout_follow_its_empty_back_in_blender(layout):
    """Blender's export of an animated empty, read through [emit] and written over the shot, imported back: the
    flame is the empty's child, and at every sampled frame its vertices are its own points (the USD's, in the
    flame's frame) placed by the empty's world matrix in the scene it was made in."""
    folder, empty, got = layout
    assert got["objects"]["flame_0000"]["parent"] == "Torch" and got["objects"]["flame_0000_light"]["parent"] == "Torch"
    assert got["frame_range"] == [1, 24] and got["fps"] == 24
    stage = Usd.Stage.Open(str(folder / "shot_with_fire.usda"))
    mesh = UsdGeom.Mesh(stage.GetPrimAtPath("/root/Torch/flame_0000"))
    bases = []
    for frame in LAYOUT_FRAMES:
        local = np.array(mesh.GetPointsAttr().Get(frame), dtype=np.float64)
        expected = local @ empty[frame][:3, :3].T + empty[frame][:3, 3]
        vertices = np.array(got["frames"][str(frame)]["meshes"]["flame_0000"]["vertices"])
        np.testing.assert_allclose(vertices, expected, rtol=0, atol=1e-4, err_msg=f"frame {frame}")
        bases.append(empty[frame][:3, 3])
    assert np.linalg.norm(bases[-1] - bases[0]) > 2.0  # carried across the scene
