"""The QP solver layer shared by the controllers.

Every controller condenses its optimisation problem once into::

    minimise    1/2 v' H v + f' v
    subject to  lb <= v <= ub              (simple bounds, fixed at set-up)
                A v <= b                    (general rows)

and afterwards changes only ``f`` and ``b`` (and, when the weights change,
``H``). A backend is set up once and then updated with vectors, warm-started,
in the style of OSQP's ``setup``/``update`` interface.

Backends: DAQP (default; a dual active-set method that is exact for these small
dense problems) and OSQP (operator splitting, second backend). Both return an
immutable :class:`QPSolution`; a failure never raises inside ``solve``.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from bilateral.errors import InfeasibleError, InputError

__all__ = [
    "BACKENDS",
    "STATUS_FAILED",
    "STATUS_INFEASIBLE",
    "STATUS_OPTIMAL",
    "DaqpBackend",
    "OsqpBackend",
    "QPBackend",
    "QPSolution",
    "QPStructure",
    "make_backend",
    "solve_reference",
]

_INF = 1e30  # DAQP's representation of an absent bound

STATUS_OPTIMAL = "optimal"
STATUS_INFEASIBLE = "infeasible"
STATUS_FAILED = "failed"


@dataclass(frozen=True, slots=True)
class QPSolution:
    """Result of one solve.

    Attributes
    ----------
    x : (n,) array
        Primal solution (meaningful only when ``ok``).
    ok : bool
        True when the backend reports an optimal solution.
    status : str
        ``"optimal"``, ``"infeasible"`` or ``"failed"``.
    raw_status : int
        The backend's own exit code.
    iterations : int
        Backend iterations.
    solve_time : float
        Wall time of update + solve [s], measured around the backend call.
    active_bounds : int
        Number of simple bounds active at the solution.
    retried : bool
        The backend solved it a second time after its first attempt failed without a verdict
        (:class:`DaqpBackend`: cycling); the other fields are those of the second attempt.
    """

    x: np.ndarray
    ok: bool
    status: str
    raw_status: int
    iterations: int
    solve_time: float
    active_bounds: int
    retried: bool = False


@dataclass(frozen=True)
class QPStructure:
    """The fixed part of a condensed QP.

    Attributes
    ----------
    H : (n, n) array
        Hessian, symmetric positive definite (semi-definite for OSQP).
    A : (m, n) array
        General constraint rows.
    lb, ub : (n,) array
        Simple bounds on ``v`` (``+-inf`` where absent).
    n_eq : int
        The first ``n_eq`` rows of ``A`` are equalities ``A_i v = b_i``; the others are
        inequalities ``A_i v <= b_i``.
    """

    H: np.ndarray
    A: np.ndarray
    lb: np.ndarray
    ub: np.ndarray
    n_eq: int = 0

    def __post_init__(self) -> None:
        n = self.H.shape[0]
        if self.H.shape != (n, n):
            raise InputError("H", f"must be square, got {self.H.shape}")
        if self.A.ndim != 2 or self.A.shape[1] != n:
            raise InputError("A", f"must have {n} columns, got shape {self.A.shape}")
        if self.lb.shape != (n,) or self.ub.shape != (n,):
            raise InputError("lb/ub", f"must have shape ({n},)")
        if np.any(self.lb > self.ub):
            raise InputError("lb/ub", "a lower bound exceeds its upper bound")
        if not 0 <= self.n_eq <= self.A.shape[0]:
            raise InputError("n_eq", f"must lie in [0, {self.A.shape[0]}], got {self.n_eq}")

    @property
    def n(self) -> int:
        """Number of variables."""
        return self.H.shape[0]

    @property
    def m(self) -> int:
        """Number of general rows."""
        return self.A.shape[0]


class QPBackend(Protocol):
    """What a controller needs from a solver."""

    name: str

    def setup(self, structure: QPStructure, dual_start: np.ndarray | None = None) -> None:
        """Allocate the workspace for this structure (called at construction and on weight changes);
        ``dual_start`` (the :attr:`dual` of a solve of a problem with the same rows) starts the first
        solve from that active set, where the backend can."""
        ...

    @property
    def dual(self) -> np.ndarray | None:
        """The multipliers of the last solve (``None`` before one, or where the backend has none)."""
        ...

    def solve(self, f: np.ndarray, b: np.ndarray) -> QPSolution:
        """Write the linear term ``f (n,)`` and right-hand side ``b (m,)``, then solve."""
        ...

    def update_hessian(self, H: np.ndarray) -> None:
        """Replace ``H`` (same shape), keeping the constraints."""
        ...


class DaqpBackend:
    """DAQP through its reusable ``daqp.Model`` workspace (no allocation per solve).

    Parameters
    ----------
    primal_tol : float
        DAQP's primal feasibility tolerance.
    iter_limit : int
        Its iteration cap.
    retry_sing_tol : float or None
        The singularity tolerance of the second try after cycling (below; ``None``: no second try).

    Notes
    -----
    A solve that ends in DAQP's cycling exit (-2) is tried once more from where it stopped, with the
    singularity tolerance lowered to ``retry_sing_tol``. On degenerate
    problems (several constraints nearly dependent on the active ones) the default tolerance can take
    a constraint that may be added for a dependent one, and the active-set iteration then returns to
    a working set it has seen; with the tighter tolerance it goes on to the optimum. The result says
    so (``QPSolution.retried``); a problem that is infeasible or stops at the iteration cap is not
    tried again.
    """

    name = "daqp"
    CYCLING = -2
    """DAQP's exit flag for cycling."""

    def __init__(self, primal_tol: float = 1e-9, iter_limit: int = 1000, retry_sing_tol: float | None = 1e-12) -> None:
        import daqp

        self._daqp = daqp
        self._settings = {"primal_tol": primal_tol, "iter_limit": iter_limit}
        self._retry_sing_tol = retry_sing_tol
        self._model: Any = None
        self._bu = np.zeros(0)
        self._n = 0

    def setup(self, structure: QPStructure, dual_start: np.ndarray | None = None) -> None:
        """Build the DAQP model of ``structure``, its active set from ``dual_start`` if given (see
        :meth:`QPBackend.setup`)."""
        n, m = structure.n, structure.m
        self._n = n
        self._lb = structure.lb
        self._ub = structure.ub
        self._bu = np.concatenate([np.minimum(structure.ub, _INF), np.full(m, _INF)])
        self._bl = np.concatenate([np.maximum(structure.lb, -_INF), np.full(m, -_INF)])
        self._n_eq = structure.n_eq
        sense = np.zeros(n + m, dtype=np.int32)
        sense[n : n + structure.n_eq] = 5  # equality rows
        if structure.n_eq:
            self._bu[n : n + structure.n_eq] = 0.0
            self._bl[n : n + structure.n_eq] = 0.0
        # multipliers of a problem with other dimensions say nothing of this one's active set
        warm = None if dual_start is None or dual_start.shape != (n + m,) else np.array(dual_start, dtype=float)
        model = self._daqp.Model()
        flag = model.setup(
            np.ascontiguousarray(structure.H),
            np.zeros(n),
            np.ascontiguousarray(structure.A),
            self._bu.copy(),
            self._bl.copy(),
            sense,
            **({} if warm is None else {"dual_start": warm}),
        )
        flag = flag[0] if isinstance(flag, tuple) else flag
        if flag < 0:
            raise InputError("H", f"DAQP set-up failed (exit flag {flag}); is H positive definite?")
        for key, value in self._settings.items():
            model.settings = {key: value}
        self._sing_tol = model.settings["sing_tol"]
        self._model = model
        self._dual: np.ndarray | None = None

    @property
    def dual(self) -> np.ndarray | None:
        """The multipliers ``(n + m,)`` of the last solve (simple bounds first), or ``None``."""
        return self._dual

    def update_hessian(self, H: np.ndarray) -> None:
        """Write the new Hessian ``H (n, n)`` into the model."""
        self._model.update(H=np.ascontiguousarray(H))

    def solve(self, f: np.ndarray, b: np.ndarray) -> QPSolution:
        """Solve with the linear term ``f (n,)`` and right-hand side ``b (m,)``, warm-started."""
        t0 = time.perf_counter()
        if b.size:
            bu = self._bu
            bu[self._n :] = b
            if self._n_eq:
                bl = self._bl
                bl[self._n : self._n + self._n_eq] = b[: self._n_eq]
                self._model.update(f=f, bupper=bu, blower=bl)
            else:
                self._model.update(f=f, bupper=bu)
        else:  # only simple bounds: the right-hand side never changes
            self._model.update(f=f)
        x, _, flag, info = self._model.solve()
        retried = flag == self.CYCLING and self._retry_sing_tol is not None
        if retried:
            x, flag, info = self._solve_again()
        dt = time.perf_counter() - t0
        ok = flag > 0
        status = STATUS_OPTIMAL if ok else (STATUS_INFEASIBLE if flag == -1 else STATUS_FAILED)
        # active simple bounds: the bound multipliers that are non-zero
        if ok:
            self._dual = info["lam"]  # (a new array per solve: never written afterwards)
        n_active = int(np.count_nonzero(info["lam"][: self._n])) if ok else 0
        return QPSolution(x, ok, status, int(flag), info["iterations"], dt, n_active, retried)

    def _solve_again(self) -> tuple[np.ndarray, int, dict]:
        """The second try after cycling: from the working set where it stopped, with the lower
        singularity tolerance (restored afterwards)."""
        model = self._model
        model.settings = {"sing_tol": self._retry_sing_tol}
        try:
            x, _, flag, info = model.solve()
        finally:
            model.settings = {"sing_tol": self._sing_tol}
        return x, flag, info


