"""`mavctl check`: the checks (pure) and the command against real processes on loopback.

The processes: `mavctl check` against `mavctl sim` in real time passes (exit 0) with the
streams' measured rates and the round trip in its table, and the simulator's --stats-json
shows that it took the disarmed commands and never an armed one; against a silent UDP port
(udpout and udpin) it fails with the verdict line and exit 1 within a bound. Every process is
bounded in time and always stopped.
"""

from __future__ import annotations

import json
import re
import signal
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from relay import pty_bridge
from test_service import ENV, ROOT

from mavctl.experiments.demo import free_udp_port
from mavctl.link.dialect import mavlink
from mavctl.model.loader import load_gains
from mavctl.service.check import (
    ATTITUDE,
    ROTORS,
    Observation,
    evaluate,
    format_report,
    link_capacity_bytes_s,
    percentile,
    rate_hz,
    requirements,
)

PY = [sys.executable, "-m", "mavctl.cli"]
GAINS = load_gains(ROOT / "params/gains/flight.toml")  # attitude 1 kHz, position 100 Hz
NEEDS = requirements(GAINS)
T = 3.0  # the synthetic observations' window [s]


def ticks(hz: float, t0: float = 0.0, t1: float = T) -> tuple[float, ...]:
    """Receive times of a stream at hz [Hz] over [t0, t1) [s]."""
    return tuple(float(t) for t in np.arange(t0, t1, 1.0 / hz))


def healthy(**kw) -> Observation:
    """A vehicle that has all the rotors interface needs (more than `mavctl sim`'s 250 Hz
    state), with `kw` replaced."""
    times = {
        "ATTITUDE_QUATERNION": ticks(1000.0),
        "LOCAL_POSITION_NED": ticks(1000.0),
        "ACTUATOR_OUTPUT_STATUS": ticks(50.0),
        "HEARTBEAT": ticks(1.0),
        "EXTENDED_SYS_STATE": (0.5,),
    }
    obs = Observation(
        url="udpout:127.0.0.1:14660",
        heartbeat_wait_s=T,
        autopilot=mavlink.MAV_AUTOPILOT_GENERIC,
        start_s=0.0,
        end_s=T,
        times=times,
        answered=frozenset({"EXTENDED_SYS_STATE"}),
        echo_outputs=((0.0, 0.0, 0.0, 0.0),) * 40,
        rtt_s=(0.001,) * 30,
        bytes_in=3 * 104_000,
        bytes_out=3 * 900,
        commands_sent=50,
    )
    return replace(obs, **kw)


# --------------------------------------------------------------------------- pure functions


def test_rate_is_the_mean_between_first_and_last_message():
    assert rate_hz(ticks(250.0)) == pytest.approx(250.0)
    assert rate_hz((0.0, 0.5, 2.0)) == pytest.approx(1.0)  # 2 intervals in 2 s
    assert np.isnan(rate_hz(())) and np.isnan(rate_hz((1.0,))) and np.isnan(rate_hz((1.0, 1.0)))


def test_percentiles_match_numpy():
    rng = np.random.default_rng(3)
    xs = list(rng.exponential(1.0, 57))
    for q in (0.0, 50.0, 99.0, 100.0):
        assert percentile(xs, q) == pytest.approx(float(np.percentile(xs, q)))
    assert np.isnan(percentile([], 50.0))


def test_capacity_is_baud_over_ten_for_serial_and_none_for_a_network():
    assert link_capacity_bytes_s("/dev/ttyUSB0,921600") == 92160.0
    assert link_capacity_bytes_s("COM3,57600") == 5760.0
    for url in ("udpin:0.0.0.0:14660", "udpout:127.0.0.1:14660", "tcp:127.0.0.1:5760"):
        assert link_capacity_bytes_s(url) is None


def test_a_healthy_vehicle_passes_with_the_rotors_interface():
    rep = evaluate(healthy(), NEEDS)
    assert rep.ok, format_report(rep)
    assert rep.verdict == "PASS: mavctl can fly this vehicle with --vehicle-interface rotors"
    assert rep.supported == (ROTORS,)
    # a generic autopilot flies no attitude setpoints: those rows are not even checked
    assert {r.need.interface for r in rep.rows} == {ROTORS}
    text = format_report(rep)
    assert text.splitlines()[-1] == rep.verdict
    assert "p50 1.00 ms, p99 1.00 ms" in text and "n/a (network)" in text


def test_a_too_slow_state_stream_fails_with_its_rate():
    times = {**healthy().times, "LOCAL_POSITION_NED": ticks(100.0)}
    rep = evaluate(healthy(times=times), NEEDS)
    assert not rep.ok
    assert rep.verdict.startswith("FAIL: LOCAL_POSITION_NED at 100 Hz, needs 250 Hz")
    # just inside the tolerance passes
    times = {**healthy().times, "LOCAL_POSITION_NED": ticks(240.0)}
    assert evaluate(healthy(times=times), NEEDS).ok


