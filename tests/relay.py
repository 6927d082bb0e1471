"""A seeded, faulty UDP relay on 127.0.0.1 for the fault tests.

    with UdpRelay(target_port=sim_port, up=Faults(loss=0.05), down=Faults(loss=0.05)) as relay:
        ...  # the client (e.g. the controller, udpout) sends to 127.0.0.1:relay.port

Topology: a client sends to the relay's ``port``; the relay forwards each datagram ("up") from
a second socket of its own to ``target_port`` (e.g. a udpin simulator, whose peer is then
the relay); what the target sends back to that socket goes "down" to the last client address
seen. Each direction has its own :class:`Faults`, drawn from one seeded
``numpy.random.Generator`` in arrival order: loss, duplication, a fixed delay plus a uniform
jitter (a jitter larger than the gaps between datagrams reorders them). Assign ``relay.up``
or ``relay.down`` at any time to change the faults (e.g. ``Faults(loss=1.0)`` cuts that
direction). ``relay.counts["up" | "down"]`` counts what was received, dropped, duplicated
and delivered. One thread serves both sockets; ``close()`` (or leaving the ``with``)
stops it, bounded in time.
"""

from __future__ import annotations

import heapq
import os
import pty
import select
import socket
import threading
import time
import tty
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass

import numpy as np

__all__ = ["Counts", "Faults", "UdpRelay", "pty_bridge"]

HOST = "127.0.0.1"
POLL_S = 0.01  # the thread checks for close() at least this often [s]
BRIDGE_BURST_S = 2e-3  # pty_bridge with a baud rate: the most a line passes at once [s worth]


@dataclass(frozen=True)
class Faults:
    """The faults of one direction: loss and duplicate probabilities in [0, 1], a fixed
    one-way delay [s] and a uniform jitter in [0, jitter_s] added to it [s]."""

    loss: float = 0.0
    duplicate: float = 0.0
    delay_s: float = 0.0
    jitter_s: float = 0.0

    def __post_init__(self) -> None:
        if not (0.0 <= self.loss <= 1.0 and 0.0 <= self.duplicate <= 1.0):
            raise ValueError(f"probabilities must be in [0, 1]: {self}")
        if not (self.delay_s >= 0.0 and self.jitter_s >= 0.0):
            raise ValueError(f"delay and jitter must be >= 0: {self}")


@dataclass
class Counts:
    """Datagrams of one direction: received by the relay, dropped, duplicated (one extra
    copy each), delivered (copies included)."""

    received: int = 0
    dropped: int = 0
    duplicated: int = 0
    delivered: int = 0


