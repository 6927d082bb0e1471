"""The commander's failsafes: which condition holds, and which mode it asks for.

Each check is a small method of `Failsafes` that remembers only what it must (the GCS
heartbeat time, the latched "lost" and "breached" flags) and returns a `FailsafeAction`
(the mode to switch to, None = warn only, and why) or None when nothing is to be done.
The commander runs them in `CHECKS` order and applies each action before the next check
looks at the mode (an offboard loss that starts RTL exempts the geofence check).

- offboard setpoint stream lost for COM_OF_LOSS_T -> COM_OBL_ACT (hold, land, RTL);
- GCS HEARTBEAT lost for COM_DL_LOSS_T (after one was seen), while flying -> NAV_DLL_ACT;
- geofence: horizontal distance from home > GF_MAX_HOR_DIST or altitude > GF_MAX_VER_DIST
  (0 = off), or a breach of the uploaded fence plan's areas (mavctl.autopilot.geofence:
  outside every inclusion area, or inside an exclusion area) -> GF_ACTION, once per breach
  (again after the vehicle is back inside, by FENCE_REARM_M from the plan's areas). The
  STATUSTEXT names the limit or the area: "Failsafe: geofence outside inclusion,
  AUTO.RTL", "Failsafe: geofence in exclusion 4, AUTO.LOITER" (4: the area's first plan
  item); GF_ACTION warning: "geofence ...: no action";
- battery (PX4's, commander's battery_failsafe): the vehicle's BATTERY_STATUS remaining
  below BAT_LOW_THR, BAT_CRIT_THR, BAT_EMERGEN_THR is the level low, critical, emergency;
  each level acts once when first reached (`BATTERY_ACTIONS`, PX4's STATUSTEXTs) and the
  level never falls back in the air (a voltage-based remaining recovers as the load drops:
  no second warning); above low on the ground (a fresh pack) it resets. No remaining
  (None: not estimated, a bench supply, an out-of-range value) is no level. A mode change
  only in the air and not into a mode already on its way down (RTL or Land for RTL, Land
  for Land).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from mavctl.autopilot.geofence import FenceArea, fence_breach, fence_clearance
from mavctl.autopilot.px4_modes import Mode
from mavctl.core.state import Vec3
from mavctl.model.settings import (
    FenceAction,
    LinkLossAction,
    LowBatteryAction,
    OffboardLossAction,
)

OFFBOARD_LOSS_MODE = {
    OffboardLossAction.LAND: Mode.AUTO_LAND,
    OffboardLossAction.HOLD: Mode.AUTO_LOITER,
    OffboardLossAction.RTL: Mode.AUTO_RTL,
}
LINK_LOSS_MODE = {
    LinkLossAction.DISABLED: None,
    LinkLossAction.HOLD: Mode.AUTO_LOITER,
    LinkLossAction.RTL: Mode.AUTO_RTL,
    LinkLossAction.LAND: Mode.AUTO_LAND,
}
FENCE_MODE = {
    FenceAction.NONE: None,
    FenceAction.WARN: None,
    FenceAction.HOLD: Mode.AUTO_LOITER,
    FenceAction.RTL: Mode.AUTO_RTL,
    FenceAction.LAND: Mode.AUTO_LAND,
}
FENCE_EXEMPT = (Mode.AUTO_RTL, Mode.AUTO_LAND)  # already on the way down or home
FENCE_REARM_M = 1.0  # back inside the plan's areas by this much re-arms the fence [m]

# battery slice: level (1 low, 2 critical, 3 emergency) by COM_LOW_BAT_ACT -> the mode
# (None: warn only) and PX4's STATUSTEXT (commander's battery_failsafe)
_LOW_TEXT = "Low battery level! Return advised"
BATTERY_ACTIONS: dict[tuple[LowBatteryAction, int], tuple[Mode | None, str]] = {
    (LowBatteryAction.WARNING, 1): (None, _LOW_TEXT),
    (LowBatteryAction.WARNING, 2): (None, "Critical battery level!, landing advised"),
    (LowBatteryAction.WARNING, 3): (None, "Dangerous battery level!, please land!"),
    (LowBatteryAction.LAND, 1): (None, _LOW_TEXT),
    (LowBatteryAction.LAND, 2): (Mode.AUTO_LAND, "Critical battery level!, landing"),
    (LowBatteryAction.LAND, 3): (Mode.AUTO_LAND, "Dangerous battery level!, landing"),
    (LowBatteryAction.RTL, 1): (None, _LOW_TEXT),
    (LowBatteryAction.RTL, 2): (Mode.AUTO_RTL, "Critical battery level!, executing RTL"),
    (LowBatteryAction.RTL, 3): (Mode.AUTO_LAND, "Dangerous battery level!, landing"),
}
BATTERY_EXEMPT = {Mode.AUTO_RTL: FENCE_EXEMPT, Mode.AUTO_LAND: (Mode.AUTO_LAND,)}


class FailsafeAction(NamedTuple):
    mode: Mode | None  # None: warn only
    why: str  # for the STATUSTEXT
    text: str = ""  # set: the whole STATUSTEXT as PX4 words it (CRITICAL), not built from why


class FailsafeInputs(NamedTuple):
    """What the checks look at, read from the commander just before each check."""

    mode: Mode
    offboard_wall_s: float | None  # wall time of the last offboard setpoint [s]
    r_G: Vec3  # position about home [m], G
    on_ground: bool
    now_wall: float  # [s]
    fence_areas: tuple[FenceArea, ...] = ()  # the fence plan's areas, G
    battery_remaining: float | None = None  # the vehicle's state of charge [0, 1], None unknown


def battery_level(remaining: float | None, s) -> int:
    """0 none, 1 low, 2 critical, 3 emergency: remaining below BAT_LOW_THR, BAT_CRIT_THR,
    BAT_EMERGEN_THR (None: unknown, level 0)."""
    if remaining is None:
        return 0
    limits = (s.bat_low_thr, s.bat_crit_thr, s.bat_emergency_thr)
    return sum(remaining < thr for thr in limits)


def fence_violated(
    r_G: Vec3, max_hor_m: float, max_ver_m: float, areas: tuple[FenceArea, ...] = ()
) -> str:
    """Why the geofence is violated ('' if not); a limit of 0 is off; areas: the fence
    plan's (mavctl.autopilot.geofence, PX4's inclusion/exclusion rule)."""
    horizontal = math.hypot(r_G[0], r_G[1])
    if max_hor_m > 0 and horizontal > max_hor_m:
        return f"{horizontal:.0f} m from home"
    if max_ver_m > 0 and r_G[2] > max_ver_m:
        return f"altitude {r_G[2]:.0f} m"
    return fence_breach(areas, r_G)


@dataclass
class Failsafes:
    """Failsafe state of one vehicle; `s` in the checks is the service settings."""

    gcs_hb_wall: float | None = None  # wall time of the last GCS HEARTBEAT [s]
    gcs_lost: bool = False
    fence_breached: bool = False
    battery_level: int = 0  # the highest level acted on (0 none .. 3 emergency)

    @property
    def critical(self) -> bool:
        """A failsafe condition holds (HEARTBEAT reports MAV_STATE_CRITICAL)."""
        return self.gcs_lost or self.fence_breached or self.battery_level >= 2

    def gcs_heartbeat(self, now_wall: float) -> bool:
        """A GCS HEARTBEAT arrived; True if it ends a link loss."""
        self.gcs_hb_wall = now_wall
        regained, self.gcs_lost = self.gcs_lost, False
        return regained

    def offboard(self, x: FailsafeInputs, s) -> FailsafeAction | None:
        if x.mode is Mode.OFFBOARD and (
            x.offboard_wall_s is None or x.now_wall - x.offboard_wall_s > s.offboard_loss_timeout_s
        ):
            return FailsafeAction(OFFBOARD_LOSS_MODE[s.offboard_loss_action], "offboard lost")
        return None

    def gcs_link(self, x: FailsafeInputs, s) -> FailsafeAction | None:
        if (
            self.gcs_hb_wall is not None
            and not self.gcs_lost
            and x.now_wall - self.gcs_hb_wall > s.gcs_loss_timeout_s
        ):
            self.gcs_lost = True
            if not x.on_ground:
                return FailsafeAction(LINK_LOSS_MODE[s.gcs_loss_action], "GCS lost")
        return None

    def fence(self, x: FailsafeInputs, s) -> FailsafeAction | None:
        why = fence_violated(x.r_G, s.fence_max_hor_dist_m, s.fence_max_ver_dist_m, x.fence_areas)
        if why and not self.fence_breached and x.mode not in FENCE_EXEMPT:
            self.fence_breached = True
            return FailsafeAction(FENCE_MODE[s.fence_action], f"geofence {why}")
        if not why and fence_clearance(x.fence_areas, x.r_G) > FENCE_REARM_M:
            self.fence_breached = False
        return None

    def battery(self, x: FailsafeInputs, s) -> FailsafeAction | None:
        level = battery_level(x.battery_remaining, s)
        if x.battery_remaining is not None and level == 0 and x.on_ground:
            self.battery_level = 0  # above low on the ground: a fresh pack
        if level <= self.battery_level:
            return None
        self.battery_level = level
        mode, text = BATTERY_ACTIONS[(s.low_battery_action, level)]
        if mode is not None and (x.on_ground or x.mode in BATTERY_EXEMPT[mode]):
            mode = None
        return FailsafeAction(mode, "battery", text)

    CHECKS = (offboard, gcs_link, fence, battery)  # in this order
