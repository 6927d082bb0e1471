"""Tests of the vehicle side of the MAVLink mission protocol (mavctl/autopilot/mission.py).

A pymavlink-like ground station (system 255, component 190) builds its messages with
``mavlink.MAVLink(None, 255, 190).<name>_encode(...)``; every message, both ways, is packed
and parsed back (MAVLink 2) before it is used, so only wire-valid messages take part.
"""

from __future__ import annotations

import math

import pytest

from mavctl.autopilot.mission import REREQUEST_HOLDOFF_S, MissionServer, validate_mission
from mavctl.autopilot.mission_types import SUPPORTED_COMMANDS, MissionItem
from mavctl.link.dialect import mavlink

NAN = float("nan")
FR_REL = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT_INT
FR_REL_F = mavlink.MAV_FRAME_GLOBAL_RELATIVE_ALT  # non-INT variant, as some GCS send it
FR_AMSL = mavlink.MAV_FRAME_GLOBAL_INT
FR_LOCAL = mavlink.MAV_FRAME_LOCAL_NED
FR_MISSION = mavlink.MAV_FRAME_MISSION
FENCE = mavlink.MAV_MISSION_TYPE_FENCE
RALLY = mavlink.MAV_MISSION_TYPE_RALLY
LAT, LON = -232123000, -458739000  # degE7


def wire(msg, enc: mavlink.MAVLink):
    """Pack msg with enc and parse it back: the message as the other end receives it."""
    parsed = mavlink.MAVLink(None).parse_buffer(bytearray(msg.pack(enc)))
    assert parsed is not None and len(parsed) == 1
    assert parsed[0].get_type() == msg.get_type()
    return parsed[0]


class Gcs:
    """A ground station: builds wire-valid messages addressed to the vehicle (1, 1)."""

    def __init__(self, sysid: int = 255, compid: int = 190, target: tuple = (1, 1)) -> None:
        self.enc = mavlink.MAVLink(None, sysid, compid)
        self.addr = (sysid, compid)
        self.ts, self.tc = target

    def _m(self, name: str, *args):
        return wire(getattr(self.enc, name + "_encode")(*args), self.enc)

    def count(self, n: int, mission_type: int = 0):
        return self._m("mission_count", self.ts, self.tc, n, mission_type)

    def item(self, it: MissionItem, current: int = 0, mission_type: int = 0):
        return self._m(
            "mission_item_int",
            self.ts,
            self.tc,
            it.seq,
            it.frame,
            it.command,
            current,
            it.autocontinue,
            it.param1,
            it.param2,
            it.param3,
            it.param4,
            it.x,
            it.y,
            it.z,
            mission_type,
        )

    def legacy_item(self, seq, frame, command, params, x, y, z, current=0):
        return self._m(
            "mission_item", self.ts, self.tc, seq, frame, command, current, 1, *params, x, y, z, 0
        )

    def request_list(self, mission_type: int = 0):
        return self._m("mission_request_list", self.ts, self.tc, mission_type)

    def request_int(self, seq: int, mission_type: int = 0):
        return self._m("mission_request_int", self.ts, self.tc, seq, mission_type)

    def request(self, seq: int, mission_type: int = 0):
        return self._m("mission_request", self.ts, self.tc, seq, mission_type)

    def ack(self, result: int, mission_type: int = 0):
        return self._m("mission_ack", self.ts, self.tc, result, mission_type)

    def clear_all(self, mission_type: int = 0):
        return self._m("mission_clear_all", self.ts, self.tc, mission_type)

    def set_current(self, seq: int):
        return self._m("mission_set_current", self.ts, self.tc, seq)


VEHICLE_ENC = mavlink.MAVLink(None, 1, 1)


def send(server: MissionServer, msg, now_s: float = 0.0) -> list:
    """Feed msg to the server; its answers as the GCS receives them."""
    return [wire(m, VEHICLE_ENC) for m in server.handle(msg, now_s)]


def tick(server: MissionServer, now_s: float) -> list:
    return [wire(m, VEHICLE_ENC) for m in server.tick(now_s)]


def of_type(msgs: list, name: str) -> list:
    return [m for m in msgs if m.get_type() == name]


def the_ack(msgs: list):
    acks = of_type(msgs, "MISSION_ACK")
    assert len(acks) == 1, msgs
    return acks[0]


def assert_request(msgs: list, seq: int, to: tuple = (255, 190)) -> None:
    assert [m.get_type() for m in msgs] == ["MISSION_REQUEST_INT"], msgs
    r = msgs[0]
    assert (r.seq, r.target_system, r.target_component, r.mission_type) == (seq, *to, 0)


def same_item(a: MissionItem, b: MissionItem) -> bool:
    """Field-wise equality, NaN equal to NaN."""
    return all(
        (isinstance(u, float) and isinstance(v, float) and math.isnan(u) and math.isnan(v))
        or u == v
        for u, v in zip(a, b, strict=True)
    )


def same_mission(a, b) -> bool:
    return len(a) == len(b) and all(same_item(u, v) for u, v in zip(a, b, strict=True))


def item(seq, cmd, frame=FR_REL, p=(0.0, 0.0, 0.0, 0.0), x=LAT, y=LON, z=10.0, auto=1):
    return MissionItem(seq, frame, cmd, auto, *p, x, y, z)


