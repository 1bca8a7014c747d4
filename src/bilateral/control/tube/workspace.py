"""One tube QP ready to solve, and the build that makes it in segments (for :mod:`bilateral.control.swap`).

A :class:`TubeProblem` is what a step of :class:`~bilateral.control.tube.mpc.AdaptiveTubeMPC`
solves: the rows of (3.46)-(3.56) for one parameter set, the cost (3.45) for one LMS estimate, and a
solver workspace set up for both. It is never changed once built (its solver keeps only its warm
start). :meth:`TubeBuilder.build` makes a new one as a generator that yields between its segments
(rows, cost, scaling and solver set-up, a first solve), each a few hundred microseconds, so that a
worker thread can make it between the controller's steps; rows or cost that did not change are
taken from the problem in use.

Scaling. The QP is solved in the variables ``D^-1 xi``, ``D`` from the Hessian's diagonal of the
first cost (fixed for the controller's life: a new cost keeps it), with every row scaled to unit
largest entry; ``Q`` of (3.59) spans 1e-5 to 1e11.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bilateral.control.qp import QPBackend, QPSolution, QPStructure, make_backend
from bilateral.control.swap import Build, run_to_end
from bilateral.control.tube.design import TubeDesign
from bilateral.control.tube.kernels import qp_vectors
from bilateral.control.tube.problem import TubeCost, TubeGeometry, TubeRows, constraint_rows_stages, cost_stages
from bilateral.learning.box import ParameterBox
from bilateral.models.uncertain import UncertainAffineModel

__all__ = ["TubeBuilder", "TubeProblem"]


@dataclass(frozen=True, eq=False)
class TubeProblem:
    """A tube QP for the parameter set ``box`` and the estimate ``theta_hat``, its solver set up.

    Attributes
    ----------
    id : int
        Which problem of the controller's run this is (0: the one built at ``reset``).
    box : ParameterBox
        The set the rows were built for (``theta_bar`` its centre, ``eta`` its normalised widths).
    theta_hat : (2,) array
        The LMS estimate the cost was built for.
    rows : TubeRows
        The constraints (unscaled).
    cost : TubeCost
        The cost (unscaled).
    backend : QPBackend
        The solver, set up with the scaled problem (its state: the warm start).
    D : (n,) array
        Variable scaling, ``xi = D * xi_scaled``.
    cost_scale : float
        Scale of the cost in the scaled variables.
    row_scale : (m,) array
        Per-row scaling of the constraints.
    lower, upper : tuple of float
        ``box``'s bounds as plain numbers (derived; what each step compares with the learner's set).
    eta : float
        ``box``'s largest normalised side (derived).
    scaled : tuple of arrays
        ``f = Fx x0 + Ff f_h`` and ``b = b0 + Bx x0 + Bf f_h`` of the scaled QP: ``(Fx, Ff, b0, Bx, Bf)``
        (derived, C-contiguous).
    work : tuple of arrays
        The buffers ``(f (n,), b (m,))`` each solve writes its vectors into
        (:func:`~bilateral.control.tube.kernels.qp_vectors`).
    """

    id: int
    box: ParameterBox
    theta_hat: np.ndarray
    rows: TubeRows
    cost: TubeCost
    backend: QPBackend
    D: np.ndarray
    cost_scale: float
    row_scale: np.ndarray
    lower: tuple[float, ...] = field(init=False, repr=False)
    upper: tuple[float, ...] = field(init=False, repr=False)
    eta: float = field(init=False, repr=False)
    scaled: tuple[np.ndarray, ...] = field(init=False, repr=False)
    work: tuple[np.ndarray, np.ndarray] = field(init=False, repr=False)

    def __post_init__(self) -> None:
        put = object.__setattr__  # derived once, read by every step
        put(self, "lower", tuple(self.box.lower.tolist()))
        put(self, "upper", tuple(self.box.upper.tolist()))
        put(self, "eta", self.box.eta)
        Dc, r, c, rs = self.D * self.cost_scale, self.rows, self.cost, self.row_scale
        scaled = (Dc[:, None] * c.Fx, Dc * c.Ff, rs * r.b0, rs[:, None] * r.Bx, rs * r.Bf)
        put(self, "scaled", tuple(np.ascontiguousarray(a, dtype=float) for a in scaled))
        put(self, "work", (np.empty(self.D.size), np.empty(self.row_scale.size)))

    def vectors(self, x0: np.ndarray, f_h: float) -> tuple[np.ndarray, np.ndarray]:
        """Unscaled ``f (n,)`` and ``b (m,)`` at the state ``x0 (4,)`` and human force ``f_h`` [N]."""
        return self.cost.Fx @ x0 + self.cost.Ff * f_h, self.rows.rhs(x0, f_h)

    def solve(self, x0: np.ndarray, f_h: float) -> tuple[QPSolution, np.ndarray]:
        """Solve at ``(x0 (4,), f_h)``: the solver's result and the unscaled ``xi (n,)``."""
        (Fx, Ff, b0, Bx, Bf), (f, b) = self.scaled, self.work
        qp_vectors(Fx, Ff, b0, Bx, Bf, x0, f_h, f, b)
        sol = self.backend.solve(f, b)
        return sol, self.D * sol.x

    @property
    def structure(self) -> QPStructure:
        """The unscaled QP (for references and checks)."""
        return QPStructure(self.cost.H, self.rows.A, self.rows.lb, self.rows.ub)

    def tube(self, x0: np.ndarray, f_h: float, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """The tube a solution ``xi`` promises from ``(x0, f_h)``.

        Parameters
        ----------
        x0 : (4,) array
            Robot state ``[x_l, xd_l, x_f, xd_f]`` [m, m/s, m, m/s] at the start of the horizon.
        f_h : float
            Measured human force [N], held over the horizon.
        xi : (n,) array
            A solution ``[V (2N), W (N), v_N (2), s_bar (1)]`` of the QP, ``n = 3 N + 3``.

        Returns
        -------
        x_bar : (N+1, 4) array
            Nominal states (3.48), predicted with ``theta_bar``.
        s : (N+1,) array
            Tube sizes (3.49), ``s_0 = 0`` and ``s_{k+1} = rho s_k + w_k``.
        x_eq : (4,) array
            The terminal equilibrium of the terminal law ``u = K x + v_N``.
        s_bar : float
            The terminal tube size.
        """
        r = self.rows
        N = r.Phi.shape[0] - 1
        x_bar = r.Phi @ x0 + r.Gam @ xi + r.Psi * f_h
        w = xi[2 * N : 3 * N]
        s = np.zeros(N + 1)
        for k in range(N):
            s[k + 1] = r.rho * s[k] + w[k]
        x_eq = r.Xv @ xi[3 * N : 3 * N + 2] + r.Xf * f_h
        return x_bar, s, x_eq, float(xi[3 * N + 2])


class TubeBuilder:
    """Makes :class:`TubeProblem` s for one controller: its model, design, horizon, weights and solver.

    Parameters
    ----------
    model : UncertainAffineModel
        The model (3.4)-(3.9).
    design : TubeDesign
        The offline design.
    N : int
        Horizon.
    Q, R, P : (3, 3), (2, 2), (3, 3) array
        Weights of (3.45) (checked by the controller).
    regularisation : float
        Relative weight on ``W, v_N, s_bar`` (:func:`~bilateral.control.tube.problem.cost_matrices`).
    terminal_cost : bool
        Add the terminal law's cost after the horizon.
    solver : str
        QP backend name.
    theta_hat0 : (2,) array
        The estimate of the first cost, which fixes the variable scaling.
    """

    def __init__(
        self,
        model: UncertainAffineModel,
        design: TubeDesign,
        N: int,
        Q: np.ndarray,
        R: np.ndarray,
        P: np.ndarray,
        regularisation: float,
        terminal_cost: bool,
        solver: str,
        theta_hat0: np.ndarray,
    ) -> None:
        self.model, self.design, self.N = model, design, N
        self.Q, self.R, self.P = Q, R, P
        self.regularisation, self.terminal_cost, self.solver = regularisation, terminal_cost, solver
        self.geometry = TubeGeometry.build(model, design)
        H = self.cost(theta_hat0).H
        self.D = 1.0 / np.sqrt(np.maximum(np.diag(H), 1e-300))
        self.cost_scale = 1.0 / float(np.max(np.diag(H) * self.D * self.D))

    def rows(self, box: ParameterBox) -> TubeRows:
        """The rows for the set ``box``."""
        return run_to_end(self.rows_stages(box))

    def rows_stages(self, box: ParameterBox) -> Build[TubeRows]:
        """:meth:`rows` for the set ``box`` in segments
        (:func:`~bilateral.control.tube.problem.constraint_rows_stages`).

        Parameters
        ----------
        box : ParameterBox
            The parameter set.
        """
        return constraint_rows_stages(self.model, self.design, self.geometry, self.N, box.center, box.widths)

    def cost(self, theta_hat: np.ndarray) -> TubeCost:
        """The cost for the estimate ``theta_hat (2,)``."""
        return run_to_end(self.cost_stages(theta_hat))

    def cost_stages(self, theta_hat: np.ndarray) -> Build[TubeCost]:
        """:meth:`cost` for the estimate ``theta_hat`` in segments
        (:func:`~bilateral.control.tube.problem.cost_stages`).

        Parameters
        ----------
        theta_hat : (2,) array
            The LMS estimate.
        """
        return cost_stages(
            self.model,
            self.design.K,
            self.N,
            self.Q,
            self.R,
            self.P,
            theta_hat,
            self.regularisation,
            self.terminal_cost,
        )

    def backend(self) -> QPBackend:
        """A fresh solver (a tight primal tolerance: the scaled rows have unit norm, and the solution is
        compared with an unscaled reference to 1e-6)."""
        return make_backend(self.solver, **({"primal_tol": 1e-10} if self.solver == "daqp" else {}))

    def build(
        self,
        pid: int,
        box: ParameterBox,
        theta_hat: np.ndarray,
        base: TubeProblem | None = None,
        prime: tuple[np.ndarray, float] | None = None,
        dual_start: np.ndarray | None = None,
    ) -> Build[TubeProblem]:
        """Make the problem for ``box`` and ``theta_hat``, yielding between segments.

        Parameters
        ----------
        pid : int
            Its id.
        box : ParameterBox
            The parameter set of its rows.
        theta_hat : (2,) array
            The estimate of its cost.
        base : TubeProblem, optional
            The problem in use: its rows or cost are kept where ``box`` or ``theta_hat`` equal its own.
        prime : ((4,) array, float), optional
            A state and human force to solve the new problem at once, so that its first solve in a
            step starts from a nearby active set.
        dual_start : array, optional
            The multipliers its solver starts from (:meth:`assemble`): those of the problem in use
            when the build was asked for.
        """
        same_box = base is not None and box.same(base.box)
        rows = base.rows if same_box and base is not None else (yield from self.rows_stages(box))
        yield
        same_cost = base is not None and np.array_equal(theta_hat, base.theta_hat)
        cost = base.cost if same_cost and base is not None else (yield from self.cost_stages(theta_hat))
        yield
        scaled = self._scaled(rows, cost)
        yield
        problem = self.assemble(pid, box, theta_hat, rows, cost, dual_start, scaled)
        if prime is not None:
            yield
            problem.solve(*prime)
        return problem

    def assemble(
        self,
        pid: int,
        box: ParameterBox,
        theta_hat: np.ndarray,
        rows: TubeRows,
        cost: TubeCost,
        dual_start: np.ndarray | None = None,
        scaled: tuple[QPStructure, np.ndarray] | None = None,
    ) -> TubeProblem:
        """Scale ``rows`` and ``cost`` (unless ``scaled`` holds them so already) and set up a solver for
        them, its first solve started from the active set of ``dual_start`` (the multipliers of the
        problem in use: its rows have the same shape, and a new set or estimate moves the solution a
        little).

        Parameters
        ----------
        pid : int
            The problem's id.
        box : ParameterBox
            The set of ``rows``.
        theta_hat : (2,) array
            The estimate of ``cost``.
        rows : TubeRows
            The constraints.
        cost : TubeCost
            The cost.
        dual_start : (n + m,) array, optional
            Multipliers of a solve of a problem with rows of the same shape.
        scaled : (QPStructure, (m,) array), optional
            :meth:`_scaled` of ``rows`` and ``cost``, made earlier (a build's segment of its own).
        """
        structure, row_scale = self._scaled(rows, cost) if scaled is None else scaled
        backend = self.backend()
        backend.setup(structure, dual_start)
        return TubeProblem(
            pid, box, np.array(theta_hat, dtype=float), rows, cost, backend, self.D, self.cost_scale, row_scale
        )

    def _scaled(self, rows: TubeRows, cost: TubeCost) -> tuple[QPStructure, np.ndarray]:
        """The QP in the scaled variables, every row to unit largest entry, and the rows' factors."""
        D, cs = self.D, self.cost_scale
        As = rows.A * D
        row_scale = 1.0 / np.maximum(np.max(np.abs(As), axis=1), 1e-300)
        As = As * row_scale[:, None]
        Hs = (D[:, None] * cost.H * D[None, :]) * cs
        return QPStructure(0.5 * (Hs + Hs.T), As, rows.lb / D, rows.ub / D), row_scale
