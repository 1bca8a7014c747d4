"""Chapter 2: the transparency MPC (2.16)-(2.22), its auto-tuning by Bayesian optimisation
(2.23)-(2.28) and the contextual tuning of section 5.2.1 (offline and online).

Modules: :mod:`~.mpc` (scenario, plant, one run and the tuning loop), :mod:`~.tuning` (the tuning
section and the weight grid), :mod:`~.contextual` (the contextual GP), :mod:`~.online` (the online stage), :mod:`~.sites` (the
two-site split). This package registers the experiments.
"""

from bilateral.experiments.ch2 import contextual, mpc, online, sites, tuning
from bilateral.experiments.ch2.contextual import Ch2ContextScenario, run_contextual
from bilateral.experiments.ch2.mpc import QUICK, Ch2Scenario, run_autotune, run_mpc
from bilateral.experiments.ch2.online import Ch2OnlineScenario, run_online
from bilateral.experiments.ch2.sites import Ch2Sites
from bilateral.experiments.registry import register

__all__ = ["AUTOTUNE", "CONTEXTUAL", "MPC", "ONLINE", "contextual", "mpc", "online", "sites", "tuning"]

AUTOTUNE = register(
    "ch2-autotune",
    Ch2Scenario,
    run_autotune,
    QUICK,
    collect=("validation.metric", "best_observed.metric", "n_fallback", "max_input_violation"),
)
MPC = register(
    "ch2-mpc",
    Ch2Scenario,
    run_mpc,
    QUICK,
    collect=("metric", "n_fallback", "max_input_violation"),
    realtime=True,
    split=Ch2Sites,
)
CONTEXTUAL = register(
    "ch2-contextual",
    Ch2ContextScenario,
    run_contextual,
    (*QUICK, "tuning.n_trials=3", "tuning.n_initial=2", "tuning.validation_draws=1"),
    collect=("test.0.metric", "test.0.ratio_to_baseline", "n_capped_trials"),
)
ONLINE = register(
    "ch2-contextual-online",
    Ch2OnlineScenario,
    run_online,
    (
        *QUICK,
        "tuning.n_trials=1",
        "tuning.n_initial=1",
        "context.train_k_e=[0.7, 3.0]",
        "segments.durations=[0.3, 0.3]",
        "segments.k_e=[1.5, 3.0]",
        "segments.b_e=[]",
        "adapt.score_after=0.2",
        "adapt.update_period=0.02",
        "adapt.model_fraction=0.05",
        "estimator.window=0.1",
    ),
    collect=("n_segments_passed", "max_swap_jump", "swap_step_time_us.max"),
)
