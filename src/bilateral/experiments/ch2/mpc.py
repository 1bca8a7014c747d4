"""Chapter 2 experiments: transparency MPC (2.16)-(2.22) and its BO auto-tuning (section 2.3).

Two experiments share one scenario schema:

* ``ch2-autotune`` runs the trial protocol of section 2.3.1: ``n_trials`` trials,
  each ``trial_duration`` seconds scored by (2.27), weights proposed by the
  GP-UCB tuner (2.23)-(2.26) within the bounds (2.28); then the minimiser of the
  GP posterior mean is validated in a final run.
* ``ch2-mpc`` runs one closed loop with the weights given in the file.

Between trials the loop either keeps running for ``transient`` seconds with the
new weights, unscored (the thesis' hardware protocol), or is reset to rest.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path
from typing import Any, ClassVar, Literal

import numpy as np
import scipy.stats

from bilateral.control.transparency import (
    MixedConstraints,
    MPCSettings,
    TransparencyMPC,
    environment_force_limit,
    follower_position_limit,
    follower_velocity_limit,
    input_box,
)
from bilateral.errors import ConfigError
from bilateral.experiments.ch2.plant import PARAM_NAMES, TruthSection, build_truth, true_parameters
from bilateral.experiments.ch2.tuning import TuningSection
from bilateral.experiments.config import ScenarioBase
from bilateral.experiments.driver import RunContext
from bilateral.experiments.result import NullReporter, timing_summary
from bilateral.learning.bo import BayesianOptimizer
from bilateral.models.teleop1dof import LinearTeleopModel, TeleopParams
from bilateral.sim.metrics import moving_window_metric, transparency_metric
from bilateral.sim.simulator import Recorder, Trajectory
from bilateral.sim.teleop import TeleopSystem1DoF
from bilateral.validation import check_integer_multiple, check_positive
from bilateral.world.operator import CsvForceProfile, FilteredStepForce, ForceProfile, SinusoidalLikeForce

# ====================================================================== schema
TABLE_2_1 = {"m_l": 0.00092, "b_l": 0.0032, "m_f": 0.00092, "b_f": 0.0032, "k_e": 0.7, "b_e": 0.0}
"""Identified parameters of table 2.1, joint-space units (kg m^2, Nm s/rad, Nm/rad)."""


@dataclass(frozen=True)
class OperatorSection:
    """Human force on the leader: ``profile`` is ``"sinusoidal"``, ``"step"`` or ``"csv"``."""

    FIELD_ALIASES: ClassVar[dict[str, str]] = {"times": "step_times", "levels": "step_levels"}

    profile: Literal["sinusoidal", "step", "csv"] = "sinusoidal"
    amplitude: float = 0.15
    freq_min: float = 1.0
    freq_max: float = 2.0
    amplitude_variability: float = 0.1
    harmonic_ratio: float = 0.3
    n_harmonics: int = 1
    ramp: float = 0.25
    step_times: tuple[float, ...] = (0.1,)
    step_levels: tuple[float, ...] = (0.1,)
    tau: float = 0.05
    path: str = ""

    def build(self) -> ForceProfile:
        if self.profile == "sinusoidal":
            return SinusoidalLikeForce(
                self.amplitude,
                self.freq_min,
                self.freq_max,
                self.amplitude_variability,
                self.harmonic_ratio,
                self.n_harmonics,
                self.ramp,
            )
        if self.profile == "step":
            return FilteredStepForce(self.step_times, self.step_levels, self.tau)
        return CsvForceProfile(_find_data_file(self.path))

    def __post_init__(self) -> None:
        self.build()  # validates every field of the chosen profile


def _find_data_file(path: str) -> str:
    if not path:
        raise ConfigError("operator.path", "a csv profile needs a path")
    p = Path(path)
    if p.is_file():
        return str(p)
    packaged = resources.files("bilateral") / "data" / path
    if packaged.is_file():
        return str(packaged)
    raise ConfigError("operator.path", f"file not found: {path}")


@dataclass(frozen=True)
class MPCSection(MPCSettings):
    """The controller's :class:`~bilateral.control.transparency.mpc.MPCSettings` (horizon, solver, soft
    constraints) plus its period, discretisation, constraints (2.14)-(2.15) and weights (2.13)."""

    Ts: float = 0.002
    discretization: Literal["zoh", "euler"] = "zoh"
    u_max: float = 0.33
    x_f_max: float = math.inf
    v_f_max: float = math.inf
    f_e_max: float = math.inf
    Q: tuple[float, float, float] = (1000.0, 1.0, 1000.0)
    R: tuple[float, float] = (10.0, 10.0)
    P: tuple[float, float, float] = (0.0, 0.0, 0.0)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_positive("mpc.Ts", self.Ts)
        for n in ("u_max", "x_f_max", "v_f_max", "f_e_max"):
            if not getattr(self, n) > 0:
                raise ConfigError(f"mpc.{n}", f"must be > 0 (inf: no limit), got {getattr(self, n)}")
        for n, definite in (("Q", False), ("R", True), ("P", False)):
            for i, v in enumerate(getattr(self, n)):
                if not math.isfinite(v) or v < 0 or (definite and v <= 0):
                    bound = "> 0" if definite else ">= 0"
                    raise ConfigError(f"mpc.{n}[{i}]", f"must be finite and {bound}, got {v}")


@dataclass(frozen=True)
class RunSection:
    """A single closed-loop run (``ch2-mpc``): ``transient`` unscored, then ``duration`` scored [s]."""

    duration: float = 6.0
    transient: float = 1.5

    def __post_init__(self) -> None:
        check_positive("run.duration", self.duration)
        check_positive("run.transient", self.transient, allow_zero=True)


@dataclass(frozen=True)
class Ch2Scenario(ScenarioBase):
    """Scenario of the chapter-2 experiments."""

    plant: TeleopParams = field(default_factory=lambda: TeleopParams(**TABLE_2_1))
    truth: TruthSection = field(default_factory=TruthSection)
    operator: OperatorSection = field(default_factory=OperatorSection)
    mpc: MPCSection = field(default_factory=MPCSection)
    tuning: TuningSection = field(default_factory=TuningSection)
    run: RunSection = field(default_factory=RunSection)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_integer_multiple("truth.dt", self.mpc.Ts, self.truth.dt)


# ====================================================================== builders
@dataclass
class Ch2Setup:
    """Everything one run needs, built from a scenario and its seed."""

    scenario: Ch2Scenario
    model: LinearTeleopModel
    true_params: TeleopParams
    system: TeleopSystem1DoF
    controller: TransparencyMPC
    operator: ForceProfile
    rng_operator: np.random.Generator
    rng_bo: np.random.Generator


def build_constraints(mpc: MPCSection, params: TeleopParams) -> MixedConstraints:
    """Input box plus the optional follower position, velocity and environment-force limits."""
    cons = input_box(mpc.u_max)
    if math.isfinite(mpc.x_f_max):
        cons = cons + follower_position_limit(mpc.x_f_max, -mpc.x_f_max)
    if math.isfinite(mpc.v_f_max):
        cons = cons + follower_velocity_limit(mpc.v_f_max)
    if math.isfinite(mpc.f_e_max):
        cons = cons + environment_force_limit(mpc.f_e_max, params.k_e, params.b_e)
    return cons


def build(sc: Ch2Scenario) -> Ch2Setup:
    """Build model, truth, controller and random streams; every random choice comes from ``sc.seed``."""
    ss = np.random.SeedSequence(sc.seed)
    rng_truth, rng_sensor, rng_operator, rng_bo = (np.random.default_rng(s) for s in ss.spawn(4))
    nominal = sc.plant
    model = LinearTeleopModel.from_params(nominal, sc.mpc.Ts, sc.mpc.discretization)
    true_params = true_parameters(sc.truth, nominal, rng_truth)
    system = build_truth(sc.truth, true_params, sc.mpc.Ts, rng_sensor)
    controller = TransparencyMPC(
        model, sc.mpc.Q, sc.mpc.R, sc.mpc.P, constraints=build_constraints(sc.mpc, nominal), settings=sc.mpc
    )
    return Ch2Setup(sc, model, true_params, system, controller, sc.operator.build(), rng_operator, rng_bo)


# ====================================================================== trials
def performance_signals(traj: Trajectory) -> np.ndarray:
    """Measured performance vector ``z (T, 3)`` (2.11): the controller's measurements and commands."""
    obs, u = traj["obs"], traj["u"]
    return np.column_stack([obs[:, 0] - obs[:, 2], obs[:, 1] - obs[:, 3], -u[:, 0] + traj["f_e_meas"]])


