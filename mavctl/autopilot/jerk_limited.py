"""Jerk-limited references (PX4's auto trajectories): position, vbar and abar of a move.

Pure logic, no clock: a profile is planned once, at the vehicle time t0_s a move begins
(from the reference's state then), and sampled at any later vehicle time; the samples feed
the position law's (rbar_G, vbar_G, abar_G) (mavctl.core.position_controller: + m abar).
The profiles are ruckig's (https://github.com/pantor/ruckig, time-optimal third-order
profiles from any start state; one `calculate` per move, ~1 us, then `at_time` per sample):
the few lines of planning glue here are ours, the profile mathematics is not, because a
from-any-state, time-optimal, velocity/acceleration/jerk-limited profile with braking is a
published algorithm with its own test suite that a small re-implementation would not match.

Two kinds of move (frames: G = North-West-Up, z up; [m], [m/s], [m/s^2], [m/s^3]):
- `PathProfile`: along the straight line start -> end, one degree of freedom s in [0, L]
  planned to arrive at rest; r = start + u s, v = u sdot, a = u sddot, so the reference
  never leaves the line. The limits along the line are the horizontal and vertical limits
  projected on it (as the navigator's segment speed): |a_xy| <= MPC_ACC_HOR, climb
  acceleration <= MPC_ACC_UP_MAX, descent acceleration <= MPC_ACC_DOWN_MAX, |jerk| <=
  MPC_JERK_AUTO (along the line). A start velocity/acceleration (a re-timed move) is
  projected on the line.
- `PointProfile`: three independent axes from any (r, v, a) to a point at rest, time-
  synchronised (phase-synchronised, i.e. straight, when the start is at rest or moving
  along the line to the target): per-axis limits, so on a diagonal the norm of v or a may
  reach sqrt(2) (or sqrt(3)) times the axis limit. Used for offboard position-only jumps.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from ruckig import InputParameter, Result, Ruckig, RuckigError, Synchronization, Trajectory

from mavctl.core.state import Vec3

__all__ = ["JerkLimits", "NoProfile", "PathProfile", "PointProfile", "Sample"]

_ZERO3: Vec3 = (0.0, 0.0, 0.0)
_OK = (Result.Working, Result.Finished)

Sample = tuple[Vec3, Vec3, Vec3]
"""(r_G [m], v_G [m/s], a_G [m/s^2]) of a reference at one instant."""


@dataclass(frozen=True)
class JerkLimits:
    """Limits of a move (PX4 parameter in brackets); all finite and > 0."""

    speed_m_s: float  # along the path / per horizontal axis [MPC_XY_CRUISE or requested]
    acc_hor_m_s2: float = 3.0  # horizontal acceleration [MPC_ACC_HOR]
    acc_up_m_s2: float = 4.0  # upward acceleration [MPC_ACC_UP_MAX]
    acc_down_m_s2: float = 3.0  # downward acceleration [MPC_ACC_DOWN_MAX]
    jerk_m_s3: float = 4.0  # jerk [MPC_JERK_AUTO]
    climb_m_s: float = math.inf  # vertical speeds of a PointProfile [MPC_Z_V_AUTO_UP]
    descent_m_s: float = math.inf  # [MPC_Z_V_AUTO_DN]

    def __post_init__(self) -> None:
        for name in ("speed_m_s", "acc_hor_m_s2", "acc_up_m_s2", "acc_down_m_s2", "jerk_m_s3"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"JerkLimits.{name} must be finite and > 0, got {value}")
        if not (self.climb_m_s > 0.0 and self.descent_m_s > 0.0):
            raise ValueError("JerkLimits climb_m_s and descent_m_s must be > 0")


class NoProfile(ValueError):
    """ruckig found no profile: a move beyond its range (about 1e11 m at 1 m/s: the
    duration's precision runs out); the caller flies it otherwise (and says so)."""


def _plan(inp: InputParameter, dofs: int) -> Trajectory:
    traj = Trajectory(dofs)
    try:
        result = Ruckig(dofs).calculate(inp, traj)
    except RuckigError as exc:
        raise NoProfile(str(exc).splitlines()[0]) from None
    if result not in _OK:
        raise NoProfile(f"ruckig: {result}")
    return traj


def _dot(a: Vec3, b: Vec3) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


class PathProfile:
    """A move along the line start -> end from t0_s, arriving at end at rest (module doc).
    NoProfile if ruckig finds none (a move of ~1e11 m or more)."""

    __slots__ = ("t0_s", "start", "end", "_u", "_traj", "duration_s")

    def __init__(
        self,
        t0_s: float,
        start: Vec3,
        end: Vec3,
        limits: JerkLimits,
        v0_G: Vec3 = _ZERO3,
        a0_G: Vec3 = _ZERO3,
    ) -> None:
        self.t0_s, self.start, self.end = t0_s, start, end
        length = math.dist(start, end)
        self._traj: Trajectory | None = None
        self.duration_s = 0.0
        if length == 0.0:
            self._u = _ZERO3
            return
        u = tuple((e - s) / length for s, e in zip(start, end, strict=True))
        self._u: Vec3 = u  # type: ignore[assignment]
        h, z = math.hypot(u[0], u[1]), u[2]
        L = limits
        # the acceleration along +u (speeding up) and -u (braking), projected limits
        up, down = (L.acc_up_m_s2, L.acc_down_m_s2) if z >= 0 else (L.acc_down_m_s2, L.acc_up_m_s2)
        a_plus = min(L.acc_hor_m_s2 / h if h > 0 else math.inf, up / abs(z) if z else math.inf)
        a_minus = min(L.acc_hor_m_s2 / h if h > 0 else math.inf, down / abs(z) if z else math.inf)
        inp = InputParameter(1)
        inp.current_position = [0.0]
        inp.current_velocity = [_dot(v0_G, u)]
        inp.current_acceleration = [_dot(a0_G, u)]
        inp.target_position = [length]
        inp.target_velocity = [0.0]
        inp.target_acceleration = [0.0]
        inp.max_velocity = [L.speed_m_s]
        inp.max_acceleration = [a_plus]
        inp.min_acceleration = [-a_minus]
        inp.max_jerk = [L.jerk_m_s3]
        self._traj = _plan(inp, 1)
        self.duration_s = self._traj.duration

    def sample(self, t_s: float) -> Sample:
        """(r, v, a) at vehicle time t_s: the start before t0_s, the end (at rest) after."""
        tau = t_s - self.t0_s
        if self._traj is None or tau >= self.duration_s:
            return self.end, _ZERO3, _ZERO3
        (s,), (sd,), (sdd,) = self._traj.at_time(tau if tau > 0.0 else 0.0)
        u, r0 = self._u, self.start
        return (
            (r0[0] + u[0] * s, r0[1] + u[1] * s, r0[2] + u[2] * s),
            (u[0] * sd, u[1] * sd, u[2] * sd),
            (u[0] * sdd, u[1] * sdd, u[2] * sdd),
        )


class PointProfile:
    """From the state (r0, v0, a0) at t0_s to `end` at rest, per axis (module doc)."""

    __slots__ = ("t0_s", "end", "_traj", "duration_s")

    def __init__(
        self, t0_s: float, r0_G: Vec3, v0_G: Vec3, a0_G: Vec3, end: Vec3, limits: JerkLimits
    ) -> None:
        L = limits
        self.t0_s, self.end = t0_s, end
        inp = InputParameter(3)
        inp.current_position = list(r0_G)
        inp.current_velocity = list(v0_G)
        inp.current_acceleration = list(a0_G)
        inp.target_position = list(end)
        inp.target_velocity = [0.0, 0.0, 0.0]
        inp.target_acceleration = [0.0, 0.0, 0.0]
        inp.max_velocity = [L.speed_m_s, L.speed_m_s, min(L.climb_m_s, 1e9)]
        inp.min_velocity = [-L.speed_m_s, -L.speed_m_s, -min(L.descent_m_s, 1e9)]
        inp.max_acceleration = [L.acc_hor_m_s2, L.acc_hor_m_s2, L.acc_up_m_s2]
        inp.min_acceleration = [-L.acc_hor_m_s2, -L.acc_hor_m_s2, -L.acc_down_m_s2]
        inp.max_jerk = [L.jerk_m_s3] * 3
        inp.synchronization = Synchronization.Phase  # straight when possible, else Time
        self._traj = _plan(inp, 3)
        self.duration_s = self._traj.duration

    def sample(self, t_s: float) -> Sample:
        """(r, v, a) at vehicle time t_s (at rest at the end after the profile)."""
        tau = t_s - self.t0_s
        if tau >= self.duration_s:
            return self.end, _ZERO3, _ZERO3
        r, v, a = self._traj.at_time(tau if tau > 0.0 else 0.0)
        return tuple(r), tuple(v), tuple(a)  # type: ignore[return-value]