def full_mission() -> list[MissionItem]:
    """Every supported command; global relative (both variants), AMSL and local frames.

    Values are exact in float32, so they survive the wire unchanged."""
    return [
        item(0, mavlink.MAV_CMD_NAV_TAKEOFF, p=(0.0, 0.0, 0.0, NAN), z=10.0),
        item(1, mavlink.MAV_CMD_NAV_WAYPOINT, p=(2.0, 0.5, 0.0, NAN), x=LAT + 900, z=15.0),
        item(2, mavlink.MAV_CMD_DO_CHANGE_SPEED, FR_MISSION, (1.0, 3.0, -1.0, 0.0), 0, 0, 0.0),
        item(3, mavlink.MAV_CMD_NAV_WAYPOINT, FR_AMSL, (0.0, 0.0, 0.0, 90.0), z=630.0),
        item(4, mavlink.MAV_CMD_NAV_LOITER_TIME, FR_LOCAL, (5.0, 0.0, 0.0, NAN), 50000, -20000, -8),
        item(5, mavlink.MAV_CMD_DO_JUMP, FR_MISSION, (1.0, 2.0, 0.0, 0.0), 0, 0, 0.0),
        item(6, mavlink.MAV_CMD_NAV_WAYPOINT, FR_REL_F, (0.0, 1.0, 0.0, 0.0), y=LON + 900),
        item(7, mavlink.MAV_CMD_NAV_LOITER_UNLIM, p=(0.0, 0.0, 0.0, 45.0), z=12.0),
        item(8, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, FR_MISSION, x=0, y=0, z=0.0),
        item(9, mavlink.MAV_CMD_NAV_LAND, p=(0.0, 0.0, 0.0, NAN), z=0.0),
        item(10, mavlink.MAV_CMD_DO_SET_ROI_LOCATION, p=(0.0, 0.0, 0.0, 0.0), z=0.0),  # qgc
        item(11, mavlink.MAV_CMD_DO_SET_ROI_NONE, FR_MISSION, x=0, y=0, z=0.0),  # qgc
    ]


def short_mission(n: int = 3, z: float = 20.0) -> list[MissionItem]:
    return [item(i, mavlink.MAV_CMD_NAV_WAYPOINT, x=LAT + 100 * i, z=z) for i in range(n)]


def upload(server, gcs, items, now_s=0.0, current=None):
    """The GCS side of a complete upload; returns the server's last answer."""
    out = send(server, gcs.count(len(items)), now_s)
    while of_type(out, "MISSION_REQUEST_INT"):
        seq = out[0].seq
        out = send(server, gcs.item(items[seq], int(seq == current)), now_s)
    return out


class Recorder:
    def __init__(self) -> None:
        self.calls: list[tuple] = []

    def __call__(self, items) -> None:
        self.calls.append(items)


@pytest.fixture
def server() -> MissionServer:
    s = MissionServer()
    s.on_mission_changed = Recorder()
    return s


def test_full_round_trip(server):
    gcs = Gcs()
    mission = full_mission()
    assert set(SUPPORTED_COMMANDS) <= {it.command for it in mission}
    out = send(server, gcs.count(len(mission)))
    for seq, it in enumerate(mission):
        assert_request(out, seq)
        out = send(server, gcs.item(it))
    ack = the_ack(out)
    assert (ack.type, ack.target_system, ack.target_component, ack.mission_type) == (
        mavlink.MAV_MISSION_ACCEPTED,
        255,
        190,
        0,
    )
    (cur,) = of_type(out, "MISSION_CURRENT")
    assert (cur.seq, cur.total, cur.mission_state) == (0, 12, mavlink.MISSION_STATE_NOT_STARTED)
    assert same_mission(server.items, mission)
    assert len(server.on_mission_changed.calls) == 1
    assert same_mission(server.on_mission_changed.calls[0], mission)
    assert validate_mission(server.items) == (mavlink.MAV_MISSION_ACCEPTED, -1)

    # download by another station: COUNT, then the items in any order, then its ACK
    qgc = Gcs(254, 190)
    assert server.set_current(3)
    (count,) = send(server, qgc.request_list())
    assert count.get_type() == "MISSION_COUNT"
    assert (count.count, count.target_system, count.target_component, count.mission_type) == (
        12,
        254,
        190,
        0,
    )
    got = {}
    for seq in [*range(12), 4]:  # and one repeated
        (m,) = send(server, qgc.request_int(seq))
        assert m.get_type() == "MISSION_ITEM_INT"
        assert (m.target_system, m.target_component, m.mission_type) == (254, 190, 0)
        assert m.current == int(seq == 3)
        got[seq] = MissionItem.from_msg(m)
    assert same_mission([got[i] for i in range(len(mission))], mission)
    assert send(server, qgc.ack(mavlink.MAV_MISSION_ACCEPTED)) == []
    assert len(server.on_mission_changed.calls) == 1


def test_lost_request_re_requested_then_abandoned(server):
    gcs = Gcs()
    old = short_mission(2)
    upload(server, gcs, old)
    new = short_mission(3, z=50.0)
    assert_request(send(server, gcs.count(3), 10.0), 0)
    assert_request(send(server, gcs.item(new[0]), 10.25), 1)
    # the station never answers: request 1 again every timeout_s, `retries` times
    t = 10.25
    assert tick(server, t + 1.4) == []
    for _ in range(server.retries):
        t += server.timeout_s
        assert tick(server, t - 0.01) == []
        assert_request(tick(server, t), 1)
    assert tick(server, t + server.timeout_s - 0.01) == []
    out = tick(server, t + server.timeout_s)
    ack = the_ack(out)
    assert (ack.type, ack.target_system, ack.target_component) == (
        mavlink.MAV_MISSION_OPERATION_CANCELLED,
        255,
        190,
    )
    assert not server.uploading
    assert same_mission(server.items, old)
    assert len(server.on_mission_changed.calls) == 1  # only the old mission
    assert tick(server, t + 100.0) == []
    # a late item: no upload any more
    late = the_ack(send(server, gcs.item(new[1]), t + 101.0))
    assert late.type == mavlink.MAV_MISSION_ERROR
    assert same_mission(server.items, old)


def test_retries_restart_with_each_item(server):
    gcs = Gcs()
    mission = short_mission(3)
    send(server, gcs.count(3), 0.0)
    for k in range(4):
        assert_request(tick(server, 1.5 * (k + 1)), 0)
    assert_request(send(server, gcs.item(mission[0]), 6.1), 1)  # progress: counter reset
    for k in range(5):
        assert_request(tick(server, 6.1 + 1.5 * (k + 1)), 1)
    assert server.uploading
    assert_request(send(server, gcs.item(mission[1]), 14.0), 2)
    out = send(server, gcs.item(mission[2]), 14.1)
    assert the_ack(out).type == mavlink.MAV_MISSION_ACCEPTED


