"""The plant: the simulated vehicle and the controllers' design models.

Pure library: no I/O, no MAVLink.


* :class:`sim.plant.multirotor.Multirotor`: the full vehicle model of Section II (rigid body,
  rotor dynamics (13), rotor gyroscopic terms (5), ground contact), forces from the physics
  of each rotor.
* :mod:`sim.plant.rigid_body`: what both plants share: the rigid-body state vector
  (r_G, v_G, q_GB, Omega_B), its RK4 step, the whole-step count, the quaternion helpers and
  the levelled attitude of a vehicle at rest.
* :mod:`sim.plant.disturbances`: Fd_G, Td_B sources (uniform random inside the bounds (3), (8);
  sine waves; sums).
* :class:`sim.plant.quanser_rig.QuanserRig`: the Quanser 3-DOF Hover HIL rig (attitude on a
  pivot, simulated translation, encoder-only measurement).
* :mod:`sim.plant.design_models`: the attitude (25)/(27) and position (51)-(52) design models on
  which the paper evaluates each law alone (Figs. 3-4).
"""

from sim.plant.design_models import AttitudeDesignModel, PositionDesignModel
from sim.plant.disturbances import (
    Disturbance,
    NoDisturbance,
    SinusoidalDisturbance,
    Sum,
    UniformDisturbance,
)
from sim.plant.multirotor import Multirotor
from sim.plant.quanser_rig import QuanserRig

__all__ = [
    "AttitudeDesignModel",
    "Disturbance",
    "Multirotor",
    "NoDisturbance",
    "PositionDesignModel",
    "QuanserRig",
    "SinusoidalDisturbance",
    "Sum",
    "UniformDisturbance",
]
