"""Each effect of the hardware-like truth measured on its own, through the simulated system, against
a value derived by hand: friction at a known velocity, the measurement delay in samples, the load
cells' noise and offset, the encoder's resolution.

Mutations caught: the Coulomb level ignored (terminal velocity f/b instead of (f - F_c)/b), the
static level ignored (a robot pushed below breakaway slides), a delay of d - 1 or d + 1 periods,
a delay line not cleared by ``reset``, the two load cells' offsets swapped, noise drawn with the
wrong spread, the truth's keys not reaching the sensors (``truth.delay``, ``truth.force_bias``,
``truth.param_factors``).
"""

import math

import numpy as np
import pytest

from bilateral.errors import ConfigError, InputError
from bilateral.experiments import load_scenario
from bilateral.experiments.ch2 import mpc as ch2
from bilateral.sim import Friction, SensorModel, TeleopSystem1DoF

TS, DT = 0.002, 0.0002


def _system(params, *, friction=Friction(), rng=0, **sensor):
    sensors = SensorModel(TS, np.random.default_rng(rng), **sensor)
    return TeleopSystem1DoF(params, TS, DT, sensors, friction_l=friction)


def _terminal_velocity(params, friction, f_l, seconds=3.0):
    """The leader under a constant motor torque ``f_l``, no operator, from rest."""
    system = _system(params, friction=friction)
    system.reset()
    for _ in range(int(round(seconds / TS))):
        system.advance(np.array([f_l, 0.0]))
    return system.state[1]


def test_coulomb_friction_sets_the_terminal_velocity(table21):
    """Balance of a constant torque f against b v + F_c (tanh saturated, the Stribeck term gone at
    speed): v = (f - F_c) / b = (0.02 - 0.005) / 0.0032 = 4.6875 rad/s. After 3 s, ten time
    constants m / b, the leader is within 1e-4 of it."""
    v = _terminal_velocity(table21, Friction(coulomb=0.005, static=0.008), 0.02)
    assert v == pytest.approx((0.02 - 0.005) / table21.b_l, rel=1e-4)
    assert _terminal_velocity(table21, Friction(), 0.02) == pytest.approx(0.02 / table21.b_l, rel=1e-4)


def test_static_friction_holds_the_robot_below_breakaway(table21):
    """Pushed with 0.8 F_s from rest the leader creeps at about the smoothing velocity: the friction
    is at most F_s tanh(v / v_eps), so v >= v_eps atanh(0.8) = 1.10 v_eps, and at v = 1.5 v_eps
    (Stribeck factor exp(-0.09)) it is already 0.0087 > 0.008, so v < 1.5 v_eps. Pushed with
    1.1 F_s it breaks away and slides at (f - F_c) / b. (The smooth model's breakaway is the
    peak of the curve, 0.89 F_s for v_s = 5 v_eps.)"""
    fr = Friction(coulomb=0.005, static=0.01, stribeck_velocity=0.01, smoothing_velocity=0.002)
    creep = _terminal_velocity(table21, fr, 0.008, seconds=1.0)
    assert 1.10 * 0.002 < creep < 1.5 * 0.002
    slide = _terminal_velocity(table21, fr, 0.011, seconds=3.0)
    assert slide == pytest.approx((0.011 - 0.005) / table21.b_l, rel=1e-3)