def test_zero_retries_abandons_after_one_timeout():
    s = MissionServer(timeout_s=0.5, retries=0)
    send(s, Gcs().count(2), 0.0)
    assert the_ack(tick(s, 0.5)).type == mavlink.MAV_MISSION_OPERATION_CANCELLED


def test_duplicated_items_ignored(server):
    gcs = Gcs()
    mission = short_mission(3)
    send(server, gcs.count(3), 0.0)
    assert_request(send(server, gcs.item(mission[0]), 0.0), 1)
    # the same item again at once: dropped, and no second request right away (hold-off)
    assert send(server, gcs.item(mission[0]), 0.01) == []
    # again later: dropped, the needed one requested
    assert_request(send(server, gcs.item(mission[0]), 0.01 + REREQUEST_HOLDOFF_S), 1)
    assert_request(send(server, gcs.item(mission[1]), 0.5), 2)
    assert_request(send(server, gcs.item(mission[0]), 1.0), 2)
    assert_request(send(server, gcs.item(mission[1]), 1.5), 2)
    out = send(server, gcs.item(mission[2]), 2.0)
    assert the_ack(out).type == mavlink.MAV_MISSION_ACCEPTED
    assert same_mission(server.items, mission)
    assert len(server.on_mission_changed.calls) == 1


def test_out_of_order_items_not_stored(server):
    gcs = Gcs()
    mission = short_mission(4)
    assert_request(send(server, gcs.count(4), 0.0), 0)
    assert_request(send(server, gcs.item(mission[2]), 0.5), 0)  # ahead: dropped, 0 again
    assert_request(send(server, gcs.item(mission[0]), 0.6), 1)
    assert_request(send(server, gcs.item(mission[3]), 1.0), 1)
    assert_request(send(server, gcs.item(mission[1]), 1.1), 2)
    assert_request(send(server, gcs.item(mission[2]), 1.2), 3)
    assert the_ack(send(server, gcs.item(mission[3]), 1.3)).type == mavlink.MAV_MISSION_ACCEPTED
    assert same_mission(server.items, mission)


def test_item_beyond_count_is_invalid_sequence(server):
    gcs = Gcs()
    old = short_mission(2)
    upload(server, gcs, old)
    send(server, gcs.count(2), 1.0)
    bad = item(5, mavlink.MAV_CMD_NAV_WAYPOINT)
    ack = the_ack(send(server, gcs.item(bad), 1.1))
    assert ack.type == mavlink.MAV_MISSION_INVALID_SEQUENCE
    assert not server.uploading
    assert same_mission(server.items, old)


def test_count_zero_clears(server):
    gcs = Gcs()
    upload(server, gcs, short_mission(3))
    out = send(server, gcs.count(0), 1.0)
    assert the_ack(out).type == mavlink.MAV_MISSION_ACCEPTED
    (cur,) = of_type(out, "MISSION_CURRENT")
    assert (cur.seq, cur.total, cur.mission_state) == (0, 65535, mavlink.MISSION_STATE_NO_MISSION)
    assert server.items == ()
    assert server.on_mission_changed.calls[-1] == ()
    assert len(server.on_mission_changed.calls) == 2
    assert not server.uploading


@pytest.mark.parametrize("count", [501, 65535])
def test_count_above_capacity_no_space(server, count):
    gcs = Gcs()
    old = short_mission(2)
    upload(server, gcs, old)
    ack = the_ack(send(server, gcs.count(count), 1.0))
    assert (ack.type, ack.target_system, ack.target_component) == (
        mavlink.MAV_MISSION_NO_SPACE,
        255,
        190,
    )
    assert not server.uploading
    assert same_mission(server.items, old)
    assert tick(server, 100.0) == []


def test_capacity_is_the_limit():
    s = MissionServer(capacity=500)
    assert_request(send(s, Gcs().count(500)), 0)
    small = MissionServer(capacity=3)
    assert the_ack(upload(small, Gcs(), short_mission(3))).type == mavlink.MAV_MISSION_ACCEPTED
    assert the_ack(send(small, Gcs().count(4))).type == mavlink.MAV_MISSION_NO_SPACE
    assert len(small.items) == 3


@pytest.mark.parametrize(
    "bad, result",
    [
        (item(1, mavlink.MAV_CMD_DO_SET_SERVO, FR_MISSION), mavlink.MAV_MISSION_UNSUPPORTED),
        (item(1, mavlink.MAV_CMD_NAV_LOITER_TURNS), mavlink.MAV_MISSION_UNSUPPORTED),
        (
            item(1, mavlink.MAV_CMD_NAV_WAYPOINT, mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT),
            mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
        ),
        (item(1, mavlink.MAV_CMD_NAV_WAYPOINT, FR_MISSION), mavlink.MAV_MISSION_UNSUPPORTED_FRAME),
        (
            item(1, mavlink.MAV_CMD_NAV_LAND, mavlink.MAV_FRAME_BODY_FRD),
            mavlink.MAV_MISSION_UNSUPPORTED_FRAME,
        ),
    ],
)
def test_unsupported_command_or_frame_refused_old_kept(server, bad, result):
    gcs = Gcs()
    old = short_mission(2)
    upload(server, gcs, old)
    new = short_mission(3, z=40.0)
    new[1] = bad
    send(server, gcs.count(3), 1.0)
    send(server, gcs.item(new[0]), 1.1)
    ack = the_ack(send(server, gcs.item(new[1]), 1.2))
    assert (ack.type, ack.target_system, ack.target_component, ack.mission_type) == (
        result,
        255,
        190,
        0,
    )
    assert not server.uploading
    assert same_mission(server.items, old)
    assert len(server.on_mission_changed.calls) == 1
    # the rest of the mission is not wanted any more
    assert the_ack(send(server, gcs.item(new[2]), 1.3)).type == mavlink.MAV_MISSION_ERROR
    # the refused item sent again (our ACK lost): the same ACK again
    assert the_ack(send(server, gcs.item(new[1]), 1.4)).type == result


