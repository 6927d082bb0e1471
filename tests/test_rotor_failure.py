"""Rotor failures: simulator physics, CA2 with a failed rotor, the detector, the mission."""

from pathlib import Path

import numpy as np
import pytest

from mavctl.core.allocator2 import AllocationStatus, ThrustAllocator
from mavctl.core.controller import FlightController
from mavctl.experiments.fault_scenarios import rotor_failure_mission
from mavctl.model.loader import load_airframe, load_gains
from mavctl.service.faults import DetectorSettings, RotorFailureDetector, thrust_from_output
from sim.plant.multirotor import Multirotor

ROOT = Path(__file__).parent.parent
AF = {
    n: load_airframe(ROOT / f"params/airframes/{n}.toml")
    for n in ("quad_x", "hexa_x", "octo_x", "x8")
}
FLIGHT = load_gains(ROOT / "params/gains/flight.toml")


# ---------------------------------------------------------------- simulator
@pytest.mark.parametrize("stuck", [0.0, 1.0])
def test_stuck_rotor_gives_its_thrust_whatever_the_command(stuck):
    af = AF["hexa_x"]
    sim = Multirotor(af, dt_s=0.001, r_G=(0, 0, 5), at_hover=True)
    sim.fail_rotor(2, "stuck", stuck)
    for cmd in (0.0, af.actuator.u_max, 100.0):
        u = [cmd] * af.nr
        sim.advance(u, 0.1)  # 10 Tw: the lag (13) has settled
        assert sim.thrusts_N[2] == pytest.approx(stuck, abs=1e-4)
        assert sim.thrusts_N[0] == pytest.approx(
            af.actuator.thrust_from_command(cmd), rel=1e-3, abs=1e-6
        )
    c = sim.rotor_outputs[2]
    assert thrust_from_output(af.actuator, c) == pytest.approx(stuck, abs=1e-6)
    assert sim.failed_rotors == {2: pytest.approx(stuck)}
    sim.restore_rotor(2)
    sim.advance([100.0] * af.nr, 0.1)
    assert sim.thrusts_N[2] == pytest.approx(af.actuator.thrust_from_command(100.0), rel=1e-3)


def test_failed_rotor_spins_down_with_the_motor_lag():
    af = AF["quad_x"]
    sim = Multirotor(af, dt_s=0.001, r_G=(0, 0, 5), at_hover=True)
    f0 = sim.thrusts_N[0]
    sim.fail_rotor(0)
    sim.advance(sim.hover_commands(), af.actuator.Tw_s)  # one time constant
    # f = kf u^2 with u = u0 e^-1
    assert sim.thrusts_N[0] == pytest.approx(f0 * np.exp(-2.0), rel=1e-6)


# ---------------------------------------------------------------- CA2
@pytest.mark.parametrize("name", ["hexa_x", "octo_x", "x8"])
def test_allocator_with_a_failed_rotor_keeps_it_at_f_and_meets_the_wrench(name):
    af = AF[name]
    alloc = ThrustAllocator(af, 0.001)
    mg = af.mass_kg * af.gravity_m_s2
    rng = np.random.default_rng(1)
    for i in range(af.nr):
        alloc.clear_failures()
        alloc.reset((mg / af.nr,) * af.nr)
        alloc.set_rotor_failed(i, 0.0)
        assert alloc.failed == {i: 0.0} and not alloc.degraded
        for _ in range(100):  # settle under the rate bound
            alloc.allocate(mg, (0.0, 0.0, 0.0))
        met = 0
        for _ in range(30):
            T = tuple(rng.uniform(-0.03, 0.03, 3) * (1, 1, 0.1))
            for _ in range(20):  # held for 20 ms: the rate bound (65) is not what limits
                f_prev = np.array(alloc.f_prev)
                res = alloc.allocate(mg, T)
                assert res.f[i] == 0.0
            f = np.array(res.f)
            assert f[i] == 0.0  # its box is [0, 0]
            others = np.delete(f, i)
            assert others.min() >= -1e-12 and others.max() <= af.actuator.f_max_N + 1e-12
            assert np.all(np.abs(f - f_prev) <= alloc.df_max + 1e-9)
            if res.status is not AllocationStatus.FALLBACK:
                met += 1
                np.testing.assert_allclose(res.achieved, (mg, *T), atol=1e-6)
            else:  # hexa: yaw one-sided at hover; roll/pitch still met
                np.testing.assert_allclose(res.achieved[1:3], T[:2], atol=1e-4)
        if name != "hexa_x":
            assert met == 30


