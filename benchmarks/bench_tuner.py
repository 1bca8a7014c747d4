"""Benchmark: the chapter-2 tuner's reliability grid, and peer optimisers on the identical objective
(slow: run by name).

Cases: ``ch2-autotune-sim`` on three plants ((k_e, b_e) = (0.7, 0), (2.1, 0.004), (0.3, 0.001)) x
seeds 0-7 (the campaign file ``campaigns/ch2-tuner-reliability.toml``), and ``ch2-autotune-hw``
seeds 0-3 (the calibrated hardware-like plant; ``--grid hw-benign``: ``ch2-autotune-hw-benign``).
The scenario's own tuner (``bilateral``) runs as two
campaigns through the campaign engine, with its shipped settings. For every case and every peer the
objective is the same as the tuner's: weights ``phi`` are run from rest for
``tuning.trial_duration`` on the case's next operator draw and scored by (2.27) (capped at
``tuning.metric_cap``); each method gets the scenario's ``tuning.n_trials`` evaluations (9 in
simulation, 14 on the hardware-like plant) on the same draws, and its answer is validated from rest
on the same two further draws. (The hardware-like scenario's model prior is simulation of the
controller's nominal model, not trials on the plant; the peers do not get it.)

``achievable`` is the best of a fixed grid of 81 weights (ratios ``Q_1/R_1, Q_3/R_1`` in
{1e2, 1e3, 1e4}, ``Q_2/R_1`` in {0.01, 0.1, 1}, ``R_2/R_1`` in {0.1, 1, 10}) on the same validation
draws: each weight run on the first draw, the best three on the second too, the lowest mean of
those three. Every validation is reported against it (``ratio_to_achievable``). The draws are
replayed exactly (on the ideal plant the replay reproduces the tuning run's own validation
metrics); on the hardware-like plant the load-cell noise is not replayed, which moves a metric by
a few percent.

Peers: ``bayes_opt`` (bayesian-optimization with its defaults on log10-scaled bounds),
``bayes_opt_log`` (the same modelling log(metric)), ``optuna_tpe`` (TPE, 3 start-up trials),
``random`` (uniform in the log box); and ``reference``: the fixed weights Q = (1e4, 0.1, 1e4),
R = (1, 1), validated only. Reported per method and grid: pass rate (validation <= 0.1 and <= 0.2 x
the median of the first 3 evaluations), median validation and validation / achievable, the share
of cases at or below 1e-4 and within 2x achievable, and the share of evaluations capped or aborted.
The peers are in the ``bench`` extra.

Run: ``bilateral bench tuner`` (about 15 minutes on 2 cores) or ``python benchmarks/bench_tuner.py
[--grid sim|hw|hw-benign]... [--no-peers] [--json PATH]`` (``--no-peers``: the scenario's tuner, the
fixed reference and the grid only; ``--grid hw --no-peers`` takes about 3 minutes).
"""

from __future__ import annotations

import json
import math
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np
from joblib import Parallel, delayed

from bilateral.campaigns import Campaign, build_campaign, execute, load_campaign
from bilateral.experiments import load_scenario
from bilateral.experiments.ch2 import mpc as ch2
from bilateral.experiments.ch2.tuning import weight_grid
from bilateral.experiments.driver import RunContext
from bilateral.experiments.result import NullReporter, machine_info

SLOW = True
RELIABILITY = Path(__file__).resolve().parents[1] / "campaigns" / "ch2-tuner-reliability.toml"


GRIDS = ("sim", "hw", "hw-benign")


def grids(only: tuple[str, ...] = ("sim", "hw")) -> dict[str, Campaign]:
    """The reliability grid: the campaign file's 24 simulation cases (``sim``), seeds 0-3 of the
    calibrated hardware-like plant (``hw``) and, by name only, of the benign one (``hw-benign``)."""
    out: dict[str, Campaign] = {}
    for name in only:
        if name == "sim":
            out[name] = load_campaign(RELIABILITY)
        else:
            scenario = "ch2-autotune-hw" if name == "hw" else "ch2-autotune-hw-benign"
            out[name] = build_campaign(scenario, fixed=[], grid={}, seeds=(0, 1, 2, 3), collect=["validation.metric"])
    return out


