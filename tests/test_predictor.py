"""The latency compensation's state predictor (mavctl.core.predictor) against the simulator's
plant (sim.plant.multirotor, which has the rotor inertia, the lag and the rate bound): a
state predicted over the link's delay through the commands then acting is the plant's."""

from __future__ import annotations

import math

import numpy as np
import pytest
from app_bench import QUAD

from mavctl.core.predictor import HISTORY_S, TAU_MAX_S, StatePredictor
from mavctl.core.so3 import attitude_matrix
from sim.plant.multirotor import Multirotor

PERIOD_S = 0.001


def _angle_deg(q_a, q_b) -> float:
    """The angle between two attitudes [deg]."""
    Da, Db = np.array(attitude_matrix(q_a)), np.array(attitude_matrix(q_b))
    c = (np.trace(Da @ Db.T) - 1.0) / 2.0
    return math.degrees(math.acos(min(1.0, max(-1.0, c))))


def _manoeuvre(tau_s: float):
    """The plant flown 0.3 s on commands that swing every rotor around hover (a roll and
    yaw manoeuvre), each command recorded as acting from its instant; returns the state at
    t0, the plant's true state tau_s later, and the predictor."""
    act = QUAD.actuator
    plant = Multirotor(QUAD, r_G=(0, 0, 2), at_hover=True)
    pred = StatePredictor(QUAD, PERIOD_S)
    f_hover = plant.hover_thrusts()
    pred.reset(f_hover)
    t0 = 0.2
    x0 = None
    for k in range(int(round((t0 + tau_s) / PERIOD_S))):
        t = k * PERIOD_S
        if x0 is None and t >= t0 - 1e-9:
            x0 = plant.state()
            pred.observe(x0.t_s)
        swing = 0.6 * math.sin(2 * math.pi * 8 * t)
        f = tuple(fh * (1 + swing * s) for fh, s in zip(f_hover, (1, -1, 1, -1), strict=True))
        f = (f[0] * (1 + 0.3 * swing),) + f[1:]
        pred.record(plant.t_s, f)
        plant.advance([act.command_for_thrust(fi) for fi in f], PERIOD_S)
    return x0, plant.state(), pred


@pytest.mark.parametrize("tau_ms", [5, 20, 40, 100])
def test_prediction_is_the_plant_over_the_delay(tau_ms):
    x0, truth, pred = _manoeuvre(tau_ms * 1e-3)
    xp = pred.predict(x0, tau_ms * 1e-3)
    # the sample itself, flown on as it is, is this far off:
    stale_w = np.linalg.norm(np.subtract(x0.Omega_B, truth.Omega_B))
    stale_q = _angle_deg(x0.q_GB, truth.q_GB)
    err_w = np.linalg.norm(np.subtract(xp.Omega_B, truth.Omega_B))
    err_q = _angle_deg(xp.q_GB, truth.q_GB)
    err_v = np.linalg.norm(np.subtract(xp.v_G, truth.v_G))
    stale_v = np.linalg.norm(np.subtract(x0.v_G, truth.v_G))
    assert stale_w > 0.05, stale_w  # a manoeuvre: the delay matters
    # 20x closer than the stale sample in rate, attitude and velocity (measured: 60-300x)
    assert err_w < 0.05 * stale_w, (err_w, stale_w)
    assert err_q < 0.05 * stale_q, (err_q, stale_q)
    assert err_v < 0.05 * stale_v, (err_v, stale_v)
    assert xp.t_s == x0.t_s  # only the physics moves on


def test_no_delay_or_no_command_is_no_prediction():
    x0, _, pred = _manoeuvre(0.01)
    assert pred.predict(x0, 0.0) == x0
    fresh = StatePredictor(QUAD, PERIOD_S)
    assert fresh.predict(x0, 0.01) == x0  # nothing commanded yet


def test_the_horizon_is_capped_and_the_history_bounded():
    x0, _, pred = _manoeuvre(0.12)
    assert pred.predict(x0, 0.12) == pred.predict(x0, TAU_MAX_S)
    for k in range(100_000):  # 100 s of commands at 1 kHz
        pred.record(1.0 + k * PERIOD_S, (1.0,) * 4)
    assert len(pred.history) <= HISTORY_S / PERIOD_S + 2
    assert pred.history.acting(1.0 + 99_999 * PERIOD_S - HISTORY_S - 0.01) is None
    assert pred.history.acting(1.0 + 99_999 * PERIOD_S) == (1.0,) * 4
