"""Bench of the controller step and of CA2 (PIQP path): per-call times on a recorded flight.

A closed-loop flight (FlightController + the 6-DOF sim.Multirotor: hover at 1.5 m, then a
(1, 1, 0) m position step, paper disturbance bounds) is recorded, then replayed with CA2's
previous thrusts f^- restored before each call: the full step (all four blocks on every
call), each block alone, FlightController.step as deployed (FNTSMC, then the baseline laws
px4 and se3 on the same inputs), CA2 alone, and (nr > 4) CA2's
PIQP path on recorded and synthetic bound-active demands. See scripts/bench/__main__.py.
"""

from __future__ import annotations

import time
from collections import Counter
from collections.abc import Sequence

import numpy as np
from bench_common import (
    FULL_STEP_BUDGET_US,
    FULL_STEP_P99_US,
    REFERENCE_AIRFRAME,
    TARGET_AIRFRAMES,
    VS_QUAD_AIRFRAMES,
    VS_QUAD_MAX,
    Row,
    Sample,
    Settings,
    info_row,
    load_case,
    mark,
    status_mix,
    timed,
    timing_row,
    us_stats,
)

from mavctl.core.allocator1 import allocate_attitude
from mavctl.core.allocator2 import AllocationStatus, ThrustAllocator
from mavctl.core.attitude_controller import attitude_law
from mavctl.core.config import Airframe, Gains
from mavctl.core.controller import FlightController, Law
from mavctl.core.position_controller import position_law
from mavctl.core.so3 import attitude_matrix
from mavctl.core.trajectory import Trajectory
from mavctl.experiments.scenarios import PAPER_RHO_F_N, PAPER_RHO_T_NM
from sim.plant.disturbances import UniformDisturbance
from sim.plant.multirotor import Multirotor

HOVER_Z_M = 1.5
BASELINE_LAWS = (Law.PX4, Law.SE3)
STEP_M = (1.0, 1.0, 0.0)


def record_flight(airframe: Airframe, gains: Gains, settings: Settings, seed: int = 0):
    """Fly FlightController on sim.Multirotor from hover through a position step.

    Returns the samples (controller inputs with CA2's context) at the attitude rate.
    """
    ctl = FlightController(airframe, gains)
    dt = ctl.attitude_period_s
    dist = UniformDisturbance(PAPER_RHO_F_N, PAPER_RHO_T_NM, np.random.default_rng(seed), hold_s=dt)
    start = (0.0, 0.0, HOVER_Z_M)
    target = tuple(s + d for s, d in zip(start, STEP_M, strict=True))
    traj = (
        Trajectory(start)
        .hold(settings.step_at_s)
        .step_to(target, settings.record_s - settings.step_at_s)
    )
    vehicle = Multirotor(airframe, dt_s=dt / 2, r_G=start, at_hover=True, disturbance=dist)
    ctl.reset(f_prev=vehicle.hover_thrusts())
    act = airframe.actuator
    samples = []
    for _ in range(int(round(settings.record_s / dt))):
        state = vehicle.state()
        sp = traj.setpoint(state.t_s)
        f_prev = ctl.allocator.f_prev
        out = ctl.step(state, sp)
        samples.append(
            Sample(
                state,
                sp,
                f_prev,
                out.attitude_command.Fbar,
                out.attitude.Tbar_B,
                out.allocation.status,
            )
        )
        vehicle.advance([act.command_for_thrust(f) for f in out.f], dt)
    return samples


def time_full_step(airframe: Airframe, gains: Gains, samples: Sequence[Sample], passes: int):
    """Per-call times [ns] of the four blocks together, all four on every call."""
    allocator = ThrustAllocator(airframe, 1.0 / gains.attitude_rate_hz)
    pg, ag = gains.position, gains.attitude
    m, g, J = airframe.mass_kg, airframe.gravity_m_s2, airframe.inertia_kg_m2
    reset, allocate = allocator.reset, allocator.allocate
    ns = time.perf_counter_ns
    statuses: Counter = Counter()

    def one_pass(keep: bool) -> list[int]:
        out = []
        for s in samples:
            st, sp = s.state, s.setpoint
            reset(s.f_prev)
            t0 = ns()
            pos = position_law(pg, m, g, st.r_G, st.v_G, sp.r_G, sp.v_G, sp.a_G)
            cmd = allocate_attitude(pos.Fbar_G, sp.psi_rad)
            att = attitude_law(ag, J, attitude_matrix(st.q_GB), cmd.Dbar, st.Omega_B)
            alloc = allocate(cmd.Fbar, att.Tbar_B)
            t1 = ns()
            if keep:
                out.append(t1 - t0)
                statuses[alloc.status] += 1
        return out

    one_pass(False)  # warm-up
    times = timed(lambda: [t for _ in range(passes) for t in one_pass(True)])
    return times, statuses


