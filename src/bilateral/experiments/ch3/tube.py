"""Chapter 3 experiments: adaptive robust tube MPC, simulations 1 and 2 (section 3.3) and a Monte Carlo check.

The simulated truth is the discrete uncertain model (3.5) with the true offset
``theta*`` and a disturbance drawn in ``D``: the model class under which the tube
guarantees hold. The controller knows ``Theta_0`` and ``D`` (4 times the nominal
bounds (3.60), as the thesis does); the truth draws ``d`` uniformly within the
nominal bounds, or, in the adversarial Monte Carlo runs, at the bounds of ``D``
with the sign that pushes the follower toward the constraint.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any, ClassVar, Literal

import numpy as np

from bilateral.control.tube import AdaptiveTubeMPC, TubeDesign, TubeSettings, design_tube_cached
from bilateral.errors import ConfigError, InputError
from bilateral.experiments.ch3.montecarlo import run_montecarlo
from bilateral.experiments.config import ScenarioBase, under
from bilateral.experiments.driver import RunContext
from bilateral.experiments.result import timing_summary
from bilateral.learning.sml import LMSSettings, SMLSettings, box_contains
from bilateral.models.teleop1dof import TeleopParams
from bilateral.models.uncertain import UncertainAffineModel
from bilateral.sim.simulator import Recorder, Trajectory, run_closed_loop
from bilateral.sim.uncertain import BoxDisturbance, UncertainPlant
from bilateral.validation import check_positive
from bilateral.world.operator import FilteredStepForce


@dataclass(frozen=True)
class RobotsSection:
    """Table 3.1 (translational units)."""

    m_l: float = 0.24
    b_l: float = 1.34
    m_f: float = 0.23
    b_f: float = 0.8


@dataclass(frozen=True)
class EnvSection:
    """Initial estimates and offsets (3.58), and the true environment.

    ``theta_draw`` says where ``theta*`` comes from: ``"given"`` (``k_true, b_true``),
    ``"uniform"`` (drawn in ``Theta_0`` from the run's seed) or ``"vertex"`` (vertex
    ``vertex`` of ``Theta_0``: 0 ``(-dk, -db)``, 1 ``(-dk, +db)``, 2 ``(+dk, -db)``, 3 ``(+dk, +db)``).
    """

    k0: float = 1000.0
    b0: float = 10.0
    dk: float = 200.0
    db: float = 3.0
    k_true: float = 810.0
    b_true: float = 7.3
    k_drift_rate: float = 0.0
    b_drift_rate: float = 0.0
    theta_draw: Literal["given", "uniform", "vertex"] = "given"
    vertex: int = 0

    def __post_init__(self) -> None:
        check_positive("env.dk", self.dk)
        check_positive("env.db", self.db)
        if abs(self.k_true - self.k0) > self.dk or abs(self.b_true - self.b0) > self.db:
            raise ConfigError("env.k_true", "the true parameters must lie in Theta_0 (3.58)")
        if not 0 <= self.vertex <= 3:
            raise ConfigError("env.vertex", f"Theta_0 has vertices 0..3, got {self.vertex}")

    def theta_true(self, rng: np.random.Generator) -> tuple[float, float]:
        """The true offset ``theta* = [k_e - k_e^0, b_e - b_e^0]`` of a run."""
        if self.theta_draw == "uniform":
            return float(rng.uniform(-self.dk, self.dk)), float(rng.uniform(-self.db, self.db))
        if self.theta_draw == "vertex":
            return (self.dk if self.vertex >= 2 else -self.dk), (self.db if self.vertex % 2 else -self.db)
        return self.k_true - self.k0, self.b_true - self.b0


@dataclass(frozen=True)
class MPCSection(TubeSettings):
    """The controller's :class:`~bilateral.control.tube.mpc.TubeSettings` (horizon, period, solver,
    regularisation), the weights (3.59) (row-major) and the offline design parameters.

    ``Q`` is (3.59) with its first two diagonal entries exchanged (1e11 on the position error,
    5e4 on the velocity error); ``docs/ch3.md`` says why. The printed order is
    ``--set 'mpc.Q=[5e4,1,1,1,1e11,1,1,1,1e5]'``.
    """

    Q: tuple[float, ...] = (1e11, 1.0, 1.0, 1.0, 5e4, 1.0, 1.0, 1.0, 1e5)
    R: tuple[float, ...] = (2e-5, 1e-5, 1e-5, 1e-4)
    lam: float = 0.55
    rho: float = 0.6
    box: tuple[float, float, float, float] = (0.01, 0.5, 0.01, 0.5)

    def __post_init__(self) -> None:
        super().__post_init__()
        if len(self.Q) != 9 or len(self.R) != 4:
            raise ConfigError("mpc.Q", "Q needs 9 entries (3 x 3) and R 4 (2 x 2)")


@dataclass(frozen=True)
class ConstraintSection:
    """Follower position limit ``x_f <= x_f_max`` [m] (``inf``: none)."""

    x_f_max: float = 0.005

    def __post_init__(self) -> None:
        if not self.x_f_max > 0:
            raise ConfigError("constraint.x_f_max", "must be > 0 (inf: no constraint)")


@dataclass(frozen=True)
class DisturbanceSection:
    """Nominal bounds (3.60) as multiples of ``Ts`` and the factor that gives ``D``."""

    nominal: tuple[float, float, float, float] = (1e-4, 0.4, 1e-4, 0.01)
    factor: float = 4.0
    adversarial: bool = False  # at the bounds of D, pushing the follower toward x_f_max

    def __post_init__(self) -> None:
        for i, v in enumerate(self.nominal):
            if not v > 0:
                raise ConfigError(f"disturbance.nominal[{i}]", "must be > 0 (D must contain the origin)")
        if self.factor < 1:
            raise ConfigError("disturbance.factor", "must be >= 1 (D must contain the nominal bounds)")


@dataclass(frozen=True)
class OperatorSection:
    """Filtered-step human force: level after each step [N] and the filter time constant [s]."""

    FIELD_ALIASES: ClassVar[dict[str, str]] = {"times": "step_times", "levels": "step_levels"}

    step_times: tuple[float, ...] = (0.1, 1.1, 1.6, 2.6)
    step_levels: tuple[float, ...] = (6.0, 2.0, 6.0, 9.0)
    tau: float = 0.05

    def build(self) -> FilteredStepForce:
        return FilteredStepForce(self.step_times, self.step_levels, self.tau)

    def __post_init__(self) -> None:
        self.build()


@dataclass(frozen=True)
class Ch3Scenario(ScenarioBase):
    """Scenario of the chapter-3 experiments; ``runs > 1`` makes a Monte Carlo check."""

    duration: float = 3.0
    runs: int = 1
    adversarial_fraction: float = 0.25
    tube_plot_times: tuple[float, ...] = (0.4, 1.0, 2.0)
    figures: tuple[str, str] = ("3_8", "3_9")
    robots: RobotsSection = field(default_factory=RobotsSection)
    env: EnvSection = field(default_factory=EnvSection)
    mpc: MPCSection = field(default_factory=MPCSection)
    constraint: ConstraintSection = field(default_factory=ConstraintSection)
    disturbance: DisturbanceSection = field(default_factory=DisturbanceSection)
    sml: SMLSettings = field(default_factory=SMLSettings)
    lms: LMSSettings = field(default_factory=LMSSettings)
    operator: OperatorSection = field(default_factory=OperatorSection)

    def __post_init__(self) -> None:
        super().__post_init__()
        check_positive("duration", self.duration)
        if self.runs < 1:
            raise ConfigError("runs", "must be >= 1")
        if not 0.0 <= self.adversarial_fraction <= 1.0:
            raise ConfigError("adversarial_fraction", "must lie in [0, 1]")


def build_design(sc: Ch3Scenario) -> tuple[UncertainAffineModel, TubeDesign]:
    """The controller's model (initial estimates (3.58)) and its cached offline design; a design that
    cannot be made (the LMI for ``lam``, the contractive polytope for ``rho``) is refused naming the key."""
    r, e = sc.robots, sc.env
    params = TeleopParams(m_l=r.m_l, b_l=r.b_l, m_f=r.m_f, b_f=r.b_f, k_e=e.k0, b_e=e.b0)
    model = UncertainAffineModel.from_params(params, sc.mpc.Ts)
    if math.isfinite(sc.constraint.x_f_max):
        H_X, H_U = np.array([[0.0, 0.0, 1.0 / sc.constraint.x_f_max, 0.0]]), np.zeros((1, 2))
    else:
        H_X, H_U = np.zeros((0, 4)), np.zeros((0, 2))
    d_bound = sc.disturbance.factor * np.asarray(sc.disturbance.nominal) * sc.mpc.Ts
    with under("mpc."):
        design = design_tube_cached(
            model,
            np.array([-e.dk, -e.db]),
            np.array([e.dk, e.db]),
            d_bound,
            H_X,
            H_U,
            np.asarray(sc.mpc.box),
            sc.mpc.lam,
            sc.mpc.rho,
        )
    return model, design


CONTROLLER_FIELDS = {"rho": "mpc.rho", "H_X": "constraint.x_f_max"}


def build_controller(sc: Ch3Scenario, model: UncertainAffineModel, design: TubeDesign) -> AdaptiveTubeMPC:
    """The controller; a design it refuses is named by the scenario key to change."""
    try:
        return AdaptiveTubeMPC(
            model,
            design,
            np.reshape(sc.mpc.Q, (3, 3)),
            np.reshape(sc.mpc.R, (2, 2)),
            settings=sc.mpc,
            sml=sc.sml,
            lms=sc.lms,
        )
    except InputError as exc:
        raise ConfigError(CONTROLLER_FIELDS.get(exc.field, f"mpc.{exc.field}"), exc.reason) from None


def check_first_problem(sc: Ch3Scenario, ctrl: AdaptiveTubeMPC) -> None:
    """Refuse a scenario whose initial state (rest, ``f_h(0)``) lies outside the first feasible set."""
    sol, _ = ctrl.solve(np.zeros(4), float(sc.operator.build()(0.0)))
    if not sol.ok:
        raise ConfigError(
            "constraint.x_f_max",
            f"the initial state lies outside the first feasible set of the "
            f"tube MPC (the QP at rest is {sol.status}): the constraints are "
            "too tight for the tube, or the design too conservative",
        )


@dataclass(frozen=True)
class RunSpec:
    """One closed loop: its index, the seed of its disturbances, the true offset, adversarial or not."""

    index: int
    seed: int
    theta_true: tuple[float, float]
    adversarial: bool


Loop = Callable[[UncertainPlant, AdaptiveTubeMPC, int, Recorder], Recorder]


def build_plant(sc: Ch3Scenario, model: UncertainAffineModel, spec: RunSpec) -> UncertainPlant:
    """The truth: the uncertain model with ``theta*`` (drifting in ``ch3-drift``) and disturbances in
    the nominal bounds, or at the bounds of ``D`` pushing the follower toward ``x_f_max``."""
    d_nom = np.asarray(sc.disturbance.nominal) * sc.mpc.Ts
    rng = np.random.default_rng(spec.seed)
    if spec.adversarial:
        dist = BoxDisturbance(sc.disturbance.factor * d_nom, rng, "adversarial", push=(2, 3))
    else:
        dist = BoxDisturbance(d_nom, rng)
    f_h = sc.operator.build()
    drift = np.array([sc.env.k_drift_rate, sc.env.b_drift_rate])
    return UncertainPlant(model, np.asarray(spec.theta_true), f_h, dist, sc.mpc.Ts, drift)


def simulate_run(
    sc: Ch3Scenario, model: UncertainAffineModel, design: TubeDesign, spec: RunSpec, loop: Loop = run_closed_loop
) -> Trajectory:
    """One closed loop on the discrete uncertain model (3.5), with the predicted tube on ``x_f`` at
    ``tube_plot_times`` for the figures."""
    ctrl = build_controller(sc, model, design)
    plant = build_plant(sc, model, spec)
    Ts = sc.mpc.Ts
    n = int(round(sc.duration / Ts))
    rec = Recorder(n)
    tubes: dict[str, Any] = {}
    k0 = 0
    for k, label in sorted({int(round(tt / Ts)): tt for tt in sc.tube_plot_times if tt < sc.duration}.items()):
        if k == 0:
            continue
        loop(plant, ctrl, k - k0, rec)
        k0 = k
        xb, lo, hi = ctrl.predicted_tube_xf(plant.observe())
        tubes[f"{label:g}"] = {
            "t": (plant.t + Ts * np.arange(len(xb))).tolist(),
            "x_f": xb.tolist(),
            "lower": lo.tolist(),
            "upper": hi.tolist(),
        }
    loop(plant, ctrl, n - k0, rec)
    traj = rec.trajectory(
        {
            "run": spec.index,
            "seed": spec.seed,
            "theta_true": list(spec.theta_true),
            "adversarial": spec.adversarial,
            "tubes": tubes,
        }
    )
    traj.signals["contains"] = box_contains(traj["set_lower"], traj["set_upper"], traj["theta_true"])
    # the guarantee is for the set the step's QP was built with, which may lag the learner's
    traj.signals["theta_in_used_set"] = box_contains(traj["used_lower"], traj["used_upper"], traj["theta_true"])
    return traj


def _run_summary(sc: Ch3Scenario, traj: Trajectory) -> dict[str, Any]:
    x_f = traj["x"][:, 2]
    xmax = sc.constraint.x_f_max
    t = traj["t"]
    ok, status = traj["ok"], traj["status"]
    margin = xmax - x_f if math.isfinite(xmax) else np.full_like(x_f, np.inf)
    before = t < sc.sml.start if sc.sml.enabled else np.ones_like(t, dtype=bool)
    return {
        "max_constraint_violation": float(np.max(x_f - xmax)) if math.isfinite(xmax) else None,
        # from step 0: QPs reported infeasible, other solver failures, and steps that fell back
        "n_infeasible": int(np.sum(status == "infeasible")),
        "n_solver_failures": int(np.sum((~ok) & (status != "infeasible"))),
        "n_fallback": int(np.sum(traj["fallback"])),
        "solver_exit_flags": {str(f): n for f, n in Counter(traj["solver_flag"][~ok].tolist()).items()},
        "n_solver_retries": int(np.sum(traj["solver_retried"])),  # solved at the second try (cycling)
        "n_rebuilds": int(np.sum(traj["rebuilt"])),
        "n_swaps": int(np.sum(traj["swapped"])),
        "n_rebuild_requests": int(np.sum(traj["rebuild_requested"])),
        "n_forced_rebuilds": int(np.sum(traj["rebuild_forced"])),
        "theta_always_in_set": bool(np.all(traj["contains"])),
        "theta_always_in_used_set": bool(np.all(traj["theta_in_used_set"])),
        "n_sml_empty": int(np.sum(traj["sml_empty"])),
        "closest_approach": {
            "before_sml": float(np.min(margin[before])) if before.any() and math.isfinite(xmax) else None,
            "after_sml": float(np.min(margin[~before])) if (~before).any() and math.isfinite(xmax) else None,
        },
    }


def timing_loop(sc: Ch3Scenario) -> tuple[AdaptiveTubeMPC, UncertainPlant, int]:
    """The closed loop of ``sc`` that the timing scripts run (``ch3-sim1``): ``theta*`` at the
    scenario's true ``k_e, b_e``, disturbance seed 0.

    Parameters
    ----------
    sc : Ch3Scenario
        The scenario.

    Returns
    -------
    tuple
        The controller, the plant and the number of steps.
    """
    model, design = build_design(sc)
    ctrl = build_controller(sc, model, design)
    theta = (sc.env.k_true - sc.env.k0, sc.env.b_true - sc.env.b0)
    plant = build_plant(sc, model, RunSpec(0, 0, theta, False))
    return ctrl, plant, int(round(sc.duration / sc.mpc.Ts))


def single_spec(sc: Ch3Scenario) -> RunSpec:
    """The closed loop of a single-run scenario: ``theta*`` as ``env.theta_draw`` says, disturbances
    from the scenario's seed (adversarial if ``disturbance.adversarial``)."""
    dist_seed, theta_seed = np.random.SeedSequence(sc.seed).spawn(2)
    theta = sc.env.theta_true(np.random.default_rng(theta_seed))
    return RunSpec(0, int(dist_seed.generate_state(1)[0]), theta, sc.disturbance.adversarial)


