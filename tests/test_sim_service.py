"""Tests of the simulated-vehicle MAVLink service (sim/service: vehicle, streams, commands,
link, cli).

(1) SimVehicle driven directly (no sockets); (2) the real process in lockstep over UDP on
127.0.0.1 with a pymavlink test client acting as the controller; (3) the real process in
real time: the command watchdog. Ports are picked free by binding to port 0; every
subprocess is stopped in a finally block.
"""

from __future__ import annotations

import io
import json
import math
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mavctl.link.dialect import mav_type_for, mavlink, open_link
from mavctl.link.geodesy import Home, ned_from_global
from mavctl.link.vehicle_link import send_rotor_commands
from mavctl.model.loader import load_airframe, resolve_params_path
from sim.service import streams
from sim.service.cli import main
from sim.service.link import ErrorLog, Link, run
from sim.service.vehicle import DEFAULT_HOME, RESEND_WALL_S, SimVehicle

REPO = Path(__file__).resolve().parent.parent
AIRFRAME = load_airframe(resolve_params_path("quad_x", "airframes"))
ACT = AIRFRAME.actuator


def hover_controls(scale: float = 1.0) -> tuple[float, ...]:
    """Normalised rotor commands for scale * the hover thrust (the controller's mapping)."""
    f = AIRFRAME.mass_kg * AIRFRAME.gravity_m_s2 / AIRFRAME.nr * scale
    return tuple(ACT.control_for_thrust(f) for _ in range(AIRFRAME.nr))


class Wire:
    """A peer (system 255, component 190): ``x_send(...)`` packs the message and parses it
    back as the vehicle would receive it; the last one is ``self.last``."""

    def __init__(self) -> None:
        self.enc = mavlink.MAVLink(None, 255, 190)
        self.dec = mavlink.MAVLink(None)
        self.last = None

    def __getattr__(self, name: str):
        encode = getattr(self.enc, name[: -len("_send")] + "_encode")

        def send(*args, **kwargs):
            self.last = self.dec.parse_char(encode(*args, **kwargs).pack(self.enc))
            return self.last

        return send


def rotor_msg(t_us: int, controls, armed: bool = True, lockstep: bool = True):
    wire = Wire()
    send_rotor_commands(wire, t_us, tuple(controls), armed, lockstep)
    return wire.last


def command_msg(command: int, *params: float, target_system: int = 1, target_component: int = 1):
    p = list(params) + [0.0] * (7 - len(params))
    return Wire().command_long_send(target_system, target_component, command, 0, *p)


def types(msgs) -> list[str]:
    return [m.get_type() for m in msgs]


def of_type(msgs, kind: str) -> list:
    return [m for m in msgs if m.get_type() == kind]


def lockstep_vehicle(**kw) -> SimVehicle:
    v = SimVehicle(AIRFRAME, lockstep=True, **kw)
    v.start(0.0)
    return v


def fly_lockstep(v: SimVehicle, n: int, controls, armed: bool = True) -> list:
    """n lockstep steps with the same command; all the messages the vehicle sent."""
    out: list = []
    for _ in range(n):
        out += v.handle(rotor_msg(v.t_us, controls, armed), 0.0)
    return out


# --------------------------------------------------------------------------- (1) the class


def test_lockstep_advances_only_on_the_matching_command():
    v = SimVehicle(AIRFRAME, lockstep=True)
    first = v.start(0.0)
    assert types(first)[:2] == ["ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"]
    assert {"HEARTBEAT", "SYS_STATUS", "HIGHRES_IMU"} <= set(types(first))
    hover = hover_controls()
    # stale / future time, no lockstep flag, a non-lockstep kind: nothing happens
    assert v.handle(rotor_msg(5000, hover), 0.0) == []
    assert v.handle(rotor_msg(0, hover, lockstep=False), 0.0) == []
    sact = Wire().set_actuator_control_target_send(0, 0, 1, 1, list(hover) + [0.0] * 4)
    assert v.handle(sact, 0.0) == []
    assert v.t_us == 0 and v.steps == 0
    # determinism rule: a disarmed command does not start the time
    assert v.handle(rotor_msg(0, hover, armed=False), 0.0) == []
    assert v.t_us == 0 and not v.running and v.stats.commands_prearm == 1
    # the matching armed command: exactly one step, and the state at t_1
    out = v.handle(rotor_msg(0, hover), 0.0)
    assert v.steps == 1 and v.t_us == 1000
    assert [m.time_boot_ms for m in out[:2]] == [1, 1]
    assert types(out[:2]) == ["ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"]
    # the same time_usec again is stale
    assert v.handle(rotor_msg(0, hover), 0.0) == []
    assert v.steps == 1
    v.handle(rotor_msg(1000, hover), 0.0)
    assert v.steps == 2 and v.t_s == pytest.approx(0.002)
    # disarmed after the start: time keeps running
    v.handle(rotor_msg(2000, hover, armed=False), 0.0)
    assert v.steps == 3 and v.applied_controls == (0.0,) * 4
    assert v.stats.commands_ignored == 4


