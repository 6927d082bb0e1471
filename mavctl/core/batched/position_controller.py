"""PC over N vehicles: the position law (54) with (46), as mavctl.core.position_controller.

position_law takes and returns (N, 3) arrays: positions and velocities in G (z up) [m],
[m/s]; m [kg], g [m/s^2] are (N,). position_law_T is the same on component-major (3, N)
arrays (stack.py). Symbols and the + m abar_G feedforward as in the scalar module.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from mavctl.core.batched.stack import PositionGainsN


class PositionOutputN(NamedTuple):
    """Fbar_G [N] force command in G; rt [m], vt [m/s]: (47)-(48); Sp: (53). Each (N, 3)
    from position_law, (3, N) from position_law_T."""

    Fbar_G: np.ndarray
    rt: np.ndarray
    vt: np.ndarray
    Sp: np.ndarray

    @property
    def T(self) -> PositionOutputN:
        """The same arrays transposed (views)."""
        return PositionOutputN(*(x.T for x in self))


def sig(x: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """sig^gamma(x) = |x|^gamma sign(x), elementwise (copysign keeps the scalar's -0.0)."""
    return np.copysign(np.power(np.abs(x), gamma), x)


def position_law_T(
    gains: PositionGainsN, m, g, r_G, v_G, rbar_G, vbar_G, abar_G
) -> PositionOutputN:
    """(54) on component-major arrays: vectors (3, N), m and g (N,)."""
    rt = r_G - rbar_G  # (47)
    vt = v_G - vbar_G  # (48)
    Sp = rt + gains.L3 * sig(rt, gains.G3) + gains.L4 * sig(vt, gains.G4)  # (53)
    k = 1.0 / (np.sqrt(Sp[0] * Sp[0] + Sp[1] * Sp[1] + Sp[2] * Sp[2]) + gains.delta)  # (46)
    c = gains.rho_F_N / m
    Psi = Sp * k
    bracket = (
        gains.C3 * Psi
        + gains.C4 * Sp
        + c * Psi
        + (1.0 + gains.L3G3 * np.power(np.abs(rt), gains.G3m1)) * sig(vt, gains.two_G4) / gains.L4G4
    )
    F = -m * bracket + m * abar_G  # (54) + feedforward
    F[2] += m * g  # the - g e3 inside the bracket of (54)
    return PositionOutputN(F, rt, vt, Sp)


def position_law(
    gains: PositionGainsN,
    m: np.ndarray,
    g: np.ndarray,
    r_G: np.ndarray,
    v_G: np.ndarray,
    rbar_G: np.ndarray,
    vbar_G: np.ndarray,
    abar_G: np.ndarray,
) -> PositionOutputN:
    """Force commands (54) of N vehicles: vectors (N, 3) (or (3,) shared) in and out."""
    vecs = (np.broadcast_to(x, (len(m), 3)).T for x in (r_G, v_G, rbar_G, vbar_G, abar_G))
    return position_law_T(gains, m, g, *vecs).T
