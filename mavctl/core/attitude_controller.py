"""AC, the attitude controller of Fig. 2: the multi-input FNTSMC law (32) with (46).

Symbols (Section III-B):
    D      attitude matrix D^{B/G} (a_B = D a_G)      Dbar  attitude command (from CA1)
    Dt     Dtilde = D Dbar^T (19)                      p     MRP of Dtilde (21)
    Omega  body rate Omega_B [rad/s]; Omegabar = 0 in the design, so Omegatilde = Omega (20)
    pdot   F1(p, Omega) (22)                           F2    J^-1 (J Omega) x Omega (27)
    Delta  dF1/dOmega (72)                             Sa    sliding variable (28)
    Psi    Sa / (|Sa| + delta) (46)                    Tbar  torque command in B [N m]
    L1, L2, G1, G2, C1, C2, rho_T, delta: gains (AttitudeGains); diagonal matrices as 3-tuples.

The NTSMC baseline is this law with L1 = 0 (Gains.as_ntsmc()).

Implementation: (32) is
    Tbar = -J Delta^-1 [ C1 Psi + C2 Sa + Delta J^-1 Psi rho_T + (dF1/dp) F1 + Delta F2
                         + L2^-1 G2^-1 (I + L1 G1 diag(|p|^{G1-I})) sig^{2I-G2}(pdot) ].
Two of its terms simplify exactly: J Delta^-1 Delta J^-1 Psi rho_T = rho_T Psi and
J Delta^-1 Delta F2 = (J Omega) x Omega. Delta^-1 has the closed form
4 ((1 - p.p) I - 2 [p x] + 2 p p^T) / (1 + p.p)^2 (Delta = B/4 with B the MRP kinematics
matrix, B^-1 = B^T / (1 + p.p)^2), and (dF1/dp) F1 is applied to the vector without forming
the matrix. tests/test_attitude_controller.py checks this against (32) written with
matrices and numpy.linalg.inv.
"""

from __future__ import annotations

from math import copysign, sqrt
from typing import NamedTuple

from mavctl.core.config import AttitudeGains
from mavctl.core.so3 import Mat3, Vec3, cross, dot, mat_mul_transpose
from mavctl.core.so3 import mrp_from_attitude_matrix as mrp


class AttitudeOutput(NamedTuple):
    """Result of one attitude-law evaluation.

    Tbar_B: torque command [N m] in B. p: MRP error (21) [-]. pdot: its rate (22) [1/s].
    Sa: sliding variable (28) [-].
    """

    Tbar_B: Vec3
    p: Vec3
    pdot: Vec3
    Sa: Vec3


def F1(p: Vec3, Omega: Vec3) -> Vec3:
    """(22)/(24): pdot = 1/4 (1 - p.p) Omega - 1/2 [Omega x] p + 1/2 (Omega.p) p.

    Since F1 is linear in Omega, F1(p, x) = Delta x for any x (72).
    """
    a = 0.25 * (1.0 - dot(p, p))
    w_x_p = cross(Omega, p)
    b = 0.5 * dot(Omega, p)
    return (
        a * Omega[0] - 0.5 * w_x_p[0] + b * p[0],
        a * Omega[1] - 0.5 * w_x_p[1] + b * p[1],
        a * Omega[2] - 0.5 * w_x_p[2] + b * p[2],
    )


def dF1dp_times(p: Vec3, Omega: Vec3, x: Vec3) -> Vec3:
    """(dF1/dp) x with dF1/dp = -1/2 Omega p^T - 1/2 [Omega x] + 1/2 (p Omega^T + (Omega.p) I)."""
    px = dot(p, x)
    wx = dot(Omega, x)
    wp = dot(Omega, p)
    w_cross_x = cross(Omega, x)
    return (
        0.5 * (-Omega[0] * px - w_cross_x[0] + p[0] * wx + wp * x[0]),
        0.5 * (-Omega[1] * px - w_cross_x[1] + p[1] * wx + wp * x[1]),
        0.5 * (-Omega[2] * px - w_cross_x[2] + p[2] * wx + wp * x[2]),
    )


