"""A tiled step for the plain model: one thread block per flame, its points in shared memory.

One block owns one flame and runs every step asked for in one launch. At the start the block
loads its flame's positions and velocities from device memory, every load issued before the one
barrier that follows (a register tile each, copied into shared memory at once), and works out
each point's links once: which of its springs have another end on the grid, and whether the
point is free. At the end it copies the state back. In between nothing leaves the chip: per step
each lane gathers the forces on its point from its grid neighbours (each spring is evaluated once
from each end, so no two lanes write the same force and there are no atomics), integrates it, and
writes the result into the other half of a double buffer, so that every lane reads the state of
the step before. A barrier follows each write (``wp.tile_scatter_masked``). A missing neighbour is
taken to be the point itself, a spring of zero length and so zero force, so the loop over springs
has no branch. Device memory then sees each point's state read and written once per launch:
48 bytes per point, however many steps the launch runs.

In a call of few steps over many flames a block owns :data:`TURNS` consecutive flames instead and
steps them one after another, each lane holding its points of the next flame in registers, loaded
while it steps this one, so that moving the state in and out overlaps the stepping
(:func:`default_turns`, :data:`TURNS_MAX_STEPS`).

The arithmetic per spring and per point is the reference's (:func:`~.springs.spring_force`, the
same integrator and wind gate), compiled with fast math (approximate division and square root),
and each point sums its springs in neighbour order rather than spring order, so results agree
with the reference path to rounding, not bit for bit.

Only the plain model is covered: no colliders, no heat model. The kernel is specialised to the
cloth's grid (a tile's shape is fixed when it is compiled), and a block holds its flame in
:data:`SHARED_BYTES_PER_POINT` bytes a point; :meth:`TiledStepper.fits` says whether a cloth fits.

The per-flame parameters arrive as one :class:`~.integrate.FlameInputs` struct of arrays (views of
the control's own arrays: the memory layout is that of one argument per array), read and applied
through the same :func:`~.integrate.load_flame` and :func:`~.integrate.step_point` as in the other
variants, so every variant has the same integrator by construction (what the struct costs:
bench/NOTES.md). The kernel's parts are Warp functions forced inline (``inline=True``): each
compiles into the kernel as if it were written there, with the grid's numbers as constants.

On the CPU, Warp runs one lane per block (unless its cooperative CPU blocks are enabled, as the
tests do to run the kernel with its lanes), which then walks all of its flame's points, and a launch
runs on one core, so this variant is slower there than the thread-per-flame one (:mod:`.fused`);
it is built for CUDA.
"""

from __future__ import annotations

import functools
from typing import Any

import warp as wp

from .direct import Curves, directed_params, directed_pose
from .integrate import Flame, FlameInputs, air_drag, load_flame, pinned_point, step_moving_point, step_point, wind_is_on
from .springs import family_value, offsets_matrix, spring_force
from .stepper import RecordedStepper, covers_plain_model_only

point_state = wp.types.vector(length=6, dtype=float)
"""A point's position and velocity, one shared-memory element: one write (and barrier) per point and step."""

GATE_STEPS = 32
"""Steps whose wind gates (directed: whole inputs) the lanes compute together, one step per lane, ahead of
stepping them."""

SHARED_BYTES_PER_POINT = 2 * 24 + 4
"""Shared memory per point: position and velocity, float32, double-buffered, and its links (an int)."""

step_inputs = wp.types.vector(length=17, dtype=float)
"""What a directed step of a flame reads, one shared-memory element: its spring constants, rest lengths and
damping, ``dt / m``, buoyancy, wind and whether it blows, and the air drag's decay and drift
(:func:`plan_directed`); the base's pose at the step's end is in entries of its own."""

DIRECTED_STEP_BYTES = 17 * 4 + 24 + 16
"""Shared memory of a directed step's entries in the table: its :data:`step_inputs`, the base's world
translation (float64) and rotation."""


@wp.func
def pack_state(pos: wp.vec3, vel: wp.vec3) -> point_state:
    return point_state(pos[0], pos[1], pos[2], vel[0], vel[1], vel[2])


