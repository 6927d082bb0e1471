"""`mavctl sim`: the simulated vehicle as a MAVLink process (a HIL/SITL-style autopilot).

The vehicle is :class:`sim.plant.multirotor.Multirotor` for an airframe of ``params/airframes``,
resting on the ground at the home origin, disarmed. It talks MAVLink 2 as system 1,
component MAV_COMP_ID_AUTOPILOT1 (both configurable), over one pymavlink endpoint (default
``udpin:127.0.0.1:14660``, clear of the PX4/ArduPilot SITL ports). The protocol of the
state and the rotor commands is :mod:`mavctl.link.vehicle_link`; frames are converted only by
:mod:`mavctl.link.frames` (MAVLink: local NED, body FRD; inside: the paper's G = NWU, B = FLU).

Streams (scheduled on sim time; SET_MESSAGE_INTERVAL changes any of them)
    HEARTBEAT               1 Hz   MAV_TYPE from the rotor count, MAV_AUTOPILOT_GENERIC,
                                   base_mode HIL_ENABLED (+ SAFETY_ARMED while an armed
                                   command is applied), system_status STANDBY / ACTIVE /
                                   CRITICAL (rotors cut by the watchdog). In lockstep it also
                                   goes out whenever 1 s of *wall* time passed without one.
    SYS_STATUS              1 Hz   gyro, accel, mag, absolute pressure, GPS (position) and
                                   motor outputs present + enabled + healthy (motor outputs
                                   unhealthy while cut); errors_comm = malformed datagrams.
    ATTITUDE                50 Hz  MAVLink roll, pitch, yaw
    (mavctl.link.frames.euler_ned_from_quat).
    ATTITUDE_QUATERNION +   lockstep: every step; real time: --state-rate (250 Hz). The
    LOCAL_POSITION_NED      state sample, sent by vehicle_link.send_state (one pair, one
                            time_boot_ms; message id 31 or 32 sets the pair's interval).
    HIGHRES_IMU             250 Hz specific force R^T (vdot + g e3) in FRD [m/s^2] (at rest
                                   on the ground: (0, 0, -g)), gyro = body rates FRD, a
                                   constant local magnetic field, ISA pressure and altitude.
    ACTUATOR_OUTPUT_STATUS  50 Hz  the rotors' actual normalised outputs u_i / u_max (after the
                                   motor lag and any injected failure: what ESC telemetry
                                   reports), `active` = bitmask of the nr rotors.
    HIL_STATE_QUATERNION    off    ground truth on request: lat/lon/alt about --home
                                   (vehicle_link.global_from_ned), velocity NED [cm/s],
                                   acceleration = the HIGHRES_IMU specific force [mG].

Commands (COMMAND_LONG or COMMAND_INT addressed to this system/component or broadcast)
    MAV_CMD_SET_MESSAGE_INTERVAL  param1 message id, param2 interval [us] (0 default, -1 off)
                                  -> ACCEPTED; UNSUPPORTED for a message id not above;
                                  DENIED for a bad interval, or for a non-default interval
                                  of the state pair in lockstep (the pair is the clock).
    MAV_CMD_GET_MESSAGE_INTERVAL  -> MESSAGE_INTERVAL + ACCEPTED (UNSUPPORTED if unknown).
    MAV_CMD_REQUEST_MESSAGE       -> ACCEPTED + that message once (UNSUPPORTED if unknown).
    MAV_CMD_INJECT_FAILURE        param1 FAILURE_UNIT_SYSTEM_MOTOR, param2 FAILURE_TYPE_OK
                                  (restore) / OFF (thrust 0) / STUCK (frozen at its current
                                  thrust), param3 motor 1..nr (0: all) -> ACCEPTED; DENIED
                                  for a motor that does not exist; UNSUPPORTED otherwise
                                  (other units or types, the emulated rig). --fail-rotor
                                  schedules the same on sim time.
    anything else                 -> COMMAND_ACK UNSUPPORTED, never silence.
    TIMESYNC with tc1 == 0 is answered with tc1 = vehicle (sim) time [ns] (at least 1, so the
    answer is never mistaken for a request), ts1 echoed.

Rotor commands
    HIL_ACTUATOR_CONTROLS (and SET_ACTUATOR_CONTROL_TARGET group 0, real time only) decoded
    by vehicle_link.decode_rotor_commands: controls[i] in [0, 1] (NaN -> 0) is mapped to the
    rotor command u_i = airframe.actuator.command_for_control(c_i), the inverse of the map the
    controller uses; disarmed (no MAV_MODE_FLAG_SAFETY_ARMED) commands every rotor to 0.

Real time (default)
    The physics steps on the wall clock (time.monotonic, drift-free t_next += dt; if it falls
    more than 0.1 s behind it skips ahead and counts an overrun), holding the latest command.
    Watchdog: if no rotor command arrives for more than --command-timeout [s] of wall time
    while armed, the rotors are commanded to 0 and STATUSTEXT WARNING "rotor commands lost for
    X.X s: rotors cut" is sent; the next command is applied again with STATUSTEXT INFO "rotor
    commands restored".

Lockstep (--lockstep)
    The vehicle publishes the state at t_k and advances one step of --dt (a whole number of
    ms) only when the HIL_ACTUATOR_CONTROLS with the lockstep flag and time_usec ==
    round(t_k 1e6) arrives; any other rotor command (stale or future time, no lockstep flag,
    SET_ACTUATOR_CONTROL_TARGET) is ignored and counted. While it waits, every 0.1 s of wall
    time the state messages of t_k are sent again (a lost datagram or a restarted controller
    cannot hang the run) and a HEARTBEAT at least every 1 s of wall time.
    Determinism rule: sim time stays at 0 (the vehicle resting, disarmed) until the first
    armed matching command; from then on every matching command advances one step, armed
    or not. No wall-clock value enters the physics, so two runs with the same seed and the
    same command sequence give bit-identical --trace-csv files.

Link behaviour
    udpin: the vehicle sends to every address that sent it a valid MAVLink message (a client
    must send first, e.g. its HEARTBEAT; a new address gets a HEARTBEAT and, in lockstep, the
    current state at once); addresses silent for 5 s are dropped when another one is active.
    Each datagram is parsed on its own and garbage (robust parsing, BAD_DATA) is counted and
    dropped; a garbage-only sender never becomes a peer. The messages of one publication
    share a datagram (up to 1200 bytes): a receiver must parse every message of a datagram
    (pymavlink and the MAVLink C parsers do). Exceptions while handling a message
    are counted, never fatal. SIGINT/SIGTERM stop the process cleanly: the trace is flushed,
    a one-line summary (sim time, steps, wall time, real-time factor) printed, exit 0.

Structure: :class:`SimVehicle` is the vehicle without I/O (explicit wall times in, message
objects out); :func:`run` is the loop that owns the socket and the clock; :func:`main` is the
command line (prog "mavctl sim").
"""

from __future__ import annotations

