"""The two processes over real sockets (loopback only) and a serial link (a pty pair).

Every process is started as a real subprocess and always killed at the end; every wait
is bounded. Ports are free ports picked at run time, so tests can run in parallel.
Bounds (documented in the README): in lockstep the vehicle reaches a 1.41 m target
within 0.05 m in 8 s of vehicle time; a real-time hover holds its target within 0.15 m.
"""

from __future__ import annotations

import csv
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import pytest
from relay import pty_bridge

from mavctl.core.controller import FlightController
from mavctl.core.so3 import heading_of
from mavctl.core.state import Setpoint, VehicleState
from mavctl.experiments.demo import free_udp_port
from mavctl.link.dialect import mavlink, open_link
from mavctl.link.vehicle_link import StateAssembler, decode_rotor_commands, send_state
from mavctl.model.loader import load_airframe, load_gains
from mavctl.service.app import ERROR_COUNTERS

ROOT = Path(__file__).resolve().parent.parent
PY = [sys.executable, "-m", "mavctl.cli"]
QUAD = load_airframe(ROOT / "params/airframes/quad_x.toml")
ENV = {**os.environ, "PYTHONPATH": str(ROOT)}


def vehicle_heartbeat(vehicle, armed: bool = False) -> None:
    """The HEARTBEAT and EXTENDED_SYS_STATE a (test) vehicle sends: a controller sends no
    rotor command before it knows the vehicle's armed and landed states."""
    base = mavlink.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0
    vehicle.mav.heartbeat_send(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC, base, 0, 3
    )
    landed = mavlink.MAV_LANDED_STATE_IN_AIR if armed else mavlink.MAV_LANDED_STATE_ON_GROUND
    vehicle.mav.extended_sys_state_send(mavlink.MAV_VTOL_STATE_UNDEFINED, landed)


class Procs:
    """Subprocesses that are always stopped, with their output kept for messages."""

    def __init__(self, tmp: Path) -> None:
        self.tmp = tmp
        self.procs: dict[str, subprocess.Popen] = {}

    def start(self, name: str, args: list[str]) -> subprocess.Popen:
        log = open(self.tmp / f"{name}.log", "w")  # noqa: SIM115
        p = subprocess.Popen(PY + args, stdout=log, stderr=subprocess.STDOUT, env=ENV, cwd=ROOT)
        self.procs[name] = p
        return p

    def output(self, name: str) -> str:
        return (self.tmp / f"{name}.log").read_text()

    def kill(self, name: str, sig=signal.SIGKILL) -> None:
        p = self.procs.pop(name)
        if p.poll() is None:
            p.send_signal(sig)
        p.wait(timeout=10)

    def stop_all(self) -> None:
        for name in list(self.procs):
            self.kill(name, signal.SIGTERM)


def side_by_side(jobs: dict[str, Callable[[], object]], timeout_s: float) -> dict[str, object]:
    """Run real-time flights at once, one thread each (their processes are idle for most of
    each period, so two cost the CI time of one): {name: result}; the first error is raised
    in the caller's thread, naming its job."""
    results: dict[str, object] = {}
    errors: dict[str, BaseException] = {}

    def run(name: str) -> None:
        try:
            results[name] = jobs[name]()
        except BaseException as exc:  # noqa: BLE001 - re-raised below, in the test's thread
            errors[name] = exc

    threads = [threading.Thread(target=run, args=(name,), daemon=True) for name in jobs]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout_s)
    for name, exc in errors.items():
        raise AssertionError(f"{name}: {exc}") from exc
    late = [name for name in jobs if name not in results]
    assert not late, f"not ended within {timeout_s} s: {late}"
    return results


def assert_no_errors(stats: Path, allowed: tuple[str, ...] = ()) -> dict:
    """The controller's --stats-json: every error counter (mavctl.service.app.ERROR_COUNTERS)
    still 0, except those `allowed` (provoked by the test); returns the counters."""
    counters = json.loads(stats.read_text())["counters"]
    assert set(ERROR_COUNTERS) <= set(counters), sorted(counters)
    errors = {k: counters[k] for k in ERROR_COUNTERS if counters[k] and k not in allowed}
    assert errors == {}, errors
    return counters


