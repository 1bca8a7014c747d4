"""The one driver of every experiment: reporter, output folder, saving, partial results, timing, status.

An experiment's ``run(scenario, ctx)`` only runs its trials and writes its results
into ``ctx.summary``; the :class:`RunContext` it receives saves each trajectory as
soon as it is recorded, keeps what a failed closed loop had recorded, and
collects the named conditions that the run survived. :func:`run_experiment`
wraps any failure into an :class:`~bilateral.experiments.result.ExperimentFailure`
that carries everything recorded so far; :func:`run_to_dir` is ``bilateral run``
without the terminal: it writes ``summary.json`` (and, given a plotter, the
figures) and returns the exit code.

Status. ``summary["status"]`` is ``"ok"``, the first condition flagged with
:meth:`RunContext.flag` (``"energy_generated"`` before ``"degraded"``), ``"failed"``, or, for a
run stopped by a device, ``"device_fault"`` / ``"device_timeout"`` (``summary["device_fault"]``
names the device, ``error`` the field), or, for a two-site start that the link refused,
``"refused_authentication"``, ``"refused_certificate"``, ``"refused_session"`` or
``"refused_peer_absent"``; ``summary["conditions"]`` lists every flagged condition with its detail.

Devices. Given ``devices`` (``{"leader": "forcedimension:0"}``: a role and a device name of
:mod:`~bilateral.runtime.devices`; ``"sim"`` keeps the scenario's simulated robot), each closed
loop's plant becomes a :class:`~bilateral.teleoperation.system.DeviceSystem` with those robots on
their devices (opened at the first closed loop, given the safe command and closed when the run
ends; a later closed loop on another plant, a comparison run, stays simulated);
``summary["devices"]`` records each device's name, SDK and firmware.

Real time. Given :class:`~bilateral.runtime.loop.LoopSettings`, every closed loop of the run is
paced at its control period by one :class:`~bilateral.runtime.loop.Pacer` (only experiments
registered with ``realtime=True`` accept it); ``summary["loop"]`` holds what the pacer measured
and a run in which any period overran is flagged ``"deadlines_missed"``.
"""

from __future__ import annotations

import contextlib
import copy
import dataclasses
import hashlib
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

from bilateral.errors import BilateralError, InputError
from bilateral.experiments.config import LoadedScenario, load_scenario, scenario_header
from bilateral.experiments.registry import Experiment
from bilateral.experiments.result import ExperimentFailure, ExperimentResult, NullReporter, Reporter
from bilateral.jsonfile import write_json
from bilateral.runtime.linksettings import LinkRefused
from bilateral.runtime.loop import LoopSettings, Pacer
from bilateral.sim.simulator import Controller, Recorder, System, Trajectory, run_closed_loop
from bilateral.teleoperation.interfaces import DeviceFault
from bilateral.teleoperation.system import on_devices

CONDITION_ORDER = ("energy_generated", "no_feasible_design", "degraded", "messages_refused", "deadlines_missed")
"""Named conditions a run can survive, most serious first (the status shows the first present)."""

Plotter = Callable[[ExperimentResult, Path], list[Path]]


class Tap(Protocol):
    """What watches a run as it happens (a live view, a ROS 2 bridge): told each closed loop's
    name and statistics, then given every recorded period's values without blocking the loop."""

    def begin(self, name: str, loop: Any) -> None:
        """A closed loop called ``name`` starts (``loop``: its LoopStats when paced, else None)."""
        ...

    def push(self, t: float, values: Mapping[str, object]) -> None:
        """One period's recorded ``values`` at time ``t`` [s]; returns at once."""
        ...


