"""The compiled (numba) step of the variable impedance controller with its energy layer.

:class:`~bilateral.control.impedance.vic.VariableImpedanceTeleop` runs one control period
as three compiled calls around nothing but argument passing: :func:`vic_pre` (the storage
(4.11) at the filter's states, the two port observers and the tank of observed
dissipation of :mod:`~bilateral.control.impedance.layer`, the held-damper limit, the
filter's budget), the passivity filter's own kernel
:func:`~bilateral.control.impedance.kernel.filter_step` (4.23)-(4.34), and
:func:`vic_post` (the laws (4.5)-(4.8) with the damping-force smoothing of section
5.2.4.3, the layer's passivity controller, the joint torques ``J' f``). Only the
desired-impedance profile, a Python callable, runs outside. The arithmetic is the Python
reference path's (:meth:`~bilateral.control.impedance.vic.VariableImpedanceTeleop.step`
with ``compiled=False``) in the same order; numpy's matrix-vector products may use fused
multiply-adds, so the two agree to round-off per period, not bit for bit.

The filter's kernel is the one :class:`~bilateral.control.impedance.passivity.PassivityFilter`
runs, called from Python between the two, not compiled into one larger function: numba
compiles and optimises every callee again inside each caller, so a single kernel around the
filter compiled the filter's code twice on an empty cache (what a new user and CI pay), for
a few microseconds per period saved in argument passing.

Arrays. The settings are packed once into a configuration vector (:class:`VCfg`); the
controller's own states (the observers, the tank and its margin, the damper of the
passivity controller, the smoothing filter) live in a state vector (:class:`StateLayout`)
that only :func:`vic_post` changes, after every input passed its checks (a refused period
leaves the controller as it was). Per period the filter allocates its new packed array and
:func:`vic_post` one output array (:class:`OutputLayout`); the records built from them keep
their values after later steps. The scratch space is allocated once by the caller. The
kernels never divide by zero (their divisors are the period, the inertia and guarded
speeds), so they use numpy's error model, without numba's division checks.

The joint state is taken to have as many joints as task axes (the 3-DoF arms).
"""

from __future__ import annotations

from enum import IntEnum

import numba
import numpy as np

from bilateral.control.impedance.kernel import offsets

__all__ = [
    "Flag",
    "OutputLayout",
    "SHAPE",
    "StateLayout",
    "VCfg",
    "smallest_eigenvalue",
    "vic_post",
    "vic_pre",
    "work_size",
]


class VCfg(IntEnum):
    """Entries of the controller's configuration vector; ``D_l^d (m, m)`` starts at ``D_L_D``, then
    the filter's gain limits ``beta_max (n)``."""

    TS = 0
    M_F = 1
    WN = 2
    LAYER_ON = 3
    CAPACITY = 4
    ALPHA_MAX = 5
    COUNT_FRICTION = 6
    DECAY = 7
    SCALING = 8
    AXES = 9
    D_L_D = 10


class Flag(IntEnum):
    """Bits of the ``flags`` argument: which optional inputs are present."""

    FOLLOWER_D = 1
    LEADER_B = 2
    FOLLOWER_B = 4
    REFERENCE = 8
    BETA4_LIMIT = 16
    LEADER_BOOKED = 32


_FOLLOWER_D, _LEADER_B, _FOLLOWER_B = int(Flag.FOLLOWER_D), int(Flag.LEADER_B), int(Flag.FOLLOWER_B)
_REFERENCE, _BETA4, _LEADER_BOOKED = int(Flag.REFERENCE), int(Flag.BETA4_LIMIT), int(Flag.LEADER_BOOKED)

# a port's block: booked energy, its actuator part, stored energy, "observed once", "torque held",
# then the last joint angles (m) and the held torque (m)
PORT_ENERGY, PORT_ACTUATOR, PORT_STORED, PORT_SEEN, PORT_HELD, PORT_Q = 0, 1, 2, 3, 4, 5
# what vic_pre hands to vic_post in the scratch space: the storage, both ports' three energies, the
# tank and the margin after the booking, the held-damper limit, both robots' joint angles (2 m);
# then the kernels' own scratch (from _W_Q + 2 m)
_W_V, _W_PORTS, _W_TANK, _W_MARGIN, _W_LIMIT, _W_Q = 0, 1, 7, 8, 9, 10
N_SCALARS = 10


