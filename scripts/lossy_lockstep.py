"""Lockstep speed over a lossy vehicle link (informational; the tests assert the traces).

Usage::

    PYTHONPATH=. python scripts/lossy_lockstep.py                 # 0, 5 and 20 % loss
    PYTHONPATH=. python scripts/lossy_lockstep.py --loss 0.05 --runs 3

Flies the lockstep flight of tests/test_service.py (seed 5, uniform disturbance, the target
(1, 1, 1) m, 8 s of vehicle time) with the two real processes, the vehicle link through the
seeded relay of tests/relay.py with the same loss in each direction, and prints per run the
speed (vehicle s / wall s, from the arming ACK to the sample at t = 8 s), the datagrams
the relay dropped, the simulator's state re-sends and both round trips (the simulator's,
state -> command; the controller's TIMESYNC), in ms.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import tempfile
import time
from collections.abc import Sequence
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "tests"))

from relay import Faults, UdpRelay  # noqa: E402
from test_service import Gcs, Procs  # noqa: E402

from mavctl.experiments.demo import free_udp_port  # noqa: E402
from mavctl.link.dialect import mavlink  # noqa: E402

T_END_S = 8.0  # vehicle time flown [s]


def fly(tmp: Path, loss: float, seed: int) -> dict:
    """One flight through the relay at `loss`; its figures."""
    procs = Procs(tmp)
    sim_port, gcs_port = free_udp_port(), free_udp_port()
    faults = Faults(loss=loss)
    sim_stats, ctl_stats = tmp / f"sim{loss}.json", tmp / f"ctl{loss}.json"
    with UdpRelay(sim_port, up=faults, down=faults, seed=seed) as relay:
        procs.start(
            "sim",
            ["sim", "--lockstep", "--endpoint", f"udpin:127.0.0.1:{sim_port}", "--seed", "5"]
            + ["--disturbance", "uniform", "--stats-json", str(sim_stats)],
        )
        procs.start(
            "ctl",
            ["run", "--lockstep", "--vehicle", f"udpout:127.0.0.1:{relay.port}"]
            + ["--gcs", f"udpin:127.0.0.1:{gcs_port}", "--stats-json", str(ctl_stats)],
        )
        gcs = Gcs(gcs_port)
        try:
            if gcs.recv(["LOCAL_POSITION_NED"], 30) is None:
                raise RuntimeError(procs.output("ctl"))
            gcs.target(1.0, 1.0, -1.0)
            ack = gcs.arm()
            assert ack is not None and ack.result == mavlink.MAV_RESULT_ACCEPTED
            wall0 = time.monotonic()
            end = gcs.recv(
                ["LOCAL_POSITION_NED"], 600, cond=lambda m: m.time_boot_ms >= T_END_S * 1e3
            )
            wall = time.monotonic() - wall0
        finally:
            gcs.conn.close()
            procs.kill("ctl", signal.SIGTERM)
            procs.kill("sim", signal.SIGTERM)
        dropped = relay.counts["up"].dropped + relay.counts["down"].dropped
    sim = json.loads(sim_stats.read_text())
    ctl = json.loads(ctl_stats.read_text())
    return {
        "loss": loss,
        "speed": end.time_boot_ms * 1e-3 / wall,
        "dropped": dropped,
        "state_resends": sim["counters"]["state_resends"],
        "sim_rtt_mean_ms": sim["rtt_ms"]["mean"],
        "ctl_rtt_mean_ms": ctl["vehicle_rtt_ms"]["mean"],
        "ctl_rtt_max_ms": ctl["vehicle_rtt_ms"]["max"],
        "errors": sim["errors"],
    }


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--loss", type=float, nargs="+", default=[0.0, 0.05, 0.20])
    parser.add_argument("--runs", type=int, default=1)
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as d:
        for loss in args.loss:
            for run in range(args.runs):
                r = fly(Path(d), loss, seed=run + 1)
                print(
                    f"loss {100 * r['loss']:4.1f} %: {r['speed']:.2f}x real time "
                    f"(vehicle s / wall s), {r['dropped']} datagrams dropped, "
                    f"{r['state_resends']} state re-sends, RTT sim {r['sim_rtt_mean_ms']:.2f} "
                    f"ms, TIMESYNC mean {r['ctl_rtt_mean_ms']:.2f} ms max "
                    f"{r['ctl_rtt_max_ms']:.2f} ms, sim errors {r['errors']}",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
