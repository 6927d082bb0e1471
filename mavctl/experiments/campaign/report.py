"""`mavctl campaign report DIR`: a campaign's result rows as a Markdown summary, PNG
distributions, the paper's claims as pass rates over the seeds, and the law comparison table.

Input: the rows of DIR/runs/part-*.parquet, one per run (the campaign row contract:
campaign, run_index, scenario, airframe, law, gains, seed, the uncertainty draws, outcome,
error, the metrics, extra JSON, ...). A missing metric is NaN.

Groups: law x airframe x scenario x campaign (the campaign's name: several DIRs can be
reported together, e.g. the paper's and the robustness campaign in one table).

Statistics (distributions, comparison table) are over the runs whose outcome is "ok";
NaN values are left out and every figure says how many it used: n = values / runs.

Success: outcome "ok" and settled (a finite settling_time_s).

Claims, each as pass / total over the seeds, per scenario and airframe:
- pairwise, "FNTSMC settles faster than NTSMC" and "FNTSMC's peak error below NTSMC's"
  (not on the design-model steps, whose peak is the initial step), and the same of FNTSMC
  against px4 and se3 when their runs are present. A pair is two
  runs with the same inputs except the law (`run_inputs`: scenario, airframe, gains, seed
  and the uncertainty draws), from any of the campaigns reported together. Never settling
  (NaN) is slower than any time; a NaN peak error leaves the pair out of the total
  (counted as "no metric"). A run without its partner (the other law's run not in the
  dataset yet) is counted as unpaired.
- per run, "HIL roll/pitch peaks < 5 deg" on hil-waypoints: extra.peaks_below_5_deg when
  the row has it, else peak_tilt_deg < PEAK_LIMIT_DEG.
A pair or run with an outcome other than "ok" fails its claims and is listed.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from collections import defaultdict
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from mavctl.experiments.hil import PEAK_LIMIT_DEG


class ReportError(ValueError):
    """A dataset the report cannot read: the path and the reason."""


DRAW_COLUMNS = ("mass_scale", "inertia_scale", "motor_tau_scale", "rho_F_N", "rho_T_Nm")
METRIC_COLUMNS = (
    "settling_time_s",
    "peak_error",
    "rms_error",
    "final_error",
    "peak_tilt_deg",
    "energy_N2s",
    "ca2_fallback_share",
)
REQUIRED_COLUMNS = (
    "campaign",
    "run_index",
    "scenario",
    "airframe",
    "law",
    "gains",
    "seed",
    *DRAW_COLUMNS,
    "latency_ms",
    "outcome",
    "error",
    *METRIC_COLUMNS,
    "ca2_counts",
    "extra",
)

LAW_ORDER = ("fntsmc", "ntsmc", "px4", "se3")
LAW_NAMES = {"fntsmc": "FNTSMC", "ntsmc": "NTSMC", "px4": "PX4", "se3": "SE(3)"}
SCENARIO_ORDER = ("attitude-step", "position-step", "flight", "hil-waypoints", "sitl-mission")
HIL_SCENARIO = "hil-waypoints"
OK = "ok"


@dataclass(frozen=True)
class RunRow:
    """One run's result row, typed (units as in the row contract: [s], [m] or MRP norm [-]
    for attitude-step, [deg], [N^2 s]); metrics NaN when missing."""

    campaign: str
    run_index: int
    scenario: str
    airframe: str
    law: str
    gains: str
    seed: int
    draws: tuple[float, ...]  # DRAW_COLUMNS then latency_ms [-, -, -, N, N m, ms]
    outcome: str
    error: str
    settling_time_s: float
    peak_error: float
    rms_error: float
    final_error: float
    peak_tilt_deg: float
    energy_N2s: float
    ca2_fallback_share: float
    ca2_counts: Mapping[str, int] = field(default_factory=dict)  # CA2 status -> steps
    extra: Mapping[str, object] = field(default_factory=dict)

    @property
    def ok(self) -> bool:
        return self.outcome == OK

    @property
    def settled(self) -> bool:
        return self.ok and math.isfinite(self.settling_time_s)

    def describe(self) -> str:
        """'run 12 (ntsmc, quad_x, seed 3): error: ValueError: ...' for failure lists."""
        what = f"run {self.run_index} ({self.law}, {self.airframe}, seed {self.seed})"
        if self.ok:
            return what
        error = " ".join(self.error.split())  # one line, for lists and table cells
        return f"{what}: {self.outcome}: {error}" if error else f"{what}: {self.outcome}"


GroupKey = tuple[str, str, str, str]  # (campaign, scenario, airframe, law)


def group_key(row: RunRow) -> GroupKey:
    return (row.campaign, row.scenario, row.airframe, row.law)


def run_inputs(row: RunRow) -> tuple:
    """The run's inputs except its law: two rows with equal run_inputs are a pair.

    Not the campaign: the baselines campaign flies the paper's scenarios and seeds (the
    draws come from the seed alone), so its px4 and se3 runs pair with the paper's FNTSMC.
    """
    # NaN != NaN: a draw left NaN would pair with nothing
    draws = tuple(None if math.isnan(d) else d for d in row.draws)
    return (row.scenario, row.airframe, row.gains, row.seed, draws)


# ---- reading ----------------------------------------------------------------------------


def _float(value: object) -> float:
    return math.nan if value is None else float(value)


def _row(record: Mapping[str, object], where: str) -> RunRow:
    missing = [c for c in REQUIRED_COLUMNS if c not in record]
    if missing:
        raise ReportError(f"{where}: missing columns {', '.join(missing)}")
    extra, ca2_counts = (_json_object(record[c], f"{where}: {c}") for c in ("extra", "ca2_counts"))
    return RunRow(
        campaign=str(record["campaign"]),
        run_index=int(record["run_index"]),
        scenario=str(record["scenario"]),
        airframe=str(record["airframe"]),
        law=str(record["law"]),
        gains=str(record["gains"]),
        seed=int(record["seed"]),
        draws=tuple(_float(record[c]) for c in (*DRAW_COLUMNS, "latency_ms")),
        outcome=str(record["outcome"]),
        error=str(record["error"] or ""),
        **{c: _float(record[c]) for c in METRIC_COLUMNS},
        ca2_counts={str(k): int(v) for k, v in ca2_counts.items()},
        extra=extra,
    )


def _json_object(text: object, where: str) -> dict:
    """A JSON object column ("" or null = {}); ReportError when it is not one."""
    try:
        value = json.loads(text) if text else {}
    except json.JSONDecodeError as exc:
        raise ReportError(f"{where} is not JSON ({exc})") from None
    if not isinstance(value, dict):
        raise ReportError(f"{where} is not a JSON object: {text!r}")
    return value


@dataclass(frozen=True)
class Dataset:
    """A campaign's rows, one per run index, where they came from, and how many rows of
    an index already seen were set aside (duplicates)."""

    rows: tuple[RunRow, ...]
    source: str
    duplicates: int = 0


def rows_from(data: object, source: str = "rows") -> Dataset:
    """The Dataset of a pyarrow Table or an iterable of row dicts.

    A run index recorded twice (a task rescheduled after its worker died, say) keeps its
    "ok" row, else its last, and counts as a duplicate. Raises ReportError(source: reason)
    when there is no row.
    """
    records = data.to_pylist() if hasattr(data, "to_pylist") else list(data)
    rows = [_row(r, f"{source}: row {i}") for i, r in enumerate(records)]
    if not rows:
        raise ReportError(f"{source}: no result rows")
    kept: dict[tuple[str, int], RunRow] = {}
    for row in rows:
        key = (row.campaign, row.run_index)
        if key not in kept or not kept[key].ok:
            kept[key] = row
    ordered = sorted(kept.values(), key=lambda r: (r.campaign, r.run_index))
    return Dataset(tuple(ordered), source, len(rows) - len(kept))


def load(dir: Path) -> Dataset:
    """The rows of dir/runs/*.parquet; ReportError(path: reason) when there are none."""
    dir = Path(dir)
    runs = dir / "runs"
    if not dir.is_dir():
        raise ReportError(f"{dir}: no such campaign directory")
    if not runs.is_dir():
        raise ReportError(f"{runs}: no runs directory (not a campaign --out directory?)")
    if not any(runs.glob("*.parquet")):
        raise ReportError(f"{runs}: no Parquet files (no run has completed)")
    try:
        import pyarrow as pa
        import pyarrow.dataset as ds
    except ImportError:
        raise ReportError(
            f"{runs}: reading Parquet needs pyarrow: pip install 'mavctl-fntsmc[campaign]'"
        ) from None
    try:
        table = ds.dataset(runs, format="parquet").to_table()
    except (pa.ArrowException, OSError) as exc:
        raise ReportError(f"{runs}: cannot read the dataset: {exc}") from None
    missing = [c for c in REQUIRED_COLUMNS if c not in table.column_names]
    if missing:
        raise ReportError(f"{runs}: missing columns {', '.join(missing)}")
    return rows_from(table, str(runs))


def load_all(dirs: Sequence[Path]) -> Dataset:
    """Several campaign directories as one Dataset (e.g. the paper's and the robustness
    campaign for the README's one table); their groups stay apart by campaign name."""
    parts = [load(d) for d in dirs]
    rows = tuple(r for p in parts for r in p.rows)
    return Dataset(rows, ", ".join(p.source for p in parts), sum(p.duplicates for p in parts))


# ---- statistics ------------------------------------------------------------------------


@dataclass(frozen=True)
class Stats:
    """Order statistics of one metric over a group; NaN left out (n_valid of n)."""

    n: int
    n_valid: int
    median: float
    p95: float
    min: float
    max: float


def stats(values: Sequence[float]) -> Stats:
    x = np.asarray(values, dtype=float)
    v = x[np.isfinite(x)]
    if v.size == 0:
        return Stats(x.size, 0, math.nan, math.nan, math.nan, math.nan)
    return Stats(
        x.size,
        v.size,
        float(np.median(v)),
        float(np.percentile(v, 95)),
        float(v.min()),
        float(v.max()),
    )


@dataclass(frozen=True)
class Success:
    """Runs of a group, those with outcome ok, and those ok and settled."""

    runs: int
    ok: int
    settled: int


def _rank(order: Sequence[str], name: str) -> tuple[int, str]:
    """Known names in their table's order, then the others alphabetically."""
    return (order.index(name) if name in order else len(order), name)


def groups(rows: Sequence[RunRow]) -> dict[GroupKey, list[RunRow]]:
    """Rows by (campaign, scenario, airframe, law), in the report's order: scenario, then
    campaign (in the order the rows name them: the DIRs' order), airframe, law."""
    campaigns = tuple(dict.fromkeys(r.campaign for r in rows))
    out: dict[GroupKey, list[RunRow]] = defaultdict(list)
    for row in rows:
        out[group_key(row)].append(row)

    def order(key: GroupKey) -> tuple:
        campaign, scenario, airframe, law = key
        return (
            _rank(SCENARIO_ORDER, scenario),
            _rank(campaigns, campaign),
            airframe,
            _rank(LAW_ORDER, law),
        )

    return {k: out[k] for k in sorted(out, key=order)}


def success(rows: Sequence[RunRow]) -> Success:
    return Success(len(rows), sum(r.ok for r in rows), sum(r.settled for r in rows))


def metric_stats(rows: Sequence[RunRow], column: str) -> Stats:
    """Stats of one metric column over the group's ok runs."""
    return stats([getattr(r, column) for r in rows if r.ok])


# ---- claims ----------------------------------------------------------------------------


def _settles_before(a: float, b: float) -> bool | None:
    """a settles before b; NaN = never settles, slower than any time."""
    if math.isnan(a):
        return False
    return math.isnan(b) or a < b


def _below(a: float, b: float) -> bool | None:
    """a < b; None (not comparable) when either is missing."""
    if math.isnan(a) or math.isnan(b):
        return None
    return a < b


@dataclass(frozen=True)
class PairClaim:
    """'{a} <verb> {b}' on one metric of paired runs; better(a, b) -> pass, fail or None;
    not made on the scenarios in not_on."""

    text: str
    column: str
    better: Callable[[float, float], bool | None]
    not_on: tuple[str, ...] = ()


DESIGN_STEPS = ("attitude-step", "position-step")
PAIR_CLAIMS = (
    PairClaim("{a} settles faster than {b}", "settling_time_s", _settles_before),
    # a step's peak error is its initial error, the same for every law: no claim there
    PairClaim("{a}'s peak error below {b}'s", "peak_error", _below, not_on=DESIGN_STEPS),
)
# (a, b): the paper's comparison (Sec. IV), then FNTSMC against the baselines
LAW_PAIRS = (("fntsmc", "ntsmc"), ("fntsmc", "px4"), ("fntsmc", "se3"))


def _hil_peaks_below(row: RunRow) -> bool | None:
    """Sec. IV-B, Fig. 7: every waypoint's roll and pitch peak < PEAK_LIMIT_DEG."""
    flag = row.extra.get("peaks_below_5_deg")
    if isinstance(flag, bool):
        return flag
    return None if math.isnan(row.peak_tilt_deg) else row.peak_tilt_deg < PEAK_LIMIT_DEG


@dataclass(frozen=True)
class RunClaim:
    """A claim on each run of a scenario, per law: '<text> ({law})'; a failure is listed
    with the run's value of column."""

    text: str
    scenario: str
    holds: Callable[[RunRow], bool | None]
    column: str


RUN_CLAIMS = (
    RunClaim(
        f"HIL roll/pitch peaks < {PEAK_LIMIT_DEG:g} deg",
        HIL_SCENARIO,
        _hil_peaks_below,
        "peak_tilt_deg",
    ),
)


@dataclass(frozen=True)
class ClaimResult:
    """A claim over one scenario and airframe: passed of total; no_metric (left out, NaN)
    and unpaired runs not in total; failures lists the runs that failed it."""

    claim: str
    campaign: str
    scenario: str
    airframe: str
    passed: int
    total: int
    no_metric: int = 0
    unpaired: int = 0
    failures: tuple[str, ...] = ()

    @property
    def rate(self) -> float:
        return self.passed / self.total if self.total else math.nan


def law_name(law: str) -> str:
    return LAW_NAMES.get(law, law.upper())


def _tally(
    claim: str, where: tuple[str, str, str], outcomes: Iterable[tuple[bool | None, str]]
) -> ClaimResult:
    passed = total = no_metric = 0
    failures: list[str] = []
    for verdict, who in outcomes:
        if verdict is None:
            no_metric += 1
            continue
        total += 1
        passed += verdict
        if not verdict:
            failures.append(who)
    return ClaimResult(claim, *where, passed, total, no_metric, 0, tuple(failures))


def pair_claims(rows: Sequence[RunRow]) -> list[ClaimResult]:
    """PAIR_CLAIMS x LAW_PAIRS, per (scenario, airframe) where both laws ran, over the
    campaigns of their runs (named "paper + baselines" when the two laws' differ)."""
    by_place: dict[tuple[str, str], dict[str, dict[tuple, list[RunRow]]]] = defaultdict(
        lambda: defaultdict(lambda: defaultdict(list))
    )
    for row in rows:
        by_place[(row.scenario, row.airframe)][row.law][run_inputs(row)].append(row)
    results = []
    for scenario, airframe in sorted(by_place, key=lambda w: (_rank(SCENARIO_ORDER, w[0]), w)):
        laws = by_place[(scenario, airframe)]
        for a, b in LAW_PAIRS:
            if a not in laws or b not in laws:
                continue
            pairs, unpaired = _pairs(laws[a], laws[b])
            members = [r for law in (a, b) for runs in laws[law].values() for r in runs]
            campaign = " + ".join(dict.fromkeys(r.campaign for r in members))
            for claim in (c for c in PAIR_CLAIMS if scenario not in c.not_on):
                text = claim.text.format(a=law_name(a), b=law_name(b))
                verdicts = (_pair_verdict(claim, ra, rb) for ra, rb in pairs)
                res = _tally(text, (campaign, scenario, airframe), verdicts)
                results.append(dataclasses.replace(res, unpaired=unpaired))
    return results


def _pairs(
    a: Mapping[tuple, list[RunRow]], b: Mapping[tuple, list[RunRow]]
) -> tuple[list[tuple[RunRow, RunRow]], int]:
    """Runs of law a and law b with the same run_inputs, and the count of those left over."""
    pairs: list[tuple[RunRow, RunRow]] = []
    unpaired = 0
    for key in a.keys() | b.keys():
        ra, rb = a.get(key, []), b.get(key, [])
        pairs.extend(zip(ra, rb, strict=False))
        unpaired += abs(len(ra) - len(rb))
    pairs.sort(key=lambda p: (p[0].campaign, p[0].run_index))
    return pairs, unpaired


def _pair_verdict(claim: PairClaim, a: RunRow, b: RunRow) -> tuple[bool | None, str]:
    failed = [r for r in (a, b) if not r.ok]
    if failed:
        return False, "; ".join(r.describe() for r in failed)
    va, vb = getattr(a, claim.column), getattr(b, claim.column)
    who = f"seed {a.seed}: runs {a.run_index} ({a.law}) {va:.4g}, {b.run_index} ({b.law}) {vb:.4g}"
    return claim.better(va, vb), who


def run_claims(rows: Sequence[RunRow]) -> list[ClaimResult]:
    """RUN_CLAIMS per (campaign, scenario, airframe, law) group of their scenario."""
    results = []
    for (campaign, scenario, airframe, law), members in groups(rows).items():
        for claim in RUN_CLAIMS:
            if scenario != claim.scenario:
                continue
            verdicts = (
                (claim.holds(r), f"{r.describe()}: {claim.column} {getattr(r, claim.column):.4g}")
                if r.ok
                else (False, r.describe())
                for r in members
            )
            text = f"{claim.text} ({law_name(law)})"
            results.append(_tally(text, (campaign, scenario, airframe), verdicts))
    return results


def claims(rows: Sequence[RunRow]) -> list[ClaimResult]:
    """Every claim the rows can answer: the pairwise ones, then the per-run ones."""
    return pair_claims(rows) + run_claims(rows)


# ---- comparison table ------------------------------------------------------------------

# the error's unit per scenario (row contract: MRP norm for attitude-step, else metres)
ERROR_UNITS = {"attitude-step": "MRP norm [-]"}
DEFAULT_ERROR_UNIT = "[m]"


def error_unit(scenario: str) -> str:
    return ERROR_UNITS.get(scenario, DEFAULT_ERROR_UNIT)


@dataclass(frozen=True)
class ComparisonRow:
    """One law on one scenario set: medians / p95s and the success rate."""

    key: GroupKey
    peak_error: Stats
    peak_tilt_deg: Stats
    energy_N2s: Stats
    success: Success
    settling_time_s: Stats
    rms_error: Stats


def comparison(rows: Sequence[RunRow]) -> list[ComparisonRow]:
    return [
        ComparisonRow(
            key,
            metric_stats(members, "peak_error"),
            metric_stats(members, "peak_tilt_deg"),
            metric_stats(members, "energy_N2s"),
            success(members),
            metric_stats(members, "settling_time_s"),
            metric_stats(members, "rms_error"),
        )
        for key, members in groups(rows).items()
    ]


# ---- Markdown ----------------------------------------------------------------------------


def num(x: float) -> str:
    """4 significant figures, whole numbers from 10^4 on, '–' for NaN."""
    if not math.isfinite(x):
        return "–"
    return f"{x:.0f}" if abs(x) >= 1e4 else f"{x:.4g}"


def _count(s: Stats) -> str:
    return "" if s.n_valid == s.n else f" (n={s.n_valid}/{s.n})"


def median_p95(s: Stats) -> str:
    """'median / p95', with '(n=valid/runs)' when NaN were left out."""
    return f"{num(s.median)} / {num(s.p95)}{_count(s)}"


def rate(k: int, n: int) -> str:
    return f"{k}/{n} ({100.0 * k / n:.0f} %)" if n else "0/0"


def _cell(text: str) -> str:
    return text.replace("|", "\\|").replace("\n", " ")


def table(header: Sequence[str], body: Iterable[Sequence[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(_cell(c) for c in row) + " |" for row in body]
    return "\n".join(lines)


def _scenario_label(campaign: str, scenario: str) -> str:
    """'flight (robustness)': the scenario first, so one scenario's campaigns sort together."""
    return f"{scenario} ({campaign})"


def comparison_markdown(rows: Sequence[ComparisonRow]) -> str:
    """The README's comparison table: per scenario set (scenario (campaign)), airframe and
    law, median / p95 of the settling time, the RMS and the peak error (a design-model
    step's peak is its initial step), peak tilt and control energy, and the success rate
    (ok and settled)."""
    header = (
        "scenario set",
        "airframe",
        "law",
        "settling [s] median / p95",
        "RMS error median / p95",
        "peak error median / p95",
        "peak tilt [deg] median / p95",
        "energy [N² s] median / p95",
        "success (ok, settled)",
    )
    body = [
        (
            _scenario_label(c.key[0], c.key[1]),
            c.key[2],
            law_name(c.key[3]),
            median_p95(c.settling_time_s),
            f"{median_p95(c.rms_error)} {error_unit(c.key[1])}",
            f"{median_p95(c.peak_error)} {error_unit(c.key[1])}",
            median_p95(c.peak_tilt_deg),
            median_p95(c.energy_N2s),
            rate(c.success.settled, c.success.runs),
        )
        for c in rows
    ]
    return table(header, body)


def claims_markdown(results: Sequence[ClaimResult]) -> str:
    """claim, scenario, airframe, pass, total, rate (and what was left out)."""
    header = ("claim", "scenario", "airframe", "pass", "total", "rate", "left out")
    body = []
    for c in results:
        left = [f"{c.no_metric} no metric"] * bool(c.no_metric)
        left += [f"{c.unpaired} unpaired"] * bool(c.unpaired)
        body.append(
            (
                c.claim,
                _scenario_label(c.campaign, c.scenario),
                c.airframe,
                str(c.passed),
                str(c.total),
                "–" if not c.total else f"{100.0 * c.rate:.0f} %",
                ", ".join(left),
            )
        )
    return table(header, body)


@dataclass(frozen=True)
class Metric:
    """A distribution the report plots: row column, title, unit (None: the error's)."""

    column: str
    title: str
    unit: str | None


DISTRIBUTIONS = (
    Metric("settling_time_s", "settling time", "[s]"),
    Metric("peak_error", "peak error", None),
    Metric("rms_error", "RMS error", None),
    Metric("peak_tilt_deg", "peak tilt", "[deg]"),
    Metric("energy_N2s", "control energy ∫Σf_i² dt", "[N² s]"),
    Metric("ca2_fallback_share", "CA2 fallback share", "[-]"),
)


# (metric column, scenario) -> a claim's bound drawn on that panel
LIMITS = {("peak_tilt_deg", HIL_SCENARIO): (PEAK_LIMIT_DEG, "Fig. 7: peaks < 5 deg")}


def _unit(metric: Metric, scenario: str) -> str:
    return metric.unit if metric.unit is not None else error_unit(scenario)


def distribution_markdown(metric: Metric, grouped: Mapping[GroupKey, list[RunRow]]) -> str:
    header = ("scenario", "airframe", "law", "n", "median", "p95", "min", "max", "unit")
    body = []
    for (campaign, scenario, airframe, law), members in grouped.items():
        s = metric_stats(members, metric.column)
        body.append(
            (
                _scenario_label(campaign, scenario),
                airframe,
                law_name(law),
                f"{s.n_valid}/{s.n}",
                num(s.median),
                num(s.p95),
                num(s.min),
                num(s.max),
                _unit(metric, scenario),
            )
        )
    return table(header, body)


def success_markdown(grouped: Mapping[GroupKey, list[RunRow]]) -> str:
    header = ("scenario", "airframe", "law", "runs", "ok", "settled", "success")
    body = []
    for (campaign, scenario, airframe, law), members in grouped.items():
        s = success(members)
        body.append(
            (
                _scenario_label(campaign, scenario),
                airframe,
                law_name(law),
                str(s.runs),
                str(s.ok),
                str(s.settled),
                rate(s.settled, s.runs),
            )
        )
    return table(header, body)


def ca2_markdown(grouped: Mapping[GroupKey, list[RunRow]]) -> str:
    """CA2's status counts summed over each group's runs (steps per status)."""
    header = ("scenario", "airframe", "law", "CA2 steps by status")
    body = []
    for (campaign, scenario, airframe, law), members in grouped.items():
        total: dict[str, int] = defaultdict(int)
        for r in members:
            for status, n in r.ca2_counts.items():
                total[status] += n
        counts = ", ".join(f"{k} {n}" for k, n in sorted(total.items())) or "–"
        body.append((_scenario_label(campaign, scenario), airframe, law_name(law), counts))
    return table(header, body)


def failures_markdown(rows: Sequence[RunRow]) -> str:
    header = ("run", "scenario", "airframe", "law", "seed", "outcome", "error")
    body = [
        (
            str(r.run_index),
            _scenario_label(r.campaign, r.scenario),
            r.airframe,
            law_name(r.law),
            str(r.seed),
            r.outcome,
            r.error[:200],
        )
        for r in rows
        if not r.ok
    ]
    return table(header, body) if body else "None: every run's outcome is ok."


def plot_file(metric: Metric) -> str:
    return f"{metric.column}.png"


FAILURES_LISTED = 20  # per claim; the rest are counted


def _failed_claims_markdown(results: Sequence[ClaimResult]) -> str:
    lines = []
    for c in results:
        listed = "; ".join(c.failures[:FAILURES_LISTED])
        more = len(c.failures) - FAILURES_LISTED
        tail = f"; and {more} more" if more > 0 else ""
        where = f"{_scenario_label(c.campaign, c.scenario)}, {c.airframe}"
        lines.append(f"- {c.claim} ({where}): {listed}{tail}")
    return "\n".join(lines)


def summary_markdown(data: Dataset) -> str:
    """The whole summary.md; the PNGs it names are written beside it by write_report."""
    rows = data.rows
    grouped = groups(rows)
    outcomes: dict[str, int] = defaultdict(int)
    for r in rows:
        outcomes[r.outcome] += 1
    campaigns = sorted({r.campaign for r in rows})
    results = claims(rows)
    failed_claims = [c for c in results if c.failures]
    duplicates = f"; {data.duplicates} repeated rows of a run index set aside" * bool(
        data.duplicates
    )
    parts = [
        f"# Campaign report: {', '.join(campaigns)}",
        f"{len(rows)} runs from `{data.source}` ("
        + ", ".join(f"{n} {k}" for k, n in sorted(outcomes.items()))
        + f"{duplicates}). Statistics are over the runs whose outcome is ok; missing metrics "
        "(NaN) are left out, n = values used / runs. Success = outcome ok and settled.",
        "## Comparison",
        comparison_markdown(comparison(rows)),
        "## The paper's claims",
        "Pass rates over the seeds. A pair is two runs with the same inputs (scenario, "
        "airframe, gains, seed, uncertainty draws) except the law, from any of the campaigns "
        "reported; never settling is slower "
        "than any time; a run whose outcome is not ok fails its claims.",
        claims_markdown(results) if results else "No claim applies to these runs.",
    ]
    if failed_claims:
        parts += ["### Failures of the claims", _failed_claims_markdown(failed_claims)]
    parts += ["## Success rates", success_markdown(grouped), "## Distributions"]
    for metric in DISTRIBUTIONS:
        parts += [
            f"### {metric.title}",
            distribution_markdown(metric, grouped),
            f"![{metric.title}]({plot_file(metric)})",
        ]
    parts += ["## CA2 status counts", ca2_markdown(grouped)]
    parts += ["## Runs that did not complete", failures_markdown(rows)]
    return "\n\n".join(parts) + "\n"


# ---- files -------------------------------------------------------------------------------


def _panels(metric: Metric, grouped: Mapping[GroupKey, list[RunRow]]) -> tuple[dict, dict, dict]:
    """plot_distribution's panels {scenario set: [(label, law, finite values)]}, y labels
    and LIMITS."""
    panels: dict[str, list] = defaultdict(list)
    ylabels: dict[str, str] = {}
    limits: dict[str, tuple[float, str]] = {}
    for (campaign, scenario, airframe, law), members in grouped.items():
        x = np.array([getattr(r, metric.column) for r in members if r.ok], dtype=float)
        v = x[np.isfinite(x)]
        panel = _scenario_label(campaign, scenario)
        panels[panel].append((f"{airframe}\n{law_name(law)}\nn={v.size}/{x.size}", law, v))
        ylabels[panel] = f"{metric.title} {_unit(metric, scenario)}"
        if (metric.column, scenario) in LIMITS:
            limits[panel] = LIMITS[(metric.column, scenario)]
    return panels, ylabels, limits


def write_report(data: Dataset, out: Path) -> list[Path]:
    """out/summary.md and one PNG per DISTRIBUTIONS metric; returns the files written."""
    from mavctl.experiments.campaign.plots import plot_distribution

    out.mkdir(parents=True, exist_ok=True)
    grouped = groups(data.rows)
    files = []
    for metric in DISTRIBUTIONS:
        panels, ylabels, limits = _panels(metric, grouped)
        path = out / plot_file(metric)
        files.append(plot_distribution(panels, ylabels, metric.title, path, limits))
    summary = out / "summary.md"
    summary.write_text(summary_markdown(data))
    return [summary, *files]


def main(
    dir: Path, out: Path | None = None, *, table_only: bool = False, also: Sequence[Path] = ()
) -> int:
    """`mavctl campaign report DIR [DIR ...] [--out OUT] [--table]`.

    Writes OUT (default DIR/report)/summary.md and the PNGs over the rows of DIR and the
    `also` directories, or with table_only prints just the comparison table (Markdown, for
    the README) to stdout. 0 on success, 2 on a ReportError (printed to stderr).
    """
    dir = Path(dir)
    try:
        data = load_all([dir, *map(Path, also)])
    except ReportError as exc:
        print(f"mavctl: error: {exc}", file=sys.stderr)
        return 2
    if table_only:
        print(comparison_markdown(comparison(data.rows)))
        return 0
    out = Path(out) if out is not None else dir / "report"
    files = write_report(data, out)
    print(f"report: {files[0]} and {len(files) - 1} plots in {out}")
    return 0
