"""Allocation QP: exact pseudo-inverse when unsaturated, bounds and priorities when saturated,
and detection of solver answers that cannot be trusted."""

from __future__ import annotations

import casadi as ca
import numpy as np
import pytest
from scipy.optimize import linprog, lsq_linear

from flapinv.controller.allocation import PRIMARY_AXES, AllocationProblem, Allocator, daqp_solver
from flapinv.errors import FlapinvError

A, Y = 0.04, 0.01
QUAD_B = np.array(
    [
        [1.0, 1.0, 1.0, 1.0],
        [A, -A, A, -A],
        [-A, -A, A, A],
        [Y, -Y, -Y, Y],
    ]
)


def quad_problem(gamma: float = 1e-6, lower: float = 0.5, upper: float = 1.5) -> AllocationProblem:
    return AllocationProblem(
        effectiveness=QUAD_B,
        offset=np.zeros(4),
        lower=np.full(4, lower),
        upper=np.full(4, upper),
        axis_scale=np.array([4.0, 4 * A, 4 * A, 4 * Y]),
        change_penalty=gamma,
    )


def test_unsaturated_command_gives_the_weighted_pseudo_inverse() -> None:
    rng = np.random.default_rng(0)
    b = rng.normal(size=(4, 6))
    weights = np.array([1.0, 2.0, 0.5, 1.5])
    prob = AllocationProblem(
        effectiveness=b,
        offset=rng.normal(size=4) * 0.1,
        lower=np.full(6, -10.0),
        upper=np.full(6, 10.0),
        axis_scale=np.ones(4),
        axis_weights=weights,
        change_penalty=1e-3,
    )
    alloc = Allocator(prob)
    u_prev = rng.normal(size=6) * 0.3
    alloc.reset(u_prev)
    v = rng.normal(size=4) * 0.5
    res = alloc.solve(v)
    # The same objective in closed form: u = u_p + (BᵀW²B + γ/s² I)⁻¹ BᵀW²(v − c0 − B u_p), s = 10.
    w2 = np.diag(weights**2)
    reg = 1e-3 / 10.0**2 * np.eye(6)
    expect = u_prev + np.linalg.solve(b.T @ w2 @ b + reg, b.T @ w2 @ (v - prob.offset - b @ u_prev))
    assert not res.fallback and not res.saturated.any()
    np.testing.assert_allclose(res.u, expect, rtol=1e-9, atol=1e-10)
    np.testing.assert_allclose(res.u, alloc.closed_form(v, u_prev), rtol=1e-9, atol=1e-10)


def test_vanishing_change_penalty_tends_to_the_minimum_norm_pseudo_inverse() -> None:
    rng = np.random.default_rng(1)
    b = rng.normal(size=(4, 6))
    weights = np.array([1.0, 3.0, 1.0, 0.3])
    prob = AllocationProblem(
        effectiveness=b,
        offset=np.zeros(4),
        lower=np.full(6, -10.0),
        upper=np.full(6, 10.0),
        axis_scale=np.ones(4),
        axis_weights=weights,
        change_penalty=1e-6,
    )
    alloc = Allocator(prob)
    v = rng.normal(size=4)
    res = alloc.solve(v)
    w = np.diag(weights)
    expect = np.linalg.pinv(w @ b) @ (w @ v)
    np.testing.assert_allclose(res.u, expect, atol=1e-6)
    np.testing.assert_allclose(b @ res.u, v, atol=1e-6)


def test_saturated_commands_respect_every_bound() -> None:
    rng = np.random.default_rng(2)
    alloc = Allocator(quad_problem(gamma=1e-3))
    saturated = 0
    for _ in range(200):
        v = np.array([4.0, 0.0, 0.0, 0.0]) + rng.normal(size=4) * np.array([1.5, 0.06, 0.06, 0.03])
        res = alloc.solve(v)
        assert np.all(res.u >= 0.5 - 1e-7) and np.all(res.u <= 1.5 + 1e-7)
        saturated += bool(res.saturated.any())
        assert not res.fallback
    assert saturated > 50


def test_yaw_is_sacrificed_before_thrust_roll_and_pitch() -> None:
    alloc = Allocator(quad_problem())
    v = np.array([4.0, 0.01, 0.0, 0.05])  # yaw far beyond what the box allows
    res = alloc.solve(v)
    assert res.levels == 3 and not res.feasible and not res.fallback
    np.testing.assert_allclose(res.error[list(PRIMARY_AXES)] / quad_problem().axis_scale[:3], 0.0, atol=1e-6)
    # yaw gets all that is left: the largest yaw that keeps thrust, roll and pitch exact (an LP).
    lp = linprog(-QUAD_B[3], A_eq=QUAD_B[:3], b_eq=v[:3], bounds=[(0.5, 1.5)] * 4)
    assert res.achieved[3] == pytest.approx(-lp.fun, abs=1e-6)
    assert res.achieved[3] == pytest.approx(0.0175, abs=1e-6)
    plain = Allocator(quad_problem())._solve_level(
        Allocator(quad_problem())._levels[0], v / quad_problem().axis_scale, np.full(4, 2.0 / 3.0), np.ones(4), None
    )[0]
    assert np.abs(QUAD_B[:3] @ (plain * 1.5) - v[:3]).max() > 1e-3  # plain WLS would trade primary axes for yaw


