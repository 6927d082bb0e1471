"""mavctl.link.fastlink packs and parses the vehicle link's hot messages exactly as pymavlink."""

from __future__ import annotations

import math
import random

import pytest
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
