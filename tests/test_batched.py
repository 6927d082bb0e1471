"""The batched engine (mavctl.core.batched, sim.plant.batched_multirotor,
mavctl.experiments.batched_flight) against the scalar blocks it batches.

Oracles: the scalar code the service flies, vehicle by vehicle, on the same inputs:
- each law, CA1 and CA2 to 1e-12 (statuses equal) across random states, gains and
  airframes (nr = 4, 6, 8 and the coaxial X8), each vehicle with its own perturbed
  airframe and gains;
- the plant and its per-seed disturbance draws to 1e-12;
- closed-loop flights of the same seeds to 1e-6 m, CA2 statuses step by step, with the
  same summary metrics: the full flight scenario for quad_x, a shortened one for the others.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path

import numpy as np
import pytest

from mavctl.core.allocator1 import allocate_attitude
from mavctl.core.allocator2 import AllocationStatus, ThrustAllocator
from mavctl.core.attitude_controller import attitude_law
from mavctl.core.batched import allocator1 as ca1_n
from mavctl.core.batched import attitude_controller as ac_n
from mavctl.core.batched import position_controller as pc_n
from mavctl.core.batched.allocator2 import STATUSES, BatchedThrustAllocator
from mavctl.core.batched.controller import BatchedFlightController
from mavctl.core.batched.stack import stack_attitude_gains, stack_position_gains
from mavctl.core.controller import FlightController
from mavctl.core.position_controller import position_law
from mavctl.core.so3 import attitude_matrix, quat_from_euler_zyx
from mavctl.core.state import Setpoint, VehicleState
from mavctl.experiments import scenarios
from mavctl.experiments.batched_flight import flight_batch
from mavctl.model.loader import load_airframe, load_gains
from sim.plant.batched_multirotor import BatchedMultirotor, BatchedUniformDisturbance
from sim.plant.disturbances import UniformDisturbance
from sim.plant.multirotor import Multirotor

ROOT = Path(__file__).resolve().parent.parent
NAMES = ["quad_x", "quad_plus", "hexa_x", "octo_x", "x8"]
AIRFRAMES = {n: load_airframe(ROOT / f"params/airframes/{n}.toml") for n in NAMES}
FLIGHT = load_gains(ROOT / "params/gains/flight.toml")
TOL = 1e-12
N = 24


def perturbed_airframe(af, rng):
    """af with its mass, inertia, arm length, thrust coefficient and motor lag scaled
    (same geometry class: nr, spins, actuator model kept)."""
    arm = rng.uniform(0.8, 1.2)
    act = af.actuator
    act = dataclasses.replace(
        act,
        kf=act.kf * rng.uniform(0.9, 1.1),
        Tw_s=act.Tw_s * rng.uniform(0.5, 2.0),
        f_max_N=act.f_max_N * rng.uniform(0.9, 1.1),
        df_max_N_per_s=act.df_max_N_per_s * rng.uniform(0.5, 2.0),
    )
    rotors = tuple(
        dataclasses.replace(r, position_B_m=tuple(arm * c for c in r.position_B_m))
        for r in af.rotors
    )
    return dataclasses.replace(
        af,
        mass_kg=af.mass_kg * rng.uniform(0.8, 1.2),
        inertia_kg_m2=tuple(j * rng.uniform(0.7, 1.3) for j in af.inertia_kg_m2),
        actuator=act,
        rotors=rotors,
    )


def perturbed_gains(g, rng):
    """g with every law gain drawn around its value (G1, G3 in (1, 1.3), G2, G4 in (1.2, 1.8))."""
    u = lambda lo, hi: tuple(rng.uniform(lo, hi, 3))  # noqa: E731
    att = dataclasses.replace(
        g.attitude,
        L1=u(0.5, 1.5), L2=u(0.5, 1.5), G1=u(1.0, 1.3), G2=u(1.2, 1.8),
        C1=u(1.0, 3.0), C2=u(0.5, 1.5), rho_T_Nm=rng.uniform(0.05, 0.1),
        delta=rng.uniform(0.005, 0.05),
    )  # fmt: skip
    pos = dataclasses.replace(
        g.position,
        L3=u(0.5, 1.5), L4=u(0.5, 1.5), G3=u(1.0, 1.3), G4=u(1.2, 1.8),
        C3=u(1.0, 3.0), C4=u(0.5, 1.5), rho_F_N=rng.uniform(0.5, 1.5),
        delta=rng.uniform(0.1, 1.0),
    )  # fmt: skip
    g = dataclasses.replace(g, attitude=att, position=pos)
    return g.as_ntsmc() if rng.uniform() < 0.3 else g


def random_quats(rng, n, spread=math.pi):
    return np.array([quat_from_euler_zyx(*rng.uniform(-spread, spread, 3)) for _ in range(n)])


def close(a, b):
    np.testing.assert_allclose(np.asarray(a, float), np.asarray(b, float), rtol=0, atol=TOL)


# ---------------------------------------------------------------- the laws and CA1
@pytest.mark.parametrize("seed", range(3))
def test_position_law_matches_scalar(seed):
    rng = np.random.default_rng(seed)
    gains = [perturbed_gains(FLIGHT, rng).position for _ in range(N)]
    m, g = rng.uniform(0.5, 2.0, N), np.full(N, 9.81)
    r, v, rb, vb, ab = (rng.normal(scale=2.0, size=(N, 3)) for _ in range(5))
    rb[0] = r[0]  # a zero error on every axis
    out = pc_n.position_law(stack_position_gains(gains), m, g, r, v, rb, vb, ab)
    for i in range(N):
        ref = position_law(gains[i], m[i], g[i], *(tuple(x[i]) for x in (r, v, rb, vb, ab)))
        for batched, scalar in zip(out, ref, strict=True):
            close(batched[i], scalar)


def test_ca1_matches_scalar():
    rng = np.random.default_rng(4)
    F = rng.normal(scale=5.0, size=(N, 3))
    F[0] = 0.0  # free fall asked for: level
    F[1] = (3.0, 0.0, 0.0)  # horizontal along x_G: phi = 0
    psi = rng.uniform(-math.pi, math.pi, N)
    out = ca1_n.allocate_attitude(F, psi)
    for i in range(N):
        ref = allocate_attitude(tuple(F[i]), psi[i])
        close(out.Fbar[i], ref.Fbar)
        close(out.nbar_G[i], ref.nbar_G)
        close(out.Dbar[i], ref.Dbar)


@pytest.mark.parametrize("seed", range(3))
def test_attitude_law_matches_scalar_over_every_rotation(seed):
    # attitudes and commands anywhere on SO(3): the error rotation takes every branch of
    # Shepperd's method, and 180 deg (|p| = 1)
    rng = np.random.default_rng(seed)
    gains = [perturbed_gains(FLIGHT, rng).attitude for _ in range(N)]
    J = rng.uniform(0.005, 0.05, (N, 3))
    q = random_quats(rng, N)
    q[0] = (0.0, 1.0, 0.0, 0.0)  # 180 deg about x from a level command
    Dbar = np.array([attitude_matrix(tuple(x)) for x in random_quats(rng, N)])
    Dbar[0] = np.eye(3)
    w = rng.normal(scale=3.0, size=(N, 3))
    D = ac_n.attitude_matrix(q)
    out = ac_n.attitude_law(stack_attitude_gains(gains), J, D, Dbar, w)
    for i in range(N):
        close(D[i], attitude_matrix(tuple(q[i])))
        Db = tuple(map(tuple, Dbar[i]))
        ref = attitude_law(gains[i], tuple(J[i]), attitude_matrix(tuple(q[i])), Db, tuple(w[i]))
        for batched, scalar in zip(out, ref, strict=True):
            close(batched[i], scalar)


# ---------------------------------------------------------------- CA2
@pytest.mark.parametrize("name", NAMES)
def test_ca2_matches_scalar_thrusts_and_statuses(name):
    """A sequence of demands (f^- evolving): hover-like (interior), aggressive (QP or
    fallback), out of reach and non-finite, per vehicle with its own airframe."""
    rng = np.random.default_rng(7)
    afs = [perturbed_airframe(AIRFRAMES[name], rng) for _ in range(N)]
    period = 1.0 / FLIGHT.attitude_rate_hz
    batch = BatchedThrustAllocator(afs, period)
    refs = [ThrustAllocator(a, period) for a in afs]
    seen = set()
    for step in range(40):
        # a third of the vehicles ask for what a small move of f^- gives (interior), the
        # rest for wrenches of growing size (QP, fallback, out of reach)
        scale = (0.05, 0.3, 1.0, 3.0)[step % 4]
        Fbar = np.array([a.mass_kg * 9.81 for a in afs]) * rng.uniform(0.5, 1.5, N)
        T = rng.normal(scale=scale, size=(N, 3)) * np.array([0.3, 0.3, 0.05])
        near = batch.f_prev + rng.uniform(-0.3, 0.3, batch.f_prev.shape) * batch.df_max[:, None]
        wrench = np.einsum("kij,kj->ki", batch.Gamma, near)
        Fbar[::3], T[::3] = wrench[::3, 0], wrench[::3, 1:]
        if step % 10 == 9:
            T[1, 1] = np.nan
            Fbar[2] = np.inf
        out = batch.allocate(Fbar, T)
        for i in range(N):
            ref = refs[i].allocate(Fbar[i], tuple(T[i]))
            close(out.f[i], ref.f)
            close(out.achieved[i], ref.achieved)
            assert STATUSES[out.status[i]] is ref.status, (step, i)
            seen.add(ref.status)
    expected = {AllocationStatus.INTERIOR_MIN_NORM, AllocationStatus.FALLBACK}
    expected.add(AllocationStatus.INVALID_DEMAND)
    if AIRFRAMES[name].nr > 4:
        expected.add(AllocationStatus.OPTIMAL_QP)
    assert expected <= seen, seen


# ---------------------------------------------------------------- controller and plant
@pytest.mark.parametrize("name", ["quad_x", "hexa_x", "x8"])
def test_controller_matches_scalar_over_two_rates(name):
    rng = np.random.default_rng(11)
    afs = [perturbed_airframe(AIRFRAMES[name], rng) for _ in range(N)]
    gains = [perturbed_gains(FLIGHT, rng) for _ in range(N)]
    laws = ["fntsmc"] * N  # NTSMC is in the gains (as_ntsmc for some)
    batch = BatchedFlightController(afs, gains, laws)
    refs = [FlightController(a, g) for a, g in zip(afs, gains, strict=True)]
    for _step in range(25):  # position loop on steps 0, 10 and 20
        r, v, w = (rng.normal(size=(N, 3)) for _ in range(3))
        q = random_quats(rng, N, 0.6)
        sp = Setpoint(tuple(rng.normal(size=3)), tuple(rng.normal(size=3)), 0.3)
        out = batch.step(r, v, q, w, sp.r_G, sp.v_G, sp.a_G, sp.psi_rad)
        for i in range(N):
            state = VehicleState(0.0, tuple(r[i]), tuple(v[i]), tuple(q[i]), tuple(w[i]))
            ref = refs[i].step(state, sp)
            close(out.f[i], ref.f)
            close(out.attitude.Tbar_B[i], ref.attitude.Tbar_B)
            close(out.position.Fbar_G[i], ref.position.Fbar_G)
            assert STATUSES[out.allocation.status[i]] is ref.allocation.status
            assert out.position_updated == ref.position_updated


def test_baseline_laws_are_refused():
    af = AIRFRAMES["quad_x"]
    with pytest.raises(ValueError, match="fntsmc and ntsmc only.*px4"):
        BatchedFlightController([af] * 2, [FLIGHT] * 2, ["fntsmc", "px4"])


def test_disturbance_draws_match_scalar_across_blocks():
    seeds = [0, 1, 123]
    rho_F, rho_T = np.array([[0.7] * 3, [0.0] * 3, [0.1, 0.2, 0.3]]), np.full((3, 3), 0.05)
    batch = BatchedUniformDisturbance(rho_F, rho_T, [np.random.default_rng(s) for s in seeds], 1e-3)
    refs = [
        UniformDisturbance(tuple(rho_F[i]), tuple(rho_T[i]), np.random.default_rng(s), 1e-3)
        for i, s in enumerate(seeds)
    ]
    for k in list(range(0, 4400, 7)) + [9000, 100]:  # crosses blocks of 4096, then back
        t = k * 1e-3
        batch.select(t)
        for i, ref in enumerate(refs):
            assert tuple(batch.force_G[i]) == ref.force_G(t)
            assert tuple(batch.torque_B[i]) == ref.torque_B(t)


@pytest.mark.parametrize("name", NAMES)
def test_plant_matches_scalar_in_flight_and_on_the_ground(name):
    rng = np.random.default_rng(3)
    n = 6
    afs = [perturbed_airframe(AIRFRAMES[name], rng) for _ in range(n)]
    r0 = np.zeros((n, 3))
    r0[::2, 2] = 0.2  # half in the air (they fall, touch down, lift off), half resting
    dt = 0.0005
    dist = BatchedUniformDisturbance(0.7, 0.05, [np.random.default_rng(s) for s in range(n)], 1e-3)
    batch = BatchedMultirotor(afs, dt_s=dt, r_G=r0, disturbance=dist)
    refs = [
        Multirotor(a, dt_s=dt, r_G=tuple(r0[i]),
                   disturbance=UniformDisturbance(0.7, 0.05, np.random.default_rng(i), 1e-3))
        for i, a in enumerate(afs)
    ]  # fmt: skip
    landings = 0
    for step in range(300):
        hover = np.array([[math.sqrt(a.mass_kg * 9.81 / a.nr / a.actuator.kf)] * a.nr for a in afs])
        level = 0.6 if step < 120 else 1.15
        ubar = hover * level * rng.uniform(0.95, 1.05, hover.shape)
        batch.advance(ubar, 1e-3)
        for i, ref in enumerate(refs):
            ref.advance(list(ubar[i]), 1e-3)
            s = ref.state()
            r, v, q, w = (x[i] for x in batch.state())
            close(np.concatenate([r, v, q, w]), (*s.r_G, *s.v_G, *s.q_GB, *s.Omega_B))
            close(batch.rotor_states[i], ref.rotor_states)
            assert batch.landed[i] == ref.landed
            landings += ref.landed
    assert landings > 0 and not batch.landed.all()


# ---------------------------------------------------------------- closed loop
def assert_same_summary(got: dict, expected: dict, rel: float) -> None:
    """Same keys; numbers to rel, everything else (names, counts, None) equal."""
    assert got.keys() == expected.keys()
    for key, value in expected.items():
        if isinstance(value, float) and not isinstance(value, bool):
            assert got[key] == pytest.approx(value, rel=rel, abs=1e-15), key
        else:
            assert got[key] == value, key


def _compare_flights(results, afs, gains, laws, seeds, monkeypatch, **kw):
    """Each batched run against scenarios.flight of the same inputs, CA2 statuses step by
    step (the scalar allocator's allocate is recorded; the batch never calls it)."""
    allocate = ThrustAllocator.allocate
    for res, af, g, law, seed in zip(results, afs, gains, laws, seeds, strict=True):
        statuses = []

        def recorded(self, Fbar, Tbar_B, _log=statuses):
            out = allocate(self, Fbar, Tbar_B)
            _log.append(out.status)
            return out

        monkeypatch.setattr(ThrustAllocator, "allocate", recorded)
        ref = scenarios.flight(af, g, law, seed, **kw)
        monkeypatch.setattr(ThrustAllocator, "allocate", allocate)
        assert [STATUSES[c] for c in res.extra["ca2_status"]] == statuses
        assert AllocationStatus.FALLBACK in statuses
        assert np.abs(res.error - ref.error).max() <= 1e-6
        assert np.abs(res.extra["thrust"] - ref.extra["thrust"]).max() <= 1e-6
        assert np.abs(res.extra["attitude_error"] - ref.extra["attitude_error"]).max() <= 1e-6
        np.testing.assert_array_equal(res.t, ref.t)
        assert res.allocation_counts == ref.allocation_counts
        summary, expected = res.summary(), ref.summary()
        assert_same_summary({k: summary[k] for k in expected}, expected, 1e-9)
        f = ref.extra["thrust"]
        assert summary["energy_N2s"] == pytest.approx(float((f * f).sum()) * 1e-3, rel=1e-12)


def test_full_flight_quad_x_matches_scalar_step_by_step(monkeypatch):
    """The whole flight scenario (36 s), FNTSMC and NTSMC."""
    af = AIRFRAMES["quad_x"]
    seeds, laws = [0, 1], ["fntsmc", "ntsmc"]
    results = flight_batch(af, FLIGHT, laws, seeds)
    assert results[0].t[-1] == pytest.approx(scenarios.flight_trajectory().end_time_s, abs=1e-3)
    _compare_flights(results, [af] * 2, [FLIGHT] * 2, laws, seeds, monkeypatch)


def test_running_metrics_equal_the_histories():
    af = AIRFRAMES["quad_x"]
    seeds, laws, rho_F = [0, 1, 2], ["fntsmc", "ntsmc", "fntsmc"], [0.7, 0.7, 0.3]
    results = flight_batch(af, FLIGHT, laws, seeds, duration_s=3.0, rho_F_N=rho_F)
    running = flight_batch(af, FLIGHT, laws, seeds, duration_s=3.0, rho_F_N=rho_F, record=False)
    for res, run in zip(results, running, strict=True):
        assert_same_summary(run.summary(), res.summary(), 1e-12)
        assert run.extra["peak_tilt_deg"] == pytest.approx(
            math.degrees(res.extra["tilt_rad"].max()), rel=1e-12
        )
        assert run.error.shape == (0, 3)
    ref = scenarios.flight(af, FLIGHT, "fntsmc", 2, duration_s=3.0, rho_F_N=0.3)
    assert np.abs(results[2].error - ref.error).max() <= 1e-6


@pytest.mark.parametrize("name", ["quad_plus", "hexa_x", "octo_x", "x8"])
def test_short_flight_matches_scalar_with_per_run_airframes_and_gains(name, monkeypatch):
    """3 s (the take-off), each run with its own airframe, gains and law."""
    rng = np.random.default_rng(5)
    afs = [AIRFRAMES[name]] + [perturbed_airframe(AIRFRAMES[name], rng) for _ in range(2)]
    stiffer = dataclasses.replace(
        FLIGHT, attitude=dataclasses.replace(FLIGHT.attitude, C1=(2.5, 2.5, 2.0), delta=0.02)
    )
    gains = [FLIGHT, FLIGHT, stiffer]
    laws, seeds = ["fntsmc", "ntsmc", "fntsmc"], [0, 7, 8]
    results = flight_batch(afs, gains, laws, seeds, duration_s=3.0)
    _compare_flights(results, afs, gains, laws, seeds, monkeypatch, duration_s=3.0)


def test_plant_airframes_fly_the_perturbed_vehicle_with_the_nominal_controller():
    """Parametric uncertainty: the controller keeps the nominal airframe (and its thrust
    to command map), the plant flies the perturbed one; against the same scalar loop."""
    rng = np.random.default_rng(9)
    nominal = AIRFRAMES["hexa_x"]
    plants = [perturbed_airframe(nominal, rng) for _ in range(2)]
    seeds, duration = [3, 4], 2.0
    results = flight_batch(nominal, FLIGHT, "fntsmc", seeds, duration_s=duration,
                           plant_airframes=plants)  # fmt: skip
    traj = scenarios.flight_trajectory()
    for res, plant, seed in zip(results, plants, seeds, strict=True):
        ctl = FlightController(nominal, FLIGHT)
        dist = UniformDisturbance(0.7, 0.05, np.random.default_rng(seed), hold_s=1e-3)
        vehicle = Multirotor(plant, dt_s=1e-3, disturbance=dist)
        errors = []
        for _ in range(int(round(duration / 1e-3)) + 1):
            state = vehicle.state()
            out = ctl.step(state, traj.setpoint(state.t_s))
            errors.append(out.position.rt)
            vehicle.advance([nominal.actuator.command_for_thrust(f) for f in out.f], 1e-3)
        assert np.abs(res.error - np.array(errors)).max() <= 1e-6
        assert np.abs(res.error[-1]).max() > 0.0
