"""The controller's loop statistics: the same figures as the full sample, in fixed memory."""

from __future__ import annotations

import math
import sys
import tracemalloc

import numpy as np
import pytest

from mavctl.service.loop_stats import HIST_ABS_US, HIST_REL, Histogram, LoopStats

PERIOD_S = 1e-3  # 1 kHz loop


def _samples_us(kind: str, rng: np.random.Generator, n: int) -> np.ndarray:
    """Positive samples [us] shaped like loop timings: bulk near tens of us, rare long tails."""
    table = {
        "lognormal": lambda: rng.lognormal(mean=3.5, sigma=1.0, size=n),
        "exponential": lambda: rng.exponential(8.0, size=n),
        "uniform_wide": lambda: rng.uniform(0.0, 5000.0, size=n),
        "tail": lambda: np.where(
            rng.random(n) < 0.02, rng.uniform(1e3, 2e5, n), rng.normal(40.0, 5.0, n).clip(0)
        ),
        "tiny": lambda: rng.uniform(0.0, 1e-3, size=n),
    }
    return table[kind]()


def _within_resolution(est: float, exact: float) -> bool:
    return abs(est - exact) <= HIST_ABS_US + HIST_REL * abs(exact) + 1e-9


@pytest.mark.parametrize("kind", ["lognormal", "exponential", "uniform_wide", "tail", "tiny"])
@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("n", [1, 2, 7, 1000, 20_000])
def test_histogram_percentiles_are_within_the_stated_resolution_of_numpy(kind, seed, n):
    v = _samples_us(kind, np.random.default_rng(seed), n)
    h = Histogram()
    for x in v:
        h.add(float(x))
    assert h.n == n and h.min_us == v.min() and h.max_us == v.max()  # exact
    for q in (0, 1, 25, 50, 90, 99, 99.9, 100):
        est, exact = h.percentile(q), float(np.percentile(v, q))
        assert _within_resolution(est, exact), (q, est, exact)
        assert v.min() <= est <= v.max()


def _record_flight(stats: LoopStats, rng: np.random.Generator, n: int) -> tuple[np.ndarray, ...]:
    """n steps of a jittery 1 kHz loop with a few stalls; returns (starts, compute, late)."""
    periods = PERIOD_S + rng.normal(0.0, 20e-6, n)
    periods[rng.random(n) < 0.001] += 5e-3  # stalls: late starts
    starts = 100.0 + np.cumsum(periods)
    compute = rng.lognormal(np.log(60e-6), 0.5, n)
    compute[rng.random(n) < 0.002] = 1.5e-3  # overruns by compute
    late = np.maximum(0.0, periods - PERIOD_S)
    for t, c, lt in zip(starts, compute, late, strict=True):
        stats.record(float(t), float(c), float(lt))
    return starts, compute, late


def test_the_summary_keeps_the_exact_figures_and_estimates_the_percentiles():
    stats = LoopStats(PERIOD_S, "monotonic")
    starts, compute, late = _record_flight(stats, np.random.default_rng(4), 30_000)
    s = stats.summary()
    n = len(starts)
    overruns = int(np.sum((compute > PERIOD_S) | (late > PERIOD_S)))
    assert overruns > 0
    # exact, as the full sample gave them
    assert s["steps"] == n and s["overruns"] == overruns
    assert s["overrun_fraction"] == overruns / n
    assert s["achieved_rate_hz"] == (n - 1) / (starts[-1] - starts[0])
    assert s["compute_max_us"] == float((compute * 1e6).max())
    assert s["nominal_rate_hz"] == 1.0 / PERIOD_S and s["clock"] == "monotonic"
    # estimates, within the stated resolution
    jitter = np.abs(np.diff(starts) - PERIOD_S) * 1e6
    pairs = (
        ("jitter_p50_us", np.percentile(jitter, 50)),
        ("jitter_p99_us", np.percentile(jitter, 99)),
        ("compute_median_us", np.median(compute * 1e6)),
        ("compute_p99_us", np.percentile(compute * 1e6, 99)),
    )
    for key, exact in pairs:
        assert _within_resolution(s[key], float(exact)), (key, s[key], exact)
    assert "jitter p50" in stats.format() and f"{n} steps" in stats.format()


def test_short_runs_report_what_they_can():
    stats = LoopStats(PERIOD_S, "vehicle time")
    assert stats.summary() == {"clock": "vehicle time", "steps": 0, "nominal_rate_hz": 1000.0}
    stats.record(0.0, 0.0)
    assert stats.summary()["steps"] == 1 and "jitter_p50_us" not in stats.summary()
    stats.record(PERIOD_S, 0.0)  # lockstep: exact periods, no compute timer
    s = stats.summary()
    assert s["jitter_p50_us"] < 1e-6 and s["compute_max_us"] == 0.0
    assert s["achieved_rate_hz"] == pytest.approx(1000.0)


def test_absurd_samples_are_counted_not_raised():
    """A clock jump (inf, 1e9 s) or a NaN must never stop the loop: counted, extremes exact."""
    h = Histogram()
    for v in (math.inf, math.nan, 1e15, 0.0, 10.0):
        h.add(v)
    assert h.n == 5 and h.max_us == math.inf and h.min_us == 0.0
    assert h.percentile(0) == 0.0 and h.percentile(100) == math.inf
    stats = LoopStats(PERIOD_S, "monotonic")
    for t in (0.0, math.inf, 1.0, math.nan):
        stats.record(t, 1e-4)
    assert stats.summary()["steps"] == 4


def _footprint(stats: LoopStats) -> int:
    """Bytes held by the statistics: the object, its attributes and the histograms' arrays."""
    size = sys.getsizeof(stats) + sys.getsizeof(vars(stats))
    for value in vars(stats).values():
        size += sys.getsizeof(value)
        if isinstance(value, Histogram):
            size += sys.getsizeof(vars(value)) + sum(map(sys.getsizeof, vars(value).values()))
    return size


def test_the_statistics_memory_does_not_grow_with_the_step_count():
    rng = np.random.default_rng(7)
    periods = PERIOD_S + rng.normal(0.0, 30e-6, 1000)
    compute = rng.lognormal(np.log(60e-6), 0.8, 1000)
    stats = LoopStats(PERIOD_S, "monotonic")
    t = 0.0
    tracemalloc.start()
    try:
        for k in range(1_000_000):
            if k == 1000:
                small_traced, small_size = tracemalloc.get_traced_memory()[0], _footprint(stats)
            t += float(periods[k % 1000])
            stats.record(t, float(compute[k % 1000]))
        large_traced, large_size = tracemalloc.get_traced_memory()[0], _footprint(stats)
    finally:
        tracemalloc.stop()
    assert stats.steps == 1_000_000
    assert large_size == small_size  # the internals: same bytes after 1e3 and 1e6 steps
    # everything allocated since (a per-step list would hold > 8 MB here)
    assert large_traced - small_traced < 2048
