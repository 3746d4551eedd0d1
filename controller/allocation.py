"""Control allocation: body wrench command → per-wing targets, as checked CasADi QPs.

The effectiveness model (vehicle geometry and wing characterization → B, c0 and the bounds) is
:mod:`flapinv.controller.effectiveness`: the wingbeat-averaged body wrench w = (thrust, roll,
pitch, yaw) is affine in the per-wing variables u (each wing's mean lift, N, and stroke offset,
rad): w = B u + c0, each u_i bounded by its achievable envelope [lower_i, upper_i]. This module
only turns it into an :class:`AllocationProblem` (axis scales, weights, trim preference) and
solves it.

Level 0 (weighted least squares, Härkegård 2002): min ‖W_v(Bu + c0 − v)‖² + γ‖W_u(u − u_p)‖²
(+ γ_p‖W_u(u − u_pref)‖², optional and smaller, toward a preferred trim) over the box,
u_p = the previous answer (the small change penalty). If no bound is active (unsaturated) this
is the answer, and it is exactly the weighted (damped) pseudo-inverse
u = u_p + (BᵀW_v²B + γW_u²)⁻¹BᵀW_v²(v − c0 − Bu_p) (with γ_p = 0). If a bound is active (saturated),
priorities apply as in PX4's sequential desaturation and ArduPilot's motor mixer: level 1
minimises the error of the primary axes (thrust, roll, pitch) alone; level 2 then minimises the
yaw error while holding the primary wrench at the level-1 value (linear constraints), so yaw
only gets what is left. (Axes the vehicle cannot produce at all, e.g. pitch and yaw of the
two-wing pair, simply keep their error; within a level the weights W_v decide.)

All QPs are solved by DAQP from the casadi wheel (never qrqp, which can report success while
violating bounds; docs/allocation.md §3), warm-started from the previous
solution, on variables scaled into [−1, 1] and wrench rows scaled by ``axis_scale``. Every solve
is checked — solver status, finiteness, bound and constraint violation, KKT stationarity residual
with the returned multipliers, and (box-only levels) that the objective is no worse than the
clipped closed-form answer. A failed or lying solve is replaced by that clipped weighted
pseudo-inverse (always inside the bounds) and counted.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import TYPE_CHECKING, TypedDict

import casadi as ca
import numpy as np

from flapinv.controller.codegen import STEP_REASONS
from flapinv.controller.effectiveness import split_columns, vehicle_effectiveness
from flapinv.controller.split_cycle import MAX_SPLIT, SplitSweep
from flapinv.errors import FlapinvError

if TYPE_CHECKING:
    from flapinv.controller.characterization import WingCharacterization
    from flapinv.controller.codegen import CAllocStep
    from flapinv.controller.vehicle import VehicleParams

Array = np.ndarray


class QPResult(TypedDict):
    """One QP answer: the solution ``x`` and multipliers ``lam_x``, ``lam_a``, the solver's
    ``success`` flag and ``status`` text."""

    x: Array
    lam_x: Array
    lam_a: Array
    success: bool
    status: str


QPSolver = Callable[..., QPResult]
"""A QP solve: keyword arguments h, g, a, lbx, ubx, lba, uba, x0, lam_x0, lam_a0 → :class:`QPResult`."""
LevelTerms = tuple[Array, Array, Array, Array, Array, float]
"""A priority level's constant QP parts: row indices, H, 2BᵀW_v², c0 rows, H⁻¹ and max|H|."""

PRIMARY_AXES: tuple[int, ...] = (0, 1, 2)
"""Thrust, roll and pitch: satisfied first when the command is infeasible."""
SECONDARY_AXES: tuple[int, ...] = (3,)
"""Yaw: sacrificed first."""
UNACTUATED_FRACTION = 0.05
"""Torque authority below this fraction of weight × 10 mm counts as none (see vehicle_problem)."""


