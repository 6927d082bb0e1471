"""Soak: bad MAVLink thrown at both processes while they fly (issue 7, "Bad input").

Starts `mavctl sim` and `mavctl run` on free 127.0.0.1 ports, flies an armed hover at 2 m
in OFFBOARD (a setpoint first, then OFFBOARD, then arm, as mavctl/experiments/demo.py does), then
sends
--count datagrams (default 100,000) to EACH of three targets:

* the controller's GCS port: random bytes, frames with a bad CRC, truncated frames,
  MAVLink 1 frames, commands / setpoints / parameter sets / mission uploads addressed to
  another system or component (any command: LAND, disarm with the force code, ...), and
  messages addressed to the controller whose values are NaN, inf, huge or out of range
  (setpoints with NaN/inf, parameter sets, mission items, and commands whose NaN
  parameters must be refused). Valid in-range commands are NOT sent: they would fly the
  vehicle, which is not bad input.
* the controller's vehicle port (its vehicle-link socket; the soak sits between the two
  processes as a UDP relay, so it knows that port and sees every rotor command): random
  bytes, bad CRC, truncated, MAVLink 1 and unrelated frames, plus a few (0.2 %)
  valid-looking state pairs carrying NaN or an out-of-range (1e30 m) position, half of
  them at the current vehicle time, half at a random time. A *valid* finite state from a
  third address would be flown; that is the unsigned vehicle link's documented limit.
* the simulator's endpoint: random bytes, bad CRC, truncated, MAVLink 1 frames, commands
  for another system/component, HIL_ACTUATOR_CONTROLS and SET_ACTUATOR_CONTROL_TARGET with
  NaN / inf / huge controls and random flags, SET_MESSAGE_INTERVAL / GET_MESSAGE_INTERVAL /
  REQUEST_MESSAGE with absurd values (NaN, inf, 1e30, 2^31, -2, 0.5), TIMESYNC.

Mode: lockstep by default (both processes; the physics is then deterministic and a
loaded machine slows the run down instead of starving the 1 kHz loops, so the verdict does
not depend on the machine), `--real-time` for the wall-clock mode (there the simulator also
applies the foreign HIL_ACTUATOR_CONTROLS until the controller's next command; in lockstep
it ignores those whose time is not the step's).

Pacing: rate-limited, --rate datagrams per second per target (default 500, so 1,500/s in
all), spread evenly; the three streams run at the same time. This keeps the real-time
loops (1 kHz in both processes) fed on a 2-core machine: the point is bad input, not a
denial of service. `--rate 0` sends as fast as possible.

Checked, the run fails (exit 1) otherwise:
* both processes alive at the end (and they exit cleanly on SIGTERM);
* every HIL_ACTUATOR_CONTROLS the controller sends: controls finite and in [0, 1];
* every float the controller reports to the GCS (LOCAL_POSITION_NED, ATTITUDE,
  ATTITUDE_QUATERNION, GLOBAL_POSITION_INT, VFR_HUD, ...) finite;
* the simulator's --trace-csv: state finite, applied commands u_i in [0, u_max];
* at the end still armed in OFFBOARD, hovering within --max-error (default 1 m) of the
  target (the mean of the last second of LOCAL_POSITION_NED).

Prints a summary table: datagrams per target and kind, replies, the controller's
--stats-json counters and the simulator's summary, final position error, alive yes/no.

    python scripts/soak.py                      # 100,000 per target (about 200 s)
    python scripts/soak.py --count 5000         # CI
    python scripts/soak.py --real-time --seed 3
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import os
import re
import select
import signal
import socket
import subprocess
import sys
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))
os.environ.setdefault("MAVLINK20", "1")

from mavctl.link import fastlink  # noqa: E402
from mavctl.link.dialect import mavlink  # noqa: E402
from mavctl.model.loader import load_airframe, resolve_params_path  # noqa: E402

A = mavlink
HOVER_NED = (0.0, 0.0, -2.0)
MASK_POS_YAW = 0b100111111000  # position + yaw
STATE_NAN_SHARE = 0.002  # of the vehicle-port datagrams: NaN / out-of-range state pairs
CHECKED_TELEMETRY = (
    "LOCAL_POSITION_NED",
    "ATTITUDE",
    "ATTITUDE_QUATERNION",
    "GLOBAL_POSITION_INT",
    "VFR_HUD",
    "POSITION_TARGET_LOCAL_NED",
    "HOME_POSITION",
    "ACTUATOR_OUTPUT_STATUS",
)
F32_MAX = 3.4028234663852886e38
ABSURD = [math.nan, math.inf, -math.inf, 1e30, -1e30, F32_MAX, -F32_MAX]
INT_BITS = {"int8_t": 7, "uint8_t": 8, "int16_t": 15, "uint16_t": 16, "int32_t": 31}
INT_BITS |= {"uint32_t": 32, "int64_t": 63, "uint64_t": 64}


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def udp_socket() -> socket.socket:
    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    s.setblocking(False)
    s.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
    return s


# --------------------------------------------------------------------------- bad datagrams


class Garbage:
    """Seeded generator of the bad datagrams, by target and kind."""

    def __init__(self, seed: int) -> None:
        self.rng = np.random.default_rng(seed)
        self.enc = mavlink.MAVLink(None, 255, 190)
        self.veh = mavlink.MAVLink(None, 1, 1)  # posing as the vehicle
        self.vehicle_t_ms = 0  # the current vehicle time (sniffed), for plausible states

    # values
    def floats(self, absurd: float = 0.5) -> float:
        if self.rng.random() < absurd:
            return float(self.rng.choice(ABSURD))
        return float(self.rng.normal() * 100)

    def value(self, ftype: str, length: int):
        r = self.rng
        if ftype in ("float", "double"):
            return self.floats()
        if ftype == "char":
            return bytes(r.integers(0, 256, size=int(r.integers(0, max(1, length) + 1))).tolist())
        bits = INT_BITS[ftype]
        lo, hi = (-(2**bits), 2**bits - 1) if ftype.startswith("int") else (0, 2**bits - 1)
        return int(r.choice([lo, hi, 0, 1, lo + int(r.random() * (hi - lo))]))

    def message(self, name: str, **fixed):
        cls = getattr(mavlink, f"MAVLink_{name.lower()}_message")
        lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
        args = []
        for f, t in zip(cls.fieldnames, cls.fieldtypes, strict=True):
            if f in fixed:
                args.append(fixed[f])
            elif lengths[f] and t != "char":
                args.append([self.value(t, 0) for _ in range(lengths[f])])
            else:
                args.append(self.value(t, lengths[f]))
        return cls(*args)

    def frame(self, msg, src=None, mavlink1: bool = False) -> bytes | None:
        src = src or self.enc
        try:
            buf = bytes(msg.pack(src, force_mavlink1=mavlink1))
        except Exception:  # noqa: BLE001 - not encodable: draw again
            return None
        src.seq = (src.seq + 1) % 256
        return buf

    # the generic kinds
    def random_bytes(self, _target: str) -> bytes:
        n = int(self.rng.integers(1, 300))
        data = bytearray(self.rng.integers(0, 256, size=n).tolist())
        if self.rng.random() < 0.5:  # start like a frame: the parser has to look further
            data[0] = int(self.rng.choice([0xFD, 0xFE]))
        return bytes(data)

    def bad_crc(self, target: str) -> bytes:
        buf = bytearray(self.valid_frame(target))
        buf[-1 - int(self.rng.integers(0, 2))] ^= int(self.rng.integers(1, 256))
        return bytes(buf)

    def truncated(self, target: str) -> bytes:
        buf = self.valid_frame(target)
        return buf[: int(self.rng.integers(1, len(buf)))]

    def mavlink1(self, target: str) -> bytes:
        for _ in range(20):
            buf = self.frame(self.harmless(target), mavlink1=True)
            if buf is not None:
                return buf
        return self.frame(self.enc.heartbeat_encode(6, 8, 0, 0, 0), mavlink1=True)

    def valid_frame(self, target: str) -> bytes:
        for _ in range(20):
            buf = self.frame(self.harmless(target))
            if buf is not None:
                return buf
        return self.frame(self.enc.heartbeat_encode(6, 8, 0, 0, 0))

    def harmless(self, target: str):
        """A message that does nothing wrong if it arrives intact (the frame kinds corrupt
        it; MAVLink 1 sends it whole)."""
        if target == "vehicle":
            name = str(self.rng.choice(["HEARTBEAT", "TIMESYNC", "PARAM_VALUE", "SYS_STATUS"]))
            return self.message(name, tc1=1) if name == "TIMESYNC" else self.message(name)
        return self.for_other_system() if self.rng.random() < 0.5 else self.bad_values(target)

    def for_other_system(self):
        """Anything, including commands that would land or disarm, for another system or
        component."""
        r = self.rng
        ts, tc = [(2, 1), (1, 2), (2, 2), (255, 1), (1, 190)][int(r.integers(0, 5))]
        name = str(
            r.choice(
                [
                    "COMMAND_LONG",
                    "COMMAND_INT",
                    "SET_POSITION_TARGET_LOCAL_NED",
                    "PARAM_SET",
                    "MISSION_COUNT",
                    "SET_ACTUATOR_CONTROL_TARGET",
                    "SET_MODE",
                ]
            )
        )
        fixed = {"target_system": ts, "target_component": tc}
        if name == "SET_MODE":
            fixed = {"target_system": 2}
        if name.startswith("COMMAND"):
            fixed["command"] = int(r.choice([400, 21, 20, 176, 511, 512, 179, 185]))
        if name == "SET_ACTUATOR_CONTROL_TARGET":
            fixed["group_mlx"] = 0
        return self.message(name, **fixed)

    def bad_values(self, target: str):
        """A message addressed to `target` whose values are NaN, inf, huge or out of range."""
        r = self.rng
        to = {"target_system": 1, "target_component": 1}
        if target == "sim":
            kind = int(r.integers(0, 4))
            if kind == 0:
                controls = [self.floats(0.8) for _ in range(16)]
                return self.message("HIL_ACTUATOR_CONTROLS", controls=controls)
            if kind == 1:
                controls = [self.floats(0.8) for _ in range(8)]
                return self.message("SET_ACTUATOR_CONTROL_TARGET", controls=controls, **to)
            if kind == 2:
                return self.message("TIMESYNC")
            command = int(r.choice([511, 510, 512]))
            p1 = float(r.choice([31.0, 32.0, 30.0, 105.0, math.nan, math.inf, 1e30, -1.0]))
            p2 = float(r.choice([math.nan, math.inf, -math.inf, 1e30, 2.0**31, -2.0, 0.5]))
            return self.enc.command_long_encode(1, 1, command, 0, p1, p2, *[self.floats()] * 5)
        kind = int(r.integers(0, 5))
        if kind == 0:  # a setpoint with a NaN/inf in a used field: refused
            v = [float(r.choice([math.nan, math.inf, -math.inf])) for _ in range(3)]
            return self.enc.set_position_target_local_ned_encode(
                0, 1, 1, 1, MASK_POS_YAW, *v, 0, 0, 0, 0, 0, 0, self.floats(), 0
            )
        if kind == 1:  # a parameter set to NaN / inf / huge / negative: refused
            from mavctl.model.schema import PARAMS

            spec = PARAMS[int(r.integers(0, len(PARAMS)))]
            value = float(r.choice([math.nan, math.inf, -math.inf, 1e30, -1e30, -1.0]))
            return self.enc.param_set_encode(1, 1, spec.name.encode(), value, 9)
        if kind == 2:  # a mission upload's items with absurd values (never started)
            if r.random() < 0.3:
                return self.enc.mission_count_encode(1, 1, int(r.integers(1, 4)), 0)
            return self.message("MISSION_ITEM_INT", seq=int(r.integers(0, 3)), mission_type=0, **to)
        if kind == 3:  # commands whose NaN parameters must be refused
            command = int(r.choice([400, 176, 178, 179, 511, 512]))
            p = [math.nan] * 7
            return self.enc.command_long_encode(1, 1, command, 0, *p)
        return self.message("HEARTBEAT", type=int(r.integers(0, 40)))

    def bad_state(self) -> list[bytes]:
        """A valid-looking state pair with NaN or 1e30 values (current or random time)."""
        r = self.rng
        t = self.vehicle_t_ms + 1 if r.random() < 0.5 else int(r.integers(0, 2**32))
        bad = float(r.choice([math.nan, math.inf, 1e30]))
        q = [1.0, 0.0, 0.0, 0.0] if r.random() < 0.5 else [bad, 0.0, 0.0, 0.0]
        att = self.veh.attitude_quaternion_encode(t, *q, 0.0, 0.0, 0.0)
        pos = self.veh.local_position_ned_encode(t, bad, 0.0, -2.0, 0.0, 0.0, 0.0)
        return [self.frame(att, self.veh) + self.frame(pos, self.veh)]

    KINDS = {
        "gcs": ("random_bytes", "bad_crc", "truncated", "mavlink1", "other_target", "bad_values"),
        "vehicle": ("random_bytes", "bad_crc", "truncated", "mavlink1", "nan_state"),
        "sim": ("random_bytes", "bad_crc", "truncated", "mavlink1", "other_target", "bad_values"),
    }

    def next(self, target: str) -> tuple[str, bytes]:
        kinds = self.KINDS[target]
        if target == "vehicle":
            kind = "nan_state" if self.rng.random() < STATE_NAN_SHARE else None
            kind = kind or kinds[int(self.rng.integers(0, len(kinds) - 1))]
        else:
            kind = kinds[int(self.rng.integers(0, len(kinds)))]
        if kind == "nan_state":
            return kind, self.bad_state()[0]
        if kind == "other_target":
            for _ in range(20):
                buf = self.frame(self.for_other_system())
                if buf is not None:
                    return kind, buf
        if kind == "bad_values":
            for _ in range(20):
                buf = self.frame(self.bad_values(target))
                if buf is not None:
                    return kind, buf
        if kind in ("other_target", "bad_values"):
            kind = "random_bytes"
        return kind, getattr(self, kind)(target)


# --------------------------------------------------------------------------- the run


class Failure(Exception):
    pass


class Soak:
    def __init__(self, args: argparse.Namespace, out: Path) -> None:
        self.args = args
        self.out = out
        self.procs: dict[str, subprocess.Popen] = {}
        self.gen = Garbage(args.seed)
        self.failures: list[str] = []
        self.sent: dict[str, Counter] = {t: Counter() for t in ("gcs", "vehicle", "sim")}
        self.replies: dict[str, Counter] = {t: Counter() for t in ("gcs", "sim")}
        self.rotor_msgs = 0
        self.rotor_bad = 0
        self.telemetry = Counter()
        self.telemetry_bad: Counter = Counter()
        self.texts: Counter = Counter()
        self.positions: list[tuple[float, tuple[float, float, float]]] = []
        self.last_hb = None
        self.ctl_vehicle_addr = None

    # processes
    def start(self) -> None:
        a = self.args
        self.p_sim, self.p_proxy, self.p_gcs = free_udp_port(), free_udp_port(), free_udp_port()
        py = [sys.executable, "-m", "mavctl.cli"]
        lock = ["--lockstep"] if a.lockstep else []
        self.trace = self.out / "sim_trace.csv"
        self.stats_json = self.out / "controller_stats.json"
        env = {**os.environ, "PYTHONPATH": str(ROOT)}
        sim = ["sim", "--endpoint", f"udpin:127.0.0.1:{self.p_sim}", "--trace-csv"]
        sim += [str(self.trace), "--airframe", a.airframe, *lock]
        ctl = ["run", "--vehicle", f"udpout:127.0.0.1:{self.p_proxy}", "--gcs"]
        ctl += [f"udpin:127.0.0.1:{self.p_gcs}", "--airframe", a.airframe, "--stats-json"]
        ctl += [str(self.stats_json), "--param-store", str(self.out / "params"), *lock]
        for name, cmd in (("sim", sim), ("controller", ctl)):
            log = open(self.out / f"{name}.log", "w")  # noqa: SIM115
            self.procs[name] = subprocess.Popen(
                py + cmd, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=ROOT
            )
        # the relay: controller <-> proxy (ctl side) | proxy (sim side) <-> sim
        self.px_ctl = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.px_ctl.bind(("127.0.0.1", self.p_proxy))
        self.px_ctl.setblocking(False)
        self.px_sim = udp_socket()
        self.gcs = udp_socket()
        self.g = {t: udp_socket() for t in ("gcs", "vehicle", "sim")}
        self.mav_ctl = mavlink.MAVLink(None)  # parses the controller's rotor commands
        self.mav_ctl.robust_parsing = True
        self.mav_simside = mavlink.MAVLink(None)
        self.mav_simside.robust_parsing = True
        self.mav_gcs = mavlink.MAVLink(None)
        self.mav_gcs.robust_parsing = True
        self.enc = mavlink.MAVLink(None, 255, A.MAV_COMP_ID_MISSIONPLANNER)
        self.mav_reply = {t: mavlink.MAVLink(None) for t in ("gcs", "sim")}
        for m in self.mav_reply.values():
            m.robust_parsing = True
        self._next_hb = 0.0
        self._next_sp = 0.0

    def alive(self) -> dict[str, bool]:
        return {name: p.poll() is None for name, p in self.procs.items()}

    def stop(self) -> dict[str, int | None]:
        codes = {}
        for name, p in self.procs.items():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
            try:
                codes[name] = p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                codes[name] = p.wait(timeout=5)
        return codes

    # the event loop: relay, GCS, and (when asked) the bad datagrams
    def pump(self, seconds: float, until=None, flood: dict | None = None) -> bool:
        end = time.monotonic() + seconds
        socks = [self.px_ctl, self.px_sim, self.gcs, self.g["gcs"], self.g["sim"]]
        while time.monotonic() < end:
            now = time.monotonic()
            if now >= self._next_hb:
                self._next_hb = now + 0.5
                self._gcs_send(self.enc.heartbeat_encode(A.MAV_TYPE_GCS, 8, 0, 0, 0))
            if now >= self._next_sp:  # the offboard setpoint stream, 20 Hz
                self._next_sp = now + 0.05
                self._gcs_send(
                    self.enc.set_position_target_local_ned_encode(
                        0, 1, 1, 1, MASK_POS_YAW, *HOVER_NED, 0, 0, 0, 0, 0, 0, 0.0, 0
                    )
                )
            timeout = 0.002
            if flood is not None:
                self._flood(flood, now)
                if flood["done"]():
                    return True
                timeout = 0.0005
            ready, _, _ = select.select(socks, [], [], timeout)
            for s in ready:
                self._receive(s)
            if until is not None and until():
                return True
        return False

    def _gcs_send(self, msg) -> None:
        self.gcs.sendto(bytes(msg.pack(self.enc)), ("127.0.0.1", self.p_gcs))
        self.enc.seq = (self.enc.seq + 1) % 256

    def _receive(self, s: socket.socket) -> None:
        for _ in range(200):
            try:
                data, addr = s.recvfrom(65535)
            except (BlockingIOError, InterruptedError):
                return
            except ConnectionRefusedError:
                continue
            if s is self.px_ctl:  # controller -> sim: check the rotor commands, forward
                self.ctl_vehicle_addr = addr
                self._check_rotor_commands(data)
                self.px_sim.sendto(data, ("127.0.0.1", self.p_sim))
            elif s is self.px_sim:  # sim -> controller
                if self.ctl_vehicle_addr is not None:
                    self.px_ctl.sendto(data, self.ctl_vehicle_addr)
                self._sniff_vehicle_time(data)
            elif s is self.gcs:
                self._check_telemetry(data)
            elif s is self.g["gcs"]:
                self._count_replies("gcs", data)
            else:
                self._count_replies("sim", data)

    def _check_rotor_commands(self, data: bytes) -> None:
        for m in fastlink.parse_datagram(self.mav_ctl, data):
            if m.get_type() != "HIL_ACTUATOR_CONTROLS":
                continue
            self.rotor_msgs += 1
            if not all(math.isfinite(c) and 0.0 <= c <= 1.0 for c in m.controls):
                self.rotor_bad += 1
                if self.rotor_bad <= 3:
                    self.failures.append(f"rotor command out of bounds: {list(m.controls)}")

    def _sniff_vehicle_time(self, data: bytes) -> None:
        if len(data) > 20 and data[0] == 0xFD and data[7] == 31:
            for m in fastlink.parse_datagram(self.mav_simside, data):
                if m.get_type() == "ATTITUDE_QUATERNION":
                    self.gen.vehicle_t_ms = m.time_boot_ms

    def _check_telemetry(self, data: bytes) -> None:
        for m in self.mav_gcs.parse_buffer(data) or []:
            kind = m.get_type()
            if kind == "BAD_DATA":
                continue
            self.telemetry[kind] += 1
            if kind == "HEARTBEAT":
                self.last_hb = m
            elif kind == "STATUSTEXT":
                self.texts[m.text] += 1
            elif kind == "LOCAL_POSITION_NED":
                self.positions.append((time.monotonic(), (m.x, m.y, m.z)))
            for f, t in zip(m.fieldnames, m.fieldtypes, strict=True):
                if t not in ("float", "double"):
                    continue
                v = getattr(m, f)
                if not all(math.isfinite(x) for x in (v if isinstance(v, list) else [v])):
                    self.telemetry_bad[kind] += 1
                    if sum(self.telemetry_bad.values()) <= 3:
                        self.failures.append(f"non-finite {kind}.{f} reported: {v}")

    def _count_replies(self, target: str, data: bytes) -> None:
        for m in self.mav_reply[target].parse_buffer(data) or []:
            kind = m.get_type()
            if kind in ("COMMAND_ACK", "STATUSTEXT", "PARAM_VALUE", "TIMESYNC", "MESSAGE_INTERVAL"):
                self.replies[target][kind] += 1
            elif kind.startswith("MISSION_"):
                self.replies[target][kind] += 1

    def _flood(self, flood: dict, now: float) -> None:
        rate = self.args.rate
        elapsed = now - flood["t0"]
        due = self.args.count if rate <= 0 else min(self.args.count, int(elapsed * rate) + 1)
        for target in ("gcs", "vehicle", "sim"):
            n = sum(self.sent[target].values())
            burst = 0
            while n < due and burst < 50:
                if target == "vehicle" and self.ctl_vehicle_addr is None:
                    break
                kind, data = self.gen.next(target)
                dest = {
                    "gcs": ("127.0.0.1", self.p_gcs),
                    "vehicle": self.ctl_vehicle_addr,
                    "sim": ("127.0.0.1", self.p_sim),
                }[target]
                try:
                    self.g[target].sendto(data, dest)
                except (BlockingIOError, ConnectionRefusedError):
                    continue  # the kernel's buffer is full: try this one again later
                self.sent[target][kind] += 1
                n += 1
                burst += 1

    # the flight
    def command(self, command: int, *params: float) -> int | None:
        p = list(params) + [0.0] * (7 - len(params))
        acks: list = []

        def got() -> bool:
            return bool(acks)

        self._gcs_send(self.enc.command_long_encode(1, 1, command, 0, *p))
        orig = self._check_telemetry

        def watch(data: bytes) -> None:
            for m in mavlink.MAVLink(None).parse_buffer(data) or []:
                if m.get_type() == "COMMAND_ACK" and m.command == command:
                    acks.append(m.result)
            orig(data)

        self._check_telemetry = watch
        try:
            self.pump(10.0, until=got)
        finally:
            self._check_telemetry = orig
        return acks[0] if acks else None

    def error_m(self, window_s: float = 1.0) -> float:
        if not self.positions:
            return math.inf
        t_end = self.positions[-1][0]
        recent = [p for t, p in self.positions if t >= t_end - window_s]
        errs = [math.dist(p, HOVER_NED) for p in recent]
        return sum(errs) / len(errs)

    def run(self) -> dict:
        self.start()
        if not self.pump(30.0, until=lambda: self.positions and self.last_hb is not None):
            raise Failure("no telemetry (HEARTBEAT, LOCAL_POSITION_NED) within 30 s")
        self.pump(0.5)  # as PX4 clients do: stream setpoints a while before OFFBOARD
        offboard = self.command(A.MAV_CMD_DO_SET_MODE, A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6)
        if offboard != A.MAV_RESULT_ACCEPTED:
            raise Failure(f"OFFBOARD refused ({offboard})")
        if self.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 1) != A.MAV_RESULT_ACCEPTED:
            raise Failure("arming refused")
        self.pump(self.args.settle)
        error_before = self.error_m()
        t0 = time.monotonic()

        def done() -> bool:
            return all(sum(self.sent[t].values()) >= self.args.count for t in self.sent)

        self.pump(math.inf, flood={"t0": t0, "done": done})
        flood_s = time.monotonic() - t0
        self.positions.clear()
        self.pump(3.0)  # settle, then the final error over the last second
        error_after = self.error_m()
        hb = self.last_hb
        armed = bool(hb and hb.base_mode & A.MAV_MODE_FLAG_SAFETY_ARMED)
        mode_ok = bool(hb and (hb.custom_mode >> 16) & 0xFF == 6)
        alive = self.alive()
        codes = self.stop()
        return {
            "error_before_m": error_before,
            "error_after_m": error_after,
            "flood_s": flood_s,
            "armed": armed,
            "offboard": mode_ok,
            "alive": alive,
            "exit_codes": codes,
        }


# --------------------------------------------------------------------------- the report


def check_trace(path: Path, airframe: str) -> tuple[int, int, float]:
    """(rows, bad rows, max u) of the simulator's trace: state finite, u_i in [0, u_max]."""
    u_max = load_airframe(resolve_params_path(airframe, "airframes")).actuator.u_max
    rows = bad = 0
    top = 0.0
    with open(path) as f:
        reader = csv.reader(f)
        header = next(reader)
        u_cols = [i for i, h in enumerate(header) if re.fullmatch(r"u_\d+", h)]
        for row in reader:
            rows += 1
            try:
                x = [float(v) for v in row]
            except ValueError:
                bad += 1
                continue
            u = [x[i] for i in u_cols]
            top = max([top, *u])
            if not all(math.isfinite(v) for v in x) or not all(0.0 <= v <= u_max for v in u):
                bad += 1
    return rows, bad, top


