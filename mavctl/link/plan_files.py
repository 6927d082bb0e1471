"""Mission plan files: QGroundControl ``.plan`` (JSON) and ``QGC WPL 110`` (text).

Pure text <-> items: no file or socket I/O (``mavctl mission`` reads and writes the files).
A :class:`Plan` holds the three MAVLink mission types as MISSION_ITEM_INT fields
(:class:`PlanItem`): the mission, the geofence and the rally points, plus the planned home.

``.plan`` (QGroundControl's format, version 1)
    ``mission.items``: ``SimpleItem`` entries, ``params`` = [param1..4, lat/x, lon/y, alt/z]
    with ``null`` for NaN (QGC writes NaN so); ``ComplexItem`` (survey, corridor scan,
    structure scan) is refused: QGC expands it only when it uploads, and mavctl cannot.
    ``mission.plannedHomePosition`` [lat deg, lon deg, alt m AMSL].
    ``geoFence.polygons``: ``{"inclusion": bool, "polygon": [[lat, lon], ...]}`` -> one
    NAV_FENCE_POLYGON_VERTEX_INCLUSION/EXCLUSION item a vertex, param1 = the vertex count;
    ``geoFence.circles``: ``{"inclusion": bool, "circle": {"center": [lat, lon], "radius":
    m}}`` -> NAV_FENCE_CIRCLE_INCLUSION/EXCLUSION, param1 = the radius; frame GLOBAL.
    ``rallyPoints.points``: [lat, lon, alt m above home] -> NAV_RALLY_POINT, frame
    GLOBAL_RELATIVE_ALT.
``QGC WPL 110`` (MAVProxy's, Mission Planner's and QGC's text format)
    A header line ``QGC WPL 110``, then one item a line: seq, current, frame, command,
    param1..4, x (lat deg), y (lon deg), z (alt m), autocontinue, separated by tabs or
    spaces. Line seq 0 is the home position (not an item), as those tools write it. Fence
    (NAV_FENCE_*) and rally (NAV_RALLY_POINT) commands go to their own plan type, so a
    MAVProxy ``fence save`` file loads as a fence.

Every check of a file is here; a bad file raises :class:`PlanFileError` naming the file,
the item and the reason (nothing is sent). The vehicle judges what it supports.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import NamedTuple

from mavctl.link.dialect import mavlink

WPL_HEADER = "QGC WPL 110"
MISSION, FENCE, RALLY = (
    mavlink.MAV_MISSION_TYPE_MISSION,
    mavlink.MAV_MISSION_TYPE_FENCE,
    mavlink.MAV_MISSION_TYPE_RALLY,
)
TYPE_NAMES = {MISSION: "mission", FENCE: "fence", RALLY: "rally"}
POLYGON = {
    True: mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
    False: mavlink.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
}
CIRCLE = {
    True: mavlink.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION,
    False: mavlink.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION,
}
FENCE_COMMANDS = frozenset(POLYGON.values()) | frozenset(CIRCLE.values())
RALLY_COMMANDS = frozenset({mavlink.MAV_CMD_NAV_RALLY_POINT})
# frames whose x, y are latitude, longitude [deg] (degE7 on the wire)
GLOBAL_FRAMES = frozenset(
    {
        mavlink.MAV_FRAME_GLOBAL,
        mavlink.MAV_FRAME_GLOBAL_INT,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT,
        mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT,
        mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT,
    }
)
LOCAL_NED_SCALE = 1e4  # MISSION_ITEM_INT x, y of MAV_FRAME_LOCAL_NED: metres * 1e4
KNOWN_COMMANDS = frozenset(mavlink.enums["MAV_CMD"])
KNOWN_FRAMES = frozenset(mavlink.enums["MAV_FRAME"])
QGC_FIRMWARE_PX4 = 12  # .plan "firmwareType": MAV_AUTOPILOT_PX4 (what mavctl acts as)
QGC_VEHICLE_MULTIROTOR = 2  # .plan "vehicleType": MAV_TYPE_QUADROTOR (QGC: any multirotor)


class PlanItem(NamedTuple):
    """One MISSION_ITEM_INT's content (seq and mission_type come from its place)."""

    frame: int
    command: int
    autocontinue: int
    param1: float
    param2: float
    param3: float
    param4: float
    x: int  # degE7 (global frames), m * 1e4 (LOCAL_NED), else as given
    y: int
    z: float  # m


class Plan(NamedTuple):
    mission: tuple[PlanItem, ...] = ()
    fence: tuple[PlanItem, ...] = ()
    rally: tuple[PlanItem, ...] = ()
    home: tuple[float, float, float] | None = None  # planned home: lat, lon [deg], alt [m]

    def items(self, mission_type: int) -> tuple[PlanItem, ...]:
        return {MISSION: self.mission, FENCE: self.fence, RALLY: self.rally}[mission_type]


