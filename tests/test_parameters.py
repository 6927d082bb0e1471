"""Tests of the parameter schema (mavctl.model.schema), the parameter protocol
(mavctl.autopilot.param_protocol), validation, the service file and the TOML writer."""

from __future__ import annotations

import math
import re
import struct
from dataclasses import replace
from pathlib import Path
from typing import Any

import numpy as np
import pytest

import mavctl.autopilot.param_protocol as param_protocol
from mavctl.autopilot.param_protocol import (
    PARAM_CAPABILITIES,
    ParamEncoding,
    ParameterServer,
    ParamRejected,
    param_capabilities,
)
from mavctl.core.config import Gains
from mavctl.link.dialect import mavlink
from mavctl.model.loader import (
    SERVICE_FILE,
    ParamsError,
    load_gains,
    load_service_settings,
    resolve_params_path,
)
from mavctl.model.schema import PARAMS, gains_from, gains_values, markdown_table, param_index
from mavctl.model.settings import FenceAction, LinkLossAction, OffboardLossAction, ServiceSettings
from mavctl.model.writer import format_gains, format_service_settings

README = Path(__file__).resolve().parents[1] / "README.md"
GAINS_PATH = resolve_params_path("flight", "gains")
GAINS = load_gains(GAINS_PATH)
GAINS_VALUES = gains_values(GAINS)
N = len(PARAMS)
REAL32, INT32 = mavlink.MAV_PARAM_TYPE_REAL32, mavlink.MAV_PARAM_TYPE_INT32


class Wire:
    """A GCS (system 255, component 190): ``x(...)`` encodes, packs and parses back the
    message as the server would receive it."""

    def __init__(self, sysid: int = 255, compid: int = 190) -> None:
        self.enc = mavlink.MAVLink(None, sysid, compid)
        self.dec = mavlink.MAVLink(None)

    def __getattr__(self, name: str):
        encode = getattr(self.enc, name + "_encode")

        def send(*args: Any) -> Any:
            return self.dec.parse_char(encode(*args).pack(self.enc))

        return send


GCS = Wire()


def on_wire(msg: Any) -> Any:
    """Pack ``msg`` as the server (1/1) would send it and decode it again."""
    buf = msg.pack(mavlink.MAVLink(None, 1, 1))
    back = mavlink.MAVLink(None).parse_char(buf)
    assert back is not None and back.get_type() == msg.get_type()
    return back


def server(**kw: Any) -> ParameterServer:
    return ParameterServer(GAINS, **kw)


def param_set(name: str, value: float, ptype: int = REAL32, ts: int = 1, tc: int = 1) -> Any:
    return GCS.param_set(ts, tc, name.encode(), value, ptype)


def read(name: str = "", index: int = -1, ts: int = 1, tc: int = 1) -> Any:
    return GCS.param_request_read(ts, tc, name.encode(), index)


def decoded(msgs: list[Any]) -> list[Any]:
    return [on_wire(m) for m in msgs]


def f32(x: float) -> float:
    return float(np.float32(x))


def int_bits(x: float) -> int:
    """The int32 whose bits are the float32 x (byte-wise decoding)."""
    return struct.unpack("<i", struct.pack("<f", x))[0]


def bits_float(n: int) -> float:
    """The float32 whose bits are the int32 n (byte-wise encoding)."""
    return struct.unpack("<f", struct.pack("<i", n))[0]


def file_value(name: str) -> float:
    """The value of a gain parameter in params/gains/flight.toml, by the table's key."""
    spec = PARAMS[param_index(name)]
    section, _, rest = spec.where.rpartition(".")
    obj = getattr(GAINS, section) if section else GAINS
    m = re.fullmatch(r"(\w+)\[(\d)\]", rest)
    return getattr(obj, m[1])[int(m[2])] if m else getattr(obj, rest)


def readme_schema_block() -> str:
    """The README's parameter table: the text between its schema markers."""
    text = README.read_text(encoding="utf-8")
    begin, end = "<!-- schema:begin -->\n", "<!-- schema:end -->"
    assert text.count(begin) == 1 and text.count(end) == 1
    return text[text.index(begin) + len(begin) : text.index(end)]


