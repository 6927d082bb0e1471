"""Plausibility of the vehicle's state samples: what the controller refuses to fly on.

A sample that is not finite never becomes a VehicleState (mavctl.link.vehicle_link drops it).
The finite ones are checked here against the last accepted sample before the controller
uses them. A sample is rejected (with its reason) when

* its time goes back (a stale or reordered sample), jumps forward by more than
  FORWARD_MAX_S, or repeats the last time with different values (the same time with the
  same values is a lockstep re-send, accepted);
* the speed |v| exceeds SPEED_MAX_M_S;
* the position moves away from r_prev + v_prev dt by more than
  POSITION_JUMP_M + SPEED_MAX_M_S dt;
* the attitude rotates away from the last one by more than
  ATTITUDE_JUMP_RAD + RATE_MAX_RAD_S dt.

A genuine step of the vehicle's own estimate (a position reset, a re-aligned heading, a
restarted vehicle whose time starts again from 0) would be rejected forever by these rules,
so a jump is accepted once it persists: when two consecutive rejected samples are
consistent with each other (the second passes the rules against the first, its speed is
plausible), the second is accepted and becomes the new reference. A single spoofed or
corrupted sample is therefore never flown on.

Units: SI, the paper's frames (G = North-West-Up, B = FLU). Pure: no clock, no I/O.
"""

from __future__ import annotations

import math

from mavctl.core.state import VehicleState

__all__ = ["StateChecker"]

FORWARD_MAX_S = 1.0  # the largest forward step of the vehicle's time [s]
SPEED_MAX_M_S = 50.0  # no multirotor here flies faster [m/s]
POSITION_JUMP_M = 1.0  # allowed position innovation on top of SPEED_MAX dt [m]
RATE_MAX_RAD_S = 35.0  # 2000 deg/s, a gyro's range [rad/s]
ATTITUDE_JUMP_RAD = math.radians(20.0)  # allowed attitude innovation on top [rad]


def _angle_between(a: tuple, b: tuple) -> float:
    """Rotation angle [rad] between two unit quaternions (either sign)."""
    d = abs(a[0] * b[0] + a[1] * b[1] + a[2] * b[2] + a[3] * b[3])
    return 2.0 * math.acos(min(1.0, d))


def jump_reason(prev: VehicleState, new: VehicleState) -> str | None:
    """Why `new` cannot follow `prev` (time, speed, position or attitude jump), or None."""
    dt = new.t_s - prev.t_s
    if dt < 0.0:
        return f"time went back {-dt:.3f} s"
    if dt > FORWARD_MAX_S:
        return f"time jumped {dt:.3g} s ahead"
    if dt == 0.0 and new != prev:
        return "repeated time with other values"
    speed = math.sqrt(sum(c * c for c in new.v_G))
    if speed > SPEED_MAX_M_S:
        return f"speed {speed:.0f} m/s"
    predicted = [r + v * dt for r, v in zip(prev.r_G, prev.v_G, strict=True)]
    moved = math.dist(predicted, new.r_G)
    if moved > POSITION_JUMP_M + SPEED_MAX_M_S * dt:
        return f"position jump {moved:.1f} m"
    turned = _angle_between(prev.q_GB, new.q_GB)
    if turned > ATTITUDE_JUMP_RAD + RATE_MAX_RAD_S * dt:
        return f"attitude jump {math.degrees(turned):.0f} deg"
    return None


class StateChecker:
    """Accepts or rejects each finite sample against the last accepted one."""

    def __init__(self) -> None:
        self.last: VehicleState | None = None  # the last accepted sample
        self._candidate: VehicleState | None = None  # a rejected jump that may persist

    def check(self, new: VehicleState) -> str | None:
        """None if `new` is accepted (it becomes the reference), else the reason."""
        prev = self.last
        if prev is None:
            speed = math.sqrt(sum(c * c for c in new.v_G))
            if speed > SPEED_MAX_M_S:
                return f"speed {speed:.0f} m/s"
            self.last = new  # the first sample
            return None
        reason = jump_reason(prev, new)
        if reason is None:
            self.last, self._candidate = new, None
            return None
        cand = self._candidate
        if cand is not None and jump_reason(cand, new) is None:
            self.last, self._candidate = new, None  # the jump persisted: a real step
            return None
        self._candidate = new
        return reason
