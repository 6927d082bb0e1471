"""PX4's multicopter inner loop, as the simulated PX4 flies it: attitude P, rate PID, allocation.

Pure maths (no MAVLink, no clock): :class:`Px4InnerLoop` takes an attitude setpoint
(q_GB, Omega_B feed-forward, normalised collective thrust) and the vehicle's true state and
returns the motor outputs u_i in [0, 1]; thrust of rotor i = u_i f_max (PX4's THR_MDL_FAC = 0:
thrust linear in the output). Frames are the paper's (G = NWU, B = FLU); PX4 works in
NED/FRD, but every law below is frame-covariant (the thrust axis is the body z axis in both),
so only the signs of the effectiveness rows differ, and they come from the airframe itself.

Symbols
    q, qd        measured / desired attitude q_GB (Hamilton, scalar first)
    e_z, e_z_d   body z axis in G, measured / desired (the thrust direction)
    qd_red       the reduced attitude: qd's thrust direction reached by the shortest rotation
    eq           attitude error 2 Im(q^-1 qd) (the small-angle rotation vector, B)
    w, w_sp      body rate, measured / setpoint [rad/s] (B)
    tau          normalised torque in [-1, 1] per axis (PX4's vehicle_torque_setpoint)
    B            effectiveness: [F; T_B] = B u, B = f_max Gamma (18) (CA_ROTORx_CT = f_max,
                 CA_ROTORx_KM = ktau / kf = k)
    M            mix: pinv(B), columns normalised as PX4's ControlAllocationPseudoInverse

PX4 sources (PX4-Autopilot main): src/modules/mc_att_control/AttitudeControl (reduced
attitude, yaw weight), src/modules/mc_rate_control/RateControl (PID, integrator
de-weighted at high rate error), src/modules/control_allocator (pseudo-inverse, matrix
normalisation). Default gains: mc_att_control_params.yaml and mc_rate_control_params.yaml.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mavctl.core.config import Airframe
from mavctl.core.px4_cascade import (  # noqa: F401 (re-exported: ardupilot_inner_loop)
    DTERM_CUTOFF_HZ,
    I_FACTOR_RATE,
    RateState,
    _z_axis,
    attitude_error,
    hover_thrust,
    mix_matrix,
    pinv_effectiveness,
    rate_control,
)
from mavctl.core.px4_cascade import attitude_rate_setpoint as _rate_setpoint
from mavctl.core.so3 import quat_from_attitude_matrix
from mavctl.core.state import VehicleState

__all__ = [
    "ATTITUDE_PERIOD_S",
    "RATE_PERIOD_S",
    "AttitudeSetpoint",
    "Px4Gains",
    "Px4InnerLoop",
    "HoldGains",
    "attitude_error",
    "attitude_rate_setpoint",
    "hold_setpoint",
    "hover_thrust",
    "mix_matrix",
    "pinv_effectiveness",
]

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

ATTITUDE_PERIOD_S = 0.004  # mc_att_control runs on vehicle_attitude (EKF2 output, 250 Hz)
RATE_PERIOD_S = 0.001  # mc_rate_control runs on the gyro (here every physics sub-step)


@dataclass(frozen=True)
class Px4Gains:
    """PX4's attitude and rate gains (parameter name in each comment, PX4 default values).

    The rate gains are multiplied by the K multipliers (MC_*RATE_K) as PX4 does:
    P, I, D each times K. Rates in [rad/s] (PX4 stores the limits in deg/s). MC_ROLL_P /
    MC_PITCH_P 6.5 is the default of PX4's releases (mc_att_control_params.c); a recent main
    lowers it to 4.0 and adds an attitude reference model (MC_REF_W_N), not modelled here."""

    att_p: Vec3 = (6.5, 6.5, 2.8)  # MC_ROLL_P, MC_PITCH_P, MC_YAW_P
    yaw_weight: float = 0.4  # MC_YAW_WEIGHT
    rate_max: Vec3 = (math.radians(220.0), math.radians(220.0), math.radians(200.0))
    # MC_ROLLRATE_MAX, MC_PITCHRATE_MAX, MC_YAWRATE_MAX [deg/s in PX4]
    rate_p: Vec3 = (0.15, 0.15, 0.2)  # MC_ROLLRATE_P, MC_PITCHRATE_P, MC_YAWRATE_P
    rate_i: Vec3 = (0.2, 0.2, 0.1)  # MC_ROLLRATE_I, MC_PITCHRATE_I, MC_YAWRATE_I
    rate_d: Vec3 = (0.003, 0.003, 0.0)  # MC_ROLLRATE_D, MC_PITCHRATE_D, MC_YAWRATE_D
    rate_k: Vec3 = (1.0, 1.0, 1.0)  # MC_ROLLRATE_K, MC_PITCHRATE_K, MC_YAWRATE_K
    int_lim: Vec3 = (0.3, 0.3, 0.3)  # MC_RR_INT_LIM, MC_PR_INT_LIM, MC_YR_INT_LIM

    def params(self) -> dict[str, float]:
        """The gains by PX4 parameter name (PARAM_VALUE), limits in deg/s as PX4 has them."""
        out: dict[str, float] = {"MC_YAW_WEIGHT": self.yaw_weight}
        for i, axis in enumerate(("ROLL", "PITCH", "YAW")):
            out[f"MC_{axis}_P"] = self.att_p[i]
            out[f"MC_{axis}RATE_MAX"] = math.degrees(self.rate_max[i])
            out[f"MC_{axis}RATE_P"] = self.rate_p[i]
            out[f"MC_{axis}RATE_I"] = self.rate_i[i]
            out[f"MC_{axis}RATE_D"] = self.rate_d[i]
            out[f"MC_{axis}RATE_K"] = self.rate_k[i]
        for i, name in enumerate(("MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM")):
            out[name] = self.int_lim[i]
        return out


@dataclass(frozen=True)
class AttitudeSetpoint:
    """What the inner loop flies: q_GB (G NWU <- B FLU), Omega_B feed-forward [rad/s] (FLU),
    thrust = normalised collective thrust in [0, 1] (1: every motor at full output)."""

    q_GB: Quat
    Omega_B: Vec3
    thrust: float


# PX4's attitude error and its normalised mix are the core's (mavctl.core.px4_cascade, the
# `px4` baseline law flies the same maths); only the setpoint types and the loop are here.


def attitude_rate_setpoint(q: Quat, qd: Quat, gains: Px4Gains) -> Vec3:
    """PX4 AttitudeControl::update with the personality's gains: body-rate setpoint [rad/s]
    (B); see mavctl.core.px4_cascade.attitude_rate_setpoint."""
    return _rate_setpoint(q, qd, gains.att_p, gains.yaw_weight)


# --------------------------------------------------------------------------- allocation


# --------------------------------------------------------------------------- the loop


class Px4InnerLoop:
    """Attitude P at 250 Hz and rate PID + allocation at 1 kHz (every :meth:`update` call of
    RATE_PERIOD_S): setpoint and state in, motor outputs u_i in [0, 1] out.

    Simplifications: the true state is the estimate (no EKF, no gyro noise or filter except
    the D-term low-pass); no desaturation (PX4 reduces thrust or torque to fit the motors;
    here u is clipped), no airmode, no rate feed-forward gain (MC_*RATE_FF = 0 by default);
    the integrator stops while landed and is de-weighted at high rate error as PX4 does, but
    without PX4's saturation-direction anti-windup.
    """

    def __init__(self, airframe: Airframe, gains: Px4Gains | None = None) -> None:
        self.airframe = airframe
        self.gains = gains if gains is not None else Px4Gains()
        self.M = mix_matrix(airframe)  # (nr, 4)
        self.nr = airframe.nr
        self.reset()

    def reset(self) -> None:
        """Integrators, the D-term filter and the attitude loop's held output back to 0."""
        self._w_sp: Vec3 = (0.0, 0.0, 0.0)  # held between attitude updates [rad/s]
        self._rate = RateState()  # integrator, last rate, low-passed angular acceleration
        self._t_att = math.inf  # time since the last attitude update [s]
        self.tau: Vec3 = (0.0, 0.0, 0.0)
        self.u: tuple[float, ...] = (0.0,) * self.nr

    @property
    def rate_setpoint(self) -> Vec3:
        """The body-rate setpoint the rate loop is tracking [rad/s] (B, FLU)."""
        return self._w_sp

    def update(
        self, sp: AttitudeSetpoint, x: VehicleState, landed: bool, dt_s: float = RATE_PERIOD_S
    ) -> tuple[float, ...]:
        """One rate-loop period dt_s [s] (the attitude P every ATTITUDE_PERIOD_S): u in [0, 1]."""
        g = self.gains
        self._t_att += dt_s
        if self._t_att >= ATTITUDE_PERIOD_S - 1e-9:
            self._t_att = 0.0
            w = attitude_rate_setpoint(x.q_GB, sp.q_GB, g)
            w = tuple(wi + fi for wi, fi in zip(w, sp.Omega_B, strict=True))  # feed-forward
            self._w_sp = tuple(  # type: ignore[assignment]
                min(max(wi, -lim), lim) for wi, lim in zip(w, g.rate_max, strict=True)
            )
        # the rate PID is the core's (the px4 baseline law flies the same one)
        self.tau, self._rate = rate_control(g, self._w_sp, x.Omega_B, self._rate, dt_s, landed)
        T = min(max(sp.thrust, 0.0), 1.0)
        u = self.M @ np.array((T, *self.tau))
        self.u = tuple(float(min(max(ui, 0.0), 1.0)) for ui in u)
        return self.u

    def rotor_thrusts_N(self) -> tuple[float, ...]:
        """Thrust of each rotor [N] for the outputs u: u_i f_max (THR_MDL_FAC = 0)."""
        f_max = self.airframe.actuator.f_max_N
        return tuple(ui * f_max for ui in self.u)


