"""`mavctl check`: does a vehicle link carry what mavctl needs? The checks, pure.

What the controller needs of a vehicle is a table (:func:`requirements`): one
:class:`StreamNeed` row per message, with the rate it needs and the ``--vehicle-interface``
that needs it. The runner (:mod:`mavctl.service.check_runner`) listens to the vehicle, asks
it for what comes only on request, sends it disarmed commands and fills in an
:class:`Observation` (receive times, answers, outputs, round trips, bytes); :func:`evaluate`
turns the observation and the table into a :class:`CheckReport`: one :class:`Row` per need,
the interfaces the vehicle supports and one verdict. :func:`format_report` prints it.

Interfaces
    rotors     (mavctl.link.vehicle_link, what `mavctl sim` speaks): the state
               (ATTITUDE_QUATERNION + LOCAL_POSITION_NED, or HIL_STATE_QUATERNION) at the
               gains' attitude rate (a serial link: the position at the gains' position
               rate, vehicle_link.SERIAL), ACTUATOR_OUTPUT_STATUS fast enough for the rotor-failure
               detector, HEARTBEAT at MAVLink's 1 Hz, EXTENDED_SYS_STATE (streamed or on
               REQUEST_MESSAGE: the takeover decision needs it), and the disarmed command
               echoed as all-zero outputs.
    attitude   an autopilot of its own (HEARTBEAT.autopilot PX4 or ArduPilot) flown with
               attitude setpoints: ATTITUDE_QUATERNION and LOCAL_POSITION_NED, here at the
               gains' position rate (provisional: the session adding the interface owns
               these rows).

Rates are measured from receive times [s, monotonic]: (n - 1) / (t_n - t_1), the mean rate
between the first and last message, and a stream must still be alive at the end (its last
message at most STALE_PERIODS needed periods, or STALE_MIN_S, before the end). A stream
passes at RATE_TOLERANCE of its needed rate (a real link's jitter over a few seconds).

A serial line (URL "DEVICE,BAUD") carries baud / 10 bytes/s (8N1). It is too slow when the
rotors streams at their needed rates (each at its largest MAVLink 2 packet, `wire_bytes`)
or the bytes the vehicle actually sends take more than BUSY_FRACTION of it: a saturated line
queues, and a queued state is a late one.

The verdict is the first failure in this order: no HEARTBEAT, the serial line, then the
rotors interface's rows and its disarmed-command echo; else PASS with the first interface of
INTERFACES that the vehicle supports.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

from mavctl.core.config import Gains
from mavctl.link.dialect import mavlink
from mavctl.link.vehicle_link import DATAGRAM, LinkProfile

__all__ = [
    "CheckReport",
    "Observation",
    "Row",
    "StreamNeed",
    "evaluate",
    "format_report",
    "link_capacity_bytes_s",
    "percentile",
    "rate_hz",
    "requirements",
]

ROTORS, ATTITUDE = "rotors", "attitude"
# the rotors interface's state: what it is flown on and tested at (mavctl sim's default
# --state-rate); the 1 kHz attitude loop flies the latest sample predicted forward by its
# age (mavctl.core.predictor), so it needs no sample per step [Hz]
ROTORS_STATE_MIN_HZ = 250.0
INTERFACES = (ROTORS, ATTITUDE)  # the verdict names the first one supported
RATE_TOLERANCE = 0.9  # a stream passes at this fraction of its needed rate
STALE_PERIODS = 5.0  # a stream whose last message is older than this many periods ...
STALE_MIN_S = 1.5  # ... and than this [s] at the end has stopped
HEARTBEAT_HZ = 1.0  # MAVLink's heartbeat rate; the takeover waits two periods for it
# the rotor-failure detector (mavctl.service.faults) decides over a 0.1 s window: at least
# two output reports per window
OUTPUT_STATUS_HZ = 20.0
ZERO_OUTPUT = 1e-3  # |output| at or below this is a stopped rotor (u / u_max)
BUSY_FRACTION = 0.8  # a serial line loaded above this fraction of its capacity is too slow
BITS_PER_BYTE = 10  # 8N1: start + 8 data + stop bits on the wire
MAVLINK2_OVERHEAD = 12  # header 10 + CRC 2 bytes (unsigned)
ON_REQUEST = 0.0  # needed_hz of a message that may come only on REQUEST_MESSAGE

# HEARTBEAT.autopilot -> the name printed, and whether it flies attitude setpoints itself
AUTOPILOTS: dict[int, tuple[str, bool]] = {
    mavlink.MAV_AUTOPILOT_GENERIC: ("generic (mavctl sim)", False),
    mavlink.MAV_AUTOPILOT_PX4: ("PX4", True),
    mavlink.MAV_AUTOPILOT_ARDUPILOTMEGA: ("ArduPilot", True),
}


@dataclass(frozen=True)
class StreamNeed:
    """One row of the requirements: `message` at `needed_hz` [Hz] (ON_REQUEST: one answer to
    REQUEST_MESSAGE is enough) for `interface`; `alternative` carries the same content (the
    row passes if either does); `why` is printed."""

    message: str
    needed_hz: float
    interface: str
    why: str
    alternative: str | None = None


def requirements(gains: Gains, profile: LinkProfile = DATAGRAM) -> tuple[StreamNeed, ...]:
    """The table of what each interface needs, for these gains (their loop rates) and the
    link's profile (mavctl.link.vehicle_link: on a serial link the rotors interface holds
    the position between position samples, so LOCAL_POSITION_NED is needed at the
    position rate only)."""
    att, pos = min(gains.attitude_rate_hz, ROTORS_STATE_MIN_HZ), gains.position_rate_hz
    state = f"state sample, at least {ROTORS_STATE_MIN_HZ:g} Hz or the attitude rate"
    if profile.hold_position:
        pos_hz, pos_why = pos, "held position, the gains' position rate"
    else:
        pos_hz, pos_why = att, state
    return (
        StreamNeed("ATTITUDE_QUATERNION", att, ROTORS, state, "HIL_STATE_QUATERNION"),
        StreamNeed("LOCAL_POSITION_NED", pos_hz, ROTORS, pos_why, "HIL_STATE_QUATERNION"),
        StreamNeed("ACTUATOR_OUTPUT_STATUS", OUTPUT_STATUS_HZ, ROTORS, "rotor-failure detector"),
        StreamNeed("HEARTBEAT", HEARTBEAT_HZ, ROTORS, "armed state"),
        StreamNeed("EXTENDED_SYS_STATE", ON_REQUEST, ROTORS, "landed state (takeover)"),
        StreamNeed("ATTITUDE_QUATERNION", pos, ATTITUDE, "the gains' position rate"),
        StreamNeed("LOCAL_POSITION_NED", pos, ATTITUDE, "the gains' position rate"),
    )


@dataclass(frozen=True)
class Observation:
    """What the runner saw. Times [s] on its monotonic clock.

    heartbeat_wait_s: how long it waited for the first HEARTBEAT; autopilot: that
    HEARTBEAT's MAV_AUTOPILOT (None: none came); version: AUTOPILOT_VERSION's
    flight_sw_version (None: not reported); times: receive times per message name from the
    vehicle, over [start_s, end_s]; answered: message names that came after a
    REQUEST_MESSAGE; echo_outputs: the active outputs (u / u_max) of every
    ACTUATOR_OUTPUT_STATUS received while the disarmed command was sent; armed_seen: a
    HEARTBEAT said SAFETY_ARMED meanwhile; rtt_s: the TIMESYNC round trips [s];
    bytes_in / bytes_out: over [start_s, end_s]; capacity_bytes_s: the line's (None: a
    network link); commands_sent: disarmed commands sent.
    """

    url: str
    heartbeat_wait_s: float
    autopilot: int | None = None
    version: int | None = None
    start_s: float = 0.0
    end_s: float = 0.0
    times: Mapping[str, Sequence[float]] = field(default_factory=dict)
    answered: frozenset[str] = frozenset()
    echo_outputs: Sequence[Sequence[float]] = ()
    armed_seen: bool = False
    rtt_s: Sequence[float] = ()
    bytes_in: int = 0
    bytes_out: int = 0
    capacity_bytes_s: float | None = None
    commands_sent: int = 0


@dataclass(frozen=True)
class Row:
    """One checked need: the rate measured [Hz] (NaN: no message), whether it passes and why
    (the failure reason, else "")."""

    need: StreamNeed
    measured_hz: float
    source: str  # the message measured (the need's own or its alternative)
    ok: bool
    reason: str


@dataclass(frozen=True)
class CheckReport:
    """The table, the link's figures and the verdict (ok: exit 0, else exit 1)."""

    obs: Observation
    rows: tuple[Row, ...]
    rtt_p50_ms: float
    rtt_p99_ms: float
    bytes_in_s: float
    bytes_out_s: float
    needed_bytes_s: float  # the rotors state streams at their needed rates [bytes/s]
    echo_ok: bool
    echo_reason: str
    supported: tuple[str, ...]
    ok: bool
    verdict: str


