"""The ROS 2 bridge: the loop's samples out as ROS 2 topics, a wrench and a stop command in.

The control loop calls :meth:`RosBridge.push` once per period: it records the loop's time,
skips the samples between two ticks of ``rate_hz`` (counted), and copies the others into a
bounded ring (:class:`~bilateral.ros.ring.Ring`, drop-oldest, counted). It never calls Zenoh,
never waits and never allocates beyond the copy.

The bridge's own thread owns the Zenoh session (opened, and in client mode reopened until a
router answers, there, never in the loop): every few milliseconds it drains the ring and
publishes each sample on every topic of the map (its message built by the topic map of
:mod:`bilateral.ros.messages`, serialised by rosbags, with rmw_zenoh's attachment and the loop's
time as header stamp), declares the liveliness tokens of the node and of each publisher and
subscriber, and reads the subscribed topics. A sample that is not a well-formed message of the
expected type and key, or whose stamp is stale, is refused and counted (:data:`REFUSAL_CAUSES`);
the latest accepted wrench is handed to the loop through one slot (:meth:`RosBridge.latest_wrench`,
a reference swap, no lock), a ``stop`` command through :attr:`RosBridge.stop_requested`.

Without a router the bridge goes on: it says so once (:class:`RosWarning`), counts every sample
it could not publish, and keeps trying to open its session (client mode), with a growing pause.
"""

from __future__ import annotations

import hashlib
import math
import struct
import threading
import time
import warnings
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from bilateral.errors import InputError
from bilateral.ros.cdr import (
    ATTACHMENT_SIZE,
    CdrError,
    attachment,
    decode_string,
    decode_wrench_stamped,
    finite,
    parse_attachment,
    serialize,
    warm_up,
)
from bilateral.ros.messages import MessageBuffer, Topic, TopicMap
from bilateral.ros.names import DEFAULT_QOS, data_key, endpoint_token, fully_qualified, node_token, subscription_key
from bilateral.ros.records import REFUSAL_CAUSES, BridgeStats, RosWarning, WrenchSample
from bilateral.ros.ring import Ring
from bilateral.ros.settings import RosSettings
from bilateral.ros.types import MESSAGE_TYPES, STRING, WRENCH_STAMPED
from bilateral.ros.window import IdleWindow

__all__ = ["RosBridge"]

RETRY_S = 0.5
"""The first pause before the session is opened again [s] (doubles up to :data:`RETRY_MAX_S`)."""
RETRY_MAX_S = 8.0
"""The longest pause between two attempts to open the session [s]."""
POLL_MAX_S = 0.005
"""The longest the thread sleeps between two rounds [s] (half a publication period if shorter)."""
SUBSCRIBER_QUEUE = 64
"""Incoming samples Zenoh holds per subscribed topic between two rounds (the oldest go first)."""
_TICK_TOLERANCE = 1e-6  # of a publication period: a time a hair below a tick counts as on it
_HEAD = struct.Struct("<qq")


@dataclass
class _Output:
    topic: Topic
    name: str  # fully qualified
    key: str
    buffer: MessageBuffer
    pub: Any = None
    att: bytearray = field(default_factory=lambda: bytearray(ATTACHMENT_SIZE))
    seq: int = 0


@dataclass
class _Input:
    name: str
    key: str
    accept: Callable[[bytes], None]
    sub: Any = None


