"""Every shipped scenario runs end to end with its experiment's quick overrides (one parameterised test)."""

import json

import numpy as np
import pytest

from bilateral.experiments import EXPERIMENTS, load_scenario, run_experiment, shipped_scenarios
from bilateral.experiments.ch2.mpc import QUICK as SHORT


def test_every_registered_experiment_has_a_shipped_scenario():
    used = {load_scenario(name).experiment.name for name in shipped_scenarios()}
    assert used == {e.name for e in EXPERIMENTS}


@pytest.mark.parametrize("name", sorted(shipped_scenarios()))
def test_shipped_scenario_runs_briefly(name, tmp_path):
    full = load_scenario(name)
    kind = full.experiment.name
    extra = ["runs=4"] if getattr(full.scenario, "runs", 1) > 1 else []
    loaded = load_scenario(name, list(full.experiment.quick) + extra)
    result = run_experiment(loaded, out_dir=tmp_path)
    s = result.summary
    assert s["status"] == "ok"
    assert s["seed"] == loaded.scenario.seed and s["library_version"]
    assert s["scenario"]["name"] == name
    assert list(tmp_path.rglob("*.npz"))  # a Monte Carlo keeps each run in its own folder
    json.dumps(s, default=str)
    if kind == "ch4-delay":
        assert set(s["runs"]) == {"tdpa", "wave", "none"} and s["channel"]["delay_ms"] > 0
        return
    if kind == "ch4-vic":
        assert np.isfinite(s["passivity_margin_min"]) and s["n_steps"] == 100
        return
    if kind == "ch2-contextual":
        assert [e["k_e"] for e in s["train"]] == [0.3, 0.7, 1.5] and s["test"][0]["k_e"] == 1.0
        assert np.isfinite(s["test"][0]["metric"]) and np.isfinite(s["test"][0]["baseline_metric"])
        return
    if kind == "ch3-tune-design":
        assert len(s["trials"]) == 3 and "default" in s
        return
    if kind == "ch3-design-pareto":
        assert len(s["designs"]) == 3 and s["n_front"] >= 1 and "verdict" in s
        return
    if kind == "ch4-tune-weights":
        assert np.isfinite(s["default"]["tracking_rms_active"]) and len(s["trials"]) == 3
        return
    if kind == "ch3-tube":
        assert s["offline"]["n_facets"] >= 8
        assert s["n_infeasible"] == 0
        return
    assert s["max_input_violation"] <= 0.0
    assert s["step_time_us"]["median"] > 0
    json.dumps(s, default=str)
    if "trials" in s:
        assert len(s["trials"]) == 4 and np.isfinite(s["validation"]["metric"])
    if kind == "ch2-autotune":  # the box searched and the fixed reference, in every tuning summary
        assert s["search_space"]["box"] in ("thesis", "wide")
        assert np.isfinite(s["reference"]["middle_of_box"]["metric"])
        assert np.isfinite(s["reference"]["middle_of_box_nominal"]["metric"])


@pytest.mark.parametrize(
    "profile",
    [
        ['operator.profile="csv"', 'operator.path="operator_example.csv"'],
        ['operator.profile="step"', "operator.step_times=[0.05, 0.2]", "operator.step_levels=[0.1, 0.2]"],
    ],
)
def test_other_operator_profiles_run(profile, tmp_path):
    loaded = load_scenario("ch2-mpc", list(SHORT) + profile)
    s = run_experiment(loaded, out_dir=tmp_path).summary
    assert np.isfinite(s["metric"])
    f_h = np.load(tmp_path / "run.npz")["f_h"]
    assert np.ptp(f_h) > 0.01
