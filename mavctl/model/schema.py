"""The parameter schema: one table of every value a user sets (in an airframe, gains or
service file, or over MAVLink), and the one check of its value.

Each :class:`ParamSpec` has the MAVLink name (where it is one), the key in its file, type,
unit, description, the rule (for a gain the paper's condition, else our range), the cap (a
gain's largest magnitude) and PX4's name where PX4 has the same parameter. The file loaders
(:mod:`mavctl.model.loader`), PARAM_SET validation (:mod:`mavctl.autopilot.param_protocol`),
the TOML writer (:mod:`mavctl.model.writer`) and the README's parameter table
(``python -m mavctl.model.schema`` prints it) all read this table, and :func:`check_value`
and :func:`rates_fault` are the only places where a value is judged, for files and
PARAM_SET alike. Gains live in a gains file (params/gains/*.toml; the key is
``ParamSpec.where``, e.g. ``attitude.L1[0]``), service settings in a service file (default
``params/service.toml``; its keys are the parameter names), MAV_SYS_ID in the parameter
server (the service's --sysid), the airframe keys in an airframe file.

Names (at most 16 ASCII characters, the MAVLink ``param_id`` limit)
    Gains ``<LAW>_<SYMBOL>_<AXIS>``: LAW is ATT (attitude law (28), (32)) or POS (position
    law (53), (54)); SYMBOL is the paper's L1 L2 G1 G2 C1 C2 (ATT) or L3 L4 G3 G4 C3 C4 (POS),
    i.e. Lambda, Gamma and C; AXIS X, Y, Z is the diagonal entry 0, 1, 2 of that matrix, in
    the paper's frames: ATT axes are body B (FLU: X roll/forward, Y pitch/left, Z yaw/up),
    POS axes are ground G (NWU: X north, Y west, Z up; *not* NED). Scalars of a law:
    ``ATT_RHO_T``, ``ATT_DELTA``, ``POS_RHO_F``, ``POS_DELTA``. Loop rates ``LOOP_ATT_HZ``,
    ``LOOP_POS_HZ``. Service settings use PX4's parameter name *and PX4's value encoding*
    where PX4 has one (``MPC_*``, ``MIS_*``, ``RTL_*``, ``NAV_*``, ``COM_*``, ``GF_*``,
    ``MAV_*``), so a user who knows PX4 reads and sets them the same way.

Conditions and caps
    The paper's conditions on the gains: Lambda > 0, Gamma_1, Gamma_3 > 1, Gamma_2, Gamma_4
    in (1, 2) (so that 2I - Gamma > 0 in (32), (54)), C > 0 (28), (53); rho_T, rho_F > 0 (3),
    (8); delta > 0 (46). The paper bounds the gains only from below; a finite but absurd
    value (1e30) would make the laws overflow (|e| ** Gamma raises OverflowError once it
    passes 1.8e308), so every gain also has a cap on its magnitude: the exponents Gamma_1,
    Gamma_3 at 5, the loop rates at 10 kHz, every other gain at 1e6.
    Loop rates: LOOP_POS_HZ <= LOOP_ATT_HZ and LOOP_ATT_HZ / LOOP_POS_HZ an integer
    (:func:`rates_fault`); both are flagged ``restart``. Enum values and the service
    defaults are PX4's, with the exceptions :mod:`mavctl.model.settings` lists.
"""

from __future__ import annotations

import math
import sys
from dataclasses import dataclass, fields, replace
from enum import IntEnum
from typing import Any

import numpy as np

from mavctl.core.config import AttitudeGains, Gains, PositionGains
from mavctl.model.settings import (
    AutoMode,
    FenceAction,
    LinkLossAction,
    LowBatteryAction,
    OffboardLossAction,
    RtlType,
    ServiceSettings,
)
from mavctl.model.tomlfile import describe

__all__ = [
    "AIRFRAME_BY_KEY",
    "AIRFRAME_SPECS",
    "BASELINE_BY_KEY",
    "BASELINE_SPECS",
    "GAIN_SPECS",
    "GAINS_BY_KEY",
    "PARAMS",
    "SERVICE_SPECS",
    "ParamSpec",
    "Rule",
    "check_value",
    "entries",
    "entry",
    "gains_from",
    "gains_values",
    "markdown_table",
    "param_index",
    "range_text",
    "rates_fault",
    "rates_file_reason",
    "rates_reason",
    "service_from",
    "service_values",
]

Value = float | int

PARAM_ID_LEN = 16
FLOAT32_MAX = float(np.finfo(np.float32).max)
RATE_RATIO_TOL = 1e-9  # attitude/position rate ratio: an integer within this
CAP_EXPONENT = 5.0  # Gamma_1, Gamma_3
CAP_RATE_HZ = 1e4  # the loop rates
CAP_GAIN = 1e6  # every other gain
RATES_CONDITION = "LOOP_POS_HZ <= LOOP_ATT_HZ, LOOP_ATT_HZ / LOOP_POS_HZ an integer"


# --------------------------------------------------------------------------- types