# --------------------------------------------------------------------------- the table


def test_table_names_unique_short_and_documented() -> None:
    names = [s.name for s in PARAMS]
    # 58 + RTL_TYPE + battery 7 + qgc 10 + smooth 7
    assert len(names) == len(set(names)) == 59 + 7 + 10 + 7
    for name in names:
        assert name.isascii() and 0 < len(name) <= 16, name
        assert re.fullmatch(r"[A-Z][A-Z0-9_]*", name), name
    assert max(len(n) for n in names) == 16  # COM_DISARM_PRFLT: no NUL on the wire
    doc = readme_schema_block()
    for name in names:
        generic = re.sub(r"_[XYZ]$", "_{X,Y,Z}", name)
        assert name in doc or generic in doc, name
    for spec in PARAMS:
        assert spec.unit and spec.description and spec.where and spec.field
        assert spec.type in (float, int)
        assert (spec.default is None) == (spec.store == "gains")


def test_gain_names_follow_the_scheme() -> None:
    for law, symbols in (("ATT", "L1 L2 G1 G2 C1 C2"), ("POS", "L3 L4 G3 G4 C3 C4")):
        section = "attitude" if law == "ATT" else "position"
        for sym in symbols.split():
            for i, axis in enumerate("XYZ"):
                spec = PARAMS[param_index(f"{law}_{sym}_{axis}")]
                assert spec.where == f"{section}.{sym}[{i}]" and spec.type is float
    for name in ("ATT_RHO_T", "ATT_DELTA", "POS_RHO_F", "POS_DELTA", "LOOP_ATT_HZ"):
        assert param_index(name) is not None
    assert PARAMS[param_index("LOOP_POS_HZ")].restart
    assert param_index("NO_SUCH_PARAM") is None


def test_service_defaults_and_enums() -> None:
    s = ServiceSettings()
    assert (s.cruise_speed_m_s, s.takeoff_speed_m_s, s.land_speed_m_s) == (2.0, 1.0, 0.5)
    assert (s.takeoff_alt_m, s.rtl_return_alt_m, s.acceptance_radius_m) == (2.5, 5.0, 0.5)
    assert (s.disarm_land_delay_s, s.offboard_loss_timeout_s, s.gcs_loss_timeout_s) == (
        2.0,
        1.0,
        10.0,
    )
    assert (s.fence_max_hor_dist_m, s.fence_max_ver_dist_m) == (100.0, 50.0)
    assert s.offboard_loss_action is OffboardLossAction.RTL
    assert s.gcs_loss_action is LinkLossAction.RTL
    assert s.fence_action is FenceAction.RTL
    # PX4's encodings
    assert [int(m) for m in OffboardLossAction] == [0, 1, 2]  # land, hold, return
    assert [int(m) for m in LinkLossAction] == [0, 1, 2, 3]  # disabled, hold, return, land
    assert [int(m) for m in FenceAction] == [0, 1, 2, 3, 5]  # none, warn, hold, return, land
    assert PARAM_CAPABILITIES & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_C_CAST
    assert not PARAM_CAPABILITIES & mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE


# --------------------------------------------------------------------------- reading


def test_list_all_paced() -> None:
    srv = server()
    first = srv.handle(GCS.param_request_list(1, 1), 10.0)
    assert len(first) == 1 and srv.streaming
    got = list(first)
    t = 10.0
    while srv.streaming:
        assert srv.next_event_s() < math.inf
        t += 0.01
        batch = srv.tick(t)
        assert len(batch) <= 3  # 200/s in steps of 10 ms
        got += batch
    assert srv.tick(t + 1.0) == [] and srv.next_event_s() == math.inf
    assert t - 10.0 == pytest.approx((N - 1) / 200.0, abs=0.011)

    msgs = decoded(got)
    assert sorted(m.param_index for m in msgs) == list(range(N))
    assert all(m.param_count == N for m in msgs)
    names = [m.param_id for m in msgs]
    assert len(set(names)) == N and names == [s.name for s in PARAMS]
    service = ServiceSettings()
    for m, spec in zip(msgs, PARAMS, strict=True):
        assert m.param_type == (INT32 if spec.type is int else REAL32)
        if spec.store == "gains":
            assert m.param_value == f32(file_value(spec.name)), spec.name
        elif spec.store == "service":
            expected = float(getattr(service, spec.field))
            assert m.param_value == f32(expected), spec.name
        else:  # read-only: MAV_SYS_ID (--sysid 1), the facts of the vehicle (qgc)
            assert spec.store == "system" and m.param_value == f32(float(spec.default)), spec.name


