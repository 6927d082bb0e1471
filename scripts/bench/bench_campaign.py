"""Bench of `mavctl campaign` (mavctl.experiments.campaign, rows "campaign"; needs the
extra `campaign`): the 6-DOF flight for 10 s of vehicle time per run (take-off, hover,
the position step), one run per task, on an in-process LocalCluster on 127.0.0.1 started
and warmed up (mavctl imported in every worker) before the clock starts.

- overhead: (workers x campaign wall time - sum of the runs' own wall times) / that sum,
  i.e. scheduling, serialisation and writing the Parquet parts, as a share of the runs'
  own time [%] (target <= 5 %, issue 16), with 2 workers;
- throughput 2 workers / 1 worker (runs/s ratio; target >= 1.8x on 2 cores);
- runs/s and vehicle-seconds per wall-second per worker, with 2 workers.
Alone: PYTHONPATH=. python scripts/bench/bench_campaign.py [--runs N].
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path

from bench_common import Row, mark

FLIGHT_S = 10.0  # vehicle time per run [s]
OVERHEAD_MAX_PCT = 5.0
SPEEDUP_MIN = 1.8


def _spec(runs: int):
    from mavctl.experiments.campaign.spec import load_campaign

    text = (
        'name = "bench"\nscenarios = ["flight"]\nlaws = ["fntsmc"]\n'
        f"durations_s = [{FLIGHT_S}]\nseeds = {{start = 0, count = {runs}}}\n"
    )
    path = Path(tempfile.mkdtemp(prefix="mavctl-bench-campaign-")) / "bench.toml"
    path.write_text(text)
    return load_campaign(path)


def _warm() -> None:
    import mavctl.experiments.campaign.runs  # noqa: F401 - the import a first task pays


def campaign_figures(workers: int, runs: int) -> dict[str, float]:
    """One campaign of `runs` 10 s flights on `workers` processes: wall [s], the runs'
    own wall time summed [s], runs, vehicle seconds."""
    import pyarrow.parquet as pq
    from distributed import Client, LocalCluster

    from mavctl.experiments.campaign.engine import RUNS_DIR, run_campaign

    spec = _spec(runs)
    with (
        LocalCluster(
            n_workers=workers, threads_per_worker=1, host="127.0.0.1", dashboard_address=None
        ) as cluster,
        Client(cluster) as client,
        tempfile.TemporaryDirectory(prefix="mavctl-bench-out-") as out,
        open("/dev/null", "w") as quiet,
    ):
        client.run(_warm)
        t0 = time.perf_counter()
        run_campaign(spec, Path(out), log=quiet, client=client)
        wall = time.perf_counter() - t0
        rows = pq.read_table(Path(out) / RUNS_DIR).to_pylist()
    assert len(rows) == runs and all(r["outcome"] == "ok" for r in rows), rows
    return {
        "wall_s": wall,
        "own_s": sum(r["wall_time_s"] for r in rows),
        "runs": float(runs),
        "vehicle_s": sum(r["duration_s"] for r in rows),
        "workers": float(workers),
    }


def campaign_rows(runs: int = 16) -> list[Row]:
    """The campaign rows (module doc): 1 worker, then 2."""
    try:
        import distributed  # noqa: F401
        import pyarrow  # noqa: F401
    except ImportError:
        return [Row("campaign", "campaign rows", note="extra 'campaign' not installed")]
    one, two = campaign_figures(1, runs // 2), campaign_figures(2, runs)
    overhead = (two["workers"] * two["wall_s"] - two["own_s"]) / two["own_s"] * 100.0
    rate1, rate2 = one["runs"] / one["wall_s"], two["runs"] / two["wall_s"]
    speedup = rate2 / rate1
    per_worker = two["vehicle_s"] / two["wall_s"] / two["workers"]
    return [
        Row(
            "campaign",
            f"overhead, {FLIGHT_S:g} s flights, 2 workers",
            median=f"{overhead:.1f} %",
            n=str(int(two["runs"])),
            target=f"<= {OVERHEAD_MAX_PCT:g} %",
            ratio=f"{overhead / OVERHEAD_MAX_PCT:.2f}x of target",
            mark=mark(overhead <= OVERHEAD_MAX_PCT, True),
            note=f"wall {two['wall_s']:.1f} s x 2 vs runs' own {two['own_s']:.1f} s",
        ),
        Row(
            "campaign",
            "throughput 2 / 1 workers",
            median=f"{speedup:.2f}x",
            n=f"{int(one['runs'])}+{int(two['runs'])}",
            target=f">= {SPEEDUP_MIN:g}x",
            ratio=f"{speedup / SPEEDUP_MIN:.2f}x of target",
            mark=mark(speedup >= SPEEDUP_MIN, True),
            note=f"{rate1:.2f} runs/s on 1 worker, {rate2:.2f} on 2",
        ),
        Row(
            "campaign",
            "runs/s, 2 workers",
            median=f"{rate2:.2f}",
            n=str(int(two["runs"])),
            note=f"{rate2 / 2:.2f} runs/s per worker",
        ),
        Row(
            "campaign",
            "vehicle-s per wall-s per worker",
            median=f"{per_worker:.1f}x",
            n=str(int(two["runs"])),
            note=f"2 workers; 1 worker: {one['vehicle_s'] / one['wall_s']:.1f}x",
        ),
    ]


if __name__ == "__main__":
    from bench_common import format_table, load_avg

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--runs", type=int, default=16, help="runs on 2 workers (half on 1)")
    args = parser.parse_args()
    print(format_table(campaign_rows(args.runs)))
    print(f"campaign bench{load_avg()}")
    sys.exit(0)
