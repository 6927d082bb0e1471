"""Restarts and reboots (mavctl.service.takeover): a (re)started controller sends no rotor
command before it knows whether the vehicle is armed and airborne, takes over a flying
vehicle (also one whose watchdog cut the rotors), and a rebooted vehicle is not spun up
without a new arm command.

Real processes on loopback (tests/test_service.py's `Procs` and `Gcs`), with a relay of our
own between the controller and the simulator that logs every HIL_ACTUATOR_CONTROLS the
vehicle receives (the simulator then never sees a new peer, so it greets no one: the
controller must ask); the physics from the simulator's --trace-csv. Then the decisions
through ControllerApp's entry points, in-process (tests/app_bench.py).
"""

from __future__ import annotations

import csv
import json
import math
import select
import signal
import socket
import threading
import time
from dataclasses import dataclass
from pathlib import Path

import pytest
from app_bench import HOME, QUAD, AppBench
from relay import pty_bridge
from test_service import Gcs, assert_no_errors

from mavctl.experiments.demo import free_udp_port
from mavctl.link.dialect import mavlink
from mavctl.link.vehicle_link import decode_rotor_commands
from mavctl.service.takeover import STATE_REQUEST_S, TAKEOVER_WAIT_S
from sim.service.vehicle import SimVehicle

A = mavlink
MAX_DROP_M = 0.5  # a restart mid-hover may cost at most this much height [m]


@dataclass(frozen=True)
class Sent:
    """A rotor command the vehicle received: when (monotonic [s]) and whether armed."""

    wall_s: float
    armed: bool


class CommandLog:
    """Parses the controller-to-vehicle byte stream and keeps every rotor command."""

    def __init__(self) -> None:
        self.commands: list[Sent] = []
        self._parser = mavlink.MAVLink(None)
        self._parser.robust_parsing = True
        self._lock = threading.Lock()

    def feed(self, data: bytes) -> None:
        msgs = self._parser.parse_buffer(data) or []
        for m in msgs:  # any kind (UDP: HIL_ACTUATOR_CONTROLS; serial: ACTUATOR_OUTPUT_STATUS)
            cmd = decode_rotor_commands(m, QUAD.nr)
            if cmd is not None:
                with self._lock:
                    self.commands.append(Sent(time.monotonic(), cmd.armed))

    def since(self, wall_s: float) -> list[Sent]:
        with self._lock:
            return [c for c in self.commands if c.wall_s >= wall_s]


class UdpRelay:
    """Controller (udpout to `port`) <-> simulator (udpin on sim_port), logging commands.

    follow: a datagram from a new controller address makes it the controller (a restarted
    one); otherwise the first stays until `switch()`, and others are dropped meanwhile."""

    def __init__(self, sim_port: int, follow: bool = True) -> None:
        self.log = CommandLog()
        self._follow = follow
        self._switch = False
        self.ctl_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.ctl_side.bind(("127.0.0.1", 0))
        self.port = self.ctl_side.getsockname()[1]
        self.sim_side = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sim_side.bind(("127.0.0.1", 0))
        self.sim = ("127.0.0.1", sim_port)
        self._ctl_addr = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        socks = [self.ctl_side, self.sim_side]
        while not self._stop.is_set():
            ready, _, _ = select.select(socks, [], [], 0.05)
            for s in ready:
                try:
                    data, addr = s.recvfrom(65536)
                    if s is self.ctl_side:
                        if addr != self._ctl_addr and self._ctl_addr is not None:
                            if not (self._follow or self._switch):
                                continue  # not (yet) the controller: dropped
                            self._switch = False
                        self._ctl_addr = addr  # a restarted controller has a new port
                        self.log.feed(data)
                        self.sim_side.sendto(data, self.sim)
                    elif self._ctl_addr is not None:
                        self.ctl_side.sendto(data, self._ctl_addr)
                except OSError:  # the peer is not there (killed): the datagram is lost
                    continue

    def switch(self) -> None:
        """The next new controller address becomes the controller."""
        self._switch = True

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2)
        self.ctl_side.close()
        self.sim_side.close()


@pytest.fixture
def logged_pty_pair():
    """Two serial devices wired together by a bridge that logs the controller's commands
    (the controller on the second device)."""
    log = CommandLog()
    with pty_bridge(log.feed) as names:
        yield names, log


