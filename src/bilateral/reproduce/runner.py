"""``bilateral reproduce``: run every experiment that the thesis reports, and set ours beside its values.

The experiments are those that the thesis' data files name (:mod:`bilateral.reproduce.values`),
in the files' order. Each runs with its scenario's seed and the next ones (``seeds`` in all):
the first seed in this process, with its figures (the report shows them beside the thesis'
captions), the others through the campaign engine (:func:`bilateral.campaigns.execute`), as
``bilateral sweep`` runs them. ``quick`` runs one seed each, shortened where a run is long (the
data files' ``[quick]`` overrides, else the experiment's own): the version that the test suite
runs, whose chapter-2 numbers are not the thesis'.

Every number of the report comes from these runs; nothing is read from a stored file of results.
"""

from __future__ import annotations

import json
import statistics
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bilateral.campaigns import build_campaign, execute
from bilateral.errors import InputError
from bilateral.experiments import load_scenario, run_to_dir
from bilateral.plotting import plot_result
from bilateral.reproduce.values import ThesisFigure, ThesisValue, load_thesis

__all__ = ["ExperimentRuns", "Reproduction", "Row", "experiments_to_run", "reproduce", "run_experiment_seeds"]


@dataclass
class ExperimentRuns:
    """The runs of one experiment.

    Attributes
    ----------
    experiment : str
        The shipped scenario.
    seeds : tuple of int
        Its seeds, in run order.
    summaries : list of dict
        One ``summary.json`` per seed, the first seed's first.
    figures_dir : Path
        The first seed's run folder (with its figures).
    wall_time_s : float
        How long the runs took [s].
    """

    experiment: str
    seeds: tuple[int, ...]
    summaries: list[dict[str, Any]]
    figures_dir: Path
    wall_time_s: float

    @property
    def failed(self) -> list[str]:
        """The statuses of the runs that did not finish (failed or refused)."""
        return [str(s.get("status")) for s in self.summaries if s.get("status") in ("failed", "refused", None)]


@dataclass
class Row:
    """One line of the report's table.

    Attributes
    ----------
    value : ThesisValue
        The thesis' value.
    ours : list of float or None
        Ours in each run (None where a run has none).
    """

    value: ThesisValue
    ours: list[float | None]

    @property
    def known(self) -> list[float]:
        """Ours over the runs that have it."""
        return [v for v in self.ours if v is not None]

    @property
    def median(self) -> float | None:
        """The median of ours over the runs."""
        return statistics.median(self.known) if self.known else None

    @property
    def ratio(self) -> float | None:
        """Ours (median) over the thesis' number (None for a statement)."""
        t = self.value.thesis
        return None if isinstance(t, str) or self.median is None else self.median / t

    @property
    def verdict(self) -> str:
        """``ratio 1.02``, ``same`` or ``differs`` (a statement's check on each run), or ``no value``."""
        if not self.known:
            return "no value"
        if self.value.check is None:
            return f"ratio {self.ratio:.3g}"
        ok = [self.value.passes(v) for v in self.known]
        return "same" if all(ok) else f"differs ({ok.count(False)} of {len(ok)} runs)"


@dataclass
class Reproduction:
    """What :func:`reproduce` ran and found.

    Attributes
    ----------
    runs : list of ExperimentRuns
        Per experiment, in the data files' order.
    rows : list of Row
        Per thesis value.
    figures : list of ThesisFigure
        The figures of the experiments that ran.
    quick : bool
        Shortened runs.
    wall_time_s : float
        [s].
    versions : dict
        The library's and its dependencies' versions (the first run's record).
    """

    runs: list[ExperimentRuns]
    rows: list[Row]
    figures: list[ThesisFigure]
    quick: bool
    wall_time_s: float
    versions: dict[str, Any] = field(default_factory=dict)


def _summaries(out: Path, rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    found = []
    for r in sorted(rows, key=lambda r: r["index"]):
        path = out / r["id"] / "summary.json"
        found.append(json.loads(path.read_text()) if path.is_file() else {"status": r["status"], "seed": r["seed"]})
    return found


def run_experiment_seeds(
    name: str, out: Path, seeds: Sequence[int], quick: Sequence[str] | None, jobs: int | None
) -> ExperimentRuns:
    """Run the shipped scenario ``name`` with ``seeds`` into ``out/name`` (see the module's docstring).

    Parameters
    ----------
    name : str
        A shipped scenario.
    out : Path
        The report's folder.
    seeds : sequence of int
        The seeds, the first run here with its figures.
    quick : sequence of str, optional
        The overrides of a shortened run (None: the full run).
    jobs : int, optional
        Workers of the campaign.

    Returns
    -------
    ExperimentRuns
    """
    t0 = time.perf_counter()
    overrides = list(quick or [])
    loaded = load_scenario(name, overrides, seeds[0])
    base = out / name
    figures_dir = base / f"seed-{seeds[0]}"
    summaries = [run_to_dir(loaded, figures_dir, plotter=plot_result, trajectories=False).summary]
    if len(seeds) > 1:
        campaign = build_campaign(name, fixed=overrides, seeds=tuple(seeds[1:]))
        run = execute(campaign, base / "seeds", jobs=jobs, trajectories=False)
        summaries += _summaries(base / "seeds", run.rows)
    return ExperimentRuns(name, tuple(seeds), summaries, figures_dir, time.perf_counter() - t0)


def experiments_to_run(only: Sequence[str] = ()) -> list[str]:
    """The experiments that the thesis' data files name, in their order (only those of ``only``
    if given); raises :class:`InputError` naming ``--only`` for a name they do not have."""
    names = list(dict.fromkeys(v.experiment for v in load_thesis()[0]))
    for name in only:
        if name not in names:
            raise InputError("--only", f"no thesis values for {name!r}; the experiments are {names}")
    return [n for n in names if n in only] if only else names


def reproduce(
    out: Path, *, quick: bool = False, only: Sequence[str] = (), n_seeds: int = 4, jobs: int | None = None
) -> Reproduction:
    """Run the experiments of the thesis' data files and pair ours with the thesis' values.

    Parameters
    ----------
    out : Path
        Folder of the runs and the report.
    quick : bool
        Shortened runs, one seed each (the test suite's version).
    only : sequence of str
        Run only these experiments (names as the data files give them).
    n_seeds : int
        Seeds per experiment (the scenario's seed and the next ones); 1 with ``quick``.
    jobs : int, optional
        Workers of each campaign.

    Returns
    -------
    Reproduction

    Raises
    ------
    InputError
        ``--only`` naming an experiment that the data files do not have.
    """
    t0 = time.perf_counter()
    values, figures, quick_overrides = load_thesis()
    names = experiments_to_run(only)
    runs = []
    for name in names:
        loaded = load_scenario(name, [])
        seeds = tuple(range(loaded.scenario.seed, loaded.scenario.seed + (1 if quick else n_seeds)))
        short = quick_overrides.get(name, list(loaded.experiment.quick)) if quick else None
        runs.append(run_experiment_seeds(name, out, seeds, short, jobs))
    by_name = {r.experiment: r for r in runs}
    rows = [Row(v, [v.read(s) for s in by_name[v.experiment].summaries]) for v in values if v.experiment in by_name]
    versions = runs[0].summaries[0].get("versions", {}) if runs else {}
    figs = [f for f in figures if f.experiment in by_name]
    return Reproduction(runs, rows, figs, quick, time.perf_counter() - t0, versions)
