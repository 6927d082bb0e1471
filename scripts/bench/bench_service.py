"""Process-level benchmark: the two real processes over UDP on loopback (informational).

Usage::

    PYTHONPATH=. python scripts/bench/bench_service.py            # ~2.5 min
    PYTHONPATH=. python scripts/bench/bench_service.py --quick    # ~40 s

``python scripts/bench`` prints these rows in its table too (this module is imported by
it); run alone it prints just them. Both runs spawn ``mavctl sim`` and ``mavctl run`` as separate
processes (``python -m mavctl.cli``) on free loopback UDP ports, as mavctl.experiments.demo and
mavctl.experiments.hil_flight do, and this process is the ground station:

* lockstep SITL (``mavctl sim --lockstep`` + ``mavctl run --lockstep``): the paper's HIL
  waypoint mission of mavctl.experiments.hil (w0 -> w1 -> w2 -> w3 at 0.5 m/s, then the
  hold at w3; 75 s of vehicle time, the first 20 s, the climb to w1, with --quick),
  uploaded and flown in AUTO.MISSION with the GCS exchanges of mavctl.experiments.hil_flight
  (its Gcs: MPC_TKO_SPEED, the mission upload, the mode, arming). Flown twice:

  - quad_x with the flight gains, attitude loop and simulator step at 1 kHz (the issue's
    lockstep figure, target >= 4x real time);
  - quanser_hover with the HIL gains (the emulated rig at its 500 Hz, as ``mavctl hil``).

  Real-time factor = vehicle seconds flown / wall seconds, from the arming ACK to the
  telemetry sample at the end of the mission. Unlike ``mavctl hil`` neither --trace-csv
  nor --tlog is written (file output is not what is measured here).
* real time (``mavctl sim`` + ``mavctl run --duration D --stats-json F``, no lockstep):
  quad_x with the flight gains at 1 kHz, armed and hovering (NAV_TAKEOFF to
  MIS_TAKEOFF_ALT, then AUTO.LOITER) for D = 60 s of wall time (10 s with --quick). The
  figures are the controller's own loop statistics (mavctl.service.loop_stats.LoopStats:
  achieved rate, period jitter |period - 1 ms| p50/p99, overruns, compute time) and its memory,
  VmRSS and VmHWM from /proc/<pid>/status, sampled every 0.5 s while it runs (the last
  VmHWM sample is the peak; Linux only). The simulator runs its default real-time
  configuration: 1 ms physics step, state pair at 250 Hz.

Targets (issue 6): lockstep at 1 kHz >= 4x real time; real time: achieved rate within 0.5 %
of nominal, jitter p99 <= 200 us, overruns < 0.1 %, controller RSS <= 100 MB.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import shutil
import sys
import tempfile
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from mavctl.experiments.demo import DemoError, _spawn, _stop, free_udp_port
from mavctl.experiments.hil import HIL_WAYPOINTS_G, hil_trajectory
from mavctl.experiments.hil_flight import Gcs, start_mission
from mavctl.link.dialect import mavlink, open_link
from mavctl.link.frames import vec_g_from_ned

RT_PRIORITY = 50  # real time: the controller under SCHED_FIFO (mavctl run --rt-priority)
LOCKSTEP_RTF_TARGET = 4.0  # lockstep SITL at 1 kHz, vehicle s / wall s
RATE_TOL = 0.005  # achieved rate within 0.5 % of nominal
JITTER_P99_US = 200.0  # period jitter p99 [us]
OVERRUN_MAX = 0.001  # overruns < 0.1 % of the steps
RSS_MAX_MB = 100.0  # controller resident memory [MB]
QUICK_MISSION_S = 20.0  # --quick: the climb to w1 [s of vehicle time]
RSS_SAMPLE_S = 0.5  # /proc/<pid>/status sampling period [s]
WP_ACCEPT_M = 0.5  # a waypoint counts as reached within this distance [m]


@dataclass(frozen=True)
class LockstepCase:
    """One lockstep flight: airframe and gains names, the loop rate they give [Hz]."""

    airframe: str
    gains: str
    rate_hz: float
    formal: bool  # the target applies (1 kHz) or the row is for reference


LOCKSTEP_CASES = (
    LockstepCase("quad_x", "flight", 1000.0, True),
    LockstepCase("quanser_hover", "hil", 500.0, False),
)


@dataclass
class LockstepResult:
    sim_s: float  # vehicle time flown after arming [s]
    wall_s: float  # wall time of that flight [s]
    reached: list[int]  # waypoints (1..3) the vehicle came within WP_ACCEPT_M of
    stats: dict  # the controller's --stats-json (clock: vehicle time)

    @property
    def rtf(self) -> float:
        return self.sim_s / self.wall_s


@dataclass
class RealtimeResult:
    stats: dict  # the controller's --stats-json (clock: monotonic)
    rss_mb: list[float] = field(default_factory=list)  # VmRSS samples [MB]
    rss_t_s: list[float] = field(default_factory=list)  # their times since the start [s]
    hwm_mb: float = math.nan  # last VmHWM sample [MB]
    max_alt_m: float = math.nan  # highest altitude seen by the GCS [m]
    last_alt_m: float = math.nan  # last altitude seen [m]
    duration_s: float = 0.0  # --duration given to the controller [s]


def _py() -> list[str]:
    return [sys.executable, "-m", "mavctl.cli"]


def proc_status_mb(pid: int) -> dict[str, float]:
    """VmRSS and VmHWM [MB] of a running process, from /proc/<pid>/status ({} if gone)."""
    out: dict[str, float] = {}
    try:
        text = Path(f"/proc/{pid}/status").read_text()
    except OSError:
        return out
    for line in text.splitlines():
        key, _, rest = line.partition(":")
        if key in ("VmRSS", "VmHWM"):
            out[key] = float(rest.split()[0]) / 1024.0  # kB -> MB
    return out


def _read_stats(path: Path) -> dict:
    try:
        return json.loads(path.read_text())
    except (OSError, ValueError):
        return {}


# --------------------------------------------------------------------------- lockstep


def fly_lockstep(
    case: LockstepCase, duration_s: float, out: Path, timeout_s: float = 300.0
) -> LockstepResult:
    """Fly the HIL mission for duration_s [s] of vehicle time with the two lockstep processes.

    The ground-station side is mavctl.experiments.hil_flight's: MPC_TKO_SPEED = 0.5 m/s, the
    mission of
    mission_items(), AUTO.MISSION, arm; then it follows LOCAL_POSITION_NED (vehicle time).
    """
    p_vehicle, p_gcs = free_udp_port(), free_udp_port()
    tag = f"lockstep_{case.airframe}"
    stats_path = out / f"{tag}.json"
    procs = [
        _spawn(
            _py() + ["sim", "--lockstep", "--airframe", case.airframe]
            + ["--endpoint", f"udpin:127.0.0.1:{p_vehicle}"],
            out / f"{tag}_sim.log",
        ),
        _spawn(
            _py() + ["run", "--lockstep", "--airframe", case.airframe, "--gains", case.gains]
            + ["--vehicle", f"udpout:127.0.0.1:{p_vehicle}", "--gcs", f"udpin:127.0.0.1:{p_gcs}"]
            + ["--stats-json", str(stats_path), "--param-store", str(out / "params")],
            out / f"{tag}_controller.log",
        ),
    ]  # fmt: skip
    gcs = Gcs(f"udpout:127.0.0.1:{p_gcs}", procs, out)
    reached: list[int] = []
    try:
        start_mission(gcs)
        wall0 = time.perf_counter()
        t0 = None
        t = 0.0
        while True:
            if time.perf_counter() - wall0 > timeout_s:
                raise DemoError(f"{tag}: not finished within {timeout_s:.0f} s wall time")
            msg = gcs.recv("LOCAL_POSITION_NED", 10.0)
            if msg is None:
                raise DemoError(f"{tag}: telemetry stopped")
            t = msg.time_boot_ms * 1e-3
            t0 = t if t0 is None else t0
            r = vec_g_from_ned((msg.x, msg.y, msg.z))
            nxt = len(reached) + 1
            if nxt < len(HIL_WAYPOINTS_G) and math.dist(r, HIL_WAYPOINTS_G[nxt]) < WP_ACCEPT_M:
                reached.append(nxt)
            if t - t0 >= duration_s:
                break
        wall = time.perf_counter() - wall0
    finally:
        gcs.close()
        _stop(procs)
    # the sim's time starts at the first armed command, i.e. at the arming: flown = t
    return LockstepResult(t, wall, reached, _read_stats(stats_path))


# --------------------------------------------------------------------------- real time


def hover_realtime(duration_s: float, out: Path, airframe: str = "quad_x") -> RealtimeResult:
    """Real-time sim + controller (flight gains, 1 kHz) for duration_s [s] of wall time,
    armed and hovering at MIS_TAKEOFF_ALT; returns the controller's loop stats and memory."""
    p_vehicle, p_gcs = free_udp_port(), free_udp_port()
    stats_path = out / "realtime.json"
    sim = _spawn(
        _py() + ["sim", "--airframe", airframe, "--endpoint", f"udpin:127.0.0.1:{p_vehicle}"],
        out / "realtime_sim.log",
    )
    ctl = _spawn(
        _py() + ["run", "--airframe", airframe, "--gains", "flight"]
        + ["--vehicle", f"udpout:127.0.0.1:{p_vehicle}", "--gcs", f"udpin:127.0.0.1:{p_gcs}"]
        + ["--duration", f"{duration_s:g}", "--stats-json", str(stats_path)]
        + ["--param-store", str(out / "params"), "--rt-priority", str(RT_PRIORITY)],
        out / "realtime_controller.log",
    )  # fmt: skip
    res = RealtimeResult(stats={}, duration_s=duration_s)
    link = open_link(f"udpout:127.0.0.1:{p_gcs}", 255, mavlink.MAV_COMP_ID_MISSIONPLANNER)
    next_hb = next_rss = 0.0
    armed = took_off = False
    sent_at = -math.inf
    try:
        t0 = time.monotonic()
        end = t0 + duration_s + 60.0  # startup + the run + margin
        while ctl.poll() is None:
            now = time.monotonic()
            if now > end:
                raise DemoError("the real-time controller did not stop after --duration")
            if sim.poll() is not None:
                raise DemoError(f"the real-time simulator exited ({sim.returncode})")
            if now >= next_hb:
                next_hb = now + 1.0
                link.mav.heartbeat_send(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                )
            if now >= next_rss:
                next_rss = now + RSS_SAMPLE_S
                mem = proc_status_mb(ctl.pid)
                if "VmRSS" in mem:
                    res.rss_mb.append(mem["VmRSS"])
                    res.rss_t_s.append(now - t0)
                    res.hwm_mb = mem.get("VmHWM", res.hwm_mb)
            msg = link.recv_match(
                type=["LOCAL_POSITION_NED", "COMMAND_ACK"], blocking=True, timeout=0.05
            )
            if msg is None:
                continue
            if msg.get_type() == "COMMAND_ACK":
                ok = msg.result == mavlink.MAV_RESULT_ACCEPTED
                if msg.command == mavlink.MAV_CMD_COMPONENT_ARM_DISARM and ok:
                    armed = True
                    sent_at = -math.inf
                elif msg.command == mavlink.MAV_CMD_NAV_TAKEOFF and ok:
                    took_off = True
                continue
            alt = -msg.z
            res.last_alt_m = alt
            res.max_alt_m = alt if math.isnan(res.max_alt_m) else max(res.max_alt_m, alt)
            if not took_off and now - sent_at > 1.0:  # (re)send arm, then take-off
                sent_at = now
                if not armed:
                    link.mav.command_long_send(
                        1, 1, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0
                    )
                else:
                    nan = math.nan
                    link.mav.command_long_send(
                        1, 1, mavlink.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, nan, nan, nan, nan
                    )
    finally:
        link.close()
        _stop([ctl, sim])
    res.stats = _read_stats(stats_path)
    return res


