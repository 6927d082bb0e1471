"""The MAVLink parameter protocol: every value of the schema as a named MAVLink parameter.

Pure logic (no sockets, no clocks): :class:`ParameterServer` takes received messages and an
explicit time ``now_s`` and returns the pymavlink message objects to send, like
:class:`sim.service.vehicle.SimVehicle`. The parameters, their names, units, rules and
order (``param_index``) are :data:`mavctl.model.schema.PARAMS`; every value a PARAM_SET
carries is judged by :func:`mavctl.model.schema.check_value`, the same check a gains or
service file passes (:mod:`mavctl.model.loader`), and the loop rates by
:func:`mavctl.model.schema.rates_fault`. The loop rates are flagged ``restart``: see
:attr:`ParameterServer.restart_pending`. :meth:`ParameterServer.save` writes both files
(:mod:`mavctl.model.writer`), each readable again by :func:`mavctl.model.loader.load_gains`
and :func:`mavctl.model.loader.load_service_settings`.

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
        (rule broken, non-finite, non-integral value for an int, read-only (a fact of the
        vehicle: MAV_SYS_ID, SYS_AUTOSTART, CAL_*_ID, COM_RC_IN_MODE, RC_MAP_*), or vetoed by
        ``on_change``): PARAM_VALUE with the OLD value and a STATUSTEXT WARNING
        "NAME: reason" (<= 50 chars). Unknown name: STATUSTEXT only. ``param_type`` of the
        request is not trusted (ArduPilot-like): the table's type decides. A loop-rate
        change that breaks the rates rule is refused, so going from 1000/200 to 300/100 Hz
        means setting LOOP_POS_HZ first (1000/100, then 300/100; the other order passes
        through 300/200 and is refused).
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

import math
import struct
from collections.abc import Callable
from enum import StrEnum
from pathlib import Path
from typing import Any

import numpy as np

from mavctl.core.config import Gains
from mavctl.link.dialect import mavlink
from mavctl.model.schema import (
    PARAM_ID_LEN,
    PARAMS,
    ParamSpec,
    Value,
    check_value,
    gains_from,
    gains_values,
    param_index,
    rates_reason,
    service_from,
    service_values,
)
from mavctl.model.settings import ServiceSettings
from mavctl.model.tomlfile import ParamsError
from mavctl.model.writer import save_gains, save_service_settings

__all__ = [
    "LIST_RATE_HZ",
    "PARAM_CAPABILITIES",
    "ParamEncoding",
    "ParamRejected",
    "ParameterServer",
    "param_capabilities",
]

Message = Any  # a pymavlink MAVLink_message

LIST_RATE_HZ = 200.0  # PARAM_REQUEST_LIST: PARAM_VALUEs per second
MAX_BURST = 20  # at most this many PARAM_VALUEs per tick (no catch-up burst after a stall)
STATUSTEXT_LEN = 50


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


def mav_type(spec: ParamSpec) -> int:
    """The MAV_PARAM_TYPE of a parameter: INT32 for an int, REAL32 for a float."""
    return mavlink.MAV_PARAM_TYPE_INT32 if spec.type is int else mavlink.MAV_PARAM_TYPE_REAL32


class ParamRejected(Exception):
    """Raised by an ``on_change`` callback to veto a change; the message is the reason
    sent to the GCS (keep it short: the STATUSTEXT is "NAME: reason", 50 chars)."""


# --------------------------------------------------------------------------- wire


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
        values.update(gains_values(gains))
        values.update(service_values(service if service is not None else ServiceSettings()))
        for spec in PARAMS:  # the read-only facts (set_fact): the schema's defaults
            if spec.store == "system":
                values[spec.name] = spec.default  # type: ignore[assignment]
        values["MAV_SYS_ID"] = sysid
        origin = gains.source or gains.name
        for spec in PARAMS:
            reason = check_value(spec, values[spec.name])
            if reason is not None:
                where = origin if spec.store == "gains" else "ServiceSettings"
                raise ParamsError(f"{where}: {spec.name}: {reason}")
        reason = rates_reason("LOOP_POS_HZ", values["LOOP_ATT_HZ"], values["LOOP_POS_HZ"])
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
        index = param_index(name)
        if index is None:
            raise KeyError(name)
        return self._values[index]

    def values(self) -> dict[str, Value]:
        """Every parameter's current value, in table order."""
        return {spec.name: v for spec, v in zip(PARAMS, self._values, strict=True)}

    @property
    def gains(self) -> Gains:
        """The current gains: the starting Gains (name, source) with the table's values."""
        return gains_from(self.values(), self._base)

    @property
    def service(self) -> ServiceSettings:
        """The current service settings (built once per change: read on every control step)."""
        if self._service is None:
            self._service = service_from(self.values())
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

    def set_fact(self, name: str, value: int) -> None:
        """Set a read-only parameter (store "system": a fact of the vehicle such as
        SYS_AUTOSTART); ValueError if it is not one or the value breaks its rule."""
        index = param_index(name)
        if index is None or not PARAMS[index].read_only:
            raise ValueError(f"{name}: not a read-only parameter")
        reason = check_value(PARAMS[index], value)
        if reason is not None:
            raise ValueError(f"{name}: {reason}")
        self._values[index] = int(value)

    def set(self, name: str, value: Any) -> str | None:
        """Validate and apply ``value`` (as if from a PARAM_SET, without the float32 step).
        Returns None if accepted, else the reason it was refused."""
        index = param_index(name)
        if index is None:
            return "unknown param"
        return self._set(index, value)

    def _set(self, index: int, x: Any) -> str | None:
        spec = PARAMS[index]
        if spec.read_only:
            return "read-only"
        reason = check_value(spec, x)
        if reason is not None:
            return reason
        old = self._values[index]
        new: Value = int(x) if spec.type is int else float(x)
        if spec.name in ("LOOP_ATT_HZ", "LOOP_POS_HZ"):
            att = new if spec.name == "LOOP_ATT_HZ" else self.value("LOOP_ATT_HZ")
            pos = new if spec.name == "LOOP_POS_HZ" else self.value("LOOP_POS_HZ")
            reason = rates_reason(spec.name, float(att), float(pos))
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
            spec.name.encode("ascii"), x, mav_type(spec), len(PARAMS), index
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
        index = param_index(name)
        if index is None:
            return [self._statustext(f"unknown param: {name}")]
        return [self.param_value(index)]

    def _on_set(self, msg: Message) -> list[Message]:
        name = _param_name(msg)
        index = param_index(name)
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
