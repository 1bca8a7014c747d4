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
(``count_leader_damping``).

The leader runs in force-reflection mode by default (``K_l^d = D_l^d = 0``). The
impedance, references and the leader's extra damping come from a
:class:`~bilateral.control.passivity.PassivityFilter`. The controller needs the
robots' task-space terms (``H``, ``C``, ``g``, ``J``), which the caller's own
robot models provide; it never integrates anything itself.
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Callable, NamedTuple

import numpy as np

from bilateral.control.passivity import PassivityFilter, PassivityInput, PassivityOutput, PassivitySettings
from bilateral.models.robot3dof import TaskSpaceTerms
from bilateral.validation import check_positive

ImpedanceProfile = Callable[[np.ndarray, float], tuple[np.ndarray, np.ndarray]]
"""Map from the follower position ``x_f (m,)`` and time ``t`` [s] to the desired ``(K_f^d, D_f^d)``, each ``(m, m)``."""


@dataclass(frozen=True)
class VICSettings:
    """Follower inertia ``M_f^d`` [kg], the leader's desired impedance (force reflection: zeros),
    the virtual mass-spring smoothing of the injected damping force (section 5.2.4.3), and
    whether the leader's own damping (from its model) counts as dissipation.

    ``damping_smoothing_hz > 0`` passes the injected force ``beta_5 xd_l`` through a
    critically damped second-order filter of that natural frequency before the
    leader applies it (0: applied as computed).
    """

    M_f: float = 0.3
    K_l: float = 0.0
    D_l: float = 0.0
    passivity: PassivitySettings = PassivitySettings()
    damping_smoothing_hz: float = 0.0
    count_leader_damping: bool = True

    def __post_init__(self) -> None:
        check_positive("impedance.M_f", self.M_f)
        check_positive("vic.K_l", self.K_l, allow_zero=True)
        check_positive("vic.D_l", self.D_l, allow_zero=True)
        check_positive("passivity.damping_smoothing_hz", self.damping_smoothing_hz, allow_zero=True)


@dataclass(frozen=True)
class VICObservation:
    """Task-space terms of both robots (from the caller's models) and the measured force ``f_e (m,)``."""

    leader: TaskSpaceTerms
    follower: TaskSpaceTerms
    f_e: np.ndarray
    t: float = 0.0


class VICCommand(NamedTuple):
    """Task-space forces ``f_l, f_f (m,)`` and joint torques ``tau_l, tau_f (n,)``."""

    f_l: np.ndarray
    f_f: np.ndarray
    tau_l: np.ndarray
    tau_f: np.ndarray


class VICDiagnostics(NamedTuple):
    """Per-step record: filter outcome and timing [us]."""

    filter: PassivityOutput
    K_f_desired: np.ndarray
    filter_time_us: float
    step_time_us: float
    storage: float


class VariableImpedanceTeleop:
    """Leader-follower VIC with the passivity filter (Algorithm 1 of the thesis)."""

    def __init__(self, profile: ImpedanceProfile, settings: VICSettings = VICSettings(), m: int = 3) -> None:
        self.profile = profile
        self.settings = settings
        self.m = m
        self.filter = PassivityFilter(settings.passivity, m)
        self.diagnostics: VICDiagnostics | None = None
        self._smooth = np.zeros((2, m))  # damping-force filter state: value and rate
        self._eye = np.eye(m)
        self._K_l_d = settings.K_l * self._eye
        self._D_l_d = settings.D_l * self._eye

    def reset(self, x_l: np.ndarray, x_f: np.ndarray) -> None:
        """References at the other robot, follower stiffness at its desired value at ``x_f``."""
        K_f, _ = self.profile(np.asarray(x_f, dtype=float), 0.0)
        self.filter.reset(x_l, x_f, self.settings.K_l * np.eye(self.m), K_f)
        self._smooth = np.zeros((2, self.m))

    def step(self, obs: VICObservation) -> VICCommand:
        t0 = time.perf_counter()
        self._storage = self.storage(obs)
        L, F = obs.leader, obs.follower
        f_e = np.asarray(obs.f_e, dtype=float)
        # the filter names any measurement of the wrong shape, NaN or infinite, and any
        # desired matrix that is not symmetric positive semi-definite
        K_f_d, D_f_d = self.profile(F.x, obs.t)
        z = PassivityInput(L.x, L.xd, F.x, F.xd, f_e, self._K_l_d, K_f_d, self._D_l_d, D_f_d,
                           L.D if self.settings.count_leader_damping else None)
        t1 = time.perf_counter()
        out = self.filter.step(z)
        t2 = time.perf_counter()
        # (4.5)-(4.6): leader, M_l = H_l, D_l = D_l^d + beta_5 I (4.27)
        f_damp = out.beta[-1] * L.xd
        wn = 2.0 * np.pi * self.settings.damping_smoothing_hz
        if wn > 0.0:  # virtual mass-spring: y'' = wn^2 (f_damp - y) - 2 wn y', semi-implicit Euler
            Ts = self.settings.passivity.Ts
            y, yd = self._smooth
            yd = (yd + Ts * wn * wn * (f_damp - y)) / (1.0 + 2.0 * wn * Ts)
            y = y + Ts * yd
            self._smooth = np.array([y, yd])
            f_damp = y
        self._f_damp = f_damp
        f_l = L.g + f_e - self._D_l_d @ L.xd - f_damp - out.K_l @ (L.x - out.x_l_r)
        # (4.7)-(4.8): follower
        M_f = self.settings.M_f
        u_imp = out.xdd_f_r - (D_f_d @ (F.xd - out.xd_f_r) + out.K_f @ (F.x - out.x_f_r) - f_e) / M_f
        f_f = F.Cxd + F.g - f_e + F.H @ u_imp
        if F.D is not None:   # the follower's own damping is compensated, so that (4.4) holds
            f_f = f_f + F.D @ F.xd
        cmd = VICCommand(f_l, f_f, L.J.T @ f_l, F.J.T @ f_f)
        self._f_l_felt = f_l - L.g
        t3 = time.perf_counter()
        self.diagnostics = VICDiagnostics(out, K_f_d, (t2 - t1) * 1e6, (t3 - t0) * 1e6, self._storage)
        return cmd

    def storage(self, obs: VICObservation) -> float:
        """Storage ``V`` of (4.11) with the filter's current states, at the observed state."""
        f, L, F = self.filter, obs.leader, obs.follower
        e_l = L.x - f.x_l_r
        e_f = F.x - f.x_f_r
        ed_f = F.xd - f.xd_f_r
        return float(0.5 * L.xd @ L.H @ L.xd + 0.5 * e_l @ f.K_l @ e_l
                     + 0.5 * self.settings.M_f * ed_f @ ed_f + 0.5 * e_f @ f.K_f @ e_f)

    def record(self) -> dict[str, object]:
        """Fixed-size numeric signals of the last step, for recording."""
        d = self.diagnostics
        o = d.filter
        return {
            "beta": o.beta, "omega": o.omega, "slack": o.slack, "lambda": o.lam, "zeta": o.zeta,
            "K_f": np.diag(o.K_f).copy(), "K_f_desired": np.diag(d.K_f_desired).copy(),
            "K_l": np.diag(o.K_l).copy(), "x_f_r": o.x_f_r, "xd_f_r": o.xd_f_r, "x_l_r": o.x_l_r,
            "filter_time_us": d.filter_time_us, "controller_time_us": d.step_time_us, "V": d.storage,
            "tank": o.tank, "f_l_felt": self._f_l_felt, "f_damping": self._f_damp,
        }
