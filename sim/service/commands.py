"""The simulated vehicle's MAVLink commands: one handler per MAV_CMD, in one table.

Commands (COMMAND_LONG or COMMAND_INT addressed to this system/component or broadcast)
    MAV_CMD_SET_MESSAGE_INTERVAL  param1 message id, param2 interval [us] (0 default, -1 off)
                                  -> ACCEPTED; UNSUPPORTED for a message id not in the stream
                                  table (:mod:`sim.service.streams`); DENIED for a bad
                                  interval, or for a non-default interval of the state pair
                                  in lockstep (the pair is the clock).
    MAV_CMD_GET_MESSAGE_INTERVAL  -> MESSAGE_INTERVAL + ACCEPTED (UNSUPPORTED if unknown).
    MAV_CMD_REQUEST_MESSAGE       -> ACCEPTED + that message once (UNSUPPORTED if unknown).
    MAV_CMD_INJECT_FAILURE        param1 FAILURE_UNIT_SYSTEM_MOTOR, param2 FAILURE_TYPE_OK
                                  (restore) / OFF (thrust 0) / STUCK (frozen at its current
                                  thrust), param3 motor 1..nr (0: all) -> ACCEPTED; DENIED
                                  for a motor that does not exist; UNSUPPORTED otherwise
                                  (other units or types, the emulated rig). --fail-rotor
                                  schedules the same on sim time.
    anything else                 -> COMMAND_ACK UNSUPPORTED, never silence.

Every handler takes the vehicle (:class:`sim.service.vehicle.SimVehicle`), the command message
and the wall time [s], and returns the replies; :data:`COMMANDS` maps MAV_CMD to handler.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from mavctl.link.dialect import mavlink
from sim.service.streams import Message

if TYPE_CHECKING:
    from sim.service.vehicle import SimVehicle

__all__ = ["COMMANDS", "CommandHandler", "ack"]

CommandHandler = Callable[["SimVehicle", Message, float], list[Message]]


def _message_id(param: float) -> int | None:
    """A command's message-id parameter as an int; None unless a whole number >= 0."""
    if not math.isfinite(param) or param != round(param) or param < 0:
        return None
    return int(param)


def ack(v: SimVehicle, msg: Message, result: int) -> Message:
    """COMMAND_ACK of `msg` with `result` (MAV_RESULT), addressed to its sender."""
    return v.enc.command_ack_encode(
        msg.command, result, 0, 0, msg.get_srcSystem(), msg.get_srcComponent()
    )


def _stream_of(v: SimVehicle, param: float) -> str | None:
    mid = _message_id(param)
    return v.stream_of_message_id.get(mid) if mid is not None else None


def set_message_interval(v: SimVehicle, msg: Message, wall_s: float) -> list[Message]:
    """MAV_CMD_SET_MESSAGE_INTERVAL: param1 message id, param2 interval [us] (0 default,
    -1 off) -> COMMAND_ACK."""
    return [ack(v, msg, _set_interval(v, msg.param1, msg.param2))]


def _set_interval(v: SimVehicle, param1: float, param2: float) -> int:
    name = _stream_of(v, param1)
    if name not in v.schedules:
        return mavlink.MAV_RESULT_UNSUPPORTED
    if not math.isfinite(param2) or param2 != round(param2) or param2 < -1:
        return mavlink.MAV_RESULT_DENIED
    if param2 > 2**31 - 1:  # MESSAGE_INTERVAL.interval_us is an int32: could not be told
        return mavlink.MAV_RESULT_DENIED
    iv = int(param2)
    if name == "STATE" and v.lockstep:
        return mavlink.MAV_RESULT_ACCEPTED if iv == 0 else mavlink.MAV_RESULT_DENIED
    sched = v.schedules[name]
    sched.interval_us = v.default_intervals_us[name] if iv == 0 else iv
    sched.next_us = v.t_us  # due at the next publication
    return mavlink.MAV_RESULT_ACCEPTED


def get_message_interval(v: SimVehicle, msg: Message, wall_s: float) -> list[Message]:
    """MAV_CMD_GET_MESSAGE_INTERVAL -> MESSAGE_INTERVAL + COMMAND_ACK."""
    mid = _message_id(msg.param1)
    iv = v.interval_us(mid) if mid is not None else None
    if iv is None:
        return [ack(v, msg, mavlink.MAV_RESULT_UNSUPPORTED)]
    return [v.enc.message_interval_encode(mid, iv), ack(v, msg, mavlink.MAV_RESULT_ACCEPTED)]


def request_message(v: SimVehicle, msg: Message, wall_s: float) -> list[Message]:
    """MAV_CMD_REQUEST_MESSAGE -> COMMAND_ACK + that stream's message(s) once."""
    name = _stream_of(v, msg.param1)
    if name not in v.schedules:
        return [ack(v, msg, mavlink.MAV_RESULT_UNSUPPORTED)]
    return [ack(v, msg, mavlink.MAV_RESULT_ACCEPTED), *v.emit(name, wall_s)]


def inject_failure(v: SimVehicle, msg: Message, wall_s: float) -> list[Message]:
    """MAV_CMD_INJECT_FAILURE (PX4's failure injection) -> COMMAND_ACK."""
    return [ack(v, msg, _inject_failure(v, msg.param1, msg.param2, msg.param3))]


def _inject_failure(v: SimVehicle, unit: float, kind: float, instance: float) -> int:
    """Unit FAILURE_UNIT_SYSTEM_MOTOR, type OK (restore), OFF (thrust 0) or STUCK (thrust
    frozen at its current value), instance = motor number 1..nr (0 = all)."""
    A = mavlink
    if unit != A.FAILURE_UNIT_SYSTEM_MOTOR or v.rig is not None:
        return A.MAV_RESULT_UNSUPPORTED
    if kind not in (A.FAILURE_TYPE_OK, A.FAILURE_TYPE_OFF, A.FAILURE_TYPE_STUCK):
        return A.MAV_RESULT_UNSUPPORTED
    if not (math.isfinite(instance) and instance == round(instance)):
        return A.MAV_RESULT_DENIED
    n = int(instance)
    if not 0 <= n <= v.nr:
        return A.MAV_RESULT_DENIED
    for i in range(1, v.nr + 1) if n == 0 else (n,):
        if kind == A.FAILURE_TYPE_OK:
            v.plant.restore_rotor(i - 1)
        else:
            v.fail_rotor(i, 0.0 if kind == A.FAILURE_TYPE_OFF else None)
    return A.MAV_RESULT_ACCEPTED


COMMANDS: dict[int, CommandHandler] = {
    mavlink.MAV_CMD_SET_MESSAGE_INTERVAL: set_message_interval,
    mavlink.MAV_CMD_GET_MESSAGE_INTERVAL: get_message_interval,
    mavlink.MAV_CMD_REQUEST_MESSAGE: request_message,
    mavlink.MAV_CMD_INJECT_FAILURE: inject_failure,
}
