"""Geodesy: the local frame's origin (home) and the flat-earth conversion about it."""

from __future__ import annotations

import math
from typing import NamedTuple

EARTH_RADIUS_M = 6378137.0  # WGS-84 equatorial radius, flat-earth conversion about home


class Home(NamedTuple):
    """Origin of the local frame: latitude, longitude [deg], altitude AMSL [m]."""

    lat_deg: float
    lon_deg: float
    alt_m: float


def global_from_ned(home: Home, north: float, east: float, down: float) -> tuple[float, ...]:
    """(lat [deg], lon [deg], alt AMSL [m]) of a local NED point (flat earth about home)."""
    lat = home.lat_deg + math.degrees(north / EARTH_RADIUS_M)
    lon = home.lon_deg + math.degrees(
        east / (EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg)))
    )
    return lat, lon, home.alt_m - down


def ned_from_global(home: Home, lat: float, lon: float, alt: float) -> tuple[float, ...]:
    """Inverse of global_from_ned."""
    north = math.radians(lat - home.lat_deg) * EARTH_RADIUS_M
    east = math.radians(lon - home.lon_deg) * EARTH_RADIUS_M * math.cos(math.radians(home.lat_deg))
    return north, east, home.alt_m - alt
