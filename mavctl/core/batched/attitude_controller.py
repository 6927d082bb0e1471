"""AC over N vehicles: the attitude law (32) with (46), as mavctl.core.attitude_controller.

Arrays have a leading N axis: q_GB (N, 4) scalar first, D and Dbar (N, 3, 3) attitude
matrices D^{B/G}, Omega_B (N, 3) [rad/s] in B, J (N, 3) diag(J_B) [kg m^2]. Symbols, and
the two exact simplifications of (32), as in the scalar module.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from mavctl.core.batched.position_controller import sig
from mavctl.core.batched.stack import AttitudeGainsN


class AttitudeOutputN(NamedTuple):
    """Tbar_B (N, 3) [N m] in B; p (21), pdot (22) [1/s], Sa (28): (N, 3)."""

    Tbar_B: np.ndarray
    p: np.ndarray
    pdot: np.ndarray
    Sa: np.ndarray


def dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a . b of (N, 3) arrays, summed in the scalar so3.dot's order."""
    return a[:, 0] * b[:, 0] + a[:, 1] * b[:, 1] + a[:, 2] * b[:, 2]


def cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise a x b of (N, 3) arrays."""
    out = np.empty_like(a)
    out[:, 0] = a[:, 1] * b[:, 2] - a[:, 2] * b[:, 1]
    out[:, 1] = a[:, 2] * b[:, 0] - a[:, 0] * b[:, 2]
    out[:, 2] = a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]
    return out


def attitude_matrix(q_GB: np.ndarray) -> np.ndarray:
    """D^{B/G} = R(q_GB)^T (N, 3, 3) of unit quaternions (N, 4), as so3.attitude_matrix."""
    q0, q1, q2, q3 = q_GB[:, 0], q_GB[:, 1], q_GB[:, 2], q_GB[:, 3]
    D = np.empty((len(q0), 3, 3))
    D[:, 0, 0] = 1.0 - 2.0 * (q2 * q2 + q3 * q3)
    D[:, 0, 1] = 2.0 * (q1 * q2 + q0 * q3)
    D[:, 0, 2] = 2.0 * (q1 * q3 - q0 * q2)
    D[:, 1, 0] = 2.0 * (q1 * q2 - q0 * q3)
    D[:, 1, 1] = 1.0 - 2.0 * (q1 * q1 + q3 * q3)
    D[:, 1, 2] = 2.0 * (q2 * q3 + q0 * q1)
    D[:, 2, 0] = 2.0 * (q1 * q3 + q0 * q2)
    D[:, 2, 1] = 2.0 * (q2 * q3 - q0 * q1)
    D[:, 2, 2] = 1.0 - 2.0 * (q1 * q1 + q2 * q2)
    return D


def mat_mul_transpose(A: np.ndarray, B: np.ndarray) -> np.ndarray:
    """A B^T per vehicle (N, 3, 3): element ij = row_i(A) . row_j(B), in so3's order."""
    a, b = A[:, :, None, :], B[:, None, :, :]
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1] + a[..., 2] * b[..., 2]


def _shepperd(D: np.ndarray, branch: int) -> np.ndarray:
    """One branch of so3.quat_from_attitude_matrix (Shepperd's method) on (K, 3, 3)."""
    d11, d12, d13 = D[:, 0, 0], D[:, 0, 1], D[:, 0, 2]
    d21, d22, d23 = D[:, 1, 0], D[:, 1, 1], D[:, 1, 2]
    d31, d32, d33 = D[:, 2, 0], D[:, 2, 1], D[:, 2, 2]
    tr = d11 + d22 + d33
    if branch == 0:
        q0 = 0.5 * np.sqrt(np.maximum(1.0 + tr, 0.0))
        s = 0.25 / q0
        return np.stack([q0, (d23 - d32) * s, (d31 - d13) * s, (d12 - d21) * s], axis=1)
    if branch == 1:
        q1 = 0.5 * np.sqrt(np.maximum(1.0 + 2.0 * d11 - tr, 0.0))
        s = 0.25 / q1
        return np.stack([(d23 - d32) * s, q1, (d12 + d21) * s, (d13 + d31) * s], axis=1)
    if branch == 2:
        q2 = 0.5 * np.sqrt(np.maximum(1.0 + 2.0 * d22 - tr, 0.0))
        s = 0.25 / q2
        return np.stack([(d31 - d13) * s, (d12 + d21) * s, q2, (d23 + d32) * s], axis=1)
    q3 = 0.5 * np.sqrt(np.maximum(1.0 + 2.0 * d33 - tr, 0.0))
    s = 0.25 / q3
    return np.stack([(d12 - d21) * s, (d13 + d31) * s, (d23 + d32) * s, q3], axis=1)


