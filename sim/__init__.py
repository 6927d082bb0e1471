"""The simulated vehicle, in two layers.

* :mod:`sim.plant`: the vehicle's physics (multirotor, Quanser rig, disturbances, design
  models). Pure: no I/O, no MAVLink; imports only the paper core's types.
* :mod:`sim.service`: the simulated vehicle process (`mavctl sim`), the plant behind a
  MAVLink interface. Uses the plant, the core and mavctl's link layer.
"""
