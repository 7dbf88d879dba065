"""The flame lights of a USD export: a sphere light beside each flame, following its centroid, with
an intensity and colour from the rule of :mod:`silkflame_warp.core.look`, written as the keys that
linear interpolation needs (:class:`~silkflame_warp.io.usd_keys.LinearKeys`).
:mod:`silkflame_warp.io.usd` describes what is written."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from pxr import Gf, Sdf, Usd, UsdGeom, UsdLux

from ..core.look import flame_lights, light_radius
from ..core.params import Cloth
from .usd_keys import LinearKeys

__all__ = ["LIGHT_ATTRIBUTES", "LIGHT_TOLERANCE", "Lights", "mean_speed"]

LIGHT_ATTRIBUTES = ("light_translate", "intensity", "color")
"""The names under which :meth:`Lights.define` gives a light's sampled attributes."""

LIGHT_TOLERANCE = {"light_translate": 1e-3, "intensity": 1e-3, "color": 1e-3}
"""Largest error of a light's interpolated position (metres), intensity (a fraction of
``light_intensity``) and colour (per channel) at any frame: the samples are reduced to the keys
that linear interpolation needs within these bounds."""


class Lights:
    """Every flame's light: its prim, and its keys frame by frame.

    A light's position, intensity and colour share their key frames: one reduction over the seven
    values, which costs a third of three.

    Args:
        colours: ``(n_flames, 3)`` each light's base colour, its flame texture's
            (:func:`~silkflame_warp.core.look.texture_colours`).
        intensity: The lights' intensity at the brightest, >= 0.
        cloth: The flames' cloth (the lights' radius).
        reference_speed: ``s_ref`` of the light rule, m/s.

    Attributes:
        colours: The base colours.
    """

    def __init__(self, colours: np.ndarray, intensity: float, cloth: Cloth, reference_speed: float) -> None:
        self.colours = colours
        self._intensity, self._radius, self._reference_speed = intensity, light_radius(cloth), reference_speed
        tolerance = [LIGHT_TOLERANCE["light_translate"]] * 3 + [LIGHT_TOLERANCE["intensity"] * intensity or 1.0] \
            + [LIGHT_TOLERANCE["color"]] * 3
        self._keys = LinearKeys(len(colours), 7, tolerance)  # position, intensity, colour

    def define(self, stage: Usd.Stage, path: Sdf.Path, place: Callable[[UsdGeom.Xformable], None]) \
            -> dict[str, Sdf.Path]:
        """The light at ``path``: the flame's base ops, which ``place(light)`` adds, then the centroid (float,
        sampled, in the flame's own frame).

        Returns:
            Its sampled attributes by name (:data:`LIGHT_ATTRIBUTES`): ``light_translate``, ``intensity`` and
            ``color``.
        """
        light = UsdLux.SphereLight.Define(stage, path)
        place(light)
        light.CreateRadiusAttr(self._radius)
        centroid = light.AddTranslateOp(UsdGeom.XformOp.PrecisionFloat, "centroid")
        attributes = (centroid.GetAttr(), light.CreateIntensityAttr(), light.CreateColorAttr())
        return {name: attr.GetPath() for name, attr in zip(LIGHT_ATTRIBUTES, attributes)}

    def write(self, layer: Sdf.Layer, frame: int, animated: list[dict[str, Sdf.Path]], positions: np.ndarray,
              speed: np.ndarray, heat: np.ndarray | None) -> None:
        """Take frame ``frame`` and write the keys that are due.

        Args:
            layer: The layer that takes the keys.
            frame: The time code; one call per frame, in order.
            animated: Per flame, its attributes (:meth:`define`'s among them).
            positions: ``(n_flames, n_points, 3)`` local positions, metres.
            speed: ``(n_flames,)`` mean point speed, m/s.
            heat: ``(n_flames, n_points)`` heat fractions, or None without heat.
        """
        fraction = None if heat is None else heat.mean(axis=1)
        centroid, intensity, colour = flame_lights(positions, speed, self.colours, self._intensity,
                                                   self._reference_speed, fraction)
        self._set(layer, animated, self._keys.push(frame, np.concatenate([centroid, intensity[:, None], colour],
                                                                         axis=1)))

    def finish(self, layer: Sdf.Layer, animated: list[dict[str, Sdf.Path]]) -> None:
        """Write every light's key at the last frame written (the end of a value clip or of the file)."""
        with Sdf.ChangeBlock():
            self._set(layer, animated, self._keys.finish())

    @staticmethod
    def _set(layer: Sdf.Layer, animated: list[dict[str, Sdf.Path]], due) -> None:
        if due is None:
            return
        frame, which, values = due
        for i, (x, y, z, intensity, r, g, b) in zip(np.flatnonzero(which).tolist(), values.tolist()):
            attrs = animated[i]
            layer.SetTimeSample(attrs["light_translate"], frame, Gf.Vec3f(x, y, z))
            layer.SetTimeSample(attrs["intensity"], frame, intensity)
            layer.SetTimeSample(attrs["color"], frame, Gf.Vec3f(r, g, b))


def mean_speed(positions: np.ndarray, previous: np.ndarray | None, velocities: np.ndarray | None,
               frame_dt: float) -> np.ndarray:
    """``(n_flames,)`` mean point speed of each flame this frame, m/s: the speed that texture sequencing and the
    lights use.

    Args:
        positions: ``(n_flames, n_points, 3)`` local positions, metres.
        previous: The previous frame's local positions, or None on the first frame.
        velocities: The points' velocities in the flame's frame, m/s, or None: then the displacement since
            ``previous`` over ``frame_dt`` (0 on the first frame).
        frame_dt: Seconds between the frames.
    """
    if velocities is None:
        if previous is None:
            return np.zeros(len(positions))
        velocities = (positions - previous) / frame_dt
    v = np.ascontiguousarray(velocities.transpose(0, 2, 1), dtype=np.float64)  # (n, 3, n_points): fast to reduce
    return np.sqrt((v * v).sum(axis=1)).mean(axis=1)
