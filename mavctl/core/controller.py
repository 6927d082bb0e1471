"""The flight control system of Fig. 2: PC -> CA1 -> AC -> CA2, at two rates.

The position loop (PC + CA1) runs every `ratio = attitude_rate / position_rate` calls of
`step`, the attitude loop (AC + CA2) on every call (Assumption 1.1: the attitude loop is
much faster). Between position updates the last Fbar and Dbar are held.

`step` takes the state and the setpoint and returns the rotor thrust commands with the
diagnostics of every block. It never returns a non-finite thrust: a non-finite setpoint is
rejected (the last valid one is kept, flagged in the output), and CA2 holds the previous
thrusts on a non-finite demand (see mavctl.core.allocator2).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from enum import StrEnum
from typing import NamedTuple

from mavctl.core.allocator1 import AttitudeCommand, allocate_attitude
from mavctl.core.allocator2 import AllocationResult, AllocationStatus, ThrustAllocator
from mavctl.core.attitude_controller import AttitudeOutput
from mavctl.core.config import Airframe, Gains
from mavctl.core.law_blocks import LawBlocks, Px4Blocks, Se3Blocks, SmcBlocks
from mavctl.core.position_controller import PositionOutput
from mavctl.core.reference_governor import GovernorSettings, ReferenceGovernor
from mavctl.core.so3 import attitude_matrix, heading_of
from mavctl.core.state import Setpoint, VehicleState


class Law(StrEnum):
    """FNTSMC: the paper's laws. NTSMC: the baseline of [11], the same with L1 = L3 = 0.
    PX4: PX4's multicopter cascade (mavctl.core.px4_cascade). SE3: the geometric controller
    of Lee et al. (2010) (mavctl.core.se3_control). All four share CA1 and CA2."""

    FNTSMC = "fntsmc"
    NTSMC = "ntsmc"
    PX4 = "px4"
    SE3 = "se3"


def _smc(airframe: Airframe, gains: Gains) -> LawBlocks:
    return SmcBlocks(airframe, gains)


def _ntsmc(airframe: Airframe, gains: Gains) -> LawBlocks:
    return SmcBlocks(airframe, gains.as_ntsmc())


LAW_BLOCKS: dict[Law, Callable[[Airframe, Gains], LawBlocks]] = {
    Law.FNTSMC: _smc,
    Law.NTSMC: _ntsmc,
    Law.PX4: Px4Blocks,
    Law.SE3: Se3Blocks,
}
"""Each law's PC and AC blocks (mavctl.core.law_blocks), built for an airframe and a tuning."""


def law_blocks(law: Law | str, airframe: Airframe, gains: Gains) -> LawBlocks:
    """The PC and AC blocks of ``law`` for ``airframe`` and ``gains`` (LAW_BLOCKS)."""
    return LAW_BLOCKS[Law(law)](airframe, gains)


class ControlOutput(NamedTuple):
    """One controller step: rotor thrusts f [N] plus each block's diagnostics."""

    f: tuple[float, ...]
    position: PositionOutput
    attitude_command: AttitudeCommand
    attitude: AttitudeOutput
    allocation: AllocationResult
    position_updated: bool
    setpoint_rejected: bool
    governed: Setpoint | None = None  # the governed setpoint PC flew (None: governor off)


_EXACT = (AllocationStatus.INTERIOR_MIN_NORM, AllocationStatus.OPTIMAL_QP)


def _finite_setpoint(sp: Setpoint) -> bool:
    """True if no component is NaN or inf (a sum of floats is finite only if every term is)."""
    r, v, a = sp.r_G, sp.v_G, sp.a_G
    return math.isfinite(r[0] + r[1] + r[2] + v[0] + v[1] + v[2] + a[0] + a[1] + a[2] + sp.psi_rad)