# --------------------------------------------------------------------------- rows


def _row(metric: str, value: str = "", **kw: str) -> dict[str, str]:
    """A bench table row as a dict of its fields (airframe column: 'sitl')."""
    return {"airframe": "sitl", "metric": metric, "median": value, **kw}


def _mark(ok: bool, formal: bool) -> str:
    word = "PASS" if ok else "MISS"
    return word if formal else f"({word})"


def lockstep_rows(quick: bool, out: Path) -> list[dict[str, str]]:
    mission = hil_trajectory().end_time_s
    duration = min(QUICK_MISSION_S, mission) if quick else mission
    what = "climb to w1" if duration < mission else "w0 -> w1 -> w2 -> w3 + hold"
    rows = []
    for case in LOCKSTEP_CASES:
        label = f"lockstep SITL {case.airframe} {case.rate_hz:g} Hz, RTF"
        print(f"  lockstep {case.airframe} ({duration:g} s mission) ...", file=sys.stderr)
        try:
            r = fly_lockstep(case, duration, out)
        except DemoError as exc:
            rows.append(_row(label, "error", note=f"{exc} (logs in {out})"))
            continue
        s = r.stats
        compute = (
            f"controller compute median {s['compute_median_us']:.0f} / p99 "
            f"{s['compute_p99_us']:.0f} us; "
            if "compute_median_us" in s
            else ""
        )
        reached = ",".join(f"w{i}" for i in r.reached) or "none"
        rows.append(
            _row(
                label,
                f"{r.rtf:.1f}x",
                n="1",
                target=f">= {LOCKSTEP_RTF_TARGET:g}x",
                ratio=f"{r.rtf / LOCKSTEP_RTF_TARGET:.2f}x of target",
                mark=_mark(r.rtf >= LOCKSTEP_RTF_TARGET, case.formal),
                note=f"{r.sim_s:.1f} s flown ({what}, gains {case.gains}) in {r.wall_s:.1f} s "
                f"wall; {compute}reached {reached}",
            )
        )
    return rows