def test_positionless_commands_ignore_the_frame(server):
    terrain = mavlink.MAV_FRAME_GLOBAL_TERRAIN_ALT_INT
    mission = [
        item(0, mavlink.MAV_CMD_NAV_TAKEOFF),
        item(1, mavlink.MAV_CMD_DO_CHANGE_SPEED, terrain, (1.0, 2.0, -1.0, 0.0), x=7, y=9),
        item(2, mavlink.MAV_CMD_DO_JUMP, mavlink.MAV_FRAME_BODY_FRD, (0.0, 1.0, 0.0, 0.0)),
        item(3, mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH, terrain, z=NAN),
    ]
    assert the_ack(upload(server, Gcs(), mission)).type == mavlink.MAV_MISSION_ACCEPTED
    assert same_mission(server.items, mission)


def wp(seq=0, p=(0.0, 0.0, 0.0, 0.0), **kw):
    return item(seq, mavlink.MAV_CMD_NAV_WAYPOINT, p=p, **kw)


def jump(seq, target, repeat=1.0):
    return item(seq, mavlink.MAV_CMD_DO_JUMP, FR_MISSION, (target, repeat, 0.0, 0.0), 0, 0, 0.0)


def speed(seq, kind, value, throttle=-1.0):
    return item(seq, mavlink.MAV_CMD_DO_CHANGE_SPEED, FR_MISSION, (kind, value, throttle, 0.0))


INF = float("inf")


@pytest.mark.parametrize(
    "bad, result",
    [
        (wp(1, (-1.0, 0.0, 0.0, 0.0)), mavlink.MAV_MISSION_INVALID_PARAM1),  # negative hold
        (wp(1, (NAN, 0.0, 0.0, 0.0)), mavlink.MAV_MISSION_INVALID_PARAM1),
        (wp(1, (0.0, -2.0, 0.0, 0.0)), mavlink.MAV_MISSION_INVALID_PARAM2),
        (wp(1, (0.0, NAN, 0.0, 0.0)), mavlink.MAV_MISSION_INVALID_PARAM2),
        (wp(1, (0.0, 0.0, INF, 0.0)), mavlink.MAV_MISSION_INVALID_PARAM3),
        (wp(1, (0.0, 0.0, 0.0, INF)), mavlink.MAV_MISSION_INVALID_PARAM4),
        (wp(1, z=NAN), mavlink.MAV_MISSION_INVALID_PARAM7),  # NaN altitude
        (wp(1, x=910_000_000), mavlink.MAV_MISSION_INVALID_PARAM5_X),  # lat 91 deg
        (wp(1, y=-1_810_000_000), mavlink.MAV_MISSION_INVALID_PARAM6_Y),  # lon -181 deg
        (wp(1, frame=FR_LOCAL, x=2**31 - 1, y=0), mavlink.MAV_MISSION_INVALID_PARAM5_X),
        (wp(1, frame=FR_LOCAL, x=0, y=2**31 - 1), mavlink.MAV_MISSION_INVALID_PARAM6_Y),
        (wp(1, frame=FR_LOCAL, x=0, y=0, z=INF), mavlink.MAV_MISSION_INVALID_PARAM7),
        (
            item(1, mavlink.MAV_CMD_NAV_LOITER_TIME, p=(-5.0, 0.0, 0.0, 0.0)),
            mavlink.MAV_MISSION_INVALID_PARAM1,
        ),
        (
            item(1, mavlink.MAV_CMD_NAV_LAND, p=(0.0, 5.0, 0.0, 0.0)),
            mavlink.MAV_MISSION_INVALID_PARAM2,
        ),
        (
            item(1, mavlink.MAV_CMD_NAV_TAKEOFF, p=(0.0, 0.0, 0.0, -INF)),
            mavlink.MAV_MISSION_INVALID_PARAM4,
        ),
        (jump(1, 7.0), mavlink.MAV_MISSION_INVALID_PARAM1),  # no item 7 in 3
        (jump(1, 1.0), mavlink.MAV_MISSION_INVALID_PARAM1),  # to itself
        (jump(1, 0.5), mavlink.MAV_MISSION_INVALID_PARAM1),
        (jump(1, -1.0), mavlink.MAV_MISSION_INVALID_PARAM1),
        (jump(1, 0.0, -1.0), mavlink.MAV_MISSION_INVALID_PARAM2),
        (jump(1, 0.0, NAN), mavlink.MAV_MISSION_INVALID_PARAM2),
        (speed(1, 7.0, 3.0), mavlink.MAV_MISSION_INVALID_PARAM1),
        (speed(1, 1.0, -3.0), mavlink.MAV_MISSION_INVALID_PARAM2),
        (speed(1, 1.0, NAN), mavlink.MAV_MISSION_INVALID_PARAM2),
        (speed(1, 1.0, 2.0, INF), mavlink.MAV_MISSION_INVALID_PARAM3),
    ],
)
def test_invalid_values_refused_old_kept(server, bad, result):
    gcs = Gcs()
    old = short_mission(2)
    upload(server, gcs, old)
    new = short_mission(3, z=40.0)
    new[1] = bad
    ack = the_ack(upload(server, gcs, new, 1.0))
    assert ack.type == result
    assert same_mission(server.items, old)
    assert len(server.on_mission_changed.calls) == 1
    assert validate_mission(new) == (result, 1)


@pytest.mark.parametrize(
    "good",
    [
        wp(1, (0.0, 0.0, NAN, NAN)),  # default pass radius and yaw
        item(1, mavlink.MAV_CMD_NAV_LAND, p=(NAN, 2.0, 0.0, NAN)),
        jump(1, 2.0, 0.0),  # forward jump
        speed(1, 3.0, -2.0, NAN),  # back to the default speed
        speed(1, 0.0, -1.0),  # no change
        wp(1, frame=FR_LOCAL, x=-(2**31), y=0),
    ],
)
def test_valid_edge_values_accepted(server, good):
    new = short_mission(3)
    new[1] = good
    assert the_ack(upload(server, Gcs(), new)).type == mavlink.MAV_MISSION_ACCEPTED
    assert same_item(server.items[1], good)


