"""`mavctl sim --autopilot ardupilot`: the simulated vehicle as ArduCopter towards a companion.

:class:`ArduCopterVehicle` is the PX4 personality's vehicle
(:class:`~sim.service.px4_personality.Px4Vehicle`: streams, lockstep, TIMESYNC, setpoint
decoding, the inner-loop sub-steps) with ArduCopter's inner loop
(:mod:`sim.plant.ardupilot_inner_loop`, 400 Hz), modes, arming rules, failsafes and
parameters. The companion flies it with SET_ATTITUDE_TARGET in GUIDED or GUIDED_NOGPS.

Vehicle -> companion
    HEARTBEAT 1 Hz       type from the rotor count, MAV_AUTOPILOT_ARDUPILOTMEGA, base_mode
                         CUSTOM_MODE_ENABLED (+ SAFETY_ARMED), custom_mode = ArduCopter's mode
                         number (ArduCopter/mode.h: STABILIZE 0, ALT_HOLD 2, GUIDED 4, LOITER
                         5, RTL 6, LAND 9, BRAKE 17, GUIDED_NOGPS 20).
    state pair, ATTITUDE_TARGET, EXTENDED_SYS_STATE, TIMESYNC: as the PX4 personality.
    STATUSTEXT           "PreArm: ..." / "Arm: ..." refusals, "Arming motors", "Disarming
                         motors" (ArduCopter SITL's texts), "Flight mode change failed",
                         failsafes. A successful mode change says nothing (ArduCopter does
                         not; the HEARTBEAT shows it).
    PARAM_VALUE          for PARAM_REQUEST_READ / _LIST and for every PARAM_SET.
Companion -> vehicle
    SET_ATTITUDE_TARGET  in GUIDED / GUIDED_NOGPS; the thrust field read as GUID_OPTIONS says
                         when it arrives: bit 3 clear (default) a climb rate (0.5 holds the
                         altitude, 1 climbs at WPNAV_SPEED_UP, 0 descends at WPNAV_SPEED_DN),
                         bit 3 set a throttle (ArduCopter then applies its angle boost,
                         ATC_ANGLE_BOOST: throttle / cos(target tilt)).
    COMMAND_LONG         MAV_CMD_DO_SET_MODE (param1 CUSTOM_MODE_ENABLED, param2 the mode
                         number), MAV_CMD_COMPONENT_ARM_DISARM (param2 21196 forces).
    SET_MODE             base_mode CUSTOM_MODE_ENABLED, custom_mode the mode number.
    PARAM_SET            GUID_OPTIONS, GUID_TIMEOUT, ATC_ANGLE_BOOST, DISARM_DELAY,
                         FS_GCS_ENABLE, FS_GCS_TIMEOUT (others: the unchanged value back).
    HEARTBEAT            any heartbeat is the GCS's, for the GCS failsafe.

Commander rules (ArduCopter parameter names and defaults in :func:`arducopter_params`)
    Boots in STABILIZE. Arming from the GCS is allowed in GUIDED and GUIDED_NOGPS with or
    without a setpoint stream (ArduCopter does not check for one); STABILIZE, ALT_HOLD and
    LOITER fail the pre-arm RC check (this vehicle has no RC); LAND, RTL and BRAKE are not
    armable ("Arm: Mode not armable"). The pilot modes cannot be entered in the air
    (simplification: ArduCopter would enter them and then act on the missing RC). Disarming
    in the air fails (MAV_RESULT_FAILED, no text, as ArduCopter) without 21196. Auto disarm:
    landed for DISARM_DELAY while armed. Guided timeout: no setpoint for GUID_TIMEOUT in
    GUIDED / GUIDED_NOGPS -> level at the last heading, climb rate 0 (a thrust-as-thrust
    stream falls back to holding the altitude), no mode change. GCS failsafe (FS_GCS_ENABLE,
    default 0 = off): no HEARTBEAT for FS_GCS_TIMEOUT while armed and flying -> the mode of
    FS_GCS_ACTION (RTL, Land or Brake; SmartRTL taken as RTL).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, ClassVar

from mavctl.core.config import Airframe
from mavctl.core.so3 import heading_of
from mavctl.link.dialect import mavlink
from mavctl.link.vehicle_link import AttitudeTarget
from sim.plant.ardupilot_inner_loop import (
    ARDUCOPTER_PERIOD_S,
    ArduCopterGains,
    ArduCopterInnerLoop,
    ClimbRateGains,
    climb_rate_of_thrust,
    climb_rate_throttle,
)
from sim.plant.px4_inner_loop import (
    AttitudeSetpoint,
    HoldGains,
    _z_axis,
    hold_setpoint,
    hover_thrust,
)
from sim.service.commands import ack
from sim.service.px4_personality import (
    _PX4_COMMANDS,
    _PX4_MESSAGE_HANDLERS,
    Px4Vehicle,
)
from sim.service.streams import Message

__all__ = [
    "ARDUCOPTER_GAINS",
    "MODES",
    "THRUST_AS_THRUST",
    "ArduCopterVehicle",
    "CopterMode",
    "arducopter_params",
]

THRUST_AS_THRUST = 1 << 3  # GUID_OPTIONS bit 3: SetAttitudeTarget interprets Thrust As Thrust
ARDUCOPTER_GAINS = ArduCopterGains()  # ArduPilot's defaults
LAND_SPEED_M_S = 0.5  # LAND_SPEED 50 cm/s: LAND's final descent
RTL_REACHED_M = 1.0  # RTL: above home within this [m] -> land (RTL_ALT not modelled)


@dataclass(frozen=True)
class CopterMode:
    """An ArduCopter mode: name (mode.h), number (HEARTBEAT custom_mode), whether it needs a
    pilot (RC), whether the GCS may arm in it, whether it flies SET_ATTITUDE_TARGET."""

    name: str
    number: int
    needs_rc: bool = False
    armable: bool = False
    guided: bool = False

    @property
    def custom_mode(self) -> int:
        return self.number


STABILIZE = CopterMode("STABILIZE", 0, needs_rc=True, armable=True)
ALT_HOLD = CopterMode("ALT_HOLD", 2, needs_rc=True, armable=True)
GUIDED = CopterMode("GUIDED", 4, armable=True, guided=True)
LOITER = CopterMode("LOITER", 5, needs_rc=True, armable=True)
RTL = CopterMode("RTL", 6)
LAND = CopterMode("LAND", 9)
BRAKE = CopterMode("BRAKE", 17)
GUIDED_NOGPS = CopterMode("GUIDED_NOGPS", 20, armable=True, guided=True)
MODES: tuple[CopterMode, ...] = (
    STABILIZE,
    ALT_HOLD,
    GUIDED,
    LOITER,
    RTL,
    LAND,
    BRAKE,
    GUIDED_NOGPS,
)
MODE_OF_NUMBER: dict[int, CopterMode] = {m.number: m for m in MODES}
# FS_GCS_ENABLE -> the failsafe's mode (1 RTL, 2 RTL outside AUTO, 3 SmartRTL or RTL,
# 4 SmartRTL or Land, 5 Land, 6 DO_LAND_START or RTL, 7 Brake or Land; SmartRTL -> RTL)
FS_GCS_ACTION: dict[int, CopterMode] = {1: RTL, 2: RTL, 3: RTL, 4: RTL, 5: LAND, 6: RTL, 7: BRAKE}
# MAV_PARAM_TYPE of the integer parameters (ArduPilot sends their value as a float)
INT_PARAMS: dict[str, int] = {
    "GUID_OPTIONS": mavlink.MAV_PARAM_TYPE_INT32,
    "DISARM_DELAY": mavlink.MAV_PARAM_TYPE_INT8,
    "FS_GCS_ENABLE": mavlink.MAV_PARAM_TYPE_INT8,
    "ATC_ANGLE_BOOST": mavlink.MAV_PARAM_TYPE_INT8,
}
WRITABLE = frozenset(
    (
        "GUID_OPTIONS",
        "GUID_TIMEOUT",
        "ATC_ANGLE_BOOST",
        "DISARM_DELAY",
        "FS_GCS_ENABLE",
        "FS_GCS_TIMEOUT",
    )
)


def arducopter_params(airframe: Airframe, gains: ArduCopterGains) -> dict[str, float]:
    """ArduCopter's parameters this vehicle uses, by name (ArduPilot defaults unless said)."""
    climb = ClimbRateGains()
    return {
        "MOT_THST_HOVER": hover_thrust(airframe),  # as learnt (MOT_HOVER_LEARN 2): m g / (nr f_max)
        "MOT_THST_EXPO": 0.0,  # default 0.65; 0: the sim's motors are linear in thrust
        "GUID_OPTIONS": 0.0,  # bit 3: SET_ATTITUDE_TARGET thrust as thrust
        "GUID_TIMEOUT": 3.0,  # [s] guided (angle) control timeout
        "DISARM_DELAY": 10.0,  # [s] auto disarm after landing (AUTO_DISARMING_DELAY)
        "FS_GCS_ENABLE": 0.0,  # GCS failsafe off
        "FS_GCS_TIMEOUT": 5.0,  # [s]
        "WPNAV_SPEED_UP": climb.speed_up_m_s * 100.0,  # [cm/s]
        "WPNAV_SPEED_DN": climb.speed_dn_m_s * 100.0,  # [cm/s]
        "PSC_POSZ_P": climb.pos_z_p,
        "PSC_VELZ_P": climb.vel_z_p,
        "LAND_SPEED": LAND_SPEED_M_S * 100.0,  # [cm/s]
        **gains.params(),
    }