def realtime_rows(quick: bool, out: Path) -> list[dict[str, str]]:
    duration = 10.0 if quick else 60.0
    print(f"  real time quad_x 1 kHz ({duration:g} s) ...", file=sys.stderr)
    head = f"real time 1 kHz, {duration:g} s"
    try:
        r = hover_realtime(duration, out)
    except DemoError as exc:
        return [_row(f"{head}: error", note=f"{exc} (logs in {out})")]
    s = r.stats
    if "achieved_rate_hz" not in s:
        return [_row(f"{head}: no loop statistics", note=f"see {out}/realtime_controller.log")]
    nominal = s["nominal_rate_hz"]
    dev = s["achieved_rate_hz"] / nominal - 1.0
    hover = (
        f"armed hover, max altitude {r.max_alt_m:.2f} m, last {r.last_alt_m:.2f} m"
        if not math.isnan(r.max_alt_m)
        else "no telemetry"
    )
    rss_max = max(r.rss_mb) if r.rss_mb else math.nan
    peak = max(rss_max, r.hwm_mb) if not math.isnan(r.hwm_mb) else rss_max
    return [
        _row(
            f"{head}: achieved rate [Hz]",
            f"{s['achieved_rate_hz']:.1f}",
            n=str(s["steps"]),
            target=f"within {100 * RATE_TOL:g} % of {nominal:g}",
            ratio=f"{100 * dev:+.3f} %",
            mark=_mark(abs(dev) <= RATE_TOL, True),
            note=f"{hover}; monotonic clock of the controller",
        ),
        _row(
            f"{head}: period jitter [us]",
            f"{s['jitter_p50_us']:.0f}",
            p99=f"{s['jitter_p99_us']:.0f}",
            n=str(s["steps"] - 1),
            target=f"p99 <= {JITTER_P99_US:g} us",
            ratio=f"{s['jitter_p99_us'] / JITTER_P99_US:.2f}x of target",
            mark=_mark(s["jitter_p99_us"] <= JITTER_P99_US, True),
            note="|actual period - 1 ms|, median and p99",
        ),
        _row(
            f"{head}: overruns",
            f"{100 * s['overrun_fraction']:.3f} %",
            n=str(s["overruns"]),
            target=f"< {100 * OVERRUN_MAX:g} %",
            ratio=f"{s['overrun_fraction'] / OVERRUN_MAX:.2f}x of target",
            mark=_mark(s["overrun_fraction"] < OVERRUN_MAX, True),
            note="compute > 1 ms or started > 1 ms late",
        ),
        _row(
            f"{head}: compute per step [us]",
            f"{s['compute_median_us']:.0f}",
            p99=f"{s['compute_p99_us']:.0f}",
            n=str(s["steps"]),
            note=f"autopilot + controller + command out; max {s['compute_max_us']:.0f} us",
        ),
        _row(
            f"{head}: controller RSS [MB]",
            f"{r.rss_mb[-1]:.1f}" if r.rss_mb else "?",
            p99="-",
            n=str(len(r.rss_mb)),
            target=f"<= {RSS_MAX_MB:g} MB",
            ratio=f"{peak / RSS_MAX_MB:.2f}x of target" if not math.isnan(peak) else "-",
            mark=_mark(peak <= RSS_MAX_MB, True) if not math.isnan(peak) else "-",
            note=f"last VmRSS sample; peak VmHWM {r.hwm_mb:.1f} MB (/proc, every "
            f"{RSS_SAMPLE_S:g} s)",
        ),
    ]


