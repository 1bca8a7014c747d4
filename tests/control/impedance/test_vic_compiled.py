"""The compiled VIC step (``compiled=True``, the default) against the Python reference path.

Recorded chapter-4 observations (the foam maze with the robots' joint friction; the contact stress
test, where the layer's passivity controller acts in about half of the periods) and random ones
(with an external reference and a cap on ``beta_4``, as the delayed halves pass them) are replayed
on both paths, for the settings that take different branches of the kernels: the layer's scaling
then damper, its releasing damper with and without scaling, the damping-force smoothing, the energy
tank, the thesis' filter without the layer, no filter.

Lockstep: before each period the reference takes the compiled controller's states, so that every
period is compared from the same state (in contact the smoothed gains' multiplier amplifies a
round-off difference of the tank, and a free run drifts apart after a few hundred periods). Each
period's record, commands and new states agree to 1e-12 of each quantity's range over the run.
A free run over fewer periods checks that the compiled path carries its own states.

Mutations caught: the layer's modulation not added to the leader force, the friction bound's sign,
the observed tank not passed to the filter, the damping smoothing's state not kept, the follower's
own damping not compensated, the external reference ignored, the ``beta_4`` cap ignored, the
held-damper limit from the largest eigenvalue, a refused period that books the observers.
"""

import copy
import dataclasses
from dataclasses import replace

import numpy as np
import pytest

from bilateral.control.impedance.vic import VariableImpedanceTeleop, VICObservation, VICSettings
from bilateral.control.impedance.vic_kernel import smallest_eigenvalue
from bilateral.errors import InputError, NonFiniteError, ShapeError
from bilateral.experiments import load_scenario
from bilateral.experiments.ch4 import vic as ch4
from bilateral.models.robot3dof import inverse_kinematics, omega3_like, omega7_like, task_space_terms

N_STEPS = 200
VARIANTS = {
    "layer": {},
    "release": {"modulation_release": 0.05},
    "release-no-scaling": {"modulation_release": 0.05, "modulation_scaling": False},
    "smoothing": {"damping_smoothing_hz": 20.0},
    "tank": {"tank": True},
    "thesis": {"energy_layer": False, "gain_smoothing": 0.0},
    "unfiltered": {"enabled": False},
}


@pytest.fixture(scope="module")
def recorded():
    """Per scenario: its settings, setup and ``N_STEPS`` observations of a closed loop."""
    runs = {}
    for name in ("ch4-maze", "ch4-contact-stress"):
        sc = load_scenario(name).scenario
        s = ch4.setup(sc)
        ctrl = ch4.build_vic(sc, s, True)
        obs = []
        for _ in range(N_STEPS):
            obs.append(s.system.observe())
            s.system.advance(ctrl.step(obs[-1]))
        runs[name] = (sc, s, obs)
    return runs


def pair(profile, settings, Ts, x_l0, x_f0):
    ref, cmp = (VariableImpedanceTeleop(profile, settings, Ts, compiled=c) for c in (False, True))
    ref.reset(x_l0, x_f0)
    cmp.reset(x_l0, x_f0)
    return ref, cmp


def take_states(ref, cmp):
    """The reference takes the compiled controller's states: filter, layer, damping smoothing."""
    ref.filter.packed = cmp.filter.packed.copy()
    ref._layer = copy.deepcopy(cmp.layer)
    ref._smooth = smoothing(cmp)


def smoothing(ctrl):
    if not ctrl.compiled:
        return np.array(ctrl._smooth)
    c = ctrl._compiled
    i, m = c.states.smooth, ctrl.m
    return np.array([c.state[i : i + m], c.state[i + m : i + 2 * m]])


def flat(cmd, ctrl):
    """Everything one period produced: the record (without timings), the command, the new states."""
    d = ctrl.diagnostics
    parts = [np.ravel(getattr(d, f.name)) for f in dataclasses.fields(d) if not f.name.endswith("time_us")]
    L = ctrl.layer
    ports = [[p.energy, p._stored or 0.0, *(p._q if p._q is not None else np.zeros(3))] for p in (L.leader, L.follower)]
    parts += [np.ravel(x) for x in cmd] + [ctrl.filter.packed, np.ravel(ports), np.ravel(smoothing(ctrl))]
    parts += [[L.tank, L.margin, L.alpha, L._V or 0.0]]
    return np.concatenate(parts)


