"""External forces (buoyancy, optionally heat-driven; impulse wind) and semi-implicit Euler integration,
and what every step variant shares: its inputs (:class:`FlameInputs`), its outputs
(:class:`StepOutputs`) and the rule for one point (:func:`step_point`)."""

from __future__ import annotations

import warp as wp


@wp.func
def wind_is_on(step: wp.int64, dt: wp.float64, phase: float, wind_on: float, wind_off: float) -> bool:
    """Whether the wind impulse acts during step ``step`` (from t = step dt to t + dt).

    The schedule starts on at t + phase = 0, stays on for ``wind_on`` seconds, then off for
    ``wind_off`` seconds, and repeats. A step is judged at its midpoint, so when the on/off times
    are whole multiples of dt the impulse covers exactly wind_on / dt steps per period, with no
    rounding at the boundaries.
    """
    period = wp.float64(wind_on) + wp.float64(wind_off)
    t = (wp.float64(step) + wp.float64(0.5)) * dt + wp.float64(phase)
    into = t - period * wp.floor(t / period)
    return into < wp.float64(wind_on)


@wp.struct
class FlameInputs:
    """The per-flame parameter arrays every step variant reads, ``(n_flames,)`` each.

    A struct of the control's own arrays (:attr:`~silkflame_warp.sim.control.Control.flames`): the
    memory layout is the control's, one array per field; only the kernels' argument lists are shorter.
    """

    stiffness: wp.array(dtype=wp.vec3)  # (structural, shear, flexion) spring constants, N/m
    rest_length: wp.array(dtype=wp.vec3)  # (structural, shear, flexion) rest lengths, metres
    damping: wp.array(dtype=float)  # N s/m
    inv_mass: wp.array(dtype=float)  # 1/kg
    buoyancy: wp.array(dtype=float)  # N per point, along +Y
    wind: wp.array(dtype=wp.vec3)  # N per point while on
    wind_on: wp.array(dtype=float)  # seconds
    wind_off: wp.array(dtype=float)  # seconds
    phase: wp.array(dtype=float)  # seconds
    drag: wp.array(dtype=float)  # N s/m, against the point's velocity relative to the air
    air: wp.array(dtype=wp.vec3)  # m/s, world


FLAME_FIELDS = tuple(FlameInputs.vars)
"""The fields of :class:`FlameInputs`, in order; each is the control's array of that name."""


@wp.struct
class StepOutputs:
    """What every step kernel writes: the state's positions and velocities (updated in place) and its
    record of non-finite positions (:class:`~silkflame_warp.sim.state.State`'s arrays of these names)."""

    x: wp.array2d(dtype=wp.vec3)  # (n_flames, n_points) positions, flame's local frame, metres
    v: wp.array2d(dtype=wp.vec3)  # (n_flames, n_points) velocities, m/s
    first_nonfinite: wp.array(dtype=wp.int64)  # (n_flames,) first step a position was not finite
    failed: wp.array(dtype=wp.int32)  # (1,) 1 once any flame has recorded one


@wp.struct
class Flame:
    """One flame's parameters for a step, read once per flame by :func:`load_flame`."""

    k: wp.vec3
    rest: wp.vec3
    c: float
    inv_mass: float
    buoyancy: float
    push: wp.vec3
    on: float
    off: float
    phase: float
    drag: float
    air: wp.vec3


@wp.func
def load_flame(flames: FlameInputs, flame: int) -> Flame:
    """Flame ``flame``'s parameters from the per-flame arrays."""
    out = Flame()
    out.k = flames.stiffness[flame]
    out.rest = flames.rest_length[flame]
    out.c = flames.damping[flame]
    out.inv_mass = flames.inv_mass[flame]
    out.buoyancy = flames.buoyancy[flame]
    out.push = flames.wind[flame]
    out.on = flames.wind_on[flame]
    out.off = flames.wind_off[flame]
    out.phase = flames.phase[flame]
    out.drag = flames.drag[flame]
    out.air = flames.air[flame]
    return out


@wp.func
def advance_point(pos: wp.vec3, vel: wp.vec3, force: wp.vec3, lift: float, windy: bool, push: wp.vec3,
                  gain: float, h: float):
    """One semi-implicit Euler step of a free point: the integrator of every step variant.

    ``force`` is the sum of its springs' forces; buoyancy ``lift`` (along +Y) and, when
    ``windy``, the wind ``push`` are added; then v <- v + gain f with ``gain = dt / m``, and
    x <- x + dt v. Returns the new ``(position, velocity)``.
    """
    force = force + wp.vec3(0.0, lift, 0.0)
    if windy:
        force = force + push
    vel = vel + force * gain
    return pos + vel * h, vel


