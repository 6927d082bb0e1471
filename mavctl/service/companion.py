"""Driving an autopilot as a companion computer does (`--vehicle-interface attitude`).

The vehicle is an autopilot (PX4, ArduPilot) whose own attitude and rate loops fly the
SET_ATTITUDE_TARGET stream mavctl sends (mavctl.core.attitude_setpoint). mavctl:

- asks for the state streams it needs at the position rate (MAV_CMD_SET_MESSAGE_INTERVAL
  for ATTITUDE_QUATERNION and LOCAL_POSITION_NED) and for the autopilot's hover thrust
  (PARAM_REQUEST_READ of the face's parameter), again every REQUEST_S until they come;
- streams setpoints always (PX4 enters OFFBOARD only with a stream running), each one as
  the autopilot must receive it (`adapt`: ArduCopter's angle boost compensated);
- when its own autopilot (the GCS face) is armed: asks for the offboard mode (DO_SET_MODE)
  and then for arming (COMPONENT_ARM_DISARM), every REQUEST_S until the vehicle's HEARTBEAT
  shows both; when it disarms (landed, or the GCS): asks the vehicle to disarm;
- once it had the vehicle in the offboard mode, armed: if the vehicle leaves it (a pilot
  took over, a failsafe fired), it stops asking and commanding and tells the caller
  (`left`): the controller then disarms its own side and tells the GCS; it never asks for
  the mode, for arming or for disarming again until the GCS arms it again (a vehicle in a
  pilot's hands is not disarmed from here).

Which autopilot: its HEARTBEAT.autopilot picks the row of FACES (the offboard mode's
custom_mode and how to ask for it, the hover-thrust parameter, the parameter bits the
autopilot needs set to read mavctl's thrust as a thrust, and whether it boosts the thrust
with the tilt). Before the offboard mode is asked for, every required bit must be set: the
parameter is read, a missing bit is set with PARAM_SET (bit-or, the other bits kept; a
NOTICE to the GCS once, in `notices`) and the mode waits for the autopilot's PARAM_VALUE
confirming it. Pure: messages and `now` [s, the caller's monotonic clock] in, messages out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavctl.autopilot.px4_modes import Mode
from mavctl.link.dialect import mavlink
from mavctl.link.vehicle_link import AttitudeTarget

REQUEST_S = 0.5  # a pending request (mode, arm, streams, parameter) is sent again this often [s]
STREAMED = (
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
)


@dataclass(frozen=True)
class RequiredBits:
    """Bits that must be set in an integer parameter: name, the bits, its MAV_PARAM_TYPE."""

    name: str
    bits: int
    param_type: int


@dataclass(frozen=True)
class AutopilotFace:
    """What differs between autopilots: name; offboard_mode: HEARTBEAT custom_mode of the
    mode that flies external attitude setpoints; mode_params: DO_SET_MODE param1..3 asking
    for it; hover_param: the parameter holding the normalised hover thrust; required: bits
    set before the mode is asked for; angle_boost_param: a parameter that, while nonzero,
    makes the autopilot divide the thrust by cos(target tilt) (the companion then sends
    thrust cos(tilt), so that the thrust flown is mavctl's), None: no boost."""

    name: str
    offboard_mode: int
    mode_params: tuple[float, float, float]
    hover_param: str
    required: tuple[RequiredBits, ...] = ()
    angle_boost_param: str | None = None

    @property
    def read_params(self) -> tuple[str, ...]:
        """The parameters read before the mode is asked for."""
        boost = () if self.angle_boost_param is None else (self.angle_boost_param,)
        return tuple(r.name for r in self.required) + boost


ARDUCOPTER_GUIDED_NOGPS = 20  # ArduCopter mode.h Number::GUIDED_NOGPS
GUID_OPTIONS_THRUST_AS_THRUST = 1 << 3  # SetAttitudeTarget interprets Thrust As Thrust


FACES: dict[int, AutopilotFace] = {
    mavlink.MAV_AUTOPILOT_PX4: AutopilotFace(
        "PX4",
        Mode.OFFBOARD.custom_mode,
        (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), 6.0, 0.0),  # PX4 main mode 6
        "MPC_THR_HOVER",
    ),
    # ArduCopter: GUIDED_NOGPS flies SET_ATTITUDE_TARGET without needing the autopilot's own
    # position estimate (GUIDED would, for no use here: mavctl closes the position loop); its
    # thrust field is a climb rate unless GUID_OPTIONS bit 3, and a thrust so read is
    # boosted by 1 / cos(target tilt) while ATC_ANGLE_BOOST is on (ArduCopter default)
    mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: AutopilotFace(
        "ArduPilot",
        ARDUCOPTER_GUIDED_NOGPS,
        (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), float(ARDUCOPTER_GUIDED_NOGPS), 0.0),
        "MOT_THST_HOVER",
        required=(
            RequiredBits(
                "GUID_OPTIONS", GUID_OPTIONS_THRUST_AS_THRUST, mavlink.MAV_PARAM_TYPE_INT32
            ),
        ),
        angle_boost_param="ATC_ANGLE_BOOST",
    ),
}


