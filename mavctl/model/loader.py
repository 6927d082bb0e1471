"""Load and validate the parameter files in ``params/``: airframes and gains into
:mod:`mavctl.core.config` dataclasses, the service file into
:class:`mavctl.model.settings.ServiceSettings`.

Each file is read once with :mod:`tomllib` (:class:`mavctl.model.tomlfile.TomlFile`), checked
strictly and turned into a frozen dataclass. Every gains and service value is judged by the
schema's one check, :func:`mavctl.model.schema.check_value` (the paper's condition and the
cap), the same check PARAM_SET passes. Any problem raises :class:`ParamsError` whose
message names the file, the key (dotted, with list indices: ``actuator.f_max_N``,
``rotors[3].spin``, ``attitude.G2[1]``; indices are 0-based, so ``rotors[0]`` is the paper's
rotor 1) and the rule that was broken.
Every key is required (except the tables marked OPTIONAL), unknown keys are rejected at
every level, ints are accepted where a float is expected, bools never count as numbers, and
every number must be finite.

Frames and units are the paper's: body B is FLU (x forward, y left, z up), SI units.

Airframe file (``params/airframes/<name>.toml``)::

    name = "..."                       # string
    mass_kg = 0.7                      # m > 0 [kg]
    inertia_kg_m2 = [Jx, Jy, Jz]       # diag(J_B), J_B = Ja + nr Jr, each > 0 [kg m^2]
    gravity_m_s2 = 9.81                # g > 0 [m/s^2]

    [actuator]
    model = "speed"                    # "speed" (f = kf w^2) or "voltage" (f = kf V)
    kf = 3.13e-5                       # > 0, N/(rad/s)^2 or N/V
    ktau = 7.5e-7                      # > 0, N m/(rad/s)^2 or N m/V
    kw = 1.0                           # > 0, motor DC gain (13) [-]
    Tw_s = 0.01                        # > 0, motor time constant (13) [s]
    Jr_kg_m2 = 3.357e-5                # >= 0, rotor inertia [kg m^2]
    f_min_N = 0.2                      # 0 <= f_min_N < f_max_N [N] (11)
    f_max_N = 4.3                      # [N] (11)
    df_max_N_per_s = 205.0             # > 0, thrust rate bound (12) [N/s]
    u_max = 370.6                      # > 0, rad/s or V; thrust_from_command(u_max kw)
                                       # must reach f_max_N within 1 %

    [[rotors]]                         # an even number nr >= 4 of these
    position_m = [x, y, z]             # a_i in B [m]
    spin = "cw"                        # "cw" -> Rotor.spin = -1, "ccw" -> +1 (seen from above)

    [sensors]                          # OPTIONAL (default: a gyro, rate_source = "gyro")
    rate_source = "attitude"           # "gyro" (measured; NaN samples estimated) or
                                       # "attitude" (no rate sensor: always estimated)
    rate_filter_cutoff_hz = 20.0       # > 0, estimator low-pass cut-off [Hz]
    rate_filter_damping = 0.6          # > 0, its damping ratio [-]

    [rig]                              # OPTIONAL, voltage model only: the airframe is the
                                       # emulated Quanser 3-DOF Hover (sim.plant.quanser_rig)
    roll_limit_deg = 30.0              # in (0, 90), mechanical stop [deg]
    pitch_limit_deg = 30.0             # in (0, 90) [deg]
    spring_stiffness_Nm_per_rad = [k_roll, k_pitch]   # >= 0, restoring spring [N m/rad]
    spring_damping_Nms_per_rad = [c_roll, c_pitch]    # >= 0, its damping [N m s/rad]
    friction_Nms_per_rad = [bx, by, bz]               # >= 0, viscous pivot friction
    encoder_counts_per_rev = 8192      # integer >= 1 [counts/rev]
    glitch_rate_per_s = 2.0            # >= 0, <= measurement rate, per channel [1/s]
    glitch_size_counts = 20            # integer >= 1, largest glitch [counts]
    measurement_rate_hz = 500.0        # > 0, encoder sample rate [Hz]

    [battery]                          # OPTIONAL (default: no pack modelled, none
                                       # reported), not with [rig] (a bench supply)
    cells = 3                          # integer in [1, 16], series cells S
    capacity_mAh = 1500.0              # > 0, rated charge [mAh]
    internal_resistance_ohm = 0.045    # >= 0, pack series resistance R [ohm]
    cell_full_V = 4.2                  # > cell_empty_V, cell OCV at 100 % charge [V]
    cell_empty_V = 3.3                 # > 0, cell OCV at 0 % charge [V]
    efficiency = 0.7                   # in (0, 1], motor + ESC, shaft / electrical [-]
    avionics_W = 2.0                   # >= 0, constant base load [W]

The rotor layout must give a Gamma (18) of rank 4, otherwise the collective thrust and the
three torques are not independently controllable.

Gains file (``params/gains/<name>.toml``)::

    name = "..."
    attitude_rate_hz = 1000.0          # > 0 [Hz]
    position_rate_hz = 100.0           # > 0, <= attitude rate, attitude/position an integer

    [attitude]                         # law (28), (32), (46); vectors are diagonals
    L1 = [..3]   L2 = [..3]            # each component > 0
    G1 = [..3]                         # each component > 1
    G2 = [..3]                         # each component in (1, 2)
    C1 = [..3]   C2 = [..3]            # each component > 0
    rho_T_Nm = 0.0866                  # > 0 [N m]
    delta = 0.01                       # > 0 [-]

    [position]                         # law (53), (54), (46)
    L3, L4 (> 0), G3 (> 1), G4 (in (1, 2)), C3, C4 (> 0), rho_F_N (> 0) [N], delta (> 0) [m]

    [px4]                              # OPTIONAL: the px4 baseline law (default: PX4's
                                       # defaults); every key of Px4CascadeGains
    [se3]                              # OPTIONAL: the se3 baseline law; kp_pos, kd_pos,
                                       # kp_att, kd_att (3-vectors, > 0)

    Caps (the paper has no upper bounds): G1, G3 <= 5, the rates <= 10 kHz, every other
    gain <= 1e6 (the table: ``python -m mavctl.model.schema``).

Service file (``params/service.toml``): one key per service parameter, its MAVLink name
(``MPC_XY_CRUISE = 2.0``); every key required; enums are integers (schema: mavctl.model.schema).

The dataclasses' ``source`` field is set to the path of the file that was loaded.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import Any

import numpy as np

from mavctl.core.config import (
    Actuator,
    ActuatorModel,
    Airframe,
    AttitudeGains,
    BatteryPack,
    Gains,
    PositionGains,
    Px4CascadeGains,
    RateSource,
    RigParams,
    Rotor,
    Se3Gains,
    Sensors,
    Vec3,
)
from mavctl.core.effectiveness import gamma_matrix
from mavctl.model.schema import (
    AIRFRAME_BY_KEY,
    BASELINE_BY_KEY,
    GAINS_BY_KEY,
    SERVICE_SPECS,
    ParamSpec,
    Value,
    check_value,
    rates_file_reason,
    service_from,
)
from mavctl.model.settings import ServiceSettings
from mavctl.model.tomlfile import ParamsError, TomlFile, describe

__all__ = [
    "PARAMS_DIR",
    "PARAMS_KINDS",
    "SERVICE_FILE",
    "ParamsError",
    "available_params",
    "load_airframe",
    "load_gains",
    "load_service_settings",
    "resolve_params_path",
]


def _params_dir() -> Path:
    """``mavctl/params`` in an installed wheel (pyproject maps params/ there), else the
    source tree's ``params/`` (a checkout, an editable install)."""
    package = Path(__file__).resolve().parents[1]
    installed = package / "params"
    return installed if installed.is_dir() else package.parent / "params"