# --------------------------------------------------------------------------- measurements


def rate_hz(times: Sequence[float]) -> float:
    """Mean rate [Hz] of messages received at `times` [s]: (n - 1) / (t_n - t_1); NaN for
    fewer than two (or all at one instant)."""
    if len(times) < 2:
        return math.nan
    span = times[-1] - times[0]
    return (len(times) - 1) / span if span > 0.0 else math.nan


def percentile(values: Sequence[float], q: float) -> float:
    """The q-th percentile (0..100) by linear interpolation between order statistics (as
    numpy's default); NaN for no value."""
    if not values:
        return math.nan
    xs = sorted(values)
    k = (len(xs) - 1) * q / 100.0
    lo = math.floor(k)
    hi = min(lo + 1, len(xs) - 1)
    return xs[lo] + (xs[hi] - xs[lo]) * (k - lo)


def link_capacity_bytes_s(url: str) -> float | None:
    """A serial URL's capacity [bytes/s], baud / 10 (8N1); None for a network link (udpin:,
    udpout:, tcp:, tcpin:...). Serial is "DEVICE,BAUD" (mavctl.link.dialect.open_link)."""
    head, _, baud = url.partition(",")
    if ":" in head or not baud:
        return None
    return int(baud) / BITS_PER_BYTE


