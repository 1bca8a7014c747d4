"""The chapter-4 split of ``bilateral teleop``: the leader's port booked at the leader's own site."""

import numpy as np
import pytest

from bilateral.experiments import load_scenario
from bilateral.experiments.ch4.sites import Ch4DelaySites, Ch4Sites


def test_the_leader_site_books_its_port_with_the_torque_it_really_held(rng):
    """The leader site applies the follower site's commands, a third of them late (the last one is
    held), and skips a sample now and then (the loop overran: the plant runs two periods). Its
    booking stays below the port energy the simulator integrates and within 5% of it, and the
    follower site's observation carries it. Mutations caught: the held torque not recorded when a
    command arrives (booked as no torque: off by the actuator's whole work), the skipped sample
    booked over the nominal period."""
    sc = load_scenario("ch4-maze").scenario
    site = Ch4Sites(sc, "leader")
    system = site.system
    period_skipped = False
    for k in range(1500):
        obs = system.observe()
        payload = site.leader_state(obs, dict(system.signals()))
        tau = obs.leader.g_q + 0.03 * np.sin(0.01 * k + np.arange(3))
        command = None if k % 3 == 2 and k > 0 else {"f_l": np.zeros(3), "tau_l": tau}
        cmd = site.apply_leader(command, obs)
        system.advance(cmd)
        if k % 50 == 49:  # the next period is skipped: the same command, no sample
            system.advance(cmd)
            period_skipped = True
    obs = system.observe()
    payload = site.leader_state(obs, dict(system.signals()))
    true = float(system.signals()["E_leader"])
    booked = float(payload["E_port"])
    assert period_skipped and abs(true) > 1e-4
    assert booked <= true + 1e-9
    assert booked >= true - 0.05 * abs(true)
    follower = Ch4Sites(sc, "follower")
    merged = follower.merge(follower.system.observe(), payload)
    assert merged.leader_port_energy == pytest.approx(booked)


def test_the_delay_sites_leave_the_leader_to_the_follower_layer():
    """With a channel scheme, the follower's layer observes the (delayed) leader itself, as the
    one-process run does."""
    sc = load_scenario("ch4-delay").scenario
    site = Ch4DelaySites(sc, "leader")
    obs = site.system.observe()
    payload = site.leader_state(obs, dict(site.system.signals()))
    follower = Ch4DelaySites(sc, "follower")
    assert follower.merge(follower.system.observe(), payload).obs.leader_port_energy is None
