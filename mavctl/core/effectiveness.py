"""Actuator effectiveness: the matrix Gamma of (17)-(18).

    [F; Tc_B] = Gamma f,   Gamma = [ 1 ... 1 ; e2.a_i ; -e1.a_i ; -spin_i k ]   (18)

The paper numbers the rotors so that spin_i = (-1)^i (rotor 1 clockwise), which makes the
last row [k, -k, k, ...]. Here each rotor carries its own spin, so any layout (including
coaxial pairs at the same a_i, Fig. 1b) is built by the same function.
"""

from __future__ import annotations

import numpy as np

from mavctl.core.config import Airframe


def gamma_matrix(airframe: Airframe) -> np.ndarray:
    """Gamma (18), shape (4, nr): maps rotor thrusts f [N] to [F [N]; Tc_B [N m]] in B (FLU)."""
    k = airframe.actuator.k
    gamma = np.empty((4, airframe.nr))
    for i, rotor in enumerate(airframe.rotors):
        x, y, _z = rotor.position_B_m
        gamma[0, i] = 1.0  # (14) collective thrust
        gamma[1, i] = y  # e2.a_i: roll torque of the thrust, from -[e3 x] a_i f_i (16)
        gamma[2, i] = -x  # -e1.a_i: pitch torque
        gamma[3, i] = -rotor.spin * k  # reaction torque (16), (-1)^{i+1} k for the paper's order
    return gamma
