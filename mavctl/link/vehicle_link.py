"""The vehicle link: what the controller and the vehicle (simulated or real) say to each other.

Both processes encode and decode through this module, so the two sides cannot disagree. The
link has two profiles (LinkProfile), chosen by the connection string (`link_profile`):
DATAGRAM for UDP and TCP, SERIAL for "DEVICE,BAUD", where the bytes have to fit the line.

Vehicle -> controller, one state sample at vehicle time t (the same time_boot_ms [ms]):
    ATTITUDE_QUATERNION  q (NED <- FRD), body rates (FRD) [rad/s]; every state
    LOCAL_POSITION_NED   x y z [m], vx vy vz [m/s] (NED)
      DATAGRAM: with every state, after the attitude (a pair, matched by time, either order)
      SERIAL:   at SERIAL_POSITION_RATE_HZ (100 Hz, the position loop's rate at the flight
                gains) on vehicle time, sent before the attitude of the same t; the
                controller holds the latest position not newer than the attitude, so a
                sample between position samples carries the last one (StateAssembler,
                hold_position). A lockstep re-send between position samples repeats the
                last position unchanged (sim.service.vehicle).
  or, alternatively, HIL_STATE_QUATERNION (time_usec, attitude, rates, lat/lon/alt about
  the home origin, velocity in cm/s). A rate field sent as NaN means "not measured".

Controller -> vehicle, one rotor command per state sample (the attitude rate):
    DATAGRAM: HIL_ACTUATOR_CONTROLS  time_usec = t of the state sample it answers [us];
        controls[i] = u_i / u_max in [0, 1] for rotor i (the airframe's rotor order;
        unused entries 0); mode has MAV_MODE_FLAG_SAFETY_ARMED when armed (disarmed: the
        rotors stop); flags bit 0 = lockstep.
    SERIAL: ACTUATOR_OUTPUT_STATUS, the compact command  time_usec as above [us];
        actuator[i] = u_i / u_max in [0, 1] (unused entries 0, trimmed off the frame);
        active = the rotors' bits (1 << nr) - 1 when armed, none when disarmed (the rotors
        stop), bit 31 (OUTPUT_LOCKSTEP_BIT, no rotor) = lockstep. Its fields are ordered
        time, active, actuator: MAVLink 2 trims the unused outputs, 12 + 4 nr payload
        bytes, where HIL_ACTUATOR_CONTROLS always packs all 81 (its non-zero mode is last).
  The vehicle accepts either on any link, and SET_ACTUATOR_CONTROL_TARGET (group 0,
  controls in [0, 1]) too.

Byte rates (mavctl.link.bandwidth: MAVLink 2 frames as pymavlink packs them, 12 bytes of
framing, trailing zeros trimmed), flight gains (attitude 1 kHz, position 100 Hz), quad_x:
    frames: ATTITUDE_QUATERNION 44 B, LOCAL_POSITION_NED 40 B, HIL_ACTUATOR_CONTROLS 93 B,
    ACTUATOR_OUTPUT_STATUS command 24 + 4 nr B (quad 40, hexa 48, octo 56)
    DATAGRAM  out 93.3 kB/s (HIL_ACTUATOR_CONTROLS, HEARTBEAT, TIMESYNC); in: the state
              84 kB/s, with `mavctl sim`'s telemetry (HIGHRES_IMU 250 Hz, ATTITUDE and
              ACTUATOR_OUTPUT_STATUS 50 Hz, ...) 112.7 kB/s at most
    SERIAL    out 40.3 kB/s (octo 56.3); in: the state 48 kB/s, with the telemetry
              (HIGHRES_IMU at 50 Hz on a serial link) 61.7 kB/s at most
A 921600-baud line with 8N1 carries 92.16 kB/s each way: SERIAL uses 44 % out (octo 61 %)
and at most 67 % in. Both processes compute what they send (`controller_flows`,
`state_flows`) and refuse a serial line that cannot carry it
(bandwidth.serial_refusal).

Attitude interface (`mavctl run --vehicle-interface attitude`, to an autopilot's own
attitude and rate loops, PX4 OFFBOARD / ArduPilot GUIDED_NOGPS):
    SET_ATTITUDE_TARGET    time_boot_ms = t of the state sample it answers [ms];
                           q = attitude command (NED <- FRD, as ATTITUDE_QUATERNION);
                           body_roll/pitch/yaw_rate = feed-forward body rates (FRD) [rad/s];
                           thrust = normalised collective thrust in [0, 1]; type_mask 0
                           (attitude, rates and thrust all used). The vehicle reports what
                           it flies in ATTITUDE_TARGET. In lockstep the vehicle advances one
                           step when the SET_ATTITUDE_TARGET of time_boot_ms = t_k arrives.

Lockstep: the vehicle publishes the state at t_k and advances one step only after the
rotor command with time_usec = t_k and the lockstep flag arrives. The state carries
time_boot_ms, so a lockstep step is a whole number of milliseconds.

Frames are converted only through mavctl.link.frames.
"""

