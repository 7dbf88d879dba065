"""UsdWriter: what is read back through pxr equals what was written."""

from __future__ import annotations

import re
import zipfile
from pathlib import Path

import imageio.v3 as iio
import numpy as np
import pytest

pxr = pytest.importorskip("pxr")
from pxr import Ar, Sdf, Usd, UsdGeom, UsdShade  # noqa: E402

from silkflame_warp.core.look import Look  # noqa: E402
from silkflame_warp.core.params import Cloth, ParamError  # noqa: E402
from silkflame_warp.core.topology import Topology  # noqa: E402
from silkflame_warp.io.usd import UsdWriter  # noqa: E402
from silkflame_warp.textures import cloth_texture_path, load_texture  # noqa: E402

TOPO = Topology.build(Cloth(width=4, height=5, spacing=0.5))
OFFSETS = np.array([[0.0, 0.0, 0.0], [1.25, 0.5, -2.0], [100000.125, 0.0, 3.0]])
TEXTURES = np.array([3, 1, 3])
DT = 1.0 / 24.0
SUFFIXES = [".usda", ".usdc", ".usdz"]


def positions(frame: int) -> np.ndarray:
    """Distinct per flame and per frame: rest points plus a known displacement."""
    p = np.arange(TOPO.n_points)
    wave = np.stack([np.sin(p + frame), np.cos(0.5 * p * frame), p / TOPO.n_points], axis=1)
    scale = 0.01 * (frame + 1) * (np.arange(len(OFFSETS)) + 1)
    return (TOPO.rest_points + scale[:, None, None] * wave).astype(np.float32)


def open_usd(path, frame_dt=DT, names=None, clip_frames=None, **look):
    """A UsdWriter of OFFSETS on TOPO; ``look``: the Look's fields (default textures: TEXTURES)."""
    look.setdefault("textures", TEXTURES)
    return UsdWriter(path, TOPO, OFFSETS, Look(**look), frame_dt=frame_dt, names=names, clip_frames=clip_frames)


def write(path, frames=4, **kwargs):
    with open_usd(path, **kwargs) as writer:
        for f in range(frames):
            writer.write(positions(f))
    return writer.path


def mesh(stage, i, name=None):
    """Flame ``i``'s mesh (or the flame named ``name``), found by traversal."""
    meshes = {p.GetName(): UsdGeom.Mesh(p) for p in stage.Traverse()
              if p.IsA(UsdGeom.Mesh) and UsdGeom.PrimvarsAPI(p).HasPrimvar("silkflame:texture")}
    return meshes[name or f"flame_{i:04d}"]


def bound_material(stage, i):
    return UsdShade.MaterialBindingAPI(mesh(stage, i).GetPrim()).ComputeBoundMaterial()[0]


def source(shader_input):
    """(shader prim name, shader id, output name) feeding a UsdShade input."""
    src, output, _ = shader_input.GetConnectedSource()
    return src.GetPrim().GetName(), UsdShade.Shader(src.GetPrim()).GetIdAttr().Get(), output


def read_asset(asset: Sdf.AssetPath) -> np.ndarray:
    assert asset.resolvedPath, f"{asset.path} does not resolve"
    data = Ar.GetResolver().OpenAsset(Ar.ResolvedPath(asset.resolvedPath)).GetBuffer()
    return iio.imread(bytes(data), extension=".png")


