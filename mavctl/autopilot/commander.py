"""The ground-station face of mavctl: a PX4-like autopilot (pure logic, no sockets or clocks).

Towards QGroundControl, MAVProxy and MAVSDK it behaves as PX4 does (see README, "PX4
compatibility"): HEARTBEAT with MAV_AUTOPILOT_PX4 and PX4's custom_mode, component 1, the
command, mission and parameter protocols, and the telemetry those tools need. Commands are
accepted from any system id.

`handle(msg, state, now)` reacts to one GCS message; `update(state, now)` runs the mode
logic (navigator, offboard, failsafes, auto-disarm) and returns the position setpoint to
fly, or None when disarmed; `telemetry(state, now, controls)` returns the due streams.
Every method returns the pymavlink messages to send; the service owns the link.

The pieces, each in its own module and each a table where the old code switched:
- mavctl.autopilot.flight_modes: one object per PX4 mode (`FLIGHT_MODES`);
- mavctl.autopilot.commands: one handler per MAV_CMD (`COMMANDS`);
- mavctl.autopilot.streams: one encoder per telemetry message (`STREAMS`);
- mavctl.autopilot.failsafes: offboard loss, GCS link loss, geofence, low battery (each
  with a STATUSTEXT and a visible mode change); `battery` is the vehicle's last
  BATTERY_STATUS (set by the service, mavctl.link.battery);
- mavctl.autopilot.offboard: SET_POSITION_TARGET_* decoding;
- mavctl.autopilot.param_storage: PREFLIGHT_STORAGE's files (the commander opens none).

Auto-disarm: COM_DISARM_LAND seconds after landing; COM_DISARM_PRFLT seconds after arming
if the vehicle never left the ground.
"""

from __future__ import annotations

import math

from mavctl.autopilot.commands import FORCE_DISARM_MAGIC, run_command
from mavctl.autopilot.failsafes import FailsafeInputs, Failsafes
from mavctl.autopilot.flight_modes import FLIGHT_MODES
from mavctl.autopilot.geofence import FenceArea, fence_areas
from mavctl.autopilot.jerk_limited import JerkLimits
from mavctl.autopilot.mission import MissionServer
from mavctl.autopilot.navigator import (
    CurrentItem,
    ItemReached,
    Landed,
    MissionFinished,
    NavEvent,
    Navigator,
    NavParams,
    TakeoffComplete,
)
from mavctl.autopilot.offboard import JumpSmoother, OffboardTarget, decode_target
from mavctl.autopilot.param_protocol import ParamEncoding, ParameterServer, param_capabilities
from mavctl.autopilot.param_storage import ParamStorage, as_storage
from mavctl.autopilot.px4_modes import Mode
from mavctl.autopilot.streams import (
    DEFAULT_INTERVALS,
    STATE_STREAMS,
    STREAMS,
    Stream,
    encode_stream,
)
from mavctl.core.state import Setpoint, VehicleState
from mavctl.link.battery import BatteryReport
from mavctl.link.dialect import MAVLink_protocol_version_message, mavlink
from mavctl.link.frames import vec_g_from_ned, vec_ned_from_g
from mavctl.link.geodesy import Home, global_from_ned, ned_from_global
from mavctl.model.settings import AutoMode

__all__ = ["DEFAULT_INTERVALS", "FORCE_DISARM_MAGIC", "PARAM_ENCODING", "Autopilot"]

# messages acted on only when addressed to this system/component (or broadcast); missions
# and parameters check their own addressing (mavctl.autopilot.mission, .param_protocol)
_TARGETED = (
    "COMMAND_LONG",
    "COMMAND_INT",
    "SET_MODE",
    "SET_POSITION_TARGET_LOCAL_NED",
    "SET_POSITION_TARGET_GLOBAL_INT",
)

PARAM_ENCODING = ParamEncoding.BYTEWISE  # as PX4, so QGC/MAVSDK decode int parameters
_CAPABILITIES = (
    mavlink.MAV_PROTOCOL_CAPABILITY_MAVLINK2
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT  # the issue asks for it; floats are floats
    | param_capabilities(PARAM_ENCODING)
    | mavlink.MAV_PROTOCOL_CAPABILITY_COMMAND_INT
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_LOCAL_NED
    | mavlink.MAV_PROTOCOL_CAPABILITY_SET_POSITION_TARGET_GLOBAL_INT
    # --- fence slice (issue 15): fence and rally plans (mavctl.autopilot.mission)
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_FENCE
    | mavlink.MAV_PROTOCOL_CAPABILITY_MISSION_RALLY
)
# --- qgc: each bit above checked against the code: MAVLINK2 (MAVLink 2 framing,
# PROTOCOL_VERSION 200), MISSION_INT (MISSION_ITEM_INT both ways), COMMAND_INT
# (commands.run_command), PARAM_* (param_protocol), SET_POSITION_TARGET_* (offboard).
# Not set, because not supported: MISSION_FLOAT (downloads always answer MISSION_ITEM_INT),
# SET_ATTITUDE_TARGET, FTP, TERRAIN, FLIGHT_TERMINATION (no DO_FLIGHTTERMINATION),
# COMPASS_CALIBRATION, FLIGHT_INFORMATION. MISSION_FENCE / MISSION_RALLY: the fence slice.