def Delta_inv_times(p: Vec3, x: Vec3) -> Vec3:
    """Delta^-1 x = 4 ((1 - p.p) x - 2 p x x + 2 p (p.x)) / (1 + p.p)^2 (inverse of (72))."""
    pp = dot(p, p)
    s = 4.0 / ((1.0 + pp) * (1.0 + pp))
    a = 1.0 - pp
    p_x_x = cross(p, x)
    b = 2.0 * dot(p, x)
    return (
        s * (a * x[0] - 2.0 * p_x_x[0] + b * p[0]),
        s * (a * x[1] - 2.0 * p_x_x[1] + b * p[1]),
        s * (a * x[2] - 2.0 * p_x_x[2] + b * p[2]),
    )


def attitude_law(
    gains: AttitudeGains, J: Vec3, D: Mat3, Dbar: Mat3, Omega_B: Vec3
) -> AttitudeOutput:
    """Torque command (32) with (46) for attitude D, command Dbar and body rate Omega_B.

    J: diag(J_B) [kg m^2]. D, Dbar: attitude matrices D^{B/G}. Omega_B [rad/s] in B.
    Written out in scalars: this runs at the attitude rate (1 kHz) in CPython.
    """
    L1, L2, G1, G2, C1, C2 = gains.L1, gains.L2, gains.G1, gains.G2, gains.C1, gains.C2
    p = mrp(mat_mul_transpose(D, Dbar))  # (19), (21)
    px, py, pz = p
    wx, wy, wz = Omega_B  # (20) with Omegabar = 0
    pdot = F1(p, Omega_B)  # (22)
    dx, dy, dz = pdot
    Sa = (  # (28)
        px + L1[0] * copysign(abs(px) ** G1[0], px) + L2[0] * copysign(abs(dx) ** G2[0], dx),
        py + L1[1] * copysign(abs(py) ** G1[1], py) + L2[1] * copysign(abs(dy) ** G2[1], dy),
        pz + L1[2] * copysign(abs(pz) ** G1[2], pz) + L2[2] * copysign(abs(dz) ** G2[2], dz),
    )
    k = 1.0 / (sqrt(Sa[0] * Sa[0] + Sa[1] * Sa[1] + Sa[2] * Sa[2]) + gains.delta)
    Psi = (Sa[0] * k, Sa[1] * k, Sa[2] * k)  # (46)
    dF1 = dF1dp_times(p, Omega_B, pdot)  # (dF1/dp) F1
    # bracket of (32) without the two terms that cancel against J Delta^-1 (module docstring)
    v = (
        C1[0] * Psi[0]
        + C2[0] * Sa[0]
        + dF1[0]
        + (1.0 + L1[0] * G1[0] * abs(px) ** (G1[0] - 1.0))
        * copysign(abs(dx) ** (2.0 - G2[0]), dx)
        / (L2[0] * G2[0]),
        C1[1] * Psi[1]
        + C2[1] * Sa[1]
        + dF1[1]
        + (1.0 + L1[1] * G1[1] * abs(py) ** (G1[1] - 1.0))
        * copysign(abs(dy) ** (2.0 - G2[1]), dy)
        / (L2[1] * G2[1]),
        C1[2] * Psi[2]
        + C2[2] * Sa[2]
        + dF1[2]
        + (1.0 + L1[2] * G1[2] * abs(pz) ** (G1[2] - 1.0))
        * copysign(abs(dz) ** (2.0 - G2[2]), dz)
        / (L2[2] * G2[2]),
    )
    w = Delta_inv_times(p, v)
    Jx, Jy, Jz = J
    hx, hy, hz = Jx * wx, Jy * wy, Jz * wz  # J Omega; J F2 = (J Omega) x Omega (27)
    rho = gains.rho_T_Nm
    Tbar = (  # (32), simplified as in the module docstring
        -Jx * w[0] - rho * Psi[0] - (hy * wz - hz * wy),
        -Jy * w[1] - rho * Psi[1] - (hz * wx - hx * wz),
        -Jz * w[2] - rho * Psi[2] - (hx * wy - hy * wx),
    )
    return AttitudeOutput(Tbar, p, pdot, Sa)
