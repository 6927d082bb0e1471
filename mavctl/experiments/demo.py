"""`mavctl demo`: the whole product on loopback, as a user would run it.

Starts `mavctl sim --lockstep` and `mavctl run --lockstep` as separate processes on free
loopback ports (`--real-time`: without --lockstep; `--autopilot px4` / `ardupilot`: the simulated
vehicle is a PX4 / ArduCopter personality and mavctl flies it with
`--vehicle-interface attitude`) and
acts as the ground station: waits for the vehicle, sends a take-off
target and arms, flies a square of waypoints by streaming position + velocity +
acceleration targets (SET_POSITION_TARGET_LOCAL_NED), descends, disarms once on the ground,
then stops both processes and writes to the output folder:
    demo.tlog        the GCS link, both directions (mavlogdump.py reads it)
    demo.png         position vs command, attitude and tilt, rotor commands (from the tlog)
    controller.json  the controller's loop statistics
    summary.json     waypoint errors and timings, corner overshoot, peak tilt
The targets are straight segments from rest to rest on jerk-limited profiles
(mavctl.autopilot.jerk_limited, the navigator's segments, with the service's MPC_ACC_HOR,
MPC_ACC_UP_MAX, MPC_ACC_DOWN_MAX and MPC_JERK_AUTO defaults), 2 s of hold at each waypoint.
Corner overshoot of waypoint i [m]: the largest distance of the vehicle beyond w_i along the
incoming leg's direction u_i, max((r - w_i) . u_i, 0), from the start of that leg to the
start of the next. Tilt [deg]: the angle of the body z axis from the vertical,
acos(cos(roll) cos(pitch)), from ATTITUDE; its peak over the flight.
Exit 0 on success. On any failure (a process dies, no vehicle, arming refused, a waypoint
not reached in time) it prints what failed, stops every process it started and exits 1.
"""

from __future__ import annotations

import argparse
import json
import math
import socket
import subprocess
import sys
import time
from collections.abc import Callable
from pathlib import Path

from mavctl.autopilot.jerk_limited import JerkLimits, PathProfile
from mavctl.core.state import Setpoint, Vec3
from mavctl.link.dialect import mavlink, open_link
from mavctl.link.frames import vec_g_from_ned, vec_ned_from_g
from mavctl.model.settings import ServiceSettings

# position + velocity + acceleration + yaw (ignore the yaw rate): bit 11
_MASK_POS_VEL_ACC_YAW = 0b100000000000
_ACCEPT_M = 0.3  # waypoint acceptance radius [m]
# The demo's segment limits: the service defaults (PX4's MPC_ACC_HOR 3, MPC_ACC_UP_MAX 4,
# MPC_ACC_DOWN_MAX 3 m/s^2) but MPC_JERK_AUTO 2 m/s^3, not PX4's 4: at 1 m/s the reference
# then peaks at sqrt(v j) = 1.41 m/s^2 (8.1 deg of tilt) instead of 2 m/s^2 (11.5 deg), and
# the controller's tracking adds about 3 deg at the corners (PX4's 4 m/s^3 flies the square
# with 14.7 deg peaks, above the demo's 12 deg target)
DEMO_SETTINGS = ServiceSettings(jerk_auto_m_s3=2.0)
_AUTOPILOT_DISARM_S = 10.0  # after landing, the autopilot disarms within this wall time [s]


# --autopilot of the simulated vehicle -> the --vehicle-interface mavctl flies it with
AUTOPILOT_INTERFACE = {"none": "rotors", "px4": "attitude", "ardupilot": "attitude"}
# --autopilot -> the start of the autopilot's own disarm STATUSTEXT, as mavctl forwards it
# (PX4: "Disarmed by external command"; ArduCopter SITL: "Disarming motors")
AUTOPILOT_DISARM_TEXT = {"px4": "vehicle: Disarmed", "ardupilot": "vehicle: Disarming motors"}


class DemoError(RuntimeError):
    pass


