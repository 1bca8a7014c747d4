"""Two sites: the leader device at one, the follower device and the controller at the other.

``bilateral teleop SCENARIO`` runs a scenario as a teleoperator does: the leader site serves the
leader device (and its operator), the follower site serves the follower device and runs the
controller, as in the thesis' set-ups where the controller closes the loop around the follower.
Each period the leader site publishes its measured state; the follower site merges the newest
leader state it has with its own measurement, runs the controller and publishes the leader's
command; the leader site applies the newest command it has. The link is anything with the
interface of :class:`~bilateral.channel.Channel`: a :class:`~bilateral.runtime.link.ZenohLink`
between two processes or machines, or a simulated channel.

A site's plant is the scenario's simulated system with only its own robot live (the chapter-2
robots are uncoupled but through the controller; the chapter-4 system simulates one robot per
site, :meth:`~bilateral.sim.teleop3dof.TeleopSystem3DoF.only`). What the follower site records
of the leader is what arrived from it.

Safe states. Before the first command, after a stop and when the peer has been silent for
``peer_timeout_s``, the leader device gets its safe command (no force at the handle: zero for
the 1-DoF device, gravity compensation only for the 3-DoF arm); a follower site whose leader
went silent commands the same to its device and ends the run, saying so.

The follower site's ``summary.json`` is the offline one (same metrics, same keys) plus ``loop``
(the follower site's timing), ``leader_site`` (the leader site's ``loop`` and counts) and
``link {latency_us, n_lost, n_late, n_refused, leader_to_follower, follower_to_leader}``.
"""

from __future__ import annotations

import json
import time
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from bilateral.errors import BilateralError
from bilateral.experiments.config import LoadedScenario
from bilateral.experiments.driver import Plotter, RunContext, RunOutcome, run_to_dir
from bilateral.experiments.result import Reporter
from bilateral.experiments.sites import Payload, SiteSplit, check_two_sites, make_split
from bilateral.runtime.link import LinkSettings, ZenohLink
from bilateral.runtime.loop import LoopSettings, RealtimeLoop
from bilateral.runtime.wire import Kind
from bilateral.sim.simulator import Recorder, System


class PeerLost(BilateralError):
    """The other site went silent during the run."""


class Link(Protocol):
    """What a site needs of its link: a :class:`~bilateral.runtime.link.ZenohLink`, or a
    :class:`~bilateral.runtime.link.SimulatedLink` over the seeded channels of
    :mod:`bilateral.channel`."""

    stopped: bool

    def send(self, t: float, payload: Any, kind: Kind = ...) -> int: ...

    def receive(self, t: float) -> Any: ...

    def silent_for(self) -> float: ...

    def begin(self) -> None: ...


# ====================================================================== the follower site
class FollowerSite:
    """The follower site as the closed loop sees it: its own plant, the leader from the link."""

    def __init__(
        self, split: SiteSplit, link: Link, first: Payload, peer_timeout_s: float, state_wait_s: float = 0.0
    ) -> None:
        self.split, self.link, self.peer_timeout = split, link, peer_timeout_s
        self._wait_ns = int(state_wait_s * 1e9)
        self.system: System = split.system
        self.Ts = split.Ts
        self.leader, self.leader_seq = first, -1
        self._obs: Any = None
        self._begun = False

    @property
    def t(self) -> float:
        return self.system.t

    @t.setter
    def t(self, value: float) -> None:
        self.system.t = value

    def observe(self) -> Any:
        if not self._begun:  # the paced loop has started: latencies count from here
            self.link.begin()
            self._begun = True
        pkt = self.link.receive(self.system.t)
        if pkt is None and self._wait_ns > 0:  # this period's leader state may be on its way
            end = time.perf_counter_ns() + self._wait_ns
            while pkt is None and time.perf_counter_ns() < end:
                time.sleep(20e-6)
                pkt = self.link.receive(self.system.t)
        if pkt is not None:
            self.leader, self.leader_seq = pkt.payload, pkt.seq
        elif self.link.silent_for() > self.peer_timeout:
            self.stop()
            raise PeerLost(
                f"the leader site has been silent for {self.link.silent_for():.3g} s at t = {self.system.t:.3f} s; "
                "the follower device was stopped (no force at its handle)"
            )
        self._obs = self.system.observe()
        return self.split.merge(self._obs, self.leader)

    def advance(self, u: Any) -> None:
        command = self.split.leader_command(u)
        command["answers"] = np.array(float(self.leader_seq))  # the leader state this command answers
        self.link.send(self.system.t, command, Kind.COMMAND)
        self.system.advance(self.split.follower_command(u))

    def signals(self) -> dict[str, Any]:
        sig = self.split.merge_signals(dict(self.system.signals()), self.leader)
        sig["leader_seq"] = self.leader_seq
        return sig

    def stop(self) -> None:
        """Zero force at the follower's handle, and tell the leader site to stop."""
        if self._obs is not None:
            self.system.advance(self.split.safe_follower(self._obs))
        for _ in range(3):
            self.link.send(self.system.t, {}, Kind.STOP)


