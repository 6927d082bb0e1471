"""The MAVLink parameter service: every user-settable value as a named MAVLink parameter.

Pure logic (no sockets, no clocks): :class:`ParameterServer` takes received messages and an
explicit time ``now_s`` and returns the pymavlink message objects to send, like
:class:`sim.service.simulator.SimVehicle`. The table :data:`PARAMS` is the single description of
every
parameter: name, unit, description, type, default, validation rule and where it lives.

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

================  =====  =============================================  =======  =================
name              unit   meaning                                        default  rule
================  =====  =============================================  =======  =================
ATT_L1_{X,Y,Z}    -      Lambda_1 (28)                                  file     > 0
ATT_L2_{X,Y,Z}    s^G2   Lambda_2 (28)                                  file     > 0
ATT_G1_{X,Y,Z}    -      Gamma_1 (28)                                   file     > 1
ATT_G2_{X,Y,Z}    -      Gamma_2 (28)                                   file     in (1, 2)
ATT_C1_{X,Y,Z}    1/s^2  C1, reaching law (32)                          file     > 0
ATT_C2_{X,Y,Z}    1/s^2  C2, reaching law (32)                          file     > 0
ATT_RHO_T         N m    rho_T, torque disturbance bound (3)            file     > 0
ATT_DELTA         -      delta, chattering attenuation (46)             file     > 0
POS_L3_{X,Y,Z}    -      Lambda_3 (53)                                  file     > 0
POS_L4_{X,Y,Z}    s^G4   Lambda_4 (53)                                  file     > 0
POS_G3_{X,Y,Z}    -      Gamma_3 (53)                                   file     > 1
POS_G4_{X,Y,Z}    -      Gamma_4 (53)                                   file     in (1, 2)
POS_C3_{X,Y,Z}    m/s^2  C3, reaching law (54)                          file     > 0
POS_C4_{X,Y,Z}    1/s^2  C4, reaching law (54)                          file     > 0
POS_RHO_F         N      rho_F, force disturbance bound (8)             file     > 0
POS_DELTA         m      delta, chattering attenuation (46)             file     > 0
LOOP_ATT_HZ       Hz     attitude + allocation loop rate (restart)      file     > 0, see below
LOOP_POS_HZ       Hz     position loop rate (restart)                   file     > 0, see below
MPC_XY_CRUISE     m/s    horizontal cruise speed                        2.0      [0.1, 20]
MPC_TKO_SPEED     m/s    takeoff climb speed                            1.0      [0.1, 5]
MPC_LAND_SPEED    m/s    landing descent speed                          0.5      [0.1, 5]
MIS_TAKEOFF_ALT   m      takeoff height above home                      2.5      [0.1, 80]
RTL_RETURN_ALT    m      minimum return height above home               5.0      [0, 150]
NAV_ACC_RAD       m      waypoint acceptance radius                     0.5      [0.05, 200]
COM_DISARM_LAND   s      auto-disarm delay after landing                2.0      [-1, 20], < 0 off
COM_DISARM_PRFLT  s      auto-disarm if armed, no takeoff               10.0     [-1, 60], < 0 off
COM_OF_LOSS_T     s      offboard setpoint loss timeout                 1.0      [0.1, 60]
COM_OBL_ACT       enum   offboard loss: 0 land, 1 hold, 2 RTL           2 (RTL)  0, 1, 2
COM_DL_LOSS_T     s      GCS link (HEARTBEAT) loss timeout              10.0     [1, 300]
NAV_DLL_ACT       enum   GCS loss: 0 off, 1 hold, 2 RTL, 3 land         2 (RTL)  0, 1, 2, 3
GF_MAX_HOR_DIST   m      fence: max horizontal distance                 100.0    [0, 10000], 0 off
GF_MAX_VER_DIST   m      fence: max height above home                   50.0     [0, 10000], 0 off
GF_ACTION         enum   breach: 0 none, 1 warn, 2 hold, 3 RTL, 5 land  3 (RTL)  0, 1, 2, 3, 5
MAV_SYS_ID        -      MAVLink system id (read-only)                  --sysid  read-only
================  =====  =============================================  =======  =================

Loop rates: LOOP_POS_HZ <= LOOP_ATT_HZ and LOOP_ATT_HZ / LOOP_POS_HZ an integer, the rules
of :func:`mavctl.model.loader.load_gains`. A rate change is refused if it breaks them, so going
from 1000/200 to 300/100 Hz means setting LOOP_POS_HZ first (1000/100, then 300/100; the
other order passes through 300/200 and is refused). Both are flagged ``restart``: see
:attr:`ParameterServer.restart_pending`.

Enum values are PX4's: COM_OBL_ACT 0 land, 1 hold, 2 return (PX4 also has -1 disabled,
3 terminate, 4 lockdown: not offered); NAV_DLL_ACT 0 disabled, 1 hold, 2 return, 3 land
(PX4's 5 terminate, 6 lockdown not offered); GF_ACTION 0 none, 1 warning, 2 hold, 3 return,
5 land (PX4's 4 terminate not offered). Defaults differ from PX4 where a small simulated or
lab vehicle needs it (speeds, altitudes, radius, fence on) and COM_OBL_ACT defaults to RTL
(PX4: land): home, the local origin, is always known here, and every failsafe of this service
defaults to a return so one rule covers them all.

Where values live: gains in a gains file (params/gains/*.toml, schema of mavctl.model.loader; the
key is ``ParamSpec.where``, e.g. ``attitude.L1[0]``); service settings in a service file
(``params/service.toml`` is the default; its keys are the parameter names); MAV_SYS_ID in the
server (the service's --sysid). :meth:`ParameterServer.save` writes both files, each
readable again by :func:`mavctl.model.loader.load_gains` and :func:`load_service_settings`.

Protocol (https://mavlink.io/en/services/parameter.html)
    Addressing: PARAM_* requests addressed to (sysid or 0, compid or 0) are served; others,
    and our own echoes, are ignored. Every answer is a PARAM_VALUE, which has no target: the
    service must send it to every GCS peer (that is the "broadcast" the spec asks for).
    PARAM_REQUEST_LIST: streams every PARAM_VALUE (param_count = len(PARAMS), param_index
        0..n-1 in table order), paced at ``list_rate_hz`` (200/s: 0.3 s for the table,
        about 7 kB/s) through :meth:`ParameterServer.tick`; the first one goes out at once.
        A new request restarts the stream. ``list_rate_hz=None`` sends all in one answer
        (fine on UDP/localhost, not on a telemetry radio).
    PARAM_REQUEST_READ: param_index >= 0 reads by index (the name is ignored), otherwise by
        name. Unknown name or index: no PARAM_VALUE (the spec has no negative answer), a
        STATUSTEXT WARNING "unknown param: NAME", as the spec recommends (PX4: INFO).
    PARAM_SET: validated, applied, answered with PARAM_VALUE of the new value. Refused
        (rule broken, non-finite, non-integral value for an int, read-only, or vetoed by
        ``on_change``): PARAM_VALUE with the OLD value and a STATUSTEXT WARNING
        "NAME: reason" (<= 50 chars). Unknown name: STATUSTEXT only. ``param_type`` of the
        request is not trusted (ArduPilot-like): the table's type decides.
Encoding (``encoding=``, :class:`ParamEncoding`): floats are MAV_PARAM_TYPE_REAL32; enums and
ids MAV_PARAM_TYPE_INT32. C_CAST (the default) puts the integer's value in the float field
(2 -> 2.0, ArduPilot's way); a PARAM_SET of an int parameter must then carry an integral
value (2.0; 2.5 or a byte-wise 2 = 2.8e-45 are refused as non-integral). BYTEWISE puts the
integer's 32 bits in the float field (PX4's way, what QGroundControl and MAVSDK do for a
vehicle whose HEARTBEAT says MAV_AUTOPILOT_PX4). The service must announce its choice in
AUTOPILOT_VERSION.capabilities with :func:`param_capabilities` (C_CAST: PARAM_ENCODE_C_CAST
plus the deprecated PARAM_FLOAT it replaces; BYTEWISE: PARAM_ENCODE_BYTEWISE).
A float from the wire is float32: it is stored as the shortest decimal that rounds to the same
float32 (1.01 is stored as 1.01, not 1.0099999904632568), and a write whose float32 equals the
current value's float32 keeps the current value (a GCS writing back what it read changes
nothing).
"""

