"""Benchmark: adaptive tube MPC step time in ch3-sim1, rebuilds off the hot path against in the step,
cvxpy on the same QP, and the SML update.

* ``this``: ``AdaptiveTubeMPC.step()`` over the closed loop of ``ch3-sim1`` (SML from 1.5 s, LMS
  from 0 s), learning updates and swaps included, with ``mpc.rebuild = "async"``: the new rows and
  cost are built on the worker thread between steps and swapped in when ready;
* ``sync``: the same loop with ``mpc.rebuild = "sync"``: every rebuild inside the step that asks for
  it (what the controller did before the double buffer);
* ``deterministic``: the same loop with the swaps ``mpc.rebuild_delay`` steps after each request
  (the experiments' mode), reported beside them;
* ``cvxpy``: the same QP (unscaled) solved by cvxpy/Clarabel at a subset of the states of an unpaced
  run, in the same process;
* ``unpaced_plain_steps_us`` and ``paced_plain_steps_us``: the steps that neither asked for nor swapped
  in a problem, back to back and in the paced synchronous loop (no worker thread), and their ratios:
  what pacing alone costs a step on this machine (a thread that sleeps between steps may wake on
  cold caches);
* ``sml_update_us``: ``SetMembershipLearner.update`` alone (exact 2-D clipping, compiled), and
  ``sml_update_lp_us``: the same with 2p HiGHS LPs (reported apart from the step baselines).

The three closed loops run as the controller runs on a device: paced at ``Ts`` (5 ms) by the
library's real-time loop (:class:`~bilateral.runtime.loop.Pacer`: ``SCHED_FIFO`` where granted,
absolute deadlines), one after the other in this process, so that the worker thread builds in the
time between steps. Each mode's record holds its step times over every step, over the steps that
swapped a problem in, the main thread's CPU time in each step (``step_cpu_us``: the step's own work,
without the waits of a loaded machine), the numbers of requests, swaps, new rows and rows built
inside a step (``forced``), the steps from a request to its swap, and the loop's wake latency.

The ``sync`` and ``async`` loops then run again paced at 1 kHz (``modes_1khz``): the same controller
and plant (the model's period is still 5 ms), stepped every 1 ms, the period that the targets are a
quarter of and equal to. On a machine where a thread that sleeps between steps wakes on cold caches,
the longer the sleep, the slower the step that follows it, so the two periods are reported apart.

Targets (a quarter of a 1 kHz period): with the asynchronous rebuild, step p99 <= 250 us and max
<= 1 ms over the whole run, at 5 ms (``step_p99``, ``step_max``) and at 1 kHz (``step_p99_1khz``,
``step_max_1khz``); SML update median <= 50 us.

Run: ``bilateral bench tube`` or ``python benchmarks/bench_tube.py [--json PATH]``.
"""

from __future__ import annotations

import json
import sys
import time
from dataclasses import replace

import numpy as np

from bilateral.experiments import load_scenario
from bilateral.experiments.ch3.tube import build_design, timing_loop
from bilateral.experiments.result import machine_info, seconds_summary, timing_summary
from bilateral.learning.sml import SetMembershipLearner
from bilateral.runtime.loop import LoopSettings, Pacer
from bilateral.sim.simulator import run_closed_loop

TARGET_P99_US, TARGET_MAX_US = 250.0, 1000.0


class _CpuTimed:
    """The controller, with the CPU time of its thread in each ``step`` recorded: the work of the step
    alone, without the waits that a loaded machine adds to its wall time."""

    def __init__(self, ctrl: object) -> None:
        self.ctrl, self.cpu_us = ctrl, []

    @property
    def diagnostics(self) -> object:
        return self.ctrl.diagnostics  # type: ignore[attr-defined]

    def step(self, obs: np.ndarray) -> np.ndarray:
        c0 = time.thread_time_ns()
        u = self.ctrl.step(obs)  # type: ignore[attr-defined]
        self.cpu_us.append((time.thread_time_ns() - c0) * 1e-3)
        return u


