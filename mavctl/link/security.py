"""Security of the GCS link: MAVLink 2 message signing and the ground-station system-id filter.

Signing (mavlink.io, "Message signing"): every packet carries a 13-byte signature block,
link id (8 bits), timestamp (48 bits, in 10 us units since 2015-01-01 00:00 UTC) and the first
48 bits of SHA-256(secret_key + header + payload + CRC + link id + timestamp).
- Key: 32 bytes, from a file or the MAVCTL_SIGNING_KEY environment variable
  (`load_signing_key`). A passphrase is hashed with SHA-256 as MAVProxy's
  `signing setup PASSPHRASE` does, so a MAVProxy user types the same passphrase.
- Outgoing packets are all signed. Incoming packets that are unsigned, signed with another
  key, or replayed (timestamp not above the last one of their (link id, system, component)
  stream, or a new stream more than 60 s behind our clock) are dropped and counted; only
  RADIO_STATUS (id 109) is accepted unsigned, as ArduPilot does (radios inject it unsigned).
- Our timestamp follows the wall clock and never goes back (`_WallClockSigning`).
- pymavlink 2.4.x records a stream's timestamp before it verifies the signature, so one
  forged packet with a far-future timestamp would lock the real GCS out; `enable_signing`
  installs a check that verifies the signature first, as the C library does.

System-id filter (`CommandFilter`): with --gcs-sysid, only those systems may change the
flight: every COMMAND_LONG/COMMAND_INT, every SET_* message, mission writes and PARAM_SET
from any other system are refused (COMMAND_ACK DENIED, MISSION_ACK DENIED, or a STATUSTEXT).
Reads (PARAM_REQUEST_*, mission download) and telemetry are served to anyone. A GCS HEARTBEAT
from another system is ignored, so it cannot hold off the GCS-link-loss failsafe.

`GcsGuard` ties both to one connection for the controller (mavctl.service.runner).
"""

from __future__ import annotations

import hashlib
import hmac
import ipaddress
import logging
import os
import stat
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from types import MethodType

from mavctl.link.dialect import mavlink

log = logging.getLogger("mavctl.link.security")

SIGNING_ENV_VAR = "MAVCTL_SIGNING_KEY"
KEY_LEN = 32  # bytes, MAVLink 2 secret key
MIN_PASSPHRASE_LEN = 8  # characters
MAVLINK_EPOCH_UNIX_S = 1420070400  # 2015-01-01 00:00:00 UTC, in s since 1970
TIMESTAMP_UNITS_PER_S = 100_000  # signing timestamps count 10 us units
NEW_STREAM_MAX_LAG = 60 * TIMESTAMP_UNITS_PER_S  # a new stream may be 60 s behind us [10 us]
UNSIGNED_ALLOWED = frozenset({mavlink.MAVLINK_MSG_ID_RADIO_STATUS})  # as ArduPilot (109)
WARN_INTERVAL_S = 5.0  # at most one rejection warning per kind in this time [s]
SIGNING_OFF_WARNING = (
    "MAVLink signing is off: anyone who can reach the GCS link can command the vehicle "
    "(use --signing-key-file or MAVCTL_SIGNING_KEY)"
)

# what a system outside --gcs-sysid may not send: the messages that change the flight
FLIGHT_WRITES = frozenset(
    {
        "COMMAND_LONG",
        "COMMAND_INT",
        "COMMAND_CANCEL",
        "MISSION_COUNT",
        "MISSION_ITEM",
        "MISSION_ITEM_INT",
        "MISSION_CLEAR_ALL",
        "MISSION_SET_CURRENT",
        "MISSION_WRITE_PARTIAL_LIST",
        "PARAM_SET",
        "PARAM_EXT_SET",
        "MANUAL_CONTROL",
        "RC_CHANNELS_OVERRIDE",
        "SETUP_SIGNING",
    }
)
_MISSION_DENIED_KINDS = frozenset(
    {"MISSION_COUNT", "MISSION_CLEAR_ALL", "MISSION_WRITE_PARTIAL_LIST"}
)


# ---------------------------------------------------------------------- keys
def signing_timestamp(unix_s: float | None = None) -> int:
    """The signing timestamp of wall time `unix_s` [s since 1970; default now]: 10 us units
    since 2015-01-01 UTC (0 before that date)."""
    now = time.time() if unix_s is None else unix_s
    return int(max(now - MAVLINK_EPOCH_UNIX_S, 0.0) * TIMESTAMP_UNITS_PER_S)


