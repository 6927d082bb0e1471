"""CA2 over N vehicles: the thrust-allocation QP (62)-(65), as mavctl.core.allocator2.

Each step follows ThrustAllocator.allocate vehicle by vehicle, with the cheap parts as
arrays over the batch:
1. the box lb, ub of (64)-(65) from f^- (N, nr), the non-finite demands (INVALID_DEMAND,
   f^- held in the box) and the minimum-norm f* = Gamma^+ taubar (INTERIOR_MIN_NORM);
2. nr = 4: the closed-form prioritised fallback (_fallback_quad) for every vehicle whose
   f* leaves the box; nr > 4: the attainable-set tests (QP feasible? roll/pitch
   attainable?) and the nearest attainable wrench (yaw, then thrust, clipped to their
   intervals) for those vehicles;
3. per vehicle, only where a QP must be solved: PIQP on the vehicle's own
   ThrustAllocator (set up once, as the scalar's), for a feasible QP (OPTIMAL_QP) or the
   nearest attainable wrench (FALLBACK), and the PIQP fallback stages where the closed
   forms do not apply; a failed solve gives SOLVER_FAILED exactly as in the scalar chain
   (that handling runs on the scalar allocator's own methods).
Declared rotor failures (set_rotor_failed) are scalar-only: this batch has no failure
state (a campaign flying a failure uses the scalar engine).

Shapes: Fbar (N,) [N], Tbar_B (N, 3) [N m] in; f (N, nr) [N], achieved (N, 4) and a status
code per vehicle (N,) int8 out, STATUSES[code] being the AllocationStatus.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import NamedTuple

import numpy as np

from mavctl.core.allocator2 import (
    _ATTAIN_TOL,
    _PRIORITY_ROWS,
    AllocationStatus,
    AttainableSet,
    ThrustAllocator,
)
from mavctl.core.batched.stack import same_geometry_class
from mavctl.core.config import Airframe
from mavctl.core.effectiveness import gamma_matrix

STATUSES: tuple[AllocationStatus, ...] = tuple(AllocationStatus)
CODE = {s: np.int8(i) for i, s in enumerate(STATUSES)}
_INTERIOR = CODE[AllocationStatus.INTERIOR_MIN_NORM]
_OPTIMAL = CODE[AllocationStatus.OPTIMAL_QP]
_FALLBACK = CODE[AllocationStatus.FALLBACK]
_FAILED = CODE[AllocationStatus.SOLVER_FAILED]
_INVALID = CODE[AllocationStatus.INVALID_DEMAND]


class AllocationResultN(NamedTuple):
    """f (N, nr) [N]; achieved Gamma f (N, 4) [N, N m]; status (N,) codes into STATUSES."""

    f: np.ndarray
    achieved: np.ndarray
    status: np.ndarray


class BatchedThrustAllocator:
    """CA2 for N airframes of one geometry class; keeps f^- (N, nr) for the rate bound (65).

    period_s: allocation period [s] (the attitude loop's, shared by the batch).
    qp_calls: PIQP solves so far (QP and stages), for the bench's share of time in PIQP.
    """

    def __init__(self, airframes: Sequence[Airframe], period_s: float) -> None:
        self.nr = n = same_geometry_class(airframes)
        self.N = len(airframes)
        self.airframes = list(airframes)
        self.period_s = period_s
        # each vehicle's scalar ThrustAllocator (its PIQP problems), built on its first QP
        self._scalar: list[ThrustAllocator | None] = [None] * self.N
        acts = [a.actuator for a in airframes]
        self.f_min = np.array([a.f_min_N for a in acts], dtype=float)
        self.f_max = np.array([a.f_max_N for a in acts], dtype=float)
        self.df_max = np.array([a.df_max_N_per_s * period_s for a in acts])  # (65) [N]
        # Gamma (18), its pseudo-inverse and attainable sets as ThrustAllocator computes
        # them, once per distinct Gamma of the batch
        cache: dict[bytes, tuple] = {}
        per_vehicle = []
        for a in airframes:
            G = gamma_matrix(a)
            key = G.tobytes()
            if key not in cache:
                sets, prefix = [], []
                for rows in _PRIORITY_ROWS if n > 4 else ():
                    prefix = prefix + list(rows)
                    sets.append((prefix, AttainableSet(G, prefix)))
                cache[key] = (G, np.linalg.pinv(G), sets)
            per_vehicle.append(cache[key])
        self.Gamma = np.array([c[0] for c in per_vehicle])  # (N, 4, nr)
        pinv = np.array([c[1] for c in per_vehicle])  # (N, nr, 4)
        self._P = tuple(np.ascontiguousarray(pinv[:, :, j].T) for j in range(4))  # (nr, N)
        self._quad = None
        if n == 4 and (pinv[:, :, 0] > 1e-9).all():
            b, c = pinv[:, :, 0], pinv[:, :, 3]
            self._quad = (b, c / b)
        self._attainable = [c[2] for c in per_vehicle]
        self._sets = None
        if n > 4:  # the attainable sets of the priority prefixes, stacked over the batch
            full = [v[-1][1] for v in self._attainable]
            rp = [v[0][1] for v in self._attainable]
            if len({x.H.shape for x in full}) == 1 and len({x.H.shape for x in rp}) == 1:
                later = [
                    (rows[-1], np.array([v[k + 1][1]._LU for v in self._attainable]), aset._nL)
                    for k, (rows, aset) in enumerate(self._attainable[0][1:])
                ]
                if all(len({v[k + 1][1]._nL for v in self._attainable}) == 1 for k in range(2)):
                    self._sets = (np.array([x.H for x in full]), np.array([x.H for x in rp]), later)
        self.qp_calls = 0
        self.reset()

    def scalar(self, i: int) -> ThrustAllocator:
        """Vehicle i's scalar ThrustAllocator (its PIQP problems, set up once)."""
        alloc = self._scalar[i]
        if alloc is None:
            alloc = self._scalar[i] = ThrustAllocator(self.airframes[i], self.period_s)
        return alloc

    def reset(self, f_prev: np.ndarray | None = None) -> None:
        """f^- [N] (N, nr), clipped to [fmin, fmax]; default fmin (motors idle)."""
        if f_prev is None:
            self._fp = np.repeat(self.f_min[None, :], self.nr, axis=0)
        else:
            f = np.asarray(f_prev, dtype=float).reshape(self.N, self.nr).T
            self._fp = np.minimum(np.maximum(f, self.f_min), self.f_max)

    @property
    def f_prev(self) -> np.ndarray:
        """f^- (N, nr) [N]: the previous thrust commands (a view)."""
        return self._fp.T

    def allocate(self, Fbar: np.ndarray, Tbar_B: np.ndarray) -> AllocationResultN:
        """Thrusts (N, nr) [N] for taubar = [Fbar; Tbar_B (N, 3)] (63), bounds (64)-(65)."""
        f, status = self.allocate_T(Fbar, np.asarray(Tbar_B, dtype=float).T)
        return AllocationResultN(f.T, self.achieved_T(f).T, status)

    def achieved_T(self, f: np.ndarray) -> np.ndarray:
        """Gamma f (4, N) [N, N m] of thrusts (nr, N)."""
        return np.einsum("kij,jk->ik", self.Gamma, f)

    def allocate_T(self, Fbar: np.ndarray, Tbar_B: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """allocate on component-major arrays: Tbar_B (3, N) in; f (nr, N) and the status
        codes (N,) out; f becomes f^-."""
        t0, t1, t2, t3 = Fbar, Tbar_B[0], Tbar_B[1], Tbar_B[2]
        fp, df = self._fp, self.df_max
        fmin, fmax = self.f_min, self.f_max
        lo, hi = fp - df, fp + df
        lb = np.where(lo < fmin, fmin, lo)  # (64)-(65) merged, (nr, N)
        ub = np.where(hi > fmax, fmax, hi)
        P0, P1, P2, P3 = self._P
        f = P0 * t0 + P1 * t1 + P2 * t2 + P3 * t3  # f* = Gamma^+ taubar
        status = np.full(self.N, _INTERIOR, dtype=np.int8)
        finite = np.isfinite(t0 + t1 + t2 + t3)
        inside = ((f >= lb) & (f <= ub)).all(axis=0)
        todo = finite & ~inside
        if not finite.all():
            bad = ~finite
            f[:, bad] = np.minimum(np.maximum(fp[:, bad], lb[:, bad]), ub[:, bad])
            status[bad] = _INVALID
        if todo.any():
            idx = np.flatnonzero(todo)
            tau = np.stack([t0[idx], t1[idx], t2[idx], t3[idx]], axis=1)  # (K, 4)
            fK, lbK, ubK = f[:, idx].T.copy(), lb[:, idx].T.copy(), ub[:, idx].T.copy()
            if self.nr > 4:
                self._bounded_qp(idx, tau, fK, lbK, ubK, status)
            else:
                self._bounded_quad(idx, tau, fK, lbK, ubK, status)
            f[:, idx] = fK.T
        self._fp = f
        return f, status

    # ------------------------------------------------------------------ nr = 4
    # (the bounded vehicles' arrays below are row-major: (K, nr), K = their number, and
    # f, lb, ub, status are indexed by k in 0..K-1 except status, indexed by vehicle)

    def _bounded_quad(self, idx, tau, f, lb, ub, status) -> None:
        """nr = 4, f* outside the box: the closed-form fallback (_fallback_quad) as arrays,
        the PIQP stages per vehicle where it does not apply (roll/pitch out of reach)."""
        ok = np.zeros(len(idx), dtype=bool)
        if self._quad is not None:
            fq, ok = self._fallback_quad(idx, tau, lb, ub)
            f[ok] = fq[ok]
            status[idx[ok]] = _FALLBACK
        for k in np.flatnonzero(~ok):
            self._stages(idx[k], k, tau[k], f, lb, ub, status)

    def _fallback_quad(self, idx, tau, lb, ub) -> tuple[np.ndarray, np.ndarray]:
        """ThrustAllocator._fallback_quad for K vehicles: thrusts (K, 4) and where it applies."""
        with np.errstate(invalid="ignore", over="ignore"):
            return self._fallback_quad_arrays(idx, tau, lb, ub)

    def _fallback_quad_arrays(self, idx, tau, lb, ub) -> tuple[np.ndarray, np.ndarray]:
        b, cb = self._quad[0][idx], self._quad[1][idx]
        P0, P1, P2, P3 = (P[:, idx].T for P in self._P)
        t0, t1, t2, t3 = (tau[:, j : j + 1] for j in range(4))
        a = P1 * t1 + P2 * t2
        L, U = lb - a, ub - a
        eps = 1e-12
        # pair (i, j): Tz k_ij <= r_ij, k_ij = c_j/b_j - c_i/b_i, r_ij = U_j/b_j - L_i/b_i
        k = cb[:, None, :] - cb[:, :, None]
        r = (U / b)[:, None, :] - (L / b)[:, :, None]
        flat = np.abs(k) < 1e-12
        with np.errstate(divide="ignore", invalid="ignore"):
            ratio = r / k
        tz_hi = np.where(~flat & (k > 0.0), ratio, np.inf).min(axis=(1, 2))
        tz_lo = np.where(~flat & (k < 0.0), ratio, -np.inf).max(axis=(1, 2))
        ok = ~(flat & (r < -eps)).any(axis=(1, 2)) & ~(tz_lo > tz_hi + eps)
        tz = np.minimum(np.maximum(t3[:, 0], tz_lo), tz_hi)[:, None]
        F_lo = ((L - P3 * tz) / b).max(axis=1)
        F_hi = ((U - P3 * tz) / b).min(axis=1)
        F = np.minimum(np.maximum(t0[:, 0], F_lo), np.maximum(F_lo, F_hi))[:, None]
        fq = P0 * F + P1 * t1 + P2 * t2 + P3 * tz
        return np.minimum(np.maximum(fq, lb), ub), ok

    # ------------------------------------------------------------------ nr > 4

    def _bounded_qp(self, idx, tau, f, lb, ub, status) -> None:
        """nr > 4, f* outside the box: ThrustAllocator._allocate_qp, its tests as arrays."""
        z = np.concatenate([tau, lb, ub], axis=1)
        if self._sets is not None:
            H_full, H_rp, later = self._sets
            feasible = np.matmul(H_full[idx], z[:, :, None])[:, :, 0].max(axis=1) <= _ATTAIN_TOL
            rp_ok = np.matmul(H_rp[idx], z[:, :, None])[:, :, 0].max(axis=1) <= _ATTAIN_TOL
            near = ~feasible & rp_ok
            if near.any():
                zn = z[near]
                kn = idx[near]
                for j, LU, nL in later:  # yaw, then thrust, clipped to its interval
                    v = np.matmul(LU[kn], zn[:, :, None])[:, :, 0]
                    lo, hi = v[:, :nL].max(axis=1), v[:, nL:].min(axis=1)
                    mid = 0.5 * (lo + hi)
                    empty = lo > hi
                    lo, hi = np.where(empty, mid, lo), np.where(empty, mid, hi)
                    zn[:, j] = np.minimum(np.maximum(zn[:, j], lo), hi)
                z[near] = zn
        else:  # sets of different sizes across the batch: the scalar tests per vehicle
            feasible = np.zeros(len(idx), dtype=bool)
            near = np.zeros(len(idx), dtype=bool)
            for k, i in enumerate(idx):
                (_, rp_set), *later_sets = self._attainable[i]
                feasible[k] = later_sets[-1][1].contains(z[k], _ATTAIN_TOL)
                if not feasible[k] and rp_set.contains(z[k], _ATTAIN_TOL):
                    near[k] = True
                    for rows, aset in later_sets:
                        lo, hi = aset.interval(z[k])
                        if lo > hi:
                            lo = hi = 0.5 * (lo + hi)
                        z[k, rows[-1]] = min(max(z[k, rows[-1]], lo), hi)
        for k, i in enumerate(idx):
            alloc = self.scalar(i)
            alloc._lb[:] = lb[k]
            alloc._ub[:] = ub[k]
            if feasible[k] or near[k]:
                self.qp_calls += 1
                x = alloc._solve_qp(z[k, :4] if near[k] else tau[k])
                if x is not None:
                    f[k] = x
                    status[i] = _OPTIMAL if feasible[k] else _FALLBACK
                    continue
                self._stages(i, k, tau[k], f, lb, ub, status, failed=True)
            else:
                self._stages(i, k, tau[k], f, lb, ub, status)

    # ------------------------------------------------------------------ PIQP stages

    def _stages(self, i, k, tau, f, lb, ub, status, failed: bool = False) -> None:
        """Vehicle i's (bounded row k's) prioritised fallback in PIQP
        (ThrustAllocator._fallback_stages), from its f* (in f[k]); failed: a QP of this
        step failed (status SOLVER_FAILED)."""
        alloc = self.scalar(i)
        alloc._lb[:] = lb[k]
        alloc._ub[:] = ub[k]
        self.qp_calls += len(alloc._stages)
        fi, st = alloc._fallback_stages(np.array(tau), f[k].tolist())
        f[k] = fi
        status[i] = _FAILED if failed else CODE[st]
