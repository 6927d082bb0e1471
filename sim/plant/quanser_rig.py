"""Emulation of the Quanser 3-DOF Hover HIL rig of the paper's Sec. IV-B.

The real rig is a "+" quadrotor frame on a 3-DOF pivot at its centre: it can only rotate.
In the paper's hardware-in-the-loop experiment the attitude motion is the rig's own, and
the translation is *simulated* (in Simulink) with (6)-(7) from the rig's attitude and its
total thrust, with m = 0.7 kg. This module emulates both halves:

* the pivot: rigid-body attitude (1), (5) with the rotors' voltage-linear thrust and
  reaction torque (Table II), a first-order motor lag, a spring-damper pulling roll and
  pitch towards level (the paper's "unmodeled spring-damping behavior", Sec. IV-B),
  viscous pivot friction and hard mechanical stops on roll and pitch;
* the simulated translation (6)-(7) with F = sum f_i along n_G, the force disturbance
  (default: the paper's sine waves, 0.01 N per axis at pi rad/s) and the ground z = 0;
* the measurement: encoder-quantised ZYX Euler angles with occasional contact-bounce
  glitches at 500 Hz, no angular rate, plus the exact simulated position and velocity.

Frames (the paper's): G = North-West-Up (z up), B = FLU (x to the front rotor, y to the
left rotor, z up). Quaternions are scalar first; q_GB rotates B vectors into G.

Euler angles: ZYX (yaw-pitch-roll) about the rig's axes, q_GB = Rz(psi) Ry(theta) Rx(phi):
    phi   (roll)  about x_B (front):  positive = left side UP, right side down
    theta (pitch) about y_B (left):   positive = nose (front rotor) DOWN  (FLU, z up)
    psi   (yaw)   about z_G (up):     positive = nose turning from North towards West
This is the sequence of the pivot's gimbal (yaw outermost, roll innermost). Note the
pitch sign is opposite to the NED/FRD habit (nose up positive): in FLU/NWU a positive
rotation about +y_B (left) pitches the nose down.

Symbols                                                                 code
    q_GB, Omega_B  attitude (unit quaternion), body rate [rad/s]        q_GB, Omega_B
    r_G, v_G       simulated position [m], velocity [m/s] in G            r_G, v_G
    Vbar_i         commanded voltage, clipped to [V_min, V_max] [V]       commands
    V_i            effective motor voltage (lagged) [V]                   voltages
    Tw             motor time constant [s]                                RigParams
    kf, ktau       Table II: f_i = kf V_i [N], tau_i = ktau V_i [N m]
    spin_i         +1 ccw / -1 cw seen from above (front/back ccw, left/right cw)
    a_i            rotor position in B [m] (l = 0.1969 m)
    J              diag(Jx, Jy, Jz) [kg m^2] (Table II)
    k_s, c_s       restoring spring [N m/rad], its damping [N m s/rad] (roll, pitch)
    b              viscous pivot friction [N m s/rad] (x, y, z)
    Fd_G, Td_B     disturbance force [N] (G), torque [N m] (B)
    m, g           simulated mass (airframe.mass_kg = 0.7 kg), gravity [m/s^2]

Equations
    dV_i/dt = (Vbar_i - V_i) / Tw                            (13) with kw = 1, exact solution
    Tc_B    = sum_i a_i x (kf V_i e3) - sum_i spin_i ktau V_i e3              (16)
    T_s     = (-k_s,x phi - c_s,x wx,  -k_s,y theta - c_s,y wy,  0)   spring-damper
    T_f     = -b . Omega_B                                                friction
    J Omegadot = (J Omega) x Omega + Tc_B + T_s + T_f + Td_B              (5), Jr = 0
    qdot    = 1/2 q_GB (x) (0, Omega_B)                                   (1)
    rdot = v,   vdot = F n_G / m - g e3 + Fd_G / m,   F = sum kf V_i,  n_G = R(q_GB) e3  (6)-(7)
The spring acts about the body x/y axes on the ZYX roll/pitch angles (exact for small
angles, where the rig operates: the paper reports < 5 deg).

Small-angle sensitivities (rotor order front, left, back, right; l = 0.1969 m):
    roll  acc = l kf (V_left - V_right) / Jx
    pitch acc = l kf (V_back - V_front) / Jy        (front > back: nose UP, theta < 0)
    yaw   acc = ktau (V_left + V_right - V_front - V_back) / Jz

Hard stops: after each sub-step, if |phi| > phi_max (|theta| > theta_max) the angle is
clipped to the stop, the quaternion rebuilt, and the Euler-angle rate pointing into the
stop set to zero (inelastic stop; the other Euler rates are kept). Yaw is unlimited.

Ground (the simulated translation only; the rig itself never touches anything): z never
goes below 0. Resting (``landed``): r, v frozen while the net vertical force
F n_G.e3 + Fd_G.e3 - m g <= 0; touch-down when z <= 0 with v_z <= 0 and a non-positive net
force (then v = 0); otherwise an inelastic impact (v_z = 0). A rig reset at z <= 0 rests.
The attitude keeps moving while landed (it is the real rig on its pivot).

Integration: fixed step dt_s (default 1 ms), classic RK4 on (r, v, q, Omega) with the
exact lagged voltages at each stage time; the disturbances are held over a sub-step;
the quaternion is renormalised after each sub-step.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mavctl.core.config import ActuatorModel, Airframe, RigParams
from mavctl.core.so3 import euler_zyx_from_quat, quat_from_euler_zyx
from mavctl.core.state import VehicleState
from sim.plant.disturbances import Disturbance, SinusoidalDisturbance
from sim.plant.rigid_body import RigidBodyState, rk4_combine, substeps

Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

__all__ = [
    "QuanserRig",
    "RigMeasurement",
    "RigParams",
    "euler_zyx_from_quat",
    "quat_from_euler_zyx",
]

_ZERO3: Vec3 = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class RigMeasurement:
    """What the HIL gives the controller at one encoder sample.

    t_s: sample time [s] (a multiple of 1 / measurement_rate_hz).
    counts: encoder counts (roll, pitch, yaw), glitches included.
    euler_rad: counts * 2 pi / counts_per_rev, (phi, theta, psi) ZYX [rad].
    q_GB: the unit quaternion built from euler_rad (ZYX).
    Omega_B: None: the rig measures no angular rate (it must be estimated).
    r_G [m], v_G [m/s]: the simulated translation, exact (the Simulink side).
    glitched: per channel, whether this sample carries a contact-bounce glitch.
    """

    t_s: float
    counts: tuple[int, int, int]
    euler_rad: Vec3
    q_GB: Quat
    r_G: Vec3
    v_G: Vec3
    glitched: tuple[bool, bool, bool]
    Omega_B: None = None

    def as_vehicle_state(self) -> VehicleState:
        """A VehicleState with Omega_B = (nan, nan, nan) (no rate measured)."""
        nan = math.nan
        return VehicleState(self.t_s, self.r_G, self.v_G, self.q_GB, (nan, nan, nan))


class QuanserRig(RigidBodyState):
    """The Quanser 3-DOF Hover rig plus the HIL's simulated translation (module docstring).

    Usage::

        rig = QuanserRig(airframe)                 # quanser_hover.toml, rests at r = 0
        rig.reset(r_G=(0, 0, 1), voltages=rig.hover_voltages())
        rig.advance(rig.hover_voltages(), 0.002)   # hold the voltages for 2 ms
        y = rig.measurement()                      # RigMeasurement (no rate)
        x = rig.state()                            # the true VehicleState

    params: the rig's properties (default: the airframe file's ``[rig]`` table, else the
    RigParams defaults). rng: numpy Generator for the encoder glitches (default
    np.random.default_rng(0), so runs are reproducible). disturbance: Fd_G / Td_B source
    (default: the paper's HIL force, SinusoidalDisturbance(0.01 N, pi rad/s); pass
    NoDisturbance() to switch off).
    """

    def __init__(
        self,
        airframe: Airframe,
        *,
        dt_s: float = 0.001,
        params: RigParams | None = None,
        rng: np.random.Generator | None = None,
        disturbance: Disturbance | None = None,
    ) -> None:
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be > 0 (got {dt_s})")
        act = airframe.actuator
        if act.model is not ActuatorModel.VOLTAGE:
            raise ValueError("the Quanser rig needs a voltage-model airframe (Table II)")
        self.airframe = airframe
        self.params = params or airframe.rig or RigParams()
        self.dt_s = float(dt_s)
        self.rng = rng if rng is not None else np.random.default_rng(0)
        self.disturbance: Disturbance = (
            disturbance
            if disturbance is not None
            else SinusoidalDisturbance(amplitude_F_N=0.01, omega_rad_s=math.pi)
        )
        p = self.params
        self._nr = airframe.nr
        self._kf = act.kf
        self._Tw = p.motor_time_constant_s if p.motor_time_constant_s is not None else act.Tw_s
        self._v_min = p.voltage_min_V
        self._v_max = p.voltage_max_V if p.voltage_max_V is not None else act.u_max
        # the bench supply: the amplifier's rail, constant (no battery on the rig)
        self.supply_V = float(self._v_max)
        self._m = airframe.mass_kg
        self._g = airframe.gravity_m_s2
        self._J: Vec3 = tuple(float(j) for j in airframe.inertia_kg_m2)  # type: ignore[assignment]
        # per rotor: roll, pitch, yaw torque per volt (16)
        self._rotor_consts = tuple(
            (
                act.kf * r.position_B_m[1],
                -act.kf * r.position_B_m[0],
                -r.spin * act.ktau,
            )
            for r in airframe.rotors
        )
        self._e_half = math.exp(-0.5 * self.dt_s / self._Tw)
        self._e_full = math.exp(-self.dt_s / self._Tw)
        self._quantum = 2.0 * math.pi / p.encoder_counts_per_rev
        self._p_glitch = p.glitch_rate_per_s / p.measurement_rate_hz
        self.reset()

    # ------------------------------------------------------------------ state handling

    def reset(
        self,
        *,
        r_G: Sequence[float] = _ZERO3,
        v_G: Sequence[float] = _ZERO3,
        euler_rad: Sequence[float] = _ZERO3,
        Omega_B: Sequence[float] = _ZERO3,
        voltages: Sequence[float] | None = None,
        t_s: float = 0.0,
    ) -> None:
        """Set the state: r_G [m], v_G [m/s], ZYX (phi, theta, psi) [rad], Omega_B [rad/s].

        voltages: initial effective motor voltages V_i (default 0), also taken as the
        held commands. A reset at z <= 0 rests on the (simulated) ground.
        """
        r = tuple(float(c) for c in r_G)
        v = tuple(float(c) for c in v_G)
        w = tuple(float(c) for c in Omega_B)
        if len(r) != 3 or len(v) != 3 or len(w) != 3 or len(euler_rad) != 3:
            raise ValueError("r_G, v_G, euler_rad and Omega_B need 3 values")
        q = quat_from_euler_zyx(*(float(a) for a in euler_rad))
        self._x: list[float] = [*r, *v, *q, *w]
        u = [0.0] * self._nr if voltages is None else self._clip(voltages)
        self._u = list(u)
        self._ubar = list(u)
        self._t0 = float(t_s)
        self._n = 0
        self._Fd: Vec3 = _ZERO3
        self._Td: Vec3 = _ZERO3
        self._landed = False
        if r[2] <= 0.0:
            self._x[2] = 0.0
            self._x[3:6] = [0.0, 0.0, 0.0]
            self._landed = True
        self._apply_stops()
        self._sample_k: int | None = None
        self._sample: RigMeasurement | None = None

    @property
    def voltages(self) -> tuple[float, ...]:
        """Effective (lagged) motor voltages V_i [V]."""
        return tuple(self._u)

    @property
    def commands(self) -> tuple[float, ...]:
        """The last held voltage commands after saturation [V]."""
        return tuple(self._ubar)

    @property
    def thrusts_N(self) -> tuple[float, ...]:
        """Rotor thrusts f_i = kf V_i [N]."""
        return tuple(self._kf * u for u in self._u)

    @property
    def euler_rad(self) -> Vec3:
        """True ZYX angles (phi, theta, psi) [rad]."""
        return euler_zyx_from_quat(self._x[6:10])

    @property
    def Fd_G(self) -> Vec3:
        """Disturbance force [N] (G) held over the last sub-step."""
        return self._Fd

    def hover_voltages(self) -> list[float]:
        """Equal voltages with F = m g (the + layout gives zero torque): m g / (nr kf) [V]."""
        return [self._m * self._g / (self._nr * self._kf)] * self._nr

    def accelerations(self) -> tuple[Vec3, Vec3]:
        """(vdot_G [m/s^2], Omegadot_B [rad/s^2]) now, as Multirotor.accelerations: the
        free-flight translation (6)-(7) and the pivot dynamics with the effective voltages,
        the disturbance of the last sub-step; the ground reaction is not included."""
        c = self._coeffs(self._u)  # V_i = Vbar_i: the current voltages, e factor 0
        landed, self._landed = self._landed, False
        try:
            d = self._rates(
                self._x, c[0], (c[2] + self._Td[0], c[4] + self._Td[1], c[6] + self._Td[2])
            )
        finally:
            self._landed = landed
        return (d[3], d[4], d[5]), (d[10], d[11], d[12])

    # ------------------------------------------------------------------ measurement

    def measurement(self, t_s: float | None = None) -> RigMeasurement:
        """The encoder sample of period k = floor(t_s * rate) (default t_s: now).

        When t_s enters a new sample period, the *current* state is sampled (quantised
        angles, glitches drawn from rng, exact r_G and v_G); within the same period the
        same sample is returned (sample-and-hold at measurement_rate_hz).
        """
        t = self.t_s if t_s is None else float(t_s)
        rate = self.params.measurement_rate_hz
        k = math.floor(t * rate + 1e-9)
        if k == self._sample_k and self._sample is not None:
            return self._sample
        size = self.params.glitch_size_counts
        glitch_draw = self.rng.random(3)
        jumps = self.rng.integers(1, size + 1, size=3) * np.where(self.rng.random(3) < 0.5, -1, 1)
        counts = []
        flags = []
        for angle, g, j in zip(self.euler_rad, glitch_draw, jumps, strict=True):
            c = round(angle / self._quantum)
            hit = bool(g < self._p_glitch)
            counts.append(c + int(j) if hit else c)
            flags.append(hit)
        euler = tuple(c * self._quantum for c in counts)
        x = self._x
        self._sample = RigMeasurement(
            t_s=k / rate,
            counts=(counts[0], counts[1], counts[2]),
            euler_rad=euler,  # type: ignore[arg-type]
            q_GB=quat_from_euler_zyx(*euler),
            r_G=(x[0], x[1], x[2]),
            v_G=(x[3], x[4], x[5]),
            glitched=(flags[0], flags[1], flags[2]),
        )
        self._sample_k = k
        return self._sample

    # ------------------------------------------------------------------ dynamics

    def _clip(self, voltages: Sequence[float]) -> list[float]:
        lo, hi = self._v_min, self._v_max
        out = [lo if not c > lo else (hi if c > hi else c) for c in map(float, voltages)]
        if len(out) != self._nr:
            raise ValueError(f"need {self._nr} voltages (got {len(out)})")
        return out

    def _coeffs(self, ubar: Sequence[float]) -> tuple[float, ...]:
        """(F, Tx, Ty, Tz) as c0 + c1 e with V_i = Vbar_i + (V_i(t_c) - Vbar_i) e."""
        F0 = F1 = X0 = X1 = Y0 = Y1 = Z0 = Z1 = 0.0
        for (cx, cy, cz), ui, ci in zip(self._rotor_consts, self._u, ubar, strict=True):
            d = ui - ci
            F0 += ci
            F1 += d
            X0 += cx * ci
            X1 += cx * d
            Y0 += cy * ci
            Y1 += cy * d
            Z0 += cz * ci
            Z1 += cz * d
        return (self._kf * F0, self._kf * F1, X0, X1, Y0, Y1, Z0, Z1)

    def _rates(self, x: Sequence[float], F: float, T: Vec3) -> list[float]:
        """Derivative of (r, v, q, Omega) with thrust F [N] and rotor+disturbance torque T."""
        q0, q1, q2, q3 = x[6], x[7], x[8], x[9]
        wx, wy, wz = x[10], x[11], x[12]
        phi, theta, _ = euler_zyx_from_quat((q0, q1, q2, q3))
        p = self.params
        ks, cs, b = (
            p.spring_stiffness_Nm_per_rad,
            p.spring_damping_Nms_per_rad,
            p.friction_Nms_per_rad,
        )
        Jx, Jy, Jz = self._J
        Tx = T[0] - ks[0] * phi - cs[0] * wx - b[0] * wx
        Ty = T[1] - ks[1] * theta - cs[1] * wy - b[1] * wy
        Tz = T[2] - b[2] * wz
        if self._landed:
            acc = (0.0, 0.0, 0.0)
            vel = (0.0, 0.0, 0.0)
        else:
            a = F / self._m
            fd = self._Fd
            acc = (
                a * 2.0 * (q1 * q3 + q0 * q2) + fd[0] / self._m,  # (7), n_G = R(q) e3
                a * 2.0 * (q2 * q3 - q0 * q1) + fd[1] / self._m,
                a * (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) + fd[2] / self._m - self._g,
            )
            vel = (x[3], x[4], x[5])
        return [
            *vel,  # (6)
            *acc,
            -0.5 * (q1 * wx + q2 * wy + q3 * wz),  # (1)
            0.5 * (q0 * wx + q2 * wz - q3 * wy),
            0.5 * (q0 * wy + q3 * wx - q1 * wz),
            0.5 * (q0 * wz + q1 * wy - q2 * wx),
            ((Jy - Jz) * wy * wz + Tx) / Jx,  # (5): (J w) x w
            ((Jz - Jx) * wz * wx + Ty) / Jy,
            ((Jx - Jy) * wx * wy + Tz) / Jz,
        ]

    def _apply_stops(self) -> None:
        """Clip roll/pitch to the stops, zeroing the Euler rate into the stop."""
        x = self._x
        phi, theta, psi = euler_zyx_from_quat(x[6:10])
        lim_r, lim_p = self.params.roll_limit_rad, self.params.pitch_limit_rad
        if abs(phi) <= lim_r and abs(theta) <= lim_p:
            return
        wx, wy, wz = x[10], x[11], x[12]
        sp, cp = math.sin(phi), math.cos(phi)
        st, ct = math.sin(theta), math.cos(theta)
        # body rate -> ZYX Euler rates
        dpsi = (wy * sp + wz * cp) / ct
        dtheta = wy * cp - wz * sp
        dphi = wx + dpsi * st
        if abs(phi) > lim_r:
            phi = math.copysign(lim_r, phi)
            if dphi * phi > 0.0:
                dphi = 0.0
        if abs(theta) > lim_p:
            theta = math.copysign(lim_p, theta)
            if dtheta * theta > 0.0:
                dtheta = 0.0
        sp, cp = math.sin(phi), math.cos(phi)
        st, ct = math.sin(theta), math.cos(theta)
        x[6:10] = quat_from_euler_zyx(phi, theta, psi)
        x[10] = dphi - dpsi * st  # Euler rates -> body rate
        x[11] = dtheta * cp + dpsi * sp * ct
        x[12] = -dtheta * sp + dpsi * cp * ct

    def step(self, voltages: Sequence[float]) -> None:
        """Advance one sub-step dt_s with the voltage commands held (clipped to [0, 24] V)."""
        self._integrate(voltages, 1)

    def advance(self, voltages: Sequence[float], duration_s: float) -> None:
        """Hold the voltage commands for duration_s, a whole number of sub-steps dt_s."""
        self._integrate(voltages, substeps(duration_s, self.dt_s))

    def _integrate(self, voltages: Sequence[float], n: int) -> None:
        ub = self._clip(voltages)
        self._ubar = ub
        c = self._coeffs(ub)
        e = 1.0
        for _ in range(n):
            self._substep(c, e)
            e *= self._e_full
        self._u = [ci + (ui - ci) * e for ui, ci in zip(self._u, ub, strict=True)]

    def _substep(self, c: Sequence[float], e: float) -> None:
        t = self.t_s
        self._Fd = tuple(float(f) for f in self.disturbance.force_G(t))  # type: ignore[assignment]
        self._Td = tuple(float(f) for f in self.disturbance.torque_B(t))  # type: ignore[assignment]
        td = self._Td
        m, g = self._m, self._g

        def terms(ee: float) -> tuple[float, Vec3]:
            return c[0] + c[1] * ee, (
                c[2] + c[3] * ee + td[0],
                c[4] + c[5] * ee + td[1],
                c[6] + c[7] * ee + td[2],
            )

        F0, T0 = terms(e)
        x = self._x
        if self._landed:
            n_z = x[6] ** 2 - x[7] ** 2 - x[8] ** 2 + x[9] ** 2
            if F0 * n_z + self._Fd[2] - m * g > 0.0:
                self._landed = False  # lift-off
        Fh, Th = terms(e * self._e_half)
        Ff, Tf = terms(e * self._e_full)
        dt = self.dt_s
        k1 = self._rates(x, F0, T0)
        k2 = self._rates([a + 0.5 * dt * b for a, b in zip(x, k1, strict=True)], Fh, Th)
        k3 = self._rates([a + 0.5 * dt * b for a, b in zip(x, k2, strict=True)], Fh, Th)
        k4 = self._rates([a + dt * b for a, b in zip(x, k3, strict=True)], Ff, Tf)
        xn = rk4_combine(x, k1, k2, k3, k4, dt)
        self._n += 1
        self._x = xn
        self._apply_stops()
        if not self._landed and xn[2] <= 0.0:
            xn[2] = 0.0
            q0, q1, q2, q3 = xn[6:10]
            n_z = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3
            if xn[5] <= 0.0 and Ff * n_z + self._Fd[2] - m * g <= 0.0:
                xn[3:6] = [0.0, 0.0, 0.0]  # touch-down: rest
                self._landed = True
            elif xn[5] < 0.0:
                xn[5] = 0.0  # inelastic impact