@dataclass(frozen=True)
class TrialResult:
    """One scored trial (``aborted``: switched to the safe weights part-way, scored as failed)."""

    phi: np.ndarray
    metric: float
    trajectory: Trajectory
    n_scored: int
    n_fallback: int
    wall_time_s: float
    aborted: bool = False


ABORT_CHECK_S = 0.1  # how often [s] a trial's running metric is checked against tuning.abort_metric


def run_trial(
    ctx: RunContext,
    setup: Ch2Setup,
    phi: np.ndarray,
    duration: float,
    transient: float,
    *,
    name: str,
    P: np.ndarray | None = None,
    safe_phi: np.ndarray | None = None,
) -> TrialResult:
    """Apply weights ``phi`` (2.23), run ``transient`` seconds unscored (or reset), then score
    ``duration`` seconds by (2.27); the trajectory is recorded in ``ctx`` as ``name``.

    ``P`` is the terminal weight, 0 by default as in (2.23). With ``safe_phi`` and a finite
    ``tuning.abort_metric``, the running metric of the scored part is checked every
    :data:`ABORT_CHECK_S`; once it crosses the threshold the controller switches to ``safe_phi``
    for the rest of the trial, and the trial is scored at the metric cap.
    """
    sc = setup.scenario
    tun = sc.tuning
    Ts = sc.mpc.Ts
    ctrl, system = setup.controller, setup.system
    P = np.zeros(3) if P is None else P
    ctrl.set_weights(phi[:3], phi[3:], P)
    if tun.between_trials == "reset":
        system.reset(t=system.t)
    n_transient = transient_steps(sc, transient)
    n_scored = int(round(duration / Ts))
    system.set_operator(setup.operator.draw(setup.rng_operator))
    t0 = time.perf_counter()
    rec = Recorder(n_transient + n_scored)
    watch = safe_phi is not None and math.isfinite(tun.abort_metric)
    chunk = max(1, int(round(ABORT_CHECK_S / Ts))) if watch else n_scored
    aborted = False
    if n_transient:
        ctx.closed_loop(name, system, ctrl, n_transient, rec)
    done = 0
    while done < n_scored:
        k = min(chunk, n_scored - done)
        ctx.closed_loop(name, system, ctrl, k, rec)
        done += k
        if watch and not aborted and done < n_scored:
            so_far = rec.trajectory().window(n_transient)
            if transparency_metric(performance_signals(so_far), tun.W_M, math.inf) > tun.abort_metric:
                aborted = True
                ctrl.set_weights(safe_phi[:3], safe_phi[3:], P)  # type: ignore[index]
    traj = ctx.record(name, rec.trajectory({"phi": phi.tolist(), "n_transient": n_transient, "aborted": aborted}))
    scored = traj.window(n_transient)
    metric = tun.metric_cap if aborted else scored_metric(tun, scored)
    return TrialResult(phi, metric, traj, n_scored, int(np.sum(traj["fallback"])), time.perf_counter() - t0, aborted)


