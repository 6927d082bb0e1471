"""The navigator's events and steps (mavctl.autopilot.navigator builds activities of them).

An activity is a queue of steps. Each step is an object with the same small interface:
    leg(nav, t_s, start)   the reference leg it flies from `start` when it begins at t_s
                           (a move asks nav.segment(t_s, start, end, speed): the segment
                           primitive, a constant-speed Leg or a jerk-limited SmoothLeg);
    psi_rad                the heading to turn to when it begins (None: keep);
    done(leg, state, p)    whether it is complete (p: NavParams);
    leg_when_done(leg, t)  the reference once it is complete;
    follows_cruise         its speed is the cruise speed (set_speed re-times it);
    name                   the phase Navigator.phase reports; events: raised when done.

Frames: G = North-West-Up about home; positions [m], speeds [m/s], times [s].
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING, NamedTuple, Protocol

from mavctl.autopilot.jerk_limited import PathProfile, Sample
from mavctl.core.state import Setpoint, Vec3, VehicleState
from mavctl.core.trajectory import Leg

if TYPE_CHECKING:
    from mavctl.autopilot.navigator import NavParams

_ZERO3: Vec3 = (0.0, 0.0, 0.0)


# ---------------------------------------------------------------------------- events
@dataclass(frozen=True, slots=True)
class CurrentItem:
    seq: int


@dataclass(frozen=True, slots=True)
class ItemReached:
    seq: int


@dataclass(frozen=True, slots=True)
class ItemSkipped:
    seq: int
    reason: str


@dataclass(frozen=True, slots=True)
class MissionFinished:
    pass


@dataclass(frozen=True, slots=True)
class TakeoffComplete:
    pass


@dataclass(frozen=True, slots=True)
class TargetReached:
    pass


@dataclass(frozen=True, slots=True)
class Landed:
    pass


NavEvent = (
    CurrentItem
    | ItemReached
    | ItemSkipped
    | MissionFinished
    | TakeoffComplete
    | TargetReached
    | Landed
)


class NavOutput(NamedTuple):
    setpoint: Setpoint
    events: tuple[NavEvent, ...]


# ---------------------------------------------------------------------------- legs
@dataclass(frozen=True)
class SmoothLeg:
    """A jerk-limited segment (mavctl.autopilot.jerk_limited.PathProfile) with the fields
    of a Leg: from t0_s along start -> end, arriving at rest; speed_m_s its speed limit."""

    profile: PathProfile
    speed_m_s: float

    @property
    def t0_s(self) -> float:
        return self.profile.t0_s

    @property
    def start(self) -> Vec3:
        return self.profile.start

    @property
    def end(self) -> Vec3:
        return self.profile.end

    @property
    def duration_s(self) -> float:
        return self.profile.duration_s


AnyLeg = Leg | SmoothLeg


def leg_reference(leg: AnyLeg, t_s: float) -> Sample:
    """(rbar, vbar, abar) of a leg at t_s: before t0 the start, after it the end at rest.
    A Leg is the paper's constant-speed segment (abar = 0, vbar steps at its ends)."""
    if isinstance(leg, SmoothLeg):
        return leg.profile.sample(t_s)
    T = leg.duration_s
    tau = t_s - leg.t0_s
    if T == 0.0 or tau >= T:
        return leg.end, _ZERO3, _ZERO3
    if tau <= 0.0:
        tau = 0.0
    u = tuple((e - s) / T for s, e in zip(leg.start, leg.end, strict=True))
    r = tuple(s + ui * tau for s, ui in zip(leg.start, u, strict=True))
    return r, u, _ZERO3  # type: ignore[return-value]


def fixed(point: Vec3) -> Callable[[Vec3], Vec3]:
    """The target function of a step that goes to `point` wherever it starts."""
    p = (float(point[0]), float(point[1]), float(point[2]))
    return lambda _start: p


class Pacer(Protocol):
    """What a step asks the navigator when it begins."""

    params: NavParams

    def speed_for(self, start: Vec3, end: Vec3, speed: float | None = None) -> float: ...

    def segment(self, t_s: float, start: Vec3, end: Vec3, speed_m_s: float) -> AnyLeg: ...


# ---------------------------------------------------------------------------- steps
@dataclass
class Move:
    """A segment to target(start) (nav.segment); speed None = the cruise speed."""

    name: str
    target: Callable[[Vec3], Vec3]
    speed_m_s: float | None
    radius_m: float
    psi_rad: float | None = None
    events: tuple[NavEvent, ...] = ()

    @property
    def follows_cruise(self) -> bool:
        return self.speed_m_s is None

    def leg(self, nav: Pacer, t_s: float, start: Vec3) -> AnyLeg:
        end = self.target(start)
        return nav.segment(t_s, start, end, nav.speed_for(start, end, self.speed_m_s))

    def done(self, leg: AnyLeg, state: VehicleState, p: NavParams) -> bool:
        """The reference has arrived and the vehicle is within radius_m of the end (3D)."""
        arrived = state.t_s >= leg.t0_s + leg.duration_s
        return arrived and math.dist(state.r_G, leg.end) <= self.radius_m

    def leg_when_done(self, leg: AnyLeg, t_s: float) -> AnyLeg:
        return leg