class RosBridge:
    """Publishes a loop's signals as ROS 2 topics over Zenoh, and reads a wrench and a stop command.

    Parameters
    ----------
    settings : RosSettings
        Where and how.
    topics : TopicMap
        The signals and their topics (:meth:`TopicMap.from_signals`).
    window : IdleWindow, optional
        The loop's idle window (a new one if omitted).
    session : zenoh.Session, optional
        A session opened from ``settings`` before the loop started (``zenoh.open`` holds the
        interpreter lock for about 1 ms); the bridge's thread opens one itself if omitted.

    Notes
    -----
    Create it, :meth:`start` it (or use it as a context manager), call :meth:`push` once per
    period from the loop, :meth:`close` it at the end. The first three are for one loop thread.
    """

    def __init__(
        self, settings: RosSettings, topics: TopicMap, window: IdleWindow | None = None, session: Any = None
    ) -> None:
        if not isinstance(settings, RosSettings):
            raise InputError("settings", f"a RosSettings, got {type(settings).__name__}")
        self.settings, self.topics, self._opened = settings, topics, session
        self._ring = Ring(settings.queue, topics.width)
        self._rate = float(settings.rate_hz)
        self._poll_s = min(0.5 / self._rate, POLL_MAX_S)
        ns, distro = settings.namespace, settings.distro
        self._outputs = [
            _Output(
                t, fully_qualified(ns, t.name), self._key(fully_qualified(ns, t.name), t.msg_type), MessageBuffer(t)
            )
            for t in topics.topics
        ]
        self._inputs = []
        if settings.wrench_topic:
            name = fully_qualified(ns, settings.wrench_topic)
            self._inputs.append(_Input(name, self._key(name, WRENCH_STAMPED.name), self._accept_wrench))
        if settings.command_topic:
            name = fully_qualified(ns, settings.command_topic)
            self._inputs.append(_Input(name, self._key(name, STRING.name), self._accept_command))
        self._distro = distro
        self._text_index = {name: i for i, name in enumerate(topics.texts)}
        self._texts: tuple[str, ...] = ("",) * len(topics.texts)  # replaced whole by set_text
        # loop side (written by the loop only)
        self._now_t = -math.inf
        self._last_tick: int | None = None
        self._n_pushed = self._n_decimated = 0
        # thread side (written by the thread only)
        self._wrench: WrenchSample | None = None
        self._stop_requested = False
        self._n_published = self._n_messages = self._n_offline = self._n_open_failures = 0
        self._n_wrench = self._n_commands = self._n_errors = self._matched = 0
        self._refused = dict.fromkeys(REFUSAL_CAUSES, 0)
        self._last_error, self._connected, self._warned = "", False, False
        self._session: Any = None
        self._tokens: list[Any] = []
        self.tokens: tuple[str, ...] = ()
        """The liveliness tokens declared (empty until the session opens)."""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.window = window if window is not None else IdleWindow()
        """When the thread may run: after each period's end (:meth:`push`, :meth:`mark`)."""
        self._drained: tuple[np.ndarray, np.ndarray, list[Any]] = (np.zeros(0), np.zeros((0, 0)), [])
        self._n_drained, self._cursor = 0, (0, 0)  # the drained samples; the sample and output to publish next
        self._matching, self._match_at = [False] * len(self._outputs), 0

    def _key(self, name: str, msg_type: str) -> str:
        t = MESSAGE_TYPES[msg_type]
        return data_key(self.settings.domain_id, name, t.dds_name, t.type_hash(self.settings.distro))

    @property
    def keys(self) -> dict[str, str]:
        """The data key expression of every published and subscribed topic, by fully qualified name."""
        return {o.name: o.key for o in self._outputs} | {i.name: i.key for i in self._inputs}

    # ------------------------------------------------------------ the loop's side
    def push(self, t: float, values: np.ndarray) -> bool:
        """Queue one sample if a publication tick fell since the last one (O(1), never waits); call
        it once per period, at the end of the period's work: the bridge's thread runs after it
        (:class:`~bilateral.ros.window.IdleWindow`).

        Parameters
        ----------
        t : float
            The loop's time [s] (the header stamp of the sample's messages).
        values : (width,) array
            The numeric signals, in the order of the topic map (:meth:`TopicMap.frame`); copied.

        Returns
        -------
        bool
            Whether it was queued (False: skipped by the decimation to ``rate_hz``).
        """
        self._now_t = t
        tick = math.floor(t * self._rate + _TICK_TOLERANCE)
        if tick == self._last_tick:
            self._n_decimated += 1
            self.window.mark()
            return False
        self._last_tick = tick
        self._ring.put(t, values, self._texts)
        self._n_pushed += 1
        self.window.mark()
        return True

    def mark(self) -> None:
        """The loop's period's work has ended without a :meth:`push` (a loop that pushes only some
        periods calls it in the others): the bridge's thread runs after it (O(1))."""
        self.window.mark()

    def set_text(self, name: str, value: str) -> None:
        """Set a text signal (``status``); the samples pushed from now on carry this value.

        Parameters
        ----------
        name : str
            One of the map's text signals.
        value : str
            Its new value.
        """
        i = self._text_index.get(name)
        if i is None:
            raise InputError("signals", f"no text signal {name!r}; known: {sorted(self._text_index)}")
        texts = list(self._texts)
        texts[i] = str(value)
        self._texts = tuple(texts)

    def latest_wrench(self, now: float) -> WrenchSample | None:
        """The latest accepted wrench, if it arrived within ``max_age_s`` of ``now``.

        Parameters
        ----------
        now : float
            The loop's time [s] (the same clock as :meth:`push`).

        Returns
        -------
        WrenchSample or None
            None before the first accepted wrench, or when the latest is stale.
        """
        sample = self._wrench
        if sample is None or not now - sample.received_t <= self.settings.max_age_s:
            return None
        return sample

    @property
    def stop_requested(self) -> bool:
        """Whether a ``stop`` command arrived on the command topic."""
        return self._stop_requested

    def stats(self) -> BridgeStats:
        """A snapshot of the counts.

        Returns
        -------
        BridgeStats
            The counts now.
        """
        return BridgeStats(
            n_pushed=self._n_pushed, n_decimated=self._n_decimated, n_ring_dropped=self._ring.dropped,
            n_published=self._n_published, n_messages=self._n_messages, n_offline_dropped=self._n_offline,
            connected=self._connected, n_open_failures=self._n_open_failures, matched_topics=self._matched,
            n_wrench=self._n_wrench, n_commands=self._n_commands, refused=dict(self._refused),
            n_errors=self._n_errors, last_error=self._last_error,
        )  # fmt: skip

    # ------------------------------------------------------------ life cycle
    def start(self) -> RosBridge:
        """Start the bridge's thread (which opens the session); returns at once.

        Returns
        -------
        RosBridge
            This bridge.

        Raises
        ------
        InputError
            If the ``ros`` extra (``eclipse-zenoh``) is not installed.

        Warns
        -----
        RosWarning
            For each of :meth:`RosSettings.exposures`.
        """
        if self._thread is not None:
            return self
        try:
            import zenoh  # noqa: F401  (the optional 'ros' extra: fail here, not in the thread)
        except ImportError:
            raise InputError("--ros", "the ROS 2 bridge needs the 'ros' extra: pip install 'bilateral[ros]'") from None
        warm_up("--ros")  # rosbags loaded and its serialisers compiled here, not in the thread
        for exposure in self.settings.exposures():
            warnings.warn(exposure, RosWarning, stacklevel=2)
        self._thread = threading.Thread(target=self._run, name="bilateral-ros", daemon=True)
        self._thread.start()
        return self

    def close(self, timeout: float = 5.0) -> None:
        """Stop the thread, undeclare every entity and close the session.

        Parameters
        ----------
        timeout : float
            How long to wait for the thread [s].
        """
        self._stop.set()
        self.window.wake()
        if self._thread is not None:
            self._thread.join(timeout)

    def __enter__(self) -> RosBridge:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------ the thread
    def _run(self) -> None:
        import zenoh

        retry, next_open = RETRY_S, 0.0
        cap, width = self._ring.capacity, self._ring.width
        self._drained = (np.zeros(cap), np.zeros((cap, width)), [None] * cap)
        while not self._stop.is_set():
            try:
                if self._session is None and time.monotonic() >= next_open:
                    try:
                        self._open(zenoh)
                        retry = RETRY_S
                    except Exception as exc:  # zenoh.ZError, or anything the platform raises
                        self._n_open_failures += 1
                        self._last_error = f"cannot open the Zenoh session: {exc}"
                        self._say_offline()
                        next_open, retry = time.monotonic() + retry, min(2 * retry, RETRY_MAX_S)
                self.window.follow_loop()
                self._round(self.window.is_open)
            except Exception as exc:  # never let the thread die: count, remember, go on
                self._n_errors += 1
                self._last_error = f"{type(exc).__name__}: {exc}"
            if self._stop.is_set():
                break
            if not self._backlog():  # a round every poll_s, begun when one of the loop's periods ends
                self.window.wait(self._poll_s, after=self._poll_s)
            elif not self.window.is_open():
                self.window.wait(self._poll_s)  # the rest after the next period's end
        try:
            self._round(lambda: True)  # what the loop pushed last
            self._round(lambda: True)
        except Exception as exc:
            self._n_errors += 1
            self._last_error = f"{type(exc).__name__}: {exc}"
        self._teardown()

    def _say_offline(self) -> None:
        if not self._warned:
            self._warned = True
            where = self.settings.router or ", ".join(self.settings.listen)
            warnings.warn(
                f"ROS 2 bridge: no Zenoh router at {where} ({self._last_error or 'not connected'}); the run goes on "
                "without publishing and the bridge keeps trying (start one: ros2 run rmw_zenoh_cpp rmw_zenohd)",
                RosWarning,
                stacklevel=1,
            )

    def _online(self) -> bool:
        session = self._session
        if session is None:
            return False
        return self.settings.mode == "peer" or bool(session.info.routers_zid())

    def _backlog(self) -> bool:
        """Whether drained samples wait to be published."""
        return self._cursor[0] < self._n_drained

    def _round(self, is_open: Callable[[], bool]) -> None:
        """Publish what the ring holds, one message at a time while ``is_open()``; then read the inputs."""
        if not is_open():
            return
        t_buf, rows, tags = self._drained
        if not self._backlog():
            self._n_drained, self._cursor = self._ring.drain(t_buf, rows, tags), (0, 0)
            if self._n_drained:
                self._connected = self._online()
                if not self._connected:
                    self._n_offline += self._n_drained
                    self._cursor = (self._n_drained, 0)
                    if not self._last_error:
                        self._last_error = "no router connected"
                    self._say_offline()
        while self._backlog() and is_open():
            k, j = self._cursor
            try:
                j = self._publish(float(t_buf[k]), rows[k], tags[k], j, is_open)
            except BaseException:
                self._cursor = (k + 1, 0)  # a sample that cannot be published is skipped
                raise
            self._cursor = (k + 1, 0) if j >= len(self._outputs) else (k, j)
        if self._session is not None and is_open():
            for inp in self._inputs:
                while (sample := inp.sub.try_recv()) is not None:
                    self._receive(inp, sample)
            if self._outputs:  # a count for stats(): one publisher asked per round
                j = self._match_at = (self._match_at + 1) % len(self._outputs)
                self._matching[j] = bool(self._outputs[j].pub.matching_status.matching)
                self._matched = sum(self._matching)

    def _publish(
        self,
        t: float,
        row: np.ndarray,
        texts: tuple[str, ...],
        start: int = 0,
        is_open: Callable[[], bool] | None = None,
    ) -> int:
        """Publish one sample's messages from output ``start`` on, while ``is_open()`` (the first
        one in any case; None: all); returns the index of the next output (all: the sample is done)."""
        values: dict[str, Any] = self.topics.views(row)
        values.update(zip(self.topics.texts, texts))
        j = start
        while j < len(self._outputs):
            out = self._outputs[j]
            payload = serialize(out.buffer.fill(t, values))
            out.seq += 1
            _HEAD.pack_into(out.att, 0, out.seq, time.time_ns())
            out.pub.put(payload, attachment=bytes(out.att))
            self._n_messages += 1
            j += 1
            if j < len(self._outputs) and is_open is not None and not is_open():
                return j
        self._n_published += 1
        return j

    def _receive(self, inp: _Input, sample: Any) -> None:
        if str(sample.key_expr) != inp.key:
            self._refused["type"] += 1
            return
        if sample.attachment is not None:
            try:
                parse_attachment(sample.attachment.to_bytes())
            except CdrError:
                self._refused["attachment"] += 1
                return
        try:
            inp.accept(sample.payload.to_bytes())
        except CdrError:
            self._refused["cdr"] += 1

    def _accept_wrench(self, data: bytes) -> None:
        stamp, frame, wrench = decode_wrench_stamped(data)
        if not finite(wrench):
            self._refused["non_finite"] += 1
            return
        if not abs(time.time() - stamp) <= self.settings.max_age_s:
            self._refused["stale"] += 1
            return
        values = np.array(wrench)
        values.flags.writeable = False
        self._wrench = WrenchSample(values, stamp, frame, self._now_t)
        self._n_wrench += 1

    def _accept_command(self, data: bytes) -> None:
        if decode_string(data).strip().lower() != "stop":
            self._refused["command"] += 1
            return
        self._stop_requested = True
        self._n_commands += 1

    def _idle(self) -> None:
        """Return in the loop's idle time (the session's declarations hold the interpreter too)."""
        while not self.window.is_open() and not self._stop.is_set():
            self.window.wait(self._poll_s)

    def _open(self, zenoh: Any) -> None:
        s = self.settings
        self._idle()
        session, self._opened = self._opened or zenoh.open(s.zenoh_config()), None
        declared: list[Any] = []
        try:
            zid = str(session.zid())
            tokens = [node_token(s.domain_id, zid, 0, s.namespace, s.node_name)]
            for eid, out in enumerate(self._outputs, start=1):
                self._idle()
                out.pub = session.declare_publisher(
                    out.key, congestion_control=zenoh.CongestionControl.DROP, reliability=zenoh.Reliability.RELIABLE
                )
                declared.append(out.pub)
                t = MESSAGE_TYPES[out.topic.msg_type]
                token = endpoint_token("MP", s.domain_id, zid, 0, eid, s.namespace, s.node_name, out.name,
                                       t.dds_name, t.type_hash(s.distro), DEFAULT_QOS)  # fmt: skip
                out.att = attachment(0, 0, hashlib.blake2b(token.encode(), digest_size=16).digest())
                tokens.append(token)
            for eid, inp in enumerate(self._inputs, start=len(self._outputs) + 1):
                self._idle()
                inp.sub = session.declare_subscriber(
                    subscription_key(s.domain_id, inp.name), zenoh.handlers.RingChannel(SUBSCRIBER_QUEUE)
                )
                declared.append(inp.sub)
                _, _, dds, type_hash = inp.key.rsplit("/", 3)
                tokens.append(endpoint_token("MS", s.domain_id, zid, 0, eid, s.namespace, s.node_name, inp.name,
                                             dds, type_hash, DEFAULT_QOS))  # fmt: skip
            liveliness = session.liveliness()
            self._tokens = []
            for token in tokens:
                self._idle()
                self._tokens.append(liveliness.declare_token(token))
        except BaseException:
            session.close()
            raise
        self.tokens = tuple(tokens)
        self._session = session
        self._connected = self._online()
        self._last_error = ""

    def _teardown(self) -> None:
        session, self._session = self._session, None
        self._connected = False
        if session is None:
            return
        try:
            for token in self._tokens:
                token.undeclare()
            for entity in [o.pub for o in self._outputs] + [i.sub for i in self._inputs]:
                if entity is not None:
                    entity.undeclare()
        finally:
            session.close()
