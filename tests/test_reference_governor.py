"""The reference governor of Remark 4 (mavctl.core.reference_governor) in and out of the loop."""

import math
from collections import Counter
from pathlib import Path

import numpy as np
import pytest

from mavctl.core.controller import FlightController
from mavctl.core.reference_governor import (
    GovernorSettings,
    ReferenceGovernor,
    admissible,
    force_limits,
)
from mavctl.core.state import Setpoint, VehicleState
from mavctl.experiments import scenarios
from mavctl.model.loader import load_airframe, load_gains
from sim.plant.multirotor import Multirotor

ROOT = Path(__file__).parent.parent
QUAD = load_airframe(ROOT / "params/airframes/quad_x.toml")
FLIGHT = load_gains(ROOT / "params/gains/flight.toml")
ON = GovernorSettings(enabled=True)
H = 2.0
TARGET = (10.0, 0.0, H)


def fly_step(governor, duration_s=12.0):
    """quad_x hovering at (0, 0, 2) m, the command steps 10 m along x_G at t = 0."""
    ctl = FlightController(QUAD, FLIGHT, governor=governor)
    veh = Multirotor(QUAD, dt_s=0.001, r_G=(0.0, 0.0, H), at_hover=True)
    ctl.reset(veh.hover_thrusts())
    act, dt = QUAD.actuator, ctl.attitude_period_s
    counts, r, rg, tilt = Counter(), [], [], []
    sp = Setpoint(r_G=TARGET)
    for _ in range(int(round(duration_s / dt))):
        s = veh.state()
        out = ctl.step(s, sp)
        counts[out.allocation.status.value] += 1
        r.append(s.r_G)
        if out.position_updated:
            rg.append(out.governed.r_G if out.governed is not None else sp.r_G)
        q = s.q_GB
        tilt.append(
            math.degrees(math.acos(min(1.0, q[0] ** 2 - q[1] ** 2 - q[2] ** 2 + q[3] ** 2)))
        )
        veh.advance([act.command_for_thrust(f) for f in out.f], dt)
    return counts, np.array(r), np.array(rg), np.array(tilt)


@pytest.fixture(scope="module")
def step_runs():
    return {"off": fly_step(None), "on": fly_step(ON)}


def test_governor_off_is_the_identity():
    traj = scenarios.flight_trajectory()
    base = scenarios.flight(
        QUAD, FLIGHT, duration_s=3.0, rho_F_N=0.0, rho_T_Nm=0.0, trajectory=traj
    )
    for settings in (None, GovernorSettings()):  # None and enabled=False
        ctl = FlightController(QUAD, FLIGHT, governor=settings)
        assert ctl.governor is None
        ctl2 = FlightController(QUAD, FLIGHT)
        veh = Multirotor(QUAD, dt_s=0.001)
        for _ in range(500):
            s = veh.state()
            a, b = ctl.step(s, traj.setpoint(s.t_s)), ctl2.step(s, traj.setpoint(s.t_s))
            assert a.f == b.f and a.governed is None
            veh.advance([QUAD.actuator.command_for_thrust(f) for f in a.f], 0.001)
    assert np.all(np.isfinite(base.error))


def test_gentle_command_passes_through_unchanged():
    """A 0.5 m/s segment (the HIL mission's speed) is inside the limits: RG = identity."""
    ctl = FlightController(QUAD, FLIGHT, governor=ON)
    veh = Multirotor(QUAD, dt_s=0.001, r_G=(0.0, 0.0, H), at_hover=True)
    ctl.reset(veh.hover_thrusts())
    for k in range(2000):
        s = veh.state()
        sp = Setpoint(r_G=(0.5 * s.t_s, 0.0, H), v_G=(0.5, 0.0, 0.0))
        out = ctl.step(s, sp)
        if out.position_updated and k > 0:
            assert out.governed == sp
        veh.advance([QUAD.actuator.command_for_thrust(f) for f in out.f], 0.001)


def test_governor_removes_the_fallback_of_a_10_m_step_and_still_arrives(step_runs):
    off, _, _, tilt_off = step_runs["off"]
    on, r_on, _, tilt_on = step_runs["on"]
    # without it: CA2 falls back for more than 0.5 s in total and the quad tips past 90 deg
    assert off["fallback"] > 500 and tilt_off.max() > 90.0
    # with it: at most a few isolated steps, tilt below the governor's 30 deg
    assert on["fallback"] <= 0.02 * off["fallback"]
    assert tilt_on.max() < 30.0
    assert np.linalg.norm(r_on[-1] - np.array(TARGET)) < 0.05


