"""Controller memory over a long real-time hover (informational, not a test).

Usage::

    PYTHONPATH=. python scripts/bench/bench_memory.py                # 10 min
    PYTHONPATH=. python scripts/bench/bench_memory.py --minutes 2    # RSS at 1 vs 2 min

Flies bench_service.hover_realtime (``mavctl sim`` + ``mavctl run`` over loopback UDP, quad_x
with the flight gains at 1 kHz, armed and hovering at MIS_TAKEOFF_ALT) for --minutes of wall
time, sampling the controller's VmRSS from /proc/<pid>/status every 0.5 s (Linux only).
Prints its RSS at 1 minute and at the end (the last sample at or before each time, counted
from the controller's start), their difference and the growth rate between them, against
the issue's target: RSS after a 10-minute hover within RSS_GROWTH_MAX_MB of its value at 1
minute. Also the loop's steps and rate (the controller's --stats-json), so a stalled run is
seen. Exit status 0 whatever the figures.
"""

from __future__ import annotations

import argparse
import math
import shutil
import sys
import tempfile
from collections.abc import Sequence
from pathlib import Path

from bench_service import RealtimeResult, hover_realtime

from mavctl.experiments.demo import DemoError

RSS_GROWTH_MAX_MB = 2.0  # issue 13: RSS at 10 min within this of RSS at 1 min [MB]
FIRST_S = 60.0  # the reference sample [s since the controller's start]


def rss_at(res: RealtimeResult, t_s: float) -> float:
    """The last VmRSS sample [MB] taken at or before t_s [s] (NaN if none)."""
    before = [mb for t, mb in zip(res.rss_t_s, res.rss_mb, strict=True) if t <= t_s]
    return before[-1] if before else math.nan


def report(res: RealtimeResult, minutes: float) -> str:
    end_s = minutes * 60.0
    first, last = rss_at(res, FIRST_S), rss_at(res, end_s)
    growth = last - first
    rate_kb_s = 1024.0 * growth / (end_s - FIRST_S) if end_s > FIRST_S else math.nan
    s = res.stats
    loop = (
        f"{s['steps']} steps at {s['achieved_rate_hz']:.1f} Hz"
        if "achieved_rate_hz" in s
        else "no loop statistics"
    )
    verdict = "PASS" if abs(growth) <= RSS_GROWTH_MAX_MB else "MISS"
    if minutes != 10.0:
        verdict = f"({verdict}: the target is for 10 min)"
    return "\n".join(
        (
            f"controller real-time hover, {minutes:g} min ({loop}; max altitude "
            f"{res.max_alt_m:.2f} m, last {res.last_alt_m:.2f} m)",
            f"  {f'RSS at {FIRST_S / 60:g} min':<16}{first:8.2f} MB",
            f"  {f'RSS at {minutes:g} min':<16}{last:8.2f} MB",
            f"  {'difference':<16}{growth:+8.2f} MB ({rate_kb_s:+.2f} kB/s); peak VmHWM "
            f"{res.hwm_mb:.2f} MB; {len(res.rss_mb)} samples",
            f"  target: within {RSS_GROWTH_MAX_MB:g} MB after 10 min  {verdict}",
        )
    )


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--minutes", type=float, default=10.0, help="hover length [min], > 1")
    parser.add_argument("--out", type=Path, help="keep the process logs in this folder")
    args = parser.parse_args(argv)
    if not args.minutes > FIRST_S / 60.0:
        parser.error(f"--minutes must be > {FIRST_S / 60:g}")
    out = args.out or Path(tempfile.mkdtemp(prefix="mavctl_mem_"))
    out.mkdir(parents=True, exist_ok=True)
    try:
        res = hover_realtime(args.minutes * 60.0, out)
    except DemoError as exc:
        print(f"error: {exc} (logs in {out})")
        return 0
    print(report(res, args.minutes))
    if args.out is None:
        shutil.rmtree(out, ignore_errors=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
