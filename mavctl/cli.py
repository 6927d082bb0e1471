"""The `mavctl` command line.

    mavctl run       the controller process (MAVLink: vehicle link + ground-station link)
    mavctl sim       the simulated vehicle process (sim.service; the Quanser rig emulation
                     for an airframe with [rig])
    mavctl demo      both processes on loopback flying a square (mavctl.experiments.demo)
    mavctl hil       the paper's HIL experiment over MAVLink, both laws
                     (mavctl.experiments.hil_flight)
    mavctl check     a conformance check of a vehicle link before the first flight
                     (mavctl.service.check): exit 0 pass, 1 fail, 2 bad arguments
    mavctl mission   upload|download|clear a plan file (.plan, QGC WPL 110) as a GCS
                     (mavctl.service.mission_tool)
    mavctl simulate  in-process scenarios, below
    mavctl campaign  SPEC.toml [--scheduler ADDRESS] [--workers N] [--out DIR]: the runs of
                     a campaign spec on Dask, rows to DIR/runs/*.parquet, resumable
                     (mavctl.experiments.campaign; exit 0 done, 2 bad spec, 130 SIGINT);
                     `mavctl campaign report DIR` summarises them (needs the extra
                     `campaign`: pip install 'mavctl-fntsmc[campaign]')

    mavctl simulate --scenario attitude-step|position-step|flight|hil-waypoints [options]
    mavctl simulate --scenario aggressive-steps|rotor-failure [options]
                     (mavctl.experiments.fault_scenarios)

Runs in-process (no sockets). Prints a one-line summary per run; --json FILE (or - for
stdout) writes the metrics, --plot FILE.png the time histories and phase planes, --csv FILE
the time histories. --law both runs FNTSMC and NTSMC on the same seed and overlays them;
--law px4 / se3 fly the baseline laws (README, "Baseline laws"), --law all the four.

hil-waypoints is the paper's HIL experiment (Sec. IV-B, Figs. 6-8, mavctl.experiments.hil) on the
emulated Quanser 3-DOF Hover rig: airframe quanser_hover and gains hil by default (the
airframe must have voltage actuators), --seed seeds the encoder glitches, --duration
defaults to the whole mission (75 s). --json writes {"fntsmc": metrics, "ntsmc": metrics,
"claims": paper claims} (only the laws run; "claims" is null unless both of the paper's
laws ran); --plot
DIR/NAME.png writes the three figures DIR/NAME_fig6_hil_position.png,
DIR/NAME_fig7_hil_attitude.png, DIR/NAME_fig8_hil_inputs.png; --csv the HIL records.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

from mavctl.model.loader import (
    SERVICE_FILE,
    ParamsError,
    load_airframe,
    load_gains,
    load_service_settings,
    resolve_params_path,
)

DEFAULT_VEHICLE_URL = "udpout:127.0.0.1:14660"  # not PX4/ArduPilot SITL's 4560/14540/14560/5760
DEFAULT_GCS_URL = "udpout:127.0.0.1:14550"
MISSION_GCS_URL = "udpin:127.0.0.1:14550"  # mavctl mission: where DEFAULT_GCS_URL sends
DISTRIBUTION = "mavctl-fntsmc"  # the PyPI name ("mavctl" there is another project)
DEFAULT_HOME = "-23.2123,-45.8739,610.0"  # ITA, Sao Jose dos Campos (the paper's lab)
DEFAULT_GAINS = {
    "attitude-step": "numerical",
    "position-step": "numerical",
    "flight": "flight",
    "hil-waypoints": "hil",
    "aggressive-steps": "flight",
    "rotor-failure": "flight",
}
DEFAULT_AIRFRAME = {"hil-waypoints": "quanser_hover"}  # the others: quad_x
# the values of mavctl.core.controller.Law (not imported here: it loads the QP solver);
# tests/test_baselines.py holds them equal
LAWS = ("fntsmc", "ntsmc", "px4", "se3")
LAW_SETS = {"both": ("fntsmc", "ntsmc"), "all": LAWS}  # --law both: the paper's two
HIL_SCENARIO = "hil-waypoints"
FAULT_SCENARIOS = ("aggressive-steps", "rotor-failure")  # mavctl.experiments.fault_scenarios
CHECK_SECONDS = 14.0  # mavctl check: listening time [s] (the whole run: about 15 s)
CHECK_SECONDS_MIN = 2.0  # two HEARTBEAT periods: the least that measures a 1 Hz stream [s]


def _build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="mavctl", description=__doc__.split("\n\n")[0])
    parser.add_argument("--version", action="version", version=f"%(prog)s {version()}")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    sim = sub.add_parser("simulate", help="run a closed-loop scenario in-process")
    sim.add_argument(
        "--scenario",
        required=True,
        choices=["attitude-step", "position-step", "flight", HIL_SCENARIO, *FAULT_SCENARIOS],
    )
    sim.add_argument(
        "--governor",
        default="both",
        choices=["on", "off", "both"],
        help="aggressive-steps: fly with the reference governor, without, or both (default)",
    )
    sim.add_argument("--law", default="fntsmc", choices=[*LAWS, *LAW_SETS])
    sim.add_argument(
        "--airframe",
        default=None,
        help="airframe file or name in params/airframes (default quanser_hover for "
        "hil-waypoints, quad_x for the others)",
    )
    sim.add_argument(
        "--gains",
        default=None,
        help="gains file or name in params/gains (default: numerical for the "
        "design-model steps, flight for the 6-DOF flight, hil for hil-waypoints)",
    )
    sim.add_argument(
        "--seed",
        type=int,
        default=0,
        help="disturbance seed; for hil-waypoints the encoder-glitch seed (default 0)",
    )
    sim.add_argument(
        "--duration",
        type=float,
        default=None,
        metavar="S",
        help="seconds to simulate (default 10 s for steps, whole path for flight and "
        "hil-waypoints)",
    )
    sim.add_argument("--json", metavar="FILE", help="write metrics as JSON (- for stdout)")
    sim.add_argument("--plot", metavar="FILE.png", help="write time histories + phase planes")
    sim.add_argument("--csv", metavar="FILE", help="write the time histories as CSV")

    run = sub.add_parser("run", help="the controller process (MAVLink)")
    run.add_argument(
        "--vehicle",
        default=DEFAULT_VEHICLE_URL,
        help="vehicle link, a mavutil connection string (default %(default)s; "
        "serial: /dev/ttyUSB0,921600)",
    )
    run.add_argument(
        "--gcs",
        default=DEFAULT_GCS_URL,
        help="ground-station link (default %(default)s, where QGroundControl and MAVProxy listen)",
    )
    run.add_argument(
        "--vehicle-interface",
        default="rotors",
        choices=["rotors", "attitude"],
        help="rotors: the whole hierarchy sends rotor commands (mavctl sim, a bench); "
        "attitude: PC + CA1 send SET_ATTITUDE_TARGET to an autopilot (PX4 OFFBOARD) whose own "
        "attitude loops fly it (default %(default)s)",
    )
    run.add_argument("--airframe", default="quad_x", help="airframe file or name")
    run.add_argument("--gains", default="flight", help="gains file or name (loop rates too)")
    run.add_argument("--law", default="fntsmc", choices=list(LAWS))
    run.add_argument(
        "--service",
        default=None,
        metavar="FILE",
        help="service settings: speeds, altitudes, failsafes, as MAVLink parameters "
        "(default params/service.toml)",
    )
    run.add_argument(
        "--attitude-rate",
        type=float,
        metavar="HZ",
        help="override the gains file's attitude/allocation loop rate",
    )
    run.add_argument(
        "--position-rate",
        type=float,
        metavar="HZ",
        help="override the gains file's position loop rate",
    )
    run.add_argument(
        "--lockstep",
        action="store_true",
        help="pace the loop by vehicle time (with `mavctl sim --lockstep`)",
    )
    run.add_argument(
        "--gcs-rate",
        type=float,
        default=20.0,
        metavar="HZ",
        help="telemetry rate to the GCS, vehicle time (default 20)",
    )
    run.add_argument(
        "--link-timeout",
        type=float,
        default=0.5,
        metavar="S",
        help="vehicle link declared lost after this silence (default 0.5 s)",
    )
    run.add_argument(
        "--home",
        default=DEFAULT_HOME,
        metavar="LAT,LON,ALT",
        help="local origin [deg, deg, m AMSL] (default %(default)s)",
    )
    run.add_argument(
        "--param-store",
        default="out/params",
        metavar="DIR",
        help="where MAV_CMD_PREFLIGHT_STORAGE saves/loads the parameters "
        "(DIR/gains.toml, DIR/service.toml; default %(default)s)",
    )
    run.add_argument(
        "--signing-key-file",
        metavar="FILE",
        help="sign the GCS link (MAVLink 2 signing) with this key: 32 raw bytes, 64 hex "
        "digits, or a passphrase (hashed as MAVProxy's `signing setup` does); unsigned or "
        "wrongly signed packets are then dropped, RADIO_STATUS excepted (default: the key in "
        "$MAVCTL_SIGNING_KEY if set, else signing off)",
    )
    run.add_argument(
        "--gcs-sysid",
        type=_sysids,
        metavar="N[,N...]",
        help="accept commands, setpoints, missions and parameter sets only from these GCS "
        "system ids (default: any); reads and telemetry are served to all",
    )
    run.add_argument("--tlog", metavar="FILE", help="write a .tlog of the GCS link")
    run.add_argument("--stats-json", metavar="FILE", help="write loop statistics as JSON")
    run.add_argument("--duration", type=float, metavar="S", help="stop after S s wall time")
    run.add_argument(
        "--rt-priority",
        type=int,
        default=0,
        metavar="P",
        help="run the loop under SCHED_FIFO at priority P (1..99, needs CAP_SYS_NICE), as "
        "PX4 does on Linux; 0 (default): the normal scheduler",
    )
    run.add_argument("-v", "--verbose", action="store_true", help="log more")

    check = sub.add_parser(
        "check", help="check that a vehicle link carries what mavctl needs (exit 0: pass)"
    )
    check.add_argument(
        "--vehicle",
        default=DEFAULT_VEHICLE_URL,
        help="vehicle link, a mavutil connection string (default %(default)s; "
        "serial: /dev/ttyUSB0,921600)",
    )
    check.add_argument(
        "--gains", default="flight", help="gains file or name (the rates needed; as `run`)"
    )
    check.add_argument(
        "--seconds",
        type=float,
        default=CHECK_SECONDS,
        metavar="S",
        help="wait up to S for the vehicle's HEARTBEAT, then listen S (at least 2; default "
        "%(default)g)",
    )

    mission = sub.add_parser(
        "mission",
        help="upload, download or clear a plan (.plan: mission, geofence, rally; QGC WPL 110)",
        description="Plan files to and from a vehicle (mavctl run), as a ground station.",
    )
    mission.add_argument("action", choices=["upload", "download", "clear"])
    mission.add_argument("file", nargs="?", metavar="FILE", help="the plan file (not for clear)")
    mission.add_argument(
        "--gcs",
        default=MISSION_GCS_URL,
        help="where to meet the vehicle, as a GCS (default %(default)s: where mavctl run's "
        "GCS link sends by default)",
    )
    mission.add_argument(
        "--type",
        choices=["mission", "fence", "rally", "all"],
        default=None,
        help="the plan types to move (default: all three for .plan; the file's for WPL "
        "upload, the mission for WPL download; all for clear)",
    )
    # dispatched before parsing (their own parsers): listed here for --help
    for name, text in (
        ("sim", "the simulated vehicle process (MAVLink)"),
        ("demo", "the demo flight: mavctl sim + mavctl run + a GCS script, on loopback"),
        ("hil", "the paper's HIL flight (Sec. IV-B) on the emulated Quanser rig, over MAVLink"),
        ("campaign", "a Monte-Carlo campaign of a TOML spec on Dask (Parquet rows, resumable)"),
    ):
        sub.add_parser(name, help=f"{text}; see mavctl {name} -h", add_help=False)
    return parser


def version() -> str:
    """The installed distribution's version (DISTRIBUTION), or 'unknown' (not installed)."""
    from importlib.metadata import PackageNotFoundError
    from importlib.metadata import version as dist_version

    try:
        return f"{dist_version(DISTRIBUTION)} ({DISTRIBUTION})"
    except PackageNotFoundError:
        return "unknown (not installed)"