def passphrase_to_key(passphrase: str) -> bytes:
    """SHA-256 of the ASCII passphrase, as MAVProxy's `signing setup` / `signing key`."""
    return hashlib.sha256(passphrase.encode("ascii")).digest()


def key_from_text(text: str, source: str = "key") -> bytes:
    """64 hex digits -> those 32 bytes; anything else is a passphrase (`passphrase_to_key`).

    Leading and trailing whitespace (a final newline) is ignored. Raises ValueError naming
    `source` for an empty text, a passphrase shorter than MIN_PASSPHRASE_LEN or a non-ASCII one.
    """
    text = text.strip()
    if not text:
        raise ValueError(f"{source}: the signing key is empty")
    if len(text) == 2 * KEY_LEN:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass  # 64 characters but not hex: a passphrase
    if len(text) < MIN_PASSPHRASE_LEN:
        raise ValueError(
            f"{source}: signing passphrase too short ({len(text)} characters, need at least "
            f"{MIN_PASSPHRASE_LEN}; or give 64 hex digits or a 32-byte binary file)"
        )
    if not text.isascii():
        raise ValueError(f"{source}: signing passphrase must be ASCII (MAVProxy hashes ASCII)")
    return passphrase_to_key(text)


def key_from_bytes(data: bytes, source: str = "key") -> bytes:
    """A key file's contents -> the 32-byte key.

    Exactly 32 bytes that are not all printable text: the raw key (`head -c 32 /dev/urandom`).
    Otherwise the file is text: 64 hex digits or a passphrase (`key_from_text`).
    """
    if len(data) == KEY_LEN and not _printable(data):
        return bytes(data)
    try:
        text = data.decode("ascii")
    except UnicodeDecodeError:
        raise ValueError(
            f"{source}: a binary signing key must be exactly {KEY_LEN} bytes "
            f"(got {len(data)}); a text key is 64 hex digits or an ASCII passphrase"
        ) from None
    return key_from_text(text, source)


def _printable(data: bytes) -> bool:
    return all(32 <= b < 127 or b in b"\t\r\n" for b in data)


def load_signing_key(
    path: str | Path | None = None,
    env_var: str = SIGNING_ENV_VAR,
    environ: Mapping[str, str] | None = None,
) -> bytes | None:
    """The GCS-link signing key: from `path` if given, else from the environment variable
    `env_var` if it is set, else None (signing off).

    The file holds 32 raw bytes, 64 hex digits or a passphrase; the variable 64 hex digits
    or a passphrase. An unreadable, empty or malformed file, or a variable that is set but
    empty, raises ValueError with the file or variable named: a key the user meant to give
    is never silently replaced by "signing off".
    """
    if path is not None:
        p = Path(path)
        try:
            data = p.read_bytes()
        except OSError as exc:
            raise ValueError(f"{p}: cannot read the signing key ({exc.strerror})") from None
        try:
            mode = p.stat().st_mode
            if mode & (stat.S_IRWXG | stat.S_IRWXO):
                log.warning("signing key file %s is readable by others (chmod 600 it)", p)
        except OSError:
            pass
        return key_from_bytes(data, str(p))
    env = os.environ if environ is None else environ
    value = env.get(env_var)
    if value is None:
        return None
    return key_from_text(value, f"${env_var}")


# ---------------------------------------------------------------------- signing
class _WallClockSigning(mavlink.MAVLinkSigning):
    """pymavlink's signing state with a timestamp [10 us] that is never below the wall clock
    and never goes back (pymavlink adds 1 per packet sent and takes the maximum with every
    accepted packet; on its own it would fall behind the wall clock on a quiet link, and a
    GCS joining later would then take our packets for a replay)."""

    def __init__(self, clock: Callable[[], float] = time.time) -> None:
        self._clock = clock
        self._timestamp = 0
        super().__init__()

    @property
    def timestamp(self) -> int:  # type: ignore[override]
        return max(self._timestamp, signing_timestamp(self._clock()))

    @timestamp.setter
    def timestamp(self, value: int) -> None:
        self._timestamp = max(self._timestamp, int(value))


def allow_unsigned(mav, msg_id: int) -> bool:
    """pymavlink's allow_unsigned_callback: only RADIO_STATUS passes unsigned."""
    return msg_id in UNSIGNED_ALLOWED


