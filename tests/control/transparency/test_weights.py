"""Changing the transparency MPC's weights while it runs (:meth:`TransparencyMPC.set_weights`).

The reference for each step is a controller constructed with the weights that step reports
(``diagnostics.problem_id``), solved at the same state: the QP is strictly convex, so its command
does not depend on the warm start.

Mutations caught:

* ``weights-at-once``: ``set_weights`` replaces the problem in use at once (no step boundary): the
  boundary test (the next step reports no swap);
* ``swap-at-completion`` (see ``tests/control/test_swap.py``): the in-solve test;
* ``weights-unchecked``: a weight is not checked before the build (a bad matrix would surface at a
  later step, or never): the validation test;
* ``weights-reset``: ``set_weights`` resets the controller (the fallback plan lost mid-run): the plan test;
* ``weights-model-ignored``: a new prediction model handed to ``set_weights`` is not condensed (or
  one of another period accepted): the model test.
"""

import threading
import time

import numpy as np
import pytest

from bilateral.control.transparency.constraints import follower_position_limit, input_box
from bilateral.control.transparency.mpc import MPCSettings, TransparencyMPC
from bilateral.errors import InputError, NonFiniteError, NotPSDError, ShapeError
from bilateral.models import LinearTeleopModel

WEIGHTS = [((2000.0, 2.0, 800.0), (5.0, 3.0)), ((100.0, 0.5, 3000.0), (1.0, 8.0)), ((500.0, 1.0, 500.0), (20.0, 20.0))]
CONS = input_box(0.33) + follower_position_limit(0.12)


def states(rng, n):
    scale = np.array([0.1, 1.5, 0.05, 1.5, 0.3])
    return rng.uniform(-1.0, 1.0, (n, 5)) * scale


def reference(model, Q, R, x):
    ref = TransparencyMPC(model, Q, R, constraints=CONS, settings=MPCSettings(N=10, rebuild="sync"))
    return ref.step(x)


@pytest.mark.parametrize("mode", ["sync", "deterministic", "async"])
def test_new_weights_are_used_from_a_step_boundary_and_reported(model, rng, mode):
    mpc = TransparencyMPC(model, *WEIGHTS[0], constraints=CONS, settings=MPCSettings(N=10, rebuild=mode))
    xs = states(rng, 6)
    np.testing.assert_allclose(mpc.step(xs[0]), reference(model, *WEIGHTS[0], xs[0]), atol=1e-9)
    assert mpc.diagnostics.problem_id == 0 and not mpc.diagnostics.swapped
    pid = mpc.set_weights(*WEIGHTS[1])
    assert pid == 1 and mpc.problem.id == 0  # nothing changes before a step
    if mode == "async":  # it lands once built; wait for that outside a step
        mpc._swap.finish()
    u = mpc.step(xs[1])
    d = mpc.diagnostics
    assert d.swapped and d.problem_id == pid
    np.testing.assert_allclose(u, reference(model, *WEIGHTS[1], xs[1]), atol=1e-9)
    u = mpc.step(xs[2])
    assert not mpc.diagnostics.swapped and mpc.diagnostics.problem_id == pid
    np.testing.assert_allclose(mpc.Q, np.diag(WEIGHTS[1][0]))


def test_a_build_finished_during_a_solve_waits_for_the_next_step(model, rng):
    """``set_weights`` called (and its build finished) while a step is solving: that step keeps the
    weights it started with, and the next one swaps."""
    mpc = TransparencyMPC(model, *WEIGHTS[0], constraints=CONS, settings=MPCSettings(N=10, rebuild="async"))
    xs = states(rng, 3)
    mpc.step(xs[0])
    backend = mpc.problem.backend
    solve, ids = backend.solve, []

    def solve_and_change(f, b):
        ids.append(mpc.set_weights(*WEIGHTS[1]))
        worker = threading.Thread(target=mpc._swap.finish)  # the build completes while this solve runs
        worker.start()
        worker.join(5.0)
        return solve(f, b)

    backend.solve = solve_and_change
    u = mpc.step(xs[1])
    backend.solve = solve
    d = mpc.diagnostics
    assert d.problem_id == 0 and not d.swapped and mpc.problem.id == 0
    np.testing.assert_allclose(u, reference(model, *WEIGHTS[0], xs[1]), atol=1e-9)
    u = mpc.step(xs[2])
    d = mpc.diagnostics
    assert d.swapped and d.problem_id == ids[0]
    np.testing.assert_allclose(u, reference(model, *WEIGHTS[1], xs[2]), atol=1e-9)


@pytest.mark.parametrize("mode", ["deterministic", "async"])
def test_weights_changed_from_another_thread_while_stepping(model, rng, mode):
    """A thread changes the weights over and over while the loop steps: every step solves one whole
    problem, the one it reports, and the reported problem changes only at steps that report a swap."""
    mpc = TransparencyMPC(model, *WEIGHTS[0], constraints=CONS, settings=MPCSettings(N=10, rebuild=mode))
    xs = states(rng, 300)
    weights_of = {0: WEIGHTS[0]}
    stop = threading.Event()

    def tuner():
        i = 0
        while not stop.is_set():
            i += 1
            w = WEIGHTS[i % len(WEIGHTS)]
            weights_of[mpc.set_weights(*w)] = w
            stop.wait(2e-4)

    thread = threading.Thread(target=tuner)
    thread.start()
    records = []
    try:
        for x in xs:
            u = mpc.step(x)
            records.append((x, u, mpc.diagnostics.problem_id, mpc.diagnostics.swapped))
            time.sleep(1e-4)  # a loop's idle time between periods
    finally:
        stop.set()
        thread.join(5.0)
    refs = {
        pid: TransparencyMPC(model, *w, constraints=CONS, settings=MPCSettings(N=10, rebuild="sync"))
        for pid, w in weights_of.items()
    }
    previous, n_swaps = 0, 0
    for x, u, pid, swapped in records:
        assert (pid != previous) == swapped, (pid, previous, swapped)
        n_swaps += swapped
        previous = pid
        sol = refs[pid].solve(x)
        np.testing.assert_allclose(u, np.clip(sol.x[:2], -0.33, 0.33), atol=1e-9)
    assert n_swaps >= 5 and len(weights_of) >= 10


