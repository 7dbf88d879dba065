"""The materials of a USD export: the flame textures copied beside the file, one UsdPreviewSurface
network per texture (or per flame with sequencing), and the sequencing atlas with each flame's
animated cell and opacity. :mod:`silkflame_warp.io.usd` describes what is written."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdShade, Vt

from ..core.look import GROUND_ALBEDO
from ..core.params import ParamError
from ..textures import N_FLAME_TEXTURES, cloth_texture_path, flame_texture_path, load_texture

__all__ = ["ATLAS_COLUMNS", "SEQUENCE_ENCODINGS", "SEQUENCE_RATE", "Atlas", "Looks"]

SEQUENCE_ENCODINGS = ("st", "transform")
"""Texture sequencing: how the atlas cell is written (see :mod:`silkflame_warp.io.usd`)."""
SEQUENCE_RATE = 10.0
"""Texture sequencing: flame textures shown per second."""
ATLAS_COLUMNS = 4
"""Texture sequencing: atlas cells across (the eight textures make a 4 x 2 atlas)."""

_Asset = Callable[..., tuple[Path, str]]
"""``asset(*parts)``: the staging path and the layer-relative path of a file in the export's assets."""


class Looks:
    """The materials of one export and, with sequencing, each flame's cell and opacity per frame.

    Args:
        textures: ``(n_flames,)`` int64 texture index of each flame.
        textured: ``False``: one material with the cloth texture.
        sequencing: Animate each flame's texture cell and opacity; needs ``textured``.
        encoding: How sequencing selects the cell, one of :data:`SEQUENCE_ENCODINGS`.
        frame_dt: Seconds per frame.
        reference_speed: ``s_ref`` of the sequencing opacity, m/s.

    Raises:
        ParamError: Sequencing without textures, or an unknown encoding.
    """

    def __init__(self, textures: np.ndarray, textured: bool, sequencing: bool, encoding: str, frame_dt: float,
                 reference_speed: float) -> None:
        if sequencing and not textured:
            raise ParamError("sequencing = True needs textured = True: it animates the flame textures")
        if encoding not in SEQUENCE_ENCODINGS:
            raise ParamError(f"sequence_encoding = {encoding!r}: must be one of "
                             f"{', '.join(map(repr, SEQUENCE_ENCODINGS))}")
        self.textures, self.textured, self.sequencing, self.encoding = textures, textured, bool(sequencing), encoding
        self._frame_dt, self._reference_speed = frame_dt, reference_speed
        self._atlas: Atlas | None = None
        self._cell_st: list | None = None  # sequencing with encoding "st": the cloth's st in every cell

    def define(self, stage: Usd.Stage, looks: Sdf.Path, names: list[str], uvs: np.ndarray,
               asset: _Asset) -> list[UsdShade.Material]:
        """Write the textures (or the atlas) and define the materials under ``looks``.

        Returns:
            Each flame's material, in the order of ``names``.
        """
        if self.sequencing:
            file = self._write_atlas(asset)
            first, layer = self._define_material(stage, looks.AppendChild(names[0]), file), stage.GetRootLayer()
            with Sdf.ChangeBlock():  # the others copies of the first, recomposed once (UsdWriter._copy_flames)
                for name in names[1:]:
                    Sdf.CopySpec(layer, first.GetPath(), layer, looks.AppendChild(name))
            copies = [UsdShade.Material(stage.GetPrimAtPath(looks.AppendChild(name))) for name in names[1:]]
            materials = [first, *copies]
            self.use_atlas(self._atlas, uvs)
            return materials
        if self.textured:
            used = {k: self._define_material(stage, looks.AppendChild(f"flame_texture_{k}"),
                                             _copy_texture(asset, flame_texture_path(k)))
                    for k in sorted(set(self.textures.tolist()))}
            return [used[k] for k in self.textures.tolist()]
        cloth = self._define_material(stage, looks.AppendChild("cloth"), _copy_texture(asset, cloth_texture_path()))
        return [cloth] * len(names)

    @property
    def atlas(self) -> Atlas | None:
        """The sequencing atlas's cells (after :meth:`define`; None without sequencing)."""
        return self._atlas

    def use_atlas(self, atlas: Atlas, uvs: np.ndarray) -> None:
        """Sample the cells of ``atlas`` (another :class:`Looks`'s, which wrote it): for the frames of a
        part of an export's flames."""
        self._atlas = atlas
        self._cell_st = atlas.cell_st(uvs) if self.encoding == "st" else None

    def st(self, uvs: np.ndarray, texture: int) -> Vt.Vec2fArray:
        """A flame's ``primvars:st`` value: the cloth's UVs, or with encoding ``"st"`` its first cell's."""
        if self._cell_st is not None:
            return self._cell_st[texture]
        return Vt.Vec2fArray.FromNumpy(np.ascontiguousarray(uvs, dtype=np.float32))

    def animate(self, primvars: UsdGeom.PrimvarsAPI, st: UsdGeom.Primvar,
                material: UsdShade.Material) -> dict[str, Sdf.Path]:
        """The flame's attributes that sequencing samples every frame (none without sequencing): its
        cell (``st`` or ``translation``), its texture's ``opacity`` scale and ``silkflame_opacity``."""
        if not self.sequencing:
            return {}
        look = material.GetPath()
        animated = {}
        if self.encoding == "st":
            animated["st"] = st.GetAttr().GetPath()
        else:
            animated["translation"] = look.AppendChild("StTransform").AppendProperty("inputs:translation")
        animated["opacity"] = look.AppendChild("Texture").AppendProperty("inputs:scale")
        animated["silkflame_opacity"] = primvars.CreatePrimvar(
            "silkflame:opacity", Sdf.ValueTypeNames.FloatArray, UsdGeom.Tokens.constant).GetAttr().GetPath()
        return animated

    def write(self, layer: Sdf.Layer, frame: int, animated: list[dict[str, Sdf.Path]], speed: np.ndarray) -> None:
        """Sample every flame's cell and opacity at ``frame`` (sequencing only).

        Args:
            layer: The layer that takes the samples.
            frame: The time code.
            animated: Per flame, the attributes :meth:`animate` gave.
            speed: ``(n_flames,)`` mean point speed this frame, m/s.
        """
        step = int(frame * self._frame_dt * SEQUENCE_RATE + 1e-9)
        cells = (self.textures + step) % N_FLAME_TEXTURES
        opacity = 1.0 / (1.0 + speed / self._reference_speed)
        for attrs, cell, alpha in zip(animated, cells.tolist(), opacity.tolist()):
            if self._cell_st is not None:
                layer.SetTimeSample(attrs["st"], frame, self._cell_st[cell])
            else:
                layer.SetTimeSample(attrs["translation"], frame, Gf.Vec2f(*self._atlas.translation(cell)))
            layer.SetTimeSample(attrs["opacity"], frame, Gf.Vec4f(1.0, 1.0, 1.0, alpha))
            layer.SetTimeSample(attrs["silkflame_opacity"], frame, Vt.FloatArray([alpha]))

    @staticmethod
    def define_ground(stage: Usd.Stage, path: Sdf.Path) -> UsdShade.Material:
        """The ground's material at ``path``: a plain rough UsdPreviewSurface of the ground colour."""
        material = UsdShade.Material.Define(stage, path)
        surface = UsdShade.Shader.Define(stage, material.GetPath().AppendChild("Surface"))
        surface.CreateIdAttr("UsdPreviewSurface")
        surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*GROUND_ALBEDO))
        surface.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(1.0)
        material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
        return material

    def _write_atlas(self, asset: _Asset) -> str:
        import imageio.v3 as iio

        images = [load_texture(k) for k in range(N_FLAME_TEXTURES)]
        self._atlas = Atlas(images[0].shape[1], images[0].shape[0])
        dest, relative = asset("textures", "atlas.png")
        dest.parent.mkdir(parents=True, exist_ok=True)
        iio.imwrite(dest, self._atlas.tile(images))
        return relative

    def _define_material(self, stage: Usd.Stage, path: Sdf.Path, file: str) -> UsdShade.Material:
        """The network every material is: st reader (then, sequencing by transform, the cell's
        UsdTransform2d), texture, and a UsdPreviewSurface whose colour and opacity it drives."""
        material = UsdShade.Material.Define(stage, path)

        reader = UsdShade.Shader.Define(stage, path.AppendChild("StReader"))
        reader.CreateIdAttr("UsdPrimvarReader_float2")
        reader.CreateInput("varname", Sdf.ValueTypeNames.String).Set("st")
        st = reader.CreateOutput("result", Sdf.ValueTypeNames.Float2)

        texture = UsdShade.Shader.Define(stage, path.AppendChild("Texture"))
        texture.CreateIdAttr("UsdUVTexture")
        texture.CreateInput("file", Sdf.ValueTypeNames.Asset).Set(Sdf.AssetPath(file))
        texture.CreateInput("sourceColorSpace", Sdf.ValueTypeNames.Token).Set("sRGB")
        texture.CreateInput("wrapS", Sdf.ValueTypeNames.Token).Set("clamp")
        texture.CreateInput("wrapT", Sdf.ValueTypeNames.Token).Set("clamp")
        if self.sequencing and self.encoding == "transform":
            transform = UsdShade.Shader.Define(stage, path.AppendChild("StTransform"))
            transform.CreateIdAttr("UsdTransform2d")
            transform.CreateInput("in", Sdf.ValueTypeNames.Float2).ConnectToSource(st)
            transform.CreateInput("scale", Sdf.ValueTypeNames.Float2).Set(Gf.Vec2f(*self._atlas.scale))
            transform.CreateInput("translation", Sdf.ValueTypeNames.Float2)  # selects the atlas cell
            st = transform.CreateOutput("result", Sdf.ValueTypeNames.Float2)
        if self.sequencing:
            texture.CreateInput("scale", Sdf.ValueTypeNames.Float4)  # (1, 1, 1, opacity)
        texture.CreateInput("st", Sdf.ValueTypeNames.Float2).ConnectToSource(st)
        rgb = texture.CreateOutput("rgb", Sdf.ValueTypeNames.Float3)
        alpha = texture.CreateOutput("a", Sdf.ValueTypeNames.Float)

        surface = UsdShade.Shader.Define(stage, path.AppendChild("Surface"))
        surface.CreateIdAttr("UsdPreviewSurface")
        surface.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(rgb)
        surface.CreateInput("emissiveColor", Sdf.ValueTypeNames.Color3f).ConnectToSource(rgb)
        surface.CreateInput("opacity", Sdf.ValueTypeNames.Float).ConnectToSource(alpha)
        surface.CreateInput("opacityThreshold", Sdf.ValueTypeNames.Float).Set(0.0)
        material.CreateSurfaceOutput().ConnectToSource(surface.ConnectableAPI(), "surface")
        return material


