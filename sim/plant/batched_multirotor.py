"""N simulated multirotors stepped at once: sim.plant.multirotor's 6-DOF model as arrays.

The same model, integration and ground contact as Multirotor (see its module docstring for
the symbols and equations): the motor lag (13) solved exactly with the rotor sums of (4),
(5), (14), (16) as polynomials in e = exp(-(t - t_c)/Tw), the rotor gyro terms (h_r e3) x
Omega and -Jr sum spin_i du_i/dt e3 of (5), classic RK4 with the quaternion renormalised,
and flat ground at z = 0 (touch-down, inelastic impact, resting and lift-off). Every
vehicle has its own airframe (one geometry class: same nr, actuator model and spins) and
its own disturbance; the time, the step dt_s and the held-command period are the batch's.

Layout: the rigid-body state is x (13, N), rows (r_G, v_G, q_GB, Omega_B) as in
Multirotor (so each row is a contiguous (N,) array); rotor states u and commands ubar are
(nr, N). `state()` returns (N, 3) / (N, 4) views. The arithmetic follows Multirotor's
order term by term, so a batch of one airframe and seed reproduces the scalar plant.

BatchedUniformDisturbance draws, per vehicle, exactly what sim.plant.disturbances.
UniformDisturbance draws from the same generator: one integer seed from the run's rng,
then blocks of 4096 rows of 6 uniforms from default_rng([seed, block]) (read here in
chunks of 256 rows, which gives the same numbers: a Generator's uniforms do not depend on
how they are requested), so a vehicle sees the scalar run's disturbance sequence.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from mavctl.core.batched.stack import same_geometry_class
from mavctl.core.config import ActuatorModel, Airframe
from sim.plant.rigid_body import levelled, substeps

__all__ = ["BatchedMultirotor", "BatchedUniformDisturbance"]


class BatchedUniformDisturbance:
    """UniformDisturbance for N vehicles: Fd_G (N, 3) [N], Td_B (N, 3) [N m] at time t [s].

    rho_F_N, rho_T_Nm: per-vehicle bounds (N, 3) (or broadcastable); rngs: each vehicle's
    generator, in the state the scalar UniformDisturbance would receive it; hold_s [s].
    """

    _BLOCK = 4096  # the scalar's rows per block
    _CHUNK = 256  # rows drawn per vehicle at a time (divides _BLOCK)
    _EPS = 1e-9

    def __init__(
        self,
        rho_F_N: np.ndarray,
        rho_T_Nm: np.ndarray,
        rngs: Sequence[np.random.Generator],
        hold_s: float,
    ) -> None:
        if not hold_s > 0.0:
            raise ValueError(f"hold_s must be > 0 (got {hold_s})")
        N = len(rngs)
        rho = np.concatenate(
            [np.broadcast_to(rho_F_N, (N, 3)), np.broadcast_to(rho_T_Nm, (N, 3))], axis=1
        ).astype(float)
        if (rho < 0.0).any():
            raise ValueError("disturbance bounds must be >= 0")
        self.hold_s = float(hold_s)
        self._lo = -rho  # (N, 6)
        self._seeds = [int(rng.integers(0, 2**63 - 1)) for rng in rngs]
        self._gens: list[np.random.Generator] = []
        self._block = -1
        self._chunk = -1
        self._rows = np.zeros((self._CHUNK, N, 6))
        self._k = -1
        self.force_G = np.zeros((N, 3))
        self.torque_B = np.zeros((N, 3))

    def select(self, t: float) -> None:
        """Set force_G and torque_B to draw k = floor(t / hold_s) of every vehicle."""
        k = math.floor(t / self.hold_s + self._EPS)
        if k == self._k:
            return
        if k < 0:
            raise ValueError(f"disturbance queried at negative time {t}")
        b, j = divmod(k, self._BLOCK)
        c, jj = divmod(j, self._CHUNK)
        if b != self._block or c < self._chunk:  # new block (or back in time): reseed
            self._gens = [np.random.default_rng([s, b]) for s in self._seeds]
            self._block, self._chunk = b, -1
        while self._chunk < c:  # the next chunk (several only when queried out of order)
            u = np.stack([g.uniform(0.0, 1.0, size=(self._CHUNK, 6)) for g in self._gens], 1)
            self._chunk += 1
            # lo + 2 rho u, written so that rho = 0 gives exactly 0 (as the scalar)
            self._rows = self._lo + (-2.0 * self._lo) * u
        row = self._rows[jj]
        self.force_G = row[:, 0:3]
        self.torque_B = row[:, 3:6]
        self._k = k


class BatchedMultirotor:
    """N Multirotors (module docstring), starting at rest or in flight, rotors stopped.

    r_G (N, 3) [m] initial positions (default 0: resting on the ground); the other initial
    states are zero (level, at rest). disturbance: a BatchedUniformDisturbance, or None.
    """

    def __init__(
        self,
        airframes: Sequence[Airframe],
        *,
        dt_s: float = 0.0005,
        r_G: np.ndarray | None = None,
        disturbance: BatchedUniformDisturbance | None = None,
    ) -> None:
        if not dt_s > 0.0:
            raise ValueError(f"dt_s must be > 0 (got {dt_s})")
        self.nr = same_geometry_class(airframes)
        self.N = N = len(airframes)
        self.dt_s = float(dt_s)
        self.disturbance = disturbance
        acts = [a.actuator for a in airframes]
        self._speed = acts[0].model is ActuatorModel.SPEED
        col = lambda xs: np.array(xs, dtype=float)  # noqa: E731
        self._kf = col([a.kf for a in acts])
        self._kw = col([a.kw for a in acts])
        self._Tw = col([a.Tw_s for a in acts])
        self._u_max = col([a.u_max for a in acts])
        self._Jr = col([a.Jr_kg_m2 if self._speed else 0.0 for a in acts])
        self._m = col([a.mass_kg for a in airframes])
        self._g = col([a.gravity_m_s2 for a in airframes])
        self._mg = self._m * self._g
        self._inv_m = 1.0 / self._m
        self._J = col([[float(j) for j in a.inertia_kg_m2] for a in airframes]).T.copy()  # (3, N)
        self._inv_J = 1.0 / self._J
        # per rotor (nr, N): roll, pitch, yaw torque per w (9), (10), (16); spin
        per_rotor = lambda fn: col([[fn(a, r) for r in a.rotors] for a in airframes]).T.copy()  # noqa: E731
        self._cx = per_rotor(lambda a, r: a.actuator.kf * r.position_B_m[1])
        self._cy = per_rotor(lambda a, r: -a.actuator.kf * r.position_B_m[0])
        self._cz = per_rotor(lambda a, r: -r.spin * a.actuator.ktau)
        self._spin = per_rotor(lambda a, r: float(r.spin))
        self._e_half = col([math.exp(-0.5 * self.dt_s / a.Tw_s) for a in acts])
        self._e_full = col([math.exp(-self.dt_s / a.Tw_s) for a in acts])
        self._Fd = np.zeros((N, 3))
        self._Td = np.zeros((N, 3))
        self.reset(r_G)

    def reset(self, r_G: np.ndarray | None = None) -> None:
        """Level, at rest, rotors stopped, at r_G (N, 3) [m] (z <= 0: resting), t = 0."""
        N = self.N
        self._x = np.zeros((13, N))
        self._x[6] = 1.0
        if r_G is not None:
            self._x[0:3] = np.asarray(r_G, dtype=float).reshape(N, 3).T
        self._u = np.zeros((self.nr, N))
        self._ubar = np.zeros((self.nr, N))
        self._n = 0
        self.landed = np.zeros(N, dtype=bool)
        self._rest(self._x[2] <= 0.0)

    def _rest(self, mask: np.ndarray) -> None:
        """Put the vehicles of mask at rest on the ground: z = 0, v = 0, Omega = 0, levelled."""
        if not mask.any():
            return
        x = self._x
        for i in np.flatnonzero(mask):
            x[6:10, i] = levelled(x[6:10, i].tolist())
        x[2, mask] = 0.0
        x[3:6, mask] = 0.0
        x[10:13, mask] = 0.0
        self.landed |= mask

    @property
    def t_s(self) -> float:
        """Simulation time [s] (number of sub-steps * dt_s, as Multirotor's)."""
        return 0.0 + self._n * self.dt_s

    def state(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(r_G (N, 3) [m], v_G (N, 3) [m/s], q_GB (N, 4), Omega_B (N, 3) [rad/s]) views."""
        x = self._x.T
        return x[:, 0:3], x[:, 3:6], x[:, 6:10], x[:, 10:13]

    def state_T(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The same state component-major: (r_G (3, N), v_G (3, N), q_GB (4, N), Omega_B
        (3, N)), views of the state rows."""
        x = self._x
        return x[0:3], x[3:6], x[6:10], x[10:13]

    @property
    def rotor_states(self) -> np.ndarray:
        """u_i (N, nr): rotor speeds [rad/s] (SPEED) or motor voltages [V] (VOLTAGE)."""
        return self._u.T

    # ------------------------------------------------------------------ dynamics

    def _rotor_polynomials(self, ub: np.ndarray) -> np.ndarray:
        """Multirotor._rotor_polynomials for N vehicles: the 14 coefficient rows (14, N)."""
        uss = self._kw * ub  # (nr, N)
        d = self._u - uss
        if self._speed:
            w0, w1, w2 = uss * uss, 2.0 * uss * d, d * d
        else:
            w0, w1, w2 = uss, d, np.zeros_like(d)
        spin, kf, Jr = self._spin, self._kf, self._Jr
        # the rotor sums, accumulated rotor by rotor as the scalar's loop (numpy's sum along
        # the rotor axis may be pairwise, which differs in the last bit for nr = 8)
        terms = np.stack(
            [w0, w1, w2, self._cx * w0, self._cx * w1, self._cx * w2,
             self._cy * w0, self._cy * w1, self._cy * w2, self._cz * w0, self._cz * w1,
             self._cz * w2, spin * uss, spin * d]
        )  # fmt: skip
        S = terms[:, 0].copy()
        for i in range(1, self.nr):
            S += terms[:, i]
        Z1 = S[10] + Jr / self._Tw * S[13]  # -Jr sum spin_i du_i/dt (5)
        S[0:3] *= kf
        S[10] = Z1
        S[12:14] *= Jr
        return S

    @staticmethod
    def _rotor_terms(c: np.ndarray, e: np.ndarray) -> np.ndarray:
        """(F, Tx, Ty, Tz, h_r) rows (5, N) at e (N,) from the coefficient rows c (14, N)."""
        out = np.empty((5, c.shape[1]))
        out[0:4] = c[0:12:3] + e * (c[1:12:3] + e * c[2:12:3])  # c0 + e (c1 + e c2)
        out[4] = c[12] + e * c[13]
        return out

    def _rates(self, s: np.ndarray, r: np.ndarray) -> np.ndarray:
        """Derivative (13, N) at the RK4 stage state s (13, N) (Multirotor._rates term by
        term); r: rotor terms (5, N) with the held disturbance torque in rows 1-3;
        self._acc_d = Fd/m - g e3. Row by row: numpy copies gathered rows slower than it
        multiplies them."""
        q0, q1, q2, q3 = s[6], s[7], s[8], s[9]
        wx, wy, wz = s[10], s[11], s[12]
        Jx, Jy, Jz = self._J
        iJx, iJy, iJz = self._inv_J
        adx, ady, adz = self._acc_d
        a = r[0] * self._inv_m
        a2 = a * 2.0
        Lx = Jx * wx
        Ly = Jy * wy
        Lz = Jz * wz + r[4]
        k = np.empty_like(s)
        k[0:3] = s[3:6]  # (6) rdot = v
        k[3] = a2 * (q1 * q3 + q0 * q2) + adx  # (7), (15): F n_G/m + Fd/m - g e3
        k[4] = a2 * (q2 * q3 - q0 * q1) + ady
        k[5] = a * (q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3) + adz
        k[6] = -0.5 * (q1 * wx + q2 * wy + q3 * wz)  # (1): qdot = 1/2 q (x) (0, Omega)
        k[7] = 0.5 * (q0 * wx + q2 * wz - q3 * wy)
        k[8] = 0.5 * (q0 * wy + q3 * wx - q1 * wz)
        k[9] = 0.5 * (q0 * wz + q1 * wy - q2 * wx)
        k[10] = (Ly * wz - Lz * wy + r[1]) * iJx  # (5)
        k[11] = (Lz * wx - Lx * wz + r[2]) * iJy
        k[12] = (Lx * wy - Ly * wx + r[3]) * iJz
        return k

    def _hold_disturbance(self) -> None:
        """Fd_G, Td_B at t_s (held over the coming sub-step) and acc_d = Fd/m - g e3."""
        if self.disturbance is not None:
            self.disturbance.select(self.t_s)
            self._Fd = self.disturbance.force_G
            self._Td = self.disturbance.torque_B
        inv_m = self._inv_m
        Fd = self._Fd
        self._acc_d = (Fd[:, 0] * inv_m, Fd[:, 1] * inv_m, Fd[:, 2] * inv_m - self._g)

    # ------------------------------------------------------------------ stepping

    def advance(self, ubar: np.ndarray, duration_s: float) -> None:
        """Hold the commands ubar (N, nr) for duration_s [s], whole sub-steps dt_s."""
        self.advance_T(np.asarray(ubar, dtype=float).T, duration_s)

    def advance_T(self, c: np.ndarray, duration_s: float) -> None:
        """advance with the commands component-major, (nr, N)."""
        n = substeps(duration_s, self.dt_s)
        u_max = self._u_max
        ub = np.where(c < 0.0, 0.0, np.where(c > u_max, u_max, c))
        self._ubar = ub
        coeffs = self._rotor_polynomials(ub)
        e = np.ones(self.N)
        for _ in range(n):
            self._substep(coeffs, e)
            e = e * self._e_full
        kw = self._kw
        self._u = kw * ub + (self._u - kw * ub) * e  # (13)

    def _substep(self, coeffs: np.ndarray, e: np.ndarray) -> None:
        """One RK4 sub-step of every vehicle; e (N,) = exp(-(t - t_c)/Tw) at its start."""
        self._hold_disturbance()
        dt = self.dt_s
        r0 = self._rotor_terms(coeffs, e)
        resting = self.landed.copy()
        if resting.any():  # lift off when the net vertical force is upward (level attitude)
            lift = resting & (r0[0] + self._Fd[:, 2] - self._mg > 0.0)
            self.landed &= ~lift
            resting &= ~lift
        self._n += 1
        if resting.all():
            return
        rh = self._rotor_terms(coeffs, e * self._e_half)
        rf = self._rotor_terms(coeffs, e * self._e_full)
        Td = self._Td.T
        r0[1:4] += Td
        rh[1:4] += Td
        rf[1:4] += Td
        x = self._x
        hdt = 0.5 * dt
        k1 = self._rates(x, r0)
        k2 = self._rates(x + hdt * k1, rh)
        k3 = self._rates(x + hdt * k2, rh)
        k4 = self._rates(x + dt * k3, rf)
        xn = x + dt / 6.0 * (k1 + 2.0 * (k2 + k3) + k4)  # RK4 (rk4_combine)
        q = xn[6:10]
        q0, q1, q2, q3 = q
        q *= 1.0 / np.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
        if resting.any():  # resting vehicles: only the rotors evolve
            xn[:, resting] = x[:, resting]
        # ground contact at z = 0
        below = (xn[2] <= 0.0) & ~resting
        if below.any():
            q0, q1, q2, q3 = xn[6:10]
            n_z = q0 * q0 - q1 * q1 - q2 * q2 + q3 * q3  # e3 . n_G
            xn[2, below] = 0.0
            touch = below & (xn[5] <= 0.0) & (rf[0] * n_z + self._Fd[:, 2] - self._mg <= 0.0)
            impact = below & ~touch & (xn[5] < 0.0)
            xn[5, impact] = 0.0  # inelastic impact; the net force lifts it, keeps flying
            self._x = xn
            self._rest(touch)  # touch-down
        self._x = xn