import argparse
import math
import signal
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from mavctl.core.config import Airframe
from mavctl.core.so3 import attitude_matrix, matvec
from mavctl.core.state import VehicleState
from mavctl.link import fastlink
from mavctl.link.dialect import mav_type_for, mavlink, open_link
from mavctl.link.frames import (
    euler_ned_from_quat,
    quat_ned_frd_from_gb,
    vec_frd_from_flu,
    vec_g_from_ned,
    vec_ned_from_g,
)
from mavctl.link.geodesy import Home, global_from_ned
from mavctl.link.vehicle_link import RotorCommand, decode_rotor_commands, send_state, wait_readable
from mavctl.model.loader import ParamsError, load_airframe, resolve_params_path
from sim.plant.disturbances import (
    Disturbance,
    NoDisturbance,
    SinusoidalDisturbance,
    UniformDisturbance,
)
from sim.plant.multirotor import Multirotor
from sim.plant.quanser_rig import QuanserRig

__all__ = [
    "DEFAULT_ENDPOINT",
    "DEFAULT_HOME",
    "RunResult",
    "SimVehicle",
    "VehicleStats",
    "build_parser",
    "main",
    "run",
]

DEFAULT_ENDPOINT = "udpin:127.0.0.1:14660"
DEFAULT_HOME = Home(-23.2123, -45.8739, 610.0)
G0_M_S2 = 9.80665  # standard gravity, the unit of mG in HIL_STATE_QUATERNION
MAX_SUBSTEP_US = 1000  # physics sub-step <= 1 ms (RK4, as the in-process flights)
RESEND_WALL_S = 0.1  # lockstep: re-send the state while waiting [s of wall time]; well
# inside the controller's 0.5 s link timeout, so a vehicle waiting to be armed is not "lost"
HEARTBEAT_WALL_S = 1.0  # lockstep: heartbeat at least this often [s of wall time]
PEER_TIMEOUT_S = 5.0  # udpin: drop a silent peer after this when another is active
DATAGRAM_BYTES = 1200  # UDP: messages sent together share datagrams up to this size
LOCKSTEP_POLL_S = 2e-3  # lockstep: poll this long for the next command before sleeping [s]
MAX_LAG_S = 0.1  # real time: skip ahead when the physics is this far behind the clock

# Local magnetic field [gauss] in NED (about 23 uT, inclination -37 deg, declination -21 deg:
# the order of the field at the default home). A plausible constant, not a model.
MAG_NED_GAUSS = (0.17, -0.066, -0.14)

# Streams: name -> (default interval [us], -1 = off). "STATE" is the state pair.
_DEFAULT_INTERVALS_US: dict[str, int] = {
    "HEARTBEAT": 1_000_000,
    "SYS_STATUS": 1_000_000,
    "ATTITUDE": 20_000,
    "STATE": 4_000,
    "HIGHRES_IMU": 4_000,
    "ACTUATOR_OUTPUT_STATUS": 20_000,
    "HIL_STATE_QUATERNION": -1,
}
# Publication order: the state first (the controller waits for it), then the rest.
_STREAM_ORDER = (
    "STATE",
    "HIL_STATE_QUATERNION",
    "HEARTBEAT",
    "SYS_STATUS",
    "ATTITUDE",
    "HIGHRES_IMU",
    "ACTUATOR_OUTPUT_STATUS",
)
_STATE_STREAMS, _OTHER_STREAMS = _STREAM_ORDER[:2], _STREAM_ORDER[2:]
STREAM_OF_MESSAGE_ID: dict[int, str] = {
    mavlink.MAVLINK_MSG_ID_HEARTBEAT: "HEARTBEAT",
    mavlink.MAVLINK_MSG_ID_SYS_STATUS: "SYS_STATUS",
    mavlink.MAVLINK_MSG_ID_ATTITUDE: "ATTITUDE",
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION: "STATE",
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED: "STATE",
    mavlink.MAVLINK_MSG_ID_HIGHRES_IMU: "HIGHRES_IMU",
    mavlink.MAVLINK_MSG_ID_ACTUATOR_OUTPUT_STATUS: "ACTUATOR_OUTPUT_STATUS",
    mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION: "HIL_STATE_QUATERNION",
}

_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_ABSOLUTE_PRESSURE
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
)
# the emulated rig: no IMU, no magnetometer, no barometer; the (simulated) position and
# the motor outputs
_RIG_SENSORS = mavlink.MAV_SYS_STATUS_SENSOR_GPS | mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS
# HIGHRES_IMU fields_updated: acc, gyro, mag (bits 0-8), abs pressure, pressure alt, temperature
_IMU_FIELDS = 0x1FF | 0x200 | 0x800 | 0x1000
_INT16 = (-32768, 32767)

Message = Any  # a pymavlink MAVLink_message


def _clamp_int(x: float, lo: int, hi: int) -> int:
    if not math.isfinite(x):
        return 0
    return max(lo, min(hi, int(round(x))))


def isa_pressure_hpa(alt_m: float) -> float:
    """International Standard Atmosphere static pressure [hPa] at altitude alt_m [m AMSL]."""
    return 1013.25 * (1.0 - 2.25577e-5 * alt_m) ** 5.25588


@dataclass
class VehicleStats:
    """Counters of a run (all plain integers)."""

    steps: int = 0
    commands_applied: int = 0  # rotor commands taken (lockstep: the ones that stepped)
    commands_ignored: int = 0  # lockstep: stale/future time, no lockstep flag, wrong kind
    commands_prearm: int = 0  # lockstep: matching but disarmed before the first armed one
    watchdog_cuts: int = 0
    messages_in: int = 0
    malformed_in: int = 0  # BAD_DATA / unreadable datagrams (counted by the loop)
    handler_errors: int = 0  # exceptions while handling a message (counted by the loop)
    overruns: int = 0  # real time: the physics fell > MAX_LAG_S behind and skipped ahead


class _Schedule:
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