def service_rows(quick: bool, out: Path | None = None) -> list[dict[str, str]]:
    """Every process-level row (lockstep, then real time); logs go to out (a temp dir if
    None, removed afterwards unless something failed)."""
    if out is not None:
        out.mkdir(parents=True, exist_ok=True)
        return lockstep_rows(quick, out) + realtime_rows(quick, out)
    tmp = Path(tempfile.mkdtemp(prefix="mavctl_bench_"))
    rows = lockstep_rows(quick, tmp) + realtime_rows(quick, tmp)
    if not any("logs in" in r.get("note", "") or "see " in r.get("note", "") for r in rows):
        shutil.rmtree(tmp, ignore_errors=True)  # nothing failed: the logs are not needed
    return rows


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Benchmark the two processes over UDP.")
    parser.add_argument("--quick", action="store_true", help="20 s mission, 10 s real time")
    parser.add_argument("--out", type=Path, help="keep the process logs in this folder")
    args = parser.parse_args(argv)
    rows = service_rows(args.quick, args.out)
    width = max(len(r["metric"]) for r in rows)
    for r in rows:
        print(
            f"{r['metric']:<{width}}  {r.get('median', ''):>10}  {r.get('p99', ''):>6}  "
            f"{r.get('target', ''):<22}  {r.get('mark', '')}  {r.get('note', '')}".rstrip()
        )
    print(f"pid {os.getpid()} done (informational, exit 0)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