def transient_steps(sc: Ch2Scenario, transient: float) -> int:
    """Unscored periods before a trial's scored part: none when each trial starts from rest."""
    return 0 if sc.tuning.between_trials == "reset" else int(round(transient / sc.mpc.Ts))


def scored_metric(tun: TuningSection, scored: Trajectory) -> float:
    """The metric (2.27) of the scored part of a trial, capped."""
    return transparency_metric(performance_signals(scored), tun.W_M, tun.metric_cap)


def report_run(ctx: RunContext, sc: Ch2Scenario, phi: np.ndarray, metric: float, traj: Trajectory) -> None:
    """The summary and the moving-window metric of one closed-loop run (``ch2-mpc``)."""
    ctx.extras["moving_window_metric"] = moving_window(sc, traj)
    ctx.summary.update({"phi": phi.tolist(), "metric": metric, **closed_loop_statistics([traj], sc.mpc.u_max)})


def _input_violation(trajs: list[Trajectory], u_max: float) -> float:
    """Largest ``|u_i| - u_max`` over every recorded command (negative: bound respected)."""
    return float(max(np.max(np.abs(t["u"])) for t in trajs) - u_max)


def closed_loop_statistics(trajs: list[Trajectory], u_max: float) -> dict[str, Any]:
    steps = np.concatenate([t["step_time_us"] for t in trajs])
    return {
        "max_input_violation": _input_violation(trajs, u_max),
        "step_time_us": timing_summary(steps),
        "n_solver_failures": int(sum(np.sum(~t["ok"]) for t in trajs)),
        "n_fallback": int(sum(np.sum(t["fallback"]) for t in trajs)),
        "n_steps": int(steps.size),
    }


