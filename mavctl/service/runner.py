"""The controller process, `mavctl run`: the FlightController between a vehicle and a GCS.

Vehicle side (mavctl.link.vehicle_link): state from ATTITUDE_QUATERNION + LOCAL_POSITION_NED
(or HIL_STATE_QUATERNION); rotor commands out as HIL_ACTUATOR_CONTROLS.
- Lockstep (--lockstep): paced by vehicle time. Every state sample t_k is answered with a
  command for t_k; the hierarchy runs when t_k reaches the next control instant (the
  attitude period), otherwise the held command is sent again. A re-sent sample (same t_k)
  gets the same command, never a second controller step.
- Real time: paced by the controller's own monotonic clock with a drift-free schedule
  (t_next += period; after a stall of more than 10 periods the schedule restarts from now
  and the stall counts as an overrun). Each tick uses the latest state sample.
- The body rate comes from the vehicle, or, when the airframe file says there is no rate
  sensor ([sensors] rate_source = "attitude") or a sample's rates are NaN, it is estimated
  from the attitude (mavctl.service.rate_estimator: differencing + a second-order low-pass,
  20 Hz / 0.6 by default, about 10 ms of lag).
- Every sample is checked (mavctl.service.state_check); a rejected one is not flown on
  (`_bad_sample`: hold, then termination in lockstep; link-loss reaction in real time).
- A controller started while the vehicle's HEARTBEAT says armed takes over in Hold.
- ACTUATOR_OUTPUT_STATUS from the vehicle (actual rotor outputs) feeds the rotor-failure
  detector (mavctl.service.faults); a failed rotor is re-allocated around, and a vehicle that
  cannot continue (a quad) lands.
- When no state arrives for --link-timeout seconds (wall clock) the controller says so
  (STATUSTEXT to the GCS and a log line), keeps serving the GCS, sends no rotor commands
  computed from stale data (the vehicle's own watchdog cuts the rotors), and resumes
  control when samples come back (the allocator restarts from the last thrusts).

GCS side: mavctl.autopilot.commander (a PX4-like autopilot: modes, commands, missions, parameters,
failsafes, telemetry); vehicle STATUSTEXTs are forwarded. Optional .tlog of the GCS link
(both directions). Loop statistics printed on exit and written by --stats-json.
"""

from __future__ import annotations

import gc
import logging
import math
import signal
import time
from dataclasses import replace

from mavctl.autopilot.px4_modes import Mode
from mavctl.core.config import Airframe, Gains, RateSource
from mavctl.core.controller import FlightController, Law
from mavctl.core.state import Setpoint, VehicleState
from mavctl.link import fastlink
from mavctl.link.dialect import mavlink, open_link
from mavctl.link.geodesy import Home
from mavctl.link.security import GcsGuard, restrict_udpout_to_loopback
from mavctl.link.tlog import TlogWriter
from mavctl.link.vehicle_link import StateAssembler, send_rotor_commands, wait_readable
from mavctl.service.faults import DetectorSettings, RotorFailureDetector, thrust_from_output
from mavctl.service.loop_stats import LoopStats
from mavctl.service.rate_estimator import rate_estimator_for
from mavctl.service.state_check import StateChecker

log = logging.getLogger("mavctl.run")

SYS_ID = 1
COMP_ID = mavlink.MAV_COMP_ID_AUTOPILOT1
VEHICLE_SIDE_COMP_ID = mavlink.MAV_COMP_ID_ONBOARD_COMPUTER
LOCKSTEP_POLL_S = 2e-3  # lockstep: poll this long for the next sample before sleeping [s]
SPIN_S = 2e-4  # real time: spin (not sleep) this long before each tick [s]
OUTPUT_PERIOD_S = 0.02  # the vehicle's ACTUATOR_OUTPUT_STATUS period assumed [s]
STATE_HOLD_S = 0.5  # lockstep: fly on the last valid state this long, then terminate [s]
HEARTBEAT_WAIT_S = 2.0  # lockstep: wait this long for the vehicle's HEARTBEAT at start [s]
LOCKSTEP_STEP_MAX_S = 0.1  # lockstep: the largest step of the vehicle between two samples [s]


