"""CA1 over N vehicles: (55)-(58), as mavctl.core.allocator1.allocate_attitude.

allocate_attitude: Fbar_G (N, 3) [N] in G and psibar (N,) [rad] in; Fbar (N,), nbar_G
(N, 3) and Dbar (N, 3, 3) out. allocate_attitude_T: Fbar_G (3, N) in, nbar_G (3, N) and
Dbar (3, 3, N) out (component-major, stack.py). A zero force command keeps nbar_G = e3
(level), a horizontal one along x_G takes phi = 0, both as the scalar block.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np


class AttitudeCommandN(NamedTuple):
    """Fbar (N,) [N], nbar_G unit in G, Dbar attitude command, psi (N,) [rad]."""

    Fbar: np.ndarray
    nbar_G: np.ndarray
    Dbar: np.ndarray
    psi: np.ndarray


def allocate_attitude_T(Fbar_G: np.ndarray, psibar: np.ndarray) -> AttitudeCommandN:
    """(55)-(58) on component-major arrays (sines and cosines from nbar_G, as the scalar)."""
    n1, n2, n3 = Fbar_G[0], Fbar_G[1], Fbar_G[2]
    Fbar = np.sqrt(n1 * n1 + n2 * n2 + n3 * n3)
    ok = Fbar > 1e-9
    with np.errstate(divide="ignore", invalid="ignore"):
        n1 = np.where(ok, n1 / Fbar, 0.0)
        n2 = np.where(ok, n2 / Fbar, 0.0)
        n3 = np.where(ok, n3 / Fbar, 1.0)
        sth = n1  # (57)
        cth = np.sqrt(n2 * n2 + n3 * n3)
        tilted = cth > 1e-12
        sph = np.where(tilted, -n2 / cth, 0.0)  # (56)
        cph = np.where(tilted, n3 / cth, 1.0)
    psibar = np.broadcast_to(psibar, Fbar.shape)
    sps, cps = np.sin(psibar), np.cos(psibar)
    Dbar = np.empty((3, 3, len(Fbar)))  # (58)
    Dbar[0, 0] = cps * cth
    Dbar[0, 1] = cps * sth * sph + sps * cph
    Dbar[0, 2] = -cps * sth * cph + sps * sph
    Dbar[1, 0] = -sps * cth
    Dbar[1, 1] = -sps * sth * sph + cps * cph
    Dbar[1, 2] = sps * sth * cph + cps * sph
    Dbar[2, 0] = sth
    Dbar[2, 1] = -cth * sph
    Dbar[2, 2] = cth * cph
    return AttitudeCommandN(Fbar, np.stack([n1, n2, n3]), Dbar, psibar)


def allocate_attitude(Fbar_G: np.ndarray, psibar: np.ndarray) -> AttitudeCommandN:
    """(55)-(58) for N vehicles: Fbar_G (N, 3); Dbar (N, 3, 3)."""
    cmd = allocate_attitude_T(np.asarray(Fbar_G, dtype=float).T, psibar)
    return AttitudeCommandN(cmd.Fbar, cmd.nbar_G.T, cmd.Dbar.transpose(2, 0, 1), cmd.psi)
