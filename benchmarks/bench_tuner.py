"""Benchmark: the chapter-2 tuner against peer optimisers on the identical objective (slow: run by name).

Cases: ``ch2-autotune-sim`` on three plants ((k_e, b_e) = (0.7, 0), (2.1, 0.004), (0.3, 0.001)) x
seeds 0-7. For every case and every method the objective is the same: weights ``phi`` are run from
rest for ``tuning.trial_duration`` on the case's next operator draw and scored by (2.27) (capped at
``tuning.metric_cap``); every method gets the same 9 evaluations on the same draws (a fresh set-up
from the case's seed), and its answer is validated from rest on the same two further draws.

Methods: ``bilateral`` (the scenario's tuner: ratio space, noise prior, evaluated answer),
``bayes_opt`` (bayesian-optimization with its defaults on log10-scaled bounds), ``bayes_opt_log``
(the same modelling log(metric)), ``optuna_tpe`` (TPE, 3 start-up trials), ``random`` (uniform in
the log box), and ``reference``: the fixed weights Q = (1e4, 0.1, 1e4), R = (1, 1), validated only
(about the floor on these plants). Reported per method: pass rate (validation <= 0.1 and <= 0.2 x
the median of the first 3 evaluations), median validation, share of cases <= 1e-4, share of
evaluations at the cap. The peers are in the ``bench`` extra.

Run: ``bilateral bench tuner`` (about 5 minutes on 2 cores) or ``python benchmarks/bench_tuner.py``.
"""

from __future__ import annotations

import json
import math
import time

import numpy as np
from joblib import Parallel, delayed

from bilateral.experiments import ch2, load_scenario
from bilateral.experiments.driver import RunContext
from bilateral.experiments.result import NullReporter, machine_info
from bilateral.learning.bo import BayesianOptimizer

SLOW = True
PLANTS = ((0.7, 0.0), (2.1, 0.004), (0.3, 0.001))
SEEDS = range(8)
BUDGET = 9
LOG_LOW = np.log10([1.0, 1e-3, 1.0, 1.0, 1.0])  # the bounds (2.28) on a log scale (zero lower bounds raised)
LOG_HIGH = np.log10([1e4, 10.0, 1e4, 1e3, 1e3])
REFERENCE = np.array([1e4, 0.1, 1e4, 1.0, 1.0])


class Case:
    """One plant and seed: a fresh set-up per method, so every method sees the same draws."""

    def __init__(self, k_e: float, b_e: float, seed: int) -> None:
        overrides = [f"plant.k_e={k_e}", f"plant.b_e={b_e}"]
        self.loaded = load_scenario("ch2-autotune-sim", overrides, seed)
        self.sc = self.loaded.scenario
        self.label = {"k_e": k_e, "b_e": b_e, "seed": seed}

    def session(self):
        setup = ch2.build(self.sc)
        setup.system.reset()
        ctx = RunContext(self.loaded.experiment, self.sc, None, NullReporter(), False)
        tun = self.sc.tuning

        def run(phi: np.ndarray, duration: float) -> float:
            metric = ch2.run_trial(ctx, setup, np.asarray(phi, dtype=float), duration, tun.transient, name="x").metric
            ctx.trajectories.clear()
            return metric

        return (lambda phi: run(phi, tun.trial_duration)), (lambda phi: run(phi, tun.validation_duration))


def _log_box(x: np.ndarray) -> np.ndarray:
    return 10.0 ** (LOG_LOW + np.asarray(x) * (LOG_HIGH - LOG_LOW))


def run_bilateral(case: Case, evaluate, rng: np.random.Generator) -> np.ndarray:
    tun = case.sc.tuning
    bo = BayesianOptimizer(tun.space(), tun, rng)
    for _ in range(BUDGET):
        x = bo.ask()
        m = evaluate(tun.weights(x))
        bo.tell(x, m, failed=m >= tun.metric_cap)
    return tun.weights(bo.answer()[0])