class SimVehicle:
    """The simulated vehicle without I/O: messages and wall times in, messages out.

    Owns the :class:`~sim.plant.multirotor.Multirotor`, the stream schedules, the lockstep state
    machine and the command watchdog. Every method takes the current wall time ``wall_s``
    [s] (any monotonic clock; it only drives the watchdog, the lockstep re-sends and the
    wall-clock heartbeat, never the physics) and returns the MAVLink message objects to send
    (pymavlink ``MAVLink_*_message``; the caller packs them with its own link).

    Usage, real time: ``start(now)`` once, then ``step(now)`` every ``dt_s`` and
    ``handle(msg, now)`` for every message received. Lockstep: ``start(now)``, then
    ``handle(msg, now)`` (a matching command advances one step and returns the next
    publication) and ``idle(now)`` whenever nothing arrives (``next_wall_event()`` says
    when it next has something to do). ``announce(now)`` greets a new peer.
    """

    def __init__(
        self,
        airframe: Airframe,
        *,
        dt_s: float = 0.001,
        lockstep: bool = False,
        disturbance: Disturbance | None = None,
        command_timeout_s: float = 0.5,
        state_rate_hz: float = 250.0,
        home: Home = DEFAULT_HOME,
        sysid: int = 1,
        compid: int = mavlink.MAV_COMP_ID_AUTOPILOT1,
        trace: TextIO | None = None,
        initial_altitude_m: float = 0.0,
        seed: int = 0,
        rotor_failures: Sequence[tuple[float, int, float | None]] = (),
    ) -> None:
        """airframe: the vehicle; dt_s: physics/lockstep step [s], a whole number of us
        (of ms in lockstep); disturbance: Fd_G, Td_B source (default none);
        command_timeout_s: watchdog [s of wall time] (real time only); state_rate_hz: the
        state pair's rate in real time [Hz]; home: origin of the local frame; sysid, compid:
        this vehicle's MAVLink address (used for command targeting and ACKs); trace: text
        file receiving one CSV row per physics step; initial_altitude_m: start this high
        [m] with the rotors at hover speed (0: resting on the ground, rotors stopped);
        seed: the encoder-glitch generator of an emulated rig; rotor_failures: (sim time
        [s], rotor 1..nr, stuck thrust [N] or None = its thrust then) to inject.

        An airframe with a ``[rig]`` table (quanser_hover) is the emulated Quanser HIL
        bench, :class:`sim.plant.quanser_rig.QuanserRig`: the state pair carries its encoder
        measurement (no rate: NaN fields) sampled at the rig's measurement rate, which in
        lockstep must be 1 / dt_s; there is no HIGHRES_IMU; disturbance None means the
        paper's HIL force (0.01 N sine at pi rad/s). Otherwise :class:`Multirotor` (None:
        no disturbance).
        """
        dt_us = round(dt_s * 1e6)
        if not (dt_us >= 1 and abs(dt_s * 1e6 - dt_us) < 1e-6):
            raise ValueError(f"dt_s must be a positive whole number of microseconds (got {dt_s})")
        if lockstep and dt_us % 1000:
            raise ValueError(f"in lockstep dt_s must be a whole number of ms (got {dt_s})")
        if not command_timeout_s > 0.0:
            raise ValueError(f"command_timeout_s must be > 0 (got {command_timeout_s})")
        if not 0.0 < state_rate_hz <= 1e6:
            raise ValueError(f"state_rate_hz must be in (0, 1e6] (got {state_rate_hz})")
        self.airframe = airframe
        self.nr = airframe.nr
        self.dt_us = dt_us
        self.dt_s = dt_us * 1e-6
        self.lockstep = lockstep
        self.command_timeout_s = float(command_timeout_s)
        self.home = home
        self.sysid = sysid
        self.compid = compid
        self.trace = trace
        self.stats = VehicleStats()
        self.mav_type = mav_type_for(self.nr)

        n_sub = -(-dt_us // MAX_SUBSTEP_US)  # ceil: sub-steps of at most 1 ms
        self.rig: QuanserRig | None = None
        self.plant: Multirotor | QuanserRig
        if airframe.rig is not None:
            rig = QuanserRig(
                airframe,
                dt_s=self.dt_s / n_sub,
                rng=np.random.default_rng(seed),
                disturbance=disturbance,
            )
            sample_us = 1e6 / airframe.rig.measurement_rate_hz
            if lockstep and abs(dt_us - sample_us) > 1e-6:
                raise ValueError(
                    f"in lockstep the rig's step must be its measurement period "
                    f"{sample_us / 1e6:g} s (got {dt_s})"
                )
            if initial_altitude_m > 0.0:
                rig.reset(r_G=(0.0, 0.0, float(initial_altitude_m)), voltages=rig.hover_voltages())
            self.rig = self.plant = rig
        else:
            self.plant = Multirotor(
                airframe,
                dt_s=self.dt_s / n_sub,
                r_G=(0.0, 0.0, float(initial_altitude_m)),
                at_hover=initial_altitude_m > 0.0,
                disturbance=disturbance if disturbance is not None else NoDisturbance(),
            )
        self._enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._g = airframe.gravity_m_s2

        self._failures = sorted(
            (round(t * 1e6), int(i), f) for t, i, f in rotor_failures
        )  # (t_us, rotor, thrust) still to inject
        for _, i, _ in self._failures:
            if self.rig is not None or not 1 <= i <= self.nr:
                raise ValueError(f"cannot fail rotor {i} of this vehicle")
        self._k = 0  # physics steps taken
        self._zero = (0.0,) * self.nr
        self._controls: tuple[float, ...] = self._zero  # normalised, of the last command
        self._armed = False  # the last command taken was armed
        self._cut = False  # watchdog: rotors cut
        self._running = not lockstep  # lockstep: time runs after the first armed command
        self._last_cmd_wall: float | None = None
        self._last_hb_wall = -math.inf
        self._last_state_wall = -math.inf
        self._started = False
        # lockstep, set by run(): a step returns only the state, the other streams come
        # from publish_rest() once it is sent (off the controller's critical path)
        self.defer_rest = False
        self._rest_due = False  # publish_rest() has streams to send

        intervals = dict(_DEFAULT_INTERVALS_US)
        intervals["STATE"] = dt_us if lockstep else max(1, round(1e6 / state_rate_hz))
        self._sensors = _SENSORS
        if self.rig is not None:  # encoders only: no IMU; the state no fresher than a sample
            del intervals["HIGHRES_IMU"]
            intervals["STATE"] = max(intervals["STATE"], round(sample_us))
            self._sensors = _RIG_SENSORS
        self._defaults = intervals
        self._sched = {name: _Schedule(iv) for name, iv in intervals.items()}

    # ------------------------------------------------------------------ read-only state

    @property
    def multirotor(self) -> Multirotor | QuanserRig:
        """The simulated vehicle (the same object as ``plant``)."""
        return self.plant

    @property
    def t_us(self) -> int:
        """Sim time [us] (integer: steps * dt)."""
        return self._k * self.dt_us

    @property
    def t_s(self) -> float:
        """Sim time [s]."""
        return self.t_us / 1e6  # correctly rounded: 100000 us -> 0.1

    @property
    def steps(self) -> int:
        return self._k

    @property
    def armed(self) -> bool:
        """True while an armed command is being applied (not cut by the watchdog)."""
        return self._armed and not self._cut

    @property
    def rotors_cut(self) -> bool:
        return self._cut

    @property
    def running(self) -> bool:
        """Lockstep: True once the first armed command arrived (sim time runs)."""
        return self._running

    @property
    def applied_controls(self) -> tuple[float, ...]:
        """The normalised rotor commands being applied, in [0, 1] (0 if disarmed or cut)."""
        return self._controls if self.armed else self._zero

    @property
    def rotor_outputs(self) -> tuple[float, ...]:
        """The rotors' actual normalised outputs in [0, 1] (u_i / u_max, after the motor lag
        and any failure), what ACTUATOR_OUTPUT_STATUS reports."""
        if self.rig is not None:
            u_max = self.airframe.actuator.u_max
            return tuple(min(max(v / u_max, 0.0), 1.0) for v in self.rig.voltages)
        return self.plant.rotor_outputs

    @property
    def rotor_commands(self) -> list[float]:
        """The rotor commands u_i being applied (rad/s or V), command_for_control(c_i)."""
        act = self.airframe.actuator
        return [act.command_for_control(c) for c in self.applied_controls]

    def interval_us(self, message_id: int) -> int | None:
        """Current interval [us] of the stream of a message id (-1 off), None if unknown."""
        name = STREAM_OF_MESSAGE_ID.get(message_id)
        return None if name not in self._sched else self._sched[name].interval_us

    # ------------------------------------------------------------------ entry points

    def start(self, wall_s: float) -> list[Message]:
        """First publication at t = 0 (every stream due then); writes the trace header + row."""
        if self._started:
            return []
        self._started = True
        self._last_cmd_wall = None
        if self.trace is not None:
            cols = ["t_s", "r_G_x_m", "r_G_y_m", "r_G_z_m", "v_G_x_m_s", "v_G_y_m_s"]
            cols += ["v_G_z_m_s", "q_GB_0", "q_GB_1", "q_GB_2", "q_GB_3"]
            cols += ["Omega_B_x_rad_s", "Omega_B_y_rad_s", "Omega_B_z_rad_s"]
            cols += [f"f_{i + 1}_N" for i in range(self.nr)]
            cols += [f"u_{i + 1}" for i in range(self.nr)]
            self.trace.write(",".join(cols) + "\n")
            self._trace_row()
        return self._publish(wall_s)

    def step(self, wall_s: float) -> list[Message]:
        """Real time: the watchdog check, then one physics step of dt_s; the streams now due."""
        if self.lockstep:
            raise RuntimeError("step() is for real time; in lockstep commands advance the time")
        out = self._watchdog(wall_s)
        out += self._advance(wall_s)
        return out

    def handle(self, msg: Message, wall_s: float) -> list[Message]:
        """Process one received message; returns the replies (and, in lockstep, the next
        publication when the message was the matching command)."""
        self.stats.messages_in += 1
        if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == self.compid:
            return []  # our own echo
        kind = msg.get_type()
        if kind == "HIL_ACTUATOR_CONTROLS" or kind == "SET_ACTUATOR_CONTROL_TARGET":
            if kind == "SET_ACTUATOR_CONTROL_TARGET" and not self._for_me(msg):
                return []
            cmd = decode_rotor_commands(msg, self.nr)
            if cmd is None:
                return []
            return self._on_rotor_command(cmd, wall_s)
        if kind == "COMMAND_LONG" or kind == "COMMAND_INT":
            if not self._for_me(msg):
                return []
            return self._on_command(msg, wall_s)
        if kind == "TIMESYNC" and msg.tc1 == 0:
            return [self._enc.timesync_encode(max(1, self.t_us * 1000), msg.ts1)]
        return []

    def idle(self, wall_s: float) -> list[Message]:
        """Lockstep, while waiting: the state again every 0.1 s, a HEARTBEAT every 1 s of
        wall time. Real time: nothing (the watchdog runs in :meth:`step`)."""
        if not self.lockstep or not self._started:
            return []
        out: list[Message] = []
        if wall_s - self._last_state_wall >= RESEND_WALL_S:
            out += self._state_messages(wall_s)
        if wall_s - self._last_hb_wall >= HEARTBEAT_WALL_S:
            out.append(self._heartbeat(wall_s))
        return out

    def next_wall_event(self) -> float:
        """Wall time [s] at which :meth:`idle` next has something to send (inf: never)."""
        if not self.lockstep:
            return math.inf
        return min(self._last_state_wall + RESEND_WALL_S, self._last_hb_wall + HEARTBEAT_WALL_S)

    def announce(self, wall_s: float) -> list[Message]:
        """For a newly seen peer: a HEARTBEAT and, in lockstep, the current state at once."""
        out = [self._heartbeat(wall_s)]
        if self.lockstep and self._started:
            out += self._state_messages(wall_s)
        return out

    # ------------------------------------------------------------------ rotor commands

    def _on_rotor_command(self, cmd: RotorCommand, wall_s: float) -> list[Message]:
        if self.lockstep:
            if not cmd.lockstep or cmd.t_us != self.t_us:
                self.stats.commands_ignored += 1
                return []
            if not self._running:
                if not cmd.armed:
                    self.stats.commands_prearm += 1
                    return []  # determinism rule: time stays at 0 until armed
                self._running = True
            self._take(cmd)
            return self._advance(wall_s)
        out: list[Message] = []
        if self._cut:
            self._cut = False
            out.append(self._statustext(mavlink.MAV_SEVERITY_INFO, "rotor commands restored"))
        self._take(cmd)
        self._last_cmd_wall = wall_s
        return out

    def _take(self, cmd: RotorCommand) -> None:
        self.stats.commands_applied += 1
        self._armed = cmd.armed
        c = tuple(cmd.controls) + self._zero[len(cmd.controls) :]
        self._controls = c if cmd.armed else self._zero

    def _watchdog(self, wall_s: float) -> list[Message]:
        if not self._armed or self._cut or self._last_cmd_wall is None:
            return []
        silent = wall_s - self._last_cmd_wall
        if silent <= self.command_timeout_s:
            return []
        self._cut = True
        self.stats.watchdog_cuts += 1
        text = f"rotor commands lost for {silent:.1f} s: rotors cut"
        return [self._statustext(mavlink.MAV_SEVERITY_WARNING, text)]

    # ------------------------------------------------------------------ commands

    def _for_me(self, msg: Message) -> bool:
        ts, tc = msg.target_system, msg.target_component
        return ts in (0, self.sysid) and tc in (0, self.compid)

    def _ack(self, msg: Message, result: int) -> Message:
        return self._enc.command_ack_encode(
            msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
        )

    def _on_command(self, msg: Message, wall_s: float) -> list[Message]:
        command = msg.command
        if command == mavlink.MAV_CMD_SET_MESSAGE_INTERVAL:
            return [self._ack(msg, self._set_interval(msg.param1, msg.param2))]
        if command == mavlink.MAV_CMD_GET_MESSAGE_INTERVAL:
            mid = _message_id(msg.param1)
            iv = self.interval_us(mid) if mid is not None else None
            if iv is None:
                return [self._ack(msg, mavlink.MAV_RESULT_UNSUPPORTED)]
            return [
                self._enc.message_interval_encode(mid, iv),
                self._ack(msg, mavlink.MAV_RESULT_ACCEPTED),
            ]
        if command == mavlink.MAV_CMD_INJECT_FAILURE:
            return [self._ack(msg, self._inject_failure(msg.param1, msg.param2, msg.param3))]
        if command == mavlink.MAV_CMD_REQUEST_MESSAGE:
            mid = _message_id(msg.param1)
            name = STREAM_OF_MESSAGE_ID.get(mid) if mid is not None else None
            if name not in self._sched:
                return [self._ack(msg, mavlink.MAV_RESULT_UNSUPPORTED)]
            return [self._ack(msg, mavlink.MAV_RESULT_ACCEPTED), *self._emit(name, wall_s)]
        return [self._ack(msg, mavlink.MAV_RESULT_UNSUPPORTED)]

    def fail_rotor(self, index: int, thrust_N: float | None = 0.0) -> None:
        """Rotor `index` (1-based, as MAVLink numbers motors) stuck at thrust_N [N] (None:
        at its current thrust), whatever it is commanded; ValueError if not possible."""
        if self.rig is not None:
            raise ValueError("the emulated rig has no rotor-failure model")
        if not 1 <= index <= self.nr:
            raise ValueError(f"rotor {index} does not exist (1..{self.nr})")
        f = self.plant.thrusts_N[index - 1] if thrust_N is None else float(thrust_N)
        self.plant.fail_rotor(index - 1, "stuck", thrust_N=f)

    def _inject_failure(self, unit: float, kind: float, instance: float) -> int:
        """MAV_CMD_INJECT_FAILURE (PX4's failure injection): unit FAILURE_UNIT_SYSTEM_MOTOR,
        type OK (restore), OFF (thrust 0) or STUCK (thrust frozen at its current value),
        instance = motor number 1..nr (0 = all)."""
        A = mavlink
        if unit != A.FAILURE_UNIT_SYSTEM_MOTOR or self.rig is not None:
            return A.MAV_RESULT_UNSUPPORTED
        if kind not in (A.FAILURE_TYPE_OK, A.FAILURE_TYPE_OFF, A.FAILURE_TYPE_STUCK):
            return A.MAV_RESULT_UNSUPPORTED
        if not (math.isfinite(instance) and instance == round(instance)):
            return A.MAV_RESULT_DENIED
        n = int(instance)
        if not 0 <= n <= self.nr:
            return A.MAV_RESULT_DENIED
        for i in range(1, self.nr + 1) if n == 0 else (n,):
            if kind == A.FAILURE_TYPE_OK:
                self.plant.restore_rotor(i - 1)
            else:
                self.fail_rotor(i, 0.0 if kind == A.FAILURE_TYPE_OFF else None)
        return A.MAV_RESULT_ACCEPTED

    def _set_interval(self, param1: float, param2: float) -> int:
        mid = _message_id(param1)
        name = STREAM_OF_MESSAGE_ID.get(mid) if mid is not None else None
        if name not in self._sched:
            return mavlink.MAV_RESULT_UNSUPPORTED
        if not math.isfinite(param2) or param2 != round(param2) or param2 < -1:
            return mavlink.MAV_RESULT_DENIED
        if param2 > 2**31 - 1:  # MESSAGE_INTERVAL.interval_us is an int32: could not be told
            return mavlink.MAV_RESULT_DENIED
        iv = int(param2)
        if name == "STATE" and self.lockstep:
            return mavlink.MAV_RESULT_ACCEPTED if iv == 0 else mavlink.MAV_RESULT_DENIED
        sched = self._sched[name]
        sched.interval_us = self._defaults[name] if iv == 0 else iv
        sched.next_us = self.t_us  # due at the next publication
        return mavlink.MAV_RESULT_ACCEPTED

    # ------------------------------------------------------------------ physics + streams

    def _advance(self, wall_s: float) -> list[Message]:
        out: list[Message] = []
        while self._failures and self._failures[0][0] <= self.t_us:
            _, i, f = self._failures.pop(0)
            self.fail_rotor(i, f)
            text = f"rotor {i} failed: stuck at {self.plant.failed_rotors[i - 1]:.2f} N"
            out.append(self._statustext(mavlink.MAV_SEVERITY_CRITICAL, text))
        self.plant.advance(self.rotor_commands, self.dt_s)
        self._k += 1
        self.stats.steps = self._k
        if self.trace is not None:
            self._trace_row()
        return out + self._publish(wall_s)

    def _trace_row(self) -> None:
        x = self.plant.state()
        values = (self.t_s, *x.r_G, *x.v_G, *x.q_GB, *x.Omega_B, *self.plant.thrusts_N)
        values += tuple(self.rotor_commands)
        self.trace.write(",".join(map(repr, values)) + "\n")  # repr: exact round trip

    def _publish(self, wall_s: float) -> list[Message]:
        """The streams due now. With defer_rest (lockstep) only the state (_STATE_STREAMS)
        is returned; the others wait for publish_rest(), so that the state, which the
        controller waits for, goes out before they are even built."""
        defer = self.defer_rest and self.lockstep
        self._rest_due = defer
        return self._emit_due(_STATE_STREAMS if defer else _STREAM_ORDER, wall_s)

    def publish_rest(self, wall_s: float) -> list[Message]:
        """defer_rest: the other streams due at the step just published (after the state was
        sent; nothing if no step was published since the last call). Messages from one
        socket arrive in order, so the controller still reads them before the next state."""
        if not self._rest_due:
            return []
        self._rest_due = False
        return self._emit_due(_OTHER_STREAMS, wall_s)

    def _emit_due(self, names: tuple[str, ...], wall_s: float) -> list[Message]:
        """The messages of those of the streams `names` that are due at the current time."""
        t_us = self.t_us
        out: list[Message] = []
        for name in names:
            sched = self._sched.get(name)  # the rig has no HIGHRES_IMU
            if sched is not None and sched.due(t_us):
                out += self._emit(name, wall_s)
        return out

    def _emit(self, name: str, wall_s: float) -> list[Message]:
        """The message(s) of one stream at the current sim time."""
        if name == "STATE":
            box = _Outbox(self._enc)
            send_state(box, self.t_s, self.measured_state())
            self._last_state_wall = wall_s
            return box.msgs
        if name == "HEARTBEAT":
            return [self._heartbeat(wall_s)]
        if name == "HIL_STATE_QUATERNION":
            self._last_state_wall = wall_s
            return [self._hil_state()]
        if name == "SYS_STATUS":
            return [self._sys_status()]
        if name == "ATTITUDE":
            return [self._attitude()]
        if name == "HIGHRES_IMU":
            return [self._highres_imu()]
        if name == "ACTUATOR_OUTPUT_STATUS":
            c = list(self.rotor_outputs) + [0.0] * (32 - self.nr)
            return [self._enc.actuator_output_status_encode(self.t_us, (1 << self.nr) - 1, c)]
        raise KeyError(name)

    def measured_state(self) -> VehicleState:
        """What the vehicle reports as its state: the true state, or for an emulated rig its
        encoder measurement (the sample of the current period; Omega_B NaN, no sensor)."""
        if self.rig is None:
            return self.plant.state()
        y = self.rig.measurement(self.t_s)
        return replace(y.as_vehicle_state(), t_s=self.t_s)

    def _state_messages(self, wall_s: float) -> list[Message]:
        """The state at t_k: the pair, plus HIL_STATE_QUATERNION if that stream is on."""
        out = self._emit("STATE", wall_s)
        if self._sched["HIL_STATE_QUATERNION"].interval_us > 0:
            out += self._emit("HIL_STATE_QUATERNION", wall_s)
        return out

    def _heartbeat(self, wall_s: float) -> Message:
        self._last_hb_wall = wall_s
        base = mavlink.MAV_MODE_FLAG_HIL_ENABLED
        if self.armed:
            base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        if self._cut:
            status = mavlink.MAV_STATE_CRITICAL
        elif self.armed:
            status = mavlink.MAV_STATE_ACTIVE
        else:
            status = mavlink.MAV_STATE_STANDBY
        return self._enc.heartbeat_encode(
            self.mav_type, mavlink.MAV_AUTOPILOT_GENERIC, base, 0, status, 3
        )

    def _statustext(self, severity: int, text: str) -> Message:
        return self._enc.statustext_encode(severity, text[:50].encode())

    def _sys_status(self) -> Message:
        sensors = self._sensors
        health = sensors & ~mavlink.MAV_SYS_STATUS_SENSOR_MOTOR_OUTPUTS if self._cut else sensors
        errors = min(self.stats.malformed_in + self.stats.handler_errors, 65535)
        return self._enc.sys_status_encode(
            sensors, sensors, health, 0, 65535, -1, -1, 0, errors, 0, 0, 0, 0
        )

    def _attitude(self) -> Message:
        x = self.measured_state()
        roll, pitch, yaw = euler_ned_from_quat(quat_ned_frd_from_gb(x.q_GB))
        p, q, r = vec_frd_from_flu(x.Omega_B)
        return self._enc.attitude_encode(round(self.t_us / 1000), roll, pitch, yaw, p, q, r)

    def specific_force_frd(self) -> tuple[float, float, float]:
        """Accelerometer reading [m/s^2] in FRD: R(q_GB)^T (vdot_G + g e3), vdot_G = 0 at
        rest on the ground."""
        x = self.plant.state()
        if self.plant.landed:
            a = (0.0, 0.0, self._g)
        else:
            vdot = self.plant.accelerations()[0]
            a = (vdot[0], vdot[1], vdot[2] + self._g)
        return vec_frd_from_flu(matvec(attitude_matrix(x.q_GB), a))

    def _highres_imu(self) -> Message:
        x = self.plant.state()
        D = attitude_matrix(x.q_GB)
        acc = self.specific_force_frd()
        gyro = vec_frd_from_flu(x.Omega_B)
        mag = vec_frd_from_flu(matvec(D, vec_g_from_ned(MAG_NED_GAUSS)))
        alt = self.home.alt_m + x.r_G[2]
        return self._enc.highres_imu_encode(
            self.t_us,
            *acc,
            *gyro,
            *mag,
            isa_pressure_hpa(alt),
            0.0,
            alt,
            15.0 - 0.0065 * alt,
            _IMU_FIELDS,
        )

    def _hil_state(self) -> Message:
        x = self.plant.state()
        north, east, down = vec_ned_from_g(x.r_G)
        lat, lon, alt = global_from_ned(self.home, north, east, down)
        v = vec_ned_from_g(x.v_G)
        speed = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
        acc = self.specific_force_frd()
        w = vec_frd_from_flu(x.Omega_B)
        return self._enc.hil_state_quaternion_encode(
            self.t_us,
            quat_ned_frd_from_gb(x.q_GB),
            *w,
            _clamp_int(lat * 1e7, -(2**31), 2**31 - 1),
            _clamp_int(lon * 1e7, -(2**31), 2**31 - 1),
            _clamp_int(alt * 1e3, -(2**31), 2**31 - 1),
            *(_clamp_int(c * 100.0, *_INT16) for c in v),
            _clamp_int(speed * 100.0, 0, 65535),
            _clamp_int(speed * 100.0, 0, 65535),
            *(_clamp_int(c / G0_M_S2 * 1000.0, *_INT16) for c in acc),
        )


def _message_id(param: float) -> int | None:
    if not math.isfinite(param) or param != round(param) or param < 0:
        return None
    return int(param)


# --------------------------------------------------------------------------- the loop


class _Link:
    """The endpoint: receive valid messages, send message objects.

    UDP (udpin/udpout): each datagram is read with its sender address and parsed on its own
    (a truncated or garbage datagram cannot swallow the next one); only a sender of a valid
    MAVLink message becomes a peer of udpin. Other links (tcp, serial) use pymavlink's
    stream parser with robust parsing.
    """

    def __init__(
        self, conn: Any, stats: VehicleStats, on_text: Callable[[Message], None] | None = None
    ) -> None:
        self.conn = conn
        self.stats = stats
        self.on_text = on_text  # called with every STATUSTEXT sent
        self.udp = hasattr(conn, "udp_server") and hasattr(conn, "port")
        self.fd = getattr(conn, "fd", None)
        self._seen: set[Any] = set()
        self.new_peer = False  # set when a message came from a peer not seen before

    def wait(self, timeout_s: float, poll_s: float = 0.0) -> None:
        """Sleep up to timeout_s [s], waking early when data arrives; poll (no sleep) for
        the first poll_s [s] (vehicle_link.wait_readable)."""
        if timeout_s <= 0.0:
            return
        wait_readable([] if self.fd is None else [self.fd], timeout_s, poll_s)

    def receive(self) -> list[Message] | None:
        """The valid messages of the next datagram / chunk; None when nothing is waiting."""
        if self.udp:
            return self._receive_datagram()
        try:
            msg = self.conn.recv_msg()
        except Exception:
            self.stats.malformed_in += 1
            return []
        if msg is None:
            return None
        if msg.get_type() == "BAD_DATA":
            self.stats.malformed_in += 1
            return []
        self._note_peer((msg.get_srcSystem(), msg.get_srcComponent()))
        return [msg]

    def _receive_datagram(self) -> list[Message] | None:
        conn = self.conn
        try:
            data, addr = conn.port.recvfrom(65535)
        except BlockingIOError:
            return None
        except OSError:
            self.stats.malformed_in += 1
            return []
        try:  # a datagram is complete: parsed on its own (fast path for the hot messages)
            msgs = fastlink.parse_datagram(conn.mav, data)
        except Exception:
            self.stats.malformed_in += 1
            return []
        good = []
        for m in msgs:
            if m.get_type() == "BAD_DATA":
                self.stats.malformed_in += 1
                continue
            good.append(m)
        if good:
            if conn.udp_server:
                conn.clients.add(addr)
                conn.clients_last_alive[addr] = time.time()
            self._note_peer(addr)
        return good

    def _note_peer(self, key: Any) -> None:
        if key not in self._seen:
            self._seen.add(key)
            self.new_peer = True

    def send(self, msgs: Iterable[Message]) -> None:
        """Pack the messages (this link's sequence numbers) and write them; the messages
        of one call share writes (UDP: datagrams) of up to DATAGRAM_BYTES (fewer wake-ups
        for the peer; MAVLink parsers take several messages per datagram)."""
        mav = self.conn.mav
        chunk = bytearray()
        for m in msgs:
            if self.on_text is not None and m.get_type() == "STATUSTEXT":
                self.on_text(m)
            try:
                buf = fastlink.pack(m, mav)
            except Exception:
                self.stats.handler_errors += 1
                continue
            mav.seq = (mav.seq + 1) % 256
            mav.total_packets_sent += 1
            mav.total_bytes_sent += len(buf)
            if chunk and len(chunk) + len(buf) > DATAGRAM_BYTES:
                self._write(chunk)
                chunk = bytearray()
            chunk += buf
        if chunk:
            self._write(chunk)

    def _write(self, data: bytes | bytearray) -> None:
        try:
            self.conn.write(bytes(data))
        except Exception:
            self.stats.handler_errors += 1


@dataclass
class RunResult:
    """What :func:`run` reports: sim time [s], steps, wall time [s]."""

    t_s: float
    steps: int
    wall_s: float
    stats: VehicleStats = field(default_factory=VehicleStats)

    @property
    def real_time_factor(self) -> float:
        return self.t_s / self.wall_s if self.wall_s > 0 else 0.0

    def summary(self) -> str:
        s = self.stats
        return (
            f"mavctl sim: stopped at t = {self.t_s:.3f} s sim: {self.steps} steps in "
            f"{self.wall_s:.2f} s wall, real-time factor {self.real_time_factor:.2f} "
            f"({s.messages_in} messages in, {s.commands_ignored} commands ignored, "
            f"{s.malformed_in} malformed, {s.handler_errors} handler errors, "
            f"{s.watchdog_cuts} watchdog cuts, {s.overruns} overruns)"
        )


def run(
    vehicle: SimVehicle,
    conn: Any,
    *,
    duration_s: float | None = None,
    should_stop: Callable[[], bool] = lambda: False,
    clock: Callable[[], float] = time.monotonic,
    log: TextIO | None = None,
) -> RunResult:
    """Drive ``vehicle`` over the pymavlink connection ``conn`` until should_stop() or
    ``duration_s`` [s] of sim time. Returns the run's figures. Every STATUSTEXT sent and
    the first few handler errors are also written to ``log`` (default stderr)."""
    log = log if log is not None else sys.stderr

    def echo(m: Message) -> None:
        severity = mavlink.enums["MAV_SEVERITY"][m.severity].name.removeprefix("MAV_SEVERITY_")
        print(f"mavctl sim: t = {vehicle.t_s:.3f} s: {severity}: {m.text}", file=log, flush=True)

    link = _Link(conn, vehicle.stats, on_text=echo)
    stats = vehicle.stats
    errors_logged = 0
    wall0 = clock()

    def pump(limit: int) -> None:
        nonlocal errors_logged
        for _ in range(limit):
            msgs = link.receive()
            if msgs is None:
                return
            for msg in msgs:
                now = clock()
                try:
                    out = vehicle.handle(msg, now)
                except Exception as exc:  # a bad message never stops the vehicle
                    stats.handler_errors += 1
                    if errors_logged < 5:
                        errors_logged += 1
                        print(f"mavctl sim: error handling {msg!r}: {exc!r}", file=log)
                    out = []
                if link.new_peer:
                    link.new_peer = False
                    out = vehicle.announce(now) + out
                link.send(out)
                link.send(vehicle.publish_rest(now))

    def done() -> bool:
        return duration_s is not None and vehicle.t_us >= round(duration_s * 1e6)

    vehicle.defer_rest = vehicle.lockstep
    link.send(vehicle.start(wall0))
    link.send(vehicle.publish_rest(wall0))
    if vehicle.lockstep:
        while not should_stop() and not done():
            pump(1000)
            now = clock()
            link.send(vehicle.idle(now))
            if done():
                break
            link.wait(min(0.1, max(0.0, vehicle.next_wall_event() - now)), LOCKSTEP_POLL_S)
    else:
        dt = vehicle.dt_s
        spin_s = min(2e-4, 0.2 * dt)
        t_next = wall0 + dt
        while not should_stop() and not done():
            pump(100)
            now = clock()
            if now >= t_next:
                link.send(vehicle.step(now))
                t_next += dt
                if now - t_next > MAX_LAG_S:
                    stats.overruns += 1
                    t_next = now + dt
                continue
            remaining = t_next - now
            if remaining > spin_s:
                link.wait(min(0.1, remaining - spin_s))
    return RunResult(vehicle.t_s, vehicle.steps, clock() - wall0, stats)


# --------------------------------------------------------------------------- command line


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mavctl sim",
        description="The simulated multirotor as a MAVLink HIL/SITL vehicle "
        "(state out, HIL_ACTUATOR_CONTROLS in); real time or lockstep.",
    )
    add = parser.add_argument
    add(
        "--endpoint",
        default=DEFAULT_ENDPOINT,
        metavar="URL",
        help=f"pymavlink connection string (default {DEFAULT_ENDPOINT}; serial: DEVICE,BAUD)",
    )
    add("--airframe", default="quad_x", help="airframe file or name in params/airframes")
    add("--seed", type=int, default=0, help="disturbance seed (default 0)")
    add(
        "--disturbance",
        default="auto",
        choices=["auto", "none", "uniform", "sine"],
        help="auto (default): sine for an emulated rig (the paper's HIL force), else none; "
        "none; uniform in the bounds (3), (8), redrawn every --dt; sine on the force",
    )
    add("--rho-F", type=float, default=0.7, metavar="N", help="uniform force bound (0.7 N)")
    add("--rho-T", type=float, default=0.05, metavar="NM", help="uniform torque bound (0.05)")
    add(
        "--sine-amplitude-F",
        type=float,
        default=0.01,
        metavar="N",
        help="sine force amplitude per axis (default 0.01 N)",
    )
    add("--sine-omega", type=float, default=math.pi, metavar="RAD_S", help="default pi rad/s")
    add(
        "--dt",
        type=float,
        default=None,
        metavar="S",
        help="physics/lockstep step (default 0.001, or an emulated rig's measurement period, "
        "0.002 for quanser_hover; lockstep: whole ms)",
    )
    add("--lockstep", action="store_true", help="advance one step per matching command")
    add(
        "--command-timeout",
        type=float,
        default=0.5,
        metavar="S",
        help="real time: cut the rotors after this long without commands (default 0.5)",
    )
    add(
        "--state-rate",
        type=float,
        default=None,
        metavar="HZ",
        help="real time: rate of the ATTITUDE_QUATERNION + LOCAL_POSITION_NED pair (default "
        "250, or an emulated rig's measurement rate)",
    )
    add(
        "--home",
        default="{},{},{}".format(*DEFAULT_HOME),
        metavar="LAT,LON,ALT",
        help="origin of the local frame [deg, deg, m AMSL] (default %(default)s)",
    )
    add(
        "--fail-rotor",
        action="append",
        default=[],
        metavar="N@T[:F]",
        help="fail rotor N (1..nr) at sim time T [s], stuck at F [N] (default 0); repeatable",
    )
    add(
        "--trace-csv",
        metavar="FILE",
        help="write the true state, rotor thrusts and rotor commands every step",
    )
    add("--duration", type=float, default=None, metavar="S", help="stop after this sim time")
    add("--sysid", type=int, default=1, help="MAVLink system id (default 1)")
    add(
        "--compid",
        type=int,
        default=mavlink.MAV_COMP_ID_AUTOPILOT1,
        help="MAVLink component id (default 1, MAV_COMP_ID_AUTOPILOT1)",
    )
    return parser


