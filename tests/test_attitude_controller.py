"""The attitude law (32) and its pieces, against the paper's matrix forms and known rotations."""

import math

import numpy as np
import pytest

from mavctl.core.attitude_controller import F1, Delta_inv_times, attitude_law, dF1dp_times
from mavctl.core.config import AttitudeGains
from mavctl.core.so3 import (
    attitude_matrix,
    euler123_attitude_matrix,
    mrp_from_attitude_matrix,
    quat_from_attitude_matrix,
)


def skew(a):
    return np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])


def rotation_about(axis, theta):
    """Attitude matrix D = R^T of a rotation by theta about a unit axis (Rodrigues)."""
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    K = skew(a)
    R = np.eye(3) + math.sin(theta) * K + (1 - math.cos(theta)) * K @ K
    return tuple(map(tuple, R.T))


@pytest.mark.parametrize("theta_deg", [1e-6, 0.5, 30.0, 90.0, 179.9, 180.0])
@pytest.mark.parametrize("axis", [(1, 0, 0), (0, 0, 1), (1, -2, 0.5), (-0.3, 0.2, -1.0)])
def test_mrp_of_known_rotations_is_axis_tan_quarter_angle(theta_deg, axis):
    theta = math.radians(theta_deg)
    p = np.array(mrp_from_attitude_matrix(rotation_about(axis, theta)))
    a = np.asarray(axis, float) / np.linalg.norm(axis)
    assert np.all(np.isfinite(p))
    if theta_deg == 180.0:
        # +a and -a are the same rotation; either is tan(45 deg) = 1 long
        assert np.linalg.norm(p) == pytest.approx(1.0, abs=1e-12)
        assert abs(abs(p @ a) - 1.0) < 1e-9
    else:
        np.testing.assert_allclose(p, a * math.tan(theta / 4), atol=1e-12)


def test_mrp_matches_paper_formula_21_where_defined():
    rng = np.random.default_rng(1)
    for _ in range(200):
        D = np.array(rotation_about(rng.normal(size=3), rng.uniform(0, 3.0)))
        z = math.sqrt(1 + np.trace(D))
        p21 = np.array([D[1, 2] - D[2, 1], D[2, 0] - D[0, 2], D[0, 1] - D[1, 0]]) / (z * (z + 2))
        np.testing.assert_allclose(mrp_from_attitude_matrix(tuple(map(tuple, D))), p21, atol=1e-12)


def test_quaternion_round_trip_and_euler_matrix():
    D = euler123_attitude_matrix(0.3, -0.7, 2.5)
    q = quat_from_attitude_matrix(D)
    np.testing.assert_allclose(attitude_matrix(q), D, atol=1e-14)
    Dn = np.array(D)
    np.testing.assert_allclose(Dn @ Dn.T, np.eye(3), atol=1e-14)


def Delta_matrix(p):
    p = np.asarray(p)
    return 0.25 * (1 - p @ p) * np.eye(3) + 0.5 * skew(p) + 0.5 * np.outer(p, p)  # (72)


def test_Delta_inverse_and_determinant_lemma_3():
    rng = np.random.default_rng(2)
    for _ in range(50):
        p = rng.uniform(-1, 1, 3)
        x = rng.normal(size=3)
        Dl = Delta_matrix(p)
        assert np.linalg.det(Dl) == pytest.approx((p @ p + 1) ** 3 / 64)
        np.testing.assert_allclose(
            Delta_inv_times(tuple(p), tuple(x)), np.linalg.solve(Dl, x), rtol=1e-10, atol=1e-12
        )
        np.testing.assert_allclose(F1(tuple(p), tuple(x)), Dl @ x, atol=1e-14)


def test_dF1dp_is_the_jacobian_of_F1():
    rng = np.random.default_rng(3)
    for _ in range(20):
        p, w, x = rng.normal(size=3) * 0.5, rng.normal(size=3), rng.normal(size=3)
        h = 1e-6
        jac = np.column_stack(
            [
                (
                    np.array(F1(tuple(p + h * e), tuple(w)))
                    - np.array(F1(tuple(p - h * e), tuple(w)))
                )
                / (2 * h)
                for e in np.eye(3)
            ]
        )
        np.testing.assert_allclose(dF1dp_times(tuple(p), tuple(w), tuple(x)), jac @ x, atol=1e-8)


