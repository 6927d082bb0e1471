"""The vehicle link's byte rates (mavctl.link.bandwidth) against what pymavlink packs, and the
refusal of a serial line too slow for them, by `mavctl run` and `mavctl sim`."""

import re
import subprocess

import numpy as np
import pytest
from relay import pty_bridge
from test_service import ENV, PY, ROOT

from mavctl.link.bandwidth import byte_rate, serial_baud, serial_refusal
from mavctl.link.dialect import mavlink
from mavctl.link.vehicle_link import (
    COMMAND_ENCODERS,
    SERIAL,
    controller_flows,
    rotor_command_message,
    state_flows,
)
from mavctl.model.loader import load_airframe, load_gains, resolve_params_path
from sim.plant.disturbances import UniformDisturbance
from sim.service.streams import SERIAL_INTERVALS_US
from sim.service.vehicle import SimVehicle

QUAD = load_airframe(resolve_params_path("quad_x", "airframes"))
FLIGHT = load_gains(resolve_params_path("flight", "gains"))


def _packed_len(msg) -> int:
    """The bytes on the wire of one message, as a link packs it (MAVLink 2)."""
    return len(msg.pack(mavlink.MAVLink(None, 1, 1)))


# frames derived by hand from common.xml: 10 header + payload + 2 CRC; the payload's fields
# by size, MAVLink 2 trims its trailing zero bytes (extensions left zero)
HAND_FRAMES = {
    "ATTITUDE_QUATERNION": 12 + 4 + 7 * 4,  # repr_offset_q (an extension) all zero: trimmed
    "LOCAL_POSITION_NED": 12 + 4 + 6 * 4,
    "HIL_ACTUATOR_CONTROLS": 12 + 8 + 8 + 16 * 4 + 1,  # mode (non-zero) last: nothing trimmed
}


@pytest.mark.parametrize("nr", [4, 6, 8])
@pytest.mark.parametrize("kind", sorted(COMMAND_ENCODERS))
def test_command_frames_are_the_packed_lengths(kind, nr):
    """Commands with random controls in (0, 1], armed and not, lockstep and not: each packs
    to the frame controller_flows counts (ACTUATOR_OUTPUT_STATUS: 12 + 8 + 4 + 4 nr, the
    unused outputs trimmed)."""
    rng = np.random.default_rng(nr)
    enc = mavlink.MAVLink(None, 1, 1)
    (flow, *_) = controller_flows(nr, 1000.0, kind)
    want = 12 + 8 + 4 + 4 * nr if kind == "ACTUATOR_OUTPUT_STATUS" else HAND_FRAMES[kind]
    assert flow.frame_bytes == want
    for k in range(50):
        controls = tuple(rng.uniform(1e-3, 1.0, nr))
        msg = rotor_command_message(enc, 1000 * k, controls, True, k % 2 == 0, kind)
        assert _packed_len(msg) == flow.frame_bytes
    # disarmed (rotors stopped) commands are smaller, never larger
    stopped = rotor_command_message(enc, 1000, (0.0,) * nr, False, True, kind)
    assert _packed_len(stopped) <= flow.frame_bytes


def test_state_byte_rate_is_what_the_simulator_sends_in_one_second():
    """A simulator with the serial profile, hovering in lockstep for 1 s of vehicle time (a
    random disturbance, so no field is exactly zero): every state message it sends, packed
    and counted, is byte_rate(state_flows(1000, 100)): 1000 ATTITUDE_QUATERNION, 100
    LOCAL_POSITION_NED."""
    v = SimVehicle(
        QUAD,
        lockstep=True,
        disturbance=UniformDisturbance(0.5, 0.05, np.random.default_rng(0), hold_s=1e-3),
        initial_altitude_m=2.0,
        position_rate_hz=SERIAL.position_rate_hz,
        stream_intervals_us=SERIAL_INTERVALS_US,
    )
    v.defer_rest = True  # a step returns the state only
    enc = mavlink.MAVLink(None, 1, 1)
    f_hover = QUAD.mass_kg * QUAD.gravity_m_s2 / QUAD.nr
    hover = (QUAD.actuator.control_for_thrust(f_hover),) * QUAD.nr
    kinds: dict[str, int] = {}
    sent = 0
    out = v.start(0.0)
    for _ in range(1000):
        state = [m for m in out if m.get_type() in HAND_FRAMES]
        for m in state:
            kinds[m.get_type()] = kinds.get(m.get_type(), 0) + 1
            sent += _packed_len(m)
        out = v.handle(rotor_command_message(enc, v.t_us, hover, True, True, SERIAL.command), 0.0)
    assert kinds == {"ATTITUDE_QUATERNION": 1000, "LOCAL_POSITION_NED": 100}
    flows = state_flows(1000.0, SERIAL.position_rate_hz)
    assert {f.name: f.frame_bytes for f in flows} == {
        k: HAND_FRAMES[k] for k in ("ATTITUDE_QUATERNION", "LOCAL_POSITION_NED")
    }
    assert sent == byte_rate(flows) == 44 * 1000 + 40 * 100


