import json

from click.testing import CliRunner

from bilateral.cli import main
from bilateral.errors import NonFiniteError

SHORT = ["--set", "run.duration=0.3", "--set", "run.transient=0.1", "--set", "tuning.moving_window=0.1"]


def test_scenarios_lists_shipped_names():
    out = CliRunner().invoke(main, ["scenarios"])
    assert out.exit_code == 0 and "ch2-autotune-sim" in out.output and "ch2-mpc" in out.output


def test_run_writes_summary_trajectory_and_figures(tmp_path):
    out = CliRunner().invoke(main, ["run", "ch2-mpc", "--out", str(tmp_path), "--quiet", "--seed", "3", *SHORT])
    assert out.exit_code == 0, out.output
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "ok" and summary["seed"] == 3
    assert summary["scenario"]["run"]["duration"] == 0.3
    assert (tmp_path / "run.npz").is_file() and (tmp_path / "closed_loop.png").is_file()


def test_no_plots(tmp_path):
    """No figure, and ``figures`` says so (an empty list, not a missing key); a second run into the
    same folder says that the earlier run's files stay there."""
    out = CliRunner().invoke(main, ["run", "ch2-mpc", "--out", str(tmp_path), "--quiet", "--no-plots", *SHORT])
    assert out.exit_code == 0 and not list(tmp_path.glob("*.png"))
    assert json.loads((tmp_path / "summary.json").read_text())["figures"] == []
    assert "earlier run" not in out.output
    again = CliRunner().invoke(main, ["run", "ch2-mpc", "--out", str(tmp_path), "--quiet", "--no-plots", *SHORT])
    assert again.exit_code == 0 and "holds an earlier run" in again.output


def test_bad_input_exits_2_with_the_field_named(tmp_path):
    r = CliRunner()
    cases = [
        (["run", "nope"], "scenario"),
        (["run", "ch2-mpc", "--set", "mpc.bogus=1"], "mpc.bogus"),
        (["run", "ch2-mpc", "--set", "mpc.N=fifteen"], "mpc.N"),
        (["run", "ch2-mpc", "--set", "plant.m_f=0"], "plant.m_f"),
        (["run", "ch2-mpc", "--set", "truth.dt=0.0007"], "truth.dt"),
        (["run", "ch2-mpc", "--set", "mpc.Ts=0.00001"], "shorter than the integration step"),
    ]
    for args, field in cases:
        out = r.invoke(main, args + ["--out", str(tmp_path / "x"), "--quiet"])
        assert out.exit_code == 2, (args, out.output)
        assert field in out.output
        assert len(out.output.strip().splitlines()) == 1


def test_failure_during_run_exits_1_and_keeps_records(tmp_path, monkeypatch):
    from bilateral.control.transparency import mpc as mpc_module

    calls = {"n": 0}
    original = mpc_module.TransparencyMPC.step

    def flaky(self, x):
        calls["n"] += 1
        if calls["n"] == 60:
            raise NonFiniteError("observation[0] (x_l)", "is nan")
        return original(self, x)

    monkeypatch.setattr(mpc_module.TransparencyMPC, "step", flaky)
    out = CliRunner().invoke(main, ["run", "ch2-mpc", "--out", str(tmp_path), "--quiet", *SHORT])
    assert out.exit_code == 1
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["status"] == "failed" and "x_l" in summary["error"]
    import numpy as np

    assert len(np.load(tmp_path / "run.npz")["t"]) == 59


def test_bench_prints_a_benchmarks_own_table_and_writes_json(tmp_path, monkeypatch):
    """A benchmark of quality returns a ``table`` (title, columns, rows): printed whole, and the
    record written as JSON. Catches: the table dropped, rows cut at the default console width."""
    (tmp_path / "benchmarks").mkdir()
    (tmp_path / "benchmarks" / "bench_fake.py").write_text(
        "SLOW = True\n"
        "def run():\n"
        "    return {'name': 'fake', 'table': {'title': 'fake quality', 'columns': ['grid', 'method', 'passed', 'x', 'y'],\n"
        "            'rows': [['sim', 'a-method-with-a-long-name', '23/24', 'value-number-three-x', 'value-number-four-y']]}}\n"
    )
    monkeypatch.chdir(tmp_path)
    out = CliRunner().invoke(main, ["bench", "fake", "--json", str(tmp_path / "b.json")])
    assert out.exit_code == 0, out.output
    assert "fake quality" in out.output and "23/24" in out.output
    assert "a-method-with-a-long-name" in out.output and "value-number-four-y" in out.output
    assert json.loads((tmp_path / "b.json").read_text())["benchmarks"][0]["table"]["rows"][0][2] == "23/24"


def test_trial_table_prints_every_tuners_trials():
    """The trial table after a run: the transparency tuner's weights by name, the design and the
    weight tuners' trials as recorded (nested parameters flattened, short vectors joined, flags).
    Catches: the table reading the transparency tuner's keys from every tuner's trials."""
    import io

    from rich.console import Console

    from bilateral.cli import print_trial_table

    summaries = {
        "ch2": {"trials": [{"index": 0, "phi": [1.0, 2.0, 3.0, 4.0, 5.0], "beta": None, "metric": 0.25}]},
        "ch3": {
            "trials": [
                {
                    "index": 0,
                    "params": {"lam": 0.5, "rho": 0.9, "N": 10},
                    "failed": False,
                    "closest_approach": 1.2e-4,
                    "reason": "text is left out",
                }
            ]
        },  # fmt: skip
        "ch4": {
            "trials": [
                {
                    "index": 0,
                    "magnitudes": [10.0, 0.1, 20.0, 3.0],
                    "score": 3.4e-3,
                    "feasible": True,
                    "weights": [-10.0, -0.1, -20.0, -3.0, 100.0],
                }
            ]
        },  # fmt: skip
    }
    expected = {"ch2": ["phi1 (Q x)", "init", "0.25"], "ch3": ["params.lam", "0.9", "closest_approach", "0.00012", "no"],
                "ch4": ["magnitudes", "10, 0.1, 20, 3", "0.0034", "yes"]}  # fmt: skip
    for name, summary in summaries.items():
        buf = io.StringIO()
        print_trial_table(summary, Console(file=buf, width=80))
        text = buf.getvalue()
        assert "trials" in text
        for piece in expected[name]:
            assert piece in text, (name, piece, text)
        assert "text is left out" not in text


def test_run_of_the_weight_tuner_ends_with_its_trial_table(tmp_path):
    """``bilateral run ch4-tune-weights`` (three short trials) prints its trials and exits 0.
    Catches: the trial table failing after the results were written."""
    sets = ["sim.duration=0.3", "tune.n_trials=3", "tune.n_initial=2", "tune.n_candidates=200", "tune.gp_restarts=1"]
    args = ["run", "ch4-tune-weights", "--out", str(tmp_path), "--no-plots", *(a for s in sets for a in ("--set", s))]
    out = CliRunner().invoke(main, args)
    assert out.exit_code == 0, out.output
    assert "magnitudes" in out.output and "feasible" in out.output
