"""Transparency MPC for 1-DoF bilateral teleoperation, problem (2.16)-(2.22).

At each step the controller receives the measured state
``x(tau) = [x_l, xd_l, x_f, xd_f, f_h]`` (2.17), predicts with the discrete model
(2.18)-(2.20) and minimises the transparency cost (2.13)

    J = sum_{k=0}^{N-1} (z_k' Q z_k + u_k' R u_k) + z_N' P z_N,   z_k = G x_k + F u_k,

with ``z_N = G x_N`` (no input at the end of the horizon), subject to the mixed
constraints (2.21) for ``k = 0..N-1`` and the terminal constraint (2.22).

Condensing (:mod:`bilateral.control.transparency.condensing`). With
``U = [u_0; ...; u_{N-1}]`` the cost is ``1/2 U' H U + (F_x x_0)' U + const`` and the
constraints ``A_c U <= 1 - W_c x_0``. Rows that bound a single input and do not depend
on the state become simple variable bounds; rows that do not depend on ``U`` at all
(state rows at ``k = 0``) are left out of the QP, since no input can change them, and
are only monitored. All of this is done once; ``step`` computes two matrix-vector
products and one warm-started solve.

Changing the weights while running. :meth:`TransparencyMPC.set_weights` may be called
from the loop's thread between steps, or from another thread while a step runs. It
checks the weights at once (an error names ``Q``, ``R`` or ``P``), then the new cost
and a solver workspace for it are prepared off the hot path
(:mod:`bilateral.control.swap`, ``settings.rebuild``) and swapped in at the next step
boundary: the next step in ``"deterministic"`` and ``"sync"`` modes (waiting for the
build only if it is not ready), the first step at which it is ready in ``"async"`` mode.
A step always solves one whole problem; ``diagnostics.problem_id`` says which, and
``diagnostics.swapped`` whether it was swapped in at that step. The plan kept for the
fallback is not reset by a change of weights (the constraints are the same).

Failure policy. When the QP is infeasible or the solver fails, the controller
applies the next input of the last successful plan (the shifted previous
solution), clipped to the input bounds; once that plan is exhausted, or if there
is none, it applies zero force. ``diagnostics.fallback`` is then True and
``diagnostics.status`` says why.

The applied command is projected onto the input box, which only removes the
solver's round-off (of order 1e-15): the input bound holds exactly.

Soft constraints (option). With ``soft_constraints=True`` every row that depends
on the state gets one shared non-negative slack ``s`` (``A_c U - s <= b``) with an
exact L1-type penalty ``soft_penalty * s`` (plus a tiny quadratic term to keep
``H`` positive definite). As long as ``soft_penalty`` exceeds the sum of the
constraint multipliers, the soft problem returns the hard solution whenever
the hard problem is feasible. Input bounds always stay hard.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from bilateral.control.fallback import ShiftedPlan
from bilateral.control.qp import QPBackend, QPSolution, make_backend
from bilateral.control.swap import Build, ProblemSwap, RebuildMode, check_rebuild_mode
from bilateral.control.transparency.condensing import (
    CondensedQP,
    assemble_qp,
    condensed_cost,
    condensed_rows,
    stacked_performance,
)
from bilateral.control.transparency.constraints import MixedConstraints
from bilateral.errors import InputError, ShapeError
from bilateral.models.teleop1dof import STATE_NAMES, LinearTeleopModel
from bilateral.validation import as_weight_matrix, check_observation, check_positive

MPCObservation = np.ndarray
"""What :meth:`TransparencyMPC.step` takes: the measured state ``x = [x_l, xd_l, x_f, xd_f, f_h]``
(5,) of (2.7) [rad, rad/s, rad, rad/s, N m] (or m, m/s, N for a linear device)."""

MPCCommand = np.ndarray
"""What :meth:`TransparencyMPC.step` returns: ``u = [f_l, f_f]`` (2,) [N m], the leader's and the
follower's actuator forces of (2.3), (2.6)."""


