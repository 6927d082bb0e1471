"""The simulated autopilots of `mavctl sim --autopilot`: one row per personality.

``none`` is today's vehicle (:class:`~sim.service.vehicle.SimVehicle`: the state out, rotor
commands in); ``px4`` a PX4 multicopter towards a companion computer
(:class:`~sim.service.px4_personality.Px4Vehicle`: SET_ATTITUDE_TARGET in OFFBOARD);
``ardupilot`` ArduCopter (:class:`~sim.service.ardupilot_personality.ArduCopterVehicle`:
SET_ATTITUDE_TARGET in GUIDED / GUIDED_NOGPS).
"""

from __future__ import annotations

from dataclasses import dataclass

from sim.service.ardupilot_personality import ArduCopterVehicle
from sim.service.px4_personality import Px4Vehicle
from sim.service.vehicle import SimVehicle

__all__ = ["AUTOPILOTS", "Autopilot"]


@dataclass(frozen=True)
class Autopilot:
    """A personality: its vehicle class and the CLI defaults it changes (None: the generic
    ones): dt in lockstep [s], dt in real time [s], the state pair's rate [Hz]."""

    vehicle: type[SimVehicle]
    lockstep_dt_s: float | None = None
    real_time_dt_s: float | None = None
    state_rate_hz: float | None = None


AUTOPILOTS: dict[str, Autopilot] = {
    "none": Autopilot(SimVehicle),
    # lockstep: the companion's position period (100 Hz); real time: 1 ms steps, the state
    # at PX4's ONBOARD rate of ATTITUDE_QUATERNION
    "px4": Autopilot(Px4Vehicle, lockstep_dt_s=0.01, real_time_dt_s=0.001, state_rate_hz=50.0),
    # ArduCopter's 400 Hz loop: lockstep 4 cycles a step (the companion's 100 Hz), real time
    # one; the state at 50 Hz (ArduPilot's SRx_EXTRA1 / _POSITION are set by the companion)
    "ardupilot": Autopilot(
        ArduCopterVehicle, lockstep_dt_s=0.01, real_time_dt_s=0.0025, state_rate_hz=50.0
    ),
}
