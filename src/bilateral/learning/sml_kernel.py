"""Compiled kernels of the set-membership learner and the LMS estimator (:mod:`bilateral.learning.sml`).

One update of the learner, (3.39)-(3.43), as the learner runs it in a control step, without a
Python object or a NumPy temporary per step (the transition's terms ``D_x(x)`` (3.8) and residual
(3.39) come from :func:`~bilateral.models.uncertain.transition_terms_into`):

* :func:`push_delta`: the transition's set ``Delta`` (3.41) appended to the moving window (3.42),
  which lives in place after ``Theta_0``'s rows of one stacked buffer, oldest first; a full window
  drops its oldest set first (one block move);
* :func:`aged_rhs`: the window's right-hand sides relaxed by the drift the inflation allows since
  each set was taken (section 5.2.2.1);
* :func:`settle`: the new set from the bounding box of the feasible set: the box or the hypercube
  (3.43) inside the previous set, then inflated;
* :func:`clip_update`: the four above with :func:`~bilateral.learning.box.clipped_bounds` (two
  parameters), in one call;
* :func:`lms_step`: the normalised LMS step projected on the set.

The learner's Python methods call these same functions (the LP path too: only its bounding box
comes from HiGHS), so there is one implementation of each step; ``tests/learning/test_sml.py``
checks the result against the polytope and LP formulation of the same sets.
"""

from __future__ import annotations

import numba
import numpy as np

from bilateral.learning.box import clipped_bounds

__all__ = ["aged_rhs", "clip_update", "lms_step", "push_delta", "settle"]


@numba.njit(cache=True, nogil=True)
def push_delta(
    D: np.ndarray,
    r: np.ndarray,
    H_D: np.ndarray,
    h_D: np.ndarray,
    rows_H: np.ndarray,
    rows_h: np.ndarray,
    n0: int,
    count: int,
    window: int,
) -> int:
    """Append ``Delta = {theta : -H_D D theta <= h_D - H_D r}`` (3.41) to the window held in
    ``rows_H[n0:], rows_h[n0:]`` (``count`` sets of ``q`` rows, oldest first); returns the new count.
    A full window (``count == window``) first drops its oldest set.

    Parameters
    ----------
    D, r : (n, p), (n,) array
        The transition's terms (:meth:`~bilateral.models.uncertain.UncertainAffineModel.transition_terms`).
    H_D, h_D : (q, n), (q,) array
        The disturbance set ``D`` (3.38).
    rows_H, rows_h : (n0 + window q, p), (n0 + window q,) array
        ``Theta_0``'s rows, then the window; written in place.
    n0, count, window : int
        ``Theta_0``'s number of rows, the window's sets now, and ``M``.
    """
    q, n, p = H_D.shape[0], H_D.shape[1], D.shape[1]
    if count >= window:
        end = n0 + count * q
        for i in range(n0, end - q):
            rows_h[i] = rows_h[i + q]
            for k in range(p):
                rows_H[i, k] = rows_H[i + q, k]
        count = window - 1
    base = n0 + count * q
    for i in range(q):
        s = 0.0
        for j in range(n):
            s += H_D[i, j] * r[j]
        rows_h[base + i] = h_D[i] - s
        for k in range(p):
            s = 0.0
            for j in range(n):
                s += H_D[i, j] * D[j, k]
            rows_H[base + i, k] = -s
    return count + 1


@numba.njit(cache=True, nogil=True)
def aged_rhs(
    rows_H: np.ndarray, rows_h: np.ndarray, n0: int, count: int, q: int, step: np.ndarray, out: np.ndarray
) -> None:
    """Write the stacked right-hand sides into ``out`` with the window's set ``j`` (of ``count``, oldest
    first) relaxed by ``(count - 1 - j) sum_p |a_p| step_p``: the drift ``count - 1 - j`` inflations
    allow since it was taken (section 5.2.2.1).

    Parameters
    ----------
    rows_H, rows_h : (m, p), (m,) array
        ``Theta_0``'s rows and the window (:func:`push_delta`).
    n0, count, q : int
        ``Theta_0``'s number of rows, the window's sets, rows per set.
    step : (p,) array
        Half the inflation per update, in parameter units.
    out : (m,) array
        Written in place (the first ``n0 + count q`` entries).
    """
    for i in range(n0):
        out[i] = rows_h[i]
    for j in range(count):
        age = count - 1 - j
        for i in range(n0 + j * q, n0 + (j + 1) * q):
            s = 0.0
            for k in range(rows_H.shape[1]):
                s += abs(rows_H[i, k]) * step[k]
            out[i] = rows_h[i] + age * s


