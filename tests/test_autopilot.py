"""The PX4-like autopilot (mavctl.autopilot.commander): modes, commands, offboard, failsafes,
telemetry.

Messages are built with pymavlink's encoder and round-tripped through pack/decode, so they
are wire-valid; closed-loop cases fly the controller app (mavctl.service.app, the product's
wiring at its own rates) with the simulated vehicle in lockstep, in-process over the wire
encoding (tests/app_bench.py; the process-level flights are in test_service.py and
test_mavproxy.py).
"""

from __future__ import annotations

import math

import pytest
from app_bench import HOME, AppBench

from mavctl.autopilot.px4_modes import Mode
from mavctl.link.dialect import mavlink
from mavctl.link.geodesy import global_from_ned
from mavctl.model.loader import load_gains

A = mavlink


class Bench(AppBench):
    """The controller app (mavctl.service.app) flying the simulated vehicle in lockstep, as
    the product wires them (tests/app_bench.py), the test as the GCS."""

    def command(self, cmd: int, *params: float, use_int: bool = False):
        p = list(params) + [0.0] * (7 - len(params))
        if use_int:
            msg = self.gcs.command_int_encode(
                1, 1, 0, cmd, 0, 0, *p[:4], int(p[4]), int(p[5]), p[6]
            )
        else:
            msg = self.gcs.command_long_encode(1, 1, cmd, 0, *p)
        acks = [m for m in self.send(msg) if m.get_type() == "COMMAND_ACK"]
        assert len(acks) == 1 and acks[0].command == cmd
        return acks[0].result

    def run(self, seconds: float, heartbeat: bool = True) -> None:
        super().run(seconds, 1.0 if heartbeat else None)
        assert self.errors() == {}, self.errors()


def test_heartbeat_is_px4_with_custom_mode():
    b = Bench()
    hb = b.of_type("HEARTBEAT")[0]  # the app's telemetry at start
    assert hb.autopilot == A.MAV_AUTOPILOT_PX4 and hb.type == A.MAV_TYPE_QUADROTOR
    assert hb.base_mode & A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    assert not hb.base_mode & A.MAV_MODE_FLAG_SAFETY_ARMED
    assert Mode.from_custom_mode(hb.custom_mode) is Mode.AUTO_LOITER
    assert (hb.custom_mode >> 16) & 0xFF == 4 and (hb.custom_mode >> 24) & 0xFF == 3
    for mode in Mode:
        assert Mode.from_custom_mode(mode.custom_mode) is mode


def test_every_command_is_answered():
    b = Bench()
    assert (
        b.command(A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, math.nan)
        == A.MAV_RESULT_ACCEPTED
    )  # disarmed: as PX4, AUTO.TAKEOFF, climbs once armed (tests/test_qgc.py)
    assert b.command(A.MAV_CMD_MISSION_START) == A.MAV_RESULT_DENIED  # no mission
    assert b.command(A.MAV_CMD_DO_SET_MODE, 1, 6) == A.MAV_RESULT_DENIED  # no setpoint
    assert b.command(A.MAV_CMD_DO_SET_MODE, 1, 42) == A.MAV_RESULT_UNSUPPORTED
    assert b.command(A.MAV_CMD_DO_SET_MODE, 1, 4, 3) == A.MAV_RESULT_ACCEPTED
    assert (
        b.command(A.MAV_CMD_SET_MESSAGE_INTERVAL, A.MAVLINK_MSG_ID_ATTITUDE, 200_000)
        == A.MAV_RESULT_ACCEPTED
    )
    assert b.command(A.MAV_CMD_SET_MESSAGE_INTERVAL, 9999, 1) == A.MAV_RESULT_UNSUPPORTED
    before = len(b.out)
    assert (
        b.command(A.MAV_CMD_REQUEST_MESSAGE, A.MAVLINK_MSG_ID_AUTOPILOT_VERSION)
        == A.MAV_RESULT_ACCEPTED
    )
    version = [m for m in b.out[before:] if m.get_type() == "AUTOPILOT_VERSION"]
    assert version and version[0].capabilities & A.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    assert version[0].capabilities & A.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    assert version[0].capabilities & A.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    assert (
        b.command(A.MAV_CMD_REQUEST_MESSAGE, A.MAVLINK_MSG_ID_HOME_POSITION)
        == A.MAV_RESULT_ACCEPTED
    )
    assert b.command(A.MAV_CMD_GET_HOME_POSITION) == A.MAV_RESULT_ACCEPTED
    assert b.of_type("HOME_POSITION")[-1].latitude == round(HOME.lat_deg * 1e7)
    assert b.command(A.MAV_CMD_DO_SET_HOME, 1) == A.MAV_RESULT_ACCEPTED
    assert b.command(A.MAV_CMD_DO_CHANGE_SPEED, 1, 1.5) == A.MAV_RESULT_ACCEPTED
    assert (
        b.command(A.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, -23.2, -45.87, 615.0)
        == A.MAV_RESULT_TEMPORARILY_REJECTED
    )  # disarmed
    assert b.command(A.MAV_CMD_NAV_LAND) == A.MAV_RESULT_TEMPORARILY_REJECTED
    assert b.command(A.MAV_CMD_NAV_RETURN_TO_LAUNCH) == A.MAV_RESULT_TEMPORARILY_REJECTED
    assert b.command(A.MAV_CMD_DO_FLIGHTTERMINATION, 1) == A.MAV_RESULT_UNSUPPORTED
    assert b.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 1, use_int=True) == A.MAV_RESULT_ACCEPTED
    assert b.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 0) == A.MAV_RESULT_ACCEPTED  # on ground