LOG_LOW = np.log10([1.0, 1e-3, 1.0, 1.0, 1.0])  # the bounds (2.28) on a log scale (zero lower bounds raised)
LOG_HIGH = np.log10([1e4, 10.0, 1e4, 1e3, 1e3])
REFERENCE = np.array([1e4, 0.1, 1e4, 1.0, 1.0])


class Case:
    """One scenario, plant and seed: a fresh set-up per method, so every method sees the same draws."""

    def __init__(self, scenario: str, overrides: list[str], seed: int) -> None:
        self.loaded = load_scenario(scenario, overrides, seed)
        self.sc = self.loaded.scenario
        self.budget = self.sc.tuning.n_trials

    def session(self) -> tuple[Any, Any]:
        """``(evaluate, validate)``: each call runs the next operator draw from rest."""
        _, run = self._runner()
        tun = self.sc.tuning
        return (lambda phi: run(phi, tun.trial_duration)), (lambda phi: run(phi, tun.validation_duration))

    def validator(self) -> Any:
        """``validate(phi, j)``: ``phi`` on validation draw ``j`` (the draws after the trials')."""
        setup, run = self._runner()
        rng = setup.rng_operator
        for _ in range(self.budget):
            setup.operator.draw(rng)
        state = rng.bit_generator.state

        def on_draw(phi: np.ndarray, j: int) -> float:
            rng.bit_generator.state = state
            for _ in range(j):
                setup.operator.draw(rng)
            return float(run(phi, self.sc.tuning.validation_duration))

        return on_draw

    def _runner(self) -> tuple[Any, Any]:
        """A fresh set-up at rest and ``run(phi, duration)``: one trial from rest on its next draw."""
        setup = ch2.build(self.sc)
        setup.system.reset()
        ctx = RunContext(self.loaded.experiment, self.sc, None, NullReporter(), False)
        tun = self.sc.tuning

        def run(phi: np.ndarray, duration: float) -> float:
            metric = ch2.run_trial(ctx, setup, np.asarray(phi, dtype=float), duration, tun.transient, name="x").metric
            ctx.trajectories.clear()
            return metric

        return setup, run


def _log_box(x: Any) -> np.ndarray:
    return np.asarray(10.0 ** (LOG_LOW + np.asarray(x) * (LOG_HIGH - LOG_LOW)))


def run_bayes_opt(case: Case, evaluate: Any, rng: np.random.Generator, log_metric: bool) -> np.ndarray:
    from bayes_opt import BayesianOptimization

    names = [f"x{i}" for i in range(5)]
    opt = BayesianOptimization(f=None, pbounds={n: (0.0, 1.0) for n in names}, random_state=int(rng.integers(2**31)),
                               verbose=0, allow_duplicate_points=True)  # fmt: skip
    for _ in range(case.budget):
        p = opt.suggest()
        m = evaluate(_log_box([p[n] for n in names]))
        opt.register(p, -math.log(max(m, 1e-12)) if log_metric else -m)
    best = opt.max["params"]
    return _log_box([best[n] for n in names])


def run_optuna(case: Case, evaluate: Any, rng: np.random.Generator) -> np.ndarray:
    import optuna

    optuna.logging.set_verbosity(optuna.logging.WARNING)
    sampler = optuna.samplers.TPESampler(n_startup_trials=3, seed=int(rng.integers(2**31)))
    study = optuna.create_study(sampler=sampler)
    for _ in range(case.budget):
        trial = study.ask()
        x = [trial.suggest_float(f"x{i}", 0.0, 1.0) for i in range(5)]
        study.tell(trial, evaluate(_log_box(x)))
    return _log_box([study.best_params[f"x{i}"] for i in range(5)])


def run_random(case: Case, evaluate: Any, rng: np.random.Generator) -> np.ndarray:
    best, best_m = REFERENCE, math.inf
    for _ in range(case.budget):
        phi = _log_box(rng.uniform(size=5))
        m = evaluate(phi)
        if m < best_m:
            best, best_m = phi, m
    return best


PEERS = {
    "bayes_opt": lambda c, e, r: run_bayes_opt(c, e, r, False),
    "bayes_opt_log": lambda c, e, r: run_bayes_opt(c, e, r, True),
    "optuna_tpe": run_optuna,
    "random": run_random,
}