def test_quad_with_a_failed_rotor_is_degraded_and_keeps_roll_pitch_drops_yaw():
    af = AF["quad_x"]
    alloc = ThrustAllocator(af, 0.001)
    mg = af.mass_kg * af.gravity_m_s2
    alloc.reset((mg / 4,) * 4)
    alloc.set_rotor_failed(0, 0.0)
    assert alloc.degraded
    for _ in range(200):
        res = alloc.allocate(mg, (0.0, 0.0, 0.0))
    assert res.status is AllocationStatus.FALLBACK
    assert res.f[0] == 0.0 and res.f[2] == pytest.approx(0.0, abs=1e-4)  # opposite follows
    np.testing.assert_allclose(res.achieved[:3], (mg, 0.0, 0.0), atol=1e-4)  # F, roll, pitch
    assert abs(res.achieved[3]) > 0.1  # the yaw torque is what is left: it spins
    ctl = FlightController(af, FLIGHT)
    ctl.declare_rotor_failure(1, 0.0)
    assert ctl.failed_rotors == {1: 0.0} and not ctl.flight_can_continue
    ctl.clear_rotor_failures()
    assert ctl.flight_can_continue and ctl.failed_rotors == {}


def test_nominal_allocation_unchanged_after_clearing_failures():
    af = AF["hexa_x"]
    a, b = ThrustAllocator(af, 0.001), ThrustAllocator(af, 0.001)
    a.set_rotor_failed(0, 0.0)
    a.clear_failures()
    mg = af.mass_kg * af.gravity_m_s2
    a.reset((mg / 6,) * 6)
    b.reset((mg / 6,) * 6)
    for T in ((0.0, 0.0, 0.0), (0.05, -0.02, 0.01), (0.5, 0.5, 0.2)):
        assert a.allocate(mg, T) == b.allocate(mg, T)


# ---------------------------------------------------------------- detector
def test_detector_declares_within_the_window_and_not_on_lag_transients():
    af = AF["quad_x"]
    s = DetectorSettings.for_airframe(af)
    assert s.threshold_N == pytest.approx(0.2 * af.actuator.f_max_N) and s.window_s == 0.1
    det = RotorFailureDetector(4, s, 0.001)
    sim = Multirotor(af, dt_s=0.001, r_G=(0, 0, 5), at_hover=True)
    rng = np.random.default_rng(0)
    f_cmd = list(sim.hover_thrusts())
    for k in range(1000):  # healthy rotors, commands jumping over the whole range
        if k % 50 == 0:
            f_cmd = list(rng.uniform(af.actuator.f_min_N, af.actuator.f_max_N, 4))
        actual = [thrust_from_output(af.actuator, c) for c in sim.rotor_outputs]
        assert det.update(f_cmd, actual) == {}
        sim.advance([af.actuator.command_for_thrust(f) for f in f_cmd], 0.001)
    sim.fail_rotor(3)
    t_fail = sim.t_s
    f_cmd = list(sim.hover_thrusts())
    for _ in range(300):
        actual = [thrust_from_output(af.actuator, c) for c in sim.rotor_outputs]
        new = det.update(f_cmd, actual)
        if new:
            break
        sim.advance([af.actuator.command_for_thrust(f) for f in f_cmd], 0.001)
    assert list(new) == [3] and new[3] < 0.2
    assert 0.1 <= sim.t_s - t_fail <= 0.1 + 2 * af.actuator.Tw_s  # window + the spin-down


def _reports(det, f_cmd, actual, times) -> list[dict]:
    return [det.update(f_cmd, actual, t) for t in times]