def test_takeoff_then_loiter_then_land_ends_disarmed_where_it_was():
    b = Bench()
    assert b.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
    assert (
        b.command(A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME.alt_m + 3.0)
        == A.MAV_RESULT_ACCEPTED
    )
    assert b.ap.mode is Mode.AUTO_TAKEOFF
    b.run(6.0)
    assert b.ap.mode is Mode.AUTO_LOITER  # PX4 switches to hold after the takeoff
    assert b.state.r_G[2] == pytest.approx(3.0, abs=0.1)
    assert b.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 0) == A.MAV_RESULT_DENIED  # in the air
    # reposition 3 m north (COMMAND_INT with lat/lon as PX4 clients send it)
    lat, lon, _ = global_from_ned(HOME, 3.0, 0.0, 0.0)
    assert (
        b.command(
            A.MAV_CMD_DO_REPOSITION,
            -1,
            0,
            0,
            math.nan,
            lat * 1e7,
            lon * 1e7,
            HOME.alt_m + 3.0,
            use_int=True,
        )
        == A.MAV_RESULT_ACCEPTED
    )
    b.run(6.0)
    assert math.dist(b.state.r_G, (3.0, 0.0, 3.0)) < 0.2
    assert b.command(A.MAV_CMD_NAV_LAND) == A.MAV_RESULT_ACCEPTED
    assert b.ap.mode is Mode.AUTO_LAND
    b.run(12.0)
    assert not b.ap.armed and "Landed: disarmed" in b.texts()
    assert b.state.r_G[2] == 0.0 and math.hypot(b.state.r_G[0] - 3.0, b.state.r_G[1]) < 0.2


def test_rtl_returns_home_and_disarms():
    b = Bench()
    b.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    b.command(A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME.alt_m + 2.0)
    b.run(4.0)
    lat, lon, _ = global_from_ned(HOME, 4.0, -3.0, 0.0)
    b.command(A.MAV_CMD_DO_REPOSITION, -1, 0, 0, math.nan, lat, lon, HOME.alt_m + 2.0)
    b.run(5.0)
    assert math.hypot(b.state.r_G[0] - 4.0, b.state.r_G[1] - 3.0) < 0.3  # east is -y_G
    assert b.command(A.MAV_CMD_NAV_RETURN_TO_LAUNCH) == A.MAV_RESULT_ACCEPTED
    b.run(25.0)
    assert not b.ap.armed
    assert b.state.r_G[2] == 0.0 and math.hypot(*b.state.r_G[:2]) < 0.3
    ext = b.of_type("EXTENDED_SYS_STATE")  # the app's telemetry
    assert ext and ext[-1].landed_state == A.MAV_LANDED_STATE_ON_GROUND


def _offboard_target(b: Bench, north: float, east: float, down: float):
    return b.gcs.set_position_target_local_ned_encode(
        0, 1, 1, A.MAV_FRAME_LOCAL_NED, 0b110111111000, north, east, down, 0, 0, 0, 0, 0, 0, 0, 0
    )


