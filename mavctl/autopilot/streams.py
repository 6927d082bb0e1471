"""The telemetry streams: one small encoder per message, registered in one table.

As PX4's `mavlink/streams` (one class per stream, HEARTBEAT.hpp, ATTITUDE.hpp, ...): each
`Stream` knows its message name and id, its default interval and whether it is scheduled on
the wall clock; its `encode(src, state, kin, controls, link_ok)` builds the messages to send
(usually one; none when there is nothing to report). The commander schedules them
(`STREAMS` order is the send order of streams due at the same step) and answers
SET_MESSAGE_INTERVAL / REQUEST_MESSAGE from the same table (`STREAM_BY_ID`).

Battery (BATTERY_STATUS and SYS_STATUS's voltage, current, remaining): the vehicle's last
BATTERY_STATUS (`src.battery`, checked by mavctl.link.battery) re-sent under our id at
1 Hz: the voltage in cell 0 (the others UINT16_MAX: the spec's "cells unknown"), unknowns as
MAVLink's unknowns (UINT16_MAX, -1), charge_state from the failsafe's level (OK, LOW,
CRITICAL, EMERGENCY; UNDEFINED without a remaining). No report yet: no BATTERY_STATUS, and
SYS_STATUS says unknown (UINT16_MAX mV, -1 cA, -1 %), as before.

Frames on the wire: NED / FRD as MAVLink wants them (mavctl.link.frames); the vehicle state
is in G (North-West-Up) and B (FLU).
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple, Protocol

from mavctl.autopilot.px4_modes import Mode, base_mode
from mavctl.core.state import Setpoint, Vec3, VehicleState
from mavctl.link.battery import BatteryReport
from mavctl.link.dialect import mav_type_for, mavlink
from mavctl.link.frames import (
    euler_ned_from_quat,
    quat_ned_frd_from_gb,
    vec_frd_from_flu,
    vec_ned_from_g,
    yaw_ned_from_heading_g,
)
from mavctl.link.geodesy import Home, global_from_ned, ned_from_global

Message = Any  # a pymavlink MAVLink_message

SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)
_IGNORE_ACC, _IGNORE_YAW_RATE = 0b111000000, 1 << 11
_I32 = (-(2**31), 2**31 - 1)
_U16 = (0, 2**16 - 1)
_U64 = (0, 2**64 - 1)
_F32_MAX = 3.4028234663852886e38


def wire_int(x: float, limits: tuple[int, int] = _I32) -> int:
    """round(x) saturated to an integer field's range (NaN: 0): a runaway or garbage state
    is reported at the field's limit instead of making the message impossible to pack."""
    lo, hi = limits
    if x != x:
        return 0
    return lo if x <= lo else hi if x >= hi else int(round(x))


class StreamSource(Protocol):
    """What the encoders read from the commander."""

    enc: Any  # the pymavlink encoder (system and component id)
    nr: int  # rotor count
    armed: bool
    mode: Mode
    home: Home  # origin of G
    landed_state: int  # MAV_LANDED_STATE
    setpoint: Setpoint | None  # the position command being flown (None: disarmed)
    battery: BatteryReport | None  # the vehicle's last BATTERY_STATUS (None: none yet)

    @property
    def battery_level(self) -> int: ...  # the low-battery failsafe's level, 0 .. 3

    @property
    def critical(self) -> bool: ...  # a failsafe condition holds (HEARTBEAT MAV_STATE)

    @property
    def home_position(self) -> Home: ...  # the RTL home (HOME_POSITION)

    def mission_current(self) -> Message: ...  # MISSION_CURRENT, with the mission state


class Kinematics(NamedTuple):
    """The vehicle state as the wire wants it, computed once per stream message."""

    t_ms: int  # time_boot_ms [ms], wrapped to uint32
    r_ned: Vec3  # position [m], NED about home
    v_ned: Vec3  # velocity [m/s], NED
    q: tuple[float, float, float, float]  # attitude NED -> FRD, (w, x, y, z)
    rpy: Vec3  # roll, pitch, yaw [rad] (NED/FRD Euler)
    w_frd: Vec3  # body rates [rad/s], FRD
    lla: Vec3  # latitude, longitude [deg], altitude AMSL [m]
    heading_cdeg: int  # yaw [cdeg] in [0, 36000)

    @classmethod
    def of(cls, state: VehicleState, home: Home) -> Kinematics:
        t_ms = int(round(state.t_s * 1000)) & 0xFFFFFFFF
        r, v = vec_ned_from_g(state.r_G), vec_ned_from_g(state.v_G)
        q = quat_ned_frd_from_gb(state.q_GB)
        roll, pitch, yaw = euler_ned_from_quat(q)
        w = vec_frd_from_flu(state.Omega_B)
        lla = global_from_ned(home, *r)
        heading_cdeg = int(round(math.degrees(yaw) % 360 * 100)) % 36000
        return cls(t_ms, r, v, q, (roll, pitch, yaw), w, lla, heading_cdeg)