class UdpRelay:
    """Relays UDP between a client and 127.0.0.1:``target_port`` with seeded faults."""

    def __init__(
        self, target_port: int, up: Faults = Faults(), down: Faults = Faults(), seed: int = 0
    ) -> None:
        self.up, self.down = up, down
        self.counts = {"up": Counts(), "down": Counts()}
        self._rng = np.random.default_rng(seed)
        self._target = (HOST, target_port)
        self._client: tuple[str, int] | None = None
        self._front = self._socket()  # the client's side
        self._back = self._socket()  # the target's side
        self.port = self._front.getsockname()[1]
        self._due: list[tuple[float, int, str, bytes]] = []  # (time, seq, direction, data)
        self._seq = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._serve, name="udp-relay", daemon=True)
        self._thread.start()

    @staticmethod
    def _socket() -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        s.bind((HOST, 0))
        s.setblocking(False)
        return s

    def __enter__(self) -> UdpRelay:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop the thread (within about POLL_S) and close both sockets."""
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._front.close()
        self._back.close()

    # ------------------------------------------------------------------ the thread
    def _serve(self) -> None:
        socks = [self._front, self._back]
        while not self._stop.is_set():
            now = time.monotonic()
            wait = POLL_S if not self._due else min(POLL_S, max(0.0, self._due[0][0] - now))
            readable = select.select(socks, [], [], wait)[0]
            for sock in readable:
                self._drain(sock)
            self._deliver_due(time.monotonic())

    def _drain(self, sock: socket.socket) -> None:
        while True:
            try:
                data, addr = sock.recvfrom(65535)
            except (BlockingIOError, OSError):
                return
            if sock is self._front:
                self._client = addr
                self._accept("up", data)
            elif addr == self._target:
                self._accept("down", data)

    def _accept(self, direction: str, data: bytes) -> None:
        faults = self.up if direction == "up" else self.down
        counts = self.counts[direction]
        counts.received += 1
        rng = self._rng
        if faults.loss and rng.random() < faults.loss:
            counts.dropped += 1
            return
        copies = 1
        if faults.duplicate and rng.random() < faults.duplicate:
            counts.duplicated += 1
            copies = 2
        now = time.monotonic()
        for _ in range(copies):
            jitter = rng.uniform(0.0, faults.jitter_s) if faults.jitter_s else 0.0
            delay = faults.delay_s + jitter
            if delay == 0.0:
                self._send(direction, data)
            else:
                self._seq += 1
                heapq.heappush(self._due, (now + delay, self._seq, direction, data))

    def _deliver_due(self, now: float) -> None:
        while self._due and self._due[0][0] <= now:
            _, _, direction, data = heapq.heappop(self._due)
            self._send(direction, data)

    def _send(self, direction: str, data: bytes) -> None:
        if direction == "up":
            sock, dest = self._back, self._target
        else:
            sock, dest = self._front, self._client
        if dest is None:
            return
        try:
            sock.sendto(data, dest)
        except OSError:  # the peer's port is closed (ICMP): like a loss on the wire
            return
        self.counts[direction].delivered += 1


@contextmanager
def pty_bridge(
    tap: Callable[[bytes], None] | None = None,
    baud: int | None = None,
    counts: dict[str, int] | None = None,
) -> Iterator[list[str]]:
    """Two serial devices wired together (as socat pty,raw pty,raw would do): yields their
    two names. tap, if given, sees every chunk written on the second device (the bytes its
    user sends), before the bridge passes it on. baud, if given, makes each direction a
    line of that rate with 8N1: at most baud / 10 bytes per second pass (a token bucket of
    BRIDGE_BURST_S worth of bytes), the rest queues. counts, if given, gets the bytes passed
    on from each device, keyed by its name. Stopped and closed on exit."""
    fds = [pty.openpty() for _ in range(2)]
    for _, slave in fds:
        tty.setraw(slave)
    names = [os.ttyname(slave) for _, slave in fds]
    stop = threading.Event()
    rate = None if baud is None else baud / 10.0  # [B/s] each way
    if counts is not None:
        counts.update(dict.fromkeys(names, 0))

    def bridge() -> None:
        (ma, _), (mb, _) = fds
        peer = {ma: mb, mb: ma}
        name = {ma: names[0], mb: names[1]}
        queue = {ma: bytearray(), mb: bytearray()}  # read from fd, not yet passed on
        credit = dict.fromkeys(queue, 0.0)  # [B] the line may pass now
        burst = 0.0 if rate is None else max(rate * BRIDGE_BURST_S, 1.0)
        last = time.monotonic()
        while not stop.is_set():
            waiting = any(queue.values())
            ready, _, _ = select.select([ma, mb], [], [], 2e-4 if waiting else 0.05)
            for fd in ready:
                try:
                    data = os.read(fd, 65536)
                except OSError:
                    continue
                if fd == mb and tap is not None:
                    tap(data)
                queue[fd] += data
            now = time.monotonic()
            for fd, q in queue.items():
                if rate is None:
                    n = len(q)
                else:  # the line's budget grows at `rate`, up to one burst
                    credit[fd] = min(credit[fd] + (now - last) * rate, burst)
                    n = min(len(q), int(credit[fd]))
                    credit[fd] -= n
                if n:
                    try:
                        written = os.write(peer[fd], bytes(q[:n]))
                    except OSError:
                        written = n  # the other side is gone: like a broken line
                    if rate is not None:
                        credit[fd] += n - written
                    del q[:written]
                    if counts is not None:
                        counts[name[fd]] += written
            last = now

    thread = threading.Thread(target=bridge, daemon=True)
    thread.start()
    try:
        yield names
    finally:
        stop.set()
        thread.join(timeout=2)
        for m, s in fds:
            os.close(m)
            os.close(s)
