"""Bench of the closed loop: real-time factor of mavctl.experiments.scenarios.flight.

10 s (3 s with --quick) of take-off, hover and a position step, FlightController + the
6-DOF simulator, at sim_dt 1 ms (the target) and 0.5 ms; RTF = simulated s / wall s,
median of the runs, gc enabled (as deployed). See scripts/bench/__main__.py.
"""

from __future__ import annotations

import statistics
import time

from bench_common import RTF_TARGET, TARGET_AIRFRAMES, Row, Settings, load_case, mark

from mavctl.core.config import Airframe, Gains
from mavctl.experiments.scenarios import flight


def closed_loop_rtf(
    airframe: Airframe, gains: Gains, duration_s: float, sim_dt_s: float, runs: int
) -> list[float]:
    """Real-time factors of mavctl.experiments.scenarios.flight (gc enabled, as deployed)."""
    rtfs = []
    for _ in range(runs):
        t0 = time.perf_counter()
        flight(airframe, gains, duration_s=duration_s, sim_dt_s=sim_dt_s)
        rtfs.append(duration_s / (time.perf_counter() - t0))
    return rtfs


def rtf_rows(name: str, settings: Settings) -> list[Row]:
    """The real-time factor rows of one airframe (sim_dt 1 ms: the target; 0.5 ms)."""
    airframe, gains, _ = load_case(name)
    formal = name in TARGET_AIRFRAMES
    rows = []
    for sim_dt_s, targeted in ((0.001, True), (0.0005, False)):  # the target is at 1 ms
        rtfs = closed_loop_rtf(airframe, gains, settings.flight_s, sim_dt_s, settings.rtf_runs)
        rtf = statistics.median(rtfs)
        spread = f"{min(rtfs):.1f}-{max(rtfs):.1f}x over " if len(rtfs) > 1 else ""
        rows.append(
            Row(
                name,
                f"real-time factor, sim_dt {sim_dt_s * 1000:g} ms",
                median=f"{rtf:.1f}x",
                n=str(len(rtfs)),
                target=f">= {RTF_TARGET:g}x",
                ratio=f"{rtf / RTF_TARGET:.2f}x of target",
                mark=mark(rtf >= RTF_TARGET, formal and targeted),
                note=f"{spread}{len(rtfs)} run(s) of flight(), {settings.flight_s:g} s",
            )
        )
    return rows
