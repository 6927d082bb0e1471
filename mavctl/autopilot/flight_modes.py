"""The commander's flight modes as objects, one per PX4 mode, chosen from `FLIGHT_MODES`.

Every mode answers the same small questions (PX4's navigator keeps one object per mode in
the same way):
    refusal(ap, now_wall)    why the mode cannot be entered now ('' = it can);
    enter(ap, state)         start its activity in the navigator (on a mode change);
    on_arm(ap, state)        start its activity when the vehicle arms in this mode;
    setpoint(ap, state)      the position setpoint to fly and the navigator events;
and carries two flags the commander reads instead of listing modes:
    lands                    the mode ends on the ground: disarm COM_DISARM_LAND after it;
    landed_state(ap, state)  MAV_LANDED_STATE while airborne in this mode.

`ap` is the commander (mavctl.autopilot.commander.Autopilot): its navigator `nav`, its
mission store `missions`, `armed` and the offboard target.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mavctl.autopilot.navigator import NavEvent
from mavctl.autopilot.px4_modes import Mode
from mavctl.core.state import Setpoint, VehicleState
from mavctl.link.dialect import mavlink

if TYPE_CHECKING:
    from mavctl.autopilot.commander import Autopilot


class FlightMode:
    """A mode flown by the navigator; subclasses override what differs."""

    lands = False

    def refusal(self, ap: Autopilot, now_wall: float) -> str:
        return ""

    def enter(self, ap: Autopilot, state: VehicleState) -> None:
        ap.nav.hold(state)

    def on_arm(self, ap: Autopilot, state: VehicleState) -> None:
        ap.nav.hold(state)

    def setpoint(self, ap: Autopilot, state: VehicleState) -> tuple[Setpoint, tuple[NavEvent, ...]]:
        nav = ap.nav.update(state)
        return nav.setpoint, nav.events

    def landed_state(self, ap: Autopilot, state: VehicleState) -> int:
        return mavlink.MAV_LANDED_STATE_IN_AIR


class Hold(FlightMode):
    """AUTO_LOITER and POSCTL (no sticks here): hold the position and heading."""


class Takeoff(FlightMode):
    """AUTO_TAKEOFF; entered disarmed (NAV_TAKEOFF, as PX4) it climbs once armed, to the
    altitude NAV_TAKEOFF asked for (`ap.takeoff_alt_m`; None: MIS_TAKEOFF_ALT)."""

    def enter(self, ap, state):  # a mode switch (DO_SET_MODE): PX4's MIS_TAKEOFF_ALT
        ap.takeoff_alt_m = None
        ap.nav.takeoff(state)

    def on_arm(self, ap, state):
        ap.nav.takeoff(state, ap.takeoff_alt_m)

    def landed_state(self, ap, state):
        return mavlink.MAV_LANDED_STATE_TAKEOFF


class Land(FlightMode):
    lands = True

    def enter(self, ap, state):
        ap.nav.land(state)

    def landed_state(self, ap, state):
        return mavlink.MAV_LANDED_STATE_LANDING


def _phase_landed_state(self, ap: Autopilot, state: VehicleState) -> int:
    """TAKEOFF while the navigator's takeoff climbs, LANDING while its landing descends
    (RTL's final descent, a mission's NAV_TAKEOFF / NAV_LAND / NAV_RETURN_TO_LAUNCH), else
    IN_AIR (PX4's land detector reports the same phases)."""
    phase = ap.nav.vertical_phase
    return _PHASE_LANDED_STATE.get(phase, mavlink.MAV_LANDED_STATE_IN_AIR)


_PHASE_LANDED_STATE = {
    "takeoff": mavlink.MAV_LANDED_STATE_TAKEOFF,
    "landing": mavlink.MAV_LANDED_STATE_LANDING,
}


class ReturnToLaunch(FlightMode):
    lands = True

    def enter(self, ap, state):
        ap.nav.rtl(state)

    landed_state = _phase_landed_state


class Mission(FlightMode):
    lands = True

    def refusal(self, ap, now_wall):
        return "" if ap.missions.items else "Mission refused: no mission uploaded"

    def enter(self, ap, state):
        if ap.armed:
            ap.start_mission(state)

    def on_arm(self, ap, state):
        ap.start_mission(state)

    landed_state = _phase_landed_state


class Offboard(FlightMode):
    """The setpoint stream of SET_POSITION_TARGET_* (mavctl.autopilot.offboard)."""

    def refusal(self, ap, now_wall):
        if not ap.offboard_alive(now_wall):
            return "Offboard refused: no setpoint stream"
        return ""

    def enter(self, ap, state):
        ap.jump_smoother.reset()  # the stream is the activity, from the vehicle's state

    def on_arm(self, ap, state):
        ap.jump_smoother.reset()

    def setpoint(self, ap, state):
        if ap.offboard is None:  # no stream yet: the failsafe switches away at once
            return super().setpoint(ap, state)
        return ap.jump_smoother.follow(ap.offboard, state, ap.offboard_limits()), ()


class OrbitMode(FlightMode):
    """PX4's Orbit: entered by DO_ORBIT only (it carries the circle), not by a mode switch."""

    def refusal(self, ap, now_wall):
        return "Orbit: send DO_ORBIT"


FLIGHT_MODES: dict[Mode, FlightMode] = {
    Mode.POSCTL: Hold(),
    Mode.OFFBOARD: Offboard(),
    Mode.AUTO_TAKEOFF: Takeoff(),
    Mode.AUTO_LOITER: Hold(),
    Mode.AUTO_MISSION: Mission(),
    Mode.AUTO_RTL: ReturnToLaunch(),
    Mode.AUTO_LAND: Land(),
    Mode.ORBIT: OrbitMode(),
}
