"""Passivity filter for variable impedance teleoperation, (4.18)-(4.34).

Each step, from the measured state and the user-desired impedance, the filter
writes the dissipated power (4.32) as ``omega = sum_j lambda_j beta_j + zeta``
(4.33), chooses the gains by the LP (4.34) (closed form, see
:mod:`bilateral.control.passivity_lp`), and advances its states:

* stiffness filters (4.23)-(4.24): ``K <- K + Ts beta_{1,2} (K^d - K)``;
* reference filters (4.25)-(4.26): ``x^r <- x^r + Ts beta_{3,4} (x_other - x^r)``;
* damping injection (4.27): ``D_l = D_l^d + beta_5 I``.

Discrete-time dissipativity. The storage (4.11) is linear in the stiffness, so
the Euler update of ``K`` changes it by exactly ``Ts * 1/2 e' Kdot e``: the
stiffness filters need no correction. A reference update ``Delta = Ts beta x~``
changes ``1/2 e' K e`` by ``-Delta' K e + 1/2 Delta' K Delta``; the second-order
term is at most ``1/2 Ts^2 beta beta_max x~' K x~``, so the filter uses

    lambda_3 = e_l' K_l x~_l - 1/2 Ts beta_max,3 x~_l' K_l x~_l

instead of the continuous coefficient, which makes ``omega >= 0`` imply that
the discrete storage change is covered. The same correction is applied to the
follower reference with ``K_f``. Gains are limited to ``Ts beta_max <= 1`` so
that no Euler step overshoots its target.

Energy tank (section 5.2.4.2, option ``tank``). Instead of ``omega >= 0`` at every
instant, dissipated energy is stored in a tank of level ``T in [0, tank_max]`` [J]
and may be spent later: the constraint becomes ``omega + T / Ts >= 0`` and the
level follows ``T <- min(tank_max, T + Ts omega)``. The total ``V + T`` then obeys
the integral passivity condition (4.9); ``tank_max`` bounds how much energy can
be released at once.

Damping threshold (section 5.2.4.3, option ``damping_velocity_threshold``): below
that leader speed [m/s] no damping is injected (``beta_5 = 0``); the slack then
takes what damping would have dissipated, a small and documented violation at
low speed where chattering would otherwise occur.

Device damping. A robot's own viscous friction ``D_dev`` (from its model,
:attr:`~bilateral.models.robot3dof.TaskSpaceTerms.D`) adds ``xd_l' D_dev xd_l`` to the
leader's dissipation (4.13) when the controller leaves it uncompensated, as the
force-reflection leader does; ``PassivityInput.D_l_dev`` passes it in (None: not
counted). This matters in sampled data: the reference update above stores about
``1/2 Ts K xd^2`` per unit time while moving (the discrete-spring passivity
condition ``b > K Ts / 2``), which the device's damping may pay instead of ``beta_5``.

Implementation. One compiled kernel (numba) computes the coefficients, solves the
LP with :func:`~bilateral.control.passivity_lp.lp_core`, checks that the desired
stiffness and damping are symmetric positive semi-definite and the measurements
finite, and returns one new packed array of states and outputs (the previous one is
never modified, so an output handed out earlier keeps its values).

Per-axis gains (section 5.2.4.1, option ``per_axis``): ``beta_1`` and ``beta_2``
each become one gain per task-space axis, ``B = diag(beta_i)``, and the stiffness
filters become ``Kdot = 1/2 (B Kt + Kt B)``, which keeps ``K`` symmetric (entry
``(i, j)`` moves at the mean gain of its two axes; a diagonal entry at its own).
Their power ``1/2 e' Kdot e = 1/2 sum_i beta_i e_i (Kt e)_i`` is linear in the
gains, with ``lambda_i = -1/2 e_i (Kt e)_i``, and the Euler step stays exact for
the storage. A stiffness decrease on one axis is then no longer held back by an
increase on another. ``p`` and ``beta_max`` of ``beta_1`` (``beta_2``) apply to
each of its axes.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from bilateral.control.passivity_lp import lp_core
from bilateral.errors import InputError, NonFiniteError, NotPSDError
from bilateral.validation import as_array, check_positive


@dataclass(frozen=True)
class PassivitySettings:
    """Weights and limits of (4.34), section 4.3.1 values by default.

    Attributes
    ----------
    p : (5,) weights on the scaled gains ``beta_j / beta_max,j`` (negative: maximise).
    beta_max : (5,) upper limits [1/s, 1/s, 1/s, 1/s, N s/m].
    slack_weight : weight ``p_6`` of the slack.
    Ts : control period [s].
    per_axis : one leader and one follower stiffness gain per axis (section 5.2.4.1).
    enabled : False applies the desired impedance and references unfiltered.
    tank : integral passivity with an energy tank (section 5.2.4.2).
    tank_max : tank capacity [J]; tank_initial : initial level [J].
    damping_velocity_threshold : no damping injection below this leader speed [m/s] (0: off).
    """

    p: tuple[float, float, float, float, float] = (-10.0, -10.0, -10.0, -10.0, 100.0)
    beta_max: tuple[float, float, float, float, float] = (316.0, 316.0, 75.0, 75.0, 100.0)
    slack_weight: float = 1e6
    Ts: float = 0.002
    per_axis: bool = False
    enabled: bool = True
    tank: bool = False
    tank_max: float = 0.01
    tank_initial: float = 0.0
    damping_velocity_threshold: float = 0.0

    def __post_init__(self) -> None:
        check_positive("passivity.Ts", self.Ts)
        check_positive("passivity.tank_max", self.tank_max)
        if not 0.0 <= self.tank_initial <= self.tank_max:
            raise InputError("passivity.tank_initial", "must lie in [0, tank_max]")
        check_positive("passivity.damping_velocity_threshold", self.damping_velocity_threshold, allow_zero=True)
        check_positive("passivity.slack_weight", self.slack_weight)
        if len(self.p) != 5 or len(self.beta_max) != 5:
            raise InputError("passivity.weights", "p and beta_max need 5 entries each")
        for j, b in enumerate(self.beta_max):
            check_positive(f"passivity.beta_max[{j}]", b)
            if j < 4 and b * self.Ts > 1.0:
                raise InputError(f"passivity.beta_max[{j}]", f"beta_max * Ts must be <= 1, got {b * self.Ts:g}")
        for j in range(4):
            if self.p[j] > 0:
                raise InputError(f"passivity.weights[{j}]", "p_1..p_4 must be <= 0 (section 4.2.2.2: "
                                 "the stiffness and reference gains are maximised)")
        if self.p[4] < 0:
            raise InputError("passivity.weights[4]", "p_5 must be >= 0 (section 4.2.2.2: damping injection "
                             "is minimised)")


@dataclass(slots=True)
class PassivityInput:
    """Measurements and desired impedance for one filter step (task space, ``m`` axes).

    Attributes
    ----------
    x_l, xd_l, x_f, xd_f : (m,) positions [m] and velocities [m/s]
    f_e : (m,) environment force on the follower [N]
    K_l_d, K_f_d : (m, m) desired stiffness [N/m]
    D_l_d, D_f_d : (m, m) desired damping [N s/m]
    D_l_dev : (m, m) or None, the leader's own uncompensated damping [N s/m], counted
        as dissipation (None: not counted)
    """

    x_l: np.ndarray
    xd_l: np.ndarray
    x_f: np.ndarray
    xd_f: np.ndarray
    f_e: np.ndarray
    K_l_d: np.ndarray
    K_f_d: np.ndarray
    D_l_d: np.ndarray
    D_f_d: np.ndarray
    D_l_dev: np.ndarray | None = None


@numba.njit(cache=True, nogil=True)
def _offsets(m: int, n: int) -> tuple[int, int, int, int, int, int, int, int, int, int, int]:
    """Start of each block of the packed filter array, for ``m`` axes and ``n`` gains: the states
    ``K_l, K_f (m, m), x_l_r, x_f_r, xd_f_r (m,), tank``, then the step's outputs
    ``D_l (m, m), xdd_f_r (m,), beta, lambda (n,), omega, slack, zeta, error code``.
    Returns ``(K_f, x_l_r, x_f_r, xd_f_r, tank, D_l, xdd_f_r, beta, lam, omega, size)``
    (``K_l`` starts at 0); the kernel and :class:`_Layout` both read it."""
    mm = m * m
    tank = 2 * mm + 3 * m
    D_l = tank + 1
    xdd = D_l + mm
    beta = xdd + m
    lam = beta + n
    omega = lam + n
    return mm, 2 * mm, 2 * mm + m, 2 * mm + 2 * m, tank, D_l, xdd, beta, lam, omega, omega + 4


class _Layout:
    """The blocks of the packed filter array (:func:`_offsets`) as slices."""

    def __init__(self, m: int, n: int) -> None:
        self.m, self.n = m, n
        mm = m * m
        K_f, x_l_r, x_f_r, xd_f_r, tank, D_l, xdd, beta, lam, omega, size = _offsets(m, n)
        self.K_l = slice(0, mm)
        self.K_f = slice(K_f, K_f + mm)
        self.x_l_r = slice(x_l_r, x_l_r + m)
        self.x_f_r = slice(x_f_r, x_f_r + m)
        self.xd_f_r = slice(xd_f_r, xd_f_r + m)
        self.tank = tank
        self.D_l = slice(D_l, D_l + mm)
        self.xdd_f_r = slice(xdd, xdd + m)
        self.beta = slice(beta, beta + n)
        self.lam = slice(lam, lam + n)
        self.omega = omega
        self.size = size


class PassivityOutput:
    """Filtered impedance and references to apply, and what the filter decided.

    ``K_l, K_f, D_l`` (m, m); ``x_l_r, x_f_r, xd_f_r, xdd_f_r`` (m,); ``beta`` holds
    ``[beta_1 (one or m), beta_2 (one or m), beta_3, beta_4, beta_5]`` and ``lam`` their coefficients
    ``lambda_j`` of (4.33); ``omega`` is the dissipated power (4.32) at the chosen gains,
    ``zeta`` its uncontrolled part, ``slack`` the LP slack, ``tank`` the tank level [J].
    The fields are read-only views of one array that the filter never modifies again.
    """

    __slots__ = ("_a", "_lay")

    def __init__(self, packed: np.ndarray, layout: _Layout) -> None:
        self._a, self._lay = packed, layout

    def _mat(self, sl: slice) -> np.ndarray:
        m = self._lay.m
        return self._a[sl].reshape(m, m)

    K_l = property(lambda self: self._mat(self._lay.K_l))
    K_f = property(lambda self: self._mat(self._lay.K_f))
    D_l = property(lambda self: self._mat(self._lay.D_l))
    x_l_r = property(lambda self: self._a[self._lay.x_l_r])
    x_f_r = property(lambda self: self._a[self._lay.x_f_r])
    xd_f_r = property(lambda self: self._a[self._lay.xd_f_r])
    xdd_f_r = property(lambda self: self._a[self._lay.xdd_f_r])
    beta = property(lambda self: self._a[self._lay.beta])
    lam = property(lambda self: self._a[self._lay.lam])
    omega = property(lambda self: float(self._a[self._lay.omega]))
    slack = property(lambda self: float(self._a[self._lay.omega + 1]))
    zeta = property(lambda self: float(self._a[self._lay.omega + 2]))
    tank = property(lambda self: float(self._a[self._lay.tank]))


def expand_gains(values: np.ndarray, m: int, per_axis: bool) -> np.ndarray:
    """Per-gain values ``[v_1, v_2, v_3, v_4, v_5]`` laid out as the filter's ``beta``: with
    per-axis gains ``v_1`` and ``v_2`` are repeated ``m`` times each."""
    v = np.asarray(values, dtype=float)
    if not per_axis:
        return v.copy()
    return np.concatenate([np.full(m, v[0]), np.full(m, v[1]), v[2:]])


def gain_slices(m: int, per_axis: bool) -> tuple[slice, slice]:
    """Where ``beta_1`` and ``beta_2`` sit in ``beta`` (``beta_3..5`` are always the last three)."""
    k = m if per_axis else 1
    return slice(0, k), slice(k, 2 * k)


_DESIRED = ("K_l_d", "K_f_d", "D_l_d", "D_f_d")
_FIELDS = ("x_l", "xd_l", "x_f", "xd_f", "f_e") + _DESIRED + ("D_l_dev",)
_F64 = np.dtype(np.float64)


@numba.njit(cache=True, nogil=True)
def _quad(M: np.ndarray, u: np.ndarray, v: np.ndarray) -> float:
    """``u' M v`` for small square ``M``."""
    m = u.shape[0]
    s = 0.0
    for i in range(m):
        r = 0.0
        for j in range(m):
            r += M[i, j] * v[j]
        s += u[i] * r
    return s