class PlanFileError(ValueError):
    """A plan file that cannot be read: `where` is the item (or key) it is about."""

    def __init__(self, path: str, where: str, reason: str) -> None:
        super().__init__(f"{path}: {where}: {reason}")
        self.path, self.where, self.reason = path, where, reason


# ------------------------------------------------------------------ checks of one item
def _number(value, path: str, where: str, name: str, nan_ok: bool) -> float:
    """A JSON/text number; None (JSON null) is NaN where NaN is allowed."""
    if value is None and nan_ok:
        return math.nan
    if isinstance(value, bool) or not isinstance(value, int | float | str):
        raise PlanFileError(path, where, f"{name} is not a number ({value!r})")
    try:
        x = float(value)
    except ValueError:
        raise PlanFileError(path, where, f"{name} is not a number ({value!r})") from None
    if not (math.isfinite(x) or (nan_ok and math.isnan(x))):
        raise PlanFileError(path, where, f"{name} must be finite (got {value!r})")
    return x


def _lat_lon(lat: float, lon: float, path: str, where: str) -> tuple[int, int]:
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
        raise PlanFileError(path, where, f"latitude/longitude out of range ({lat}, {lon})")
    return round(lat * 1e7), round(lon * 1e7)


def make_item(
    frame: int,
    command: int,
    autocontinue: int,
    params: Sequence[float],
    path: str,
    where: str,
) -> PlanItem:
    """A PlanItem from a file's frame, command and seven params (p1-p4 may be NaN; x, y, z
    finite; x, y in degrees for a global frame, metres for LOCAL_NED)."""
    if command not in KNOWN_COMMANDS:
        raise PlanFileError(path, where, f"unknown MAV_CMD {command}")
    if frame not in KNOWN_FRAMES:
        raise PlanFileError(path, where, f"unknown MAV_FRAME {frame}")
    if len(params) != 7:
        raise PlanFileError(path, where, f"7 params expected (got {len(params)})")
    p = [_number(v, path, where, f"param{i + 1}", nan_ok=i < 4) for i, v in enumerate(params)]
    if frame in GLOBAL_FRAMES:
        x, y = _lat_lon(p[4], p[5], path, where)
    elif frame == mavlink.MAV_FRAME_LOCAL_NED:
        x, y = round(p[4] * LOCAL_NED_SCALE), round(p[5] * LOCAL_NED_SCALE)
    else:
        x, y = round(p[4]), round(p[5])
    return PlanItem(frame, command, int(bool(autocontinue)), *p[:4], x, y, p[6])


def _plan_params(item: PlanItem) -> list[float]:
    """The file's seven params of an item (x, y back to degrees or metres)."""
    if item.frame in GLOBAL_FRAMES:
        x, y = item.x * 1e-7, item.y * 1e-7
    elif item.frame == mavlink.MAV_FRAME_LOCAL_NED:
        x, y = item.x / LOCAL_NED_SCALE, item.y / LOCAL_NED_SCALE
    else:
        x, y = float(item.x), float(item.y)
    return [item.param1, item.param2, item.param3, item.param4, x, y, item.z]


def check_fence(items: Sequence[PlanItem], path: str) -> None:
    """Polygons of at least 3 vertices whose param1 (the count) agrees, radii > 0."""
    k = 0
    while k < len(items):
        it = items[k]
        if it.command in CIRCLE.values():
            if not it.param1 > 0:
                raise PlanFileError(path, f"fence item {k}", f"radius {it.param1} m is not > 0")
            k += 1
            continue
        if it.command not in POLYGON.values():
            raise PlanFileError(path, f"fence item {k}", f"MAV_CMD {it.command} is not a fence")
        n = it.param1
        if not (n == int(n) and n >= 3):
            raise PlanFileError(path, f"fence item {k}", f"a polygon needs >= 3 vertices ({n})")
        group = items[k : k + int(n)]
        if len(group) < n or any(g.command != it.command or g.param1 != n for g in group):
            raise PlanFileError(
                path, f"fence item {k}", f"the polygon's {int(n)} vertices do not follow"
            )
        k += int(n)


