"""The controller process's logic without I/O: :class:`ControllerApp`, messages and a time in,
messages out (as the simulator's ``SimVehicle``).

The app decides everything; it opens no socket, reads no clock and never sleeps. Every
entry point takes ``now`` [s], the caller's monotonic wall clock (link timeout, GCS
failsafes, telemetry, rate limits); control instants in lockstep are vehicle time (the
state's t_s). It returns pymavlink message objects, which the caller packs with its own
links (mavctl.service.runner does it over pymavlink connections).

Vehicle side (mavctl.link.vehicle_link): ATTITUDE_QUATERNION + LOCAL_POSITION_NED (or
HIL_STATE_QUATERNION) are assembled into a state, checked (mavctl.service.state_check), their
rates estimated when not measured (mavctl.service.rate_estimator); ACTUATOR_OUTPUT_STATUS feeds
the rotor-failure detector (mavctl.service.faults), HEARTBEAT says whether the vehicle is armed,
STATUSTEXT is forwarded to the GCS. Out: HIL_ACTUATOR_CONTROLS (a serial link: the compact
ACTUATOR_OUTPUT_STATUS, vehicle_link.SERIAL), a HEARTBEAT each second.
- The link's round trip is measured continuously with TIMESYNC (mavctl.link.round_trip, on
  `now`, wall time also in lockstep): `timesync.rtt`, in --stats-json (`vehicle_rtt_ms`) and
  the exit summary, and told to the GCS once per link-up ("Vehicle link: RTT x.x ms").
- Latency (real time): the hierarchy flies the state predicted to the instant its command
  will act, tau = SRTT + the sample's age here (`delay_s`, mavctl.core.predictor), and every
  command is stamped with that instant: the rotor-failure detector compares each output
  report with the command acting at the report's time_usec. One-way latency (SRTT / 2) over
  the interface's LATENCY_MAX_S: STATUSTEXT WARNING and Hold (`_check_latency`). A sample
  older than the last one (reordered on the way) is dropped, counted in `late_states`.
- A report with every rotor stopped at once while they should turn is the vehicle's cut
  (its watchdog, after a stall or a link cut), not failures (mavctl.service.faults): told
  to the GCS once, counted in `rotor_cuts`; the armed commands that follow restart them.
- Lockstep: every state sample t_k is answered with a command for t_k; the hierarchy runs
  when t_k reaches the next control instant (the attitude period), otherwise the held
  command is sent again. A re-sent sample (same t_k) gets the same command, never a second
  controller step. Real time: `control(now)` runs one step on the latest sample.
- The autopilot (mavctl.autopilot.commander) runs at the position rate: the position loop
  is the only reader of its setpoint.
- A rejected sample (`_bad_sample`) is not flown on: in lockstep the last valid state is
  held, and after STATE_HOLD_S of vehicle time without a valid one the flight is terminated;
  in real time it counts as not received (after the link timeout: the link-loss reaction).
- A controller step that raises or gives non-finite thrusts holds the last command; one
  failing for STEP_FAIL_S of loop time (vehicle time in lockstep, `now` in real time)
  terminates the flight, in both modes: a controller that cannot compute cannot land either,
  and the link-loss reaction would leave the held command on the rotors until the vehicle's
  watchdog. STATUSTEXT CRITICAL at the first failure, EMERGENCY at the termination; at most
  one traceback logged per STEP_FAIL_LOG_S, with the count of failures since.
- Restarts and reboots (mavctl.service.takeover): no rotor command at all until the
  vehicle's armed and landed states are known (asked for with REQUEST_MESSAGE, at most
  TAKEOVER_WAIT_S); an armed or airborne vehicle is taken over in Hold; a vehicle whose
  time went back and that is disarmed and landed rebooted: disarm, a new arm is needed.
- No state for the link timeout (wall clock): STATUSTEXT, no rotor commands from stale data
  (the vehicle's own watchdog cuts the rotors); control resumes when samples come back.

GCS side: the Autopilot (modes, commands, missions, parameters, failsafes, telemetry), behind
the injected guard (signing and the --gcs-sysid filter, mavctl.link.security.GcsGuard).
Parameter changes (`_param_changed`): ATT_/POS_/LOOP_ rebuild the FlightController (LOOP_
refused while armed; failed rotors stay failed; a new attitude period rebuilds the rate
estimator), the others reach the autopilot.

Counters (`counters`, all declared in COUNTERS; ERROR_COUNTERS must stay 0 in a healthy
flight), written by ``mavctl run --stats-json``. The allocation statuses are counted by the
enum (`allocation_<status>`), so a new status is counted without code here.
"""

from __future__ import annotations

import logging
import math
from collections.abc import Callable, Iterable
from dataclasses import replace
from typing import Any, NamedTuple

