"""A network link between the leader site and the follower site, over Zenoh.

:class:`ZenohLink` has the interface of the simulated :class:`~bilateral.channel.Channel`
(``send(t, payload)``, ``receive(t) -> Packet | None``, the newest packet wins, older arrivals
are stale), so a site's code runs unchanged on a simulated delay or on a real link.

Who may connect, and what a message proves (``docs/wire.md`` has the exact protocol):

* by default both sites bind to and connect through ``127.0.0.1`` only, multicast scouting off;
* an endpoint beyond localhost must be ``tls/`` (or ``quic/``) with certificates (``tls_root_ca``,
  ``tls_certificate``, ``tls_private_key``; mutual authentication is switched on, the files are
  checked when the link opens, :func:`check_certificates`), and needs a pre-shared ``secret``;
  Zenoh's user/password authentication (``user``, ``password``, ``credentials_file``) is allowed
  on top of TLS only. ``insecure_plaintext=True`` allows a plain endpoint beyond localhost or
  user/password in clear, and warns each time a link opens (:class:`LinkWarning`);
* every message is tagged with HMAC-SHA256 under a key of this pairing, derived from the secret,
  the session id and both sites' fresh nonces (:class:`Endpoint`); a message whose tag does not
  verify, of another session, replayed or pushed ahead in sequence, malformed or too large is
  refused, counted by cause (``stats.n_refused``) and never reaches a device.

The subscriber queues samples in Zenoh's own (Rust) FIFO without taking the interpreter lock;
the site's loop drains it once a period, so a paced loop that spins does not delay delivery.
"""

from __future__ import annotations

import collections
import threading
import time
import warnings
from typing import Any

from bilateral.channel import Channel, Packet
from bilateral.errors import InputError
from bilateral.runtime.endpoint import HELD_MESSAGES, HELLO_INTERVAL_S, Endpoint, LinkStats
from bilateral.runtime.linksettings import (
    ENDPOINT,
    LINK_REFUSAL_CAUSES,
    LinkRefused,
    LinkSettings,
    LinkWarning,
    PeerTimeout,
    check_certificates,
)
from bilateral.runtime.probe import handshake_refusal
from bilateral.runtime.wire import (
    MAX_MESSAGE_BYTES,
    ROLES,
    Kind,
    Message,
    Role,
)

__all__ = [
    "ENDPOINT",
    "HELD_MESSAGES",
    "HELLO_INTERVAL_S",
    "KEY_PREFIX",
    "LINK_REFUSAL_CAUSES",
    "Endpoint",
    "LinkRefused",
    "LinkSettings",
    "LinkStats",
    "LinkWarning",
    "PeerTimeout",
    "Role",
    "SimulatedLink",
    "ZenohLink",
    "check_certificates",
]

KEY_PREFIX = "bilateral/teleop"
"""Each site publishes on ``KEY_PREFIX/<its role>`` and subscribes to its peer's key."""