def mrp_from_attitude_matrix(D: np.ndarray) -> np.ndarray:
    """MRP p = q_vec / (1 + q0) (N, 3) of attitude matrices (N, 3, 3), q0 >= 0, as so3's.

    Shepperd's branch 0 (the trace largest: rotations below 120 deg) is computed for
    every vehicle, the others only where they are taken."""
    d11, d22, d33 = D[:, 0, 0], D[:, 1, 1], D[:, 2, 2]
    tr = d11 + d22 + d33
    b0 = (tr >= d11) & (tr >= d22) & (tr >= d33)
    if b0.all():
        q = _shepperd(D, 0)
    else:
        b1 = ~b0 & (d11 >= d22) & (d11 >= d33)
        b2 = ~b0 & ~b1 & (d22 >= d33)
        b3 = ~(b0 | b1 | b2)
        q = np.empty((len(D), 4))
        for branch, mask in enumerate((b0, b1, b2, b3)):
            if mask.any():
                q[mask] = _shepperd(D[mask], branch)
        q = np.where(q[:, :1] < 0.0, -q, q)
    s = 1.0 / (1.0 + q[:, 0])
    return q[:, 1:] * s[:, None]


def F1(p: np.ndarray, Omega: np.ndarray) -> np.ndarray:
    """(22): pdot = 1/4 (1 - p.p) Omega - 1/2 [Omega x] p + 1/2 (Omega.p) p, (N, 3)."""
    a = (0.25 * (1.0 - dot(p, p)))[:, None]
    b = (0.5 * dot(Omega, p))[:, None]
    return a * Omega - 0.5 * cross(Omega, p) + b * p


def dF1dp_times(p: np.ndarray, Omega: np.ndarray, x: np.ndarray) -> np.ndarray:
    """(dF1/dp) x, as the scalar dF1dp_times, (N, 3)."""
    px = dot(p, x)[:, None]
    wx = dot(Omega, x)[:, None]
    wp = dot(Omega, p)[:, None]
    return 0.5 * (-Omega * px - cross(Omega, x) + p * wx + wp * x)


def Delta_inv_times(p: np.ndarray, x: np.ndarray) -> np.ndarray:
    """Delta^-1 x = 4 ((1 - p.p) x - 2 p x x + 2 p (p.x)) / (1 + p.p)^2, (N, 3)."""
    pp = dot(p, p)
    s = (4.0 / ((1.0 + pp) * (1.0 + pp)))[:, None]
    a = (1.0 - pp)[:, None]
    b = (2.0 * dot(p, x))[:, None]
    return s * (a * x - 2.0 * cross(p, x) + b * p)


def attitude_law(
    gains: AttitudeGainsN, J: np.ndarray, D: np.ndarray, Dbar: np.ndarray, Omega_B: np.ndarray
) -> AttitudeOutputN:
    """Torque commands (32) with (46) of N vehicles (shapes in the module docstring)."""
    L1, L2, G1, G2 = gains.L1, gains.L2, gains.G1, gains.G2
    p = mrp_from_attitude_matrix(mat_mul_transpose(D, Dbar))  # (19), (21)
    pdot = F1(p, Omega_B)  # (22), (20) with Omegabar = 0
    Sa = p + L1 * sig(p, G1) + L2 * sig(pdot, G2)  # (28)
    s0, s1, s2 = Sa[:, 0], Sa[:, 1], Sa[:, 2]
    k = 1.0 / (np.sqrt(s0 * s0 + s1 * s1 + s2 * s2) + gains.delta)
    Psi = Sa * k[:, None]  # (46)
    dF1 = dF1dp_times(p, Omega_B, pdot)  # (dF1/dp) F1
    v = (
        gains.C1 * Psi
        + gains.C2 * Sa
        + dF1
        + (1.0 + L1 * G1 * np.power(np.abs(p), G1 - 1.0)) * sig(pdot, 2.0 - G2) / (L2 * G2)
    )
    w = Delta_inv_times(p, v)
    h = J * Omega_B  # J Omega; J F2 = (J Omega) x Omega (27)
    rho = gains.rho_T_Nm[:, None]
    Tbar = -J * w - rho * Psi - cross(h, Omega_B)  # (32), simplified
    return AttitudeOutputN(Tbar, p, pdot, Sa)