def test_hil_state_quaternion_carries_the_state_instead_of_the_pair():
    times = dict(healthy().times)
    del times["ATTITUDE_QUATERNION"], times["LOCAL_POSITION_NED"]
    assert not evaluate(healthy(times=times), NEEDS).ok
    times["HIL_STATE_QUATERNION"] = ticks(1000.0)
    rep = evaluate(healthy(times=times), NEEDS)
    assert rep.ok, format_report(rep)
    assert {r.source for r in rep.rows[:2]} == {"HIL_STATE_QUATERNION"}
    # one message for the pair: fewer bytes needed on the line
    assert rep.needed_bytes_s < evaluate(healthy(), NEEDS).needed_bytes_s


def test_a_stream_that_stopped_fails_though_its_mean_rate_was_high():
    times = {**healthy().times, "ACTUATOR_OUTPUT_STATUS": ticks(50.0, 0.0, 1.0)}
    rep = evaluate(healthy(times=times), NEEDS)
    assert rep.verdict.startswith("FAIL: ACTUATOR_OUTPUT_STATUS stopped"), rep.verdict


def test_extended_sys_state_may_come_on_request_but_must_come():
    times = dict(healthy().times)
    del times["EXTENDED_SYS_STATE"]
    rep = evaluate(healthy(times=times, answered=frozenset()), NEEDS)
    assert rep.verdict == "FAIL: no EXTENDED_SYS_STATE, not even on REQUEST_MESSAGE"


def test_outputs_that_do_not_echo_zero_fail():
    spinning = ((0.0, 0.0, 0.0, 0.0),) * 10 + ((0.0, 0.31, 0.0, 0.0),)
    rep = evaluate(healthy(echo_outputs=spinning), NEEDS)
    assert rep.verdict == "FAIL: a disarmed command spins rotor 2 (output 0.31)"
    assert evaluate(healthy(echo_outputs=()), NEEDS).verdict == (
        "FAIL: no ACTUATOR_OUTPUT_STATUS echoed the disarmed command"
    )
    rep = evaluate(healthy(armed_seen=True), NEEDS)
    assert rep.verdict.startswith("FAIL: the vehicle reported itself armed")


def test_no_heartbeat_fails_first():
    rep = evaluate(Observation("udpin:127.0.0.1:1", heartbeat_wait_s=3.0), NEEDS)
    assert rep.verdict == "FAIL: no HEARTBEAT from the vehicle in 3 s"
    assert format_report(rep).splitlines()[-1] == rep.verdict


def test_a_serial_line_too_slow_for_the_state_fails():
    slow = healthy(url="/dev/ttyUSB0,57600", capacity_bytes_s=5760.0, bytes_in=3 * 5700)
    rep = evaluate(slow, NEEDS)
    assert rep.verdict.startswith("FAIL: serial line too slow"), rep.verdict
    fast = healthy(url="/dev/ttyUSB0,2000000", capacity_bytes_s=200_000.0)
    assert evaluate(fast, NEEDS).ok


def test_a_px4_heartbeat_reports_the_attitude_rows_with_their_rates():
    # a PX4 autopilot streaming its state at 200 Hz, no output echo (it ignores our commands)
    times = {
        "ATTITUDE_QUATERNION": ticks(200.0),
        "LOCAL_POSITION_NED": ticks(200.0),
        "HEARTBEAT": ticks(1.0),
    }
    px4 = healthy(autopilot=mavlink.MAV_AUTOPILOT_PX4, times=times, echo_outputs=())
    rep = evaluate(px4, NEEDS)
    att = [r for r in rep.rows if r.need.interface == ATTITUDE]
    assert [r.source for r in att] == ["ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"]
    assert all(r.ok and r.measured_hz == pytest.approx(200.0) for r in att)
    assert rep.supported == (ATTITUDE,)
    text = format_report(rep)
    assert "  interfaces         attitude\n" in text


# --------------------------------------------------------------------------- processes


def _check(args: list[str], bound_s: float) -> subprocess.CompletedProcess:
    """`mavctl check` with args, which must end within bound_s [s]."""
    return subprocess.run(
        PY + ["check", *args], capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=bound_s
    )


