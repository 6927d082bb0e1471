"""mavctl.autopilot.navigator: setpoint logic (with an ideal tracker) and closed-loop flights.

The unit tests fly an ideal vehicle that is where the reference is (clipped at the ground,
where it rests). The item and activity logic is tested on the constant-speed segments
(LINE: MPC_AUTO_MODE 0, the paper's HIL command), whose timings are exact; the default
jerk-limited segments have their own tests (bounds, rest at the ends, corners). The
closed-loop tests fly the whole hierarchy (FlightController, quad_x, flight gains) on the
6-DOF simulator without disturbance, at 1 kHz.
"""

import math
from pathlib import Path

import pytest

from mavctl.autopilot.mission_types import MissionItem
from mavctl.autopilot.navigator import (
    CurrentItem,
    ItemReached,
    ItemSkipped,
    Landed,
    MissionFinished,
    Navigator,
    NavMode,
    NavParams,
    TakeoffComplete,
    TargetReached,
)
from mavctl.core.controller import FlightController
from mavctl.core.state import Setpoint, VehicleState
from mavctl.link.dialect import mavlink
from mavctl.link.frames import vec_ned_from_g
from mavctl.link.geodesy import Home, global_from_ned
from mavctl.model.loader import load_airframe, load_gains
from sim.plant.multirotor import Multirotor

ROOT = Path(__file__).resolve().parent.parent
HOME = Home(47.397742, 8.545594, 488.0)
P = NavParams()
LINE = NavParams(jerk_limited=False)  # constant-speed segments (MPC_AUTO_MODE 0)
DT = 0.01
LOCAL = mavlink.MAV_FRAME_LOCAL_NED
REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT


def level(psi: float = 0.0) -> tuple[float, float, float, float]:
    return (math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2))


def at(t: float, r, v=(0.0, 0.0, 0.0), psi: float = 0.0) -> VehicleState:
    return VehicleState(t, tuple(map(float, r)), tuple(map(float, v)), level(psi), (0.0,) * 3)


def item(seq, command, p1=0.0, p2=0.0, p4=math.nan, g=(0.0, 0.0, 0.0), frame=LOCAL):
    """A mission item at G point g (local NED on the wire, or global relative altitude)."""
    if frame == LOCAL:
        n, e, d = vec_ned_from_g(g)
        x, y, z = int(round(n * 1e4)), int(round(e * 1e4)), d
    else:
        lat, lon, alt = global_from_ned(HOME, *vec_ned_from_g(g))
        x, y, z = int(round(lat * 1e7)), int(round(lon * 1e7)), alt - HOME.alt_m
    return MissionItem(seq, frame, command, 1, p1, p2, 0.0, p4, x, y, z)


def wp(seq, g, hold=0.0, radius=0.0, yaw_deg=math.nan):
    return item(seq, mavlink.MAV_CMD_NAV_WAYPOINT, hold, radius, yaw_deg, g)


def speed(seq, v):
    return item(seq, mavlink.MAV_CMD_DO_CHANGE_SPEED, 1.0, v)


def jump(seq, target, repeat):
    return item(seq, mavlink.MAV_CMD_DO_JUMP, target, repeat)


class Ideal:
    """A vehicle that is where the last setpoint put it (resting on the ground at z = 0)."""

    def __init__(self, nav: Navigator, r, psi: float = 0.0, t: float = 0.0) -> None:
        self.nav = nav
        self.state = at(t, r, psi=psi)
        self.log: list[tuple[float, Setpoint, tuple, str]] = []

    @property
    def events(self) -> list:
        return [e for _, _, evs, _ in self.log for e in evs]

    def timed(self, kind) -> list[tuple[float, object]]:
        return [(t, e) for t, _, evs, _ in self.log for e in evs if isinstance(e, kind)]

    def run(self, duration_s: float, until=None) -> None:
        end = self.state.t_s + duration_s
        while self.state.t_s < end - 1e-9:
            s = self.state
            out = self.nav.update(s)
            self.log.append((s.t_s, out.setpoint, out.events, self.nav.phase))
            if until is not None and any(until(e) for e in out.events):
                return
            sp, t = out.setpoint, s.t_s + DT
            r = [x + v * DT for x, v in zip(sp.r_G, sp.v_G, strict=True)]
            v = list(sp.v_G)
            if r[2] <= 0.0:
                r[2], v = 0.0, [0.0, 0.0, 0.0]
            self.state = VehicleState(t, tuple(r), tuple(v), level(sp.psi_rad), (0.0,) * 3)