def test_list_all_at_once_burst_cap_and_restart() -> None:
    msgs = server(list_rate_hz=None).handle(GCS.param_request_list(0, 0), 0.0)
    assert [m.param_index for m in msgs] == list(range(N))

    srv = server()
    srv.handle(GCS.param_request_list(1, 1), 0.0)
    late = srv.tick(100.0)  # a stalled loop: no burst of the whole table
    assert len(late) == param_protocol.MAX_BURST
    assert srv.tick(100.0) == []  # and it goes on at the pace from now
    assert [m.param_index for m in srv.handle(GCS.param_request_list(1, 0), 100.0)] == [0]
    assert [m.param_index for m in srv.tick(100.005)] == [1]  # restarted from 0


def test_read_by_name_and_by_index() -> None:
    srv = server()
    (m,) = decoded(srv.handle(read("ATT_G2_Y"), 0.0))
    assert m.get_type() == "PARAM_VALUE" and m.param_id == "ATT_G2_Y"
    assert m.param_index == param_index("ATT_G2_Y") and m.param_count == N
    assert m.param_value == 1.5 and m.param_type == REAL32

    i = param_index("GF_ACTION")
    (m,) = decoded(srv.handle(read("ignored when index >= 0", i), 0.0))
    assert (m.param_id, m.param_index, m.param_type, m.param_value) == ("GF_ACTION", i, INT32, 3.0)

    # a 16-character name goes out without a NUL and reads back
    (raw,) = srv.handle(read("COM_DISARM_PRFLT"), 0.0)
    buf = raw.pack(mavlink.MAVLink(None, 1, 1))
    assert b"COM_DISARM_PRFLT" in buf
    assert on_wire(raw).param_id == "COM_DISARM_PRFLT"
    assert on_wire(srv.handle(read(index=0), 0.0)[0]).param_id == "ATT_L1_X"


def test_read_unknown_gives_statustext_only() -> None:
    srv = server()
    for msg, text in ((read("NO_SUCH"), "unknown param: NO_SUCH"), (read(index=N), f"index: {N}")):
        (st,) = decoded(srv.handle(msg, 0.0))
        assert st.get_type() == "STATUSTEXT" and text in st.text
        assert st.severity == mavlink.MAV_SEVERITY_WARNING


def test_addressing() -> None:
    srv = server(sysid=3, compid=1)
    assert srv.handle(read("ATT_L1_X", ts=1), 0.0) == []  # another system
    assert srv.handle(read("ATT_L1_X", ts=3, tc=2), 0.0) == []  # another component
    assert len(srv.handle(read("ATT_L1_X", ts=3, tc=0), 0.0)) == 1  # MAV_COMP_ID_ALL
    assert len(srv.handle(read("ATT_L1_X", ts=0, tc=0), 0.0)) == 1  # broadcast
    assert srv.handle(param_set("ATT_L1_X", 3.0, ts=1), 0.0) == []
    assert srv.value("ATT_L1_X") == 1.0
    echo = Wire(3, 1).param_request_list(3, 1)
    assert srv.handle(echo, 0.0) == []  # our own message coming back
    assert srv.handle(GCS.heartbeat(6, 8, 0, 0, 0), 0.0) == []
    assert srv.value("MAV_SYS_ID") == 3


# --------------------------------------------------------------------------- writing


