"""Per-vehicle gains and airframe constants stacked into arrays with a leading N axis.

    PositionGainsN, AttitudeGainsN: the fields of PositionGains / AttitudeGains, each
    diagonal gain as an (N, 3) array, rho and delta as (N,) arrays (units as in config).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from mavctl.core.config import Airframe, AttitudeGains, PositionGains


class PositionGainsN(NamedTuple):
    """PositionGains of N vehicles: L3..C4 (N, 3); rho_F_N [N], delta [m]: (N,)."""

    L3: np.ndarray
    L4: np.ndarray
    G3: np.ndarray
    G4: np.ndarray
    C3: np.ndarray
    C4: np.ndarray
    rho_F_N: np.ndarray
    delta: np.ndarray


class AttitudeGainsN(NamedTuple):
    """AttitudeGains of N vehicles: L1..C2 (N, 3); rho_T_Nm [N m], delta [-]: (N,)."""

    L1: np.ndarray
    L2: np.ndarray
    G1: np.ndarray
    G2: np.ndarray
    C1: np.ndarray
    C2: np.ndarray
    rho_T_Nm: np.ndarray
    delta: np.ndarray


def _stack(cls, items: Sequence, fields: tuple[str, ...]):
    return cls(*(np.array([getattr(x, f) for x in items], dtype=float) for f in fields))


def stack_position_gains(gains: Sequence[PositionGains]) -> PositionGainsN:
    """The N vehicles' position gains as arrays (one row per vehicle)."""
    return _stack(PositionGainsN, gains, PositionGainsN._fields)


def stack_attitude_gains(gains: Sequence[AttitudeGains]) -> AttitudeGainsN:
    """The N vehicles' attitude gains as arrays (one row per vehicle)."""
    return _stack(AttitudeGainsN, gains, AttitudeGainsN._fields)


def same_geometry_class(airframes: Sequence[Airframe]) -> int:
    """nr of the batch; ValueError unless every airframe has the same nr, actuator model
    and rotor spins (the structure of Gamma (18) and of the plant's rotor sums)."""
    if not airframes:
        raise ValueError("a batch needs at least one airframe")
    a0 = airframes[0]
    spins = tuple(r.spin for r in a0.rotors)
    for a in airframes[1:]:
        if a.nr != a0.nr or a.actuator.model != a0.actuator.model:
            raise ValueError(f"airframe {a.name!r} is not in the geometry class of {a0.name!r}")
        if tuple(r.spin for r in a.rotors) != spins:
            raise ValueError(f"airframe {a.name!r} spins its rotors unlike {a0.name!r}")
    return a0.nr
