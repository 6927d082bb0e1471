"""`mavctl campaign` (mavctl.experiments.campaign): a spec is refused with its file, key and
reason before anything runs; a run is deterministic from the spec and its index; a run
that raises or passes its timeout is a row; a campaign stopped with SIGINT resumes without
flying a finished run again; a worker killed with SIGKILL loses only its running task.

The campaigns here are short (design-model steps of a few seconds, 2 workers on 127.0.0.1).
"""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import time
from dataclasses import replace
from pathlib import Path

import pytest

pytest.importorskip("distributed")
pq = pytest.importorskip("pyarrow.parquet")

from test_service import ENV, PY, ROOT  # noqa: E402

from mavctl.cli import main  # noqa: E402
from mavctl.core.controller import Law  # noqa: E402
from mavctl.experiments.campaign import runs as campaign_runs  # noqa: E402
from mavctl.experiments.campaign.runs import ROW_COLUMNS, make_tasks, run_one  # noqa: E402
from mavctl.experiments.campaign.spec import (  # noqa: E402
    CampaignSpecError,
    expand,
    load_campaign,
)

BASE = """name = "t"
scenarios = ["attitude-step"]
laws = ["fntsmc", "ntsmc"]
durations_s = [0.5]
seeds = {start = 0, count = 2}
"""


