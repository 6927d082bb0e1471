"""A link's round-trip time, measured continuously with bounded memory, and MAVLink TIMESYNC.

:class:`RoundTrip` is the estimator both sides use: the smoothed mean and mean deviation of
TCP (RFC 6298: SRTT with gain 1/8, RTTVAR with gain 1/4), the largest of the last ``window``
samples, the last one and the count. :meth:`RoundTrip.timeout` is RFC 6298's retransmission
timeout SRTT + 4 RTTVAR, clamped: what the lockstep simulator waits before it sends its
state again.

:class:`TimesyncClient` measures a peer's round trip with TIMESYNC as PX4 does: a request
carries tc1 = 0 and ts1 = our time [ns]; the peer answers with tc1 = its own time [ns]
(never 0) and ts1 echoed, so the round trip is our time at the answer minus ts1. Only an
answer to one of the last few requests counts, once (a duplicated or foreign answer is
ignored). All times are the caller's monotonic clock [s]: no clock is read here.
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

__all__ = ["TIMESYNC_PERIOD_S", "RoundTrip", "TimesyncClient"]

SRTT_GAIN = 1.0 / 8.0  # RFC 6298 alpha
RTTVAR_GAIN = 1.0 / 4.0  # RFC 6298 beta
RTO_DEVIATIONS = 4.0  # RFC 6298 K: the timeout is SRTT + K RTTVAR
WINDOW_SAMPLES = 64  # the max is taken over this many last samples
TIMESYNC_PERIOD_S = 0.1  # a TIMESYNC request this often [s]
PENDING_REQUESTS = 8  # answers are matched against this many last requests


class RoundTrip:
    """Round-trip estimator (RFC 6298) with a windowed max; memory bounded by ``window``."""

    def __init__(self, window: int = WINDOW_SAMPLES) -> None:
        self._recent: deque[float] = deque(maxlen=window)
        self.srtt_s = math.nan  # smoothed round trip [s]
        self.rttvar_s = math.nan  # smoothed mean deviation [s]
        self.last_s = math.nan
        self.samples = 0

    def add(self, rtt_s: float) -> None:
        """One measured round trip [s] (negative or non-finite: ignored)."""
        if not (math.isfinite(rtt_s) and rtt_s >= 0.0):
            return
        if self.samples == 0:
            self.srtt_s, self.rttvar_s = rtt_s, rtt_s / 2.0
        else:
            self.rttvar_s += RTTVAR_GAIN * (abs(self.srtt_s - rtt_s) - self.rttvar_s)
            self.srtt_s += SRTT_GAIN * (rtt_s - self.srtt_s)
        self.last_s = rtt_s
        self.samples += 1
        self._recent.append(rtt_s)

    @property
    def max_s(self) -> float:
        """The largest of the last ``window`` samples [s] (NaN before the first)."""
        return max(self._recent) if self._recent else math.nan

    def timeout(self, floor_s: float, ceiling_s: float) -> float:
        """SRTT + 4 RTTVAR clamped to [floor_s, ceiling_s] [s]; ceiling_s before a sample."""
        if self.samples == 0:
            return ceiling_s
        return min(ceiling_s, max(floor_s, self.srtt_s + RTO_DEVIATIONS * self.rttvar_s))

    def summary_ms(self) -> dict[str, float | int | None]:
        """mean (SRTT), mean deviation (RTTVAR), windowed max and last [ms], the count and
        the window; None before a sample."""

        def ms(x: float) -> float | None:
            return x * 1e3 if math.isfinite(x) else None

        return {
            "mean": ms(self.srtt_s),
            "deviation": ms(self.rttvar_s),
            "max": ms(self.max_s),
            "last": ms(self.last_s),
            "samples": self.samples,
            "window": self._recent.maxlen,
        }

    def format(self, what: str) -> str:
        """One line for a summary, e.g. 'vehicle link RTT: mean 0.31 ms, max ...'."""
        if self.samples == 0:
            return f"{what}: no sample"
        return (
            f"{what}: mean {self.srtt_s * 1e3:.2f} ms, max {self.max_s * 1e3:.2f} ms over the "
            f"last {len(self._recent)} of {self.samples} samples"
        )


@dataclass(frozen=True)
class TimesyncAnswer:
    """What :meth:`TimesyncClient.answer` makes of a received TIMESYNC."""

    rtt_s: float | None  # the round trip of one of our requests [s], else None
    reply_ts1: int | None  # a request from the peer: the ts1 to echo (answer tc1 = our ns)


class TimesyncClient:
    """TIMESYNC requests every ``period_s`` [s] and the round trip of their answers."""

    def __init__(self, period_s: float = TIMESYNC_PERIOD_S) -> None:
        self.period_s = period_s
        self.rtt = RoundTrip()
        self._pending: deque[int] = deque(maxlen=PENDING_REQUESTS)  # ts1 of our requests
        self._next_s = -math.inf

    @staticmethod
    def ns(now_s: float) -> int:
        """A time [s] as TIMESYNC's integer nanoseconds."""
        return int(round(now_s * 1e9))

    def request(self, now_s: float) -> int | None:
        """The ts1 [ns] of a request to send now, or None if none is due."""
        if now_s < self._next_s:
            return None
        self._next_s = now_s + self.period_s
        ts1 = self.ns(now_s)
        self._pending.append(ts1)
        return ts1

    def answer(self, tc1: int, ts1: int, now_s: float) -> TimesyncAnswer:
        """A received TIMESYNC at ``now_s`` [s]: an answer to a pending request adds its
        round trip (each request counts once); a request (tc1 == 0) is to be answered."""
        if tc1 == 0:
            return TimesyncAnswer(None, ts1)
        if ts1 not in self._pending:
            return TimesyncAnswer(None, None)
        self._pending.remove(ts1)
        rtt_s = now_s - ts1 * 1e-9
        self.rtt.add(rtt_s)
        return TimesyncAnswer(rtt_s, None)
