"""The thesis side by side: the ratio box that (2.28) can reach, the fixed reference of every tuning
summary, the thesis-protocol scenarios and the thesis' reported values.

Mutations caught: the thesis box's weights made like the wide box's (``Q_i = psi_i R_1``: where
``R_2 < R_1`` they leave (2.28), the old box), a representative with ``R_1`` fixed at its lower
bound, a box too small to hold every ratio (2.28) reaches, proposals of the tuner not
mapped through the box, the reference run on the tuner's protocol or on other draws than the seed's
first, a thesis scenario whose comment lists other keys than those it changes.
"""

import itertools
import re

import numpy as np
import pytest
from click.testing import CliRunner

from bilateral.cli import main
from bilateral.errors import ConfigError, InputError
from bilateral.experiments import load_scenario, run_experiment
from bilateral.experiments.ch2.mpc import QUICK
from bilateral.experiments.config import shipped_scenarios
from bilateral.learning.bo import BayesianOptimizer
from bilateral.learning.space import RatioSpace
from bilateral.reproduce import load_thesis

LOW, HIGH = np.array([0.0, 0.0, 0.0, 1.0, 1.0]), np.array([1e4, 10.0, 1e4, 1e3, 1e3])


def reachable(psi, low=LOW, high=HIGH):
    """Whether weights inside the bounds have the ratios ``psi = (Q_1/R_1, Q_2/R_1, Q_3/R_1, R_2/R_1)``:
    some ``R_1 = c`` with ``low <= (psi_1 c, psi_2 c, psi_3 c, c, psi_4 c) <= high`` (an interval of
    ``c``, derived apart from the library)."""
    coef = np.append(psi[:3], [1.0, psi[3]])
    c_lo = max(low[j] / coef[j] for j in range(5) if coef[j] > 0)
    c_hi = min(high[j] / coef[j] for j in range(5) if coef[j] > 0)
    return c_lo <= c_hi * (1 + 1e-12)


def test_the_thesis_box_never_leaves_the_bounds_and_the_wide_box_does(rng):
    thesis, wide = RatioSpace(LOW, HIGH, box="thesis"), RatioSpace(LOW, HIGH, box="wide")
    U = np.vstack([rng.uniform(size=(3000, 4)), np.array(list(itertools.product([0.0, 1.0], repeat=4)))])
    for u in U:
        psi = thesis.ratios.from_unit(u)
        phi = thesis.to_weights(psi)
        assert np.all(phi >= LOW) and np.all(phi <= HIGH)
        assert reachable(wide.from_weights(phi))
        np.testing.assert_allclose(thesis.from_weights(phi), psi, rtol=1e-9)  # not clipped into the bounds
    outside = [not reachable(wide.from_weights(wide.to_weights(wide.ratios.from_unit(u)))) for u in U]
    assert np.mean(outside) > 0.2  # the old box: Q_1 / R_2 up to 1e7
    np.testing.assert_allclose(thesis.largest_q_over_r(), [1e4, 10.0, 1e4])
    np.testing.assert_allclose(wide.largest_q_over_r(), [1e7, 1e4, 1e7])


def test_the_thesis_box_holds_every_ratio_the_bounds_reach(rng):
    """Weights drawn inside (2.28) (log-uniform, both orders of R_1 and R_2) have a point in the
    unit cube whose representative has the same ratios."""
    thesis = RatioSpace(LOW, HIGH, box="thesis")
    for _ in range(500):
        phi = np.append(10.0 ** rng.uniform([-2, -3, -2], np.log10(HIGH[:3])), 10.0 ** rng.uniform(0, 3, 2))
        u = thesis.ratios.to_unit(thesis.from_weights(phi))
        assert np.all(u >= -1e-12) and np.all(u <= 1 + 1e-12)
        back = thesis.to_weights(thesis.ratios.from_unit(u))
        np.testing.assert_allclose(back[:3] / back[3], phi[:3] / phi[3], rtol=1e-9)
        assert back[4] / back[3] == pytest.approx(phi[4] / phi[3], rel=1e-9)


def test_the_tuner_proposes_inside_the_bounds():
    """The tuner on a metric that rewards the largest Q / R (the corner the wide box reaches
    outside (2.28)): every proposal, initial or not, is weights inside (2.28)."""
    tun = load_scenario("ch2-autotune-hw", ["tuning.n_candidates=200", "tuning.gp_restarts=1"]).scenario.tuning
    assert tun.search == "ratios" and tun.box == "thesis"
    bo = BayesianOptimizer(tun.space(), tun, np.random.default_rng(0))
    for _ in range(8):
        x = bo.ask()
        phi = tun.weights(x)
        assert np.all(phi >= LOW) and np.all(phi <= HIGH)
        bo.tell(x, float(np.exp(-np.log10(1.0 + phi[0] / min(phi[3], phi[4])))))


