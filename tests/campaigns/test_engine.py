"""The campaign engine: Dask and joblib give the runs one would get by hand; failures and refusals are rows;
resume finishes only what is missing; a Monte Carlo run and its campaign agree."""

import dataclasses
import json

import pytest

from bilateral.campaigns import build_campaign, execute
from bilateral.errors import ConfigError
from bilateral.experiments import load_scenario, run_experiment

SHORT = ["run.duration=0.3", "run.transient=0.1"]


def by_hand(campaign, point):
    """The same point run on its own, in this process."""
    return run_experiment(load_scenario(campaign.scenario, list(point.overrides), point.seed)).summary


@pytest.mark.parametrize("backend", ["dask", "joblib"])
def test_every_row_equals_the_run_by_hand(backend, tmp_path):
    pytest.importorskip("distributed")
    c = build_campaign(
        "ch2-mpc",
        fixed=SHORT,
        grid={"plant.k_e": [0.3, 0.7, 2.1]},
        seeds=(0, 1),
        collect=["metric", "n_fallback", "phi.0", "max_input_violation"],
    )
    run = execute(c, tmp_path, backend=backend, jobs=2)
    assert run.workers == 2 and len(run.rows) == 6 and not run.interrupted
    agg = json.loads((tmp_path / "campaign.json").read_text())
    assert agg["n_runs"] == 6 and agg["n_ok"] == 6 and agg["n_failed"] == 0 and agg["backend"] == backend
    for point, row in zip(c.points(), agg["rows"]):
        assert row["id"] == point.id and row["status"] == "ok"
        ref = by_hand(c, point)
        assert row["collected"]["metric"] == ref["metric"]
        assert row["collected"]["n_fallback"] == ref["n_fallback"]
        assert row["collected"]["phi.0"] == ref["phi"][0]
        summary = json.loads((tmp_path / point.id / "summary.json").read_text())
        assert summary["seed"] == point.seed and summary["metric"] == ref["metric"]
        assert (tmp_path / point.id / "run.npz").is_file()
    metrics = sorted(r["collected"]["metric"] for r in agg["rows"])
    assert agg["stats"]["metric"]["min"] == metrics[0] and agg["stats"]["metric"]["max"] == metrics[-1]
    assert agg["stats"]["metric"]["count"] == 6
    assert (tmp_path / "campaign.csv").read_text().count("\n") == 7


def test_a_refused_point_is_a_row_and_the_others_finish(tmp_path):
    # build_campaign refuses -1.0 before any run; a point refused only when it runs (a cross-key
    # check, a file that changed) is made here by changing the grid after the check
    c = build_campaign("ch2-mpc", fixed=SHORT, grid={"plant.k_e": [0.7, 1.0, 2.1]}, collect=["metric"])
    c = dataclasses.replace(c, grid={"plant.k_e": [0.7, -1.0, 2.1]})
    run = execute(c, tmp_path, jobs=2, trajectories=False)
    statuses = [r["status"] for r in run.rows]
    assert statuses == ["ok", "refused", "ok"]
    bad = run.rows[1]
    assert bad["exit_code"] == 2 and "plant.k_e" in bad["error"] and bad["collected"]["metric"] is None
    agg = json.loads((tmp_path / "campaign.json").read_text())
    assert agg["n_ok"] == 2 and agg["n_failed"] == 1 and agg["missing_everywhere"] == []
    assert agg["stats"]["metric"]["count"] == 2
    assert not list(tmp_path.rglob("*.npz"))


def test_resume_runs_only_what_is_missing(tmp_path):
    c = build_campaign("ch2-mpc", fixed=SHORT, seeds=(0, 1, 2, 3))
    first = execute(c, tmp_path, jobs=2)
    kept = {p.id: (tmp_path / p.id / "summary.json").stat().st_mtime_ns for p in c.points()[:2]}
    for p in c.points()[2:]:
        (tmp_path / p.id / "summary.json").unlink()
    again = execute(c, tmp_path, jobs=2, resume=True)
    assert [r["resumed"] for r in again.rows] == [True, True, False, False]
    assert all((tmp_path / i / "summary.json").stat().st_mtime_ns == t for i, t in kept.items())
    assert [r["collected"] for r in again.rows] == [r["collected"] for r in first.rows]


def test_montecarlo_run_and_its_campaign_agree(tmp_path):
    """``bilateral run ch3-montecarlo --set runs=6`` and a sweep of the campaign it writes: the same runs."""
    from bilateral.campaigns import load_campaign

    loaded = load_scenario("ch3-montecarlo", ["runs=6", "duration=0.6"])
    s = run_experiment(loaded, tmp_path / "mc").summary
    assert s["runs"] == 6 and s["n_finished"] == 6
    assert [r["theta_true"] for r in s["per_run"][:4]] == [[-200.0, -3.0], [-200.0, 3.0], [200.0, -3.0], [200.0, 3.0]]
    assert [r["adversarial"] for r in s["per_run"]] == [False] * 4 + [True] * 2
    c = load_campaign(
        tmp_path / "mc" / "montecarlo" / "campaign.toml",
        collect=["max_constraint_violation", "n_fallback", "theta_true.0"],
    )
    sweep = execute(c, tmp_path / "sweep", jobs=2, trajectories=False)
    for mine, row in zip(s["per_run"], sweep.rows):
        assert row["id"] == mine["id"] and row["seed"] == mine["seed"]
        assert row["collected"]["max_constraint_violation"] == mine["max_constraint_violation"]
        assert row["collected"]["n_fallback"] == mine["n_fallback"]
        assert row["collected"]["theta_true.0"] == mine["theta_true"][0]


def test_a_collected_path_that_is_null_is_no_typo(tmp_path):
    """ch3-sim2 has no position constraint: its ``max_constraint_violation`` is ``null``. Collecting
    it (as the ch3 experiments do by default) finishes the campaign with ``None`` collected; a path
    the summary does not have stops it, naming the path (catches a check that takes a null for a
    typo, which stopped ``bilateral reproduce`` at its first ch3-sim2 seed, or one that lets typos through)."""
    c = build_campaign(
        "ch3-sim2", fixed=["duration=0.3"], seeds=(1, 2), collect=["max_constraint_violation", "n_fallback"]
    )
    run = execute(c, tmp_path / "ok", jobs=1, trajectories=False)
    assert [r["exit_code"] for r in run.rows] == [0, 0]
    assert all(r["collected"]["max_constraint_violation"] is None for r in run.rows)
    typo = build_campaign("ch3-sim2", fixed=["duration=0.3"], seeds=(1,), collect=["max_constraint_violations"])
    with pytest.raises(ConfigError, match="max_constraint_violations"):
        execute(typo, tmp_path / "typo", jobs=1, trajectories=False)
