"""Benchmark of the controller's hot path and of the closed loop (informational, not a test).

Usage::

    PYTHONPATH=. python scripts/bench.py                      # everything, ~5 min
    PYTHONPATH=. python scripts/bench.py --quick              # short version, ~1 min
    PYTHONPATH=. python scripts/bench.py --airframe quad_x    # one airframe (repeatable)

Prints the machine, then one table with, for each airframe in params/airframes and the
flight gains (params/gains/flight.toml):

* full step: position_law + allocate_attitude + attitude_law + allocator.allocate (with
  the attitude_matrix of the state quaternion that FlightController.step also computes),
  all four on every call. This is the worst case: the deployed controller runs the position
  part only every attitude_rate / position_rate calls. Median and p99 [us] over the
  (state, setpoint) pairs recorded in a closed-loop flight (FlightController + the 6-DOF
  sim.Multirotor: hover at 1.5 m, then a (1, 1, 0) m position step, under the paper's
  disturbance bounds). Before each call CA2's previous thrusts f^- are set to the ones
  the recorded flight had at that step, so the rate bound (65) sees the same context.
* the same four blocks timed one by one (median, for where the time goes);
* FlightController.step as deployed (position loop at its own rate), replaying the
  recorded inputs in order on a fresh controller (the replay reproduces the flight exactly);
* CA2 alone, allocator.allocate on the recorded demands, and the PIQP path alone: demands
  whose minimum-norm solution violates the box (64)-(65) while the QP stays feasible
  (status OPTIMAL_QP), both those recorded in the flight and synthetic ones (random f^-
  in [f_min, f_max], including near f_max, and a demand Gamma f_t with f_t inside the box).
  nr > 4 only: for nr = 4 Gamma is invertible, so there is no QP (a bound-violating
  demand is infeasible and goes to the prioritised fallback);
* closed-loop real-time factor: mavctl.experiments.scenarios.flight for 10 s (take-off, hover and
the
  position step at t = 8 s) with sim_dt_s = 1 ms, and 0.5 ms for comparison;
  RTF = simulated seconds / wall seconds, median of the runs. gc stays enabled here
  (as deployed); it is disabled while the per-call timings are taken.

* the peer (rows "peer"): ours against RotorPy (pip install -e '.[bench]'; without it those
  rows say "rotorpy not installed") on the same circle, RotorPy's ThreeDCircularTraj
  (radius 1 m, 0.2 Hz, z 1.5 m, from rest at its start), at 1 kHz:
  - ours: the full step (as above, quad_x, flight gains) on the samples of our closed loop
    flying the circle, and that closed loop's real-time factor (FlightController +
    sim.Multirotor, RK4 1 ms, paper disturbances, from hover at the circle's start);
  - RotorPy's SE3Control.update(t, state, flat_output) (Lee et al., no QP) on every state
    and flat output its Environment recorded flying the circle, and the speed-up
    SE3Control / ours (median; p99 too);
  - RotorPy's Environment.run (setup printed under the table: Crazyflie parameters,
    Multirotor with its default solve_ivp RK45 step and aerodynamics, NoWind, its default
    IMU and motion-capture models evaluated every step but not fed back, NullEstimator,
    sim_rate 1000, no plot, animation or saving), its real-time factor and ours / RotorPy;
    and RotorPy's bare loop (trajectory, SE3Control, Multirotor.step, no sensors);
* the two processes over UDP (rows "sitl", scripts/bench_service.py): lockstep SITL
  flying the paper's HIL mission (quad_x at 1 kHz, quanser_hover at 500 Hz) and the
  real-time 1 kHz hover (rate, jitter, overruns, compute, RSS). --no-peer and --no-service
  skip those parts.

Targets (issue 6): full step median <= 40 us and p99 <= 100 us for the Table I quad
(quad_x, quad_plus); hexa_x, octo_x, x8 "within 1.5x of that", shown both ways: against
1.5x the quad's budget (<= 60 / 150 us, their full-step row) and against 1.5x quad_x's
measured median and p99 (their "vs quad_x" row);
closed loop (sim_dt 1 ms) >= 10x real time; ours >= 4x faster than SE3Control; lockstep
SITL at 1 kHz >= 4x real time; real time: rate within 0.5 %, jitter p99 <= 200 us, overruns
< 0.1 %, controller RSS <= 100 MB. They are marked PASS/MISS where they apply; the same
figures elsewhere (other airframes, the 0.5 ms run, the rig) are shown in parentheses, for
reference. Informational only: the exit status is 0. The full run takes about 5 min
(--quick about 1 min); other load on the machine slows every figure (load average printed).

quanser_hover runs with the HIL gains (params/gains/hil.toml, attitude loop at 500 Hz,
the rate of that experiment): the flight gains are tuned for the Table I vehicle, not the rig.
"""

