"""Running a campaign: every point as ``bilateral run`` in a worker, on joblib or a Dask cluster.

A run inside a worker is exactly ``bilateral run SCENARIO --set ... --seed S --no-plots``
into ``OUT/<run-id>/`` (:func:`~bilateral.experiments.driver.execute_task` calls the
same :func:`~bilateral.experiments.driver.run_to_dir`), so a campaign's run and a run
by hand give the same summary. A run that fails (exit 1) or is refused (exit 2) is a
row with its error; it never stops the campaign. ``resume`` skips runs whose
``summary.json`` exists. How dead workers are handled is said in :mod:`bilateral.parallel`.

Compiled caches. Numba kernels and tube designs are cached on disk; workers that
compile at once can race on those files, so the parent runs the first point
briefly (the experiment's quick overrides) before any worker starts, and on a
remote cluster each worker does the same once.
"""

from __future__ import annotations

import time
from pathlib import Path
from typing import Any, Protocol

from bilateral.campaigns.aggregate import CampaignRun, has_path, row_for, write_aggregate
from bilateral.campaigns.spec import Campaign
from bilateral.errors import ConfigError
from bilateral.experiments.driver import RunTask, execute_task, lost_result, warm_up
from bilateral.parallel import Backend, WorkerLost, default_jobs, run_parallel

__all__ = ["NullProgress", "Progress", "execute"]


class Progress(Protocol):
    """What the engine tells as it goes (the CLI shows a progress bar)."""

    def start(self, total: int, done: int) -> None:
        """The campaign starts: ``total`` runs, of which ``done`` are already finished (resume)."""
        ...

    def advance(self, row: dict[str, Any]) -> None:
        """One more run finished, with its aggregate ``row``."""
        ...

    def finish(self) -> None:
        """The campaign ended (finished or interrupted)."""
        ...


class NullProgress:
    """Shows nothing."""

    def start(self, total: int, done: int) -> None:
        """Ignore the start (``total`` and ``done`` runs)."""

    def advance(self, row: dict[str, Any]) -> None:
        """Ignore the finished run's ``row``."""

    def finish(self) -> None:
        """Ignore the end."""


def execute(
    campaign: Campaign,
    out_dir: Path,
    *,
    backend: Backend = "joblib",
    jobs: int | None = None,
    scheduler: str | None = None,
    resume: bool = False,
    trajectories: bool = True,
    progress: Progress | None = None,
) -> CampaignRun:
    """Run every point of ``campaign`` into ``out_dir`` and write the aggregate (``campaign.json``, ``.csv``).

    Ctrl-C stops the campaign: every finished run and the aggregate so far are kept
    (``interrupted`` is then True).

    Parameters
    ----------
    campaign : Campaign
        What to run.
    out_dir : Path
        The campaign's folder, created if missing.
    backend : {"joblib", "dask"}
        The engine (:func:`~bilateral.parallel.run_parallel`).
    jobs : int, optional
        Number of workers (default: all cores).
    scheduler : str, optional
        Address of a running Dask scheduler.
    resume : bool
        Skip the runs whose ``summary.json`` exists.
    trajectories : bool
        Each run saves its trajectories (``.npz``).
    progress : Progress, optional
        Told of each finished run.
    """
    progress = progress or NullProgress()
    points = campaign.points()
    by_id = {p.id: p for p in points}
    run = CampaignRun(campaign, out_dir, backend, jobs or default_jobs())
    t0 = time.perf_counter()
    tasks = {}
    for p in points:
        summary_path = out_dir / p.id / "summary.json"
        if resume and summary_path.is_file():
            run.rows.append(row_for(campaign, p, None, summary_path))
        else:
            tasks[p.id] = RunTask(p.id, campaign.scenario, p.overrides, p.seed, str(out_dir / p.id), trajectories)
    out_dir.mkdir(parents=True, exist_ok=True)
    progress.start(len(points), len(run.rows))
    checked = False
    try:
        todo = list(tasks.values())
        if todo:
            warm_up(todo[0])
        for job_id, res in run_parallel(
            execute_task,
            todo,
            backend=backend,
            jobs=jobs,
            scheduler=scheduler,
            warm=warm_up,
            on_workers=lambda n: setattr(run, "workers", n),
        ):
            if isinstance(res, WorkerLost):
                res = lost_result(tasks[job_id], res.message)
            row = row_for(campaign, by_id[job_id], res)
            run.rows.append(row)
            progress.advance(row)
            if not checked and row["exit_code"] == 0:  # the collected paths, on the first run that finished
                checked = True
                summary = res.get("summary") or {}  # a path that is there but null (no constraint) is no typo
                missing = [k for k in campaign.collect if not has_path(summary, k)]
                if missing:
                    raise ConfigError(
                        f"--collect {missing[0]}",
                        "the first finished run's summary has no such path; the campaign was stopped "
                        "(finished runs are kept)",
                    )
    except KeyboardInterrupt:
        run.interrupted = True
    finally:
        progress.finish()
        run.rows.sort(key=lambda r: r["index"])
        run.wall_time_s = time.perf_counter() - t0
        write_aggregate(run)
    return run