class Stream:
    """One telemetry stream. Subclasses set `name`, `interval_s` and implement `encode`."""

    name: str = ""
    interval_s: float = 1.0  # default interval [s] (vehicle time)
    on_wall_clock = False  # also sent while vehicle time stalls, and without a state
    needs_state = True  # nothing to send without a vehicle state

    @property
    def msg_id(self) -> int:
        return getattr(mavlink, f"MAVLINK_MSG_ID_{self.name}")

    def encode(
        self,
        src: StreamSource,
        state: VehicleState | None,
        kin: Kinematics | None,
        controls: tuple[float, ...],
        link_ok: bool,
    ) -> list[Message]:
        raise NotImplementedError


class Heartbeat(Stream):
    name, interval_s, on_wall_clock, needs_state = "HEARTBEAT", 1.0, True, False

    def encode(self, src, state, kin, controls, link_ok):
        A = mavlink
        status = A.MAV_STATE_ACTIVE if src.armed else A.MAV_STATE_STANDBY
        if src.critical or not link_ok:
            status = A.MAV_STATE_CRITICAL
        return [
            src.enc.heartbeat_encode(
                mav_type_for(src.nr),
                A.MAV_AUTOPILOT_PX4,
                base_mode(src.mode, src.armed),
                src.mode.custom_mode,
                status,
            )
        ]


def battery_fields(b: BatteryReport | None) -> tuple[int, int, int]:
    """(voltage [mV], current [cA], remaining [%]) for the wire, MAVLink's unknowns where
    unknown (UINT16_MAX, -1, -1)."""
    if b is None:
        return _U16[1], -1, -1
    mv = _U16[1] if b.voltage_V != b.voltage_V else wire_int(b.voltage_V * 1000, (0, 65534))
    ca = -1 if b.current_A != b.current_A else wire_int(b.current_A * 100, (0, 32767))
    pct = -1 if b.remaining is None else wire_int(b.remaining * 100, (0, 100))
    return mv, ca, pct


# the failsafe's level -> BATTERY_STATUS charge_state
_CHARGE_STATE = (
    mavlink.MAV_BATTERY_CHARGE_STATE_OK,
    mavlink.MAV_BATTERY_CHARGE_STATE_LOW,
    mavlink.MAV_BATTERY_CHARGE_STATE_CRITICAL,
    mavlink.MAV_BATTERY_CHARGE_STATE_EMERGENCY,
)


class SysStatus(Stream):
    name, interval_s, on_wall_clock, needs_state = "SYS_STATUS", 1.0, True, False

    def encode(self, src, state, kin, controls, link_ok):
        health = SENSORS if link_ok and state is not None else 0
        mv, ca, pct = battery_fields(src.battery)
        return [src.enc.sys_status_encode(SENSORS, SENSORS, health, 0, mv, ca, pct, *(0,) * 6)]


class BatteryStatus(Stream):
    name, interval_s, on_wall_clock, needs_state = "BATTERY_STATUS", 1.0, False, False

    def encode(self, src, state, kin, controls, link_ok):
        b = src.battery
        if b is None:
            return []
        mv, ca, pct = battery_fields(b)
        charge = _CHARGE_STATE[src.battery_level]
        if b.remaining is None:
            charge = mavlink.MAV_BATTERY_CHARGE_STATE_UNDEFINED
        return [
            src.enc.battery_status_encode(
                b.battery_id, b.function, b.type, 32767, [mv] + [_U16[1]] * 9, ca,
                b.consumed_mAh, b.energy_hJ, pct, wire_int(b.time_remaining_s), charge,
                (0, 0, 0, 0), mavlink.MAV_BATTERY_MODE_UNKNOWN, 0,
            )
        ]  # fmt: skip


class ExtendedSysState(Stream):
    name, interval_s = "EXTENDED_SYS_STATE", 1.0

    def encode(self, src, state, kin, controls, link_ok):
        vtol = mavlink.MAV_VTOL_STATE_UNDEFINED
        return [src.enc.extended_sys_state_encode(vtol, src.landed_state)]


class GpsRawInt(Stream):
    name, interval_s = "GPS_RAW_INT", 0.2

    def encode(self, src, state, kin, controls, link_ok):
        v = kin.v_ned
        lat, lon, alt = kin.lla
        speed = math.hypot(v[0], v[1])
        cog = int(round(math.degrees(math.atan2(v[1], v[0])) % 360 * 100)) % 36000
        return [
            src.enc.gps_raw_int_encode(
                wire_int(state.t_s * 1e6, _U64),
                mavlink.GPS_FIX_TYPE_3D_FIX,
                wire_int(lat * 1e7),
                wire_int(lon * 1e7),
                wire_int(alt * 1000),
                80,
                120,
                wire_int(speed * 100, _U16),
                cog if speed > 0.2 else 65535,
                16,
            )
        ]


class GlobalPositionInt(Stream):
    name, interval_s = "GLOBAL_POSITION_INT", 0.1

    def encode(self, src, state, kin, controls, link_ok):
        lat, lon, alt = kin.lla
        rel_alt = -kin.r_ned[2]
        return [
            src.enc.global_position_int_encode(
                kin.t_ms,
                wire_int(lat * 1e7),
                wire_int(lon * 1e7),
                wire_int(alt * 1000),
                wire_int(rel_alt * 1000),
                *(max(-32768, min(32767, int(round(c * 100)))) for c in kin.v_ned),
                kin.heading_cdeg,
            )
        ]


