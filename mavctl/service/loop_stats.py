"""Loop statistics of the controller process: rate, period jitter, overruns, compute time.

Bounded memory: a controller flies for hours at 1 kHz, so no per-step sample is kept. The
counts, the first and last step start, the extremes and the overruns are exact; the
percentiles (jitter p50/p99, compute median/p99) come from a fixed-size histogram
(`Histogram`) whose estimate is within HIST_ABS_US + HIST_REL of the value numpy's
`percentile` gives on the same samples (0.5 us + 1 %) for samples under HIST_MAX_US
(100 s), and never outside [min, max]. 784 bins of 8 bytes per histogram, two histograms.
"""

from __future__ import annotations

import json
import math
from array import array
from pathlib import Path

HIST_LINEAR_US = 50.0  # below this, linear bins of HIST_LINEAR_WIDTH_US [us]
HIST_LINEAR_WIDTH_US = 1.0  # linear bin width [us]: estimate within half of it, 0.5 us
HIST_RATIO = 1.02  # above HIST_LINEAR_US, each bin's upper edge / lower edge
HIST_MAX_US = 1.0e8  # upper edge of the last regular bin [us] (100 s); above: overflow bin
HIST_ABS_US = 0.5 * HIST_LINEAR_WIDTH_US  # absolute resolution [us]
HIST_REL = math.sqrt(HIST_RATIO) - 1.0  # relative resolution (geometric midpoint): < 1 %

_N_LINEAR = round(HIST_LINEAR_US / HIST_LINEAR_WIDTH_US)
_LOG_RATIO = math.log(HIST_RATIO)
_N_LOG = math.ceil(math.log(HIST_MAX_US / HIST_LINEAR_US) / _LOG_RATIO)
HIST_BINS = _N_LINEAR + _N_LOG + 1  # + the overflow bin


def _bin(v_us: float) -> int:
    """The histogram bin of a value [us] (>= 0; NaN and negative go to bin 0, inf and
    anything from HIST_MAX_US up to the overflow bin)."""
    if not v_us >= HIST_LINEAR_US:  # also NaN
        return int(v_us / HIST_LINEAR_WIDTH_US) if v_us > 0.0 else 0
    if v_us >= HIST_MAX_US:
        return HIST_BINS - 1
    return min(_N_LINEAR + int(math.log(v_us / HIST_LINEAR_US) / _LOG_RATIO), HIST_BINS - 1)


def _centre_us(b: int) -> float:
    """The value [us] that stands for bin b: the middle of a linear bin, the geometric
    middle of a log bin (the overflow bin: its lower edge; the caller clamps to the max)."""
    if b < _N_LINEAR:
        return (b + 0.5) * HIST_LINEAR_WIDTH_US
    k = b - _N_LINEAR
    return HIST_LINEAR_US * HIST_RATIO ** (k + (0.5 if b < HIST_BINS - 1 else 0.0))


class Histogram:
    """Counts of non-negative values [us] in HIST_BINS fixed bins, with the exact count,
    minimum and maximum. Memory is fixed at construction (an array of HIST_BINS counts)."""

    def __init__(self) -> None:
        self.counts = array("q", bytes(8 * HIST_BINS))
        self.n = 0
        self.min_us = math.inf
        self.max_us = -math.inf

    def add(self, v_us: float) -> None:
        self.counts[_bin(v_us)] += 1
        self.n += 1
        if v_us < self.min_us:
            self.min_us = v_us
        if v_us > self.max_us:
            self.max_us = v_us

    def _value_at_rank(self, rank: int, cum: list[int]) -> float:
        """The estimate of the rank-th smallest sample (0-based), clamped to [min, max];
        the smallest and the largest are exact."""
        if rank == 0:
            return self.min_us
        if rank == self.n - 1:
            return self.max_us
        b = next(i for i, c in enumerate(cum) if c > rank)
        return min(max(_centre_us(b), self.min_us), self.max_us)

    def percentile(self, q: float) -> float:
        """The q-th percentile [us] (0..100), numpy's default (linear) definition: the
        interpolation between the two order statistics around rank q/100 (n - 1), each
        replaced by its bin's value. Within HIST_ABS_US + HIST_REL * value of numpy's."""
        if self.n == 0:
            return math.nan
        cum, total = [], 0
        for c in self.counts:
            total += c
            cum.append(total)
        pos = q / 100.0 * (self.n - 1)
        lo = math.floor(pos)
        hi = min(lo + 1, self.n - 1)
        v_lo, frac = self._value_at_rank(lo, cum), pos - lo
        return v_lo if frac == 0.0 else v_lo + frac * (self._value_at_rank(hi, cum) - v_lo)


class LoopStats:
    """Collects one sample per control step, in fixed memory.

    period_s: nominal period [s]. For every step `record(t_start, compute_s)` takes the
    step's start on the loop's clock [s] and the time spent computing it [s]. Jitter is
    |actual period - nominal|; an overrun is a step whose compute time exceeded the period
    or that started a whole period late. Steps, rate, overruns and compute max are exact;
    the percentiles are histogram estimates within 0.5 us + 1 % (see the module docstring).
    """

    def __init__(self, period_s: float, clock: str) -> None:
        self.period_s = period_s
        self.clock = clock
        self.steps = 0
        self.overruns = 0
        self._first_start = math.nan  # [s]
        self._last_start = math.nan  # [s]
        self._jitter = Histogram()  # |period - nominal| [us]
        self._compute = Histogram()  # compute time [us]

    def record(self, t_start: float, compute_s: float, late_s: float = 0.0) -> None:
        if self.steps:
            self._jitter.add(abs(t_start - self._last_start - self.period_s) * 1e6)
        else:
            self._first_start = t_start
        self._last_start = t_start
        self._compute.add(compute_s * 1e6)
        self.steps += 1
        if compute_s > self.period_s or late_s > self.period_s:
            self.overruns += 1

    def summary(self) -> dict:
        n = self.steps
        out: dict = {"clock": self.clock, "steps": n, "nominal_rate_hz": 1.0 / self.period_s}
        if n < 2:
            return out
        span = self._last_start - self._first_start
        out.update(
            achieved_rate_hz=(n - 1) / span if span > 0 else float("nan"),
            jitter_p50_us=self._jitter.percentile(50),
            jitter_p99_us=self._jitter.percentile(99),
            overruns=self.overruns,
            overrun_fraction=self.overruns / n,
            compute_median_us=self._compute.percentile(50),
            compute_p99_us=self._compute.percentile(99),
            compute_max_us=self._compute.max_us,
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
