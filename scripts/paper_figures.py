"""Regenerate the paper's Figs. 3-4 and 6-8: FNTSMC against NTSMC on the same seed.

Usage::

    PYTHONPATH=. python scripts/paper_figures.py OUTDIR [--seed N] [--duration S]
                                                 [--hil-duration S]

Writes

    OUTDIR/fig3_attitude_step.png   Fig. 3: the attitude law (32) on its design model,
                                    step to the Euler 1-2-3 attitude (pi/6, pi/6, pi/6),
                                    gains params/gains/numerical.toml, J of
                                    params/airframes/quad_x.toml;
    OUTDIR/fig4_position_step.png   Fig. 4: the position law (54) on its design model,
                                    step to (1, 1, 1) m, same gains, m and g of quad_x;
    OUTDIR/fig6_hil_position.png    Figs. 6-8: the HIL experiment (Sec. IV-B) in-process
    OUTDIR/fig7_hil_attitude.png    on the emulated Quanser 3-DOF Hover
    OUTDIR/fig8_hil_inputs.png      (params/airframes/quanser_hover.toml, gains
                                    params/gains/hil.toml): the waypoint mission
                                    w0 -> w1 -> w2 -> w3 at 0.5 m/s, then a hold
                                    (mavctl.experiments.hil), position, rig roll/pitch, torque and
                                    force commands; --seed seeds the encoder glitches,
                                    --hil-duration shortens the 75 s mission;
    OUTDIR/summary.json             both laws' summaries (ScenarioResult.summary()) for
                                    Figs. 3-4, with the FNTSMC/NTSMC settling-time ratio,
                                    and under "hil" both laws'
                                    mavctl.experiments.hil.hil_metrics and the paper's
                                    claims (mavctl.experiments.hil.paper_claims);

and prints the settling times of both laws for Figs. 3-4 and the HIL peaks, settling
times, RMS torques and claims. The scenarios of Figs. 3-4 are
mavctl.experiments.scenarios.attitude_step and position_step (disturbances uniform inside
the paper's bounds, redrawn every control period from --seed, the same sequence for both
laws); the figures are drawn by mavctl.experiments.plots.plot_results and plot_hil_figures.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Sequence
from pathlib import Path

GAINS = "numerical"
AIRFRAME = "quad_x"
HIL_GAINS = "hil"
HIL_AIRFRAME = "quanser_hover"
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


def _deg(a: float | None) -> str:
    return "n/a" if a is None else f"{a:.2f} deg"


def run_hil(outdir: Path, seed: int = 0, duration_s: float | None = None) -> dict:
    """Figs. 6-8: the HIL mission for both laws; write the figures, return the summary entry."""
    from mavctl.experiments.hil import fly_hil_in_process, hil_metrics, paper_claims
    from mavctl.experiments.plots import plot_hil_figures
    from mavctl.model.loader import load_airframe, load_gains, resolve_params_path

    gains_path = resolve_params_path(HIL_GAINS, "gains")
    airframe_path = resolve_params_path(HIL_AIRFRAME, "airframes")
    gains = load_gains(gains_path)
    airframe = load_airframe(airframe_path)
    records = [
        fly_hil_in_process(airframe, gains, law, seed, duration_s) for law in ("fntsmc", "ntsmc")
    ]
    pngs = plot_hil_figures(records, outdir)
    metrics = {rec.law: hil_metrics(rec) for rec in records}
    return {
        "figures": [p.name for p in pngs],
        "seed": seed,
        "gains": str(gains_path),
        "airframe": str(airframe_path),
        **metrics,
        "claims": paper_claims(metrics),
    }


def run(
    outdir: Path, seed: int = 0, duration_s: float = 10.0, hil_duration_s: float | None = None
) -> dict:
    """Run every scenario for both laws, write the figures and summary.json; return it.

    duration_s: Figs. 3-4's step runs [s]; hil_duration_s: Figs. 6-8's HIL run [s]
    (None: the whole mission).
    """
    from mavctl.core.controller import Law
    from mavctl.experiments.plots import plot_results
    from mavctl.experiments.scenarios import attitude_step, position_step
    from mavctl.model.loader import load_airframe, load_gains, resolve_params_path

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
    summary["hil"] = run_hil(outdir, seed, hil_duration_s)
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
    hil = summary["hil"]
    for law in ("fntsmc", "ntsmc"):
        m = hil[law]
        peaks = ", ".join(
            f"{name} {_deg(w['peak_roll_deg'])}/{_deg(w['peak_pitch_deg'])}"
            for name, w in m["waypoints"].items()
        )
        settle = ", ".join(
            f"{name} {_fmt(w['settling_time_s'])}" for name, w in m["waypoints"].items()
        )
        lines.append(
            f"Figs. 6-8, HIL {law.upper()} ({m['duration_s']:g} s): peak roll/pitch {peaks}; "
            f"settling (band {m['settling_band_m']:g} m) {settle}; "
            f"rms Tbar_xy {m['rms_Tbar_xy_Nm']:.4g} N m; "
            f"final |r - w3| {m['final_distance_to_w3_m']:.3g} m"
        )
    claims = ", ".join(f"{name} {c['ok']}" for name, c in hil["claims"].items())
    lines.append(f"Figs. 6-8 paper claims: {claims}  -> {', '.join(hil['figures'])}")
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description="Regenerate Figs. 3-4 and 6-8 (FNTSMC vs NTSMC) with summary.json."
    )
    parser.add_argument("outdir", type=Path, help="output folder (created if missing)")
    parser.add_argument("--seed", type=int, default=0, help="disturbance seed (default 0)")
    parser.add_argument(
        "--duration", type=float, default=10.0, help="seconds to simulate (default 10)"
    )
    parser.add_argument(
        "--hil-duration",
        type=float,
        default=None,
        help="seconds of the HIL mission of Figs. 6-8 (default: all of it, 75 s)",
    )
    args = parser.parse_args(argv)
    if not args.duration > 0.0:
        parser.error(f"--duration must be > 0 (got {args.duration})")
    if args.hil_duration is not None and not args.hil_duration > 0.0:
        parser.error(f"--hil-duration must be > 0 (got {args.hil_duration})")
    summary = run(args.outdir, args.seed, args.duration, args.hil_duration)
    print(report(summary))
    print(f"wrote {args.outdir / 'summary.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
