"""The look of the flames: what is drawn and exported besides the geometry (:class:`Look`), and the
flame light and heat colour rules that the USD export and the preview renderer share.

**Heat colour.** A point at temperature T (kelvins above the air, :mod:`~silkflame_warp.kernels.heat`)
has heat fraction ``u = clamp(T / heat_base, 0, 1)``. Its tint, which multiplies the flame
texture, is the blackbody-like ramp ``(1, u, u^2)``: white at the base temperature (the texture as
drawn), through orange to deep red as the point cools. Its opacity is scaled by
``min(1, 2 u)``: the cooler half of the range fades out.

**Flame light.** Each flame is a light at the centroid of its points. Per frame, with ``s`` the
flame's mean point speed, ``s_ref`` its cloth's rest height per second, ``f = tanh(s / s_ref)``
(0 at rest, towards 1 as it whips about) and ``u`` the flame's mean heat fraction (1 without the
heat model)::

    intensity = light_intensity * u * (1 - FLICKER_DIM + FLICKER_DIM f)
    colour    = texture colour * tint(u * (1 - FLICKER_REDDEN f))

(:data:`FLICKER_DIM` 0.4 and :data:`FLICKER_REDDEN` 0.15, which the renderer's kernel is given), so
a flame brightens as it flares and flickers, dims and reddens as it cools, and reddens a little
when it is thrown about. The texture colour is the alpha-weighted mean of the flame's
texture, in linear RGB, scaled so that its largest channel is 1.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import numpy as np

from ..textures import load_texture

__all__ = ["FLICKER_DIM", "FLICKER_REDDEN", "GROUND_ALBEDO", "Look", "flame_lights", "heat_opacity", "heat_tint",
           "light_radius", "reference_speed", "texture_colours"]

GROUND_ALBEDO = (0.55, 0.5, 0.45)
"""Colour of the ground plane under white light."""
FLICKER_DIM = 0.4
"""Share of a light's intensity that follows the flame's motion."""
FLICKER_REDDEN = 0.15
"""How much motion lowers the heat fraction that colours a light."""


def heat_tint(u) -> np.ndarray:
    """Tint ``(1, u, u^2)`` of heat fractions ``u`` (clamped to [0, 1]), shape ``(..., 3)``."""
    u = np.clip(np.asarray(u, dtype=np.float64), 0.0, 1.0)
    return np.stack([np.ones_like(u), u, u * u], axis=-1)


def heat_opacity(u) -> np.ndarray:
    """Opacity factor ``min(1, 2 u)`` of heat fractions ``u``."""
    return np.clip(2.0 * np.asarray(u, np.float64), 0.0, 1.0)


def light_radius(cloth) -> float:
    """Radius of each flame's sphere light: a quarter of the cloth's rest width, metres."""
    return 0.25 * (cloth.width - 1) * float(cloth.spacing)


def reference_speed(cloth) -> float:
    """``s_ref``, the speed the flame lights and texture sequencing compare a flame's mean point speed
    with: the cloth's rest height per second, m/s."""
    return (cloth.height - 1) * float(cloth.spacing)


def texture_colours(textures) -> np.ndarray:
    """``(n, 3)`` light colour of each flame texture index: alpha-weighted mean, linear RGB, max channel 1."""
    return np.array([_texture_colour(int(k)) for k in np.asarray(textures).tolist()])


@functools.cache
def _texture_colour(index: int) -> np.ndarray:
    image = load_texture(index).astype(np.float64) / 255.0
    srgb = image[..., :3]
    linear = np.where(srgb <= 0.04045, srgb / 12.92, ((srgb + 0.055) / 1.055) ** 2.4)
    alpha = image[..., 3:] if image.shape[2] == 4 else np.ones_like(srgb[..., :1])
    mean = (linear * alpha).sum(axis=(0, 1)) / max(alpha.sum(), 1e-9)
    colour = mean / max(mean.max(), 1e-9)
    colour.setflags(write=False)
    return colour


