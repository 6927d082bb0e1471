"""The `flight` scenario for N runs at once: BatchedFlightController + BatchedMultirotor.

`flight_batch(airframes, gains, laws, seeds)` returns, run by run, what
mavctl.experiments.scenarios.flight returns for (airframe, gains, law, seed): the same
closed loop (take-off, hover, position step, waypoint path, under the paper's disturbance
bounds, each run's disturbances drawn from its own seed), the same summary metrics and CA2
status counts and, with record=True, the same histories and extra["attitude_error"],
extra["thrust"] (plus extra["tilt_rad"], the angle of z_B from the vertical [rad], and
extra["ca2_status"], CA2's status per step as codes into
mavctl.core.batched.allocator2.STATUSES).
tests/test_batched.py holds the two to 1e-6 m (they agree bit for bit on this machine).

record=False keeps only running metrics (memory O(N), not O(N x steps)): the last sample
outside the band (settling), the peak, the sum of squares (rms) and the final error norm,
the control energy and the peak tilt; the result's histories are then empty and its
summary() comes from those metrics. Both modes put two scalar metrics in extra (so in
summary()): "energy_N2s" = sum over the control periods of sum_i f_i^2 dt [N^2 s] (CA2's
objective integrated, rectangle rule at the attitude period) and "peak_tilt_deg" [deg].

The runs of one batch share the trajectory, the duration, the loop rates and sim_dt_s; each
has its own airframe (one geometry class), gains, law, seed, disturbance bounds and, for a
campaign's parametric uncertainty, its own plant airframe (plant_airframes; the controller
keeps the nominal one, as scenarios.flight's plant_airframe).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from mavctl.core.batched.allocator2 import STATUSES
from mavctl.core.batched.controller import BatchedFlightController
from mavctl.core.config import ActuatorModel, Airframe, Gains
from mavctl.core.controller import Law
from mavctl.core.trajectory import Trajectory
from mavctl.experiments.scenarios import (
    PAPER_RHO_F_N,
    PAPER_RHO_T_NM,
    POSITION_BAND,
    SIM_DT_S,
    ScenarioResult,
    flight_trajectory,
)
from sim.plant.batched_multirotor import BatchedMultirotor, BatchedUniformDisturbance

ERROR_KEYS = ("duration_s", "settling_time_s", "final_error", "peak_error", "rms_error")


@dataclass
class RunningFlightResult(ScenarioResult):
    """A flight run kept as running metrics only (record=False): empty histories.

    metrics: settling_time_s [s] or None, final_error, peak_error, rms_error [m],
    duration_s [s]; summary() has the keys of ScenarioResult.summary().
    """

    metrics: dict = field(default_factory=dict)

    def settling_time_s(self) -> float | None:
        return self.metrics["settling_time_s"]

    def error_metrics(self) -> dict:
        """summary()'s error metrics from the running values (no histories kept)."""
        return {k: self.metrics[k] for k in ERROR_KEYS}


def _per_run(x, N: int, name: str) -> list:
    """x given once for the batch, or once per run."""
    if isinstance(x, (str, int, float, Airframe, Gains, Law)):
        return [x] * N
    x = list(x)
    if len(x) != N:
        raise ValueError(f"{name} has {len(x)} entries for {N} runs")
    return x


def commands_for_thrusts(airframes: Sequence[Airframe]):
    """ActuatorModel.command_for_thrust as arrays: f (nr, N) [N] -> ubar (nr, N) (rad/s or V)
    (component-major, as BatchedMultirotor.advance_T takes them)."""
    kf = np.array([a.actuator.kf for a in airframes])
    kw = np.array([a.actuator.kw for a in airframes])
    speed = airframes[0].actuator.model is ActuatorModel.SPEED
    half = np.full((airframes[0].nr, len(airframes)), 0.5)

    def convert(f: np.ndarray) -> np.ndarray:
        f = np.maximum(f, 0.0)
        # an array exponent: np.power(x, 0.5) is sqrt, which CPython's x ** 0.5 is not
        return np.power(f / kf, half) / kw if speed else f / kf / kw

    return convert


