"""Direction over time, evaluated on the device inside the step: keyed curves of the flames' parameters and
of their bases' motion, and the moving-base rule of every step variant.

A flame's base has a pose over time: a translation (the flame's offset plus its motion path) and a
rotation (its motion's rotation, then its rest orientation) about the base centre. The state keeps each
point relative to the base's translation, in world axes: buoyancy and wind need no turning, the numbers
stay small however far a flame is carried, and only the translation's change over a step, computed in
float64, enters the float32 state. The pinned row follows the pose kinematically: at the end of each
step it is at the rotated rest pose, with the velocity that took it there. A free point moves by its
velocity, less the base's move (:func:`~.integrate.step_moving_point`).

Every curve of every flame lives in one :class:`Curves` table: a flame's curves are a range of the
table, each curve drives one :data:`SLOTS` entry (a parameter, or the motion's path or rotation) and
has a range of keys. Flames that share a curve share its keys. :func:`plan_inputs` gives what a
flame steps with, as one vector (:data:`step_inputs`): its parameters at the step's middle (its
constants, with its curves' values where it has curves) and its base's pose at the step's end. The
fused variant calls it every step, the tiled one for the next steps of a block's flames at once; the
reference variant has :func:`apply_control` write the same into the control's arrays before each step,
so that its other kernels read them as they read constants.
"""

from __future__ import annotations

from typing import Any

import warp as wp

from .integrate import Flame, FlameInputs, air_drag, wind_is_on

SLOTS = ("stiffness", "shear_stiffness", "flexion_stiffness", "rest_length", "damping", "mass", "buoyancy", "wind",
         "wind_on", "wind_off", "phase", "drag", "air", "friction", "heat_base", "heat_rise", "cooling",
         "cooling_height", "heat_gain", "path", "rotate")
"""What a curve can drive, by its number in the table: every :class:`~silkflame_warp.FlameParams` field,
then a flame base's translation (``path``, metres) and rotation (``rotate``, Euler XYZ, radians on the
device)."""
SLOT = {name: i for i, name in enumerate(SLOTS)}
PATH_SLOT, ROTATE_SLOT = SLOT["path"], SLOT["rotate"]
INTERP_CODES = {"linear": 0, "step": 1, "smooth": 2}
"""The device's number for each interpolation of a :class:`~silkflame_warp.core.params.Curve`."""


@wp.struct
class Curves:
    """Every keyed curve of a batch of flames, on the device (see the module docstring)."""

    flame_range: wp.array(dtype=wp.vec2i)  # (n_flames,) first curve of the flame, number of curves
    slot: wp.array(dtype=wp.int32)  # (n_curves,) what each curve drives, a SLOTS index
    interp: wp.array(dtype=wp.int32)  # (n_curves,) INTERP_CODES
    key_range: wp.array(dtype=wp.vec2i)  # (n_curves,) first key, number of keys (>= 1)
    key_t: wp.array(dtype=wp.float64)  # (n_keys,) seconds, increasing within a curve
    key_v: wp.array(dtype=wp.vec3d)  # (n_keys,) values (a number in the first component)
    key_m: wp.array(dtype=wp.vec3d)  # (n_keys,) slopes at the keys, per second (smooth curves)
    orient: wp.array(dtype=wp.quat)  # (n_flames,) rest orientation of each flame's base


@wp.func
def curve_value(c: Curves, j: int, t: wp.float64) -> wp.vec3d:
    """Curve ``j`` at time ``t``: held before its first key and after its last; between keys a step, a
    line or a cubic Hermite segment, in the arithmetic of :class:`~silkflame_warp.core.params.Curve`."""
    keys = c.key_range[j]
    lo = keys[0]
    hi = keys[0] + keys[1] - 1
    if t >= c.key_t[hi]:
        return c.key_v[hi]
    if t <= c.key_t[lo]:
        return c.key_v[lo]
    while hi - lo > 1:  # the last key at or before t
        mid = (lo + hi) // 2
        if c.key_t[mid] <= t:
            lo = mid
        else:
            hi = mid
    v0 = c.key_v[lo]
    interp = c.interp[j]
    if interp == 1:
        return v0
    h = c.key_t[hi] - c.key_t[lo]
    dt = t - c.key_t[lo]
    v1 = c.key_v[hi]
    if interp == 0:
        return (v1 - v0) / h * dt + v0
    s = dt / h
    s2 = s * s
    s3 = s2 * s
    one, two, three = wp.float64(1.0), wp.float64(2.0), wp.float64(3.0)
    return (v0 * (two * s3 - three * s2 + one) + c.key_m[lo] * ((s3 - two * s2 + s) * h)
            + v1 * (three * s2 - two * s3) + c.key_m[hi] * ((s3 - s2) * h))