def in_bounds(phi: np.ndarray) -> bool:
    """Whether weights with the ratios of ``phi`` lie inside (2.28): ``Q_i / min(R) <= Q_high,i``."""
    return bool(np.all(phi[:3] / min(phi[3], phi[4]) <= np.array([1e4, 10.0, 1e4]) * (1 + 1e-12)))


def achievable(on_draw: Any) -> dict[str, Any]:
    """The best of the fixed grid (``ch2.tuning.weight_grid``) on a case's validation draws
    (``on_draw``, :meth:`Case.validator`), screened on the first; ``in_bounds``: the same over the
    grid's weights whose ratios (2.28) reaches (66 of 81: ``R_2 / R_1 = 0.1`` with ``Q_i / R_1 = 1e4``
    has ``Q_i / R_2 = 1e5``)."""
    grid = weight_grid()
    first = sorted((on_draw(phi, 0), i, phi) for i, phi in enumerate(grid))
    second: dict[int, float] = {}

    def best_of(rows: list[Any]) -> tuple[float, int, np.ndarray]:
        for _, i, phi in rows[:3]:
            if i not in second:
                second[i] = on_draw(phi, 1)
        return min((0.5 * (m + second[i]), i, phi) for m, i, phi in rows[:3])

    best, inside = best_of(first), best_of([r for r in first if in_bounds(r[2])])
    return {"metric": best[0], "phi": best[2].tolist(), "n_weights": len(grid),
            "in_bounds": {"metric": inside[0], "phi": inside[2].tolist(),
                          "n_weights": sum(in_bounds(phi) for phi in grid)}}  # fmt: skip


def peers_case(scenario: str, overrides: list[str], seed: int, peers: tuple[str, ...] = tuple(PEERS)) -> dict[str, Any]:
    """Every peer (or those named), the fixed reference and the achievable grid on one case."""
    case = Case(scenario, overrides, seed)
    cap = case.sc.tuning.metric_cap
    out: dict[str, Any] = {"scenario": scenario, "overrides": overrides, "seed": seed}
    for name, method in ((n, PEERS[n]) for n in peers):
        seen: list[float] = []
        evaluate, validate = case.session()

        def counted(phi: np.ndarray, evaluate: Any = evaluate, seen: list[float] = seen) -> float:
            seen.append(evaluate(phi))
            return seen[-1]

        t0 = time.perf_counter()
        phi = method(case, counted, np.random.default_rng(seed))
        metrics = [float(validate(phi)) for _ in range(2)]
        out[name] = {"validation": float(np.mean(metrics)), "metrics": metrics, "phi": np.asarray(phi).tolist(),
                     "initial_median": float(np.median(seen[:3])), "n_capped": int(sum(m >= cap for m in seen)),
                     "n_aborted": 0, "n_evaluations": len(seen), "wall_time_s": time.perf_counter() - t0}  # fmt: skip
    on_draw = case.validator()
    out["reference"] = {"validation": float(np.mean([on_draw(REFERENCE, j) for j in range(2)]))}
    out["achievable"] = achievable(on_draw)
    return out


def tuner_campaign(campaign: Campaign, out: Path) -> list[dict[str, Any]]:
    """The scenario's tuner over one grid, through the campaign engine: one row per case."""
    run = execute(campaign, out, trajectories=False)
    rows = []
    for r in run.rows:
        s = json.loads((out / r["id"] / "summary.json").read_text())
        rows.append({"overrides": r["overrides"], "seed": r["seed"], "status": s["status"],
                     "validation": s["validation"]["metric"], "metrics": s["validation"]["metrics"],
                     "phi": s["gp_minimizer"]["phi"], "initial_median": float(np.median(s["initial_metrics"])),
                     "n_capped": s["n_capped_trials"], "n_aborted": s["n_aborted_trials"],
                     "n_evaluations": len(s["trials"]), "wall_time_s": r["wall_time_s"]})  # fmt: skip
    return rows