from __future__ import annotations

import json
import math
import os
import struct
import tempfile
from collections.abc import Callable, Iterable
from dataclasses import dataclass, fields, replace
from enum import IntEnum, StrEnum
from pathlib import Path
from typing import Any

import numpy as np

from mavctl.core.config import AttitudeGains, Gains, PositionGains
from mavctl.link.dialect import mavlink

# The loader's own file reading and error plumbing, reused so that a service file reports
# problems exactly as a gains or airframe file does ("path: key: rule").
from mavctl.model.loader import _RATE_RATIO_TOL, PARAMS_DIR, ParamsError, _describe, _File

__all__ = [
    "LIST_RATE_HZ",
    "PARAMS",
    "PARAM_CAPABILITIES",
    "ParamEncoding",
    "SERVICE_FILE",
    "FenceAction",
    "LinkLossAction",
    "OffboardLossAction",
    "ParamRejected",
    "ParamSpec",
    "ParameterServer",
    "Rule",
    "ServiceSettings",
    "format_gains",
    "format_service_settings",
    "load_service_settings",
    "param_capabilities",
    "param_index",
    "save_gains",
    "save_service_settings",
]

Message = Any  # a pymavlink MAVLink_message
Value = float | int

SERVICE_FILE: Path = PARAMS_DIR / "service.toml"
"""The default service settings file."""

LIST_RATE_HZ = 200.0  # PARAM_REQUEST_LIST: PARAM_VALUEs per second
MAX_BURST = 20  # at most this many PARAM_VALUEs per tick (no catch-up burst after a stall)
PARAM_ID_LEN = 16
STATUSTEXT_LEN = 50
FLOAT32_MAX = float(np.finfo(np.float32).max)


class ParamEncoding(StrEnum):
    """How an INT32 parameter travels in the float param_value field (see the module)."""

    C_CAST = "c_cast"  # 2 -> 2.0 (ArduPilot; MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST)
    BYTEWISE = "bytewise"  # 2 -> the float whose bits are 0x00000002 (PX4)


