"""Rotations: Euler XYZ as USD's rotateXYZ composes it, quaternion products, slerp."""

import numpy as np
import pytest

from silkflame_warp.core.transforms import (
    IDENTITY,
    euler_xyz,
    quat_euler_xyz,
    quat_matrix,
    quat_multiply,
    quat_rotate,
    slerp,
)


def test_euler_xyz_is_usds_rotate_xyz(rng):
    pytest.importorskip("pxr")
    from pxr import Gf, Usd, UsdGeom

    stage = Usd.Stage.CreateInMemory()
    xform = UsdGeom.Xform.Define(stage, "/x")
    op = xform.AddRotateXYZOp()
    for angles in rng.uniform(-360.0, 360.0, (20, 3)):
        op.Set(Gf.Vec3f(*angles.astype(np.float32).tolist()))
        usd = np.array(xform.GetLocalTransformation(Usd.TimeCode.Default()))[:3, :3]  # row vectors: p M
        ours = quat_matrix(euler_xyz(angles.astype(np.float32).astype(np.float64)))
        np.testing.assert_allclose(ours, usd.T, atol=1e-6)


def test_products_and_rotations_agree_with_matrices(rng):
    a, b = euler_xyz(rng.uniform(-180, 180, (2, 5, 3)))
    v = rng.normal(size=(5, 3))
    np.testing.assert_allclose(quat_rotate(quat_multiply(a, b), v), quat_rotate(a, quat_rotate(b, v)), atol=1e-12)
    np.testing.assert_allclose(quat_matrix(a) @ v[..., None], quat_rotate(a, v)[..., None], atol=1e-12)
    np.testing.assert_allclose(quat_rotate(IDENTITY, v), v)
    np.testing.assert_allclose(euler_xyz([0.0, 90.0, 0.0]) @ [0, 1, 0, 0], np.sin(np.pi / 4))  # 90 degrees about Y


def test_slerp_turns_at_a_steady_rate_the_short_way():
    q0 = euler_xyz([0.0, 10.0, 0.0])
    q1 = -euler_xyz([0.0, 130.0, 0.0])  # the same rotation as +q1: slerp takes the 120 degree way
    s = np.linspace(0.0, 1.0, 7)
    turned = quat_rotate(slerp(q0, q1, s), [1.0, 0.0, 0.0])
    angles = np.degrees(np.arctan2(-turned[:, 2], turned[:, 0]))
    np.testing.assert_allclose(angles, 10.0 + 120.0 * s, atol=1e-9)
    np.testing.assert_allclose(slerp(q0, q0, 0.3), q0, atol=1e-12)


def test_quat_euler_xyz_inverts_euler_xyz(rng):
    angles = np.concatenate([rng.uniform(-180.0, 180.0, (50, 3)) * [1.0, 0.5, 1.0],  # inside the principal ranges
                             [[30.0, 90.0, 0.0], [-20.0, -90.0, 0.0], [0.0, 0.0, 180.0 - 1e-9]]])
    q = euler_xyz(angles)
    np.testing.assert_allclose(quat_euler_xyz(q), angles, atol=1e-6)
    np.testing.assert_allclose(quat_euler_xyz(-q), angles, atol=1e-6)  # either sign of a quaternion
    wide = rng.uniform(-720.0, 720.0, (50, 3))  # any angles: the same rotation back
    back = quat_euler_xyz(euler_xyz(wide))
    assert (np.abs(back) <= np.array([180.0, 90.0, 180.0]) + 1e-9).all()
    np.testing.assert_allclose(quat_matrix(euler_xyz(back)), quat_matrix(euler_xyz(wide)), atol=1e-9)
    np.testing.assert_allclose(quat_euler_xyz(euler_xyz(wide), near=wide + rng.uniform(-20.0, 20.0, (50, 3))),
                               wide, atol=1e-6)  # near the angles a turn is followed by: those angles
    np.testing.assert_allclose(quat_euler_xyz(euler_xyz([0.0, 190.0, 0.0]), near=[0.0, 170.0, 0.0]),
                               [0.0, 190.0, 0.0], atol=1e-9)  # past the principal range, not back round