def moving_window(sc: Ch2Scenario, traj: Trajectory) -> np.ndarray:
    """Moving-window metric (figure 2.6(d)) over the scored part of ``traj``."""
    scored = traj.window(int(traj.meta["n_transient"]))
    window = int(round(sc.tuning.moving_window / sc.mpc.Ts))
    return moving_window_metric(performance_signals(scored), window, sc.tuning.W_M, sc.tuning.metric_cap)


def _start(sc: Ch2Scenario, ctx: RunContext) -> Ch2Setup:
    setup = build(sc)
    setup.system.reset()
    ctx.summary["true_params"] = {n: getattr(setup.true_params, n) for n in PARAM_NAMES}
    return setup


# ====================================================================== experiments
def run_autotune(sc: Ch2Scenario, ctx: RunContext) -> None:
    """Auto-tune the MPC weights by GP-UCB over ``n_trials`` trials, then validate (section 2.3)."""
    setup = _start(sc, ctx)
    tun = sc.tuning
    bo = BayesianOptimizer(tun.space(), tun, setup.rng_bo)
    if tun.transfer == "model":
        ctx.summary["prior"] = transfer_prior(ctx, sc, bo)
    wall0 = time.perf_counter()
    trials: list[dict[str, Any]] = []
    ctx.summary.update({"search_space": tun.describe_space(), "trials": trials})
    ctx.reporter.start(tun.n_trials + tun.validation_draws, "tuning")
    for i in range(tun.n_trials):
        x = bo.ask()
        phi = tun.weights(x)
        safe = tun.weights(bo.best_observed().phi) if bo.observations else None
        res = run_trial(ctx, setup, phi, tun.trial_duration, tun.transient, name=f"trial_{i:02d}", safe_phi=safe)
        capped = res.metric >= tun.metric_cap
        obs = bo.tell(x, res.metric, failed=res.aborted or capped)
        trials.append(
            {"index": i, "phi": phi.tolist(), "x": np.asarray(x).tolist(), "metric": res.metric,
             "capped": capped and not res.aborted, "aborted": res.aborted, "beta": obs.beta,
             "initial": i < tun.n_initial, "wall_time_s": time.perf_counter() - wall0,
             "n_fallback": res.n_fallback, "simulated_time_s": setup.system.t}
        )  # fmt: skip
        ctx.reporter.advance(f"trial {i + 1}/{tun.n_trials}", **trials[-1])
    x_ans, predicted, post = bo.answer()
    phi_gp = tun.weights(x_ans)
    vals = validate(ctx, setup, phi_gp)
    mw = moving_window(sc, vals[0].trajectory)
    window = int(round(tun.moving_window / sc.mpc.Ts))
    ctx.extras.update({"moving_window_metric": mw, "posterior": post})
    ctx.summary.update(_tuning_results(trials, bo, tun))
    ctx.summary.update(
        {
            "gp_minimizer": {
                "phi": phi_gp.tolist(),
                "x": np.asarray(x_ans).tolist(),
                "predicted_metric": float(predicted),
                "answer": tun.answer,
            },  # fmt: skip
            "validation": {
                "metric": float(np.mean([v.metric for v in vals])),
                "metrics": [v.metric for v in vals],
                "moving_window_s": tun.moving_window,
                "moving_window_final": float(mw[-1]),
                "moving_window_max_after_fill": float(np.max(mw[window - 1 :]))
                if len(mw) >= window
                else float(np.max(mw)),
            },
            "gp_hyperparameters": {
                "signal_variance": post.variance,
                "length_scales": post.length_scales.tolist(),
                "noise_variance": post.noise,
                "log_marginal_likelihood": post.log_marginal_likelihood,
            },
            **closed_loop_statistics(list(ctx.trajectories.values()), sc.mpc.u_max),
        }
    )
    ctx.summary["reference"] = references(ctx, sc)


