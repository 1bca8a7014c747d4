"""When the tube MPC asks for a new problem, and for which parameter set (plain numbers: every step).

A new problem is wanted when a side of the learner's set ``S`` has shrunk below ``ratio`` times the
side of the set in use ``U``, or when the LMS estimate has moved by more than ``theta_hat_tolerance``
(in units of ``Theta_0``'s box). It lands ``d`` steps later (:mod:`bilateral.control.swap`). A set
that only shrank stays inside ``U``, which remains valid until then.

With set inflation each SML update grows every side of ``S`` by at most one inflation ``g`` (the new
set lies inside the previous one grown by ``g``, within ``Theta_0``'s box), so after ``j`` updates
``S`` lies in ``S (+) j g``. The rule therefore asks for ``S (+) 2 d g`` (the *lead*), and asks as soon
as ``S (+) d g`` leaves ``U``: ``U`` holds the learner's sets until the new one lands, and the new one
holds them for ``d`` more updates. With ``d = 0`` (``"sync"``) the rule asks for ``S`` itself, as the
learner has it.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from bilateral.learning.box import ParameterBox

__all__ = ["RebuildRule", "SetFit", "inside"]

Bounds = tuple[float, ...]


def inside(lo: Bounds, hi: Bounds, LO: Bounds, HI: Bounds, tol: float = 1e-12) -> bool:
    """Whether the box ``[lo, hi]`` lies in ``[LO, HI]`` (bounds as plain numbers), up to ``tol``.

    Parameters
    ----------
    lo, hi : tuple of float
        The inner box.
    LO, HI : tuple of float
        The outer box.
    tol : float
        Absolute slack on every bound.
    """
    return all(a >= b - tol for a, b in zip(lo, LO)) and all(a <= b + tol for a, b in zip(hi, HI))


@dataclass(frozen=True)
class RebuildRule:
    """The rule of the module docstring for one controller.

    Attributes
    ----------
    delay : int
        Steps from a request to its swap (0: ``"sync"``).
    ratio : float
        ``rebuild_eta_ratio``.
    th_tol : tuple of float
        The largest change of each LMS estimate component that keeps the cost [parameter units].
    grow : tuple of float
        Growth of each side per SML update (half the inflation, in parameter units).
    lower0, upper0 : tuple of float
        ``Theta_0``'s box.
    scale : (p,) array
        The parameters' normalisation (of the boxes made here).
    """

    delay: int
    ratio: float
    th_tol: Bounds
    grow: Bounds
    lower0: Bounds
    upper0: Bounds
    scale: np.ndarray

    @property
    def inflating(self) -> bool:
        """Whether the learner's set may grow."""
        return any(g > 0 for g in self.grow)

    def ahead(self, lo: Bounds, hi: Bounds, updates: int) -> tuple[Bounds, Bounds]:
        """``[lo, hi]`` grown by ``updates`` inflations on every side, inside ``Theta_0``'s box: a set that
        holds the learner's for that many more updates.

        Parameters
        ----------
        lo, hi : tuple of float
            The learner's set.
        updates : int
            How many updates ahead.
        """
        if updates <= 0 or not self.inflating:
            return lo, hi
        return (
            tuple(max(a - updates * g, b) for a, g, b in zip(lo, self.grow, self.lower0)),
            tuple(min(a + updates * g, b) for a, g, b in zip(hi, self.grow, self.upper0)),
        )

    def lead(self, lo: Bounds, hi: Bounds) -> ParameterBox:
        """The set to build for the learner's ``[lo, hi]``: grown by ``2 delay`` inflations.

        Parameters
        ----------
        lo, hi : tuple of float
            The learner's set.
        """
        a, b = self.ahead(lo, hi, 2 * self.delay)
        return ParameterBox(np.array(a), np.array(b), self.scale)

    def new_cost(self, theta_hat: Bounds, used: Bounds) -> bool:
        """Whether the estimate ``theta_hat`` has moved from the cost's ``used`` by more than the tolerance.

        Parameters
        ----------
        theta_hat, used : tuple of float
            The LMS estimate now, and the one the cost in use was built for.
        """
        return any(abs(a - b) > t for a, b, t in zip(theta_hat, used, self.th_tol))

    def new_rows(self, lo: Bounds, hi: Bounds, LO: Bounds, HI: Bounds) -> bool:
        """Whether the learner's ``[lo, hi]``, inside the set in use ``[LO, HI]``, asks for new rows: a
        side of its lead shrunk below ``ratio`` times the one in use, or it may leave the set in use
        before a swap lands.

        Parameters
        ----------
        lo, hi : tuple of float
            The learner's set.
        LO, HI : tuple of float
            The set in use.
        """
        t_lo, t_hi = self.ahead(lo, hi, 2 * self.delay)
        if any(b - a < self.ratio * (B - A) for a, b, A, B in zip(t_lo, t_hi, LO, HI)):
            return True
        return self.delay > 0 and self.inflating and not inside(*self.ahead(lo, hi, self.delay), LO, HI)


class SetFit:
    """Whether the learner's set lies in a problem's set, and whether it asks for new rows there
    (:meth:`RebuildRule.new_rows`), remembered for the last set and problem asked about: both change a
    few times per run, and every step asks.

    Parameters
    ----------
    rule : RebuildRule
        The controller's rule.
    """

    def __init__(self, rule: RebuildRule) -> None:
        self.rule = rule
        self._key: tuple[Any, Any] = (None, None)
        self._value = (False, False)

    def __call__(self, box: ParameterBox, lo: Bounds, hi: Bounds, problem: Any) -> tuple[bool, bool]:
        """``(inside, new rows)`` for the learner's ``box`` (bounds ``lo, hi``) and a problem with plain
        bounds ``lower, upper``.

        Parameters
        ----------
        box : ParameterBox
            The learner's set (its identity is the key: the learner makes a new one when it changes).
        lo, hi : tuple of float
            Its bounds.
        problem : object
            The problem, with ``lower`` and ``upper`` (immutable: its identity is the key).
        """
        if box is self._key[0] and problem is self._key[1]:
            return self._value
        fits = inside(lo, hi, problem.lower, problem.upper)
        self._key = (box, problem)
        self._value = (fits, fits and self.rule.new_rows(lo, hi, problem.lower, problem.upper))
        return self._value