@pytest.mark.parametrize("delay", [1, 2])
def test_measurement_delay_in_samples(table21, delay):
    """A delayed system returns, period for period, what an undelayed twin (same commands, same
    noise stream) measured ``delay`` periods earlier; before that, its first measurement."""
    kw = {"position_resolution": 2 * math.pi / 40000, "velocity_cutoff_hz": 50.0, "force_noise_std": 0.002}
    late, now = _system(table21, **kw, delay=delay), _system(table21, **kw)
    u = np.random.default_rng(3).uniform(-0.2, 0.2, (60, 2))
    for _ in range(2):  # the second pass checks that reset clears the delay line
        obs_late, obs_now = [], []
        for s in (late, now):
            s.reset((0.01, 0.0, 0.0, 0.0))
            s.set_operator(lambda t: 0.1 * math.sin(8.0 * t))
        for k in range(60):
            obs_late.append(np.append(late.observe(), late.signals()["f_e_meas"]))
            obs_now.append(np.append(now.observe(), now.signals()["f_e_meas"]))
            late.advance(u[k])
            now.advance(u[k])
        obs_late, obs_now = np.array(obs_late), np.array(obs_now)
        np.testing.assert_array_equal(obs_late[delay:], obs_now[:-delay])
        np.testing.assert_array_equal(obs_late[:delay], np.repeat(obs_now[:1], delay, axis=0))


def test_no_delay_measures_the_present(table21):
    """With ideal sensors and no delay each observation is the true state of that period (the twin
    test above cannot see a lag that both twins share)."""
    system = _system(table21)
    system.reset((0.01, 0.0, 0.0, 0.0))
    system.set_operator(lambda t: 0.1 * math.sin(8.0 * t))
    for k in range(20):
        obs = system.observe()
        np.testing.assert_array_equal(obs[:4], system.state)
        assert obs[4] == system.human_force(system.t)
        system.advance(np.array([0.05, -0.05]))


def test_load_cell_noise_and_offsets(table21):
    """At rest with no operator both true forces are 0: the leader's cell (obs[4], f_h) reads its
    offset 0.01, the follower's (f_e) -0.02, each with the noise's standard deviation 0.003 (4000
    samples: the sample std within 5%, the mean within 4 standard errors)."""
    system = _system(table21, force_noise_std=0.003, force_bias=(0.01, -0.02))
    system.reset()
    f_h, f_e = [], []
    for _ in range(4000):
        f_h.append(system.observe()[4])
        f_e.append(system.signals()["f_e_meas"])
        system.advance(np.zeros(2))
    se = 4 * 0.003 / math.sqrt(4000)
    for values, bias in ((f_h, 0.01), (f_e, -0.02)):
        assert abs(np.mean(values) - bias) < se
        assert np.std(values) == pytest.approx(0.003, rel=0.05)


def test_encoder_resolution_through_the_system(table21):
    res = 2 * math.pi / 40000
    system = _system(table21, position_resolution=res)
    system.reset((0.123456, 0.0, -0.0101, 0.0))
    obs = system.observe()
    for i, x in ((0, 0.123456), (2, -0.0101)):
        assert obs[i] / res == pytest.approx(round(obs[i] / res), abs=1e-9)
        assert abs(obs[i] - x) <= res / 2


@pytest.mark.parametrize(
    "kwargs, field",
    [({"delay": -1}, "delay"), ({"delay": 1.5}, "delay"), ({"force_bias": (0.1,)}, "force_bias"),
     ({"force_bias": (0.0, math.nan)}, "force_bias")],
)  # fmt: skip
def test_sensor_keys_are_checked(kwargs, field):
    with pytest.raises(InputError, match=f"^{field}"):
        SensorModel(TS, np.random.default_rng(0), **kwargs)


def test_truth_keys_reach_the_plant():
    sets = ["truth.delay=2", "truth.force_bias=[0.01, -0.02]", "truth.param_factors.k_e=0.8"]
    setup = ch2.build(load_scenario("ch2-autotune-sim", sets).scenario)
    assert setup.system.sensors.delay == 2 and setup.system.sensors.force_bias == (0.01, -0.02)
    assert setup.true_params.k_e == pytest.approx(0.8 * 0.7) and setup.model.params.k_e == 0.7
    for override, field in (
        ("truth.delay=-1", "truth.delay"),
        ("truth.param_factors.k_e=0", "truth.param_factors.k_e"),
    ):
        with pytest.raises(ConfigError, match=field.replace(".", r"\.")):
            load_scenario("ch2-autotune-sim", [override])