def speed_of(sp: Setpoint) -> float:
    return math.hypot(*sp.v_G)


# ------------------------------------------------------------------------------ params/events
def test_params_must_be_positive_and_finite():
    with pytest.raises(ValueError, match="cruise_speed_m_s"):
        NavParams(cruise_speed_m_s=0.0)
    with pytest.raises(ValueError, match="land_speed_m_s"):
        NavParams(land_speed_m_s=math.nan)


def test_events_of_different_kinds_never_compare_equal():
    assert ItemReached(1) != CurrentItem(1)
    assert Landed() != MissionFinished() != TakeoffComplete()
    assert ItemReached(1) == ItemReached(1)


def test_update_before_any_command_holds_position_and_heading():
    nav = Navigator(HOME)
    out = nav.update(at(3.0, (1.0, 2.0, 3.0), psi=0.5))
    assert nav.mode is NavMode.HOLD
    assert out.setpoint.r_G == (1.0, 2.0, 3.0) and out.setpoint.v_G == (0.0, 0.0, 0.0)
    assert out.setpoint.psi_rad == pytest.approx(0.5)
    assert out.events == ()


# ------------------------------------------------------------------------------ segments
def test_goto_flies_a_constant_speed_segment_then_holds():
    nav = Navigator(HOME, LINE)
    sim = Ideal(nav, (0.0, 0.0, 2.0), psi=0.3)
    nav.goto(sim.state, (4.0, 3.0, 2.0))
    sim.run(4.0)
    moving = [(t, sp) for t, sp, _, _ in sim.log if t < 2.5 - 1e-9]
    for t, sp in moving:  # |d| = 5 m at 2 m/s: 2.5 s
        assert sp.v_G == pytest.approx((1.6, 1.2, 0.0))
        assert sp.r_G == pytest.approx((1.6 * t, 1.2 * t, 2.0))
        assert sp.psi_rad == pytest.approx(0.3)
    ((t_reached, _),) = sim.timed(TargetReached)
    assert t_reached == pytest.approx(2.5, abs=DT + 1e-9)
    for t, sp, _, _ in sim.log:
        if t >= 2.5:
            assert sp.r_G == pytest.approx((4.0, 3.0, 2.0)) and sp.v_G == (0.0, 0.0, 0.0)


def test_goto_speed_argument_and_climb_rate_limit():
    nav = Navigator(HOME, LINE)
    nav.goto(at(0.0, (0.0, 0.0, 2.0)), (3.0, 0.0, 2.0), speed_m_s=1.0)
    assert speed_of(nav.update(at(0.5, (0.5, 0.0, 2.0))).setpoint) == pytest.approx(1.0)
    # mostly vertical: the 2 m/s segment is slowed so that it climbs at 1.5 m/s
    nav.goto(at(0.0, (0.0, 0.0, 2.0)), (1.0, 0.0, 10.0))
    assert nav.update(at(0.0, (0.0, 0.0, 2.0))).setpoint.v_G[2] == pytest.approx(1.5)
    nav.goto(at(0.0, (0.0, 0.0, 9.0)), (0.0, 0.0, 1.0))  # descent limit 1 m/s
    assert nav.update(at(0.0, (0.0, 0.0, 9.0))).setpoint.v_G == pytest.approx((0, 0, -1.0))


def test_set_speed_retimes_the_segment_in_progress():
    nav = Navigator(HOME, LINE)
    sim = Ideal(nav, (0.0, 0.0, 2.0))
    nav.goto(sim.state, (10.0, 0.0, 2.0))
    sim.run(1.0)
    assert nav.set_speed(4.0) and not nav.set_speed(-1.0) and not nav.set_speed(math.nan)
    sim.run(3.0)
    after = [(t, sp) for t, sp, _, _ in sim.log if 1.0 <= t < 3.0 - 1e-9]
    for t, sp in after:  # from 2 m at 1 s, 8 m left at 4 m/s
        assert sp.v_G == pytest.approx((4.0, 0.0, 0.0))
        assert sp.r_G[0] == pytest.approx(2.0 + 4.0 * (t - 1.0))
    assert sim.timed(TargetReached)[0][0] == pytest.approx(3.0, abs=DT + 1e-9)
    nav.set_speed(100.0)
    assert nav.cruise_speed_m_s == P.max_speed_m_s


