"""Mission items as the vehicle stores them (the fields of MISSION_ITEM_INT).

x, y are as on the wire: degrees * 1e7 for the GLOBAL* frames, metres * 1e4 for
MAV_FRAME_LOCAL_NED; z is metres (altitude for the GLOBAL* frames: relative to home for
*_RELATIVE_ALT*, AMSL otherwise; the NED down coordinate for LOCAL_NED).
"""

from __future__ import annotations

from typing import NamedTuple

from mavctl.core.state import Vec3
from mavctl.link.dialect import mavlink
from mavctl.link.frames import vec_g_from_ned
from mavctl.link.geodesy import Home, ned_from_global

GLOBAL_FRAMES_AMSL = (mavlink.MAV_FRAME_GLOBAL, mavlink.MAV_FRAME_GLOBAL_INT)
GLOBAL_FRAMES_RELATIVE = (
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
)
LOCAL_FRAMES = (mavlink.MAV_FRAME_LOCAL_NED,)
SUPPORTED_FRAMES = GLOBAL_FRAMES_AMSL + GLOBAL_FRAMES_RELATIVE + LOCAL_FRAMES
# commands without a position (frame is not checked for them)
SUPPORTED_COMMANDS = (
    mavlink.MAV_CMD_NAV_WAYPOINT,
    mavlink.MAV_CMD_NAV_TAKEOFF,
    mavlink.MAV_CMD_NAV_LAND,
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    mavlink.MAV_CMD_NAV_LOITER_TIME,
    mavlink.MAV_CMD_NAV_LOITER_UNLIM,
    mavlink.MAV_CMD_DO_CHANGE_SPEED,
    mavlink.MAV_CMD_DO_JUMP,
    mavlink.MAV_CMD_DO_SET_ROI_LOCATION,  # qgc
    mavlink.MAV_CMD_DO_SET_ROI_NONE,  # qgc
)
# fence and rally plans (MAV_MISSION_TYPE_FENCE / _RALLY): their own commands, global frames
FENCE_POLYGON_COMMANDS = (
    mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,  # param1 = vertex count
    mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
)
FENCE_CIRCLE_COMMANDS = (
    mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,  # param1 = radius [m]
    mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
)
FENCE_INCLUSION_COMMANDS = (
    mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
)
FENCE_COMMANDS = FENCE_POLYGON_COMMANDS + FENCE_CIRCLE_COMMANDS
RALLY_COMMANDS = (mavlink.MAV_CMD_NAV_RALLY_POINT,)
POSITIONLESS_COMMANDS = (
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH,
    mavlink.MAV_CMD_DO_CHANGE_SPEED,
    mavlink.MAV_CMD_DO_JUMP,
    mavlink.MAV_CMD_DO_SET_ROI_NONE,  # qgc
)


class MissionItem(NamedTuple):
    seq: int
    frame: int
    command: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int
    y: int
    z: float

    @classmethod
    def from_msg(cls, m) -> MissionItem:
        """From a MISSION_ITEM_INT message."""
        return cls(
            m.seq,
            m.frame,
            m.command,
            m.autocontinue,
            m.param1,
            m.param2,
            m.param3,
            m.param4,
            m.x,
            m.y,
            m.z,
        )

    def position_G(self, home: Home) -> Vec3:
        """The item's position in G (North-West-Up, about home) [m]."""
        if self.frame in LOCAL_FRAMES:
            return vec_g_from_ned((self.x * 1e-4, self.y * 1e-4, self.z))
        lat, lon = self.x * 1e-7, self.y * 1e-7
        alt = self.z + home.alt_m if self.frame in GLOBAL_FRAMES_RELATIVE else self.z
        return vec_g_from_ned(ned_from_global(home, lat, lon, alt))
