"""Online contextual tuning of the transparency MPC (section 5.2.1, the online stage).

:class:`ContextualMPC` wraps a :class:`~bilateral.control.transparency.mpc.TransparencyMPC`. Each
period it feeds the measured contact ``(x_f, xd_f, f_e)`` to an online estimate of the environment
(:class:`~bilateral.learning.estimate.ContactEstimator`) and solves the MPC; everything slower is
done off the hot path, in :meth:`ContextualMPC.service`:

1. When the estimate ``c_hat`` (the stiffness ``k_e``) has moved by more than
   ``requery_fraction`` since the last query, the trained surrogate is asked for its weights
   ``phi*(c_hat)`` (``policy``, a point of the tuner's unit cube). The prediction model (2.7)-(2.8)
   depends on the environment too: its target becomes ``(k_hat, b_hat)`` whenever ``k_hat`` has
   moved by more than ``model_fraction`` from it (a model 5% off in ``k_e`` mispredicts the contact
   force by 5%, which (2.27) weighs heavily; the weights matter less finely).
2. The weights then move towards the target along the straight line in the tuner's unit cube (the
   log-warped space the tuner searched), by at most ``rate * update_period`` per update, and the
   model's ``k_e`` along a line in ``log k_e`` by at most ``model_rate * update_period`` decades
   (``b_e`` in proportion). Each update prepares a new condensed QP through the MPC's double buffer
   (:meth:`TransparencyMPC.set_weights`), which swaps it in at the next step boundary.

A simulation calls :meth:`~ContextualMPC.service` between two periods; a real-time loop calls it
from a worker thread. ``jump_to`` applies a target at once (an oracle that knows the environment).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from bilateral.control.transparency.mpc import TransparencyMPC
from bilateral.errors import ShapeError
from bilateral.learning.estimate import ContactEstimator
from bilateral.models.teleop1dof import LinearTeleopModel
from bilateral.validation import as_array, check_positive

__all__ = ["AdaptSettings", "ContextualDiagnostics", "ContextualMPC", "PreparedProblem"]


@dataclass(frozen=True)
class AdaptSettings:
    """How the online stage moves the MPC (:class:`ContextualMPC`).

    Attributes
    ----------
    rate : float
        Largest speed of the weights in the tuner's unit cube [units/s], > 0.
    model_rate : float
        Largest speed of the prediction model's ``k_e`` [decades/s], > 0.
    requery_fraction : float
        Relative change of the estimate ``k_hat`` that triggers a new query of the surrogate, > 0.
    model_fraction : float
        Relative change of ``k_hat`` that moves the prediction model's target, > 0.
    update_period : float
        Time between two updates of the weights while they move [s], > 0.
    """

    rate: float = 0.5
    model_rate: float = 1.0
    requery_fraction: float = 0.1
    model_fraction: float = 0.01
    update_period: float = 0.004

    def __post_init__(self) -> None:
        for name in ("rate", "model_rate", "requery_fraction", "model_fraction", "update_period"):
            check_positive(name, getattr(self, name))


@dataclass(frozen=True)
class PreparedProblem:
    """One QP handed to the MPC's double buffer.

    Attributes
    ----------
    step : int
        Steps taken when it was prepared (it serves from the next step on).
    u : (d,) array
        The weights' point in the tuner's unit cube.
    Q, R : (3,) array, (2,) array
        The weights (2.13).
    k_e, b_e : float
        The prediction model's environment.
    model : LinearTeleopModel
        That model (the object handed to the MPC: its problem in use holds it once swapped in).
    """

    step: int
    u: np.ndarray
    Q: np.ndarray
    R: np.ndarray
    k_e: float
    b_e: float
    model: LinearTeleopModel = field(repr=False, compare=False)


@dataclass(frozen=True, slots=True, kw_only=True)
class ContextualDiagnostics:
    """What happened in one step of :class:`ContextualMPC`.

    Attributes
    ----------
    ok, fallback : bool
        As the MPC's diagnostics: solved to optimality; fallback command applied.
    solve_time_us : float
        The MPC's solver time [us].
    problem_id : int
        The MPC's problem this step solved (:class:`MPCDiagnostics`).
    swapped : bool
        That problem was swapped in at this step's boundary.
    weights : (5,) array
        ``(Q_1, Q_2, Q_3, R_1, R_2)``, the diagonal weights of that problem.
    k_hat, b_hat : float
        The environment's estimate after this step's measurement [Nm/rad, Nm s/rad].
    k_model, b_model : float
        The environment of that problem's prediction model.
    distance : float
        Distance left between the weights solved with and the target, in the unit cube.
    n_queries : int
        Queries of the surrogate so far.
    n_prepared : int
        Problems prepared so far (each one a swap).
    """

    ok: bool
    fallback: bool
    solve_time_us: float
    problem_id: int
    swapped: bool
    weights: np.ndarray
    k_hat: float
    b_hat: float
    k_model: float
    b_model: float
    distance: float
    n_queries: int
    n_prepared: int


class ContextualMPC:
    """The transparency MPC with online contextual tuning (module docstring).

    Parameters
    ----------
    mpc : TransparencyMPC
        The controller adapted (its model is replaced as the estimate moves).
    model_of : callable
        ``model_of(k_e, b_e) -> LinearTeleopModel``: the prediction model (2.9) for an environment.
    weights_of : callable
        ``weights_of(u) -> (Q (3,), R (2,))``: the weights of a point ``u`` of the tuner's unit cube.
    u_0 : (d,) array_like
        The weights' point at the start.
    theta_0 : (2,) array_like
        The prediction model's ``(k_e, b_e)`` at the start.
    settings : AdaptSettings, optional
    estimator : ContactEstimator, optional
        The online estimate (None: the environment is given through :meth:`jump_to`).
    policy : callable, optional
        ``policy(k_e) -> u``: the surrogate's weights for a stiffness (None: the weights stay at
        ``u_0``, only the model follows the estimate).

    Notes
    -----
    ``step(obs)`` takes ``obs = [x_l, xd_l, x_f, xd_f, f_h, f_e]`` (6,): the MPC's observation and
    the measured environment force [Nm].
    """

    def __init__(
        self,
        mpc: TransparencyMPC,
        model_of: Callable[[float, float], LinearTeleopModel],
        weights_of: Callable[[np.ndarray], tuple[np.ndarray, np.ndarray]],
        u_0: object,
        theta_0: object,
        settings: AdaptSettings | None = None,
        estimator: ContactEstimator | None = None,
        policy: Callable[[float], np.ndarray] | None = None,
    ) -> None:
        self.mpc = mpc
        self.model_of, self.weights_of, self.policy = model_of, weights_of, policy
        self.settings = settings or AdaptSettings()
        self.estimator = estimator
        self._n_update = max(1, int(round(self.settings.update_period / mpc.model.Ts)))
        self._weights = np.zeros(5)
        self.u_0 = as_array("u_0", u_0)
        self.theta_0 = as_array("theta_0", theta_0, (2,))
        check_positive("theta_0[0]", float(self.theta_0[0]))
        self.reset()

    def reset(self) -> None:
        """Back to ``u_0`` and ``theta_0``, the estimator emptied; their problem prepared (it lands at
        the next step; build the MPC with ``weights_of(u_0)`` and ``model_of(*theta_0)`` so that
        the steps before it lands, if any, solve the same problem)."""
        self.u = self.u_0.copy()
        self.theta = self.theta_0.copy()
        self.u_target, self.theta_target = self.u.copy(), self.theta.copy()
        self.k_queried = float(self.theta_0[0])
        self._request: tuple[float, float] | None = None
        self._query = False
        self.n_steps, self._last_update = 0, -(10**9)
        self.n_queries = 0
        self.problems: list[PreparedProblem] = []
        if self.estimator is not None:
            self.estimator.reset(self.theta_0)
        self.mpc.reset()
        self._prepare()
        self._k_hat, self._b_hat = float(self.theta[0]), float(self.theta[1])
        self._set_diagnostics(True, False, 0.0)

    # ------------------------------------------------------------------ hot path
    def step(self, obs: object) -> np.ndarray:
        """One period: the estimate updated from the measured contact, then the MPC's command.

        Parameters
        ----------
        obs : (6,) array
            ``[x_l, xd_l, x_f, xd_f, f_h, f_e]`` [rad, rad/s, rad, rad/s, Nm, Nm].

        Returns
        -------
        (2,) array
            ``u = [f_l, f_f]`` [Nm].
        """
        obs = np.asarray(obs, dtype=float)
        if obs.shape != (6,):
            raise ShapeError("observation", f"expected [x_l, xd_l, x_f, xd_f, f_h, f_e] (6,), got {obs.shape}")
        if self.estimator is not None:
            est = self.estimator.update(float(obs[2]), float(obs[3]), float(obs[5]))
            self._k_hat, self._b_hat = est.k_e, est.b_e
            s, k = self.settings, est.k_e
            if abs(k - self.k_queried) > s.requery_fraction * self.k_queried:
                self._request, self._query = (k, est.b_e), True
            elif abs(k - self.theta_target[0]) > s.model_fraction * self.theta_target[0]:
                self._request = (k, est.b_e)
        u = self.mpc.step(obs[:5])
        self.n_steps += 1
        d = self.mpc.diagnostics
        self._set_diagnostics(d.ok, d.fallback, d.solve_time_us, d.swapped)
        return u

    def _set_diagnostics(self, ok: bool, fallback: bool, solve_time_us: float, swapped: bool = False) -> None:
        p = self.mpc.problem
        params = p.model.params
        self._weights[:3], self._weights[3:] = np.diag(p.Q), np.diag(p.R)
        self.diagnostics = ContextualDiagnostics(
            ok=ok, fallback=fallback, solve_time_us=solve_time_us, problem_id=p.id, swapped=swapped,
            weights=self._weights.copy(), k_hat=self._k_hat, b_hat=self._b_hat, k_model=params.k_e,
            b_model=params.b_e, distance=float(np.linalg.norm(self.u_target - self.u)), n_queries=self.n_queries,
            n_prepared=len(self.problems),
        )  # fmt: skip

    # ------------------------------------------------------------------ off the hot path
    def service(self) -> bool:
        """The slow part: answer a pending query, then move the weights and the model one update
        towards the target (at most once per ``update_period``). Returns whether a new problem was
        prepared."""
        if self._request is not None:
            (k, b), query = self._request, self._query
            self._request, self._query = None, False
            self.theta_target = np.array([k, b])
            if query:
                self.k_queried = k
                if self.policy is not None:
                    self.u_target = as_array("policy(k_e)", self.policy(k), self.u.shape)
                    self.n_queries += 1
        if self.n_steps - self._last_update < self._n_update or self._at_target() or not self.landed:
            return False
        s = self.settings
        dt = self._n_update * self.mpc.model.Ts
        self.u = _toward(self.u, self.u_target, s.rate * dt)
        log_target = np.log10(self.theta_target[:1])
        log_k = _toward(np.log10(self.theta[:1]), log_target, s.model_rate * dt)[0]
        if log_k == log_target[0]:  # arrived: exactly the target (no round-off)
            self.theta = self.theta_target.copy()
        else:
            k_0, k_1 = self.theta[0], self.theta_target[0]
            b = self.theta[1] + (10.0**log_k - k_0) / (k_1 - k_0) * (self.theta_target[1] - self.theta[1])
            self.theta = np.array([10.0**log_k, b])
        self._prepare()
        return True

    def jump_to(self, k_e: float, b_e: float, u: object) -> None:
        """Apply an environment and a weights' point at once (no rate limit): the problem is prepared
        now and swapped in at the next step.

        Parameters
        ----------
        k_e, b_e : float
            The prediction model's environment [Nm/rad, Nm s/rad].
        u : (d,) array_like
            The weights' point in the tuner's unit cube.
        """
        self.theta = self.theta_target = np.array([float(k_e), float(b_e)])
        self.u = self.u_target = as_array("u", u, self.u.shape)
        self.k_queried = float(k_e)
        self._prepare()

    @property
    def landed(self) -> bool:
        """Whether the last problem prepared is the one in use (the next waits for it, so that the
        rate holds between the problems the steps solve, whichever ``rebuild`` mode builds them)."""
        return self.mpc.problem.model is self.problems[-1].model

    def _at_target(self) -> bool:
        return bool(np.array_equal(self.u, self.u_target) and np.array_equal(self.theta, self.theta_target))

    def _prepare(self) -> None:
        Q, R = self.weights_of(self.u)
        k, b = float(self.theta[0]), float(self.theta[1])
        model = self.model_of(k, b)
        self.problems.append(PreparedProblem(self.n_steps, self.u.copy(), np.asarray(Q), np.asarray(R), k, b, model))
        self.mpc.set_weights(Q, R, model=model)  # the new problem is condensed with this model
        self._last_update = self.n_steps


def _toward(a: np.ndarray, b: np.ndarray, max_step: float) -> np.ndarray:
    """``a`` moved towards ``b`` along the straight line by at most ``max_step`` (Euclidean)."""
    gap = b - a
    dist = float(np.linalg.norm(gap))
    return b.copy() if dist <= max_step else a + gap * (max_step / dist)
