"""mavctl.link.fastlink packs and parses the vehicle link's hot messages exactly as pymavlink."""

from __future__ import annotations

import inspect
import math
import random
import struct

import pytest
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from mavctl.link import fastlink


def _x25_reference(data: bytes) -> int:
    """The X.25 CRC as the MAVLink spec writes it (crc_accumulate)."""
    crc = 0xFFFF
    for b in data:
        tmp = b ^ (crc & 0xFF)
        tmp = (tmp ^ (tmp << 4)) & 0xFF
        crc = ((crc >> 8) ^ (tmp << 8) ^ (tmp << 3) ^ (tmp >> 4)) & 0xFFFF
    return crc


def test_crc_equals_the_mavlink_definition():
    rng = random.Random(0)
    for n in (0, 1, 2, 17, 60, 255):
        data = bytes(rng.randrange(256) for _ in range(n))
        assert fastlink.x25_crc(data) == _x25_reference(data) == mavlink.x25crc(data).crc
    assert fastlink.x25_crc(b"123456789") == 0x6F91  # CRC-16/MCRF4XX check value


def _random_hot(mav: mavlink.MAVLink, rng: random.Random):
    f = [rng.uniform(-1e3, 1e3) for _ in range(7)]
    if rng.random() < 0.3:
        f[-3:] = [0.0, 0.0, 0.0]  # trailing zeros: truncated payload
    if rng.random() < 0.1:
        f[0] = math.nan
    n = rng.randrange(17)
    controls = [rng.random() if i < n else 0.0 for i in range(16)]
    return [
        mav.attitude_quaternion_encode(rng.randrange(2**32), *f),
        mav.local_position_ned_encode(rng.randrange(2**32), *f[:6]),
        mav.hil_actuator_controls_encode(
            rng.randrange(2**64), controls, rng.randrange(256), rng.randrange(2**64)
        ),
        mav.highres_imu_encode(
            rng.randrange(2**64), *(f + f[:6]), rng.randrange(2**16), rng.randrange(256)
        ),
        mav.attitude_encode(rng.randrange(2**32), *f[:6]),
        mav.actuator_output_status_encode(
            rng.randrange(2**64), rng.randrange(2**32), controls + controls
        ),
    ]


_HOT_INDEX = {  # index of each hot class in _random_hot's list
    mavlink.MAVLink_attitude_quaternion_message: 0,
    mavlink.MAVLink_local_position_ned_message: 1,
    mavlink.MAVLink_hil_actuator_controls_message: 2,
    mavlink.MAVLink_highres_imu_message: 3,
    mavlink.MAVLink_attitude_message: 4,
    mavlink.MAVLink_actuator_output_status_message: 5,
}


def _same(a, b) -> bool:
    da, db = a.to_dict(), b.to_dict()
    return (
        all(
            (x == y)
            or (isinstance(x, float) and math.isnan(x) and math.isnan(y))
            or (isinstance(x, list) and all(p == q for p, q in zip(x, y, strict=True)))
            for x, y in zip(da.values(), db.values(), strict=True)
        )
        and da.keys() == db.keys()
    )


@pytest.mark.parametrize("seed", range(3))
def test_pack_is_byte_identical_and_parse_gives_the_same_messages(seed):
    rng = random.Random(seed)
    mav = mavlink.MAVLink(None, rng.randrange(1, 256), rng.randrange(256))
    for _ in range(200):
        mav.seq = rng.randrange(256)
        msgs = _random_hot(mav, rng)
        frames = [fastlink.pack(m, mav) for m in msgs]
        assert frames == [m.pack(mav) for m in msgs]
        data = b"".join(rng.sample(frames, rng.randrange(1, len(frames) + 1)))
        fast = fastlink.parse_datagram(mavlink.MAVLink(None), data)
        slow = mavlink.MAVLink(None).parse_buffer(data)
        assert len(fast) == len(slow) >= 1
        for a, b in zip(fast, slow, strict=True):
            assert type(a) is type(b) and _same(a, b)
            assert vars(a).keys() == vars(b).keys()  # every attribute pymavlink sets
            private = [k for k in vars(b) if k.startswith("_") and k != "_header"]
            assert [getattr(a, k) for k in private] == [getattr(b, k) for k in private]
            assert (a.get_srcSystem(), a.get_srcComponent(), a.get_seq()) == (
                b.get_srcSystem(),
                b.get_srcComponent(),
                b.get_seq(),
            )
            assert a.get_msgbuf() == b.get_msgbuf() and a.get_crc() == b.get_crc()


