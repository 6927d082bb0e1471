"""Geofence geometry: the fence plan's inclusion/exclusion polygons and circles, and the
breach test, as PX4's navigator (Geofence::insidePolygonOrCircle) defines it.

Frames: G = North-West-Up about home (the local origin, mavctl.autopilot.navigator); an
area is kept as its (x, y) in G [m], converted once from the plan's lat/lon with the
conversion the navigator uses for mission items (MissionItem.position_G). Fence areas are
horizontal only: altitude is limited by GF_MAX_VER_DIST (mavctl.autopilot.failsafes).

Semantics (PX4): with no areas nothing is breached; the vehicle must be inside at least
one inclusion area (if there is any) and outside every exclusion area. A point on an
edge counts as inside (circles: distance <= radius).

Clearance (:func:`fence_clearance`): how far [m] r_G is inside the fence (negative:
breached), so the failsafe can re-arm only once the vehicle is clearly back inside (a Hold
at the edge would otherwise cross it back and forth and trigger again and again).

Symbols: r_G position [m]; (x, y) horizontal coordinates in G [m].
"""

from __future__ import annotations

import math
from collections.abc import Iterable
from dataclasses import dataclass

from mavctl.autopilot.mission_types import (
    FENCE_CIRCLE_COMMANDS,
    FENCE_INCLUSION_COMMANDS,
    FENCE_POLYGON_COMMANDS,
    MissionItem,
)
from mavctl.core.state import Vec3
from mavctl.link.geodesy import Home

__all__ = ["FenceArea", "fence_areas", "fence_breach", "fence_clearance", "inside_area"]

XY = tuple[float, float]


@dataclass(frozen=True)
class FenceArea:
    """One fence area. seq: plan seq of its (first) item; a circle has no vertices."""

    seq: int
    inclusion: bool
    vertices_G: tuple[XY, ...] = ()  # polygon (x, y) in G [m], in plan order
    centre_G: XY = (0.0, 0.0)  # circle centre in G [m]
    radius_m: float = 0.0  # circle radius [m]

    @property
    def kind(self) -> str:
        return "polygon" if self.vertices_G else "circle"


def _xy(item: MissionItem, home: Home) -> XY:
    x, y, _ = item.position_G(home)
    return (x, y)


def fence_areas(items: Iterable[MissionItem], home: Home) -> tuple[FenceArea, ...]:
    """The areas of a validated fence plan (mavctl.autopilot.mission_checks): each polygon
    is param1 consecutive vertices of the same command; each circle one item."""
    items = tuple(items)
    areas: list[FenceArea] = []
    i = 0
    while i < len(items):
        it = items[i]
        inclusion = it.command in FENCE_INCLUSION_COMMANDS
        if it.command in FENCE_POLYGON_COMMANDS:
            n = int(it.param1)
            vertices = tuple(_xy(v, home) for v in items[i : i + n])
            areas.append(FenceArea(it.seq, inclusion, vertices_G=vertices))
            i += max(n, 1)
            continue
        if it.command in FENCE_CIRCLE_COMMANDS:
            areas.append(FenceArea(it.seq, inclusion, centre_G=_xy(it, home), radius_m=it.param1))
        i += 1
    return tuple(areas)


def _inside_polygon(vertices: tuple[XY, ...], x: float, y: float) -> bool:
    """Crossing-number test (W. R. Franklin's pnpoly), edges counted as inside."""
    inside = False
    n = len(vertices)
    for k in range(n):
        (x1, y1), (x2, y2) = vertices[k], vertices[k - 1]
        # on the edge (collinear and between the ends): inside
        cross = (x2 - x1) * (y - y1) - (y2 - y1) * (x - x1)
        if (
            abs(cross) <= 1e-9
            and min(x1, x2) <= x <= max(x1, x2)
            and min(y1, y2) <= y <= max(y1, y2)
        ):
            return True
        if (y1 > y) != (y2 > y) and x < (x2 - x1) * (y - y1) / (y2 - y1) + x1:
            inside = not inside
    return inside


def inside_area(area: FenceArea, r_G: Vec3) -> bool:
    """r_G (its x, y) is inside the area or on its boundary."""
    x, y = r_G[0], r_G[1]
    if area.vertices_G:
        return _inside_polygon(area.vertices_G, x, y)
    cx, cy = area.centre_G
    return math.hypot(x - cx, y - cy) <= area.radius_m


def fence_breach(areas: tuple[FenceArea, ...], r_G: Vec3) -> str:
    """Why r_G breaches the fence areas ('' if it does not), PX4's rule (module docstring):
    'in exclusion <seq>' inside an exclusion area (seq: its first plan item), 'outside
    inclusion' when there are inclusion areas and r_G is in none of them."""
    inclusions = [a for a in areas if a.inclusion]
    for a in areas:
        if not a.inclusion and inside_area(a, r_G):
            return f"in exclusion {a.seq}"
    if inclusions and not any(inside_area(a, r_G) for a in inclusions):
        return "outside inclusion"
    return ""


def _edge_distance(vertices: tuple[XY, ...], x: float, y: float) -> float:
    """Distance [m] from (x, y) to the polygon's boundary (nearest edge)."""
    best = math.inf
    for k in range(len(vertices)):
        (x1, y1), (x2, y2) = vertices[k], vertices[k - 1]
        dx, dy = x2 - x1, y2 - y1
        L2 = dx * dx + dy * dy
        t = 0.0 if L2 == 0.0 else min(1.0, max(0.0, ((x - x1) * dx + (y - y1) * dy) / L2))
        best = min(best, math.hypot(x - (x1 + t * dx), y - (y1 + t * dy)))
    return best


def _depth(area: FenceArea, r_G: Vec3) -> float:
    """Signed distance [m] of r_G inside the area's boundary (negative: outside)."""
    if area.vertices_G:
        d = _edge_distance(area.vertices_G, r_G[0], r_G[1])
        return d if _inside_polygon(area.vertices_G, r_G[0], r_G[1]) else -d
    cx, cy = area.centre_G
    return area.radius_m - math.hypot(r_G[0] - cx, r_G[1] - cy)


def fence_clearance(areas: tuple[FenceArea, ...], r_G: Vec3) -> float:
    """How far [m] r_G is inside the fence: the depth in the deepest inclusion area (inf
    if there is none), limited by the distance outside every exclusion area; < 0 where
    fence_breach reports a breach (a point on a boundary has clearance 0)."""
    inclusions = [_depth(a, r_G) for a in areas if a.inclusion]
    clearance = max(inclusions) if inclusions else math.inf
    for a in areas:
        if not a.inclusion:
            clearance = min(clearance, -_depth(a, r_G))
    return clearance
