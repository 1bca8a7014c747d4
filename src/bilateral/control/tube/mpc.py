"""Adaptive robust homothetic tube MPC, (3.45)-(3.56), after Koehler et al. (2020).

Model: the robot state ``x = [x_l, xd_l, x_f, xd_f]`` with the measured human force
``f_h`` as an input held over the horizon,

    x+ = A_theta x + B u + E f_h + d,   A_theta = A_0 + theta_1 A_1 + theta_2 A_2   (3.5)-(3.9)

and the pre-stabilised input ``u = K x + v`` (3.31). The QP (rows, cost, robust
terminal set) is assembled by :mod:`bilateral.control.tube.problem`, set up as a
:class:`~bilateral.control.tube.workspace.TubeProblem`; this module holds the online
part: the learners, when to rebuild, the solve and the fallback.

Learning and rebuilds. Before each solve, SML and LMS learn from the previous
transition. When the learner's set has shrunk enough, or the LMS estimate has moved,
a new problem is asked for (:mod:`bilateral.control.tube.rebuild`), built off the hot
path and swapped in at a step boundary (:mod:`bilateral.control.swap`,
``settings.rebuild``): ``rebuild_delay`` steps later in ``"deterministic"`` mode, when
ready in ``"async"`` mode, before the same step's solve in ``"sync"`` mode. Meanwhile
the steps solve the problem in use: a set that only shrank lies inside it, so its rows
stay valid (more conservative). A set that grows (``sml.inflation``) is asked for ahead
of the learner's, and a step whose learner's set is not inside the set of the problem
it is about to solve builds that step's rows first (``diagnostics.rebuild_forced``);
``docs/ch3.md`` gives the argument.

Failure policy. When the QP is infeasible or the solver fails, the controller
applies the next input of its last successful plan and, once the plan is used up,
that plan's terminal input ``v_N`` (the terminal law ``u = K x + v_N`` of the
terminal set); ``diagnostics.fallback`` is then True. Only before any successful
solve is ``v = 0`` (``u = K x``) applied.

Conditioning: ``Q`` of (3.59) spans 1e-5 to 1e11, so the QP is solved in variables
scaled by the Hessian's diagonal and with unit-norm constraint rows; tests compare
the result with an unscaled cvxpy reference.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from bilateral.control.fallback import ShiftedPlan
from bilateral.control.qp import QPSolution, QPStructure, solve_reference
from bilateral.control.swap import ProblemSwap, RebuildMode, check_rebuild_mode
from bilateral.control.tube.design import TubeDesign
from bilateral.control.tube.problem import TubeCost, TubeRows
from bilateral.control.tube.rebuild import RebuildRule, SetFit
from bilateral.control.tube.workspace import TubeBuilder, TubeProblem
from bilateral.errors import InputError
from bilateral.learning.sml import LMSEstimator, LMSSettings, ParameterBox, SetMembershipLearner, SMLSettings
from bilateral.models.uncertain import UncertainAffineModel
from bilateral.validation import as_weight_matrix, check_observation, check_positive

TubeObservation = np.ndarray
"""What :meth:`AdaptiveTubeMPC.step` takes: ``[x_l, xd_l, x_f, xd_f, f_h]`` (5,) [m, m/s, m, m/s, N]."""

TubeCommand = np.ndarray
"""What :meth:`AdaptiveTubeMPC.step` returns: ``u = [f_l, f_f]`` (2,) [N]."""


@dataclass(frozen=True)
class TubeSettings:
    """Settings of :class:`AdaptiveTubeMPC`: the tube QP, when and how it is rebuilt, and its terminal cost.

    Attributes
    ----------
    N : int
        Prediction horizon [steps], >= 1.
    Ts : float
        Sampling period [s], > 0; also the learners' clock (``t = k Ts``).
    solver : str
        QP backend, ``"daqp"`` (default) or ``"osqp"``.
    regularisation : float
        Relative weight on ``W, v_N, s_bar`` that keeps the Hessian definite, > 0
        (:func:`~bilateral.control.tube.problem.cost_matrices`).
    rebuild_eta_ratio : float
        Rebuild the constraints once a side of the learner's set has shrunk below this
        fraction of the side the QP was built with, in (0, 1].
    theta_hat_tolerance : float
        Rebuild the cost once the LMS estimate has moved by more than this, in units of
        ``Theta_0``'s box, >= 0.
    terminal_cost : bool
        The terminal cost also holds what the terminal law costs after the horizon.
    rebuild : {"deterministic", "async", "sync"}
        How a new problem is prepared and swapped in (:mod:`bilateral.control.swap`):
        ``rebuild_delay`` steps after the request (reproducible), as soon as it is ready, or
        inside the step that asks for it.
    rebuild_delay : int
        Steps from a request to its swap in ``"deterministic"`` mode, and the lead of the
        inflated sets in the worker modes, >= 1 (``"sync"``: none).
    """

    N: int = 20
    Ts: float = 0.005
    solver: str = "daqp"
    regularisation: float = 1e-5
    rebuild_eta_ratio: float = 0.95
    theta_hat_tolerance: float = 0.01
    terminal_cost: bool = True
    rebuild: RebuildMode = "deterministic"
    rebuild_delay: int = 1

    def __post_init__(self) -> None:
        if self.N < 1:
            raise InputError("N", "must be >= 1")
        check_positive("Ts", self.Ts)
        check_positive("regularisation", self.regularisation)
        if not 0.0 < self.rebuild_eta_ratio <= 1.0:
            raise InputError("rebuild_eta_ratio", f"must lie in (0, 1], got {self.rebuild_eta_ratio}")
        check_positive("theta_hat_tolerance", self.theta_hat_tolerance, allow_zero=True)
        check_rebuild_mode("rebuild", self.rebuild)
        if isinstance(self.rebuild_delay, bool) or not isinstance(self.rebuild_delay, int) or self.rebuild_delay < 1:
            raise InputError("rebuild_delay", f"must be an integer >= 1, got {self.rebuild_delay!r}")

    @property
    def delay(self) -> int:
        """Steps from a request to its swap: 0 in ``"sync"`` mode, else ``rebuild_delay``."""
        return 0 if self.rebuild == "sync" else self.rebuild_delay


@dataclass(frozen=True, slots=True, kw_only=True)
class TubeDiagnostics:
    """What happened in one ``step`` of :class:`AdaptiveTubeMPC`.

    Attributes
    ----------
    ok : bool
        The QP was solved to optimality.
    fallback : bool
        The applied ``v`` is the fallback (the shifted plan, then its terminal input).
    status : str
        Solver status (``"optimal"``, ``"infeasible"``, ``"failed"``, or ``"not run"``).
    solver_flag : int
        The solver's own exit code (DAQP: 1 optimal, -1 infeasible, -4 iteration limit, ...).
    solver_retried : bool
        The solver's first attempt cycled and it solved again (``QPSolution.retried``).
    solve_time_us : float
        Solver update + solve time [us].
    s_bar : float
        Terminal tube size of the solution (NaN on fallback).
    rho : float
        Contraction rate (B.10) at the centre of the set the QP was built with.
    eta_qp : float
        Largest normalised side of the set the QP's constraints were built with.
    sml_changed, sml_empty : bool
        The SML update of this step changed the set / found the data inconsistent.
    rebuilt : bool
        The problem swapped in at this step has new constraint rows.
    eta : float
        Largest normalised side of the learner's current set.
    problem_id : int
        Which problem this step solved (0: the one built at ``reset``; each request a new id).
    swapped : bool
        A new problem (rows, cost or both) was swapped in at this step's boundary.
    rebuild_requested : bool
        A new problem was asked for at this step (it lands ``rebuild_delay`` steps later in
        ``"deterministic"`` mode).
    rebuild_forced : bool
        The learner's set was not inside the set of the problem in use: this step's rows were
        built (or a pending build finished) before its solve (in ``"sync"`` mode: every rebuild
        for a set that grew).
    set_lower, set_upper : (2,) arrays
        The learner's current set of ``[k_e - k_e^0, b_e - b_e^0]``.
    used_lower, used_upper : (2,) arrays
        The set the rows of the problem this step solved were built for.
    theta_hat : (2,) array
        The LMS estimate after this step's update.
    """

    ok: bool
    fallback: bool
    status: str
    solver_flag: int
    solver_retried: bool
    solve_time_us: float
    s_bar: float
    rho: float
    eta_qp: float
    sml_changed: bool
    sml_empty: bool
    rebuilt: bool
    eta: float
    problem_id: int = 0
    swapped: bool = False
    rebuild_requested: bool = False
    rebuild_forced: bool = False
    set_lower: np.ndarray = field(default_factory=lambda: np.zeros(2))
    set_upper: np.ndarray = field(default_factory=lambda: np.zeros(2))
    used_lower: np.ndarray = field(default_factory=lambda: np.zeros(2))
    used_upper: np.ndarray = field(default_factory=lambda: np.zeros(2))
    theta_hat: np.ndarray = field(default_factory=lambda: np.zeros(2))


class AdaptiveTubeMPC:
    """Adaptive robust tube MPC (3.45)-(3.56) with SML (3.36)-(3.43) and LMS.

    ``step(obs)`` takes ``obs = [x_l, xd_l, x_f, xd_f, f_h]`` (5,) and returns
    ``u = [f_l, f_f]`` (2,). The learners update from the previous transition before
    each solve; the controller counts its own steps (``t = k Ts`` since :meth:`reset`)
    for the learning start times of ``sml`` and ``lms``.

    Parameters
    ----------
    model : UncertainAffineModel
    design : TubeDesign
    Q : (3, 3) array
        Weight on ``z`` (3.45).
    R : (2, 2) array
        Weight on ``u``.
    P : (3, 3) array, optional
        Terminal weight on ``z_N`` (default 0).
    settings, sml, lms : TubeSettings, SMLSettings, LMSSettings
    """

    def __init__(
        self,
        model: UncertainAffineModel,
        design: TubeDesign,
        Q: np.ndarray,
        R: np.ndarray,
        P: np.ndarray | None = None,
        settings: TubeSettings | None = None,
        sml: SMLSettings | None = None,
        lms: LMSSettings | None = None,
    ) -> None:
        settings = settings or TubeSettings()
        self.model, self.design, self.settings = model, design, settings
        self.sml_settings, self.lms_settings = sml or SMLSettings(), lms or LMSSettings()
        # each weight checked on its own, the offending one named: Q and P positive semi-definite
        # (3, 3), R positive definite (2, 2); a 1-D array is a diagonal
        self.Q = as_weight_matrix("Q", Q, 3, definite=False)
        self.R = as_weight_matrix("R", R, 2, definite=True)
        self.P = np.zeros((3, 3)) if P is None else as_weight_matrix("P", P, 3, definite=False)
        self.sml = SetMembershipLearner(model, design.theta0, design.disturbance, self.sml_settings, design.scale)
        self.lms = LMSEstimator(model, self.sml.box.center, self.lms_settings)
        self.n = 3 * settings.N + 3
        self._terms = (np.empty((model.n_x, model.n_theta)), np.empty(model.n_x))
        s = settings
        self._builder = TubeBuilder(
            model, design, s.N, self.Q, self.R, self.P, s.regularisation, s.terminal_cost, s.solver, self.lms.theta_hat
        )
        self.geometry = self._builder.geometry
        self._theta_hat0 = self.lms.theta_hat.copy()
        self._rows0, self._cost0 = self._builder.rows(self.sml.initial_box), self._builder.cost(self._theta_hat0)
        b0, grow = self.sml.initial_box, 0.5 * self.sml_settings.inflation * self.sml.scale  # per SML update
        self._rule = RebuildRule(
            s.delay, s.rebuild_eta_ratio, tuple((s.theta_hat_tolerance * design.scale).tolist()),
            tuple(grow.tolist()), tuple(b0.lower.tolist()), tuple(b0.upper.tolist()), self.sml.scale,
        )  # fmt: skip
        self._fit = SetFit(self._rule)
        self._seen: tuple = (None, (), ())
        self._eta_of: tuple = (None, 0.0)
        self._shifted = ShiftedPlan(2, settings.N)
        self._swap: ProblemSwap[TubeProblem] = ProblemSwap(s.rebuild, self._initial_problem(), s.Ts)
        self.reset()
        self._check_design()

    def _check_design(self) -> None:
        """Refuse a design in which no terminal tube exists or the smallest one breaks a constraint."""
        r, d = self.rows, self.design
        if r.margin <= 0:
            raise InputError(
                "rho",
                f"1 - rho - L_B = {r.margin:.3g} <= 0 on Theta_0 (rho {r.rho:.3g}, L_B {r.L_B:.3g}): "
                "no terminal tube is invariant; a smaller rho or a smaller Theta_0 is needed",
            )
        s_min = d.d_bar / r.margin  # the smallest robustly invariant tube around an equilibrium
        if d.c.size and np.any(d.c * s_min >= 1.0):
            j = int(np.argmax(d.c))
            raise InputError(
                "H_X",
                f"the smallest invariant tube (s = d_bar / (1 - rho - L_B) = {s_min:.3g}) "
                f"is wider than constraint row {j} allows (c_j s = {d.c[j] * s_min:.3g} >= 1)",
            )

    # ------------------------------------------------------------- bookkeeping
    def _initial_problem(self) -> TubeProblem:
        """The problem on ``Theta_0`` and the initial estimate, with a fresh solver, solved once at rest
        (the first step's solve then starts from that active set: 40 us instead of 300 from none)."""
        box, th = self.sml.initial_box, self._theta_hat0
        problem = self._builder.assemble(0, box, th, self._rows0, self._cost0)
        problem.solve(np.zeros(self.model.n_x), 0.0)
        return problem

    def reset(self) -> None:
        """Start a new run: the learned set back to ``Theta_0``, the LMS estimate to its centre, the
        step count (the learners' clock) to zero, the plan forgotten, any pending rebuild abandoned
        and the QP rebuilt on ``Theta_0`` (problem id 0). The offline design is kept."""
        self.sml.reset()
        self.lms.reset()
        self._swap.install(self._initial_problem())  # a fresh solver: the same commands again
        self._prev: tuple[np.ndarray, np.ndarray, float] | None = None
        self._shifted.reset()
        self._k = 0
        self.last_xi: np.ndarray | None = None
        sol = QPSolution(np.zeros(self.n), True, "not run", 0, 0, 0.0, 0)
        self.diagnostics = self._diagnostics(sol, self._swap.current, np.nan, (False, False, False, False, False))

    @property
    def problem(self) -> TubeProblem:
        """The problem in use: the one the last step solved (a pending one lands at a step boundary)."""
        return self._swap.current

    @property
    def rows(self) -> TubeRows:
        """The constraint rows of the problem in use."""
        return self._swap.current.rows

    @property
    def cost(self) -> TubeCost:
        """The cost of the problem in use."""
        return self._swap.current.cost

    @property
    def theta_bar(self) -> np.ndarray:
        """Centre of the set the QP was built with (may lag the learner's, see the module docstring)."""
        return self._swap.current.box.center

    @property
    def box_used(self) -> ParameterBox:
        """The parameter set the QP's constraints were built with."""
        return self._swap.current.box

    @property
    def eta(self) -> np.ndarray:
        """Normalised widths of the set the QP was built with, one per parameter."""
        return self._swap.current.box.widths

    @property
    def theta_hat(self) -> np.ndarray:
        """The LMS estimate the cost was built with."""
        return self._swap.current.theta_hat

    def use_set(self, box: ParameterBox) -> None:
        """Build the constraints for the parameter set ``box`` now and use them from the next step, for
        checks of the rows at a chosen set or a set learnt elsewhere. The guarantee needs the true
        parameter in ``box``; a step whose learner's set is not inside ``box`` rebuilds for the learner's."""
        if not box.within(self.sml.initial_box, tol=1e-9):
            raise InputError("box", "the parameter set must lie inside Theta_0")
        cur, b = self._swap.current, self._builder
        self._swap.install(b.assemble(0, box, cur.theta_hat, b.rows(box), cur.cost, cur.backend.dual))

    @property
    def structure(self) -> QPStructure:
        """The unscaled QP (for references and checks)."""
        return self._swap.current.structure

    def qp_vectors(self, x0: np.ndarray, f_h: float) -> tuple[np.ndarray, np.ndarray]:
        """Unscaled ``f (n,)`` and ``b (m,)`` of the QP at ``(x0, f_h)``."""
        return self._swap.current.vectors(x0, f_h)

    def solve_unscaled_reference(self, x0: np.ndarray, f_h: float) -> np.ndarray:
        """cvxpy solution of the same QP without scaling (for tests).

        Parameters
        ----------
        x0 : (4,) array
            Robot state ``[x_l, xd_l, x_f, xd_f]`` [m, m/s, m, m/s].
        f_h : float
            Measured human force [N], held over the horizon.

        Returns
        -------
        (n,) array
            The minimiser ``xi = [V (2N), W (N), v_N (2), s_bar (1)]``, ``n = 3 N + 3``.
        """
        f, b = self.qp_vectors(x0, f_h)
        return solve_reference(self.structure, f, b)

    def solve(self, x0: np.ndarray, f_h: float) -> tuple[QPSolution, np.ndarray]:
        """Solve the QP in use at ``(x0 (4,), f_h)`` without changing the plan: the solution and ``xi (n,)``."""
        return self._swap.current.solve(x0, f_h)

    # ------------------------------------------------------------- online
    def _learn(self, x: np.ndarray, t: float) -> tuple[bool, bool]:
        """Update SML and LMS from the previous transition: ``(set changed, data inconsistent)``."""
        if self._prev is None:
            return False, False
        x_p, u_p, f_p = self._prev
        changed = empty = False
        sml, lms = self.sml_settings, self.lms_settings
        use_sml, use_lms = sml.enabled and t >= sml.start, lms.enabled and t >= lms.start
        if not (use_sml or use_lms):
            return False, False
        terms = self.model.transition_terms(x_p, u_p, f_p, x, self._terms)  # (3.8), (3.39): once for both
        if use_sml:
            upd = self.sml.update(x_p, u_p, f_p, x, terms)
            changed, empty = upd.changed, upd.empty
        if use_lms:
            self.lms.update(x_p, u_p, f_p, x, self.sml.box, terms)
        return changed, empty

    def _build(self, box: ParameterBox, th: np.ndarray, due: int, prime: tuple | None, now: bool = False) -> None:
        cur = self._swap.current
        dual = cur.backend.dual  # (taken now: which active set the build starts from depends on the steps alone)
        self._swap.request(lambda pid: self._builder.build(pid, box, th, cur, prime, dual), due, (box, th), now)

    def _learner_set(self) -> tuple[ParameterBox, tuple, tuple]:  # its bounds as plain numbers, once per set
        box = self.sml.box
        if box is not self._seen[0]:
            self._seen = (box, tuple(box.lower.tolist()), tuple(box.upper.tolist()))
        return self._seen

    def _rebuild(self, x: np.ndarray, f_h: float, k: int) -> tuple[TubeProblem, bool, bool, bool]:
        """Ask for a new problem where :mod:`~bilateral.control.tube.rebuild`'s rule wants one, then take
        this step's: ``(problem, swapped, requested, forced)``."""
        sw, rule = self._swap, self._rule
        box, lo, hi = self._learner_set()
        cur, th = sw.current, self.lms.theta_hat
        new_cost = self.lms_settings.enabled and rule.new_cost(th.tolist(), cur.theta_hat.tolist())
        th_new = th.copy() if new_cost else cur.theta_hat
        requested = False
        fits, new_rows = self._fit(box, lo, hi, cur)
        if sw.pending is None and fits:  # (a set that left it: below)
            if new_rows or new_cost:
                prime = None if rule.delay == 0 else (x.copy(), f_h)
                self._build(rule.lead(lo, hi) if new_rows else cur.box, th_new, k + rule.delay, prime)
                requested = True
        p, swapped = sw.take(k)
        forced = False
        if not self._fit(box, lo, hi, p)[0]:  # this step's rows must hold the learner's set: now
            pending = sw.pending
            if pending is not None and box.within(pending[0]):
                sw.land_now(k)
            else:
                self._build(rule.lead(lo, hi), th_new, k, None, now=True)
            p, _ = sw.take(k)
            swapped = forced = True
        return p, swapped, requested, forced

    def step(self, obs: object) -> np.ndarray:
        """One control period: learn from the last transition, then the command.

        Parameters
        ----------
        obs : TubeObservation, (5,) array
            ``[x_l, xd_l, x_f, xd_f, f_h]`` [m, m/s, m, m/s, N] (the model's units).

        Returns
        -------
        TubeCommand, (2,) array
            ``u = K x + v = [f_l, f_f]`` [N] (3.47).

        Raises
        ------
        ShapeError, NonFiniteError
            Naming ``observation``.
        """
        obs = check_observation(obs, 5)
        x, f_h = obs[:4], float(obs[4])
        (sw := self._swap).begin()
        try:
            k = self._k
            rows_before = id(sw.current.rows)  # (no reference: a replaced problem is released off the step)
            changed, empty = self._learn(x, k * self.settings.Ts)
            p, swapped, requested, forced = self._rebuild(x, f_h, k)
            self._k += 1
            sol, xi = p.solve(x, f_h)
            N = self.settings.N
            if sol.ok:
                self._shifted.store(xi[: 2 * N], terminal=xi[3 * N : 3 * N + 2])
                self.last_xi = xi
                v = xi[:2]
                s_bar = float(xi[3 * N + 2])
            else:
                planned = self._shifted.next()
                v = np.zeros(2) if planned is None else planned
                s_bar = float("nan")
            u = self.design.K @ x + v
            self._prev = (x.copy(), u, f_h)
            flags = (changed, empty, swapped and id(p.rows) != rows_before, requested, forced)
            self.diagnostics = self._diagnostics(sol, p, s_bar, flags, swapped)
        finally:
            sw.end()
        return u

    def _diagnostics(
        self, sol: QPSolution, p: TubeProblem, s_bar: float, flags: tuple, swapped: bool = False
    ) -> TubeDiagnostics:
        box, used = self.sml.box, p.box
        if box is not self._eta_of[0]:
            self._eta_of = (box, box.eta)
        changed, empty, rebuilt, requested, forced = flags
        return TubeDiagnostics(
            ok=sol.ok, fallback=not sol.ok, status=sol.status, solver_flag=sol.raw_status, solver_retried=sol.retried,
            solve_time_us=sol.solve_time * 1e6, s_bar=s_bar,
            rho=p.rows.rho, eta_qp=p.eta, sml_changed=changed, sml_empty=empty, rebuilt=rebuilt,
            eta=self._eta_of[1], problem_id=p.id, swapped=swapped, rebuild_requested=requested,
            rebuild_forced=forced, set_lower=box.lower, set_upper=box.upper, used_lower=used.lower,
            used_upper=used.upper, theta_hat=self.lms.theta_hat,  # LMS replaces its estimate, never writes it
        )  # fmt: skip

    def tube(self, x0: np.ndarray, f_h: float, xi: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        """The tube a solution ``xi (3 N + 3,)`` of the problem in use promises from ``(x0 (4,), f_h)``:
        ``(x_bar (N+1, 4), s (N+1,), x_eq (4,), s_bar)`` (:meth:`TubeProblem.tube
        <bilateral.control.tube.workspace.TubeProblem.tube>`).

        Parameters
        ----------
        x0 : (4,) array
            Robot state [m, m/s, m, m/s] at the start of the horizon.
        f_h : float
            Measured human force [N], held over the horizon.
        xi : (n,) array
            A solution ``[V (2N), W (N), v_N (2), s_bar (1)]`` of the QP.
        """
        return self._swap.current.tube(x0, f_h, xi)

    def predicted_tube_xf(self, obs: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Nominal ``x_f`` and the tube's ``x_f`` interval over the horizon at ``obs (5,)``, for
        plotting: ``(xbar_f, lo, hi)``, each ``(N + 1,)``."""
        x0, f_h = np.asarray(obs[:4], dtype=float), float(obs[4])
        _, xi = self.solve(x0, f_h)
        x_bar, s, _, _ = self.tube(x0, f_h, xi)
        lo_f, hi_f = self.design.P0.project_axis(2)
        return x_bar[:, 2], x_bar[:, 2] + s * lo_f, x_bar[:, 2] + s * hi_f
