"""Loop statistics of the controller process: rate, period jitter, overruns, compute time."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np


class LoopStats:
    """Collects one sample per control step.

    period_s: nominal period [s]. For every step `record(t_start, compute_s)` takes the
    step's start on the loop's clock [s] and the time spent computing it [s]. Jitter is
    |actual period - nominal|; an overrun is a step whose compute time exceeded the period
    or that started a whole period late.
    """

    def __init__(self, period_s: float, clock: str) -> None:
        self.period_s = period_s
        self.clock = clock
        self._starts: list[float] = []
        self._compute: list[float] = []
        self.overruns = 0

    def record(self, t_start: float, compute_s: float, late_s: float = 0.0) -> None:
        self._starts.append(t_start)
        self._compute.append(compute_s)
        if compute_s > self.period_s or late_s > self.period_s:
            self.overruns += 1

    @property
    def steps(self) -> int:
        return len(self._starts)

    def summary(self) -> dict:
        n = len(self._starts)
        out: dict = {"clock": self.clock, "steps": n, "nominal_rate_hz": 1.0 / self.period_s}
        if n < 2:
            return out
        starts = np.asarray(self._starts)
        periods = np.diff(starts)
        jitter = np.abs(periods - self.period_s) * 1e6
        compute = np.asarray(self._compute) * 1e6
        span = starts[-1] - starts[0]
        out.update(
            achieved_rate_hz=(n - 1) / span if span > 0 else float("nan"),
            jitter_p50_us=float(np.percentile(jitter, 50)),
            jitter_p99_us=float(np.percentile(jitter, 99)),
            overruns=self.overruns,
            overrun_fraction=self.overruns / n,
            compute_median_us=float(np.median(compute)),
            compute_p99_us=float(np.percentile(compute, 99)),
            compute_max_us=float(compute.max()),
        )
        return out

    def format(self) -> str:
        s = self.summary()
        if "achieved_rate_hz" not in s:
            return f"loop ({s['clock']}): {s['steps']} steps"
        return (
            f"loop ({s['clock']}): {s['steps']} steps, rate {s['achieved_rate_hz']:.1f} Hz "
            f"(nominal {s['nominal_rate_hz']:.0f}), jitter p50 {s['jitter_p50_us']:.0f} us "
            f"p99 {s['jitter_p99_us']:.0f} us, overruns {s['overruns']} "
            f"({100 * s['overrun_fraction']:.2f} %), compute median "
            f"{s['compute_median_us']:.0f} us p99 {s['compute_p99_us']:.0f} us"
        )

    def write_json(self, path: str | Path, extra: dict | None = None) -> None:
        data = self.summary() | (extra or {})
        Path(path).parent.mkdir(parents=True, exist_ok=True)
        Path(path).write_text(json.dumps(data, indent=2) + "\n")
