"""The thesis experiments: one registry, one driver, one module per chapter.

Importing this package imports the chapter modules, which fill
:data:`~bilateral.experiments.registry.EXPERIMENTS`.
"""

from bilateral.experiments import ch2, ch2_contextual, ch3, ch3_tuning, ch4, ch4_delay, ch4_tuning  # noqa: F401  (they register their experiments)
from bilateral.experiments.config import LoadedScenario, load_scenario, scenario_descriptions, shipped_scenarios
from bilateral.experiments.driver import RunContext, RunOutcome, run_experiment, run_to_dir
from bilateral.experiments.registry import EXPERIMENTS, Experiment
from bilateral.experiments.result import ExperimentFailure, ExperimentResult, NullReporter, Reporter

__all__ = [
    "EXPERIMENTS",
    "Experiment",
    "ExperimentFailure",
    "ExperimentResult",
    "LoadedScenario",
    "NullReporter",
    "Reporter",
    "RunContext",
    "RunOutcome",
    "load_scenario",
    "run_experiment",
    "run_to_dir",
    "scenario_descriptions",
    "shipped_scenarios",
]
