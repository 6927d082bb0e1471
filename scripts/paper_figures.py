"""Regenerate the paper's Figs. 3 and 4: FNTSMC against NTSMC on the same disturbance seed.

Usage::

    PYTHONPATH=. python scripts/paper_figures.py OUTDIR [--seed N] [--duration S]

Writes

    OUTDIR/fig3_attitude_step.png   Fig. 3: the attitude law (32) on its design model,
                                    step to the Euler 1-2-3 attitude (pi/6, pi/6, pi/6),
                                    gains params/gains/numerical.toml, J of
                                    params/airframes/quad_x.toml;
    OUTDIR/fig4_position_step.png   Fig. 4: the position law (54) on its design model,
                                    step to (1, 1, 1) m, same gains, m and g of quad_x;
    OUTDIR/summary.json             both laws' summaries (ScenarioResult.summary()) for
                                    both figures, with the FNTSMC/NTSMC settling-time ratio;

and prints the settling times of both laws for both figures. The scenarios are
mavctl.scenarios.attitude_step and position_step (disturbances uniform inside the paper's
bounds, redrawn every control period from --seed, the same sequence for both laws); the
figures are drawn by mavctl.plots.plot_results.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

GAINS = "numerical"
AIRFRAME = "quad_x"
FIGURES = (
    ("fig3_attitude_step", "Fig. 3, attitude step"),
    ("fig4_position_step", "Fig. 4, position step"),
)


def settling_ratio(fntsmc: float | None, ntsmc: float | None) -> float | None:
    """FNTSMC settling time / NTSMC settling time, None if either never settles."""
    if fntsmc is None or ntsmc is None or ntsmc <= 0.0:
        return None
    return fntsmc / ntsmc


def _fmt(t: float | None) -> str:
    return "not settled" if t is None else f"{t:.3f} s"


def run(outdir: Path, seed: int = 0, duration_s: float = 10.0) -> dict:
    """Run both scenarios for both laws, write the figures and summary.json; return it."""
    from mavctl.controller import Law
    from mavctl.params import load_airframe, load_gains, resolve_params_path
    from mavctl.plots import plot_results
    from mavctl.scenarios import attitude_step, position_step

    gains_path = resolve_params_path(GAINS, "gains")
    airframe_path = resolve_params_path(AIRFRAME, "airframes")
    gains = load_gains(gains_path)
    airframe = load_airframe(airframe_path)
    laws = (Law.FNTSMC, Law.NTSMC)
    runs = {
        "fig3_attitude_step": [
            attitude_step(gains, airframe.inertia_kg_m2, law, seed, duration_s) for law in laws
        ],
        "fig4_position_step": [
            position_step(gains, airframe.mass_kg, airframe.gravity_m_s2, law, seed, duration_s)
            for law in laws
        ],
    }
    outdir.mkdir(parents=True, exist_ok=True)
    summary: dict = {
        "seed": seed,
        "duration_s": duration_s,
        "gains": str(gains_path),
        "airframe": str(airframe_path),
    }
    for key, _ in FIGURES:
        results = runs[key]
        png = plot_results(results, outdir / f"{key}.png")
        entry: dict = {"figure": png.name}
        for res in results:
            entry[res.law] = res.summary()
        entry["settling_ratio_fntsmc_over_ntsmc"] = settling_ratio(
            entry[Law.FNTSMC.value]["settling_time_s"], entry[Law.NTSMC.value]["settling_time_s"]
        )
        summary[key] = entry
    (outdir / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def report(summary: dict) -> str:
    """The settling times of both laws for both figures, and their ratio."""
    lines = [f"seed {summary['seed']}, {summary['duration_s']:g} s"]
    for key, title in FIGURES:
        entry = summary[key]
        t_f = entry["fntsmc"]["settling_time_s"]
        t_n = entry["ntsmc"]["settling_time_s"]
        ratio = entry["settling_ratio_fntsmc_over_ntsmc"]
        ratio_text = "n/a" if ratio is None else f"{ratio:.3f}"
        band = entry["fntsmc"]["band"]
        lines.append(
            f"{title} (band {band:g}): settling FNTSMC {_fmt(t_f)}, NTSMC {_fmt(t_n)}, "
            f"FNTSMC/NTSMC {ratio_text}  -> {entry['figure']}"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Regenerate Figs. 3-4 (FNTSMC vs NTSMC) with summary.json."
    )
    parser.add_argument("outdir", type=Path, help="output folder (created if missing)")
    parser.add_argument("--seed", type=int, default=0, help="disturbance seed (default 0)")
    parser.add_argument(
        "--duration", type=float, default=10.0, help="seconds to simulate (default 10)"
    )
    args = parser.parse_args(argv)
    if not args.duration > 0.0:
        parser.error(f"--duration must be > 0 (got {args.duration})")
    summary = run(args.outdir, args.seed, args.duration)
    print(report(summary))
    print(f"wrote {args.outdir / 'summary.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
