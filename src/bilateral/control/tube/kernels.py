"""Compiled (numba) assembly of the tube QP: propagation, constraint rows and cost.

:mod:`bilateral.control.tube.problem` states what the rows and the cost are; these
kernels write them with plain loops over the horizon (the blocks are a few
numbers wide), so that a rebuild after an SML update costs tens of microseconds
instead of the hundreds that many small NumPy operations take. :func:`qp_vectors`
writes each step's ``f`` and ``b`` into the problem's buffers. The tests check
them against the NumPy formulas of the module docstring, written out again.
"""

from __future__ import annotations

import numba
import numpy as np

__all__ = ["assemble_cost", "assemble_rows", "propagate", "qp_vectors"]


@numba.njit(cache=True, nogil=True)
def propagate(A: np.ndarray, B: np.ndarray, E: np.ndarray, N: int, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``Phi (N+1, nx, nx)``, ``Gamma (N+1, nx, n)``, ``Psi (N+1, nx)``: ``x_k = Phi_k x0 + Gamma_k xi + Psi_k f``
    for ``x+ = A x + B v_k + E f``, ``v_k = xi[2k:2k+2]`` (3.48).

    Parameters
    ----------
    A : (nx, nx) array
        Closed-loop dynamics ``A_theta + B K``.
    B : (nx, nu) array
        Input matrix.
    E : (nx,) array
        Input vector of the human force.
    N : int
        Horizon.
    n : int
        Number of decision variables (columns of ``Gamma``).
    """
    nx, nu = B.shape
    Phi = np.zeros((N + 1, nx, nx))
    Gam = np.zeros((N + 1, nx, n))
    Psi = np.zeros((N + 1, nx))
    for i in range(nx):
        Phi[0, i, i] = 1.0
    for k in range(N):
        for i in range(nx):
            for j in range(nx):
                acc = 0.0
                for m in range(nx):
                    acc += A[i, m] * Phi[k, m, j]
                Phi[k + 1, i, j] = acc
            for j in range(nu * k):  # the earlier inputs, propagated
                acc = 0.0
                for m in range(nx):
                    acc += A[i, m] * Gam[k, m, j]
                Gam[k + 1, i, j] = acc
            for j in range(nu):
                Gam[k + 1, i, nu * k + j] = B[i, j]
            acc = E[i]
            for m in range(nx):
                acc += A[i, m] * Psi[k, m]
            Psi[k + 1, i] = acc
    return Phi, Gam, Psi


@numba.njit(cache=True, nogil=True)
def _row(out: np.ndarray, r: int, H: np.ndarray, i: int, M: np.ndarray, ncols: int) -> None:
    """``out[r, :ncols] += H[i] @ M[:, :ncols]``."""
    for j in range(ncols):
        acc = 0.0
        for m in range(H.shape[1]):
            acc += H[i, m] * M[m, j]
        out[r, j] += acc


@numba.njit(cache=True, nogil=True)
def assemble_rows(
    Phi: np.ndarray,
    Gam: np.ndarray,
    Psi: np.ndarray,
    rho: float,
    G: np.ndarray,
    L_B: float,
    H_cl: np.ndarray,
    H_U: np.ndarray,
    c: np.ndarray,
    H_P: np.ndarray,
    XvA: np.ndarray,
    Xf: np.ndarray,
    d_bar: float,
    margin: float,
    N: int,
    keep0: np.ndarray,
):
    """The rows ``A xi <= b0 + Bx x0 + Bf f`` of :func:`bilateral.control.tube.problem.constraint_rows`,
    in its order: growth (k, g), tightened (k, j; at k = 0 only the rows ``keep0``), terminal set,
    terminal invariance, terminal admissibility.

    Parameters
    ----------
    Phi, Gam, Psi : (N+1, nx, nx), (N+1, nx, n), (N+1, nx) array
        The nominal propagation (:func:`propagate`).
    rho : float
        Contraction of the tube (B.10) at the set's centre.
    G : (n_g, nx) array
        Growth rows ``G(eta)``.
    L_B : float
        Lipschitz constant ``L_B(eta)`` (B.12).
    H_cl : (n_c, nx) array
        ``H_X + H_U K``.
    H_U : (n_c, 2) array
        Input coefficients of the constraints.
    c : (n_c,) array
        Tightening constants (3.34).
    H_P : (n_f, nx) array
        Facets of ``P_0``.
    XvA : (nx, n) array
        ``x_eq = XvA xi + Xf f``: the forced equilibrium's dependence on ``v_N``.
    Xf : (nx,) array
        Its dependence on the human force.
    d_bar : float
        Disturbance bound (B.15).
    margin : float
        ``1 - rho - L_B``, of the terminal invariance rows.
    N : int
        Horizon.
    keep0 : (n_c,) bool array
        The constraint rows kept at ``k = 0``.
    """
    nx, n = Gam.shape[1], Gam.shape[2]
    ng, nc, nf = G.shape[0], H_cl.shape[0], H_P.shape[0]
    iW, ivN, isb = 2 * N, 3 * N, 3 * N + 2
    n0 = 0
    for j in range(nc):
        n0 += keep0[j]
    m = N * ng + (N - 1) * nc + n0 + nf + ng + nc
    A = np.zeros((m, n))
    Bx = np.zeros((m, nx))
    Bf = np.zeros(m)
    b0 = np.zeros(m)
    S = np.zeros((N + 1, n))  # s_k = S_k . xi
    for k in range(N):
        for j in range(k):
            S[k + 1, iW + j] = rho * S[k, iW + j]
        S[k + 1, iW + k] = 1.0
    r = 0
    for k in range(N):  # growth rows (B.18)
        for i in range(ng):
            _row(A, r, G, i, Gam[k], 2 * k)
            for j in range(k):
                A[r, iW + j] += L_B * S[k, iW + j]
            A[r, iW + k] -= 1.0
            _row(Bx, r, G, i, Phi[k], nx)
            acc = 0.0
            for q in range(nx):
                acc += G[i, q] * Psi[k, q]
            for q in range(nx):
                Bx[r, q] = -Bx[r, q]
            Bf[r] = -acc
            b0[r] = -d_bar
            r += 1
    for k in range(N):  # tightened constraints (3.53)
        for i in range(nc):
            if k == 0 and not keep0[i]:
                continue
            _row(A, r, H_cl, i, Gam[k], 2 * k)
            A[r, 2 * k] += H_U[i, 0]
            A[r, 2 * k + 1] += H_U[i, 1]
            for j in range(k):
                A[r, iW + j] += c[i] * S[k, iW + j]
            _row(Bx, r, H_cl, i, Phi[k], nx)
            acc = 0.0
            for q in range(nx):
                acc += H_cl[i, q] * Psi[k, q]
                Bx[r, q] = -Bx[r, q]
            Bf[r] = -acc
            b0[r] = 1.0
            r += 1
    for i in range(nf):  # terminal set: H_P (x_bar_N - x_eq) + s_N <= s_bar
        _row(A, r, H_P, i, Gam[N], 2 * N)
        for j in range(2):
            acc = 0.0
            for q in range(nx):
                acc += H_P[i, q] * XvA[q, ivN + j]
            A[r, ivN + j] -= acc
        for j in range(N):
            A[r, iW + j] += S[N, iW + j]
        A[r, isb] -= 1.0
        _row(Bx, r, H_P, i, Phi[N], nx)
        acc = 0.0
        for q in range(nx):
            acc += H_P[i, q] * (Psi[N, q] - Xf[q])
            Bx[r, q] = -Bx[r, q]
        Bf[r] = -acc
        r += 1
    for i in range(ng):  # terminal invariance: G x_eq - margin s_bar <= -d_bar
        for j in range(2):
            acc = 0.0
            for q in range(nx):
                acc += G[i, q] * XvA[q, ivN + j]
            A[r, ivN + j] = acc
        A[r, isb] = -margin
        acc = 0.0
        for q in range(nx):
            acc += G[i, q] * Xf[q]
        Bf[r] = -acc
        b0[r] = -d_bar
        r += 1
    for i in range(nc):  # terminal admissibility: H_cl x_eq + H_U v_N + c s_bar <= 1
        for j in range(2):
            acc = 0.0
            for q in range(nx):
                acc += H_cl[i, q] * XvA[q, ivN + j]
            A[r, ivN + j] = acc + H_U[i, j]
        A[r, isb] = c[i]
        acc = 0.0
        for q in range(nx):
            acc += H_cl[i, q] * Xf[q]
        Bf[r] = -acc
        b0[r] = 1.0
        r += 1
    return A, Bx, Bf, b0


@numba.njit(cache=True, nogil=True)
def assemble_cost(
    Phh: np.ndarray,
    Gah: np.ndarray,
    Psh: np.ndarray,
    K: np.ndarray,
    Gz: np.ndarray,
    Fz: np.ndarray,
    Q: np.ndarray,
    R: np.ndarray,
    P: np.ndarray,
    N: int,
):
    """``H, Fx, Ff`` of the stage costs and ``z_N' P z_N`` (see :func:`~bilateral.control.tube.problem.cost_matrices`).

    Parameters
    ----------
    Phh, Gah, Psh : (N+1, nx, nx), (N+1, nx, n), (N+1, nx) array
        Propagation with the estimate ``theta_hat`` (:func:`propagate`).
    K : (nu, nx) array
        Pre-stabilising feedback.
    Gz : (nz, nx) array
        State part of the performance vector ``z = Gz x + Fz u``.
    Fz : (nz, nu) array
        Input part of the performance vector.
    Q, R, P : (nz, nz), (nu, nu), (nz, nz) array
        Stage weights on ``z`` and ``u``, terminal weight on ``z_N``.
    N : int
        Horizon.
    """
    nx, n = Gah.shape[1], Gah.shape[2]
    nz, nu = Gz.shape[0], K.shape[0]
    Z = np.zeros(((N + 1) * nz, n))  # z_hat_k = Z_k xi + Zx_k x0 + Zf_k f
    Zx = np.zeros(((N + 1) * nz, nx))
    Zf = np.zeros((N + 1) * nz)
    U = np.zeros((N * nu, n))
    Ux = np.zeros((N * nu, nx))
    Uf = np.zeros(N * nu)
    for k in range(N):
        for a in range(nu):
            r = k * nu + a
            _row(U, r, K, a, Gah[k], n)
            U[r, 2 * k + a] += 1.0
            _row(Ux, r, K, a, Phh[k], nx)
            acc = 0.0
            for q in range(nx):
                acc += K[a, q] * Psh[k, q]
            Uf[r] = acc
    for k in range(N + 1):
        for z in range(nz):
            r = k * nz + z
            _row(Z, r, Gz, z, Gah[k], n)
            _row(Zx, r, Gz, z, Phh[k], nx)
            acc = 0.0
            for q in range(nx):
                acc += Gz[z, q] * Psh[k, q]
            Zf[r] = acc
            if k < N:
                for a in range(nu):
                    fz = Fz[z, a]
                    if fz != 0.0:
                        for j in range(n):
                            Z[r, j] += fz * U[k * nu + a, j]
                        for j in range(nx):
                            Zx[r, j] += fz * Ux[k * nu + a, j]
                        Zf[r] += fz * Uf[k * nu + a]
    W = np.zeros(((N + 1) * nz, (N + 1) * nz))  # block-diagonal weights: Q on the stages, P at the end
    for k in range(N + 1):
        M = Q if k < N else P
        for i in range(nz):
            for j in range(nz):
                W[k * nz + i, k * nz + j] = M[i, j]
    WR = np.zeros((N * nu, N * nu))
    for k in range(N):
        for i in range(nu):
            for j in range(nu):
                WR[k * nu + i, k * nu + j] = R[i, j]
    WZ = W @ Z
    RU = WR @ U
    H = 2.0 * (Z.T @ WZ + U.T @ RU)
    Fx = 2.0 * (WZ.T @ Zx + RU.T @ Ux)
    Ff = 2.0 * (WZ.T @ Zf + RU.T @ Uf)
    return H, Fx, Ff


@numba.njit(cache=True, nogil=True)
def qp_vectors(
    Fx: np.ndarray,
    Ff: np.ndarray,
    b0: np.ndarray,
    Bx: np.ndarray,
    Bf: np.ndarray,
    x0: np.ndarray,
    f_h: float,
    f: np.ndarray,
    b: np.ndarray,
) -> None:
    """A step's QP vectors, ``f = Fx x0 + Ff f_h`` and ``b = b0 + Bx x0 + Bf f_h``, written into ``f, b``.

    Parameters
    ----------
    Fx, Ff : (n, nx), (n,) array
        The linear cost's dependence on the state and the human force.
    b0, Bx, Bf : (m,), (m, nx), (m,) array
        The right-hand side's constant part and dependences.
    x0 : (nx,) array
        The state.
    f_h : float
        The human force [N].
    f, b : (n,), (m,) array
        Written in place.
    """
    nx = x0.shape[0]
    for i in range(Fx.shape[0]):
        s = Ff[i] * f_h
        for j in range(nx):
            s += Fx[i, j] * x0[j]
        f[i] = s
    for i in range(Bx.shape[0]):
        s = b0[i] + Bf[i] * f_h
        for j in range(nx):
            s += Bx[i, j] * x0[j]
        b[i] = s
