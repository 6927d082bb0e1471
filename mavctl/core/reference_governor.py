"""RG, a reference governor between the command (rbar_G, vbar_G, psibar) and PC (Remark 4).

Remark 4: CA2's QP (62)-(65) is feasible only if (taubar, f^-) lies in its admissible set
A; "one way to keep this problem feasible along the flight is to ensure that at any time
(taubar, f^-) in A, which can be done, e.g., using a reference governor to manage the
system's position and heading commands". This block is such a governor. A exact
prediction of A would need the attitude loop's torque demand over the coming transient,
which the paper does not model; the governor here combines two cheap, conservative parts:

1. A one-step *command governor* on the force demand (the classic scalar reference governor
   r_g <- r_g + k (r_cmd - r_g), k in [0, 1]): every position update it takes the largest
   k (bisection, `bisection_steps`) whose predicted PC output (54) at the measured state,
   Fbar_G(r, v; r_g, v_g), lies in an inner approximation of what the rotors can give,
       nr fmin + (1 - eta) nr (fmax - fmin) <= |Fbar_G| <= nr fmin + eta nr (fmax - fmin),
       tilt(Fbar_G) = acos(Fbar_z / |Fbar_G|) <= tilt_max,
   so a fraction (1 - eta) of the range is kept for the torques of (63) and the attitude
   command Dbar (56)-(58) never asks for more than tilt_max. If even k = 0 (hold r_g) is not
   admissible, r_g is held and v_g = 0 (the governor cannot undo the vehicle's own error).
   The one-step check is not a positive-invariance guarantee (the paper's [33] needs a
   prediction model); it is why part 2 exists.
2. A *rate governor* for the attitude transient: r_g moves towards r_cmd at most at speed
   kappa vmax, with acceleration kappa amax and braking sqrt(2 amax |r_cmd - r_g|) (plus
   the command's own speed, so a moving command is caught), and psi_g turns towards psibar
   at most at kappa yaw_rate_max (shortest way). kappa in [0, 1] is fed back from CA2:
   every attitude step whose allocation was not exact (FALLBACK, SOLVER_FAILED,
   INVALID_DEMAND) lowers it by kappa_drop once the run of consecutive non-exact steps is
   longer than fallback_tolerance_s, every exact one (INTERIOR_MIN_NORM, OPTIMAL_QP)
   raises it by period / kappa_recovery_s. kappa = 0 freezes the reference until CA2 is
   exact again. The tolerance ignores the isolated one- or two-step fallbacks of the rate
   bound (65) when the 100 Hz position loop steps Fbar (seen on quad_x while yawing): they
   are not caused by the size of the command, and slowing the command does not remove them.

Properties: r_g is always a convex combination of its previous value and the (valid)
command, so it moves continuously (at most (kappa vmax + |vbar|) T per update, T the
position period), never overshoots a fixed command, and stays on the segment towards it.
When r_g has caught the command and the pass-through is admissible the governor is the
identity: (r_g, v_g, a_g, psi_g) = (rbar, vbar, abar, psibar) exactly. A non-finite command
is ignored (r_g, psi_g held, v_g = 0); mavctl.core.controller also rejects it before.
Frames: G, z up (positions [m], velocities [m/s], headings [rad]).

Off by default: FlightController runs it only with GovernorSettings(enabled=True).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import NamedTuple

from mavctl.core.config import Airframe, PositionGains
from mavctl.core.position_controller import position_law
from mavctl.core.so3 import heading_of
from mavctl.core.state import Setpoint, Vec3, VehicleState


@dataclass(frozen=True)
class GovernorSettings:
    """Reference-governor tuning (module docstring). Default: disabled.

    speed_max_m_s [m/s], accel_max_m_s2 [m/s^2]: vmax, amax of the governed reference at
        kappa = 1. yaw_rate_max_rad_s [rad/s]: heading rate at kappa = 1.
    eta [-] in (0.5, 1]: fraction of the collective thrust range the predicted |Fbar_G|
        may use (at each end). tilt_max_rad [rad]: largest predicted force tilt.
    kappa_drop [-]: decrease of kappa per non-exact allocation (one per attitude step).
    fallback_tolerance_s [s]: runs of consecutive non-exact allocations up to this long
        leave kappa alone.
    kappa_recovery_s [s]: time for kappa to climb from 0 to 1 with exact allocations.
    bisection_steps: bisection iterations on k (resolution 2^-n of the step).
    """

    enabled: bool = False
    speed_max_m_s: float = 2.0
    accel_max_m_s2: float = 1.0
    yaw_rate_max_rad_s: float = math.radians(180.0)
    eta: float = 0.8
    tilt_max_rad: float = math.radians(30.0)
    kappa_drop: float = 0.05
    fallback_tolerance_s: float = 0.005
    kappa_recovery_s: float = 2.0
    bisection_steps: int = 8

    def __post_init__(self) -> None:
        positive = (self.speed_max_m_s, self.accel_max_m_s2, self.yaw_rate_max_rad_s)
        if not all(x > 0.0 for x in positive) or not self.kappa_recovery_s > 0.0:
            raise ValueError("governor speeds, acceleration and recovery time must be > 0")
        if not 0.5 < self.eta <= 1.0:
            raise ValueError("governor eta must be in (0.5, 1]")
        if not 0.0 < self.tilt_max_rad < math.pi / 2:
            raise ValueError("governor tilt_max_rad must be in (0, pi/2)")
        if not 0.0 <= self.kappa_drop <= 1.0 or self.bisection_steps < 0:
            raise ValueError("governor kappa_drop must be in [0, 1], bisection_steps >= 0")
        if not self.fallback_tolerance_s >= 0.0:
            raise ValueError("governor fallback_tolerance_s must be >= 0")


class ForceLimits(NamedTuple):
    """Inner approximation of the admissible force demand: |Fbar_G| in [F_lo, F_hi] [N]
    and cos(tilt) >= cos_tilt_max."""

    F_lo: float
    F_hi: float
    cos_tilt_max: float


def force_limits(airframe: Airframe, settings: GovernorSettings) -> ForceLimits:
    """The eta-shrunk collective thrust range of the airframe and the tilt limit."""
    act, nr, eta = airframe.actuator, airframe.nr, settings.eta
    span = nr * (act.f_max_N - act.f_min_N)
    lo = nr * act.f_min_N
    return ForceLimits(lo + (1.0 - eta) * span, lo + eta * span, math.cos(settings.tilt_max_rad))


def admissible(F_G: Vec3, limits: ForceLimits) -> bool:
    """True if the force command F_G [N] (G) is inside the limits (module docstring, part 1)."""
    n = math.sqrt(F_G[0] * F_G[0] + F_G[1] * F_G[1] + F_G[2] * F_G[2])
    return limits.F_lo <= n <= limits.F_hi and F_G[2] >= limits.cos_tilt_max * n


def wrap_pi(a: float) -> float:
    """a [rad] wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


