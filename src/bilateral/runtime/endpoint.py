"""One end of the authenticated protocol, without a transport: pairing, sealing, checking and
counting (``docs/wire.md``); :class:`~bilateral.runtime.link.ZenohLink` moves its bytes.
"""

from __future__ import annotations

import collections
import secrets
import time
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from bilateral.errors import InputError
from bilateral.runtime.wire import (
    HEADER,
    NONCE_BYTES,
    REFUSAL_CAUSES,
    ROLES,
    Header,
    Hello,
    Kind,
    Message,
    ReplayWindow,
    Role,
    Undecoded,
    WireError,
    check_tag,
    data_key,
    decode_body,
    encode,
    hello_key,
    pairing_prk,
    parse_header,
    session_id_hash,
)

__all__ = ["HELD_MESSAGES", "HELLO_INTERVAL_S", "Endpoint", "LinkStats"]

HELLO_INTERVAL_S = 0.005
"""How often an end repeats its HELLO until its peer has proved the pairing [s]."""
HELD_MESSAGES = 64
"""Messages that arrive before this end is paired and wait to be checked (older ones are dropped)."""


@dataclass
class LinkStats:
    """One site's end of the link.

    Attributes
    ----------
    period : float
        The site's control period [s].
    n_sent : int
        STATE and COMMAND messages published.
    n_received : int
        Accepted STATE and COMMAND messages since :meth:`ZenohLink.begin`.
    n_refused : dict of str to int
        Refused messages by cause (:data:`~bilateral.runtime.wire.REFUSAL_CAUSES`), since the link opened.
    n_stale : int
        Accepted arrivals older than one already received (overtaken on the way).
    n_late : int
        Accepted arrivals whose one-way latency exceeded one period.
    first_seq, last_seq : int
        The first and the highest sequence number received since :meth:`ZenohLink.begin`.
    latency_us : list of float
        One-way latency of each accepted arrival [us], from the sender's wall clock (exact on one
        host, as good as the clock synchronisation across two).
    age_us : list of float
        How old the newest message was when the loop used it [us] (latency plus the wait for the
        receiving loop's next period).
    """

    period: float
    n_sent: int = 0
    n_received: int = 0
    n_refused: dict[str, int] = field(default_factory=lambda: dict.fromkeys(REFUSAL_CAUSES, 0))
    n_stale: int = 0
    n_late: int = 0
    first_seq: int | None = None
    last_seq: int = -1
    latency_us: list[float] = field(default_factory=list)
    age_us: list[float] = field(default_factory=list)

    @property
    def n_refused_total(self) -> int:
        """Refused messages, all causes together."""
        return sum(self.n_refused.values())

    def received(self, peer_sent: int | None = None) -> dict[str, Any]:
        """What arrived here during the run.

        Parameters
        ----------
        peer_sent : int, optional
            What the peer says it sent (its ``n_sent``).

        Returns
        -------
        dict
            ``n_sent``, ``n_before_run`` (messages sent before the run, while the link was set up:
            Zenoh may drop some of them while it routes, they are not counted), ``n_received``,
            ``n_lost`` (of what the peer sent from the first message of the run on, what never
            arrived; without ``peer_sent``, the gaps in the sequence numbers received),
            ``n_late``, ``n_stale``, ``n_refused`` (all causes, an int), ``n_refused_by_cause``
            (a dict), ``latency_us`` and ``age_at_use_us`` (``p50``, ``p99``, ``max``).
        """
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
            "n_refused": self.n_refused_total,
            "n_refused_by_cause": dict(self.n_refused),
            "latency_us": _percentiles(self.latency_us),
            "age_at_use_us": _percentiles(self.age_us),
        }


def _percentiles(values: list[float]) -> dict[str, float | None]:
    v = np.asarray(values)
    if not v.size:
        return {"p50": None, "p99": None, "max": None}
    return {"p50": float(np.median(v)), "p99": float(np.percentile(v, 99)), "max": float(v.max())}