def wire_bytes(message: str) -> int:
    """A message's largest MAVLink 2 packet [bytes] (full payload, unsigned)."""
    mid = getattr(mavlink, f"MAVLINK_MSG_ID_{message}")
    return MAVLINK2_OVERHEAD + mavlink.mavlink_map[mid].unpacker.size


def autopilot_name(autopilot: int) -> str:
    known = AUTOPILOTS.get(autopilot)
    if known is not None:
        return known[0]
    entry = mavlink.enums["MAV_AUTOPILOT"].get(autopilot)
    return entry.name if entry is not None else f"MAV_AUTOPILOT {autopilot}"


def version_text(version: int | None) -> str:
    """flight_sw_version (major, minor, patch in its top three bytes) as text."""
    if version is None:
        return "not reported"
    return f"{version >> 24 & 0xFF}.{version >> 16 & 0xFF}.{version >> 8 & 0xFF}"


# --------------------------------------------------------------------------- the checks


def flies_attitude(autopilot: int | None) -> bool:
    """An autopilot with attitude control of its own (PX4, ArduPilot)."""
    return autopilot is not None and AUTOPILOTS.get(autopilot, ("", False))[1]


# interface -> whether the vehicle (its HEARTBEAT.autopilot) can have it at all; rows of an
# interface that cannot apply are not checked
INTERFACE_APPLIES = {
    ROTORS: lambda autopilot: True,  # any vehicle may take rotor commands
    ATTITUDE: flies_attitude,
}


def applies(interface: str, obs: Observation) -> bool:
    """Whether the interface's rows are checked for this vehicle (INTERFACE_APPLIES)."""
    return INTERFACE_APPLIES[interface](obs.autopilot)


