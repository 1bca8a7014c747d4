"""What pacing costs a controller's step on this machine: the same tube MPC step unpaced and paced.

    python scripts/measure_paced_overhead.py [--repeat N] [--json PATH]

Runs the closed loop of ``ch3-sim1`` (``mpc.rebuild = "sync"``: no worker thread) in the same
process, first as fast as it goes, then paced at its 5 ms period by the library's real-time loop
(:class:`~bilateral.runtime.loop.Pacer`) with its default options and with each option taken back
(no ``SCHED_FIFO``, no garbage-collector freeze, no 100 us switch interval, all three, a spin
through the whole period instead of a sleep, pinned to the last CPU, pinned and spinning), then
unpaced again; ``--repeat`` times in all.

Printed and written to ``--json`` (default ``runs/paced-overhead-<time>.json``): for each variant
the median and p99 of the step time over the steps that neither requested nor swapped a problem
(the plain solve), its median and p99 of the learning part of the step (SML and LMS updates), and
the ratio of each paced median to the unpaced one of the same repetition. On a machine where a
thread that sleeps between steps wakes on cold caches (or on a virtual CPU the host ran something
else on), a paced step costs more than an unpaced one whatever the loop's options; a step's budget
under pacing is then its unpaced time times that ratio.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path

import numpy as np

from bilateral.experiments import load_scenario
from bilateral.experiments.ch3.tube import timing_loop
from bilateral.runtime.loop import LoopSettings, Pacer
from bilateral.sim.simulator import run_closed_loop

T = 0.005
VARIANTS: dict[str, LoopSettings | None] = {
    "unpaced": None,
    "paced": LoopSettings(period=T),
    "paced, no SCHED_FIFO": LoopSettings(period=T, priority=0),
    "paced, no gc freeze": LoopSettings(period=T, gc="none"),
    "paced, no switch interval": LoopSettings(period=T, switch_interval_us=0.0),
    "paced, none of the three": LoopSettings(period=T, priority=0, gc="none", switch_interval_us=0.0),
    "paced, spinning the whole period": LoopSettings(period=T, spin_us=T * 1e6),
    "paced, pinned to the last CPU": LoopSettings(period=T, cpu=(os.cpu_count() or 1) - 1),
    "paced, pinned and spinning": LoopSettings(period=T, cpu=(os.cpu_count() or 1) - 1, spin_us=T * 1e6),
}


def run(settings: LoopSettings | None) -> dict:
    """One closed loop of ch3-sim1: the plain steps' times and the learning part of every step [us]."""
    ctrl, plant, n = timing_loop(load_scenario("ch3-sim1", ["mpc.rebuild=sync"]).scenario)
    learn_us: list[float] = []
    learn = ctrl._learn

    def timed(*args: object) -> tuple[bool, bool]:
        t0 = time.perf_counter()
        out = learn(*args)
        learn_us.append((time.perf_counter() - t0) * 1e6)
        return out

    ctrl._learn = timed  # type: ignore[method-assign]
    if settings is None:
        traj = run_closed_loop(plant, ctrl, n).trajectory()
    else:
        with Pacer(settings) as pacer:
            traj = run_closed_loop(plant, ctrl, n, pacer=pacer).trajectory()
    plain = ~(traj["rebuild_requested"] | traj["swapped"])
    steps, learning = traj["step_time_us"][plain], np.asarray(learn_us)
    return {
        "step_us": {"median": float(np.median(steps)), "p99": float(np.percentile(steps, 99))},
        "learning_us": {"median": float(np.median(learning)), "p99": float(np.percentile(learning, 99))},
        "solve_us": {"median": float(np.median(traj["solve_time_us"][plain]))},
        "n_plain_steps": int(plain.sum()),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=1)
    ap.add_argument("--json", type=Path, default=None)
    args = ap.parse_args()
    reps = []
    for _ in range(args.repeat):
        rep = {name: run(s) for name, s in VARIANTS.items()}
        rep["unpaced again"] = run(None)
        base = 0.5 * (rep["unpaced"]["step_us"]["median"] + rep["unpaced again"]["step_us"]["median"])
        for name, r in rep.items():
            r["ratio_to_unpaced"] = r["step_us"]["median"] / base
            print(f"{name:34s} step median {r['step_us']['median']:7.1f} us  p99 {r['step_us']['p99']:7.1f} us  "
                  f"learning {r['learning_us']['median']:6.1f} us  solve {r['solve_us']['median']:6.1f} us  "
                  f"x{r['ratio_to_unpaced']:.2f}")  # fmt: skip
        reps.append(rep)
    path = args.json or Path("runs") / f"paced-overhead-{time.strftime('%Y%m%d-%H%M%S')}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps({"repetitions": reps}, indent=1))
    print(f"written {path}")


if __name__ == "__main__":
    main()