@numba.njit(cache=True, nogil=True)
def settle(
    ok: bool,
    found: np.ndarray,
    lower: np.ndarray,
    upper: np.ndarray,
    initial: np.ndarray,
    scale: np.ndarray,
    cube: bool,
    grow: np.ndarray,
    out: np.ndarray,
) -> bool:
    """The learner's next set from the bounding box ``found = [lo (p), hi (p)]`` of the feasible set
    (when ``ok``; otherwise the set is kept), written into ``out = [lo (p), hi (p)]``; True when it
    differs from ``[lower, upper]``.

    * box: ``[max(lo, lower), min(hi, upper)]``;
    * cube (3.43): the side ``eta = min(max_p (hi_p - lo_p) / scale_p, eta_prev)`` centred on the
      box, moved if needed so that the cube lies inside the previous one (kept when ``eta`` does not
      shrink);
    * then, with inflation, every side grown by ``grow`` and clipped to the initial set.

    Parameters
    ----------
    ok : bool
        The feasible set is not empty.
    found : (2 p,) array
        Its bounding box.
    lower, upper : (p,) array
        The current set.
    initial : (2 p,) array
        The initial set's ``[lower, upper]``.
    scale : (p,) array
        The normalisation of each side.
    cube : bool
        ``shape = "cube"``.
    grow : (p,) array
        Half the inflation per update in parameter units (zero without inflation).
    out : (2 p,) array
        Written in place.
    """
    p = lower.shape[0]
    for k in range(p):
        out[k], out[p + k] = lower[k], upper[k]
    if ok and not cube:
        for k in range(p):
            out[k] = max(found[k], lower[k])
            out[p + k] = min(found[p + k], upper[k])
    elif ok:
        eta_prev = 0.0
        eta = 0.0
        for k in range(p):
            eta_prev = max(eta_prev, (upper[k] - lower[k]) / scale[k])
            eta = max(eta, found[p + k] / scale[k] - found[k] / scale[k])  # (normalised first, as (3.43))
        eta = min(eta, eta_prev)
        if eta < eta_prev:
            for k in range(p):
                c_prev = 0.5 * (lower[k] + upper[k]) / scale[k]
                c = 0.5 * (found[k] / scale[k] + found[p + k] / scale[k])
                c = min(max(c, c_prev - 0.5 * (eta_prev - eta)), c_prev + 0.5 * (eta_prev - eta))
                out[k] = c * scale[k] - 0.5 * eta * scale[k]
                out[p + k] = c * scale[k] + 0.5 * eta * scale[k]
    changed = False
    for k in range(p):
        if grow[k] > 0.0:
            out[k] = max(out[k] - grow[k], initial[k])
            out[p + k] = min(out[p + k] + grow[k], initial[p + k])
        if out[k] != lower[k] or out[p + k] != upper[k]:
            changed = True
    return changed


@numba.njit(cache=True, nogil=True)
def clip_update(
    D: np.ndarray,
    r: np.ndarray,
    H_D: np.ndarray,
    h_D: np.ndarray,
    rows_H: np.ndarray,
    rows_h: np.ndarray,
    scratch: np.ndarray,
    n0: int,
    count: int,
    window: int,
    lower: np.ndarray,
    upper: np.ndarray,
    initial: np.ndarray,
    scale: np.ndarray,
    cube: bool,
    grow: np.ndarray,
    out: np.ndarray,
) -> tuple[int, bool, bool]:
    """One update of the learner for two parameters: :func:`push_delta`, the exact bounding box of the
    feasible set (:func:`~bilateral.learning.box.clipped_bounds` on ``Theta_0``, the window and the
    current set), :func:`settle`. Returns ``(count, empty, changed)``; on empty data the newest set is
    taken out of the window again (``count`` one less) and the set kept (then inflated).

    Parameters
    ----------
    D, r, H_D, h_D, rows_H, rows_h, n0, count, window
        As in :func:`push_delta`.
    scratch : (n0 + window q + 4,) array
        Work space: the right-hand sides relaxed by :func:`aged_rhs`, then the bounding box.
    lower, upper, initial, scale, cube, grow, out
        As in :func:`settle`.
    """
    q = H_D.shape[0]
    count = push_delta(D, r, H_D, h_D, rows_H, rows_h, n0, count, window)
    end = n0 + count * q
    aged = False
    for k in range(grow.shape[0]):
        aged = aged or grow[k] > 0.0
    if aged:
        aged_rhs(rows_H, rows_h, n0, count, q, grow, scratch)
        rhs = scratch[:end]
    else:
        rhs = rows_h[:end]
    found = scratch[scratch.shape[0] - 4 :]
    ok = clipped_bounds(lower, upper, rows_H[:end], rhs, found)
    if not ok:
        count -= 1  # the newest data are the ones that made it empty
    changed = settle(ok, found, lower, upper, initial, scale, cube, grow, out)
    return count, not ok, changed


@numba.njit(cache=True, nogil=True)
def lms_step(
    D: np.ndarray,
    r: np.ndarray,
    theta: np.ndarray,
    gain: float,
    eps: float,
    lower: np.ndarray,
    upper: np.ndarray,
    project: bool,
    out: np.ndarray,
) -> None:
    """``out = Proj(theta + mu D' (r - D theta))``, ``mu = gain / (eps + ||D||_F^2)``: the normalised
    LMS step, clipped to ``[lower, upper]`` when ``project``.

    Parameters
    ----------
    D, r : (n, p), (n,) array
        The transition's terms.
    theta : (p,) array
        The estimate before the step.
    gain, eps : float
        Step size and regularisation of the normalisation.
    lower, upper : (p,) array
        The set to project on.
    project : bool
        Clip to the set.
    out : (p,) array
        Written in place (may not alias ``theta``).
    """
    n, p = D.shape
    norm = eps
    for i in range(n):
        for k in range(p):
            norm += D[i, k] * D[i, k]
    mu = gain / norm
    for k in range(p):
        out[k] = theta[k]
    for i in range(n):
        e = r[i]
        for k in range(p):
            e -= D[i, k] * theta[k]
        for k in range(p):
            out[k] += mu * D[i, k] * e
    if project:
        for k in range(p):
            out[k] = min(max(out[k], lower[k]), upper[k])
