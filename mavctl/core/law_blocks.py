"""The two law blocks of Fig. 2 for each control law: PC (position -> Fbar_G [N], G z up) and
AC (attitude command -> Tbar_B [N m], B FLU), plus the collective thrust handed to CA2.

Every law goes through the same CA1 (55)-(58) and CA2 (62)-(65), so a comparison between laws
is a comparison of these blocks only. One class per law, with the same three calls:

    position(r_G, v_G, rbar_G, vbar_G, abar_G, dt_s) -> PositionOutput   (every position period)
    attitude(D, Dbar, Omega_B, dt_s) -> AttitudeOutput                   (every attitude period)
    thrust(cmd, D) -> Fbar [N]         (to CA2; ControlOutput.attitude_command.Fbar is it)
    reset()                                                               (forget the state)

Diagnostics keep one meaning across laws: rt, vt are the position and velocity errors (47)-
(48); p is the MRP of the attitude error D Dbar^T (19), (21) and pdot its rate (22). Sp and Sa
are the paper's sliding variables (53), (28): NaN for the baselines, which have none.
"""

from __future__ import annotations

import math

from mavctl.core.allocator1 import AttitudeCommand
from mavctl.core.attitude_controller import F1, AttitudeOutput, attitude_law
from mavctl.core.config import Airframe, Gains
from mavctl.core.position_controller import PositionOutput, position_law
from mavctl.core.px4_cascade import (
    RateState,
    VelocityState,
    attitude_rate_setpoint,
    hover_thrust,
    rate_control,
    torque_range_Nm,
    velocity_control,
)
from mavctl.core.se3_control import NAN3, collective_thrust, se3_force, se3_moment
from mavctl.core.so3 import Mat3, Vec3, mat_mul_transpose, quat_from_attitude_matrix
from mavctl.core.so3 import mrp_from_attitude_matrix as mrp


class SmcBlocks:
    """The paper's laws: PC (54) and AC (32) with the gains as given (FNTSMC) or with
    L1 = L3 = 0 (NTSMC, Gains.as_ntsmc(): the caller passes the gains it wants)."""

    def __init__(self, airframe: Airframe, gains: Gains) -> None:
        self.gains = gains
        self.m, self.g, self.J = airframe.mass_kg, airframe.gravity_m_s2, airframe.inertia_kg_m2

    def reset(self) -> None:
        """Stateless."""

    def position(self, r_G, v_G, rbar_G, vbar_G, abar_G, dt_s: float) -> PositionOutput:
        return position_law(self.gains.position, self.m, self.g, r_G, v_G, rbar_G, vbar_G, abar_G)

    def attitude(self, D: Mat3, Dbar: Mat3, Omega_B: Vec3, dt_s: float) -> AttitudeOutput:
        return attitude_law(self.gains.attitude, self.J, D, Dbar, Omega_B)

    def thrust(self, cmd: AttitudeCommand, D: Mat3) -> float:
        return cmd.Fbar  # Fbar = |Fbar_G| (Section III-A)


class Px4Blocks:
    """PX4's cascade (mavctl.core.px4_cascade), scaled to the airframe: thrust 1 = nr f_max
    [N], unit torque = torque_range_Nm [N m] per axis, hover thrust m g / (nr f_max)."""

    def __init__(self, airframe: Airframe, gains: Gains) -> None:
        self.k = gains.px4
        self.h = hover_thrust(airframe)
        self.thrust_range_N = airframe.nr * airframe.actuator.f_max_N
        self.torque_range_Nm = torque_range_Nm(airframe)
        self.rate_max = tuple(math.radians(x) for x in self.k.rate_max_deg_s)
        self.reset()

    def reset(self) -> None:
        self.vel_state = VelocityState()
        self.rate_state = RateState()

    def position(self, r_G, v_G, rbar_G, vbar_G, abar_G, dt_s: float) -> PositionOutput:
        thr, _a, self.vel_state = velocity_control(
            self.k, self.h, r_G, v_G, rbar_G, vbar_G, abar_G, self.vel_state, dt_s
        )
        T = self.thrust_range_N
        rt = (r_G[0] - rbar_G[0], r_G[1] - rbar_G[1], r_G[2] - rbar_G[2])
        vt = (v_G[0] - vbar_G[0], v_G[1] - vbar_G[1], v_G[2] - vbar_G[2])
        return PositionOutput((thr[0] * T, thr[1] * T, thr[2] * T), rt, vt, NAN3)

    def attitude(self, D: Mat3, Dbar: Mat3, Omega_B: Vec3, dt_s: float) -> AttitudeOutput:
        q, qd = quat_from_attitude_matrix(D), quat_from_attitude_matrix(Dbar)
        w = attitude_rate_setpoint(q, qd, self.k.att_p, self.k.yaw_weight)
        lim = self.rate_max
        w_sp = tuple(min(max(w[i], -lim[i]), lim[i]) for i in range(3))  # MC_*RATE_MAX
        tau, self.rate_state = rate_control(self.k, w_sp, Omega_B, self.rate_state, dt_s)  # type: ignore[arg-type]
        r = self.torque_range_Nm
        p = mrp(mat_mul_transpose(D, Dbar))
        Tbar_B = (tau[0] * r[0], tau[1] * r[1], tau[2] * r[2])  # normalised -> N m
        return AttitudeOutput(Tbar_B, p, F1(p, Omega_B), NAN3)

    def thrust(self, cmd: AttitudeCommand, D: Mat3) -> float:
        return cmd.Fbar  # PX4: thrust_body = -|thr_sp| (the full vector's length)


class Se3Blocks:
    """Lee et al.'s geometric controller (mavctl.core.se3_control); stateless."""

    def __init__(self, airframe: Airframe, gains: Gains) -> None:
        self.k = gains.se3
        self.m, self.g, self.J = airframe.mass_kg, airframe.gravity_m_s2, airframe.inertia_kg_m2

    def reset(self) -> None:
        """Stateless."""

    def position(self, r_G, v_G, rbar_G, vbar_G, abar_G, dt_s: float) -> PositionOutput:
        return se3_force(self.k, self.m, self.g, r_G, v_G, rbar_G, vbar_G, abar_G)

    def attitude(self, D: Mat3, Dbar: Mat3, Omega_B: Vec3, dt_s: float) -> AttitudeOutput:
        return se3_moment(self.k, self.J, D, Dbar, Omega_B)

    def thrust(self, cmd: AttitudeCommand, D: Mat3) -> float:
        return _u1(cmd, D)


def _u1(cmd: AttitudeCommand, D: Mat3) -> float:
    """Lee's u1 = F_des . R e3 from CA1's record (Fbar_G = Fbar nbar_G)."""
    F = cmd.Fbar
    n = cmd.nbar_G
    return collective_thrust((F * n[0], F * n[1], F * n[2]), D)


LawBlocks = SmcBlocks | Px4Blocks | Se3Blocks
