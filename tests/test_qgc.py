"""QGroundControl as its users use it: the connect sequence and the Fly view, in lockstep.

The ground station here sends what QGroundControl sends to a PX4 vehicle, in QGC's order
(src/Vehicle/InitialConnectStateMachine.cc and src/FirmwarePlugin/PX4/PX4FirmwarePlugin.cc
of mavlink/qgroundcontrol):

connect   HEARTBEAT; REQUEST_MESSAGE AUTOPILOT_VERSION (capabilities), REQUEST_MESSAGE
          PROTOCOL_VERSION (no answer: QGC falls back to MAVLink 1), REQUEST_MESSAGE
          COMPONENT_METADATA (unsupported is fine), PARAM_REQUEST_LIST (the parameters QGC's
          PX4 setup pages read, with PX4's types), plan download (MISSION_REQUEST_LIST of
          the mission, the geofence and the rally points, the last two since
          AUTOPILOT_VERSION has MISSION_FENCE / MISSION_RALLY).
Plan view upload: the mission, then MISSION_TYPE_FENCE (an inclusion polygon, an exclusion
          circle) and MISSION_TYPE_RALLY (a point 50 m north), each MISSION_ACK ACCEPTED,
          and downloaded back the same.
Fly view  takeoff: NAV_TAKEOFF while disarmed (altitude AMSL), then arm once it is accepted;
          go to: DO_REPOSITION (-1, CHANGE_MODE, 0, NaN, lat, lon, the current AMSL alt);
          pause: DO_REPOSITION with lat, lon, alt all NaN (a go-to in progress stops);
          change altitude: DO_REPOSITION with NaN lat, lon and the new AMSL altitude;
          orbit: COMMAND_INT DO_ORBIT (radius, NaN speed, NaN yaw, centre lat, lon, alt);
          RTL and Land: DO_SET_MODE with PX4's custom modes.

Each step is judged as on PX4: the COMMAND_ACK result and the physical effect (LOCAL_POSITION
NED, HEARTBEAT mode, EXTENDED_SYS_STATE landed_state), on vehicle time.
"""

from __future__ import annotations

import math
import struct
import time
from pathlib import Path

import pytest
from test_service import Gcs, assert_no_errors

from mavctl.autopilot.commander import Autopilot
from mavctl.autopilot.navigator import Navigator, NavMode, NavParams, OrbitYaw
from mavctl.autopilot.param_protocol import ParameterServer
from mavctl.autopilot.px4_facts import px4_facts
from mavctl.autopilot.px4_modes import Mode, base_mode
from mavctl.core.state import VehicleState
from mavctl.experiments.demo import free_udp_port
from mavctl.link.dialect import PROTOCOL_VERSION_ID, mavlink
from mavctl.link.geodesy import Home, global_from_ned
from mavctl.model.loader import load_airframe, load_gains

A = mavlink
ROOT = Path(__file__).resolve().parent.parent
HOME = Home(-23.2123, -45.8739, 610.0)  # the controller's default home = local origin
INT32, REAL32 = A.MAV_PARAM_TYPE_INT32, A.MAV_PARAM_TYPE_REAL32
COMPONENT_METADATA_ID = 397
STEP_WALL_S = 90.0  # bound on the wall time of one Fly-view step (lockstep runs ~1x)

# the parameters QGC's PX4 plugin reads at connect and on its setup pages (issue 15),
# with PX4's types (BAT_*: the battery slice's, QGC's Power page)
QGC_PARAMS = {
    "BAT_V_CHARGED": REAL32,
    "BAT_V_EMPTY": REAL32,
    "BAT_N_CELLS": INT32,
    "SYS_AUTOSTART": INT32,
    "CAL_GYRO0_ID": INT32,
    "CAL_ACC0_ID": INT32,
    "CAL_MAG0_ID": INT32,
    "COM_RC_IN_MODE": INT32,
    "RC_MAP_ROLL": INT32,
    "RC_MAP_PITCH": INT32,
    "RC_MAP_YAW": INT32,
    "RC_MAP_THROTTLE": INT32,
    "MPC_XY_VEL_MAX": REAL32,
    "COM_DL_LOSS_T": INT32,
    "MIS_TAKEOFF_ALT": REAL32,
}


