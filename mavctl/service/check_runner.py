"""`mavctl check`'s runner: the link, the clock and the exchanges; the checks are
:mod:`mavctl.service.check`.

1. Open the link (mavctl.link.dialect.open_link, any pymavlink URL) as the controller does
   (system 1, MAV_COMP_ID_ONBOARD_COMPUTER) and send a HEARTBEAT each second, so a udpin
   vehicle learns our address; wait up to ``seconds`` for the vehicle's HEARTBEAT (any with
   an autopilot, MAV_AUTOPILOT_INVALID excepted: that is a GCS or a companion).
2. From that HEARTBEAT, listen for ``seconds``: every message of the vehicle's system id is
   timed; a TIMESYNC request every TIMESYNC_PERIOD_S (mavctl.link.round_trip.TimesyncClient,
   each round trip kept for the percentiles; the vehicle's own requests are answered);
   COMMAND_LONG MAV_CMD_REQUEST_MESSAGE for AUTOPILOT_VERSION and EXTENDED_SYS_STATE every
   REQUEST_PERIOD_S until they come (at most REQUEST_TRIES times each).
3. During the last ECHO_S of the window: disarmed HIL_ACTUATOR_CONTROLS (all controls 0, no
   MAV_MODE_FLAG_SAFETY_ARMED, no lockstep flag, time_usec = the last state sample's time) at
   ECHO_RATE_HZ; every ACTUATOR_OUTPUT_STATUS received from ECHO_SETTLE_S after the first one
   is kept, and any HEARTBEAT saying armed. No armed command is ever built here.

The run takes at most 2 ``seconds`` (no HEARTBEAT: ``seconds``) plus a loop turn.
"""

from __future__ import annotations

import time
from collections.abc import Callable

from mavctl.link.dialect import mavlink, open_link
from mavctl.link.round_trip import TimesyncClient
from mavctl.link.vehicle_link import wait_readable
from mavctl.service.app import SYS_ID, VEHICLE_SIDE_COMP_ID, rotor_command
from mavctl.service.check import Observation, link_capacity_bytes_s

__all__ = ["run_check"]

HEARTBEAT_PERIOD_S = 1.0  # our HEARTBEAT to the vehicle [s]
TIMESYNC_PERIOD_S = 0.05  # a TIMESYNC request this often [s]: enough samples for a p99
REQUEST_PERIOD_S = 0.5  # REQUEST_MESSAGE again after this without an answer [s]
REQUEST_TRIES = 6
REQUESTED = ("AUTOPILOT_VERSION", "EXTENDED_SYS_STATE")
ECHO_S = 1.0  # the disarmed command is sent for the last this long of the window [s]
ECHO_RATE_HZ = 50.0
ECHO_SETTLE_S = 0.2  # outputs reported sooner after the first disarmed command: not counted
WAIT_S = 0.01  # the loop sleeps at most this long for data [s]
STATE_TIME_US = {  # the state messages and their time field -> [us]
    "ATTITUDE_QUATERNION": lambda m: m.time_boot_ms * 1000,
    "LOCAL_POSITION_NED": lambda m: m.time_boot_ms * 1000,
    "HIL_STATE_QUATERNION": lambda m: m.time_usec,
}