@dataclass(frozen=True)
class Rule:
    """A value rule: the interval lo..hi (either end open or absent), or a set of choices.
    Its wording is the loader's: "must be > 0 (got 0.0)", "must be in (1, 2) (got 2.0)"."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    hi_open: bool = False
    choices: tuple[int, ...] = ()

    @property
    def text(self) -> str:
        if self.choices:
            return "one of " + ", ".join(str(c) for c in self.choices)
        if self.hi is None:
            return f"{'>' if self.lo_open else '>='} {self.lo:g}"
        if self.lo is None:
            return f"{'<' if self.hi_open else '<='} {self.hi:g}"
        left, right = "(" if self.lo_open else "[", ")" if self.hi_open else "]"
        return f"in {left}{self.lo:g}, {self.hi:g}{right}"

    def ok(self, x: Value) -> bool:
        if self.choices:
            return x in self.choices
        if self.lo is not None and not (x > self.lo if self.lo_open else x >= self.lo):
            return False
        return self.hi is None or (x < self.hi if self.hi_open else x <= self.hi)

    def check(self, x: Value, unit: str = "") -> str | None:
        """None if x obeys the rule, else the reason ("must be ... (got x)"; with ``unit``
        "must be in (0, 90) deg (got 90.0)")."""
        if self.ok(x):
            return None
        return f"must be {self.text}{' ' + unit if unit else ''} (got {x!r})"


def _gt(lo: float) -> Rule:
    return Rule(lo=lo, lo_open=True)


_GE0_RULE = Rule(lo=0.0)


def _in(lo: float, hi: float) -> Rule:
    return Rule(lo=lo, hi=hi)


@dataclass(frozen=True)
class ParamSpec:
    """One parameter.

    name: the MAVLink param_id (<= 16 chars), "" for an airframe key (not a MAVLink
        parameter). unit: SI unit, "-" dimensionless, "enum".
    type: float (MAV_PARAM_TYPE_REAL32) or int (MAV_PARAM_TYPE_INT32).
    default: the built-in default; None for the gains (their default is the gains file).
    rule: what a value must obey: for a gain the paper's condition, else our range
        (cross-parameter rule: the loop rates, :func:`rates_fault`).
    store: "gains", "service", "system" (read-only, owned by the parameter server) or
        "airframe" (a file key only: the airframe is fixed while the service runs).
    where: the key in the file it lives in ("attitude.L1[0]" in a gains file, the name itself
        in a service file) or, for "system", what sets it.
    field: the attribute: "attitude.L1[0]" of Gains, "cruise_speed_m_s" of ServiceSettings;
        the file key for an airframe entry.
    restart: the running loop must be rebuilt to apply it (the loop rates).
    enum: the IntEnum of an enum parameter (its members are the choices).
    cap: the largest magnitude (gains only; None: the rule bounds it).
    paper: the equations the rule comes from ("" if the rule is ours, not the paper's).
    px4: PX4's name of the same parameter (same meaning, same encoding), or None.
    cross: a rule that involves other keys, checked by the loader (or :func:`rates_fault`).
    """

    name: str
    unit: str
    description: str
    type: type
    default: Value | None
    rule: Rule
    store: str
    where: str
    field: str
    restart: bool = False
    enum: type[IntEnum] | None = None
    cap: float | None = None
    paper: str = ""
    px4: str | None = None
    cross: str = ""

    @property
    def read_only(self) -> bool:
        return self.store == "system"


# --------------------------------------------------------------------------- the table

_ATT_AXES = {"X": "x_B (roll)", "Y": "y_B (pitch)", "Z": "z_B (yaw)"}
_POS_AXES = {"X": "x_G (north)", "Y": "y_G (west)", "Z": "z_G (up)"}
_EXPONENT = Rule(1.0, 2.0, True, True)
# symbol -> (unit, description, the paper's condition, its equation, cap)
_LAW_SYMBOLS: dict[str, tuple[str, str, Rule, str, float]] = {
    "L1": ("-", "Lambda_1 (28)", _gt(0.0), "(28)", CAP_GAIN),
    "L2": ("s^G2", "Lambda_2 (28)", _gt(0.0), "(28)", CAP_GAIN),
    "G1": ("-", "Gamma_1 (28), exponent of p", _gt(1.0), "(28)", CAP_EXPONENT),
    "G2": ("-", "Gamma_2 (28), exponent of pdot", _EXPONENT, "(28), (32)", CAP_GAIN),
    "C1": ("1/s^2", "C1 (32), weight of Psi", _gt(0.0), "(32)", CAP_GAIN),
    "C2": ("1/s^2", "C2 (32), weight of Sa", _gt(0.0), "(32)", CAP_GAIN),
    "L3": ("-", "Lambda_3 (53)", _gt(0.0), "(53)", CAP_GAIN),
    "L4": ("s^G4", "Lambda_4 (53)", _gt(0.0), "(53)", CAP_GAIN),
    "G3": ("-", "Gamma_3 (53), exponent of rtilde", _gt(1.0), "(53)", CAP_EXPONENT),
    "G4": ("-", "Gamma_4 (53), exponent of vtilde", _EXPONENT, "(53), (54)", CAP_GAIN),
    "C3": ("m/s^2", "C3 (54), weight of Psi", _gt(0.0), "(54)", CAP_GAIN),
    "C4": ("1/s^2", "C4 (54), weight of Sp", _gt(0.0), "(54)", CAP_GAIN),
}
# law -> (file section, symbols, axes, scalars: (suffix, attribute, unit, description, eq.))
_LAWS = (
    (
        "ATT",
        "attitude",
        ("L1", "L2", "G1", "G2", "C1", "C2"),
        _ATT_AXES,
        (
            ("RHO_T", "rho_T_Nm", "N m", "rho_T, torque disturbance bound (3)", "(3)"),
            ("DELTA", "delta", "-", "delta, chattering attenuation (46)", "(46)"),
        ),
    ),
    (
        "POS",
        "position",
        ("L3", "L4", "G3", "G4", "C3", "C4"),
        _POS_AXES,
        (
            ("RHO_F", "rho_F_N", "N", "rho_F, force disturbance bound (8)", "(8)"),
            ("DELTA", "delta", "m", "delta, chattering attenuation (46)", "(46)"),
        ),
    ),
)


def _gain(name: str, key: str, unit: str, text: str, rule: Rule, paper: str, cap: float):
    return ParamSpec(name, unit, text, float, None, rule, "gains", key, key, cap=cap, paper=paper)


def _gain_specs() -> list[ParamSpec]:
    specs: list[ParamSpec] = []
    for prefix, section, symbols, axes, scalars in _LAWS:
        for sym in symbols:
            unit, text, rule, paper, cap = _LAW_SYMBOLS[sym]
            for i, (axis, axis_text) in enumerate(axes.items()):
                key = f"{section}.{sym}[{i}]"
                specs.append(
                    _gain(
                        f"{prefix}_{sym}_{axis}",
                        key,
                        unit,
                        f"{text}, {axis_text}",
                        rule,
                        paper,
                        cap,
                    )
                )
        for suffix, attr, unit, text, paper in scalars:
            specs.append(
                _gain(
                    f"{prefix}_{suffix}", f"{section}.{attr}", unit, text, _gt(0.0), paper, CAP_GAIN
                )
            )
    for name, attr, text in (
        ("LOOP_ATT_HZ", "attitude_rate_hz", "attitude + allocation loop rate"),
        ("LOOP_POS_HZ", "position_rate_hz", "position loop rate"),
    ):
        spec = _gain(name, attr, "Hz", text, _gt(0.0), "", CAP_RATE_HZ)
        specs.append(replace(spec, restart=True, cross=RATES_CONDITION))
    return specs


# --- baselines: the px4 and se3 laws' gains (gains-file tables [px4], [se3]; file keys only,
# not MAVLink parameters: the laws are chosen at start-up, --law). Ranges are ours (wide;
# PX4's own ranges are in its parameter reference); the PX4 column names PX4's parameter.
_RATE_AXES = ("ROLL", "PITCH", "YAW")
_INT_LIM = ("MC_RR_INT_LIM", "MC_PR_INT_LIM", "MC_YR_INT_LIM")
_UNIT_RULE = Rule(0.0, 1.0)
# (file key, unit, description, rule, PX4 name(s): one, or three for a (roll, pitch, yaw) vector)
_PX4_KEYS: tuple[tuple[str, str, str, Rule, tuple[str, ...]], ...] = (
    ("xy_p", "1/s", "px4: horizontal position P", _gt(0.0), ("MPC_XY_P",)),
    ("z_p", "1/s", "px4: vertical position P", _gt(0.0), ("MPC_Z_P",)),
    ("xy_vel_p", "1/s", "px4: horizontal velocity P", _gt(0.0), ("MPC_XY_VEL_P_ACC",)),
    ("xy_vel_i", "1/s^2", "px4: horizontal velocity I", _GE0_RULE, ("MPC_XY_VEL_I_ACC",)),
    ("xy_vel_d", "-", "px4: horizontal velocity D", _GE0_RULE, ("MPC_XY_VEL_D_ACC",)),
    ("z_vel_p", "1/s", "px4: vertical velocity P", _gt(0.0), ("MPC_Z_VEL_P_ACC",)),
    ("z_vel_i", "1/s^2", "px4: vertical velocity I", _GE0_RULE, ("MPC_Z_VEL_I_ACC",)),
    ("z_vel_d", "-", "px4: vertical velocity D", _GE0_RULE, ("MPC_Z_VEL_D_ACC",)),
    ("xy_vel_max_m_s", "m/s", "px4: horizontal velocity setpoint bound", _gt(0.0),
     ("MPC_XY_VEL_MAX",)),
    ("z_vel_max_up_m_s", "m/s", "px4: climb velocity bound", _gt(0.0), ("MPC_Z_VEL_MAX_UP",)),
    ("z_vel_max_dn_m_s", "m/s", "px4: descent velocity bound", _gt(0.0),
     ("MPC_Z_VEL_MAX_DN",)),
    ("tilt_max_deg", "deg", "px4: largest tilt of the thrust vector", Rule(0.0, 90.0, True, True),
     ("MPC_TILTMAX_AIR",)),
    ("thr_min", "-", "px4: least collective thrust (1: every rotor at f_max)",
     Rule(0.0, 1.0, hi_open=True), ("MPC_THR_MIN",)),
    ("thr_max", "-", "px4: largest collective thrust", Rule(0.0, 1.0, lo_open=True),
     ("MPC_THR_MAX",)),
    ("att_p", "1/s", "px4: attitude P", _gt(0.0), tuple(f"MC_{a}_P" for a in _RATE_AXES)),
    ("yaw_weight", "-", "px4: yaw weight of the reduced attitude", _UNIT_RULE,
     ("MC_YAW_WEIGHT",)),
    ("rate_max_deg_s", "deg/s", "px4: body-rate setpoint bound", _gt(0.0),
     tuple(f"MC_{a}RATE_MAX" for a in _RATE_AXES)),
    ("rate_p", "1/(rad/s)", "px4: rate P (normalised torque)", _GE0_RULE,
     tuple(f"MC_{a}RATE_P" for a in _RATE_AXES)),
    ("rate_i", "1/rad", "px4: rate I", _GE0_RULE, tuple(f"MC_{a}RATE_I" for a in _RATE_AXES)),
    ("rate_d", "1/(rad/s^2)", "px4: rate D", _GE0_RULE,
     tuple(f"MC_{a}RATE_D" for a in _RATE_AXES)),
    ("rate_k", "-", "px4: rate PID multiplier", _gt(0.0),
     tuple(f"MC_{a}RATE_K" for a in _RATE_AXES)),
    ("int_lim", "-", "px4: rate integrator limit", _UNIT_RULE, _INT_LIM),
)  # fmt: skip
_SE3_KEYS: tuple[tuple[str, str, str, Rule, tuple[str, ...]], ...] = (
    ("kp_pos", "1/s^2", "se3: position gain per unit mass, kx = m kp_pos", _gt(0.0), ()),
    ("kd_pos", "1/s", "se3: velocity gain per unit mass, kv = m kd_pos", _gt(0.0), ()),
    ("kp_att", "1/s^2", "se3: attitude gain per unit inertia, kR = J kp_att", _gt(0.0), ()),
    ("kd_att", "1/s", "se3: rate gain per unit inertia, kW = J kd_att", _gt(0.0), ()),
)
BASELINE_VECTOR_AXES = {"px4": "roll, pitch, yaw", "se3": "x, y, z"}


def _baseline_specs() -> list[ParamSpec]:
    specs: list[ParamSpec] = []
    for section, keys in (("px4", _PX4_KEYS), ("se3", _SE3_KEYS)):
        for key, unit, text, rule, px4 in keys:
            n = 3 if (len(px4) == 3 or section == "se3") else 1
            px4_name = px4[0] if len(px4) == 1 else None
            if len(px4) == 3:
                common = px4[0].split("ROLL")
                px4_name = (
                    f"{common[0]}{{ROLL,PITCH,YAW}}{common[1]}"
                    if len(common) == 2
                    else ", ".join(px4)
                )
            for i in range(n):
                where = f"{section}.{key}" + (f"[{i}]" if n == 3 else "")
                cross = "< thr_max" if where == "px4.thr_min" else ""
                specs.append(
                    ParamSpec("", unit, text, float, None, rule, "gains", where, where,
                              cap=CAP_GAIN, px4=px4_name, cross=cross)
                )  # fmt: skip
    return specs


BASELINE_SPECS: tuple[ParamSpec, ...] = tuple(_baseline_specs())
"""The baseline laws' gains-file keys ([px4], [se3]): in the table, not MAVLink parameters."""
BASELINE_BY_KEY: dict[str, ParamSpec] = {s.where: s for s in BASELINE_SPECS}
# --- end baselines


_DEFAULTS = ServiceSettings()


def _service(
    name: str,
    field_name: str,
    unit: str,
    text: str,
    rule: Rule | None = None,
    enum: type[IntEnum] | None = None,
    kind: type = float,
) -> ParamSpec:
    """A service setting under PX4's name (px4 = name); kind int: PX4's INT32 (an enum is)."""
    default = getattr(_DEFAULTS, field_name)
    if enum is not None:
        rule = Rule(choices=tuple(int(m) for m in enum))
        labels = ", ".join(
            f"{int(m)} {m.name if m.name == 'RTL' else m.name.lower()}" for m in enum
        )
        text = f"{text}: {labels}"
        default = int(default)
    assert rule is not None
    kind = int if enum is not None else kind
    return ParamSpec(
        name, unit, text, kind, default, rule, "service", name, field_name, enum=enum, px4=name
    )


def _service_specs() -> list[ParamSpec]:
    s = _service
    return [
        s("MPC_XY_CRUISE", "cruise_speed_m_s", "m/s", "horizontal cruise speed (missions, "
          "go-to, RTL)", _in(0.1, 20)),
        s("MPC_TKO_SPEED", "takeoff_speed_m_s", "m/s", "takeoff climb speed", _in(0.1, 5)),
        s("MPC_LAND_SPEED", "land_speed_m_s", "m/s", "landing descent speed", _in(0.1, 5)),
        s("MIS_TAKEOFF_ALT", "takeoff_alt_m", "m", "takeoff height above home", _in(0.1, 80)),
        s("RTL_RETURN_ALT", "rtl_return_alt_m", "m", "minimum return (RTL) height above home",
          _in(0, 150)),
        s("NAV_ACC_RAD", "acceptance_radius_m", "m", "waypoint acceptance radius",
          _in(0.05, 200)),
        s("COM_DISARM_LAND", "disarm_land_delay_s", "s",
          "auto-disarm delay after landing, < 0 off", _in(-1, 20)),
        s("COM_DISARM_PRFLT", "disarm_preflight_s", "s",
          "auto-disarm if no takeoff after arming, < 0 off", _in(-1, 60)),
        s("COM_OF_LOSS_T", "offboard_loss_timeout_s", "s", "offboard setpoint loss timeout",
          _in(0.1, 60)),
        s("COM_OBL_ACT", "offboard_loss_action", "enum", "offboard loss action",
          enum=OffboardLossAction),
        s("COM_DL_LOSS_T", "gcs_loss_timeout_s", "s", "GCS link loss timeout (no HEARTBEAT)",
          _in(1, 300), kind=int),  # INT32 in PX4
        s("NAV_DLL_ACT", "gcs_loss_action", "enum", "GCS link loss action",
          enum=LinkLossAction),
        s("GF_MAX_HOR_DIST", "fence_max_hor_dist_m", "m",
          "fence: max horizontal distance from home, 0 off", _in(0, 10000)),
        s("GF_MAX_VER_DIST", "fence_max_ver_dist_m", "m", "fence: max height above home, 0 off",
          _in(0, 10000)),
        s("GF_ACTION", "fence_action", "enum", "fence breach action", enum=FenceAction),
        # --- fence slice (issue 15)
        s("RTL_TYPE", "rtl_type", "enum", "return destination (rally points)", enum=RtlType),
        # battery slice: PX4's names, types and thresholds (QGC's Power page reads the first
        # three); remaining is the vehicle's BATTERY_STATUS battery_remaining / 100
        s("BAT_V_CHARGED", "bat_v_charged_V", "V", "full cell voltage", _in(0.5, 5)),
        s("BAT_V_EMPTY", "bat_v_empty_V", "V", "empty cell voltage", _in(0.5, 5)),
        replace(s("BAT_N_CELLS", "bat_n_cells", "-", "series cells of the pack", _in(1, 16)),
                type=int),
        s("BAT_LOW_THR", "bat_low_thr", "-", "low battery: remaining below it warns",
          _in(0.12, 0.5)),
        s("BAT_CRIT_THR", "bat_crit_thr", "-", "critical battery: COM_LOW_BAT_ACT",
          _in(0.05, 0.25)),
        s("BAT_EMERGEN_THR", "bat_emergency_thr", "-", "emergency battery: land",
          _in(0.03, 0.1)),
        s("COM_LOW_BAT_ACT", "low_battery_action", "enum",
          "battery failsafe (critical, emergency)", enum=LowBatteryAction),
        # --- qgc: QGroundControl hides "Change speed" without it
        s("MPC_XY_VEL_MAX", "max_speed_m_s", "m/s", "largest horizontal speed (go-to, orbit, "
          "DO_CHANGE_SPEED)", _in(0.1, 20)),
        # --- end qgc
        # smooth: the navigator's segments (jerk-limited or the paper's constant speed)
        s("MPC_AUTO_MODE", "auto_mode", "enum", "auto segments", enum=AutoMode),
        s("MPC_ACC_HOR", "acc_hor_m_s2", "m/s^2", "horizontal acceleration of auto segments",
          _in(2, 15)),
        s("MPC_ACC_UP_MAX", "acc_up_m_s2", "m/s^2", "upward acceleration of auto segments",
          _in(2, 15)),
        s("MPC_ACC_DOWN_MAX", "acc_down_m_s2", "m/s^2",
          "downward acceleration of auto segments", _in(2, 15)),
        s("MPC_JERK_AUTO", "jerk_auto_m_s3", "m/s^3", "jerk of auto segments", _in(1, 80)),
        s("MPC_Z_V_AUTO_UP", "climb_speed_m_s", "m/s", "climb-rate limit of auto segments",
          _in(0.5, 8)),
        s("MPC_Z_V_AUTO_DN", "descent_speed_m_s", "m/s",
          "descent-rate limit of auto segments", _in(0.5, 4)),
    ]  # fmt: skip


_SYSTEM_SPECS = (
    ParamSpec("MAV_SYS_ID", "-", "MAVLink system id (read-only: the service's --sysid)", int, 1,
              _in(1, 255), "system", "--sysid", "sysid", px4="MAV_SYS_ID"),
)  # fmt: skip

# --- qgc: facts of the vehicle QGroundControl reads at connect (PX4's names, INT32 as in
# PX4; read-only: the parameter server owns them, mavctl.autopilot.px4_facts sets them).
# Sensor ids: PX4's device id of a simulated IMU / magnetometer (DRV_IMU_DEVTYPE_SIM 0x14,
# DRV_MAG_DEVTYPE_MAGSIM 0x03, bus type SIMULATION), as PX4 SITL sets them: the controller's
# state comes from the vehicle link, not from a PX4 sensor driver. No RC receiver:
# COM_RC_IN_MODE 1 (PX4's "MAVLink only", the value QGC reads as "no radio to set up") and
# the stick channels unmapped (0, PX4's default).
_AIRFRAME_ID = Rule(lo=0)  # an INT32 >= 0
_RC_CHANNEL = _in(0, 18)


def _fact(name: str, unit: str, text: str, default: int, rule: Rule, where: str) -> ParamSpec:
    return ParamSpec(name, unit, f"{text} (read-only)", int, default, rule, "system", where,
                     name.lower(), px4=name)  # fmt: skip


_QGC_SPECS = (
    _fact("SYS_AUTOSTART", "-", "PX4 airframe id of the airframe's geometry", 4001,
          _AIRFRAME_ID, "the airframe file"),
    _fact("CAL_GYRO0_ID", "-", "gyro device id (PX4 SITL's simulated IMU)", 1310988,
          _AIRFRAME_ID, "simulated sensor"),
    _fact("CAL_ACC0_ID", "-", "accelerometer device id (PX4 SITL's simulated IMU)", 1310988,
          _AIRFRAME_ID, "simulated sensor"),
    _fact("CAL_MAG0_ID", "-", "magnetometer device id (PX4 SITL's simulated mag)", 197388,
          _AIRFRAME_ID, "simulated sensor"),
    _fact("COM_RC_IN_MODE", "enum", "stick input: 1 MAVLink only (no RC receiver)", 1,
          Rule(choices=(1,)), "no RC receiver"),
    _fact("RC_MAP_ROLL", "-", "roll stick channel, 0 unmapped (no RC)", 0, _RC_CHANNEL,
          "no RC receiver"),
    _fact("RC_MAP_PITCH", "-", "pitch stick channel, 0 unmapped (no RC)", 0, _RC_CHANNEL,
          "no RC receiver"),
    _fact("RC_MAP_YAW", "-", "yaw stick channel, 0 unmapped (no RC)", 0, _RC_CHANNEL,
          "no RC receiver"),
    _fact("RC_MAP_THROTTLE", "-", "throttle stick channel, 0 unmapped (no RC)", 0,
          _RC_CHANNEL, "no RC receiver"),
)  # fmt: skip
# --- end qgc

PARAMS: tuple[ParamSpec, ...] = tuple(_gain_specs() + _service_specs()) + _SYSTEM_SPECS + _QGC_SPECS
"""Every parameter, in param_index order."""


def _airframe(key: str, unit: str, text: str, rule: Rule, kind: type = float, cross: str = ""):
    return ParamSpec("", unit, text, kind, None, rule, "airframe", key, key, cross=cross)


def _airframe_vector(key: str, n: int, unit: str, text: str, rule: Rule) -> list[ParamSpec]:
    return [_airframe(f"{key}[{i}]", unit, text, rule) for i in range(n)]


_GE0 = Rule(lo=0.0)
AIRFRAME_SPECS: tuple[ParamSpec, ...] = tuple(
    [_airframe("mass_kg", "kg", "m, vehicle mass", _gt(0.0))]
    + _airframe_vector("inertia_kg_m2", 3, "kg m^2", "diag(J_B), J_B = Ja + nr Jr", _gt(0.0))
    + [
        _airframe("gravity_m_s2", "m/s^2", "g", _gt(0.0)),
        _airframe("actuator.kf", "N/(rad/s)^2 or N/V", "thrust f = kf w^2 or kf V", _gt(0.0)),
        _airframe("actuator.ktau", "N m/(rad/s)^2 or N m/V", "rotor drag torque", _gt(0.0)),
        _airframe("actuator.kw", "-", "motor DC gain (13)", _gt(0.0)),
        _airframe("actuator.Tw_s", "s", "motor time constant (13)", _gt(0.0)),
        _airframe("actuator.Jr_kg_m2", "kg m^2", "rotor inertia", _GE0),
        _airframe("actuator.f_min_N", "N", "least rotor thrust (11)", _GE0),
        _airframe("actuator.f_max_N", "N", "largest rotor thrust (11)", _gt(0.0),
                  cross="> f_min_N"),
        _airframe("actuator.df_max_N_per_s", "N/s", "thrust rate bound (12)", _gt(0.0)),
        _airframe("actuator.u_max", "rad/s or V", "largest motor command", _gt(0.0),
                  cross="thrust at u_max kw reaches f_max_N within 1 %"),
        _airframe("sensors.rate_filter_cutoff_hz", "Hz", "rate estimator low-pass cut-off",
                  _gt(0.0)),
        _airframe("sensors.rate_filter_damping", "-", "its damping ratio", _gt(0.0)),
        _airframe("rig.roll_limit_deg", "deg", "rig: mechanical roll stop",
                  Rule(0.0, 90.0, True, True)),
        _airframe("rig.pitch_limit_deg", "deg", "rig: mechanical pitch stop",
                  Rule(0.0, 90.0, True, True)),
    ]
    + _airframe_vector("rig.spring_stiffness_Nm_per_rad", 2, "N m/rad",
                       "rig: restoring spring [roll, pitch]", _GE0)
    + _airframe_vector("rig.spring_damping_Nms_per_rad", 2, "N m s/rad",
                       "rig: spring damping [roll, pitch]", _GE0)
    + _airframe_vector("rig.friction_Nms_per_rad", 3, "N m s/rad",
                       "rig: viscous pivot friction", _GE0)
    + [
        _airframe("rig.encoder_counts_per_rev", "counts/rev", "rig: encoder resolution",
                  Rule(lo=1), int),
        _airframe("rig.glitch_rate_per_s", "1/s", "rig: encoder glitches per channel", _GE0,
                  cross="<= measurement_rate_hz"),
        _airframe("rig.glitch_size_counts", "counts", "rig: largest glitch", Rule(lo=1), int),
        _airframe("rig.measurement_rate_hz", "Hz", "rig: encoder sample rate", _gt(0.0)),
    ]
    # battery slice: the simulated pack (sim.plant.battery); OPTIONAL table
    + [
        _airframe("battery.cells", "-", "pack: series cells S", _in(1, 16), int),
        _airframe("battery.capacity_mAh", "mAh", "pack: rated charge", _gt(0.0)),
        _airframe("battery.internal_resistance_ohm", "ohm", "pack: series resistance R",
                  _GE0),
        _airframe("battery.cell_full_V", "V", "pack: cell OCV at 100 % charge", _in(0.5, 5.0),
                  cross="> cell_empty_V"),
        _airframe("battery.cell_empty_V", "V", "pack: cell OCV at 0 % charge", _in(0.5, 5.0)),
        _airframe("battery.efficiency", "-", "pack: motor + ESC efficiency, shaft/electrical",
                  Rule(0.0, 1.0, lo_open=True)),
        _airframe("battery.avionics_W", "W", "pack: constant base load", _GE0),
    ]
)  # fmt: skip
"""The airframe file's numeric keys (no MAVLink parameters), in file order. The rotor list,
the strings (``model``, ``spin``, ``rate_source``) and the rank of Gamma (18) are the
loader's (:func:`mavctl.model.loader.load_airframe`)."""

AIRFRAME_BY_KEY: dict[str, ParamSpec] = {s.where: s for s in AIRFRAME_SPECS}

_INDEX: dict[str, int] = {spec.name: i for i, spec in enumerate(PARAMS)}
GAIN_SPECS = tuple(s for s in PARAMS if s.store == "gains")
SERVICE_SPECS = tuple(s for s in PARAMS if s.store == "service")
GAINS_BY_KEY: dict[str, ParamSpec] = {s.where: s for s in GAIN_SPECS}
"""The gain parameters by their gains-file key ("attitude.L1[0]", "attitude_rate_hz")."""

for _spec in PARAMS:  # the 16-char rule, checked once at import
    assert _spec.name.isascii() and 0 < len(_spec.name) <= PARAM_ID_LEN, _spec.name
assert len(_INDEX) == len(PARAMS), "duplicate parameter names"
assert {s.field for s in SERVICE_SPECS} == {f.name for f in fields(ServiceSettings)}


def param_index(name: str) -> int | None:
    """param_index of a parameter name, None if there is no such parameter."""
    return _INDEX.get(name)


# --------------------------------------------------------------------------- the checks


def check_value(spec: ParamSpec, x: Any) -> str | None:
    """Why x cannot be the value of ``spec``, or None: a finite number (integral for an int
    parameter, within float32 for a float one), the rule (the paper's condition), the cap.
    The one check of a value, for a file key and a PARAM_SET alike."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return f"must be a number (got {describe(x)})"
    if not math.isfinite(x):
        return f"must be finite (got {x})"
    if spec.type is int:
        if x != int(x):
            return f"must be an integer (got {x!r})"
    elif spec.name and abs(x) > FLOAT32_MAX:  # a MAVLink parameter travels as a float32
        return f"must fit a float32 (got {x!r})"
    unit = "deg" if spec.unit == "deg" else ""  # an angle's rule is read in degrees
    reason = spec.rule.check(int(x) if spec.type is int else x, unit)
    if reason is None and spec.cap is not None and abs(x) > spec.cap:
        return f"must be <= {spec.cap:g} (got {x!r})"
    return reason


def rates_fault(att_hz: float, pos_hz: float) -> str | None:
    """The cross rule of the loop rates: "order" if the position loop is faster than the
    attitude loop, "ratio" if attitude/position is not an integer, else None."""
    if pos_hz > att_hz:
        return "order"
    ratio = att_hz / pos_hz
    return "ratio" if abs(ratio - round(ratio)) > RATE_RATIO_TOL else None


def rates_reason(changed: str, att_hz: float, pos_hz: float) -> str | None:
    """:func:`rates_fault` worded for a PARAM_SET of ``changed`` (short: a STATUSTEXT)."""
    fault = rates_fault(att_hz, pos_hz)
    if fault == "order":
        if changed == "LOOP_ATT_HZ":
            return f"must be >= LOOP_POS_HZ = {pos_hz:g}"
        return f"must be <= LOOP_ATT_HZ = {att_hz:g}"
    if fault == "ratio":
        return f"rate ratio {att_hz / pos_hz:.4g} must be an integer"
    return None


def rates_file_reason(att_hz: float, pos_hz: float) -> str | None:
    """:func:`rates_fault` worded for the key ``position_rate_hz`` of a gains file."""
    fault = rates_fault(att_hz, pos_hz)
    if fault == "order":
        return f"must be <= attitude_rate_hz (got {pos_hz} > {att_hz})"
    if fault == "ratio":
        return (
            f"attitude_rate_hz / position_rate_hz must be an integer "
            f"(got {att_hz} / {pos_hz} = {att_hz / pos_hz:.9g})"
        )
    return None


# --------------------------------------------------------------------------- values


def _attr_path(field_path: str) -> tuple[str, str, int | None]:
    """ "attitude.L1[0]" -> ("attitude", "L1", 0); "attitude_rate_hz" -> ("", ..., None)."""
    section, _, rest = field_path.rpartition(".")
    if rest.endswith("]"):
        attr, _, idx = rest[:-1].partition("[")
        return section, attr, int(idx)
    return section, rest, None


def gains_values(gains: Gains) -> dict[str, Value]:
    """The gain parameters' values of ``gains``, by name."""
    out: dict[str, Value] = {}
    for spec in GAIN_SPECS:
        section, attr, idx = _attr_path(spec.field)
        value = getattr(getattr(gains, section) if section else gains, attr)
        out[spec.name] = value[idx] if idx is not None else value
    return out


def gains_from(values: dict[str, Value], base: Gains) -> Gains:
    """``base`` (its name and source) with the gain parameters' ``values``."""
    parts: dict[str, dict[str, Any]] = {"attitude": {}, "position": {}, "": {}}
    for spec in GAIN_SPECS:
        section, attr, idx = _attr_path(spec.field)
        x = float(values[spec.name])
        if idx is None:
            parts[section][attr] = x
        else:
            parts[section].setdefault(attr, [0.0, 0.0, 0.0])[idx] = x
    att = {k: tuple(v) if isinstance(v, list) else v for k, v in parts["attitude"].items()}
    pos = {k: tuple(v) if isinstance(v, list) else v for k, v in parts["position"].items()}
    return replace(base, attitude=AttitudeGains(**att), position=PositionGains(**pos), **parts[""])


def service_values(settings: ServiceSettings) -> dict[str, Value]:
    """The service parameters' values of ``settings`` (enums as ints), by name."""
    out: dict[str, Value] = {}
    for spec in SERVICE_SPECS:
        x = getattr(settings, spec.field)
        out[spec.name] = int(x) if spec.type is int else x
    return out


def service_from(values: dict[str, Value]) -> ServiceSettings:
    """The ServiceSettings of the service parameters' ``values`` (by name)."""
    kwargs: dict[str, Any] = {}
    for spec in SERVICE_SPECS:
        x = values[spec.name]
        if spec.enum is not None:
            kwargs[spec.field] = spec.enum(int(x))
        else:
            kwargs[spec.field] = int(x) if spec.type is int else float(x)
    return ServiceSettings(**kwargs)


# --------------------------------------------------------------------------- the README table


def _num(x: float) -> str:
    return f"{x:g}".replace("e+0", "e")  # 1e+06 -> 1e6


def range_text(spec: ParamSpec) -> str:
    """The accepted values: the rule cut by the cap ("(1, 5]", "[0.1, 20]", "0, 1, 2", "> 0")."""
    r = spec.rule
    if r.choices:
        return ", ".join(str(c) for c in r.choices)
    hi, hi_open = r.hi, r.hi_open
    if spec.cap is not None and (hi is None or spec.cap < hi):
        hi, hi_open = spec.cap, False
    if hi is None or r.lo is None:
        return r.text
    left = "(" if r.lo_open else "["
    right = ")" if hi_open else "]"
    return f"{left}{_num(r.lo)}, {_num(hi)}{right}"


_FILES = {"gains": "gains", "service": "service", "system": "", "airframe": "airframe"}


def _row(spec: ParamSpec, name: str, key: str, description: str) -> str:
    condition = f"{spec.rule.text} {spec.paper}" if spec.paper else spec.cross
    cells = (
        f"`{name}`" if name else "",
        _FILES[spec.store],
        f"`{key}`" if spec.store != "system" else spec.where,
        spec.unit,
        range_text(spec),
        condition,
        f"`{spec.px4}`" if spec.px4 else "",
        description,
    )
    return "| " + " | ".join(cells) + " |"


def entry(spec: ParamSpec) -> tuple[str, str, str]:
    """(name, file key, description) of the table entry of ``spec``: the entries of a vector
    are one (``ATT_L1_{X,Y,Z}``, ``attitude.L1``, the description with the axes listed;
    ``inertia_kg_m2``)."""
    section, attr, idx = _attr_path(spec.where)
    if idx is None:
        return spec.name, spec.where, spec.description
    key = f"{section}.{attr}" if section else attr
    if spec.store == "airframe" or not spec.name:  # an airframe or baseline vector
        axes_text = BASELINE_VECTOR_AXES.get(section)
        return "", key, spec.description + (f"; {axes_text}" if axes_text else "")
    axes = _ATT_AXES if section == "attitude" else _POS_AXES
    text = spec.description.rsplit(", ", 1)[0]
    return spec.name[:-1] + "{X,Y,Z}", key, f"{text}; {', '.join(axes.values())}"


def entries() -> list[tuple[ParamSpec, str, str, str]]:
    """Every table entry: the MAVLink parameters in param_index order, then the baseline
    laws' gains-file keys ([px4], [se3]), then the airframe keys in file order, each (first
    spec, name, file key, description)."""
    out: dict[tuple[str, str], tuple[ParamSpec, str, str, str]] = {}
    for spec in PARAMS + BASELINE_SPECS + AIRFRAME_SPECS:
        name, key, text = entry(spec)
        out.setdefault((spec.store, key, name), (spec, name, key, text))
    return list(out.values())


def markdown_table() -> str:
    """The README's parameter table: one row per entry (:func:`entries`)."""
    lines = [
        "| MAVLink name | file | key | unit | range | condition | PX4 | description |",
        "|---|---|---|---|---|---|---|---|",
    ]
    lines += [_row(spec, name, key, text) for spec, name, key, text in entries()]
    return "\n".join(lines) + "\n"


def main() -> None:
    """``python -m mavctl.model.schema``: print the README's parameter table."""
    sys.stdout.write(markdown_table())


if __name__ == "__main__":
    main()
