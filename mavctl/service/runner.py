"""The controller process, `mavctl run`: the runner of mavctl.service.app.ControllerApp.

The app decides (state, control, autopilot, failures); this module owns what it must not:
the two links (pymavlink connection strings, mavctl.link.dialect.open_link; a loopback
udpout bound to 127.0.0.1), the GCS link's signing (mavctl.link.security), the clocks
(time.monotonic for the app's `now`, time.perf_counter for the compute time), SCHED_FIFO
(`apply_rt_priority`, --rt-priority), pacing, signals, the .tlog (stamped and flushed by
time.time: at most 0.5 s is lost to a SIGKILL; closed on SIGTERM/SIGINT and normal exit) and
the statistics output.

Pacing
- Lockstep (--lockstep): paced by vehicle time. The loop polls the links (LOCKSTEP_POLL_S
  without sleeping, then select) and hands every vehicle datagram to the app, whose answers
  go out at once.
- Real time: paced by the monotonic clock with a drift-free schedule (t_next += period;
  after a stall of more than 10 periods the schedule restarts from now and the stall counts
  as an overrun). It sleeps until SPIN_S before each tick and spins onto it; each tick runs
  the app's step on the latest state sample.
Every loop turn: a HEARTBEAT (1 Hz) and a TIMESYNC request (10 Hz) to the vehicle, at most
GCS_MSGS_PER_TURN messages from the GCS (the rest waits for the next turn;
`gcs_drain_capped` counts the turns that hit the bound), the link check and the telemetry.
Vehicle messages are sent before GCS ones (the rotor command is on the critical path). Loop
statistics printed on exit and written by --stats-json with every counter of the app
(mavctl.service.app.COUNTERS).
"""

from __future__ import annotations

import gc
import logging
import math
import os
import signal
import time

from mavctl.core.config import Airframe, Gains
from mavctl.core.controller import Law
from mavctl.link import fastlink
from mavctl.link.bandwidth import byte_rate, serial_refusal, serial_summary
from mavctl.link.dialect import mavlink, open_link
from mavctl.link.geodesy import Home
from mavctl.link.security import GcsGuard, restrict_udpout_to_loopback
from mavctl.link.tlog import TlogWriter
from mavctl.link.vehicle_link import (
    COMMAND_ENCODERS,
    controller_flows,
    link_profile,
    wait_readable,
)
from mavctl.service.app import COMP_ID, SYS_ID, VEHICLE_SIDE_COMP_ID, ControllerApp

log = logging.getLogger("mavctl.run")

LOCKSTEP_POLL_S = 2e-3  # lockstep: poll this long for the next sample before sleeping [s]
SPIN_S = 2e-4  # real time: spin (not sleep) this long before each tick [s]
GCS_MSGS_PER_TURN = 100  # at most this many GCS messages handled per loop turn
WAITING_LOG_S = 5.0  # "waiting for the vehicle" repeated this often until it answers [s]


class LinkTooSlow(ValueError):
    """The vehicle link is a serial line that cannot carry what the controller sends."""


def vehicle_link_rate(
    airframe: Airframe, gains: Gains, vehicle_url: str, interface: str = "rotors"
) -> float:
    """What the controller sends on the vehicle link [B/s]: its rotor command (the link's
    profile, mavctl.link.vehicle_link) at the attitude rate, or (the attitude interface)
    SET_ATTITUDE_TARGET at the position rate; HEARTBEAT and TIMESYNC."""
    if interface == "attitude":
        kind, rate_hz = "SET_ATTITUDE_TARGET", gains.position_rate_hz
    else:
        kind, rate_hz = link_profile(vehicle_url).command, gains.attitude_rate_hz
    return byte_rate(controller_flows(airframe.nr, rate_hz, kind))


def apply_rt_priority(priority: int) -> bool:
    """Run this process under SCHED_FIFO at `priority` (1..99), as PX4 does on Linux;
    0: the normal scheduler. Not permitted or not Linux: a warning, never fatal. Returns
    True if applied."""
    if not priority:
        return False
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(priority))
    except (AttributeError, OSError) as exc:  # not Linux, or not permitted
        log.warning("--rt-priority %d not applied (%s): normal scheduler", priority, exc)
        return False
    log.info("SCHED_FIFO priority %d", priority)
    return True


