"""Stability of the explicit (semi-implicit Euler) integrator for a cloth and its parameters."""

from __future__ import annotations

import math

import numpy as np

from .params import ParamError
from .topology import Topology

__all__ = ["check_stability", "max_stable_dt"]


def max_stable_dt(topology: Topology, params: dict[str, np.ndarray]) -> np.ndarray:
    """Largest stable semi-implicit Euler step per flame, seconds.

    For a damped oscillator, semi-implicit Euler is stable iff dt^2 w^2 + 2 dt g < 4, where w^2
    and g bound the largest eigenvalues of M^-1 K and M^-1 C. With equal point masses m, a point
    whose springs have total stiffness S gives the bound w^2 <= 2 max(S) / m (and likewise for the
    dampers), which also covers the geometric stiffness of stretched springs. This returns the
    root of dt^2 w^2 + 2 dt g = 4 (air drag, a damper to the air on each point, adds drag / m
    to g), as ``4 / (g + sqrt(g^2 + 4 w^2))``: that form neither cancels
    nor overflows, so extreme parameters (a mass of 1e-300 kg, a damping of 1e39) give a limit of
    0 s (every step unstable) and a vanishing stiffness gives the damping's own limit.

    Args:
        topology: The cloth grid.
        params: Resolved per-flame parameters (:meth:`FlameParams.resolve`), or left with one row
            where a field is one value for every flame (``broadcast=False``).

    Returns:
        ``(n_flames,)`` float64; ``(1,)`` where every field it reads has one row.
    """
    k = np.stack(np.broadcast_arrays(params["stiffness"], params["shear_stiffness"], params["flexion_stiffness"]),
                 axis=1)
    rows = np.unique(topology.springs_per_point, axis=0)  # a handful of distinct neighbourhoods
    stiffness_sum = (k @ rows.T).max(axis=1)
    damper_count = rows.sum(axis=1).max()
    with np.errstate(over="ignore", divide="ignore"):
        w = np.sqrt(2.0 * stiffness_sum) / np.sqrt(params["mass"])
        g = (2.0 * damper_count * params["damping"] + params.get("drag", 0.0)) / params["mass"]
        return 4.0 / (g + np.hypot(g, 2.0 * w))


STABILITY_FIELDS = ("stiffness", "shear_stiffness", "flexion_stiffness", "damping", "mass", "drag")
"""The parameters the step's stability depends on: stiffer, more damped, more dragged or lighter is less stable."""


def check_stability(topology: Topology, params: dict[str, np.ndarray], sim_dt: float, substeps: int,
                    curves: dict | None = None) -> None:
    """Raise :class:`ParamError` naming the first flame whose step ``sim_dt`` is unstable, at any time.

    ``params`` as :func:`max_stable_dt` takes them: a field of one row stands for every flame. ``curves``
    (:meth:`~silkflame_warp.FlameParams.curves`) keys fields over time: each is checked at every key time
    of every curve, and between two such times at the least stable mix of its values at the two (each
    curve keeps between its keys to the values at their ends, so that covers every moment).
    """
    keyed = {name: c for name, c in (curves or {}).items() if name in STABILITY_FIELDS}
    if not keyed:
        _check(topology, params, sim_dt, substeps, "")
        return
    times = np.unique(np.concatenate([c.times for curve in keyed.values()
                                      for c in (curve if isinstance(curve, tuple) else (curve,))]))

    def at(t: float) -> dict[str, np.ndarray]:
        return {name: np.array([c(t) for c in curve]) if isinstance(curve, tuple) else np.atleast_1d(curve(t))
                for name, curve in keyed.items()}

    values = [at(t) for t in times]
    for t, now in zip(times, values):
        _check(topology, {**params, **now}, sim_dt, substeps, f" at t = {t:g} s")
    for (t0, a), (t1, b) in zip(zip(times, values), zip(times[1:], values[1:])):
        worst = {name: (np.minimum if name == "mass" else np.maximum)(a[name], b[name]) for name in keyed}
        _check(topology, {**params, **worst}, sim_dt, substeps, f" between t = {t0:g} s and {t1:g} s")


def _check(topology: Topology, params: dict[str, np.ndarray], sim_dt: float, substeps: int, when: str) -> None:
    """:func:`check_stability` of parameters in effect at one moment, ``when`` said in the message."""
    limit = max_stable_dt(topology, params)
    bad = np.flatnonzero(sim_dt >= limit)
    if bad.size:
        i = int(bad[0])
        at = {name: np.broadcast_to(params.get(name, 0.0), limit.shape)[i]
              for name in ("stiffness", "damping", "drag", "mass")}
        ratio = sim_dt * substeps / limit[i] if limit[i] > 0.0 else math.inf
        fix = (f"use substeps >= {math.floor(ratio) + 1} or a smaller frame_dt" if ratio < 2**53 else
               "no practical number of substeps reaches that: lower frame_dt, the stiffness, the damping or the "
               "drag, or raise the mass")
        drag = f", drag={at['drag']:g}" if at["drag"] else ""  # a damper to the air: named where it acts
        raise ParamError(
            f"time step {sim_dt:g} s (frame_dt / substeps) is unstable for flame {i}{when} "
            f"(stiffness={at['stiffness']:g}, "
            f"damping={at['damping']:g}{drag}, mass={at['mass']:g}): explicit integration needs a "
            f"step below {limit[i]:.4g} s; {fix}"
        )
