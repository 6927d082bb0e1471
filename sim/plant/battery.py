"""The simulated battery pack: state of charge, terminal voltage and current under the
rotors' electrical load (pure: no I/O, no clock; ``step`` takes dt).

Symbols                                                        code
    S            series cells [-]                              pack.cells
    C            rated charge [A s] (capacity_mAh * 3.6)       capacity_As
    R            pack series resistance [ohm]                  pack.internal_resistance_ohm
    s            state of charge in [0, 1]                     soc
    E(s)         open-circuit voltage of the pack [V]          ocv_V(pack, s)
    P            electrical load [W]                           power_W
    V, I         terminal voltage [V], current [A]             voltage_V, current_A
    w_i, tau_i   rotor speed [rad/s], drag torque ktau w_i^2 [N m] (10)
    eta          motor + ESC efficiency (shaft / electrical)   pack.efficiency
    P0           avionics base load [W]                        pack.avionics_W

Equations
    OCV     E(s) = S (v_empty + (v_full - v_empty) g(s)), g the piecewise-linear shape
            OCV_SHAPE (a LiPo cell's resting-voltage curve, normalised: g(0) = 0, g(1) = 1;
            a steep knee below 10 %, a flat middle, a rise to full).
    load    P = sum_i tau_i w_i / eta + P0 = sum_i ktau |w_i|^3 / eta + P0   (SPEED model;
            mechanical power of a rotor = drag torque * speed)
    pack    V = E - I R and P = V I, so R I^2 - E I + P = 0 and the physical root is
            I = (E - sqrt(E^2 - 4 R P)) / (2 R)   (I = P / E when R = 0). A load beyond the
            pack's peak power E^2 / (4 R) draws the peak-power current I = E / (2 R),
            V = E / 2 (the pack cannot deliver more; no brown-out is modelled).
    charge  ds/dt = -I / C, integrated with the current of the step's start (explicit
            Euler, dt of the simulator's step: 1 ms); s is held at 0 once empty (the
            vehicle keeps flying on an empty pack: no cut-off is modelled).
    energy  energy drawn = integral of V I dt = integral of P dt (while P <= peak power).
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from mavctl.core.config import Actuator, ActuatorModel, BatteryPack

__all__ = ["OCV_SHAPE", "Battery", "electrical_power_W", "ocv_V", "terminal"]

# (state of charge, g(s)): a LiPo cell's open-circuit voltage between its empty and full
# voltages, normalised. With v_empty 3.3 V, v_full 4.2 V: 3.53 V at 5 %, 3.64 V at 10 %,
# 3.83 V at 50 %, 4.03 V at 90 %: the shape of published LiPo rest-voltage tables.
OCV_SHAPE: tuple[tuple[float, ...], tuple[float, ...]] = (
    (0.00, 0.05, 0.10, 0.20, 0.40, 0.60, 0.80, 0.90, 1.00),
    (0.00, 0.25, 0.38, 0.46, 0.54, 0.62, 0.74, 0.81, 1.00),
)


def ocv_V(pack: BatteryPack, soc: float) -> float:
    """E(s), the pack's open-circuit voltage [V] at state of charge soc (clipped to [0, 1])."""
    g = float(np.interp(min(max(soc, 0.0), 1.0), *OCV_SHAPE))
    return pack.cells * (pack.cell_empty_V + (pack.cell_full_V - pack.cell_empty_V) * g)


def terminal(E_V: float, R_ohm: float, P_W: float) -> tuple[float, float]:
    """(V [V], I [A]) of a source E behind R delivering P >= 0: V = E - I R, P = V I."""
    P = max(P_W, 0.0)
    if R_ohm <= 0.0:
        return E_V, P / E_V
    disc = E_V * E_V - 4.0 * R_ohm * P
    if disc <= 0.0:  # beyond the peak power E^2 / (4 R): the peak-power point
        current = E_V / (2.0 * R_ohm)
    else:
        current = (E_V - math.sqrt(disc)) / (2.0 * R_ohm)
    return E_V - current * R_ohm, current


def electrical_power_W(
    pack: BatteryPack, actuator: Actuator, rotor_states: Sequence[float]
) -> float:
    """P = sum_i ktau |w_i|^3 / eta + P0 [W] for rotor speeds w_i [rad/s] (SPEED model)."""
    if actuator.model is not ActuatorModel.SPEED:
        raise ValueError("the pack model needs rotor speeds (actuator.model = 'speed')")
    shaft = sum(actuator.ktau * abs(w) ** 3 for w in rotor_states)
    return shaft / pack.efficiency + pack.avionics_W


class Battery:
    """A pack's state: state of charge, last terminal voltage / current, what was drawn.

    soc: the initial state of charge in [0, 1]; capacity_scale: C is the pack's
    capacity times this (> 0; a test drains a small pack in seconds).
    """

    def __init__(self, pack: BatteryPack, soc: float = 1.0, capacity_scale: float = 1.0) -> None:
        if not 0.0 <= soc <= 1.0:
            raise ValueError(f"state of charge must be in [0, 1] (got {soc})")
        if not capacity_scale > 0.0:
            raise ValueError(f"capacity scale must be > 0 (got {capacity_scale})")
        self.pack = pack
        self.capacity_As = pack.capacity_mAh * 3.6 * capacity_scale
        self.soc0 = soc
        self.reset(soc)

    def reset(self, soc: float | None = None) -> None:
        self.soc = self.soc0 if soc is None else soc
        self.power_W = 0.0
        self.voltage_V, self.current_A = ocv_V(self.pack, self.soc), 0.0
        self.charge_drawn_As = 0.0
        self.energy_drawn_J = 0.0

    @property
    def capacity_mAh(self) -> float:
        """C [mAh] (scaled)."""
        return self.capacity_As / 3.6

    def step(self, power_W: float, dt_s: float) -> None:
        """Deliver power_W [W] for dt_s [s] (the current of the step's start, Euler)."""
        E = ocv_V(self.pack, self.soc)
        self.voltage_V, self.current_A = terminal(E, self.pack.internal_resistance_ohm, power_W)
        self.power_W = self.voltage_V * self.current_A
        dq = self.current_A * dt_s
        self.charge_drawn_As += dq
        self.energy_drawn_J += self.power_W * dt_s
        self.soc = max(self.soc - dq / self.capacity_As, 0.0)

    def time_remaining_s(self) -> float:
        """The charge left at the present current [s] (inf without a load)."""
        if self.current_A <= 0.0:
            return math.inf
        return self.soc * self.capacity_As / self.current_A