@dataclass(frozen=True)
class AllocationProblem:
    """The fixed part of the allocation (SI units).

    ``effectiveness`` B [4, m] (N or N·m per unit of each variable: N of lift, rad of offset);
    ``offset`` c0 [4]; ``lower``/``upper`` [m] per-variable bounds; ``axis_scale`` [4] wrench
    scale per axis (N, N·m: the row normalisation, e.g. weight and torque authority);
    ``axis_weights`` [4] W_v within a priority level (–; 0 = an axis left alone);
    ``variable_weights`` [m] W_u (–); ``change_penalty`` γ on the scaled variables (–)
    toward the previous answer; ``preference_penalty`` γ_p (–, smaller) toward ``preferred`` [m]
    (SI; None = no preference), which keeps redundant variables from drifting.
    """

    effectiveness: Array
    offset: Array
    lower: Array
    upper: Array
    axis_scale: Array
    axis_weights: Array = field(default_factory=lambda: np.ones(4))
    variable_weights: Array | None = None
    change_penalty: float = 1e-3
    preferred: Array | None = None
    preference_penalty: float = 0.0

    def __post_init__(self) -> None:
        b = np.asarray(self.effectiveness, dtype=np.float64)
        m = b.shape[1] if b.ndim == 2 else -1
        if b.ndim != 2 or b.shape[0] != 4:
            raise FlapinvError(f"allocation: effectiveness must be [4, m], got {b.shape}")
        for name, size in (("offset", 4), ("lower", m), ("upper", m), ("axis_scale", 4), ("axis_weights", 4)):
            arr = np.asarray(getattr(self, name), dtype=np.float64)
            if arr.shape != (size,) or not np.isfinite(arr).all():
                raise FlapinvError(f"allocation: {name} must be {size} finite numbers, got {arr}")
        if np.any(np.asarray(self.lower) > np.asarray(self.upper)):
            raise FlapinvError("allocation: lower bound above upper bound")
        if np.any(np.asarray(self.axis_scale) <= 0) or self.change_penalty <= 0:
            raise FlapinvError("allocation: axis_scale and change_penalty must be positive")
        if np.any(np.asarray(self.axis_weights) < 0):
            raise FlapinvError("allocation: axis_weights must be non-negative")

    @property
    def actuated(self) -> Array:
        """[4] bool: axes with a nonzero weight (the others are left to themselves)."""
        return np.asarray(self.axis_weights) > 0

    @property
    def n_vars(self) -> int:
        return int(np.asarray(self.effectiveness).shape[1])

    @property
    def variable_scale(self) -> Array:
        """Per-variable scale: the larger bound magnitude (so the scaled box lies in [−1, 1])."""
        s = np.maximum(np.abs(self.lower), np.abs(self.upper))
        return np.where(s > 0, s, 1.0)


@dataclass
class AllocationResult:
    """One allocation: ``u`` [m] per-wing lift (N), ``achieved`` [4] = B u + c0, ``error`` [4] =
    achieved − command, ``levels`` priority levels solved (1 or 3), ``feasible`` the full command
    met within ``feasible_tol`` (scaled), ``saturated`` [m] variables at a bound, ``fallback`` the
    checked answer was replaced (``reason``), ``solve_s`` wall time of all QPs (s)."""

    u: Array
    achieved: Array
    error: Array
    levels: int
    feasible: bool
    saturated: Array
    fallback: bool
    reason: str
    solve_s: float


