"""In-process closed-loop scenarios (no sockets): the paper's Figs. 3-4 and a 6-DOF flight.

- attitude-step: the attitude law (32) on its design model (24)-(25): from the origin to
  the Euler 1-2-3 attitude (pi/6, pi/6, pi/6) rad, Td uniform over |Td|_inf <= 0.05 N m.
- position-step: the position law (54) on its design model (51)-(52): from the origin to
  (1, 1, 1) m, Fd uniform over |Fd|_inf <= 0.7 N.
- flight: the whole hierarchy on the 6-DOF simulator (sim.Multirotor): take-off to a hover,
  a position step, then a line-segment waypoint path, under the same disturbance bounds.

Disturbance samples are redrawn every control period (1 / attitude rate) from the
injected seed, so two laws run with the same seed see the same disturbance sequence.
The design models integrate with RK4 at the control period, the input held over a step.

Each run returns a ScenarioResult: time histories plus the summary metrics of the JSON
output (`settling_time_s` is the time after which the error norm stays inside `band` for
the rest of the run, None if it never does).
"""

from __future__ import annotations

import math
from collections import Counter
from dataclasses import dataclass, field

import numpy as np

from mavctl.core.attitude_controller import attitude_law
from mavctl.core.config import Airframe, Gains
from mavctl.core.controller import FlightController, Law, law_blocks
from mavctl.core.law_blocks import LawBlocks
from mavctl.core.position_controller import position_law
from mavctl.core.so3 import attitude_matrix, euler123_attitude_matrix
from mavctl.core.state import Setpoint
from mavctl.core.trajectory import Trajectory
from sim.plant.design_models import AttitudeDesignModel, PositionDesignModel
from sim.plant.disturbances import UniformDisturbance
from sim.plant.multirotor import Multirotor

SCENARIOS = ("attitude-step", "position-step", "flight")
ATTITUDE_BAND = 0.01  # MRP norm [-], about 4.6 deg
POSITION_BAND = 0.05  # [m]
PAPER_RHO_T_NM = 0.05  # |Td|_inf bound of the numerical scenarios (Sec. IV-A) [N m]
PAPER_RHO_F_N = 0.7  # |Fd|_inf bound [N]
# 6-DOF integration step: one RK4 step per 1 kHz control period. The motor lag (13) is
# integrated exactly by sim.Multirotor, so RK4 only carries the rigid body, whose fastest
# closed-loop dynamics are ~10 Hz; halving the step changes a flight by < 1e-6 m
# (tests/test_scenarios.py::test_flight_integration_step_is_converged).
SIM_DT_S = 0.001
SMC_LAWS = (Law.FNTSMC, Law.NTSMC)  # the paper's laws: their own blocks on the design models


@dataclass
class ScenarioResult:
    """Time histories (rows = samples, columns = x, y, z) and summary metrics.

        error: p (attitude, [-]) or rtilde (position/flight, [m]); error_rate: pdot [1/s] or
        vtilde [m/s]; control: Tbar_B [N m] or Fbar_G [N]; sliding: Sa or Sp (NaN for the
    baseline laws px4 and se3, which have no sliding variable).
    """

    scenario: str
    law: str
    seed: int
    band: float
    t: np.ndarray
    error: np.ndarray
    error_rate: np.ndarray
    control: np.ndarray
    sliding: np.ndarray
    extra: dict[str, np.ndarray] = field(default_factory=dict)
    allocation_counts: dict[str, int] | None = None

    @property
    def error_norm(self) -> np.ndarray:
        return np.linalg.norm(self.error, axis=1)

    def settling_time_s(self) -> float | None:
        outside = np.nonzero(self.error_norm > self.band)[0]
        if len(outside) == 0:
            return float(self.t[0])
        last = outside[-1]
        return None if last + 1 >= len(self.t) else float(self.t[last + 1])

    def error_metrics(self) -> dict:
        """duration_s, settling_time_s, final_error, peak_error, rms_error of summary()."""
        e = self.error_norm
        return {
            "duration_s": float(self.t[-1]),
            "settling_time_s": self.settling_time_s(),
            "final_error": float(e[-1]),
            "peak_error": float(e.max()),
            "rms_error": float(np.sqrt(np.mean(e**2))),
        }

    def summary(self) -> dict:
        m = self.error_metrics()
        out = {
            "scenario": self.scenario,
            "law": self.law,
            "seed": self.seed,
            "duration_s": m["duration_s"],
            "band": self.band,
            "settling_time_s": m["settling_time_s"],
            "final_error": m["final_error"],
            "peak_error": m["peak_error"],
            "rms_error": m["rms_error"],
        }
        if self.allocation_counts is not None:
            out["allocation_status_counts"] = dict(self.allocation_counts)
        for key, value in self.extra.items():
            if np.ndim(value) == 0:
                out[key] = float(value)
        return out