def _heights(trace: Path) -> list[tuple[float, float]]:
    """(sim time [s], height r_G_z [m]) of every row of a --trace-csv."""
    with open(trace) as fh:
        rows = list(csv.reader(fh))[1:]
    return [(float(r[0]), float(r[3])) for r in rows if len(r) > 3]


def _hover(gcs: Gcs, altitude_m: float, timeout_s: float = 60.0):
    """Take off (OFFBOARD target) and wait until the vehicle holds altitude_m within 0.1 m."""
    gcs.target(0.0, 0.0, -altitude_m)
    assert gcs.arm().result == A.MAV_RESULT_ACCEPTED, gcs.texts
    there = gcs.recv(
        ["LOCAL_POSITION_NED"],
        timeout_s,
        cond=lambda m: abs(m.z + altitude_m) < 0.1 and abs(m.vz) < 0.1,
    )
    assert there is not None, gcs.texts
    gcs.recv(["STATUSTEXT"], 1.0, cond=lambda m: False)  # settle (the target streamed)
    return there


def _ctl_args(vehicle_url: str, gcs_port: int, tmp: Path, lockstep: bool) -> list[str]:
    args = ["run", "--vehicle", vehicle_url, "--gcs", f"udpin:127.0.0.1:{gcs_port}"]
    tmp.mkdir(exist_ok=True)
    args += ["--stats-json", str(tmp / "stats.json")]
    return args + (["--lockstep"] if lockstep else [])


def _restart_mid_hover(
    procs, tmp, sim_url, ctl_url, log: CommandLog, lockstep, relay=None, sim_extra=(), allowed=()
):
    """Hover at 2 m, SIGKILL the controller, start a new one; returns the commands the
    vehicle received after the kill, the heights after the kill and the new controller's
    log. relay (a UdpRelay, follow=False): the new controller is started beforehand, cut
    off by the relay until the kill, so that its start-up time (1-4 s on a loaded test
    machine, more than the vehicle's 0.5 s watchdog) does not count. `allowed`: error
    counters the kill may provoke in the new controller."""
    trace = tmp / "trace.csv"
    sim_args = ["sim", "--endpoint", sim_url, "--trace-csv", str(trace), *sim_extra]
    sim_args += ["--stats-json", str(tmp / "sim_stats.json")]
    procs.start("sim", sim_args + (["--lockstep"] if lockstep else []))
    ports = (free_udp_port(), free_udp_port()) if relay else (free_udp_port(),)
    procs.start("ctl", _ctl_args(ctl_url, ports[0], tmp, lockstep))
    new_args = _ctl_args(ctl_url, ports[-1], tmp / "new", lockstep)
    gcs = Gcs(ports[0])
    try:
        assert gcs.recv(["LOCAL_POSITION_NED"], 30) is not None, procs.output("ctl")
        hover = _hover(gcs, 2.0)
        if relay:  # up, asking the vehicle, unheard (the relay drops it)
            procs.start("new", new_args)
            gcs.recv(["STATUSTEXT"], 5.0, cond=lambda m: False)
        procs.kill("ctl")  # SIGKILL: no goodbye
        killed = time.monotonic()
        t_hover = hover.time_boot_ms / 1000
        gcs.conn.close()
        if relay:
            relay.switch()
        else:
            procs.start("new", new_args)
        gcs = Gcs(ports[-1])  # no target stream, no arming: the new controller decides
        armed = A.MAV_MODE_FLAG_SAFETY_ARMED
        held = gcs.recv(
            ["HEARTBEAT"], 30, cond=lambda h: h.get_srcSystem() == 1 and h.base_mode & armed
        )
        assert held is not None, procs.output("new")
        gcs.recv(["STATUSTEXT"], 4.0, cond=lambda m: False)  # fly on for 4 s
    finally:
        gcs.conn.close()
        procs.kill("new", signal.SIGTERM)  # before the vehicle: a serial writer can block
    procs.stop_all()
    texts = procs.output("new")  # the new controller's log: every STATUSTEXT it sent
    assert_no_errors(tmp / "new" / "stats.json", allowed)  # the new controller's (SIGTERM)
    after = [z for t, z in _heights(trace) if t > t_hover]
    sim_counters = json.loads((tmp / "sim_stats.json").read_text())["counters"]
    assert sim_counters["disarms"] == 0, sim_counters  # the vehicle never took a disarm
    return (log.since(killed) if log else None), after, texts