class ArduCopterVehicle(Px4Vehicle):
    """The simulated vehicle with ArduCopter's modes, arming, failsafes, parameters and
    400 Hz attitude and rate loops (module docstring). dt_s a multiple of 2.5 ms."""

    NAME: ClassVar[str] = "ardupilot"
    AUTOPILOT: ClassVar[int] = mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA
    SUB_STEP_US: ClassVar[int] = round(ARDUCOPTER_PERIOD_S * 1e6)
    DISARM_DELAY_PARAM: ClassVar[str] = "DISARM_DELAY"
    AUTO_DISARM_TEXT: ClassVar[str] = "Disarming motors"
    BOOT_MODE: ClassVar[Any] = STABILIZE

    def __init__(self, airframe: Airframe, *, gains: Any = ARDUCOPTER_GAINS, **kwargs: Any) -> None:
        """airframe, kwargs: as :class:`Px4Vehicle`; gains: the inner loop's (ArduPilot's
        defaults)."""
        self._wall_now = 0.0  # the wall time of the step or message being processed [s]
        super().__init__(airframe, gains=gains, **kwargs)
        self.climb_gains = ClimbRateGains()
        self.guided_timeouts = 0  # guided timeouts taken (levelled, climb 0)
        self._use_thrust = False  # the last setpoint's thrust is a throttle (GUID_OPTIONS bit 3)
        self._z_target = 0.0  # the climb-rate reading's target altitude [m] (up)
        self._timed_out = False
        self._last_gcs_at: float | None = None  # the last HEARTBEAT (wall s; lockstep: sim s)

    @staticmethod
    def make_inner_loop(airframe: Airframe, gains: Any) -> Any:
        return ArduCopterInnerLoop(airframe, gains)

    @staticmethod
    def make_params(airframe: Airframe, gains: Any) -> dict[str, float]:
        return arducopter_params(airframe, gains)

    def param_type(self, name: str) -> int:
        return INT_PARAMS.get(name, mavlink.MAV_PARAM_TYPE_REAL32)

    # ------------------------------------------------------------------ setpoints

    def _take_setpoint(self, cmd: AttitudeTarget, wall_s: float) -> None:
        """ArduCopter latches the thrust reading with each message (set_angle(use_thrust))."""
        use_thrust = bool(int(self.params["GUID_OPTIONS"]) & THRUST_AS_THRUST)
        if self._use_thrust and not use_thrust or self._timed_out:
            self._z_target = self.plant.state().r_G[2]  # the z controller starts here
        self._use_thrust = use_thrust
        self._timed_out = False
        super()._take_setpoint(cmd, wall_s)

    def guided_signal(self, wall_s: float) -> bool:
        """True while setpoints arrive: the last at most GUID_TIMEOUT old."""
        if self._sp_at is None:
            return False
        return self._sp_clock(wall_s) - self._sp_at <= max(self.params["GUID_TIMEOUT"], 0.1)

    # ------------------------------------------------------------------ modes, arming

    def request_mode(self, number: int, wall_s: float) -> tuple[int, list[Message]]:
        """A mode change (DO_SET_MODE, SET_MODE): (MAV_RESULT, STATUSTEXTs)."""
        mode = MODE_OF_NUMBER.get(number)
        if mode is None:
            return mavlink.MAV_RESULT_UNSUPPORTED, [self._warn("Flight mode change failed")]
        if mode is self.mode:
            return mavlink.MAV_RESULT_ACCEPTED, []
        if mode.needs_rc and self._px4_armed and not self.plant.landed:
            return mavlink.MAV_RESULT_FAILED, [self._warn("Flight mode change failed")]
        self._enter(mode)
        return mavlink.MAV_RESULT_ACCEPTED, []

    def _enter(self, mode: Any, why: str = "") -> list[Message]:
        """Enter a mode (why: a failsafe's STATUSTEXT, else none)."""
        self.mode = mode
        self.failsafe = bool(why)
        x = self.plant.state()
        self._hold_r, self._hold_yaw = x.r_G, heading_of(x.q_GB)
        self._z_target = x.r_G[2]
        return [self._statustext(mavlink.MAV_SEVERITY_CRITICAL, why)] if why else []

    def arm_disarm(self, arm: float, force: bool, wall_s: float) -> tuple[int, list[Message]]:
        """MAV_CMD_COMPONENT_ARM_DISARM: (MAV_RESULT, STATUSTEXTs)."""
        if arm == 1.0:
            if self._px4_armed:
                return mavlink.MAV_RESULT_ACCEPTED, []
            if not force:
                if not self.mode.armable:
                    return mavlink.MAV_RESULT_FAILED, [self._crit("Arm: Mode not armable")]
                if self.mode.needs_rc:
                    return mavlink.MAV_RESULT_FAILED, [self._crit("PreArm: RC not calibrated")]
            self._px4_armed = True
            self._took_off = False
            self._landed_since_us = None
            self._z_target = self.plant.state().r_G[2]
            self.inner.reset()
            return mavlink.MAV_RESULT_ACCEPTED, [self._info("Arming motors")]
        if arm == 0.0:
            if not self._px4_armed:
                return mavlink.MAV_RESULT_ACCEPTED, []
            if not (self.plant.landed or force or self.mode is LAND):
                return mavlink.MAV_RESULT_FAILED, []  # ArduCopter: no text
            self._disarm()
            return mavlink.MAV_RESULT_ACCEPTED, [self._info("Disarming motors")]
        return mavlink.MAV_RESULT_DENIED, []

    def _crit(self, text: str) -> Message:
        return self._statustext(mavlink.MAV_SEVERITY_CRITICAL, text)

    # ------------------------------------------------------------------ failsafes

    def _watchdog(self, wall_s: float) -> list[Message]:
        """Real time: the GCS failsafe (the guided timeout is inside the mode's setpoint)."""
        action = FS_GCS_ACTION.get(int(self.params["FS_GCS_ENABLE"]))
        if action is None or not self._px4_armed or self.plant.landed or self.failsafe:
            return []
        if self._last_gcs_at is None:  # ArduCopter: only once a GCS was heard
            return []
        if self._sp_clock(wall_s) - self._last_gcs_at <= self.params["FS_GCS_TIMEOUT"]:
            return []
        self.failsafes += 1
        return self._enter(action, f"GCS Failsafe: {action.name}")

    def _on_heartbeat(self, msg: Message, wall_s: float) -> list[Message]:
        self._last_gcs_at = self._sp_clock(wall_s)
        return []

    # ------------------------------------------------------------------ physics

    def _guided_setpoint(self, x: Any) -> AttitudeSetpoint | None:
        """ModeGuided::angle_control_run: the companion's attitude and thrust (or climb
        rate); after GUID_TIMEOUT level at the last heading with climb rate 0."""
        sp = self._sp
        if sp is None and self.mode is GUIDED:
            return self._brake_setpoint(x)  # GUIDED starts holding its position
        if sp is None:
            q, w, thrust, use_thrust = _level(heading_of(x.q_GB)), (0.0, 0.0, 0.0), 0.5, False
        elif not self._fresh():
            if not self._timed_out:
                self._timed_out = True
                self.guided_timeouts += 1
                self._z_target = x.r_G[2]  # init_z_controller
            q, w, thrust, use_thrust = _level(heading_of(sp.q_GB)), (0.0, 0.0, 0.0), 0.5, False
        else:
            q, w, thrust, use_thrust = sp.q_GB, sp.Omega_B, sp.thrust, self._use_thrust
        dt = self.SUB_STEP_US / 1e6
        if use_thrust:
            positive = thrust > 0.0
            throttle = thrust
        else:
            climb = climb_rate_of_thrust(thrust, self.climb_gains)
            positive = climb > 0.0
            if self.plant.landed and not positive:
                self._z_target = x.r_G[2]
            self._z_target += climb * dt
            T_hover = self.params["MOT_THST_HOVER"]
            throttle = climb_rate_throttle(
                climb,
                self._z_target,
                x.r_G[2],
                x.v_G[2],
                T_hover,
                self.airframe.gravity_m_s2,
                self.climb_gains,
            )
        if self.plant.landed and not positive:
            return None  # make_safe_spool_down: landed, no positive thrust or climb
        return AttitudeSetpoint(q, w, throttle)

    def _fresh(self) -> bool:
        """The last setpoint is at most GUID_TIMEOUT old (sim time: the physics' clock)."""
        return self.guided_signal(self._wall_now)

    def _brake_setpoint(self, x: Any) -> AttitudeSetpoint | None:
        if self.plant.landed and not self._took_off:
            return None
        return _unboosted(hold_setpoint(x, self._hold_r, self._hold_yaw, self.airframe))

    def _land_setpoint(self, x: Any) -> AttitudeSetpoint | None:
        if self.plant.landed:
            return None
        k = HoldGains(land_speed_m_s=LAND_SPEED_M_S)
        return _unboosted(
            hold_setpoint(x, self._hold_r, self._hold_yaw, self.airframe, land=True, gains=k)
        )

    def _rtl_setpoint(self, x: Any) -> AttitudeSetpoint | None:
        """Simplified RTL: back above home (0, 0) at the current altitude, then LAND there."""
        if self.plant.landed:
            return None
        r = x.r_G
        if math.hypot(r[0], r[1]) < RTL_REACHED_M:
            self._hold_r = (0.0, 0.0, r[2])
            return self._land_setpoint(x)
        self._hold_r = (0.0, 0.0, self._hold_r[2])
        return _unboosted(hold_setpoint(x, self._hold_r, self._hold_yaw, self.airframe))

    def _no_setpoint(self, x: Any) -> AttitudeSetpoint | None:
        return None  # the pilot modes, disarmed or on the ground

    def _auto_disarm(self) -> None:
        """DISARM_DELAY: disarm once landed that long while armed (Copter::auto_disarm_check)."""
        if not self._px4_armed:
            return
        if not self.plant.landed:
            self._took_off = True
            self._landed_since_us = None
            return
        if self._landed_since_us is None:
            self._landed_since_us = self.t_us
        delay_us = round(self.params[self.DISARM_DELAY_PARAM] * 1e6)
        if delay_us > 0 and self.t_us - self._landed_since_us >= delay_us:
            self._disarm()
            self._pending.append(self._info(self.AUTO_DISARM_TEXT))

    # ------------------------------------------------------------------ messages

    def step(self, wall_s: float) -> list[Message]:
        self._wall_now = wall_s
        return super().step(wall_s)

    def handle(self, msg: Message, wall_s: float) -> list[Message]:
        self._wall_now = wall_s
        return super().handle(msg, wall_s)

    def _on_set_mode(self, msg: Message, wall_s: float) -> list[Message]:
        """SET_MODE (no ACK): custom_mode is the mode number."""
        if msg.target_system not in (0, self.sysid):
            return []
        if not msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return [self._warn("Flight mode change failed")]
        return self.request_mode(int(msg.custom_mode), wall_s)[1]

    def _on_param_set(self, msg: Message, wall_s: float) -> list[Message]:
        """PARAM_SET: the writable parameters take the value; PARAM_VALUE answers either way
        (an unknown name: nothing, as ArduPilot)."""
        if not self._for_me(msg):
            return []
        pid = msg.param_id
        name = (pid.decode(errors="replace") if isinstance(pid, bytes) else pid).rstrip("\0")
        if name not in self.params:
            return []
        value = float(msg.param_value)
        if name in WRITABLE and math.isfinite(value):
            if name in INT_PARAMS:
                value = float(round(value))
            self.params[name] = value
            if name == "ATC_ANGLE_BOOST":
                self.inner.gains = replace(self.inner.gains, angle_boost=bool(value))
        return [self._param_value(name)]


