"""In-process fault scenarios (issue 7) on the 6-DOF simulator (sim.Multirotor), no sockets.

- aggressive-steps (`aggressive_steps`): large command steps that make CA2's QP infeasible
  (Remark 4), flown with and without the reference governor (mavctl.reference_governor).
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
- rotor-failure (`rotor_failure_mission`): see that function.

Frames: G z up, B FLU; [m], [s], [rad] unless a name says deg.
"""

from __future__ import annotations

import dataclasses
import math
import sys
from collections import Counter
from dataclasses import dataclass

from mavctl.config import Airframe, Gains
from mavctl.controller import FlightController, Law
from mavctl.reference_governor import GovernorSettings, heading, wrap_pi
from mavctl.state import Setpoint
from mavctl.trajectory import Trajectory
from sim.multirotor import Multirotor

SIM_DT_S = 0.001  # as mavctl.scenarios.SIM_DT_S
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
                        ok = abs(wrap_pi(heading(s.q_GB) - sp.psi_rad)) <= REACH_HEADING_RAD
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
    raise ValueError(f"unknown fault scenario {scenario!r}")
