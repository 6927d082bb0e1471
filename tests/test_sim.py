"""Tests of the simulated vehicle (sim/): each checks a physical quantity against a hand
formula or an independent model (Gamma (18) of mavctl.core.effectiveness)."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mavctl.core.config import Actuator, ActuatorModel, Airframe, Rotor
from mavctl.core.effectiveness import gamma_matrix
from sim.plant import (
    AttitudeDesignModel,
    Multirotor,
    NoDisturbance,
    PositionDesignModel,
    SinusoidalDisturbance,
    Sum,
    UniformDisturbance,
)

PARAMS_AIRFRAMES = Path(__file__).resolve().parent.parent / "params" / "airframes"

# --------------------------------------------------------------------------- airframes

TABLE_I_ACTUATOR = Actuator(
    model=ActuatorModel.SPEED,
    kf=3.13e-5,
    ktau=7.5e-7,
    kw=1.0,
    Tw_s=0.01,
    Jr_kg_m2=3.357e-5,
    f_min_N=0.2,
    f_max_N=4.3,
    df_max_N_per_s=205.0,
    u_max=370.6,
)


def _ring(n: int, radius: float, first_deg: float, z: float = 0.0) -> list[tuple[float, ...]]:
    """n hub positions on a circle, azimuth from x_B towards y_B (FLU)."""
    out = []
    for i in range(n):
        a = math.radians(first_deg + 360.0 * i / n)
        out.append((radius * math.cos(a), radius * math.sin(a), z))
    return out


def _airframe(
    name: str,
    positions: list[tuple[float, ...]],
    spins: list[int],
    actuator: Actuator = TABLE_I_ACTUATOR,
    mass_kg: float = 0.7,
    inertia: tuple[float, float, float] = (0.02, 0.02, 0.03),
) -> Airframe:
    rotors = tuple(
        Rotor(position_B_m=(p[0], p[1], p[2]), spin=s)
        for p, s in zip(positions, spins, strict=True)
    )
    return Airframe(
        name=name,
        mass_kg=mass_kg,
        inertia_kg_m2=inertia,
        gravity_m_s2=9.81,
        actuator=actuator,
        rotors=rotors,
    )


def _alternating(n: int) -> list[int]:
    """The paper's numbering: rotor 1 clockwise, then alternating, spin_i = (-1)^i."""
    return [(-1) ** i for i in range(1, n + 1)]


def quad_x() -> Airframe:
    return _airframe("quad X", _ring(4, 0.2, 45.0), _alternating(4))


def quad_plus() -> Airframe:
    return _airframe("quad +", _ring(4, 0.2, 0.0), _alternating(4))


def hexa() -> Airframe:
    return _airframe("hexa", _ring(6, 0.25, 30.0), _alternating(6), mass_kg=1.2,
                     inertia=(0.03, 0.03, 0.05))  # fmt: skip


def octo() -> Airframe:
    return _airframe("octo", _ring(8, 0.3, 22.5), _alternating(8), mass_kg=1.6,
                     inertia=(0.05, 0.05, 0.09))  # fmt: skip


def x8() -> Airframe:
    """Coaxial X8 (Fig. 1b): four arms in X, an upper and a lower rotor spinning oppositely."""
    arms = _ring(4, 0.2, 45.0)
    positions, spins = [], []
    for (x, y, _), s in zip(arms, _alternating(4), strict=True):
        positions += [(x, y, 0.04), (x, y, -0.04)]
        spins += [s, -s]
    return _airframe("X8 coaxial", positions, spins, mass_kg=1.2, inertia=(0.03, 0.03, 0.05))


