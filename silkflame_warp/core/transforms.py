"""Rotations as unit quaternions ``(x, y, z, w)``, float64, in NumPy; each function takes arrays of them.

Euler angles are in degrees, order XYZ as in USD's ``xformOp:rotateXYZ`` and Blender's XYZ Euler: a
rotation about world X first, then about world Y, then about world Z, so that a point turns by
``Rz Ry Rx p`` (column vectors).
"""

from __future__ import annotations

import numpy as np

__all__ = ["IDENTITY", "euler_xyz", "quat_conjugate", "quat_euler_xyz", "quat_matrix", "quat_multiply", "quat_rotate",
           "slerp"]

IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
"""The rotation that turns nothing."""


def _axis_quat(axis: int, degrees: np.ndarray) -> np.ndarray:
    half = np.radians(degrees) / 2.0
    q = np.zeros(np.shape(half) + (4,))
    q[..., axis] = np.sin(half)
    q[..., 3] = np.cos(half)
    return q


def euler_xyz(degrees) -> np.ndarray:
    """Quaternions ``(..., 4)`` of Euler angles ``(..., 3)`` in degrees, order XYZ (see the module docstring)."""
    degrees = np.asarray(degrees, dtype=np.float64)
    qx, qy, qz = (_axis_quat(k, degrees[..., k]) for k in range(3))
    return quat_multiply(qz, quat_multiply(qy, qx))


def quat_euler_xyz(q) -> np.ndarray:
    """Euler angles ``(..., 3)`` in degrees, order XYZ, of unit quaternions ``q (..., 4)``: the inverse of
    :func:`euler_xyz`, with X and Z in -180..180 and Y in -90..90. At Y = +-90 (gimbal lock) Z is 0 and X
    takes the whole turn about the remaining axis. A sequence of rotations gets angles that jump where
    they wrap round; a caller that interpolates them channel by channel unwraps them first."""
    m = quat_matrix(q)
    cos_y = np.hypot(m[..., 0, 0], m[..., 1, 0])
    locked = cos_y < 1e-12
    y = np.arctan2(-m[..., 2, 0], cos_y)
    x = np.where(locked, np.arctan2(-m[..., 2, 0] * m[..., 0, 1], m[..., 1, 1]), np.arctan2(m[..., 2, 1], m[..., 2, 2]))
    z = np.where(locked, 0.0, np.arctan2(m[..., 1, 0], m[..., 0, 0]))
    return np.degrees(np.stack([x, y, z], axis=-1))


def quat_multiply(a, b) -> np.ndarray:
    """The rotation ``b`` followed by ``a`` (the Hamilton product ``a b``)."""
    a, b = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    av, aw, bv, bw = a[..., :3], a[..., 3:], b[..., :3], b[..., 3:]
    return np.concatenate([aw * bv + bw * av + np.cross(av, bv), aw * bw - np.sum(av * bv, axis=-1, keepdims=True)],
                          axis=-1)


def quat_conjugate(q) -> np.ndarray:
    """The inverse rotations of unit quaternions ``q``."""
    q = np.array(q, dtype=np.float64)
    q[..., :3] *= -1.0
    return q


def quat_rotate(q, v) -> np.ndarray:
    """The vectors ``v (..., 3)`` turned by the rotations ``q (..., 4)``."""
    q, v = np.asarray(q, dtype=np.float64), np.asarray(v, dtype=np.float64)
    u, w = q[..., :3], q[..., 3:]
    t = 2.0 * np.cross(u, v)
    return v + w * t + np.cross(u, t)


def quat_matrix(q) -> np.ndarray:
    """Rotation matrices ``(..., 3, 3)`` of ``q``, for column vectors (``M @ v`` turns ``v``)."""
    return np.stack([quat_rotate(q, e) for e in np.eye(3)], axis=-1)


def slerp(q0, q1, s) -> np.ndarray:
    """The rotation a fraction ``s`` (0..1) of the way from ``q0`` to ``q1`` along the shorter arc, at a
    steady angular rate."""
    q0, q1 = np.asarray(q0, dtype=np.float64), np.asarray(q1, dtype=np.float64)
    s = np.asarray(s, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0.0, -q1, q1)  # the shorter way round
    dot = np.abs(dot)
    angle = np.arccos(np.clip(dot, -1.0, 1.0))
    sin = np.sin(angle)
    near = sin < 1e-9  # (nearly) the same rotation: the straight blend, normalised
    with np.errstate(divide="ignore", invalid="ignore"):
        w0 = np.where(near, 1.0 - s, np.sin((1.0 - s) * angle) / np.where(near, 1.0, sin))
        w1 = np.where(near, s, np.sin(s * angle) / np.where(near, 1.0, sin))
    out = w0 * q0 + w1 * q1
    return out / np.linalg.norm(out, axis=-1, keepdims=True)
