"""`mavctl sim` (also `python -m sim`, `python -m sim.service`): the command line.

Builds the :class:`~sim.service.vehicle.SimVehicle` of the options, opens the endpoint and
runs :func:`sim.service.link.run` until SIGINT/SIGTERM or --duration; then the trace is
flushed, a one-line summary (sim time, steps, wall time, real-time factor, the counters)
printed, --stats-json written, exit 0. Bad options: a message and exit 2.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from mavctl.core.config import Airframe
from mavctl.link.bandwidth import byte_rate, serial_refusal, serial_summary
from mavctl.link.dialect import mavlink, open_link
from mavctl.link.geodesy import Home
from mavctl.link.vehicle_link import SERIAL, link_profile
from mavctl.model.loader import ParamsError, load_airframe, resolve_params_path
from sim.plant.disturbances import (
    Disturbance,
    NoDisturbance,
    SinusoidalDisturbance,
    UniformDisturbance,
)
from sim.service.autopilots import AUTOPILOTS
from sim.service.link import DEFAULT_ENDPOINT, PEER_TIMEOUT_S, RunResult, run, stop_on_signals
from sim.service.streams import SERIAL_INTERVALS_US
from sim.service.vehicle import DEFAULT_HOME

__all__ = ["build_parser", "main"]


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mavctl sim",
        description="The simulated multirotor as a MAVLink HIL/SITL vehicle "
        "(state out, HIL_ACTUATOR_CONTROLS in); real time or lockstep.",
    )
    add = parser.add_argument
    add(
        "--endpoint",
        default=DEFAULT_ENDPOINT,
        metavar="URL",
        help=f"pymavlink connection string (default {DEFAULT_ENDPOINT}; serial: DEVICE,BAUD)",
    )
    add("--airframe", default="quad_x", help="airframe file or name in params/airframes")
    add("--seed", type=int, default=0, help="disturbance seed (default 0)")
    add(
        "--disturbance",
        default="auto",
        choices=["auto", "none", "uniform", "sine"],
        help="auto (default): sine for an emulated rig (the paper's HIL force), else none; "
        "none; uniform in the bounds (3), (8), redrawn every --dt; sine on the force",
    )
    add("--rho-F", type=float, default=0.7, metavar="N", help="uniform force bound (0.7 N)")
    add("--rho-T", type=float, default=0.05, metavar="NM", help="uniform torque bound (0.05)")
    add(
        "--sine-amplitude-F",
        type=float,
        default=0.01,
        metavar="N",
        help="sine force amplitude per axis (default 0.01 N)",
    )
    add("--sine-omega", type=float, default=math.pi, metavar="RAD_S", help="default pi rad/s")
    add(
        "--dt",
        type=float,
        default=None,
        metavar="S",
        help="physics/lockstep step (default 0.001, or an emulated rig's measurement period, "
        "0.002 for quanser_hover; lockstep: whole ms)",
    )
    add("--lockstep", action="store_true", help="advance one step per matching command")
    add(
        "--autopilot",
        default="none",
        choices=sorted(AUTOPILOTS),
        help="none (default): the state out, rotor commands in; px4: a PX4 multicopter "
        "flown with SET_ATTITUDE_TARGET in OFFBOARD (dt default 0.01 in lockstep, state 50 Hz); "
        "ardupilot: ArduCopter, SET_ATTITUDE_TARGET in GUIDED / GUIDED_NOGPS (dt 0.01 in "
        "lockstep, 0.0025 in real time, state 50 Hz)",
    )
    add(
        "--command-timeout",
        type=float,
        default=0.5,
        metavar="S",
        help="real time: cut the rotors after this long without commands (default 0.5)",
    )
    add(
        "--state-rate",
        type=float,
        default=None,
        metavar="HZ",
        help="real time: rate of the ATTITUDE_QUATERNION + LOCAL_POSITION_NED pair (default "
        "250, or an emulated rig's measurement rate)",
    )
    add(
        "--position-rate",
        type=float,
        default=None,
        metavar="HZ",
        help="rate of LOCAL_POSITION_NED within the state, on sim time (default: with every "
        "state; a serial endpoint: 100, the position loop's rate, to fit the line)",
    )
    add(
        "--home",
        default="{},{},{}".format(*DEFAULT_HOME),
        metavar="LAT,LON,ALT",
        help="origin of the local frame [deg, deg, m AMSL] (default %(default)s)",
    )
    add(
        "--fail-rotor",
        action="append",
        default=[],
        metavar="N@T[:F]",
        help="fail rotor N (1..nr) at sim time T [s], stuck at F [N] (default 0); repeatable",
    )
    add(
        "--trace-csv",
        metavar="FILE",
        help="write the true state, rotor thrusts and rotor commands every step",
    )
    add("--duration", type=float, default=None, metavar="S", help="stop after this sim time")
    add(
        "--stats-json",
        metavar="FILE",
        help="at exit, write the run's figures and counters (errors: their sum) as JSON",
    )
    add(
        "--battery-soc",
        type=float,
        default=1.0,
        metavar="S",
        help="the pack's initial state of charge in [0, 1] (default 1: full); e.g. 0.16, just "
        "above PX4's BAT_LOW_THR, to reach the low-battery failsafe",
    )
    add(
        "--battery-scale",
        type=float,
        default=1.0,
        metavar="K",
        help="the pack's capacity times K > 0 (default 1); a small K drains it in seconds",
    )
    add("--sysid", type=int, default=1, help="MAVLink system id (default 1)")
    add(
        "--compid",
        type=int,
        default=mavlink.MAV_COMP_ID_AUTOPILOT1,
        help="MAVLink component id (default 1, MAV_COMP_ID_AUTOPILOT1)",
    )
    return parser


class _UsageError(ValueError):
    pass


def _parse_home(text: str) -> Home:
    try:
        lat, lon, alt = (float(p) for p in text.split(","))
    except ValueError:
        raise _UsageError(f"--home: expected LAT,LON,ALT (got {text!r})") from None
    if not (-90.0 <= lat <= 90.0 and -180.0 <= lon <= 180.0 and math.isfinite(alt)):
        raise _UsageError(f"--home: latitude/longitude out of range (got {text!r})")
    return Home(lat, lon, alt)


def _check(args: argparse.Namespace) -> None:
    def finite(name: str, x: float, lo: float = 0.0, strict: bool = False) -> None:
        ok = math.isfinite(x) and (x > lo if strict else x >= lo)
        if not ok:
            raise _UsageError(f"{name}: must be {'>' if strict else '>='} {lo:g} (got {x})")

    finite("--rho-F", args.rho_F)
    finite("--rho-T", args.rho_T)
    finite("--sine-amplitude-F", args.sine_amplitude_F)
    if not math.isfinite(args.sine_omega):
        raise _UsageError(f"--sine-omega: must be finite (got {args.sine_omega})")
    finite("--command-timeout", args.command_timeout, strict=True)
    if args.state_rate is not None:
        finite("--state-rate", args.state_rate, strict=True)
    if args.position_rate is not None:
        finite("--position-rate", args.position_rate, strict=True)
    if args.duration is not None:
        finite("--duration", args.duration, strict=True)
    if not 0.0 <= args.battery_soc <= 1.0:
        raise _UsageError(f"--battery-soc: must be in [0, 1] (got {args.battery_soc})")
    finite("--battery-scale", args.battery_scale, strict=True)
    if args.seed < 0:
        raise _UsageError(f"--seed: must be >= 0 (got {args.seed})")
    if not 1 <= args.sysid <= 255:
        raise _UsageError(f"--sysid: must be in 1..255 (got {args.sysid})")
    if not 1 <= args.compid <= 255:
        raise _UsageError(f"--compid: must be in 1..255 (got {args.compid})")
    if args.dt is None:
        return
    dt_us = args.dt * 1e6
    if not (math.isfinite(dt_us) and 1 <= dt_us <= 100_000 and abs(dt_us - round(dt_us)) < 1e-6):
        raise _UsageError(f"--dt: must be a whole number of us in [1e-6, 0.1] s (got {args.dt})")
    if args.lockstep and round(dt_us) % 1000:
        raise _UsageError(f"--dt: in lockstep must be a whole number of ms (got {args.dt})")


def _rotor_failures(specs: Sequence[str]) -> list[tuple[float, int, float | None]]:
    """--fail-rotor N@T[:F] -> (T [s], N, F [N]); _UsageError for a malformed one."""
    out = []
    for spec in specs:
        try:
            rotor, rest = spec.split("@", 1)
            t_text, _, f_text = rest.partition(":")
            t, f = float(t_text), float(f_text) if f_text else 0.0
            if not (math.isfinite(t) and t >= 0.0 and math.isfinite(f) and f >= 0.0):
                raise ValueError
            out.append((t, int(rotor), f))
        except ValueError:
            raise _UsageError(f"--fail-rotor: expected N@T[:F] (got {spec!r})") from None
    return out


def _disturbance(args: argparse.Namespace, airframe: Airframe) -> Disturbance:
    if args.disturbance == "auto":
        args.disturbance = "sine" if airframe.rig is not None else "none"
    if args.disturbance == "uniform":
        rng = np.random.default_rng(args.seed)
        return UniformDisturbance(args.rho_F, args.rho_T, rng, hold_s=round(args.dt * 1e6) * 1e-6)
    if args.disturbance == "sine":
        return SinusoidalDisturbance(
            amplitude_F_N=args.sine_amplitude_F, omega_rad_s=args.sine_omega
        )
    return NoDisturbance()


def _write_stats(path: str, result: RunResult) -> None:
    """--stats-json: the run's figures and counters (RunResult.as_dict)."""
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    Path(path).write_text(json.dumps(result.as_dict(), indent=2) + "\n")


