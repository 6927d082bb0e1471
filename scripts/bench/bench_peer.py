"""Bench against the peer: ours and RotorPy (SE3Control, Environment) on the same circle.

RotorPy comes with ``pip install -e '.[bench]'``; without it the rows say "rotorpy not
installed". See scripts/bench/__main__.py for what each row measures.
"""

from __future__ import annotations

import math
import statistics
import sys
import time

import numpy as np
from bench_common import (
    REFERENCE_AIRFRAME,
    RTF_TARGET,
    Row,
    Sample,
    Settings,
    info_row,
    load_case,
    mark,
    status_mix,
    timed,
    timing_row,
    us_stats,
)
from bench_step import time_full_step

from mavctl.core.config import Airframe, Gains
from mavctl.core.controller import FlightController
from mavctl.core.state import Setpoint
from mavctl.experiments.scenarios import PAPER_RHO_F_N, PAPER_RHO_T_NM
from sim.plant.disturbances import UniformDisturbance
from sim.plant.multirotor import Multirotor

PEER_SPEEDUP_TARGET = 4.0  # issue target: ours >= 4x faster than RotorPy's SE3Control
# The peer comparison flies RotorPy's ThreeDCircularTraj: a horizontal circle about
# (0, 0, 1.5) m, radius 1 m, 0.2 Hz (1.26 m/s, 1.58 m/s^2), yaw 0, from rest at (1, 0, 1.5).
CIRCLE_CENTER_M = (0.0, 0.0, 1.5)
CIRCLE_RADIUS_M = 1.0
CIRCLE_FREQ_HZ = 0.2


class CircleSetpoints:
    """Our setpoints for RotorPy's ThreeDCircularTraj circle (CIRCLE_*): rbar_G [m],
    vbar_G [m/s], abar_G [m/s^2] at t [s], heading 0. G = North-West-Up, as RotorPy's
    world frame is z up (the circle is the same curve in both)."""

    end_time_s = math.inf

    def setpoint(self, t_s: float) -> Setpoint:
        w = 2.0 * math.pi * CIRCLE_FREQ_HZ
        r = CIRCLE_RADIUS_M
        c, s = math.cos(w * t_s), math.sin(w * t_s)
        cx, cy, cz = CIRCLE_CENTER_M
        return Setpoint(
            r_G=(cx + r * c, cy + r * s, cz),
            v_G=(-r * w * s, r * w * c, 0.0),
            a_G=(-r * w * w * c, -r * w * w * s, 0.0),
        )


def circle_flight(
    airframe: Airframe, gains: Gains, duration_s: float, record: bool, sim_dt_s: float = 0.001
) -> tuple[float, list[Sample]]:
    """Our closed loop on the circle: FlightController + sim.Multirotor (RK4, sim_dt_s [s]),
    from hover at rest at the circle's start, under the paper's disturbance bounds, with
    the loop of mavctl.experiments.scenarios.flight (the thrusts kept per step). Returns the
    wall time [s] (gc enabled, as deployed) and, if record, the samples at the attitude rate."""
    ctl = FlightController(airframe, gains)
    dt = ctl.attitude_period_s
    dist = UniformDisturbance(PAPER_RHO_F_N, PAPER_RHO_T_NM, np.random.default_rng(0), hold_s=dt)
    traj = CircleSetpoints()
    start = traj.setpoint(0.0).r_G
    vehicle = Multirotor(airframe, dt_s=sim_dt_s, r_G=start, at_hover=True, disturbance=dist)
    ctl.reset(f_prev=vehicle.hover_thrusts())
    act = airframe.actuator
    samples: list[Sample] = []
    thrusts = []
    t0 = time.perf_counter()
    for _ in range(int(round(duration_s / dt))):
        state = vehicle.state()
        sp = traj.setpoint(state.t_s)
        f_prev = ctl.allocator.f_prev
        out = ctl.step(state, sp)
        thrusts.append(out.f)
        if record:
            samples.append(
                Sample(
                    state,
                    sp,
                    f_prev,
                    out.attitude_command.Fbar,
                    out.attitude.Tbar_B,
                    out.allocation.status,
                )
            )
        vehicle.advance([act.command_for_thrust(f) for f in out.f], dt)
    return time.perf_counter() - t0, samples