class RunContext:
    """What an experiment's ``run`` works with.

    Attributes
    ----------
    scenario : the resolved scenario
    out_dir : Path or None
        Where trajectories are written as they are recorded (None: kept in memory only).
    reporter : Reporter
    summary : dict
        Starts with the scenario header (resolved scenario, seed, library version);
        the experiment adds its results.
    trajectories : dict of Trajectory
        Kept in memory for the figures.
    extras : dict
        Other data the figures need.
    """

    def __init__(
        self,
        experiment: Experiment,
        scenario: Any,
        out_dir: Path | None,
        reporter: Reporter,
        save_trajectories: bool = True,
        realtime: LoopSettings | None = None,
        devices: Mapping[str, str] | None = None,
        taps: Sequence[Tap] = (),
    ) -> None:
        self.experiment = experiment
        self.taps = tuple(taps)
        self.devices = {r: spec for r, spec in (devices or {}).items() if spec != "sim"}
        self.scenario = scenario
        self.out_dir = out_dir
        self.save_trajectories = save_trajectories
        self.reporter = reporter
        self.summary: dict[str, Any] = scenario_header(scenario)
        self.trajectories: dict[str, Trajectory] = {}
        self.extras: dict[str, Any] = {}
        self.conditions: dict[str, list[str]] = {}
        self.realtime = realtime
        self.pacer: Pacer | None = None
        self._resources = contextlib.ExitStack()
        self._on_devices: Any = None
        if devices:
            self.summary["devices"] = {r: {"spec": spec} for r, spec in devices.items()}

    def _pacer_for(self, system: System) -> Pacer | None:
        """The run's pacer (made, and its real-time options applied, on the first closed loop)."""
        if self.realtime is None:
            return None
        if self.pacer is None:
            self.pacer = self._resources.enter_context(Pacer(replace(self.realtime, period=system.Ts)))
        elif abs(self.pacer.settings.period - system.Ts) > 1e-12:
            raise InputError("--realtime", "every closed loop of a real-time run must share one control period")
        return self.pacer

    def close(self) -> None:
        """Undo the real-time options; put the loop's figures in the summary."""
        self._resources.close()
        if self.pacer is not None:
            loop = self.pacer.stats.summary()
            self.summary["loop"] = loop
            if loop["n_overruns"]:
                self.flag(
                    "deadlines_missed",
                    f"{loop['n_overruns']} of {loop['n_periods']} periods overran "
                    f"(longest run {loop['max_consecutive_overruns']}, {loop['n_skipped_periods']} skipped)",
                )

    def record(self, name: str, traj: Trajectory, keep: bool = True) -> Trajectory:
        """Save ``name.npz`` at once (nothing is lost if a later trial fails); keep it for the figures."""
        if self.out_dir is not None and self.save_trajectories:
            self.out_dir.mkdir(parents=True, exist_ok=True)
            traj.save_npz(self.out_dir / f"{name}.npz")
        if keep:
            self.trajectories[name] = traj
        return traj

    def closed_loop(
        self,
        name: str,
        system: System,
        controller: Controller,
        n_steps: int,
        recorder: Recorder | None = None,
        on_step: Callable[[int], None] | None = None,
        phase_ns: int | None = None,
    ) -> Recorder:
        """:func:`~bilateral.sim.simulator.run_closed_loop`; whatever raises inside it (a library
        error, a bug, Ctrl-C) first saves what was recorded as ``name``; a library error then ends
        the run (exit 1), anything else propagates. ``phase_ns``: see ``run_closed_loop``."""
        rec = recorder if recorder is not None else Recorder(n_steps)
        if self.realtime is not None:
            warm_up_loop(system, controller)
        system = self._with_devices(system)  # a device refused is bad input (exit 2), not a failure
        pacer = self._pacer_for(system)
        for tap in self.taps:  # live views and bridges learn the loop's name and its statistics
            tap.begin(name, pacer.stats if pacer is not None else None)
        on_sample = self._on_sample if self.taps else None
        try:
            return run_closed_loop(system, controller, n_steps, rec, on_step, pacer, phase_ns, on_sample)
        except BaseException as exc:  # whatever ends the loop, what it recorded is kept
            self.record(name, rec.trajectory())
            if isinstance(exc, DeviceFault):  # the status names the condition, the error the device
                self.summary["device_fault"] = {"status": exc.status, "device": exc.device}
            if isinstance(exc, BilateralError):
                raise ExperimentFailure(f"{name}: {exc}") from exc
            raise

    def _on_sample(self, values: Mapping[str, object]) -> None:
        t = float(values["t"])  # type: ignore[arg-type]
        for tap in self.taps:
            tap.push(t, values)

    def _with_devices(self, system: Any) -> Any:
        """``system`` with the run's devices in place of its robots: the devices are opened at the
        first closed loop and serve every later loop on the same plant; a loop on another plant (a
        comparison run, such as ch4's unfiltered one) stays simulated. Without devices: ``system``."""
        if not self.devices:
            return system
        if self._on_devices is None:
            self._on_devices = on_devices(system, self.devices, self.scenario.device_timeout)
            self._resources.callback(self._on_devices.close)
            for role, info in self._on_devices.info().items():
                self.summary["devices"][role].update(info)
        if self._on_devices.system is not system:
            return system
        self._on_devices.new_loop()  # each closed loop paces on its own schedule
        return self._on_devices

    def flag(self, condition: str, detail: str) -> None:
        """Mark a named condition the run survived but must not hide (``"degraded"``, ``"energy_generated"``)."""
        if condition not in CONDITION_ORDER:
            raise ValueError(f"unknown condition {condition!r}; expected one of {CONDITION_ORDER}")
        self.conditions.setdefault(condition, []).append(detail)

    def status(self) -> str:
        return next((c for c in CONDITION_ORDER if c in self.conditions), "ok")

    def result(self) -> ExperimentResult:
        return ExperimentResult(self.experiment.name, self.summary, self.trajectories, self.extras)