def test_infeasible_primary_axes_get_their_best_bounded_fit_before_yaw() -> None:
    alloc = Allocator(quad_problem())
    v = np.array([6.5, 0.03, -0.01, -0.01])  # thrust and roll beyond the box
    res = alloc.solve(v)
    scale = np.array([4.0, 4 * A, 4 * A])
    best = lsq_linear(QUAD_B[:3] / scale[:, None], v[:3] / scale, bounds=(0.5, 1.5), tol=1e-12)
    primary_err = np.sum(((QUAD_B[:3] @ res.u - v[:3]) / scale) ** 2)
    assert primary_err <= np.sum(((QUAD_B[:3] @ best.x - v[:3]) / scale) ** 2) * (1.0 + 1e-5)
    assert np.all(res.u >= 0.5 - 1e-7) and np.all(res.u <= 1.5 + 1e-7)


def test_daqp_matches_the_qpoases_oracle_on_saturated_commands() -> None:
    rng = np.random.default_rng(3)
    prob = quad_problem(gamma=1e-3)
    alloc = Allocator(prob)
    oracle = ca.conic(
        "oracle", "qpoases", {"h": ca.Sparsity.dense(4, 4), "a": ca.Sparsity.dense(0, 4)}, {"printLevel": "none"}
    )
    for _ in range(30):
        v = np.array([4.0, 0.0, 0.0, 0.0]) + rng.normal(size=4) * np.array([1.0, 0.04, 0.04, 0.0])
        alloc.reset(np.full(4, 1.0))
        xp = alloc.previous.copy()
        h, g = alloc._quadratic((0, 1, 2, 3), v / prob.axis_scale, xp)
        ref = np.asarray(oracle(h=h, g=g, lbx=alloc._lb, ubx=alloc._ub)["x"]).ravel() * alloc._sx
        res = alloc.solve(v)
        if res.levels == 1:
            np.testing.assert_allclose(res.u, ref, atol=1e-8)


def _lying_factory(x_value: float, success: bool = True):
    def factory(n_vars: int, n_rows: int):
        def solve(**kw):
            return {
                "x": np.full(n_vars, x_value),
                "lam_x": np.zeros(n_vars),
                "lam_a": np.zeros(n_rows),
                "success": success,
                "status": "SOLVED" if success else "MAX_ITER",
            }

        return solve

    return factory


@pytest.mark.parametrize(
    ("x_value", "success", "reason"),
    [
        (1.2, True, "bound violation"),
        (0.6, True, "KKT residual"),
        (0.7, False, "solver status MAX_ITER"),
        (float("nan"), True, "non-finite solution"),
    ],
)
def test_an_untrustworthy_solver_answer_is_detected_and_replaced(x_value: float, success: bool, reason: str) -> None:
    prob = quad_problem()
    alloc = Allocator(prob, solver_factory=_lying_factory(x_value * 1.5, success))
    res = alloc.solve(np.array([4.0, 0.0, 0.0, 0.0]))
    assert res.fallback and res.reason == reason
    assert alloc.fallbacks == 1 and alloc.fallback_reasons == {reason: 1}
    assert np.all(res.u >= 0.5) and np.all(res.u <= 1.5)
    np.testing.assert_allclose(res.u, np.ones(4), atol=1e-3)


def test_a_solver_reporting_success_with_a_worse_point_is_caught_by_the_objective_check() -> None:
    prob = quad_problem()

    def factory(n_vars: int, n_rows: int):
        real = daqp_solver(n_vars, n_rows)

        def solve(**kw):
            out = real(**kw)
            if n_rows == 0:
                out["x"] = np.clip(out["x"] + 0.05, kw["lbx"], kw["ubx"])
                out["lam_x"] = -(kw["h"] @ out["x"] + kw["g"])
            return out

        return solve

    alloc = Allocator(prob, solver_factory=factory, kkt_tol=1e9)
    res = alloc.solve(np.array([4.0, 0.0, 0.0, 0.0]))
    assert res.fallback and res.reason == "objective worse than the clipped pseudo-inverse"


def test_non_finite_command_is_a_clear_error() -> None:
    alloc = Allocator(quad_problem())
    with pytest.raises(FlapinvError, match="must be 4 finite numbers"):
        alloc.solve(np.array([4.0, np.nan, 0.0, 0.0]))
    with pytest.raises(FlapinvError):
        AllocationProblem(
            effectiveness=np.ones((3, 2)),
            offset=np.zeros(4),
            lower=np.zeros(2),
            upper=np.ones(2),
            axis_scale=np.ones(4),
        )


@pytest.mark.skipif(__import__("shutil").which("gcc") is None, reason="needs gcc")
def test_generated_c_allocator_qp_gives_the_python_answer(tmp_path) -> None:
    from flapinv.controller.codegen import qp_function, time_c

    alloc = Allocator(quad_problem(gamma=1e-3))
    rng = np.random.default_rng(5)
    problems = []
    for _ in range(20):
        v = np.array([4.0, 0.0, 0.0, 0.0]) + rng.normal(size=4) * np.array([1.5, 0.06, 0.06, 0.03])
        h, g = alloc._quadratic((0, 1, 2, 3), v / alloc.problem.axis_scale, alloc.previous)
        problems.append((h, g, alloc._lb, alloc._ub))
    x_c, ns = time_c(problems, tmp_path, reps=2)
    fn = qp_function(4)
    x_py = np.array([np.asarray(fn(*p)).ravel() for p in problems])
    np.testing.assert_allclose(x_c, x_py, atol=1e-12)
    assert np.all(ns > 0) and (tmp_path / "flapinv_alloc_qp.c").is_file()