def param_capabilities(encoding: ParamEncoding | str = ParamEncoding.C_CAST) -> int:
    """The AUTOPILOT_VERSION.capabilities bits that announce this parameter service."""
    if ParamEncoding(encoding) is ParamEncoding.BYTEWISE:
        return mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    return (
        mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_FLOAT
        | mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    )


PARAM_CAPABILITIES = param_capabilities(ParamEncoding.C_CAST)
"""The capability bits of the default (C-cast) encoding."""


# --------------------------------------------------------------------------- settings


class OffboardLossAction(IntEnum):
    """COM_OBL_ACT, PX4's values (PX4's -1 disabled, 3 terminate, 4 lockdown not offered)."""

    LAND = 0
    HOLD = 1
    RTL = 2


class LinkLossAction(IntEnum):
    """NAV_DLL_ACT, PX4's values (PX4's 5 terminate, 6 lockdown not offered)."""

    DISABLED = 0
    HOLD = 1
    RTL = 2
    LAND = 3


class FenceAction(IntEnum):
    """GF_ACTION, PX4's values (PX4's 4 terminate not offered)."""

    NONE = 0
    WARN = 1
    HOLD = 2
    RTL = 3
    LAND = 5


@dataclass(frozen=True)
class ServiceSettings:
    """The service's settings (the defaults are the table's). Units are in the field names;
    heights are above home, distances from home; a negative disarm delay turns it off; a
    zero fence distance turns that fence off."""

    cruise_speed_m_s: float = 2.0  # MPC_XY_CRUISE
    takeoff_speed_m_s: float = 1.0  # MPC_TKO_SPEED
    land_speed_m_s: float = 0.5  # MPC_LAND_SPEED
    takeoff_alt_m: float = 2.5  # MIS_TAKEOFF_ALT
    rtl_return_alt_m: float = 5.0  # RTL_RETURN_ALT
    acceptance_radius_m: float = 0.5  # NAV_ACC_RAD
    disarm_land_delay_s: float = 2.0  # COM_DISARM_LAND
    disarm_preflight_s: float = 10.0  # COM_DISARM_PRFLT
    offboard_loss_timeout_s: float = 1.0  # COM_OF_LOSS_T
    offboard_loss_action: OffboardLossAction = OffboardLossAction.RTL  # COM_OBL_ACT
    gcs_loss_timeout_s: float = 10.0  # COM_DL_LOSS_T
    gcs_loss_action: LinkLossAction = LinkLossAction.RTL  # NAV_DLL_ACT
    fence_max_hor_dist_m: float = 100.0  # GF_MAX_HOR_DIST
    fence_max_ver_dist_m: float = 50.0  # GF_MAX_VER_DIST
    fence_action: FenceAction = FenceAction.RTL  # GF_ACTION


# --------------------------------------------------------------------------- the table


@dataclass(frozen=True)
class Rule:
    """A value rule: the interval lo..hi (either end open or absent), or a set of choices.
    Its wording is mavctl.model.loader': "must be > 0 (got 0.0)", "must be in (1, 2) (got 2.0)"."""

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

    def check(self, x: Value) -> str | None:
        """None if x obeys the rule, else the reason ("must be ... (got x)")."""
        return None if self.ok(x) else f"must be {self.text} (got {x!r})"


def _gt(lo: float) -> Rule:
    return Rule(lo=lo, lo_open=True)


def _in(lo: float, hi: float) -> Rule:
    return Rule(lo=lo, hi=hi)