class _UsageError(ValueError):
    pass


def _parse_home(text: str) -> Home:
    try:
        lat, lon, alt = (float(p) for p in text.split(","))
    except ValueError:
        raise _UsageError(f"--home: expected LAT,LON,ALT (got {text!r})") from None
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and math.isfinite(alt)):
        raise _UsageError(f"--home: latitude/longitude out of range (got {text!r})")
    return Home(lat, lon, alt)


def _check(args: argparse.Namespace) -> None:
    def finite(name: str, x: float, lo: float = 0.0, strict: bool = False) -> None:
        ok = math.isfinite(x) and (x > lo if strict else x >= lo)
        if not ok:
            raise _UsageError(f"{name}: must be {'>' if strict else '>='} {lo:g} (got {x})")

    finite("--rho-F", args.rho_F)
    finite("--rho-T", args.rho_T)
    finite("--sine-amplitude-F", args.sine_amplitude_F)
    if not math.isfinite(args.sine_omega):
        raise _UsageError(f"--sine-omega: must be finite (got {args.sine_omega})")
    finite("--command-timeout", args.command_timeout, strict=True)
    if args.state_rate is not None:
        finite("--state-rate", args.state_rate, strict=True)
    if args.duration is not None:
        finite("--duration", args.duration, strict=True)
    if args.seed < 0:
        raise _UsageError(f"--seed: must be >= 0 (got {args.seed})")
    if not 1 <= args.sysid <= 255:
        raise _UsageError(f"--sysid: must be in 1..255 (got {args.sysid})")
    if not 1 <= args.compid <= 255:
        raise _UsageError(f"--compid: must be in 1..255 (got {args.compid})")
    if args.dt is None:
        return
    dt_us = args.dt * 1e6
    if not (math.isfinite(dt_us) and 1 <= dt_us <= 100_000 and abs(dt_us - round(dt_us)) < 1e-6):
        raise _UsageError(f"--dt: must be a whole number of us in [1e-6, 0.1] s (got {args.dt})")
    if args.lockstep and round(dt_us) % 1000:
        raise _UsageError(f"--dt: in lockstep must be a whole number of ms (got {args.dt})")