@pytest.mark.parametrize("suffix", [*SUFFIXES, ".usd"])
def test_geometry_and_metadata_round_trip(tmp_path, suffix):
    path = write(tmp_path / f"flames{suffix}", frames=5)
    stage = Usd.Stage.Open(str(path))

    assert stage.GetDefaultPrim().GetPath() == Sdf.Path("/Flames")
    assert UsdGeom.GetStageUpAxis(stage) == UsdGeom.Tokens.y
    assert UsdGeom.GetStageMetersPerUnit(stage) == 1.0
    assert stage.GetTimeCodesPerSecond() == pytest.approx(24.0)
    assert stage.GetFramesPerSecond() == pytest.approx(24.0)
    assert (stage.GetStartTimeCode(), stage.GetEndTimeCode()) == (0.0, 4.0)

    for i, offset in enumerate(OFFSETS):
        (op,) = mesh(stage, i).GetOrderedXformOps()
        assert op.GetOpType() == UsdGeom.XformOp.TypeTranslate
        assert op.GetPrecision() == UsdGeom.XformOp.PrecisionDouble
        assert tuple(op.Get()) == tuple(offset)  # exact, including 100000.125

        m = mesh(stage, i)
        assert list(m.GetFaceVertexCountsAttr().Get()) == [4] * len(TOPO.faces)
        assert np.array_equal(m.GetFaceVertexIndicesAttr().Get(), TOPO.faces.ravel())
        assert m.GetSubdivisionSchemeAttr().Get() == UsdGeom.Tokens.none
        assert m.GetDoubleSidedAttr().Get() is True
        st = UsdGeom.PrimvarsAPI(m).GetPrimvar("st")
        assert st.GetTypeName() == Sdf.ValueTypeNames.TexCoord2fArray
        assert st.GetInterpolation() == UsdGeom.Tokens.vertex
        assert np.array_equal(st.Get(), TOPO.uvs)
        tex = UsdGeom.PrimvarsAPI(m).GetPrimvar("silkflame:texture")
        assert tex.GetInterpolation() == UsdGeom.Tokens.constant and tex.Get() == TEXTURES[i]

        assert m.GetPointsAttr().GetTimeSamples() == [0.0, 1.0, 2.0, 3.0, 4.0]
        for f in (0, 2, 4):
            expected = positions(f)[i]
            assert np.array_equal(np.asarray(m.GetPointsAttr().Get(f)), expected)
            extent = np.asarray(m.GetExtentAttr().Get(f))
            assert np.array_equal(extent, np.stack([expected.min(axis=0), expected.max(axis=0)]))
        assert not m.GetVelocitiesAttr().HasValue()  # none were given


def test_velocities_are_written(tmp_path):
    velocities = np.random.default_rng(1).normal(size=positions(0).shape).astype(np.float32)
    with open_usd(tmp_path / "v.usdc", textures=TEXTURES, frame_dt=DT) as writer:
        writer.write(positions(0), velocities)
        writer.write(positions(1), 2 * velocities)
    stage = Usd.Stage.Open(str(tmp_path / "v.usdc"))
    assert np.array_equal(mesh(stage, 1).GetVelocitiesAttr().Get(1), 2 * velocities[1])


@pytest.mark.parametrize("suffix", SUFFIXES)
def test_material_network(tmp_path, suffix):
    path = write(tmp_path / f"flames{suffix}", frames=1)
    stage = Usd.Stage.Open(str(path))
    looks = stage.GetPrimAtPath("/Flames/Looks")
    assert sorted(p.GetName() for p in looks.GetChildren()) == ["flame_texture_1", "flame_texture_3"]

    for i, texture_index in enumerate(TEXTURES):
        prim = mesh(stage, i).GetPrim()
        assert prim.HasAPI(UsdShade.MaterialBindingAPI)
        material = UsdShade.MaterialBindingAPI(prim).ComputeBoundMaterial()[0]
        assert material.GetPath() == Sdf.Path(f"/Flames/Looks/flame_texture_{texture_index}")

        surface = material.ComputeSurfaceSource()[0]
        assert surface.GetIdAttr().Get() == "UsdPreviewSurface"
        assert source(surface.GetInput("diffuseColor")) == ("Texture", "UsdUVTexture", "rgb")
        assert source(surface.GetInput("emissiveColor")) == ("Texture", "UsdUVTexture", "rgb")
        assert source(surface.GetInput("opacity")) == ("Texture", "UsdUVTexture", "a")
        assert surface.GetInput("opacityThreshold").Get() == 0.0

        texture = UsdShade.Shader(material.GetPrim().GetChild("Texture"))
        assert source(texture.GetInput("st")) == ("StReader", "UsdPrimvarReader_float2", "result")
        reader = UsdShade.Shader(material.GetPrim().GetChild("StReader"))
        assert reader.GetInput("varname").Get() == "st"
        assert texture.GetInput("wrapS").Get() == texture.GetInput("wrapT").Get() == "clamp"
        assert texture.GetInput("sourceColorSpace").Get() == "sRGB"
        asset = texture.GetInput("file").Get()
        assert asset.path.startswith("./") and asset.path.endswith(f"textures/flame_{texture_index}.png")
        assert np.array_equal(read_asset(asset), load_texture(int(texture_index)))

    if suffix == ".usdz":
        names = zipfile.ZipFile(path).namelist()
        assert names[0] == "flames.usdc"
        assert {"textures/flame_1.png", "textures/flame_3.png"} <= set(names)
        assert list(tmp_path.iterdir()) == [path]  # nothing beside the package
    else:
        assert sorted(p.name for p in tmp_path.iterdir()) == [path.name, f"{path.name}.assets"]