def test_interrupted_upload_restarts_old_kept_until_complete(server):
    gcs = Gcs()
    old = short_mission(2)
    upload(server, gcs, old)
    first = short_mission(4, z=60.0)
    send(server, gcs.count(4), 1.0)
    send(server, gcs.item(first[0]), 1.1)
    send(server, gcs.item(first[1]), 1.2)
    assert same_mission(server.items, old)
    # the station starts again with another mission
    second = short_mission(3, z=70.0)
    assert_request(send(server, gcs.count(3), 1.3), 0)
    assert same_mission(server.items, old)
    assert_request(send(server, gcs.item(second[0]), 1.4), 1)
    assert_request(send(server, gcs.item(second[1]), 1.5), 2)
    assert same_mission(server.items, old)
    assert len(server.on_mission_changed.calls) == 1
    assert the_ack(send(server, gcs.item(second[2]), 1.6)).type == mavlink.MAV_MISSION_ACCEPTED
    assert same_mission(server.items, second)
    assert len(server.on_mission_changed.calls) == 2
    # a repeated MISSION_COUNT (our first request lost) just asks for item 0 again
    send(server, gcs.count(2), 2.0)
    assert_request(send(server, gcs.count(2), 2.5), 0)


def test_second_station_denied_during_upload(server):
    gcs, other = Gcs(), Gcs(254, 190)
    old = short_mission(2)
    upload(server, gcs, old)
    new = short_mission(3, z=80.0)
    send(server, gcs.count(3), 1.0)
    send(server, gcs.item(new[0]), 1.1)
    for msg in (other.count(2), other.item(new[1]), other.clear_all(), other.count(0)):
        ack = the_ack(send(server, msg, 1.2))
        assert (ack.type, ack.target_system, ack.target_component) == (
            mavlink.MAV_MISSION_DENIED,
            254,
            190,
        )
    # the same system, another component, is another station too
    ack = the_ack(send(server, Gcs(255, 191).count(1), 1.2))
    assert (ack.type, ack.target_component) == (mavlink.MAV_MISSION_DENIED, 191)
    # it may still download the stored mission meanwhile
    assert send(server, other.request_list(), 1.3)[0].count == 2
    assert MissionItem.from_msg(send(server, other.request_int(1), 1.3)[0]) == old[1]
    # the first upload is not disturbed
    assert_request(send(server, gcs.item(new[1]), 1.4), 2)
    assert the_ack(send(server, gcs.item(new[2]), 1.5)).type == mavlink.MAV_MISSION_ACCEPTED
    assert same_mission(server.items, new)
    # and then the other station may upload
    assert the_ack(upload(server, other, old, 2.0)).type == mavlink.MAV_MISSION_ACCEPTED
    assert same_mission(server.items, old)


def test_uploader_may_cancel(server):
    gcs = Gcs()
    old = short_mission(2)
    upload(server, gcs, old)
    send(server, gcs.count(3), 1.0)
    assert send(server, gcs.ack(mavlink.MAV_MISSION_OPERATION_CANCELLED), 1.1) == []
    assert not server.uploading
    assert tick(server, 10.0) == []
    assert same_mission(server.items, old)


def test_legacy_mission_item_accepted(server):
    gcs = Gcs()
    send(server, gcs.count(3))
    take = (0.0, 0.0, 0.0, 0.0)
    out = send(
        server,
        gcs.legacy_item(0, FR_REL_F, mavlink.MAV_CMD_NAV_TAKEOFF, take, -23.2123, -45.8739, 10),
    )
    assert_request(out, 1)
    hold = (3.0, 0.0, 0.0, 0.0)
    out = send(server, gcs.legacy_item(1, FR_LOCAL, mavlink.MAV_CMD_NAV_WAYPOINT, hold, 5, -2, -8))
    assert_request(out, 2)
    rtl = mavlink.MAV_CMD_NAV_RETURN_TO_LAUNCH
    out = send(server, gcs.legacy_item(2, FR_MISSION, rtl, take, NAN, NAN, NAN))
    assert the_ack(out).type == mavlink.MAV_MISSION_ACCEPTED
    t, w, r = server.items
    assert t.frame == FR_REL  # the values are now degE7: the _INT frame
    assert abs(t.x - LAT) <= 30 and abs(t.y - LON) <= 30  # float32 on the wire
    assert (t.z, w.frame, w.x, w.y, w.z, w.param1) == (10.0, FR_LOCAL, 50000, -20000, -8.0, 3.0)
    assert (r.frame, r.x, r.y) == (FR_MISSION, 0, 0)


def test_legacy_mission_item_nan_position_refused(server):
    gcs = Gcs()
    send(server, gcs.count(1))
    wpt = mavlink.MAV_CMD_NAV_WAYPOINT
    out = send(server, gcs.legacy_item(0, FR_REL_F, wpt, (0.0,) * 4, NAN, -45.0, 10))
    assert the_ack(out).type == mavlink.MAV_MISSION_INVALID_PARAM5_X
    send(server, gcs.count(1))
    out = send(server, gcs.legacy_item(0, FR_LOCAL, wpt, (0.0,) * 4, 1.0, 1e6, 10))  # > int32
    assert the_ack(out).type == mavlink.MAV_MISSION_INVALID_PARAM6_Y
    assert server.items == ()


def test_legacy_mission_request_answered_with_item_int(server):
    gcs = Gcs()
    mission = short_mission(3)
    upload(server, gcs, mission)
    send(server, gcs.request_list())
    for seq in range(3):
        (m,) = send(server, gcs.request(seq))
        assert m.get_type() == "MISSION_ITEM_INT"
        assert MissionItem.from_msg(m) == mission[seq]