@dataclass
class Hold:
    """Hold the reference where it is for duration_s (inf = until another command)."""

    name: str
    duration_s: float = math.inf
    events: tuple[NavEvent, ...] = ()
    psi_rad = None
    follows_cruise = False

    def leg(self, nav: Pacer, t_s: float, start: Vec3) -> Leg:
        return Leg(t_s, start, start, 0.0)

    def done(self, leg: AnyLeg, state: VehicleState, p: NavParams) -> bool:
        return state.t_s - leg.t0_s >= self.duration_s

    def leg_when_done(self, leg: AnyLeg, t_s: float) -> AnyLeg:
        return leg


@dataclass
class Descend:
    """Descend at land speed (nav.segment) to z = -land_margin_m; done when landed (landed_alt_m,
    landed_speed_m_s held for landed_time_s); then press at the full margin."""

    name: str = "descend"
    events: tuple[NavEvent, ...] = (Landed(),)
    landed_since: float | None = None  # vehicle time the landed condition began [s]
    psi_rad = None
    follows_cruise = False

    def leg(self, nav: Pacer, t_s: float, start: Vec3) -> AnyLeg:
        end = (start[0], start[1], -nav.params.land_margin_m)
        self.landed_since = None
        return nav.segment(t_s, start, end, nav.params.land_speed_m_s)

    def done(self, leg: AnyLeg, state: VehicleState, p: NavParams) -> bool:
        t = state.t_s
        speed = math.sqrt(sum(v * v for v in state.v_G))
        if state.r_G[2] < p.landed_alt_m and speed < p.landed_speed_m_s:
            if self.landed_since is None:
                self.landed_since = t
            return t - self.landed_since >= p.landed_time_s
        self.landed_since = None
        return False

    def leg_when_done(self, leg: AnyLeg, t_s: float) -> Leg:
        """Touched down: the reference stays at the end, pressing on the ground."""
        return Leg(t_s, leg.end, leg.end, 0.0)


# ---------------------------------------------------------------------------- orbit (qgc)
class OrbitYaw(IntEnum):
    """ORBIT_YAW_BEHAVIOUR (MAVLink / PX4's Orbit), DO_ORBIT param3."""

    FRONT_TO_CENTER = 0  # PX4's default
    HOLD_INITIAL_HEADING = 1
    UNCONTROLLED = 2  # no yaw control here: the heading is held (as HOLD_INITIAL_HEADING)
    FRONT_TANGENT = 3
    RC_CONTROLLED = 4  # no sticks here: as UNCONTROLLED


@dataclass
class Orbit:
    """Circle centre_G (x, y; z = the circle's height) at radius_m and speed_m_s, clockwise
    seen from above if clockwise (PX4: DO_ORBIT radius > 0). Never done (until the next
    command). From where it starts, at angle theta0 about the centre (from x_G towards y_G):

        theta = theta0 + omega (t - t0),  omega = -+ v / R  (clockwise: -, z_G up)
        rbar  = c + R (cos theta, sin theta, 0)
        vbar  = R omega (-sin theta, cos theta, 0)          (tangent, |vbar| = v)
        abar  = -omega^2 R (cos theta, sin theta, 0)        (v^2 / R towards the centre)

    abar goes to the position law's m abar feed-forward."""

    centre_G: Vec3
    radius_m: float
    speed_m_s: float
    clockwise: bool
    yaw: OrbitYaw = OrbitYaw.FRONT_TO_CENTER
    name: str = "orbit"
    events: tuple[NavEvent, ...] = ()
    theta0: float = 0.0  # [rad], set when it begins
    t0_s: float = 0.0
    psi_rad = None  # the heading is psi_at(t) (the navigator tracks it)
    follows_cruise = False

    @property
    def omega_rad_s(self) -> float:
        w = self.speed_m_s / self.radius_m
        return -w if self.clockwise else w

    def leg(self, nav: Pacer, t_s: float, start: Vec3) -> Leg:
        cx, cy, _ = self.centre_G
        self.theta0 = math.atan2(start[1] - cy, start[0] - cx)
        self.t0_s = t_s
        return Leg(t_s, start, start, 0.0)  # the reference is reference(t), not this leg

    def theta(self, t_s: float) -> float:
        return self.theta0 + self.omega_rad_s * max(0.0, t_s - self.t0_s)

    def reference(self, t_s: float) -> tuple[Vec3, Vec3, Vec3]:
        """(rbar, vbar, abar) at t_s (the class docstring's equations)."""
        cx, cy, cz = self.centre_G
        R, w, th = self.radius_m, self.omega_rad_s, self.theta(t_s)
        c, s = math.cos(th), math.sin(th)
        return (
            (cx + R * c, cy + R * s, cz),
            (-R * w * s, R * w * c, 0.0),
            (-w * w * R * c, -w * w * R * s, 0.0),
        )

    def psi_at(self, t_s: float) -> float | None:
        """The heading the yaw behaviour asks for at t_s (None: hold the current one)."""
        th = self.theta(t_s)
        if self.yaw is OrbitYaw.FRONT_TO_CENTER:
            return th + math.pi
        if self.yaw is OrbitYaw.FRONT_TANGENT:
            return th + math.copysign(0.5 * math.pi, self.omega_rad_s)
        return None

    def done(self, leg: Leg, state: VehicleState, p: NavParams) -> bool:
        return False

    def leg_when_done(self, leg: Leg, t_s: float) -> Leg:
        return leg


Step = Move | Hold | Descend | Orbit