def link_summary(link: ZenohLink, report: dict[str, Any] | None) -> dict[str, Any]:
    """``link``: both directions, each direction's loss counted against what its sender sent."""
    link.receive(0.0)  # count what arrived while the run was closing
    peer = (report or {}).get("link", {})
    l2f = link.stats.received(peer_sent=peer.get("n_sent"))
    f2l = dict(peer.get("received", {}))
    if f2l:
        f2l["n_sent"] = link.stats.n_sent
        f2l["n_lost"] = max(0, link.stats.n_sent - int(f2l["n_before_run"]) - int(f2l["n_received"]))
    return {
        "latency_us": l2f["latency_us"],
        "n_lost": l2f["n_lost"] + int(f2l.get("n_lost", 0)),
        "n_late": l2f["n_late"] + int(f2l.get("n_late", 0)),
        "n_refused": l2f["n_refused"] + int(f2l.get("n_refused", 0)),
        "leader_to_follower": l2f,
        "follower_to_leader": f2l,
    }


def follower_run(settings: LinkSettings):
    """The follower site as an experiment function (``ctx`` paces it when run in real time)."""

    def run(sc: Any, ctx: RunContext) -> None:
        split = make_split(ctx.experiment.name, sc, "follower")
        link = ZenohLink(settings, "follower", split.Ts)
        try:
            ctx.reporter.start(1, "follower site: waiting for the leader site")
            first = link.wait_for_peer(settings.start_timeout_s)
            site = FollowerSite(split, link, first.payload, settings.peer_timeout_s, settings.state_wait * split.Ts)
            rec = Recorder(split.n_periods)
            link.receive(0.0)  # the newest state: the follower's periods begin just after the leader's arrive
            try:
                ctx.closed_loop(split.name, site, split.controller, split.n_periods, rec, phase_ns=link.phase_ns())
            finally:
                site.stop()
                report = link.wait_for_report(5.0)
                ctx.summary["leader_site"] = report if report is not None else {"error": "no report arrived"}
                ctx.summary["link"] = link_summary(link, report)
            split.results(ctx, rec.trajectory())
            ctx.reporter.advance("follower site done")
        finally:
            link.close()

    return run


def run_follower_site(
    loaded: LoadedScenario,
    out_dir: Path,
    settings: LinkSettings,
    pacing: LoopSettings,
    reporter: Reporter | None = None,
    plotter: Plotter | None = None,
) -> RunOutcome:
    """The follower site of ``bilateral teleop``: writes ``summary.json`` into ``out_dir``."""
    check_two_sites(loaded.experiment.name)
    experiment = replace(loaded.experiment, run=follower_run(settings), realtime=True)
    return run_to_dir(replace(loaded, experiment=experiment), out_dir, reporter, plotter, realtime=pacing)


