"""Simulated truth of the 1-DoF teleoperation system (leader, follower, environment, human).

The truth is integrated in continuous time by fixed-step RK4 under a
zero-order-hold command; it is a separate object from the controller's
prediction model, so that parameter errors, friction, sensor quantisation and
noise and actuator saturation can be switched on independently.

Truth dynamics, with ``f_h(t)`` the operator's force and ``f_e`` from (2.5):

    m_l xdd_l = f_l + f_h - b_l xd_l + f_fric,l(xd_l)
    m_f xdd_f = f_f + f_e - b_f xd_f + f_fric,f(xd_f)

Friction is a smooth Stribeck model (see :class:`Friction`).
"""

from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

from bilateral.errors import InputError
from bilateral.models.teleop1dof import TeleopParams
from bilateral.sim.kernels import rk4_teleop1dof, sum_of_sines_at_stages
from bilateral.validation import check_integer_multiple, check_positive
from bilateral.world.environment import SpringDamperEnvironment
from bilateral.world.operator import ForceSignal, SumOfSines

__all__ = ["Friction", "SensorModel", "TeleopSystem1DoF"]


@dataclass(frozen=True)
class Friction:
    """Friction on one robot beyond the modelled viscous term ``b``.

    ``f = -b v - (F_c + (F_s - F_c) exp(-(v / v_s)^2)) tanh(v / v_eps)``

    The Coulomb level ``F_c`` and the static (breakaway) level ``F_s >= F_c`` are
    smoothed by ``tanh`` with velocity ``v_eps`` so that the fixed-step integrator
    stays well posed; ``v_s`` is the Stribeck velocity. Units N (or Nm), m/s (or rad/s).

    Attributes
    ----------
    viscous : float
        Extra viscous coefficient ``b`` [N s/m], >= 0.
    coulomb : float
        Coulomb level ``F_c`` [N], >= 0.
    static : float
        Breakaway level ``F_s`` [N], 0 or >= ``coulomb``.
    stribeck_velocity : float
        ``v_s`` [m/s], > 0.
    smoothing_velocity : float
        ``v_eps`` [m/s], > 0.
    """

    viscous: float = 0.0
    coulomb: float = 0.0
    static: float = 0.0
    stribeck_velocity: float = 0.01
    smoothing_velocity: float = 0.002

    def __post_init__(self) -> None:
        for name in ("viscous", "coulomb", "static"):
            check_positive(name, getattr(self, name), allow_zero=True)
        check_positive("stribeck_velocity", self.stribeck_velocity)
        check_positive("smoothing_velocity", self.smoothing_velocity)
        if self.static and self.static < self.coulomb:
            raise InputError("static", "must be >= coulomb (or 0)")

    @property
    def active(self) -> bool:
        """Whether any friction term is non-zero."""
        return bool(self.viscous or self.coulomb or self.static)

    def force(self, v: float) -> float:
        """Friction force [N] at velocity ``v``."""
        f_s = max(self.static, self.coulomb)
        level = self.coulomb + (f_s - self.coulomb) * math.exp(-((v / self.stribeck_velocity) ** 2))
        return -self.viscous * v - level * math.tanh(v / self.smoothing_velocity)