class StateLayout:
    """Where each state sits in the controller's state vector for ``m`` axes: the two ports' blocks
    (``leader``, ``follower``: slices), the tank, the observed margin, the passivity controller's
    damping, the storage of the last sample and whether there was one, the smoothing filter's value
    and rate (``(m,)`` each, from ``smooth``)."""

    def __init__(self, m: int) -> None:
        port = PORT_Q + 2 * m
        self.m = m
        self.leader, self.follower = slice(0, port), slice(port, 2 * port)
        self.tank = 2 * port
        self.margin, self.alpha, self.V, self.has_V = self.tank + 1, self.tank + 2, self.tank + 3, self.tank + 4
        self.smooth = self.tank + 5
        self.size = self.tank + 5 + 2 * m


class OutputLayout:
    """The blocks of :func:`vic_post`'s output array for ``m`` axes: the scalars ``omega, slack,
    zeta, V, E_obs_leader, E_obs_follower, margin, modulated, alpha, tank``, then ``f_l, f_f, tau_l,
    tau_f, f_l_felt, f_damping`` (``(m,)`` each), then (with an external reference) the filter's
    next state of ``size`` entries."""

    def __init__(self, m: int, size: int) -> None:
        v = N_SCALARS
        self.scalars = slice(0, v)
        self.f_l, self.f_f = slice(v, v + m), slice(v + m, v + 2 * m)
        self.tau_l, self.tau_f = slice(v + 2 * m, v + 3 * m), slice(v + 3 * m, v + 4 * m)
        self.f_l_felt, self.f_damping = slice(v + 4 * m, v + 5 * m), slice(v + 5 * m, v + 6 * m)
        self.next_state = slice(v + 6 * m, v + 6 * m + size)


SHAPE = 100
"""The status of :func:`vic_pre` or :func:`vic_post` when an input has the wrong shape."""


def work_size(m: int) -> int:
    """Entries of the kernels' scratch space for ``m`` axes."""
    return _W_Q + 7 * m + m * m


@numba.njit(cache=True, nogil=True, error_model="numpy")
def smallest_eigenvalue(M: np.ndarray, A: np.ndarray) -> float:
    """Smallest eigenvalue of the symmetric ``M (m, m)`` by cyclic Jacobi rotations (``A`` is
    ``(m, m)`` scratch space): accurate to a few units of ``eps max|M|``."""
    m = M.shape[0]
    for i in range(m):
        for j in range(m):
            A[i, j] = M[i, j]
    for _ in range(60):
        off = 0.0
        scale = 0.0
        for i in range(m):
            scale += A[i, i] * A[i, i]
            for j in range(i + 1, m):
                off += A[i, j] * A[i, j]
        if off <= 1e-36 * scale:
            break
        for p in range(m):
            for q in range(p + 1, m):
                apq = A[p, q]
                if apq == 0.0:
                    continue
                theta = (A[q, q] - A[p, p]) / (2.0 * apq)
                t = 1.0 / (abs(theta) + np.sqrt(theta * theta + 1.0))
                if theta < 0.0:
                    t = -t
                c = 1.0 / np.sqrt(t * t + 1.0)
                s = t * c
                for k in range(m):  # A <- A G (columns p, q), then G' A (rows p, q)
                    akp = A[k, p]
                    A[k, p] = c * akp - s * A[k, q]
                    A[k, q] = s * akp + c * A[k, q]
                for k in range(m):
                    apk = A[p, k]
                    A[p, k] = c * apk - s * A[q, k]
                    A[q, k] = s * apk + c * A[q, k]
    lo = A[0, 0]
    for i in range(1, m):
        lo = min(lo, A[i, i])
    return lo


