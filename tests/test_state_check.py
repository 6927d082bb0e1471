"""mavctl.service.state_check: which vehicle samples the controller refuses to fly on."""

from __future__ import annotations

import math

from mavctl.core.state import VehicleState
from mavctl.service.state_check import StateChecker, jump_reason

Q0 = (1.0, 0.0, 0.0, 0.0)


def s(t, r=(0.0, 0.0, 1.0), v=(0.0, 0.0, 0.0), q=Q0) -> VehicleState:
    return VehicleState(t, r, v, q, (0.0, 0.0, 0.0))


def yaw(deg: float):
    h = math.radians(deg) / 2
    return (math.cos(h), 0.0, 0.0, math.sin(h))


def test_a_smooth_flight_is_accepted():
    c = StateChecker()
    for k in range(2000):  # 2 s at 1 kHz: climbing at 2 m/s, turning at 3 rad/s
        t = k * 1e-3
        assert c.check(s(t, (0, 0, 1 + 2 * t), (0, 0, 2.0), yaw(math.degrees(3 * t)))) is None


def test_jumps_and_stale_samples_are_rejected_with_their_reason():
    prev = s(1.0, v=(1.0, 0.0, 0.0))
    assert jump_reason(prev, s(1.001, r=(1.2, 0.0, 1.0))) == "position jump 1.2 m"
    assert jump_reason(prev, s(1.001, r=(0.05, 0.0, 1.0))) is None  # within 1 m + 50 m/s dt
    assert jump_reason(prev, s(1.001, v=(60.0, 0.0, 0.0))) == "speed 60 m/s"
    assert jump_reason(prev, s(1.001, q=yaw(30.0))) == "attitude jump 30 deg"
    assert jump_reason(prev, s(0.9)) == "time went back 0.100 s"
    assert jump_reason(prev, s(1.0, r=(0.0, 0.0, 1.1))) == "repeated time with other values"
    assert jump_reason(prev, s(1.0, v=(1.0, 0.0, 0.0))) is None  # a lockstep re-send


def test_a_single_glitch_is_dropped_but_a_persisting_step_is_taken():
    c = StateChecker()
    assert c.check(s(0.000)) is None
    assert c.check(s(0.001, r=(10.0, 0.0, 1.0))) is not None  # one wild sample
    assert c.check(s(0.002)) is None  # back to normal: the glitch was ignored
    assert c.last.r_G == (0.0, 0.0, 1.0)
    # the vehicle's estimate really moved (a reset): rejected once, then followed
    assert c.check(s(0.003, r=(5.0, 0.0, 1.0))) is not None
    assert c.check(s(0.004, r=(5.0, 0.0, 1.0))) is None
    assert c.last.r_G == (5.0, 0.0, 1.0)


def test_a_restarted_vehicle_starts_a_new_history_once_it_persists():
    c = StateChecker()
    assert c.check(s(30.0, r=(5.0, 5.0, 10.0))) is None
    assert c.check(s(0.0)) == "time went back 30.000 s"  # one sample: maybe stale
    assert c.check(s(0.0)) is None  # re-sent (a lockstep vehicle waiting): a restart
    assert c.last.t_s == 0.0 and c.check(s(0.001)) is None


def test_a_single_spoofed_sample_is_never_flown_on():
    c = StateChecker()
    assert c.check(s(1.0)) is None
    assert c.check(s(2.7e6)) == "time jumped 2.7e+06 s ahead"
    assert c.check(s(0.1, r=(1e30, 0.0, 0.0))) is not None
    assert c.check(s(1.001)) is None and c.last.r_G == (0.0, 0.0, 1.0)
    assert StateChecker().check(s(0.0, v=(1e3, 0.0, 0.0))) == "speed 1000 m/s"
