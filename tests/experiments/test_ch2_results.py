"""The chapter-2 results the thesis reports (section 2.3), on the shipped scenarios and seeds."""

import numpy as np
import pytest

from bilateral.experiments import load_scenario, run_experiment


@pytest.fixture(scope="module")
def sim_summary():
    loaded = load_scenario("ch2-autotune-sim")
    return run_experiment(loaded).summary


@pytest.fixture(scope="module")
def hw_summary():
    """The thesis' protocol on the hardware-like plant: random initial points, no model prior."""
    loaded = load_scenario("ch2-autotune-hw", ["tuning.transfer=none"])
    return run_experiment(loaded).summary


@pytest.fixture(scope="module")
def hw_transfer_summary():
    """The shipped default: the nominal model's trials first (prior mean and initial design)."""
    return run_experiment(load_scenario("ch2-autotune-hw")).summary


def test_sim_tuning_improves_transparency(sim_summary):
    s = sim_summary
    metrics = [t["metric"] for t in s["trials"]]
    assert len(metrics) == 9 and len(s["initial_metrics"]) == 3
    val = s["validation"]["metric"]
    assert val <= 0.1
    assert val <= np.median(s["initial_metrics"]) / 5
    assert min(metrics) <= max(metrics) / 10
    assert s["best_observed"]["metric"] == min(metrics)


def test_hw_tuning_improves_transparency(hw_summary):
    s = hw_summary
    assert len(s["trials"]) == 14
    assert s["validation"]["metric"] <= np.median(s["initial_metrics"]) / 3


def test_hw_transfer_avoids_the_cap_without_losing_the_answer(hw_transfer_summary, hw_summary):
    """With the nominal model's prior no trial hits the metric cap (4 of 14 do without, on this
    seed), and the validated answer is as good as the thesis protocol's within the draw spread."""
    s = hw_transfer_summary
    assert s["prior"]["n_evaluations"] == 60 and len(s["trials"]) == 14
    assert s["n_capped_trials"] == 0 < hw_summary["n_capped_trials"]
    assert s["validation"]["metric"] <= 1.5 * hw_summary["validation"]["metric"]


@pytest.mark.parametrize("which", ["sim", "hw"])
def test_closed_loop_never_exceeds_the_input_bound(which, sim_summary, hw_summary):
    s = sim_summary if which == "sim" else hw_summary
    assert s["max_input_violation"] <= 0.0
    assert s["n_solver_failures"] == 0