class OsqpBackend:
    """OSQP with warm starting and solution polishing.

    OSQP is a first-order method: at its default tolerances its solutions of these
    problems can be off by more than 1e-4, hence the tighter defaults here.

    Parameters
    ----------
    eps_abs, eps_rel : float
        OSQP's absolute and relative tolerances.
    max_iter : int
        OSQP's iteration cap.
    """

    name = "osqp"

    def __init__(self, eps_abs: float = 1e-8, eps_rel: float = 1e-8, max_iter: int = 20000) -> None:
        import osqp

        self._osqp = osqp
        self._settings = dict(
            eps_abs=eps_abs,
            eps_rel=eps_rel,
            max_iter=max_iter,
            polishing=True,
            warm_starting=True,
            verbose=False,
        )

    def setup(self, structure: QPStructure, dual_start: np.ndarray | None = None) -> None:
        """Build the OSQP workspace of ``structure`` (bounds as identity rows on top of ``A``); OSQP warm
        starts each solve from the last one, and ``dual_start`` is not used."""
        import scipy.sparse as sp

        n, m = structure.n, structure.m
        self._n = n
        self._lb = structure.lb
        self._ub = structure.ub
        A = sp.vstack([sp.eye(n, format="csc"), sp.csc_matrix(structure.A)], format="csc")
        self._l = np.concatenate([np.maximum(structure.lb, -np.inf), np.full(m, -np.inf)])
        self._u = np.concatenate([structure.ub, np.full(m, np.inf)])
        self._n_eq = structure.n_eq
        self._l[n : n + structure.n_eq] = 0.0
        self._u[n : n + structure.n_eq] = 0.0
        model = self._osqp.OSQP()
        model.setup(
            sp.triu(sp.csc_matrix(structure.H), format="csc"), np.zeros(n), A, self._l, self._u.copy(), **self._settings
        )
        self._model = model
        self._structure = structure
        status = self._osqp.SolverStatus
        self._solved = int(status.OSQP_SOLVED)
        self._infeasible = {int(status.OSQP_PRIMAL_INFEASIBLE), int(status.OSQP_PRIMAL_INFEASIBLE_INACCURATE)}

    dual = None
    """OSQP's multipliers are not handed to a new workspace (see :meth:`setup`)."""

    def update_hessian(self, H: np.ndarray) -> None:
        """Set up again with the new Hessian ``H (n, n)`` (its sparsity may have changed)."""
        from dataclasses import replace

        self.setup(replace(self._structure, H=H))

    def solve(self, f: np.ndarray, b: np.ndarray) -> QPSolution:
        """Solve with the linear term ``f (n,)`` and right-hand side ``b (m,)``, warm-started."""
        u = self._u
        u[self._n :] = b
        t0 = time.perf_counter()
        if self._n_eq:
            self._l[self._n : self._n + self._n_eq] = b[: self._n_eq]
            self._model.update(q=f, l=self._l, u=u)
        else:
            self._model.update(q=f, u=u)
        res = self._model.solve(raise_error=False)
        dt = time.perf_counter() - t0
        flag = int(res.info.status_val)
        ok = flag == self._solved
        status = STATUS_OPTIMAL if ok else (STATUS_INFEASIBLE if flag in self._infeasible else STATUS_FAILED)
        x = np.asarray(res.x, dtype=float)
        n_active = int(np.count_nonzero((x <= self._lb + 1e-7) | (x >= self._ub - 1e-7))) if ok else 0
        return QPSolution(x, ok, status, flag, int(res.info.iter), dt, n_active)