def test_detector_with_report_times_declares_as_with_the_fixed_period():
    """50 Hz reports stamped with their time: declared at the same report as the fixed-period
    rule (5 reports of 20 ms = window_s), with the same thrust."""
    af = AF["quad_x"]
    s = DetectorSettings.for_airframe(af)
    f = [0.4 * af.actuator.f_max_N] * 4
    stuck = [f[0], 0.0, f[2], f[3]]
    timed, fixed = RotorFailureDetector(4, s), RotorFailureDetector(4, s, 0.02)
    times = [k * 0.02 for k in range(60)]
    for det, ts in ((timed, times), (fixed, [None] * len(times))):
        assert all(r == {} for r in _reports(det, f, f, ts[:50]))
    got_t = _reports(timed, f, stuck, times[50:])
    got_f = _reports(fixed, f, stuck, [None] * 10)
    first = [k for k, r in enumerate(got_t) if r]
    assert first == [k for k, r in enumerate(got_f) if r] == [4]  # 5 reports: 0.1 s
    assert got_t[4] == got_f[4] == {1: 0.0}


def test_a_burst_of_stale_reports_is_not_a_window_of_evidence():
    """The reports pause, then N queued ones arrive with close timestamps (1 ms apart) all
    showing a rotor off: they span N ms of vehicle time, not N report periods, so no
    failure is declared (with the old fixed 20 ms period they would have been 0.1 s). Once
    regular reports show the rotor still off for window_s, it is declared."""
    af = AF["quad_x"]
    s = DetectorSettings.for_airframe(af)
    f = [0.4 * af.actuator.f_max_N] * 4
    stuck = [f[0], 0.0, f[2], f[3]]
    det = RotorFailureDetector(4, s)
    assert all(r == {} for r in _reports(det, f, f, [k * 0.02 for k in range(50)]))
    t_pause = 0.98 + 1.0  # a 1 s pause after the last report
    burst = [t_pause + j * 0.001 for j in range(8)]
    assert all(r == {} for r in _reports(det, f, stuck, burst))
    old = RotorFailureDetector(4, s, 0.02)  # the old rule (a fixed 20 ms), for contrast
    old.update(f, f)
    assert any(_reports(old, f, stuck, [None] * len(burst)))  # 8 reports = 0.16 s: declared
    # regular reports again: declared once the faulty run spans window_s of report time
    later = [burst[-1] + 0.02 * k for k in range(1, 10)]
    got = _reports(det, f, stuck, later)
    k = next(i for i, r in enumerate(got) if r)
    assert got[k] == {1: 0.0}
    lead = 0.001  # the run's first report stands for one interval of the burst, not the pause
    assert later[k - 1] - burst[0] + lead < s.window_s <= later[k] - burst[0] + lead + 1e-9
    assert det.update(f, stuck, later[k]) == {}  # a repeated report adds nothing


# ---------------------------------------------------------------- the HIL mission
@pytest.fixture(scope="module")
def missions():
    """Around the failure at t = 30 s: start hovering on the command at 25 s, end at 42 s
    (through the corner w2 at 40 s)."""
    return {
        name: rotor_failure_mission(AF[name], FLIGHT, 0, t_start_s=25.0, t_end_s=42.0)
        for name in ("hexa_x", "octo_x", "x8")
    }


@pytest.mark.parametrize("name", ["hexa_x", "octo_x", "x8"])
def test_mission_keeps_position_error_below_1_m_through_a_rotor_failure(missions, name):
    run = missions[name]
    assert run.detected_rotor == 0 and run.declared_thrust_N < 0.1
    assert 0.09 <= run.detection_delay_s <= 0.15
    assert run.flight_can_continue
    assert run.max_error_after_m < 1.0
    assert run.final_error_m < 0.3


def test_quad_detects_cannot_continue_and_descends():
    run = rotor_failure_mission(AF["quad_x"], FLIGHT, 0, t_start_s=25.0, t_end_s=40.0)
    assert run.detected_rotor == 0 and not run.flight_can_continue
    assert run.touchdown_time_s is not None and run.touchdown_speed_m_s is not None
