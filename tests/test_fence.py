"""Fence and rally plans: the geofence geometry (mavctl.autopilot.geofence), RTL_TYPE's
destination (mavctl.autopilot.navigator.rtl_destination), and closed-loop flights where a
fence breach triggers GF_ACTION and RTL lands at the nearest rally point.

The closed-loop cases fly the controller app with the simulated vehicle in lockstep
in-process (tests/app_bench.py); test_fence_and_rally_through_the_real_processes does the
plan exchange and a breach with `mavctl run` + `mavctl sim` over loopback.
"""

from __future__ import annotations

import math
import signal

import pytest
from app_bench import HOME, AppBench

from mavctl.autopilot.geofence import FenceArea, fence_areas, fence_breach, fence_clearance
from mavctl.autopilot.mission_types import MissionItem
from mavctl.autopilot.navigator import rtl_destination
from mavctl.autopilot.px4_modes import Mode
from mavctl.link.dialect import mavlink
from mavctl.link.frames import vec_ned_from_g
from mavctl.link.geodesy import global_from_ned
from mavctl.model.settings import RtlType

A = mavlink
FENCE, RALLY = A.MAV_MISSION_TYPE_FENCE, A.MAV_MISSION_TYPE_RALLY
POLY_INC = A.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLY_EXC = A.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION
CIRC_INC = A.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION
CIRC_EXC = A.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION


def latlon_e7(x_G: float, y_G: float) -> tuple[int, int]:
    """(lat, lon) [degE7] of the point (x_G, y_G) [m] of G (North-West-Up about HOME)."""
    lat, lon, _ = global_from_ned(HOME, *vec_ned_from_g((x_G, y_G, 0.0)))
    return round(lat * 1e7), round(lon * 1e7)


def fence_item(seq: int, cmd: int, p1: float, x_G: float, y_G: float) -> MissionItem:
    lat, lon = latlon_e7(x_G, y_G)
    return MissionItem(seq, A.MAV_FRAME_GLOBAL, cmd, 1, p1, 0.0, 0.0, 0.0, lat, lon, 0.0)


def polygon(seq0: int, cmd: int, corners: list[tuple[float, float]]) -> list[MissionItem]:
    n = float(len(corners))
    return [fence_item(seq0 + i, cmd, n, x, y) for i, (x, y) in enumerate(corners)]


def rally_item(seq: int, x_G: float, y_G: float, alt_m: float = 5.0) -> MissionItem:
    lat, lon = latlon_e7(x_G, y_G)
    return MissionItem(
        seq, A.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, A.MAV_CMD_NAV_RALLY_POINT, 1,
        0.0, 0.0, 0.0, 0.0, lat, lon, alt_m,
    )  # fmt: skip


SQUARE_5 = [(-5.0, -5.0), (5.0, -5.0), (5.0, 5.0), (-5.0, 5.0)]  # G [m], about home


# --------------------------------------------------------------------------- geometry


def test_areas_in_g_from_the_plan():
    items = polygon(0, POLY_INC, SQUARE_5) + [fence_item(4, CIRC_EXC, 2.5, 3.0, -1.0)]
    poly, circle = fence_areas(items, HOME)
    assert (poly.seq, poly.inclusion, poly.kind, circle.seq, circle.kind) == (
        0, True, "polygon", 4, "circle",
    )  # fmt: skip
    for (x, y), (u, v) in zip(poly.vertices_G, SQUARE_5, strict=True):
        assert (x, y) == pytest.approx((u, v), abs=0.02)  # degE7 is ~1 cm
    assert circle.centre_G == pytest.approx((3.0, -1.0), abs=0.02)
    assert not circle.inclusion and circle.radius_m == 2.5


@pytest.mark.parametrize(
    "r_G, why",
    [
        ((0.0, 0.0, 10.0), ""),  # inside the square, altitude not a fence area's business
        ((4.9, 4.9, 0.0), ""),
        ((5.2, 0.0, 0.0), "outside inclusion"),
        ((12.0, 0.0, 0.0), ""),  # inside the second inclusion area (circle at 12, 0)
        ((1.5, 1.5, 0.0), "in exclusion 5"),  # the exclusion square
        ((12.0, 3.5, 0.0), "in exclusion 9"),  # the exclusion circle inside the inclusion one
        ((30.0, 0.0, 0.0), "outside inclusion"),
    ],
)
def test_breach_is_px4s_rule_inside_one_inclusion_outside_every_exclusion(r_G, why):
    items = polygon(0, POLY_INC, SQUARE_5)
    items.append(fence_item(4, CIRC_INC, 4.0, 12.0, 0.0))
    items += polygon(5, POLY_EXC, [(1.0, 1.0), (3.0, 1.0), (3.0, 3.0), (1.0, 3.0)])
    items.append(fence_item(9, CIRC_EXC, 1.0, 12.0, 3.5))
    areas = fence_areas(items, HOME)
    assert fence_breach(areas, r_G) == why


