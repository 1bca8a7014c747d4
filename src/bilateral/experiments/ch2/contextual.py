"""Contextual auto-tuning of the transparency MPC (``ch2-contextual``, section 5.2.1).

The environment's stiffness ``k_e`` is the context, an input of the tuner's GP
(:class:`~bilateral.learning.contextual.ContextualOptimizer`). The tuner works through the
training environments ``context.train_k_e`` in turn, ``tuning.n_trials`` trials each (the initial
design in the first one only: later environments start from what was learnt), by the trial
protocol of ``ch2-autotune``. Then, for each ``context.test_k_e``, it proposes weights with no trial
in that environment (the minimiser of the posterior mean at that context) and validates them from
rest on ``tuning.validation_draws`` operator draws; ``baseline_metric`` validates the fixed weights
of ``ch2-mpc`` on the same environment, seed and operator draws.

The controller's model and the simulated truth both take the environment's ``k_e`` (the model of
a known environment; what changes with it is which weights serve best).

The trained surrogate is kept (:class:`~bilateral.learning.contextual.ContextualModel`): written to
``contextual_model.json`` in the run's folder, and, with ``tuning.model_file`` set, read from that
file instead of training (no trial then; the test answers come from the file's surrogate). A file
trained on another search box than the scenario's (other weight bounds, warp or search) is refused.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from bilateral.errors import ConfigError, InputError
from bilateral.experiments.ch2.mpc import Ch2Scenario, Ch2Setup, build, references, run_trial
from bilateral.experiments.ch2.tuning import TuningSection
from bilateral.experiments.driver import RunContext
from bilateral.learning.contextual import ContextualModel, ContextualOptimizer
from bilateral.learning.space import SearchSpace

MODEL_FILE = "contextual_model.json"
"""Name of the trained surrogate in a run's folder."""


@dataclass(frozen=True)
class ContextSection:
    """Training and test environments (stiffness ``k_e`` [Nm/rad]) and the fixed weights the
    zero-shot answers are compared with (``ch2-mpc``'s)."""

    train_k_e: tuple[float, ...] = (0.3, 0.7, 1.5)
    test_k_e: tuple[float, ...] = (1.0,)
    baseline_Q: tuple[float, float, float] = (1000.0, 1.0, 1000.0)
    baseline_R: tuple[float, float] = (10.0, 10.0)

    def __post_init__(self) -> None:
        for name in ("train_k_e", "test_k_e"):
            values = getattr(self, name)
            if not values:
                raise ConfigError(f"context.{name}", "needs at least one environment")
            for i, v in enumerate(values):
                if not (isinstance(v, int | float) and math.isfinite(v) and v > 0):
                    raise ConfigError(f"context.{name}[{i}]", f"must be a finite stiffness > 0, got {v!r}")

    def space(self) -> SearchSpace:
        """The context space: the stiffnesses seen and asked, on a log scale with a margin."""
        ks = np.array(self.train_k_e + self.test_k_e, dtype=float)
        return SearchSpace(np.array([ks.min() / 1.5]), np.array([ks.max() * 1.5]), ("ratio",))


@dataclass(frozen=True)
class ContextTuningSection(TuningSection):
    """The tuner's section with the file of a trained surrogate: ``model_file`` (empty: train)."""

    model_file: str = ""


@dataclass(frozen=True)
class Ch2ContextScenario(Ch2Scenario):
    """A chapter-2 scenario with training and test environments."""

    tuning: ContextTuningSection = field(default_factory=ContextTuningSection)
    context: ContextSection = field(default_factory=ContextSection)


def model_meta(tun: TuningSection) -> dict[str, Any]:
    """What a saved surrogate records of the search it was trained on (checked when loaded)."""
    return {"bounds_low": list(tun.bounds_low), "bounds_high": list(tun.bounds_high), "search": tun.search,
            "warp": list(tun.warp), "log_resolution": tun.log_resolution}  # fmt: skip


def load_model(sc: Ch2ContextScenario) -> ContextualModel:
    """The surrogate of ``tuning.model_file``, refused (naming the key) if it does not exist or was
    trained on another search (weight bounds, search, warp) than the scenario's."""
    tun = sc.tuning
    model = ContextualModel.load(tun.model_file, "tuning.model_file", tun.space())
    theirs, ours = model.meta, model_meta(tun)
    for key, value in ours.items():
        if key in theirs and theirs[key] != value:
            raise InputError("tuning.model_file", f"{tun.model_file!r} was trained with tuning.{key} = "
                             f"{theirs[key]!r}, this scenario has {value!r}")  # fmt: skip
    return model