def test_offboard_needs_a_stream_and_its_loss_triggers_the_failsafe():
    b = Bench()
    assert b.command(A.MAV_CMD_DO_SET_MODE, 1, 6) == A.MAV_RESULT_DENIED
    assert any("no setpoint" in t for t in b.texts())
    b.send(_offboard_target(b, 0.0, 0.0, -2.0))
    assert b.command(A.MAV_CMD_DO_SET_MODE, 1, 6) == A.MAV_RESULT_ACCEPTED
    assert b.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
    for _ in range(30):  # stream at 10 Hz for 3 s
        b.send(_offboard_target(b, 0.0, 0.0, -2.0))
        b.run(0.1)
    assert b.ap.mode is Mode.OFFBOARD and b.state.r_G[2] == pytest.approx(2.0, abs=0.15)
    # the stream stops: after COM_OF_LOSS_T (1 s) the action COM_OBL_ACT (set: hold)
    assert b.params.set("COM_OBL_ACT", 1) is None
    b.run(1.5)
    assert b.ap.mode is Mode.AUTO_LOITER
    assert any("offboard lost" in t for t in b.texts())
    assert b.state.r_G[2] == pytest.approx(2.0, abs=0.15)


def test_gcs_link_loss_triggers_rtl():
    b = Bench()
    b.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    b.command(A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME.alt_m + 2.0)
    b.run(4.0)
    assert b.params.set("COM_DL_LOSS_T", 2.0) is None
    b.run(3.0, heartbeat=False)
    assert b.ap.mode is Mode.AUTO_RTL and any("GCS lost" in t for t in b.texts())


def test_geofence_breach_takes_the_action():
    b = Bench()
    assert b.params.set("GF_MAX_VER_DIST", 3.0) is None
    b.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    b.command(A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME.alt_m + 5.0)
    b.run(6.0)
    assert any("geofence" in t for t in b.texts())
    assert b.ap.mode is Mode.AUTO_RTL


def test_setting_a_gain_changes_the_flight():
    """POS_C4_Z live: a stiffer vertical reaching law climbs the first second faster (from
    a 2 m step of the offboard target: MPC_AUTO_MODE 0 flies it as sent, unsmoothed)."""
    heights = []
    for c4 in (None, 4.0):
        b = Bench()
        assert b.params.set("MPC_AUTO_MODE", 0) is None
        if c4 is not None:
            assert b.params.set("POS_C4_Z", c4) is None  # the app rebuilds its controller
            assert b.params.gains.position.C4[2] == c4
        b.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        b.send(_offboard_target(b, 0.0, 0.0, -2.0))
        b.command(A.MAV_CMD_DO_SET_MODE, 1, 6)
        b.run(0.8)
        heights.append(b.state.r_G[2])
    assert heights[1] > heights[0] + 0.02
    assert b.params.set("POS_G4_Z", 2.0) is not None  # the paper's 1 < g4 < 2 holds


def test_mission_flies_every_item_and_reports_it():
    b = Bench()
    enc = b.gcs
    items = [
        (A.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, A.MAV_CMD_NAV_TAKEOFF, 0, 0, (0.0, 0.0, 2.0)),
        (A.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, A.MAV_CMD_NAV_WAYPOINT, 0, 0.3, (3.0, 0.0, 2.0)),
        (A.MAV_FRAME_LOCAL_NED, A.MAV_CMD_NAV_WAYPOINT, 0.5, 0.3, (3.0, 2.0, -2.5)),
        (A.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, A.MAV_CMD_NAV_LAND, 0, 0, (0.0, 2.0, 0.0)),
    ]
    b.send(enc.mission_count_encode(1, 1, len(items), 0))
    for seq, (frame, cmd, hold, radius, (n, e, d)) in enumerate(items):
        if frame == A.MAV_FRAME_LOCAL_NED:
            x, y, z = int(n * 1e4), int(e * 1e4), d
        else:
            lat, lon, _ = global_from_ned(HOME, n, e, 0.0)
            x, y, z = round(lat * 1e7), round(lon * 1e7), d
        b.send(
            enc.mission_item_int_encode(
                1, 1, seq, frame, cmd, 0, 1, hold, radius, 0, math.nan, x, y, z, 0
            )
        )
    acks = b.of_type("MISSION_ACK")
    assert acks and acks[-1].type == A.MAV_MISSION_ACCEPTED
    assert b.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
    assert b.command(A.MAV_CMD_DO_SET_MODE, 1, 4, 4) == A.MAV_RESULT_ACCEPTED  # AUTO.MISSION
    b.run(35.0)
    reached = [m.seq for m in b.of_type("MISSION_ITEM_REACHED")]
    assert reached == [0, 1, 2, 3]
    assert not b.ap.armed and b.state.r_G[2] == 0.0
    assert math.hypot(b.state.r_G[0], b.state.r_G[1] + 2.0) < 0.3  # landed at (0, 2 east)