class Gcs:
    """A pymavlink ground station on the controller's GCS port."""

    def __init__(self, port: int) -> None:
        self.conn = open_link(f"udpout:127.0.0.1:{port}", 255, mavlink.MAV_COMP_ID_MISSIONPLANNER)
        self.texts: list[str] = []
        self._target: tuple[float, float, float] | None = None

    def recv(self, types, timeout_s: float, cond=None):
        end = time.monotonic() + timeout_s
        next_hb = 0.0
        while time.monotonic() < end:
            if time.monotonic() >= next_hb:
                next_hb = time.monotonic() + 0.5
                self.conn.mav.heartbeat_send(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                )
                if self._target is not None:  # offboard: keep the setpoint stream alive
                    self._send_target()
            m = self.conn.recv_match(type=types + ["STATUSTEXT"], blocking=True, timeout=0.1)
            if m is None:
                continue
            if m.get_type() == "STATUSTEXT":
                self.texts.append(m.text)
                if "STATUSTEXT" not in types:
                    continue
            if cond is None or cond(m):
                return m
        return None

    def _send_target(self) -> None:
        north, east, down = self._target
        self.conn.mav.set_position_target_local_ned_send(
            0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b110111111000, north, east, down,
            0, 0, 0, 0, 0, 0, 0, 0,
        )  # fmt: skip

    def command(self, command: int, *params: float):
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(1, 1, command, 0, *p)
        return self.recv(["COMMAND_ACK"], 10.0, cond=lambda m: m.command == command)

    def target(self, north: float, east: float, down: float) -> None:
        """Stream a position target (NED) and switch to OFFBOARD, as PX4 clients do."""
        self._target = (north, east, down)
        self._send_target()
        ack = self.command(
            mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6
        )  # PX4 OFFBOARD
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED, self.texts

    def arm(self, arm: bool = True):
        return self.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1 if arm else 0)


def _fly_to_target(
    procs, tmp, vehicle_sim_url, vehicle_ctl_url, seed, name="", sim_args=(), wait_s=60.0
) -> Path:
    """The lockstep flight to (1, 1, 1) m (NWU) in 8 s; its --trace-csv. The controller's
    --stats-json is tmp/stats{name}.json; sim_args: more options of the simulator; wait_s:
    the bound on the wall time to reach t = 8 s [s]."""
    trace = tmp / f"trace{name}.csv"
    stats = tmp / f"stats{name}.json"
    gcs_port = free_udp_port()
    procs.start(
        f"sim{name}",
        [
            "sim",
            "--lockstep",
            "--endpoint",
            vehicle_sim_url,
            "--seed",
            str(seed),
            "--disturbance",
            "uniform",
            "--trace-csv",
            str(trace),
            *sim_args,
        ],
    )
    procs.start(
        f"ctl{name}",
        ["run", "--lockstep", "--vehicle", vehicle_ctl_url, "--gcs", f"udpin:127.0.0.1:{gcs_port}"]
        + ["--stats-json", str(stats)],
    )
    gcs = Gcs(gcs_port)
    try:
        assert gcs.recv(["HEARTBEAT"], 20) is not None, procs.output(f"ctl{name}")
        assert gcs.recv(["LOCAL_POSITION_NED"], 20) is not None, procs.output(f"sim{name}")
        gcs.target(1.0, 1.0, -1.0)  # NED: 1 m north, 1 m east, 1 m up
        ack = gcs.arm()
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        at_8s = gcs.recv(["LOCAL_POSITION_NED"], wait_s, cond=lambda m: m.time_boot_ms >= 8000)
        assert at_8s is not None, "vehicle time did not reach 8 s"
        err = ((at_8s.x - 1) ** 2 + (at_8s.y - 1) ** 2 + (at_8s.z + 1) ** 2) ** 0.5
        assert err < 0.05, f"position error {err:.3f} m at t = 8 s; {gcs.texts}"
    finally:
        gcs.conn.close()
        procs.kill(f"ctl{name}", signal.SIGTERM)
        procs.kill(f"sim{name}", signal.SIGTERM)
    assert_no_errors(stats)
    return trace


def _rows(path: Path, t_max: float) -> list[list[str]]:
    with open(path) as fh:
        rows = list(csv.reader(fh))
    return [r for r in rows[1:] if float(r[0]) <= t_max]


def test_lockstep_udp_reaches_target_and_is_deterministic(procs, tmp_path):
    traces = []
    for run in ("a", "b"):
        port = free_udp_port()
        traces.append(
            _fly_to_target(
                procs,
                tmp_path,
                f"udpin:127.0.0.1:{port}",
                f"udpout:127.0.0.1:{port}",
                seed=5,
                name=run,
            )
        )
    a, b = _rows(traces[0], 8.0), _rows(traces[1], 8.0)
    assert len(a) > 7000 and len(a) == len(b)
    assert a == b  # bit-identical trajectories for the same seed


SERIAL_BAUD = 921600


@pytest.fixture
def pty_pair():
    """Two serial devices wired together (as socat pty,raw pty,raw would do), each way a
    line of SERIAL_BAUD with 8N1 (relay.pty_bridge); yields the names and the bytes each
    device's user sent."""
    counts: dict[str, int] = {}
    with pty_bridge(baud=SERIAL_BAUD, counts=counts) as names:
        yield names, counts