def keep_model(ctx: RunContext, model: ContextualModel) -> None:
    """The trained surrogate into the run's folder (``model_file`` in the summary) and the extras."""
    ctx.extras["contextual_model"] = model
    if ctx.out_dir is not None:
        ctx.summary["model_file"] = str(model.save(Path(ctx.out_dir) / MODEL_FILE))


def environment(sc: Ch2ContextScenario, k_e: float) -> Ch2Setup:
    """The set-up of one environment, at rest, from the scenario's seed (so every environment sees
    the same operator draws and the same parameter errors)."""
    setup = build(replace(sc, plant=replace(sc.plant, k_e=float(k_e))))
    setup.system.reset()
    return setup


def validated(ctx: RunContext, sc: Ch2ContextScenario, k_e: float, phi: np.ndarray, name: str) -> list[float]:
    """``phi`` validated from rest on the environment's validation draws (a fresh set-up: the same
    draws for every weights validated there)."""
    setup, tun = environment(sc, k_e), sc.tuning
    return [
        run_trial(ctx, setup, phi, tun.validation_duration, tun.transient, name=f"{name}_{j}").metric
        for j in range(tun.validation_draws)
    ]


def optimizer(sc: Ch2ContextScenario, contexts: SearchSpace) -> ContextualOptimizer:
    """The contextual tuner of the scenario (its own random stream from the seed)."""
    tun = sc.tuning
    if tun.transfer != "none":
        raise ConfigError("tuning.transfer", "the contextual tuner has no model prior (set it to 'none')")
    n_total = len(sc.context.train_k_e) * tun.n_trials
    rng = np.random.default_rng(np.random.SeedSequence([sc.seed, 6]))
    return ContextualOptimizer(tun.space(), contexts, replace(tun, n_trials=n_total), rng)


def train(ctx: RunContext, sc: Ch2ContextScenario, bo: ContextualOptimizer) -> list[dict[str, Any]]:
    """``tuning.n_trials`` trials in each training environment in turn, told to ``bo``."""
    tun, cx = sc.tuning, sc.context
    train: list[dict[str, Any]] = []
    for j, k in enumerate(cx.train_k_e):
        setup, trials = environment(sc, k), []
        for i in range(tun.n_trials):
            x = bo.ask([k])
            phi = tun.weights(x)
            res = run_trial(ctx, setup, phi, tun.trial_duration, tun.transient, name=f"train{j}_{i:02d}")
            capped = res.metric >= tun.metric_cap
            bo.tell(x, res.metric, failed=capped, context=[k])
            trials.append({"index": i, "phi": phi.tolist(), "metric": res.metric, "capped": capped})
            ctx.reporter.advance(f"k_e {k:g}: trial {i + 1}/{tun.n_trials}", metric=res.metric)
        train.append({"k_e": k, "trials": trials, "best_metric": min(t["metric"] for t in trials)})
    return train


def run_contextual(sc: Ch2ContextScenario, ctx: RunContext) -> None:
    """Tune across the training environments (or load a trained surrogate), then answer for each
    test environment unseen."""
    tun, cx = sc.tuning, sc.context
    model = load_model(sc) if tun.model_file else None
    bo = optimizer(sc, cx.space())
    n_train = 0 if model else len(cx.train_k_e) * tun.n_trials
    ctx.reporter.start(n_train + 2 * len(cx.test_k_e), "contextual tuning")
    train_log = [] if model else train(ctx, sc, bo)
    baseline = np.array(cx.baseline_Q + cx.baseline_R, dtype=float)
    test = []
    for j, k in enumerate(cx.test_k_e):
        x, predicted = model.propose([k]) if model else bo.propose([k])
        phi = tun.weights(x)
        metrics = validated(ctx, sc, k, phi, f"test{j}")
        base = validated(ctx, sc, k, baseline, f"baseline{j}")
        ctx.reporter.advance(f"k_e {k:g}: zero-shot", metric=float(np.mean(metrics)))
        test.append({"k_e": k, "phi": phi.tolist(), "predicted_metric": predicted, "metric": float(np.mean(metrics)),
                     "metrics": metrics, "baseline_metric": float(np.mean(base)), "baseline_metrics": base,
                     "ratio_to_baseline": float(np.mean(metrics) / np.mean(base))})  # fmt: skip
    ctx.summary.update({"train": train_log, "test": test, "baseline_phi": baseline.tolist(),
                        "n_capped_trials": int(sum(t["capped"] for e in train_log for t in e["trials"]))})  # fmt: skip
    ctx.summary["reference"] = references(ctx, sc)  # the middle of (2.28) on the plant's own k_e
    keep_model(ctx, model or ContextualModel.from_optimizer(bo, model_meta(tun)))
