"""Link latency and stalls on the vehicle link, real time, real processes on loopback with
our relay (tests/relay.py) between the controller and the simulator.

- Latency: 0, 2, 5, 10 and 20 ms one-way with 5 ms jitter, each way (two flights side by
  side): the 2 m hover and a 5 m step north stay within the README's bounds
  (mavctl.core.predictor compensates the delay), and no rotor is declared failed (the
  detector compares each report with the command acting at its time). Beyond
  LATENCY_MAX_S: a warning, and Hold.
- Stalls: the controller stopped (SIGSTOP) 0.6 s or 1 s, or the link cut 0.7 s, at 10 m:
  the vehicle's watchdog cuts the rotors, the controller tells the cut from rotor failures,
  brakes the fall at full thrust once the rotors turn and flies back to 10 m.
"""

from __future__ import annotations

import csv
import functools
import json
import math
import signal
import threading
import time
from pathlib import Path

import pytest
from relay import Faults, UdpRelay
from test_restart import _heights, _hover
from test_service import Gcs, Procs, assert_no_errors, side_by_side

from mavctl.autopilot.px4_modes import Mode
from mavctl.experiments.demo import free_udp_port
from mavctl.model.loader import load_airframe
from mavctl.service.app import LATENCY_MAX_S as _LATENCY_MAX_S

LATENCY_MAX_S = _LATENCY_MAX_S["rotors"]
# the README's bounds for a flight on a delayed link ("Faults and bad input")
HOVER_RMS_M = 0.1  # the 2 m hover, position error RMS over 3 s
STEP_SETTLED_M = 0.1  # 6 s after a 5 m step north: within this of the target
STEP_HEIGHT_M = 1.0  # the height within this of the command during the step
# a stall: the fall once the rotors turn again is at most |v| BRAKE_REACTION_S (the rotors'
# spin-up from rest at the rate bound, 21 ms, and the loops' reaction: 0.09-0.15 s measured)
# plus BRAKE_RATIO times the ideal braking distance at full thrust
BRAKE_REACTION_S = 0.2
BRAKE_RATIO = 1.25
# ... plus the time to level the vehicle first: the stopped controller's last command flew
# open-loop until the watchdog's cut, so the vehicle comes back tilted (20 deg here, 54 deg
# once in CI) and CA2 puts roll/pitch before thrust; levelled at this rate at least
LEVEL_RATE_RAD_S = 3.0
AIRFRAMES = Path(__file__).resolve().parents[1] / "params" / "airframes"


class Flight:
    """The simulator (udpin) behind a relay, the controller (udpout to the relay), a GCS."""

    def __init__(self, procs: Procs, tmp, faults: Faults | None = None, sim_args=()) -> None:
        self.procs, self.tmp = procs, tmp
        sim_port = free_udp_port()
        self.relay = UdpRelay(sim_port, up=faults or Faults(), down=faults or Faults(), seed=7)
        self.trace = tmp / "trace.csv"
        sim_url = f"udpin:127.0.0.1:{sim_port}"
        sim = ["sim", "--endpoint", sim_url, "--trace-csv", str(self.trace), *sim_args]
        procs.start("sim", sim)
        gcs_port = free_udp_port()
        self.ctl = procs.start(
            "ctl",
            ["run", "--vehicle", f"udpout:127.0.0.1:{self.relay.port}"]
            + ["--gcs", f"udpin:127.0.0.1:{gcs_port}", "--stats-json", str(tmp / "stats.json")],
        )
        self.gcs = Gcs(gcs_port)
        self.rows: list[tuple[float, float, float, float]] = []  # t [s], NED x, y, z [m]

    def record(self, seconds: float) -> None:
        """Fly on for `seconds`, keeping every LOCAL_POSITION_NED."""

        def keep(m) -> bool:
            self.rows.append((m.time_boot_ms / 1e3, m.x, m.y, m.z))
            return False

        self.gcs.recv(["LOCAL_POSITION_NED"], seconds, cond=keep)

    def close(self) -> dict:
        """Stop everything; the controller's counters (no error counter set)."""
        self.gcs.conn.close()
        self.procs.kill("ctl", signal.SIGTERM)
        self.procs.kill("sim", signal.SIGTERM)
        self.relay.close()
        return assert_no_errors(self.tmp / "stats.json")


def _fly_delayed(tmp: Path, delay_ms: float) -> tuple[dict, dict, list, list[str], float]:
    """The 2 m hover for 3 s, then a 5 m step north flown for 8 s, through the relay at
    delay_ms one-way plus 0-5 ms jitter each way, with the simulator's seeded force and
    torque disturbance (--disturbance uniform) so that the prediction (which knows no
    disturbance) is not the plant exactly: (counters, stats, rows, texts, step time)."""
    tmp.mkdir()
    procs = Procs(tmp)
    faults = Faults(delay_s=delay_ms * 1e-3, jitter_s=0.005)
    try:
        flight = Flight(procs, tmp, faults, ("--disturbance", "uniform", "--seed", "3"))
        try:
            assert flight.gcs.recv(["LOCAL_POSITION_NED"], 30) is not None, procs.output("ctl")
            _hover(flight.gcs, 2.0)
            flight.record(3.0)
            t_step = flight.rows[-1][0]
            flight.gcs._target = (5.0, 0.0, -2.0)  # the stream moves 5 m north (OFFBOARD)
            flight.record(8.0)
        finally:
            counters = flight.close()
    finally:
        procs.stop_all()
    stats = json.loads((tmp / "stats.json").read_text())
    return counters, stats, flight.rows, flight.gcs.texts, t_step