# --------------------------------------------------------------------------- Hold / Land


@dataclass(frozen=True)
class HoldGains:
    """The built-in position hold / land (PX4's mc_pos_control cascade, P on position, P on
    velocity to an acceleration; PX4 defaults): MPC_XY_P, MPC_Z_P [1/s];
    MPC_XY_VEL_P_ACC, MPC_Z_VEL_P_ACC [1/s]; MPC_LAND_SPEED [m/s]; MPC_TILTMAX_AIR [deg];
    MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_DN/UP [m/s] (the velocity setpoint's bounds)."""

    xy_p: float = 0.95  # MPC_XY_P
    z_p: float = 1.0  # MPC_Z_P
    xy_vel_p: float = 1.8  # MPC_XY_VEL_P_ACC
    z_vel_p: float = 4.0  # MPC_Z_VEL_P_ACC
    land_speed_m_s: float = 0.7  # MPC_LAND_SPEED
    tilt_max_deg: float = 45.0  # MPC_TILTMAX_AIR
    xy_vel_max_m_s: float = 12.0  # MPC_XY_VEL_MAX
    z_vel_max_dn_m_s: float = 1.0  # MPC_Z_VEL_MAX_DN
    z_vel_max_up_m_s: float = 3.0  # MPC_Z_VEL_MAX_UP


