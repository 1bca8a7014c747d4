"""Contextual BO (5.2.1): the GP learns the optimum as a function of the context and proposes it
for a context it never tried."""

import numpy as np
import pytest

from bilateral.errors import InputError
from bilateral.learning.bo import BOSettings
from bilateral.learning.contextual import ContextualModel, ContextualOptimizer
from bilateral.learning.gp import posterior_from_hyperparameters
from bilateral.learning.space import SearchSpace


def optimum(c):
    return 0.2 + 0.6 * c


def f(x, c):
    return float((x[0] - optimum(c)) ** 2 + 0.05 * (x[1] - 0.5) ** 2)


def tuned(seed=0, answer="posterior"):
    space = SearchSpace(np.zeros(2), np.ones(2), ("linear",))
    contexts = SearchSpace(np.array([0.0]), np.array([1.0]), ("linear",))
    settings = BOSettings(n_trials=8, n_initial=4, initial="random", n_candidates=500, gp_restarts=2,
                          answer=answer)  # fmt: skip
    bo = ContextualOptimizer(space, contexts, settings, np.random.default_rng(seed))
    for c in (0.0, 0.5, 1.0):
        for _ in range(8):
            x = bo.ask([c])
            bo.tell(x, f(x, c), context=[c])
    return bo


@pytest.mark.parametrize("c", [0.25, 0.75])
def test_recovers_the_optimum_as_a_function_of_the_context(c):
    """Catches: the context left out of the GP's input (one optimum for every context, about 0.5),
    or the acquisition maximised at another context than the one asked."""
    bo = tuned()
    x, predicted = bo.propose([c])
    assert abs(x[0] - optimum(c)) < 0.12
    assert f(x, c) < 0.02 and predicted < 0.05


def test_contexts_are_checked():
    bo = tuned()
    with pytest.raises(InputError, match="context"):
        bo.propose([1.5])
    with pytest.raises(InputError, match="context"):
        bo.ask([0.1, 0.2])


def test_the_evaluated_answer_is_a_point_that_was_run():
    """``answer = "evaluated"``: the zero-shot weights are among those tried (no extrapolation)."""
    bo = tuned(answer="evaluated")
    x, _ = bo.propose([0.25])
    assert any(np.array_equal(x, o.phi) for o in bo.observations)
    assert abs(x[0] - optimum(0.25)) < 0.2


def test_a_saved_model_answers_as_the_one_it_was_saved_from(tmp_path):
    """The surrogate frozen from the tuner, written and read back: the same posterior (mean and
    spread to 1e-12) and the same answers. Catches a context or a normalisation lost on the way
    (the predictions would move), the hyperparameters refitted on load."""
    bo = tuned(answer="evaluated")
    model = ContextualModel.from_optimizer(bo, {"bounds": [0, 1]})
    back = ContextualModel.load(model.save(tmp_path / "m.json"), space=bo.space)
    U = np.random.default_rng(3).uniform(size=(20, 3))
    for a, b in zip(model.posterior.predict(U), back.posterior.predict(U)):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-12)
    for c in (0.1, 0.4, 0.9):
        x, m = model.propose([c])
        y, n = back.propose([c])
        np.testing.assert_array_equal(x, y)
        assert m == pytest.approx(n, rel=1e-12)
        assert any(np.array_equal(x, o.phi) for o in bo.observations)
    assert back.meta == {"bounds": [0, 1]}
    # the frozen posterior is the tuner's GP: the GP of the tuner's own inputs (weights and context in
    # the unit cube) and observations, conditioned with the model's hyperparameters
    U = np.array([o.u for o in bo.observations])
    y = np.array([o.value for o in bo.observations])  # the "none" transform of tuned()
    ref = posterior_from_hyperparameters(U, y, model.variance, model.length_scales, model.noise, y.mean(), y.std())
    Q = np.random.default_rng(4).uniform(size=(20, 3))
    for a, b in zip(ref.predict(Q), back.posterior.predict(Q)):
        np.testing.assert_allclose(a, b, rtol=1e-10, atol=1e-12)
    assert back.predict(bo.observations[0].phi, bo.context_values[0]) == pytest.approx(ref.predict(U[:1])[0][0])


def test_a_model_file_is_checked(tmp_path):
    unit = SearchSpace(np.zeros(2), np.ones(2), ("linear",))
    model = ContextualModel(unit, SearchSpace(np.zeros(1), np.ones(1), ("linear",)), np.array([[0.2, 0.5], [0.7, 0.5]]),
                            np.array([[0.0], [1.0]]), np.array([0.1, 0.2]), 1.0, np.full(3, 0.5), 1e-3)  # fmt: skip
    path = model.save(tmp_path / "m.json")
    assert ContextualModel.load(path, "tuning.model_file", unit).propose([0.0])[0].tolist() == [0.2, 0.5]
    with pytest.raises(InputError, match="tuning.model_file.*no such"):
        ContextualModel.load(tmp_path / "none.json", "tuning.model_file")
    other = SearchSpace(np.zeros(2), np.full(2, 2.0), ("linear",))
    with pytest.raises(InputError, match="tuning.model_file.*another search box"):
        ContextualModel.load(path, "tuning.model_file", other)
    (tmp_path / "bad.json").write_text('{"format": "something else"}')
    with pytest.raises(InputError, match="tuning.model_file.*not a contextual model"):
        ContextualModel.load(tmp_path / "bad.json", "tuning.model_file")
    (tmp_path / "broken.json").write_text("{")
    with pytest.raises(InputError, match="tuning.model_file"):
        ContextualModel.load(tmp_path / "broken.json", "tuning.model_file")