def test_download_out_of_range_and_empty(server):
    gcs = Gcs()
    (count,) = send(server, gcs.request_list())
    assert count.count == 0
    ack = the_ack(send(server, gcs.request_int(0)))
    assert (ack.type, ack.target_system) == (mavlink.MAV_MISSION_INVALID_SEQUENCE, 255)
    upload(server, gcs, short_mission(2))
    send(server, gcs.request_list())
    assert the_ack(send(server, gcs.request_int(2))).type == mavlink.MAV_MISSION_INVALID_SEQUENCE


def test_download_keeps_the_mission_it_announced(server):
    a, b = Gcs(), Gcs(254, 190)
    old = short_mission(3)
    upload(server, a, old)
    assert send(server, a.request_list(), 1.0)[0].count == 3
    new = short_mission(2, z=90.0)
    upload(server, b, new, 1.1)
    assert same_mission(server.items, new)
    (m,) = send(server, a.request_int(2), 1.2)  # not in the new mission, in the announced one
    assert MissionItem.from_msg(m) == old[2]
    assert m.current == 0
    send(server, a.ack(mavlink.MAV_MISSION_ACCEPTED), 1.3)
    assert the_ack(send(server, a.request_int(2), 1.4)).type == (
        mavlink.MAV_MISSION_INVALID_SEQUENCE
    )
    # an abandoned download expires after (retries + 1) * timeout_s: then the current
    # mission answers
    upload(server, b, old, 1.9)
    assert send(server, a.request_list(), 2.0)[0].count == 3
    upload(server, b, new, 2.1)
    tick(server, 10.0)
    assert MissionItem.from_msg(send(server, a.request_int(2), 10.5)[0]) == old[2]
    tick(server, 10.5 + 6 * 1.5 + 0.5)
    assert the_ack(send(server, a.request_int(2), 21.0)).type == (
        mavlink.MAV_MISSION_INVALID_SEQUENCE
    )


FR_GLOBAL = mavlink.MAV_FRAME_GLOBAL  # what QGC sends for fence items
C = mavlink


def fence_plan() -> list[MissionItem]:
    """A QGC-like geofence: an inclusion square, an exclusion triangle, two circles."""
    inc, exc = (
        C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION,
        C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION,
    )
    sq = [(LAT, LON), (LAT + 900, LON), (LAT + 900, LON + 900), (LAT, LON + 900)]
    tri = [(LAT + 100, LON + 100), (LAT + 200, LON + 100), (LAT + 100, LON + 200)]
    items = [item(i, inc, FR_GLOBAL, (4.0, 0, 0, 0), x, y, 0.0) for i, (x, y) in enumerate(sq)]
    items += [
        item(4 + i, exc, FR_GLOBAL, (3.0, 0, 0, 0), x, y, 0.0) for i, (x, y) in enumerate(tri)
    ]
    items.append(item(7, C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, FR_GLOBAL, (50.0, 0, 0, 0)))
    items.append(item(8, C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION, FR_AMSL, (5.0, 0, 0, 0), z=0.0))
    return items


def rally_plan() -> list[MissionItem]:
    return [item(i, C.MAV_CMD_NAV_RALLY_POINT, FR_REL, x=LAT + 300 * i, z=12.0) for i in range(2)]


def upload_plan(server, gcs, items, kind, now_s=0.0):
    """A complete upload of a fence or rally plan; returns the server's last answer."""
    out = send(server, gcs.count(len(items), kind), now_s)
    while of_type(out, "MISSION_REQUEST_INT"):
        assert out[0].mission_type == kind
        out = send(server, gcs.item(items[out[0].seq], mission_type=kind), now_s)
    return out


def download_plan(server, gcs, kind) -> list[MissionItem]:
    (count,) = send(server, gcs.request_list(kind))
    assert (count.get_type(), count.mission_type) == ("MISSION_COUNT", kind)
    got = []
    for seq in range(count.count):
        (m,) = send(server, gcs.request_int(seq, kind))
        assert (m.get_type(), m.mission_type, m.current) == ("MISSION_ITEM_INT", kind, 0)
        got.append(MissionItem.from_msg(m))
    assert of_type(send(server, gcs.ack(C.MAV_MISSION_ACCEPTED, kind)), "MISSION_ACK") == []
    return got


def test_fence_and_rally_stored_next_to_the_mission(server):
    plans = []
    server.on_plan_changed = lambda kind, items: plans.append((kind, items))
    gcs = Gcs()
    mission = short_mission(2)
    upload(server, gcs, mission)
    out = upload_plan(server, gcs, fence_plan(), FENCE)
    ack = the_ack(out)
    assert (ack.type, ack.mission_type, ack.target_system) == (C.MAV_MISSION_ACCEPTED, FENCE, 255)
    assert of_type(out, "MISSION_CURRENT") == []  # the mission's current item is untouched
    assert the_ack(upload_plan(server, gcs, rally_plan(), RALLY)).mission_type == RALLY
    assert same_mission(download_plan(server, gcs, FENCE), fence_plan())
    assert same_mission(download_plan(server, gcs, RALLY), rally_plan())
    assert same_mission(server.fence, fence_plan()) and same_mission(server.rally, rally_plan())
    assert same_mission(server.items, mission)
    assert len(server.on_mission_changed.calls) == 1
    assert [k for k, _ in plans] == [FENCE, RALLY]
    # clear per type: the fence only, then everything
    ack = the_ack(send(server, gcs.clear_all(FENCE)))
    assert (ack.type, ack.mission_type) == (C.MAV_MISSION_ACCEPTED, FENCE)
    assert server.fence == () and len(server.rally) == 2 and len(server.items) == 2
    assert the_ack(send(server, gcs.clear_all(C.MAV_MISSION_TYPE_ALL))).type == 0
    assert server.rally == () and server.items == ()
    assert send(server, gcs.request_list(RALLY))[0].count == 0
    # count 0 clears one plan
    upload_plan(server, gcs, rally_plan(), RALLY)
    assert the_ack(send(server, gcs.count(0, RALLY))).mission_type == RALLY
    assert server.rally == ()


