"""The uncertain affine teleoperation model of chapter 3, (3.4)-(3.9) and (B.1)-(B.4).

The environment parameters are written as offsets from the initial estimates,
``theta = [k_e - k_e^0, b_e - b_e^0]`` (3.2), and the Euler-discretised robot state
``x = [x_l, xd_l, x_f, xd_f]`` evolves as

    x+ = A_0 x + sum_p theta_p A_p x + B u + E f_h + d                       (3.5)-(3.9)

with the measured human force ``f_h`` as a known exogenous input and ``d`` an
additive disturbance. ``D_x(x) = [A_1 x, ..., A_p x]`` (3.8) makes the model affine
in ``theta``: ``x+ = A_0 x + D_x(x) theta + B u + E f_h + d``.

One object serves the tube MPC (prediction), the set-membership learner and the
LMS estimator (regression), and the simulated truth of the chapter-3 experiments.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba
import numpy as np

from bilateral.errors import ShapeError
from bilateral.models.teleop1dof import TeleopParams, continuous_matrices, discretize
from bilateral.validation import as_array

__all__ = ["UncertainAffineModel", "transition_terms_into"]


@numba.njit(cache=True, nogil=True)
def transition_terms_into(
    A_0: np.ndarray,
    A_theta: np.ndarray,
    B: np.ndarray,
    E: np.ndarray,
    x: np.ndarray,
    u: np.ndarray,
    f_h: float,
    x_next: np.ndarray,
    D: np.ndarray,
    r: np.ndarray,
) -> None:
    """Write ``D_x(x) = [A_1 x, ..., A_p x]`` (3.8) into ``D (n, p)`` and ``x+ - A_0 x - B u - E f_h``
    (3.39) into ``r (n,)``.

    Parameters
    ----------
    A_0, A_theta, B, E : (n, n), (p, n, n), (n, m), (n,) array
        The model (3.5)-(3.9).
    x, u, f_h, x_next : (n,) array, (m,) array, float, (n,) array
        One transition.
    D, r : (n, p), (n,) array
        Written in place.

    Notes
    -----
    No shape is checked here (a short array is read past its end):
    :meth:`UncertainAffineModel.transition_terms` checks them.
    """
    n, p, m = A_0.shape[0], A_theta.shape[0], B.shape[1]
    for i in range(n):
        for k in range(p):
            s = 0.0
            for j in range(n):
                s += A_theta[k, i, j] * x[j]
            D[i, k] = s
        s = 0.0
        for j in range(n):
            s += A_0[i, j] * x[j]
        t = 0.0
        for j in range(m):
            t += B[i, j] * u[j]
        r[i] = x_next[i] - s - (t + E[i] * f_h)


@dataclass(frozen=True)
class UncertainAffineModel:
    """``x+ = A_0 x + sum_p theta_p A_p x + B u + E f_h + d``.

    Attributes
    ----------
    A_0 : (n, n) array
        Dynamics at the initial estimates ``theta = 0``.
    A_theta : (p, n, n) array
        ``A_1 .. A_p``: the change of the dynamics per unit of each parameter offset.
    B : (n, m) array
        Control input matrix (``u = [f_l, f_f]`` [N]).
    E : (n,) array
        Input vector of the measured human force ``f_h`` [N].
    k_e0, b_e0 : float
        The initial estimates ``k_e^0`` [N/m] and ``b_e^0`` [N s/m] (3.58), for the
        environment force ``f_e = -(k_e^0 + theta_1) x_f - (b_e^0 + theta_2) xd_f``.
    """

    A_0: np.ndarray
    A_theta: np.ndarray
    B: np.ndarray
    E: np.ndarray
    k_e0: float = 0.0
    b_e0: float = 0.0

    def __post_init__(self) -> None:
        A_0 = as_array("A_0", self.A_0)
        A_t = as_array("A_theta", self.A_theta)
        B = as_array("B", self.B)
        E = as_array("E", self.E)
        n = A_0.shape[0]
        if A_0.shape != (n, n) or A_t.ndim != 3 or A_t.shape[1:] != (n, n) or B.ndim != 2 or B.shape[0] != n:
            raise ShapeError("model", f"A_0 {A_0.shape}, A_theta {A_t.shape} and B {B.shape} do not fit")
        if E.shape != (n,):
            raise ShapeError("E", f"expected shape ({n},), got {E.shape}")
        for name, value in (("A_0", A_0), ("A_theta", A_t), ("B", B), ("E", E)):
            object.__setattr__(self, name, value)

    @classmethod
    def from_params(cls, params: TeleopParams, Ts: float) -> UncertainAffineModel:
        """Matrices (B.1)-(B.4) for the parameters of table 3.1 and period ``Ts`` [s].

        ``params.k_e`` and ``params.b_e`` are the initial estimates ``k_e^0, b_e^0``.
        The 5-state model (2.7) with ``f_h`` as a state is Euler-discretised as (3.6);
        its ``f_h`` column becomes ``E``.
        """
        A_c, B_c, _ = continuous_matrices(params)
        A5, B5 = discretize(A_c, B_c, Ts, "euler")
        A_1 = np.zeros((4, 4))
        A_1[3, 2] = -Ts / params.m_f
        A_2 = np.zeros((4, 4))
        A_2[3, 3] = -Ts / params.m_f
        return cls(A5[:4, :4], np.stack([A_1, A_2]), B5[:4], A5[:4, 4].copy(), params.k_e, params.b_e)

    @property
    def n_x(self) -> int:
        """Number of states ``n`` (4 for the teleoperator)."""
        return self.A_0.shape[0]

    @property
    def n_theta(self) -> int:
        """Number of uncertain parameters ``p`` (2: stiffness and damping offsets)."""
        return self.A_theta.shape[0]

    def A(self, theta: np.ndarray) -> np.ndarray:
        """``A_theta = A_0 + sum_p theta_p A_p`` ``(n, n)`` for the offset ``theta`` ``(p,)``."""
        return self.A_0 + np.einsum("p,pij->ij", theta, self.A_theta)

    def D_x(self, x: np.ndarray) -> np.ndarray:
        """``D_x(x) = [A_1 x, ..., A_p x]`` (3.8), shape ``(n, p)``."""
        return np.einsum("pij,j->ip", self.A_theta, x)

    def residual(self, x: np.ndarray, u: np.ndarray, f_h: float, x_next: np.ndarray) -> np.ndarray:
        """``x+ - A_0 x - B u - E f_h``: what ``D_x(x) theta + d`` must explain, (3.39).

        Parameters
        ----------
        x : (n,) array
            State at step ``k`` [m, m/s, m, m/s].
        u : (m,) array
            Command held over the step [N].
        f_h : float
            Measured human force [N].
        x_next : (n,) array
            Measured state at step ``k + 1``.

        Returns
        -------
        (n,) array
        """
        return x_next - self.A_0 @ x - (self.B @ u + self.E * f_h)

    def transition_terms(
        self,
        x: np.ndarray,
        u: np.ndarray,
        f_h: float,
        x_next: np.ndarray,
        out: tuple[np.ndarray, np.ndarray] | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """``(D_x(x) (n, p), residual (n,))`` of one transition: all the learners need of it
        (:meth:`D_x`, :meth:`residual`), computed by the compiled :func:`transition_terms_into`.

        Parameters
        ----------
        x, u, f_h, x_next : (n,) array, (m,) array, float, (n,) array
            One transition: state, command [N], human force [N] and the measured successor state
            (float arrays).
        out : ((n, p) array, (n,) array), optional
            Buffers to write the two into (returned); new arrays when absent.

        Raises
        ------
        ShapeError
            Naming ``x``, ``u`` or ``x_next`` when its shape is not the model's.
        """
        n = self.n_x
        x, u, x_next = (np.asarray(v, dtype=float) for v in (x, u, x_next))
        for name, v, size in (("x", x, n), ("u", u, self.B.shape[1]), ("x_next", x_next, n)):
            if v.shape != (size,):  # (the kernel reads what it is given: checked here)
                raise ShapeError(name, f"expected shape ({size},), got {v.shape}")
        D, r = out if out is not None else (np.empty((n, self.n_theta)), np.empty(n))
        transition_terms_into(self.A_0, self.A_theta, self.B, self.E, x, u, float(f_h), x_next, D, r)
        return D, r

    def step(self, theta: np.ndarray, x: np.ndarray, u: np.ndarray, f_h: float, d: np.ndarray) -> np.ndarray:
        """The successor ``x+`` (3.5)-(3.9) for the parameter offset ``theta`` and disturbance ``d``.

        Parameters
        ----------
        theta : (p,) array
            Parameter offsets from the initial estimates [N/m, N s/m].
        x : (n,) array
            State [m, m/s, m, m/s].
        u : (m,) array
            Command [N].
        f_h : float
            Human force [N].
        d : (n,) array
            Additive disturbance.

        Returns
        -------
        (n,) array
        """
        return self.A(theta) @ x + self.B @ u + self.E * f_h + d

    def environment_force(self, theta: np.ndarray, x: np.ndarray) -> float:
        """``f_e = -(k_e^0 + theta_1) x_f - (b_e^0 + theta_2) xd_f`` [N] (2.5).

        ``theta`` ``(p,)`` is the parameter offset, ``x`` ``(n,)`` the state.
        """
        return float(-(self.k_e0 + theta[0]) * x[2] - (self.b_e0 + theta[1]) * x[3])