from __future__ import annotations

import math
import select
import time
from typing import NamedTuple

from mavctl.core.state import VehicleState  # noqa: E402
from mavctl.link import fastlink  # noqa: E402
from mavctl.link.bandwidth import Flow, frame_bytes, serial_baud  # noqa: E402
from mavctl.link.dialect import mavlink  # noqa: E402
from mavctl.link.frames import (  # noqa: E402
    quat_gb_from_ned_frd,
    quat_ned_frd_from_gb,
    vec_flu_from_frd,
    vec_frd_from_flu,
    vec_g_from_ned,
    vec_ned_from_g,
)
from mavctl.link.geodesy import Home, ned_from_global  # noqa: E402

LOCKSTEP_FLAG = 1  # HIL_ACTUATOR_CONTROLS.flags bit 0
ARMED_FLAG = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
N_CONTROLS = 16  # HIL_ACTUATOR_CONTROLS.controls length
N_OUTPUTS = 32  # ACTUATOR_OUTPUT_STATUS.actuator length
OUTPUT_LOCKSTEP_BIT = 1 << 31  # ACTUATOR_OUTPUT_STATUS.active bit 31 (no rotor): lockstep
# SET_ATTITUDE_TARGET.type_mask bits (ATTITUDE_TARGET_TYPEMASK)
RATE_IGNORE_BITS = (
    mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_ROLL_RATE_IGNORE,
    mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_PITCH_RATE_IGNORE,
    mavlink.ATTITUDE_TARGET_TYPEMASK_BODY_YAW_RATE_IGNORE,
)
THRUST_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_THROTTLE_IGNORE
ATTITUDE_IGNORE = mavlink.ATTITUDE_TARGET_TYPEMASK_ATTITUDE_IGNORE


class RotorCommand(NamedTuple):
    """A decoded rotor command: t_us answers the state at that vehicle time [us]."""

    t_us: int
    controls: tuple[float, ...]
    armed: bool
    lockstep: bool


def send_state(
    mav, t_s: float, state: VehicleState, position: bool = True, position_first: bool = False
) -> None:
    """Send one state sample at vehicle time t_s: ATTITUDE_QUATERNION, and
    LOCAL_POSITION_NED if `position` (after it; before it with position_first, as a vehicle
    sending the position at a lower rate does, so that a receiver holding the position has
    it when the attitude completes the sample)."""
    t_ms = int(round(t_s * 1000.0))
    q = quat_ned_frd_from_gb(state.q_GB)
    w = vec_frd_from_flu(state.Omega_B)
    r = vec_ned_from_g(state.r_G)
    v = vec_ned_from_g(state.v_G)

    def send_position() -> None:
        mav.local_position_ned_send(t_ms, r[0], r[1], r[2], v[0], v[1], v[2])

    if position and position_first:
        send_position()
    mav.attitude_quaternion_send(t_ms, q[0], q[1], q[2], q[3], w[0], w[1], w[2])
    if position and not position_first:
        send_position()