def _copy_texture(asset: _Asset, source: Path) -> str:
    """Copy a texture into the export's ``textures/``; returns its layer-relative path."""
    dest, relative = asset("textures", source.name)
    dest.parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source, dest)
    return relative


class Atlas:
    """Where each flame texture sits in the sequencing atlas, as a UsdTransform2d of st.

    Cell ``k`` is column ``k % ATLAS_COLUMNS`` and row ``k // ATLAS_COLUMNS`` counted from the
    top of the image. The transform maps st in [0, 1] onto the centres of the cell's edge texels,
    so bilinear filtering never reads a neighbouring cell.

    Args:
        width, height: One cell's size, pixels.
    """

    columns = ATLAS_COLUMNS
    rows = -(-N_FLAME_TEXTURES // ATLAS_COLUMNS)

    def __init__(self, width: int, height: int) -> None:
        self.width, self.height = width, height
        self.scale = ((width - 1) / (width * self.columns), (height - 1) / (height * self.rows))

    def translation(self, k: int) -> tuple[float, float]:
        """The transform's translation that selects cell ``k``."""
        column, row_from_bottom = k % self.columns, self.rows - 1 - k // self.columns
        return ((column * self.width + 0.5) / (self.width * self.columns),
                (row_from_bottom * self.height + 0.5) / (self.height * self.rows))

    def cell_st(self, uvs: np.ndarray) -> list:
        """The cloth's ``uvs`` mapped into every cell by the same transform, as USD arrays, one per cell."""
        uvs = np.asarray(uvs, dtype=np.float64) * self.scale
        return [Vt.Vec2fArray.FromNumpy((uvs + self.translation(k)).astype(np.float32))
                for k in range(N_FLAME_TEXTURES)]

    def tile(self, images: list[np.ndarray]) -> np.ndarray:
        """The atlas image: equal-sized ``(H, W, 4)`` images tiled into their cells."""
        h, w = images[0].shape[:2]
        out = np.zeros((self.rows * h, self.columns * w, 4), dtype=np.uint8)
        for k, image in enumerate(images):
            row, column = divmod(k, self.columns)
            out[row * h:(row + 1) * h, column * w:(column + 1) * w] = image
        return out
