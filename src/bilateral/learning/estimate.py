"""Online estimate of the environment's parameters from the measured contact force (section 5.2.1).

The contact model (2.5), ``f_e = -k_e x_f - b_e xd_f``, is linear in ``theta = (k_e, b_e)``:

    f_e = phi' theta,   phi = -(x_f, xd_f),

so each control period's measurement ``(x_f, xd_f, f_e)`` (the follower's encoder position and
filtered velocity, and its load cell) is one row of a linear regression. Two estimators:

* ``method = "window"`` (default): least squares over the last ``window`` seconds,

      theta_hat = argmin sum_j (f_e,j - phi_j' theta)^2 + lam ||theta - theta_0||^2_S,

  from running sums of ``phi phi'`` and ``phi f_e`` over a ring buffer (O(1) per period, no
  allocation; the sums are recomputed exactly each time the buffer wraps, so round-off cannot
  accumulate). The ridge ``lam`` (relative to the window's ``sum phi phi'``, in the coordinates
  ``theta / scale``) keeps the damping defined while the follower hardly moves. Convergence after
  a step of the parameters is finite: once the window holds only samples taken after the step
  (``window`` seconds later), the estimate is the fit of the new segment alone, exact on noise-free
  data up to the ridge's pull.
* ``method = "lms"``: the normalised LMS of chapter 3 (the update of
  :class:`~bilateral.learning.sml.LMSEstimator`) on this regression, in the coordinates
  ``theta / scale``: ``theta_hat += gain phi_s (f_e - phi' theta_hat) / (eps + ||phi_s||^2)``. Its
  convergence is geometric, at a rate set by ``gain`` and by how much the follower moves; it has no
  finite convergence time.

Both estimates are clipped to ``[lower, upper]``, and neither updates while the window's (or the
sample's) follower position stays within ``min_motion`` of rest, where the stiffness cannot be
told from the force noise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np

from bilateral.errors import InputError
from bilateral.validation import as_array, check_positive

__all__ = ["ContactEstimate", "ContactEstimator", "ContactEstimatorSettings"]


@dataclass(frozen=True)
class ContactEstimatorSettings:
    """Settings of :class:`ContactEstimator`.

    Attributes
    ----------
    method : str
        ``"window"``: windowed least squares; ``"lms"``: normalised LMS.
    window : float
        Length of the least-squares window [s] (its convergence time after a step), > 0.
    gain : float
        Step size of the normalised LMS, in (0, 2).
    eps : float
        Regularisation of the LMS normalisation, > 0.
    ridge : float
        Pull ``lam`` towards ``theta_0`` of the windowed fit, relative to the window's information
        (``lam = ridge * trace(sum phi_s phi_s') / 2``), >= 0.
    min_motion : float
        RMS follower position [rad or m] below which the estimate holds, >= 0.
    lower, upper : (float, float)
        Bounds of ``(k_e, b_e)`` the estimate is clipped to.
    scale : (float, float)
        Typical size of ``(k_e, b_e)``: the coordinates of the ridge and of the LMS step, > 0.
    """

    method: Literal["window", "lms"] = "window"
    window: float = 0.5
    gain: float = 0.05
    eps: float = 1e-9
    ridge: float = 1e-6
    min_motion: float = 0.005
    lower: tuple[float, float] = (0.01, 0.0)
    upper: tuple[float, float] = (100.0, 1.0)
    scale: tuple[float, float] = (1.0, 0.01)

    def __post_init__(self) -> None:
        if self.method not in ("window", "lms"):
            raise InputError("method", f"must be 'window' or 'lms', got {self.method!r}")
        check_positive("window", self.window)
        if not 0.0 < self.gain < 2.0:
            raise InputError("gain", f"must lie in (0, 2), got {self.gain}")
        check_positive("eps", self.eps)
        check_positive("ridge", self.ridge, allow_zero=True)
        check_positive("min_motion", self.min_motion, allow_zero=True)
        lo, hi = as_array("lower", self.lower, (2,)), as_array("upper", self.upper, (2,))
        for i in range(2):
            if not 0.0 <= lo[i] < hi[i]:
                raise InputError(f"upper[{i}]", f"needs 0 <= lower < upper, got {(lo[i], hi[i])}")
            check_positive(f"scale[{i}]", self.scale[i])


@dataclass(frozen=True, slots=True)
class ContactEstimate:
    """The estimate after one measurement.

    Attributes
    ----------
    k_e, b_e : float
        Estimated stiffness [Nm/rad] and damping [Nm s/rad].
    updated : bool
        Whether this measurement moved the estimate (False while the follower is at rest).
    """

    k_e: float
    b_e: float
    updated: bool


class ContactEstimator:
    """Online ``(k_e, b_e)`` of the contact (2.5) from ``(x_f, xd_f, f_e)`` measured each period.

    Parameters
    ----------
    theta_0 : (2,) array_like
        Initial estimate ``(k_e, b_e)`` (and the ridge's centre).
    Ts : float
        Period of the measurements [s].
    settings : ContactEstimatorSettings, optional
    """

    def __init__(self, theta_0: object, Ts: float, settings: ContactEstimatorSettings | None = None) -> None:
        self.settings = s = settings or ContactEstimatorSettings()
        self.theta_0 = np.clip(as_array("theta_0", theta_0, (2,)), s.lower, s.upper)
        self.Ts = check_positive("Ts", Ts)
        self.n = max(1, int(round(s.window / self.Ts)))
        self._scale = np.array(s.scale, dtype=float)
        self._lo, self._hi = np.array(s.lower, dtype=float), np.array(s.upper, dtype=float)
        self._buf = np.zeros((self.n, 3))  # scaled regressor (2) and the force, per sample
        self.reset()

    @property
    def convergence_time(self) -> float:
        """Time [s] after a step of the parameters from which the windowed estimate uses only new
        data (``inf`` for the LMS, whose convergence is geometric)."""
        return self.n * self.Ts if self.settings.method == "window" else math.inf

    def reset(self, theta: object | None = None) -> None:
        """Forget the data; start again from ``theta`` (default ``theta_0``)."""
        self.theta_hat = self.theta_0.copy() if theta is None else as_array("theta", theta, (2,))
        self._buf[:] = 0.0
        self._k = 0  # samples seen
        self._S = np.zeros((2, 2))  # sum phi_s phi_s' over the window
        self._r = np.zeros(2)  # sum phi_s f_e
        self._xx = 0.0  # sum x_f^2 (the excitation test)

    def update(self, x_f: float, xd_f: float, f_e: float) -> ContactEstimate:
        """One measurement of the contact.

        Parameters
        ----------
        x_f, xd_f : float
            Follower position [rad] and velocity [rad/s].
        f_e : float
            Measured environment force [Nm].

        Returns
        -------
        ContactEstimate
            The estimate after it.
        """
        s = self.settings
        p0, p1 = -x_f * self._scale[0], -xd_f * self._scale[1]  # phi in the coordinates theta / scale
        if s.method == "lms":
            return self._lms(p0, p1, f_e, x_f)
        i = self._k % self.n
        old = self._buf[i]
        if self._k >= self.n and i == 0:  # the buffer wraps: recompute the sums exactly
            B = self._buf
            self._S = B[:, :2].T @ B[:, :2]
            self._r = B[:, :2].T @ B[:, 2]
            self._xx = float(B[:, 0] @ B[:, 0]) / self._scale[0] ** 2
        o0, o1, of = old
        S, r = self._S, self._r
        S[0, 0] += p0 * p0 - o0 * o0
        S[0, 1] += p0 * p1 - o0 * o1
        S[1, 1] += p1 * p1 - o1 * o1
        S[1, 0] = S[0, 1]
        r[0] += p0 * f_e - o0 * of
        r[1] += p1 * f_e - o1 * of
        self._xx += x_f * x_f - (o0 / self._scale[0]) ** 2
        old[0], old[1], old[2] = p0, p1, f_e
        self._k += 1
        m = min(self._k, self.n)
        if self._xx < m * s.min_motion**2:
            return ContactEstimate(float(self.theta_hat[0]), float(self.theta_hat[1]), False)
        lam = s.ridge * 0.5 * (S[0, 0] + S[1, 1])
        t0 = self.theta_0 / self._scale
        a, b, d = S[0, 0] + lam, S[0, 1], S[1, 1] + lam
        g0, g1 = r[0] + lam * t0[0], r[1] + lam * t0[1]
        det = a * d - b * b
        if not det > 0.0:
            return ContactEstimate(float(self.theta_hat[0]), float(self.theta_hat[1]), False)
        th = np.array([(d * g0 - b * g1) / det, (a * g1 - b * g0) / det]) * self._scale
        self.theta_hat = np.minimum(np.maximum(th, self._lo), self._hi)
        return ContactEstimate(float(self.theta_hat[0]), float(self.theta_hat[1]), True)

    def _lms(self, p0: float, p1: float, f_e: float, x_f: float) -> ContactEstimate:
        s = self.settings
        if abs(x_f) < s.min_motion:
            return ContactEstimate(float(self.theta_hat[0]), float(self.theta_hat[1]), False)
        ts = self.theta_hat / self._scale
        err = f_e - (p0 * ts[0] + p1 * ts[1])
        step = s.gain / (s.eps + p0 * p0 + p1 * p1)
        th = (ts + step * err * np.array([p0, p1])) * self._scale
        self.theta_hat = np.minimum(np.maximum(th, self._lo), self._hi)
        self._k += 1
        return ContactEstimate(float(self.theta_hat[0]), float(self.theta_hat[1]), True)
