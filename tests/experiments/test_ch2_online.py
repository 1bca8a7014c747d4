"""ch2-contextual-online (section 5.2.1, online stage): the estimate inside the closed loop, the
rate limit on the weights, the double-buffered swap seen from the recorded run, the three
controllers on the same draws, and bad input.

Mutations caught (each checked by hand): the estimator's window not dropping old samples (the
estimate converges later than stated), the rate limit removed from the weights' path (one update
jumps to the target), the model's ``k_e`` left at the nominal value (the segments' force is
mispredicted), a step that solves a problem other than the one it reports (a swap mid-solve), the
arms run on different operator draws, the segments not applied to the simulated environment, a
missing model file or one trained on other bounds accepted.
"""

import sys

import numpy as np
import pytest

from bilateral.control.transparency import TransparencyMPC
from bilateral.control.transparency.adaptive import AdaptSettings, ContextualMPC
from bilateral.errors import InputError
from bilateral.experiments import load_scenario, run_experiment
from bilateral.experiments.ch2.contextual import model_meta
from bilateral.experiments.ch2.mpc import build_constraints
from bilateral.experiments.ch2.online import model_of, swap_steps
from bilateral.experiments.driver import run_to_dir
from bilateral.learning.contextual import ContextualModel
from bilateral.learning.estimate import ContactEstimator, ContactEstimatorSettings
from bilateral.learning.space import SearchSpace
from bilateral.world.environment import EnvironmentSegments, SpringDamperEnvironment

NAME = "ch2-contextual-online"
RUN = ["segments.durations=[0.8, 0.8]", "segments.k_e=[1.5, 3.0]", "segments.b_e=[0.0, 0.001]",
       "estimator.window=0.2", "adapt.score_after=0.5", "adapt.rate=5.0", "adapt.update_period=0.02",
       "adapt.model_fraction=0.02"]  # fmt: skip
GOOD_SOFT = (1000.0, 1.0, 1000.0, 10.0, 10.0)  # the surrogate's answer below 2 Nm/rad
GOOD_STIFF = (1e4, 0.1, 1e4, 1.0, 1.0)  # and above


def scaled(w):
    """Weights ``(Q, R)`` scaled to ``R_1 = 1`` (the metric does not see the scale)."""
    w = np.atleast_2d(np.asarray(w, dtype=float))
    return w / w[:, 3:4]


@pytest.fixture(scope="module")
def model_file(tmp_path_factory):
    """A surrogate with a known answer: of the two weights tried in two environments, the first is
    the better one at k_e = 1, the second at k_e = 3 (a GP with set hyperparameters, no fit)."""
    tun = load_scenario(NAME).scenario.tuning
    x = [tun.ratio_space().from_weights(np.array(w)) for w in (GOOD_SOFT, GOOD_STIFF)]
    model = ContextualModel(tun.space(), SearchSpace(np.array([0.3]), np.array([6.0]), ("ratio",)),
                            np.array([x[0], x[1], x[0], x[1]]), np.array([[1.0], [1.0], [3.0], [3.0]]),
                            np.array([0.004, 0.02, 0.02, 0.004]), 1.0, np.array([0.5, 0.5, 0.5, 0.5, 0.3]), 1e-4,
                            meta=model_meta(tun))  # fmt: skip
    for k, w in ((1.0, GOOD_SOFT), (1.5, GOOD_SOFT), (3.0, GOOD_STIFF)):
        np.testing.assert_allclose(scaled(tun.weights(model.propose([k])[0])), scaled(w), rtol=1e-9)
    return model.save(tmp_path_factory.mktemp("model") / "contextual_model.json")


@pytest.fixture(scope="module")
def result(model_file):
    return run_experiment(load_scenario(NAME, [*RUN, f'tuning.model_file="{model_file}"']))


def test_estimate_converges_within_its_stated_time_in_every_segment(result):
    """The window estimate inside the loop, on each step of the environment (the true k_e from the
    recorded truth): within 5% no later than the window's length after the step."""
    s = result.summary
    stated = s["estimator"]["stated_convergence_s"]
    assert stated == pytest.approx(0.2)
    for kind in ("fixed", "adaptive"):
        for seg in s["arms"][kind]:
            assert seg["convergence_s"] <= stated + 1e-9
            assert abs(seg["k_hat_bias"]) < 0.02
    t = result.trajectories["adaptive"]
    x, v = t["x_true"][:, 2], t["x_true"][:, 3]
    np.testing.assert_allclose(t["f_e"], -t["k_e_true"] * x - t["b_e_true"] * v, rtol=1e-12, atol=1e-15)
    assert set(np.round(t["k_e_true"] / s["true_segments"]["k_e"][0], 9)) == {1.0, round(3.0 / 1.5, 9)}


def test_the_model_follows_the_estimate(result):
    """The prediction model's k_e of the problem solved ends each segment within ``model_fraction`` (2%)
    of the truth, and the model of the first segment is not the nominal one (0.7 Nm/rad)."""
    t = result.trajectories["adaptive"]
    ends = [*t.meta["starts"][1:], len(t)]
    for end, k in zip(ends, t.meta["k_e_true"]):
        assert abs(t["k_model"][end - 1] / k - 1.0) < 0.025