def quanser_voltage() -> Airframe:
    """Table II rig (thrust and torque linear in voltage), with the HIL mass 0.7 kg."""
    act = Actuator(
        model=ActuatorModel.VOLTAGE,
        kf=0.1188,
        ktau=0.0036,
        kw=1.0,
        Tw_s=0.01,
        Jr_kg_m2=1e-4,  # ignored by the simulator for VOLTAGE
        f_min_N=0.0,
        f_max_N=2.85,
        df_max_N_per_s=500.0,
        u_max=24.0,
    )
    return _airframe("quanser", _ring(4, 0.1969, 0.0), _alternating(4), actuator=act,
                     inertia=(0.0552, 0.0552, 0.1104))  # fmt: skip


def _file_airframes() -> list[Airframe]:
    """Every params/airframes/*.toml, if the loader is available."""
    try:
        from mavctl.model.loader import load_airframe
    except ImportError:
        return []
    return [load_airframe(p) for p in sorted(PARAMS_AIRFRAMES.glob("*.toml"))]


CODE_AIRFRAMES = [quad_x(), quad_plus(), hexa(), octo(), x8(), quanser_voltage()]
ALL_AIRFRAMES = CODE_AIRFRAMES + _file_airframes()
IDS = [a.name if not a.source else Path(a.source).name for a in ALL_AIRFRAMES]


def _quad() -> Airframe:
    files = [a for a in ALL_AIRFRAMES if a.source.endswith("quad_x.toml")]
    return files[0] if files else quad_x()


# --------------------------------------------------------------------------- wrench


@pytest.mark.parametrize("airframe", ALL_AIRFRAMES, ids=IDS)
def test_wrench_from_thrusts_equals_gamma(airframe: Airframe) -> None:
    """[F; Tc] from per-rotor physics equals Gamma (18) f for random thrusts."""
    sim = Multirotor(airframe, r_G=(0.0, 0.0, 1.0))
    gamma = gamma_matrix(airframe)
    rng = np.random.default_rng(7)
    for _ in range(20):
        f = rng.uniform(0.0, airframe.actuator.f_max_N, airframe.nr)
        F, T = sim.wrench_from_thrusts(f)
        np.testing.assert_allclose([F, *T], gamma @ f, rtol=1e-12, atol=1e-14)


@pytest.mark.parametrize("airframe", ALL_AIRFRAMES, ids=IDS)
def test_hover_holds_position(airframe: Airframe) -> None:
    """Hover commands from rest at z = 1 m: the vehicle stays within 1 mm for 2 s."""
    sim = Multirotor(airframe, r_G=(0.0, 0.0, 1.0), at_hover=True)
    F, T = sim.wrench_from_thrusts(sim.hover_thrusts())
    assert F == pytest.approx(airframe.mass_kg * airframe.gravity_m_s2, rel=1e-12)
    assert max(abs(c) for c in T) < 1e-12
    u = sim.hover_commands()
    worst = 0.0
    for _ in range(2000):
        sim.advance(u, 0.001)
        r = sim.state().r_G
        worst = max(worst, math.dist(r, (0.0, 0.0, 1.0)))
    assert sim.t_s == pytest.approx(2.0, abs=1e-12)
    assert worst < 1e-3
    assert not sim.landed


# --------------------------------------------------------------------------- attitude dynamics


def test_thrust_imbalance_gives_J_inverse_T() -> None:
    """At rest, steady unequal thrusts give Omegadot = J^-1 Tc with Tc = Gamma f (18)."""
    af = _quad()
    f = np.array([1.9, 1.6, 1.7, 1.5])
    sim = Multirotor(af, r_G=(0.0, 0.0, 10.0))
    u = sim.thrust_commands_to_u(f)
    sim.reset(r_G=(0.0, 0.0, 10.0), rotor_states=[af.actuator.kw * c for c in u])
    np.testing.assert_allclose(sim.thrusts_N, f, rtol=1e-12)
    T = (gamma_matrix(af) @ f)[1:]
    alpha = T / np.array(af.inertia_kg_m2)
    _, Omegadot = sim.accelerations(u)
    np.testing.assert_allclose(Omegadot, alpha, rtol=1e-12, atol=1e-12)
    # integrated: Omega(t) = alpha t for a short t (gyroscopic terms are second order)
    sim.advance(u, 0.005)
    np.testing.assert_allclose(sim.state().Omega_B, alpha * 0.005, rtol=2e-3, atol=1e-9)


