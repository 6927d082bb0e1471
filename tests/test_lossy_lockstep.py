"""Lockstep over a lossy vehicle link, and the link's round trip (TIMESYNC).

Real processes on 127.0.0.1 with the seeded relay of tests/relay.py on the vehicle link
(controller udpout -> relay -> simulator udpin). A lost state or command only costs time:
the simulator re-sends its state after a timeout adapted to the measured round trip, the
controller answers a re-sent state with the same command, and the trace of the flight is
the lossless one, bit for bit. Every wait is bounded; nothing here asserts a wall-clock
duration (the speed under loss is a figure of scripts/bench, not a test).
"""

from __future__ import annotations

import json
import math
import signal
from pathlib import Path

import pytest
from relay import Faults, UdpRelay
from test_service import Gcs, Procs, _fly_to_target, _rows, assert_no_errors

from mavctl.experiments.demo import free_udp_port
from mavctl.link.dialect import mavlink
from mavctl.link.round_trip import RoundTrip, TimesyncClient
from mavctl.link.vehicle_link import ARMED_FLAG, LOCKSTEP_FLAG
from mavctl.model.loader import load_airframe
from sim.service.vehicle import RESEND_FLAT, RESEND_MIN_S, RESEND_WALL_S, SimVehicle

ROOT = Path(__file__).resolve().parent.parent
QUAD = load_airframe(ROOT / "params/airframes/quad_x.toml")
SEED = 5  # the flight of tests/test_service.py
T_MAX_S = 8.0  # rows compared up to this vehicle time [s]
LOSSY_WAIT_S = 240.0  # bound on the wall time of one flight (a loaded machine) [s]


def _sim_stats(path: Path) -> dict:
    """The simulator's --stats-json, with its error counters checked to be 0."""
    stats = json.loads(path.read_text())
    assert stats["errors"] == 0, stats["counters"]
    return stats


def _fly(procs: Procs, tmp: Path, name: str, relay_faults: Faults | None, seed: int = 1):
    """The lockstep flight of test_service, through a relay with these faults on both
    directions (None: direct). Returns (trace rows, controller stats, sim stats, relay)."""
    sim_port = free_udp_port()
    sim_stats = tmp / f"sim_stats{name}.json"
    sim_args = ["--stats-json", str(sim_stats)]
    if relay_faults is None:
        ctl_port, relay = sim_port, None
    else:
        relay = UdpRelay(sim_port, up=relay_faults, down=relay_faults, seed=seed)
        ctl_port = relay.port
    try:
        trace = _fly_to_target(
            procs,
            tmp,
            f"udpin:127.0.0.1:{sim_port}",
            f"udpout:127.0.0.1:{ctl_port}",
            seed=SEED,
            name=name,
            sim_args=sim_args,
            wait_s=LOSSY_WAIT_S,
        )
    finally:
        if relay is not None:
            relay.close()
    counters = assert_no_errors(tmp / f"stats{name}.json")
    ctl = json.loads((tmp / f"stats{name}.json").read_text())
    ctl["counters"] = counters
    return _rows(trace, T_MAX_S), ctl, _sim_stats(sim_stats), relay


@pytest.fixture(scope="module")
def lossless(tmp_path_factory):
    tmp = tmp_path_factory.mktemp("lossless")
    procs = Procs(tmp)
    try:
        return _fly(procs, tmp, "_direct", None)
    finally:
        procs.stop_all()


def test_the_lossless_flight_measures_the_round_trip(lossless):
    rows, ctl, sim, _ = lossless
    assert float(rows[-1][0]) == T_MAX_S
    rtt = ctl["vehicle_rtt_ms"]  # TIMESYNC, on the controller's wall clock
    assert rtt["samples"] > 0 and math.isfinite(rtt["mean"]) and rtt["mean"] > 0.0
    assert rtt["max"] >= rtt["mean"] > 0.0
    sim_rtt = sim["rtt_ms"]  # the simulator's: state t_k sent -> its command
    assert sim_rtt["samples"] > 0 and sim_rtt["mean"] > 0.0


@pytest.mark.parametrize("loss", [0.05, 0.20])
def test_a_lossy_lockstep_flight_gives_the_lossless_trace(lossless, procs, tmp_path, loss):
    rows, ctl, sim, relay = _fly(procs, tmp_path, f"_loss{loss}", Faults(loss=loss))
    assert relay.counts["up"].dropped > 0 and relay.counts["down"].dropped > 0
    assert sim["counters"]["state_resends"] > 0  # losses were recovered by re-sends
    assert rows == lossless[0]  # bit for bit (repr of every float), to t = 8 s


def test_timesync_round_trip_is_told_to_the_gcs_and_written(procs, tmp_path):
    """Through a relay with 5 ms each way, the controller measures a round trip of at
    least 10 ms, tells the GCS at connect and writes it to --stats-json."""
    delay_s = 0.005
    sim_port, gcs_port = free_udp_port(), free_udp_port()
    stats = tmp_path / "stats.json"
    with UdpRelay(sim_port, up=Faults(delay_s=delay_s), down=Faults(delay_s=delay_s)) as relay:
        procs.start(
            "ctl",
            ["run", "--lockstep", "--vehicle", f"udpout:127.0.0.1:{relay.port}"]
            + ["--gcs", f"udpin:127.0.0.1:{gcs_port}", "--stats-json", str(stats)],
        )
        gcs = Gcs(gcs_port)
        try:  # the GCS is connected before the vehicle link comes up
            assert gcs.recv(["HEARTBEAT"], 20) is not None, procs.output("ctl")
            procs.start("sim", ["sim", "--lockstep", "--endpoint", f"udpin:127.0.0.1:{sim_port}"])
            told = gcs.recv(
                ["STATUSTEXT"], 20, cond=lambda m: m.text.startswith("Vehicle link: RTT")
            )
            assert told is not None, (gcs.texts, procs.output("ctl"))
            told_ms = float(told.text.removeprefix("Vehicle link: RTT ").removesuffix(" ms"))
            assert told_ms >= 2e3 * delay_s
            # a few more requests answered (one every 0.1 s)
            assert gcs.recv(["LOCAL_POSITION_NED"], 20) is not None
            gcs.recv(["NO_SUCH_MESSAGE"], 0.5)
        finally:
            gcs.conn.close()
            procs.kill("ctl", signal.SIGTERM)
            procs.kill("sim", signal.SIGTERM)
    assert_no_errors(stats)
    rtt = json.loads(stats.read_text())["vehicle_rtt_ms"]
    assert rtt["samples"] >= 2
    assert math.isfinite(rtt["mean"]) and rtt["mean"] >= 2e3 * delay_s
    assert "vehicle link RTT (TIMESYNC, wall time): mean" in procs.output("ctl")