def enable_signing(
    conn,
    key: bytes,
    link_id: int = 0,
    counters: dict[str, int] | None = None,
    clock: Callable[[], float] = time.time,
) -> dict[str, int]:
    """Sign everything `conn` sends and drop what it receives unless correctly signed.

    `key` is the 32-byte secret; `link_id` goes into our signature blocks. The initial
    timestamp is the wall clock (`signing_timestamp`, 10 us units since 2015) and only goes
    up. Returns `counters` (a new dict if None), kept current as packets arrive:
    unsigned_rejected, badsig_rejected (another key), replay_rejected (old timestamp) and
    unsigned_accepted (RADIO_STATUS).
    """
    if len(key) != KEY_LEN:
        raise ValueError(f"signing key must be {KEY_LEN} bytes (got {len(key)})")
    counts = {} if counters is None else counters
    for name in ("unsigned_rejected", "badsig_rejected", "replay_rejected", "unsigned_accepted"):
        counts.setdefault(name, 0)
    verdict: list[str] = []  # why the last signed packet failed, read by the callback

    def check_signature(mav, msgbuf: bytearray, src_system: int, src_component: int) -> bool:
        signing = mav.signing
        digest = hashlib.sha256(signing.secret_key + bytes(msgbuf[:-6])).digest()[:6]
        if not hmac.compare_digest(digest, bytes(msgbuf[-6:])):
            verdict.append("badsig")
            return False
        timestamp = int.from_bytes(msgbuf[-12:-6], "little")
        stream = (msgbuf[-13], src_system, src_component)
        last = signing.stream_timestamps.get(stream)
        if last is not None:
            stale = timestamp <= last
        else:  # a new stream: at most NEW_STREAM_MAX_LAG behind our timestamp
            stale = timestamp + NEW_STREAM_MAX_LAG < signing.timestamp
        if stale:
            verdict.append("replay")
            return False
        signing.stream_timestamps[stream] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True

    def callback(mav, msg_id: int) -> bool:
        why = verdict.pop() if verdict else "unsigned"
        verdict.clear()
        if allow_unsigned(mav, msg_id):
            counts["unsigned_accepted"] += 1
            return True
        counts[f"{why}_rejected"] += 1
        return False

    previous = conn.mav.signing.timestamp
    conn.mav.signing = _WallClockSigning(clock)
    conn.mav.signing.timestamp = previous
    conn.setup_signing(
        bytes(key),
        sign_outgoing=True,
        allow_unsigned_callback=callback,
        initial_timestamp=max(previous, signing_timestamp(clock())),
        link_id=link_id,
    )
    conn.mav.check_signature = MethodType(check_signature, conn.mav)
    return counts


def restrict_udpout_to_loopback(conn) -> bool:
    """A `udpout:` link to a loopback address: bind its socket to 127.0.0.1 before it sends.

    Otherwise the kernel binds it to 0.0.0.0 on the first send and any host on any network
    can send commands to that port. Returns True if the socket was bound. Call before the
    first send; other links are left alone.
    """
    port = getattr(conn, "port", None)
    dest = getattr(conn, "destination_addr", None)
    if getattr(conn, "udp_server", True) or port is None or dest is None:
        return False
    try:
        if not ipaddress.ip_address(dest[0]).is_loopback:
            return False
        port.bind(("127.0.0.1", 0))
    except (ValueError, OSError):
        return False
    return True


# ---------------------------------------------------------------------- system ids
def parse_sysids(text: str) -> frozenset[int]:
    """Parse "255" or "250,255" -> frozenset of system ids in 1..255; ValueError otherwise."""
    ids = set()
    for part in text.split(","):
        part = part.strip()
        if not part.isdigit() or not 1 <= int(part) <= 255:
            raise ValueError(f"expected system ids 1..255 separated by commas, got {text!r}")
        ids.add(int(part))
    return frozenset(ids)


def is_flight_write(kind: str) -> bool:
    """Does a message of this type change the flight (command, setpoint, mission, parameter)?"""
    return kind in FLIGHT_WRITES or kind.startswith("SET_")


