"""The ``bilateral`` command.

Usage::

    bilateral scenarios
    bilateral run SCENARIO [--set a.b=v]... [--out DIR] [--seed N] [--no-plots] [--quiet]
                  [--realtime [--priority N] [--cpu N] [--overrun skip|late]] [--device ROLE=NAME]...
    bilateral sweep CAMPAIGN|SCENARIO [--grid k=v1,v2]... [--seeds A..B] [--jobs N]
                    [--backend joblib|dask] [--scheduler ADDR] [--resume] [--collect KEY]... [--out DIR]
    bilateral teleop SCENARIO [--role both|leader|follower] [--listen EP] [--connect EP] [--session ID]
                     [--user U --password P] [--tls-root-ca F --tls-cert F --tls-key F] [run's options]
    bilateral export RUN_DIR [--format mcap] [--out FILE]
    bilateral bench [NAME] [--json PATH]

Exit codes: 0 success; 2 bad input (unknown scenario or key, wrong type,
physically invalid value), with a one-line message naming the field; 1 failure
during a run, with the reason, after writing whatever was recorded.
"""

from __future__ import annotations

import importlib.util
import sys
from pathlib import Path
from typing import Any, cast

import click

from bilateral import __version__
from bilateral.cli.common import (
    RichReporter,
    _bad_input,
    device_option,
    headline,
    parse_devices,
    report_outcome,
    scenario_options,
    stamped,
    warn_earlier_run,
    writable_out,
)
from bilateral.cli.reproduce import reproduce
from bilateral.cli.sites import export, teleop
from bilateral.errors import InputError
from bilateral.jsonfile import write_json


@click.group()
@click.version_option(__version__, prog_name="bilateral")
def main() -> None:
    """Safe, transparent force-feedback teleoperation control."""


@main.command()
def scenarios() -> None:
    """List the shipped scenarios."""
    from bilateral.experiments import scenario_descriptions

    for name, desc in scenario_descriptions().items():
        click.echo(f"{name:24s} {desc}")


def _cell(value: Any) -> str | None:
    """A trial's value as a table cell: numbers, flags and short numeric vectors; None otherwise."""
    if isinstance(value, bool):
        return "yes" if value else "no"
    if isinstance(value, int | float):
        return f"{value:.4g}"
    if isinstance(value, list) and 0 < len(value) <= 6 and all(isinstance(v, int | float) for v in value):
        return ", ".join(f"{v:.3g}" for v in value)
    return None


def _trial_cells(trial: dict[str, Any]) -> dict[str, str]:
    """Every value of a trial that fits a cell, nested dictionaries flattened as ``key.sub``."""
    cells: dict[str, str] = {}
    for key, value in trial.items():
        items = value.items() if isinstance(value, dict) else [("", value)]
        for sub, v in items:
            cell = _cell(v)
            if cell is not None:
                cells[f"{key}.{sub}" if sub else key] = cell
    return cells


def print_trial_table(summary: dict, console: Any) -> None:
    """The tuning trials of a run: the transparency tuner's weights by name, any other tuner's
    trial values as they are recorded."""
    from rich.console import Console
    from rich.table import Table

    trials = summary.get("trials")
    if not trials:
        return
    table = Table(title="trials")
    if "phi" in trials[0]:
        for col in ("#", "phi1 (Q x)", "phi2 (Q xd)", "phi3 (Q f)", "phi4 (R f_l)", "phi5 (R f_f)", "beta", "metric"):
            table.add_column(col, justify="right")
        for t in trials:
            beta = "init" if t.get("beta") is None else f"{t['beta']:.2f}"
            table.add_row(str(t["index"]), *(f"{p:.4g}" for p in t["phi"]), beta, f"{t['metric']:.4g}")
        if "validation" in summary and "gp_minimizer" in summary:
            row = (f"{p:.4g}" for p in summary["gp_minimizer"]["phi"])
            table.add_row("val", *row, "-", f"{summary['validation']['metric']:.4g}")
    else:
        rows = [_trial_cells(t) for t in trials]
        columns = list(dict.fromkeys(k for r in rows for k in r))
        for col in columns:
            table.add_column("#" if col == "index" else col, justify="right", overflow="fold")
        for r in rows:
            table.add_row(*(r.get(col, "-") for col in columns))
    # as wide as the table needs, on the reporter's stream (a pipe's 80 columns would fold it)
    Console(file=console.file, width=max(160, console.width)).print(table)