def test_set_gain_applied_echoed_and_notified() -> None:
    changes: list[tuple[str, float]] = []
    srv = server(on_change=lambda name, value: changes.append((name, value)))
    (m,) = decoded(srv.handle(param_set("ATT_L1_X", 2.5), 0.0))
    assert (m.param_id, m.param_value, m.param_type) == ("ATT_L1_X", 2.5, REAL32)
    assert m.param_index == param_index("ATT_L1_X") and m.param_count == N
    assert changes == [("ATT_L1_X", 2.5)]
    assert srv.gains.attitude.L1 == (2.5, 1.0, 1.0)
    assert srv.gains.position == GAINS.position and srv.gains.name == GAINS.name

    # float32 on the wire: stored as the decimal the user typed
    srv.handle(param_set("POS_G3_Z", 1.2), 0.0)
    assert srv.value("POS_G3_Z") == 1.2 and srv.gains.position.G3 == (1.01, 1.01, 1.2)
    # writing back what was read (float32 of 0.0866025404) keeps the exact value
    changes.clear()
    (m,) = decoded(srv.handle(param_set("ATT_RHO_T", f32(0.0866025404)), 0.0))
    assert m.param_value == f32(0.0866025404)
    assert srv.value("ATT_RHO_T") == 0.0866025404 and changes == []


def test_set_service_settings_and_int_encoding() -> None:
    changes: list[tuple[str, float]] = []
    srv = server(on_change=lambda name, value: changes.append((name, value)))
    (m,) = decoded(srv.handle(param_set("COM_OBL_ACT", 1.0, INT32), 0.0))
    assert (m.param_value, m.param_type) == (1.0, INT32)
    assert srv.service.offboard_loss_action is OffboardLossAction.HOLD
    assert changes == [("COM_OBL_ACT", 1)] and isinstance(changes[0][1], int)
    srv.handle(param_set("GF_ACTION", 5.0, REAL32), 0.0)  # param_type is not trusted
    srv.handle(param_set("MPC_XY_CRUISE", 3.5), 0.0)
    srv.handle(param_set("GF_MAX_HOR_DIST", 0.0), 0.0)  # 0 = fence off
    assert srv.service == replace(
        ServiceSettings(),
        offboard_loss_action=OffboardLossAction.HOLD,
        fence_action=FenceAction.LAND,
        cruise_speed_m_s=3.5,
        fence_max_hor_dist_m=0.0,
    )
    assert srv.gains == GAINS


REFUSED = [
    ("ATT_G1_X", 1.0, "must be > 1"),
    ("POS_G3_Y", 0.5, "must be > 1"),
    ("ATT_G2_X", 2.0, "must be in (1, 2)"),
    ("POS_G4_Z", 1.0, "must be in (1, 2)"),
    ("ATT_L1_X", 0.0, "must be > 0"),
    ("POS_L4_Y", -3.0, "must be > 0"),
    ("ATT_C2_Z", -1.0, "must be > 0"),
    ("ATT_RHO_T", 0.0, "must be > 0"),
    ("POS_DELTA", -0.5, "must be > 0"),
    ("POS_L3_X", math.nan, "must be finite"),
    ("MPC_XY_CRUISE", math.inf, "must be finite"),
    ("MPC_XY_CRUISE", 50.0, "must be in [0.1, 20]"),
    ("MIS_TAKEOFF_ALT", 0.0, "must be in [0.1, 80]"),
    ("COM_OF_LOSS_T", -1.0, "must be in [0.1, 60]"),
    ("COM_OBL_ACT", 3.0, "must be one of 0, 1, 2"),
    ("GF_ACTION", 4.0, "must be one of 0, 1, 2, 3, 5"),
    ("NAV_DLL_ACT", -1.0, "must be one of 0, 1, 2, 3"),
    ("NAV_DLL_ACT", 1.5, "must be an integer"),
    ("COM_OBL_ACT", float(np.frombuffer(np.int32(1).tobytes(), np.float32)[0]), "integer"),
    ("LOOP_POS_HZ", 2000.0, "must be <= LOOP_ATT_HZ"),
    ("LOOP_ATT_HZ", 50.0, "must be >= LOOP_POS_HZ"),
    ("LOOP_POS_HZ", 300.0, "rate ratio 3.333 must be an integer"),
    ("LOOP_ATT_HZ", 0.0, "must be > 0"),
    ("MAV_SYS_ID", 2.0, "read-only"),
]