BACKENDS: dict[str, Callable[..., QPBackend]] = {"daqp": DaqpBackend, "osqp": OsqpBackend}


def make_backend(name: str, **options: float | None) -> QPBackend:
    """Return a fresh backend by name (``"daqp"`` or ``"osqp"``); ``options`` go to its constructor."""
    try:
        return BACKENDS[name](**options)
    except KeyError:
        raise InputError("solver", f"unknown QP solver {name!r}; expected one of {sorted(BACKENDS)}") from None


def solve_reference(structure: QPStructure, f: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Solve the QP with cvxpy (Clarabel interior point): an independent reference for tests.

    Returns the minimiser ``(n,)``; raises :class:`~bilateral.errors.InfeasibleError`
    when cvxpy reports the problem infeasible.

    Parameters
    ----------
    structure : QPStructure
        The fixed part of the problem.
    f : (n,) array
        Linear term.
    b : (m,) array
        Right-hand side of the rows of ``A``.
    """
    import cvxpy as cp

    v = cp.Variable(structure.n)
    H = 0.5 * (structure.H + structure.H.T)
    cons = []
    finite_lb = np.isfinite(structure.lb)
    finite_ub = np.isfinite(structure.ub)
    if finite_lb.any():
        cons.append(v[finite_lb] >= structure.lb[finite_lb])
    if finite_ub.any():
        cons.append(v[finite_ub] <= structure.ub[finite_ub])
    k = structure.n_eq
    if k:
        cons.append(structure.A[:k] @ v == b[:k])
    if structure.m > k:
        cons.append(structure.A[k:] @ v <= b[k:])
    prob = cp.Problem(cp.Minimize(0.5 * cp.quad_form(v, cp.psd_wrap(H)) + f @ v), cons)
    prob.solve(solver=cp.CLARABEL, tol_gap_abs=1e-12, tol_gap_rel=1e-12, tol_feas=1e-12)
    if prob.status not in ("optimal", "optimal_inaccurate"):
        raise InfeasibleError(f"cvxpy reference: {prob.status}")
    return np.asarray(v.value, dtype=float)
