"""In-process fault scenarios (issue 7) on the 6-DOF simulator (sim.Multirotor), no sockets.

- aggressive-steps (`aggressive_steps`): large command steps that make CA2's QP infeasible
  (Remark 4), flown with and without the reference governor (mavctl.core.reference_governor).
  After a take-off to (0, 0, 2) m at 0.5 m/s and a 3 s hold, the command jumps
      t =  7 s: +10 m along x_G      -> (10, 0, 2)
      t = 22 s: +10 m along y_G      -> (10, 10, 2)
      t = 37 s: a 20 m diagonal      -> (-4.142, -4.142, 2)
      t = 57 s: heading step 180 deg -> psibar = pi
      t = 72 s: +8 m up              -> (-4.142, -4.142, 10), held until t = 87 s.
  Reported per run: CA2 status counts (every attitude step, take-off spin-up included;
  per step the fallback count from its start to the next step),
  the largest tilt of the body z axis [deg], and per step the time to reach the command
  (|r - rbar| <= REACH_BAND_M, or |psi - psibar| <= REACH_HEADING_RAD for the heading
  step; None if never before the next step) and the largest tilt during the step.
- rotor-failure (`rotor_failure_mission`): the paper's HIL mission with one rotor stuck
  at 0 N from t = 30 s, detected from commanded vs actual thrusts and re-allocated; the
  CLI runs every rotor of the airframe in turn.

Frames: G z up, B FLU; [m], [s], [rad] unless a name says deg.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections import Counter
from dataclasses import dataclass

from mavctl.core.config import Airframe, Gains
from mavctl.core.controller import FlightController, Law
from mavctl.core.reference_governor import GovernorSettings, wrap_pi
from mavctl.core.so3 import heading_of
from mavctl.core.state import Setpoint
from mavctl.core.trajectory import Trajectory
from mavctl.service.faults import DetectorSettings, RotorFailureDetector, thrust_from_output
from sim.plant.multirotor import Multirotor

SIM_DT_S = 0.001  # as mavctl.experiments.scenarios.SIM_DT_S
REACH_BAND_M = 0.1  # "reached" band on |r - rbar| [m]
REACH_HEADING_RAD = math.radians(2.0)  # "reached" band on the heading error [rad]
_H = 2.0  # step altitude [m]
_D = 10.0 - 20.0 / math.sqrt(2.0)  # (10, 10) moved 20 m along the diagonal: -4.142 m
STEP_TIMES_S = (7.0, 22.0, 37.0, 57.0, 72.0)
STEP_NAMES = ("x +10 m", "y +10 m", "diagonal 20 m", "heading 180 deg", "z +8 m")
STEPS_END_S = 87.0


def aggressive_steps_command(t_s: float) -> Setpoint:
    """The aggressive-steps command (module docstring) at time t_s [s]."""
    traj = _STEPS_TRAJ
    sp = traj.setpoint(t_s)
    return dataclasses.replace(sp, psi_rad=math.pi if t_s >= STEP_TIMES_S[3] else 0.0)


_STEPS_TRAJ = (
    Trajectory((0.0, 0.0, 0.0))
    .line_to((0.0, 0.0, _H), 0.5)
    .hold(3.0)
    .step_to((10.0, 0.0, _H), 15.0)
    .step_to((10.0, 10.0, _H), 15.0)
    .step_to((_D, _D, _H), 35.0)  # the heading step at 57 s keeps this position
    .step_to((_D, _D, _H + 8.0), 15.0)
)


def _fmt(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def _tilt_deg(q) -> float:
    nz = q[0] * q[0] - q[1] * q[1] - q[2] * q[2] + q[3] * q[3]  # e3 . R(q) e3
    return math.degrees(math.acos(max(-1.0, min(1.0, nz))))


@dataclass
class StepsRun:
    """One aggressive-steps run: counts and metrics (module docstring)."""

    airframe: str
    gains: str
    law: str
    governor: bool
    allocation_status_counts: dict[str, int]
    max_tilt_deg: float
    steps: list[dict]
    final_error_m: float

    def summary(self) -> dict:
        return dataclasses.asdict(self) | {"scenario": "aggressive-steps"}

    def line(self) -> str:
        reach = ", ".join(f"{s['step']} {_fmt(s['time_to_reach_s'])}" for s in self.steps)
        return (
            f"aggressive-steps {self.airframe} {self.law} governor "
            f"{'on' if self.governor else 'off'}: allocation {self.allocation_status_counts}, "
            f"max tilt {self.max_tilt_deg:.1f} deg, time to reach [s] {reach}, "
            f"final error {self.final_error_m:.3g} m"
        )


def aggressive_steps(
    airframe: Airframe,
    gains: Gains,
    governor: GovernorSettings | None = None,
    law: Law | str = Law.FNTSMC,
    duration_s: float = STEPS_END_S,
) -> StepsRun:
    """Fly the aggressive-steps command (no disturbance) and count CA2's statuses."""
    ctl = FlightController(airframe, gains, law, governor=governor)
    dt = ctl.attitude_period_s
    sim_dt = SIM_DT_S if abs(dt / SIM_DT_S - round(dt / SIM_DT_S)) < 1e-9 else dt
    vehicle = Multirotor(airframe, dt_s=sim_dt)
    act = airframe.actuator
    counts: Counter[str] = Counter()
    bounds = (*STEP_TIMES_S, math.inf)
    reach: list[float | None] = [None] * len(STEP_TIMES_S)
    tilt_step = [0.0] * len(STEP_TIMES_S)
    fallback_step = [0] * len(STEP_TIMES_S)
    max_tilt, err = 0.0, math.nan
    for _ in range(int(round(duration_s / dt)) + 1):
        s = vehicle.state()
        sp = aggressive_steps_command(s.t_s)
        out = ctl.step(s, sp)
        counts[out.allocation.status.value] += 1
        tilt = _tilt_deg(s.q_GB)
        max_tilt = max(max_tilt, tilt)
        err = math.dist(s.r_G, sp.r_G)
        for j, t0 in enumerate(STEP_TIMES_S):
            if t0 <= s.t_s < bounds[j + 1]:
                tilt_step[j] = max(tilt_step[j], tilt)
                fallback_step[j] += out.allocation.status.value == "fallback"
                if reach[j] is None:
                    if j == 3:
                        ok = abs(wrap_pi(heading_of(s.q_GB) - sp.psi_rad)) <= REACH_HEADING_RAD
                    else:
                        ok = err <= REACH_BAND_M
                    if ok:
                        reach[j] = s.t_s - t0
        vehicle.advance([act.command_for_thrust(f) for f in out.f], dt)
    steps = [
        {"step": n, "t_s": t0, "time_to_reach_s": r, "max_tilt_deg": m, "fallback_steps": nf}
        for n, t0, r, m, nf in zip(
            STEP_NAMES, STEP_TIMES_S, reach, tilt_step, fallback_step, strict=True
        )
        if t0 <= duration_s
    ]
    return StepsRun(
        airframe=airframe.name,
        gains=gains.name,
        law=Law(law).value,
        governor=governor is not None and governor.enabled,
        allocation_status_counts=dict(counts),
        max_tilt_deg=max_tilt,
        steps=steps,
        final_error_m=err,
    )