def time_blocks(airframe: Airframe, gains: Gains, samples: Sequence[Sample]):
    """Median [us] of each block timed alone: PC, CA1, AC (with attitude_matrix), CA2."""
    allocator = ThrustAllocator(airframe, 1.0 / gains.attitude_rate_hz)
    pg, ag = gains.position, gains.attitude
    m, g, J = airframe.mass_kg, airframe.gravity_m_s2, airframe.inertia_kg_m2
    reset, allocate = allocator.reset, allocator.allocate
    ns = time.perf_counter_ns

    def one_pass() -> list[tuple[int, int, int, int]]:
        out = []
        for s in samples:
            st, sp = s.state, s.setpoint
            reset(s.f_prev)
            t0 = ns()
            pos = position_law(pg, m, g, st.r_G, st.v_G, sp.r_G, sp.v_G, sp.a_G)
            t1 = ns()
            cmd = allocate_attitude(pos.Fbar_G, sp.psi_rad)
            t2 = ns()
            att = attitude_law(ag, J, attitude_matrix(st.q_GB), cmd.Dbar, st.Omega_B)
            t3 = ns()
            allocate(cmd.Fbar, att.Tbar_B)
            t4 = ns()
            out.append((t1 - t0, t2 - t1, t3 - t2, t4 - t3))
        return out

    one_pass()  # warm-up
    rows = timed(one_pass)
    return [us_stats([r[i] for r in rows])[0] for i in range(4)]


def time_controller_step(
    airframe: Airframe,
    gains: Gains,
    samples: Sequence[Sample],
    passes: int,
    law: Law | str = Law.FNTSMC,
) -> list[int]:
    """Per-call times [ns] of FlightController.step (of ``law``) replaying the flight in
    order (the flight FNTSMC flew: the same inputs for every law)."""
    ns = time.perf_counter_ns

    def one_pass(keep: bool) -> list[int]:
        ctl = FlightController(airframe, gains, law)
        ctl.reset(f_prev=samples[0].f_prev)
        step = ctl.step
        out = []
        for s in samples:
            st, sp = s.state, s.setpoint
            t0 = ns()
            step(st, sp)
            t1 = ns()
            if keep:
                out.append(t1 - t0)
        return out

    one_pass(False)  # warm-up
    return timed(lambda: [t for _ in range(passes) for t in one_pass(True)])


def time_allocate(
    allocator: ThrustAllocator,
    demands: Sequence[tuple[tuple[float, ...], float, tuple[float, float, float]]],
    passes: int,
):
    """Per-call times [ns] of allocator.allocate on (f_prev, Fbar, Tbar_B) demands."""
    reset, allocate = allocator.reset, allocator.allocate
    ns = time.perf_counter_ns
    statuses: Counter = Counter()

    def one_pass(keep: bool) -> list[int]:
        out = []
        for f_prev, Fbar, Tbar in demands:
            reset(f_prev)
            t0 = ns()
            res = allocate(Fbar, Tbar)
            t1 = ns()
            if keep:
                out.append(t1 - t0)
                statuses[res.status] += 1
        return out

    one_pass(False)  # warm-up
    times = timed(lambda: [t for _ in range(passes) for t in one_pass(True)])
    return times, statuses


def synthetic_qp_demands(allocator: ThrustAllocator, n: int, seed: int = 1):
    """n demands that take CA2's PIQP path: f^- random (half of them near f_max), demand
    Gamma f_t with f_t inside the box (so the QP is feasible) and the minimum-norm
    solution outside it (so a bound is active). Kept only if allocate reports OPTIMAL_QP."""
    rng = np.random.default_rng(seed)
    lo, hi, df, nr = allocator.f_min, allocator.f_max, allocator.df_max, allocator.nr
    Gamma = allocator.Gamma
    out = []
    for k in range(50 * n):
        if len(out) >= n:
            break
        if k % 2:
            f_prev = rng.uniform(max(lo, hi - 2.0 * df), hi, nr)  # near f_max
        else:
            f_prev = rng.uniform(lo, hi, nr)
        f_t = np.clip(f_prev + rng.uniform(-df, df, nr), lo, hi)
        tau = Gamma @ f_t
        demand = (tuple(map(float, f_prev)), float(tau[0]), tuple(map(float, tau[1:])))
        allocator.reset(demand[0])
        if allocator.allocate(demand[1], demand[2]).status is AllocationStatus.OPTIMAL_QP:
            out.append(demand)
    return out


def vs_quad_row(name: str, med: float, p99: float, reference: tuple[float, float] | None) -> Row:
    """The full step of `name` against the reference quad's (median and p99 ratios)."""
    metric = f"  full step vs {REFERENCE_AIRFRAME} (median, p99)"
    if reference is None:
        return info_row(name, metric, f"n/a: {REFERENCE_AIRFRAME} not benchmarked in this run")
    r_med, r_p99 = med / reference[0], p99 / reference[1]
    return Row(
        name,
        metric,
        median=f"{r_med:.2f}x",
        p99=f"{r_p99:.2f}x",
        target=f"<= {VS_QUAD_MAX:g}x",
        ratio=f"{max(r_med, r_p99) / VS_QUAD_MAX:.2f}x of target",
        mark=mark(max(r_med, r_p99) <= VS_QUAD_MAX, name in VS_QUAD_AIRFRAMES),
        note=f"{REFERENCE_AIRFRAME}: {reference[0]:.1f} / {reference[1]:.1f} us",
    )