class CommandFilter:
    """Accept flight-changing messages only from `allowed_sysids` (None: from anyone).

    `accepts(msg)` is False for a flight write (`is_flight_write`) or a GCS HEARTBEAT from a
    system outside the set; everything else (reads, telemetry requests, other heartbeats)
    passes.
    """

    def __init__(self, allowed_sysids: frozenset[int] | None) -> None:
        self.allowed_sysids = allowed_sysids

    def allowed(self, sysid: int) -> bool:
        return self.allowed_sysids is None or sysid in self.allowed_sysids

    def accepts(self, msg) -> bool:
        if self.allowed(msg.get_srcSystem()):
            return True
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            return msg.type != mavlink.MAV_TYPE_GCS
        return not is_flight_write(kind)


# ---------------------------------------------------------------------- the guard
class GcsGuard:
    """Signing and the system-id filter on the controller's GCS connection.

    `conn` is the pymavlink GCS link, `key` the signing key (None: signing off, with a
    warning in the log), `allowed_sysids` the --gcs-sysid set (None: any), `enc` the
    autopilot's encoder for the replies. `counters` (the service's) receive
    unsigned_rejected, badsig_rejected, replay_rejected, unsigned_accepted (signing on) and
    sysid_rejected, sysid_heartbeats_ignored. `clock` is monotonic [s], for the rate limit.
    """

    def __init__(
        self,
        conn,
        key: bytes | None,
        allowed_sysids: frozenset[int] | None,
        enc,
        counters: dict[str, int] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.enc = enc
        self.counters = {} if counters is None else counters
        self.counters.setdefault("sysid_rejected", 0)
        self.counters.setdefault("sysid_heartbeats_ignored", 0)
        self.filter = CommandFilter(allowed_sysids)
        self.signing = key is not None
        self._clock = clock
        self._last_warn: dict[str, float] = {}
        if restrict_udpout_to_loopback(conn):
            log.debug("GCS link bound to 127.0.0.1")
        if key is not None:
            enable_signing(conn, key, counters=self.counters)
            log.info(
                "MAVLink signing on (GCS link): packets out are signed; unsigned, "
                "wrongly signed and replayed packets in are dropped (RADIO_STATUS excepted)"
            )
        else:
            log.warning(SIGNING_OFF_WARNING)
        if allowed_sysids is not None:
            ids = ",".join(str(i) for i in sorted(allowed_sysids))
            log.info("commands, setpoints, missions and parameters accepted from sysid %s", ids)

    def _due(self, what: str) -> bool:
        now = self._clock()
        last = self._last_warn.get(what)
        if last is not None and now - last < WARN_INTERVAL_S:
            return False
        self._last_warn[what] = now
        return True

    def screen(self, msg) -> list | None:
        """None if `msg` may go on to the autopilot; else the replies to send (maybe none).

        A packet dropped by the signature check arrives as BAD_DATA "Invalid signature" and
        is already counted; it gets no reply and a rate-limited log warning.
        """
        kind = msg.get_type()
        if kind == "BAD_DATA":
            if self.signing and "signature" in str(getattr(msg, "reason", "")):
                if self._due("signing"):
                    c = self.counters
                    log.warning(
                        "GCS link: dropped a packet failing the signature check (so far: "
                        "unsigned %d, wrong key %d, replayed %d)",
                        c["unsigned_rejected"],
                        c["badsig_rejected"],
                        c["replay_rejected"],
                    )
                return []
            return None  # malformed: the service counts it
        if self.filter.accepts(msg):
            return None
        sysid = msg.get_srcSystem()
        if kind == "HEARTBEAT":
            self.counters["sysid_heartbeats_ignored"] += 1
            return []
        self.counters["sysid_rejected"] += 1
        out: list = []
        if kind in ("COMMAND_LONG", "COMMAND_INT"):
            out.append(
                self.enc.command_ack_encode(
                    msg.command, mavlink.MAV_RESULT_DENIED, 0, 0, sysid, msg.get_srcComponent()
                )
            )
        elif kind in _MISSION_DENIED_KINDS:
            out.append(
                self.enc.mission_ack_encode(
                    sysid,
                    msg.get_srcComponent(),
                    mavlink.MAV_MISSION_DENIED,
                    getattr(msg, "mission_type", 0),
                )
            )
        if self._due("sysid"):
            text = f"Denied sysid {sysid}: {kind}"
            out.append(self.enc.statustext_encode(mavlink.MAV_SEVERITY_WARNING, text.encode()[:50]))
        return out
