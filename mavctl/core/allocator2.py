"""CA2, control allocator 2 of Fig. 2: the thrust-allocation QP (62)-(65), solved with PIQP.

    min_f |f|^2  s.t.  Gamma f = taubar = [Fbar; Tbar_B]          (62)-(63)
                       fmin <= f_i <= fmax                        (64)
                       -dfmax <= f_i - f_i^- <= dfmax             (65)

(64) and (65) are both bounds on f_i, so they are merged into one box
lb_i = max(fmin, f_i^- - dfmax), ub_i = min(fmax, f_i^- + dfmax), which PIQP takes as
variable bounds. dfmax = df_max_N_per_s * allocation period.

How a step is solved:
1. The minimum-norm solution of (63) alone, f* = Gamma^+ taubar, is computed (for nr = 4,
   Gamma^+ = Gamma^-1 and f* is the whole feasible set: the paper's "exact inverse"). If f*
   lies inside the box it satisfies the KKT conditions of (62)-(65) with zero bound
   multipliers, so it *is* the QP's unique optimum and the solver is not called
   (status INTERIOR_MIN_NORM: the minimum-norm solution, inside the box, no bound needed).
2. Otherwise (nr > 4) the QP's feasibility is decided exactly on the attainable set
   {Gamma f : f in the box}, a zonotope given by its facet slabs (AttainableSet; one
   mat-vec per test). A feasible QP goes to a PIQP dense solver that was set up once in
   __init__; each step only updates b = taubar and the box (status OPTIMAL_QP).
3. If the QP is infeasible (Remark 4: the demand cannot be met inside the bounds), the
   fallback meets the priorities in order, lexicographically:
       1st: roll/pitch torque (rows 2-3 of Gamma)  -- keeps the vehicle upright,
       2nd: yaw torque (row 4),
       3rd: collective thrust (row 1).
   When the roll/pitch demand itself is reachable this is done in closed form: for
   nr = 4 on the slabs of the rotors' boxes (_fallback_quad); for nr > 4 on the attainable
   sets of rows (2, 3), (2, 3, 4) and (2, 3, 4, 1): the yaw torque is clipped to its
   attainable interval at the demanded roll/pitch, then the thrust to its interval at
   those torques, and the QP (62)-(65) for this nearest attainable wrench (PIQP) gives
   the thrusts (_allocate_qp). Otherwise (roll/pitch out of reach, or with too few
   healthy rotors, step 5) each priority is a box-constrained least-squares QP in PIQP
   that keeps what the earlier ones achieved (within 1e-6), plus a tiny |f|^2 term (1e-6)
   so that each has a unique answer (_fallback_stages); the closed forms give the same
   answer up to that term (tested). The result is clipped to the box; status FALLBACK
   with the achieved wrench reported.
   Solver failure: whenever a PIQP solve of the step does not report solved (iteration
   cap, numerics) or gives non-finite thrusts, the status is SOLVER_FAILED, never
   OPTIMAL_QP or FALLBACK. The thrusts are then the rest of the chain's: a failed QP
   (feasible, or of the nearest attainable wrench) goes on to the fallback stages, and a
   failed stage stops them with the previous stage's answer (the minimum-norm f* clipped
   to the box if stage 1 fails). They are finite and inside the box, but they may not
   meet the demand, nor its priorities; `achieved` says what they give.
   Two numerical safeguards keep a sound stage from failing (both tested): a demand
   beyond 1e3 times a row's reach is scaled down, each stage's rows together (same
   direction, same optimum; PIQP cannot square 1e75), and a stage that fails with a
   point box [f, f] (a declared failure) is solved once more with the point opened by
   +-1e-6 N, its answer clipped back to the true box.
4. A non-finite demand (NaN/inf) never reaches the rotors: the previous thrusts, clipped to
   the box, are held and the status is INVALID_DEMAND.
5. Declared rotor failures (set_rotor_failed(i, f)): rotor i's box is [f, f], the
   min-norm step 1 uses the healthy columns of Gamma (f_free = Gamma_free^+ (taubar -
   Gamma_i f)), steps 2-3 are the same PIQP problems with the new bounds; the healthy
   rotors' lower bound becomes failure_f_min_N (0 N: motors may stop). With fewer than
   4 independent healthy columns (nr = 4 minus one) the QP cannot hold all 4 DOF and the
   fallback's priorities become roll/pitch > thrust > yaw (see set_rotor_failed).
In every case the returned thrusts are finite and inside the range and rate bounds (a
failed rotor's box being its declared thrust).
"""