from __future__ import annotations

import argparse
import gc
import math
import os
import platform
import statistics
import sys
import time
from collections import Counter
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from mavctl.core.allocator1 import allocate_attitude
from mavctl.core.allocator2 import AllocationStatus, ThrustAllocator
from mavctl.core.attitude_controller import attitude_law
from mavctl.core.config import Airframe, Gains
from mavctl.core.controller import FlightController
from mavctl.core.position_controller import position_law
from mavctl.core.so3 import attitude_matrix
from mavctl.core.state import Setpoint, VehicleState
from mavctl.core.trajectory import Trajectory
from mavctl.experiments.scenarios import PAPER_RHO_F_N, PAPER_RHO_T_NM, flight
from mavctl.model.loader import available_params, load_airframe, load_gains, resolve_params_path
from sim.plant.disturbances import UniformDisturbance
from sim.plant.multirotor import Multirotor

FULL_STEP_BUDGET_US = 40.0  # issue target for the quad: full step median
FULL_STEP_P99_US = 100.0  # issue target for the quad: full step p99
VS_QUAD_MAX = 1.5  # issue target: hexa, octo, X8 full step within 1.5x of the quad's
VS_QUAD_AIRFRAMES = ("hexa_x", "octo_x", "x8")  # the airframes that target applies to
REFERENCE_AIRFRAME = "quad_x"  # "the quad" of those ratios
PEER_SPEEDUP_TARGET = 4.0  # issue target: ours >= 4x faster than RotorPy's SE3Control
# The peer comparison flies RotorPy's ThreeDCircularTraj: a horizontal circle about
# (0, 0, 1.5) m, radius 1 m, 0.2 Hz (1.26 m/s, 1.58 m/s^2), yaw 0, from rest at (1, 0, 1.5).
CIRCLE_CENTER_M = (0.0, 0.0, 1.5)
CIRCLE_RADIUS_M = 1.0
CIRCLE_FREQ_HZ = 0.2
RTF_TARGET = 10.0  # issue target for the quad: closed loop at 1 kHz, sim_dt 1 ms
TARGET_AIRFRAMES = ("quad_x", "quad_plus")  # the Table I quad (X and + layouts)
DEFAULT_GAINS = "flight"
# quanser_hover: the rig of the paper's HIL experiment, flown with that experiment's gains.
GAINS_FOR = {"quanser_hover": "hil"}
HOVER_Z_M = 1.5
STEP_M = (1.0, 1.0, 0.0)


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


# --------------------------------------------------------------------------- helpers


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


# --------------------------------------------------------------------------- recording


def record_flight(airframe: Airframe, gains: Gains, settings: Settings, seed: int = 0):
    """Fly FlightController on sim.Multirotor from hover through a position step.

    Returns the samples (controller inputs with CA2's context) at the attitude rate.
    """
    ctl = FlightController(airframe, gains)
    dt = ctl.attitude_period_s
    dist = UniformDisturbance(PAPER_RHO_F_N, PAPER_RHO_T_NM, np.random.default_rng(seed), hold_s=dt)
    start = (0.0, 0.0, HOVER_Z_M)
    target = tuple(s + d for s, d in zip(start, STEP_M, strict=True))
    traj = (
        Trajectory(start)
        .hold(settings.step_at_s)
        .step_to(target, settings.record_s - settings.step_at_s)
    )
    vehicle = Multirotor(airframe, dt_s=dt / 2, r_G=start, at_hover=True, disturbance=dist)
    ctl.reset(f_prev=vehicle.hover_thrusts())
    act = airframe.actuator
    samples = []
    for _ in range(int(round(settings.record_s / dt))):
        state = vehicle.state()
        sp = traj.setpoint(state.t_s)
        f_prev = ctl.allocator.f_prev
        out = ctl.step(state, sp)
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
    return samples


