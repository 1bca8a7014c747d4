"""A network link between the leader site and the follower site, over Zenoh.

:class:`ZenohLink` has the interface of the simulated :class:`~bilateral.channel.Channel`
(``send(t, payload)``, ``receive(t) -> Packet | None``, the newest packet wins, older arrivals
are stale), so a site's code runs unchanged on a simulated delay or on a real link.

Who may connect (see ``docs/realtime.md``):

* by default both sites bind to and connect through ``127.0.0.1`` only, multicast scouting off;
* an endpoint beyond localhost is refused unless the link is authenticated: TLS with client
  certificates (``tls_root_ca``, ``tls_certificate``, ``tls_private_key``; mutual authentication
  is switched on), or Zenoh's user/password authentication (``user``, ``password``, and on the
  listening site ``credentials_file`` with one ``user:password`` per line), or ``insecure=True``
  said explicitly;
* every message carries the session's token (:func:`~bilateral.runtime.wire.session_token`);
  a message with another token is refused and counted (``n_refused``) and never reaches a device.

The subscriber queues samples in Zenoh's own (Rust) FIFO without taking the interpreter lock;
the site's loop drains it once a period, so a paced loop that spins does not delay delivery.
"""

from __future__ import annotations

import collections
import ipaddress
import json
import re
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

import numpy as np

from bilateral.channel import Channel, Packet
from bilateral.errors import InputError
from bilateral.runtime.wire import Kind, Message, WireError, decode, encode, session_token
from bilateral.validation import check_positive

ENDPOINT = re.compile(r"^(tcp|tls|udp|quic)/(\[[0-9a-fA-F:]+\]|[^:/\s]+):(\d{1,5})$")
KEY_PREFIX = "bilateral/teleop"
Role = Literal["leader", "follower"]


def _is_local(host: str) -> bool:
    host = host.strip("[]")
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class LinkSettings:
    """Where the sites meet and who may join.

    ``listen`` / ``connect``: Zenoh endpoints ``proto/host:port`` (``tcp``, ``tls``, ``udp``,
    ``quic``); ``session``: the id both sites must share; ``peer_timeout_s``: silence after
    which the peer counts as gone; ``start_timeout_s``: how long a site waits for its peer's
    first message; ``command_wait``: the fraction of its period the leader site waits, after
    publishing its state, for the command that answers it (then it holds the last one);
    ``state_wait``: the fraction of its period the follower site waits for a leader state newer
    than the one it used last (then it uses that one again);
    ``phase_offset_us``: how long after a leader state is sent the follower site's period begins
    (its schedule is locked to the leader's, so that one round trip fits in one period).
    """

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    session: str = "bilateral"
    user: str = ""
    password: str = ""
    credentials_file: str = ""
    tls_root_ca: str = ""
    tls_certificate: str = ""
    tls_private_key: str = ""
    insecure: bool = False
    peer_timeout_s: float = 0.5
    start_timeout_s: float = 15.0
    queue: int = 4096
    command_wait: float = 0.6
    state_wait: float = 0.25
    phase_offset_us: float = 300.0

    def __post_init__(self) -> None:
        for name in ("listen", "connect"):
            for ep in getattr(self, name):
                m = ENDPOINT.match(ep)
                if m is None or not 0 < int(m.group(3)) < 65536:
                    raise InputError(f"--{name}", f"malformed endpoint {ep!r}; expected e.g. tcp/127.0.0.1:7447")
                if m.group(1) == "tls" and not self.tls:
                    raise InputError(f"--{name}", f"{ep}: a tls endpoint needs --tls-root-ca, --tls-cert and --tls-key")
                if not _is_local(m.group(2)) and not (self.tls or self.usrpwd or self.insecure):
                    raise InputError(
                        f"--{name}",
                        f"{ep} is beyond localhost: a link that carries force commands needs TLS client "
                        "certificates or user/password authentication (or --insecure, said on purpose)",
                    )
        if not self.session:
            raise InputError("--session", "must not be empty")
        tls = (self.tls_root_ca, self.tls_certificate, self.tls_private_key)
        if any(tls) and not all(tls):
            raise InputError("--tls-root-ca", "TLS needs all three of the CA, the certificate and the private key")
        for name, path in zip(
            ("--tls-root-ca", "--tls-cert", "--tls-key", "--credentials"), (*tls, self.credentials_file)
        ):
            if path and not Path(path).is_file():
                raise InputError(name, f"no such file: {path}")
        if bool(self.user) != bool(self.password):
            raise InputError("--user", "user/password authentication needs both the user and the password")
        check_positive("peer_timeout_s", self.peer_timeout_s)
        check_positive("start_timeout_s", self.start_timeout_s)
        for name in ("command_wait", "state_wait"):
            if not 0.0 <= getattr(self, name) < 1.0:
                raise InputError(name, f"must lie in [0, 1) (a fraction of the period), got {getattr(self, name)}")
        check_positive("phase_offset_us", self.phase_offset_us, allow_zero=True)

    @property
    def tls(self) -> bool:
        return bool(self.tls_root_ca and self.tls_certificate and self.tls_private_key)

    @property
    def usrpwd(self) -> bool:
        return bool(self.user and self.password)

    def zenoh_config(self) -> Any:
        """The Zenoh configuration of one site (peer mode, no multicast scouting)."""
        import zenoh  # the optional 'teleop' extra, imported only by the link

        conf = zenoh.Config()
        values: dict[str, Any] = {
            "mode": "peer",
            "scouting/multicast/enabled": False,
            "listen/endpoints": list(self.listen),
            "connect/endpoints": list(self.connect),
        }
        if self.usrpwd:
            values["transport/auth/usrpwd/user"] = self.user
            values["transport/auth/usrpwd/password"] = self.password
            if self.credentials_file:
                values["transport/auth/usrpwd/dictionary_file"] = self.credentials_file
        if self.tls:
            values.update({
                "transport/link/tls/root_ca_certificate": self.tls_root_ca,
                "transport/link/tls/listen_certificate": self.tls_certificate,
                "transport/link/tls/listen_private_key": self.tls_private_key,
                "transport/link/tls/connect_certificate": self.tls_certificate,
                "transport/link/tls/connect_private_key": self.tls_private_key,
                "transport/link/tls/enable_mtls": True,
            })  # fmt: skip
        for key, value in values.items():
            conf.insert_json5(key, json.dumps(value))
        return conf