def warm_up_loop(system: System, controller: Controller) -> None:
    """Run one period on copies of ``controller`` and ``system`` (observe, step, advance), so that
    compiled kernels are loaded before a paced loop's first period (a first period of ~100 ms would
    overrun, and the plant would run several periods under the first command); the originals,
    their random streams included, are left as they were. Nothing happens for objects that cannot
    be copied."""
    try:
        twin_system, twin = copy.deepcopy(system), copy.deepcopy(controller)
    except Exception:  # noqa: BLE001 - a device handle or a solver that cannot be copied
        return
    twin_system.advance(twin.step(twin_system.observe()))


def run_experiment(
    loaded: LoadedScenario,
    out_dir: Path | None = None,
    reporter: Reporter | None = None,
    trajectories: bool = True,
    realtime: LoopSettings | None = None,
    devices: Mapping[str, str] | None = None,
    taps: Sequence[Tap] = (),
) -> ExperimentResult:
    """Run a loaded scenario; raise :class:`ExperimentFailure` (with what was recorded) if it fails.

    ``trajectories=False`` keeps the trajectories in memory only (no ``.npz`` in ``out_dir``).
    ``realtime`` paces the run's closed loops (the period is each loop's control period);
    ``devices`` puts robots on devices (see the module's docstring; only with ``realtime``);
    ``taps`` watch the run as it happens (:class:`Tap`: a live view, a ROS 2 bridge).
    """
    if devices and any(s != "sim" for s in devices.values()) and realtime is None:
        raise InputError("--device", "a device runs in real time: add --realtime")
    if realtime is not None and not loaded.experiment.realtime:
        raise InputError(
            "--realtime", f"experiment {loaded.experiment.name!r} has no real-time mode (it runs offline only)"
        )
    ctx = RunContext(
        loaded.experiment, loaded.scenario, out_dir, reporter or NullReporter(), trajectories, realtime, devices, taps
    )
    wall0 = time.perf_counter()
    try:
        try:
            loaded.experiment.run(loaded.scenario, ctx)
        finally:
            ctx.close()
    except Exception as exc:
        exit_code = 1
        if isinstance(exc, ExperimentFailure):
            message, exit_code = str(exc), exc.exit_code
        elif isinstance(exc, InputError):
            message, exit_code = str(exc), 2
            if isinstance(exc, LinkRefused):  # a start the other site refused, or that found no peer
                ctx.summary["link_refused"] = {"cause": exc.cause}
        else:
            message = f"{type(exc).__name__}: {exc}"
        status = ctx.summary.get("device_fault", {}).get("status", "failed")
        if "link_refused" in ctx.summary:
            status = f"refused_{ctx.summary['link_refused']['cause']}"
        ctx.summary.update(status=status, error=message, wall_time_s=time.perf_counter() - wall0)
        raise ExperimentFailure(message, ctx.result(), exit_code) from exc
    finally:
        ctx.reporter.finish()
    ctx.summary["status"] = ctx.status()
    if ctx.conditions:
        ctx.summary["conditions"] = ctx.conditions
    ctx.summary["wall_time_s"] = time.perf_counter() - wall0
    return ctx.result()


@dataclass(frozen=True)
class RunOutcome:
    """What :func:`run_to_dir` did: the exit code (0 ok, 1 failed, 2 bad input), the summary
    written, and the result (None if the run failed)."""

    exit_code: int
    summary: dict[str, Any]
    result: ExperimentResult | None