@dataclass(frozen=True)
class MPCSettings:
    """Settings of :class:`TransparencyMPC`.

    Attributes
    ----------
    N : int
        Prediction horizon [steps], >= 1.
    solver : str
        QP backend, ``"daqp"`` (default) or ``"osqp"``.
    soft_constraints : bool
        Soften state-dependent constraints with an exact-penalty slack.
    soft_penalty : float
        Linear penalty on the slack (exact-penalty weight).
    soft_quadratic : float
        Small quadratic penalty on the slack (keeps the Hessian definite).
    rebuild : {"deterministic", "async", "sync"}
        How :meth:`TransparencyMPC.set_weights` prepares the new problem: on a worker thread,
        swapped in at the next step (which finishes it if it is not ready: reproducible); on a
        worker thread, swapped in at the first step at which it is ready; or in the caller's thread.
    """

    N: int = 15
    solver: Literal["daqp", "osqp"] = "daqp"
    soft_constraints: bool = False
    soft_penalty: float = 1e5
    soft_quadratic: float = 1.0
    rebuild: RebuildMode = "deterministic"

    def __post_init__(self) -> None:
        if not isinstance(self.N, (int, np.integer)) or isinstance(self.N, bool) or self.N < 1:
            raise InputError("N", f"must be an integer >= 1, got {self.N!r}")
        if self.solver not in ("daqp", "osqp"):
            raise InputError("solver", f"unknown QP solver {self.solver!r}; expected 'daqp' or 'osqp'")
        check_positive("soft_penalty", self.soft_penalty)
        check_positive("soft_quadratic", self.soft_quadratic)
        check_rebuild_mode("rebuild", self.rebuild)


@dataclass(frozen=True, slots=True, kw_only=True)
class MPCDiagnostics:
    """What happened in one ``step``.

    Attributes
    ----------
    ok : bool
        The QP was solved to optimality.
    fallback : bool
        The applied command is the fallback (shifted previous plan or zero).
    status : str
        Solver status (``"optimal"``, ``"infeasible"``, ``"failed"``).
    solve_time_us : float
        Solver update + solve time [us].
    iterations : int
        Solver iterations.
    n_active_bounds : int
        Input bounds active over the horizon.
    slack : float
        Soft-constraint slack (0 when constraints are hard).
    initial_violation : float
        Largest violation of the state-only rows at ``k = 0`` (<= 0: respected).
    problem_id : int
        Which set of weights this step solved with (0: the constructor's; each
        :meth:`TransparencyMPC.set_weights` call a new id).
    swapped : bool
        A new set of weights was swapped in at this step's boundary.
    """

    ok: bool
    fallback: bool
    status: str
    solve_time_us: float
    iterations: int
    n_active_bounds: int
    slack: float
    initial_violation: float
    problem_id: int = 0
    swapped: bool = False


@dataclass(frozen=True, eq=False)
class WeightedProblem:
    """The condensed QP for one set of weights, its solver set up.

    Attributes
    ----------
    id : int
        Which set of weights this is (0: the constructor's).
    model : LinearTeleopModel
        The prediction model it was condensed with.
    Q, R, P : (3, 3), (2, 2), (3, 3) array
        The weights of (2.13).
    qp : CondensedQP
        The condensed QP.
    backend : QPBackend
        The solver set up with ``qp`` (its state: the warm start).
    u_lb, u_ub : (2,) array
        The input box of the first step (derived from ``qp``).
    has_initial_rows : bool
        ``qp`` monitors state-only rows at ``k = 0`` (derived).
    """

    id: int
    model: LinearTeleopModel
    Q: np.ndarray
    R: np.ndarray
    P: np.ndarray
    qp: CondensedQP
    backend: QPBackend
    u_lb: np.ndarray = field(init=False, repr=False)
    u_ub: np.ndarray = field(init=False, repr=False)
    has_initial_rows: bool = field(init=False, repr=False)

    def __post_init__(self) -> None:
        s, n_u = self.qp.structure, self.model.n_u
        object.__setattr__(self, "u_lb", s.lb[:n_u].copy())  # what each step reads, computed once
        object.__setattr__(self, "u_ub", s.ub[:n_u].copy())
        object.__setattr__(self, "has_initial_rows", self.qp.W_0.shape[0] > 0)


