"""PX4's flight modes as ground stations see them: HEARTBEAT.custom_mode and base_mode.

PX4 packs its mode into custom_mode as main_mode << 16 | sub_mode << 24 and sets
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED in base_mode; QGroundControl, MAVProxy and MAVSDK decode
mode names from that. Only the modes mavctl flies are listed as supported.
"""

from __future__ import annotations

from enum import Enum

from mavctl.link.dialect import mavlink

# PX4 main modes (px4_custom_mode.h)
MAIN_MANUAL, MAIN_ALTCTL, MAIN_POSCTL, MAIN_AUTO, MAIN_ACRO, MAIN_OFFBOARD, MAIN_STABILIZED = (
    1,
    2,
    3,
    4,
    5,
    6,
    7,
)
# PX4 AUTO sub modes
SUB_AUTO_READY, SUB_AUTO_TAKEOFF, SUB_AUTO_LOITER, SUB_AUTO_MISSION = 1, 2, 3, 4
SUB_AUTO_RTL, SUB_AUTO_LAND = 5, 6
# PX4 POSCTL sub modes (PX4_CUSTOM_SUB_MODE_POSCTL): Orbit is POSCTL / ORBIT in PX4
SUB_POSCTL_POSCTL, SUB_POSCTL_ORBIT = 0, 1


class Mode(Enum):
    """The flight modes mavctl implements, valued (main mode, sub mode)."""

    POSCTL = (MAIN_POSCTL, 0)  # position hold (no stick input here)
    OFFBOARD = (MAIN_OFFBOARD, 0)
    AUTO_TAKEOFF = (MAIN_AUTO, SUB_AUTO_TAKEOFF)
    AUTO_LOITER = (MAIN_AUTO, SUB_AUTO_LOITER)
    AUTO_MISSION = (MAIN_AUTO, SUB_AUTO_MISSION)
    AUTO_RTL = (MAIN_AUTO, SUB_AUTO_RTL)
    AUTO_LAND = (MAIN_AUTO, SUB_AUTO_LAND)
    ORBIT = (MAIN_POSCTL, SUB_POSCTL_ORBIT)  # PX4's Orbit (DO_ORBIT), as PX4 reports it

    @property
    def custom_mode(self) -> int:
        main, sub = self.value
        return (main << 16) | (sub << 24)

    @property
    def label(self) -> str:
        return self.name.replace("_", ".")

    @classmethod
    def from_main_sub(cls, main: int, sub: int) -> Mode | None:
        """The mode for PX4's (main, sub); AUTO with sub 0 or READY means LOITER; POSCTL's
        sub modes other than POSCTL and ORBIT (SLOW) are unsupported."""
        if main == MAIN_AUTO and sub in (0, SUB_AUTO_READY):
            sub = SUB_AUTO_LOITER
        if main not in (MAIN_AUTO, MAIN_POSCTL):
            sub = 0
        for mode in cls:
            if mode.value == (main, sub):
                return mode
        return None

    @classmethod
    def from_custom_mode(cls, custom_mode: int) -> Mode | None:
        return cls.from_main_sub((custom_mode >> 16) & 0xFF, (custom_mode >> 24) & 0xFF)


def base_mode(mode: Mode, armed: bool) -> int:
    """HEARTBEAT.base_mode as PX4 fills it for a multicopter in `mode`."""
    flags = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mavlink.MAV_MODE_FLAG_STABILIZE_ENABLED
    if mode in (Mode.POSCTL,):
        flags |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED
    if mode is Mode.ORBIT:  # PX4: manual input, stabilize and guided, not auto
        flags |= mavlink.MAV_MODE_FLAG_MANUAL_INPUT_ENABLED | mavlink.MAV_MODE_FLAG_GUIDED_ENABLED
    if mode in (
        Mode.OFFBOARD,
        Mode.AUTO_TAKEOFF,
        Mode.AUTO_LOITER,
        Mode.AUTO_MISSION,
        Mode.AUTO_RTL,
        Mode.AUTO_LAND,
    ):
        flags |= mavlink.MAV_MODE_FLAG_GUIDED_ENABLED | mavlink.MAV_MODE_FLAG_AUTO_ENABLED
    if armed:
        flags |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    return flags
