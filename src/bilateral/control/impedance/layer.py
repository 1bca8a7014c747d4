"""The measured-energy layer under the passivity filter: energy observed at the two ports, a tank
of observed dissipation, and a passivity controller when the filter cannot pay.

Why. The filter (4.34) books the power ``omega`` of the continuous-time model (4.32) at each
sample; between samples the robots move under held torques, contacts start and end, and the
booked power is not what flows. The layer measures what flows.

Observed port energy (no force sensor). For a robot with joint angles ``q``, mechanical energy
``T + U = 1/2 qd' H_q qd + U(q)`` and viscous friction ``B``, driven by a torque ``tau_k`` held
over period ``k`` and by its port force, the energy that entered through the port during the
period is

    E_port,k = (T + U)_{k+1} - (T + U)_k - tau_k' (q_{k+1} - q_k) + int qd' B qd dt,

the energy balance of the arm: the actuator term is exact for a held torque (encoder
increments, :class:`~bilateral.control.energy.HeldEffortObserver`), and the friction integral
is bounded below by ``dq' B dq / h`` (Jensen's inequality), ``h`` the time between the two samples,
which is what the layer books. The observed energy therefore never exceeds the true port energy
(with an exact model), at the operator's port as at the environment's, and no force sensor is
needed at either. ``h`` is the measured interval, not the nominal ``Ts``: when a real-time loop
skips a period, the torque is held for ``2 Ts`` or more, and ``dq' B dq / Ts`` would then book up to
twice the friction the arm can have dissipated.

Two sites. The site that computes the command for a robot it does not drive knows neither the
torque that robot really held (a late command is replaced by the one before it) nor how long it
held it (a sample that is lost or late spans two periods). The robot's own site knows both, so it
books its port and sends the cumulative figure; the layer then books its increments
(``leader_booked``), with the storage evaluated at the same sample.

Observed margin and tank. With ``V`` the storage (4.11) at each sample, the observed
counterpart of the passivity condition (4.9)-(4.10) is

    M_obs,k = sum_{j < k} (E_h,j + E_e,j) - (V_k - V_0),

and its increment over a period is the dissipation the period really achieved. The tank holds
it: ``T_{k+1} = min(T_max, T_k + dM_obs,k)`` with ``T_max`` = ``reserve`` (or ``tank_max`` with
the tank option of section 5.2.4.2). A negative level is a debt: the filter's budget is
``omega Ts + T >= 0`` (the kernel's observed-tank mode), so after a period that generated energy
the next one must dissipate it.

Passivity controller. When the filter needs slack ``eps > 0`` (it cannot reach its budget with
its gains), the energy ``eps Ts`` is taken out of the next period by
:func:`~bilateral.control.energy.modulate` at the leader's actuator (its force net of gravity
compensation, its task-space velocity): first the force that delivers power is scaled down
along the velocity (in contact, the reflected force that pushes the operator's hand while the
follower stays pressed on a wall), then a damper saturated at ``modulation_damping_max`` and at
half of the leader's smallest task-space inertia over ``Ts`` takes the rest. The follower's
force is left alone: modulated as well, in sustained contact its pushing force is cut along a
velocity the wall then reverses, and ``ch4-contact-stress`` seeds 0-2 lose 9-22 mJ of margin
instead of 0.3-0.7 mJ. This is the force
modulation of the two-layer approach (Franken et al. 2011); the observer then books what it
achieved like any other dissipation.

Smooth release (``modulation_release > 0``): the damper comes first and keeps a memory. Its
coefficient rises at once to what the debt needs and then decays by ``exp(-Ts / release)``
per period (:meth:`EnergyLayer.damp`), so the leader force no longer switches with each
period's debt; the scaling stage (``modulation_scaling``, on by default) then takes only what
the saturated damper leaves. Without scaling the leader force is smoothest, but when the
handle barely moves a damper removes almost nothing (``docs/ch4.md`` has all three measured).

With the layer, the filter never counts the follower reference's motion as dissipation (a
positive ``lambda_4`` is left out of its constraint, :mod:`~bilateral.control.impedance.kernel`):
under stick-slip the friction sample that made it positive reverses within the period.

The thesis' ``beta_5,max = 100`` N s/m is above the explicit-damper limit ``2 m / Ts`` of a
light leader at 500 Hz (87 N s/m for the omega.7-like arm's smallest inertia, 0.087 kg): a
held damping force that large reverses the handle's velocity every period. With the layer on,
``beta_5`` is limited to ``m / (2 Ts)`` at each step (``PassivityInput.beta5_limit``).
"""

from __future__ import annotations

import numpy as np

from bilateral.control.energy import HeldEffortObserver, modulate, passivity_damping
from bilateral.errors import InputError
from bilateral.models.robot3dof import TaskSpaceTerms

