"""The attitude-level output of the hierarchy, for a vehicle whose own autopilot closes the
attitude and rate loops (`mavctl run --vehicle-interface attitude`, issue 14).

Only the top of Fig. 2 runs here: the position controller (54) and CA1 (55)-(58) give the
thrust magnitude Fbar [N] and the attitude command Dbar. The autopilot (PX4 OFFBOARD,
ArduPilot GUIDED_NOGPS) takes, instead of rotor thrusts:

- the attitude command as a quaternion q_GB with R(q_GB)^T = Dbar (D = D^{B/G});
- a body-rate feed-forward Omegabar_B [rad/s] (FLU): the rate of Dbar between two
  position updates, from [Omegabar]x = -dDbar/dt Dbar^T (the paper's kinematics (2)
  written for D), by a backward difference over the position period; 0 at the first
  update and after a reset;
- the collective thrust normalised as the autopilot expects, in [0, 1]:

      thrust = t_hover Fbar / (m g)                                      (a)

  t_hover is the autopilot's normalised hover thrust (PX4 MPC_THR_HOVER, ArduPilot
  MOT_THST_HOVER), read from it over the parameter protocol when it has one; otherwise
  the airframe's m g / (nr f_max), exact for an autopilot whose thrust is linear in its
  normalised output (PX4 THR_MDL_FAC = 0) and whose full output is f_max per rotor. (a)
  is linear through 0: right for a thrust-linear autopilot; for another one, calibrate by
  hovering and setting t_hover to the normalised thrust the autopilot reports then.

Not in the paper (whose CA2 allocates the rotors itself). The attitude law (59)-(65) and
CA2 are replaced by the autopilot's own loops, so the paper's attitude robustness does not
apply to this interface.
"""

from __future__ import annotations

from typing import NamedTuple

from mavctl.core.allocator1 import AttitudeCommand, allocate_attitude
from mavctl.core.config import Airframe, Gains
from mavctl.core.controller import Law, law_blocks
from mavctl.core.position_controller import PositionOutput
from mavctl.core.so3 import Mat3, quat_from_attitude_matrix
from mavctl.core.state import Quat, Setpoint, Vec3, VehicleState


class AttitudeSetpoint(NamedTuple):
    """q_GB: the attitude command (G <- B); Omega_B: rate feed-forward (FLU) [rad/s];
    thrust: normalised collective thrust in [0, 1]; Fbar [N] and the blocks' outputs."""

    q_GB: Quat
    Omega_B: Vec3
    thrust: float
    Fbar: float
    position: PositionOutput
    attitude_command: AttitudeCommand


def hover_thrust_of(airframe: Airframe) -> float:
    """The airframe's normalised hover thrust m g / (nr f_max) (module docstring, (a))."""
    return airframe.mass_kg * airframe.gravity_m_s2 / (airframe.nr * airframe.actuator.f_max_N)


def normalised_thrust(Fbar_N: float, m: float, g: float, t_hover: float) -> float:
    """(a): t_hover Fbar / (m g), clipped to [0, 1]."""
    t = t_hover * Fbar_N / (m * g)
    return 0.0 if not t > 0.0 else 1.0 if t > 1.0 else t


def rate_feed_forward(D_prev: Mat3, D: Mat3, dt_s: float) -> Vec3:
    """Omegabar_B [rad/s] from two attitude commands dt_s [s] apart: the vee of the skew
    part of -(D - D_prev) D^T / dt (kinematics (2) for D = D^{B/G})."""
    # W = -(D - D_prev) D^T / dt = (D_prev D^T - I) / dt; only its skew part is a rate
    P = [[sum(D_prev[i][k] * D[j][k] for k in range(3)) for j in range(3)] for i in range(3)]
    W = [[(P[i][j] - (1.0 if i == j else 0.0)) / dt_s for j in range(3)] for i in range(3)]
    return (
        0.5 * (W[2][1] - W[1][2]),
        0.5 * (W[0][2] - W[2][0]),
        0.5 * (W[1][0] - W[0][1]),
    )


class AttitudeSetpointLaw:
    """PC (54) + CA1 (55)-(58) at the position rate, with (a) and the rate feed-forward.

    `step(state, setpoint)` once per position period (1 / gains.position_rate_hz);
    `t_hover` may be changed when the autopilot reports its hover thrust. law: whose PC
    block runs (mavctl.core.controller.LAW_BLOCKS; a baseline's PC replaces (54))."""

    def __init__(
        self,
        airframe: Airframe,
        gains: Gains,
        t_hover: float | None = None,
        law: Law | str = Law.FNTSMC,
    ) -> None:
        self.gains = gains
        self.blocks = law_blocks(law, airframe, gains)
        self.m = airframe.mass_kg
        self.g = airframe.gravity_m_s2
        self.period_s = 1.0 / gains.position_rate_hz
        self.t_hover = hover_thrust_of(airframe) if t_hover is None else t_hover
        self.reset()

    def reset(self) -> None:
        self._D_prev: Mat3 | None = None
        self.blocks.reset()

    def step(self, state: VehicleState, setpoint: Setpoint) -> AttitudeSetpoint:
        pos = self.blocks.position(
            state.r_G, state.v_G, setpoint.r_G, setpoint.v_G, setpoint.a_G, self.period_s
        )  # (54), or a baseline's PC
        cmd = allocate_attitude(pos.Fbar_G, setpoint.psi_rad)  # (55)-(58)
        D = cmd.Dbar
        w = (0.0, 0.0, 0.0)
        if self._D_prev is not None:
            w = rate_feed_forward(self._D_prev, D, self.period_s)
        self._D_prev = D
        thrust = normalised_thrust(cmd.Fbar, self.m, self.g, self.t_hover)
        q_GB = quat_from_attitude_matrix(D)  # D = R(q_GB)^T
        return AttitudeSetpoint(q_GB, w, thrust, cmd.Fbar, pos, cmd)