def test_lockstep_flight_over_a_serial_link(procs, tmp_path, pty_pair):
    """The lockstep flight over a line throttled to 921600 baud flies as over UDP, and each
    way sends at most 75 % of what the line carries per second of vehicle time."""
    (dev_sim, dev_ctl), sent = pty_pair
    url = f"{{}},{SERIAL_BAUD}"
    trace = _fly_to_target(procs, tmp_path, url.format(dev_sim), url.format(dev_ctl), seed=1)
    t_end = float(_rows(trace, math.inf)[-1][0])  # vehicle time flown [s]
    line = SERIAL_BAUD / 10  # [B/s] each way
    for who, dev in (("simulator", dev_sim), ("controller", dev_ctl)):
        per_s = sent[dev] / t_end
        print(f"{who}: {per_s / 1e3:.1f} kB/s of vehicle time ({per_s / line:.0%} of the line)")
        assert 0 < per_s <= 0.75 * line, (who, per_s)


def _as_received(state: VehicleState) -> VehicleState:
    """The state after the wire's float32 encoding, as the controller decodes it."""
    from pymavlink.dialects.v20 import common

    from mavctl.link.frames import quat_ned_frd_from_gb, vec_frd_from_flu, vec_ned_from_g

    enc = common.MAVLink(None, 1, 1)
    q, w = quat_ned_frd_from_gb(state.q_GB), vec_frd_from_flu(state.Omega_B)
    r, v = vec_ned_from_g(state.r_G), vec_ned_from_g(state.v_G)
    asm = StateAssembler()
    out = None
    for m in (enc.attitude_quaternion_encode(0, *q, *w), enc.local_position_ned_encode(0, *r, *v)):
        out = asm.feed(enc.decode(bytearray(m.pack(enc)))) or out
    return out


def test_actuator_output_status_equals_the_allocator_output(procs, tmp_path):
    """Act as the vehicle (lockstep): the controller's HIL_ACTUATOR_CONTROLS and its GCS
    ACTUATOR_OUTPUT_STATUS both equal what the FlightController computes for that state
    (the offboard target as sent: MPC_AUTO_MODE 0 does not smooth a position-only target)."""
    from dataclasses import replace

    from mavctl.model.settings import AutoMode, ServiceSettings
    from mavctl.model.writer import save_service_settings

    service = save_service_settings(
        replace(ServiceSettings(), auto_mode=AutoMode.LINE), tmp_path / "service.toml"
    )
    veh_port, gcs_port = free_udp_port(), free_udp_port()
    vehicle = open_link(f"udpin:127.0.0.1:{veh_port}", 1, 1)
    procs.start(
        "ctl",
        [
            "run",
            "--lockstep",
            "--service",
            str(service),
            "--vehicle",
            f"udpout:127.0.0.1:{veh_port}",
            "--gcs",
            f"udpin:127.0.0.1:{gcs_port}",
        ],
    )
    gcs = Gcs(gcs_port)
    q = (0.999, 0.02, -0.03, 0.01)
    n = sum(c * c for c in q) ** 0.5
    seen = _as_received(
        VehicleState(
            0.0, (0.3, -0.2, 1.0), (0.1, 0.0, -0.05), tuple(c / n for c in q), (0.05, -0.02, 0.01)
        )
    )
    try:
        assert vehicle.recv_match(type="HEARTBEAT", blocking=True, timeout=20) is not None
        vehicle_heartbeat(vehicle)  # as every vehicle does: its armed state (disarmed)
        send_state(vehicle.mav, 0.0, seen)
        assert gcs.recv(["HEARTBEAT"], 20) is not None
        gcs.target(0.0, 0.0, -1.0)
        send_state(vehicle.mav, 0.0, seen)  # the link must be fresh (< 0.5 s) to arm
        time.sleep(0.05)  # two sockets: let the state arrive before the arm request
        ack = gcs.arm()
        assert ack.result == mavlink.MAV_RESULT_ACCEPTED, (gcs.texts, procs.output("ctl"))
        # 150 lockstep steps of the same (frozen) state at t = k ms, k = 1..150
        for k in range(1, 151):
            t = k * 1e-3
            send_state(vehicle.mav, t, VehicleState(t, seen.r_G, seen.v_G, seen.q_GB, seen.Omega_B))
            cmd = None
            end = time.monotonic() + 5
            while time.monotonic() < end and cmd is None:
                m = vehicle.recv_match(type="HIL_ACTUATOR_CONTROLS", blocking=True, timeout=0.5)
                if m is not None and m.time_usec == round(t * 1e6):
                    cmd = decode_rotor_commands(m, QUAD.nr)
            assert cmd is not None and cmd.armed and cmd.lockstep
        status = gcs.recv(["ACTUATOR_OUTPUT_STATUS"], 10, cond=lambda m: m.time_usec >= 100_000)
        assert status is not None and status.active == 0b1111
        # the same computation in-process: 150 steps on the same state reach a fixed point
        ctl = FlightController(QUAD, load_gains(ROOT / "params/gains/flight.toml"))
        sp = Setpoint(r_G=(0.0, 0.0, 1.0), psi_rad=heading_of(seen.q_GB))
        for k in range(150):
            out = ctl.step(VehicleState(k * 1e-3, seen.r_G, seen.v_G, seen.q_GB, seen.Omega_B), sp)
        expected = [QUAD.actuator.control_for_thrust(f) for f in out.f]
        assert list(cmd.controls) == pytest.approx(expected, abs=1e-6)
        assert list(status.actuator[:4]) == pytest.approx(expected, abs=1e-6)
        assert max(expected) > min(expected)  # a real, non-trivial allocation
    finally:
        gcs.conn.close()
        vehicle.close()