def law_32_literal(g: AttitudeGains, J, D, Dbar, Omega):
    """(32) with (46), written with matrices exactly as in EQUATIONS.md."""
    Jm = np.diag(J)
    Dt = np.array(D) @ np.array(Dbar).T
    p = np.array(mrp_from_attitude_matrix(tuple(map(tuple, Dt))))
    W = np.asarray(Omega)
    Dl = Delta_matrix(p)
    F1v = Dl @ W
    F2 = np.linalg.inv(Jm) @ np.cross(Jm @ W, W)
    L1, L2, G1, G2, C1, C2 = (np.diag(x) for x in (g.L1, g.L2, g.G1, g.G2, g.C1, g.C2))
    sigv = lambda x, e: np.sign(x) * np.abs(x) ** e  # noqa: E731
    Sa = p + L1 @ sigv(p, np.array(g.G1)) + L2 @ sigv(F1v, np.array(g.G2))
    Psi = Sa / (np.linalg.norm(Sa) + g.delta)
    dF1dp = -0.5 * np.outer(W, p) - 0.5 * skew(W) + 0.5 * (np.outer(p, W) + (W @ p) * np.eye(3))
    inner = (
        C1 @ Psi
        + C2 @ Sa
        + Dl @ np.linalg.inv(Jm) @ Psi * g.rho_T_Nm
        + dF1dp @ F1v
        + Dl @ F2
        + np.linalg.inv(L2)
        @ np.linalg.inv(G2)
        @ (np.eye(3) + L1 @ G1 @ np.diag(np.abs(p) ** (np.array(g.G1) - 1)))
        @ sigv(F1v, 2 - np.array(g.G2))
    )
    return -Jm @ np.linalg.inv(Dl) @ inner


@pytest.mark.parametrize("seed", range(5))
def test_law_equals_equation_32(seed):
    rng = np.random.default_rng(seed)
    g = AttitudeGains(
        tuple(rng.uniform(0.5, 10, 3)),
        tuple(rng.uniform(0.5, 2, 3)),
        tuple(rng.uniform(1.01, 2, 3)),
        tuple(rng.uniform(1.05, 1.95, 3)),
        tuple(rng.uniform(0.1, 3, 3)),
        tuple(rng.uniform(0.1, 3, 3)),
        0.08,
        0.01,
    )
    J = tuple(rng.uniform(0.01, 0.1, 3))
    D = rotation_about(rng.normal(size=3), rng.uniform(0, 3))
    Dbar = rotation_about(rng.normal(size=3), rng.uniform(0, 3))
    Omega = tuple(rng.normal(size=3) * 2)
    out = attitude_law(g, J, D, Dbar, Omega)
    np.testing.assert_allclose(
        out.Tbar_B, law_32_literal(g, J, D, Dbar, Omega), rtol=1e-9, atol=1e-12
    )


def test_law_is_finite_at_180_deg_and_zero_at_rest_on_target():
    g = AttitudeGains((1,) * 3, (1,) * 3, (1.01,) * 3, (1.5,) * 3, (2,) * 3, (1,) * 3, 0.08, 0.01)
    J = (0.02, 0.02, 0.03)
    Dbar = euler123_attitude_matrix(0.2, 0.1, -0.4)
    out = attitude_law(
        g, J, rotation_about((0, 0, 1), math.pi), ((1, 0, 0), (0, 1, 0), (0, 0, 1)), (0.0, 0.0, 0.0)
    )
    assert all(math.isfinite(t) for t in out.Tbar_B) and max(map(abs, out.Tbar_B)) > 0
    still = attitude_law(g, J, Dbar, Dbar, (0.0, 0.0, 0.0))
    assert max(map(abs, still.Tbar_B)) < 1e-12


def test_torque_sign_drives_error_back():
    """A body rolled positive about x (from the command) gets a negative roll torque."""
    g = AttitudeGains((1,) * 3, (1,) * 3, (1.01,) * 3, (1.5,) * 3, (2,) * 3, (1,) * 3, 0.08, 0.01)
    I = ((1.0, 0, 0), (0, 1.0, 0), (0, 0, 1.0))
    out = attitude_law(g, (0.02, 0.02, 0.03), rotation_about((1, 0, 0), 0.2), I, (0, 0, 0))
    assert out.p[0] > 0 and out.Tbar_B[0] < 0
    assert abs(out.Tbar_B[1]) < 1e-12 and abs(out.Tbar_B[2]) < 1e-12
