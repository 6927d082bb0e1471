"""mavctl.autopilot.offboard: position-only jumps through the jerk-limited generator,
shaped targets (velocity, acceleration) tracked as sent (JumpSmoother, decode_target)."""

import math

import pytest

from mavctl.autopilot.jerk_limited import JerkLimits
from mavctl.autopilot.offboard import JumpSmoother, decode_target
from mavctl.core.state import VehicleState
from mavctl.link.dialect import mavlink
from mavctl.link.geodesy import Home

HOME = Home(47.397742, 8.545594, 488.0)
GCS = mavlink.MAVLink(None, 255, 190)
LIMITS = JerkLimits(2.0, 3.0, 4.0, 3.0, 4.0, 1.5, 1.0)  # the service defaults
POS_ONLY = 0b110111111000
POS_VEL_ACC = 0b100000000000  # position, velocity, acceleration and yaw
DT = 0.01


def state(t: float, r=(0.0, 0.0, 2.0), v=(0.0, 0.0, 0.0)) -> VehicleState:
    return VehicleState(t, r, v, (1.0, 0.0, 0.0, 0.0), (0.0, 0.0, 0.0))


def target(mask: int, ned, vel=(0.0, 0.0, 0.0), acc=(0.0, 0.0, 0.0), t: float = 0.0, prev=None):
    msg = GCS.set_position_target_local_ned_encode(
        0, 1, 1, mavlink.MAV_FRAME_LOCAL_NED, mask, *ned, *vel, *acc, 0.0, 0.0
    )
    decoded = decode_target(msg, state(t), HOME, prev, 0.0)
    assert not isinstance(decoded, str), decoded
    return decoded


def test_a_position_only_jump_is_jerk_limited_and_arrives_at_rest():
    smoother = JumpSmoother()
    far = target(POS_ONLY, (6.0, -8.0, -2.0))  # 10 m: 6 north, 8 east (G: y = +8 west)
    assert far.position_only
    log = []
    profile = None
    for k in range(800):
        t = k * DT
        if k % 10 == 0:  # the client streams the same target at 10 Hz: one profile
            far = target(POS_ONLY, (6.0, -8.0, -2.0), t=t, prev=far)
        sp = smoother.follow(far, state(t), LIMITS)
        profile = profile or smoother.profile
        assert smoother.profile is profile
        log.append(sp)
    for a, b in zip(log, log[1:], strict=False):
        assert max(abs(x) for x in b.v_G[:2]) <= LIMITS.speed_m_s + 1e-9
        assert max(abs(x) for x in b.a_G[:2]) <= LIMITS.acc_hor_m_s2 + 1e-9
        assert max(abs(y - x) for x, y in zip(a.a_G, b.a_G, strict=True)) <= 4.0 * DT + 1e-9
        assert math.dist(a.v_G, b.v_G) <= (math.hypot(*a.a_G) + math.hypot(*b.a_G)) * DT
    assert log[0].r_G == pytest.approx((0.0, 0.0, 2.0), abs=1e-3)  # from the vehicle
    assert log[-1].r_G == (6.0, 8.0, 2.0) and log[-1].v_G == log[-1].a_G == (0.0, 0.0, 0.0)
    # a new target mid-way re-plans from the reference's state: no step in v or a
    smoother.reset()
    near = target(POS_ONLY, (2.0, 0.0, -2.0))
    before = [smoother.follow(near, state(k * DT), LIMITS) for k in range(100)]
    moved = target(POS_ONLY, (2.0, 3.0, -2.0), t=1.0, prev=near)
    after = smoother.follow(moved, state(1.0), LIMITS)
    assert math.dist(before[-1].v_G, after.v_G) <= 2 * LIMITS.acc_hor_m_s2 * DT
    assert math.dist(before[-1].a_G, after.a_G) <= 2 * LIMITS.jerk_m_s3 * DT


def test_shaped_targets_are_tracked_as_sent_and_no_smoothing_when_line_mode():
    smoother = JumpSmoother()
    shaped = target(POS_VEL_ACC, (1.0, 2.0, -3.0), vel=(0.5, 0.0, 0.0), acc=(0.2, -0.1, 0.3))
    assert not shaped.position_only
    sp = smoother.follow(shaped, state(0.0), LIMITS)
    assert sp.r_G == (1.0, -2.0, 3.0) and sp.v_G == (0.5, -0.0, -0.0)  # G = North-West-Up
    assert sp.a_G == pytest.approx((0.2, 0.1, -0.3))  # fed forward, G
    jump = target(POS_ONLY, (6.0, 0.0, -2.0))
    assert smoother.follow(jump, state(0.0), None).r_G == (6.0, -0.0, 2.0)  # MPC_AUTO_MODE 0