# --------------------------------------------------------------------------- timings


def time_full_step(airframe: Airframe, gains: Gains, samples: Sequence[Sample], passes: int):
    """Per-call times [ns] of the four blocks together, all four on every call."""
    allocator = ThrustAllocator(airframe, 1.0 / gains.attitude_rate_hz)
    pg, ag = gains.position, gains.attitude
    m, g, J = airframe.mass_kg, airframe.gravity_m_s2, airframe.inertia_kg_m2
    reset, allocate = allocator.reset, allocator.allocate
    ns = time.perf_counter_ns
    statuses: Counter = Counter()

    def one_pass(keep: bool) -> list[int]:
        out = []
        for s in samples:
            st, sp = s.state, s.setpoint
            reset(s.f_prev)
            t0 = ns()
            pos = position_law(pg, m, g, st.r_G, st.v_G, sp.r_G, sp.v_G, sp.a_G)
            cmd = allocate_attitude(pos.Fbar_G, sp.psi_rad)
            att = attitude_law(ag, J, attitude_matrix(st.q_GB), cmd.Dbar, st.Omega_B)
            alloc = allocate(cmd.Fbar, att.Tbar_B)
            t1 = ns()
            if keep:
                out.append(t1 - t0)
                statuses[alloc.status] += 1
        return out

    one_pass(False)  # warm-up
    times = timed(lambda: [t for _ in range(passes) for t in one_pass(True)])
    return times, statuses


def time_blocks(airframe: Airframe, gains: Gains, samples: Sequence[Sample]):
    """Median [us] of each block timed alone: PC, CA1, AC (with attitude_matrix), CA2."""
    allocator = ThrustAllocator(airframe, 1.0 / gains.attitude_rate_hz)
    pg, ag = gains.position, gains.attitude
    m, g, J = airframe.mass_kg, airframe.gravity_m_s2, airframe.inertia_kg_m2
    reset, allocate = allocator.reset, allocator.allocate
    ns = time.perf_counter_ns

    def one_pass() -> list[tuple[int, int, int, int]]:
        out = []
        for s in samples:
            st, sp = s.state, s.setpoint
            reset(s.f_prev)
            t0 = ns()
            pos = position_law(pg, m, g, st.r_G, st.v_G, sp.r_G, sp.v_G, sp.a_G)
            t1 = ns()
            cmd = allocate_attitude(pos.Fbar_G, sp.psi_rad)
            t2 = ns()
            att = attitude_law(ag, J, attitude_matrix(st.q_GB), cmd.Dbar, st.Omega_B)
            t3 = ns()
            allocate(cmd.Fbar, att.Tbar_B)
            t4 = ns()
            out.append((t1 - t0, t2 - t1, t3 - t2, t4 - t3))
        return out

    one_pass()  # warm-up
    rows = timed(one_pass)
    return [us_stats([r[i] for r in rows])[0] for i in range(4)]


def time_controller_step(
    airframe: Airframe, gains: Gains, samples: Sequence[Sample], passes: int
) -> list[int]:
    """Per-call times [ns] of FlightController.step replaying the flight in order."""
    ns = time.perf_counter_ns

    def one_pass(keep: bool) -> list[int]:
        ctl = FlightController(airframe, gains)
        ctl.reset(f_prev=samples[0].f_prev)
        step = ctl.step
        out = []
        for s in samples:
            st, sp = s.state, s.setpoint
            t0 = ns()
            step(st, sp)
            t1 = ns()
            if keep:
                out.append(t1 - t0)
        return out

    one_pass(False)  # warm-up
    return timed(lambda: [t for _ in range(passes) for t in one_pass(True)])