def daqp_solver(n_vars: int, n_rows: int) -> QPSolver:
    """A DAQP solve of fixed dense sparsity (casadi ``conic`` plugin ``daqp``)."""
    sp_h = ca.Sparsity.dense(n_vars, n_vars)
    sp_a = ca.Sparsity.dense(n_rows, n_vars)
    conic = ca.conic("allocation_qp", "daqp", {"h": sp_h, "a": sp_a}, {"error_on_fail": False})

    def solve(**kw: Array) -> QPResult:
        args = {k: v for k, v in kw.items() if v is not None}
        if n_rows == 0:
            for k in ("a", "lba", "uba", "lam_a0"):
                args.pop(k, None)
        try:
            res = conic(**args)
        except RuntimeError as exc:
            return {
                "x": np.full(n_vars, np.nan),
                "lam_x": np.zeros(n_vars),
                "lam_a": np.zeros(n_rows),
                "success": False,
                "status": f"exception: {str(exc).splitlines()[0]}",
            }
        stats = conic.stats()
        return {
            "x": np.asarray(res["x"]).ravel(),
            "lam_x": np.asarray(res["lam_x"]).ravel(),
            "lam_a": np.asarray(res["lam_a"]).ravel() if n_rows else np.zeros(0),
            "success": bool(stats.get("success", False)),
            "status": str(stats.get("return_status", "")),
        }

    return solve


def c_solver(n_vars: int, n_rows: int) -> QPSolver:
    """The generated C solver of :mod:`flapinv.controller.codegen` (compiled on first use)."""
    from flapinv.controller.codegen import CQPSolver

    return CQPSolver(n_vars, n_rows)


c_solver.backend = "generated C (DAQP)"  # type: ignore[attr-defined]
daqp_solver.backend = "CasADi DAQP"  # type: ignore[attr-defined]


def default_solver_factory(n_vars: int = 4) -> Callable[[int, int], QPSolver]:
    """:func:`c_solver` if the generated solver of ``n_vars`` variables compiles here (gcc), else
    :func:`daqp_solver`."""
    from flapinv.controller.codegen import load_library

    try:
        load_library(n_vars)
    except (FlapinvError, OSError):
        return daqp_solver
    return c_solver


@dataclass
class _Level:
    rows: tuple[int, ...]
    constrained: tuple[int, ...]
    solver: QPSolver
    lam_x: Array
    lam_a: Array