def hold_setpoint(
    x: VehicleState,
    r_hold_G: Vec3,
    yaw_hold_rad: float,
    airframe: Airframe,
    land: bool = False,
    gains: HoldGains | None = None,
) -> AttitudeSetpoint:
    """Attitude setpoint holding r_hold_G [m] (G) and the heading yaw_hold_rad [rad] (Hold),
    or, with land, holding the horizontal position and descending at MPC_LAND_SPEED.

    A simplification of PX4's position controller: the position P gives a velocity setpoint
    (bounded), the velocity P an acceleration a_d (no velocity I or D), plus g e3; the thrust
    direction is a_d (tilt at most MPC_TILTMAX_AIR) and the normalised collective thrust is
    |a_d| MPC_THR_HOVER / g (thrust linear in the output, THR_MDL_FAC = 0)."""
    k = gains if gains is not None else HoldGains()
    r, v = x.r_G, x.v_G
    v_xy = [k.xy_p * (r_hold_G[i] - r[i]) for i in range(2)]
    n_xy = math.hypot(*v_xy)
    if n_xy > k.xy_vel_max_m_s:
        v_xy = [c * k.xy_vel_max_m_s / n_xy for c in v_xy]
    if land:
        v_z = -k.land_speed_m_s
    else:
        v_z = min(max(k.z_p * (r_hold_G[2] - r[2]), -k.z_vel_max_dn_m_s), k.z_vel_max_up_m_s)
    g = airframe.gravity_m_s2
    a = [k.xy_vel_p * (v_xy[0] - v[0]), k.xy_vel_p * (v_xy[1] - v[1])]
    a_z = k.z_vel_p * (v_z - v[2]) + g
    a_z = max(a_z, 0.1 * g)  # never command the thrust axis downwards
    a_xy_max = a_z * math.tan(math.radians(k.tilt_max_deg))
    n = math.hypot(*a)
    if n > a_xy_max:
        a = [c * a_xy_max / n for c in a]
    a_d = (a[0], a[1], a_z)
    norm = math.sqrt(sum(c * c for c in a_d))
    z_d = tuple(c / norm for c in a_d)
    x_c = (math.cos(yaw_hold_rad), math.sin(yaw_hold_rad), 0.0)
    y_d = _unit(_cross(z_d, x_c))
    x_d = _cross(y_d, z_d)
    q = quat_from_attitude_matrix((x_d, y_d, z_d))  # rows: the body axes in G
    return AttitudeSetpoint(q, (0.0, 0.0, 0.0), min(norm * hover_thrust(airframe) / g, 1.0))


def _cross(a: Sequence[float], b: Sequence[float]) -> Vec3:
    return (a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0])


def _unit(a: Vec3) -> Vec3:
    n = math.sqrt(a[0] ** 2 + a[1] ** 2 + a[2] ** 2)
    return (a[0] / n, a[1] / n, a[2] / n)
