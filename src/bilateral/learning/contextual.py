"""Contextual Bayesian optimisation (section 5.2.1): the context is an input of the GP.

Each observation is ``(phi, c) -> J``: the weights tried and the context they were tried in (for
the chapter-2 tuner, the environment's stiffness). One GP models ``J`` over the product of the
search space and the context space (both mapped to the unit cube), so what was learnt in one
environment informs the proposals in another. ``ask(c)`` maximises the UCB (2.26) over ``phi``
with the context held at ``c``; ``propose(c)`` is the zero-shot answer for a context never tried:
the minimiser of the posterior mean at ``c``.

The initial design (``n_initial`` points) is spent in the first context only; in every later
context the GP already has data, and its proposals start at once.

The online stage queries a trained surrogate, frozen: :class:`ContextualModel` holds the data and
the fitted hyperparameters (so loading it needs no new fit and answers the same), answers
``propose(c)`` as the optimiser did, and is saved to and loaded from a JSON file (no pickle). A
file records the boxes it was trained on; :meth:`ContextualModel.load` refuses one whose boxes
differ from the caller's.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bilateral.errors import InputError
from bilateral.jsonfile import write_json
from bilateral.learning.acquisition import UCB
from bilateral.learning.bo import BayesianOptimizer, BOSettings, Observation
from bilateral.learning.gp import GPPosterior, posterior_from_hyperparameters
from bilateral.learning.optimize import optimize_acquisition
from bilateral.learning.space import SearchSpace
from bilateral.validation import as_array

__all__ = ["ContextualModel", "ContextualOptimizer", "FixedContext"]

MODEL_FORMAT = "bilateral.contextual-gp/1"
"""The ``format`` tag of a saved :class:`ContextualModel`."""


@dataclass(frozen=True)
class FixedContext:
    """An acquisition over ``(u_phi, u_c)`` seen as a function of ``u_phi`` alone, at ``u_c``.

    Attributes
    ----------
    acquisition : UCB or SafeUCB
        Any acquisition with ``__call__`` and ``value_and_grad`` over the joint unit cube.
    u_c : (d_c,) array
        The context, in its unit cube.
    """

    acquisition: Any
    u_c: np.ndarray

    def __call__(self, U: np.ndarray) -> np.ndarray:
        return self.acquisition(np.hstack([U, np.tile(self.u_c, (len(U), 1))]))

    def value_and_grad(self, u: np.ndarray) -> tuple[float, np.ndarray]:
        """Value and gradient with respect to ``u (d,)`` alone, at the held context."""
        v, g = self.acquisition.value_and_grad(np.concatenate([u, self.u_c]))
        return v, g[: u.size]


class ContextualOptimizer(BayesianOptimizer):
    """:class:`~bilateral.learning.bo.BayesianOptimizer` over ``space`` with a context from
    ``contexts``.

    Parameters
    ----------
    space : SearchSpace
        The weights searched.
    contexts : SearchSpace
        Box of the context variables (e.g. the environment stiffness [N/m]).
    settings : BOSettings
        Settings of the optimiser.
    rng : numpy.random.Generator
        The only source of randomness.
    """

    def __init__(
        self, space: SearchSpace, contexts: SearchSpace, settings: BOSettings, rng: np.random.Generator
    ) -> None:
        super().__init__(space, settings, rng)
        self.contexts = contexts
        self.context_values: list[np.ndarray] = []

    def _u_context(self, c: object) -> np.ndarray:
        c = as_array("context", c, (self.contexts.dim,))
        if np.any(c < self.contexts.low) or np.any(c > self.contexts.high):
            raise InputError(
                "context", f"{c} lies outside the context bounds [{self.contexts.low}, {self.contexts.high}]"
            )
        return self.contexts.to_unit(c)

    def _maximise(self, acq: Any, u_c: np.ndarray, box: tuple[np.ndarray, np.ndarray] | None = None) -> np.ndarray:
        s = self.settings
        fixed = FixedContext(acq, u_c)
        X = self._data()[0]
        opt = optimize_acquisition(
            fixed,
            fixed.value_and_grad,
            self.space.dim,
            self.rng,
            s.n_candidates,
            s.n_starts,
            X[:, : self.space.dim],
            box,
        )
        return self.space.from_unit(opt.x)

    def ask(self, context: object = None) -> np.ndarray:
        """Weights to try next in ``context``."""
        s = self.settings
        u_c = self._u_context(context)
        if self.n_observed < s.n_initial:
            self._pending_beta = None
            return self.space.from_unit(self.initial_point())
        post = self.fit()
        return self._maximise(self.acquisition(post, self.n_observed), u_c, self.trust_box(post, u_c))

    def tell(self, phi: object, value: float, failed: bool = False, context: object = None) -> Observation:
        """Record that ``phi`` tried in ``context`` gave ``value``.

        Parameters
        ----------
        phi : (d,) array_like
            The weights tried.
        value : float
            The metric observed.
        failed : bool
            Whether the trial failed (aborted, or hit the metric cap).
        context : (d_c,) array_like
            The context of the trial, inside the context bounds.
        """
        u_c = self._u_context(context)
        obs = super().tell(phi, value, failed)
        # the GP sees the weights and the context side by side
        obs = Observation(np.concatenate([obs.u, u_c]), obs.phi, obs.value, obs.beta, obs.failed)
        self.observations[-1] = obs
        self.context_values.append(as_array("context", context, (self.contexts.dim,)))
        return obs

    def propose(self, context: object) -> tuple[np.ndarray, float]:
        """The zero-shot answer in ``context`` and the metric predicted for it there: with
        ``settings.answer = "posterior"`` the minimiser of the posterior mean at ``context``;
        otherwise the weights, among those tried (in any context), with the lowest posterior mean
        at ``context`` (no extrapolation to weights never run)."""
        u_c = self._u_context(context)
        post = self.fit()
        if self.settings.answer != "posterior":
            k, mean = self.lowest_mean(post, u_c)
            return self.observations[k].phi, self._untransform(mean)
        phi = self._maximise(UCB(post, 0.0), u_c)
        u = np.concatenate([self.space.to_unit(phi), u_c])
        return phi, self._untransform(float(post.predict(u[None, :])[0][0]))


def _space_dict(space: SearchSpace) -> dict[str, Any]:
    return {"low": space.low.tolist(), "high": space.high.tolist(), "warp": list(space.warp),
            "log_resolution": space.log_resolution}  # fmt: skip


def _space_from(d: dict[str, Any]) -> SearchSpace:
    return SearchSpace(np.array(d["low"], dtype=float), np.array(d["high"], dtype=float), tuple(d["warp"]),
                       float(d["log_resolution"]))  # fmt: skip


def _same_space(a: SearchSpace, b: SearchSpace) -> bool:
    return (a.dim == b.dim and a.warp == b.warp and math.isclose(a.log_resolution, b.log_resolution)
            and np.allclose(a.low, b.low, rtol=1e-12, atol=0) and np.allclose(a.high, b.high, rtol=1e-12, atol=0))  # fmt: skip


@dataclass(frozen=True)
class ContextualModel:
    """A trained contextual surrogate, frozen: what the online stage of section 5.2.1 queries.

    Attributes
    ----------
    space, contexts : SearchSpace
        The box of the points searched (``d`` dimensions) and of the contexts (``d_c``).
    X : (n, d) array
        The points tried (in ``space``, not the unit cube).
    C : (n, d_c) array
        The context each was tried in.
    values : (n,) array
        The metric observed.
    variance, length_scales, noise : float, (d + d_c,) array, float
        The fitted GP's hyperparameters (:class:`~bilateral.learning.gp.GPPosterior`).
    objective_transform, answer : str
        As in :class:`~bilateral.learning.bo.BOSettings`: what the GP models and which answer
        :meth:`propose` gives.
    meta : dict
        What else the trainer records (JSON values), e.g. the weight bounds behind ``space``.
    posterior : GPPosterior
        The GP conditioned on the data (derived).
    """

    space: SearchSpace
    contexts: SearchSpace
    X: np.ndarray
    C: np.ndarray
    values: np.ndarray
    variance: float
    length_scales: np.ndarray
    noise: float
    objective_transform: str = "log"
    answer: str = "evaluated"
    meta: dict[str, Any] = field(default_factory=dict)
    posterior: GPPosterior = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        n, d, d_c = len(self.values), self.space.dim, self.contexts.dim
        X = as_array("X", self.X, (n, d))
        C = as_array("C", self.C, (n, d_c))
        y = as_array("values", self.values, (n,))
        if n == 0:
            raise InputError("values", "a model needs at least one observation")
        if self.objective_transform == "log":
            if np.any(y <= 0):
                raise InputError("values", "the log transform needs positive metrics")
            y = np.log(np.maximum(y, 1e-12))
        U = np.hstack([self.space.to_unit(X), self.contexts.to_unit(C)])
        y_std = float(np.std(y)) or 1.0
        post = posterior_from_hyperparameters(U, y, float(self.variance), np.asarray(self.length_scales, dtype=float),
                                              float(self.noise), float(np.mean(y)), y_std)  # fmt: skip
        object.__setattr__(self, "posterior", post)

    @classmethod
    def from_optimizer(cls, bo: ContextualOptimizer, meta: dict[str, Any] | None = None) -> ContextualModel:
        """The surrogate of ``bo`` fitted once to everything it was told (draws from ``bo.rng``).

        Parameters
        ----------
        bo : ContextualOptimizer
            The tuner, after its trials.
        meta : dict, optional
            Recorded with the model (JSON values).
        """
        post = bo.fit()
        s = bo.settings
        return cls(bo.space, bo.contexts, np.array([o.phi for o in bo.observations]), np.array(bo.context_values),
                   np.array([o.value for o in bo.observations]), post.variance, np.asarray(post.length_scales),
                   post.noise, s.objective_transform, s.answer, dict(meta or {}))  # fmt: skip

    def _u_context(self, c: object) -> np.ndarray:
        c = as_array("context", c, (self.contexts.dim,))
        return self.contexts.to_unit(np.clip(c, self.contexts.low, self.contexts.high))

    def _untransform(self, value: float) -> float:
        return float(np.exp(value)) if self.objective_transform == "log" else float(value)

    def predict(self, x: object, context: object) -> float:
        """The metric predicted for the point ``x (d,)`` in ``context (d_c,)`` (the posterior
        median with the log transform)."""
        u = np.concatenate([self.space.to_unit(as_array("x", x, (self.space.dim,))), self._u_context(context)])
        return self._untransform(float(self.posterior.predict(u[None, :])[0][0]))

    def propose(self, context: object, rng: np.random.Generator | None = None) -> tuple[np.ndarray, float]:
        """The answer at ``context`` (clipped into the context box) and the metric predicted there:
        with ``answer = "posterior"`` the minimiser of the posterior mean (multi-start L-BFGS-B,
        candidates from ``rng``, default seeded by 0, so that the same context gives the same
        answer); otherwise the point tried (in any context) with the lowest posterior mean there.

        Returns
        -------
        x : (d,) array
            The point, in ``space``.
        predicted : float
        """
        u_c = self._u_context(context)
        U = self.posterior.X[:, : self.space.dim]
        if self.answer != "posterior":
            mean = self.posterior.predict(np.hstack([U, np.tile(u_c, (len(U), 1))]))[0]
            k = int(np.argmin(mean))
            return self.X[k].copy(), self._untransform(float(mean[k]))
        fixed = FixedContext(UCB(self.posterior, 0.0), u_c)
        opt = optimize_acquisition(fixed, fixed.value_and_grad, self.space.dim, rng or np.random.default_rng(0),
                                   500, 5, U)  # fmt: skip
        return self.space.from_unit(opt.x), self._untransform(opt.value)

    def to_dict(self) -> dict[str, Any]:
        """Plain data of the model (what :meth:`save` writes)."""
        return {"format": MODEL_FORMAT, "space": _space_dict(self.space), "contexts": _space_dict(self.contexts),
                "X": self.X.tolist(), "C": self.C.tolist(), "values": self.values.tolist(),
                "variance": self.variance, "length_scales": np.asarray(self.length_scales).tolist(),
                "noise": self.noise, "objective_transform": self.objective_transform, "answer": self.answer,
                "meta": self.meta}  # fmt: skip

    def save(self, path: str | Path) -> Path:
        """Write the model to the JSON file ``path``; returns the path."""
        write_json(Path(path), self.to_dict())
        return Path(path)

    @classmethod
    def load(
        cls, path: str | Path, field_name: str = "model_file", space: SearchSpace | None = None
    ) -> ContextualModel:
        """Read a model saved by :meth:`save`.

        Parameters
        ----------
        path : str or Path
            The file.
        field_name : str
            The name the errors give the file (the caller's key).
        space : SearchSpace, optional
            The box the caller searches: a model trained on another box is refused.

        Raises
        ------
        InputError
            Naming ``field_name``: no such file, not a model file, or trained on another box.
        """
        p = Path(path)
        if not p.is_file():
            raise InputError(field_name, f"no such model file: {str(path)!r}")
        try:
            d = json.loads(p.read_text())
            if d.get("format") != MODEL_FORMAT:
                raise InputError(
                    field_name, f"{str(path)!r} is not a contextual model file (format {d.get('format')!r})"
                )
            model = cls(_space_from(d["space"]), _space_from(d["contexts"]), np.array(d["X"], dtype=float),
                        np.array(d["C"], dtype=float), np.array(d["values"], dtype=float), float(d["variance"]),
                        np.array(d["length_scales"], dtype=float), float(d["noise"]), str(d["objective_transform"]),
                        str(d["answer"]), dict(d.get("meta", {})))  # fmt: skip
        except (ValueError, KeyError, TypeError, AttributeError) as exc:
            if isinstance(exc, InputError) and exc.field == field_name:
                raise
            raise InputError(field_name, f"{str(path)!r} cannot be read as a contextual model ({exc})") from None
        if space is not None and not _same_space(space, model.space):
            raise InputError(field_name, f"{str(path)!r} was trained on another search box "
                             f"(low {model.space.low.tolist()}, high {model.space.high.tolist()}, warp "
                             f"{list(model.space.warp)}) than this one (low {space.low.tolist()}, "
                             f"high {space.high.tolist()}, warp {list(space.warp)})")  # fmt: skip
        return model
