"""The service settings: what the autopilot does besides the two laws (speeds, heights,
failsafes, the fence), as a typed record.

Each field is one MAVLink parameter under PX4's name and in PX4's encoding (the schema,
:mod:`mavctl.model.schema`, has the table: unit, range, description); the enums carry PX4's
integer values. Read from a service file by :func:`mavctl.model.loader.load_service_settings`,
written by :func:`mavctl.model.writer.save_service_settings`.

Enum values are PX4's: COM_OBL_ACT 0 land, 1 hold, 2 return (PX4 also has -1 disabled,
3 terminate, 4 lockdown: not offered); NAV_DLL_ACT 0 disabled, 1 hold, 2 return, 3 land
(PX4's 5 terminate, 6 lockdown not offered); GF_ACTION 0 none, 1 warning, 2 hold, 3 return,
5 land (PX4's 4 terminate not offered); COM_LOW_BAT_ACT 0 warning, 2 land at critical,
3 RTL at critical and land at emergency (PX4's current set; its old 1 "return" is gone).
Defaults differ from PX4 where a small simulated or lab vehicle needs it (speeds, altitudes,
radius, fence on) and COM_OBL_ACT defaults to RTL (PX4: land): home, the local origin, is
always known here, and every failsafe of this service defaults to a return so one rule
covers them all (COM_LOW_BAT_ACT too: 3, where PX4's 0 only warns). BAT_N_CELLS,
BAT_V_CHARGED and BAT_V_EMPTY default to the airframes' pack (3S LiPo, 4.2 V / 3.3 V per
cell; PX4: 0 cells, 4.05 V, 3.6 V), so that QGC's Power page shows a configured battery;
the thresholds are PX4's.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum

__all__ = [
    "AutoMode",
    "FenceAction",
    "LinkLossAction",
    "LowBatteryAction",
    "OffboardLossAction",
    "RtlType",
    "ServiceSettings",
]


class OffboardLossAction(IntEnum):
    """COM_OBL_ACT, PX4's values (PX4's -1 disabled, 3 terminate, 4 lockdown not offered)."""

    LAND = 0
    HOLD = 1
    RTL = 2


class LinkLossAction(IntEnum):
    """NAV_DLL_ACT, PX4's values (PX4's 5 terminate, 6 lockdown not offered)."""

    DISABLED = 0
    HOLD = 1
    RTL = 2
    LAND = 3


class FenceAction(IntEnum):
    """GF_ACTION, PX4's values (PX4's 4 terminate not offered)."""

    NONE = 0
    WARN = 1
    HOLD = 2
    RTL = 3
    LAND = 5


# --- fence slice (issue 15): RTL_TYPE
class RtlType(IntEnum):
    """RTL_TYPE, PX4's values. There is no mission landing pattern (DO_LAND_START) here, so
    3 (closest of home, mission landing, rally point) flies as 0; PX4's 2 (follow the
    mission path) is not offered."""

    HOME_OR_RALLY = 0  # closest of home and the rally points (PX4's default)
    RALLY = 1  # closest rally point; home only when there is none
    CLOSEST = 3  # closest safe destination (here: as 0)


class LowBatteryAction(IntEnum):
    """COM_LOW_BAT_ACT, PX4's values (PX4 dropped its old 1, return at critical)."""

    WARNING = 0
    LAND = 2  # land at critical
    RTL = 3  # return at critical, land at emergency


class AutoMode(IntEnum):
    """MPC_AUTO_MODE, PX4's values (v1.10-1.11; later PX4 always flies jerk-limited): the
    navigator's segments (mavctl.autopilot.navigator)."""

    LINE = 0  # constant-speed line tracking: the paper's HIL command, vbar steps at corners
    JERK_LIMITED = 1  # jerk-limited trajectories, stopping at each waypoint


@dataclass(frozen=True)
class ServiceSettings:
    """The service's settings (the defaults are the schema's). Units are in the field names;
    heights are above home, distances from home; a negative disarm delay turns it off; a
    zero fence distance turns that fence off."""

    cruise_speed_m_s: float = 2.0  # MPC_XY_CRUISE
    takeoff_speed_m_s: float = 1.0  # MPC_TKO_SPEED
    land_speed_m_s: float = 0.5  # MPC_LAND_SPEED
    takeoff_alt_m: float = 2.5  # MIS_TAKEOFF_ALT
    rtl_return_alt_m: float = 5.0  # RTL_RETURN_ALT
    acceptance_radius_m: float = 0.5  # NAV_ACC_RAD
    disarm_land_delay_s: float = 2.0  # COM_DISARM_LAND
    disarm_preflight_s: float = 10.0  # COM_DISARM_PRFLT
    offboard_loss_timeout_s: float = 1.0  # COM_OF_LOSS_T
    offboard_loss_action: OffboardLossAction = OffboardLossAction.RTL  # COM_OBL_ACT
    gcs_loss_timeout_s: int = 10  # COM_DL_LOSS_T (INT32 in PX4)
    gcs_loss_action: LinkLossAction = LinkLossAction.RTL  # NAV_DLL_ACT
    fence_max_hor_dist_m: float = 100.0  # GF_MAX_HOR_DIST
    fence_max_ver_dist_m: float = 50.0  # GF_MAX_VER_DIST
    fence_action: FenceAction = FenceAction.RTL  # GF_ACTION
    # --- fence slice (issue 15)
    rtl_type: RtlType = RtlType.HOME_OR_RALLY  # RTL_TYPE
    # battery slice
    bat_v_charged_V: float = 4.2  # BAT_V_CHARGED, per cell
    bat_v_empty_V: float = 3.3  # BAT_V_EMPTY, per cell
    bat_n_cells: int = 3  # BAT_N_CELLS
    bat_low_thr: float = 0.15  # BAT_LOW_THR, remaining fraction
    bat_crit_thr: float = 0.07  # BAT_CRIT_THR
    bat_emergency_thr: float = 0.05  # BAT_EMERGEN_THR
    low_battery_action: LowBatteryAction = LowBatteryAction.RTL  # COM_LOW_BAT_ACT
    # --- qgc
    max_speed_m_s: float = 5.0  # MPC_XY_VEL_MAX (PX4: 12; a small lab vehicle)
    # smooth: jerk-limited segments and offboard jumps (PX4's defaults except the vertical
    # speeds, the navigator's own: PX4 3 and 1.5 m/s)
    auto_mode: AutoMode = AutoMode.JERK_LIMITED  # MPC_AUTO_MODE
    acc_hor_m_s2: float = 3.0  # MPC_ACC_HOR
    acc_up_m_s2: float = 4.0  # MPC_ACC_UP_MAX
    acc_down_m_s2: float = 3.0  # MPC_ACC_DOWN_MAX
    jerk_auto_m_s3: float = 4.0  # MPC_JERK_AUTO
    climb_speed_m_s: float = 1.5  # MPC_Z_V_AUTO_UP
    descent_speed_m_s: float = 1.0  # MPC_Z_V_AUTO_DN
