"""AC over N vehicles: the attitude law (32) with (46), as mavctl.core.attitude_controller.

attitude_law takes q-derived D and Dbar (N, 3, 3) attitude matrices D^{B/G}, Omega_B
(N, 3) [rad/s] in B and J (N, 3) diag(J_B) [kg m^2], and returns (N, 3) arrays;
attitude_law_T is the same on component-major arrays (vectors (3, N), matrices (3, 3, N),
stack.py). Symbols, and the two exact simplifications of (32), as in the scalar module.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from mavctl.core.batched.position_controller import sig
from mavctl.core.batched.stack import AttitudeGainsN


class AttitudeOutputN(NamedTuple):
    """Tbar_B [N m] in B; p (21), pdot (22) [1/s], Sa (28); (N, 3) or (3, N) (_T)."""

    Tbar_B: np.ndarray
    p: np.ndarray
    pdot: np.ndarray
    Sa: np.ndarray

    @property
    def T(self) -> AttitudeOutputN:
        return AttitudeOutputN(*(x.T for x in self))


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a . b of (3, N) arrays, summed in the scalar so3.dot's order."""
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """a x b of (3, N) arrays, row by row (numpy gathers rows slower than it multiplies)."""
    out = np.empty(np.broadcast_shapes(a.shape, b.shape))
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]
    return out


def attitude_matrix_T(q_GB: np.ndarray) -> np.ndarray:
    """D^{B/G} = R(q_GB)^T (3, 3, N) of unit quaternions (4, N), as so3.attitude_matrix."""
    q0, q1, q2, q3 = q_GB[0], q_GB[1], q_GB[2], q_GB[3]
    D = np.empty((3, 3, len(q0)))
    D[0, 0] = 1.0 - 2.0 * (q2 * q2 + q3 * q3)
    D[0, 1] = 2.0 * (q1 * q2 + q0 * q3)
    D[0, 2] = 2.0 * (q1 * q3 - q0 * q2)
    D[1, 0] = 2.0 * (q1 * q2 - q0 * q3)
    D[1, 1] = 1.0 - 2.0 * (q1 * q1 + q3 * q3)
    D[1, 2] = 2.0 * (q2 * q3 + q0 * q1)
    D[2, 0] = 2.0 * (q1 * q3 + q0 * q2)
    D[2, 1] = 2.0 * (q2 * q3 - q0 * q1)
    D[2, 2] = 1.0 - 2.0 * (q1 * q1 + q2 * q2)
    return D


def attitude_matrix(q_GB: np.ndarray) -> np.ndarray:
    """D^{B/G} (N, 3, 3) of unit quaternions (N, 4) (scalar first)."""
    return attitude_matrix_T(np.asarray(q_GB, dtype=float).T).transpose(2, 0, 1)