def replay(ref, cmp, observations, lockstep=True):
    """Both paths over ``observations``; returns the largest difference relative to each quantity's
    range, and the records of the compiled path."""
    rows_ref, rows_cmp, records = [], [], []
    for obs in observations:
        if lockstep:
            take_states(ref, cmp)
        rows_ref.append(flat(ref.step(obs), ref))
        rows_cmp.append(flat(cmp.step(obs), cmp))
        records.append(cmp.diagnostics)
    A, B = np.array(rows_ref), np.array(rows_cmp)
    scale = np.maximum(np.max(np.abs(A), axis=0), 1e-300)
    return float(np.max(np.abs(A - B) / scale)), records


@pytest.mark.parametrize("scenario", ["ch4-maze", "ch4-contact-stress"])
@pytest.mark.parametrize("variant", list(VARIANTS))
def test_compiled_step_matches_the_python_path(recorded, scenario, variant):
    sc, s, obs = recorded[scenario]
    ps = replace(sc.passivity, **({"enabled": True} | VARIANTS[variant]))
    ref, cmp = pair(s.profile, VICSettings(M_f=sc.impedance.M_f, passivity=ps), sc.sim.Ts, s.x_l0, s.x_f0)
    err, records = replay(ref, cmp, obs)
    assert err <= 1e-12
    if scenario == "ch4-contact-stress" and ps.energy_layer and ps.enabled:  # the layer really acted
        assert sum(d.modulated > 0.0 for d in records) > 20
        assert sum(d.alpha > 0.0 for d in records) > 20
    if variant == "smoothing":  # the smoothed force is not the computed one
        assert max(np.max(np.abs(d.f_damping - d.beta[-1] * o.leader.xd)) for d, o in zip(records, obs)) > 1e-3


def test_free_run_keeps_its_own_states(recorded):
    """Without taking states, the compiled path alone carries the observers, tank, damper and smoothing."""
    sc, s, obs = recorded["ch4-maze"]
    ps = replace(sc.passivity, damping_smoothing_hz=20.0, modulation_release=0.05)
    ref, cmp = pair(s.profile, VICSettings(M_f=sc.impedance.M_f, passivity=ps), sc.sim.Ts, s.x_l0, s.x_f0)
    err, records = replay(ref, cmp, obs[:150], lockstep=False)
    assert err <= 1e-12
    assert records[-1].E_obs_leader != 0.0 and records[-1].tank != records[0].tank


def random_observations(rng, n):
    """Random joint states of both arms, forces, external references and ``beta_4`` caps."""
    leader, follower = omega7_like(), omega3_like()
    offset = np.array([0.16, 0.0, 0.0])
    out = []
    for k in range(n):
        terms = []
        for p in (leader, follower):
            q = inverse_kinematics(p, offset + rng.normal(0, 0.01, 3))
            T = task_space_terms(p, q, rng.normal(0, 0.3, 3), coriolis_matrix=False)
            terms.append(replace(T, x=T.x - offset))
        ref = (rng.normal(0, 0.01, 3), rng.normal(0, 0.1, 3)) if k % 3 == 0 else None
        cap = float(rng.uniform(0, 80)) if k % 3 == 1 else None
        out.append(VICObservation(terms[0], terms[1], rng.normal(0, 1.0, 3), 0.002 * k, cap, ref))
    return out


def test_external_reference_and_beta4_cap_match(rng):
    K, D = np.diag([300.0, 100.0, 500.0]), np.diag([5.0, 3.0, 8.0])
    obs = random_observations(rng, 200)
    ref, cmp = pair(lambda x, t: (K, D), VICSettings(), 0.002, obs[0].leader.x, obs[0].follower.x)
    err, records = replay(ref, cmp, obs)
    assert err <= 1e-12
    capped = [d.beta[-2] for d, o in zip(records, obs) if o.beta4_limit is not None]
    assert max(capped) > 0.0 and all(b <= o.beta4_limit + 1e-12 for b, o in zip(capped, obs[1::3]))