def check_stream(obs: Observation, need: StreamNeed) -> Row:
    """One need against the observation: its message (or the alternative) at the rate."""
    candidates = (need.message,) + ((need.alternative,) if need.alternative else ())
    rows = [_check_one(obs, need, name) for name in candidates]
    return next((r for r in rows if r.ok), rows[0])


def _check_one(obs: Observation, need: StreamNeed, name: str) -> Row:
    times = obs.times.get(name, ())
    hz = rate_hz(times)
    if need.needed_hz == ON_REQUEST:
        ok = bool(times) or name in obs.answered
        return Row(need, hz, name, ok, "" if ok else f"no {name}, not even on REQUEST_MESSAGE")
    if not times:
        return Row(need, hz, name, False, f"no {name}")
    stale_s = max(STALE_PERIODS / need.needed_hz, STALE_MIN_S)
    if obs.end_s - times[-1] > stale_s:
        gap = obs.end_s - times[-1]
        return Row(need, hz, name, False, f"{name} stopped ({gap:.1f} s before the end)")
    if not hz >= RATE_TOLERANCE * need.needed_hz:
        got = "one message" if math.isnan(hz) else f"{hz:.4g} Hz"
        why = f"{name} at {got}, needs {need.needed_hz:g} Hz ({need.why})"
        return Row(need, hz, name, False, why)
    return Row(need, hz, name, True, "")


def rotors_bytes_s(rows: Sequence[Row]) -> float:
    """The bytes/s [bytes/s] the rotors interface's messages take at their needed rates,
    each message (the one measured: HIL_STATE_QUATERNION counts once for the pair) at its
    largest packet."""
    needed: dict[str, float] = {}
    for r in rows:
        if r.need.interface == ROTORS:
            needed[r.source] = max(needed.get(r.source, 0.0), r.need.needed_hz)
    return sum(hz * wire_bytes(name) for name, hz in needed.items())


def check_echo(obs: Observation) -> tuple[bool, str]:
    """The disarmed command: every ACTUATOR_OUTPUT_STATUS meanwhile all zero, and the
    vehicle not armed. (ok, the failure reason)."""
    if obs.armed_seen:
        return False, "the vehicle reported itself armed during the disarmed command"
    if not obs.echo_outputs:
        return False, "no ACTUATOR_OUTPUT_STATUS echoed the disarmed command"
    for outputs in obs.echo_outputs:
        spinning = [(i + 1, c) for i, c in enumerate(outputs) if not abs(c) <= ZERO_OUTPUT]
        if spinning:
            i, c = spinning[0]
            return False, f"a disarmed command spins rotor {i} (output {c:.3g})"
    return True, ""


