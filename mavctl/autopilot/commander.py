"""The ground-station face of mavctl: a PX4-like autopilot (pure logic, no sockets or clocks).

Towards QGroundControl, MAVProxy and MAVSDK it behaves as PX4 does (see README, "PX4
compatibility"): HEARTBEAT with MAV_AUTOPILOT_PX4 and PX4's custom_mode, component 1, the
command, mission and parameter protocols, and the telemetry those tools need. Commands are
accepted from any system id.

`handle(msg, state, now)` reacts to one GCS message; `update(state, now)` runs the mode
logic (navigator, offboard, failsafes, auto-disarm) and returns the position setpoint to
fly, or None when disarmed; `telemetry(state, now, controls)` returns the due streams.
Every method returns the pymavlink messages to send; the service owns the link.

Failsafes (each with a STATUSTEXT and a visible mode change):
- offboard setpoint stream lost for COM_OF_LOSS_T -> COM_OBL_ACT (hold, land, RTL);
- GCS HEARTBEAT lost for COM_DL_LOSS_T (after one was seen), while flying -> NAV_DLL_ACT;
- geofence: horizontal distance from home > GF_MAX_HOR_DIST or altitude > GF_MAX_VER_DIST
  (0 = off) -> GF_ACTION.
Auto-disarm: COM_DISARM_LAND seconds after landing; COM_DISARM_PRFLT seconds after arming
if the vehicle never left the ground.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from mavctl.autopilot.mission import MissionServer
from mavctl.autopilot.navigator import Landed, Navigator, TakeoffComplete
from mavctl.autopilot.param_protocol import ParamEncoding, ParameterServer, param_capabilities
from mavctl.autopilot.px4_modes import Mode, base_mode
from mavctl.core.so3 import heading_of
from mavctl.core.state import Setpoint, Vec3, VehicleState
from mavctl.link.dialect import mav_type_for, mavlink
from mavctl.link.frames import (
    euler_ned_from_quat,
    heading_g_from_yaw_ned,
    quat_ned_frd_from_gb,
    vec_frd_from_flu,
    vec_g_from_ned,
    vec_ned_from_g,
    yaw_ned_from_heading_g,
)
from mavctl.link.geodesy import Home, global_from_ned, ned_from_global
from mavctl.model.settings import FenceAction, LinkLossAction, OffboardLossAction

FORCE_DISARM_MAGIC = 21196
_SENSORS = (
    mavlink.MAV_SYS_STATUS_SENSOR_3D_GYRO
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_ACCEL
    | mavlink.MAV_SYS_STATUS_SENSOR_3D_MAG
    | mavlink.MAV_SYS_STATUS_SENSOR_GPS
    | mavlink.MAV_SYS_STATUS_PREARM_CHECK
)
# default stream intervals [s] (vehicle time), changeable with SET_MESSAGE_INTERVAL
DEFAULT_INTERVALS = {
    "HEARTBEAT": 1.0,
    "SYS_STATUS": 1.0,
    "EXTENDED_SYS_STATE": 1.0,
    "GPS_RAW_INT": 0.2,
    "GLOBAL_POSITION_INT": 0.1,
    "HOME_POSITION": 2.0,
    "ATTITUDE": 0.05,
    "ATTITUDE_QUATERNION": 0.05,
    "LOCAL_POSITION_NED": 0.05,
    "VFR_HUD": 0.25,
    "ACTUATOR_OUTPUT_STATUS": 0.05,
    "MISSION_CURRENT": 1.0,
    "POSITION_TARGET_LOCAL_NED": 0.05,
}
# messages acted on only when addressed to this system/component (or broadcast); missions
# and parameters check their own addressing (mavctl.autopilot.mission, .param_protocol)
_TARGETED = (
    "COMMAND_LONG",
    "COMMAND_INT",
    "SET_MODE",
    "SET_POSITION_TARGET_LOCAL_NED",
    "SET_POSITION_TARGET_GLOBAL_INT",
)
_WALL_CLOCK_STREAMS = ("HEARTBEAT", "SYS_STATUS")  # also sent while vehicle time stalls
_IGNORE_POS, _IGNORE_VEL, _IGNORE_ACC = 0b111, 0b111000, 0b111000000
_IGNORE_YAW, _IGNORE_YAW_RATE = 1 << 10, 1 << 11
_I32 = (-(2**31), 2**31 - 1)
_U16 = (0, 2**16 - 1)
_U64 = (0, 2**64 - 1)
_F32_MAX = 3.4028234663852886e38


def _wire_int(x: float, limits: tuple[int, int] = _I32) -> int:
    """round(x) saturated to an integer field's range (NaN: 0): a runaway or garbage state
    is reported at the field's limit instead of making the message impossible to pack."""
    lo, hi = limits
    if x != x:
        return 0
    return lo if x <= lo else hi if x >= hi else int(round(x))


PARAM_ENCODING = ParamEncoding.BYTEWISE  # as PX4, so QGC/MAVSDK decode int parameters
_CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT  # the issue asks for it; floats are floats
    | param_capabilities(PARAM_ENCODING)
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
)