class Qgc(Gcs):
    """The ground station, keeping the latest of every message it reads."""

    def __init__(self, port: int) -> None:
        super().__init__(port)
        self.last: dict[str, object] = {}
        self.landed_states: list[int] = []

    def until(self, pred, timeout_s: float = STEP_WALL_S, what: str = ""):
        """Read messages until pred(self) holds (the messages it needs seen); bounded."""
        end = time.monotonic() + timeout_s
        next_hb = 0.0
        while time.monotonic() < end:
            if time.monotonic() >= next_hb:  # QGC's 1 Hz HEARTBEAT
                next_hb = time.monotonic() + 0.5
                self.conn.mav.heartbeat_send(A.MAV_TYPE_GCS, A.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            m = self.conn.recv_match(blocking=True, timeout=0.1)
            if m is None:
                continue
            kind = m.get_type()
            self.last[kind] = m
            if kind == "STATUSTEXT":
                self.texts.append(m.text)
            elif kind == "EXTENDED_SYS_STATE":
                self.landed_states.append(m.landed_state)
            try:
                if pred(self):
                    return
            except KeyError:  # a message it needs has not come yet
                continue
        raise AssertionError(f"timed out: {what}; texts {self.texts}")

    # what the vehicle reports
    @property
    def ned(self) -> tuple[float, float, float]:
        p = self.last["LOCAL_POSITION_NED"]
        return (p.x, p.y, p.z)

    @property
    def t_s(self) -> float:
        return self.last["LOCAL_POSITION_NED"].time_boot_ms * 1e-3

    @property
    def mode(self) -> Mode | None:
        return Mode.from_custom_mode(self.last["HEARTBEAT"].custom_mode)

    @property
    def armed(self) -> bool:
        return bool(self.last["HEARTBEAT"].base_mode & A.MAV_MODE_FLAG_SAFETY_ARMED)

    def wait_vehicle_s(self, seconds: float) -> list[tuple[float, float, float]]:
        """The positions reported over the next `seconds` of vehicle time."""
        t_end, seen = self.t_s + seconds, []

        def done(q: Qgc) -> bool:
            seen.append(q.ned)
            return q.t_s >= t_end

        self.until(done, what=f"{seconds} s of vehicle time")
        return seen

    # what QGC sends
    def command_long(self, cmd: int, *params: float):
        ack = self.command(cmd, *params)
        assert ack is not None, f"no COMMAND_ACK for {cmd}; {self.texts}"
        return ack.result

    def command_int(self, cmd: int, frame: int, p: tuple, lat: float, lon: float, alt: float):
        self.conn.mav.command_int_send(
            1, 1, frame, cmd, 0, 0, *p, int(round(lat * 1e7)), int(round(lon * 1e7)), alt
        )
        ack = self.recv(["COMMAND_ACK"], 10.0, cond=lambda m: m.command == cmd)
        assert ack is not None, f"no COMMAND_ACK for {cmd}; {self.texts}"
        return ack.result

    def request_message(self, msg_id: int, kind: str):
        """REQUEST_MESSAGE as QGC's Vehicle::requestMessage: the ACK, then the message."""
        self.conn.mav.command_long_send(1, 1, A.MAV_CMD_REQUEST_MESSAGE, 0, msg_id, *[0] * 6)
        ack = self.recv(
            ["COMMAND_ACK"], 10.0, cond=lambda m: m.command == A.MAV_CMD_REQUEST_MESSAGE
        )
        assert ack is not None
        msg = self.recv([kind], 3.0) if ack.result == A.MAV_RESULT_ACCEPTED else None
        return ack.result, msg

    def amsl(self, ned: tuple[float, float, float]) -> tuple[float, float, float]:
        return global_from_ned(HOME, *ned)


def _param_value(m) -> float | int:
    """A PARAM_VALUE as QGC reads it from a PX4 vehicle (INT32 bytewise)."""
    if m.param_type == INT32:
        return struct.unpack("<i", struct.pack("<f", m.param_value))[0]
    return m.param_value


def _connect(q: Qgc) -> dict[str, tuple[int, float | int]]:
    """QGC's InitialConnectStateMachine; returns the parameters (type, value) by name."""
    hb = q.recv(["HEARTBEAT"], 30.0)
    assert hb is not None and hb.autopilot == A.MAV_AUTOPILOT_PX4
    assert hb.type == A.MAV_TYPE_QUADROTOR

    result, version = q.request_message(A.MAVLINK_MSG_ID_AUTOPILOT_VERSION, "AUTOPILOT_VERSION")
    assert result == A.MAV_RESULT_ACCEPTED and version is not None
    for bit in ("MAVLINK2", "MISSION_INT", "COMMAND_INT", "PARAM_ENCODE_BYTEWISE"):
        assert version.capabilities & getattr(A, f"MAV_PROTOCOL_CAPABILITY_{bit}"), bit

    # QGC stays on MAVLink 2 only if PROTOCOL_VERSION arrives (over MAVLink 2)
    result, proto = q.request_message(PROTOCOL_VERSION_ID, "PROTOCOL_VERSION")
    assert result == A.MAV_RESULT_ACCEPTED and proto is not None
    assert (proto.version, proto.min_version, proto.max_version) == (200, 100, 200)
    assert proto.get_msgbuf()[0] == 0xFD  # MAVLink 2 framing

    result, _ = q.request_message(COMPONENT_METADATA_ID, "COMPONENT_METADATA")
    assert result == A.MAV_RESULT_UNSUPPORTED  # QGC then uses its built-in PX4 metadata

    q.conn.mav.param_request_list_send(1, 1)
    params: dict[str, tuple[int, float | int]] = {}

    def all_params(g: Qgc) -> bool:
        m = g.last.get("PARAM_VALUE")
        if m is not None:
            params[m.param_id] = (m.param_type, _param_value(m))
            return len(params) == m.param_count
        return False

    q.until(all_params, 30.0, "PARAM_REQUEST_LIST")

    # plan download at connect (QGC: mission, then geofence and rally, the vehicle having
    # MISSION_FENCE / MISSION_RALLY): nothing stored yet
    for kind in PLAN_TYPES:
        assert _download(q, kind) == [], kind
        if kind != A.MAV_MISSION_TYPE_MISSION:
            bit = PLAN_CAPABILITY[kind]
            assert version.capabilities & bit, f"no capability for plan type {kind}"
    # Plan view: upload mission + geofence + rally (QGC's sendToVehicle), read back alike
    plan = _plan()
    for kind, items in plan.items():
        _upload(q, kind, items)
    for kind, items in plan.items():
        got = _download(q, kind)
        assert [(i.command, i.x, i.y) for i in got] == [(i[1], i[6], i[7]) for i in items]
    return params


# the plan QGC uploads: a mission (takeoff, one waypoint) the Fly view does not start, a
# geofence the flight stays inside (a 120 m inclusion square, an exclusion circle 40 m east)
# and a rally point 50 m north (RTL from near home still returns home: RTL_TYPE 0 picks the
# nearest)
PLAN_TYPES = (A.MAV_MISSION_TYPE_MISSION, A.MAV_MISSION_TYPE_FENCE, A.MAV_MISSION_TYPE_RALLY)
PLAN_CAPABILITY = {
    A.MAV_MISSION_TYPE_FENCE: A.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE,
    A.MAV_MISSION_TYPE_RALLY: A.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY,
}


def _item(frame: int, command: int, p1: float, north: float, east: float, alt: float):
    """(frame, command, p1..p4, x, y, z) as MISSION_ITEM_INT fields about HOME."""
    lat, lon, _ = global_from_ned(HOME, north, east, 0.0)
    return (frame, command, p1, 0.0, 0.0, math.nan, round(lat * 1e7), round(lon * 1e7), alt)


def _plan() -> dict[int, list[tuple]]:
    rel, glob = A.MAV_FRAME_GLOBAL_RELATIVE_ALT, A.MAV_FRAME_GLOBAL
    square = [(-60, -60), (60, -60), (60, 60), (-60, 60)]
    incl, excl = A.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION, A.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION
    return {
        A.MAV_MISSION_TYPE_MISSION: [
            _item(rel, A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 3.0),
            _item(rel, A.MAV_CMD_NAV_WAYPOINT, 0, 5, 0, 3.0),
        ],
        A.MAV_MISSION_TYPE_FENCE: [_item(glob, incl, 4, n, e, 0) for n, e in square]
        + [_item(glob, excl, 5.0, 0, 40, 0)],
        A.MAV_MISSION_TYPE_RALLY: [_item(rel, A.MAV_CMD_NAV_RALLY_POINT, 0, 50, 0, 10.0)],
    }


def _answer(q: Qgc, kind: int, names: list[str], cond=None):
    """The vehicle's next message of `names` for plan type `kind`, bounded."""
    m = q.recv(names, 10.0, cond=lambda m: m.mission_type == kind and (cond is None or cond(m)))
    assert m is not None, f"no {names} for plan type {kind}; {q.texts}"
    return m


def _upload(q: Qgc, kind: int, items: list[tuple]) -> None:
    """QGC's PlanManager upload: MISSION_COUNT, each MISSION_REQUEST_INT answered with its
    MISSION_ITEM_INT, then the vehicle's MISSION_ACK ACCEPTED."""
    q.conn.mav.mission_count_send(1, 1, len(items), kind)
    while True:
        m = _answer(q, kind, ["MISSION_REQUEST_INT", "MISSION_ACK"])
        if m.get_type() == "MISSION_ACK":
            assert m.type == A.MAV_MISSION_ACCEPTED, (kind, m.type, q.texts)
            return
        frame, command, p1, p2, p3, p4, x, y, z = items[m.seq]
        q.conn.mav.mission_item_int_send(
            1, 1, m.seq, frame, command, 0, 1, p1, p2, p3, p4, x, y, z, kind
        )


def _download(q: Qgc, kind: int) -> list:
    """QGC's PlanManager download: REQUEST_LIST, COUNT, each REQUEST_INT, then our ACK."""
    q.conn.mav.mission_request_list_send(1, 1, kind)
    n = _answer(q, kind, ["MISSION_COUNT"]).count
    items = []
    for seq in range(n):
        q.conn.mav.mission_request_int_send(1, 1, seq, kind)
        items.append(_answer(q, kind, ["MISSION_ITEM_INT"], cond=lambda m, s=seq: m.seq == s))
    q.conn.mav.mission_ack_send(1, 1, A.MAV_MISSION_ACCEPTED, kind)
    return items


def _setup_complete(params: dict[str, tuple[int, float | int]]) -> None:
    """QGC's PX4 setup checks: nothing sends the user to Vehicle Setup."""
    missing = [n for n in QGC_PARAMS if n not in params]
    assert missing == [], f"Parameters are missing from firmware: {missing}"
    for name, kind in QGC_PARAMS.items():
        assert params[name][0] == kind, (name, params[name])
    value = {n: v for n, (_, v) in params.items()}
    assert value["SYS_AUTOSTART"] == 4001  # PX4's generic quadcopter X: the quad_x airframe
    # PX4SensorsComponent: every CAL_*0_ID set (the simulated sensors' PX4 ids)
    assert all(value[f"CAL_{s}0_ID"] != 0 for s in ("GYRO", "ACC", "MAG"))
    # PX4RadioComponent: COM_RC_IN_MODE 1 (no RC) needs no radio setup, else RC_MAP_* != 0
    rc_maps = [value[f"RC_MAP_{a}"] for a in ("ROLL", "PITCH", "YAW", "THROTTLE")]
    assert value["COM_RC_IN_MODE"] == 1 or all(rc_maps)
    assert value["MPC_XY_VEL_MAX"] > 0  # QGC shows "Change speed"


def _dist(a, b) -> float:
    return math.dist(a, b)


def _horizontal(a, b) -> float:
    return math.hypot(a[0] - b[0], a[1] - b[1])


def test_qgc_connects_and_flies_the_fly_view(procs, tmp_path):
    veh, gcs_port = free_udp_port(), free_udp_port()
    stats = tmp_path / "stats.json"
    procs.start("sim", ["sim", "--lockstep", "--endpoint", f"udpin:127.0.0.1:{veh}"])
    procs.start(
        "ctl",
        ["run", "--lockstep", "--vehicle", f"udpout:127.0.0.1:{veh}"]
        + ["--gcs", f"udpin:127.0.0.1:{gcs_port}", "--stats-json", str(stats)],
    )
    q = Qgc(gcs_port)
    try:
        _setup_complete(_connect(q))
        q.until(lambda g: not g.armed, 20.0, "vehicle state")
        # a QGC user shortens the landings (PX4's parameter, REAL32)
        q.conn.mav.param_set_send(1, 1, b"MPC_LAND_SPEED", 1.0, REAL32)
        ok = q.recv(["PARAM_VALUE"], 5.0, cond=lambda m: m.param_id == "MPC_LAND_SPEED")
        assert ok is not None and ok.param_value == 1.0
        _fly_view(q)
    finally:
        q.conn.close()
        procs.stop_all()
    assert_no_errors(stats)


def _fly_view(q: Qgc) -> None:
    # ---- takeoff: NAV_TAKEOFF disarmed (accepted, AUTO.TAKEOFF), then arm; climbs to 3 m
    alt_amsl = HOME.alt_m + 3.0
    nan = math.nan
    assert q.command_long(A.MAV_CMD_NAV_TAKEOFF, -1, 0, 0, nan, nan, nan, alt_amsl) == 0
    q.until(lambda g: g.mode is Mode.AUTO_TAKEOFF and not g.armed, 10.0, "AUTO.TAKEOFF")
    assert q.arm().result == A.MAV_RESULT_ACCEPTED
    q.until(lambda g: g.mode is Mode.AUTO_LOITER and -g.ned[2] > 2.7, what="takeoff done")
    assert A.MAV_LANDED_STATE_TAKEOFF in q.landed_states
    q.wait_vehicle_s(1.0)
    assert abs(-q.ned[2] - 3.0) < 0.15 and _horizontal(q.ned, (0, 0)) < 0.3, q.ned

    # ---- go to 8 m north (current altitude), pause after 2 s of it
    lat, lon, _ = q.amsl((8.0, 0.0, 0.0))
    here_amsl = q.amsl(q.ned)[2]
    assert q.command_long(A.MAV_CMD_DO_REPOSITION, -1, 1, 0, nan, lat, lon, here_amsl) == 0
    q.wait_vehicle_s(2.0)
    moving_at = q.ned
    assert 1.5 < moving_at[0] < 6.0, moving_at  # under way at the cruise speed
    assert q.command_long(A.MAV_CMD_DO_REPOSITION, -1, 1, 0, nan, nan, nan, nan) == 0
    q.wait_vehicle_s(2.5)  # it brakes (overshoots) and comes back to where it paused
    held = q.wait_vehicle_s(1.5)
    spread = max(_dist(p, held[0]) for p in held)
    assert spread < 0.2, f"pause does not hold: {spread:.2f} m"
    assert _horizontal(held[-1], moving_at) < 1.0 and held[-1][0] < 6.5, held[-1]
    assert abs(held[-1][2] - moving_at[2]) < 0.2

    # ---- change altitude: NaN lat, lon; +1.5 m
    paused = held[-1]
    new_amsl = q.amsl(paused)[2] + 1.5
    assert q.command_long(A.MAV_CMD_DO_REPOSITION, -1, 1, 0, nan, nan, nan, new_amsl) == 0
    q.wait_vehicle_s(3.0)
    assert abs(-q.ned[2] - (-paused[2] + 1.5)) < 0.15, q.ned
    assert _horizontal(q.ned, paused) < 0.3, (q.ned, paused)

    # ---- orbit: centre 2.5 m east, radius 2.5 m (on the circle now), clockwise
    R = 2.5
    centre = (q.ned[0], q.ned[1] + R, q.ned[2])
    c_lat, c_lon, c_alt = q.amsl(centre)
    frame = A.MAV_FRAME_GLOBAL
    assert q.command_int(A.MAV_CMD_DO_ORBIT, frame, (R, nan, nan, nan), c_lat, c_lon, c_alt) == 0
    q.until(lambda g: g.mode is Mode.ORBIT, 10.0, "Orbit mode")
    q.wait_vehicle_s(2.0)
    circle = q.wait_vehicle_s(5.0)
    radii = [_horizontal(p, centre) for p in circle]
    assert max(abs(r - R) for r in radii) < 0.25, (min(radii), max(radii))
    angles = [math.atan2(p[1] - centre[1], p[0] - centre[0]) for p in circle]
    turned = sum(
        math.remainder(b - a, 2 * math.pi) for a, b in zip(angles, angles[1:], strict=False)
    )
    assert turned > math.radians(60), math.degrees(turned)  # clockwise from above, NED: +
    assert q.last["EXTENDED_SYS_STATE"].landed_state == A.MAV_LANDED_STATE_IN_AIR

    # ---- RTL (QGC: DO_SET_MODE AUTO.RTL): returns above home, lands there
    custom = A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert q.command_long(A.MAV_CMD_DO_SET_MODE, custom, 4, 5) == 0
    q.until(lambda g: _horizontal(g.ned, (0, 0)) < 0.5, what="RTL back above home")
    # ---- Land (QGC: DO_SET_MODE AUTO.LAND) over home: landed and disarmed
    assert q.command_long(A.MAV_CMD_DO_SET_MODE, custom, 4, 6) == 0
    q.until(lambda g: g.mode is Mode.AUTO_LAND and not g.armed, what="landed and disarmed")
    assert A.MAV_LANDED_STATE_LANDING in q.landed_states
    q.until(lambda g: g.last["EXTENDED_SYS_STATE"].landed_state == A.MAV_LANDED_STATE_ON_GROUND)
    assert -q.ned[2] < 0.1 and _horizontal(q.ned, (0, 0)) < 0.5, q.ned


# --------------------------------------------------------------------------- pure units
# The pieces the flight above relies on, each against a hand-written oracle (no sockets).


def _at(t: float, r, psi: float = 0.0) -> VehicleState:
    q = (math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2))
    return VehicleState(t, tuple(map(float, r)), (0.0, 0.0, 0.0), q, (0.0, 0.0, 0.0))


