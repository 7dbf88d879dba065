"""USD outputs for a shot: on the shot's time codes, laid over the shot, merged for crowds; and the stage that
composes the fire over the shot.

:class:`ShotWriter` writes one file, ``fire.usdc`` say, that is a small layer over the layer of its frames::

    fire.usdc                                  subLayers = [@./fire.usdc.assets/<export id>/frames.usdc@
                                                            (offset = the shot's start time code)]
    fire.usdc.assets/<export id>/frames.usdc   the frames: the stand-alone export's layout
                                               (:mod:`silkflame_warp.io.usd`), the over layout
                                               (:mod:`silkflame_warp.io.usd_over`) or one mesh per
                                               material (:mod:`silkflame_warp.io.usd_merge`), time code
                                               ``k`` its ``k``-th frame, at that rate a second

The sublayer's offset, and the scale USD applies between the two layers' ``timeCodesPerSecond``, put frame
``k`` on the shot's time code ``start + k * frame_dt * timeCodesPerSecond``
(:class:`~silkflame_warp.io.usd_clock.Clock`), so the frames need no rewriting to land on the shot's clock and
the file composes as one layer wherever it is sublayered or referenced. The top layer holds the stage
metadata (the shot's ``timeCodesPerSecond`` as its frames per second, its start, the last frame's code, and
the shot's up axis and metres per unit: the flames are in the shot's coordinates) and, in
``customLayerData``, ``silkflame:rate`` (``"shot"`` or ``"sim"``), ``silkflame:layout`` (``"over"`` or
``"stand-alone"``) and ``silkflame:merged``. A stand-alone file's default prim is ``/Flames``; an over layer
has none (sublayered, the shot's stands). In a ``.usdz`` both layers and the textures are packaged together.

As with every export, nothing appears until :meth:`ShotWriter.close` succeeds, and the rename of the top
layer onto the destination is the one commit point (:class:`~silkflame_warp.io.publish.StagingDir`).

:func:`write_composition` writes the two-line stage that sublayers the fire layer over the shot, with paths
relative to itself, and the shot's stage metadata, since a stage takes its clock and axes from its root
layer.
"""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path

import numpy as np
from pxr import Sdf, UsdGeom

from ..core.emit import Shot
from ..core.look import Look
from ..core.params import ParamError
from ..core.topology import Topology
from .publish import (
    USD_SUFFIXES,
    FrameWriter,
    StagingDir,
    atomic_path,
    check_output_path,
    output_errors,
    short_name,
)
from .resample import Resampled
from .usd import EXPORT_KEY, UsdWriter, _export_ids, flame_names, publish_stage
from .usd_clips import CLIP_SET
from .usd_clock import Clock, set_clock
from .usd_merge import MergedWriter
from .usd_over import FIRE, lay_over, open_shot, placements

__all__ = ["COMPOSE_SUFFIXES", "ShotWriter", "write_composition"]

COMPOSE_SUFFIXES = (".usda", ".usdc", ".usd")
"""Suffixes of the stage :func:`write_composition` writes."""
FRAMES = "frames"
"""The stem of the layer of the frames."""


