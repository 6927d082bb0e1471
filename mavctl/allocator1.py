"""CA1, control allocator 1 of Fig. 2: force command and heading to attitude command.

    Fbar = |Fbar_G|, nbar_G = Fbar_G / Fbar                   (Section III-A)
    phi = atan2(-n2, n3)      (56)   (atan2 keeps the quadrant when n3 < 0)
    theta = asin(n1)          (57)
    Dbar = Euler 1-2-3 matrix of (phi, theta, psibar)   (58); its third row is nbar_G^T.

The heading psibar is the last rotation of the 1-2-3 sequence, about the commanded body z
axis: for a level command it is the angle from x_G to the body x axis, towards y_G.
A zero force command (free fall asked for) has no direction: CA1 then keeps nbar_G = e3
(level) so the attitude command stays defined; Fbar = 0 still goes to CA2.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavctl.so3 import Mat3, Vec3, euler123_attitude_matrix


@dataclass(frozen=True)
class AttitudeCommand:
    """Fbar [N] thrust magnitude, nbar_G (unit, G), Dbar attitude command, Euler angles [rad]."""

    Fbar: float
    nbar_G: Vec3
    Dbar: Mat3
    phi: float
    theta: float
    psi: float


def allocate_attitude(Fbar_G: Vec3, psibar: float) -> AttitudeCommand:
    """(55)-(58): attitude command Dbar from the force command Fbar_G [N] (G) and heading [rad]."""
    Fbar = math.sqrt(Fbar_G[0] ** 2 + Fbar_G[1] ** 2 + Fbar_G[2] ** 2)
    if Fbar > 1e-9:
        n = (Fbar_G[0] / Fbar, Fbar_G[1] / Fbar, Fbar_G[2] / Fbar)
    else:
        n = (0.0, 0.0, 1.0)
    phi = math.atan2(-n[1], n[2])  # (56)
    theta = math.asin(max(-1.0, min(1.0, n[0])))  # (57)
    return AttitudeCommand(
        Fbar, n, euler123_attitude_matrix(phi, theta, psibar), phi, theta, psibar
    )