@wp.func
def euler_quat(angles: wp.vec3) -> wp.quat:
    """The rotation of Euler angles XYZ, radians: about X, then Y, then Z (USD's ``rotateXYZ``)."""
    qx = wp.quat_from_axis_angle(wp.vec3(1.0, 0.0, 0.0), angles[0])
    qy = wp.quat_from_axis_angle(wp.vec3(0.0, 1.0, 0.0), angles[1])
    qz = wp.quat_from_axis_angle(wp.vec3(0.0, 0.0, 1.0), angles[2])
    return qz * (qy * qx)


N_INPUTS = 24
step_inputs = wp.types.vector(length=N_INPUTS, dtype=float)
"""What a directed step of a flame reads (:func:`plan_inputs`): its spring constants (0-2), rest lengths (3-5)
and damping (6), ``dt / m`` (7), buoyancy (8), wind (9-11) and whether it blows (12), the air drag's decay (13)
and drift (14-16) (:func:`~.integrate.air_drag`), the base's rotation at the step's end (17-20) and the move
of its translation over the step (21-23)."""

ENTRY_OF_SLOT = wp.constant(wp.types.vector(length=13, dtype=int)(0, 1, 2, 3, 6, 7, 8, 9, 21, 22, 23, 13, 14))
"""Where :func:`plan_inputs` puts the value of each parameter slot (the first :data:`SLOTS`) while it works:
the entries above, but for ``1 / m`` in 7, the drag in 13, the air in 14-16 and the wind's on and off times
and phase in 21-23, what the final entries there derive from."""


@wp.func
def base_pose(c: Curves, offsets: wp.array(dtype=wp.vec3d), flame: int, t: wp.float64):
    """Flame ``flame``'s base's pose at time ``t``: its world translation (its offset plus its motion's path,
    float64) and its rotation (its motion's, after its rest orientation)."""
    path = wp.vec3d(0.0)
    turn = wp.quat_identity()
    curves = c.flame_range[flame]
    for j in range(curves[0], curves[0] + curves[1]):
        slot = c.slot[j]
        if slot == PATH_SLOT:
            path = curve_value(c, j, t)
        elif slot == ROTATE_SLOT:
            turn = euler_quat(wp.vec3(curve_value(c, j, t)))
    return offsets[flame] + path, turn * c.orient[flame]


@wp.func
def plan_inputs(store: Any, row: int, flames: FlameInputs, c: Curves, offsets: wp.array(dtype=wp.vec3d), flame: int,
                step: wp.int64, dt: wp.float64, before: wp.vec3d) -> wp.vec3d:
    """Write what flame ``flame`` steps with in step ``step`` of ``dt`` seconds into row ``row`` of ``store`` (a
    tile of :data:`step_inputs`, or a 2-D float array), its base's translation at the step's start being
    ``before``: its parameters at the step's middle (its constants, and where it has a curve that curve's
    value) and its base's pose at the step's end (:func:`base_pose`). Returns the base's world translation at
    the step's end. The entry is written a number at a time and each curve evaluated once, so that
    little is held in registers (bench/NOTES.md)."""
    k = flames.stiffness[flame]
    rest = flames.rest_length[flame]
    push = flames.wind[flame]
    air = flames.air[flame]
    for i in range(3):
        store[row, i] = k[i]
        store[row, 3 + i] = rest[i]
        store[row, 9 + i] = push[i]
        store[row, 14 + i] = air[i]
    store[row, 6] = flames.damping[flame]
    store[row, 7] = flames.inv_mass[flame]
    store[row, 8] = flames.buoyancy[flame]
    store[row, 13] = flames.drag[flame]
    store[row, 21] = flames.wind_on[flame]
    store[row, 22] = flames.wind_off[flame]
    store[row, 23] = flames.phase[flame]
    middle = (wp.float64(step) + wp.float64(0.5)) * dt
    curves = c.flame_range[flame]
    for j in range(curves[0], curves[0] + curves[1]):
        slot = c.slot[j]
        if slot <= 12:
            value = curve_value(c, j, middle)
            x = float(value[0])
            at = ENTRY_OF_SLOT[slot]
            store[row, at] = wp.where(slot == 5, 1.0 / x, x)  # a keyed mass: 1 / m
            if slot == 7 or slot == 12:  # the wind, the air: vectors
                store[row, at + 1] = float(value[1])
                store[row, at + 2] = float(value[2])
    gain = float(dt) * store[row, 7]
    windy = wind_is_on(step, dt, store[row, 23], store[row, 21], store[row, 22])
    decay, drift = air_drag(store[row, 13], wp.vec3(store[row, 14], store[row, 15], store[row, 16]), gain)
    end, spin = base_pose(c, offsets, flame, wp.float64(step + wp.int64(1)) * dt)
    shift = wp.vec3(end - before)
    store[row, 7] = gain
    store[row, 12] = wp.where(windy, 1.0, 0.0)
    store[row, 13] = decay
    for i in range(3):
        store[row, 14 + i] = drift[i]
        store[row, 21 + i] = shift[i]
    for i in range(4):
        store[row, 17 + i] = spin[i]
    return end