# ---------------------------------------------------------------------- units, no sockets


def _enc() -> mavlink.MAVLink:
    return mavlink.MAVLink(None, 1, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)


def _command(t_us: int, armed: bool = True):
    mode = ARMED_FLAG if armed else 0
    return _enc().hil_actuator_controls_encode(t_us, [0.5] * 16, mode, LOCKSTEP_FLAG)


def _state_types(msgs) -> list[str]:
    return [m.get_type() for m in msgs if m.get_type() != "HEARTBEAT"]


def test_the_simulator_answers_timesync_in_lockstep_without_stepping():
    v = SimVehicle(QUAD, lockstep=True)
    v.start(10.0)
    v.handle(_command(0), 10.001)  # armed: time runs
    v.handle(_command(1000), 10.002)
    (answer,) = v.handle(_enc().timesync_encode(0, 987_654_321), 10.003)
    assert answer.get_type() == "TIMESYNC"
    assert (answer.tc1, answer.ts1) == (2_000_000, 987_654_321)  # sim time [ns], echoed
    assert v.t_us == 2000  # a request does not step the vehicle
    assert v.handle(_enc().timesync_encode(answer.tc1, answer.ts1), 10.004) == []


def test_the_state_is_resent_after_the_measured_round_trip_not_0_1_s():
    v = SimVehicle(QUAD, lockstep=True)
    v.start(0.0)
    assert v.resend_after_s() == RESEND_WALL_S  # no round trip measured yet
    v.handle(_command(0), 0.0005)  # state t = 0 sent once at 0.0: a 0.5 ms round trip
    assert v.round_trip.samples == 1
    sent = 0.0005  # state t = 1 ms sent now
    timeout = v.resend_after_s()
    assert RESEND_MIN_S <= timeout < 0.01
    assert v.next_wall_event() == pytest.approx(sent + timeout)
    assert _state_types(v.idle(sent + 0.9 * timeout)) == []
    resent = sent + 1.01 * timeout
    assert _state_types(v.idle(resent)) == ["ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"]
    assert v.stats.state_resends == 1
    assert v.resend_after_s() == pytest.approx(timeout)  # losses: the same timeout ...
    for k in range(RESEND_FLAT - 1):
        v.idle(resent + (k + 1) * timeout * 1.01)
    resent += (RESEND_FLAT - 1) * timeout * 1.01  # the last one
    assert v.stats.state_resends == RESEND_FLAT
    assert v.resend_after_s() == pytest.approx(2 * timeout)  # ... then a backoff
    # a duplicated or late command for an older t_k is ignored, the vehicle does not step
    v.handle(_command(0), resent + 1e-4)
    assert (v.t_us, v.stats.commands_ignored) == (1000, 1)
    v.handle(_command(1000), resent + 2e-4)  # the answer to the re-sent state steps it
    assert v.t_us == 2000
    assert v.round_trip.samples == 1  # Karn: no sample from a state sent twice
    assert v.resend_after_s() == pytest.approx(timeout)  # a new t_k: no backoff


def test_round_trip_estimator_is_rfc6298_and_bounded():
    rt = RoundTrip(window=4)
    assert rt.timeout(0.002, 0.1) == 0.1 and rt.summary_ms()["mean"] is None
    rt.add(0.010)
    assert (rt.srtt_s, rt.rttvar_s) == (0.010, 0.005)
    assert rt.timeout(0.002, 0.1) == pytest.approx(0.030)  # SRTT + 4 RTTVAR
    rt.add(0.002)
    assert rt.rttvar_s == pytest.approx(0.75 * 0.005 + 0.25 * 0.008)
    assert rt.srtt_s == pytest.approx(0.875 * 0.010 + 0.125 * 0.002)
    for _ in range(100):
        rt.add(0.001)
    assert rt.max_s == 0.001 and len(rt._recent) == 4  # the window forgets the 10 ms
    assert rt.timeout(0.002, 0.1) == 0.002  # the floor
    rt.add(math.nan)
    rt.add(-1.0)
    assert rt.samples == 102


def test_timesync_client_counts_each_answer_once():
    c = TimesyncClient(period_s=0.1)
    ts1 = c.request(5.0)
    assert ts1 == 5_000_000_000 and c.request(5.05) is None
    assert c.answer(123, ts1 + 1, 5.01).rtt_s is None  # not one of ours
    got = c.answer(123, ts1, 5.004)
    assert got.rtt_s == pytest.approx(0.004)
    assert c.answer(123, ts1, 5.02).rtt_s is None  # a duplicated answer
    assert c.rtt.samples == 1
    assert c.answer(0, 42, 5.03).reply_ts1 == 42  # the peer's request: to be answered
