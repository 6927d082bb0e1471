"""Bench of the batched engine: aggregate throughput of flight_batch against the scalar loop
and RotorPy, measured in one run (informational, not a test).

Usage::

    PYTHONPATH=. python scripts/bench/bench_batched.py            # ~5 min
    PYTHONPATH=. python scripts/bench/bench_batched.py --quick    # ~1 min
    PYTHONPATH=. python scripts/bench/bench_batched.py --airframe hexa_x   (repeatable)

Rows, per airframe (quad_x, hexa_x, octo_x by default; flight gains, the paper's
disturbance bounds, FNTSMC, seeds 0..N-1, the flight scenario's first 10 s (2 s with
--quick): take-off, hover and the position step at t = 8 s):
* scalar: mavctl.experiments.scenarios.flight, one run at a time (FlightController +
  sim.Multirotor, RK4 1 ms): vehicle-seconds per CPU-second of the process (on an idle
  machine its real-time factor), and per wall-second in the note;
* batched, N = 1, 16, 64, 256, 1024: mavctl.experiments.batched_flight.flight_batch with
  record=False (running metrics), set-up included: vehicle-seconds per wall-second of the
  process and per CPU-second of it ("per core": numpy and BLAS are held to one thread
  here, so the two agree on an idle machine), the ratio to the scalar figure, and for
  nr > 4 the share of the wall time spent in PIQP (CA2's QP and fallback stages);
* RotorPy (pip install -e '.[bench]'): its Environment.run on its circle at sim_rate 1000,
  as in bench_peer.py, vehicle-seconds per CPU-second (per wall-second in the note);
Every figure is per CPU-second of the process, so that other load on a shared machine
(which stretches wall time) does not change the ratios; the notes give the wall figures.
* RSS: the peak resident set of a fresh process running the N = 1024 quad_x batch.
Targets (issue 17): quad_x >= 300 vehicle-s per wall-s per core at the best N, >= 20x the
scalar loop; RSS at N = 1024 <= 500 MB. Exit status 0 whatever the figures.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):  # one core
    os.environ.setdefault(_var, "1")

import argparse  # noqa: E402
import resource  # noqa: E402
import subprocess  # noqa: E402
import sys  # noqa: E402
import time  # noqa: E402
from collections.abc import Sequence  # noqa: E402
from pathlib import Path  # noqa: E402

from bench_common import Row, format_table, load_avg, load_case, machine_info, mark  # noqa: E402

from mavctl.core.allocator2 import ThrustAllocator  # noqa: E402
from mavctl.experiments.batched_flight import flight_batch  # noqa: E402
from mavctl.experiments.scenarios import flight  # noqa: E402

THROUGHPUT_TARGET = 300.0  # vehicle-s per wall-s per core at the best N (quad_x)
RATIO_TARGET = 20.0  # batched / scalar (quad_x)
RSS_TARGET_MB = 500.0  # at N = 1024
SWEEP = (1, 16, 64, 256, 1024)
QUICK_SWEEP = (1, 16, 64)
TARGET_AIRFRAME = "quad_x"


class PiqpClock:
    """Wall time spent in CA2's PIQP solves (ThrustAllocator._solve_qp and
    _fallback_stages, which the batch calls per vehicle), while installed."""

    def __init__(self) -> None:
        self.seconds = 0.0
        self._saved = {}

    def __enter__(self) -> PiqpClock:
        for name in ("_solve_qp", "_fallback_stages"):
            original = getattr(ThrustAllocator, name)
            self._saved[name] = original

            def timed(*args, _f=original, **kw):
                t0 = time.perf_counter()
                try:
                    return _f(*args, **kw)
                finally:
                    self.seconds += time.perf_counter() - t0

            setattr(ThrustAllocator, name, timed)
        return self

    def __exit__(self, *exc) -> None:
        for name, original in self._saved.items():
            setattr(ThrustAllocator, name, original)


def scalar_rate(name: str, duration_s: float) -> tuple[float, float]:
    """(vehicle-s per wall-s, per CPU-s) of scenarios.flight (one run)."""
    airframe, gains, _ = load_case(name)
    w0, c0 = time.perf_counter(), time.process_time()
    flight(airframe, gains, duration_s=duration_s)
    return duration_s / (time.perf_counter() - w0), duration_s / (time.process_time() - c0)


def batched_rate(name: str, n: int, duration_s: float) -> tuple[float, float, float]:
    """(vehicle-s per wall-s, per CPU-s, share of wall time in PIQP) of flight_batch."""
    airframe, gains, _ = load_case(name)
    with PiqpClock() as clock:
        w0, c0 = time.perf_counter(), time.process_time()
        flight_batch(airframe, gains, "fntsmc", list(range(n)), duration_s=duration_s,
                     record=False)  # fmt: skip
        wall, cpu = time.perf_counter() - w0, time.process_time() - c0
    return n * duration_s / wall, n * duration_s / cpu, clock.seconds / wall


def rotorpy_rate(duration_s: float) -> tuple[float | None, str]:
    """RotorPy Environment.run's vehicle-s per CPU-s on its circle, or None if absent."""
    from bench_peer import rotorpy_environment, rotorpy_version

    version = rotorpy_version()
    if version is None:
        return None, "rotorpy not installed (pip install -e '.[bench]')"
    c0 = time.process_time()
    wall, _ = rotorpy_environment(duration_s)
    cpu = time.process_time() - c0
    note = f"rotorpy {version}, Environment.run, circle, sim_rate 1000, {duration_s:g} s"
    return duration_s / cpu, f"{note}; wall {duration_s / wall:.2f} vehicle-s/s"


