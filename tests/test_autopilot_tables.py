"""The commander's tables: every stream has an encoder, every command handler is acked.

mavctl.autopilot.streams.STREAMS and mavctl.autopilot.commands.COMMANDS replace two switches;
these tests hold the tables against lists written out here (PX4's telemetry set and send
order, the MAV_CMDs mavctl answers), drive them through the commander's real entry points
(`handle`, `telemetry`) and check that every answer packs on the wire.
"""

from __future__ import annotations

import math
from pathlib import Path

import pytest

from mavctl.autopilot.commander import Autopilot
from mavctl.autopilot.commands import COMMANDS
from mavctl.autopilot.param_protocol import ParameterServer
from mavctl.autopilot.streams import STREAMS, encode_stream
from mavctl.core.state import VehicleState
from mavctl.link.battery import BatteryReport
from mavctl.link.dialect import mavlink
from mavctl.link.geodesy import Home
from mavctl.model.loader import load_gains

ROOT = Path(__file__).resolve().parent.parent
GAINS = load_gains(ROOT / "params/gains/flight.toml")
HOME = Home(-23.2123, -45.8739, 610.0)
A = mavlink
NR = 4
GCS = (255, 190)
LEVEL = (1.0, 0.0, 0.0, 0.0)
GROUND = VehicleState(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), LEVEL, (0.0, 0.0, 0.0))
HOVER = VehicleState(1.0, (1.0, -2.0, 3.0), (0.3, 0.1, -0.05), LEVEL, (0.01, -0.02, 0.03))
# the telemetry mavctl streams, in the order streams due together are sent
EXPECTED_STREAMS = (
    "HEARTBEAT",
    "SYS_STATUS",
    "EXTENDED_SYS_STATE",
    "GPS_RAW_INT",
    "GLOBAL_POSITION_INT",
    "HOME_POSITION",
    "ATTITUDE",
    "ATTITUDE_QUATERNION",
    "LOCAL_POSITION_NED",
    "VFR_HUD",
    "ACTUATOR_OUTPUT_STATUS",
    "MISSION_CURRENT",
    "POSITION_TARGET_LOCAL_NED",
    "BATTERY_STATUS",  # battery slice
)
NAN = math.nan


def _send(ap: Autopilot, msg, state: VehicleState | None, wall: float = 0.5) -> list:
    gcs = mavlink.MAVLink(None, *GCS)
    wire = gcs.decode(bytearray(msg.pack(gcs)))
    return ap.handle(wire, state, True, wall)


def _upload_one_waypoint(ap: Autopilot) -> None:
    gcs = mavlink.MAVLink(None, *GCS)
    _send(ap, gcs.mission_count_encode(1, 1, 1, A.MAV_MISSION_TYPE_MISSION), GROUND)
    item = gcs.mission_item_int_encode(
        1, 1, 0, A.MAV_FRAME_LOCAL_NED, A.MAV_CMD_NAV_WAYPOINT, 0, 1, 0, 0, 0, NAN, 0, 0, -3.0
    )
    _send(ap, item, GROUND)
    assert len(ap.missions.items) == 1


def _autopilot(tmp_path: Path, flying: bool) -> Autopilot:
    """Disarmed on the ground, or armed and hovering with a setpoint; one mission item."""
    ap = Autopilot(NR, HOME, ParameterServer(GAINS))
    ap.storage = (tmp_path / "gains.toml", tmp_path / "service.toml")
    _upload_one_waypoint(ap)
    if flying:
        gcs = mavlink.MAVLink(None, *GCS)
        _send(
            ap,
            gcs.command_long_encode(1, 1, A.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, *[0] * 6),
            GROUND,
        )
        sp, _ = ap.update(HOVER, 0.6)
        assert ap.armed and sp is not None
        ap.battery = BatteryReport(0, 1, 1, 11.4, 5.0, 0.5, 700, 3000, 600)  # the vehicle's
    return ap


