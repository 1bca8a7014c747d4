"""``bilateral reproduce``: every experiment the thesis reports, run and set beside its values."""

from __future__ import annotations

from pathlib import Path

import click

from bilateral.cli.common import _bad_input, stamped, writable_out
from bilateral.errors import ConfigError, InputError


@click.command()
@click.option("--quick", is_flag=True, help="Shortened runs, one seed each (a smoke check: not the thesis' numbers).")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None,
              help="Folder of the runs and the report (default: under runs/).")  # fmt: skip
@click.option("--only", multiple=True, metavar="NAME", help="Run only this experiment (repeatable).")
@click.option("--seeds", "n_seeds", type=click.IntRange(1, 100), default=4, show_default=True,
              help="Seeds per experiment (the scenario's seed and the next ones).")  # fmt: skip
@click.option("--jobs", type=click.IntRange(1, 512), default=None, help="Workers of each experiment's campaign.")
def reproduce(quick: bool, out_dir: Path | None, only: tuple[str, ...], n_seeds: int, jobs: int | None) -> None:
    """Run every experiment that the thesis reports and write OUT/report.md and report.html: per
    experiment, the thesis' value with its reference, ours, their ratio (or the check that a
    statement of the thesis asks for), and our figures beside the thesis' captions."""
    from bilateral.reproduce import reproduce as run_all
    from bilateral.reproduce import write_report
    from bilateral.reproduce.runner import experiments_to_run

    out = out_dir or stamped("reproduce")
    try:
        experiments_to_run(only)  # a bad --only before anything is written
        writable_out(out)
        rep = run_all(out, quick=quick, only=only, n_seeds=n_seeds, jobs=jobs)
    except (InputError, ConfigError) as exc:
        _bad_input(exc)
    paths = write_report(rep, out)
    failed = {r.experiment: r.failed for r in rep.runs if r.failed}
    for row in rep.rows:
        click.echo(f"{row.value.id:28s} {row.verdict}")
    click.echo(f"report: {paths['md']} and {paths['html']} ({rep.wall_time_s:.0f} s)")
    if failed:
        click.echo(f"runs that did not finish: {failed}", err=True)
        raise SystemExit(1)
