"""The vehicle link: what the controller and the vehicle (simulated or real) say to each other.

Both processes encode and decode through this module, so the two sides cannot disagree.

Vehicle -> controller, one state sample at vehicle time t:
    ATTITUDE_QUATERNION  time_boot_ms, q (NED <- FRD), body rates (FRD) [rad/s]
    LOCAL_POSITION_NED   the same time_boot_ms, x y z [m], vx vy vz [m/s] (NED)
  or, alternatively, HIL_STATE_QUATERNION (time_usec, attitude, rates, lat/lon/alt about
  the home origin, velocity in cm/s). A rate field sent as NaN means "not measured".

Controller -> vehicle:
    HIL_ACTUATOR_CONTROLS  time_usec = t of the state sample it answers [us];
                           controls[i] = u_i / u_max in [0, 1] for rotor i (the airframe's
                           rotor order; unused entries 0); mode has MAV_MODE_FLAG_SAFETY_ARMED
                           when armed (disarmed: the rotors stop); flags bit 0 = lockstep.
  SET_ACTUATOR_CONTROL_TARGET (group 0, controls in [0, 1]) is accepted by the vehicle too.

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
HIL_ACTUATOR_CONTROLS with time_usec = t_k and the lockstep flag arrives. The state pair
carries time_boot_ms, so a lockstep step is a whole number of milliseconds.

Frames are converted only through mavctl.link.frames.
"""

from __future__ import annotations

import math
import select
import time
from typing import NamedTuple

from mavctl.core.state import VehicleState  # noqa: E402
from mavctl.link import fastlink  # noqa: E402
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


def send_state(mav, t_s: float, state: VehicleState) -> None:
    """Send one state sample (ATTITUDE_QUATERNION + LOCAL_POSITION_NED) at vehicle time t_s."""
    t_ms = int(round(t_s * 1000.0))
    q = quat_ned_frd_from_gb(state.q_GB)
    w = vec_frd_from_flu(state.Omega_B)
    r = vec_ned_from_g(state.r_G)
    v = vec_ned_from_g(state.v_G)
    mav.attitude_quaternion_send(t_ms, q[0], q[1], q[2], q[3], w[0], w[1], w[2])
    mav.local_position_ned_send(t_ms, r[0], r[1], r[2], v[0], v[1], v[2])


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
    """HIL_ACTUATOR_CONTROLS or SET_ACTUATOR_CONTROL_TARGET (group 0) -> RotorCommand.

    Returns None for anything else. Non-finite controls become 0 (rotor stopped); values
    are clipped to [0, 1].
    """
    kind = msg.get_type()
    if kind == "HIL_ACTUATOR_CONTROLS":
        armed = bool(msg.mode & ARMED_FLAG)
        lockstep = bool(msg.flags & LOCKSTEP_FLAG)
    elif kind == "SET_ACTUATOR_CONTROL_TARGET" and msg.group_mlx == 0:
        armed, lockstep = True, False
    else:
        return None
    controls = tuple(
        0.0 if not c > 0.0 else 1.0 if c > 1.0 else float(c) for c in msg.controls[:nr]
    )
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

    ATTITUDE_QUATERNION and LOCAL_POSITION_NED are paired by their time_boot_ms; a
    HIL_STATE_QUATERNION is a complete sample by itself. `feed` returns the new state when
    a sample completes, else None; a complete sample that is not finite (attitude, position
    or velocity) is dropped and noted in `rejected`. Rates sent as NaN (not measured) are
    reported in `rates_measured` and passed on as 0 (the controller then estimates them).
    """

    def __init__(self, home: Home | None = None) -> None:
        self.home = home
        self._att = None
        self._pos = None
        self.rates_measured = True
        self.last: VehicleState | None = None
        # (t_s, reason) of the last complete sample dropped as not finite; the caller
        # clears it once handled
        self.rejected: tuple[float, str] | None = None

    def feed(self, msg) -> VehicleState | None:
        kind = msg.get_type()
        if kind == "ATTITUDE_QUATERNION":
            self._att = msg
        elif kind == "LOCAL_POSITION_NED":
            self._pos = msg
        elif kind == "HIL_STATE_QUATERNION" and self.home is not None:
            return self._from_hil_state(msg)
        else:
            return None
        a, p = self._att, self._pos
        if a is None or p is None or a.time_boot_ms != p.time_boot_ms:
            return None
        self._att = self._pos = None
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