@dataclass(frozen=True)
class ParamSpec:
    """One parameter.

    name: the MAVLink param_id (<= 16 chars). unit: SI unit, "-" dimensionless, "enum".
    type: float (MAV_PARAM_TYPE_REAL32) or int (MAV_PARAM_TYPE_INT32).
    default: the built-in default; None for the gains (their default is the gains file).
    rule: what a value must obey (cross-parameter rules: the loop rates, see the module).
    store: "gains", "service" or "system" (read-only, owned by the server).
    where: the key in the file it lives in ("attitude.L1[0]" in a gains file, the name itself
        in a service file) or, for "system", what sets it.
    field: the attribute: "attitude.L1[0]" of Gains, "cruise_speed_m_s" of ServiceSettings.
    restart: the running loop must be rebuilt to apply it (the loop rates).
    enum: the IntEnum of an enum parameter (its members are the choices).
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

    @property
    def mav_type(self) -> int:
        return mavlink.MAV_PARAM_TYPE_INT32 if self.type is int else mavlink.MAV_PARAM_TYPE_REAL32

    @property
    def read_only(self) -> bool:
        return self.store == "system"


_ATT_AXES = {"X": "x_B (roll)", "Y": "y_B (pitch)", "Z": "z_B (yaw)"}
_POS_AXES = {"X": "x_G (north)", "Y": "y_G (west)", "Z": "z_G (up)"}
# symbol -> (unit, description, rule); G1/G3 > 1 and G2/G4 in (1, 2) as in mavctl.model.loader
_LAW_SYMBOLS: dict[str, tuple[str, str, Rule]] = {
    "L1": ("-", "Lambda_1 (28)", _gt(0.0)),
    "L2": ("s^G2", "Lambda_2 (28)", _gt(0.0)),
    "G1": ("-", "Gamma_1 (28), exponent of p", _gt(1.0)),
    "G2": ("-", "Gamma_2 (28), exponent of pdot", Rule(1.0, 2.0, True, True)),
    "C1": ("1/s^2", "C1 (32), weight of Psi", _gt(0.0)),
    "C2": ("1/s^2", "C2 (32), weight of Sa", _gt(0.0)),
    "L3": ("-", "Lambda_3 (53)", _gt(0.0)),
    "L4": ("s^G4", "Lambda_4 (53)", _gt(0.0)),
    "G3": ("-", "Gamma_3 (53), exponent of rtilde", _gt(1.0)),
    "G4": ("-", "Gamma_4 (53), exponent of vtilde", Rule(1.0, 2.0, True, True)),
    "C3": ("m/s^2", "C3 (54), weight of Psi", _gt(0.0)),
    "C4": ("1/s^2", "C4 (54), weight of Sp", _gt(0.0)),
}


def _gain_specs() -> list[ParamSpec]:
    specs: list[ParamSpec] = []
    laws = (
        ("ATT", "attitude", ("L1", "L2", "G1", "G2", "C1", "C2"), _ATT_AXES),
        ("POS", "position", ("L3", "L4", "G3", "G4", "C3", "C4"), _POS_AXES),
    )
    for prefix, section, symbols, axes in laws:
        for sym in symbols:
            unit, text, rule = _LAW_SYMBOLS[sym]
            for i, (axis, axis_text) in enumerate(axes.items()):
                key = f"{section}.{sym}[{i}]"
                specs.append(
                    ParamSpec(
                        f"{prefix}_{sym}_{axis}",
                        unit,
                        f"{text}, {axis_text}",
                        float,
                        None,
                        rule,
                        "gains",
                        key,
                        key,
                    )
                )
        if prefix == "ATT":
            scalars = (
                ("RHO_T", "rho_T_Nm", "N m", "rho_T, torque disturbance bound (3)"),
                ("DELTA", "delta", "-", "delta, chattering attenuation (46)"),
            )
        else:
            scalars = (
                ("RHO_F", "rho_F_N", "N", "rho_F, force disturbance bound (8)"),
                ("DELTA", "delta", "m", "delta, chattering attenuation (46)"),
            )
        for suffix, attr, unit, text in scalars:
            key = f"{section}.{attr}"
            specs.append(
                ParamSpec(
                    f"{prefix}_{suffix}", unit, text, float, None, _gt(0.0), "gains", key, key
                )
            )
    for name, attr, text in (
        ("LOOP_ATT_HZ", "attitude_rate_hz", "attitude + allocation loop rate"),
        ("LOOP_POS_HZ", "position_rate_hz", "position loop rate"),
    ):
        specs.append(
            ParamSpec(name, "Hz", text, float, None, _gt(0.0), "gains", attr, attr, restart=True)
        )
    return specs


_DEFAULTS = ServiceSettings()


def _service(
    name: str,
    field_name: str,
    unit: str,
    text: str,
    rule: Rule | None = None,
    enum: type[IntEnum] | None = None,
) -> ParamSpec:
    default = getattr(_DEFAULTS, field_name)
    if enum is not None:
        rule = Rule(choices=tuple(int(m) for m in enum))
        labels = ", ".join(
            f"{int(m)} {m.name if m.name == 'RTL' else m.name.lower()}" for m in enum
        )
        text = f"{text}: {labels}"
        default = int(default)
    assert rule is not None
    return ParamSpec(
        name,
        unit,
        text,
        int if enum is not None else float,
        default,
        rule,
        "service",
        name,
        field_name,
        enum=enum,
    )


def _service_specs() -> list[ParamSpec]:
    return [
        _service(
            "MPC_XY_CRUISE",
            "cruise_speed_m_s",
            "m/s",
            "horizontal cruise speed (missions, go-to, RTL)",
            _in(0.1, 20),
        ),
        _service("MPC_TKO_SPEED", "takeoff_speed_m_s", "m/s", "takeoff climb speed", _in(0.1, 5)),
        _service("MPC_LAND_SPEED", "land_speed_m_s", "m/s", "landing descent speed", _in(0.1, 5)),
        _service(
            "MIS_TAKEOFF_ALT", "takeoff_alt_m", "m", "takeoff height above home", _in(0.1, 80)
        ),
        _service(
            "RTL_RETURN_ALT",
            "rtl_return_alt_m",
            "m",
            "minimum return (RTL) height above home",
            _in(0, 150),
        ),
        _service(
            "NAV_ACC_RAD", "acceptance_radius_m", "m", "waypoint acceptance radius", _in(0.05, 200)
        ),
        _service(
            "COM_DISARM_LAND",
            "disarm_land_delay_s",
            "s",
            "auto-disarm delay after landing, < 0 off",
            _in(-1, 20),
        ),
        _service(
            "COM_DISARM_PRFLT",
            "disarm_preflight_s",
            "s",
            "auto-disarm if no takeoff after arming, < 0 off",
            _in(-1, 60),
        ),
        _service(
            "COM_OF_LOSS_T",
            "offboard_loss_timeout_s",
            "s",
            "offboard setpoint loss timeout",
            _in(0.1, 60),
        ),
        _service(
            "COM_OBL_ACT",
            "offboard_loss_action",
            "enum",
            "offboard loss action",
            enum=OffboardLossAction,
        ),
        _service(
            "COM_DL_LOSS_T",
            "gcs_loss_timeout_s",
            "s",
            "GCS link loss timeout (no HEARTBEAT)",
            _in(1, 300),
        ),
        _service(
            "NAV_DLL_ACT", "gcs_loss_action", "enum", "GCS link loss action", enum=LinkLossAction
        ),
        _service(
            "GF_MAX_HOR_DIST",
            "fence_max_hor_dist_m",
            "m",
            "fence: max horizontal distance from home, 0 off",
            _in(0, 10000),
        ),
        _service(
            "GF_MAX_VER_DIST",
            "fence_max_ver_dist_m",
            "m",
            "fence: max height above home, 0 off",
            _in(0, 10000),
        ),
        _service("GF_ACTION", "fence_action", "enum", "fence breach action", enum=FenceAction),
    ]


def _system_specs() -> list[ParamSpec]:
    return [
        ParamSpec(
            "MAV_SYS_ID",
            "-",
            "MAVLink system id (read-only: the service's --sysid)",
            int,
            1,
            _in(1, 255),
            "system",
            "--sysid",
            "sysid",
        )
    ]


PARAMS: tuple[ParamSpec, ...] = tuple(_gain_specs() + _service_specs() + _system_specs())
"""Every parameter, in param_index order."""

_INDEX: dict[str, int] = {spec.name: i for i, spec in enumerate(PARAMS)}
_SERVICE_SPECS = tuple(s for s in PARAMS if s.store == "service")
_GAIN_SPECS = tuple(s for s in PARAMS if s.store == "gains")

for _spec in PARAMS:  # the 16-char rule, checked once at import
    assert _spec.name.isascii() and 0 < len(_spec.name) <= PARAM_ID_LEN, _spec.name
assert len(_INDEX) == len(PARAMS), "duplicate parameter names"
assert {s.field for s in _SERVICE_SPECS} == {f.name for f in fields(ServiceSettings)}


def param_index(name: str) -> int | None:
    """param_index of a parameter name, None if there is no such parameter."""
    return _INDEX.get(name)


class ParamRejected(Exception):
    """Raised by an ``on_change`` callback to veto a change; the message is the reason
    sent to the GCS (keep it short: the STATUSTEXT is "NAME: reason", 50 chars)."""


# --------------------------------------------------------------------------- values


def _attr_path(field_path: str) -> tuple[str, str, int | None]:
    """ "attitude.L1[0]" -> ("attitude", "L1", 0); "attitude_rate_hz" -> ("", ..., None)."""
    section, _, rest = field_path.rpartition(".")
    if rest.endswith("]"):
        attr, _, idx = rest[:-1].partition("[")
        return section, attr, int(idx)
    return section, rest, None


def _gains_values(gains: Gains) -> dict[str, Value]:
    out: dict[str, Value] = {}
    for spec in _GAIN_SPECS:
        section, attr, idx = _attr_path(spec.field)
        value = getattr(getattr(gains, section) if section else gains, attr)
        out[spec.name] = value[idx] if idx is not None else value
    return out


def _gains_from(values: dict[str, Value], base: Gains) -> Gains:
    parts: dict[str, dict[str, Any]] = {"attitude": {}, "position": {}, "": {}}
    for spec in _GAIN_SPECS:
        section, attr, idx = _attr_path(spec.field)
        x = float(values[spec.name])
        if idx is None:
            parts[section][attr] = x
        else:
            parts[section].setdefault(attr, [0.0, 0.0, 0.0])[idx] = x
    att = {k: tuple(v) if isinstance(v, list) else v for k, v in parts["attitude"].items()}
    pos = {k: tuple(v) if isinstance(v, list) else v for k, v in parts["position"].items()}
    return replace(base, attitude=AttitudeGains(**att), position=PositionGains(**pos), **parts[""])


def _service_values(settings: ServiceSettings) -> dict[str, Value]:
    out: dict[str, Value] = {}
    for spec in _SERVICE_SPECS:
        x = getattr(settings, spec.field)
        out[spec.name] = int(x) if spec.type is int else x
    return out


def _service_from(values: dict[str, Value]) -> ServiceSettings:
    kwargs: dict[str, Any] = {}
    for spec in _SERVICE_SPECS:
        x = values[spec.name]
        kwargs[spec.field] = spec.enum(int(x)) if spec.enum is not None else float(x)
    return ServiceSettings(**kwargs)


def _value_reason(spec: ParamSpec, x: Any) -> str | None:
    """Why x cannot be the value of spec (type, finiteness, float32 range, rule), or None."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return f"must be a number (got {_describe(x)})"
    if not math.isfinite(x):
        return f"must be finite (got {x})"
    if spec.type is int:
        if x != int(x):
            return f"must be an integer (got {x!r})"
    elif abs(x) > FLOAT32_MAX:
        return f"must fit a float32 (got {x!r})"
    reason = spec.rule.check(int(x) if spec.type is int else x)
    if reason is None and spec.store == "gains" and abs(x) > _gain_cap(spec.name):
        return f"must be <= {_gain_cap(spec.name):g} (got {x!r})"
    return reason


