"""The rigid body both plants share: the state vector, its RK4 step and the quaternion helpers.

x = (r_G, v_G, q_GB, Omega_B) in 13 floats (frames and symbols as in
:mod:`sim.plant.multirotor`: G ground, z up; B body FLU; q_GB scalar first, a_G = R(q_GB) a_B).
:class:`RigidBodyState` holds x, the time and the resting flag and reads them out as a
:class:`mavctl.core.state.VehicleState`; the subclasses (:class:`sim.plant.multirotor.Multirotor`,
:class:`sim.plant.quanser_rig.QuanserRig`) integrate them with :func:`rk4_combine` in whole
numbers of fixed steps (:func:`substeps`). :func:`levelled` is the attitude of a vehicle
resting on the ground (ground contact of the multirotor).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from mavctl.core.state import VehicleState

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

__all__ = [
    "Quat",
    "RigidBodyState",
    "Vec3",
    "cross",
    "levelled",
    "normalised_quat",
    "rk4_combine",
    "substeps",
    "vec3",
]


def substeps(duration_s: float, dt_s: float) -> int:
    """The whole number of fixed steps dt_s [s] in duration_s [s]; ValueError if not whole."""
    n = round(duration_s / dt_s)
    if n < 0 or abs(n * dt_s - duration_s) > 1e-9 * max(1.0, abs(duration_s)):
        raise ValueError(f"duration_s = {duration_s} is not a whole multiple of dt_s = {dt_s}")
    return n


def rk4_combine(
    x: Sequence[float],
    k1: Sequence[float],
    k2: Sequence[float],
    k3: Sequence[float],
    k4: Sequence[float],
    dt: float,
) -> list[float]:
    """Classic RK4 update x + dt/6 (k1 + 2 k2 + 2 k3 + k4) of the state (r, v, q, Omega),
    with the quaternion x[6:10] renormalised."""
    c = dt / 6.0
    xn = [
        a + c * (b1 + 2.0 * (b2 + b3) + b4)
        for a, b1, b2, b3, b4 in zip(x, k1, k2, k3, k4, strict=True)
    ]
    q0, q1, q2, q3 = xn[6:10]
    inv_n = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    xn[6:10] = q0 * inv_n, q1 * inv_n, q2 * inv_n, q3 * inv_n
    return xn


class RigidBodyState:
    """The state vector both plants share: x = (r_G, v_G, q_GB, Omega_B) in 13 floats, the
    time t0 + n dt_s, and the resting flag (the subclass integrates them)."""

    _x: Sequence[float]
    _t0: float
    _n: int
    dt_s: float
    _landed: bool

    @property
    def t_s(self) -> float:
        """Simulation time [s] (initial time + number of sub-steps * dt_s, no drift)."""
        return self._t0 + self._n * self.dt_s

    @property
    def landed(self) -> bool:
        """True while the vehicle (for the rig: its simulated translation) rests on z = 0."""
        return self._landed

    def state(self) -> VehicleState:
        """The true state as a :class:`mavctl.core.state.VehicleState` (tuples of floats)."""
        x = self._x
        return VehicleState(
            t_s=self.t_s,
            r_G=(x[0], x[1], x[2]),
            v_G=(x[3], x[4], x[5]),
            q_GB=(x[6], x[7], x[8], x[9]),
            Omega_B=(x[10], x[11], x[12]),
        )


def cross(a: Sequence[float], b: Sequence[float]) -> Vec3:
    return (
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    )


def normalised_quat(q: Sequence[float]) -> Quat:
    q0, q1, q2, q3 = (float(c) for c in q)
    n = math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
    if not n > 0.0:
        raise ValueError("attitude quaternion must be non-zero")
    return (q0 / n, q1 / n, q2 / n, q3 / n)


def levelled(q: Sequence[float]) -> Quat:
    """Roll and pitch zeroed, heading kept: q = (cos psi/2, 0, 0, sin psi/2).

    psi is the azimuth of the body x axis projected on the ground plane, atan2(R10, R00)
    (the yaw of the z-y-x sequence); if x_B is vertical, that of -y_B rotated by 90 deg.
    For a level attitude this is the heading psi of (58).
    """
    q0, q1, q2, q3 = q
    r00 = 1.0 - 2.0 * (q2 * q2 + q3 * q3)
    r10 = 2.0 * (q1 * q2 + q0 * q3)
    if r00 * r00 + r10 * r10 > 1e-12:
        psi = math.atan2(r10, r00)
    else:  # x_B vertical: y_B is horizontal, y_B = (-sin psi, cos psi, 0)
        r01 = 2.0 * (q1 * q2 - q0 * q3)
        r11 = 1.0 - 2.0 * (q1 * q1 + q3 * q3)
        psi = math.atan2(-r01, r11)
    return (math.cos(0.5 * psi), 0.0, 0.0, math.sin(0.5 * psi))


def vec3(x: Sequence[float], name: str) -> Vec3:
    values = tuple(float(c) for c in x)
    if len(values) != 3:
        raise ValueError(f"{name} must have 3 components (got {len(values)})")
    return values  # type: ignore[return-value]
