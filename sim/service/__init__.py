"""The simulated vehicle process, `mavctl sim`: the plant behind the vehicle link (MAVLink).

* :mod:`sim.service.vehicle`: :class:`~sim.service.vehicle.SimVehicle`, the vehicle without
  I/O (messages and wall times in, messages out): rotor commands, lockstep stepping, the
  watchdog, rotor failures, the trace rows.
* :mod:`sim.service.streams`: the telemetry streams, one encoder per stream in one table.
* :mod:`sim.service.commands`: the MAVLink commands, one handler per MAV_CMD in one table.
* :mod:`sim.service.link`: the runner: the endpoint, the clock and pacing, signals, the
  rate-limited error log.
* :mod:`sim.service.cli`: the command line (prog "mavctl sim").
"""