def _fly_ideal(nav: Navigator, t0: float, t1: float, r, dt: float = 0.01):
    """An ideal vehicle that is where the reference is; returns the last setpoint."""
    t, sp = t0, None
    while t < t1:
        sp = nav.update(_at(t, r)).setpoint
        r = sp.r_G
        t += dt
    return sp


@pytest.mark.parametrize("clockwise", [True, False])
def test_orbit_reference_is_the_circle_with_centripetal_feed_forward(clockwise):
    nav = Navigator(HOME)
    R, v, c = 2.0, 1.0, (1.0, -1.0, 3.0)
    nav.orbit(_at(0.0, (3.0, -1.0, 3.0)), c, R, v, clockwise)  # on the circle, east of c
    _fly_ideal(nav, 0.0, 0.5, (3.0, -1.0, 3.0))
    orbit = nav.orbit_step
    assert orbit is not None and nav.mode is NavMode.ORBIT
    for t in (1.0, 2.0, 4.5):
        r, vb, a = orbit.reference(t)
        assert math.hypot(r[0] - c[0], r[1] - c[1]) == pytest.approx(R)
        assert r[2] == c[2] and math.hypot(*vb[:2]) == pytest.approx(v)
        # vbar tangent, abar = v^2/R towards the centre (the m abar feed-forward)
        assert vb[0] * (r[0] - c[0]) + vb[1] * (r[1] - c[1]) == pytest.approx(0.0, abs=1e-12)
        inward = ((c[0] - r[0]) / R, (c[1] - r[1]) / R)
        assert a[0] == pytest.approx(v * v / R * inward[0], abs=1e-12)
        assert a[1] == pytest.approx(v * v / R * inward[1], abs=1e-12)
        # PX4: radius > 0 is clockwise seen from above; z_G up: clockwise = negative turn
        turn = (r[0] - c[0]) * vb[1] - (r[1] - c[1]) * vb[0]
        assert (turn < 0) == clockwise
    sp = nav.update(_at(4.5, orbit.reference(4.5)[0])).setpoint
    assert sp.a_G == pytest.approx(orbit.reference(4.5)[2])