class HomePosition(Stream):
    name, interval_s = "HOME_POSITION", 2.0

    def encode(self, src, state, kin, controls, link_ok):
        home = src.home_position
        hn = ned_from_global(src.home, home.lat_deg, home.lon_deg, home.alt_m)
        return [
            src.enc.home_position_encode(
                wire_int(home.lat_deg * 1e7),
                wire_int(home.lon_deg * 1e7),
                wire_int(home.alt_m * 1000),
                hn[0],
                hn[1],
                hn[2],
                (1.0, 0.0, 0.0, 0.0),
                0.0,
                0.0,
                0.0,
                wire_int(state.t_s * 1e6, _U64),
            )
        ]


class Attitude(Stream):
    name, interval_s = "ATTITUDE", 0.05

    def encode(self, src, state, kin, controls, link_ok):
        return [src.enc.attitude_encode(kin.t_ms, *kin.rpy, *kin.w_frd)]


class AttitudeQuaternion(Stream):
    name, interval_s = "ATTITUDE_QUATERNION", 0.05

    def encode(self, src, state, kin, controls, link_ok):
        no_offset = (1.0, 0.0, 0.0, 0.0)
        return [src.enc.attitude_quaternion_encode(kin.t_ms, *kin.q, *kin.w_frd, no_offset)]


class LocalPositionNed(Stream):
    name, interval_s = "LOCAL_POSITION_NED", 0.05

    def encode(self, src, state, kin, controls, link_ok):
        return [src.enc.local_position_ned_encode(kin.t_ms, *kin.r_ned, *kin.v_ned)]


class VfrHud(Stream):
    name, interval_s = "VFR_HUD", 0.25

    def encode(self, src, state, kin, controls, link_ok):
        v = kin.v_ned
        ground = min(math.hypot(v[0], v[1]), _F32_MAX)  # a float32 field
        thr = int(round(100 * sum(controls) / max(1, len(controls))))
        alt = kin.lla[2]
        return [src.enc.vfr_hud_encode(ground, ground, kin.heading_cdeg // 100, thr, alt, -v[2])]


class ActuatorOutputStatus(Stream):
    name, interval_s = "ACTUATOR_OUTPUT_STATUS", 0.05

    def encode(self, src, state, kin, controls, link_ok):
        outs = list(controls) + [0.0] * (32 - len(controls))
        return [
            src.enc.actuator_output_status_encode(
                wire_int(state.t_s * 1e6, _U64), (1 << src.nr) - 1, outs
            )
        ]


class MissionCurrent(Stream):
    name, interval_s = "MISSION_CURRENT", 1.0

    def encode(self, src, state, kin, controls, link_ok):
        return [src.mission_current()]


class PositionTargetLocalNed(Stream):
    name, interval_s = "POSITION_TARGET_LOCAL_NED", 0.05

    def encode(self, src, state, kin, controls, link_ok):
        sp = src.setpoint
        if sp is None:  # disarmed: no target (as PX4)
            return []
        return [
            src.enc.position_target_local_ned_encode(
                kin.t_ms,
                mavlink.MAV_FRAME_LOCAL_NED,
                _IGNORE_YAW_RATE,  # with abar (jerk-limited references feed it forward)
                *vec_ned_from_g(sp.r_G),
                *vec_ned_from_g(sp.v_G),
                *vec_ned_from_g(sp.a_G),
                yaw_ned_from_heading_g(sp.psi_rad),
                0.0,
            )
        ]


# the table, in send order (the order of PX4-compatible defaults mavctl has always had)
STREAMS: dict[str, Stream] = {
    s.name: s
    for s in (
        Heartbeat(),
        SysStatus(),
        ExtendedSysState(),
        GpsRawInt(),
        GlobalPositionInt(),
        HomePosition(),
        Attitude(),
        AttitudeQuaternion(),
        LocalPositionNed(),
        VfrHud(),
        ActuatorOutputStatus(),
        MissionCurrent(),
        PositionTargetLocalNed(),
        BatteryStatus(),
    )
}
STREAM_BY_ID: dict[int, Stream] = {s.msg_id: s for s in STREAMS.values()}
# default stream intervals [s] (vehicle time), changeable with SET_MESSAGE_INTERVAL
DEFAULT_INTERVALS: dict[str, float] = {name: s.interval_s for name, s in STREAMS.items()}
# the state streams whose rate follows the service's state rate (set_state_rate)
STATE_STREAMS = ("ATTITUDE", "ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ACTUATOR_OUTPUT_STATUS")


def encode_stream(
    src: StreamSource,
    stream: Stream,
    state: VehicleState | None,
    controls: tuple[float, ...],
    link_ok: bool = True,
) -> list[Message]:
    """The messages of one stream now (none if it needs a state and there is none)."""
    if stream.needs_state:
        if state is None:
            return []
        return stream.encode(src, state, Kinematics.of(state, src.home), controls, link_ok)
    return stream.encode(src, state, None, controls, link_ok)