def _gain_cap(name: str) -> float:
    """The largest magnitude a gain may take. The paper bounds the gains only from below; a
    finite but absurd value (1e30) would make the laws overflow (|e| ** Gamma raises
    OverflowError once it passes 1.8e308), so the exponents Gamma_1, Gamma_3 are capped at
    5, the loop rates at 10 kHz and every other gain at 1e6."""
    if name.startswith("LOOP_"):
        return 1e4
    if name[4:6] in ("G1", "G3"):
        return 5.0
    return 1e6


def _rates_reason(name: str, att_hz: float, pos_hz: float) -> str | None:
    """The cross rule of the loop rates (mavctl.model.loader.load_gains), worded for ``name``."""
    if pos_hz > att_hz:
        if name == "LOOP_ATT_HZ":
            return f"must be >= LOOP_POS_HZ = {pos_hz:g}"
        return f"must be <= LOOP_ATT_HZ = {att_hz:g}"
    ratio = att_hz / pos_hz
    if abs(ratio - round(ratio)) > _RATE_RATIO_TOL:
        return f"rate ratio {ratio:.4g} must be an integer"
    return None


def _from_float32(x: float) -> float:
    """The shortest decimal that rounds to the same float32 as x (1.0099999904632568 -> 1.01)."""
    return float(str(np.float32(x)))


