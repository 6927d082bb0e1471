"""PC over N vehicles: the position law (54) with (46), as mavctl.core.position_controller.

Arrays have a leading N axis: positions and velocities (N, 3) in G (z up) [m], [m/s];
m [kg], g [m/s^2] (N,). Symbols and the + m abar_G feedforward as in the scalar module.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from mavctl.core.batched.stack import PositionGainsN


class PositionOutputN(NamedTuple):
    """Fbar_G (N, 3) [N] force command in G; rt [m], vt [m/s]: (47)-(48); Sp: (53)."""

    Fbar_G: np.ndarray
    rt: np.ndarray
    vt: np.ndarray
    Sp: np.ndarray


def sig(x: np.ndarray, gamma: np.ndarray) -> np.ndarray:
    """sig^gamma(x) = |x|^gamma sign(x), elementwise (copysign keeps the scalar's -0.0)."""
    return np.copysign(np.power(np.abs(x), gamma), x)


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
    """Force commands (54) of N vehicles (shapes in the module docstring)."""
    L3, L4, G3, G4 = gains.L3, gains.L4, gains.G3, gains.G4
    rt = r_G - rbar_G  # (47)
    vt = v_G - vbar_G  # (48)
    Sp = rt + L3 * sig(rt, G3) + L4 * sig(vt, G4)  # (53)
    s0, s1, s2 = Sp[:, 0], Sp[:, 1], Sp[:, 2]
    k = 1.0 / (np.sqrt(s0 * s0 + s1 * s1 + s2 * s2) + gains.delta)  # (46)
    c = (gains.rho_F_N / m)[:, None]
    Psi = Sp * k[:, None]
    bracket = (
        gains.C3 * Psi
        + gains.C4 * Sp
        + c * Psi
        + (1.0 + L3 * G3 * np.power(np.abs(rt), G3 - 1.0)) * sig(vt, 2.0 - G4) / (L4 * G4)
    )
    mm = m[:, None]
    F = -mm * bracket + mm * abar_G  # (54) + feedforward
    F[:, 2] += m * g  # the - g e3 inside the bracket of (54)
    return PositionOutputN(F, rt, vt, Sp)
