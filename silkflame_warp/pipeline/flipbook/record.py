"""Recording a flipbook's flames: the variants to simulate (:func:`bake_scene`), the frames to keep
(:func:`frame_span`), the recording itself (:func:`record`) and positions at any time between its
frames (:meth:`Recording.at`, linear between the two around it).

Flames whose bases move or turn are recorded where they go, relative to their offsets: a carried
flame travels across its cells, and trails as it does."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ...core.params import FlameParams, ParamError
from ...core.scene import Scene
from ...core.transforms import quat_rotate
from ...sim.simulator import Simulator
from ...textures import N_FLAME_TEXTURES
from ..export import simulate
from .options import Options, said

__all__ = ["MAX_RECORDING_BYTES", "Recording", "Span", "bake_scene", "frame_span", "record"]

MAX_RECORDING_BYTES = 2e9
"""The most bytes of positions (and temperatures) a bake keeps."""


def bake_scene(scene: Scene, indices: list[int], variants: int) -> tuple[Scene, dict[str, np.ndarray]]:
    """The flames to simulate, where they stand in the scene (colliders act the same) and how they are
    turned and move there, and their per-flame parameters (at time 0; the keyed ones keep their curves).

    With ``variants > 1``, variant 0 is flame ``indices[0]`` itself; the others draw their
    stiffness, mass, buoyancy and wind (from the scene's seed; not those keyed over time) and take
    the following textures.
    """
    resolved = scene.resolve_params(scene.params)
    picked = {name: values[indices] for name, values in resolved.items()}
    textures = scene.textures[indices]
    if variants > 1:
        rng = np.random.default_rng([scene.seed, indices[0], 17])
        picked = {name: np.repeat(values, variants, axis=0) for name, values in picked.items()}
        for name, spread in (("stiffness", 0.2), ("mass", 0.1), ("buoyancy", 0.15)):
            picked[name][1:] *= rng.uniform(1.0 - spread, 1.0 + spread, variants - 1)
        picked["wind"][1:] *= rng.uniform(0.8, 1.2, (variants - 1, 1))
        picked["wind"][1:, 0] += rng.uniform(-0.3, 0.3, variants - 1) * np.linalg.norm(picked["wind"][0])
        textures = (textures[0] + np.arange(variants)) % N_FLAME_TEXTURES
    flames = np.repeat(indices, len(textures) // len(indices))  # the scene's flame each one simulates
    keyed = {name: tuple(c[i] for i in flames) if isinstance(c, tuple) else c
             for name, c in scene.params.curves().items()}
    motion = tuple(scene.motion[i] for i in flames) if isinstance(scene.motion, tuple) else scene.motion
    sim_scene = Scene(offsets=scene.offsets[flames], params=FlameParams(**{**picked, **keyed}), cloth=scene.cloth,
                      frame_dt=scene.frame_dt, substeps=scene.substeps, seed=scene.seed, name=scene.name,
                      textures=textures, heat=scene.heat, colliders=scene.colliders, lights=False, ground=False,
                      orient=scene.orient[flames], motion=motion)
    return sim_scene, sim_scene.resolve_params(sim_scene.params)


@dataclass(frozen=True)
class Span:
    """Which simulated frames a bake keeps, and how its flipbook frames fall on them.

    Attributes:
        first, last: The first and last simulated frame kept.
        steps: ``(variants,)`` simulated frames per flipbook frame (fractional).
        pre: Flipbook frames before the first that may be drawn (a loop's cross-fade), at most.
        start: Without a loop, the seconds of the first frame; None with one (its search decides).
    """

    first: int
    last: int
    steps: np.ndarray
    pre: int
    start: float | None


def frame_span(options: Options, periods: np.ndarray, scene: Scene) -> Span:
    """The frames to keep for ``options`` with wind ``periods`` (seconds, per variant).

    A loop keeps its warm-up's last frames (those a cross-fade may draw), the search and a period
    beyond it; otherwise, ``duration`` (default: one period) from ``start`` (default 0).

    Raises:
        ParamError: The positions kept would exceed :data:`MAX_RECORDING_BYTES`.
    """
    n_frames, dt = options.frames, scene.frame_dt
    if options.loop:
        steps = periods / n_frames / dt
        pre = options.crossfade if options.crossfade is not None else n_frames // 2  # at most faded
        first = max(0, math.floor(options.warmup * periods.max() / dt - (pre + 1) * steps.max()))
        last = math.ceil((options.warmup + options.search + 1.0) * periods.max() / dt + 2.0 * steps.max()) + 1
        start = None
    else:
        start = 0.0 if options.start is None else options.start
        duration = float(periods[0]) if options.duration is None else options.duration
        steps = np.full(len(periods), duration / n_frames / dt)
        pre = 0
        first = math.floor(start / dt)
        last = math.ceil((start + duration) / dt + steps.max()) + 1
    memory = (last - first + 1) * len(periods) * scene.cloth.n_points * 12 * (1.34 if scene.heat else 1.0)
    if memory > MAX_RECORDING_BYTES:
        raise ParamError(_too_long(options, len(periods), memory))
    return Span(first=first, last=last, steps=steps, pre=pre, start=start)


def _too_long(options: Options, k_variants: int, memory: float) -> str:
    """The message for a recording over :data:`MAX_RECORDING_BYTES`: what drives its size, the frames
    kept (``search`` for a loop, else ``duration``), and what may be lowered."""
    name = options.name
    if options.loop:
        given, what = said(name("search"), f"{options.search:g}"), f"search fewer periods ({name('search')})"
    else:
        duration = name("duration")
        given = said(duration, f"{options.duration:g}") if options.duration is not None else "a wind period"
        what = f"give a shorter {duration}"
    if options.variants > 1:
        what += f" or fewer {name('variants')}"
    elif k_variants > 1:
        what += " or fewer flames"
    return (f"{given}: the bake would keep {memory / 1e9:.1f} GB of positions, at most "
            f"{MAX_RECORDING_BYTES / 1e9:g} GB are allowed; {what}")


def record(sim: Simulator, first: int, last: int, heat: bool) -> Recording:
    """Positions relative to each flame's offset (and temperatures) of every flame at every frame
    ``first..last``: the frame loop (:func:`~silkflame_warp.pipeline.export.simulate`) with a sink that
    keeps each frame. For flames that stand still and upright, the positions are their local ones, as
    simulated; for flames that move or turn, their bases' moves from their offsets and their turns
    are added (in float64)."""
    sim.step(first)
    n = last - first + 1
    positions = np.empty((n, sim.n_flames, sim.scene.cloth.n_points, 3), np.float32)
    temperatures = np.empty((n, sim.n_flames, sim.scene.cloth.n_points), np.float32) if heat else None

    placed = sim.moving

    def keep(index: int, frame: dict) -> None:
        positions[index] = _from_offsets(sim, frame["positions"]) if placed else frame["positions"]
        if heat:
            temperatures[index] = frame["temperatures"]

    simulate(sim, n - 1, sinks=[keep])
    return Recording(positions, temperatures, first)


def _from_offsets(sim: Simulator, local: np.ndarray) -> np.ndarray:
    """Local positions ``(n_flames, n_points, 3)`` of ``sim`` now, relative to the flames' offsets in world
    axes: turned and moved as their bases are."""
    translation, rotation = sim.base_poses()
    return (translation - sim.scene.offsets)[:, None, :] + quat_rotate(rotation[:, None, :], local)


@dataclass(frozen=True)
class Recording:
    """Every frame kept of every variant.

    Attributes:
        positions: ``(frames, variants, n_points, 3)`` float32 positions relative to each flame's offset,
            metres (:func:`record`).
        temperatures: ``(frames, variants, n_points)`` float32 kelvins, or None without heat.
        first: The simulated frame of ``positions[0]``.
    """

    positions: np.ndarray
    temperatures: np.ndarray | None
    first: int

    def at(self, k: int, frame: float) -> tuple[np.ndarray, np.ndarray | None]:
        """Variant ``k``'s positions (and temperatures) at a fractional simulated frame."""
        return (_interpolate(self.positions, self.first, frame, k),
                None if self.temperatures is None else _interpolate(self.temperatures, self.first, frame, k))


def _interpolate(recorded: np.ndarray, first: int, frame: float, k: int) -> np.ndarray:
    """Variant ``k`` of ``recorded`` at a fractional frame, linear between the frames around it."""
    nearest = round(frame)
    if abs(frame - nearest) < 1e-6:
        return recorded[nearest - first, k]
    i = math.floor(frame)
    a = frame - i
    return ((1.0 - a) * recorded[i - first, k] + a * recorded[i + 1 - first, k]).astype(np.float32)