@dataclass
class LinkStats:
    """One site's end of the link: how many messages it sent, and of those that reached it, how
    many were accepted, refused (another session), malformed, stale (older than one already
    received) or late (one-way latency above one period). ``latency_us``: one-way, from the
    sender's wall clock to the arrival (exact on one host, as good as the clock synchronisation
    across two); ``age_us``: how old the newest message was when the loop used it (latency plus
    the wait for the receiving loop's next period)."""

    period: float
    n_sent: int = 0
    n_received: int = 0
    n_refused: int = 0
    n_malformed: int = 0
    n_stale: int = 0
    n_late: int = 0
    first_seq: int | None = None
    last_seq: int = -1
    latency_us: list[float] = field(default_factory=list)
    age_us: list[float] = field(default_factory=list)

    def received(self, peer_sent: int | None = None) -> dict[str, Any]:
        """What arrived here during the run. ``n_lost``: of what the peer says it sent (when known)
        from the first message of the run on, what never arrived; otherwise the gaps in the sequence
        numbers received. Messages sent before the run (``n_before_run``: while the link was set up
        and the sites started; Zenoh may drop some of them while it routes) are not counted."""
        first = self.first_seq or 0
        if peer_sent is not None:
            lost = max(0, peer_sent - first - self.n_received) if self.n_received else peer_sent
        else:
            lost = (self.last_seq - first + 1 - self.n_received) if self.n_received else 0
        return {
            "n_sent": peer_sent,
            "n_before_run": first,
            "n_received": self.n_received,
            "n_lost": int(lost),
            "n_late": self.n_late,
            "n_stale": self.n_stale,
            "n_refused": self.n_refused,
            "n_malformed": self.n_malformed,
            "latency_us": _percentiles(self.latency_us),
            "age_at_use_us": _percentiles(self.age_us),
        }


def _percentiles(values: list[float]) -> dict[str, float | None]:
    v = np.asarray(values)
    if not v.size:
        return {"p50": None, "p99": None, "max": None}
    return {"p50": float(np.median(v)), "p99": float(np.percentile(v, 99)), "max": float(v.max())}