@numba.njit(cache=True, nogil=True, error_model="numpy")
def vic_pre(
    Lx, Lxd, LH, Lq, Lqd, LHq, LB, LU, Fx, Fxd, Fq, Fqd, FHq, FB, FU, f_e, K_f_d, D_f_d, LD, flags,
    beta4_limit, h, booked, prev, prev2, cfg, vcfg, state, work,
):  # fmt: skip
    """The part of a period before the filter: returns 0, or ``SHAPE`` when one of its inputs has the
    wrong shape.

    Writes the storage (4.11), the observers' bookings, the tank and margin, the held-damper limit
    and both joint states into ``work``, the filter's limits of ``beta_4, beta_5`` into ``cfg`` and
    its input state (``prev`` with the observed tank, when the layer is on) into ``prev2``; changes
    no state.

    Parameters
    ----------
    Lx, Lxd, LH, Lq, Lqd, LHq, LB, LU
        The leader's ``x, xd (m,), H (m, m)``, joint state ``q, qd (m,)``, ``H_q (m, m)``, joint
        friction ``B (m,)`` and potential energy ``U`` [J].
    Fx, Fxd, Fq, Fqd, FHq, FB, FU
        The follower's.
    f_e, K_f_d, D_f_d, LD
        The filter's other inputs (their shapes checked here): the environment force ``(m,)`` [N],
        the desired follower impedance ``(m, m)`` [N/m, N s/m], the leader's uncompensated damping
        ``(m, m)`` [N s/m].
    flags : int
        The :class:`Flag` bits of the optional inputs that are present.
    beta4_limit : float
        Cap on ``beta_4`` (with ``Flag.BETA4_LIMIT``) [1/s].
    h : float
        The time since the last sample [s]: the friction bound's interval.
    booked : float
        The leader's port energy booked at its own site, cumulative [J] (with ``Flag.LEADER_BOOKED``:
        the leader's port then books its increment, the booked total kept where the stored energy is).
    prev, prev2 : arrays
        The filter's packed array (not modified), and where its input copy is written.
    cfg : array
        The filter's configuration vector.
    vcfg : array
        The controller's configuration vector (:class:`VCfg`).
    state : array
        The controller's states (:class:`StateLayout`), read only.
    work : array
        Scratch space of :func:`work_size` entries.
    """
    m = int(vcfg[VCfg.AXES])
    mm = m * m
    ok = Lx.shape[0] == m and Lxd.shape[0] == m and Lq.shape[0] == m and Lqd.shape[0] == m and LB.shape[0] == m
    ok = ok and Fx.shape[0] == m and Fxd.shape[0] == m and Fq.shape[0] == m and Fqd.shape[0] == m
    ok = ok and FB.shape[0] == m and f_e.shape[0] == m and LH.shape[0] == m and LH.shape[1] == m
    ok = ok and LHq.shape[0] == m and LHq.shape[1] == m and FHq.shape[0] == m and FHq.shape[1] == m
    ok = ok and K_f_d.shape[0] == m and K_f_d.shape[1] == m and D_f_d.shape[0] == m and D_f_d.shape[1] == m
    if not (ok and LD.shape[0] == m and LD.shape[1] == m):
        return SHAPE
    n = vcfg.shape[0] - VCfg.D_L_D - mm
    iK_f, ix_l_r, ix_f_r, ixd_r, itank = offsets(m, n)[:5]
    Ts = vcfg[VCfg.TS]
    layer_on = vcfg[VCfg.LAYER_ON] > 0.5
    # the storage (4.11) at the observed state, with the filter's states before this period, in
    # numpy's order of 0.5 * u @ M @ u for each term
    w = _W_Q + 2 * m
    for i in range(m):
        work[w + i] = Lx[i] - prev[ix_l_r + i]
        work[w + m + i] = Fx[i] - prev[ix_f_r + i]
        work[w + 2 * m + i] = Fxd[i] - prev[ixd_r + i]
    t0, t1, t2, t3 = 0.0, 0.0, 0.0, 0.0
    for j in range(m):
        r0, r1, r3 = 0.0, 0.0, 0.0
        for i in range(m):
            r0 += 0.5 * Lxd[i] * LH[i, j]
            r1 += 0.5 * work[w + i] * prev[i * m + j]
            r3 += 0.5 * work[w + m + i] * prev[iK_f + i * m + j]
        t0 += r0 * Lxd[j]
        t1 += r1 * work[w + j]
        t2 += 0.5 * vcfg[VCfg.M_F] * work[w + 2 * m + j] * work[w + 2 * m + j]
        t3 += r3 * work[w + m + j]
    V = t0 + t1 + t2 + t3
    # the two port observers (RobotPortObserver.observe), booked into the scratch space
    port = PORT_Q + 2 * m
    dE = 0.0
    for k in range(2):
        q, qd, H_q = (Lq, Lqd, LHq) if k == 0 else (Fq, Fqd, FHq)
        B, U = (LB, LU) if k == 0 else (FB, FU)
        friction = vcfg[VCfg.COUNT_FRICTION] > 0.5 and (flags & (_LEADER_B if k == 0 else _FOLLOWER_B)) != 0
        b = k * port
        stored = 0.0
        for j in range(m):
            r = 0.0
            for i in range(m):
                r += 0.5 * qd[i] * H_q[i, j]
            stored += r * qd[j]
        stored += U
        w_act, de = 0.0, 0.0
        act, energy = state[b + PORT_ACTUATOR], state[b + PORT_ENERGY]
        seen = state[b + PORT_SEEN] > 0.5
        if k == 0 and (flags & _LEADER_BOOKED) != 0:  # booked at the leader's site: its increment
            stored = booked
            if seen:
                de = booked - state[b + PORT_STORED]
                energy += de
        else:
            if seen and state[b + PORT_HELD] > 0.5:  # the held torque times the joint increments
                for i in range(m):
                    w_act += state[b + PORT_Q + m + i] * (q[i] - state[b + PORT_Q + i])
                act += w_act
            if seen:
                de = stored - state[b + PORT_STORED] - w_act
                if friction:  # the friction bound dq' B dq / h
                    f = 0.0
                    for i in range(m):
                        dq = q[i] - state[b + PORT_Q + i]
                        f += dq * (B[i] * dq)
                    de += f / h
                energy += de
        work[_W_PORTS + 3 * k] = energy
        work[_W_PORTS + 3 * k + 1] = act
        work[_W_PORTS + 3 * k + 2] = stored
        for i in range(m):
            work[_W_Q + k * m + i] = q[i]
        dE += de
    it = 2 * port
    tank, margin = state[it], state[it + 1]
    if state[it + 4] > 0.5:
        dM = dE - (V - state[it + 3])
        margin += dM
        tank = min(vcfg[VCfg.CAPACITY], tank + dM)
    # a held damping force must not reverse the leader's velocity: beta_5 Ts <= m / 2
    limit = 0.0
    if layer_on:
        limit = 0.5 * smallest_eigenvalue(LH, work[w + 5 * m : w + 5 * m + mm].reshape(m, m)) / Ts
    work[_W_V] = V
    work[_W_TANK] = tank
    work[_W_MARGIN] = margin
    work[_W_LIMIT] = limit
    nc, ib = cfg.shape[0], VCfg.D_L_D + mm
    cfg[nc - 1] = min(vcfg[ib + n - 1], max(0.0, limit)) if layer_on else vcfg[ib + n - 1]
    cfg[nc - 2] = min(vcfg[ib + n - 2], max(0.0, beta4_limit)) if (flags & _BETA4) != 0 else vcfg[ib + n - 2]
    for i in range(prev.shape[0]):
        prev2[i] = prev[i]
    if layer_on:  # the filter's budget is the observed tank (a debt when negative)
        prev2[itank] = tank
    return 0


