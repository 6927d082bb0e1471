"""Helpers for driving MAVProxy headless as the ground station in tests.

MAVProxy reads its commands from standard input only in its interactive mode: with
--daemon or --non-interactive its main thread just sleeps and stdin is never read, and
--cmd runs before the vehicle is seen. So MAVProxy is started *without* those options,
with stdin a pipe (on Linux its prompt is plain input(), which reads a pipe line by line;
EOF on stdin makes it exit) and stdout read line by line in a thread (-u: unbuffered).
Telemetry is observed on a second output of MAVProxy (--out udpout:...): MAVProxy forwards
everything the vehicle sends there, so the test sees what the ground station sees without
taking the controller's GCS port.
"""

from __future__ import annotations

import math
import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from mavctl.link.dialect import mavlink, open_link

ROOT = Path(__file__).resolve().parent.parent
ENV = {**os.environ, "PYTHONPATH": str(ROOT), "PYTHONUNBUFFERED": "1"}


class Processes:
    """Subprocesses (each in its own session) that are always stopped, output kept."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: dict[str, subprocess.Popen] = {}
        self._logs: dict[str, object] = {}

    def start(self, name: str, cmd: list[str], **kw) -> subprocess.Popen:
        if "stdout" not in kw:
            log = self._logs[name] = open(self.tmp / f"{name}.log", "w")  # noqa: SIM115
            kw["stdout"], kw["stderr"] = log, subprocess.STDOUT
        p = subprocess.Popen(cmd, env=ENV, cwd=ROOT, start_new_session=True, **kw)
        self.procs[name] = p
        return p

    def mavctl(self, name: str, args: list[str]) -> subprocess.Popen:
        return self.start(name, [sys.executable, "-m", "mavctl.cli", *args])

    def output(self, name: str) -> str:
        path = self.tmp / f"{name}.log"
        return path.read_text() if path.exists() else ""

    def stop(self, name: str) -> None:
        """SIGTERM, then SIGKILL to the process group of the process started here."""
        p = self.procs.pop(name)
        if p.stdin is not None:
            try:
                p.stdin.close()
            except OSError:
                pass
        if p.poll() is None:
            p.send_signal(signal.SIGTERM)
            try:
                p.wait(timeout=5)
            except subprocess.TimeoutExpired:
                pass
        try:
            os.killpg(p.pid, signal.SIGKILL)  # its own session: only what it started
        except ProcessLookupError:
            pass
        p.wait(timeout=10)
        if name in self._logs:
            self._logs.pop(name).close()

    def stop_all(self) -> None:
        for name in reversed(list(self.procs)):
            self.stop(name)


class MavProxy:
    """A MAVProxy process driven through stdin; its stdout kept as lines (and a log)."""

    def __init__(self, procs: Processes, args: list[str], name: str = "mavproxy") -> None:
        self.name = name
        self.lines: list[str] = []
        self._cond = threading.Condition()
        self._log = open(procs.tmp / f"{name}.log", "w")  # noqa: SIM115
        cmd = [sys.executable, "-u", "-m", "MAVProxy.mavproxy", *args]
        self.proc = procs.start(
            name,
            cmd,
            stdin=subprocess.PIPE,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            bufsize=1,
        )
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        for line in self.proc.stdout:
            line = line.rstrip("\n")
            self._log.write(line + "\n")
            self._log.flush()
            with self._cond:
                self.lines.append(line)
                self._cond.notify_all()
        self._log.close()
        with self._cond:
            self._cond.notify_all()

    def send(self, command: str) -> int:
        """Type one command; returns the output line index from which its answer can come."""
        with self._cond:
            start = len(self.lines)
        self.proc.stdin.write(command + "\n")
        self.proc.stdin.flush()
        return start

    def wait_for(self, pattern: str, timeout_s: float, start: int = 0) -> re.Match:
        """The first output line from index `start` on that matches the regex `pattern`."""
        rx = re.compile(pattern)
        end = time.monotonic() + timeout_s
        i = start
        with self._cond:
            while True:
                while i < len(self.lines):
                    m = rx.search(self.lines[i])
                    if m is not None:
                        return m
                    i += 1
                left = end - time.monotonic()
                if left <= 0 or (self.proc.poll() is not None and not self._thread.is_alive()):
                    raise AssertionError(
                        f"MAVProxy printed no line matching {pattern!r} in {timeout_s} s "
                        f"(exit code {self.proc.poll()}); its output:\n" + self.text()
                    )
                self._cond.wait(min(left, 0.2))

    def text(self) -> str:
        with self._cond:
            return "\n".join(self.lines)


class Observer:
    """Every message MAVProxy forwards to its --out udpout port, in order of arrival."""

    def __init__(self, port: int) -> None:
        self.conn = open_link(f"udpin:127.0.0.1:{port}", 254, 1)
        self.msgs: list = []
        self._cond = threading.Condition()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._read, daemon=True)
        self._thread.start()

    def _read(self) -> None:
        while not self._stop.is_set():
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is None or m.get_type() == "BAD_DATA":
                continue
            with self._cond:
                self.msgs.append(m)
                self._cond.notify_all()

    def wait(self, cond, timeout_s: float, start: int = 0):
        """The index of the first message from `start` on for which cond(msg) holds."""
        end = time.monotonic() + timeout_s
        i = start
        with self._cond:
            while True:
                while i < len(self.msgs):
                    if cond(self.msgs[i]):
                        return i
                    i += 1
                left = end - time.monotonic()
                if left <= 0:
                    return None
                self._cond.wait(min(left, 0.2))

    def of_type(self, kind: str) -> list[tuple[int, object]]:
        with self._cond:
            return [(i, m) for i, m in enumerate(self.msgs) if m.get_type() == kind]

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.conn.close()


def from_vehicle(m) -> bool:
    return m.get_srcSystem() == 1 and m.get_srcComponent() == 1


def is_armed(heartbeat) -> bool:
    return bool(heartbeat.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


# ------------------------------------------------------------------ QGC WPL 110 files
WPL_HEADER = "QGC WPL 110"


def write_wpl(path: Path, items: list[tuple]) -> None:
    """items: (frame, command, p1, p2, p3, p4, x/lat, y/lon, z); item 0 is current."""
    rows = [WPL_HEADER]
    for seq, (frame, command, p1, p2, p3, p4, x, y, z) in enumerate(items):
        cur = 1 if seq == 0 else 0
        rows.append(
            "\t".join(
                [str(seq), str(cur), str(frame), str(command)]
                + [f"{v:.8f}" for v in (p1, p2, p3, p4)]
                + [f"{x:.8f}", f"{y:.8f}", f"{z:.6f}", "1"]
            )
        )
    path.write_text("\n".join(rows) + "\n")


def read_wpl(path: Path) -> list[tuple]:
    """(frame, command, p1..p4, x, y, z) of each item of a QGC WPL 110 file."""
    lines = path.read_text().split("\n")
    assert lines[0].strip() == WPL_HEADER, lines[0]
    items = []
    for line in lines[1:]:
        f = line.split()
        if not f:
            continue
        items.append((int(f[2]), int(f[3]), *(float(v) for v in f[4:11])))
    return items


def same_items(a: list[tuple], b: list[tuple], tol: float = 1e-6) -> bool:
    """The same items: frame and command equal, parameters and position within tol."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        if x[:2] != y[:2] or len(x) != len(y):
            return False
        if not all(math.isclose(u, v, abs_tol=tol) for u, v in zip(x[2:], y[2:], strict=True)):
            return False
    return True