def test_reached_needs_the_reference_arrived_and_the_vehicle_within_radius():
    nav = Navigator(HOME, LINE)
    nav.start_mission(at(0.0, (0.0, 0.0, 2.0)), [wp(0, (10.0, 0.0, 2.0), radius=0.4)])
    assert nav.update(at(0.0, (0.0, 0.0, 2.0))).events == (CurrentItem(0),)
    # the vehicle is already there but the reference has not arrived (5 s at 2 m/s)
    assert ItemReached(0) not in nav.update(at(4.0, (10.0, 0.0, 2.0))).events
    # the reference has arrived but the vehicle is outside param2 = 0.4 m
    assert ItemReached(0) not in nav.update(at(5.5, (9.5, 0.0, 2.0))).events
    assert nav.current_seq == 0
    events = nav.update(at(5.6, (9.7, 0.0, 2.0))).events
    assert events == (ItemReached(0), MissionFinished())


# ------------------------------------------------------------------------------ take-off, land
def test_takeoff_climbs_vertically_at_takeoff_speed_and_keeps_heading():
    nav = Navigator(HOME, LINE)
    sim = Ideal(nav, (1.0, -1.0, 0.0), psi=math.radians(30))
    nav.takeoff(sim.state)
    sim.run(4.0)
    for t, sp, _, _ in sim.log:
        assert sp.r_G[:2] == (1.0, -1.0)
        assert sp.psi_rad == pytest.approx(math.radians(30))
        if t < 2.5 - 1e-9:
            assert sp.v_G == pytest.approx((0.0, 0.0, 1.0)) and sp.r_G[2] == pytest.approx(t)
    assert sim.log[-1][1].r_G[2] == P.takeoff_alt_m
    assert [e for e in sim.events] == [TakeoffComplete()]
    assert sim.timed(TakeoffComplete)[0][0] == pytest.approx(2.5, abs=DT + 1e-9)
    nav.takeoff(sim.state, alt_m=1.0)  # below the current altitude: never descends
    assert nav.update(sim.state).events == (TakeoffComplete(),)


def test_land_descends_below_the_ground_and_reports_landed_once():
    nav = Navigator(HOME, LINE)
    sim = Ideal(nav, (1.0, 2.0, 3.0))
    nav.land(sim.state)
    sim.run(12.0)
    zs = [sp.r_G[2] for _, sp, _, _ in sim.log]
    for t, sp, _, _ in sim.log:
        assert sp.r_G[:2] == (1.0, 2.0)
        if t < 7.0 - 1e-9:  # 3.5 m at 0.5 m/s down to z = -0.5
            assert sp.v_G == pytest.approx((0.0, 0.0, -0.5))
    assert min(zs) == -P.land_margin_m and zs[-1] == -P.land_margin_m
    landed = sim.timed(Landed)
    assert len(landed) == 1 and sim.events == [Landed()]
    # the ideal vehicle rests from t = 6 s (z = 0, v = 0): landed 1 s later
    assert landed[0][0] == pytest.approx(6.0 + P.landed_time_s, abs=2 * DT)
    assert sim.log[-1][3] == "landed" and nav.landed
    nav.takeoff(sim.state)
    assert not nav.landed


def test_land_at_a_point_flies_above_it_first():
    nav = Navigator(HOME, LINE)
    sim = Ideal(nav, (0.0, 0.0, 3.0))
    nav.land(sim.state, at_G=(4.0, 0.0, 99.0))
    sim.run(12.0, until=lambda e: e == Landed())
    for t, sp, _, _ in sim.log:
        if t < 2.0 - 1e-9:
            assert sp.v_G == pytest.approx((2.0, 0.0, 0.0)) and sp.r_G[2] == 3.0
        else:
            assert sp.r_G[:2] == pytest.approx((4.0, 0.0))
    assert sim.log[-1][2] == (Landed(),)