@wp.func
def step_point(free: bool, pos: wp.vec3, vel: wp.vec3, force: wp.vec3, lift: float, windy: bool, push: wp.vec3,
               gain: float, h: float, check: bool, first_nonfinite: wp.array(dtype=wp.int64),
               failed: wp.array(dtype=wp.int32), flame: int, step: wp.int64):
    """A point's step once its springs' force is known: the one rule of every step variant.

    A pinned point (not ``free``) keeps its position, with zero velocity. A free point takes
    :func:`advance_point`; if its new position is not finite (and ``check``: False for a lane that
    holds no point of its own), ``first_nonfinite[flame]`` takes the earliest such step (atomic
    minimum) and ``failed[0]`` becomes 1, the one number the host watches
    (:attr:`~silkflame_warp.sim.state.State.failed`). Returns the new ``(position, velocity)``.
    """
    if not free:
        return pos, wp.vec3(0.0)
    pos, vel = advance_point(pos, vel, force, lift, windy, push, gain, h)
    if check and not wp.isfinite(pos):
        wp.atomic_min(first_nonfinite, flame, step)
        failed[0] = 1
    return pos, vel


@wp.func
def pinned_point(rest: wp.vec3, turn: wp.quat, pos: wp.vec3, shift: wp.vec3, h: float):
    """A pinned point at the end of a step of a moving base (:mod:`.direct`): at its rest position ``rest``
    turned by the base's rotation ``turn``, relative to the base's translation, which moved by ``shift``
    over the step; its velocity is what took it there from ``pos``. Returns ``(position, velocity)``."""
    new = wp.quat_rotate(turn, rest)
    return new, (new - pos + shift) / h


@wp.func
def air_drag(drag: float, air: wp.vec3, gain: float):
    """Air drag ``-drag (v - air)`` over a step of semi-implicit Euler with ``gain = dt / m``, as what it
    makes of a velocity: ``v decay + drift`` (``decay = 1 - gain drag``, ``drift = gain drag air``); no drag
    leaves v exact. Returns ``(decay, drift)``."""
    return 1.0 - gain * drag, air * (gain * drag)


@wp.func
def step_moving_point(free: bool, pos: wp.vec3, vel: wp.vec3, force: wp.vec3, lift: float, windy: bool,
                      push: wp.vec3, gain: float, h: float, shift: wp.vec3, rest: wp.vec3, turn: wp.quat, check: bool,
                      first_nonfinite: wp.array(dtype=wp.int64), failed: wp.array(dtype=wp.int32), flame: int,
                      step: wp.int64):
    """:func:`step_point` on a moving base: a pinned point takes :func:`pinned_point`; a free one moves by its
    velocity less the base's move ``shift`` (its position is relative to the base). Air drag is the
    caller's, on ``vel`` before (:func:`air_drag`). Returns the new ``(position, velocity)``."""
    if not free:
        return pinned_point(rest, turn, pos, shift, h)
    pos, vel = advance_point(pos, vel, force, lift, windy, push, gain, h)
    pos = pos - shift
    if check and not wp.isfinite(pos):
        wp.atomic_min(first_nonfinite, flame, step)
        failed[0] = 1
    return pos, vel


@wp.kernel
def integrate_points(
    # Model:
    point_free: wp.array(dtype=float),
    rest_points: wp.array(dtype=wp.vec3),
    heated: int,
    directed: int,
    dt: wp.float64,
    # Data in:
    flames_in: FlameInputs,
    shift_in: wp.array(dtype=wp.vec3),
    turn_in: wp.array(dtype=wp.quat),
    heat_gain_in: wp.array(dtype=float),
    heat_base_in: wp.array(dtype=float),
    f_in: wp.array2d(dtype=wp.vec3),
    temperature_in: wp.array2d(dtype=float),
    clock_in: wp.array(dtype=wp.int64),
    # Data out:
    state_out: StepOutputs,
):
    """Add buoyancy and wind to the spring forces and advance one step of semi-implicit Euler.

    One thread per (flame, point), with :func:`step_point`: pinned points (``point_free == 0``)
    keep their position with zero velocity, and a free point whose new position is not finite
    records the step.

    With ``heated`` nonzero (the heat model), a point's buoyancy is
    ``buoyancy * (1 + heat_gain * T / heat_base)``, T its temperature: hotter points rise faster.
    Without it the buoyancy is used as it is (and the heat arrays are not read), so the plain
    model's arithmetic is untouched.

    With ``directed`` nonzero (moving bases, curves or drag: :mod:`.direct`) a point takes
    :func:`step_moving_point`, with its base's move over the step and rotation at its end from
    ``shift_in`` and ``turn_in``; without it those are not read.
    """
    flame, p = wp.tid()
    step = clock_in[0]
    me = load_flame(flames_in, flame)
    lift = me.buoyancy
    if heated != 0:
        lift = lift * (1.0 + heat_gain_in[flame] * temperature_in[flame, p] / heat_base_in[flame])
    h = float(dt)
    windy = wind_is_on(step, dt, me.phase, me.on, me.off)
    free = point_free[p] != 0.0
    if directed != 0:
        gain = h * me.inv_mass
        decay, drift = air_drag(me.drag, me.air, gain)
        pos, vel = step_moving_point(free, state_out.x[flame, p], state_out.v[flame, p] * decay + drift, f_in[flame, p],
                                     lift, windy, me.push, gain, h, shift_in[flame], rest_points[p], turn_in[flame],
                                     True, state_out.first_nonfinite, state_out.failed, flame, step)
    else:
        pos, vel = step_point(free, state_out.x[flame, p], state_out.v[flame, p], f_in[flame, p], lift, windy,
                              me.push, h * me.inv_mass, h, True, state_out.first_nonfinite, state_out.failed, flame,
                              step)
    state_out.v[flame, p] = vel
    state_out.x[flame, p] = pos


