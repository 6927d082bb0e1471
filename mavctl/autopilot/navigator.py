"""Flight intents -> position setpoints: hold, take-off, land, return, go-to and missions.

The navigator plays the part of PX4's navigator + flight tasks: it turns what the ground
station asks for into the position command (rbar_G, vbar_G, psibar) that the FNTSMC position
loop tracks. It is pure logic: no I/O and no clock. Every call takes the vehicle state (and
so its vehicle time t_s); `update(state)` returns the setpoint for that instant and the
events that happened since the last call.

Frames: G = North-West-Up about home (home is the origin of G), heading psi about z_G from
x_G = North (MAVLink yaw = -psi, see mavctl.link.frames). Positions [m], speeds [m/s].

Motion primitive (`segment(t_s, start, end, speed_m_s)`, the one every activity uses)
    Every movement is one straight line segment from start to end, with speed_m_s its
    speed; the speed is limited so that its climb rate stays within `max_climb_speed_m_s`
    and its descent rate within `max_descent_speed_m_s` (speed_for). Two kinds, chosen by
    `jerk_limited` (MPC_AUTO_MODE):
    - jerk-limited (1, the default, as PX4): rbar moves along the line on a time-optimal
      profile (mavctl.autopilot.jerk_limited.PathProfile) with |vbar| <= speed, the
      acceleration within MPC_ACC_HOR horizontally and MPC_ACC_UP_MAX / MPC_ACC_DOWN_MAX
      vertically and the jerk within MPC_JERK_AUTO, and abar is fed forward; it starts and
      ends at rest. A waypoint is flown to a stop: no corner blending (PX4 blends corners
      inside the acceptance radius). Stopping keeps the reference on the straight lines
      between the waypoints, so it never overshoots a corner and never cuts one (a fence
      or an obstacle next to a corner stays clear), every item's reached event has the same
      meaning as before, and a segment stays one profile that helpers (orbit, rally RTL)
      compose; the cost is time: about 2 sqrt(v / j) per corner (1 s at 1 m/s, 4 m/s^3).
    - constant speed (0, the paper's HIL command, mavctl.core.trajectory): rbar moves at
      constant speed with vbar = speed * direction, then holds the end with vbar = 0 (abar
      = 0 throughout, vbar jumps at the corners). The HIL mission (mavctl hil) sets it.
    A target is *reached* when the segment's reference has arrived (rbar = end) AND the
    vehicle is within the acceptance radius of the end (3D distance).

Where a segment starts
    A command from outside (hold, takeoff, land, rtl, goto, start_mission) starts from the
    vehicle's position at that moment (the reference restarts with zero error); the steps
    inside an activity (the next mission item, the next RTL leg) start where the reference
    is, so the reference is continuous along a mission (a waypoint's segment starts at the
    previous waypoint).

Heading
    A command from outside captures the vehicle's current heading and holds it. Only an
    explicit yaw changes it: goto(psi_rad=...), or param4 [deg, MAVLink yaw, clockwise from
    North] of NAV_WAYPOINT, NAV_TAKEOFF, NAV_LOITER_UNLIM and NAV_LAND (NaN = keep; 0 means
    North). The heading setpoint turns towards a new heading along the shorter way at
    `yaw_rate_max_deg_s`. Reaching an item does not wait for the heading.
    Region of interest (set_roi, DO_SET_ROI_LOCATION; None / DO_SET_ROI_NONE clears it):
    while set, the heading points from the vehicle to the ROI's x, y in every activity but
    orbit (whose yaw behaviour rules), at the same slew rate; within 1 m of it horizontally
    the heading is kept. It stays set across commands until cleared (PX4 keeps it too).

Activities (`mode`)
    hold(state)               hold the current position and heading (PX4 Hold / Loiter).
    takeoff(state, alt_m)     vertical climb at takeoff_speed_m_s to alt_m above home
                              (default takeoff_alt_m; never descends: an altitude below the
                              current one is reached at once), TakeoffComplete, then hold.
    land(state, at_G)         if at_G is given, first fly at cruise speed (current altitude)
                              above it; then descend at land_speed_m_s to land_margin_m
                              *below* the ground (z = -margin), so that the vehicle really
                              touches down and stays pressed on the ground; Landed once the
                              vehicle has been below landed_alt_m with |v| < landed_speed_m_s
                              for landed_time_s; then the reference stays at z = -margin.
    rtl(state)                climb vertically to max(current z, rtl_return_alt_m) at the
                              climb limit, fly at cruise speed to above the destination,
                              land there. The destination (PX4's RTL_TYPE, `rtl_type`):
                              0 and 3 the nearest (horizontally, from where the return
                              leg starts) of home and the rally points `rally_G`; 1 the
                              nearest rally point, home only if there is none. Rally
                              points are landed on at ground level (flat ground at home
                              altitude, as every landing here).
    goto(state, target_G, speed_m_s, psi_rad)
                              one segment to target_G (default speed: the cruise speed),
                              TargetReached, then hold there (PX4 DO_REPOSITION).
    orbit(state, centre_G, radius_m, speed_m_s, clockwise, yaw)
                              PX4's Orbit: one segment to the nearest point of the circle
                              (turning to the yaw behaviour's heading on the way), then the
                              circle (nav_steps.Orbit: rbar on the circle, vbar tangent,
                              abar = v^2/R towards the centre, fed forward); speed clipped
                              to max_speed_m_s and sqrt(orbit_accel_max_m_s2 R). Never ends.
    set_roi(roi_G)            the region of interest (Heading, above).
    set_speed(speed_m_s)      the cruise speed (DO_CHANGE_SPEED); a cruise segment in
                              progress is re-timed from the next update on.
    start_mission(state, items, seq)
                              run the mission items from index seq (below); resets
                              the cruise speed to cruise_speed_m_s and the DO_JUMP counters.
    update(state)             NavOutput(setpoint, events). Before any command it starts a
                              hold, so its setpoint is always valid.

Mission items (MissionItem; positions via MissionItem.position_G(home))
    NAV_WAYPOINT          segment at cruise speed from the previous waypoint (or the current
                          position) to the item; reached within param2 [m] if > 0, else
                          acceptance_radius_m; ItemReached; then hold param1 [s]; next item.
    NAV_LOITER_TIME       as a waypoint with the default radius, staying param1 [s].
    NAV_LOITER_UNLIM      go there, ItemReached, stay until something else is commanded.
    NAV_TAKEOFF           vertical climb at takeoff speed, at the current horizontal
                          position, to the z of the item's position (any frame; x, y
                          unused; never descends); ItemReached + TakeoffComplete.
    NAV_LAND              fly above the item's x, y (a global frame with x = y = 0, or a
                          NaN, means the current position; z unused), then land as land();
                          ItemReached + Landed when landed, then the next item.
    NAV_RETURN_TO_LAUNCH  as rtl(); ItemReached + Landed when landed, then the next item.
    DO_CHANGE_SPEED       param2 = speed [m/s] (-1 or <= 0: no change; param1 speed type
                          2/3 = climb/descent speed: ignored), at once; next item.
    DO_SET_ROI_LOCATION   set_roi(the item's position) (not finite: skipped); DO_SET_ROI_NONE
                          set_roi(None); at once; next item.
    DO_JUMP               param1 = target seq (index), param2 = repeat count (-1 = forever): a
                          counter per jump item (reset by start_mission) counts the jumps
                          made; while it is below the repeat count the mission jumps to the
                          target, afterwards it goes on with the next item (as PX4: repeat
                          2 flies the loop 3 times).
    end of the mission    MissionFinished, then hold the last reference (PX4 loiters; after
                          a final NAV_LAND that is the pressed-on-the-ground reference).
    Other commands and items whose position is not finite are skipped (ItemSkipped). A DO
    loop without any NAV item between its jumps (e.g. DO_JUMP to itself, forever) is cut
    after MAX_ITEMS_PER_UPDATE items: the mission is then finished. `items[i]` is mission
    index i (CurrentItem and ItemReached carry item.seq, normally equal to i).

Events (frozen dataclasses, so that events of different kinds never compare equal; they and
the steps an activity is made of live in mavctl.autopilot.nav_steps)
    CurrentItem(seq)       the mission item in progress changed (at most one per update).
    ItemReached(seq)       a NAV item was reached: on arrival, before its hold time (PX4
                           reports waypoints after the hold); LOITER_UNLIM on arrival too.
    ItemSkipped(seq, reason)
    MissionFinished()      past the last item (once per mission run).
    TakeoffComplete()      takeoff() or NAV_TAKEOFF reached its altitude.
    TargetReached()        goto() reached its target.
    Landed()               a landing (land, rtl, NAV_LAND, NAV_RETURN_TO_LAUNCH) touched down.

Queries: `mode` (NavMode), `phase` (the current step: hold, climb, cruise, return,
approach, descend, loiter, orbit, landed), `landed` (a landing touched down and nothing was
commanded since), `vertical_phase` ("takeoff" while a takeoff climbs, "landing" while a
landing descends: EXTENDED_SYS_STATE's landed_state), `orbit_step` (circling), `orbit_circle`
(the orbit activity's circle, also on the way to it), `current_seq`,
`mission_finished`, `cruise_speed_m_s`, `heading(t_s)`.

For the service: call update() at least at the position-loop rate with the latest state
and feed its setpoint to the controller; events raised by a command (e.g. ItemSkipped) come
out of the next update. The navigator never arms or disarms: disarm on Landed (or once
`landed` has held for a while, PX4's COM_DISARM_LAND), since the landed reference keeps
pushing down. Commands while disarmed are accepted but meaningless; gate them outside.

Not implemented: arming/disarming (above); a land detector outside of landings; landing on
ground higher than home (Landed needs z < landed_alt_m: flat ground at home altitude, no
terrain); PX4's faster descent above MPC_LAND_ALT1/2, RTL_DESCEND_ALT, RTL_MIN_DIST and
RTL_LAND_DELAY (the descent is at land_speed_m_s from any height); corner blending (each
waypoint is flown to a stop, above) and braking from the vehicle's velocity when a command
from outside starts a segment (it starts at rest from the vehicle's position); heading
towards the next waypoint (MPC_YAW_MODE) and yaw acceptance (MIS_YAW_TMT); separate
horizontal/vertical acceptance (NAV_MC_ALT_RAD: one 3D radius here); geofence;
DO_SET_HOME; DO_REPOSITION's radius/loiter-direction fields; braking before a hold (hold
takes the position at the command, a fast vehicle overshoots it and comes back).
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, fields
from enum import StrEnum

from mavctl.autopilot.jerk_limited import JerkLimits, NoProfile, PathProfile
from mavctl.autopilot.mission_types import GLOBAL_FRAMES_AMSL, GLOBAL_FRAMES_RELATIVE, MissionItem
from mavctl.autopilot.nav_steps import (
    CurrentItem,
    Descend,
    Hold,
    ItemReached,
    ItemSkipped,
    Landed,
    MissionFinished,
    Move,
    NavEvent,
    NavOutput,
    Orbit,
    OrbitYaw,
    SmoothLeg,
    Step,
    TakeoffComplete,
    TargetReached,
    fixed,
    leg_reference,
)
from mavctl.core.so3 import heading_of
from mavctl.core.state import Setpoint, Vec3, VehicleState
from mavctl.core.trajectory import Leg
from mavctl.link.dialect import mavlink
from mavctl.link.frames import heading_g_from_yaw_ned
from mavctl.link.geodesy import Home
from mavctl.model.settings import RtlType

__all__ = [
    "CurrentItem",
    "ItemReached",
    "ItemSkipped",
    "Landed",
    "MissionFinished",
    "NavEvent",
    "NavMode",
    "NavOutput",
    "NavParams",
    "Navigator",
    "OrbitYaw",
    "TakeoffComplete",
    "TargetReached",
    "leg_reference",
    "rtl_destination",
]

MAX_ITEMS_PER_UPDATE = 1000  # items processed in one update before a DO loop is cut
_GLOBAL_FRAMES = GLOBAL_FRAMES_AMSL + GLOBAL_FRAMES_RELATIVE
_ZERO3: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class NavParams:
    """Navigator tuning (PX4 parameter of the same role in brackets)."""

    cruise_speed_m_s: float = 2.0  # default horizontal segment speed [MPC_XY_CRUISE]
    max_speed_m_s: float = 5.0  # upper bound for any requested speed [MPC_XY_VEL_MAX]
    max_climb_speed_m_s: float = 1.5  # climb-rate limit of segments, RTL climb [MPC_Z_V_AUTO_UP]
    max_descent_speed_m_s: float = 1.0  # descent-rate limit of segments [MPC_Z_V_AUTO_DN]
    takeoff_speed_m_s: float = 1.0  # take-off climb rate [MPC_TKO_SPEED]
    land_speed_m_s: float = 0.5  # landing descent rate [MPC_LAND_SPEED]
    takeoff_alt_m: float = 2.5  # default take-off altitude above home [MIS_TAKEOFF_ALT]
    rtl_return_alt_m: float = 5.0  # RTL climbs to max(current, this) above home [RTL_RETURN_ALT]
    acceptance_radius_m: float = 0.5  # default 3D acceptance radius [NAV_ACC_RAD]
    yaw_rate_max_deg_s: float = 45.0  # heading setpoint slew rate [MPC_YAWRAUTO_MAX]
    landed_alt_m: float = 0.1  # landed when z below this above home ... [LNDMC_ALT_MAX role]
    landed_speed_m_s: float = 0.25  # ... and |v| below this [LNDMC_Z_VEL_MAX role]
    landed_time_s: float = 1.0  # ... for this long [LNDMC_TRIG_TIME]
    land_margin_m: float = 0.5  # the landing reference ends this far below the ground [-]
    orbit_accel_max_m_s2: float = 2.0  # orbit: v^2 / R capped here [PX4 Orbit's acc. limit]
    jerk_limited: bool = True  # segments jerk-limited (else constant speed) [MPC_AUTO_MODE]
    acc_hor_m_s2: float = 3.0  # horizontal acceleration of segments [MPC_ACC_HOR]
    acc_up_m_s2: float = 4.0  # upward acceleration of segments [MPC_ACC_UP_MAX]
    acc_down_m_s2: float = 3.0  # downward acceleration of segments [MPC_ACC_DOWN_MAX]
    jerk_m_s3: float = 4.0  # jerk of segments [MPC_JERK_AUTO]

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool):
                continue
            # RTL_RETURN_ALT 0 (PX4's minimum, as the parameter allows): RTL does not climb
            lo_ok = value >= 0.0 if f.name == "rtl_return_alt_m" else value > 0.0
            if not (math.isfinite(value) and lo_ok):
                raise ValueError(f"NavParams.{f.name} must be finite and > 0, got {value}")


class NavMode(StrEnum):
    IDLE = "idle"  # no command yet
    HOLD = "hold"
    TAKEOFF = "takeoff"
    LAND = "land"
    RTL = "rtl"
    GOTO = "goto"
    MISSION = "mission"
    ORBIT = "orbit"


def _wrap(a: float) -> float:
    """Angle in (-pi, pi]."""
    a = math.fmod(a + math.pi, 2.0 * math.pi)
    a = a + 2.0 * math.pi if a <= 0.0 else a
    return a - math.pi


def _finite(v: Sequence[float]) -> bool:
    return all(math.isfinite(x) for x in v)


def _yaw_param(value: float) -> float | None:
    """Heading psi [rad] of a MAVLink yaw param [deg, clockwise from North]; NaN = None."""
    return heading_g_from_yaw_ned(math.radians(value)) if math.isfinite(value) else None


def rtl_destination(
    from_G: Vec3, home_G: Vec3, rally_G: Sequence[Vec3], rtl_type: int = RtlType.HOME_OR_RALLY
) -> Vec3:
    """Where RTL lands (PX4's RTL_TYPE, see `rtl` above): the horizontally nearest of the
    candidates to from_G [m, G]; ties go to home, then to the earlier rally point."""
    if rtl_type == RtlType.RALLY and rally_G:
        candidates = tuple(rally_G)
    else:
        candidates = (home_G, *rally_G)
    return min(candidates, key=lambda p: math.hypot(p[0] - from_G[0], p[1] - from_G[1]))


class Navigator:
    """Flight activities -> position setpoints for the FNTSMC position loop (module doc)."""

    def __init__(self, home: Home, params: NavParams | None = None) -> None:
        self.home = home
        self.home_G: Vec3 = _ZERO3  # RTL target (DO_SET_HOME); the origin of G by default
        self.rally_G: tuple[Vec3, ...] = ()  # rally points (RTL destinations) [m], G
        self.rtl_type: int = RtlType.HOME_OR_RALLY  # RTL_TYPE
        self.params = params or NavParams()
        self.mode = NavMode.IDLE
        self.cruise_speed_m_s = self.params.cruise_speed_m_s
        self._steps: deque[Step] = deque()
        self._step: Step | None = None
        self._leg: Leg | None = None
        self._retime = False
        self._psi_from = 0.0
        self._psi_to = 0.0
        self._psi_t0 = 0.0
        self._events: list[NavEvent] = []
        # mission
        self._items: tuple[MissionItem, ...] = ()
        self._index: int | None = None  # index of the item in progress
        self._next_index: int | None = None  # index to start from at the next update
        self._reported: int | None = None
        self._jumps: dict[int, int] = {}
        self.mission_finished = False
        self.roi_G: Vec3 | None = None  # region of interest (DO_SET_ROI_LOCATION), or None
        self.orbit_circle: Orbit | None = None  # the circle of the orbit activity (qgc)
        self.profile_failures = 0  # segments ruckig could not plan (flown at constant speed)

    # ------------------------------------------------------------------ queries
    @property
    def phase(self) -> str:
        """The current step: e.g. hold, climb, cruise, descend, landed (informational)."""
        if self._step is not None:
            return self._step.name
        return "idle" if self.mode is NavMode.IDLE else "starting"

    @property
    def landed(self) -> bool:
        """A landing has touched down (Landed) and nothing has been commanded since."""
        return self.phase == "landed"

    @property
    def current_seq(self) -> int | None:
        """seq of the mission item in progress (None outside missions / before the start)."""
        if self.mode is not NavMode.MISSION or self._index is None:
            return None
        return self._items[self._index].seq

    @property
    def vertical_phase(self) -> str:
        """ "takeoff" while a takeoff climbs (takeoff(), NAV_TAKEOFF), "landing" while a
        landing descends (land(), NAV_LAND, RTL's final descent), else "" (landed_state)."""
        step = self._step
        if isinstance(step, Descend):
            return "landing"
        if isinstance(step, Move) and any(isinstance(e, TakeoffComplete) for e in step.events):
            return "takeoff"
        return ""

    @property
    def orbit_step(self) -> Orbit | None:
        """The circle being flown (None: not orbiting, or still flying to the circle)."""
        return self._step if isinstance(self._step, Orbit) else None

    def heading(self, t_s: float) -> float:
        """The heading setpoint psibar [rad] at t_s (slewing towards the last target)."""
        d = _wrap(self._psi_to - self._psi_from)
        turned = math.radians(self.params.yaw_rate_max_deg_s) * max(0.0, t_s - self._psi_t0)
        if turned >= abs(d):
            return _wrap(self._psi_to)
        return _wrap(self._psi_from + math.copysign(turned, d))

    # ------------------------------------------------------------------ commands
    def hold(self, state: VehicleState) -> None:
        """Hold the current position and heading."""
        self._command(state, NavMode.HOLD, [Hold("hold")])

    loiter = hold

    def takeoff(self, state: VehicleState, alt_m: float | None = None) -> None:
        """Climb vertically at take-off speed to alt_m [m] above home, then hold."""
        alt = self.params.takeoff_alt_m if alt_m is None or not math.isfinite(alt_m) else alt_m
        self._command(state, NavMode.TAKEOFF, [self._takeoff_move(alt, ()), Hold("hold")])

    def land(self, state: VehicleState, at_G: Vec3 | None = None) -> None:
        """Land here, or above at_G (its x, y; z unused) after flying there at cruise speed."""
        self._command(state, NavMode.LAND, [*self._land_steps(at_G, ()), Hold("landed")])

    def rtl(self, state: VehicleState) -> None:
        """Climb to max(z, rtl_return_alt_m), fly to above home at cruise speed, land."""
        self._command(state, NavMode.RTL, [*self._rtl_steps(()), Hold("landed")])

    def goto(
        self,
        state: VehicleState,
        target_G: Vec3,
        speed_m_s: float | None = None,
        psi_rad: float | None = None,
    ) -> None:
        """Fly one segment (the segment primitive) to target_G, then hold there.

        speed_m_s: segment speed (None, NaN or <= 0: the cruise speed, following set_speed);
        psi_rad: heading psibar to turn to (G, None or NaN: keep the current heading).
        """
        if not _finite(target_G):
            raise ValueError(f"goto target must be finite, got {target_G}")
        speed = speed_m_s if speed_m_s is not None and speed_m_s > 0.0 else None
        psi = psi_rad if psi_rad is not None and math.isfinite(psi_rad) else None
        radius = self.params.acceptance_radius_m
        move = Move("cruise", fixed(target_G), speed, radius, psi, (TargetReached(),))
        self._command(state, NavMode.GOTO, [move, Hold("hold")])

    reposition = goto

    def orbit(
        self,
        state: VehicleState,
        centre_G: Vec3,
        radius_m: float,
        speed_m_s: float,
        clockwise: bool = True,
        yaw: OrbitYaw = OrbitYaw.FRONT_TO_CENTER,
    ) -> None:
        """PX4's Orbit: fly (one segment, cruise speed) to the nearest point of the circle
        about centre_G (its z: the circle's height), then circle it (nav_steps.Orbit).
        speed_m_s is clipped to max_speed_m_s and to sqrt(orbit_accel_max_m_s2 R)."""
        if not (_finite(centre_G) and math.isfinite(radius_m) and radius_m > 0.0):
            raise ValueError(f"orbit: centre {centre_G}, radius {radius_m}")
        p = self.params
        v = min(abs(speed_m_s), p.max_speed_m_s, math.sqrt(p.orbit_accel_max_m_s2 * radius_m))
        cx, cy, cz = centre_G
        dx, dy = state.r_G[0] - cx, state.r_G[1] - cy
        d = math.hypot(dx, dy)
        ux, uy = (dx / d, dy / d) if d > 1e-6 else (1.0, 0.0)  # at the centre: go north
        entry = (cx + radius_m * ux, cy + radius_m * uy, cz)
        circle = Orbit((cx, cy, cz), radius_m, v, clockwise, OrbitYaw(yaw))
        circle.theta0 = math.atan2(uy, ux)  # the entry point: turn there on the way
        psi = circle.psi_at(circle.t0_s)
        approach = Move("approach", fixed(entry), None, p.acceptance_radius_m, psi)
        self._command(state, NavMode.ORBIT, [approach, circle])
        self.orbit_circle = circle  # also while flying to it (DO_ORBIT's NaN = keep)

    def set_roi(self, roi_G: Vec3 | None) -> None:
        """Point the heading at roi_G (x, y) from now on (None: stop; DO_SET_ROI_NONE)."""
        if roi_G is not None and not _finite(roi_G):
            raise ValueError(f"ROI must be finite, got {roi_G}")
        self.roi_G = None if roi_G is None else tuple(map(float, roi_G))  # type: ignore[assignment]

    def set_speed(self, speed_m_s: float) -> bool:
        """Set the cruise speed [m/s] (clipped to max_speed_m_s); False if not > 0."""
        if not (math.isfinite(speed_m_s) and speed_m_s > 0.0):
            return False
        self.cruise_speed_m_s = min(float(speed_m_s), self.params.max_speed_m_s)
        self._retime = True
        return True

    def start_mission(
        self, state: VehicleState, items: Sequence[MissionItem], seq: int = 0
    ) -> None:
        """Run items from index seq; resets the cruise speed and the DO_JUMP counters."""
        self._command(state, NavMode.MISSION, [])
        self._items = tuple(items)
        self._next_index = max(0, int(seq))
        self._jumps = {}
        self.cruise_speed_m_s = self.params.cruise_speed_m_s

    # ------------------------------------------------------------------ update
    def update(self, state: VehicleState) -> NavOutput:
        """The setpoint at state.t_s and the events since the last update."""
        t = state.t_s
        if self.mode is NavMode.IDLE:
            self.hold(state)
        if self._next_index is not None:
            index, self._next_index = self._next_index, None
            self._advance_mission(state, index)
        if self._retime:
            self._retime = False
            step = self._step
            if step is not None and step.follows_cruise and self._leg is not None:
                if t < self._leg.t0_s + self._leg.duration_s:
                    r, v, a = leg_reference(self._leg, t)
                    end = self._leg.end
                    self._leg = self.segment(t, r, end, self.speed_for(r, end), v, a)
        for _ in range(MAX_ITEMS_PER_UPDATE):
            if self._step is None:
                if not self._steps:
                    if self.mode is NavMode.MISSION and self._index is not None:
                        self._advance_mission(state, self._index + 1)
                    if not self._steps:  # nothing left: hold the reference
                        self._steps.append(Hold("landed" if self._pressed() else "hold"))
                self._start(self._steps.popleft(), state)
            if not self._step.done(self._leg, state, self.params):  # type: ignore[arg-type]
                break
            self._events.extend(self._step.events)
            self._leg = self._step.leg_when_done(self._leg, t)  # type: ignore[arg-type]
            self._step = None
        else:  # a DO loop without NAV items: cut it
            self._finish_mission()
            self._steps.clear()
            self._start(Hold("hold"), state)
        if self.mode is NavMode.MISSION and self._index is not None:
            if self._index != self._reported:
                self._reported = self._index
                self._events.append(CurrentItem(self._items[self._index].seq))
        r, v, a = leg_reference(self._leg, t)  # type: ignore[arg-type]
        orbit = self.orbit_step
        if orbit is not None:  # (qgc) the circle's own reference, abar = -v^2/R inwards
            r, v, a = orbit.reference(t)
            self._track_heading(orbit.psi_at(t), t)
        elif self.roi_G is not None:
            self._track_heading(self._roi_heading(state), t)
        events, self._events = tuple(self._events), []
        return NavOutput(Setpoint(r_G=r, v_G=v, psi_rad=self.heading(t), a_G=a), events)

    # ------------------------------------------------------------------ internals
    def _command(self, state: VehicleState, mode: NavMode, steps: list[Step]) -> None:
        """A command from outside: new activity from the vehicle's position and heading."""
        self.mode = mode
        self._steps = deque(steps)
        self._step = None
        self._leg = None  # the next step starts from the vehicle's position
        self._retime = False
        self._next_index = None
        self._index = None
        self._reported = None
        self.mission_finished = False
        self.orbit_circle = None
        psi = heading_of(state.q_GB)
        self._psi_from = self._psi_to = psi
        self._psi_t0 = state.t_s

    def _track_heading(self, psi: float | None, t_s: float) -> None:
        """Turn towards a heading that moves (orbit, ROI) at the slew rate; once caught up
        the setpoint is the moving heading itself (None: keep the current target)."""
        if psi is None:
            return
        self._psi_from, self._psi_t0, self._psi_to = self.heading(t_s), t_s, psi

    _ROI_MIN_DIST_M = 1.0  # closer than this (horizontally) to the ROI: keep the heading

    def _roi_heading(self, state: VehicleState) -> float | None:
        """The heading from the vehicle to the ROI (None: too close to tell)."""
        assert self.roi_G is not None
        dx, dy = self.roi_G[0] - state.r_G[0], self.roi_G[1] - state.r_G[1]
        if math.hypot(dx, dy) < self._ROI_MIN_DIST_M:
            return None
        return math.atan2(dy, dx)

    def _pressed(self) -> bool:
        """The reference is held below the ground: a landing has touched down."""
        return self._leg is not None and self._leg.end[2] < 0.0 and self._leg.speed_m_s == 0.0

    def _reference(self, state: VehicleState) -> Vec3:
        if self._leg is None:
            return tuple(map(float, state.r_G))  # type: ignore[return-value]
        return leg_reference(self._leg, state.t_s)[0]

    def speed_for(self, start: Vec3, end: Vec3, speed: float | None = None) -> float:
        """Segment speed: requested (or cruise), clipped, climb/descent rates limited."""
        p = self.params
        s = min(self.cruise_speed_m_s if speed is None else speed, p.max_speed_m_s)
        d = math.dist(start, end)
        dz = end[2] - start[2]
        if d > 0.0 and dz != 0.0:
            vz_max = p.max_climb_speed_m_s if dz > 0 else p.max_descent_speed_m_s
            s = min(s, vz_max * d / abs(dz))
        return s

    def segment(
        self,
        t_s: float,
        start: Vec3,
        end: Vec3,
        speed_m_s: float,
        v0_G: Vec3 = _ZERO3,
        a0_G: Vec3 = _ZERO3,
    ) -> Leg | SmoothLeg:
        """The segment primitive: from t_s, start -> end with speed limit speed_m_s [m/s]
        (module doc); v0_G, a0_G: the reference's state at start (a re-timed segment;
        projected on the line; a constant-speed segment ignores them)."""
        p = self.params
        if not p.jerk_limited or speed_m_s <= 0.0 or start == end:
            return Leg(t_s, start, end, speed_m_s)
        limits = JerkLimits(speed_m_s, p.acc_hor_m_s2, p.acc_up_m_s2, p.acc_down_m_s2, p.jerk_m_s3)
        try:
            return SmoothLeg(PathProfile(t_s, start, end, limits, v0_G, a0_G), speed_m_s)
        except NoProfile:  # ~1e11 m or more (a bad item): any finite length flies at speed
            self.profile_failures += 1
            return Leg(t_s, start, end, speed_m_s)

    def _start(self, step: Step, state: VehicleState) -> None:
        t = state.t_s
        self._leg = step.leg(self, t, self._reference(state))
        if step.psi_rad is not None:
            self._psi_from, self._psi_to, self._psi_t0 = self.heading(t), step.psi_rad, t
        self._step = step

    # activity building blocks (shared by the commands and the mission items)
    def _takeoff_move(
        self, alt_m: float, events: tuple[NavEvent, ...], psi: float | None = None
    ) -> Move:
        def target(s: Vec3) -> Vec3:
            return (s[0], s[1], max(alt_m, s[2]))

        p = self.params
        events = (*events, TakeoffComplete())
        return Move("climb", target, p.takeoff_speed_m_s, p.acceptance_radius_m, psi, events)

    def _land_steps(
        self, at_G: Vec3 | None, events: tuple[NavEvent, ...], psi: float | None = None
    ) -> list[Step]:
        steps: list[Step] = []
        if at_G is not None or psi is not None:
            x, y = (at_G[0], at_G[1]) if at_G is not None else (math.nan, math.nan)

            def above(s: Vec3) -> Vec3:
                return (x, y, s[2]) if math.isfinite(x + y) else s

            steps.append(Move("approach", above, None, self.params.acceptance_radius_m, psi))
        steps.append(Descend(events=(*events, Landed())))
        return steps

    def _rtl_steps(self, events: tuple[NavEvent, ...]) -> list[Step]:
        p = self.params

        def climb(s: Vec3) -> Vec3:
            return (s[0], s[1], max(s[2], p.rtl_return_alt_m))

        def home(s: Vec3) -> Vec3:  # the destination is chosen when the return leg begins
            hx, hy, _ = rtl_destination(s, self.home_G, self.rally_G, self.rtl_type)
            return (hx, hy, s[2])

        return [
            Move("climb", climb, p.max_climb_speed_m_s, p.acceptance_radius_m),
            Move("return", home, None, p.acceptance_radius_m),
            Descend(events=(*events, Landed())),
        ]

    # mission
    def _finish_mission(self) -> None:
        if not self.mission_finished:
            self.mission_finished = True
            self._events.append(MissionFinished())

    def _advance_mission(self, state: VehicleState, index: int) -> None:
        """Queue the steps of the first NAV item from index on (DO items act at once)."""
        items = self._items
        for _ in range(MAX_ITEMS_PER_UPDATE):
            if index >= len(items):
                self._finish_mission()
                return
            item = items[index]
            do = self._DO_ITEMS.get(item.command)
            if do is not None:
                index = do(self, item, index)
                continue
            steps = self._item_steps(item)
            if steps is None:
                index += 1
                continue
            self._index = index
            self._steps.extend(steps)
            return
        # a DO loop: leave it to update's guard by queuing nothing more
        self._index = None
        self._finish_mission()

    # DO items: act at once, return the index of the next item
    def _do_change_speed(self, item: MissionItem, index: int) -> int:
        if int(item.param1) not in (2, 3):  # speed types 2/3 (climb/descent): ignored
            self.set_speed(item.param2)
        return index + 1

    def _do_jump(self, item: MissionItem, index: int) -> int:
        target, repeat = int(item.param1), int(item.param2)
        if not 0 <= target < len(self._items):
            self._events.append(ItemSkipped(item.seq, f"DO_JUMP target {target}"))
            return index + 1
        done = self._jumps.get(index, 0)
        if repeat < 0 or done < repeat:
            self._jumps[index] = done + 1
            return target
        return index + 1

    def _do_set_roi(self, item: MissionItem, index: int) -> int:
        """DO_SET_ROI_LOCATION (its position; not finite: skipped) / DO_SET_ROI_NONE."""
        if item.command == mavlink.MAV_CMD_DO_SET_ROI_NONE:
            self.set_roi(None)
        elif (pos := self._positioned(item)) is not None:
            self.set_roi(pos)
        return index + 1

    _DO_ITEMS = {
        mavlink.MAV_CMD_DO_CHANGE_SPEED: _do_change_speed,
        mavlink.MAV_CMD_DO_JUMP: _do_jump,
        mavlink.MAV_CMD_DO_SET_ROI_LOCATION: _do_set_roi,  # qgc
        mavlink.MAV_CMD_DO_SET_ROI_NONE: _do_set_roi,  # qgc
    }

    # NAV items: the steps that fly them (None: skipped, with ItemSkipped)
    def _item_steps(self, item: MissionItem) -> list[Step] | None:
        build = self._NAV_ITEMS.get(item.command)
        if build is None:
            self._events.append(ItemSkipped(item.seq, f"command {item.command} not supported"))
            return None
        return build(self, item, (ItemReached(item.seq),))

    def _rtl_item(self, item: MissionItem, reached: tuple[NavEvent, ...]) -> list[Step]:
        return self._rtl_steps(reached)

    def _land_item(self, item: MissionItem, reached: tuple[NavEvent, ...]) -> list[Step]:
        at: Vec3 | None = item.position_G(self.home)
        if item.frame in _GLOBAL_FRAMES and item.x == 0 and item.y == 0:
            at = None
        if at is not None and not math.isfinite(at[0] + at[1]):
            at = None
        return self._land_steps(at, reached, _yaw_param(item.param4))

    def _takeoff_item(self, item: MissionItem, reached: tuple[NavEvent, ...]) -> list[Step]:
        z = item.position_G(self.home)[2]
        alt = z if math.isfinite(z) else self.params.takeoff_alt_m
        return [self._takeoff_move(alt, reached, _yaw_param(item.param4))]

    def _positioned(self, item: MissionItem) -> Vec3 | None:
        """The item's position, or None (with ItemSkipped) if it is not finite."""
        pos = item.position_G(self.home)
        if not _finite(pos):
            self._events.append(ItemSkipped(item.seq, "position not finite"))
            return None
        return pos

    def _waypoint_item(self, item: MissionItem, reached: tuple[NavEvent, ...]):
        pos = self._positioned(item)
        if pos is None:
            return None
        radius = item.param2 if item.param2 > 0.0 else self.params.acceptance_radius_m
        hold = item.param1 if item.param1 > 0.0 else 0.0
        move = Move("cruise", fixed(pos), None, radius, _yaw_param(item.param4), reached)
        return [move, Hold("hold", hold)]

    def _loiter_time_item(self, item: MissionItem, reached: tuple[NavEvent, ...]):
        pos = self._positioned(item)
        if pos is None:
            return None
        hold = item.param1 if item.param1 > 0.0 else 0.0
        move = Move("cruise", fixed(pos), None, self.params.acceptance_radius_m, None, reached)
        return [move, Hold("loiter", hold)]

    def _loiter_unlim_item(self, item: MissionItem, reached: tuple[NavEvent, ...]):
        pos = self._positioned(item)
        if pos is None:
            return None
        radius, psi = self.params.acceptance_radius_m, _yaw_param(item.param4)
        return [Move("cruise", fixed(pos), None, radius, psi, reached), Hold("loiter")]

    _NAV_ITEMS = {
        mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: _rtl_item,
        mavlink.MAV_CMD_NAV_LAND: _land_item,
        mavlink.MAV_CMD_NAV_TAKEOFF: _takeoff_item,
        mavlink.MAV_CMD_NAV_WAYPOINT: _waypoint_item,
        mavlink.MAV_CMD_NAV_LOITER_TIME: _loiter_time_item,
        mavlink.MAV_CMD_NAV_LOITER_UNLIM: _loiter_unlim_item,
    }
