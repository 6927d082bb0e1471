"""Benchmark of the controller's hot path and of the closed loop (informational, not a test).

Usage::

    PYTHONPATH=. python scripts/bench                      # everything, ~5 min
    PYTHONPATH=. python scripts/bench --quick              # short version, ~1 min
    PYTHONPATH=. python scripts/bench --airframe quad_x    # one airframe (repeatable)
    PYTHONPATH=. python scripts/bench --no-peer --no-service   # in-process rows only

This folder is split by what is measured, each module with its rows:
    bench_step.py     controller step and CA2 (PIQP path) on a recorded flight
    bench_loop.py     closed-loop real-time factor
    bench_peer.py     ours against RotorPy on the same circle
    bench_service.py  the two processes over UDP: lockstep SITL and real time (also
                      runnable alone: python scripts/bench/bench_service.py)
    bench_campaign.py `mavctl campaign` on a LocalCluster: overhead, 1 vs 2 workers,
                      runs/s (not under --quick; alone: python scripts/bench/bench_campaign.py)
    bench_memory.py   the controller's RSS over a long real-time hover, at 1 min and at
                      --minutes (alone only: python scripts/bench/bench_memory.py)
    bench_common.py   targets, settings, the table's rows and timing helpers
and this entry runs them all and prints one table (figures, targets, ratios).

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
* closed-loop real-time factor: mavctl.experiments.scenarios.flight for 10 s (take-off,
  hover and the position step at t = 8 s) with sim_dt_s = 1 ms, and 0.5 ms for comparison;
  RTF = simulated seconds / wall seconds, median of the runs. gc stays enabled here
  (as deployed); it is disabled while the per-call timings are taken.

* the peer (rows "peer"): ours against RotorPy (pip install -e '.[bench]'; without it those
  rows say "rotorpy not installed") on the same circle, RotorPy's ThreeDCircularTraj
  (radius 1 m, 0.2 Hz, z 1.5 m, from rest at its start), at 1 kHz:
  - ours: the full step (as above, quad_x, flight gains) on the samples of our closed loop
    flying the circle, and that closed loop's real-time factor (FlightController +
    sim.Multirotor, RK4 1 ms, paper disturbances, from hover at the circle's start);
  - RotorPy's SE3Control.update(t, state, flat_output) (Lee et al., no QP) on every state
    and flat output its Environment recorded flying the circle, and the speed-up
    SE3Control / ours (median; p99 too);
  - RotorPy's Environment.run (setup printed under the table: Crazyflie parameters,
    Multirotor with its default solve_ivp RK45 step and aerodynamics, NoWind, its default
    IMU and motion-capture models evaluated every step but not fed back, NullEstimator,
    sim_rate 1000, no plot, animation or saving), its real-time factor and ours / RotorPy;
    and RotorPy's bare loop (trajectory, SE3Control, Multirotor.step, no sensors);
* the two processes over UDP (rows "sitl", bench_service.py): lockstep SITL
  flying the paper's HIL mission (quad_x at 1 kHz, quanser_hover at 500 Hz) and the
  real-time 1 kHz hover (rate, jitter, overruns, compute, RSS). --no-peer and --no-service
  skip those parts.
* `mavctl campaign` (rows "campaign", bench_campaign.py; the extra `campaign`): 10 s
  flights on a warmed-up LocalCluster: overhead (scheduling, serialisation, writing) as a
  share of the runs' own time (<= 5 %), throughput of 2 workers over 1 (>= 1.8x), runs/s
  and vehicle-seconds per wall-second per worker. Not under --quick; --no-campaign skips it.

Targets (issue 6): full step median <= 40 us and p99 <= 100 us for the Table I quad
(quad_x, quad_plus); hexa_x, octo_x, x8 "within 1.5x of that", shown both ways: against
1.5x the quad's budget (<= 60 / 150 us, their full-step row) and against 1.5x quad_x's
measured median and p99 (their "vs quad_x" row);
closed loop (sim_dt 1 ms) >= 10x real time; ours >= 4x faster than SE3Control; lockstep
SITL at 1 kHz >= 4x real time; real time: rate within 0.5 %, jitter p99 <= 200 us, overruns
< 0.1 %, controller RSS <= 100 MB. They are marked PASS/MISS where they apply; the same
figures elsewhere (other airframes, the 0.5 ms run, the rig) are shown in parentheses, for
reference. Informational only: the exit status is 0. The full run takes about 5 min
(--quick about 1 min); other load on the machine slows every figure (load average printed).

quanser_hover runs with the HIL gains (params/gains/hil.toml, attitude loop at 500 Hz,
the rate of that experiment): the flight gains are tuned for the Table I vehicle, not the rig.
"""

from __future__ import annotations