@pytest.mark.parametrize("wx", [2.0, -2.0])
def test_gyroscopic_term(wx: float) -> None:
    """Net rotor momentum h e3 and a roll rate give Omegadot = J^-1 (h e3 x Omega).

    ccw rotors (spin +1) at 300 rad/s, cw at 200 rad/s: h = Jr (2*300 - 2*200) > 0 along +z.
    With Omega = wx e1: h e3 x wx e1 = h wx e2, so the pitch acceleration is h wx / Jy
    (the body precesses to keep the total angular momentum fixed in G).
    """
    af = _quad()
    Jr = af.actuator.Jr_kg_m2
    assert Jr > 0.0
    speeds = [300.0 if r.spin > 0 else 200.0 for r in af.rotors]
    sim = Multirotor(af, r_G=(0.0, 0.0, 10.0), Omega_B=(wx, 0.0, 0.0), rotor_states=speeds)
    h = Jr * (2 * 300.0 - 2 * 200.0)
    Jx, Jy, Jz = af.inertia_kg_m2
    # the diagonal pairs balance roll and pitch; the yaw reaction torque remains
    Tz = (gamma_matrix(af) @ np.array(sim.thrusts_N))[3]
    _, Omegadot = sim.accelerations(speeds)  # steady rotors: du/dt = 0
    assert Omegadot[0] == pytest.approx(0.0, abs=1e-12)
    assert Omegadot[1] == pytest.approx(h * wx / Jy, rel=1e-12)
    assert math.copysign(1.0, Omegadot[1]) == math.copysign(1.0, wx)
    assert Omegadot[2] == pytest.approx(Tz / Jz, rel=1e-12)
    # without rotor inertia the pitch acceleration vanishes
    no_jr = replace(af, actuator=replace(af.actuator, Jr_kg_m2=0.0))
    sim0 = Multirotor(no_jr, r_G=(0.0, 0.0, 10.0), Omega_B=(wx, 0.0, 0.0), rotor_states=speeds)
    assert sim0.accelerations(speeds)[1][1] == pytest.approx(0.0, abs=1e-12)
    # integrated over 2 ms: Omega_y ~ h wx / Jy t
    sim.advance(speeds, 0.002)
    assert sim.state().Omega_B[1] == pytest.approx(h * wx / Jy * 0.002, rel=1e-2)


@pytest.mark.parametrize("spin", [-1, +1])
def test_rotor_acceleration_reaction(spin: int) -> None:
    """Accelerating the rotors of one spin yaws the body the opposite way.

    From hover, the rotors with this spin are commanded 50 rad/s faster: at that instant
    du_i/dt = kw 50 / Tw, the thrusts are still balanced and
    Omegadot_z = -Jr sum_i spin_i du_i/dt / Jz = -spin 2 Jr kw 50 / (Tw Jz).
    """
    af = _quad()
    act = af.actuator
    sim = Multirotor(af, r_G=(0.0, 0.0, 10.0), at_hover=True)
    hover = sim.hover_commands()
    ubar = [c + (50.0 if r.spin == spin else 0.0) for c, r in zip(hover, af.rotors, strict=True)]
    _, Omegadot = sim.accelerations(ubar)
    expected = -spin * 2 * act.Jr_kg_m2 * act.kw * 50.0 / (act.Tw_s * af.inertia_kg_m2[2])
    assert Omegadot[0] == pytest.approx(0.0, abs=1e-12)
    assert Omegadot[1] == pytest.approx(0.0, abs=1e-12)
    assert Omegadot[2] == pytest.approx(expected, rel=1e-12)
    assert math.copysign(1.0, Omegadot[2]) == -spin
    # the yaw rate starts off in that direction
    sim.step(ubar)
    assert math.copysign(1.0, sim.state().Omega_B[2]) == -spin


