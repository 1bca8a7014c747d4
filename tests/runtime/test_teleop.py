"""Two sites: the split of each experiment, on a simulated link and on Zenoh between two
processes; a peer that goes silent; what is refused before anything runs."""

import json
import os
import socket
import threading

import numpy as np
import pytest
from click.testing import CliRunner

from bilateral.channel import Channel, ChannelSettings
from bilateral.cli import main
from bilateral.experiments import load_scenario, run_experiment
from bilateral.experiments.teleop import make_split, run_follower_site
from bilateral.runtime import LoopSettings
from bilateral.runtime.link import LinkSettings, SimulatedLink, ZenohLink
from bilateral.sim.simulator import run_closed_loop
from bilateral.teleoperation.sites import FollowerSite, LeaderSite

zenoh = pytest.importorskip("zenoh")
CH2 = ["run.duration=1.0", "run.transient=0.2"]


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def two_sites_offline(name, overrides, delay_ms=0.0):
    """Both sites in one process on the seeded channel, the leader stepping right after each
    follower period (one period of transport delay each way, as on a real link)."""
    loaded = load_scenario(name, overrides)
    exp = loaded.experiment.name
    lead_split, fol_split = make_split(exp, loaded.scenario, "leader"), make_split(exp, loaded.scenario, "follower")
    rng = np.random.default_rng(0)
    l2f, f2l = Channel(ChannelSettings(delay_ms=delay_ms), rng), Channel(ChannelSettings(delay_ms=delay_ms), rng)
    settings = LinkSettings()
    leader = LeaderSite(lead_split, SimulatedLink(l2f, f2l), settings)
    leader.step()
    first = SimulatedLink(f2l, l2f)
    pkt = first.receive(0.0)
    site = FollowerSite(fol_split, first, pkt.payload, settings.peer_timeout_s)
    rec = run_closed_loop(site, fol_split.controller, fol_split.n_periods, on_step=lambda k: leader.step())
    return loaded, fol_split, leader, rec.trajectory()


def test_ch2_split_on_a_simulated_link_tracks_the_offline_run():
    """Catches: the leader's state not merged into the controller's observation (the MPC would see
    a leader at rest), the leader's command not applied at the leader site, the true leader state
    not recorded from the leader."""
    loaded, split, leader, traj = two_sites_offline("ch2-mpc", CH2)
    from bilateral.experiments.driver import RunContext
    from bilateral.experiments.result import NullReporter

    ctx = RunContext(loaded.experiment, loaded.scenario, None, NullReporter())
    split.results(ctx, traj)
    offline = run_experiment(load_scenario("ch2-mpc", CH2)).summary
    assert leader.counts.n_periods_commanded == split.n_periods and leader.counts.n_periods_held == 0
    assert ctx.summary["metric"] < 3.0 * offline["metric"]
    x = traj["x_true"]
    assert np.max(np.abs(x[:, 0])) > 1e-3  # the leader moved, and its motion is what was recorded
    assert np.max(np.abs(traj["obs"][:, 0] - x[:, 0])) < 1e-3  # the merged x_l is the leader's (encoder)


def test_ch4_split_on_a_simulated_link_keeps_the_tracking():
    loaded, split, leader, traj = two_sites_offline("ch4-maze", ["sim.duration=0.3"])
    from bilateral.experiments.driver import RunContext
    from bilateral.experiments.result import NullReporter

    ctx = RunContext(loaded.experiment, loaded.scenario, None, NullReporter())
    split.results(ctx, traj)
    offline = run_experiment(load_scenario("ch4-maze", ["sim.duration=0.3"])).summary
    rms, rms_off = np.array(ctx.summary["position_tracking_rms"]), np.array(offline["position_tracking_rms"])
    assert np.all(rms < 2.0 * rms_off + 1e-4)
    assert ctx.summary["port_energy_min"] > -1e-3


def test_ch4_delay_split_keeps_the_ports_passive_on_a_simulated_link():
    """TDPA's halves at two sites: the energy observed at the robots' ports never goes negative
    (as in the single-process ch4-delay run). Catches: the leader half's force not modulated by
    TDPA (the plain force reflection of the unprotected scheme)."""
    sets = ["sim.duration=1.5", "channel.delay_ms=0", "channel.loss=0", "channel.compare=false"]
    loaded, split, leader, traj = two_sites_offline("ch4-delay", sets)
    from bilateral.experiments.driver import RunContext
    from bilateral.experiments.result import NullReporter

    ctx = RunContext(loaded.experiment, loaded.scenario, None, NullReporter())
    split.results(ctx, traj)
    run = ctx.summary["runs"]["tdpa"]
    assert run["observed_energy_min"] > -1e-6 and not run["diverged"]
    offline = run_experiment(load_scenario("ch4-delay", sets)).summary["runs"]["tdpa"]
    assert run["tracking_rms"] < 2.0 * offline["tracking_rms"] + 1e-3


