"""Two sites of one teleoperator: the leader device at one, the follower device and the controller at the other.

The leader site serves the leader device (and its operator), the follower site serves the
follower device and runs the controller, as in the thesis' set-ups where the controller closes
the loop around the follower. Each period the leader site publishes its measured state; the
follower site merges the newest leader state it has with its own measurement, runs the
controller and publishes the leader's command; the leader site applies the newest command it
has. The link is anything with the interface of :class:`Link`: a
:class:`~bilateral.runtime.link.ZenohLink` between two processes or machines, or a
:class:`~bilateral.runtime.link.SimulatedLink` over the seeded channels of :mod:`bilateral.channel`.

What each site sends and how it turns what it receives into its device's command is a
:class:`SiteSplit`: one per kind of controller (the chapter-2 MPC, the chapter-4 VIC, the delayed
VIC of :mod:`bilateral.teleoperation.delay`).

Safe states. Before the first command, after a stop and when the peer has been silent for
``peer_timeout_s``, the leader device gets its safe command (no force at the handle); a follower
site whose leader went silent commands the same to its device and ends the run, saying so
(:class:`PeerLost`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np

from bilateral.errors import BilateralError
from bilateral.runtime.link import LinkSettings, ZenohLink
from bilateral.runtime.wire import REFUSAL_CAUSES, Kind
from bilateral.sim.simulator import System, wrapped_time

__all__ = ["FollowerSite", "LeaderCounts", "LeaderSite", "Link", "Payload", "PeerLost", "SiteSplit", "link_summary"]

Payload = dict[str, np.ndarray]
"""A message's fields: named arrays (:mod:`bilateral.runtime.wire`)."""


class SiteSplit(Protocol):
    """How one teleoperator is cut into a leader site and a follower site.

    Attributes
    ----------
    name : str
        The name of the run's trajectory.
    Ts : float
        Control period [s].
    n_periods : int
        Periods in the run.
    system : System
        This site's plant or device (only its own robot live).
    controller : Controller
        The follower site's controller (``step(observation) -> command``).
    """

    name: str
    Ts: float
    n_periods: int
    system: Any
    controller: Any

    def leader_state(self, obs: Any, signals: dict[str, Any]) -> Payload:
        """What the leader site publishes this period.

        Parameters
        ----------
        obs : observation
            The leader site's measurement of this period (its system's ``observe()``).
        signals : dict
            The leader site's recorded values of this period (its system's ``signals()``).
        """
        ...

    def merge(self, obs: Any, leader: Payload) -> Any:
        """The controller's observation: the follower site's own ``obs`` with the newest leader state."""
        ...

    def merge_signals(self, signals: dict[str, Any], leader: Payload) -> dict[str, Any]:
        """The follower site's record of the period, the leader's signals as they arrived."""
        ...

    def leader_command(self, u: Any) -> Payload:
        """What the follower site sends back of the controller's command ``u``."""
        ...

    def apply_leader(self, command: Payload | None, obs: Any) -> Any:
        """The leader device's command from the newest message.

        Parameters
        ----------
        command : Payload or None
            The newest command from the follower site (None: none arrived, hold the last).
        obs : observation
            The leader site's measurement of this period.
        """
        ...

    def safe_leader(self, obs: Any) -> Any:
        """The leader device's safe command (no force at its handle) at the measurement ``obs``."""
        ...

    def follower_command(self, u: Any) -> Any:
        """The follower device's part of the controller's command ``u``."""
        ...

    def safe_follower(self, obs: Any) -> Any:
        """The follower device's safe command (no force at its handle) at the measurement ``obs``."""
        ...


class PeerLost(BilateralError):
    """The other site went silent during the run."""


class Link(Protocol):
    """What a site needs of its link: a :class:`~bilateral.runtime.link.ZenohLink`, or a
    :class:`~bilateral.runtime.link.SimulatedLink` over the seeded channels of
    :mod:`bilateral.channel`.

    Attributes
    ----------
    stopped : bool
        The peer has sent a STOP message.
    """

    stopped: bool

    def send(self, t: float, payload: Any, kind: Kind = ...) -> int:
        """Send one message and return its sequence number.

        Parameters
        ----------
        t : float
            This site's run time [s].
        payload : Payload
            The message's named arrays.
        kind : Kind
            What the message carries (default: a STATE).
        """
        ...

    def receive(self, t: float) -> Any:
        """The newest accepted message that arrived by the run time ``t`` [s] (a packet with
        ``seq`` and ``payload``), or None if none did."""
        ...

    def wait_arrival(self, until_ns: int) -> bool:
        """Block until a message arrives or ``time.perf_counter_ns()`` reaches ``until_ns``."""
        ...

    def silent_for(self) -> float:
        """Seconds [s] since the last accepted message arrived (inf if none yet)."""
        ...

    def begin(self) -> None:
        """The run starts now: what arrived until here is left out of the link's counts."""
        ...