def test_armed_without_takeoff_disarms_after_com_disarm_prflt():
    b = Bench()
    assert b.params.set("COM_DISARM_PRFLT", 3.0) is None
    assert b.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
    b.run(2.5)
    assert b.ap.armed
    b.run(1.0)
    assert not b.ap.armed and "No takeoff: disarmed" in b.texts()


def test_parameters_saved_and_loaded_by_preflight_storage(tmp_path):
    b = Bench()
    b.ap.storage = (tmp_path / "gains.toml", tmp_path / "service.toml")
    assert b.params.set("ATT_C1_Z", 1.5) is None and b.params.set("MPC_XY_CRUISE", 3.0) is None
    assert b.command(A.MAV_CMD_PREFLIGHT_STORAGE, 1) == A.MAV_RESULT_ACCEPTED
    assert load_gains(tmp_path / "gains.toml").attitude.C1[2] == 1.5  # a valid gains file
    assert b.params.set("ATT_C1_Z", 2.0) is None and b.params.set("MPC_XY_CRUISE", 1.0) is None
    assert b.command(A.MAV_CMD_PREFLIGHT_STORAGE, 0) == A.MAV_RESULT_ACCEPTED
    assert b.params.value("ATT_C1_Z") == 1.5 and b.params.value("MPC_XY_CRUISE") == 3.0
    (tmp_path / "service.toml").write_text("MPC_XY_CRUISE = -1\n")
    assert b.command(A.MAV_CMD_PREFLIGHT_STORAGE, 0) == A.MAV_RESULT_FAILED
    assert b.params.value("MPC_XY_CRUISE") == 3.0  # a bad file changes nothing


_INT_BITS = {
    "int8_t": 7,
    "uint8_t": 8,
    "int16_t": 15,
    "uint16_t": 16,
    "int32_t": 31,
    "uint32_t": 32,
}


def _random_value(rng, ftype: str, length: int):
    """One random field value: NaN, inf, huge or ordinary for floats; extremes for ints."""
    if ftype in ("float", "double"):
        return float(
            rng.choice([math.nan, math.inf, -math.inf, 1e30, -1.0, 0.0, 1.0, rng.normal() * 100])
        )
    if ftype == "char":
        return bytes(rng.integers(32, 127, size=max(1, length)).tolist())
    bits = _INT_BITS.get(ftype, 31)
    lo = -(2**bits) if ftype.startswith("int") else 0
    hi = 2**bits - 1
    return int(rng.choice([lo, hi, 0, 1, int(rng.integers(lo, hi))]))


def _random_message(rng, name: str):
    """A message of type `name` with every field random."""
    cls = getattr(mavlink, f"MAVLink_{name.lower()}_message")
    lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    args = []
    for f in cls.fieldnames:
        ftype, length = types[f], lengths[f]
        if length and ftype != "char":
            args.append([_random_value(rng, ftype, 0) for _ in range(length)])
        else:
            args.append(_random_value(rng, ftype, length))
    if name in ("COMMAND_LONG", "COMMAND_INT"):
        args[cls.fieldnames.index("command")] = int(
            rng.choice(
                [16, 20, 21, 22, 176, 178, 179, 192, 224, 245, 300, 400, 410, 511, 512, 520, 31999]
            )
        )
    for f in ("target_system", "target_component"):
        if f in cls.fieldnames:
            args[cls.fieldnames.index(f)] = 1
    return cls(*args)