def test_teleop_two_processes(tmp_path):
    """The whole command: two processes over Zenoh on localhost, in real time."""
    out = tmp_path / "t"
    affinity = os.sched_getaffinity(0)
    r = CliRunner().invoke(
        main, ["teleop", "ch2-mpc", "--out", str(out), "--quiet", "--no-plots", *[f"--set={o}" for o in CH2]]
    )
    assert r.exit_code == 0, r.output
    assert os.sched_getaffinity(0) == affinity  # the site's pinning was undone
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] in ("ok", "deadlines_missed")
    link = s["link"]
    # 0 on a quiet machine (docs/realtime.md); a loaded one may drop a few at Zenoh's congestion limit
    sent = link["leader_to_follower"]["n_sent"] + link["follower_to_leader"]["n_sent"]
    assert link["n_lost"] <= 0.01 * sent and link["n_refused"] == 0
    assert link["latency_us"]["p50"] is not None and link["latency_us"]["p50"] < 20_000
    assert s["loop"]["n_periods"] > 0 and s["leader_site"]["loop"]["n_periods"] > 0
    assert s["leader_site"]["stopped_by"] == "follower site"
    assert (out / "run.npz").is_file() and (out / "leader_site" / "leader_site.json").is_file()
    # the leader's motion reached the follower site's controller (its observation of x_l moves);
    # how close the metric comes to the offline run's depends on the machine's load: it is measured
    # on a quiet machine (docs/realtime.md), the split itself is checked on the simulated link above
    obs = np.load(out / "run.npz")["obs"]
    assert np.ptp(obs[:, 0]) > 1e-3 and np.isfinite(s["metric"])


def test_a_silent_leader_stops_the_follower_and_says_so(tmp_path):
    """The leader site dies mid-run (no stop message): the follower site commands its device to
    rest, ends the run as failed with the reason, and keeps what was recorded."""
    port = free_port()
    loaded = load_scenario("ch2-mpc", ["run.duration=3.0", "run.transient=0.0"])
    # a timeout of 1 s: on a loaded machine this test's leader thread (no real-time priority) can be
    # kept from a step for more than 0.2 s, which the follower would take for the silence under test
    settings = LinkSettings(session="s", peer_timeout_s=1.0, start_timeout_s=30.0)
    lead_link = ZenohLink(LinkSettings(listen=(f"tcp/127.0.0.1:{port}",), session="s"), "leader", 0.002)
    site = LeaderSite(make_split("ch2-mpc", loaded.scenario, "leader"), lead_link, settings)

    def leader():
        import time

        n, end = 0, time.monotonic() + 40.0
        while n < 150 and time.monotonic() < end:  # 0.3 s after the follower's first command, then it vanishes
            if site.step() is False:
                break
            n += site.started
            time.sleep(0.002)
        lead_link.close()

    th = threading.Thread(target=leader)
    th.start()
    fol = LinkSettings(connect=(f"tcp/127.0.0.1:{port}",), session="s", peer_timeout_s=1.0)
    outcome = run_follower_site(loaded, tmp_path, fol, LoopSettings(priority=0))
    th.join()
    assert site.started, f"the follower site never commanded the leader: {outcome.summary.get('error')}"
    assert outcome.exit_code == 1
    assert "silent" in outcome.summary["error"] and "stopped" in outcome.summary["error"]
    saved = np.load(tmp_path / "run.npz")
    assert 0 < len(saved["t"]) < 1500


@pytest.mark.parametrize(
    "args, text",
    [
        (["teleop", "ch3-sim1"], "no two-site mode"),
        (["teleop", "ch2-mpc", "--role", "leader"], "--session"),
        (["teleop", "ch2-mpc", "--listen", "tcp/0.0.0.0:7447"], "beyond localhost"),
        (["teleop", "ch2-mpc", "--connect", "tcp/nowhere"], "malformed endpoint"),
        (["teleop", "ch2-mpc", "--set", "mpc.bogus=1"], "mpc.bogus"),
        (["teleop", "ch2-mpc", "--cpu", "99"], "--cpu"),
        (["teleop", "ch2-mpc", "--role", "follower", "--session", "x", "--start-timeout", "0.5",
          "--connect", "tcp/127.0.0.1:9"], "no message from the leader site"),
    ],
)  # fmt: skip
def test_teleop_bad_input(tmp_path, args, text):
    r = CliRunner().invoke(main, [*args, "--out", str(tmp_path / "o"), "--quiet", "--no-plots"])
    assert r.exit_code == 2, r.output
    assert text in r.output
