from pathlib import Path

import numpy as np
import pytest

from bilateral.control.qp import QPStructure, make_backend, solve_reference
from bilateral.errors import InputError


def random_qp(rng, n=12, m=8):
    M = rng.standard_normal((n, n))
    H = M @ M.T + 0.1 * np.eye(n)
    A = rng.standard_normal((m, n))
    lb = -rng.uniform(0.2, 1.0, n)
    ub = rng.uniform(0.2, 1.0, n)
    return QPStructure(H, A, lb, ub)


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_backends_match_cvxpy_reference_with_active_constraints(solver, rng, solver_rtol, solver_feas_tol):
    n_active_seen = 0
    for _ in range(20):
        s = random_qp(rng)
        backend = make_backend(solver)
        backend.setup(s)
        for _ in range(3):  # vectors change, structure stays
            f = rng.standard_normal(s.n) * 5.0
            b = rng.uniform(0.1, 1.0, s.m)
            sol = backend.solve(f, b)
            ref = solve_reference(s, f, b)
            assert sol.ok
            scale = max(1.0, np.max(np.abs(ref)))
            assert np.max(np.abs(sol.x - ref)) <= solver_rtol[solver] * scale
            tol = solver_feas_tol[solver]
            assert np.all(sol.x >= s.lb - tol) and np.all(sol.x <= s.ub + tol)
            assert np.all(s.A @ sol.x <= b + tol)
            n_active_seen += sol.active_bounds + int(np.sum(s.A @ ref >= b - 1e-7))
    assert n_active_seen > 20  # the instances do exercise active constraints


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_infeasible_problem_reports_failure_without_raising(solver):
    s = QPStructure(np.eye(2), np.array([[1.0, 0.0], [-1.0, 0.0]]), np.full(2, -np.inf), np.full(2, np.inf))
    backend = make_backend(solver)
    backend.setup(s)
    sol = backend.solve(np.zeros(2), np.array([-1.0, -1.0]))  # x <= -1 and x >= 1
    assert not sol.ok
    assert sol.status in ("infeasible", "failed")


def test_unknown_solver_is_refused():
    with pytest.raises(InputError, match="solver"):
        make_backend("quadprog")


def test_structure_checks_shapes():
    with pytest.raises(InputError, match="A"):
        QPStructure(np.eye(2), np.ones((1, 3)), np.zeros(2), np.ones(2))
    with pytest.raises(InputError, match="lb/ub"):
        QPStructure(np.eye(2), np.ones((1, 2)), np.ones(2), np.zeros(2))


@pytest.mark.parametrize("solver", ["daqp", "osqp"])
def test_equality_rows_match_cvxpy(solver, rng, solver_rtol):
    for _ in range(10):
        s = random_qp(rng)
        s = QPStructure(s.H, s.A, s.lb * 5, s.ub * 5, n_eq=2)
        backend = make_backend(solver)
        backend.setup(s)
        f = rng.standard_normal(s.n)
        b = np.concatenate([rng.uniform(-0.2, 0.2, 2), rng.uniform(0.1, 1.0, s.m - 2)])
        sol = backend.solve(f, b)
        ref = solve_reference(s, f, b)
        assert sol.ok
        np.testing.assert_allclose(s.A[:2] @ sol.x, b[:2], atol=1e-6)
        assert np.max(np.abs(sol.x - ref)) <= solver_rtol[solver] * max(1.0, np.max(np.abs(ref)))


def test_a_new_daqp_workspace_starts_from_the_active_set_it_is_given(rng, solver_rtol):
    """The double buffer's warm start (``setup(..., dual_start)``): a new workspace for a slightly
    changed problem, started from the multipliers of the one in use, solves to cvxpy's answer in fewer
    iterations than a cold one; multipliers of another size are ignored. Catches ``dual_start`` not
    handed to DAQP (the warm solve then takes as many iterations as the cold one)."""
    fewer = 0
    for _ in range(20):
        s = random_qp(rng, n=30, m=40)
        f, b = rng.standard_normal(s.n) * 5.0, rng.uniform(0.05, 0.5, s.m)
        first = make_backend("daqp")
        first.setup(s)
        assert first.dual is None
        assert first.solve(f, b).ok and first.dual.shape == (s.n + s.m,)
        s2 = QPStructure(s.H + 1e-3 * np.eye(s.n), s.A, s.lb, s.ub)  # a new cost, the same rows
        cold, warm, odd = make_backend("daqp"), make_backend("daqp"), make_backend("daqp")
        cold.setup(s2)
        warm.setup(s2, first.dual)
        odd.setup(s2, first.dual[:-1])  # another size: a cold start
        c, w, o = cold.solve(f, b), warm.solve(f, b), odd.solve(f, b)
        ref = solve_reference(s2, f, b)
        for sol in (c, w, o):
            assert sol.ok and np.max(np.abs(sol.x - ref)) <= solver_rtol["daqp"] * max(1.0, np.max(np.abs(ref)))
        assert o.iterations == c.iterations
        assert w.iterations <= c.iterations
        fewer += w.iterations < c.iterations
    assert fewer >= 15


CYCLING_QP = Path(__file__).parent / "data" / "cycling_qp.npz"  # scripts/make_cycling_qp.py


def _cycling_qp() -> tuple[QPStructure, np.ndarray, np.ndarray]:
    d = np.load(CYCLING_QP)
    return QPStructure(d["H"], d["A"], d["lb"], d["ub"]), d["f"], d["b"]


def test_the_stored_tube_qp_still_cycles_without_a_second_try():
    # the fixture's purpose: if a DAQP release solves it at once, regenerate it (or the next test tests nothing)
    s, f, b = _cycling_qp()
    backend = make_backend("daqp", primal_tol=1e-10, retry_sing_tol=None)
    backend.setup(s)
    sol = backend.solve(f, b)
    assert not sol.ok and sol.raw_status == -2 and not sol.retried


def test_a_solve_that_cycles_is_tried_again_and_matches_cvxpy():
    """A tube QP of the adversarial campaign on which DAQP cycles (exit -2) at its default singularity
    tolerance: the second try solves it, feasible, with cvxpy/Clarabel's optimum. Catches the second
    try removed (the solve fails) and the lower tolerance left in place for the next solves."""
    s, f, b = _cycling_qp()
    backend = make_backend("daqp", primal_tol=1e-10)
    backend.setup(s)
    sol = backend.solve(f, b)
    assert sol.ok and sol.retried and sol.raw_status == 1
    assert np.max(s.A @ sol.x - b) <= 1e-9 and np.all(sol.x >= s.lb - 1e-9)
    ref = solve_reference(s, f, b)

    def cost(x):
        return 0.5 * x @ s.H @ x + f @ x

    assert cost(sol.x) <= cost(ref) + 1e-8 * abs(cost(ref))  # (the reference is feasible only to ~1e-8)
    assert backend._model.settings["sing_tol"] == pytest.approx(3.7e-11, rel=0.5)  # restored
    again = backend.solve(f, b)  # (it cycles again from the optimal working set at the default tolerance)
    assert again.ok and np.allclose(again.x, sol.x, rtol=1e-9, atol=1e-9)