@pytest.mark.parametrize("seed", range(3))
def test_random_and_non_finite_messages_never_break_the_autopilot(seed):
    import numpy as np

    rng = np.random.default_rng(seed)
    b = Bench()
    b.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    b.command(A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME.alt_m + 2.0)
    b.run(2.0)
    names = [
        "COMMAND_LONG",
        "COMMAND_INT",
        "SET_MODE",
        "SET_POSITION_TARGET_LOCAL_NED",
        "SET_POSITION_TARGET_GLOBAL_INT",
        "MISSION_COUNT",
        "MISSION_ITEM_INT",
        "MISSION_REQUEST_INT",
        "MISSION_SET_CURRENT",
        "PARAM_SET",
        "PARAM_REQUEST_READ",
        "HEARTBEAT",
    ]
    for _ in range(300):
        msg = _random_message(rng, str(rng.choice(names)))
        try:
            wire = b.gcs.decode(bytearray(msg.pack(b.gcs)))
        except Exception:  # noqa: BLE001 - pymavlink cannot encode this one: not our input
            continue
        b.ap.handle(wire, b.state, True, b.wall)  # must not raise
        b.run(0.01)
    sp, _ = b.ap.update(b.state, b.wall)
    assert sp is None or all(math.isfinite(x) for x in sp.r_G + sp.v_G + (sp.psi_rad,))
    assert all(math.isfinite(x) for x in b.state.r_G)


def test_position_target_stream_reports_the_command_in_ned():
    b = Bench()

    def targets():
        return [
            m
            for m in b.ap.telemetry(b.state, b.wall, False, (0.0,) * 4, True)
            if m.get_type() == "POSITION_TARGET_LOCAL_NED"
        ]

    b.run(0.1)
    assert targets() == []  # disarmed: no command, no target (as PX4)
    b.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    b.command(A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME.alt_m + 3.0)
    b.run(0.5)  # speeding up: jerk 4 m/s^3 for 0.5 s, abar = 2 m/s^2 up, vbar = 0.5 m/s
    b.ap._next_due.clear()
    (t,) = targets()
    sp = b.ap.setpoint
    assert t.coordinate_frame == A.MAV_FRAME_LOCAL_NED
    assert (t.x, t.y, t.z) == pytest.approx((sp.r_G[0], -sp.r_G[1], -sp.r_G[2]), abs=1e-6)
    assert (t.vz, t.afz) == pytest.approx((-sp.v_G[2], -sp.a_G[2]), abs=1e-6)
    assert -t.afz == pytest.approx(2.0, abs=0.1) and -t.vz == pytest.approx(0.5, abs=0.05)
    assert not t.type_mask & 0b111000000  # with acceleration
    b.run(1.0)  # climbing at MPC_TKO_SPEED (1 m/s): 0.5 m in the first second, 1 m/s on
    b.ap._next_due.clear()
    (t,) = targets()
    assert -t.z == pytest.approx(1.0, abs=0.05) and t.vz == pytest.approx(-1.0, abs=1e-6)
    assert t.afz == 0.0
    assert t.yaw == pytest.approx(-b.ap.setpoint.psi_rad, abs=1e-6)  # MAVLink yaw = -psi


def test_segment_kind_and_limits_live_over_param_set():
    """MPC_AUTO_MODE / MPC_ACC_* / MPC_JERK_AUTO / MPC_Z_V_AUTO_* reach the navigator at once:
    a take-off climbs on a jerk-limited reference (abar fed forward, vbar from 0), or with
    MPC_AUTO_MODE 0 on the paper's constant-speed one (vbar steps to MPC_TKO_SPEED)."""
    first_v = {}
    for mode in (1, 0):
        b = Bench()
        b.run(0.1)  # the vehicle state first, as in a real connection
        for name, value in (("MPC_JERK_AUTO", 2.0), ("MPC_ACC_UP_MAX", 5.0),
                            ("MPC_Z_V_AUTO_UP", 2.5), ("MPC_AUTO_MODE", mode)):  # fmt: skip
            assert b.params.set(name, value) is None
        p = b.ap.nav.params
        assert (p.jerk_m_s3, p.acc_up_m_s2, p.max_climb_speed_m_s) == (2.0, 5.0, 2.5)
        assert p.jerk_limited is (mode == 1)
        b.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        b.command(A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME.alt_m + 2)
        b.run(0.05)
        first_v[mode] = b.ap.setpoint.v_G[2]
        b.run(0.5)
        assert (b.ap.setpoint.a_G[2] > 0.1) is (mode == 1)  # still speeding up: abar > 0
    assert first_v[1] < 0.01 and first_v[0] == pytest.approx(1.0)