def test_real_time_hover_then_controller_loss_then_simulator_restart(procs, tmp_path):
    veh_port, gcs_port = free_udp_port(), free_udp_port()
    sim_args = ["sim", "--endpoint", f"udpin:127.0.0.1:{veh_port}", "--command-timeout", "0.5"]
    ctl_args = [
        "run",
        "--vehicle",
        f"udpout:127.0.0.1:{veh_port}",
        "--gcs",
        f"udpin:127.0.0.1:{gcs_port}",
        "--stats-json",
        str(tmp_path / "stats.json"),
    ]
    procs.start("sim", sim_args)
    procs.start("ctl", ctl_args)
    gcs = Gcs(gcs_port)
    try:
        assert gcs.recv(["LOCAL_POSITION_NED"], 20) is not None, procs.output("ctl")
        gcs.target(0.0, 0.0, -1.0)
        assert gcs.arm().result == mavlink.MAV_RESULT_ACCEPTED
        # hover: after 4 s of vehicle time, hold 1 m within 0.15 m for 2 s
        first = gcs.recv(["LOCAL_POSITION_NED"], 30, cond=lambda m: m.time_boot_ms > 4000)
        assert first is not None
        t_end = first.time_boot_ms + 2000
        worst = 0.0
        while True:
            m = gcs.recv(["LOCAL_POSITION_NED"], 10)
            assert m is not None
            worst = max(worst, (m.x**2 + m.y**2 + (m.z + 1.0) ** 2) ** 0.5)
            if m.time_boot_ms > t_end:
                break
        assert worst < 0.15, f"hover error {worst:.3f} m"

        # the simulator dies and comes back: the controller reports both and resumes
        procs.kill("sim")
        lost = gcs.recv(["STATUSTEXT"], 10, cond=lambda m: "link lost" in m.text)
        assert lost is not None
        procs.start("sim", sim_args)
        back = gcs.recv(["STATUSTEXT"], 20, cond=lambda m: "link restored" in m.text)
        assert back is not None
        fresh = gcs.recv(["LOCAL_POSITION_NED"], 20, cond=lambda m: m.time_boot_ms < 60_000)
        assert fresh is not None  # telemetry flows again, from the new vehicle's clock
        rebooted = gcs.recv(["STATUSTEXT"], 20, cond=lambda m: "rebooted" in m.text)
        assert rebooted is not None  # the fresh vehicle is not spun up unasked ...
        assert gcs.arm().result == mavlink.MAV_RESULT_ACCEPTED
        took_off = gcs.recv(["LOCAL_POSITION_NED"], 30, cond=lambda m: m.z < -0.5)
        assert took_off is not None  # ... a new arm: it climbs back to 1 m

        # the controller stops: the simulator cuts the rotors after its timeout
        procs.kill("ctl", signal.SIGTERM)  # SIGTERM: its --stats-json is written
        assert_no_errors(tmp_path / "stats.json")
        deadline = time.monotonic() + 20
        while time.monotonic() < deadline and "rotors cut" not in procs.output("sim"):
            time.sleep(0.2)
        assert "rotors cut" in procs.output("sim")
        probe = open_link(f"udpout:127.0.0.1:{veh_port}", 1, 191)  # take the controller's place
        try:
            landed = None
            end = time.monotonic() + 20
            while time.monotonic() < end and landed is None:
                probe.mav.heartbeat_send(
                    mavlink.MAV_TYPE_ONBOARD_CONTROLLER, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                )
                m = probe.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
                if m is not None and m.z > -0.01 and abs(m.vz) < 1e-6:
                    landed = m
            assert landed is not None, "vehicle did not come down after the rotors were cut"
        finally:
            probe.close()
    finally:
        gcs.conn.close()