def test_rtl_climbs_then_flies_home_then_lands():
    nav = Navigator(HOME, LINE)
    sim = Ideal(nav, (3.0, -4.0, 2.0))
    nav.rtl(sim.state)
    sim.run(30.0, until=lambda e: e == Landed())
    phases = []
    for _, sp, _, phase in sim.log:
        if not phases or phases[-1] != phase:
            phases.append(phase)
        if phase == "climb":
            assert sp.r_G[:2] == (3.0, -4.0) and sp.v_G == pytest.approx((0, 0, 1.5))
        elif phase == "return":
            assert sp.r_G[2] == P.rtl_return_alt_m
            if speed_of(sp) > 0:
                assert sp.v_G == pytest.approx((-1.2, 1.6, 0.0))  # 2 m/s towards home
        elif phase == "descend":
            assert sp.r_G[:2] == (0.0, 0.0)
    assert phases == ["climb", "return", "descend", "landed"]
    assert sim.events == [Landed()] and sim.state.r_G == pytest.approx((0.0, 0.0, 0.0))
    # above the return altitude: no climb, home at the current altitude
    nav.rtl(at(0.0, (3.0, -4.0, 8.0)))
    assert nav.update(at(0.0, (3.0, -4.0, 8.0))).setpoint.v_G == pytest.approx((-1.2, 1.6, 0))
    assert nav.phase == "return"


# ------------------------------------------------------------------------------ missions
def test_waypoint_hold_time_then_next_item():
    nav = Navigator(HOME, LINE)
    sim = Ideal(nav, (0.0, 0.0, 2.0))
    nav.start_mission(sim.state, [wp(0, (2.0, 0.0, 2.0), hold=2.0), wp(1, (2.0, 2.0, 2.0))])
    sim.run(6.0)
    ((t_reached, _),) = sim.timed(ItemReached)[:1]
    t_next = [t for t, e in sim.timed(CurrentItem) if e == CurrentItem(1)][0]
    assert t_reached == pytest.approx(1.0, abs=DT + 1e-9)
    assert t_next - t_reached == pytest.approx(2.0, abs=DT + 1e-9)
    for t, sp, _, _ in sim.log:
        if t_reached <= t < t_next:
            assert sp.r_G == (2.0, 0.0, 2.0) and sp.v_G == (0.0, 0.0, 0.0)
    assert [e for e in sim.events if not isinstance(e, CurrentItem)] == [
        ItemReached(0),
        ItemReached(1),
        MissionFinished(),
    ]


def test_mission_segments_start_at_the_previous_waypoint():
    nav = Navigator(HOME, LINE)
    sim = Ideal(nav, (0.0, 0.0, 2.0))
    nav.start_mission(sim.state, [wp(0, (2.0, 0.0, 2.0)), wp(1, (2.0, 2.0, 2.0))])
    sim.run(1.0 + 0.5)
    t, sp, _, _ = sim.log[-1]  # 0.5 s into the second segment
    assert sp.r_G == pytest.approx((2.0, 2.0 * (t - 1.0), 2.0))
    assert sp.v_G == pytest.approx((0.0, 2.0, 0.0))


def test_do_jump_repeats_then_goes_on_and_counters_reset_on_start():
    items = [wp(0, (2, 0, 2)), wp(1, (2, 2, 2)), jump(2, 0, 2), wp(3, (0, 0, 2))]
    nav = Navigator(HOME)
    sim = Ideal(nav, (0.0, 0.0, 2.0))
    for _ in range(2):
        sim.log.clear()
        nav.start_mission(sim.state, items)
        sim.run(60.0, until=lambda e: e == MissionFinished())
        reached = [e.seq for _, e in sim.timed(ItemReached)]
        assert reached == [0, 1, 0, 1, 0, 1, 3]  # repeat 2: the loop flies 3 times
        assert sim.events[-1] == MissionFinished()
        current = [e.seq for _, e in sim.timed(CurrentItem)]
        assert current == [0, 1, 0, 1, 0, 1, 3]