@dataclass
class FailureRun:
    """One rotor-failure run (rotor_failure_mission); times [s], errors [m], speeds [m/s].

    max_error_before_m: max |r - rbar| from t_start_s + 5 s to the failure.
    max_error_after_m: max |r - rbar| from the failure to the end (None for a degraded
    vehicle, whose command after the detection is the descent, see descent_max_error_m).
    detection_delay_s: detection time - failure time (None: not detected).
    touchdown_speed_m_s: |v| just before the ground contact (None if it did not land).
    """

    airframe: str
    rotor: int | None
    t_fail_s: float
    detected_rotor: int | None
    declared_thrust_N: float | None
    detection_delay_s: float | None
    flight_can_continue: bool
    max_error_before_m: float
    max_error_after_m: float | None
    final_error_m: float
    allocation_status_counts_after: dict[str, int]
    max_tilt_after_deg: float
    descent_max_error_m: float | None = None
    touchdown_time_s: float | None = None
    touchdown_speed_m_s: float | None = None
    touchdown_vz_m_s: float | None = None

    def summary(self) -> dict:
        return dataclasses.asdict(self) | {"scenario": "rotor-failure"}

    def line(self) -> str:
        head = (
            f"rotor-failure {self.airframe} rotor {self.rotor}: detected "
            f"{self.detected_rotor} after {_fmt(self.detection_delay_s)} s, "
        )
        if self.flight_can_continue:
            return head + (
                f"max |r - rbar| before {self.max_error_before_m:.3f} m, through the failure "
                f"{_fmt(self.max_error_after_m)} m, final {self.final_error_m:.3f} m, "
                f"max tilt after {self.max_tilt_after_deg:.1f} deg, "
                f"allocation after {self.allocation_status_counts_after}"
            )
        return head + (
            f"flight cannot continue: best-effort descent, touchdown at "
            f"{_fmt(self.touchdown_time_s)} s, speed {_fmt(self.touchdown_speed_m_s)} m/s "
            f"(v_z {_fmt(self.touchdown_vz_m_s)}), max tilt {self.max_tilt_after_deg:.1f} deg"
        )