from __future__ import annotations

import math
from enum import StrEnum
from itertools import combinations
from typing import NamedTuple

import numpy as np
import piqp

from mavctl.core.config import Airframe
from mavctl.core.effectiveness import gamma_matrix


class AllocationStatus(StrEnum):
    INTERIOR_MIN_NORM = "interior_min_norm"  # min-norm Gamma^+ taubar, inside the box (step 1)
    OPTIMAL_QP = "optimal_qp"  # PIQP optimum with active bounds
    FALLBACK = "fallback"  # QP infeasible: prioritised fallback (roll/pitch > yaw > thrust)
    SOLVER_FAILED = "solver_failed"  # a PIQP solve failed: the chain's answer, in the box
    INVALID_DEMAND = "invalid_demand"  # non-finite demand: previous thrusts held


class AllocationResult(NamedTuple):
    """f: rotor thrust commands [N]. achieved: Gamma f = [F; T_B] [N, N m]. status: see enum."""

    f: tuple[float, ...]
    achieved: tuple[float, float, float, float]
    status: AllocationStatus


_PRIORITY_ROWS = ((1, 2), (3,), (0,))  # roll/pitch, then yaw, then collective thrust
# with too few healthy rotors for 4 DOF (set_rotor_failed): roll/pitch, thrust, then yaw
_DEGRADED_PRIORITY_ROWS = ((1, 2), (0,), (3,))
_STAGE_TOL = 1e-6
_ATTAIN_TOL = 1e-9  # slack of the attainable-set tests [N, N m along unit normals]
_STAGE_REG = 1e-6
_FIXED_WIDEN_N = 1e-6  # a point box [f, f] opened by this much when a stage fails [N]
_DEMAND_REACH = 1e3  # fallback demands beyond this many times a row's reach are scaled


def _dense_solver(max_iter: int | None) -> piqp.DenseSolver:
    solver = piqp.DenseSolver()
    solver.settings.verbose = False
    solver.settings.compute_timings = False
    if max_iter is not None:
        solver.settings.max_iter = max_iter
    # P, A and G never change after setup (only b, c, h and the box do), so the Ruiz
    # scaling computed at setup stays valid: reusing it saves about 8 us per solve and
    # changes the solution by < 1e-9 N (measured on the bench's bound-active demands).
    solver.settings.preconditioner_reuse_on_update = True
    return solver


class AttainableSet:
    """What rows R of Gamma can reach inside the box: {Gamma_R f : lb <= f <= ub}.

    This is a zonotope (the attainable moment set of control allocation, Durham 1993):
    with c = (lb + ub)/2, r = (ub - lb)/2 and g_i the columns of Gamma_R (d rows), it is
    Gamma_R c + {sum_i g_i s_i : |s_i| <= r_i}. Each of its facets is spanned by d - 1 of
    the g_i, so with n_k the unit normals of every such (d - 1)-subset of rank d - 1 it is
    exactly the intersection of the slabs
        |n_k^T (t_R - Gamma_R c)| <= sum_i |n_k^T g_i| r_i.
    Both sides of each slab are linear in z = [taubar (4); lb (nr); ub (nr)], so the
    tests are one mat-vec each on z: H z <= 0 for membership, and the interval of row j
    (R's last row) with the other rows of R at taubar's values is [max(L z), min(U z)]
    (z's entry j is not used). Gamma_R must have rank d (the rows of a rank-4 Gamma do).
    """

    def __init__(self, Gamma: np.ndarray, rows: list[int]) -> None:
        G_R = Gamma[rows, :]
        d, n = G_R.shape
        normals: dict[tuple[float, ...], np.ndarray] = {}
        for subset in combinations(range(n), d - 1):
            _, sv, vt = np.linalg.svd(G_R[:, list(subset)].T)
            if sv[-1] <= 1e-9 * sv[0]:
                continue  # these generators span less than a hyperplane: no facet
            nk = vt[-1]
            nk = nk if nk[np.argmax(np.abs(nk) > 1e-9)] > 0 else -nk
            normals.setdefault(tuple(np.round(nk, 9)), nk)
        N = np.array(list(normals.values()))  # unit facet normals [m x d]
        NG = N @ G_R  # n_k^T g_i
        aNG = np.abs(NG)
        N4 = np.zeros((len(N), 4))  # the normals acting on the whole taubar
        N4[:, rows] = N
        # n^T t - n^T G c - |n^T G| r <= 0 and -n^T t + n^T G c - |n^T G| r <= 0, in z
        upper = np.hstack([N4, 0.5 * (aNG - NG), -0.5 * (NG + aNG)])
        lower = np.hstack([-N4, 0.5 * (NG + aNG), 0.5 * (NG - aNG)])
        self.H = np.vstack([upper, lower])
        # interval of the last row j: a t_j + rest_k z <= 0 per slab side, a = +-n_k,j
        j = rows[-1]
        a = np.concatenate([N4[:, j], -N4[:, j]])
        rest = self.H.copy()
        rest[:, j] = 0.0
        keep = np.abs(a) > 1e-9
        bound = -rest[keep] / a[keep, None]  # t_j <= bound z (a > 0) or >= (a < 0)
        lower_bounds, upper_bounds = bound[a[keep] < 0], bound[a[keep] > 0]
        self._LU = np.vstack([lower_bounds, upper_bounds])  # both in one mat-vec
        self._nL = len(lower_bounds)

    def contains(self, z: np.ndarray, tol: float) -> bool:
        """True if taubar's rows R are attainable in the box, to within tol (along the
        unit normals) [N, N m]; z = [taubar; lb; ub]."""
        return bool((self.H @ z).max() <= tol)

    def interval(self, z: np.ndarray) -> tuple[float, float]:
        """[lo, hi] of the last row of R attainable with the other rows of R at taubar's
        values in z (empty, lo > hi, if those are not attainable themselves)."""
        v = (self._LU @ z).tolist()
        return max(v[: self._nL]), min(v[self._nL :])