PARAMS_DIR: Path = _params_dir()
"""The ``params/`` folder (``airframes/``, ``gains/`` and ``missions/`` below it)."""

PARAMS_SUFFIX = {"airframes": ".toml", "gains": ".toml", "missions": ".plan"}
PARAMS_KINDS = tuple(PARAMS_SUFFIX)

SERVICE_FILE: Path = PARAMS_DIR / "service.toml"
"""The default service settings file."""

_SPINS = {"cw": -1, "ccw": +1}
_THRUST_REACH_TOL = 0.01  # thrust at u_max must reach f_max_N within 1 %

_AIRFRAME_KEYS = ("name", "mass_kg", "inertia_kg_m2", "gravity_m_s2", "actuator", "rotors")
_ACTUATOR_KEYS = (
    "model",
    "kf",
    "ktau",
    "kw",
    "Tw_s",
    "Jr_kg_m2",
    "f_min_N",
    "f_max_N",
    "df_max_N_per_s",
    "u_max",
)
_ROTOR_KEYS = ("position_m", "spin")
_AIRFRAME_OPTIONAL = ("sensors", "rig", "battery")
_SENSORS_KEYS = ("rate_source", "rate_filter_cutoff_hz", "rate_filter_damping")
_RIG_KEYS = (
    "roll_limit_deg",
    "pitch_limit_deg",
    "spring_stiffness_Nm_per_rad",
    "spring_damping_Nms_per_rad",
    "friction_Nms_per_rad",
    "encoder_counts_per_rev",
    "glitch_rate_per_s",
    "glitch_size_counts",
    "measurement_rate_hz",
)
_BATTERY_KEYS = (
    "cells",
    "capacity_mAh",
    "internal_resistance_ohm",
    "cell_full_V",
    "cell_empty_V",
    "efficiency",
    "avionics_W",
)
_GAINS_KEYS = ("name", "attitude_rate_hz", "position_rate_hz", "attitude", "position")
_BASELINE_TABLES = {"px4": Px4CascadeGains, "se3": Se3Gains}  # OPTIONAL tables
_ATTITUDE_KEYS = ("L1", "L2", "G1", "G2", "C1", "C2", "rho_T_Nm", "delta")
_POSITION_KEYS = ("L3", "L4", "G3", "G4", "C3", "C4", "rho_F_N", "delta")


