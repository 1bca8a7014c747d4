"""The chapter-2 results the thesis reports (section 2.3), on the shipped scenarios and seeds: the
thesis' own protocol beside the shipped tuner, on the ideal plant and on the calibrated
hardware-like one (docs/reproduction.md).

Mutations caught: a hardware-like plant that is not worse than the ideal one at the middle of
(2.28) (no spring error: the middle's ratio falls to about 1), a thesis protocol that finds the
good weights at once (no poor trial), a shipped tuner whose prior sends it to the cap or leaves
it at the thesis protocol's level, weights that break the input bound.
"""

import numpy as np
import pytest

from bilateral.experiments import load_scenario, run_experiment


@pytest.fixture(scope="module")
def sim_summary():
    return run_experiment(load_scenario("ch2-autotune-sim")).summary


@pytest.fixture(scope="module")
def sim_thesis_summary():
    return run_experiment(load_scenario("ch2-autotune-sim-thesis")).summary


@pytest.fixture(scope="module")
def hw_thesis_summary():
    """The thesis' protocol on the calibrated plant, seed 1: random initial points, no model prior."""
    return run_experiment(load_scenario("ch2-autotune-hw-thesis", seed=1)).summary


@pytest.fixture(scope="module")
def hw_summary():
    """The shipped tuner on the same plant and seed: the designed loop's trials first."""
    return run_experiment(load_scenario("ch2-autotune-hw", seed=1)).summary


def test_sim_tuning_improves_transparency(sim_summary):
    s = sim_summary
    metrics = [t["metric"] for t in s["trials"]]
    assert len(metrics) == 9 and len(s["initial_metrics"]) == 3
    val = s["validation"]["metric"]
    assert val <= 0.1
    assert val <= np.median(s["initial_metrics"]) / 5
    assert min(metrics) <= max(metrics) / 10
    assert s["best_observed"]["metric"] == min(metrics)


def test_sim_thesis_protocol_lands_where_the_thesis_did(sim_thesis_summary):
    """Section 2.3.2: the best of 9 trials about 0.07 (here within 0.5-2x), a worst of about 2 or more."""
    s = sim_thesis_summary
    assert 0.035 <= s["best_observed"]["metric"] <= 0.14
    assert s["worst_observed"]["metric"] >= 1.0
    assert s["search_space"]["search"] == "weights"


def test_hw_thesis_protocol_lands_where_the_thesis_did(hw_thesis_summary):
    """Section 2.3.3-2.3.4: a poor start (a first trial of 1 or more, the middle of (2.28) worse than
    on the ideal plant) and a best trial within 0.3-3x of the thesis' 0.24."""
    s = hw_thesis_summary
    ref = s["reference"]
    assert ref["middle_of_box"]["metric"] > 1.1 * ref["middle_of_box_nominal"]["metric"]
    assert max(s["initial_metrics"]) >= 1.0
    assert 0.072 <= s["best_observed"]["metric"] <= 0.72
    assert len(s["trials"]) == 14


def test_hw_shipped_tuner_beats_the_thesis_protocol(hw_summary, hw_thesis_summary):
    """On the same plant, seed and draws budget, the shipped tuner validates below a third of the
    thesis protocol's best trial, with no trial at the cap."""
    s = hw_summary
    assert s["prior"]["n_evaluations"] == 60 and len(s["trials"]) == 14
    assert s["n_capped_trials"] == 0
    assert s["validation"]["metric"] <= hw_thesis_summary["best_observed"]["metric"] / 3
    assert s["search_space"]["box"] == "thesis"


@pytest.mark.parametrize("which", ["sim", "hw", "hw_thesis"])
def test_closed_loop_never_exceeds_the_input_bound(which, sim_summary, hw_summary, hw_thesis_summary):
    s = {"sim": sim_summary, "hw": hw_summary, "hw_thesis": hw_thesis_summary}[which]
    assert s["max_input_violation"] <= 0.0
    assert s["n_solver_failures"] == 0
