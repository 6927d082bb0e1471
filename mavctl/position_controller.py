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

import math
from dataclasses import dataclass

from mavctl.config import PositionGains
from mavctl.so3 import Vec3, dot, sig


@dataclass(frozen=True)
class PositionOutput:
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
    s3 = sig(rt, G3)
    s4 = sig(vt, G4)
    Sp = tuple(rt[i] + L3[i] * s3[i] + L4[i] * s4[i] for i in range(3))  # (53)
    k = 1.0 / (math.sqrt(dot(Sp, Sp)) + gains.delta)  # (46)
    rho_over_m = gains.rho_F_N / m
    F = []
    for i in range(3):
        Psi = Sp[i] * k
        tail = (
            (1.0 + L3[i] * G3[i] * abs(rt[i]) ** (G3[i] - 1.0))
            * math.copysign(abs(vt[i]) ** (2.0 - G4[i]), vt[i])
            / (L4[i] * G4[i])
        )
        bracket = C3[i] * Psi + C4[i] * Sp[i] + rho_over_m * Psi + tail
        if i == 2:
            bracket -= g  # - g e3
        F.append(-m * bracket + m * abar_G[i])  # (54) + feedforward
    return PositionOutput(Fbar_G=(F[0], F[1], F[2]), rt=rt, vt=vt, Sp=Sp)
