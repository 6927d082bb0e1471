"""`mavctl sim --autopilot px4`: the simulated vehicle as a PX4 multicopter towards a companion.

:class:`Px4Vehicle` is a :class:`~sim.service.vehicle.SimVehicle` whose rotors are driven by
PX4's own inner loop (:mod:`sim.plant.px4_inner_loop`: attitude P, rate PID, control
allocation) instead of by rotor commands; the companion flies it with SET_ATTITUDE_TARGET in
OFFBOARD, and the vehicle's commander (modes, arming, the offboard-loss failsafe, auto disarm)
and MAVLink personality mirror PX4's. Frames are converted only by :mod:`mavctl.link.frames`;
the setpoint is decoded only by :func:`mavctl.link.vehicle_link.decode_attitude_target`.

Vehicle -> companion
    HEARTBEAT 1 Hz       type from the rotor count, MAV_AUTOPILOT_PX4, base_mode
                         CUSTOM_MODE_ENABLED (+ SAFETY_ARMED), custom_mode = main << 16 |
                         sub << 24 (PX4's px4_custom_mode.h: MANUAL 1, POSCTL 3, AUTO 4 with
                         LOITER 3 / LAND 6, OFFBOARD 6).
    state pair           ATTITUDE_QUATERNION + LOCAL_POSITION_NED (vehicle_link.send_state),
                         one time_boot_ms, default 50 Hz (PX4's ONBOARD link streams
                         ATTITUDE_QUATERNION at 50 Hz, LOCAL_POSITION_NED at 30 Hz); message
                         id 31 or 32 in SET_MESSAGE_INTERVAL sets the pair. Lockstep: every step.
    ATTITUDE_TARGET      the setpoint being flown (OFFBOARD: the companion's; Hold / Land: the
                         built-in one), q NED <- FRD, the rate loop's body-rate setpoint (FRD),
                         thrust; with the state, at its rate, while armed with a setpoint.
    EXTENDED_SYS_STATE   5 Hz (PX4 ONBOARD), landed_state as :mod:`sim.service.streams`.
    STATUSTEXT           mode changes, refusals, failsafes, auto disarm.
    COMMAND_ACK          for every COMMAND_LONG; PARAM_VALUE for PARAM_REQUEST_READ / _LIST.
Companion -> vehicle
    SET_ATTITUDE_TARGET  decode_attitude_target; lockstep: the one with time_boot_ms == t_k
                         advances one step (any other is ignored and counted).
    COMMAND_LONG         MAV_CMD_DO_SET_MODE (param1 CUSTOM_MODE_ENABLED, param2 main, param3
                         sub), MAV_CMD_COMPONENT_ARM_DISARM (param1 1/0, param2 21196 forces),
                         and the commands of :mod:`sim.service.commands`.
    SET_MODE             base_mode CUSTOM_MODE_ENABLED, custom_mode as in HEARTBEAT (no ACK).
    TIMESYNC             as the generic vehicle.

Commander rules (PX4 parameter names and defaults in :func:`px4_params`)
    OFFBOARD is entered (mode change or arming in it) only while setpoints arrive: the last
    one at most COM_OF_LOSS_T old (wall time in real time, sim time in lockstep). Arming is
    accepted in OFFBOARD with the stream and in Hold; refused otherwise (Land; Manual and
    Position cannot be entered at all: they need RC, which this vehicle has not). Disarming
    in the air is refused without the force code 21196. Offboard loss (real time: no
    setpoint for COM_OF_LOSS_T in OFFBOARD) -> Hold at the current position (COM_OBL_RC_ACT
    default 0 = Position mode, which needs RC; with no RC PX4's failsafe falls back to Hold).
    Auto disarm: landed for COM_DISARM_LAND after having flown. The vehicle boots in Hold
    (COM_FLTMODE_BOOT default 4 = Hold).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, ClassVar

from mavctl.core.config import Airframe
from mavctl.core.so3 import heading_of
from mavctl.link.dialect import mavlink
from mavctl.link.frames import quat_ned_frd_from_gb, vec_frd_from_flu
from mavctl.link.vehicle_link import AttitudeTarget, decode_attitude_target
from sim.plant.px4_inner_loop import (
    RATE_PERIOD_S,
    AttitudeSetpoint,
    Px4Gains,
    Px4InnerLoop,
    hold_setpoint,
    hover_thrust,
)
from sim.service.commands import COMMANDS, ack, set_message_interval
from sim.service.streams import STREAMS, Message, Schedule, Stream
from sim.service.vehicle import SimVehicle

__all__ = [
    "FORCE_ARM_DISARM",
    "MODES",
    "PX4_GAINS",
    "Px4Mode",
    "Px4Vehicle",
    "px4_params",
]

FORCE_ARM_DISARM = 21196  # MAV_CMD_COMPONENT_ARM_DISARM param2: force (PX4, ArduPilot)
# The Table I quad (J = 0.02/0.02/0.03 kg m^2, f_max 4.3 N, arm 0.2 m) is slower in roll and
# yaw than the vehicles PX4's default rate gains are tuned for: with MC_*RATE_K = 1 a 10 deg
# roll step peaks at 11.2 deg and is within 0.2 deg only after 1.0 s, yaw overshoots 17 %.
# Tuned as a PX4 user would, with the K multipliers only: MC_ROLLRATE_K = MC_PITCHRATE_K = 2
# (peak 10.18 deg, within 0.2 deg from 0.31 s; the 90 % rise, 0.27 s, is the attitude P's
# 1/6.5 s either way), MC_YAWRATE_K = 4 (a 10 deg yaw step without overshoot in about 1 s).
PX4_GAINS = Px4Gains(rate_k=(2.0, 2.0, 4.0))


@dataclass(frozen=True)
class Px4Mode:
    """A PX4 mode: name (STATUSTEXT), main and sub mode (px4_custom_mode.h), whether it needs
    RC (manual control; this vehicle has none), whether arming is allowed in it."""

    name: str
    main: int
    sub: int
    needs_rc: bool = False
    armable: bool = False

    @property
    def custom_mode(self) -> int:
        """HEARTBEAT.custom_mode: main << 16 | sub << 24 (PX4's union of bytes)."""
        return self.main << 16 | self.sub << 24


MANUAL = Px4Mode("Manual", 1, 0, needs_rc=True)
POSCTL = Px4Mode("Position", 3, 0, needs_rc=True)
HOLD = Px4Mode("Hold", 4, 3, armable=True)
LAND = Px4Mode("Land", 4, 6)
OFFBOARD = Px4Mode("Offboard", 6, 0, armable=True)
MODES: tuple[Px4Mode, ...] = (MANUAL, POSCTL, HOLD, LAND, OFFBOARD)
MODE_OF_CUSTOM: dict[tuple[int, int], Px4Mode] = {(m.main, m.sub): m for m in MODES}


def px4_params(airframe: Airframe, gains: Px4Gains) -> dict[str, float]:
    """PX4's parameters this vehicle uses, by name (PX4 defaults unless said)."""
    return {
        "MPC_THR_HOVER": hover_thrust(airframe),  # m g / (nr f_max) of the airframe
        "COM_OF_LOSS_T": 1.0,  # [s] offboard loss timeout
        "COM_OBL_RC_ACT": 0.0,  # 0 = Position mode (needs RC: without it, Hold)
        "COM_DISARM_LAND": 2.0,  # [s] auto disarm after landing
        "MPC_LAND_SPEED": 0.7,  # [m/s] Land's descent
        **gains.params(),
    }


# --------------------------------------------------------------------------- streams


def encode_px4_heartbeat(v: Any) -> list[Message]:
    base = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
    if v.armed:
        base |= mavlink.MAV_MODE_FLAG_SAFETY_ARMED
    status = mavlink.MAV_STATE_ACTIVE if v.armed else mavlink.MAV_STATE_STANDBY
    if v.failsafe:
        status = mavlink.MAV_STATE_CRITICAL
    return [v.enc.heartbeat_encode(v.mav_type, v.AUTOPILOT, base, v.mode.custom_mode, status, 3)]


def encode_attitude_target(v: Any) -> list[Message]:
    """ATTITUDE_TARGET of the setpoint being flown (nothing while none is)."""
    sp: AttitudeSetpoint | None = v.flying
    if sp is None:
        return []
    q = quat_ned_frd_from_gb(sp.q_GB)
    w = vec_frd_from_flu(v.inner.rate_setpoint)
    return [v.enc.attitude_target_encode(round(v.t_us / 1000), 0, list(q), *w, sp.thrust)]


def _px4_streams() -> tuple[Stream, ...]:
    """The generic table with PX4's heartbeat, PX4 ONBOARD rates (HIGHRES_IMU 50 Hz,
    EXTENDED_SYS_STATE 5 Hz) and ATTITUDE_TARGET (its interval follows the state's)."""
    rows = {
        "HEARTBEAT": lambda s: replace(s, encode=encode_px4_heartbeat),
        "HIGHRES_IMU": lambda s: replace(s, default_interval_us=20_000),
        "EXTENDED_SYS_STATE": lambda s: replace(s, default_interval_us=200_000),
    }
    table = [rows.get(s.name, lambda s: s)(s) for s in STREAMS]
    target = Stream(
        "ATTITUDE_TARGET",
        -1,  # set to the state's interval by the vehicle
        (mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET,),
        encode_attitude_target,
    )
    return (*table[:2], target, *table[2:])  # after the state (its rate), before the rest


# --------------------------------------------------------------------------- the vehicle


class Px4Vehicle(SimVehicle):
    """The simulated vehicle with PX4's commander, inner loop and MAVLink personality.

    Same entry points as :class:`SimVehicle` (start, step, handle, idle, announce); dt_s a
    whole number of ms (the inner loop sub-steps at RATE_PERIOD_S = 1 ms inside it)."""

    STREAM_TABLE: ClassVar[tuple[Stream, ...]] = _px4_streams()
    # what a personality built on this one changes (sim.service.ardupilot_personality)
    NAME: ClassVar[str] = "px4"  # --autopilot
    AUTOPILOT: ClassVar[int] = mavlink.MAV_AUTOPILOT_PX4  # HEARTBEAT.autopilot
    SUB_STEP_US: ClassVar[int] = round(RATE_PERIOD_S * 1e6)  # the inner loop's period [us]
    DISARM_DELAY_PARAM: ClassVar[str] = "COM_DISARM_LAND"  # auto disarm after landing [s]
    AUTO_DISARM_TEXT: ClassVar[str] = "Disarmed by auto disarm on land"
    MODE_SETPOINT: ClassVar[dict[str, Callable[..., AttitudeSetpoint | None]]]  # set below
    COMMANDS: ClassVar[dict[int, Callable[..., list[Message]]]]
    MESSAGE_HANDLERS: ClassVar[dict[str, Callable[..., list[Message]]]]

    def __init__(
        self,
        airframe: Airframe,
        *,
        gains: Any = PX4_GAINS,
        state_rate_hz: float = 50.0,
        **kwargs: Any,
    ) -> None:
        """airframe, kwargs: as :class:`SimVehicle` (command_timeout_s is not used: the
        offboard loss is COM_OF_LOSS_T); gains: the inner loop's (PX4_GAINS: PX4's defaults
        with the K multipliers tuned for the Table I quad); state_rate_hz: real time, the
        state pair's rate [Hz] (PX4 ONBOARD: 50)."""
        super().__init__(airframe, state_rate_hz=state_rate_hz, **kwargs)
        if self.rig is not None:
            raise ValueError(f"--autopilot {self.NAME} flies a multirotor airframe, not the rig")
        if self.dt_us % self.SUB_STEP_US:
            step_ms = self.SUB_STEP_US / 1000
            raise ValueError(
                f"--autopilot {self.NAME}: dt_s must be a multiple of {step_ms} ms ({self.dt_s})"
            )
        self.message_handlers = self.MESSAGE_HANDLERS
        self.commands = self.COMMANDS
        state_iv = self.schedules["STATE"].interval_us
        self.default_intervals_us["ATTITUDE_TARGET"] = state_iv
        self.schedules["ATTITUDE_TARGET"] = Schedule(state_iv)
        self.inner = self.make_inner_loop(airframe, gains)
        self.params = self.make_params(airframe, gains)
        self.param_names = tuple(self.params)
        self.mode: Any = self.BOOT_MODE
        self.failsafe = False  # in the offboard-loss failsafe (cleared by a mode change)
        self.failsafes = 0  # offboard-loss failsafes taken
        self._px4_armed = False
        self._sp: AttitudeTarget | None = None  # the companion's last setpoint
        self._sp_at: float | None = None  # when it came (wall s; lockstep: sim s)
        self.flying: AttitudeSetpoint | None = None  # the setpoint the inner loop flies
        self._u: tuple[float, ...] = self._zero  # motor outputs in [0, 1]
        self._hold_r = (0.0, 0.0, 0.0)
        self._hold_yaw = 0.0
        self._took_off = False
        self._landed_since_us: int | None = None
        self._pending: list[Message] = []  # STATUSTEXTs raised inside a step

    BOOT_MODE: ClassVar[Any] = HOLD

    @classmethod
    def plant_substeps(cls, dt_us: int) -> int:
        """Whole physics sub-steps inside each inner-loop period (of at most 1 ms each)."""
        if dt_us % cls.SUB_STEP_US:
            return super().plant_substeps(dt_us)  # refused in __init__
        return dt_us // cls.SUB_STEP_US * super().plant_substeps(cls.SUB_STEP_US)

    @staticmethod
    def make_inner_loop(airframe: Airframe, gains: Any) -> Any:
        """The autopilot's attitude and rate loops (here PX4's)."""
        return Px4InnerLoop(airframe, gains)

    @staticmethod
    def make_params(airframe: Airframe, gains: Any) -> dict[str, float]:
        """The parameters PARAM_VALUE reports, by name."""
        return px4_params(airframe, gains)

    # ------------------------------------------------------------------ read-only state

    @property
    def armed(self) -> bool:
        return self._px4_armed

    @property
    def rotors_cut(self) -> bool:
        return False

    @property
    def applied_controls(self) -> tuple[float, ...]:
        """The motor outputs u_i in [0, 1] of the inner loop (0 while disarmed)."""
        return self._u if self._px4_armed else self._zero

    @property
    def rotor_commands(self) -> list[float]:
        """Rotor commands for thrusts u_i f_max (THR_MDL_FAC = 0: thrust linear in u)."""
        act = self.airframe.actuator
        return [act.command_for_thrust(u * act.f_max_N) for u in self.applied_controls]

    def offboard_signal(self, wall_s: float) -> bool:
        """True while setpoints arrive: the last at most COM_OF_LOSS_T old."""
        if self._sp_at is None:
            return False
        return self._sp_clock(wall_s) - self._sp_at <= self.params["COM_OF_LOSS_T"]

    def _sp_clock(self, wall_s: float) -> float:
        return self.t_s if self.lockstep else wall_s

    # ------------------------------------------------------------------ setpoints

    def _on_attitude_target(self, msg: Message, wall_s: float) -> list[Message]:
        if not self._for_me(msg):
            return []
        cmd = decode_attitude_target(msg)
        if cmd is None:
            self.stats.commands_ignored += 1
            return []
        if not self.lockstep:
            self._take_setpoint(cmd, wall_s)
            return []
        if cmd.t_ms * 1000 != self.t_us:
            self.stats.commands_ignored += 1
            return []
        self._take_setpoint(cmd, wall_s)
        if not self._running:
            if not self._px4_armed:
                self.stats.commands_prearm += 1
                return []  # determinism rule: time stays at 0 until armed
            self._running = True
        if self._resends == 0:  # Karn's rule
            self.round_trip.add(wall_s - self._state_wall)
        return self._advance(wall_s)

    def _take_setpoint(self, cmd: AttitudeTarget, wall_s: float) -> None:
        self.stats.commands_applied += 1
        self._sp = cmd
        self._sp_at = self._sp_clock(wall_s)

    # ------------------------------------------------------------------ modes, arming

    def request_mode(self, main: int, sub: int, wall_s: float) -> tuple[int, list[Message]]:
        """A mode change (DO_SET_MODE, SET_MODE): (MAV_RESULT, STATUSTEXTs)."""
        mode = MODE_OF_CUSTOM.get((main, sub))
        if mode is None:
            text = f"mode {main}/{sub} not supported"
            return mavlink.MAV_RESULT_UNSUPPORTED, [self._warn(text)]
        if mode is self.mode:
            return mavlink.MAV_RESULT_ACCEPTED, []
        if mode.needs_rc:
            text = f"Switching to {mode.name} is not possible: no RC"
            return mavlink.MAV_RESULT_DENIED, [self._warn(text)]
        if mode is OFFBOARD and not self.offboard_signal(wall_s):
            text = "Switching to Offboard not possible: no setpoints"
            return mavlink.MAV_RESULT_DENIED, [self._warn(text)]
        return mavlink.MAV_RESULT_ACCEPTED, self._enter(mode)

    def _enter(self, mode: Px4Mode, why: str = "") -> list[Message]:
        self.mode = mode
        self.failsafe = bool(why)
        x = self.plant.state()
        self._hold_r, self._hold_yaw = x.r_G, heading_of(x.q_GB)
        text = f"{why}mode {mode.name}" if why else f"mode changed to {mode.name}"
        sev = mavlink.MAV_SEVERITY_CRITICAL if why else mavlink.MAV_SEVERITY_INFO
        return [self._statustext(sev, text)]

    def arm_disarm(self, arm: float, force: bool, wall_s: float) -> tuple[int, list[Message]]:
        """MAV_CMD_COMPONENT_ARM_DISARM: (MAV_RESULT, STATUSTEXTs)."""
        if arm == 1.0:
            if self._px4_armed:
                return mavlink.MAV_RESULT_ACCEPTED, []
            if not force:
                if not self.mode.armable:
                    text = f"Arming denied: not possible in {self.mode.name}"
                    return mavlink.MAV_RESULT_DENIED, [self._warn(text)]
                if self.mode is OFFBOARD and not self.offboard_signal(wall_s):
                    return mavlink.MAV_RESULT_DENIED, [self._warn("Arming denied: no setpoints")]
            self._px4_armed = True
            self._took_off = False
            self._landed_since_us = None
            self.inner.reset()
            return mavlink.MAV_RESULT_ACCEPTED, [self._info("Armed by external command")]
        if arm == 0.0:
            if not self._px4_armed:
                return mavlink.MAV_RESULT_ACCEPTED, []
            if not (self.plant.landed or force):
                return mavlink.MAV_RESULT_DENIED, [self._warn("Disarming denied: not landed")]
            self._disarm()
            return mavlink.MAV_RESULT_ACCEPTED, [self._info("Disarmed by external command")]
        return mavlink.MAV_RESULT_DENIED, []

    def _disarm(self) -> None:
        self._px4_armed = False
        self._u = self._zero
        self.flying = None
        self.inner.reset()

    def _warn(self, text: str) -> Message:
        return self._statustext(mavlink.MAV_SEVERITY_WARNING, text)

    def _info(self, text: str) -> Message:
        return self._statustext(mavlink.MAV_SEVERITY_INFO, text)

    # ------------------------------------------------------------------ failsafes

    def _watchdog(self, wall_s: float) -> list[Message]:
        """Real time: offboard loss -> Hold (not a rotor cut)."""
        if self.mode is not OFFBOARD or not self._px4_armed or self.offboard_signal(wall_s):
            return []
        self.failsafes += 1
        return self._enter(HOLD, "Failsafe: offboard lost, ")

    # ------------------------------------------------------------------ physics

    def _integrate(self) -> None:
        """The inner loop at 1 kHz inside the step, each sub-step holding its commands."""
        dt_sub_s = self.SUB_STEP_US / 1e6
        for _ in range(self.dt_us // self.SUB_STEP_US):
            x = self.plant.state()
            sp = self._setpoint(x) if self._px4_armed else None
            self.flying = sp
            if sp is None:
                self._u = self._zero
                self.inner.reset()
            else:
                self._u = self.inner.update(sp, x, self.plant.landed, dt_sub_s)
            self.plant.advance(self.rotor_commands, dt_sub_s)
        self._auto_disarm()

    def _setpoint(self, x: Any) -> AttitudeSetpoint | None:
        """What the current mode flies (None: motors off, e.g. Hold or Land on the ground)."""
        return self.MODE_SETPOINT[self.mode.name](self, x)

    def _offboard_setpoint(self, x: Any) -> AttitudeSetpoint | None:
        sp = self._sp
        return None if sp is None else AttitudeSetpoint(sp.q_GB, sp.Omega_B, sp.thrust)

    def _hold_setpoint(self, x: Any) -> AttitudeSetpoint | None:
        if self.plant.landed and not self._took_off:
            return None
        return hold_setpoint(x, self._hold_r, self._hold_yaw, self.airframe)

    def _land_setpoint(self, x: Any) -> AttitudeSetpoint | None:
        if self.plant.landed:
            return None
        return hold_setpoint(x, self._hold_r, self._hold_yaw, self.airframe, land=True)

    def _auto_disarm(self) -> None:
        """COM_DISARM_LAND (DISARM_DELAY_PARAM): disarm once landed that long after flying."""
        if not self._px4_armed:
            return
        if not self.plant.landed:
            self._took_off = True
            self._landed_since_us = None
            return
        if not self._took_off:
            return
        if self._landed_since_us is None:
            self._landed_since_us = self.t_us
        elif self.t_us - self._landed_since_us >= round(self.params[self.DISARM_DELAY_PARAM] * 1e6):
            self._disarm()
            self._pending.append(self._info(self.AUTO_DISARM_TEXT))

    def _advance(self, wall_s: float) -> list[Message]:
        out = super()._advance(wall_s)
        pending, self._pending = self._pending, []
        return pending + out

    # ------------------------------------------------------------------ messages

    def _on_set_mode(self, msg: Message, wall_s: float) -> list[Message]:
        """SET_MODE (no ACK in MAVLink): the STATUSTEXTs of the change or the refusal."""
        if msg.target_system not in (0, self.sysid):
            return []
        if not msg.base_mode & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return [self._warn("SET_MODE without custom mode: ignored")]
        cm = int(msg.custom_mode)
        return self.request_mode((cm >> 16) & 0xFF, (cm >> 24) & 0xFF, wall_s)[1]

    def _on_param_request_read(self, msg: Message, wall_s: float) -> list[Message]:
        if not self._for_me(msg):
            return []
        idx = int(msg.param_index)
        if idx >= 0:
            name = self.param_names[idx] if idx < len(self.param_names) else None
        else:
            pid = msg.param_id
            name = (pid.decode(errors="replace") if isinstance(pid, bytes) else pid).rstrip("\0")
        return [] if name not in self.params else [self._param_value(name)]

    def _on_param_request_list(self, msg: Message, wall_s: float) -> list[Message]:
        if not self._for_me(msg):
            return []
        return [self._param_value(name) for name in self.param_names]

    def param_type(self, name: str) -> int:
        """MAV_PARAM_TYPE of a parameter (PX4's here: all REAL32)."""
        return mavlink.MAV_PARAM_TYPE_REAL32

    def _param_value(self, name: str) -> Message:
        return self.enc.param_value_encode(
            name.encode(),
            float(self.params[name]),
            self.param_type(name),
            len(self.param_names),
            self.param_names.index(name),
        )


_MODE_SETPOINT: dict[str, Callable[[Px4Vehicle, Any], AttitudeSetpoint | None]] = {
    OFFBOARD.name: Px4Vehicle._offboard_setpoint,
    HOLD.name: Px4Vehicle._hold_setpoint,
    LAND.name: Px4Vehicle._land_setpoint,
}


# --------------------------------------------------------------------------- commands


def do_set_mode(v: Px4Vehicle, msg: Message, wall_s: float) -> list[Message]:
    """MAV_CMD_DO_SET_MODE: param1 CUSTOM_MODE_ENABLED, param2 main, param3 sub."""
    if not int(msg.param1) & mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
        return [ack(v, msg, mavlink.MAV_RESULT_DENIED)]
    if not all(math.isfinite(p) for p in (msg.param2, msg.param3)):
        return [ack(v, msg, mavlink.MAV_RESULT_DENIED)]
    result, texts = v.request_mode(int(msg.param2), int(msg.param3), wall_s)
    return [ack(v, msg, result), *texts]


def arm_disarm(v: Px4Vehicle, msg: Message, wall_s: float) -> list[Message]:
    """MAV_CMD_COMPONENT_ARM_DISARM: param1 1 arm / 0 disarm, param2 21196 forces."""
    force = math.isfinite(msg.param2) and round(msg.param2) == FORCE_ARM_DISARM
    result, texts = v.arm_disarm(msg.param1, force, wall_s)
    return [ack(v, msg, result), *texts]


def px4_set_message_interval(v: Px4Vehicle, msg: Message, wall_s: float) -> list[Message]:
    """SET_MESSAGE_INTERVAL; the state's interval also sets ATTITUDE_TARGET's. In lockstep
    the state goes out every step: an interval of dt (or 0) is accepted, others DENIED."""
    mid = msg.param1
    name = v.stream_of_message_id.get(int(mid)) if math.isfinite(mid) else None
    if name == "STATE" and v.lockstep and msg.param2 == v.dt_us:
        return [ack(v, msg, mavlink.MAV_RESULT_ACCEPTED)]
    out = set_message_interval(v, msg, wall_s)
    if name == "STATE":
        state, target = v.schedules["STATE"], v.schedules["ATTITUDE_TARGET"]
        target.interval_us, target.next_us = state.interval_us, state.next_us
    return out


_PX4_COMMANDS = {
    **COMMANDS,
    mavlink.MAV_CMD_DO_SET_MODE: do_set_mode,
    mavlink.MAV_CMD_COMPONENT_ARM_DISARM: arm_disarm,
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: px4_set_message_interval,
}
_PX4_MESSAGE_HANDLERS = {
    "SET_ATTITUDE_TARGET": Px4Vehicle._on_attitude_target,
    "COMMAND_LONG": SimVehicle._on_command_message,
    "COMMAND_INT": SimVehicle._on_command_message,
    "TIMESYNC": SimVehicle._on_timesync,
    "SET_MODE": Px4Vehicle._on_set_mode,
    "PARAM_REQUEST_READ": Px4Vehicle._on_param_request_read,
    "PARAM_REQUEST_LIST": Px4Vehicle._on_param_request_list,
}


Px4Vehicle.MODE_SETPOINT = _MODE_SETPOINT
Px4Vehicle.COMMANDS = _PX4_COMMANDS
Px4Vehicle.MESSAGE_HANDLERS = _PX4_MESSAGE_HANDLERS