def _rotor_failures(specs: Sequence[str]) -> list[tuple[float, int, float | None]]:
    """--fail-rotor N@T[:F] -> (T [s], N, F [N]); _UsageError for a malformed one."""
    out = []
    for spec in specs:
        try:
            rotor, rest = spec.split("@", 1)
            t_text, _, f_text = rest.partition(":")
            t, f = float(t_text), float(f_text) if f_text else 0.0
            if not (math.isfinite(t) and t >= 0.0 and math.isfinite(f) and f >= 0.0):
                raise ValueError
            out.append((t, int(rotor), f))
        except ValueError:
            raise _UsageError(f"--fail-rotor: expected N@T[:F] (got {spec!r})") from None
    return out


def _disturbance(args: argparse.Namespace, airframe: Airframe) -> Disturbance:
    if args.disturbance == "auto":
        args.disturbance = "sine" if airframe.rig is not None else "none"
    if args.disturbance == "uniform":
        rng = np.random.default_rng(args.seed)
        return UniformDisturbance(args.rho_F, args.rho_T, rng, hold_s=round(args.dt * 1e6) * 1e-6)
    if args.disturbance == "sine":
        return SinusoidalDisturbance(
            amplitude_F_N=args.sine_amplitude_F, omega_rad_s=args.sine_omega
        )
    return NoDisturbance()


