"""Typed configuration: airframes and controller gains.

Plain frozen dataclasses, built once by :mod:`mavctl.model.loader` from the files in ``params/``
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

import math
from dataclasses import dataclass, field, replace
from enum import StrEnum

Vec2 = tuple[float, float]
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
        return 0.0 if not c > 0.0 else 1.0 if c > 1.0 else c  # NaN -> 0

    def command_for_control(self, c: float) -> float:
        """Rotor command u (rad/s or V) for a normalised command c (clipped to [0, 1])."""
        c = 0.0 if not c > 0.0 else 1.0 if c > 1.0 else c  # NaN -> 0 (rotor stopped)
        return c * self.u_max


class RateSource(StrEnum):
    """Where the controller's body rate Omega_B comes from.

    GYRO:     the vehicle measures it (ATTITUDE_QUATERNION rollspeed, pitchspeed, yawspeed);
              if a sample has no rate (NaN fields) it is estimated from the attitude for
              that sample (mavctl.service.rate_estimator), so a missing rate is never used as 0.
    ATTITUDE: there is no rate sensor (an encoder rig): always estimated from the attitude
              by mavctl.service.rate_estimator, whatever the link reports.
    """

    GYRO = "gyro"
    ATTITUDE = "attitude"


@dataclass(frozen=True)
class Sensors:
    """What the vehicle measures, as the controller must treat it (airframe ``[sensors]``).

    rate_source: see RateSource.
    rate_filter_cutoff_hz [Hz], rate_filter_damping [-]: the second-order low-pass of the
        attitude-differentiating rate estimator (mavctl.service.rate_estimator); defaults 20 Hz and
        0.6, Quanser's lab controllers for the 3-DOF Hover.
    """

    rate_source: RateSource = RateSource.GYRO
    rate_filter_cutoff_hz: float = 20.0
    rate_filter_damping: float = 0.6


@dataclass(frozen=True)
class RigParams:
    """The emulated Quanser 3-DOF Hover rig's properties beyond Table II (sim.plant.quanser_rig).

    Loaded from the ``[rig]`` table of an airframe file (mavctl.model.loader); an airframe with a
    rig is emulated by ``mavctl sim`` as the HIL bench. The controller never reads these.
    NONE of these are published by Quanser or the paper: every default below is an
    assumption, chosen as explained per field.

    roll_limit_rad, pitch_limit_rad [rad]: mechanical stops on |phi|, |theta|. Default
        30 deg: a generous travel for a frame of arm l = 0.1969 m on a centre pivot
        (the paper's HIL attitude stays below 5 deg, so the stops only matter for
        open-loop or failed runs); assumed, not measured.
    spring_stiffness_Nm_per_rad (roll, pitch) [N m/rad]: restoring spring k_s towards
        level. Default Jx = Jy = 0.0552, i.e. an undamped natural frequency of exactly
        1 rad/s (0.16 Hz). Justification: at 1 deg the spring torque is
        0.0552 * 0.01745 = 9.6e-4 N m, about the HIL's torque-disturbance bound
        rho_T = 0.001 N m (Sec. IV-B), so the controller's designed robustness is used
        up at about the 1 deg of residual oscillation the paper reports between
        waypoints; the pull is weak (a front-back difference of 0.041 V holds 1 deg).
    spring_damping_Nms_per_rad (roll, pitch) [N m s/rad]: damping c_s of that spring.
        Default 0.0311, so that with the pivot friction below the total roll/pitch
        damping is 0.0331 = 2 * 0.3 * sqrt(k_s J): damping ratio 0.3 (a lightly damped,
        visibly oscillating return to level; damped frequency 0.954 rad/s).
    friction_Nms_per_rad (x, y, z) [N m s/rad]: viscous pivot friction b per body axis.
        Default 0.002 on each: a yaw spin-down time constant Jz / b = 55 s (bearing on a
        slip ring), small against the spring damping on roll/pitch.
    motor_time_constant_s [s]: first-order lag Tw of the motor voltage; None (default)
        uses airframe.actuator.Tw_s (0.05 s in quanser_hover.toml, itself assumed).
    voltage_min_V, voltage_max_V [V]: amplifier saturation of the commands; defaults 0
        and None = airframe.actuator.u_max (24 V, the rig's amplifier range).
    encoder_counts_per_rev [counts/rev]: resolution of the roll/pitch/yaw encoders;
        8192 (quantum 2 pi / 8192 = 0.044 deg).
    glitch_rate_per_s [1/s]: mean rate of contact-bounce glitches *per encoder channel*
        (each 500 Hz sample of a channel glitches with probability rate / 500). Default
        2 /s: occasional, as the paper's "contact bouncing" remark suggests.
    glitch_size_counts [counts]: a glitch adds a uniform non-zero integer in
        [-size, size] to that one sample. Default 20 counts (0.88 deg).
    measurement_rate_hz [Hz]: sample rate of the encoders (and of the HIL's simulated
        position); default 500 Hz.
    """

    roll_limit_rad: float = math.radians(30.0)
    pitch_limit_rad: float = math.radians(30.0)
    spring_stiffness_Nm_per_rad: Vec2 = (0.0552, 0.0552)
    spring_damping_Nms_per_rad: Vec2 = (0.0311, 0.0311)
    friction_Nms_per_rad: Vec3 = (0.002, 0.002, 0.002)
    motor_time_constant_s: float | None = None
    voltage_min_V: float = 0.0
    voltage_max_V: float | None = None
    encoder_counts_per_rev: int = 8192
    glitch_rate_per_s: float = 2.0
    glitch_size_counts: int = 20
    measurement_rate_hz: float = 500.0

    def __post_init__(self) -> None:
        if not (
            0.0 < self.roll_limit_rad < math.pi / 2 and 0.0 < self.pitch_limit_rad < math.pi / 2
        ):
            raise ValueError("roll/pitch limits must be in (0, pi/2) rad")
        if len(self.spring_stiffness_Nm_per_rad) != 2 or len(self.spring_damping_Nms_per_rad) != 2:
            raise ValueError("spring stiffness and damping take (roll, pitch) values")
        if len(self.friction_Nms_per_rad) != 3:
            raise ValueError("friction takes (x, y, z) values")
        values = (
            *self.spring_stiffness_Nm_per_rad,
            *self.spring_damping_Nms_per_rad,
            *self.friction_Nms_per_rad,
        )
        if min(values) < 0.0:
            raise ValueError("spring, damping and friction coefficients must be >= 0")
        if self.motor_time_constant_s is not None and not self.motor_time_constant_s > 0.0:
            raise ValueError("motor_time_constant_s must be > 0")
        if self.voltage_max_V is not None and not self.voltage_max_V > self.voltage_min_V:
            raise ValueError("voltage_max_V must be > voltage_min_V")
        if self.encoder_counts_per_rev < 1 or self.glitch_size_counts < 1:
            raise ValueError("encoder_counts_per_rev and glitch_size_counts must be >= 1")
        if not self.glitch_rate_per_s >= 0.0 or not self.measurement_rate_hz > 0.0:
            raise ValueError("glitch_rate_per_s must be >= 0 and measurement_rate_hz > 0")
        if self.glitch_rate_per_s > self.measurement_rate_hz:
            raise ValueError("glitch_rate_per_s cannot exceed measurement_rate_hz")


@dataclass(frozen=True)
class BatteryPack:
    """The vehicle's battery pack (airframe ``[battery]``), drained by the simulator
    (sim.plant.battery); the controller never reads it (it reads BATTERY_STATUS).

    cells: series cell count S [-]; capacity_mAh: rated charge [mAh];
    internal_resistance_ohm: the whole pack's series resistance R [ohm];
    cell_full_V, cell_empty_V: a cell's open-circuit voltage at 100 % and 0 % state of
        charge [V] (the ends of the OCV curve, sim.plant.battery.OCV_SHAPE);
    efficiency: eta, shaft power / electrical power of motor + ESC [-], in (0, 1];
    avionics_W: the constant base load (flight computer, receiver, sensors) [W].
    """

    cells: int
    capacity_mAh: float
    internal_resistance_ohm: float
    cell_full_V: float
    cell_empty_V: float
    efficiency: float
    avionics_W: float

    def __post_init__(self) -> None:
        if not self.cell_full_V > self.cell_empty_V > 0.0:
            raise ValueError("cell_full_V must be > cell_empty_V > 0")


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
    sensors: Sensors = field(default_factory=Sensors)
    rig: RigParams | None = None  # set: the airframe is the emulated Quanser HIL rig
    battery: BatteryPack | None = None  # None: no pack modelled (the rig: a bench supply)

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
class Px4CascadeGains:
    """PX4's multicopter cascade (the `px4` baseline law, mavctl.core.px4_cascade), by PX4's
    parameter names with PX4's defaults (mc_pos_control, mc_att_control, mc_rate_control).

    Position P [1/s]: MPC_XY_P, MPC_Z_P. Velocity PID (acceleration form, [1/s], [1/s^2], [-]):
    MPC_{XY,Z}_VEL_{P,I,D}_ACC. Velocity limits [m/s] MPC_XY_VEL_MAX, MPC_Z_VEL_MAX_UP/DN.
    MPC_TILTMAX_AIR [deg]. MPC_THR_MIN, MPC_THR_MAX: collective thrust range [-] (1: every
    rotor at f_max). Attitude P [1/s]: MC_ROLL_P, MC_PITCH_P, MC_YAW_P; MC_YAW_WEIGHT [-].
    Rate limits MC_*RATE_MAX [deg/s]. Rate PID (normalised torque per rad/s, per rad, per
    rad/s^2): MC_*RATE_P/I/D, times MC_*RATE_K; integrator limits MC_RR/PR/YR_INT_LIM [-].
    Vectors are (roll, pitch, yaw) = body (x, y, z) axes.
    """

    xy_p: float = 0.95  # MPC_XY_P
    z_p: float = 1.0  # MPC_Z_P
    xy_vel_p: float = 1.8  # MPC_XY_VEL_P_ACC
    xy_vel_i: float = 0.4  # MPC_XY_VEL_I_ACC
    xy_vel_d: float = 0.2  # MPC_XY_VEL_D_ACC
    z_vel_p: float = 4.0  # MPC_Z_VEL_P_ACC
    z_vel_i: float = 2.0  # MPC_Z_VEL_I_ACC
    z_vel_d: float = 0.0  # MPC_Z_VEL_D_ACC
    xy_vel_max_m_s: float = 12.0  # MPC_XY_VEL_MAX
    z_vel_max_up_m_s: float = 3.0  # MPC_Z_VEL_MAX_UP
    z_vel_max_dn_m_s: float = 1.5  # MPC_Z_VEL_MAX_DN
    tilt_max_deg: float = 45.0  # MPC_TILTMAX_AIR
    thr_min: float = 0.12  # MPC_THR_MIN
    thr_max: float = 1.0  # MPC_THR_MAX
    att_p: Vec3 = (6.5, 6.5, 2.8)  # MC_ROLL_P, MC_PITCH_P, MC_YAW_P
    yaw_weight: float = 0.4  # MC_YAW_WEIGHT
    rate_max_deg_s: Vec3 = (220.0, 220.0, 200.0)  # MC_ROLLRATE_MAX, ..PITCH.., ..YAW..
    rate_p: Vec3 = (0.15, 0.15, 0.2)  # MC_ROLLRATE_P, MC_PITCHRATE_P, MC_YAWRATE_P
    rate_i: Vec3 = (0.2, 0.2, 0.1)  # MC_*RATE_I
    rate_d: Vec3 = (0.003, 0.003, 0.0)  # MC_*RATE_D
    rate_k: Vec3 = (1.0, 1.0, 1.0)  # MC_*RATE_K
    int_lim: Vec3 = (0.3, 0.3, 0.3)  # MC_RR_INT_LIM, MC_PR_INT_LIM, MC_YR_INT_LIM


@dataclass(frozen=True)
class Se3Gains:
    """The geometric SE(3) controller (the `se3` baseline law, mavctl.core.se3_control), in
    RotorPy's SE3Control form: gains per unit mass and per unit inertia, so the physical
    gains of an airframe are kx = m kp_pos [N/m], kv = m kd_pos [N s/m], kR = J kp_att
    [N m/rad], kW = J kd_att [N m s/rad]. Each axis is a second-order loop, kp = wn^2,
    kd = 2 zeta wn. Defaults (ours, the flight gains' [se3]): critically damped, position
    wn 2 rad/s (xy), 2.5 (z); attitude 15 (roll, pitch), 5 (yaw). RotorPy 3.0's own
    Crazyflie defaults (kp_pos (6.5, 6.5, 15), kd_pos (4, 4, 9), kp_att 310, kd_att 57) tilt
    the paper's 0.7 kg quad to 74 deg on the flight's step, with 1536 CA2 fallbacks.
    """

    kp_pos: Vec3 = (4.0, 4.0, 6.25)  # wn^2: wn = 2, 2, 2.5 rad/s [1/s^2]
    kd_pos: Vec3 = (4.0, 4.0, 5.0)  # 2 zeta wn, zeta = 1 [1/s]
    kp_att: Vec3 = (225.0, 225.0, 25.0)  # wn^2: wn = 15, 15, 5 rad/s [1/s^2]
    kd_att: Vec3 = (30.0, 30.0, 10.0)  # 2 zeta wn, zeta = 1 [1/s]


@dataclass(frozen=True)
class Gains:
    """A complete controller tuning plus the loop rates (Assumption 1.1).

    px4, se3: the baseline laws' gains (the gains file's [px4] and [se3] tables; defaults
    PX4's and RotorPy's when a file has none)."""

    name: str
    attitude: AttitudeGains
    position: PositionGains
    attitude_rate_hz: float
    position_rate_hz: float
    source: str = ""
    px4: Px4CascadeGains = field(default_factory=Px4CascadeGains)
    se3: Se3Gains = field(default_factory=Se3Gains)

    def as_ntsmc(self) -> Gains:
        """The NTSMC baseline of reference [11]: the same gains with L1 = L3 = 0 (Sec. IV-A)."""
        zero = (0.0, 0.0, 0.0)
        return replace(
            self,
            name=f"{self.name} (NTSMC)",
            attitude=replace(self.attitude, L1=zero),
            position=replace(self.position, L3=zero),
        )