class SensorModel:
    """What the controller measures.

    Positions pass through an encoder of resolution ``position_resolution``
    (0: ideal). With an encoder, velocities are the backward difference of the
    quantised positions through a first-order low-pass filter of cut-off
    ``velocity_cutoff_hz`` (the filter is discretised exactly); without one they
    are exact. Forces get Gaussian noise of standard deviation ``force_noise_std``;
    :meth:`read` adds each load cell's offset ``force_bias`` and returns what was
    measured ``delay`` periods earlier (transport and computation latency).

    Parameters
    ----------
    Ts : float
        Sampling period [s].
    rng : numpy.random.Generator
        Source of the force-sensor noise.
    position_resolution : float
        Encoder resolution [m], >= 0 (0: ideal positions and velocities).
    velocity_cutoff_hz : float
        Cut-off of the velocity filter [Hz], > 0.
    force_noise_std : float
        Standard deviation of the force noise [N], >= 0.
    force_bias : (2,) tuple of float
        Constant offset [N] of the leader's load cell (``f_h``) and the follower's (``f_e``).
    delay : int
        Measurement delay in periods ``Ts``, >= 0.
    """

    def __init__(
        self,
        Ts: float,
        rng: np.random.Generator,
        position_resolution: float = 0.0,
        velocity_cutoff_hz: float = 100.0,
        force_noise_std: float = 0.0,
        force_bias: tuple[float, float] = (0.0, 0.0),
        delay: int = 0,
    ) -> None:
        self.Ts = Ts
        self.rng = rng
        self.res = check_positive("position_resolution", position_resolution, allow_zero=True)
        self.force_noise_std = check_positive("force_noise_std", force_noise_std, allow_zero=True)
        cutoff = check_positive("velocity_cutoff_hz", velocity_cutoff_hz)
        bias = tuple(float(b) for b in force_bias)
        if len(bias) != 2 or not all(math.isfinite(b) for b in bias):
            raise InputError("force_bias", f"needs two finite offsets (leader, follower), got {force_bias!r}")
        if isinstance(delay, bool) or not isinstance(delay, int) or delay < 0:
            raise InputError("delay", f"must be a whole number of periods >= 0, got {delay!r}")
        self.force_bias: tuple[float, float] = (bias[0], bias[1])
        self.delay = delay
        self._alpha = 1.0 - math.exp(-2.0 * math.pi * cutoff * Ts)
        self._prev: list[float] | None = None
        self._vel = [0.0, 0.0]
        self._queue: deque[tuple[float, ...]] = deque(maxlen=delay + 1)

    def reset(self) -> None:
        """Forget the previous samples: the velocity filter and the delay line restart at the next measurement."""
        self._prev = None
        self._vel = [0.0, 0.0]
        self._queue.clear()

    def quantise(self, x: float) -> float:
        """Position ``x`` [m] rounded to the encoder resolution (unchanged without an encoder)."""
        return round(x / self.res) * self.res if self.res > 0.0 else x

    def measure(self, x_l: float, v_l: float, x_f: float, v_f: float) -> tuple[float, float, float, float]:
        """Measured ``(x_l, xd_l, x_f, xd_f)``.

        Parameters
        ----------
        x_l, v_l, x_f, v_f : float
            True positions [m] and velocities [m/s] of the leader and the follower.
        """
        if self.res <= 0.0:
            return x_l, v_l, x_f, v_f
        q = [self.quantise(x_l), self.quantise(x_f)]
        if self._prev is None:
            self._vel = [v_l, v_f]  # the filter starts at the true velocity
        else:
            for i in range(2):
                raw = (q[i] - self._prev[i]) / self.Ts
                self._vel[i] += self._alpha * (raw - self._vel[i])
        self._prev = q
        return q[0], self._vel[0], q[1], self._vel[1]

    def force(self, f: float) -> float:
        """Measured force: ``f`` [N] plus one draw of the sensor noise."""
        if self.force_noise_std > 0.0:
            return f + self.force_noise_std * float(self.rng.standard_normal())
        return f

    def read(self, x_l: float, v_l: float, x_f: float, v_f: float, f_h: float, f_e: float) -> tuple[float, ...]:
        """What the controller receives now: ``(x_l, xd_l, x_f, xd_f, f_h, f_e)`` measured (:meth:`measure`,
        :meth:`force` and ``force_bias``) ``delay`` periods ago.

        Parameters
        ----------
        x_l, v_l, x_f, v_f, f_h, f_e : float
            The true positions [m], velocities [m/s] and the human's and the environment's forces [N].
        """
        m = (
            *self.measure(x_l, v_l, x_f, v_f),
            self.force(f_h) + self.force_bias[0],
            self.force(f_e) + self.force_bias[1],
        )
        if not self._queue:  # after a reset the sensors have read this value for the whole delay
            self._queue.extend([m] * self.delay)
        self._queue.append(m)
        return self._queue[0]


