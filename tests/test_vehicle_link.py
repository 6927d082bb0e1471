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
