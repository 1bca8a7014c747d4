"""Search space of the tuner: box bounds (2.28) mapped to the unit cube, with optional log warp."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bilateral.errors import InputError, ShapeError
from bilateral.validation import as_array

__all__ = ["BOXES", "WARPS", "RatioSpace", "SearchSpace"]

WARPS = ("linear", "log", "ratio")


@dataclass(frozen=True)
class SearchSpace:
    """Box ``low <= phi <= high`` searched through the unit cube ``[0, 1]^d``.

    Per dimension, ``warp`` is ``"linear"``, ``u = (phi - low) / (high - low)``, or
    ``"log"``, ``u = log(1 + (phi - low) / delta) / log(1 + (high - low) / delta)``
    with ``delta = log_resolution * (high - low)``. The log warp gives every decade
    above ``low + delta`` the same share of the cube, which matters because the
    bounds (2.28) span four decades while a linear cube spends 90% of its volume
    on the top decade. ``log_resolution = 1e-4`` resolves four decades. ``"ratio"``
    (``low > 0``) is the plain logarithm, ``u = log(phi / low) / log(high / low)``,
    for a ratio whose bounds span decades on both sides of 1.

    Attributes
    ----------
    low, high : (d,) array
        Bounds of the box, ``high > low``.
    warp : tuple of str
        One of ``WARPS`` per dimension (a single entry applies to all).
    log_resolution : float
        ``delta / (high - low)`` of the log warp, in (0, 1).
    """

    low: np.ndarray
    high: np.ndarray
    warp: tuple[str, ...]
    log_resolution: float = 1e-4
    _is_log: np.ndarray = field(init=False, repr=False, compare=False)
    _is_ratio: np.ndarray = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        low = as_array("bounds_low", self.low)
        high = as_array("bounds_high", self.high)
        if low.ndim != 1 or low.shape != high.shape:
            raise ShapeError("bounds_high", f"shape {high.shape} must equal bounds_low {low.shape}")
        if np.any(high <= low):
            raise InputError("bounds_high", "every upper bound must exceed its lower bound")
        warp = tuple(self.warp)
        if len(warp) == 1:
            warp = warp * low.size
        if len(warp) != low.size:
            raise ShapeError("warp", f"needs 1 or {low.size} entries, got {len(warp)}")
        for w in warp:
            if w not in WARPS:
                raise InputError("warp", f"unknown warp {w!r}; expected one of {list(WARPS)}")
        if not 0.0 < self.log_resolution < 1.0:
            raise InputError("log_resolution", "must lie in (0, 1)")
        for i, w in enumerate(warp):
            if w == "ratio" and not low[i] > 0.0:
                raise InputError(f"bounds_low[{i}]", f"a ratio warp needs a lower bound > 0, got {low[i]}")
        object.__setattr__(self, "low", low)
        object.__setattr__(self, "high", high)
        object.__setattr__(self, "warp", warp)
        object.__setattr__(self, "_is_log", np.array([w == "log" for w in warp]))
        object.__setattr__(self, "_is_ratio", np.array([w == "ratio" for w in warp]))

    @property
    def dim(self) -> int:
        """Number of dimensions ``d``."""
        return self.low.size

    def _delta(self) -> np.ndarray:
        return self.log_resolution * (self.high - self.low)

    def to_unit(self, phi: np.ndarray) -> np.ndarray:
        """Map parameters ``phi (..., d)`` to the unit cube."""
        phi = np.asarray(phi, dtype=float)
        span = self.high - self.low
        lin = (phi - self.low) / span
        d = self._delta()
        log = np.log1p((phi - self.low) / d) / np.log1p(span / d)
        safe_low = np.where(self._is_ratio, self.low, 1.0)
        ratio = np.log(np.maximum(phi, 1e-300) / safe_low) / np.log(self.high / safe_low + (~self._is_ratio))
        return np.asarray(np.where(self._is_log, log, np.where(self._is_ratio, ratio, lin)))

    def from_unit(self, u: np.ndarray) -> np.ndarray:
        """Map unit-cube points ``u (..., d)`` back to parameters."""
        u = np.clip(np.asarray(u, dtype=float), 0.0, 1.0)
        span = self.high - self.low
        lin = self.low + u * span
        d = self._delta()
        log = self.low + d * np.expm1(u * np.log1p(span / d))
        safe_low = np.where(self._is_ratio, self.low, 1.0)
        ratio = safe_low * np.exp(u * np.log(self.high / safe_low + (~self._is_ratio)))
        return np.asarray(np.where(self._is_log, log, np.where(self._is_ratio, ratio, lin)))


BOXES = ("thesis", "wide")


@dataclass(frozen=True)
class RatioSpace:
    """The scale-free search space of the MPC weights (2.23): the metric is unchanged when ``Q`` and
    ``R`` are scaled together, so the tuner searches four ratios instead of five weights (no ridge).

    ``box = "thesis"``: the ratios that weights inside the bounds (2.28) can have. The coordinates
    are ``Q_1/m, Q_2/m, Q_3/m, R_2/R_1`` with ``m = min(R_1 / R_low,1, R_2 / R_low,2)``, i.e. the
    weights scaled so that the smaller ``R`` (relative to its lower bound) sits on its lower bound;
    the box is

        Q_i / m in [Q_low,i, Q_high,i],    R_2 / R_1 in [R_low,2 / R_high,1, R_high,2 / R_low,1],

    and its representative (:meth:`to_weights`) lies inside (2.28). With ``Q_low = 0``, as in
    (2.28), it holds every ratio that (2.28) can reach: a point of (2.28) scaled by ``1 / m <= 1``
    stays inside (with ``Q_low > 0`` the box is an inner approximation).

    ``box = "wide"``: ``Q_1/R_1, Q_2/R_1, Q_3/R_1, R_2/R_1`` in the box the bounds imply one ratio at
    a time,

        Q_i / R_1 in [Q_low,i / R_high,1, Q_high,i / R_low,1],   R_2 / R_1 as above,

    with the representative ``min(R_1, R_2) = 1``. Where ``R_2 < R_1`` this reaches ``Q_i / R_2`` up
    to ``Q_high,i R_high,1 / (R_low,1 R_low,2)`` (1e7 for (2.28)), which no weights of (2.28) have.

    The ``Q`` coordinates are log-warped (:class:`SearchSpace`), ``R_2 / R_1`` by its logarithm.

    Attributes
    ----------
    weights_low, weights_high : (5,) array
        Bounds (2.28) on ``(Q_1, Q_2, Q_3, R_1, R_2)``; ``R > 0`` at the lower bound.
    log_resolution : float
        Resolution of the log warp of the ``Q`` ratios (see :class:`SearchSpace`).
    box : str
        ``"thesis"`` or ``"wide"`` (:data:`BOXES`).
    ratios : SearchSpace
        The 4-D box of the ratios (derived).
    """

    weights_low: np.ndarray
    weights_high: np.ndarray
    log_resolution: float = 1e-4
    box: str = "wide"
    ratios: SearchSpace = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        lo = as_array("bounds_low", self.weights_low, (5,))
        hi = as_array("bounds_high", self.weights_high, (5,))
        for j in (3, 4):
            if not lo[j] > 0.0:
                raise InputError(f"bounds_low[{j}]", f"the ratio space needs R > 0 at its lower bound, got {lo[j]}")
        if self.box not in BOXES:
            raise InputError("box", f"unknown box {self.box!r}; expected one of {list(BOXES)}")
        if self.box == "thesis":
            r_low, r_high = np.append(lo[:3], lo[4] / hi[3]), np.append(hi[:3], hi[4] / lo[3])
        else:
            r_low = np.concatenate([lo[:3] / hi[3], [lo[4] / hi[3]]])
            r_high = np.concatenate([hi[:3] / lo[3], [hi[4] / lo[3]]])
        object.__setattr__(self, "weights_low", lo)
        object.__setattr__(self, "weights_high", hi)
        warp = ("log", "log", "log", "ratio")
        object.__setattr__(self, "ratios", SearchSpace(r_low, r_high, warp, self.log_resolution))

    @property
    def dim(self) -> int:
        """Number of dimensions (4 ratios)."""
        return 4

    @property
    def names(self) -> tuple[str, ...]:
        """The coordinates' names."""
        if self.box == "thesis":
            return ("Q_1/m", "Q_2/m", "Q_3/m", "R_2/R_1")
        return ("Q_1/R_1", "Q_2/R_1", "Q_3/R_1", "R_2/R_1")

    def to_weights(self, psi: np.ndarray) -> np.ndarray:
        """Ratios ``psi (4,)`` -> weights ``phi = (Q_1, Q_2, Q_3, R_1, R_2)`` (the representative)."""
        psi = as_array("psi", psi, (4,))
        if self.box == "thesis":
            lo, hi = self.weights_low, self.weights_high
            rho = psi[3]
            r = (lo[3], rho * lo[3]) if rho * lo[3] >= lo[4] else (lo[4] / rho, lo[4])
            return np.clip(np.concatenate([psi[:3], r]), lo, hi)  # clip: rounding only
        r1 = max(1.0, 1.0 / psi[3]) if psi[3] > 0 else 1.0
        return np.concatenate([psi[:3] * r1, [r1, psi[3] * r1]])

    def from_weights(self, phi: np.ndarray) -> np.ndarray:
        """Weights ``phi (5,)`` -> their ratios ``psi (4,)``."""
        phi = as_array("phi", phi, (5,))
        if self.box == "thesis":
            m = min(phi[3] / self.weights_low[3], phi[4] / self.weights_low[4])
            return np.append(phi[:3] / m, phi[4] / phi[3])
        return np.concatenate([phi[:3] / phi[3], [phi[4] / phi[3]]])

    def largest_q_over_r(self) -> np.ndarray:
        """``(3,)``: the largest ``Q_i / min(R_1, R_2)`` of any weights this space proposes."""
        lo, hi = self.weights_low, self.weights_high
        if self.box == "thesis":
            return hi[:3] / min(lo[3], lo[4])
        # representative min(R) = 1, Q_i = psi_i max(1, R_1 / R_2)
        return self.ratios.high[:3] * max(1.0, 1.0 / self.ratios.low[3])

    def describe(self) -> dict[str, object]:
        """The box as plain data (for a run's summary): coordinates, their bounds, and the largest
        ``Q_i / min(R)`` of this space and of the bounds (2.28) themselves."""
        lo, hi = self.weights_low, self.weights_high
        return {
            "search": "ratios",
            "box": self.box,
            "coordinates": list(self.names),
            "low": self.ratios.low.tolist(),
            "high": self.ratios.high.tolist(),
            "largest_Q_over_R": self.largest_q_over_r().tolist(),
            "bounds_largest_Q_over_R": (hi[:3] / min(lo[3], lo[4])).tolist(),
        }
