"""PC, the position controller of Fig. 2: the multi-input FNTSMC law (54) with (46).

Symbols (Section III-C):
    rt     rtilde = r_G - rbar_G (47) [m]       vt   vtilde = v_G - vbar_G (48) [m/s]
    Sp     sliding variable (53)                 Psi  Sp / (|Sp| + delta) (46)
    Fbar_G force command in G [N] (54)           m, g mass [kg], gravity [m/s^2]
    L3, L4, G3, G4, C3, C4, rho_F, delta: gains (PositionGains).

vbar_G is the command's own velocity (a moving command is not a disturbance when its
derivative is known). The command's acceleration abar_G, when given, is fed forward as
+ m abar_G: the paper folds d(vbar)/dt into Fd (50)-(52); adding it back makes the design
model (52) exact for a moving command and is zero for the paper's steps and for constant-
speed segments. The NTSMC baseline is this law with L3 = 0.
"""

from __future__ import annotations

from math import copysign, sqrt
from typing import NamedTuple

from mavctl.core.config import PositionGains
from mavctl.core.so3 import Vec3


class PositionOutput(NamedTuple):
    """Fbar_G: force command [N] in G. rt [m], vt [m/s]: errors (47)-(48). Sp: (53)."""

    Fbar_G: Vec3
    rt: Vec3
    vt: Vec3
    Sp: Vec3


def position_law(
    gains: PositionGains,
    m: float,
    g: float,
    r_G: Vec3,
    v_G: Vec3,
    rbar_G: Vec3,
    vbar_G: Vec3,
    abar_G: Vec3 = (0.0, 0.0, 0.0),
) -> PositionOutput:
    """Force command (54) for position r_G [m], velocity v_G [m/s] and their commands (G, z up)."""
    L3, L4, G3, G4, C3, C4 = gains.L3, gains.L4, gains.G3, gains.G4, gains.C3, gains.C4
    rt = (r_G[0] - rbar_G[0], r_G[1] - rbar_G[1], r_G[2] - rbar_G[2])  # (47)
    vt = (v_G[0] - vbar_G[0], v_G[1] - vbar_G[1], v_G[2] - vbar_G[2])  # (48)
    Sp = (  # (53)
        rt[0]
        + L3[0] * copysign(abs(rt[0]) ** G3[0], rt[0])
        + L4[0] * copysign(abs(vt[0]) ** G4[0], vt[0]),
        rt[1]
        + L3[1] * copysign(abs(rt[1]) ** G3[1], rt[1])
        + L4[1] * copysign(abs(vt[1]) ** G4[1], vt[1]),
        rt[2]
        + L3[2] * copysign(abs(rt[2]) ** G3[2], rt[2])
        + L4[2] * copysign(abs(vt[2]) ** G4[2], vt[2]),
    )
    k = 1.0 / (sqrt(Sp[0] * Sp[0] + Sp[1] * Sp[1] + Sp[2] * Sp[2]) + gains.delta)  # (46)
    c = gains.rho_F_N / m
    F = [0.0, 0.0, 0.0]
    for i in range(3):
        Psi = Sp[i] * k
        e, de = rt[i], vt[i]
        bracket = (
            C3[i] * Psi
            + C4[i] * Sp[i]
            + c * Psi
            + (1.0 + L3[i] * G3[i] * abs(e) ** (G3[i] - 1.0))
            * copysign(abs(de) ** (2.0 - G4[i]), de)
            / (L4[i] * G4[i])
        )
        F[i] = -m * bracket + m * abar_G[i]  # (54) + feedforward
    F[2] += m * g  # the - g e3 inside the bracket of (54)
    return PositionOutput((F[0], F[1], F[2]), rt, vt, Sp)
