"""Security of the GCS link (mavctl.link.security): MAVLink 2 signing and the --gcs-sysid filter.

In-process tests drive a real ControllerService (the runner: its GCS link with signing) over
loopback UDP sockets, one bounded GCS turn at a time (`serve_gcs`: the link's messages to the
ControllerApp, its replies back), so every rejection can be counted exactly; one test runs
`mavctl run` as processes for the command line. Every wait is bounded; no wall-clock
duration is asserted.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mavctl import cli
from mavctl.core.state import VehicleState
from mavctl.experiments.demo import free_udp_port
from mavctl.link.dialect import mavlink, open_link
from mavctl.link.geodesy import Home
from mavctl.link.security import (
    MAVLINK_EPOCH_UNIX_S,
    SIGNING_OFF_WARNING,
    CommandFilter,
    enable_signing,
    load_signing_key,
    parse_sysids,
    restrict_udpout_to_loopback,
    signing_timestamp,
)
from mavctl.model.loader import load_airframe, load_gains
from mavctl.service.runner import ControllerService

ROOT = Path(__file__).resolve().parent.parent
QUAD = load_airframe(ROOT / "params/airframes/quad_x.toml")
GAINS = load_gains(ROOT / "params/gains/flight.toml")
HOME = Home(-23.2123, -45.8739, 610.0)
KEY = hashlib.sha256(b"test key for mavctl").digest()
OTHER_KEY = hashlib.sha256(b"another key").digest()
GCS_COMP = mavlink.MAV_COMP_ID_MISSIONPLANNER
A = mavlink


# ---------------------------------------------------------------------- keys
def test_key_from_a_file_raw_hex_or_passphrase_and_from_the_environment(tmp_path):
    raw = bytes(range(200, 232))  # 32 bytes, not text
    (tmp_path / "raw.key").write_bytes(raw)
    assert load_signing_key(tmp_path / "raw.key", environ={}) == raw
    (tmp_path / "hex.key").write_text(raw.hex().upper() + "\n")
    assert load_signing_key(tmp_path / "hex.key", environ={}) == raw
    (tmp_path / "pass.key").write_text("correct horse battery\n")
    expected = hashlib.sha256(b"correct horse battery").digest()
    assert load_signing_key(tmp_path / "pass.key", environ={}) == expected
    try:  # the same key as MAVProxy's `signing setup correct horse battery`
        from MAVProxy.modules.mavproxy_signing import SigningModule
    except ImportError:
        pass
    else:
        assert SigningModule.passphrase_to_key(None, "correct horse battery") == expected
    env = {"MAVCTL_SIGNING_KEY": raw.hex()}
    assert load_signing_key(None, environ=env) == raw
    assert load_signing_key(None, environ={"MAVCTL_SIGNING_KEY": "a passphrase"}) == (
        hashlib.sha256(b"a passphrase").digest()
    )
    assert load_signing_key(tmp_path / "pass.key", environ=env) == expected  # file wins
    assert load_signing_key(None, environ={}) is None  # nothing configured: signing off


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "empty"),
        (b"  \n", "empty"),
        (b"short\n", "too short (5 characters"),
        (bytes(range(200, 231)), "exactly 32 bytes (got 31)"),
        (bytes(range(200, 233)), "exactly 32 bytes (got 33)"),
    ],
)
def test_a_bad_key_file_is_a_clear_error(tmp_path, content, message):
    path = tmp_path / "bad.key"
    path.write_bytes(content)
    with pytest.raises(ValueError, match="bad.key") as err:
        load_signing_key(path, environ={})
    assert message in str(err.value)


def test_a_missing_key_file_or_an_empty_variable_is_an_error(tmp_path):
    with pytest.raises(ValueError, match="cannot read the signing key"):
        load_signing_key(tmp_path / "nope.key", environ={})
    with pytest.raises(ValueError, match=r"\$MAVCTL_SIGNING_KEY: the signing key is empty"):
        load_signing_key(None, environ={"MAVCTL_SIGNING_KEY": ""})


def test_mavctl_run_refuses_a_bad_key_or_sysid(tmp_path, capsys, monkeypatch):
    monkeypatch.delenv("MAVCTL_SIGNING_KEY", raising=False)
    (tmp_path / "empty.key").write_bytes(b"")
    assert cli.main(["run", "--signing-key-file", str(tmp_path / "empty.key")]) == 2
    assert "empty.key: the signing key is empty" in capsys.readouterr().err
    for bad in ("0", "256", "1,x", ""):
        with pytest.raises(SystemExit):
            cli.main(["run", "--gcs-sysid", bad])
        assert "system ids 1..255" in capsys.readouterr().err
    assert parse_sysids("255") == frozenset({255})
    assert parse_sysids("250, 255") == frozenset({250, 255})


def test_signing_timestamps_are_10us_since_2015_and_never_go_back():
    assert signing_timestamp(MAVLINK_EPOCH_UNIX_S + 1.5) == 150_000
    assert signing_timestamp(0.0) == 0
    wall = [MAVLINK_EPOCH_UNIX_S + 1000.0]
    conn = open_link(f"udpout:127.0.0.1:{free_udp_port()}", 1, 1)
    try:
        enable_signing(conn, KEY, clock=lambda: wall[0])
        sent = []
        for step in (0.0, 0.0, 5.0, -3600.0, 0.0):  # the wall clock jumps back an hour
            wall[0] += step
            m = conn.mav.heartbeat_encode(A.MAV_TYPE_QUADROTOR, A.MAV_AUTOPILOT_PX4, 0, 0, 0)
            buf = m.pack(conn.mav)
            assert buf[2] & A.MAVLINK_IFLAG_SIGNED
            sent.append(int.from_bytes(buf[-12:-6], "little"))
        assert sent[0] == 1000 * 100_000  # starts at the wall clock
        assert sent[2] == 1005 * 100_000  # follows the wall clock on a quiet link
        assert all(b > a for a, b in zip(sent, sent[1:], strict=False))  # strictly increasing
    finally:
        conn.close()


def test_the_default_gcs_link_binds_to_loopback():
    for url in (cli.DEFAULT_GCS_URL, cli.DEFAULT_VEHICLE_URL):
        assert "127.0.0.1" in url
    conn = open_link(cli.DEFAULT_GCS_URL, 1, 1)
    try:
        assert restrict_udpout_to_loopback(conn)
        conn.mav.heartbeat_send(A.MAV_TYPE_QUADROTOR, A.MAV_AUTOPILOT_PX4, 0, 0, 0)
        assert conn.port.getsockname()[0] == "127.0.0.1"  # not 0.0.0.0: LAN hosts can't reach
    finally:
        conn.close()


# ---------------------------------------------------------------------- in-process service
class Bench:
    """A ControllerService on loopback (lockstep, no vehicle); clients talk to its GCS port."""

    def __init__(self, key: bytes | None = None, sysids: frozenset[int] | None = None) -> None:
        self.port = free_udp_port()
        self.svc = ControllerService(
            QUAD,
            GAINS,
            "fntsmc",
            f"udpout:127.0.0.1:{free_udp_port()}",
            f"udpin:127.0.0.1:{self.port}",
            True,
            HOME,
            signing_key=key,
            gcs_sysids=sysids,
        )
        self.clients: list = []

    def client(self, sysid: int = 255, key: bytes | None = None, link_id: int = 1):
        c = open_link(f"udpout:127.0.0.1:{self.port}", sysid, GCS_COMP)
        if key is not None:  # as a GCS does it: plain pymavlink signing
            c.setup_signing(key, sign_outgoing=True, link_id=link_id)
        self.clients.append(c)
        return c

    def until(self, cond, timeout_s: float = 5.0) -> None:
        """Serve the GCS link until cond() holds (bounded)."""
        end = time.monotonic() + timeout_s
        while not cond():
            assert time.monotonic() < end, "timed out"
            self.svc.serve_gcs()
            time.sleep(0.002)

    def reply(self, client, kind: str, cond=None, timeout_s: float = 5.0):
        """Serve until `client` receives a `kind` message (with cond)."""
        end = time.monotonic() + timeout_s
        while time.monotonic() < end:
            self.svc.serve_gcs()
            m = client.recv_match(type=kind, blocking=False)
            if m is not None and (cond is None or cond(m)):
                return m
            time.sleep(0.002)
        return None

    def pending(self, client) -> list:
        """What `client` has received so far (loopback: a sent datagram is already queued)."""
        out = []
        while (m := client.recv_msg()) is not None:
            out.append(m)
        return out

    def close(self) -> None:
        for c in self.clients:
            c.close()
        self.svc.close()


@pytest.fixture
def bench_factory():
    made: list[Bench] = []

    def make(**kw) -> Bench:
        b = Bench(**kw)
        made.append(b)
        return b

    yield make
    for b in made:
        b.close()


def _param_read(client, name: str = "MPC_XY_CRUISE") -> None:
    client.mav.param_request_read_send(1, 1, name.encode(), -1)


def _is(name: str):
    return lambda m: m.param_id == name


def _arm(client, arm: bool = True) -> None:
    client.mav.command_long_send(
        1, 1, A.MAV_CMD_COMPONENT_ARM_DISARM, 0, int(arm), 0, 0, 0, 0, 0, 0
    )


def test_signed_gcs_is_served_and_answered_signed(bench_factory):
    b = bench_factory(key=KEY)
    gcs = b.client(key=KEY)
    _param_read(gcs)
    value = b.reply(gcs, "PARAM_VALUE", _is("MPC_XY_CRUISE"))
    assert value is not None and value.param_value == pytest.approx(2.0)
    assert value._signed and value.get_header().incompat_flags & A.MAVLINK_IFLAG_SIGNED
    gcs.mav.command_long_send(
        1, 1, A.MAV_CMD_REQUEST_MESSAGE, 0, A.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0
    )
    ack = b.reply(gcs, "COMMAND_ACK")
    assert ack is not None and ack.result == A.MAV_RESULT_ACCEPTED and ack._signed
    c = b.svc.counters
    assert c["unsigned_rejected"] == c["badsig_rejected"] == c["replay_rejected"] == 0


def test_unsigned_and_wrongly_signed_commands_are_dropped(bench_factory):
    b = bench_factory(key=KEY)
    unsigned, wrong = b.client(sysid=250), b.client(sysid=251, key=OTHER_KEY)
    c = b.svc.counters
    _param_read(unsigned)
    _arm(unsigned)
    b.until(lambda: c["unsigned_rejected"] == 2)
    _param_read(wrong)
    _arm(wrong)
    b.until(lambda: c["badsig_rejected"] == 2)
    got = [m.get_type() for m in b.pending(unsigned) + b.pending(wrong)]
    assert "COMMAND_ACK" not in got and "PARAM_VALUE" not in got  # no answer at all
    assert not b.svc.autopilot.armed
    assert c["gcs_msgs"] == 0 and c["bad_msgs"] == 0  # counted as signing, not as garbage
    # a MAVLink 1 packet cannot be signed: dropped too
    v1 = mavlink.MAVLink(None, 250, GCS_COMP)
    unsigned.write(v1.param_request_read_encode(1, 1, b"MPC_XY_CRUISE", -1).pack(v1, True))
    b.until(lambda: c["unsigned_rejected"] == 3)


def test_a_replayed_signed_packet_is_not_executed_again(bench_factory):
    b = bench_factory(key=KEY)
    gcs = b.client(key=KEY)
    name = b"MPC_XY_CRUISE"
    to_3 = gcs.mav.param_set_encode(1, 1, name, 3.0, A.MAV_PARAM_TYPE_REAL32).pack(gcs.mav)
    gcs.write(to_3)
    assert b.reply(gcs, "PARAM_VALUE", lambda m: m.param_value == 3.0) is not None
    gcs.mav.param_set_send(1, 1, name, 2.0, A.MAV_PARAM_TYPE_REAL32)
    assert b.reply(gcs, "PARAM_VALUE", lambda m: m.param_value == 2.0) is not None
    gcs.write(to_3)  # the same bytes again, as a recorder on the link would send them
    b.until(lambda: b.svc.counters["replay_rejected"] == 1)
    assert b.svc.params.value("MPC_XY_CRUISE") == pytest.approx(2.0)
    assert not any(m.get_type() == "PARAM_VALUE" for m in b.pending(gcs))


def test_a_forged_future_timestamp_does_not_lock_the_gcs_out(bench_factory):
    """pymavlink records a stream's timestamp before checking the signature; the check
    enable_signing installs verifies first, so a forger cannot poison the GCS's stream."""
    b = bench_factory(key=KEY)
    gcs = b.client(key=KEY, link_id=7)
    forger = b.client(sysid=255, key=OTHER_KEY, link_id=7)  # the GCS's stream id
    forger.mav.signing.timestamp = 2**48 - 10
    _arm(forger)
    b.until(lambda: b.svc.counters["badsig_rejected"] == 1)
    _param_read(gcs)
    assert b.reply(gcs, "PARAM_VALUE", _is("MPC_XY_CRUISE")) is not None