@pytest.mark.parametrize("airframe", [quad_x(), quanser_voltage()], ids=["speed", "voltage"])
def test_motor_lag_time_constant(airframe: Airframe) -> None:
    """A command step reaches 63.2 % of kw ubar at t = Tw (13)."""
    act = airframe.actuator
    sim = Multirotor(airframe, r_G=(0.0, 0.0, 100.0))
    step = 0.5 * act.u_max
    sim.advance([step] * airframe.nr, act.Tw_s)
    target = (1.0 - math.exp(-1.0)) * act.kw * step
    for u in sim.rotor_states:
        assert u == pytest.approx(0.632 * act.kw * step, rel=1e-2)
        assert u == pytest.approx(target, rel=1e-9)
    # thrust law (9): quadratic in speed, linear in voltage
    expected_f = act.kf * target**2 if act.model is ActuatorModel.SPEED else act.kf * target
    np.testing.assert_allclose(sim.thrusts_N, expected_f, rtol=1e-9)


def test_commands_are_clipped() -> None:
    af = _quad()
    sim = Multirotor(af, r_G=(0.0, 0.0, 10.0))
    sim.step([-50.0, 1e4, 100.0, af.actuator.u_max])
    assert sim.commands == (0.0, af.actuator.u_max, 100.0, af.actuator.u_max)


def test_quaternion_norm_and_torque_free_invariants() -> None:
    """10 s tumbling: |q| = 1 within 1e-12 every step; rotors off, so the rotational energy
    1/2 Omega.J Omega and |J Omega| are conserved (Euler's equations, torque free)."""
    af = _quad()
    J = np.array(af.inertia_kg_m2)
    w0 = np.array([3.0, -2.0, 5.0])
    sim = Multirotor(af, r_G=(0.0, 0.0, 1000.0), Omega_B=tuple(w0))
    off = [0.0] * af.nr
    E0 = 0.5 * w0 @ (J * w0)
    H0 = np.linalg.norm(J * w0)
    worst = 0.0
    for _ in range(10000):
        sim.advance(off, 0.001)
        worst = max(worst, abs(math.sqrt(sum(c * c for c in sim.state().q_GB)) - 1.0))
    assert worst < 1e-12
    w = np.array(sim.state().Omega_B)
    assert 0.5 * w @ (J * w) == pytest.approx(E0, rel=1e-9)
    assert np.linalg.norm(J * w) == pytest.approx(H0, rel=1e-9)
    # angular momentum is fixed in G: R(q) J Omega keeps its direction too
    q0, q1, q2, q3 = sim.state().q_GB
    R = np.array(
        [
            [1 - 2 * (q2 * q2 + q3 * q3), 2 * (q1 * q2 - q0 * q3), 2 * (q1 * q3 + q0 * q2)],
            [2 * (q1 * q2 + q0 * q3), 1 - 2 * (q1 * q1 + q3 * q3), 2 * (q2 * q3 - q0 * q1)],
            [2 * (q1 * q3 - q0 * q2), 2 * (q2 * q3 + q0 * q1), 1 - 2 * (q1 * q1 + q2 * q2)],
        ]
    )
    np.testing.assert_allclose(R @ (J * w), J * w0, rtol=0, atol=1e-8)


# --------------------------------------------------------------------------- translation


def test_constant_force_disturbance_accelerates() -> None:
    """At hover, a constant Fd_G gives r = 1/2 (Fd/m) t^2 (7)."""
    af = _quad()
    Fd = (0.07, -0.14, 0.035)
    const = SinusoidalDisturbance(amplitude_F_N=Fd, omega_rad_s=0.0, phase_F_rad=math.pi / 2)
    sim = Multirotor(af, r_G=(0.0, 0.0, 5.0), at_hover=True, disturbance=const)
    sim.advance(sim.hover_commands(), 1.0)
    expected = np.array([0.0, 0.0, 5.0]) + 0.5 * np.array(Fd) / af.mass_kg * 1.0**2
    np.testing.assert_allclose(sim.state().r_G, expected, rtol=0, atol=1e-9)
    assert sim.Fd_G == pytest.approx(Fd, abs=1e-15)


