"""Adaptive tube MPC (3.45)-(3.56): the scaled QP against an unscaled cvxpy reference, the closed loop of
simulation 1 (section 3.3.2), the fallback, and refused designs."""

import numpy as np
import pytest

from bilateral.control.tube import AdaptiveTubeMPC, TubeSettings, design_tube
from bilateral.errors import InputError, NonFiniteError, ShapeError
from bilateral.sim.simulator import run_closed_loop


@pytest.mark.parametrize("N", [1, 3, 20])
def test_scaled_qp_matches_unscaled_cvxpy_reference(sim1, rng, N):
    s = sim1(f"mpc.N={N}")
    ctrl = s.controller()
    for _ in range(4):
        x0 = np.array(
            [rng.uniform(-0.002, 0.004), rng.uniform(-0.05, 0.05), rng.uniform(-0.002, 0.004), rng.uniform(-0.05, 0.05)]
        )
        f_h = rng.uniform(0.0, 6.0)
        sol, xi = ctrl.solve(x0, f_h)
        ref = ctrl.solve_unscaled_reference(x0, f_h)
        assert sol.ok
        V, V_ref = xi[: 2 * N], ref[: 2 * N]
        assert np.max(np.abs(V - V_ref)) <= 1e-6 * np.max(np.abs(V_ref))


def test_simulation_1_constraint_learning_and_conservatism(sim1):
    s = sim1()
    ctrl = s.controller()
    theta_star = np.array([810.0 - 1000.0, 7.3 - 10.0])
    traj = run_closed_loop(s.plant(theta_star), ctrl, int(3.0 / s.sc.mpc.Ts)).trajectory()
    x_f = traj["x"][:, 2]
    lower, upper = traj["set_lower"], traj["set_upper"]
    assert x_f.max() <= s.sc.constraint.x_f_max  # never violated
    assert np.all((lower <= theta_star + 1e-9) & (theta_star <= upper + 1e-9))  # theta* always in the set
    assert ctrl.sml.box.volume() <= 0.01 * ctrl.sml.initial_box.volume()
    n = int(1.5 / s.sc.mpc.Ts)
    before, after = (s.sc.constraint.x_f_max - x_f[:n]).min(), (s.sc.constraint.x_f_max - x_f[n:]).min()
    assert after <= 0.5 * before  # less conservative after SML
    assert abs(1000.0 + ctrl.theta_hat[0] - 810.0) <= 0.05 * 810.0
    assert traj["fallback"].sum() == 0 and np.all(traj["ok"])


def test_fallback_applies_the_shifted_plan_then_the_terminal_law(sim1):
    """After a successful solve, infeasible problems get v_1 .. v_{N-1} of that plan, then its v_N for
    ever: never a jump to v = 0."""
    s = sim1("mpc.N=5")
    ctrl = s.controller()
    obs = np.array([0.001, 0.0, 0.001, 0.0, 2.0])
    ctrl.step(obs)
    xi = ctrl.last_xi
    assert ctrl.diagnostics.ok and ctrl.diagnostics.solver_flag == 1
    bad = np.array([0.5, 5.0, 0.2, 5.0, 30.0])  # far beyond the position limit: no admissible input
    K = ctrl.design.K
    applied = []
    for _ in range(8):
        u = ctrl.step(bad)
        assert ctrl.diagnostics.fallback and not ctrl.diagnostics.ok
        assert ctrl.diagnostics.solver_flag == -1  # DAQP's own verdict, infeasible
        applied.append(u - K @ bad[:4])
    N = 5
    for k in range(1, N):
        np.testing.assert_allclose(applied[k - 1], xi[2 * k : 2 * k + 2], rtol=0, atol=1e-12)
    for k in range(N, 9):
        np.testing.assert_allclose(applied[k - 1], xi[3 * N : 3 * N + 2], rtol=0, atol=1e-12)
    assert np.any(np.abs(xi[3 * N : 3 * N + 2]) > 0)


def test_bad_observations_are_named(sim1):
    ctrl = sim1().controller()
    with pytest.raises(ShapeError, match="observation"):
        ctrl.step(np.zeros(4))
    with pytest.raises(NonFiniteError, match=r"observation\[2\]"):
        ctrl.step(np.array([0.0, 0.0, np.nan, 0.0, 1.0]))


def test_designs_without_a_terminal_tube_are_refused(sim1):
    """1 - rho - L_B <= 0 (no invariant terminal tube), and a smallest tube wider than the constraint."""
    s = sim1("mpc.rho=0.9", "env.dk=600")
    with pytest.raises(InputError, match="^rho"):
        AdaptiveTubeMPC(s.model, s.design, np.eye(3), np.eye(2))
    s = sim1("constraint.x_f_max=5e-5")
    with pytest.raises(InputError, match="^H_X"):
        AdaptiveTubeMPC(s.model, s.design, np.eye(3), np.eye(2))


def test_bad_sets_are_refused(sim1):
    s = sim1()
    model = s.model
    H_X, H_U, box = np.array([[0.0, 0.0, 200.0, 0.0]]), np.zeros((1, 2)), np.array([0.01, 0.5, 0.01, 0.5])
    bound = np.array([4e-4, 1.6, 4e-4, 0.04]) * 0.005
    with pytest.raises(InputError, match="theta0"):
        design_tube(model, np.array([200.0, 3.0]), np.array([-200.0, -3.0]), bound, H_X, H_U, box)
    with pytest.raises(InputError, match="disturbance"):
        design_tube(model, np.array([-200.0, -3.0]), np.array([200.0, 3.0]), -bound, H_X, H_U, box)
    with pytest.raises(InputError, match="^N"):
        TubeSettings(N=0)
