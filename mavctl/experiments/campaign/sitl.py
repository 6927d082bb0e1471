"""The sitl-mission scenario: the demo's square flown through the two real MAVLink
processes (`mavctl sim`, `mavctl run`) on free loopback ports, with the run's law, gains
and disturbance bounds, and a one-way latency on the vehicle link.

Without latency the two run in lockstep (as `mavctl demo`: vehicle time as fast as the
processes go). A latency (latency_ms [ms], each direction) is a relay on 127.0.0.1
between the controller and the simulator (DelayRelay), every datagram forwarded
latency_ms of wall time after it arrived, in order; such a run flies in real time, since
in lockstep a wall-time delay only slows the clock (each step waits for the round trip)
instead of delaying the command in vehicle time. The plant's m, J and Tw are the airframe
file's here (the simulator loads the airframe by name): a SITL run's uncertainty is its
disturbance and its link.
"""

from __future__ import annotations

import contextlib
import heapq
import io
import select
import socket
import tempfile
import threading
import time
from pathlib import Path

import numpy as np

from mavctl.experiments.campaign.spec import RunSpec
from mavctl.experiments.demo import Demo

_SIDE_M, _ALT_M, _SPEED_M_S = 4.0, 2.0, 1.0  # the demo's square (mavctl demo's defaults)


class DelayRelay:
    """UDP on 127.0.0.1: datagrams to `port` go to target_port, and the replies back to
    their sender, each delay_s [s] late (wall time)."""

    def __init__(self, target_port: int, delay_s: float) -> None:
        self.delay_s = delay_s
        self._front = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._front.bind(("127.0.0.1", 0))
        self.port = self._front.getsockname()[1]
        self._back = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self._back.connect(("127.0.0.1", target_port))
        self._client: tuple[str, int] | None = None
        self._queue: list[tuple[float, int, bool, bytes]] = []  # (due, order, to_back, data)
        self._n = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        while not self._stop.is_set():
            wait = 0.01 if not self._queue else max(0.0, self._queue[0][0] - time.monotonic())
            ready, _, _ = select.select([self._front, self._back], [], [], min(wait, 0.01))
            now = time.monotonic()
            for sock in ready:
                with contextlib.suppress(OSError):
                    data, addr = sock.recvfrom(65536)
                    if sock is self._front:
                        self._client = addr
                    heapq.heappush(
                        self._queue, (now + self.delay_s, self._n, sock is self._front, data)
                    )
                    self._n += 1
            while self._queue and self._queue[0][0] <= time.monotonic():
                _, _, to_back, data = heapq.heappop(self._queue)
                with contextlib.suppress(OSError):
                    if to_back:
                        self._back.send(data)
                    elif self._client is not None:
                        self._front.sendto(data, self._client)

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._front.close()
        self._back.close()


def fly_sitl_mission(run: RunSpec, band_m: float):
    """Fly the run through the two processes; its Metrics (runs.Metrics)."""
    from mavctl.experiments.campaign.runs import norm_metrics
    from mavctl.experiments.demo import DemoError

    relays: list[DelayRelay] = []

    def via(sim_port: int) -> int:
        relay = DelayRelay(sim_port, run.latency_ms * 1e-3)
        relays.append(relay)
        return relay.port

    disturbance: tuple[str, ...] = ("--disturbance", "none")
    if run.rho_F_N or run.rho_T_Nm:
        disturbance = ("--disturbance", "uniform", "--rho-F", f"{run.rho_F_N!r}")
        disturbance += ("--rho-T", f"{run.rho_T_Nm!r}")
    with tempfile.TemporaryDirectory(prefix="mavctl-sitl-") as tmp:
        demo = Demo(
            Path(tmp), run.airframe, run.seed, _SIDE_M, _ALT_M, _SPEED_M_S, run.timeout_s,
            lockstep=run.latency_ms == 0,
            via=via if run.latency_ms > 0 else None,
            sim_args=disturbance,
            run_args=("--law", run.law, "--gains", run.gains, "--param-store", tmp),
        )  # fmt: skip
        try:
            with contextlib.redirect_stdout(io.StringIO()):
                summary = demo.run()
        except DemoError as exc:
            raise RuntimeError(f"sitl-mission: {exc}") from None
        finally:
            for relay in relays:
                relay.close()
    t = np.array([s[0] for s in demo.samples])
    e = np.array([np.linalg.norm(np.subtract(s[1], s[2])) for s in demo.samples])
    extra = {
        "max_corner_overshoot_m": summary["max_corner_overshoot_m"],
        "reached_at_s": summary["reached_at_s"],
    }
    return norm_metrics(t, e, band_m, peak_tilt_deg=summary["peak_tilt_deg"], extra=extra)
