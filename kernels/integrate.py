"""External forces (buoyancy, optionally heat-driven; impulse wind) and semi-implicit Euler integration."""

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


@wp.kernel
def integrate_points(
    f: wp.array2d(dtype=wp.vec3),
    point_free: wp.array(dtype=float),
    inv_mass: wp.array(dtype=float),
    buoyancy: wp.array(dtype=float),
    heated: int,
    heat_gain: wp.array(dtype=float),
    heat_base: wp.array(dtype=float),
    temperature: wp.array2d(dtype=float),
    wind: wp.array(dtype=wp.vec3),
    wind_on: wp.array(dtype=float),
    wind_off: wp.array(dtype=float),
    phase: wp.array(dtype=float),
    clock: wp.array(dtype=wp.int64),
    dt: wp.float64,
    x: wp.array2d(dtype=wp.vec3),
    v: wp.array2d(dtype=wp.vec3),
    first_nonfinite: wp.array(dtype=wp.int64),
):
    """Add buoyancy and wind to the spring forces and advance one step of semi-implicit Euler.

    One thread per (flame, point): v <- v + dt f / m, then x <- x + dt v. Pinned points
    (``point_free == 0``) keep their position and zero velocity. A point whose new position is
    not finite records the step in ``first_nonfinite[flame]`` (atomic minimum).

    With ``heated`` nonzero (the heat model), a point's buoyancy is
    ``buoyancy * (1 + heat_gain * T / heat_base)``, T its temperature: hotter points rise faster.
    Without it the buoyancy is used as it is, so the plain model's arithmetic is untouched.
    """
    flame, p = wp.tid()
    if point_free[p] == 0.0:
        v[flame, p] = wp.vec3(0.0)
        return
    step = clock[0]
    lift = buoyancy[flame]
    if heated != 0:
        lift = lift * (1.0 + heat_gain[flame] * temperature[flame, p] / heat_base[flame])
    force = f[flame, p] + wp.vec3(0.0, lift, 0.0)
    if wind_is_on(step, dt, phase[flame], wind_on[flame], wind_off[flame]):
        force = force + wind[flame]
    h = float(dt)
    vel = v[flame, p] + force * (h * inv_mass[flame])
    pos = x[flame, p] + vel * h
    if not wp.isfinite(pos):
        wp.atomic_min(first_nonfinite, flame, step)
    v[flame, p] = vel
    x[flame, p] = pos


@wp.kernel
def set_rest_pose(rest_points: wp.array(dtype=wp.vec3), x: wp.array2d(dtype=wp.vec3)):
    """Put every flame's points at the cloth's rest pose (one thread per (flame, point))."""
    flame, p = wp.tid()
    x[flame, p] = rest_points[p]


def launch_set_rest_pose(model, state) -> None:
    """Put ``state.x`` at the rest pose, on the device (no per-flame copy crosses from the host)."""
    wp.launch(set_rest_pose, dim=(model.n_flames, model.n_points), inputs=[model.rest_points], outputs=[state.x],
              device=model.device)


@wp.kernel
def advance_clock(n_steps: int, clock: wp.array(dtype=wp.int64)):
    """Count ``n_steps`` completed steps. The clock lives on the device so a captured graph can replay."""
    clock[0] = clock[0] + wp.int64(n_steps)


@wp.kernel
def earliest_nonfinite(first_nonfinite: wp.array(dtype=wp.int64), no_step: wp.int64,
                       earliest: wp.array(dtype=wp.int64)):
    """Lower ``earliest[0]`` to the earliest step recorded in ``first_nonfinite`` (one thread per flame).

    Flames that recorded none hold ``no_step`` and are skipped, so only a failure touches ``earliest``.
    """
    step = first_nonfinite[wp.tid()]
    if step != no_step:
        wp.atomic_min(earliest, 0, step)


def launch_integrate_points(model, state, dt: float) -> None:
    """Integrate every point of every flame over one step of ``dt`` seconds."""
    wp.launch(
        integrate_points,
        dim=(model.n_flames, model.n_points),
        inputs=[
            state.f,
            model.point_free,
            model.inv_mass,
            model.buoyancy,
            int(model.scene.heat),
            model.heat_gain,
            model.heat_base,
            state.temperature,
            model.wind,
            model.wind_on,
            model.wind_off,
            model.phase,
            state.clock,
            wp.float64(dt),
        ],
        outputs=[state.x, state.v, state.first_nonfinite],
        device=model.device,
    )


def launch_advance_clock(model, state, n_steps: int = 1) -> None:
    """Advance the step counter in ``state.clock`` by ``n_steps``."""
    wp.launch(advance_clock, dim=1, inputs=[int(n_steps)], outputs=[state.clock], device=model.device)


def plain_step_inputs(model, state, dt: float, lo: int = 0, hi: int | None = None) -> list:
    """The inputs of the many-step kernels (fused, tiled) for flames ``lo`` to ``hi``, in their order.

    The first, the step count, is 0: a recorded launch sets it per call (``set_param_at_index(0, n)``).
    """
    per_flame = [a[lo:hi] for a in (model.stiffness, model.rest_length, model.damping, model.inv_mass,
                                    model.buoyancy, model.wind, model.wind_on, model.wind_off, model.phase)]
    return [0, model.point_free, *per_flame, state.clock, wp.float64(dt)]


def earliest_nonfinite_step(state, no_step: int, earliest: wp.array) -> int:
    """The earliest step at which any flame went non-finite, or ``no_step``; reads one number back.

    ``earliest`` is a one-element int64 device array to work in.
    """
    earliest.fill_(no_step)
    wp.launch(earliest_nonfinite, dim=len(state.first_nonfinite), inputs=[state.first_nonfinite, no_step],
              outputs=[earliest], device=earliest.device)
    return int(earliest.numpy()[0])