# ====================================================================== the follower site
class FollowerSite:
    """The follower site as the closed loop sees it: its own plant, the leader from the link.

    It has the interface of a simulated :class:`~bilateral.sim.simulator.System` (``t``,
    ``observe``, ``advance``, ``signals``), so the closed loop runs the controller on it unchanged.

    Parameters
    ----------
    split : SiteSplit
        How the teleoperator is cut into the two sites; its ``system`` is this site's plant.
    link : Link
        The link to the leader site.
    first : Payload
        The leader state used until one arrives over the link (the leader's first message).
    peer_timeout_s : float
        Silence of the leader site [s] after which the follower device is stopped and the run
        ends (:class:`PeerLost`).
    state_wait_s : float
        How long [s] :meth:`observe` waits for this period's leader state when none has arrived
        (0: no wait, the newest one at hand is used).
    """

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

    t = wrapped_time("system")
    """The plant's run time [s] (settable)."""

    def observe(self) -> Any:
        """The controller's observation: the follower plant's measurement merged with the newest
        leader state from the link.

        Raises
        ------
        PeerLost
            The leader site has been silent for more than ``peer_timeout_s``; the follower device
            was given its safe command and the leader site told to stop.
        """
        if not self._begun:  # the paced loop has started: latencies count from here
            self.link.begin()
            self._begun = True
        pkt = self.link.receive(self.system.t)
        if pkt is None and self._wait_ns > 0:  # this period's leader state may be on its way
            end = time.perf_counter_ns() + self._wait_ns
            while pkt is None and time.perf_counter_ns() < end:
                self.link.wait_arrival(end)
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
        """Send the leader's part of the controller's command ``u`` to the leader site (with the
        sequence number of the leader state it answers), and hold the follower's part on the plant
        for one period."""
        command = self.split.leader_command(u)
        command["answers"] = np.array(float(self.leader_seq))  # the leader state this command answers
        self.link.send(self.system.t, command, Kind.COMMAND)
        self.system.advance(self.split.follower_command(u))

    def signals(self) -> dict[str, Any]:
        """The period's record: the plant's signals, the leader's as they arrived, and
        ``leader_seq``, the sequence number of the leader state in use (-1: the first one)."""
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
    """The follower site's ``link`` record: both directions, each direction's loss counted against
    what its sender sent (``report``: the leader site's report, None if none arrived)."""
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
        "n_refused_by_cause": {
            c: int(l2f.get("n_refused_by_cause", {}).get(c, 0)) + int(f2l.get("n_refused_by_cause", {}).get(c, 0))
            for c in REFUSAL_CAUSES
        },
        "leader_to_follower": l2f,
        "follower_to_leader": f2l,
    }


@dataclass
class LeaderCounts:
    """What the periods of the leader site were, counted by :class:`LeaderSite`.

    Attributes
    ----------
    n_periods_waiting : int
        Periods before the first command (the device held still, the simulated world not started).
    n_periods_commanded : int
        Periods in which a new command arrived.
    n_periods_answered : int
        Of those, the periods whose command answered this period's state, within
        ``command_wait`` (one round trip in the period).
    n_periods_held : int
        Periods in which no new command arrived and the last one was held.
    stopped_by : str
        Why the run ended (``"follower site"``, a timeout), empty while it runs.
    """

    n_periods_waiting: int = 0
    n_periods_commanded: int = 0
    n_periods_answered: int = 0  # the command applied answered this period's state (one round trip)
    n_periods_held: int = 0
    stopped_by: str = ""


class LeaderSite:
    """One period of the leader site per :meth:`step`: publish the state, apply the newest command.

    Parameters
    ----------
    split : SiteSplit
        How the teleoperator is cut into the two sites; its ``system`` is the leader's plant or device.
    link : Link
        The link to the follower site.
    settings : LinkSettings
        ``command_wait`` (the fraction of a period to wait for the answering command),
        ``start_timeout_s`` and ``peer_timeout_s`` [s].
    """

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
        """Serve one period; False when the run is over (``counts.stopped_by`` says why).

        Parameters
        ----------
        k : int
            The period's index (the paced loop's; not used).
        """
        system, link, counts = self.system, self.link, self.counts
        entered = time.perf_counter_ns()
        self.obs = system.observe()
        seq = link.send(system.t, self.split.leader_state(self.obs, dict(system.signals())))
        pkt = link.receive(system.t)
        if self.started and self._wait_ns > 0:  # wait (a while) for the command that answers this state
            end = entered + self._wait_ns  # from the start of the period's work: the rest is the plant's
            while not link.stopped and (pkt is None or pkt.payload["answers"] < seq) and time.perf_counter_ns() < end:
                link.wait_arrival(end)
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