def flame_lights(positions: np.ndarray, speeds: np.ndarray, base_colour: np.ndarray, light_intensity: float,
                 reference_speed: float, heat_fraction: np.ndarray | None = None,
                 ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Each flame's light for one frame, by the rule in the module docstring.

    Args:
        positions: ``(n_flames, n_points, 3)`` local positions.
        speeds: ``(n_flames,)`` mean point speed, m/s.
        base_colour: ``(n_flames, 3)`` texture colours (:func:`texture_colours`).
        light_intensity: Intensity at the brightest.
        reference_speed: ``s_ref``, m/s.
        heat_fraction: ``(n_flames,)`` mean heat fraction with the heat model, else None (1).

    Returns:
        ``(centroid (n, 3) local, intensity (n,), colour (n, 3))``, float64.
    """
    by_axis = np.ascontiguousarray(np.asarray(positions).transpose(0, 2, 1), dtype=np.float64)  # fast to reduce
    centroid = by_axis.mean(axis=2)
    f = np.tanh(np.asarray(speeds, np.float64) / reference_speed)
    u = np.ones(len(f)) if heat_fraction is None else np.clip(np.asarray(heat_fraction, np.float64), 0.0, 1.0)
    intensity = light_intensity * u * (1.0 - FLICKER_DIM + FLICKER_DIM * f)
    colour = np.asarray(base_colour, np.float64) * heat_tint(u * (1.0 - FLICKER_REDDEN * f))
    return centroid, intensity, colour


@dataclass(frozen=True, eq=False)
class Look:
    """How flames look: what the USD writer (:class:`~silkflame_warp.io.usd.UsdWriter`) writes and the
    preview renderer (:class:`~silkflame_warp.render.renderer.Renderer`) draws besides the geometry.

    Attributes:
        textures: ``(n_flames,)`` int flame texture index of each flame, ``0..7``.
        textured: ``False`` shows the bare cloth: one material with the cloth texture (the
            renderer's default mode then draws the cloth texture).
        sequencing: Animate each flame's texture and transparency (see the module docstring); the
            renderer shows each flame's texture as it is.
        lights: Give each flame a sphere light (see the module docstring).
        light_intensity: The lights' intensity at the brightest, >= 0.
        heat_base: ``(n_flames,)`` base temperatures of the heat model, kelvins; given, every
            :meth:`UsdWriter.write` takes the temperatures and writes heat primvars, and every
            render takes them for the heat tint.
        colliders: The type (``"sphere"`` or ``"capsule"``) of each collider; given, every
            :meth:`UsdWriter.write` and every render takes their geometry.
        ground: The ground plane at Y = 0 under the flames: exported with a plain material, and
            drawn lit by the flames.
        sequence_encoding: How sequencing selects the atlas cell: ``"st"`` (default), a
            time-sampled ``primvars:st``, which every DCC reads, Blender included; or
            ``"transform"``, a time-sampled UsdTransform2d, smaller in .usda but read only by
            Hydra-based viewers (Blender shows one fixed cell).
        merge: USD exports hold one mesh per material and a few representative lights
            (:mod:`silkflame_warp.io.usd_merge`); the renderer draws the flames alike.
    """

    textures: np.ndarray
    textured: bool = True
    sequencing: bool = False
    lights: bool = True
    light_intensity: float = 10.0
    heat_base: np.ndarray | None = None
    colliders: tuple[str, ...] = ()
    ground: bool = False
    sequence_encoding: str = "st"
    merge: bool = False

    @classmethod
    def from_scene(cls, scene, heat_base: np.ndarray | None = None) -> Look:
        """The look of ``scene`` (a :class:`~silkflame_warp.Scene`): its textures, look table, heat
        and colliders.

        Args:
            scene: The scene.
            heat_base: With the heat model, the base temperatures in effect (a simulator's
                ``control.values["heat_base"]``); default: the scene's.
        """
        if scene.heat and heat_base is None:
            heat_base = np.broadcast_to(np.asarray(scene.params.heat_base, dtype=np.float64), (scene.n_flames,))
        return cls(textures=scene.textures, textured=scene.textured, sequencing=scene.sequencing,
                   lights=scene.lights, light_intensity=scene.light_intensity,
                   heat_base=heat_base if scene.heat else None, colliders=tuple(c.type for c in scene.colliders),
                   ground=scene.ground, merge=scene.merge)
