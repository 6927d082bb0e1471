"""`mavctl sim --autopilot ardupilot`: the simulated ArduCopter flown with SET_ATTITUDE_TARGET.

In-process (fast) with :class:`sim.service.ardupilot_personality.ArduCopterVehicle`: the
HEARTBEAT and the mode numbers, ArduCopter's arming rules, the two readings of the thrust
field (GUID_OPTIONS bit 3 clear: a climb rate, 0.5 holds; set: a throttle with the angle
boost), the guided timeout, the GCS failsafe, auto disarm, PARAM_VALUE / PARAM_SET.
"""

from __future__ import annotations

import math

import pytest
from test_sim_px4 import CUSTOM, GCS, LEVEL, QUAD, ack_of, arm, cmd, of_type, setpoint, texts

from mavctl.core.so3 import euler_zyx_from_quat, quat_from_euler_zyx
from mavctl.link.dialect import mavlink
from sim.plant.ardupilot_inner_loop import sqrt_controller
from sim.plant.px4_inner_loop import hover_thrust
from sim.service.ardupilot_personality import THRUST_AS_THRUST, ArduCopterVehicle

A = mavlink
STABILIZE, ALT_HOLD, GUIDED, LOITER, RTL, LAND, BRAKE, GUIDED_NOGPS = 0, 2, 4, 5, 6, 9, 17, 20
T_HOVER = hover_thrust(QUAD)


def heartbeat(v: ArduCopterVehicle):
    (hb,) = v.emit("HEARTBEAT", 0.0)
    return hb


def set_mode(v, number: int, wall_s: float = 0.0):
    out = v.handle(cmd(A.MAV_CMD_DO_SET_MODE, CUSTOM, number), wall_s)
    return ack_of(out, A.MAV_CMD_DO_SET_MODE), texts(out)


def param_set(v, name: str, value: float, wall_s: float = 0.0):
    msg = GCS.param_set_encode(1, 1, name.encode(), value, A.MAV_PARAM_TYPE_INT32)
    (pv,) = of_type(v.handle(msg, wall_s), "PARAM_VALUE")
    return pv


def lockstep_guided_nogps(thrust_as_thrust: bool, altitude_m: float = 2.0) -> ArduCopterVehicle:
    v = ArduCopterVehicle(QUAD, dt_s=0.01, lockstep=True, initial_altitude_m=altitude_m)
    v.start(0.0)
    if thrust_as_thrust:
        assert param_set(v, "GUID_OPTIONS", THRUST_AS_THRUST).param_value == THRUST_AS_THRUST
    assert set_mode(v, GUIDED_NOGPS)[0] == A.MAV_RESULT_ACCEPTED
    assert arm(v) == (A.MAV_RESULT_ACCEPTED, ["Arming motors"])
    return v


