"""Two campaigns' rows compared run by run: the same runs flown by two engines (batched and
scalar) or two versions of mavctl.

    PYTHONPATH=. python scripts/compare_campaigns.py DIR_A DIR_B [--rel-tol 1e-9]

Runs are matched on their inputs (mavctl.experiments.campaign.report.run_inputs plus the
law), not on run_index, so two specs listing the same runs in another order compare too.
Prints, per scenario, the matched runs, the engines on each side and the largest relative
difference of every metric; then the claims of both reports side by side. Exit 1 if a
matched metric differs by more than --rel-tol or a claim's pass count differs, 0 otherwise.
"""

from __future__ import annotations

import argparse
import math
import sys
from collections import defaultdict
from pathlib import Path

import pyarrow.dataset as ds

from mavctl.experiments.campaign.report import claims, load, run_inputs

METRICS = ("settling_time_s", "peak_error", "rms_error", "final_error", "peak_tilt_deg",
           "energy_N2s", "ca2_fallback_share")  # fmt: skip


def _rel(a: float, b: float) -> float:
    """|a - b| / max(|a|, |b|); 0 for two NaN (both "never" or "not applicable")."""
    if math.isnan(a) and math.isnan(b):
        return 0.0
    if math.isnan(a) or math.isnan(b):
        return math.inf
    scale = max(abs(a), abs(b))
    return 0.0 if scale == 0.0 else abs(a - b) / scale


def _engines(dir: Path) -> dict[int, str]:
    """run_index -> the engine that flew it (the report's rows do not keep it)."""
    table = ds.dataset(dir / "runs", format="parquet").to_table(columns=["run_index", "engine"])
    return dict(zip(table["run_index"].to_pylist(), table["engine"].to_pylist(), strict=True))


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("a", type=Path)
    ap.add_argument("b", type=Path)
    ap.add_argument("--rel-tol", type=float, default=1e-9)
    args = ap.parse_args(argv)
    rows_a, rows_b = load(args.a).rows, load(args.b).rows
    engine_a, engine_b = _engines(args.a), _engines(args.b)
    by_inputs = {(r.law, run_inputs(r)): r for r in rows_b}
    worst: dict[str, dict[str, float]] = defaultdict(lambda: dict.fromkeys(METRICS, 0.0))
    matched: dict[str, int] = defaultdict(int)
    engines: dict[str, set[tuple[str, str]]] = defaultdict(set)
    for a in rows_a:
        b = by_inputs.get((a.law, run_inputs(a)))
        if b is None or a.outcome != "ok" or b.outcome != "ok":
            continue
        matched[a.scenario] += 1
        engines[a.scenario].add((engine_a[a.run_index], engine_b[b.run_index]))
        for m in METRICS:
            worst[a.scenario][m] = max(worst[a.scenario][m], _rel(getattr(a, m), getattr(b, m)))
    bad = False
    print(f"runs: {len(rows_a)} in {args.a}, {len(rows_b)} in {args.b}")
    for scenario in sorted(matched):
        diffs = ", ".join(f"{m} {worst[scenario][m]:.1e}" for m in METRICS)
        pairs = ", ".join(f"{x} vs {y}" for x, y in sorted(engines[scenario]))
        print(f"{scenario}: {matched[scenario]} runs matched ({pairs}); largest relative "
              f"difference: {diffs}")  # fmt: skip
        bad |= any(v > args.rel_tol for v in worst[scenario].values())
    laws_b = {r.law for r in rows_b}
    common_a = [r for r in rows_a if r.law in laws_b]
    laws_a = {r.law for r in common_a}
    ca = {(c.claim, c.scenario, c.airframe): c for c in claims(common_a)}
    cb = {(c.claim, c.scenario, c.airframe): c for c in claims(
        [r for r in rows_b if r.law in laws_a])}  # fmt: skip
    for key in sorted(ca.keys() & cb.keys()):
        x, y = ca[key], cb[key]
        same = (x.passed, x.total) == (y.passed, y.total)
        bad |= not same
        print(f"claim {key[0]} ({key[1]}, {key[2]}): {x.passed}/{x.total} vs "
              f"{y.passed}/{y.total}{'' if same else '  DIFFERS'}")  # fmt: skip
    print("verdict:", "DIFFERENT" if bad else f"identical within {args.rel_tol:g}")
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
