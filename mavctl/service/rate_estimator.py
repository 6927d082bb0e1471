"""Body-rate estimate from sampled attitude alone: differentiate, then a 2nd-order low-pass.

The paper's HIL rig (Quanser 3-DOF Hover) has encoders on the three angles and no rate
sensor. Quanser's lab controllers (500 Hz) obtain the rates by differentiating the encoder
angles through a second-order low-pass filter with cut-off wc = 2 pi 20 rad/s and damping
zeta = 0.6. This module does the same on the attitude quaternion, so the result is the body
rate Omega_B [rad/s] (body FLU, mavctl.core.state) that the attitude law expects, for any
attitude (no Euler-rate kinematics, no gimbal-lock singularity).

Method, per sample k (t_k, q_k = q_GB at t_k; quaternions scalar first, mavctl.core.so3):

1. Relative rotation since the previous sample, in the body frame:

       dq = q_{k-1}^* (x) q_k,

   because the kinematics are qdot = 1/2 q (x) (0, Omega_B). If dq0 < 0, dq -> -dq (the
   short way round): q and -q are the same attitude, so a sign flip of the input (e.g. a
   source that keeps q0 >= 0, like so3.quat_from_attitude_matrix) never produces a spike.
   The rotation between two samples must stay below pi (|Omega| < pi / dt: 1571 rad/s at
   500 Hz).

2. Raw rate, the mean body rate over the interval (exact for a constant rate):

       Omega_raw = 2 log(dq) / dt,   log(dq) = atan2(|v|, dq0) v / |v|,  v = vec(dq),

   with dt = t_k - t_{k-1} the actual interval. For a rate about a fixed axis this is the
   backward difference of the angle; its response is e^{-j w T/2} sinc(w T/2): half a
   sample of delay and, at 1 Hz, no measurable loss of amplitude.

3. Per axis, the low-pass H(s) = wc^2 / (s^2 + 2 zeta wc s + wc^2), discretised with the
   bilinear (Tustin) transform prewarped at wc, s = K (z - 1)/(z + 1), K = wc / tan(wc T/2),
   so that the digital filter's response at wc is exactly the analog one (gain 1/(2 zeta),
   phase -90 deg) despite the frequency warping. With c = wc^2:

       a0 = K^2 + 2 zeta wc K + c,  a1 = 2 (c - K^2),  a2 = K^2 - 2 zeta wc K + c,
       y_k = (c (u_k + 2 u_{k-1} + u_{k-2}) - a1 y_{k-1} - a2 y_{k-2}) / a0,

   run in transposed direct form II. DC gain is exactly 1. The digital response is
   H_d(e^{j w T}) = H(j K tan(w T/2)) (see `filter_response`).

   The filter's states are set to the steady state of the first raw rate (at the second
   sample), so a constant rate passes with no start transient from the second sample on.
   The coefficients use the nominal period T: timestamp jitter rescales the filter's time
   constant slightly, while the raw rate always uses the actual dt, so a constant rate
   stays exact. dt <= 0 (a repeated or out-of-order timestamp) -> the sample is ignored
   and the last estimate is returned.

Phase lag / group delay at low frequency: for H(s), phase(w) = -atan(2 zeta w wc /
(wc^2 - w^2)) ~ -(2 zeta / wc) w, i.e. a delay of 2 zeta / wc = 9.55 ms at 20 Hz, 0.6 (the
amplitude stays within 0.1 % of 1 up to a few Hz). The prewarped Tustin filter scales this
by (wc T/2) / tan(wc T/2) (9.50 ms at 500 Hz) and the differencing adds T/2 (1 ms at
500 Hz), so the whole estimator lags the true rate by about 10.5 ms at 500 Hz, 10.0 ms at
1 kHz (`low_frequency_delay_s`). Attenuation: -3 dB at 1.15 wc (23 Hz), then ~1/r^2 (r = w / wc); at
100 Hz the estimator passes 0.0285 at 500 Hz sampling, 0.0372 at 1 kHz (analog filter 0.0404:
the Tustin warp compresses the band above wc).

When to use it: a rig or vehicle with attitude (encoders, a mocap system, an attitude
estimate) but no gyroscope, or as a consistency check of a gyro. The ~10 ms delay is phase
lost in the rate loop (about 7 deg at a 2 Hz crossover, 22 deg at 6 Hz): lower the rate
gains or the bandwidth accordingly; a gyro should be preferred whenever there is one.
Quantised angles give a bounded noise (8192 counts/rev at 500 Hz: about 0.009 rad/s RMS,
0.04 rad/s peak; see tests/test_rate_estimator.py).

Pure: no clock, no I/O; plain floats on the hot path (about 1 us per update in CPython).
"""

