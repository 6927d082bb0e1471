"""The simulated vehicle: a 6-DOF rigid multirotor with rotor dynamics and ground contact.

This is the *plant* of the closed loop, the paper's full vehicle model of Section II
(the controller's design models drop the rotor dynamics and rotor inertia, Assumptions
1.2-1.3; this model keeps them). Forces and torques are derived here from the physics of
each rotor, never from the controller's effectiveness matrix Gamma (18).

Frames: G ground, z up; B body at the centre of mass, FLU (x forward, y left, z up).
Quaternions are scalar first and q_GB rotates B vectors into G, a_G = R(q_GB) a_B; the
paper's attitude matrix is D = R(q_GB)^T.

Symbols (paper, Section II)                                   code
    r_G, v_G     position [m], velocity [m/s] in G              r_G, v_G
    q_GB         attitude quaternion (D = R(q_GB)^T)            q_GB
    Omega_B      body angular rate in B [rad/s]                 Omega_B
    u_i          rotor state: speed w_i [rad/s] (SPEED)         rotor_states
                 or effective motor voltage [V] (VOLTAGE)
    ubar_i       rotor command, held over a step (13)           commands
    spin_i       +1 ccw / -1 cw seen from above; = (-1)^i       Rotor.spin
    a_i          rotor i hub position in B [m]                  Rotor.position_B_m
    f_i, tau_i   rotor thrust [N], reaction torque [N m] (9)-(10)
    F            collective thrust sum f_i [N] (14)
    n_G          body z axis in G, R(q_GB) e3 (15)
    Tc_B         control torque of the rotors [N m] (16)
    Td_B, Fd_G   disturbance torque (B) [N m], force (G) [N] (3), (8)
    J            diag inertia J = Ja + nr Jr [kg m^2] (4)
    Jr           one rotor's inertia about its axis [kg m^2] (4)
    h_r          rotor angular momentum along e3, Jr sum spin_i u_i [N m s] (4)
    kf, ktau     thrust, reaction-torque coefficients (9)-(10)
    kw, Tw       motor DC gain [-], time constant [s] (13)
    m, g         mass [kg], gravity [m/s^2]

Equations
    (13)    du_i/dt = -u_i/Tw + (kw/Tw) ubar_i,          ubar_i clipped to [0, u_max]
    (9)     f_i = kf u_i^2,  (10) tau_i = ktau u_i^2        SPEED
            f_i = kf u_i,         tau_i = ktau u_i          VOLTAGE (Quanser rig, Table II)
    (16)    Tc_B = sum_i a_i x (f_i e3) - sum_i spin_i tau_i e3
            (a rotor turning ccw, angular velocity +e3, is dragged cw by the air and the
            motor's reaction pushes the airframe cw: -spin_i tau_i e3)
    (5)     Omegadot = J^-1 [ (J Omega + h_r e3) x Omega - Jr sum_i spin_i du_i/dt e3
                              + Tc_B + Td_B ]                 (Jr = 0 for VOLTAGE)
    (1)     qdot = 1/2 q_GB (x) (0, Omega_B)              (equivalent to Ddot = -[Omega x] D)
    (6)-(7) rdot = v,  vdot = F n_G / m - g e3 + Fd_G / m,   n_G = R(q_GB) e3 (15)

Integration
    Fixed step dt_s (default 0.5 ms, two sub-steps per 1 kHz control period). The
    commands ubar are held over a call of step/advance; the disturbances are evaluated at
    the start of every sub-step and held over it. The motor lag (13) is linear with a held
    input, so it is solved exactly, u_i(t) = kw ubar_i + (u_i(t_c) - kw ubar_i) e with
    e = exp(-(t - t_c)/Tw) (t_c: when the command was applied); every rotor sum entering
    (5), (14), (16) is then a polynomial in the scalar e whose coefficients are computed
    once per command (so the cost per sub-step does not grow with nr). The rigid body
    (1), (5)-(7) is integrated with classic RK4 whose stages see the exact rotor thrusts,
    torques, momentum and accelerations at their stage times (t0, t0 + dt/2, t0 + dt).
    The quaternion is renormalised after every sub-step.

Ground contact (flat ground z_G = 0, the vehicle is a point at its centre of mass)
    * The vehicle never goes below z = 0: after every sub-step z is clipped to 0.
    * Touch-down: if after a sub-step z <= 0 and v_z <= 0 (moving down or at rest) and the
      net vertical force F n_G.e3 + Fd_G.e3 - m g <= 0, the vehicle *rests*: z = 0, v = 0,
      Omega = 0 and the attitude is levelled to its current heading (roll and pitch zeroed,
      the azimuth of the body x axis projected on the ground kept). If the net vertical force is
      positive at that moment the impact is inelastic (v_z = 0, z = 0) and it keeps flying.
    * While resting (``landed``) the ground holds the vehicle: no sliding, no tipping, the
      body torques are taken by the ground; only the rotors evolve. At the start of each
      sub-step the net vertical force F + Fd_G.e3 - m g (level attitude) is checked; when
      it is positive the vehicle lifts off and that sub-step is integrated in free flight.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from mavctl.core.config import ActuatorModel, Airframe
from sim.plant.disturbances import Disturbance, NoDisturbance
from sim.plant.rigid_body import (
    Quat,
    RigidBodyState,
    Vec3,
    cross,
    levelled,
    normalised_quat,
    rk4_combine,
    substeps,
    vec3,
)

__all__ = ["Multirotor"]

_ZERO3: Vec3 = (0.0, 0.0, 0.0)
_IDENTITY_Q: Quat = (1.0, 0.0, 0.0, 0.0)


class Multirotor(RigidBodyState):
    """Simulated multirotor for any :class:`~mavctl.core.config.Airframe` (model: module docstring).

    Usage::

        sim = Multirotor(airframe, r_G=(0, 0, 1), at_hover=True)
        sim.advance(sim.hover_commands(), 0.001)   # hold the commands for 1 ms
        x = sim.state()                            # mavctl.core.state.VehicleState

    Commands ``ubar`` are rotor speeds [rad/s] (ActuatorModel.SPEED) or motor voltages [V]
    (VOLTAGE), one per rotor in the airframe's rotor order, clipped to [0, u_max].
    """

    def __init__(
        self,
        airframe: Airframe,
        *,
        dt_s: float = 0.0005,
        r_G: Sequence[float] = _ZERO3,
        v_G: Sequence[float] = _ZERO3,
        q_GB: Sequence[float] = _IDENTITY_Q,
        Omega_B: Sequence[float] = _ZERO3,
        rotor_states: Sequence[float] | None = None,
        at_hover: bool = False,
        disturbance: Disturbance | None = None,
        t_s: float = 0.0,
    ) -> None:
        """Build the simulator and set the initial state (see :meth:`reset`).

        dt_s: fixed integration step [s]. disturbance: Fd_G/Td_B source (default none).
        """
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be > 0 (got {dt_s})")
        self.airframe = airframe
        self.dt_s = float(dt_s)
        self.disturbance: Disturbance = disturbance if disturbance is not None else NoDisturbance()

        act = airframe.actuator
        self._speed = act.model is ActuatorModel.SPEED
        self._nr = airframe.nr
        self._kf = act.kf
        self._ktau = act.ktau
        self._kw = act.kw
        self._Tw = act.Tw_s
        self._u_max = act.u_max
        self._Jr = act.Jr_kg_m2 if self._speed else 0.0  # (4): rotor inertia only for SPEED
        self._m = airframe.mass_kg
        self._g = airframe.gravity_m_s2
        self._inv_m = 1.0 / self._m
        self._J: Vec3 = tuple(float(j) for j in airframe.inertia_kg_m2)  # type: ignore[assignment]
        self._inv_J: Vec3 = tuple(1.0 / j for j in self._J)  # type: ignore[assignment]

        # Per-rotor constants: with w = u^2 (SPEED) or u (VOLTAGE),
        #   f_i = kf w,  a_i x (f_i e3) = (y_i f_i, -x_i f_i, 0),  -spin_i tau_i = -spin_i ktau w.
        # (9), (10), (16)
        self._rotor_consts: tuple[tuple[float, float, float, float], ...] = tuple(
            (
                self._kf * r.position_B_m[1],  # roll torque per w:   e1 . (a_i x kf e3)
                -self._kf * r.position_B_m[0],  # pitch torque per w: e2 . (a_i x kf e3)
                -r.spin * self._ktau,  # yaw reaction torque per w (16)
                float(r.spin),
            )
            for r in airframe.rotors
        )
        # Exact discretisation of the motor lag (13) at the RK4 stage times.
        self._e_half = math.exp(-0.5 * self.dt_s / self._Tw)
        self._e_full = math.exp(-self.dt_s / self._Tw)
        self._acc_d: Vec3 = (0.0, 0.0, -self._g)

        # Hover thrusts: least-norm f with physical wrench [F; T] = [m g; 0] (computed once).
        W = np.empty((4, self._nr))
        for i, unit in enumerate(np.eye(self._nr)):
            F_i, T_i = self.wrench_from_thrusts(unit)
            W[:, i] = (F_i, *T_i)
        target = np.array([self._m * self._g, 0.0, 0.0, 0.0])
        f_hover = np.linalg.lstsq(W, target, rcond=None)[0]
        f_equal = np.full(self._nr, target[0] / self._nr)
        if np.max(np.abs(W @ f_equal - target)) <= 1e-12 * target[0]:
            f_hover = f_equal  # symmetric layouts: exactly equal thrusts
        self._f_hover: tuple[float, ...] = tuple(float(f) for f in f_hover)
        # failed rotor -> its stuck command (fail_rotor); kept by reset (a hardware fault)
        self._stuck: dict[int, float] = {}

        self.reset(
            r_G=r_G,
            v_G=v_G,
            q_GB=q_GB,
            Omega_B=Omega_B,
            rotor_states=rotor_states,
            at_hover=at_hover,
            t_s=t_s,
        )

    # ------------------------------------------------------------------ state handling

    def reset(
        self,
        *,
        r_G: Sequence[float] = _ZERO3,
        v_G: Sequence[float] = _ZERO3,
        q_GB: Sequence[float] = _IDENTITY_Q,
        Omega_B: Sequence[float] = _ZERO3,
        rotor_states: Sequence[float] | None = None,
        at_hover: bool = False,
        t_s: float = 0.0,
    ) -> None:
        """Set the state: r_G [m], v_G [m/s] (G), q_GB (normalised), Omega_B [rad/s] (B).

        rotor_states: initial u_i (rad/s or V); default 0, or the hover steady state if
        ``at_hover`` (then the held command is the hover command too; otherwise it is the
        steady-state command of the given rotor states, u_i / kw). t_s: initial time [s].
        A vehicle placed at z <= 0 starts resting on the ground (levelled, at rest).
        """
        r = vec3(r_G, "r_G")
        v = vec3(v_G, "v_G")
        q = normalised_quat(q_GB)
        w = vec3(Omega_B, "Omega_B")
        if at_hover and rotor_states is not None:
            raise ValueError("give either rotor_states or at_hover, not both")
        if at_hover:
            u = [self._kw * c for c in self.hover_commands()]
        elif rotor_states is not None:
            u = [float(c) for c in rotor_states]
            if len(u) != self._nr:
                raise ValueError(f"rotor_states must have {self._nr} values (got {len(u)})")
        else:
            u = [0.0] * self._nr
        # Rigid-body state vector x = (r_G, v_G, q_GB, Omega_B), 13 floats.
        self._x: tuple[float, ...] = (*r, *v, *q, *w)
        self._u: list[float] = u
        self._ubar: list[float] = [min(max(c / self._kw, 0.0), self._u_max) for c in u]
        self._t0 = float(t_s)
        self._n = 0
        self._Fd: Vec3 = _ZERO3
        self._Td: Vec3 = _ZERO3
        self._landed = False
        if r[2] <= 0.0:
            self._rest()

    def _rest(self) -> None:
        """Put the vehicle at rest on the ground: z = 0, v = 0, Omega = 0, levelled."""
        x = self._x
        self._x = (x[0], x[1], 0.0, 0.0, 0.0, 0.0, *levelled(x[6:10]), 0.0, 0.0, 0.0)
        self._landed = True

    @property
    def rotor_states(self) -> tuple[float, ...]:
        """u_i: rotor speeds [rad/s] (SPEED) or effective motor voltages [V] (VOLTAGE)."""
        return tuple(self._u)

    @property
    def commands(self) -> tuple[float, ...]:
        """The last held commands ubar_i after clipping to [0, u_max] (rad/s or V)."""
        return tuple(self._ubar)

    @property
    def thrusts_N(self) -> tuple[float, ...]:
        """Rotor thrusts f_i [N] of the current rotor states (9)."""
        return tuple(self._thrust(u) for u in self._u)

    @property
    def Fd_G(self) -> Vec3:
        """Disturbance force [N] in G applied over the last sub-step."""
        return self._Fd

    @property
    def Td_B(self) -> Vec3:
        """Disturbance torque [N m] in B applied over the last sub-step."""
        return self._Td

    # ------------------------------------------------------------------ actuator helpers

    def _thrust(self, u: float) -> float:
        return self._kf * u * u if self._speed else self._kf * u  # (9)

    def thrust_commands_to_u(self, f: Sequence[float]) -> list[float]:
        """Commands ubar_i (rad/s or V) whose steady state gives thrusts f_i [N]."""
        cmd = self.airframe.actuator.command_for_thrust
        return [cmd(float(fi)) for fi in f]

    def hover_thrusts(self) -> tuple[float, ...]:
        """Least-norm thrusts f_i [N] with F = m g and zero torque (physical wrench)."""
        return self._f_hover

    def hover_commands(self) -> list[float]:
        """Commands ubar_i holding :meth:`hover_thrusts` in steady state."""
        return self.thrust_commands_to_u(self._f_hover)

    def wrench_from_thrusts(self, f: Sequence[float]) -> tuple[float, Vec3]:
        """Collective thrust F [N] (14) and rotor torque Tc_B [N m] in B (16) from thrusts f_i.

        Physics per rotor: the thrust f_i e3 acting at a_i gives a_i x (f_i e3); the reaction
        torque of a rotor is -spin_i tau_i e3 with tau_i = (ktau/kf) f_i (9)-(10).
        """
        k = self._ktau / self._kf
        F = 0.0
        T = [0.0, 0.0, 0.0]
        for rotor, fi in zip(self.airframe.rotors, f, strict=True):
            fi = float(fi)
            F += fi  # (14)
            moment = cross(rotor.position_B_m, (0.0, 0.0, fi))  # a_i x (f_i e3) (16)
            T[0] += moment[0]
            T[1] += moment[1]
            T[2] += moment[2] - rotor.spin * k * fi  # reaction torque (16)
        return F, (T[0], T[1], T[2])

    # ------------------------------------------------------------------ dynamics

    def _rotor_polynomials(self, ubar: Sequence[float]) -> tuple[float, ...]:
        """Coefficients of every rotor sum of (4), (5), (14), (16) as polynomials in e.

        With the commands held from time t_c, (13) gives u_i(t) = uss_i + d_i e with
        uss_i = kw ubar_i, d_i = u_i(t_c) - uss_i, e = exp(-(t - t_c)/Tw), and
        du_i/dt = -d_i e / Tw. With w_i = u_i^2 (SPEED) or u_i (VOLTAGE) each sum is then
        c0 + c1 e + c2 e^2. Returned, in this order, the coefficients (c0, c1, c2) of
            F   = sum_i kf w_i                                        (9), (14)
            Tx  = sum_i e1.(a_i x kf w_i e3) = sum_i y_i kf w_i         (16)
            Ty  = sum_i e2.(a_i x kf w_i e3) = -sum_i x_i kf w_i        (16)
            Tz  = -sum_i spin_i ktau w_i - Jr sum_i spin_i du_i/dt     (16), (5)
        and (c0, c1) of h_r = Jr sum_i spin_i u_i                      (4)
        """
        kw = self._kw
        speed = self._speed
        F0 = F1 = F2 = X0 = X1 = X2 = Y0 = Y1 = Y2 = Z0 = Z1 = Z2 = h0 = h1 = 0.0
        for (cx, cy, cz, spin), ui, ci in zip(self._rotor_consts, self._u, ubar, strict=True):
            uss = kw * ci
            d = ui - uss
            # w_i = w0 + w1 e + w2 e^2
            if speed:
                w0, w1, w2 = uss * uss, 2.0 * uss * d, d * d
            else:
                w0, w1, w2 = uss, d, 0.0
            F0 += w0
            F1 += w1
            F2 += w2
            X0 += cx * w0
            X1 += cx * w1
            X2 += cx * w2
            Y0 += cy * w0
            Y1 += cy * w1
            Y2 += cy * w2
            Z0 += cz * w0
            Z1 += cz * w1
            Z2 += cz * w2
            h0 += spin * uss
            h1 += spin * d
        kf, Jr = self._kf, self._Jr
        # -Jr sum spin_i du_i/dt = -Jr sum spin_i (-d_i e / Tw) = (Jr / Tw) h1 e      (5)
        Z1 += Jr / self._Tw * h1
        return (
            kf * F0, kf * F1, kf * F2,
            X0, X1, X2,
            Y0, Y1, Y2,
            Z0, Z1, Z2,
            Jr * h0, Jr * h1,
        )  # fmt: skip

    @staticmethod
    def _rotor_terms(c: Sequence[float], e: float) -> tuple[float, float, float, float, float]:
        """(F [N], Tx, Ty, Tz [N m], h_r [N m s]) at e from :meth:`_rotor_polynomials`."""
        return (
            c[0] + e * (c[1] + e * c[2]),
            c[3] + e * (c[4] + e * c[5]),
            c[6] + e * (c[7] + e * c[8]),
            c[9] + e * (c[10] + e * c[11]),
            c[12] + e * c[13],
        )

    def _rates(
        self,
        x: Sequence[float],
        k: Sequence[float],
        c: float,
        F: float,
        Tx: float,
        Ty: float,
        Tz: float,
        h: float,
    ) -> tuple[float, ...]:
        """Derivative of x = (r_G, v_G, q_GB, Omega_B) at the RK4 stage state x + c k.

        F: collective thrust [N]; T = Tc + Td - Jr sum spin_i du_i/dt e3: body torque [N m];
        h: rotor momentum h_r [N m s]; the held Fd_G/m - g e3 is self._acc_d [m/s^2].
        (r_G does not enter the derivative, so only v, q, Omega of the stage are formed.)
        """
        vx = x[3] + c * k[3]
        vy = x[4] + c * k[4]
        vz = x[5] + c * k[5]
        q0 = x[6] + c * k[6]
        q1 = x[7] + c * k[7]
        q2 = x[8] + c * k[8]
        q3 = x[9] + c * k[9]
        wx = x[10] + c * k[10]
        wy = x[11] + c * k[11]
        wz = x[12] + c * k[12]
        Jx, Jy, Jz = self._J
        iJx, iJy, iJz = self._inv_J
        adx, ady, adz = self._acc_d
        a = F * self._inv_m
        # (5): Omegadot = J^-1 [(J Omega + h_r e3) x Omega + T]
        Lx = Jx * wx
        Ly = Jy * wy
        Lz = Jz * wz + h
        return (
            vx,  # (6) rdot = v
            vy,
            vz,
            a * 2.0 * (q1 * q3 + q0 * q2) + adx,  # (7), (15): F n_G/m + Fd/m - g e3,
            a * 2.0 * (q2 * q3 - q0 * q1) + ady,  # n_G = R(q_GB) e3
            a * (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) + adz,
            -0.5 * (q1 * wx + q2 * wy + q3 * wz),  # (1): qdot = 1/2 q (x) (0, Omega)
            0.5 * (q0 * wx + q2 * wz - q3 * wy),
            0.5 * (q0 * wy + q3 * wx - q1 * wz),
            0.5 * (q0 * wz + q1 * wy - q2 * wx),
            (Ly * wz - Lz * wy + Tx) * iJx,  # (5)
            (Lz * wx - Lx * wz + Ty) * iJy,
            (Lx * wy - Ly * wx + Tz) * iJz,
        )

    def accelerations(self, ubar: Sequence[float] | None = None) -> tuple[Vec3, Vec3]:
        """(vdot_G [m/s^2], Omegadot_B [rad/s^2]) of the free-flight model (5)-(7) now.

        ubar: held commands, which set du_i/dt (13) (default: the last ones). The
        disturbance is evaluated at t_s. The ground reaction is not included.
        """
        ub = self._clip(ubar) if ubar is not None else self._ubar
        held = self._Fd, self._Td, self._acc_d
        self._hold_disturbance()
        Td = self._Td
        F, Tx, Ty, Tz, h = self._rotor_terms(self._rotor_polynomials(ub), 1.0)
        d = self._rates(self._x, self._x, 0.0, F, Tx + Td[0], Ty + Td[1], Tz + Td[2], h)
        self._Fd, self._Td, self._acc_d = held
        return (d[3], d[4], d[5]), (d[10], d[11], d[12])

    def _clip(self, ubar: Sequence[float]) -> list[float]:
        u_max = self._u_max
        out = [0.0 if c < 0.0 else (u_max if c > u_max else c) for c in map(float, ubar)]
        if len(out) != self._nr:
            raise ValueError(f"ubar must have {self._nr} commands (got {len(out)})")
        if self._stuck:  # failed rotors ignore their command (fail_rotor)
            for i, u in self._stuck.items():
                out[i] = u
        return out

    # ------------------------------------------------------------------ rotor failures

    def fail_rotor(self, i: int, mode: str = "stuck", thrust_N: float = 0.0) -> None:
        """Fail rotor i (0-based): from now on it ignores its command (mode "stuck").

        The rotor's command ubar_i is replaced by the one whose steady state gives thrust_N
        [N] (0 = motor off / propeller stopped), clipped to [0, u_max]. The rotor state
        u_i then follows the motor lag (13) from its current value towards it (a rotor
        that stops spins down with Tw, it does not vanish instantly), and every term of
        the model keeps using u_i: thrust f_i = kf u_i^2 (9), reaction torque
        -spin_i ktau u_i^2 (10), (16), rotor momentum Jr spin_i u_i (4) and the
        spin-down reaction -Jr spin_i du_i/dt (5). It takes effect at the next call of
        step/advance; `thrusts_N` reports the actual thrusts.
        """
        if mode != "stuck":
            raise ValueError(f"unknown rotor failure mode {mode!r} (only 'stuck')")
        if not 0 <= i < self._nr:
            raise ValueError(f"rotor index {i} out of range 0..{self._nr - 1}")
        if not thrust_N >= 0.0:
            raise ValueError(f"stuck thrust must be >= 0 N (got {thrust_N})")
        u = self.airframe.actuator.command_for_thrust(float(thrust_N))
        self._stuck[i] = min(u, self._u_max)

    def restore_rotor(self, i: int) -> None:
        """Rotor i follows its command again (from its current state, with the lag (13))."""
        self._stuck.pop(i, None)

    @property
    def failed_rotors(self) -> dict[int, float]:
        """{rotor index: stuck steady-state thrust [N]} of the failed rotors."""
        return {i: self._thrust(self._kw * u) for i, u in self._stuck.items()}

    @property
    def rotor_outputs(self) -> tuple[float, ...]:
        """Actual normalised rotor outputs u_i / (kw u_max) in [0, 1] (what an ESC reports,
        e.g. in ACTUATOR_OUTPUT_STATUS); the thrust is actuator.thrust_from_command(c u_max)."""
        s = 1.0 / (self._kw * self._u_max)
        return tuple(min(max(u * s, 0.0), 1.0) for u in self._u)

    def _hold_disturbance(self) -> None:
        """Evaluate Fd_G, Td_B at t_s; they are held over the coming sub-step."""
        t = self.t_s
        fx, fy, fz = self.disturbance.force_G(t)
        tx, ty, tz = self.disturbance.torque_B(t)
        self._Fd = (float(fx), float(fy), float(fz))
        self._Td = (float(tx), float(ty), float(tz))
        inv_m = self._inv_m
        self._acc_d = (self._Fd[0] * inv_m, self._Fd[1] * inv_m, self._Fd[2] * inv_m - self._g)

    # ------------------------------------------------------------------ stepping

    def step(self, ubar: Sequence[float]) -> None:
        """Advance one fixed sub-step dt_s [s] with the commands ubar held."""
        self._integrate(ubar, 1)

    def advance(self, ubar: Sequence[float], duration_s: float) -> None:
        """Hold the commands ubar for duration_s [s], an integer number of sub-steps dt_s."""
        self._integrate(ubar, substeps(duration_s, self.dt_s))

    def _integrate(self, ubar: Sequence[float], n: int) -> None:
        """n sub-steps with ubar held; rotor states from the exact solution of (13)."""
        ub = self._clip(ubar)
        self._ubar = ub
        coeffs = self._rotor_polynomials(ub)
        ef = self._e_full
        e = 1.0  # exp(-(t - t_c)/Tw) at the start of the sub-step
        for _ in range(n):
            self._substep(coeffs, e)
            e *= ef
        kw = self._kw
        self._u = [kw * c + (ui - kw * c) * e for ui, c in zip(self._u, ub, strict=True)]  # (13)

    def _substep(self, coeffs: Sequence[float], e: float) -> None:
        """One RK4 sub-step of the rigid body; e = exp(-(t - t_c)/Tw) at its start."""
        self._hold_disturbance()
        dt = self.dt_s
        terms = self._rotor_terms
        r0 = terms(coeffs, e)

        if self._landed:
            # level attitude: vertical thrust = F; lift off when the net force is upward
            if r0[0] + self._Fd[2] - self._m * self._g <= 0.0:
                self._n += 1  # resting: only the rotors evolve
                return
            self._landed = False

        rh = terms(coeffs, e * self._e_half)
        rf = terms(coeffs, e * self._e_full)
        tdx, tdy, tdz = self._Td

        # Classic RK4 on the rigid body (1), (5)-(7); rotor terms at the stage times.
        x = self._x
        rates = self._rates
        hdt = 0.5 * dt
        k1 = rates(x, x, 0.0, r0[0], r0[1] + tdx, r0[2] + tdy, r0[3] + tdz, r0[4])
        Fh, Txh, Tyh, Tzh, hh = rh[0], rh[1] + tdx, rh[2] + tdy, rh[3] + tdz, rh[4]
        k2 = rates(x, k1, hdt, Fh, Txh, Tyh, Tzh, hh)
        k3 = rates(x, k2, hdt, Fh, Txh, Tyh, Tzh, hh)
        k4 = rates(x, k3, dt, rf[0], rf[1] + tdx, rf[2] + tdy, rf[3] + tdz, rf[4])
        xn = rk4_combine(x, k1, k2, k3, k4, dt)
        q0, q1, q2, q3 = xn[6:10]
        self._n += 1

        # Ground contact at z = 0.
        if xn[2] <= 0.0:
            n_z = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3  # e3 . n_G
            xn[2] = 0.0
            if xn[5] <= 0.0 and rf[0] * n_z + self._Fd[2] - self._m * self._g <= 0.0:
                self._x = tuple(xn)
                self._rest()  # touch-down
                return
            if xn[5] < 0.0:
                xn[5] = 0.0  # inelastic impact; the net force lifts it, keeps flying
        self._x = tuple(xn)