def test_radio_status_is_accepted_unsigned(bench_factory):
    b = bench_factory(key=KEY)
    radio = b.client(sysid=51, link_id=0)
    c = b.svc.counters
    for _ in range(3):
        radio.mav.radio_status_send(200, 180, 90, 10, 5, 0, 0)
    b.until(lambda: c["gcs_msgs"] == 3)  # reached the autopilot
    assert c["unsigned_accepted"] == 3
    assert c["unsigned_rejected"] == c["badsig_rejected"] == c["bad_msgs"] == 0


def test_signing_off_warns_once_at_start(bench_factory, caplog):
    with caplog.at_level(logging.WARNING, logger="mavctl.link.security"):
        b = bench_factory()
    assert [r.getMessage() for r in caplog.records].count(SIGNING_OFF_WARNING) == 1
    unsigned = b.client()
    _param_read(unsigned)
    assert b.reply(unsigned, "PARAM_VALUE", _is("MPC_XY_CRUISE")) is not None  # off: served


# ---------------------------------------------------------------------- system ids
def test_command_filter_rules():
    enc = mavlink.MAVLink(None, 42, GCS_COMP)

    def wire(m):
        return enc.decode(bytearray(m.pack(enc)))

    any_id, only_255 = CommandFilter(None), CommandFilter(frozenset({255}))
    writes = [
        enc.command_long_encode(1, 1, A.MAV_CMD_COMPONENT_ARM_DISARM, 0, 1, 0, 0, 0, 0, 0, 0),
        enc.command_int_encode(1, 1, 0, A.MAV_CMD_DO_REPOSITION, 0, 0, 0, 0, 0, 0, 0, 0, 0),
        enc.command_long_encode(
            1, 1, A.MAV_CMD_REQUEST_MESSAGE, 0, A.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0
        ),  # every command, reads by command too: the simple rule
        enc.set_mode_encode(1, A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 6 << 16),
        enc.set_position_target_local_ned_encode(0, 1, 1, 1, 0, 0, 0, -1, *[0] * 8),
        enc.mission_count_encode(1, 1, 3, 0),
        enc.mission_clear_all_encode(1, 1, 0),
        enc.mission_item_int_encode(1, 1, 0, 3, 16, 0, 1, 0, 0, 0, 0, 0, 0, 5, 0),
        enc.param_set_encode(1, 1, b"MPC_XY_CRUISE", 3.0, A.MAV_PARAM_TYPE_REAL32),
        enc.heartbeat_encode(A.MAV_TYPE_GCS, A.MAV_AUTOPILOT_INVALID, 0, 0, 0),
    ]
    reads = [
        enc.param_request_list_encode(1, 1),
        enc.param_request_read_encode(1, 1, b"MPC_XY_CRUISE", -1),
        enc.mission_request_list_encode(1, 1, 0),
        enc.mission_request_int_encode(1, 1, 0, 0),
        enc.mission_ack_encode(1, 1, 0, 0),
        enc.heartbeat_encode(A.MAV_TYPE_ONBOARD_CONTROLLER, A.MAV_AUTOPILOT_INVALID, 0, 0, 0),
        enc.radio_status_encode(200, 180, 90, 10, 5, 0, 0),
    ]
    for m in map(wire, writes):
        assert any_id.accepts(m) and not only_255.accepts(m), m.get_type()
    for m in map(wire, reads):
        assert any_id.accepts(m) and only_255.accepts(m), m.get_type()
    assert all(CommandFilter(frozenset({42, 255})).accepts(wire(m)) for m in writes)