def test_texture_off_binds_the_cloth(tmp_path):
    stage = Usd.Stage.Open(str(write(tmp_path / "cloth.usda", frames=1, textured=False)))
    assert [p.GetName() for p in stage.GetPrimAtPath("/Flames/Looks").GetChildren()] == ["cloth"]
    for i in range(len(OFFSETS)):
        material = UsdShade.MaterialBindingAPI(mesh(stage, i).GetPrim()).ComputeBoundMaterial()[0]
        assert material.GetPath() == Sdf.Path("/Flames/Looks/cloth")
    file = stage.GetPrimAtPath("/Flames/Looks/cloth/Texture").GetAttribute("inputs:file").Get()
    assert np.array_equal(read_asset(file), load_texture(cloth_texture_path()))


def test_custom_names(tmp_path):
    names = ["left", "middle", "right"]
    stage = Usd.Stage.Open(str(write(tmp_path / "n.usda", frames=1, names=names)))
    assert np.array_equal(mesh(stage, 0, "right").GetPointsAttr().Get(0), positions(0)[2])
    for bad in (["a", "a", "b"], ["a", "b"], ["a", "1b", "c"], ["a", "b", "Looks"]):
        with pytest.raises(ParamError, match="names"):
            open_usd(tmp_path / "bad.usda", textures=TEXTURES, frame_dt=DT, names=bad)


def test_validators_catch_a_bad_stage(tmp_path, usd_problems):
    bare = tmp_path / "bare.usda"
    Usd.Stage.CreateNew(str(bare)).Save()
    assert usd_problems(bare)[0]  # no defaultPrim, upAxis, metersPerUnit


@pytest.mark.parametrize("suffix", SUFFIXES)
@pytest.mark.parametrize("options", [{}, {"textured": False}, {"sequencing": True, "clip_frames": 2}])
def test_usd_validation_passes(tmp_path, suffix, options, usd_problems):
    errors, _warnings = usd_problems(write(tmp_path / f"flames{suffix}", frames=3, **options))
    assert errors == []  # warnings are allowed (none are raised by usd-core 26.11)