def main(argv: list[str] | None = None) -> int:
    """`mavctl sim [options]`: run the simulated vehicle until SIGINT/SIGTERM or --duration."""
    args = build_parser().parse_args(None if argv is None else list(argv))
    try:
        _check(args)
        home = _parse_home(args.home)
        airframe = load_airframe(resolve_params_path(args.airframe, "airframes"))
        rig = airframe.rig
        if args.dt is None:
            args.dt = 1.0 / rig.measurement_rate_hz if rig is not None else 0.001
            _check(args)
        if args.state_rate is None:
            args.state_rate = rig.measurement_rate_hz if rig is not None else 250.0
    except (ParamsError, _UsageError) as exc:
        print(f"mavctl sim: error: {exc}", file=sys.stderr)
        return 2
    trace = None
    if args.trace_csv:
        try:
            Path(args.trace_csv).parent.mkdir(parents=True, exist_ok=True)
            trace = open(args.trace_csv, "w", buffering=1 << 16)
        except OSError as exc:
            print(f"mavctl sim: error: --trace-csv: {exc}", file=sys.stderr)
            return 2
    try:
        conn = open_link(args.endpoint, args.sysid, args.compid, udp_timeout=PEER_TIMEOUT_S)
    except Exception as exc:
        print(f"mavctl sim: error: cannot open --endpoint {args.endpoint}: {exc}", file=sys.stderr)
        if trace is not None:
            trace.close()
        return 2

    try:
        vehicle = SimVehicle(
            airframe,
            dt_s=args.dt,
            lockstep=args.lockstep,
            disturbance=_disturbance(args, airframe),
            command_timeout_s=args.command_timeout,
            state_rate_hz=args.state_rate,
            home=home,
            sysid=args.sysid,
            compid=args.compid,
            trace=trace,
            seed=args.seed,
            rotor_failures=_rotor_failures(args.fail_rotor),
        )
    except (ValueError, _UsageError) as exc:
        print(f"mavctl sim: error: {exc}", file=sys.stderr)
        conn.close()
        if trace is not None:
            trace.close()
        return 2
    stop = [False]

    def on_signal(signum: int, frame: Any) -> None:
        stop[0] = True

    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            previous[sig] = signal.signal(sig, on_signal)
        except ValueError:  # not the main thread: no handlers
            pass
    mode = "lockstep" if args.lockstep else "real time"
    print(
        f"mavctl sim: {airframe.name} ({airframe.nr} rotors) on {args.endpoint} as "
        f"{args.sysid}/{args.compid}, {mode}, dt {vehicle.dt_s * 1e3:g} ms, "
        f"disturbance {args.disturbance} (seed {args.seed})",
        flush=True,
    )
    try:
        result = run(vehicle, conn, duration_s=args.duration, should_stop=lambda: stop[0])
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)
        if trace is not None:
            trace.close()
        try:
            conn.close()
        except Exception:
            pass
    print(result.summary(), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
