"""The attitude interface's pure parts: the attitude-level law (mavctl.core.attitude_setpoint)
and the companion's offboard hand-shake (mavctl.service.companion)."""

from __future__ import annotations

import math

import pytest
from app_bench import GAINS, QUAD

from mavctl.autopilot.px4_modes import Mode
from mavctl.core.attitude_setpoint import (
    AttitudeSetpointLaw,
    hover_thrust_of,
    normalised_thrust,
    rate_feed_forward,
)
from mavctl.core.so3 import attitude_matrix, euler123_attitude_matrix
from mavctl.core.state import Setpoint, VehicleState
from mavctl.link.dialect import mavlink
from mavctl.service.companion import REQUEST_S, Companion

A = mavlink


def _state(r=(0.0, 0.0, 2.0), v=(0.0, 0.0, 0.0), psi=0.0) -> VehicleState:
    return VehicleState(0.0, r, v, (math.cos(psi / 2), 0.0, 0.0, math.sin(psi / 2)), (0, 0, 0))


def test_hover_at_the_setpoint_is_the_hover_thrust_level_at_the_heading():
    law = AttitudeSetpointLaw(QUAD, GAINS)
    sp = law.step(_state(psi=0.5), Setpoint((0.0, 0.0, 2.0), psi_rad=0.5))
    assert sp.Fbar == pytest.approx(QUAD.mass_kg * QUAD.gravity_m_s2)  # (54): m g
    assert sp.thrust == pytest.approx(hover_thrust_of(QUAD))  # (a)
    assert hover_thrust_of(QUAD) == pytest.approx(0.7 * 9.81 / (4 * 4.3))
    assert sp.q_GB == pytest.approx((math.cos(0.25), 0.0, 0.0, math.sin(0.25)), abs=1e-9)
    assert sp.Omega_B == (0.0, 0.0, 0.0)  # first update: no feed-forward


def test_a_target_ahead_tilts_the_thrust_towards_it():
    """The target 1 m north (+x_G): the body z axis leans north, along CA1's force
    direction, and the thrust is more than the hover's."""
    law = AttitudeSetpointLaw(QUAD, GAINS)
    sp = law.step(_state(r=(0.0, 0.0, 2.0)), Setpoint((1.0, 0.0, 2.0)))
    z_B_in_G = attitude_matrix(sp.q_GB)[2]  # the rows of D are the body axes in G
    assert z_B_in_G[0] > 0.05 and abs(z_B_in_G[1]) < 1e-9  # leaning north, not sideways
    n = sp.attitude_command.nbar_G
    assert z_B_in_G == pytest.approx(n, abs=1e-9)  # CA1: body z along the force command
    assert sp.thrust > hover_thrust_of(QUAD)


def test_rate_feed_forward_of_known_rotations():
    D0 = euler123_attitude_matrix(0.0, 0.0, 0.0)
    for angles, rate in (
        ((0.01, 0, 0), (1, 0, 0)),
        ((0, 0.01, 0), (0, 1, 0)),
        ((0, 0, 0.01), (0, 0, 1)),
    ):
        w = rate_feed_forward(D0, euler123_attitude_matrix(*angles), 0.01)
        assert w == pytest.approx(rate, abs=1e-3)  # 1 rad/s about that FLU axis


def test_normalised_thrust_is_clipped():
    assert normalised_thrust(1e3, 1.0, 9.81, 0.5) == 1.0
    assert normalised_thrust(-1.0, 1.0, 9.81, 0.5) == 0.0
    assert normalised_thrust(float("nan"), 1.0, 9.81, 0.5) == 0.0


