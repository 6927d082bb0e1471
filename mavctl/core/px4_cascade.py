"""The `px4` baseline law: PX4's multicopter cascade, as pure functions with explicit state.

    position P -> velocity PID -> acceleration -> thrust vector   (mc_pos_control)
    attitude: quaternion P, reduced attitude with yaw weight       (mc_att_control)
    rate PID -> normalised torque                                  (mc_rate_control)

In mavctl's hierarchy (Fig. 2) the first line replaces PC (54) and outputs the force command
Fbar_G [N] (G, z up); CA1 (55)-(58) turns it into the attitude command Dbar; the last two
lines replace AC (32) and output the torque command Tbar_B [N m] (B, FLU); CA2 allocates,
as for the paper's laws. Frames are the paper's (G z up, B FLU), not PX4's NED/FRD: every
law here is frame-covariant, so only signs of z move (PX4's "-g" in NED is "+g" here).

Symbols
    a_sp     acceleration setpoint [m/s^2] (G)     thr_G   thrust vector, normalised [-] (G)
    h        hover thrust MPC_THR_HOVER = m g / (nr f_max) [-] (PX4 estimates it; here the
             airframe's exact value, i.e. a converged hover-thrust estimator)
    q, qd    attitude / attitude setpoint q_GB     eq     reduced-attitude error [rad] (B)
    w_sp     body-rate setpoint [rad/s] (B)        tau    normalised torque in [-1, 1] (B)

Scaling to an airframe. PX4 is normalised at both ends: a collective thrust of 1 is every
rotor at f_max, i.e. nr f_max [N]; a torque of 1 on an axis is what the allocator's
normalised mix (PX4's ControlAllocationPseudoInverse: pinv of B = f_max Gamma (18), roll and
pitch columns sharing one scale, yaw by its largest entry) makes on that axis, i.e.
``torque_range_Nm(airframe)`` [N m]. So Fbar_G = nr f_max thr_G and Tbar_B = tau * range.

PX4 sources read (PX4-Autopilot): mc_pos_control/PositionControl (_positionControl,
_velocityControl with the vertical and tracking anti-windup, _accelerationControl),
mc_att_control/AttitudeControl, mc_rate_control/RateControl, control_allocator; default
values from their parameter files. Not modelled: the trajectory generator (where
MPC_ACC_HOR / MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX / MPC_JERK_AUTO limit the setpoint: here the
setpoint comes from mavctl's own trajectory), MPC_THR_XY_MARG, airmode, MC_*RATE_FF, the
attitude reference model of recent main.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import NamedTuple, Protocol

import numpy as np

from mavctl.core.config import Airframe, Px4CascadeGains
from mavctl.core.effectiveness import gamma_matrix
from mavctl.core.so3 import Quat, Vec3, quat_multiply

__all__ = [
    "DTERM_CUTOFF_HZ",
    "I_FACTOR_RATE",
    "VELD_CUTOFF_HZ",
    "RatePidGains",
    "RateState",
    "VelocityState",
    "attitude_error",
    "attitude_rate_setpoint",
    "hover_thrust",
    "mix_matrix",
    "pinv_effectiveness",
    "rate_control",
    "thrust_vector",
    "torque_range_Nm",
    "velocity_control",
]

DTERM_CUTOFF_HZ = 30.0  # IMU_DGYRO_CUTOFF: low-pass of the angular acceleration (rate D)
I_FACTOR_RATE = math.radians(400.0)  # RateControl: integrator de-weighted for big errors
VELD_CUTOFF_HZ = 5.0  # MPC_VELD_LP: low-pass of the velocity derivative (velocity D)
ONE_G = 9.80665  # PX4's CONSTANTS_ONE_G: gravity assumed by the tilt (ACC_DECOUPLE)


# --------------------------------------------------------------------------- quaternions


def _qconj(q: Sequence[float]) -> Quat:
    return (q[0], -q[1], -q[2], -q[3])


def _canonical(q: Quat) -> Quat:
    return q if q[0] >= 0.0 else (-q[0], -q[1], -q[2], -q[3])


def _z_axis(q: Sequence[float]) -> Vec3:
    """R(q) e3: the body z axis written in G."""
    q0, q1, q2, q3 = q
    return (2.0 * (q1 * q3 + q0 * q2), 2.0 * (q2 * q3 - q0 * q1), 1.0 - 2.0 * (q1 * q1 + q2 * q2))


def _quat_between(u: Vec3, v: Vec3) -> Quat:
    """The shortest rotation taking unit u to unit v (PX4's Quatf(src, dst))."""
    c = (u[1] * v[2] - u[2] * v[1], u[2] * v[0] - u[0] * v[2], u[0] * v[1] - u[1] * v[0])
    d = u[0] * v[0] + u[1] * v[1] + u[2] * v[2]
    if d < -1.0 + 1e-6:  # antiparallel: any axis orthogonal to u
        axis = (1.0, 0.0, 0.0) if abs(u[0]) < 0.9 else (0.0, 1.0, 0.0)
        c = (
            u[1] * axis[2] - u[2] * axis[1],
            u[2] * axis[0] - u[0] * axis[2],
            u[0] * axis[1] - u[1] * axis[0],
        )
        n = math.sqrt(c[0] ** 2 + c[1] ** 2 + c[2] ** 2)
        return (0.0, c[0] / n, c[1] / n, c[2] / n)
    q = (1.0 + d, c[0], c[1], c[2])
    n = math.sqrt(sum(x * x for x in q))
    return (q[0] / n, q[1] / n, q[2] / n, q[3] / n)


# --------------------------------------------------------------------------- attitude P


def attitude_error(q: Quat, qd: Quat, yaw_weight: float) -> Vec3:
    """The reduced-attitude error eq = 2 Im(q^-1 qd_w) [rad] (B), PX4 AttitudeControl::update.

    The thrust direction (roll/pitch) is corrected first: qd_red reaches e_z_d by the shortest
    rotation; the rotation about z that is left is mixed in with weight yaw_weight in [0, 1]
    (qd_w; 1: the full heading error). Also ArduCopter's split (thrust vector, then heading;
    AC_AttitudeControl::thrust_heading_rotation_angles) with yaw_weight = 1."""
    e_z, e_z_d = _z_axis(q), _z_axis(qd)
    qd_red = _quat_between(e_z, e_z_d)
    if abs(qd_red[1]) > 1.0 - 1e-5 or abs(qd_red[2]) > 1.0 - 1e-5:
        qd_red = qd  # the reduced attitude is undefined (thrust axes opposite): take qd
    else:
        qd_red = quat_multiply(qd_red, q)  # the full attitude with only the thrust axis corrected
    q_mix = _canonical(quat_multiply(_qconj(qd_red), qd))  # what is left: a rotation about z
    w = min(max(yaw_weight, 0.0), 1.0)
    m0, m3 = min(max(q_mix[0], -1.0), 1.0), min(max(q_mix[3], -1.0), 1.0)
    qd_w = quat_multiply(
        qd_red, (math.cos(w * math.acos(m0)), 0.0, 0.0, math.sin(w * math.asin(m3)))
    )
    qe = _canonical(quat_multiply(_qconj(q), qd_w))  # also the antipodal ambiguity: short way
    return (2.0 * qe[1], 2.0 * qe[2], 2.0 * qe[3])  # small-angle rotation vector (B)


def attitude_rate_setpoint(q: Quat, qd: Quat, att_p: Vec3, yaw_weight: float) -> Vec3:
    """PX4 AttitudeControl::update: body-rate setpoint [rad/s] (B) from the attitude error
    (:func:`attitude_error` with MC_YAW_WEIGHT); the yaw gain MC_YAW_P is divided by that
    weight (so it acts on the full yaw error when roll/pitch are settled)."""
    w = min(max(yaw_weight, 0.0), 1.0)
    eq = attitude_error(q, qd, w)
    k_yaw = att_p[2] / w if w > 1e-4 else att_p[2]
    return (att_p[0] * eq[0], att_p[1] * eq[1], k_yaw * eq[2])


# --------------------------------------------------------------------------- rate PID


class RatePidGains(Protocol):
    """What the rate PID reads (Px4CascadeGains, and the PX4 personality's own gains):
    MC_*RATE_P, _I, _D, _K and MC_*R_INT_LIM per body axis."""

    @property
    def rate_p(self) -> Vec3: ...
    @property
    def rate_i(self) -> Vec3: ...
    @property
    def rate_d(self) -> Vec3: ...
    @property
    def rate_k(self) -> Vec3: ...
    @property
    def int_lim(self) -> Vec3: ...


class RateState(NamedTuple):
    """The rate loop's memory: integrator [-] per axis, last measured rate [rad/s] (None
    before the first step) and the low-passed angular acceleration [rad/s^2] (B)."""

    integral: Vec3 = (0.0, 0.0, 0.0)
    w_prev: Vec3 | None = None
    wdot_f: Vec3 = (0.0, 0.0, 0.0)


def rate_control(
    g: RatePidGains, w_sp: Vec3, w: Vec3, s: RateState, dt_s: float, landed: bool = False
) -> tuple[Vec3, RateState]:
    """PX4 RateControl::update: normalised torque tau in [-1, 1] (B) and the next state.

    tau = K (P e - D wdot_f) + I, e = w_sp - w [rad/s]; D acts on the measured angular
    acceleration low-passed at IMU_DGYRO_CUTOFF; the integrator grows by K I e dt times
    (1 - (e / 400 deg/s)^2) (de-weighted at a large error), clamped to MC_*_INT_LIM, and
    stops while landed."""
    alpha = dt_s / (dt_s + 1.0 / (2.0 * math.pi * DTERM_CUTOFF_HZ))
    wdot_f = list(s.wdot_f)
    if s.w_prev is not None:
        for i in range(3):
            wdot_f[i] += alpha * ((w[i] - s.w_prev[i]) / dt_s - wdot_f[i])
    tau, integral = [0.0, 0.0, 0.0], list(s.integral)
    for i in range(3):
        k = g.rate_k[i]
        e = w_sp[i] - w[i]
        t = k * (g.rate_p[i] * e - g.rate_d[i] * wdot_f[i]) + integral[i]
        tau[i] = min(max(t, -1.0), 1.0)
        if not landed:
            i_factor = max(0.0, 1.0 - (e / I_FACTOR_RATE) ** 2)
            ii = integral[i] + i_factor * k * g.rate_i[i] * e * dt_s
            integral[i] = min(max(ii, -g.int_lim[i]), g.int_lim[i])
    out = (tau[0], tau[1], tau[2])
    return out, RateState((integral[0], integral[1], integral[2]), w, tuple(wdot_f))  # type: ignore[arg-type]


# --------------------------------------------------------------------------- velocity PID


class VelocityState(NamedTuple):
    """The velocity loop's memory: integrator [m/s^2] (G), last velocity [m/s] (None before
    the first step) and the low-passed acceleration [m/s^2] (G) for the D term."""

    integral: Vec3 = (0.0, 0.0, 0.0)
    v_prev: Vec3 | None = None
    a_f: Vec3 = (0.0, 0.0, 0.0)


def thrust_vector(a_sp: Vec3, h: float, tilt_max_rad: float) -> Vec3:
    """PX4 _accelerationControl: the normalised thrust vector thr_G [-] (G, z up) for the
    acceleration setpoint a_sp [m/s^2]: body z along (-a_x... in NED) = (a_x, a_y, g)
    normalised (tilt from the horizontal acceleration only, MPC_ACC_DECOUPLE), tilted at most
    tilt_max_rad; the collective (a_z + g) h / g, projected onto that axis."""
    bx, by, bz = a_sp[0], a_sp[1], ONE_G
    n = math.sqrt(bx * bx + by * by + bz * bz)
    bx, by, bz = bx / n, by / n, bz / n
    if bz < math.cos(tilt_max_rad):  # ControlMath::limitTilt about e3
        s = math.sin(tilt_max_rad) / math.hypot(bx, by)
        bx, by, bz = bx * s, by * s, math.cos(tilt_max_rad)
    T = (a_sp[2] + ONE_G) * (h / ONE_G) / bz
    return (bx * T, by * T, bz * T)


def velocity_control(
    g: Px4CascadeGains,
    h: float,
    r_G: Vec3,
    v_G: Vec3,
    rbar_G: Vec3,
    vbar_G: Vec3,
    abar_G: Vec3,
    s: VelocityState,
    dt_s: float,
) -> tuple[Vec3, Vec3, VelocityState]:
    """PX4 PositionControl::update (z up): (thr_G [-], a_sp [m/s^2], next state).

    Position P to a velocity setpoint, plus the feed-forward vbar_G, bounded by MPC_XY_VEL_MAX
    (the P part first, PX4's constrainXY) and MPC_Z_VEL_MAX_UP/DN; velocity PID to an
    acceleration, plus abar_G; thrust vector (:func:`thrust_vector`); vertical thrust clipped
    to [MPC_THR_MIN, MPC_THR_MAX] and horizontal to what MPC_THR_MAX leaves; anti-windup:
    the vertical integrator stops while saturated in the error's direction, the horizontal
    one tracks (gain 2 / MPC_XY_VEL_P_ACC) the acceleration lost to saturation; |I_z| <= g."""
    kp = (g.xy_p, g.xy_p, g.z_p)
    vp = (g.xy_p * (rbar_G[0] - r_G[0]), g.xy_p * (rbar_G[1] - r_G[1]))  # P part (xy)
    ff = (vbar_G[0], vbar_G[1])
    vsp_xy = _constrain_xy(vp, ff, g.xy_vel_max_m_s)
    vz = kp[2] * (rbar_G[2] - r_G[2]) + vbar_G[2]
    vz = min(max(vz, -g.z_vel_max_dn_m_s), g.z_vel_max_up_m_s)
    v_sp = (vsp_xy[0], vsp_xy[1], vz)
    # velocity derivative for D: finite difference of v, low-passed (MPC_VELD_LP)
    a_f = s.a_f
    if s.v_prev is not None:
        alpha = dt_s / (dt_s + 1.0 / (2.0 * math.pi * VELD_CUTOFF_HZ))
        a_f = tuple(  # type: ignore[assignment]
            a_f[i] + alpha * ((v_G[i] - s.v_prev[i]) / dt_s - a_f[i]) for i in range(3)
        )
    P = (g.xy_vel_p, g.xy_vel_p, g.z_vel_p)
    I_ = (g.xy_vel_i, g.xy_vel_i, g.z_vel_i)
    D = (g.xy_vel_d, g.xy_vel_d, g.z_vel_d)
    e = [v_sp[i] - v_G[i] for i in range(3)]
    a_sp = tuple(P[i] * e[i] + s.integral[i] - D[i] * a_f[i] + abar_G[i] for i in range(3))
    thr = list(thrust_vector(a_sp, h, math.radians(g.tilt_max_deg)))  # type: ignore[arg-type]
    if (thr[2] <= g.thr_min and e[2] <= 0.0) or (thr[2] >= g.thr_max and e[2] >= 0.0):
        e[2] = 0.0  # vertical anti-windup
    thr[2] = min(max(thr[2], g.thr_min), g.thr_max)
    xy_max = math.sqrt(max(g.thr_max * g.thr_max - thr[2] * thr[2], 0.0))
    n_xy = math.hypot(thr[0], thr[1])
    if n_xy > xy_max:
        thr[0], thr[1] = thr[0] * xy_max / n_xy, thr[1] * xy_max / n_xy
    # tracking anti-windup (Rundqwist): the horizontal acceleration the thrust does not give
    a_xy_made = (thr[0] * ONE_G / h, thr[1] * ONE_G / h)
    if a_sp[0] ** 2 + a_sp[1] ** 2 > a_xy_made[0] ** 2 + a_xy_made[1] ** 2:
        arw = 2.0 / g.xy_vel_p
        e[0] -= arw * (a_sp[0] - a_xy_made[0])
        e[1] -= arw * (a_sp[1] - a_xy_made[1])
    integral = [s.integral[i] + e[i] * I_[i] * dt_s for i in range(3)]
    integral[2] = min(max(integral[2], -ONE_G), ONE_G)
    return (
        (thr[0], thr[1], thr[2]),
        a_sp,  # type: ignore[return-value]
        VelocityState((integral[0], integral[1], integral[2]), v_G, a_f),
    )


def _constrain_xy(v0: tuple[float, float], v1: tuple[float, float], vmax: float):
    """ControlMath::constrainXY: v0 + v1 bounded by vmax, v0 (the P part) kept first."""
    s = (v0[0] + v1[0], v0[1] + v1[1])
    if math.hypot(*s) <= vmax:
        return s
    n0 = math.hypot(*v0)
    if n0 >= vmax:
        return (v0[0] * vmax / n0, v0[1] * vmax / n0)
    if math.hypot(*v1) < 1e-9:
        return v0
    # the largest k in [0, 1] with |v0 + k v1| = vmax
    a = v1[0] ** 2 + v1[1] ** 2
    b = 2.0 * (v0[0] * v1[0] + v0[1] * v1[1])
    c = n0 * n0 - vmax * vmax
    k = (-b + math.sqrt(b * b - 4.0 * a * c)) / (2.0 * a)
    return (v0[0] + k * v1[0], v0[1] + k * v1[1])


# --------------------------------------------------------------------------- allocation


def hover_thrust(airframe: Airframe) -> float:
    """MPC_THR_HOVER for the airframe: m g / (nr f_max) (normalised collective thrust)."""
    return airframe.mass_kg * airframe.gravity_m_s2 / (airframe.nr * airframe.actuator.f_max_N)


def pinv_effectiveness(airframe: Airframe) -> np.ndarray:
    """pinv(B) (nr, 4), B = f_max Gamma (18): [F; T_B] -> motor outputs u in [0, 1]."""
    return np.linalg.pinv(airframe.actuator.f_max_N * gamma_matrix(airframe))


def mix_matrix(airframe: Airframe) -> np.ndarray:
    """M (nr, 4): normalised [thrust; tau_x; tau_y; tau_z] -> motor outputs u, as PX4's
    ControlAllocationPseudoInverse: M = pinv(B), B = f_max Gamma (18); the roll and pitch
    columns share one scale sqrt(|m_x|^2 / (n_x / 2)) (max of the two), yaw is scaled by its
    largest entry, thrust by the mean of its entries' magnitudes (a quad X: every motor 1 at
    full thrust, +-1/sqrt(2) per unit roll/pitch torque, +-1 per unit yaw)."""
    M = pinv_effectiveness(airframe)
    scale = np.ones(4)

    def rp_scale(col: np.ndarray) -> float:
        n = int(np.count_nonzero(np.abs(col) > 1e-3))
        return math.sqrt(float(col @ col) / (n / 2.0)) if n else 1.0

    scale[1] = scale[2] = max(rp_scale(M[:, 1]), rp_scale(M[:, 2]))
    scale[3] = float(np.max(M[:, 3])) if np.max(M[:, 3]) > 1e-9 else 1.0
    nz = np.abs(M[:, 0]) > 1e-9
    scale[0] = float(np.mean(np.abs(M[nz, 0]))) if nz.any() else 1.0
    return M / scale


def torque_range_Nm(airframe: Airframe) -> Vec3:
    """The torque [N m] (B) of a unit normalised torque on each axis: diag(B M) of the
    normalised mix (:func:`mix_matrix`), B = f_max Gamma (18)."""
    BM = airframe.actuator.f_max_N * gamma_matrix(airframe) @ mix_matrix(airframe)
    return (float(BM[1, 1]), float(BM[2, 2]), float(BM[3, 3]))
