"""One campaign run -> one result row (the columns of ROW_COLUMNS), and tasks of runs.

:func:`run_one` builds the plant's airframe with the run's drawn uncertainty
(``dataclasses.replace`` of the nominal :class:`mavctl.core.config.Airframe`: m, J, Tw
scaled; the controller keeps the nominal airframe), flies the scenario
(SCENARIO_RUNNERS, one small function per scenario) and computes the metrics:

- settling_time_s: the time after which the error norm stays inside ``band`` [s] (NaN: never);
- peak_error, rms_error, final_error: of the error norm, |rtilde| [m] or |p| (MRP) [-];
- peak_tilt_deg: the largest angle of z_B from the vertical (flight, SITL) or the largest
  |roll|, |pitch| (hil-waypoints) [deg]; NaN for the design-model steps;
- energy_N2s: integral of sum_i f_i^2 dt, CA2's objective [N^2 s] (rotor thrusts only);
- ca2_fallback_share: the share of CA2 steps whose status is neither INTERIOR_MIN_NORM
  nor OPTIMAL_QP; ca2_counts: the JSON of {status: count}.

A run that raises becomes a row with outcome "error" and the exception; one that runs past
its timeout_s [s of wall time] is stopped (RunTimeout raised in its thread) and becomes
outcome "timeout". Neither stops the campaign.

Tasks: :func:`make_tasks` groups runs sharing scenario and airframe into lists of at most
task_size (batch_size for the scenarios a batched engine flies: `flight`, see
mavctl.experiments.campaign.batched); TASK_RUNNERS maps a scenario to the function that
flies a task, before the batched engine's and the default :func:`run_task` (run_one over
the list, engine "scalar").
"""

from __future__ import annotations

import ctypes
import json
import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from mavctl.core.allocator2 import AllocationStatus
from mavctl.core.config import Airframe, Gains
from mavctl.experiments import hil, scenarios
from mavctl.experiments.campaign.spec import RunSpec
from mavctl.model.loader import load_airframe, load_gains, resolve_params_path

NAN = math.nan
_EXACT = (AllocationStatus.INTERIOR_MIN_NORM.value, AllocationStatus.OPTIMAL_QP.value)
SITL_BAND_M = 0.3  # the demo's waypoint acceptance radius [m]

# (column, type) of a row, in ROWS.md's order: the contract with the report and the
# batched engine (a metric that does not apply is NaN, never absent)
ROW_COLUMNS: tuple[tuple[str, type], ...] = (
    ("campaign", str),
    ("run_index", int),
    ("scenario", str),
    ("airframe", str),
    ("law", str),
    ("gains", str),
    ("seed", int),
    ("mass_scale", float),
    ("inertia_scale", float),
    ("motor_tau_scale", float),
    ("rho_F_N", float),
    ("rho_T_Nm", float),
    ("latency_ms", float),
    ("outcome", str),
    ("error", str),
    ("settling_time_s", float),
    ("band", float),
    ("peak_error", float),
    ("rms_error", float),
    ("final_error", float),
    ("peak_tilt_deg", float),
    ("energy_N2s", float),
    ("ca2_fallback_share", float),
    ("ca2_counts", str),
    ("extra", str),
    ("duration_s", float),
    ("wall_time_s", float),
    ("worker", str),
    ("engine", str),
)


class RunTimeout(Exception):
    """Raised inside a run's thread when it passes its timeout_s."""


@dataclass(frozen=True)
class Metrics:
    """A run's metrics (module doc); error norms in the scenario's unit."""

    band: float
    settling_time_s: float
    peak_error: float
    rms_error: float
    final_error: float
    duration_s: float
    peak_tilt_deg: float = NAN
    energy_N2s: float = NAN
    ca2_counts: dict[str, int] | None = None
    extra: dict[str, Any] | None = None


# --------------------------------------------------------------------------- plant


def plant_airframe(nominal: Airframe, run: RunSpec) -> Airframe:
    """The run's plant: m, J (every axis) and Tw scaled by the drawn multipliers."""
    act = replace(nominal.actuator, Tw_s=nominal.actuator.Tw_s * run.motor_tau_scale)
    J = tuple(j * run.inertia_scale for j in nominal.inertia_kg_m2)
    return replace(
        nominal,
        mass_kg=nominal.mass_kg * run.mass_scale,
        inertia_kg_m2=J,  # type: ignore[arg-type]
        actuator=act,
    )


def _settling(t: np.ndarray, e: np.ndarray, band: float) -> float:
    """The time after which e stays <= band [s]; NaN if it is outside at the last sample."""
    outside = np.nonzero(e > band)[0]
    if len(outside) == 0:
        return float(t[0])
    last = outside[-1]
    return NAN if last + 1 >= len(t) else float(t[last + 1])


def norm_metrics(t: np.ndarray, e: np.ndarray, band: float, **kw: Any) -> Metrics:
    return Metrics(
        band=band,
        settling_time_s=_settling(t, e, band),
        peak_error=float(e.max()),
        rms_error=float(np.sqrt(np.mean(e**2))),
        final_error=float(e[-1]),
        duration_s=float(t[-1] - t[0]),
        **kw,
    )