def test_demo_failure_is_reported_and_leaves_no_process(tmp_path):
    proc = subprocess.run(
        PY + ["demo", "--out", str(tmp_path), "--airframe", "no_such_frame", "--timeout", "30"],
        capture_output=True,
        text=True,
        env=ENV,
        cwd=ROOT,
        timeout=120,
    )
    assert proc.returncode == 1
    assert "FAILED" in proc.stderr and "exited with code 2" in proc.stderr
    ps = subprocess.run(["ps", "-eo", "args"], capture_output=True, text=True).stdout
    assert str(tmp_path) not in ps


def test_controller_survives_bad_gcs_input(procs):
    """Garbage datagrams, NaN setpoints, impossible missions and odd commands: clear
    replies, nothing crashes, the vehicle still flies afterwards."""
    import socket

    veh_port, gcs_port = free_udp_port(), free_udp_port()
    procs.start("sim", ["sim", "--lockstep", "--endpoint", f"udpin:127.0.0.1:{veh_port}"])
    ctl = procs.start(
        "ctl",
        [
            "run",
            "--lockstep",
            "--vehicle",
            f"udpout:127.0.0.1:{veh_port}",
            "--gcs",
            f"udpin:127.0.0.1:{gcs_port}",
            "--stats-json",
            str(procs.tmp / "stats.json"),
        ],
    )
    gcs = Gcs(gcs_port)
    try:
        assert gcs.recv(["LOCAL_POSITION_NED"], 20) is not None
        junk = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        for payload in (
            b"\xfd" * 300,
            b"\x00garbage",
            bytes(range(256)),
            b"\xfe\x09" + b"\x01" * 20,
        ):
            junk.sendto(payload, ("127.0.0.1", gcs_port))
        junk.close()
        # pymavlink parses UDP as a byte stream: a garbage header can swallow the next
        # packet, so resynchronise first (a command answered), then check the replies
        for _ in range(5):
            ack = gcs.command(31999)
            if ack is not None:
                break
        assert ack is not None and ack.result == mavlink.MAV_RESULT_UNSUPPORTED
        mav = gcs.conn.mav
        nan = float("nan")
        mav.set_position_target_local_ned_send(
            0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, 0b110111111000, nan, 0, -1, 0, 0, 0, 0, 0, 0, 0, 0
        )
        rejected = gcs.recv(["STATUSTEXT"], 10, cond=lambda m: "NaN" in m.text)
        assert rejected is not None
        mav.set_position_target_local_ned_send(
            0, 1, 1, 77, 0b110111111000, 0, 0, -1, 0, 0, 0, 0, 0, 0, 0, 0
        )
        assert gcs.recv(["STATUSTEXT"], 10, cond=lambda m: "frame" in m.text) is not None
        mav.mission_count_send(1, 1, 65535, 0)
        ack = gcs.recv(["MISSION_ACK"], 10)
        assert ack is not None and ack.type == mavlink.MAV_MISSION_NO_SPACE
        assert gcs.command(31999, 1, 2, 3).result == mavlink.MAV_RESULT_UNSUPPORTED
        assert gcs.command(mavlink.MAV_CMD_DO_SET_MODE, 1, nan, nan).result in (
            mavlink.MAV_RESULT_UNSUPPORTED,
            mavlink.MAV_RESULT_DENIED,
        )
        assert ctl.poll() is None  # still running
        # and still flies: a valid target, OFFBOARD, arm, climb
        gcs.target(0.0, 0.0, -1.0)
        assert gcs.arm().result == mavlink.MAV_RESULT_ACCEPTED
        up = gcs.recv(["LOCAL_POSITION_NED"], 60, cond=lambda m: m.z < -0.9)
        assert up is not None
    finally:
        gcs.conn.close()
    procs.stop_all()
    assert_no_errors(procs.tmp / "stats.json", allowed=("bad_msgs",))  # the garbage: counted