def flight_batch(
    airframes: Sequence[Airframe] | Airframe,
    gains: Sequence[Gains] | Gains,
    laws: Sequence[Law | str] | Law | str,
    seeds: Sequence[int],
    *,
    duration_s: float | None = None,
    trajectory: Trajectory | None = None,
    rho_F_N: float | Sequence[float] = PAPER_RHO_F_N,
    rho_T_Nm: float | Sequence[float] = PAPER_RHO_T_NM,
    sim_dt_s: float = SIM_DT_S,
    plant_airframes: Sequence[Airframe] | None = None,
    record: bool = True,
) -> list[ScenarioResult]:
    """scenarios.flight for each run (module docstring); one airframe, gains or law given
    once applies to every run. rho_F_N [N], rho_T_Nm [N m]: per run or shared."""
    N = len(seeds)
    afs = _per_run(airframes, N, "airframes")
    gs = _per_run(gains, N, "gains")
    ls = [Law(x) for x in _per_run(laws, N, "laws")]
    plants = afs if plant_airframes is None else _per_run(plant_airframes, N, "plant_airframes")
    rF = np.array(_per_run(rho_F_N, N, "rho_F_N"), dtype=float)
    rT = np.array(_per_run(rho_T_Nm, N, "rho_T_Nm"), dtype=float)
    traj = trajectory or flight_trajectory()
    duration_s = traj.end_time_s if duration_s is None else duration_s

    ctl = BatchedFlightController(afs, gs, ls)
    dt = ctl.attitude_period_s
    rngs = [np.random.default_rng(s) for s in seeds]
    dist = BatchedUniformDisturbance(
        np.repeat(rF[:, None], 3, 1), np.repeat(rT[:, None], 3, 1), rngs, hold_s=dt
    )
    vehicle = BatchedMultirotor(plants, dt_s=sim_dt_s, disturbance=dist)
    to_command = commands_for_thrusts(afs)
    steps = int(round(duration_s / dt)) + 1
    band = POSITION_BAND
    nr, rows = ctl.allocator.nr, np.arange(N)

    counts = np.zeros((N, len(STATUSES)), dtype=np.int64)
    last_out = np.full(N, -1)
    peak = np.zeros(N)
    sum_e2 = np.zeros(N)
    energy = np.zeros(N)
    cos_tilt_min = np.ones(N)
    t = np.empty(steps)
    if record:
        hist = {k: np.empty((steps, N, 3)) for k in ("rt", "vt", "F", "Sp", "p")}
        thrust = np.empty((steps, N, nr))
        tilt = np.empty((steps, N))
        status = np.empty((steps, N), dtype=np.int8)
    for k in range(steps):
        t[k] = vehicle.t_s
        r, v, q, w = vehicle.state_T()
        sp = traj.setpoint(t[k])
        out = ctl.step_T(r, v, q, w, np.array(sp.r_G), np.array(sp.v_G), np.array(sp.a_G),
                         sp.psi_rad)  # fmt: skip
        f, pos = out.f, out.position
        counts[rows, out.allocation.status] += 1
        rt = pos.rt
        e = np.sqrt(rt[:, 0] * rt[:, 0] + rt[:, 1] * rt[:, 1] + rt[:, 2] * rt[:, 2])
        last_out[e > band] = k
        np.maximum(peak, e, out=peak)
        sum_e2 += e * e
        energy += (f * f).sum(axis=1) * dt
        q1, q2 = q[1], q[2]
        cos_tilt = np.clip(1.0 - 2.0 * (q1 * q1 + q2 * q2), -1.0, 1.0)  # R33 = cos(tilt)
        np.minimum(cos_tilt_min, cos_tilt, out=cos_tilt_min)
        if record:
            hist["rt"][k], hist["vt"][k] = rt, pos.vt
            hist["F"][k], hist["Sp"][k] = pos.Fbar_G, pos.Sp
            hist["p"][k] = out.attitude.p
            thrust[k] = f
            status[k] = out.allocation.status
            tilt[k] = np.arccos(cos_tilt)
        vehicle.advance_T(to_command(f.T), dt)

    results: list[ScenarioResult] = []
    for i in range(N):
        law = str(ls[i].value)
        cnt = {STATUSES[j].value: int(c) for j, c in enumerate(counts[i]) if c}
        extra: dict = {
            "energy_N2s": np.float64(energy[i]),
            "peak_tilt_deg": np.float64(math.degrees(math.acos(cos_tilt_min[i]))),
        }
        if record:
            extra = {
                "attitude_error": hist["p"][:, i].copy(),
                "thrust": thrust[:, i].copy(),
                "tilt_rad": tilt[:, i].copy(),
                "ca2_status": status[:, i].copy(),
                **extra,
            }
            results.append(
                ScenarioResult(
                    "flight",
                    law,
                    int(seeds[i]),
                    band,
                    t.copy(),
                    hist["rt"][:, i].copy(),
                    hist["vt"][:, i].copy(),
                    hist["F"][:, i].copy(),
                    hist["Sp"][:, i].copy(),
                    extra,
                    cnt,
                )
            )
            continue
        lo = last_out[i]
        settling = float(t[0]) if lo < 0 else (None if lo + 1 >= steps else float(t[lo + 1]))
        metrics = {
            "duration_s": float(t[-1]),
            "settling_time_s": settling,
            "final_error": float(e[i]),
            "peak_error": float(peak[i]),
            "rms_error": float(np.sqrt(sum_e2[i] / steps)),
        }
        empty3 = np.empty((0, 3))
        results.append(
            RunningFlightResult(
                "flight",
                law,
                int(seeds[i]),
                band,
                np.empty(0),
                empty3,
                empty3,
                empty3,
                empty3,
                extra,
                cnt,
                metrics,
            )  # fmt: skip
        )
    return results
