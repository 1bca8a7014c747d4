"""Contextual BO (5.2.1): the GP learns the optimum as a function of the context and proposes it
for a context it never tried."""

import numpy as np
import pytest

from bilateral.errors import InputError
from bilateral.learning.bo import BOSettings
from bilateral.learning.contextual import ContextualOptimizer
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