def paced_run(mode: str, overrides: tuple[str, ...] = (), period: float | None = None) -> dict:
    """One closed loop of ch3-sim1 with ``mpc.rebuild = mode``, paced at ``period`` [s] (default: the
    scenario's ``Ts``): the step times and swaps."""
    sc = load_scenario("ch3-sim1", [f"mpc.rebuild={mode}", *overrides]).scenario
    ctrl, plant, n = timing_loop(sc)
    timed = _CpuTimed(ctrl)
    with Pacer(LoopSettings(period=sc.mpc.Ts if period is None else period)) as pacer:
        traj = run_closed_loop(plant, timed, n, pacer=pacer).trajectory()
    t_us, cpu_us = traj["step_time_us"], np.asarray(timed.cpu_us)
    swapped, req = traj["swapped"], traj["rebuild_requested"]
    pid = traj["problem_id"]
    latency = [
        int(np.argmax(pid[k:] > pid[k - 1 if k else 0])) for k in np.flatnonzero(req) if np.any(pid[k:] > pid[k])
    ]
    return {
        "mode": mode,
        "period_s": pacer.settings.period,
        "step_time_us": timing_summary(t_us),
        "swap_steps_us": timing_summary(t_us[swapped]),
        "other_steps_us": timing_summary(t_us[~swapped]),
        "step_cpu_us": timing_summary(cpu_us),
        "swap_steps_cpu_us": timing_summary(cpu_us[swapped]),
        "n_steps": int(len(t_us)),
        "n_requests": int(req.sum()),
        "n_swaps": int(swapped.sum()),
        "n_new_rows": int(traj["rebuilt"].sum()),
        "n_forced": int(traj["rebuild_forced"].sum()),
        "steps_request_to_swap": {"median": float(np.median(latency)), "max": int(max(latency))} if latency else None,
        "theta_always_in_used_set": bool(
            np.all(
                (traj["used_lower"] <= traj["theta_true"] + 1e-9) & (traj["theta_true"] <= traj["used_upper"] + 1e-9)
            )
        ),
        "loop": {k: pacer.stats.summary()[k] for k in ("wake_latency_us", "n_overruns", "scheduler")},
    }


def unpaced_cvxpy(n_cvxpy: int) -> tuple[dict, float, list, int, int, dict]:
    """ch3-sim1 back to back (synchronous rebuilds), with cvxpy on the very QP of some steps, and the
    times of its steps that neither asked for nor swapped in a problem (the plain steps)."""
    sc = load_scenario("ch3-sim1", ["mpc.rebuild=sync"]).scenario
    ctrl, plant, n = timing_loop(sc)
    perf = time.perf_counter
    transitions = []
    compare_at = set(np.linspace(1, n - 1, n_cvxpy).astype(int).tolist())
    cvx_times, max_rel, plain = [], 0.0, []
    for k in range(n):
        obs = plant.observe()
        x, f = obs[:4], float(obs[4])
        t0 = perf()
        u = ctrl.step(obs)
        if not (ctrl.diagnostics.swapped or ctrl.diagnostics.rebuild_requested):
            plain.append((perf() - t0) * 1e6)
        if k in compare_at:  # cvxpy on the very QP this step solved (outside the timed step)
            t0 = perf()
            ref = ctrl.solve_unscaled_reference(x, f)
            cvx_times.append(perf() - t0)
            sol, xi = ctrl.solve(x, f)
            if sol.ok:
                V, Vr = xi[: 2 * sc.mpc.N], ref[: 2 * sc.mpc.N]
                max_rel = max(max_rel, float(np.max(np.abs(V - Vr)) / max(1e-12, np.max(np.abs(Vr)))))
        plant.advance(u)
        transitions.append((x.copy(), u.copy(), f, plant.x.copy()))
    rows, n_vars = int(ctrl.rows.A.shape[0]), int(ctrl.n)
    return seconds_summary(cvx_times), max_rel, transitions, rows, n_vars, timing_summary(np.asarray(plain))


