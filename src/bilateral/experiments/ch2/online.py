"""Online contextual MPC (``ch2-contextual-online``), the online stage of section 5.2.1.

The environment changes during one run: ``segments`` lists the stiffness ``k_e`` (and damping
``b_e``) of (2.5) and how long each lasts, the follower in contact throughout (the scenario's seeded
parameter error applies to every segment alike). The contextual surrogate of ``ch2-contextual`` is
trained first, on ``context.train_k_e``, and written to the run's folder, or read from
``tuning.model_file`` (:func:`~bilateral.experiments.ch2.contextual.load_model`). Three controllers
then run the same segments from rest, on the same operator draw and the same sensor noise:

* ``fixed``: the weights of ``ch2-mpc`` (``context.baseline_Q``, ``baseline_R``) throughout;
* ``adaptive``: the weights ``phi*(k_hat)`` of the surrogate at the online estimate ``k_hat``
  (:class:`~bilateral.learning.estimate.ContactEstimator` on the measured contact force), reached
  at a bounded rate (:class:`~bilateral.control.transparency.adaptive.ContextualMPC`), starting
  from ``phi*`` at the model's nominal ``k_e``;
* ``oracle``: ``phi*(k_e)`` at the true stiffness, applied from the first sample of each segment.

The prediction model (2.7)-(2.8) depends on the environment, so in ``fixed`` and ``adaptive`` it
follows the same online estimate (the same estimator, rate and swaps; only the weights differ), and
in ``oracle`` it takes the true values with the weights. Two more runs on request:
``online.nominal_arm``, ``nominal``: ``ch2-mpc``'s controller unchanged (its weights and nominal
model: it knows nothing of the change); ``online.static_arm``, ``static``: the surrogate's weights at
the nominal ``k_e`` kept throughout, the model following the estimate (what the contextual answer
adds over one tuned set of weights).

Each segment is scored by (2.27) from ``adapt.score_after`` seconds after its start to its end, the
same window for every controller. Per segment and controller the summary gives the metric, the
estimate's error (its convergence time: from the segment's start until ``k_hat`` stays within
``estimator.tolerance`` of the true ``k_e``; its bias over the scored window), the swaps (each
prepared problem swapped in at a step boundary) and the step times at the swaps. A swap's command
change ``u(k) - u(k - 1)`` mixes what the swap did with what any step changes (up to 0.03-0.08 Nm
at the steps without a swap on the shipped segments, more where the inputs saturate), so
the check takes the jump the swap itself causes: the new problem's command against the one the old
problem gives at the same measurement (:func:`swap_jumps`), which must stay within the input-rate
bound ``adapt.du_max`` [Nm per period]. The MPC (2.16)-(2.22) has no input-rate constraint of its
own: ``du_max`` is that bound for the switching.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from bilateral.control.transparency import TransparencyMPC
from bilateral.control.transparency.adaptive import AdaptSettings, ContextualMPC
from bilateral.errors import ConfigError
from bilateral.experiments.ch2.contextual import (
    Ch2ContextScenario,
    keep_model,
    load_model,
    model_meta,
    optimizer,
    train,
)
from bilateral.experiments.ch2.mpc import Ch2Setup, build, build_constraints, performance_signals
from bilateral.experiments.driver import RunContext
from bilateral.experiments.result import timing_summary
from bilateral.learning.contextual import ContextualModel
from bilateral.learning.estimate import ContactEstimator, ContactEstimatorSettings
from bilateral.learning.space import SearchSpace
from bilateral.models.teleop1dof import LinearTeleopModel
from bilateral.sim.metrics import transparency_metric
from bilateral.sim.simulator import Recorder, Trajectory, wrapped_time
from bilateral.world.environment import EnvironmentSegments

ARMS = ("fixed", "adaptive", "oracle")


# ====================================================================== schema
@dataclass(frozen=True)
class SegmentsSection(EnvironmentSegments):
    """The environment during the run (:class:`~bilateral.world.environment.EnvironmentSegments`)."""

    durations: tuple[float, ...] = (6.0, 6.0, 6.0)
    k_e: tuple[float, ...] = (1.5, 3.0, 2.2)
    b_e: tuple[float, ...] = ()


@dataclass(frozen=True)
class EstimatorSection(ContactEstimatorSettings):
    """The online estimate (:class:`~bilateral.learning.estimate.ContactEstimatorSettings`) and the
    relative error ``tolerance`` of ``k_e`` that counts as converged."""

    tolerance: float = 0.05

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 < self.tolerance < 1.0:
            raise ConfigError("estimator.tolerance", f"must lie in (0, 1), got {self.tolerance}")


@dataclass(frozen=True)
class AdaptSection(AdaptSettings):
    """How the weights move (:class:`~bilateral.control.transparency.adaptive.AdaptSettings`), when
    each segment's score starts (``score_after`` [s] after its start) and the input-rate bound
    ``du_max`` [Nm per period] that a swap's command change must respect."""

    score_after: float = 2.0
    du_max: float = 0.01

    def __post_init__(self) -> None:
        super().__post_init__()
        for name in ("score_after", "du_max"):
            v = getattr(self, name)
            if not (math.isfinite(v) and v > 0):
                raise ConfigError(f"adapt.{name}", f"must be finite and > 0, got {v}")