def summarise(cases: list[dict[str, Any]], peers: tuple[str, ...] = tuple(PEERS)) -> dict[str, Any]:
    out = {}
    ach = np.array([c["achievable"]["metric"] for c in cases])
    for name in ["bilateral", *peers, "reference"]:
        v = np.array([c[name]["validation"] for c in cases])
        res = {
            "median_validation": float(np.median(v)),
            "median_ratio_to_achievable": float(np.median(v / ach)),
            "share_at_or_below_1e-4": float(np.mean(v <= 1e-4)),
            "share_within_2x_achievable": float(np.mean(v <= 2.0 * ach)),
        }
        if name != "reference":
            init = np.array([c[name]["initial_median"] for c in cases])
            n_eval = sum(c[name]["n_evaluations"] for c in cases)
            res["n_passed"] = int(np.sum((v <= 0.1) & (v <= 0.2 * init)))
            res["pass_rate"] = res["n_passed"] / len(cases)
            res["capped_share"] = sum(c[name]["n_capped"] for c in cases) / n_eval
            res["capped_or_aborted_share"] = sum(c[name]["n_capped"] + c[name]["n_aborted"] for c in cases) / n_eval
        out[name] = res
    inside = np.array([c["achievable"]["in_bounds"]["metric"] for c in cases])
    v = np.array([c["bilateral"]["validation"] for c in cases])
    out["bilateral"]["share_within_2x_achievable_in_bounds"] = float(np.mean(v <= 2.0 * inside))
    out["achievable"] = {"median": float(np.median(ach)), "median_in_bounds": float(np.median(inside))}
    return out


def table(methods: dict[str, dict[str, Any]], n_cases: dict[str, int]) -> dict[str, Any]:
    cols = [
        "grid",
        "method",
        "passed",
        "median val.",
        "median / achievable",
        "<= 1e-4",
        "<= 2x achievable",
        "capped or aborted",
    ]
    rows = []
    for grid, by_method in methods.items():
        for name, m in by_method.items():
            if name == "achievable":
                continue
            tuned = "pass_rate" in m  # the fixed reference is validated only
            rows.append([grid, name, f"{m['n_passed']}/{n_cases[grid]}" if tuned else "-",
                         f"{m['median_validation']:.2e}", f"{m['median_ratio_to_achievable']:.2f}",
                         f"{m['share_at_or_below_1e-4']:.0%}", f"{m['share_within_2x_achievable']:.0%}",
                         f"{m['capped_or_aborted_share']:.1%}" if tuned else "-"])  # fmt: skip
    return {"title": "tuner reliability (validation from rest on two draws)", "columns": cols, "rows": rows}


def run(jobs: int = 2, only: tuple[str, ...] = ("sim", "hw"), peers: tuple[str, ...] = tuple(PEERS)) -> dict[str, Any]:
    """The grids ``only`` (of :data:`GRIDS`), with the peers ``peers`` (none: the tuner, the fixed
    reference and the achievable grid only)."""
    t0 = time.perf_counter()
    cases: dict[str, list[dict[str, Any]]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        for grid, campaign in grids(only).items():
            tuned = tuner_campaign(campaign, Path(tmp) / grid)
            points = [(campaign.scenario, r["overrides"], r["seed"], peers) for r in tuned]
            done = Parallel(n_jobs=jobs)(delayed(peers_case)(*p) for p in points)
            cases[grid] = [{**p, "bilateral": t} for p, t in zip(done, tuned, strict=True)]
    methods = {grid: summarise(c, peers) for grid, c in cases.items()}
    if len(cases) > 1:
        methods["all"] = summarise([c for g in cases.values() for c in g], peers)
    return {
        "name": "tuner",
        "machine": machine_info(),
        "methods": methods,
        "table": table(methods, {g: len(c) for g, c in cases.items()} | {"all": sum(map(len, cases.values()))}),
        "cases": cases,
        "wall_time_s": time.perf_counter() - t0,
        "note": "identical objective, budget and draws for every method; validation from rest on two draws",
    }


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--grid", action="append", choices=GRIDS, help="grids to run (default: sim and hw)")
    parser.add_argument("--no-peers", action="store_true", help="the scenario's tuner and the grid only")
    parser.add_argument("--json", help="write the whole record here")
    args = parser.parse_args()
    record = run(only=tuple(args.grid or ("sim", "hw")), peers=() if args.no_peers else tuple(PEERS))
    if args.json:
        Path(args.json).write_text(json.dumps(record, indent=1))
    print(json.dumps(record["methods"], indent=2))
