"""Rotor failure detection from commanded versus actual thrusts (issue 7).

A rotor whose actual thrust does not follow its command is declared failed. The actual
thrust comes from the vehicle's reported rotor outputs: ACTUATOR_OUTPUT_STATUS carries the
actual normalised outputs c_i in [0, 1] (c = u / u_max, u the rotor speed or voltage), so
f_actual_i = actuator.thrust_from_command(c_i u_max) (`thrust_from_output`).

The commanded thrust f_cmd_i [N] is what CA2 sent. A healthy rotor follows it through the
motor lag (13), so the detector compares the actual thrust with the *expected* one, the
command passed through a first-order lag of time constant Tw_s (the thrust of a SPEED rotor
is kf u^2, whose lag is not exactly first order; the residual of that is small against the
threshold). Residual r_i = |f_expected_i - f_actual_i| [N].

Rule: rotor i is declared failed when r_i > threshold_N on every sample for window_s [s].
The declared thrust is the mean actual thrust over that window (what CA2 should assume).
How long "for window_s" is comes from the samples' own times when `update` gets one (the
controller passes ACTUATOR_OUTPUT_STATUS.time_usec, vehicle time): the evidence is the
report time spanned by the faulty run plus the interval of its first report (at most the
interval of the run's second one), so a burst of queued reports with close timestamps adds
only the time it really spans, and a pause in the reports adds none; the motor lag of the
expected thrust uses the same intervals. Without times (a fixed-rate caller, the in-process
fault scenarios) every sample is `period_s` long.
Defaults (`DetectorSettings.for_airframe`): threshold_N = 0.2 f_max (0.86 N on quad_x,
0.57 N on hexa_x; a rotor stuck at 0 N near hover, f ~ 0.4 f_max, exceeds it by ~2x) and
window_s = 0.1 s (10 Tw): a single rotor stuck at 0 near hover is declared 0.1 s after its
residual first exceeds the threshold, i.e. within window_s + ~Tw of the failure. A rotor
that fails while it is commanded below threshold_N is only seen when its command rises
(the controller asks for more once the vehicle starts to tilt).
Declared rotors are not checked again (their command equals the declared thrust).

A cut is not a failure: a sample on which every rotor not declared is below threshold_N
(all near stopped, which no healthy flight commands: hover needs ~0.4 f_max each) while
at least one is faulty is the vehicle stopping them all at once (its watchdog, or a
disarm), not nr failures. It is no evidence: the runs start again, `cut` is True from
such a sample until one with a rotor above threshold_N, and `cuts` counts the episodes.
What to do about the cut (re-arm, recover) is the controller's (mavctl.service.app).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from mavctl.core.config import Actuator, Airframe


def thrust_from_output(actuator: Actuator, c: float) -> float:
    """Actual thrust [N] of a rotor whose normalised output (u / u_max) is c in [0, 1]."""
    c = 0.0 if not c > 0.0 else 1.0 if c > 1.0 else c
    return actuator.thrust_from_command(c * actuator.u_max)


@dataclass(frozen=True)
class DetectorSettings:
    """threshold_N [N]: residual above which a sample counts as faulty. window_s [s]: how
    long it must stay above. Tw_s [s]: lag of the expected thrust (the motor's, (13))."""

    threshold_N: float
    window_s: float = 0.1
    Tw_s: float = 0.01

    @staticmethod
    def for_airframe(airframe: Airframe) -> DetectorSettings:
        act = airframe.actuator
        return DetectorSettings(threshold_N=0.2 * act.f_max_N, window_s=0.1, Tw_s=act.Tw_s)


class RotorFailureDetector:
    """Per-rotor residual monitor. `update(f_cmd, f_actual, t_s)` once per sample: with the
    sample's time t_s [s] (any clock that goes up), or without it every period_s [s]."""

    def __init__(self, nr: int, settings: DetectorSettings, period_s: float | None = None) -> None:
        if not settings.threshold_N > 0.0 or not settings.window_s > 0.0:
            raise ValueError("detector threshold_N and window_s must be > 0")
        if period_s is not None and not period_s > 0.0:
            raise ValueError(f"detector period_s must be > 0 (got {period_s})")
        self.nr = nr
        self.settings = settings
        self.cuts = 0  # cut episodes seen (not reset by `reset`)
        self.period_s = period_s
        self._needed = max(1, round(settings.window_s / period_s)) if period_s else 0
        self.reset()

    def reset(self) -> None:
        self.expected: list[float] | None = None
        self._t_prev: float | None = None  # time of the previous sample [s]
        self._count = [0] * self.nr  # samples in the faulty run of rotor i
        self._sum = [0.0] * self.nr
        self._t_first = [0.0] * self.nr  # time of the run's first sample [s]
        self._lead = [0.0] * self.nr  # the first sample's interval, capped by the second's [s]
        self.declared: dict[int, float] = {}
        self.cut = False  # the rotors are all stopped by the vehicle (module docstring)

    def _interval(self, t_s: float | None) -> float | None:
        """The time the sample stands for [s]; None: a repeat of the previous one."""
        if t_s is None:
            if self.period_s is None:
                raise ValueError("update without a time needs the detector's period_s")
            return self.period_s
        prev, self._t_prev = self._t_prev, t_s
        if prev is None:
            return 0.0  # the first sample: no interval yet
        if t_s == prev:
            return None
        if t_s < prev:  # the clock went back (a restarted vehicle): start again
            declared = self.declared
            self.reset()
            self.declared, self._t_prev = declared, t_s
            return 0.0
        return t_s - prev

    @property
    def _live(self) -> list[int]:
        return [i for i in range(self.nr) if i not in self.declared]

    def _all_stopped(self, f_actual) -> bool:
        """Every rotor not declared below threshold_N [N] (NaN counts as not stopped)."""
        live = self._live
        return bool(live) and all(float(f_actual[i]) < self.settings.threshold_N for i in live)

    def _evidence(self, i: int, t_s: float | None) -> bool:
        """True once rotor i's faulty run spans window_s (module docstring)."""
        n = self._count[i]
        if t_s is None:
            return n >= self._needed
        return n >= 2 and (t_s - self._t_first[i]) + self._lead[i] >= self.settings.window_s - 1e-9

    def update(
        self, f_cmd: list[float] | tuple[float, ...], f_actual, t_s: float | None = None
    ) -> dict[int, float]:
        """Feed one sample: commanded and actual thrusts [N], the sample's time t_s [s]
        (None: period_s after the last). Returns the rotors declared failed at this sample,
        {index: mean actual thrust over the window [N]}."""
        dt = self._interval(t_s)
        if dt is None:
            return {}
        if self.expected is None:
            self.expected = [float(f) for f in f_actual]
        new: dict[int, float] = {}
        thr, Tw = self.settings.threshold_N, self.settings.Tw_s
        a = 1.0 - math.exp(-dt / Tw) if Tw > 0 else 1.0  # the lag (13) over this interval
        if self._all_stopped(f_actual):
            if not self.cut and any(abs(self.expected[i] - f_actual[i]) > thr for i in self._live):
                self.cut, self.cuts = True, self.cuts + 1
            if self.cut:
                declared, cuts = self.declared, self.cuts
                self.reset()  # no evidence; the rotors restart from what they do now
                self.declared, self.cuts, self.cut, self._t_prev = declared, cuts, True, t_s
                return {}
        self.cut = False
        for i in range(self.nr):
            fa = float(f_actual[i])
            e = self.expected[i]
            if i in self.declared or not math.isfinite(fa):
                continue
            if abs(e - fa) > thr:
                n = self._count[i] = self._count[i] + 1
                self._sum[i] += fa
                if t_s is not None and n == 1:
                    self._t_first[i], self._lead[i] = t_s, dt
                elif t_s is not None and n == 2:  # a pause before the run is no evidence
                    self._lead[i] = min(self._lead[i], dt)
                if self._evidence(i, t_s):
                    new[i] = self.declared[i] = self._sum[i] / n
            else:
                self._count[i], self._sum[i] = 0, 0.0
            fc = float(f_cmd[i])
            if math.isfinite(fc):
                self.expected[i] = e + a * (fc - e)  # first-order lag of the command (13)
        return new