# ====================================================================== the link
class ZenohLink:
    """One site's end of the link: publishes on its own key, subscribes to the peer's.

    Parameters
    ----------
    settings : LinkSettings
        Where the sites meet and who may join.
    role : {"leader", "follower"}
        This site.
    period : float
        This site's control period [s] (a later arrival counts as late).

    Raises
    ------
    LinkRefused
        A TLS file is unfit (:func:`check_certificates`), or Zenoh refuses to open.

    Warns
    -----
    LinkWarning
        For each of :meth:`LinkSettings.exposures`.
    """

    def __init__(self, settings: LinkSettings, role: Role, period: float) -> None:
        import zenoh

        if role not in ROLES:
            raise InputError("--role", f"must be 'leader' or 'follower', got {role!r}")
        check_certificates(settings)
        for exposure in settings.exposures():
            warnings.warn(exposure, LinkWarning, stacklevel=2)
        self.settings, self.role, self.period = settings, role, period
        self.endpoint = Endpoint(settings.psk, settings.session, role)
        self.stats = LinkStats(period, n_refused=self.endpoint.refused)
        self.reports: list[Message] = []
        self.stopped = False
        self._newest = -1
        self.last_arrival_ns: int | None = None
        self._begun_ns = 0  # when the run began (begin): silence counts from then at the earliest
        self.last_sent_wall_ns: int | None = None
        try:
            self.session = zenoh.open(settings.zenoh_config())
        except zenoh.ZError as exc:
            raise InputError("--listen/--connect", f"cannot open the link: {exc}") from None
        peer = "follower" if role == "leader" else "leader"
        self._pub = self.session.declare_publisher(
            f"{KEY_PREFIX}/{role}",
            congestion_control=zenoh.CongestionControl.DROP,
            priority=zenoh.Priority.REAL_TIME,
            express=True,
        )
        # the callback only stamps the arrival and queues the bytes (None: too large to copy);
        # every check runs in the site's loop (poll), so the callback holds the interpreter lock
        # for a microsecond
        self._arrived: collections.deque[tuple[int, bytes | None]] = collections.deque(maxlen=settings.queue)
        self._signal = threading.Event()  # set by each arrival (wait_arrival)

        def arrived(sample: Any) -> None:
            body = sample.payload
            self._arrived.append((time.time_ns(), body.to_bytes() if len(body) <= MAX_MESSAGE_BYTES else None))
            self._signal.set()

        self._sub = self.session.declare_subscriber(f"{KEY_PREFIX}/{peer}", arrived)
        self._pending: collections.deque[tuple[Message, int]] = collections.deque()

    @property
    def paired(self) -> bool:
        """Whether this end has paired with its peer (:attr:`Endpoint.paired`)."""
        return self.endpoint.paired

    # ------------------------------------------------------------ sending
    def send(self, t: float, payload: Any, kind: Kind = Kind.STATE) -> int:
        """Publish one message.

        Before the pairing is complete this publishes the handshake only, and returns -1.

        Parameters
        ----------
        t : float
            This site's run time [s].
        payload : dict
            Named arrays (STATE, COMMAND, STOP), or a JSON object (REPORT).
        kind : Kind
            What the message carries.

        Returns
        -------
        int
            Its sequence number, -1 if nothing was sent (not paired yet).
        """
        if not self.endpoint.confirmed:
            self.poll()  # the handshake goes on while this site only sends
        sealed = self.endpoint.seal(kind, t, payload, time.time_ns())
        if sealed is None:
            return -1
        seq, data = sealed
        self._pub.put(data)
        if kind in (Kind.STATE, Kind.COMMAND):  # the data of the run; STOP and REPORT are not counted
            self.stats.n_sent += 1
        return seq

    # ------------------------------------------------------------ receiving
    def poll(self) -> None:
        """Move every sample Zenoh has queued into the link, checking each one, and go on with
        the handshake (a HELLO if one is due)."""
        while self._arrived:
            arrival, data = self._arrived.popleft()
            if data is None:
                self.endpoint.refused["size"] += 1
                continue
            for msg, at in self.endpoint.open(data, arrival, lazy=True):
                if msg.kind == Kind.REPORT:
                    self.reports.append(msg)
                    continue
                if msg.kind == Kind.STOP:
                    self.stopped = True
                self._pending.append((msg, at))
        hello = self.endpoint.hello(time.monotonic_ns())
        if hello is not None:
            self._pub.put(hello)

    def wait_arrival(self, until_ns: int) -> bool:
        """Block until a sample arrives or ``time.perf_counter_ns()`` reaches ``until_ns``; True if one is
        queued. The thread sleeps meanwhile (a real-time loop that polled would keep a core, and the
        interpreter lock, from the threads that deliver the samples)."""
        remaining = until_ns - time.perf_counter_ns()
        if remaining <= 0:
            return bool(self._arrived)
        self._signal.clear()
        if self._arrived:
            return True
        return self._signal.wait(remaining * 1e-9)

    def receive(self, t: float) -> Packet | None:
        """The newest accepted message that arrived since the last call.

        Parameters
        ----------
        t : float
            This site's run time [s] (the packet's arrival time).

        Returns
        -------
        Packet or None
            None if no new accepted STATE or COMMAND arrived.
        """
        self.poll()
        st = self.stats
        fresh: list[Message] = []
        while self._pending:
            msg, arrival = self._pending.popleft()
            self.last_arrival_ns = arrival
            if msg.kind == Kind.STOP:
                continue
            if msg.wall_ns < self._begun_ns:  # sent before this site's run began: start-up, not counted
                if msg.seq > self._newest:
                    fresh.append(msg)
                continue
            st.n_received += 1
            if st.first_seq is None:
                st.first_seq = msg.seq
            st.last_seq = max(st.last_seq, msg.seq)
            latency = (arrival - msg.wall_ns) * 1e-3
            st.latency_us.append(latency)
            if latency > self.period * 1e6:
                st.n_late += 1
            if msg.seq <= self._newest:
                st.n_stale += 1
                continue
            fresh.append(msg)
        # only the newest is decoded (the others are overtaken: entered in the window undecoded)
        best = self.endpoint.take(fresh)
        top = best.seq if best is not None else -1  # the ones above it were refused after all
        st.n_received -= sum(1 for m in fresh if m.seq > top and m.wall_ns >= self._begun_ns)
        if best is None:
            return None
        self._newest = best.seq
        st.age_us.append((time.time_ns() - best.wall_ns) * 1e-3)
        self.last_sent_wall_ns = best.wall_ns
        return Packet(best.seq, best.t, t, best.payload)

    def begin(self) -> None:
        """The run starts now: what was sent until here (while the sites were starting up) is left out
        of the counts and the latencies, also when it arrives later (a backlog that this site's
        start-up held up); refused messages stay counted. The peer's silence counts
        from here at the earliest: a site whose own start-up took longer than ``peer_timeout_s``
        after the last message (its peer waiting for its first command) does not take that for
        a silent peer."""
        self.receive(0.0)
        self._begun_ns = time.time_ns()
        st = self.stats
        st.latency_us.clear()
        st.age_us.clear()
        st.n_late = st.n_received = st.n_stale = 0
        st.first_seq = None

    def phase_ns(self) -> int | None:
        """When the newest accepted message was sent, on this machine's ``perf_counter_ns`` clock,
        plus the phase offset (None before any message): the instant a loop that keeps step with
        the peer's aligns to. Taken from the sender's wall clock, so that a late arrival (this site
        still busy starting) does not shift it; across machines, clock offsets shift it too, and
        the receiving loop's wait (``state_wait``) covers what is left.

        Returns
        -------
        int or None
            The instant [ns, ``perf_counter_ns``].
        """
        if self.last_sent_wall_ns is None:
            return None
        age = time.time_ns() - self.last_sent_wall_ns
        return time.perf_counter_ns() - age + int(self.settings.phase_offset_us * 1e3)

    def silent_for(self) -> float:
        """Seconds since the last accepted message arrived, or since :meth:`begin` if that came
        later (inf if none arrived yet); refused ones do not count.

        Returns
        -------
        float
            [s].
        """
        if self.last_arrival_ns is None:
            return float("inf")
        return (time.time_ns() - max(self.last_arrival_ns, self._begun_ns)) * 1e-9

    def peer_refusal(self, waited_s: float) -> LinkRefused:
        """The error that says why nothing was accepted from the peer, by what was refused.

        Parameters
        ----------
        waited_s : float
            How long this site waited [s].

        Returns
        -------
        LinkRefused
            ``authentication`` (messages whose tag did not verify: another secret), ``session``
            (messages of another session), the transport's refusal that a connecting site sees at
            the peer's endpoint (:func:`~bilateral.runtime.probe.handshake_refusal`: a password or a
            certificate), or :class:`PeerTimeout` (``peer_absent``).
        """
        r = self.stats.n_refused
        text = f"no message from the {self.endpoint.peer} site in {waited_s:g} s"
        if r["tag"]:
            return LinkRefused("authentication", f"{text}: {r['tag']} refused whose tag did not verify "
                               "(another secret, or a forger)")  # fmt: skip
        if r["session"]:
            return LinkRefused("session", f"{text}: {r['session']} refused of another session (another --session?)")
        refusal = handshake_refusal(self.settings) if self.settings.connect else None
        if refusal is not None:
            return refusal
        if not self.settings.connect:
            text += " (if it runs, its transport refused this site, and it names the cause: password, certificate)"
        return PeerTimeout(text)

    def wait_for_peer(self, timeout: float) -> Packet:
        """Block until the peer's first accepted message arrives.

        Parameters
        ----------
        timeout : float
            How long to wait [s].

        Returns
        -------
        Packet
            The first message.

        Raises
        ------
        LinkRefused
            After ``timeout`` s, with the cause (:meth:`peer_refusal`).
        """
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            pkt = self.receive(0.0)
            if pkt is not None:
                return pkt
            time.sleep(0.0002)
        raise self.peer_refusal(timeout)

    def wait_for_report(self, timeout: float) -> dict[str, Any] | None:
        """Wait for the peer's end-of-run report.

        Parameters
        ----------
        timeout : float
            How long to wait [s].

        Returns
        -------
        dict or None
            The newest report, None if none arrived.
        """
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.poll()
            if self.reports:
                payload: dict[str, Any] = self.reports[-1].payload
                return payload
            time.sleep(0.005)
        return None

    def close(self) -> None:
        """Undeclare the publisher and the subscriber and close the Zenoh session."""
        try:
            self._sub.undeclare()
            self._pub.undeclare()
        finally:
            self.session.close()