def run_tube(sc: Ch3Scenario, ctx: RunContext) -> None:
    """Simulation 1 or 2 of section 3.3 (``runs = 1``), or a Monte Carlo check over ``Theta_0``."""
    model, design = build_design(sc)
    ctx.summary["offline"] = {
        "n_facets": design.P0.n_facets,
        "rho": design.rho(model, np.zeros(2)),
        "L_B": design.L_B,
        "d_bar": design.d_bar,
        "K": design.K.tolist(),
        "c": design.c.tolist(),
    }
    ctx.reporter.start(sc.runs, "runs")
    if sc.runs > 1:
        run_montecarlo(sc, ctx)
        return
    spec = single_spec(sc)
    check_first_problem(sc, build_controller(sc, model, design))

    def loop(plant: UncertainPlant, ctrl: AdaptiveTubeMPC, n: int, rec: Recorder) -> Recorder:
        return ctx.closed_loop("run", plant, ctrl, n, rec)

    traj = ctx.record("run", simulate_run(sc, model, design, spec, loop))
    ctx.reporter.advance("run")
    ctx.summary.update(_run_summary(sc, traj))
    ctx.summary.update(_single_run_results(sc, traj, spec))
    s = ctx.summary
    if s["n_fallback"] or s["n_infeasible"] or s["n_solver_failures"]:
        ctx.flag(
            "degraded",
            f"{s['n_infeasible']} infeasible QPs, {s['n_solver_failures']} other solver failures, "
            f"{s['n_fallback']} steps on the fallback",
        )