def test_lockstep_resends_state_and_heartbeat_on_the_wall_clock():
    v = SimVehicle(AIRFRAME, lockstep=True)
    v.start(100.0)
    assert v.idle(100.0 + 0.4 * RESEND_WALL_S) == []
    assert types(v.idle(100.0 + 1.01 * RESEND_WALL_S)) == [
        "ATTITUDE_QUATERNION",
        "LOCAL_POSITION_NED",
    ]
    assert types(v.idle(101.0)) == ["ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "HEARTBEAT"]
    assert v.next_wall_event() == pytest.approx(101.0 + RESEND_WALL_S)
    assert v.t_us == 0  # the wall clock never moves the sim
    assert "LOCAL_POSITION_NED" in types(v.announce(101.1))


def test_hover_commands_keep_the_vehicle_still():
    v = lockstep_vehicle(initial_altitude_m=1.0)
    fly_lockstep(v, 1000, hover_controls())
    x = v.multirotor.state()
    assert v.t_s == pytest.approx(1.0)
    # controls travel as float32: ~1e-7 relative thrust error, ~1e-6 m/s^2
    np.testing.assert_allclose(x.r_G, (0.0, 0.0, 1.0), atol=1e-5)
    np.testing.assert_allclose(x.v_G, (0.0, 0.0, 0.0), atol=1e-5)
    np.testing.assert_allclose(x.Omega_B, (0.0, 0.0, 0.0), atol=1e-9)
    # and on the ground it stays on the ground
    g = lockstep_vehicle()
    fly_lockstep(g, 300, hover_controls())
    assert g.multirotor.landed and g.multirotor.state().r_G == (0.0, 0.0, 0.0)


def test_rotor_command_mapping_and_nan():
    v = lockstep_vehicle()
    c = (0.1, 0.5, 0.9, 1.0)
    out = v.handle(rotor_msg(0, c), 0.0)
    assert v.rotor_commands == pytest.approx([ACT.command_for_control(ci) for ci in c])
    assert v.multirotor.commands == pytest.approx(tuple(ci * ACT.u_max for ci in c))
    v.handle(rotor_msg(v.t_us, (math.nan, 0.5, math.nan, 0.5)), 0.0)
    assert v.applied_controls == pytest.approx((0.0, 0.5, 0.0, 0.5))
    out = fly_lockstep(v, 200, c)  # 20 motor time constants: the outputs have settled
    status = of_type(out, "ACTUATOR_OUTPUT_STATUS")[-1]  # actual outputs, after the lag
    assert status.active == 0b1111
    assert status.actuator[:5] == pytest.approx((*c, 0.0), abs=1e-6)


def test_disarmed_command_stops_the_rotors():
    v = lockstep_vehicle(initial_altitude_m=2.0)
    fly_lockstep(v, 10, hover_controls())
    assert v.armed
    out = fly_lockstep(v, 200, hover_controls(), armed=False)
    assert not v.armed and v.rotor_commands == [0.0] * 4
    assert v.multirotor.commands == (0.0,) * 4
    assert max(v.multirotor.thrusts_N) < 1e-6  # (13): the rotors spun down
    assert v.multirotor.state().v_G[2] < -1.0  # falling
    hb = v.announce(0.0)[0]
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == mavlink.MAV_STATE_STANDBY
    assert of_type(out, "ACTUATOR_OUTPUT_STATUS")[-1].actuator[:4] == pytest.approx(
        [0.0] * 4, abs=1e-6
    )


def test_heartbeat_and_sensors():
    v = SimVehicle(AIRFRAME)
    out = v.start(0.0)
    hb = of_type(out, "HEARTBEAT")[0]
    assert hb.type == mav_type_for(4) == mavlink.MAV_TYPE_QUADROTOR
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_GENERIC
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_HIL_ENABLED
    assert not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    sys_status = of_type(out, "SYS_STATUS")[0]
    gyro_acc = mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    for mask in ("present", "enabled", "health"):
        assert getattr(sys_status, f"onboard_control_sensors_{mask}") & gyro_acc == gyro_acc
    imu = of_type(out, "HIGHRES_IMU")[0]  # at rest on the ground: -g along FRD z
    assert (imu.xacc, imu.yacc, imu.zacc) == pytest.approx((0.0, 0.0, -9.81))
    assert imu.fields_updated & 0x3F == 0x3F
    v.handle(rotor_msg(0, hover_controls(), lockstep=False), 0.0)
    hb = v.announce(0.0)[0]
    assert hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    assert hb.system_status == mavlink.MAV_STATE_ACTIVE


def test_watchdog_cuts_the_rotors_and_restores_them():
    v = SimVehicle(AIRFRAME, command_timeout_s=0.5)
    v.start(0.0)
    v.handle(rotor_msg(0, hover_controls(1.2), lockstep=False), 0.0)
    texts = []
    wall = 0.0
    for _ in range(700):  # 0.7 s of wall time, no commands
        wall += 0.001
        texts += of_type(v.step(wall), "STATUSTEXT")
        if texts:
            break
    assert len(texts) == 1
    assert texts[0].severity == mavlink.MAV_SEVERITY_WARNING
    assert "rotor commands lost for 0.5 s: rotors cut" in texts[0].text
    assert 0.5 < wall < 0.51
    assert v.rotors_cut and v.rotor_commands == [0.0] * 4 and not v.armed
    assert v.announce(wall)[0].system_status == mavlink.MAV_STATE_CRITICAL
    assert of_type(v.step(wall + 1.0), "STATUSTEXT") == []  # said once
    out = v.handle(rotor_msg(0, hover_controls(), lockstep=False), wall + 1.0)
    assert types(out) == ["STATUSTEXT"]
    assert out[0].severity == mavlink.MAV_SEVERITY_INFO
    assert out[0].text == "rotor commands restored"
    assert v.armed and v.applied_controls == pytest.approx(hover_controls())
    # disarmed: nothing to cut
    v.handle(rotor_msg(0, hover_controls(), armed=False, lockstep=False), wall + 2.0)
    assert of_type(v.step(wall + 9.0), "STATUSTEXT") == []


def test_set_message_interval_changes_a_stream_and_is_acked():
    v = SimVehicle(AIRFRAME)
    v.start(0.0)
    set_iv = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
    (ack,) = v.handle(command_msg(set_iv, mavlink.MAVLINK_MSG_ID_ATTITUDE, 100_000), 0.0)
    assert ack.get_type() == "COMMAND_ACK" and ack.command == set_iv
    assert ack.result == mavlink.MAV_RESULT_ACCEPTED
    assert (ack.target_system, ack.target_component) == (255, 190)
    hil = mavlink.MAVLINK_MSG_ID_HIL_STATE_QUATERNION
    assert v.handle(command_msg(set_iv, hil, 20_000), 0.0)[0].result == 0
    out = []
    for k in range(1000):
        out += v.step(0.001 * (k + 1))
    assert 10 <= len(of_type(out, "ATTITUDE")) <= 11
    assert 50 <= len(of_type(out, "HIL_STATE_QUATERNION")) <= 51
    assert 250 <= len(of_type(out, "HIGHRES_IMU")) <= 251  # untouched default
    h = of_type(out, "HIL_STATE_QUATERNION")[-1]
    assert ned_from_global(DEFAULT_HOME, h.lat * 1e-7, h.lon * 1e-7, h.alt * 1e-3) == (
        pytest.approx((0.0, 0.0, 0.0), abs=0.02)
    )
    assert h.zacc == pytest.approx(-1000 * 9.81 / 9.80665, abs=1)
    # -1 switches off, 0 restores the default
    v.handle(command_msg(set_iv, mavlink.MAVLINK_MSG_ID_ATTITUDE, -1), 0.0)
    assert v.interval_us(mavlink.MAVLINK_MSG_ID_ATTITUDE) == -1
    assert of_type(sum((v.step(2.0) for _ in range(100)), []), "ATTITUDE") == []
    v.handle(command_msg(set_iv, mavlink.MAVLINK_MSG_ID_ATTITUDE, 0), 0.0)
    assert v.interval_us(mavlink.MAVLINK_MSG_ID_ATTITUDE) == 20_000
    # unknown message id, bad interval
    assert v.handle(command_msg(set_iv, 12345, 1000), 0.0)[0].result == (
        mavlink.MAV_RESULT_UNSUPPORTED
    )
    assert v.handle(command_msg(set_iv, 30, -7), 0.0)[0].result == mavlink.MAV_RESULT_DENIED
    # in lockstep the state pair is the clock
    ls = lockstep_vehicle()
    pair = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
    assert ls.handle(command_msg(set_iv, pair, 10_000), 0.0)[0].result == mavlink.MAV_RESULT_DENIED
    # GET_MESSAGE_INTERVAL / REQUEST_MESSAGE
    got = v.handle(command_msg(mavlink.MAV_CMD_GET_MESSAGE_INTERVAL, 105), 0.0)
    assert types(got) == ["MESSAGE_INTERVAL", "COMMAND_ACK"] and got[0].interval_us == 4000
    req = v.handle(command_msg(mavlink.MAV_CMD_REQUEST_MESSAGE, 0), 0.0)
    assert types(req) == ["COMMAND_ACK", "HEARTBEAT"]


def test_unknown_command_unsupported_and_timesync():
    v = SimVehicle(AIRFRAME)
    v.start(0.0)
    (ack,) = v.handle(command_msg(mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 5), 0.0)
    assert ack.result == mavlink.MAV_RESULT_UNSUPPORTED
    assert ack.command == mavlink.MAV_CMD_NAV_TAKEOFF
    broadcast = command_msg(mavlink.MAV_CMD_NAV_TAKEOFF, target_system=0, target_component=0)
    assert v.handle(broadcast, 0.0)[0].result == mavlink.MAV_RESULT_UNSUPPORTED
    assert v.handle(command_msg(400, 1, target_system=7), 0.0) == []  # another system's
    for k in range(3):
        v.step(0.001 * (k + 1))
    (ts,) = v.handle(Wire().timesync_send(0, 123456789), 0.0)
    assert (ts.tc1, ts.ts1) == (3_000_000, 123456789)
    assert v.handle(Wire().timesync_send(5, 1), 0.0) == []  # an answer, not a request


def test_main_rejects_bad_options(capsys):
    assert main(["--airframe", "no_such_frame"]) == 2
    assert "no such airframes file" in capsys.readouterr().err
    assert main(["--lockstep", "--dt", "0.0005"]) == 2
    assert "whole number of ms" in capsys.readouterr().err
    assert main(["--home", "1,2"]) == 2


# --------------------------------------------------------------------------- processes


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@contextmanager
def sim_process(tmp_path: Path, *args: str) -> Iterator[tuple[int, subprocess.Popen, Path]]:
    """Start `python -m sim.service` on a free port; yields (port, process, stdout file).
    The process writes its --stats-json next to the stdout file (see sim_stats)."""
    port = free_udp_port()
    env = dict(
        os.environ, PYTHONPATH=os.pathsep.join([str(REPO), os.environ.get("PYTHONPATH", "")])
    )
    log = tmp_path / f"sim_{port}.log"
    with open(log, "w") as out:
        proc = subprocess.Popen(
            [
                sys.executable,
                "-m",
                "sim.service",
                "--endpoint",
                f"udpin:127.0.0.1:{port}",
                "--stats-json",
                str(log.with_suffix(".json")),
                *args,
            ],
            cwd=REPO,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
        )
        try:
            yield port, proc, log
        finally:
            if proc.poll() is None:
                proc.send_signal(signal.SIGINT)
                try:
                    proc.wait(5)
                except subprocess.TimeoutExpired:
                    proc.kill()
                    proc.wait(5)


def stop(proc: subprocess.Popen, log: Path) -> str:
    """SIGINT, expect a clean exit 0, return the output."""
    proc.send_signal(signal.SIGINT)
    assert proc.wait(5) == 0, log.read_text()
    return log.read_text()


ERROR_COUNTERS = ("malformed_in", "handler_errors", "pack_errors", "send_errors")


def sim_stats(log: Path) -> dict:
    """The --stats-json the process of sim_process (stdout `log`) wrote at its clean exit."""
    return json.loads(log.with_suffix(".json").read_text())


def assert_no_errors(log: Path, allow: tuple[str, ...] = ()) -> dict:
    """Every error counter of the stopped process is 0 (except those in `allow`); returns
    the counters."""
    doc = sim_stats(log)
    counters = doc["counters"]
    assert doc["errors"] == sum(counters[k] for k in ERROR_COUNTERS)
    bad = {k: counters[k] for k in ERROR_COUNTERS if k not in allow and counters[k] != 0}
    assert not bad, f"simulator errors {bad}: {log.read_text()}"
    return counters


class Controller:
    """A test controller: udpout to the sim, answers each state with rotor commands."""

    def __init__(self, port: int) -> None:
        self.conn = open_link(f"udpout:127.0.0.1:{port}", 255, 190)
        self.answered = -1  # time_boot_ms of the last state answered
        self.latest = None  # the last state received

    def close(self) -> None:
        self.conn.close()

    def connect(self, timeout_s: float = 15.0):
        """Send heartbeats until the vehicle's HEARTBEAT arrives; return it."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 0)
            hb = self.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=0.2)
            if hb is not None:
                return hb
        raise AssertionError("no HEARTBEAT from the sim")

    def wait_state(self, timeout_s: float = 2.0):
        """The next LOCAL_POSITION_NED (the second message of the state pair)."""
        msg = self.conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=timeout_s)
        assert msg is not None, "no state from the sim"
        self.latest = msg
        return msg

    def lockstep(self, n: int, controls_of_step=lambda k: hover_controls()):
        """Answer n new states (each once, starting with the latest one seen); returns the
        state published after the last answer."""
        k = 0
        s = self.latest if self.latest is not None else self.wait_state()
        while True:
            if s.time_boot_ms > self.answered:  # not a re-send
                if k == n:
                    return s
                self.answered = s.time_boot_ms
                controls = controls_of_step(k)
                send_rotor_commands(self.conn.mav, s.time_boot_ms * 1000, controls, True, True)
                k += 1
            s = self.wait_state()


@pytest.fixture
def controller_factory():
    made: list[Controller] = []

    def make(port: int) -> Controller:
        c = Controller(port)
        made.append(c)
        return c

    yield make
    for c in made:
        c.close()


def read_trace(path: Path) -> list[list[str]]:
    return [line.split(",") for line in path.read_text().splitlines()]


def test_lockstep_process_heartbeat_and_200_steps(tmp_path, controller_factory):
    trace = tmp_path / "trace.csv"
    with sim_process(tmp_path, "--lockstep", "--trace-csv", str(trace)) as (port, proc, log):
        ctl = controller_factory(port)
        hb = ctl.connect()
        assert hb.type == mavlink.MAV_TYPE_QUADROTOR
        assert hb.autopilot == mavlink.MAV_AUTOPILOT_GENERIC
        assert hb.get_srcSystem() == 1 and hb.get_srcComponent() == 1
        assert ctl.wait_state().time_boot_ms == 0
        t0 = time.monotonic()
        last = ctl.lockstep(200)
        wall = time.monotonic() - t0
        assert last.time_boot_ms == 200  # exactly 0.2 s of sim time
        print(f"lockstep over UDP: {200 / wall:.0f} steps per wall second")
        out = stop(proc, log)
    assert "stopped at t = 0.200 s sim: 200 steps" in out
    assert "0 pack errors, 0 send errors" in out
    assert assert_no_errors(log)["steps"] == 200
    rows = read_trace(trace)
    assert rows[0][:2] == ["t_s", "r_G_x_m"] and len(rows[0]) == 14 + 4 + 4
    assert rows[0][-4:] == ["u_1", "u_2", "u_3", "u_4"]  # the applied rotor commands
    assert len(rows) == 1 + 201 and float(rows[-1][0]) == pytest.approx(0.2)


def _deterministic_run(tmp_path: Path, factory, seed: int, name: str) -> str:
    trace = tmp_path / name
    args = (
        "--lockstep",
        "--disturbance",
        "uniform",
        "--seed",
        str(seed),
        "--trace-csv",
        str(trace),
    )
    with sim_process(tmp_path, *args) as (port, proc, log):
        ctl = factory(port)
        ctl.connect()
        ctl.lockstep(300, lambda k: hover_controls(1.3 if k < 150 else 0.9))
        stop(proc, log)
    assert_no_errors(log)
    return trace.read_text()


def test_lockstep_runs_are_bit_identical(tmp_path, controller_factory):
    a = _deterministic_run(tmp_path, controller_factory, 7, "a.csv")
    b = _deterministic_run(tmp_path, controller_factory, 7, "b.csv")
    assert a == b
    rows = [line.split(",") for line in a.splitlines()[1:]]
    assert len(rows) == 301
    assert max(float(r[3]) for r in rows) > 0.01  # it flew: the trace is not trivial
    c = _deterministic_run(tmp_path, controller_factory, 8, "c.csv")
    assert c != a  # the disturbance enters the physics


def test_garbage_does_not_stop_the_vehicle(tmp_path, controller_factory):
    with sim_process(tmp_path, "--lockstep") as (port, proc, log):
        ctl = controller_factory(port)
        ctl.connect()
        ctl.lockstep(50)
        rng = np.random.default_rng(1)
        junk = [rng.bytes(n) for n in (1, 7, 40, 300)]
        junk += [b"\xfd\xff\x00\x00\x00\x01\x01" + b"\x00" * 10, b"\xfe\x09garbage"]
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as other:
            for j in junk:
                other.sendto(j, ("127.0.0.1", port))  # a stranger
                ctl.conn.write(j)  # and the controller's own address
            last = ctl.lockstep(50)
            assert last.time_boot_ms == 100
            other.setblocking(False)
            with pytest.raises(BlockingIOError):  # garbage did not make it a peer
                other.recv(2048)
        out = stop(proc, log)
    assert "100 steps" in out
    malformed = int(out.split(" malformed")[0].rsplit(" ", 1)[-1])
    assert malformed >= len(junk)
    # garbage is malformed input, not an error of the vehicle's own
    assert assert_no_errors(log, allow=("malformed_in",))["malformed_in"] == malformed


def test_real_time_watchdog_cuts_and_the_vehicle_lands(tmp_path, controller_factory):
    with sim_process(tmp_path, "--command-timeout", "0.3") as (port, proc, log):
        ctl = controller_factory(port)
        ctl.connect()
        climb = hover_controls(1.2)
        t_end = time.monotonic() + 0.6
        while time.monotonic() < t_end:  # fly up for 0.6 s at ~200 Hz
            send_rotor_commands(ctl.conn.mav, 0, climb, True, False)
            time.sleep(0.005)
            while ctl.conn.recv_match(blocking=False) is not None:
                pass
        t_last = time.monotonic()
        cut = None
        highest = 0.0
        deadline = t_last + 5.0
        while time.monotonic() < deadline and cut is None:
            m = ctl.conn.recv_match(type=["STATUSTEXT", "LOCAL_POSITION_NED"], timeout=0.5)
            if m is not None and m.get_type() == "LOCAL_POSITION_NED":
                highest = max(highest, -m.z)
            elif m is not None:
                cut = m
        assert cut is not None, "no STATUSTEXT from the watchdog"
        assert "rotors cut" in cut.text and cut.severity == mavlink.MAV_SEVERITY_WARNING
        assert 0.2 < time.monotonic() - t_last < 4.0
        assert highest > 0.1  # it had climbed
        landed = False
        deadline = time.monotonic() + 6.0
        while time.monotonic() < deadline and not landed:
            m = ctl.conn.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
            if m is not None:
                highest = max(highest, -m.z)
                landed = m.z >= 0.0 and abs(m.vz) < 1e-9
        assert landed, "the vehicle did not come down after the cut"
        hb = ctl.conn.recv_match(type="HEARTBEAT", blocking=True, timeout=2.0)
        assert hb is not None and not hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        out = stop(proc, log)
    assert "1 watchdog cuts" in out
    assert "WARNING: rotor commands lost for" in out  # also in the process's log
    assert assert_no_errors(log)["watchdog_cuts"] == 1


def test_home_option_moves_the_origin():
    v = SimVehicle(AIRFRAME, home=Home(10.0, 20.0, 100.0))
    v.start(0.0)
    v.handle(command_msg(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 115, 1000), 0.0)
    (h,) = of_type(v.step(0.001), "HIL_STATE_QUATERNION")
    assert (h.lat, h.lon, h.alt) == (100_000_000, 200_000_000, 100_000)


def test_real_time_duration_stops_by_itself(tmp_path):
    trace = tmp_path / "rt.csv"
    args = ("--duration", "0.2", "--trace-csv", str(trace), "--airframe", "hexa_x")
    with sim_process(tmp_path, *args) as (_port, proc, log):
        assert proc.wait(15) == 0, log.read_text()
    out = log.read_text()
    assert "6 rotors" in out and "stopped at t = 0.200 s sim: 200 steps" in out
    rows = read_trace(trace)
    assert len(rows) == 1 + 201 and len(rows[0]) == 14 + 6 + 6
    assert all(float(r[3]) == 0.0 for r in rows[1:])  # disarmed: resting on the ground
    doc = sim_stats(log)
    assert (doc["steps"], doc["t_s"], doc["errors"]) == (200, 0.2, 0)
    assert_no_errors(log)


# --------------------------------------------------------------------------- the emulated rig

HOVER = load_airframe(resolve_params_path("quanser_hover", "airframes"))


def _rig_state(msgs):
    """(ZYX roll, pitch, yaw of q_GB [rad], the FRD rates, t_ms) of the state pair."""
    from mavctl.link.frames import quat_ned_frd_from_gb
    from sim.plant.quanser_rig import euler_zyx_from_quat

    aq = of_type(msgs, "ATTITUDE_QUATERNION")[0]
    q_ned = (aq.q1, aq.q2, aq.q3, aq.q4)
    q_gb = quat_ned_frd_from_gb(q_ned)  # the map is its own inverse (T q T)
    return euler_zyx_from_quat(q_gb), (aq.rollspeed, aq.pitchspeed, aq.yawspeed), aq.time_boot_ms


def test_rig_vehicle_reports_encoder_angles_and_no_rate():
    v = SimVehicle(HOVER, lockstep=True, dt_s=0.002, initial_altitude_m=2.0)
    assert v.rig is not None and v.plant is v.rig
    v.rig.reset(r_G=(0, 0, 2), euler_rad=(0.03, -0.02, 0.5), voltages=v.rig.hover_voltages())
    first = v.start(0.0)
    assert "HIGHRES_IMU" not in types(first)  # encoders only: no IMU stream
    euler, rates, t_ms = _rig_state(first)
    assert t_ms == 0 and all(math.isnan(w) for w in rates)  # no rate sensor: NaN fields
    quantum = 2 * math.pi / 8192
    for angle, true in zip(euler, (0.03, -0.02, 0.5), strict=True):
        counts = angle / quantum
        assert counts == pytest.approx(round(counts), abs=1e-6)  # whole encoder counts
        assert abs(angle - true) <= quantum  # within one count (no glitch at this seed)
    att = of_type(first, "ATTITUDE")[0]
    assert math.isnan(att.rollspeed) and att.roll == pytest.approx(euler[0], abs=1e-6)
    status = of_type(first, "SYS_STATUS")[0]
    assert not status.onboard_control_sensors_present & mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    ack = v.handle(command_msg(mavlink.MAV_CMD_REQUEST_MESSAGE, 105), 0.0)  # HIGHRES_IMU
    assert ack[0].result == mavlink.MAV_RESULT_UNSUPPORTED
    # one step of 2 ms (two 1 ms sub-steps), the next encoder sample
    c = (0.6, 0.6, 0.6, 0.6)
    out = v.handle(rotor_msg(0, c), 0.0)
    assert v.t_us == 2000 and _rig_state(out)[2] == 2
    assert v.rig.commands == pytest.approx((14.4,) * 4)  # c * 24 V: voltage commands


def test_rig_commands_are_volts_saturated_and_the_step_is_the_sample_period():
    v = SimVehicle(HOVER, lockstep=True, dt_s=0.002)
    v.start(0.0)
    v.handle(rotor_msg(0, (1.0, 0.0, 0.5, 2.0)), 0.0)  # 2.0 is clipped to 1: 24 V
    assert v.rig.commands == pytest.approx((24.0, 0.0, 12.0, 24.0))
    with pytest.raises(ValueError, match="measurement period 0.002 s"):
        SimVehicle(HOVER, lockstep=True, dt_s=0.001)
    rt = SimVehicle(HOVER, dt_s=0.001, state_rate_hz=1000.0)  # real time: state at 500 Hz
    assert rt.interval_us(mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION) == 2000


def test_inject_failure_sticks_a_rotor_and_ok_restores_it():
    hexa = load_airframe(resolve_params_path("hexa_x", "airframes"))
    v = SimVehicle(hexa, lockstep=True, initial_altitude_m=2.0)
    v.start(0.0)
    A = mavlink
    inject = A.MAV_CMD_INJECT_FAILURE
    c = (0.6,) * 6
    for _ in range(50):
        v.handle(rotor_msg(v.t_us, c), 0.0)
    ack = v.handle(command_msg(inject, A.FAILURE_UNIT_SYSTEM_MOTOR, A.FAILURE_TYPE_OFF, 3), 0.0)
    assert ack[0].result == A.MAV_RESULT_ACCEPTED
    out = []
    for _ in range(200):  # 0.2 s = 20 Tw: the stuck rotor has spun down
        out += v.handle(rotor_msg(v.t_us, c), 0.0)
    f = v.plant.thrusts_N
    assert f[2] < 1e-6 and min(f[i] for i in (0, 1, 3, 4, 5)) > 1.0  # only rotor 3 is off
    status = of_type(out, "ACTUATOR_OUTPUT_STATUS")[-1]  # the ACTUAL outputs
    assert status.actuator[2] < 1e-3 and status.actuator[0] == pytest.approx(0.6, abs=1e-3)
    bad = v.handle(command_msg(inject, A.FAILURE_UNIT_SYSTEM_MOTOR, A.FAILURE_TYPE_OFF, 7), 0.0)
    assert bad[0].result == A.MAV_RESULT_DENIED  # no motor 7 on a hexa
    gps = v.handle(command_msg(inject, A.FAILURE_UNIT_SENSOR_GPS, A.FAILURE_TYPE_OFF, 0), 0.0)
    assert gps[0].result == A.MAV_RESULT_UNSUPPORTED
    ok = v.handle(command_msg(inject, A.FAILURE_UNIT_SYSTEM_MOTOR, A.FAILURE_TYPE_OK, 3), 0.0)
    assert ok[0].result == A.MAV_RESULT_ACCEPTED
    for _ in range(200):
        v.handle(rotor_msg(v.t_us, c), 0.0)
    assert v.plant.thrusts_N[2] == pytest.approx(v.plant.thrusts_N[0], rel=1e-6)


def test_fail_rotor_option_schedules_the_failure_on_sim_time():
    v = SimVehicle(AIRFRAME, lockstep=True, initial_altitude_m=2.0, rotor_failures=[(0.01, 2, 0.0)])
    v.start(0.0)
    out = fly_lockstep(v, 9, hover_controls())
    assert not v.plant.failed_rotors
    out = fly_lockstep(v, 2, hover_controls())
    assert v.plant.failed_rotors == {1: 0.0}
    assert any("rotor 2 failed" in m.text for m in of_type(out, "STATUSTEXT"))
    with pytest.raises(ValueError, match="cannot fail rotor 5"):
        SimVehicle(AIRFRAME, rotor_failures=[(1.0, 5, 0.0)])
    assert main(["--fail-rotor", "2@x"]) == 2


def test_deferred_streams_are_the_same_messages_after_the_state():
    """defer_rest (the lockstep service loop): a step returns the state pair alone and
    publish_rest() the other streams due at that step; together, in that order, they are
    exactly what the vehicle publishes without deferring."""
    plain, deferred = lockstep_vehicle(), SimVehicle(AIRFRAME, lockstep=True)
    deferred.defer_rest = True
    assert types(deferred.start(0.0)) == ["ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"]
    assert "HIGHRES_IMU" in types(deferred.publish_rest(0.0))
    assert deferred.publish_rest(0.0) == []  # once per published step
    hover = hover_controls()
    seen_rest = set()
    for _ in range(60):
        a = plain.handle(rotor_msg(plain.t_us, hover), 0.0)
        state = deferred.handle(rotor_msg(deferred.t_us, hover), 0.0)
        rest = deferred.publish_rest(0.0)
        assert types(state) == ["ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"]
        assert [m.to_dict() for m in state + rest] == [m.to_dict() for m in a]
        seen_rest |= set(types(rest))
    assert {"HIGHRES_IMU", "ATTITUDE", "ACTUATOR_OUTPUT_STATUS"} <= seen_rest


# --------------------------------------------------------------------------- errors are heard


def _unpackable_heartbeat(v: SimVehicle):
    return v.enc.heartbeat_encode(300, 0, 0, 0, 0, 3)  # type is a uint8: cannot be packed


def _datagram_types(rx: socket.socket) -> list[str]:
    data, _ = rx.recvfrom(65535)
    return types(mavlink.MAVLink(None).parse_buffer(data) or [])


def test_link_counts_logs_and_drops_a_message_it_cannot_pack():
    """A message that cannot be packed is dropped (the rest of the datagram goes out),
    counted in pack_errors (and SYS_STATUS errors_comm) and logged with its traceback at
    most once per second, with the number suppressed in between."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(2.0)
        conn = open_link(f"udpout:127.0.0.1:{rx.getsockname()[1]}", 1, 1)
        try:
            v = SimVehicle(AIRFRAME)
            now = [100.0]
            log = io.StringIO()
            link = Link(conn, v.stats, errors=ErrorLog(log, clock=lambda: now[0]))
            state = v.start(0.0)[:2]
            link.send([*state, _unpackable_heartbeat(v), *v.announce(0.0)])
            # announce: HEARTBEAT + BATTERY_STATUS (the power source, battery slice)
            assert _datagram_types(rx) == [*types(state), "HEARTBEAT", "BATTERY_STATUS"]
            assert v.stats.pack_errors == 1 and v.stats.handler_errors == 0
            first = log.getvalue()
            assert first.startswith("mavctl sim: pack error: cannot pack HEARTBEAT: error(")
            assert "Traceback (most recent call last)" in first and "struct.error" in first
            now[0] += 0.5  # within the second: counted, not logged
            for _ in range(3):
                link.send([_unpackable_heartbeat(v)])
            assert v.stats.pack_errors == 4 and log.getvalue() == first
            now[0] += 0.6
            link.send([_unpackable_heartbeat(v)])
            lines = [ln for ln in log.getvalue().splitlines() if ln.startswith("mavctl sim:")]
            assert len(lines) == 2 and lines[1].endswith("(3 more suppressed since the last one)")
            (status,) = v.emit("SYS_STATUS", 0.0)
            assert status.errors_comm == 5 == v.stats.errors
        finally:
            conn.close()


def test_run_survives_a_stream_that_cannot_be_packed(monkeypatch):
    """Through the real loop: an ATTITUDE encoder (registered in the stream table) whose
    message cannot be packed; every other stream still flows, each failure is counted and
    told once (a line with its traceback, or in a "more suppressed" count)."""

    def bad_attitude(v):
        return [v.enc.attitude_encode(2**40, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)]  # uint32 time

    table = streams.STREAM_BY_NAME
    monkeypatch.setitem(table, "ATTITUDE", replace(table["ATTITUDE"], encode=bad_attitude))
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as rx:
        rx.bind(("127.0.0.1", 0))
        rx.settimeout(2.0)
        conn = open_link(f"udpout:127.0.0.1:{rx.getsockname()[1]}", 1, 1)
        try:
            v = SimVehicle(AIRFRAME)
            log = io.StringIO()
            result = run(v, conn, duration_s=0.2, log=log)
            seen = set()
            rx.settimeout(0.0)
            try:
                while True:
                    seen |= set(_datagram_types(rx))
            except BlockingIOError:
                pass
        finally:
            conn.close()
    assert result.steps == 200
    assert v.stats.pack_errors == 11  # ATTITUDE at 50 Hz over [0, 0.2] s
    assert v.stats.errors == 11 and "11 pack errors" in result.summary()
    assert {"HEARTBEAT", "LOCAL_POSITION_NED", "HIGHRES_IMU"} <= seen and "ATTITUDE" not in seen
    text = log.getvalue()
    logged = text.count("mavctl sim: pack error: cannot pack ATTITUDE")
    told = sum(int(m) for m in re.findall(r"(\d+) more suppressed", text))
    assert 1 <= logged <= 1 + int(result.wall_s) and logged + told == 11, text  # 1 per s
    assert text.count("Traceback") == logged