import argparse
import sys
import time
from collections import Counter
from collections.abc import Sequence

from bench_common import (
    FULL,
    FULL_STEP_BUDGET_US,
    FULL_STEP_P99_US,
    QUICK,
    REFERENCE_AIRFRAME,
    RTF_TARGET,
    TARGET_AIRFRAMES,
    VS_QUAD_AIRFRAMES,
    VS_QUAD_MAX,
    Row,
    Settings,
    format_table,
    info_row,
    load_avg,
    machine_info,
    status_mix,
)
from bench_loop import rtf_rows
from bench_peer import PEER_SPEEDUP_TARGET, peer_rows
from bench_step import HOVER_Z_M, STEP_M, step_rows

from mavctl.model.loader import available_params


def bench_airframe(
    name: str, settings: Settings, reference: tuple[float, float] | None = None
) -> tuple[list[Row], tuple[float, float]]:
    """The rows of one airframe (controller step, CA2, closed loop) and its full step
    (median, p99) [us]. reference: the REFERENCE_AIRFRAME's, for the "vs quad" ratios."""
    rows, full, samples = step_rows(name, settings, reference)
    rows += rtf_rows(name, settings)
    recorded = Counter(s.status for s in samples)
    rows.append(
        info_row(name, "  recorded flight", f"{len(samples)} steps; {status_mix(recorded)}")
    )
    return rows, full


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
    parser.add_argument(
        "--no-peer", action="store_true", help="skip the RotorPy comparison (peer rows)"
    )
    parser.add_argument(
        "--no-campaign",
        action="store_true",
        help="skip the campaign rows (Dask LocalCluster; never run under --quick)",
    )
    parser.add_argument(
        "--no-service",
        action="store_true",
        help="skip the two-process runs over UDP (lockstep SITL, real time; sitl rows)",
    )
    args = parser.parse_args(argv)
    settings = QUICK if args.quick else FULL
    selected = args.airframe or names
    # the reference quad first: the other airframes' "vs quad" rows need its figures
    selected = sorted(dict.fromkeys(selected), key=lambda n: n != REFERENCE_AIRFRAME)

    print("mavctl bench" + (" (quick)" if args.quick else ""))
    print(machine_info())
    print(
        f"recorded flight: hover at {HOVER_Z_M:g} m, step {STEP_M} m at t = "
        f"{settings.step_at_s:g} s, {settings.record_s:g} s, seed 0; "
        f"{settings.passes} timing pass(es) after a warm-up, gc disabled while timing"
    )
    print(
        f"targets (issue 6): quad {'/'.join(TARGET_AIRFRAMES)} full step median "
        f"<= {FULL_STEP_BUDGET_US:g} us and p99 <= {FULL_STEP_P99_US:g} us, "
        f"{'/'.join(VS_QUAD_AIRFRAMES)} within {VS_QUAD_MAX:g}x of that (of the budget, and "
        f"of {REFERENCE_AIRFRAME}'s measured figures), "
        f"closed loop sim_dt 1 ms >= {RTF_TARGET:g}x real time, ours >= "
        f"{PEER_SPEEDUP_TARGET:g}x faster than RotorPy's SE3Control, lockstep SITL at 1 kHz "
        f">= 4x, real time: rate within 0.5 %, jitter p99 <= 200 us, overruns < 0.1 %, "
        f"RSS <= 100 MB; (PASS)/(MISS) = same figures, for reference only"
    )
    print()
    t0 = time.perf_counter()
    rows: list[Row] = []
    reference = None
    for name in selected:
        print(f"benchmarking {name} ...", file=sys.stderr, flush=True)
        airframe_rows, full = bench_airframe(name, settings, reference)
        if name == REFERENCE_AIRFRAME:
            reference = full
        rows.extend(airframe_rows)
    rotorpy_line = ""
    if not args.no_peer:
        print("benchmarking the peer (RotorPy) ...", file=sys.stderr, flush=True)
        peer, rotorpy_line = peer_rows(settings)
        rows.extend(peer)
    if not args.no_service:
        print("benchmarking the processes over UDP ...", file=sys.stderr, flush=True)
        from bench_service import service_rows  # spawns processes: imported when used

        rows.extend(Row(**r) for r in service_rows(args.quick))
    if not (args.no_campaign or args.quick):
        print("benchmarking mavctl campaign (Dask) ...", file=sys.stderr, flush=True)
        from bench_campaign import campaign_rows  # starts worker processes: when used

        rows.extend(campaign_rows())
    print(format_table(rows))
    print()
    if rotorpy_line:
        print(rotorpy_line)
    wall = time.perf_counter() - t0
    print(f"bench wall time {wall:.1f} s{load_avg()} (informational, exit 0)")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