def test_exclusions_only_and_no_areas():
    exc = (FenceArea(0, False, centre_G=(0.0, 0.0), radius_m=1.0),)
    assert fence_breach(exc, (5.0, 5.0, 1.0)) == ""
    assert fence_breach(exc, (0.5, 0.0, 1.0)) == "in exclusion 0"
    assert fence_breach((), (1e6, 0.0, 0.0)) == ""
    square = (FenceArea(0, True, vertices_G=tuple(SQUARE_5)),)
    for edge in ((5.0, 0.0, 0.0), (-5.0, -5.0, 0.0), (0.0, 5.0, 0.0)):  # edges are inside
        assert fence_breach(square, edge) == ""
    assert fence_breach(square, (5.001, 0.0, 0.0)) == "outside inclusion"


def test_rtl_destination_follows_rtl_type():
    home, rally = (0.0, 0.0, 0.0), [(10.0, 0.0, 5.0), (0.0, -20.0, 5.0)]
    assert rtl_destination((8.0, 1.0, 5.0), home, rally) == rally[0]
    assert rtl_destination((1.0, -1.0, 5.0), home, rally) == home
    assert rtl_destination((1.0, -1.0, 5.0), home, rally, RtlType.RALLY) == rally[0]
    assert rtl_destination((1.0, -15.0, 5.0), home, rally, RtlType.CLOSEST) == rally[1]
    assert rtl_destination((50.0, 0.0, 5.0), home, (), RtlType.RALLY) == home


# --------------------------------------------------------------------------- closed loop