def run_to_dir(
    loaded: LoadedScenario,
    out_dir: Path,
    reporter: Reporter | None = None,
    plotter: Plotter | None = None,
    trajectories: bool = True,
    realtime: LoopSettings | None = None,
    devices: Mapping[str, str] | None = None,
    taps: Sequence[Tap] = (),
) -> RunOutcome:
    """``bilateral run``: run ``loaded`` into ``out_dir`` and write ``summary.json`` whatever happens."""
    out_dir.mkdir(parents=True, exist_ok=True)
    try:
        result = run_experiment(loaded, out_dir, reporter, trajectories, realtime, devices, taps)
    except ExperimentFailure as exc:
        summary = dict(exc.result.summary if exc.result else {}, error=str(exc), source=loaded.source)
        summary.setdefault("status", "failed")
        if taps:
            summary["watchers"] = close_taps(taps)
        write_json(out_dir / "summary.json", summary)
        return RunOutcome(exc.exit_code, summary, None)
    summary = dict(result.summary, source=loaded.source)
    if taps:
        summary["watchers"] = close_taps(taps)
    summary["figures"] = [p.name for p in plotter(result, out_dir)] if plotter is not None else []
    write_json(out_dir / "summary.json", summary)
    return RunOutcome(0, summary, result)


def close_taps(taps: Sequence[Tap]) -> dict[str, Any]:
    """Close each tap that can be closed (it sends what it still holds; closing again is a no-op)
    and return what each did (its ``stats()``: published, dropped, refused), by its ``watcher``
    name (``ros``, ``live``), for ``summary.json``'s ``watchers``."""
    out: dict[str, Any] = {}
    for tap in taps:
        close, stats = getattr(tap, "close", None), getattr(tap, "stats", None)
        if callable(close):
            close()
        if callable(stats):
            got = stats()
            got = dataclasses.asdict(got) if dataclasses.is_dataclass(got) and not isinstance(got, type) else got
            out[str(getattr(tap, "watcher", type(tap).__name__))] = got
    return out


# ---------------------------------------------------------------- runs in a worker
STATUS_REFUSED = "refused"


def run_id(scenario_text: str, overrides: Sequence[str], seed: int) -> str:
    """Short hash of a run: its scenario file's text, its overrides and its seed (the same point always
    gets the same id, so it lands in the same folder)."""
    h = hashlib.sha256(scenario_text.encode())
    h.update("\n".join(overrides).encode())
    h.update(f"\nseed={seed}".encode())
    return h.hexdigest()[:12]


@dataclass(frozen=True)
class RunTask:
    """One run as a worker process or machine gets it (plain values: it crosses process boundaries).

    ``scenario`` is a shipped name or a path, ``overrides`` the ``key=value`` texts of ``--set``.
    """

    id: str
    scenario: str
    overrides: tuple[str, ...]
    seed: int
    out_dir: str
    trajectories: bool = True


def execute_task(task: RunTask) -> dict[str, Any]:
    """One run, exactly as ``bilateral run --no-plots`` does it, into ``task.out_dir``.

    Returns ``{"id", "exit_code", "summary", "wall_time_s"}``. A run whose overrides are
    refused (exit 2) gets a ``summary.json`` too, with ``status: "refused"``, so that it
    counts as done when a campaign resumes.
    """
    t0 = time.perf_counter()
    out = Path(task.out_dir)
    try:
        loaded = load_scenario(task.scenario, list(task.overrides), task.seed)
    except InputError as exc:
        summary: dict[str, Any] = {"status": STATUS_REFUSED, "error": str(exc), "seed": task.seed}
        write_json(out / "summary.json", summary)
        return {"id": task.id, "exit_code": 2, "summary": summary, "wall_time_s": time.perf_counter() - t0}
    outcome = run_to_dir(loaded, out, trajectories=task.trajectories)
    return {
        "id": task.id,
        "exit_code": outcome.exit_code,
        "summary": outcome.summary,
        "wall_time_s": time.perf_counter() - t0,
    }


def lost_result(task: RunTask, message: str) -> dict[str, Any]:
    """What :func:`execute_task` would have returned for a run whose worker died."""
    return {"id": task.id, "exit_code": 1, "summary": {"status": "failed", "error": message}, "wall_time_s": None}


def warm_up(task: RunTask) -> None:
    """Run ``task``'s point briefly (its experiment's quick overrides, in memory) so that compiled caches
    (numba kernels, tube designs) are on disk before many workers need them at once."""
    try:
        loaded = load_scenario(task.scenario, list(task.overrides), task.seed)
        run_experiment(load_scenario(task.scenario, [*task.overrides, *loaded.experiment.quick], task.seed))
    except Exception:  # noqa: BLE001 - a point that cannot run is reported by the run itself
        pass