def _assert_taken_over(commands: list[Sent] | None, heights: list[float], texts: str):
    """commands: what the vehicle received after the kill (None: not logged, direct UDP;
    the simulator's `disarms` counter, checked by _restart_mid_hover, then says it)."""
    if commands is not None:
        assert commands, "the new controller sent no rotor command"
        disarmed = [c for c in commands if not c.armed]
        assert disarmed == [], f"{len(disarmed)} disarmed commands (of {len(commands)})"
    assert "Vehicle armed at start: holding" in texts, texts
    assert min(heights) > 2.0 - MAX_DROP_M, f"dropped to {min(heights):.2f} m"


@pytest.mark.parametrize("lockstep", [False, True], ids=["real-time", "lockstep"])
def test_controller_restarted_mid_hover_through_a_relay_never_disarms(procs, tmp_path, lockstep):
    sim_port = free_udp_port()
    relay = UdpRelay(sim_port, follow=False)
    try:
        commands, heights, texts = _restart_mid_hover(
            procs,
            tmp_path,
            f"udpin:127.0.0.1:{sim_port}",
            f"udpout:127.0.0.1:{relay.port}",
            relay.log,
            lockstep,
            relay=relay,
        )
    finally:
        relay.close()
    _assert_taken_over(commands, heights, texts)


@pytest.mark.parametrize("lockstep", [False, True], ids=["real-time", "lockstep"])
def test_controller_restarted_mid_hover_over_direct_udp_never_disarms(procs, tmp_path, lockstep):
    """The simulator (udpin) and the controller (udpout) with nothing between: the new
    controller, on a new port, is a new peer the simulator greets at once; still it must
    not command the rotors before it knows. It is started after the kill, so in real time
    the vehicle's watchdog is set to 5 s (start-up takes 1-4 s here); the simulator counts
    every disarmed command it takes while armed (`disarms`): none."""
    sim_port = free_udp_port()
    commands, heights, texts = _restart_mid_hover(
        procs,
        tmp_path,
        f"udpin:127.0.0.1:{sim_port}",
        f"udpout:127.0.0.1:{sim_port}",
        None,
        lockstep,
        sim_extra=() if lockstep else ("--command-timeout", "5"),
    )
    _assert_taken_over(commands, heights, texts)


@pytest.mark.parametrize("lockstep", [False, True], ids=["real-time", "lockstep"])
def test_controller_restarted_mid_hover_over_serial_never_disarms(
    logged_pty_pair, procs, tmp_path, lockstep
):
    """Over a pty pair the new controller opens the same device, so it cannot be started
    beforehand: in real time the vehicle's watchdog is set to 5 s, longer than the start-up
    (1-4 s here), during which the vehicle flies on its last command."""
    (dev_sim, dev_ctl), log = logged_pty_pair
    commands, heights, texts = _restart_mid_hover(
        procs,
        tmp_path,
        f"{dev_sim},921600",
        f"{dev_ctl},921600",
        log,
        lockstep,
        sim_extra=() if lockstep else ("--command-timeout", "5"),
        # the killed controller left a part of a frame unread in the pty: the new one
        # reads its tail as BAD_DATA
        allowed=("bad_msgs",),
    )
    _assert_taken_over(commands, heights, texts)