def _px4_heartbeat(enc, mode: Mode | int, armed: bool):
    custom = mode.custom_mode if isinstance(mode, Mode) else mode
    base = A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (A.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    msg = enc.heartbeat_encode(A.MAV_TYPE_QUADROTOR, A.MAV_AUTOPILOT_PX4, base, custom, 4)
    return enc.decode(bytearray(msg.pack(enc)))


def _commands(msgs) -> list[tuple[int, float]]:
    return [(m.command, m.param1) for m in msgs if m.get_type() == "COMMAND_LONG"]


def test_companion_asks_for_offboard_then_arming_then_lets_a_pilot_take_over():
    enc = A.MAVLink(None, 1, 1)
    c = Companion(A.MAVLink(None, 1, 191), 100.0)
    now = 0.0
    c.on_heartbeat(_px4_heartbeat(enc, Mode.POSCTL, armed=False))
    out, left = c.update(want_armed=False, now=now)
    assert (A.MAV_CMD_SET_MESSAGE_INTERVAL, float(A.MAVLINK_MSG_ID_ATTITUDE_QUATERNION)) in (
        _commands(out)
    )
    assert any(m.get_type() == "PARAM_REQUEST_READ" for m in out)
    assert (A.MAV_CMD_DO_SET_MODE, 1.0) not in _commands(out)  # not armed by the GCS: nothing
    out, _ = c.update(want_armed=True, now=now)
    assert [
        m.param2
        for m in out
        if m.get_type() == "COMMAND_LONG" and m.command == A.MAV_CMD_DO_SET_MODE
    ] == [6.0]
    assert c.update(True, now + 0.1)[0] == []  # rate-limited
    c.on_heartbeat(_px4_heartbeat(enc, Mode.OFFBOARD, armed=False))
    out, _ = c.update(True, now + REQUEST_S)
    assert (A.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) in _commands(out)
    c.on_heartbeat(_px4_heartbeat(enc, Mode.OFFBOARD, armed=True))
    out, left = c.update(True, now + 2 * REQUEST_S)
    assert c.in_control and not left
    assert [cmd for cmd, _ in _commands(out) if cmd != A.MAV_CMD_SET_MESSAGE_INTERVAL] == []
    # a pilot switches to POSCTL: left once, and no request for OFFBOARD again
    c.on_heartbeat(_px4_heartbeat(enc, Mode.POSCTL, armed=True))
    out, left = c.update(True, now + 3 * REQUEST_S)
    assert left and (A.MAV_CMD_DO_SET_MODE, 1.0) not in _commands(out)
    out, left = c.update(True, now + 10 * REQUEST_S)
    assert not left and not [m for m in _commands(out) if m[0] != A.MAV_CMD_SET_MESSAGE_INTERVAL]
    # our side disarmed after that: the pilot's vehicle is not asked to disarm
    out, _ = c.update(False, now + 11 * REQUEST_S)
    assert (A.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) not in _commands(out)
    # armed anew by the GCS: OFFBOARD asked for again
    out, _ = c.update(True, now + 12 * REQUEST_S)
    assert (A.MAV_CMD_DO_SET_MODE, 1.0) in _commands(out)


def test_companion_disarms_the_vehicle_after_our_landing():
    enc = A.MAVLink(None, 1, 1)
    c = Companion(A.MAVLink(None, 1, 191), 100.0)
    c.on_heartbeat(_px4_heartbeat(enc, Mode.OFFBOARD, armed=True))
    assert c.update(True, 0.0)[1] is False and c.in_control
    out, left = c.update(False, 1.0)  # landed: our side disarmed
    assert not left and (A.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) in _commands(out)
    # rate-limited: asked again every REQUEST_S until it disarms
    assert (A.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) not in _commands(c.update(False, 1.1)[0])
    out, _ = c.update(False, 1.0 + REQUEST_S)
    assert (A.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) in _commands(out)
    c.on_heartbeat(_px4_heartbeat(enc, Mode.OFFBOARD, armed=False))
    out, _ = c.update(False, 1.0 + 2 * REQUEST_S)
    assert (A.MAV_CMD_COMPONENT_ARM_DISARM, 0.0) not in _commands(out)


def test_companion_reads_the_hover_thrust_parameter():
    enc = A.MAVLink(None, 1, 1)
    c = Companion(A.MAVLink(None, 1, 191), 100.0)
    c.on_heartbeat(_px4_heartbeat(enc, Mode.POSCTL, armed=False))
    msg = enc.param_value_encode(b"MPC_THR_HOVER", 0.42, A.MAV_PARAM_TYPE_REAL32, 1, 0)
    c.on_param(enc.decode(bytearray(msg.pack(enc))))
    assert c.t_hover == pytest.approx(0.42)
    out, _ = c.update(False, 10.0)
    assert not any(m.get_type() == "PARAM_REQUEST_READ" for m in out)


def _ardupilot_heartbeat(enc, mode: int, armed: bool):
    base = A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | (A.MAV_MODE_FLAG_SAFETY_ARMED if armed else 0)
    msg = enc.heartbeat_encode(A.MAV_TYPE_QUADROTOR, A.MAV_AUTOPILOT_ARDUPILOTMEGA, base, mode, 4)
    return enc.decode(bytearray(msg.pack(enc)))


def _param(enc, name: str, value: float, kind=A.MAV_PARAM_TYPE_INT32):
    msg = enc.param_value_encode(name.encode(), value, kind, 1, 0)
    return enc.decode(bytearray(msg.pack(enc)))


def _mode_requests(out) -> list[float]:
    return [
        m.param2
        for m in out
        if m.get_type() == "COMMAND_LONG" and m.command == A.MAV_CMD_DO_SET_MODE
    ]


def test_companion_sets_guid_options_bit_3_before_asking_for_guided_nogps():
    """ArduPilot: GUID_OPTIONS and ATC_ANGLE_BOOST are read; bit 3 (thrust as thrust) is
    missing, so PARAM_SET with it or-ed in (bits 0 and 2 kept), a NOTICE once, and no
    GUIDED_NOGPS until the autopilot's PARAM_VALUE confirms the bit."""
    enc = A.MAVLink(None, 1, 1)
    c = Companion(A.MAVLink(None, 1, 191), 100.0)
    c.on_heartbeat(_ardupilot_heartbeat(enc, 0, armed=False))  # STABILIZE
    assert c.face.name == "ArduPilot" and c.face.hover_param == "MOT_THST_HOVER"
    out, _ = c.update(want_armed=True, now=0.0)
    reads = {m.param_id for m in out if m.get_type() == "PARAM_REQUEST_READ"}
    assert {"GUID_OPTIONS", "ATC_ANGLE_BOOST", "MOT_THST_HOVER"} <= reads
    assert _mode_requests(out) == []  # not before the parameters are known
    c.on_param(_param(enc, "GUID_OPTIONS", 5.0))  # bits 0 and 2
    c.on_param(_param(enc, "ATC_ANGLE_BOOST", 1.0, A.MAV_PARAM_TYPE_INT8))
    out, _ = c.update(True, REQUEST_S)
    (ps,) = [m for m in out if m.get_type() == "PARAM_SET"]
    assert ps.param_id == "GUID_OPTIONS" and ps.param_value == 13.0  # 5 | 8
    assert ps.param_type == A.MAV_PARAM_TYPE_INT32
    assert _mode_requests(out) == [] and len(c.notices) == 1 and "GUID_OPTIONS" in c.notices[0]
    out, _ = c.update(True, 2 * REQUEST_S)  # not confirmed yet: set again, no second notice
    assert [m.get_type() for m in out].count("PARAM_SET") == 1 and len(c.notices) == 1
    assert _mode_requests(out) == []
    c.on_param(_param(enc, "GUID_OPTIONS", 13.0))  # the autopilot confirms
    out, _ = c.update(True, 3 * REQUEST_S)
    assert _mode_requests(out) == [20.0]  # GUIDED_NOGPS
    assert not any(m.get_type() == "PARAM_SET" for m in out)
    c.on_heartbeat(_ardupilot_heartbeat(enc, 20, armed=False))
    out, _ = c.update(True, 4 * REQUEST_S)
    assert (A.MAV_CMD_COMPONENT_ARM_DISARM, 1.0) in _commands(out)


def test_companion_leaves_guid_options_alone_when_bit_3_is_set():
    enc = A.MAVLink(None, 1, 1)
    c = Companion(A.MAVLink(None, 1, 191), 100.0)
    c.on_heartbeat(_ardupilot_heartbeat(enc, 0, armed=False))
    c.on_param(_param(enc, "GUID_OPTIONS", 8.0))
    c.on_param(_param(enc, "ATC_ANGLE_BOOST", 0.0, A.MAV_PARAM_TYPE_INT8))
    out, _ = c.update(True, 0.0)
    assert not any(m.get_type() == "PARAM_SET" for m in out) and c.notices == []
    assert _mode_requests(out) == [20.0]


@pytest.mark.parametrize("boost", [1.0, 0.0])
def test_companion_compensates_arducopters_angle_boost(boost):
    """ATC_ANGLE_BOOST on: ArduCopter divides the thrust by cos(target tilt); the companion
    sends thrust cos(tilt), so that the thrust flown is mavctl's. Off, or PX4: unchanged."""
    from mavctl.link.vehicle_link import AttitudeTarget

    enc = A.MAVLink(None, 1, 1)
    c = Companion(A.MAVLink(None, 1, 191), 100.0)
    c.on_heartbeat(_ardupilot_heartbeat(enc, 20, armed=True))
    c.on_param(_param(enc, "ATC_ANGLE_BOOST", boost, A.MAV_PARAM_TYPE_INT8))
    tilt = math.radians(20.0)
    q = (math.cos(tilt / 2), math.sin(tilt / 2), 0.0, 0.0)
    sent = c.adapt(AttitudeTarget(0, q, (0.0, 0.0, 0.0), 0.5))
    assert sent.thrust == pytest.approx(0.5 * math.cos(tilt) if boost else 0.5)
    px4 = Companion(A.MAVLink(None, 1, 191), 100.0)
    px4.on_heartbeat(_px4_heartbeat(enc, Mode.OFFBOARD, armed=True))
    assert px4.adapt(AttitudeTarget(0, q, (0.0, 0.0, 0.0), 0.5)).thrust == 0.5
