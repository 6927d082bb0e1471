"""The MAVLink dialect every link uses (MAVLink 2, common), and how links are opened.

Importing this module selects MAVLink 2 for pymavlink (MAVLINK20=1) before pymavlink is
imported; every other module takes ``mavlink`` and ``mavutil`` from here.
"""

from __future__ import annotations

import os
import struct

os.environ.setdefault("MAVLINK20", "1")  # MAVLink 2 on every link

from pymavlink import mavutil  # noqa: E402
from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

__all__ = [
    "PROTOCOL_VERSION_ID",
    "MAVLink_protocol_version_message",
    "mav_type_for",
    "mavlink",
    "mavutil",
    "open_link",
]

# --- qgc: PROTOCOL_VERSION (id 300), which pymavlink's common dialect (2.4.x) lacks.
# MAVLink's definition: version, min_version, max_version (uint16), spec_version_hash and
# library_version_hash (uint8[8]); CRC_EXTRA 217 (mavlink_msg_protocol_version.h).
# Registered in pymavlink's mavlink_map so every link decodes it too.
PROTOCOL_VERSION_ID = 300


class MAVLink_protocol_version_message(mavlink.MAVLink_message):  # noqa: N801 (pymavlink's)
    """PROTOCOL_VERSION: the MAVLink versions this component speaks (version * 100)."""

    id = PROTOCOL_VERSION_ID
    msgname = "PROTOCOL_VERSION"
    fieldnames = [
        "version",
        "min_version",
        "max_version",
        "spec_version_hash",
        "library_version_hash",
    ]
    ordered_fieldnames = fieldnames
    fieldtypes = ["uint16_t", "uint16_t", "uint16_t", "uint8_t", "uint8_t"]
    fielddisplays_by_name: dict[str, str] = {}
    fieldenums_by_name: dict[str, str] = {}
    fieldunits_by_name: dict[str, str] = {}
    native_format = bytearray(b"<HHHBB")
    orders = [0, 1, 2, 3, 4]
    lengths = [1, 1, 1, 8, 8]
    array_lengths = [0, 0, 0, 8, 8]
    crc_extra = 217
    unpacker = struct.Struct("<HHH8B8B")
    instance_field = None
    instance_offset = -1

    def __init__(self, version, min_version, max_version, spec_version_hash, library_version_hash):
        mavlink.MAVLink_message.__init__(self, self.id, self.msgname)
        self._fieldnames = self.fieldnames
        self._instance_field = self.instance_field
        self._instance_offset = self.instance_offset
        self.version = version
        self.min_version = min_version
        self.max_version = max_version
        self.spec_version_hash = spec_version_hash
        self.library_version_hash = library_version_hash

    def pack(self, mav, force_mavlink1: bool = False) -> bytes:
        payload = self.unpacker.pack(
            self.version,
            self.min_version,
            self.max_version,
            *self.spec_version_hash,
            *self.library_version_hash,
        )
        return self._pack(mav, self.crc_extra, payload, force_mavlink1=force_mavlink1)


mavlink.mavlink_map.setdefault(PROTOCOL_VERSION_ID, MAVLink_protocol_version_message)
# --- end qgc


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
