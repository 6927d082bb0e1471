"""MAVProxy (1.8.75) as the ground station: upload a mission, arm, fly it in AUTO.MISSION.

The simulated vehicle and the controller run in lockstep on free loopback ports; MAVProxy,
headless, is their only ground station (on the controller's GCS port). The test types
MAVProxy commands on its stdin as a user would (see mavproxy_util for why it is not
--non-interactive), reads its console output, and watches the telemetry MAVProxy forwards
to a second output (--out udpout:127.0.0.1:R). Flow:
    wp load FILE      QGC WPL 110: home, NAV_TAKEOFF 3 m, 3 NAV_WAYPOINTs 5 m apart
                      (GLOBAL_RELATIVE_ALT), NAV_RETURN_TO_LAUNCH  -> "Sent all 6 waypoints"
    wp list           downloaded again and saved: equal to the file
    arm throttle      COMMAND_LONG COMPONENT_ARM_DISARM -> ACCEPTED
    long MAV_CMD_DO_SET_MODE 1 4 4   PX4 AUTO.MISSION (MAVProxy 1.8.75's `mode MISSION`
                      fails for a PX4 vehicle: it passes pymavlink's mode tuple as a float)
Then: MISSION_ITEM_REACHED for every item, each with the vehicle within the item's
acceptance radius (3D, as the navigator checks it), MISSION_CURRENT COMPLETE, landed at
home and auto-disarmed, all within a bounded wall time.
"""

from __future__ import annotations

import importlib.util
import json
import math
import os
import sys
import time
from pathlib import Path

import pytest
from mavproxy_util import (
    MavProxy,
    Observer,
    Processes,
    from_vehicle,
    is_armed,
    read_wpl,
    same_items,
    write_wpl,
)

from mavctl.autopilot.px4_modes import Mode
from mavctl.experiments.demo import free_udp_port
from mavctl.link.dialect import mavlink
from mavctl.link.geodesy import Home, global_from_ned, ned_from_global
from mavctl.service.app import ERROR_COUNTERS

HOME = Home(-23.2123, -45.8739, 610.0)  # the controller's default home = local origin
ALT_M = 3.0  # mission height above home [m]
FLIGHT_WALL_S = 150.0  # arm -> disarmed; 27 s of vehicle time, 15-35 s wall (lockstep 0.8-1.7x)
POS_TOL_M = 0.1  # telemetry is 20 Hz: the vehicle moves a little between two samples

HAVE_MAVPROXY = importlib.util.find_spec("MAVProxy") is not None
pytestmark = pytest.mark.skipif(
    not HAVE_MAVPROXY and not os.environ.get("CI"),
    reason="MAVProxy not installed (pip install --no-deps MAVProxy==1.8.75)",
)

A = mavlink
GLOBAL, RELATIVE = A.MAV_FRAME_GLOBAL, A.MAV_FRAME_GLOBAL_RELATIVE_ALT


def _latlon(north: float, east: float) -> tuple[float, float]:
    lat, lon, _ = global_from_ned(HOME, north, east, 0.0)
    return round(lat, 7), round(lon, 7)  # what MISSION_ITEM_INT carries (1e-7 deg)


def mission_items() -> list[tuple]:
    """(frame, command, p1, p2, p3, p4, lat, lon, alt) for the WPL file."""
    wp = A.MAV_CMD_NAV_WAYPOINT
    return [
        (GLOBAL, wp, 0, 0, 0, 0, HOME.lat_deg, HOME.lon_deg, HOME.alt_m),  # home (item 0)
        (RELATIVE, A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, HOME.lat_deg, HOME.lon_deg, ALT_M),
        (RELATIVE, wp, 0, 0, 0, 0, *_latlon(5.0, 0.0), ALT_M),  # NAV_ACC_RAD
        (RELATIVE, wp, 0, 1.0, 0, 0, *_latlon(5.0, 5.0), ALT_M),  # its own radius: 1 m
        (RELATIVE, wp, 0, 0, 0, 0, *_latlon(0.0, 5.0), ALT_M),
        (RELATIVE, A.MAV_CMD_NAV_RETURN_TO_LAUNCH, 0, 0, 0, 0, 0, 0, 0),
    ]


