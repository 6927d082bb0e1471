"""Mission item checks and decoding: which items the vehicle accepts, and legacy MISSION_ITEM.

The mission protocol (mavctl.autopilot.mission) checks each item when it arrives with
:func:`validate_item` (so an invalid mission is refused without uploading the rest, as PX4
does); :func:`validate_mission` applies the same checks to a whole mission.

Checks, in order; the first failing one is the MISSION_ACK type:
    command not in SUPPORTED_COMMANDS                       -> UNSUPPORTED
    frame not in SUPPORTED_FRAMES (positional commands only; the frame of
    RTL, DO_CHANGE_SPEED and DO_JUMP is not looked at)     -> UNSUPPORTED_FRAME
    param1..4 out of range / not finite                     -> INVALID_PARAM1..4
    position (WAYPOINT, TAKEOFF, LAND, LOITER_TIME, LOITER_UNLIM): latitude outside
    +-90 deg or longitude outside +-180 deg (global frames), x/y = INT32_MAX (the
    "unset" marker) in the local frame, NaN x/y in a legacy MISSION_ITEM, a value
    that does not fit int32, z not finite                  -> INVALID_PARAM5_X/6_Y/7
  The parameter rules: NaN is accepted where the spec gives it a meaning (yaw: "use
  the current heading mode") or where the parameter does not matter to a multirotor
  (WAYPOINT pass radius, loiter radius, takeoff pitch, LAND abort altitude,
  DO_CHANGE_SPEED throttle); an infinity never. Hold time (WAYPOINT p1, LOITER_TIME
  p1) and acceptance radius (WAYPOINT p2) must be finite and >= 0; LAND p2 (precision
  land mode) 0, 1 or 2; DO_CHANGE_SPEED p1 (speed type) 0..3 and p2 (speed) >= 0 or
  -1 (no change) or -2 (default); DO_JUMP p1 an existing seq other than its own and
  p2 (repeat count) a whole number >= 0. "Empty"/"reserved" parameters are not
  checked.

Fence and rally plans (:func:`validate_plan_item`; the first failure is the MISSION_ACK
type, with a reason for the STATUSTEXT that names the item):
    a command of another plan type (e.g. a waypoint in a fence, a fence vertex in a
    mission or a rally plan)                                -> UNSUPPORTED
    frame not a global one (MAV_FRAME_GLOBAL*, as QGC sends them)  -> UNSUPPORTED_FRAME
    polygon vertex: param1 (vertex count) not a whole number >= 3, a vertex whose
    command or count differs from its polygon's first vertex, or a polygon that does
    not fit in the plan's count                              -> INVALID_PARAM1
    circle: param1 (radius [m]) not finite and > 0           -> INVALID_PARAM1
    latitude/longitude out of range                          -> INVALID_PARAM5_X/6_Y
    rally point: z (altitude) not finite                     -> INVALID_PARAM7
  A fence item's z is reserved (QGC sends 0) and not looked at.

Legacy MISSION_ITEM: x/y are floats; for the global frames they are degrees and are
stored as round(deg * 1e7) (float32 on the wire: about 1 m of resolution, a limit of
the legacy message), and MAV_FRAME_GLOBAL / GLOBAL_RELATIVE_ALT become their _INT
variants (the values are now scaled integers); in MAV_FRAME_LOCAL_NED they are metres,
stored as round(m * 1e4). For the position-less commands x/y are unused and stored
as round(x) (0 if not finite or not int32).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable
from typing import Any

from mavctl.autopilot.mission_types import (
    FENCE_CIRCLE_COMMANDS,
    FENCE_COMMANDS,
    FENCE_POLYGON_COMMANDS,
    GLOBAL_FRAMES_AMSL,
    GLOBAL_FRAMES_RELATIVE,
    LOCAL_FRAMES,
    POSITIONLESS_COMMANDS,
    RALLY_COMMANDS,
    SUPPORTED_COMMANDS,
    SUPPORTED_FRAMES,
    MissionItem,
)
from mavctl.link.dialect import mavlink

__all__ = ["item_from_legacy", "validate_item", "validate_mission", "validate_plan_item"]

Message = Any  # a pymavlink MAVLink_message

ACCEPTED = mavlink.MAV_MISSION_ACCEPTED
INT32_MAX = 2**31 - 1
INT32_MIN = -(2**31)
LAT_MAX_E7 = 900_000_000
LON_MAX_E7 = 1_800_000_000
GLOBAL_FRAMES = GLOBAL_FRAMES_AMSL + GLOBAL_FRAMES_RELATIVE
_INT_FRAME_OF = {
    mavlink.MAV_FRAME_GLOBAL: mavlink.MAV_FRAME_GLOBAL_INT,
    mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT: mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
}
_INVALID_PARAM = (
    mavlink.MAV_MISSION_INVALID_PARAM1,
    mavlink.MAV_MISSION_INVALID_PARAM2,
    mavlink.MAV_MISSION_INVALID_PARAM3,
    mavlink.MAV_MISSION_INVALID_PARAM4,
)


def _finite(v: float) -> bool:
    return math.isfinite(v)


def _nan_or_finite(v: float) -> bool:
    return math.isnan(v) or math.isfinite(v)


def _nonneg(v: float) -> bool:
    return math.isfinite(v) and v >= 0.0


def is_whole(v: float) -> bool:
    return math.isfinite(v) and float(v).is_integer()


def _land_mode(v: float) -> bool:
    return v in (0.0, 1.0, 2.0)


def _speed_type(v: float) -> bool:
    return v in (0.0, 1.0, 2.0, 3.0)


def _speed(v: float) -> bool:
    return math.isfinite(v) and (v >= 0.0 or v in (-1.0, -2.0))


_Check = Callable[[float], bool]
# param1..param4 rules per command (None: not checked)
_PARAM_RULES: dict[int, tuple[_Check | None, _Check | None, _Check | None, _Check | None]] = {
    mavlink.MAV_CMD_NAV_WAYPOINT: (_nonneg, _nonneg, _nan_or_finite, _nan_or_finite),
    mavlink.MAV_CMD_NAV_TAKEOFF: (_nan_or_finite, None, None, _nan_or_finite),
    mavlink.MAV_CMD_NAV_LAND: (_nan_or_finite, _land_mode, None, _nan_or_finite),
    mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH: (None, None, None, None),
    mavlink.MAV_CMD_NAV_LOITER_TIME: (_nonneg, None, _nan_or_finite, _nan_or_finite),
    mavlink.MAV_CMD_NAV_LOITER_UNLIM: (None, None, _nan_or_finite, _nan_or_finite),
    mavlink.MAV_CMD_DO_CHANGE_SPEED: (_speed_type, _speed, _nan_or_finite, None),
    mavlink.MAV_CMD_DO_JUMP: (is_whole, lambda v: is_whole(v) and v >= 0.0, None, None),
}


def validate_item(item: MissionItem, count: int) -> int:
    """The MAV_MISSION_RESULT of one item of a mission of `count` items (ACCEPTED if valid).

    The checks of the module docstring, in that order; the first failure is returned.
    """
    cmd = item.command
    if cmd not in SUPPORTED_COMMANDS:
        return mavlink.MAV_MISSION_UNSUPPORTED
    positional = cmd not in POSITIONLESS_COMMANDS
    if positional and item.frame not in SUPPORTED_FRAMES:
        return mavlink.MAV_MISSION_UNSUPPORTED_FRAME
    params = (item.param1, item.param2, item.param3, item.param4)
    for rule, value, error in zip(_PARAM_RULES.get(cmd, ()), params, _INVALID_PARAM, strict=False):
        if rule is not None and not rule(value):
            return error
    if cmd == mavlink.MAV_CMD_DO_JUMP:
        target = int(item.param1)
        if not 0 <= target < count or target == item.seq:
            return mavlink.MAV_MISSION_INVALID_PARAM1
    if positional:
        if item.frame in GLOBAL_FRAMES:
            if not -LAT_MAX_E7 <= item.x <= LAT_MAX_E7:
                return mavlink.MAV_MISSION_INVALID_PARAM5_X
            if not -LON_MAX_E7 <= item.y <= LON_MAX_E7:
                return mavlink.MAV_MISSION_INVALID_PARAM6_Y
        else:
            if not INT32_MIN <= item.x < INT32_MAX:
                return mavlink.MAV_MISSION_INVALID_PARAM5_X
            if not INT32_MIN <= item.y < INT32_MAX:
                return mavlink.MAV_MISSION_INVALID_PARAM6_Y
        if not _finite(item.z):
            return mavlink.MAV_MISSION_INVALID_PARAM7
    return ACCEPTED


def validate_mission(items: Iterable[MissionItem]) -> tuple[int, int]:
    """(MAV_MISSION_RESULT, seq of the first bad item or -1) of a whole mission.

    Also checks that item i has seq i (INVALID_SEQUENCE otherwise).
    """
    items = tuple(items)
    for i, item in enumerate(items):
        if item.seq != i:
            return mavlink.MAV_MISSION_INVALID_SEQUENCE, i
        result = validate_item(item, len(items))
        if result != ACCEPTED:
            return result, i
    return ACCEPTED, -1


# ------------------------------------------------------------------ fence and rally plans

_PLAN_COMMANDS = {
    mavlink.MAV_MISSION_TYPE_FENCE: FENCE_COMMANDS,
    mavlink.MAV_MISSION_TYPE_RALLY: RALLY_COMMANDS,
}
_PLAN_NAME = {
    mavlink.MAV_MISSION_TYPE_MISSION: "mission",
    mavlink.MAV_MISSION_TYPE_FENCE: "fence",
    mavlink.MAV_MISSION_TYPE_RALLY: "rally",
}


def _polygon_open(previous: tuple[MissionItem, ...] | list[MissionItem]) -> MissionItem | None:
    """The first vertex of the polygon the next item must continue (None: none open)."""
    i = 0
    while i < len(previous):
        first = previous[i]
        if first.command not in FENCE_POLYGON_COMMANDS:
            i += 1
            continue
        n = int(first.param1)
        if i + n > len(previous):
            return first
        i += n
    return None


def _fence_shape(item: MissionItem, previous, count: int) -> tuple[int, str]:
    """The polygon-vertex / circle rules of the module docstring."""
    p1 = item.param1
    first = _polygon_open(previous)
    if first is not None:
        if item.command != first.command or p1 != first.param1:
            return (
                mavlink.MAV_MISSION_INVALID_PARAM1,
                f"vertex of polygon {first.seq} ({int(first.param1)} vertices) expected",
            )
        return ACCEPTED, ""
    if item.command in FENCE_POLYGON_COMMANDS:
        if not (is_whole(p1) and p1 >= 3.0):
            return mavlink.MAV_MISSION_INVALID_PARAM1, f"polygon of {p1:g} vertices (min 3)"
        if item.seq + int(p1) > count:
            return mavlink.MAV_MISSION_INVALID_PARAM1, f"polygon of {int(p1)} past the end"
    elif item.command in FENCE_CIRCLE_COMMANDS and not (_finite(p1) and p1 > 0.0):
        return mavlink.MAV_MISSION_INVALID_PARAM1, f"circle radius {p1:g} m (must be > 0)"
    return ACCEPTED, ""


def validate_plan_item(
    mission_type: int, item: MissionItem, previous: tuple | list, count: int
) -> tuple[int, str]:
    """(MAV_MISSION_RESULT, reason) of one item of a plan of `count` items of mission_type,
    after the items `previous` (seq 0 ..) of the same upload. Missions: validate_item (no
    reason given); fence and rally plans: the rules of the module docstring."""
    if mission_type == mavlink.MAV_MISSION_TYPE_MISSION:
        if item.command in FENCE_COMMANDS + RALLY_COMMANDS:
            return mavlink.MAV_MISSION_UNSUPPORTED, "fence/rally item in a mission"
        return validate_item(item, count), ""
    name = _PLAN_NAME[mission_type]
    if item.command not in _PLAN_COMMANDS[mission_type]:
        return mavlink.MAV_MISSION_UNSUPPORTED, f"command {item.command} not in a {name} plan"
    if item.frame not in GLOBAL_FRAMES:
        return mavlink.MAV_MISSION_UNSUPPORTED_FRAME, f"frame {item.frame} (global only)"
    if mission_type == mavlink.MAV_MISSION_TYPE_FENCE:
        result, why = _fence_shape(item, previous, count)
        if result != ACCEPTED:
            return result, why
    if not -LAT_MAX_E7 <= item.x <= LAT_MAX_E7:
        return mavlink.MAV_MISSION_INVALID_PARAM5_X, f"latitude {item.x * 1e-7:g}"
    if not -LON_MAX_E7 <= item.y <= LON_MAX_E7:
        return mavlink.MAV_MISSION_INVALID_PARAM6_Y, f"longitude {item.y * 1e-7:g}"
    if mission_type == mavlink.MAV_MISSION_TYPE_RALLY and not _finite(item.z):
        return mavlink.MAV_MISSION_INVALID_PARAM7, "altitude not finite"
    return ACCEPTED, ""


def plan_name(mission_type: int) -> str:
    """'mission', 'fence' or 'rally' (for the STATUSTEXT of a refusal)."""
    return _PLAN_NAME.get(mission_type, str(mission_type))


def _to_int32(v: float) -> int | None:
    if not math.isfinite(v):
        return None
    r = round(v)
    return r if INT32_MIN <= r <= INT32_MAX else None


def item_from_legacy(m: Message) -> tuple[MissionItem | None, int]:
    """A legacy MISSION_ITEM (float x/y) -> (MissionItem, ACCEPTED) or (None, error).

    Global frames: degrees -> degrees * 1e7 and the _INT frame variant; MAV_FRAME_LOCAL_NED:
    metres -> metres * 1e4; position-less commands: round(x) (0 if unusable). A position
    that is NaN or does not fit int32 gives INVALID_PARAM5_X / INVALID_PARAM6_Y; an
    unsupported command or frame gives that error (checked first, as validate_item).
    """
    cmd, frame = m.command, m.frame
    if cmd not in SUPPORTED_COMMANDS + FENCE_COMMANDS + RALLY_COMMANDS:
        return None, mavlink.MAV_MISSION_UNSUPPORTED
    if cmd in POSITIONLESS_COMMANDS:
        x, y = _to_int32(m.x) or 0, _to_int32(m.y) or 0
    else:
        if frame not in SUPPORTED_FRAMES:
            return None, mavlink.MAV_MISSION_UNSUPPORTED_FRAME
        scale = 1e4 if frame in LOCAL_FRAMES else 1e7
        xi, yi = _to_int32(m.x * scale), _to_int32(m.y * scale)
        if xi is None:
            return None, mavlink.MAV_MISSION_INVALID_PARAM5_X
        if yi is None:
            return None, mavlink.MAV_MISSION_INVALID_PARAM6_Y
        x, y = xi, yi
        frame = _INT_FRAME_OF.get(frame, frame)
    item = MissionItem(
        m.seq,
        frame,
        cmd,
        m.autocontinue,
        m.param1,
        m.param2,
        m.param3,
        m.param4,
        x,
        y,
        m.z,
    )
    return item, ACCEPTED