class _Session:
    """The link and what has been seen on it (the state of one check)."""

    def __init__(self, conn, clock: Callable[[], float]) -> None:
        self.conn = conn
        self.clock = clock
        self.enc = conn.mav
        self.vehicle: tuple[int, int] | None = None  # (sysid, compid) of its HEARTBEAT
        self.autopilot: int | None = None
        self.version: int | None = None
        self.times: dict[str, list[float]] = {}
        self.answered: set[str] = set()
        self.asked: dict[str, int] = {}
        self.state_t_us = 0
        self.armed_seen = False
        self.echo_from: float | None = None  # outputs count from this time [s]
        self.echo_outputs: list[tuple[float, ...]] = []
        self.timesync = TimesyncClient(TIMESYNC_PERIOD_S)
        self.rtt_s: list[float] = []
        self._hb_next = -1.0
        self._listen_s = 0.0  # the listening window's start [s]

    def send(self, msg) -> None:
        try:
            self.enc.send(msg)
        except OSError:  # nobody listening yet (udpout, ICMP unreachable): try later
            pass

    def heartbeat(self, now: float) -> None:
        if now < self._hb_next:
            return
        self._hb_next = now + HEARTBEAT_PERIOD_S
        self.send(
            self.enc.heartbeat_encode(
                mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
            )
        )

    def receive(self, timeout_s: float) -> None:
        fd = getattr(self.conn, "fd", None)
        wait_readable([] if fd is None else [fd], timeout_s)
        while True:
            try:
                msg = self.conn.recv_msg()
            except OSError:
                return
            if msg is None:
                return
            self.on_message(msg, self.clock())

    def on_message(self, msg, now: float) -> None:
        kind = msg.get_type()
        if kind == "BAD_DATA":
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.vehicle is None:
            if kind == "HEARTBEAT" and msg.autopilot != mavlink.MAV_AUTOPILOT_INVALID:
                self.vehicle, self.autopilot = src, msg.autopilot
            else:
                return
        if src[0] != self.vehicle[0] or (kind == "HEARTBEAT" and src != self.vehicle):
            return  # another system, or another component's heartbeat (a gimbal, a camera)
        self.times.setdefault(kind, []).append(now)
        if kind in self.asked:
            self.answered.add(kind)
        handler = _ON_MESSAGE.get(kind)
        if handler is not None:
            handler(self, msg, now)

    def _on_heartbeat(self, msg, now: float) -> None:
        if self.echo_from is not None and msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED:
            self.armed_seen = True

    def _on_version(self, msg, now: float) -> None:
        self.version = msg.flight_sw_version

    def _on_outputs(self, msg, now: float) -> None:
        if self.echo_from is None or now < self.echo_from:
            return
        active = msg.active or (1 << len(msg.actuator)) - 1
        self.echo_outputs.append(tuple(c for i, c in enumerate(msg.actuator) if active >> i & 1))

    def _on_timesync(self, msg, now: float) -> None:
        got = self.timesync.answer(msg.tc1, msg.ts1, now)
        if got.rtt_s is not None:
            self.rtt_s.append(got.rtt_s)
        elif got.reply_ts1 is not None:
            self.send(self.enc.timesync_encode(max(1, self.timesync.ns(now)), got.reply_ts1))

    def _on_state(self, msg, now: float) -> None:
        self.state_t_us = int(STATE_TIME_US[msg.get_type()](msg))

    def requests(self, now: float) -> None:
        """REQUEST_MESSAGE for what has not come yet, every REQUEST_PERIOD_S."""
        ts1 = self.timesync.request(now)
        if ts1 is not None:
            self.send(self.enc.timesync_encode(0, ts1))
        for name in REQUESTED:
            n = self.asked.get(name, 0)
            due = n * REQUEST_PERIOD_S
            if name in self.answered or n >= REQUEST_TRIES or now - self._listen_s < due:
                continue
            self.asked[name] = n + 1
            mid = getattr(mavlink, f"MAVLINK_MSG_ID_{name}")
            sysid, compid = self.vehicle
            self.send(
                self.enc.command_long_encode(
                    sysid, compid, mavlink.MAV_CMD_REQUEST_MESSAGE, 0, mid, 0, 0, 0, 0, 0, 0
                )
            )


_ON_MESSAGE = {
    "HEARTBEAT": _Session._on_heartbeat,
    "AUTOPILOT_VERSION": _Session._on_version,
    "ACTUATOR_OUTPUT_STATUS": _Session._on_outputs,
    "TIMESYNC": _Session._on_timesync,
    **{name: _Session._on_state for name in STATE_TIME_US},
}


def run_check(url: str, seconds: float, clock: Callable[[], float] = time.monotonic) -> Observation:
    """Check the vehicle at `url` (module docstring); listens `seconds` [s]."""
    conn = open_link(url, SYS_ID, VEHICLE_SIDE_COMP_ID)
    try:
        return _check(_Session(conn, clock), url, seconds)
    finally:
        try:
            conn.close()
        except Exception:  # noqa: BLE001 - closing a dead link is no failure
            pass


def _check(s: _Session, url: str, seconds: float) -> Observation:
    t0 = s.clock()
    while s.vehicle is None and s.clock() - t0 < seconds:
        s.heartbeat(s.clock())
        s.receive(WAIT_S)
    start = s.clock()
    if s.vehicle is None:
        return Observation(url, seconds, start_s=t0, end_s=start)
    s._listen_s = start
    bytes_in0, bytes_out0 = s.enc.total_bytes_received, s.enc.total_bytes_sent
    end = start + seconds
    echo_start = end - min(ECHO_S, 0.5 * seconds)
    next_cmd, sent = echo_start, 0
    while (now := s.clock()) < end:
        s.heartbeat(now)
        s.requests(now)
        if now >= next_cmd:
            if s.echo_from is None:
                s.echo_from = now + ECHO_SETTLE_S
            next_cmd += 1.0 / ECHO_RATE_HZ
            # all controls 0 (padded to 16), never armed, never the lockstep flag
            s.send(rotor_command(s.enc, s.state_t_us * 1e-6, (), armed=False, lockstep=False))
            sent += 1
        s.receive(min(WAIT_S, max(0.0, next_cmd - now)))
    return Observation(
        url=url,
        heartbeat_wait_s=seconds,
        autopilot=s.autopilot,
        version=s.version,
        start_s=start,
        end_s=s.clock(),
        times={k: tuple(v) for k, v in s.times.items()},
        answered=frozenset(s.answered),
        echo_outputs=tuple(s.echo_outputs),
        armed_seen=s.armed_seen,
        rtt_s=tuple(s.rtt_s),
        bytes_in=s.enc.total_bytes_received - bytes_in0,
        bytes_out=s.enc.total_bytes_sent - bytes_out0,
        capacity_bytes_s=link_capacity_bytes_s(url),
        commands_sent=sent,
    )
