"""The simulated vehicle's telemetry streams: one small encoder per stream, in one table.

As PX4's ``mavlink/streams`` (one class per stream, registered in one list): every stream is
a :class:`Stream` row of :data:`STREAMS` with its name, default interval, the message ids
that address it (SET_MESSAGE_INTERVAL, GET_MESSAGE_INTERVAL, REQUEST_MESSAGE) and an encoder,
a function of the vehicle's read-only view (:class:`StreamSource`) returning the message(s).
The table's order is the publication order: the state first (the controller waits for it),
then the rest.

Streams (scheduled on sim time; SET_MESSAGE_INTERVAL changes any of them)
    HEARTBEAT               1 Hz   MAV_TYPE from the rotor count, MAV_AUTOPILOT_GENERIC,
                                   base_mode HIL_ENABLED (+ SAFETY_ARMED while an armed
                                   command is applied), system_status STANDBY / ACTIVE /
                                   CRITICAL (rotors cut by the watchdog). In lockstep it also
                                   goes out whenever 1 s of *wall* time passed without one.
    SYS_STATUS              1 Hz   gyro, accel, mag, absolute pressure, GPS (position) and
                                   motor outputs present + enabled + healthy (motor outputs
                                   unhealthy while cut); errors_comm = the vehicle's error
                                   counters (malformed datagrams, handler, pack, send errors).
    ATTITUDE                50 Hz  MAVLink roll, pitch, yaw
    (mavctl.link.frames.euler_ned_from_quat).
    ATTITUDE_QUATERNION +   lockstep: every step; real time: --state-rate (250 Hz). The
    LOCAL_POSITION_NED      state sample, sent by vehicle_link.send_state (one time_boot_ms;
                            message id 31 or 32 sets the sample's interval). With
                            --position-rate (a serial link: 100 Hz, vehicle_link.SERIAL)
                            the position only at that rate on sim time, sent first.
    HIGHRES_IMU             250 Hz specific force R^T (vdot + g e3) in FRD [m/s^2] (at rest
                                   on the ground: (0, 0, -g)), gyro = body rates FRD, a
                                   constant local magnetic field, ISA pressure and altitude.
                                   A serial link: 50 Hz (SERIAL_INTERVALS_US).
    ACTUATOR_OUTPUT_STATUS  50 Hz  the rotors' actual normalised outputs u_i / u_max (after the
                                   motor lag and any injected failure: what ESC telemetry
                                   reports), `active` = bitmask of the nr rotors.
    BATTERY_STATUS          1 Hz   the pack (sim.plant.battery): cell voltages (the S cells
                                   equal, V / S each; the others UINT16_MAX), current [cA],
                                   consumed charge [mAh] and energy [hJ], remaining = the
                                   state of charge [%], time remaining at this current [s].
                                   The emulated rig: a bench supply (below). SYS_STATUS
                                   carries the same voltage, current and remaining.
    EXTENDED_SYS_STATE      off    on request (REQUEST_MESSAGE 245): landed_state ON_GROUND while
                                   the plant rests on the ground (`landed`), else IN_AIR; a
                                   restarted controller asks for it before it commands.
    HIL_STATE_QUATERNION    off    ground truth on request: lat/lon/alt about --home
                                   (vehicle_link.global_from_ned), velocity NED [cm/s],
                                   acceleration = the HIGHRES_IMU specific force [mG].

The rig's bench supply (Quanser's amplifier runs from the mains): MAVLink has no battery
type for it, so it is reported as the spec's "unknown" everywhere it can be: function
MAV_BATTERY_FUNCTION_ALL (it powers everything), type MAV_BATTERY_TYPE_UNKNOWN (no
chemistry), battery_remaining -1 ("autopilot does not estimate the remaining battery"),
current_battery -1 (not measured), current_consumed and energy_consumed -1 (not provided),
time_remaining 0 (not provided), charge_state UNDEFINED, mode UNKNOWN, a constant voltage:
the amplifier's rail (RigParams.voltage_max_V, default actuator.u_max = 24 V) in cell 0,
the other cells UINT16_MAX (the spec's "cells unknown"). No BATTERY sensor bit in SYS_STATUS.
An airframe without ``[battery]`` and no rig: no BATTERY_STATUS, SYS_STATUS voltage unknown.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple, Protocol

from mavctl.core.so3 import attitude_matrix, matvec
from mavctl.core.state import VehicleState
from mavctl.link.dialect import mavlink
from mavctl.link.frames import (
    euler_ned_from_quat,
    quat_ned_frd_from_gb,
    vec_frd_from_flu,
    vec_g_from_ned,
    vec_ned_from_g,
)
from mavctl.link.geodesy import Home, global_from_ned
from mavctl.link.vehicle_link import send_state
from sim.plant.battery import Battery
from sim.plant.multirotor import Multirotor
from sim.plant.quanser_rig import QuanserRig

__all__ = [
    "STREAMS",
    "STREAM_OF_MESSAGE_ID",
    "Stream",
    "StreamSource",
    "isa_pressure_hpa",
    "specific_force_frd",
]

Message = Any  # a pymavlink MAVLink_message

G0_M_S2 = 9.80665  # standard gravity, the unit of mG in HIL_STATE_QUATERNION
# Local magnetic field [gauss] in NED (about 23 uT, inclination -37 deg, declination -21 deg:
# the order of the field at the default home). A plausible constant, not a model.
MAG_NED_GAUSS = (0.17, -0.066, -0.14)

SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)
# the emulated rig: no IMU, no magnetometer, no barometer; the (simulated) position and
# the motor outputs
RIG_SENSORS = mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
# HIGHRES_IMU fields_updated: acc, gyro, mag (bits 0-8), abs pressure, pressure alt, temperature
_IMU_FIELDS = 0x1FF | 0x200 | 0x800 | 0x1000
_INT16 = (-32768, 32767)
_INT32 = (-(2**31), 2**31 - 1)


class StreamSource(Protocol):
    """What an encoder reads of the vehicle (:class:`sim.service.vehicle.SimVehicle`)."""

    enc: mavlink.MAVLink  # encodes (never packs) this vehicle's messages
    plant: Multirotor | QuanserRig
    home: Home
    nr: int
    mav_type: int
    position_rate_hz: float | None  # LOCAL_POSITION_NED's rate (None: with every state)
    sensors: int  # SYS_STATUS sensor bits present (and enabled)
    battery: Battery | None  # the pack (None: none modelled; the rig: a bench supply)

    @property
    def t_us(self) -> int: ...
    @property
    def t_s(self) -> float: ...
    @property
    def armed(self) -> bool: ...
    @property
    def rotors_cut(self) -> bool: ...
    @property
    def rotor_outputs(self) -> tuple[float, ...]: ...
    @property
    def error_count(self) -> int: ...
    def measured_state(self) -> VehicleState: ...
    def position_due(self) -> bool: ...
    def specific_force_frd(self) -> tuple[float, float, float]: ...


Encoder = Callable[[StreamSource], list[Message]]


@dataclass(frozen=True)
class Stream:
    """One telemetry stream: name, default interval [us] (-1 off), the message ids that
    address it, its encoder, and whether it carries the state (the lockstep re-send and the
    controller's wait are about those)."""

    name: str
    default_interval_us: int
    message_ids: tuple[int, ...]
    encode: Encoder
    carries_state: bool = False


class Schedule:
    """A stream's schedule on sim time in integer microseconds (drift-free)."""

    __slots__ = ("interval_us", "next_us")

    def __init__(self, interval_us: int) -> None:
        self.interval_us = interval_us  # -1: off
        self.next_us = 0

    def due(self, t_us: int) -> bool:
        """True (and the schedule moved on) if the stream is due at t_us."""
        if self.interval_us <= 0 or t_us < self.next_us:
            return False
        self.next_us += self.interval_us
        if self.next_us <= t_us:  # fell behind by more than one interval: no burst
            self.next_us = t_us + self.interval_us
        return True


class _Outbox:
    """Collects messages instead of sending them: ``x_send(...)`` appends ``x_encode(...)``.

    Lets :func:`mavctl.link.vehicle_link.send_state` build the state pair without a socket.
    """

    def __init__(self, encoder: mavlink.MAVLink) -> None:
        self._enc = encoder
        self.msgs: list[Message] = []

    def __getattr__(self, name: str) -> Callable[..., None]:
        if not name.endswith("_send"):
            raise AttributeError(name)
        encode = getattr(self._enc, name[: -len("_send")] + "_encode")

        def send(*args: Any, **kwargs: Any) -> None:
            self.msgs.append(encode(*args, **kwargs))

        return send


def _clamp_int(x: float, lo: int, hi: int) -> int:
    if not math.isfinite(x):
        return 0
    return max(lo, min(hi, int(round(x))))


def isa_pressure_hpa(alt_m: float) -> float:
    """International Standard Atmosphere static pressure [hPa] at altitude alt_m [m AMSL]."""
    return 1013.25 * (1.0 - 2.25577e-5 * alt_m) ** 5.25588


def specific_force_frd(plant: Multirotor | QuanserRig, g: float) -> tuple[float, float, float]:
    """Accelerometer reading [m/s^2] in FRD: R(q_GB)^T (vdot_G + g e3), vdot_G = 0 at rest on
    the ground; g [m/s^2] the airframe's gravity."""
    x = plant.state()
    if plant.landed:
        a = (0.0, 0.0, g)
    else:
        vdot = plant.accelerations()[0]
        a = (vdot[0], vdot[1], vdot[2] + g)
    return vec_frd_from_flu(matvec(attitude_matrix(x.q_GB), a))


# --------------------------------------------------------------------------- the encoders


def encode_state(v: StreamSource) -> list[Message]:
    """ATTITUDE_QUATERNION + LOCAL_POSITION_NED of the measured state (vehicle_link); with a
    position rate, the position only when due, and first."""
    box = _Outbox(v.enc)
    held = v.position_rate_hz is not None
    send_state(box, v.t_s, v.measured_state(), v.position_due(), position_first=held)
    return box.msgs


def encode_heartbeat(v: StreamSource) -> list[Message]:
    base = mavlink.MAV_MODE_FLAG_HIL_ENABLED
    if v.armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    if v.rotors_cut:
        status = mavlink.MAV_STATE_CRITICAL
    elif v.armed:
        status = mavlink.MAV_STATE_ACTIVE
    else:
        status = mavlink.MAV_STATE_STANDBY
    return [v.enc.heartbeat_encode(v.mav_type, mavlink.MAV_AUTOPILOT_GENERIC, base, 0, status, 3)]


_U16_MAX = 65535


class PowerReport(NamedTuple):
    """What the vehicle says of its power source, in MAVLink's units and 'unknown' values."""

    voltage_mV: int  # UINT16_MAX unknown
    current_cA: int  # -1 not measured
    remaining_pct: int  # -1 not estimated
    cells: int  # cell voltages reported (0: the total in cell 0)


def power_report(v: StreamSource) -> PowerReport | None:
    """The pack's or bench supply's figures now (None: nothing to report)."""
    b = v.battery
    if b is not None:
        volts = _clamp_int(b.voltage_V * 1000.0, 0, _U16_MAX - 1)
        amps = _clamp_int(b.current_A * 100.0, 0, 32767)
        return PowerReport(volts, amps, _clamp_int(b.soc * 100.0, 0, 100), b.pack.cells)
    if isinstance(v.plant, QuanserRig):
        return PowerReport(_clamp_int(v.plant.supply_V * 1000.0, 0, _U16_MAX - 1), -1, -1, 0)
    return None


def encode_sys_status(v: StreamSource) -> list[Message]:
    sensors = v.sensors
    health = sensors & ~mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS if v.rotors_cut else sensors
    errors = min(v.error_count, 65535)
    p = power_report(v)
    volts, amps, pct = (p.voltage_mV, p.current_cA, p.remaining_pct) if p else (_U16_MAX, -1, -1)
    if v.battery is not None:  # a pack is a battery sensor (the bench supply is not)
        bit = mavlink.MAV_SYS_STATUS_SENSOR_BATTERY
        sensors, health = sensors | bit, health | (bit if v.battery.soc > 0.0 else 0)
    msg = v.enc.sys_status_encode(
        sensors, sensors, health, 0, volts, amps, pct, 0, errors, 0, 0, 0, 0
    )
    return [msg]


def encode_battery_status(v: StreamSource) -> list[Message]:
    p = power_report(v)
    if p is None:
        return []
    b = v.battery
    if b is None:  # the bench supply: see the module docstring
        cells = [p.voltage_mV] + [_U16_MAX] * 9
        return [
            v.enc.battery_status_encode(
                0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_UNKNOWN,
                32767, cells, -1, -1, -1, -1, 0, mavlink.MAV_BATTERY_CHARGE_STATE_UNDEFINED,
                (0, 0, 0, 0), mavlink.MAV_BATTERY_MODE_UNKNOWN, 0,
            )
        ]  # fmt: skip
    n = min(p.cells, 10)
    cell_mV = _clamp_int(b.voltage_V / p.cells * 1000.0, 0, _U16_MAX - 1)
    cells = [cell_mV] * n + [_U16_MAX] * (10 - n)
    left = b.time_remaining_s()
    return [
        v.enc.battery_status_encode(
            0, mavlink.MAV_BATTERY_FUNCTION_ALL, mavlink.MAV_BATTERY_TYPE_LIPO, 32767, cells,
            p.current_cA, _clamp_int(b.charge_drawn_As / 3.6, 0, 2**31 - 1),
            _clamp_int(b.energy_drawn_J / 100.0, 0, 2**31 - 1), p.remaining_pct,
            _clamp_int(left, 0, 2**31 - 1) if math.isfinite(left) else 0,
            mavlink.MAV_BATTERY_CHARGE_STATE_UNDEFINED, (0, 0, 0, 0),
            mavlink.MAV_BATTERY_MODE_UNKNOWN, 0,
        )
    ]  # fmt: skip


def encode_attitude(v: StreamSource) -> list[Message]:
    x = v.measured_state()
    roll, pitch, yaw = euler_ned_from_quat(quat_ned_frd_from_gb(x.q_GB))
    p, q, r = vec_frd_from_flu(x.Omega_B)
    return [v.enc.attitude_encode(round(v.t_us / 1000), roll, pitch, yaw, p, q, r)]


def encode_highres_imu(v: StreamSource) -> list[Message]:
    x = v.plant.state()
    D = attitude_matrix(x.q_GB)
    acc = v.specific_force_frd()
    gyro = vec_frd_from_flu(x.Omega_B)
    mag = vec_frd_from_flu(matvec(D, vec_g_from_ned(MAG_NED_GAUSS)))
    alt = v.home.alt_m + x.r_G[2]
    return [
        v.enc.highres_imu_encode(
            v.t_us,
            *acc,
            *gyro,
            *mag,
            isa_pressure_hpa(alt),
            0.0,
            alt,
            15.0 - 0.0065 * alt,
            _IMU_FIELDS,
        )
    ]


def encode_extended_sys_state(v: StreamSource) -> list[Message]:
    landed = (
        mavlink.MAV_LANDED_STATE_ON_GROUND if v.plant.landed else mavlink.MAV_LANDED_STATE_IN_AIR
    )
    return [v.enc.extended_sys_state_encode(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)]


def encode_actuator_output_status(v: StreamSource) -> list[Message]:
    c = list(v.rotor_outputs) + [0.0] * (32 - v.nr)
    return [v.enc.actuator_output_status_encode(v.t_us, (1 << v.nr) - 1, c)]


def encode_hil_state_quaternion(v: StreamSource) -> list[Message]:
    x = v.plant.state()
    north, east, down = vec_ned_from_g(x.r_G)
    lat, lon, alt = global_from_ned(v.home, north, east, down)
    vel = vec_ned_from_g(x.v_G)
    speed = math.sqrt(vel[0] * vel[0] + vel[1] * vel[1] + vel[2] * vel[2])
    acc = v.specific_force_frd()
    w = vec_frd_from_flu(x.Omega_B)
    return [
        v.enc.hil_state_quaternion_encode(
            v.t_us,
            quat_ned_frd_from_gb(x.q_GB),
            *w,
            _clamp_int(lat * 1e7, *_INT32),
            _clamp_int(lon * 1e7, *_INT32),
            _clamp_int(alt * 1e3, *_INT32),
            *(_clamp_int(c * 100.0, *_INT16) for c in vel),
            _clamp_int(speed * 100.0, 0, 65535),
            _clamp_int(speed * 100.0, 0, 65535),
            *(_clamp_int(c / G0_M_S2 * 1000.0, *_INT16) for c in acc),
        )
    ]


# --------------------------------------------------------------------------- the table

_M = mavlink
# Publication order: the state first (the controller waits for it), then the rest.
STREAMS: tuple[Stream, ...] = (
    Stream(
        "STATE",
        4_000,  # real time: --state-rate; lockstep: every step (the vehicle sets it)
        (_M.MAVLINK_MSG_ID_ATTITUDE_QUATERNION, _M.MAVLINK_MSG_ID_LOCAL_POSITION_NED),
        encode_state,
        carries_state=True,
    ),
    Stream(
        "HIL_STATE_QUATERNION",
        -1,
        (_M.MAVLINK_MSG_ID_HIL_STATE_QUATERNION,),
        encode_hil_state_quaternion,
        carries_state=True,
    ),
    Stream("HEARTBEAT", 1_000_000, (_M.MAVLINK_MSG_ID_HEARTBEAT,), encode_heartbeat),
    Stream("SYS_STATUS", 1_000_000, (_M.MAVLINK_MSG_ID_SYS_STATUS,), encode_sys_status),
    Stream("ATTITUDE", 20_000, (_M.MAVLINK_MSG_ID_ATTITUDE,), encode_attitude),
    Stream("HIGHRES_IMU", 4_000, (_M.MAVLINK_MSG_ID_HIGHRES_IMU,), encode_highres_imu),
    Stream(
        "ACTUATOR_OUTPUT_STATUS",
        20_000,
        (_M.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS,),
        encode_actuator_output_status,
    ),
    Stream("BATTERY_STATUS", 1_000_000, (_M.MAVLINK_MSG_ID_BATTERY_STATUS,), encode_battery_status),
    Stream(
        "EXTENDED_SYS_STATE",
        -1,
        (_M.MAVLINK_MSG_ID_EXTENDED_SYS_STATE,),
        encode_extended_sys_state,
    ),
)
# a serial vehicle link (vehicle_link.SERIAL): the defaults that differ, to fit the line
SERIAL_INTERVALS_US: dict[str, int] = {"HIGHRES_IMU": 20_000}
STREAM_BY_NAME: dict[str, Stream] = {s.name: s for s in STREAMS}
STREAM_OF_MESSAGE_ID: dict[int, str] = {mid: s.name for s in STREAMS for mid in s.message_ids}
STREAM_ORDER = tuple(s.name for s in STREAMS)  # the publication order
STATE_STREAMS = tuple(s.name for s in STREAMS if s.carries_state)
OTHER_STREAMS = tuple(s.name for s in STREAMS if not s.carries_state)
