"""Flames placed from a USD layout stage: the ``[emit]`` table of a scene file as plain data.

A scene file's ``[emit]`` table names a stage and the prims and mesh on it that carry flames
(:class:`Emit`). Reading the stage needs USD, which the core does not import: a reader in the io layer
(:func:`silkflame_warp.io.layout.read_layout`) turns an :class:`Emit` into a :class:`Placement` (each
flame's offset, orientation, motion and parameter overrides, and the stage's clock), and
:func:`silkflame_warp.load_scene` builds the scene from the file and that placement. The scene keeps the
stage's clock and each flame's prim as its :attr:`~silkflame_warp.Scene.shot` (:class:`Shot`).

Time: the scene's time 0 is the stage's start time code, and ``t`` seconds later is time code
``start + t * timeCodesPerSecond`` (:meth:`Shot.time_code`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from .params import ParamError, check_int, check_real

__all__ = ["EMIT_ATTRIBUTE", "PARAMS_NAMESPACE", "Emit", "Placement", "Shot"]

EMIT_ATTRIBUTE = "silkflame:emit"
"""A bool attribute: a prim where it is true carries a flame when ``[emit]`` names no prims and no surface."""
PARAMS_NAMESPACE = "silkflame:params:"
"""``silkflame:params:<field>`` on a prim overrides that :class:`~silkflame_warp.FlameParams` field for its
flames (a number, or a 3-vector for ``wind`` and ``air``; time-sampled with ``follow``: keyed over time)."""


@dataclass(frozen=True)
class Emit:
    """Where a scene's flames come from: prims and a mesh of a USD stage.

    Attributes:
        stage: The USD stage (`.usda`, `.usdc`, `.usd`, `.usdz`), a path relative to the scene file. It is
            only read, never written.
        prims: Glob patterns over prim paths (`*` and `?` within a path segment, `**` across segments):
            every Xformable prim a pattern matches carries one flame at its world transform's origin, along
            the prim's +Y, turned as the transform turns (its scale is not used). With neither `prims` nor
            `surface`, the prims whose bool attribute `silkflame:emit` is true.
        surface: The path of a Mesh prim: `count` flames scattered over its faces, area-weighted, each
            standing on its face (see `upright`).
        count: Flames scattered over `surface`, >= 1 (with `surface` only, and needed by it).
        seed: Seeds the scatter over `surface`, >= 0; the scene's `seed` when not given.
        upright: How each flame on `surface` stands: its up vector blends its face's normal (0) with world +Y
            (1), 0 .. 1.
        follow: Follow the stage's animation: each flame's base keeps to its prim's world transform (composed
            through every ancestor) and, on a mesh whose points are time-sampled, to its face (by barycentric
            coordinates, turned with the face), over the stage's time codes from start to end. False: the
            flames stand where the stage has them at its start time code.
    """

    stage: Any = None
    prims: Any = None
    surface: Any = None
    count: Any = None
    seed: Any = None
    upright: Any = 0.0
    follow: Any = False

    def __post_init__(self) -> None:
        if not isinstance(self.stage, (str, Path)) or not str(self.stage):
            raise ParamError(f"emit.stage = {self.stage!r}: must name a USD stage file (a path relative to the "
                             "scene file)")
        object.__setattr__(self, "stage", Path(self.stage))
        prims = [self.prims] if isinstance(self.prims, str) else self.prims
        if prims is not None and (not isinstance(prims, (list, tuple)) or not prims
                                  or not all(isinstance(p, str) and p.startswith("/") for p in prims)):
            raise ParamError(f"emit.prims = {self.prims!r}: must be a list of prim path patterns, each starting "
                             "with '/' (e.g. \"/World/Torches/*\")")
        object.__setattr__(self, "prims", None if prims is None else tuple(prims))
        if self.surface is not None and not (isinstance(self.surface, str) and self.surface.startswith("/")):
            raise ParamError(f"emit.surface = {self.surface!r}: must be the path of a Mesh prim, starting with '/'")
        if self.surface is None and self.count is not None:
            raise ParamError(f"emit.count = {self.count!r} applies to emit.surface, and no surface was given")
        if self.surface is not None and self.count is None:
            raise ParamError("emit.count is missing: give the number of flames scattered over emit.surface (>= 1)")
        if self.count is not None:
            object.__setattr__(self, "count", check_int("emit.count", self.count, 1))
        if self.seed is not None:
            object.__setattr__(self, "seed", check_int("emit.seed", self.seed, 0))
        object.__setattr__(self, "upright", check_real("emit.upright", self.upright, 0.0, 1.0, upper_open=False))
        if not isinstance(self.follow, (bool, np.bool_)):
            raise ParamError(f"emit.follow = {self.follow!r}: must be true or false")

    @property
    def marked(self) -> bool:
        """Whether the flames are the prims marked with :data:`EMIT_ATTRIBUTE` (no prims, no surface named)."""
        return self.prims is None and self.surface is None


@dataclass(frozen=True)
class Shot:
    """The layout stage a scene's flames were placed from, and its clock.

    Attributes:
        stage: The stage's file, as it was opened.
        time_codes_per_second: The stage's ``timeCodesPerSecond``.
        start: The stage's start time code: the scene's time 0.
        end: The stage's end time code (its last sample where it authors no range).
        prims: Per flame, the path of the prim it came from (a surface's flames: the mesh's).
    """

    stage: str
    time_codes_per_second: float
    start: float
    end: float
    prims: tuple[str, ...] = field(default=())

    def __post_init__(self) -> None:
        check_real("time_codes_per_second", self.time_codes_per_second, 0.0, lower_open=True)
        if not (math.isfinite(self.start) and math.isfinite(self.end) and self.start <= self.end):
            raise ParamError(f"shot time codes {self.start!r} .. {self.end!r}: must be finite, start <= end")
        object.__setattr__(self, "prims", tuple(self.prims))

    @property
    def seconds(self) -> float:
        """The shot's length, seconds: from its start time code to its end."""
        return (self.end - self.start) / self.time_codes_per_second

    def time_code(self, t):
        """The stage's time code at scene time ``t`` (seconds, a number or an array)."""
        return self.start + np.asarray(t, dtype=np.float64) * self.time_codes_per_second

    def slice(self, start: int, stop: int) -> Shot:
        """The shot of flames ``start .. stop - 1``."""
        return Shot(self.stage, self.time_codes_per_second, self.start, self.end, self.prims[start:stop])


@dataclass(frozen=True, eq=False)
class Placement:
    """What a stage says of a scene's flames: what a reader of :class:`Emit` returns.

    Attributes:
        offsets: ``(n, 3)`` float64 world position of each flame's base at the scene's time 0, metres.
        orient: ``(n, 3)`` float64 rest orientation of each flame, Euler XYZ degrees.
        motion: One :class:`~silkflame_warp.Motion` (or None: still) per flame, or None: all still.
        params: :class:`~silkflame_warp.FlameParams` field to a tuple of one value per flame: the flame's own
            (a number, a 3-vector, or a :class:`~silkflame_warp.Curve`), or None where the scene file's value
            stands.
        shot: The stage's clock and each flame's prim.
    """

    offsets: np.ndarray
    orient: np.ndarray
    motion: tuple | None
    params: dict[str, tuple]
    shot: Shot
