"""The time samples of a USD export, frame by frame: what a frame of a set of flames writes into the
main layer or into value clips. :class:`~silkflame_warp.io.usd.UsdWriter` writes every flame's through one
:class:`Samples`, and each job of a :class:`~silkflame_warp.io.usd_jobs.ParallelUsdWriter` its own flames'
through another. :mod:`silkflame_warp.io.usd` describes what is written."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from pxr import Sdf, Vt

from ..core.look import Look, heat_opacity, heat_tint, reference_speed, texture_colours
from ..core.params import ParamError, check_real
from ..core.topology import Topology
from ..textures import N_FLAME_TEXTURES
from .publish import check_bases, output_errors
from .usd_bases import Bases
from .usd_clips import Clips
from .usd_colliders import Colliders
from .usd_lights import Lights, mean_speed
from .usd_looks import Looks

__all__ = ["Assets", "Parts", "Samples", "check_frame", "check_temperatures", "heat_fractions"]


@dataclass(frozen=True)
class Assets:
    """Where an export's side files go while it is staged.

    Attributes:
        staging: The staging folder (the main layer's folder until the commit).
        prefix: The assets folder relative to the main layer (``""``: beside it, as in a .usdz).
    """

    staging: Path
    prefix: str

    def __call__(self, *parts: str) -> tuple[Path, str]:
        """Staging path and layer-relative asset path of the file ``parts`` under the assets folder."""
        rel = "/".join(p for p in (self.prefix, *parts) if p)
        return self.staging / rel, f"./{rel}"


@dataclass
class Parts:
    """The parts of an export that sample a set of flames frame by frame.

    Attributes:
        looks: The materials and, with sequencing, each flame's cell and opacity.
        lights: The flame lights and their keys; None without lights.
        bases: The flames' base transforms.
        colliders: The colliders.
        heat_base: ``(n_flames,)`` base temperatures, kelvins; None without heat.
    """

    looks: Looks
    lights: Lights | None
    bases: Bases
    colliders: Colliders
    heat_base: np.ndarray | None

    @classmethod
    def build(cls, look: Look, topology: Topology, offsets: np.ndarray, frame_dt: float, moving: bool,
              ops: list | None = None, colours: np.ndarray | None = None) -> Parts:
        """The parts for flames at ``offsets`` with ``look`` (see :class:`~silkflame_warp.io.usd.UsdWriter`);
        ``ops`` as :class:`Bases` takes them, ``colours`` as :class:`Lights` does (None: the textures' own,
        worked out from their images).

        Raises:
            ParamError: Bad textures, light intensity, heat base temperatures or collider types.
        """
        n = len(offsets)
        textures = _check_textures(look.textures, n)
        speed_ref = reference_speed(topology.cloth)  # s_ref of sequencing and the lights, m/s
        looks = Looks(textures, look.textured, look.sequencing, look.sequence_encoding, frame_dt, speed_ref)
        intensity = check_real("light_intensity", look.light_intensity, 0.0)
        lights = None
        if look.lights:
            lights = Lights(texture_colours(textures) if colours is None else colours, intensity, topology.cloth,
                            speed_ref)
        heat_base = None if look.heat_base is None else _check_heat_base(look.heat_base, n)
        return cls(looks, lights, Bases(offsets, moving, frame_dt, ops), Colliders(look.colliders), heat_base)


class Samples:
    """The time-sampled attributes of a set of flames, and one frame's samples written into them.

    Args:
        path: The export's destination (what error messages name).
        n_points: Points per flame.
        parts: The export's parts for these flames, their attributes defined.
        frame_dt: Seconds between frames.
        clips: The value clips that take the samples; without clip frames the ``main`` layer does.
        animated: Per flame, its time-sampled attributes by name.
        declared: Every attribute the clips take samples of, with its value type.
        assets: Where the clips go.
        main: The layer that takes the samples without clips.
        keys: A layer that takes the light keys of the whole run, which are then not cut at each clip
            (the clips then read at every time as one layer holding every sample would); None: the light
            keys go with the other samples, each clip's first and last frames keys.

    Attributes:
        frames: Frames written.
    """

    def __init__(self, path: Path, n_points: int, parts: Parts, *, frame_dt: float, clips: Clips,
                 animated: list[dict[str, Sdf.Path]], declared: list[tuple[Sdf.Path, object]], assets: Assets,
                 main: Sdf.Layer | None = None, keys: Sdf.Layer | None = None) -> None:
        self._path, self._shape = path, (len(animated), n_points, 3)
        self._looks, self._lights, self._bases, self._colliders = parts.looks, parts.lights, parts.bases, \
            parts.colliders
        self._heat_base, self._frame_dt, self._clips, self._assets = parts.heat_base, frame_dt, clips, assets
        self._animated, self._declared, self._main, self._keys = animated, declared, main, keys
        self._previous: np.ndarray | None = None  # the last positions written
        self._velocities = False  # whether any frame had velocities
        self.frames = 0

    @property
    def manifest(self) -> list[tuple[Sdf.Path, object]]:
        """The attributes the clips hold samples of: what they declare, less the velocities if no frame had them."""
        if self._velocities:
            return list(self._declared)
        velocities = {attrs["velocities"] for attrs in self._animated}
        return [(attr, kind) for attr, kind in self._declared if attr not in velocities]

    def write(self, positions: np.ndarray, velocities: np.ndarray | None = None, *,
              temperatures: np.ndarray | None = None, colliders=None, bases=None) -> None:
        """Write one frame at time code :attr:`frames` (see :meth:`~silkflame_warp.io.usd.UsdWriter.write`).

        Raises:
            ParamError: An array of the wrong shape, or a missing one.
            OutputError: Saving a full value clip failed (a full disk).
        """
        positions = check_frame("positions", positions, self._shape)
        poses = check_bases(bases, self._shape[0], self._bases.moving)
        if velocities is not None:
            velocities = self._bases.local_velocities(check_frame("velocities", velocities, self._shape),
                                                      positions, poses)
            self._velocities = True
        heat = heat_fractions(temperatures, self._heat_base, self._shape[:2])
        geometry = self._colliders.check_frame(colliders)
        speed = self._mean_speed(positions, velocities) if self._looks.sequencing or self._lights else None
        frame = self.frames
        if self._clips.starts_at(frame):
            with output_errors(self._path, "saving a value clip"):
                if self._lights and self._keys is None and self._clips.layer is not None:
                    self._lights.finish(self._clips.layer, self._animated)
                self._clips.start(frame, self._assets, self._declared)
        layer = self._layer()
        with Sdf.ChangeBlock():
            self._write_meshes(layer, frame, positions, velocities, heat)
            self._bases.write(layer, frame, poses)
            if self._looks.sequencing:
                self._looks.write(layer, frame, self._animated, speed)
            self._colliders.write(layer, frame, geometry)
            if self._lights:
                self._lights.write(self._keys_layer(), frame, self._animated, positions, speed, heat)
        self.frames += 1

    def finish(self) -> None:
        """Write the lights' last keys and close the clips (:meth:`Clips.close`); what composes them is the
        main layer's (:meth:`Clips.compose`)."""
        if self._lights:
            self._lights.finish(self._keys_layer(), self._animated)
        if self._clips.frames:
            self._clips.close(self._assets, self.manifest)

    def _layer(self) -> Sdf.Layer:
        """The layer that takes this frame's samples: the clip layer, else the main layer."""
        return self._clips.layer if self._clips.layer is not None else self._main

    def _keys_layer(self) -> Sdf.Layer:
        """The layer that takes the light keys: :attr:`keys` if given, else this frame's."""
        return self._keys if self._keys is not None else self._layer()

    def _write_meshes(self, layer: Sdf.Layer, frame: int, positions: np.ndarray, velocities: np.ndarray | None,
                      heat: np.ndarray | None) -> None:
        """Sample every mesh's points, extent, velocities (if given) and heat primvars (with heat)."""
        by_axis = np.ascontiguousarray(positions.transpose(0, 2, 1))  # (n, 3, n_points): fast to reduce
        extents = np.stack([by_axis.min(axis=2), by_axis.max(axis=2)], axis=1)  # (n, 2, 3)
        if heat is not None:
            tint = heat_tint(heat).astype(np.float32)
            alpha = heat_opacity(heat).astype(np.float32)
        for i, attrs in enumerate(self._animated):
            layer.SetTimeSample(attrs["points"], frame, Vt.Vec3fArray.FromNumpy(positions[i]))
            layer.SetTimeSample(attrs["extent"], frame, Vt.Vec3fArray.FromNumpy(extents[i]))
            if velocities is not None:
                layer.SetTimeSample(attrs["velocities"], frame, Vt.Vec3fArray.FromNumpy(velocities[i]))
            if heat is not None:
                layer.SetTimeSample(attrs["displayColor"], frame, Vt.Vec3fArray.FromNumpy(tint[i]))
                layer.SetTimeSample(attrs["displayOpacity"], frame, Vt.FloatArray.FromNumpy(alpha[i]))

    def _mean_speed(self, positions: np.ndarray, velocities: np.ndarray | None) -> np.ndarray:
        """``(n_flames,)`` mean point speed this frame, m/s (:func:`~silkflame_warp.io.usd_lights.mean_speed`)."""
        previous, self._previous = self._previous, positions.copy()
        return mean_speed(positions, previous, velocities, self._frame_dt)


def check_frame(name: str, value: np.ndarray, shape: tuple[int, int, int]) -> np.ndarray:
    """``value`` as a C-contiguous float32 array of ``shape``.

    Raises:
        ParamError: Another shape.
    """
    arr = np.asarray(value)
    if arr.shape != shape:
        raise ParamError(f"{name} has shape {arr.shape}: must be {shape} (n_flames, n_points, 3)")
    return np.ascontiguousarray(arr, dtype=np.float32)


def heat_fractions(temperatures: np.ndarray | None, heat_base: np.ndarray | None,
                   shape: tuple[int, int]) -> np.ndarray | None:
    """A frame's ``(n_flames, n_points)`` temperatures over each flame's base temperature, for a writer whose
    ``heat_base`` is not None (:func:`check_temperatures`); None for one without heat."""
    return None if heat_base is None else check_temperatures(temperatures, shape) / heat_base[:, None]


def check_temperatures(temperatures: np.ndarray | None, shape: tuple[int, int]) -> np.ndarray:
    """A frame's ``(n_flames, n_points)`` temperatures as float64, for a writer with heat.

    Raises:
        ParamError: None, or another shape.
    """
    if temperatures is None:
        raise ParamError("temperatures: this writer has heat (heat_base), so every frame needs them")
    temperatures = np.asarray(temperatures, dtype=np.float64)
    if temperatures.shape != shape:
        raise ParamError(f"temperatures has shape {temperatures.shape}: must be {shape} (n_flames, n_points)")
    return temperatures


def _check_textures(textures: np.ndarray, n: int) -> np.ndarray:
    arr = np.asarray(textures)
    if arr.shape != (n,) or not np.issubdtype(arr.dtype, np.integer) \
            or arr.min() < 0 or arr.max() >= N_FLAME_TEXTURES:
        raise ParamError(f"textures: must be {n} integers in 0..{N_FLAME_TEXTURES - 1}, one per flame")
    return arr.astype(np.int64)


def _check_heat_base(heat_base: np.ndarray, n: int) -> np.ndarray:
    arr = np.asarray(heat_base, dtype=np.float64)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,) or not (np.isfinite(arr) & (arr > 0)).all():
        raise ParamError(f"heat_base: must be a number > 0 or {n} of them, one per flame")
    return arr