def _same_float32(a: float, b: float) -> bool:
    return bool(np.float32(a) == np.float32(b))


def _int_to_wire(n: int, encoding: ParamEncoding) -> float:
    if encoding is ParamEncoding.BYTEWISE:
        return struct.unpack("<f", struct.pack("<i", n))[0]
    return float(n)


def _int_from_wire(x: float, encoding: ParamEncoding) -> float | int:
    """The integer a PARAM_SET carries (C-cast: the float itself, checked integral later)."""
    if encoding is ParamEncoding.BYTEWISE:
        return struct.unpack("<i", struct.pack("<f", x))[0]
    return x


def _param_name(msg: Message) -> str:
    pid = msg.param_id
    if isinstance(pid, (bytes, bytearray)):
        pid = bytes(pid).decode("ascii", "replace")
    return pid.split("\x00", 1)[0][:PARAM_ID_LEN]


# --------------------------------------------------------------------------- server


class ParameterServer:
    """The parameter microservice of the autopilot (see the module docstring).

    gains, service: the starting values (validated: ParamsError names the parameter and the
    rule). sysid, compid: this component (the source of its messages, MAV_SYS_ID).
    list_rate_hz: pace of a PARAM_REQUEST_LIST (None: everything in one answer).
    encoding: how INT32 parameters travel (C_CAST default, BYTEWISE for a PX4 identity).
    on_change(name, value): called after every accepted change of a value (not for a write
    of the same value); raise ParamRejected to veto (the old value is restored and the write
    refused with its message). Other exceptions also restore the old value, then propagate.
    """

    def __init__(
        self,
        gains: Gains,
        service: ServiceSettings | None = None,
        sysid: int = 1,
        compid: int = 1,
        *,
        list_rate_hz: float | None = LIST_RATE_HZ,
        encoding: ParamEncoding | str = ParamEncoding.C_CAST,
        on_change: Callable[[str, Value], None] | None = None,
    ) -> None:
        if list_rate_hz is not None and not (math.isfinite(list_rate_hz) and list_rate_hz > 0):
            raise ValueError(f"list_rate_hz: must be > 0 or None (got {list_rate_hz})")
        self.sysid = sysid
        self.compid = compid
        self.encoding = ParamEncoding(encoding)
        self.on_change = on_change
        self._base = gains
        self._enc = mavlink.MAVLink(None, sysid, compid)
        values: dict[str, Value] = {}
        values.update(_gains_values(gains))
        values.update(_service_values(service if service is not None else ServiceSettings()))
        values["MAV_SYS_ID"] = sysid
        origin = gains.source or gains.name
        for spec in PARAMS:
            reason = _value_reason(spec, values[spec.name])
            if reason is not None:
                where = origin if spec.store == "gains" else "ServiceSettings"
                raise ParamsError(f"{where}: {spec.name}: {reason}")
        reason = _rates_reason("LOOP_POS_HZ", values["LOOP_ATT_HZ"], values["LOOP_POS_HZ"])
        if reason is not None:
            raise ParamsError(f"{origin}: LOOP_POS_HZ: {reason}")
        self._values: list[Value] = [values[spec.name] for spec in PARAMS]
        self._running = list(self._values)  # restart-flagged values the loop runs with
        self._service: ServiceSettings | None = None  # built from _values on demand
        self._list_period = None if list_rate_hz is None else 1.0 / list_rate_hz
        self._list_next: int | None = None  # next index of a PARAM_REQUEST_LIST stream
        self._list_t = 0.0  # when it is due [s, now_s clock]

    # ------------------------------------------------------------------ values

    def __len__(self) -> int:
        return len(PARAMS)

    def value(self, name: str) -> Value:
        """Current value of a parameter (KeyError if unknown)."""
        return self._values[_INDEX[name]]

    def values(self) -> dict[str, Value]:
        """Every parameter's current value, in table order."""
        return {spec.name: v for spec, v in zip(PARAMS, self._values, strict=True)}

    @property
    def gains(self) -> Gains:
        """The current gains: the starting Gains (name, source) with the table's values."""
        return _gains_from(self.values(), self._base)

    @property
    def service(self) -> ServiceSettings:
        """The current service settings (built once per change: read on every control step)."""
        if self._service is None:
            self._service = _service_from(self.values())
        return self._service

    @property
    def restart_pending(self) -> tuple[str, ...]:
        """Restart-flagged parameters (the loop rates) whose value differs from the one the
        loop runs with; call :meth:`mark_restarted` once the loop was rebuilt."""
        return tuple(
            spec.name
            for spec, v, r in zip(PARAMS, self._values, self._running, strict=True)
            if spec.restart and v != r
        )

    def mark_restarted(self) -> None:
        """The loop now runs with the current values (clears :attr:`restart_pending`)."""
        self._running = list(self._values)

    def set(self, name: str, value: Any) -> str | None:
        """Validate and apply ``value`` (as if from a PARAM_SET, without the float32 step).
        Returns None if accepted, else the reason it was refused."""
        index = _INDEX.get(name)
        if index is None:
            return "unknown param"
        return self._set(index, value)

    def _set(self, index: int, x: Any) -> str | None:
        spec = PARAMS[index]
        if spec.read_only:
            return "read-only"
        reason = _value_reason(spec, x)
        if reason is not None:
            return reason
        old = self._values[index]
        new: Value = int(x) if spec.type is int else float(x)
        if spec.name in ("LOOP_ATT_HZ", "LOOP_POS_HZ"):
            att = new if spec.name == "LOOP_ATT_HZ" else self.value("LOOP_ATT_HZ")
            pos = new if spec.name == "LOOP_POS_HZ" else self.value("LOOP_POS_HZ")
            reason = _rates_reason(spec.name, float(att), float(pos))
            if reason is not None:
                return reason
        if new == old:
            return None
        self._values[index] = new
        self._service = None
        if self.on_change is not None:
            try:
                self.on_change(spec.name, new)
            except ParamRejected as exc:
                self._values[index] = old
                self._service = None
                return str(exc) or "rejected"
            except BaseException:
                self._values[index] = old
                self._service = None
                raise
        return None

    # ------------------------------------------------------------------ messages

    def handle(self, msg: Message, now_s: float) -> list[Message]:
        """Process one received message; returns what to send to every GCS peer."""
        kind = msg.get_type()
        if kind not in ("PARAM_REQUEST_LIST", "PARAM_REQUEST_READ", "PARAM_SET"):
            return []
        if msg.get_srcSystem() == self.sysid and msg.get_srcComponent() == self.compid:
            return []  # our own echo
        ts, tc = msg.target_system, msg.target_component
        if ts not in (0, self.sysid) or tc not in (0, self.compid):
            return []  # addressed to another system or component
        if kind == "PARAM_REQUEST_LIST":
            return self._start_list(now_s)
        if kind == "PARAM_REQUEST_READ":
            return self._on_read(msg)
        return self._on_set(msg)

    def tick(self, now_s: float) -> list[Message]:
        """The PARAM_VALUEs of a PARAM_REQUEST_LIST stream now due (call it every loop)."""
        if self._list_next is None or self._list_period is None:
            return []
        out: list[Message] = []
        n = len(PARAMS)
        while self._list_next < n and now_s >= self._list_t and len(out) < MAX_BURST:
            out.append(self.param_value(self._list_next))
            self._list_next += 1
            self._list_t += self._list_period
        if self._list_next >= n:
            self._list_next = None
        elif now_s >= self._list_t:  # the burst cap was hit: go on from now, no catch-up
            self._list_t = now_s + self._list_period
        return out

    def next_event_s(self) -> float:
        """When :meth:`tick` next has something to send (inf: nothing pending)."""
        return math.inf if self._list_next is None else self._list_t

    @property
    def streaming(self) -> bool:
        """A PARAM_REQUEST_LIST stream is in progress."""
        return self._list_next is not None

    def param_value(self, index: int) -> Message:
        """The PARAM_VALUE of parameter ``index`` (its current value)."""
        spec = PARAMS[index]
        v = self._values[index]
        x = _int_to_wire(int(v), self.encoding) if spec.type is int else float(v)
        return self._enc.param_value_encode(
            spec.name.encode("ascii"), x, spec.mav_type, len(PARAMS), index
        )

    def _start_list(self, now_s: float) -> list[Message]:
        if self._list_period is None:
            self._list_next = None
            return [self.param_value(i) for i in range(len(PARAMS))]
        self._list_next = 0
        self._list_t = now_s
        return self.tick(now_s)

    def _on_read(self, msg: Message) -> list[Message]:
        if msg.param_index >= 0:
            if msg.param_index >= len(PARAMS):
                return [self._statustext(f"unknown param index: {msg.param_index}")]
            return [self.param_value(msg.param_index)]
        name = _param_name(msg)
        index = _INDEX.get(name)
        if index is None:
            return [self._statustext(f"unknown param: {name}")]
        return [self.param_value(index)]

    def _on_set(self, msg: Message) -> list[Message]:
        name = _param_name(msg)
        index = _INDEX.get(name)
        if index is None:
            return [self._statustext(f"unknown param: {name}")]
        spec = PARAMS[index]
        x: float | int = float(msg.param_value)
        if spec.type is int:
            x = _int_from_wire(x, self.encoding)
        elif math.isfinite(x):
            x = _from_float32(x)
            if _same_float32(x, float(self._values[index])):
                x = self._values[index]  # the value it already has, to float32 precision
        reason = self._set(index, x)
        out = [self.param_value(index)]
        if reason is not None:
            out.append(self._statustext(f"{name}: {reason}"))
        return out

    def _statustext(self, text: str, severity: int = mavlink.MAV_SEVERITY_WARNING) -> Message:
        return self._enc.statustext_encode(
            severity, text[:STATUSTEXT_LEN].encode("ascii", "replace")
        )

    # ------------------------------------------------------------------ files

    def save(self, gains_path: str | Path, service_path: str | Path) -> tuple[Path, Path]:
        """Write the current gains (a params/gains-style file,
        :func:`mavctl.model.loader.load_gains`
        reads it) and the current service settings (:func:`load_service_settings` reads it)."""
        return save_gains(self.gains, gains_path), save_service_settings(self.service, service_path)