def test_vehicle_without_rate_sensor_gets_rates_estimated(procs):
    """Rates sent as NaN (an encoder-only rig): the controller estimates them from the
    attitude; its ATTITUDE telemetry shows the true rate once the filter has settled."""
    import math as m

    veh_port, gcs_port = free_udp_port(), free_udp_port()
    vehicle = open_link(f"udpin:127.0.0.1:{veh_port}", 1, 1)
    procs.start(
        "ctl",
        [
            "run",
            "--lockstep",
            "--vehicle",
            f"udpout:127.0.0.1:{veh_port}",
            "--gcs",
            f"udpin:127.0.0.1:{gcs_port}",
        ],
    )
    gcs = Gcs(gcs_port)
    yaw_rate = 0.5  # about z_B (FLU), rad/s: MAVLink yawspeed (FRD) -0.5
    try:
        assert vehicle.recv_match(type="HEARTBEAT", blocking=True, timeout=20) is not None
        vehicle_heartbeat(vehicle)  # as every vehicle does: its armed state (disarmed)
        assert gcs.recv(["HEARTBEAT"], 20) is not None
        for k in range(600):
            t = k * 1e-3
            half = 0.5 * yaw_rate * t
            q_ned = (m.cos(half), 0.0, 0.0, -m.sin(half))  # q_GB = (c, 0, 0, s) in NED
            t_ms = k
            vehicle.mav.attitude_quaternion_send(t_ms, *q_ned, m.nan, m.nan, m.nan)
            vehicle.mav.local_position_ned_send(t_ms, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0)
            end = time.monotonic() + 5
            while time.monotonic() < end:
                c = vehicle.recv_match(type="HIL_ACTUATOR_CONTROLS", blocking=True, timeout=0.5)
                if c is not None and c.time_usec == k * 1000:
                    break
        att = gcs.recv(["ATTITUDE"], 10, cond=lambda a: a.time_boot_ms >= 400)
        assert att is not None
        assert att.yawspeed == pytest.approx(-yaw_rate, abs=0.01)
        assert abs(att.rollspeed) < 1e-3 and abs(att.pitchspeed) < 1e-3
    finally:
        gcs.conn.close()
        vehicle.close()


