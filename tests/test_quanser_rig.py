"""Tests of the Quanser 3-DOF Hover rig emulation (sim/plant/quanser_rig.py).

Sign conventions checked here (FLU body, NWU ground, ZYX Euler angles): a positive
torque about +y_B (left) pitches the nose DOWN (theta > 0), so front > back voltage gives
theta < 0 (nose up); left > right gives phi > 0 (left side up); left+right > front+back
gives yaw acceleration > 0 (nose towards West).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from mavctl.model.loader import load_airframe
from sim.plant.disturbances import NoDisturbance
from sim.plant.quanser_rig import (
    QuanserRig,
    RigParams,
    euler_zyx_from_quat,
    quat_from_euler_zyx,
)

AIRFRAME = load_airframe(
    Path(__file__).resolve().parent.parent / "params" / "airframes" / "quanser_hover.toml"
)
L, KF, KTAU = 0.1969, 0.1188, 0.0036
JX, JY, JZ = 0.0552, 0.0552, 0.1104
Q = 2.0 * math.pi / 8192
# no spring, no friction, no glitches: the bare Table II rigid body
BARE = RigParams(
    spring_stiffness_Nm_per_rad=(0.0, 0.0),
    spring_damping_Nms_per_rad=(0.0, 0.0),
    friction_Nms_per_rad=(0.0, 0.0, 0.0),
    glitch_rate_per_s=0.0,
)


def bare_rig(**kw) -> QuanserRig:
    return QuanserRig(AIRFRAME, params=BARE, disturbance=NoDisturbance(), **kw)


@pytest.mark.parametrize(
    ("volts", "axis", "expected"),
    [
        # front, left, back, right
        ((10.0, 11.0, 12.0, 11.0), 1, L * KF * (12.0 - 10.0) / JY),  # front < back: +pitch
        ((12.0, 11.0, 10.0, 11.0), 1, L * KF * (10.0 - 12.0) / JY),  # front > back: nose up
        ((12.0, 13.0, 12.0, 11.0), 0, L * KF * (13.0 - 11.0) / JX),  # left > right: +roll
        ((10.0, 14.0, 10.0, 14.0), 2, KTAU * (14 + 14 - 10 - 10) / JZ),  # yaw pair
    ],
)
def test_open_loop_accelerations(volts, axis, expected):
    rig = bare_rig()
    rig.reset(voltages=volts)  # motors already at the commanded voltages
    t = 0.05
    rig.advance(volts, t)
    w = rig.state().Omega_B
    assert w[axis] / t == pytest.approx(expected, rel=1e-3)
    for other in {0, 1, 2} - {axis}:
        assert abs(w[other]) < 1e-9
    angle = rig.euler_rad[axis]
    assert angle == pytest.approx(0.5 * expected * t * t, rel=2e-3)
    if axis == 1 and volts[0] > volts[2]:
        assert angle < 0.0  # front > back: nose up in FLU (theta < 0)
        # nose (x_B) has a positive z_G component
        q0, q1, q2, q3 = rig.state().q_GB
        assert 2.0 * (q1 * q3 - q0 * q2) > 0.0


def test_motor_lag_and_saturation():
    rig = bare_rig()
    rig.reset(r_G=(0, 0, 1))
    rig.advance([30.0, -5.0, 24.0, 12.0], 0.05)  # one Tw
    assert rig.commands == (24.0, 0.0, 24.0, 12.0)
    lag = 1.0 - math.exp(-1.0)
    assert rig.voltages == pytest.approx((24 * lag, 0.0, 24 * lag, 12 * lag), rel=1e-9)
    rig.advance([100.0] * 4, 1.0)
    assert max(rig.voltages) <= 24.0
    assert rig.thrusts_N[0] == pytest.approx(24.0 * KF, rel=1e-6)


def test_angle_limit_holds():
    rig = QuanserRig(AIRFRAME, disturbance=NoDisturbance())
    lim = rig.params.roll_limit_rad
    full = [12.0, 24.0, 12.0, 0.0]  # max roll torque
    for _ in range(20):
        rig.advance(full, 0.05)
        phi, theta, _ = rig.euler_rad
        assert phi <= lim + 1e-12
    assert phi == pytest.approx(lim, abs=1e-4)
    pitch = [0.0, 12.0, 24.0, 12.0]  # back > front: theta > 0
    rig.reset()
    rig.advance(pitch, 1.0)
    assert rig.euler_rad[1] == pytest.approx(rig.params.pitch_limit_rad, abs=1e-4)
    assert abs(rig.state().Omega_B[1]) < 0.05  # rate into the stop removed each step


def test_spring_returns_to_level_with_documented_frequency_and_damping():
    p = RigParams(glitch_rate_per_s=0.0)
    rig = QuanserRig(AIRFRAME, params=p, disturbance=NoDisturbance(), dt_s=0.002)
    phi0 = math.radians(10.0)
    rig.reset(euler_rad=(phi0, 0.0, 0.0))
    ts, phis = [], []
    for _ in range(4500):
        rig.step([0.0] * 4)
        ts.append(rig.t_s)
        phis.append(rig.euler_rad[0])
    phis_a = np.array(phis)
    ts_a = np.array(ts)
    ks, cs, b = 0.0552, 0.0311, 0.002
    wn = math.sqrt(ks / JX)
    zeta = (cs + b) / (2.0 * math.sqrt(ks * JX))
    assert wn == pytest.approx(1.0, rel=1e-3)
    assert zeta == pytest.approx(0.3, rel=1e-3)
    wd = wn * math.sqrt(1.0 - zeta * zeta)
    # downward zero crossings (interpolated) are one damped period apart
    s = np.sign(phis_a)
    idx = np.where((s[:-1] > 0) & (s[1:] <= 0))[0]
    cross = ts_a[idx] - phis_a[idx] * (ts_a[idx + 1] - ts_a[idx]) / (phis_a[idx + 1] - phis_a[idx])
    assert len(cross) >= 2
    period = cross[1] - cross[0]
    assert period == pytest.approx(2.0 * math.pi / wd, rel=5e-3)
    # exact linear response: phi(t) = phi0 e^{-z wn t} (cos wd t + z wn / wd sin wd t)
    t = ts_a
    ref = phi0 * np.exp(-zeta * wn * t) * (np.cos(wd * t) + zeta * wn / wd * np.sin(wd * t))
    assert np.max(np.abs(phis_a - ref)) < 0.01 * phi0
    # back towards level inside the decay envelope phi0 e^{-zeta wn t} / sqrt(1 - zeta^2)
    envelope = phi0 * np.exp(-zeta * wn * t) / math.sqrt(1.0 - zeta * zeta)
    assert np.all(np.abs(phis_a) <= envelope + 1e-4 * phi0)
    assert abs(phis_a[-1]) < 0.07 * phi0  # 9 s = 1.4 damped periods


def test_measurement_quantised_no_rate_and_sample_hold():
    p = RigParams(glitch_rate_per_s=0.0)
    rig = QuanserRig(AIRFRAME, params=p, rng=np.random.default_rng(1))
    rig.reset(r_G=(1.0, 2.0, 3.0), euler_rad=(0.1234, -0.0567, 2.5), Omega_B=(0.3, -0.2, 0.5))
    for _ in range(50):
        rig.advance(rig.hover_voltages(), 0.002)
        y = rig.measurement()
        assert y.Omega_B is None
        assert all(math.isnan(w) for w in y.as_vehicle_state().Omega_B)
        for a, c in zip(y.euler_rad, y.counts, strict=True):
            assert a == c * Q
        assert euler_zyx_from_quat(y.q_GB) == pytest.approx(y.euler_rad, abs=1e-12)
        for a, true in zip(y.euler_rad, rig.euler_rad, strict=True):
            assert abs(a - true) <= 0.5 * Q + 1e-12
        x = rig.state()
        assert y.r_G == x.r_G and y.v_G == x.v_G
    # sample-and-hold at 500 Hz
    rig.reset(Omega_B=(1.0, 0.0, 0.0))
    y0 = rig.measurement(0.0)
    rig.step([0.0] * 4)  # 1 ms later: same 2 ms sample period
    assert rig.measurement(rig.t_s) is y0
    rig.step([0.0] * 4)
    assert rig.measurement(rig.t_s).t_s == pytest.approx(0.002)


def test_glitch_rate_matches_setting():
    rig = QuanserRig(AIRFRAME, rng=np.random.default_rng(7))  # default 2 /s, 20 counts
    n = 50_000  # samples (100 s of 500 Hz), rig at rest and level: true counts are 0
    hits = 0
    for k in range(n):
        y = rig.measurement(k / 500.0)
        for c, g in zip(y.counts, y.glitched, strict=True):
            assert (c != 0) == g
            assert abs(c) <= 20
        hits += sum(y.glitched)
    expected = 3 * n * 2.0 / 500.0  # 600
    assert abs(hits - expected) < 4.0 * math.sqrt(expected)


def test_hover_keeps_altitude_and_ground():
    rig = bare_rig()
    hv = rig.hover_voltages()
    assert hv[0] == pytest.approx(0.7 * 9.81 / (4 * KF))
    rig.reset(r_G=(0.0, 0.0, 5.0), voltages=hv)
    rig.advance(hv, 2.0)
    x = rig.state()
    assert x.r_G[2] == pytest.approx(5.0, abs=1e-9)
    assert max(abs(v) for v in x.v_G) < 1e-9
    # motors off: falls and rests on the ground, never below
    rig.advance([0.0] * 4, 1.5)
    assert rig.landed and rig.state().r_G[2] == 0.0 and rig.state().v_G == (0.0, 0.0, 0.0)
    # more than hover lifts off
    rig.advance([15.0] * 4, 0.5)
    assert not rig.landed and rig.state().r_G[2] > 0.0


def test_default_force_disturbance_and_tilt_translation():
    rig = QuanserRig(AIRFRAME, params=BARE)
    rig.reset(r_G=(0.0, 0.0, 5.0), voltages=rig.hover_voltages())
    rig.advance(rig.hover_voltages(), 0.5)
    assert rig.Fd_G == pytest.approx((0.01 * math.sin(math.pi * 0.499),) * 3, rel=1e-9)
    # a held tilt accelerates along n_G: theta > 0 (nose down) tilts z_B towards +x_G (North)
    rig = QuanserRig(AIRFRAME, params=RigParams(glitch_rate_per_s=0.0), disturbance=NoDisturbance())
    q = quat_from_euler_zyx(0.0, 0.1, 0.0)
    n_x = 2.0 * (q[1] * q[3] + q[0] * q[2])
    assert n_x == pytest.approx(math.sin(0.1))
    rig.reset(r_G=(0.0, 0.0, 5.0), euler_rad=(0.0, 0.1, 0.0), voltages=rig.hover_voltages())
    rig.step(rig.hover_voltages())
    assert rig.state().v_G[0] / rig.dt_s == pytest.approx(9.81 * math.sin(0.1), rel=1e-3)


def test_deterministic_for_seed():
    def run(seed):
        rig = QuanserRig(
            AIRFRAME, rng=np.random.default_rng(seed), params=RigParams(glitch_rate_per_s=50.0)
        )
        rig.reset(r_G=(0.0, 0.0, 1.0), euler_rad=(0.05, -0.03, 0.2))
        out = []
        for _ in range(200):
            rig.advance([14.0, 14.5, 14.2, 14.6], 0.002)
            out.append((rig.measurement().counts, rig.state()))
        return out

    a, b, c = run(3), run(3), run(4)
    assert a == b
    assert [m for m, _ in a] != [m for m, _ in c]
