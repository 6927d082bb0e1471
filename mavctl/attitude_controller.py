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

import math
from dataclasses import dataclass

from mavctl.config import AttitudeGains
from mavctl.so3 import Mat3, Quat, Vec3, attitude_matrix, cross, dot, mat_mul_transpose, sig
from mavctl.so3 import mrp_from_attitude_matrix as mrp


@dataclass(frozen=True)
class AttitudeOutput:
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
    """
    L1, L2, G1, G2, C1, C2 = gains.L1, gains.L2, gains.G1, gains.G2, gains.C1, gains.C2
    p = mrp(mat_mul_transpose(D, Dbar))  # (19), (21)
    Omega = Omega_B  # (20) with Omegabar = 0
    pdot = F1(p, Omega)  # (22)
    sp1 = sig(p, G1)
    sp2 = sig(pdot, G2)
    Sa = (  # (28)
        p[0] + L1[0] * sp1[0] + L2[0] * sp2[0],
        p[1] + L1[1] * sp1[1] + L2[1] * sp2[1],
        p[2] + L1[2] * sp1[2] + L2[2] * sp2[2],
    )
    k = 1.0 / (math.sqrt(dot(Sa, Sa)) + gains.delta)  # (46)
    Psi = (Sa[0] * k, Sa[1] * k, Sa[2] * k)
    JOmega = (J[0] * Omega[0], J[1] * Omega[1], J[2] * Omega[2])
    gyro = cross(JOmega, Omega)  # J F2 (27)
    dF1 = dF1dp_times(p, Omega, pdot)  # (dF1/dp) F1
    s2 = (  # sig^{2I-G2}(pdot)
        math.copysign(abs(pdot[0]) ** (2.0 - G2[0]), pdot[0]),
        math.copysign(abs(pdot[1]) ** (2.0 - G2[1]), pdot[1]),
        math.copysign(abs(pdot[2]) ** (2.0 - G2[2]), pdot[2]),
    )
    v = tuple(
        C1[i] * Psi[i]
        + C2[i] * Sa[i]
        + dF1[i]
        + (1.0 + L1[i] * G1[i] * abs(p[i]) ** (G1[i] - 1.0)) * s2[i] / (L2[i] * G2[i])
        for i in range(3)
    )
    w = Delta_inv_times(p, v)
    rho = gains.rho_T_Nm
    Tbar = (  # (32), simplified as in the module docstring
        -J[0] * w[0] - rho * Psi[0] - gyro[0],
        -J[1] * w[1] - rho * Psi[1] - gyro[1],
        -J[2] * w[2] - rho * Psi[2] - gyro[2],
    )
    return AttitudeOutput(Tbar_B=Tbar, p=p, pdot=pdot, Sa=Sa)


def attitude_law_q(
    gains: AttitudeGains, J: Vec3, q_GB: Quat, Dbar: Mat3, Omega_B: Vec3
) -> AttitudeOutput:
    """attitude_law with the attitude given as the quaternion q_GB."""
    return attitude_law(gains, J, attitude_matrix(q_GB), Dbar, Omega_B)
