"""ch2-contextual: the context keys are checked; each environment's trials run on that
environment; the zero-shot answer and the baseline are validated on the same draws; the summary
holds the fixed reference (the middle of (2.28)) as every chapter-2 tuning summary does."""

import numpy as np
import pytest

from bilateral.errors import InputError
from bilateral.experiments import load_scenario, run_experiment

QUICK = ["tuning.n_trials=3", "tuning.n_initial=2", "tuning.trial_duration=0.3", "tuning.transient=0.1",
         "tuning.validation_duration=0.3", "tuning.validation_draws=1", "tuning.n_candidates=200",
         "tuning.gp_restarts=1"]  # fmt: skip


@pytest.mark.parametrize(
    "override, field",
    [
        ("context.train_k_e=[]", "context.train_k_e"),
        ("context.test_k_e=[]", "context.test_k_e"),
        ("context.train_k_e=[0.3, nan]", "context.train_k_e[1]"),
        ("context.test_k_e=[-1.0]", "context.test_k_e[0]"),
        ("context.train_k_e=[0.3, inf]", "context.train_k_e[1]"),
    ],
)
def test_bad_context_keys(override, field):
    with pytest.raises(InputError, match=field.replace("[", r"\[").replace("]", r"\]")):
        load_scenario("ch2-contextual", [override])


def test_trials_run_in_their_environment_and_the_baseline_on_the_same_draws():
    """Catches: every environment simulated with the file's k_e (the context would be a label only),
    the baseline validated on other operator draws than the zero-shot answer."""
    r = run_experiment(load_scenario("ch2-contextual", [*QUICK, "context.train_k_e=[0.3, 2.0]"]))
    s = r.summary
    assert [e["k_e"] for e in s["train"]] == [0.3, 2.0] and all(len(e["trials"]) == 3 for e in s["train"])
    # the environment is in the recorded truth: f_e = -k_e x_f (b_e = 0), with the scenario's
    # +-10% parameter error, the same factor in every environment (one seed)
    measured = []
    for name in ("train0_00", "train1_00"):
        t = r.trajectories[name]
        x_f = t["x_true"][:, 2]
        moving = np.abs(x_f) > 1e-4
        k = -t["f_e"][moving] / x_f[moving]
        np.testing.assert_allclose(k, k[0], rtol=1e-9)
        measured.append(k[0])
    assert abs(measured[0] / 0.3 - 1.0) <= 0.1 and measured[1] / measured[0] == pytest.approx(2.0 / 0.3, rel=1e-9)
    h_test, h_base = r.trajectories["test0_0"]["f_h"], r.trajectories["baseline0_0"]["f_h"]
    np.testing.assert_array_equal(h_test, h_base)
    # the fixed reference of every chapter-2 tuning summary: the middle of (2.28)
    ref = s["reference"]["middle_of_box"]
    tuning = s["scenario"]["tuning"]
    np.testing.assert_allclose(ref["phi"], (np.array(tuning["bounds_low"]) + np.array(tuning["bounds_high"])) / 2)
    assert np.isfinite(ref["metric"]) and np.isfinite(s["reference"]["middle_of_box_nominal"]["metric"])