def test_anything_else_goes_to_pymavlink():
    mav = mavlink.MAVLink(None, 1, 1)
    dec = mavlink.MAVLink(None)
    dec.robust_parsing = True
    hb = mav.heartbeat_encode(2, 12, 0, 0, 3, 3)
    aq = mav.attitude_quaternion_encode(1, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    # a non-hot message in the datagram: everything parsed by pymavlink, in order
    mixed = fastlink.parse_datagram(dec, hb.pack(mav) + fastlink.pack(aq, mav))
    assert [m.get_type() for m in mixed] == ["HEARTBEAT", "ATTITUDE_QUATERNION"]
    # a corrupted CRC: pymavlink reports BAD_DATA, nothing is decoded as valid
    bad = bytearray(fastlink.pack(aq, mav))
    bad[-1] ^= 0xFF
    assert [m.get_type() for m in fastlink.parse_datagram(dec, bytes(bad))] == ["BAD_DATA"]
    # a truncated frame cannot swallow the next datagram
    assert all(m.get_type() == "BAD_DATA" for m in fastlink.parse_datagram(dec, bytes(bad[:12])))
    good = fastlink.parse_datagram(dec, fastlink.pack(aq, mav))
    assert [m.get_type() for m in good] == ["ATTITUDE_QUATERNION"] and good[0].q1 == 1.0
    # a MAVLink 1 frame of a hot message
    mav1 = mavlink.MAVLink(None, 1, 1)
    v1 = aq.pack(mav1, force_mavlink1=True)
    assert [m.get_type() for m in fastlink.parse_datagram(dec, v1)] == ["ATTITUDE_QUATERNION"]


def test_signing_link_uses_pymavlink():
    mav = mavlink.MAVLink(None, 1, 1)
    mav.signing.secret_key = bytes(32)
    mav.signing.sign_outgoing = True
    mav.signing.link_id = 0
    mav.signing.timestamp = 1
    aq = mav.attitude_quaternion_encode(1, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    frame = fastlink.pack(aq, mav)
    assert frame[2] & mavlink.MAVLINK_IFLAG_SIGNED and len(frame) == 10 + frame[1] + 2 + 13


# ---------------------------------------------------------------- pymavlink internals
# fastlink.py and security.py use these parts of pymavlink that are not its documented
# API (pyproject pins a tested range). When a pymavlink release changes one of them, the
# tests below fail naming it, before a flight does.
_MAV = mavlink.MAVLink(None)
_INTERNALS = [
    # (what, object, attribute) -- "what" names the user and the internal
    ("fastlink: dialect constant", mavlink, "PROTOCOL_MARKER_V2"),
    ("fastlink: dialect constant", mavlink, "HEADER_LEN_V1"),
    ("fastlink: decode error type", mavlink, "MAVError"),
    ("fastlink: MAVLink.seq", _MAV, "seq"),
    ("fastlink: MAVLink.srcSystem", _MAV, "srcSystem"),
    ("fastlink: MAVLink.srcComponent", _MAV, "srcComponent"),
    ("fastlink: parser buffer MAVLink.buf", _MAV, "buf"),
    ("fastlink: parser buffer MAVLink.buf_index", _MAV, "buf_index"),
    ("fastlink: parser state MAVLink.expected_length", _MAV, "expected_length"),
    ("fastlink: MAVLink.total_packets_received", _MAV, "total_packets_received"),
    ("fastlink: MAVLink.total_packets_sent", _MAV, "total_packets_sent"),
    ("fastlink: MAVLink.total_bytes_sent", _MAV, "total_bytes_sent"),
    ("fastlink: MAVLink.send_callback", _MAV, "send_callback"),
    ("fastlink: MAVLink.send_callback_args", _MAV, "send_callback_args"),
    ("fastlink: MAVLink.send_callback_kwargs", _MAV, "send_callback_kwargs"),
    ("fastlink: MAVLink.file", _MAV, "file"),
    ("security: MAVLinkSigning.secret_key", _MAV.signing, "secret_key"),
    ("security: MAVLinkSigning.timestamp", _MAV.signing, "timestamp"),
    ("security: MAVLinkSigning.stream_timestamps", _MAV.signing, "stream_timestamps"),
    ("security/fastlink: MAVLinkSigning.sign_outgoing", _MAV.signing, "sign_outgoing"),
]


@pytest.mark.parametrize(("what", "obj", "name"), _INTERNALS, ids=[w for w, _, _ in _INTERNALS])
def test_pymavlink_internal_exists(what, obj, name):
    assert hasattr(obj, name), f"pymavlink changed: {what} ({name}) is gone"


def _params(fn) -> list[str]:
    return list(inspect.signature(fn).parameters)


def test_pymavlink_internal_signatures():
    """The internal call signatures fastlink and security rely on."""
    assert _params(mavlink.MAVLink.check_signature) == [
        "self",
        "msgbuf",
        "srcSystem",
        "srcComponent",
    ], "pymavlink changed: MAVLink.check_signature (replaced by security.enable_signing)"
    assert _params(mavlink.MAVLink_header.__init__) == [
        "self",
        "msgId",
        "incompat_flags",
        "compat_flags",
        "mlen",
        "seq",
        "srcSystem",
        "srcComponent",
    ], "pymavlink changed: MAVLink_header(...) (built by fastlink._fast)"
    assert _params(mavutil.mavfile.setup_signing)[:6] == [
        "self",
        "secret_key",
        "sign_outgoing",
        "allow_unsigned_callback",
        "initial_timestamp",
        "link_id",
    ], "pymavlink changed: mavfile.setup_signing (security.enable_signing)"
    assert isinstance(mavlink.MAVLinkSigning().timestamp, int), (
        "pymavlink changed: MAVLinkSigning.__init__ no longer sets .timestamp "
        "(security._WallClockSigning overrides it as a property)"
    )


def test_the_hot_messages_are_the_ones_checked_here():
    assert {cls.id for cls in _HOT_INDEX} == fastlink.HOT_MESSAGE_IDS


@pytest.mark.parametrize("cls", list(_HOT_INDEX), ids=lambda c: c.__name__)
def test_pymavlink_message_class_internals(cls):
    """fastlink._Layout reads these class attributes; the instance ones are set on decode."""
    for name in ("id", "crc_extra", "unpacker", "fieldnames", "ordered_fieldnames"):
        assert hasattr(cls, name), f"pymavlink changed: {cls.__name__}.{name} is gone"
    assert len(cls.array_lengths) == len(cls.ordered_fieldnames), (
        f"pymavlink changed: {cls.__name__}.array_lengths no longer matches ordered_fieldnames"
    )
    assert isinstance(cls.unpacker, struct.Struct), f"pymavlink changed: {cls.__name__}.unpacker"
    mav = mavlink.MAVLink(None, 1, 1)
    frame = fastlink.pack(_random_hot(mav, random.Random(1))[_HOT_INDEX[cls]], mav)
    (parsed,) = mavlink.MAVLink(None).parse_buffer(frame)
    for name in ("_signed", "_msgbuf", "_payload", "_crc", "_header"):
        assert hasattr(parsed, name), f"pymavlink changed: decoded message's {name} is gone"


def test_pymavlink_decode_calls_check_signature_and_the_unsigned_callback():
    """security.enable_signing replaces MAVLink.check_signature on the instance and sets
    allow_unsigned_callback(mav, msg_id): pymavlink's decode must call both, so."""
    key = bytes(range(32))
    tx = mavlink.MAVLink(None, 7, 1)
    tx.signing.secret_key, tx.signing.sign_outgoing, tx.signing.timestamp = key, True, 1
    signed = tx.heartbeat_encode(6, 8, 0, 0, 4, 3).pack(tx)
    rx = mavlink.MAVLink(None)
    rx.robust_parsing = True  # as on a mavutil connection: BAD_DATA, not an exception
    rx.signing.secret_key = key
    seen: list = []
    rx.check_signature = lambda msgbuf, s, c: seen.append((bytes(msgbuf), s, c)) or False
    rx.signing.allow_unsigned_callback = lambda mav, msg_id: seen.append(msg_id) or False
    (out,) = rx.parse_buffer(signed)
    assert seen[:1] == [(signed, 7, 1)], "pymavlink changed: decode no longer calls check_signature"
    assert seen[1:] == [mavlink.MAVLINK_MSG_ID_HEARTBEAT], (
        "pymavlink changed: a failed signature no longer goes to allow_unsigned_callback"
    )
    assert out.get_type() == "BAD_DATA"