@pytest.mark.parametrize(("name", "value", "reason"), REFUSED)
def test_invalid_set_refused_with_old_value_and_statustext(
    name: str, value: float, reason: str
) -> None:
    changes: list[tuple[str, float]] = []
    srv = server(on_change=lambda n, v: changes.append((n, v)))
    before = srv.values()
    pv, st = decoded(srv.handle(param_set(name, value), 0.0))
    assert pv.get_type() == "PARAM_VALUE" and pv.param_id == name
    assert pv.param_value == f32(before[name]) and pv.param_index == param_index(name)
    assert st.get_type() == "STATUSTEXT" and st.severity == mavlink.MAV_SEVERITY_WARNING
    assert st.text.startswith(f"{name}: ") and reason in st.text and len(st.text) <= 50
    assert srv.values() == before and changes == [] and srv.gains == GAINS
    assert srv.set(name, value) is not None  # the programmatic path refuses it too


def test_set_unknown_name() -> None:
    srv = server()
    (st,) = decoded(srv.handle(param_set("ATT_L9_X", 1.0), 0.0))
    assert st.get_type() == "STATUSTEXT" and st.text == "unknown param: ATT_L9_X"
    assert srv.set("ATT_L9_X", 1.0) == "unknown param"


def test_loop_rates_order_and_restart_pending() -> None:
    gains = replace(GAINS, position_rate_hz=200.0)
    srv = ParameterServer(gains)
    assert srv.restart_pending == ()
    assert srv.set("LOOP_ATT_HZ", 300.0) == "rate ratio 1.5 must be an integer"
    assert srv.set("LOOP_POS_HZ", 100.0) is None  # 1000 / 100
    assert srv.set("LOOP_ATT_HZ", 300.0) is None  # 300 / 100
    assert srv.restart_pending == ("LOOP_ATT_HZ", "LOOP_POS_HZ")
    assert (srv.gains.attitude_rate_hz, srv.gains.position_rate_hz) == (300.0, 100.0)
    srv.mark_restarted()
    assert srv.restart_pending == ()
    srv.set("LOOP_POS_HZ", 150.0)
    srv.set("LOOP_POS_HZ", 100.0)  # changed back: nothing to restart
    assert srv.restart_pending == ()
    assert srv.set("ATT_L2_Z", 4.0) is None and srv.restart_pending == ()


def test_on_change_veto_and_failure_restore_the_old_value() -> None:
    def veto(name: str, value: float) -> None:
        if name.startswith("LOOP_"):
            raise ParamRejected("disarm first")

    srv = server(on_change=veto)
    pv, st = decoded(srv.handle(param_set("LOOP_ATT_HZ", 500.0), 0.0))
    assert pv.param_value == 1000.0 and st.text == "LOOP_ATT_HZ: disarm first"
    assert srv.value("LOOP_ATT_HZ") == 1000.0
    assert len(srv.handle(param_set("ATT_C1_X", 3.0), 0.0)) == 1

    def broken(name: str, value: float) -> None:
        raise RuntimeError("boom")

    srv.on_change = broken
    with pytest.raises(RuntimeError):
        srv.handle(param_set("ATT_C1_X", 4.0), 0.0)
    assert srv.value("ATT_C1_X") == 3.0


def test_invalid_starting_values_are_refused() -> None:
    with pytest.raises(ParamsError, match=r"flight\.toml: ATT_L1_X: must be > 0 \(got 0\.0\)"):
        ParameterServer(GAINS.as_ntsmc())  # NTSMC has L1 = 0: not a valid FNTSMC tuning
    with pytest.raises(ParamsError, match="LOOP_POS_HZ: rate ratio"):
        ParameterServer(replace(GAINS, position_rate_hz=300.0))
    with pytest.raises(ParamsError, match=r"ServiceSettings: NAV_ACC_RAD: must be in"):
        ParameterServer(GAINS, replace(ServiceSettings(), acceptance_radius_m=0.0))
    with pytest.raises(ParamsError, match="POS_C3_X: must fit a float32"):
        ParameterServer(replace(GAINS, position=replace(GAINS.position, C3=(1e39, 1.0, 1.0))))
    with pytest.raises(ValueError, match="list_rate_hz"):
        ParameterServer(GAINS, list_rate_hz=0.0)


