"""Warp kernels of the flame model, one module per concern, each with a host-side launcher.

Kernels are pure functions of their arguments, inputs first and outputs last. Launchers take
``(model, state, ...)`` and launch with explicit inputs, outputs and device.
"""

from .integrate import advance_clock, integrate_points, launch_advance_clock, launch_integrate_points
from .springs import eval_spring_forces, launch_eval_spring_forces

__all__ = [
    "advance_clock",
    "eval_spring_forces",
    "integrate_points",
    "launch_advance_clock",
    "launch_eval_spring_forces",
    "launch_integrate_points",
]
