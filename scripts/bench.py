"""Benchmark of the controller's hot path and of the closed loop (informational, not a test).

Usage::

    PYTHONPATH=. python scripts/bench.py                      # every airframe, ~1 min
    PYTHONPATH=. python scripts/bench.py --quick              # short version, a few s
    PYTHONPATH=. python scripts/bench.py --airframe quad_x    # one airframe (repeatable)

Prints the machine, then one table with, for each airframe in params/airframes and the
flight gains (params/gains/flight.toml):

* full step: position_law + allocate_attitude + attitude_law + allocator.allocate (with
  the attitude_matrix of the state quaternion that FlightController.step also computes),
  all four on every call. This is the worst case: the deployed controller runs the position
  part only every attitude_rate / position_rate calls. Median and p99 [us] over the
  (state, setpoint) pairs recorded in a closed-loop flight (FlightController + the 6-DOF
  sim.Multirotor: hover at 1.5 m, then a (1, 1, 0) m position step, under the paper's
  disturbance bounds). Before each call CA2's previous thrusts f^- are set to the ones
  the recorded flight had at that step, so the rate bound (65) sees the same context.
* the same four blocks timed one by one (median, for where the time goes);
* FlightController.step as deployed (position loop at its own rate), replaying the
  recorded inputs in order on a fresh controller (the replay reproduces the flight exactly);
* CA2 alone, allocator.allocate on the recorded demands, and the PIQP path alone: demands
  whose minimum-norm solution violates the box (64)-(65) while the QP stays feasible
  (status OPTIMAL_QP), both those recorded in the flight and synthetic ones (random f^-
  in [f_min, f_max], including near f_max, and a demand Gamma f_t with f_t inside the box).
  nr > 4 only: for nr = 4 Gamma is invertible, so there is no QP (a bound-violating
  demand is infeasible and goes to the prioritised fallback);
* closed-loop real-time factor: mavctl.scenarios.flight for 10 s (take-off, hover and the
  position step at t = 8 s) with sim_dt_s = 1 ms, and 0.5 ms for comparison;
  RTF = simulated seconds / wall seconds, median of the runs. gc stays enabled here
  (as deployed); it is disabled while the per-call timings are taken.

Targets (from the issue, for the quad): full step median <= 40 us, closed loop (sim_dt
1 ms) >= 10x real time. They are marked PASS/MISS for the Table I quad airframes
(quad_x, quad_plus); other airframes and the 0.5 ms run are shown against the same
figures in parentheses, for reference. Informational only: the exit status is 0.

quanser_hover runs with the HIL gains (params/gains/hil.toml, attitude loop at 500 Hz,
the rate of that experiment): the flight gains are tuned for the Table I vehicle, not the rig.
"""

from __future__ import annotations

import argparse
import gc
import os
import platform
import statistics
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from mavctl.allocator1 import allocate_attitude
from mavctl.allocator2 import AllocationStatus, ThrustAllocator
from mavctl.attitude_controller import attitude_law
from mavctl.config import Airframe, Gains
from mavctl.controller import FlightController
from mavctl.params import available_params, load_airframe, load_gains, resolve_params_path
from mavctl.position_controller import position_law
from mavctl.scenarios import PAPER_RHO_F_N, PAPER_RHO_T_NM, flight
from mavctl.so3 import attitude_matrix
from mavctl.state import Setpoint, VehicleState
from mavctl.trajectory import Trajectory
from sim.disturbances import UniformDisturbance
from sim.multirotor import Multirotor

FULL_STEP_BUDGET_US = 40.0  # issue target for the quad: full step median
RTF_TARGET = 10.0  # issue target for the quad: closed loop at 1 kHz, sim_dt 1 ms
TARGET_AIRFRAMES = ("quad_x", "quad_plus")  # the Table I quad (X and + layouts)
DEFAULT_GAINS = "flight"
# quanser_hover: the rig of the paper's HIL experiment, flown with that experiment's gains.
GAINS_FOR = {"quanser_hover": "hil"}
HOVER_Z_M = 1.5
STEP_M = (1.0, 1.0, 0.0)


@dataclass(frozen=True)
class Settings:
    record_s: float  # recorded closed-loop flight [s]
    step_at_s: float  # the position step of that flight [s]
    passes: int  # timing passes over the recorded samples
    piqp_samples: int  # synthetic bound-active demands
    flight_s: float  # closed-loop RTF flight [s]
    rtf_runs: int  # RTF runs per sim_dt (median reported)