@pytest.mark.parametrize(
    "Q, R, error, field",
    [
        (np.ones(4), WEIGHTS[0][1], ShapeError, "Q"),
        (np.ones((3, 2)), WEIGHTS[0][1], ShapeError, "Q"),
        (WEIGHTS[0][0], np.ones(3), ShapeError, "R"),
        (np.array([[1.0, 2.0, 0], [2.0, 1.0, 0], [0, 0, 1.0]]), WEIGHTS[0][1], NotPSDError, "Q"),
        (WEIGHTS[0][0], np.array([1.0, 0.0]), NotPSDError, "R"),
        (WEIGHTS[0][0], np.array([[1.0, 0.5], [0.4, 1.0]]), NotPSDError, "R"),
        (np.array([1.0, np.nan, 1.0]), WEIGHTS[0][1], NonFiniteError, "Q"),
        (WEIGHTS[0][0], np.array([np.inf, 1.0]), NonFiniteError, "R"),
    ],
    ids=["Q-length", "Q-shape", "R-length", "Q-indefinite", "R-singular", "R-asymmetric", "Q-nan", "R-inf"],
)
def test_bad_weights_are_refused_at_the_call_naming_the_field(model, rng, Q, R, error, field):
    mpc = TransparencyMPC(model, *WEIGHTS[0], constraints=CONS, settings=MPCSettings(N=10))
    x = states(rng, 1)[0]
    u0 = mpc.step(x)
    with pytest.raises(error, match=f"^{field}") as info:
        mpc.set_weights(Q, R)
    assert isinstance(info.value, InputError) and info.value.field == field
    assert mpc._swap.pending is None
    np.testing.assert_allclose(mpc.step(x), u0, atol=1e-12)  # the weights in use are kept
    assert mpc.diagnostics.problem_id == 0 and not mpc.diagnostics.swapped


def test_a_change_of_weights_keeps_the_plan_for_the_fallback(model):
    cons = input_box(0.33) + follower_position_limit(0.05)
    mpc = TransparencyMPC(model, *WEIGHTS[0], constraints=cons, settings=MPCSettings(N=5))
    mpc.step(np.array([0.02, 0.0, 0.02, 0.0, 0.1]))
    plan = mpc.plan.copy()
    mpc.set_weights(*WEIGHTS[1])
    u = mpc.step(np.array([0.5, 5.0, 0.2, 5.0, 0.3]))  # infeasible: the previous plan's next input
    assert mpc.diagnostics.fallback and mpc.diagnostics.swapped
    np.testing.assert_allclose(u, np.clip(plan[2:4], -0.33, 0.33))


def test_a_new_prediction_model_is_condensed_with_the_weights(model, table21, rng):
    """The online contextual stage hands the estimated environment's model with the weights
    (``set_weights(Q, R, model=...)``); a model of other sizes or period is refused naming ``model``."""
    from dataclasses import replace

    mpc = TransparencyMPC(model, *WEIGHTS[0], constraints=CONS, settings=MPCSettings(N=10))
    stiff = LinearTeleopModel.from_params(replace(table21, k_e=3.0 * table21.k_e), model.Ts, "zoh")
    mpc.set_weights(*WEIGHTS[1], model=stiff)
    x = states(rng, 1)[0]
    u = mpc.step(x)
    assert mpc.problem.model is stiff and mpc.model is stiff
    np.testing.assert_allclose(u, reference(stiff, *WEIGHTS[1], x), atol=1e-9)
    assert np.max(np.abs(reference(model, *WEIGHTS[1], x) - u)) > 1e-6  # the model made a difference
    slower = LinearTeleopModel.from_params(table21, 2 * model.Ts, "zoh")
    for bad in (slower, "stiff"):
        with pytest.raises(InputError, match="^model"):
            mpc.set_weights(*WEIGHTS[2], model=bad)
    assert mpc.model is stiff and mpc._swap.pending is None


def test_the_deterministic_mode_repeats_itself(model, rng):
    """The same calls between the same steps give the same commands, problem ids and swaps."""
    xs = states(rng, 40)

    def run():
        mpc = TransparencyMPC(model, *WEIGHTS[0], constraints=CONS, settings=MPCSettings(N=10))
        out = []
        for k, x in enumerate(xs):
            if k % 7 == 3:
                mpc.set_weights(*WEIGHTS[k % 3])
            out.append((mpc.step(x).copy(), mpc.diagnostics.problem_id, mpc.diagnostics.swapped))
        return out

    a, b = run(), run()
    assert [(p, s) for _, p, s in a] == [(p, s) for _, p, s in b]
    assert all(np.array_equal(ua, ub) for (ua, _, _), (ub, _, _) in zip(a, b))
    assert sum(s for _, _, s in a) == 6
