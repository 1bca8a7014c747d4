"""Regenerate ``tests/control/data/cycling_qp.npz``: a tube QP on which DAQP's active-set iteration
cycles (exit -2) at its default singularity tolerance.

    python scripts/make_cycling_qp.py [--out PATH]

It comes from one run of the adversarial campaign (``campaigns/ch3-adversarial.toml``): ``theta*`` at
vertex 2 of ``Theta_0``, N = 20, SML from 0.551 s, seed 364508; the QP of t = 1.89 s. The run is made
with the second try of :class:`~bilateral.control.qp.DaqpBackend` switched off, and the first QP whose
solve cycles is written: the scaled Hessian ``H``, rows ``A``, simple bounds ``lb``/``ub``, and that
step's linear term ``f`` and right-hand side ``b``.
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np

from bilateral.control import qp
from bilateral.experiments import load_scenario
from bilateral.experiments.driver import run_experiment

OVERRIDES = [
    "runs=1",
    "env.theta_draw=vertex",
    "disturbance.adversarial=true",
    "sml.window=3",
    "mpc.N=20",
    "env.vertex=2",
    "env.k_drift_rate=0.0",
    "sml.inflation=0.0",
    "sml.start=0.551",
]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=Path("tests/control/data/cycling_qp.npz"))
    args = ap.parse_args()
    found: dict[str, np.ndarray] = {}
    setup, solve = qp.DaqpBackend.setup, qp.DaqpBackend.solve

    def keep_setup(self: qp.DaqpBackend, structure: qp.QPStructure, dual_start: np.ndarray | None = None) -> None:
        self._retry_sing_tol = None  # the first attempt only
        self._kept = structure  # type: ignore[attr-defined]
        setup(self, structure, dual_start)

    def keep_solve(self: qp.DaqpBackend, f: np.ndarray, b: np.ndarray) -> qp.QPSolution:
        sol = solve(self, f, b)
        if sol.raw_status == qp.DaqpBackend.CYCLING and not found:
            s = self._kept  # type: ignore[attr-defined]
            found.update(H=s.H, A=s.A, lb=s.lb, ub=s.ub, f=f.copy(), b=b.copy())
        return sol

    qp.DaqpBackend.setup, qp.DaqpBackend.solve = keep_setup, keep_solve  # type: ignore[method-assign]
    loaded = load_scenario("ch3-montecarlo", OVERRIDES, 364508)
    with tempfile.TemporaryDirectory() as tmp:
        run_experiment(loaded, Path(tmp), trajectories=False)
    if not found:
        raise SystemExit("no solve cycled in this run: the DAQP version in use may no longer cycle here")
    args.out.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(args.out, **found)
    print(f"written {args.out}: n = {found['H'].shape[0]}, m = {found['A'].shape[0]}")


if __name__ == "__main__":
    main()