def test_do_jump_forever_and_a_loop_without_nav_items_is_cut():
    nav = Navigator(HOME, LINE)
    sim = Ideal(nav, (0.0, 0.0, 2.0))
    nav.start_mission(sim.state, [wp(0, (2, 0, 2)), wp(1, (0, 0, 2)), jump(2, 0, -1)])
    sim.run(30.0)  # 1 s per waypoint
    reached = [e.seq for _, e in sim.timed(ItemReached)]
    assert len(reached) >= 25 and reached[:4] == [0, 1, 0, 1]
    assert MissionFinished() not in sim.events
    nav.start_mission(sim.state, [wp(0, (0, 0, 2)), jump(1, 1, -1)])
    sim.run(1.0)
    assert MissionFinished() in sim.events and nav.phase == "hold"
    sim.log.clear()
    nav.start_mission(sim.state, [jump(0, 7, 1), wp(1, (1, 0, 2))])  # bad target: skipped
    sim.run(2.0)
    assert sim.events[0] == ItemSkipped(0, "DO_JUMP target 7")
    assert ItemReached(1) in sim.events


def test_change_speed_applies_to_the_next_segments():
    items = [
        wp(0, (4, 0, 2)),
        speed(1, 1.0),
        wp(2, (4, 1, 2)),
        speed(3, -1.0),  # no change
        wp(4, (4, 2, 2)),
    ]
    nav = Navigator(HOME, LINE)
    sim = Ideal(nav, (0.0, 0.0, 2.0))
    nav.start_mission(sim.state, items)
    sim.run(10.0)
    by_item: dict[int, set[float]] = {}
    seq = None
    for _, sp, evs, _ in sim.log:
        for e in evs:
            if isinstance(e, CurrentItem):
                seq = e.seq
        if speed_of(sp) > 0:
            by_item.setdefault(seq, set()).add(round(speed_of(sp), 9))
    assert by_item == {0: {2.0}, 2: {1.0}, 4: {1.0}}
    assert [e.seq for _, e in sim.timed(ItemReached)] == [0, 2, 4]  # DO items: no reached
    nav.start_mission(sim.state, items)  # a new start resets the cruise speed
    assert nav.cruise_speed_m_s == P.cruise_speed_m_s


def test_waypoint_yaw_turns_at_the_yaw_rate_and_nan_keeps_it():
    nav = Navigator(HOME, LINE)
    sim = Ideal(nav, (0.0, 0.0, 2.0), psi=0.0)
    items = [wp(0, (2, 0, 2), yaw_deg=90.0), wp(1, (6, 0, 2)), wp(2, (6, 0, 2), yaw_deg=-90.0)]
    nav.start_mission(sim.state, items)
    sim.run(8.0)
    psi = {round(t, 6): sp.psi_rad for t, sp, _, _ in sim.log}
    # MAVLink yaw 90 deg (east) is psi = -90 deg; 45 deg/s
    assert psi[1.0] == pytest.approx(-math.pi / 4)
    assert psi[2.0] == pytest.approx(-math.pi / 2) and psi[3.0] == pytest.approx(-math.pi / 2)
    assert psi[2.5] == pytest.approx(-math.pi / 2)  # wp 1 (yaw NaN) keeps the heading
    t2 = [t for t, e in sim.timed(CurrentItem) if e.seq == 2][0]
    assert psi[round(t2 + 2.0, 6)] == pytest.approx(0.0, abs=1e-9)  # towards west: 180 deg
    assert psi[round(t2 + 4.0, 6)] == pytest.approx(math.pi / 2)


def test_mission_takeoff_uses_only_z_and_global_land_at_zero_lands_here():
    items = [
        item(0, mavlink.MAV_CMD_NAV_TAKEOFF, g=(50.0, 50.0, 3.0), frame=REL),
        wp(1, (2.0, 0.0, 3.0)),
        MissionItem(2, REL, mavlink.MAV_CMD_NAV_LAND, 1, 0, 0, 0, math.nan, 0, 0, 0.0),
    ]
    nav = Navigator(HOME)
    sim = Ideal(nav, (0.0, 0.0, 0.0))
    nav.start_mission(sim.state, items)
    sim.run(30.0)
    climb = [sp for _, sp, _, phase in sim.log if phase == "climb"]
    assert climb and all(sp.r_G[:2] == (0.0, 0.0) for sp in climb)
    assert max(sp.r_G[2] for sp in climb) == pytest.approx(3.0, abs=1e-6)
    assert [e for e in sim.events if not isinstance(e, CurrentItem)] == [
        ItemReached(0),
        TakeoffComplete(),
        ItemReached(1),
        ItemReached(2),
        Landed(),
        MissionFinished(),
    ]
    assert sim.state.r_G == pytest.approx((2.0, 0.0, 0.0))
    assert sim.log[-1][1].r_G == pytest.approx((2.0, 0.0, -P.land_margin_m))
    assert nav.landed and nav.mission_finished and nav.current_seq == 2