from mavctl.autopilot.commander import PARAM_ENCODING, Autopilot
from mavctl.autopilot.param_protocol import ParameterServer, ParamRejected
from mavctl.autopilot.px4_facts import px4_facts
from mavctl.autopilot.px4_modes import Mode
from mavctl.core.allocator2 import AllocationStatus
from mavctl.core.attitude_setpoint import AttitudeSetpointLaw
from mavctl.core.config import Airframe, Gains, RateSource
from mavctl.core.controller import FlightController, Law
from mavctl.core.predictor import StatePredictor
from mavctl.core.so3 import heading_of
from mavctl.core.state import Setpoint, VehicleState
from mavctl.link.battery import read_battery_status
from mavctl.link.dialect import mavlink
from mavctl.link.geodesy import Home
from mavctl.link.round_trip import TimesyncClient
from mavctl.link.vehicle_link import (
    DATAGRAM,
    AttitudeTarget,
    LinkProfile,
    StateAssembler,
    attitude_target_message,
    rotor_command_message,
)
from mavctl.service.companion import Companion
from mavctl.service.faults import DetectorSettings, RotorFailureDetector, thrust_from_output
from mavctl.service.loop_stats import LoopStats
from mavctl.service.rate_estimator import rate_estimator_for
from mavctl.service.state_check import StateChecker
from mavctl.service.takeover import (
    REBOOT_TIME_BACK_S,
    REQUESTED_MESSAGES,
    STATE_REQUEST_S,
    Takeover,
    VehicleReport,
    reboot_decision,
    start_decision,
)

log = logging.getLogger("mavctl.run")

SYS_ID = 1
COMP_ID = mavlink.MAV_COMP_ID_AUTOPILOT1
VEHICLE_SIDE_COMP_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
STATE_HOLD_S = 0.5  # lockstep: fly on the last valid state this long, then terminate [s]
LOCKSTEP_STEP_MAX_S = 0.1  # lockstep: the largest step of the vehicle between two samples [s]
STEP_FAIL_S = 0.05  # a controller step failing this long terminates the flight [s]
STEP_FAIL_LOG_S = 1.0  # at most one traceback (and STATUSTEXT) per this wall time [s]
VEHICLE_HEARTBEAT_S = 1.0  # HEARTBEAT to the vehicle every this wall time [s]
STALL_S = 0.2  # vehicle time not moving for this wall time: telemetry says stalled [s]
# the largest one-way latency of the vehicle link flown within the README's bounds, per
# vehicle interface (rotors: the sweep of tests/test_latency.py, the predictor's horizon;
# attitude: the demo square through the PX4 personality, tests/test_attitude_flight.py);
# beyond it: STATUSTEXT WARNING and Hold [s]
LATENCY_MAX_S = {"rotors": 0.04, "attitude": 0.075}
LATENCY_OK_FRACTION = 0.8  # the warning clears below this fraction of LATENCY_MAX_S

VEHICLE_INTERFACES = ("rotors", "attitude")  # --vehicle-interface
ALLOCATION_COUNTERS = {s: f"allocation_{s.value}" for s in AllocationStatus}
# allocation statuses that are failures, not limits (saturation and its fallback are limits)
_ALLOCATION_FAILURES = ("invalid_demand", "solver_failed")

COUNTERS: dict[str, str] = {
    "vehicle_msgs": "messages from the vehicle",
    "gcs_msgs": "messages from the GCS handed to the autopilot",
    "bad_msgs": "malformed input (BAD_DATA, receive errors), either link",
    "bad_states": "vehicle state samples rejected (not finite, implausible)",
    "late_states": "vehicle state samples older than the last one (reordered): dropped",
    "bad_battery": "vehicle BATTERY_STATUS with an out-of-range field (read as unknown)",
    "bad_outputs": "controller steps that raised or gave non-finite thrusts (held)",
    "step_failure_terminations": "flights terminated by a step failure lasting STEP_FAIL_S",
    "gcs_handler_errors": "GCS messages whose handling raised",
    "unsendable_msgs": "messages that could not be packed and sent",
    "gcs_drain_capped": "GCS receive turns that stopped at the per-turn message bound",
    "rotor_failures": "rotors declared failed",
    "rotor_cuts": "times the vehicle stopped every rotor at once (its watchdog): no failure",
    "link_losses": "vehicle link losses",
    "latency_warnings": "times the link's one-way latency (RTT / 2) went over its maximum",
    # signing and --gcs-sysid (mavctl.link.security.GcsGuard / enable_signing)
    "unsigned_rejected": "unsigned packets dropped (signing on)",
    "badsig_rejected": "packets with a wrong signature dropped",
    "replay_rejected": "replayed signed packets dropped",
    "unsigned_accepted": "unsigned RADIO_STATUS accepted (signing on)",
    "sysid_rejected": "writes from a system id not in --gcs-sysid",
    "sysid_heartbeats_ignored": "GCS heartbeats from a system id not in --gcs-sysid",
    **{k: f"CA2 steps with status {s.value}" for s, k in ALLOCATION_COUNTERS.items()},
}
ERROR_COUNTERS: tuple[str, ...] = (
    "bad_msgs",
    "bad_outputs",
    "step_failure_terminations",
    "gcs_handler_errors",
    "unsendable_msgs",
    *(k for s, k in ALLOCATION_COUNTERS.items() if s.value in _ALLOCATION_FAILURES),
)


class Out(NamedTuple):
    """Messages to send: to the vehicle link and to the GCS link, each in order."""

    vehicle: list
    gcs: list


GuardFactory = Callable[[Any, dict], Any]  # (encoder, counters) -> object with screen(msg)


def rotor_command(
    enc, t_s: float, controls, armed: bool, lockstep: bool, kind: str = DATAGRAM.command
):
    """The rotor command `kind` (HIL_ACTUATOR_CONTROLS, or the serial link's compact
    ACTUATOR_OUTPUT_STATUS) answering the state at t_s [s]; controls in [0, 1]
    (mavctl.link.vehicle_link's protocol)."""
    return rotor_command_message(enc, int(round(t_s * 1e6)), controls, armed, lockstep, kind)


