"""The baseline laws px4 and se3 (mavctl.core.px4_cascade, mavctl.core.se3_control).

Oracles: each block against a literal restatement of its equations (Lee et al. 2010 with
numpy matrices; PX4's PositionControl written in NED as PX4 writes it, then converted to the
paper's frames). Then each baseline flies every airframe's flight scenario, the paper's
steps and the HIL mission within the bounds the README states ("Baseline laws").
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from mavctl import cli
from mavctl.core.allocator2 import AllocationStatus
from mavctl.core.config import Px4CascadeGains, Se3Gains
from mavctl.core.controller import LAW_BLOCKS, Law
from mavctl.core.effectiveness import gamma_matrix
from mavctl.core.px4_cascade import (
    ONE_G,
    RateState,
    VelocityState,
    attitude_error,
    rate_control,
    thrust_vector,
    torque_range_Nm,
    velocity_control,
)
from mavctl.core.se3_control import collective_thrust, se3_force, se3_moment
from mavctl.core.so3 import attitude_matrix, quat_from_euler_zyx
from mavctl.experiments import hil, scenarios
from mavctl.link.dialect import mavlink
from mavctl.model.loader import ParamsError, load_airframe, load_gains, resolve_params_path

ROOT = Path(__file__).resolve().parents[1]
AIRFRAMES = ("quad_x", "quad_plus", "hexa_x", "octo_x", "x8")
BASELINES = ("px4", "se3")
FLIGHT = load_gains(resolve_params_path("flight", "gains"))
NUMERICAL = load_gains(resolve_params_path("numerical", "gains"))
HIL = load_gains(resolve_params_path("hil", "gains"))
QUAD = load_airframe(resolve_params_path("quad_x", "airframes"))


def _rand_quat(rng: np.random.Generator, max_angle: float = 1.2):
    e = rng.uniform(-max_angle, max_angle, 3)
    return quat_from_euler_zyx(float(e[0]), float(e[1]) * 0.8, float(e[2]))


def _R(q) -> np.ndarray:
    """R(q_GB) (B -> G) with numpy: the transpose of the paper's D."""
    return np.array(attitude_matrix(q)).T


def _vee(S: np.ndarray) -> np.ndarray:
    return np.array([S[2, 1], S[0, 2], S[1, 0]])


# --------------------------------------------------------------------------- the law table


def test_every_law_has_blocks_and_the_cli_lists_them():
    assert set(LAW_BLOCKS) == set(Law)
    assert cli.LAWS == tuple(law.value for law in Law)
    assert set(cli.LAW_SETS["all"]) == {law.value for law in Law}


@pytest.mark.parametrize("scenario", ["attitude-step", "position-step", "flight"])
def test_simulate_law_all_runs_the_four_laws(scenario, capsys):
    assert cli.main(["simulate", "--scenario", scenario, "--law", "all", "--duration", "0.3",
                     "--json", "-"]) == 0  # fmt: skip
    payload = json.loads(capsys.readouterr().out)
    assert [s["law"] for s in payload] == ["fntsmc", "ntsmc", "px4", "se3"]
    assert all(math.isfinite(s["final_error"]) for s in payload)


# --------------------------------------------------------------------------- se3 oracles


