"""Plan files (mavctl.link.plan_files) and `mavctl mission upload|download|clear`
(mavctl.service.mission_tool): the files of params/missions read back as written, a bad
file refused with the file, the item and the reason before anything is sent, and a plan
uploaded with the command line flown by the real processes in lockstep."""

from __future__ import annotations

import json
import math
import socket
import subprocess

import pytest
from test_service import ENV, PY, ROOT, Gcs, assert_no_errors

from mavctl.experiments.demo import free_udp_port
from mavctl.link.dialect import mavlink as A
from mavctl.link.geodesy import Home, global_from_ned, ned_from_global
from mavctl.link.plan_files import (
    Plan,
    PlanFileError,
    PlanItem,
    format_plan,
    format_wpl,
    make_item,
    parse_plan,
    parse_plan_file,
    parse_wpl,
)

MISSIONS = ROOT / "params" / "missions"
PLANS = sorted(MISSIONS.glob("*.plan"))


def _same(a, b) -> bool:
    """Items equal (NaN == NaN, floats to 1e-6: WPL prints 8 significant digits)."""
    if len(a) != len(b):
        return False
    for x, y in zip(a, b, strict=True):
        for u, v in zip(x, y, strict=True):
            if isinstance(u, float) and math.isnan(u):
                if not (isinstance(v, float) and math.isnan(v)):
                    return False
            elif not math.isclose(u, v, rel_tol=1e-6, abs_tol=1e-6):
                return False
    return True


def test_the_shipped_plans_are_there_and_read_back_as_written():
    assert {p.stem for p in PLANS} >= {"demo_square", "hil_path", "fenced_square"}
    for path in PLANS:
        plan = parse_plan(path.read_text(), str(path))
        assert plan.mission and plan.home is not None
        again = parse_plan(format_plan(plan), "again")
        for kind in ("mission", "fence", "rally"):
            assert _same(getattr(plan, kind), getattr(again, kind)), (path, kind)
        wpl = parse_wpl(format_wpl(plan.mission, plan.home), "wpl")
        assert _same(wpl.mission, plan.mission) and wpl.home == pytest.approx(plan.home)
    fenced = parse_plan((MISSIONS / "fenced_square.plan").read_text())
    assert [it.command for it in fenced.fence].count(
        A.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
    ) == 4
    assert len(fenced.rally) == 1


def test_the_hil_path_is_the_papers_waypoints():
    """params/missions/hil_path.plan: w1 10 m up, w2 10 m north, w3 10 m west (Sec. IV-B;
    mavctl.experiments.hil.HIL_WAYPOINTS_G, G = North-West-Up) at 0.5 m/s."""
    from mavctl.experiments.hil import HIL_SPEED_M_S, HIL_WAYPOINTS_G

    plan = parse_plan((MISSIONS / "hil_path.plan").read_text())
    home = Home(*plan.home)
    points = [
        ned_from_global(home, it.x * 1e-7, it.y * 1e-7, home.alt_m + it.z)
        for it in plan.mission
        if it.command in (A.MAV_CMD_NAV_TAKEOFF, A.MAV_CMD_NAV_WAYPOINT)
    ]
    as_g = [c for n, e, d in points for c in (n, -e, -d)]
    assert as_g == pytest.approx([c for w in HIL_WAYPOINTS_G[1:] for c in w], abs=0.01)
    speeds = [it.param2 for it in plan.mission if it.command == A.MAV_CMD_DO_CHANGE_SPEED]
    assert speeds == [HIL_SPEED_M_S]


def test_a_qgc_written_plan_reads_with_nan_params_fence_and_rally():
    """The shape QGroundControl 4.x writes (extra keys ignored, null = NaN)."""
    doc = {
        "fileType": "Plan",
        "groundStation": "QGroundControl",
        "version": 1,
        "mission": {
            "version": 2,
            "firmwareType": 12,
            "vehicleType": 2,
            "cruiseSpeed": 15,
            "hoverSpeed": 5,
            "plannedHomePosition": [47.3977, 8.5456, 488.0],
            "items": [
                {
                    "AMSLAltAboveTerrain": None,
                    "Altitude": 10,
                    "AltitudeMode": 1,
                    "autoContinue": True,
                    "command": 22,
                    "doJumpId": 1,
                    "frame": 3,
                    "params": [0, 0, 0, None, 47.3977, 8.5456, 10],
                    "type": "SimpleItem",
                }
            ],
        },
        "geoFence": {
            "version": 2,
            "circles": [
                {"circle": {"center": [47.398, 8.546], "radius": 30.5}, "inclusion": False}
            ],
            "polygons": [
                {"inclusion": True, "polygon": [[47.39, 8.54], [47.40, 8.54], [47.40, 8.55]]}
            ],
        },
        "rallyPoints": {"version": 2, "points": [[47.3979, 8.5459, 20]]},
    }
    plan = parse_plan(json.dumps(doc))
    (takeoff,) = plan.mission
    assert (takeoff.command, takeoff.frame, takeoff.x, takeoff.z) == (22, 3, 473977000, 10)
    assert math.isnan(takeoff.param4)
    assert [it.command for it in plan.fence] == [5001, 5001, 5001, 5004]
    assert [it.param1 for it in plan.fence] == [3, 3, 3, 30.5]
    assert plan.rally[0][:2] == (A.MAV_FRAME_GLOBAL_RELATIVE_ALT, A.MAV_CMD_NAV_RALLY_POINT)