# --------------------------------------------------------------------------- files


def _toml_float(x: float) -> str:
    return repr(float(x))  # shortest round-trip repr: '1.0', '0.0866025404', '1e-05'


def _toml_value(spec: ParamSpec, x: Value) -> str:
    return str(int(x)) if spec.type is int else _toml_float(x)


def _one_line(text: str) -> str:
    return " ".join(str(text).split())


def format_gains(gains: Gains) -> str:
    """The TOML text of a gains file (schema of mavctl.model.loader) for ``gains``."""
    att_specs = {s.field: s for s in _GAIN_SPECS}

    def comment(section: str, attr: str) -> str:
        names = [s for f, s in att_specs.items() if _attr_path(f)[:2] == (section, attr)]
        label = names[0].name if len(names) == 1 else names[0].name[:-2] + "_X/Y/Z"
        return f"# {label} [{names[0].unit}]"

    def line(key: str, value: str, note: str) -> str:
        return f"{f'{key} = {value}':<40} {note}"

    def vec(v: Iterable[float]) -> str:
        return "[" + ", ".join(_toml_float(x) for x in v) + "]"

    out = [
        "# Controller gains written by mavctl.autopilot.parameters (the MAVLink parameters",
        "# ATT_*, POS_*, LOOP_*); read by mavctl.model.loader.load_gains. Vectors are diagonals",
        "# [x, y, z]: attitude in body axes (FLU), position in ground axes (NWU).",
    ]
    if gains.source:
        out.append(f"# Started from: {_one_line(gains.source)}")
    out.append(f"name = {json.dumps(gains.name)}")
    out.append(line("attitude_rate_hz", _toml_float(gains.attitude_rate_hz), "# LOOP_ATT_HZ [Hz]"))
    out.append(line("position_rate_hz", _toml_float(gains.position_rate_hz), "# LOOP_POS_HZ [Hz]"))
    for section, obj in (("attitude", gains.attitude), ("position", gains.position)):
        out += ["", f"[{section}]"]
        for f in fields(obj):
            v = getattr(obj, f.name)
            text = vec(v) if isinstance(v, tuple) else _toml_float(v)
            out.append(line(f.name, text, comment(section, f.name)))
    return "\n".join(out) + "\n"


