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
has a range of keys. Flames that share a curve share its keys. :func:`directed_params` and
:func:`directed_pose` give what a flame steps with: its parameters at the step's middle (its constants,
with its curves' values where it has curves) and its pose at the step's end. The step variants call
them every step; the reference variant has :func:`apply_control` write the same into the control's
arrays before each step, so that its other kernels read them as they read constants.
"""

from __future__ import annotations

import warp as wp

from .integrate import Flame, FlameInputs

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


@wp.func
def with_slot(me: Flame, slot: int, value: wp.vec3d) -> Flame:
    """``me`` with the parameter of ``slot`` (one the step kernels read) set to ``value``."""
    x = float(value[0])
    out = me
    if slot == 0:
        out.k = wp.vec3(x, me.k[1], me.k[2])
    elif slot == 1:
        out.k = wp.vec3(me.k[0], x, me.k[2])
    elif slot == 2:
        out.k = wp.vec3(me.k[0], me.k[1], x)
    elif slot == 3:
        out.rest = wp.vec3(x, me.rest[1], me.rest[2])
    elif slot == 4:
        out.c = x
    elif slot == 5:
        out.inv_mass = 1.0 / x
    elif slot == 6:
        out.buoyancy = x
    elif slot == 7:
        out.push = wp.vec3(value)
    elif slot == 8:
        out.on = x
    elif slot == 9:
        out.off = x
    elif slot == 10:
        out.phase = x
    elif slot == 11:
        out.drag = x
    elif slot == 12:
        out.air = wp.vec3(value)
    return out


@wp.func
def directed_params(constants: Flame, c: Curves, flame: int, step: wp.int64, dt: wp.float64) -> Flame:
    """Flame ``flame``'s parameters in step ``step`` of ``dt`` seconds, at the step's middle: its ``constants``
    (from :func:`~.integrate.load_flame`), and where it has a curve that curve's value."""
    me = constants
    middle = (wp.float64(step) + wp.float64(0.5)) * dt
    curves = c.flame_range[flame]
    for j in range(curves[0], curves[0] + curves[1]):
        slot = c.slot[j]
        if slot <= 12:
            me = with_slot(me, slot, curve_value(c, j, middle))
    return me


@wp.func
def directed_pose(c: Curves, flame: int, step: wp.int64, dt: wp.float64):
    """Flame ``flame``'s base's pose at the end of step ``step`` of ``dt`` seconds: ``(path, rotation)``, the
    motion's translation from the flame's offset (float64, metres) and the base's rotation (its motion's,
    after its rest orientation). With :func:`directed_params`, what a flame steps with; the two are apart so
    that the tiled kernel's plan holds the one or the other, not both (bench/NOTES.md)."""
    path = wp.vec3d(0.0)
    turn = wp.quat_identity()
    end = wp.float64(step + wp.int64(1)) * dt
    curves = c.flame_range[flame]
    for j in range(curves[0], curves[0] + curves[1]):
        slot = c.slot[j]
        if slot == PATH_SLOT:
            path = curve_value(c, j, end)
        elif slot == ROTATE_SLOT:
            turn = euler_quat(wp.vec3(curve_value(c, j, end)))
    return path, turn * c.orient[flame]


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
    path, turn = directed_pose(curves_in, flame, step, dt)
    end = offsets[flame] + path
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
