"""What a (re)started controller may do with the vehicle it finds, and what a vehicle whose
clock went back is: the decisions, pure (mavctl.service.app asks and acts on them).

A controller that starts (or restarts after a crash) does not know whether the vehicle is
flying. Until it knows the vehicle's armed state (HEARTBEAT base_mode SAFETY_ARMED) and
whether it is airborne (EXTENDED_SYS_STATE.landed_state), it sends nothing that could
change the rotors: no HIL_ACTUATOR_CONTROLS at all, armed or not. It asks for both with
COMMAND_LONG MAV_CMD_REQUEST_MESSAGE every STATE_REQUEST_S of wall time, rather than
relying on the vehicle to volunteer them, and decides (:func:`start_decision`):

- armed, or airborne (also disarmed: its watchdog cut the rotors while no controller
  commanded them): take over armed, in Hold at the current position;
- disarmed and on the ground: start as usual, disarmed;
- nothing certain after TAKEOVER_WAIT_S: what is known decides (armed or airborne: take
  over); otherwise start disarmed with a STATUSTEXT. A vehicle that has sent no HEARTBEAT for
  two of MAVLink's 1 Hz periods, though asked ten times, is not one in flight under this
  controller; a disarmed command is the zero rotor command its watchdog gives anyway.

A reboot (:func:`reboot_decision`): the vehicle's state time going back by more than
REBOOT_TIME_BACK_S while the controller is armed makes the controller ask again, sending
no rotor command meanwhile. Still armed or airborne: the flight goes on (the same vehicle).
Disarmed and on the ground, or silent for TAKEOVER_WAIT_S: it rebooted; the controller
disarms and a new arm command is required (as PX4 requires after a reboot), never a
fresh vehicle spun up unasked.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from mavctl.link.dialect import mavlink

TAKEOVER_WAIT_S = 2.0  # wait this long (wall) for the vehicle's armed and landed states [s]
STATE_REQUEST_S = 0.1  # while waiting, ask (REQUEST_MESSAGE) again this often (wall) [s]
REBOOT_TIME_BACK_S = 0.1  # vehicle time going back more than this: it may have rebooted [s]
# (the state checker follows a time jump only once two consistent samples confirm it, so a
# reordered sample never gets here)

REQUESTED_MESSAGES = (mavlink.MAVLINK_MSG_ID_HEARTBEAT, mavlink.MAVLINK_MSG_ID_EXTENDED_SYS_STATE)


class Takeover(Enum):
    """What the controller does with the vehicle it found."""

    WAIT = "wait"  # ask again; no rotor command yet
    TAKE_OVER = "take over"  # arm (if not armed) and hold where it is
    START = "start"  # a vehicle on the ground: command it as usual (disarmed at start)
    REBOOTED = "rebooted"  # its clock went back and it is disarmed and landed: disarm


@dataclass(frozen=True)
class VehicleReport:
    """What the vehicle said of itself since the controller asked; None: not heard."""

    armed: bool | None  # HEARTBEAT base_mode & MAV_MODE_FLAG_SAFETY_ARMED
    landed_state: int | None  # EXTENDED_SYS_STATE.landed_state (MAV_LANDED_STATE)

    @property
    def airborne(self) -> bool | None:
        """True in the air (taking off, flying, landing); None if unknown or UNDEFINED."""
        if self.landed_state in (None, mavlink.MAV_LANDED_STATE_UNDEFINED):
            return None
        return self.landed_state != mavlink.MAV_LANDED_STATE_ON_GROUND

    @property
    def flying(self) -> bool:
        """Armed or airborne, as far as it said."""
        return bool(self.armed) or bool(self.airborne)


def _decide(report: VehicleReport, waited_s: float, grounded: Takeover) -> Takeover:
    """Any sign of flight takes over; `grounded` once it said disarmed and on the ground,
    or once TAKEOVER_WAIT_S passed without a sign of flight."""
    if report.flying:
        return Takeover.TAKE_OVER
    if report.armed is not None and report.airborne is not None:
        return grounded
    return Takeover.WAIT if waited_s < TAKEOVER_WAIT_S else grounded


def start_decision(report: VehicleReport, waited_s: float) -> Takeover:
    """A (re)started controller, `waited_s` [s] (wall) after the vehicle's first state."""
    return _decide(report, waited_s, Takeover.START)


def reboot_decision(report: VehicleReport, waited_s: float) -> Takeover:
    """An armed controller whose vehicle's clock went back, `waited_s` [s] (wall) ago
    (TAKE_OVER here: the same flight, on with it)."""
    return _decide(report, waited_s, Takeover.REBOOTED)
