"""The flight control system of Fig. 2 over N vehicles: PC -> CA1 -> AC -> CA2, two rates.

The batched twin of mavctl.core.controller.FlightController: one FNTSMC or NTSMC law per
vehicle (NTSMC = gains.as_ntsmc(), L1 = L3 = 0), each with its own airframe (one geometry
class) and gains; the loop rates are the batch's (every vehicle's gains must give the same
attitude and position rates). The position loop runs every `ratio` steps for the whole
batch, the attitude loop on every step; between position updates Fbar and Dbar are held.
A non-finite setpoint is rejected per vehicle (its last valid one is kept; before any, its
own position), as the scalar controller does. Not batched (scalar-only): the reference
governor, declared rotor failures and the baseline laws (px4, se3: ValueError).

Arrays have a leading N axis: r_G, v_G (N, 3) [m], [m/s] in G; q_GB (N, 4); Omega_B
(N, 3) [rad/s] in B; the setpoint rbar_G, vbar_G, abar_G (N, 3) or (3,) (shared) and
psibar (N,) or a float [rad].
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from mavctl.core.batched.allocator1 import AttitudeCommandN, allocate_attitude_T
from mavctl.core.batched.allocator2 import AllocationResultN, BatchedThrustAllocator
from mavctl.core.batched.attitude_controller import (
    AttitudeOutputN,
    attitude_law_T,
    attitude_matrix_T,
)
from mavctl.core.batched.position_controller import PositionOutputN, position_law_T
from mavctl.core.batched.stack import stack_attitude_gains, stack_position_gains
from mavctl.core.config import Airframe, Gains
from mavctl.core.controller import Law

_ZERO3 = np.zeros(3)
_ZERO3.flags.writeable = False


class ControlOutputN(NamedTuple):
    """One batched step: rotor thrusts f (N, nr) [N] plus each block's diagnostics, as
    (N, ...) arrays (views of the blocks' component-major arrays; attitude_command.Dbar
    is (3, 3, N))."""

    f: np.ndarray
    position: PositionOutputN
    attitude_command: AttitudeCommandN
    attitude: AttitudeOutputN
    allocation: AllocationResultN
    position_updated: bool
    setpoint_rejected: np.ndarray  # (N,) bool


class BatchedFlightController:
    """The whole hierarchy for N vehicles; call `step` once per attitude period."""

    def __init__(
        self,
        airframes: Sequence[Airframe],
        gains: Sequence[Gains],
        laws: Sequence[Law | str],
    ) -> None:
        if not len(airframes) == len(gains) == len(laws):
            raise ValueError("airframes, gains and laws must have one entry per vehicle")
        self.laws = [Law(x) for x in laws]
        other = sorted({x.value for x in self.laws} - {Law.FNTSMC.value, Law.NTSMC.value})
        if other:  # the baselines' blocks (px4, se3) are scalar-only
            raise ValueError(f"the batched engine flies fntsmc and ntsmc only (got {other})")
        self.gains = [
            g.as_ntsmc() if x is Law.NTSMC else g for g, x in zip(gains, self.laws, strict=True)
        ]
        rates = {(g.attitude_rate_hz, g.position_rate_hz) for g in gains}
        if len(rates) != 1:
            raise ValueError(f"a batch shares its loop rates (got {sorted(rates)})")
        att_hz, pos_hz = rates.pop()
        self.N = len(airframes)
        self.airframes = list(airframes)
        self.position_gains = stack_position_gains([g.position for g in self.gains])
        self.attitude_gains = stack_attitude_gains([g.attitude for g in self.gains])
        self.m = np.array([a.mass_kg for a in airframes], dtype=float)
        self.g = np.array([a.gravity_m_s2 for a in airframes], dtype=float)
        self.J = np.array([a.inertia_kg_m2 for a in airframes], dtype=float).T.copy()  # (3, N)
        self.attitude_period_s = 1.0 / att_hz
        self.ratio = max(1, round(att_hz / pos_hz))
        self.allocator = BatchedThrustAllocator(airframes, self.attitude_period_s)
        self.reset()

    def reset(self) -> None:
        """Restart both loops: the next step runs the position loop; CA2 forgets f^-."""
        self._count = 0
        self._pos: PositionOutputN | None = None
        self._cmd: AttitudeCommandN | None = None
        self._sp: tuple[np.ndarray, ...] | None = None
        self.allocator.reset()

    def _setpoint(self, r_G, rbar_G, vbar_G, abar_G, psibar) -> tuple[np.ndarray, np.ndarray]:
        """The setpoint each vehicle flies (10, N) and where a new one was rejected;
        r_G (3, N), the others (3, N) or (3,) and psibar (N,) or a float."""
        N = self.N
        sp = np.empty((10, N))
        sp[0:3] = np.reshape(rbar_G, (3, -1))
        sp[3:6] = np.reshape(vbar_G, (3, -1))
        sp[6:9] = np.reshape(abar_G, (3, -1))
        sp[9] = psibar
        ok = np.isfinite(sp.sum(axis=0))
        if ok.all():
            self._sp = sp
            return sp, ~ok
        if self._sp is None:  # nothing valid yet: hold where we are
            self._sp = np.zeros((10, N))
            self._sp[0:3] = r_G
        self._sp = np.where(ok, sp, self._sp)
        return self._sp, ~ok

    def step(
        self,
        r_G: np.ndarray,
        v_G: np.ndarray,
        q_GB: np.ndarray,
        Omega_B: np.ndarray,
        rbar_G: np.ndarray,
        vbar_G: np.ndarray = _ZERO3,
        abar_G: np.ndarray = _ZERO3,
        psibar: np.ndarray | float = 0.0,
    ) -> ControlOutputN:
        """One step with the state as (N, 3) / (N, 4) arrays and the setpoint (N, 3) or
        (3,) shared, psibar (N,) or a float."""
        sp = [np.asarray(x, dtype=float) for x in (rbar_G, vbar_G, abar_G)]
        sp = [x.T if x.ndim == 2 else x for x in sp]
        return self.step_T(r_G.T, v_G.T, q_GB.T, Omega_B.T, *sp, psibar)

    def step_T(self, r_G, v_G, q_GB, Omega_B, rbar_G, vbar_G, abar_G, psibar) -> ControlOutputN:
        """step on component-major arrays: r_G, v_G, Omega_B (3, N), q_GB (4, N); the
        setpoint vectors (3, N) or (3,)."""
        run_position = self._count % self.ratio == 0 or self._pos is None
        self._count += 1
        rejected = np.zeros(self.N, dtype=bool)
        if run_position:  # only the position loop reads the setpoint
            sp, rejected = self._setpoint(r_G, rbar_G, vbar_G, abar_G, psibar)
            self._pos = position_law_T(
                self.position_gains, self.m, self.g, r_G, v_G, sp[0:3], sp[3:6], sp[6:9]
            )
            self._cmd = allocate_attitude_T(self._pos.Fbar_G, sp[9])
        cmd = self._cmd
        att = attitude_law_T(
            self.attitude_gains, self.J, attitude_matrix_T(q_GB), cmd.Dbar, Omega_B
        )
        f, status = self.allocator.allocate_T(cmd.Fbar, att.Tbar_B)
        alloc = AllocationResultN(f.T, self.allocator.achieved_T(f).T, status)
        cmd_N = AttitudeCommandN(cmd.Fbar, cmd.nbar_G.T, cmd.Dbar, cmd.psi)
        return ControlOutputN(f.T, self._pos.T, cmd_N, att.T, alloc, run_position, rejected)