def test_every_message_is_wire_valid() -> None:
    srv = server(list_rate_hz=None)
    out = srv.handle(GCS.param_request_list(1, 1), 0.0)
    out += srv.handle(read("NO_SUCH_PARAM_XYZ"), 0.0)
    out += srv.handle(param_set("ATT_G1_X", 1.0), 0.0)
    out += srv.handle(param_set("GF_ACTION", 2.0, INT32), 0.0)
    for msg in out:
        back = on_wire(msg)
        assert back.get_srcSystem() == 1
        for field in msg.get_fieldnames():
            a, b = getattr(msg, field), getattr(back, field)
            if field == "param_id":
                a = a.decode() if isinstance(a, bytes) else a
            if field == "text":
                a = a.decode() if isinstance(a, bytes) else a
            if isinstance(a, float):
                assert b == f32(a), field
            else:
                assert a == b, field


def test_bytewise_encoding() -> None:
    assert param_capabilities("bytewise") == mavlink.MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE
    assert param_capabilities() == PARAM_CAPABILITIES
    srv = server(encoding=ParamEncoding.BYTEWISE, list_rate_hz=None, sysid=7)
    msgs = {m.param_id: m for m in decoded(srv.handle(GCS.param_request_list(7, 1), 0.0))}
    assert len(msgs) == N
    assert int_bits(msgs["GF_ACTION"].param_value) == 3 and msgs["GF_ACTION"].param_type == INT32
    assert int_bits(msgs["MAV_SYS_ID"].param_value) == 7
    assert msgs["MPC_XY_CRUISE"].param_value == 2.0  # floats are floats either way

    (m,) = decoded(srv.handle(param_set("GF_ACTION", bits_float(5), INT32, ts=7), 0.0))
    assert int_bits(m.param_value) == 5 and srv.service.fence_action is FenceAction.LAND
    pv, st = decoded(srv.handle(param_set("GF_ACTION", 2.0, INT32, ts=7), 0.0))  # C-cast 2
    assert int_bits(pv.param_value) == 5 and st.text.startswith("GF_ACTION: must be one of")
    with pytest.raises(ValueError):
        server(encoding="union")


# --------------------------------------------------------------------------- files


def test_save_and_load_round_trip(tmp_path: Path) -> None:
    srv = server()
    for name, value in (
        ("ATT_L1_X", 2.5),
        ("ATT_G2_Z", 1.25),
        ("POS_RHO_F", 0.7),
        ("POS_C4_Y", 0.123456789),
        ("LOOP_POS_HZ", 250.0),
        ("MPC_LAND_SPEED", 0.3),
        ("COM_DISARM_LAND", -1.0),
        ("NAV_DLL_ACT", 3),
    ):
        assert srv.set(name, value) is None, name
    gains_path, service_path = srv.save(tmp_path / "out" / "gains.toml", tmp_path / "svc.toml")
    assert gains_path.is_file() and service_path.is_file()

    gains = load_gains(gains_path)
    assert gains == replace(srv.gains, source=str(gains_path))
    assert gains.attitude.L1 == (2.5, 1.0, 1.0) and gains.position.C4[1] == 0.123456789
    service = load_service_settings(service_path)
    assert service == srv.service and service.gcs_loss_action is LinkLossAction.LAND
    again = ParameterServer(gains, service)
    assert again.values() == srv.values()
    left = {p.name for p in tmp_path.rglob("*")}
    assert left == {"out", "svc.toml", "gains.toml"}  # no temporary files left behind


