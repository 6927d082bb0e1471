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
from typing import NamedTuple

from mavctl.core.so3 import Mat3, Vec3


class AttitudeCommand(NamedTuple):
    """Fbar [N] thrust magnitude, nbar_G (unit, G), Dbar attitude command, psi heading [rad]."""

    Fbar: float
    nbar_G: Vec3
    Dbar: Mat3
    psi: float

    @property
    def phi(self) -> float:
        """Roll of the 1-2-3 sequence (56) [rad]."""
        return math.atan2(-self.nbar_G[1], self.nbar_G[2])

    @property
    def theta(self) -> float:
        """Pitch of the 1-2-3 sequence (57) [rad]."""
        return math.asin(max(-1.0, min(1.0, self.nbar_G[0])))


def allocate_attitude(Fbar_G: Vec3, psibar: float) -> AttitudeCommand:
    """(55)-(58): attitude command Dbar from the force command Fbar_G [N] (G) and heading [rad].

    (58) needs only the sines and cosines of phi and theta, which (56)-(57) give without
    trigonometry: s_theta = n1, c_theta = sqrt(n2^2 + n3^2) >= 0, s_phi = -n2 / c_theta,
    c_phi = n3 / c_theta (the same as phi = atan2(-n2, n3), theta = asin(n1)).
    """
    n1, n2, n3 = Fbar_G
    Fbar = math.sqrt(n1 * n1 + n2 * n2 + n3 * n3)
    if Fbar > 1e-9:
        n1, n2, n3 = n1 / Fbar, n2 / Fbar, n3 / Fbar
    else:
        n1, n2, n3 = 0.0, 0.0, 1.0
    sth = n1  # (57)
    cth = math.sqrt(n2 * n2 + n3 * n3)
    if cth > 1e-12:
        sph, cph = -n2 / cth, n3 / cth  # (56)
    else:  # thrust horizontal along x_G: phi undefined, take 0
        sph, cph = 0.0, 1.0
    sps, cps = math.sin(psibar), math.cos(psibar)
    Dbar = (  # (58)
        (cps * cth, cps * sth * sph + sps * cph, -cps * sth * cph + sps * sph),
        (-sps * cth, -sps * sth * sph + cps * cph, sps * sth * cph + cps * sph),
        (sth, -cth * sph, cth * cph),
    )
    return AttitudeCommand(Fbar, (n1, n2, n3), Dbar, psibar)