@numba.njit(cache=True, nogil=True)
def _is_psd(M: np.ndarray, A: np.ndarray) -> bool:
    """Symmetric positive semi-definite (and finite), by a pivoted LDL' with a relative
    tolerance; ``A`` is (m, m) scratch space. Diagonal matrices take a shortcut."""
    m = M.shape[0]
    scale = 0.0
    diagonal = True
    for i in range(m):
        for j in range(m):
            v = M[i, j]
            if not np.isfinite(v):
                return False
            scale = max(scale, abs(v))
            if i != j and v != 0.0:
                diagonal = False
    if diagonal:
        for i in range(m):
            if M[i, i] < 0.0:
                return False
        return True
    tol = 1e-10 * scale
    for i in range(m):
        for j in range(i + 1, m):
            if abs(M[i, j] - M[j, i]) > tol:
                return False
    for i in range(m):
        for j in range(m):
            A[i, j] = M[i, j]
    for k in range(m):
        # the largest remaining diagonal as pivot: a PSD matrix has no negative ones
        piv, dmax = k, A[k, k]
        for i in range(k + 1, m):
            if A[i, i] > dmax:
                piv, dmax = i, A[i, i]
        if dmax < -tol:
            return False
        if dmax <= tol:
            # with a zero pivot, what remains must vanish for a PSD matrix
            for i in range(k, m):
                for j in range(k, m):
                    if abs(A[i, j]) > 10.0 * tol:
                        return False
            return True
        if piv != k:
            for j in range(m):
                A[k, j], A[piv, j] = A[piv, j], A[k, j]
            for i in range(m):
                A[i, k], A[i, piv] = A[i, piv], A[i, k]
        for i in range(k + 1, m):
            f = A[i, k] / A[k, k]
            for j in range(k + 1, m):
                A[i, j] -= f * A[k, j]
    return True


