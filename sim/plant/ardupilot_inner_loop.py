"""ArduCopter's attitude and rate loops, as the simulated ArduCopter flies them.

Pure maths (no MAVLink, no clock), the same shape as :mod:`sim.plant.px4_inner_loop`: an
:class:`~sim.plant.px4_inner_loop.AttitudeSetpoint` (q_GB, Omega_B feed-forward, throttle in
[0, 1]) and the true state in, motor outputs u_i in [0, 1] out; thrust of rotor i = u_i f_max.
Shared with PX4's loop: the attitude error (thrust vector first, then heading:
:func:`~sim.plant.px4_inner_loop.attitude_error` with the heading at full weight) and the
effectiveness pseudo-inverse. ArduCopter's own: the square-root angle controller, AC_PID on
the rate error, AP_MotorsMatrix's factor normalisation, the angle boost, and the climb-rate
controller behind SET_ATTITUDE_TARGET's default thrust reading.

Symbols
    eq          attitude error (B) [rad], thrust vector + heading
    w_sp, w     body-rate target / measured [rad/s] (B)
    tau         rate-PID output per axis, normalised (AP_Motors roll/pitch/yaw in [-1, 1])
    M           mix: pinv(B) with roll/pitch/yaw columns scaled to a largest factor of 0.5
                (AP_MotorsMatrix::normalise_rpy_factors), thrust column to 1 per motor
    T           throttle = normalised collective thrust in [0, 1]

ArduPilot sources (ArduPilot master): libraries/AC_AttitudeControl/AC_AttitudeControl.cpp
(attitude_controller_run_quat, input_shaping_angle / sqrt_controller, ATC_ANG_*_P default
AC_ATTITUDE_CONTROL_ANGLE_P 4.5, ATC_ACCEL_R/P_MAX 110000 cdeg/s^2, ATC_ACCEL_Y_MAX 27000),
AC_AttitudeControl_Multi.h (AC_ATC_MULTI_RATE_RP_P/I/D 0.135/0.135/0.0036, IMAX 0.5, filters
20 Hz; YAW 0.18/0.018/0, IMAX 0.5, FLTE 2.5 Hz), AC_AttitudeControl_Multi.cpp
(get_throttle_boosted: throttle / cos(target tilt), ATC_ANGLE_BOOST default 1),
libraries/AC_PID/AC_PID.cpp, libraries/AP_Motors/AP_MotorsMatrix.cpp; the main loop (and the
rate loop in it) at 400 Hz (SCHED_LOOP_RATE default 400).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from mavctl.core.config import Airframe
from mavctl.core.state import VehicleState
from sim.plant.px4_inner_loop import (
    AttitudeSetpoint,
    Quat,
    Vec3,
    _z_axis,
    attitude_error,
    pinv_effectiveness,
)

__all__ = [
    "ARDUCOPTER_PERIOD_S",
    "ArduCopterGains",
    "ArduCopterInnerLoop",
    "ClimbRateGains",
    "arducopter_mix_matrix",
    "climb_rate_of_thrust",
    "climb_rate_throttle",
    "sqrt_controller",
]

ARDUCOPTER_PERIOD_S = 0.0025  # 400 Hz: SCHED_LOOP_RATE, attitude and rate loops each cycle


@dataclass(frozen=True)
class ArduCopterGains:
    """ArduCopter's attitude and rate gains (parameter names in the comments, ArduPilot
    defaults). Accelerations in [rad/s^2] (ArduPilot stores cdeg/s^2)."""

    att_p: Vec3 = (4.5, 4.5, 4.5)  # ATC_ANG_RLL_P, ATC_ANG_PIT_P, ATC_ANG_YAW_P
    accel_max: Vec3 = (math.radians(1100.0), math.radians(1100.0), math.radians(270.0))
    # ATC_ACCEL_R_MAX, ATC_ACCEL_P_MAX, ATC_ACCEL_Y_MAX [cdeg/s^2 in ArduPilot]
    rate_p: Vec3 = (0.135, 0.135, 0.18)  # ATC_RAT_RLL_P, ATC_RAT_PIT_P, ATC_RAT_YAW_P
    rate_i: Vec3 = (0.135, 0.135, 0.018)  # ATC_RAT_RLL_I, ATC_RAT_PIT_I, ATC_RAT_YAW_I
    rate_d: Vec3 = (0.0036, 0.0036, 0.0)  # ATC_RAT_RLL_D, ATC_RAT_PIT_D, ATC_RAT_YAW_D
    rate_imax: Vec3 = (0.5, 0.5, 0.5)  # ATC_RAT_RLL_IMAX, ATC_RAT_PIT_IMAX, ATC_RAT_YAW_IMAX
    rate_flte: Vec3 = (0.0, 0.0, 2.5)  # ATC_RAT_*_FLTE [Hz] (0: no error filter)
    rate_fltd: Vec3 = (20.0, 20.0, 0.0)  # ATC_RAT_*_FLTD [Hz] (0: no D filter)
    angle_boost: bool = True  # ATC_ANGLE_BOOST

    @property
    def yaw_weight(self) -> float:
        """ArduCopter corrects the heading at full weight (no MC_YAW_WEIGHT)."""
        return 1.0

    def params(self) -> dict[str, float]:
        """The gains by ArduPilot parameter name (PARAM_VALUE), accelerations in cdeg/s^2."""
        out: dict[str, float] = {"ATC_ANGLE_BOOST": float(self.angle_boost)}
        for i, axis in enumerate(("RLL", "PIT", "YAW")):
            out[f"ATC_ANG_{axis}_P"] = self.att_p[i]
            out[f"ATC_RAT_{axis}_P"] = self.rate_p[i]
            out[f"ATC_RAT_{axis}_I"] = self.rate_i[i]
            out[f"ATC_RAT_{axis}_D"] = self.rate_d[i]
            out[f"ATC_RAT_{axis}_IMAX"] = self.rate_imax[i]
            out[f"ATC_RAT_{axis}_FLTE"] = self.rate_flte[i]
            out[f"ATC_RAT_{axis}_FLTD"] = self.rate_fltd[i]
        for i, axis in enumerate(("R", "P", "Y")):
            out[f"ATC_ACCEL_{axis}_MAX"] = math.degrees(self.accel_max[i]) * 100.0
        return out


def sqrt_controller(error: float, p: float, accel_max: float) -> float:
    """ArduPilot's sqrt_controller (AP_Math/control.cpp) without the dt limit: p e near 0,
    sqrt(2 a (|e| - a / (2 p^2))) beyond the linear region |e| > a / p^2 (so that the
    deceleration never asks more than accel_max) [rad/s from rad]."""
    if accel_max <= 0.0:
        return p * error
    linear = accel_max / (p * p)
    if abs(error) <= linear:
        return p * error
    return math.copysign(math.sqrt(2.0 * accel_max * (abs(error) - linear / 2.0)), error)


def arducopter_mix_matrix(airframe: Airframe) -> np.ndarray:
    """M (nr, 4): [throttle; roll; pitch; yaw] -> motor outputs, as AP_MotorsMatrix: the
    factors of pinv(B), roll/pitch/yaw each scaled to a largest magnitude of 0.5
    (normalise_rpy_factors), throttle 1 per motor (a quad X: +-0.5 per unit roll, pitch,
    yaw)."""
    M = pinv_effectiveness(airframe)
    scale = np.ones(4)
    nz = np.abs(M[:, 0]) > 1e-9
    scale[0] = float(np.mean(np.abs(M[nz, 0]))) if nz.any() else 1.0
    for j in (1, 2, 3):
        big = float(np.max(np.abs(M[:, j])))
        scale[j] = big / 0.5 if big > 1e-9 else 1.0
    return M / scale


def _lowpass(prev: float, x: float, cutoff_hz: float, dt_s: float) -> float:
    if cutoff_hz <= 0.0:
        return x
    alpha = dt_s / (dt_s + 1.0 / (2.0 * math.pi * cutoff_hz))
    return prev + alpha * (x - prev)


class ArduCopterInnerLoop:
    """ArduCopter's attitude controller and rate PIDs, every :meth:`update` (400 Hz).

    Simplifications: no input shaping (ATC_INPUT_TC; the setpoint is taken as the target
    at once, its body rates as the feed-forward), no rate limits (ATC_RATE_*_MAX default 0 =
    none), no target filter (FLTT) or slew limit; the true state is the estimate; the motor
    outputs are clipped, not prioritised (AP_MotorsMatrix output_armed_stabilizing trades
    throttle for attitude); motor thrust linear in the output (MOT_THST_EXPO = 0, no
    MOT_SPIN_MIN / MAX: ArduPilot linearises the thrust curve, the sim's motors are linear)."""

    def __init__(self, airframe: Airframe, gains: ArduCopterGains | None = None) -> None:
        self.airframe = airframe
        self.gains = gains if gains is not None else ArduCopterGains()
        self.M = arducopter_mix_matrix(airframe)
        self.nr = airframe.nr
        self.reset()

    def reset(self) -> None:
        """Integrators and filters back to 0 (AC_PID::reset_I, reset_filter)."""
        self._w_sp: Vec3 = (0.0, 0.0, 0.0)
        self._integral = [0.0, 0.0, 0.0]
        self._err_f = [0.0, 0.0, 0.0]
        self._derr_f = [0.0, 0.0, 0.0]
        self._err_prev: list[float] | None = None
        self.tau: Vec3 = (0.0, 0.0, 0.0)
        self.throttle = 0.0
        self.u: tuple[float, ...] = (0.0,) * self.nr

    @property
    def rate_setpoint(self) -> Vec3:
        """The body-rate target of the rate loop [rad/s] (B, FLU)."""
        return self._w_sp

    def update(
        self, sp: AttitudeSetpoint, x: VehicleState, landed: bool, dt_s: float = ARDUCOPTER_PERIOD_S
    ) -> tuple[float, ...]:
        """One 400 Hz cycle: the attitude and rate loops, the angle boost, the mix."""
        g = self.gains
        eq = attitude_error(x.q_GB, sp.q_GB, g.yaw_weight)
        self._w_sp = tuple(  # type: ignore[assignment]
            sqrt_controller(eq[i], g.att_p[i], g.accel_max[i]) + sp.Omega_B[i] for i in range(3)
        )
        err = [self._w_sp[i] - x.Omega_B[i] for i in range(3)]
        tau = []
        for i in range(3):  # AC_PID::update_all: P, I, D on the (filtered) error
            self._err_f[i] = _lowpass(self._err_f[i], err[i], g.rate_flte[i], dt_s)
            if self._err_prev is not None:
                d = (self._err_f[i] - self._err_prev[i]) / dt_s
                self._derr_f[i] = _lowpass(self._derr_f[i], d, g.rate_fltd[i], dt_s)
            if not landed:  # ArduCopter relaxes the I terms on the ground
                ii = self._integral[i] + g.rate_i[i] * self._err_f[i] * dt_s
                self._integral[i] = min(max(ii, -g.rate_imax[i]), g.rate_imax[i])
            tau.append(
                g.rate_p[i] * self._err_f[i] + self._integral[i] + g.rate_d[i] * self._derr_f[i]
            )
        self._err_prev = list(self._err_f)
        self.tau = tuple(min(max(t, -1.0), 1.0) for t in tau)  # type: ignore[assignment]
        self.throttle = boosted_throttle(sp.thrust, sp.q_GB, x.q_GB, g.angle_boost)
        u = self.M @ np.array((self.throttle, *self.tau))
        self.u = tuple(float(min(max(ui, 0.0), 1.0)) for ui in u)
        return self.u


def boosted_throttle(throttle: float, qd: Quat, q: Quat, angle_boost: bool) -> float:
    """AC_AttitudeControl_Multi::get_throttle_boosted: throttle clamp(10 cos tilt, 0, 1) /
    clamp(cos target tilt, 0.1, 1) with ATC_ANGLE_BOOST (tilt: the body z axis from the
    vertical), clipped to [0, 1]."""
    T = min(max(throttle, 0.0), 1.0)
    if not angle_boost:
        return T
    inverted = min(max(10.0 * _z_axis(q)[2], 0.0), 1.0)
    return min(T * inverted / min(max(_z_axis(qd)[2], 0.1), 1.0), 1.0)


# --------------------------------------------------------------------------- climb rate


@dataclass(frozen=True)
class ClimbRateGains:
    """SET_ATTITUDE_TARGET's default thrust reading: WPNAV_SPEED_UP, WPNAV_SPEED_DN [m/s]
    (ArduPilot defaults 250 and 150 cm/s); the vertical controller's PSC_POSZ_P [1/s] and
    PSC_VELZ_P [1/s] (defaults 1.0 and 5.0)."""

    speed_up_m_s: float = 2.5  # WPNAV_SPEED_UP
    speed_dn_m_s: float = 1.5  # WPNAV_SPEED_DN
    pos_z_p: float = 1.0  # PSC_POSZ_P
    vel_z_p: float = 5.0  # PSC_VELZ_P


def climb_rate_of_thrust(thrust: float, gains: ClimbRateGains) -> float:
    """ArduCopter GCS_MAVLINK_Copter::handle_message_set_attitude_target, GUID_OPTIONS bit 3
    clear: thrust in [0, 1] -> climb rate [m/s] (up): 0.5 holds, 1 climbs at WPNAV_SPEED_UP,
    0 descends at WPNAV_SPEED_DN."""
    t = min(max(thrust, 0.0), 1.0)
    if t > 0.5:
        return (t - 0.5) * 2.0 * gains.speed_up_m_s
    return (t - 0.5) * 2.0 * gains.speed_dn_m_s


def climb_rate_throttle(
    climb_m_s: float,
    z_target_m: float,
    z_m: float,
    vz_m_s: float,
    hover_throttle: float,
    g_m_s2: float,
    gains: ClimbRateGains,
) -> float:
    """The throttle (before the angle boost) flying climb_m_s [m/s] about the integrated
    target altitude z_target_m [m] (up): a simplification of AC_PosControl's z cascade
    (set_pos_target_z_from_climb_rate, update_z_controller): v = climb + PSC_POSZ_P (z_t - z),
    a = PSC_VELZ_P (v - v_z), throttle = MOT_THST_HOVER (1 + a / g) (no acceleration PID,
    no integrators, no jerk limits)."""
    v = climb_m_s + gains.pos_z_p * (z_target_m - z_m)
    a = gains.vel_z_p * (v - vz_m_s)
    return min(max(hover_throttle * (1.0 + a / g_m_s2), 0.0), 1.0)