def _command(ap: Autopilot, cmd: int, params: tuple, use_int: bool, state: VehicleState) -> list:
    p = list(params) + [0.0] * (7 - len(params))
    gcs = mavlink.MAVLink(None, *GCS)
    if use_int:
        x, y = (int(round(v * 1e7)) if math.isfinite(v) else 0 for v in p[4:6])
        msg = gcs.command_int_encode(1, 1, 0, cmd, 0, 0, *p[:4], x, y, p[6])
    else:
        msg = gcs.command_long_encode(1, 1, cmd, 0, *p)
    return _send(ap, msg, state)


def _packs(msg) -> str:
    """The message type after a round trip through the wire."""
    enc = mavlink.MAVLink(None, 1, 1)
    return mavlink.MAVLink(None, *GCS).decode(bytearray(msg.pack(enc))).get_type()


# every command in the table: (flying?, params 1..7, the ACK result with these params)
CASES = {
    A.MAV_CMD_COMPONENT_ARM_DISARM: (False, (1,), A.MAV_RESULT_ACCEPTED),
    A.MAV_CMD_NAV_TAKEOFF: (True, (0, 0, 0, NAN, NAN, NAN, 615.0), A.MAV_RESULT_ACCEPTED),
    A.MAV_CMD_NAV_LAND: (True, (), A.MAV_RESULT_ACCEPTED),
    A.MAV_CMD_NAV_RETURN_TO_LAUNCH: (True, (), A.MAV_RESULT_ACCEPTED),
    A.MAV_CMD_MISSION_START: (True, (0,), A.MAV_RESULT_ACCEPTED),
    A.MAV_CMD_DO_SET_MODE: (True, (1, 4, 3), A.MAV_RESULT_ACCEPTED),
    A.MAV_CMD_DO_REPOSITION: (
        True,
        (-1, 0, 0, NAN, -23.2122, -45.8738, 614.0),
        A.MAV_RESULT_ACCEPTED,
    ),
    A.MAV_CMD_DO_CHANGE_SPEED: (True, (1, 1.5), A.MAV_RESULT_ACCEPTED),
    A.MAV_CMD_SET_MESSAGE_INTERVAL: (True, (A.MAVLINK_MSG_ID_ATTITUDE, 1e5), A.MAV_RESULT_ACCEPTED),
    A.MAV_CMD_REQUEST_MESSAGE: (True, (A.MAVLINK_MSG_ID_VFR_HUD,), A.MAV_RESULT_ACCEPTED),
    A.MAV_CMD_GET_HOME_POSITION: (True, (), A.MAV_RESULT_ACCEPTED),
    A.MAV_CMD_DO_SET_HOME: (True, (1,), A.MAV_RESULT_ACCEPTED),
    A.MAV_CMD_REQUEST_AUTOPILOT_CAPABILITIES: (True, (1,), A.MAV_RESULT_ACCEPTED),
    A.MAV_CMD_DO_SET_MISSION_CURRENT: (True, (0,), A.MAV_RESULT_ACCEPTED),
    A.MAV_CMD_PREFLIGHT_STORAGE: (False, (1,), A.MAV_RESULT_ACCEPTED),
    # qgc
    A.MAV_CMD_REQUEST_PROTOCOL_VERSION: (False, (1,), A.MAV_RESULT_ACCEPTED),
    A.MAV_CMD_DO_ORBIT: (True, (3.0, 1.0, 0, NAN, NAN, NAN, NAN), A.MAV_RESULT_ACCEPTED),
    A.MAV_CMD_DO_SET_ROI_LOCATION: (
        True,
        (0, 0, 0, 0, -23.2122, -45.8738, 610.0),
        A.MAV_RESULT_ACCEPTED,
    ),
    A.MAV_CMD_DO_SET_ROI_NONE: (True, (), A.MAV_RESULT_ACCEPTED),
}
RESULTS = {
    getattr(A, n) for n in dir(A) if n.startswith("MAV_RESULT_") and n != "MAV_RESULT_ENUM_END"
}


def test_the_command_table_is_the_list_of_answered_commands():
    assert set(COMMANDS) == set(CASES)


