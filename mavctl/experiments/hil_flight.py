"""`mavctl hil`: the paper's HIL experiment (Sec. IV-B, Figs. 6-8) flown over MAVLink.

The two processes a user would run, on loopback, in lockstep:

    mavctl sim --airframe quanser_hover --lockstep      the emulated Quanser 3-DOF Hover
                                                        (sim.plant.quanser_rig): encoder angles,
                                                        no rate, 500 Hz, the simulated
                                                        translation (6)-(7) with m = 0.7 kg
    mavctl run --airframe quanser_hover --gains hil --lockstep --law L
                                                        the controller, 500 Hz / 50 Hz, its
                                                        rate estimator chosen by the
                                                        airframe file ([sensors])

and this module as the ground station, for each law: it sets the take-off climb speed
(MPC_TKO_SPEED = 0.5 m/s) and the paper's constant-speed segments (MPC_AUTO_MODE = 0: vbar
steps at the corners, as Sec. IV-B's command; the navigator's default is jerk-limited),
uploads the mission (MISSION_ITEM_INT, MAV_FRAME_LOCAL_NED)

    0 DO_CHANGE_SPEED 0.5 m/s      the paper's vbar
    1 NAV_TAKEOFF     10 m, yaw 0  w0 = (0, 0, 0) -> w1 = (0, 0, 10) m, heading North
    2 NAV_WAYPOINT    w2 = 10 m north, 10 m up
    3 NAV_WAYPOINT    w3 = 10 m north, 10 m west (NED y = -10 m), 10 m up

switches to AUTO.MISSION, arms (the mission starts at arming) and records until the
vehicle time since arming passes the in-process run's duration (mavctl.experiments.hil: 60 s of
segments + HIL_HOLD_S at w3). With MPC_AUTO_MODE = 0 the navigator flies every item as one
straight segment at constant speed (mavctl.autopilot.navigator), so the command is the
paper's r_G bar; it moves on to the next item once the vehicle is within NAV_ACC_RAD
(0.5 m) of the reached one, which with these errors (centimetres) is at once.

Where the record comes from (mavctl.experiments.hil.HilRecord, source "mavlink-lockstep")
    t_s, r_G, euler_rad   the simulator's --trace-csv (the true rig attitude and simulated
                          position at every 2 ms step), t = 0 at arming;
    rbar_G                POSITION_TARGET_LOCAL_NED from the controller (requested at
                          100 Hz), linearly interpolated onto the trace times (the command
                          is piecewise linear, so this is exact between corners);
    Tbar_B, Fbar_N        from the rotor commands the rig received (trace columns u_i [V]):
                          [F; T] = Gamma f, f_i = kf u_i (17)-(18), i.e. the torque and force
                          the allocator commanded; they equal the attitude controller's Tbar
                          and |Fbar| whenever CA2 meets them exactly (no bound active);
    waypoint_times_s      when rbar arrives at w1, w2, w3 (first sample within 2 cm).

Output folder: hil_<law>.tlog (the GCS link), sim_<law>.csv (trace), *.log (process
output), fig6/7/8 PNGs (mavctl.experiments.plots.plot_hil_figures) and hil.json with each law's
mavctl.experiments.hil.hil_metrics, the paper's claims (mavctl.experiments.hil.paper_claims) and
the wall time.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from mavctl.core.controller import Law
from mavctl.core.effectiveness import gamma_matrix
from mavctl.core.so3 import euler_zyx_from_quat
from mavctl.experiments.demo import DemoError, _spawn, _stop, free_udp_port
from mavctl.experiments.hil import (
    HIL_HOLD_S,
    HIL_SPEED_M_S,
    HIL_WAYPOINTS_G,
    LAWS,
    HilRecord,
    hil_metrics,
    hil_summary_line,
    hil_trajectory,
    paper_claims,
)
from mavctl.link.dialect import mavlink, open_link
from mavctl.link.frames import vec_g_from_ned, vec_ned_from_g
from mavctl.model.loader import load_airframe, resolve_params_path
from mavctl.model.settings import AutoMode

AIRFRAME = "quanser_hover"
GAINS = "hil"
TARGET_INTERVAL_US = 10_000  # POSITION_TARGET_LOCAL_NED at 100 Hz of vehicle time
WAYPOINT_TOL_M = 0.02  # rbar "at" a waypoint [m]


class HilFlightError(DemoError):
    pass


def mission_items() -> list[tuple[int, int, tuple[float, ...], tuple[float, float, float]]]:
    """(frame, command, (param1..param4), NED position [m]) of the HIL mission."""
    A = mavlink
    local = A.MAV_FRAME_LOCAL_NED
    w1, w2, w3 = (vec_ned_from_g(w) for w in HIL_WAYPOINTS_G[1:])
    return [
        (A.MAV_FRAME_MISSION, A.MAV_CMD_DO_CHANGE_SPEED, (1.0, HIL_SPEED_M_S, -1.0, 0.0), (0,) * 3),
        (local, A.MAV_CMD_NAV_TAKEOFF, (0.0, 0.0, 0.0, 0.0), w1),
        (local, A.MAV_CMD_NAV_WAYPOINT, (0.0, 0.0, 0.0, 0.0), w2),
        (local, A.MAV_CMD_NAV_WAYPOINT, (0.0, 0.0, 0.0, 0.0), w3),
    ]


class Gcs:
    """The ground-station side: a pymavlink link plus the few exchanges the run needs."""

    def __init__(self, url: str, procs: list[subprocess.Popen], logs: Path) -> None:
        self.link = open_link(url, 255, mavlink.MAV_COMP_ID_MISSIONPLANNER)
        self.procs = procs
        self.logs = logs
        self._next_hb = 0.0

    def close(self) -> None:
        self.link.close()

    def recv(self, types, timeout_s: float):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            for p in self.procs:
                if p.poll() is not None:
                    raise HilFlightError(
                        f"a process exited with code {p.returncode} (logs in {self.logs})"
                    )
            if time.monotonic() >= self._next_hb:  # a GCS heartbeat at 1 Hz
                self._next_hb = time.monotonic() + 1.0
                self.link.mav.heartbeat_send(
                    mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0
                )
            msg = self.link.recv_match(type=types, blocking=True, timeout=0.2)
            if msg is not None:
                return msg
        return None

    def command(self, command: int, *params: float) -> None:
        p = list(params) + [0.0] * (7 - len(params))
        for _attempt in range(3):
            self.link.mav.command_long_send(1, 1, command, 0, *p)
            end = time.monotonic() + 5.0
            while time.monotonic() < end:
                ack = self.recv("COMMAND_ACK", max(0.1, end - time.monotonic()))
                if ack is not None and ack.command == command:
                    if ack.result != mavlink.MAV_RESULT_ACCEPTED:
                        raise HilFlightError(f"command {command} refused: result {ack.result}")
                    return
        raise HilFlightError(f"no COMMAND_ACK for command {command}")

    def set_param(self, name: str, value: float) -> None:
        for _attempt in range(3):
            self.link.mav.param_set_send(1, 1, name.encode(), value, mavlink.MAV_PARAM_TYPE_REAL32)
            end = time.monotonic() + 3.0
            while time.monotonic() < end:
                msg = self.recv("PARAM_VALUE", max(0.1, end - time.monotonic()))
                if msg is not None and msg.param_id == name:
                    if not math.isclose(msg.param_value, value, rel_tol=1e-6):
                        raise HilFlightError(f"{name} = {value} refused ({msg.param_value})")
                    return
        raise HilFlightError(f"no PARAM_VALUE for {name}")

    def upload(self, items) -> None:
        """The mission upload micro-protocol: COUNT, REQUEST_INT n -> ITEM_INT n, ACK."""
        mav = self.link.mav
        mav.mission_count_send(1, 1, len(items), mavlink.MAV_MISSION_TYPE_MISSION)
        end = time.monotonic() + 15.0
        while time.monotonic() < end:
            msg = self.recv(["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], 2.0)
            if msg is None:
                mav.mission_count_send(1, 1, len(items), mavlink.MAV_MISSION_TYPE_MISSION)
                continue
            if msg.get_type() == "MISSION_ACK":
                if msg.type != mavlink.MAV_MISSION_ACCEPTED:
                    raise HilFlightError(f"mission refused: MISSION_ACK type {msg.type}")
                return
            frame, command, p, ned = items[msg.seq]
            local = frame == mavlink.MAV_FRAME_LOCAL_NED
            x, y = (round(ned[0] * 1e4), round(ned[1] * 1e4)) if local else (0, 0)
            mav.mission_item_int_send(
                1, 1, msg.seq, frame, command, 0, 1, *p, x, y, ned[2] if local else 0.0,
                mavlink.MAV_MISSION_TYPE_MISSION,
            )  # fmt: skip
        raise HilFlightError("mission upload did not finish within 15 s")


def start_mission(gcs: Gcs, intervals_us: dict[int, int] | None = None) -> None:
    """As a ground station: MPC_TKO_SPEED = 0.5 m/s, MPC_AUTO_MODE = 0 (constant-speed
    segments, the paper's command), upload mission_items(), set the
    stream intervals asked for ({message id: interval [us]}), AUTO.MISSION, arm (the
    mission starts at arming). HilFlightError if any step is refused."""
    if gcs.recv("HEARTBEAT", 30.0) is None:
        raise HilFlightError("no HEARTBEAT from the controller within 30 s")
    if gcs.recv("LOCAL_POSITION_NED", 30.0) is None:
        raise HilFlightError("no vehicle state (LOCAL_POSITION_NED) within 30 s")
    gcs.set_param("MPC_TKO_SPEED", HIL_SPEED_M_S)
    # INT32 0 is the float 0.0 in PX4's bytewise encoding (and in the C cast)
    gcs.set_param("MPC_AUTO_MODE", float(AutoMode.LINE))
    gcs.upload(mission_items())
    for msg_id, interval_us in (intervals_us or {}).items():
        gcs.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, msg_id, interval_us)
    gcs.command(
        mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4, 4
    )  # PX4 AUTO.MISSION
    gcs.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)


def _read_trace(path: Path) -> dict[str, np.ndarray]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    head, body = rows[0], np.array(rows[1:], dtype=float)
    return {name: body[:, i] for i, name in enumerate(head)}


def record_from_run(
    law: str,
    trace_csv: Path,
    targets: list[tuple[float, tuple[float, float, float]]],
    t_arm_s: float,
) -> HilRecord:
    """Build the HilRecord of one MAVLink run (module docstring: where each field comes from).

    targets: (vehicle time [s], rbar_G [m]) from POSITION_TARGET_LOCAL_NED; t_arm_s: the
    vehicle time of arming, which becomes t = 0.
    """
    airframe = load_airframe(resolve_params_path(AIRFRAME, "airframes"))
    tr = _read_trace(trace_csv)
    keep = tr["t_s"] >= t_arm_s
    t = tr["t_s"][keep] - t_arm_s
    r = np.column_stack([tr[f"r_G_{a}_m"][keep] for a in "xyz"])
    q = np.column_stack([tr[f"q_GB_{i}"][keep] for i in range(4)])
    euler = np.array([euler_zyx_from_quat(qi) for qi in q])
    u = np.column_stack([tr[f"u_{i + 1}"][keep] for i in range(airframe.nr)])
    wrench = (gamma_matrix(airframe) @ (airframe.actuator.kf * u).T).T  # (17)-(18)
    tt = np.array([tg for tg, _ in targets]) - t_arm_s
    rb = np.array([p for _, p in targets])
    rbar = np.column_stack([np.interp(t, tt, rb[:, j]) for j in range(3)])
    times = []
    for w in HIL_WAYPOINTS_G[1:]:
        at = np.nonzero(np.linalg.norm(rb - np.asarray(w), axis=1) < WAYPOINT_TOL_M)[0]
        times.append(float(tt[at[0]]) if len(at) else math.nan)
    return HilRecord(
        law=law,
        source="mavlink-lockstep",
        t_s=t,
        r_G=r,
        rbar_G=rbar,
        euler_rad=euler,
        Tbar_B=wrench[:, 1:4],
        Fbar_N=wrench[:, 0],
        waypoint_times_s=np.array(times),
    )


def _climb_start_s(targets: list[tuple[float, tuple[float, float, float]]]) -> float:
    """Vehicle time [s] at which the take-off segment started (t = 0 of the record): the
    command climbs from z = 0 at HIL_SPEED_M_S, so t0 = t - z / speed on the climb."""
    for t, r in targets:
        if 0.0 < r[2] < HIL_WAYPOINTS_G[1][2]:
            return t - r[2] / HIL_SPEED_M_S
    raise HilFlightError("the command never climbed: the take-off did not start")


def fly(law: str, out: Path, seed: int = 0, timeout_s: float = 600.0) -> tuple[HilRecord, dict]:
    """One law's two-process lockstep run; returns its record and run facts."""
    out.mkdir(parents=True, exist_ok=True)
    p_vehicle, p_gcs = free_udp_port(), free_udp_port()
    py = [sys.executable, "-m", "mavctl.cli"]
    trace = out / f"sim_{law}.csv"
    procs = [
        _spawn(
            py + ["sim", "--lockstep", "--airframe", AIRFRAME, "--seed", str(seed)]
            + ["--endpoint", f"udpin:127.0.0.1:{p_vehicle}", "--trace-csv", str(trace)],
            out / f"sim_{law}.log",
        ),
        _spawn(
            py + ["run", "--lockstep", "--airframe", AIRFRAME, "--gains", GAINS, "--law", law]
            + ["--vehicle", f"udpout:127.0.0.1:{p_vehicle}"]
            + ["--gcs", f"udpin:127.0.0.1:{p_gcs}", "--tlog", str(out / f"hil_{law}.tlog")]
            + ["--stats-json", str(out / f"controller_{law}.json")],
            out / f"controller_{law}.log",
        ),
    ]  # fmt: skip
    gcs = Gcs(f"udpout:127.0.0.1:{p_gcs}", procs, out)
    wall0 = time.monotonic()
    try:
        target_id = mavlink.MAVLINK_MSG_ID_POSITION_TARGET_LOCAL_NED
        start_mission(gcs, {target_id: TARGET_INTERVAL_US})
        duration = hil_trajectory().end_time_s
        targets: list[tuple[float, tuple[float, float, float]]] = []
        t_arm = None  # the first target's time: the stream starts at arming
        print(f"hil {law}: armed, flying the mission ({duration:.0f} s)", flush=True)
        while True:
            if time.monotonic() - wall0 > timeout_s:
                raise HilFlightError(f"{law}: not finished within {timeout_s:.0f} s wall time")
            msg = gcs.recv(["POSITION_TARGET_LOCAL_NED", "STATUSTEXT"], 10.0)
            if msg is None:
                raise HilFlightError(f"{law}: telemetry stopped")
            if msg.get_type() == "STATUSTEXT":
                print(f"hil {law}: vehicle says: {msg.text}", flush=True)
                continue
            t = msg.time_boot_ms * 1e-3
            t_arm = t if t_arm is None else t_arm
            targets.append((t, vec_g_from_ned((msg.x, msg.y, msg.z))))
            if t - t_arm >= duration:
                break
        wall = time.monotonic() - wall0
    finally:
        gcs.close()
        _stop(procs)
    rec = record_from_run(law, trace, targets, _climb_start_s(targets))
    return rec, {"wall_time_s": wall, "sim_time_s": duration, "realtime_factor": duration / wall}


def run(out: Path, laws: tuple[str, ...] = LAWS, seed: int = 0, timeout_s: float = 600.0) -> dict:
    """Fly each law, write the figures and hil.json; return the JSON document."""
    from mavctl.experiments.plots import plot_hil_figures

    records, doc = [], {}
    for law in laws:
        rec, facts = fly(law, out, seed, timeout_s)
        records.append(rec)
        doc[law] = {**hil_metrics(rec), "run": facts}
    if set(LAWS) <= set(laws):  # the paper's claims compare its two laws
        doc["claims"] = paper_claims({law: doc[law] for law in laws})
    doc["figures"] = [str(p) for p in plot_hil_figures(records, out)]
    doc["hold_s"] = HIL_HOLD_S
    (out / "hil.json").write_text(json.dumps(doc, indent=2))
    return doc


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mavctl hil", description=__doc__.split("\n\n")[0])
    every = tuple(law.value for law in Law)
    parser.add_argument("--law", default="both", choices=[*every, "both", "all"])
    parser.add_argument("--out", default="out/hil", help="output folder (default out/hil)")
    parser.add_argument("--seed", type=int, default=0, help="encoder-glitch seed (default 0)")
    parser.add_argument("--timeout", type=float, default=600.0, help="wall seconds per law")
    args = parser.parse_args(argv)
    laws = {"both": LAWS, "all": every}.get(args.law, (args.law,))
    try:
        doc = run(Path(args.out), laws, args.seed, args.timeout)
    except DemoError as exc:
        print(f"mavctl hil: error: {exc}", file=sys.stderr)
        return 1
    for law in laws:
        print(f"hil over MAVLink, {hil_summary_line(doc[law])}")
    print(f"mavctl hil: wrote {args.out}/hil.json and the figures")
    return 0