def test_constant_torque_disturbance() -> None:
    """At hover (rotor momentum cancels, Omega about a principal axis), a constant Td_B
    about x gives Omega_x = Td/Jx t."""
    af = _quad()
    const = SinusoidalDisturbance(amplitude_T_Nm=(0.01, 0.0, 0.0), omega_rad_s=0.0,
                                  phase_T_rad=math.pi / 2)  # fmt: skip
    sim = Multirotor(af, r_G=(0.0, 0.0, 5.0), at_hover=True, disturbance=const)
    sim.advance(sim.hover_commands(), 0.2)
    assert sim.state().Omega_B[0] == pytest.approx(0.01 / af.inertia_kg_m2[0] * 0.2, rel=1e-9)
    assert sim.Td_B == pytest.approx((0.01, 0.0, 0.0), abs=1e-15)


# --------------------------------------------------------------------------- ground


def test_free_fall_lands_and_stays() -> None:
    """Rotors off from 2 m: touch-down at sqrt(2 h / g), never below z = 0, then at rest."""
    af = _quad()
    sim = Multirotor(af, r_G=(0.3, -0.2, 2.0))
    off = [0.0] * af.nr
    min_z = math.inf
    t_land = None
    for _ in range(4000):  # 2 s
        sim.step(off)
        min_z = min(min_z, sim.state().r_G[2])
        if sim.landed and t_land is None:
            t_land = sim.t_s
    assert min_z >= 0.0
    assert t_land == pytest.approx(math.sqrt(2 * 2.0 / af.gravity_m_s2), abs=sim.dt_s)
    x = sim.state()
    assert sim.landed
    assert x.r_G == (0.3, -0.2, 0.0)
    assert x.v_G == (0.0, 0.0, 0.0)
    assert x.Omega_B == (0.0, 0.0, 0.0)


def test_touch_down_levels_attitude_keeping_heading() -> None:
    af = _quad()
    psi, roll = 0.7, 0.3
    # q = yaw(psi) * roll(roll)
    qz = (math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2))
    qx = (math.cos(roll / 2), math.sin(roll / 2), 0.0, 0.0)
    q = (
        qz[0] * qx[0],
        qz[0] * qx[1],
        qz[3] * qx[1],
        qz[3] * qx[0],
    )
    sim = Multirotor(af, r_G=(0.0, 0.0, 0.05), q_GB=q, Omega_B=(0.1, 0.0, 0.0))
    sim.advance([0.0] * af.nr, 0.5)
    assert sim.landed
    np.testing.assert_allclose(sim.state().q_GB, (math.cos(psi / 2), 0, 0, math.sin(psi / 2)),
                               atol=1e-12)  # fmt: skip


def test_lift_off_only_when_thrust_exceeds_weight() -> None:
    """On the ground, 0.9 m g of thrust keeps it resting; 1.2 m g lifts it off with
    vdot_z -> (F - m g)/m."""
    af = _quad()
    m, g = af.mass_kg, af.gravity_m_s2
    sim = Multirotor(af, r_G=(0.0, 0.0, 0.0))
    assert sim.landed
    below = sim.thrust_commands_to_u([0.9 * m * g / af.nr] * af.nr)
    sim.advance(below, 1.0)
    assert sim.landed
    assert sim.state().r_G == (0.0, 0.0, 0.0)
    assert sum(sim.thrusts_N) == pytest.approx(0.9 * m * g, rel=1e-9)
    above = sim.thrust_commands_to_u([1.2 * m * g / af.nr] * af.nr)
    sim.step(above)
    min_z = 0.0
    for _ in range(200):  # 0.1 s = 10 Tw, rotors settle
        sim.step(above)
        min_z = min(min_z, sim.state().r_G[2])
    assert not sim.landed
    assert min_z >= 0.0
    assert sim.state().r_G[2] > 0.0
    vdot, _ = sim.accelerations()
    assert vdot[2] == pytest.approx(0.2 * g, rel=1e-3)
    v0 = sim.state().v_G[2]
    sim.advance(above, 0.5)
    assert sim.state().v_G[2] == pytest.approx(v0 + 0.2 * g * 0.5, rel=1e-3)