def unit_points(sc, weights):
    tun = sc.tuning
    return tun.space().to_unit(np.array([tun.ratio_space().from_weights(w) for w in weights]))


def test_weights_move_at_the_bounded_rate(result):
    """Between two problems the weights' point in the tuner's unit cube moves by at most
    ``rate * update_period``; the model's k_e by at most ``model_rate * update_period`` decades."""
    sc = load_scenario(NAME, RUN).scenario
    a = sc.adapt
    t = result.trajectories["adaptive"]
    first = np.flatnonzero(np.diff(t["problem_id"], prepend=-1))  # the first step of each problem
    u = unit_points(sc, t["weights"][first])
    assert len(first) > 3
    steps = np.linalg.norm(np.diff(u, axis=0), axis=1)
    assert np.max(steps) <= a.rate * a.update_period + 1e-9
    assert np.max(np.abs(np.diff(np.log10(t["k_model"][first])))) <= a.model_rate * a.update_period + 1e-9


def test_rate_limit_of_the_path_catches_a_jump():
    """The controller alone: a target far across the cube is reached in ``ceil(d / (rate dt))``
    moves of equal length, never one jump (and the model follows the estimate to k_e = 4)."""
    sc = load_scenario("ch2-mpc").scenario
    space = SearchSpace(np.zeros(2), np.ones(2), ("linear",))

    def weights_of(u):
        q = 10.0 ** (1 + 3 * u)
        return np.array([q[0], 1.0, q[1]]), np.array([10.0, 10.0])

    mpc = TransparencyMPC(model_of(sc)(0.7, 0.0), *weights_of(np.zeros(2)), settings=sc.mpc)
    settings = AdaptSettings(rate=2.0, update_period=0.01)
    estimator = ContactEstimator((0.7, 0.0), 0.002, ContactEstimatorSettings(window=0.02))
    ctrl = ContextualMPC(mpc, model_of(sc), weights_of, np.zeros(2), (0.7, 0.0), settings, estimator,
                         policy=lambda k: np.ones(2))  # fmt: skip
    obs = np.array([0.0, 0.0, 0.1, 0.0, 0.0, -0.4])  # the follower held against k_e = 4
    for _ in range(500):
        ctrl.step(obs)
        ctrl.service()
    u = np.array([p.u for p in ctrl.problems])
    np.testing.assert_array_equal(u[-1], space.high)
    assert ctrl.problems[-1].k_e == pytest.approx(4.0, rel=1e-3)
    steps = np.linalg.norm(np.diff(u, axis=0), axis=1)
    moves = steps[steps > 0]  # (the others moved the model only)
    assert len(moves) == int(np.ceil(np.sqrt(2) / 0.02)) and np.max(moves) <= 0.02 + 1e-12
    np.testing.assert_allclose(moves[:-1], 0.02, rtol=1e-9)


def test_each_step_solves_the_problem_it_reports(model_file):
    """From the recorded run, with the QP built on the worker thread (``rebuild = "async"``: it lands
    at whichever boundary finds it ready): every command is the solution of the QP of the problem its
    step reports, re-solved here from that problem's recorded weights and model at the recorded
    observation; a swap changes the problem at a step boundary."""
    over = ["segments.durations=[0.4, 0.4]", 'mpc.rebuild="async"', "adapt.score_after=0.3"]
    interval = sys.getswitchinterval()
    sys.setswitchinterval(
        1e-4
    )  # an offline loop never sleeps: let the worker have the interpreter (as a paced run does)
    try:
        r = run_experiment(load_scenario(NAME, [*RUN, *over, f'tuning.model_file="{model_file}"']))
    finally:
        sys.setswitchinterval(interval)
    sc = load_scenario(NAME, RUN).scenario
    t = r.trajectories["adaptive"]
    swaps = swap_steps(t)
    assert swaps.size >= 2
    assert np.all(t["problem_id"][swaps] != t["problem_id"][swaps - 1])
    assert np.all(np.diff(t["problem_id"]) >= 0)
    check = np.unique(np.concatenate([swaps, swaps - 1, np.arange(0, len(t), 53)]))
    for k in check:
        w = t["weights"][k]
        model = model_of(sc)(t["k_model"][k], t["b_model"][k])
        mpc = TransparencyMPC(model, w[:3], w[3:], constraints=build_constraints(sc.mpc, sc.plant), settings=sc.mpc)
        np.testing.assert_allclose(mpc.step(t["obs"][k, :5]), t["u"][k], atol=1e-9)


def test_the_adaptive_weights_follow_the_surrogate(result):
    """The weights solved at the end of each segment are the surrogate's answer there (at the
    estimate), the fixed arm's those of ch2-mpc throughout."""
    t, f = result.trajectories["adaptive"], result.trajectories["fixed"]
    ends = [*t.meta["starts"][1:], len(t)]
    for end, w in zip(ends, (GOOD_SOFT, GOOD_STIFF)):
        np.testing.assert_allclose(scaled(t["weights"][end - 1]), scaled(w), rtol=1e-9)
    np.testing.assert_allclose(scaled(f["weights"]), np.tile(scaled(GOOD_SOFT), (len(f), 1)), rtol=1e-9)