def _sysids(text: str) -> frozenset[int]:
    """argparse type of --gcs-sysid."""
    from mavctl.link.security import parse_sysids

    try:
        return parse_sysids(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _run(args: argparse.Namespace) -> list:
    from mavctl.experiments import scenarios

    airframe, gains, laws = _load_simulate_inputs(args)
    results = []
    for law in laws:
        if args.scenario == "attitude-step":
            res = scenarios.attitude_step(
                gains, airframe.inertia_kg_m2, law, args.seed, args.duration or 10.0,
                airframe=airframe,
            )  # fmt: skip
        elif args.scenario == "position-step":
            res = scenarios.position_step(
                gains,
                airframe.mass_kg,
                airframe.gravity_m_s2,
                law,
                args.seed,
                args.duration or 10.0,
                airframe=airframe,
            )
        else:
            res = scenarios.flight(airframe, gains, law, args.seed, args.duration)
        results.append(res)
    return results


def _load_simulate_inputs(args: argparse.Namespace) -> tuple:
    """(airframe, gains, laws) of `mavctl simulate`, with the per-scenario defaults."""
    name = args.airframe or DEFAULT_AIRFRAME.get(args.scenario, "quad_x")
    airframe = load_airframe(resolve_params_path(name, "airframes"))
    gains = load_gains(resolve_params_path(args.gains or DEFAULT_GAINS[args.scenario], "gains"))
    laws = list(LAW_SETS.get(args.law, (args.law,)))
    if args.duration is not None and not args.duration > 0:
        raise ParamsError(f"--duration: must be > 0 s (got {args.duration})")
    return airframe, gains, laws


def _run_hil(args: argparse.Namespace) -> list:
    """The hil-waypoints scenario: one mavctl.experiments.hil.HilRecord per law."""
    from mavctl.experiments import hil

    airframe, gains, laws = _load_simulate_inputs(args)
    try:
        hil.require_rig_airframe(airframe)
    except ValueError as exc:
        raise ParamsError(f"--airframe {airframe.source or airframe.name}: {exc}") from None
    return [hil.fly_hil_in_process(airframe, gains, law, args.seed, args.duration) for law in laws]


def _write_hil_csv(records, path: str) -> None:
    """law, t_s, r_G, rbar_G [m], rig roll/pitch/yaw [rad], Tbar_B [N m], |Fbar| [N]."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(
            ["law", "t_s"]
            + [f"{name}_{a}_m" for name in ("r", "rbar") for a in "xyz"]
            + ["roll_rad", "pitch_rad", "yaw_rad"]
            + [f"Tbar_{a}_Nm" for a in "xyz"]
            + ["Fbar_N"]
        )
        for rec in records:
            for k in range(len(rec.t_s)):
                w.writerow(
                    [rec.law, f"{rec.t_s[k]:.6f}"]
                    + [
                        f"{v:.9g}"
                        for arr in (rec.r_G, rec.rbar_G, rec.euler_rad, rec.Tbar_B)
                        for v in arr[k]
                    ]
                    + [f"{rec.Fbar_N[k]:.9g}"]
                )


def _write_json(payload, dest: str) -> None:
    text = json.dumps(payload, indent=2)
    if dest == "-":
        print(text)
    else:
        Path(dest).parent.mkdir(parents=True, exist_ok=True)
        Path(dest).write_text(text + "\n")


def _simulate_hil(args: argparse.Namespace) -> int:
    from mavctl.experiments import hil

    try:
        records = _run_hil(args)
    except ParamsError as exc:
        print(f"mavctl: error: {exc}", file=sys.stderr)
        return 2
    metrics = {rec.law: hil.hil_metrics(rec) for rec in records}
    for m in metrics.values():
        print(
            f"{HIL_SCENARIO} {hil.hil_summary_line(m)}",
            file=sys.stderr if args.json == "-" else sys.stdout,
        )
    if args.json:
        claims = hil.paper_claims(metrics) if {"fntsmc", "ntsmc"} <= metrics.keys() else None
        _write_json({**metrics, "claims": claims}, args.json)
    if args.plot:
        from mavctl.experiments.plots import plot_hil_figures

        plot = Path(args.plot)
        plot_hil_figures(records, plot.parent, prefix=f"{plot.stem}_")
    if args.csv:
        _write_hil_csv(records, args.csv)
    return 0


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


def parse_home(text: str):
    from mavctl.link.geodesy import Home

    try:
        lat, lon, alt = (float(x) for x in text.split(","))
    except ValueError:
        raise ParamsError(
            f"--home: expected LAT,LON,ALT in degrees and metres, got {text!r}"
        ) from None
    if not (-90 <= lat <= 90 and -180 <= lon <= 180 and math.isfinite(alt)):
        raise ParamsError(f"--home: latitude/longitude out of range in {text!r}")
    return Home(lat, lon, alt)


def _run_controller(args: argparse.Namespace) -> int:
    import logging
    from dataclasses import replace

    from mavctl.service.runner import ControllerService, LinkTooSlow, apply_rt_priority

    logging.basicConfig(
        level=logging.DEBUG if args.verbose else logging.INFO,
        format="%(asctime)s %(name)s: %(message)s",
    )
    airframe = load_airframe(resolve_params_path(args.airframe, "airframes"))
    gains = load_gains(resolve_params_path(args.gains, "gains"))
    if not 0 <= args.rt_priority <= 99:
        raise ParamsError(f"--rt-priority: must be in 0..99 (got {args.rt_priority})")
    apply_rt_priority(args.rt_priority)
    for opt, value in (("--gcs-rate", args.gcs_rate), ("--link-timeout", args.link_timeout)):
        if not value > 0:
            raise ParamsError(f"{opt}: must be > 0 (got {value})")
    if args.attitude_rate or args.position_rate:
        att = args.attitude_rate or gains.attitude_rate_hz
        pos = args.position_rate or gains.position_rate_hz
        ratio = att / pos
        if not (att > 0 and pos > 0 and pos <= att and abs(ratio - round(ratio)) < 1e-9):
            raise ParamsError(
                f"--attitude-rate/--position-rate: need 0 < position <= attitude "
                f"with an integer ratio (got {att} Hz / {pos} Hz)"
            )
        gains = replace(gains, attitude_rate_hz=att, position_rate_hz=pos)
    from mavctl.autopilot.commander import PARAM_ENCODING
    from mavctl.autopilot.param_protocol import ParameterServer
    from mavctl.link.security import load_signing_key
    from mavctl.service.app import COMP_ID, SYS_ID

    try:
        signing_key = load_signing_key(args.signing_key_file)
    except ValueError as exc:
        raise ParamsError(str(exc)) from None
    service_path = Path(args.service) if args.service else SERVICE_FILE
    params = ParameterServer(
        gains, load_service_settings(service_path), SYS_ID, COMP_ID, encoding=PARAM_ENCODING
    )
    try:
        service = ControllerService(
            airframe,
            gains,
            args.law,
            args.vehicle,
            args.gcs,
            args.lockstep,
            parse_home(args.home),
            gcs_rate_hz=args.gcs_rate,
            link_timeout_s=args.link_timeout,
            tlog_path=args.tlog,
            params=params,
            signing_key=signing_key,
            gcs_sysids=args.gcs_sysid,
            vehicle_interface=args.vehicle_interface,
        )
    except LinkTooSlow as exc:  # a serial line too slow for the rotor commands: exit 2
        raise ParamsError(str(exc)) from None
    store = Path(args.param_store)
    service.autopilot.storage = (store / "gains.toml", store / "service.toml")
    try:
        service.run(args.duration)
    finally:
        service.close()
        rtt = service.app.timesync.rtt
        print(service.stats.format())
        print(rtt.format("vehicle link RTT (TIMESYNC, wall time)"))
        if args.stats_json:
            extra = {"counters": service.counters, "vehicle_rtt_ms": rtt.summary_ms()}
            service.stats.write_json(args.stats_json, extra)
    return 0


def _run_check(args: argparse.Namespace) -> int:
    """`mavctl check`: the table and the verdict; 0 pass, 1 fail (ParamsError: 2)."""
    from mavctl.service.check import evaluate, format_report, requirements
    from mavctl.service.check_runner import run_check

    if not (math.isfinite(args.seconds) and args.seconds >= CHECK_SECONDS_MIN):
        raise ParamsError(
            f"--seconds: must be at least {CHECK_SECONDS_MIN:g} s, two HEARTBEAT periods "
            f"(got {args.seconds})"
        )
    gains = load_gains(resolve_params_path(args.gains, "gains"))
    try:
        obs = run_check(args.vehicle, args.seconds, attitude_rate_hz=gains.position_rate_hz)
    except (OSError, ValueError) as exc:  # no such device, a malformed URL
        raise ParamsError(f"--vehicle {args.vehicle}: cannot open: {exc}") from None
    from mavctl.link.vehicle_link import link_profile

    report = evaluate(obs, requirements(gains, link_profile(args.vehicle)))
    print(format_report(report), flush=True)
    return 0 if report.ok else 1


def _campaign_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mavctl campaign",
        description="Fly the runs of a campaign spec on a Dask cluster; rows to "
        "OUT/runs/part-*.parquet as tasks complete; the same command again resumes. "
        "`mavctl campaign report DIR [--out DIR]` writes the report.",
    )
    parser.add_argument("spec", metavar="SPEC.toml", help="spec file or name in params/campaigns")
    parser.add_argument(
        "--scheduler",
        metavar="ADDRESS",
        help="an existing Dask scheduler (tcp://HOST:8786); default: an in-process "
        "LocalCluster on 127.0.0.1",
    )
    parser.add_argument(
        "--workers",
        type=int,
        metavar="N",
        help="LocalCluster worker processes (one thread each; default: one per core)",
    )
    parser.add_argument(
        "--out", metavar="DIR", help="results folder (default out/campaigns/<spec name>)"
    )
    return parser


def _campaign_report(argv: list[str]) -> int:
    parser = argparse.ArgumentParser(prog="mavctl campaign report")
    parser.add_argument(
        "dir", metavar="DIR", nargs="+", help="campaign --out folders, reported as one"
    )
    parser.add_argument("--out", metavar="DIR", help="where to write (default DIR/report)")
    parser.add_argument(
        "--table", action="store_true", help="print only the law comparison table (Markdown)"
    )
    args = parser.parse_args(argv)
    try:
        from mavctl.experiments.campaign.report import main as report_main
    except ImportError as exc:
        print(
            f"mavctl campaign report: not available ({exc}); it needs "
            "mavctl.experiments.campaign.report and the extra: pip install "
            "'mavctl-fntsmc[campaign]'",
            file=sys.stderr,
        )
        return 2
    first = Path(args.dir[0])
    rc = report_main(
        first,
        Path(args.out) if args.out else first / "report",
        table_only=args.table,
        also=[Path(d) for d in args.dir[1:]],
    )
    return rc if isinstance(rc, int) else 0


def _campaign(argv: list[str]) -> int:
    """`mavctl campaign`: 0 done (or nothing left), 2 bad spec or arguments, 130 SIGINT."""
    if argv[:1] == ["report"]:
        return _campaign_report(argv[1:])
    args = _campaign_parser().parse_args(argv)
    if args.workers is not None and args.workers < 1:
        print(f"mavctl: error: --workers: must be >= 1 (got {args.workers})", file=sys.stderr)
        return 2
    try:
        from mavctl.experiments.campaign.engine import run_campaign
    except ImportError as exc:
        print(
            f"mavctl campaign: {exc}; install the extra: pip install 'mavctl-fntsmc[campaign]'",
            file=sys.stderr,
        )
        return 2
    from mavctl.experiments.campaign.spec import load_campaign

    try:
        spec = load_campaign(args.spec)
    except ParamsError as exc:
        print(f"mavctl: error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out) if args.out else Path("out/campaigns") / spec.name
    try:
        summary = run_campaign(spec, out, args.scheduler, args.workers)
    except ParamsError as exc:  # OUT holds another campaign's rows
        print(f"mavctl: error: {exc}", file=sys.stderr)
        return 2
    outcomes = ", ".join(f"{n} {k}" for k, n in sorted(summary.outcomes.items())) or "none"
    print(
        f"campaign {spec.name}: {summary.flown} runs flown ({outcomes}), {summary.skipped} "
        f"skipped, of {summary.total}, in {summary.wall_time_s:.1f} s; rows in {out}/runs",
        flush=True,
    )
    return 130 if summary.interrupted else 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["campaign"]:
        return _campaign(argv[1:])
    if argv[:1] == ["sim"]:
        from sim.service.cli import main as sim_main

        return sim_main(argv[1:])
    if argv[:1] == ["demo"]:
        from mavctl.experiments.demo import main as demo_main

        return demo_main(argv[1:])
    if argv[:1] == ["hil"]:
        from mavctl.experiments.hil_flight import main as hil_main

        return hil_main(argv[1:])
    args = _build_parser().parse_args(argv)
    if args.command == "mission":
        from mavctl.service.mission_tool import run as mission_run

        return mission_run(args.action, args.file, args.gcs, args.type)
    if args.command == "check":
        try:
            return _run_check(args)
        except ParamsError as exc:
            print(f"mavctl: error: {exc}", file=sys.stderr)
            return 2
    if args.command == "run":
        try:
            return _run_controller(args)
        except ParamsError as exc:
            print(f"mavctl: error: {exc}", file=sys.stderr)
            return 2
    if args.scenario == HIL_SCENARIO:
        return _simulate_hil(args)
    if args.scenario in FAULT_SCENARIOS:
        from mavctl.experiments.fault_scenarios import main_simulate

        try:
            airframe, gains, laws = _load_simulate_inputs(args)
        except ParamsError as exc:
            print(f"mavctl: error: {exc}", file=sys.stderr)
            return 2
        payload = main_simulate(args.scenario, airframe, gains, laws, args, sys.stdout)
        if args.json:
            _write_json(payload, args.json)
        return 0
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
        _write_json(summaries[0] if len(summaries) == 1 else summaries, args.json)
    if args.plot:
        from mavctl.experiments.plots import plot_results

        plot_results(results, args.plot)
    if args.csv:
        _write_csv(results, args.csv)
    return 0


if __name__ == "__main__":
    sys.exit(main())
