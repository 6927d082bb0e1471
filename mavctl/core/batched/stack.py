"""Per-vehicle gains and airframe constants stacked into arrays over the batch.

Internally the batched blocks are component-major: a 3-vector of N vehicles is a (3, N)
array, a matrix (3, 3, N), so that every numpy operation runs along the N axis (an (N, 3)
array broadcast against (N, 1) runs numpy's inner loop over 3 elements, ten times slower).
Their public functions take and return the (N, ...) arrays of the issue; they are
transposed views of the same memory.

    PositionGainsN, AttitudeGainsN: the fields of PositionGains / AttitudeGains, each
    diagonal gain as a (3, N) array, rho and delta as (N,) arrays (units as in config),
    plus the products the laws use (L*G, G - 1, 2 - G), computed once.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from mavctl.core.config import Airframe, AttitudeGains, PositionGains


class PositionGainsN(NamedTuple):
    """PositionGains of N vehicles: L3..C4 (3, N); rho_F_N [N], delta [m]: (N,)."""

    L3: np.ndarray
    L4: np.ndarray
    G3: np.ndarray
    G4: np.ndarray
    C3: np.ndarray
    C4: np.ndarray
    rho_F_N: np.ndarray
    delta: np.ndarray
    L3G3: np.ndarray  # L3 G3
    G3m1: np.ndarray  # G3 - 1
    two_G4: np.ndarray  # 2 - G4
    L4G4: np.ndarray  # L4 G4


class AttitudeGainsN(NamedTuple):
    """AttitudeGains of N vehicles: L1..C2 (3, N); rho_T_Nm [N m], delta [-]: (N,)."""

    L1: np.ndarray
    L2: np.ndarray
    G1: np.ndarray
    G2: np.ndarray
    C1: np.ndarray
    C2: np.ndarray
    rho_T_Nm: np.ndarray
    delta: np.ndarray
    L1G1: np.ndarray
    G1m1: np.ndarray
    two_G2: np.ndarray
    L2G2: np.ndarray


def _columns(items: Sequence, fields: Sequence[str]) -> list[np.ndarray]:
    return [np.array([getattr(x, f) for x in items], dtype=float).T.copy() for f in fields]


def stack_position_gains(gains: Sequence[PositionGains]) -> PositionGainsN:
    """The N vehicles' position gains as component-major arrays."""
    L3, L4, G3, G4, C3, C4, rho, delta = _columns(gains, PositionGainsN._fields[:8])
    return PositionGainsN(L3, L4, G3, G4, C3, C4, rho, delta, L3 * G3, G3 - 1.0, 2.0 - G4, L4 * G4)


def stack_attitude_gains(gains: Sequence[AttitudeGains]) -> AttitudeGainsN:
    """The N vehicles' attitude gains as component-major arrays."""
    L1, L2, G1, G2, C1, C2, rho, delta = _columns(gains, AttitudeGainsN._fields[:8])
    return AttitudeGainsN(L1, L2, G1, G2, C1, C2, rho, delta, L1 * G1, G1 - 1.0, 2.0 - G2, L2 * G2)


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