def _finite(sp: Setpoint) -> bool:
    r, v, a = sp.r_G, sp.v_G, sp.a_G
    return math.isfinite(r[0] + r[1] + r[2] + v[0] + v[1] + v[2] + a[0] + a[1] + a[2] + sp.psi_rad)


class ReferenceGovernor:
    """The governor's state (r_g, psi_g, speed, kappa) and its two updates.

    `update(state, setpoint)` once per position period T [s] returns the governed Setpoint;
    `observe(exact)` once per attitude step feeds back whether CA2 was exact.
    """

    def __init__(
        self,
        settings: GovernorSettings,
        airframe: Airframe,
        gains: PositionGains,
        position_period_s: float,
        attitude_period_s: float,
    ) -> None:
        self.settings = settings
        self.limits = force_limits(airframe, settings)
        self.gains = gains
        self.m = airframe.mass_kg
        self.g = airframe.gravity_m_s2
        self.T = position_period_s
        self._kappa_up = attitude_period_s / settings.kappa_recovery_s
        self._tolerated = round(settings.fallback_tolerance_s / attitude_period_s)
        self.reset()

    def reset(self) -> None:
        """Forget the reference: the next update starts r_g at the vehicle (an equilibrium)."""
        self.r_g: Vec3 | None = None
        self.psi_g = 0.0
        self.speed = 0.0  # |v_g| of the last governed move [m/s]
        self.kappa = 1.0
        self._not_exact = 0  # consecutive non-exact allocations
        self.locked = False  # r_g == command and passed through at the last update

    def observe(self, exact: bool) -> None:
        """kappa feedback from CA2 (module docstring, part 2), once per attitude step."""
        if exact:
            self._not_exact = 0
            self.kappa = min(1.0, self.kappa + self._kappa_up)
        else:
            self._not_exact += 1
            if self._not_exact > self._tolerated:
                self.kappa = max(0.0, self.kappa - self.settings.kappa_drop)

    def update(self, state: VehicleState, sp: Setpoint) -> Setpoint:
        """Governed setpoint for the command sp at the measured state (G, z up)."""
        s, T, kap = self.settings, self.T, self.kappa
        if self.r_g is None:
            self.r_g = state.r_G
            self.psi_g = heading_of(state.q_GB)
        r_g = self.r_g
        if not _finite(sp):
            self.speed, self.locked = 0.0, False
            return Setpoint(r_G=r_g, psi_rad=self.psi_g)
        # heading: rate-limited, shortest way
        dpsi = wrap_pi(sp.psi_rad - self.psi_g)
        max_dpsi = kap * s.yaw_rate_max_rad_s * T
        psi = sp.psi_rad if abs(dpsi) <= max_dpsi else self.psi_g + math.copysign(max_dpsi, dpsi)
        # position: the speed-limited step towards the command (part 2) ...
        d = (sp.r_G[0] - r_g[0], sp.r_G[1] - r_g[1], sp.r_G[2] - r_g[2])
        dist = math.sqrt(d[0] * d[0] + d[1] * d[1] + d[2] * d[2])
        v_cmd = math.sqrt(sp.v_G[0] ** 2 + sp.v_G[1] ** 2 + sp.v_G[2] ** 2)
        speed = min(
            kap * s.speed_max_m_s,
            self.speed + kap * s.accel_max_m_s2 * T,
            math.sqrt(2.0 * s.accel_max_m_s2 * dist) + v_cmd,
        )
        if dist <= speed * T:
            k_max, v_full, a_full = 1.0, sp.v_G, sp.a_G  # reaches it: pass the command through
        else:
            k_max = speed * T / dist
            v_full = (k_max * d[0] / T, k_max * d[1] / T, k_max * d[2] / T)
            a_full = (0.0, 0.0, 0.0)
        # ... then the largest admissible fraction of it (part 1)
        k = self._largest_admissible(state, r_g, d, k_max, v_full, a_full)
        c = k / k_max if k_max > 0.0 else 0.0
        r_new = (r_g[0] + k * d[0], r_g[1] + k * d[1], r_g[2] + k * d[2])
        v_new = (c * v_full[0], c * v_full[1], c * v_full[2])
        a_new = (c * a_full[0], c * a_full[1], c * a_full[2])
        self.locked = k == 1.0 and psi == sp.psi_rad
        self.r_g, self.psi_g = (sp.r_G if k == 1.0 else r_new), psi
        # the reference's speed: the command's when passed through, else the governed step's
        v_pass = math.sqrt(v_new[0] ** 2 + v_new[1] ** 2 + v_new[2] ** 2)
        self.speed = v_pass if k == 1.0 else k * dist / T
        if self.locked:
            return sp
        return Setpoint(r_G=self.r_g, v_G=v_new, psi_rad=psi, a_G=a_new)

    def _largest_admissible(
        self, state: VehicleState, r_g: Vec3, d: Vec3, k_max: float, v: Vec3, a: Vec3
    ) -> float:
        """Largest k in [0, k_max] whose predicted Fbar_G (54) is admissible (bisection)."""

        def ok(k: float) -> bool:
            c = k / k_max if k_max > 0.0 else 0.0
            F = position_law(
                self.gains,
                self.m,
                self.g,
                state.r_G,
                state.v_G,
                (r_g[0] + k * d[0], r_g[1] + k * d[1], r_g[2] + k * d[2]),
                (c * v[0], c * v[1], c * v[2]),
                (c * a[0], c * a[1], c * a[2]),
            ).Fbar_G
            return admissible(F, self.limits)

        if k_max <= 0.0 or ok(k_max):
            return k_max
        if not ok(0.0):
            return 0.0
        lo, hi = 0.0, k_max
        for _ in range(self.settings.bisection_steps):
            mid = 0.5 * (lo + hi)
            if ok(mid):
                lo = mid
            else:
                hi = mid
        return lo
