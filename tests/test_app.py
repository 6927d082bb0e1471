"""Failures of the controller app (mavctl.service.app) are heard: a controller step that keeps
failing ends the flight, a short one is held and flown through; the runner's GCS turn is
bounded. Flown in-process with the simulated vehicle in lockstep (tests/app_bench.py); the
failure is injected into the app's own FlightController (its CA2 allocator raises), not a
copy of the wiring.
"""

from __future__ import annotations

import logging
import math

import pytest
from app_bench import GAINS, HOME, QUAD, AppBench

from mavctl.experiments.demo import free_udp_port
from mavctl.link.dialect import mavlink, open_link
from mavctl.link.vehicle_link import ARMED_FLAG
from mavctl.service.app import COUNTERS, ERROR_COUNTERS, STEP_FAIL_S, ControllerApp
from mavctl.service.runner import GCS_MSGS_PER_TURN, ControllerService

A = mavlink


def _hovering(altitude_m: float = 2.0) -> AppBench:
    """Armed, took off to altitude_m and settled there (3 s)."""
    b = AppBench()
    for cmd, *p in (
        (A.MAV_CMD_COMPONENT_ARM_DISARM, 1),
        (A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME.alt_m + altitude_m),
    ):
        p = list(p) + [0.0] * (7 - len(p))
        replies = b.send(b.gcs.command_long_encode(1, 1, cmd, 0, *p))
        (ack,) = [m for m in replies if m.get_type() == "COMMAND_ACK"]
        assert ack.result == A.MAV_RESULT_ACCEPTED
    b.run(5.0)
    assert b.ap.armed and b.state.r_G[2] == pytest.approx(altitude_m, abs=0.1)
    assert b.errors() == {}
    return b


def _break_allocator(b: AppBench, monkeypatch, steps: int | None) -> list[float]:
    """CA2 of the app's FlightController raises for `steps` calls (None: for ever); returns
    the vehicle times [s] of the failed calls."""
    alloc = b.app.ctl.allocator
    real = alloc.allocate
    failed: list[float] = []

    def allocate(*args, **kwargs):
        if steps is None or len(failed) < steps:
            failed.append(b.vehicle.t_s)
            raise FloatingPointError("injected CA2 failure")
        return real(*args, **kwargs)

    monkeypatch.setattr(alloc, "allocate", allocate)
    return failed


def test_every_counter_is_declared_and_allocation_statuses_come_from_the_enum():
    from mavctl.core.allocator2 import AllocationStatus

    app = ControllerApp(QUAD, GAINS, "fntsmc", True, HOME)
    assert set(app.counters) == set(COUNTERS) and set(ERROR_COUNTERS) <= set(COUNTERS)
    assert {f"allocation_{s.value}" for s in AllocationStatus} <= set(app.counters)
    assert all(v == 0 for v in app.counters.values())


def test_a_persisting_step_failure_terminates_the_flight(monkeypatch, caplog):
    b = _hovering()
    held = b.commands[-1]
    n_before = len(b.commands)
    failed = _break_allocator(b, monkeypatch, None)
    with caplog.at_level(logging.ERROR, logger="mavctl.run"):
        b.run(0.3)
    # held for STEP_FAIL_S of vehicle time, then terminated: disarmed, rotors to 0
    period = b.app.period_s
    n_fail = round(STEP_FAIL_S / period) + 1  # the failing steps from t_first to t_first + 50 ms
    assert len(failed) == n_fail and failed[-1] - failed[0] == pytest.approx(STEP_FAIL_S)
    assert b.counters["bad_outputs"] == n_fail
    assert b.counters["step_failure_terminations"] == 1
    assert not b.ap.armed
    after = b.commands[n_before:]
    held_cmds = [c for c in after if c.time_usec < round(failed[-1] * 1e6)]
    assert len(held_cmds) == n_fail - 1 and all(
        c.controls == held.controls and c.mode & ARMED_FLAG for c in held_cmds
    )
    last = after[-1]
    assert not last.mode & ARMED_FLAG and all(c == 0.0 for c in last.controls)
    assert not b.vehicle.armed
    texts = {m.text: m.severity for m in b.of_type("STATUSTEXT")}
    assert texts["Controller step failed"] == A.MAV_SEVERITY_CRITICAL
    assert texts["Controller failing for 0.05 s: flight terminated"] == A.MAV_SEVERITY_EMERGENCY
    # rate-limited: one traceback for the whole failure, with the count of failed steps
    tracebacks = [r for r in caplog.records if r.exc_info]
    assert len(tracebacks) == 1 and "1 failed steps" in tracebacks[0].getMessage()


def test_a_short_step_failure_is_held_and_the_flight_goes_on(monkeypatch):
    b = _hovering()
    n_short = round(0.5 * STEP_FAIL_S / b.app.period_s)  # 25 ms of failures
    failed = _break_allocator(b, monkeypatch, n_short)
    b.run(3.0)
    assert len(failed) == n_short
    assert b.counters["bad_outputs"] == n_short
    assert b.counters["step_failure_terminations"] == 0
    assert b.ap.armed and b.vehicle.armed
    assert b.state.r_G[2] == pytest.approx(2.0, abs=0.1)  # still hovering
    assert "Controller step failed" in b.texts()
    assert not any("terminated" in t for t in b.texts())


def test_a_recovered_step_failure_starts_the_hold_again(monkeypatch):
    """A failing run ends with the first step that works again: a later failure starts a
    new STEP_FAIL_S (failures for 30 ms, recovered, 30 ms again: no termination)."""
    b = _hovering()
    n = round(0.6 * STEP_FAIL_S / b.app.period_s)
    _break_allocator(b, monkeypatch, n)
    b.run(0.5)
    monkeypatch.undo()
    _break_allocator(b, monkeypatch, n)
    b.run(0.5)
    assert b.counters["bad_outputs"] == 2 * n
    assert b.counters["step_failure_terminations"] == 0 and b.ap.armed


def test_the_gcs_turn_is_bounded_and_counted():
    gcs_port = free_udp_port()
    svc = ControllerService(
        QUAD,
        GAINS,
        "fntsmc",
        f"udpout:127.0.0.1:{free_udp_port()}",
        f"udpin:127.0.0.1:{gcs_port}",
        True,
        HOME,
    )
    client = open_link(f"udpout:127.0.0.1:{gcs_port}", 255, A.MAV_COMP_ID_MISSIONPLANNER)
    try:
        n = GCS_MSGS_PER_TURN + 20
        for _ in range(n):
            client.mav.heartbeat_send(A.MAV_TYPE_GCS, A.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        svc.serve_gcs()
        assert svc.counters["gcs_msgs"] == GCS_MSGS_PER_TURN
        assert svc.counters["gcs_drain_capped"] == 1
        svc.serve_gcs()  # the rest on the next turn
        assert svc.counters["gcs_msgs"] == n and svc.counters["gcs_drain_capped"] == 1
    finally:
        client.close()
        svc.close()