# --------------------------------------------------------------------------- airframes


def load_airframe(path: str | Path) -> Airframe:
    """Read, validate and return the airframe in the TOML file ``path`` (schema above)."""
    f = TomlFile(Path(path))
    data = f.read()
    f.keys(data, "", _AIRFRAME_KEYS, _AIRFRAME_OPTIONAL)

    name = f.string("name", data["name"])
    mass = _checked(f, AIRFRAME_BY_KEY, "mass_kg", f.number("mass_kg", data["mass_kg"]))
    inertia = f.vec3("inertia_kg_m2", data["inertia_kg_m2"])
    for i, x in enumerate(inertia):
        _checked(f, AIRFRAME_BY_KEY, f"inertia_kg_m2[{i}]", x)
    gravity = _checked(
        f, AIRFRAME_BY_KEY, "gravity_m_s2", f.number("gravity_m_s2", data["gravity_m_s2"])
    )
    actuator = _actuator(f, f.table("actuator", data["actuator"]))
    rotors = _rotors(f, f.array_of_tables("rotors", data["rotors"]))

    sensors = _sensors(f, f.table("sensors", data["sensors"])) if "sensors" in data else Sensors()
    rig = _rig(f, f.table("rig", data["rig"]), actuator) if "rig" in data else None
    battery = _battery(f, f.table("battery", data["battery"])) if "battery" in data else None
    if battery is not None and rig is not None:
        raise f.error("battery", "the emulated Quanser rig has a bench supply, not a pack")

    airframe = Airframe(
        name=name,
        mass_kg=mass,
        inertia_kg_m2=inertia,
        gravity_m_s2=gravity,
        actuator=actuator,
        rotors=rotors,
        source=str(f.path),
        sensors=sensors,
        rig=rig,
        battery=battery,
    )
    rank = int(np.linalg.matrix_rank(gamma_matrix(airframe)))
    if rank != 4:
        raise f.error(
            "rotors",
            f"Gamma (18) has rank {rank}, must be 4: with this rotor layout and these spins "
            "the collective thrust and the three torques are not independently controllable",
        )
    return airframe