@main.command()
@click.argument("scenario")
@scenario_options
@click.option("--realtime", is_flag=True, help="Pace the closed loops in real time at the control period.")
@click.option("--priority", type=int, default=80, show_default=True, help="SCHED_FIFO priority (0: normal).")
@click.option("--cpu", type=int, default=-1, help="Pin the loop to this CPU (-1: any).")
@click.option("--overrun", type=click.Choice(["skip", "late"]), default="skip", show_default=True)
@device_option
@click.option("--ros", "ros", is_flag=True, help="Publish the run on ROS 2 topics over Zenoh (rmw_zenoh's mapping).")
@click.option("--ros-domain", default=0, show_default=True, type=int, help="ROS_DOMAIN_ID.")
@click.option("--ros-namespace", default="/bilateral", show_default=True, help="The node's namespace.")
@click.option("--ros-router", default="tcp/localhost:7447", show_default=True, help="The Zenoh router (rmw_zenohd).")
@click.option("--ros-rate", default=100.0, show_default=True, type=float, help="Publication rate [Hz].")
@click.option("--ros-distro", default="jazzy", show_default=True, type=click.Choice(["jazzy", "humble"]))
@click.option(
    "--live",
    "live",
    default=None,
    metavar="foxglove[:PORT]",
    help="Stream the run to Foxglove as it happens (WebSocket on 127.0.0.1:8765 by default).",
)
@click.option(
    "--live-host",
    default="127.0.0.1",
    show_default=True,
    help="Where the live view listens; beyond localhost it is unauthenticated (anyone who reaches it sees the run).",
)
def run(
    scenario: str,
    overrides: tuple[str, ...],
    out_dir: Path | None,
    seed: int | None,
    no_plots: bool,
    quiet: bool,
    realtime: bool,
    priority: int,
    cpu: int,
    overrun: str,
    devices: tuple[str, ...],
    ros: bool,
    ros_domain: int,
    ros_namespace: str,
    ros_router: str,
    ros_rate: float,
    ros_distro: str,
    live: str | None,
    live_host: str,
) -> None:
    """Run SCENARIO (a shipped name or a TOML path)."""
    from bilateral.experiments import load_scenario, run_to_dir
    from bilateral.plotting import plot_result
    from bilateral.runtime import LoopSettings

    try:
        loaded = load_scenario(scenario, list(overrides), seed)
        pacing = LoopSettings(priority=priority, cpu=cpu, overrun=cast(Any, overrun)) if realtime else None
        if pacing is not None and not loaded.experiment.realtime:
            raise InputError("--realtime", f"experiment {loaded.experiment.name!r} has no real-time mode")
        on_devices = parse_devices(devices)
        if any(spec != "sim" for spec in on_devices.values()) and pacing is None:
            raise InputError("--device", "a device runs in real time: add --realtime")
        if out_dir is None:
            out_dir = stamped(loaded.scenario.name)
        writable_out(out_dir)
    except InputError as exc:
        _bad_input(exc)
    warn_earlier_run(out_dir)
    taps: list[Any] = []
    if ros:
        from bilateral.ros.settings import RosSettings
        from bilateral.ros.tap import RosTap

        try:
            ros_settings = RosSettings(domain_id=ros_domain, namespace=ros_namespace, router=ros_router,
                                       rate_hz=ros_rate, distro=ros_distro)  # fmt: skip
        except InputError as exc:
            _bad_input(exc)
        taps.append(RosTap(ros_settings))
    if live is not None:
        from bilateral.ros.live import LiveSettings, LiveView

        try:
            view = LiveView(LiveSettings.from_option(live, host=live_host)).start()  # a port in use: exit 2
        except InputError as exc:
            _bad_input(exc)
        click.echo(f"live view: {view.url}", err=True)
        taps.append(view)
    reporter = RichReporter(quiet)
    plotter = None if no_plots else plot_result
    try:
        outcome = run_to_dir(loaded, out_dir, reporter, plotter, realtime=pacing, devices=on_devices, taps=taps)
    finally:
        for tap in taps:
            tap.close()
    report_outcome(outcome, out_dir)
    if not quiet:
        print_trial_table(outcome.summary, reporter.console)
        reporter.console.print(headline(outcome.summary, loaded.experiment.collect))
        reporter.console.print(f"results written to {out_dir}")