def _hil_actuator_controls(enc, t_us: int, controls, armed: bool, lockstep: bool):
    padded = list(controls) + [0.0] * (N_CONTROLS - len(controls))
    mode, flags = ARMED_FLAG if armed else 0, LOCKSTEP_FLAG if lockstep else 0
    return enc.hil_actuator_controls_encode(int(t_us), padded, mode, flags)


def _actuator_output_status(enc, t_us: int, controls, armed: bool, lockstep: bool):
    active = ((1 << len(controls)) - 1) if armed else 0
    padded = list(controls) + [0.0] * (N_OUTPUTS - len(controls))
    return enc.actuator_output_status_encode(
        int(t_us), active | (OUTPUT_LOCKSTEP_BIT if lockstep else 0), padded
    )


# the command message by name -> its encoder (enc, t_us, controls, armed, lockstep)
COMMAND_ENCODERS = {
    "HIL_ACTUATOR_CONTROLS": _hil_actuator_controls,
    "ACTUATOR_OUTPUT_STATUS": _actuator_output_status,
}


def rotor_command_message(
    enc, t_us: int, controls: tuple[float, ...], armed: bool, lockstep: bool, kind: str
):
    """The rotor command `kind` (a COMMAND_ENCODERS name) for the state at t_us [us];
    controls in [0, 1], one per rotor."""
    return COMMAND_ENCODERS[kind](enc, t_us, controls, armed, lockstep)


def send_rotor_commands(
    mav, t_us: int, controls: tuple[float, ...], armed: bool, lockstep: bool
) -> None:
    """Send HIL_ACTUATOR_CONTROLS for the state at t_us; controls in [0, 1]."""
    padded = list(controls) + [0.0] * (N_CONTROLS - len(controls))
    mode, flags = ARMED_FLAG if armed else 0, LOCKSTEP_FLAG if lockstep else 0
    if isinstance(mav, mavlink.MAVLink):  # a real link: the fast pack (mavctl.link.fastlink)
        fastlink.send(mav, mav.hil_actuator_controls_encode(int(t_us), padded, mode, flags))
    else:  # anything with the pymavlink x_send interface (test doubles, outboxes)
        mav.hil_actuator_controls_send(int(t_us), padded, mode, flags)


def decode_rotor_commands(msg, nr: int) -> RotorCommand | None:
    """HIL_ACTUATOR_CONTROLS, ACTUATOR_OUTPUT_STATUS (the compact command) or
    SET_ACTUATOR_CONTROL_TARGET (group 0) -> RotorCommand.

    Returns None for anything else. Non-finite controls become 0 (rotor stopped); values
    are clipped to [0, 1].
    """
    kind = msg.get_type()
    if kind == "HIL_ACTUATOR_CONTROLS":
        armed = bool(msg.mode & ARMED_FLAG)
        lockstep = bool(msg.flags & LOCKSTEP_FLAG)
        values = msg.controls
    elif kind == "ACTUATOR_OUTPUT_STATUS":  # the compact command (module docstring)
        armed = bool(msg.active & ~OUTPUT_LOCKSTEP_BIT)
        lockstep = bool(msg.active & OUTPUT_LOCKSTEP_BIT)
        values = msg.actuator
    elif kind == "SET_ACTUATOR_CONTROL_TARGET" and msg.group_mlx == 0:
        armed, lockstep, values = True, False, msg.controls
    else:
        return None
    controls = tuple(0.0 if not c > 0.0 else 1.0 if c > 1.0 else float(c) for c in values[:nr])
    return RotorCommand(int(msg.time_usec), controls, armed, lockstep)


class AttitudeTarget(NamedTuple):
    """An attitude-level command in the paper's frames: t_ms answers the state at that
    vehicle time [ms]; q_GB the attitude command (G NWU <- B FLU); Omega_B the body-rate
    feed-forward (FLU) [rad/s]; thrust the normalised collective thrust in [0, 1]."""

    t_ms: int
    q_GB: tuple[float, float, float, float]
    Omega_B: tuple[float, float, float]
    thrust: float