def sim_summary(log: Path) -> str:
    lines = [ln for ln in log.read_text().splitlines() if ln.startswith("mavctl sim: stopped")]
    return lines[-1] if lines else "(no summary: the simulator did not stop cleanly)"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--count", type=int, default=100_000, help="datagrams per target")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument(
        "--rate", type=float, default=500.0, help="datagrams/s per target (0: flat out)"
    )
    parser.add_argument(
        "--real-time",
        dest="lockstep",
        action="store_false",
        help="both processes in real time (default: lockstep)",
    )
    parser.add_argument("--airframe", default="quad_x")
    parser.add_argument("--settle", type=float, default=6.0, help="hover before the flood [s]")
    parser.add_argument("--max-error", type=float, default=1.0, help="final hover error [m]")
    parser.add_argument("--out", default=None, help="keep logs, trace and stats here")
    args = parser.parse_args(argv)
    out = Path(args.out) if args.out else Path(tempfile.mkdtemp(prefix="mavctl-soak-"))
    out.mkdir(parents=True, exist_ok=True)
    soak = Soak(args, out)
    try:
        res = soak.run()
    except Failure as exc:
        soak.stop()
        print(f"soak: FAILED before the flood: {exc} (logs in {out})")
        return 1
    except BaseException:
        soak.stop()
        raise
    failures = list(soak.failures)
    for name, ok in res["alive"].items():
        if not ok:
            failures.append(f"the {name} process died (see {out}/{name}.log)")
    for name, code in res["exit_codes"].items():
        if res["alive"][name] and code != 0:
            failures.append(f"the {name} process exited {code} on SIGTERM")
    if soak.rotor_msgs == 0:
        failures.append("no rotor command seen")
    rows, bad_rows, u_top = check_trace(soak.trace, args.airframe)
    if bad_rows:
        failures.append(f"{bad_rows} trace rows not finite or u out of [0, u_max]")
    if not res["armed"] or not res["offboard"]:
        failures.append(f"at the end armed={res['armed']} offboard={res['offboard']}")
    if not res["error_after_m"] <= args.max_error:
        failures.append(f"final hover error {res['error_after_m']:.3f} m > {args.max_error} m")
    stats = {}
    if soak.stats_json.exists():
        stats = json.loads(soak.stats_json.read_text()).get("counters", {})

    mode = "lockstep" if args.lockstep else "real time"
    print(
        f"\nsoak: seed {args.seed}, {mode}, {args.count} datagrams per target at "
        f"{'max' if args.rate <= 0 else f'{args.rate:g}/s'} ({res['flood_s']:.1f} s)\n"
    )
    print("| target | sent | by kind | replies |")
    print("|---|---|---|---|")
    for target, c in soak.sent.items():
        kinds = ", ".join(f"{k} {n}" for k, n in sorted(c.items()))
        rep = soak.replies.get(target)
        reps = ", ".join(f"{k} {n}" for k, n in sorted(rep.items())) if rep else "-"
        print(f"| {target} | {sum(c.values())} | {kinds} | {reps} |")
    print()
    print("| check | result |")
    print("|---|---|")
    alive = ", ".join(f"{n} {'yes' if ok else 'NO'}" for n, ok in res["alive"].items())
    print(f"| alive at the end | {alive} (exit codes {res['exit_codes']}) |")
    print(
        f"| controller rotor commands (HIL_ACTUATOR_CONTROLS) | {soak.rotor_msgs} seen, "
        f"{soak.rotor_bad} non-finite or outside [0, 1] |"
    )
    n_tel = sum(soak.telemetry[k] for k in CHECKED_TELEMETRY)
    print(
        f"| GCS telemetry floats | {sum(soak.telemetry.values())} messages ({n_tel} state), "
        f"{sum(soak.telemetry_bad.values())} with a non-finite float |"
    )
    print(f"| simulator trace | {rows} rows, {bad_rows} bad, max u {u_top:.1f} |")
    print(f"| controller counters (--stats-json) | {json.dumps(stats)} |")
    print(f"| simulator summary | {sim_summary(out / 'sim.log')} |")
    print(
        f"| hover error before / after the flood | {res['error_before_m']:.3f} m / "
        f"{res['error_after_m']:.3f} m (armed {res['armed']}, OFFBOARD {res['offboard']}) |"
    )
    top_texts = ", ".join(f"{t!r} x{n}" for t, n in soak.texts.most_common(6))
    print(f"| STATUSTEXT received (top) | {top_texts or '-'} |")
    print()
    if failures:
        print("soak: FAILED:")
        for f in failures:
            print(f"  - {f}")
        print(f"(logs in {out})")
        return 1
    print(f"soak: OK (logs in {out})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