class Bench(AppBench):
    def command(self, cmd: int, *params: float) -> int:
        p = list(params) + [0.0] * (7 - len(params))
        acks = [m for m in self.send(self.gcs.command_long_encode(1, 1, cmd, 0, *p))]
        acks = [m for m in acks if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1 and acks[0].command == cmd
        return acks[0].result

    def upload(self, items: list[MissionItem], kind: int) -> int:
        """The GCS side of a plan upload; returns the MISSION_ACK type."""
        out = self.send(self.gcs.mission_count_encode(1, 1, len(items), kind))
        for _ in range(len(items) + 1):
            reqs = [m for m in out if m.get_type() == "MISSION_REQUEST_INT"]
            if not reqs:
                break
            it = items[reqs[0].seq]
            out = self.send(
                self.gcs.mission_item_int_encode(
                    1,
                    1,
                    it.seq,
                    it.frame,
                    it.command,
                    0,
                    it.autocontinue,
                    it.param1,
                    it.param2,
                    it.param3,
                    it.param4,
                    it.x,
                    it.y,
                    it.z,
                    kind,
                )  # fmt: skip
            )
        (ack,) = [m for m in out if m.get_type() == "MISSION_ACK"]
        assert ack.mission_type == kind
        return ack.type

    def take_off(self, alt_m: float = 2.0) -> None:
        assert self.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
        nan = math.nan
        self.command(A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, HOME.alt_m + alt_m)
        self.run(3.5)

    def go_to(self, x_G: float, y_G: float, alt_m: float = 2.0) -> int:
        lat, lon, _ = global_from_ned(HOME, *vec_ned_from_g((x_G, y_G, 0.0)))
        return self.command(
            A.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, lat, lon, HOME.alt_m + alt_m
        )

    def run(self, seconds: float, heartbeat_s: float | None = 1.0) -> None:
        super().run(seconds, heartbeat_s)
        assert self.errors() == {}, self.errors()


@pytest.mark.parametrize(
    "action, mode, text",
    [
        (2, Mode.AUTO_LOITER, "Failsafe: geofence outside inclusion, AUTO.LOITER"),
        (3, Mode.AUTO_RTL, "Failsafe: geofence outside inclusion, AUTO.RTL"),
    ],
)
def test_inclusion_polygon_breach_takes_gf_action(action, mode, text):
    """A go-to 12 m north leaves the 10 m square about home: at its edge (x = 5 m) the
    breach switches to GF_ACTION with the STATUSTEXT; Hold stops the vehicle near the edge
    (cruise 2 m/s: within 1.5 m past it), Return brings it home."""
    b = Bench()
    assert b.params.set("GF_ACTION", action) is None
    assert b.upload(polygon(0, POLY_INC, SQUARE_5), FENCE) == A.MAV_MISSION_ACCEPTED
    b.take_off()
    assert b.ap.mode is Mode.AUTO_LOITER and not any("geofence" in t for t in b.texts())
    assert b.go_to(12.0, 0.0) == A.MAV_RESULT_ACCEPTED
    b.run(8.0)
    assert text in b.texts()
    assert sum("geofence" in t for t in b.texts()) == 1  # once per breach
    assert b.ap.mode is mode
    if mode is Mode.AUTO_LOITER:
        assert 5.0 < b.state.r_G[0] < 6.5 and abs(b.state.r_G[1]) < 0.3
        assert math.hypot(*b.state.v_G) < 0.2  # stopped
    else:
        b.run(20.0)  # return, land and disarm (jerk-limited segments: about 15 s)
        assert not b.ap.armed and math.hypot(*b.state.r_G[:2]) < 0.3


def test_autopilot_version_announces_fence_and_rally_plans():
    b = Bench()
    b.command(A.MAV_CMD_REQUEST_MESSAGE, A.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
    (version,) = b.of_type("AUTOPILOT_VERSION")
    bits = A.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | A.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
    assert version.capabilities & bits == bits


def test_rtl_lands_at_the_nearest_rally_point_not_home():
    """Rally points at (8, -6) and (-20, 0) m; RTL from (9, -4) lands at (8, -6)."""
    b = Bench()
    assert b.upload([rally_item(0, 8.0, -6.0), rally_item(1, -20.0, 0.0)], RALLY) == 0
    b.take_off()
    assert b.go_to(9.0, -4.0) == A.MAV_RESULT_ACCEPTED
    b.run(6.0)
    assert b.command(A.MAV_CMD_NAV_RETURN_TO_LAUNCH) == A.MAV_RESULT_ACCEPTED
    b.run(24.0)  # on jerk-limited segments, stopping at each leg
    assert not b.ap.armed and b.state.r_G[2] == 0.0
    assert math.hypot(b.state.r_G[0] - 8.0, b.state.r_G[1] + 6.0) < 0.3


def test_clearance_is_the_signed_distance_inside_the_fence():
    square = FenceArea(0, True, vertices_G=tuple(SQUARE_5))
    hole = FenceArea(4, False, centre_G=(0.0, 0.0), radius_m=1.0)
    assert fence_clearance((square,), (4.0, 0.0, 0.0)) == pytest.approx(1.0)
    assert fence_clearance((square,), (7.0, 6.0, 0.0)) == pytest.approx(-math.hypot(2, 1))
    assert fence_clearance((square, hole), (1.5, 0.0, 0.0)) == pytest.approx(0.5)
    assert fence_clearance((square, hole), (0.5, 0.0, 0.0)) == pytest.approx(-0.5)
    assert fence_clearance((), (1e6, 0.0, 0.0)) == math.inf


# --------------------------------------------------------------------------- real processes


def _upload_over(gcs, items: list[MissionItem], kind: int):
    """A pymavlink client's plan upload over the real link; returns (MISSION_ACK, texts)."""
    mav = gcs.conn.mav
    mav.mission_count_send(1, 1, len(items), kind)
    while True:
        m = gcs.recv(["MISSION_REQUEST_INT", "MISSION_ACK"], 10.0)
        assert m is not None and m.mission_type == kind, gcs.texts
        if m.get_type() == "MISSION_ACK":
            return m
        it = items[m.seq]
        mav.mission_item_int_send(
            1, 1, it.seq, it.frame, it.command, 0, it.autocontinue, it.param1, it.param2,
            it.param3, it.param4, it.x, it.y, it.z, kind,
        )  # fmt: skip


def _download_over(gcs, kind: int) -> list[MissionItem]:
    gcs.conn.mav.mission_request_list_send(1, 1, kind)
    count = gcs.recv(["MISSION_COUNT"], 10.0)
    assert count is not None and count.mission_type == kind
    got = []
    for seq in range(count.count):
        gcs.conn.mav.mission_request_int_send(1, 1, seq, kind)
        m = gcs.recv(["MISSION_ITEM_INT"], 10.0, cond=lambda m, s=seq: m.seq == s)
        assert m is not None and m.mission_type == kind
        got.append(MissionItem.from_msg(m))
    gcs.conn.mav.mission_ack_send(1, 1, A.MAV_MISSION_ACCEPTED, kind)
    return got


def _set_param(gcs, name: str, value: float) -> None:
    gcs.conn.mav.param_set_send(1, 1, name.encode(), value, A.MAV_PARAM_TYPE_REAL32)
    m = gcs.recv(["PARAM_VALUE"], 10.0, cond=lambda m: m.param_id == name)
    assert m is not None and m.param_value == value


def test_fence_and_rally_through_the_real_processes(procs, tmp_path):
    """`mavctl sim` + `mavctl run` in lockstep over loopback, a pymavlink GCS: the fence and
    rally plans go up and come back; a malformed fence is refused with the reason (the old
    one kept); AUTOPILOT_VERSION has the MISSION_FENCE/RALLY bits. Then a go-to 12 m north
    leaves the 10 m square: GF_ACTION (default: Return) with its STATUSTEXT; the vehicle
    stops near the fence and returns towards the rally point (4 m north, 3 m east), nearer
    than home."""
    from test_service import Gcs, assert_no_errors

    from mavctl.experiments.demo import free_udp_port

    veh_port, gcs_port, stats = free_udp_port(), free_udp_port(), tmp_path / "stats.json"
    procs.start("sim", ["sim", "--lockstep", "--endpoint", f"udpin:127.0.0.1:{veh_port}"])
    procs.start(
        "ctl",
        ["run", "--lockstep", "--vehicle", f"udpout:127.0.0.1:{veh_port}",
         "--gcs", f"udpin:127.0.0.1:{gcs_port}", "--stats-json", str(stats)],
    )  # fmt: skip
    gcs = Gcs(gcs_port)
    fence = polygon(0, POLY_INC, SQUARE_5)
    rally = [rally_item(0, 4.0, -3.0, 2.0)]  # G: 4 m north, 3 m east
    try:
        assert gcs.recv(["HEARTBEAT"], 20) is not None, procs.output("ctl")
        assert gcs.recv(["LOCAL_POSITION_NED"], 20) is not None, procs.output("sim")
        gcs.conn.mav.command_long_send(
            1, 1, A.MAV_CMD_REQUEST_MESSAGE, 0, A.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0
        )
        version = gcs.recv(["AUTOPILOT_VERSION"], 10.0)
        bits = A.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE | A.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
        assert version is not None and version.capabilities & bits == bits
        assert _upload_over(gcs, fence, FENCE).type == A.MAV_MISSION_ACCEPTED
        assert _upload_over(gcs, rally, RALLY).type == A.MAV_MISSION_ACCEPTED
        bad = polygon(0, POLY_INC, SQUARE_5[:2])  # a polygon of 2 vertices
        assert _upload_over(gcs, bad, FENCE).type == A.MAV_MISSION_INVALID_PARAM1
        assert gcs.recv(["STATUSTEXT"], 5.0, cond=lambda m: "Fence item 0" in m.text)
        assert any("polygon of 2 vertices" in t for t in gcs.texts), gcs.texts
        assert _download_over(gcs, FENCE) == fence
        assert _download_over(gcs, RALLY) == rally
        _set_param(gcs, "RTL_RETURN_ALT", 2.0)  # no climb: the return leg starts at once
        assert gcs.arm().result == A.MAV_RESULT_ACCEPTED
        nan = math.nan
        ack = gcs.command(A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, nan, nan, nan, HOME.alt_m + 2.0)
        assert ack.result == A.MAV_RESULT_ACCEPTED
        up = gcs.recv(["LOCAL_POSITION_NED"], 60.0, cond=lambda m: m.z < -1.9)
        assert up is not None, gcs.texts
        lat, lon, _ = global_from_ned(HOME, 12.0, 0.0, 0.0)
        ack = gcs.command(A.MAV_CMD_DO_REPOSITION, -1, 0, 0, nan, lat, lon, HOME.alt_m + 2.0)
        assert ack.result == A.MAV_RESULT_ACCEPTED
        text = "Failsafe: geofence outside inclusion, AUTO.RTL"
        assert gcs.recv(["STATUSTEXT"], 60.0, cond=lambda m: m.text == text), gcs.texts
        # the return begins at once: the vehicle stops near the fence, heads for the rally
        # point (the bench test flies the landing there: test_rtl_lands_at_the_nearest...)
        breach = gcs.recv(["LOCAL_POSITION_NED"], 10.0)
        assert breach is not None
        north_max, last = breach.x, breach
        while last.time_boot_ms < breach.time_boot_ms + 3000:
            m = gcs.recv(["LOCAL_POSITION_NED"], 10.0)
            assert m is not None, gcs.texts
            north_max, last = max(north_max, m.x), m
        assert 5.0 < north_max < 6.5  # stopped within 1.5 m past the fence
        assert 4.0 < last.x < 5.5 and last.y > 1.0  # on the way to (4, 3), not to home (0, 0)
    finally:
        gcs.conn.close()
        procs.kill("ctl", signal.SIGTERM)
        procs.kill("sim", signal.SIGTERM)
    assert_no_errors(stats)
