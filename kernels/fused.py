"""A fused step for the plain model: many steps of every flame in one launch, one thread per flame.

The reference path (:mod:`.springs`, :mod:`.integrate`) takes four launches per step: zero the
forces, one thread per (flame, spring) adding each spring's force to its ends with atomics, one
thread per (flame, point) integrating, and a clock tick. Here one thread owns one flame and runs
every step asked for, each in one pass over the points in order. At point p it evaluates the
springs from p to later points (the grid offsets of
:func:`~silkflame_warp.core.topology.spring_offsets`), adds their forces to what the springs from
earlier points left in p's slot of the flame's force row, subtracts each from its other end's
slot, and integrates p at once: every spring at p has then been evaluated, and the later
points it reaches still hold their positions from before the step. No other thread writes the
row, so there are no atomics, and the row is read, written and cleared in the same pass. The
arithmetic is the reference's (:func:`~.springs.spring_force`, the same integrator and wind
gate); each point sums its springs in a different order, so results agree with the reference
path to rounding.

Only the plain model is covered: no colliders, no heat model.

On the CPU a launch's threads run one after another on one core. :class:`FusedStepper` splits
the flames into one slice per core and launches the slices from that many host threads (a CPU
launch does not hold Python's global interpreter lock), so the cores step disjoint flames at once.
"""

from __future__ import annotations

import functools
import os
from itertools import pairwise

import warp as wp

from .direct import Curves, directed_params, directed_pose
from .integrate import (
    FlameInputs,
    StepOutputs,
    air_drag,
    flame_inputs,
    load_flame,
    step_moving_point,
    step_outputs,
    step_point,
    wind_is_on,
)
from .springs import family_value, offsets_matrix, spring_force
from .stepper import RecordedStepper, covers_plain_model_only


@functools.cache
def step_flames(width: int, height: int, offsets: tuple[tuple[int, int, int], ...],
                direction: int = 0) -> wp.Kernel:
    """The fused step kernel for a ``width`` x ``height`` grid whose springs join each point to the point
    ``offsets`` away (:func:`~silkflame_warp.core.topology.spring_offsets`); compiled once per grid and
    ``direction`` (0 plain; 1 with moving bases and curves, read at every step: :mod:`.direct`; 2 with
    air drag too).
    """
    n_points = width * height
    n_offsets = len(offsets)
    offsets_m = offsets_matrix(offsets)

    @wp.kernel(module="unique", enable_backward=False, module_options={"max_unroll": n_offsets})
    def step_flames(
        n_steps: int,
        # Model:
        point_free: wp.array(dtype=float),
        rest_points: wp.array(dtype=wp.vec3),
        offsets: wp.array(dtype=wp.vec3d),
        dt: wp.float64,
        # Data in:
        flames_in: FlameInputs,
        curves_in: Curves,
        clock_in: wp.array(dtype=wp.int64),
        # Data out:
        f_out: wp.array2d(dtype=wp.vec3),
        state_out: StepOutputs,
        base_out: wp.array(dtype=wp.vec3d),
    ):
        """Advance one flame by ``n_steps`` steps of semi-implicit Euler, steps ``clock_in[0]`` onwards.

        One thread per flame, one pass over the points per step (the force row is cleared at the
        start and left clear). Each spring (a, b), with d = x_b - x_a, n = d / |d|, adds
        (k (|d| - L0) + c ((v_b - v_a) . n)) n to f_a and subtracts it from f_b (a spring of zero
        length adds nothing), from the positions and velocities before the step; then every point
        takes :func:`~.integrate.step_point`: a free one v <- v + dt (f + buoyancy + wind) / m,
        x <- x + dt v, with the wind gated by :func:`~.integrate.wind_is_on`, recording the step if
        its new position is not finite; a pinned one keeps its position with zero velocity. The
        clock is only read: the caller advances it by ``n_steps`` afterwards
        (:func:`~.integrate.advance_clock`). Directed, each step reads the flame's parameters at its
        middle and its base's pose at its end (:func:`~.direct.directed_params`, :func:`~.direct.directed_pose`),
        and every point takes :func:`~.integrate.step_moving_point`.
        """
        flame = wp.tid()
        xf = state_out.x[flame]
        vf = state_out.v[flame]
        ff = f_out[flame]
        start = clock_in[0]
        h = float(dt)
        props = load_flame(flames_in, flame)
        constants = props
        gain = h * props.inv_mass
        base, turn, shift = wp.vec3d(0.0), wp.quat_identity(), wp.vec3(0.0)
        decay, drift = float(1.0), wp.vec3(0.0)
        if wp.static(direction > 0):  # where the last call left the base
            base = wp.vec3d(base_out[flame])
        for p in range(n_points):
            ff[p] = wp.vec3(0.0)
        for i in range(n_steps):
            step = start + wp.int64(i)
            if wp.static(direction > 0):
                props = directed_params(constants, curves_in, flame, step, dt)
                end, turn = directed_pose(curves_in, flame, step, dt)
                gain = h * props.inv_mass
                decay, drift = air_drag(props.drag, props.air, gain)
                end = offsets[flame] + end
                shift = wp.vec3(end - base)
                base = end
            windy = wind_is_on(step, dt, props.phase, props.on, props.off)
            for row in range(height):
                for col in range(width):
                    p = row * width + col
                    pos = xf[p]
                    vel = vf[p]
                    force = ff[p]  # what the springs from earlier points left here
                    for e in range(n_offsets):
                        rows = offsets_m[e, 0]
                        cols = offsets_m[e, 1]
                        if row + rows < height and col + cols >= 0 and col + cols < width:
                            b = p + rows * width + cols
                            pull = spring_force(pos, xf[b], vel, vf[b], family_value(props.k, offsets_m[e, 2]),
                                                family_value(props.rest, offsets_m[e, 2]), props.c)
                            force = force + pull
                            ff[b] = ff[b] - pull
                    ff[p] = wp.vec3(0.0)  # for the next step
                    if wp.static(direction == 2):  # air drag
                        vel = vel * decay + drift
                    if wp.static(direction > 0):
                        pos, vel = step_moving_point(point_free[p] != 0.0, pos, vel, force, props.buoyancy, windy,
                                                     props.push, gain, h, shift, rest_points[p],
                                                     turn, True, state_out.first_nonfinite, state_out.failed, flame,
                                                     step)
                    else:
                        pos, vel = step_point(point_free[p] != 0.0, pos, vel, force, props.buoyancy, windy,
                                              props.push, gain, h, True, state_out.first_nonfinite, state_out.failed,
                                              flame, step)
                    vf[p] = vel
                    xf[p] = pos
        if wp.static(direction > 0):
            base_out[flame] = base

    return step_flames