def rotorpy_version() -> str | None:
    """RotorPy's version if SE3Control, Environment, Multirotor import, else None."""
    try:
        from importlib.metadata import version

        import rotorpy.controllers.quadrotor_control  # noqa: F401
        import rotorpy.environments  # noqa: F401
        import rotorpy.vehicles.multirotor  # noqa: F401
    except ImportError:
        return None
    try:
        return version("rotorpy")
    except Exception:  # noqa: BLE001 - a source checkout without metadata
        return "?"


def rotorpy_parts():
    """(quad_params, Multirotor, SE3Control, trajectory, initial state) of the peer runs:
    the Crazyflie parameters, the circle, at rest at its start with hover rotor speeds."""
    from rotorpy.controllers.quadrotor_control import SE3Control
    from rotorpy.trajectories.circular_traj import ThreeDCircularTraj
    from rotorpy.vehicles.crazyflie_params import quad_params
    from rotorpy.vehicles.multirotor import Multirotor as RpMultirotor

    traj = ThreeDCircularTraj(
        center=np.array(CIRCLE_CENTER_M),
        radius=np.array([CIRCLE_RADIUS_M, CIRCLE_RADIUS_M, 0.0]),
        freq=np.array([CIRCLE_FREQ_HZ, CIRCLE_FREQ_HZ, 0.0]),
    )
    w_hover = math.sqrt(
        quad_params["mass"] * 9.81 / (quad_params["num_rotors"] * quad_params["k_eta"])
    )
    initial = {
        "x": np.array(traj.update(0.0)["x"], dtype=float),
        "v": np.zeros(3),
        "q": np.array([0.0, 0.0, 0.0, 1.0]),
        "w": np.zeros(3),
        "wind": np.zeros(3),
        "rotor_speeds": np.full(quad_params["num_rotors"], w_hover),
    }
    return quad_params, RpMultirotor, SE3Control, traj, initial


ROTORPY_SETUP = (
    "Environment(Multirotor(crazyflie quad_params, cmd_motor_speeds, aero on, default "
    "scipy solve_ivp RK45 per step), SE3Control(quad_params), ThreeDCircularTraj, NoWind, "
    "its default Imu + MotionCapture (noise on, evaluated every step, not fed back: "
    "use_mocap False), NullEstimator, sim_rate 1000) .run(terminate=False, plot=False, "
    "animate_bool=False, verbose=False); nothing saved"
)


def rotorpy_environment(duration_s: float) -> tuple[float, dict]:
    """RotorPy's Environment flying the circle at sim_rate 1000 for duration_s [s].
    Returns its wall time [s] (gc enabled, as ours) and its result dict."""
    from rotorpy.environments import Environment
    from rotorpy.wind.default_winds import NoWind

    quad_params, RpMultirotor, SE3Control, traj, initial = rotorpy_parts()
    env = Environment(
        vehicle=RpMultirotor(quad_params, initial_state=initial),
        controller=SE3Control(quad_params),
        trajectory=traj,
        wind_profile=NoWind(),
        sim_rate=1000,
    )
    t0 = time.perf_counter()
    result = env.run(
        t_final=duration_s, terminate=False, plot=False, animate_bool=False, verbose=False
    )
    return time.perf_counter() - t0, result


def rotorpy_bare(duration_s: float) -> tuple[float, list[int], list[int]]:
    """RotorPy's vehicle and controller alone, 1 kHz: trajectory.update, SE3Control.update,
    Multirotor.step, no sensors, no recording. Returns the wall time [s] and per-call times
    [ns] of Multirotor.step and of SE3Control.update."""
    quad_params, RpMultirotor, SE3Control, traj, initial = rotorpy_parts()
    vehicle, controller = RpMultirotor(quad_params, initial_state=initial), SE3Control(quad_params)
    dt = 1e-3
    state = {k: np.array(v, dtype=float) for k, v in initial.items()}
    ns = time.perf_counter_ns
    step_ns, ctl_ns = [], []
    t0 = time.perf_counter()
    for k in range(int(round(duration_s / dt))):
        t = k * dt
        flat = traj.update(t)
        a = ns()
        cmd = controller.update(t, state, flat)
        b = ns()
        state = vehicle.step(state, cmd, dt)
        c = ns()
        ctl_ns.append(b - a)
        step_ns.append(c - b)
    return time.perf_counter() - t0, step_ns, ctl_ns