class TeleopSystem1DoF:
    """The simulated leader-follower-environment-human system.

    Parameters
    ----------
    params : TeleopParams
        True parameters (they may differ from the controller's model).
    Ts : float
        Control period [s].
    dt : float
        RK4 integration step [s]; ``Ts`` must be an integer multiple of it.
    sensors : SensorModel
    friction_l, friction_f : Friction
        Unmodelled friction on each robot.
    input_limit : float
        Actuator saturation ``|f_l|, |f_f| <= input_limit`` [N] (``inf``: none).
    """

    def __init__(
        self,
        params: TeleopParams,
        Ts: float,
        dt: float,
        sensors: SensorModel,
        friction_l: Friction = Friction(),
        friction_f: Friction = Friction(),
        input_limit: float = math.inf,
    ) -> None:
        Ts = check_positive("Ts", Ts)
        dt = check_positive("dt", dt)
        n_sub = check_integer_multiple("dt", Ts, dt)
        self.params = params
        self.env = SpringDamperEnvironment(params.k_e, params.b_e)
        self.Ts = Ts
        self.n_sub = n_sub
        self.dt = Ts / n_sub
        self.sensors = sensors
        self.friction_l = friction_l
        self.friction_f = friction_f
        self.input_limit = float(input_limit)
        self.f_h: ForceSignal = lambda t: 0.0
        self.t = 0.0
        self.t_start = 0.0
        self.state = [0.0, 0.0, 0.0, 0.0]
        self._f_h_now: tuple[float, float] | None = None  # (t, the operator's force at t), from observe
        z = np.zeros(1)  # the compiled RK4 loaded now, not in the first (timed) period
        rk4_teleop1dof(0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0, 1.0, 1.0, 1.0, 1.0, 1.0, 1.0, z)
        sum_of_sines_at_stages(z, 0.0, 1.0, 0, 0.0, z, z, z, 0.0)

    def reset(self, state: tuple[float, float, float, float] = (0.0, 0.0, 0.0, 0.0), t: float = 0.0) -> None:
        """Put the robots at rest (or in ``state = (x_l, xd_l, x_f, xd_f)``) at time ``t``."""
        self.state = [float(s) for s in state]
        self.t = float(t)
        self._f_h_now = None
        self.sensors.reset()

    def set_operator(self, signal: ForceSignal, t_start: float | None = None) -> None:
        """Let the human apply ``signal(t - t_start)`` from now on."""
        self.f_h = signal
        self.t_start = self.t if t_start is None else t_start
        self._f_h_now = None

    def human_force(self, t: float) -> float:
        """The operator's force [N] at time ``t`` [s]."""
        return self.f_h(t - self.t_start)

    def _deriv(self, t: float, s: list[float], f_l: float, f_f: float) -> tuple[float, float, float, float]:
        p = self.params
        x_l, v_l, x_f, v_f = s
        acc_l = f_l + self.human_force(t) - p.b_l * v_l
        acc_f = f_f - self.env.k_e * x_f - self.env.b_e * v_f - p.b_f * v_f
        if self.friction_l.active:
            acc_l += self.friction_l.force(v_l)
        if self.friction_f.active:
            acc_f += self.friction_f.force(v_f)
        return v_l, acc_l / p.m_l, v_f, acc_f / p.m_f

    def saturate(self, u: np.ndarray) -> tuple[float, float]:
        """The command ``u = [f_l, f_f]`` [N] clipped to ``+-input_limit``."""
        lim = self.input_limit
        return (min(max(float(u[0]), -lim), lim), min(max(float(u[1]), -lim), lim))

    integrator = "compiled"
    """``"compiled"``: :func:`~bilateral.sim.kernels.rk4_teleop1dof` integrates the period where it
    applies (no friction, a :class:`~bilateral.world.environment.SpringDamperEnvironment`), the
    same RK4 as the reference; ``"numpy"``: the plain-Python reference, always."""

    def advance(self, u: np.ndarray) -> None:
        """Hold the saturated command ``u (2,)`` [N] for one period (RK4, ``Ts / dt`` sub-steps)."""
        f_l, f_f = self.saturate(u)
        if self.integrator not in ("compiled", "numpy"):
            raise InputError("integrator", f"must be 'compiled' or 'numpy', got {self.integrator!r}")
        fast = self.integrator == "compiled" and type(self.env) is SpringDamperEnvironment
        if fast and not (self.friction_l.active or self.friction_f.active):
            self._advance_compiled(f_l, f_f)
        else:
            self._advance_reference(f_l, f_f)
        self.t = self.t + self.Ts

    def _advance_compiled(self, f_l: float, f_f: float) -> None:
        """The reference RK4 in one compiled call, the operator's force evaluated beforehand at the
        ``2 n_sub + 1`` instants the reference visits (into an array kept between periods; a sum of
        sines compiled too)."""
        n, h, t = self.n_sub, self.dt, self.t
        f_h = getattr(self, "_f_h_at", None)
        if f_h is None or len(f_h) != 2 * n + 1:
            f_h = self._f_h_at = np.empty(2 * n + 1)
        sig = self.f_h
        if type(sig) is SumOfSines:
            sines = getattr(self, "_sines", None)
            if sines is None or sines[0] is not sig:
                arrays = (np.array(v, dtype=float) for v in (sig.amplitudes, sig.frequencies, sig.phases))
                sines = self._sines = (sig, *arrays, float(sig.ramp))
            sum_of_sines_at_stages(f_h, t, h, n, float(self.t_start), *sines[1:])
        else:
            for j in range(n):
                f_h[2 * j] = self.human_force(t)
                f_h[2 * j + 1] = self.human_force(t + 0.5 * h)
                t += h
            f_h[2 * n] = self.human_force(t)
        p, e, s = self.params, self.env, self.state
        coef = (float(p.m_l), float(p.b_l), float(p.m_f), float(p.b_f), float(e.k_e), float(e.b_e))
        self.state = list(rk4_teleop1dof(s[0], s[1], s[2], s[3], f_l, f_f, h, n, *coef, f_h))

    def _advance_reference(self, f_l: float, f_f: float) -> None:
        h = self.dt
        s = self.state
        t = self.t
        for _ in range(self.n_sub):
            k1 = self._deriv(t, s, f_l, f_f)
            s2 = [s[i] + 0.5 * h * k1[i] for i in range(4)]
            k2 = self._deriv(t + 0.5 * h, s2, f_l, f_f)
            s3 = [s[i] + 0.5 * h * k2[i] for i in range(4)]
            k3 = self._deriv(t + 0.5 * h, s3, f_l, f_f)
            s4 = [s[i] + h * k3[i] for i in range(4)]
            k4 = self._deriv(t + h, s4, f_l, f_f)
            s = [s[i] + h / 6.0 * (k1[i] + 2.0 * k2[i] + 2.0 * k3[i] + k4[i]) for i in range(4)]
            t += h
        self.state = s

    def observe(self) -> np.ndarray:
        """Measured state ``[x_l, xd_l, x_f, xd_f, f_h] (5,)`` for the controller."""
        s = self.state
        self._f_h_now = (self.t, self.human_force(self.t))  # signals() reports the same force
        x_l, v_l, x_f, v_f, self._f_h_meas, self._f_e_meas = self.sensors.read(
            s[0], s[1], s[2], s[3], self._f_h_now[1], self.env.force(s[2], s[3])
        )
        self._meas = (x_l, v_l, x_f, v_f)
        return np.array([x_l, v_l, x_f, v_f, self._f_h_meas])

    def signals(self) -> dict[str, float | np.ndarray]:
        """True state and forces, plus the measured environment force (call after ``observe``)."""
        x_l, v_l, x_f, v_f = self.state
        now = self._f_h_now
        return {
            "t": self.t,
            "x_true": np.array(self.state),
            "f_h": now[1] if now is not None and now[0] == self.t else self.human_force(self.t),
            "f_e": self.env.force(x_f, v_f),
            "f_e_meas": self._f_e_meas,
        }
