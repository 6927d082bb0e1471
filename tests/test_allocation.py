"""CA1 (55)-(58), Gamma (18) and CA2 (62)-(65) against independent constructions."""

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from mavctl.core import so3
from mavctl.core.allocator1 import allocate_attitude
from mavctl.core.allocator2 import AllocationStatus, ThrustAllocator
from mavctl.core.controller import FlightController
from mavctl.core.effectiveness import gamma_matrix
from mavctl.core.state import Setpoint, VehicleState
from mavctl.model.loader import load_airframe, load_gains, resolve_params_path

AIRFRAMES = sorted((Path(__file__).parent.parent / "params" / "airframes").glob("*.toml"))
MULTI = {p.stem: load_airframe(p) for p in AIRFRAMES}


# ---------------------------------------------------------------- CA1
@pytest.mark.parametrize("seed", range(20))
def test_ca1_gives_a_rotation_whose_third_row_is_nbar(seed):
    rng = np.random.default_rng(seed)
    F = rng.normal(size=3) * 5 + np.array([0, 0, 3])
    psi = rng.uniform(-math.pi, math.pi)
    cmd = allocate_attitude(tuple(F), psi)
    D = np.array(cmd.Dbar)
    np.testing.assert_allclose(D @ D.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(D) == pytest.approx(1.0)
    np.testing.assert_allclose(D[2], F / np.linalg.norm(F), atol=1e-12)
    assert cmd.Fbar == pytest.approx(np.linalg.norm(F))


@pytest.mark.parametrize("psi", [0.0, 0.5, math.pi / 2, -2.0, 3.0])
def test_ca1_heading_is_honoured(psi):
    # level command: the body x axis (first row of D) points at psi from x_G towards y_G
    D = np.array(allocate_attitude((0.0, 0.0, 7.0), psi).Dbar)
    assert math.atan2(D[0, 1], D[0, 0]) == pytest.approx(math.atan2(math.sin(psi), math.cos(psi)))
    # tilted command: psi is a rotation about nbar of the psi = 0 command
    F = (1.0, -2.0, 6.0)
    D0 = np.array(allocate_attitude(F, 0.0).Dbar)
    Dp = np.array(allocate_attitude(F, psi).Dbar)
    Rz = np.array(
        [[math.cos(psi), math.sin(psi), 0], [-math.sin(psi), math.cos(psi), 0], [0, 0, 1]]
    )
    np.testing.assert_allclose(Dp, Rz @ D0, atol=1e-12)


def test_ca1_zero_force_keeps_level():
    cmd = allocate_attitude((0.0, 0.0, 0.0), 0.3)
    assert cmd.nbar_G == (0.0, 0.0, 1.0) and cmd.Fbar == 0.0


# ---------------------------------------------------------------- Gamma (18)
@pytest.mark.parametrize("path", AIRFRAMES, ids=lambda p: p.stem)
def test_gamma_equals_independent_construction(path):
    raw = tomllib.loads(path.read_text())
    k = raw["actuator"]["ktau"] / raw["actuator"]["kf"]
    cols = []
    for r in raw["rotors"]:
        a = np.array(r["position_m"], float)
        moment = np.cross(a, [0, 0, 1.0])  # a_i x (f e3) per unit thrust
        reaction = k if r["spin"] == "cw" else -k  # cw rotor pushes the airframe ccw (+z)
        cols.append([1.0, moment[0], moment[1], reaction])
    np.testing.assert_allclose(gamma_matrix(MULTI[path.stem]), np.array(cols).T, atol=1e-15)


def test_gamma_last_row_is_papers_alternating_k_for_paper_numbering():
    af = MULTI["quad_x"]
    k = af.actuator.k
    np.testing.assert_allclose(gamma_matrix(af)[3], [k, -k, k, -k])


# ---------------------------------------------------------------- CA2
def independent_qp(G, tau, lb, ub, x0):
    """The same QP solved by SciPy's SLSQP, an active-set method unrelated to PIQP."""
    from scipy.optimize import minimize

    res = minimize(
        lambda f: f @ f,
        x0,
        jac=lambda f: 2 * f,
        method="SLSQP",
        bounds=list(zip(lb, ub, strict=True)),
        constraints=[{"type": "eq", "fun": lambda f: G @ f - tau, "jac": lambda f: G}],
        options={"ftol": 1e-14, "maxiter": 500},
    )
    assert res.success, res.message
    return res.x


@pytest.mark.parametrize("name", ["quad_x", "quad_plus", "hexa_x", "octo_x", "x8"])
def test_ca2_random_feasible_problems_are_solved_optimally(name):
    af = MULTI[name]
    act = af.actuator
    rng = np.random.default_rng(7)
    alloc = ThrustAllocator(af, 0.001)
    G = gamma_matrix(af)
    statuses = set()
    for _ in range(200):
        f_prev = rng.uniform(act.f_min_N, act.f_max_N, af.nr)
        lb = np.maximum(act.f_min_N, f_prev - alloc.df_max)
        ub = np.minimum(act.f_max_N, f_prev + alloc.df_max)
        # a reachable demand, often near the bounds so that they bind
        f_true = rng.uniform(lb, ub)
        tau = G @ f_true
        alloc.reset(tuple(f_prev))
        res = alloc.allocate(float(tau[0]), tuple(tau[1:]))
        f = np.array(res.f)
        statuses.add(res.status)
        assert res.status in (AllocationStatus.INTERIOR_MIN_NORM, AllocationStatus.OPTIMAL_QP)
        assert np.all(f >= lb - 1e-12) and np.all(f <= ub + 1e-12)
        np.testing.assert_allclose(G @ f, tau, atol=1e-6)
        np.testing.assert_allclose(res.achieved, G @ f, atol=1e-12)
        assert f @ f <= f_true @ f_true + 1e-6  # no worse than a known feasible point
        f_ref = independent_qp(G, tau, lb, ub, f_true)
        assert f @ f == pytest.approx(f_ref @ f_ref, abs=1e-6)
        np.testing.assert_allclose(f, f_ref, atol=1e-3)  # unique optimum (strictly convex)
        if af.nr == 4:
            np.testing.assert_allclose(f, np.linalg.solve(G, tau), atol=1e-9)  # exact inverse
    if af.nr > 4:
        assert AllocationStatus.OPTIMAL_QP in statuses  # bounds did bind in some problems


@pytest.mark.parametrize("name", ["quad_x", "hexa_x", "octo_x", "x8"])
def test_ca2_min_norm_solution_at_hover(name):
    af = MULTI[name]
    alloc = ThrustAllocator(af, 0.001)
    W = af.mass_kg * af.gravity_m_s2
    alloc.reset((W / af.nr,) * af.nr)
    res = alloc.allocate(W, (0.0, 0.0, 0.0))
    assert res.status is AllocationStatus.INTERIOR_MIN_NORM
    np.testing.assert_allclose(res.f, W / af.nr, rtol=1e-12)


@pytest.mark.parametrize("name", ["quad_x", "hexa_x", "octo_x", "x8"])
@pytest.mark.parametrize(
    "demand",
    [(100.0, 0.05, -0.05, 0.0), (3.0, 0.0, 0.0, 2.0), (8.0, 5.0, 5.0, 1.0), (-10.0, 0.0, 0.0, 0.0)],
)
def test_ca2_infeasible_demand_falls_back_finite_bounded_and_reported(name, demand):
    af = MULTI[name]
    act = af.actuator
    alloc = ThrustAllocator(af, 0.001)
    W = af.mass_kg * af.gravity_m_s2
    alloc.reset((W / af.nr,) * af.nr)
    lb = np.maximum(act.f_min_N, np.array(alloc.f_prev) - alloc.df_max)
    ub = np.minimum(act.f_max_N, np.array(alloc.f_prev) + alloc.df_max)
    res = alloc.allocate(demand[0], demand[1:])
    f = np.array(res.f)
    assert res.status is AllocationStatus.FALLBACK
    assert np.all(np.isfinite(f)) and np.all(f >= lb - 1e-12) and np.all(f <= ub + 1e-12)
    G = gamma_matrix(af)
    np.testing.assert_allclose(res.achieved, G @ f, atol=1e-12)  # reported = Gamma f
    ref = lexicographic_reference(G, np.array(demand), lb, ub)
    if ref is not None:  # roll/pitch attainable: priorities met as the LPs say
        assert res.achieved[1:3] == pytest.approx(demand[1:3], abs=1e-6)  # [N m]
        assert res.achieved[3] == pytest.approx(ref[3], abs=1e-5)  # [N m]
        assert res.achieved[0] == pytest.approx(ref[0], abs=2e-3)  # [N]
    else:  # (8, 5, 5, 1): roll/pitch out of reach; the closest attainable is given, the
        # projection of the demand on that set (box-bounded least squares, SciPy), up to
        # the stages' 1e-6 regularisation
        from scipy.optimize import lsq_linear

        assert demand == (8.0, 5.0, 5.0, 1.0)
        ls = lsq_linear(G[1:3], np.array(demand[1:3]), bounds=(lb, ub), tol=1e-12)
        assert res.achieved[1:3] == pytest.approx(tuple(G[1:3] @ ls.x), abs=1e-5)  # [N m]


def lexicographic_reference(G, tau, lb, ub, order=((1, 2), (3,), (0,))):
    """The fallback's wrench by SciPy's HiGHS LPs, independent of CA2's code: the first
    rows at the demand (None if that is not attainable in the box), then each later row
    clipped to the interval [min, max] of Gamma_j f attainable with the earlier rows fixed."""
    from scipy.optimize import linprog

    bounds = list(zip(lb, ub, strict=True))
    first = list(order[0])
    fixed = dict(zip(first, np.asarray(tau)[first], strict=True))
    lp = linprog(np.zeros(G.shape[1]), A_eq=G[first], b_eq=tau[first], bounds=bounds)
    if lp.status != 0:
        return None
    for (j,) in order[1:]:
        rows = list(fixed)
        A, b = G[rows], np.array([fixed[r] for r in rows])
        lo = linprog(G[j], A_eq=A, b_eq=b, bounds=bounds).fun
        hi = -linprog(-G[j], A_eq=A, b_eq=b, bounds=bounds).fun
        fixed[j] = min(max(tau[j], lo), hi)
    return np.array([fixed[r] for r in range(4)])


@pytest.mark.parametrize("name", ["quad_x", "hexa_x", "octo_x", "x8"])
def test_ca2_fallback_keeps_roll_pitch_before_yaw_before_thrust(name):
    """Only the range (64) binds (rate bound wide): with a thrust beyond reach the torques
    are met exactly and the thrust is the largest attainable with them; with a yaw beyond
    reach roll/pitch are met, the yaw is the largest attainable at that roll/pitch and the
    thrust then the closest to the demand (values from independent LPs)."""
    af = MULTI[name]
    alloc = ThrustAllocator(af, 1.0)
    act = af.actuator
    G = gamma_matrix(af)
    lb, ub = np.full(af.nr, act.f_min_N), np.full(af.nr, act.f_max_N)
    hover = af.mass_kg * af.gravity_m_s2
    for tau in ([af.nr * act.f_max_N * 1.2, 0.1, -0.05, 0.0], [hover, 0.2, 0.0, 5.0]):
        tau = np.array(tau)
        alloc.reset()
        res = alloc.allocate(tau[0], tuple(tau[1:]))
        assert res.status is AllocationStatus.FALLBACK
        np.testing.assert_allclose(res.achieved, G @ np.array(res.f), atol=1e-12)
        ref = lexicographic_reference(G, tau, lb, ub)
        assert res.achieved[1:3] == pytest.approx(tuple(tau[1:3]), abs=1e-6)  # 1st: [N m]
        assert res.achieved[3] == pytest.approx(ref[3], abs=1e-5)  # 2nd: yaw [N m]
        assert res.achieved[0] == pytest.approx(ref[0], abs=2e-3)  # 3rd: thrust [N]
        # and the demand really was out of reach in the row that gave way
        assert max(abs(ref - tau)) > 0.1
    # the second demand: yaw is what gave way (well short of 5 N m), thrust then met
    assert 0.05 < res.achieved[3] < 4.0


def test_ca2_nan_demand_holds_previous_thrusts():
    af = MULTI["quad_x"]
    alloc = ThrustAllocator(af, 0.001)
    alloc.reset((1.7,) * 4)
    res = alloc.allocate(float("nan"), (0.0, 0.0, 0.0))
    assert res.status is AllocationStatus.INVALID_DEMAND
    assert res.f == (1.7,) * 4


@pytest.mark.parametrize("name", ["quad_x", "quad_plus", "quanser_hover"])
def test_quad_closed_form_fallback_is_the_lexicographic_optimum_of_the_piqp_stages(name):
    """nr = 4: when the roll/pitch demand is reachable, the closed-form fallback gives it
    exactly, then a yaw and a thrust at least as close to the demand as the PIQP stages
    (which carry a 1e-6 regularisation), inside the box."""
    af = load_airframe(Path(__file__).parent.parent / "params" / "airframes" / f"{name}.toml")
    act = af.actuator
    fast, piqp_only = ThrustAllocator(af, 0.001), ThrustAllocator(af, 0.001)
    piqp_only._quad = None
    rng = np.random.default_rng(3)
    hover = af.mass_kg * af.gravity_m_s2
    used = 0
    for _ in range(4000):
        f_prev = tuple(rng.uniform(act.f_min_N, act.f_max_N, 4))
        tau = (rng.uniform(0.3, 1.5) * hover, *rng.normal(0.0, 0.05, 2), rng.normal(0.0, 0.3))
        lb = [max(act.f_min_N, x - fast.df_max) for x in f_prev]
        ub = [min(act.f_max_N, x + fast.df_max) for x in f_prev]
        if fast._fallback_quad(tau, lb, ub) is None:
            continue
        fast.reset(f_prev)
        piqp_only.reset(f_prev)
        a, b = fast.allocate(tau[0], tau[1:]), piqp_only.allocate(tau[0], tau[1:])
        if a.status is not AllocationStatus.FALLBACK:
            continue
        used += 1
        assert all(lo - 1e-12 <= x <= hi + 1e-12 for x, lo, hi in zip(a.f, lb, ub, strict=True))
        assert a.achieved[1:3] == pytest.approx(tau[1:3], abs=1e-9)  # roll/pitch kept
        # the PIQP stages keep earlier rows within 1e-6 (not exactly) and regularise by
        # 1e-6 |f|^2, so they can trade a little roll/pitch for yaw and a little yaw for
        # thrust (dF/dTz = 1/k, about 40 N per N m): equal up to that
        yaw_a, yaw_b = abs(a.achieved[3] - tau[3]), abs(b.achieved[3] - tau[3])
        assert yaw_a <= yaw_b + 1e-4  # [N m]
        if abs(yaw_a - yaw_b) < 1e-4:
            assert abs(a.achieved[0] - tau[0]) <= abs(b.achieved[0] - tau[0]) + 5e-3  # [N]
        assert max(abs(x - y) for x, y in zip(a.f, b.f, strict=True)) < 0.01  # [N]
    assert used >= 5  # the case was exercised (hundreds on the Table I quads)


def box_of(alloc: ThrustAllocator, f_prev) -> tuple[np.ndarray, np.ndarray]:
    lb = np.maximum(alloc.f_min, np.asarray(f_prev) - alloc.df_max)
    ub = np.minimum(alloc.f_max, np.asarray(f_prev) + alloc.df_max)
    return lb, ub


@pytest.mark.parametrize("name", ["hexa_x", "octo_x", "x8"])
def test_attainable_set_decides_qp_feasibility_like_an_lp(name):
    """The zonotope test {Gamma f : lb <= f <= ub} agrees with SciPy's HiGHS LP (find f
    in the box with Gamma f = taubar) on demands inside, outside and near the boundary."""
    from scipy.optimize import linprog

    af = MULTI[name]
    alloc = ThrustAllocator(af, 0.001)
    full = alloc._attainable[-1][1]
    G = gamma_matrix(af)
    rng = np.random.default_rng(11)
    seen = {True: 0, False: 0}
    for _ in range(300):
        f_prev = rng.uniform(af.actuator.f_min_N, af.actuator.f_max_N, af.nr)
        lb, ub = box_of(alloc, f_prev)
        centre = G @ (0.5 * (lb + ub))
        corner = np.where(rng.random(af.nr) < 0.5, lb, ub)  # a vertex of the box
        tau = centre + rng.uniform(0.4, 1.3) * (G @ corner - centre)
        z = np.concatenate([tau, lb, ub])
        margin = (full.H @ z).max()
        if abs(margin) < 1e-7:
            continue  # on the boundary: either answer is right
        lp = linprog(np.zeros(af.nr), A_eq=G, b_eq=tau, bounds=list(zip(lb, ub, strict=True)))
        assert lp.status in (0, 2)
        assert full.contains(z, 1e-9) == (lp.status == 0)
        seen[lp.status == 0] += 1
    assert min(seen.values()) >= 30  # both answers were exercised


@pytest.mark.parametrize("name", ["hexa_x", "octo_x", "x8"])
def test_closed_form_fallback_is_the_lexicographic_optimum_of_the_piqp_stages(name):
    """nr > 4: on an infeasible demand whose roll/pitch are attainable, the fallback through
    the attainable sets meets roll/pitch exactly, then a yaw and a thrust at least as
    close to the demand as the PIQP stages (which carry a 1e-6 regularisation), and its
    thrusts are the stages' up to that; both inside the box."""
    af = MULTI[name]
    fast, stages = ThrustAllocator(af, 0.001), ThrustAllocator(af, 0.001)
    rng = np.random.default_rng(5)
    hover = af.mass_kg * af.gravity_m_s2
    used = 0
    for _ in range(1500):
        f_prev = rng.uniform(af.actuator.f_min_N, af.actuator.f_max_N, af.nr)
        tau = np.array(
            [rng.uniform(0.3, 1.5) * hover, *rng.normal(0.0, 0.05, 2), rng.normal(0.0, 0.1)]
        )
        fast.reset(tuple(f_prev))
        a = fast.allocate(tau[0], tuple(tau[1:]))
        if a.status is not AllocationStatus.FALLBACK:
            continue
        lb, ub = box_of(fast, f_prev)
        z = np.concatenate([tau, lb, ub])
        if not fast._attainable[0][1].contains(z, 1e-9):
            continue  # roll/pitch out of reach: the PIQP stages run in both
        stages.reset(tuple(f_prev))
        stages._lb[:], stages._ub[:] = lb, ub
        f_star = np.clip(np.linalg.pinv(stages.Gamma) @ tau, lb, ub)
        fb = np.array(stages._fallback_stages(tau, f_star)[0])
        achieved_b = stages.Gamma @ fb
        used += 1
        f = np.array(a.f)
        assert np.all(f >= lb - 1e-12) and np.all(f <= ub + 1e-12)
        assert a.achieved[1:3] == pytest.approx(tuple(tau[1:3]), abs=1e-7)  # roll/pitch
        yaw_a, yaw_b = abs(a.achieved[3] - tau[3]), abs(achieved_b[3] - tau[3])
        assert yaw_a <= yaw_b + 1e-4  # [N m]
        if abs(yaw_a - yaw_b) < 1e-5:
            assert abs(a.achieved[0] - tau[0]) <= abs(achieved_b[0] - tau[0]) + 5e-3  # [N]
        # up to that regularisation the stages pick other thrusts for nearly the same
        # wrench (seen: 0.014 N); ours are the minimum-norm ones for their wrench (SLSQP)
        assert np.max(np.abs(f - fb)) < 0.02  # [N]
        if used % 10 == 1:
            f_ref = independent_qp(stages.Gamma, np.array(a.achieved), lb, ub, fb)
            assert f @ f <= f_ref @ f_ref + 1e-6
    assert used >= 50


# ---------------------------------------------------------------- CA2 solver failure
def _in_box(f, lb, ub) -> bool:
    f = np.asarray(f)
    return bool(np.all(np.isfinite(f)) and np.all(f >= lb - 1e-12) and np.all(f <= ub + 1e-12))


@pytest.mark.parametrize("name", ["hexa_x", "octo_x", "x8"])
def test_ca2_feasible_qp_whose_solve_fails_is_solver_failed(name):
    """A feasible QP with active bounds (OPTIMAL_QP with PIQP's defaults) whose PIQP solve
    stops at an iteration cap of 1: SOLVER_FAILED, never OPTIMAL_QP or FALLBACK, with
    finite thrusts inside the box and the achieved wrench Gamma f reported."""
    af = MULTI[name]
    act = af.actuator
    G = gamma_matrix(af)
    normal, capped = ThrustAllocator(af, 0.001), ThrustAllocator(af, 0.001, max_iter=1)
    rng = np.random.default_rng(7)
    seen = 0
    for _ in range(200):
        f_prev = rng.uniform(act.f_min_N, act.f_max_N, af.nr)
        lb, ub = box_of(normal, f_prev)
        tau = G @ rng.uniform(lb, ub)
        normal.reset(tuple(f_prev))
        if normal.allocate(tau[0], tuple(tau[1:])).status is not AllocationStatus.OPTIMAL_QP:
            continue
        seen += 1
        capped.reset(tuple(f_prev))
        res = capped.allocate(tau[0], tuple(tau[1:]))
        assert res.status is AllocationStatus.SOLVER_FAILED
        assert _in_box(res.f, lb, ub)
        np.testing.assert_allclose(res.achieved, G @ np.array(res.f), atol=1e-12)
        # documented answer: the stages' chain stops at stage 1, leaving f* clipped
        f_star = np.clip(np.linalg.pinv(G) @ tau, lb, ub)
        np.testing.assert_allclose(res.f, f_star, atol=1e-12)
    assert seen >= 20


@pytest.mark.parametrize("name", ["quad_x", "hexa_x"])
def test_ca2_failed_fallback_stage_is_solver_failed(name):
    """Roll/pitch out of reach (the PIQP stages run): a stage that does not solve makes
    the status SOLVER_FAILED (not a silent FALLBACK), thrusts finite and in the box."""
    af = MULTI[name]
    capped, normal = ThrustAllocator(af, 0.001, max_iter=1), ThrustAllocator(af, 0.001)
    W = af.mass_kg * af.gravity_m_s2
    for alloc in (normal, capped):
        alloc.reset((W / af.nr,) * af.nr)
    lb, ub = box_of(capped, capped.f_prev)
    assert normal.allocate(8.0, (5.0, 5.0, 1.0)).status is AllocationStatus.FALLBACK
    res = capped.allocate(8.0, (5.0, 5.0, 1.0))
    assert res.status is AllocationStatus.SOLVER_FAILED
    assert _in_box(res.f, lb, ub)
    # the next step starts from these thrusts (the rate bound is kept across a failure)
    assert capped.f_prev == res.f


def test_ca2_max_iter_must_be_positive():
    with pytest.raises(ValueError, match="max_iter"):
        ThrustAllocator(MULTI["hexa_x"], 0.001, max_iter=0)


# ---------------------------------------------------------------- CA2 reset with failures
@pytest.mark.parametrize("name", ["quad_x", "hexa_x"])
def test_reset_keeps_healthy_rotors_below_fmin_during_a_failure(name):
    """With rotor 0 failed at 0 N the healthy rotors may be commanded down to
    failure_f_min_N = 0 < fmin; reset(f_prev) with the current commands must not lift
    them back to fmin (that would move the rate box (65) of the next step)."""
    af = MULTI[name]
    period = 0.0005  # dfmax below fmin, so a lifted f^- would change the next box
    alloc, twin = ThrustAllocator(af, period), ThrustAllocator(af, period)
    W = af.mass_kg * af.gravity_m_s2
    for a in (alloc, twin):
        a.reset((W / af.nr,) * af.nr)
        a.set_rotor_failed(0, 0.0)
        for _ in range(400):
            a.allocate(W, (0.0, 0.0, 0.0))
    f = alloc.f_prev
    assert min(f[1:]) < af.actuator.f_min_N - 0.05  # a healthy rotor went below fmin
    alloc.reset(f)
    assert alloc.f_prev == f
    assert alloc.allocate(W, (0.01, 0.0, 0.0)) == twin.allocate(W, (0.01, 0.0, 0.0))
    # the failed rotor's f^- is its declared thrust, whatever is passed
    alloc.reset((1.0,) * af.nr)
    assert alloc.f_prev[0] == 0.0 and alloc.f_prev[1:] == (1.0,) * (af.nr - 1)


# ---------------------------------------------------------------- headings
@pytest.mark.parametrize("seed", range(10))
def test_heading_of_is_ca1s_euler_123_psi(seed):
    """heading_of(q) is the psi of (58): for q built from (phi, theta, psi) it returns psi,
    and CA1 with that psi and q's own thrust direction gives back q's attitude matrix."""
    rng = np.random.default_rng(seed)
    phi, theta = rng.uniform(-0.6, 0.6, 2)
    psi = rng.uniform(-math.pi, math.pi)
    q = so3.quat_from_euler123(phi, theta, psi)
    assert so3.heading_of(q) == pytest.approx(psi, abs=1e-12)
    D = np.array(so3.attitude_matrix(q))
    np.testing.assert_allclose(
        allocate_attitude(tuple(D[2]), so3.heading_of(q)).Dbar, D, atol=1e-12
    )


def test_heading_of_differs_from_zyx_yaw_when_tilted():
    q = so3.quat_from_euler123(0.5, -0.4, 1.0)
    assert abs(so3.euler_zyx_from_quat(q)[2] - so3.heading_of(q)) > 0.05  # [rad]
    level = so3.quat_from_euler123(0.0, 0.0, 1.0)
    assert so3.euler_zyx_from_quat(level)[2] == pytest.approx(so3.heading_of(level), abs=1e-15)
    # and the ZYX pair round-trips
    angles = (0.3, -0.2, 2.5)
    assert so3.euler_zyx_from_quat(so3.quat_from_euler_zyx(*angles)) == pytest.approx(angles)


def test_degraded_quad_heading_is_the_vehicles_123_psi():
    """Quad with a failed rotor (yaw lost): CA1's heading command follows the vehicle's
    own Euler 1-2-3 psi (not its ZYX yaw), so the attitude command keeps its heading."""
    af = MULTI["quad_x"]
    gains = load_gains(resolve_params_path("flight", "gains"))
    ctl = FlightController(af, gains)
    ctl.declare_rotor_failure(0, 0.0)
    assert not ctl.flight_can_continue
    q = so3.quat_from_euler123(0.5, -0.4, 1.0)
    state = VehicleState(0.0, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), q, (0.0, 0.0, 0.0))
    out = ctl.step(state, Setpoint(r_G=(0.0, 0.0, 1.0), psi_rad=-2.0))
    assert out.attitude_command.psi == pytest.approx(1.0, abs=1e-12)
    assert abs(so3.euler_zyx_from_quat(q)[2] - 1.0) > 0.05  # the two conventions differ here