# --------------------------------------------------------------------------- scenarios


def _attitude_step(run: RunSpec, nominal: Airframe, plant: Airframe, gains: Gains) -> Metrics:
    res = scenarios.attitude_step(
        gains, nominal.inertia_kg_m2, run.law, run.seed, run.duration_s or 10.0,
        rho_T_Nm=run.rho_T_Nm, airframe=nominal, J_plant=plant.inertia_kg_m2,
    )  # fmt: skip
    return norm_metrics(res.t, res.error_norm, res.band)


def _position_step(run: RunSpec, nominal: Airframe, plant: Airframe, gains: Gains) -> Metrics:
    res = scenarios.position_step(
        gains, nominal.mass_kg, nominal.gravity_m_s2, run.law, run.seed,
        run.duration_s or 10.0, rho_F_N=run.rho_F_N, airframe=nominal, m_plant=plant.mass_kg,
    )  # fmt: skip
    return norm_metrics(res.t, res.error_norm, res.band)


def _flight(run: RunSpec, nominal: Airframe, plant: Airframe, gains: Gains) -> Metrics:
    res = scenarios.flight(
        nominal, gains, run.law, run.seed, run.duration_s,
        rho_F_N=run.rho_F_N, rho_T_Nm=run.rho_T_Nm, plant_airframe=plant,
    )  # fmt: skip
    dt = 1.0 / gains.attitude_rate_hz
    f = res.extra["thrust"]
    return norm_metrics(
        res.t, res.error_norm, res.band,
        peak_tilt_deg=float(np.degrees(res.extra["tilt_rad"].max())),
        energy_N2s=float(np.sum(f**2) * dt),  # integral of sum f_i^2 dt, CA2's objective
        ca2_counts=res.allocation_counts,
    )  # fmt: skip


def _hil_waypoints(run: RunSpec, nominal: Airframe, plant: Airframe, gains: Gains) -> Metrics:
    rec = hil.fly_hil_in_process(
        nominal, gains, run.law, run.seed, run.duration_s, plant_airframe=plant
    )
    m = hil.hil_metrics(rec)
    wps = m["waypoints"].values()
    peaks = [
        None if w["peak_roll_deg"] is None else max(w["peak_roll_deg"], w["peak_pitch_deg"])
        for w in wps
    ]
    extra = {
        "peaks_deg": peaks,
        "settling_s": [w["settling_time_s"] for w in wps],
        "peaks_below_5_deg": all(p is not None and p < hil.PEAK_LIMIT_DEG for p in peaks),
    }
    e = np.linalg.norm(rec.r_G - rec.rbar_G, axis=1)
    tilt = max(m["max_abs_roll_deg"], m["max_abs_pitch_deg"])
    return norm_metrics(rec.t_s, e, hil.SETTLING_BAND_M, peak_tilt_deg=tilt, extra=extra)


def _sitl_mission(run: RunSpec, nominal: Airframe, plant: Airframe, gains: Gains) -> Metrics:
    from mavctl.experiments.campaign.sitl import fly_sitl_mission

    return fly_sitl_mission(run, SITL_BAND_M)


ScenarioRunner = Callable[[RunSpec, Airframe, Airframe, Gains], Metrics]
SCENARIO_RUNNERS: dict[str, ScenarioRunner] = {
    "attitude-step": _attitude_step,
    "position-step": _position_step,
    "flight": _flight,
    "hil-waypoints": _hil_waypoints,
    "sitl-mission": _sitl_mission,
}


# --------------------------------------------------------------------------- one run


class Deadline:
    """Raise RunTimeout in the calling thread after timeout_s [s] unless cancelled first."""

    def __init__(self, timeout_s: float) -> None:
        self._thread_id = threading.get_ident()
        self._lock = threading.Lock()
        self._armed = True
        self._timer = threading.Timer(timeout_s, self._fire)
        self._timer.daemon = True

    def _fire(self) -> None:
        with self._lock:
            if self._armed:  # the run's thread is still in the run
                ctypes.pythonapi.PyThreadState_SetAsyncExc(
                    ctypes.c_ulong(self._thread_id), ctypes.py_object(RunTimeout)
                )

    def __enter__(self) -> Deadline:
        self._timer.start()
        return self

    def __exit__(self, *exc: object) -> None:
        with self._lock:
            self._armed = False
        self._timer.cancel()


def worker_name() -> str:
    """The Dask worker's address, or "local" outside a worker."""
    try:
        from distributed import get_worker

        return str(get_worker().address)
    except (ImportError, ValueError):
        return "local"


def inputs(run: RunSpec) -> dict[str, Any]:
    return {
        "campaign": run.campaign,
        "run_index": run.run_index,
        "scenario": run.scenario,
        "airframe": run.airframe,
        "law": run.law,
        "gains": run.gains,
        "seed": run.seed,
        "mass_scale": run.mass_scale,
        "inertia_scale": run.inertia_scale,
        "motor_tau_scale": run.motor_tau_scale,
        "rho_F_N": run.rho_F_N,
        "rho_T_Nm": run.rho_T_Nm,
        "latency_ms": run.latency_ms,
    }