def main(argv: list[str] | None = None) -> int:
    """`mavctl sim [options]`: run the simulated vehicle until SIGINT/SIGTERM or --duration."""
    args = build_parser().parse_args(None if argv is None else list(argv))
    try:
        _check(args)
        home = _parse_home(args.home)
        airframe = load_airframe(resolve_params_path(args.airframe, "airframes"))
        rig = airframe.rig
        autopilot = AUTOPILOTS[args.autopilot]
        if args.dt is None:
            args.dt = autopilot.lockstep_dt_s if args.lockstep else autopilot.real_time_dt_s
        if args.dt is None:
            args.dt = 1.0 / rig.measurement_rate_hz if rig is not None else 0.001
            _check(args)
        if args.state_rate is None:
            args.state_rate = autopilot.state_rate_hz
        if args.state_rate is None:
            args.state_rate = rig.measurement_rate_hz if rig is not None else 250.0
    except (ParamsError, _UsageError) as exc:
        print(f"mavctl sim: error: {exc}", file=sys.stderr)
        return 2
    profile = link_profile(args.endpoint)
    if args.position_rate is None:
        args.position_rate = profile.position_rate_hz
    trace = None
    if args.trace_csv:
        try:
            Path(args.trace_csv).parent.mkdir(parents=True, exist_ok=True)
            trace = open(args.trace_csv, "w", buffering=1 << 16)  # noqa: SIM115
        except OSError as exc:
            print(f"mavctl sim: error: --trace-csv: {exc}", file=sys.stderr)
            return 2
    try:
        vehicle = autopilot.vehicle(
            airframe,
            dt_s=args.dt,
            lockstep=args.lockstep,
            disturbance=_disturbance(args, airframe),
            command_timeout_s=args.command_timeout,
            state_rate_hz=args.state_rate,
            home=home,
            sysid=args.sysid,
            compid=args.compid,
            trace=trace,
            seed=args.seed,
            rotor_failures=_rotor_failures(args.fail_rotor),
            position_rate_hz=args.position_rate,
            stream_intervals_us=SERIAL_INTERVALS_US if profile is SERIAL else None,
            battery_soc=args.battery_soc,
            battery_capacity_scale=args.battery_scale,
        )
        rate = byte_rate(vehicle.link_flows())
        refusal = serial_refusal(args.endpoint, rate)
        if refusal is not None:  # the line cannot carry the streams: what it would need
            raise _UsageError(refusal)
    except (ValueError, _UsageError) as exc:
        print(f"mavctl sim: error: {exc}", file=sys.stderr)
        if trace is not None:
            trace.close()
        return 2
    try:
        conn = open_link(args.endpoint, args.sysid, args.compid, udp_timeout=PEER_TIMEOUT_S)
    except Exception as exc:
        print(f"mavctl sim: error: cannot open --endpoint {args.endpoint}: {exc}", file=sys.stderr)
        if trace is not None:
            trace.close()
        return 2
    mode = "lockstep" if args.lockstep else "real time"
    mode += "" if args.autopilot == "none" else f", autopilot {args.autopilot}"
    print(
        f"mavctl sim: {airframe.name} ({airframe.nr} rotors) on {args.endpoint} as "
        f"{args.sysid}/{args.compid}, {mode}, dt {vehicle.dt_s * 1e3:g} ms, "
        f"disturbance {args.disturbance} (seed {args.seed}); "
        f"{serial_summary(args.endpoint, rate)}",
        flush=True,
    )
    try:
        with stop_on_signals() as should_stop:
            result = run(vehicle, conn, duration_s=args.duration, should_stop=should_stop)
    finally:
        if trace is not None:
            trace.close()
        try:
            conn.close()
        except Exception:
            pass
    print(result.summary(), flush=True)
    if args.stats_json:
        _write_stats(args.stats_json, result)
    return 0
