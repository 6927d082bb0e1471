"""External disturbances for the simulated vehicle: Fd_G (7) and Td_B (5).

A disturbance is any object with two methods of the simulation time t [s]:

    force_G(t)  -> (Fx, Fy, Fz)  force on the centre of mass, in G (z up) [N]     Fd in (7)
    torque_B(t) -> (Tx, Ty, Tz)  torque about the centre of mass, in B (FLU) [N m] Td in (5)

The simulator evaluates both at the start of every integration sub-step and holds the
values over it (every RK4 stage sees the same disturbance), so a disturbance is a
piecewise-constant signal at the sub-step rate at the finest.

The paper bounds both by their infinity norms, |Fd|_inf <= rho_F (8), |Td|_inf <= rho_T (3),
and its numerical scenarios (Figs. 3-4) draw them uniformly inside those bounds
(UniformDisturbance); the HIL scenario (Figs. 6-8) uses sine waves (SinusoidalDisturbance).

All methods return tuples of Python floats (no numpy) because they sit in the simulator's
inner loop.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Protocol, runtime_checkable

import numpy as np

Vec3 = tuple[float, float, float]

ZERO3: Vec3 = (0.0, 0.0, 0.0)

__all__ = [
    "Disturbance",
    "NoDisturbance",
    "SinusoidalDisturbance",
    "Sum",
    "UniformDisturbance",
]


@runtime_checkable
class Disturbance(Protocol):
    """Force Fd_G [N] (ground frame) and torque Td_B [N m] (body frame) at time t [s]."""

    def force_G(self, t: float) -> Vec3: ...

    def torque_B(self, t: float) -> Vec3: ...


def _vec3(x: float | Sequence[float], name: str) -> Vec3:
    """A scalar broadcast to three axes, or a 3-sequence, as a tuple of floats."""
    if isinstance(x, (int, float)):
        v = float(x)
        return (v, v, v)
    values = tuple(float(c) for c in x)
    if len(values) != 3:
        raise ValueError(f"{name} must be a scalar or 3 values (got {len(values)})")
    return values  # type: ignore[return-value]


class NoDisturbance:
    """Fd = 0, Td = 0."""

    def force_G(self, t: float) -> Vec3:
        return ZERO3

    def torque_B(self, t: float) -> Vec3:
        return ZERO3


class UniformDisturbance:
    """Piecewise-constant random disturbance, uniform inside the paper's bounds (3), (8).

    Every component of Fd_G is drawn uniformly in [-rho_F, rho_F] [N] and every component
    of Td_B in [-rho_T, rho_T] [N m], i.e. uniformly over the infinity-norm balls of (3)
    and (8). A new draw is made every ``hold_s`` seconds of simulation time: the value at
    time t is draw number k = floor(t / hold_s). With ``hold_s`` equal to one control period
    (e.g. 0.001 s at 1 kHz) this reproduces the paper's numerical scenarios.

    Deterministic: the sequence of draws depends only on ``rng`` (its state when this object
    is built), not on the times at which it is queried, and any time (also an earlier one,
    e.g. after a simulator reset) can be queried. One integer is taken from ``rng`` at
    construction; draws are then made in blocks from generators seeded with
    (that integer, block index).
    """

    _BLOCK = 4096  # draws per block
    _EPS = 1e-9  # tolerance on t / hold_s so that t = k * hold_s maps to draw k

    def __init__(
        self,
        rho_F_N: float | Sequence[float],
        rho_T_Nm: float | Sequence[float],
        rng: np.random.Generator,
        hold_s: float,
    ) -> None:
        """rho_F_N, rho_T_Nm: bounds per axis (scalar or 3 values, >= 0); hold_s > 0 [s]."""
        if not hold_s > 0.0:
            raise ValueError(f"hold_s must be > 0 (got {hold_s})")
        self.rho_F_N: Vec3 = _vec3(rho_F_N, "rho_F_N")
        self.rho_T_Nm: Vec3 = _vec3(rho_T_Nm, "rho_T_Nm")
        if min(self.rho_F_N + self.rho_T_Nm) < 0.0:
            raise ValueError("disturbance bounds must be >= 0")
        self.hold_s = float(hold_s)
        self._seed = int(rng.integers(0, 2**63 - 1))
        self._block_index = -1
        self._block: list[list[float]] = []
        self._k = -1
        self._force: Vec3 = ZERO3
        self._torque: Vec3 = ZERO3

    def _draw_block(self, b: int) -> None:
        gen = np.random.default_rng([self._seed, b])
        lo = np.array([-r for r in self.rho_F_N + self.rho_T_Nm])
        u = gen.uniform(0.0, 1.0, size=(self._BLOCK, 6))
        # lo + 2 rho u, written so that rho = 0 gives exactly 0
        self._block = (lo + (-2.0 * lo) * u).tolist()
        self._block_index = b

    def _select(self, t: float) -> None:
        k = math.floor(t / self.hold_s + self._EPS)
        if k == self._k:
            return
        if k < 0:
            raise ValueError(f"disturbance queried at negative time {t}")
        b, j = divmod(k, self._BLOCK)
        if b != self._block_index:
            self._draw_block(b)
        row = self._block[j]
        self._force = (row[0], row[1], row[2])
        self._torque = (row[3], row[4], row[5])
        self._k = k

    def force_G(self, t: float) -> Vec3:
        self._select(t)
        return self._force

    def torque_B(self, t: float) -> Vec3:
        self._select(t)
        return self._torque


class SinusoidalDisturbance:
    """Sine waves per axis: Fd_G,j = A_F,j sin(w_j t + phi_F,j), same for Td_B,j with phi_T,j.

    amplitude_F_N [N], amplitude_T_Nm [N m], omega_rad_s [rad/s] and the phases [rad] are
    each a scalar (same for the three axes) or three values. The paper's HIL scenario uses
    A_F = 0.01 N at omega = pi rad/s (period 2 s) on the force only.
    """

    def __init__(
        self,
        amplitude_F_N: float | Sequence[float] = 0.0,
        amplitude_T_Nm: float | Sequence[float] = 0.0,
        omega_rad_s: float | Sequence[float] = math.pi,
        phase_F_rad: float | Sequence[float] = 0.0,
        phase_T_rad: float | Sequence[float] = 0.0,
    ) -> None:
        self.amplitude_F_N: Vec3 = _vec3(amplitude_F_N, "amplitude_F_N")
        self.amplitude_T_Nm: Vec3 = _vec3(amplitude_T_Nm, "amplitude_T_Nm")
        self.omega_rad_s: Vec3 = _vec3(omega_rad_s, "omega_rad_s")
        self.phase_F_rad: Vec3 = _vec3(phase_F_rad, "phase_F_rad")
        self.phase_T_rad: Vec3 = _vec3(phase_T_rad, "phase_T_rad")

    @staticmethod
    def _wave(a: Vec3, w: Vec3, phi: Vec3, t: float) -> Vec3:
        return (
            a[0] * math.sin(w[0] * t + phi[0]),
            a[1] * math.sin(w[1] * t + phi[1]),
            a[2] * math.sin(w[2] * t + phi[2]),
        )

    def force_G(self, t: float) -> Vec3:
        return self._wave(self.amplitude_F_N, self.omega_rad_s, self.phase_F_rad, t)

    def torque_B(self, t: float) -> Vec3:
        return self._wave(self.amplitude_T_Nm, self.omega_rad_s, self.phase_T_rad, t)


class Sum:
    """The sum of several disturbances (force and torque added component-wise)."""

    def __init__(self, *parts: Disturbance) -> None:
        self.parts: tuple[Disturbance, ...] = parts

    def force_G(self, t: float) -> Vec3:
        x = y = z = 0.0
        for p in self.parts:
            a, b, c = p.force_G(t)
            x += a
            y += b
            z += c
        return (x, y, z)

    def torque_B(self, t: float) -> Vec3:
        x = y = z = 0.0
        for p in self.parts:
            a, b, c = p.torque_B(t)
            x += a
            y += b
            z += c
        return (x, y, z)