# ------------------------------------------------------------------ .plan (JSON)
def _mission_items(mission: dict, path: str) -> tuple[PlanItem, ...]:
    items = mission.get("items", [])
    if not isinstance(items, list):
        raise PlanFileError(path, "mission.items", "not a list")
    out = []
    for k, entry in enumerate(items):
        where = f"mission item {k}"
        if not isinstance(entry, dict):
            raise PlanFileError(path, where, "not an object")
        kind = entry.get("type", "SimpleItem")
        if kind != "SimpleItem":
            name = entry.get("complexItemType", kind)
            raise PlanFileError(
                path, where, f"{name!r} is not supported (SimpleItem only: expand it in QGC)"
            )
        try:
            frame, command = int(entry["frame"]), int(entry["command"])
            params = entry["params"]
        except (KeyError, TypeError, ValueError) as exc:
            raise PlanFileError(path, where, f"needs frame, command and params ({exc})") from None
        if not isinstance(params, list):
            raise PlanFileError(path, where, "params is not a list")
        out.append(make_item(frame, command, entry.get("autoContinue", True), params, path, where))
    return tuple(out)


def _fence_items(fence: dict, path: str) -> tuple[PlanItem, ...]:
    out: list[PlanItem] = []
    for k, poly in enumerate(fence.get("polygons", [])):
        where = f"geoFence polygon {k}"
        try:
            vertices, inclusion = poly["polygon"], bool(poly.get("inclusion", True))
        except (KeyError, TypeError):
            raise PlanFileError(path, where, "needs a 'polygon' list of [lat, lon]") from None
        if not isinstance(vertices, list) or len(vertices) < 3:
            raise PlanFileError(path, where, "a polygon needs at least 3 vertices")
        for j, v in enumerate(vertices):
            if not (isinstance(v, list) and len(v) == 2):
                raise PlanFileError(path, f"{where} vertex {j}", "not [lat, lon]")
            params = [len(vertices), 0, 0, 0, v[0], v[1], 0]
            cmd = POLYGON[inclusion]
            out.append(make_item(mavlink.MAV_FRAME_GLOBAL, cmd, 1, params, path, where))
    for k, circ in enumerate(fence.get("circles", [])):
        where = f"geoFence circle {k}"
        try:
            centre, radius = circ["circle"]["center"], circ["circle"]["radius"]
            inclusion = bool(circ.get("inclusion", True))
        except (KeyError, TypeError):
            raise PlanFileError(path, where, "needs circle.center and circle.radius") from None
        if not (isinstance(centre, list) and len(centre) == 2):
            raise PlanFileError(path, where, "center is not [lat, lon]")
        params = [radius, 0, 0, 0, centre[0], centre[1], 0]
        cmd = CIRCLE[inclusion]
        out.append(make_item(mavlink.MAV_FRAME_GLOBAL, cmd, 1, params, path, where))
    check_fence(out, path)
    return tuple(out)


def _rally_items(rally: dict, path: str) -> tuple[PlanItem, ...]:
    out = []
    for k, p in enumerate(rally.get("points", [])):
        where = f"rally point {k}"
        if not (isinstance(p, list) and len(p) == 3):
            raise PlanFileError(path, where, "not [lat, lon, alt]")
        frame, cmd = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT, mavlink.MAV_CMD_NAV_RALLY_POINT
        out.append(make_item(frame, cmd, 1, [0, 0, 0, 0, *p], path, where))
    return tuple(out)


def _home(mission: dict, path: str) -> tuple[float, float, float] | None:
    home = mission.get("plannedHomePosition")
    if home is None:
        return None
    if not (isinstance(home, list) and len(home) == 3):
        raise PlanFileError(path, "mission.plannedHomePosition", "not [lat, lon, alt]")
    lat, lon, alt = (_number(v, path, "plannedHomePosition", "a coordinate", False) for v in home)
    _lat_lon(lat, lon, path, "mission.plannedHomePosition")
    return lat, lon, alt


def parse_plan(text: str, path: str = "<plan>") -> Plan:
    """A QGroundControl .plan file's text."""
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise PlanFileError(path, f"line {exc.lineno}", f"not JSON: {exc.msg}") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        raise PlanFileError(path, "fileType", "not a QGroundControl plan (fileType 'Plan')")
    sections = {k: doc.get(k, {}) for k in ("mission", "geoFence", "rallyPoints")}
    for key, value in sections.items():
        if not isinstance(value, dict):
            raise PlanFileError(path, key, "not an object")
    return Plan(
        _mission_items(sections["mission"], path),
        _fence_items(sections["geoFence"], path),
        _rally_items(sections["rallyPoints"], path),
        _home(sections["mission"], path),
    )


def _json_number(x: float) -> float | None:
    return None if math.isnan(x) else x