@pytest.mark.parametrize("seed", range(5))
def test_se3_force_is_lees_F_des(seed):
    rng = np.random.default_rng(seed)
    k = Se3Gains(tuple(rng.uniform(1, 10, 3)), tuple(rng.uniform(1, 10, 3)))
    r, v, rb, vb, ab = (tuple(rng.normal(size=3)) for _ in range(5))
    m, g = 0.7, 9.81
    out = se3_force(k, m, g, r, v, rb, vb, ab)
    e_x, e_v = np.subtract(r, rb), np.subtract(v, vb)
    F = m * (-np.diag(k.kp_pos) @ e_x - np.diag(k.kd_pos) @ e_v + np.array(ab) + [0, 0, g])
    np.testing.assert_allclose(out.Fbar_G, F, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(out.rt, e_x, atol=1e-15)
    assert all(math.isnan(x) for x in out.Sp)  # no sliding variable


@pytest.mark.parametrize("seed", range(8))
def test_se3_moment_is_lees_M(seed):
    rng = np.random.default_rng(seed)
    k = Se3Gains(kp_att=tuple(rng.uniform(5, 50, 3)), kd_att=tuple(rng.uniform(1, 10, 3)))
    J = tuple(rng.uniform(0.01, 0.1, 3))
    q, qd = _rand_quat(rng), _rand_quat(rng)
    W = rng.normal(size=3)
    out = se3_moment(k, J, attitude_matrix(q), attitude_matrix(qd), tuple(W))
    R, Rd = _R(q), _R(qd)
    e_R = 0.5 * _vee(Rd.T @ R - R.T @ Rd)
    Jm = np.diag(J)
    M = Jm @ (-np.diag(k.kp_att) @ e_R - np.diag(k.kd_att) @ W) + np.cross(W, Jm @ W)
    np.testing.assert_allclose(out.Tbar_B, M, rtol=1e-10, atol=1e-12)
    F = rng.normal(size=3) + [0, 0, 8]
    u1 = collective_thrust(tuple(F), attitude_matrix(q))
    assert u1 == pytest.approx(max(float(F @ (R @ [0, 0, 1])), 0.0), rel=1e-12)


# --------------------------------------------------------------------------- px4 oracles


def _px4_thrust_ned(acc_ned: np.ndarray, h: float, tilt: float) -> np.ndarray:
    """PX4 PositionControl::_accelerationControl, in NED as PX4 writes it."""
    body_z = np.array([-acc_ned[0], -acc_ned[1], ONE_G])
    body_z /= np.linalg.norm(body_z)
    angle = math.acos(body_z[2])
    if angle > tilt:  # limitTilt: rotate towards e3 to the limit
        xy = body_z[:2] / np.linalg.norm(body_z[:2])
        body_z = np.array([*(math.sin(tilt) * xy), math.cos(tilt)])
    collective = acc_ned[2] * (h / ONE_G) - h
    collective /= body_z[2]
    return body_z * collective


def _ned(v) -> np.ndarray:  # G (NWU) <-> NED: the same map both ways
    return np.array([v[0], -v[1], -v[2]])


@pytest.mark.parametrize("seed", range(6))
def test_px4_thrust_vector_is_positioncontrols(seed):
    rng = np.random.default_rng(seed)
    a = rng.normal(scale=6.0, size=3)  # some beyond the 45 deg tilt
    h, tilt = 0.4, math.radians(45.0)
    thr = thrust_vector(tuple(a), h, tilt)
    np.testing.assert_allclose(_ned(thr), _px4_thrust_ned(_ned(a), h, tilt), atol=1e-12)


def test_px4_velocity_pid_first_step_and_saturation():
    k = Px4CascadeGains()
    h = 0.4
    r, v, rb, vb, ab = (0.1, -0.2, 1.0), (0.3, 0.1, -0.2), (0.5, 0.0, 1.2), (0.1, 0, 0), (0.2, 0, 0)
    thr, a, s = velocity_control(k, h, r, v, rb, vb, ab, VelocityState(), 0.01)
    # P on position (+ feed-forward) to a velocity, P on velocity to an acceleration
    P, Pv = np.array([k.xy_p, k.xy_p, k.z_p]), np.array([k.xy_vel_p, k.xy_vel_p, k.z_vel_p])
    v_sp = P * np.subtract(rb, r) + vb
    a_sp = Pv * (v_sp - v) + ab
    np.testing.assert_allclose(a, a_sp, atol=1e-12)
    np.testing.assert_allclose(thr, _ned(_px4_thrust_ned(_ned(a_sp), h, math.radians(45))))
    Iv = np.array([k.xy_vel_i, k.xy_vel_i, k.z_vel_i])
    np.testing.assert_allclose(s.integral, Iv * (v_sp - v) * 0.01, atol=1e-15)
    # far below the setpoint (a hover thrust 0.6: 3 m/s climb asks 1.33): the vertical thrust
    # saturates at MPC_THR_MAX and the vertical integrator stops (anti-windup)
    thr, _, s = velocity_control(k, 0.6, (0, 0, -50), (0, 0, 0), (0, 0, 0), (0,) * 3, (0,) * 3,
                                 VelocityState(), 0.01)  # fmt: skip
    assert thr[2] == pytest.approx(k.thr_max) and s.integral[2] == 0.0
    # far to the side: the tilt is bounded by MPC_TILTMAX_AIR
    thr, _, _ = velocity_control(k, h, (-50, 0, 0), (0, 0, 0), (0, 0, 0), (0,) * 3, (0,) * 3,
                                 VelocityState(), 0.01)  # fmt: skip
    assert math.degrees(math.atan2(math.hypot(thr[0], thr[1]), thr[2])) <= 45.0 + 1e-9


def test_px4_attitude_error_full_weight_is_the_quaternion_error_and_tilt_ignores_weight():
    rng = np.random.default_rng(3)
    for _ in range(10):
        q, qd = _rand_quat(rng, 0.8), _rand_quat(rng, 0.8)
        # yaw weight 1: the reduced attitude plus the whole yaw is qd itself
        q0, q1, q2, q3 = q
        qinv = np.array([q0, -q1, -q2, -q3])
        a, b = qinv, np.array(qd)
        qe = np.array([  # Hamilton product q^-1 qd, written out
            a[0] * b[0] - a[1] * b[1] - a[2] * b[2] - a[3] * b[3],
            a[0] * b[1] + a[1] * b[0] + a[2] * b[3] - a[3] * b[2],
            a[0] * b[2] - a[1] * b[3] + a[2] * b[0] + a[3] * b[1],
            a[0] * b[3] + a[1] * b[2] - a[2] * b[1] + a[3] * b[0],
        ])  # fmt: skip
        qe *= np.sign(qe[0])
        np.testing.assert_allclose(attitude_error(q, qd, 1.0), 2 * qe[1:], atol=1e-9)
    # a pure tilt error (qd = the shortest rotation of q's thrust axis): weight irrelevant
    q = quat_from_euler_zyx(0.1, -0.2, 0.7)
    qd = quat_from_euler_zyx(0.3, 0.1, 0.7)
    e1, e0 = attitude_error(q, qd, 1.0), attitude_error(q, qd, 0.0)
    assert abs(e1[0] - e0[0]) < 0.02 and abs(e1[1] - e0[1]) < 0.02


def test_px4_rate_pid_steps():
    k = Px4CascadeGains()
    w_sp, w, dt = (1.0, -0.5, 0.2), (0.0, 0.0, 0.0), 0.001
    tau, s = rate_control(k, w_sp, w, RateState(), dt)
    e = np.subtract(w_sp, w)
    np.testing.assert_allclose(tau, np.multiply(k.rate_k, k.rate_p) * e)  # I = 0, no D yet
    i_factor = 1.0 - (e / math.radians(400.0)) ** 2
    np.testing.assert_allclose(s.integral, np.multiply(k.rate_i, e) * i_factor * dt)
    tau, _ = rate_control(k, (100.0, -100.0, 0.0), w, RateState(), dt)
    assert tau[:2] == (1.0, -1.0)  # normalised torque saturates at +-1


def test_px4_torque_range_of_quad_x_is_the_normalised_mixers():
    """Quad X, arm l: PX4's mix gives every motor +-1/sqrt(2)... per unit roll torque, i.e.
    2 f_max l [N m] (the 45 deg arms each 2 f_max l / (4 sqrt(2) / sqrt(2))); yaw 4 f_max k."""
    f, k = QUAD.actuator.f_max_N, QUAD.actuator.k
    l = math.hypot(*QUAD.rotors[0].position_B_m[:2])
    rx, ry, rz = torque_range_Nm(QUAD)
    assert rx == pytest.approx(2 * f * l, rel=1e-9) and ry == pytest.approx(2 * f * l, rel=1e-9)
    assert rz == pytest.approx(4 * f * k, rel=1e-9)
    assert gamma_matrix(QUAD).shape == (4, 4)


# --------------------------------------------------------------------------- params


def test_gains_files_carry_both_baselines_and_a_bad_value_is_refused(tmp_path):
    assert HIL.px4.rate_k == (6.0, 6.0, 4.4) and FLIGHT.px4 == Px4CascadeGains()
    assert FLIGHT.se3 == Se3Gains()
    text = (ROOT / "params/gains/flight.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace("tilt_max_deg = 45.0", "tilt_max_deg = 95.0"))
    with pytest.raises(ParamsError, match=r"px4\.tilt_max_deg: must be in \(0, 90\) deg"):
        load_gains(bad)
    bad.write_text(text.replace("kp_att = [225.0", "kp_att = [-1.0"))
    with pytest.raises(ParamsError, match=r"se3\.kp_att\[0\]: must be > 0"):
        load_gains(bad)
    bad.write_text(text.replace("thr_min = 0.12", "thr_min = 0.99\nbogus = 1"))
    with pytest.raises(ParamsError, match=r"px4\.bogus: unknown key"):
        load_gains(bad)


# --------------------------------------------------------------------------- flights
# bounds: README "Baseline laws (px4, se3)"; the flight is shortened to 16 s (take-off,
# hover, the (1, 1, 0) m step at 8 s and 8 s after it), the whole path on quad_x
FLIGHT_BOUNDS = {  # law: (rms error [m] 16 s / whole path, peak tilt [deg], final error [m])
    "px4": ((0.40, 0.30), 20.0, 0.05),
    "se3": ((0.35, 0.25), 30.0, 0.05),
}


def _check_flight(res, law, whole=False):
    rms, tilt_max, final_max = FLIGHT_BOUNDS[law]
    rms_max = rms[1] if whole else rms[0]
    s = res.summary()
    assert s["rms_error"] < rms_max, s
    assert s["peak_error"] < math.sqrt(2) + 0.05, s  # the step itself, no overshoot beyond
    assert math.degrees(res.extra["tilt_rad"].max()) < tilt_max
    assert s["final_error"] < final_max, s
    counts = s["allocation_status_counts"]
    assert AllocationStatus.SOLVER_FAILED.value not in counts, counts
    assert AllocationStatus.INVALID_DEMAND.value not in counts, counts
    assert all(math.isnan(x) for x in res.sliding[-1])  # documented: no sliding variable


@pytest.mark.parametrize("airframe", AIRFRAMES)
@pytest.mark.parametrize("law", BASELINES)
def test_baseline_flies_every_airframes_flight(law, airframe):
    af = load_airframe(resolve_params_path(airframe, "airframes"))
    _check_flight(scenarios.flight(af, FLIGHT, law, seed=0, duration_s=16.0), law)


@pytest.mark.parametrize("law", BASELINES)
def test_baseline_flies_the_whole_flight_path_on_quad_x(law):
    _check_flight(scenarios.flight(QUAD, FLIGHT, law, seed=1), law, whole=True)


STEP_BOUNDS = {  # law: (attitude-step settling [s], position-step settling [s])
    "px4": (3.5, 8.0),
    "se3": (1.5, 3.5),
}


@pytest.mark.parametrize("law", BASELINES)
def test_baseline_flies_the_papers_steps(law):
    att_max, pos_max = STEP_BOUNDS[law]
    a = scenarios.attitude_step(NUMERICAL, QUAD.inertia_kg_m2, law, 0, airframe=QUAD)
    p = scenarios.position_step(NUMERICAL, QUAD.mass_kg, QUAD.gravity_m_s2, law, 0, airframe=QUAD)
    assert a.settling_time_s() is not None and a.settling_time_s() < att_max
    assert p.settling_time_s() is not None and p.settling_time_s() < pos_max
    with pytest.raises(ValueError, match="need the airframe"):
        scenarios.attitude_step(NUMERICAL, QUAD.inertia_kg_m2, law, 0)


HIL_PEAK_DEG = {"px4": 7.5, "se3": 5.0}  # roll/pitch peak about w1 [deg]


@pytest.mark.parametrize("law", BASELINES)
def test_baseline_flies_the_hil_mission_to_w1(law):
    rig = load_airframe(resolve_params_path("quanser_hover", "airframes"))
    rec = hil.fly_hil_in_process(rig, HIL, law, seed=0, duration_s=24.0)
    m = hil.hil_metrics(rec)
    w1 = m["waypoints"]["w1"]
    assert w1["reached"]
    assert max(w1["peak_roll_deg"], w1["peak_pitch_deg"]) < HIL_PEAK_DEG[law], w1
    assert w1["settling_time_s"] is not None and w1["settling_time_s"] < 4.5, w1


# --------------------------------------------------------------------------- the service


@pytest.mark.parametrize("law", BASELINES)
def test_mavctl_run_flies_a_takeoff_with_the_baseline(law):
    """ControllerApp (what `mavctl run --law` runs) on the simulated vehicle in lockstep,
    through MAVLink encoding (tests/app_bench.py): arm, take off to 3 m, hold."""
    from app_bench import HOME, AppBench

    A = mavlink
    b = AppBench(law=law)

    def command(cmd, *params):
        p = list(params) + [0.0] * (7 - len(params))
        acks = [
            m
            for m in b.send(b.gcs.command_long_encode(1, 1, cmd, 0, *p))
            if m.get_type() == "COMMAND_ACK"
        ]
        return acks[0].result

    assert command(A.MAV_CMD_COMPONENT_ARM_DISARM, 1) == A.MAV_RESULT_ACCEPTED
    nan = math.nan
    takeoff = (0, 0, 0, nan, nan, nan, HOME.alt_m + 3.0)
    assert command(A.MAV_CMD_NAV_TAKEOFF, *takeoff) == A.MAV_RESULT_ACCEPTED
    b.run(6.0)
    assert b.errors() == {}, b.errors()
    assert b.state.r_G[2] == pytest.approx(3.0, abs=0.15)
    assert math.hypot(b.state.r_G[0], b.state.r_G[1]) < 0.1