class ShotWriter(FrameWriter):
    """Streams a simulation's frames into a USD file on a clock, over a shot or merged (module docstring).

    Args:
        path: Destination, one of :data:`~silkflame_warp.io.publish.USD_SUFFIXES`.
        topology: The cloth grid every flame shares.
        offsets: ``(n_flames, 3)`` world position of each flame's base at rest, metres.
        look: The flames' look (:class:`~silkflame_warp.core.look.Look`); an over layer leaves the ground out.
        frame_dt: The simulation's seconds per frame: :meth:`write` takes every simulated frame.
        clock: Which frames are written, on which time codes (:class:`~silkflame_warp.io.usd_clock.Clock`).
        shot: The shot the flames came from (their prims, and its up axis), or None.
        over: Write the layer over the shot (:mod:`silkflame_warp.io.usd_over`).
        merge: One mesh per material (:mod:`silkflame_warp.io.usd_merge`).
        names: The flames' prim names (default ``flame_0000``, ...).
        moving: Whether every frame comes with the flames' base poses.
        clip_frames: Frames per value clip of a per-flame stand-alone layout; refused over a shot or merged.
        clip_set: The value-clip set's name.

    Raises:
        ParamError: A bad path or argument, value clips with ``over`` or ``merge``, or a shot that cannot be read.
        OutputError: Writing the textures failed.
    """

    def __init__(self, path: str | os.PathLike, topology: Topology, offsets: np.ndarray, look: Look, *,
                 frame_dt: float, clock: Clock, shot: Shot | None = None, over: bool = False, merge: bool = False,
                 names: list[str] | None = None, moving: bool = False, clip_frames: int | None = None,
                 clip_set: str = CLIP_SET) -> None:
        self.path = check_output_path(path, USD_SUFFIXES, writable=False)
        if clip_frames is not None and (over or merge):
            raise ParamError(f"clip_frames applies to the per-flame stand-alone layout, not to "
                             f"{'a layer over the shot' if over else 'a merged export'}: its frames stay in one layer")
        self._clock, self._shot, self._over, self._merge, self._dt = clock, shot, bool(over), bool(merge), frame_dt
        self._names = list(names) if names is not None else flame_names(0, len(offsets))
        self._parents = placements(shot, self._names) if over else None
        self._axes = _axes(shot) if shot is not None else ("Y", 1.0)
        self._given, self._poses = 0, None
        self._open()
        try:
            self._writer = self._data_writer(topology, offsets, dataclasses.replace(look, ground=False) if over
                                             else look, moving, clip_frames, clip_set)
        except BaseException:
            self._staging.discard()
            raise

    def _open(self) -> None:
        usdz = self.path.suffix.lower() == ".usdz"
        assets = None if usdz else short_name(self.path.name, len(".assets"), self.path.parent) + ".assets"
        try:
            self._staging = StagingDir(self.path, assets, referenced=_export_ids)
        except OSError as exc:
            raise ParamError(f"cannot write {self.path}: {exc.strerror or exc}") from None
        self._layer_name = f"{self.path.stem}.usdc" if usdz else self.path.name
        folder = FRAMES if usdz else f"{assets}/{self._staging.export_id}"
        suffix = ".usdc" if usdz else self.path.suffix
        self._data, self._data_asset = self._staging.path / folder / f"{FRAMES}{suffix}", f"./{folder}/{FRAMES}{suffix}"
        self._data.parent.mkdir(parents=True, exist_ok=True)

    def _data_writer(self, topology, offsets, look, moving, clip_frames, clip_set) -> FrameWriter:
        """The writer of the frames' layer, behind the resampling to the shot's rate where that is asked for."""
        dt = self._clock.frame_dt
        if self._merge:
            writer = MergedWriter(self._data, topology, offsets, look, frame_dt=dt, names=self._names, moving=moving,
                                  root=FIRE if self._over else Sdf.Path("/Flames"), scope=self._over)
        else:
            writer = UsdWriter(self._data, topology, offsets, look, frame_dt=dt, names=self._names,
                               clip_frames=clip_frames, clip_set=clip_set, moving=moving)
        if self._over and not self._merge:  # the over layout places each flame from its base poses
            writer = self._poses = _Poses(writer, offsets)
        return Resampled(writer, self._dt, dt) if self._clock.rate == "shot" else writer

    def write(self, positions, velocities=None, *, temperatures=None, colliders=None, bases=None) -> None:
        """Take the next simulated frame (the arguments of :meth:`silkflame_warp.io.usd.UsdWriter.write`)."""
        self._writer.write(positions, velocities, temperatures=temperatures, colliders=colliders, bases=bases)
        self._given += 1

    def close(self) -> Path:
        """Save the frames and the top layer, and publish the file atomically; returns its path.

        Raises:
            OutputError: Writing failed; nothing is published.
        """
        if self._staging is None:
            return self.path
        try:
            self._writer.close()
            frames = self._clock.frames(self._given, self._dt)
            with output_errors(self.path, "laying the flames over the shot"):
                if self._over and not self._merge:
                    lay_over(self._data, self._parents, self._names, self._clock, self._shot, self._poses.poses())
            with output_errors(self.path, "saving the stage"):
                self._write_top(frames)
            publish_stage(self._staging, self.path, self._layer_name)
        except BaseException:
            self.abort()
            raise
        self._staging = None
        return self.path

    def _write_top(self, frames: int) -> None:
        layer = Sdf.Layer.CreateNew(str(self._staging.path / self._layer_name))
        layer.subLayerPaths.append(self._data_asset)
        layer.subLayerOffsets[0] = self._clock.offset()
        set_clock(layer, self._clock.time_codes_per_second, self._clock.start,
                  float(self._clock.codes(max(frames, 1))[-1]), *self._axes)
        if not self._over:
            layer.defaultPrim = "Flames"
        data = {"silkflame:rate": self._clock.rate, "silkflame:layout": "over" if self._over else "stand-alone",
                "silkflame:merged": self._merge}
        if self._staging.assets is not None:
            data[EXPORT_KEY] = self._staging.export_id
        layer.customLayerData = data
        layer.Save()

    def abort(self) -> None:
        """Discard everything written; any previous file at ``path`` stays as it was."""
        if self._staging is not None:
            self._writer.abort()
            self._staging.discard()
            self._staging = None