class ControllerService:
    """Owns the two links and the clock; `app` (a ControllerApp) decides."""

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
        vehicle_interface: str = "rotors",
    ) -> None:
        self.lockstep = lockstep
        rate = vehicle_link_rate(airframe, gains, vehicle_url, vehicle_interface)
        refusal = serial_refusal(vehicle_url, rate)
        if refusal is not None:
            raise LinkTooSlow(refusal)
        log.info("%s on %s", serial_summary(vehicle_url, rate), vehicle_url)
        self.vehicle = open_link(vehicle_url, SYS_ID, VEHICLE_SIDE_COMP_ID)
        self._vehicle_udp = hasattr(self.vehicle, "udp_server") and hasattr(self.vehicle, "port")
        restrict_udpout_to_loopback(self.vehicle)  # a loopback vehicle is not reachable from afar
        self.gcs = open_link(gcs_url, SYS_ID, COMP_ID)
        self.vehicle_url, self.gcs_url = vehicle_url, gcs_url
        mode = "lockstep" if lockstep else "real time"
        log.info(
            "vehicle link %s (%s interface, %s), GCS link %s, airframe %s",
            vehicle_url, vehicle_interface, mode, gcs_url, airframe.name,
        )  # fmt: skip
        self.tlog = TlogWriter(tlog_path, self.gcs, time.time) if tlog_path else None
        self.app = ControllerApp(
            airframe,
            gains,
            law,
            lockstep,
            home,
            gcs_rate_hz=gcs_rate_hz,
            link_timeout_s=link_timeout_s,
            params=params,
            # signing (key None: off) and the --gcs-sysid filter; counts in app.counters
            guard=lambda enc, counters: GcsGuard(self.gcs, signing_key, gcs_sysids, enc, counters),
            timer=time.perf_counter,
            on_gcs_accepted=self.tlog.received if self.tlog else None,
            vehicle_interface=vehicle_interface,
            vehicle_profile=link_profile(vehicle_url),
        )
        self.stop = False

    # the app's state, for the CLI and the tests
    @property
    def autopilot(self):
        return self.app.autopilot

    @property
    def params(self):
        return self.app.params

    @property
    def counters(self) -> dict[str, int]:
        return self.app.counters

    @property
    def stats(self):
        return self.app.stats

    # ------------------------------------------------------------------ links
    def send_vehicle(self, msgs) -> None:
        mav = self.vehicle.mav
        for m in msgs:
            if m.get_type() in COMMAND_ENCODERS and isinstance(mav, mavlink.MAVLink):
                fastlink.send(mav, m)  # the fast pack, on the critical path
            else:
                mav.send(m)

    def send_gcs(self, msgs) -> None:
        for m in msgs:
            if m.get_type() == "STATUSTEXT":
                text = m.text if isinstance(m.text, str) else m.text.decode(errors="replace")
                severity = m.severity
                log.warning(text) if severity <= mavlink.MAV_SEVERITY_WARNING else log.info(text)
            try:
                self.gcs.mav.send(m)
            except Exception:  # noqa: BLE001 - a message that cannot be packed is dropped
                log.exception("cannot send %s to the GCS", m.get_type())
                self.app.counters["unsendable_msgs"] += 1

    def _send(self, out) -> None:
        self.send_vehicle(out.vehicle)
        self.send_gcs(out.gcs)

    def _vehicle_batches(self):
        """The vehicle link's waiting messages: a UDP link datagram by datagram (each parsed
        on its own, mavctl.link.fastlink), a stream link (serial, TCP) message by message."""
        udp = self._vehicle_udp
        while True:
            try:
                if udp:
                    msgs = fastlink.recv_datagram(self.vehicle)
                    if msgs is None:
                        return
                    yield msgs
                else:
                    msg = self.vehicle.recv_msg()
                    if msg is None:
                        return
                    yield (msg,)
            except Exception:  # noqa: BLE001 - a broken packet must not stop the loop
                self.app.counters["bad_msgs"] += 1
                if udp:
                    return  # a socket error: try again on the next loop turn

    def serve_vehicle(self) -> None:
        """Hand every waiting vehicle message to the app; send its answers at once."""
        for msgs in self._vehicle_batches():
            self._send(self.app.vehicle_messages(msgs, time.monotonic()))

    def _gcs_received(self) -> list:
        """At most GCS_MSGS_PER_TURN messages waiting on the GCS link (a receive error is
        counted and skipped)."""
        msgs: list = []
        for _ in range(GCS_MSGS_PER_TURN):
            try:
                msg = self.gcs.recv_msg()
            except Exception:  # noqa: BLE001
                self.app.counters["bad_msgs"] += 1
                continue
            if msg is None:
                return msgs
            msgs.append(msg)
        self.app.counters["gcs_drain_capped"] += 1
        return msgs

    def serve_gcs(self) -> None:
        """One bounded turn of the GCS link: what is waiting to the app, its replies out."""
        msgs = self._gcs_received()
        if msgs:
            self.send_gcs(self.app.gcs_messages(msgs, time.monotonic()))

    # ------------------------------------------------------------------ loop
    def _fds(self) -> list:
        return [c.fd for c in (self.vehicle, self.gcs) if getattr(c, "fd", None) is not None]

    def _wait(self, timeout_s: float, poll_s: float = 0.0) -> None:
        wait_readable(self._fds(), max(0.0, timeout_s), poll_s)

    def run(self, duration_s: float | None = None) -> int:
        """Serve until stopped (SIGINT/SIGTERM) or for duration_s of wall time."""
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: setattr(self, "stop", True))
        # the objects built so far (links, dialect tables, parameters) never die: keep them
        # out of the collector's generations, so a full collection stays short in flight
        gc.collect()
        gc.freeze()
        app = self.app
        end = time.monotonic() + duration_s if duration_s else math.inf
        t_next = time.monotonic()
        t_waiting = t_next  # "waiting for the vehicle" until its first state sample
        while not self.stop and time.monotonic() < end:
            now = time.monotonic()
            if app.state is None and now >= t_waiting:
                log.info("waiting for the vehicle on %s (no state yet)", self.vehicle_url)
                t_waiting = now + WAITING_LOG_S
            self.send_vehicle(app.vehicle_heartbeat(now))
            self.send_vehicle(app.vehicle_timesync(now))
            if self.lockstep:
                self._wait(0.01, LOCKSTEP_POLL_S)
                self.serve_vehicle()
            else:
                spin_s = min(SPIN_S, 0.2 * app.period_s)
                if now < t_next:
                    if t_next - now > spin_s:  # sleep until just before the tick ...
                        self._wait(min(t_next - now - spin_s, 0.01))
                        self.serve_vehicle()
                        self.serve_gcs()
                        continue
                    while time.monotonic() < t_next:  # ... then spin onto it
                        pass
                    now = time.monotonic()
                late = now - t_next
                t_next += app.period_s
                if late > 10 * app.period_s:
                    t_next = now + app.period_s
                self.serve_vehicle()
                # what the GCS sent is read before the step judges its failsafes: after a
                # stall the setpoints queued meanwhile are not an offboard loss
                self.serve_gcs()
                if app.can_control:
                    start = time.perf_counter()
                    self._send(app.control(now))
                    app.stats.record(now, time.perf_counter() - start, late)
            if self.lockstep:
                self.serve_gcs()
            self.send_gcs(app.tick(time.monotonic()))
            if self.tlog:
                self.tlog.poll(time.time())  # a quiet GCS link's records are written too
        return 0

    def close(self) -> None:
        # run() froze the long-lived objects out of the collector: give them back, so that
        # they are freed at exit (nanobind, ruckig's binding, reports objects still alive
        # at interpreter shutdown as "leaked")
        gc.unfreeze()
        if self.tlog:
            self.tlog.close()
        for c in (self.vehicle, self.gcs):
            try:
                c.close()
            except Exception:  # noqa: BLE001
                pass
