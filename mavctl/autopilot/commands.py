"""The commander's MAV_CMD handlers (COMMAND_LONG / COMMAND_INT), one small function each.

`COMMANDS` maps a MAV_CMD id to its handler; a handler takes the commander and the
command's `CommandArgs` and returns (MAV_RESULT for the COMMAND_ACK, messages to send after
the ACK). `run_command` is the dispatch: an unknown command is acked UNSUPPORTED, a handler
that meets a parameter it cannot use (NaN where an integer is expected) is acked DENIED with
a STATUSTEXT.

COMMAND_INT carries lat, lon as degrees * 1e7 in x, y and the altitude [m] in z; COMMAND_LONG
carries them in param5..7: both arrive here as `xyz` = (lat [deg], lon [deg], alt [m]).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING, Any, NamedTuple

from mavctl.autopilot.nav_steps import OrbitYaw
from mavctl.autopilot.px4_modes import Mode
from mavctl.autopilot.streams import DEFAULT_INTERVALS, STREAM_BY_ID, STREAMS
from mavctl.core.state import VehicleState
from mavctl.link.dialect import PROTOCOL_VERSION_ID, mavlink
from mavctl.link.frames import heading_g_from_yaw_ned, vec_g_from_ned
from mavctl.link.geodesy import Home, ned_from_global

if TYPE_CHECKING:
    from mavctl.autopilot.commander import Autopilot

Message = Any  # a pymavlink MAVLink_message
FORCE_DISARM_MAGIC = 21196
INT32_MAX = 2**31 - 1
A = mavlink


class CommandArgs(NamedTuple):
    p: tuple[float, float, float, float]  # param1..param4
    xyz: tuple[float, float, float]  # lat, lon [deg], alt [m] (param5..7 or x, y, z)
    state: VehicleState | None
    link_ok: bool  # the vehicle link is up
    now_wall: float  # [s]


Result = tuple[int, list[Message]]
Handler = Callable[["Autopilot", CommandArgs], Result]


def run_command(ap: Autopilot, msg: Message, state, link_ok: bool, now_wall: float) -> list:
    """COMMAND_ACK (and what follows it) for one COMMAND_LONG / COMMAND_INT."""
    cmd = msg.command
    p = (msg.param1, msg.param2, msg.param3, msg.param4)
    if msg.get_type() == "COMMAND_INT":
        # INT32_MAX in x or y: "not set" (as a NaN in COMMAND_LONG; MAVLink, PX4)
        lat = math.nan if msg.x == INT32_MAX else msg.x * 1e-7
        lon = math.nan if msg.y == INT32_MAX else msg.y * 1e-7
        xyz = (lat, lon, msg.z)  # lat, lon [deg], alt [m]
    else:
        xyz = (msg.param5, msg.param6, msg.param7)
    handler = COMMANDS.get(cmd)
    if handler is None:
        return [ap.ack(cmd, A.MAV_RESULT_UNSUPPORTED, msg)]
    try:
        result, extra = handler(ap, CommandArgs(p, xyz, state, link_ok, now_wall))
    except (ValueError, OverflowError):  # e.g. NaN where an integer is expected
        return [
            ap.ack(cmd, A.MAV_RESULT_DENIED, msg),
            ap.text(A.MAV_SEVERITY_WARNING, f"Command {cmd}: invalid parameter"),
        ]
    return [ap.ack(cmd, result, msg)] + extra


def _warn(ap: Autopilot, result: int, text: str) -> Result:
    return result, [ap.text(A.MAV_SEVERITY_WARNING, text)]


def _mode_result(ap: Autopilot, mode: Mode, c: CommandArgs) -> Result:
    ok, why = ap.set_mode(mode, c.state, c.now_wall)
    return (A.MAV_RESULT_ACCEPTED, []) if ok else _warn(ap, A.MAV_RESULT_DENIED, why)


def arm_disarm(ap: Autopilot, c: CommandArgs) -> Result:
    """param1 1 = arm, 0 = disarm (param2 FORCE_DISARM_MAGIC: also in the air)."""
    p, state = c.p, c.state
    if p[0] == 1.0:
        if not c.link_ok or state is None:
            return A.MAV_RESULT_TEMPORARILY_REJECTED, [
                ap.text(A.MAV_SEVERITY_CRITICAL, "Arming denied: no vehicle state")
            ]
        if ap.mode is Mode.OFFBOARD and ap.offboard is None:
            return A.MAV_RESULT_DENIED, [
                ap.text(A.MAV_SEVERITY_CRITICAL, "Arming denied: no offboard setpoint")
            ]
        ap.arm(state)
        return A.MAV_RESULT_ACCEPTED, [ap.text(A.MAV_SEVERITY_INFO, "Armed")]
    if p[0] == 0.0:
        forced = int(p[1]) == FORCE_DISARM_MAGIC
        if ap.armed and not forced and state is not None and not ap.on_ground(state):
            return _warn(ap, A.MAV_RESULT_DENIED, "Disarm denied: vehicle in the air")
        ap.armed = False
        return A.MAV_RESULT_ACCEPTED, [ap.text(A.MAV_SEVERITY_INFO, "Disarmed")]
    return A.MAV_RESULT_DENIED, []


def _armed_mode(mode: Mode) -> Handler:
    """NAV_LAND, NAV_RETURN_TO_LAUNCH: switch to `mode`, armed only."""

    def run(ap: Autopilot, c: CommandArgs) -> Result:
        if not ap.armed:
            return _warn(ap, A.MAV_RESULT_TEMPORARILY_REJECTED, f"{mode.label} denied: disarmed")
        return _mode_result(ap, mode, c)

    return run


def takeoff(ap: Autopilot, c: CommandArgs) -> Result:
    """NAV_TAKEOFF: climb to the altitude (AMSL, NaN: the default) above home.

    As PX4 (Commander: NAV_TAKEOFF only switches to AUTO.TAKEOFF): accepted while disarmed
    too; the vehicle then waits on the ground in AUTO.TAKEOFF and climbs when armed (QGC's
    takeoff slider sends NAV_TAKEOFF, then arms once it is accepted)."""
    if c.state is None:
        return _warn(ap, A.MAV_RESULT_TEMPORARILY_REJECTED, "Takeoff denied: no vehicle state")
    alt_amsl = c.xyz[2]
    alt = alt_amsl - ap.home.alt_m if math.isfinite(alt_amsl) else None
    if alt is not None and not alt > 0:
        return _warn(ap, A.MAV_RESULT_DENIED, "Takeoff denied: altitude below home")
    ap.mode = Mode.AUTO_TAKEOFF
    ap.takeoff_alt_m = alt
    if ap.armed:
        ap.nav.takeoff(c.state, alt)
    return A.MAV_RESULT_ACCEPTED, []


def mission_start(ap: Autopilot, c: CommandArgs) -> Result:
    """MISSION_START: the mission from param1 (first item) on."""
    if not ap.missions.items:
        return _warn(ap, A.MAV_RESULT_DENIED, "Mission start denied: no mission")
    first = int(c.p[0]) if math.isfinite(c.p[0]) else 0
    if 0 < first < len(ap.missions.items):
        ap.missions.set_current(first)
    return _mode_result(ap, Mode.AUTO_MISSION, c)


def set_mode(ap: Autopilot, c: CommandArgs) -> Result:
    """DO_SET_MODE: param1 base mode (custom mode flag), param2/3 PX4 main/sub mode."""
    p = c.p
    if not int(p[0]) & A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return _warn(ap, A.MAV_RESULT_UNSUPPORTED, "Only PX4 custom modes are supported")
    mode = Mode.from_main_sub(int(p[1]), int(p[2]))
    if mode is None:
        return _warn(ap, A.MAV_RESULT_UNSUPPORTED, f"Mode {int(p[1])}/{int(p[2])} unsupported")
    return _mode_result(ap, mode, c)


def reposition(ap: Autopilot, c: CommandArgs) -> Result:
    """DO_REPOSITION: go to lat, lon, alt (AMSL) at param1 [m/s], yaw param4 [deg].

    NaN fields as PX4 reads them: NaN lat/lon = keep the current horizontal position, NaN
    alt = keep the current altitude (all NaN: hold here, QGC's Pause; NaN lat/lon with an
    altitude: QGC's Change altitude); param1 -1 / NaN = the cruise speed; param4 NaN = keep
    the heading."""
    p, state = c.p, c.state
    if not ap.armed or state is None:
        return A.MAV_RESULT_TEMPORARILY_REJECTED, []
    lat, lon, alt = c.xyz
    r = state.r_G
    if math.isfinite(lat) and math.isfinite(lon):
        x, y, _ = vec_g_from_ned(ned_from_global(ap.home, lat, lon, ap.home.alt_m))
    else:
        x, y = float(r[0]), float(r[1])  # "here" (PX4: NaN = unchanged)
    z = alt - ap.home.alt_m if math.isfinite(alt) else float(r[2])
    speed = p[0] if p[0] > 0 else None
    yaw = heading_g_from_yaw_ned(math.radians(p[3])) if math.isfinite(p[3]) else None
    ap.mode = Mode.AUTO_LOITER
    ap.nav.goto(state, (x, y, z), speed, yaw)
    return A.MAV_RESULT_ACCEPTED, []


ORBIT_RADIUS_M = (1.0, 1000.0)  # PX4's Orbit: radius_min .. MC_ORBIT_RAD_MAX default
ORBIT_DEFAULT_RADIUS_M = 1.0  # PX4's Orbit starts with this radius ...
ORBIT_DEFAULT_SPEED_M_S = 1.0  # ... and this speed when DO_ORBIT leaves them NaN


def orbit(ap: Autopilot, c: CommandArgs) -> Result:
    """DO_ORBIT as PX4's Orbit mode (FlightTaskOrbit): param1 radius [m] (> 0 clockwise,
    < 0 counter-clockwise; NaN: keep), param2 speed [m/s] (NaN: keep), param3 yaw behaviour
    (ORBIT_YAW_BEHAVIOUR, NaN: keep), param5..7 centre lat, lon, alt AMSL (NaN: keep the
    orbit's, else here / the current altitude). "Keep" without an orbit in progress means
    PX4's starting values (1 m, 1 m/s, front to the centre). Flying only."""
    p, state = c.p, c.state
    if not ap.armed or state is None or ap.on_ground(state):
        return _warn(ap, A.MAV_RESULT_TEMPORARILY_REJECTED, "Orbit denied: not flying")
    now = ap.nav.orbit_circle if ap.mode is Mode.ORBIT else None
    radius = now.radius_m if now is not None else ORBIT_DEFAULT_RADIUS_M
    clockwise = now.clockwise if now is not None else True
    if math.isfinite(p[0]):
        radius, clockwise = abs(p[0]), p[0] > 0
    if not ORBIT_RADIUS_M[0] <= radius <= ORBIT_RADIUS_M[1]:
        return _warn(ap, A.MAV_RESULT_DENIED, f"Orbit denied: radius {radius:g} m")
    speed = now.speed_m_s if now is not None else ORBIT_DEFAULT_SPEED_M_S
    speed = abs(p[1]) if math.isfinite(p[1]) and p[1] != 0 else speed
    yaw = now.yaw if now is not None else OrbitYaw.FRONT_TO_CENTER
    if math.isfinite(p[2]):
        yaw = OrbitYaw(int(p[2]))  # ValueError (not a behaviour): DENIED
    lat, lon, alt = c.xyz
    cx, cy, cz = now.centre_G if now is not None else tuple(map(float, state.r_G))
    if math.isfinite(lat) and math.isfinite(lon):
        cx, cy, _ = vec_g_from_ned(ned_from_global(ap.home, lat, lon, ap.home.alt_m))
    if math.isfinite(alt):
        cz = alt - ap.home.alt_m
    ap.mode = Mode.ORBIT
    ap.nav.orbit(state, (cx, cy, cz), radius, speed, clockwise, yaw)
    return A.MAV_RESULT_ACCEPTED, []


def roi_location(ap: Autopilot, c: CommandArgs) -> Result:
    """DO_SET_ROI_LOCATION: point the heading at lat, lon (alt unused) until ROI_NONE."""
    lat, lon, alt = c.xyz
    if not (math.isfinite(lat) and math.isfinite(lon)):
        return _warn(ap, A.MAV_RESULT_DENIED, "ROI denied: no location")
    z = alt - ap.home.alt_m if math.isfinite(alt) else 0.0
    x, y, _ = vec_g_from_ned(ned_from_global(ap.home, lat, lon, ap.home.alt_m))
    ap.nav.set_roi((x, y, z))
    return A.MAV_RESULT_ACCEPTED, []


def roi_none(ap: Autopilot, c: CommandArgs) -> Result:
    """DO_SET_ROI_NONE: the heading is no longer pointed at a location."""
    ap.nav.set_roi(None)
    return A.MAV_RESULT_ACCEPTED, []


def protocol_version(ap: Autopilot, c: CommandArgs) -> Result:
    """REQUEST_PROTOCOL_VERSION: PROTOCOL_VERSION (MAVLink 2; QGC keeps MAVLink 2 then)."""
    return A.MAV_RESULT_ACCEPTED, [ap.protocol_version()]


def change_speed(ap: Autopilot, c: CommandArgs) -> Result:
    """DO_CHANGE_SPEED: param2 the cruise speed [m/s]."""
    if not c.p[1] > 0:
        return A.MAV_RESULT_DENIED, []
    ap.nav.set_speed(c.p[1])
    return A.MAV_RESULT_ACCEPTED, []


def _stream_of(msg_id: float):
    return STREAM_BY_ID.get(int(msg_id))


def message_interval(ap: Autopilot, c: CommandArgs) -> Result:
    """SET_MESSAGE_INTERVAL: param1 message id, param2 interval [us] (0 default, < 0 off)."""
    stream = _stream_of(c.p[0])
    if stream is None:
        return A.MAV_RESULT_UNSUPPORTED, []
    us = c.p[1]
    if us != us:  # NaN: not an interval
        return A.MAV_RESULT_DENIED, []
    name = stream.name
    if us == 0:
        ap.intervals[name] = DEFAULT_INTERVALS[name]
    elif us < 0:
        ap.intervals[name] = math.inf
    else:
        ap.intervals[name] = us * 1e-6
    ap._next_due.pop(name, None)
    return A.MAV_RESULT_ACCEPTED, []


def request_message(ap: Autopilot, c: CommandArgs) -> Result:
    """REQUEST_MESSAGE: param1 message id; AUTOPILOT_VERSION or any stream, once."""
    msg_id = int(c.p[0])
    if msg_id == A.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
        return A.MAV_RESULT_ACCEPTED, [ap.autopilot_version()]
    if msg_id == PROTOCOL_VERSION_ID:
        return A.MAV_RESULT_ACCEPTED, [ap.protocol_version()]
    stream = _stream_of(msg_id)
    if stream is not None and c.state is not None:
        return A.MAV_RESULT_ACCEPTED, ap.stream(stream, c.state, (0.0,) * ap.nr)
    return A.MAV_RESULT_UNSUPPORTED, []


def get_home(ap: Autopilot, c: CommandArgs) -> Result:
    """GET_HOME_POSITION: HOME_POSITION now."""
    if c.state is None:
        return A.MAV_RESULT_TEMPORARILY_REJECTED, []
    return A.MAV_RESULT_ACCEPTED, ap.stream(STREAMS["HOME_POSITION"], c.state, ())


def set_home(ap: Autopilot, c: CommandArgs) -> Result:
    """DO_SET_HOME: param1 1 = here, else lat, lon, alt; answers HOME_POSITION."""
    state = c.state
    if c.p[0] == 1.0:
        if state is None:
            return A.MAV_RESULT_TEMPORARILY_REJECTED, []
        ap.set_home_here(state)
    else:
        lat, lon, alt = c.xyz
        if not all(math.isfinite(v) for v in (lat, lon, alt)):
            return A.MAV_RESULT_DENIED, []
        if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
            return A.MAV_RESULT_DENIED, []  # not a place on Earth
        ap.move_home(Home(lat, lon, alt))
    home = ap.stream(STREAMS["HOME_POSITION"], state, ()) if state is not None else []
    return A.MAV_RESULT_ACCEPTED, home


def capabilities(ap: Autopilot, c: CommandArgs) -> Result:
    """REQUEST_AUTOPILOT_CAPABILITIES: AUTOPILOT_VERSION."""
    return A.MAV_RESULT_ACCEPTED, [ap.autopilot_version()]


def set_mission_current(ap: Autopilot, c: CommandArgs) -> Result:
    """DO_SET_MISSION_CURRENT (mavctl.autopilot.mission); restarts a running mission there."""
    result, msgs = ap.missions.set_current_command(c.p[0], c.p[1])
    if (
        result == A.MAV_RESULT_ACCEPTED
        and ap.mode is Mode.AUTO_MISSION
        and (ap.armed and c.state is not None)
    ):
        ap.start_mission(c.state)
    return result, msgs


def storage(ap: Autopilot, c: CommandArgs) -> Result:
    """PREFLIGHT_STORAGE param1: 0 = load the parameters from `ap.storage`, 1 = save them."""
    store = ap.storage
    if store is None or int(c.p[0]) not in (0, 1):
        return A.MAV_RESULT_UNSUPPORTED, []
    if ap.armed:
        return _warn(ap, A.MAV_RESULT_TEMPORARILY_REJECTED, "Parameter storage: disarm first")
    try:
        if int(c.p[0]) == 1:
            store.save(ap.params)
            return A.MAV_RESULT_ACCEPTED, [ap.text(A.MAV_SEVERITY_INFO, "Parameters saved")]
        loaded = store.load()
    except (OSError, ValueError) as exc:
        return A.MAV_RESULT_FAILED, [
            ap.text(A.MAV_SEVERITY_ERROR, f"Parameter storage: {exc}"[-50:])
        ]
    out = []
    for name, value in loaded.values().items():
        if value != ap.params.value(name):
            why = ap.params.set(name, value)
            if why is not None:
                out.append(ap.text(A.MAV_SEVERITY_WARNING, f"{name}: {why}"))
    return A.MAV_RESULT_ACCEPTED, out + [ap.text(A.MAV_SEVERITY_INFO, "Parameters loaded")]


COMMANDS: dict[int, Handler] = {
    A.MAV_CMD_COMPONENT_ARM_DISARM: arm_disarm,
    A.MAV_CMD_NAV_TAKEOFF: takeoff,
    A.MAV_CMD_NAV_LAND: _armed_mode(Mode.AUTO_LAND),
    A.MAV_CMD_NAV_RETURN_TO_LAUNCH: _armed_mode(Mode.AUTO_RTL),
    A.MAV_CMD_MISSION_START: mission_start,
    A.MAV_CMD_DO_SET_MODE: set_mode,
    A.MAV_CMD_DO_REPOSITION: reposition,
    A.MAV_CMD_DO_CHANGE_SPEED: change_speed,
    A.MAV_CMD_SET_MESSAGE_INTERVAL: message_interval,
    A.MAV_CMD_REQUEST_MESSAGE: request_message,
    A.MAV_CMD_GET_HOME_POSITION: get_home,
    A.MAV_CMD_DO_SET_HOME: set_home,
    A.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: capabilities,
    A.MAV_CMD_DO_SET_MISSION_CURRENT: set_mission_current,
    A.MAV_CMD_PREFLIGHT_STORAGE: storage,
    # --- qgc
    A.MAV_CMD_REQUEST_PROTOCOL_VERSION: protocol_version,
    A.MAV_CMD_DO_ORBIT: orbit,
    A.MAV_CMD_DO_SET_ROI_LOCATION: roi_location,
    A.MAV_CMD_DO_SET_ROI_NONE: roi_none,
}