def free_udp_port() -> int:
    """A UDP port on 127.0.0.1 free right now."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class SmoothPath:
    """A position command of jerk-limited straight segments (rest to rest) and holds."""

    def __init__(self, start: Vec3, settings: ServiceSettings | None = None) -> None:
        s = settings or ServiceSettings()
        self._acc = (s.acc_hor_m_s2, s.acc_up_m_s2, s.acc_down_m_s2, s.jerk_auto_m_s3)
        self.legs: list[PathProfile] = []
        self._end: Vec3 = tuple(map(float, start))  # type: ignore[assignment]
        self._t = 0.0

    @property
    def end_time_s(self) -> float:
        return self._t

    def hold(self, duration_s: float) -> SmoothPath:
        """Stay at the current end point for duration_s [s]."""
        self._t += duration_s
        return self

    def line_to(self, point: Vec3, speed_m_s: float) -> SmoothPath:
        """A straight segment to point, at most speed_m_s [m/s], from rest to rest."""
        end: Vec3 = tuple(map(float, point))  # type: ignore[assignment]
        leg = PathProfile(self._t, self._end, end, JerkLimits(speed_m_s, *self._acc))
        self.legs.append(leg)
        self._t += leg.duration_s
        self._end = end
        return self

    def setpoint(self, t_s: float) -> Setpoint:
        """rbar_G, vbar_G, abar_G at t_s (before the first leg its start, after a leg its end)."""
        leg = None
        for candidate in self.legs:
            if candidate.t0_s > t_s:
                break
            leg = candidate
        if leg is None:
            return Setpoint(r_G=self.legs[0].start if self.legs else self._end)
        r, v, a = leg.sample(t_s)
        return Setpoint(r_G=r, v_G=v, a_G=a)


def corner_overshoots(
    samples: list[tuple[float, Vec3]], path: SmoothPath, legs: range
) -> list[float]:
    """Overshoot [m] (module doc) at the end of each of path.legs[i], i in legs, from the
    leg's start to the next leg's start (the last leg: to the end of the samples)."""
    out = []
    starts = [leg.t0_s for leg in path.legs] + [math.inf]
    for i in legs:
        leg = path.legs[i]
        d = math.dist(leg.start, leg.end)
        u = [(e - s) / d for s, e in zip(leg.start, leg.end, strict=True)]
        beyond = [
            sum((x - c) * ui for x, c, ui in zip(r, leg.end, u, strict=True))
            for t, r in samples
            if starts[i] <= t < starts[i + 1]
        ]
        out.append(max([0.0, *beyond]))
    return out


def square_mission(side_m: float, alt_m: float, speed_m_s: float) -> tuple[SmoothPath, list]:
    """Take-off, a square (north, then east), back to the start and down.

    Waypoints in G [m]: North-West-Up (mavctl.link.frames), so east is -y_G.
    """
    wps = [
        (0.0, 0.0, alt_m),
        (side_m, 0.0, alt_m),
        (side_m, -side_m, alt_m),
        (0.0, -side_m, alt_m),
        (0.0, 0.0, alt_m),
    ]
    traj = SmoothPath((0.0, 0.0, 0.0), DEMO_SETTINGS).line_to(wps[0], 0.5).hold(2.0)
    for wp in wps[1:]:
        traj.line_to(wp, speed_m_s).hold(2.0)
    traj.line_to((0.0, 0.0, 0.0), 0.4).hold(2.0)
    return traj, wps


def _spawn(cmd: list[str], log_path: Path) -> subprocess.Popen:
    fh = open(log_path, "w")  # noqa: SIM115 - closed with the process
    return subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT)


def _stop(procs: list[subprocess.Popen]) -> None:
    for p in procs:
        if p.poll() is None:
            p.terminate()
    for p in procs:
        try:
            p.wait(timeout=5)
        except subprocess.TimeoutExpired:
            p.kill()
            p.wait(timeout=5)


class Demo:
    def __init__(
        self,
        out: Path,
        airframe: str,
        seed: int,
        side_m: float,
        alt_m: float,
        speed_m_s: float,
        timeout_s: float,
        autopilot: str = "none",
        lockstep: bool = True,
        via: Callable[[int], int] | None = None,
        sim_args: tuple[str, ...] = (),
        run_args: tuple[str, ...] = (),
    ) -> None:
        """via: given the simulator's UDP port, the port the controller sends to instead
        (a relay in between, for tests); None: straight to the simulator. sim_args,
        run_args: more options of `mavctl sim` and `mavctl run` (a campaign's --law,
        --gains, --rho-F, --rho-T)."""
        self.sim_args = sim_args
        self.run_args = run_args
        self.out = out
        self.via = via
        self.autopilot = autopilot
        self.lockstep = lockstep
        self.airframe = airframe
        self.seed = seed
        self.traj, self.wps = square_mission(side_m, alt_m, speed_m_s)
        self.timeout_s = timeout_s
        self.procs: list[subprocess.Popen] = []
        self.samples: list[tuple[float, tuple, tuple]] = []  # t, r_G, rbar_G
        self.tilt_deg: list[float] = []  # from ATTITUDE
        self._next_hb = 0.0

    def run(self) -> dict:
        self.out.mkdir(parents=True, exist_ok=True)
        p_vehicle, p_gcs = free_udp_port(), free_udp_port()
        py = [sys.executable, "-m", "mavctl.cli"]
        self.procs.append(
            _spawn(
                py
                + [
                    "sim",
                    *(["--lockstep"] if self.lockstep else []),
                    "--autopilot",
                    self.autopilot,
                    "--endpoint",
                    f"udpin:127.0.0.1:{p_vehicle}",
                    "--airframe",
                    self.airframe,
                    "--seed",
                    str(self.seed),
                    *self.sim_args,
                ],
                self.out / "sim.log",
            )
        )
        self.procs.append(
            _spawn(
                py
                + [
                    "run",
                    *(["--lockstep"] if self.lockstep else []),
                    "--vehicle-interface",
                    AUTOPILOT_INTERFACE[self.autopilot],
                    "--vehicle",
                    f"udpout:127.0.0.1:{self.via(p_vehicle) if self.via else p_vehicle}",
                    "--gcs",
                    f"udpin:127.0.0.1:{p_gcs}",
                    "--airframe",
                    self.airframe,
                    "--tlog",
                    str(self.out / "demo.tlog"),
                    "--stats-json",
                    str(self.out / "controller.json"),
                    *self.run_args,
                ],
                self.out / "controller.log",
            )
        )
        gcs = open_link(f"udpout:127.0.0.1:{p_gcs}", 255, mavlink.MAV_COMP_ID_MISSIONPLANNER)
        try:
            return self._fly(gcs)
        finally:
            gcs.close()
            _stop(self.procs)

    def _check_alive(self) -> None:
        for p, name in zip(self.procs, ("simulator", "controller"), strict=True):
            if p.poll() is not None:
                raise DemoError(
                    f"the {name} process exited with code {p.returncode} "
                    f"(see {self.out}/{'sim' if name == 'simulator' else name}.log)"
                )

    def _recv(self, gcs, types, timeout_s):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self._check_alive()
            if time.monotonic() >= self._next_hb:  # a GCS heartbeat at 1 Hz
                self._next_hb = time.monotonic() + 1.0
                gcs.mav.heartbeat_send(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            msg = gcs.recv_match(type=types, blocking=True, timeout=0.2)
            if msg is not None:
                return msg
        return None

    def _wait_text(self, gcs, start: str, timeout_s: float) -> str | None:
        """The first STATUSTEXT beginning with `start` within timeout_s [s of wall time]."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            msg = self._recv(gcs, "STATUSTEXT", max(0.1, end - time.monotonic()))
            if msg is not None and msg.text.startswith(start):
                return msg.text
        return None

    def _command(self, gcs, command: int, *params: float):
        """COMMAND_LONG and its COMMAND_ACK (None if none came within 10 s)."""
        p = list(params) + [0.0] * (7 - len(params))
        gcs.mav.command_long_send(1, 1, command, 0, *p)
        end = time.monotonic() + 10.0
        while time.monotonic() < end:
            ack = self._recv(gcs, "COMMAND_ACK", max(0.1, end - time.monotonic()))
            if ack is not None and ack.command == command:
                return ack
        return None

    def _send_target(self, gcs, t_s: float) -> tuple:
        sp = self.traj.setpoint(t_s)
        r, v, a = vec_ned_from_g(sp.r_G), vec_ned_from_g(sp.v_G), vec_ned_from_g(sp.a_G)
        gcs.mav.set_position_target_local_ned_send(
            int(t_s * 1000),
            1,
            1,
            mavlink.MAV_FRAME_LOCAL_NED,
            _MASK_POS_VEL_ACC_YAW,
            r[0],
            r[1],
            r[2],
            v[0],
            v[1],
            v[2],
            a[0],
            a[1],
            a[2],
            0.0,
            0,
        )
        return sp.r_G

    def _fly(self, gcs) -> dict:
        print("demo: waiting for the vehicle ...", flush=True)
        if self._recv(gcs, "HEARTBEAT", 20.0) is None:
            raise DemoError("no HEARTBEAT from the controller within 20 s")
        if self._recv(gcs, "LOCAL_POSITION_NED", 20.0) is None:
            raise DemoError("no vehicle state (LOCAL_POSITION_NED) within 20 s")
        # as PX4 offboard clients do: a setpoint first, then OFFBOARD mode, then arm
        self._send_target(gcs, 0.0)
        ack = self._command(
            gcs, mavlink.MAV_CMD_DO_SET_MODE, mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6
        )  # PX4 OFFBOARD
        if ack is None or ack.result != mavlink.MAV_RESULT_ACCEPTED:
            raise DemoError(f"OFFBOARD mode refused: {ack}")
        self._send_target(gcs, 0.0)
        ack = self._command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        if ack is None or ack.result != mavlink.MAV_RESULT_ACCEPTED:
            raise DemoError(f"arming refused: {ack}")
        print("demo: armed, taking off", flush=True)
        wall0 = time.monotonic()
        t_arm = None
        reached: dict[int, float] = {}
        closest = [math.inf] * len(self.wps)
        next_print = 0.0
        while True:
            if time.monotonic() - wall0 > self.timeout_s:
                raise DemoError(
                    f"mission not finished within {self.timeout_s:.0f} s wall time "
                    f"(waypoints reached: {sorted(reached)})"
                )
            msg = self._recv(gcs, ["LOCAL_POSITION_NED", "STATUSTEXT", "ATTITUDE"], 5.0)
            if msg is None:
                raise DemoError("telemetry stopped")
            if msg.get_type() == "STATUSTEXT":
                print(f"demo: vehicle says: {msg.text}", flush=True)
                continue
            if msg.get_type() == "ATTITUDE":
                if t_arm is not None:
                    self.tilt_deg.append(_tilt_deg(msg.roll, msg.pitch))
                continue
            t = msg.time_boot_ms * 1e-3
            t_arm = t if t_arm is None else t_arm
            tm = t - t_arm
            r = vec_g_from_ned((msg.x, msg.y, msg.z))
            rbar = self._send_target(gcs, tm)
            self.samples.append((tm, r, rbar))
            for i, wp in enumerate(self.wps):
                d = math.dist(r, wp)
                closest[i] = min(closest[i], d)
                if i not in reached and d < _ACCEPT_M and (i == 0 or i - 1 in reached):
                    reached[i] = tm
                    print(
                        f"demo: t = {tm:5.1f} s  waypoint {i} (north {wp[0]:.0f}, east "
                        f"{0.0 - wp[1]:.0f}, up {wp[2]:.0f} m) reached (error {d:.2f} m)",
                        flush=True,
                    )
            if tm >= next_print:
                next_print = tm + 2.0
                print(
                    f"demo: t = {tm:5.1f} s  north {r[0]:6.2f} m, east {0.0 - r[1]:6.2f} m, "
                    f"up {r[2]:5.2f} m",
                    flush=True,
                )
            if tm > self.traj.end_time_s and r[2] < 0.05:
                break
        if len(reached) != len(self.wps):
            missed = sorted(set(range(len(self.wps))) - set(reached))
            raise DemoError(f"waypoints not reached: {missed}")
        ack = self._command(gcs, mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 0)
        if ack is None or ack.result != mavlink.MAV_RESULT_ACCEPTED:
            raise DemoError(f"disarm refused after landing: {ack}")
        if self.autopilot != "none":  # the autopilot itself disarmed (mavctl asked it to)
            said = self._wait_text(gcs, AUTOPILOT_DISARM_TEXT[self.autopilot], _AUTOPILOT_DISARM_S)
            if said is None:
                raise DemoError(f"the autopilot did not disarm within {_AUTOPILOT_DISARM_S} s")
            print(f"demo: {said}", flush=True)
        print(
            f"demo: landed and disarmed after {tm:.1f} s of flight "
            f"({time.monotonic() - wall0:.1f} s wall time)",
            flush=True,
        )
        # the square's legs: after the take-off, before the descent
        square = range(1, len(self.traj.legs) - 1)
        overshoot = corner_overshoots([(t, r) for t, r, _ in self.samples], self.traj, square)
        peak_tilt = max(self.tilt_deg, default=math.nan)
        print(
            f"demo: corner overshoot {', '.join(f'{x:.3f}' for x in overshoot)} m "
            f"(max {max(overshoot):.3f} m), peak tilt {peak_tilt:.1f} deg",
            flush=True,
        )
        return {
            "flight_time_s": tm,
            "wall_time_s": time.monotonic() - wall0,
            "waypoints": [list(w) for w in self.wps],
            "reached_at_s": [reached[i] for i in range(len(self.wps))],
            "closest_approach_m": closest,
            "max_tracking_error_m": max(math.dist(r, rb) for _, r, rb in self.samples),
            "corner_overshoot_m": overshoot,
            "max_corner_overshoot_m": max(overshoot),
            "peak_tilt_deg": peak_tilt,
        }