DESCENT_SPEED_M_S = 0.5  # best-effort descent of a vehicle that cannot continue [m/s]


def rotor_failure_mission(
    airframe: Airframe,
    gains: Gains,
    rotor: int | None,
    t_fail_s: float = 30.0,
    law: Law | str = Law.FNTSMC,
    t_start_s: float = 0.0,
    t_end_s: float | None = None,
    detector: DetectorSettings | None = None,
    descent_speed_m_s: float = DESCENT_SPEED_M_S,
) -> FailureRun:
    """The paper's HIL mission (mavctl.experiments.hil.hil_trajectory) on the 6-DOF Multirotor
    at 1 kHz,
    rotor `rotor` (0-based; None: no failure) stuck at 0 N from t_fail_s.

    The failure is found by mavctl.service.faults.RotorFailureDetector from CA2's commands and the
    vehicle's actual normalised rotor outputs (as ACTUATOR_OUTPUT_STATUS would carry them),
    then declared to the controller (FlightController.declare_rotor_failure). If the
    controller reports that flight cannot continue (a quad) the command becomes a
    vertical descent at descent_speed_m_s from where the vehicle is, to the ground.
    t_start_s > 0 starts the run hovering on the command at that time (shorter runs);
    t_end_s: default the end of the mission. No disturbance.
    """
    from mavctl.experiments.hil import hil_trajectory  # noqa: PLC0415 (mavctl.experiments.hil imports the rig)

    traj = hil_trajectory()
    t_end = traj.end_time_s if t_end_s is None else t_end_s
    ctl = FlightController(airframe, gains, law)
    dt = ctl.attitude_period_s
    act = airframe.actuator
    det = RotorFailureDetector(airframe.nr, detector or DetectorSettings.for_airframe(airframe), dt)
    if t_start_s > 0.0:
        r0 = traj.setpoint(t_start_s).r_G
        vehicle = Multirotor(airframe, dt_s=SIM_DT_S, r_G=r0, at_hover=True, t_s=t_start_s)
        ctl.reset(vehicle.hover_thrusts())
    else:
        vehicle = Multirotor(airframe, dt_s=SIM_DT_S)
    counts: Counter[str] = Counter()
    err_before = err_after = 0.0
    descent_err = 0.0
    tilt_after = 0.0
    failed = False
    t_detect = detected = thrust_decl = None
    descent_from = None  # (t, r) where the descent starts
    touchdown = None
    err = math.nan
    prev_v = (0.0, 0.0, 0.0)
    n = int(round((t_end - t_start_s) / dt))
    for _ in range(n + 1):
        s = vehicle.state()
        t = s.t_s
        if descent_from is None:
            sp = traj.setpoint(t)
        else:
            t0, (x0, y0, z0) = descent_from
            z = z0 - descent_speed_m_s * (t - t0)
            sp = Setpoint(r_G=(x0, y0, z), v_G=(0.0, 0.0, -descent_speed_m_s))
            if z < -0.5:
                sp = Setpoint(r_G=(x0, y0, -0.5))
        out = ctl.step(s, sp)
        err = math.dist(s.r_G, sp.r_G)
        if failed:
            counts[out.allocation.status.value] += 1
            tilt_after = max(tilt_after, _tilt_deg(s.q_GB))
            if descent_from is None:
                err_after = max(err_after, err)
            else:
                descent_err = max(descent_err, err)
        elif t >= t_start_s + 5.0:
            err_before = max(err_before, err)
        actual = [thrust_from_output(act, c) for c in vehicle.rotor_outputs]
        for i, f_i in det.update(out.f, actual).items():
            if detected is None:
                detected, thrust_decl, t_detect = i, f_i, t
            ctl.declare_rotor_failure(i, f_i)
            if not ctl.flight_can_continue and descent_from is None:
                descent_from = (t, s.r_G)
        if rotor is not None and not failed and t >= t_fail_s - 1e-9:
            vehicle.fail_rotor(rotor, "stuck", 0.0)
            failed = True
        if descent_from is not None and vehicle.landed and touchdown is None:
            touchdown = (t, prev_v)
            break
        prev_v = s.v_G
        vehicle.advance([act.command_for_thrust(f) for f in out.f], dt)
    return FailureRun(
        airframe=airframe.name,
        rotor=rotor,
        t_fail_s=t_fail_s,
        detected_rotor=detected,
        declared_thrust_N=thrust_decl,
        detection_delay_s=None if t_detect is None else t_detect - t_fail_s,
        flight_can_continue=ctl.flight_can_continue,
        max_error_before_m=err_before,
        max_error_after_m=err_after if descent_from is None else None,
        final_error_m=err,
        allocation_status_counts_after=dict(counts),
        max_tilt_after_deg=tilt_after,
        descent_max_error_m=descent_err if descent_from is not None else None,
        touchdown_time_s=None if touchdown is None else touchdown[0],
        touchdown_speed_m_s=None if touchdown is None else math.hypot(*touchdown[1]),
        touchdown_vz_m_s=None if touchdown is None else touchdown[1][2],
    )


def main_simulate(scenario: str, airframe: Airframe, gains: Gains, laws, args, out) -> dict:
    """`mavctl simulate --scenario aggressive-steps|rotor-failure`: print lines, return JSON."""
    runs = []
    if scenario == "aggressive-steps":
        modes = {"off": (False,), "on": (True,), "both": (False, True)}[args.governor]
        for law in laws:
            for on in modes:
                run = aggressive_steps(airframe, gains, GovernorSettings(enabled=on), law)
                print(run.line(), file=out if args.json != "-" else sys.stderr)
                runs.append(run.summary())
        return {"scenario": scenario, "runs": runs}
    if scenario == "rotor-failure":  # every rotor in turn, failing at t = 30 s
        for law in laws:
            for i in range(airframe.nr):
                run = rotor_failure_mission(airframe, gains, i, law=law)
                print(run.line(), file=out if args.json != "-" else sys.stderr)
                runs.append(run.summary() | {"law": Law(law).value})
        return {"scenario": scenario, "runs": runs}
    raise ValueError(f"unknown fault scenario {scenario!r}")