def test_loiter_time_and_unlimited_and_unsupported_items():
    items = [
        item(0, mavlink.MAV_CMD_NAV_LOITER_TIME, 3.0, g=(2, 0, 2)),
        item(1, mavlink.MAV_CMD_DO_SET_SERVO, 1, 1500),
        item(2, mavlink.MAV_CMD_NAV_LOITER_UNLIM, g=(2, 2, 2)),
        wp(3, (0, 0, 2)),
    ]
    nav = Navigator(HOME, LINE)
    sim = Ideal(nav, (0.0, 0.0, 2.0))
    nav.start_mission(sim.state, items)
    sim.run(30.0)
    (t0, _), (t2, _) = sim.timed(ItemReached)
    assert sim.timed(ItemReached)[1][1] == ItemReached(2)
    assert t2 - t0 == pytest.approx(3.0 + 1.0, abs=2 * DT)  # 3 s loiter + 2 m at 2 m/s
    assert ItemSkipped(1, f"command {mavlink.MAV_CMD_DO_SET_SERVO} not supported") in sim.events
    assert MissionFinished() not in sim.events and nav.current_seq == 2
    assert sim.log[-1][1].r_G == (2.0, 2.0, 2.0)


def test_end_of_mission_holds_the_last_position_and_new_command_leaves_mission():
    nav = Navigator(HOME)
    sim = Ideal(nav, (0.0, 0.0, 2.0))
    nav.start_mission(sim.state, [wp(0, (1, 1, 2))])
    sim.run(5.0)
    assert sim.events.count(MissionFinished()) == 1 and nav.mission_finished
    assert sim.log[-1][1].r_G == (1.0, 1.0, 2.0) and nav.mode is NavMode.MISSION
    nav.hold(sim.state)
    assert nav.mode is NavMode.HOLD and nav.current_seq is None


# ------------------------------------------------------------------------------ jerk-limited
def rows(sim: Ideal):
    return [(t, sp) for t, sp, _, _ in sim.log]


def test_goto_is_jerk_limited_straight_and_ends_at_rest():
    nav = Navigator(HOME)
    sim = Ideal(nav, (0.0, 0.0, 2.0), psi=0.3)
    nav.goto(sim.state, (4.0, 3.0, 2.0))
    sim.run(6.0)
    log = rows(sim)
    # |d| = 5 m at 2 m/s, jerk 4 m/s^3: the acceleration peaks at sqrt(v j) = 2.83 m/s^2
    # (below MPC_ACC_HOR = 3), the profile lasts 5 / 2 + 2 sqrt(2 / 4) = 3.91 s
    for (_, a), (_, b) in zip(log, log[1:], strict=False):
        assert speed_of(b) <= P.cruise_speed_m_s + 1e-9
        assert math.hypot(*b.a_G) <= P.acc_hor_m_s2 + 1e-9
        jerk = math.dist(a.a_G, b.a_G) / DT
        assert jerk <= P.jerk_m_s3 * (1 + 1e-6)
        assert math.dist(a.v_G, b.v_G) <= (math.hypot(*a.a_G) + math.hypot(*b.a_G)) * DT
        assert 3.0 * b.r_G[0] - 4.0 * b.r_G[1] == pytest.approx(0.0, abs=1e-9)  # on the line
        assert b.psi_rad == pytest.approx(0.3)
    assert max(speed_of(sp) for _, sp in log) == pytest.approx(P.cruise_speed_m_s)
    ((t_reached, _),) = sim.timed(TargetReached)
    T = 2.5 + 2 * math.sqrt(P.cruise_speed_m_s / P.jerk_m_s3)
    assert t_reached == pytest.approx(T, abs=DT + 1e-9)
    for t, sp in log:
        if t >= T:
            assert sp.r_G == (4.0, 3.0, 2.0) and sp.v_G == sp.a_G == (0.0, 0.0, 0.0)


