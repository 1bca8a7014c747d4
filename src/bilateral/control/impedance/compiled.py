"""The Python side of the compiled VIC step: the packed settings and states, the calls of
:func:`~bilateral.control.impedance.vic_kernel.vic_pre`, the filter's kernel and
:func:`~bilateral.control.impedance.vic_kernel.vic_post`, the errors behind their refusals.

:class:`CompiledStep` belongs to one
:class:`~bilateral.control.impedance.vic.VariableImpedanceTeleop` (its filter holds the
filter's states, this object the layer's and the smoothing's). The two VIC kernels are
compiled (or loaded from numba's cache) for float64 C-contiguous arrays when the first
controller is built, and then take no other types: an input of another type (a list, an
integer array, a transposed view) is converted on a slower path instead of compiling a new
specialisation inside a control period.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any, NoReturn

import numpy as np

from bilateral.control.impedance.kernel import filter_step
from bilateral.control.impedance.layer import EnergyLayer
from bilateral.control.impedance.passivity import PassivityFilter, PassivityInput
from bilateral.control.impedance.vic_kernel import (
    PORT_ACTUATOR,
    PORT_ENERGY,
    PORT_HELD,
    PORT_Q,
    PORT_SEEN,
    PORT_STORED,
    Flag,
    OutputLayout,
    StateLayout,
    VCfg,
    vic_post,
    vic_pre,
    work_size,
)
from bilateral.errors import InputError, ShapeError

__all__ = ["CompiledStep"]

_FOLLOWER_D, _LEADER_B, _FOLLOWER_B = int(Flag.FOLLOWER_D), int(Flag.LEADER_B), int(Flag.FOLLOWER_B)
_REFERENCE, _BETA4, _LEADER_BOOKED = int(Flag.REFERENCE), int(Flag.BETA4_LIMIT), int(Flag.LEADER_BOOKED)

# every array the kernels check, as (robot, attribute) of the observation or another input's name,
# with its dimensions (the first refused is named)
_INPUTS = (
    ("leader", "x", 1), ("leader", "xd", 1), ("leader", "H", 2), ("leader", "q", 1), ("leader", "qd", 1),
    ("leader", "H_q", 2), ("leader", "B", 1), ("follower", "x", 1), ("follower", "xd", 1), ("follower", "q", 1),
    ("follower", "qd", 1), ("follower", "H_q", 2), ("follower", "B", 1), (None, "f_e", 1), (None, "K_f_d", 2),
    (None, "D_f_d", 2), ("leader", "D", 2), ("leader", "g", 1), ("leader", "J", 2), ("follower", "H", 2),
    ("follower", "Cxd", 1), ("follower", "g", 1), ("follower", "J", 2), ("follower", "D", 2),
    (None, "reference", 1), (None, "reference", 1),
)  # fmt: skip


def _field(k: int) -> str:
    robot, name, _ = _INPUTS[k]
    return name if name.endswith("_d") else f"observation.{robot}.{name}" if robot else f"observation.{name}"


class CompiledStep:
    """The compiled period of a VIC with ``m`` axes: its configuration, states and scratch space.

    Parameters
    ----------
    flt : PassivityFilter
        The controller's filter (its packed states and configuration are passed to the kernels).
    M_f, K_l, D_l : float
        The follower's desired inertia [kg], the leader's desired stiffness [N/m] and damping [N s/m].
    layer : EnergyLayer
        The controller's Python energy layer: its settings are copied.
    layer_on : bool
        The layer runs under the filter.
    device_damping : bool
        The leader's own damping counts as dissipation.
    smoothing_hz : float
        Natural frequency of the damping-force smoothing [Hz] (0: off).
    """

    def __init__(
        self,
        flt: PassivityFilter,
        M_f: float,
        K_l: float,
        D_l: float,
        layer: EnergyLayer,
        layer_on: bool,
        device_damping: bool,
        smoothing_hz: float,
    ) -> None:
        m, n = flt.m, flt.layout.n
        self.m, self.filter, self.device_damping = m, flt, device_damping
        eye = np.eye(m)
        self._K_l_d, self._D_l_d = K_l * eye, D_l * eye
        head = np.zeros(VCfg.D_L_D)
        head[VCfg.TS], head[VCfg.M_F], head[VCfg.WN] = flt.Ts, M_f, 2.0 * np.pi * smoothing_hz
        head[VCfg.LAYER_ON], head[VCfg.CAPACITY], head[VCfg.ALPHA_MAX] = layer_on, layer.capacity, layer.alpha_max
        head[VCfg.COUNT_FRICTION], head[VCfg.DECAY], head[VCfg.SCALING] = (
            layer.count_friction,
            layer.decay,
            layer.scaling,
        )
        head[VCfg.AXES] = m
        bmax = flt.config[flt.config.shape[0] - n :].copy()  # the gain limits before any cap
        self._vcfg = np.concatenate([head, self._D_l_d.ravel(), bmax])
        self.states = StateLayout(m)
        self.out = OutputLayout(m, flt.layout.size)
        self._next, self._cfg = self.out.next_state, flt.config  # (the filter keeps its configuration array)
        self.state = np.zeros(self.states.size)
        self._work = np.zeros(work_size(m))
        self._prev2 = np.zeros(flt.layout.size)
        self._fwork = np.zeros(5 * m + 5 * n + m * m + 2)
        self._zv, self._zm = np.zeros(m), np.zeros((m, m))
        self._warm_up()

    def _warm_up(self) -> None:
        """Compile (or load) the kernels now, for the one set of types they then accept."""
        zv, zm, eye, flt = self._zv, self._zm, np.eye(self.m), self.filter
        state, work, cfg = self.state.copy(), self._work.copy(), flt.config.copy()
        prev = flt.packed.copy()
        vic_pre(zv, zv, eye, zv, zv, eye, zv, 0.0, zv, zv, zv, zv, eye, zv, 0.0, zv, zm, zm, zm, 0, 0.0, 1.0, 0.0,
                prev, self._prev2, cfg, self._vcfg, state, work)  # fmt: skip
        fout, _ = filter_step(zv, zv, zv, zv, zv, zm, zm, zm, zm, zm, self._prev2, cfg, self._fwork)
        vic_post(fout, prev, zv, zv, zv, eye, zv, zv, eye, zv, zv, eye, zm, zv, zm, zv, zv, 0, self._vcfg, state, work)
        # the filter's kernel stays open to other types: the Python filter converts its own inputs
        vic_pre.disable_compile()
        vic_post.disable_compile()

    def reset(self, tank: float) -> None:
        """Forget the observers' periods and the smoothing; the tank starts at ``tank`` [J]."""
        self.state[:] = 0.0
        self.state[self.states.tank] = tank

    def run(
        self,
        obs: Any,
        K_f_d: np.ndarray,
        D_f_d: np.ndarray,
        h: float,
        booked: float | None = None,
        retry: bool = True,
    ) -> tuple[np.ndarray, np.ndarray]:
        """One period: the filter's new packed array and the output array
        (:class:`~bilateral.control.impedance.vic_kernel.OutputLayout`); the filter's next state is
        left in the filter.

        Parameters
        ----------
        obs : VICObservation
            The period's observation.
        K_f_d, D_f_d : (m, m) arrays
            The desired follower impedance [N/m, N s/m].
        h : float
            The time since the last sample [s] (the friction bound's interval).
        booked : float or None
            The leader's port energy booked at its own site, cumulative [J] (None: observed here).
        retry : bool
            On an input of another type than float64 C arrays, convert and run again (once).

        Raises
        ------
        InputError
            What the kernels refused (a shape, a NaN or a matrix that is not PSD), by its field.
        """
        L, F = obs.leader, obs.follower
        if L.q is None or L.qd is None or F.q is None or F.qd is None:
            raise InputError("observation", "the energy layer needs the joint state (q, qd) of both robots")
        f_e = obs.f_e
        if type(f_e) is not np.ndarray:
            f_e = np.asarray(f_e, dtype=float)
        zv, zm = self._zv, self._zm
        flags = 0
        LD = L.D if self.device_damping and L.D is not None else zm
        FD, LB, FB = F.D, L.B, F.B
        if FD is None:
            FD = zm
        else:
            flags |= _FOLLOWER_D
        if LB is None:
            LB = zv
        else:
            flags |= _LEADER_B
        if FB is None:
            FB = zv
        else:
            flags |= _FOLLOWER_B
        x_ext = xd_ext = zv
        if obs.reference is not None:
            x_ext, xd_ext = obs.reference
            flags |= _REFERENCE
        b4 = 0.0
        if obs.beta4_limit is not None:
            b4 = float(obs.beta4_limit)
            flags |= _BETA4
        if booked is not None:
            flags |= _LEADER_BOOKED
        flt, work, state, vcfg, prev2, cfg = self.filter, self._work, self.state, self._vcfg, self._prev2, self._cfg
        prev = flt.packed
        try:
            code = vic_pre(L.x, L.xd, L.H, L.q, L.qd, L.H_q, LB, float(L.U), F.x, F.xd, F.q, F.qd, F.H_q, FB,
                           float(F.U), f_e, K_f_d, D_f_d, LD, flags, b4, h, 0.0 if booked is None else booked, prev,
                           prev2, cfg, vcfg, state, work)  # fmt: skip
        except TypeError:  # another type than float64 C arrays: converted (or named), then run again
            if not retry:
                raise
            return self.run(self._converted(obs), *self._floats(K_f_d, D_f_d), h, booked, retry=False)
        if code:
            self._refused(obs, K_f_d, D_f_d)
        fout, code = filter_step(L.x, L.xd, F.x, F.xd, f_e, self._K_l_d, K_f_d, self._D_l_d, D_f_d, LD, prev2, cfg,
                                 self._fwork)  # fmt: skip
        if code:  # NaN in a measurement, or a desired matrix that is not PSD
            z = PassivityInput(L.x, L.xd, F.x, F.xd, f_e, self._K_l_d, K_f_d, self._D_l_d, D_f_d, LD)
            flt.raise_input_error(z, int(code))
        a, code = vic_post(fout, prev, L.x, L.xd, L.g, L.J, F.x, F.xd, F.H, F.Cxd, F.g, F.J, FD, f_e, D_f_d, x_ext,
                           xd_ext, flags, vcfg, state, work)  # fmt: skip
        if code:
            self._refused(obs, K_f_d, D_f_d)
        flt.packed = a[self._next] if flags & _REFERENCE else fout
        return fout, a

    def _value(self, k: int, obs: Any, K_f_d: Any, D_f_d: Any) -> Any:
        """The input behind entry ``k`` of ``_INPUTS``."""
        robot, name, _ = _INPUTS[k]
        if robot is not None:
            return getattr(getattr(obs, robot), name)
        if name == "reference":
            return None if obs.reference is None else obs.reference[k - len(_INPUTS) + 2]
        return {"f_e": obs.f_e, "K_f_d": K_f_d, "D_f_d": D_f_d}[name]

    def _converted(self, obs: Any) -> Any:
        """``obs`` with its arrays as float64 C arrays, or the error that names the first that is not
        numeric or has the wrong number of dimensions."""
        new: dict[str, dict[str, Any]] = {"leader": {}, "follower": {}}
        for k, (robot, name, ndim) in enumerate(_INPUTS):
            value = self._value(k, obs, None, None)
            if robot is not None and value is not None:
                new[robot][name] = _array(_field(k), value, ndim)
        ref = obs.reference
        if ref is not None:
            ref = tuple(_array("observation.reference", r, 1) for r in ref)
        return replace(
            obs,
            leader=replace(obs.leader, **new["leader"]),
            follower=replace(obs.follower, **new["follower"]),
            f_e=_array("observation.f_e", obs.f_e, 1),
            reference=ref,
        )

    def _floats(self, K_f_d: Any, D_f_d: Any) -> tuple[np.ndarray, np.ndarray]:
        return _array("K_f_d", K_f_d, 2), _array("D_f_d", D_f_d, 2)

    def _refused(self, obs: Any, K_f_d: Any, D_f_d: Any) -> NoReturn:
        """Raise the shape error behind a kernel's ``SHAPE`` status: the first input of the wrong shape."""
        for k, (_, _, ndim) in enumerate(_INPUTS):
            value = self._value(k, obs, K_f_d, D_f_d)
            if value is not None and np.shape(value) != (self.m,) * ndim:
                raise ShapeError(_field(k), f"expected shape {(self.m,) * ndim}, got {np.shape(value)}")
        raise ShapeError("observation", "an input has the wrong shape")  # not reached: one of them has

    def load_layer(self, layer: EnergyLayer) -> EnergyLayer:
        """``layer`` with the compiled states written into it (its observers, tank, margin, damping)."""
        s, lay, m = self.state, self.states, self.m
        ports = []
        for b in (lay.leader.start, lay.follower.start):
            seen = s[b + PORT_SEEN] > 0.5
            q = s[b + PORT_Q : b + PORT_Q + m].copy() if seen else None
            tau = s[b + PORT_Q + m : b + PORT_Q + 2 * m].copy() if s[b + PORT_HELD] > 0.5 else None
            stored = float(s[b + PORT_STORED]) if seen else None
            ports.append((float(s[b + PORT_ENERGY]), float(s[b + PORT_ACTUATOR]), stored, q, tau))
        V = float(s[lay.V]) if s[lay.has_V] > 0.5 else None
        layer.load(float(s[lay.tank]), float(s[lay.margin]), float(s[lay.alpha]), V, ports[0], ports[1])
        return layer


def _array(field: str, value: Any, ndim: int) -> np.ndarray:
    """``value`` as a float64 C array of ``ndim`` dimensions, or the error naming ``field``."""
    try:
        v = np.array(value, dtype=float, order="C")
    except (TypeError, ValueError) as exc:
        raise ShapeError(field, f"cannot be read as a numeric array ({exc})") from None
    if v.ndim != ndim:
        raise ShapeError(field, f"expected {ndim} dimensions, got shape {v.shape}")
    return v
