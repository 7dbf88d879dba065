"""Value clips of a USD export: every time-sampled attribute in clip layers of a fixed number of
frames, each saved and released as soon as it is full, so memory does not grow with the length of
the shot. :mod:`silkflame_warp.io.usd` describes what is written."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

from pxr import Gf, Sdf, Usd, Vt

from ..core.params import ParamError, check_int

__all__ = ["CLIP_SET", "Clips", "add_sublayer", "keep_defaults", "new_layer"]

CLIP_SET = "silkflame"
"""The default value-clip set's name."""


class Clips:
    """The clip layers of one export, and the clip metadata that ties them to the stage.

    Args:
        frames: Frames per clip, >= 1; None keeps every sample in the main layer.
        clip_set: The clip set's name, a USD identifier.
        frame_dt: Seconds per frame.
        folder: The clips' folder under the export's assets (``clips``; a job of a parallel export
            has its own).

    Attributes:
        frames: Frames per clip, or None.
        clip_set: The clip set's name.
        folder: As given.
        layer: The clip layer taking samples now, or None.
        starts: The first frame of every clip started, in order.

    Raises:
        ParamError: A bad ``frames`` or ``clip_set``.
    """

    def __init__(self, frames: int | None, clip_set: str, frame_dt: float, folder: str = "clips") -> None:
        self.frames = None if frames is None else check_int("clip_frames", frames, 1)
        if not isinstance(clip_set, str) or not Sdf.Path.IsValidIdentifier(clip_set):
            raise ParamError(f"clip_set = {clip_set!r}: must be a USD identifier (letters, digits, _)")
        self.clip_set, self.folder, self._frame_dt = clip_set, folder, frame_dt
        self.layer: Sdf.Layer | None = None
        self.starts: list[int] = []
        self._template: Sdf.Layer | None = None  # what every clip declares, copied into each new one

    def starts_at(self, frame: int) -> bool:
        """Whether a new clip starts at ``frame``."""
        return bool(self.frames) and frame % self.frames == 0

    def start(self, frame: int, asset: Callable[..., tuple[Path, str]],
              attributes: list[tuple[Sdf.Path, object]]) -> None:
        """Save the clip taking samples, if any, and start the next at ``frame``.

        Args:
            frame: The clip's first frame.
            asset: ``asset(*parts)``: staging path and layer-relative path of an export's file.
            attributes: Every time-sampled attribute, with its value type, as the clips declare them.
        """
        self.save()
        if self._template is None:
            self._template = _declare(Sdf.Layer.CreateAnonymous(), attributes, self._frame_dt)
        dest, _ = asset(self.folder, f"clip_{len(self.starts):04d}.usdc")
        dest.parent.mkdir(parents=True, exist_ok=True)
        self.layer = Sdf.Layer.CreateNew(str(dest))
        self.layer.TransferContent(self._template)  # a copy in C++: several times faster than declaring anew
        self.starts.append(frame)

    def save(self) -> None:
        """Save the clip taking samples, if any, and release it."""
        if self.layer is not None:
            self.layer.Save()
            self.layer = None

    def close(self, asset: Callable[..., tuple[Path, str]], attributes: list[tuple[Sdf.Path, object]]) -> None:
        """Save the last clip and write the manifest: ``attributes``, those the clips hold samples of."""
        self.save()
        if self.starts:
            new_layer(asset(self.folder, "manifest.usda")[0], attributes, self._frame_dt).Save()

    def compose(self, prim: Usd.Prim, n_frames: int, asset: Callable[..., tuple[Path, str]]) -> None:
        """Set the clip metadata on ``prim``, whose descendants the clips hold (clip times equal stage
        times), once the clips are closed (:meth:`close`)."""
        if not self.starts:
            return
        clips = Usd.ClipsAPI(prim)
        clips.SetClipPrimPath(str(prim.GetPath()), self.clip_set)
        assets = [asset(self.folder, f"clip_{i:04d}.usdc")[1] for i in range(len(self.starts))]
        clips.SetClipAssetPaths([Sdf.AssetPath(a) for a in assets], self.clip_set)
        active = [Gf.Vec2d(start, i) for i, start in enumerate(self.starts)]
        clips.SetClipActive(Vt.Vec2dArray(active), self.clip_set)
        times = sorted({*self.starts, n_frames - 1})
        clips.SetClipTimes(Vt.Vec2dArray([Gf.Vec2d(t, t) for t in times]), self.clip_set)
        clips.SetClipManifestAssetPath(Sdf.AssetPath(asset(self.folder, "manifest.usda")[1]), self.clip_set)


def new_layer(path: Path, attributes: list[tuple[Sdf.Path, object]], frame_dt: float) -> Sdf.Layer:
    """A new layer at ``path`` (its folder made) declaring every attribute of ``attributes``, with no values,
    at the export's time codes per second."""
    path.parent.mkdir(parents=True, exist_ok=True)
    return _declare(Sdf.Layer.CreateNew(str(path)), attributes, frame_dt)


def _declare(layer: Sdf.Layer, attributes: list[tuple[Sdf.Path, object]], frame_dt: float) -> Sdf.Layer:
    """``layer``, with every attribute of ``attributes`` declared (no values) and the export's time codes per
    second."""
    layer.timeCodesPerSecond = layer.framesPerSecond = 1.0 / frame_dt
    with Sdf.ChangeBlock():
        for attr, value_type in attributes:
            prim = Sdf.CreatePrimInLayer(layer, attr.GetPrimPath())
            Sdf.AttributeSpec(prim, attr.name, value_type)
    return layer


def keep_defaults(root: Sdf.Layer, attributes: list[tuple[Sdf.Path, object]], asset: Callable[..., tuple[Path, str]],
                  frame_dt: float) -> None:
    """Move the default values of clip-sampled ``attributes`` out of ``root``, the layer holding the clip
    metadata, into a sublayer of it, ``clips/defaults.usdc``.

    A default in the layer that holds the clip metadata would hide the clips' samples at every time; in
    a weaker layer it is what a read without a time gives, and the samples win at every time, as they
    do when both are in one layer without clips. Nothing is written when no attribute has a default.
    """
    moved = [(attr, kind, root.GetAttributeAtPath(attr)) for attr, kind in attributes]
    moved = [(attr, kind, spec) for attr, kind, spec in moved if spec is not None and spec.HasDefaultValue()]
    if not moved:
        return
    dest, relative = asset("clips", "defaults.usdc")
    layer = new_layer(dest, [(attr, kind) for attr, kind, _ in moved], frame_dt)
    with Sdf.ChangeBlock():
        for attr, _, spec in moved:
            layer.GetAttributeAtPath(attr).default = spec.default
            spec.ClearDefaultValue()
    layer.Save()
    add_sublayer(root, relative, *{attr.GetPrimPath().GetParentPath() for attr, _, _ in moved})


def add_sublayer(root: Sdf.Layer, relative: str, *parents: Sdf.Path) -> None:
    """Sublayer the file at ``relative`` (a path from ``root``) under ``root``, keeping the order of the
    children of ``parents`` (the parents of the sublayer's prims) as ``root`` gives it: composed, the names
    a weaker layer holds would otherwise come first."""
    for parent in parents:
        spec = root.GetPrimAtPath(parent)
        spec.nameChildrenOrder = list(spec.nameChildren.keys())
    root.subLayerPaths.append(relative)
