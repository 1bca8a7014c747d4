"""Variable impedance control for multi-DoF bilateral teleoperation, (4.3)-(4.8).

Imposed behaviours (4.3)-(4.4):

    leader:    M_l xdd_l + (D_l + C_l) xd_l + K_l (x_l - x_l^r) = f_h + f_e,   M_l = H_l
    follower:  M_f (xdd_f - xdd_f^r) + D_f (xd_f - xd_f^r) + K_f (x_f - x_f^r) = f_e

implemented by the task-space actuator forces (4.5)-(4.8):

    f_l = g_l + f_e - D_l xd_l - K_l (x_l - x_l^r)
    f_f = C_f xd_f + g_f - f_e + H_f (xdd_f^r - M_f^-1 (D_f (xd_f - xd_f^r) + K_f (x_f - x_f^r) - f_e))

When the robot models report their own viscous friction (``TaskSpaceTerms.D``),
the follower law adds ``D_f,dev xd_f`` so that (4.4) still holds, and the leader,
which leaves it in place, passes it to the filter as dissipation
(``PassivitySettings.device_damping``).

The leader runs in force-reflection mode by default (``K_l^d = D_l^d = 0``). The
impedance, references and the leader's extra damping come from a
:class:`~bilateral.control.impedance.passivity.PassivityFilter`. The controller needs the
robots' task-space terms (``H``, ``C``, ``g``, ``J``), which the caller's own
robot models provide; it never integrates anything itself.

Compiled step. By default (``compiled=True``) a period runs, after the desired-impedance
profile, as three compiled calls with preallocated scratch space
(:mod:`~bilateral.control.impedance.vic_kernel`): the storage and the energy layer's
observers, the filter's own kernel, then both laws, the layer's passivity controller and the
joint torques, with the arithmetic of the Python path (``compiled=False``, kept as the
reference that the tests and ``bilateral bench vic`` compare against; the two agree to
round-off).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import NamedTuple

import numpy as np

from bilateral.control.energy import held_damping_limit
from bilateral.control.impedance.compiled import CompiledStep
from bilateral.control.impedance.layer import EnergyLayer, SampleInterval
from bilateral.control.impedance.passivity import PassivityFilter, PassivityInput, PassivitySettings
from bilateral.errors import InputError
from bilateral.models.robot3dof import TaskSpaceTerms
from bilateral.validation import check_positive

ImpedanceProfile = Callable[[np.ndarray, float], tuple[np.ndarray, np.ndarray]]
"""Map from the follower position ``x_f (m,)`` and time ``t`` [s] to the desired ``(K_f^d, D_f^d)``, each ``(m, m)``."""


@dataclass(frozen=True)
class VICSettings:
    """Settings of :class:`VariableImpedanceTeleop`.

    With ``passivity.damping_smoothing_hz > 0`` the injected force ``beta_5 xd_l`` passes
    through a critically damped second-order filter of that natural frequency before
    the leader applies it (section 5.2.4.3; 0: applied as computed). With
    ``passivity.device_damping`` the leader's own damping (from its model) counts as
    dissipation. With ``passivity.energy_layer`` (and the filter enabled) the measured-energy
    layer of :mod:`~bilateral.control.impedance.layer` runs under the filter.

    Attributes
    ----------
    M_f : float
        Desired follower inertia ``M_f^d`` of (4.4) [kg], > 0.
    K_l : float
        The leader's desired stiffness ``K_l^d`` per axis [N/m], >= 0 (force reflection: 0).
    D_l : float
        The leader's desired damping ``D_l^d`` per axis [N s/m], >= 0 (force reflection: 0).
    passivity : PassivitySettings
        Settings of the passivity filter (4.23)-(4.34) and of the energy layer under it.
    """

    M_f: float = 0.3
    K_l: float = 0.0
    D_l: float = 0.0
    passivity: PassivitySettings = field(default_factory=PassivitySettings)

    def __post_init__(self) -> None:
        check_positive("M_f", self.M_f)
        check_positive("K_l", self.K_l, allow_zero=True)
        check_positive("D_l", self.D_l, allow_zero=True)


@dataclass(frozen=True)
class VICObservation:
    """What :meth:`VariableImpedanceTeleop.step` takes at one control period (``m`` task axes).

    Attributes
    ----------
    leader, follower : TaskSpaceTerms
        Task-space terms of the two robots at their measured states (from the caller's models):
        positions [m], velocities [m/s], ``H``, ``C xd``, ``g``, ``J``.
    f_e : (m,) array
        Measured environment force on the follower [N].
    t : float
        Time [s], passed to the impedance profile.
    beta4_limit : float or None
        Optional cap on ``beta_4`` for this step [1/s] (a two-site run's passivity controller,
        :mod:`~bilateral.control.impedance.delay`); ``None``: no cap.
    reference : tuple of two (m,) arrays, or None
        Optional external follower reference ``(x_f^r, xd_f^r)`` [m, m/s] for the end of this
        period that replaces the reference filter (4.26) (wave variables deliver the reference
        velocity themselves); ``None``: the filter's reference.
    leader_port_energy : float or None
        The leader's port energy booked at the leader's own site, cumulative [J] (a two-site run:
        that site knows the torque it held and for how long); the energy layer books its increments
        instead of observing the leader itself (:mod:`~bilateral.control.impedance.layer`).
        ``None``: the layer observes the leader from its terms.
    """

    leader: TaskSpaceTerms
    follower: TaskSpaceTerms
    f_e: np.ndarray
    t: float = 0.0
    beta4_limit: float | None = None
    reference: tuple[np.ndarray, np.ndarray] | None = None
    leader_port_energy: float | None = None


def leader_port_energy(obs: VICObservation) -> float | None:
    """``obs.leader_port_energy`` as a float, or None; a value that is not finite is refused by name."""
    e = obs.leader_port_energy
    if e is None:
        return None
    try:
        e = float(e)
    except (TypeError, ValueError):
        raise InputError("leader_port_energy", f"expected a number, got {type(e).__name__}") from None
    if not np.isfinite(e):
        raise InputError("leader_port_energy", f"is not finite ({e})")
    return e


class VICCommand(NamedTuple):
    """What :meth:`VariableImpedanceTeleop.step` returns: the actuator commands of both robots.

    Attributes
    ----------
    f_l : (m,) array
        The leader's task-space force (4.5)-(4.6) [N], gravity compensation included.
    f_f : (m,) array
        The follower's task-space force (4.7)-(4.8) [N], gravity compensation included.
    tau_l : (n,) array
        The leader's joint torques ``J_l' f_l`` [N m].
    tau_f : (n,) array
        The follower's joint torques ``J_f' f_f`` [N m].
    """

    f_l: np.ndarray
    f_f: np.ndarray
    tau_l: np.ndarray
    tau_f: np.ndarray


@dataclass(frozen=True, slots=True, kw_only=True)
class VICDiagnostics:
    """What happened in one ``step`` of :class:`VariableImpedanceTeleop` (task space, ``m`` axes).

    Attributes
    ----------
    beta : (n,) array
        The filter's gains ``[beta_1, beta_2, beta_3, beta_4, beta_5]`` (per-axis gains expand the first two).
    lam : (n,) array
        Their coefficients ``lambda_j`` of (4.33).
    omega, zeta, slack : float
        Dissipated power (4.32) [W] at the chosen gains, its uncontrolled part, the LP slack.
    K_f, K_f_desired, K_l : (m, m) arrays
        Filtered and desired follower stiffness, filtered leader stiffness [N/m].
    x_f_r, xd_f_r, xdd_f_r, x_l_r : (m,) arrays
        The filtered references [m, m/s, m/s^2].
    tank : float
        Energy-tank level [J].
    V : float
        Storage (4.11) at the observed state, before this step's filter update [J].
    f_l_felt : (m,) array
        The leader force without gravity compensation: what the operator feels [N].
    f_damping : (m,) array
        The injected damping force ``beta_5 xd_l`` as applied (after smoothing) [N].
    E_obs_leader, E_obs_follower : float
        Energy observed at the operator's and the environment's port since the reset [J]
        (:mod:`~bilateral.control.impedance.layer`; computed with the layer off too).
    observed_margin : float
        ``E_obs - (V - V_0)``: the observed counterpart of the passivity margin [J].
    modulated : float
        Energy [J] the layer's passivity controller planned to take out of the next period.
    alpha : float
        Damping [N s/m] of its second stage (after scaling the forces that deliver power).
    filter_time_us, controller_time_us : float
        Time of the filter (with the compiled step: of all its compiled calls, the layer and the
        laws included) and of the whole ``step`` [us].
    """

    beta: np.ndarray
    lam: np.ndarray
    omega: float
    zeta: float
    slack: float
    K_f: np.ndarray
    K_f_desired: np.ndarray
    K_l: np.ndarray
    x_f_r: np.ndarray
    xd_f_r: np.ndarray
    xdd_f_r: np.ndarray
    x_l_r: np.ndarray
    tank: float
    V: float
    f_l_felt: np.ndarray
    f_damping: np.ndarray
    E_obs_leader: float
    E_obs_follower: float
    observed_margin: float
    modulated: float
    alpha: float
    filter_time_us: float
    controller_time_us: float


def empty_diagnostics(n_gains: int, m: int) -> VICDiagnostics:
    """The record before the first step: every field zero.

    Parameters
    ----------
    n_gains : int
        Entries of ``beta`` and ``lam`` (5, more with per-axis gains).
    m : int
        Task-space axes.
    """
    zm, zmm, zg = np.zeros(m), np.zeros((m, m)), np.zeros(n_gains)
    return VICDiagnostics(
        beta=zg, lam=zg, omega=0.0, zeta=0.0, slack=0.0, K_f=zmm, K_f_desired=zmm, K_l=zmm, x_f_r=zm, xd_f_r=zm,
        xdd_f_r=zm, x_l_r=zm, tank=0.0, V=0.0, f_l_felt=zm, f_damping=zm, E_obs_leader=0.0, E_obs_follower=0.0,
        observed_margin=0.0, modulated=0.0, alpha=0.0, filter_time_us=0.0, controller_time_us=0.0,
    )  # fmt: skip


class VariableImpedanceTeleop:
    """Leader-follower VIC with the passivity filter (Algorithm 1 of the thesis).

    Parameters
    ----------
    profile : ImpedanceProfile
        The desired follower impedance as a function of the follower position and time.
    settings : VICSettings
    Ts : float
        Control period [s].
    m : int
        Task-space axes (and the robots' joints, with the compiled step).
    compiled : bool
        Run each period on the compiled kernels (the default); False runs the Python reference path.
    """

    def __init__(
        self,
        profile: ImpedanceProfile,
        settings: VICSettings | None = None,
        Ts: float = 0.002,
        m: int = 3,
        compiled: bool = True,
    ) -> None:
        settings = settings or VICSettings()
        self.profile = profile
        self.settings = settings
        self.m = m
        self.compiled = compiled
        self.filter = PassivityFilter(settings.passivity, Ts, m, compile_kernel=not compiled)
        self.Ts = self.filter.Ts
        self.diagnostics = empty_diagnostics(3 + 2 * m if settings.passivity.per_axis else 5, m)
        self._smooth = np.zeros((2, m))  # damping-force filter state: value and rate
        self._eye = np.eye(m)
        self._K_l_d = settings.K_l * self._eye
        self._D_l_d = settings.D_l * self._eye
        ps = settings.passivity
        self._layer_on = ps.energy_layer and ps.enabled
        self._layer = EnergyLayer(
            self.Ts,
            ps.tank_max if ps.tank else ps.reserve,
            ps.modulation_damping_max,
            ps.device_damping,
            ps.modulation_release,
            ps.modulation_scaling,
        )
        self._compiled: CompiledStep | None = None
        if compiled:
            self._compiled = CompiledStep(
                self.filter, settings.M_f, settings.K_l, settings.D_l, self._layer, self._layer_on,
                ps.device_damping, ps.damping_smoothing_hz,
            )  # fmt: skip
            self._compiled.reset(self.filter.tank)
        self._slices = self._output_slices()
        self._interval = SampleInterval()  # the time since the last step's sample (the layer's h)

    @property
    def layer(self) -> EnergyLayer:
        """The energy layer (:mod:`~bilateral.control.impedance.layer`): its observers, tank, margin and
        damping as of the last step (with the compiled step, a copy of the compiled states)."""
        if self._compiled is not None:
            return self._compiled.load_layer(self._layer)
        return self._layer

    def reset(self, x_l: np.ndarray, x_f: np.ndarray) -> None:
        """Start a new run with both robots at rest: the references at the other robot's position,
        the follower stiffness at its desired value at ``x_f``, the energy tank and the layer's
        observers at their initial state, the diagnostics cleared.

        Parameters
        ----------
        x_l, x_f : (m,) arrays
            The leader's and the follower's handle positions [m].
        """
        K_f, _ = self.profile(np.asarray(x_f, dtype=float), 0.0)
        self.filter.reset(x_l, x_f, self.settings.K_l * np.eye(self.m), K_f)
        self._smooth = np.zeros((2, self.m))
        self._interval = SampleInterval()
        self._layer.reset(self.filter.tank)
        if self._compiled is not None:
            self._compiled.reset(self.filter.tank)
        self.diagnostics = empty_diagnostics(self.diagnostics.beta.size, self.m)

    def step(self, obs: VICObservation) -> VICCommand:
        """One control period: the passivity filter (4.23)-(4.34), then the laws (4.5)-(4.8).

        Parameters
        ----------
        obs : VICObservation
            Both robots' task-space terms, the measured environment force [N] and the time [s].

        Returns
        -------
        VICCommand
            Both robots' task-space forces [N] (gravity included) and joint torques [N m].

        Raises
        ------
        InputError
            A measurement of the wrong shape or not finite, or a desired impedance that is not
            symmetric positive semi-definite, named by its field.
        """
        if not isinstance(obs, VICObservation):
            raise InputError("observation", f"expected a VICObservation, got {type(obs).__name__}")
        if self._compiled is not None:
            return self._step_compiled(obs)
        return self._step_reference(obs)

    def _step_compiled(self, obs: VICObservation) -> VICCommand:
        t0 = time.perf_counter()
        K_f_d, D_f_d = self.profile(obs.follower.x, obs.t)
        t1 = time.perf_counter()
        h = self._interval(obs.t)
        booked = leader_port_energy(obs)
        r, a = self._compiled.run(obs, K_f_d, D_f_d, self.Ts if h is None else h, booked)  # type: ignore[union-attr]
        t2 = time.perf_counter()
        beta, lam, K_f, K_l, x_f_r, xd_f_r, xdd_f_r, x_l_r, scalars, f_l, f_f, tau_l, tau_f, felt, f_damp = self._slices
        omega, slack, zeta, V, E_l, E_f, margin, modulated, alpha, tank = a[scalars].tolist()
        m = self.m
        self.diagnostics = VICDiagnostics(
            beta=r[beta], lam=r[lam], omega=omega, zeta=zeta, slack=slack, K_f=r[K_f].reshape(m, m),
            K_f_desired=K_f_d, K_l=r[K_l].reshape(m, m), x_f_r=r[x_f_r], xd_f_r=r[xd_f_r], xdd_f_r=r[xdd_f_r],
            x_l_r=r[x_l_r], tank=tank, V=V, f_l_felt=a[felt], f_damping=a[f_damp], E_obs_leader=E_l,
            E_obs_follower=E_f, observed_margin=margin, modulated=modulated, alpha=alpha,
            filter_time_us=(t2 - t1) * 1e6, controller_time_us=(time.perf_counter() - t0) * 1e6,
        )  # fmt: skip
        return VICCommand(a[f_l], a[f_f], a[tau_l], a[tau_f])

    def _output_slices(self) -> tuple[slice, ...]:
        """Where each diagnostics and command array sits in the filter's and the compiled step's output."""
        if self._compiled is None:
            return ()
        lay, o = self.filter.layout, self._compiled.out
        return (lay.beta, lay.lam, lay.K_f, lay.K_l, lay.x_f_r, lay.xd_f_r, lay.xdd_f_r, lay.x_l_r, o.scalars,
                o.f_l, o.f_f, o.tau_l, o.tau_f, o.f_l_felt, o.f_damping)  # fmt: skip

    def _step_reference(self, obs: VICObservation) -> VICCommand:
        """The Python path of :meth:`step` (``compiled=False``), the reference of the compiled kernel."""
        t0 = time.perf_counter()
        storage = self.storage(obs)
        L, F = obs.leader, obs.follower
        f_e = np.asarray(obs.f_e, dtype=float)
        # the filter names any measurement of the wrong shape, NaN or infinite, and any
        # desired matrix that is not symmetric positive semi-definite
        K_f_d, D_f_d = self.profile(F.x, obs.t)
        # a held damping force must not reverse the leader's velocity: beta_5 Ts <= m / 2
        damping_limit = held_damping_limit(L.H, self.Ts) if self._layer_on else 0.0
        z = PassivityInput(
            L.x,
            L.xd,
            F.x,
            F.xd,
            f_e,
            self._K_l_d,
            K_f_d,
            self._D_l_d,
            D_f_d,
            L.D if self.settings.passivity.device_damping else None,
            damping_limit if self._layer_on else None,
            obs.beta4_limit,
        )
        tank = self._layer.observe(L, F, storage, self._interval(obs.t), leader_port_energy(obs))
        if self._layer_on:  # the filter's budget is the observed tank (a debt when negative)
            self.filter.tank = tank
        # the follower law (4.7)-(4.8) runs on the reference state the storage (4.11) and omega
        # use: the one at this sample, accelerated by xdd_f^r over the period
        x_f_r, xd_f_r = self.filter.x_f_r, self.filter.xd_f_r
        t1 = time.perf_counter()
        out = self.filter.step(z)
        t2 = time.perf_counter()
        # (4.5)-(4.6): leader, M_l = H_l, D_l = D_l^d + beta_5 I (4.27)
        f_damp = out.beta[-1] * L.xd
        wn = 2.0 * np.pi * self.settings.passivity.damping_smoothing_hz
        if wn > 0.0:  # virtual mass-spring: y'' = wn^2 (f_damp - y) - 2 wn y', semi-implicit Euler
            Ts = self.Ts
            y, yd = self._smooth
            yd = (yd + Ts * wn * wn * (f_damp - y)) / (1.0 + 2.0 * wn * Ts)
            y = y + Ts * yd
            self._smooth = np.array([y, yd])
            f_damp = y
        f_l = L.g + f_e - self._D_l_d @ L.xd - f_damp - out.K_l @ (L.x - out.x_l_r)
        # (4.7)-(4.8): follower
        M_f = self.settings.M_f
        xdd_f_r = out.xdd_f_r
        if obs.reference is not None:  # the reference comes from outside: accelerate towards it
            x_ext, xd_ext = obs.reference
            xdd_f_r = (xd_ext - xd_f_r) / self.Ts
            self.filter.x_f_r, self.filter.xd_f_r = x_ext, xd_ext
        u_imp = xdd_f_r - (D_f_d @ (F.xd - xd_f_r) + out.K_f @ (F.x - x_f_r) - f_e) / M_f
        f_f = F.Cxd + F.g - f_e + F.H @ u_imp
        if F.D is not None:  # the follower's own damping is compensated, so that (4.4) holds
            f_f = f_f + F.D @ F.xd
        alpha = modulated = 0.0
        debt = -(tank + out.omega * self.Ts)  # the tank's level at the end of the period, as booked
        if self._layer_on:  # the passivity controller pays what the tank cannot
            df_l, modulated = self._layer.control(debt, f_l - L.g, L.xd, damping_limit)
            f_l, alpha = f_l + df_l, self._layer.alpha
        cmd = VICCommand(f_l, f_f, L.J.T @ f_l, F.J.T @ f_f)
        self._layer.hold(cmd.tau_l, cmd.tau_f)
        lay = self._layer
        t3 = time.perf_counter()
        self.diagnostics = VICDiagnostics(
            beta=out.beta, lam=out.lam, omega=out.omega, zeta=out.zeta, slack=out.slack, K_f=out.K_f,
            K_f_desired=K_f_d, K_l=out.K_l, x_f_r=out.x_f_r, xd_f_r=out.xd_f_r, xdd_f_r=out.xdd_f_r,
            x_l_r=out.x_l_r, tank=out.tank, V=storage, f_l_felt=f_l - L.g, f_damping=f_damp,
            E_obs_leader=lay.leader.energy, E_obs_follower=lay.follower.energy, observed_margin=lay.margin,
            modulated=modulated, alpha=alpha, filter_time_us=(t2 - t1) * 1e6, controller_time_us=(t3 - t0) * 1e6,
        )  # fmt: skip
        return cmd

    def storage(self, obs: VICObservation) -> float:
        """Storage ``V`` of (4.11) [J] with the filter's current states, at the observed state.

        Parameters
        ----------
        obs : VICObservation
            The robots' positions and velocities at which ``V`` is evaluated (the leader's
            inertia ``H`` included); nothing is changed.
        """
        f, L, F = self.filter, obs.leader, obs.follower
        e_l = L.x - f.x_l_r
        e_f = F.x - f.x_f_r
        ed_f = F.xd - f.xd_f_r
        return float(
            0.5 * L.xd @ L.H @ L.xd
            + 0.5 * e_l @ f.K_l @ e_l
            + 0.5 * self.settings.M_f * ed_f @ ed_f
            + 0.5 * e_f @ f.K_f @ e_f
        )
