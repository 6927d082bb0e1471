"""The controllers' design models, for evaluating each law on its own (paper Figs. 3-4).

These are the models the laws were designed on (Assumptions 1.2-1.3: no rotor dynamics,
no rotor inertia, the commanded torque / force is applied exactly):

    AttitudeDesignModel  (25), (27):  Omegadot = J^-1 ((J Omega) x Omega + T_B + Td_B)
                         (1):         qdot_GB = 1/2 q_GB (x) (0, Omega_B)
    PositionDesignModel  (51)-(52):   rdot = v,  vdot = F_G/m - g e3 + Fd_G/m

Frames and conventions as in :mod:`sim.plant.multirotor`: G ground z up, B body FLU, q_GB scalar
first, rotating B vectors into G. Both models use classic RK4 with the inputs held over
the step (every stage sees the same T_B, Td_B or F_G, Fd_G), like the full simulator.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

__all__ = ["AttitudeDesignModel", "PositionDesignModel"]


def _vec(x: Sequence[float], name: str) -> Vec3:
    values = tuple(float(c) for c in x)
    if len(values) != 3:
        raise ValueError(f"{name} must have 3 components (got {len(values)})")
    return values  # type: ignore[return-value]


class AttitudeDesignModel:
    """Rigid-body attitude (25)/(27) with quaternion kinematics; state q_GB, Omega_B [rad/s]."""

    def __init__(
        self,
        J_diag: Sequence[float],
        q_GB: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
        Omega_B: Sequence[float] = (0.0, 0.0, 0.0),
        t_s: float = 0.0,
    ) -> None:
        """J_diag: principal inertias (Jx, Jy, Jz) [kg m^2], each > 0."""
        self.J: Vec3 = _vec(J_diag, "J_diag")
        if min(self.J) <= 0.0:
            raise ValueError("inertias must be > 0")
        self.reset(q_GB, Omega_B, t_s)

    def reset(
        self,
        q_GB: Sequence[float] = (1.0, 0.0, 0.0, 0.0),
        Omega_B: Sequence[float] = (0.0, 0.0, 0.0),
        t_s: float = 0.0,
    ) -> None:
        q = tuple(float(c) for c in q_GB)
        n = math.sqrt(sum(c * c for c in q))
        self.q_GB: Quat = tuple(c / n for c in q)  # type: ignore[assignment]
        self.Omega_B: Vec3 = _vec(Omega_B, "Omega_B")
        self.t_s = float(t_s)

    def _rates(self, q: Sequence[float], w: Sequence[float], T: Vec3) -> tuple[float, ...]:
        q0, q1, q2, q3 = q
        wx, wy, wz = w
        Jx, Jy, Jz = self.J
        Lx, Ly, Lz = Jx * wx, Jy * wy, Jz * wz
        return (
            # (1): qdot = 1/2 q (x) (0, Omega)
            -0.5 * (q1 * wx + q2 * wy + q3 * wz),
            0.5 * (q0 * wx + q2 * wz - q3 * wy),
            0.5 * (q0 * wy + q3 * wx - q1 * wz),
            0.5 * (q0 * wz + q1 * wy - q2 * wx),
            # (25), (27): Omegadot = J^-1 ((J Omega) x Omega + T + Td)
            (Ly * wz - Lz * wy + T[0]) / Jx,
            (Lz * wx - Lx * wz + T[1]) / Jy,
            (Lx * wy - Ly * wx + T[2]) / Jz,
        )

    def step(
        self, T_B: Sequence[float], Td_B: Sequence[float] = (0.0, 0.0, 0.0), dt: float = 0.001
    ) -> None:
        """Advance dt [s] holding the control torque T_B and disturbance Td_B [N m] (B)."""
        T = (
            float(T_B[0]) + float(Td_B[0]),
            float(T_B[1]) + float(Td_B[1]),
            float(T_B[2]) + float(Td_B[2]),
        )
        x = (*self.q_GB, *self.Omega_B)

        def f(s: Sequence[float]) -> tuple[float, ...]:
            return self._rates(s[0:4], s[4:7], T)

        k1 = f(x)
        k2 = f([a + 0.5 * dt * b for a, b in zip(x, k1, strict=True)])
        k3 = f([a + 0.5 * dt * b for a, b in zip(x, k2, strict=True)])
        k4 = f([a + dt * b for a, b in zip(x, k3, strict=True)])
        xn = [
            a + dt / 6.0 * (b1 + 2.0 * (b2 + b3) + b4)
            for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)
        ]
        n = math.sqrt(xn[0] ** 2 + xn[1] ** 2 + xn[2] ** 2 + xn[3] ** 2)
        self.q_GB = (xn[0] / n, xn[1] / n, xn[2] / n, xn[3] / n)
        self.Omega_B = (xn[4], xn[5], xn[6])
        self.t_s += dt


class PositionDesignModel:
    """Translational model (51)-(52); state r_G [m], v_G [m/s] in G (z up)."""

    def __init__(
        self,
        m: float,
        g: float,
        r_G: Sequence[float] = (0.0, 0.0, 0.0),
        v_G: Sequence[float] = (0.0, 0.0, 0.0),
        t_s: float = 0.0,
    ) -> None:
        """m: mass [kg] > 0; g: gravity [m/s^2]."""
        if not m > 0.0:
            raise ValueError(f"mass must be > 0 (got {m})")
        self.m = float(m)
        self.g = float(g)
        self.reset(r_G, v_G, t_s)

    def reset(
        self,
        r_G: Sequence[float] = (0.0, 0.0, 0.0),
        v_G: Sequence[float] = (0.0, 0.0, 0.0),
        t_s: float = 0.0,
    ) -> None:
        self.r_G: Vec3 = _vec(r_G, "r_G")
        self.v_G: Vec3 = _vec(v_G, "v_G")
        self.t_s = float(t_s)

    def step(
        self, F_G: Sequence[float], Fd_G: Sequence[float] = (0.0, 0.0, 0.0), dt: float = 0.001
    ) -> None:
        """Advance dt [s] holding the control force F_G and disturbance Fd_G [N] (G)."""
        # (52): vdot = F_G/m - g e3 + Fd_G/m, constant over the step
        a = (
            (float(F_G[0]) + float(Fd_G[0])) / self.m,
            (float(F_G[1]) + float(Fd_G[1])) / self.m,
            (float(F_G[2]) + float(Fd_G[2])) / self.m - self.g,
        )
        # (51)-(52) with RK4; for a held acceleration RK4 is exact:
        # r += v dt + a dt^2/2, v += a dt.
        r, v = self.r_G, self.v_G
        self.r_G = tuple(r[i] + v[i] * dt + 0.5 * a[i] * dt * dt for i in range(3))  # type: ignore[assignment]
        self.v_G = tuple(v[i] + a[i] * dt for i in range(3))  # type: ignore[assignment]
        self.t_s += dt
