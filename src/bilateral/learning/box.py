"""The axis-aligned parameter sets of the set-membership learner (:mod:`bilateral.learning.sml`).

A :class:`ParameterBox` is the set ``Theta_tau`` that the learner keeps and the tube MPC uses:
one interval per parameter, with the normalisation that makes parameters of different units
compare (the hypercube of (3.43) is the special case of equal normalised sides).
:func:`clipped_bounds` is the compiled kernel of the learner's update for two parameters: the
exact bounding box of a rectangle clipped by half-planes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from bilateral.sets.polytope import Polytope

__all__ = ["ParameterBox", "box_contains", "clipped_bounds"]


@dataclass(frozen=True)
class ParameterBox:
    """``{theta : lower <= theta <= upper}``, with the ``scale (p,)`` that normalises its sides.

    ``widths`` are the normalised side lengths ``(upper - lower) / scale`` (the ``eta_p``);
    ``eta`` is the largest of them (the side of the hypercube (3.43) for ``shape = "cube"``).

    Attributes
    ----------
    lower, upper, scale : (p,) array
        Bounds [parameter units] and the normalisation of each side (> 0).
    """

    lower: np.ndarray
    upper: np.ndarray
    scale: np.ndarray

    @classmethod
    def cube(cls, center: np.ndarray, eta: float, scale: np.ndarray) -> ParameterBox:
        """``center + eta diag(scale) B`` (3.43).

        Parameters
        ----------
        center, eta, scale : (p,) array, float, (p,) array
            Centre, normalised side and per-parameter normalisation.
        """
        return cls(center - 0.5 * eta * scale, center + 0.5 * eta * scale, scale)

    @property
    def center(self) -> np.ndarray:
        """Centre ``(p,)`` of the box."""
        return 0.5 * (self.lower + self.upper)

    @property
    def widths(self) -> np.ndarray:
        """Normalised side lengths ``eta_p (p,)``."""
        return (self.upper - self.lower) / self.scale

    @property
    def eta(self) -> float:
        """Largest normalised side."""
        return float(np.max(self.widths))

    def contains(self, theta: np.ndarray, tol: float = 1e-9) -> bool:
        """Whether ``theta (p,)`` lies in the box, up to a relative ``tol`` (:func:`box_contains`)."""
        return bool(box_contains(self.lower, self.upper, theta, tol))

    def within(self, other: ParameterBox, tol: float = 1e-12) -> bool:
        """Whether this box lies inside ``other``, up to an absolute ``tol``."""
        return bool(np.all(self.lower >= other.lower - tol) and np.all(self.upper <= other.upper + tol))

    def same(self, other: ParameterBox) -> bool:
        """Whether ``other`` has exactly the same bounds."""
        if other is self:
            return True
        return self.lower.tolist() == other.lower.tolist() and self.upper.tolist() == other.upper.tolist()

    def as_polytope(self) -> Polytope:
        """The box as a :class:`~bilateral.sets.polytope.Polytope` (``2 p`` rows)."""
        p = self.lower.size
        return Polytope(np.vstack([np.eye(p), -np.eye(p)]), np.concatenate([self.upper, -self.lower]))

    def volume(self) -> float:
        """Product of the side lengths [parameter units]."""
        return float(np.prod(self.upper - self.lower))


def box_contains(lower: np.ndarray, upper: np.ndarray, theta: np.ndarray, tol: float = 1e-9) -> np.ndarray:
    """Whether ``theta`` lies in ``[lower, upper]`` up to a relative ``tol``; ``(...,)`` bool for ``(..., p)`` inputs.

    Parameters
    ----------
    lower, upper, theta : (p,) array, (p,) array, (..., p) array
        The box and the point(s).
    tol : float
        Slack ``tol max(1, |theta|)`` on each bound.
    """
    t = np.asarray(theta, dtype=float)
    slack = tol * np.maximum(1.0, np.abs(t))
    return np.all((t >= lower - slack) & (t <= upper + slack), axis=-1)


@numba.njit(cache=True, nogil=True)
def clipped_bounds(
    lower: np.ndarray, upper: np.ndarray, H: np.ndarray, h: np.ndarray, bounds: np.ndarray, tol: float = 1e-12
) -> bool:
    """Clip the rectangle ``[lower, upper]`` (2-D) by every half-plane ``H_j x <= h_j`` and write the
    bounding box of what is left into ``bounds = [lo_0, lo_1, hi_0, hi_1]``; False if nothing is left.

    The polygon is kept counter-clockwise in fixed-size scratch arrays; a row that no vertex
    violates costs one pass over the vertices. The same algorithm as
    :func:`~bilateral.sets.polytope.clip_polygon`, compiled.

    Parameters
    ----------
    lower, upper : (2,) array
        The rectangle.
    H, h, bounds : (q, 2) array, (q,) array, (4,) array
        The half-planes, and the output written in place.
    tol : float
        A vertex with ``H_j v - h_j <= tol`` satisfies row ``j``.
    """
    cap = 4 + H.shape[0] + 1
    vx = np.empty(cap)
    vy = np.empty(cap)
    wx = np.empty(cap)
    wy = np.empty(cap)
    val = np.empty(cap)
    vx[0], vy[0], vx[1], vy[1] = lower[0], lower[1], upper[0], lower[1]
    vx[2], vy[2], vx[3], vy[3] = upper[0], upper[1], lower[0], upper[1]
    n = 4
    for j in range(H.shape[0]):
        a0, a1, b = H[j, 0], H[j, 1], h[j]
        any_out = False
        all_out = True
        for i in range(n):
            val[i] = a0 * vx[i] + a1 * vy[i] - b
            if val[i] > tol:
                any_out = True
            else:
                all_out = False
        if not any_out:
            continue
        if all_out:
            return False
        m = 0
        for i in range(n):
            k = i + 1 if i + 1 < n else 0
            fp, fq = val[i], val[k]
            if fp <= tol:
                wx[m], wy[m] = vx[i], vy[i]
                m += 1
            if (fp <= tol) != (fq <= tol):
                t = fp / (fp - fq)
                wx[m] = vx[i] + t * (vx[k] - vx[i])
                wy[m] = vy[i] + t * (vy[k] - vy[i])
                m += 1
        for i in range(m):
            vx[i], vy[i] = wx[i], wy[i]
        n = m
        if n == 0:
            return False
    bounds[0], bounds[1], bounds[2], bounds[3] = vx[0], vy[0], vx[0], vy[0]
    for i in range(1, n):
        bounds[0] = min(bounds[0], vx[i])
        bounds[1] = min(bounds[1], vy[i])
        bounds[2] = max(bounds[2], vx[i])
        bounds[3] = max(bounds[3], vy[i])
    return True