def time_se3(result: dict, passes: int) -> list[int]:
    """Per-call times [ns] of SE3Control.update(t, state, flat_output) on the states and
    flat outputs RotorPy's Environment recorded (every step of its circle flight)."""
    quad_params, _, SE3Control, _, _ = rotorpy_parts()
    controller = SE3Control(quad_params)
    st, fl, ts = result["state"], result["flat"], result["time"]
    inputs = [
        (
            float(ts[k]),
            {key: np.array(st[key][k]) for key in ("x", "v", "q", "w")},
            {key: np.array(fl[key][k]) for key in fl},
        )
        for k in range(len(ts))
    ]
    update = controller.update
    ns = time.perf_counter_ns

    def one_pass(keep: bool) -> list[int]:
        out = []
        for t, state, flat in inputs:
            t0 = ns()
            update(t, state, flat)
            t1 = ns()
            if keep:
                out.append(t1 - t0)
        return out

    one_pass(False)  # warm-up
    return timed(lambda: [t for _ in range(passes) for t in one_pass(True)])


def se3_agreement(result: dict) -> tuple[float, float, float, int]:
    """Our se3 law (mavctl.core.se3_control) against RotorPy's SE3Control on the states and
    flat outputs of RotorPy's circle flight: max |F_des| [N], |M| [N m] and |u1| [N]
    differences and the sample count. Ours gets RotorPy's gains, mass, inertia and g and
    RotorPy's R_des (Dbar = R_des^T): in the hierarchy R_des is CA1's, whose heading differs
    at second order in the tilt (README "Baseline laws")."""
    from scipy.spatial.transform import Rotation

    from mavctl.core.config import Se3Gains
    from mavctl.core.se3_control import collective_thrust, se3_force, se3_moment

    quad_params, _, SE3Control, _, _ = rotorpy_parts()
    ctl = SE3Control(quad_params)
    k = Se3Gains(tuple(ctl.kp_pos), tuple(ctl.kd_pos), (float(ctl.kp_att),) * 3,
                 (float(ctl.kd_att),) * 3)  # fmt: skip
    J = (float(ctl.inertia[0, 0]), float(ctl.inertia[1, 1]), float(ctl.inertia[2, 2]))
    st, fl = result["state"], result["flat"]
    dF = dM = du = 0.0
    n = len(result["time"])
    for i in range(n):
        state = {key: np.array(st[key][i]) for key in ("x", "v", "q", "w")}
        flat = {key: np.array(fl[key][i]) for key in fl}
        flat["yaw_dot"] = 0.0  # ours has Omega_des = 0
        out = ctl.update(0.0, state, flat)
        R = Rotation.from_quat(state["q"]).as_matrix()  # RotorPy's q is [i, j, k, w]
        Rd = Rotation.from_quat(out["cmd_q"]).as_matrix()
        D, Dbar = (tuple(map(tuple, R.T)), tuple(map(tuple, Rd.T)))
        pos = se3_force(k, ctl.mass, ctl.g, *(tuple(map(float, a)) for a in (
            state["x"], state["v"], flat["x"], flat["x_dot"], flat["x_ddot"])))  # fmt: skip
        att = se3_moment(k, J, D, Dbar, tuple(map(float, state["w"])))  # type: ignore[arg-type]
        dF = max(dF, float(np.abs(np.subtract(pos.Fbar_G, out["cmd_acc"] * ctl.mass)).max()))
        dM = max(dM, float(np.abs(np.subtract(att.Tbar_B, out["cmd_moment"])).max()))
        u1 = collective_thrust(pos.Fbar_G, D)  # type: ignore[arg-type]
        du = max(du, abs(u1 - max(float(out["cmd_thrust"]), 0.0)))
    return dF, dM, du, n