# the README's sweep, 0-20 ms one-way, two flights side by side (CI time)
@pytest.mark.parametrize("delays_ms", [(0, 2), (5, 10), (20,)], ids=str)
def test_hover_and_step_within_bounds_on_a_delayed_link(tmp_path, delays_ms):
    jobs = {d: functools.partial(_fly_delayed, tmp_path / f"{d}ms", d) for d in delays_ms}
    for delay_ms, (counters, stats, rows, texts, t_step) in side_by_side(jobs, 120.0).items():
        assert stats["vehicle_rtt_ms"]["mean"] >= 2 * delay_ms, stats["vehicle_rtt_ms"]
        assert counters["rotor_failures"] == 0, texts
        assert not [t for t in texts if "failed" in t or "latency" in t], texts
        hover = [r for r in rows if r[0] <= t_step]
        rms = math.sqrt(sum(x * x + y * y + (z + 2) ** 2 for _, x, y, z in hover) / len(hover))
        assert rms < HOVER_RMS_M, f"{delay_ms} ms: hover RMS {rms:.3f} m"
        step = [r for r in rows if r[0] > t_step]
        settled = max(math.dist(r[1:], (5.0, 0.0, -2.0)) for r in step if r[0] > t_step + 6.0)
        assert settled < STEP_SETTLED_M, f"{delay_ms} ms: {settled:.3f} m off 6 s after the step"
        height = max(abs(z + 2.0) for *_, z in step)
        print(
            f"{delay_ms} ms one-way: RTT {stats['vehicle_rtt_ms']['mean']:.1f} ms, hover RMS "
            f"{rms:.3f} m, {settled:.3f} m off 6 s after the step, height {height:.2f} m"
        )
        assert height < STEP_HEIGHT_M, f"{delay_ms} ms: height {height:.2f} m off in the step"


def test_latency_beyond_the_maximum_is_warned_and_held(procs, tmp_path):
    """In a 2 m hover the link's delay grows to 1.5 LATENCY_MAX_S each way: STATUSTEXT
    WARNING, Hold (AUTO.LOITER: the 5 m step the GCS then streams is not flown into),
    no rotor declared failed; back to no delay, a NOTICE."""
    flight = Flight(procs, tmp_path)
    try:
        assert flight.gcs.recv(["LOCAL_POSITION_NED"], 30) is not None, procs.output("ctl")
        _hover(flight.gcs, 2.0)
        slow = Faults(delay_s=1.5 * LATENCY_MAX_S, jitter_s=0.005)
        flight.relay.up = flight.relay.down = slow
        warned = flight.gcs.recv(["STATUSTEXT"], 10, cond=lambda m: "latency" in m.text)
        assert warned is not None and warned.text.endswith("holding"), flight.gcs.texts
        held = flight.gcs.recv(
            ["HEARTBEAT"], 3, cond=lambda h: h.get_srcSystem() == 1 and h.custom_mode != 0
        )
        assert Mode.from_custom_mode(held.custom_mode) is Mode.AUTO_LOITER
        flight.relay.up = flight.relay.down = Faults()
        back = flight.gcs.recv(["STATUSTEXT"], 10, cond=lambda m: "back to" in m.text)
        assert back is not None, flight.gcs.texts
    finally:
        counters = flight.close()
    assert counters["latency_warnings"] == 1
    assert counters["rotor_failures"] == 0, flight.gcs.texts


def _interrupt(flight: Flight, kind: str, seconds: float) -> None:
    """SIGSTOP the controller, or cut the relay both ways, for `seconds`; the GCS goes on
    streaming its setpoint meanwhile (only the vehicle link is hit)."""
    if kind == "stop":
        flight.ctl.send_signal(signal.SIGSTOP)
        threading.Timer(seconds, flight.ctl.send_signal, (signal.SIGCONT,)).start()
    else:

        def restore() -> None:
            flight.relay.up = flight.relay.down = Faults()

        flight.relay.up = flight.relay.down = Faults(loss=1.0)
        threading.Timer(seconds, restore).start()


