"""What the commands share: exit codes, the progress reporter, how a run's outcome is reported."""

from __future__ import annotations

import datetime as _dt
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NoReturn, TypeVar

import click

from bilateral.errors import InputError

EXIT_BAD_INPUT = 2
EXIT_RUN_FAILED = 1

F = TypeVar("F", bound=Callable[..., Any])


def scenario_options(command: F) -> F:
    """The options of a command that runs a scenario: ``--set``, ``--out``, ``--seed``,
    ``--no-plots``, ``--quiet``."""
    options = [
        click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE", help="Override a scenario key."),
        click.option(
            "--out",
            "out_dir",
            type=click.Path(file_okay=False, path_type=Path),
            default=None,
            help="Output folder (default: under runs/, named after the scenario and the time).",
        ),
        click.option("--seed", type=int, default=None, help="Root seed of every random choice."),
        click.option("--no-plots", is_flag=True, help="Skip the PNG figures."),
        click.option("--quiet", is_flag=True, help="No progress bar or tables."),
    ]
    for option in reversed(options):
        command = option(command)
    return command


def device_option(command: F) -> F:
    """``--device ROLE=NAME[:ARG]`` (repeatable): which robots run on devices."""
    return click.option(
        "--device",
        "devices",
        multiple=True,
        metavar="ROLE=NAME",
        help="Put the leader or follower on a device: sim (the scenario's simulated robot, the default), "
        "sim:device (the simulated robot as a wall-clock device), forcedimension[:INDEX], haply[:PORT], "
        "or a plugin's name (entry points of 'bilateral.devices').",
    )(command)


def parse_devices(values: tuple[str, ...]) -> dict[str, str]:
    """``{role: "NAME[:ARG]"}`` from the ``--device`` values, each checked (role, known name), a role
    given twice refused; raises :class:`~bilateral.errors.InputError` naming ``--device``."""
    from bilateral.runtime.devices import parse_device_spec

    out: dict[str, str] = {}
    for text in values:
        role, name, arg = parse_device_spec(text)
        if role in out:
            raise InputError("--device", f"the {role} is given twice ({out[role]!r} and {text!r})")
        out[role] = name if arg is None else f"{name}:{arg}"
    return out


def stamped(name: str, suffix: str = "") -> Path:
    """``runs/<name>-<timestamp><suffix>``: where a command writes when it is not told."""
    return Path("runs") / f"{name}-{_dt.datetime.now().strftime('%Y%m%d-%H%M%S')}{suffix}"


class RichReporter:
    """Progress bar over trials (to stderr), one line per finished trial."""

    def __init__(self, quiet: bool) -> None:
        from rich.console import Console

        self.quiet = quiet
        self.console = Console(stderr=True)
        self._progress: Any = None
        self._task: Any = None

    def start(self, total: int, description: str) -> None:
        if self.quiet:
            return
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

        # redrawn only when advanced: a refresh thread would disturb the step timings
        self._progress = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=self.console,
            transient=False,
            auto_refresh=False,
        )
        self._progress.start()
        self._task = self._progress.add_task(description, total=total)

    def advance(self, description: str | None = None, **info: Any) -> None:
        if self._progress is None:
            return
        if "metric" in info:
            sim = f", {info['simulated_time_s']:.1f} s simulated" if "simulated_time_s" in info else ""
            self._progress.console.print(f"  {description}: metric {info['metric']:.4g}{sim}")
        self._progress.update(self._task, advance=1, description=description or "")
        self._progress.refresh()

    def finish(self) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None


def _bad_input(exc: Exception | str) -> NoReturn:
    """Print the one-line message of bad input and exit with code 2."""
    click.echo(f"error: {exc}", err=True)
    sys.exit(EXIT_BAD_INPUT)


def writable_out(out_dir: Path) -> Path:
    """``out_dir``, created if needed; raises :class:`~bilateral.errors.InputError` naming ``--out``
    and the path when it cannot be created or written."""
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError("--out", f"{out_dir} cannot be created ({exc.strerror})") from None
    if not os.access(out_dir, os.W_OK | os.X_OK):
        raise InputError("--out", f"{out_dir} is not writable")
    return out_dir


def warn_earlier_run(out_dir: Path) -> None:
    """Say so when ``out_dir`` holds an earlier run: its files that the new run does not write
    again (figures of another set of options, ``run.mcap``) stay beside the new ones."""
    if (out_dir / "summary.json").is_file():
        click.echo(f"note: {out_dir} holds an earlier run; files this run does not write again stay there "
                   "(give a new --out to keep runs apart)", err=True)  # fmt: skip


def headline(summary: dict[str, Any], keys: Sequence[str]) -> str:
    """``status`` and the values at the dotted ``keys`` of ``summary`` (the experiment's headline
    figures, those a campaign collects), as one line; a key the summary lacks is left out."""
    parts = [f"status {summary.get('status')}"]
    for key in keys:
        node: Any = summary
        for part in key.split("."):
            if isinstance(node, dict) and part in node:
                node = node[part]
            elif isinstance(node, list) and part.isdigit() and int(part) < len(node):
                node = node[int(part)]
            else:
                node = None
                break
        if node is None:
            continue
        parts.append(f"{key} {node:.4g}" if isinstance(node, float) else f"{key} {node}")
    return ", ".join(parts)


def report_outcome(outcome: Any, out_dir: Path) -> None:
    """Exit 2 on bad input, 1 on a failed run (what was recorded is kept); say a status that is not ok."""
    summary = outcome.summary
    if outcome.exit_code == EXIT_BAD_INPUT:
        _bad_input(summary["error"])
    if outcome.exit_code != 0:
        click.echo(f"run failed: {summary['error']} (partial results in {out_dir})", err=True)
        sys.exit(EXIT_RUN_FAILED)
    if summary["status"] != "ok":
        said = "; ".join(f"{c}: {', '.join(map(str, d))}" for c, d in summary.get("conditions", {}).items())
        click.echo(f"status: {summary['status']} ({said})" if said else f"status: {summary['status']}", err=True)