def _result(scenario, law, seed, band, rows, extra=None, counts=None) -> ScenarioResult:
    t, err, rate, ctl, sld = (np.array(c, dtype=float) for c in zip(*rows, strict=True))
    return ScenarioResult(
        scenario, str(Law(law).value), seed, band, t, err, rate, ctl, sld, extra or {}, counts
    )


def _baseline_blocks(law: Law | str, gains: Gains, airframe: Airframe | None) -> LawBlocks:
    """A baseline law's PC and AC blocks for the design-model steps: PX4's need the
    airframe's thrust and torque ranges, so a baseline step needs the airframe."""
    if airframe is None:
        raise ValueError(f"law {Law(law).value}: the design-model steps need the airframe")
    return law_blocks(law, airframe, gains)


def attitude_step(
    gains: Gains,
    J: tuple[float, float, float],
    law: Law | str = Law.FNTSMC,
    seed: int = 0,
    duration_s: float = 10.0,
    target_rad: tuple[float, float, float] = (math.pi / 6,) * 3,
    rho_T_Nm: float = PAPER_RHO_T_NM,
    airframe: Airframe | None = None,
    J_plant: tuple[float, float, float] | None = None,
) -> ScenarioResult:
    """Fig. 3: the attitude law on its design model, step to the Euler 1-2-3 target.

    A baseline law (px4, se3) flies its own AC block (mavctl.core.law_blocks) built for
    ``airframe`` (required for them; its inertia should be J).
    J_plant: the design model's inertia [kg m^2] when it differs from the law's J (a
    campaign's parametric uncertainty); None: J.
    """
    dt = 1.0 / gains.attitude_rate_hz
    if Law(law) in SMC_LAWS:
        g = (gains.as_ntsmc() if Law(law) is Law.NTSMC else gains).attitude

        def ac(D, Dbar, Omega):
            return attitude_law(g, J, D, Dbar, Omega)
    else:
        blocks = _baseline_blocks(law, gains, airframe)

        def ac(D, Dbar, Omega):
            return blocks.attitude(D, Dbar, Omega, dt)

    Dbar = euler123_attitude_matrix(*target_rad)
    model = AttitudeDesignModel(J if J_plant is None else J_plant)
    dist = UniformDisturbance(0.0, rho_T_Nm, np.random.default_rng(seed), hold_s=dt)
    rows = []
    for k in range(int(round(duration_s / dt)) + 1):
        t = k * dt
        out = ac(attitude_matrix(model.q_GB), Dbar, model.Omega_B)
        rows.append((t, out.p, out.pdot, out.Tbar_B, out.Sa))
        model.step(out.Tbar_B, dist.torque_B(t), dt)
    return _result("attitude-step", law, seed, ATTITUDE_BAND, rows)