def time_allocate(
    allocator: ThrustAllocator,
    demands: Sequence[tuple[tuple[float, ...], float, tuple[float, float, float]]],
    passes: int,
):
    """Per-call times [ns] of allocator.allocate on (f_prev, Fbar, Tbar_B) demands."""
    reset, allocate = allocator.reset, allocator.allocate
    ns = time.perf_counter_ns
    statuses: Counter = Counter()

    def one_pass(keep: bool) -> list[int]:
        out = []
        for f_prev, Fbar, Tbar in demands:
            reset(f_prev)
            t0 = ns()
            res = allocate(Fbar, Tbar)
            t1 = ns()
            if keep:
                out.append(t1 - t0)
                statuses[res.status] += 1
        return out

    one_pass(False)  # warm-up
    times = timed(lambda: [t for _ in range(passes) for t in one_pass(True)])
    return times, statuses


def synthetic_qp_demands(allocator: ThrustAllocator, n: int, seed: int = 1):
    """n demands that take CA2's PIQP path: f^- random (half of them near f_max), demand
    Gamma f_t with f_t inside the box (so the QP is feasible) and the minimum-norm
    solution outside it (so a bound is active). Kept only if allocate reports OPTIMAL_QP."""
    rng = np.random.default_rng(seed)
    lo, hi, df, nr = allocator.f_min, allocator.f_max, allocator.df_max, allocator.nr
    Gamma = allocator.Gamma
    out = []
    for k in range(50 * n):
        if len(out) >= n:
            break
        if k % 2:
            f_prev = rng.uniform(max(lo, hi - 2.0 * df), hi, nr)  # near f_max
        else:
            f_prev = rng.uniform(lo, hi, nr)
        f_t = np.clip(f_prev + rng.uniform(-df, df, nr), lo, hi)
        tau = Gamma @ f_t
        demand = (tuple(map(float, f_prev)), float(tau[0]), tuple(map(float, tau[1:])))
        allocator.reset(demand[0])
        if allocator.allocate(demand[1], demand[2]).status is AllocationStatus.OPTIMAL_QP:
            out.append(demand)
    return out


def closed_loop_rtf(
    airframe: Airframe, gains: Gains, duration_s: float, sim_dt_s: float, runs: int
) -> list[float]:
    """Real-time factors of mavctl.experiments.scenarios.flight (gc enabled, as deployed)."""
    rtfs = []
    for _ in range(runs):
        t0 = time.perf_counter()
        flight(airframe, gains, duration_s=duration_s, sim_dt_s=sim_dt_s)
        rtfs.append(duration_s / (time.perf_counter() - t0))
    return rtfs


# --------------------------------------------------------------------------- the peer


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
    the loop of mavctl.experiments.scenarios.flight (the thrusts kept per step). Returns the wall
    time
    [s] (gc enabled, as deployed) and, if record, the samples at the attitude rate."""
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


# --------------------------------------------------------------------------- the table


def info_row(airframe: str, metric: str, note: str) -> Row:
    """A row with no figure of its own (a header or a breakdown)."""
    return Row(airframe, metric, "", "", "", "", "", "", note)


def timing_row(airframe: str, metric: str, ns: Sequence[int], note: str = "") -> Row:
    med, p99 = us_stats(ns)
    return Row(airframe, metric, f"{med:.1f}", f"{p99:.1f}", str(len(ns)), note=note)


def vs_quad_row(name: str, med: float, p99: float, reference: tuple[float, float] | None) -> Row:
    """The full step of `name` against the reference quad's (median and p99 ratios)."""
    metric = f"  full step vs {REFERENCE_AIRFRAME} (median, p99)"
    if reference is None:
        return info_row(name, metric, f"n/a: {REFERENCE_AIRFRAME} not benchmarked in this run")
    r_med, r_p99 = med / reference[0], p99 / reference[1]
    return Row(
        name,
        metric,
        median=f"{r_med:.2f}x",
        p99=f"{r_p99:.2f}x",
        target=f"<= {VS_QUAD_MAX:g}x",
        ratio=f"{max(r_med, r_p99) / VS_QUAD_MAX:.2f}x of target",
        mark=mark(max(r_med, r_p99) <= VS_QUAD_MAX, name in VS_QUAD_AIRFRAMES),
        note=f"{REFERENCE_AIRFRAME}: {reference[0]:.1f} / {reference[1]:.1f} us",
    )


