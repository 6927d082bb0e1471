"""The campaign's `flight` tasks on the batched engine (mavctl.experiments.campaign.batched):
the rows equal the scalar runner's, run by run, up to rounding, with engine "batched" for
the paper's laws and the baselines still flown by the scalar runner."""

from __future__ import annotations

import math

import pytest

from mavctl.experiments.campaign import batched
from mavctl.experiments.campaign.runs import ROW_COLUMNS, fly_task, make_tasks, run_one
from mavctl.experiments.campaign.spec import expand, load_campaign

SPEC = """name = "b"
scenarios = ["flight"]
laws = ["fntsmc", "ntsmc", "px4"]
durations_s = [4.0]
seeds = {start = 3, count = 3}
batch_size = 64

[uncertainty]
mass_scale = [0.8, 1.2]
inertia_scale = [0.7, 1.3]
motor_tau_scale = [0.5, 2.0]
rho_F_N = [0.0, 0.7]
"""
# what may differ between the two engines: rounding (the trajectories agree to 1e-6 m,
# tests/test_batched.py); the energy is summed per step there and over the history here
REL_TOL = 1e-9
METRICS = ("settling_time_s", "peak_error", "rms_error", "final_error", "peak_tilt_deg",
           "energy_N2s", "ca2_fallback_share", "duration_s", "band")  # fmt: skip
SAME = ("campaign", "run_index", "scenario", "airframe", "law", "gains", "seed", "mass_scale",
        "inertia_scale", "motor_tau_scale", "rho_F_N", "rho_T_Nm", "latency_ms", "outcome",
        "error", "ca2_counts", "extra")  # fmt: skip


@pytest.fixture(scope="module")
def task(tmp_path_factory):
    path = tmp_path_factory.mktemp("spec") / "b.toml"
    path.write_text(SPEC)
    spec = load_campaign(path)
    tasks = make_tasks(expand(spec), spec.task_size, spec.batch_size)
    # FNTSMC's and NTSMC's 6 runs in one batch; px4's 3 in tasks of task_size (1)
    assert sorted(len(t) for t in tasks) == [1, 1, 1, 6]
    return [run for t in tasks for run in t]  # one mixed task, as a bigger batch_size gives


def test_flight_tasks_go_to_the_batched_engine_and_match_the_scalar_rows(task):
    rows = fly_task(task)
    assert [r["run_index"] for r in rows] == [run.run_index for run in task]
    for run, row in zip(task, rows, strict=True):
        assert list(row) == [c for c, _ in ROW_COLUMNS]
        assert row["engine"] == ("batched" if run.law in ("fntsmc", "ntsmc") else "scalar")
        ref = run_one(run)
        assert ref["outcome"] == "ok", ref["error"]
        for key in SAME:
            assert row[key] == ref[key], (key, row[key], ref[key])
        for key in METRICS:
            a, b = row[key], ref[key]
            assert (math.isnan(a) and math.isnan(b)) or a == pytest.approx(b, rel=REL_TOL), (
                run.law, run.seed, key, a, b,
            )  # fmt: skip
    drawn = {(r["mass_scale"], r["seed"]) for r in rows}
    assert len({m for m, _ in drawn}) == 3  # three plants: the uncertainty reached both engines


def test_a_failing_batch_is_flown_by_the_scalar_runner(task, monkeypatch):
    """A defect of the batched engine costs time, never runs."""

    def broken(_task):
        raise FloatingPointError("broken on purpose")

    monkeypatch.setattr(batched, "_batch_metrics", broken)
    smc = [run for run in task if run.law == "fntsmc"][:1]
    rows = batched.run_flight_task(smc)
    assert [r["engine"] for r in rows] == ["scalar"] and rows[0]["outcome"] == "ok"