class ControllerService:
    """Owns the two links, the clock and the FlightController."""

    def __init__(
        self,
        airframe: Airframe,
        gains: Gains,
        law: Law | str,
        vehicle_url: str,
        gcs_url: str,
        lockstep: bool,
        home: Home,
        gcs_rate_hz: float = 20.0,
        link_timeout_s: float = 0.5,
        tlog_path: str | None = None,
        params=None,
        signing_key: bytes | None = None,
        gcs_sysids: frozenset[int] | None = None,
    ) -> None:
        self.airframe = airframe
        self.act = airframe.actuator
        self.ctl = FlightController(airframe, gains, law)
        self.period_s = self.ctl.attitude_period_s
        self.lockstep = lockstep
        self.home = home
        self.link_timeout_s = link_timeout_s
        from mavctl.autopilot.commander import Autopilot
        from mavctl.autopilot.param_protocol import ParameterServer

        self.law = law
        from mavctl.autopilot.commander import PARAM_ENCODING

        self.params = params or ParameterServer(
            gains, None, SYS_ID, COMP_ID, encoding=PARAM_ENCODING
        )
        self.params.on_change = self._param_changed
        self.autopilot = Autopilot(airframe.nr, home, self.params, SYS_ID, COMP_ID)
        self.autopilot.set_state_rate(gcs_rate_hz)
        self.assembler = StateAssembler(home)
        # the airframe's [sensors]: always (no rate sensor, an encoder rig) or only for
        # samples without a rate (NaN fields); designed for the control period, as Quanser's
        # 500 Hz lab controllers do
        self.rate_estimator = rate_estimator_for(airframe, self.period_s)
        self.rates_from_attitude = airframe.sensors.rate_source is RateSource.ATTITUDE
        self.vehicle = open_link(vehicle_url, SYS_ID, VEHICLE_SIDE_COMP_ID)
        self._vehicle_udp = hasattr(self.vehicle, "udp_server") and hasattr(self.vehicle, "port")
        restrict_udpout_to_loopback(self.vehicle)  # a loopback vehicle is not reachable from afar
        self.gcs = open_link(gcs_url, SYS_ID, COMP_ID)
        self.tlog = TlogWriter(tlog_path, self.gcs) if tlog_path else None
        self._setpoint: Setpoint | None = None  # the autopilot's, at the position rate
        self.checker = StateChecker()
        # ACTUATOR_OUTPUT_STATUS comes at the simulator's 50 Hz (OUTPUT_PERIOD_S)
        self.detector = RotorFailureDetector(
            airframe.nr, DetectorSettings.for_airframe(airframe), OUTPUT_PERIOD_S
        )
        self._vehicle_armed: bool | None = None  # from the vehicle's HEARTBEAT
        self._adopted = False  # the armed state at start was looked at
        self._first_state_wall = 0.0
        self._bad_text_wall = 0.0  # wall time before which no new "state rejected" text
        self.stats = LoopStats(self.period_s, "vehicle time" if lockstep else "monotonic")
        self.stop = False
        self.state: VehicleState | None = None
        self._state_wall = -math.inf  # wall time of the last state sample
        self.link_ok = False
        self._ever_linked = False
        self._controls: tuple[float, ...] = (0.0,) * airframe.nr
        self._f_last: tuple[float, ...] | None = None
        self._answered_t_us = -1
        self._answered_armed = False
        self._veh_hb_next = 0.0  # wall time of the next HEARTBEAT to the vehicle
        self._t_next_ctl = -math.inf
        self._last_t = math.nan
        self._t_moved_wall = 0.0
        self.counters = {
            "vehicle_msgs": 0,
            "gcs_msgs": 0,
            "bad_msgs": 0,
            "bad_states": 0,
            "bad_outputs": 0,  # controller steps that failed or gave non-finite thrusts
            "rotor_failures": 0,
            "link_losses": 0,
        }
        # signing (key None: off) and the --gcs-sysid filter; counts rejections in counters
        self.guard = GcsGuard(self.gcs, signing_key, gcs_sysids, self.autopilot.enc, self.counters)

    # ------------------------------------------------------------------ control
    def _control(self, state: VehicleState) -> None:
        """Run the hierarchy on `state` (if armed) and store the normalised rotor commands."""
        # the autopilot (modes, navigator, failsafes) runs at the position rate: the
        # position loop is the only reader of its setpoint
        if self.ctl.position_due or self._setpoint is None or not self.autopilot.armed:
            self._setpoint, msgs = self.autopilot.update(state, time.monotonic())
            self._send_gcs(msgs)
        setpoint = self._setpoint
        if setpoint is None or not self.autopilot.armed:
            self._controls = (0.0,) * self.airframe.nr
            self._f_last = None
            return
        try:
            out = self.ctl.step(state, setpoint)
        except Exception:  # noqa: BLE001 - a numerical failure holds the last command
            log.exception("controller step failed: the last rotor commands are held")
            self.counters["bad_outputs"] += 1
            return
        if not all(math.isfinite(f) for f in out.f):  # never NaN to the rotors: hold
            self.counters["bad_outputs"] += 1
            return
        self._f_last = out.f
        self._controls = tuple(self.act.control_for_thrust(f) for f in out.f)

    def _send_command(self, t_s: float) -> None:
        send_rotor_commands(
            self.vehicle.mav,
            int(round(t_s * 1e6)),
            self._controls,
            self.autopilot.armed,
            self.lockstep,
        )

    def _on_state_lockstep(self, state: VehicleState) -> None:
        t_us = int(round(state.t_s * 1e6))
        # a re-sent sample gets the same answer, unless arming changed since (the vehicle
        # waits at t = 0 for the first armed command)
        if t_us != self._answered_t_us or self.autopilot.armed != self._answered_armed:
            if state.t_s + 1e-9 >= self._t_next_ctl or state.t_s < self._t_next_ctl - 2 * (
                self.period_s
            ):  # due, or vehicle time went back (vehicle restarted): resync
                start = time.perf_counter()
                self._control(state)
                self.stats.record(state.t_s, time.perf_counter() - start)
                self._t_next_ctl = (
                    self._t_next_ctl + self.period_s
                    if state.t_s < self._t_next_ctl + self.period_s
                    else state.t_s + self.period_s
                )
            self._answered_t_us = t_us
            self._answered_armed = self.autopilot.armed
        self._send_command(state.t_s)

    # ------------------------------------------------------------------ links
    def _vehicle_messages(self):
        """The vehicle link's waiting messages: a UDP link datagram by datagram (each parsed
        on its own, mavctl.link.fastlink), a stream link (serial, TCP) message by message."""
        udp = self._vehicle_udp
        while True:
            try:
                if udp:
                    msgs = fastlink.recv_datagram(self.vehicle)
                    if msgs is None:
                        return
                    yield from msgs
                else:
                    msg = self.vehicle.recv_msg()
                    if msg is None:
                        return
                    yield msg
            except Exception:  # noqa: BLE001 - a broken packet must not stop the loop
                self.counters["bad_msgs"] += 1
                if udp:
                    return  # a socket error: try again on the next loop turn

    def _drain_vehicle(self) -> None:
        for msg in self._vehicle_messages():
            kind = msg.get_type()
            if kind == "BAD_DATA":
                self.counters["bad_msgs"] += 1
                continue
            self.counters["vehicle_msgs"] += 1
            if kind == "STATUSTEXT":
                self._text(msg.severity, f"vehicle: {msg.text}")
                continue
            if kind == "ACTUATOR_OUTPUT_STATUS":
                self._rotor_outputs(msg)
                continue
            if kind == "HEARTBEAT":
                if msg.type != mavlink.MAV_TYPE_GCS:
                    self._vehicle_armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
                continue
            state = self.assembler.feed(msg)
            if state is None:
                if self.assembler.rejected is not None:  # a complete sample, not finite
                    self._bad_sample(*self.assembler.rejected)
                    self.assembler.rejected = None
                continue
            reason = self.checker.check(state)
            if reason is not None:
                self._bad_sample(state.t_s, reason)
                continue
            if self.rates_from_attitude or not self.assembler.rates_measured:
                state = replace(state, Omega_B=self.rate_estimator.update(state.t_s, state.q_GB))
            first = self.state is None
            self.state = state
            self._state_wall = time.monotonic()
            if first:
                self._first_state_wall = self._state_wall
            if not self.link_ok:
                self._link_restored()
            if not self._adopted:
                # take over a vehicle that is already armed (a controller restarted
                # mid-flight); in lockstep answer only once its HEARTBEAT said whether it
                # is, so a restarted controller never sends a disarmed command first
                waiting = self._state_wall - self._first_state_wall < HEARTBEAT_WAIT_S
                if self._vehicle_armed is None and waiting:
                    if self.lockstep:
                        continue
                else:
                    self._adopted = True
                    if self._vehicle_armed and not self.autopilot.armed:
                        self._send_gcs(self.autopilot.adopt_flight(state))
                        self.ctl.reset()
            if self.lockstep:
                self._on_state_lockstep(state)

    def _rotor_outputs(self, msg) -> None:
        """The vehicle's actual rotor outputs (ACTUATOR_OUTPUT_STATUS, normalised u / u_max):
        compared with the commanded thrusts by mavctl.service.faults.RotorFailureDetector. A rotor
        declared failed is re-allocated around (its CA2 bounds become its actual thrust);
        if the rest cannot control 4 DOF (a quad) the flight cannot continue: AUTO.LAND."""
        if not self.autopilot.armed or self._f_last is None or self.state is None:
            self.detector.reset()
            return
        actual = [thrust_from_output(self.act, c) for c in msg.actuator[: self.airframe.nr]]
        for i, f in self.detector.update(self._f_last, actual).items():
            self.ctl.declare_rotor_failure(i, f)
            self.counters["rotor_failures"] += 1
            self._text(mavlink.MAV_SEVERITY_CRITICAL, f"Rotor {i + 1} failed: re-allocating")
            if not self.ctl.flight_can_continue:
                self._text(mavlink.MAV_SEVERITY_EMERGENCY, "Flight cannot continue: landing")
                self.autopilot.set_mode(Mode.AUTO_LAND, self.state, time.monotonic())

    def _bad_sample(self, t_s: float, reason: str) -> None:
        """A state sample the controller will not fly on (not finite, or implausible:
        mavctl.service.state_check). The last valid state stays in use; in lockstep the sample's
        time is still answered, with the hierarchy run on that held state, so vehicle time
        goes on. If no valid sample came for STATE_HOLD_S of vehicle time while armed, the
        flight is terminated: disarm, rotors to zero, STATUSTEXT EMERGENCY. In real time a
        rejected sample is one not received: after --link-timeout the link-loss reaction
        applies (no rotor commands from stale data; the vehicle's watchdog cuts them)."""
        self.counters["bad_states"] += 1
        now = time.monotonic()
        if now >= self._bad_text_wall:
            self._bad_text_wall = now + 1.0
            self._text(mavlink.MAV_SEVERITY_WARNING, f"Vehicle state rejected: {reason}")
        held = self.state
        if not self.lockstep or held is None or not math.isfinite(t_s):
            return
        # only the vehicle's next step can be answered: a sample that is not the one the
        # vehicle waits for (a re-send, or the step after the last answer) is garbage
        # time (a corrupted or spoofed frame) and is neither answered nor counted
        last = self._answered_t_us * 1e-6
        if not last - 1e-9 <= t_s <= last + LOCKSTEP_STEP_MAX_S:
            return
        if self.autopilot.armed and t_s - held.t_s > STATE_HOLD_S:
            self.autopilot.terminate()
            self._text(
                mavlink.MAV_SEVERITY_EMERGENCY,
                f"No valid state for {t_s - held.t_s:.1f} s: flight terminated",
            )
        self._on_state_lockstep(replace(held, t_s=t_s))

    def _drain_gcs(self) -> None:
        while True:
            try:
                msg = self.gcs.recv_msg()
            except Exception:  # noqa: BLE001
                self.counters["bad_msgs"] += 1
                continue
            if msg is None:
                return
            rejected = self.guard.screen(msg)  # bad signature, or not from a --gcs-sysid
            if rejected is not None:
                self._send_gcs(rejected)
                continue
            if msg.get_type() == "BAD_DATA":
                self.counters["bad_msgs"] += 1
                continue
            if self.tlog:
                self.tlog.received(msg)
            self.counters["gcs_msgs"] += 1
            was_armed = self.autopilot.armed
            try:
                replies = self.autopilot.handle(msg, self.state, self.link_ok, time.monotonic())
            except Exception:  # noqa: BLE001 - one bad message must not stop the autopilot
                log.exception("error handling %s from the GCS", msg.get_type())
                self.counters["bad_msgs"] += 1
                continue
            self._send_gcs(replies)
            if self.autopilot.armed and not was_armed:
                self.ctl.reset()
                self._t_next_ctl = -math.inf

    def _send_gcs(self, msgs) -> None:
        for m in msgs:
            if m.get_type() == "STATUSTEXT":
                text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
                severity = m.severity
                log.warning(text) if severity <= mavlink.MAV_SEVERITY_WARNING else log.info(text)
            try:
                self.gcs.mav.send(m)
            except Exception:  # noqa: BLE001 - a message that cannot be packed is dropped
                log.exception("cannot send %s to the GCS", m.get_type())
                self.counters["bad_msgs"] += 1

    def _param_changed(self, name: str, value) -> None:
        """A parameter was set live: rebuild the controller with the new gains/rates."""
        from mavctl.autopilot.param_protocol import ParamRejected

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
            self.period_s = self.ctl.attitude_period_s
            self.stats.period_s = self.period_s
            self._t_next_ctl = -math.inf
            if name.startswith("LOOP_"):
                self.params.mark_restarted()
        else:
            self.autopilot.service_changed()

    def _link_restored(self) -> None:
        self.link_ok = True
        if self._ever_linked:
            self._text(mavlink.MAV_SEVERITY_NOTICE, "Vehicle link restored")
            self.ctl.reset(self._f_last)
            self._t_next_ctl = -math.inf
        else:
            log.info("vehicle link up")
        self._ever_linked = True

    def _check_link(self, now_wall: float) -> None:
        if self.link_ok and now_wall - self._state_wall > self.link_timeout_s:
            self.link_ok = False
            self.counters["link_losses"] += 1
            self._text(mavlink.MAV_SEVERITY_CRITICAL, "Vehicle link lost")

    def _text(self, severity: int, text: str) -> None:
        self._send_gcs([self.autopilot.text(severity, text)])

    # ------------------------------------------------------------------ telemetry
    def _telemetry(self, now_wall: float) -> None:
        if self.state is not None and self.state.t_s != self._last_t:
            self._last_t = self.state.t_s
            self._t_moved_wall = now_wall
        stalled = now_wall - self._t_moved_wall > 0.2
        self._send_gcs(self.autopilot.tick(now_wall))
        self._send_gcs(
            self.autopilot.telemetry(self.state, now_wall, stalled, self._controls, self.link_ok)
        )

    # ------------------------------------------------------------------ loop
    def _fds(self) -> list:
        return [c.fd for c in (self.vehicle, self.gcs) if getattr(c, "fd", None) is not None]

    def _wait(self, timeout_s: float, poll_s: float = 0.0) -> None:
        wait_readable(self._fds(), max(0.0, timeout_s), poll_s)

    def _heartbeat_to_vehicle(self, now_wall: float) -> None:
        # lets a udpin vehicle learn our address; also keeps serial/TCP peers informed
        if now_wall >= self._veh_hb_next:
            self._veh_hb_next = now_wall + 1.0
            self.vehicle.mav.heartbeat_send(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
            )

    def run(self, duration_s: float | None = None) -> int:
        """Serve until stopped (SIGINT/SIGTERM) or for duration_s of wall time."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: setattr(self, "stop", True))
        # the objects built so far (links, dialect tables, parameters) never die: keep them
        # out of the collector's generations, so a full collection stays short in flight
        gc.collect()
        gc.freeze()
        end = time.monotonic() + duration_s if duration_s else math.inf
        t_next = time.monotonic()
        spin_s = min(SPIN_S, 0.2 * self.period_s)
        while not self.stop and time.monotonic() < end:
            now = time.monotonic()
            self._heartbeat_to_vehicle(now)
            if self.lockstep:
                self._wait(0.01, LOCKSTEP_POLL_S)
                self._drain_vehicle()
            else:
                if now < t_next:
                    if t_next - now > spin_s:  # sleep until just before the tick ...
                        self._wait(min(t_next - now - spin_s, 0.01))
                        self._drain_vehicle()
                        self._drain_gcs()
                        continue
                    while time.monotonic() < t_next:  # ... then spin onto it
                        pass
                    now = time.monotonic()
                late = now - t_next
                t_next += self.period_s
                if late > 10 * self.period_s:
                    t_next = now + self.period_s
                self._drain_vehicle()
                if self.link_ok and self.state is not None:
                    start = time.perf_counter()
                    self._control(self.state)
                    self._send_command(self.state.t_s)
                    self.stats.record(now, time.perf_counter() - start, late)
            self._drain_gcs()
            now = time.monotonic()
            self._check_link(now)
            self._telemetry(now)
        return 0

    def close(self) -> None:
        if self.tlog:
            self.tlog.close()
        for c in (self.vehicle, self.gcs):
            try:
                c.close()
            except Exception:  # noqa: BLE001
                pass