@wp.kernel
def set_rest_pose(
    # Model:
    rest_points: wp.array(dtype=wp.vec3),
    # Data in:
    turn_in: wp.array(dtype=wp.quat),
    # Data out:
    x_out: wp.array2d(dtype=wp.vec3),
):
    """Put every flame's points at the cloth's rest pose turned by its base's rotation (one thread per
    (flame, point)); the identity leaves the rest pose exact."""
    flame, p = wp.tid()
    x_out[flame, p] = wp.quat_rotate(turn_in[flame], rest_points[p])


def launch_set_rest_pose(model, state, control) -> None:
    """Put ``state.x`` at the rest pose of each flame's base as it is now (``control.turn``), on the device
    (no per-flame copy crosses from the host)."""
    wp.launch(set_rest_pose, dim=(model.n_flames, model.n_points), inputs=[model.rest_points, control.turn],
              outputs=[state.x], device=model.device)


@wp.kernel
def advance_clock(
    n_steps: int,
    # Data out:
    clock_out: wp.array(dtype=wp.int64),
):
    """Count ``n_steps`` completed steps. The clock lives on the device so a captured graph can replay."""
    clock_out[0] = clock_out[0] + wp.int64(n_steps)


def step_outputs(state, lo: int = 0, hi: int | None = None) -> StepOutputs:
    """A :class:`StepOutputs` of flames ``lo`` to ``hi`` of ``state``: views of its arrays, no copy (the
    one ``failed`` flag is shared)."""
    out = StepOutputs()
    out.x, out.v, out.first_nonfinite = state.x[lo:hi], state.v[lo:hi], state.first_nonfinite[lo:hi]
    out.failed = state.failed
    return out


def launch_integrate_points(model, state, control, dt: float) -> None:
    """Integrate every point of every flame over one step of ``dt`` seconds."""
    wp.launch(
        integrate_points,
        dim=(model.n_flames, model.n_points),
        inputs=[model.point_free, model.rest_points, int(model.heat), int(control.directed), wp.float64(dt),
                control.flames, control.shift, control.turn, control.heat_gain, control.heat_base, state.f,
                state.temperature, state.clock],
        outputs=[step_outputs(state)],
        device=model.device,
    )


def launch_advance_clock(model, state, n_steps: int = 1) -> None:
    """Advance the step counter in ``state.clock`` by ``n_steps``."""
    wp.launch(advance_clock, dim=1, inputs=[int(n_steps)], outputs=[state.clock], device=model.device)


def flame_inputs(control, lo: int = 0, hi: int | None = None) -> FlameInputs:
    """A :class:`FlameInputs` of flames ``lo`` to ``hi`` of ``control``: views of its arrays, no copy."""
    inputs = FlameInputs()
    for name in FLAME_FIELDS:
        setattr(inputs, name, getattr(control, name)[lo:hi])
    return inputs


@wp.kernel
def world_positions(
    # Model:
    offsets: wp.array(dtype=wp.vec3d),
    per_flame: int,
    # Data in:
    x_in: wp.array(dtype=wp.float32),
    # Data out:
    world_out: wp.array(dtype=wp.float32),
):
    """``world = x + offsets[flame]``, added in float64 and rounded once to float32 (NumPy's
    ``(x + offsets).astype(float32)``, bit for bit), over the positions' numbers as one flat array of
    ``per_flame`` (three a point) a flame: a lane a number, so that a warp's store is 128 contiguous
    bytes, whole lines where the output is host memory the device writes over the host link."""
    k = wp.tid()
    o = offsets[k // per_flame]
    world_out[k] = wp.float32(wp.float64(x_in[k]) + o[k % 3])
