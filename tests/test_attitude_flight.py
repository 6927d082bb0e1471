"""The attitude interface end to end: `mavctl run --vehicle-interface attitude` flies
`mavctl sim --autopilot px4` (PX4's attitude and rate loops) and `--autopilot ardupilot`
(ArduCopter's) through the demo's ground station (mavctl.experiments.demo): mavctl requests
the streams, streams setpoints, (ArduPilot: sets GUID_OPTIONS bit 3,) switches the autopilot
to OFFBOARD / GUIDED_NOGPS and arms it itself, and disarms it after landing. Real processes
on loopback, bounded in time."""

from __future__ import annotations

import functools
import json
import math
import threading

import pytest
from relay import Faults, UdpRelay
from test_service import assert_no_errors, side_by_side

from mavctl.experiments.demo import Demo, SmoothPath, _tilt_deg, corner_overshoots, free_udp_port
from mavctl.service.app import LATENCY_MAX_S

# the demo square's bounds for this interface (README, "Vehicle interfaces")
CLOSEST_M = 0.05  # every waypoint passed within this [m]
TRACKING_M = 0.6  # position never further than this from the streamed command [m]
# jerk-limited targets: no corner passed by more than this [m] (mavctl's own attitude loop:
# 0.000 m; PX4's about 0.03 m; ArduCopter's untuned attitude gains 0.07-0.11 m, CI 0.108)
OVERSHOOT_M = {"none": 0.1, "px4": 0.1, "ardupilot": 0.15}
# ... and no tilt above this [deg]: the demo's 12 deg (mavctl's own attitude loop: 9.7 deg;
# PX4's: 9.6 deg); ArduCopter's untuned default attitude gains overshoot to 15.5-18.2 deg in
# lockstep (where the arming instant still follows the wall clock) and 18.8 deg in real time
TILT_DEG = {"none": 12.0, "px4": 12.0, "ardupilot": 20.0}


def _fly_square(tmp_path, lockstep: bool, faults: Faults | None = None, autopilot: str = "px4"):
    relays: list[UdpRelay] = []

    def via(sim_port: int) -> int:
        relays.append(UdpRelay(sim_port, up=faults, down=faults, seed=3))
        return relays[-1].port

    demo = Demo(
        tmp_path, "quad_x", 0, 4.0, 2.0, 1.0, 150.0, autopilot, lockstep, via if faults else None
    )
    try:
        summary = demo.run()  # raises DemoError if a waypoint is missed or nothing disarms
    finally:
        for r in relays:
            r.close()
    stats = json.loads((tmp_path / "controller.json").read_text())
    assert_no_errors(tmp_path / "controller.json")
    sim_log = (tmp_path / "sim.log").read_text()
    return summary, stats, sim_log


# what the autopilot said (sim.log) when mavctl did the companion's part: the offboard mode
# (ArduCopter says nothing on a mode change), arming, and the disarm after landing
SAID = {
    "px4": ("mode changed to Offboard", "Armed by external command", "Disarmed by"),
    "ardupilot": ("Arming motors", "Disarming motors"),
}


def _assert_square(tmp_path, autopilot: str, summary: dict, stats: dict, sim_log: str) -> None:
    """The demo square's bounds for this interface, and the companion's part, as the
    autopilot itself reported it."""
    print(
        f"{autopilot}: closest {max(summary['closest_approach_m']):.3f} m, tracking "
        f"{summary['max_tracking_error_m']:.2f} m, overshoot "
        f"{summary['max_corner_overshoot_m']:.3f} m, tilt {summary['peak_tilt_deg']:.1f} deg"
    )
    assert max(summary["closest_approach_m"]) < CLOSEST_M, summary["closest_approach_m"]
    assert summary["max_tracking_error_m"] < TRACKING_M
    assert len(summary["corner_overshoot_m"]) == 4
    overshoot = summary["max_corner_overshoot_m"]
    assert overshoot <= OVERSHOOT_M[autopilot], summary["corner_overshoot_m"]
    assert 3.0 < summary["peak_tilt_deg"] <= TILT_DEG[autopilot]  # it leant into the corners
    for said in SAID[autopilot]:
        assert said in sim_log, sim_log
    assert stats["counters"]["latency_warnings"] == 0
    if autopilot == "ardupilot":  # GUID_OPTIONS bit 3 set by mavctl, the GCS told
        ctl_log = (tmp_path / "controller.log").read_text()
        assert "setting ArduPilot GUID_OPTIONS 0 -> 8" in ctl_log, ctl_log


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_demo_square_through_the_autopilot_personalities_in_lockstep(tmp_path, autopilot):
    _assert_square(tmp_path, autopilot, *_fly_square(tmp_path, True, autopilot=autopilot))