def attitude_target_message(enc, target_system: int, target_component: int, cmd: AttitudeTarget):
    """SET_ATTITUDE_TARGET for `cmd` (frames converted here, via mavctl.link.frames)."""
    q = quat_ned_frd_from_gb(cmd.q_GB)
    w = vec_frd_from_flu(cmd.Omega_B)
    thrust = 0.0 if not cmd.thrust > 0.0 else 1.0 if cmd.thrust > 1.0 else float(cmd.thrust)
    return enc.set_attitude_target_encode(
        int(cmd.t_ms), target_system, target_component, 0, list(q), w[0], w[1], w[2], thrust
    )


def decode_attitude_target(msg) -> AttitudeTarget | None:
    """SET_ATTITUDE_TARGET (type_mask 0: attitude, rates, thrust) -> AttitudeTarget; None
    for anything else, for a quaternion that is not one, or for non-finite fields. Bits
    of type_mask set (a field to ignore) make that field 0 (rates) or the call None
    (attitude, thrust: an attitude-level vehicle needs both). Thrust clipped to [0, 1]."""
    if msg.get_type() != "SET_ATTITUDE_TARGET":
        return None
    mask = int(msg.type_mask)
    if mask & (ATTITUDE_IGNORE | THRUST_IGNORE):
        return None
    q = tuple(float(c) for c in msg.q)
    n = math.sqrt(sum(c * c for c in q))
    rates = tuple(
        0.0 if mask & bit else float(x)
        for bit, x in zip(
            RATE_IGNORE_BITS,
            (msg.body_roll_rate, msg.body_pitch_rate, msg.body_yaw_rate),
            strict=True,
        )
    )
    if not (math.isfinite(n) and n > 0.5 and all(math.isfinite(x) for x in rates)):
        return None
    if not math.isfinite(msg.thrust):
        return None
    thrust = min(max(float(msg.thrust), 0.0), 1.0)
    q_GB = quat_gb_from_ned_frd(tuple(c / n for c in q))
    return AttitudeTarget(int(msg.time_boot_ms), q_GB, vec_flu_from_frd(rates), thrust)


def _finite_or_zero(x: float) -> float:
    return x if math.isfinite(x) else 0.0