def _single_run_results(sc: Ch3Scenario, traj: Trajectory, spec: RunSpec) -> dict[str, Any]:
    """Learning and matching results of one closed loop (section 3.3.2-3.3.3)."""
    eta, t, x = traj["eta"], traj["t"], traj["x"]
    first, last = t < 0.5, t >= t[-1] - 1.0
    lo, hi = traj["set_lower"][-1], traj["set_upper"][-1]
    lo0, hi0 = traj["set_lower"][0], traj["set_upper"][0]
    base = (sc.env.k0, sc.env.b0)
    return {
        "theta_true": list(spec.theta_true),
        "adversarial": spec.adversarial,
        "theta_hat_final": traj["theta_hat"][-1].tolist(),
        "hypercube_final": {
            "center": (0.5 * (lo + hi)).tolist(),
            "eta": float(eta[-1]),
            "lower": lo.tolist(),
            "upper": hi.tolist(),
        },
        # one interval per parameter [k_e in N/m, b_e in N s/m], and its share of the initial width
        "set_final": {
            name: {
                "lower": base[i] + float(lo[i]),
                "upper": base[i] + float(hi[i]),
                "width_ratio": float((hi[i] - lo[i]) / (hi0[i] - lo0[i])),
            }
            for i, name in enumerate(("k_e", "b_e"))
        },
        "eta_history_summary": {
            "initial": float(eta[0]),
            "final": float(eta[-1]),
            "time_to_half_s": float(t[np.argmax(eta <= 0.5 * eta[0])]) if np.any(eta <= 0.5 * eta[0]) else None,
        },
        "step_time_us": timing_summary(traj["step_time_us"]),
        "position_matching_rms": {
            "first_0.5s": float(np.sqrt(np.mean((x[first, 0] - x[first, 2]) ** 2))),
            "last_1s": float(np.sqrt(np.mean((x[last, 0] - x[last, 2]) ** 2))),
        },
    }


QUICK = ("duration=0.2",)
"""Overrides for a brief run of any chapter-3 scenario (tests, smoke checks)."""
