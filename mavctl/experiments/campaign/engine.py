"""`mavctl campaign`: the runs of a spec on a Dask cluster, rows to Parquet as they finish.

Cluster: an in-process ``distributed.LocalCluster`` on 127.0.0.1 (one worker process per
core, one thread each: a run is pure Python, the GIL makes threads useless) unless an
address of a running scheduler is given (``dask scheduler`` + ``dask worker``,
dask-jobqueue, dask-kubernetes: workers need only mavctl installed).

Results: ``OUT/runs/part-<first run_index>-<n>.parquet``, one file per completed task,
written to a temporary name in the same folder and renamed (atomic on POSIX), so a file
that exists is whole. At start the finished run_index values are read back from the part
files and those runs skipped (whatever their outcome): running the same command again
resumes. OUT/campaign.json holds the runs' fingerprint; a folder holding another
campaign's rows is refused, as their run_index would mean other runs. A SIGINT (Ctrl-C)
cancels what is queued and returns with everything finished on disk. A worker that dies
loses only the task it was running: the scheduler reruns it elsewhere (its nanny restarts
the process).
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import signal
import sys
import threading
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, TextIO

# Dask distributed: the scheduler, workers and futures (LocalCluster or a remote cluster);
# pyarrow: the Parquet dataset of rows (typed columns, appendable part files, read back
# for resume and by the report); tqdm: the progress bar with its ETA
import pyarrow as pa
import pyarrow.parquet as pq
from distributed import Client, LocalCluster, as_completed
from tqdm import tqdm

from mavctl.experiments.campaign.runs import ROW_COLUMNS, fly_task, make_tasks, run_one_failed
from mavctl.experiments.campaign.spec import CampaignSpec, CampaignSpecError, RunSpec, expand

RUNS_DIR = "runs"
CAMPAIGN_FILE = "campaign.json"  # the spec's name, run count and fingerprint
_ARROW = {str: pa.string(), int: pa.int64(), float: pa.float64()}
ROW_SCHEMA = pa.schema([(name, _ARROW[kind]) for name, kind in ROW_COLUMNS])


@dataclass(frozen=True)
class CampaignSummary:
    """What a campaign call did: runs in the spec, skipped (already on disk), flown now,
    by outcome, and whether it was interrupted; wall time [s]."""

    total: int
    skipped: int
    flown: int
    outcomes: dict[str, int]
    interrupted: bool
    wall_time_s: float


def completed_indices(out: Path) -> set[int]:
    """run_index values of the rows already written under out/runs (whole files only)."""
    folder = out / RUNS_DIR
    done: set[int] = set()
    for part in sorted(folder.glob("part-*.parquet")):
        table = pq.read_table(part, columns=["run_index"])
        done.update(table.column("run_index").to_pylist())
    return done


_IDENTITY = ("run_index", "campaign", "scenario", "airframe", "law", "gains", "seed")


def check_rows_are_these_runs(out: Path, runs: list[RunSpec]) -> None:
    """Refuse (CampaignSpecError) a folder whose rows are not these runs: a row's run_index
    must name a run of the same campaign, scenario, airframe, law, gains and seed. This
    holds even where OUT/campaign.json is missing (rows written before it existed)."""
    for part in sorted((out / RUNS_DIR).glob("part-*.parquet")):
        for row in pq.read_table(part, columns=list(_IDENTITY)).to_pylist():
            i = row["run_index"]
            ours = asdict(runs[i]) if 0 <= i < len(runs) else None
            if ours is None or any(row[k] != ours[k] for k in _IDENTITY[1:]):
                raise CampaignSpecError(
                    f"{out}: {part.name}: run {i} is {row['law']} {row['scenario']} seed "
                    f"{row['seed']} there, not a run of this spec: give another --out"
                )


def write_part(out: Path, rows: list[dict[str, Any]]) -> Path:
    """rows -> out/runs/part-<first index>-<n>.parquet, atomically (tmp + rename)."""
    folder = out / RUNS_DIR
    folder.mkdir(parents=True, exist_ok=True)
    rows = sorted(rows, key=lambda r: r["run_index"])
    final = folder / f"part-{rows[0]['run_index']:08d}-{len(rows)}.parquet"
    tmp = folder / f".tmp-{uuid.uuid4().hex}.parquet"  # not matched by part-*.parquet
    table = pa.Table.from_pylist(rows, schema=ROW_SCHEMA)
    pq.write_table(table, tmp)
    os.replace(tmp, final)
    return final


def failed_row(run: RunSpec, exc: BaseException) -> dict[str, Any]:
    """The row of a run whose task never returned (its workers died every time)."""
    return run_one_failed(run, f"{type(exc).__name__}: {exc}")


def _clean_tmp(out: Path) -> None:
    for tmp in (out / RUNS_DIR).glob(".tmp-*.parquet"):
        tmp.unlink(missing_ok=True)


def _client(scheduler: str | None, workers: int | None) -> tuple[Client, LocalCluster | None]:
    if scheduler:
        return Client(scheduler), None
    cluster = LocalCluster(
        n_workers=workers or os.cpu_count() or 1,
        threads_per_worker=1,
        processes=True,
        host="127.0.0.1",
        dashboard_address="127.0.0.1:0",  # a free port: two campaigns may run side by side
        silence_logs=logging.ERROR,  # the workers' own warnings (a cancelled task) are noise
    )
    return Client(cluster), cluster


def fingerprint(runs: list[RunSpec]) -> str:
    """A digest of what the runs are (the timeout aside): a resume must be of the same."""
    text = json.dumps([{**asdict(r), "timeout_s": None} for r in runs], sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()


def check_same_campaign(out: Path, spec: CampaignSpec, runs: list[RunSpec]) -> None:
    """Record the campaign's fingerprint in OUT/campaign.json, or refuse (CampaignSpecError)
    rows of another spec there: resumed, their run_index would mean other runs."""
    path = out / CAMPAIGN_FILE
    ours = {"name": spec.name, "runs": len(runs), "fingerprint": fingerprint(runs)}
    if path.is_file():
        theirs = json.loads(path.read_text())
        if theirs.get("fingerprint") != ours["fingerprint"]:
            raise CampaignSpecError(
                f"{spec.source}: {out} holds the rows of another campaign "
                f"({theirs.get('name')!r}, {theirs.get('runs')} runs): give another --out"
            )
        return
    out.mkdir(parents=True, exist_ok=True)
    tmp = out / f".tmp-{uuid.uuid4().hex}.json"
    tmp.write_text(json.dumps(ours, indent=2) + "\n")
    os.replace(tmp, path)


def pending_tasks(spec: CampaignSpec, out: Path) -> tuple[list[list[RunSpec]], int]:
    """The tasks still to fly and the number of runs skipped (already written)."""
    runs = expand(spec)
    check_rows_are_these_runs(out, runs)
    check_same_campaign(out, spec, runs)
    done = completed_indices(out)
    return (
        make_tasks([r for r in runs if r.run_index not in done], spec.task_size, spec.batch_size),
        len(done),
    )


POLL_S = 0.05  # how often the loop looks for a SIGINT while no task completes [s]


@contextmanager
def _sigint() -> Iterator[threading.Event]:
    """An Event set by SIGINT while inside (main thread only; elsewhere never set). The
    loop checks it between completions: a KeyboardInterrupt raised wherever the main
    thread happens to be (inside Dask's or pyarrow's calls) was seen to be lost, and the
    campaign then ran on to the end."""
    stop = threading.Event()
    if threading.current_thread() is not threading.main_thread():
        yield stop
        return
    previous = signal.signal(signal.SIGINT, lambda *_: stop.set())
    try:
        yield stop
    finally:
        signal.signal(signal.SIGINT, previous)


def run_campaign(
    spec: CampaignSpec,
    out: Path,
    scheduler: str | None = None,
    workers: int | None = None,
    log: TextIO = sys.stderr,
    client: Client | None = None,
) -> CampaignSummary:
    """Fly every run of spec not yet under out, writing each task's rows when it completes.

    client: a connected Dask client to use (and leave open); None: one of our own, to
    `scheduler` or to a LocalCluster of `workers` processes, closed at the end."""
    t0 = time.perf_counter()
    tasks, skipped = pending_tasks(spec, out)  # refuses another campaign's folder first
    if (out / RUNS_DIR).is_dir():
        _clean_tmp(out)
    n_pending = sum(len(t) for t in tasks)
    print(
        f"campaign {spec.name}: {spec.n_runs} runs, {skipped} already in {out / RUNS_DIR}, "
        f"{n_pending} to fly in {len(tasks)} tasks",
        file=log,
        flush=True,
    )
    outcomes: dict[str, int] = {}
    flown, interrupted = 0, False
    if not tasks:
        return CampaignSummary(spec.n_runs, skipped, 0, {}, False, time.perf_counter() - t0)
    own = client is None
    cluster = None
    if client is None:
        client, cluster = _client(scheduler, workers)
    futures = []
    try:
        if own:
            print(f"dask dashboard: {client.dashboard_link}", file=log, flush=True)
        by_key = {}
        for task in tasks:
            key = f"{spec.name}-{task[0].run_index}-{uuid.uuid4().hex[:8]}"
            by_key[key] = task
            futures.append(client.submit(fly_task, task, key=key, pure=False))
        with tqdm(total=n_pending, unit="run", file=log, smoothing=0.1) as bar, _sigint() as stop:
            pending = as_completed(futures)
            while pending.count() and not stop.is_set():
                done = pending.next_batch(block=False)
                if not done:
                    stop.wait(POLL_S)
                for future in done:
                    try:
                        rows = future.result()
                    except Exception as exc:  # the task failed (KilledWorker): rows say so
                        rows = [failed_row(run, exc) for run in by_key[future.key]]
                    write_part(out, rows)
                    for row in rows:
                        outcomes[row["outcome"]] = outcomes.get(row["outcome"], 0) + 1
                    flown += len(rows)
                    bar.update(len(rows))
            interrupted = stop.is_set()
    except KeyboardInterrupt:  # a SIGINT outside the loop (or not in the main thread)
        interrupted = True
    finally:
        if interrupted:
            print(f"\ncampaign {spec.name}: interrupted; {flown} runs written", file=log,
                  flush=True)  # fmt: skip
            client.cancel(futures, force=True)
        if own:
            client.close()
        if cluster is not None:
            cluster.close()
    return CampaignSummary(
        spec.n_runs, skipped, flown, outcomes, interrupted, time.perf_counter() - t0
    )
