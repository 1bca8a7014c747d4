"""No compiled kernel is loaded inside a control loop: every numba specialisation that a closed loop
uses is compiled or read from the cache when the controller and the plant are made.

Loading a specialisation from numba's cache takes milliseconds, which inside a paced step is several
periods. A kernel warmed with arguments of other types than the loop's (a strided column for a
contiguous vector, an int for a float) loads a second specialisation at its first real call.
Mutations caught: the LMS kernel warmed with a strided residual (it loaded again at the first
update: a 10 ms step), a learner or plant whose kernels are not loaded at construction.
"""

import sys

import numba
import numpy as np
import pytest

from bilateral.experiments import load_scenario
from bilateral.sim.simulator import run_closed_loop


def dispatchers() -> dict[str, numba.core.registry.CPUDispatcher]:
    """Every compiled function of the library's loaded modules, by qualified name."""
    found = {}
    for name, module in list(sys.modules.items()):
        if not name.startswith("bilateral") or module is None:
            continue
        for attr, value in vars(module).items():
            if isinstance(value, numba.core.registry.CPUDispatcher):
                found[f"{value.py_func.__module__}.{attr}"] = value
    return found


def tube_loop():
    from bilateral.experiments.ch3.tube import timing_loop

    ctrl, plant, _ = timing_loop(load_scenario("ch3-sim1", ["sml.start=0.05"]).scenario)
    return plant, ctrl


def mpc_loop():
    from bilateral.experiments.ch2.mpc import build

    s = build(load_scenario("ch2-mpc", ["mpc.Ts=0.001"], 0).scenario)
    s.system.set_operator(s.operator.draw(s.rng_operator))
    return s.system, s.controller


def vic_loop():
    from bilateral.experiments.ch4.vic import build_vic, setup

    sc = load_scenario("ch4-maze", [], 0).scenario
    s = setup(sc)
    return s.system, build_vic(sc, s, True)


@pytest.mark.parametrize("make", [tube_loop, mpc_loop, vic_loop], ids=["tube", "mpc", "vic"])
def test_a_closed_loop_loads_no_kernel_after_construction(make):
    system, ctrl = make()
    before = {name: len(d.signatures) for name, d in dispatchers().items()}
    run_closed_loop(system, ctrl, 120)
    after = dispatchers()
    loaded = sorted(name for name, d in after.items() if len(d.signatures) != before.get(name, 0))
    assert not loaded, f"kernels loaded inside the loop: {loaded}"
    assert np.isfinite(ctrl.diagnostics.solve_time_us if hasattr(ctrl.diagnostics, "solve_time_us") else 0.0)