@dataclass(frozen=True)
class OnlineSection:
    """Runs besides the three compared: ``nominal_arm`` (``ch2-mpc``'s controller unchanged, fixed
    weights and model), ``static_arm`` (the surrogate's weights at the nominal ``k_e`` throughout)."""

    nominal_arm: bool = False
    static_arm: bool = False


@dataclass(frozen=True)
class Ch2OnlineScenario(Ch2ContextScenario):
    """A chapter-2 scenario whose environment changes during the run."""

    segments: SegmentsSection = field(default_factory=SegmentsSection)
    estimator: EstimatorSection = field(default_factory=EstimatorSection)
    adapt: AdaptSection = field(default_factory=AdaptSection)
    online: OnlineSection = field(default_factory=OnlineSection)

    def __post_init__(self) -> None:
        super().__post_init__()
        for i, d in enumerate(self.segments.durations):
            if self.adapt.score_after >= d:
                raise ConfigError("adapt.score_after", f"must be shorter than segment {i} ({d} s)")
            if abs(d / self.mpc.Ts - round(d / self.mpc.Ts)) > 1e-6:
                raise ConfigError(f"segments.durations[{i}]", f"must be a multiple of mpc.Ts ({self.mpc.Ts})")
        if math.isfinite(self.mpc.f_e_max):
            raise ConfigError("mpc.f_e_max", "a force limit depends on k_e, which changes here: leave it at inf")

    def context_space(self) -> SearchSpace:
        """The contexts of the surrogate: the training stiffnesses and the segments', log scale."""
        ks = np.array(self.context.train_k_e + self.segments.k_e, dtype=float)
        return SearchSpace(np.array([ks.min() / 1.5]), np.array([ks.max() * 1.5]), ("ratio",))


# ====================================================================== the plant
class SegmentedPlant:
    """The chapter-2 truth whose environment steps from segment to segment (at the first period of
    each), observed with the measured contact force appended: ``[x_l, xd_l, x_f, xd_f, f_h, f_e]``."""

    def __init__(self, setup: Ch2Setup, segments: EnvironmentSegments) -> None:
        self.system, self.segments = setup.system, segments
        self.Ts = setup.system.Ts
        self.starts = [int(round(t / self.Ts)) for t in segments.starts]
        self.k = 0
        self.system.env = segments.environment(0)

    t = wrapped_time("system")
    """The plant's time [s] (settable)."""

    def segment(self, k: int) -> int:
        """The segment of period ``k``."""
        return int(np.searchsorted(self.starts, k, side="right") - 1)

    def observe(self) -> np.ndarray:
        x = self.system.observe()
        return np.append(x, float(self.system.signals()["f_e_meas"]))

    def advance(self, u: np.ndarray) -> None:
        self.system.advance(u)
        self.k += 1
        i = self.segment(self.k)
        if self.k == self.starts[i]:
            self.system.env = self.segments.environment(i)

    def signals(self) -> dict[str, Any]:
        return dict(self.system.signals(), k_e_true=self.system.env.k_e, b_e_true=self.system.env.b_e)


def true_segments(sc: Ch2OnlineScenario, setup: Ch2Setup) -> EnvironmentSegments:
    """The segments with the seed's parameter error (the factor of ``k_e`` and of ``b_e``)."""
    p, t = sc.plant, setup.true_params
    return sc.segments.scaled(t.k_e / p.k_e, t.b_e / p.b_e if p.b_e > 0 else 1.0)


# ====================================================================== the controllers
def model_of(sc: Ch2OnlineScenario) -> Any:
    """The map ``(k_e, b_e) -> model``: the prediction model (2.9) of the scenario's plant in that environment."""
    return lambda k, b: LinearTeleopModel.from_params(replace(sc.plant, k_e=k, b_e=b), sc.mpc.Ts,
                                                      sc.mpc.discretization)  # fmt: skip