def _actuator(f: TomlFile, t: dict[str, Any]) -> Actuator:
    p = "actuator"
    f.keys(t, p, _ACTUATOR_KEYS)

    model_text = f.string(f"{p}.model", t["model"])
    try:
        model = ActuatorModel(model_text)
    except ValueError:
        choices = " or ".join(f'"{m.value}"' for m in ActuatorModel)
        raise f.error(f"{p}.model", f"must be {choices} (got {model_text!r})") from None

    num = {k: f.number(f"{p}.{k}", t[k]) for k in _ACTUATOR_KEYS if k != "model"}
    for k in ("kf", "ktau", "kw", "Tw_s", "df_max_N_per_s", "u_max", "Jr_kg_m2", "f_min_N"):
        _checked(f, AIRFRAME_BY_KEY, f"{p}.{k}", num[k])
    f_min, f_max = num["f_min_N"], num["f_max_N"]
    if not f_max > f_min:
        raise f.error(f"{p}.f_max_N", f"must be > f_min_N (got {f_max} <= {f_min})")
    _checked(f, AIRFRAME_BY_KEY, f"{p}.f_max_N", f_max)  # > 0: implied by f_min_N >= 0

    actuator = Actuator(model=model, **num)
    reach = actuator.thrust_from_command(actuator.u_max * actuator.kw)
    if reach < (1.0 - _THRUST_REACH_TOL) * f_max:
        unit = "rad/s" if model is ActuatorModel.SPEED else "V"
        needed = actuator.command_for_thrust((1.0 - _THRUST_REACH_TOL) * f_max)
        raise f.error(
            f"{p}.u_max",
            f"steady thrust at u_max, thrust_from_command(u_max * kw) = {reach:.6g} N, "
            f"must reach f_max_N = {f_max:.6g} N within 1 % "
            f"(got u_max = {actuator.u_max:g} {unit}, needs >= {needed:.6g} {unit})",
        )
    return actuator


def _rotors(f: TomlFile, tables: list[dict[str, Any]]) -> tuple[Rotor, ...]:
    nr = len(tables)
    if nr < 4:
        raise f.error("rotors", f"rotor count must be >= 4 (got {nr})")
    if nr % 2:
        raise f.error("rotors", f"rotor count must be even (got {nr})")
    rotors = []
    for i, t in enumerate(tables):
        p = f"rotors[{i}]"
        f.keys(t, p, _ROTOR_KEYS)
        position = f.vec3(f"{p}.position_m", t["position_m"])
        spin_text = f.string(f"{p}.spin", t["spin"])
        if spin_text not in _SPINS:
            raise f.error(f"{p}.spin", f'must be "cw" or "ccw" (got {spin_text!r}; rotor {i + 1})')
        rotors.append(Rotor(position_B_m=position, spin=_SPINS[spin_text]))
    return tuple(rotors)


def _sensors(f: TomlFile, t: dict[str, Any]) -> Sensors:
    p = "sensors"
    f.keys(t, p, _SENSORS_KEYS)
    text = f.string(f"{p}.rate_source", t["rate_source"])
    try:
        source = RateSource(text)
    except ValueError:
        choices = " or ".join(f'"{s.value}"' for s in RateSource)
        raise f.error(f"{p}.rate_source", f"must be {choices} (got {text!r})") from None
    cutoff, damping = (
        _checked(f, AIRFRAME_BY_KEY, f"{p}.{k}", f.number(f"{p}.{k}", t[k]))
        for k in ("rate_filter_cutoff_hz", "rate_filter_damping")
    )
    return Sensors(source, cutoff, damping)


def _rig(f: TomlFile, t: dict[str, Any], actuator: Actuator) -> RigParams:
    p = "rig"
    f.keys(t, p, _RIG_KEYS)
    if actuator.model is not ActuatorModel.VOLTAGE:
        raise f.error(p, 'the emulated Quanser rig needs actuator.model = "voltage"')
    limits = {}
    for k in ("roll_limit_deg", "pitch_limit_deg"):
        x = _checked(f, AIRFRAME_BY_KEY, f"{p}.{k}", f.number(f"{p}.{k}", t[k]))
        limits[k] = math.radians(x)
    pair = {}
    for k in ("spring_stiffness_Nm_per_rad", "spring_damping_Nms_per_rad"):
        v = t[k]
        if not isinstance(v, list) or len(v) != 2:
            raise f.error(f"{p}.{k}", f"must be [roll, pitch], 2 numbers (got {describe(v)})")
        pair[k] = tuple(
            _checked(f, AIRFRAME_BY_KEY, f"{p}.{k}[{i}]", f.number(f"{p}.{k}[{i}]", x))
            for i, x in enumerate(v)
        )
    friction = f.vec3(f"{p}.friction_Nms_per_rad", t["friction_Nms_per_rad"])
    for i, x in enumerate(friction):
        _checked(f, AIRFRAME_BY_KEY, f"{p}.friction_Nms_per_rad[{i}]", x)
    ints = {}
    for k in ("encoder_counts_per_rev", "glitch_size_counts"):
        v, spec = t[k], AIRFRAME_BY_KEY[f"{p}.{k}"]
        if isinstance(v, bool) or not isinstance(v, int) or check_value(spec, v) is not None:
            raise f.error(f"{p}.{k}", f"must be an integer {spec.rule.text} (got {describe(v)})")
        ints[k] = v
    rate, glitches = (
        _checked(f, AIRFRAME_BY_KEY, f"{p}.{k}", f.number(f"{p}.{k}", t[k]))
        for k in ("measurement_rate_hz", "glitch_rate_per_s")
    )
    if glitches > rate:
        raise f.error(
            f"{p}.glitch_rate_per_s", f"must be <= measurement_rate_hz (got {glitches} > {rate})"
        )
    return RigParams(
        roll_limit_rad=limits["roll_limit_deg"],
        pitch_limit_rad=limits["pitch_limit_deg"],
        spring_stiffness_Nm_per_rad=pair["spring_stiffness_Nm_per_rad"],  # type: ignore[arg-type]
        spring_damping_Nms_per_rad=pair["spring_damping_Nms_per_rad"],  # type: ignore[arg-type]
        friction_Nms_per_rad=friction,
        encoder_counts_per_rev=ints["encoder_counts_per_rev"],
        glitch_rate_per_s=glitches,
        glitch_size_counts=ints["glitch_size_counts"],
        measurement_rate_hz=rate,
    )