def test_climb_and_descent_limits_apply_to_jerk_limited_segments():
    nav = Navigator(HOME)
    sim = Ideal(nav, (0.0, 0.0, 0.0))
    nav.takeoff(sim.state)
    sim.run(5.0)
    climb = [sp for t, sp in rows(sim)]
    assert max(sp.v_G[2] for sp in climb) == pytest.approx(P.takeoff_speed_m_s)
    assert all(sp.r_G[:2] == (0.0, 0.0) and sp.r_G[2] <= P.takeoff_alt_m for sp in climb)
    sim.log.clear()
    nav.goto(sim.state, (0.0, 0.0, 8.0), speed_m_s=5.0)  # mostly limited by the climb rate
    sim.run(8.0)
    up = [sp for _, sp in rows(sim)]
    assert max(sp.v_G[2] for sp in up) == pytest.approx(P.max_climb_speed_m_s)
    sim.log.clear()
    nav.goto(sim.state, (0.0, 0.0, 1.0), speed_m_s=5.0)
    sim.run(10.0)
    down = [sp for _, sp in rows(sim)]
    assert min(sp.v_G[2] for sp in down) == pytest.approx(-P.max_descent_speed_m_s)
    assert all(-P.acc_down_m_s2 - 1e-9 <= sp.a_G[2] <= P.acc_up_m_s2 + 1e-9 for sp in down)
    assert sim.state.r_G == pytest.approx((0.0, 0.0, 1.0))


def test_set_speed_retimes_a_jerk_limited_segment_continuously():
    nav = Navigator(HOME)
    sim = Ideal(nav, (0.0, 0.0, 2.0))
    nav.goto(sim.state, (10.0, 0.0, 2.0))
    sim.run(2.0)
    nav.set_speed(0.5)
    sim.run(20.0)
    log = rows(sim)
    for (_, a), (_, b) in zip(log, log[1:], strict=False):  # no step in v or a
        assert math.dist(a.a_G, b.a_G) <= P.jerk_m_s3 * DT * (1 + 1e-6)
        assert math.dist(a.v_G, b.v_G) <= 2 * P.acc_hor_m_s2 * DT
    assert max(speed_of(sp) for t, sp in log if t > 4.0) <= 0.5 + 1e-9
    assert sim.timed(TargetReached) and log[-1][1].r_G == (10.0, 0.0, 2.0)


def test_mission_stops_at_each_corner_and_never_passes_it():
    corners = [(3.0, 0.0, 2.0), (3.0, -3.0, 2.0), (0.0, -3.0, 2.0)]
    nav = Navigator(HOME)
    sim = Ideal(nav, (0.0, 0.0, 2.0))
    nav.start_mission(sim.state, [wp(i, c) for i, c in enumerate(corners)])
    sim.run(30.0, until=lambda e: e == MissionFinished())
    assert [e.seq for _, e in sim.timed(ItemReached)] == [0, 1, 2]
    previous = (0.0, 0.0, 2.0)
    for (t_reached, _), corner in zip(sim.timed(ItemReached), corners, strict=True):
        sp = [sp for t, sp in rows(sim) if t == t_reached][0]
        assert sp.r_G == corner and sp.v_G == (0.0, 0.0, 0.0)  # at rest at the corner
        u = [(c - p) / 3.0 for p, c in zip(previous, corner, strict=True)]
        beyond = max(
            sum((r - c) * ui for r, c, ui in zip(sp.r_G, corner, u, strict=True))
            for _, sp in rows(sim)
        )
        assert beyond <= 1e-9  # the reference never goes past a corner
        previous = corner