def target_ned(item: tuple) -> tuple[float, float, float]:
    """Where the navigator considers the item reached (local NED about home)."""
    frame, command, *_, lat, lon, alt = item
    if command == A.MAV_CMD_NAV_RETURN_TO_LAUNCH:
        return (0.0, 0.0, 0.0)  # landed at home
    amsl = alt + (HOME.alt_m if frame == RELATIVE else 0.0)
    return ned_from_global(HOME, lat, lon, amsl)


@pytest.fixture
def procs(tmp_path):
    ps = Processes(tmp_path)
    yield ps
    ps.stop_all()


def _dist(m, target) -> float:
    return math.dist((m.x, m.y, m.z), target)


# the simulated vehicle's --autopilot -> the --vehicle-interface mavctl flies it with
INTERFACES = {"none": "rotors", "px4": "attitude", "ardupilot": "attitude"}


@pytest.mark.parametrize("autopilot", sorted(INTERFACES))
def test_mavproxy_uploads_and_flies_a_mission(procs, tmp_path, autopilot):
    """Also through the PX4 and ArduCopter personalities (`mavctl sim --autopilot px4 /
    ardupilot`), flown with the attitude interface: the GCS face is the same."""
    assert HAVE_MAVPROXY, "MAVProxy is not installed (CI: pip install --no-deps MAVProxy==1.8.75)"
    veh, gcs, obs_port = free_udp_port(), free_udp_port(), free_udp_port()
    sim = ["sim", "--lockstep", "--autopilot", autopilot, "--endpoint", f"udpin:127.0.0.1:{veh}"]
    procs.mavctl("sim", sim)
    procs.mavctl(
        "ctl",
        [
            "run",
            "--lockstep",
            "--vehicle-interface",
            INTERFACES[autopilot],
            "--vehicle",
            f"udpout:127.0.0.1:{veh}",
            "--gcs",
            f"udpin:127.0.0.1:{gcs}",
            "--stats-json",
            str(tmp_path / "ctl_stats.json"),
        ],
    )
    obs = Observer(obs_port)
    try:
        mp = MavProxy(
            procs,
            [
                "--master",
                f"udpout:127.0.0.1:{gcs}",
                "--out",
                f"udpout:127.0.0.1:{obs_port}",
                "--state-basedir",
                str(tmp_path / "mavproxy"),
                "--default-modules",
                "wp,param,arm,cmdlong,mode",
            ],
        )
        _fly(mp, obs, procs, tmp_path)
    finally:
        obs.close()
        procs.stop_all()
    # the controller's error counters (--stats-json, written at SIGTERM) stayed at 0
    counters = json.loads((tmp_path / "ctl_stats.json").read_text())["counters"]
    errors = {k: counters[k] for k in ERROR_COUNTERS if counters[k]}
    assert errors == {}, errors


