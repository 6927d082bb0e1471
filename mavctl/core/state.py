"""Plain data flowing into the controller: the vehicle state and the setpoint.

All in the paper's frames: G ground, z up; B body FLU. Quaternions are scalar first,
(q0, q1, q2, q3), and q_GB rotates B vectors into G: a_G = R(q_GB) a_B. The paper's
attitude matrix is D = D^{B/G} = R(q_GB)^T (a_B = D a_G).
"""

from __future__ import annotations

from dataclasses import dataclass

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]


@dataclass(frozen=True)
class VehicleState:
    """State at time t_s [s]: r_G [m], v_G [m/s], q_GB (unit), Omega_B [rad/s]."""

    t_s: float
    r_G: Vec3
    v_G: Vec3
    q_GB: Quat
    Omega_B: Vec3


@dataclass(frozen=True)
class Setpoint:
    """Position command (47)-(48): rbar_G [m], vbar_G = d rbar/dt [m/s], heading psibar [rad].

    abar_G [m/s^2] is the command's acceleration, fed forward in the position law (an
    extension of (54), zero by default; the paper treats it as part of the disturbance).
    psibar is the third angle of the Euler 1-2-3 sequence of CA1 (58): for a level attitude
    it is the angle from x_G to the body x axis, positive towards y_G.
    """

    r_G: Vec3
    v_G: Vec3 = (0.0, 0.0, 0.0)
    psi_rad: float = 0.0
    a_G: Vec3 = (0.0, 0.0, 0.0)