def fly(v, seconds: float, thrust: float, q=LEVEL) -> list:
    out = []
    for _ in range(round(seconds / v.dt_s)):
        out += v.handle(setpoint(v.t_us // 1000, thrust, q), 0.0)
    return out


def test_heartbeat_and_modes_are_arducopters():
    v = ArduCopterVehicle(QUAD, dt_s=0.01, lockstep=True)
    v.start(0.0)
    hb = heartbeat(v)
    assert hb.autopilot == A.MAV_AUTOPILOT_ARDUPILOTMEGA and hb.type == A.MAV_TYPE_QUADROTOR
    assert hb.base_mode == CUSTOM and hb.custom_mode == STABILIZE  # boots in STABILIZE
    for number in (GUIDED, GUIDED_NOGPS, LAND, BRAKE, RTL, STABILIZE):
        assert set_mode(v, number) == (A.MAV_RESULT_ACCEPTED, [])  # no text, as ArduCopter
        assert heartbeat(v).custom_mode == number
    assert set_mode(v, 3) == (A.MAV_RESULT_UNSUPPORTED, ["Flight mode change failed"])  # AUTO
    msg = GCS.set_mode_encode(1, CUSTOM, GUIDED_NOGPS)  # SET_MODE: custom_mode = the number
    assert texts(v.handle(msg, 0.0)) == [] and heartbeat(v).custom_mode == GUIDED_NOGPS
    assert arm(v)[0] == A.MAV_RESULT_ACCEPTED
    assert heartbeat(v).base_mode == CUSTOM | A.MAV_MODE_FLAG_SAFETY_ARMED


def test_arming_rules():
    v = ArduCopterVehicle(QUAD, dt_s=0.01, lockstep=True)
    v.start(0.0)
    for number in (STABILIZE, ALT_HOLD, LOITER):  # pilot modes: no RC here
        set_mode(v, number)
        result, said = arm(v)
        assert result == A.MAV_RESULT_FAILED and said == ["PreArm: RC not calibrated"]
    for number in (LAND, RTL, BRAKE):
        set_mode(v, number)
        assert arm(v) == (A.MAV_RESULT_FAILED, ["Arm: Mode not armable"]) and not v.armed
    for number in (GUIDED, GUIDED_NOGPS):  # armable from the GCS, no setpoint stream needed
        set_mode(v, number)
        assert arm(v) == (A.MAV_RESULT_ACCEPTED, ["Arming motors"]) and v.armed
        assert arm(v, False) == (A.MAV_RESULT_ACCEPTED, ["Disarming motors"])  # landed
    v = lockstep_guided_nogps(thrust_as_thrust=False)  # in the air
    fly(v, 0.5, 0.5)
    assert arm(v, False) == (A.MAV_RESULT_FAILED, []) and v.armed  # no text, as ArduCopter
    assert set_mode(v, STABILIZE) == (A.MAV_RESULT_FAILED, ["Flight mode change failed"])
    assert arm(v, False, force=True)[0] == A.MAV_RESULT_ACCEPTED and not v.armed


def test_thrust_is_a_climb_rate_by_default():
    """GUID_OPTIONS bit 3 clear: 0.5 holds the altitude, 1 climbs at WPNAV_SPEED_UP
    (2.5 m/s), 0 descends at WPNAV_SPEED_DN (1.5 m/s), whatever the hover throttle."""
    v = lockstep_guided_nogps(thrust_as_thrust=False)
    fly(v, 3.0, 0.5)
    x = v.plant.state()
    assert x.r_G[2] == pytest.approx(2.0, abs=0.02) and abs(x.v_G[2]) < 0.02
    fly(v, 2.0, 1.0)
    assert v.plant.state().v_G[2] == pytest.approx(2.5, rel=0.05)
    fly(v, 3.0, 0.0)
    assert v.plant.state().v_G[2] == pytest.approx(-1.5, rel=0.05)
    z = v.plant.state().r_G[2]
    fly(v, 3.0, 0.5)  # holds again, where the target altitude was
    assert abs(v.plant.state().v_G[2]) < 0.05 and v.plant.state().r_G[2] == pytest.approx(
        z, abs=0.5
    )


def test_thrust_as_thrust_with_guid_options_bit_3():
    """GUID_OPTIONS bit 3 set: the field is the throttle; MOT_THST_HOVER holds, 0.5
    accelerates upwards at (0.5 / MOT_THST_HOVER - 1) g (the climb reading would hold)."""
    v = lockstep_guided_nogps(thrust_as_thrust=True)
    fly(v, 2.0, T_HOVER)
    x = v.plant.state()
    assert abs(x.v_G[2]) < 0.01 and x.r_G[2] == pytest.approx(2.0, abs=0.01)
    fly(v, 1.0, 0.5)
    a = (0.5 / T_HOVER - 1.0) * QUAD.gravity_m_s2
    assert v.plant.state().v_G[2] == pytest.approx(a * 1.0, rel=0.1)


@pytest.mark.parametrize("boost", [1, 0])
def test_angle_boost_divides_the_throttle_by_the_tilt_cosine(boost):
    """ATC_ANGLE_BOOST 1 (default): throttle / cos(target tilt), so that the vertical
    thrust stays; 0: the throttle as sent."""
    v = lockstep_guided_nogps(thrust_as_thrust=True)
    assert param_set(v, "ATC_ANGLE_BOOST", boost).param_value == boost
    tilt = math.radians(20.0)
    fly(v, 1.0, T_HOVER, quat_from_euler_zyx(tilt, 0.0, 0.0))
    expected = T_HOVER / math.cos(tilt) if boost else T_HOVER
    assert v.inner.throttle == pytest.approx(expected, rel=1e-6)


def test_attitude_loop_is_arducopters_square_root_p_and_holds_a_roll():
    g = ArduCopterVehicle(QUAD, dt_s=0.01).inner.gains
    assert g.att_p == (4.5, 4.5, 4.5) and g.rate_p[0] == 0.135 and g.rate_i[0] == 0.135
    small, big = 0.1, 2.0  # [rad]: linear below accel_max / p^2 (0.95 rad), sqrt above
    assert sqrt_controller(small, 4.5, g.accel_max[0]) == pytest.approx(0.45)
    lin = g.accel_max[0] / 4.5**2
    w = math.sqrt(2 * g.accel_max[0] * (big - lin / 2))
    assert sqrt_controller(-big, 4.5, g.accel_max[0]) == pytest.approx(-w)
    v = lockstep_guided_nogps(thrust_as_thrust=True)
    e = math.radians(10.0)
    fly(v, 1.5, T_HOVER / math.cos(e), quat_from_euler_zyx(e, 0.0, 0.0))
    phi, theta, _ = euler_zyx_from_quat(v.plant.state().q_GB)
    assert math.degrees(phi) == pytest.approx(10.0, abs=0.3) and abs(theta) < 0.01


def test_guided_timeout_levels_and_holds_the_altitude():
    """Real time: one tilted setpoint, then none: after GUID_TIMEOUT (3 s) ArduCopter levels
    at the last heading with climb rate 0 (the thrust-as-thrust stream falls back to
    holding the altitude), and stays in GUIDED_NOGPS."""
    v = ArduCopterVehicle(QUAD, dt_s=0.0025, initial_altitude_m=3.0)
    v.start(0.0)
    param_set(v, "GUID_OPTIONS", THRUST_AS_THRUST)
    set_mode(v, GUIDED_NOGPS)
    arm(v)
    e = math.radians(5.0)
    v.handle(setpoint(0, T_HOVER / math.cos(e), quat_from_euler_zyx(e, 0.0, 0.0)), 0.0)
    t = 0.0
    rolls = {}
    while t < 5.0:
        t += v.dt_s
        v.step(t)
        rolls[round(t, 4)] = math.degrees(euler_zyx_from_quat(v.plant.state().q_GB)[0])
    assert rolls[2.9] == pytest.approx(5.0, abs=0.3)  # still the setpoint
    assert v.guided_timeouts == 1 and heartbeat(v).custom_mode == GUIDED_NOGPS
    assert abs(rolls[5.0]) < 0.5  # levelled
    assert abs(v.plant.state().v_G[2]) < 0.1 and v.armed


def test_gcs_failsafe_lands_when_enabled():
    """FS_GCS_ENABLE 5 (Land): no HEARTBEAT for FS_GCS_TIMEOUT (5 s) in the air -> LAND;
    with the default 0 nothing happens."""
    for enable, mode in ((0, GUIDED_NOGPS), (5, LAND)):
        v = ArduCopterVehicle(QUAD, dt_s=0.0025, initial_altitude_m=3.0)
        v.start(0.0)
        param_set(v, "FS_GCS_ENABLE", enable)
        set_mode(v, GUIDED_NOGPS)
        arm(v)
        hb = GCS.heartbeat_encode(A.MAV_TYPE_GCS, A.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        v.handle(hb, 0.0)
        said = []
        t = 0.0
        while t < 5.5:
            t += v.dt_s
            v.handle(setpoint(0, 0.5), t)  # the setpoints go on; only the GCS went quiet
            said += texts(v.step(t))
        assert heartbeat(v).custom_mode == mode
        assert said == ([] if enable == 0 else ["GCS Failsafe: LAND"])


def test_land_then_auto_disarm_after_disarm_delay():
    v = lockstep_guided_nogps(thrust_as_thrust=False, altitude_m=1.0)
    fly(v, 0.2, 0.5)
    assert set_mode(v, LAND)[0] == A.MAV_RESULT_ACCEPTED
    said, landed_at = [], None
    for _ in range(round(20.0 / v.dt_s)):  # LAND_SPEED 0.5 m/s from 1 m, then 10 s
        said += texts(v.handle(setpoint(v.t_us // 1000, 0.5), 0.0))
        if landed_at is None and v.plant.landed:
            landed_at = v.t_s
        if not v.armed:
            break
    assert said == ["Disarming motors"] and not v.armed
    assert v.t_s - landed_at == pytest.approx(10.0, abs=0.1)  # DISARM_DELAY


def test_parameters_read_and_set():
    v = ArduCopterVehicle(QUAD, dt_s=0.01, lockstep=True)
    v.start(0.0)
    read = GCS.param_request_read_encode(1, 1, b"MOT_THST_HOVER", -1)
    (pv,) = of_type(v.handle(read, 0.0), "PARAM_VALUE")
    assert pv.param_value == pytest.approx(T_HOVER, rel=1e-6)
    listed = {
        m.param_id: m.param_value
        for m in of_type(v.handle(GCS.param_request_list_encode(1, 1), 0.0), "PARAM_VALUE")
    }
    assert listed["GUID_TIMEOUT"] == 3.0 and listed["GUID_OPTIONS"] == 0.0
    assert listed["DISARM_DELAY"] == 10.0 and listed["ATC_ANG_RLL_P"] == 4.5
    assert listed["ATC_RAT_RLL_P"] == pytest.approx(0.135) and listed["ATC_ANGLE_BOOST"] == 1
    pv = param_set(v, "GUID_OPTIONS", 13)  # bits 0, 2 and 3
    assert pv.param_value == 13 and pv.param_type == A.MAV_PARAM_TYPE_INT32
    assert v.params["GUID_OPTIONS"] == 13
    assert param_set(v, "ATC_RAT_RLL_P", 0.2).param_value == pytest.approx(0.135)  # read-only