class ZenohLink:
    """One site's end of the link: publishes on its own key, subscribes to the peer's."""

    def __init__(self, settings: LinkSettings, role: Role, period: float) -> None:
        import zenoh

        if role not in ("leader", "follower"):
            raise InputError("--role", f"must be 'leader' or 'follower', got {role!r}")
        self.settings, self.role, self.period = settings, role, period
        self.token = session_token(settings.session)
        self.stats = LinkStats(period)
        self.reports: list[Message] = []
        self.stopped = False
        self._seq = 0
        self._newest = -1
        self.last_arrival_ns: int | None = None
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
        # the callback only stamps the arrival and queues the bytes; decoding and checks run in the
        # site's loop (poll), so the callback holds the interpreter lock for a microsecond
        self._arrived: collections.deque[tuple[int, bytes]] = collections.deque(maxlen=settings.queue)
        self._sub = self.session.declare_subscriber(
            f"{KEY_PREFIX}/{peer}", lambda sample: self._arrived.append((time.time_ns(), sample.payload.to_bytes()))
        )
        self._pending: collections.deque[tuple[Message, int]] = collections.deque()

    # ------------------------------------------------------------ sending
    def send(self, t: float, payload: Any, kind: Kind = Kind.STATE) -> int:
        """Publish one message; return its sequence number."""
        seq = self._seq
        self._pub.put(encode(kind, self.token, seq, time.time_ns(), t, payload))
        self._seq += 1
        if kind in (Kind.STATE, Kind.COMMAND):  # the data of the run; STOP and REPORT are not counted
            self.stats.n_sent += 1
        return seq

    # ------------------------------------------------------------ receiving
    def poll(self) -> None:
        """Move every sample Zenoh has queued into the link, checking each one."""
        st = self.stats
        while self._arrived:
            arrival, data = self._arrived.popleft()
            try:
                msg = decode(data)
            except WireError:
                st.n_malformed += 1
                continue
            if msg.token != self.token:
                st.n_refused += 1
                continue
            if msg.kind == Kind.REPORT:
                self.reports.append(msg)
                continue
            if msg.kind == Kind.STOP:
                self.stopped = True
            self._pending.append((msg, arrival))

    def receive(self, t: float) -> Packet | None:
        """The newest accepted message that arrived since the last call (None if none)."""
        self.poll()
        st = self.stats
        best: Packet | None = None
        best_wall = 0
        while self._pending:
            msg, arrival = self._pending.popleft()
            self.last_arrival_ns = arrival
            if msg.kind == Kind.STOP:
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
            self._newest = msg.seq
            best, best_wall = Packet(msg.seq, msg.t, t, msg.payload), msg.wall_ns
        if best is not None:
            st.age_us.append((time.time_ns() - best_wall) * 1e-3)
            self.last_sent_wall_ns = best_wall
        return best

    def begin(self) -> None:
        """The run starts now: what arrived until here (while the sites were starting up) is left out
        of the counts and the latencies; refused and malformed messages stay counted."""
        self.receive(0.0)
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
        the receiving loop's wait (``state_wait``) covers what is left."""
        if self.last_sent_wall_ns is None:
            return None
        age = time.time_ns() - self.last_sent_wall_ns
        return time.perf_counter_ns() - age + int(self.settings.phase_offset_us * 1e3)

    def silent_for(self) -> float:
        """Seconds since the last accepted message (inf if none yet)."""
        if self.last_arrival_ns is None:
            return float("inf")
        return (time.time_ns() - self.last_arrival_ns) * 1e-9

    def wait_for_peer(self, timeout: float) -> Packet:
        """Block until the peer's first message arrives; :class:`PeerTimeout` after ``timeout`` s."""
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            pkt = self.receive(0.0)
            if pkt is not None:
                return pkt
            time.sleep(0.0002)
        raise PeerTimeout(
            f"no message from the {'follower' if self.role == 'leader' else 'leader'} site in {timeout:g} s"
        )

    def wait_for_report(self, timeout: float) -> dict[str, Any] | None:
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            self.poll()
            if self.reports:
                return self.reports[-1].payload
            time.sleep(0.005)
        return None

    def close(self) -> None:
        try:
            self._sub.undeclare()
            self._pub.undeclare()
        finally:
            self.session.close()


class PeerTimeout(InputError):
    """The peer site never answered (unreachable endpoint, wrong session, other credentials)."""

    def __init__(self, message: str) -> None:
        super().__init__("link", message)


class SimulatedLink:
    """A site's end of a simulated link: the seeded :class:`~bilateral.channel.Channel` s of the
    offline two-site runs (``tx`` to the peer, ``rx`` from it), with the interface of
    :class:`ZenohLink`; times are the sites' simulated times."""

    def __init__(self, tx: Channel, rx: Channel) -> None:
        self.tx, self.rx = tx, rx
        self.stopped = False
        self._now = 0.0
        self._last: float | None = None
        self._seq = 0

    def send(self, t: float, payload: Any, kind: Kind = Kind.STATE) -> int:
        self.tx.send(t, (kind, payload))
        self._seq += 1
        return self._seq - 1

    def receive(self, t: float) -> Packet | None:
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

    def silent_for(self) -> float:
        return float("inf") if self._last is None else self._now - self._last

    def begin(self) -> None:
        pass