FULL = Settings(record_s=4.0, step_at_s=1.0, passes=3, piqp_samples=2000, flight_s=10.0, rtf_runs=3)
QUICK = Settings(record_s=1.5, step_at_s=0.5, passes=1, piqp_samples=300, flight_s=3.0, rtf_runs=1)


@dataclass(frozen=True)
class Sample:
    """One recorded controller input, with CA2's f^- before the step and what it demanded."""

    state: VehicleState
    setpoint: Setpoint
    f_prev: tuple[float, ...]
    Fbar: float
    Tbar_B: tuple[float, float, float]
    status: AllocationStatus


@dataclass
class Row:
    airframe: str
    metric: str
    median: str = "-"
    p99: str = "-"
    n: str = "-"
    target: str = "-"
    ratio: str = "-"
    mark: str = "-"
    note: str = ""


# --------------------------------------------------------------------------- helpers


def load_avg() -> str:
    """' | load avg a b c' (1, 5, 15 min), or '' where the OS has none: other processes
    on the machine slow every figure here."""
    if not hasattr(os, "getloadavg"):
        return ""
    return " | load avg {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def machine_info() -> str:
    """Two lines naming the machine, the interpreter and the numeric libraries."""
    try:
        import piqp

        piqp_version = getattr(piqp, "__version__", "?")
    except ImportError:  # pragma: no cover - piqp is a dependency
        piqp_version = "missing"
    load = load_avg()
    return (
        f"machine: {platform.platform()} ({platform.machine()}, {os.cpu_count()} CPUs{load})\n"
        f"python {platform.python_implementation()} {platform.python_version()} | "
        f"numpy {np.__version__} | piqp {piqp_version}"
    )


def load_case(name: str) -> tuple[Airframe, Gains, str]:
    gains_name = GAINS_FOR.get(name, DEFAULT_GAINS)
    airframe = load_airframe(resolve_params_path(name, "airframes"))
    gains = load_gains(resolve_params_path(gains_name, "gains"))
    return airframe, gains, gains_name


def us_stats(ns: Sequence[int]) -> tuple[float, float]:
    """Median and 99th percentile of per-call times [ns], in microseconds."""
    a = np.asarray(ns, dtype=float) / 1000.0
    return float(np.median(a)), float(np.percentile(a, 99))


def timed(fn: Callable[[], list[int]]) -> list[int]:
    """Run a timing loop with the garbage collector off (restored afterwards)."""
    was_enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        return fn()
    finally:
        if was_enabled:
            gc.enable()


def mark(ok: bool, formal: bool) -> str:
    word = "PASS" if ok else "MISS"
    return word if formal else f"({word})"


def status_mix(counts: Counter) -> str:
    short = {
        AllocationStatus.OPTIMAL_UNBOUNDED: "unbounded",
        AllocationStatus.OPTIMAL_QP: "qp",
        AllocationStatus.FALLBACK: "fallback",
        AllocationStatus.INVALID_DEMAND: "invalid",
    }
    return ", ".join(f"{short[s]} {counts[s]}" for s in AllocationStatus if counts[s])


# --------------------------------------------------------------------------- recording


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


# --------------------------------------------------------------------------- timings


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
    airframe: Airframe, gains: Gains, samples: Sequence[Sample], passes: int
) -> list[int]:
    """Per-call times [ns] of FlightController.step replaying the flight in order."""
    ns = time.perf_counter_ns

    def one_pass(keep: bool) -> list[int]:
        ctl = FlightController(airframe, gains)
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


def closed_loop_rtf(
    airframe: Airframe, gains: Gains, duration_s: float, sim_dt_s: float, runs: int
) -> list[float]:
    """Real-time factors of mavctl.scenarios.flight (gc enabled, as deployed)."""
    rtfs = []
    for _ in range(runs):
        t0 = time.perf_counter()
        flight(airframe, gains, duration_s=duration_s, sim_dt_s=sim_dt_s)
        rtfs.append(duration_s / (time.perf_counter() - t0))
    return rtfs


# --------------------------------------------------------------------------- the table


def info_row(airframe: str, metric: str, note: str) -> Row:
    """A row with no figure of its own (a header or a breakdown)."""
    return Row(airframe, metric, "", "", "", "", "", "", note)


def timing_row(airframe: str, metric: str, ns: Sequence[int], note: str = "") -> Row:
    med, p99 = us_stats(ns)
    return Row(airframe, metric, f"{med:.1f}", f"{p99:.1f}", str(len(ns)), note=note)