def test_restart_after_the_watchdog_cut_recovers_before_the_ground(procs, tmp_path):
    """Real time, hover at 10 m; SIGKILL the controller; 1 s later a new one is connected.
    The watchdog cut the rotors 0.5 s after the kill: the vehicle falls, its HEARTBEAT says
    disarmed, its EXTENDED_SYS_STATE in the air. The new controller takes it over, re-arms
    it and it stops before the ground. The new controller is started beforehand, cut off
    from the vehicle by the relay until then, so that the process start-up time (1-4 s on a
    loaded test machine) does not count: it comes up, as far as the vehicle can tell, 1 s
    after the kill."""
    sim_port = free_udp_port()
    relay = UdpRelay(sim_port, follow=False)
    trace = tmp_path / "trace.csv"
    sim_url = f"udpin:127.0.0.1:{sim_port}"
    procs.start("sim", ["sim", "--endpoint", sim_url, "--trace-csv", str(trace)])
    ports = free_udp_port(), free_udp_port()
    url = f"udpout:127.0.0.1:{relay.port}"
    procs.start("ctl", _ctl_args(url, ports[0], tmp_path, lockstep=False))
    gcs = Gcs(ports[0])
    try:
        assert gcs.recv(["LOCAL_POSITION_NED"], 30) is not None, procs.output("ctl")
        hover = _hover(gcs, 10.0)
        procs.start("new", _ctl_args(url, ports[1], tmp_path / "new", lockstep=False))
        # it comes up, asking the vehicle, unheard (the relay drops it)
        gcs.recv(["STATUSTEXT"], 5.0, cond=lambda m: False)
        procs.kill("ctl")
        gcs.conn.close()
        time.sleep(1.0)
        assert "rotors cut" in procs.output("sim")  # the watchdog cut them: falling
        relay.switch()
        gcs = Gcs(ports[1])
        gcs.recv(["STATUSTEXT"], 8.0, cond=lambda m: False)  # fly on for 8 s
    finally:
        gcs.conn.close()
        relay.close()
    procs.stop_all()
    log = procs.output("new")
    assert "Vehicle airborne, rotors cut: re-armed" in log, log
    assert_no_errors(tmp_path / "new" / "stats.json")
    after = [(t, z) for t, z in _heights(trace) if t > hover.time_boot_ms / 1000]
    lowest = min(z for _, z in after)
    assert lowest > 0.5, f"fell to {lowest:.2f} m"
    assert after[-1][1] > lowest + 0.2  # stopped the fall, not just slowed it


def test_a_rebooted_vehicle_is_not_spun_up_until_a_new_arm(procs, tmp_path):
    """Real time, hover at 2 m; kill the simulator and start a fresh one (a reboot) behind
    the same relay: the controller says "Vehicle rebooted: disarmed" and sends no armed
    command until a new arm; then the vehicle flies."""
    sim_port, gcs_port = free_udp_port(), free_udp_port()
    relay = UdpRelay(sim_port)
    fresh_trace = tmp_path / "fresh.csv"
    sim_args = ["sim", "--endpoint", f"udpin:127.0.0.1:{sim_port}"]
    procs.start("sim", sim_args)
    procs.start("ctl", _ctl_args(f"udpout:127.0.0.1:{relay.port}", gcs_port, tmp_path, False))
    gcs = Gcs(gcs_port)
    try:
        assert gcs.recv(["LOCAL_POSITION_NED"], 30) is not None, procs.output("ctl")
        _hover(gcs, 2.0)
        procs.kill("sim")
        assert gcs.recv(["STATUSTEXT"], 10, cond=lambda m: "link lost" in m.text) is not None
        # the commands already on their way when the link loss was told are not the
        # fresh vehicle's (its socket opens later still)
        gcs.recv(["STATUSTEXT"], 0.2, cond=lambda m: False)
        rebooted_at = time.monotonic()
        procs.start("sim", sim_args + ["--trace-csv", str(fresh_trace)])
        said = gcs.recv(["STATUSTEXT"], 30, cond=lambda m: m.text == "Vehicle rebooted: disarmed")
        assert said is not None, gcs.texts
        gcs.recv(["STATUSTEXT"], 2.0, cond=lambda m: False)  # 2 s more: nothing spins up
        unasked = [c for c in relay.log.since(rebooted_at) if c.armed]
        hb = gcs.recv(["HEARTBEAT"], 5, cond=lambda h: h.get_srcSystem() == 1)
        assert hb is not None and not hb.base_mode & A.MAV_MODE_FLAG_SAFETY_ARMED
        armed_at = time.monotonic()
        assert gcs.arm().result == A.MAV_RESULT_ACCEPTED, gcs.texts
        flew = gcs.recv(["LOCAL_POSITION_NED"], 30, cond=lambda m: m.z < -1.0)
        assert flew is not None, gcs.texts  # after the new arm it climbs to its target
    finally:
        gcs.conn.close()
        relay.close()
    procs.stop_all()
    assert unasked == [], f"{len(unasked)} armed commands to the rebooted vehicle before the arm"
    assert any(c.armed for c in relay.log.since(armed_at))
    assert_no_errors(tmp_path / "stats.json")


# --------------------------------------------------------------------------- in-process