# ---------------------------------------------------------------- campaigns
class CampaignProgress:
    """One progress bar over the runs, with the ETA and the count of failures."""

    def __init__(self, quiet: bool) -> None:
        from rich.console import Console

        self.quiet, self.console = quiet, Console(stderr=True)
        self._progress: Any = None
        self._task: Any = None
        self.failed = 0

    def start(self, total: int, done: int) -> None:
        if self.quiet:
            return
        from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn

        self._progress = Progress(
            TextColumn("{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("failed {task.fields[failed]}"),
            TimeRemainingColumn(),
            console=self.console,
        )
        self._progress.start()
        self._task = self._progress.add_task("runs", total=total, completed=done, failed=0)

    def advance(self, row: dict[str, Any]) -> None:
        self.failed += row["exit_code"] != 0
        if row["exit_code"] != 0:  # every refused or failed run says why, on the console
            kind = "refused" if row["exit_code"] == 2 else "failed"
            self.console.print(f"{kind}: run {row['id']} ({' '.join(row['overrides'])}): {row.get('error')}")
        if self._progress is not None:
            self._progress.update(self._task, advance=1, failed=self.failed)

    def finish(self) -> None:
        if self._progress is not None:
            self._progress.stop()
            self._progress = None


def _is_campaign_file(target: str) -> bool:
    import tomllib

    path = Path(target)
    if not (path.suffix == ".toml" and path.is_file()):
        return False
    try:
        return "campaign" in tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError:
        return False


@main.command()
@click.argument("target", metavar="CAMPAIGN|SCENARIO")
@click.option("--grid", "grids", multiple=True, metavar="KEY=V1,V2,...", help="Sweep a key over values.")
@click.option("--set", "overrides", multiple=True, metavar="KEY=VALUE", help="Fixed override of every run.")
@click.option("--seeds", default=None, help="Seeds, 'A..B' (inclusive) or 'a,b,c'.")
@click.option("--jobs", type=int, default=None, help="Workers (default: all cores).")
@click.option("--backend", type=click.Choice(["joblib", "dask"]), default="joblib")
@click.option("--scheduler", default=None, help="Address of a running Dask scheduler (with --backend dask).")
@click.option("--resume", is_flag=True, help="Skip runs whose summary.json exists.")
@click.option("--collect", "collect", multiple=True, metavar="KEY.PATH", help="Summary value to aggregate.")
@click.option("--out", "out_dir", type=click.Path(file_okay=False, path_type=Path), default=None)
@click.option("--no-trajectories", is_flag=True, help="Write summaries only.")
@click.option("--no-plots", is_flag=True, help="Skip the campaign figures.")
@click.option("--quiet", is_flag=True)
def sweep(
    target: str,
    grids: tuple[str, ...],
    overrides: tuple[str, ...],
    seeds: str | None,
    jobs: int | None,
    backend: str,
    scheduler: str | None,
    resume: bool,
    collect: tuple[str, ...],
    out_dir: Path | None,
    no_trajectories: bool,
    no_plots: bool,
    quiet: bool,
) -> None:
    """Run a campaign: SCENARIO (or a campaign file's) over overrides and seeds."""
    from bilateral.campaigns import build_campaign, execute, load_campaign, parse_grid_option, parse_seeds
    from bilateral.parallel import Backend

    try:
        seed_list = (
            None
            if seeds is None
            else parse_seeds(
                seeds if ".." in seeds else [int(v) if v.strip().isdigit() else v for v in seeds.split(",")], "--seeds"
            )
        )
        if _is_campaign_file(target):
            campaign = load_campaign(Path(target), seed_list, list(collect))
            if grids or overrides:
                raise InputError("--grid/--set", "give overrides in the campaign file, not on the command line")
        else:
            grid = dict(parse_grid_option(g) for g in grids)
            campaign = build_campaign(target, fixed=list(overrides), grid=grid, seeds=seed_list, collect=list(collect))
        if scheduler and backend != "dask":
            raise InputError("--scheduler", "goes with --backend dask")
        if out_dir is None:
            out_dir = stamped(f"sweep-{Path(campaign.scenario).stem}")
        progress = CampaignProgress(quiet)
        run = execute(
            campaign,
            out_dir,
            backend=cast(Backend, backend),
            jobs=jobs,
            scheduler=scheduler,
            resume=resume,
            trajectories=not no_trajectories,
            progress=progress,
        )
    except InputError as exc:
        _bad_input(exc)
    if not no_plots and run.rows:
        from bilateral.plotting.campaign import plot_campaign

        plot_campaign(run, out_dir)
    n_ok = sum(r["exit_code"] == 0 for r in run.rows)
    click.echo(
        f"{n_ok} of {len(run.rows)} runs ok, {len(run.rows) - n_ok} failed, "
        f"{run.wall_time_s:.1f} s on {run.workers} {backend} workers; aggregate in {out_dir}",
        err=True,
    )
    if run.interrupted:
        click.echo("interrupted: finished runs and the aggregate so far are kept (resume with --resume)", err=True)
        sys.exit(130)
    missing = [k for k in campaign.collect if run.rows and all(r["collected"].get(k) is None for r in run.rows)]
    if missing:
        _bad_input(InputError(f"--collect {missing[0]}", "no run's summary has a number or boolean at this path"))


# ---------------------------------------------------------------- benchmarks
def benchmark_dirs() -> list[Path]:
    here = Path(__file__).resolve()
    return [Path.cwd() / "benchmarks", here.parents[2] / "benchmarks"]


def find_benchmarks() -> dict[str, Path]:
    for d in benchmark_dirs():
        if d.is_dir():
            return {p.stem.removeprefix("bench_"): p for p in sorted(d.glob("bench_*.py"))}
    return {}


@main.command()
@click.argument("name", required=False)
@click.option(
    "--json",
    "json_path",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Where to write the JSON records (default runs/bench-<timestamp>.json).",
)
def bench(name: str | None, json_path: Path | None) -> None:
    """Run the performance benchmarks (all, or NAME), print a table and write JSON."""
    from rich.console import Console
    from rich.table import Table

    found = find_benchmarks()
    if not found:
        _bad_input(InputError("bench", "no benchmarks/ folder found (run from a source checkout)"))
    if name is not None and name not in found:
        _bad_input(InputError("bench", f"unknown benchmark {name!r}; available: {sorted(found)}"))
    records = []
    for bname in [name] if name else sorted(found):
        spec = importlib.util.spec_from_file_location(f"bilateral_bench_{bname}", found[bname])
        if spec is None or spec.loader is None:
            _bad_input(InputError("bench", f"cannot load {found[bname]}"))
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
        if name is None and getattr(module, "SLOW", False):
            click.echo(f"skipping {bname} (slow: run it by name, bilateral bench {bname})", err=True)
            continue
        records.append(module.run())
    table = Table(title="benchmarks (step time, us)")
    for col in ("benchmark", "variant", "median", "p99", "max", "ratio (baseline / this)"):
        table.add_column(col, justify="right")
    for r in records:
        if "step_time_us" not in r:  # a benchmark of quality, not of speed: its figures are in the JSON
            table.add_row(r["name"], "see JSON", "", "", "", "")
            continue
        st = r["step_time_us"]
        table.add_row(r["name"], "this", f"{st['median']:.2f}", f"{st['p99']:.2f}", f"{st['max']:.1f}", "")
        for bn, b in r.get("baselines", {}).items():
            table.add_row(
                "", bn, f"{b['median']:.2f}", f"{b['p99']:.2f}", f"{b['max']:.1f}", f"{r['ratio_to_baseline'][bn]:.3g}"
            )
    Console().print(table)
    for r in records:  # a benchmark's own table of results
        if "table" in r:
            own = Table(title=r["table"]["title"])
            for col in r["table"]["columns"]:
                own.add_column(col, justify="right")
            for row in r["table"]["rows"]:
                own.add_row(*row)
            Console(width=max(120, Console().width)).print(own)
    if json_path is None:
        json_path = stamped("bench", ".json")
    write_json(json_path, {"benchmarks": records})
    click.echo(f"written {json_path}")


main.add_command(teleop)
main.add_command(export)
main.add_command(reproduce)
