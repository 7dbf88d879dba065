"""Warp kernels of the flame model, one module per concern, each with a host-side launcher.

Kernels are pure functions of their arguments, inputs first and outputs last. Launchers take
``(model, state, ...)`` and launch with explicit inputs, outputs and device.
"""

from .collide import collide_points, launch_collide_points
from .fused import FusedStepper, step_flames
from .heat import launch_update_heat, update_heat
from .integrate import (
    advance_clock,
    earliest_nonfinite,
    earliest_nonfinite_step,
    integrate_points,
    launch_advance_clock,
    launch_integrate_points,
    launch_set_rest_pose,
    set_rest_pose,
)
from .raster import (
    draw_lines,
    launch_draw_lines,
    launch_project_points,
    launch_rasterize_triangles,
    launch_resolve_blended,
    launch_resolve_colour,
    project_points,
    rasterize_triangles,
    resolve_blended,
    resolve_colour,
)
from .springs import eval_spring_forces, launch_eval_spring_forces
from .tiled import TiledStepper, step_flames_tiled

__all__ = [
    "FusedStepper",
    "TiledStepper",
    "advance_clock",
    "collide_points",
    "draw_lines",
    "earliest_nonfinite",
    "earliest_nonfinite_step",
    "eval_spring_forces",
    "integrate_points",
    "launch_advance_clock",
    "launch_collide_points",
    "launch_draw_lines",
    "launch_eval_spring_forces",
    "launch_integrate_points",
    "launch_set_rest_pose",
    "launch_project_points",
    "launch_rasterize_triangles",
    "launch_resolve_blended",
    "launch_resolve_colour",
    "launch_update_heat",
    "project_points",
    "rasterize_triangles",
    "resolve_blended",
    "resolve_colour",
    "set_rest_pose",
    "step_flames",
    "step_flames_tiled",
    "update_heat",
]