def test_lists_give_the_arrays_result_and_bad_input_is_named(rng):
    """An observation of lists runs on the converting path with the same result; a matrix of the wrong
    dimension, a wrong shape and a NaN are named; a refused period changes no state."""
    K, D = np.eye(3) * 300.0, np.eye(3) * 5.0
    obs = random_observations(rng, 3)
    a, b = (VariableImpedanceTeleop(lambda x, t: (K, D), VICSettings()) for _ in range(2))
    for c in (a, b):
        c.reset(obs[0].leader.x, obs[0].follower.x)
    listed = replace(obs[0], leader=replace(obs[0].leader, x=obs[0].leader.x.tolist(), H=obs[0].leader.H.tolist()))
    np.testing.assert_array_equal(flat(a.step(obs[0]), a), flat(b.step(listed), b))
    with pytest.raises(ShapeError, match="^observation.leader.H"):
        b.step(replace(obs[1], leader=replace(obs[1].leader, H=np.ones(3))))
    with pytest.raises(ShapeError, match="^observation.follower.J"):
        b.step(replace(obs[1], follower=replace(obs[1].follower, J=np.eye(2))))
    with pytest.raises(NonFiniteError, match="^observation.x_l"):
        b.step(replace(obs[1], leader=replace(obs[1].leader, x=np.array([np.nan, 0.0, 0.0]))))
    for o in obs[1:]:  # after the refusals, still in step with the controller that never saw them
        np.testing.assert_array_equal(flat(a.step(o), a), flat(b.step(o), b))


def test_smallest_eigenvalue_matches_lapack(rng):
    """Random symmetric matrices (definite, indefinite, with repeated and zero eigenvalues, diagonal)."""
    A = np.empty((3, 3))
    mats = [np.diag([2.0, 2.0, 2.0]), np.diag([3.0, -1.0, 0.5]), np.zeros((3, 3))]
    for _ in range(300):
        Q, _ = np.linalg.qr(rng.standard_normal((3, 3)))
        lam = rng.choice([rng.uniform(0.01, 1.0, 3), rng.normal(0, 1, 3), np.array([0.2, 0.2, 1.0])])
        mats.append(Q @ np.diag(lam) @ Q.T)
    for M in mats:
        M = 0.5 * (M + M.T)
        expected = np.linalg.eigvalsh(M)[0]
        assert smallest_eigenvalue(M, A) == pytest.approx(expected, abs=1e-14 * max(1.0, np.abs(M).max()))


@pytest.mark.parametrize("what", ["gaps", "booked"])
def test_sample_gaps_and_the_leader_sites_booking_match(recorded, what):
    """Both paths book the friction bound over the time since the last sample (a period the loop
    skipped is two periods long), and take the leader's port energy booked at its own site when the
    observation carries it. Each variant changes the record (against the same observations without
    it), so a path that ignores it differs. Mutations caught: the compiled friction bound over the
    nominal ``Ts``, the leader's booking ignored by either path, its increment taken from the wrong
    state."""
    sc, s, obs = recorded["ch4-maze"]
    ps = replace(sc.passivity, enabled=True)
    settings, Ts = VICSettings(M_f=sc.impedance.M_f, passivity=ps), sc.sim.Ts
    if what == "gaps":  # every fifth sample comes one period late: time runs on, the state is the same
        t = np.cumsum([Ts * (2 if k % 5 == 4 else 1) for k in range(len(obs))])
        changed = [replace(o, t=float(tk)) for o, tk in zip(obs, t)]
    else:  # the leader's own site booked a little more than the follower site would
        booked = np.cumsum(np.abs(np.sin(np.arange(len(obs))))) * 1e-5
        changed = [replace(o, leader_port_energy=float(e)) for o, e in zip(obs, booked)]
    ref, cmp = pair(s.profile, settings, Ts, s.x_l0, s.x_f0)
    err, records = replay(ref, cmp, changed)
    assert err <= 1e-12
    _, plain = replay(*pair(s.profile, settings, Ts, s.x_l0, s.x_f0), obs)
    field = "E_obs_leader" if what == "booked" else "E_obs_follower"
    assert max(abs(getattr(a, field) - getattr(b, field)) for a, b in zip(records, plain)) > 1e-9
    if what == "booked":
        assert records[-1].E_obs_leader == pytest.approx(booked[-1] - booked[0], rel=1e-12)


def test_a_leader_booking_that_is_not_finite_is_refused_by_name(recorded):
    sc, s, obs = recorded["ch4-maze"]
    for compiled in (False, True):
        ctrl = VariableImpedanceTeleop(s.profile, VICSettings(M_f=sc.impedance.M_f), sc.sim.Ts, compiled=compiled)
        ctrl.reset(s.x_l0, s.x_f0)
        with pytest.raises(InputError, match="leader_port_energy"):
            ctrl.step(replace(obs[0], leader_port_energy=float("nan")))
