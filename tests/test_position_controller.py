"""PC, the position law (53)-(54) with (46), against the equations written literally.

The gains files all have G4 = 1.5 (where 2 - G4 = G4 - 1, so swapped exponents agree) and
G3 = 1.01 (where a dropped G3 factor changes little), so the oracle draws its own gains:
G3 and G4 away from those values, and a non-zero command acceleration abar_G.
"""

import math

import numpy as np
import pytest

from mavctl.core.config import PositionGains
from mavctl.core.position_controller import position_law

E3 = np.array([0.0, 0.0, 1.0])


def sig(x: np.ndarray, g: np.ndarray) -> np.ndarray:
    """sig^G(x) = [sign(x_i) |x_i|^g_i]_i (EQUATIONS.md notation)."""
    return np.sign(x) * np.abs(x) ** g


def law_54_literal(gains: PositionGains, m, g, r, v, rbar, vbar, abar) -> tuple[np.ndarray, ...]:
    """(47), (48), (53), (46), (54) as matrices, plus the documented feedforward + m abar_G."""
    L3, L4 = np.diag(gains.L3), np.diag(gains.L4)
    G3, G4 = np.diag(gains.G3), np.diag(gains.G4)
    C3, C4 = np.diag(gains.C3), np.diag(gains.C4)
    I = np.eye(3)
    rt = np.asarray(r) - np.asarray(rbar)  # (47)
    vt = np.asarray(v) - np.asarray(vbar)  # (48)
    Sp = rt + L3 @ sig(rt, np.diag(G3)) + L4 @ sig(vt, np.diag(G4))  # (53)
    Psi = Sp / (np.linalg.norm(Sp) + gains.delta)  # (46)
    abs_rt_G3_minus_I = np.diag(np.abs(rt) ** np.diag(G3 - I))  # diag(|rt|^{G3 - I})
    bracket = (
        C3 @ Psi
        + C4 @ Sp
        + (1.0 / m) * Psi * gains.rho_F_N
        - g * E3
        + np.linalg.inv(L4)
        @ np.linalg.inv(G4)
        @ (I + L3 @ G3 @ abs_rt_G3_minus_I)
        @ sig(vt, np.diag(2.0 * I - G4))
    )
    Fbar_G = -m * bracket + m * np.asarray(abar)  # (54) + feedforward of abar_G
    return Fbar_G, rt, vt, Sp


def random_gains(rng: np.random.Generator) -> PositionGains:
    """Random gains in the paper's ranges, G4 away from 1.5 and G3 well above 1.01."""
    G4 = np.where(rng.random(3) < 0.5, rng.uniform(1.1, 1.4, 3), rng.uniform(1.6, 1.9, 3))
    return PositionGains(
        L3=tuple(rng.uniform(0.3, 3.0, 3)),
        L4=tuple(rng.uniform(0.3, 3.0, 3)),
        G3=tuple(rng.uniform(1.2, 2.0, 3)),
        G4=tuple(G4),
        C3=tuple(rng.uniform(0.1, 3.0, 3)),
        C4=tuple(rng.uniform(0.1, 3.0, 3)),
        rho_F_N=float(rng.uniform(0.0, 2.0)),
        delta=float(rng.uniform(0.001, 0.1)),
    )


@pytest.mark.parametrize("seed", range(20))
def test_law_equals_equation_54(seed):
    rng = np.random.default_rng(seed)
    gains = random_gains(rng)
    assert min(abs(x - 1.5) for x in gains.G4) >= 0.1 and min(gains.G3) >= 1.2
    m, g = float(rng.uniform(0.3, 3.0)), 9.81
    r, rbar = rng.normal(size=3) * 2.0, rng.normal(size=3) * 2.0
    v, vbar = rng.normal(size=3) * 1.5, rng.normal(size=3) * 1.5
    abar = rng.normal(size=3)
    assert np.min(np.abs(abar)) > 0.0
    out = position_law(gains, m, g, tuple(r), tuple(v), tuple(rbar), tuple(vbar), tuple(abar))
    F, rt, vt, Sp = law_54_literal(gains, m, g, r, v, rbar, vbar, abar)
    np.testing.assert_allclose(out.rt, rt, rtol=0, atol=1e-15)
    np.testing.assert_allclose(out.vt, vt, rtol=0, atol=1e-15)
    np.testing.assert_allclose(out.Sp, Sp, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out.Fbar_G, F, rtol=1e-10, atol=1e-10)


def test_on_target_at_rest_the_command_is_the_weight_plus_feedforward():
    """rt = vt = 0: Sp = 0 and (54) leaves m g e3 (hover) + m abar_G."""
    gains = random_gains(np.random.default_rng(1))
    out = position_law(gains, 0.7, 9.81, (1.0, 2.0, 3.0), (0.5, 0, 0), (1.0, 2.0, 3.0), (0.5, 0, 0))
    assert out.Fbar_G == pytest.approx((0.0, 0.0, 0.7 * 9.81), abs=1e-12)
    out = position_law(
        gains, 0.7, 9.81, (0, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0), (1.0, -2.0, 0.5)
    )
    assert out.Fbar_G == pytest.approx((0.7, -1.4, 0.7 * (9.81 + 0.5)), abs=1e-12)


def test_force_pushes_back_towards_the_command():
    """Displaced +x at rest: the x force is negative; the z force stays the weight."""
    gains = random_gains(np.random.default_rng(2))
    out = position_law(gains, 1.0, 9.81, (0.5, 0, 0), (0, 0, 0), (0, 0, 0), (0, 0, 0))
    assert out.Fbar_G[0] < 0.0 and out.Fbar_G[1] == 0.0
    assert out.Fbar_G[2] == pytest.approx(9.81, abs=1e-12) and math.isfinite(out.Fbar_G[0])