def bench_airframe(
    name: str, settings: Settings, reference: tuple[float, float] | None = None
) -> tuple[list[Row], tuple[float, float]]:
    """The rows of one airframe and its full step (median, p99) [us]. reference: the
    REFERENCE_AIRFRAME's full step (median, p99) [us] for the "vs quad" ratios."""
    airframe, gains, gains_name = load_case(name)
    formal = name in TARGET_AIRFRAMES
    rate = f"{gains.attitude_rate_hz:g}/{gains.position_rate_hz:g} Hz"
    rows = [info_row(name, f"nr = {airframe.nr}, gains {gains_name}, AC/PC {rate}", airframe.name)]
    samples = record_flight(airframe, gains, settings)
    recorded = Counter(s.status for s in samples)

    times, statuses = time_full_step(airframe, gains, samples, settings.passes)
    row = timing_row(name, "full step PC+CA1+AC+CA2 [us]", times, status_mix(statuses))
    med, p99 = us_stats(times)
    # the quad's budget; for hexa, octo and X8 the "within 1.5x of that" read as
    # 1.5x the quad's budget (this row) and as 1.5x the quad's measured figures (next row)
    scale = VS_QUAD_MAX if name in VS_QUAD_AIRFRAMES else 1.0
    budget, budget_p99 = scale * FULL_STEP_BUDGET_US, scale * FULL_STEP_P99_US
    row.target = f"<= {budget:g} / {budget_p99:g} us"
    row.ratio = f"{med / budget:.2f}x / {p99 / budget_p99:.2f}x"
    row.mark = mark(med <= budget and p99 <= budget_p99, formal or name in VS_QUAD_AIRFRAMES)
    rows.append(row)
    if name != REFERENCE_AIRFRAME:
        rows.append(vs_quad_row(name, med, p99, reference))

    pc, ca1, ac, ca2 = time_blocks(airframe, gains, samples)
    rows.append(
        info_row(
            name,
            "  blocks alone, median [us]",
            f"PC {pc:.1f} | CA1 {ca1:.1f} | AC {ac:.1f} | CA2 {ca2:.1f}",
        )
    )

    times = time_controller_step(airframe, gains, samples, settings.passes)
    ratio = round(gains.attitude_rate_hz / gains.position_rate_hz)
    rows.append(
        timing_row(
            name,
            "FlightController.step [us]",
            times,
            f"as deployed: position loop every {ratio}th call",
        )
    )

    allocator = ThrustAllocator(airframe, 1.0 / gains.attitude_rate_hz)
    demands = [(s.f_prev, s.Fbar, s.Tbar_B) for s in samples]
    times, statuses = time_allocate(allocator, demands, settings.passes)
    rows.append(timing_row(name, "CA2 allocate, recorded [us]", times, status_mix(statuses)))

    if airframe.nr > 4:
        qp_recorded = [
            (s.f_prev, s.Fbar, s.Tbar_B) for s in samples if s.status is AllocationStatus.OPTIMAL_QP
        ]
        if qp_recorded:
            times, statuses = time_allocate(allocator, qp_recorded, max(settings.passes, 5))
            rows.append(
                timing_row(
                    name,
                    "CA2 PIQP path, recorded [us]",
                    times,
                    f"{len(qp_recorded)} recorded OPTIMAL_QP demands; {status_mix(statuses)}",
                )
            )
        else:
            rows.append(
                info_row(name, "CA2 PIQP path, recorded [us]", "no OPTIMAL_QP in the flight")
            )
        synthetic = synthetic_qp_demands(allocator, settings.piqp_samples)
        times, statuses = time_allocate(allocator, synthetic, 1)
        rows.append(
            timing_row(
                name,
                "CA2 PIQP path, bound active [us]",
                times,
                f"synthetic f^- and demands; {status_mix(statuses)}",
            )
        )
    else:
        rows.append(
            info_row(
                name,
                "CA2 PIQP path [us]",
                "n/a: nr = 4, Gamma invertible, no QP (bound active -> fallback)",
            )
        )

    for sim_dt_s, targeted in ((0.001, True), (0.0005, False)):  # the target is at 1 ms
        rtfs = closed_loop_rtf(airframe, gains, settings.flight_s, sim_dt_s, settings.rtf_runs)
        rtf = statistics.median(rtfs)
        spread = f"{min(rtfs):.1f}-{max(rtfs):.1f}x over " if len(rtfs) > 1 else ""
        rows.append(
            Row(
                name,
                f"real-time factor, sim_dt {sim_dt_s * 1000:g} ms",
                median=f"{rtf:.1f}x",
                n=str(len(rtfs)),
                target=f">= {RTF_TARGET:g}x",
                ratio=f"{rtf / RTF_TARGET:.2f}x of target",
                mark=mark(rtf >= RTF_TARGET, formal and targeted),
                note=f"{spread}{len(rtfs)} run(s) of flight(), {settings.flight_s:g} s",
            )
        )
    rows.append(
        info_row(name, "  recorded flight", f"{len(samples)} steps; {status_mix(recorded)}")
    )
    return rows, (med, p99)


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