def _level(yaw_rad: float) -> tuple[float, float, float, float]:
    return (math.cos(yaw_rad / 2.0), 0.0, 0.0, math.sin(yaw_rad / 2.0))


def _unboosted(sp: AttitudeSetpoint) -> AttitudeSetpoint:
    """A built-in mode's setpoint (thrust along the tilted axis) as the throttle before the
    angle boost (its vertical share): the inner loop's boost gives the thrust back."""
    return AttitudeSetpoint(sp.q_GB, sp.Omega_B, sp.thrust * max(_z_axis(sp.q_GB)[2], 0.1))


_MODE_SETPOINT: dict[str, Callable[[ArduCopterVehicle, Any], AttitudeSetpoint | None]] = {
    STABILIZE.name: ArduCopterVehicle._no_setpoint,
    ALT_HOLD.name: ArduCopterVehicle._no_setpoint,
    LOITER.name: ArduCopterVehicle._no_setpoint,
    GUIDED.name: ArduCopterVehicle._guided_setpoint,
    GUIDED_NOGPS.name: ArduCopterVehicle._guided_setpoint,
    RTL.name: ArduCopterVehicle._rtl_setpoint,
    LAND.name: ArduCopterVehicle._land_setpoint,
    BRAKE.name: ArduCopterVehicle._brake_setpoint,
}


def do_set_mode(v: ArduCopterVehicle, msg: Message, wall_s: float) -> list[Message]:
    """MAV_CMD_DO_SET_MODE: param1 CUSTOM_MODE_ENABLED, param2 the mode number."""
    if not int(msg.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return [ack(v, msg, mavlink.MAV_RESULT_DENIED)]
    if not math.isfinite(msg.param2):
        return [ack(v, msg, mavlink.MAV_RESULT_DENIED)]
    result, texts = v.request_mode(int(msg.param2), wall_s)
    return [ack(v, msg, result), *texts]


ArduCopterVehicle.MODE_SETPOINT = _MODE_SETPOINT
ArduCopterVehicle.COMMANDS = {
    **_PX4_COMMANDS,
    mavlink.MAV_CMD_DO_SET_MODE: do_set_mode,  # arming: PX4's handler, this arm_disarm
}
ArduCopterVehicle.MESSAGE_HANDLERS = {
    **_PX4_MESSAGE_HANDLERS,
    "SET_MODE": ArduCopterVehicle._on_set_mode,
    "PARAM_SET": ArduCopterVehicle._on_param_set,
    "HEARTBEAT": ArduCopterVehicle._on_heartbeat,
}