class TransparencyMPC:
    """Centralised transparency MPC, (2.16)-(2.22).

    Parameters
    ----------
    model : LinearTeleopModel
        Prediction model (2.9), (2.12).
    Q : (3, 3) or (3,) array
        Weight on ``z`` (2.13), positive semi-definite. A 1-D array is a diagonal.
    R : (2, 2) or (2,) array
        Weight on ``u`` (2.13), positive definite.
    P : (3, 3) or (3,) array, optional
        Terminal weight on ``z_N``, positive semi-definite; default 0 as in (2.23).
    constraints : MixedConstraints, optional
        Rows of (2.21), ``H_X x + H_U u <= 1``.
    H_Xf : (n_cN, 5) array, optional
        Terminal constraint (2.22), ``H_Xf x_N <= 1``.
    settings : MPCSettings, optional

    Notes
    -----
    ``step(x)`` returns the command ``u = [f_l, f_f]`` [N] and leaves a
    :class:`MPCDiagnostics` record in ``diagnostics``. The controller holds no
    simulator assumption: call it from any loop at the model's sampling period.
    """

    def __init__(
        self,
        model: LinearTeleopModel,
        Q: object,
        R: object,
        P: object | None = None,
        constraints: MixedConstraints | None = None,
        H_Xf: np.ndarray | None = None,
        settings: MPCSettings | None = None,
    ) -> None:
        self.model = model
        self.settings = settings or MPCSettings()
        self.constraints = constraints or MixedConstraints.empty(model.n_x, model.n_u)
        if self.constraints.H_X.shape[1] != model.n_x or self.constraints.H_U.shape[1] != model.n_u:
            raise ShapeError("constraints", "column counts do not match the model's n_x, n_u")
        self.H_Xf = np.zeros((0, model.n_x)) if H_Xf is None else np.asarray(H_Xf, dtype=float)
        Q, R, P = self._checked(Q, R, P)
        N = self.settings.N
        # what no weight enters, kept for this model: a change of weights recomputes only the cost
        self._model0, self._Wz, self._Mz = model, *stacked_performance(model, N)
        self._rows0 = condensed_rows(model, self.constraints, self.H_Xf, N)
        qp = assemble_qp(self._rows0, *condensed_cost(self._Wz, self._Mz, Q, R, P, N), self.settings)
        self._b_empty = np.zeros(0)
        self._shifted = ShiftedPlan(model.n_u, N)
        initial = self._problem(0, model, Q, R, P, qp)
        self._swap: ProblemSwap[WeightedProblem] = ProblemSwap(self.settings.rebuild, initial, model.Ts)
        self._k = 0  # steps since construction: the clock of the swaps
        self._last_x: np.ndarray | None = None
        self.reset()

    # ------------------------------------------------------------------ set-up
    def _checked(self, Q: object, R: object, P: object | None) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        n_z, n_u = self.model.n_z, self.model.n_u
        Qm = as_weight_matrix("Q", Q, n_z, definite=False)
        Rm = as_weight_matrix("R", R, n_u, definite=True)
        Pm = np.zeros((n_z, n_z)) if P is None else as_weight_matrix("P", P, n_z, definite=False)
        return Qm, Rm, Pm

    def _problem(
        self,
        pid: int,
        model: LinearTeleopModel,
        Q: np.ndarray,
        R: np.ndarray,
        P: np.ndarray,
        qp: CondensedQP,
        dual_start: np.ndarray | None = None,
    ) -> WeightedProblem:
        backend = make_backend(self.settings.solver)
        backend.setup(qp.structure, dual_start)  # (from the problem in use's active set, where shapes agree)
        return WeightedProblem(pid, model, Q, R, P, qp, backend)

    def _build(
        self,
        pid: int,
        model: LinearTeleopModel,
        weights: tuple[np.ndarray, np.ndarray, np.ndarray],
        prime: np.ndarray | None,
        dual: np.ndarray | None = None,
    ) -> Build[WeightedProblem]:
        """The problem for new weights (and ``model``), in segments: the model's rows where it is not
        the constructor's, the cost, the solver's set-up (started from the active set of the problem in use), a first solve
        at the last state seen (so that the first step on it starts from a nearby active set)."""
        N = self.settings.N
        if model is self._model0:
            Wz, Mz, rows = self._Wz, self._Mz, self._rows0
        else:
            Wz, Mz = stacked_performance(model, N)
            yield
            rows = condensed_rows(model, self.constraints, self.H_Xf, N)
            yield
        qp = assemble_qp(rows, *condensed_cost(Wz, Mz, *weights, N), self.settings)
        yield
        problem = self._problem(pid, model, *weights, qp, dual)
        if prime is not None:
            yield
            problem.backend.solve(*self._vectors(qp, prime))
        return problem

    def set_weights(self, Q: object, R: object, P: object | None = None, model: LinearTeleopModel | None = None) -> int:
        """Change the cost weights (2.13), and the prediction model (2.9) with ``model``: checked
        here, swapped in at the next step boundary.

        Thread-safe: call it from the loop's thread between steps or from another thread while a
        step runs. The new cost and its solver are prepared as ``settings.rebuild`` says (see the
        module docstring); the step that first solves with them reports ``diagnostics.swapped``
        and their ``problem_id``. A call replaces weights that have not been swapped in yet. The
        controller is not reset (:meth:`reset`).

        Parameters
        ----------
        Q : (3, 3) or (3,) array
            Weight on ``z``, positive semi-definite; a 1-D array is a diagonal.
        R : (2, 2) or (2,) array
            Weight on ``u``, positive definite; a 1-D array is a diagonal.
        P : (3, 3) or (3,) array, optional
            Terminal weight on ``z_N``, positive semi-definite; default 0.
        model : LinearTeleopModel, optional
            The new problem's prediction model (an estimated environment, 5.2.1), with the
            current model's sizes and period; default: the current one. :attr:`model` names the
            latest model asked for from this call on.

        Returns
        -------
        int
            The new problem's id: ``diagnostics.problem_id`` of the steps that solve with these weights.

        Raises
        ------
        ShapeError, NonFiniteError, NotPSDError
            Naming ``Q``, ``R`` or ``P``; the weights in use are kept.
        InputError
            Naming ``model``: not a model of this controller's sizes and period.
        """
        weights = self._checked(Q, R, P)
        if model is not None:
            old = self.model
            if not isinstance(model, LinearTeleopModel) or (model.n_x, model.n_u, model.n_z, model.Ts) != (
                old.n_x, old.n_u, old.n_z, old.Ts,
            ):  # fmt: skip
                raise InputError("model", f"a LinearTeleopModel with n_x={old.n_x}, n_u={old.n_u}, n_z={old.n_z}, "
                                          f"Ts={old.Ts}, got {model!r}")  # fmt: skip
            self.model = model
        model, last = self.model, self._last_x
        prime = None if last is None or self.settings.rebuild == "sync" else last.copy()
        dual = self._swap.current.backend.dual  # (taken now: the build starts from this step's active set)
        return self._swap.request(lambda pid: self._build(pid, model, weights, prime, dual), self._k, spec=weights)

    def reset(self) -> None:
        """Start a new run: forget the previous plan (used by the fallback) and the diagnostics.

        The weights (and a change of them not swapped in yet), constraints and the condensed QP are
        kept (the controller's design)."""
        self._shifted.reset()
        self.diagnostics = MPCDiagnostics(
            ok=True, fallback=False, status="not run", solve_time_us=0.0, iterations=0, n_active_bounds=0,
            slack=0.0, initial_violation=0.0, problem_id=self._swap.current_id,
        )  # fmt: skip

    @property
    def problem(self) -> WeightedProblem:
        """The weights and QP in use (a change of weights lands at a step boundary)."""
        return self._swap.current

    @property
    def qp(self) -> CondensedQP:
        """The condensed QP in use."""
        return self._swap.current.qp

    @property
    def Q(self) -> np.ndarray:
        """The weight on ``z`` in use (3, 3)."""
        return self._swap.current.Q

    @property
    def R(self) -> np.ndarray:
        """The weight on ``u`` in use (2, 2)."""
        return self._swap.current.R

    @property
    def P(self) -> np.ndarray:
        """The terminal weight in use (3, 3)."""
        return self._swap.current.P

    # ------------------------------------------------------------------ online
    def _check(self, x: object) -> np.ndarray:
        return check_observation(x, self.model.n_x, STATE_NAMES)

    def _vectors(self, qp: CondensedQP, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        f = qp.F_x @ x
        b = qp.b0 - qp.W_b @ x if qp.structure.m else self._b_empty
        if qp.slack_index is not None:
            f[qp.slack_index] = self.settings.soft_penalty
        return f, b

    def qp_vectors(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Linear term ``f`` and right-hand side ``b`` of the QP in use at state ``x (5,)``."""
        return self._vectors(self._swap.current.qp, x)

    def solve(self, x: object) -> QPSolution:
        """Solve the QP in use at state ``x (5,)`` without changing the controller's plan."""
        p = self._swap.current
        return p.backend.solve(*self._vectors(p.qp, self._check(x)))

    def step(self, x: object) -> np.ndarray:
        """One control period: the command for the measured state.

        Parameters
        ----------
        x : MPCObservation, (5,) array
            ``[x_l, xd_l, x_f, xd_f, f_h]`` [rad, rad/s, rad, rad/s, N m] (the model's units).

        Returns
        -------
        MPCCommand, (2,) array
            ``u = [f_l, f_f]``, the leader's and the follower's actuator forces [N m].

        Raises
        ------
        ShapeError, NonFiniteError
            Naming ``observation`` (and the element and its name for a non-finite value).
        """
        x = self._check(x)
        sw = self._swap
        sw.begin()
        try:
            p, swapped = sw.take(self._k)
            self._k += 1
            qp = p.qp
            sol = p.backend.solve(*self._vectors(qp, x))
            n_u = self.model.n_u
            init_viol = float(np.max(qp.W_0 @ x - 1.0)) if p.has_initial_rows else -math.inf
            if sol.ok:
                U = sol.x[: qp.n_u_total]
                self._shifted.store(U)
                # project onto the input box: removes solver round-off (~1e-15) so the bound holds exactly
                u = np.minimum(np.maximum(U[:n_u], p.u_lb), p.u_ub)
                slack = float(sol.x[qp.slack_index]) if qp.slack_index is not None else 0.0
            else:
                u = self._fallback(p)
                slack = 0.0
            self._last_x = x
            self.diagnostics = MPCDiagnostics(
                ok=sol.ok, fallback=not sol.ok, status=sol.status, solve_time_us=sol.solve_time * 1e6,
                iterations=sol.iterations, n_active_bounds=sol.active_bounds, slack=slack,
                initial_violation=init_viol, problem_id=p.id, swapped=swapped,
            )  # fmt: skip
        finally:
            sw.end()
        return u

    def _fallback(self, p: WeightedProblem) -> np.ndarray:
        """Shifted previous plan, clipped to the input bounds of ``p``; zero once it is used up."""
        u = self._shifted.next()
        return np.clip(np.zeros(self.model.n_u) if u is None else u, p.u_lb, p.u_ub)

    @property
    def plan(self) -> np.ndarray | None:
        """The inputs ``(N * 2,)`` of the last successful solve (``None`` before the first)."""
        return self._shifted.plan

    def unconstrained_gain(self) -> np.ndarray:
        """``K (2, 5)`` of the unconstrained solution in use, ``u_0 = K x``: the floor of any constrained step."""
        n_u = self.model.n_u
        qp = self._swap.current.qp
        H = qp.structure.H[: qp.n_u_total, : qp.n_u_total]
        return -np.linalg.solve(H, qp.F_x[: qp.n_u_total])[:n_u]
