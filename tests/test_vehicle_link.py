"""The vehicle link's StateAssembler on real MAVLink messages (packed and parsed by pymavlink)."""

import math

import pytest

from mavctl.link.dialect import mavlink
from mavctl.link.geodesy import Home
from mavctl.link.vehicle_link import StateAssembler

HOME = Home(-23.2123, -45.8739, 610.0)
NAN = float("nan")


def _wire(msg):
    """msg packed to bytes and parsed back, as the controller receives it."""
    tx = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    rx = mavlink.MAVLink(None)
    (out,) = rx.parse_buffer(msg.pack(tx))
    return out


def _hil_state(t_us: int, rates: tuple[float, float, float]):
    lat, lon = int(HOME.lat_deg * 1e7), int(HOME.lon_deg * 1e7)
    alt_mm = int((HOME.alt_m + 2.0) * 1e3)  # 2 m above home
    return _wire(
        mavlink.MAVLink_hil_state_quaternion_message(
            t_us, (1.0, 0.0, 0.0, 0.0), *rates, lat, lon, alt_mm, 0, 0, 0, 0, 0, 0, 0, 0
        )
    )


def _att_pos(t_ms: int, rates: tuple[float, float, float]):
    att = mavlink.MAVLink_attitude_quaternion_message(t_ms, 1.0, 0.0, 0.0, 0.0, *rates)
    pos = mavlink.MAVLink_local_position_ned_message(t_ms, 0.0, 0.0, -2.0, 0.0, 0.0, 0.0)
    return [_wire(att), _wire(pos)]


def test_hil_state_with_nan_rates_is_reported_as_not_measured():
    """A HIL_STATE_QUATERNION whose rates are NaN ("not measured"): the state's rates are
    0 and `rates_measured` is False, so the service estimates them instead of flying a
    measured zero rate; a later sample with finite rates sets it back, with FLU rates."""
    asm = StateAssembler(HOME)
    s = asm.feed(_hil_state(1_000_000, (NAN, NAN, NAN)))
    assert s is not None and s.Omega_B == (0.0, 0.0, 0.0)
    assert s.r_G[2] == pytest.approx(2.0, abs=1e-3)  # the sample itself was used
    assert asm.rates_measured is False
    s = asm.feed(_hil_state(1_001_000, (0.1, 0.2, 0.3)))
    assert asm.rates_measured is True
    # FRD -> FLU: roll kept, pitch and yaw negated
    assert s.Omega_B == pytest.approx((0.1, -0.2, -0.3), abs=1e-6)
    asm.feed(_hil_state(1_002_000, (0.1, NAN, 0.3)))  # one NaN is enough
    assert asm.rates_measured is False


@pytest.mark.parametrize("rates", [(NAN, NAN, NAN), (0.0, 0.0, math.inf)])
def test_both_state_sources_agree_on_rates_measured(rates):
    """ATTITUDE_QUATERNION + LOCAL_POSITION_NED and HIL_STATE_QUATERNION report the same."""
    pair, hil = StateAssembler(HOME), StateAssembler(HOME)
    for m in _att_pos(1000, rates):
        pair.feed(m)
    hil.feed(_hil_state(1_000_000, rates))
    assert pair.rates_measured is False and hil.rates_measured is False


def test_attitude_target_round_trip_with_known_attitudes():
    """SET_ATTITUDE_TARGET carries NED <- FRD: nose east (NED yaw +90 deg) is the paper's
    yaw -90 deg (NWU, FLU); a positive roll rate (FLU) is a positive FRD roll rate, a
    positive yaw rate (FLU, to the left) a negative FRD one."""
    import math as _m

    from mavctl.link.dialect import mavlink as _mav
    from mavctl.link.vehicle_link import (
        AttitudeTarget,
        attitude_target_message,
        decode_attitude_target,
    )

    enc = _mav.MAVLink(None, 1, 191)
    east = (_m.cos(-_m.pi / 4), 0.0, 0.0, _m.sin(-_m.pi / 4))  # paper yaw -90 deg
    cmd = AttitudeTarget(1234, east, (0.1, 0.0, 0.3), 0.4)
    wire = enc.decode(bytearray(attitude_target_message(enc, 1, 1, cmd).pack(enc)))
    q0, q1, q2, q3 = wire.q
    assert _m.degrees(_m.atan2(2 * (q0 * q3 + q1 * q2), 1 - 2 * (q2 * q2 + q3 * q3))) == (
        pytest.approx(90.0, abs=1e-4)
    )
    assert wire.body_roll_rate == pytest.approx(0.1) and wire.body_yaw_rate == pytest.approx(-0.3)
    back = decode_attitude_target(wire)
    assert back.t_ms == 1234 and back.thrust == pytest.approx(0.4)
    assert back.q_GB == pytest.approx(east, abs=1e-6)
    assert back.Omega_B == pytest.approx((0.1, 0.0, 0.3), abs=1e-6)
    # a command that ignores its attitude or thrust is not one; NaN thrust neither
    masked = enc.set_attitude_target_encode(0, 1, 1, 128, list(wire.q), 0, 0, 0, 0.5)
    assert decode_attitude_target(masked) is None
    nan = enc.set_attitude_target_encode(0, 1, 1, 0, list(wire.q), 0, 0, 0, float("nan"))
    assert decode_attitude_target(nan) is None