def test_governed_reference_is_continuous_and_never_overshoots(step_runs):
    _, _, rg, _ = step_runs["on"]
    T = 1.0 / FLIGHT.position_rate_hz
    steps = np.linalg.norm(np.diff(rg, axis=0), axis=1)
    assert steps.max() <= ON.speed_max_m_s * T + 1e-12  # continuous: bounded speed
    x = rg[:, 0]
    assert np.all(np.diff(x) >= -1e-12) and x.max() <= TARGET[0] + 1e-12  # monotone, no overshoot
    np.testing.assert_allclose(rg[:, 1:], [[0.0, H]] * len(rg), atol=1e-12)  # on the segment
    assert x[-1] == TARGET[0]


def _governor():
    return ReferenceGovernor(ON, QUAD, FLIGHT.position, 0.01, 0.001)


def _hover_state(r=(0.0, 0.0, H)):
    return VehicleState(0.0, r, (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def test_nan_command_holds_the_governed_reference():
    g = _governor()
    s = _hover_state()
    first = g.update(s, Setpoint(r_G=(1.0, 0.0, H)))
    for bad in (
        Setpoint(r_G=(math.nan, 0.0, H)),
        Setpoint(r_G=(1.0, 0.0, H), v_G=(math.inf, 0.0, 0.0)),
        Setpoint(r_G=(1.0, 0.0, H), psi_rad=math.nan),
    ):
        held = g.update(s, bad)
        assert held.r_G == first.r_G and held.v_G == (0.0, 0.0, 0.0)
        assert all(math.isfinite(c) for c in (*held.r_G, *held.a_G, held.psi_rad))
    # and through the controller: rejected, the governed setpoint stays finite
    ctl = FlightController(QUAD, FLIGHT, governor=ON)
    out = ctl.step(s, Setpoint(r_G=(math.nan, 0.0, 0.0)))
    assert out.setpoint_rejected and all(math.isfinite(c) for c in out.governed.r_G)
    assert all(math.isfinite(f) for f in out.f)


def test_kappa_drops_on_persistent_fallback_and_recovers_slowly():
    g = _governor()
    for _ in range(5):  # isolated fallbacks within the 5 ms tolerance: no effect
        g.observe(False)
    assert g.kappa == 1.0
    for _ in range(20):
        g.observe(False)
    assert g.kappa == 0.0  # 20 steps past the tolerance x 0.05
    for _ in range(1000):  # 1 s of exact allocations: half way back (recovery 2 s)
        g.observe(True)
    assert g.kappa == pytest.approx(0.5)
    # kappa = 0 freezes the reference
    g.kappa = 0.0
    g.update(_hover_state(), Setpoint(r_G=(0.0, 0.0, H)))
    out = g.update(_hover_state(), Setpoint(r_G=(5.0, 0.0, H), psi_rad=1.0))
    assert out.r_G == (0.0, 0.0, H) and out.psi_rad == 0.0


def test_heading_is_rate_limited_the_short_way():
    g = _governor()
    s = _hover_state()
    psi = [g.update(s, Setpoint(r_G=(0.0, 0.0, H), psi_rad=3.0)).psi_rad for _ in range(200)]
    d = np.diff(psi)
    assert np.all(np.abs(d) <= ON.yaw_rate_max_rad_s * 0.01 + 1e-12)
    assert psi[-1] == 3.0
    g2 = _governor()
    first = g2.update(s, Setpoint(r_G=(0.0, 0.0, H), psi_rad=-3.0)).psi_rad
    assert first < 0.0  # -3 rad is reached through negative headings


def test_force_limits_keep_a_margin_of_the_thrust_range():
    lim = force_limits(QUAD, ON)
    nr, act = QUAD.nr, QUAD.actuator
    assert lim.F_hi == pytest.approx(nr * act.f_min_N + 0.8 * nr * (act.f_max_N - act.f_min_N))
    mg = QUAD.mass_kg * QUAD.gravity_m_s2
    assert admissible((0.0, 0.0, mg), lim)
    assert not admissible((mg, 0.0, mg), lim)  # 45 deg > 30 deg
    assert not admissible((0.0, 0.0, -mg), lim)  # thrust downwards
    assert not admissible((0.0, 0.0, lim.F_hi * 1.01), lim)
    with pytest.raises(ValueError):
        GovernorSettings(eta=0.4)