def rss_child(name: str, n: int, duration_s: float) -> None:
    """In a fresh process: run the batch, print the peak RSS [MB] (Linux: ru_maxrss kB)."""
    airframe, gains, _ = load_case(name)
    flight_batch(airframe, gains, "fntsmc", list(range(n)), duration_s=duration_s, record=False)
    print(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0)


def rss_mb(name: str, n: int, duration_s: float) -> float:
    here = Path(__file__).resolve()
    env = dict(os.environ, PYTHONPATH=str(here.parent.parent.parent))
    out = subprocess.run(
        [sys.executable, str(here), "--rss-child", name, str(n), str(duration_s)],
        capture_output=True, text=True, check=True, env=env,
    )  # fmt: skip
    return float(out.stdout.split()[-1])


def airframe_rows(name: str, sweep: Sequence[int], duration_s: float) -> list[Row]:
    formal = name == TARGET_AIRFRAME
    scalar_wall, scalar = scalar_rate(name, duration_s)
    rows = [
        Row(name, "scalar loop, vehicle-s per CPU-s", f"{scalar:.1f}", n="1",
            note=f"scenarios.flight, {duration_s:g} s, seed 0; wall {scalar_wall:.1f} vehicle-s/s")
    ]  # fmt: skip
    best = 0.0
    for n in sweep:
        print(f"  {name} N = {n} ...", file=sys.stderr, flush=True)
        wall_rate, cpu_rate, piqp = batched_rate(name, n, duration_s)
        best = max(best, cpu_rate)
        note = f"wall {wall_rate:.1f} vehicle-s/s"
        if piqp > 0.0 or n > 1 and name != TARGET_AIRFRAME:
            note += f"; PIQP {100 * piqp:.1f} % of wall"
        rows.append(
            Row(name, f"batched N = {n}, vehicle-s per CPU-s", f"{cpu_rate:.1f}", n=str(n),
                target=f">= {THROUGHPUT_TARGET:g}" if formal else "-",
                ratio=f"{cpu_rate / scalar:.1f}x scalar", note=note)
        )  # fmt: skip
    rows.append(
        Row(name, "batched best N / scalar", f"{best / scalar:.1f}x",
            target=f">= {RATIO_TARGET:g}x" if formal else "-",
            ratio=f"{best / THROUGHPUT_TARGET:.2f}x of {THROUGHPUT_TARGET:g}",
            mark=mark(best >= THROUGHPUT_TARGET and best / scalar >= RATIO_TARGET, formal),
            note=f"best {best:.1f} vehicle-s per CPU-s")
    )  # fmt: skip
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Bench the batched engine (informational).")
    parser.add_argument("--quick", action="store_true", help="2 s flights, N up to 64")
    parser.add_argument("--airframe", action="append", metavar="NAME")
    parser.add_argument("--no-rss", action="store_true", help="skip the N = 1024 RSS run")
    parser.add_argument("--rss-child", nargs=3, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.rss_child:
        rss_child(args.rss_child[0], int(args.rss_child[1]), float(args.rss_child[2]))
        return 0
    duration_s = 2.0 if args.quick else 10.0
    sweep = QUICK_SWEEP if args.quick else SWEEP
    names = args.airframe or [TARGET_AIRFRAME, "hexa_x", "octo_x"]
    print("mavctl bench: batched engine" + (" (quick)" if args.quick else ""))
    print(machine_info())
    print(
        f"flight scenario, first {duration_s:g} s, flight gains, paper disturbances, FNTSMC; "
        f"targets (issue 17): {TARGET_AIRFRAME} >= {THROUGHPUT_TARGET:g} vehicle-s per CPU-s "
        f"at the best N and >= {RATIO_TARGET:g}x the scalar loop; RSS at N = 1024 <= "
        f"{RSS_TARGET_MB:g} MB"
    )
    print()
    t0 = time.perf_counter()
    rows: list[Row] = []
    for name in names:
        print(f"benchmarking {name} ...", file=sys.stderr, flush=True)
        rows += airframe_rows(name, sweep, duration_s)
    print("benchmarking RotorPy ...", file=sys.stderr, flush=True)
    peer, note = rotorpy_rate(min(duration_s, 5.0))
    rows.append(
        Row("rotorpy", "RotorPy Environment, vehicle-s per CPU-s",
            "" if peer is None else f"{peer:.1f}", n="1", note=note)
    )  # fmt: skip
    if not args.no_rss and not args.quick:
        print("measuring RSS at N = 1024 ...", file=sys.stderr, flush=True)
        rss = rss_mb(TARGET_AIRFRAME, 1024, 2.0)
        rows.append(
            Row(TARGET_AIRFRAME, "RSS at N = 1024 [MB]", f"{rss:.0f}", n="1024",
                target=f"<= {RSS_TARGET_MB:g}", ratio=f"{rss / RSS_TARGET_MB:.2f}x of target",
                mark=mark(rss <= RSS_TARGET_MB, True), note="peak RSS of a fresh process, 2 s")
        )  # fmt: skip
    print(format_table(rows))
    print()
    print(f"bench wall time {time.perf_counter() - t0:.1f} s{load_avg()} (informational, exit 0)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