def format_plan(plan: Plan, cruise_speed_m_s: float = 1.0, hover_speed_m_s: float = 1.0) -> str:
    """A .plan text QGroundControl opens (SimpleItems; polygons regrouped)."""
    items = [
        {
            "type": "SimpleItem",
            "autoContinue": bool(it.autocontinue),
            "command": it.command,
            "doJumpId": k + 1,
            "frame": it.frame,
            "params": [_json_number(v) for v in _plan_params(it)],
        }
        for k, it in enumerate(plan.mission)
    ]
    polygons, circles, k = [], [], 0
    while k < len(plan.fence):
        it = plan.fence[k]
        if it.command in CIRCLE.values():
            circles.append(
                {
                    "circle": {"center": [it.x * 1e-7, it.y * 1e-7], "radius": it.param1},
                    "inclusion": it.command == CIRCLE[True],
                    "version": 1,
                }
            )
            k += 1
            continue
        n = max(1, int(it.param1))
        vertices = [[v.x * 1e-7, v.y * 1e-7] for v in plan.fence[k : k + n]]
        polygons.append(
            {"inclusion": it.command == POLYGON[True], "polygon": vertices, "version": 1}
        )
        k += n
    home = list(plan.home) if plan.home is not None else [0.0, 0.0, 0.0]
    doc = {
        "fileType": "Plan",
        "groundStation": "mavctl",
        "version": 1,
        "mission": {
            "version": 2,
            "firmwareType": QGC_FIRMWARE_PX4,
            "vehicleType": QGC_VEHICLE_MULTIROTOR,
            "cruiseSpeed": cruise_speed_m_s,
            "hoverSpeed": hover_speed_m_s,
            "plannedHomePosition": home,
            "items": items,
        },
        "geoFence": {"version": 2, "polygons": polygons, "circles": circles},
        "rallyPoints": {
            "version": 2,
            "points": [[p.x * 1e-7, p.y * 1e-7, p.z] for p in plan.rally],
        },
    }
    return json.dumps(doc, indent=4) + "\n"


# ------------------------------------------------------------------ QGC WPL 110
def parse_wpl(text: str, path: str = "<wpl>") -> Plan:
    """A QGC WPL 110 file's text: line seq 0 is home; fence and rally items by command."""
    lines = [ln.strip() for ln in text.splitlines()]
    lines = [ln for ln in lines if ln]
    if not lines or lines[0] != WPL_HEADER:
        raise PlanFileError(path, "line 1", f"not a '{WPL_HEADER}' file")
    home, by_type = None, {MISSION: [], FENCE: [], RALLY: []}
    for n, line in enumerate(lines[1:], start=2):
        where = f"line {n}"
        fields = line.split()
        if len(fields) != 12:
            raise PlanFileError(path, where, f"12 fields expected (got {len(fields)})")
        try:
            seq, _current, frame, command = (int(f) for f in fields[:4])
            autocontinue = int(float(fields[11]))
        except ValueError:
            raise PlanFileError(path, where, "seq, current, frame, command not integers") from None
        if seq == 0 and n == 2:
            lat, lon, alt = (_number(f, path, where, "home", False) for f in fields[8:11])
            if (lat, lon) != (0.0, 0.0):
                _lat_lon(lat, lon, path, where)
                home = (lat, lon, alt)
            continue
        item = make_item(frame, command, autocontinue, fields[4:11], path, where)
        kind = FENCE if command in FENCE_COMMANDS else RALLY if command in RALLY_COMMANDS else 0
        by_type[kind].append(item)
    check_fence(by_type[FENCE], path)
    return Plan(*(tuple(by_type[t]) for t in (MISSION, FENCE, RALLY)), home)


def format_wpl(items: Sequence[PlanItem], home: tuple[float, float, float] | None) -> str:
    """QGC WPL 110 text: the home line (seq 0, zeros if unknown), then the items from 1."""
    lat, lon, alt = home if home is not None else (0.0, 0.0, 0.0)
    rows = [WPL_HEADER, f"0\t1\t0\t{mavlink.MAV_CMD_NAV_WAYPOINT}\t0\t0\t0\t0\t{lat:.7f}"
            f"\t{lon:.7f}\t{alt:.6f}\t1"]  # fmt: skip
    for k, it in enumerate(items, start=1):
        p = _plan_params(it)
        fields = [k, 0, it.frame, it.command, *(f"{v:.8g}" for v in p[:4])]
        fields += [f"{p[4]:.7f}" if it.frame in GLOBAL_FRAMES else f"{p[4]:.6f}"]
        fields += [f"{p[5]:.7f}" if it.frame in GLOBAL_FRAMES else f"{p[5]:.6f}"]
        fields += [f"{p[6]:.6f}", it.autocontinue]
        rows.append("\t".join(str(f) for f in fields))
    return "\n".join(rows) + "\n"


def parse_plan_file(text: str, path: str) -> Plan:
    """By content: a "QGC WPL" header, else a .plan (JSON)."""
    if text.lstrip().startswith("QGC WPL"):  # a WPL of another version: parse_wpl says so
        return parse_wpl(text, path)
    return parse_plan(text, path)