def test_vehicle_on_ground_with_hover_thrust_stays() -> None:
    sim = Multirotor(_quad(), r_G=(1.0, 2.0, 0.0), at_hover=True)
    sim.advance(sim.hover_commands(), 0.5)
    assert sim.landed
    assert sim.state().r_G == (1.0, 2.0, 0.0)


# --------------------------------------------------------------------------- disturbances


def _uniform_samples(seed: int, n: int = 4000) -> np.ndarray:
    d = UniformDisturbance(0.7, 0.05, np.random.default_rng(seed), hold_s=0.001)
    return np.array([(*d.force_G(k * 0.001), *d.torque_B(k * 0.001)) for k in range(n)])


def test_uniform_disturbance_bounds_fill_and_seed() -> None:
    s = _uniform_samples(3)
    rho = np.array([0.7] * 3 + [0.05] * 3)
    assert np.all(np.abs(s) <= rho)
    assert np.all(np.max(np.abs(s), axis=0) > 0.995 * rho)  # fills the box
    np.testing.assert_allclose(np.mean(s, axis=0), 0.0, atol=0.05 * rho.max())
    np.testing.assert_allclose(np.std(s, axis=0), rho / math.sqrt(3), rtol=0.05)  # uniform
    assert np.array_equal(s, _uniform_samples(3))
    assert not np.any(s == _uniform_samples(4))


def test_uniform_disturbance_hold_and_query_order() -> None:
    hold = 0.004
    d = UniformDisturbance(0.7, 0.05, np.random.default_rng(11), hold_s=hold)
    later = d.force_G(5000 * hold)  # in another block, queried first
    assert d.force_G(3 * hold) == d.force_G(3 * hold + 0.5 * hold) == d.force_G(4 * hold - 1e-6)
    assert d.force_G(3 * hold) != d.force_G(4 * hold)
    assert d.force_G(5000 * hold) == later
    fresh = UniformDisturbance(0.7, 0.05, np.random.default_rng(11), hold_s=hold)
    assert fresh.force_G(3 * hold) == d.force_G(3 * hold)
    assert fresh.torque_B(5000 * hold) == d.torque_B(5000 * hold)


def test_disturbance_held_over_a_sub_step() -> None:
    """The simulator applies the disturbance of the sub-step's start time."""
    dist = UniformDisturbance(0.7, 0.05, np.random.default_rng(5), hold_s=0.0005)
    sim = Multirotor(_quad(), r_G=(0.0, 0.0, 5.0), at_hover=True, disturbance=dist)
    for _ in range(5):
        t0 = sim.t_s
        sim.step(sim.hover_commands())
        assert sim.Fd_G == dist.force_G(t0)
        assert sim.Td_B == dist.torque_B(t0)


def test_sinusoidal_amplitude_and_period() -> None:
    A = (0.01, 0.02, 0.03)
    w = math.pi  # period 2 s (paper's HIL force disturbance)
    d = SinusoidalDisturbance(amplitude_F_N=A, amplitude_T_Nm=0.005, omega_rad_s=w,
                              phase_F_rad=(0.0, 1.0, 2.0))  # fmt: skip
    t = np.linspace(0.0, 4.0, 4001)
    F = np.array([d.force_G(ti) for ti in t])
    T = np.array([d.torque_B(ti) for ti in t])
    np.testing.assert_allclose(np.max(np.abs(F), axis=0), A, rtol=1e-5)
    np.testing.assert_allclose(np.max(np.abs(T), axis=0), 0.005, rtol=1e-5)
    for ti in (0.3, 1.1, 2.7):
        np.testing.assert_allclose(d.force_G(ti + 2.0), d.force_G(ti), atol=1e-15)
        assert d.force_G(ti + 1.0)[0] == pytest.approx(-d.force_G(ti)[0], abs=1e-15)
    assert d.force_G(0.0)[1] == pytest.approx(0.02 * math.sin(1.0), rel=1e-15)