def _battery(f: TomlFile, t: dict[str, Any]) -> BatteryPack:
    p = "battery"
    f.keys(t, p, _BATTERY_KEYS)
    v, spec = t["cells"], AIRFRAME_BY_KEY[f"{p}.cells"]
    if isinstance(v, bool) or not isinstance(v, int) or check_value(spec, v) is not None:
        raise f.error(f"{p}.cells", f"must be an integer {spec.rule.text} (got {describe(v)})")
    num = {
        k: _checked(f, AIRFRAME_BY_KEY, f"{p}.{k}", f.number(f"{p}.{k}", t[k]))
        for k in _BATTERY_KEYS
        if k != "cells"
    }
    if not num["cell_full_V"] > num["cell_empty_V"]:
        raise f.error(
            f"{p}.cell_full_V",
            f"must be > cell_empty_V (got {num['cell_full_V']} <= {num['cell_empty_V']})",
        )
    return BatteryPack(cells=v, **num)


# --------------------------------------------------------------------------- gains


def load_gains(path: str | Path) -> Gains:
    """Read, validate and return the controller gains in the TOML file ``path``. Every value
    is judged by :func:`mavctl.model.schema.check_value` (the paper's condition and the cap)
    under its file key, the loop rates also by :func:`mavctl.model.schema.rates_fault`."""
    f = TomlFile(Path(path))
    data = f.read()
    f.keys(data, "", _GAINS_KEYS, optional=tuple(_BASELINE_TABLES))

    name = f.string("name", data["name"])
    att_hz = _checked(
        f, GAINS_BY_KEY, "attitude_rate_hz", f.number("attitude_rate_hz", data["attitude_rate_hz"])
    )
    pos_hz = _checked(
        f, GAINS_BY_KEY, "position_rate_hz", f.number("position_rate_hz", data["position_rate_hz"])
    )
    reason = rates_file_reason(att_hz, pos_hz)
    if reason is not None:
        raise f.error("position_rate_hz", reason)

    a = f.table("attitude", data["attitude"])
    f.keys(a, "attitude", _ATTITUDE_KEYS)
    attitude = AttitudeGains(**_law(f, "attitude", a, _ATTITUDE_KEYS))
    q = f.table("position", data["position"])
    f.keys(q, "position", _POSITION_KEYS)
    position = PositionGains(**_law(f, "position", q, _POSITION_KEYS))
    baselines = {
        section: _baseline(f, section, kind, data[section])
        for section, kind in _BASELINE_TABLES.items()
        if section in data
    }

    return Gains(
        name=name,
        attitude=attitude,
        position=position,
        attitude_rate_hz=att_hz,
        position_rate_hz=pos_hz,
        source=str(f.path),
        **baselines,
    )


