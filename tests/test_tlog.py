"""The controller's .tlog survives the controller: a kill loses at most the last second.

A real `mavctl run --lockstep --tlog` flies a 2 m hover with `mavctl sim --lockstep`; this
test is the GCS. It notes when (its own clock) it first received each message from the
controller (keyed by the message's bytes), then kills the controller. The tlog must parse
with pymavlink's mavutil, every record whole, and:
- SIGKILL: every message the test received and the tlog lacks arrived within LOSS_BOUND_S
  of the last one, and the last record's own stamp is within LOSS_BOUND_S of that last
  receive. The writer flushes every 0.5 s (mavctl.link.tlog.FLUSH_PERIOD_S), the issue asks
  for at most 1 s, and SCHEDULING_MARGIN_S covers a loaded 2-core machine (the
  controller's last flush and the test's last receive are not simultaneous).
- SIGTERM: the tlog holds every message the test received.
The telemetry runs at --gcs-rate GCS_RATE_HZ, under 1 kB/s: a writer that waited for a
full 8 kB buffer (Python's default) would lose the whole flight here.
"""

from __future__ import annotations

import signal
import time

import pytest
from test_service import Gcs

from mavctl.autopilot.streams import STREAMS
from mavctl.experiments.demo import free_udp_port
from mavctl.link.dialect import mavlink, mavutil
from mavctl.link.tlog import TlogWriter

GCS_RATE_HZ = 1.0  # state streams to the GCS [Hz of vehicle time]
FLIGHT_WALL_S = 3.0  # fly at least this long after arming before the kill [s of wall time]
FLIGHT_VEHICLE_MS = 1000  # ... and this far in vehicle time [ms]
SCHEDULING_MARGIN_S = 0.5  # [s]
REQUIRED_S = 1.0  # the issue: a kill loses at most the last second [s]
LOSS_BOUND_S = REQUIRED_S + SCHEDULING_MARGIN_S  # at most this much missing in a real run [s]


def _read_tlog(path) -> tuple[list, int]:
    """Every message of a tlog (mavutil's reader) and how many BAD_DATA it met."""
    log = mavutil.mavlink_connection(str(path), dialect="common")
    msgs, bad = [], 0
    while (m := log.recv_match()) is not None:
        if m.get_type() == "BAD_DATA":
            bad += 1
        else:
            msgs.append(m)
    return msgs, bad


@pytest.mark.parametrize("sig", [signal.SIGKILL, signal.SIGTERM], ids=["SIGKILL", "SIGTERM"])
def test_a_killed_controller_leaves_a_tlog_missing_at_most_the_last_second(
    procs,  # noqa: F811
    tmp_path,
    sig,
):
    veh_port, gcs_port = free_udp_port(), free_udp_port()
    tlog = tmp_path / "ctl.tlog"
    procs.start("sim", ["sim", "--lockstep", "--endpoint", f"udpin:127.0.0.1:{veh_port}"])
    procs.start(
        "ctl",
        ["run", "--lockstep", "--vehicle", f"udpout:127.0.0.1:{veh_port}"]
        + ["--gcs", f"udpin:127.0.0.1:{gcs_port}", "--gcs-rate", f"{GCS_RATE_HZ:g}"]
        + ["--tlog", str(tlog)],
    )
    gcs = Gcs(gcs_port)
    seen: dict[bytes, float] = {}  # a controller message's bytes -> first received [s, epoch]

    def note(m) -> bool:
        seen.setdefault(bytes(m.get_msgbuf()), time.time())
        t_boot_ms = getattr(m, "time_boot_ms", 0)
        return time.monotonic() - armed_s >= FLIGHT_WALL_S and t_boot_ms >= FLIGHT_VEHICLE_MS

    try:
        assert gcs.recv(["LOCAL_POSITION_NED"], 20) is not None, procs.output("ctl")
        gcs.target(0.0, 0.0, -2.0)
        assert gcs.arm().result == mavlink.MAV_RESULT_ACCEPTED
        armed_s = time.monotonic()
        assert gcs.recv(list(STREAMS), 120, cond=note) is not None, "no flight"
        procs.kill("ctl", sig)
    finally:
        gcs.conn.close()
    last_seen_s = max(seen.values())

    msgs, bad = _read_tlog(tlog)
    assert bad == 0  # every record whole, even after SIGKILL
    types = {m.get_type() for m in msgs}
    assert {"COMMAND_LONG", "COMMAND_ACK", "LOCAL_POSITION_NED"} <= types  # both directions
    logged = {bytes(m.get_msgbuf()) for m in msgs}
    missing_s = sorted(t for b, t in seen.items() if b not in logged)
    if sig == signal.SIGTERM:
        assert missing_s == []  # closed on exit: everything the GCS saw is in the log
        return
    lost_s = last_seen_s - missing_s[0] if missing_s else 0.0
    assert lost_s <= LOSS_BOUND_S, f"{len(missing_s)} messages over {lost_s:.2f} s missing"
    lag_s = last_seen_s - msgs[-1]._timestamp  # the record's own stamp (controller's clock)
    assert lag_s <= LOSS_BOUND_S, f"last record {lag_s:.2f} s before the last message seen"


class _Conn:
    """What TlogWriter needs of a pymavlink connection: its encoder's send callback."""

    def __init__(self) -> None:
        self.mav = mavlink.MAVLink(None, 1, 1)
        self.mav.set_send_callback = lambda cb: setattr(self, "on_send", cb)


def test_the_writer_flushes_by_the_records_clock_and_on_close(tmp_path):
    """Records at 10 Hz of an injected clock: on disk, whole, within REQUIRED_S."""
    now = [1000.0]
    conn, path = _Conn(), tmp_path / "x.tlog"
    writer = TlogWriter(path, conn, lambda: now[0])
    hb = conn.mav.heartbeat_encode(
        mavlink.MAV_TYPE_QUADROTOR, mavlink.MAV_AUTOPILOT_GENERIC, 0, 0, 0
    )
    hb.pack(conn.mav)
    for k in range(50):  # 5 s of records
        now[0] = 1000.0 + 0.1 * k
        conn.on_send(hb)
        msgs, bad = _read_tlog(path)
        assert bad == 0
        assert now[0] - msgs[-1]._timestamp < REQUIRED_S  # nothing older waits in memory
    now[0] += REQUIRED_S
    writer.poll(now[0])  # a quiet link: written on a loop turn
    assert len(_read_tlog(path)[0]) == 50
    now[0] += REQUIRED_S
    conn.on_send(hb)  # written at once: the last write was REQUIRED_S ago
    now[0] += 0.1
    conn.on_send(hb)  # this one waits ...
    assert len(_read_tlog(path)[0]) == 51
    writer.close()  # ... and is written on exit
    msgs, _ = _read_tlog(path)
    assert len(msgs) == 52 and msgs[-1]._timestamp == pytest.approx(now[0], abs=1e-5)