def metric_columns(m: Metrics | None) -> dict[str, Any]:
    if m is None:
        keys = ("settling_time_s", "band", "peak_error", "rms_error", "final_error")
        return {
            **dict.fromkeys(keys, NAN),
            **dict.fromkeys(("peak_tilt_deg", "energy_N2s", "ca2_fallback_share"), NAN),
            "ca2_counts": "{}",
            "extra": "{}",
            "duration_s": NAN,
        }
    counts = m.ca2_counts or {}
    total = sum(counts.values())
    exact = sum(n for status, n in counts.items() if status in _EXACT)
    return {
        "settling_time_s": m.settling_time_s,
        "band": m.band,
        "peak_error": m.peak_error,
        "rms_error": m.rms_error,
        "final_error": m.final_error,
        "peak_tilt_deg": m.peak_tilt_deg,
        "energy_N2s": m.energy_N2s,
        "ca2_fallback_share": (total - exact) / total if total else NAN,
        "ca2_counts": json.dumps(counts, sort_keys=True),
        "extra": json.dumps(m.extra or {}, sort_keys=True),
        "duration_s": m.duration_s,
    }


def fly(run: RunSpec) -> Metrics:
    """The run's scenario on its plant (no timeout, exceptions propagate)."""
    nominal = load_airframe(resolve_params_path(run.airframe, "airframes"))
    gains = load_gains(resolve_params_path(run.gains, "gains"))
    return SCENARIO_RUNNERS[run.scenario](run, nominal, plant_airframe(nominal, run), gains)


def run_one(run: RunSpec, engine: str = "scalar") -> dict[str, Any]:
    """One row (ROW_COLUMNS) for the run: its inputs, metrics, outcome, wall time, worker."""
    t0 = time.perf_counter()
    metrics, outcome, error = None, "ok", ""
    try:
        with Deadline(run.timeout_s):
            metrics = fly(run)
    except RunTimeout:
        outcome, error = "timeout", f"RunTimeout: exceeded timeout_s = {run.timeout_s:g} s"
    except Exception as exc:  # any failure of a run is a row, never the campaign's end
        outcome, error = "error", f"{type(exc).__name__}: {exc}"
    return {
        **inputs(run),
        "outcome": outcome,
        "error": error,
        **metric_columns(metrics),
        "wall_time_s": time.perf_counter() - t0,
        "worker": worker_name(),
        "engine": engine,
    }


def run_one_failed(run: RunSpec, error: str, engine: str = "scalar") -> dict[str, Any]:
    """The row of a run that never ran to its end outside run_one (outcome "error")."""
    return {
        **inputs(run),
        "outcome": "error",
        "error": error,
        **metric_columns(None),
        "wall_time_s": NAN,
        "worker": "",
        "engine": engine,
    }


# --------------------------------------------------------------------------- tasks


def run_task(task: list[RunSpec]) -> list[dict[str, Any]]:
    """The default task runner: run_one over the task, one after the other."""
    return [run_one(run) for run in task]


TaskRunner = Callable[[list[RunSpec]], list[dict[str, Any]]]
TASK_RUNNERS: dict[str, TaskRunner] = {}
"""scenario -> its task runner, for the scenarios that have their own (a batched engine);
the others use run_task."""


def task_runner(scenario: str) -> TaskRunner:
    """TASK_RUNNERS' entry, else the batched engine's (campaign.batched), else run_task."""
    from mavctl.experiments.campaign.batched import BATCHED_RUNNERS  # it imports this module

    return TASK_RUNNERS.get(scenario) or BATCHED_RUNNERS.get(scenario, run_task)


def batchable(run: RunSpec) -> bool:
    """True for a run the batched engine flies (its tasks take batch_size runs)."""
    from mavctl.experiments.campaign.batched import batchable as batched_engine_flies

    return batched_engine_flies(run)


def fly_task(task: list[RunSpec]) -> list[dict[str, Any]]:
    """A task (one scenario) through its scenario's runner: what a Dask worker calls."""
    return task_runner(task[0].scenario)(task)


def make_tasks(
    runs: list[RunSpec], task_size: int, batch_size: int | None = None
) -> list[list[RunSpec]]:
    """Runs grouped by (scenario, airframe) in index order, chunks of at most task_size,
    or of batch_size for the runs the batched engine flies (batchable; None: task_size)."""
    groups: dict[tuple[str, str, bool], list[RunSpec]] = {}
    for run in runs:
        batch = bool(batch_size) and batchable(run)
        groups.setdefault((run.scenario, run.airframe, batch), []).append(run)
    tasks = []
    for (_, _, batch), group in groups.items():
        size = batch_size if batch else task_size
        tasks += [group[i : i + size] for i in range(0, len(group), size)]
    return tasks