from __future__ import annotations

import cmath
import math

from mavctl.core.config import Airframe, RateSource
from mavctl.model.loader import ParamsError

Vec3 = tuple[float, float, float]
Quat = tuple[float, float, float, float]

_ZERO: Vec3 = (0.0, 0.0, 0.0)


class RateEstimator:
    """Omega_B [rad/s] from successive (t_s, q_GB): relative-rotation difference + 2nd-order LP.

    sample_period_s: nominal period T [s] the filter is designed for; cutoff_hz: wc / 2 pi;
    damping: zeta. `update` returns the estimate (zeros until two samples exist).
    """

    def __init__(self, sample_period_s: float, cutoff_hz: float = 20.0, damping: float = 0.6):
        if not sample_period_s > 0.0:
            raise ValueError("sample_period_s must be > 0")
        if not 0.0 < cutoff_hz < 0.5 / sample_period_s:
            raise ValueError("cutoff_hz must be in (0, Nyquist)")
        if not damping > 0.0:
            raise ValueError("damping must be > 0")
        self.sample_period_s = float(sample_period_s)
        self.cutoff_hz = float(cutoff_hz)
        self.damping = float(damping)
        wc = 2.0 * math.pi * self.cutoff_hz
        self._wc = wc
        self._K = wc / math.tan(0.5 * wc * self.sample_period_s)
        K, c, z = self._K, wc * wc, self.damping
        a0 = K * K + 2.0 * z * wc * K + c
        self._b0 = c / a0
        self._b1 = 2.0 * c / a0
        self._b2 = c / a0
        self._a1 = 2.0 * (c - K * K) / a0
        self._a2 = (K * K - 2.0 * z * wc * K + c) / a0
        self.reset()

    def reset(self) -> None:
        """Forget the samples and the filter states; the next update starts afresh."""
        self._t_prev: float | None = None
        self._q_prev: Quat = (1.0, 0.0, 0.0, 0.0)
        self._s1: list[float] = [0.0, 0.0, 0.0]
        self._s2: list[float] = [0.0, 0.0, 0.0]
        self._primed = False
        self._est: Vec3 = _ZERO

    @property
    def estimate(self) -> Vec3:
        """The last estimate (zeros until two samples exist)."""
        return self._est

    @property
    def ready(self) -> bool:
        """True once two samples have given an estimate."""
        return self._primed

    @property
    def low_frequency_delay_s(self) -> float:
        """Delay of the whole estimator at low frequency [s]: the filter's + T/2."""
        half = 0.5 * self._wc * self.sample_period_s
        filt = 2.0 * self.damping / self._wc * half / math.tan(half)
        return filt + 0.5 * self.sample_period_s

    def filter_response(self, freq_hz: float) -> complex:
        """Response of the digital low-pass alone at freq_hz: H(j K tan(w T/2))."""
        w = 2.0 * math.pi * freq_hz
        s = 1j * self._K * math.tan(0.5 * w * self.sample_period_s)
        wc = self._wc
        return wc * wc / (s * s + 2.0 * self.damping * wc * s + wc * wc)

    def response(self, freq_hz: float) -> complex:
        """Response of the whole estimator (differencing x low-pass), rate in -> estimate out."""
        x = 0.5 * 2.0 * math.pi * freq_hz * self.sample_period_s
        diff = cmath.exp(-1j * x) * (math.sin(x) / x if x else 1.0)
        return diff * self.filter_response(freq_hz)

    def update(self, t_s: float, q_GB: Quat) -> Vec3:
        """Feed the attitude q_GB sampled at t_s [s]; return the body-rate estimate [rad/s]."""
        t_prev = self._t_prev
        if t_prev is None:
            self._t_prev = t_s
            self._q_prev = q_GB
            return self._est
        dt = t_s - t_prev
        if not dt > 0.0:
            return self._est
        p0, p1, p2, p3 = self._q_prev
        q0, q1, q2, q3 = q_GB
        self._t_prev = t_s
        self._q_prev = q_GB
        # dq = q_prev^* (x) q
        w = p0 * q0 + p1 * q1 + p2 * q2 + p3 * q3
        x = p0 * q1 - q0 * p1 - (p2 * q3 - p3 * q2)
        y = p0 * q2 - q0 * p2 - (p3 * q1 - p1 * q3)
        z = p0 * q3 - q0 * p3 - (p1 * q2 - p2 * q1)
        if w < 0.0:
            w, x, y, z = -w, -x, -y, -z
        n = math.sqrt(x * x + y * y + z * z)
        if n > 1e-9:
            f = 2.0 * math.atan2(n, w) / (n * dt)
        elif w > 0.0:
            f = 2.0 / (w * dt)  # atan2(n, w) / n -> 1 / w
        else:
            return self._est
        u0, u1, u2 = x * f, y * f, z * f
        s1, s2 = self._s1, self._s2
        b0, b1, b2, a1, a2 = self._b0, self._b1, self._b2, self._a1, self._a2
        if not self._primed:
            # Steady state of a constant input u with output u (DC gain 1).
            k2 = b2 - a2
            k1 = b1 - a1 + k2
            s1[0], s1[1], s1[2] = k1 * u0, k1 * u1, k1 * u2
            s2[0], s2[1], s2[2] = k2 * u0, k2 * u1, k2 * u2
            self._primed = True
        y0 = b0 * u0 + s1[0]
        y1 = b0 * u1 + s1[1]
        y2 = b0 * u2 + s1[2]
        s1[0] = b1 * u0 - a1 * y0 + s2[0]
        s1[1] = b1 * u1 - a1 * y1 + s2[1]
        s1[2] = b1 * u2 - a1 * y2 + s2[2]
        s2[0] = b2 * u0 - a2 * y0
        s2[1] = b2 * u1 - a2 * y1
        s2[2] = b2 * u2 - a2 * y2
        self._est = (y0, y1, y2)
        return self._est


def rate_estimator_for(airframe: Airframe, sample_period_s: float) -> RateEstimator:
    """The rate estimator the airframe file's ``[sensors]`` table asks for, at the control
    period sample_period_s [s].

    With ``rate_source = "attitude"`` (no rate sensor) it is used on every sample and its
    cut-off must lie below the Nyquist frequency of the control rate (ParamsError naming the
    setting otherwise). With ``"gyro"`` it only fills in samples whose rate is missing
    (NaN); there the cut-off is capped at a quarter of the control rate so that any loop
    rate works.
    """
    s = airframe.sensors
    nyquist_hz = 0.5 / sample_period_s
    cutoff = s.rate_filter_cutoff_hz
    if s.rate_source is RateSource.ATTITUDE and not cutoff < nyquist_hz:
        raise ParamsError(
            f"{airframe.source or airframe.name}: sensors.rate_filter_cutoff_hz = {cutoff:g} Hz "
            f"must be below half the attitude rate ({nyquist_hz:g} Hz)"
        )
    if s.rate_source is RateSource.GYRO:
        cutoff = min(cutoff, 0.5 * nyquist_hz)
    return RateEstimator(sample_period_s, cutoff, s.rate_filter_damping)