def _landed() -> VehicleState:
    return VehicleState(0.0, (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), (1.0, 0.0, 0.0, 0.0), (0.0,) * 3)


def test_only_the_configured_gcs_may_arm_others_may_read(bench_factory):
    b = bench_factory(sysids=frozenset({255}))
    b.svc.app.state, b.svc.app.link_ok = _landed(), True
    gcs, other = b.client(sysid=255), b.client(sysid=42)
    c = b.svc.counters
    _arm(other)
    ack = b.reply(other, "COMMAND_ACK")
    assert ack is not None and ack.result == A.MAV_RESULT_DENIED
    assert (ack.target_system, ack.target_component) == (42, GCS_COMP)
    assert not b.svc.autopilot.armed and c["sysid_rejected"] == 1
    text = b.reply(other, "STATUSTEXT", lambda m: "Denied" in m.text)
    assert text is not None and text.text == "Denied sysid 42: COMMAND_LONG"
    _arm(gcs)
    ack = b.reply(gcs, "COMMAND_ACK")
    assert ack is not None and ack.result == A.MAV_RESULT_ACCEPTED and b.svc.autopilot.armed
    _arm(gcs, False)
    assert b.reply(gcs, "COMMAND_ACK") is not None and not b.svc.autopilot.armed

    # other writes from sysid 42: refused, with a MISSION_ACK for a mission upload
    other.mav.param_set_send(1, 1, b"MPC_XY_CRUISE", 3.0, A.MAV_PARAM_TYPE_REAL32)
    other.mav.set_mode_send(1, A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, 4 << 16 | 5 << 24)  # RTL
    other.mav.mission_count_send(1, 1, 2, 0)
    ack = b.reply(other, "MISSION_ACK")
    assert ack is not None and ack.type == A.MAV_MISSION_DENIED
    assert c["sysid_rejected"] == 4
    assert b.svc.params.value("MPC_XY_CRUISE") == pytest.approx(2.0)
    assert b.svc.autopilot.mode.label == "AUTO.LOITER"
    texts = [m for m in b.pending(other) if m.get_type() == "STATUSTEXT"]
    assert texts == []  # rate-limited: one warning per WARN_INTERVAL_S

    # reads work from any system id
    _param_read(other)
    assert b.reply(other, "PARAM_VALUE", _is("MPC_XY_CRUISE")) is not None
    other.mav.param_request_list_send(1, 1)
    seen: set[str] = set()
    end = time.monotonic() + 10
    while len(seen) < len(b.svc.params) and time.monotonic() < end:
        b.svc.send_gcs(b.svc.autopilot.tick(time.monotonic()))
        m = b.reply(other, "PARAM_VALUE", timeout_s=0.05)
        if m is not None:
            seen.add(m.param_id)
    assert len(seen) == len(b.svc.params)

    # a GCS heartbeat from sysid 42 does not count as the GCS (link-loss failsafe)
    other.mav.heartbeat_send(A.MAV_TYPE_GCS, A.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    b.until(lambda: c["sysid_heartbeats_ignored"] == 1)
    assert b.svc.autopilot._gcs_hb_wall is None
    gcs.mav.heartbeat_send(A.MAV_TYPE_GCS, A.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    b.until(lambda: b.svc.autopilot._gcs_hb_wall is not None)


# ---------------------------------------------------------------------- processes
PY = [sys.executable, "-m", "mavctl.cli"]


def _start(tmp: Path, name: str, args: list[str], env: dict) -> subprocess.Popen:
    log = open(tmp / f"{name}.log", "w")  # noqa: SIM115 - the child owns it
    return subprocess.Popen(
        PY + args, stdout=log, stderr=subprocess.STDOUT, env=env, cwd=ROOT, start_new_session=True
    )


def _recv(conn, kind: str, timeout_s: float, cond=None, seen: list | None = None):
    end = time.monotonic() + timeout_s
    while time.monotonic() < end:
        m = conn.recv_match(blocking=True, timeout=0.1)
        if m is None:
            continue
        if seen is not None:
            seen.append(m)
        if m.get_type() == kind and (cond is None or cond(m)):
            return m
    return None


def test_mavctl_run_with_signing_and_sysids_and_without(tmp_path):
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    env.pop("MAVCTL_SIGNING_KEY", None)
    key_file = tmp_path / "gcs.key"
    key_file.write_text("correct horse battery\n")
    key_file.chmod(0o600)
    key = hashlib.sha256(b"correct horse battery").digest()
    p_on, p_off = free_udp_port(), free_udp_port()
    common = ["run", "--lockstep", "--vehicle", f"udpout:127.0.0.1:{free_udp_port()}"]
    stats = tmp_path / "stats.json"
    on = _start(
        tmp_path,
        "on",
        common
        + ["--gcs", f"udpin:127.0.0.1:{p_on}", "--signing-key-file", str(key_file)]
        + ["--gcs-sysid", "255", "--stats-json", str(stats)],
        env,
    )
    off = _start(tmp_path, "off", common + ["--gcs", f"udpin:127.0.0.1:{p_off}"], env)
    conns = []

    def client(port: int, sysid: int, k: bytes | None):
        c = open_link(f"udpout:127.0.0.1:{port}", sysid, GCS_COMP)
        if k is not None:
            c.setup_signing(k, sign_outgoing=True)
        conns.append(c)
        return c

    try:
        gcs, intruder = client(p_on, 255, key), client(p_on, 255, None)
        other = client(p_on, 42, key)
        # the controller sends telemetry only to peers it has heard from: say hello
        hb = None
        for _ in range(100):
            gcs.mav.heartbeat_send(A.MAV_TYPE_GCS, A.MAV_AUTOPILOT_INVALID, 0, 0, 0)
            hb = _recv(gcs, "HEARTBEAT", 0.2)
            if hb is not None:
                break
        assert hb is not None and hb._signed, (tmp_path / "on.log").read_text()

        seen: list = []
        _arm(intruder)  # unsigned: dropped, so no COMMAND_ACK before the reply to the next
        gcs.mav.command_long_send(
            1, 1, A.MAV_CMD_REQUEST_MESSAGE, 0, A.MAVLINK_MSG_ID_AUTOPILOT_VERSION, 0, 0, 0, 0, 0, 0
        )
        version = _recv(gcs, "AUTOPILOT_VERSION", 10, seen=seen)
        assert version is not None and version._signed
        acks = [m for m in seen if m.get_type() == "COMMAND_ACK"]
        assert [(m.command, m.result) for m in acks] == [
            (A.MAV_CMD_REQUEST_MESSAGE, A.MAV_RESULT_ACCEPTED)
        ]
        assert all(m._signed for m in acks)

        _arm(other)  # signed, but not a --gcs-sysid
        ack = _recv(other, "COMMAND_ACK", 10)
        assert ack is not None and ack.result == A.MAV_RESULT_DENIED

        plain = client(p_off, 255, None)  # signing off: served, unsigned
        _param_read(plain)
        value = _recv(plain, "PARAM_VALUE", 20)
        assert value is not None and not value._signed
    finally:
        for c in conns:
            c.close()
        for p in (on, off):
            if p.poll() is None:
                os.killpg(p.pid, signal.SIGTERM)
            p.wait(timeout=20)
    counters = json.loads(stats.read_text())["counters"]
    assert counters["unsigned_rejected"] >= 1 and counters["sysid_rejected"] == 1
    on_log, off_log = (tmp_path / "on.log").read_text(), (tmp_path / "off.log").read_text()
    assert "MAVLink signing on" in on_log and "signing is off" not in on_log
    assert off_log.count(SIGNING_OFF_WARNING) == 1


def test_the_controller_binds_both_default_links_to_loopback():
    from mavctl.model.loader import load_airframe, load_gains, resolve_params_path
    from mavctl.service.runner import ControllerService

    airframe = load_airframe(resolve_params_path("quad_x", "airframes"))
    gains = load_gains(resolve_params_path("flight", "gains"))
    home = cli.parse_home(cli.DEFAULT_HOME)
    svc = ControllerService(
        airframe, gains, "fntsmc", cli.DEFAULT_VEHICLE_URL, cli.DEFAULT_GCS_URL, False, home
    )
    try:
        for conn in (svc.vehicle, svc.gcs):
            assert conn.port.getsockname()[0] == "127.0.0.1"  # no host on the LAN reaches it
    finally:
        svc.close()