def tilt_cosine(q_GB: tuple[float, float, float, float]) -> float:
    """cos of the tilt of attitude q_GB: the body z axis' vertical component in G."""
    return 1.0 - 2.0 * (q_GB[1] * q_GB[1] + q_GB[2] * q_GB[2])


class Companion:
    """The companion's side of the offboard hand-shake (module docstring)."""

    def __init__(self, enc, position_rate_hz: float) -> None:
        self.enc = enc
        self.interval_us = int(round(1e6 / position_rate_hz))
        self.face: AutopilotFace | None = None
        self.vehicle_sysid = 0
        self.vehicle_armed = False
        self.vehicle_mode: int | None = None
        self.t_hover: float | None = None  # the autopilot's, once read
        self.streams_seen: set[int] = set()
        self.params: dict[str, float] = {}  # the face's read_params, as the autopilot says
        self.notices: list[str] = []  # for the GCS (NOTICE), taken by the caller
        self._noticed: set[str] = set()
        self.had_control = False  # it was in the offboard mode, armed, under us
        self.gave_up = False  # it left: no request until the GCS arms us again
        self._wanted = False  # our armed state at the last update
        self._next: dict[str, float] = {}  # request kind -> wall time of the next one

    # ------------------------------------------------------------------ inputs
    def on_heartbeat(self, msg) -> None:
        if msg.type == mavlink.MAV_TYPE_GCS:
            return
        self.face = FACES.get(msg.autopilot, self.face)
        self.vehicle_sysid = msg.get_srcSystem()
        self.vehicle_armed = bool(msg.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)
        self.vehicle_mode = msg.custom_mode

    def on_param(self, msg) -> None:
        name = msg.param_id if isinstance(msg.param_id, str) else msg.param_id.decode()
        name = name.rstrip("\x00")
        if self.face is None or not math.isfinite(msg.param_value):
            return
        if name == self.face.hover_param and 0.0 < msg.param_value < 1.0:
            self.t_hover = float(msg.param_value)
        if name in self.face.read_params:
            self.params[name] = float(msg.param_value)

    def _missing_bits(self, r: RequiredBits) -> int | None:
        """The required bits not set (None: the parameter not read yet)."""
        value = self.params.get(r.name)
        return None if value is None else r.bits & ~int(value)

    @property
    def configured(self) -> bool:
        """Every required bit confirmed set and the angle boost known: the mode may be asked."""
        if self.face is None:
            return False
        if any(self._missing_bits(r) != 0 for r in self.face.required):
            return False
        return self.face.angle_boost_param is None or self.face.angle_boost_param in self.params

    def adapt(self, cmd: AttitudeTarget) -> AttitudeTarget:
        """The setpoint as this autopilot must receive it: with the angle boost on, the
        thrust times cos(target tilt), which the boost divides out again."""
        boost = None if self.face is None else self.face.angle_boost_param
        if boost is None or not self.params.get(boost, 1.0):
            return cmd
        return cmd._replace(thrust=cmd.thrust * max(tilt_cosine(cmd.q_GB), 0.1))

    def on_state_message(self, msg_id: int) -> None:
        self.streams_seen.add(msg_id)

    @property
    def in_offboard(self) -> bool:
        return self.face is not None and self.vehicle_mode == self.face.offboard_mode

    @property
    def in_control(self) -> bool:
        """The vehicle flies our setpoints: armed, in its offboard mode."""
        return self.vehicle_armed and self.in_offboard

    # ------------------------------------------------------------------ decisions
    def update(self, want_armed: bool, now: float) -> tuple[list, bool]:
        """The requests due now for our own armed state `want_armed`; and whether the
        vehicle just left our control (the caller disarms its side and tells the GCS)."""
        if self.face is None:
            return [], False
        out = self._setup_requests(now)
        if want_armed and not self._wanted:  # armed anew by the GCS: ask again
            self.gave_up = False
        self._wanted = want_armed
        left = False
        if self.in_control and want_armed:
            self.had_control = True
        elif self.had_control and not self.in_control and not self.gave_up:
            self.had_control, self.gave_up, left = False, True, True
        if self.gave_up:  # not ours any more: no mode, no arming, no disarming
            return out, left
        if not want_armed:
            self.had_control = False
            if self.vehicle_armed:
                out += self._due("disarm", now, self._arm_message(False))
            return out, left
        if not self.in_offboard:
            if self.configured:
                out += self._due("mode", now, self._mode_message())
        elif not self.vehicle_armed:
            out += self._due("arm", now, self._arm_message(True))
        return out, left

    def _setup_requests(self, now: float) -> list:
        out: list = []
        # asked at least once (a vehicle may stream them by default, at another rate), and
        # again until both are seen
        if not set(STREAMED) <= self.streams_seen or "streams" not in self._next:
            out += self._due("streams", now, *self._interval_messages())
        if self.t_hover is None:
            out += self._due("param", now, self._read_message(self.face.hover_param))
        for name in self.face.read_params:
            if name not in self.params:
                out += self._due(f"read {name}", now, self._read_message(name))
        for r in self.face.required:
            missing = self._missing_bits(r)
            if not missing:
                continue
            value = float(int(self.params[r.name]) | r.bits)  # bit-or: the other bits kept
            if r.name not in self._noticed:
                self._noticed.add(r.name)
                self.notices.append(
                    f"setting {self.face.name} {r.name} {int(self.params[r.name])} -> "
                    f"{int(value)} (bits {r.bits})"
                )
            msg = self.enc.param_set_encode(
                self.vehicle_sysid, 1, r.name.encode(), value, r.param_type
            )
            out += self._due(f"set {r.name}", now, msg)
        return out

    def _read_message(self, name: str):
        return self.enc.param_request_read_encode(self.vehicle_sysid, 0, name.encode(), -1)

    def _due(self, kind: str, now: float, *msgs) -> list:
        if now < self._next.get(kind, -math.inf):
            return []
        self._next[kind] = now + REQUEST_S
        return list(msgs)

    def _command(self, command: int, *params: float):
        p = list(params) + [0.0] * (7 - len(params))
        return self.enc.command_long_encode(self.vehicle_sysid, 1, command, 0, *p)

    def _interval_messages(self) -> list:
        return [
            self._command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, float(mid), self.interval_us)
            for mid in STREAMED
        ]

    def _mode_message(self):
        return self._command(mavlink.MAV_CMD_DO_SET_MODE, *self.face.mode_params)

    def _arm_message(self, arm: bool):
        return self._command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1.0 if arm else 0.0)
