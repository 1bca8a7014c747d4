"""The tube QP of (3.45)-(3.56) as pure functions of the model, the design and the learned sets.

Decision variables ``xi = [V (2N), W (N), v_N (2), s_bar (1)]``. The nominal trajectory
``x_bar_k = Phi_k x_0 + Gamma_k xi + Psi_k f_h`` (3.48) uses ``theta_bar``, the centre of
the parameter set ``theta_bar + diag(eta . scale) B`` that the QP is built for (``eta``:
one normalised width per parameter); ``s_0 = 0``, ``s_{k+1} = rho s_k + w_k`` (3.49).

Rows, all of the form ``A xi <= b0 + Bx x_0 + Bf f_h``:

* growth, the linear form of (B.18) for ``k = 0..N-1``:
  ``G(eta) x_bar_k + L_B(eta) s_k - w_k <= -d_bar``, with ``G(eta)`` the vectors
  ``sum_p eta_p scale_p nu_r,p H_P,i A_p`` over every facet ``i`` and vertex ``nu_r`` of ``B``
  (reduced to the vertices of their hull) and ``L_B(eta)`` (B.12) their largest value on ``P_0``;
* tightened constraints (3.53) for ``k = 0..N-1``: ``H_cl x_bar_k + H_U v_k + c s_k <= 1``
  (a row of ``k = 0`` that no variable enters is left out: nothing can change it);
* terminal set (3.55), robust and an inequality (after Koehler et al. 2020): with the
  forced equilibrium ``x_eq = (I - A_cl)^-1 (B v_N + E f_h)`` of the terminal law
  ``u = K x + v_N``,

      H_P (x_bar_N - x_eq) + s_N <= s_bar                  (the last section inside x_eq + s_bar P_0)
      G(eta) x_eq - (1 - rho - L_B(eta)) s_bar <= -d_bar   (x_eq + s_bar P_0 robustly invariant)
      H_cl x_eq + H_U v_N + c s_bar <= 1                   (and admissible under the terminal law)

The recursive-feasibility argument that these rows make hold is in ``docs/ch3.md``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from bilateral.control.swap import Build, run_to_end
from bilateral.control.tube.design import TubeDesign
from bilateral.control.tube.kernels import assemble_cost, assemble_rows, propagate
from bilateral.models.uncertain import UncertainAffineModel
from bilateral.sets.polytope import hypercube_vertices, support_points

__all__ = [
    "TubeCost",
    "TubeGeometry",
    "TubeRows",
    "constraint_rows",
    "constraint_rows_stages",
    "cost_matrices",
    "cost_stages",
]


@dataclass(frozen=True)
class TubeGeometry:
    """Constant pieces of the growth bound (:meth:`build` makes them from the model and the design).

    Attributes
    ----------
    HA : (p, n_f, n) array
        ``H_P A_p`` for each parameter.
    nu : (2^p, p) array
        The vertices of the unit hypercube ``B``.
    scale : (p,) array
        Normalisation of the parameters.
    lipschitz_rows : (k, p) array
        The matrix whose largest row product with ``eta`` is ``L_B(eta)``.
    """

    HA: np.ndarray
    nu: np.ndarray
    scale: np.ndarray
    lipschitz_rows: np.ndarray

    @classmethod
    def build(cls, model: UncertainAffineModel, design: TubeDesign) -> TubeGeometry:
        """The geometry of the tube of ``design`` for the parameter directions ``A_p`` of ``model``."""
        HA = np.einsum("fi,pij->pfj", design.P0.H, model.A_theta)
        nu = hypercube_vertices(model.n_theta)
        # (H_P,i A_p V_j) scale_p nu_r,p for every facet i, vertex r of B, vertex j of P_0
        HAV = np.einsum("pfj,vj->pfv", HA, design.P0_vertices)
        rows = np.einsum("pfv,rp,p->rfvp", HAV, nu, design.scale).reshape(-1, model.n_theta)
        return cls(HA, nu, np.asarray(design.scale, float), rows)

    def growth(self, eta: np.ndarray) -> tuple[np.ndarray, float]:
        """``G(eta) (n_g, n)`` and ``L_B(eta)`` for normalised widths ``eta (p,)``."""
        weights = self.nu * (np.asarray(eta) * self.scale)  # (r, p)
        G = np.einsum("rp,pfj->rfj", weights, self.HA).reshape(-1, self.HA.shape[2])
        return support_points(G), float(max(0.0, np.max(self.lipschitz_rows @ eta)))


@dataclass(frozen=True)
class TubeRows:
    """``A xi <= b0 + Bx x_0 + Bf f_h`` with simple bounds ``lb <= xi <= ub``, built for one parameter set.

    ``rho`` (B.10) and ``L_B`` (B.12) are those of the set; ``margin = 1 - rho - L_B`` must be
    positive for a terminal tube to exist. ``G`` holds the growth rows, ``Phi, Gam, Psi`` the
    nominal propagation and ``Xv, Xf`` the forced equilibrium ``x_eq = Xv v_N + Xf f_h``.

    Attributes
    ----------
    A, Bx, Bf, b0 : (m, n), (m, nx), (m,), (m,) array
        The rows.
    lb, ub : (n,) array
        Simple bounds (``W >= 0``, ``s_bar >= 0``).
    rho, L_B, margin : float
        Contraction, Lipschitz constant and terminal margin of the set.
    G : (n_g, nx) array
        Growth rows.
    Phi, Gam, Psi : (N+1, nx, nx), (N+1, nx, n), (N+1, nx) array
        Nominal propagation (3.48).
    Xv, Xf : (nx, 2), (nx,) array
        Forced equilibrium of the terminal law.
    """

    A: np.ndarray
    Bx: np.ndarray
    Bf: np.ndarray
    b0: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    rho: float
    L_B: float
    margin: float
    G: np.ndarray
    Phi: np.ndarray
    Gam: np.ndarray
    Psi: np.ndarray
    Xv: np.ndarray
    Xf: np.ndarray

    def rhs(self, x0: np.ndarray, f_h: float) -> np.ndarray:
        """``b0 + Bx x0 + Bf f_h`` ``(m,)`` for the state ``x0 (nx,)`` and human force ``f_h`` [N]."""
        return self.b0 + self.Bx @ x0 + self.Bf * f_h


def constraint_rows(
    model: UncertainAffineModel,
    design: TubeDesign,
    geometry: TubeGeometry,
    N: int,
    theta_bar: np.ndarray,
    eta: np.ndarray,
) -> TubeRows:
    """Every row of the tube QP for the parameter set ``theta_bar + diag(eta . scale) B`` (vectorised).

    Parameters
    ----------
    model : UncertainAffineModel
        The model (3.4)-(3.9).
    design : TubeDesign
        The offline design.
    geometry : TubeGeometry
        Its growth geometry.
    N : int
        Horizon.
    theta_bar : (p,) array
        Centre of the parameter set.
    eta : (p,) array
        Normalised widths of the parameter set.
    """
    return run_to_end(constraint_rows_stages(model, design, geometry, N, theta_bar, eta))


def constraint_rows_stages(
    model: UncertainAffineModel,
    design: TubeDesign,
    geometry: TubeGeometry,
    N: int,
    theta_bar: np.ndarray,
    eta: np.ndarray,
) -> Build[TubeRows]:
    """:func:`constraint_rows` as a build (:data:`~bilateral.control.swap.Build`): it yields after the
    growth vectors' hull and after the predictions, so that a worker runs it in short segments.

    Parameters
    ----------
    model, design, geometry, N, theta_bar, eta
        As for :func:`constraint_rows`.
    """
    n, nx = 3 * N + 3, model.n_x
    iW, ivN, isb = 2 * N, 3 * N, 3 * N + 2
    K = design.K
    rho = design.rho(model, theta_bar)
    G, L_B = geometry.growth(eta)
    yield
    margin = 1.0 - rho - L_B
    A_cl = model.A(theta_bar) + model.B @ K
    Phi, Gam, Psi = propagate(A_cl, model.B, model.E, N, n)
    H_cl = design.H_X + design.H_U @ K
    Minv = np.linalg.inv(np.eye(nx) - A_cl)
    Xv, Xf = Minv @ model.B, Minv @ model.E
    XvA = np.zeros((nx, n))
    XvA[:, ivN : ivN + 2] = Xv  # x_eq = XvA xi + Xf f_h
    yield
    keep0 = np.any(design.H_U != 0, axis=1)  # a row of k = 0 without the input holds no variable
    A, Bx, Bf, b0 = assemble_rows(
        Phi,
        Gam,
        Psi,
        rho,
        np.ascontiguousarray(G),
        L_B,
        H_cl,
        np.ascontiguousarray(design.H_U),
        design.c,
        design.P0.H,
        XvA,
        Xf,
        design.d_bar,
        margin,
        N,
        keep0,
    )
    lb = np.full(n, -np.inf)
    lb[iW : iW + N] = 0.0
    lb[isb] = 0.0
    return TubeRows(A, Bx, Bf, b0, lb, np.full(n, np.inf), rho, L_B, margin, G, Phi, Gam, Psi, Xv, Xf)


@dataclass(frozen=True)
class TubeCost:
    """``1/2 xi' H xi + (Fx x_0 + Ff f_h)' xi`` of (3.45) for one LMS estimate ``theta_hat``.

    Attributes
    ----------
    H : (n, n) array
        Hessian.
    Fx : (n, nx) array
        Linear term per unit of initial state.
    Ff : (n,) array
        Linear term per unit of human force.
    """

    H: np.ndarray
    Fx: np.ndarray
    Ff: np.ndarray


def cost_matrices(
    model: UncertainAffineModel,
    K: np.ndarray,
    N: int,
    Q: np.ndarray,
    R: np.ndarray,
    P: np.ndarray,
    theta_hat: np.ndarray,
    regularisation: float,
    tail: bool = True,
) -> TubeCost:
    """The cost (3.45) on ``z_hat = [x_l - x_f, xd_l - xd_f, -f_l + f_e]`` (3.51)-(3.52) predicted with
    ``theta_hat`` (3.47), ``P`` on ``z_hat_N``; tiny weights on ``W, v_N, s_bar`` (``regularisation``
    times the Hessian's scale) keep it definite and select the smallest tube.

    With ``tail``, the terminal cost also holds what the terminal law ``u = K x + v_N`` costs after
    the horizon (for the estimated model): the deviation ``delta = x_hat_N - x_hat_eq`` from its
    forced equilibrium decays as ``A_cl delta`` and costs ``delta' P_x delta``, with ``P_x`` the
    solution of ``A_cl' P_x A_cl - P_x + M' Q M + K' R K = 0``, ``M = C_z + F_z K``; and the equilibrium
    itself is charged one stage, ``z_eq' Q z_eq``. This is what makes short horizons regulate: without
    it a horizon of 1 sees no consequence of its input beyond one step.

    Parameters
    ----------
    model : UncertainAffineModel
        The model (3.4)-(3.9).
    K : (2, 4) array
        Pre-stabilising feedback.
    N : int
        Horizon.
    Q, R, P : (3, 3), (2, 2), (3, 3) array
        Stage weights on ``z_hat`` and ``u``, terminal weight on ``z_hat_N``.
    theta_hat : (p,) array
        The LMS estimate.
    regularisation : float
        Relative weight on ``W, v_N, s_bar``.
    tail : bool
        Add the terminal law's cost after the horizon.
    """
    return run_to_end(cost_stages(model, K, N, Q, R, P, theta_hat, regularisation, tail))


def cost_stages(
    model: UncertainAffineModel,
    K: np.ndarray,
    N: int,
    Q: np.ndarray,
    R: np.ndarray,
    P: np.ndarray,
    theta_hat: np.ndarray,
    regularisation: float,
    tail: bool = True,
) -> Build[TubeCost]:
    """:func:`cost_matrices` as a build (:data:`~bilateral.control.swap.Build`): it yields after the
    stage costs and after the terminal law's cost.

    Parameters
    ----------
    model, K, N, Q, R, P, theta_hat, regularisation, tail
        As for :func:`cost_matrices`.
    """
    n = 3 * N + 3
    th = theta_hat
    Phh, Gah, Psh = propagate(model.A(th) + model.B @ K, model.B, model.E, N, n)
    Gz = np.array([[1.0, 0, -1.0, 0], [0, 1.0, 0, -1.0], [0, 0, -(model.k_e0 + th[0]), -(model.b_e0 + th[1])]])
    Fz = np.array([[0.0, 0.0], [0.0, 0.0], [-1.0, 0.0]])
    H, Fx, Ff = assemble_cost(
        Phh,
        Gah,
        Psh,
        np.ascontiguousarray(K),
        Gz,
        Fz,
        np.ascontiguousarray(Q),
        np.ascontiguousarray(R),
        np.ascontiguousarray(P),
        N,
    )
    yield
    if tail:
        H_t, Fx_t, Ff_t = _tail_cost(model, K, N, Q, R, th, Gz, Fz, Phh, Gah, Psh)
        yield
        H, Fx, Ff = H + H_t, Fx + Fx_t, Ff + Ff_t
    reg = np.zeros(n)
    scale = max(1.0, float(np.max(np.diag(H))))
    reg[2 * N :] = regularisation * scale
    H = H + np.diag(reg) + 1e-12 * scale * np.eye(n)
    return TubeCost(0.5 * (H + H.T), Fx, Ff)


def _tail_cost(
    model: UncertainAffineModel,
    K: np.ndarray,
    N: int,
    Q: np.ndarray,
    R: np.ndarray,
    th: np.ndarray,
    Gz: np.ndarray,
    Fz: np.ndarray,
    Phh: np.ndarray,
    Gah: np.ndarray,
    Psh: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Hessian, ``Fx`` and ``Ff`` of the terminal law's cost after the horizon (see :func:`cost_matrices`)."""
    n, nx = Gah.shape[2], model.n_x
    ivN = 3 * N
    A_cl = model.A(th) + model.B @ K
    M = Gz + Fz @ K
    W = M.T @ Q @ M + K.T @ R @ K
    # A_cl' P A_cl - P + W = 0 as one linear system in vec(P) (16 unknowns)
    P_x = np.linalg.solve(np.eye(nx * nx) - np.kron(A_cl.T, A_cl.T), W.reshape(-1)).reshape(nx, nx)
    P_x = 0.5 * (P_x + P_x.T)
    Minv = np.linalg.inv(np.eye(nx) - A_cl)
    XvA = np.zeros((nx, n))
    XvA[:, ivN : ivN + 2] = Minv @ model.B  # x_hat_eq = XvA xi + Xf f_h
    Xf = Minv @ model.E
    Dxi, Df = Gah[N] - XvA, Psh[N] - Xf  # delta = Phh_N x0 + Dxi xi + Df f_h
    Ev = np.zeros((2, n))
    Ev[:, ivN : ivN + 2] = np.eye(2)
    Zxi, Zf = M @ XvA + Fz @ Ev, M @ Xf  # z_eq = Zxi xi + Zf f_h
    H = 2.0 * (Dxi.T @ P_x @ Dxi + Zxi.T @ Q @ Zxi)
    Fx = 2.0 * Dxi.T @ P_x @ Phh[N]
    Ff = 2.0 * (Dxi.T @ P_x @ Df + Zxi.T @ Q @ Zf)
    return H, Fx, Ff