def arm(sc: Ch2OnlineScenario, kind: str, surrogate: ContextualModel, first: tuple[float, float]) -> ContextualMPC:
    """The controller of one arm (``first``: the true environment of the first segment, which the
    oracle starts with)."""
    tun, space = sc.tuning, surrogate.space

    def weights_of(u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        phi = tun.weights(space.from_unit(u))
        return phi[:3], phi[3:]

    def policy(k: float) -> np.ndarray:
        return space.to_unit(surrogate.propose([k])[0])

    baseline = np.array(sc.context.baseline_Q + sc.context.baseline_R, dtype=float)
    u_base = space.to_unit(tun.ratio_space().from_weights(baseline) if tun.search == "ratios" else baseline)
    theta_0 = (sc.plant.k_e, sc.plant.b_e) if kind != "oracle" else first
    estimator = ContactEstimator(theta_0, sc.mpc.Ts, sc.estimator) if kind != "oracle" else None
    u_0 = u_base if kind == "fixed" else policy(theta_0[0])
    adapting = kind in ("adaptive", "oracle")  # fixed and static: the weights stay at u_0
    # the MPC starts on the problem the controller starts with: no swap before the first step
    mpc = TransparencyMPC(model_of(sc)(*theta_0), *weights_of(u_0), constraints=build_constraints(sc.mpc, sc.plant),
                          settings=sc.mpc)  # fmt: skip
    return ContextualMPC(mpc, model_of(sc), weights_of, u_0, theta_0, sc.adapt, estimator,
                         policy if adapting else None)  # fmt: skip


def run_arm(ctx: RunContext, sc: Ch2OnlineScenario, kind: str, surrogate: ContextualModel) -> Trajectory:
    """One controller over every segment from rest; the slow work between periods (on_step)."""
    setup = build(sc)
    setup.system.reset()
    segs = true_segments(sc, setup)
    plant = SegmentedPlant(setup, segs)
    ctrl = arm(sc, kind, surrogate, (segs.k_e[0], segs.b_e[0])) if kind != "nominal" else None
    n = int(round(segs.total / sc.mpc.Ts))
    setup.system.set_operator(setup.operator.draw(setup.rng_operator))
    oracle = kind == "oracle"

    def between(k: int) -> None:  # after period k, before period k + 1
        if oracle and k + 1 in plant.starts:
            i = plant.starts.index(k + 1)
            ctrl.jump_to(segs.k_e[i], segs.b_e[i], ctrl.policy(segs.k_e[i]))  # type: ignore[union-attr, misc]
        elif ctrl is not None:
            ctrl.service()

    rec = Recorder(n)
    if ctrl is None:
        setup.controller.reset()
        ctx.closed_loop(kind, _Nominal(plant), setup.controller, n, rec)
    else:
        ctx.closed_loop(kind, plant, ctrl, n, rec, on_step=between)
    meta = {"kind": kind, "starts": plant.starts, "k_e_true": list(segs.k_e), "b_e_true": list(segs.b_e)}
    return ctx.record(kind, rec.trajectory(meta))


class _Nominal:
    """The segmented plant seen by the plain MPC (the five measured states)."""

    def __init__(self, plant: SegmentedPlant) -> None:
        self.plant, self.Ts = plant, plant.Ts

    t = wrapped_time("plant")
    """The plant's time [s] (settable)."""

    def observe(self) -> np.ndarray:
        return self.plant.observe()[:5]

    def advance(self, u: np.ndarray) -> None:
        self.plant.advance(u)

    def signals(self) -> dict[str, Any]:
        return self.plant.signals()


# ====================================================================== scores
def command_changes(traj: Trajectory) -> np.ndarray:
    """``max_i |u_i(k) - u_i(k - 1)|`` per step ``(T,)`` [Nm] (0 at the first)."""
    return np.concatenate([[0.0], np.max(np.abs(np.diff(traj["u"], axis=0)), axis=1)])


def swap_steps(traj: Trajectory) -> np.ndarray:
    """The steps at whose boundary the MPC swapped a new problem in (after the first step)."""
    if "swapped" not in traj.signals:
        return np.zeros(0, dtype=int)
    k = np.flatnonzero(traj["swapped"])
    return k[k > 0]


def convergence(k_hat: np.ndarray, k_true: float, tol: float, Ts: float) -> float:
    """Seconds from the segment's start until ``k_hat`` stays within ``tol`` (relative) of ``k_true``
    to the segment's end (``inf``: it never does)."""
    outside = np.flatnonzero(np.abs(k_hat / k_true - 1.0) > tol)
    if outside.size == 0:
        return 0.0
    return math.inf if outside[-1] == len(k_hat) - 1 else float((outside[-1] + 1) * Ts)


def swap_jumps(sc: Ch2OnlineScenario, traj: Trajectory, steps: np.ndarray) -> np.ndarray:
    """What each swap itself did to the command ``(len(steps),)`` [Nm]: ``max_i |u_i - u_old,i|``,
    ``u`` the recorded command of the swap's step and ``u_old`` the command the problem of the step
    before would have given at the same measurement (re-solved here from that problem's recorded
    weights and model). The rest of ``u(k) - u(k - 1)`` is what any step changes."""
    out, cache = np.zeros(len(steps)), {}
    cons = build_constraints(sc.mpc, sc.plant)
    for j, k in enumerate(steps):
        pid = int(traj["problem_id"][k - 1])
        if pid not in cache:
            w = traj["weights"][k - 1]
            model = model_of(sc)(float(traj["k_model"][k - 1]), float(traj["b_model"][k - 1]))
            cache[pid] = TransparencyMPC(
                model, w[:3], w[3:], constraints=cons, settings=replace(sc.mpc, rebuild="sync")
            )
        old = cache[pid]
        old.reset()
        out[j] = float(np.max(np.abs(traj["u"][k] - old.step(traj["obs"][k, :5]))))
    return out


def segment_scores(sc: Ch2OnlineScenario, traj: Trajectory) -> list[dict[str, Any]]:
    """Per segment: the metric (2.27) over its scored window, the estimate and the swaps."""
    Ts, tun = sc.mpc.Ts, sc.tuning
    starts = list(traj.meta["starts"]) + [len(traj)]
    skip = int(round(sc.adapt.score_after / Ts))
    du = command_changes(traj)
    swaps = swap_steps(traj)
    induced = swap_jumps(sc, traj, swaps)
    out = []
    for i in range(len(starts) - 1):
        a, b = starts[i], starts[i + 1]
        k_true, b_true = traj.meta["k_e_true"][i], traj.meta["b_e_true"][i]
        metric = transparency_metric(performance_signals(traj.window(a + skip, b)), tun.W_M, tun.metric_cap)
        seg: dict[str, Any] = {"metric": metric}
        if traj.meta["kind"] in ("fixed", "adaptive", "static"):  # the arms with an estimator
            k_hat, b_hat = traj["k_hat"][a:b], traj["b_hat"][a:b]
            seg.update({"convergence_s": convergence(k_hat, k_true, sc.estimator.tolerance, Ts),
                        "k_hat_bias": float(np.mean(k_hat[skip:] / k_true - 1.0)),
                        "k_hat_error_max": float(np.max(np.abs(k_hat[skip:] / k_true - 1.0))),
                        "b_hat_bias": float(np.mean(b_hat[skip:] - b_true)),
                        "k_model_final": float(traj["k_model"][b - 1])})  # fmt: skip
        here = (swaps >= a) & (swaps < b)
        mine = swaps[here]
        seg.update({"n_swaps": int(mine.size), "max_swap_change": float(np.max(du[mine], initial=0.0)),
                    "max_swap_jump": float(np.max(induced[here], initial=0.0)),
                    "swap_step_time_us": timing_summary(traj["step_time_us"][mine])})  # fmt: skip
        out.append(seg)
    return out


def compare(sc: Ch2OnlineScenario, arms: dict[str, list[dict[str, Any]]]) -> list[dict[str, Any]]:
    """Per segment: the adaptive metric over the fixed weights' and over the oracle's."""
    rows = []
    for i in range(len(sc.segments)):
        fx, ad, orc = (arms[k][i]["metric"] for k in ("fixed", "adaptive", "oracle"))
        rows.append({"k_e": sc.segments.k_e[i], "adaptive_over_fixed": ad / fx, "adaptive_over_oracle": ad / orc,
                     "passed": bool(ad <= 0.8 * fx and ad <= 1.5 * orc)})  # fmt: skip
    return rows


# ====================================================================== the experiment
def surrogate_for(sc: Ch2OnlineScenario, ctx: RunContext) -> ContextualModel:
    """The trained surrogate: from ``tuning.model_file`` (checked first, before any trial), or
    trained here on ``context.train_k_e``; kept in the run's folder either way."""
    if sc.tuning.model_file:
        model, ctx.summary["train"] = load_model(sc), []
    else:
        bo = optimizer(sc, sc.context_space())
        ctx.summary["train"] = train(ctx, sc, bo)
        model = ContextualModel.from_optimizer(bo, model_meta(sc.tuning))
    keep_model(ctx, model)
    return model


def run_online(sc: Ch2OnlineScenario, ctx: RunContext) -> None:
    """Train (or load) the surrogate, then run each controller over the segments and score them."""
    kinds = ARMS + (("nominal",) if sc.online.nominal_arm else ()) + (("static",) if sc.online.static_arm else ())
    n_train = 0 if sc.tuning.model_file else len(sc.context.train_k_e) * sc.tuning.n_trials
    ctx.reporter.start(n_train + len(kinds), "online contextual MPC")
    surrogate = surrogate_for(sc, ctx)
    trajs, scores = {}, {}
    for kind in kinds:
        trajs[kind] = run_arm(ctx, sc, kind, surrogate)
        scores[kind] = segment_scores(sc, trajs[kind])
        ctx.reporter.advance(kind, metric=float(np.mean([s["metric"] for s in scores[kind]])))
    ctx.summary.update(online_summary(sc, ctx, trajs, scores))


def online_summary(sc: Ch2OnlineScenario, ctx: RunContext, trajs: dict[str, Trajectory],
                   scores: dict[str, list[dict[str, Any]]]) -> dict[str, Any]:  # fmt: skip
    """The summary's results; flags ``degraded`` if a swap of the rate-limited controllers (``fixed``,
    ``adaptive``; the oracle jumps by definition) changed the command by more than ``du_max``."""
    Ts = sc.mpc.Ts
    jumps = {k: max((s["max_swap_jump"] for s in scores[k]), default=0.0) for k in ("fixed", "adaptive")}
    swap_t = np.concatenate([trajs[k]["step_time_us"][swap_steps(trajs[k])] for k in jumps])
    other_t = np.concatenate([np.delete(trajs[k]["step_time_us"], swap_steps(trajs[k])) for k in jumps])
    ordinary = [np.delete(command_changes(trajs[k]), swap_steps(trajs[k])) for k in jumps]
    for k, j in jumps.items():
        if j > sc.adapt.du_max:
            ctx.flag("degraded", f"{k}: a swap changed the command by {j:.4g} Nm > adapt.du_max {sc.adapt.du_max}")
    segs = [{"k_e": k, "b_e": b, "start_s": t, "duration_s": d, "scored_from_s": t + sc.adapt.score_after}
            for k, b, t, d in zip(sc.segments.k_e, sc.segments.b_e, sc.segments.starts, sc.segments.durations)]  # fmt: skip
    steps = np.concatenate([t["step_time_us"] for t in trajs.values()])
    rows = compare(sc, scores)
    return {
        "segments": segs,
        "true_segments": {"k_e": trajs["fixed"].meta["k_e_true"], "b_e": trajs["fixed"].meta["b_e_true"]},
        "estimator": {
            "method": sc.estimator.method,
            "window_s": sc.estimator.window,
            "stated_convergence_s": ContactEstimator((1.0, 0.0), Ts, sc.estimator).convergence_time,
            "tolerance": sc.estimator.tolerance,
        },  # fmt: skip
        "arms": scores,
        "comparison": rows,
        "n_segments_passed": int(sum(r["passed"] for r in rows)),
        "max_swap_jump": max(jumps.values(), default=0.0),
        "input_rate_bound": sc.adapt.du_max,
        "ordinary_command_change": {
            "p99": float(np.percentile(np.concatenate(ordinary), 99)),
            "max": float(np.max(np.concatenate(ordinary))),
        },  # fmt: skip
        "swap_step_time_us": timing_summary(swap_t),
        "n_swap_steps_over_period": int(np.sum(swap_t > Ts * 1e6)),
        "n_steps_over_period": int(np.sum(steps > Ts * 1e6)),
        "other_step_time_us": timing_summary(other_t),
        "n_other_steps_over_period": int(np.sum(other_t > Ts * 1e6)),
        "step_time_us": timing_summary(steps),
        "max_input_violation": float(max(np.max(np.abs(t["u"])) for t in trajs.values()) - sc.mpc.u_max),
        "n_fallback": int(sum(np.sum(t["fallback"]) for t in trajs.values())),
    }
