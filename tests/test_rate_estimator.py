"""RateEstimator: exactness on constant rates, delay and attenuation, quantisation, edge cases."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mavctl.core import so3
from mavctl.service.rate_estimator import RateEstimator

AXIS = (0.48, -0.6, 0.64)  # unit: 0.2304 + 0.36 + 0.4096 = 1


qmul = so3.quat_multiply


def qexp_axis(axis, angle):
    s = math.sin(0.5 * angle)
    return (math.cos(0.5 * angle), axis[0] * s, axis[1] * s, axis[2] * s)


def fit_sine(t, y, f_hz):
    """Least-squares y ~ c sin(wt) + d cos(wt) + e: (amplitude, phase lag [rad])."""
    w = 2.0 * math.pi * f_hz
    A = np.column_stack([np.sin(w * t), np.cos(w * t), np.ones_like(t)])
    c, d, _ = np.linalg.lstsq(A, y, rcond=None)[0]
    return math.hypot(c, d), math.atan2(-d, c)


def run_fixed_axis(est, T, duration, angle_of_t):
    """Feed q(t) = exp(AXIS angle(t) / 2) (exact); return times and the estimate along AXIS."""
    n = int(round(duration / T))
    t = np.arange(n + 1) * T
    out = np.empty(n + 1)
    q0 = so3.quat_from_euler123(0.3, -0.2, 1.0)
    for k, tk in enumerate(t):
        om = est.update(float(tk), qmul(q0, qexp_axis(AXIS, angle_of_t(float(tk)))))
        out[k] = so3.dot(om, AXIS)
    return t, out


def test_constant_rate_about_arbitrary_axis_is_exact_from_the_second_sample():
    T = 0.002
    omega = (1.3, -2.1, 0.7)
    mag = so3.norm(omega)
    axis = tuple(c / mag for c in omega)
    step = qexp_axis(axis, mag * T)  # exact integration of a constant body rate
    est = RateEstimator(T)
    q = so3.quat_from_euler123(0.4, 0.1, -2.0)
    assert est.update(0.0, q) == (0.0, 0.0, 0.0) and not est.ready
    worst = 0.0
    for k in range(1, 2000):  # 4 s, many full turns (mag = 2.6 rad/s)
        q = qmul(q, step)
        om = est.update(k * T, q)
        worst = max(worst, max(abs(a - b) for a, b in zip(om, omega, strict=True)))
    assert est.ready
    assert worst < 1e-6  # no start transient either: states primed at the second sample


def test_body_rate_sign_convention_matches_so3():
    # Positive rate about body z from level: the body x axis (row 0 of D) turns towards +y_G.
    T = 0.002
    est = RateEstimator(T)
    q = (1.0, 0.0, 0.0, 0.0)
    est.update(0.0, q)
    q = qmul(q, qexp_axis((0.0, 0.0, 1.0), 0.5 * T))
    om = est.update(T, q)
    assert so3.attitude_matrix(q)[0][1] > 0.0
    assert om[2] == pytest.approx(0.5, abs=1e-9) and abs(om[0]) < 1e-12


@pytest.mark.parametrize("T", [0.002, 0.001])
def test_1hz_sinusoid_amplitude_and_delay(T):
    est = RateEstimator(T)
    A, f = 2.0, 1.0
    w = 2.0 * math.pi * f
    t, y = run_fixed_axis(est, T, 6.0, lambda t: A / w * (1.0 - math.cos(w * t)))
    sel = t >= 1.0  # after the transient, five full periods
    amp, lag = fit_sine(t[sel], y[sel], f)
    delay = lag / w
    nominal = 2.0 * est.damping / (2.0 * math.pi * est.cutoff_hz)  # 9.55 ms
    assert amp / A == pytest.approx(1.0, rel=0.02)
    assert delay == pytest.approx(nominal, rel=0.15)
    # Sharper: the delay predicted with the Tustin warp and the half-sample of differencing.
    assert delay == pytest.approx(est.low_frequency_delay_s, rel=0.01)
    assert lag == pytest.approx(-np.angle(est.response(f)), rel=0.01)


@pytest.mark.parametrize("T", [0.002, 0.001])
def test_100hz_attenuation_matches_theory(T):
    est = RateEstimator(T)
    A, f = 2.0, 100.0
    w = 2.0 * math.pi * f
    t, y = run_fixed_axis(est, T, 2.0, lambda t: A / w * (1.0 - math.cos(w * t)))
    sel = t >= 1.0
    amp, _ = fit_sine(t[sel], y[sel], f)
    ratio = amp / A
    assert ratio == pytest.approx(abs(est.response(f)), rel=0.10)
    assert ratio == pytest.approx(abs(est.response(f)), rel=0.01)  # in fact much closer
    wc = 2.0 * math.pi * est.cutoff_hz
    analog = abs(wc * wc / ((1j * w) ** 2 + 2.0 * est.damping * wc * 1j * w + wc * wc))
    if T <= 0.001:  # at 1 kHz the digital filter is within 10 % of the analog one
        assert ratio == pytest.approx(analog, rel=0.10)
    assert ratio < 0.05


def test_quantised_euler_angles_give_bounded_noise():
    T = 0.002
    lsb = 2.0 * math.pi / 8192.0

    def quant(a):
        return round(a / lsb) * lsb

    clean, quantised = RateEstimator(T), RateEstimator(T)
    err = []
    for k in range(5001):  # 10 s of a moderate manoeuvre, yaw sweeping past +-pi
        t = k * T
        phi = 0.3 * math.sin(2.0 * math.pi * 0.5 * t)
        theta = 0.2 * math.sin(2.0 * math.pi * 0.3 * t + 1.0)
        psi = math.remainder(0.8 * t, 2.0 * math.pi)
        a = clean.update(t, so3.quat_from_euler123(phi, theta, psi))
        b = quantised.update(t, so3.quat_from_euler123(quant(phi), quant(theta), quant(psi)))
        if t >= 0.5:
            err.append([bi - ai for ai, bi in zip(a, b, strict=True)])
    e = np.array(err)
    rms = float(np.sqrt(np.mean(e**2)))
    peak = float(np.max(np.abs(e)))
    # Measured: 0.009 rad/s RMS (0.0085, 0.0082, 0.0105 per axis), 0.041 rad/s peak
    # (one count in one sample would be 0.38 rad/s raw).
    assert rms < 0.02
    assert peak < 0.08


def test_sign_flip_of_quaternion_produces_no_spike():
    T = 0.002
    omega = (0.0, 3.0, -1.0)
    mag = so3.norm(omega)
    step = qexp_axis(tuple(c / mag for c in omega), mag * T)
    a, b = RateEstimator(T), RateEstimator(T)
    q = so3.quat_from_euler123(0.1, 0.2, 3.1)
    for k in range(500):
        if k:
            q = qmul(q, step)
        flipped = tuple(-c for c in q) if k % 2 else q
        ra = a.update(k * T, q)
        rb = b.update(k * T, flipped)
        assert max(abs(x - y) for x, y in zip(ra, rb, strict=True)) < 1e-9
        if k:
            assert max(abs(x - y) for x, y in zip(rb, omega, strict=True)) < 1e-6


def test_repeated_or_backward_timestamp_keeps_the_estimate():
    T = 0.002
    step = qexp_axis(AXIS, 1.5 * T)
    ref, est = RateEstimator(T), RateEstimator(T)
    q = (1.0, 0.0, 0.0, 0.0)
    for k in range(50):
        if k:
            q = qmul(q, step)
        r = ref.update(k * T, q)
        e = est.update(k * T, q)
        if k == 20:
            last = e
            assert est.update(k * T, so3.quat_from_euler123(1.0, 0.0, 0.0)) == last  # dt = 0
            assert est.update(k * T - T, q) == last  # dt < 0
            assert est.estimate == last
        assert e == r


def test_irregular_timestamps_keep_a_constant_rate_exact():
    T = 0.002
    omega = (0.5, 0.25, -2.0)
    mag = so3.norm(omega)
    axis = tuple(c / mag for c in omega)
    est = RateEstimator(T)
    q, t = (1.0, 0.0, 0.0, 0.0), 0.0
    est.update(t, q)
    for k in range(300):
        dt = T * (0.5 + (k * 7 % 11) / 10.0)
        t += dt
        q = qmul(q, qexp_axis(axis, mag * dt))
        om = est.update(t, q)
        assert max(abs(x - y) for x, y in zip(om, omega, strict=True)) < 1e-6


def test_reset_forgets_and_parameters_are_checked():
    est = RateEstimator(0.002)
    est.update(0.0, (1.0, 0.0, 0.0, 0.0))
    est.update(0.002, qexp_axis(AXIS, 0.01))
    assert est.ready
    est.reset()
    assert not est.ready and est.estimate == (0.0, 0.0, 0.0)
    assert est.update(1.0, qexp_axis(AXIS, 0.3)) == (0.0, 0.0, 0.0)
    with pytest.raises(ValueError):
        RateEstimator(0.0)
    with pytest.raises(ValueError):
        RateEstimator(0.002, cutoff_hz=300.0)
    with pytest.raises(ValueError):
        RateEstimator(0.002, damping=0.0)
    assert RateEstimator(0.002).low_frequency_delay_s == pytest.approx(0.0105, abs=1e-4)
