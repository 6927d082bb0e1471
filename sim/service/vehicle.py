"""The simulated vehicle without I/O, :class:`SimVehicle`: messages and wall times in, messages out.

The vehicle is :class:`sim.plant.multirotor.Multirotor` for an airframe of ``params/airframes``
(or, for an airframe with a ``[rig]`` table, the emulated Quanser bench
:class:`sim.plant.quanser_rig.QuanserRig`), resting on the ground at the home origin, disarmed.
It talks MAVLink 2 as system 1, component MAV_COMP_ID_AUTOPILOT1 (both configurable). The
protocol of the state and the rotor commands is :mod:`mavctl.link.vehicle_link`; frames are
converted only by :mod:`mavctl.link.frames` (MAVLink: local NED, body FRD; inside: the paper's
G = NWU, B = FLU). Its telemetry streams are the table of :mod:`sim.service.streams`; the
socket, the clock and the process are :mod:`sim.service.link` and :mod:`sim.service.cli`.

Commands
    COMMAND_LONG / COMMAND_INT addressed to this system/component (or broadcast): the table of
    :mod:`sim.service.commands` (anything not in it: COMMAND_ACK UNSUPPORTED, never silence).
    TIMESYNC with tc1 == 0 is answered with tc1 = vehicle (sim) time [ns] (at least 1, so the
    answer is never mistaken for a request), ts1 echoed.

Rotor commands
    HIL_ACTUATOR_CONTROLS or, on a serial link, the compact ACTUATOR_OUTPUT_STATUS
    (vehicle_link.SERIAL; both accepted on any link), and SET_ACTUATOR_CONTROL_TARGET group
    0 (real time only), decoded by vehicle_link.decode_rotor_commands: controls[i] in
    [0, 1] (NaN -> 0) is mapped to the rotor command u_i =
    airframe.actuator.command_for_control(c_i), the inverse of the map the controller uses;
    disarmed (no MAV_MODE_FLAG_SAFETY_ARMED; ACTUATOR_OUTPUT_STATUS: no rotor bit in
    `active`) commands every rotor to 0.

Real time (default)
    The runner (:func:`sim.service.link.run`) calls :meth:`SimVehicle.step` every dt of wall
    time; the latest command is held. Watchdog: if no rotor command arrives for more than
    --command-timeout [s] of wall time while armed, the rotors are commanded to 0 and
    STATUSTEXT WARNING "rotor commands lost for X.X s: rotors cut" is sent; the next command
    is applied again with STATUSTEXT INFO "rotor commands restored".

Lockstep (--lockstep)
    The vehicle publishes the state at t_k and advances one step of --dt (a whole number of
    ms) only when the rotor command with the lockstep flag and time_usec ==
    round(t_k 1e6) arrives; any other rotor command (stale or future time, no lockstep flag,
    SET_ACTUATOR_CONTROL_TARGET) is ignored and counted. While it waits, every 0.1 s of wall
    time the state messages of t_k are sent again (a lost datagram or a restarted controller
    cannot hang the run) and a HEARTBEAT at least every 1 s of wall time. With a position
    rate (a serial link), a re-send between position samples carries the last
    LOCAL_POSITION_NED again, unchanged, before the attitude: a new controller has a
    position to hold, and the one holding it gets the same sample.
    Adaptive re-send: the round trip of a state is measured from its first sending to the
    matching command (Karn's rule: not for a state sent more than once), smoothed as TCP
    does (:class:`mavctl.link.round_trip.RoundTrip`), and the state is sent again after
    SRTT + 4 RTTVAR, at least RESEND_MIN_S, doubled at each re-send of the same t_k after
    the first RESEND_FLAT (a stalled peer), at most RESEND_WALL_S [s of wall time]: a lost
    state or a lost command costs a few ms (the controller answers a re-sent state with the
    same command; a duplicated or late command for an older t_k is ignored and counted).
    Determinism rule: sim time stays at 0 (the vehicle resting, disarmed) until the first
    armed matching command; from then on every matching command advances one step, armed
    or not. No wall-clock value enters the physics, so two runs with the same seed and the
    same command sequence give bit-identical --trace-csv files.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, replace
from typing import ClassVar, TextIO

import numpy as np

from mavctl.core.config import Airframe
from mavctl.core.state import VehicleState
from mavctl.link.bandwidth import Flow, full_frame_bytes
from mavctl.link.dialect import mav_type_for, mavlink
from mavctl.link.geodesy import Home
from mavctl.link.round_trip import RoundTrip
from mavctl.link.vehicle_link import RotorCommand, decode_rotor_commands, state_flows
from sim.plant.battery import Battery, electrical_power_W
from sim.plant.disturbances import Disturbance, NoDisturbance
from sim.plant.multirotor import Multirotor
from sim.plant.quanser_rig import QuanserRig
from sim.service import streams
from sim.service.commands import COMMANDS, ack
from sim.service.streams import (
    RIG_SENSORS,
    SENSORS,
    STREAMS,
    Message,
    Schedule,
)

__all__ = [
    "DEFAULT_HOME",
    "HEARTBEAT_WALL_S",
    "RESEND_MIN_S",
    "RESEND_WALL_S",
    "SimVehicle",
    "VehicleStats",
]

DEFAULT_HOME = Home(-23.2123, -45.8739, 610.0)
MAX_SUBSTEP_US = 1000  # physics sub-step <= 1 ms (RK4, as the in-process flights)
RESEND_WALL_S = 0.1  # lockstep: re-send the state while waiting [s of wall time]; well
# inside the controller's 0.5 s link timeout, so a vehicle waiting to be armed is not "lost"
RESEND_MIN_S = 2e-3  # lockstep: the adaptive re-send never sooner than this [s of wall time]
RESEND_FLAT = 8  # the first re-sends of one t_k wait the timeout itself (losses) ...
RESEND_BACKOFF_MAX = 8  # ... then it doubles per re-send (a stalled peer), up to 2^this
HEARTBEAT_WALL_S = 1.0  # lockstep: heartbeat at least this often [s of wall time]


@dataclass
class VehicleStats:
    """Counters of a run (all plain integers)."""

    steps: int = 0
    commands_applied: int = 0  # rotor commands taken (lockstep: the ones that stepped)
    commands_armed: int = 0  # of those, with MAV_MODE_FLAG_SAFETY_ARMED
    commands_ignored: int = 0  # lockstep: stale/future time, no lockstep flag, wrong kind
    commands_prearm: int = 0  # lockstep: matching but disarmed before the first armed one
    watchdog_cuts: int = 0
    disarms: int = 0  # disarmed rotor commands taken while armed (a controller disarming it)
    messages_in: int = 0
    malformed_in: int = 0  # BAD_DATA / unreadable datagrams (counted by the link)
    handler_errors: int = 0  # exceptions while handling a message (counted by the loop)
    pack_errors: int = 0  # outgoing messages that could not be packed (counted by the link)
    send_errors: int = 0  # writes that failed (counted by the link)
    overruns: int = 0  # real time: the physics fell > MAX_LAG_S behind and skipped ahead
    state_resends: int = 0  # lockstep: the state sent again while waiting for its command

    ERRORS: ClassVar[tuple[str, ...]] = (
        "malformed_in",
        "handler_errors",
        "pack_errors",
        "send_errors",
    )  # the error counters; 0 in a clean run

    @property
    def errors(self) -> int:
        """Sum of the error counters (SYS_STATUS errors_comm)."""
        return sum(getattr(self, name) for name in self.ERRORS)

    def as_dict(self) -> dict[str, int]:
        """Every counter by name (for --stats-json)."""
        return asdict(self)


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

    # the telemetry streams in publication order (a simulated autopilot replaces rows)
    STREAM_TABLE: ClassVar[tuple[streams.Stream, ...]] = STREAMS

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
        position_rate_hz: float | None = None,
        stream_intervals_us: Mapping[str, int] | None = None,
        battery_soc: float = 1.0,
        battery_capacity_scale: float = 1.0,
    ) -> None:
        """airframe: the vehicle; dt_s: physics/lockstep step [s], a whole number of us
        (of ms in lockstep); disturbance: Fd_G, Td_B source (default none);
        command_timeout_s: watchdog [s of wall time] (real time only); state_rate_hz: the
        state pair's rate in real time [Hz]; home: origin of the local frame; sysid, compid:
        this vehicle's MAVLink address (used for command targeting and ACKs); trace: text
        file receiving one CSV row per physics step; initial_altitude_m: start this high
        [m] with the rotors at hover speed (0: resting on the ground, rotors stopped);
        seed: the encoder-glitch generator of an emulated rig; rotor_failures: (sim time
        [s], rotor 1..nr, stuck thrust [N] or None = its thrust then) to inject;
        position_rate_hz: LOCAL_POSITION_NED's rate on sim time [Hz] (None: with every
        state; a serial link: vehicle_link.SERIAL's); stream_intervals_us: default
        intervals [us] that differ from the table's (a serial link:
        streams.SERIAL_INTERVALS_US); battery_soc: the pack's initial state of charge in
        [0, 1], battery_capacity_scale: its capacity times this (> 0) (sim.plant.battery; an
        airframe without a ``[battery]`` table has none, the rig reports a bench supply).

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
        if position_rate_hz is not None and not 0.0 < position_rate_hz <= 1e6:
            raise ValueError(f"position_rate_hz must be in (0, 1e6] (got {position_rate_hz})")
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

        n_sub = self.plant_substeps(dt_us)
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
        self.enc = mavlink.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self._g = airframe.gravity_m_s2
        # the pack drained by the rotors' electrical power (None: none modelled)
        self.battery: Battery | None = None
        if airframe.battery is not None:
            self.battery = Battery(airframe.battery, battery_soc, battery_capacity_scale)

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
        # lockstep round trip: state t_k first sent -> its command (the adaptive re-send)
        self.round_trip = RoundTrip()
        self._state_wall = 0.0  # wall time the state t_k was first sent [s]
        self._resends = 0  # times the state t_k was sent again
        self._started = False
        # lockstep, set by run(): a step returns only the state, the other streams come
        # from publish_rest() once it is sent (off the controller's critical path)
        self.defer_rest = False
        self._rest_due = False  # publish_rest() has streams to send

        # the stream table (a personality replaces or adds rows: self._set_streams)
        self._set_streams(self.STREAM_TABLE)
        intervals = {s.name: s.default_interval_us for s in self.stream_table}
        for name, iv in (stream_intervals_us or {}).items():
            if name in intervals:  # a personality may have no such stream
                intervals[name] = iv
        intervals["STATE"] = dt_us if lockstep else max(1, round(1e6 / state_rate_hz))
        self.sensors = SENSORS
        if self.rig is not None:  # encoders only: no IMU; the state no fresher than a sample
            del intervals["HIGHRES_IMU"]
            intervals["STATE"] = max(intervals["STATE"], round(sample_us))
            self.sensors = RIG_SENSORS
        self.default_intervals_us = intervals  # stream name -> default interval [us], -1 off
        # stream name -> its schedule (SET_MESSAGE_INTERVAL in sim.service.commands sets them)
        self.schedules = {name: Schedule(iv) for name, iv in intervals.items()}
        # the position within the state: on its own schedule (None: with every state); the
        # sim time it was last included, so a re-sent state of that time includes it again
        self.position_rate_hz = position_rate_hz
        self._position = (
            None if position_rate_hz is None else Schedule(round(1e6 / position_rate_hz))
        )
        self._position_t_us = -1
        self._position_msg: Message | None = None  # the last LOCAL_POSITION_NED sent first

    @classmethod
    def plant_substeps(cls, dt_us: int) -> int:
        """Physics sub-steps per step of dt_us [us]: of at most MAX_SUBSTEP_US (1 ms)."""
        return -(-dt_us // MAX_SUBSTEP_US)

    def _set_streams(self, table: Sequence[streams.Stream]) -> None:
        """The vehicle's stream table, in publication order (the state streams first)."""
        self.stream_table = tuple(table)
        # the generic table: the module's own dict (what patches it reaches the vehicle)
        generic = self.stream_table == STREAMS
        self.streams_by_name = (
            streams.STREAM_BY_NAME if generic else {s.name: s for s in self.stream_table}
        )
        self.stream_of_message_id = {
            mid: s.name for s in self.stream_table for mid in s.message_ids
        }
        self.stream_order = tuple(s.name for s in self.stream_table)
        self.state_streams = tuple(s.name for s in self.stream_table if s.carries_state)
        self.other_streams = tuple(s.name for s in self.stream_table if not s.carries_state)
        self.message_handlers: dict[str, Handler] = _MESSAGE_HANDLERS
        self.commands = COMMANDS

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
    def error_count(self) -> int:
        """The error counters' sum (SYS_STATUS errors_comm)."""
        return self.stats.errors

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
        name = self.stream_of_message_id.get(message_id)
        return None if name not in self.schedules else self.schedules[name].interval_us

    def measured_state(self) -> VehicleState:
        """What the vehicle reports as its state: the true state, or for an emulated rig its
        encoder measurement (the sample of the current period; Omega_B NaN, no sensor)."""
        if self.rig is None:
            return self.plant.state()
        y = self.rig.measurement(self.t_s)
        return replace(y.as_vehicle_state(), t_s=self.t_s)

    def specific_force_frd(self) -> tuple[float, float, float]:
        """Accelerometer reading [m/s^2] in FRD: R(q_GB)^T (vdot_G + g e3), vdot_G = 0 at
        rest on the ground."""
        return streams.specific_force_frd(self.plant, self._g)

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
        handler = self.message_handlers.get(msg.get_type())
        return [] if handler is None else handler(self, msg, wall_s)

    def idle(self, wall_s: float) -> list[Message]:
        """Lockstep, while waiting: the state again every 0.1 s, a HEARTBEAT every 1 s of
        wall time. Real time: nothing (the watchdog runs in :meth:`step`)."""
        if not self.lockstep or not self._started:
            return []
        out: list[Message] = []
        if wall_s - self._last_state_wall >= self.resend_after_s():
            out += self._resend_state(wall_s)
        if wall_s - self._last_hb_wall >= HEARTBEAT_WALL_S:
            out += self.emit("HEARTBEAT", wall_s)
        return out

    def next_wall_event(self) -> float:
        """Wall time [s] at which :meth:`idle` next has something to send (inf: never)."""
        if not self.lockstep:
            return math.inf
        return min(
            self._last_state_wall + self.resend_after_s(), self._last_hb_wall + HEARTBEAT_WALL_S
        )

    def resend_after_s(self) -> float:
        """Lockstep: wall time [s] from the last sending of the state to its next re-send:
        the round trip's timeout (SRTT + 4 RTTVAR in [RESEND_MIN_S, RESEND_WALL_S];
        RESEND_WALL_S before the first sample), doubled per re-send of this t_k after the
        first RESEND_FLAT, at most RESEND_WALL_S."""
        timeout = self.round_trip.timeout(RESEND_MIN_S, RESEND_WALL_S)
        doublings = min(max(0, self._resends + 1 - RESEND_FLAT), RESEND_BACKOFF_MAX)
        return min(RESEND_WALL_S, timeout * 2.0**doublings)

    def announce(self, wall_s: float) -> list[Message]:
        """For a newly seen peer: a HEARTBEAT, the power source (BATTERY_STATUS, so that it is
        known before time runs) and, in lockstep, the current state at once."""
        out = self.emit("HEARTBEAT", wall_s)
        if "BATTERY_STATUS" in self.streams_by_name:
            out += self.emit("BATTERY_STATUS", wall_s)
        if self.lockstep and self._started:
            out += self._resend_state(wall_s)
        return out

    def position_due(self) -> bool:
        """Whether the state at the current sim time carries LOCAL_POSITION_NED: always
        without a position rate; else when its schedule is due on sim time, and again for a
        re-sent state of that time (lockstep: a re-send repeats the sample)."""
        if self._position is None or self.t_us == self._position_t_us:
            return True
        if self._position.due(self.t_us):
            self._position_t_us = self.t_us
            return True
        return False

    def link_flows(self) -> list[Flow]:
        """What this vehicle sends on its link at the default intervals [B/s each]: the
        state (vehicle_link.state_flows: representative frames) and, as an upper bound,
        every other stream on and the TIMESYNC answers (10 Hz) untrimmed."""
        state_hz = 1e6 / self.default_intervals_us["STATE"]
        flows = state_flows(state_hz, self.position_rate_hz or state_hz)
        timesync = [self.enc.timesync_encode(1, 1)]
        for name, iv in self.default_intervals_us.items():
            stream = self.streams_by_name[name]
            if name == "STATE" or iv <= 0:
                continue
            rate_hz = state_hz if stream.carries_state else 1e6 / iv
            msgs = stream.encode(self)
            flows += [Flow(name, full_frame_bytes(m), rate_hz) for m in msgs]
        flows += [Flow("TIMESYNC", full_frame_bytes(m), 10.0) for m in timesync]
        return flows

    # ------------------------------------------------------------------ received messages

    def _on_rotor_message(self, msg: Message, wall_s: float) -> list[Message]:
        """HIL_ACTUATOR_CONTROLS or ACTUATOR_OUTPUT_STATUS (any target) or
        SET_ACTUATOR_CONTROL_TARGET (addressed)."""
        if msg.get_type() == "SET_ACTUATOR_CONTROL_TARGET" and not self._for_me(msg):
            return []
        cmd = decode_rotor_commands(msg, self.nr)
        if cmd is None:
            return []
        return self._on_rotor_command(cmd, wall_s)

    def _on_command_message(self, msg: Message, wall_s: float) -> list[Message]:
        """COMMAND_LONG / COMMAND_INT addressed to this vehicle (or broadcast)."""
        if not self._for_me(msg):
            return []
        handler = self.commands.get(msg.command)
        if handler is None:
            return [ack(self, msg, mavlink.MAV_RESULT_UNSUPPORTED)]
        return handler(self, msg, wall_s)

    def _on_timesync(self, msg: Message, wall_s: float) -> list[Message]:
        """A TIMESYNC request (tc1 == 0) is answered with tc1 = sim time [ns] (>= 1)."""
        if msg.tc1 != 0:
            return []
        return [self.enc.timesync_encode(max(1, self.t_us * 1000), msg.ts1)]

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
            if self._resends == 0:  # Karn's rule: only a state sent once gives a sample
                self.round_trip.add(wall_s - self._state_wall)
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
        self.stats.commands_armed += cmd.armed
        if self._armed and not cmd.armed:
            self.stats.disarms += 1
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

    # ------------------------------------------------------------------ addressing, failures

    def _for_me(self, msg: Message) -> bool:
        ts, tc = msg.target_system, msg.target_component
        return ts in (0, self.sysid) and tc in (0, self.compid)

    def fail_rotor(self, index: int, thrust_N: float | None = 0.0) -> None:
        """Rotor `index` (1-based, as MAVLink numbers motors) stuck at thrust_N [N] (None:
        at its current thrust), whatever it is commanded; ValueError if not possible."""
        if self.rig is not None:
            raise ValueError("the emulated rig has no rotor-failure model")
        if not 1 <= index <= self.nr:
            raise ValueError(f"rotor {index} does not exist (1..{self.nr})")
        f = self.plant.thrusts_N[index - 1] if thrust_N is None else float(thrust_N)
        self.plant.fail_rotor(index - 1, "stuck", thrust_N=f)

    # ------------------------------------------------------------------ physics + streams

    def _advance(self, wall_s: float) -> list[Message]:
        out: list[Message] = []
        while self._failures and self._failures[0][0] <= self.t_us:
            _, i, f = self._failures.pop(0)
            self.fail_rotor(i, f)
            text = f"rotor {i} failed: stuck at {self.plant.failed_rotors[i - 1]:.2f} N"
            out.append(self._statustext(mavlink.MAV_SEVERITY_CRITICAL, text))
        self._integrate()
        if self.battery is not None:  # the load of the step's end rotor speeds, over dt
            power = electrical_power_W(self.battery.pack, self.airframe.actuator, self._speeds())
            self.battery.step(power, self.dt_s)
        self._k += 1
        self.stats.steps = self._k
        if self.trace is not None:
            self._trace_row()
        return out + self._publish(wall_s)

    def _integrate(self) -> None:
        """One step of dt_s of the plant under the rotor commands being applied."""
        self.plant.advance(self.rotor_commands, self.dt_s)

    def _speeds(self) -> tuple[float, ...]:
        """The rotor speeds w_i [rad/s] now (the plant's rotor states, SPEED model)."""
        return self.plant.rotor_states

    def _trace_row(self) -> None:
        x = self.plant.state()
        values = (self.t_s, *x.r_G, *x.v_G, *x.q_GB, *x.Omega_B, *self.plant.thrusts_N)
        values += tuple(self.rotor_commands)
        self.trace.write(",".join(map(repr, values)) + "\n")  # repr: exact round trip

    def _publish(self, wall_s: float) -> list[Message]:
        """The streams due now. With defer_rest (lockstep) only the state (STATE_STREAMS)
        is returned; the others wait for publish_rest(), so that the state, which the
        controller waits for, goes out before they are even built."""
        defer = self.defer_rest and self.lockstep
        self._rest_due = defer
        self._state_wall, self._resends = wall_s, 0  # a new t_k (lockstep: first sent now)
        return self._emit_due(self.state_streams if defer else self.stream_order, wall_s)

    def publish_rest(self, wall_s: float) -> list[Message]:
        """defer_rest: the other streams due at the step just published (after the state was
        sent; nothing if no step was published since the last call). Messages from one
        socket arrive in order, so the controller still reads them before the next state."""
        if not self._rest_due:
            return []
        self._rest_due = False
        return self._emit_due(self.other_streams, wall_s)

    def _emit_due(self, names: tuple[str, ...], wall_s: float) -> list[Message]:
        """The messages of those of the streams `names` that are due at the current time."""
        t_us = self.t_us
        out: list[Message] = []
        for name in names:
            sched = self.schedules.get(name)  # the rig has no HIGHRES_IMU
            if sched is not None and sched.due(t_us):
                out += self.emit(name, wall_s)
        return out

    def emit(self, name: str, wall_s: float) -> list[Message]:
        """The message(s) of one stream at the current sim time (its encoder in the table);
        notes the wall time of the last state and heartbeat sent (lockstep re-sends)."""
        stream = self.streams_by_name[name]
        if stream.carries_state:
            self._last_state_wall = wall_s
        elif name == "HEARTBEAT":
            self._last_hb_wall = wall_s
        out = stream.encode(self)
        if name == "STATE" and out[0].get_type() == "LOCAL_POSITION_NED":  # sent first
            self._position_msg = out[0]
        return out

    def _resend_state(self, wall_s: float) -> list[Message]:
        """Lockstep: the state of t_k sent again (counted; the re-send timeout backs off)."""
        self._resends += 1
        self.stats.state_resends += 1
        out = self._state_messages(wall_s)
        if self._position_msg is not None and out[0].get_type() != "LOCAL_POSITION_NED":
            # between position samples: the last one again, unchanged (a new controller has
            # none to hold; the one holding it gets the same values: the same sample)
            out.insert(0, self._position_msg)
        return out

    def _state_messages(self, wall_s: float) -> list[Message]:
        """The state at t_k: the pair, plus HIL_STATE_QUATERNION if that stream is on."""
        out = self.emit("STATE", wall_s)
        if self.schedules["HIL_STATE_QUATERNION"].interval_us > 0:
            out += self.emit("HIL_STATE_QUATERNION", wall_s)
        return out

    def _statustext(self, severity: int, text: str) -> Message:
        return self.enc.statustext_encode(severity, text[:50].encode())


Handler = Callable[[SimVehicle, Message, float], list[Message]]
# received message type -> handler (anything else is ignored)
_MESSAGE_HANDLERS: dict[str, Handler] = {
    "HIL_ACTUATOR_CONTROLS": SimVehicle._on_rotor_message,
    "ACTUATOR_OUTPUT_STATUS": SimVehicle._on_rotor_message,  # the serial link's command
    "SET_ACTUATOR_CONTROL_TARGET": SimVehicle._on_rotor_message,
    "COMMAND_LONG": SimVehicle._on_command_message,
    "COMMAND_INT": SimVehicle._on_command_message,
    "TIMESYNC": SimVehicle._on_timesync,
}