__all__ = ["EnergyLayer", "RobotPortObserver", "SampleInterval"]


class SampleInterval:
    """The time between a robot's successive samples, for the friction bound's ``h``: call it with each
    sample's time [s]; it returns the time since the last one, or None (the first sample, or a clock
    that did not advance: ``Ts`` is booked then)."""

    def __init__(self) -> None:
        self.last: float | None = None

    def __call__(self, t: float) -> float | None:
        last, self.last = self.last, t
        return t - last if last is not None and t > last else None


class RobotPortObserver:
    """Energy that entered a robot through its port (operator's hand or environment), from its
    joint state, its model's energy and friction, and the torque it was commanded (held).

    ``Ts`` is the control period [s]; ``count_friction`` books the friction bound
    ``dq' B dq / Ts`` as energy that entered (True) or leaves it out.
    """

    def __init__(self, Ts: float, count_friction: bool = True) -> None:
        self.Ts = Ts
        self.count_friction = count_friction
        self.energy = 0.0
        self._actuator = HeldEffortObserver()
        self._stored: float | None = None
        self._q: np.ndarray | None = None

    def observe(self, terms: TaskSpaceTerms, h: float | None = None, booked: float | None = None) -> float:
        """Book the period that ended at the sample ``terms`` (with the joint state); return the port energy
        it brought [J].

        Parameters
        ----------
        terms : TaskSpaceTerms
            The robot's terms at the sample, with its joint state.
        h : float, optional
            The time since the last sample [s] (default ``Ts``): the friction bound is
            ``dq' B dq / h``. A period the loop skipped lasts two or more ``Ts``, and booking ``Ts``
            for it would book more friction than the arm dissipated (Jensen's bound holds for the
            interval the increment ``dq`` was made over).
        booked : float, optional
            The port energy booked at the robot's own site, cumulative [J]: the observer then books its
            increment since the last sample and nothing of its own. A site that drives the robot knows
            the torque it really held and for how long; the other site only knows what it commanded.
        """
        if terms.q is None or terms.qd is None:
            raise InputError("observation", "the energy layer needs the joint state (q, qd) of both robots")
        if booked is not None:  # the robot's own booking stands in for its stored energy
            de = booked - self._stored if self._stored is not None else 0.0
            self.energy += de
            self._stored, self._q = booked, np.array(terms.q, dtype=float)
            return de
        stored = terms.energy
        w_act = self._actuator.observe(terms.q)
        de = 0.0
        if self._stored is not None and self._q is not None:
            de = stored - self._stored - w_act
            if self.count_friction and terms.B is not None:
                dq = terms.q - self._q
                de += float(dq @ (terms.B * dq)) / (self.Ts if h is None else h)
            self.energy += de
        self._stored, self._q = stored, np.array(terms.q, dtype=float)
        return de

    def hold(self, tau: np.ndarray) -> None:
        """The joint torque ``tau (3,)`` [N m] held from this sample until the next."""
        self._actuator.hold(tau)

    def load(
        self, energy: float, actuator: float, stored: float | None, q: np.ndarray | None, tau: np.ndarray | None
    ) -> None:
        """Take the state of an observer kept elsewhere (the compiled step's).

        Parameters
        ----------
        energy, actuator : float
            The port energy booked so far and its actuator part [J].
        stored : float or None
            The arm's energy at the last sample [J] (None: no sample yet).
        q : (3,) array or None
            The joint angles at the last sample [rad] (None: no sample yet).
        tau : (3,) array or None
            The torque held since [N m] (None: none yet).
        """
        self.energy, self._stored = energy, stored
        self._q = None if q is None else np.array(q, dtype=float)
        self._actuator = HeldEffortObserver()
        self._actuator.energy = actuator
        if q is not None:
            self._actuator.observe(q)  # the last sample (its first period books nothing)
        if tau is not None:
            self._actuator.hold(tau)


