"""Benchmark: the wake latency of a 1 kHz paced loop, with and without each real-time option.

Variants (2000 periods each, the same light work every period: a 4x4 solve):

* ``plain``: ``time.sleep`` to each absolute deadline, normal scheduling, collector on (the baseline);
* ``spin``: sleep until 300 us before the deadline, then spin;
* ``spin+gc``: and ``gc.freeze()`` for the loop's duration;
* ``spin+fifo``: spin and SCHED_FIFO priority 80 (falls back, with a warning, where not permitted);
* ``all``: spin, SCHED_FIFO, ``gc.freeze()`` and the loop pinned to the last CPU (the default of
  ``bilateral run --realtime`` but for the pinning).

The step time reported is the wake latency [us] (how late each period started); the ratio is
the baseline's p99 over this variant's p99 (above 1: the options pay off). Each variant also
reports its overrun fraction and the scheduler it was granted. The machine is shared: read the
ratios and percentiles, not single values.

Run: ``bilateral bench loop`` or ``python benchmarks/bench_loop.py``.
"""

from __future__ import annotations

import json
import os
import warnings

import numpy as np

from bilateral.experiments.result import machine_info
from bilateral.runtime import LoopSettings, RealtimeLoop, RealtimeWarning

N_PERIODS = 2000
PERIOD = 1e-3


def variants() -> dict[str, LoopSettings]:
    last_cpu = (os.cpu_count() or 1) - 1
    return {
        "plain": LoopSettings.plain(PERIOD),
        "spin": LoopSettings(PERIOD, priority=0, gc="none"),
        "spin+gc": LoopSettings(PERIOD, priority=0, gc="freeze"),
        "spin+fifo": LoopSettings(PERIOD, priority=80, gc="none"),
        "all": LoopSettings(PERIOD, priority=80, gc="freeze", cpu=last_cpu),
    }


def measure(settings: LoopSettings) -> dict:
    A = np.eye(4) * 2.0 + 0.1
    b = np.ones(4)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RealtimeWarning)
        stats = RealtimeLoop(settings, lambda k: np.linalg.solve(A, b)).run(N_PERIODS)
    summary = stats.summary()
    summary["late_over_100us_fraction"] = float(np.mean(np.asarray(stats.wake_us) > 100.0))
    return summary


def run() -> dict:
    loops = {name: measure(s) for name, s in variants().items()}
    wake = {n: {k: v for k, v in s["wake_latency_us"].items() if k != "histogram"} for n, s in loops.items()}
    this = wake["all"]
    return {
        "name": "loop",
        "machine": machine_info(),
        "step_time_us": this,
        "baselines": {n: w for n, w in wake.items() if n != "all"},
        "ratio_to_baseline": {n: w["p99"] / max(this["p99"], 1e-3) for n, w in wake.items() if n != "all"},
        "ratio_basis": "p99 wake latency, baseline over 'all'",
        "late_over_100us_fraction": {n: s["late_over_100us_fraction"] for n, s in loops.items()},
        "overrun_fraction": {n: s["overrun_fraction"] for n, s in loops.items()},
        "scheduler": {n: s["scheduler"] for n, s in loops.items()},
        "n_periods": N_PERIODS,
        "period_s": PERIOD,
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=2))