def test_check_against_the_simulator_passes_and_never_arms(procs, tmp_path):  # noqa: F811
    port = free_udp_port()
    stats = tmp_path / "sim.json"
    procs.start(
        "sim",
        ["sim", "--endpoint", f"udpin:127.0.0.1:{port}", "--stats-json", str(stats)],
    )
    done = _check(["--vehicle", f"udpout:127.0.0.1:{port}", "--seconds", "3"], 30.0)
    out = done.stdout
    assert done.returncode == 0, out + done.stderr
    assert out.splitlines()[-1] == (
        "PASS: mavctl can fly this vehicle with --vehicle-interface rotors"
    )
    measured = {
        m: float(hz) for m, hz in re.findall(r"rotors\s+(\w+)\s+([\d.]+) Hz\s+[\d.]+ Hz\s+ok", out)
    }
    assert measured.keys() == {
        "ATTITUDE_QUATERNION",
        "LOCAL_POSITION_NED",
        "ACTUATOR_OUTPUT_STATUS",
        "HEARTBEAT",
    }, out
    # the simulator's default 250 Hz, what the rotors interface is flown on
    assert 240.0 < measured["ATTITUDE_QUATERNION"] < 260.0, measured
    assert 240.0 < measured["LOCAL_POSITION_NED"] < 260.0, measured
    assert 40.0 < measured["ACTUATOR_OUTPUT_STATUS"] < 60.0  # the sim's 50 Hz
    assert re.search(r"EXTENDED_SYS_STATE\s+answered\s+on request\s+ok", out), out
    assert "version            not reported" in out  # the sim has no AUTOPILOT_VERSION
    rtt = re.search(r"round trip\s+p50 ([\d.]+) ms, p99 ([\d.]+) ms \(TIMESYNC, (\d+)", out)
    assert rtt and 0.0 < float(rtt[1]) <= float(rtt[2]) and int(rtt[3]) >= 20, out
    sent = int(re.search(r"(\d+) HIL_ACTUATOR_CONTROLS", out)[1])
    procs.kill("sim", signal.SIGTERM)
    counters = json.loads(stats.read_text())["counters"]
    assert counters["commands_armed"] == 0
    assert counters["commands_applied"] == sent > 0  # it took every disarmed command
    assert counters["watchdog_cuts"] == 0 and counters["disarms"] == 0


@pytest.mark.parametrize(
    ("autopilot", "name"), [("px4", "PX4 (MAV_AUTOPILOT 12)"), ("ardupilot", "ArduPilot")]
)
def test_check_against_the_autopilot_personalities_passes_with_attitude(procs, autopilot, name):
    """`mavctl sim --autopilot px4|ardupilot` streams its state at 50 Hz; the check asks
    for the gains' position rate (100 Hz) as mavctl run does, measures it and passes for
    --vehicle-interface attitude."""
    port = free_udp_port()
    procs.start("sim", ["sim", "--autopilot", autopilot, "--endpoint", f"udpin:127.0.0.1:{port}"])
    done = _check(["--vehicle", f"udpout:127.0.0.1:{port}", "--seconds", "3"], 30.0)
    out = done.stdout
    assert done.returncode == 0, out + done.stderr
    assert out.splitlines()[-1] == (
        "PASS: mavctl can fly this vehicle with --vehicle-interface attitude"
    )
    assert name in out, out
    measured = dict(re.findall(r"attitude\s+(\w+)\s+([\d.]+) Hz\s+100 Hz\s+ok", out))
    assert measured.keys() == {"ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"}, out
    assert all(95.0 < float(hz) < 105.0 for hz in measured.values()), measured


@pytest.mark.parametrize("mode", ["udpout", "udpin"])
def test_check_against_a_silent_port_fails_in_bounded_time(mode):
    done = _check(["--vehicle", f"{mode}:127.0.0.1:{free_udp_port()}", "--seconds", "3"], 10.0)
    assert done.returncode == 1, done.stdout + done.stderr
    assert done.stdout.splitlines()[-1] == "FAIL: no HEARTBEAT from the vehicle in 3 s"


def test_check_refuses_bad_arguments():
    short = _check(["--seconds", "1"], 10.0)  # under two HEARTBEAT periods
    assert short.returncode == 2 and "--seconds: must be at least 2 s" in short.stderr
    bad = _check(["--vehicle", str(Path("/dev/mavctl-no-such-tty")) + ",57600"], 10.0)
    assert bad.returncode == 2 and "cannot open" in bad.stderr


def test_check_over_a_serial_line_too_slow_for_the_vehicle_fails(procs):  # noqa: F811
    # a pty pair passes bytes at any speed: the baud only sets the capacity checked. On a
    # serial line the simulator sends the position at 100 Hz (vehicle_link.SERIAL): at
    # 921600 baud the check passes; a check told the line is 230400 baud finds the needed
    # streams (attitude 250 Hz, position 100 Hz, outputs, heartbeat) over 80 % of it
    with pty_bridge() as (dev_sim, dev_check):
        procs.start("sim", ["sim", "--endpoint", f"{dev_sim},921600"])
        done = _check(["--vehicle", f"{dev_check},921600", "--seconds", "3"], 30.0)
        procs.kill("sim", signal.SIGTERM)
    assert done.returncode == 0, done.stdout + done.stderr
    assert re.search(r"rotors\s+LOCAL_POSITION_NED\s+(99|100)\.\d Hz\s+100 Hz\s+ok", done.stdout), (
        done.stdout
    )
    with pty_bridge() as (dev_sim, dev_check):
        procs.start("sim", ["sim", "--endpoint", f"{dev_sim},921600"])
        done = _check(["--vehicle", f"{dev_check},230400", "--seconds", "3"], 30.0)
    assert done.returncode == 1, done.stdout + done.stderr
    assert "link capacity      23040 bytes/s (baud / 10)" in done.stdout
    assert done.stdout.splitlines()[-1].startswith(
        "FAIL: serial line too slow: the needed streams take 22061 bytes/s, over 80% of its "
        "23040 bytes/s"
    ), done.stdout