def main(argv: Sequence[str] | None = None) -> int:
    names = available_params("airframes")
    parser = argparse.ArgumentParser(
        description="Benchmark the controller step, CA2 and the closed loop (informational)."
    )
    parser.add_argument(
        "--quick", action="store_true", help="fewer samples, 3 s flights, one run each"
    )
    parser.add_argument(
        "--airframe",
        action="append",
        choices=names,
        metavar="NAME",
        help=f"restrict to this airframe (repeatable; one of {', '.join(names)})",
    )
    parser.add_argument(
        "--no-peer", action="store_true", help="skip the RotorPy comparison (peer rows)"
    )
    parser.add_argument(
        "--no-service",
        action="store_true",
        help="skip the two-process runs over UDP (lockstep SITL, real time; sitl rows)",
    )
    args = parser.parse_args(argv)
    settings = QUICK if args.quick else FULL
    selected = args.airframe or names
    # the reference quad first: the other airframes' "vs quad" rows need its figures
    selected = sorted(dict.fromkeys(selected), key=lambda n: n != REFERENCE_AIRFRAME)

    print("mavctl bench" + (" (quick)" if args.quick else ""))
    print(machine_info())
    print(
        f"recorded flight: hover at {HOVER_Z_M:g} m, step {STEP_M} m at t = "
        f"{settings.step_at_s:g} s, {settings.record_s:g} s, seed 0; "
        f"{settings.passes} timing pass(es) after a warm-up, gc disabled while timing"
    )
    print(
        f"targets (issue 6): quad {'/'.join(TARGET_AIRFRAMES)} full step median "
        f"<= {FULL_STEP_BUDGET_US:g} us and p99 <= {FULL_STEP_P99_US:g} us, "
        f"{'/'.join(VS_QUAD_AIRFRAMES)} within {VS_QUAD_MAX:g}x of that (of the budget, and "
        f"of {REFERENCE_AIRFRAME}'s measured figures), "
        f"closed loop sim_dt 1 ms >= {RTF_TARGET:g}x real time, ours >= "
        f"{PEER_SPEEDUP_TARGET:g}x faster than RotorPy's SE3Control, lockstep SITL at 1 kHz "
        f">= 4x, real time: rate within 0.5 %, jitter p99 <= 200 us, overruns < 0.1 %, "
        f"RSS <= 100 MB; (PASS)/(MISS) = same figures, for reference only"
    )
    print()
    t0 = time.perf_counter()
    rows: list[Row] = []
    reference = None
    for name in selected:
        print(f"benchmarking {name} ...", file=sys.stderr, flush=True)
        airframe_rows, full = bench_airframe(name, settings, reference)
        if name == REFERENCE_AIRFRAME:
            reference = full
        rows.extend(airframe_rows)
    rotorpy_line = ""
    if not args.no_peer:
        print("benchmarking the peer (RotorPy) ...", file=sys.stderr, flush=True)
        peer, rotorpy_line = peer_rows(settings)
        rows.extend(peer)
    if not args.no_service:
        print("benchmarking the processes over UDP ...", file=sys.stderr, flush=True)
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        from bench_service import service_rows

        rows.extend(Row(**r) for r in service_rows(args.quick))
    print(format_table(rows))
    print()
    if rotorpy_line:
        print(rotorpy_line)
    wall = time.perf_counter() - t0
    print(f"bench wall time {wall:.1f} s{load_avg()} (informational, exit 0)")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