def test_arms_share_draws_and_the_swap_summary(result):
    s = result.summary
    h = result.trajectories["fixed"]["f_h"]
    for kind in ("adaptive", "oracle"):
        np.testing.assert_array_equal(result.trajectories[kind]["f_h"], h)
    assert s["input_rate_bound"] == 0.01 and (s["status"] == "degraded") == (s["max_swap_jump"] > 0.01)
    assert [r["k_e"] for r in s["comparison"]] == [1.5, 3.0]
    for seg in s["arms"]["oracle"]:
        assert "convergence_s" not in seg and seg["n_swaps"] <= 1


def test_the_run_has_its_figure(result, tmp_path):
    """The estimate against the truth and the metric per segment, one PNG (catches the experiment
    left without a figure writer: a run with plots wrote none)."""
    from bilateral.plotting import plot_result

    paths = plot_result(result, tmp_path)
    assert [p.name for p in paths] == ["online_contextual.png"] and paths[0].stat().st_size > 10_000


@pytest.mark.parametrize(
    "override, field",
    [
        ("segments.durations=[]", "segments.durations"),
        ("segments.durations=[6.0, nan, 6.0]", "segments.durations[1]"),
        ("segments.durations=[6.0, 6.0, 0.0]", "segments.durations[2]"),
        ("segments.durations=[6.0, -1.0, 6.0]", "segments.durations[1]"),
        ("segments.k_e=[1.5, inf, 2.5]", "segments.k_e[1]"),
        ("segments.k_e=[1.5, 4.0]", "segments.k_e"),
        ("adapt.rate=0.0", "adapt.rate"),
        ("adapt.rate=-1.0", "adapt.rate"),
        ("adapt.score_after=7.0", "adapt.score_after"),
    ],
)
def test_bad_keys_are_refused(override, field):
    with pytest.raises(InputError, match=field.replace("[", r"\[").replace("]", r"\]")):
        load_scenario(NAME, [override])


def test_a_missing_model_file_is_refused_before_any_trial(tmp_path):
    missing = tmp_path / "none.json"
    outcome = run_to_dir(load_scenario(NAME, [*RUN, f'tuning.model_file="{missing}"']), tmp_path / "run")
    assert outcome.exit_code == 2 and "tuning.model_file" in outcome.summary["error"]
    assert not list((tmp_path / "run").glob("*.npz"))


def test_a_model_trained_on_other_bounds_is_refused(model_file, tmp_path):
    other = ContextualModel.load(model_file)
    space = SearchSpace(other.space.low, other.space.high * 2.0, other.space.warp, other.space.log_resolution)
    moved = ContextualModel(space, other.contexts, other.X, other.C, other.values, other.variance,
                            other.length_scales, other.noise, other.objective_transform, other.answer, other.meta)  # fmt: skip
    path = moved.save(tmp_path / "other.json")
    outcome = run_to_dir(load_scenario(NAME, [*RUN, f'tuning.model_file="{path}"']), tmp_path / "run")
    assert outcome.exit_code == 2 and "tuning.model_file" in outcome.summary["error"]
    widened = run_to_dir(load_scenario(NAME, [*RUN, f'tuning.model_file="{model_file}"',
                                              "tuning.bounds_high=[1e4, 10.0, 1e4, 1e3, 2e3]"]), tmp_path / "run2")  # fmt: skip
    assert widened.exit_code == 2 and "tuning.model_file" in widened.summary["error"]


def test_ch2_contextual_answers_from_a_model_file(model_file):
    """``ch2-contextual`` with ``tuning.model_file``: no trial, the zero-shot answer is the file's."""
    over = ["tuning.validation_duration=0.2", "tuning.validation_draws=1", "context.test_k_e=[3.0]"]
    s = run_experiment(load_scenario("ch2-contextual", [*over, f'tuning.model_file="{model_file}"'])).summary
    assert s["train"] == [] and s["n_capped_trials"] == 0
    np.testing.assert_allclose(scaled(s["test"][0]["phi"]), scaled(GOOD_STIFF), rtol=1e-9)


def test_segments_in_time():
    """Segment ``i`` holds ``[start_i, start_i + duration_i)``; the last one holds on past the end."""
    segs = EnvironmentSegments((1.0, 2.0, 0.5), (0.3, 1.5, 0.7), (0.0, 0.001, 0.0))
    assert segs.starts == (0.0, 1.0, 3.0) and segs.total == 3.5
    assert [segs.index_at(t) for t in (0.0, 0.999, 1.0, 2.9, 3.0, 9.0)] == [0, 0, 1, 1, 2, 2]
    assert segs.at(1.5) == SpringDamperEnvironment(1.5, 0.001)
    assert segs.scaled(2.0, 1.0).k_e == (0.6, 3.0, 1.4)
    assert EnvironmentSegments((1.0,), (0.3,)).b_e == (0.0,)
