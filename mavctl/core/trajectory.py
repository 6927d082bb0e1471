"""Position commands rbar_G(t) with their velocity vbar_G(t): holds and line segments.

The paper's HIL command (Sec. IV-B) is "the sequence of line segments connecting" waypoints
"with a constant speed reference": each segment is flown at constant speed, so vbar_G is
the segment direction times the speed and jumps at the corners (abar = 0 on segments).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from mavctl.core.state import Setpoint, Vec3


@dataclass(frozen=True)
class Leg:
    """From t0_s, go from start to end (G, z up) [m] at speed_m_s; speed 0 = hold at start."""

    t0_s: float
    start: Vec3
    end: Vec3
    speed_m_s: float

    @property
    def duration_s(self) -> float:
        d = math.dist(self.start, self.end)
        return d / self.speed_m_s if self.speed_m_s > 0 and d > 0 else 0.0


class Trajectory:
    """A piecewise-linear position command built from holds, steps and constant-speed legs."""

    def __init__(self, start: Vec3, psi_rad: float = 0.0) -> None:
        self.legs: list[Leg] = []
        self._end = tuple(map(float, start))
        self._t = 0.0
        self.psi_rad = psi_rad

    @property
    def end_time_s(self) -> float:
        return self._t

    def hold(self, duration_s: float) -> Trajectory:
        """Stay at the current end point for duration_s [s]."""
        self.legs.append(Leg(self._t, self._end, self._end, 0.0))
        self._t += duration_s
        return self

    def step_to(self, point: Vec3, hold_s: float) -> Trajectory:
        """Jump the command to point (a step, vbar = 0), then hold it for hold_s [s]."""
        self._end = tuple(map(float, point))
        return self.hold(hold_s)

    def line_to(self, point: Vec3, speed_m_s: float) -> Trajectory:
        """Fly a straight segment to point at constant speed_m_s [m/s]."""
        if not speed_m_s > 0:
            raise ValueError(f"segment speed must be > 0 m/s, got {speed_m_s}")
        leg = Leg(self._t, self._end, tuple(map(float, point)), speed_m_s)
        self.legs.append(leg)
        self._t += leg.duration_s
        self._end = leg.end
        return self

    def through(self, points: Sequence[Vec3], speed_m_s: float) -> Trajectory:
        for p in points:
            self.line_to(p, speed_m_s)
        return self

    def setpoint(self, t_s: float) -> Setpoint:
        """rbar_G, vbar_G at time t_s; after the last leg, hold its end point."""
        leg = None
        for candidate in self.legs:
            if candidate.t0_s <= t_s:
                leg = candidate
            else:
                break
        if leg is None:
            return Setpoint(
                r_G=self.legs[0].start if self.legs else self._end, psi_rad=self.psi_rad
            )
        T = leg.duration_s
        tau = t_s - leg.t0_s
        if T == 0.0 or tau >= T:
            return Setpoint(r_G=leg.end if T > 0 else leg.start, psi_rad=self.psi_rad)
        u = [(e - s) / T for s, e in zip(leg.start, leg.end, strict=True)]  # vbar [m/s]
        r = tuple(s + ui * tau for s, ui in zip(leg.start, u, strict=True))
        return Setpoint(r_G=r, v_G=tuple(u), psi_rad=self.psi_rad)