def run(n_cvxpy: int = 40) -> dict:
    sc = load_scenario("ch3-sim1").scenario
    model, design = build_design(sc)
    cvx, max_rel, transitions, n_rows, n_vars, unpaced = unpaced_cvxpy(n_cvxpy)  # also warms every cache
    perf = time.perf_counter
    out = {}  # the SML update on its own, over the same transitions
    for method in ("clip", "lp"):
        sml = SetMembershipLearner(
            model, design.theta0, design.disturbance, replace(sc.sml, box_method=method), design.scale
        )
        ts = []
        for xa, ua, fa, xb in transitions[: 300 if method == "clip" else 100]:
            t0 = perf()
            sml.update(xa, ua, fa, xb)
            ts.append(perf() - t0)
        out[method] = seconds_summary(ts)
    # the baseline first, then the worker modes (the worker thread starts inside a paced loop)
    modes = {m: paced_run(m) for m in ("sync", "async", "deterministic")}
    this, sync = modes["async"]["step_time_us"], modes["sync"]["step_time_us"]
    at_1khz = {m: paced_run(m, period=1e-3) for m in ("sync", "async")}
    fast, fast_sync = at_1khz["async"]["step_time_us"], at_1khz["sync"]["step_time_us"]
    baselines = {"sync": sync, "deterministic": modes["deterministic"]["step_time_us"], "cvxpy": cvx}
    return {
        "name": "tube",
        "machine": machine_info(),
        "step_time_us": this,
        "baselines": baselines,
        "ratio_to_baseline": {k: v["median"] / this["median"] for k, v in baselines.items()},
        "ratio_p99_sync_to_async": sync["p99"] / this["p99"],
        # what pacing costs the same plain steps on this machine (no rebuild, no worker thread)
        "unpaced_plain_steps_us": unpaced,
        "paced_plain_steps_us": modes["sync"]["other_steps_us"],
        "paced_over_unpaced_plain_median": modes["sync"]["other_steps_us"]["median"] / unpaced["median"],
        "paced_over_unpaced_plain_p99": modes["sync"]["other_steps_us"]["p99"] / unpaced["p99"],
        "ratio_max_sync_to_async": sync["max"] / this["max"],
        "modes": modes,
        "step_time_us_1khz": fast,
        "ratio_p99_sync_to_async_1khz": fast_sync["p99"] / fast["p99"],
        "ratio_max_sync_to_async_1khz": fast_sync["max"] / fast["max"],
        "modes_1khz": at_1khz,
        "sml_update_us": out["clip"],
        "sml_update_lp_us": out["lp"],
        "sml_speedup_exact_vs_lp": out["lp"]["median"] / out["clip"]["median"],
        "n_steps": modes["async"]["n_steps"],
        "n_rows": n_rows,
        "n_variables": n_vars,
        "max_rel_difference_to_cvxpy": max_rel,
        "targets": {"step_p99_us": TARGET_P99_US, "step_max_us": TARGET_MAX_US, "sml_update_median_us": 50.0},
        "targets_met": {
            "step_p99": this["p99"] <= TARGET_P99_US,
            "step_max": this["max"] <= TARGET_MAX_US,
            "step_p99_1khz": fast["p99"] <= TARGET_P99_US,
            "step_max_1khz": fast["max"] <= TARGET_MAX_US,
            "sml_update_median": out["clip"]["median"] <= 50.0,
        },
    }


if __name__ == "__main__":
    record = run()
    print(json.dumps(record, indent=2))
    if "--json" in sys.argv:
        with open(sys.argv[sys.argv.index("--json") + 1], "w") as fh:
            json.dump({"benchmarks": [record]}, fh, indent=2)
