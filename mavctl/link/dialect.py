"""The MAVLink dialect every link uses (MAVLink 2, common), and how links are opened.

Importing this module selects MAVLink 2 for pymavlink (MAVLINK20=1) before pymavlink is
imported; every other module takes ``mavlink`` and ``mavutil`` from here.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")  # MAVLink 2 on every link

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

__all__ = ["mav_type_for", "mavlink", "mavutil", "open_link"]


def open_link(url: str, source_system: int, source_component: int, **kw) -> mavutil.mavfile:
    """A pymavlink connection from a mavutil string (udpin:, udpout:, tcp:, tcpin:, serial).

    Serial devices are written "DEVICE,BAUD" (e.g. /dev/ttyUSB0,921600), as pymavlink users
    know them.
    """
    if "," in url and ":" not in url.split(",")[0]:
        device, baud = url.split(",", 1)
        kw.setdefault("baud", int(baud))
        url = device
    conn = mavutil.mavlink_connection(
        url,
        source_system=source_system,
        source_component=source_component,
        dialect="common",
        autoreconnect=True,
        **kw,
    )
    conn.mav.robust_parsing = True  # a malformed packet is dropped, never an exception
    return conn


def mav_type_for(nr: int) -> int:
    """MAV_TYPE from the rotor count (coaxial X8 reports as an octorotor)."""
    return {
        4: mavlink.MAV_TYPE_QUADROTOR,
        6: mavlink.MAV_TYPE_HEXAROTOR,
        8: mavlink.MAV_TYPE_OCTOROTOR,
    }.get(nr, mavlink.MAV_TYPE_GENERIC)