def bench_airframe(name: str, settings: Settings) -> list[Row]:
    airframe, gains, gains_name = load_case(name)
    formal = name in TARGET_AIRFRAMES
    rate = f"{gains.attitude_rate_hz:g}/{gains.position_rate_hz:g} Hz"
    rows = [info_row(name, f"nr = {airframe.nr}, gains {gains_name}, AC/PC {rate}", airframe.name)]
    samples = record_flight(airframe, gains, settings)
    recorded = Counter(s.status for s in samples)

    times, statuses = time_full_step(airframe, gains, samples, settings.passes)
    row = timing_row(name, "full step PC+CA1+AC+CA2 [us]", times, status_mix(statuses))
    med = float(row.median)
    row.target = f"<= {FULL_STEP_BUDGET_US:g} us"
    row.ratio = f"{med / FULL_STEP_BUDGET_US:.2f}x of budget"
    row.mark = mark(med <= FULL_STEP_BUDGET_US, formal)
    rows.append(row)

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

    for sim_dt_s, targeted in ((0.001, True), (0.0005, False)):  # the target is at 1 ms
        rtfs = closed_loop_rtf(airframe, gains, settings.flight_s, sim_dt_s, settings.rtf_runs)
        rtf = statistics.median(rtfs)
        spread = f"{min(rtfs):.1f}-{max(rtfs):.1f}x over " if len(rtfs) > 1 else ""
        rows.append(
            Row(
                name,
                f"real-time factor, sim_dt {sim_dt_s * 1000:g} ms",
                median=f"{rtf:.1f}x",
                n=str(len(rtfs)),
                target=f">= {RTF_TARGET:g}x",
                ratio=f"{rtf / RTF_TARGET:.2f}x of target",
                mark=mark(rtf >= RTF_TARGET, formal and targeted),
                note=f"{spread}{len(rtfs)} run(s) of flight(), {settings.flight_s:g} s",
            )
        )
    rows.append(
        info_row(name, "  recorded flight", f"{len(samples)} steps; {status_mix(recorded)}")
    )
    return rows


COLUMNS = (
    ("airframe", "airframe"),
    ("metric", "metric"),
    ("median", "median"),
    ("p99", "p99"),
    ("n", "n"),
    ("target", "target"),
    ("ratio", "vs target"),
    ("mark", "mark"),
    ("note", "note"),
)


def format_table(rows: Sequence[Row]) -> str:
    cells = [[head for _, head in COLUMNS]] + [
        [getattr(r, attr) for attr, _ in COLUMNS] for r in rows
    ]
    widths = [max(len(c[i]) for c in cells) for i in range(len(COLUMNS))]
    right = {"median", "p99", "n"}
    lines = []
    for k, c in enumerate(cells):
        parts = [
            c[i].rjust(widths[i]) if COLUMNS[i][0] in right else c[i].ljust(widths[i])
            for i in range(len(COLUMNS))
        ]
        lines.append("  ".join(parts).rstrip())
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    names = available_params("airframes")
    parser = argparse.ArgumentParser(
        description="Benchmark the controller step, CA2 and the closed loop (informational)."
    )
    parser.add_argument(
        "--quick", action="store_true", help="fewer samples, 3 s flights, one run each"
    )
    parser.add_argument(
        "--airframe",
        action="append",
        choices=names,
        metavar="NAME",
        help=f"restrict to this airframe (repeatable; one of {', '.join(names)})",
    )
    args = parser.parse_args(argv)
    settings = QUICK if args.quick else FULL
    selected = args.airframe or names

    print("mavctl bench" + (" (quick)" if args.quick else ""))
    print(machine_info())
    print(
        f"recorded flight: hover at {HOVER_Z_M:g} m, step {STEP_M} m at t = "
        f"{settings.step_at_s:g} s, {settings.record_s:g} s, seed 0; "
        f"{settings.passes} timing pass(es) after a warm-up, gc disabled while timing"
    )
    print(
        f"targets (issue, for the quad {'/'.join(TARGET_AIRFRAMES)}): full step median "
        f"<= {FULL_STEP_BUDGET_US:g} us, closed loop sim_dt 1 ms >= {RTF_TARGET:g}x real "
        "time; (PASS)/(MISS) = same figures, for reference only"
    )
    print()
    t0 = time.perf_counter()
    rows: list[Row] = []
    for name in selected:
        print(f"benchmarking {name} ...", file=sys.stderr, flush=True)
        rows.extend(bench_airframe(name, settings))
    print(format_table(rows))
    print()
    wall = time.perf_counter() - t0
    print(f"bench wall time {wall:.1f} s{load_avg()} (informational, exit 0)")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