def _requests(msgs: list) -> list[int]:
    """The message ids asked for by the REQUEST_MESSAGEs among msgs."""
    return [
        int(m.param1)
        for m in msgs
        if m.get_type() == "COMMAND_LONG" and m.command == A.MAV_CMD_REQUEST_MESSAGE
    ]


def test_app_asks_and_sends_no_rotor_command_before_it_knows():
    """A fresh app asks for HEARTBEAT (0) and EXTENDED_SYS_STATE (245) at most every
    STATE_REQUEST_S, answers no state before both arrived, then starts disarmed."""
    b = AppBench()  # the first state reached the app, its HEARTBEAT not yet answered
    assert _requests(b.app.vehicle_heartbeat(b.wall)) == []  # asked at t = 0 already
    assert _requests(b.app.vehicle_heartbeat(b.wall + STATE_REQUEST_S)) == [0, 245]
    assert b.commands == [] and not b.app.can_control
    b.run(0.5)
    assert b.commands and not any(decode_rotor_commands(m, QUAD.nr).armed for m in b.commands)
    assert _requests(b.app.vehicle_heartbeat(b.wall + 1.0)) == []  # known: no more asking
    assert "Vehicle state not reported: starting disarmed" not in b.texts()


def test_app_takes_over_an_airborne_disarmed_vehicle():
    """A vehicle in the air, disarmed (its watchdog cut the rotors): taken over armed, in
    Hold, with a STATUSTEXT; every command armed from the first."""
    b = AppBench(initial_altitude_m=5.0)
    b.run(3.0)
    assert b.commands and all(decode_rotor_commands(m, QUAD.nr).armed for m in b.commands)
    assert "Vehicle airborne, rotors cut: re-armed" in b.texts()
    assert b.ap.armed and b.state.r_G[2] == pytest.approx(5.0, abs=0.3)


def test_app_silent_vehicle_starts_disarmed_after_the_bound():
    """No HEARTBEAT nor EXTENDED_SYS_STATE: nothing sent for TAKEOVER_WAIT_S, then as
    before, disarmed, with a STATUSTEXT."""
    b = AppBench()
    real = b.vehicle.handle
    b.vehicle.handle = lambda m, now: [  # a vehicle that never tells its state
        r for r in real(m, now) if r.get_type() not in ("HEARTBEAT", "EXTENDED_SYS_STATE")
    ]
    b._from_vehicle = [m for m in b._from_vehicle if m.get_type() != "HEARTBEAT"]
    b.app._vehicle_armed = None  # the start's HEARTBEAT was already heard: forget it
    b.run(TAKEOVER_WAIT_S - 0.2)
    assert b.commands == []
    b.run(0.5)
    assert b.commands and not decode_rotor_commands(b.commands[0], QUAD.nr).armed
    assert "Vehicle state not reported: starting disarmed" in b.texts()


def test_app_disarms_for_a_rebooted_vehicle_and_needs_a_new_arm():
    """Armed, hovering; the vehicle reboots (a fresh SimVehicle: time back to 0, disarmed,
    landed): "Vehicle rebooted: disarmed", no armed command, the fresh vehicle's time does
    not run; after a new arm it flies. A vehicle whose time went back while still armed
    (reported armed) is flown on."""
    b = AppBench()
    arm = b.gcs.command_long_encode(1, 1, A.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0)
    takeoff = b.gcs.command_long_encode(
        1, 1, A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, math.nan, math.nan, math.nan, HOME.alt_m + 2
    )
    b.run(0.5)
    b.send(arm)
    b.send(takeoff)
    b.run(4.0)
    assert b.ap.armed and b.state.r_G[2] > 1.5
    b.vehicle = SimVehicle(QUAD, lockstep=True, home=HOME)  # the reboot
    b._from_vehicle = b.vehicle.start(b.wall) + b.vehicle.publish_rest(b.wall)
    n = len(b.commands)
    b.run(1.0)
    assert "Vehicle rebooted: disarmed" in b.texts() and not b.ap.armed
    assert not any(decode_rotor_commands(m, QUAD.nr).armed for m in b.commands[n:])
    assert not b.vehicle.running and b.counters["rotor_failures"] == 0
    b.send(arm)
    b.send(takeoff)
    b.run(4.0)
    assert b.vehicle.running and b.state.r_G[2] > 1.5
    assert b.errors() == {}
