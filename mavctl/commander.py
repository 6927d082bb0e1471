"""What the ground station asks for: arming and position targets (pure logic, no I/O).

Handled here (the minimum to fly; modes and missions build on it):
- COMMAND_LONG MAV_CMD_COMPONENT_ARM_DISARM: param1 = 1 arms, 0 disarms, answered with a
  COMMAND_ACK. Arming is refused (TEMPORARILY_REJECTED) while the vehicle link is down or
  no valid state has arrived yet. Disarming is accepted on the ground (altitude below
  `landed_alt_m` and speed below 0.5 m/s) or when forced (param2 = 21196, as in PX4 and
  ArduPilot); in flight it is DENIED. Any other command gets UNSUPPORTED (never silence).
- SET_POSITION_TARGET_LOCAL_NED in MAV_FRAME_LOCAL_NED, type_mask honoured:
  position given -> rbar is that point (with the velocity, if given, as vbar feed-forward);
  position ignored but velocity given -> rbar moves from where the target was at that
  velocity (velocity control); yaw given -> heading; yaw ignored -> the heading is kept.
  Acceleration and force fields are not used (flagged ignored or not). A target with a
  NaN/inf in a used field, or in another frame, is rejected with a STATUSTEXT and the
  previous target is kept.
On arming the target is the current position and heading (hold), unless a target was
sent while disarmed (since the last disarm): that one is kept, so a client can send the
target first and then arm.
"""

from __future__ import annotations

import math
from typing import NamedTuple

from mavctl.frames import heading_g_from_yaw_ned, vec_g_from_ned
from mavctl.so3 import attitude_matrix
from mavctl.state import Setpoint, Vec3, VehicleState
from mavctl.vehicle_link import mavlink

FORCE_DISARM_MAGIC = 21196
_IGNORE_POS = 0b111
_IGNORE_VEL = 0b111000
_IGNORE_YAW = 1 << 10


class Ack(NamedTuple):
    command: int
    result: int


class Text(NamedTuple):
    severity: int
    text: str


def heading_of(q_GB) -> float:
    """Heading [rad] of the body x axis about z_G (from x_G), as the CA1 psi of a level pose."""
    x_axis = attitude_matrix(q_GB)[0]
    return math.atan2(x_axis[1], x_axis[0])


class Commander:
    """Armed flag and position target, driven by ground-station messages."""

    def __init__(self, landed_alt_m: float = 0.1) -> None:
        self.landed_alt_m = landed_alt_m
        self.armed = False
        self._r0: Vec3 = (0.0, 0.0, 0.0)
        self._v: Vec3 = (0.0, 0.0, 0.0)
        self._moving = (False, False, False)
        self._t0 = 0.0
        self._psi = 0.0
        self._target_while_disarmed = False

    # ------------------------------------------------------------------ queries
    def setpoint(self, t_s: float) -> Setpoint:
        """The position command at vehicle time t_s [s]."""
        dt = t_s - self._t0
        r = tuple(
            r0 + v * dt if moving else r0
            for r0, v, moving in zip(self._r0, self._v, self._moving, strict=True)
        )
        return Setpoint(r_G=r, v_G=self._v, psi_rad=self._psi)

    def on_ground(self, state: VehicleState) -> bool:
        speed = math.sqrt(sum(v * v for v in state.v_G))
        return state.r_G[2] < self.landed_alt_m and speed < 0.5

    # ------------------------------------------------------------------ changes
    def hold(self, state: VehicleState) -> None:
        """Target = the current position and heading, at rest."""
        self._r0, self._v, self._moving = state.r_G, (0.0, 0.0, 0.0), (False, False, False)
        self._t0 = state.t_s
        self._psi = heading_of(state.q_GB)

    def handle(self, msg, state: VehicleState | None, link_ok: bool) -> list[Ack | Text]:
        """React to one GCS message; returns the replies to send."""
        kind = msg.get_type()
        if kind == "COMMAND_LONG":
            return self._command(msg, state, link_ok)
        if kind == "SET_POSITION_TARGET_LOCAL_NED":
            return self._position_target(msg, state)
        return []

    def _command(self, msg, state, link_ok) -> list[Ack | Text]:
        cmd = msg.command
        if cmd != mavlink.MAV_CMD_COMPONENT_ARM_DISARM:
            return [Ack(cmd, mavlink.MAV_RESULT_UNSUPPORTED)]
        if msg.param1 == 1.0:
            if not link_ok or state is None:
                return [
                    Ack(cmd, mavlink.MAV_RESULT_TEMPORARILY_REJECTED),
                    Text(mavlink.MAV_SEVERITY_WARNING, "Arming denied: no vehicle state"),
                ]
            if not self.armed:
                self.armed = True
                if not self._target_while_disarmed:
                    self.hold(state)
            return [Ack(cmd, mavlink.MAV_RESULT_ACCEPTED), Text(mavlink.MAV_SEVERITY_INFO, "Armed")]
        if msg.param1 == 0.0:
            forced = int(msg.param2) == FORCE_DISARM_MAGIC
            if self.armed and not forced and state is not None and not self.on_ground(state):
                return [
                    Ack(cmd, mavlink.MAV_RESULT_DENIED),
                    Text(mavlink.MAV_SEVERITY_WARNING, "Disarm denied: vehicle in the air"),
                ]
            self.armed = False
            return [
                Ack(cmd, mavlink.MAV_RESULT_ACCEPTED),
                Text(mavlink.MAV_SEVERITY_INFO, "Disarmed"),
            ]
        return [Ack(cmd, mavlink.MAV_RESULT_DENIED)]

    def _position_target(self, msg, state) -> list[Ack | Text]:
        if msg.coordinate_frame != mavlink.MAV_FRAME_LOCAL_NED:
            return [
                Text(
                    mavlink.MAV_SEVERITY_WARNING,
                    f"Position target rejected: frame {msg.coordinate_frame} "
                    "unsupported (use MAV_FRAME_LOCAL_NED)",
                )
            ]
        mask = msg.type_mask
        use_pos = [not mask & (1 << i) for i in range(3)]
        use_vel = [not mask & (1 << (3 + i)) for i in range(3)]
        use_yaw = not mask & _IGNORE_YAW
        pos = vec_g_from_ned((msg.x, msg.y, msg.z))
        vel = vec_g_from_ned((msg.vx, msg.vy, msg.vz))
        used = [p for p, u in zip(pos, use_pos, strict=True) if u]
        used += [v for v, u in zip(vel, use_vel, strict=True) if u]
        used += [msg.yaw] if use_yaw else []
        if not all(math.isfinite(x) for x in used):
            return [
                Text(
                    mavlink.MAV_SEVERITY_WARNING,
                    "Position target rejected: NaN or inf in a used field",
                )
            ]
        t = state.t_s if state is not None else self._t0
        current = self.setpoint(t).r_G
        self._r0 = tuple(p if u else c for p, u, c in zip(pos, use_pos, current, strict=True))
        self._v = tuple(v if u else 0.0 for v, u in zip(vel, use_vel, strict=True))
        self._moving = tuple(uv and not up for up, uv in zip(use_pos, use_vel, strict=True))
        self._t0 = t
        if use_yaw:
            self._psi = heading_g_from_yaw_ned(msg.yaw)
        elif not self.armed and state is not None:
            self._psi = heading_of(state.q_GB)
        self._target_while_disarmed = not self.armed
        return []