def snapshot(folder):
    return {p.relative_to(folder): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.mark.parametrize("suffix", [".usda", ".usdz"])
def test_failure_leaves_previous_file_untouched(tmp_path, suffix):
    path = tmp_path / f"flames{suffix}"
    write(path, frames=2)
    before = snapshot(tmp_path)

    with pytest.raises(KeyError):
        with open_usd(path, textures=np.array([0, 0, 0]), frame_dt=DT) as writer:
            writer.write(positions(5))
            raise KeyError("simulation failed")
    assert snapshot(tmp_path) == before

    writer = open_usd(path, textures=TEXTURES, frame_dt=DT)
    writer.write(positions(7))
    writer.abort()
    assert snapshot(tmp_path) == before
    with pytest.raises(RuntimeError):
        writer.close()

    fresh = tmp_path / f"new{suffix}"
    with pytest.raises(KeyError):
        with open_usd(fresh, textures=TEXTURES, frame_dt=DT):
            raise KeyError("before any frame")
    assert snapshot(tmp_path) == before  # no file, no assets, no staging folder


def test_overwrite_replaces_file_and_assets(tmp_path):
    path = tmp_path / "flames.usda"
    write(path, frames=2, clip_frames=1)
    write(path, frames=1, textures=np.array([5, 5, 5]))
    stage = Usd.Stage.Open(str(path))
    assert np.array_equal(mesh(stage, 0).GetPointsAttr().Get(0), positions(0)[0])
    assert stage.GetEndTimeCode() == 0.0
    texture = next(UsdShade.Shader(p).GetInput("file").Get().resolvedPath for p in stage.Traverse()
                   if p.IsA(UsdShade.Shader) and UsdShade.Shader(p).GetInput("file"))
    assert Path(texture).name == "flame_5.png"
    files = sorted(p.relative_to(tmp_path) for p in tmp_path.rglob("*") if p.is_file())
    assert files == [Path("flames.usda"), Path(texture).relative_to(tmp_path)]  # the old clips and textures gone


def test_bad_arguments(tmp_path):
    kwargs = dict(textures=TEXTURES, frame_dt=DT)
    with pytest.raises(ParamError, match=r"'\.abc'.*\.usda, \.usdc, \.usd, \.usdz"):
        open_usd(tmp_path / "flames.abc", **kwargs)
    blocker = tmp_path / "file"
    blocker.write_text("not a directory")
    with pytest.raises(ParamError, match="cannot write") as info:
        open_usd(blocker / "flames.usda", **kwargs)
    assert "\n" not in str(info.value)
    with pytest.raises(ParamError, match="textures"):
        open_usd(tmp_path / "f.usda", textures=np.array([0, 8, 1]), frame_dt=DT)
    with pytest.raises(ParamError, match="frame_dt"):
        open_usd(tmp_path / "f.usda", textures=TEXTURES, frame_dt=0.0)
    with pytest.raises(ParamError, match="sequencing"):
        open_usd(tmp_path / "f.usda", sequencing=True, textured=False, **kwargs)
    with open_usd(tmp_path / "f.usda", **kwargs) as writer:
        with pytest.raises(ParamError, match="positions"):
            writer.write(positions(0)[:2])
        writer.write(positions(0))
    assert list(tmp_path.glob(".*")) == []  # every staging folder is gone


@pytest.mark.parametrize("suffix", [".usdc", ".usdz"])
def test_value_clips_read_back_across_boundaries(tmp_path, suffix):
    path = write(tmp_path / f"clipped{suffix}", frames=7, clip_frames=3)
    stage = Usd.Stage.Open(str(path))
    clips = Usd.ClipsAPI(stage.GetPrimAtPath("/Flames")).GetClips()["silkflame"]
    assert [p.path.rsplit("/", 1)[1] for p in clips["assetPaths"]] == [
        "clip_0000.usdc", "clip_0001.usdc", "clip_0002.usdc"]
    assert [tuple(a) for a in clips["active"]] == [(0, 0), (3, 1), (6, 2)]
    assert clips["primPath"] == "/Flames" and clips["manifestAssetPath"].path.endswith("manifest.usda")

    root_points = stage.GetRootLayer().GetAttributeAtPath(mesh(stage, 1).GetPointsAttr().GetPath())
    assert root_points is not None and not root_points.HasInfo("timeSamples")  # samples live in clips
    for i in range(len(OFFSETS)):
        m = mesh(stage, i)
        assert m.GetPointsAttr().GetTimeSamples() == [float(f) for f in range(7)]
        for f in range(7):
            expected = positions(f)[i]
            assert np.array_equal(np.asarray(m.GetPointsAttr().Get(f)), expected)
            assert np.array_equal(np.asarray(m.GetExtentAttr().Get(f))[1], expected.max(axis=0))
    assert stage.GetEndTimeCode() == 6.0


@pytest.mark.parametrize("encoding", ["st", "transform"])
def test_value_clips_hide_nothing_the_main_layer_shows(tmp_path, same_usd, encoding):
    """Clipped, a sequenced flame's cell is read at every frame (its default, what a read without a time
    gives, too) and velocities never written have no samples, as in one layer (lights off: their keys are
    cut at each clip)."""
    written = {}
    for name, clip_frames in (("plain", None), ("clipped", 3)):
        path = tmp_path / f"{name}.usdc"
        with open_usd(path, clip_frames=clip_frames, sequencing=True, sequence_encoding=encoding,
                      lights=False) as writer:
            for f in range(8):
                writer.write(positions(f))
        written[name] = path
    same_usd(written["clipped"], written["plain"])


@pytest.mark.parametrize("encoding", ["st", "transform"])
def test_sequencing_follows_the_rule(tmp_path, encoding, usd_problems):
    dt = 0.05  # SEQUENCE_RATE * dt = 0.5: the atlas cell moves on every second frame
    rest = np.broadcast_to(TOPO.rest_points, positions(0).shape).astype(np.float32)
    moves = [0.0, 0.5, 0.5, 0.52, 0.52]  # y shift per frame: frame 1 fast, 2 at rest, 3 slow
    path = tmp_path / "seq.usda"
    with open_usd(path, textures=TEXTURES, frame_dt=dt, sequencing=True, sequence_encoding=encoding) as writer:
        for shift in moves:
            writer.write(rest + np.float32([0.0, shift, 0.0]))
    stage = Usd.Stage.Open(str(path))
    height = TOPO.rest_points[:, 1].max() - TOPO.rest_points[:, 1].min()
    corners = [int(np.flatnonzero((TOPO.uvs == c).all(axis=1))[0]) for c in ([0, 0], [1, 1])]
    for i, name in enumerate(f"flame_{i:04d}" for i in range(len(OFFSETS))):
        material = bound_material(stage, i)
        assert material.GetPrim().GetName() == name  # the flame's own material
        texture = UsdShade.Shader(material.GetPrim().GetChild("Texture"))
        st = UsdGeom.PrimvarsAPI(mesh(stage, i)).GetPrimvar("st")
        if encoding == "transform":
            transform = UsdShade.Shader(material.GetPrim().GetChild("StTransform"))
            assert transform.GetIdAttr().Get() == "UsdTransform2d"
            assert source(texture.GetInput("st")) == ("StTransform", "UsdTransform2d", "result")
            assert source(transform.GetInput("in")) == ("StReader", "UsdPrimvarReader_float2", "result")
            assert np.array_equal(st.Get(), TOPO.uvs) and not st.ValueMightBeTimeVarying()
            scale = np.array(transform.GetInput("scale").Get())
        else:
            assert not material.GetPrim().GetChild("StTransform")
            assert source(texture.GetInput("st")) == ("StReader", "UsdPrimvarReader_float2", "result")
            assert st.GetAttr().GetTimeSamples() == [float(f) for f in range(len(moves))]
            assert np.array_equal(st.Get(Usd.TimeCode.Default()), st.Get(0))  # the first frame's cell
        atlas = read_asset(texture.GetInput("file").Get())
        h, w = atlas.shape[0] // 2, atlas.shape[1] // 4

        opacity = [texture.GetInput("scale").Get(f)[3] for f in range(len(moves))]
        speeds = [0.0] + [abs(b - a) / dt for a, b in zip(moves, moves[1:])]
        assert opacity == pytest.approx([1.0 / (1.0 + s / height) for s in speeds], rel=1e-5)
        assert opacity[1] < opacity[3] < opacity[2] == opacity[0] == 1.0
        primvar = UsdGeom.PrimvarsAPI(mesh(stage, i)).GetPrimvar("silkflame:opacity")
        assert primvar.GetInterpolation() == UsdGeom.Tokens.constant
        assert [primvar.Get(f)[0] for f in range(len(moves))] == pytest.approx(opacity, rel=1e-6)

        for f in range(len(moves)):
            cell = (TEXTURES[i] + f // 2) % 8
            row, column = divmod(cell, 4)
            if encoding == "transform":
                translation = np.array(transform.GetInput("translation").Get(f))
                lo, hi = translation, translation + scale
            else:
                uv = np.array(st.Get(f))
                lo, hi = uv[corners[0]], uv[corners[1]]
                np.testing.assert_allclose((uv - lo) / (hi - lo), TOPO.uvs, atol=1e-6)  # the cloth, scaled
            # st (0, 0) and (1, 1) land on the centres of the cell's bottom-left and top-right texels
            assert lo == pytest.approx([(column * w + 0.5) / (4 * w), ((1 - row) * h + 0.5) / (2 * h)])
            assert hi == pytest.approx([((column + 1) * w - 0.5) / (4 * w), ((2 - row) * h - 0.5) / (2 * h)])
            tile = atlas[row * h:(row + 1) * h, column * w:(column + 1) * w]
            assert np.array_equal(tile, load_texture(int(cell)))
    assert usd_problems(path)[0] == []


def test_sequencing_uses_given_velocities(tmp_path):
    path = tmp_path / "seqv.usdc"
    speed = np.array([0.0, 1.0, 10.0], dtype=np.float32)  # per flame, m/s
    velocities = np.zeros(positions(0).shape, np.float32)
    velocities[..., 0] = speed[:, None]
    with open_usd(path, textures=TEXTURES, frame_dt=DT, sequencing=True) as writer:
        writer.write(positions(0), velocities)
    stage = Usd.Stage.Open(str(path))
    height = float(np.ptp(TOPO.rest_points[:, 1]))
    got = [bound_material(stage, i).GetPrim().GetChild("Texture").GetAttribute("inputs:scale").Get(0)[3]
           for i in range(3)]
    assert got == pytest.approx(1.0 / (1.0 + speed / height), rel=1e-6)
    with pytest.raises(ParamError, match="sequence_encoding = 'uv'"):
        open_usd(tmp_path / "bad.usda", sequencing=True, sequence_encoding="uv")


def test_every_prim_name_is_unique_and_names_its_flame(tmp_path, usd_flames):
    colliders = ("sphere", "capsule")
    with open_usd(tmp_path / "names.usdc", colliders=colliders, ground=True) as writer:
        a = np.zeros((2, 3))
        writer.write(positions(0), colliders=(a, a + [0.0, 1.0, 0.0], np.ones(2)))
    stage = Usd.Stage.Open(str(writer.path))
    names = [p.GetName() for p in stage.Traverse() if p.IsA(UsdGeom.Imageable)]  # what becomes a DCC object
    assert len(names) == len(set(names)) == 3 + 3 + 6  # a DCC that flattens the hierarchy keeps them apart
    flames = usd_flames(stage)
    assert [m.GetPrim().GetName() for m, _ in flames] == [f"flame_{i:04d}" for i in range(3)]
    cache = UsdGeom.XformCache(0)
    for i, ((m, light), offset) in enumerate(zip(flames, OFFSETS)):
        assert light.GetPrim().GetName() == f"{m.GetPrim().GetName()}_light"
        assert light.GetPrim().GetParent() == m.GetPrim().GetParent()
        world = np.array(cache.GetLocalToWorldTransform(light.GetPrim()).ExtractTranslation())
        centroid = positions(0)[i].astype(np.float64).mean(axis=0)
        np.testing.assert_allclose(world - offset, centroid, rtol=0, atol=1e-5)
    with pytest.raises(ParamError, match="'a' and 'a_light'"):
        open_usd(tmp_path / "bad.usda", names=["a", "a_light", "b"])


def test_colliders_are_guides_and_the_ground_is_plain(tmp_path, usd_problems):
    offsets = np.array([[0.0, 0.0, 0.0], [6.0, 0.0, -4.0]])
    look = Look(textures=TEXTURES[:2], colliders=("sphere",), ground=True)
    with UsdWriter(tmp_path / "g.usda", TOPO, offsets, look, frame_dt=DT) as writer:
        writer.write(positions(0)[:2], colliders=(np.zeros((1, 3)), np.zeros((1, 3)), np.ones(1)))
    stage = Usd.Stage.Open(str(writer.path))
    gprims = [UsdGeom.Imageable(p) for p in stage.Traverse() if p.IsA(UsdGeom.Gprim)]
    guides = [g for g in gprims if g.ComputePurpose() == UsdGeom.Tokens.guide]
    assert [g.GetPrim().GetTypeName() for g in guides] == ["Sphere"]  # the collider, and only it
    (ground,) = [UsdGeom.Mesh(g.GetPrim()) for g in gprims if g.GetPrim().GetName() == "ground"]
    points = np.array(ground.GetPointsAttr().Get())
    assert np.all(points[:, 1] == 0.0) and ground.ComputePurpose() == UsdGeom.Tokens.default_
    margin = 2 * height_of(TOPO)
    assert points[:, 0].min() == -margin and points[:, 0].max() == 6.0 + margin
    assert points[:, 2].min() == -4.0 - margin and points[:, 2].max() == margin
    a, b, c = points[:3]
    assert np.cross(b - a, c - b)[1] > 0  # faces up
    material = UsdShade.MaterialBindingAPI(ground.GetPrim()).ComputeBoundMaterial()[0]
    surface = material.ComputeSurfaceSource()[0]
    assert surface.GetIdAttr().Get() == "UsdPreviewSurface"
    colour = np.array(surface.GetInput("diffuseColor").Get())
    assert not surface.GetInput("diffuseColor").HasConnectedSource() and 0.2 < colour.min() <= colour.max() < 0.9
    assert usd_problems(writer.path)[0] == []
    plain = Usd.Stage.Open(str(write(tmp_path / "none.usda", frames=1)))
    assert not [p for p in plain.Traverse() if p.GetName() == "ground"]


def height_of(topology):
    return float(np.ptp(topology.rest_points[:, 1]))


def texture_paths(path: Path) -> list[str]:
    """The layer-relative texture file of every UsdUVTexture in the file at ``path``."""
    stage = Usd.Stage.Open(str(path))
    return [UsdShade.Shader(p).GetInput("file").Get().path for p in stage.Traverse()
            if p.IsA(UsdShade.Shader) and UsdShade.Shader(p).GetInput("file")]


def test_the_usd_page_shows_the_texture_path_an_export_writes(tmp_path):
    """docs/usd.md's ``file = ./<file>.assets/export_<id>/textures/flame_3.png``, read as a pattern."""
    page = (Path(__file__).resolve().parents[1] / "docs" / "usd.md").read_text(encoding="utf-8")
    (shown,) = re.findall(r"file = (\S+)", page)
    pattern = re.escape(shown).replace("<file>", "flames\\.usda").replace("<id>", "[a-z0-9_]{8}")
    paths = texture_paths(write(tmp_path / "flames.usda", frames=1))
    assert any(re.fullmatch(pattern, p) for p in paths), (pattern, paths)


def as_older_layout(path: Path) -> Path:
    """Turn the .usda export at ``path`` into one of the layout before export folders: its textures
    and clips in the ``textures`` and ``clips`` folders every export of the file shared, no export id."""
    assets = path.parent / f"{path.name}.assets"
    (export,) = assets.iterdir()
    for folder in export.iterdir():
        folder.rename(assets / folder.name)
    export.rmdir()
    layer = Sdf.Layer.OpenAsAnonymous(str(path))
    layer.customLayerData = {}
    path.write_text(layer.ExportToString().replace(f"{export.name}/", ""), encoding="utf-8")
    return assets


def test_the_older_layouts_asset_folders_go_once_nothing_refers_to_them(tmp_path):
    """``<file>.assets/textures`` and ``.../clips`` stay while the file there is of that layout, and
    go with the first export that replaces it; anything else in the assets folder stays."""
    from pxr import UsdUtils

    from silkflame_warp.io.publish import StagingDir
    from silkflame_warp.io.usd import LEGACY_ASSET_FOLDERS, _export_ids

    path = tmp_path / "flames.usda"
    assets = as_older_layout(write(path, frames=3, clip_frames=2))
    (assets / "notes.txt").write_text("the user's")
    assert sorted(p.name for p in assets.iterdir()) == ["clips", "notes.txt", "textures"]
    assert UsdUtils.ComputeAllDependencies(str(path))[2] == []  # it composes, from the shared folders
    assert all(p.startswith("./flames.usda.assets/textures/") for p in texture_paths(path))

    staging = StagingDir(path, assets.name, referenced=_export_ids, legacy=LEGACY_ASSET_FOLDERS)
    staging.sweep()  # the file there still refers to them
    staging.discard()
    assert sorted(p.name for p in assets.iterdir()) == ["clips", "notes.txt", "textures"]

    write(path, frames=2)
    assert sorted(p.name for p in assets.iterdir() if not p.name.startswith("export_")) == ["notes.txt"]
    assert len(list(assets.glob("export_*"))) == 1
    assert UsdUtils.ComputeAllDependencies(str(path))[2] == []
