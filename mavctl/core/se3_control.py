"""The `se3` baseline law: the geometric controller of Lee, Leok and McClamroch (2010, "Geometric
tracking control of a quadrotor UAV on SE(3)"), in the form RotorPy's SE3Control implements.

    e_x = r - rbar, e_v = v - vbar                                   [m], [m/s] (G)
    F_des = m (-kp e_x - kd e_v + abar + g e3)                       [N] (G, z up)
    b3_des = F_des / |F_des|; R_des from b3_des and the heading
    e_R = 1/2 vee(R_des^T R - R^T R_des)                             [-] (B)
    e_W = Omega - R^T R_des Omega_des, Omega_des = 0                 [rad/s] (B)
    M = J (-kR e_R - kW e_W) + Omega x J Omega                       [N m] (B)
    u1 = F_des . R e3                                                 [N]

R = R(q_GB) maps B to G, so R = D^T with the paper's attitude matrix D = D^{B/G}.
In mavctl's hierarchy (Fig. 2) F_des replaces PC's Fbar_G (54) and M replaces AC's Tbar_B
(32); R_des is CA1's Dbar^T (55)-(58): its third column is b3_des as in Lee's paper, and the
heading is CA1's (the last angle of the 1-2-3 sequence) where RotorPy builds
b2 = b3 x (cos psi, sin psi, 0); the two headings agree for a level command and differ by a
term of second order in the tilt. The collective thrust is Lee's u1 (F_des projected on the
body z axis), not |F_des|: see :func:`collective_thrust`.

Gains are per unit mass / inertia as in RotorPy (mavctl.core.config.Se3Gains): kp, kd
[1/s^2], [1/s] multiply m; kR, kW [1/s^2], [1/s] are inside J (...).
"""

from __future__ import annotations

import math

from mavctl.core.attitude_controller import F1, AttitudeOutput
from mavctl.core.config import Se3Gains
from mavctl.core.position_controller import PositionOutput
from mavctl.core.so3 import Mat3, Vec3, mat_mul_transpose
from mavctl.core.so3 import mrp_from_attitude_matrix as mrp

NAN3: Vec3 = (math.nan, math.nan, math.nan)  # no sliding variable in this law


def se3_force(
    gains: Se3Gains,
    m: float,
    g: float,
    r_G: Vec3,
    v_G: Vec3,
    rbar_G: Vec3,
    vbar_G: Vec3,
    abar_G: Vec3 = (0.0, 0.0, 0.0),
) -> PositionOutput:
    """F_des [N] (G, z up) of Lee et al. (RotorPy's F_des); Sp is NaN (no sliding variable)."""
    kp, kd = gains.kp_pos, gains.kd_pos
    ex = (r_G[0] - rbar_G[0], r_G[1] - rbar_G[1], r_G[2] - rbar_G[2])
    ev = (v_G[0] - vbar_G[0], v_G[1] - vbar_G[1], v_G[2] - vbar_G[2])
    F = (
        m * (-kp[0] * ex[0] - kd[0] * ev[0] + abar_G[0]),
        m * (-kp[1] * ex[1] - kd[1] * ev[1] + abar_G[1]),
        m * (-kp[2] * ex[2] - kd[2] * ev[2] + abar_G[2] + g),
    )
    return PositionOutput(F, ex, ev, NAN3)


def se3_moment(gains: Se3Gains, J: Vec3, D: Mat3, Dbar: Mat3, Omega_B: Vec3) -> AttitudeOutput:
    """M [N m] (B) of Lee et al. for attitude D, command Dbar (D^{B/G}) and rate Omega_B.

    p and pdot are the paper's attitude error (MRP of D Dbar^T (19), (21)) and its rate (22),
    reported for comparison with the paper's laws; Sa is NaN."""
    # R_des^T R = Dbar D^T; e_R = 1/2 vee(A - A^T), A = Dbar D^T
    A = mat_mul_transpose(Dbar, D)
    eR = (
        0.5 * (A[2][1] - A[1][2]),
        0.5 * (A[0][2] - A[2][0]),
        0.5 * (A[1][0] - A[0][1]),
    )
    kR, kW = gains.kp_att, gains.kd_att
    wx, wy, wz = Omega_B  # e_W = Omega (Omega_des = 0: CA1 gives no rate command)
    Jx, Jy, Jz = J
    hx, hy, hz = Jx * wx, Jy * wy, Jz * wz  # J Omega
    M = (
        Jx * (-kR[0] * eR[0] - kW[0] * wx) + (wy * hz - wz * hy),
        Jy * (-kR[1] * eR[1] - kW[1] * wy) + (wz * hx - wx * hz),
        Jz * (-kR[2] * eR[2] - kW[2] * wz) + (wx * hy - wy * hx),
    )
    p = mrp(mat_mul_transpose(D, Dbar))
    return AttitudeOutput(M, p, F1(p, Omega_B), NAN3)


def collective_thrust(Fbar_G: Vec3, D: Mat3) -> float:
    """Lee's u1 = F_des . R e3 [N]: the force command on the body z axis (the third row of D),
    >= 0 (the rotors cannot pull)."""
    b3 = D[2]
    return max(Fbar_G[0] * b3[0] + Fbar_G[1] * b3[1] + Fbar_G[2] * b3[2], 0.0)