class Autopilot:
    """Modes, commands, failsafes and telemetry for one vehicle (system 1, component 1)."""

    def __init__(
        self, nr: int, home: Home, params: ParameterServer, sysid: int = 1, compid: int = 1
    ) -> None:
        self.nr = nr
        self.home = home
        self.home_set = False
        self.rtl_home: Home | None = None  # DO_SET_HOME / arming (None: the origin of G)
        self._storage: ParamStorage | None = None
        self.params = params
        self.enc = mavlink.MAVLink(None, sysid, compid)
        self.missions = MissionServer(sysid, compid, on_plan_changed=self._plan_changed)
        self.fence_areas: tuple[FenceArea, ...] = ()  # the fence plan's areas, G
        self.nav = Navigator(home, self._nav_params())
        self.nav.rtl_type = self.params.service.rtl_type
        self.armed = False
        self.mode = Mode.AUTO_LOITER
        self.landed_state = mavlink.MAV_LANDED_STATE_ON_GROUND
        self.intervals = dict(DEFAULT_INTERVALS)
        self._next_due: dict[str, float] = {}
        self.offboard: OffboardTarget | None = None
        self.jump_smoother = JumpSmoother()  # offboard position-only jumps, jerk-limited
        self.failsafes = Failsafes()
        self.battery: BatteryReport | None = None  # the vehicle's last BATTERY_STATUS
        self._landed_since: float | None = None
        self._mission_state = mavlink.MISSION_STATE_NO_MISSION
        self._pending: list = []  # messages produced by update()
        self._airborne = False  # left the ground since arming
        self._nav_landed = False  # the navigator reported a touchdown
        self._armed_t = 0.0  # vehicle time of arming [s]
        self.setpoint: Setpoint | None = None  # the position command being flown
        self.takeoff_alt_m: float | None = None  # NAV_TAKEOFF's height above home [m]

    # ------------------------------------------------------------------ helpers
    @property
    def storage(self) -> ParamStorage | None:
        """Where PREFLIGHT_STORAGE saves and loads (None: unsupported); may be set to a
        (gains file, service file) pair (mavctl.autopilot.param_storage.ParamFiles)."""
        return self._storage

    @storage.setter
    def storage(self, value) -> None:
        self._storage = as_storage(value)

    @property
    def battery_level(self) -> int:
        """The low-battery failsafe's level (0 none, 1 low, 2 critical, 3 emergency)."""
        return self.failsafes.battery_level

    @property
    def _gcs_hb_wall(self) -> float | None:
        """Wall time [s] of the last GCS HEARTBEAT (None: none seen yet)."""
        return self.failsafes.gcs_hb_wall

    @property
    def critical(self) -> bool:
        return self.failsafes.critical

    @property
    def home_position(self) -> Home:
        return self.home if self.rtl_home is None else self.rtl_home

    def _nav_params(self) -> NavParams:
        s = self.params.service
        return NavParams(
            cruise_speed_m_s=s.cruise_speed_m_s,
            takeoff_speed_m_s=s.takeoff_speed_m_s,
            land_speed_m_s=s.land_speed_m_s,
            takeoff_alt_m=s.takeoff_alt_m,
            rtl_return_alt_m=s.rtl_return_alt_m,
            acceptance_radius_m=s.acceptance_radius_m,
            max_speed_m_s=s.max_speed_m_s,  # MPC_XY_VEL_MAX (qgc)
            # smooth: the segments' kind and limits (MPC_AUTO_MODE, MPC_ACC_*, MPC_JERK_AUTO)
            jerk_limited=s.auto_mode == AutoMode.JERK_LIMITED,
            acc_hor_m_s2=s.acc_hor_m_s2,
            acc_up_m_s2=s.acc_up_m_s2,
            acc_down_m_s2=s.acc_down_m_s2,
            jerk_m_s3=s.jerk_auto_m_s3,
            max_climb_speed_m_s=s.climb_speed_m_s,
            max_descent_speed_m_s=s.descent_speed_m_s,
        )

    def offboard_limits(self) -> JerkLimits | None:
        """The limits of offboard position-only jumps (None: MPC_AUTO_MODE 0, as sent)."""
        p = self.nav.params
        if not p.jerk_limited:
            return None
        return JerkLimits(
            p.cruise_speed_m_s, p.acc_hor_m_s2, p.acc_up_m_s2, p.acc_down_m_s2, p.jerk_m_s3,
            p.max_climb_speed_m_s, p.max_descent_speed_m_s,
        )  # fmt: skip

    def _plan_changed(self, mission_type: int, items: tuple) -> None:
        """A fence or rally plan was accepted: its geometry in G (about self.home, the local
        origin, as mission items; it does not move with DO_SET_HOME)."""
        if mission_type == mavlink.MAV_MISSION_TYPE_FENCE:
            self.fence_areas = fence_areas(items, self.home)
        elif mission_type == mavlink.MAV_MISSION_TYPE_RALLY:
            self.nav.rally_G = tuple(it.position_G(self.home) for it in items)

    def set_state_rate(self, rate_hz: float) -> None:
        """Default rate [Hz] of the state streams (attitude, local position, outputs)."""
        for name in STATE_STREAMS:
            self.intervals[name] = 1.0 / rate_hz

    def service_changed(self) -> None:
        """A service parameter changed: the navigator takes the new speeds and altitudes."""
        self.nav.params = self._nav_params()
        self.nav.rtl_type = self.params.service.rtl_type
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

    def offboard_alive(self, now_wall: float) -> bool:
        """An offboard setpoint arrived within COM_OF_LOSS_T."""
        o, timeout_s = self.offboard, self.params.service.offboard_loss_timeout_s
        return o is not None and not now_wall - o.wall_s > timeout_s

    def start_mission(self, state: VehicleState) -> None:
        """The navigator flies the stored mission from its current item."""
        self.nav.start_mission(state, list(self.missions.items), self.missions.current_seq)

    # ------------------------------------------------------------------ modes
    def set_mode(
        self, mode: Mode, state: VehicleState | None, now_wall: float, reason: str = ""
    ) -> tuple[bool, str]:
        """Switch mode; returns (accepted, why-not)."""
        flight_mode = FLIGHT_MODES[mode]
        why = flight_mode.refusal(self, now_wall)
        if why:
            return False, why
        self.mode = mode
        if state is None:
            return True, ""
        flight_mode.enter(self, state)
        if reason:
            self._pending.append(self.text(mavlink.MAV_SEVERITY_WARNING, reason))
        return True, ""

    def arm(self, state: VehicleState) -> None:
        """Arm (if not armed): home here unless set, the mode's activity starts."""
        if self.armed:
            return
        self.armed = True
        self._landed_since = None
        self._airborne = False
        self._armed_t = state.t_s
        if not self.home_set:
            self.set_home_here(state)
        FLIGHT_MODES[self.mode].on_arm(self, state)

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
            self.move_home(self.home)
        self.nav.hold(state)
        return [self.text(mavlink.MAV_SEVERITY_WARNING, "Vehicle armed at start: holding")]

    def terminate(self) -> None:
        """Flight termination (the controller cannot fly on): disarm now, in the air or
        not; the rotor commands go to zero. The mode is kept (PX4 keeps it too)."""
        self.armed = False
        self.setpoint = None

    def _failsafe(
        self, mode: Mode | None, state, now_wall: float, why: str, text: str = ""
    ) -> None:
        """Take the failsafe action `mode` (None: warn only), with a STATUSTEXT (`text` as
        given, CRITICAL, if set: PX4's wording)."""
        if text:
            self._pending.append(self.text(mavlink.MAV_SEVERITY_CRITICAL, text))
            if mode is not None:
                self.set_mode(mode, state, now_wall)
            return
        if mode is None:
            self._pending.append(self.text(mavlink.MAV_SEVERITY_WARNING, f"{why}: no action"))
            return
        self.set_mode(mode, state, now_wall, f"Failsafe: {why}, {mode.label}")

    def set_home_here(self, state: VehicleState) -> None:
        lat, lon, alt = global_from_ned(self.home, *vec_ned_from_g(state.r_G))
        self.move_home(Home(lat, lon, alt))

    def move_home(self, home: Home) -> None:
        """Home is the RTL target and HOME_POSITION; the local frame's origin (G) stays."""
        self.home_set = True
        self.rtl_home = home
        self.nav.home_G = vec_g_from_ned(
            ned_from_global(self.home, home.lat_deg, home.lon_deg, home.alt_m)
        )

    # ------------------------------------------------------------------ GCS input
    def handle(self, msg, state: VehicleState | None, link_ok: bool, now_wall: float) -> list:
        kind = msg.get_type()
        out: list = []
        if kind in _TARGETED and not self._addressed_to_us(msg):
            return out  # for another system or component: not ours to act on
        if kind == "HEARTBEAT":
            if msg.type == mavlink.MAV_TYPE_GCS and self.failsafes.gcs_heartbeat(now_wall):
                out.append(self.text(mavlink.MAV_SEVERITY_INFO, "GCS link regained"))
            return out
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            return run_command(self, msg, state, link_ok, now_wall)
        if kind == "SET_MODE":
            mode = Mode.from_custom_mode(msg.custom_mode)
            if mode is None:
                return [self.text(mavlink.MAV_SEVERITY_WARNING, "Mode unsupported")]
            ok, why = self.set_mode(mode, state, now_wall)
            return [] if ok else [self.text(mavlink.MAV_SEVERITY_WARNING, why)]
        if kind in ("SET_POSITION_TARGET_LOCAL_NED", "SET_POSITION_TARGET_GLOBAL_INT"):
            target = decode_target(msg, state, self.home, self.offboard, now_wall)
            if isinstance(target, str):
                return [self.text(mavlink.MAV_SEVERITY_WARNING, target)]
            self.offboard = target
            return []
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
        ground = self.on_ground(state)
        wall = self.offboard.wall_s if self.offboard is not None else None
        remaining = self.battery.remaining if self.battery is not None else None
        for check in Failsafes.CHECKS:  # each sees the mode the previous one left
            inputs = FailsafeInputs(
                self.mode, wall, state.r_G, ground, now_wall, self.fence_areas, remaining
            )
            action = check(self.failsafes, inputs, s)
            if action is not None:
                self._failsafe(action.mode, state, now_wall, action.why, action.text)
        out += self._pending
        self._pending = []
        sp, events = FLIGHT_MODES[self.mode].setpoint(self, state)
        for ev in events:
            out += self._nav_event(ev, state, now_wall)
        # auto-disarm if armed but never took off (COM_DISARM_PRFLT)
        if not ground:
            self._airborne = True
        elif (
            not self._airborne
            and s.disarm_preflight_s >= 0
            and state.t_s - self._armed_t > s.disarm_preflight_s
        ):
            self.armed = False
            out.append(self.text(mavlink.MAV_SEVERITY_INFO, "No takeoff: disarmed"))
            return None, out
        # auto-disarm after landing (COM_DISARM_LAND)
        if ground and FLIGHT_MODES[self.mode].lands:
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

    def _nav_event(self, ev: NavEvent, state: VehicleState, now_wall: float) -> list:
        match ev:
            case TakeoffComplete() if self.mode is Mode.AUTO_TAKEOFF:
                self.set_mode(Mode.AUTO_LOITER, state, now_wall)
            case Landed():
                self._nav_landed = True
            case ItemReached(seq=seq):
                return [self.missions.item_reached_msg(seq)]
            case CurrentItem(seq=seq):
                self.missions.set_current(seq)
                return [self.mission_current()]
            case MissionFinished():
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

    def mission_current(self):
        """MISSION_CURRENT with the mission state and mode now."""
        return self.missions.mission_current_msg(self._mission_state_now(), self._mission_mode())

    def _landed_state(self, state) -> int:
        if not self.armed or self.on_ground(state):
            self._nav_landed = self._nav_landed if self.armed else False
            return mavlink.MAV_LANDED_STATE_ON_GROUND
        landed_state = FLIGHT_MODES[self.mode].landed_state(self, state)
        if landed_state == mavlink.MAV_LANDED_STATE_IN_AIR:
            self._nav_landed = False
        return landed_state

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
            stream = STREAMS[name]
            on_wall = stream.on_wall_clock
            if state is None and not on_wall:
                continue
            clock = now_wall if on_wall else state.t_s
            due = self._next_due.get(name, -math.inf)
            # due, or the clock went back (a restarted vehicle): send and reschedule
            if clock >= due or clock < due - interval - 1.0:
                self._next_due[name] = clock + interval
                out += self.stream(stream, state, controls, link_ok)
            elif t_stalled and not on_wall and now_wall >= self._next_due.get(name + "@wall", 0.0):
                # vehicle time stalled (lockstep vehicle waiting to be armed): 1 Hz anyway
                self._next_due[name + "@wall"] = now_wall + 1.0
                out += self.stream(stream, state, controls, link_ok)
        return out

    def stream(
        self,
        stream: Stream,
        state: VehicleState | None,
        controls: tuple[float, ...],
        link_ok: bool = True,
    ) -> list:
        """The messages of one stream now (mavctl.autopilot.streams)."""
        return encode_stream(self, stream, state, controls, link_ok)

    def protocol_version(self):
        """PROTOCOL_VERSION: MAVLink 2 (version 200, min 100, max 200). The spec and library
        hashes are zeros: pymavlink's generated dialect carries no git hash to report (the
        spec allows zeros when unknown)."""
        return MAVLink_protocol_version_message(200, 100, 200, bytes(8), bytes(8))

    def autopilot_version(self):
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
