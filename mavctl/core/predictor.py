"""Latency compensation: the state predicted forward over the link's delay (issue 13).

Not in the paper, whose loops have no transport delay. A state sample measured at t_s
reaches the controller late, and the command computed on it acts on the rotors later
still: in all, the delay tau [s] from the sample's instant to the command's. With tau a
few milliseconds the attitude loop (1 kHz, motor lag Tw = 10 ms) loses its margin and a
large step oscillates (`mavctl.service.app`: tau = measured round trip + the sample's age).

The controller is therefore fed the state *at the instant its command will act*, predicted
from the sample through the design model (the paper's (1)-(4), (9)-(18), without the
disturbances Fd, Td, which are unknown, and the rotors' gyroscopic term, small against
the reaction of their spin-up, which is kept: on quad_x a 100 rad/s change in 10 ms gives
Jr u' ~ 0.3 N m of yaw torque, several times the rotors' drag torque):

    u' = (kw ubar - u) / Tw,  f = kf u^2 (or kf u)    motor lag (13), thrust (9)
    [F; Tc_B] = Gamma f                               (17)-(18)
    J Omega' = Tc_B - Jr sum spin_i u_i' e3 - Omega x J Omega      (3), (5)
    q' = q (x) [0, Omega] / 2                          (2)
    m v' = F R(q) e3 - m g e3,   r' = v                (1)

driven by the commands the vehicle is applying over [t_s, t_s + tau]: those already sent
and not yet acting when the sample was taken (`CommandHistory`). The rotor states at t_s
are not measured; they are the commands passed through the same lag (open loop, as the
rotor-failure detector's expected thrusts); ubar = the command for f_cmd (9), (13).
Integration: explicit Euler at the attitude period (at most BODY_STEPS body steps, the lag
exact per command); tau is capped at `TAU_MAX_S`. Cost (this 2-core machine, quad): about
11 us at tau = 1 ms, 60 us at 10 ms, 150 us at 40 ms, 270 us at 100 ms.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

from mavctl.core.config import ActuatorModel, Airframe
from mavctl.core.effectiveness import gamma_matrix
from mavctl.core.state import VehicleState

TAU_MAX_S = 0.1  # the longest prediction [s]
BODY_STEPS = 25  # a longer horizon than BODY_STEPS step_s is cut into this many body steps
HISTORY_S = 0.25  # commands kept this long behind the newest [s of vehicle time]


@dataclass(frozen=True)
class _Design:
    """The design model's constants: m [kg], g [m/s^2], J (diagonal) [kg m^2], Tw [s], kw,
    the thrust map's kf and power (2: SPEED, 1: VOLTAGE), and per rotor the columns of
    Gamma (18) and Jr spin_i [kg m^2] (0 for VOLTAGE)."""

    m: float
    g: float
    J: tuple[float, float, float]
    Tw_s: float
    kw: float
    kf: float
    power: int
    columns: tuple[tuple[float, float, float, float], ...]  # (1, e2.a_i, -e1.a_i, -spin_i k)
    Jr_spin: tuple[float, ...]

    def steady(self, f_cmd: tuple[float, ...]) -> list[float]:
        """Rotor states u = kw ubar in steady state for the thrusts f_cmd [N] (9), (13)."""
        kf = self.kf
        if self.power == 2:
            return [math.sqrt(f / kf) if f > 0.0 else 0.0 for f in f_cmd]
        return [f / kf if f > 0.0 else 0.0 for f in f_cmd]


class CommandHistory:
    """The thrust commands f_cmd [N] sent, each stamped with the vehicle time [s] from which
    it acts (the time of the sample it answers + the delay tau), with the rotor states u_ss
    it holds in steady state. Bounded: HISTORY_S of vehicle time behind the newest."""

    def __init__(self) -> None:
        self._cmds: deque[tuple[float, tuple[float, ...], list[float]]] = deque()

    def clear(self) -> None:
        self._cmds.clear()

    def __len__(self) -> int:
        return len(self._cmds)

    def add(self, t_acts_s: float, f: tuple[float, ...], u_ss: list[float]) -> None:
        """A command acting from vehicle time t_acts_s [s] (one stamped later is dropped:
        time went back, a restarted vehicle)."""
        cmds = self._cmds
        while cmds and cmds[-1][0] > t_acts_s:
            cmds.pop()
        cmds.append((t_acts_s, tuple(f), u_ss))
        while len(cmds) > 2 and cmds[1][0] < t_acts_s - HISTORY_S:
            cmds.popleft()

    def _last_at(self, t_s: float) -> int:
        """Index of the last command stamped <= t_s (-1: none); searched from the newest,
        since the instants asked for are recent."""
        cmds = self._cmds
        i = len(cmds) - 1
        while i >= 0 and cmds[i][0] > t_s:
            i -= 1
        return i

    def acting(self, t_s: float) -> tuple[float, ...] | None:
        """The command f_cmd [N] acting at vehicle time t_s [s] (the last one stamped <= t_s;
        None: none known, e.g. older than HISTORY_S)."""
        i = self._last_at(t_s)
        return None if i < 0 else self._cmds[i][1]

    def segments(self, t0_s: float, t1_s: float) -> list[tuple[float, list[float]]]:
        """[(duration [s], u_ss)] of the commands acting over [t0_s, t1_s], in order; the
        time before the first known command is left out."""
        cmds = self._cmds
        i = max(self._last_at(t0_s), 0)
        out: list[tuple[float, list[float]]] = []
        n = len(cmds)
        while i < n:
            t_c, _, u_ss = cmds[i]
            t_end = cmds[i + 1][0] if i + 1 < n else t1_s
            lo, hi = max(t_c, t0_s), min(t_end, t1_s)
            if hi > lo:
                out.append((hi - lo, u_ss))
            if t_end >= t1_s:
                break
            i += 1
        return out


class StatePredictor:
    """Predicts a state forward by tau [s] through the design model (module docstring).

    `record(t_acts_s, f)` once per command sent; `observe(t_s)` advances the rotors' state
    estimate to a sample's time; `predict(x, tau_s)` returns x as it will be tau_s later,
    with its t_s unchanged (the controller's clock is the sample's; only the physics moves
    on). step_s [s]: the integration step (a command held longer is split), for horizons
    up to BODY_STEPS step_s; the body of a longer one takes BODY_STEPS steps, each over
    several commands (the rotor lag stays exact per command)."""

    def __init__(self, airframe: Airframe, step_s: float) -> None:
        act = airframe.actuator
        speed = act.model is ActuatorModel.SPEED
        gamma = gamma_matrix(airframe)
        self.design = _Design(
            airframe.mass_kg,
            airframe.gravity_m_s2,
            tuple(float(j) for j in airframe.inertia_kg_m2),
            act.Tw_s,
            act.kw,
            act.kf,
            2 if speed else 1,
            tuple(tuple(float(c) for c in gamma[:, i]) for i in range(airframe.nr)),
            tuple((act.Jr_kg_m2 if speed else 0.0) * r.spin for r in airframe.rotors),
        )
        self.step_s = step_s
        self.history = CommandHistory()
        self._u: list[float] | None = None  # estimated rotor states at _t (rad/s or V)
        self._t = -math.inf
        self._decay_dt, self._decay_e = math.nan, 1.0

    def reset(self, f: tuple[float, ...] | None = None) -> None:
        """Forget the commands; the rotors at steady thrusts f [N] (None: unknown until
        the first acting command)."""
        self.history.clear()
        self._u = None if f is None else self.design.steady(f)
        self._t = -math.inf

    def record(self, t_acts_s: float, f: tuple[float, ...]) -> None:
        """A command f [N] sent, acting from vehicle time t_acts_s [s]."""
        self.history.add(t_acts_s, f, self.design.steady(f))

    def _decay(self, dt: float) -> float:
        """The motor lag's (13) decay over dt [s]: u(t + dt) = u_ss + (u - u_ss) e."""
        if dt != self._decay_dt:  # commands mostly last one period: computed once
            self._decay_dt = dt
            self._decay_e = math.exp(-dt / self.design.Tw_s) if self.design.Tw_s > 0 else 0.0
        return self._decay_e

    def observe(self, t_s: float) -> None:
        """Advance the rotor estimate to vehicle time t_s [s] with the acting commands (the
        first time, or after time went back: the acting command in steady state)."""
        if self._u is not None and t_s > self._t:
            for dt, u_ss in self.history.segments(self._t, t_s):
                e = self._decay(dt)
                self._u = [us + (u - us) * e for u, us in zip(self._u, u_ss, strict=True)]
        elif self._u is None or t_s < self._t:
            acting = self.history.acting(t_s)
            self._u = None if acting is None else self.design.steady(acting)
        self._t = t_s

    def predict(self, x: VehicleState, tau_s: float) -> VehicleState:
        """x predicted tau_s [s] ahead (capped at TAU_MAX_S); x itself if tau_s <= 0 or
        nothing was commanded yet. Each body step: the rotors advanced exactly through the
        commands acting in it, the thrusts of their mean state, the spin-up reaction from
        their change (exact: its integral is Jr sum spin_i du_i), then explicit Euler."""
        tau_s = min(tau_s, TAU_MAX_S)
        if not tau_s > 0.0 or self._u is None:
            return x
        d = self.design
        m_inv, g, power, kf = 1.0 / d.m, d.g, d.power, d.kf
        Jx, Jy, Jz = d.J
        cols, Jr_spin = d.columns, d.Jr_spin
        u = list(self._u)
        rx, ry, rz = x.r_G
        vx, vy, vz = x.v_G
        q0, q1, q2, q3 = x.q_GB
        wx, wy, wz = x.Omega_B
        segments = self.history.segments(x.t_s, x.t_s + tau_s)
        # a command held longer than step_s is split; then at most BODY_STEPS body steps
        segments = [
            (dt / m, u_ss)
            for dt, u_ss in segments
            for m in [max(1, math.ceil(dt / self.step_s - 1e-6))]
            for _ in range(m)
        ]
        k, n = 0, len(segments)
        per_step = max(1, math.ceil(n / BODY_STEPS))
        while k < n:
            # the rotors through the commands of one body step
            u0, h = u, 0.0
            for dt, u_ss in segments[k : k + per_step]:
                e = self._decay(dt)
                u = [us + (ui - us) * e for ui, us in zip(u, u_ss, strict=True)]
                h += dt
            k += per_step
            F = Tx = Ty = Tz = 0.0
            for ua, ub, (c0, c1, c2, c3), jr in zip(u0, u, cols, Jr_spin, strict=True):
                um = 0.5 * (ua + ub)
                fi = kf * um * um if power == 2 else kf * um  # (9)
                F += c0 * fi  # (17)
                Tx += c1 * fi
                Ty += c2 * fi
                Tz += c3 * fi - jr * (ub - ua) / h  # + the spin-up reaction (5)
            # (3): J Omega' = T - Omega x J Omega
            ax = (Tx - (wy * Jz * wz - wz * Jy * wy)) / Jx
            ay = (Ty - (wz * Jx * wx - wx * Jz * wz)) / Jy
            az = (Tz - (wx * Jy * wy - wy * Jx * wx)) / Jz
            # (1): v' = F/m R(q) e3 - g e3 (R(q) e3: the body z axis in G)
            a = F * m_inv
            rx, ry, rz = rx + h * vx, ry + h * vy, rz + h * vz
            vx += h * a * 2.0 * (q1 * q3 + q0 * q2)
            vy += h * a * 2.0 * (q2 * q3 - q0 * q1)
            vz += h * (a * (1.0 - 2.0 * (q1 * q1 + q2 * q2)) - g)
            # (2): q' = q (x) [0, Omega] / 2
            hh = 0.5 * h
            q0, q1, q2, q3 = (
                q0 - hh * (q1 * wx + q2 * wy + q3 * wz),
                q1 + hh * (q0 * wx - q3 * wy + q2 * wz),
                q2 + hh * (q3 * wx + q0 * wy - q1 * wz),
                q3 + hh * (-q2 * wx + q1 * wy + q0 * wz),
            )
            s = 1.0 / math.sqrt(q0 * q0 + q1 * q1 + q2 * q2 + q3 * q3)
            q0, q1, q2, q3 = q0 * s, q1 * s, q2 * s, q3 * s
            wx, wy, wz = wx + h * ax, wy + h * ay, wz + h * az
        return VehicleState(x.t_s, (rx, ry, rz), (vx, vy, vz), (q0, q1, q2, q3), (wx, wy, wz))