@numba.njit(cache=True, nogil=True)
def _filter_step(x_l, xd_l, x_f, xd_f, f_e, K_l_d, K_f_d, D_l_d, D_f_d, D_dev, prev, cfg, work):
    """One filter period from the packed states ``prev`` (see :func:`_offsets`) to a new packed array.

    ``cfg = [Ts, slack_weight, per_axis, enabled, tank_on, tank_max, speed_threshold,
    beta_max_3, beta_max_4, m, p (n), beta_max (n)]`` for ``m`` axes and ``n`` gains;
    ``work`` is scratch space of at least ``5 m + 3 n + m^2`` entries. The last entry of the
    result is an error code: 0 ok, 1..4 that desired matrix is not symmetric PSD, 5 a
    measurement is not finite, 6 + k input ``k`` has the wrong shape.
    """
    m = int(cfg[9])
    mm = m * m
    n = (cfg.shape[0] - 10) // 2
    p, bmax = cfg[10:10 + n], cfg[10 + n:]
    Ts, p_slack = cfg[0], cfg[1]
    per_axis, enabled, tank_on = cfg[2] > 0.5, cfg[3] > 0.5, cfg[4] > 0.5
    tank_max, v_thr = cfg[5], cfg[6]
    iK_f, ix_l_r, ix_f_r, ixd_r, itank, iD_l, ixdd, ibeta, ilam, iomega, size = _offsets(m, n)
    out = np.zeros(size)
    vecs = (x_l, xd_l, x_f, xd_f, f_e)
    for k in range(5):
        if vecs[k].shape[0] != m:
            out[-1] = 6.0 + k
            return out
    mats_all = (K_l_d, K_f_d, D_l_d, D_f_d, D_dev)
    for k in range(5):
        if mats_all[k].shape[0] != m or mats_all[k].shape[1] != m:
            out[-1] = 11.0 + k
            return out
    K_l = prev[0:mm].reshape(m, m)
    K_f = prev[iK_f:iK_f + mm].reshape(m, m)
    x_l_r = prev[ix_l_r:ix_l_r + m]
    x_f_r = prev[ix_f_r:ix_f_r + m]
    xd_f_r = prev[ixd_r:ixd_r + m]
    tank = prev[itank]
    total = 0.0
    for i in range(m):
        total += x_l[i] + xd_l[i] + x_f[i] + xd_f[i] + f_e[i]
    if not np.isfinite(total):
        out[-1] = 5.0
        return out
    mats = (K_l_d, K_f_d, D_l_d, D_f_d)
    scratch = work[5 * m + 2 * n:5 * m + 2 * n + mm].reshape(m, m)
    for k in range(4):
        if not _is_psd(mats[k], scratch):
            out[-1] = k + 1.0
            return out
    e_l, e_f, ed_f, xt_l, xt_f = (work[0:m], work[m:2 * m], work[2 * m:3 * m], work[3 * m:4 * m],
                                  work[4 * m:5 * m])
    for i in range(m):
        e_l[i] = x_l[i] - x_l_r[i]
        e_f[i] = x_f[i] - x_f_r[i]
        ed_f[i] = xd_f[i] - xd_f_r[i]
        xt_l[i] = x_f[i] - x_l_r[i]
        xt_f[i] = x_l[i] - x_f_r[i]
    lam = out[ilam:ilam + n]
    beta = out[ibeta:ibeta + n]
    # (4.32)-(4.33), with the discrete corrections of the reference filters
    if per_axis:
        # K <- K + Ts/2 (B Kt + Kt B), B = diag(beta): 1/2 e' Kdot e = 1/2 sum_i beta_i e_i (Kt e)_i
        for i in range(m):
            r_l = 0.0
            r_f = 0.0
            for j in range(m):
                r_l += (K_l_d[i, j] - K_l[i, j]) * e_l[j]
                r_f += (K_f_d[i, j] - K_f[i, j]) * e_f[j]
            lam[i] = -0.5 * e_l[i] * r_l
            lam[m + i] = -0.5 * e_f[i] * r_f
    else:
        lam[0] = -0.5 * (_quad(K_l_d, e_l, e_l) - _quad(K_l, e_l, e_l))
        lam[1] = -0.5 * (_quad(K_f_d, e_f, e_f) - _quad(K_f, e_f, e_f))
    lam[n - 3] = _quad(K_l, e_l, xt_l) - 0.5 * Ts * cfg[7] * _quad(K_l, xt_l, xt_l)
    fe_xt = 0.0
    v2 = 0.0
    fe_v = 0.0
    for i in range(m):
        fe_xt += xt_f[i] * f_e[i]
        v2 += xd_l[i] * xd_l[i]
        fe_v += xd_l[i] * f_e[i]
    lam[n - 2] = fe_xt - 0.5 * Ts * cfg[8] * _quad(K_f, xt_f, xt_f)
    lam[n - 1] = v2
    zeta = _quad(D_l_d, xd_l, xd_l) + _quad(D_f_d, ed_f, ed_f) - fe_v + _quad(D_dev, xd_l, xd_l)
    slack = 0.0
    if enabled:
        a, b = work[5 * m:5 * m + n], work[5 * m + n:5 * m + 2 * n]
        for j in range(n):
            a[j] = lam[j] * bmax[j]
        no_injection = v_thr > 0.0 and np.sqrt(v2) < v_thr
        if no_injection:
            a[n - 1] = 0.0          # no damping injection below the speed threshold
        budget = tank / Ts if tank_on else 0.0
        slack = lp_core(a, zeta + budget, p, p_slack, b, work[5 * m + 2 * n + mm:5 * m + 3 * n + mm])
        for j in range(n):
            beta[j] = b[j] * bmax[j]
        if no_injection:
            beta[n - 1] = 0.0
    else:                            # unfiltered: stiffness and references jump to their targets
        for j in range(n - 1):
            beta[j] = 1.0 / Ts
    omega = zeta
    for j in range(n):
        omega += lam[j] * beta[j]
    if tank_on:
        tank = min(tank_max, max(0.0, tank + Ts * omega))
    b3, b4, b5 = beta[n - 3], beta[n - 2], beta[n - 1]
    for i in range(m):
        for j in range(m):
            if per_axis:                # symmetric: entry (i, j) moves at the mean of its axes' gains
                g1 = 0.5 * (beta[i] + beta[j])
                g2 = 0.5 * (beta[m + i] + beta[m + j])
            else:
                g1, g2 = beta[0], beta[1]
            out[i * m + j] = K_l[i, j] + Ts * g1 * (K_l_d[i, j] - K_l[i, j])
            out[iK_f + i * m + j] = K_f[i, j] + Ts * g2 * (K_f_d[i, j] - K_f[i, j])
            out[iD_l + i * m + j] = D_l_d[i, j]
        out[iD_l + i * m + i] += b5    # (4.27)
        out[ix_l_r + i] = x_l_r[i] + Ts * b3 * xt_l[i]
        xd_new = b4 * xt_f[i]
        out[ixd_r + i] = xd_new
        out[ixdd + i] = (xd_new - xd_f_r[i]) / Ts
        out[ix_f_r + i] = x_f_r[i] + Ts * xd_new
    out[itank] = tank
    out[iomega] = omega
    out[iomega + 1] = slack
    out[iomega + 2] = zeta
    return out


