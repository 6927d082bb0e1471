"""The `flight` scenario's task runner on the batched engine (mavctl.experiments.batched_flight).

A campaign task holds runs of one scenario and one airframe (runs.make_tasks). For
`flight`, the runs of the paper's laws (FNTSMC, NTSMC) that share the gains file and the
duration fly as one batch: `flight_batch` over N vehicles, each with its own seed, plant
airframe (the drawn mass, inertia and motor time constant) and disturbance bounds, keeping
running metrics only (record=False: memory O(N)). The rows are the scalar runner's
(ROW_COLUMNS) with engine "batched"; the baselines (px4, se3), which the batched engine
does not fly, go through runs.run_one as before.

The metrics are the scalar runner's up to rounding (tests/test_campaign_batched.py holds
them to 1e-9 relative): the trajectory is the same to 1e-6 m (tests/test_batched.py), the
energy is summed per step here and over the whole history there, and the peak tilt is
acos of the smallest cos(tilt) here, the largest acos there.

Each row's wall_time_s is its share of the batch's wall time (the batch time / N). The
batch has one deadline, the sum of its runs' timeout_s; past it every run of the batch is
a "timeout" row. A batch that raises is flown again run by run by the scalar runner
(engine "scalar"), so a defect of the batched engine costs time, never runs.
"""

from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import Any

from mavctl.core.controller import Law
from mavctl.experiments.batched_flight import flight_batch
from mavctl.experiments.campaign import runs as R
from mavctl.experiments.campaign.spec import RunSpec
from mavctl.model.loader import load_airframe, load_gains, resolve_params_path

BATCHED_LAWS = (Law.FNTSMC.value, Law.NTSMC.value)


def batchable(run: RunSpec) -> bool:
    """The batched engine flies this run: a `flight` of one of the paper's laws."""
    return run.scenario in BATCHED_RUNNERS and run.law in BATCHED_LAWS


def _batch_metrics(task: list[RunSpec]) -> list[R.Metrics]:
    """flight_batch over the task (one airframe, gains file and duration): one Metrics
    per run, in the task's order."""
    nominal = load_airframe(resolve_params_path(task[0].airframe, "airframes"))
    gains = load_gains(resolve_params_path(task[0].gains, "gains"))
    results = flight_batch(
        nominal,
        gains,
        [run.law for run in task],
        [run.seed for run in task],
        duration_s=task[0].duration_s,
        rho_F_N=[run.rho_F_N for run in task],
        rho_T_Nm=[run.rho_T_Nm for run in task],
        plant_airframes=[R.plant_airframe(nominal, run) for run in task],
        record=False,
    )
    out = []
    for res in results:
        s = res.summary()
        settling = s["settling_time_s"]
        out.append(
            R.Metrics(
                band=s["band"],
                settling_time_s=R.NAN if settling is None else float(settling),
                peak_error=float(s["peak_error"]),
                rms_error=float(s["rms_error"]),
                final_error=float(s["final_error"]),
                duration_s=float(s["duration_s"]),
                peak_tilt_deg=float(s["peak_tilt_deg"]),
                energy_N2s=float(s["energy_N2s"]),
                ca2_counts=dict(res.allocation_counts or {}),
            )
        )
    return out


def _rows(task: list[RunSpec], metrics: list[R.Metrics], wall_s: float) -> list[dict[str, Any]]:
    worker = R.worker_name()
    return [
        {
            **R.inputs(run),
            "outcome": "ok",
            "error": "",
            **R.metric_columns(m),
            "wall_time_s": wall_s / len(task),
            "worker": worker,
            "engine": "batched",
        }
        for run, m in zip(task, metrics, strict=True)
    ]


def run_batch(task: list[RunSpec]) -> list[dict[str, Any]]:
    """One batch (same airframe, gains and duration; FNTSMC/NTSMC) -> its rows."""
    t0 = time.perf_counter()
    try:
        with R.Deadline(sum(run.timeout_s for run in task)):
            metrics = _batch_metrics(task)
    except R.RunTimeout:
        limit = sum(run.timeout_s for run in task)
        error = f"RunTimeout: the batch of {len(task)} runs exceeded {limit:g} s"
        return [{**R.run_one_failed(run, error, "batched"), "outcome": "timeout"} for run in task]
    except Exception as exc:  # the batched engine failed: the scalar runner flies them
        print(f"batched flight failed ({type(exc).__name__}: {exc}): flying the {len(task)} "
              "runs one by one", file=sys.stderr, flush=True)  # fmt: skip
        return [R.run_one(run) for run in task]
    return _rows(task, metrics, time.perf_counter() - t0)


def run_flight_task(task: list[RunSpec]) -> list[dict[str, Any]]:
    """A `flight` task: batches of the paper's laws by (gains, duration), the rest scalar;
    the rows in the task's order."""
    batches: dict[tuple[str, float | None], list[RunSpec]] = {}
    scalar: list[RunSpec] = []
    for run in task:
        if run.law in BATCHED_LAWS:
            batches.setdefault((run.gains, run.duration_s), []).append(run)
        else:
            scalar.append(run)
    rows = [R.run_one(run) for run in scalar]
    for batch in batches.values():
        rows += run_batch(batch)
    order = {run.run_index: i for i, run in enumerate(task)}
    return sorted(rows, key=lambda row: order[row["run_index"]])


BATCHED_RUNNERS: dict[str, Callable[[list[RunSpec]], list[dict[str, Any]]]] = {
    "flight": run_flight_task,
}
