"""The simulator's runner: the endpoint, the clock, pacing, signals and the error log.

:class:`Link` owns the pymavlink endpoint (receive valid messages, pack and send message
objects); :func:`run` is the loop that drives an I/O-free
:class:`~sim.service.vehicle.SimVehicle` over it on the wall clock (real time) or on the
controller's commands (lockstep); :func:`stop_on_signals` turns SIGINT/SIGTERM into a clean
stop; :class:`ErrorLog` is the rate-limited log of the errors the loop survives.

Link behaviour
    udpin: the vehicle sends to every address that sent it a valid MAVLink message (a client
    must send first, e.g. its HEARTBEAT; a new address gets a HEARTBEAT and, in lockstep, the
    current state at once); addresses silent for 5 s are dropped when another one is active.
    Each datagram is parsed on its own and garbage (robust parsing, BAD_DATA) is counted
    (``malformed_in``) and dropped; a garbage-only sender never becomes a peer. The messages
    of one publication share a datagram (up to 1200 bytes): a receiver must parse every
    message of a datagram (pymavlink and the MAVLink C parsers do).

Errors are counted and heard, never fatal
    An exception while handling a received message (``handler_errors``), an outgoing message
    that cannot be packed (``pack_errors``) or a failed write (``send_errors``) is counted,
    dropped, and logged: at most one line with its traceback per kind and second, then the
    number suppressed meanwhile. The counters are in SYS_STATUS errors_comm (with
    ``malformed_in``), the exit summary and ``--stats-json``.

Real time
    The physics steps on the wall clock (time.monotonic, drift-free t_next += dt; if it falls
    more than 0.1 s behind it skips ahead and counts an overrun), holding the latest command.
Lockstep
    Every message is handled as it arrives (a matching command steps the vehicle, and the
    state goes out before the other streams of that step are built); while nothing arrives
    the vehicle's wall-clock events (state re-send, heartbeat) are served: the re-send
    adapts to the measured round trip (SimVehicle.resend_after_s, a few ms on loopback).
"""

from __future__ import annotations

import signal
import sys
import time
import traceback
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any, TextIO

from mavctl.link import fastlink
from mavctl.link.dialect import mavlink
from mavctl.link.vehicle_link import wait_readable
from sim.service.streams import Message
from sim.service.vehicle import SimVehicle, VehicleStats

__all__ = [
    "DEFAULT_ENDPOINT",
    "PEER_TIMEOUT_S",
    "ErrorLog",
    "Link",
    "RunResult",
    "run",
    "stop_on_signals",
]

DEFAULT_ENDPOINT = "udpin:127.0.0.1:14660"
PEER_TIMEOUT_S = 5.0  # udpin: drop a silent peer after this when another is active
DATAGRAM_BYTES = 1200  # UDP: messages sent together share datagrams up to this size
LOCKSTEP_POLL_S = 2e-3  # lockstep: poll this long for the next command before sleeping [s]
MAX_LAG_S = 0.1  # real time: skip ahead when the physics is this far behind the clock
ERROR_LOG_PERIOD_S = 1.0  # at most one traceback per error kind and this period [s]


class ErrorLog:
    """Rate-limited log of survived errors: per kind (e.g. "pack error"), at most one line
    with the traceback per ``period_s`` [s] of ``clock``; the ones in between are counted
    and their number is told with the next line (or by :meth:`flush`)."""

    def __init__(
        self,
        out: TextIO,
        clock: Callable[[], float] = time.monotonic,
        period_s: float = ERROR_LOG_PERIOD_S,
    ) -> None:
        self.out = out
        self.clock = clock
        self.period_s = period_s
        self._last: dict[str, float] = {}  # kind -> clock time of its last line
        self._suppressed: dict[str, int] = {}  # kind -> not logged since that line

    def report(self, kind: str, what: str, exc: BaseException) -> None:
        """Log `kind: what: exc` with its traceback, unless that kind was logged less than
        period_s ago (then it is only counted)."""
        now = self.clock()
        last = self._last.get(kind)
        if last is not None and now - last < self.period_s:
            self._suppressed[kind] = self._suppressed.get(kind, 0) + 1
            return
        self._last[kind] = now
        n = self._suppressed.pop(kind, 0)
        more = f" ({n} more suppressed since the last one)" if n else ""
        print(f"mavctl sim: {kind}: {what}: {exc!r}{more}", file=self.out)
        self.out.write("".join(traceback.format_exception(exc)))
        self.out.flush()

    def flush(self) -> None:
        """Tell the numbers still suppressed (at exit)."""
        for kind, n in self._suppressed.items():
            print(f"mavctl sim: {kind}: {n} more suppressed", file=self.out, flush=True)
        self._suppressed.clear()