def step_rows(
    name: str, settings: Settings, reference: tuple[float, float] | None = None
) -> tuple[list[Row], tuple[float, float], list[Sample]]:
    """The controller-step and CA2 rows of one airframe, its full step (median, p99) [us]
    and the recorded flight. reference: the REFERENCE_AIRFRAME's full step (median, p99)
    [us] for the "vs quad" ratios."""
    airframe, gains, gains_name = load_case(name)
    formal = name in TARGET_AIRFRAMES
    rate = f"{gains.attitude_rate_hz:g}/{gains.position_rate_hz:g} Hz"
    rows = [info_row(name, f"nr = {airframe.nr}, gains {gains_name}, AC/PC {rate}", airframe.name)]
    samples = record_flight(airframe, gains, settings)

    times, statuses = time_full_step(airframe, gains, samples, settings.passes)
    row = timing_row(name, "full step PC+CA1+AC+CA2 [us]", times, status_mix(statuses))
    med, p99 = us_stats(times)
    # the quad's budget; for hexa, octo and X8 the "within 1.5x of that" read as
    # 1.5x the quad's budget (this row) and as 1.5x the quad's measured figures (next row)
    scale = VS_QUAD_MAX if name in VS_QUAD_AIRFRAMES else 1.0
    budget, budget_p99 = scale * FULL_STEP_BUDGET_US, scale * FULL_STEP_P99_US
    row.target = f"<= {budget:g} / {budget_p99:g} us"
    row.ratio = f"{med / budget:.2f}x / {p99 / budget_p99:.2f}x"
    row.mark = mark(med <= budget and p99 <= budget_p99, formal or name in VS_QUAD_AIRFRAMES)
    rows.append(row)
    if name != REFERENCE_AIRFRAME:
        rows.append(vs_quad_row(name, med, p99, reference))

    pc, ca1, ac, ca2 = time_blocks(airframe, gains, samples)
    rows.append(
        info_row(
            name,
            "  blocks alone, median [us]",
            f"PC {pc:.1f} | CA1 {ca1:.1f} | AC {ac:.1f} | CA2 {ca2:.1f}",
        )
    )

    times = time_controller_step(airframe, gains, samples, settings.passes)
    ratio = round(gains.attitude_rate_hz / gains.position_rate_hz)
    rows.append(
        timing_row(
            name,
            "FlightController.step [us]",
            times,
            f"as deployed: position loop every {ratio}th call",
        )
    )
    fntsmc_med = us_stats(times)[0]
    for law in BASELINE_LAWS:  # the baselines (README "Baseline laws"), the same inputs
        times = time_controller_step(airframe, gains, samples, settings.passes, law)
        med = us_stats(times)[0]
        rows.append(
            timing_row(
                name,
                f"FlightController.step {law.value} [us]",
                times,
                f"{med / fntsmc_med:.2f}x FNTSMC's; replaying FNTSMC's flight",
            )
        )

    allocator = ThrustAllocator(airframe, 1.0 / gains.attitude_rate_hz)
    demands = [(s.f_prev, s.Fbar, s.Tbar_B) for s in samples]
    times, statuses = time_allocate(allocator, demands, settings.passes)
    rows.append(timing_row(name, "CA2 allocate, recorded [us]", times, status_mix(statuses)))

    if airframe.nr > 4:
        qp_recorded = [
            (s.f_prev, s.Fbar, s.Tbar_B) for s in samples if s.status is AllocationStatus.OPTIMAL_QP
        ]
        if qp_recorded:
            times, statuses = time_allocate(allocator, qp_recorded, max(settings.passes, 5))
            rows.append(
                timing_row(
                    name,
                    "CA2 PIQP path, recorded [us]",
                    times,
                    f"{len(qp_recorded)} recorded OPTIMAL_QP demands; {status_mix(statuses)}",
                )
            )
        else:
            rows.append(
                info_row(name, "CA2 PIQP path, recorded [us]", "no OPTIMAL_QP in the flight")
            )
        synthetic = synthetic_qp_demands(allocator, settings.piqp_samples)
        times, statuses = time_allocate(allocator, synthetic, 1)
        rows.append(
            timing_row(
                name,
                "CA2 PIQP path, bound active [us]",
                times,
                f"synthetic f^- and demands; {status_mix(statuses)}",
            )
        )
    else:
        rows.append(
            info_row(
                name,
                "CA2 PIQP path [us]",
                "n/a: nr = 4, Gamma invertible, no QP (bound active -> fallback)",
            )
        )
    return rows, (med, p99), samples