def test_box_keys():
    with pytest.raises(ConfigError, match=r"tuning\.box"):
        load_scenario("ch2-autotune-sim", ["tuning.box=narrow"])
    with pytest.raises(ConfigError, match=r"tuning\.box"):
        load_scenario("ch2-autotune-sim-thesis", ["tuning.box=wide"])  # a box of the ratios only
    with pytest.raises(InputError, match="^box"):
        RatioSpace(LOW, HIGH, box="narrow")
    out = CliRunner().invoke(main, ["run", "ch2-autotune-hw", "--set", "tuning.box=narrow", "--quiet"])
    assert out.exit_code == 2 and "tuning.box" in out.output


def test_summary_has_the_box_and_the_middle_of_the_bounds(tmp_path):
    """``reference.middle_of_box`` is ``ch2-mpc`` with the middle weights on the seed's first draw
    (from rest, the transient, then the trial's duration), whatever the tuner's protocol."""
    sets = [*QUICK, "tuning.n_trials=3", "tuning.validation_draws=1"]
    s = run_experiment(load_scenario("ch2-autotune-hw", sets, 2)).summary
    ref = s["reference"]["middle_of_box"]
    np.testing.assert_allclose(ref["phi"], [5000.0, 5.0, 5000.0, 500.5, 500.5])
    assert s["search_space"]["box"] == "thesis" and s["search_space"]["largest_Q_over_R"] == [1e4, 10.0, 1e4]
    path = tmp_path / "one.toml"  # the same plant, as one closed-loop run
    text = shipped_scenarios()["ch2-autotune-hw"].read_text()
    path.write_text(text.replace('experiment = "ch2-autotune"', 'experiment = "ch2-mpc"'))
    tun = load_scenario("ch2-autotune-hw", sets).scenario.tuning
    mpc_sets = ["mpc.Q=[5000.0, 5.0, 5000.0]", "mpc.R=[500.5, 500.5]", f"run.duration={tun.trial_duration}",
                f"run.transient={tun.transient}", "tuning.between_trials=transient"]  # fmt: skip
    one = run_experiment(load_scenario(str(path), [*sets, *mpc_sets], 2)).summary
    assert ref["metrics"][0] == pytest.approx(one["metric"], rel=1e-12)


THESIS = {"ch2-autotune-sim-thesis": "ch2-autotune-sim", "ch2-autotune-hw-thesis": "ch2-autotune-hw"}


@pytest.mark.parametrize("name", sorted(THESIS))
def test_thesis_scenarios_change_the_keys_their_comment_lists(name):
    """Each ``#   key = value   shipped: ...`` line of the file's comment is a tuning key where the
    thesis' protocol differs from the shipped scenario, and no other tuning key differs."""
    text = shipped_scenarios()[name].read_text()
    listed = set(re.findall(r"^#\s+(\w+) = .*shipped:", text, re.M))
    thesis, shipped = (load_scenario(n).scenario for n in (name, THESIS[name]))
    differ = {k for k in thesis.tuning.__dataclass_fields__ if getattr(thesis.tuning, k) != getattr(shipped.tuning, k)}
    assert listed == differ
    for section in ("plant", "truth", "operator", "mpc"):  # the same system: only the tuner differs
        assert getattr(thesis, section) == getattr(shipped, section), section


def test_thesis_values_of_chapter_2():
    """The values of section 2.3 with their lines, each read from a path that the thesis-protocol
    runs' summaries have (checked on a shortened run of each)."""
    values = {v.id: v for v in load_thesis()[0] if v.id.startswith("ch2.")}
    expected = {"ch2.sim.worst": 2.0, "ch2.sim.best": 0.07, "ch2.hw.bad": 6.0, "ch2.hw.best": 0.24,
                "ch2.hw.final": 0.25}  # fmt: skip
    assert {k: values[k].thesis for k in expected} == expected
    assert all("line" in v.reference and "section 2.3" in v.reference for v in values.values())
    sets = [*QUICK, "tuning.n_trials=3", "tuning.gp_restarts=1"]
    for name in sorted({v.experiment for v in values.values()}):
        summary = run_experiment(load_scenario(name, sets)).summary
        assert all(v.read(summary) is not None for v in values.values() if v.experiment == name), name
