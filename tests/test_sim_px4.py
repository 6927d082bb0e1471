"""`mavctl sim --autopilot px4`: the simulated PX4 multicopter flown with SET_ATTITUDE_TARGET.

In-process (fast) with :class:`sim.service.px4_personality.Px4Vehicle`: the inner loop holds
a commanded attitude, MPC_THR_HOVER is the hover thrust, OFFBOARD needs the setpoint stream,
PX4's arming rules, offboard loss -> Hold, Land -> auto disarm, the lockstep clock. Then the
real process over UDP with a small pymavlink companion (real time and lockstep). Every wait
is bounded; loopback only.
"""

from __future__ import annotations

import math
import signal
import time

import numpy as np
import pytest
from test_service import ROOT, Gcs

from mavctl.core.effectiveness import gamma_matrix
from mavctl.core.so3 import euler_zyx_from_quat, quat_from_euler_zyx
from mavctl.experiments.demo import free_udp_port
from mavctl.link.dialect import mavlink, open_link
from mavctl.link.vehicle_link import AttitudeTarget, attitude_target_message
from mavctl.model.loader import load_airframe
from sim.plant.px4_inner_loop import (
    Px4Gains,
    attitude_rate_setpoint,
    hover_thrust,
    mix_matrix,
)
from sim.service.px4_personality import FORCE_ARM_DISARM, Px4Vehicle

QUAD = load_airframe(ROOT / "params/airframes/quad_x.toml")
GCS = mavlink.MAVLink(None, srcSystem=255, srcComponent=mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)
LEVEL = (1.0, 0.0, 0.0, 0.0)
CUSTOM = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
HOLD_MODE = 4 << 16 | 3 << 24  # PX4 AUTO (4) / LOITER (3)
OFFBOARD_MODE = 6 << 16
LAND_MODE = 4 << 16 | 6 << 24


def cmd(command: int, *params: float):
    p = list(params) + [0.0] * (7 - len(params))
    return GCS.command_long_encode(1, 1, command, 0, *p)


def setpoint(t_ms: int, thrust: float, q=LEVEL, rates=(0.0, 0.0, 0.0)):
    return attitude_target_message(GCS, 1, 1, AttitudeTarget(t_ms, q, rates, thrust))


def of_type(out, kind: str) -> list:
    return [m for m in out if m.get_type() == kind]


def texts(out) -> list[str]:
    return [m.text for m in of_type(out, "STATUSTEXT")]


def ack_of(out, command: int) -> int:
    (a,) = [m for m in of_type(out, "COMMAND_ACK") if m.command == command]
    return a.result


def custom_mode(v: Px4Vehicle) -> int:
    (hb,) = v.emit("HEARTBEAT", 0.0)
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_PX4 and hb.base_mode & CUSTOM
    return hb.custom_mode


def set_mode(v, main: int, sub: int = 0, wall_s: float = 0.0):
    out = v.handle(cmd(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, main, sub), wall_s)
    return ack_of(out, mavlink.MAV_CMD_DO_SET_MODE), texts(out)


def arm(v, on: bool = True, force: bool = False, wall_s: float = 0.0):
    p2 = FORCE_ARM_DISARM if force else 0
    out = v.handle(cmd(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1 if on else 0, p2), wall_s)
    return ack_of(out, mavlink.MAV_CMD_COMPONENT_ARM_DISARM), texts(out)


def lockstep_offboard(altitude_m: float = 0.0) -> Px4Vehicle:
    """A lockstep vehicle (dt 10 ms) in OFFBOARD, armed, level hover setpoint streaming."""
    v = Px4Vehicle(QUAD, dt_s=0.01, lockstep=True, initial_altitude_m=altitude_m)
    v.start(0.0)
    v.handle(setpoint(0, hover_thrust(QUAD)), 0.0)
    assert set_mode(v, 6)[0] == mavlink.MAV_RESULT_ACCEPTED
    assert arm(v)[0] == mavlink.MAV_RESULT_ACCEPTED
    return v