class ControllerApp:
    """The FlightController between a vehicle and a GCS, without I/O (module docstring).

    Lockstep: `vehicle_messages(msgs, now)` answers every state sample. Real time:
    `control(now)` once per attitude period (when `can_control`). Both: `gcs_messages(msgs,
    now)` for what the GCS sent, `vehicle_heartbeat(now)` and `tick(now)` every loop turn.
    `timer` (e.g. time.perf_counter) times the lockstep steps for `stats`; None: not timed.
    `guard(enc, counters)` builds the GCS-side screen (None: every GCS message accepted);
    `on_gcs_accepted(msg)` sees every GCS message that passed it (the runner's .tlog).
    """

    def __init__(
        self,
        airframe: Airframe,
        gains: Gains,
        law: Law | str,
        lockstep: bool,
        home: Home,
        *,
        gcs_rate_hz: float = 20.0,
        link_timeout_s: float = 0.5,
        params: ParameterServer | None = None,
        guard: GuardFactory | None = None,
        timer: Callable[[], float] | None = None,
        on_gcs_accepted: Callable[[Any], None] | None = None,
        vehicle_interface: str = "rotors",
        vehicle_profile: LinkProfile = DATAGRAM,
    ) -> None:
        if vehicle_interface not in VEHICLE_INTERFACES:
            raise ValueError(f"vehicle interface must be one of {VEHICLE_INTERFACES}")
        self.airframe = airframe
        self.vehicle_profile = vehicle_profile
        self.act = airframe.actuator
        self.law = law
        self.ctl = FlightController(airframe, gains, law)
        self.period_s = self.ctl.attitude_period_s
        # the attitude interface (mavctl.service.companion): PC + CA1 only, at the position
        # rate, to an autopilot's own attitude loops; None: rotor commands (the hierarchy)
        self.attitude_law: AttitudeSetpointLaw | None = None
        self.companion: Companion | None = None
        self._attitude_cmd: AttitudeTarget | None = None
        self._companion_texts: list = []
        if vehicle_interface == "attitude":
            self.attitude_law = AttitudeSetpointLaw(airframe, gains, law=law)
            self.period_s = self.attitude_law.period_s
        self.lockstep = lockstep
        self.home = home
        self.link_timeout_s = link_timeout_s
        self.params = params or ParameterServer(
            gains, None, SYS_ID, COMP_ID, encoding=PARAM_ENCODING
        )
        self.params.on_change = self._param_changed
        for name, value in px4_facts(airframe).items():  # SYS_AUTOSTART (qgc)
            self.params.set_fact(name, value)
        self.autopilot = Autopilot(airframe.nr, home, self.params, SYS_ID, COMP_ID)
        self.autopilot.set_state_rate(gcs_rate_hz)
        self.vehicle_enc = mavlink.MAVLink(None, SYS_ID, VEHICLE_SIDE_COMP_ID)
        if self.attitude_law is not None:
            self.companion = Companion(self.vehicle_enc, gains.position_rate_hz)
        self.assembler = StateAssembler(home, hold_position=vehicle_profile.hold_position)
        # the airframe's [sensors]: always (no rate sensor, an encoder rig) or only for
        # samples without a rate (NaN fields); designed for the control period, as Quanser's
        # 500 Hz lab controllers do
        self.rate_estimator = rate_estimator_for(airframe, self.period_s)
        self.rates_from_attitude = airframe.sensors.rate_source is RateSource.ATTITUDE
        self.checker = StateChecker()
        # latency compensation (real time): the state at the instant the command will act,
        # and the commands stamped with that instant (also what the detector compares with)
        self.predictor = StatePredictor(airframe, self.period_s)
        # evidence on the reports' own timestamps (ACTUATOR_OUTPUT_STATUS.time_usec)
        self.detector = RotorFailureDetector(airframe.nr, DetectorSettings.for_airframe(airframe))
        self.stats = LoopStats(self.period_s, "vehicle time" if lockstep else "monotonic")
        self.counters: dict[str, int] = dict.fromkeys(COUNTERS, 0)
        self.guard = guard(self.autopilot.enc, self.counters) if guard is not None else None
        self._timer = timer
        self._on_gcs_accepted = on_gcs_accepted
        self._setpoint: Setpoint | None = None  # the autopilot's, at the position rate
        self._vehicle_armed: bool | None = None  # from the vehicle's HEARTBEAT
        self._landed_state: int | None = None  # from its EXTENDED_SYS_STATE (MAV_LANDED_STATE)
        self._vehicle_sysid = 0  # the vehicle's system id once heard (0: broadcast)
        # the takeover decision waited for (mavctl.service.takeover; None: settled): no
        # rotor command at all until it is taken
        self._pending: Callable[[VehicleReport, float], Takeover] | None = start_decision
        self._pending_since: float | None = None  # wall time the wait began
        self._request_next = 0.0  # wall time of the next REQUEST_MESSAGEs
        self._bad_text_wall = 0.0  # wall time before which no new "state rejected" text
        self._bad_battery_told = False  # "battery report out of range" said (once)
        self.state: VehicleState | None = None
        self._state_wall = -math.inf  # wall time of the last state sample
        self.link_ok = False
        self._ever_linked = False
        self._controls: tuple[float, ...] = (0.0,) * airframe.nr
        self._f_last: tuple[float, ...] | None = None
        self._answered_t_us = -1
        # the vehicle link's round trip (TIMESYNC, on `now`: wall time in both modes)
        self.timesync = TimesyncClient()
        self._rtt_told_at_losses: int | None = None  # link_losses when the RTT was told
        self.latency_high = False  # RTT / 2 over latency_max_s (until below the OK fraction)
        self.latency_max_s = LATENCY_MAX_S[vehicle_interface]
        self._answered_armed = False
        self._veh_hb_next = 0.0  # wall time of the next HEARTBEAT to the vehicle
        self._t_next_ctl = -math.inf
        self._last_t = math.nan
        self._t_moved_wall = 0.0
        self._fail_since: float | None = None  # loop time of the first failing step of a run
        self._fail_log_wall = -math.inf  # wall time before which no new traceback
        self._fails_unlogged = 0

    # ------------------------------------------------------------------ entry points
    @property
    def can_control(self) -> bool:
        """Real time: a step may run (the link is up, a state arrived, and the vehicle's
        armed and landed states were learnt: mavctl.service.takeover)."""
        return self.link_ok and self.state is not None and self._pending is None

    def vehicle_messages(self, msgs: Iterable, now: float) -> Out:
        """Process the vehicle's messages in arrival order; in lockstep the answers."""
        out = Out([], [])
        for msg in msgs:
            self._vehicle_message(msg, now, out)
        return out

    def control(self, now: float) -> Out:
        """Real time: one step of the hierarchy on the latest state, and its command."""
        out = Out([], [])
        if self.can_control:
            self._control(self.state, now, now, out.gcs, self.delay_s(now))
            cmd = self._command(self.state.t_s)
            if cmd is not None:
                out.vehicle.append(cmd)
        return out

    def delay_s(self, now: float) -> float:
        """Real time: the estimated delay [s] from the latest sample's instant to the one
        at which a command sent now acts: the link's smoothed round trip (TIMESYNC; 0 until
        measured) plus the time the sample has waited here. Lockstep: 0 (the vehicle waits
        for the command)."""
        if self.lockstep or self.state is None:
            return 0.0
        srtt = self.timesync.rtt.srtt_s
        return (srtt if math.isfinite(srtt) else 0.0) + max(0.0, now - self._state_wall)

    def gcs_messages(self, msgs: Iterable, now: float) -> list:
        """Process what the GCS sent; returns the replies."""
        out: list = []
        for msg in msgs:
            rejected = self.guard.screen(msg) if self.guard is not None else None
            if rejected is not None:  # bad signature, or not from a --gcs-sysid
                out += rejected
                continue
            if msg.get_type() == "BAD_DATA":
                self.counters["bad_msgs"] += 1
                continue
            if self._on_gcs_accepted is not None:
                self._on_gcs_accepted(msg)
            self.counters["gcs_msgs"] += 1
            was_armed = self.autopilot.armed
            try:
                out += self.autopilot.handle(msg, self.state, self.link_ok, now)
            except Exception:  # noqa: BLE001 - one bad message must not stop the autopilot
                log.exception("error handling %s from the GCS", msg.get_type())
                self.counters["gcs_handler_errors"] += 1
                continue
            if self.autopilot.armed and not was_armed:
                self.ctl.reset()
                self._t_next_ctl = -math.inf
                self._fail_since = None
        return out

    def vehicle_heartbeat(self, now: float) -> list:
        """A HEARTBEAT to the vehicle each second: lets a udpin vehicle learn our address;
        also keeps serial/TCP peers informed. While a takeover decision waits, the
        REQUEST_MESSAGEs for the vehicle's armed and landed states too."""
        requests = self._state_requests(now) + self._companion_requests(now)
        if now < self._veh_hb_next:
            return requests
        self._veh_hb_next = now + VEHICLE_HEARTBEAT_S
        return [
            self.vehicle_enc.heartbeat_encode(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
            ),
            *requests,
        ]

    def vehicle_timesync(self, now: float) -> list:
        """A TIMESYNC request to the vehicle every TIMESYNC_PERIOD_S (tc1 = 0, ts1 = `now`
        [ns]): the round trip is measured continuously (`timesync.rtt`)."""
        ts1 = self.timesync.request(now)
        return [] if ts1 is None else [self.vehicle_enc.timesync_encode(0, ts1)]

    def tick(self, now: float) -> list:
        """Every loop turn: the link check, protocol housekeeping, the telemetry due."""
        out: list = []
        if self.link_ok and now - self._state_wall > self.link_timeout_s:
            self.link_ok = False
            self.counters["link_losses"] += 1
            out.append(self._text(mavlink.MAV_SEVERITY_CRITICAL, "Vehicle link lost"))
        if self.state is not None and self.state.t_s != self._last_t:
            self._last_t = self.state.t_s
            self._t_moved_wall = now
        stalled = now - self._t_moved_wall > STALL_S
        out += self._check_latency(now)
        out, self._companion_texts = out + self._companion_texts, []
        out += self.autopilot.tick(now)
        out += self.autopilot.telemetry(self.state, now, stalled, self._controls, self.link_ok)
        return out

    def _check_latency(self, now: float) -> list:
        """The link's one-way latency (smoothed RTT / 2) over the interface's LATENCY_MAX_S:
        STATUSTEXT WARNING, logged, an armed vehicle switched to Hold (AUTO.LOITER: no new setpoints
        flown on a prediction this long), and no rotor declared failed meanwhile (which
        command acted when is no longer known well enough: a quad would land on a false
        declaration); told again once it is back below LATENCY_OK_FRACTION of it (the mode
        stays, as after PX4's failsafes)."""
        srtt = self.timesync.rtt.srtt_s
        if not math.isfinite(srtt):
            return []
        one_way = srtt / 2.0
        if not self.latency_high and one_way > self.latency_max_s:
            self.latency_high = True
            self.counters["latency_warnings"] += 1
            limit_ms = self.latency_max_s * 1e3
            text = f"Link latency {one_way * 1e3:.0f} ms > {limit_ms:.0f} ms: holding"
            log.warning(text)
            if self.autopilot.armed and self.state is not None:
                if self.autopilot.mode is not Mode.AUTO_LOITER:
                    self.autopilot.set_mode(Mode.AUTO_LOITER, self.state, now)
            return [self._text(mavlink.MAV_SEVERITY_WARNING, text)]
        if self.latency_high and one_way < LATENCY_OK_FRACTION * self.latency_max_s:
            self.latency_high = False
            text = f"Link latency back to {one_way * 1e3:.0f} ms"
            log.info(text)
            return [self._text(mavlink.MAV_SEVERITY_NOTICE, text)]
        return []

    # ------------------------------------------------------------------ control
    def _command(self, t_s: float):
        if self.attitude_law is not None:
            return self._attitude_command(t_s)
        return rotor_command(
            self.vehicle_enc,
            t_s,
            self._controls,
            self.autopilot.armed,
            self.lockstep,
            self.vehicle_profile.command,
        )

    def _attitude_command(self, t_s: float):
        """SET_ATTITUDE_TARGET answering the state at t_s [s]: the law's output while armed,
        else level at the vehicle's heading with thrust 0 (the stream PX4 needs before
        OFFBOARD); None once the vehicle left our control (a pilot, a failsafe)."""
        if self.companion.gave_up:
            return None
        cmd = self._attitude_cmd
        if cmd is None or not self.autopilot.armed:
            psi = heading_of(self.state.q_GB) if self.state is not None else 0.0
            level = (math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2))
            cmd = AttitudeTarget(0, level, (0.0, 0.0, 0.0), 0.0)
        cmd = self.companion.adapt(cmd._replace(t_ms=int(round(t_s * 1e3))))
        sysid = self.companion.vehicle_sysid
        return attitude_target_message(self.vehicle_enc, sysid, 1, cmd)

    def _companion_requests(self, now: float) -> list:
        """The attitude interface's requests to the autopilot (mavctl.service.companion);
        a vehicle that left our control disarms our side, with a STATUSTEXT."""
        if self.companion is None:
            return []
        out, left = self.companion.update(self.autopilot.armed, now)
        for text in self.companion.notices:
            self._companion_texts.append(self._text(mavlink.MAV_SEVERITY_NOTICE, text))
        self.companion.notices.clear()
        if left:
            self.autopilot.terminate()
            self._attitude_cmd = None
            text = f"{self.companion.face.name} left OFFBOARD: mavctl stopped commanding"
            self._companion_texts.append(self._text(mavlink.MAV_SEVERITY_CRITICAL, text))
        return out

    def _control(
        self, state: VehicleState, t_loop: float, now: float, gcs: list, tau_s: float = 0.0
    ) -> None:
        """Run the hierarchy on `state` (if armed) and store the normalised rotor commands.
        t_loop: the loop's clock [s] (vehicle time in lockstep, `now` in real time); tau_s:
        the delay [s] until the command acts (`delay_s`): the hierarchy flies the state
        predicted that far ahead (mavctl.core.predictor), and the command is stamped with
        the vehicle time t_s + tau_s at which it acts."""
        # the autopilot (modes, navigator, failsafes) runs at the position rate: the
        # position loop is the only reader of its setpoint
        if self.ctl.position_due or self._setpoint is None or not self.autopilot.armed:
            self._setpoint, msgs = self.autopilot.update(state, now)
            gcs += msgs
        setpoint = self._setpoint
        if self.attitude_law is not None:
            self._control_attitude(state, setpoint)
            return
        acts_at = state.t_s + tau_s
        if setpoint is None or not self.autopilot.armed:
            self._controls = (0.0,) * self.airframe.nr
            self._f_last = None
            self._fail_since = None
            self.predictor.record(acts_at, (0.0,) * self.airframe.nr)  # stopped: 0 N
            return
        self.predictor.observe(state.t_s)
        try:
            out = self.ctl.step(self.predictor.predict(state, tau_s), setpoint)
        except Exception:  # noqa: BLE001 - held, then terminated if it persists
            self._step_failed(t_loop, now, gcs, "raised", traceback=True)
            return
        if not all(math.isfinite(f) for f in out.f):  # never NaN to the rotors: hold
            self._step_failed(t_loop, now, gcs, "gave non-finite thrusts", traceback=False)
            return
        self.counters[ALLOCATION_COUNTERS[out.allocation.status]] += 1
        self._fail_since = None
        self._f_last = out.f
        self._controls = tuple(self.act.control_for_thrust(f) for f in out.f)
        self.predictor.record(acts_at, out.f)

    def _control_attitude(self, state: VehicleState, setpoint: Setpoint | None) -> None:
        """The attitude interface: PC + CA1 (mavctl.core.attitude_setpoint) once per position
        period, with the autopilot's hover thrust once it reported it."""
        if setpoint is None or not self.autopilot.armed:
            self._attitude_cmd = None
            self.attitude_law.reset()
            return
        if self.companion.t_hover is not None:
            self.attitude_law.t_hover = self.companion.t_hover
        sp = self.attitude_law.step(state, setpoint)
        self._attitude_cmd = AttitudeTarget(0, sp.q_GB, sp.Omega_B, sp.thrust)

    def _step_failed(self, t_loop: float, now: float, gcs: list, what: str, traceback: bool):
        """A failed step: the last command is held; STEP_FAIL_S of failures terminate."""
        self.counters["bad_outputs"] += 1
        self._fails_unlogged += 1
        if self._fail_since is None:
            self._fail_since = t_loop
        if now >= self._fail_log_wall:  # rate-limited: one report per STEP_FAIL_LOG_S
            self._fail_log_wall = now + STEP_FAIL_LOG_S
            n, self._fails_unlogged = self._fails_unlogged, 0
            text = f"controller step {what} ({n} failed steps since the last report)"
            log.error(text, exc_info=traceback)
            gcs.append(self._text(mavlink.MAV_SEVERITY_CRITICAL, "Controller step failed"))
        failing_s = t_loop - self._fail_since
        if failing_s + 1e-9 >= STEP_FAIL_S:
            self.autopilot.terminate()
            self.counters["step_failure_terminations"] += 1
            self._fail_since = None
            self._controls = (0.0,) * self.airframe.nr
            self._f_last = None
            text = f"Controller failing for {failing_s:.2f} s: flight terminated"
            gcs.append(self._text(mavlink.MAV_SEVERITY_EMERGENCY, text))

    def _on_state_lockstep(self, state: VehicleState, now: float, out: Out) -> None:
        t_us = int(round(state.t_s * 1e6))
        # a re-sent sample gets the same answer, unless arming changed since (the vehicle
        # waits at t = 0 for the first armed command)
        if t_us != self._answered_t_us or self.autopilot.armed != self._answered_armed:
            if state.t_s + 1e-9 >= self._t_next_ctl or state.t_s < self._t_next_ctl - 2 * (
                self.period_s
            ):  # due, or vehicle time went back (vehicle restarted): resync
                start = self._timer() if self._timer else 0.0
                self._control(state, state.t_s, now, out.gcs)
                self.stats.record(state.t_s, self._timer() - start if self._timer else 0.0)
                self._t_next_ctl = (
                    self._t_next_ctl + self.period_s
                    if state.t_s < self._t_next_ctl + self.period_s
                    else state.t_s + self.period_s
                )
            self._answered_t_us = t_us
            self._answered_armed = self.autopilot.armed
        cmd = self._command(state.t_s)
        if cmd is not None:
            out.vehicle.append(cmd)

    # ------------------------------------------------------------------ vehicle side
    def _vehicle_message(self, msg, now: float, out: Out) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            self.counters["bad_msgs"] += 1
            return
        self.counters["vehicle_msgs"] += 1
        if kind == "STATUSTEXT":
            text = msg.text if isinstance(msg.text, str) else msg.text.decode(errors="replace")
            out.gcs.append(self._text(msg.severity, f"vehicle: {text}"))
            return
        if kind == "ACTUATOR_OUTPUT_STATUS":
            if self.attitude_law is None:  # an autopilot's outputs are its own loops'
                self._rotor_outputs(msg, now, out.gcs)
            return
        if kind == "TIMESYNC":
            self._on_timesync(msg, now, out)
            return
        if kind == "HEARTBEAT":
            if msg.type != mavlink.MAV_TYPE_GCS:
                self._vehicle_armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                self._vehicle_sysid = msg.get_srcSystem()
                if self.companion is not None:
                    self.companion.on_heartbeat(msg)
            return
        if kind == "PARAM_VALUE":
            if self.companion is not None:
                self.companion.on_param(msg)
            return
        if self.companion is not None and kind in ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"):
            self.companion.on_state_message(msg.get_msgId())
        if kind == "EXTENDED_SYS_STATE":
            self._landed_state = msg.landed_state
            return
        if kind == "BATTERY_STATUS":
            self._on_battery(msg, now, out)
            return
        state = self.assembler.feed(msg)
        if state is None:
            if self.assembler.rejected is not None:  # a complete sample, not finite
                self._bad_sample(*self.assembler.rejected, now, out)
                self.assembler.rejected = None
            return
        if self.state is not None and 0.0 < self.state.t_s - state.t_s <= REBOOT_TIME_BACK_S:
            self.counters["late_states"] += 1  # reordered on the way: older than the flown one
            return
        reason = self.checker.check(state)
        if reason is not None:
            self._bad_sample(state.t_s, reason, now, out)
            return
        if self.rates_from_attitude or not self.assembler.rates_measured:
            state = replace(state, Omega_B=self.rate_estimator.update(state.t_s, state.q_GB))
        previous = self.state
        self.state = state
        self._state_wall = now
        if not self.link_ok:
            self._link_restored(out.gcs)
        self._check_clock(previous, state, now)
        self._settle_takeover(state, now, out.gcs)
        if self.lockstep and self._pending is None:
            self._on_state_lockstep(state, now, out)

    def _on_battery(self, msg, now: float, out: Out) -> None:
        """The vehicle's BATTERY_STATUS (battery 0; others ignored): checked
        (mavctl.link.battery), kept for the GCS streams and the low-battery failsafe. An
        out-of-range field is unknown (never acted on), counted in `bad_battery` and told
        to the GCS once."""
        if msg.id != 0:
            return
        report = read_battery_status(msg)
        if report.bad:
            self.counters["bad_battery"] += 1
            if not self._bad_battery_told:
                self._bad_battery_told = True
                text = "vehicle: battery report out of range, ignored"
                out.gcs.append(self._text(mavlink.MAV_SEVERITY_WARNING, text))
        self.autopilot.battery = report

    def _on_timesync(self, msg, now: float, out: Out) -> None:
        """The vehicle's TIMESYNC: an answer to our request adds a round trip [s of `now`];
        the first one after each link-up is told to the GCS (STATUSTEXT INFO "Vehicle link:
        RTT x.x ms"); a request from the vehicle is answered (tc1 = `now` [ns], ts1 echoed)."""
        got = self.timesync.answer(msg.tc1, msg.ts1, now)
        if got.reply_ts1 is not None:
            out.vehicle.append(
                self.vehicle_enc.timesync_encode(max(1, self.timesync.ns(now)), got.reply_ts1)
            )
        losses = self.counters["link_losses"]
        if got.rtt_s is None or not self.link_ok or self._rtt_told_at_losses == losses:
            return
        self._rtt_told_at_losses = losses
        text = f"Vehicle link: RTT {got.rtt_s * 1e3:.1f} ms"
        out.gcs.append(self._text(mavlink.MAV_SEVERITY_INFO, text))

    def _rotor_outputs(self, msg, now: float, gcs: list) -> None:
        """The vehicle's actual rotor outputs (ACTUATOR_OUTPUT_STATUS, normalised u / u_max,
        at its time_usec) against the thrusts commanded for that instant: the command the
        predictor's history says was acting at time_usec (sent with the sample it answered,
        stamped with the instant it acts), not the latest one (mavctl.service.faults). A
        rotor declared failed is re-allocated around (its CA2 bounds become its actual
        thrust); if the rest cannot control 4 DOF (a quad) the flight cannot continue:
        AUTO.LAND. All rotors stopped at once is the vehicle's cut, not failures: told to
        the GCS once per cut; the armed commands that follow restart them."""
        t_report = msg.time_usec * 1e-6
        f_cmd = self.predictor.history.acting(t_report)
        if not self.autopilot.armed or f_cmd is None or self.state is None:
            self.detector.reset()
            return
        if self._outputs_not_evidence(t_report) or self.latency_high:
            self.detector.reset()  # beyond LATENCY_MAX_S the instants are not trusted
            return
        actual = [thrust_from_output(self.act, c) for c in msg.actuator[: self.airframe.nr]]
        cuts = self.detector.cuts
        declared = self.detector.update(f_cmd, actual, t_report)
        if self.detector.cuts != cuts:
            self.counters["rotor_cuts"] += 1
            text = "Rotors cut by the vehicle, not failed: restarting"
            gcs.append(self._text(mavlink.MAV_SEVERITY_CRITICAL, text))
        for i, f in declared.items():
            self.ctl.declare_rotor_failure(i, f)
            self.counters["rotor_failures"] += 1
            gcs.append(
                self._text(mavlink.MAV_SEVERITY_CRITICAL, f"Rotor {i + 1} failed: re-allocating")
            )
            if not self.ctl.flight_can_continue:
                gcs.append(
                    self._text(mavlink.MAV_SEVERITY_EMERGENCY, "Flight cannot continue: landing")
                )
                self.autopilot.set_mode(Mode.AUTO_LAND, self.state, now)

    def _bad_sample(self, t_s: float, reason: str, now: float, out: Out) -> None:
        """A state sample the controller will not fly on (not finite, or implausible:
        mavctl.service.state_check). The last valid state stays in use; in lockstep the
        sample's time is still answered, with the hierarchy run on that held state, so
        vehicle time goes on. If no valid sample came for STATE_HOLD_S of vehicle time while
        armed, the flight is terminated: disarm, rotors to zero, STATUSTEXT EMERGENCY. In
        real time a rejected sample is one not received: after the link timeout the
        link-loss reaction applies (no rotor commands from stale data)."""
        self.counters["bad_states"] += 1
        if now >= self._bad_text_wall:
            self._bad_text_wall = now + 1.0
            out.gcs.append(
                self._text(mavlink.MAV_SEVERITY_WARNING, f"Vehicle state rejected: {reason}")
            )
        held = self.state
        if not self.lockstep or held is None or not math.isfinite(t_s) or self._pending:
            return
        # only the vehicle's next step can be answered: a sample that is not the one the
        # vehicle waits for (a re-send, or the step after the last answer) is garbage
        # time (a corrupted or spoofed frame) and is neither answered nor counted
        last = self._answered_t_us * 1e-6
        if not last - 1e-9 <= t_s <= last + LOCKSTEP_STEP_MAX_S:
            return
        if self.autopilot.armed and t_s - held.t_s > STATE_HOLD_S:
            self.autopilot.terminate()
            text = f"No valid state for {t_s - held.t_s:.1f} s: flight terminated"
            out.gcs.append(self._text(mavlink.MAV_SEVERITY_EMERGENCY, text))
        self._on_state_lockstep(replace(held, t_s=t_s), now, out)

    def _link_restored(self, gcs: list) -> None:
        self.link_ok = True
        if self._ever_linked:
            gcs.append(self._text(mavlink.MAV_SEVERITY_NOTICE, "Vehicle link restored"))
            self.ctl.reset(self._f_last)
            self._t_next_ctl = -math.inf
        else:
            log.info("vehicle link up")
        self._ever_linked = True

    # ------------------------------------------------------------------ restarts, reboots
    def _state_requests(self, now: float) -> list:
        """While a takeover decision waits: COMMAND_LONG MAV_CMD_REQUEST_MESSAGE for the
        vehicle's HEARTBEAT and EXTENDED_SYS_STATE, every STATE_REQUEST_S of wall time."""
        if self._pending is None or now < self._request_next:
            return []
        self._request_next = now + STATE_REQUEST_S
        return [
            self.vehicle_enc.command_long_encode(
                self._vehicle_sysid,
                0,
                mavlink.MAV_CMD_REQUEST_MESSAGE,
                0,
                float(mid),
                0,
                0,
                0,
                0,
                0,
                0,
            )  # fmt: skip
            for mid in REQUESTED_MESSAGES
        ]

    def _await_report(self, decide: Callable[[VehicleReport, float], Takeover], now: float):
        """Forget what the vehicle said, ask again at once, and wait for `decide`."""
        self._pending = decide
        self._pending_since = now
        self._vehicle_armed = self._landed_state = None
        self._request_next = now

    def _check_clock(self, previous: VehicleState | None, state: VehicleState, now: float):
        """The vehicle's time went back while armed: it may have rebooted, ask again (no
        rotor command until reboot_decision is taken)."""
        if previous is None or not self.autopilot.armed or self._pending is not None:
            return
        if previous.t_s - state.t_s > REBOOT_TIME_BACK_S:
            log.warning("vehicle time went back %.3f s: rebooted?", previous.t_s - state.t_s)
            self._await_report(reboot_decision, now)

    def _outputs_not_evidence(self, t_s: float) -> bool:
        """Rotor outputs are no evidence of a rotor failure while a takeover decision waits,
        nor from a clock behind the state's (a rebooted vehicle: its rotors at rest)."""
        return self._pending is not None or self.state.t_s - t_s > REBOOT_TIME_BACK_S

    def _settle_takeover(self, state: VehicleState, now: float, gcs: list) -> None:
        """Take the waiting decision once the vehicle said enough (or the wait is over)."""
        if self._pending is None:
            return
        if self._pending_since is None:  # the wait at start runs from the first state
            self._pending_since = now
        report = VehicleReport(self._vehicle_armed, self._landed_state)
        decision = self._pending(report, now - self._pending_since)
        if decision is Takeover.WAIT:
            return
        self._pending = None
        _TAKEOVER_ACTIONS[decision](self, report, state, gcs)

    def _take_over(self, report: VehicleReport, state: VehicleState, gcs: list) -> None:
        """Armed or airborne: take over armed, in Hold (a vehicle whose watchdog cut its
        rotors is re-armed by the armed commands that follow)."""
        if self.autopilot.armed:
            return  # a clock that went back on a vehicle still flying: fly on
        gcs.extend(self.autopilot.adopt_flight(state))
        self.ctl.reset()
        if not report.armed:
            text = "Vehicle airborne, rotors cut: re-armed"
            gcs.append(self._text(mavlink.MAV_SEVERITY_CRITICAL, text))

    def _start(self, report: VehicleReport, state: VehicleState, gcs: list) -> None:
        """On the ground (or silent for TAKEOVER_WAIT_S): as usual, disarmed."""
        if report.armed is None or report.airborne is None:
            text = "Vehicle state not reported: starting disarmed"
            gcs.append(self._text(mavlink.MAV_SEVERITY_WARNING, text))

    def _rebooted(self, report: VehicleReport, state: VehicleState, gcs: list) -> None:
        """The vehicle rebooted: disarm; a new arm command is required."""
        self.autopilot.terminate()
        self._controls = (0.0,) * self.airframe.nr
        self._f_last = None
        gcs.append(self._text(mavlink.MAV_SEVERITY_CRITICAL, "Vehicle rebooted: disarmed"))

    # ------------------------------------------------------------------ GCS side
    def _param_changed(self, name: str, value) -> None:
        """A parameter was set live: rebuild the controller with the new gains/rates."""
        if name.startswith("LOOP_") and self.autopilot.armed:
            raise ParamRejected("disarm first")
        if name.startswith(("ATT_", "POS_", "LOOP_")):
            ctl = FlightController(self.airframe, self.params.gains, self.law)
            if ctl.attitude_period_s != self.period_s:
                try:
                    self.rate_estimator = rate_estimator_for(self.airframe, ctl.attitude_period_s)
                except ValueError as exc:
                    raise ParamRejected(str(exc)) from None
            for i, f in self.ctl.failed_rotors.items():  # a failed rotor stays failed
                ctl.declare_rotor_failure(i, f)
            self.ctl = ctl
            self.ctl.reset(self._f_last)
            if self.attitude_law is not None:
                law = AttitudeSetpointLaw(
                    self.airframe, self.params.gains, self.attitude_law.t_hover, law=self.law
                )
                self.attitude_law = law
            self.period_s = (
                self.ctl.attitude_period_s
                if self.attitude_law is None
                else self.attitude_law.period_s
            )
            self.stats.period_s = self.period_s
            self._t_next_ctl = -math.inf
            if name.startswith("LOOP_"):
                self.params.mark_restarted()
        else:
            self.autopilot.service_changed()

    def _text(self, severity: int, text: str):
        return self.autopilot.text(severity, text)


_TakeoverAction = Callable[[ControllerApp, VehicleReport, VehicleState, list], None]
_TAKEOVER_ACTIONS: dict[Takeover, _TakeoverAction] = {
    Takeover.TAKE_OVER: ControllerApp._take_over,
    Takeover.START: ControllerApp._start,
    Takeover.REBOOTED: ControllerApp._rebooted,
}
