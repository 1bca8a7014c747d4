"""Measured port energy and the passivity controller (time-domain passivity).

- the held-effort observer equals the exact port energy of a held force on a known motion;
- the robot-port observer equals the port energy the simulator integrates (no force sensor);
- the passivity controller keeps the observed energy non-negative on adversarial force sequences.
"""

from dataclasses import replace

import numpy as np
import pytest

from bilateral.control.energy import HeldEffortObserver, modulate, passivity_damping
from bilateral.control.impedance.layer import EnergyLayer, RobotPortObserver
from bilateral.control.impedance.passivity import PassivitySettings
from bilateral.control.impedance.vic import VICCommand
from bilateral.errors import InputError
from bilateral.models.robot3dof import omega7_like, potential_energy, task_space_terms
from bilateral.sim.teleop3dof import TeleopSystem3DoF
from bilateral.world.hand import HandImpedance

TS = 0.001


def test_held_force_on_a_known_motion_books_its_exact_energy(rng):
    """x(t) = a sin(w t): the work of a force held over [t_k, t_k+1] is f_k (x_k+1 - x_k) exactly
    (int f_k xd dt); the observer books that and nothing else."""
    a, w = np.array([0.01, 0.02, -0.005]), 7.0
    t = np.arange(0, 1.0 + TS / 2, TS)
    x = np.outer(np.sin(w * t), a)
    forces = rng.standard_normal((len(t), 3))
    obs = HeldEffortObserver()
    for k in range(len(t)):
        obs.observe(x[k])
        obs.hold(forces[k])
    # the exact integral of f_k . xd(t) over each period, by the antiderivative
    exact = sum(forces[k] @ (a * (np.sin(w * t[k + 1]) - np.sin(w * t[k]))) for k in range(len(t) - 1))
    assert obs.energy == pytest.approx(exact, rel=1e-12, abs=1e-15)


def test_potential_energy_gradient_is_the_joint_gravity():
    p = omega7_like()
    q = np.array([0.3, 0.4, -1.2])
    h = 1e-6
    grad = [(potential_energy(p, q + h * e) - potential_energy(p, q - h * e)) / (2 * h) for e in np.eye(3)]
    np.testing.assert_allclose(grad, task_space_terms(p, q, np.zeros(3)).g_q, rtol=1e-7, atol=1e-9)


def observe_held_torques(rng, leader, n: int, skip_every: int = 0) -> tuple[float, float]:
    """Drive the leader by held random torques with the operator's hand on it for ``n`` periods and
    book its port with a :class:`RobotPortObserver`; with ``skip_every = k``, the period after every
    ``k``-th is skipped (the torque held for two periods, the next sample ``2 Ts`` later, the real
    interval given). Returns the observed and the simulated port energy [J]."""
    x0 = np.array([-0.01, 0.0, 0.0])
    target = lambda t: (x0 + 0.01 * np.array([np.sin(5 * t), np.cos(3 * t) - 1, np.sin(2 * t)]), np.zeros(3))  # noqa: E731
    system = TeleopSystem3DoF(
        leader, leader, lambda x, xd: np.zeros(3), HandImpedance(200.0, 8.0), target, 0.002, 0.0005, [0.16, 0, 0]
    )
    system.reset(x0, x0)
    obs = RobotPortObserver(0.002)
    h = None
    for k in range(n):
        o = system.observe()
        obs.observe(o.leader, h)
        tau = o.leader.g_q + 0.02 * rng.standard_normal(3)
        obs.hold(tau)
        cmd = VICCommand(np.zeros(3), np.zeros(3), tau, o.follower.g_q)
        system.advance(cmd)
        if skip_every:
            h = 0.002
            if k % skip_every == skip_every - 1:  # the next period is skipped: the same torque, no sample
                system.advance(cmd)
                h = 0.004
    obs.observe(system.observe().leader, h)
    return obs.energy, system.E_port[0]


@pytest.mark.parametrize("friction", [False, True])
def test_robot_port_observer_matches_the_simulated_port_energy(rng, friction):
    """Drive the leader by held random torques with the operator's hand on it; the observer (joint
    state, model energy, held torque) recovers the hand's port energy the simulator integrates,
    and with joint friction stays below it (the friction bound is a lower bound).
    Catches: a dropped stored-energy term, the friction bound with the wrong sign."""
    leader = omega7_like() if friction else replace(omega7_like(), joint_damping=(0.0, 0.0, 0.0))
    observed, true = observe_held_torques(rng, leader, 500)
    if friction:
        assert observed <= true + 1e-9
        assert observed >= true - 0.2 * abs(true) - 1e-6
    else:
        assert observed == pytest.approx(true, rel=1e-5, abs=1e-8)


def test_a_skipped_period_books_the_friction_bound_over_its_real_length(rng):
    """Every fourth sample is skipped (the loop overran: the torque is held for two periods and the
    next sample comes ``2 Ts`` later). Given the real interval, the observer stays below the port
    energy the simulator integrates. Mutation caught: the friction bound over the nominal ``Ts``
    (``dq' B dq / Ts`` for an increment made over ``2 Ts``: more friction booked than the arm can
    have dissipated, and the observed energy above the true one)."""
    observed, true = observe_held_torques(rng, omega7_like(), 600, skip_every=4)
    assert observed <= true + 1e-9