def _plan_with(**change) -> str:
    doc = json.loads((MISSIONS / "fenced_square.plan").read_text())
    for dotted, value in change.items():
        *keys, last = dotted.split("__")
        node = doc
        for k in keys:
            node = node[int(k)] if k.isdigit() else node[k]
        if last.isdigit():
            node[int(last)] = value
        else:
            node[last] = value
    return json.dumps(doc)


BAD_PLANS = {
    "not json": ("{ nope", "line 1", "not JSON"),
    "not a plan": (json.dumps({"fileType": "Mission"}), "fileType", "not a QGroundControl"),
    "complex item": (
        _plan_with(mission__items__2={"type": "ComplexItem", "complexItemType": "survey"}),
        "mission item 2",
        "'survey' is not supported",
    ),
    "latitude": (
        _plan_with(mission__items__2__params__4=95.0),
        "mission item 2",
        "latitude/longitude out of range",
    ),
    "null position": (
        _plan_with(mission__items__3__params__6=None),
        "mission item 3",
        "param7 is not a number",
    ),
    "unknown command": (
        _plan_with(mission__items__0__command=64999),
        "mission item 0",
        "unknown MAV_CMD 64999",
    ),
    "two vertices": (
        _plan_with(geoFence__polygons__0__polygon=[[-23.2, -45.8], [-23.3, -45.8]]),
        "geoFence polygon 0",
        "at least 3 vertices",
    ),
    "radius": (
        _plan_with(geoFence__circles__0__circle__radius=0),
        "fence item 4",
        "radius 0.0 m is not > 0",
    ),
    "rally": (_plan_with(rallyPoints__points__0=[1.0, 2.0]), "rally point 0", "not [lat, lon"),
    "wpl fields": ("QGC WPL 110\n0\t1\t0\t16\t0\t0\t0\t0\t0\t0\t0\n", "line 2", "12 fields"),
    "wpl header": ("QGC WPL 100\n", "line 1", "not a 'QGC WPL 110' file"),
}


@pytest.mark.parametrize("case", sorted(BAD_PLANS))
def test_a_bad_plan_is_refused_naming_the_item_and_the_reason(case):
    text, where, reason = BAD_PLANS[case]
    with pytest.raises(PlanFileError) as err:
        parse_plan_file(text, "bad.plan")
    assert err.value.where == where and reason in err.value.reason, str(err.value)
    assert str(err.value).startswith(f"bad.plan: {where}: ")