def test_demo_squares_in_real_time_through_both_personalities_and_a_radio_like_link(tmp_path):
    """On the wall clock, flown side by side (three process pairs at once): the square
    through each personality, and through PX4's over a telemetry-radio-like link (50 ms
    one-way with 0-5 ms jitter each way)."""
    radio = Faults(delay_s=0.05, jitter_s=0.005)
    jobs = {
        "px4": functools.partial(_fly_square, tmp_path / "px4", False, autopilot="px4"),
        "ardupilot": functools.partial(
            _fly_square, tmp_path / "ardupilot", False, autopilot="ardupilot"
        ),
        "radio": functools.partial(_fly_square, tmp_path / "radio", False, faults=radio),
    }
    for name in jobs:
        (tmp_path / name).mkdir()
    flown = side_by_side(jobs, 240.0)
    for autopilot in SAID:
        _assert_square(tmp_path / autopilot, autopilot, *flown[autopilot])
    summary, stats, _ = flown["radio"]
    assert stats["vehicle_rtt_ms"]["mean"] > 100.0  # the delay was there
    assert 0.05 < LATENCY_MAX_S["attitude"]  # within the documented maximum: no warning
    assert stats["counters"]["latency_warnings"] == 0
    assert max(summary["closest_approach_m"]) < CLOSEST_M, summary["closest_approach_m"]
    assert summary["max_tracking_error_m"] < TRACKING_M


def test_demo_square_on_the_rotors_interface_meets_the_smoothness_targets(tmp_path):
    """`mavctl demo` itself (mavctl flies the rotors), lockstep: the summary's figures."""
    summary, stats, _ = _fly_square(tmp_path, lockstep=True, autopilot="none")
    assert max(summary["closest_approach_m"]) < CLOSEST_M, summary["closest_approach_m"]
    overshoot = summary["max_corner_overshoot_m"]
    assert overshoot <= OVERSHOOT_M["none"], summary["corner_overshoot_m"]
    assert 3.0 < summary["peak_tilt_deg"] <= TILT_DEG["none"]


def test_demo_corner_overshoot_and_tilt_measures():
    """The summary's measures on known samples: beyond the corner along the incoming leg,
    within the leg's window only; tilt from roll and pitch."""
    path = SmoothPath((0.0, 0.0, 2.0)).line_to((4.0, 0.0, 2.0), 1.0).hold(2.0)
    path.line_to((4.0, -4.0, 2.0), 1.0)
    t1 = path.legs[1].t0_s
    samples = [(1.0, (2.0, 0.5, 2.0)), (t1 - 0.5, (4.2, 0.0, 2.0)), (t1 + 1, (4.3, -1.0, 2.0))]
    samples += [(t1 + 5.0, (4.0, -4.05, 2.0))]
    assert corner_overshoots(samples, path, range(2)) == pytest.approx([0.2, 0.05])
    assert corner_overshoots([(1.0, (1.0, 0.0, 2.0))], path, range(1)) == [0.0]  # short of it
    assert _tilt_deg(0.0, 0.0) == 0.0
    assert _tilt_deg(math.radians(9.0), 0.0) == pytest.approx(9.0)
    assert _tilt_deg(math.radians(3.0), math.radians(4.0)) == pytest.approx(5.0, abs=0.01)


def test_autopilot_leaving_offboard_is_not_fought(procs, tmp_path):
    """Real time, a 2 m hover through the PX4 personality; the commands towards it are cut
    for 1.5 s (over its COM_OF_LOSS_T of 1 s): PX4 leaves OFFBOARD for its failsafe, Hold.
    mavctl stops commanding, tells the GCS, and once the link is back asks for nothing
    (no OFFBOARD, no disarm): the vehicle stays in Hold, flying, in the autopilot's hands."""
    from test_restart import _hover
    from test_service import Gcs

    sim_port = free_udp_port()
    relay = UdpRelay(sim_port)
    sim_url = f"udpin:127.0.0.1:{sim_port}"
    procs.start("sim", ["sim", "--autopilot", "px4", "--endpoint", sim_url])
    gcs_port = free_udp_port()
    procs.start(
        "ctl",
        ["run", "--vehicle-interface", "attitude", "--vehicle", f"udpout:127.0.0.1:{relay.port}"]
        + ["--gcs", f"udpin:127.0.0.1:{gcs_port}", "--stats-json", str(tmp_path / "stats.json")],
    )
    gcs = Gcs(gcs_port)
    try:
        assert gcs.recv(["LOCAL_POSITION_NED"], 30) is not None, procs.output("ctl")
        _hover(gcs, 2.0)
        relay.up = Faults(loss=1.0)
        threading.Timer(1.5, setattr, (relay, "up", Faults())).start()
        left = gcs.recv(["STATUSTEXT"], 5, cond=lambda m: "left OFFBOARD" in m.text)
        assert left is not None, gcs.texts
        gcs.recv(["STATUSTEXT"], 4.0, cond=lambda m: False)  # the link back; 4 s more
        last = gcs.recv(["LOCAL_POSITION_NED"], 2)
    finally:
        gcs.conn.close()
        relay.close()
        procs.stop_all()
    sim_log = procs.output("sim")
    assert sim_log.count("mode changed to Offboard") == 1, sim_log  # never asked again
    assert "Hold" in sim_log and "Disarmed" not in sim_log, sim_log
    assert last is not None and abs(last.z + 2.0) < 0.5  # still flying, held by PX4
    assert_no_errors(tmp_path / "stats.json")