def mat_mul_transpose_T(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A B^T per vehicle (3, 3, N): element ij = row_i(A) . row_j(B), in so3's order."""
    a, b = A[:, None], B[None, :]
    return a[:, :, 0] * b[:, :, 0] + a[:, :, 1] * b[:, :, 1] + a[:, :, 2] * b[:, :, 2]


def _shepperd(D: np.ndarray, branch: int) -> np.ndarray:
    """One branch of so3.quat_from_attitude_matrix (Shepperd's method): (4, K) of (3, 3, K)."""
    (d11, d12, d13), (d21, d22, d23), (d31, d32, d33) = D
    tr = d11 + d22 + d33
    if branch == 0:
        q0 = 0.5 * np.sqrt(np.maximum(1.0 + tr, 0.0))
        s = 0.25 / q0
        return np.stack([q0, (d23 - d32) * s, (d31 - d13) * s, (d12 - d21) * s])
    if branch == 1:
        q1 = 0.5 * np.sqrt(np.maximum(1.0 + 2.0 * d11 - tr, 0.0))
        s = 0.25 / q1
        return np.stack([(d23 - d32) * s, q1, (d12 + d21) * s, (d13 + d31) * s])
    if branch == 2:
        q2 = 0.5 * np.sqrt(np.maximum(1.0 + 2.0 * d22 - tr, 0.0))
        s = 0.25 / q2
        return np.stack([(d31 - d13) * s, (d12 + d21) * s, q2, (d23 + d32) * s])
    q3 = 0.5 * np.sqrt(np.maximum(1.0 + 2.0 * d33 - tr, 0.0))
    s = 0.25 / q3
    return np.stack([(d12 - d21) * s, (d13 + d31) * s, (d23 + d32) * s, q3])


def mrp_from_attitude_matrix_T(D: np.ndarray) -> np.ndarray:
    """MRP p = q_vec / (1 + q0) (3, N) of attitude matrices (3, 3, N), q0 >= 0, as so3's.

    Shepperd's branch 0 (the trace largest: rotations below 120 deg) in one pass over the
    batch; the other branches only on the vehicles that take them."""
    d11, d22, d33 = D[0, 0], D[1, 1], D[2, 2]
    tr = d11 + d22 + d33
    b0 = (tr >= d11) & (tr >= d22) & (tr >= d33)
    if b0.all():
        q0 = 0.5 * np.sqrt(np.maximum(1.0 + tr, 0.0))
        s = 0.25 / q0
        s1 = 1.0 / (1.0 + q0)
        p = np.empty((3, D.shape[2]))
        p[0] = (D[1, 2] - D[2, 1]) * s * s1
        p[1] = (D[2, 0] - D[0, 2]) * s * s1
        p[2] = (D[0, 1] - D[1, 0]) * s * s1
        return p
    b1 = ~b0 & (d11 >= d22) & (d11 >= d33)
    b2 = ~b0 & ~b1 & (d22 >= d33)
    b3 = ~(b0 | b1 | b2)
    q = np.empty((4, D.shape[2]))
    for branch, mask in enumerate((b0, b1, b2, b3)):
        if mask.any():
            q[:, mask] = _shepperd(D[:, :, mask], branch)
    q = np.where(q[0] < 0.0, -q, q)
    return q[1:] * (1.0 / (1.0 + q[0]))


def mrp_from_attitude_matrix(D: np.ndarray) -> np.ndarray:
    """MRP (N, 3) of attitude matrices (N, 3, 3)."""
    return mrp_from_attitude_matrix_T(np.asarray(D).transpose(1, 2, 0)).T


def F1(p: np.ndarray, Omega: np.ndarray) -> np.ndarray:
    """(22): pdot = 1/4 (1 - p.p) Omega - 1/2 [Omega x] p + 1/2 (Omega.p) p, (3, N)."""
    return 0.25 * (1.0 - dot(p, p)) * Omega - 0.5 * cross(Omega, p) + 0.5 * dot(Omega, p) * p


def dF1dp_times(p: np.ndarray, Omega: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(dF1/dp) x, as the scalar dF1dp_times, (3, N)."""
    return 0.5 * (-Omega * dot(p, x) - cross(Omega, x) + p * dot(Omega, x) + dot(Omega, p) * x)


def Delta_inv_times(p: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Delta^-1 x = 4 ((1 - p.p) x - 2 p x x + 2 p (p.x)) / (1 + p.p)^2, (3, N)."""
    pp = dot(p, p)
    s = 4.0 / ((1.0 + pp) * (1.0 + pp))
    return s * ((1.0 - pp) * x - 2.0 * cross(p, x) + 2.0 * dot(p, x) * p)


def attitude_law_T(
    gains: AttitudeGainsN, J: np.ndarray, D: np.ndarray, Dbar: np.ndarray, Omega_B: np.ndarray
) -> AttitudeOutputN:
    """(32) with (46) on component-major arrays: J, Omega_B (3, N); D, Dbar (3, 3, N)."""
    p = mrp_from_attitude_matrix_T(mat_mul_transpose_T(D, Dbar))  # (19), (21)
    pdot = F1(p, Omega_B)  # (22), (20) with Omegabar = 0
    Sa = p + gains.L1 * sig(p, gains.G1) + gains.L2 * sig(pdot, gains.G2)  # (28)
    k = 1.0 / (np.sqrt(Sa[0] * Sa[0] + Sa[1] * Sa[1] + Sa[2] * Sa[2]) + gains.delta)
    Psi = Sa * k  # (46)
    v = (
        gains.C1 * Psi
        + gains.C2 * Sa
        + dF1dp_times(p, Omega_B, pdot)  # (dF1/dp) F1
        + (1.0 + gains.L1G1 * np.power(np.abs(p), gains.G1m1))
        * sig(pdot, gains.two_G2)
        / gains.L2G2
    )
    w = Delta_inv_times(p, v)
    h = J * Omega_B  # J Omega; J F2 = (J Omega) x Omega (27)
    Tbar = -J * w - gains.rho_T_Nm * Psi - cross(h, Omega_B)  # (32), simplified
    return AttitudeOutputN(Tbar, p, pdot, Sa)


def attitude_law(
    gains: AttitudeGainsN, J: np.ndarray, D: np.ndarray, Dbar: np.ndarray, Omega_B: np.ndarray
) -> AttitudeOutputN:
    """Torque commands (32) with (46) of N vehicles (shapes in the module docstring)."""
    out = attitude_law_T(
        gains,
        np.asarray(J, dtype=float).T,
        np.asarray(D).transpose(1, 2, 0),
        np.asarray(Dbar).transpose(1, 2, 0),
        np.asarray(Omega_B, dtype=float).T,
    )
    return out.T
