"""Driving an autopilot as a companion computer does (`--vehicle-interface attitude`).

The vehicle is an autopilot (PX4) whose own attitude and rate loops fly the
SET_ATTITUDE_TARGET stream mavctl sends (mavctl.core.attitude_setpoint). mavctl:

- asks for the state streams it needs at the position rate (MAV_CMD_SET_MESSAGE_INTERVAL
  for ATTITUDE_QUATERNION and LOCAL_POSITION_NED) and for the autopilot's hover thrust
  (PARAM_REQUEST_READ of the face's parameter), again every REQUEST_S until they come;
- streams setpoints always (PX4 enters OFFBOARD only with a stream running);
- when its own autopilot (the GCS face) is armed: asks for the offboard mode (DO_SET_MODE)
  and then for arming (COMPONENT_ARM_DISARM), every REQUEST_S until the vehicle's HEARTBEAT
  shows both; when it disarms (landed, or the GCS): asks the vehicle to disarm;
- once it had the vehicle in the offboard mode, armed: if the vehicle leaves it (a pilot
  took over, a failsafe fired), it stops asking and commanding and tells the caller
  (`left`): the controller then disarms its own side and tells the GCS; it never asks for
  the mode, for arming or for disarming again until the GCS arms it again (a vehicle in a
  pilot's hands is not disarmed from here).

Which autopilot: its HEARTBEAT.autopilot picks the row of FACES (the offboard mode's
custom_mode and how to ask for it, the hover-thrust parameter). Pure: messages and `now`
[s, the caller's monotonic clock] in, messages out.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavctl.autopilot.px4_modes import Mode
from mavctl.link.dialect import mavlink

REQUEST_S = 0.5  # a pending request (mode, arm, streams, parameter) is sent again this often [s]
STREAMED = (
    mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION,
    mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED,
)


@dataclass(frozen=True)
class AutopilotFace:
    """What differs between autopilots: name; offboard_mode: HEARTBEAT custom_mode of the
    mode that flies external attitude setpoints; mode_params: DO_SET_MODE param1..3 asking
    for it; hover_param: the parameter holding the normalised hover thrust."""

    name: str
    offboard_mode: int
    mode_params: tuple[float, float, float]
    hover_param: str


FACES: dict[int, AutopilotFace] = {
    mavlink.MAV_AUTOPILOT_PX4: AutopilotFace(
        "PX4",
        Mode.OFFBOARD.custom_mode,
        (float(mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED), 6.0, 0.0),  # PX4 main mode 6
        "MPC_THR_HOVER",
    ),
}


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
        if self.face is not None and name.rstrip("\x00") == self.face.hover_param:
            if math.isfinite(msg.param_value) and 0.0 < msg.param_value < 1.0:
                self.t_hover = float(msg.param_value)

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
            out += self._due("mode", now, self._mode_message())
        elif not self.vehicle_armed:
            out += self._due("arm", now, self._arm_message(True))
        return out, left

    def _setup_requests(self, now: float) -> list:
        out: list = []
        if not set(STREAMED) <= self.streams_seen or not self._interval_set:
            out += self._due("streams", now, *self._interval_messages())
        if self.t_hover is None:
            param = self.face.hover_param.encode()
            out += self._due(
                "param", now, self.enc.param_request_read_encode(self.vehicle_sysid, 0, param, -1)
            )
        return out

    @property
    def _interval_set(self) -> bool:
        return self._next.get("streams", -math.inf) > -math.inf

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
