"""The bench's shared parts: targets, run settings, the table's rows, timing helpers.

Used by every module of scripts/bench (run them all with ``python scripts/bench``).
"""

from __future__ import annotations

import gc
import os
import platform
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from mavctl.core.allocator2 import AllocationStatus
from mavctl.core.config import Airframe, Gains
from mavctl.core.state import Setpoint, VehicleState
from mavctl.model.loader import load_airframe, load_gains, resolve_params_path

FULL_STEP_BUDGET_US = 40.0  # issue target for the quad: full step median
FULL_STEP_P99_US = 100.0  # issue target for the quad: full step p99
VS_QUAD_MAX = 1.5  # issue target: hexa, octo, X8 full step within 1.5x of the quad's
VS_QUAD_AIRFRAMES = ("hexa_x", "octo_x", "x8")  # the airframes that target applies to
REFERENCE_AIRFRAME = "quad_x"  # "the quad" of those ratios
RTF_TARGET = 10.0  # issue target for the quad: closed loop at 1 kHz, sim_dt 1 ms
TARGET_AIRFRAMES = ("quad_x", "quad_plus")  # the Table I quad (X and + layouts)
DEFAULT_GAINS = "flight"
# quanser_hover: the rig of the paper's HIL experiment, flown with that experiment's gains.
GAINS_FOR = {"quanser_hover": "hil"}


@dataclass(frozen=True)
class Settings:
    record_s: float  # recorded closed-loop flight [s]
    step_at_s: float  # the position step of that flight [s]
    passes: int  # timing passes over the recorded samples
    piqp_samples: int  # synthetic bound-active demands
    flight_s: float  # closed-loop RTF flight [s]
    rtf_runs: int  # RTF runs per sim_dt (median reported)
    peer_flight_s: float  # circle flight of both closed loops, RotorPy Environment [s]
    peer_bare_s: float  # RotorPy's bare loop (no sensors) [s]


FULL = Settings(
    record_s=4.0,
    step_at_s=1.0,
    passes=3,
    piqp_samples=2000,
    flight_s=10.0,
    rtf_runs=3,
    peer_flight_s=10.0,
    peer_bare_s=2.0,
)
QUICK = Settings(
    record_s=1.5,
    step_at_s=0.5,
    passes=1,
    piqp_samples=300,
    flight_s=3.0,
    rtf_runs=1,
    peer_flight_s=1.0,
    peer_bare_s=0.5,
)


@dataclass(frozen=True)
class Sample:
    """One recorded controller input, with CA2's f^- before the step and what it demanded."""

    state: VehicleState
    setpoint: Setpoint
    f_prev: tuple[float, ...]
    Fbar: float
    Tbar_B: tuple[float, float, float]
    status: AllocationStatus


@dataclass
class Row:
    airframe: str
    metric: str
    median: str = "-"
    p99: str = "-"
    n: str = "-"
    target: str = "-"
    ratio: str = "-"
    mark: str = "-"
    note: str = ""


def load_avg() -> str:
    """' | load avg a b c' (1, 5, 15 min), or '' where the OS has none: other processes
    on the machine slow every figure here."""
    if not hasattr(os, "getloadavg"):
        return ""
    return " | load avg {:.2f} {:.2f} {:.2f}".format(*os.getloadavg())


def machine_info() -> str:
    """Two lines naming the machine, the interpreter and the numeric libraries."""
    try:
        import piqp

        piqp_version = getattr(piqp, "__version__", "?")
    except ImportError:  # pragma: no cover - piqp is a dependency
        piqp_version = "missing"
    load = load_avg()
    return (
        f"machine: {platform.platform()} ({platform.machine()}, {os.cpu_count()} CPUs{load})\n"
        f"python {platform.python_implementation()} {platform.python_version()} | "
        f"numpy {np.__version__} | piqp {piqp_version}"
    )


def load_case(name: str) -> tuple[Airframe, Gains, str]:
    gains_name = GAINS_FOR.get(name, DEFAULT_GAINS)
    airframe = load_airframe(resolve_params_path(name, "airframes"))
    gains = load_gains(resolve_params_path(gains_name, "gains"))
    return airframe, gains, gains_name


def us_stats(ns: Sequence[int]) -> tuple[float, float]:
    """Median and 99th percentile of per-call times [ns], in microseconds."""
    a = np.asarray(ns, dtype=float) / 1000.0
    return float(np.median(a)), float(np.percentile(a, 99))


def timed(fn: Callable[[], list[int]]) -> list[int]:
    """Run a timing loop with the garbage collector off (restored afterwards)."""
    was_enabled = gc.isenabled()
    gc.collect()
    gc.disable()
    try:
        return fn()
    finally:
        if was_enabled:
            gc.enable()


def mark(ok: bool, formal: bool) -> str:
    word = "PASS" if ok else "MISS"
    return word if formal else f"({word})"


def status_mix(counts: Counter) -> str:
    short = {
        AllocationStatus.INTERIOR_MIN_NORM: "interior",
        AllocationStatus.OPTIMAL_QP: "qp",
        AllocationStatus.FALLBACK: "fallback",
        AllocationStatus.SOLVER_FAILED: "solver failed",
        AllocationStatus.INVALID_DEMAND: "invalid",
    }
    return ", ".join(f"{short[s]} {counts[s]}" for s in AllocationStatus if counts[s])


def info_row(airframe: str, metric: str, note: str) -> Row:
    """A row with no figure of its own (a header or a breakdown)."""
    return Row(airframe, metric, "", "", "", "", "", "", note)


def timing_row(airframe: str, metric: str, ns: Sequence[int], note: str = "") -> Row:
    med, p99 = us_stats(ns)
    return Row(airframe, metric, f"{med:.1f}", f"{p99:.1f}", str(len(ns)), note=note)


COLUMNS = (
    ("airframe", "airframe"),
    ("metric", "metric"),
    ("median", "median"),
    ("p99", "p99"),
    ("n", "n"),
    ("target", "target"),
    ("ratio", "vs target"),
    ("mark", "mark"),
    ("note", "note"),
)


def format_table(rows: Sequence[Row]) -> str:
    cells = [[head for _, head in COLUMNS]] + [
        [getattr(r, attr) for attr, _ in COLUMNS] for r in rows
    ]
    widths = [max(len(c[i]) for c in cells) for i in range(len(COLUMNS))]
    right = {"median", "p99", "n"}
    lines = []
    for k, c in enumerate(cells):
        parts = [
            c[i].rjust(widths[i]) if COLUMNS[i][0] in right else c[i].ljust(widths[i])
            for i in range(len(COLUMNS))
        ]
        lines.append("  ".join(parts).rstrip())
        if k == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)