def references(ctx: RunContext, sc: Ch2Scenario) -> dict[str, Any]:
    """The fixed references of a tuning summary: the middle of (2.28) on the scenario's plant
    (``middle_of_box``) and on the nominal one (``middle_of_box_nominal``), by :func:`reference_metric`."""
    mid, nominal = middle_of_box(sc.tuning), nominal_scenario(sc)
    ref = reference_metric(ctx, sc, mid)
    return {
        "middle_of_box": ref,
        "middle_of_box_nominal": ref if nominal == sc else reference_metric(ctx, nominal, mid),
    }


def nominal_scenario(sc: Ch2Scenario, sensors: bool = False) -> Ch2Scenario:
    """``sc`` with the controller's own nominal model as the truth: no parameter error, no friction,
    no load-cell noise or offset, the motors' saturation kept. ``sensors``: seen through the loop as
    designed, the scenario's encoder, velocity filter and measurement delay (known before any trial
    on the device); otherwise ideal sensors and no delay (the ideal plant)."""
    t = sc.truth
    ideal = TruthSection(dt=t.dt, input_limit=t.input_limit)
    if sensors:
        ideal = replace(ideal, encoder_counts=t.encoder_counts, gear_ratio=t.gear_ratio,
                        position_resolution=t.position_resolution, velocity_cutoff_hz=t.velocity_cutoff_hz,
                        delay=t.delay)  # fmt: skip
    return replace(sc, truth=ideal)


REFERENCE_DRAWS = 2
"""Operator draws of :func:`reference_metric` (the seed's first ones)."""


def middle_of_box(tun: TuningSection) -> np.ndarray:
    """The weights ``(5,)`` in the middle of the bounds (2.28), ``(low + high) / 2``."""
    return 0.5 * (np.array(tun.bounds_low) + np.array(tun.bounds_high))


def reference_metric(ctx: RunContext, sc: Ch2Scenario, phi: np.ndarray) -> dict[str, Any]:
    """A fixed reference for a tuning run: ``phi`` on a fresh set-up of the same scenario and seed
    (the same plant, the seed's first :data:`REFERENCE_DRAWS` operator draws and sensor noise), each
    draw from rest, ``tuning.transient`` s unscored, then ``tuning.trial_duration`` s scored by (2.27),
    whatever the tuner's protocol: it compares plants and protocols, not tuners (``middle_of_box``
    on the scenario's plant, ``middle_of_box_nominal`` on :func:`nominal_scenario`'s)."""
    ref = replace(sc, tuning=replace(sc.tuning, between_trials="transient"))
    setup, scratch = build(ref), RunContext(ctx.experiment, ref, None, NullReporter(), False)
    metrics = []
    for _ in range(REFERENCE_DRAWS):
        setup.system.reset()
        res = run_trial(scratch, setup, phi, ref.tuning.trial_duration, ref.tuning.transient, name="reference")
        metrics.append(res.metric)
        scratch.trajectories.clear()
    return {"phi": phi.tolist(), "metric": float(np.mean(metrics)), "metrics": metrics}