def position_step(
    gains: Gains,
    m: float,
    g: float,
    law: Law | str = Law.FNTSMC,
    seed: int = 0,
    duration_s: float = 10.0,
    target_m: tuple[float, float, float] = (1.0, 1.0, 1.0),
    rho_F_N: float = PAPER_RHO_F_N,
    airframe: Airframe | None = None,
    m_plant: float | None = None,
) -> ScenarioResult:
    """Fig. 4: the position law on its design model, step to target_m.

    A baseline law (px4, se3) flies its own PC block, built for ``airframe`` (required for
    them; its mass and gravity should be m, g), every control period as the paper's law.
    m_plant: the design model's mass [kg] when it differs from the law's m (a campaign's
    parametric uncertainty); None: m.
    """
    dt = 1.0 / gains.attitude_rate_hz
    zero = (0.0, 0.0, 0.0)
    if Law(law) in SMC_LAWS:
        pg = (gains.as_ntsmc() if Law(law) is Law.NTSMC else gains).position

        def pc(r, v):
            return position_law(pg, m, g, r, v, target_m, zero)
    else:
        blocks = _baseline_blocks(law, gains, airframe)

        def pc(r, v):
            return blocks.position(r, v, target_m, zero, zero, dt)

    model = PositionDesignModel(m if m_plant is None else m_plant, g)
    dist = UniformDisturbance(rho_F_N, 0.0, np.random.default_rng(seed), hold_s=dt)
    rows = []
    for k in range(int(round(duration_s / dt)) + 1):
        t = k * dt
        out = pc(model.r_G, model.v_G)
        rows.append((t, out.rt, out.vt, out.Fbar_G, out.Sp))
        model.step(out.Fbar_G, dist.force_G(t), dt)
    return _result("position-step", law, seed, POSITION_BAND, rows)


def flight_trajectory(hover_z_m: float = 1.5) -> Trajectory:
    """Take-off to hover, a (1, 1, 0) m position step, then a waypoint path and hold."""
    h = hover_z_m
    return (
        Trajectory((0.0, 0.0, 0.0))
        .line_to((0.0, 0.0, h), 0.5)  # take-off at 0.5 m/s
        .hold(5.0)
        .step_to((1.0, 1.0, h), 8.0)  # position step
        .through([(3.0, 1.0, h + 0.5), (3.0, 3.0, h + 0.5), (1.0, 1.0, h)], 0.5)
        .hold(6.0)
    )


def flight(
    airframe: Airframe,
    gains: Gains,
    law: Law | str = Law.FNTSMC,
    seed: int = 0,
    duration_s: float | None = None,
    trajectory: Trajectory | None = None,
    rho_F_N: float = PAPER_RHO_F_N,
    rho_T_Nm: float = PAPER_RHO_T_NM,
    sim_dt_s: float = SIM_DT_S,
    plant_airframe: Airframe | None = None,
) -> ScenarioResult:
    """The whole hierarchy flying the 6-DOF simulator from rest on the ground.

    plant_airframe: the simulated vehicle when it differs from the controller's nominal
    `airframe` (a campaign's parametric uncertainty); None: the same airframe. The
    result's extra holds "tilt_rad" (angle of z_B from the vertical) and "thrust" (the
    commanded f [N]) per control period.
    """
    traj = trajectory or flight_trajectory()
    duration_s = traj.end_time_s if duration_s is None else duration_s
    ctl = FlightController(airframe, gains, law)
    dt = ctl.attitude_period_s
    dist = UniformDisturbance(rho_F_N, rho_T_Nm, np.random.default_rng(seed), hold_s=dt)
    plant = airframe if plant_airframe is None else plant_airframe
    vehicle = Multirotor(plant, dt_s=sim_dt_s, disturbance=dist)
    act = airframe.actuator  # the controller converts f to commands with its nominal map
    counts: Counter[str] = Counter()
    rows, att_err, thrusts, tilt = [], [], [], []
    for _ in range(int(round(duration_s / dt)) + 1):
        state = vehicle.state()
        sp: Setpoint = traj.setpoint(state.t_s)
        out = ctl.step(state, sp)
        counts[out.allocation.status.value] += 1
        rows.append(
            (state.t_s, out.position.rt, out.position.vt, out.position.Fbar_G, out.position.Sp)
        )
        att_err.append(out.attitude.p)
        thrusts.append(out.f)
        q = state.q_GB  # (q0, q1, q2, q3): cos(tilt) = R33 = 1 - 2 (q1^2 + q2^2)
        tilt.append(math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (q[1] ** 2 + q[2] ** 2)))))
        vehicle.advance([act.command_for_thrust(f) for f in out.f], dt)
    extra = {
        "attitude_error": np.array(att_err),
        "thrust": np.array(thrusts),
        "tilt_rad": np.array(tilt),  # angle of z_B from z_G [rad]
    }
    return _result("flight", law, seed, POSITION_BAND, rows, extra, dict(counts))
