"""Typed configuration: airframes and controller gains.

Plain frozen dataclasses, built once by :mod:`mavctl.params` from the files in ``params/``
and validated there. Nothing in here reads files.

Frames (the paper's): G is the ground frame with z up; B is the body frame at the centre of
mass, x forward, y left, z up (FLU).

Symbols (the paper's, Section II and III):
    m     mass [kg]                       J     diag inertia J_B = Ja + nr Jr [kg m^2]
    a_i   rotor i position in B [m]       kf    thrust coefficient (9)
    ktau  reaction-torque coefficient (10) k = ktau / kf [m]
    kw    motor DC gain (13)              Tw    motor time constant (13) [s]
    L1..L4  Lambda_1..Lambda_4 (28), (53)  G1..G4  Gamma_1..Gamma_4 exponents
    C1..C4  reaching-law gains (32), (54)  rho_T, rho_F  disturbance bounds (3), (8)
    delta   chattering attenuation (46)
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from enum import StrEnum

Vec3 = tuple[float, float, float]


class ActuatorModel(StrEnum):
    """How a rotor's command maps to thrust.

    SPEED:   command is a rotor speed w [rad/s]; f = kf w^2, tau = ktau w^2 (9)-(10).
    VOLTAGE: command is a motor voltage V [V]; f = kf V, tau = ktau V (Quanser rig, Table II).
    """

    SPEED = "speed"
    VOLTAGE = "voltage"


@dataclass(frozen=True)
class Rotor:
    """One fixed rotor.

    position_B_m: a_i, rotor hub position in B (FLU) [m].
    spin: +1 if the rotor turns counter-clockwise seen from above (angular velocity along
        +z_B), -1 if clockwise. The paper's numbering has rotor 1 clockwise and alternates,
        i.e. spin_i = (-1)^i, so the reaction torque on the airframe is -spin_i k f_i e3 (16).
    """

    position_B_m: Vec3
    spin: int


@dataclass(frozen=True)
class Actuator:
    """Rotor and motor parameters shared by all rotors (identical rotors, Section II-A).

    model: command -> thrust map (see ActuatorModel).
    kf: thrust coefficient, N/(rad/s)^2 for SPEED, N/V for VOLTAGE.
    ktau: reaction torque coefficient, N m/(rad/s)^2 for SPEED, N m/V for VOLTAGE.
    kw: motor DC gain (13) [-].
    Tw_s: motor time constant (13) [s].
    Jr_kg_m2: rotor inertia about its axis (4) [kg m^2] (simulator only, Assumption 1.3).
    f_min_N, f_max_N: thrust range (11) [N].
    df_max_N_per_s: thrust rate bound (12) [N/s]; the per-update bound is this times the
        allocation period.
    u_max: largest command the driver accepts (rad/s for SPEED, V for VOLTAGE); the
        normalised command 0..1 used on the MAVLink link is u / u_max.
    """

    model: ActuatorModel
    kf: float
    ktau: float
    kw: float
    Tw_s: float
    Jr_kg_m2: float
    f_min_N: float
    f_max_N: float
    df_max_N_per_s: float
    u_max: float

    @property
    def k(self) -> float:
        """k = ktau / kf, torque-to-thrust ratio [m] (Section II-B)."""
        return self.ktau / self.kf

    def thrust_from_command(self, u: float) -> float:
        """Steady-state thrust [N] for a (steady) rotor state u (rad/s or V)."""
        if self.model is ActuatorModel.SPEED:
            return self.kf * u * u  # (9)
        return self.kf * u

    def command_for_thrust(self, f: float) -> float:
        """Command u (rad/s or V) whose steady state gives thrust f [N] (inverse of (9), (13))."""
        f = max(f, 0.0)
        if self.model is ActuatorModel.SPEED:
            return (f / self.kf) ** 0.5 / self.kw
        return f / self.kf / self.kw

    def control_for_thrust(self, f: float) -> float:
        """Normalised rotor command in [0, 1] (u / u_max) for thrust f [N], as sent on MAVLink."""
        c = self.command_for_thrust(f) / self.u_max
        return 0.0 if c < 0.0 else 1.0 if c > 1.0 else c

    def command_for_control(self, c: float) -> float:
        """Rotor command u (rad/s or V) for a normalised command c (clipped to [0, 1])."""
        c = 0.0 if not c > 0.0 else 1.0 if c > 1.0 else c  # NaN -> 0 (rotor stopped)
        return c * self.u_max


@dataclass(frozen=True)
class Airframe:
    """A multirotor with an even number nr >= 4 of fixed rotors (Section II)."""

    name: str
    mass_kg: float
    inertia_kg_m2: Vec3
    gravity_m_s2: float
    actuator: Actuator
    rotors: tuple[Rotor, ...]
    source: str = ""

    @property
    def nr(self) -> int:
        return len(self.rotors)


@dataclass(frozen=True)
class AttitudeGains:
    """Gains of the attitude law (28), (32), (46); each 3-tuple is a diagonal matrix."""

    L1: Vec3
    L2: Vec3
    G1: Vec3
    G2: Vec3
    C1: Vec3
    C2: Vec3
    rho_T_Nm: float
    delta: float


@dataclass(frozen=True)
class PositionGains:
    """Gains of the position law (53), (54), (46); each 3-tuple is a diagonal matrix."""

    L3: Vec3
    L4: Vec3
    G3: Vec3
    G4: Vec3
    C3: Vec3
    C4: Vec3
    rho_F_N: float
    delta: float


@dataclass(frozen=True)
class Gains:
    """A complete controller tuning plus the loop rates (Assumption 1.1)."""

    name: str
    attitude: AttitudeGains
    position: PositionGains
    attitude_rate_hz: float
    position_rate_hz: float
    source: str = ""

    def as_ntsmc(self) -> Gains:
        """The NTSMC baseline of reference [11]: the same gains with L1 = L3 = 0 (Sec. IV-A)."""
        zero = (0.0, 0.0, 0.0)
        return replace(
            self,
            name=f"{self.name} (NTSMC)",
            attitude=replace(self.attitude, L1=zero),
            position=replace(self.position, L3=zero),
        )