class Link:
    """The endpoint: receive valid messages, send message objects.

    UDP (udpin/udpout): each datagram is read with its sender address and parsed on its own
    (a truncated or garbage datagram cannot swallow the next one); only a sender of a valid
    MAVLink message becomes a peer of udpin. Other links (tcp, serial) use pymavlink's
    stream parser with robust parsing. Errors go to ``stats`` and ``errors``.
    """

    def __init__(
        self,
        conn: Any,
        stats: VehicleStats,
        on_text: Callable[[Message], None] | None = None,
        errors: ErrorLog | None = None,
    ) -> None:
        self.conn = conn
        self.stats = stats
        self.on_text = on_text  # called with every STATUSTEXT sent
        self.errors = errors if errors is not None else ErrorLog(sys.stderr)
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
        for the peer; MAVLink parsers take several messages per datagram). A message that
        cannot be packed is dropped, counted (pack_errors) and logged; the others go out."""
        mav = self.conn.mav
        chunk = bytearray()
        for m in msgs:
            if self.on_text is not None and m.get_type() == "STATUSTEXT":
                self.on_text(m)
            try:
                buf = fastlink.pack(m, mav)
            except Exception as exc:
                self.stats.pack_errors += 1
                self.errors.report("pack error", f"cannot pack {m.get_type()}", exc)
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
        except Exception as exc:
            self.stats.send_errors += 1
            self.errors.report("send error", f"cannot write {len(data)} bytes", exc)


@dataclass
class RunResult:
    """What :func:`run` reports: sim time [s], steps, wall time [s], the counters."""

    t_s: float
    steps: int
    wall_s: float
    stats: VehicleStats = field(default_factory=VehicleStats)
    # lockstep: the round trip state -> command [ms] (RoundTrip.summary_ms; {} in real time)
    rtt_ms: dict[str, Any] = field(default_factory=dict)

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
            f"{s.pack_errors} pack errors, {s.send_errors} send errors, "
            f"{s.watchdog_cuts} watchdog cuts, {s.overruns} overruns, "
            f"{s.state_resends} state re-sends)"
        )

    def as_dict(self) -> dict[str, Any]:
        """The figures and every counter (``--stats-json``); ``errors`` is the sum of the
        error counters (VehicleStats.ERRORS), 0 in a clean run."""
        return {
            "t_s": self.t_s,
            "steps": self.steps,
            "wall_s": self.wall_s,
            "real_time_factor": self.real_time_factor,
            "errors": self.stats.errors,
            "counters": self.stats.as_dict(),
            "rtt_ms": self.rtt_ms,
        }


@contextmanager
def stop_on_signals() -> Iterator[Callable[[], bool]]:
    """SIGINT/SIGTERM set a flag instead of killing the process; yields the flag's reader
    (``should_stop`` of :func:`run`); the previous handlers are restored on exit. Outside
    the main thread no handler can be installed and the reader stays False."""
    stop = [False]

    def on_signal(signum: int, frame: Any) -> None:
        stop[0] = True

    previous = {}
    for sig in (signal.SIGINT, signal.SIGTERM):
        try:
            previous[sig] = signal.signal(sig, on_signal)
        except ValueError:  # not the main thread: no handlers
            pass
    try:
        yield lambda: stop[0]
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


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
    the survived errors (rate-limited, :class:`ErrorLog` on ``clock``) are also written to
    ``log`` (default stderr)."""
    log = log if log is not None else sys.stderr

    def echo(m: Message) -> None:
        severity = mavlink.enums["MAV_SEVERITY"][m.severity].name.removeprefix("MAV_SEVERITY_")
        print(f"mavctl sim: t = {vehicle.t_s:.3f} s: {severity}: {m.text}", file=log, flush=True)

    errors = ErrorLog(log, clock)
    link = Link(conn, vehicle.stats, on_text=echo, errors=errors)
    stats = vehicle.stats
    wall0 = clock()

    def pump(limit: int) -> None:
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
                    errors.report("handler error", f"handling {msg.get_type()}", exc)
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
    errors.flush()
    rtt_ms = vehicle.round_trip.summary_ms() if vehicle.lockstep else {}
    return RunResult(vehicle.t_s, vehicle.steps, clock() - wall0, stats, rtt_ms)