# ====================================================================== the leader site
@dataclass
class LeaderCounts:
    """Periods of the leader site: before the first command (the device held still, the simulated
    world not started), with a new command (of which: the one that answered this period's state,
    within ``command_wait``), with the last command held (none new arrived)."""

    n_periods_waiting: int = 0
    n_periods_commanded: int = 0
    n_periods_answered: int = 0  # the command applied answered this period's state (one round trip)
    n_periods_held: int = 0
    stopped_by: str = ""


class LeaderSite:
    """One period of the leader site per :meth:`step`: publish the state, apply the newest command."""

    def __init__(self, split: SiteSplit, link: Link, settings: LinkSettings) -> None:
        self.split, self.link, self.settings = split, link, settings
        self.system = split.system
        self.counts = LeaderCounts()
        self.cmd: Any = None
        self.obs: Any = None
        self.started = False
        self._limit = int(round(settings.start_timeout_s / split.Ts))
        self._wait_ns = int(settings.command_wait * split.Ts * 1e9)

    def step(self, k: int = 0) -> bool:
        """Serve one period; False when the run is over (``counts.stopped_by`` says why)."""
        system, link, counts = self.system, self.link, self.counts
        entered = time.perf_counter_ns()
        self.obs = system.observe()
        seq = link.send(system.t, self.split.leader_state(self.obs, dict(system.signals())))
        pkt = link.receive(system.t)
        if self.started and self._wait_ns > 0:  # wait (a while) for the command that answers this state
            end = entered + self._wait_ns  # from the start of the period's work: the rest is the plant's
            while not link.stopped and (pkt is None or pkt.payload["answers"] < seq) and time.perf_counter_ns() < end:
                time.sleep(20e-6)
                pkt = link.receive(system.t) or pkt
            if pkt is not None and pkt.payload["answers"] >= seq:
                counts.n_periods_answered += 1
        if link.stopped:
            counts.stopped_by = "follower site"
            return False
        if pkt is not None:
            if not self.started:
                link.begin()
            self.started = True
            counts.n_periods_commanded += 1
        elif not self.started:
            counts.n_periods_waiting += 1
            if counts.n_periods_waiting > self._limit:
                counts.stopped_by = "no command from the follower site"
                return False
            return True  # the device holds still, the simulated world waits for the controller
        elif link.silent_for() > self.settings.peer_timeout_s:
            counts.stopped_by = f"follower site silent for {link.silent_for():.3g} s"
            return False
        else:
            counts.n_periods_held += 1
        # the split turns the newest command into the device's (or holds the last one)
        self.cmd = self.split.apply_leader(pkt.payload if pkt is not None else None, self.obs)
        system.advance(self.cmd)
        return True

    def stop(self) -> None:
        """Leave the device without force at its handle."""
        if self.obs is not None:
            self.system.advance(self.split.safe_leader(self.obs))


def run_leader_site(
    loaded: LoadedScenario, settings: LinkSettings, pacing: LoopSettings, out_dir: Path | None = None
) -> dict[str, Any]:
    """The leader site of ``bilateral teleop``: serve the leader device until the follower site
    stops the run (or goes silent); send the follower site this site's report and return it."""
    split = make_split(loaded.experiment.name, loaded.scenario, "leader")
    link = ZenohLink(settings, "leader", split.Ts)
    site = LeaderSite(split, link, settings)
    try:
        stats = RealtimeLoop(replace(pacing, period=split.Ts), site.step).run(10**9)
        site.stop()
        report = {
            "loop": stats.summary(),
            "link": {"n_sent": link.stats.n_sent, "received": link.stats.received()},
            "counts": vars(site.counts),
            "stopped_by": site.counts.stopped_by,
        }
        for _ in range(3):
            link.send(split.system.t, report, Kind.REPORT)
    finally:
        link.close()
    if out_dir is not None:
        out_dir.mkdir(parents=True, exist_ok=True)
        (out_dir / "leader_site.json").write_text(json.dumps(report, indent=2))
    return report