@numba.njit(cache=True, nogil=True, error_model="numpy")
def vic_post(
    fout, prev, Lx, Lxd, Lg, LJ, Fx, Fxd, FH, FCxd, Fg, FJ, FD, f_e, D_f_d, x_ext, xd_ext, flags,
    vcfg, state, work,
):  # fmt: skip
    """The part of a period after the filter: the laws, the passivity controller, the torques, and the
    new states. Returns the output array (:class:`OutputLayout`) and 0, or ``SHAPE`` when one of its
    inputs has the wrong shape (then no state changed).

    Parameters
    ----------
    fout : array
        The filter's new packed array.
    prev : array
        The filter's packed array before this period (its follower reference is the law's).
    Lx, Lxd, Lg, LJ
        The leader's ``x, xd, g (m,)`` and ``J (m, m)``.
    Fx, Fxd, FH, FCxd, Fg, FJ, FD
        The follower's ``x, xd (m,)``, ``H (m, m)``, ``C xd, g (m,)``, ``J (m, m)`` and its own
        damping ``D (m, m)`` (compensated, with ``Flag.FOLLOWER_D``).
    f_e : (m,) array
        Measured environment force [N].
    D_f_d : (m, m) array
        The desired follower damping of this period [N s/m].
    x_ext, xd_ext : (m,) arrays
        The external follower reference (with ``Flag.REFERENCE``) [m, m/s].
    flags : int
        The :class:`Flag` bits.
    vcfg : array
        The controller's configuration vector (:class:`VCfg`).
    state : array
        The controller's states (:class:`StateLayout`), updated.
    work : array
        The scratch space :func:`vic_pre` wrote.
    """
    m = int(vcfg[VCfg.AXES])
    mm = m * m
    reference = (flags & _REFERENCE) != 0
    n = vcfg.shape[0] - VCfg.D_L_D - mm
    iK_f, ix_l_r, ix_f_r, ixd_r, itank, iD_l, ixdd, ibeta, ilam, iomega, size = offsets(m, n)
    v = N_SCALARS
    out = np.zeros(v + 6 * m + (size if reference else 0))
    ok = Lg.shape[0] == m and FCxd.shape[0] == m and Fg.shape[0] == m and x_ext.shape[0] == m
    ok = ok and xd_ext.shape[0] == m and LJ.shape[0] == m and LJ.shape[1] == m and FH.shape[0] == m
    ok = ok and FH.shape[1] == m and FJ.shape[0] == m and FJ.shape[1] == m and FD.shape[0] == m
    if not (ok and FD.shape[1] == m):
        return out, SHAPE
    Ts, M_f, wn = vcfg[VCfg.TS], vcfg[VCfg.M_F], vcfg[VCfg.WN]
    layer_on = vcfg[VCfg.LAYER_ON] > 0.5
    it = 2 * (PORT_Q + 2 * m)  # the layer's block, after both ports
    ism = it + 5
    w = _W_Q + 2 * m  # scratch: u_imp, the smoothing rate, the correction, its scratch (2 m)
    iF_f, iT_l, iT_f, iFelt, iDamp = v + m, v + 2 * m, v + 3 * m, v + 4 * m, v + 5 * m
    # (4.5)-(4.6): leader, M_l = H_l, D_l = D_l^d + beta_5 I (4.27), the damping force smoothed
    beta5 = fout[ibeta + n - 1]
    for i in range(m):
        fd = beta5 * Lxd[i]
        if wn > 0.0:  # virtual mass-spring: y'' = wn^2 (f_damp - y) - 2 wn y', semi-implicit Euler
            y = state[ism + i]
            work[w + m + i] = (state[ism + m + i] + Ts * wn * wn * (fd - y)) / (1.0 + 2.0 * wn * Ts)
            fd = y + Ts * work[w + m + i]
        out[iDamp + i] = fd
    for i in range(m):
        dl, kl = 0.0, 0.0
        for j in range(m):
            dl += vcfg[VCfg.D_L_D + i * m + j] * Lxd[j]
        for j in range(m):
            kl += fout[i * m + j] * (Lx[j] - fout[ix_l_r + j])
        out[v + i] = Lg[i] + f_e[i] - dl - out[iDamp + i] - kl
    # (4.7)-(4.8): follower, on the reference state of this sample accelerated over the period
    for i in range(m):
        xdd = (xd_ext[i] - prev[ixd_r + i]) / Ts if reference else fout[ixdd + i]
        dd, kf = 0.0, 0.0
        for j in range(m):
            dd += D_f_d[i, j] * (Fxd[j] - prev[ixd_r + j])
        for j in range(m):
            kf += fout[iK_f + i * m + j] * (Fx[j] - prev[ix_f_r + j])
        work[w + i] = xdd - (dd + kf - f_e[i]) / M_f
    for i in range(m):
        hu, dx = 0.0, 0.0
        for j in range(m):
            hu += FH[i, j] * work[w + j]
        out[iF_f + i] = FCxd[i] + Fg[i] - f_e[i] + hu
        if (flags & _FOLLOWER_D) != 0:  # the follower's own damping is compensated
            for j in range(m):
                dx += FD[i, j] * Fxd[j]
            out[iF_f + i] = out[iF_f + i] + dx
    # the passivity controller pays what the tank cannot (the tank's level at the end of the
    # period): EnergyLayer.control at the leader's port, its net force felt = f_l - g
    tank = work[_W_TANK]
    alpha, modulated = state[it + 2], 0.0
    if layer_on:
        debt = -(tank + fout[iomega] * Ts)
        limit, amax, decay = work[_W_LIMIT], vcfg[VCfg.ALPHA_MAX], vcfg[VCfg.DECAY]
        idf, ids = w + 2 * m, w + 3 * m
        power, v2 = 0.0, 0.0
        for i in range(m):
            work[idf + i] = 0.0
            work[ids + i] = 0.0
            v2 += Lxd[i] * Lxd[i]
        scale = vcfg[VCfg.SCALING] > 0.5
        removed, rest = 0.0, 0.0
        if decay == 0.0 and scale:  # modulate: scaling first, then a saturated damper
            rest = debt
            alpha = 0.0
        else:  # damp: a damper that rises at once and decays, then the scaling alone on what is left
            lim = min(amax, limit)
            need = min(lim, debt / (Ts * v2)) if debt > 0.0 and v2 > 0.0 else 0.0
            alpha = min(lim, max(need, decay * alpha))
            for i in range(m):
                work[idf + i] = -alpha * Lxd[i]
            removed = alpha * v2 * Ts
            rest = debt - removed if scale and debt > removed else 0.0
        if rest > 0.0:  # the scaling stage: the force component along the velocity that delivers power
            left = rest / Ts
            for i in range(m):
                power += (out[v + i] - Lg[i] + work[idf + i]) * Lxd[i]
            if not (left <= 0.0 or power <= 0.0 or v2 <= 0.0):
                take = min(power, left)
                for i in range(m):
                    work[ids + i] -= (take / v2) * Lxd[i]
                left -= take
            if decay == 0.0 and scale:  # modulate's second stage: the saturated damper
                left_e = left * Ts
                alpha = min(amax, left_e / (Ts * v2)) if left_e > 0.0 and v2 > 0.0 else 0.0
                removed = debt - left_e
                if alpha > 0.0:
                    a_i = min(alpha, limit)
                    for i in range(m):
                        work[ids + i] -= a_i * Lxd[i]
                    removed += a_i * v2 * Ts
                removed = min(removed, debt)
            else:
                removed = removed + min(rest - left * Ts, rest)
        modulated = removed
        for i in range(m):
            out[v + i] = out[v + i] + (work[idf + i] + work[ids + i])
    for j in range(m):
        tl, tf = 0.0, 0.0
        for i in range(m):
            tl += LJ[i, j] * out[v + i]
            tf += FJ[i, j] * out[iF_f + i]
        out[iT_l + j] = tl
        out[iT_f + j] = tf
    for i in range(m):
        out[iFelt + i] = out[v + i] - Lg[i]
    out[0], out[1], out[2], out[3] = fout[iomega], fout[iomega + 1], fout[iomega + 2], work[_W_V]
    out[4], out[5], out[6] = work[_W_PORTS], work[_W_PORTS + 3], work[_W_MARGIN]
    out[7], out[8], out[9] = modulated, alpha if layer_on else 0.0, fout[itank]
    # the new states: the observers (their torques held until the next sample), the tank, the smoothing
    port = PORT_Q + 2 * m
    for k in range(2):
        b = k * port
        state[b + PORT_ENERGY] = work[_W_PORTS + 3 * k]
        state[b + PORT_ACTUATOR] = work[_W_PORTS + 3 * k + 1]
        state[b + PORT_STORED] = work[_W_PORTS + 3 * k + 2]
        state[b + PORT_SEEN] = 1.0
        state[b + PORT_HELD] = 1.0
        for i in range(m):
            state[b + PORT_Q + i] = work[_W_Q + k * m + i]
            state[b + PORT_Q + m + i] = out[(iT_l if k == 0 else iT_f) + i]
    state[it], state[it + 1], state[it + 2], state[it + 3], state[it + 4] = (
        tank,
        work[_W_MARGIN],
        alpha,
        work[_W_V],
        1.0,
    )
    if wn > 0.0:
        for i in range(m):
            state[ism + i] = out[iDamp + i]
            state[ism + m + i] = work[w + m + i]
    if reference:  # the filter's next state follows the external reference
        nxt = v + 6 * m
        for i in range(size):
            out[nxt + i] = fout[i]
        for i in range(m):
            out[nxt + ix_f_r + i] = x_ext[i]
            out[nxt + ixd_r + i] = xd_ext[i]
    return out, 0