def _tilt_deg(roll: float, pitch: float) -> float:
    """Angle of the body z axis from the vertical [deg] (any Euler order with yaw first)."""
    return math.degrees(math.acos(max(-1.0, min(1.0, math.cos(roll) * math.cos(pitch)))))


def plot_tlog(tlog: Path, png: Path, summary: dict | None = None) -> None:
    """Position vs command, attitude and tilt, rotor commands, read back from the tlog;
    the summary's corner overshoot and peak tilt in the title (when given)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from pymavlink import mavutil

    log = mavutil.mavlink_connection(str(tlog), dialect="common")
    pos, att, act, cmd = [], [], [], []
    while True:
        m = log.recv_match(
            type=[
                "LOCAL_POSITION_NED",
                "ATTITUDE",
                "ACTUATOR_OUTPUT_STATUS",
                "SET_POSITION_TARGET_LOCAL_NED",
            ]
        )
        if m is None:
            break
        kind = m.get_type()
        if kind == "LOCAL_POSITION_NED":
            pos.append((m.time_boot_ms * 1e-3, m.x, m.y, -m.z))
        elif kind == "ATTITUDE":
            att.append(
                (
                    m.time_boot_ms * 1e-3,
                    math.degrees(m.roll),
                    math.degrees(m.pitch),
                    math.degrees(m.yaw),
                )
            )
        elif kind == "ACTUATOR_OUTPUT_STATUS":
            act.append((m.time_usec * 1e-6, *m.actuator[: bin(m.active).count("1")]))
        else:
            cmd.append((pos[-1][0] if pos else 0.0, m.x, m.y, -m.z))
    fig, axes = plt.subplots(3, 1, figsize=(10, 10), sharex=True)
    for i, name in enumerate(("north [m]", "east [m]", "altitude [m]")):
        axes[0].plot([p[0] for p in pos], [p[1 + i] for p in pos], label=name)
        axes[0].plot([c[0] for c in cmd], [c[1 + i] for c in cmd], "k--", lw=0.8)
    axes[0].set_ylabel("position (solid), command (dashed)")
    axes[0].legend()
    for i, name in enumerate(("roll", "pitch", "yaw")):
        axes[1].plot([a[0] for a in att], [a[1 + i] for a in att], label=name)
    tilt = [_tilt_deg(math.radians(a[1]), math.radians(a[2])) for a in att]
    axes[1].plot([a[0] for a in att], tilt, "k", lw=0.8, label="tilt")
    axes[1].set_ylabel("attitude [deg]")
    axes[1].legend()
    if act:
        for i in range(len(act[0]) - 1):
            axes[2].plot([a[0] for a in act], [a[1 + i] for a in act], label=f"rotor {i + 1}")
    axes[2].set_ylabel("rotor command [0-1]")
    axes[2].set_xlabel("vehicle time [s]")
    axes[2].legend()
    for ax in axes:
        ax.grid(True, alpha=0.3)
    title = "mavctl demo: square mission over MAVLink (sim + controller, lockstep)"
    if summary is not None:
        title += (
            f"\ncorner overshoot max {summary['max_corner_overshoot_m']:.3f} m, "
            f"peak tilt {summary['peak_tilt_deg']:.1f} deg"
        )
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(png, dpi=100)
    plt.close(fig)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="mavctl demo", description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="out/demo", help="output folder (default out/demo)")
    parser.add_argument("--airframe", default="quad_x")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--side", type=float, default=4.0, help="square side [m] (default 4)")
    parser.add_argument("--alt", type=float, default=2.0, help="altitude [m] (default 2)")
    parser.add_argument("--speed", type=float, default=1.0, help="speed [m/s] (default 1)")
    parser.add_argument(
        "--timeout",
        type=float,
        default=180.0,
        help="give up after this wall time [s] (default 180)",
    )
    parser.add_argument(
        "--autopilot",
        default="none",
        choices=sorted(AUTOPILOT_INTERFACE),
        help="the simulated vehicle's autopilot: none (mavctl sends rotor commands), px4 or "
        "ardupilot (a PX4 / ArduCopter personality flown with --vehicle-interface attitude) "
        "(default none)",
    )
    parser.add_argument(
        "--real-time", action="store_true", help="both processes in real time (default lockstep)"
    )
    args = parser.parse_args(argv)
    out = Path(args.out)
    demo = Demo(
        out,
        args.airframe,
        args.seed,
        args.side,
        args.alt,
        args.speed,
        args.timeout,
        autopilot=args.autopilot,
        lockstep=not args.real_time,
    )
    try:
        summary = demo.run()
    except DemoError as exc:
        print(f"mavctl demo: FAILED: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("mavctl demo: interrupted", file=sys.stderr)
        return 1
    (out / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    plot_tlog(out / "demo.tlog", out / "demo.png", summary)
    print(
        f"demo: wrote {out}/demo.tlog, {out}/demo.png, {out}/controller.json, {out}/summary.json",
        flush=True,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