def test_a_plan_item_of_another_type_during_an_upload(server):
    gcs = Gcs()
    out = send(server, gcs.count(2, RALLY))
    assert out[0].mission_type == RALLY
    ack = the_ack(send(server, gcs.item(short_mission(1)[0], mission_type=FENCE)))
    assert (ack.type, ack.mission_type) == (C.MAV_MISSION_ERROR, FENCE)
    assert server.uploading  # the rally upload goes on
    other = Gcs(sysid=254)
    assert the_ack(send(server, other.count(1, FENCE))).type == C.MAV_MISSION_DENIED


POLY_INC = C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_INCLUSION
POLY_EXC = C.MAV_CMD_NAV_FENCE_POLYGON_VERTEX_EXCLUSION


def _vertices(cmd, counts):
    return [
        item(i, cmd, FR_GLOBAL, (n, 0, 0, 0), LAT + 100 * i, z=0.0) for i, n in enumerate(counts)
    ]


P1, X, Y, Z = (C.MAV_MISSION_INVALID_PARAM1, C.MAV_MISSION_INVALID_PARAM5_X,
               C.MAV_MISSION_INVALID_PARAM6_Y, C.MAV_MISSION_INVALID_PARAM7)  # fmt: skip
UNSUP, UNSUP_FRAME = C.MAV_MISSION_UNSUPPORTED, C.MAV_MISSION_UNSUPPORTED_FRAME
CIRC_INC, CIRC_EXC = C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, C.MAV_CMD_NAV_FENCE_CIRCLE_EXCLUSION


def _circle(cmd, radius, frame=FR_GLOBAL, **kw):
    return [item(0, cmd, frame, (radius, 0, 0, 0), **kw)]


def _rally(**kw):
    return [item(0, C.MAV_CMD_NAV_RALLY_POINT, **kw)]


_MIXED = _vertices(POLY_INC, [3.0])[:1] + _vertices(POLY_EXC, [3.0, 3.0])[1:]
_MIXED = _MIXED + _vertices(POLY_INC, [3.0, 3.0, 3.0])[2:]


@pytest.mark.parametrize(
    "kind, items, bad_seq, result, why",
    [
        (FENCE, _vertices(POLY_INC, [2.0, 2.0]), 0, P1, "polygon of 2"),
        (FENCE, _vertices(POLY_INC, [3.0, 3.0, 4.0]), 2, P1, "vertex of polygon 0"),
        (FENCE, _MIXED, 1, P1, "vertex of polygon 0"),
        (FENCE, _vertices(POLY_INC, [4.0, 4.0, 4.0]), 0, P1, "past the end"),
        (FENCE, _vertices(POLY_INC, [3.5, 3.5, 3.5]), 0, P1, "polygon of 3.5"),
        (FENCE, _circle(CIRC_INC, 0.0), 0, P1, "circle radius 0"),
        (FENCE, _circle(CIRC_EXC, NAN), 0, P1, "circle radius nan"),
        (FENCE, _circle(CIRC_INC, 5.0, x=910_000_000), 0, X, "latitude"),
        (FENCE, _circle(CIRC_INC, 5.0, FR_LOCAL), 0, UNSUP_FRAME, "frame 1"),
        (FENCE, short_mission(1), 0, UNSUP, "command 16 not in a fence"),
        (RALLY, _rally(z=math.inf), 0, Z, "altitude"),
        (RALLY, _rally(y=-1_900_000_000), 0, Y, "longitude"),
        (RALLY, _vertices(POLY_INC, [3.0, 3.0, 3.0]), 0, UNSUP, "not in a rally"),
        (0, _rally(), 0, UNSUP, ""),
    ],
)
def test_malformed_plan_refused_with_the_reason_old_kept(server, kind, items, bad_seq, result, why):
    gcs = Gcs()
    upload_plan(server, gcs, rally_plan(), RALLY)
    upload_plan(server, gcs, fence_plan(), FENCE)
    old = {k: server.plan(k) for k in (0, FENCE, RALLY)}
    out = upload_plan(server, gcs, items, kind)
    ack = the_ack(out)
    assert (ack.type, ack.mission_type) == (result, kind)
    texts = [m.text for m in of_type(out, "STATUSTEXT")]
    if why:
        assert len(texts) == 1 and texts[0].startswith(
            f"{'Fence' if kind == FENCE else 'Rally'} item {bad_seq}: "
        )
        assert why in texts[0], texts
    assert not server.uploading
    assert {k: server.plan(k) for k in (0, FENCE, RALLY)} == old


def test_legacy_fence_item_with_nan_position_refused(server):
    gcs = Gcs()
    send(server, gcs.count(1, FENCE))
    msg = gcs._m("mission_item", 1, 1, 0, FR_GLOBAL, C.MAV_CMD_NAV_FENCE_CIRCLE_INCLUSION, 0, 1,
                 10.0, 0, 0, 0, NAN, -45.8, 0.0, FENCE)  # fmt: skip
    ack = the_ack(send(server, msg))
    assert (ack.type, ack.mission_type) == (C.MAV_MISSION_INVALID_PARAM5_X, FENCE)
    assert server.fence == ()


def test_unknown_plan_type_unsupported(server):
    gcs = Gcs()
    kind = 3  # not a MAV_MISSION_TYPE
    ack = the_ack(send(server, gcs.count(3, kind)))
    assert (ack.type, ack.mission_type) == (mavlink.MAV_MISSION_UNSUPPORTED, kind)
    (count,) = send(server, gcs.request_list(kind))
    assert count.count == 0


def test_clear_all(server):
    gcs = Gcs()
    upload(server, gcs, short_mission(3))
    out = send(server, gcs.clear_all(), 1.0)
    ack = the_ack(out)
    assert (ack.type, ack.target_system, ack.target_component, ack.mission_type) == (
        mavlink.MAV_MISSION_ACCEPTED,
        255,
        190,
        0,
    )
    assert of_type(out, "MISSION_CURRENT")[0].total == 65535
    assert server.items == ()
    assert server.on_mission_changed.calls[-1] == ()
    upload(server, gcs, short_mission(3))
    ack = the_ack(send(server, gcs.clear_all(mavlink.MAV_MISSION_TYPE_ALL), 2.0))
    assert (ack.type, ack.mission_type) == (mavlink.MAV_MISSION_ACCEPTED, 255)
    assert server.items == ()
    assert len(server.on_mission_changed.calls) == 4