def fly(v: Px4Vehicle, seconds: float, thrust: float, q=LEVEL) -> list:
    """Lockstep: answer each state with the setpoint; the vehicle's messages."""
    out = []
    for _ in range(round(seconds / v.dt_s)):
        out += v.handle(setpoint(v.t_us // 1000, thrust, q), 0.0)
    return out


def test_allocation_is_px4s_normalised_quad_x_mixer():
    """The hand-written PX4 quad X mixer (rotor order and spins of quad_x.toml, FLU axes):
    thrust 1 per motor, +-1/sqrt(2) per unit roll/pitch torque, +-1 per unit yaw torque;
    and the wrench it achieves is decoupled (B M diagonal)."""
    r = 1.0 / math.sqrt(2.0)
    expected = [  # [thrust, roll, pitch, yaw] -> u_i
        [1.0, r, -r, 1.0],  # 1 front left, cw
        [1.0, r, r, -1.0],  # 2 back left, ccw
        [1.0, -r, r, 1.0],  # 3 back right, cw
        [1.0, -r, -r, -1.0],  # 4 front right, ccw
    ]
    M = mix_matrix(QUAD)
    np.testing.assert_allclose(M, expected, atol=1e-9)
    W = QUAD.actuator.f_max_N * gamma_matrix(QUAD) @ M
    np.testing.assert_allclose(W - np.diag(W.diagonal()), 0.0, atol=1e-9)
    assert W[0, 0] == pytest.approx(4 * QUAD.actuator.f_max_N)  # thrust 1: every motor full


def test_attitude_p_gains_act_as_px4_documents():
    """A small roll error e gives MC_ROLL_P e; a pure yaw error MC_YAW_P e (MC_YAW_WEIGHT
    "has no impact on the yaw gain"); errors are taken the short way round."""
    g = Px4Gains()
    e = math.radians(2.0)
    w = attitude_rate_setpoint(LEVEL, quat_from_euler_zyx(e, 0.0, 0.0), g)
    assert w == pytest.approx((6.5 * e, 0.0, 0.0), rel=1e-3, abs=1e-9)
    w = attitude_rate_setpoint(LEVEL, quat_from_euler_zyx(0.0, 0.0, e), g)
    assert w == pytest.approx((0.0, 0.0, 2.8 * e), rel=1e-3, abs=1e-9)
    q = quat_from_euler_zyx(0.0, 0.0, math.radians(170.0))
    w_pos = attitude_rate_setpoint(LEVEL, q, g)
    w_neg = attitude_rate_setpoint(LEVEL, tuple(-c for c in q), g)  # same attitude
    assert w_pos == pytest.approx(w_neg) and w_pos[2] > 0.0


def test_hover_thrust_is_mpc_thr_hover_and_holds_a_hover():
    v = lockstep_offboard(altitude_m=5.0)
    out = v.handle(GCS.param_request_read_encode(1, 1, b"MPC_THR_HOVER", -1), 0.0)
    (p,) = of_type(out, "PARAM_VALUE")
    m, g, f_max = QUAD.mass_kg, QUAD.gravity_m_s2, QUAD.actuator.f_max_N
    assert p.param_id == "MPC_THR_HOVER"
    assert p.param_value == pytest.approx(m * g / (4 * f_max), rel=1e-6)  # 0.399
    fly(v, 2.0, p.param_value)
    x = v.plant.state()
    assert abs(x.v_G[2]) < 0.01 and abs(x.r_G[2] - 5.0) < 0.02  # neither climbs nor sinks
    assert v.applied_controls == pytest.approx((p.param_value,) * 4, abs=1e-3)
    names = {
        m.param_id for m in of_type(v.handle(GCS.param_request_list_encode(1, 1), 0), "PARAM_VALUE")
    }
    assert {"COM_OF_LOSS_T", "MC_ROLL_P", "MC_ROLLRATE_K", "MC_YAW_WEIGHT"} <= names


def test_inner_loop_settles_a_10_deg_roll_step_as_px4_does():
    """Attitude P 6.5 with the tuned rate loop: the response of a first-order lag of
    1/6.5 s (63 % by ~0.15 s), little overshoot, and no pitch or yaw coupling."""
    v = lockstep_offboard(altitude_m=5.0)
    fly(v, 0.5, hover_thrust(QUAD))
    q = quat_from_euler_zyx(math.radians(10.0), 0.0, 0.0)
    thrust = hover_thrust(QUAD) / math.cos(math.radians(10.0))
    rolls, t0 = [], v.t_s
    for _ in range(100):  # 1 s
        fly(v, 0.01, thrust, q)
        phi, theta, psi = euler_zyx_from_quat(v.plant.state().q_GB)
        rolls.append((v.t_s - t0, math.degrees(phi)))
        assert abs(math.degrees(theta)) < 0.5 and abs(math.degrees(psi)) < 0.5
    at = dict((round(t, 2), r) for t, r in rolls)
    assert 4.0 < at[0.15] < 8.0  # 63 % of the step near 1/MC_ROLL_P
    assert max(r for _, r in rolls) < 10.5  # overshoot < 5 %
    assert all(abs(r - 10.0) < 0.3 for t, r in rolls if t >= 0.5)  # settled
    (tgt,) = of_type(v.emit("ATTITUDE_TARGET", 0.0), "ATTITUDE_TARGET")
    assert tgt.thrust == pytest.approx(thrust, rel=1e-6)


def test_offboard_needs_the_setpoint_stream():
    v = Px4Vehicle(QUAD, dt_s=0.001)
    v.start(0.0)
    assert custom_mode(v) == HOLD_MODE  # starts in Hold
    result, said = set_mode(v, 6, wall_s=0.0)
    assert result == mavlink.MAV_RESULT_DENIED and "Offboard" in said[0]
    assert custom_mode(v) == HOLD_MODE
    v.handle(setpoint(0, 0.0), 0.0)
    result, said = set_mode(v, 6, wall_s=0.5)
    assert result == mavlink.MAV_RESULT_ACCEPTED and said == ["mode changed to Offboard"]
    assert custom_mode(v) == OFFBOARD_MODE
    set_mode(v, 4, 3, wall_s=0.6)
    result, _ = set_mode(v, 6, wall_s=1.7)  # the last setpoint 1.7 s old > COM_OF_LOSS_T
    assert result == mavlink.MAV_RESULT_DENIED and custom_mode(v) == HOLD_MODE


def test_arming_rules():
    v = Px4Vehicle(QUAD, dt_s=0.001)
    v.start(0.0)
    for main in (1, 3):  # Manual, Position: need RC
        result, said = set_mode(v, main)
        assert result == mavlink.MAV_RESULT_DENIED and "no RC" in said[0]
    assert set_mode(v, 4, 6)[0] == mavlink.MAV_RESULT_ACCEPTED  # Land
    result, said = arm(v)
    assert result == mavlink.MAV_RESULT_DENIED and "Arming denied" in said[0] and not v.armed
    assert set_mode(v, 4, 3)[0] == mavlink.MAV_RESULT_ACCEPTED  # Hold: armable
    assert arm(v) == (mavlink.MAV_RESULT_ACCEPTED, ["Armed by external command"])
    assert v.armed and custom_mode(v) == HOLD_MODE
    assert arm(v, False)[0] == mavlink.MAV_RESULT_ACCEPTED and not v.armed  # on the ground
    # OFFBOARD entered with a stream that then stops: arming refused once it is stale
    v.handle(setpoint(0, 0.0), 0.0)
    assert set_mode(v, 6)[0] == mavlink.MAV_RESULT_ACCEPTED
    result, said = arm(v, wall_s=2.0)
    assert result == mavlink.MAV_RESULT_DENIED and said == ["Arming denied: no setpoints"]
    assert arm(v, force=True, wall_s=2.0)[0] == mavlink.MAV_RESULT_ACCEPTED  # 21196
    # in the air: disarming refused without the force code
    w = lockstep_offboard()
    fly(w, 1.0, 0.6)
    assert not w.plant.landed
    result, said = arm(w, False)
    assert result == mavlink.MAV_RESULT_DENIED and said == ["Disarming denied: not landed"]
    assert w.armed
    assert arm(w, False, force=True)[0] == mavlink.MAV_RESULT_ACCEPTED and not w.armed


def test_offboard_loss_fails_safe_to_hold_and_holds_the_height():
    """Real time: the setpoints stop in flight; after COM_OF_LOSS_T the vehicle switches to
    Hold (STATUSTEXT, HEARTBEAT) and holds where it was: no rotor cut."""
    v = Px4Vehicle(QUAD, dt_s=0.001, initial_altitude_m=3.0)
    out = v.start(0.0)
    wall, hover = 0.0, hover_thrust(QUAD)
    v.handle(setpoint(0, hover), wall)
    set_mode(v, 6)
    arm(v)
    for _ in range(500):  # 0.5 s of setpoints, a little more thrust: climbing
        wall += 0.001
        v.handle(setpoint(v.t_us // 1000, hover + 0.03), wall)
        v.step(wall)
    z_failsafe = None
    for _ in range(4000):  # 4 s without setpoints
        wall += 0.001
        out += v.step(wall)
        if z_failsafe is None and v.failsafe:
            z_failsafe, t_failsafe = v.plant.state().r_G[2], wall
    said = texts(out)
    assert any(t.startswith("Failsafe: offboard lost") and "Hold" in t for t in said), said
    assert 1.5 - 0.01 < t_failsafe < 1.5 + 0.01  # the last setpoint at 0.5 s + COM_OF_LOSS_T
    assert custom_mode(v) == HOLD_MODE and v.failsafes == 1 and v.armed
    x = v.plant.state()
    # Hold brakes the climb it inherited, then holds (a position P-D: it overshoots a little)
    assert abs(x.r_G[2] - z_failsafe) < 1.0 and abs(x.v_G[2]) < 0.1, x
    assert math.hypot(x.r_G[0], x.r_G[1]) < 0.1


def test_land_then_auto_disarm():
    v = lockstep_offboard(altitude_m=1.0)
    fly(v, 0.2, hover_thrust(QUAD))
    assert set_mode(v, 4, 6)[0] == mavlink.MAV_RESULT_ACCEPTED
    out = fly(v, 6.0, hover_thrust(QUAD))  # the companion's setpoints no longer flown
    assert v.plant.landed and not v.armed
    assert "Disarmed by auto disarm on land" in texts(out)
    assert custom_mode(v) == LAND_MODE


def test_lockstep_clock_and_the_state_streams():
    v = Px4Vehicle(QUAD, dt_s=0.01, lockstep=True)
    out = v.start(0.0)
    assert {m.get_type() for m in out} >= {"ATTITUDE_QUATERNION", "LOCAL_POSITION_NED"}
    v.handle(setpoint(0, 0.5), 0.0)
    assert v.t_us == 0 and v.stats.commands_prearm == 1  # time waits for arming
    set_mode(v, 6)
    # the companion asks for 100 Hz: in lockstep the state is every step already (dt)
    out = v.handle(cmd(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 31, 10_000), 0.0)
    assert ack_of(out, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL) == mavlink.MAV_RESULT_ACCEPTED
    arm(v)
    assert v.handle(setpoint(10, 0.5), 0.0) == [] and v.stats.commands_ignored == 1  # future
    out = v.handle(setpoint(0, 0.5), 0.0)
    assert v.t_us == 10_000
    (att,), (pos,), (tgt,) = (
        of_type(out, k) for k in ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ATTITUDE_TARGET")
    )
    assert att.time_boot_ms == pos.time_boot_ms == tgt.time_boot_ms == 10
    assert tgt.thrust == pytest.approx(0.5)


def test_real_time_state_rate_is_set_by_set_message_interval():
    v = Px4Vehicle(QUAD, dt_s=0.001)
    v.start(0.0)
    assert v.interval_us(mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION) == 20_000  # 50 Hz
    out = v.handle(cmd(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 31, 10_000), 0.0)
    assert ack_of(out, mavlink.MAV_CMD_SET_MESSAGE_INTERVAL) == mavlink.MAV_RESULT_ACCEPTED
    assert v.interval_us(mavlink.MAVLINK_MSG_ID_ATTITUDE_QUATERNION) == 10_000
    assert v.interval_us(mavlink.MAVLINK_MSG_ID_ATTITUDE_TARGET) == 10_000
    v.handle(setpoint(0, 0.0), 0.0)
    set_mode(v, 6)
    arm(v)
    out, wall = [], 0.0
    for _ in range(100):
        wall += 0.001
        v.handle(setpoint(0, 0.0), wall)
        out += v.step(wall)
    n = [
        len(of_type(out, k))
        for k in ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED", "ATTITUDE_TARGET")
    ]
    assert n[0] == n[1] == n[2] and 10 <= n[0] <= 11  # 100 Hz over 0.1 s, one stream


# --------------------------------------------------------------------------- real process


class Companion:
    """A small pymavlink companion: reads the state, streams SET_ATTITUDE_TARGET answering
    each state's time_boot_ms, with a height P-D about the hover thrust."""

    def __init__(self, port: int) -> None:
        self.conn = open_link(f"udpout:127.0.0.1:{port}", 255, mavlink.MAV_COMP_ID_ONBOARD_COMPUTER)
        self.texts: list[str] = []
        self.z = self.vz = 0.0
        self.t_ms = 0

    def heartbeat(self) -> None:
        self.conn.mav.heartbeat_send(mavlink.MAV_TYPE_ONBOARD_CONTROLLER, 8, 0, 0, 0)

    def recv(self, types, timeout_s: float, cond=None):
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            m = self.conn.recv_match(type=types + ["STATUSTEXT"], blocking=True, timeout=0.1)
            if m is None:
                self.heartbeat()
                continue
            if m.get_type() == "STATUSTEXT":
                self.texts.append(m.text)
                if "STATUSTEXT" not in types:
                    continue
            if cond is None or cond(m):
                return m
        return None

    def command(self, command: int, *params: float):
        p = list(params) + [0.0] * (7 - len(params))
        self.conn.mav.command_long_send(1, 1, command, 0, *p)
        return self.recv(["COMMAND_ACK"], 5.0, cond=lambda m: m.command == command)

    def send(self, thrust: float) -> None:
        self.conn.mav.send(setpoint(self.t_ms, thrust))

    def fly(self, hover: float, z_ref, until_s: float, wall_s: float) -> list[tuple]:
        """Answer every state until vehicle time until_s: thrust = hover + 0.1 (z_ref - z)
        - 0.1 vz, bounded to hover +- 0.1. Returns (t_s, z, thrust) per state."""
        log = []
        end = time.monotonic() + wall_s
        while time.monotonic() < end:
            m = self.recv(["LOCAL_POSITION_NED"], 2.0)
            assert m is not None, self.texts
            self.t_ms, self.z, self.vz = m.time_boot_ms, -m.z, -m.vz
            thrust = hover + min(
                max(0.1 * (z_ref(m.time_boot_ms) - self.z) - 0.1 * self.vz, -0.1), 0.1
            )
            self.send(thrust)
            log.append((m.time_boot_ms * 1e-3, self.z, thrust))
            if m.time_boot_ms * 1e-3 >= until_s:
                return log
        raise AssertionError(f"vehicle time did not reach {until_s} s; {self.texts}")


def _take_off_and_hold(procs, lockstep: bool) -> None:
    port = free_udp_port()
    args = ["sim", "--autopilot", "px4", "--endpoint", f"udpin:127.0.0.1:{port}"]
    procs.start("sim", args + (["--lockstep"] if lockstep else []))
    c = Companion(port)
    try:
        c.heartbeat()
        hb = c.recv(["HEARTBEAT"], 20.0)
        assert hb is not None and hb.autopilot == mavlink.MAV_AUTOPILOT_PX4, procs.output("sim")
        c.conn.mav.param_request_read_send(1, 1, b"MPC_THR_HOVER", -1)
        p = c.recv(["PARAM_VALUE"], 5.0)
        assert p is not None and p.param_id == "MPC_THR_HOVER"
        hover = p.param_value
        ack = c.command(mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 31, 10_000)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
        m = c.recv(["LOCAL_POSITION_NED"], 5.0)
        c.t_ms = m.time_boot_ms
        c.send(0.0)
        ack = c.command(mavlink.MAV_CMD_DO_SET_MODE, CUSTOM, 6)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED, c.texts
        c.send(0.0)
        ack = c.command(mavlink.MAV_CMD_COMPONENT_ARM_DISARM, 1)
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED, c.texts
        c.send(0.0)
        t0 = c.t_ms * 1e-3
        log = c.fly(hover, lambda t_ms: 1.5, until_s=t0 + 8.0, wall_s=30.0)
        climb = [z for t, z, _ in log if t < t0 + 2.0]
        assert max(climb) > 0.5  # it took off, vertically
        hold = [(z, th) for t, z, th in log if t >= t0 + 6.0]
        assert len(hold) > 10
        assert all(abs(z - 1.5) < 0.15 for z, _ in hold), hold[-5:]
        assert all(abs(th - hover) < 0.03 for _, th in hold)  # near MPC_THR_HOVER
        hb = c.recv(["HEARTBEAT"], 3.0)
        assert hb.custom_mode == OFFBOARD_MODE and hb.base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED
        att = c.recv(["ATTITUDE_QUATERNION"], 2.0)
        roll, pitch, _ = euler_zyx_from_quat((att.q1, att.q2, att.q3, att.q4))
        assert abs(roll) < 0.02 and abs(pitch) < 0.02  # level (vertical take-off)
    finally:
        c.conn.close()
        procs.kill("sim", signal.SIGTERM)
    out = procs.output("sim")
    assert "autopilot px4" in out, out
    assert "0 malformed, 0 handler errors, 0 pack errors, 0 send errors" in out, out
    assert "Traceback" not in out, out


def test_process_takes_off_and_holds_height_real_time(procs):
    _take_off_and_hold(procs, lockstep=False)


def test_process_takes_off_and_holds_height_lockstep(procs):
    _take_off_and_hold(procs, lockstep=True)


def test_default_sim_is_unchanged_by_the_option():
    """--autopilot none is today's vehicle (HIL_ACTUATOR_CONTROLS in, generic heartbeat)."""
    from sim.service.autopilots import AUTOPILOTS
    from sim.service.vehicle import SimVehicle

    assert AUTOPILOTS["none"].vehicle is SimVehicle
    v = SimVehicle(QUAD)
    (hb,) = v.emit("HEARTBEAT", 0.0)
    assert hb.autopilot == mavlink.MAV_AUTOPILOT_GENERIC


def test_body_rate_feed_forward_is_added_to_the_attitude_p():
    v = lockstep_offboard(altitude_m=5.0)
    out = v.handle(setpoint(0, hover_thrust(QUAD), rates=(0.0, 0.0, 0.5)), 0.0)  # FLU yaw
    # within the step the vehicle starts yawing: the P term pulls back by a few mrad/s
    assert v.inner.rate_setpoint == pytest.approx((0.0, 0.0, 0.5), abs=0.01)
    (tgt,) = of_type(out, "ATTITUDE_TARGET")
    assert tgt.body_yaw_rate == pytest.approx(-0.5, abs=0.01)  # FRD on the link


def test_set_mode_message_params_by_index_and_every_command_acked():
    v = Px4Vehicle(QUAD, dt_s=0.001)
    v.start(0.0)
    v.handle(setpoint(0, 0.0), 0.0)
    out = v.handle(GCS.set_mode_encode(1, CUSTOM, OFFBOARD_MODE), 0.1)
    assert texts(out) == ["mode changed to Offboard"] and custom_mode(v) == OFFBOARD_MODE
    out = v.handle(GCS.param_request_read_encode(1, 1, b"", 1), 0.0)
    (p,) = of_type(out, "PARAM_VALUE")
    assert p.param_index == 1 and p.param_id == "COM_OF_LOSS_T" and p.param_value == 1.0
    out = v.handle(cmd(mavlink.MAV_CMD_NAV_TAKEOFF), 0.0)
    assert ack_of(out, mavlink.MAV_CMD_NAV_TAKEOFF) == mavlink.MAV_RESULT_UNSUPPORTED
    result, said = set_mode(v, 4, 4)  # AUTO.MISSION: not simulated
    assert result == mavlink.MAV_RESULT_UNSUPPORTED and said


def test_mavctl_run_attitude_interface_flies_the_px4_sim_in_lockstep(procs):
    """End to end: `mavctl run --vehicle-interface attitude --lockstep` (the companion side,
    mavctl.service.companion) against `mavctl sim --autopilot px4 --lockstep`: the GCS sets
    a target and arms; mavctl switches the vehicle to OFFBOARD, arms it, and flies it there."""
    port, gcs_port = free_udp_port(), free_udp_port()
    procs.start(
        "sim", ["sim", "--autopilot", "px4", "--lockstep", "--endpoint", f"udpin:127.0.0.1:{port}"]
    )
    procs.start(
        "ctl",
        ["run", "--lockstep", "--vehicle-interface", "attitude"]
        + ["--vehicle", f"udpout:127.0.0.1:{port}", "--gcs", f"udpin:127.0.0.1:{gcs_port}"],
    )
    gcs = Gcs(gcs_port)
    try:
        assert gcs.recv(["LOCAL_POSITION_NED"], 20) is not None, procs.output("ctl")
        gcs.target(1.0, 1.0, -1.0)  # NED
        ack = gcs.arm()
        assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED, gcs.texts
        at_6s = gcs.recv(["LOCAL_POSITION_NED"], 60, cond=lambda m: m.time_boot_ms >= 6000)
        assert at_6s is not None, procs.output("sim")
        err = math.dist((at_6s.x, at_6s.y, at_6s.z), (1.0, 1.0, -1.0))
        assert err < 0.05, f"{err:.3f} m from the target at 6 s; {gcs.texts}"
        assert "vehicle: mode changed to Offboard" in gcs.texts, gcs.texts
    finally:
        gcs.conn.close()
        procs.kill("ctl", signal.SIGTERM)
        procs.kill("sim", signal.SIGTERM)
    assert "0 malformed, 0 handler errors" in procs.output("sim")