def test_orbit_speed_is_capped_by_the_centripetal_limit_and_vel_max():
    nav = Navigator(HOME, NavParams(max_speed_m_s=5.0, orbit_accel_max_m_s2=2.0))
    nav.orbit(_at(0.0, (0.0, 0.0, 3.0)), (0.0, 0.0, 3.0), 1.0, 9.0)
    _fly_ideal(nav, 0.0, 3.0, (0.0, 0.0, 3.0))  # flies 1 m out to the circle first
    assert nav.orbit_step.speed_m_s == pytest.approx(math.sqrt(2.0))  # v^2/R <= 2


def test_orbit_front_to_centre_heading_tracks_the_centre():
    nav = Navigator(HOME)
    c = (0.0, 0.0, 3.0)
    nav.orbit(_at(0.0, (2.0, 0.0, 3.0), psi=0.0), c, 2.0, 0.5, True, OrbitYaw.FRONT_TO_CENTER)
    sp = _fly_ideal(nav, 0.0, 12.0, (2.0, 0.0, 3.0))
    to_centre = math.atan2(c[1] - sp.r_G[1], c[0] - sp.r_G[0])
    assert abs(math.remainder(sp.psi_rad - to_centre, 2 * math.pi)) < math.radians(2)


def test_roi_points_the_heading_at_the_location_until_none():
    nav = Navigator(HOME)
    nav.hold(_at(0.0, (0.0, 0.0, 3.0)))
    nav.set_roi((0.0, 10.0, 0.0))  # 10 m west (y_G): heading +90 deg
    sp = _fly_ideal(nav, 0.0, 3.0, (0.0, 0.0, 3.0))
    assert sp.psi_rad == pytest.approx(math.pi / 2, abs=1e-6)
    nav.set_roi(None)
    nav.hold(_at(3.0, sp.r_G, psi=sp.psi_rad))
    assert _fly_ideal(nav, 3.0, 4.0, sp.r_G).psi_rad == pytest.approx(math.pi / 2, abs=1e-6)


