"""Offboard control: SET_POSITION_TARGET_LOCAL_NED / _GLOBAL_INT -> a position setpoint.

`decode_target(msg, state, home, prev, now_wall)` turns one setpoint message into an
`OffboardTarget` (or the STATUSTEXT text why it is refused); `OffboardTarget.setpoint(t_s)`
is the position command it asks for at vehicle time t_s (positions hold, velocities
integrate, accelerations are fed forward, a yaw rate turns the heading).

Frames: MAV_FRAME_LOCAL_NED (about home), MAV_FRAME_BODY_NED (offsets in the frame turned
by the vehicle's heading, as PX4), MAV_FRAME_GLOBAL_INT and _RELATIVE_ALT_INT; the target
is kept in G (North-West-Up about home) with the heading psi about z_G [rad].
type_mask: position all or nothing; velocities per axis (an axis with a velocity and no
position moves); accelerations per axis, fed forward as abar (ignored when FORCE_SET);
yaw, or else a yaw rate.

Smoothing (`JumpSmoother`, when the navigator's segments are jerk-limited, MPC_AUTO_MODE 1)
    A position-only target (no velocity and no acceleration field) is a jump: the reference
    goes there on a jerk-limited profile (mavctl.autopilot.jerk_limited.PointProfile, per
    axis: MPC_XY_CRUISE horizontally, MPC_Z_V_AUTO_UP/DN, MPC_ACC_HOR, MPC_ACC_UP/DOWN_MAX,
    MPC_JERK_AUTO) from the reference's current position, velocity and acceleration,
    re-planned whenever the target position changes (a stream of the same target follows
    one profile); after entering OFFBOARD or arming it starts from the vehicle's position
    and velocity. A target with a velocity or an acceleration field is a trajectory the
    client has already shaped: it is tracked as sent.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

from mavctl.autopilot.jerk_limited import JerkLimits, NoProfile, PointProfile
from mavctl.core.so3 import heading_of
from mavctl.core.state import Setpoint, Vec3, VehicleState
from mavctl.link.dialect import mavlink
from mavctl.link.frames import heading_g_from_yaw_ned, vec_g_from_ned
from mavctl.link.geodesy import Home, ned_from_global

_IGNORE_YAW, _IGNORE_YAW_RATE = 1 << 10, 1 << 11
_FORCE_SET = 1 << 9
_ZERO3: Vec3 = (0.0, 0.0, 0.0)


class OffboardTarget(NamedTuple):
    t_s: float  # vehicle time of arrival
    wall_s: float
    r0_G: Vec3
    v_G: Vec3
    moving: tuple[bool, bool, bool]
    psi: float | None
    yaw_rate: float | None  # about z_G [rad/s]
    a_G: Vec3 = _ZERO3  # fed forward [m/s^2]
    position_only: bool = False  # no velocity and no acceleration field: a jump

    def setpoint(self, t_s: float) -> Setpoint:
        """The commanded position at vehicle time t_s [s]."""
        dt = max(0.0, t_s - self.t_s)
        r = tuple(
            r0 + v * dt if m else r0
            for r0, v, m in zip(self.r0_G, self.v_G, self.moving, strict=True)
        )
        psi = self.psi + (self.yaw_rate * dt if self.yaw_rate is not None else 0.0)
        return Setpoint(r_G=r, v_G=self.v_G, psi_rad=psi, a_G=self.a_G)


class JumpSmoother:
    """The reference of an offboard stream: position-only targets through a jerk-limited
    profile, the others as sent (module doc). Pure: the state and time come in."""

    def __init__(self) -> None:
        self.profile: PointProfile | None = None
        self.last: Setpoint | None = None  # the last reference given
        self.failures = 0  # jumps ruckig could not plan (~1e11 m: flown as sent)

    def reset(self) -> None:
        """Start again from the vehicle (on entering OFFBOARD, on arming)."""
        self.profile, self.last = None, None

    def follow(
        self, target: OffboardTarget, state: VehicleState, limits: JerkLimits | None
    ) -> Setpoint:
        """The reference at state.t_s; limits None: no smoothing (MPC_AUTO_MODE 0)."""
        t = state.t_s
        sp = target.setpoint(t)
        if limits is None or not target.position_only:
            self.profile, self.last = None, sp
            return sp
        if self.profile is None or self.profile.end != sp.r_G:
            if self.last is not None:
                r0, v0, a0 = self.last.r_G, self.last.v_G, self.last.a_G
            else:
                r0, v0, a0 = state.r_G, state.v_G, _ZERO3
            try:
                self.profile = PointProfile(t, r0, v0, a0, sp.r_G, limits)
            except NoProfile:
                self.failures += 1
                self.profile, self.last = None, sp
                return sp
        r, v, a = self.profile.sample(t)
        self.last = Setpoint(r_G=r, v_G=v, psi_rad=sp.psi_rad, a_G=a)
        return self.last


def _position_velocity(msg: Any, state: VehicleState | None, home: Home):
    """(pos_G, vel_G, acc_G) of the message in its frame, or the refusal text."""
    A = mavlink
    frame = msg.coordinate_frame
    acc = vec_g_from_ned((msg.afx, msg.afy, msg.afz))
    if msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
        if frame not in (A.MAV_FRAME_GLOBAL_INT, A.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
            return f"Setpoint frame {frame} unsupported"
        alt = msg.alt + (home.alt_m if frame == A.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT else 0.0)
        pos = vec_g_from_ned(ned_from_global(home, msg.lat_int * 1e-7, msg.lon_int * 1e-7, alt))
        return pos, vec_g_from_ned((msg.vx, msg.vy, msg.vz)), acc
    if frame == A.MAV_FRAME_LOCAL_NED:
        pos = vec_g_from_ned((msg.x, msg.y, msg.z))
        return pos, vec_g_from_ned((msg.vx, msg.vy, msg.vz)), acc
    if frame == A.MAV_FRAME_BODY_NED and state is not None:
        # offsets/velocities in a frame rotated by the vehicle's heading (PX4 BODY_NED)
        psi = heading_of(state.q_GB)
        c, s = math.cos(psi), math.sin(psi)

        def rot(v):
            g = vec_g_from_ned(v)
            return (c * g[0] - s * g[1], s * g[0] + c * g[1], g[2])

        off = rot((msg.x, msg.y, msg.z))
        pos = tuple(r + o for r, o in zip(state.r_G, off, strict=True))
        return pos, rot((msg.vx, msg.vy, msg.vz)), rot((msg.afx, msg.afy, msg.afz))
    return f"Setpoint frame {frame} unsupported"


def decode_target(
    msg: Any,
    state: VehicleState | None,
    home: Home,
    prev: OffboardTarget | None,
    now_wall: float,
) -> OffboardTarget | str:
    """The new offboard target of a SET_POSITION_TARGET_* message, or why it is refused.

    Axes the message leaves out keep the previous target's value at the current vehicle
    time (or the vehicle's own position and heading when there is no previous target).
    """
    mask = msg.type_mask
    use_pos = [not mask & (1 << i) for i in range(3)]
    use_vel = [not mask & (1 << (3 + i)) for i in range(3)]
    use_acc = [not mask & (1 << (6 + i)) and not mask & _FORCE_SET for i in range(3)]
    use_yaw, use_rate = not mask & _IGNORE_YAW, not mask & _IGNORE_YAW_RATE
    decoded = _position_velocity(msg, state, home)
    if isinstance(decoded, str):
        return decoded
    pos, vel, acc = decoded
    if not any(use_pos) and not any(use_vel):
        return "Setpoint needs position or velocity"
    if any(use_pos) and not all(use_pos):
        return "Setpoint: partial position unsupported"
    used = [v for v, u in zip(pos, use_pos, strict=True) if u]
    used += [v for v, u in zip(vel, use_vel, strict=True) if u]
    used += [x for x, u in zip(acc, use_acc, strict=True) if u]
    used += [msg.yaw] if use_yaw else []
    used += [msg.yaw_rate] if use_rate else []
    if not all(math.isfinite(x) for x in used):
        return "Setpoint rejected: NaN or inf"
    t = state.t_s if state is not None else 0.0
    last = prev.setpoint(t) if prev is not None else None
    current = last.r_G if last is not None else (state.r_G if state is not None else pos)
    r0 = tuple(pv if u else c for pv, u, c in zip(pos, use_pos, current, strict=True))
    v = tuple(vv if u else 0.0 for vv, u in zip(vel, use_vel, strict=True))
    moving = tuple(uv and not up for up, uv in zip(use_pos, use_vel, strict=True))
    psi = (
        heading_g_from_yaw_ned(msg.yaw)
        if use_yaw
        else (last.psi_rad if last is not None else (heading_of(state.q_GB) if state else 0.0))
    )
    rate = -msg.yaw_rate if use_rate and not use_yaw else None
    a = tuple(x if u else 0.0 for x, u in zip(acc, use_acc, strict=True))
    position_only = all(use_pos) and not any(use_vel) and not any(use_acc)
    return OffboardTarget(t, now_wall, r0, v, moving, psi, rate, a, position_only)
