"""Contact with sphere and capsule colliders, per point, after integration."""

from __future__ import annotations

import warp as wp


@wp.func
def segment_param(p: wp.vec3, a: wp.vec3, ab: wp.vec3) -> float:
    """Where on the segment from ``a`` to ``a + ab`` the point nearest ``p`` lies: ``s`` in [0, 1], the point
    being ``a + s ab`` (0 for a segment of zero length, a sphere)."""
    length2 = wp.dot(ab, ab)
    s = float(0.0)
    if length2 > 0.0:
        s = wp.clamp(wp.dot(p - a, ab) / length2, 0.0, 1.0)
    return s


@wp.kernel
def collide_points(
    # Model:
    point_free: wp.array(dtype=float),
    # Data in:
    base_in: wp.array(dtype=wp.vec3d),
    collider_a_in: wp.array(dtype=wp.vec3d),
    collider_b_in: wp.array(dtype=wp.vec3d),
    collider_radius_in: wp.array(dtype=float),
    collider_va_in: wp.array(dtype=wp.vec3),
    collider_vb_in: wp.array(dtype=wp.vec3),
    friction_in: wp.array(dtype=float),
    # Data out:
    x_out: wp.array2d(dtype=wp.vec3),
    v_out: wp.array2d(dtype=wp.vec3),
):
    """Move every free point that is inside a collider to its surface, with inelastic contact.

    One thread per (flame, point). A collider is the set of points within ``radius`` of the segment a..b (a
    sphere has a = b), given in world space in float64; the flame's base translation (``base_in``: its offset,
    plus its motion's path at the step's end) is subtracted in float64 before the result is rounded to the
    flame's float32 frame. For each collider in turn, a point at distance d < r from its closest segment point
    q moves to q + r n (n the unit vector from q to the point, +Y when the point is on the segment). Its
    velocity relative to the collider's surface there (the ends' velocities interpolated) loses any inward
    normal part v_n, and its tangential part shrinks by friction * |v_n| (Coulomb), stopping if it is smaller.
    Pinned points are never moved.
    """
    flame, p = wp.tid()
    if point_free[p] == 0.0:
        return
    pos = x_out[flame, p]
    vel = v_out[flame, p]
    origin = base_in[flame]
    mu = friction_in[flame]
    for c in range(collider_a_in.shape[0]):
        a = wp.vec3(collider_a_in[c] - origin)
        ab = wp.vec3(collider_b_in[c] - origin) - a
        s = segment_param(pos, a, ab)
        q = a + ab * s
        d = pos - q
        dist = wp.length(d)
        r = collider_radius_in[c]
        if dist < r:
            n = wp.vec3(0.0, 1.0, 0.0)
            if dist > 0.0:
                n = d / dist
            pos = q + n * r
            surface_v = wp.lerp(collider_va_in[c], collider_vb_in[c], s)
            rel = vel - surface_v
            vn = wp.dot(rel, n)
            if vn < 0.0:
                rel = rel - n * vn
                tangential = wp.length(rel)
                drop = -mu * vn
                if tangential <= drop:
                    rel = wp.vec3(0.0)
                else:
                    rel = rel * (1.0 - drop / tangential)
                vel = surface_v + rel
    x_out[flame, p] = pos
    v_out[flame, p] = vel


def launch_collide_points(model, state, control) -> None:
    """Resolve contact of every point of every flame with every collider (none: no launch)."""
    if control.n_colliders == 0:
        return
    wp.launch(
        collide_points,
        dim=(model.n_flames, model.n_points),
        inputs=[
            model.point_free,
            control.base,
            control.collider_a,
            control.collider_b,
            control.collider_radius,
            control.collider_va,
            control.collider_vb,
            control.friction,
        ],
        outputs=[state.x, state.v],
        device=model.device,
    )