@wp.func
def point_pos(s: point_state) -> wp.vec3:
    return wp.vec3(s[0], s[1], s[2])


@wp.func
def point_vel(s: point_state) -> wp.vec3:
    return wp.vec3(s[3], s[4], s[5])


@wp.func(inline=True)
def read_point(states: Any, old: int, q: int):
    """Point ``q``'s ``(position, velocity)`` in half ``old`` of ``states``."""
    me = wp.tile_extract(states, old, q)
    return point_pos(me), point_vel(me)


@wp.func(inline=True)
def gate_wind(gates: Any, step: wp.int64, dt: wp.float64, props: Flame, lane: int, lanes: int):
    """Whether the wind acts in each of the :data:`GATE_STEPS` steps from ``step`` on, into ``gates``, a
    step per lane."""
    for ahead in range(0, GATE_STEPS, lanes):
        j = ahead + lane
        ok = j < GATE_STEPS
        gate = wind_is_on(step + wp.int64(j), dt, props.phase, props.on, props.off)
        wp.tile_scatter_masked(gates, wp.where(ok, j, 0), wp.where(gate, 1, 0), ok)


@wp.func
def pack_inputs(props: Flame, gain: float, windy: bool, decay: float, drift: wp.vec3) -> step_inputs:
    return step_inputs(props.k[0], props.k[1], props.k[2], props.rest[0], props.rest[1], props.rest[2], props.c, gain,
                       props.buoyancy, props.push[0], props.push[1], props.push[2], wp.where(windy, 1.0, 0.0), decay,
                       drift[0], drift[1], drift[2])


@wp.func
def unpack_inputs(s: step_inputs):
    """``(parameters, gain, windy, decay, drift)`` of an entry of :func:`pack_inputs`; of the parameters only
    those a step reads are set."""
    props = Flame()
    props.k = wp.vec3(s[0], s[1], s[2])
    props.rest = wp.vec3(s[3], s[4], s[5])
    props.c = s[6]
    props.buoyancy = s[8]
    props.push = wp.vec3(s[9], s[10], s[11])
    return props, s[7], s[12] != 0.0, s[13], wp.vec3(s[14], s[15], s[16])


@wp.func
def directed_entry(flames_in: FlameInputs, curves_in: Curves, flame: int, step: wp.int64, dt: wp.float64,
                   h: float) -> step_inputs:
    """Flame ``flame``'s table entry for step ``step``: its parameters at the step's middle, packed."""
    props = directed_params(load_flame(flames_in, flame), curves_in, flame, step, dt)
    gain = h * props.inv_mass
    decay, drift = air_drag(props.drag, props.air, gain)
    return pack_inputs(props, gain, wind_is_on(step, dt, props.phase, props.on, props.off), decay, drift)


@wp.func(inline=True)
def plan_directed(table: Any, ends: Any, spins: Any, k0: int, n_steps: int, n_turns: int, first_flame: int,
                  start: wp.int64, dt: wp.float64, flames_in: FlameInputs, curves_in: Curves,
                  offsets: wp.array(dtype=wp.vec3d), lane: int, lanes: int, planned: int, side: bool):
    """The inputs of the ``planned`` directed steps from the block's ``k0``-th on (its steps counted over its
    flames in turn, ``n_steps`` each), a step per lane: each flame's parameters at the step's middle
    (:func:`~.direct.directed_params`) into ``table`` (packed, :func:`pack_inputs`), then its base's pose at
    the step's end (:func:`~.direct.directed_pose`) into ``ends`` (the world translation, float64) and
    ``spins`` (the rotation), ``planned`` entries each. Every lane of a block then reads the step's entries
    instead of evaluating the curves itself. A lane holds a step's parameters or its pose, not both (the plan
    sets the kernel's registers: bench/NOTES.md): it works out its step's parameters, then its pose; or, with
    ``side`` (a compile-time choice, for blocks of at least ``2 * planned`` lanes), the ``2 * planned`` tasks
    (every step's parameters, then every step's pose) go to the lanes a task each, so that both take one
    pass of curve latency. Every lane reaches every write (each a barrier), those without a task masked."""
    h = float(dt)
    tasks = wp.where(side, 2 * planned, planned)  # side: every step's parameters, then every step's pose
    for ahead in range(0, tasks, lanes):
        task = ahead + lane
        posing = side and task >= planned
        j = wp.where(posing, task - planned, task)
        k = k0 + j
        turn = k // n_steps
        ok = task < tasks and turn < n_turns
        flame = first_flame + turn
        step = start + wp.int64(k - turn * n_steps)
        slot = wp.where(ok, j, 0)
        planning, placing = ok and not posing, ok and (posing or not side)  # its parameters, its pose
        entry = step_inputs()
        if planning:
            entry = directed_entry(flames_in, curves_in, flame, step, dt, h)
        if not side:  # the parameters written before the pose is worked out: a lane holds one or the other
            wp.tile_scatter_masked(table, slot, entry, planning)
        end, spin = wp.vec3d(0.0), wp.quat_identity()
        if placing:
            path, spin = directed_pose(curves_in, flame, step, dt)
            end = offsets[flame] + path
        if side:
            wp.tile_scatter_masked(table, slot, entry, planning)
        wp.tile_scatter_masked(ends, slot, end, placing)
        wp.tile_scatter_masked(spins, slot, spin, placing)