class FusedStepper(RecordedStepper):
    """The fused variant: steps a model's flames with :func:`step_flames`, then advances the clock.

    On CUDA every call is one launch of every flame (then the clock's). On the CPU the flames are
    split into ``workers`` contiguous slices (default: one per core, at most one per flame), each
    launched from its own host thread; the launches are recorded once, so a call only sets the
    step count and runs them. It covers the plain model only and is the fastest variant on the CPU.

    Args:
        model: The model (plain: no colliders, no heat).
        state: Its state.
        control: Its control (the flames' parameters).
        dt: Seconds per step.
        before_frame: Unused: the plain model has no colliders to place.
        workers: Host threads on the CPU; ``None`` for one per core.
    """

    name = "fused"

    @classmethod
    def limitation(cls, scene, device) -> str | None:
        return covers_plain_model_only(cls.name, scene)

    @classmethod
    def step_kernel(cls, topology, direction: int = 0) -> wp.Kernel:
        return step_flames(*topology.grid, direction)

    @classmethod
    def speed_rank(cls, device) -> int:
        return 1

    def __init__(self, model, state, control, dt: float, before_frame=None, workers: int | None = None):
        super().__init__(model, state, control, dt, before_frame)
        n = model.n_flames
        workers = 1 if model.device.is_cuda else max(1, min(n, workers or os.cpu_count() or 1))
        bounds = [n * i // workers for i in range(workers + 1)]
        kernel = self.step_kernel(model.topology, control.direction)
        self._use([
            wp.launch(kernel, dim=hi - lo,
                      inputs=[0, model.point_free, model.rest_points, model.offsets_device[lo:hi], wp.float64(dt),
                              flame_inputs(control, lo, hi), control.curves_slice(lo, hi), state.clock],
                      outputs=[state.f[lo:hi], step_outputs(state, lo, hi), control.base[lo:hi]],
                      device=model.device, record_cmd=True)
            for lo, hi in pairwise(bounds) if hi > lo
        ])

    @property
    def workers(self) -> int:
        """How many launches (host threads on the CPU) a call makes."""
        return len(self._launches)