class EnergyLayer:
    """Observers at both ports, the tank of observed dissipation and the passivity controller.

    Parameters
    ----------
    Ts : float
        Control period [s].
    capacity : float
        Largest tank level [J] (``reserve``, or ``tank_max`` with the tank option).
    alpha_max : float
        Largest damping the passivity controller adds at a port [N s/m].
    count_friction : bool
        Book the robots' viscous friction as dissipation (:class:`RobotPortObserver`).
    release : float
        Time constant of the damper's decay [s]; > 0: the damper of :meth:`damp` first.
    scaling : bool
        Use the force-scaling stage.
    """

    def __init__(
        self,
        Ts: float,
        capacity: float,
        alpha_max: float,
        count_friction: bool = True,
        release: float = 0.0,
        scaling: bool = True,
    ) -> None:
        self.Ts, self.capacity, self.alpha_max = Ts, capacity, alpha_max
        self.count_friction = count_friction
        self.decay = float(np.exp(-Ts / release)) if release > 0.0 else 0.0
        self.scaling = scaling
        self.reset(0.0)

    def reset(self, tank: float) -> None:
        """Forget every period booked so far and start with the tank at ``tank`` [J]."""
        self.leader = RobotPortObserver(self.Ts, self.count_friction)
        self.follower = RobotPortObserver(self.Ts, self.count_friction)
        self.tank = tank
        self.margin = 0.0
        self.alpha = 0.0
        self._V: float | None = None

    def load(self, tank: float, margin: float, alpha: float, V: float | None, leader: tuple, follower: tuple) -> None:
        """Take the state of a layer kept elsewhere (the compiled step's).

        Parameters
        ----------
        tank, margin, alpha : float
            Tank level [J], observed margin [J], the passivity controller's damping [N s/m].
        V : float or None
            The storage at the last sample [J] (None: no sample yet).
        leader, follower : tuple
            The arguments of :meth:`RobotPortObserver.load` for each port.
        """
        self.tank, self.margin, self.alpha, self._V = tank, margin, alpha, V
        self.leader.load(*leader)
        self.follower.load(*follower)

    def observe(
        self,
        leader: TaskSpaceTerms,
        follower: TaskSpaceTerms,
        V: float,
        h: float | None = None,
        leader_booked: float | None = None,
    ) -> float:
        """Book the period that ended at this sample (storage ``V`` [J] now); return the new tank level [J].

        Parameters
        ----------
        leader, follower : TaskSpaceTerms
            Both robots' terms at the sample (with their joint states).
        V : float
            The storage (4.11) at the sample [J].
        h : float, optional
            The time since the last sample [s] (default ``Ts``; :meth:`RobotPortObserver.observe`).
        leader_booked : float, optional
            The leader's port energy as its own site booked it, cumulative [J] (a two-site run).
        """
        dE = self.leader.observe(leader, h, leader_booked) + self.follower.observe(follower, h)
        if self._V is not None:
            dM = dE - (V - self._V)
            self.margin += dM
            self.tank = min(self.capacity, self.tank + dM)
        self._V = V
        return self.tank

    def control(self, debt: float, force: np.ndarray, velocity: np.ndarray, limit: float) -> tuple[np.ndarray, float]:
        """The passivity controller at one port: the correction of the force that takes ``debt`` out of
        the next period, and the energy it is predicted to remove [J].

        Without release: scaling, then a saturated damper (``modulate``); with release: the damper
        of :meth:`damp`, then scaling of what it leaves (if ``scaling``).

        Parameters
        ----------
        debt : float
            Energy to remove [J].
        force : (3,) array
            The port's net force [N].
        velocity : (3,) array
            The port's velocity [m/s].
        limit : float
            The port's held-damper limit [N s/m] (:func:`~bilateral.control.energy.held_damping_limit`).
        """
        if self.decay == 0.0 and self.scaling:
            (df,), removed, self.alpha = modulate(debt, [force], [velocity], [limit], self.Ts, self.alpha_max)
            return df, removed
        df, removed = self.damp(debt, velocity, limit)
        if self.scaling and debt > removed:  # the scaling stage alone (no second damper)
            (ds,), more, _ = modulate(debt - removed, [force + df], [velocity], [0.0], self.Ts, 0.0)
            df, removed = df + ds, removed + more
        return df, removed

    def damp(self, debt: float, velocity: np.ndarray, limit: float) -> tuple[np.ndarray, float]:
        """A damper ``-alpha v`` whose coefficient rises at once to what ``debt`` [J] needs over the
        next period, and otherwise decays by ``exp(-Ts / release)`` per period (at once without
        release). Returns the correction and the energy it is predicted to remove [J]; ``alpha``
        keeps the damping.

        Parameters
        ----------
        debt : float
            Energy to remove [J].
        velocity : (3,) array
            The port's velocity ``v`` [m/s].
        limit : float
            Held-damper limit [N s/m]; the damping is also saturated at ``alpha_max``.
        """
        v2 = float(velocity @ velocity)
        limit = min(self.alpha_max, limit)
        self.alpha = min(limit, max(passivity_damping(debt, v2, self.Ts, limit), self.decay * self.alpha))
        return -self.alpha * velocity, self.alpha * v2 * self.Ts

    def hold(self, tau_l: np.ndarray, tau_f: np.ndarray) -> None:
        """The joint torques ``tau_l, tau_f (3,)`` [N m] held from this sample until the next."""
        self.leader.hold(tau_l)
        self.follower.hold(tau_f)