def _spec_file(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "spec.toml"
    path.write_text(text)
    return path


@pytest.mark.parametrize(
    ("text", "key", "reason"),
    [
        (BASE + "seed = 3\n", "seed", "unknown key"),
        (BASE + "[uncertainty]\nmass = [0.8, 1.2]\n", "uncertainty.mass", "unknown key"),
        (BASE + "[uncertainty]\nmass_scale = [1.2, 0.8]\n", "uncertainty.mass_scale",
         "bad range: lo must be <= hi"),
        (BASE + "[uncertainty]\nlatency_ms = [-1.0, 5.0]\n", "uncertainty.latency_ms[0]",
         "must be >= 0"),
        (BASE + "[uncertainty]\ninertia_scale = [0.7]\n", "uncertainty.inertia_scale",
         "must be a range"),
        (BASE + "timeout_s = 0\n", "timeout_s", "must be > 0"),
        (BASE.replace('"attitude-step"', '"attitude-stp"'), "scenarios[0]", "unknown scenario"),
        (BASE.replace('"ntsmc"', '"lqr"'), "laws[1]", "unknown law 'lqr'"),
        (BASE + 'airframes = ["quad_y"]\n', "airframes[0]", "no such airframes file"),
        (BASE + 'gains = ["fast"]\n', "gains[0]", "no such gains file"),
        (BASE.replace('"attitude-step"', '"hil-waypoints"') + 'airframes = ["quad_x"]\n',
         "airframes[0]", "needs a voltage-model airframe"),
        (BASE.replace("count = 2", "count = 0"), "seeds.count", "must be >= 1"),
        (BASE.replace("count = 2", "count = 2.0"), "seeds.count", "must be an integer"),
        (BASE.replace("[0.5]", "[]"), "durations_s", "non-empty list"),
    ],
)  # fmt: skip
def test_spec_refused_with_file_key_and_reason(tmp_path, text, key, reason):
    path = _spec_file(tmp_path, text)
    with pytest.raises(CampaignSpecError) as info:
        load_campaign(path)
    assert str(info.value).startswith(f"{path}: {key}: "), str(info.value)
    assert reason in str(info.value)


def test_cli_refuses_a_bad_spec_with_exit_2_before_running(tmp_path, capsys):
    path = _spec_file(tmp_path, BASE + "seed = 3\n")
    assert main(["campaign", str(path), "--out", str(tmp_path / "out")]) == 2
    assert f"{path}: seed: unknown key" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_shipped_specs_load_and_expand():
    """paper (the four laws on the four scenarios), robustness and sitl load and expand;
    the flight runs go in tasks of batch_size, the others of task_size."""
    paper = load_campaign("paper")
    assert paper.n_runs == 4 * 4 * 100 and set(paper.laws) == {law.value for law in Law}
    sizes = {}
    for task in make_tasks(expand(paper), paper.task_size, paper.batch_size):
        sizes.setdefault(task[0].scenario, set()).add(len(task))
    assert sizes["flight"] == {100, 4} and sizes["hil-waypoints"] == {4}  # px4/se3: 4
    robust = expand(load_campaign("robustness"))
    assert len(robust) == 400
    for run in robust:
        assert 0.8 <= run.mass_scale <= 1.2 and 0.7 <= run.inertia_scale <= 1.3
        assert 0.5 <= run.motor_tau_scale <= 2.0
    assert load_campaign("sitl").scenarios == ("sitl-mission",)


def test_expansion_is_deterministic_and_laws_share_a_seeds_plant(tmp_path):
    path = _spec_file(tmp_path, BASE + "[uncertainty]\ninertia_scale = [0.7, 1.3]\n")
    a, b = expand(load_campaign(path)), expand(load_campaign(path))
    assert a == b and [r.run_index for r in a] == list(range(4))
    by = {(r.law, r.seed): r for r in a}
    for seed in (0, 1):  # a paired comparison: the same plant for both laws
        assert by["fntsmc", seed].inertia_scale == by["ntsmc", seed].inertia_scale
    assert by["fntsmc", 0].inertia_scale != by["fntsmc", 1].inertia_scale
    assert all(r.mass_scale == 1.0 for r in a)  # the attitude step has no use for m


def test_same_index_gives_the_same_row(tmp_path):
    path = _spec_file(
        tmp_path,
        BASE.replace('"attitude-step"', '"flight"').replace("[0.5]", "[1.0]")
        + "[uncertainty]\nmass_scale = [0.8, 1.2]\nmotor_tau_scale = [0.5, 2.0]\n",
    )
    run = expand(load_campaign(path))[3]
    first, again = run_one(run), run_one(expand(load_campaign(path))[3])
    assert first["outcome"] == "ok", first["error"]
    assert [c for c, _ in ROW_COLUMNS] == list(first)
    for column in ("settling_time_s", "peak_error", "rms_error", "final_error", "energy_N2s"):
        x, y = first[column], again[column]
        assert x == y or (math.isnan(x) and math.isnan(y)), column
    assert first["ca2_counts"] == again["ca2_counts"] and first["energy_N2s"] > 0
    assert 0 < first["peak_tilt_deg"] < 10


def test_a_raising_run_and_a_timed_out_run_are_rows(tmp_path, monkeypatch):
    run = expand(load_campaign(_spec_file(tmp_path, BASE)))[0]

    def raises(*_):
        raise ZeroDivisionError("the plant broke")

    def spins(*_):
        while True:  # pure Python: the timeout's exception lands between two bytecodes
            time.sleep(0.01)

    monkeypatch.setitem(campaign_runs.SCENARIO_RUNNERS, "attitude-step", raises)
    row = run_one(run)
    assert row["outcome"] == "error" and row["error"] == "ZeroDivisionError: the plant broke"
    assert math.isnan(row["peak_error"]) and row["run_index"] == 0
    monkeypatch.setitem(campaign_runs.SCENARIO_RUNNERS, "attitude-step", spins)
    row = run_one(replace(run, timeout_s=0.2))
    assert row["outcome"] == "timeout" and "timeout_s = 0.2 s" in row["error"]
    assert 0.2 <= row["wall_time_s"] < 2.0


def test_tasks_share_scenario_and_airframe(tmp_path):
    text = BASE.replace('["attitude-step"]', '["attitude-step", "position-step"]')
    runs = expand(load_campaign(_spec_file(tmp_path, text)))
    tasks = make_tasks(runs, 3)
    assert [len(t) for t in tasks] == [3, 1, 3, 1]
    assert all(len({(r.scenario, r.airframe) for r in t}) == 1 for t in tasks)
    assert sorted(r.run_index for t in tasks for r in t) == list(range(8))


# --------------------------------------------------------------------------- on Dask

# each run about 0.3 s of wall time (the attitude step's 1 kHz law for 10 s)
SLOW = """name = "slow"
scenarios = ["attitude-step"]
laws = ["fntsmc"]
durations_s = [10.0]
seeds = {{start = 0, count = {n}}}
timeout_s = 120.0
"""


def _start(spec: Path, out: Path) -> subprocess.Popen:
    return subprocess.Popen(
        PY + ["campaign", str(spec), "--workers", "2", "--out", str(out)],
        env=ENV,
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _wait_parts(out: Path, n: int, proc: subprocess.Popen, timeout_s: float = 60.0) -> None:
    end = time.monotonic() + timeout_s
    while len(list((out / "runs").glob("part-*.parquet"))) < n:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, "no part files"
        time.sleep(0.02)


def _rows(out: Path) -> list[dict]:
    return pq.read_table(out / "runs").to_pylist()


def test_sigint_halfway_then_resume_flies_each_run_once(tmp_path):
    spec, out, n = _spec_file(tmp_path, SLOW.format(n=10)), tmp_path / "out", 10
    proc = _start(spec, out)
    _wait_parts(out, 2, proc)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    first = {r["run_index"]: (r["wall_time_s"], r["worker"]) for r in _rows(out)}
    assert 2 <= len(first) < n, "SIGINT came too late to test a resume"
    again = _start(spec, out)
    stdout, err = again.communicate(timeout=120)
    assert again.returncode == 0, err
    assert f"{len(first)} skipped" in stdout and f"{n - len(first)} runs flown" in stdout
    rows = _rows(out)
    assert not list((out / "runs").glob(".tmp-*"))  # a part cut short by SIGINT: removed
    assert sorted(r["run_index"] for r in rows) == list(range(n))  # each exactly once
    assert all(r["outcome"] == "ok" for r in rows)
    for r in rows:  # the finished runs were not flown again
        if r["run_index"] in first:
            assert (r["wall_time_s"], r["worker"]) == first[r["run_index"]]


def _descendants(pid: int) -> list[int]:
    parents: dict[int, int] = {}
    for entry in Path("/proc").iterdir():
        if entry.name.isdigit():
            try:
                stat = (entry / "stat").read_text()
            except OSError:
                continue
            parents[int(entry.name)] = int(stat.rsplit(")", 1)[1].split()[1])
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        kids = [c for c, pp in parents.items() if pp == p]
        out += kids
        todo += kids
    return out


def _worker_pids(pid: int) -> list[int]:
    """The Dask worker processes under the CLI (multiprocessing's spawned children)."""
    found = []
    for child in _descendants(pid):
        try:
            cmd = Path(f"/proc/{child}/cmdline").read_bytes().replace(b"\0", b" ")
        except OSError:
            continue
        if b"multiprocessing" in cmd and b"resource_tracker" not in cmd:
            found.append(child)
    return found


def test_a_worker_killed_mid_run_loses_only_that_run(tmp_path):
    spec, out, n = _spec_file(tmp_path, SLOW.format(n=6)), tmp_path / "out", 6
    proc = _start(spec, out)
    _wait_parts(out, 1, proc)
    workers = _worker_pids(proc.pid)
    assert len(workers) == 2, workers
    os.kill(workers[0], signal.SIGKILL)  # both workers are busy: it dies in a run
    stdout, err = proc.communicate(timeout=120)
    assert proc.returncode == 0, err
    rows = _rows(out)
    assert sorted(r["run_index"] for r in rows) == list(range(n)), stdout
    assert all(r["outcome"] == "ok" for r in rows), [r["error"] for r in rows]
    assert json.loads(rows[0]["ca2_counts"]) == {}


def test_report_subcommand_calls_the_report_module(tmp_path, monkeypatch, capsys):
    """`mavctl campaign report DIR [DIR ...] [--out OUT] [--table]` is report.main(DIR,
    OUT, table_only=, also=the other DIRs), imported when used; without the module it says
    what is missing and exits 2."""
    import sys
    import types

    calls = []
    fake = types.ModuleType("mavctl.experiments.campaign.report")
    fake.main = lambda d, out, **kw: calls.append((d, out, kw)) or 0
    monkeypatch.setitem(sys.modules, "mavctl.experiments.campaign.report", fake)
    assert main(["campaign", "report", str(tmp_path), "--out", str(tmp_path / "r")]) == 0
    assert calls == [(tmp_path, tmp_path / "r", {"table_only": False, "also": []})]
    calls.clear()
    assert main(["campaign", "report", str(tmp_path), str(tmp_path / "b"), "--table"]) == 0
    assert calls == [
        (tmp_path, tmp_path / "report", {"table_only": True, "also": [tmp_path / "b"]})
    ]
    monkeypatch.setitem(sys.modules, "mavctl.experiments.campaign.report", None)  # missing
    assert main(["campaign", "report", str(tmp_path)]) == 2
    assert "mavctl.experiments.campaign.report" in capsys.readouterr().err


def test_out_folder_of_another_campaign_is_refused(tmp_path):
    from mavctl.experiments.campaign.engine import pending_tasks

    out = tmp_path / "out"
    spec = load_campaign(_spec_file(tmp_path, BASE))
    tasks, skipped = pending_tasks(spec, out)
    assert sum(len(t) for t in tasks) == 4 and skipped == 0
    assert pending_tasks(replace(spec, timeout_s=5.0), out)[1] == 0  # a timeout is no change
    other = load_campaign(_spec_file(tmp_path, BASE.replace("count = 2", "count = 3")))
    with pytest.raises(CampaignSpecError, match="holds the rows of another campaign"):
        pending_tasks(other, out)


def test_rows_of_other_runs_are_refused_even_without_campaign_json(tmp_path):
    """A folder of rows written before OUT/campaign.json existed (or with it deleted):
    each row's run_index must still name the same run, else the spec is refused."""
    from mavctl.experiments.campaign.engine import CAMPAIGN_FILE, pending_tasks, write_part

    out = tmp_path / "out"
    spec = load_campaign(_spec_file(tmp_path, BASE))
    runs = expand(spec)
    write_part(out, [run_one(runs[0])])
    assert pending_tasks(spec, out)[1] == 1  # the same runs: resumed
    (out / CAMPAIGN_FILE).unlink()
    wider = load_campaign(_spec_file(tmp_path, BASE.replace('"ntsmc"', '"px4", "ntsmc"')))
    assert pending_tasks(wider, out)[1] == 1  # run 0 is still fntsmc seed 0
    (out / CAMPAIGN_FILE).unlink()
    other = load_campaign(
        _spec_file(tmp_path, BASE.replace('["fntsmc", "ntsmc"]', '["ntsmc", "fntsmc"]'))
    )
    with pytest.raises(CampaignSpecError, match="run 0 is fntsmc attitude-step seed 0"):
        pending_tasks(other, out)


def test_readme_has_the_spec_keys_table():
    """The README's campaign key table is spec.markdown_table() (regenerate it with
    `python -m mavctl.experiments.campaign.spec`)."""
    from mavctl.experiments.campaign.spec import markdown_table

    assert markdown_table().strip() in (ROOT / "README.md").read_text()


@pytest.mark.parametrize("scenario", ["attitude-step", "position-step"])
def test_every_law_flies_the_design_model_steps(tmp_path, scenario):
    """The baselines' step blocks are built for the run's nominal airframe: each law's
    step is flown ("ok") and settles in its band."""
    laws = ", ".join(f'"{law.value}"' for law in Law)
    text = BASE.replace('["fntsmc", "ntsmc"]', f"[{laws}]").replace("[0.5]", "[10.0]")
    spec = load_campaign(_spec_file(tmp_path, text.replace('"attitude-step"', f'"{scenario}"')))
    rows = [run_one(run) for run in expand(spec) if run.seed == 0]
    assert {r["law"] for r in rows} == {law.value for law in Law}
    for row in rows:
        assert row["outcome"] == "ok", row["error"]
        assert row["settling_time_s"] < 8.0, row  # px4's position step: 6.4 s