def transfer_prior(ctx: RunContext, sc: Ch2Scenario, bo: BayesianOptimizer) -> dict[str, Any]:
    """``tuning.transfer = "model"``: ``tuning.prior_evaluations`` trials (a Latin hypercube design)
    on the controller's own nominal model seen through the designed loop (:func:`nominal_scenario`
    with ``sensors``: the encoder, velocity filter and delay; no friction, no parameter error), whose
    GP becomes the tuner's prior mean; its best distinct points are the initial design."""
    tun, t0 = sc.tuning, time.perf_counter()
    nominal = nominal_scenario(sc, sensors=True)
    setup, scratch = build(nominal), RunContext(ctx.experiment, nominal, None, NullReporter(), False)
    setup.system.reset()
    U = scipy.stats.qmc.LatinHypercube(bo.space.dim, seed=setup.rng_bo).random(tun.prior_evaluations)
    metrics = []
    for u in U:
        phi = tun.weights(bo.space.from_unit(u))
        metrics.append(run_trial(scratch, setup, phi, tun.trial_duration, tun.transient, name="prior").metric)
        scratch.trajectories.clear()
    y = np.log(np.maximum(metrics, 1e-12)) if tun.objective_transform == "log" else np.array(metrics)
    design: list[np.ndarray] = []
    for k in np.argsort(y):  # the best points, at least 0.2 apart in the unit cube
        if len(design) < tun.n_initial and all(np.linalg.norm(U[k] - u) > 0.2 for u in design):
            design.append(U[k])
    bo.set_prior(bo.fit_to(U, y), design)
    k = int(np.argmin(metrics))
    return {"n_evaluations": len(metrics), "best_phi": tun.weights(bo.space.from_unit(U[k])).tolist(),
            "best_metric": float(metrics[k]), "wall_time_s": time.perf_counter() - t0}  # fmt: skip


def validate(ctx: RunContext, setup: Ch2Setup, phi: np.ndarray) -> list[TrialResult]:
    """The tuner's answer run ``tuning.validation_draws`` times, each on a fresh operator draw
    (from rest with ``between_trials = "reset"``)."""
    tun = setup.scenario.tuning
    vals = []
    for j in range(tun.validation_draws):
        name = "validation" if j == 0 else f"validation_{j}"
        vals.append(run_trial(ctx, setup, phi, tun.validation_duration, tun.transient, name=name))
        ctx.reporter.advance(name, index=name, phi=phi.tolist(), metric=vals[-1].metric)
    return vals


def _tuning_results(trials: list[dict[str, Any]], bo: BayesianOptimizer, tun: TuningSection) -> dict[str, Any]:
    """Initial, best and worst trials of a tuning run, and how many trials hit the metric cap."""
    metrics = [t["metric"] for t in trials]
    k = int(np.argmin(metrics))
    worst = int(np.argmax(metrics))
    return {
        "initial_metrics": metrics[: tun.n_initial],
        "best_observed": {"phi": trials[k]["phi"], "metric": metrics[k], "index": k},
        "worst_observed": {"phi": trials[worst]["phi"], "metric": max(metrics), "index": worst},
        "n_capped_trials": int(sum(t["capped"] for t in trials)),
        "n_aborted_trials": int(sum(t["aborted"] for t in trials)),
    }


def run_mpc(sc: Ch2Scenario, ctx: RunContext) -> None:
    """One closed-loop run with the weights of ``[mpc]`` (no tuning)."""
    setup = _start(sc, ctx)
    phi = np.array(sc.mpc.Q + sc.mpc.R, dtype=float)
    ctx.reporter.start(1, "closed loop")
    # a single run follows the trial protocol, with the [run] durations
    res = run_trial(ctx, setup, phi, sc.run.duration, sc.run.transient, name="run", P=np.array(sc.mpc.P))
    ctx.reporter.advance("closed loop", metric=res.metric)
    report_run(ctx, sc, phi, res.metric, res.trajectory)


QUICK = (
    "tuning.n_trials=4",
    "tuning.trial_duration=0.3",
    "tuning.transient=0.1",
    "tuning.validation_duration=0.4",
    "tuning.moving_window=0.2",
    "run.duration=0.4",
    "run.transient=0.1",
    "tuning.n_candidates=200",
    "tuning.gp_restarts=1",
)
"""Overrides for a brief run of any chapter-2 scenario (tests, smoke checks)."""