def run_bayes_opt(case: Case, evaluate, rng: np.random.Generator, log_metric: bool) -> np.ndarray:
    from bayes_opt import BayesianOptimization

    names = [f"x{i}" for i in range(5)]
    opt = BayesianOptimization(f=None, pbounds={n: (0.0, 1.0) for n in names}, random_state=int(rng.integers(2**31)),
                               verbose=0, allow_duplicate_points=True)  # fmt: skip
    for _ in range(BUDGET):
        p = opt.suggest()
        m = evaluate(_log_box([p[n] for n in names]))
        opt.register(p, -math.log(max(m, 1e-12)) if log_metric else -m)
    best = opt.max["params"]
    return _log_box([best[n] for n in names])


def run_optuna(case: Case, evaluate, rng: np.random.Generator) -> np.ndarray:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(n_startup_trials=3, seed=int(rng.integers(2**31)))
    study = optuna.create_study(sampler=sampler)
    for _ in range(BUDGET):
        trial = study.ask()
        x = [trial.suggest_float(f"x{i}", 0.0, 1.0) for i in range(5)]
        study.tell(trial, evaluate(_log_box(x)))
    return _log_box([study.best_params[f"x{i}"] for i in range(5)])


def run_random(case: Case, evaluate, rng: np.random.Generator) -> np.ndarray:
    best, best_m = None, math.inf
    for _ in range(BUDGET):
        phi = _log_box(rng.uniform(size=5))
        m = evaluate(phi)
        if m < best_m:
            best, best_m = phi, m
    return best


METHODS = {
    "bilateral": run_bilateral,
    "bayes_opt": lambda c, e, r: run_bayes_opt(c, e, r, False),
    "bayes_opt_log": lambda c, e, r: run_bayes_opt(c, e, r, True),
    "optuna_tpe": run_optuna,
    "random": run_random,
}


def one_case(k_e: float, b_e: float, seed: int) -> dict:
    case = Case(k_e, b_e, seed)
    cap = case.sc.tuning.metric_cap
    out = dict(case.label)
    for name, method in METHODS.items():
        seen: list[float] = []
        evaluate, validate = case.session()

        def counted(phi, evaluate=evaluate, seen=seen):
            m = evaluate(phi)
            seen.append(m)
            return m

        t0 = time.perf_counter()
        phi = method(case, counted, np.random.default_rng(seed))
        val = float(np.mean([validate(phi) for _ in range(2)]))
        out[name] = {"validation": val, "initial_median": float(np.median(seen[:3])), "n_capped": sum(m >= cap for m in seen),
                     "wall_time_s": time.perf_counter() - t0}  # fmt: skip
    evaluate, validate = case.session()
    for _ in range(BUDGET):  # use up the evaluations' draws, so that the validation draws are the methods'
        evaluate(REFERENCE)
    out["reference"] = {"validation": float(np.mean([validate(REFERENCE) for _ in range(2)]))}
    return out


def summarise(rows: list[dict]) -> dict:
    out = {}
    for name in [*METHODS, "reference"]:
        v = np.array([r[name]["validation"] for r in rows])
        res = {"median_validation": float(np.median(v)), "share_at_or_below_1e-4": float(np.mean(v <= 1e-4))}
        if name != "reference":
            init = np.array([r[name]["initial_median"] for r in rows])
            res["pass_rate"] = float(np.mean((v <= 0.1) & (v <= 0.2 * init)))
            res["capped_share"] = float(sum(r[name]["n_capped"] for r in rows) / (BUDGET * len(rows)))
        out[name] = res
    return out


def run(jobs: int = 2) -> dict:
    t0 = time.perf_counter()
    rows = Parallel(n_jobs=jobs)(delayed(one_case)(k, b, s) for k, b in PLANTS for s in SEEDS)
    return {
        "name": "tuner",
        "machine": machine_info(),
        "methods": summarise(rows),
        "cases": rows,
        "budget": BUDGET,
        "wall_time_s": time.perf_counter() - t0,
        "note": "identical objective, budget and draws for every method; validation from rest on two draws",
    }


if __name__ == "__main__":
    print(json.dumps(run()["methods"], indent=2))