def test_sum_of_disturbances() -> None:
    a = SinusoidalDisturbance(amplitude_F_N=(1.0, 2.0, 3.0), amplitude_T_Nm=0.1,
                              omega_rad_s=2.0)  # fmt: skip
    b = UniformDisturbance(0.7, 0.05, np.random.default_rng(1), hold_s=0.01)
    s = Sum(a, b, NoDisturbance())
    for t in (0.0, 0.123, 1.5):
        np.testing.assert_allclose(s.force_G(t), np.add(a.force_G(t), b.force_G(t)), atol=1e-15)
        np.testing.assert_allclose(s.torque_B(t), np.add(a.torque_B(t), b.torque_B(t)),
                                   atol=1e-15)  # fmt: skip


# --------------------------------------------------------------------------- design models


@pytest.mark.parametrize("axis", [0, 1, 2])
def test_attitude_design_model_constant_torque(axis: int) -> None:
    """Constant torque about a principal axis from rest: angle = 1/2 (T/J) t^2 (25)."""
    J = (0.02, 0.025, 0.03)
    T = [0.0, 0.0, 0.0]
    T[axis] = 0.004
    Td = [0.0, 0.0, 0.0]
    Td[axis] = 0.001
    model = AttitudeDesignModel(J)
    for _ in range(1000):
        model.step(T, Td, 0.001)
    t = 1.0
    angle = 0.5 * (0.005 / J[axis]) * t**2
    q = model.q_GB
    assert 2.0 * math.atan2(math.sqrt(q[1] ** 2 + q[2] ** 2 + q[3] ** 2), q[0]) == pytest.approx(
        angle, rel=1e-9
    )
    assert q[1 + axis] > 0.0
    assert model.Omega_B[axis] == pytest.approx(0.005 / J[axis] * t, rel=1e-12)
    assert model.t_s == pytest.approx(t)


def test_attitude_design_model_gyroscopic_coupling() -> None:
    """(J Omega) x Omega: Omega = (wx, wy, 0) gives Omegadot_z = (Jx - Jy) wx wy / Jz."""
    J = (0.02, 0.04, 0.03)
    model = AttitudeDesignModel(J, Omega_B=(1.0, 2.0, 0.0))
    dt = 1e-5
    model.step((0.0, 0.0, 0.0), (0.0, 0.0, 0.0), dt)
    assert model.Omega_B[2] / dt == pytest.approx((J[0] - J[1]) * 1.0 * 2.0 / J[2], rel=1e-6)


def test_position_design_model_constant_force() -> None:
    """Constant F_G + Fd_G: r = 1/2 a t^2 with a = (F + Fd)/m - g e3 (51)-(52)."""
    m, g = 0.7, 9.81
    model = PositionDesignModel(m, g, r_G=(1.0, 2.0, 3.0))
    F = (0.35, -0.7, m * g + 1.4)
    Fd = (0.07, 0.0, -0.07)
    for _ in range(2000):
        model.step(F, Fd, 0.001)
    t = 2.0
    a = np.array([(F[0] + Fd[0]) / m, (F[1] + Fd[1]) / m, (F[2] + Fd[2]) / m - g])
    r_expected = np.array([1.0, 2.0, 3.0]) + 0.5 * a * t**2
    np.testing.assert_allclose(model.r_G, r_expected, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(model.v_G, a * t, rtol=1e-12, atol=1e-12)