class StateAssembler:
    """Builds one consistent VehicleState from the vehicle's state messages.

    Pairs (hold_position False, the default): ATTITUDE_QUATERNION and LOCAL_POSITION_NED
    are paired by their time_boot_ms, in either order. Held position (hold_position True,
    a serial vehicle link, where the position comes at the position rate): every
    ATTITUDE_QUATERNION completes a sample with the latest LOCAL_POSITION_NED not newer
    than it (the vehicle sends the position first when both are due). A
    HIL_STATE_QUATERNION is a complete sample by itself. `feed` returns the new state when
    a sample completes, else None; a complete sample that is not finite (attitude, position
    or velocity) is dropped and noted in `rejected`. Rates sent as NaN (not measured) are
    reported in `rates_measured` and passed on as 0 (the controller then estimates them).
    """

    def __init__(self, home: Home | None = None, hold_position: bool = False) -> None:
        self.home = home
        self.hold_position = hold_position
        self._att = None  # pairs: an attitude waiting for its position
        self._pos = None  # pairs: a position waiting for its attitude; held: the latest
        self.rates_measured = True
        self.last: VehicleState | None = None
        # (t_s, reason) of the last complete sample dropped as not finite; the caller
        # clears it once handled
        self.rejected: tuple[float, str] | None = None

    def feed(self, msg) -> VehicleState | None:
        kind = msg.get_type()
        if kind == "HIL_STATE_QUATERNION" and self.home is not None:
            return self._from_hil_state(msg)
        if self.hold_position:
            return self._feed_held(kind, msg)
        if kind == "ATTITUDE_QUATERNION":
            self._att = msg
        elif kind == "LOCAL_POSITION_NED":
            self._pos = msg
        else:
            return None
        a, p = self._att, self._pos
        if a is None or p is None or a.time_boot_ms != p.time_boot_ms:
            return None
        self._att = self._pos = None
        return self._from_pair(a, p)

    def _feed_held(self, kind: str, msg) -> VehicleState | None:
        if kind == "LOCAL_POSITION_NED":
            if self._pos is None or msg.time_boot_ms >= self._pos.time_boot_ms:
                self._pos = msg  # a late (reordered) older position is not taken
            return None
        p = self._pos
        if kind != "ATTITUDE_QUATERNION" or p is None or p.time_boot_ms > msg.time_boot_ms:
            return None
        return self._from_pair(msg, p)

    def _from_pair(self, a, p) -> VehicleState | None:
        """The sample at a's time from an ATTITUDE_QUATERNION a and a LOCAL_POSITION_NED p."""
        rates = (a.rollspeed, a.pitchspeed, a.yawspeed)
        self.rates_measured = all(math.isfinite(x) for x in rates)
        q = (a.q1, a.q2, a.q3, a.q4)
        n = math.sqrt(sum(c * c for c in q))
        if not (math.isfinite(n) and n > 0.5):
            self.rejected = (a.time_boot_ms * 1e-3, "attitude not a quaternion")
            return None  # not an attitude: drop the sample
        state = VehicleState(
            t_s=a.time_boot_ms * 1e-3,
            r_G=vec_g_from_ned((p.x, p.y, p.z)),
            v_G=vec_g_from_ned((p.vx, p.vy, p.vz)),
            q_GB=quat_gb_from_ned_frd(tuple(c / n for c in q)),
            Omega_B=vec_flu_from_frd(tuple(_finite_or_zero(x) for x in rates)),
        )
        if not all(math.isfinite(x) for x in state.r_G + state.v_G):
            self.rejected = (state.t_s, "position or velocity not finite")
            return None
        self.last = state
        return state

    def _from_hil_state(self, m) -> VehicleState | None:
        rates = (m.rollspeed, m.pitchspeed, m.yawspeed)
        self.rates_measured = all(math.isfinite(x) for x in rates)
        north, east, down = ned_from_global(self.home, m.lat * 1e-7, m.lon * 1e-7, m.alt * 1e-3)
        q = tuple(m.attitude_quaternion)
        n = math.sqrt(sum(c * c for c in q))
        if not (math.isfinite(n) and n > 0.5):
            self.rejected = (m.time_usec * 1e-6, "attitude not a quaternion")
            return None
        state = VehicleState(
            t_s=m.time_usec * 1e-6,
            r_G=vec_g_from_ned((north, east, down)),
            v_G=vec_g_from_ned((m.vx * 0.01, m.vy * 0.01, m.vz * 0.01)),
            q_GB=quat_gb_from_ned_frd(tuple(c / n for c in q)),
            Omega_B=vec_flu_from_frd(tuple(_finite_or_zero(x) for x in rates)),
        )
        if not all(math.isfinite(x) for x in state.r_G + state.v_G):
            self.rejected = (state.t_s, "position or velocity not finite")
            return None
        self.last = state
        return state


def wait_readable(fds: list, timeout_s: float, poll_s: float = 0.0) -> bool:
    """Wait up to timeout_s [s] for one of the file descriptors to be readable.

    poll_s [s]: first poll without sleeping for up to this long (lockstep: the answer to a
    datagram comes back within a fraction of a millisecond, and waking a sleeping process
    costs far more than that on a virtual machine's idle CPU), then sleep in select().
    Returns True if something is readable (False on timeout or a select error).
    """
    if not fds:
        time.sleep(max(0.0, timeout_s))
        return False
    try:
        if poll_s > 0.0:
            end = time.monotonic() + min(poll_s, timeout_s)
            while True:
                if select.select(fds, [], [], 0.0)[0]:
                    return True
                if time.monotonic() >= end:
                    break
            timeout_s -= poll_s
        return bool(timeout_s > 0.0 and select.select(fds, [], [], timeout_s)[0])
    except (OSError, ValueError):
        time.sleep(min(max(0.0, timeout_s), 0.01))
        return False