def peer_rows(settings: Settings) -> tuple[list[Row], str]:
    """Ours (quad_x, flight gains) and RotorPy side by side on the circle: the controller
    step and the closed loop. Returns the rows and a line describing RotorPy's setup."""
    name = REFERENCE_AIRFRAME
    airframe, gains, gains_name = load_case(name)
    dur = settings.peer_flight_s
    circle = (
        f"circle r {CIRCLE_RADIUS_M:g} m, {CIRCLE_FREQ_HZ:g} Hz at z {CIRCLE_CENTER_M[2]:g} m, "
        f"{dur:g} s at 1 kHz"
    )
    rows = [info_row("peer", f"ours ({name}, gains {gains_name}) vs RotorPy", circle)]
    _, samples = circle_flight(airframe, gains, dur, record=True)
    ours_ns, statuses = time_full_step(airframe, gains, samples, settings.passes)
    ours = timing_row("peer", "ours: full step on the circle [us]", ours_ns, status_mix(statuses))
    rows.append(ours)
    ours_med, ours_p99 = us_stats(ours_ns)
    walls = [circle_flight(airframe, gains, dur, record=False)[0] for _ in range(settings.rtf_runs)]
    ours_rtf = dur / statistics.median(walls)
    rows.append(
        Row(
            "peer",
            "ours: closed loop on the circle, RTF",
            median=f"{ours_rtf:.1f}x",
            n=str(len(walls)),
            target=f">= {RTF_TARGET:g}x",
            ratio=f"{ours_rtf / RTF_TARGET:.2f}x of target",
            mark=mark(ours_rtf >= RTF_TARGET, False),
            note="FlightController + sim.Multirotor RK4 1 ms, paper disturbances",
        )
    )
    version = rotorpy_version()
    if version is None:
        missing = "rotorpy not installed (pip install -e '.[bench]')"
        for metric in (
            "RotorPy: SE3Control.update [us]",
            "speed-up: SE3Control / ours full step",
            "RotorPy: Environment.run on the circle, RTF",
            "RotorPy: bare loop (no sensors), RTF",
            "closed loop: ours / RotorPy Environment",
        ):
            rows.append(info_row("peer", metric, missing))
        return rows, "RotorPy: not installed"
    print(f"  RotorPy {version} Environment, {dur:g} s ...", file=sys.stderr, flush=True)
    env_wall, result = rotorpy_environment(dur)
    se3_ns = time_se3(result, settings.passes)
    se3 = timing_row(
        "peer",
        "RotorPy: SE3Control.update [us]",
        se3_ns,
        "crazyflie quad_params; the states of its Environment circle flight",
    )
    rows.append(se3)
    dF, dM, du, n_cmp = se3_agreement(result)
    rows.append(
        info_row(
            "peer",
            "ours se3 law vs RotorPy SE3Control",
            f"max |dF_des| {dF:.1e} N, |dM| {dM:.1e} N m, |du1| {du:.1e} N over {n_cmp} "
            "states (RotorPy's gains and R_des)",
        )
    )
    se3_med, se3_p99 = us_stats(se3_ns)
    speedup = se3_med / ours_med
    rows.append(
        Row(
            "peer",
            "speed-up: SE3Control / ours full step",
            median=f"{speedup:.2f}x",
            p99=f"{se3_p99 / ours_p99:.2f}x",
            target=f">= {PEER_SPEEDUP_TARGET:g}x",
            ratio=f"{speedup / PEER_SPEEDUP_TARGET:.2f}x of target",
            mark=mark(speedup >= PEER_SPEEDUP_TARGET, True),
            note="median ratio (p99 ratio in the p99 column); > 1: ours faster",
        )
    )
    n_env = len(result["time"]) - 1
    env_rtf = n_env * 1e-3 / env_wall
    exit_status = getattr(result.get("exit"), "name", str(result.get("exit")))
    final_err = float(np.linalg.norm(result["state"]["x"][-1] - result["flat"]["x"][-1]))
    rows.append(
        Row(
            "peer",
            "RotorPy: Environment.run on the circle, RTF",
            median=f"{env_rtf:.2f}x",
            n="1",
            note=f"{n_env} steps in {env_wall:.1f} s wall, exit {exit_status}, final "
            f"position error {final_err:.3f} m; setup below",
        )
    )
    bare_wall, step_ns, ctl_ns = rotorpy_bare(settings.peer_bare_s)
    bare_rtf = settings.peer_bare_s / bare_wall
    step_med, step_p99 = us_stats(step_ns)
    rows.append(
        Row(
            "peer",
            "RotorPy: bare loop (no sensors), RTF",
            median=f"{bare_rtf:.2f}x",
            n="1",
            note=f"{settings.peer_bare_s:g} s; Multirotor.step (solve_ivp RK45) median "
            f"{step_med:.0f} us p99 {step_p99:.0f} us, SE3Control.update median "
            f"{us_stats(ctl_ns)[0]:.0f} us",
        )
    )
    rows.append(
        Row(
            "peer",
            "closed loop: ours / RotorPy Environment",
            median=f"{ours_rtf / env_rtf:.1f}x",
            note=f"ours {ours_rtf:.1f}x vs RotorPy {env_rtf:.2f}x real time "
            f"(vs its bare loop: {ours_rtf / bare_rtf:.1f}x)",
        )
    )
    return rows, f"RotorPy {version}: {ROTORPY_SETUP}"