@functools.cache
def _spring_sum(width: int, stencil: tuple[tuple[int, int, int], ...]) -> wp.Function:
    """The kernel's sum of a point's spring forces, for a grid ``width`` points across whose springs join
    each point to the points ``stencil`` away (both ways)."""
    n_springs = len(stencil)
    stencil_m = offsets_matrix(stencil)

    @wp.func(module="unique", inline=True)
    def spring_sum(states: Any, old: int, q: int, bits: int, pos: wp.vec3, vel: wp.vec3, props: Flame) -> wp.vec3:
        """The force of point ``q``'s springs on it, from half ``old`` of ``states``; bit e of ``bits`` is set
        when spring e's other end is on the grid (:func:`step_flames_tiled`'s links)."""
        force = wp.vec3(0.0)
        for e in range(n_springs):  # a missing neighbour is the point itself: zero force
            family = stencil_m[e, 2]
            linked = (bits & (1 << e)) != 0
            b = wp.where(linked, q + stencil_m[e, 0] * width + stencil_m[e, 1], q)
            other = wp.tile_extract(states, old, b)
            kf = family_value(props.k, family)
            lf = family_value(props.rest, family)
            force += spring_force(pos, point_pos(other), vel, point_vel(other), kf, lf, props.c)
        return force

    return spring_sum