class Endpoint:
    """One site's end of the message protocol, without a transport (``docs/wire.md``).

    It pairs with the peer's end through HELLO messages (each side's fresh nonce, and the peer's
    nonce it echoes, tagged with the HELLO key of the pre-shared secret); it is paired when a
    HELLO of the peer echoes its own nonce, and then tags and checks every other message with the
    data keys of both nonces. It repeats its HELLO until one of the peer's data messages verifies.

    Parameters
    ----------
    secret : bytes
        The pre-shared secret (:attr:`LinkSettings.psk`); only its HKDF extract is kept.
    session : str
        The session id.
    role : {"leader", "follower"}
        This site.
    nonce : (16,) bytes, optional
        This end's nonce (default: 16 fresh random bytes; give one only to reproduce test vectors).

    Attributes
    ----------
    nonce : (16,) bytes
        This end's nonce (public: it travels in the HELLO).
    peer_nonce : (16,) bytes or None
        The peer's nonce once paired.
    confirmed : bool
        Whether one of the peer's data messages verified (the peer is paired too).
    refused : dict of str to int
        Refused messages by cause.
    window : ReplayWindow
        The peer's sequence numbers accepted in this pairing.
    """

    def __init__(self, secret: bytes, session: str, role: Role, *, nonce: bytes | None = None) -> None:
        if role not in ROLES:
            raise InputError("--role", f"must be 'leader' or 'follower', got {role!r}")
        self.role: Role = role
        self.peer: Role = "follower" if role == "leader" else "leader"
        self.session = session_id_hash(session)
        self._prk = pairing_prk(secret, session)
        self.nonce = secrets.token_bytes(NONCE_BYTES) if nonce is None else bytes(nonce)
        if len(self.nonce) != NONCE_BYTES:
            raise InputError("nonce", f"must have {NONCE_BYTES} bytes, got {len(self.nonce)}")
        self._hello_tx, self._hello_rx = hello_key(self._prk, role), hello_key(self._prk, self.peer)
        self._tx: bytes | None = None
        self._rx: bytes | None = None
        self.peer_nonce: bytes | None = None
        self._candidate = bytes(NONCE_BYTES)
        self.confirmed = False
        self.window = ReplayWindow()
        self.refused: dict[str, int] = dict.fromkeys(REFUSAL_CAUSES, 0)
        self._held: collections.deque[tuple[bytes, Header, int]] = collections.deque(maxlen=HELD_MESSAGES)
        self._seq = 0
        self._hello_due_ns = 0

    @property
    def paired(self) -> bool:
        """Whether this end has the data keys (a HELLO of the peer echoed its nonce)."""
        return self._tx is not None

    def hello(self, now_ns: int) -> bytes | None:
        """The HELLO to publish now, if one is due.

        Parameters
        ----------
        now_ns : int
            A monotonic clock [ns] (``time.monotonic_ns()``).

        Returns
        -------
        bytes or None
            The message, or None (not due, or the peer has proved the pairing).
        """
        if self.confirmed or now_ns < self._hello_due_ns:
            return None
        self._hello_due_ns = now_ns + int(HELLO_INTERVAL_S * 1e9)
        echo = self.peer_nonce or self._candidate
        return encode(self._hello_tx, kind=Kind.HELLO, sender=self.role, session=self.session, seq=0,
                      wall_ns=time.time_ns(), t=0.0, payload=Hello(self.nonce, echo))  # fmt: skip

    def seal(self, kind: Kind, t: float, payload: Any, wall_ns: int) -> tuple[int, bytes] | None:
        """Tag one data message with this pairing's key and the next sequence number.

        Parameters
        ----------
        kind : Kind
            STATE, COMMAND, STOP or REPORT.
        t : float
            The sender's run time [s].
        payload : dict
            Named arrays, or a report's JSON object.
        wall_ns : int
            The wall clock [ns since the epoch].

        Returns
        -------
        (int, bytes) or None
            The sequence number and the message; None before this end is paired.
        """
        if kind == Kind.HELLO:
            raise InputError("kind", "a HELLO is made by hello()")
        if self._tx is None:
            return None
        data = encode(self._tx, kind=kind, sender=self.role, session=self.session, seq=self._seq,
                      wall_ns=wall_ns, t=t, payload=payload)  # fmt: skip
        self._seq += 1
        return self._seq - 1, data

    def open(self, data: bytes, arrival_ns: int, lazy: bool = False) -> list[tuple[Message, int]]:
        """Check one arrival; never raises, whatever ``data`` holds.

        The header is read, then the tag is checked, then the sequence number against the
        window, then the body is decoded; a refusal at any step is counted in :attr:`refused`.

        Parameters
        ----------
        data : bytes
            The message as it arrived.
        arrival_ns : int
            When it arrived [ns since the epoch].
        lazy : bool
            Leave the body of a STATE or COMMAND undecoded (its payload a :class:`Undecoded`, for
            :meth:`take`): a loop that uses only the newest of several arrivals decodes only that
            one (a backlog of dozens costs a tag check each, not a decode each). The tag and the
            sequence number are checked here all the same.

        Returns
        -------
        list of (Message, int)
            The accepted data messages and their arrival times: none for a HELLO, a refused or a
            held message; the held ones too when this arrival completes the pairing.
        """
        try:
            head = parse_header(data, session=self.session, sender=self.peer)
            if head.kind == Kind.HELLO:
                check_tag(data, self._hello_rx)
                hello = decode_body(Kind.HELLO, memoryview(data)[HEADER.size : HEADER.size + head.body_length])
                return self._on_hello(hello)
            if self._rx is None:
                self._held.append((data, head, arrival_ns))
                return []
            return [(self._accept(data, head, lazy), arrival_ns)]
        except WireError as exc:
            self.refused[exc.cause] += 1
            return []

    def take(self, fresh: list[Message]) -> Message | None:
        """The newest of ``fresh`` (authentic messages from :meth:`open` with ``lazy``, newer than any
        taken before) whose body decodes, or None; its seq and those of the older ones are accepted
        into the window, in ascending order as if each had been taken (a duplicate is counted as a
        ``replay``). Only that one body is decoded: a malformed one is counted and moves the window
        nowhere, even an authentic one far ahead, and the next newest is tried.

        Parameters
        ----------
        fresh : list of Message
            What arrived since the last call, in any order.
        """
        chosen: Message | None = None
        failed: set[int] = set()
        for msg in sorted(fresh, key=lambda m: m.seq, reverse=True):
            if not isinstance(msg.payload, Undecoded):  # decoded and accepted when it was opened
                chosen = msg
                break
            try:
                chosen = replace(msg, payload=decode_body(msg.kind, msg.payload.body))
                break
            except WireError as exc:
                self.refused[exc.cause] += 1
                failed.add(id(msg))
        if chosen is None:
            return None
        for msg in sorted(fresh, key=lambda m: m.seq):
            if msg.seq > chosen.seq or id(msg) in failed or not isinstance(msg.payload, Undecoded):
                continue
            try:
                self.window.check(msg.seq)
            except WireError as exc:  # a second copy of one in this batch
                self.refused[exc.cause] += 1
                continue
            self.window.accept(msg.seq)
        return chosen

    def _on_hello(self, hello: Hello) -> list[tuple[Message, int]]:
        if self.peer_nonce is not None:
            if hello.nonce != self.peer_nonce:  # a HELLO of another pairing (an old one replayed, or a restart)
                raise WireError("replay", "a HELLO of another pairing")
            if hello.echo != self.nonce:
                self._hello_due_ns = 0  # the peer has not seen this end's nonce yet: tell it now
            return []
        if hello.echo != self.nonce:  # not (yet) an answer to this end's nonce: echo the peer's
            if hello.nonce != self._candidate:
                self._candidate, self._hello_due_ns = hello.nonce, 0
            return []
        self.peer_nonce = hello.nonce
        n_l, n_f = (self.nonce, hello.nonce) if self.role == "leader" else (hello.nonce, self.nonce)
        self._tx = data_key(self._prk, self.role, n_l, n_f)
        self._rx = data_key(self._prk, self.peer, n_l, n_f)
        self._hello_due_ns = 0
        out = []
        held, self._held = list(self._held), collections.deque(maxlen=HELD_MESSAGES)
        for data, head, arrival in held:
            try:
                out.append((self._accept(data, head), arrival))
            except WireError as exc:
                self.refused[exc.cause] += 1
        return out

    def _accept(self, data: bytes, head: Header, lazy: bool = False) -> Message:
        if self._rx is None:
            raise WireError("session", "a data message before the pairing")
        check_tag(data, self._rx)
        self.window.check(head.seq)
        body = memoryview(data)[HEADER.size : HEADER.size + head.body_length]
        self.confirmed = True  # the tag verified: the peer holds this pairing's keys
        if lazy and head.kind in (Kind.STATE, Kind.COMMAND):  # accepted into the window when decoded
            return Message(head.kind, head.sender, head.session, head.seq, head.wall_ns, head.t, Undecoded(body))
        payload = decode_body(head.kind, body)
        self.window.accept(head.seq)
        return Message(head.kind, head.sender, head.session, head.seq, head.wall_ns, head.t, payload)