def test_shipped_service_file() -> None:
    assert SERVICE_FILE.name == "service.toml" and SERVICE_FILE.parent.name == "params"
    assert load_service_settings() == load_service_settings(SERVICE_FILE) == ServiceSettings()
    text = SERVICE_FILE.read_text()
    assert text == format_service_settings(ServiceSettings())
    for spec in PARAMS:
        if spec.store == "service":
            (line,) = [ln for ln in text.splitlines() if ln.startswith(f"{spec.name} =")]
            assert "#" in line and (spec.unit == "enum" or f"[{spec.unit}]" in line)


def _service_text(**changes: str | None) -> str:
    lines = []
    for line in format_service_settings(ServiceSettings()).splitlines():
        key = line.split(" = ")[0]
        if key in changes:
            if changes[key] is None:
                continue
            line = f"{key} = {changes[key]}"
        lines.append(line)
    return "\n".join(lines) + "\n"


BAD_SERVICE = [
    (_service_text(MPC_XY_CRUISE=None), "MPC_XY_CRUISE", "missing key"),
    (_service_text() + "MPC_XY_CRUSE = 2.0\n", "MPC_XY_CRUSE", "did you mean 'MPC_XY_CRUISE'"),
    (_service_text(MPC_TKO_SPEED="50.0"), "MPC_TKO_SPEED", r"must be in \[0.1, 5\] \(got 50.0\)"),
    (_service_text(NAV_ACC_RAD="0"), "NAV_ACC_RAD", r"must be in \[0.05, 200\] \(got 0.0\)"),
    (_service_text(RTL_RETURN_ALT="nan"), "RTL_RETURN_ALT", "must be finite"),
    (_service_text(COM_OF_LOSS_T="true"), "COM_OF_LOSS_T", "not a bool"),
    (_service_text(COM_OF_LOSS_T='"10"'), "COM_OF_LOSS_T", "must be a number"),
    (_service_text(COM_DL_LOSS_T="10.0"), "COM_DL_LOSS_T", "must be an integer"),  # INT32
    (_service_text(COM_OBL_ACT="2.0"), "COM_OBL_ACT", "must be an integer"),
    (_service_text(COM_OBL_ACT="3"), "COM_OBL_ACT", r"must be one of 0, 1, 2 \(got 3\)"),
    (_service_text(GF_ACTION="4"), "GF_ACTION", r"must be one of 0, 1, 2, 3, 5 \(got 4\)"),
    (_service_text(GF_MAX_VER_DIST="-1.0"), "GF_MAX_VER_DIST", r"must be in \[0, 10000\]"),
    (_service_text(COM_DISARM_LAND="-2"), "COM_DISARM_LAND", r"must be in \[-1, 20\]"),
]


@pytest.mark.parametrize(("text", "key", "rule"), BAD_SERVICE)
def test_bad_service_file_names_file_key_and_rule(
    tmp_path: Path, text: str, key: str, rule: str
) -> None:
    path = tmp_path / "bad.toml"
    path.write_text(text)
    with pytest.raises(ParamsError) as info:
        load_service_settings(path)
    assert re.match(rf"{re.escape(str(path))}: {key}: .*{rule}", str(info.value)), info.value


def test_service_file_unreadable(tmp_path: Path) -> None:
    with pytest.raises(ParamsError, match="no such file"):
        load_service_settings(tmp_path / "missing.toml")
    (tmp_path / "syntax.toml").write_text("MPC_XY_CRUISE = = 2\n")
    with pytest.raises(ParamsError, match="TOML syntax error"):
        load_service_settings(tmp_path / "syntax.toml")


def test_integer_written_for_a_float_setting_is_accepted(tmp_path: Path) -> None:
    path = tmp_path / "svc.toml"
    path.write_text(_service_text(MPC_XY_CRUISE="3", GF_MAX_HOR_DIST="0"))
    s = load_service_settings(path)
    assert s.cruise_speed_m_s == 3.0 and isinstance(s.cruise_speed_m_s, float)
    assert s.fence_max_hor_dist_m == 0.0


def test_gains_property_is_a_gains() -> None:
    srv = server()
    assert isinstance(srv.gains, Gains) and srv.gains == GAINS
    assert srv.gains.source == str(GAINS_PATH)


# --------------------------------------------------------------------------- one check