def test_bad_vehicle_state_is_held_then_the_flight_is_terminated(procs):
    """The test plays the vehicle in lockstep, hovering at 1 m. NaN and jumping samples are
    answered (vehicle time never stalls) with finite, in-range commands flown on the last
    valid state; a single wild sample (10 m off in 1 ms) is dropped; NaN for longer than
    STATE_HOLD_S (0.5 s) terminates the flight: disarmed, zero commands, STATUSTEXT
    EMERGENCY."""
    import math as m

    from mavctl.service.app import STATE_HOLD_S

    veh_port, gcs_port = free_udp_port(), free_udp_port()
    vehicle = open_link(f"udpin:127.0.0.1:{veh_port}", 1, 1)
    procs.start(
        "ctl",
        ["run", "--lockstep", "--vehicle", f"udpout:127.0.0.1:{veh_port}"]
        + ["--gcs", f"udpin:127.0.0.1:{gcs_port}", "--stats-json", str(procs.tmp / "stats.json")],
    )
    gcs = Gcs(gcs_port)

    def sample(k: int, down: float = -1.0, nan: bool = False):
        """Send the state of step k (1 ms) and return the controller's answer to it."""
        x = m.nan if nan else 0.0
        vehicle.mav.attitude_quaternion_send(k, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
        vehicle.mav.local_position_ned_send(k, x, 0.0, down, 0.0, 0.0, 0.0)
        end = time.monotonic() + 5
        while time.monotonic() < end:
            c = vehicle.recv_match(type="HIL_ACTUATOR_CONTROLS", blocking=True, timeout=0.5)
            if c is not None and c.time_usec == k * 1000:
                return c
        raise AssertionError(f"no answer to the sample of step {k}")

    try:
        assert vehicle.recv_match(type="HEARTBEAT", blocking=True, timeout=20) is not None
        vehicle_heartbeat(vehicle)  # as every vehicle does: its armed state (disarmed)
        assert gcs.recv(["HEARTBEAT"], 20) is not None
        sample(0)
        gcs.target(0.0, 0.0, -1.0)
        ack = gcs.arm()
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED, gcs.texts
        k = 1
        for _ in range(200):
            good = sample(k)
            k += 1
        assert good.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        hover = good.controls[:4]
        assert all(0.2 < c < 0.8 for c in hover)
        # 0.2 s of NaN position: answered, on the held state, armed
        for _ in range(200):
            c = sample(k, nan=True)
            k += 1
            assert c.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
            assert all(m.isfinite(x) and 0.0 <= x <= 1.0 for x in c.controls)
            assert c.controls[:4] == pytest.approx(hover, abs=0.02)
        # valid samples again, then one sample 10 m off: dropped; the next one is flown on
        for _ in range(20):
            sample(k)
            k += 1
        c = sample(k, down=-11.0)
        k += 1
        assert c.controls[:4] == pytest.approx(hover, abs=0.02)
        assert sample(k).mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        k += 1
        texts = gcs.recv(["STATUSTEXT"], 5, cond=lambda t: "state rejected" in t.text)
        assert texts is not None
        # NaN for longer than the hold: terminated
        for _ in range(int(STATE_HOLD_S * 1000) + 50):
            c = sample(k, nan=True)
            k += 1
        assert not c.mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert all(x == 0.0 for x in c.controls)
        emergency = gcs.recv(["STATUSTEXT"], 5, cond=lambda t: "terminated" in t.text)
        assert emergency is not None and emergency.severity == mavlink.MAV_SEVERITY_EMERGENCY
        hb = gcs.recv(["HEARTBEAT"], 5, cond=lambda h: h.get_srcSystem() == 1)
        assert hb is not None and not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        gcs.conn.close()
        vehicle.close()
    procs.stop_all()
    assert assert_no_errors(procs.tmp / "stats.json")["bad_states"] > 0


def test_controller_restarted_mid_flight_in_lockstep_takes_over_and_holds(procs, tmp_path):
    """Lockstep: take off to 2 m and hover; kill the controller (SIGKILL) and start a new
    one on the same ports. The vehicle waits (lockstep: no time passes without commands);
    the new controller hears it is armed, takes over in Hold at its position and keeps it
    there: the simulator's trace never drops more than 0.2 m below the hover."""
    veh_port, gcs_port = free_udp_port(), free_udp_port()
    trace = tmp_path / "trace.csv"
    procs.start(
        "sim",
        ["sim", "--lockstep", "--endpoint", f"udpin:127.0.0.1:{veh_port}"]
        + ["--trace-csv", str(trace)],
    )
    ctl_args = ["run", "--lockstep", "--vehicle", f"udpout:127.0.0.1:{veh_port}"]
    ctl_args += ["--gcs", f"udpin:127.0.0.1:{gcs_port}"]
    ctl_args += ["--stats-json", str(tmp_path / "stats.json")]  # the second one's (SIGTERM)
    procs.start("ctl", ctl_args)
    gcs = Gcs(gcs_port)
    try:
        assert gcs.recv(["LOCAL_POSITION_NED"], 20) is not None, procs.output("ctl")
        gcs.target(0.0, 0.0, -2.0)
        assert gcs.arm().result == mavlink.MAV_RESULT_ACCEPTED
        hover = gcs.recv(["LOCAL_POSITION_NED"], 60, cond=lambda m: m.time_boot_ms > 6000)
        assert hover is not None and abs(hover.z + 2.0) < 0.1
        procs.kill("ctl")  # SIGKILL: no goodbye
        t_kill = hover.time_boot_ms
        gcs.conn.close()
        procs.start("ctl", ctl_args)
        gcs = Gcs(gcs_port)  # no target stream, no arming: the new controller decides
        later = gcs.recv(["LOCAL_POSITION_NED"], 60, cond=lambda m: m.time_boot_ms > t_kill + 4000)
        assert later is not None and abs(later.z + 2.0) < 0.2 and abs(later.x) < 0.2
        hb = gcs.recv(["HEARTBEAT"], 5, cond=lambda h: h.get_srcSystem() == 1)
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        assert (hb.custom_mode >> 16) & 0xFF == 4 and (hb.custom_mode >> 24) & 0xFF == 3  # Hold
        assert "Vehicle armed at start: holding" in procs.output("ctl")
    finally:
        gcs.conn.close()
    procs.stop_all()
    assert_no_errors(tmp_path / "stats.json")
    z = [float(r[3]) for r in _rows(trace, 1e9)[1:] if float(r[0]) > 4.0]
    assert min(z) > 2.0 - 0.2, f"dropped to {min(z):.2f} m"


def _hover_with_failure(procs, tmp_path, airframe: str, fail: str):
    """Lockstep hover at 2 m (OFFBOARD) with `mavctl sim --fail-rotor fail`; the trace."""
    veh_port, gcs_port = free_udp_port(), free_udp_port()
    trace = tmp_path / f"{airframe}.csv"
    procs.start(
        "sim",
        ["sim", "--lockstep", "--airframe", airframe, "--endpoint", f"udpin:127.0.0.1:{veh_port}"]
        + ["--trace-csv", str(trace), "--fail-rotor", fail],
    )
    procs.start(
        "ctl",
        ["run", "--lockstep", "--airframe", airframe, "--vehicle", f"udpout:127.0.0.1:{veh_port}"]
        + ["--gcs", f"udpin:127.0.0.1:{gcs_port}"]
        + ["--stats-json", str(tmp_path / f"stats_{airframe}.json")],
    )
    gcs = Gcs(gcs_port)
    assert gcs.recv(["LOCAL_POSITION_NED"], 20) is not None, procs.output("ctl")
    gcs.target(0.0, 0.0, -2.0)
    assert gcs.arm().result == mavlink.MAV_RESULT_ACCEPTED
    return gcs, trace


def test_hexa_rotor_failure_is_detected_and_flown_around(procs, tmp_path):
    """Rotor 2 of the hexa stops at t = 6 s (hovering at 2 m): the controller sees it in the
    vehicle's ACTUATOR_OUTPUT_STATUS, re-allocates, and holds the hover within 1 m."""
    gcs, trace = _hover_with_failure(procs, tmp_path, "hexa_x", "2@6")
    try:
        seen = gcs.recv(["STATUSTEXT"], 60, cond=lambda m: "Rotor 2 failed" in m.text)
        assert seen is not None, procs.output("ctl")
        late = gcs.recv(["LOCAL_POSITION_NED"], 60, cond=lambda m: m.time_boot_ms > 12_000)
        assert late is not None
        hb = gcs.recv(["HEARTBEAT"], 5, cond=lambda h: h.get_srcSystem() == 1)
        assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    finally:
        gcs.conn.close()
    procs.stop_all()
    assert assert_no_errors(tmp_path / "stats_hexa_x.json")["rotor_failures"] == 1
    rows = [r for r in _rows(trace, 12.0) if float(r[0]) >= 6.0]
    err = max(math.dist((float(r[1]), float(r[2]), float(r[3])), (0.0, 0.0, 2.0)) for r in rows)
    assert err < 1.0, f"hover error {err:.2f} m after the failure"
    assert max(float(r[14 + 1]) for r in rows[-100:]) < 1e-3  # f_2: the rotor is really off


def test_quad_rotor_failure_cannot_continue_and_lands(procs, tmp_path):
    gcs, _ = _hover_with_failure(procs, tmp_path, "quad_x", "1@6")
    try:
        seen = gcs.recv(["STATUSTEXT"], 60, cond=lambda m: "cannot continue" in m.text)
        assert seen is not None and seen.severity == mavlink.MAV_SEVERITY_EMERGENCY
        hb = gcs.recv(["HEARTBEAT"], 10, cond=lambda h: (h.custom_mode >> 24) & 0xFF == 6)
        assert hb is not None  # PX4 AUTO.LAND (main 4, sub 6)
    finally:
        gcs.conn.close()
    procs.stop_all()
    assert assert_no_errors(tmp_path / "stats_quad_x.json")["rotor_failures"] == 1


def test_rt_priority_out_of_range_is_refused():
    from mavctl import cli

    assert cli.main(["run", "--rt-priority", "100"]) == 2  # out of 1..99
    assert cli.main(["run", "--rt-priority", "-1"]) == 2


def test_rt_priority_asks_for_sched_fifo(monkeypatch, caplog):
    from mavctl.service.runner import apply_rt_priority

    calls = []
    monkeypatch.setattr(
        os, "sched_setscheduler", lambda pid, policy, p: calls.append((pid, policy, p[0]))
    )
    with caplog.at_level("INFO", logger="mavctl.run"):
        assert apply_rt_priority(10) and not apply_rt_priority(0)
    assert calls == [(0, os.SCHED_FIFO, 10)]  # this process, SCHED_FIFO, priority 10
    assert "SCHED_FIFO priority 10" in caplog.text


def test_rt_priority_not_permitted_is_reported_not_fatal(monkeypatch, caplog):
    from mavctl.service.runner import apply_rt_priority

    def refuse(*_):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with caplog.at_level("INFO", logger="mavctl.run"):
        assert not apply_rt_priority(10)
    assert "--rt-priority 10 not applied ([Errno 1] Operation not permitted)" in caplog.text
    assert "SCHED_FIFO priority 10" not in caplog.text


def _sched_fifo_permitted() -> bool:
    probe = "import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(10))"
    return subprocess.run([sys.executable, "-c", probe], capture_output=True).returncode == 0


def test_rt_priority_puts_the_controller_under_sched_fifo(procs, tmp_path):
    """`mavctl run --rt-priority 10`: the running process is SCHED_FIFO at priority 10
    (where this machine permits it; the refusal path is the test above)."""
    if not _sched_fifo_permitted():
        pytest.skip("SCHED_FIFO not permitted here (needs CAP_SYS_NICE)")
    ctl = procs.start(
        "ctl",
        ["run", "--rt-priority", "10", "--duration", "3", "--vehicle"]
        + [f"udpout:127.0.0.1:{free_udp_port()}", "--gcs", f"udpout:127.0.0.1:{free_udp_port()}"],
    )
    end = time.monotonic() + 20
    while "SCHED_FIFO priority 10" not in procs.output("ctl") and time.monotonic() < end:
        assert ctl.poll() is None, procs.output("ctl")
        time.sleep(0.05)
    assert os.sched_getscheduler(ctl.pid) == os.SCHED_FIFO
    assert os.sched_getparam(ctl.pid).sched_priority == 10
    assert ctl.wait(timeout=30) == 0
    assert "not applied" not in procs.output("ctl")