def evaluate(obs: Observation, needs: Sequence[StreamNeed]) -> CheckReport:
    """The observation against the table: rows, supported interfaces and the verdict
    (the first failure in the order: heartbeat, serial capacity, rotors rows, echo)."""
    span = max(obs.end_s - obs.start_s, 1e-9)
    heard = obs.autopilot is not None
    rows = tuple(check_stream(obs, n) for n in needs if heard and applies(n.interface, obs))
    echo_ok, echo_reason = check_echo(obs) if heard else (False, "")
    needed_bytes = rotors_bytes_s(rows)
    bytes_in_s = obs.bytes_in / span
    capacity = obs.capacity_bytes_s
    reasons = {
        i: [r.reason for r in rows if r.need.interface == i and not r.ok] for i in INTERFACES
    }
    reasons[ROTORS] += [] if echo_ok else [echo_reason]
    for i in INTERFACES:
        if heard and not applies(i, obs):
            reasons[i].insert(0, f"{autopilot_name(obs.autopilot)} flies no {i} setpoints")
    supported = tuple(i for i in INTERFACES if heard and not reasons[i])
    first = ""
    if not heard:
        first = f"no HEARTBEAT from the vehicle in {obs.heartbeat_wait_s:g} s"
    elif capacity is not None and needed_bytes > BUSY_FRACTION * capacity:
        first = (
            f"serial line too slow: the needed streams take {needed_bytes:.0f} bytes/s, over "
            f"{BUSY_FRACTION:.0%} of its {capacity:.0f} bytes/s (baud / 10)"
        )
    elif capacity is not None and bytes_in_s > BUSY_FRACTION * capacity:
        first = (
            f"serial line too slow: the vehicle sends {bytes_in_s:.0f} bytes/s, over "
            f"{BUSY_FRACTION:.0%} of its {capacity:.0f} bytes/s (baud / 10)"
        )
    elif not supported:
        first = reasons[ROTORS][0]
    ok = not first
    verdict = (
        f"PASS: mavctl can fly this vehicle with --vehicle-interface {supported[0]}"
        if ok
        else f"FAIL: {first}"
    )
    rtt_ms = [x * 1e3 for x in obs.rtt_s]
    return CheckReport(
        obs=obs,
        rows=rows,
        rtt_p50_ms=percentile(rtt_ms, 50.0),
        rtt_p99_ms=percentile(rtt_ms, 99.0),
        bytes_in_s=bytes_in_s,
        bytes_out_s=obs.bytes_out / span,
        needed_bytes_s=needed_bytes,
        echo_ok=echo_ok,
        echo_reason=echo_reason,
        supported=supported,
        ok=ok,
        verdict=verdict,
    )


# --------------------------------------------------------------------------- the table


def format_report(rep: CheckReport) -> str:
    """The printed table and the verdict line (last)."""
    obs = rep.obs
    lines = [f"vehicle link {obs.url}"]
    if obs.autopilot is None:
        return "\n".join(lines + [rep.verdict])
    lines += [
        f"  autopilot          {autopilot_name(obs.autopilot)} (MAV_AUTOPILOT {obs.autopilot})",
        f"  version            {version_text(obs.version)}",
        f"  listened           {obs.end_s - obs.start_s:.1f} s",
        "",
        f"  {'interface':<10} {'message':<24} {'measured':>11} {'needed':>10}  result",
    ]
    for r in rep.rows:
        if not math.isnan(r.measured_hz):
            got = f"{r.measured_hz:.1f} Hz"
        elif r.source in obs.answered:
            got = "answered"
        else:
            got = "1 message" if r.source in obs.times else "none"
        need = "on request" if r.need.needed_hz == ON_REQUEST else f"{r.need.needed_hz:g} Hz"
        result = "ok" if r.ok else f"FAIL: {r.reason}"
        lines.append(f"  {r.need.interface:<10} {r.source:<24} {got:>11} {need:>10}  {result}")
    echo = "ok: all outputs 0" if rep.echo_ok else f"FAIL: {rep.echo_reason}"
    n_echo = len(obs.echo_outputs)
    lines += [
        "",
        f"  disarmed command   {obs.commands_sent} HIL_ACTUATOR_CONTROLS (zero, disarmed, "
        f"no lockstep flag), {n_echo} ACTUATOR_OUTPUT_STATUS back: {echo}",
    ]
    if obs.rtt_s:
        lines.append(
            f"  round trip         p50 {rep.rtt_p50_ms:.2f} ms, p99 {rep.rtt_p99_ms:.2f} ms "
            f"(TIMESYNC, {len(obs.rtt_s)} samples)"
        )
    else:
        lines.append("  round trip         not measured (no TIMESYNC answer)")
    cap = (
        "n/a (network)"
        if obs.capacity_bytes_s is None
        else f"{obs.capacity_bytes_s:.0f} bytes/s (baud / 10)"
    )
    lines += [
        f"  bytes received     {rep.bytes_in_s:.0f} bytes/s (rotors streams at their needed "
        f"rates: {rep.needed_bytes_s:.0f} bytes/s)",
        f"  bytes sent         {rep.bytes_out_s:.0f} bytes/s",
        f"  link capacity      {cap}",
        f"  interfaces         {', '.join(rep.supported) or 'none'}",
        "",
        rep.verdict,
    ]
    return "\n".join(lines)
