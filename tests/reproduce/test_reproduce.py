"""``bilateral reproduce``: every thesis value paired with ours, the report readable in a browser.

The quick reproduction of every experiment runs once for the module (about 30 s). Its report must hold, for every
value of the thesis' data files, the thesis' value, ours (from the run, not a stored file) and a
ratio or a check's verdict; every figure must load in a real browser (the system's Chromium
driven by playwright-core; skipped, saying why, where node or Chromium is absent).

Mutations caught: a row whose summary path is wrong (``ours`` missing: "no value"), a figure not
written or linked at the wrong path (the browser sees a broken image), a ratio computed against
the wrong value (the checks on the LMS estimates against theta* of (3.58)/(3.61)), a statement's
check ignored (``passes`` on a failing value), ``--only`` accepting an unknown name (or
creating the output folder before refusing it), the report's
numbers read from anything but the runs (the numbers follow a changed run).
"""

import json
import os
import shutil
import subprocess
from pathlib import Path

import pytest
from click.testing import CliRunner

from bilateral.cli import main
from bilateral.errors import ConfigError
from bilateral.reproduce import load_thesis

JS = Path(__file__).parent / "js"
CHROMIUM = os.environ.get("BILATERAL_CHROMIUM", "/usr/bin/chromium")


@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    out = tmp_path_factory.mktemp("reproduce") / "r"
    res = CliRunner().invoke(main, ["reproduce", "--quick", "--out", str(out)], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    return out, json.loads((out / "report.json").read_text())


def test_every_thesis_value_has_ours_and_a_ratio_or_a_verdict(quick):
    out, report = quick
    values, figures, _ = load_thesis()
    wanted = {v.id for v in values if v.experiment in report["experiments"]}
    rows = {r["id"]: r for r in report["rows"]}
    assert set(rows) == wanted and wanted
    for r in rows.values():
        assert r["thesis"] is not None and r["median"] is not None, r
        if isinstance(r["thesis"], str):
            assert r["verdict"] == "same", r  # the thesis' statements hold on our runs
        else:
            assert r["ratio"] is not None and r["verdict"].startswith("ratio"), r
    text = (out / "report.md").read_text()
    for f in figures:
        if f.experiment in report["experiments"]:
            assert f.thesis in text and f.file in text


def test_the_lms_estimates_land_on_the_true_uncertainty(quick):
    """theta* of simulations 1 and 2 (section 3.3): the ratios near 1 (b_e learns slower, 3.3.3)."""
    rows = {r["id"]: r for r in quick[1]["rows"]}
    for key, tol in (("ch3.sim1.theta1", 0.02), ("ch3.sim2.theta1", 0.02), ("ch3.sim1.theta2", 0.1),
                     ("ch3.sim2.theta2", 0.1)):  # fmt: skip
        assert abs(rows[key]["ratio"] - 1) < tol, rows[key]


def test_the_numbers_come_from_the_runs(quick):
    """The report's number is the run's summary value, path for path."""
    out, report = quick
    summary = json.loads((out / "ch3-sim1" / "seed-0" / "summary.json").read_text())
    row = next(r for r in report["rows"] if r["id"] == "ch3.sim1.theta1")
    assert row["ours"] == [summary["theta_hat_final"][0]]


@pytest.fixture(scope="module")
def browser_env():
    if shutil.which("node") is None or shutil.which("npm") is None:
        pytest.skip("node and npm are needed to drive the browser")
    if not Path(CHROMIUM).is_file():
        pytest.skip(f"no Chromium at {CHROMIUM} (make install puts Debian's chromium there where apt-get is allowed)")
    if not (JS / "node_modules").is_dir():
        r = subprocess.run(["npm", "ci", "--prefix", str(JS), "--no-audit", "--no-fund"], capture_output=True,
                           text=True, timeout=300)  # fmt: skip
        if r.returncode != 0:
            pytest.skip(f"npm ci --prefix tests/reproduce/js failed: {r.stderr.strip()[-300:]}")


def test_the_html_report_opens_in_a_browser_with_every_figure(quick, browser_env):
    out, report = quick
    shot = out / "report.png"
    r = subprocess.run(["node", str(JS / "open_report.js"), str(out / "report.html"), str(shot), CHROMIUM],
                       capture_output=True, text=True, timeout=120)  # fmt: skip
    assert r.returncode == 0, r.stderr[-2000:]
    seen = json.loads(r.stdout.strip().splitlines()[-1])
    assert seen["title"].startswith("Reproduction") and not seen["failed"]
    _, figures, _ = load_thesis()
    n_figures = sum(1 for f in figures if f.experiment in report["experiments"])
    assert n_figures >= 14  # chapters 2-4
    assert len(seen["images"]) == n_figures and all(i["complete"] and i["width"] > 0 for i in seen["images"]), seen
    n_rows = {e: sum(1 for x in report["rows"] if x["experiment"] == e) for e in report["experiments"]}
    assert seen["tables"] == list(n_rows.values())
    assert shot.is_file() and shot.stat().st_size > 10_000


def test_only_an_unknown_experiment_exits_2_naming_only(tmp_path):
    res = CliRunner().invoke(main, ["reproduce", "--quick", "--only", "ch9-nothing", "--out", str(tmp_path / "r")])
    assert res.exit_code == 2 and "--only" in res.output and "ch9-nothing" in res.output
    assert not (tmp_path / "r").exists()  # refused before anything is written


def test_the_data_files_are_checked():
    values, _, _ = load_thesis()
    passive = next(v for v in values if v.id == "ch4.maze.passive")
    assert passive.passes(0.0) and not passive.passes(-1e-3)
    bad = [
        ('[[value]]\nid="a"\nexperiment="x"\nquantity="q"\nthesis="said"\nreference="r"\nours="p"\n', "check"),
        ('[[value]]\nid="a"\nexperiment="x"\nquantity="q"\nthesis=0.0\nreference="r"\nours="p"\n', "thesis"),
        ('[[value]]\nid="a"\nexperiment="x"\nquantity="q"\nthesis=1.0\nreference="r"\nours="p"\nunit="m"\n', "unit"),
        ('[[value]]\nid="a"\nexperiment="x"\nthesis=1.0\nreference="r"\nours="p"\n', "quantity"),
    ]
    for text, field in bad:
        with pytest.raises(ConfigError, match=field):
            load_thesis([("t.toml", text)])