@functools.cache
def _flame_parts(n_points: int) -> tuple:
    """The kernel's parts that move a flame of ``n_points`` points between device memory (or the lanes'
    registers) and shared memory: ``(load_first, take_flame, store_flame)``."""
    prefetch_chunks = -(-n_points // 32)

    @wp.func(module="unique", inline=True)
    def load_first(states: Any, x: wp.array2d(dtype=wp.vec3), v: wp.array2d(dtype=wp.vec3), flame: int):
        """Flame ``flame``'s points into the first half of ``states``, every load issued before the one
        barrier (a register tile each, then one copy in)."""
        xs = wp.tile_load(x, shape=(1, n_points), offset=(flame, 0), storage="register")
        vs = wp.tile_load(v, shape=(1, n_points), offset=(flame, 0), storage="register")
        wp.tile_assign(states, wp.tile_map(pack_state, xs, vs), offset=(0, 0))

    @wp.func(module="unique", inline=True)
    def take_flame(states: Any, prefetch: bool, px: Any, pv: Any, x: wp.array(dtype=wp.vec3),
                   v: wp.array(dtype=wp.vec3), row: wp.int64, lane: int, lanes: int):
        """The flame's points into the first half of ``states``: from the lanes' registers (``px``,
        ``pv``, a row per chunk of 32 points, with ``prefetch``) or, lane by lane, from device memory
        (``x`` and ``v`` one index a point, the flame's first at ``row``; register tiles loaded here
        would cost registers: bench/NOTES.md)."""
        if prefetch:
            for c in range(prefetch_chunks):
                p = lane + c * lanes
                ok = p < n_points
                wp.tile_scatter_masked(states, 0, wp.where(ok, p, 0), pack_state(px[c], pv[c]), ok)
        else:
            for first in range(0, n_points, lanes):
                p = first + lane
                ok = p < n_points
                q = wp.where(ok, p, 0)
                wp.tile_scatter_masked(states, 0, q, pack_state(x[row + wp.int64(q)], v[row + wp.int64(q)]), ok)

    @wp.func(module="unique", inline=True)
    def store_flame(states: Any, last: int, x: wp.array(dtype=wp.vec3), v: wp.array(dtype=wp.vec3), row: wp.int64,
                    lane: int, lanes: int):
        """Half ``last`` of ``states`` back into the flame whose first point is at ``row`` of ``x`` and ``v``."""
        for first in range(0, n_points, lanes):
            p = first + lane
            if p < n_points:
                s = wp.tile_extract(states, last, p)
                x[row + wp.int64(p)] = point_pos(s)
                v[row + wp.int64(p)] = point_vel(s)

    return load_first, take_flame, store_flame


@functools.cache
def step_flames_tiled(width: int, height: int, offsets: tuple[tuple[int, int, int], ...], turns: int = 1,
                      direction: int = 0, side: bool = False) -> wp.Kernel:
    """The tiled step kernel for a ``width`` x ``height`` grid whose springs join each point to the point
    ``offsets`` away (:func:`~silkflame_warp.core.topology.spring_offsets`), a block stepping ``turns``
    flames in turn; compiled once per grid, ``turns``, ``direction`` (0 plain; 1 directed: with moving
    bases and curves; 2 directed with air drag) and ``side`` (the directed plan's schedule,
    :func:`plan_directed`): with moving bases, curves and
    drag (:mod:`.direct`; ``base_out`` holds each base's world translation, read at the start and
    written at the end), each step reading the flame's parameters at its middle and its base's pose at
    its end from a table in shared memory that the lanes fill, a step each, for the block's next
    :data:`GATE_STEPS` steps, or, for flames in turn, for every step of the call before the first
    (:func:`plan_directed`, :func:`directed_table_steps`; evaluated by every lane at every step,
    the curves cost about as much as the springs: bench/NOTES.md), and its points taking
    :func:`~.integrate.step_moving_point` and :func:`~.integrate.pinned_point`.

    The kernel advances ``turns`` consecutive flames, one after another, by ``n_steps`` steps each, steps
    ``clock_in[0]`` onwards (the caller then advances the clock: :func:`~.integrate.advance_clock`);
    lane ``l`` of ``B`` handles points l, l + B, ... Per step a free point takes the sum of
    :func:`~.springs.spring_force` over its springs (the grid offsets, both ways) and
    :func:`~.integrate.step_point`; a pinned one keeps its position with zero velocity, its springs
    unsummed. The parts written out in the kernel (the links, the prefetch, a point's step) and its
    outputs, four arrays rather than a :class:`~.integrate.StepOutputs`, compile to other machine code
    and registers as functions or a struct (bench/NOTES.md), so they stay as they are.
    """
    n_points = width * height
    stencil = (*offsets, *((-rows, -cols, family) for rows, cols, family in offsets))
    n_springs = len(stencil)
    stencil_m = offsets_matrix(stencil)
    free_bit = 1 << n_springs
    prefetch_chunks = -(-n_points // 32)
    prefetch_matrix = wp.types.matrix(shape=(prefetch_chunks, 3), dtype=float)
    spring_sum = _spring_sum(width, stencil)
    load_first, take_flame, store_flame = _flame_parts(n_points)
    planned = directed_table_steps(turns)

    @wp.kernel(module="unique", enable_backward=False,
               module_options={"fast_math": True, "max_unroll": max(n_springs, prefetch_chunks)})
    def step_flames_tiled(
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
        x_out: wp.array2d(dtype=wp.vec3),
        v_out: wp.array2d(dtype=wp.vec3),
        x_points_out: wp.array(dtype=wp.vec3),
        v_points_out: wp.array(dtype=wp.vec3),
        first_nonfinite_out: wp.array(dtype=wp.int64),
        failed_out: wp.array(dtype=wp.int32),
        base_out: wp.array(dtype=wp.vec3d),
    ):
        """Advance ``turns`` flames in turn by ``n_steps`` steps each (see :func:`step_flames_tiled`)."""
        block, lane = wp.tid()
        lanes = wp.block_dim()
        n_flames = x_out.shape[0]
        states = wp.tile_empty(shape=(2, n_points), dtype=point_state, storage="shared")
        if wp.static(direction > 0):
            table = wp.tile_empty(shape=planned, dtype=step_inputs, storage="shared")
            ends = wp.tile_empty(shape=planned, dtype=wp.vec3d, storage="shared")
            spins = wp.tile_empty(shape=planned, dtype=wp.quat, storage="shared")
        else:
            gates = wp.tile_empty(shape=GATE_STEPS, dtype=int, storage="shared")
        first_flame = block * turns
        load_first(states, x_out, v_out, first_flame)
        # per point, once a launch: bit e set when spring e's other end is on the grid, free_bit when free
        links = wp.tile_empty(shape=n_points, dtype=int, storage="shared")
        for first in range(0, n_points, lanes):
            p = first + lane
            ok = p < n_points
            q = wp.where(ok, p, 0)
            row = q // width
            col = q - row * width
            bits = wp.where(point_free[q] == 0.0, 0, free_bit)
            for e in range(n_springs):
                r = row + stencil_m[e, 0]
                cc = col + stencil_m[e, 1]
                if r >= 0 and r < height and cc >= 0 and cc < width:
                    bits = bits | (1 << e)
            wp.tile_scatter_masked(links, q, bits, ok)
        start = clock_in[0]
        h = float(dt)
        # with 32 lanes or more, each lane holds its points of the next flame in registers (px, pv)
        prefetch = turns > 1 and lanes * prefetch_chunks >= n_points
        px, pv = prefetch_matrix(), prefetch_matrix()
        n_turns = wp.min(turns, n_flames - first_flame)  # known at run time only, so the loop is never unrolled
        if wp.static(direction > 0 and turns > 1):  # every step of the call, planned once, out of the loops
            plan_directed(table, ends, spins, 0, n_steps, n_turns, first_flame, start, dt, flames_in, curves_in,
                          offsets, lane, lanes, planned, wp.static(side))
        for turn in range(n_turns):
            flame = first_flame + turn
            origin = wp.int64(flame) * wp.int64(n_points)  # its first point in x_points_out and v_points_out
            if turn > 0:  # this flame's points: from the lanes' registers, or (fewer lanes) from device memory
                take_flame(states, prefetch, px, pv, x_points_out, v_points_out, origin, lane, lanes)
            if prefetch and turn + 1 < n_turns:  # the next flame's points, loading while this one steps
                for c in range(prefetch_chunks):
                    at = origin + wp.int64(n_points + wp.min(lane + c * lanes, n_points - 1))
                    px[c] = x_points_out[at]
                    pv[c] = v_points_out[at]
            base, spin, shift = wp.vec3d(0.0), wp.quat_identity(), wp.vec3(0.0)
            decay, drift = float(1.0), wp.vec3(0.0)
            if wp.static(direction > 0):  # where the last call left the base; the rest comes from the table
                base = wp.vec3d(base_out[flame])
            else:  # the flame's parameters, the same every step
                props = load_flame(flames_in, flame)
                gain = h * props.inv_mass
            for i in range(n_steps):
                step = start + wp.int64(i)
                windy = False
                if wp.static(direction > 0):  # the step's entry of the table, its planned steps a lane each
                    k = turn * n_steps + i
                    if wp.static(turns == 1):  # one flame a block plans here; flames in turn did before the loops
                        if k % planned == 0:
                            plan_directed(table, ends, spins, k, n_steps, n_turns, first_flame, start, dt, flames_in,
                                          curves_in, offsets, lane, lanes, planned, wp.static(side))
                    props, gain, windy, decay, drift = unpack_inputs(wp.tile_extract(table, k % planned))
                    spin = wp.tile_extract(spins, k % planned)
                    end = wp.tile_extract(ends, k % planned)
                    shift = wp.vec3(end - base)
                    base = end
                else:
                    if i % GATE_STEPS == 0:  # the next GATE_STEPS steps' wind gates, a step per lane
                        gate_wind(gates, step, dt, props, lane, lanes)
                    windy = wp.tile_extract(gates, i % GATE_STEPS) != 0
                old = i % 2
                for first in range(0, n_points, lanes):
                    p = first + lane
                    ok = p < n_points
                    q = wp.where(ok, p, 0)
                    pos, vel = read_point(states, old, q)
                    bits = wp.tile_extract(links, q)
                    if (bits & free_bit) == 0:
                        if wp.static(direction > 0):
                            pos, vel = pinned_point(rest_points[q], spin, pos, shift, h)
                        else:
                            vel = wp.vec3(0.0)
                    else:
                        force = spring_sum(states, old, q, bits, pos, vel, props)
                        if wp.static(direction == 2):  # air drag
                            vel = vel * decay + drift
                        if wp.static(direction > 0):
                            pos, vel = step_moving_point(True, pos, vel, force, props.buoyancy, windy, props.push,
                                                         gain, h, shift, rest_points[q], spin, ok, first_nonfinite_out,
                                                         failed_out, flame, step)
                        else:
                            pos, vel = step_point(True, pos, vel, force, props.buoyancy, windy, props.push, gain, h,
                                                  ok, first_nonfinite_out, failed_out, flame, step)
                    wp.tile_scatter_masked(states, 1 - old, q, pack_state(pos, vel), ok)
            store_flame(states, n_steps % 2, x_points_out, v_points_out, origin, lane, lanes)
            if wp.static(direction > 0):
                if lane == 0:
                    base_out[flame] = base

    return step_flames_tiled


TURNS = 8
"""Flames a prefetching block steps one after another (:func:`default_turns`)."""

TURNS_MAX_STEPS = 6
"""The most steps a call may have for its blocks to take flames in turn. Moving a flame's state in
and out of the chip costs about as much as a step, so hiding it pays in short calls; in longer ones
the prefetch's registers (about twice as many: half the warps a multiprocessor) cost more than it
hides. Where the two cross was measured (bench/NOTES.md, round six)."""


def directed_table_steps(turns: int) -> int:
    """Steps the table of a directed kernel stepping ``turns`` flames in turn holds: :data:`GATE_STEPS`, planned
    anew every :data:`GATE_STEPS` steps, for one flame a block; every step of the call
    (:data:`TURNS_MAX_STEPS` for each flame), planned once before the first, for flames in turn. A plan inside
    the loops over the flames and steps keeps what it needs beside what they hold, and sets the kernel's
    registers (188 a lane against 142 for eight in turn: bench/NOTES.md)."""
    return GATE_STEPS if turns == 1 else turns * TURNS_MAX_STEPS


def _block_slots(device) -> int:
    """Blocks the device's multiprocessors hold at once, at most 32 each."""
    return 32 * device.sm_count


def default_turns(n_flames: int, block_dim: int, device) -> int:
    """Flames a block steps in turn, the next one's points loading into its lanes' registers while
    it steps one: :data:`TURNS` for one-warp blocks on CUDA with flames enough for every
    multiprocessor's 32 block slots that many times over, else 1 (no prefetch)."""
    if device.is_cuda and block_dim == 32 and n_flames >= TURNS * _block_slots(device):
        return TURNS
    return 1


def default_block_dim(n_points: int, n_flames: int, device) -> int:
    """Lanes per block: while the flames leave multiprocessors idle, one per point (rounded up to whole
    warps of 32, at most 256) to finish each step soonest; once they fill every multiprocessor's 32
    block slots, one warp, whose barriers cost least."""
    if device.is_cuda and n_flames >= _block_slots(device):
        return 32
    return min(256, -(-n_points // 32) * 32)


class TiledStepper(RecordedStepper):
    """The tiled variant: steps a model's flames with :func:`step_flames_tiled`, then advances the clock.

    Every call is one launch (then the clock's): of one block per flame, or, for a call of few
    steps with flames enough (:func:`default_turns`), of one block per :data:`TURNS` flames, each
    block loading the next flame while it steps one. The launches are recorded once, so a call
    only sets the step count and runs one; control and state arrays are rewritten in place
    elsewhere, so the recorded launches stay valid. It covers the plain model
    only, in cloths that fit one block's shared memory (:meth:`fits`), needs no force array, and
    is the fastest variant on CUDA (on the CPU, slower than the fused one).

    Args:
        model: The model (plain: no colliders, no heat).
        state: Its state.
        control: Its control (the flames' parameters).
        dt: Seconds per step.
        before_frame: Unused: the plain model has no colliders to place.
        block_dim: Lanes per block; ``None`` for :func:`default_block_dim`.
        turns: Flames a block steps one after another in calls of at most :data:`TURNS_MAX_STEPS`
            steps, prefetching the next (longer calls take one flame a block); ``None`` for
            :func:`default_turns`.
    """

    name = "tiled"
    uses_forces = False

    @staticmethod
    def fits(n_points: int, device, directed: bool = False) -> bool:
        """Whether a flame of ``n_points`` points fits one block's shared memory on ``device``
        (on the CPU, where tiles live on the stack, 48 KiB), in the plain kernels or the ``directed``
        ones (their table: :func:`directed_table_steps` entries of :data:`DIRECTED_STEP_BYTES`)."""
        limit = device.max_shared_memory_per_block if device.is_cuda else 48 * 1024
        steps = max(directed_table_steps(1), directed_table_steps(TURNS))  # the larger of the two kernels' tables
        table = steps * DIRECTED_STEP_BYTES if directed else 4 * GATE_STEPS
        return n_points * SHARED_BYTES_PER_POINT + table <= limit

    @classmethod
    def limitation(cls, scene, device) -> str | None:
        plain = covers_plain_model_only(cls.name, scene)
        if plain is None:
            return cls.control_limitation(scene.cloth.n_points, device, scene.directed)
        return plain

    @classmethod
    def control_limitation(cls, n_points: int, device, directed: bool) -> str | None:
        if not cls.fits(n_points, device, directed):
            return f"a {n_points}-point {'directed ' if directed else ''}flame does not fit the tiled variant's " \
                   "shared memory"
        return None

    @classmethod
    def step_kernel(cls, topology, direction: int = 0) -> wp.Kernel:
        return step_flames_tiled(*topology.grid, 1, direction)

    @classmethod
    def kernels(cls, topology, direction: int = 0) -> list[wp.Kernel]:
        return [*super().kernels(topology, direction), step_flames_tiled(*topology.grid, TURNS, direction)]

    @classmethod
    def speed_rank(cls, device) -> int:
        return 2 if device.is_cuda else -1

    def __init__(self, model, state, control, dt: float, before_frame=None, block_dim: int | None = None,
                 turns: int | None = None):
        super().__init__(model, state, control, dt, before_frame)
        self.block_dim = block_dim or default_block_dim(model.n_points, model.n_flames, model.device)
        self.turns = turns or default_turns(model.n_flames, self.block_dim, model.device)

        def record(turns: int):
            side = control.direction > 0 and self.block_dim >= 2 * directed_table_steps(turns)
            return wp.launch_tiled(
                step_flames_tiled(*model.topology.grid, turns, control.direction, side),
                dim=[-(-model.n_flames // turns)],
                inputs=[0, model.point_free, model.rest_points, model.offsets_device, wp.float64(dt), control.flames,
                        control.curves, state.clock],
                outputs=[state.x, state.v, state.x.flatten(), state.v.flatten(), state.first_nonfinite, state.failed,
                         control.base],
                block_dim=self.block_dim,
                device=model.device, record_cmd=True)

        self._use([record(1)])
        self._in_turn = [record(self.turns)] if self.turns > 1 else self._launches

    def _launches_for(self, n_steps: int) -> list:
        return self._in_turn if n_steps <= TURNS_MAX_STEPS else self._launches