@wp.func
def load_inputs(store: Any, row: int) -> step_inputs:
    """Row ``row`` of ``store`` (:func:`plan_inputs`) as one vector."""
    e = step_inputs()
    for i in range(N_INPUTS):
        e[i] = store[row, i]
    return e


@wp.func
def unpack_inputs(e: step_inputs):
    """``(parameters, gain, windy, decay, drift, spin, shift)`` of a step's :data:`step_inputs`; of the
    parameters only those a step reads are set."""
    props = Flame()
    props.k = wp.vec3(e[0], e[1], e[2])
    props.rest = wp.vec3(e[3], e[4], e[5])
    props.c = e[6]
    props.buoyancy = e[8]
    props.push = wp.vec3(e[9], e[10], e[11])
    return (props, e[7], e[12] != 0.0, e[13], wp.vec3(e[14], e[15], e[16]), wp.quat(e[17], e[18], e[19], e[20]),
            wp.vec3(e[21], e[22], e[23]))


@wp.kernel
def apply_control(
    # Model:
    offsets: wp.array(dtype=wp.vec3d),
    dt: wp.float64,
    # Data in:
    curves_in: Curves,
    clock_in: wp.array(dtype=wp.int64),
    # Data out:
    flames_out: FlameInputs,
    friction_out: wp.array(dtype=float),
    heat_base_out: wp.array(dtype=float),
    heat_rise_out: wp.array(dtype=float),
    cooling_out: wp.array(dtype=float),
    cooling_height_out: wp.array(dtype=float),
    heat_gain_out: wp.array(dtype=float),
    shift_out: wp.array(dtype=wp.vec3),
    turn_out: wp.array(dtype=wp.quat),
    base_out: wp.array(dtype=wp.vec3d),
):
    """Write flame ``flame``'s parameters at the middle of the coming step (step ``clock_in[0]``) where it
    has curves, and its base's pose at the step's end: its rotation, its world translation (``base_out``,
    float64) and its move from where the last step left it (``shift_out``, the float64 difference rounded
    to float32 metres), for the reference variant's kernels to read.

    One thread per flame. The heat model's arrays are empty without it (and then have no curves).
    """
    flame = wp.tid()
    step = clock_in[0]
    tm = (wp.float64(step) + wp.float64(0.5)) * dt
    curves = curves_in.flame_range[flame]
    for j in range(curves[0], curves[0] + curves[1]):
        slot = curves_in.slot[j]
        value = curve_value(curves_in, j, tm)
        x = float(value[0])
        if slot <= 2:
            k = flames_out.stiffness[flame]
            flames_out.stiffness[flame] = wp.vec3(wp.where(slot == 0, x, k[0]), wp.where(slot == 1, x, k[1]),
                                                  wp.where(slot == 2, x, k[2]))
        elif slot == 3:
            rest = flames_out.rest_length[flame]
            flames_out.rest_length[flame] = wp.vec3(x, rest[1], rest[2])
        elif slot == 4:
            flames_out.damping[flame] = x
        elif slot == 5:
            flames_out.inv_mass[flame] = 1.0 / x
        elif slot == 6:
            flames_out.buoyancy[flame] = x
        elif slot == 7:
            flames_out.wind[flame] = wp.vec3(value)
        elif slot == 8:
            flames_out.wind_on[flame] = x
        elif slot == 9:
            flames_out.wind_off[flame] = x
        elif slot == 10:
            flames_out.phase[flame] = x
        elif slot == 11:
            flames_out.drag[flame] = x
        elif slot == 12:
            flames_out.air[flame] = wp.vec3(value)
        elif slot == 13:
            friction_out[flame] = x
        elif slot == 14:
            heat_base_out[flame] = x
        elif slot == 15:
            heat_rise_out[flame] = x
        elif slot == 16:
            cooling_out[flame] = x
        elif slot == 17:
            cooling_height_out[flame] = x
        elif slot == 18:
            heat_gain_out[flame] = x
    end, turn = base_pose(curves_in, offsets, flame, wp.float64(step + wp.int64(1)) * dt)
    shift_out[flame] = wp.vec3(end - base_out[flame])
    turn_out[flame] = turn
    base_out[flame] = end


def launch_apply_control(model, state, control, dt: float) -> None:
    """Write every flame's parameters and base pose for the coming step into ``control``'s arrays
    (:func:`apply_control`)."""
    wp.launch(apply_control, dim=model.n_flames, inputs=[model.offsets_device, wp.float64(dt), control.curves,
                                                         state.clock],
              outputs=[control.flames, control.friction, control.heat_base, control.heat_rise, control.cooling,
                       control.cooling_height, control.heat_gain, control.shift, control.turn, control.base],
              device=model.device)
