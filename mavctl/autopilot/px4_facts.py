"""The read-only parameters that tell a PX4 ground station what vehicle this is.

QGroundControl reads SYS_AUTOSTART at connect to decide whether the airframe is set up
(0 or missing: "Parameters are missing from firmware", Vehicle Setup opens). PX4 keeps one
airframe id per geometry (ROMFS init.d/airframes); `autostart(airframe)` picks PX4's
*generic* airframe of the same geometry from the rotor positions (B = FLU):

    rotors  layout                         SYS_AUTOSTART (PX4 airframe)
    4       X (no rotor on x_B)            4001 Generic Quadcopter (X)
    4       + (a rotor on +x_B)            5001 Generic Quadcopter +
    6       X / +                          6001 Generic Hexacopter X / 7001 Hexacopter +
    8       X / +                          8001 Generic Octocopter X / 9001 Octocopter +
    6, 8    coaxial pairs (same x, y)      11001 Hexa Coaxial / 12001 Octo Coaxial

Other rotor counts have no PX4 generic airframe: 0 (QGC then asks for an airframe, which
is the truth). The Quanser rig is reported by its geometry (4, +: 5001).

The sensor ids (CAL_GYRO0_ID, CAL_ACC0_ID, CAL_MAG0_ID), COM_RC_IN_MODE and RC_MAP_* are
the same for every airframe: their defaults in mavctl.model.schema (qgc block) say why.
"""

from __future__ import annotations

from mavctl.core.config import Airframe

_TOL_M = 1e-6  # two hubs closer than this in x, y share an axis (coaxial) [m]

# (rotor count, layout) -> PX4 SYS_AUTOSTART
_AUTOSTART: dict[tuple[int, str], int] = {
    (4, "x"): 4001,
    (4, "+"): 5001,
    (6, "x"): 6001,
    (6, "+"): 7001,
    (8, "x"): 8001,
    (8, "+"): 9001,
    (6, "coax"): 11001,
    (8, "coax"): 12001,
}


def layout(airframe: Airframe) -> str:
    """ "coax" if the hubs come in pairs on one axis, "+" if one sits on +x_B, else "x"."""
    xy = [(r.position_B_m[0], r.position_B_m[1]) for r in airframe.rotors]
    axes = {(round(x / _TOL_M), round(y / _TOL_M)) for x, y in xy}
    if 2 * len(axes) == len(xy):
        return "coax"
    on_x = any(x > _TOL_M and abs(y) <= _TOL_M for x, y in xy)
    return "+" if on_x else "x"


def autostart(airframe: Airframe) -> int:
    """PX4's SYS_AUTOSTART of the generic airframe of this geometry (module table; 0: none)."""
    return _AUTOSTART.get((airframe.nr, layout(airframe)), 0)


def px4_facts(airframe: Airframe) -> dict[str, int]:
    """The read-only parameters that depend on the airframe, by name."""
    return {"SYS_AUTOSTART": autostart(airframe)}