def test_readme_table_is_the_schema() -> None:
    block = readme_schema_block()
    stale = "README parameter table is stale: put python -m mavctl.model.schema's output there"
    assert block == markdown_table(), stale
    rows = [ln for ln in block.splitlines() if ln.startswith("| `")]
    # the three axes of the 12 gain vectors share a row
    assert len(rows) == 59 + 7 + 10 + 7 - 2 * 12
    (g1,) = [ln for ln in rows if ln.startswith("| `ATT_G1_{X,Y,Z}` |")]
    assert "| gains | `attitude.G1` | - | (1, 5] | > 1 (28) |" in g1
    (cruise,) = [ln for ln in rows if ln.startswith("| `MPC_XY_CRUISE` |")]
    assert "| service | `MPC_XY_CRUISE` | m/s | [0.1, 20] |  | `MPC_XY_CRUISE` |" in cruise
    airframe = [ln for ln in block.splitlines() if ln.startswith("|  | airframe | ")]
    assert len(airframe) == 23 + 7  # one row each: inertia, spring pairs, friction; + battery
    (stop,) = [ln for ln in airframe if "`rig.roll_limit_deg`" in ln]
    assert "| deg | (0, 90) |" in stop


def test_written_gains_file_comments_come_from_the_schema() -> None:
    lines = format_gains(GAINS).splitlines()
    (g1,) = [ln for ln in lines if ln.startswith("G1 = ")]
    assert g1.split("#", 1)[1].startswith(" ATT_G1_{X,Y,Z} [-] (1, 5]: Gamma_1 (28)")
    (rate,) = [ln for ln in lines if ln.startswith("position_rate_hz = ")]
    assert rate.split("#", 1)[1] == " LOOP_POS_HZ [Hz] (0, 10000]: position loop rate"
    (rho,) = [ln for ln in lines if ln.startswith("rho_F_N = ")]
    assert "# POS_RHO_F [N] (0, 1e6]: rho_F, force disturbance bound (8)" in rho


# A value beyond a cap (the paper has no upper bound; these would overflow the laws) or
# against the paper's condition, and the reason both the gains file and PARAM_SET give.
REFUSED_BOTH_WAYS = [
    ("ATT_G1_Y", 1e30, "must be <= 5 (got 1e+30)"),
    ("POS_G3_X", 6.0, "must be <= 5 (got 6.0)"),
    ("ATT_C1_Z", 2e6, "must be <= 1e+06 (got 2000000.0)"),
    ("POS_RHO_F", 1e7, "must be <= 1e+06 (got 10000000.0)"),
    ("LOOP_ATT_HZ", 20000.0, "must be <= 10000 (got 20000.0)"),
    ("ATT_G2_X", 2.0, "must be in (1, 2) (got 2.0)"),  # 2I - Gamma_2 > 0 in (32)
    ("POS_G4_Z", 1.0, "must be in (1, 2) (got 1.0)"),
    ("POS_G3_Y", 0.5, "must be > 1 (got 0.5)"),
    ("ATT_L2_Y", -1.0, "must be > 0 (got -1.0)"),
]


@pytest.mark.parametrize(("name", "value", "reason"), REFUSED_BOTH_WAYS)
def test_gains_file_refuses_with_file_key_and_reason(
    tmp_path: Path, name: str, value: float, reason: str
) -> None:
    key = PARAMS[param_index(name)].where
    path = tmp_path / "gains.toml"
    path.write_text(format_gains(gains_from({**GAINS_VALUES, name: value}, GAINS)))
    with pytest.raises(ParamsError) as info:
        load_gains(path)
    assert str(info.value) == f"{path}: {key}: {reason}"


@pytest.mark.parametrize(("name", "value", "reason"), REFUSED_BOTH_WAYS)
def test_param_set_refuses_with_the_same_reason(name: str, value: float, reason: str) -> None:
    srv = server()
    pv, st = decoded(srv.handle(param_set(name, value), 0.0))
    assert pv.param_id == name and pv.param_value == f32(GAINS_VALUES[name])  # the old value
    assert st.get_type() == "STATUSTEXT" and st.text == f"{name}: {reason}"
    assert srv.gains == GAINS