def adversarial_run(rng, protect: bool, m=0.1, n=4000):
    """A mass at a port whose controller pushes energy out (negative damping and random pushes);
    the controller's observed energy is what entered it, ``-sum f_k (x_k+1 - x_k)``."""
    x = v = 0.0
    obs = HeldEffortObserver()
    energies, forces = [], []
    for k in range(n):
        obs.observe(np.array([x]))
        e_ctrl = -obs.energy  # energy the controller received so far
        energies.append(e_ctrl)
        f = 3.0 * v + 2.0 * np.sin(0.01 * k) + 0.5 * rng.standard_normal()  # generates energy
        f = np.array([f])
        if protect:
            debt = -(e_ctrl - float(f[0] * v) * TS)  # what the account would be after the period
            (df,), _, _ = modulate(debt, [f], [np.array([v])], [0.5 * m / TS], TS, 1e3)
            f = f + df
        obs.hold(f)
        forces.append(float(f[0]))
        a = float(f[0]) / m - 0.2 * x / m  # a soft spring keeps the mass near the origin
        x, v = x + TS * v + 0.5 * TS * TS * a, v + TS * a
    return np.array(energies), np.array(forces)


def test_passivity_controller_keeps_the_observed_energy_non_negative(rng):
    """Catches: the scaling stage dropped (only the saturated damper left), the debt's sign flipped."""
    unprotected, _ = adversarial_run(np.random.default_rng(1), protect=False)
    protected, forces = adversarial_run(np.random.default_rng(1), protect=True)
    assert unprotected.min() < -1e3  # the adversary does generate energy (it diverges)
    # held over a period, a force f on the inertia m does f^2 Ts^2 / (2 m) more work than the
    # prediction from the present velocity, and the damper is saturated at m / (2 Ts): the
    # observed energy is non-negative to within twice that one-period error, which the
    # controller pays back in the following periods
    bound = np.max(forces**2) * TS**2 / (2 * 0.1)
    assert protected.min() >= -2 * bound
    assert protected[-1] >= -2 * bound


def test_modulation_never_exceeds_the_commanded_force_in_its_first_stage():
    f, v = np.array([2.0, 0.0, 0.0]), np.array([0.1, 0.0, 0.0])
    (df,), removed, alpha = modulate(1e-4, [f], [v], [0.0], TS, 0.0)
    assert alpha == 0.0 and removed == pytest.approx(1e-4)
    assert np.linalg.norm(f + df) <= np.linalg.norm(f)
    (df,), removed, _ = modulate(1.0, [f], [v], [0.0], TS, 0.0)  # a debt larger than the force can pay
    np.testing.assert_allclose(f + df, 0.0, atol=1e-12)
    assert removed == pytest.approx(f @ v * TS)


def test_passivity_damping_is_saturated_and_zero_without_debt_or_motion():
    assert passivity_damping(0.0, 1.0, TS, 10.0) == 0.0
    assert passivity_damping(1.0, 0.0, TS, 10.0) == 0.0
    assert passivity_damping(1e-6, 1e-2, TS, 10.0) == pytest.approx(0.1)
    assert passivity_damping(1.0, 1e-2, TS, 10.0) == 10.0
    with pytest.raises(Exception, match="Ts"):
        passivity_damping(1.0, 1.0, 0.0, 1.0)


def test_smooth_damper_rises_at_once_and_releases_slowly():
    """The damper with release (``modulation_release``): the damping a debt needs at once,
    saturated at half the inertia over Ts, then a decay by exp(-Ts / release) per period
    without debt. Catches the release dropped (back to zero without debt), the saturation dropped."""
    Ts, release = 0.002, 0.02
    layer = EnergyLayer(Ts, 1e-5, 500.0, release=release)
    v = np.array([0.0, 0.1, 0.0])
    limit = 0.5 * 0.2 / Ts  # a held damper on 0.2 kg
    df, removed = layer.damp(1e-5, v, limit)  # needs 1e-5 / (Ts 0.01) = 0.5 N s/m
    assert layer.alpha == pytest.approx(0.5) and removed == pytest.approx(1e-5)
    np.testing.assert_allclose(df, -0.5 * v)
    _, removed = layer.damp(0.0, v, limit)
    assert layer.alpha == pytest.approx(0.5 * np.exp(-Ts / release))
    assert removed == pytest.approx(layer.alpha * 0.01 * Ts)
    layer.damp(1.0, v, limit)  # a debt beyond what a held damper may take
    assert layer.alpha == pytest.approx(0.5 * 0.2 / Ts)
    with pytest.raises(InputError, match="modulation_release"):
        PassivitySettings(modulation_release=-1.0)


@pytest.mark.parametrize("scaling", [True, False])
def test_with_release_the_damper_comes_first_and_scaling_takes_only_the_rest(scaling):
    """A debt beyond the saturated damper (50 N s/m on 0.2 kg at 500 Hz): the damper removes
    50 * 0.1^2 * Ts = 1 mJ, the scaling stage then cuts the rest of the force along the velocity
    (5 N * 0.1 m/s * Ts = 1 mJ) and adds no second damper; without scaling only the damper acts.
    Catches a second damper after the scaling, the scaling stage ignoring the switch."""
    Ts = 0.002
    layer = EnergyLayer(Ts, 1e-5, 500.0, release=0.1, scaling=scaling)
    f, v = np.array([0.0, 10.0, 0.0]), np.array([0.0, 0.1, 0.0])
    df, removed = layer.control(1.0, f, v, 0.5 * 0.2 / Ts)
    if scaling:
        np.testing.assert_allclose(f + df, 0.0, atol=1e-12)
        assert removed == pytest.approx(2e-3)
    else:
        np.testing.assert_allclose(f + df, [0.0, 5.0, 0.0])
        assert removed == pytest.approx(1e-3)
    assert layer.alpha == pytest.approx(50.0)