class FlightController:
    """The whole hierarchy for one airframe and one tuning.

    Call `step(state, setpoint)` once per attitude period (1 / gains.attitude_rate_hz).
    governor: the reference governor of Remark 4 (mavctl.core.reference_governor) between the
    setpoint and PC; None or GovernorSettings(enabled=False) (default): not in the loop.
    law: whose PC and AC blocks run (LAW_BLOCKS); CA1 and CA2 are the same for every law.
    The governor predicts with the paper's PC (54) whatever the law.
    """

    def __init__(
        self,
        airframe: Airframe,
        gains: Gains,
        law: Law | str = Law.FNTSMC,
        governor: GovernorSettings | None = None,
    ) -> None:
        self.law = Law(law)
        self.airframe = airframe
        self.gains = gains.as_ntsmc() if self.law is Law.NTSMC else gains
        self.m = airframe.mass_kg
        self.g = airframe.gravity_m_s2
        self.J = airframe.inertia_kg_m2
        self.attitude_period_s = 1.0 / gains.attitude_rate_hz
        self.ratio = max(1, round(gains.attitude_rate_hz / gains.position_rate_hz))
        self.allocator = ThrustAllocator(airframe, self.attitude_period_s)
        self.blocks = law_blocks(self.law, airframe, gains)  # PC and AC of this law
        self.governor: ReferenceGovernor | None = None
        if governor is not None and governor.enabled:
            self.governor = ReferenceGovernor(
                governor,
                airframe,
                self.gains.position,
                self.ratio * self.attitude_period_s,
                self.attitude_period_s,
            )
        self.reset()

    def reset(self, f_prev: tuple[float, ...] | None = None) -> None:
        """Restart both loops: the next step runs the position loop; CA2 forgets f^-."""
        self._count = 0
        self._pos: PositionOutput | None = None
        self._cmd: AttitudeCommand | None = None
        self._setpoint: Setpoint | None = None
        self._governed: Setpoint | None = None
        self.allocator.reset(f_prev)
        self.blocks.reset()
        if self.governor is not None:
            self.governor.reset()

    def declare_rotor_failure(self, i: int, thrust_N: float) -> None:
        """Rotor i (0-based) gives thrust_N [N] whatever its command: CA2 re-allocates.

        See ThrustAllocator.set_rotor_failed. If the healthy rotors cannot give 4 DOF
        (a quad), CA2 keeps roll/pitch and thrust and drops yaw, and the heading command
        of CA1 (58) follows the vehicle's own heading so the attitude error is pure tilt;
        such a vehicle can only make a best-effort descent (`flight_can_continue`).
        """
        self.allocator.set_rotor_failed(i, thrust_N)

    def clear_rotor_failures(self) -> None:
        self.allocator.clear_failures()

    @property
    def failed_rotors(self) -> dict[int, float]:
        """{rotor index: declared thrust [N]} (declare_rotor_failure)."""
        return self.allocator.failed

    @property
    def flight_can_continue(self) -> bool:
        """False when the declared failures leave fewer than 4 controllable DOF."""
        return not self.allocator.degraded

    @property
    def position_due(self) -> bool:
        """True if the next step runs the position loop (the only one that reads the
        setpoint): a caller may build the setpoint at the position rate only."""
        return self._count % self.ratio == 0 or self._pos is None

    def step(self, state: VehicleState, setpoint: Setpoint) -> ControlOutput:
        rejected = False
        if _finite_setpoint(setpoint):
            self._setpoint = setpoint
        else:
            rejected = True
            if self._setpoint is None:  # nothing valid yet: hold where we are
                self._setpoint = Setpoint(r_G=state.r_G)
        sp = self._setpoint
        run_position = self._count % self.ratio == 0 or self._pos is None
        self._count += 1
        if run_position:
            if self.governor is not None:  # Remark 4: RG between the command and PC
                sp = self._governed = self.governor.update(state, sp)
            self._pos = self.blocks.position(  # PC (54) or a baseline's
                state.r_G, state.v_G, sp.r_G, sp.v_G, sp.a_G, self.ratio * self.attitude_period_s
            )
            self._cmd = allocate_attitude(self._pos.Fbar_G, sp.psi_rad)
        cmd = self._cmd
        if self.allocator.degraded:  # yaw lost (declare_rotor_failure): heading follows
            cmd = allocate_attitude(self._pos.Fbar_G, heading_of(state.q_GB))  # 1-2-3 psi (58)
        D = attitude_matrix(state.q_GB)
        att = self.blocks.attitude(D, cmd.Dbar, state.Omega_B, self.attitude_period_s)  # AC
        thrust = self.blocks.thrust(cmd, D)  # |Fbar_G|, or se3's u1 = Fbar_G . R e3
        if thrust != cmd.Fbar:  # the record says what CA2 was given
            cmd = cmd._replace(Fbar=thrust)
        alloc = self.allocator.allocate(thrust, att.Tbar_B)
        if self.governor is not None:
            self.governor.observe(alloc.status in _EXACT)
        return ControlOutput(
            f=alloc.f,
            position=self._pos,
            attitude_command=cmd,
            attitude=att,
            allocation=alloc,
            position_updated=run_position,
            setpoint_rejected=rejected,
            governed=self._governed,
        )