def _fly(mp: MavProxy, obs: Observer, procs: Processes, tmp_path: Path) -> None:
    def ctx() -> str:
        return f"\n--- controller:\n{procs.output('ctl')}\n--- sim:\n{procs.output('sim')}"

    # the vehicle, as MAVProxy decodes it: a PX4 multicopter in AUTO.LOITER, then its
    # parameters (MAVProxy's param module fetches them all at connect)
    try:
        mp.wait_for(r"Detected vehicle 1:1", 30)
        mp.wait_for(r"Mode LOITER", 10)
        mp.wait_for(r"Received \d+ parameters", 30)
    except AssertionError as e:
        raise AssertionError(str(e) + ctx()) from None
    params = {m.param_id: m.param_value for _, m in obs.of_type("PARAM_VALUE") if from_vehicle(m)}
    assert "NAV_ACC_RAD" in params, sorted(params)
    acc_rad = params["NAV_ACC_RAD"]

    # upload
    items = mission_items()
    plan = tmp_path / "mission.txt"
    write_wpl(plan, items)
    i = mp.send(f"wp load {plan}")
    mp.wait_for(rf"Loaded {len(items)} waypoints from", 10, i)
    mp.wait_for(rf"Sent all {len(items)} waypoints", 20, i)
    mp.wait_for(r"Got MISSION_ACK: TYPE_MISSION: ACCEPTED", 20, i)
    # download: the controller's MISSION_COUNT and items, saved by MAVProxy
    i = mp.send("wp list")
    saved = Path(mp.wait_for(rf"Saved {len(items)} waypoints to (\S+)", 20, i).group(1))
    assert same_items(read_wpl(saved), read_wpl(plan)), saved.read_text()
    counts = [m.count for _, m in obs.of_type("MISSION_COUNT") if from_vehicle(m)]
    assert counts and set(counts) == {len(items)}, counts

    # arm (in AUTO.LOITER, on the ground), then AUTO.MISSION
    start = len(obs.msgs)  # the flight's telemetry from here on
    i = mp.send("arm throttle")
    mp.wait_for(r"Got COMMAND_ACK: COMPONENT_ARM_DISARM: ACCEPTED", 10, i)
    t_armed = time.monotonic()
    main, sub = Mode.AUTO_MISSION.value
    i = mp.send(f"long MAV_CMD_DO_SET_MODE {A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED} {main} {sub}")
    mp.wait_for(r"Got COMMAND_ACK: DO_SET_MODE: ACCEPTED", 10, i)
    mp.wait_for(r"Mode MISSION", 10, i)

    # the flight, until the vehicle has landed and disarmed itself
    in_mission = obs.wait(
        lambda m: (
            m.get_type() == "HEARTBEAT"
            and from_vehicle(m)
            and m.custom_mode == Mode.AUTO_MISSION.custom_mode
            and is_armed(m)
        ),
        20,
        start,
    )
    assert in_mission is not None, mp.text() + ctx()
    complete = obs.wait(
        lambda m: m.get_type() == "MISSION_CURRENT" and m.mission_state == A.MISSION_STATE_COMPLETE,
        FLIGHT_WALL_S - (time.monotonic() - t_armed),
        in_mission,
    )
    assert complete is not None, f"mission not complete in {FLIGHT_WALL_S} s\n{mp.text()}{ctx()}"
    states = {m.mission_state for i, m in obs.of_type("MISSION_CURRENT") if in_mission <= i}
    assert A.MISSION_STATE_ACTIVE in states, states
    disarmed = obs.wait(
        lambda m: m.get_type() == "HEARTBEAT" and from_vehicle(m) and not is_armed(m),
        max(10.0, FLIGHT_WALL_S - (time.monotonic() - t_armed)),
        in_mission,
    )
    assert disarmed is not None, "not disarmed after the mission" + ctx()
    flight_wall_s = time.monotonic() - t_armed
    mp.wait_for(r"Landed: disarmed", 10)
    mp.wait_for(r"DISARMED", 10)

    # every item reached, in order, each within its acceptance radius
    positions = obs.of_type("LOCAL_POSITION_NED")
    reached = [(i, m.seq) for i, m in obs.of_type("MISSION_ITEM_REACHED") if i >= start]
    assert [s for _, s in reached] == list(range(len(items))), reached
    report = []
    for idx, seq in reached:
        before = [m for i, m in positions if i < idx][-1:]
        after = [m for i, m in positions if i > idx][:1]
        assert before and after, f"no LOCAL_POSITION_NED around the reach of item {seq}"
        target = target_ned(items[seq])
        radius = items[seq][3] if items[seq][3] > 0 else acc_rad
        err = min(_dist(m, target) for m in before + after)
        report.append(f"item {seq}: {err:.3f} m (radius {radius} m)")
        assert err <= radius + POS_TOL_M, report
    # and the mission really was flown: 3 m up, 5 m out
    ups = [-m.z for _, m in positions]
    norths = [m.x for _, m in positions]
    assert max(ups) > ALT_M - 0.5 and max(norths) > 4.5, (max(ups), max(norths))
    last = positions[-1][1]
    assert math.hypot(last.x, last.y) < acc_rad and abs(last.z) < 0.1, last  # home, ground
    assert flight_wall_s < FLIGHT_WALL_S
    print(f"flight {flight_wall_s:.1f} s wall; " + "; ".join(report), file=sys.stderr)
