"""The chapter-3 Monte Carlo check: many single runs of the tube MPC, each ``bilateral run`` in a worker.

``bilateral run ch3-montecarlo`` (``runs > 1``) writes the resolved scenario to
``OUT/montecarlo/scenario.toml`` and runs ``runs`` single runs of it through the
campaign engine's worker function: run ``i`` has seed ``seed + i``, the first four
take the vertices of ``Theta_0``, the others draw ``theta*`` in it, and the last
``adversarial_fraction`` of them have adversarial disturbances. It also writes
``OUT/montecarlo/campaign.toml`` with the same points, so that ``bilateral sweep``
on that file gives the same answers for the same seeds.
"""

from __future__ import annotations

import tempfile
from pathlib import Path
from typing import Any

from bilateral.experiments.config import scenario_toml, toml_document, toml_value
from bilateral.experiments.driver import (
    STATUS_REFUSED,
    RunContext,
    RunTask,
    execute_task,
    lost_result,
    run_id,
    warm_up,
)
from bilateral.parallel import WorkerLost, run_parallel

PER_RUN_KEYS = (
    "status",
    "error",
    "max_constraint_violation",
    "n_infeasible",
    "n_solver_failures",
    "n_solver_retries",
    "n_fallback",
    "theta_always_in_set",
    "theta_always_in_used_set",
    "n_sml_empty",
    "closest_approach",
    "theta_true",
)


def montecarlo_rows(sc: Any) -> list[dict[str, Any]]:
    """The swept values of each run: its seed, where ``theta*`` comes from, adversarial or not."""
    n_adv = int(round(sc.adversarial_fraction * sc.runs))
    return [
        {
            "seed": sc.seed + i,
            "env.theta_draw": "vertex" if i < 4 else "uniform",
            "env.vertex": i if i < 4 else 0,
            "disturbance.adversarial": i >= sc.runs - n_adv,
        }
        for i in range(sc.runs)
    ]


def montecarlo_tasks(sc: Any, scenario_file: Path, folder: Path, trajectories: bool) -> list[RunTask]:
    """The runs as worker tasks, with the same overrides, in the same order, as the campaign file
    of :func:`montecarlo_campaign_table` makes them (so their ids agree)."""
    text = scenario_file.read_text()
    tasks = []
    for row in montecarlo_rows(sc):
        overrides = ("runs=1", *(f"{k}={toml_value(v)}" for k, v in row.items() if k != "seed"))
        rid = run_id(text, overrides, row["seed"])
        tasks.append(RunTask(rid, str(scenario_file), overrides, row["seed"], str(folder / rid), trajectories))
    return tasks


def montecarlo_campaign_table(sc: Any) -> dict[str, Any]:
    """The Monte Carlo as a campaign file (``bilateral sweep`` on it reruns the same runs)."""
    rows = montecarlo_rows(sc)
    return {
        "campaign": {"scenario": "scenario.toml"},
        "set": {"runs": 1},
        "zip": {k: [r[k] for r in rows] for k in rows[0]},
    }


def run_montecarlo(sc: Any, ctx: RunContext) -> None:
    """``runs`` single runs; the worst case and counts over them into ``ctx.summary``."""
    with tempfile.TemporaryDirectory() as tmp:
        folder = (ctx.out_dir if ctx.out_dir is not None else Path(tmp)) / "montecarlo"
        folder.mkdir(parents=True, exist_ok=True)
        scenario_file = folder / "scenario.toml"
        scenario_file.write_text(scenario_toml(sc))
        (folder / "campaign.toml").write_text(toml_document(montecarlo_campaign_table(sc)))
        tasks = montecarlo_tasks(sc, scenario_file, folder, ctx.save_trajectories and ctx.out_dir is not None)
        index = {t.id: i for i, t in enumerate(tasks)}
        warm_up(tasks[0])
        results: dict[int, dict[str, Any]] = {}
        for job_id, res in run_parallel(execute_task, tasks):
            i = index[job_id]
            results[i] = lost_result(tasks[i], res.message) if isinstance(res, WorkerLost) else res
            ctx.reporter.advance(f"run {len(results)}/{sc.runs}")
    rows = montecarlo_rows(sc)
    per_run = [
        {
            "run": i,
            "seed": tasks[i].seed,
            "id": tasks[i].id,
            "adversarial": rows[i]["disturbance.adversarial"],
            **{k: results[i]["summary"].get(k) for k in PER_RUN_KEYS},
        }
        for i in sorted(results)
    ]
    ctx.summary.update(montecarlo_results(per_run))
    ctx.summary["campaign"] = {"folder": "montecarlo", "file": "montecarlo/campaign.toml"}
    unfinished = [p["run"] for p in per_run if p["status"] in ("failed", STATUS_REFUSED)]
    if unfinished:
        ctx.flag(
            "degraded",
            f"{len(unfinished)} of {sc.runs} runs did not finish ({unfinished[:5]}): the check is incomplete",
        )
    s = ctx.summary
    if s["n_fallback"] or s["n_infeasible"]:
        ctx.flag("degraded", f"{s['n_infeasible']} infeasible QPs and {s['n_fallback']} fallbacks over the runs")


def montecarlo_results(summaries: list[dict[str, Any]]) -> dict[str, Any]:
    """Worst case and counts over the per-run summaries of a Monte Carlo check."""
    done = [m for m in summaries if m.get("status", "ok") not in ("failed", STATUS_REFUSED)]
    viol = [(m["max_constraint_violation"], m) for m in done if m["max_constraint_violation"] is not None]
    worst = max(viol, key=lambda vm: vm[0])[1] if viol else (done[0] if done else {"run": None, "seed": None})
    return {
        "runs": len(summaries),
        "n_finished": len(done),
        "n_violations": int(sum(v > 0 for v, _ in viol)),
        "max_constraint_violation": float(max(v for v, _ in viol)) if viol else None,
        "n_infeasible": int(sum(m["n_infeasible"] for m in done)),
        "n_solver_failures": int(sum(m["n_solver_failures"] for m in done)),
        "n_solver_retries": int(sum(m.get("n_solver_retries", 0) for m in done)),
        "n_fallback": int(sum(m["n_fallback"] for m in done)),
        "n_containment_failures": int(sum(not m["theta_always_in_set"] for m in done)),
        # runs in which some step's QP was built for a set without theta* (the guarantee's premise)
        "n_used_set_failures": int(sum(m["theta_always_in_used_set"] is False for m in done)),
        "worst_run": {
            "id": worst["run"],
            "seed": worst["seed"],
            "max_constraint_violation": worst.get("max_constraint_violation"),
        },
        "per_run": summaries,
    }