class _Poses(FrameWriter):
    """Hands frames on to ``writer``, keeping each frame's base poses (still flames: their offsets, upright)."""

    def __init__(self, writer: FrameWriter, offsets: np.ndarray) -> None:
        self._writer, self._offsets = writer, np.asarray(offsets, dtype=np.float64)
        self._translation: list[np.ndarray] = []
        self._rotation: list[np.ndarray] = []

    def write(self, positions, velocities=None, *, temperatures=None, colliders=None, bases=None) -> None:
        self._writer.write(positions, velocities, temperatures=temperatures, colliders=colliders, bases=bases)
        if bases is not None:
            self._translation.append(np.array(bases[0], dtype=np.float64))
            self._rotation.append(np.array(bases[1], dtype=np.float64))

    def poses(self) -> tuple[np.ndarray, np.ndarray]:
        """``(K, n, 3)`` translations and ``(K, n, 4)`` rotations at every frame written (``K = 1``: still)."""
        if not self._translation:
            return self._offsets[None], np.broadcast_to([0.0, 0.0, 0.0, 1.0], (1, len(self._offsets), 4))
        return np.stack(self._translation), np.stack(self._rotation)

    def close(self) -> Path:
        return self._writer.close()

    def abort(self) -> None:
        self._writer.abort()


def _axes(shot: Shot) -> tuple[str, float]:
    """The shot's up axis and metres per unit."""
    stage = open_shot(shot, "shot")
    return str(UsdGeom.GetStageUpAxis(stage)), float(UsdGeom.GetStageMetersPerUnit(stage))


def write_composition(path: str | os.PathLike, fire: str | os.PathLike, shot: Shot, what: str = "compose") -> Path:
    """Write the stage at ``path`` that sublayers the layer ``fire`` over the shot's stage.

    Its two sublayers are given relative to ``path``; its stage metadata (time codes per second, frames per
    second, start and end, up axis, metres per unit, default prim) is the shot's, which the composed stage
    takes from its root layer.

    Args:
        path: The stage to write, one of :data:`COMPOSE_SUFFIXES`.
        fire: The layer over the shot (:class:`ShotWriter` with ``over``).
        shot: The scene's shot.
        what: How to name ``path`` in a message (the command line: ``--compose``).

    Raises:
        ParamError: A bad path, or a shot that cannot be read.
        OutputError: Writing failed; nothing is left behind.
    """
    path = check_output_path(path, COMPOSE_SUFFIXES, what)
    stage = open_shot(shot, what)  # held: its layer lives while the stage does
    source = stage.GetRootLayer().pseudoRoot
    layer = Sdf.Layer.CreateAnonymous(path.suffix)
    layer.subLayerPaths[:] = [_relative(fire, path.parent), _relative(shot.stage, path.parent)]
    for key in ("timeCodesPerSecond", "framesPerSecond", "startTimeCode", "endTimeCode", "upAxis", "metersPerUnit",
                "defaultPrim"):
        if source.HasInfo(key):
            layer.pseudoRoot.SetInfo(key, source.GetInfo(key))
    with output_errors(path, "writing the composed stage"), atomic_path(path) as staged:
        if not layer.Export(str(staged)):
            raise OSError(f"USD could not write {staged}")
    return path


def _relative(target: str | os.PathLike, folder: Path) -> str:
    """``target`` as a layer-relative asset path from ``folder`` (``./x`` or ``../x``, forward slashes)."""
    relative = Path(os.path.relpath(Path(target).absolute(), folder.absolute())).as_posix()
    return relative if relative.startswith("../") else f"./{relative}"