# ---------------------------------------------------------------------- the byte rates

SERIAL_POSITION_RATE_HZ = 100.0  # serial: LOCAL_POSITION_NED at the position loop's rate
# a representative sample: every field non-zero, so nothing is trimmed that a flight keeps
_SAMPLE = VehicleState(
    t_s=12.345,
    r_G=(1.5, -2.5, 3.5),
    v_G=(0.25, -0.5, 0.75),
    q_GB=(0.9, 0.1, -0.2, 0.3),
    Omega_B=(0.1, -0.2, 0.3),
)
_ENC = mavlink.MAVLink(None, 1, 1)


class LinkProfile(NamedTuple):
    """How the vehicle link is spoken on one kind of transport (module docstring)."""

    command: str  # the rotor command message (a COMMAND_ENCODERS name)
    hold_position: bool  # the controller holds the position between position samples
    position_rate_hz: float | None  # the vehicle's LOCAL_POSITION_NED rate; None: every state


DATAGRAM = LinkProfile("HIL_ACTUATOR_CONTROLS", False, None)  # UDP, TCP
SERIAL = LinkProfile("ACTUATOR_OUTPUT_STATUS", True, SERIAL_POSITION_RATE_HZ)  # "DEVICE,BAUD"


def link_profile(url: str) -> LinkProfile:
    """The profile of a pymavlink connection string: SERIAL for "DEVICE,BAUD", else
    DATAGRAM."""
    return SERIAL if serial_baud(url) is not None else DATAGRAM


def state_flows(state_rate_hz: float, position_rate_hz: float) -> list[Flow]:
    """The state messages [B/s]: ATTITUDE_QUATERNION at state_rate_hz, LOCAL_POSITION_NED
    at position_rate_hz [Hz] (frames of a sample with every field non-zero)."""
    box: list = []

    class _Box:
        def __getattr__(self, name):
            encode = getattr(_ENC, name[: -len("_send")] + "_encode")
            return lambda *a: box.append(encode(*a))

    send_state(_Box(), _SAMPLE.t_s, _SAMPLE, position_first=True)
    pos, att = box
    return [
        Flow("LOCAL_POSITION_NED", frame_bytes(pos), position_rate_hz),
        Flow("ATTITUDE_QUATERNION", frame_bytes(att), state_rate_hz),
    ]


def controller_flows(nr: int, command_rate_hz: float, kind: str) -> list[Flow]:
    """What the controller sends on the vehicle link [B/s]: the rotor command `kind` for nr
    rotors (each at 0.5: none trimmed), or SET_ATTITUDE_TARGET (the attitude interface),
    at command_rate_hz [Hz], and the runner's HEARTBEAT (1 Hz) and TIMESYNC request
    (10 Hz)."""
    if kind == "SET_ATTITUDE_TARGET":
        target = AttitudeTarget(12_345, _SAMPLE.q_GB, _SAMPLE.Omega_B, 0.5)
        cmd = attitude_target_message(_ENC, 1, 1, target)
    else:
        cmd = rotor_command_message(_ENC, 12_345_000, (0.5,) * nr, True, True, kind)
    heartbeat = _ENC.heartbeat_encode(mavlink.MAV_TYPE_GCS, mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
    timesync = _ENC.timesync_encode(0, 1_700_000_000_000_000_000)
    return [
        Flow(kind, frame_bytes(cmd), command_rate_hz),
        Flow("HEARTBEAT", frame_bytes(heartbeat), 1.0),
        Flow("TIMESYNC", frame_bytes(timesync), 10.0),
    ]