_OFFBOARD_LOSS_MODE = {
    OffboardLossAction.LAND: Mode.AUTO_LAND,
    OffboardLossAction.HOLD: Mode.AUTO_LOITER,
    OffboardLossAction.RTL: Mode.AUTO_RTL,
}
_LINK_LOSS_MODE = {
    LinkLossAction.DISABLED: None,
    LinkLossAction.HOLD: Mode.AUTO_LOITER,
    LinkLossAction.RTL: Mode.AUTO_RTL,
    LinkLossAction.LAND: Mode.AUTO_LAND,
}
_FENCE_MODE = {
    FenceAction.NONE: None,
    FenceAction.WARN: None,
    FenceAction.HOLD: Mode.AUTO_LOITER,
    FenceAction.RTL: Mode.AUTO_RTL,
    FenceAction.LAND: Mode.AUTO_LAND,
}


class OffboardTarget(NamedTuple):
    t_s: float  # vehicle time of arrival
    wall_s: float
    r0_G: Vec3
    v_G: Vec3
    moving: tuple[bool, bool, bool]
    psi: float | None
    yaw_rate: float | None  # about z_G [rad/s]


class Autopilot:
    """Modes, commands, failsafes and telemetry for one vehicle (system 1, component 1)."""

    def __init__(
        self, nr: int, home: Home, params: ParameterServer, sysid: int = 1, compid: int = 1
    ) -> None:
        self.nr = nr
        self.home = home
        self.home_set = False
        self.storage = None  # (gains file, service file) for PREFLIGHT_STORAGE
        self.params = params
        self.enc = mavlink.MAVLink(None, sysid, compid)
        self.missions = MissionServer(sysid, compid)
        self.nav = Navigator(home, self._nav_params())
        self.armed = False
        self.mode = Mode.AUTO_LOITER
        self.landed_state = mavlink.MAV_LANDED_STATE_ON_GROUND
        self.intervals = dict(DEFAULT_INTERVALS)
        self._next_due: dict[str, float] = {}
        self._offboard: OffboardTarget | None = None
        self._gcs_hb_wall: float | None = None
        self._gcs_lost = False
        self._fence_breached = False
        self._landed_since: float | None = None
        self._mission_state = mavlink.MISSION_STATE_NO_MISSION
        self._pending: list = []  # messages produced by update()
        self._airborne = False  # left the ground since arming
        self._nav_landed = False  # the navigator reported a touchdown
        self._armed_t = 0.0  # vehicle time of arming [s]
        self.setpoint: Setpoint | None = None  # the position command being flown

    # ------------------------------------------------------------------ helpers
    def _nav_params(self):
        from mavctl.autopilot.navigator import NavParams

        s = self.params.service
        return NavParams(
            cruise_speed_m_s=s.cruise_speed_m_s,
            takeoff_speed_m_s=s.takeoff_speed_m_s,
            land_speed_m_s=s.land_speed_m_s,
            takeoff_alt_m=s.takeoff_alt_m,
            rtl_return_alt_m=s.rtl_return_alt_m,
            acceptance_radius_m=s.acceptance_radius_m,
        )

    def set_state_rate(self, rate_hz: float) -> None:
        """Default rate [Hz] of the state streams (attitude, local position, outputs)."""
        for name in (
            "ATTITUDE",
            "ATTITUDE_QUATERNION",
            "LOCAL_POSITION_NED",
            "ACTUATOR_OUTPUT_STATUS",
        ):
            self.intervals[name] = 1.0 / rate_hz

    def service_changed(self) -> None:
        """A service parameter changed: the navigator takes the new speeds and altitudes."""
        self.nav.params = self._nav_params()
        self.nav.set_speed(self.nav.params.cruise_speed_m_s)

    def text(self, severity: int, text: str):
        return self.enc.statustext_encode(severity, text.encode()[:50])

    def ack(self, cmd: int, result: int, msg=None):
        src_sys = msg.get_srcSystem() if msg is not None else 0
        src_comp = msg.get_srcComponent() if msg is not None else 0
        return self.enc.command_ack_encode(cmd, result, 0, 0, src_sys, src_comp)

    @staticmethod
    def on_ground(state: VehicleState) -> bool:
        speed = math.sqrt(sum(v * v for v in state.v_G))
        return state.r_G[2] < 0.1 and speed < 0.5

    # ------------------------------------------------------------------ modes
    def set_mode(
        self, mode: Mode, state: VehicleState | None, now_wall: float, reason: str = ""
    ) -> tuple[bool, str]:
        """Switch mode; returns (accepted, why-not)."""
        if mode is Mode.OFFBOARD:
            if self._offboard is None or now_wall - self._offboard.wall_s > (
                self.params.service.offboard_loss_timeout_s
            ):
                return False, "Offboard refused: no setpoint stream"
        if mode is Mode.AUTO_MISSION and not self.missions.items:
            return False, "Mission refused: no mission uploaded"
        if state is None:
            if mode is self.mode:
                return True, ""
            self.mode = mode
            return True, ""
        self.mode = mode
        if mode in (Mode.AUTO_LOITER, Mode.POSCTL):
            self.nav.hold(state)
        elif mode is Mode.AUTO_TAKEOFF:
            self.nav.takeoff(state)
        elif mode is Mode.AUTO_LAND:
            self.nav.land(state)
        elif mode is Mode.AUTO_RTL:
            self.nav.rtl(state)
        elif mode is Mode.AUTO_MISSION:
            if self.armed:
                self.nav.start_mission(state, list(self.missions.items), self.missions.current_seq)
        if reason:
            self._pending.append(self.text(mavlink.MAV_SEVERITY_WARNING, reason))
        return True, ""

    def _failsafe(self, mode: Mode | None, state, now_wall: float, why: str) -> None:
        """Take the failsafe action `mode` (None: warn only), with a STATUSTEXT."""
        if mode is None:
            self._pending.append(self.text(mavlink.MAV_SEVERITY_WARNING, f"{why}: no action"))
            return
        self.set_mode(mode, state, now_wall, f"Failsafe: {why}, {mode.label}")

    # ------------------------------------------------------------------ GCS input
    def handle(self, msg, state: VehicleState | None, link_ok: bool, now_wall: float) -> list:
        kind = msg.get_type()
        out: list = []
        if kind in _TARGETED and not self._addressed_to_us(msg):
            return out  # for another system or component: not ours to act on
        if kind == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS:
                self._gcs_hb_wall = now_wall
                if self._gcs_lost:
                    self._gcs_lost = False
                    out.append(self.text(mavlink.MAV_SEVERITY_INFO, "GCS link regained"))
            return out
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            return self._command(msg, state, link_ok, now_wall)
        if kind == "SET_MODE":
            mode = Mode.from_custom_mode(msg.custom_mode)
            if mode is None:
                return [self.text(mavlink.MAV_SEVERITY_WARNING, "Mode unsupported")]
            ok, why = self.set_mode(mode, state, now_wall)
            return [] if ok else [self.text(mavlink.MAV_SEVERITY_WARNING, why)]
        if kind in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
            return self._position_target(msg, state, now_wall)
        if kind.startswith("MISSION_"):
            return self.missions.handle(msg, now_wall)
        if kind.startswith("PARAM_"):
            return self.params.handle(msg, now_wall)
        return out

    def _addressed_to_us(self, msg) -> bool:
        """target_system / target_component (where the message has them) are ours or 0
        (broadcast), as PX4's receiver checks them."""
        ts = getattr(msg, "target_system", 0)
        tc = getattr(msg, "target_component", 0)
        return ts in (0, self.enc.srcSystem) and tc in (0, self.enc.srcComponent)

    def _command(self, msg, state, link_ok, now_wall) -> list:
        cmd = msg.command
        is_int = msg.get_type() == "COMMAND_INT"
        p = [msg.param1, msg.param2, msg.param3, msg.param4]
        if is_int:
            x, y, z = msg.x * 1e-7, msg.y * 1e-7, msg.z  # lat, lon [deg], alt [m]
        else:
            x, y, z = msg.param5, msg.param6, msg.param7
        A = mavlink
        handler = {
            A.MAV_CMD_COMPONENT_ARM_DISARM: self._cmd_arm,
            A.MAV_CMD_NAV_TAKEOFF: self._cmd_takeoff,
            A.MAV_CMD_NAV_LAND: self._cmd_mode(Mode.AUTO_LAND),
            A.MAV_CMD_NAV_RETURN_TO_LAUNCH: self._cmd_mode(Mode.AUTO_RTL),
            A.MAV_CMD_MISSION_START: self._cmd_mission_start,
            A.MAV_CMD_DO_SET_MODE: self._cmd_set_mode,
            A.MAV_CMD_DO_REPOSITION: self._cmd_reposition,
            A.MAV_CMD_DO_CHANGE_SPEED: self._cmd_change_speed,
            A.MAV_CMD_SET_MESSAGE_INTERVAL: self._cmd_interval,
            A.MAV_CMD_REQUEST_MESSAGE: self._cmd_request_message,
            A.MAV_CMD_GET_HOME_POSITION: self._cmd_get_home,
            A.MAV_CMD_DO_SET_HOME: self._cmd_set_home,
            A.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: self._cmd_capabilities,
            A.MAV_CMD_DO_SET_MISSION_CURRENT: self._cmd_set_mission_current,
            A.MAV_CMD_PREFLIGHT_STORAGE: self._cmd_storage,
        }.get(cmd)
        if handler is None:
            return [self.ack(cmd, A.MAV_RESULT_UNSUPPORTED, msg)]
        try:
            result, extra = handler(p, (x, y, z), state, link_ok, now_wall)
        except (ValueError, OverflowError):  # e.g. NaN where an integer is expected
            return [
                self.ack(cmd, A.MAV_RESULT_DENIED, msg),
                self.text(A.MAV_SEVERITY_WARNING, f"Command {cmd}: invalid parameter"),
            ]
        return [self.ack(cmd, result, msg)] + extra

    def _cmd_arm(self, p, xyz, state, link_ok, now_wall):
        A = mavlink
        if p[0] == 1.0:
            if not link_ok or state is None:
                return A.MAV_RESULT_TEMPORARILY_REJECTED, [
                    self.text(A.MAV_SEVERITY_CRITICAL, "Arming denied: no vehicle state")
                ]
            if self.mode is Mode.OFFBOARD and self._offboard is None:
                return A.MAV_RESULT_DENIED, [
                    self.text(A.MAV_SEVERITY_CRITICAL, "Arming denied: no offboard setpoint")
                ]
            if not self.armed:
                self.armed = True
                self._landed_since = None
                self._airborne = False
                self._armed_t = state.t_s
                if not self.home_set:
                    self._set_home_here(state)
                if self.mode is Mode.AUTO_MISSION:
                    self.nav.start_mission(
                        state, list(self.missions.items), self.missions.current_seq
                    )
                elif self.mode is not Mode.OFFBOARD:
                    self.nav.hold(state)
            return A.MAV_RESULT_ACCEPTED, [self.text(A.MAV_SEVERITY_INFO, "Armed")]
        if p[0] == 0.0:
            forced = int(p[1]) == FORCE_DISARM_MAGIC
            if self.armed and not forced and state is not None and not self.on_ground(state):
                return A.MAV_RESULT_DENIED, [
                    self.text(A.MAV_SEVERITY_WARNING, "Disarm denied: vehicle in the air")
                ]
            self.armed = False
            return A.MAV_RESULT_ACCEPTED, [self.text(A.MAV_SEVERITY_INFO, "Disarmed")]
        return A.MAV_RESULT_DENIED, []

    def adopt_flight(self, state: VehicleState) -> list:
        """The vehicle reports itself armed when this controller starts (a controller
        restarted mid-flight): take over armed, in Hold (AUTO_LOITER) at the current position
        and heading. Home stays the local origin, so RTL still returns there."""
        self.armed = True
        self.mode = Mode.AUTO_LOITER
        self._airborne = not self.on_ground(state)
        self._armed_t = state.t_s
        self._landed_since = None
        if not self.home_set:
            self._move_home(self.home)
        self.nav.hold(state)
        return [self.text(mavlink.MAV_SEVERITY_WARNING, "Vehicle armed at start: holding")]

    def terminate(self) -> None:
        """Flight termination (the controller cannot fly on): disarm now, in the air or
        not; the rotor commands go to zero. The mode is kept (PX4 keeps it too)."""
        self.armed = False
        self.setpoint = None

    def _cmd_mode(self, mode: Mode):
        def run(p, xyz, state, link_ok, now_wall):
            if not self.armed:
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED, [
                    self.text(mavlink.MAV_SEVERITY_WARNING, f"{mode.label} denied: disarmed")
                ]
            ok, why = self.set_mode(mode, state, now_wall)
            if not ok:
                return mavlink.MAV_RESULT_DENIED, [self.text(mavlink.MAV_SEVERITY_WARNING, why)]
            return mavlink.MAV_RESULT_ACCEPTED, []

        return run

    def _cmd_takeoff(self, p, xyz, state, link_ok, now_wall):
        A = mavlink
        if not self.armed or state is None:
            return A.MAV_RESULT_TEMPORARILY_REJECTED, [
                self.text(A.MAV_SEVERITY_WARNING, "Takeoff denied: disarmed")
            ]
        alt_amsl = xyz[2]
        alt = alt_amsl - self.home.alt_m if math.isfinite(alt_amsl) else None
        if alt is not None and not alt > 0:
            return A.MAV_RESULT_DENIED, [
                self.text(A.MAV_SEVERITY_WARNING, "Takeoff denied: altitude below home")
            ]
        self.mode = Mode.AUTO_TAKEOFF
        self.nav.takeoff(state, alt)
        return A.MAV_RESULT_ACCEPTED, []

    def _cmd_mission_start(self, p, xyz, state, link_ok, now_wall):
        A = mavlink
        if not self.missions.items:
            return A.MAV_RESULT_DENIED, [
                self.text(A.MAV_SEVERITY_WARNING, "Mission start denied: no mission")
            ]
        first = int(p[0]) if math.isfinite(p[0]) else 0
        if 0 < first < len(self.missions.items):
            self.missions.set_current(first)
        ok, why = self.set_mode(Mode.AUTO_MISSION, state, now_wall)
        return (
            (A.MAV_RESULT_ACCEPTED, [])
            if ok
            else (A.MAV_RESULT_DENIED, [self.text(A.MAV_SEVERITY_WARNING, why)])
        )

    def _cmd_set_mode(self, p, xyz, state, link_ok, now_wall):
        A = mavlink
        if not int(p[0]) & A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return A.MAV_RESULT_UNSUPPORTED, [
                self.text(A.MAV_SEVERITY_WARNING, "Only PX4 custom modes are supported")
            ]
        mode = Mode.from_main_sub(int(p[1]), int(p[2]))
        if mode is None:
            return A.MAV_RESULT_UNSUPPORTED, [
                self.text(A.MAV_SEVERITY_WARNING, f"Mode {int(p[1])}/{int(p[2])} unsupported")
            ]
        ok, why = self.set_mode(mode, state, now_wall)
        return (
            (A.MAV_RESULT_ACCEPTED, [])
            if ok
            else (A.MAV_RESULT_DENIED, [self.text(A.MAV_SEVERITY_WARNING, why)])
        )

    def _cmd_reposition(self, p, xyz, state, link_ok, now_wall):
        A = mavlink
        if not self.armed or state is None:
            return A.MAV_RESULT_TEMPORARILY_REJECTED, []
        lat, lon, alt = xyz
        if not (math.isfinite(lat) and math.isfinite(lon)):
            return A.MAV_RESULT_DENIED, [
                self.text(A.MAV_SEVERITY_WARNING, "Reposition denied: no position")
            ]
        alt = alt if math.isfinite(alt) else self.home.alt_m + state.r_G[2]
        target = vec_g_from_ned(ned_from_global(self.home, lat, lon, alt))
        speed = p[0] if p[0] > 0 else None
        yaw = heading_g_from_yaw_ned(math.radians(p[3])) if math.isfinite(p[3]) else None
        self.mode = Mode.AUTO_LOITER
        self.nav.goto(state, target, speed, yaw)
        return A.MAV_RESULT_ACCEPTED, []

    def _cmd_change_speed(self, p, xyz, state, link_ok, now_wall):
        if not p[1] > 0:
            return mavlink.MAV_RESULT_DENIED, []
        self.nav.set_speed(p[1])
        return mavlink.MAV_RESULT_ACCEPTED, []

    def _cmd_interval(self, p, xyz, state, link_ok, now_wall):
        name = mavlink.mavlink_map[int(p[0])].name if int(p[0]) in mavlink.mavlink_map else ""
        if name not in DEFAULT_INTERVALS:
            return mavlink.MAV_RESULT_UNSUPPORTED, []
        us = p[1]
        if us != us:  # NaN: not an interval
            return mavlink.MAV_RESULT_DENIED, []
        if us == 0:
            self.intervals[name] = DEFAULT_INTERVALS[name]
        elif us < 0:
            self.intervals[name] = math.inf
        else:
            self.intervals[name] = us * 1e-6
        self._next_due.pop(name, None)
        return mavlink.MAV_RESULT_ACCEPTED, []

    def _cmd_request_message(self, p, xyz, state, link_ok, now_wall):
        msg_id = int(p[0])
        if msg_id == mavlink.MAVLINK_MSG_ID_AUTOPILOT_VERSION:
            return mavlink.MAV_RESULT_ACCEPTED, [self._autopilot_version()]
        name = mavlink.mavlink_map[msg_id].name if msg_id in mavlink.mavlink_map else ""
        if name in DEFAULT_INTERVALS and state is not None:
            return mavlink.MAV_RESULT_ACCEPTED, self._stream(name, state, (0.0,) * self.nr)
        return mavlink.MAV_RESULT_UNSUPPORTED, []

    def _cmd_get_home(self, p, xyz, state, link_ok, now_wall):
        if state is None:
            return mavlink.MAV_RESULT_TEMPORARILY_REJECTED, []
        return mavlink.MAV_RESULT_ACCEPTED, self._stream("HOME_POSITION", state, ())

    def _cmd_set_home(self, p, xyz, state, link_ok, now_wall):
        if p[0] == 1.0:
            if state is None:
                return mavlink.MAV_RESULT_TEMPORARILY_REJECTED, []
            self._set_home_here(state)
        else:
            lat, lon, alt = xyz
            if not all(math.isfinite(v) for v in (lat, lon, alt)):
                return mavlink.MAV_RESULT_DENIED, []
            if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0):
                return mavlink.MAV_RESULT_DENIED, []  # not a place on Earth
            self._move_home(Home(lat, lon, alt))
        return mavlink.MAV_RESULT_ACCEPTED, self._stream("HOME_POSITION", state, ()) if (
            state is not None
        ) else []

    def _cmd_set_mission_current(self, p, xyz, state, link_ok, now_wall):
        result, msgs = self.missions.set_current_command(p[0], p[1])
        if (
            result == mavlink.MAV_RESULT_ACCEPTED
            and self.mode is Mode.AUTO_MISSION
            and (self.armed and state is not None)
        ):
            self.nav.start_mission(state, list(self.missions.items), self.missions.current_seq)
        return result, msgs

    def _cmd_storage(self, p, xyz, state, link_ok, now_wall):
        """PREFLIGHT_STORAGE param1: 0 = load the parameters from the files, 1 = save them.

        The files are `storage` = (gains file, service file), in the params/ schemas.
        """
        A = mavlink
        if self.storage is None or int(p[0]) not in (0, 1):
            return A.MAV_RESULT_UNSUPPORTED, []
        if self.armed:
            return A.MAV_RESULT_TEMPORARILY_REJECTED, [
                self.text(A.MAV_SEVERITY_WARNING, "Parameter storage: disarm first")
            ]
        gains_path, service_path = self.storage
        try:
            if int(p[0]) == 1:
                self.params.save(gains_path, service_path)
                return A.MAV_RESULT_ACCEPTED, [self.text(A.MAV_SEVERITY_INFO, "Parameters saved")]
            from mavctl.model.loader import load_gains, load_service_settings

            loaded = ParameterServer(load_gains(gains_path), load_service_settings(service_path))
        except (OSError, ValueError) as exc:
            return A.MAV_RESULT_FAILED, [
                self.text(A.MAV_SEVERITY_ERROR, f"Parameter storage: {exc}"[-50:])
            ]
        out = []
        for name, value in loaded.values().items():
            if value != self.params.value(name):
                why = self.params.set(name, value)
                if why is not None:
                    out.append(self.text(A.MAV_SEVERITY_WARNING, f"{name}: {why}"))
        return A.MAV_RESULT_ACCEPTED, out + [self.text(A.MAV_SEVERITY_INFO, "Parameters loaded")]

    def _cmd_capabilities(self, p, xyz, state, link_ok, now_wall):
        return mavlink.MAV_RESULT_ACCEPTED, [self._autopilot_version()]

    def _set_home_here(self, state: VehicleState) -> None:
        lat, lon, alt = global_from_ned(self.home, *vec_ned_from_g(state.r_G))
        self._move_home(Home(lat, lon, alt))

    def _move_home(self, home: Home) -> None:
        """Home is the RTL target and HOME_POSITION; the local frame's origin (G) stays."""
        self.home_set = True
        self.rtl_home = home
        self.nav.home_G = vec_g_from_ned(
            ned_from_global(self.home, home.lat_deg, home.lon_deg, home.alt_m)
        )

    # ------------------------------------------------------------------ offboard
    def _position_target(self, msg, state, now_wall) -> list:
        A = mavlink
        mask = msg.type_mask
        frame = msg.coordinate_frame
        use_pos = [not mask & (1 << i) for i in range(3)]
        use_vel = [not mask & (1 << (3 + i)) for i in range(3)]
        use_yaw, use_rate = not mask & _IGNORE_YAW, not mask & _IGNORE_YAW_RATE
        if msg.get_type() == "SET_POSITION_TARGET_GLOBAL_INT":
            if frame not in (A.MAV_FRAME_GLOBAL_INT, A.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT):
                return [self.text(A.MAV_SEVERITY_WARNING, f"Setpoint frame {frame} unsupported")]
            alt = msg.alt + (
                self.home.alt_m if frame == A.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT else 0.0
            )
            pos = vec_g_from_ned(
                ned_from_global(self.home, msg.lat_int * 1e-7, msg.lon_int * 1e-7, alt)
            )
            vel = vec_g_from_ned((msg.vx, msg.vy, msg.vz))
        elif frame == A.MAV_FRAME_LOCAL_NED:
            pos = vec_g_from_ned((msg.x, msg.y, msg.z))
            vel = vec_g_from_ned((msg.vx, msg.vy, msg.vz))
        elif frame == A.MAV_FRAME_BODY_NED and state is not None:
            # offsets/velocities in a frame rotated by the vehicle's heading (PX4 BODY_NED)
            psi = heading_of(state.q_GB)
            c, s = math.cos(psi), math.sin(psi)

            def rot(v):
                g = vec_g_from_ned(v)
                return (c * g[0] - s * g[1], s * g[0] + c * g[1], g[2])

            off = rot((msg.x, msg.y, msg.z))
            pos = tuple(r + o for r, o in zip(state.r_G, off, strict=True))
            vel = rot((msg.vx, msg.vy, msg.vz))
        else:
            return [self.text(A.MAV_SEVERITY_WARNING, f"Setpoint frame {frame} unsupported")]
        if not any(use_pos) and not any(use_vel):
            return [self.text(A.MAV_SEVERITY_WARNING, "Setpoint needs position or velocity")]
        if any(use_pos) and not all(use_pos):
            return [self.text(A.MAV_SEVERITY_WARNING, "Setpoint: partial position unsupported")]
        used = [v for v, u in zip(pos, use_pos, strict=True) if u]
        used += [v for v, u in zip(vel, use_vel, strict=True) if u]
        used += [msg.yaw] if use_yaw else []
        used += [msg.yaw_rate] if use_rate else []
        if not all(math.isfinite(x) for x in used):
            return [self.text(A.MAV_SEVERITY_WARNING, "Setpoint rejected: NaN or inf")]
        t = state.t_s if state is not None else 0.0
        prev = self._offboard_setpoint(t) if self._offboard is not None else None
        current = prev.r_G if prev is not None else (state.r_G if state is not None else pos)
        r0 = tuple(pv if u else c for pv, u, c in zip(pos, use_pos, current, strict=True))
        v = tuple(vv if u else 0.0 for vv, u in zip(vel, use_vel, strict=True))
        moving = tuple(uv and not up for up, uv in zip(use_pos, use_vel, strict=True))
        psi = (
            heading_g_from_yaw_ned(msg.yaw)
            if use_yaw
            else (prev.psi_rad if prev is not None else (heading_of(state.q_GB) if state else 0.0))
        )
        rate = -msg.yaw_rate if use_rate and not use_yaw else None
        self._offboard = OffboardTarget(t, now_wall, r0, v, moving, psi, rate)
        return []

    def _offboard_setpoint(self, t_s: float) -> Setpoint:
        o = self._offboard
        dt = max(0.0, t_s - o.t_s)
        r = tuple(
            r0 + v * dt if m else r0 for r0, v, m in zip(o.r0_G, o.v_G, o.moving, strict=True)
        )
        psi = o.psi + (o.yaw_rate * dt if o.yaw_rate is not None else 0.0)
        return Setpoint(r_G=r, v_G=o.v_G, psi_rad=psi)

    # ------------------------------------------------------------------ update
    def tick(self, now_wall: float) -> list:
        """Protocol housekeeping on the wall clock: mission retries, parameter streaming."""
        out, self._pending = self._pending, []
        return out + self.missions.tick(now_wall) + self.params.tick(now_wall)

    def update(self, state: VehicleState | None, now_wall: float) -> tuple[Setpoint | None, list]:
        """Mode logic for one control step: the setpoint to fly (None: disarmed); it is
        kept as `setpoint` for the POSITION_TARGET_LOCAL_NED stream."""
        sp, out = self._update(state, now_wall)
        self.setpoint = sp
        return sp, out

    def _update(self, state: VehicleState | None, now_wall: float) -> tuple[Setpoint | None, list]:
        out, self._pending = self._pending, []
        if state is None:
            return None, out
        s = self.params.service
        self.landed_state = self._landed_state(state)
        if not self.armed:
            return None, out
        # failsafes
        if self.mode is Mode.OFFBOARD and (
            self._offboard is None or now_wall - self._offboard.wall_s > s.offboard_loss_timeout_s
        ):
            self._failsafe(
                _OFFBOARD_LOSS_MODE[s.offboard_loss_action], state, now_wall, "offboard lost"
            )
        if (
            self._gcs_hb_wall is not None
            and not self._gcs_lost
            and now_wall - self._gcs_hb_wall > s.gcs_loss_timeout_s
        ):
            self._gcs_lost = True
            if not self.on_ground(state):
                self._failsafe(_LINK_LOSS_MODE[s.gcs_loss_action], state, now_wall, "GCS lost")
        fence = self._fence_violated(state)
        if fence and not self._fence_breached and self.mode not in (Mode.AUTO_RTL, Mode.AUTO_LAND):
            self._fence_breached = True
            self._failsafe(_FENCE_MODE[s.fence_action], state, now_wall, f"geofence {fence}")
        elif not fence:
            self._fence_breached = False
        out += self._pending
        self._pending = []
        # setpoint
        if self.mode is Mode.OFFBOARD and self._offboard is not None:
            sp = self._offboard_setpoint(state.t_s)
        else:
            nav = self.nav.update(state)
            sp = nav.setpoint
            for ev in nav.events:
                out += self._nav_event(ev, state, now_wall)
        # auto-disarm if armed but never took off (COM_DISARM_PRFLT)
        if not self.on_ground(state):
            self._airborne = True
        elif (
            not self._airborne
            and s.disarm_preflight_s >= 0
            and state.t_s - self._armed_t > s.disarm_preflight_s
        ):
            self.armed = False
            out.append(self.text(mavlink.MAV_SEVERITY_INFO, "No takeoff: disarmed"))
            return None, out
        # auto-disarm after landing
        if self.on_ground(state) and self.mode in (
            Mode.AUTO_LAND,
            Mode.AUTO_RTL,
            Mode.AUTO_MISSION,
        ):
            if self._landed_since is None:
                self._landed_since = state.t_s
            elif (
                s.disarm_land_delay_s >= 0
                and self._nav_landed
                and state.t_s - self._landed_since > s.disarm_land_delay_s
            ):
                self.armed = False
                self._landed_since = None
                out.append(self.text(mavlink.MAV_SEVERITY_INFO, "Landed: disarmed"))
                return None, out
        else:
            self._landed_since = None
        return sp, out

    def _nav_event(self, ev, state, now_wall) -> list:
        if isinstance(ev, TakeoffComplete) and self.mode is Mode.AUTO_TAKEOFF:
            self.set_mode(Mode.AUTO_LOITER, state, now_wall)
            return []
        if isinstance(ev, Landed):
            self._nav_landed = True
            return []
        name = type(ev).__name__
        if name == "ItemReached":
            return [self.missions.item_reached_msg(ev.seq)]
        if name == "CurrentItem":
            self.missions.set_current(ev.seq)
            return [
                self.missions.mission_current_msg(self._mission_state_now(), self._mission_mode())
            ]
        if name == "MissionFinished":
            self._mission_state = mavlink.MISSION_STATE_COMPLETE
            return [
                self.missions.mission_current_msg(
                    mavlink.MISSION_STATE_COMPLETE, self._mission_mode()
                )
            ]
        return []

    def _mission_mode(self) -> int:
        """MISSION_CURRENT.mission_mode: 0 no mission, 1 in mission mode, 2 suspended."""
        if not self.missions.items:
            return 0
        return 1 if self.mode is Mode.AUTO_MISSION else 2

    def _mission_state_now(self) -> int:
        if not self.missions.items:
            return mavlink.MISSION_STATE_NO_MISSION
        if self.mode is Mode.AUTO_MISSION and self.armed:
            self._mission_state = mavlink.MISSION_STATE_ACTIVE
        elif self._mission_state == mavlink.MISSION_STATE_ACTIVE:
            self._mission_state = mavlink.MISSION_STATE_PAUSED
        elif self._mission_state == mavlink.MISSION_STATE_NO_MISSION:
            self._mission_state = mavlink.MISSION_STATE_NOT_STARTED
        return self._mission_state

    def _fence_violated(self, state) -> str:
        s = self.params.service
        horizontal = math.hypot(state.r_G[0], state.r_G[1])
        if s.fence_max_hor_dist_m > 0 and horizontal > s.fence_max_hor_dist_m:
            return f"{horizontal:.0f} m from home"
        if s.fence_max_ver_dist_m > 0 and state.r_G[2] > s.fence_max_ver_dist_m:
            return f"altitude {state.r_G[2]:.0f} m"
        return ""

    def _landed_state(self, state) -> int:
        if not self.armed or self.on_ground(state):
            self._nav_landed = self._nav_landed if self.armed else False
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        if self.mode is Mode.AUTO_TAKEOFF:
            return mavlink.MAV_LANDED_STATE_TAKEOFF
        if self.mode is Mode.AUTO_LAND or (self.mode is Mode.AUTO_RTL and state.v_G[2] < -0.2):
            return mavlink.MAV_LANDED_STATE_LANDING
        self._nav_landed = False
        return mavlink.MAV_LANDED_STATE_IN_AIR

    # ------------------------------------------------------------------ telemetry
    def telemetry(
        self,
        state: VehicleState | None,
        now_wall: float,
        t_stalled: bool,
        controls: tuple[float, ...],
        link_ok: bool,
    ) -> list:
        """Streams that are due (vehicle time; HEARTBEAT and SYS_STATUS also on wall time)."""
        out = []
        for name, interval in self.intervals.items():
            if not math.isfinite(interval):
                continue
            on_wall = name in _WALL_CLOCK_STREAMS
            if state is None and not on_wall:
                continue
            clock = now_wall if on_wall else state.t_s
            due = self._next_due.get(name, -math.inf)
            # due, or the clock went back (a restarted vehicle): send and reschedule
            if clock >= due or clock < due - interval - 1.0:
                self._next_due[name] = clock + interval
                out += self._stream(name, state, controls, link_ok)
            elif t_stalled and not on_wall and now_wall >= self._next_due.get(name + "@wall", 0.0):
                # vehicle time stalled (lockstep vehicle waiting to be armed): 1 Hz anyway
                self._next_due[name + "@wall"] = now_wall + 1.0
                out += self._stream(name, state, controls, link_ok)
        return out

    def _stream(self, name, state, controls, link_ok=True) -> list:
        e = self.enc
        A = mavlink
        if name == "HEARTBEAT":
            status = A.MAV_STATE_ACTIVE if self.armed else A.MAV_STATE_STANDBY
            if self._gcs_lost or self._fence_breached or not link_ok:
                status = A.MAV_STATE_CRITICAL
            return [
                e.heartbeat_encode(
                    mav_type_for(self.nr),
                    A.MAV_AUTOPILOT_PX4,
                    base_mode(self.mode, self.armed),
                    self.mode.custom_mode,
                    status,
                )
            ]
        if name == "SYS_STATUS":
            health = _SENSORS if link_ok and state is not None else 0
            return [e.sys_status_encode(_SENSORS, _SENSORS, health, 0, 0, -1, -1, 0, 0, 0, 0, 0, 0)]
        if state is None:
            return []
        t_ms = int(round(state.t_s * 1000)) & 0xFFFFFFFF
        r, v = vec_ned_from_g(state.r_G), vec_ned_from_g(state.v_G)
        q = quat_ned_frd_from_gb(state.q_GB)
        roll, pitch, yaw = euler_ned_from_quat(q)
        w = vec_frd_from_flu(state.Omega_B)
        lat, lon, alt = global_from_ned(self.home, *r)
        rel_alt = -r[2]
        heading_cdeg = int(round(math.degrees(yaw) % 360 * 100)) % 36000
        if name == "ATTITUDE":
            return [e.attitude_encode(t_ms, roll, pitch, yaw, *w)]
        if name == "ATTITUDE_QUATERNION":
            return [e.attitude_quaternion_encode(t_ms, *q, *w, (1.0, 0.0, 0.0, 0.0))]
        if name == "LOCAL_POSITION_NED":
            return [e.local_position_ned_encode(t_ms, *r, *v)]
        if name == "GLOBAL_POSITION_INT":
            return [
                e.global_position_int_encode(
                    t_ms,
                    _wire_int(lat * 1e7),
                    _wire_int(lon * 1e7),
                    _wire_int(alt * 1000),
                    _wire_int(rel_alt * 1000),
                    *(max(-32768, min(32767, int(round(c * 100)))) for c in v),
                    heading_cdeg,
                )
            ]
        if name == "GPS_RAW_INT":
            speed = math.hypot(v[0], v[1])
            cog = int(round(math.degrees(math.atan2(v[1], v[0])) % 360 * 100)) % 36000
            return [
                e.gps_raw_int_encode(
                    _wire_int(state.t_s * 1e6, _U64),
                    A.GPS_FIX_TYPE_3D_FIX,
                    _wire_int(lat * 1e7),
                    _wire_int(lon * 1e7),
                    _wire_int(alt * 1000),
                    80,
                    120,
                    _wire_int(speed * 100, _U16),
                    cog if speed > 0.2 else 65535,
                    16,
                )
            ]
        if name == "HOME_POSITION":
            home = getattr(self, "rtl_home", self.home)
            hn = ned_from_global(self.home, home.lat_deg, home.lon_deg, home.alt_m)
            return [
                e.home_position_encode(
                    _wire_int(home.lat_deg * 1e7),
                    _wire_int(home.lon_deg * 1e7),
                    _wire_int(home.alt_m * 1000),
                    hn[0],
                    hn[1],
                    hn[2],
                    (1.0, 0.0, 0.0, 0.0),
                    0.0,
                    0.0,
                    0.0,
                    _wire_int(state.t_s * 1e6, _U64),
                )
            ]
        if name == "EXTENDED_SYS_STATE":
            return [e.extended_sys_state_encode(A.MAV_VTOL_STATE_UNDEFINED, self.landed_state)]
        if name == "VFR_HUD":
            ground = min(math.hypot(v[0], v[1]), _F32_MAX)  # a float32 field
            thr = int(round(100 * sum(controls) / max(1, len(controls))))
            return [e.vfr_hud_encode(ground, ground, heading_cdeg // 100, thr, alt, -v[2])]
        if name == "ACTUATOR_OUTPUT_STATUS":
            outs = list(controls) + [0.0] * (32 - len(controls))
            return [
                e.actuator_output_status_encode(
                    _wire_int(state.t_s * 1e6, _U64), (1 << self.nr) - 1, outs
                )
            ]
        if name == "POSITION_TARGET_LOCAL_NED":
            sp = self.setpoint
            if sp is None:  # disarmed: no target (as PX4)
                return []
            return [
                e.position_target_local_ned_encode(
                    t_ms,
                    A.MAV_FRAME_LOCAL_NED,
                    _IGNORE_ACC | _IGNORE_YAW_RATE,
                    *vec_ned_from_g(sp.r_G),
                    *vec_ned_from_g(sp.v_G),
                    0.0,
                    0.0,
                    0.0,
                    yaw_ned_from_heading_g(sp.psi_rad),
                    0.0,
                )
            ]
        if name == "MISSION_CURRENT":
            return [
                self.missions.mission_current_msg(self._mission_state_now(), self._mission_mode())
            ]
        return []

    def _autopilot_version(self):
        return self.enc.autopilot_version_encode(
            _CAPABILITIES,
            (1 << 24) | (15 << 16),
            0,
            0,
            0,
            bytes(8),
            bytes(8),
            bytes(8),
            0,
            0,
            1,
            bytes(18),
        )