@pytest.mark.parametrize("use_int", [False, True])
@pytest.mark.parametrize("cmd", sorted(CASES))
def test_every_command_in_the_table_is_acked_to_its_sender(tmp_path, cmd, use_int):
    flying, params, expected = CASES[cmd]
    ap = _autopilot(tmp_path, flying)
    out = _command(ap, cmd, params, use_int, HOVER if flying else GROUND)
    assert out and out[0].get_type() == "COMMAND_ACK"  # the ACK comes first
    assert [m.get_type() for m in out].count("COMMAND_ACK") == 1
    ack = out[0]
    assert (ack.command, ack.result) == (cmd, expected)
    assert (ack.target_system, ack.target_component) == GCS
    assert all(_packs(m) == m.get_type() for m in out)


@pytest.mark.parametrize("cmd", sorted(CASES))
def test_every_command_survives_nan_parameters_with_one_ack(tmp_path, cmd):
    ap = _autopilot(tmp_path, flying=True)
    out = _command(ap, cmd, (NAN,) * 7, False, HOVER)
    acks = [m for m in out if m.get_type() == "COMMAND_ACK"]
    assert len(acks) == 1 and acks[0].command == cmd and acks[0].result in RESULTS
    assert acks[0].result != A.MAV_RESULT_UNSUPPORTED or cmd == A.MAV_CMD_PREFLIGHT_STORAGE


def test_a_command_outside_the_table_is_unsupported(tmp_path):
    ap = _autopilot(tmp_path, flying=True)
    out = _command(ap, A.MAV_CMD_DO_FLIGHTTERMINATION, (1,), False, HOVER)
    assert [(m.get_type(), m.result) for m in out] == [("COMMAND_ACK", A.MAV_RESULT_UNSUPPORTED)]


def test_the_stream_table_is_the_telemetry_set_in_send_order(tmp_path):
    assert tuple(STREAMS) == EXPECTED_STREAMS
    ap = _autopilot(tmp_path, flying=True)
    out = ap.telemetry(HOVER, 1.0, False, (0.4,) * NR, True)
    assert tuple(m.get_type() for m in out) == EXPECTED_STREAMS  # all due at once, in order
    assert all(_packs(m) == m.get_type() for m in out)


def test_every_message_id_is_requestable_exactly_when_it_is_a_stream(tmp_path):
    ap = _autopilot(tmp_path, flying=True)
    for msg_id, cls in sorted(mavlink.mavlink_map.items()):
        out = _command(ap, A.MAV_CMD_REQUEST_MESSAGE, (msg_id,), False, HOVER)
        ack, rest = out[0], [m.get_type() for m in out[1:]]
        if cls.msgname in EXPECTED_STREAMS or cls.msgname in (
            "AUTOPILOT_VERSION",
            "PROTOCOL_VERSION",
        ):
            assert ack.result == A.MAV_RESULT_ACCEPTED and rest == [cls.msgname], cls.msgname
        else:
            assert ack.result == A.MAV_RESULT_UNSUPPORTED and rest == [], cls.msgname
        interval = _command(ap, A.MAV_CMD_SET_MESSAGE_INTERVAL, (msg_id, -1), False, HOVER)[0]
        accepted = (
            A.MAV_RESULT_ACCEPTED if cls.msgname in EXPECTED_STREAMS else A.MAV_RESULT_UNSUPPORTED
        )
        assert interval.result == accepted, cls.msgname
    # every stream was switched off by its SET_MESSAGE_INTERVAL -1
    assert ap.telemetry(HOVER, 10.0, False, (0.4,) * NR, True) == []


@pytest.mark.parametrize(
    "state",
    [
        HOVER,
        VehicleState(5e6, (4e7, -4e7, 1e7), (1e5, -1e5, 1e5), LEVEL, (50.0, -50.0, 50.0)),
    ],
    ids=["hover", "runaway"],
)
def test_every_encoder_packs_its_own_message(tmp_path, state):
    ap = _autopilot(tmp_path, flying=True)
    for name, stream in STREAMS.items():
        out = encode_stream(ap, stream, state, (0.5,) * NR)
        assert [_packs(m) for m in out] == [name], name
    assert encode_stream(ap, STREAMS["ATTITUDE"], None, ()) == []  # no state: nothing
    assert [m.get_type() for m in encode_stream(ap, STREAMS["HEARTBEAT"], None, ())] == [
        "HEARTBEAT"
    ]
