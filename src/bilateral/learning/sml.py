"""Set-membership learning (SML) of the parameter set, (3.36)-(3.43), and the LMS point estimate.

Model class (3.9): ``x+ = A_0 x + D_x(x) theta + B u + E f_h + d`` with
``D_x(x) = [A_1 x, ..., A_p x]`` (3.8) and ``d`` in the polytope ``D`` (3.38)
(:class:`~bilateral.models.uncertain.UncertainAffineModel`).

SML. Each transition ``(x, u, f_h, x+)`` defines the set of parameters that explain it
with an admissible disturbance (3.41),

    Delta = {theta : -H_D D_x(x) theta <= h_D - H_D (x+ - A_0 x - B u - E f_h)}.

The learner keeps the last ``M`` of them (a moving window) and an axis-aligned set
``Theta_tau`` around the parameters, measured in the coordinates ``theta / scale``
(``scale``: the sides of ``Theta_0``'s box, so that N/m and N s/m compare). At each
update the bounding box of ``Theta_0 and Theta_tau(previous) and the window`` is
computed exactly: for two parameters by clipping the previous set's rectangle with
every half-plane (``box_method = "clip"``, compiled), otherwise (or with
``box_method = "lp"``) with 2p HiGHS LPs. Two shapes:

* ``shape = "box"`` (default): the new set is that bounding box, one interval per
  parameter. An interval shrinks as soon as the data identify its parameter, even
  while the other is not excited (a follower held still at a wall identifies
  ``k_e`` but not ``b_e``).
* ``shape = "cube"``: the hypercube of (3.43), ``theta_bar + eta B``,
  ``B = {||.||_inf <= 0.5}``: one side ``eta`` for all parameters, the largest side
  of the bounding box, centred on it and moved, if needed, so that the new cube
  lies inside the previous one.

Either way the set always contains every parameter consistent with ``Theta_0``, ``D``
and the data, and it never grows.

Set inflation (section 5.2.2.1, option ``inflation``). For a drifting parameter the
set may not only shrink: after each update every side is enlarged by ``inflation``
(normalised length per update), kept inside ``Theta_0``'s box, so that the set that
the controller uses until the next data also holds a parameter that has moved since
the last transition; the next update intersects it as usual. The set then tracks a parameter that moves by less than
the inflation per step, at the price of never shrinking to a point. The window's older
sets are relaxed to match: a ``Delta`` taken ``j`` updates ago admits parameters that
have moved by up to ``j`` inflations since (``a . theta <= b + j sum_p |a_p| inflation
scale_p / 2``), so that the data never exclude a parameter the inflation keeps.

Outlier rejection (section 5.2.2.2, option ``outlier_rejection``). A measurement
spike corrupts the two transitions that share the spiked sample, in opposite
directions. Each transition is therefore applied one step late, and only if its
parameter set and the next one's, both computed with the tighter disturbance set
``consistency_factor * D``, intersect inside the current set. Otherwise both
transitions are discarded and counted in ``n_rejected``. Discarding data never
removes the true parameter; it only slows the learning.

Empty intersection. If the data are inconsistent with ``Theta_0``, ``D`` and the
window (a disturbance outside ``D``, a drifting parameter), the intersection is
empty. The learner then keeps its previous set unchanged, sets
``last_update.empty = True`` and counts it in ``n_empty``; it never raises. The newest
``Delta`` is not kept, and a full window has made room for it by dropping its oldest: repeated
inconsistencies (a parameter that drifted away from old data) thus empty the window of its oldest
data, and the learner can take new data again.

LMS. ``theta_hat+ = Proj(theta_hat + mu D_x(x)' (x+ - A_0 x - D_x(x) theta_hat - B u - E f_h))``,
a normalised least-mean-squares step with ``mu = gain / (eps + ||D_x(x)||^2)``,
projected on the current set (a box, so the projection is a clip).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import Literal

import numpy as np

from bilateral.errors import InfeasibleError, InputError, ShapeError
from bilateral.learning.box import ParameterBox, box_contains, clipped_bounds
from bilateral.learning.sml_kernel import aged_rhs, clip_update, lms_step, push_delta, settle
from bilateral.models.uncertain import UncertainAffineModel
from bilateral.sets.polytope import Polytope
from bilateral.validation import as_array, check_positive

__all__ = ["LMSEstimator", "LMSSettings", "ParameterBox", "SMLSettings", "SMLUpdate", "SetMembershipLearner"]
__all__ += ["Transition", "box_contains", "clipped_bounds"]

Transition = tuple[np.ndarray, np.ndarray, float, np.ndarray]
"""``(x (n,), u (m,), f_h, x_next (n,))``: one measured step of the plant."""


@dataclass(frozen=True)
class SMLSettings:
    """Settings of :class:`SetMembershipLearner` (and when a controller runs it).

    Attributes
    ----------
    enabled : bool
        Learn at all (a controller that holds a learner reads this).
    start : float
        Time [s] from which a controller feeds the learner.
    window : int
        ``M``: number of past ``Delta`` sets kept (3.42).
    shape : str
        ``"box"``: one interval per parameter; ``"cube"``: the hypercube of (3.43).
    inflation : float
        Side length added per update before the intersection (section 5.2.2.1), normalised units.
    outlier_rejection : bool
        Apply transitions one step late and only when consistent with the next (section 5.2.2.2).
    consistency_factor : float
        The tighter disturbance set ``consistency_factor * D`` of the consistency check, in (0, 1].
    box_method : str
        ``"clip"``: exact polygon clipping (two parameters only); ``"lp"``: 2p HiGHS LPs.
    """

    enabled: bool = True
    start: float = 0.0
    window: int = 10
    shape: Literal["box", "cube"] = "box"
    inflation: float = 0.0
    outlier_rejection: bool = False
    consistency_factor: float = 0.5
    box_method: Literal["clip", "lp"] = "clip"

    def __post_init__(self) -> None:
        check_positive("start", self.start, allow_zero=True)
        if self.window < 1:
            raise InputError("window", f"must be >= 1, got {self.window}")
        if self.shape not in ("box", "cube"):
            raise InputError("shape", f"must be 'box' or 'cube', got {self.shape!r}")
        if not self.inflation >= 0:
            raise InputError("inflation", f"must be >= 0, got {self.inflation}")
        if not 0.0 < self.consistency_factor <= 1.0:
            raise InputError("consistency_factor", f"must lie in (0, 1], got {self.consistency_factor}")
        if self.box_method not in ("clip", "lp"):
            raise InputError("box_method", f"must be 'clip' or 'lp', got {self.box_method!r}")


@dataclass(frozen=True)
class LMSSettings:
    """Settings of :class:`LMSEstimator`.

    Attributes
    ----------
    enabled, start : bool, float
        Whether a controller runs the estimator, and from which time [s].
    gain, eps : float
        Step size in (0, 2) and regularisation of the normalisation ``eps + ||D_x(x)||_F^2``.
    """

    enabled: bool = True
    start: float = 0.0
    gain: float = 0.5
    eps: float = 1e-12

    def __post_init__(self) -> None:
        check_positive("start", self.start, allow_zero=True)
        if not 0.0 < self.gain < 2.0:
            raise InputError("gain", f"must lie in (0, 2), got {self.gain}")
        check_positive("eps", self.eps)


@dataclass(frozen=True)
class SMLUpdate:
    """What one SML update did: ``changed`` (the set shrank, or moved with inflation), ``empty``
    (inconsistent data)."""

    changed: bool
    empty: bool


_UPDATES = {(c, e): SMLUpdate(c, e) for c in (False, True) for e in (False, True)}  # (immutable: shared)


class SetMembershipLearner:
    """Moving-window set-membership learning, (3.36)-(3.43), with a box or a hypercube.

    Parameters
    ----------
    model : UncertainAffineModel
    theta0 : Polytope
        Initial parameter set ``Theta_0`` (3.37), bounded and non-empty.
    disturbance : Polytope
        ``D`` (3.38), containing the origin.
    settings : SMLSettings
    scale : (p,) array, optional
        Normalisation of each parameter; default: the side lengths of ``Theta_0``'s
        bounding box, so that the initial set is the unit cube.
    """

    def __init__(
        self,
        model: UncertainAffineModel,
        theta0: Polytope,
        disturbance: Polytope,
        settings: SMLSettings | None = None,
        scale: np.ndarray | None = None,
    ) -> None:
        settings = settings or SMLSettings()
        p = model.n_theta
        if theta0.dim != p:
            raise ShapeError("theta0", f"has dimension {theta0.dim}, the model has {p} parameters")
        if disturbance.dim != model.n_x:
            raise ShapeError("disturbance", f"has dimension {disturbance.dim}, the state has {model.n_x}")
        if theta0.is_empty():
            raise InputError("theta0", "the initial parameter set is empty")
        lo, hi = theta0.bounding_box()
        if not (np.all(np.isfinite(lo)) and np.all(np.isfinite(hi))):
            raise InputError("theta0", "the initial parameter set must be bounded")
        if not disturbance.contains(np.zeros(disturbance.dim)):
            raise InputError("disturbance", "the disturbance set must contain the origin")
        if settings.box_method == "clip" and p != 2:
            settings = replace(settings, box_method="lp")
        self.settings = settings
        self.model = model
        self.theta0 = theta0
        self.disturbance = disturbance
        span = hi - lo
        self.scale = span.copy() if scale is None else as_array("scale", scale, (p,))
        if np.any(self.scale <= 0):
            raise InputError("scale", "every scale must be > 0 (Theta_0 must have a non-zero width)")
        center = 0.5 * (lo + hi)
        if settings.shape == "cube":
            self.initial_box = ParameterBox.cube(center, float(np.max(span / self.scale)), self.scale)
        else:
            self.initial_box = ParameterBox(lo.copy(), hi.copy(), self.scale)
        """The set :meth:`reset` starts from (``Theta_0``'s bounding box, or the cube around it)."""
        q, n0 = disturbance.H.shape[0], theta0.H.shape[0]
        # Theta_0's rows, then the window of Delta sets in place, oldest first (sml_kernel.push_delta)
        self._rows_H = np.empty((n0 + settings.window * q, p))
        self._rows_h = np.empty(self._rows_H.shape[0])
        self._rows_H[:n0], self._rows_h[:n0] = theta0.H, theta0.h
        self._n0, self._q = n0, q
        self._scratch = np.empty(self._rows_h.size + 4)  # relaxed right-hand sides, then a bounding box
        self._H_D, self._h_D = np.ascontiguousarray(disturbance.H, dtype=float), disturbance.h.astype(float)
        self._grow = 0.5 * settings.inflation * self.scale  # per update and side, parameter units
        self._initial = np.concatenate([self.initial_box.lower, self.initial_box.upper])
        self._terms = (np.empty((model.n_x, p)), np.empty(model.n_x))
        self._bounds = np.empty(2 * p)
        self.reset()
        if settings.box_method == "clip":  # load the compiled kernels now, not inside the first update
            self.feasible_box()
            x0 = np.zeros(model.n_x)
            self._apply(*model.transition_terms(x0, np.zeros(model.B.shape[1]), 0.0, x0, self._terms))
            self.reset()

    def reset(self) -> None:
        """Forget the data: back to :attr:`initial_box`, empty window, counters at zero."""
        self.box = self.initial_box
        self._count = 0  # sets in the window
        self.n_empty = 0
        self.n_updates = 0
        self.n_rejected = 0
        self._pending: tuple[np.ndarray, np.ndarray] | None = None  # the last transition's terms
        self.last_update = _UPDATES[False, False]

    def delta_set(self, x: np.ndarray, u: np.ndarray, f_h: float, x_next: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(H_Delta (q, p), h_Delta (q,))`` of (3.41) for one transition.

        Parameters
        ----------
        x, u, f_h, x_next : (n,) array, (m,) array, float, (n,) array
            One transition: state, command [N], human force [N] and the measured successor state.
        """
        return self._delta(*self.model.transition_terms(x, u, f_h, x_next), self._h_D)

    def _delta(self, D: np.ndarray, r: np.ndarray, h: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The rows ``(-H_D D, h - H_D r)`` of (3.41) for a transition's terms and a right-hand side ``h``
        (``h_D``, or ``consistency_factor * h_D`` for the consistency test)."""
        return -self._H_D @ D, h - self._H_D @ r

    def feasible_set(self, extra: tuple[np.ndarray, np.ndarray] | None = None) -> Polytope:
        """``Theta_0 and Theta_tau and the window of Delta sets`` (and the ``extra`` rows ``(H, h)``)."""
        P = self.theta0.intersect(self.box.as_polytope())
        for H, h in (*self._aged_window(), *(() if extra is None else (extra,))):
            P = P.intersect(Polytope(H, h))
        return P

    def _aged_window(self) -> list[tuple[np.ndarray, np.ndarray]]:
        """The window's sets ``(H, h)``, oldest first, each relaxed by the drift the inflation allows since
        it was taken."""
        H, h = self._stacked_rows()
        n0, q = self._n0, self._q
        return [(H[n0 + j * q : n0 + (j + 1) * q], h[n0 + j * q : n0 + (j + 1) * q]) for j in range(self._count)]

    def feasible_box(
        self, extra: tuple[np.ndarray, np.ndarray] | None = None, method: str | None = None
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """Bounding box ``(lower, upper)`` of :meth:`feasible_set` (with the ``extra`` rows ``(H, h)``, if
        any), or ``None`` if it is empty.

        ``method`` (default: the settings' ``box_method``): ``"clip"``, exact clipping of the
        current set's rectangle by every half-plane (compiled, two parameters); ``"lp"``,
        ``2 p`` LPs through HiGHS. The tests cross-check the two.
        """
        if (method or self.settings.box_method) == "clip":
            H_all, h_all = self._stacked_rows()
            if extra is not None:
                H_all, h_all = np.vstack([H_all, extra[0]]), np.concatenate([h_all, extra[1]])
            if not clipped_bounds(self.box.lower, self.box.upper, H_all, h_all, self._bounds):
                return None
            b = self._bounds
            return b[:2].copy(), b[2:].copy()
        try:
            return self.feasible_set(extra).bounding_box()
        except InfeasibleError:
            return None

    def _stacked_rows(self) -> tuple[np.ndarray, np.ndarray]:
        """The rows of ``Theta_0`` and of the window (views of the learner's buffers; the right-hand
        sides relaxed for the inflation, :func:`~bilateral.learning.sml_kernel.aged_rhs`)."""
        end = self._n0 + self._count * self._q
        if self.settings.inflation <= 0.0:
            return self._rows_H[:end], self._rows_h[:end]
        aged_rhs(self._rows_H, self._rows_h, self._n0, self._count, self._q, self._grow, self._scratch)
        return self._rows_H[:end], self._scratch[:end]

    def candidate_box(
        self, x: np.ndarray, u: np.ndarray, f_h: float, x_next: np.ndarray, method: str | None = None
    ) -> tuple[np.ndarray, np.ndarray] | None:
        """:meth:`feasible_box` if this transition were added to the window (the state is unchanged).

        Parameters
        ----------
        x, u, f_h, x_next : (n,) array, (m,) array, float, (n,) array
            One transition: state, command [N], human force [N] and the measured successor state.
        method : {"clip", "lp"}, optional
            As in :meth:`feasible_box`.
        """
        return self.feasible_box(self.delta_set(x, u, f_h, x_next), method)

    def update(
        self,
        x: np.ndarray,
        u: np.ndarray,
        f_h: float,
        x_next: np.ndarray,
        terms: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> SMLUpdate:
        """Learn from the transition ``x -> x_next`` under input ``u`` and human force ``f_h``.

        Parameters
        ----------
        x, u, f_h, x_next : (n,) array, (m,) array, float, (n,) array
            One transition: state, command [N], human force [N] and the measured successor state.
        terms : tuple of arrays, optional
            This transition's :meth:`~bilateral.models.uncertain.UncertainAffineModel.transition_terms`,
            when the caller has them already: each transition's terms are computed once, whichever
            learner asks.
        """
        D, r = terms if terms is not None else self.model.transition_terms(x, u, f_h, x_next, self._terms)
        if not self.settings.outlier_rejection:
            return self._apply(D, r)
        pending, self._pending = self._pending, (D.copy(), r.copy())
        if pending is None:
            self.last_update = _UPDATES[False, False]
            return self.last_update
        if self._consistent(pending, self._pending):
            return self._apply(*pending)
        self.n_rejected += 2  # the spiked sample is shared by both transitions
        self._pending = None
        self.last_update = _UPDATES[False, False]
        return self.last_update

    def _consistent(self, a: tuple[np.ndarray, np.ndarray], b: tuple[np.ndarray, np.ndarray]) -> bool:
        """Do the two transitions' parameter sets (from their terms ``(D_x, residual)``), with
        ``consistency_factor * D``, meet in the set?"""
        h_g = self.settings.consistency_factor * self._h_D
        (Ha, ha), (Hb, hb) = self._delta(*a, h_g), self._delta(*b, h_g)
        H, h = np.vstack([self.theta0.H, Ha, Hb]), np.concatenate([self.theta0.h, ha, hb])
        if self.settings.box_method == "clip":
            return bool(clipped_bounds(self.box.lower, self.box.upper, H, h, np.empty(4)))
        return not Polytope(H, h).intersect(self.box.as_polytope()).is_empty()

    def _apply(self, D: np.ndarray, r: np.ndarray) -> SMLUpdate:
        """Add the transition with terms ``D, r`` to the window and settle the new set
        (:mod:`~bilateral.learning.sml_kernel`: in one compiled call for ``box_method = "clip"``)."""
        s, box, out = self.settings, self.box, self._bounds
        self.n_updates += 1
        cube = s.shape == "cube"
        if s.box_method == "clip":
            self._count, empty, changed = clip_update(
                D, r, self._H_D, self._h_D, self._rows_H, self._rows_h, self._scratch, self._n0, self._count,
                s.window, box.lower, box.upper, self._initial, self.scale, cube, self._grow, out,
            )  # fmt: skip
        else:
            self._count = push_delta(
                D, r, self._H_D, self._h_D, self._rows_H, self._rows_h, self._n0, self._count, s.window
            )
            bounds = self.feasible_box()
            empty = bounds is None
            self._count -= empty  # the newest data are the ones that made it empty
            found = np.zeros(out.size) if bounds is None else np.concatenate(bounds)
            changed = settle(not empty, found, box.lower, box.upper, self._initial, self.scale, cube, self._grow, out)
        self.n_empty += empty
        if changed:
            p = out.size // 2
            self.box = ParameterBox(out[:p].copy(), out[p:].copy(), self.scale)
        self.last_update = _UPDATES[bool(changed), bool(empty)]
        return self.last_update


class LMSEstimator:
    """Normalised LMS point estimate of ``theta``, projected on a box (the SML set).

    Parameters
    ----------
    model : UncertainAffineModel
    theta_init : (p,) array
    settings : LMSSettings
        ``gain`` in (0, 2) is the step size of the normalised update, ``eps`` the
        regularisation of the normalisation ``eps + ||D_x(x)||_F^2``.
    """

    def __init__(
        self, model: UncertainAffineModel, theta_init: np.ndarray, settings: LMSSettings | None = None
    ) -> None:
        self.settings = settings or LMSSettings()
        self.model = model
        self.theta_init = as_array("theta_init", theta_init, (model.n_theta,))
        self.reset()
        D, r, t = np.zeros((model.n_x, model.n_theta)), np.zeros(model.n_x), np.empty(model.n_theta)
        lms_step(D, r, self.theta_hat, 0.5, 1.0, t, t, False, t)  # loaded now, not in a paced loop's update

    def reset(self) -> None:
        """Back to the initial estimate."""
        self.theta_hat = self.theta_init.copy()

    def update(
        self,
        x: np.ndarray,
        u: np.ndarray,
        f_h: float,
        x_next: np.ndarray,
        box: ParameterBox | None = None,
        terms: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> np.ndarray:
        """One LMS step from the transition; returns the new estimate ``(p,)``.

        Parameters
        ----------
        x, u, f_h, x_next : (n,) array, (m,) array, float, (n,) array
            One transition: state, command [N], human force [N] and the measured successor state.
        box : ParameterBox, optional
            The set the estimate is projected on (clipped to).
        terms : tuple of arrays, optional
            ``(D_x(x), residual)`` of the transition, when the caller has them
            (:meth:`SetMembershipLearner.update`).
        """
        D, r = terms if terms is not None else self.model.transition_terms(x, u, f_h, x_next)
        theta, s = np.empty_like(self.theta_hat), self.settings
        lo, hi = (box.lower, box.upper) if box is not None else (theta, theta)
        lms_step(D, r, self.theta_hat, s.gain, s.eps, lo, hi, box is not None, theta)
        self.theta_hat = theta  # a new array: an estimate handed out is never written
        return theta