class Allocator:
    """Solves :class:`AllocationProblem` for one command at a time, keeping the warm start,
    the previous answer (for the change penalty) and the counters.

    ``solver_factory(n_vars, n_rows)`` builds the QP solver of each level (default
    :func:`default_solver_factory`: the generated C solver, the CasADi DAQP call if it cannot be
    compiled; the tests pass a lying one and one that checks the C solver against CasADi on every
    solve). ``backend`` names the solver in use. Tolerances: bounds ``bound_tol`` (DAQP's primal tolerance; an
    accepted answer is then projected onto the box, so returned answers never leave it) and
    constraints ``constraint_tol`` in scaled units, KKT stationarity ``kkt_tol`` relative to the
    gradient scale, objective ``objective_tol`` relative, and feasibility ``feasible_tol`` of the
    scaled wrench error (reported only).
    """

    def __init__(
        self,
        problem: AllocationProblem,
        solver_factory: Callable[[int, int], QPSolver] | None = None,
        bound_tol: float = 1e-6,
        constraint_tol: float = 1e-6,
        kkt_tol: float = 1e-6,
        objective_tol: float = 1e-9,
        feasible_tol: float = 1e-4,
    ) -> None:
        self.problem = p = problem
        whole_in_c = solver_factory is None
        if solver_factory is None:
            solver_factory = default_solver_factory(p.n_vars)
        whole_in_c = whole_in_c and solver_factory is c_solver
        self.backend = getattr(solver_factory, "backend", getattr(solver_factory, "__name__", "custom"))
        self.tol = dict(bound=bound_tol, constraint=constraint_tol, kkt=kkt_tol, objective=objective_tol)
        self.feasible_tol = feasible_tol
        self.saturation_tol = 1e-6
        m = p.n_vars
        self._sx = p.variable_scale
        self._b = np.asarray(p.effectiveness, dtype=np.float64) * self._sx[None, :] / np.asarray(p.axis_scale)[:, None]
        self._c0 = np.asarray(p.offset, dtype=np.float64) / np.asarray(p.axis_scale)
        self._lb = np.asarray(p.lower, dtype=np.float64) / self._sx
        self._ub = np.asarray(p.upper, dtype=np.float64) / self._sx
        wu = np.ones(m) if p.variable_weights is None else np.asarray(p.variable_weights, dtype=np.float64)
        self._r = p.change_penalty * wu**2
        self._rp = (p.preference_penalty if p.preferred is not None else 0.0) * wu**2
        self._pref = np.zeros(m) if p.preferred is None else np.asarray(p.preferred, dtype=np.float64) / self._sx
        self._wv2 = np.asarray(p.axis_weights, dtype=np.float64) ** 2
        self._r2, self._pref_g = 2.0 * self._r, 2.0 * self._rp * self._pref
        self._cache: dict[tuple[int, ...], LevelTerms] = {}
        all_rows = tuple(range(4))
        self._levels = [
            _Level(all_rows, (), solver_factory(m, 0), np.zeros(m), np.zeros(0)),
            _Level(PRIMARY_AXES, (), solver_factory(m, 0), np.zeros(m), np.zeros(0)),
            _Level(
                SECONDARY_AXES,
                PRIMARY_AXES,
                solver_factory(m, len(PRIMARY_AXES)),
                np.zeros(m),
                np.zeros(len(PRIMARY_AXES)),
            ),
        ]
        self._a = {lv.constrained: self._b[list(lv.constrained)] for lv in self._levels}
        self._none = np.zeros(0)
        self._step = self._c_step() if whole_in_c else None
        if self._step is not None:
            self.backend = "generated C (DAQP, levels and checks in C)"
        self.previous = np.clip(np.zeros(m), self._lb, self._ub)
        self.solves = 0
        self.fallbacks = 0
        self.fallback_reasons: dict[str, int] = {}
        self.solve_times: list[float] = []

    def _c_step(self) -> CAllocStep:
        """The whole checked solve in C (:class:`flapinv.controller.codegen.CAllocStep`) on this
        allocator's levels, terms and tolerances."""
        from flapinv.controller.codegen import CAllocStep

        levels = [self._terms(lv.rows) for lv in self._levels]
        return CAllocStep(
            levels, self._a[PRIMARY_AXES], self._lb, self._ub, self._r2, self._pref_g, self.tol, self.saturation_tol
        )

    def reset(self, u: Array) -> None:
        """Set the previous answer (the change penalty's reference), e.g. to the hover trim."""
        self.previous = np.clip(np.asarray(u, dtype=np.float64) / self._sx, self._lb, self._ub)

    def closed_form(self, v: Array, u_prev: Array | None = None) -> Array:
        """The level-0 minimiser without bounds (weighted damped pseudo-inverse), in SI units."""
        xp = self.previous if u_prev is None else np.asarray(u_prev, dtype=np.float64) / self._sx
        h, g = self._quadratic(tuple(range(4)), np.asarray(v, dtype=np.float64) / self.problem.axis_scale, xp)
        return np.linalg.solve(h, -g) * self._sx

    def _terms(self, rows: tuple[int, ...]) -> LevelTerms:
        """The constant parts of a level's QP (computed once): row indices, H, 2BᵀW_v², c0 rows,
        H⁻¹ and max|H|."""
        terms = self._cache.get(rows)
        if terms is None:
            idx = np.asarray(rows, dtype=np.intp)
            b, w = self._b[idx], self._wv2[idx]
            h = 2.0 * (b.T * w) @ b + 2.0 * np.diag(self._r + self._rp)
            terms = (idx, h, 2.0 * (b.T * w), self._c0[idx], np.linalg.inv(h), np.abs(h).max())
            self._cache[rows] = terms
        return terms

    def _quadratic(self, rows: tuple[int, ...], v_scaled: Array, xp: Array) -> tuple[Array, Array]:
        idx, h, bw2, c0, _, _ = self._terms(rows)
        g = bw2 @ (c0 - v_scaled[idx]) - self._r2 * xp - self._pref_g
        return h, g

    def _check(
        self,
        res: QPResult,
        h: Array,
        g: Array,
        a: Array,
        lba: Array,
        uba: Array,
        reference: Array | None,
        h_max: float | None = None,
    ) -> str:
        """Empty string if the answer is trustworthy, else the first reason it is not
        (``h_max`` = max|H|, computed here if not given)."""
        x, lam_x, lam_a = res["x"], res["lam_x"], res["lam_a"]
        if not res["success"]:
            return f"solver status {res['status'] or 'failed'}"
        if not (np.isfinite(x).all() and np.isfinite(lam_x).all() and np.isfinite(lam_a).all()):
            return "non-finite solution"
        if max((self._lb - x).max(), (x - self._ub).max()) > self.tol["bound"]:
            return "bound violation"
        if a.shape[0]:
            ax = a @ x
            if max((lba - ax).max(), (ax - uba).max()) > self.tol["constraint"]:
                return "constraint violation"
        grad = h @ x + g
        stat = grad + lam_x + (a.T @ lam_a if a.shape[0] else 0.0)
        h_max = np.abs(h).max() if h_max is None else h_max
        scale = 1.0 + np.abs(g).max() + h_max * np.abs(x).max()
        if np.abs(stat).max() > self.tol["kkt"] * scale:
            return "KKT residual"
        if reference is not None:
            f = 0.5 * x @ h @ x + g @ x
            f_ref = 0.5 * reference @ h @ reference + g @ reference
            if f > f_ref + self.tol["objective"] * (1.0 + abs(f_ref)):
                return "objective worse than the clipped pseudo-inverse"
        return ""

    def _solve_level(
        self, level: _Level, v_scaled: Array, xp: Array, x0: Array, hold: Array | None
    ) -> tuple[Array | None, str]:
        h, g = self._quadratic(level.rows, v_scaled, xp)
        a = self._a[level.constrained]
        if hold is not None:  # the constrained level: hold the primary wrench
            lba = hold - self.tol["constraint"] / 4.0
            uba = hold + self.tol["constraint"] / 4.0
        else:
            lba = uba = self._none
        res = level.solver(
            h=h, g=g, a=a, lbx=self._lb, ubx=self._ub, lba=lba, uba=uba, x0=x0, lam_x0=level.lam_x, lam_a0=level.lam_a
        )
        _, _, _, _, h_inv, h_max = self._terms(level.rows)
        reference = None if level.constrained else np.clip(h_inv @ -g, self._lb, self._ub)
        reason = self._check(res, h, g, a, lba, uba, reference, h_max)
        if reason:
            return None, reason
        level.lam_x, level.lam_a = res["lam_x"], res["lam_a"]
        return np.clip(res["x"], self._lb, self._ub), ""

    def solve(self, command: Array) -> AllocationResult:
        """Allocate the wrench ``command`` (thrust N, roll/pitch/yaw N·m); raises
        :class:`FlapinvError` for a non-finite command."""
        v = np.asarray(command, dtype=np.float64).reshape(-1)
        if v.shape != (4,) or not all(map(math.isfinite, v.tolist())):
            raise FlapinvError(
                f"allocation: wrench command {v.tolist()} must be 4 finite numbers (thrust N, roll/pitch/yaw N·m)"
            )
        t0 = time.perf_counter()
        vs = v / self.problem.axis_scale
        xp = self.previous
        if self._step is not None:
            x, levels, code = self._step.solve(vs, xp)
            reason = STEP_REASONS.get(code, f"C step code {code}") if code else ""
            x = None if code else x
        else:
            x, levels, reason = self._solve_levels(vs, xp)
        fallback = x is None
        if fallback:
            h, g = self._quadratic(tuple(range(4)), vs, xp)
            x = np.clip(np.linalg.solve(h, -g), self._lb, self._ub)
            self.fallbacks += 1
            self.fallback_reasons[reason] = self.fallback_reasons.get(reason, 0) + 1
        elapsed = time.perf_counter() - t0
        self.solves += 1
        self.solve_times.append(elapsed)
        self.previous = x
        achieved_s = self._b @ x + self._c0
        feasible = bool(np.abs(achieved_s - vs).max() <= self.feasible_tol)
        saturated = self._at_bound(x)
        achieved = achieved_s * self.problem.axis_scale
        return AllocationResult(
            u=x * self._sx,
            achieved=achieved,
            error=achieved - v,
            levels=levels,
            feasible=feasible,
            saturated=saturated,
            fallback=fallback,
            reason=reason,
            solve_s=elapsed,
        )

    def _solve_levels(self, vs: Array, xp: Array) -> tuple[Array | None, int, str]:
        """The priority levels in Python through the level solvers: (answer or None, levels, reason)."""
        x, reason = self._solve_level(self._levels[0], vs, xp, xp, None)
        levels = 1
        if x is not None and self._at_bound(x).any():
            levels = 3
            x1, reason = self._solve_level(self._levels[1], vs, xp, x, None)
            if x1 is not None:
                hold = self._b[list(PRIMARY_AXES)] @ x1
                x, reason = self._solve_level(self._levels[2], vs, xp, x1, hold)
            else:
                x = None
        return x, levels, reason

    def _at_bound(self, x: Array) -> Array:
        return (x <= self._lb + self.saturation_tol) | (x >= self._ub - self.saturation_tol)

    def stats(self) -> dict[str, object]:
        """Solve count, fallbacks (by reason) and solve-time percentiles (µs)."""
        t = np.asarray(self.solve_times) * 1e6
        return {
            "solves": self.solves,
            "fallbacks": self.fallbacks,
            "fallback_reasons": dict(self.fallback_reasons),
            "solve_us_p50": float(np.percentile(t, 50)) if t.size else None,
            "solve_us_p99": float(np.percentile(t, 99)) if t.size else None,
        }