def test_set_current_and_mission_current(server):
    changed = []
    server.on_current_changed = changed.append
    gcs = Gcs()
    # no mission
    m = wire(server.mission_current_msg(mavlink.MISSION_STATE_ACTIVE), VEHICLE_ENC)
    assert (m.seq, m.total, m.mission_state) == (0, 65535, mavlink.MISSION_STATE_NO_MISSION)
    assert not server.set_current(0)
    assert send(server, gcs.set_current(0)) == []
    upload(server, gcs, short_mission(4), current=2)
    assert server.current_seq == 2  # the item flagged current in the upload
    assert server.set_current(1) and server.current_seq == 1
    assert not server.set_current(4) and not server.set_current(-1)
    assert server.current_seq == 1
    (cur,) = send(server, gcs.set_current(3))
    assert cur.get_type() == "MISSION_CURRENT"
    assert (cur.seq, cur.total, cur.mission_state, cur.mission_mode) == (
        3,
        4,
        mavlink.MISSION_STATE_NOT_STARTED,
        0,
    )
    assert server.current_seq == 3 and changed == [3]
    assert send(server, gcs.set_current(4)) == []  # out of range: ignored
    assert server.current_seq == 3 and changed == [3]
    m = wire(server.mission_current_msg(mavlink.MISSION_STATE_ACTIVE, 1), VEHICLE_ENC)
    assert (m.seq, m.total, m.mission_state, m.mission_mode) == (
        3,
        4,
        mavlink.MISSION_STATE_ACTIVE,
        1,
    )
    m = wire(server.mission_current_msg(), VEHICLE_ENC)  # remembered
    assert (m.mission_state, m.mission_mode) == (mavlink.MISSION_STATE_ACTIVE, 1)
    r = wire(server.item_reached_msg(2), VEHICLE_ENC)
    assert (r.get_type(), r.seq) == ("MISSION_ITEM_REACHED", 2)
    # downloads mark the current item
    assert [send(server, gcs.request_int(s))[0].current for s in range(4)] == [0, 0, 0, 1]


def test_callback_once_per_accepted_mission(server):
    gcs = Gcs()
    mission = short_mission(3)
    out = upload(server, gcs, mission)
    assert the_ack(out).type == mavlink.MAV_MISSION_ACCEPTED
    # the station lost our ACK and sends the last item again: the ACK again, no callback
    again = the_ack(send(server, gcs.item(mission[2]), 1.0))
    assert (again.type, again.target_system) == (mavlink.MAV_MISSION_ACCEPTED, 255)
    assert len(server.on_mission_changed.calls) == 1
    # the same mission uploaded again is accepted again
    upload(server, gcs, mission, 2.0)
    assert len(server.on_mission_changed.calls) == 2
    # refused and abandoned uploads do not call it
    send(server, gcs.count(9999), 3.0)
    send(server, gcs.count(2), 3.1)
    tick(server, 100.0)
    for k in range(10):
        tick(server, 200.0 + 2.0 * k)
    assert len(server.on_mission_changed.calls) == 2


def test_only_requests_addressed_to_this_vehicle(server):
    assert send(server, Gcs(target=(2, 1)).count(2)) == []
    assert send(server, Gcs(target=(0, 0)).count(2)) == []
    assert send(server, Gcs(target=(1, 5)).request_list()) == []
    assert_request(send(server, Gcs(target=(1, 0)).count(1)), 0)  # MAV_COMP_ID_ALL
    server2 = MissionServer(sysid=7, compid=1)
    assert_request(send(server2, Gcs(target=(7, 190)).count(1)), 0)  # mission planner
    heartbeat = wire(Gcs().enc.heartbeat_encode(6, 8, 0, 0, 0), Gcs().enc)
    assert server.handle(heartbeat, 0.0) == []


def test_answers_come_from_the_vehicle_address():
    s = MissionServer(sysid=3, compid=1)
    (r,) = s.handle(Gcs(target=(3, 1)).count(1), 0.0)
    parsed = mavlink.MAVLink(None).parse_buffer(bytearray(r.pack(s._enc)))[0]
    assert (parsed.get_srcSystem(), parsed.get_srcComponent()) == (3, 1)


def test_constructor_checks():
    with pytest.raises(ValueError):
        MissionServer(timeout_s=0.0)
    with pytest.raises(ValueError):
        MissionServer(retries=-1)
    with pytest.raises(ValueError):
        MissionServer(capacity=65535)


def test_set_current_command(server):
    changed = []
    server.on_current_changed = changed.append
    assert server.set_current_command(0.0) == (mavlink.MAV_RESULT_FAILED, [])  # no mission
    upload(server, Gcs(), short_mission(3))
    result, out = server.set_current_command(2.0)
    assert result == mavlink.MAV_RESULT_ACCEPTED
    (cur,) = [wire(m, VEHICLE_ENC) for m in out]
    assert (cur.get_type(), cur.seq, cur.total) == ("MISSION_CURRENT", 2, 3)
    result, out = server.set_current_command(-1.0, 1.0)  # reset, same item
    assert result == mavlink.MAV_RESULT_ACCEPTED and wire(out[0], VEHICLE_ENC).seq == 2
    assert changed == [2, 2]
    assert server.set_current_command(3.0) == (mavlink.MAV_RESULT_FAILED, [])
    assert server.set_current_command(1.5) == (mavlink.MAV_RESULT_DENIED, [])
    assert server.set_current_command(NAN) == (mavlink.MAV_RESULT_DENIED, [])
    assert server.set_current_command(1.0, 2.0) == (mavlink.MAV_RESULT_DENIED, [])
    assert server.current_seq == 2 and changed == [2, 2]