def _mission(*args: str, timeout_s: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run(
        PY + ["mission", *args], env=ENV, cwd=ROOT, capture_output=True, text=True,
        timeout=timeout_s,
    )  # fmt: skip


def test_a_bad_file_is_refused_by_the_command_line_and_nothing_is_sent(tmp_path):
    text, where, reason = BAD_PLANS["radius"]
    bad = tmp_path / "bad.plan"
    bad.write_text(text)
    port = free_udp_port()
    listener = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    listener.bind(("127.0.0.1", port))
    listener.settimeout(0.5)
    try:
        done = _mission("upload", str(bad), "--gcs", f"udpout:127.0.0.1:{port}")
        assert done.returncode == 2, done.stderr
        assert f"{bad}: {where}: {reason}" in done.stderr and "nothing sent" in done.stderr
        with pytest.raises(TimeoutError):
            listener.recvfrom(4096)  # not one datagram (not even a HEARTBEAT)
    finally:
        listener.close()
    missing = _mission("upload", "no_such_plan", "--gcs", f"udpout:127.0.0.1:{port}")
    assert missing.returncode == 2 and "demo_square" in missing.stderr  # lists the shipped ones


def _hop(home: Home) -> Plan:
    """A short plan to fly: take off to 1.5 m, 2 m north at 1.5 m/s, land there."""
    rel, nan = A.MAV_FRAME_GLOBAL_RELATIVE_ALT, math.nan

    def at(command: int, north: float, alt: float) -> PlanItem:
        lat, lon, _ = global_from_ned(home, north, 0.0, 0.0)
        return make_item(rel, command, 1, [0, 0, 0, nan, lat, lon, alt], "hop", "item")

    speed = make_item(
        A.MAV_FRAME_MISSION, A.MAV_CMD_DO_CHANGE_SPEED, 1, [1, 1.5, -1, 0, 0, 0, 0], "hop", ""
    )
    items = (
        at(A.MAV_CMD_NAV_TAKEOFF, 0.0, 1.5),
        speed,
        at(A.MAV_CMD_NAV_WAYPOINT, 2.0, 1.5),
        at(A.MAV_CMD_NAV_LAND, 2.0, 0.0),
    )
    return Plan(items, home=tuple(home))


def test_a_plan_uploaded_with_the_command_line_is_flown(procs, tmp_path):
    """params/missions/demo_square uploaded by `mavctl mission upload` and read back by
    `download` (.plan and WPL) as it was written, fenced_square too (fence and rally);
    then a short .plan uploaded the same way (its empty fence clears the vehicle's) is
    flown (AUTO.MISSION, lockstep): its waypoint reached, landed and disarmed there;
    `clear` empties the vehicle."""
    veh, gcs_port = free_udp_port(), free_udp_port()
    procs.start("sim", ["sim", "--lockstep", "--endpoint", f"udpin:127.0.0.1:{veh}"])
    stats = tmp_path / "stats.json"
    procs.start(
        "ctl",
        ["run", "--lockstep", "--vehicle", f"udpout:127.0.0.1:{veh}"]
        + ["--gcs", f"udpin:127.0.0.1:{gcs_port}", "--stats-json", str(stats)],
    )
    url = ["--gcs", f"udpout:127.0.0.1:{gcs_port}"]
    up = _mission("upload", "demo_square", *url)
    assert up.returncode == 0, up.stderr + procs.output("ctl")
    assert "uploaded 7 mission items" in up.stderr and "uploaded 0 fence items" in up.stderr
    back, wpl = tmp_path / "back.plan", tmp_path / "back.waypoints"
    for dest in (back, wpl):
        down = _mission("download", str(dest), *url)
        assert down.returncode == 0, down.stderr
    sent = parse_plan((MISSIONS / "demo_square.plan").read_text())
    got = parse_plan(back.read_text())
    assert _same(got.mission, sent.mission)
    assert got.home == pytest.approx(sent.home, abs=1e-6)  # the controller's --home
    assert _same(parse_wpl(wpl.read_text()).mission, sent.mission)

    fenced = parse_plan((MISSIONS / "fenced_square.plan").read_text())
    up = _mission("upload", "fenced_square", *url)
    assert up.returncode == 0 and "uploaded 5 fence items" in up.stderr, up.stderr
    assert _mission("download", str(back), *url).returncode == 0
    got = parse_plan(back.read_text())
    for kind in ("mission", "fence", "rally"):
        assert _same(getattr(got, kind), getattr(fenced, kind)), kind

    home = Home(*sent.home)
    hop = tmp_path / "hop.plan"
    hop.write_text(format_plan(_hop(home)))
    up = _mission("upload", str(hop), *url)
    assert up.returncode == 0 and "uploaded 4 mission items" in up.stderr, up.stderr
    assert "uploaded 0 fence items" in up.stderr  # the hop's empty fence cleared the box
    north = (2.0, 0.0, -1.5)  # NED [m]
    gcs = Gcs(gcs_port)
    try:
        assert gcs.recv(["LOCAL_POSITION_NED"], 30) is not None, procs.output("ctl")
        assert gcs.arm().result == A.MAV_RESULT_ACCEPTED, gcs.texts
        start = gcs.command(A.MAV_CMD_MISSION_START, 0, 0)
        assert start is not None and start.result == A.MAV_RESULT_ACCEPTED, gcs.texts
        near = gcs.recv(
            ["LOCAL_POSITION_NED"], 120, cond=lambda m: math.dist((m.x, m.y, m.z), north) < 0.3
        )
        assert near is not None, gcs.texts
        landed = gcs.recv(
            ["HEARTBEAT"], 120,
            cond=lambda h: h.get_srcSystem() == 1
            and not h.base_mode & A.MAV_MODE_FLAG_SAFETY_ARMED,
        )  # fmt: skip
        assert landed is not None, gcs.texts
        pos = gcs.recv(["LOCAL_POSITION_NED"], 5)
        assert math.hypot(pos.x - 2.0, pos.y) < 0.3 and abs(pos.z) < 0.1, pos
    finally:
        gcs.conn.close()
    cleared = _mission("clear", "--type", "mission", *url)
    assert cleared.returncode == 0, cleared.stderr
    down = _mission("download", str(back), *url)
    assert down.returncode == 0 and parse_plan(back.read_text()).mission == ()
    procs.stop_all()
    assert_no_errors(stats)