def test_vertical_phase_names_the_takeoff_climb_and_the_landing_descent():
    nav = Navigator(HOME)
    nav.takeoff(_at(0.0, (0.0, 0.0, 0.0)), 2.0)
    nav.update(_at(0.0, (0.0, 0.0, 0.0)))
    assert nav.vertical_phase == "takeoff"
    nav.rtl(_at(1.0, (8.0, 0.0, 2.0)))  # RTL: its climb (to 5 m) is not a takeoff
    nav.update(_at(1.0, (8.0, 0.0, 2.0)))
    assert nav.phase == "climb" and nav.vertical_phase == ""
    nav.land(_at(2.0, (0.0, 0.0, 6.0)))
    nav.update(_at(2.0, (0.0, 0.0, 6.0)))
    assert nav.vertical_phase == "landing"


@pytest.mark.parametrize(
    ("airframe", "autostart"),
    [("quad_x", 4001), ("quad_plus", 5001), ("hexa_x", 6001), ("octo_x", 8001), ("x8", 12001)],
)
def test_sys_autostart_is_px4s_generic_airframe_of_the_geometry(airframe, autostart):
    assert px4_facts(load_airframe(ROOT / f"params/airframes/{airframe}.toml")) == {
        "SYS_AUTOSTART": autostart
    }