def format_service_settings(settings: ServiceSettings) -> str:
    """The TOML text of a service file for ``settings`` (every value with unit and rule)."""
    values = _service_values(settings)
    out = [
        "# Service settings of the mavctl MAVLink autopilot (mavctl.autopilot.parameters).",
        "# Each key is the MAVLink parameter a ground station shows (PX4's name and PX4's enum",
        "# values where PX4 has one). Every key is required; a float may be written as an",
        "# integer; an enum is an integer. Heights are above home, distances from home.",
    ]
    for spec in _SERVICE_SPECS:
        unit = "" if spec.unit == "enum" else f"[{spec.unit}] "
        rule = "" if spec.enum is not None else f"; {spec.rule.text}"
        value = f"{spec.name} = {_toml_value(spec, values[spec.name])}"
        out.append(f"{value:<24} # {unit}{spec.description}{rule}")
    return "\n".join(out) + "\n"


def _write_atomic(path: str | Path, text: str) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as f:
            f.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    return path


def save_gains(gains: Gains, path: str | Path) -> Path:
    """Write ``gains`` as a gains file at ``path`` (atomically); returns the path."""
    return _write_atomic(path, format_gains(gains))


def save_service_settings(settings: ServiceSettings, path: str | Path) -> Path:
    """Write ``settings`` as a service file at ``path`` (atomically); returns the path."""
    return _write_atomic(path, format_service_settings(settings))


def load_service_settings(path: str | Path = SERVICE_FILE) -> ServiceSettings:
    """Read and validate a service file (keys: the service parameters' names, all required,
    no others). Raises ParamsError "path: KEY: rule", as mavctl.model.loader does."""
    f = _File(Path(path))
    data = f.read()
    f.keys(data, "", [spec.name for spec in _SERVICE_SPECS])
    values: dict[str, Value] = {}
    for spec in _SERVICE_SPECS:
        raw = data[spec.name]
        if spec.type is int:
            if isinstance(raw, bool) or not isinstance(raw, int):
                raise f.error(spec.name, f"must be an integer (got {_describe(raw)})")
            x: Value = raw
        else:
            x = f.number(spec.name, raw)
        reason = spec.rule.check(x)
        if reason is not None:
            raise f.error(spec.name, reason)
        values[spec.name] = x
    return _service_from(values)