def _baseline(f: TomlFile, section: str, kind: type, value: Any) -> Any:
    """A baseline law's gains table ([px4] or [se3]): every field of ``kind`` required, each
    judged by check_value under its file key (mavctl.model.schema.BASELINE_BY_KEY)."""
    t = f.table(section, value)
    names = tuple(x.name for x in dataclasses.fields(kind))
    f.keys(t, section, names)
    out: dict[str, Any] = {}
    for n in names:
        key = f"{section}.{n}"
        if f"{key}[0]" in BASELINE_BY_KEY:
            v = f.vec3(key, t[n])
            for i, x in enumerate(v):
                _checked(f, BASELINE_BY_KEY, f"{key}[{i}]", x)
            out[n] = v
        else:
            out[n] = _checked(f, BASELINE_BY_KEY, key, f.number(key, t[n]))
    if section == "px4" and not out["thr_min"] < out["thr_max"]:
        got = f"got {out['thr_min']} >= {out['thr_max']}"
        raise f.error("px4.thr_min", f"must be < thr_max ({got})")
    return kind(**out)


def _checked(f: TomlFile, by_key: dict[str, ParamSpec], key: str, x: float) -> float:
    """x, if the schema accepts it as the value at file key ``key`` (``by_key``: the
    schema's entries of that kind of file, GAINS_BY_KEY or AIRFRAME_BY_KEY)."""
    reason = check_value(by_key[key], x)
    if reason is not None:
        raise f.error(key, reason)
    return x


def _law(
    f: TomlFile, prefix: str, t: dict[str, Any], names: tuple[str, ...]
) -> dict[str, Vec3 | float]:
    """The gains of one law, ``names`` in file order: the 3-vectors (diagonals) first read
    (so a malformed vector is named before a value breaks a rule), then every entry checked."""
    keys = {n: f"{prefix}.{n}" for n in names}
    vectors = {n: f.vec3(k, t[n]) for n, k in keys.items() if f"{k}[0]" in GAINS_BY_KEY}
    out: dict[str, Vec3 | float] = {}
    for n, key in keys.items():
        if n in vectors:
            for i, x in enumerate(vectors[n]):
                _checked(f, GAINS_BY_KEY, f"{key}[{i}]", x)
            out[n] = vectors[n]
        else:
            out[n] = _checked(f, GAINS_BY_KEY, key, f.number(key, t[n]))
    return out


def load_service_settings(path: str | Path = SERVICE_FILE) -> ServiceSettings:
    """Read and validate a service file (keys: the service parameters' names, all required,
    no others; values judged by :func:`mavctl.model.schema.check_value`). Raises ParamsError
    "path: KEY: rule"."""
    f = TomlFile(Path(path))
    data = f.read()
    f.keys(data, "", [spec.name for spec in SERVICE_SPECS])
    values: dict[str, Value] = {}
    for spec in SERVICE_SPECS:
        raw = data[spec.name]
        x: Value = f.integer(spec.name, raw) if spec.type is int else f.number(spec.name, raw)
        reason = check_value(spec, x)
        if reason is not None:
            raise f.error(spec.name, reason)
        values[spec.name] = x
    return service_from(values)


# --------------------------------------------------------------------------- names


def available_params(kind: str) -> list[str]:
    """Bare names (file stems) of the files in ``PARAMS_DIR / kind``, sorted."""
    _check_kind(kind)
    folder = PARAMS_DIR / kind
    suffix = PARAMS_SUFFIX[kind]
    return sorted(p.stem for p in folder.glob(f"*{suffix}")) if folder.is_dir() else []


def resolve_params_path(name_or_path: str | Path, kind: str) -> Path:
    """Path of a parameter file given as a path or as a bare name like ``"quad_x"``.

    ``kind`` is ``"airframes"``, ``"gains"`` or ``"missions"``. An existing file path is
    returned as given; otherwise a bare name (no directory part, the kind's suffix
    ``PARAMS_SUFFIX`` optional: ``.toml``, missions ``.plan``) is looked up in
    ``PARAMS_DIR / kind``. Raises ParamsError listing the available names if neither exists.
    """
    _check_kind(kind)
    given = Path(name_or_path)
    if given.is_file():
        return given
    if given.name == str(name_or_path) and given.name not in ("", ".", ".."):
        suffix = PARAMS_SUFFIX[kind]
        stem = given.name.removesuffix(suffix)
        candidate = PARAMS_DIR / kind / f"{stem}{suffix}"
        if candidate.is_file():
            return candidate
    names = ", ".join(available_params(kind)) or "(none)"
    raise ParamsError(
        f"{name_or_path}: no such {kind} file, and not a name in {PARAMS_DIR / kind} "
        f"(available: {names})"
    )


def _check_kind(kind: str) -> None:
    if kind not in PARAMS_KINDS:
        raise ParamsError(f"kind must be one of {', '.join(PARAMS_KINDS)} (got {kind!r})")
