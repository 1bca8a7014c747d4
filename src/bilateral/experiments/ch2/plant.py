"""The simulated plant of the chapter-2 experiments ("the truth"): the robots of table 2.1 with the
effects of the hardware of section 2.3.1 that a scenario switches on, each on its own (parameter
error, friction, encoder, load-cell noise and offset, measurement delay, motor saturation).

The controller's model stays the nominal one (:class:`~bilateral.models.teleop1dof.TeleopParams`
of ``[plant]``); what differs is drawn here from the scenario's seed. ``docs/reproduction.md``
gives each value of the hardware-like scenarios with its source in the text, or says that it is
an assumption.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from bilateral.errors import ConfigError
from bilateral.models.teleop1dof import TeleopParams
from bilateral.sim.teleop import Friction, SensorModel, TeleopSystem1DoF
from bilateral.validation import check_positive

__all__ = ["PARAM_NAMES", "ParamFactors", "TruthSection", "build_truth", "true_parameters"]

PARAM_NAMES = ("m_l", "b_l", "m_f", "b_f", "k_e", "b_e")


@dataclass(frozen=True)
class ParamFactors:
    """Systematic error of the identified model: each true parameter is the nominal one times its
    factor (1: the identified value is right), before the random ``param_error``."""

    m_l: float = 1.0
    b_l: float = 1.0
    m_f: float = 1.0
    b_f: float = 1.0
    k_e: float = 1.0
    b_e: float = 1.0

    def __post_init__(self) -> None:
        for n in PARAM_NAMES:
            check_positive(n, getattr(self, n))


@dataclass(frozen=True)
class TruthSection:
    """How the simulated plant differs from the model.

    ``param_factors``: the systematic error of each identified parameter;
    ``param_error``: each true parameter is then multiplied by ``1 + U(-e, e)``,
    drawn from the seed. ``friction_l`` and ``friction_f`` are the unmodelled
    friction of each robot (:class:`~bilateral.sim.teleop.Friction`). ``encoder_counts``
    per motor turn through ``gear_ratio`` sets the joint-angle resolution
    ``2 pi / (counts * ratio)`` [rad] (0: ideal sensing); ``position_resolution``
    [m or rad] sets it directly instead. ``force_noise_std`` and ``force_bias``
    (leader, follower) are the load cells' noise and offset [N or Nm], ``delay`` the
    measurement delay in control periods, ``input_limit`` the motors' saturation.
    """

    dt: float = 0.0002
    param_factors: ParamFactors = field(default_factory=ParamFactors)
    param_error: float = 0.0
    friction_l: Friction = field(default_factory=Friction)
    friction_f: Friction = field(default_factory=Friction)
    encoder_counts: int = 0
    gear_ratio: float = 1.0
    position_resolution: float = 0.0
    velocity_cutoff_hz: float = 100.0
    force_noise_std: float = 0.0
    force_bias: tuple[float, float] = (0.0, 0.0)
    delay: int = 0
    input_limit: float = math.inf

    def __post_init__(self) -> None:
        check_positive("truth.dt", self.dt)
        if not 0.0 <= self.param_error < 1.0:
            raise ConfigError("truth.param_error", f"must lie in [0, 1), got {self.param_error}")
        for n in ("position_resolution", "force_noise_std"):
            check_positive(f"truth.{n}", getattr(self, n), allow_zero=True)
        if self.encoder_counts < 0:
            raise ConfigError("truth.encoder_counts", "must be >= 0")
        check_positive("truth.gear_ratio", self.gear_ratio)
        check_positive("truth.velocity_cutoff_hz", self.velocity_cutoff_hz)
        for i, b in enumerate(self.force_bias):
            if not math.isfinite(b):
                raise ConfigError(f"truth.force_bias[{i}]", f"must be finite, got {b}")
        if self.delay < 0:
            raise ConfigError("truth.delay", f"must be a whole number of periods >= 0, got {self.delay}")
        if not self.input_limit > 0:
            raise ConfigError("truth.input_limit", "must be > 0 (inf: no saturation)")

    def resolution(self) -> float:
        """The encoder's joint-side resolution [m or rad] (0: ideal positions)."""
        if self.encoder_counts > 0:
            return 2.0 * math.pi / (self.encoder_counts * self.gear_ratio)
        return self.position_resolution


def true_parameters(truth: TruthSection, nominal: TeleopParams, rng: np.random.Generator) -> TeleopParams:
    """The plant's parameters: each nominal one times its ``truth.param_factors`` entry and
    ``1 + U(-e, e)``, ``e = truth.param_error``, drawn from ``rng`` in the order of
    :data:`PARAM_NAMES` (no draw for ``e = 0``)."""
    e = truth.param_error
    drawn = {n: 1.0 + float(rng.uniform(-e, e)) for n in PARAM_NAMES} if e > 0 else {}
    return nominal.scaled({n: getattr(truth.param_factors, n) * drawn.get(n, 1.0) for n in PARAM_NAMES})


def build_truth(truth: TruthSection, params: TeleopParams, Ts: float, rng: np.random.Generator) -> TeleopSystem1DoF:
    """The simulated system with the sensors, friction and saturation of ``truth``.

    Parameters
    ----------
    truth : TruthSection
    params : TeleopParams
        True parameters (:func:`true_parameters`).
    Ts : float
        Control period [s].
    rng : numpy.random.Generator
        Source of the load cells' noise.
    """
    sensors = SensorModel(
        Ts, rng, truth.resolution(), truth.velocity_cutoff_hz, truth.force_noise_std, truth.force_bias, truth.delay
    )
    return TeleopSystem1DoF(params, Ts, truth.dt, sensors, truth.friction_l, truth.friction_f, truth.input_limit)