def test_closed_loop_mission_corner_overshoot_within_a_decimetre():
    """quad_x, flight gains, 1 kHz lockstep in-process: a 3 m square corner at 1 m/s."""
    corners = [(3.0, 0.0, 2.0), (3.0, -3.0, 2.0)]
    vehicle = Multirotor(QUAD, dt_s=0.001, r_G=(0.0, 0.0, 2.0), at_hover=True)
    nav = Navigator(HOME, NavParams(cruise_speed_m_s=1.0))
    nav.start_mission(vehicle.state(), [wp(i, c) for i, c in enumerate(corners)])
    track: list = []

    def react(s, events):
        track.append(s.r_G)
        return MissionFinished() in events

    log = fly(nav, vehicle, 15.0, react)
    assert log[-1][1] == MissionFinished()
    # the first corner: distance beyond it along the incoming leg (north), while the
    # vehicle is within 1.5 m of it (before the next leg has taken it away)
    near = [r for r in track if math.dist(r, corners[0]) < 1.5]
    overshoot = max(r[0] - corners[0][0] for r in near)
    assert overshoot <= 0.1, overshoot


# ------------------------------------------------------------------------------ closed loop
QUAD = load_airframe(ROOT / "params/airframes/quad_x.toml")
FLIGHT = load_gains(ROOT / "params/gains/flight.toml")


def fly(nav: Navigator, vehicle: Multirotor, max_s: float, react=None) -> list:
    """Close the loop at 1 kHz; react(state, events) may command nav, True stops."""
    ctl = FlightController(QUAD, FLIGHT)
    act = QUAD.actuator
    log = []
    for _ in range(int(round(max_s / ctl.attitude_period_s))):
        s = vehicle.state()
        out = nav.update(s)
        log.extend((s.t_s, e, s.r_G) for e in out.events)
        if react is not None and react(s, out.events):
            break
        f = ctl.step(s, out.setpoint).f
        vehicle.advance([act.command_for_thrust(x) for x in f], ctl.attitude_period_s)
    return log


def test_closed_loop_takeoff_then_mission_reaches_every_waypoint():
    points = {0: (3.0, 0.0, 2.5), 2: (3.0, 3.0, 3.5), 3: (0.0, 3.0, 2.5)}
    items = [
        wp(0, points[0], hold=1.0, radius=0.3),
        speed(1, 1.0),
        wp(2, points[2]),
        wp(3, points[3]),
    ]
    radius = {0: 0.3, 2: P.acceptance_radius_m, 3: P.acceptance_radius_m}
    nav = Navigator(HOME)
    vehicle = Multirotor(QUAD, dt_s=0.001)
    nav.takeoff(vehicle.state())

    def react(s, events):
        if TakeoffComplete() in events:
            assert abs(s.r_G[2] - P.takeoff_alt_m) <= P.acceptance_radius_m
            nav.start_mission(s, items)
        return MissionFinished() in events

    log = fly(nav, vehicle, 30.0, react)
    assert log[-1][1] == MissionFinished()
    reached = {e.seq: (t, r) for t, e, r in log if isinstance(e, ItemReached)}
    assert sorted(reached) == [0, 2, 3]
    for seq, (_, r) in reached.items():
        assert math.dist(r, points[seq]) <= radius[seq]
    t_leave = [t for t, e, _ in log if e == CurrentItem(2)][0]
    assert t_leave - reached[0][0] == pytest.approx(1.0, abs=0.002)
    # 1 m/s after DO_CHANGE_SPEED: 3.16 m from wp 0 to wp 2, 3.16 m to wp 3, each from rest
    # to rest with jerk 4 m/s^3 (+ 2 sqrt(v / j) = 1 s per segment) (+ settling)
    legs_s = 2 * (math.sqrt(10.0) + 2 * math.sqrt(1.0 / P.jerk_m_s3))
    assert legs_s - 0.002 <= reached[3][0] - t_leave <= legs_s + 1.0


def test_closed_loop_rtl_from_4_m_ends_landed_at_home():
    start = (2.4, -3.2, 2.5)  # 4 m from home
    vehicle = Multirotor(QUAD, dt_s=0.001, r_G=start, at_hover=True)
    nav = Navigator(HOME)
    nav.rtl(vehicle.state())
    phases = []

    def react(s, events):
        if not phases or phases[-1] != nav.phase:
            phases.append(nav.phase)
        return Landed() in events

    log = fly(nav, vehicle, 30.0, react)
    assert phases == ["climb", "return", "descend", "landed"]
    assert log[-1][1] == Landed() and vehicle.landed and nav.landed
    r = vehicle.state().r_G
    assert math.hypot(r[0], r[1]) <= 0.3 and r[2] == 0.0