def _cut(trace: Path) -> tuple[float, float, float, float, float]:
    """From a --trace-csv: the vehicle's cut as it happened, whatever the machine's load
    made of the stall: (its duration [s], the height [m], the vertical velocity [m/s, z up]
    and the tilt [rad] when the rotors were back, the lowest height [m] after)."""
    with open(trace) as fh:
        head, *rows = list(csv.reader(fh))
    f = [i for i, name in enumerate(head) if name.startswith("f_")]
    t, z, vz, q1 = (head.index(k) for k in ("t_s", "r_G_z_m", "v_G_z_m_s", "q_GB_1"))
    rows = [[float(x) for x in r] for r in rows if len(r) == len(head)]
    up = next(i for i, r in enumerate(rows) if r[z] > 9.5)  # climbed to the 10 m hover
    cut = [i for i in range(up, len(rows)) if sum(rows[i][k] for k in f) < 0.5]
    assert cut, "the rotors were never cut"
    start, end = cut[0], cut[-1]
    qx, qy = rows[end][q1], rows[end][q1 + 1]
    tilt = math.acos(max(-1.0, min(1.0, 1.0 - 2.0 * (qx * qx + qy * qy))))  # z_B from z_G
    return (
        rows[end][t] - rows[start][t],
        rows[end][z],
        rows[end][vz],
        tilt,
        min(r[z] for r in rows[end:]),
    )


def _stall(tmp: Path, kind: str, seconds: float) -> tuple[dict, list[str], str]:
    """A 10 m hover, the stall, 8 s flown after it: (counters, GCS texts, the sim's log)."""
    tmp.mkdir()
    procs = Procs(tmp)
    try:
        flight = Flight(procs, tmp)
        try:
            assert flight.gcs.recv(["LOCAL_POSITION_NED"], 30) is not None, procs.output("ctl")
            _hover(flight.gcs, 10.0)
            _interrupt(flight, kind, seconds)
            t_hit = time.monotonic()
            flight.record(8.0)
            assert time.monotonic() - t_hit > seconds  # the fault was over before the end
        finally:
            counters = flight.close()
    finally:
        procs.stop_all()
    return counters, flight.gcs.texts, procs.output("sim")


# a 0.6 s and a 1 s stop side by side (about 0.1 s and 0.5 s of cut), and a 0.7 s link cut
@pytest.mark.parametrize("stalls", [(("stop", 0.6), ("stop", 1.0)), (("cut", 0.7),)], ids=str)
def test_a_stall_at_10_m_is_braked_at_full_thrust_and_flown_on(tmp_path, stalls):
    """How long the rotors stay cut is the machine's (the stall, plus how soon the stopped
    process runs again: 0.1-0.5 s here, longer on a loaded machine); how the vehicle is
    caught once they turn is the controller's. It must brake within |v| (BRAKE_REACTION_S
    + tilt / LEVEL_RATE_RAD_S) plus BRAKE_RATIO times the airframe's ideal distance
    v^2 / (2 (nr f_max / m - g)) at full thrust, and fly on back to 10 m."""
    jobs = {
        (kind, s): functools.partial(_stall, tmp_path / f"{kind}{s}", kind, s) for kind, s in stalls
    }
    frame = load_airframe(AIRFRAMES / "quad_x.toml")  # mavctl run's default airframe
    a_max = frame.nr * frame.actuator.f_max_N / frame.mass_kg - frame.gravity_m_s2
    for (kind, s), (counters, texts, sim_log) in side_by_side(jobs, 120.0).items():
        trace = tmp_path / f"{kind}{s}" / "trace.csv"
        assert "rotors cut" in sim_log  # the vehicle's watchdog did cut them
        assert counters["rotor_failures"] == 0, texts
        duration, z_back, vz_back, tilt, lowest = _cut(trace)
        ideal = vz_back**2 / (2 * a_max) if vz_back < 0 else 0.0
        braked = z_back - lowest
        reaction_s = BRAKE_REACTION_S + tilt / LEVEL_RATE_RAD_S
        print(
            f"{kind} {s} s: cut {duration:.2f} s, back at {z_back:.2f} m {vz_back:.2f} m/s "
            f"{math.degrees(tilt):.0f} deg, braked in {z_back - lowest:.2f} m (ideal "
            f"{ideal:.2f} m), lowest {lowest:.2f} m"
        )
        assert braked <= abs(vz_back) * reaction_s + BRAKE_RATIO * ideal, (
            f"{kind} {s} s: cut {duration:.2f} s, back at {z_back:.2f} m, {vz_back:.2f} m/s "
            f"and {math.degrees(tilt):.0f} deg of tilt: braked in {braked:.2f} m, the ideal "
            f"{ideal:.2f} m; {texts}"
        )
        # still flying at the end, back near 10 m: it overshoots on the climb back, by up
        # to 2.3 m seen (CI: 12.26 m at the end of the 1 s stop's window)
        last = _heights(trace)[-1][1]
        assert 9.0 < last < 13.0, f"{kind} {s} s: ended at {last:.2f} m; {texts}"
        if kind == "stop":  # the reports of the cut reached the controller: told as a cut
            assert counters["rotor_cuts"] == 1, texts
            assert any("not failed" in t for t in texts), texts
