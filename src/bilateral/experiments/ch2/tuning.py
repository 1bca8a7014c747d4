"""The chapter-2 tuner's scenario section: the BO settings (2.23)-(2.26), the search box (2.28) or
its scale-free ratios, and the trial protocol of section 2.3.1 with the reliability options
(return to rest, validation draws, abort threshold; ``docs/ch2.md``)."""

from __future__ import annotations

import itertools
import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from bilateral.errors import ConfigError
from bilateral.experiments.config import under
from bilateral.learning.bo import BOSettings
from bilateral.learning.space import RatioSpace, SearchSpace
from bilateral.validation import check_positive


@dataclass(frozen=True)
class TuningSection(BOSettings):
    """The BO tuner's :class:`~bilateral.learning.bo.BOSettings` (2.23)-(2.26), its search box (2.28)
    and the trial protocol of section 2.3.1.

    ``search = "ratios"`` searches the scale-free ratios of the weights, in the ratios that (2.28)
    can reach (``box = "thesis"``) or in the wider box of one ratio at a time (``"wide"``,
    :class:`~bilateral.learning.space.RatioSpace`)."""

    bounds_low: tuple[float, float, float, float, float] = (0.0, 0.0, 0.0, 1.0, 1.0)
    bounds_high: tuple[float, float, float, float, float] = (1e4, 10.0, 1e4, 1e3, 1e3)
    warp: tuple[str, ...] = ("linear",)
    log_resolution: float = 1e-4
    trial_duration: float = 3.0
    transient: float = 1.5
    between_trials: Literal["transient", "reset"] = "transient"
    search: Literal["weights", "ratios"] = "weights"
    box: Literal["thesis", "wide"] = "thesis"
    validation_draws: int = 1
    abort_metric: float = math.inf
    metric_cap: float = 10.0
    W_M: tuple[float, float, float] = (1500.0, 5.0, 500.0)
    validation_duration: float = 6.0
    moving_window: float = 3.0
    transfer: Literal["none", "model"] = "none"
    prior_evaluations: int = 60

    def __post_init__(self) -> None:
        super().__post_init__()
        SearchSpace(np.array(self.bounds_low), np.array(self.bounds_high), self.warp, self.log_resolution)
        if self.box == "wide" and self.search != "ratios":
            raise ConfigError("tuning.box", "'wide' is a box of the ratios: it needs search = 'ratios'")
        self.space()
        if not self.abort_metric > 0.0:  # inf: no abort
            raise ConfigError("tuning.abort_metric", f"must be > 0 (inf: off), got {self.abort_metric}")
        if self.transfer not in ("none", "model"):
            raise ConfigError("tuning.transfer", f"must be 'none' or 'model', got {self.transfer!r}")
        if self.transfer == "model" and self.prior_evaluations < 2 * self.n_initial:
            raise ConfigError(
                "tuning.prior_evaluations",
                f"must be >= 2 n_initial ({2 * self.n_initial}), got {self.prior_evaluations}",
            )
        if self.validation_draws < 1:
            raise ConfigError("tuning.validation_draws", f"must be >= 1, got {self.validation_draws}")
        for n in ("trial_duration", "metric_cap", "validation_duration", "moving_window"):
            check_positive(f"tuning.{n}", getattr(self, n))
        check_positive("tuning.transient", self.transient, allow_zero=True)
        for i, w in enumerate(self.W_M):
            check_positive(f"tuning.W_M[{i}]", w, allow_zero=True)

    def space(self) -> SearchSpace:
        """The box the BO searches: the weights (2.28) with ``warp``, or their ratios (log-warped)."""
        if self.search == "ratios":
            return self.ratio_space().ratios
        return SearchSpace(np.array(self.bounds_low), np.array(self.bounds_high), self.warp, self.log_resolution)

    def ratio_space(self) -> RatioSpace:
        """The ratios of the weights in the box ``box`` (:class:`~bilateral.learning.space.RatioSpace`)."""
        with under("tuning."):
            return RatioSpace(np.array(self.bounds_low), np.array(self.bounds_high), self.log_resolution, self.box)

    def describe_space(self) -> dict[str, object]:
        """The box searched, as plain data for a run's summary (``search_space``)."""
        if self.search == "ratios":
            return self.ratio_space().describe()
        return {"search": "weights", "box": "thesis", "coordinates": ["Q_1", "Q_2", "Q_3", "R_1", "R_2"],
                "low": list(self.bounds_low), "high": list(self.bounds_high), "warp": list(self.space().warp)}  # fmt: skip

    def weights(self, x: np.ndarray) -> np.ndarray:
        """The MPC weights ``(Q_1, Q_2, Q_3, R_1, R_2)`` of a point ``x`` of :meth:`space`."""
        return self.ratio_space().to_weights(x) if self.search == "ratios" else np.asarray(x, dtype=float)


GRID_RATIOS = ((1e2, 1e3, 1e4), (1e-2, 0.1, 1.0), (1e2, 1e3, 1e4), (0.1, 1.0, 10.0))
"""Levels of ``Q_1/R_1, Q_2/R_1, Q_3/R_1, R_2/R_1`` of the fixed grid of weights that tuning results
are compared with (:func:`weight_grid`): it holds the reference weights ``Q = (1e4, 0.1, 1e4),
R = (1, 1)`` and ``ch2-mpc``'s ``Q = (1000, 1, 1000), R = (10, 10)`` (up to scale)."""


def weight_grid() -> list[np.ndarray]:
    """The 81 weights ``(Q_1, Q_2, Q_3, R_1, R_2)`` of :data:`GRID_RATIOS`, with ``min(R_1, R_2) = 1``."""
    return [np.array([q1, q2, q3, 1.0, r2]) * max(1.0, 1.0 / r2) for q1, q2, q3, r2 in itertools.product(*GRID_RATIOS)]