def test_read_only_facts_refuse_a_param_set():
    srv = ParameterServer(load_gains(ROOT / "params/gains/flight.toml"))
    srv.set_fact("SYS_AUTOSTART", 6001)
    assert srv.set("SYS_AUTOSTART", 4001) == "read-only"
    assert srv.set("COM_RC_IN_MODE", 0) == "read-only"
    assert srv.value("SYS_AUTOSTART") == 6001
    with pytest.raises(ValueError, match="not a read-only"):
        srv.set_fact("MPC_XY_VEL_MAX", 3)


def test_orbit_is_reported_as_px4s_posctl_orbit():
    assert (Mode.ORBIT.custom_mode >> 16) & 0xFF == 3 and (Mode.ORBIT.custom_mode >> 24) == 1
    assert Mode.from_custom_mode(Mode.ORBIT.custom_mode) is Mode.ORBIT
    flags = base_mode(Mode.ORBIT, True)
    assert flags & A.MAV_MODE_FLAG_GUIDED_ENABLED and not flags & A.MAV_MODE_FLAG_AUTO_ENABLED


def test_do_orbit_nan_keeps_the_orbit_in_progress_and_a_bad_radius_is_denied():
    ap = Autopilot(4, HOME, ParameterServer(load_gains(ROOT / "params/gains/flight.toml")))
    gcs = mavlink.MAVLink(None, 255, 190)
    hover = _at(1.0, (0.0, 0.0, 3.0))

    def cmd(command: int, *p: float) -> int:
        p = tuple(p) + (0.0,) * (7 - len(p))
        wire = gcs.decode(bytearray(gcs.command_long_encode(1, 1, command, 0, *p).pack(gcs)))
        return ap.handle(wire, hover, True, 0.5)[0].result

    nan = math.nan
    assert cmd(A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
    assert cmd(A.MAV_CMD_DO_ORBIT, -4.0, 1.5, 3, nan, nan, nan, nan) == A.MAV_RESULT_ACCEPTED
    c = ap.nav.orbit_circle
    assert ap.mode is Mode.ORBIT and (c.radius_m, c.clockwise, c.speed_m_s) == (4.0, False, 1.5)
    assert c.yaw is OrbitYaw.FRONT_TANGENT and c.centre_G == pytest.approx((0.0, 0.0, 3.0))
    # all NaN: the same circle (PX4 keeps what is not given), on the way to it too
    assert cmd(A.MAV_CMD_DO_ORBIT, nan, nan, nan, nan, nan, nan, nan) == A.MAV_RESULT_ACCEPTED
    k = ap.nav.orbit_circle
    assert (k.radius_m, k.clockwise, k.speed_m_s, k.yaw) == (4.0, False, 1.5, c.yaw)
    assert cmd(A.MAV_CMD_DO_ORBIT, 0.5) == A.MAV_RESULT_DENIED  # PX4's minimum radius 1 m
    assert cmd(A.MAV_CMD_DO_ORBIT, 3.0, 1.0, 9) == A.MAV_RESULT_DENIED  # no yaw behaviour 9
