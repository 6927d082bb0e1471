"""The `mavctl` command line.

    mavctl simulate --scenario attitude-step|position-step|flight [options]

Runs in-process (no sockets). Prints a one-line summary per run; --json FILE (or - for
stdout) writes the metrics, --plot FILE.png the time histories and phase planes, --csv FILE
the time histories. --law both runs FNTSMC and NTSMC on the same seed and overlays them.
"""

from __future__ import annotations

import argparse
import csv
import json
import sys
from pathlib import Path

from mavctl.params import ParamsError, load_airframe, load_gains, resolve_params_path

DEFAULT_GAINS = {"attitude-step": "numerical", "position-step": "numerical", "flight": "flight"}


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mavctl", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="run a closed-loop scenario in-process")
    sim.add_argument(
        "--scenario", required=True, choices=["attitude-step", "position-step", "flight"]
    )
    sim.add_argument("--law", default="fntsmc", choices=["fntsmc", "ntsmc", "both"])
    sim.add_argument(
        "--airframe",
        default="quad_x",
        help="airframe file or name in params/airframes (default quad_x)",
    )
    sim.add_argument(
        "--gains",
        default=None,
        help="gains file or name in params/gains (default: numerical for the "
        "design-model steps, flight for the 6-DOF flight)",
    )
    sim.add_argument("--seed", type=int, default=0, help="disturbance seed (default 0)")
    sim.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="seconds to simulate (default 10 s for steps, whole path for flight)",
    )
    sim.add_argument("--json", metavar="FILE", help="write metrics as JSON (- for stdout)")
    sim.add_argument("--plot", metavar="FILE.png", help="write time histories + phase planes")
    sim.add_argument("--csv", metavar="FILE", help="write the time histories as CSV")
    return parser


def _run(args: argparse.Namespace) -> list:
    from mavctl import scenarios

    airframe = load_airframe(resolve_params_path(args.airframe, "airframes"))
    gains = load_gains(resolve_params_path(args.gains or DEFAULT_GAINS[args.scenario], "gains"))
    laws = ["fntsmc", "ntsmc"] if args.law == "both" else [args.law]
    if args.duration is not None and not args.duration > 0:
        raise ParamsError(f"--duration: must be > 0 s (got {args.duration})")
    results = []
    for law in laws:
        if args.scenario == "attitude-step":
            res = scenarios.attitude_step(
                gains, airframe.inertia_kg_m2, law, args.seed, args.duration or 10.0
            )
        elif args.scenario == "position-step":
            res = scenarios.position_step(
                gains,
                airframe.mass_kg,
                airframe.gravity_m_s2,
                law,
                args.seed,
                args.duration or 10.0,
            )
        else:
            res = scenarios.flight(airframe, gains, law, args.seed, args.duration)
        results.append(res)
    return results


def _write_csv(results, path: str) -> None:
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            ["law", "t_s"]
            + [
                f"{name}_{a}"
                for name in ("error", "error_rate", "control", "sliding")
                for a in "xyz"
            ]
        )
        for res in results:
            for k in range(len(res.t)):
                w.writerow(
                    [res.law, f"{res.t[k]:.6f}"]
                    + [
                        f"{v:.9g}"
                        for arr in (res.error, res.error_rate, res.control, res.sliding)
                        for v in arr[k]
                    ]
                )


def main(argv: list[str] | None = None) -> int:
    args = _build_parser().parse_args(argv)
    try:
        results = _run(args)
    except ParamsError as exc:
        print(f"mavctl: error: {exc}", file=sys.stderr)
        return 2
    summaries = [r.summary() for r in results]
    for s in summaries:
        settle = s["settling_time_s"]
        settle_txt = f"{settle:.3f} s" if settle is not None else "not settled"
        print(
            f"{s['scenario']} {s['law']}: settling {settle_txt} (band {s['band']}), "
            f"final {s['final_error']:.4g}, peak {s['peak_error']:.4g}, "
            f"rms {s['rms_error']:.4g}"
            + (
                f", allocation {s['allocation_status_counts']}"
                if "allocation_status_counts" in s
                else ""
            ),
            file=sys.stderr if args.json == "-" else sys.stdout,
        )
    if args.json:
        payload = summaries[0] if len(summaries) == 1 else summaries
        text = json.dumps(payload, indent=2)
        if args.json == "-":
            print(text)
        else:
            Path(args.json).parent.mkdir(parents=True, exist_ok=True)
            Path(args.json).write_text(text + "\n")
    if args.plot:
        from mavctl.plots import plot_results

        plot_results(results, args.plot)
    if args.csv:
        _write_csv(results, args.csv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