def vehicle_problem(
    vehicle: VehicleParams,
    characterization: WingCharacterization,
    max_offset: float = math.radians(10.0),
    change_penalty: float = 1e-3,
    preference_penalty: float = 1e-4,
    split: SplitSweep | None = None,
    max_split: float = MAX_SPLIT,
) -> AllocationProblem:
    """The vehicle's allocation problem over u = (lift L_1…L_N in N, stroke offset φ0_1…φ0_N in rad),
    with a ``split`` sweep also split-cycle δ_1…δ_N (±``max_split``, preferred 0;
    :func:`flapinv.controller.effectiveness.split_columns`).

    Effectiveness, offset, bounds and the hover trim come from
    :func:`flapinv.controller.effectiveness.vehicle_effectiveness`. Axis scales: the weight for thrust,
    each torque axis' authority. An axis whose authority is below ``UNACTUATED_FRACTION`` of
    weight × 10 mm (the two-wing pair's yaw: 2 %) is unactuated: weight 0, scale weight × 10 mm,
    and the attitude controller leaves it alone — commanding it would only saturate the offsets.
    Preferred trim: hover lift, zero offset (``preference_penalty``).
    """
    eff = vehicle_effectiveness(vehicle, characterization, max_offset)
    b, lower, upper, preferred = eff.matrix, eff.lower, eff.upper, eff.trim
    if split is not None:
        n = vehicle.n_wings
        b = np.concatenate([b, split_columns(vehicle, split)], axis=1)
        lower = np.concatenate([lower, np.full(n, -max_split)])
        upper = np.concatenate([upper, np.full(n, max_split)])
        preferred = np.concatenate([preferred, np.zeros(n)])
    authority = np.abs(b) @ ((upper - lower) / 2.0)
    floor = vehicle.weight * 0.010
    actuated = np.concatenate([[True], authority[1:] >= UNACTUATED_FRACTION * floor])
    scale = np.array([vehicle.weight, *np.where(actuated[1:], authority[1:], floor)])
    return AllocationProblem(
        effectiveness=b,
        offset=eff.offset,
        lower=lower,
        upper=upper,
        axis_scale=scale,
        axis_weights=actuated.astype(np.float64),
        change_penalty=change_penalty,
        preferred=preferred,
        preference_penalty=preference_penalty,
    )