def test_serial_baud_and_refusal():
    assert serial_baud("/dev/ttyUSB0,921600") == 921600
    assert serial_baud("udpin:127.0.0.1:14660") is None
    assert serial_baud("tcp:127.0.0.1:5760") is None
    assert serial_refusal("/dev/ttyUSB0,921600", 69_120.0) is None  # 75 % of the line
    assert serial_refusal("udpout:127.0.0.1:14660", 1e9) is None  # not serial: no limit
    assert serial_refusal("/dev/ttyUSB0,115200", 61_000.0) == (
        "vehicle link needs 61.0 kB/s out (at least 610000 baud with 8N1); "
        "/dev/ttyUSB0 at 115200 carries 11.5 kB/s"
    )


REFUSAL = re.compile(
    r"vehicle link needs (?P<kBs>[\d.]+) kB/s out \(at least (?P<baud>\d+) baud with 8N1\); "
    r"(?P<dev>\S+) at 115200 carries 11\.5 kB/s"
)


def _refused(args: list[str]) -> re.Match:
    """Run `mavctl ARGS` (bounded in time): it must exit 2 with the one-line refusal."""
    p = subprocess.run(PY + args, capture_output=True, text=True, env=ENV, cwd=ROOT, timeout=60)
    assert p.returncode == 2, (p.returncode, p.stdout, p.stderr)
    lines = p.stderr.strip().splitlines()
    assert len(lines) == 1, p.stderr
    found = REFUSAL.search(lines[0])
    assert found is not None, lines[0]
    return found


def test_run_and_sim_refuse_a_115200_baud_line():
    """At 115200 baud (11.5 kB/s) both processes refuse to start, exit 2, and name the rate
    they need: the controller its rotor commands at 1 kHz (40.3 kB/s for a quad), the
    simulator its state and telemetry."""
    with pty_bridge(baud=115200) as (dev_sim, dev_ctl):
        ctl = _refused(["run", "--lockstep", "--vehicle", f"{dev_ctl},115200"])
        sim = _refused(["sim", "--lockstep", "--endpoint", f"{dev_sim},115200"])
    want = byte_rate(controller_flows(QUAD.nr, FLIGHT.attitude_rate_hz, SERIAL.command))
    assert ctl["dev"] == dev_ctl and float(ctl["kBs"]) == pytest.approx(want / 1e3, abs=0.05)
    assert int(ctl["baud"]) == pytest.approx(want * 10, abs=1)
    assert sim["dev"] == dev_sim and float(sim["kBs"]) > 44.0  # at least the attitude, 1 kHz


def test_a_resent_state_between_position_samples_carries_the_last_position():
    """Serial profile, lockstep: at t = 3 ms (no position due) a re-sent state is the
    LOCAL_POSITION_NED of t = 0 again, unchanged, then the attitude of t = 3 ms; a
    controller that starts then (no position yet) assembles the state at 3 ms from it."""
    from mavctl.link.vehicle_link import StateAssembler

    v = SimVehicle(
        QUAD,
        lockstep=True,
        position_rate_hz=SERIAL.position_rate_hz,
        stream_intervals_us=SERIAL_INTERVALS_US,
    )
    v.defer_rest = True
    enc = mavlink.MAVLink(None, 1, 1)
    first = v.start(0.0)
    assert [m.get_type() for m in first][:2] == ["LOCAL_POSITION_NED", "ATTITUDE_QUATERNION"]
    out = first
    for _ in range(3):
        out = v.handle(
            rotor_command_message(enc, v.t_us, (0.5,) * 4, True, True, SERIAL.command), 0.0
        )
    assert [m.get_type() for m in out] == ["ATTITUDE_QUATERNION"]  # t = 3 ms: attitude only
    resent = [m for m in v.idle(1.0) if m.get_type() != "HEARTBEAT"]
    assert [(m.get_type(), m.time_boot_ms) for m in resent] == [
        ("LOCAL_POSITION_NED", 0),
        ("ATTITUDE_QUATERNION", 3),
    ]
    assert resent[0].z == first[0].z
    new = StateAssembler(hold_position=True)
    states = [new.feed(m) for m in resent]
    assert states[0] is None and states[1].t_s == pytest.approx(0.003)