@pytest.mark.parametrize("name", ["quad_x", "hexa_x"])
def test_fallback_far_beyond_reach_is_solved_in_the_demands_direction(name):
    """A demand of 1e75 N m (a fuzzed state asked for it) is still a fallback, not a solver
    failure: the stages see it scaled to within PIQP's numbers, in the same direction, and
    give the thrusts of a demand in that direction at 1e4 times the reach."""
    af = MULTI[name]
    mg = af.mass_kg * af.gravity_m_s2
    T_huge = (-4.0e59, 2.3e75, 1.7e75)
    T_far = tuple(1e4 * t / 2.3e75 for t in T_huge)  # the same direction, 1e4 N m
    results = []
    for T in (T_huge, T_far):
        alloc = ThrustAllocator(af, 0.001)
        alloc.reset((mg / af.nr,) * af.nr)
        results.append(alloc.allocate(mg, T))
    huge, far = results
    assert huge.status is AllocationStatus.FALLBACK
    f = np.array(huge.f)
    assert np.all(np.isfinite(f))
    assert np.all(f >= alloc.f_min - 1e-12) and np.all(f <= alloc.f_max + 1e-12)
    np.testing.assert_allclose(huge.f, far.f, atol=1e-6)


def test_degraded_quad_stages_never_fail_on_the_point_box():
    """A quad with rotor 1 failed at 0 N (its box the point [0, 0]): over 3000 random
    demands around hover every PIQP stage is solved (an interior-point solver may call a
    stage with a point box infeasible; it is solved again with the point opened by 1e-6 N)
    and the failed rotor's thrust is exactly its declared 0 N."""
    af = MULTI["quad_x"]
    alloc = ThrustAllocator(af, 0.001)
    alloc.set_rotor_failed(0, 0.0)
    rng = np.random.default_rng(0)
    mg = af.mass_kg * af.gravity_m_s2
    statuses = set()
    for _ in range(3000):
        res = alloc.allocate(mg * rng.uniform(0.3, 1.5), tuple(rng.normal(0.0, 0.3, 3)))
        statuses.add(res.status)
        assert res.f[0] == 0.0
    assert statuses == {AllocationStatus.FALLBACK}