class ThrustAllocator:
    """CA2 for one airframe; keeps f^- (previous commands) for the rate bound (65).

    period_s: allocation period [s] (the attitude loop's), which scales df_max_N_per_s.
    max_iter: PIQP's iteration cap per solve (None: PIQP's default); a solve that reaches
    it is a solver failure (status SOLVER_FAILED, module docstring).
    """

    def __init__(self, airframe: Airframe, period_s: float, max_iter: int | None = None) -> None:
        if max_iter is not None and max_iter < 1:
            raise ValueError(f"max_iter must be >= 1 (got {max_iter})")
        self._max_iter = max_iter
        act = airframe.actuator
        self.nr = airframe.nr
        self.f_min = act.f_min_N
        self.f_max = act.f_max_N
        self.df_max = act.df_max_N_per_s * period_s  # (65) per update [N]
        self.Gamma = gamma_matrix(airframe)
        self._Gamma_pinv = [tuple(map(float, row)) for row in np.linalg.pinv(self.Gamma)]
        # a row's reach: the largest |(Gamma f)_i| over the box [0, fmax] [N or N m]
        self._row_reach = np.maximum(np.abs(self.Gamma).sum(axis=1) * self.f_max, 1e-9)
        self._Gamma_cols = [tuple(map(float, col)) for col in self.Gamma.T]
        n = self.nr
        self._lb = np.empty(n)
        self._ub = np.empty(n)
        # The QP (62)-(65), set up once; b and the box are updated each step.
        self._qp = _dense_solver(self._max_iter)
        self._qp_b = np.zeros(4)
        self._qp.setup(
            np.asfortranarray(2.0 * np.eye(n)),
            np.zeros(n),
            np.asfortranarray(self.Gamma),
            self._qp_b,
            None,
            None,
            None,
            np.full(n, self.f_min),
            np.full(n, self.f_max),
        )
        # Fallback stages, also set up once.
        self._stages = self._build_stages(_PRIORITY_ROWS)
        # nr > 4: the attainable sets of the priority prefixes (roll/pitch; + yaw; + thrust),
        # for the exact feasibility test of the QP and the fallback's closed-form priorities
        self._attainable: list[tuple[list[int], AttainableSet]] = []
        if n > 4:
            prefix: list[int] = []
            for rows in _PRIORITY_ROWS:
                prefix = prefix + list(rows)
                self._attainable.append((prefix, AttainableSet(self.Gamma, prefix)))
        self._z = np.zeros(4 + 2 * n)  # [taubar; lb; ub] for the attainable-set tests
        # nr = 4 with every rotor's thrust rising with F: the closed-form fallback
        # (_fallback_quad); rows of Gamma^-1 and their (F, Tz) coefficients (b_i, c_i)
        self._quad = None
        if n == 4 and all(row[0] > 1e-9 for row in self._Gamma_pinv):
            self._quad = (self._Gamma_pinv, [(row[0], row[3]) for row in self._Gamma_pinv])
        self._failed: dict[int, float] = {}  # declared rotor failures (set_rotor_failed)
        # Lower thrust bound of the healthy rotors while a failure is declared [N]: the idle
        # thrust fmin is a nominal-flight convention; after a failure stopping a motor is
        # allowed (0 N), so e.g. a quad's rotor opposite the failed one can follow it to 0
        # and a hexa can balance its yaw torque (with fmin > 0 neither can).
        self.failure_f_min_N = 0.0
        self._nominal_stages: list | None = None
        self._degraded_stages: list | None = None
        self._degraded = False
        self.reset()

    def reset(self, f_prev: tuple[float, ...] | None = None) -> None:
        """Forget the previous commands; f^- [N] defaults to fmin on every rotor (motors idle).

        f_prev is clipped to the range a command can have: [fmin, fmax] nominally; with
        declared failures, [failure_f_min_N, fmax] for the healthy rotors (they may have
        been commanded below fmin) and the declared thrust for the failed ones.
        """
        if f_prev is None:
            f_prev = (self.f_min,) * self.nr
        if len(f_prev) != self.nr:
            raise ValueError(f"f_prev has {len(f_prev)} rotors, airframe has {self.nr}")
        lo, hi, failed = self.f_min, self.f_max, self._failed
        if failed:
            lo = self.failure_f_min_N
        self.f_prev = tuple(
            failed[i] if i in failed else min(max(float(x), lo), hi) for i, x in enumerate(f_prev)
        )

    def allocate(self, Fbar: float, Tbar_B: tuple[float, float, float]) -> AllocationResult:
        """Thrusts [N] for the demand taubar = [Fbar [N]; Tbar_B [N m]] (63), bounds (64)-(65)."""
        t0, t1, t2, t3 = Fbar, Tbar_B[0], Tbar_B[1], Tbar_B[2]
        tau = (t0, t1, t2, t3)
        f_prev, df, fmin, fmax = self.f_prev, self.df_max, self.f_min, self.f_max
        lb = [fmin if fp - df < fmin else fp - df for fp in f_prev]  # (64)-(65) merged
        ub = [fmax if fp + df > fmax else fp + df for fp in f_prev]
        if not math.isfinite(t0 + t1 + t2 + t3):  # any NaN or inf
            f = tuple(min(max(fp, lo), hi) for fp, lo, hi in zip(f_prev, lb, ub, strict=True))
            return self._finish(f, AllocationStatus.INVALID_DEMAND)
        if self._failed:  # declared rotor failures: the box of each is [f, f]
            return self._allocate_with_failures(tau, lb, ub)
        f_star = [r[0] * t0 + r[1] * t1 + r[2] * t2 + r[3] * t3 for r in self._Gamma_pinv]
        inside = True
        for x, lo, hi in zip(f_star, lb, ub, strict=True):
            if x < lo or x > hi:
                inside = False
                break
        if inside:
            return self._finish(tuple(f_star), AllocationStatus.INTERIOR_MIN_NORM)
        self._lb[:] = lb
        self._ub[:] = ub
        if self.nr > 4:
            return self._allocate_qp(np.asarray(tau), f_star)
        if self._quad is not None:
            f = self._fallback_quad(tau, lb, ub)
            if f is not None:
                return self._finish(f, AllocationStatus.FALLBACK)
        return self._finish(*self._fallback_stages(np.asarray(tau), f_star))

    def _fallback_quad(
        self, tau: tuple[float, float, float, float], lb: list[float], ub: list[float]
    ) -> tuple[float, ...] | None:
        """The prioritised fallback in closed form for nr = 4 (Gamma invertible), when the
        roll/pitch demand itself can be met; None otherwise (then the PIQP stages run).

        With f = Gamma^-1 [F; Tx; Ty; Tz] and (Tx, Ty) fixed at the demand, rotor i reads
        f_i = a_i + b_i F + c_i Tz, and its box lb_i <= f_i <= ub_i is a slab in the (F, Tz)
        plane. For b_i > 0 a Tz is feasible iff the F-intervals of all slabs overlap:
        (L_i - c_i Tz) / b_i <= (U_j - c_j Tz) / b_j for every pair (i, j), with
        L = lb - a, U = ub - a: each pair bounds Tz linearly, so the feasible Tz form an
        interval. Stage 2 (yaw) takes the demanded Tz clipped to it, stage 3 (thrust) the
        demanded F clipped to the F-interval at that Tz. This is the lexicographic optimum
        the PIQP stages compute (they differ by their 1e-6 regularisation only; tested).
        """
        inv, bc = self._quad
        t1, t2 = tau[1], tau[2]
        L, U = [], []
        for (_, g1, g2, _), lo, hi in zip(inv, lb, ub, strict=True):
            a = g1 * t1 + g2 * t2
            L.append(lo - a)
            U.append(hi - a)
        tz_lo, tz_hi = -math.inf, math.inf
        eps = 1e-12
        for i, (bi, ci) in enumerate(bc):
            for j, (bj, cj) in enumerate(bc):
                # Tz (cj/bj - ci/bi) <= Uj/bj - Li/bi
                k = cj / bj - ci / bi
                r = U[j] / bj - L[i] / bi
                if abs(k) < 1e-12:
                    if r < -eps:
                        return None  # roll/pitch not reachable: the PIQP stages decide
                elif k > 0.0:
                    tz_hi = min(tz_hi, r / k)
                else:
                    tz_lo = max(tz_lo, r / k)
        if tz_lo > tz_hi + eps:
            return None
        tz = min(max(tau[3], tz_lo), tz_hi)
        F_lo = max((Li - ci * tz) / bi for Li, (bi, ci) in zip(L, bc, strict=True))
        F_hi = min((Ui - ci * tz) / bi for Ui, (bi, ci) in zip(U, bc, strict=True))
        F = min(max(tau[0], F_lo), max(F_lo, F_hi))
        f = [g0 * F + g1 * t1 + g2 * t2 + g3 * tz for g0, g1, g2, g3 in inv]
        return tuple(min(max(x, lo), hi) for x, lo, hi in zip(f, lb, ub, strict=True))

    # ------------------------------------------------------------------ rotor failures

    def set_rotor_failed(self, i: int, thrust_N: float) -> None:
        """Declare rotor i (0-based) failed, giving thrust_N [N] whatever its command.

        Its box (64)-(65) becomes [thrust_N, thrust_N] (range and rate), so CA2 re-allocates
        the demand to the other rotors; the PIQP problems keep their setup, only the
        bounds change. thrust_N is taken as it is (a stuck rotor may be outside [fmin, fmax],
        e.g. 0 N below fmin). If the remaining columns of Gamma cannot span the 4 DOF
        (nr = 4: three rotors), `degraded` is True and the fallback's priorities become
        roll/pitch > collective thrust > yaw: the vehicle stays upright and holds its
        thrust while the yaw torque is whatever is left (the vehicle spins about z_B).
        """
        if not 0 <= i < self.nr:
            raise ValueError(f"rotor index {i} out of range 0..{self.nr - 1}")
        if not math.isfinite(thrust_N):
            raise ValueError(f"failed rotor thrust must be finite (got {thrust_N})")
        self._failed[i] = float(thrust_N)
        self._update_failures()

    def clear_failures(self) -> None:
        """Forget every declared failure (back to the nominal problem)."""
        self._failed.clear()
        self._update_failures()

    @property
    def failed(self) -> dict[int, float]:
        """{rotor index: declared thrust [N]} of the rotors declared failed."""
        return dict(self._failed)

    @property
    def degraded(self) -> bool:
        """True if the healthy rotors cannot produce all 4 DOF (rank of their Gamma < 4)."""
        return self._degraded

    def _update_failures(self) -> None:
        free = [j for j in range(self.nr) if j not in self._failed]
        G_free = self.Gamma[:, free]
        self._free = free
        self._free_pinv = np.linalg.pinv(G_free) if free else np.zeros((0, 4))
        self._degraded = np.linalg.matrix_rank(G_free) < 4
        if self._nominal_stages is None:
            self._nominal_stages = self._stages
        if self._degraded:
            if self._degraded_stages is None:
                self._degraded_stages = self._build_stages(_DEGRADED_PRIORITY_ROWS)
            self._stages = self._degraded_stages
        else:
            self._stages = self._nominal_stages
        f_prev = list(self.f_prev)
        for j, fj in self._failed.items():
            f_prev[j] = fj
        self.f_prev = tuple(f_prev)

    def _allocate_with_failures(self, tau, lb: list[float], ub: list[float]) -> AllocationResult:
        """allocate() with declared failures: the same steps 1-3 on the reduced problem."""
        failed = self._failed
        lo, df = self.failure_f_min_N, self.df_max
        for j in self._free:  # (64) relaxed to failure_f_min_N, (65) kept
            lb[j] = max(lo, self.f_prev[j] - df)
        for j, fj in failed.items():
            lb[j] = ub[j] = fj
        self._lb[:] = lb
        self._ub[:] = ub
        t = np.asarray(tau, dtype=float)
        rest = t - self.Gamma[:, list(failed)] @ np.array(list(failed.values()))
        f = np.array(lb)
        f[self._free] = self._free_pinv @ rest
        exact = np.max(np.abs(self.Gamma @ f - t)) <= 1e-9 * (1.0 + np.max(np.abs(t)))
        if exact and np.all(f >= self._lb) and np.all(f <= self._ub):
            return self._finish(tuple(map(float, f)), AllocationStatus.INTERIOR_MIN_NORM)
        if not self._degraded:
            return self._allocate_qp(t, list(f))
        return self._finish(*self._fallback_stages(t, list(f)))

    def _allocate_qp(self, tau: np.ndarray, f_star: list[float]) -> AllocationResult:
        """Steps 2-3 for nr > 4 (Gamma of rank 4), with the box in self._lb, self._ub.

        The attainable set of all four rows decides exactly whether the QP is feasible, so
        PIQP is called only on a feasible QP. If it is not, the fallback's priorities are
        met in closed form on the attainable sets of the priority prefixes: roll/pitch at
        the demand if attainable, then the yaw torque clipped to its attainable interval
        (roll/pitch fixed), then the thrust clipped to its interval (roll/pitch/yaw
        fixed); this nearest attainable demand taubar* is the lexicographic optimum's
        wrench, and the QP (62)-(65) for taubar* (PIQP) gives its minimum-norm thrusts.
        Only when roll/pitch are not attainable, or PIQP fails, do the PIQP stages run (a
        failed QP makes the status SOLVER_FAILED whatever the stages give).
        """
        lb, ub, z, n = self._lb, self._ub, self._z, self.nr
        z[:4] = tau
        z[4 : 4 + n] = lb
        z[4 + n :] = ub
        (_, rp_set), *later = self._attainable
        qp_failed = False
        if later[-1][1].contains(z, _ATTAIN_TOL):
            f = self._solve_qp(tau)
            if f is not None:
                return self._finish(f, AllocationStatus.OPTIMAL_QP)
            qp_failed = True
        elif rp_set.contains(z, _ATTAIN_TOL):
            for rows, aset in later:
                lo, hi = aset.interval(z)
                if lo > hi:  # the other rows just outside, within the tolerance: the middle
                    lo = hi = 0.5 * (lo + hi)
                j = rows[-1]
                z[j] = min(max(z[j], lo), hi)
            f = self._solve_qp(z[:4])
            if f is not None:
                return self._finish(f, AllocationStatus.FALLBACK)
            qp_failed = True
        f, status = self._fallback_stages(tau, f_star)
        return self._finish(f, AllocationStatus.SOLVER_FAILED if qp_failed else status)

    def _solve_qp(self, taubar: np.ndarray) -> tuple[float, ...] | None:
        """The QP (62)-(65) for the wrench taubar in PIQP, box self._lb / self._ub: the
        thrusts [N] clipped to the box, or None if PIQP does not solve it to finite ones."""
        self._qp_b[:] = taubar
        self._qp.update(b=self._qp_b, x_l=self._lb, x_u=self._ub)
        if self._qp.solve() != piqp.PIQP_SOLVED:
            return None
        f = self._clip(self._qp.result.x)
        return f if math.isfinite(sum(f)) else None

    def _build_stages(self, priority: tuple[tuple[int, ...], ...]) -> list:
        """Fallback stages (module docstring, step 3) for a priority order of Gamma's rows.

        Stage k: min |A_k f - taubar_k|^2 + reg |f|^2, i.e. P = 2 (A_k^T A_k + reg I) and
        c = C_k taubar with C_k = -2 A_k^T S_k (S_k selects rows_k of taubar), subject to
        the box and |G_k f - h| <= tol, G_k = the rows kept from the earlier stages.
        """
        n = self.nr
        box = (np.full(n, self.f_min), np.full(n, self.f_max))
        stages = []
        for k, rows in enumerate(priority):
            A_k = self.Gamma[list(rows), :]
            P = np.asfortranarray(2.0 * A_k.T @ A_k + 2.0 * _STAGE_REG * np.eye(n))
            S_k = np.eye(4)[list(rows), :]
            C_k = -2.0 * A_k.T @ S_k  # c = C_k taubar  [n x 4]
            kept = [r for prev in priority[:k] for r in prev]
            solver = _dense_solver(self._max_iter)
            if kept:
                z = np.zeros(len(kept))
                G = np.asfortranarray(self.Gamma[kept, :])
                solver.setup(P, np.zeros(n), None, None, G, z, z, *box)
            else:
                G = None
                solver.setup(P, np.zeros(n), None, None, None, None, None, *box)
            stages.append((rows, kept, C_k, G, solver))
        return stages

    def _fallback_stages(
        self, tau: np.ndarray, f_star
    ) -> tuple[tuple[float, ...], AllocationStatus]:
        """The prioritised fallback stage by stage in PIQP (module docstring, step 3),
        starting from the minimum-norm thrusts f_star [N] clipped to the box.

        Returns the thrusts [N] and FALLBACK, or SOLVER_FAILED with the last solved stage's
        thrusts (the clipped f_star if the first stage fails) when a stage's PIQP solve
        does not report solved or gives non-finite thrusts."""
        lb, ub = self._lb, self._ub
        f = np.minimum(np.maximum(np.asarray(f_star, dtype=float), lb), ub)
        tau = np.array(tau, dtype=float)
        for rows, kept, C_k, G, solver in self._stages:
            # a demand far beyond reach (a fuzzed state asked for 1e75 N m) is scaled down
            # to _DEMAND_REACH times the reach, each stage's rows together: the same
            # direction, so the same stage optimum, and numbers PIQP can square
            idx = list(rows)
            over = float(np.max(np.abs(tau[idx]) / self._row_reach[idx]))
            if over > _DEMAND_REACH:
                tau[idx] *= _DEMAND_REACH / over
            x = self._solve_stage(solver, C_k @ tau, G @ f if kept else None)
            if x is None:
                return tuple(f.tolist()), AllocationStatus.SOLVER_FAILED
            f = np.minimum(np.maximum(x, lb), ub)
        return tuple(f.tolist()), AllocationStatus.FALLBACK

    def _solve_stage(self, solver, c: np.ndarray, h: np.ndarray | None) -> np.ndarray | None:
        """One fallback stage in PIQP: its solution, or None if PIQP does not solve it to
        finite values. h: what the earlier stages achieved (None for the first stage).

        An interior-point solver can declare a stage infeasible when a rotor's box is a
        point ([f, f], a declared failure): the stage is then solved once more with the
        point boxes opened by +-_FIXED_WIDEN_N (its answer is clipped to the true box)."""
        x_l, x_u = self._lb, self._ub
        for retry in (False, True):
            if retry:
                fixed = (x_u - x_l) < 2.0 * _FIXED_WIDEN_N
                if not fixed.any():
                    return None
                x_l = np.where(fixed, x_l - _FIXED_WIDEN_N, x_l)
                x_u = np.where(fixed, x_u + _FIXED_WIDEN_N, x_u)
            if h is None:
                solver.update(c=c, x_l=x_l, x_u=x_u)
            else:
                solver.update(c=c, h_l=h - _STAGE_TOL, h_u=h + _STAGE_TOL, x_l=x_l, x_u=x_u)
            if solver.solve() == piqp.PIQP_SOLVED and np.all(np.isfinite(solver.result.x)):
                return solver.result.x
        return None

    def _clip(self, x: np.ndarray) -> tuple[float, ...]:
        """x clipped to the box (64)-(65) of this step."""
        return tuple(np.minimum(np.maximum(x, self._lb), self._ub).tolist())

    def _finish(self, f: tuple[float, ...], status: AllocationStatus) -> AllocationResult:
        self.f_prev = f
        F, Tx, Ty, Tz = 0.0, 0.0, 0.0, 0.0
        for fi, (g0, g1, g2, g3) in zip(f, self._Gamma_cols, strict=True):
            F += g0 * fi
            Tx += g1 * fi
            Ty += g2 * fi
            Tz += g3 * fi
        return AllocationResult(f=f, achieved=(F, Tx, Ty, Tz), status=status)