class SimulatedLink:
    """A site's end of a simulated link, with the interface of :class:`ZenohLink`; times are the
    sites' simulated times [s].

    Parameters
    ----------
    tx : Channel
        The seeded channel to the peer.
    rx : Channel
        The seeded channel from the peer.
    """

    def __init__(self, tx: Channel, rx: Channel) -> None:
        self.tx, self.rx = tx, rx
        self.stopped = False
        self._now = 0.0
        self._last: float | None = None
        self._seq = 0

    def send(self, t: float, payload: Any, kind: Kind = Kind.STATE) -> int:
        """Send one message (as :meth:`ZenohLink.send`).

        Parameters
        ----------
        t : float
            This site's simulated time [s].
        payload : dict
            Named arrays, or a report's JSON object.
        kind : Kind
            What the message carries.

        Returns
        -------
        int
            Its sequence number.
        """
        self.tx.send(t, (kind, payload))
        self._seq += 1
        return self._seq - 1

    def receive(self, t: float) -> Packet | None:
        """The newest message delivered by ``t`` (see :meth:`ZenohLink.receive`)."""
        self._now = t
        pkt = self.rx.receive(t)
        if pkt is None:
            return None
        self._last = t
        kind, payload = pkt.payload
        if kind == Kind.STOP:
            self.stopped = True
            return None
        return Packet(pkt.seq, pkt.t_sent, pkt.t_arrival, payload)

    def wait_arrival(self, until_ns: int) -> bool:
        """Sleep a short while (at most until ``until_ns``, ``time.perf_counter_ns``); the simulated
        channel delivers by the sites' simulated times, so False."""
        remaining = until_ns - time.perf_counter_ns()
        if remaining > 0:
            time.sleep(min(20e-6, remaining * 1e-9))
        return False

    def silent_for(self) -> float:
        """Simulated seconds since the last message (inf if none yet)."""
        return float("inf") if self._last is None else self._now - self._last

    def begin(self) -> None:
        """The run starts now (nothing to reset on a simulated link)."""