class PassivityFilter:
    """The passivity filter of section 4.2.2.2 for ``m`` task-space axes.

    The states ``K_l, K_f, x_l_r, x_f_r, xd_f_r, tank`` are readable and settable
    attributes; they live in one packed array that each :meth:`step` replaces.
    """

    def __init__(self, settings: PassivitySettings, m: int = 3) -> None:
        self.settings = settings
        self.m = m
        p = np.asarray(settings.p, dtype=float)
        bmax = np.asarray(settings.beta_max, dtype=float)
        self._p, self._bmax = expand_gains(p, m, settings.per_axis), expand_gains(bmax, m, settings.per_axis)
        self._lay = _Layout(m, self._p.size)
        self._zeros = np.zeros((m, m))
        self._shapes = ((m,), (m, m))
        self._cfg = np.concatenate([[settings.Ts, settings.slack_weight, float(settings.per_axis),
                                     float(settings.enabled), float(settings.tank), settings.tank_max,
                                     settings.damping_velocity_threshold, bmax[2], bmax[3], m],
                                    self._p, self._bmax])
        self._work = np.empty(5 * m + 3 * self._p.size + m * m)
        self.reset(np.zeros(m), np.zeros(m), np.zeros((m, m)), np.zeros((m, m)))
        # compile (or load the compiled kernel) now rather than inside the first control period
        zm, zv = self._zeros, np.zeros(m)
        _filter_step(zv, zv, zv, zv, zv, zm, zm, zm, zm, zm, self._state, self._cfg, self._work)

    def reset(self, x_l: np.ndarray, x_f: np.ndarray, K_l: np.ndarray, K_f: np.ndarray) -> None:
        """Start with references at the other robot's position and the given stiffness."""
        m, lay = self.m, self._lay
        a = np.zeros(lay.size)
        a[lay.K_l] = as_array("K_l", K_l, (m, m)).ravel()
        a[lay.K_f] = as_array("K_f", K_f, (m, m)).ravel()
        a[lay.x_l_r] = as_array("x_f", x_f, (m,))
        a[lay.x_f_r] = as_array("x_l", x_l, (m,))
        a[lay.tank] = self.settings.tank_initial if self.settings.tank else 0.0
        self._state = a

    def _set(self, sl, value, shape) -> None:
        a = self._state.copy()          # outputs already handed out keep their values
        a[sl] = np.ravel(as_array("state", value, shape))
        self._state = a

    K_l = property(lambda self: PassivityOutput(self._state, self._lay).K_l,
                   lambda self, v: self._set(self._lay.K_l, v, (self.m, self.m)))
    K_f = property(lambda self: PassivityOutput(self._state, self._lay).K_f,
                   lambda self, v: self._set(self._lay.K_f, v, (self.m, self.m)))
    x_l_r = property(lambda self: self._state[self._lay.x_l_r],
                     lambda self, v: self._set(self._lay.x_l_r, v, (self.m,)))
    x_f_r = property(lambda self: self._state[self._lay.x_f_r],
                     lambda self, v: self._set(self._lay.x_f_r, v, (self.m,)))
    xd_f_r = property(lambda self: self._state[self._lay.xd_f_r],
                      lambda self, v: self._set(self._lay.xd_f_r, v, (self.m,)))
    tank = property(lambda self: float(self._state[self._lay.tank]),
                    lambda self, v: self._set(self._lay.tank, v, ()))

    def _args(self, z: PassivityInput) -> tuple:
        return (z.x_l, z.xd_l, z.x_f, z.xd_f, z.f_e, z.K_l_d, z.K_f_d, z.D_l_d, z.D_f_d,
                self._zeros if z.D_l_dev is None else z.D_l_dev)

    def _checked(self, z: PassivityInput) -> tuple[np.ndarray, ...]:
        """The inputs as float arrays of the right shapes, or the error that names the field."""
        vec, mat = self._shapes
        return tuple(np.ascontiguousarray(as_array(f"observation.{name}", v, vec if k < 5 else mat), dtype=float)
                     for k, (name, v) in enumerate(zip(_FIELDS, self._args(z))))

    def _run(self, z: PassivityInput) -> np.ndarray:
        args = self._args(z)
        for v in args:   # numpy arrays go straight to the kernel, which checks their shapes
            if type(v) is not np.ndarray:
                args = self._checked(z)
                break
        try:
            r = _filter_step(*args, self._state, self._cfg, self._work)
        except numba.core.errors.TypingError:   # e.g. a matrix where a vector belongs
            self._checked(z)
            raise
        code = r[-1]
        if code >= 6.0:
            self._checked(z)      # raises the shape error with the field's name
        if code == 5.0:
            for name in _FIELDS[:5]:
                if not np.all(np.isfinite(getattr(z, name))):
                    raise NonFiniteError(f"observation.{name}", "contains NaN or infinity")
        if code:
            name = _DESIRED[int(code) - 1]
            raise NotPSDError(f"impedance.{name}", f"desired matrix must be symmetric positive "
                              f"semi-definite and finite, got {np.asarray(getattr(z, name)).tolist()}")
        return r

    def coefficients(self, z: PassivityInput) -> tuple[np.ndarray, float]:
        """``lambda`` and ``zeta`` of (4.33) (with the discrete corrections of the module docstring)."""
        out = PassivityOutput(self._run(z), self._lay)
        return out.lam, out.zeta

    def step(self, z: PassivityInput) -> PassivityOutput:
        """Choose the gains (4.34) and advance the filter states by one period."""
        r = self._run(z)
        self._state = r
        return PassivityOutput(r, self._lay)
