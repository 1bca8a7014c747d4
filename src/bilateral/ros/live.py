"""A run watched live in Foxglove: a Foxglove WebSocket server fed from a ring buffer.

The control loop hands each period's recorded signals to :meth:`LiveView.push` (five list
stores and the mark of the period's end: no allocation, no call into the server). A sender thread
wakes ``rate_hz`` times a second, takes what was pushed since its last wake and sends the newest
sample of each trajectory, one message at a time in the loop's idle time after a push
(:class:`~bilateral.ros.window.IdleWindow`), never while the loop spins or works, on the topics
and message types of the MCAP export (:mod:`bilateral.export.mcap`), so that a Foxglove layout
made for a recorded ``run.mcap`` plots the live run unchanged:

==================================================  =============================================================
topic (all ``Float64MultiArray`` but the export's)  content
==================================================  =============================================================
every topic of the MCAP export, ``/NAME/...``       the newest sample pushed, stamped with its ``t``
``/NAME/signals/passivity_margin``                  ``[E_in - (V - V_0)]`` [J], or the pushed ``passivity_margin``
``/NAME/live/passivity_margin_min``                 ``[lowest margin]`` [J] of every sample since the last message
``/NAME/loop/{period_us,wake_latency_us,exec_us}``  ``[min, mean, max]`` [us] of the periods since the last message
``/NAME/loop/overruns``                             ``[overran, skipped]``: periods so far
``/live/dropped``                                   ``[dropped, pushed]``: samples so far
==================================================  =============================================================

``NAME`` is the trajectory's name (its ``.npz`` file's; ``run`` unless :meth:`LiveView.begin`
names another). Messages are CDR (encoding ``"cdr"``) written by the export's encoder (rosbags,
:func:`bilateral.ros.cdr.serialize`) with its ``ros2msg`` schemas, log time and header stamps
the pushed ``t`` [ns]; the server's clock (Foxglove's ``time`` capability) follows the newest
``t``. A message is built only while a client subscribes to its topic. The
decimation hides no worst case: the loop topics and the margin minimum cover every period.
The server listens on ``127.0.0.1`` unless a host is given; it has no authentication and no
encryption: anyone who can reach the port sees the run.
"""

from __future__ import annotations

import math
import re
import threading
import time
import warnings
from collections import deque
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from functools import partial
from typing import Any

from bilateral.errors import InputError
from bilateral.ros.cdr import msgdef, serialize, warm_up
from bilateral.ros.messages import ROBOTS, MessageBuffer, Topic, sample_signals, topics_of
from bilateral.ros.types import FLOAT64_MULTI_ARRAY
from bilateral.ros.window import IdleWindow
from bilateral.runtime.loop import LoopStats, Pacer, RealtimeLoop
from bilateral.validation import check_positive

__all__ = ["LiveSettings", "LiveStats", "LiveView"]

FLOAT_ARRAY = FLOAT64_MULTI_ARRAY.name
_NAME_RE = re.compile(r"^[A-Za-z][A-Za-z0-9_]*(/[A-Za-z][A-Za-z0-9_]*)*$")
_LOOPBACK = ("localhost", "::1", "127.")


@dataclass(frozen=True)
class LiveSettings:
    """Where the live view listens and how often it sends.

    Attributes
    ----------
    port : int
        TCP port, 1-65535 (0: any free port, see :attr:`LiveView.port`).
    host : str
        Address to listen on. ``"127.0.0.1"``: this machine only; any other address (``"0.0.0.0"``)
        exposes the unauthenticated server to the network.
    rate_hz : float
        How often the sender wakes and sends the newest sample of each topic [Hz], in (0, 1000].
    buffer : int
        Capacity of the ring buffer [samples], >= 16. The oldest samples are dropped (and counted)
        when the sender falls behind by more.
    trajectory : str
        The trajectory that :meth:`LiveView.push` feeds until :meth:`LiveView.begin` names another
        (the ``NAME`` of the topics).
    robots : tuple of {"leader", "follower"}
        The robots whose joint states and wrenches are sent (a teleoperation site its own).
    """

    port: int = 8765
    host: str = "127.0.0.1"
    rate_hz: float = 60.0
    buffer: int = 4096
    trajectory: str = "run"
    robots: tuple[str, ...] = ROBOTS

    def __post_init__(self) -> None:
        if type(self.port) is not int or not 0 <= self.port <= 65535:
            raise InputError("port", f"must be an integer in 1..65535 (0: any free port), got {self.port!r}")
        if not isinstance(self.host, str) or not self.host.strip():
            raise InputError("host", f"must be a host name or address, got {self.host!r}")
        if check_positive("rate_hz", self.rate_hz) > 1000:
            raise InputError("rate_hz", f"must be at most 1000 [Hz], got {self.rate_hz!r}")
        if type(self.buffer) is not int or self.buffer < 16:
            raise InputError("buffer", f"must be an integer >= 16 [samples], got {self.buffer!r}")
        _check_name("trajectory", self.trajectory)
        topics_of({}, (), self.robots)  # an unknown robot: InputError naming robots

    @classmethod
    def from_option(cls, spec: str, host: str = "127.0.0.1") -> LiveSettings:
        """The settings of the option ``--live spec`` (``spec``: ``foxglove`` (port 8765) or
        ``foxglove:PORT``), listening on ``host``; a malformed ``spec`` is refused naming ``--live``."""
        kind, sep, port = str(spec).partition(":")
        if kind != "foxglove" or (sep and not port.isdigit()) or (sep and not 0 < int(port) < 65536):
            raise InputError("--live", f"must be foxglove or foxglove:PORT (PORT in 1..65535), got {spec!r}")
        return cls(port=int(port) if sep else cls.port, host=host)


def _check_name(field: str, name: object) -> str:
    if not isinstance(name, str) or not _NAME_RE.match(name):
        raise InputError(field, f"must be letters, digits and '_' (parts joined by '/'), got {name!r}")
    return name


@dataclass(frozen=True)
class LiveStats:
    """What a live view did so far.

    Attributes
    ----------
    pushed, dropped : int
        Samples handed to :meth:`LiveView.push`; of them, those overwritten in the ring buffer
        before the sender took them (drop-oldest).
    sent, ticks, errors : int
        Messages handed to the server for a subscribed client; wakes of the sender thread;
        messages the sender could not send (the run goes on).
    last_error : str
        The reason of the last error (``""``: none).
    """

    pushed: int
    dropped: int
    sent: int
    ticks: int
    errors: int
    last_error: str


def _array_msg(values: Sequence[float], label: str) -> Any:
    """A ``Float64MultiArray`` of ``values``, its one dimension labelled ``label``."""
    n = len(values)
    return Topic(label, FLOAT_ARRAY, parts=(("v", 0, n),), dims=((label, n, n),)).message(0.0, {"v": values})


class _Stream:
    """One trajectory as the sender sees it: its name, its loop's statistics, what was read."""

    def __init__(self, name: str, source: LoopStats | RealtimeLoop | Pacer | None) -> None:
        self.name, self.source = name, source
        self.seen: LoopStats | None = None  # the record read so far
        self.V0: float | None = None
        self.read = {"period_us": 0, "wake_us": 0, "exec_us": 0, "overrun": 0}
        st = getattr(source, "stats", source)
        if isinstance(st, LoopStats):  # a record that goes on from an earlier trajectory: its periods
            self.seen = st  # are that trajectory's, not read again for this one
            self.read = {key: len(getattr(st, key)) for key in self.read}
        self.n_overrun, self.margin_min, self.started = 0, math.inf, False
        self.latest: tuple[float, Mapping[str, Any], float | None] | None = None  # t, values, margin

    def margin(self, values: Mapping[str, Any]) -> float | None:
        """The pushed ``passivity_margin``, else ``E_in - (V - V_0)`` [J], else ``None``."""
        if "passivity_margin" in values:
            return float(values["passivity_margin"])
        if "E_in" not in values or "V" not in values:
            return None
        V = float(values["V"])
        self.V0 = V if self.V0 is None else self.V0
        return float(values["E_in"]) - (V - self.V0)


class LiveView:
    """A Foxglove WebSocket server that shows a run while it runs (see the module's docstring).

    Use it as a context manager, or :meth:`start` and :meth:`close`. The control loop calls only
    :meth:`push` (and :meth:`begin` when a new trajectory starts).

    Parameters
    ----------
    settings : LiveSettings, optional
        Where to listen, how often to send, the ring's capacity (default: ``LiveSettings()``).

    Examples
    --------
    ::

        with LiveView(LiveSettings(port=8765)) as live:
            live.begin("run", loop)  # a RealtimeLoop, before its run
            ...  # and in each period, with the period's recorded signals:
            live.push(t, values)
    """

    watcher = "live"
    """Its name in ``summary.json``'s ``watchers``."""

    def __init__(self, settings: LiveSettings | None = None) -> None:
        self.settings = settings if settings is not None else LiveSettings()
        self._cap = cap = self.settings.buffer
        self._seq: list[int] = [-1] * cap
        self._t: list[float] = [0.0] * cap
        self._values: list[Any] = [None] * cap
        self._streams: list[Any] = [None] * cap
        self._head = self._tail = 0  # written by push only / by the sender only
        self._stream = _Stream(self.settings.trajectory, None)
        self._dropped = self._sent = self._ticks = self._errors = 0
        self._last_error = ""
        self._fg: Any = None  # the foxglove module, the server and its context once started
        self._server: Any = None
        self._context: Any = None
        self._channels: dict[str, tuple[Any, str]] = {}
        self._maps: dict[tuple[Any, ...], list[MessageBuffer]] = {}  # the topics of each set of signals seen
        self._queue: deque[Callable[[], Any]] = deque()  # a tick's sends, done in the loop's idle time
        self.window = IdleWindow()
        """When the sender may run: after each push (the end of a period's work)."""
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._clock_ns: int | None = None

    def push(self, t: float, values: Mapping[str, Any]) -> None:
        """Hand one period's recorded signals to the sender; returns at once.

        O(1) and allocation-free: five list stores and
        :meth:`~bilateral.ros.window.IdleWindow.mark` (a clock read; an event set when the sender
        waits for it), no call into the server. Call it at the end of the period's work: the sender
        runs after it. One thread pushes. A full ring overwrites its oldest sample (counted in
        :attr:`LiveStats.dropped`).

        Parameters
        ----------
        t : float
            The sample's time [s], as recorded (non-decreasing within a trajectory).
        values : mapping of str to scalar, str or array
            The period's signals, named as in the recorded trajectory (``x_true`` (4,), ``f_h``,
            ``u`` (2,), ``E_in``, ...: shapes as recorded, without the time axis). The sender
            reads them later: pass a mapping and arrays that are not modified afterwards.
        """
        seq = self._head
        i = seq % self._cap
        self._seq[i] = -1  # a sender reading slot i now sees it change and skips it
        self._t[i] = t
        self._values[i] = values
        self._streams[i] = self._stream
        self._seq[i] = seq
        self._head = seq + 1
        self.window.mark()

    def begin(self, name: str, stats: LoopStats | RealtimeLoop | Pacer | None = None) -> None:
        """Start a new trajectory: the samples pushed from now on go to the topics ``/name/...``
        (cheap enough to call from the loop).

        Parameters
        ----------
        name : str
            The trajectory's name, as its ``.npz`` file is named (``run``, ``filtered``).
        stats : LoopStats, RealtimeLoop or Pacer, optional
            The paced loop that pushes these samples, or its statistics: the sender reads (never
            writes) the loop's current ``stats`` for the ``/name/loop/...`` topics, so a
            :class:`~bilateral.runtime.loop.RealtimeLoop` may be named before its ``run``.
            ``None``: no loop topics.
        """
        self._stream = _Stream(_check_name("trajectory", name), stats)

    def start(self) -> LiveView:
        """Open the server and start the sender thread; returns ``self``. Raises :class:`InputError`
        (``--live``) when the port is in use, the host refused or the ``live`` extra missing."""
        if self._server is not None:
            return self
        try:
            import foxglove  # the optional extra, imported only here
        except ImportError:
            raise InputError("--live", "needs the 'live' extra: pip install 'bilateral[live]'") from None
        warm_up("--live")  # rosbags loaded and its serialisers compiled before the run, not in the sender
        s = self.settings
        self._fg, self._context = foxglove, foxglove.Context()
        try:
            self._server = foxglove.start_server(
                name="bilateral", host=s.host, port=s.port, context=self._context,
                capabilities=[foxglove.Capability.Time],
            )  # fmt: skip
        except RuntimeError as exc:
            if "in use" in str(exc):
                raise InputError("--live", f"port {s.port} is in use") from None
            raise InputError("--live", f"cannot listen on {s.host}:{s.port}: {exc}") from None
        if not s.host.startswith(_LOOPBACK):
            msg = f"the live view on {s.host}:{self.port} has no authentication: anyone who can reach it sees the run"
            warnings.warn(msg, UserWarning, stacklevel=2)
        self._stop.clear()
        self._thread = threading.Thread(target=self._run, name="bilateral-live", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Send what is left, stop the sender thread and the server (idempotent)."""
        if self._thread is not None:
            self._stop.set()
            self.window.wake()
            self._thread.join(timeout=5.0)
            self._thread = None
        if self._server is not None:
            self._channels.clear()
            self._server.stop()
            self._server = None

    def __enter__(self) -> LiveView:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.close()

    @property
    def port(self) -> int:
        """The port the server listens on (the free port chosen for ``port=0``)."""
        return int(self._server.port) if self._server is not None else self.settings.port

    @property
    def url(self) -> str:
        """The address to open in Foxglove (``ws://127.0.0.1:8765``)."""
        host = self.settings.host
        return f"ws://{'[' + host + ']' if ':' in host else host}:{self.port}"

    def stats(self) -> LiveStats:
        """What the view did so far: samples pushed, dropped and sent, the sender's errors."""
        pending = max(0, self._head - self._tail - self._cap)  # overwritten, not yet counted
        return LiveStats(
            pushed=self._head, dropped=self._dropped + pending, sent=self._sent, ticks=self._ticks,
            errors=self._errors, last_error=self._last_error,
        )  # fmt: skip

    def _run(self) -> None:
        period = 1.0 / self.settings.rate_hz
        due = time.monotonic() + period  # the next tick
        while True:
            stopping = self._stop.is_set()
            if not stopping:
                remaining = due - time.monotonic()
                if not self._queue and remaining > 0:  # a tick every period; none while the last is sent
                    self.window.wait(remaining, after=remaining)
                    continue
                if not self.window.is_open():  # the loop works or spins: wait for its idle time
                    self.window.wait(period)
                    continue
            try:
                self.window.follow_loop()
                if not self._queue:
                    due = max(due + period, time.monotonic())  # after a stall, no burst of catch-up ticks
                    self._tick()
                    if not stopping and self._queue:
                        self.window.wait(period)  # the sends begin with the next window, a whole one
                        continue
                self._flush(None if stopping else self.window.is_open)
            except Exception as exc:  # noqa: BLE001 - the live view never ends the run
                self._queue.clear()
                self._errors += 1
                self._last_error = f"{type(exc).__name__}: {exc}"
            if stopping:
                return

    def _flush(self, is_open: Callable[[], bool] | None) -> None:
        """Do the tick's queued sends in order while ``is_open()`` (the first in any case; None: all)."""
        queue = self._queue
        while queue:
            queue.popleft()()
            if is_open is not None and not is_open():
                return

    def _drain(self) -> list[_Stream]:
        """Take every sample pushed since the last drain; the streams that got one."""
        head, tail, cap = self._head, self._tail, self._cap
        if head - tail > cap:
            self._dropped += head - tail - cap
            self._tail = tail = head - cap
        got: list[_Stream] = []
        for seq in range(tail, head):
            i = seq % cap
            ok = self._seq[i] == seq
            t, values, stream = self._t[i], self._values[i], self._streams[i]
            self._tail = seq + 1  # a sample whose margin raises is skipped (and counted by _run)
            if not ok or self._seq[i] != seq:  # overwritten before or while it was read
                self._dropped += 1
                continue
            margin = stream.margin(values)
            if margin is not None and margin < stream.margin_min:
                stream.margin_min = margin
            stream.latest = (t, values, margin)
            if not got or got[-1] is not stream:
                got.append(stream)
            if seq % 256 == 255:
                time.sleep(0)  # let the loop's thread have the interpreter
        return got

    def _tick(self) -> None:
        self._ticks += 1
        for stream in self._drain():
            if stream.latest is None:
                continue
            t, values, margin = stream.latest
            ns = round(t * 1e9)
            if self._clock_ns is not None and ns < self._clock_ns and not stream.started:
                self._queue.append(self._server.clear_session)  # a new trajectory starts its time again
            stream.started, self._clock_ns = True, ns
            self._send_signals(stream, t, values, margin, ns)
            self._send_loop(stream, ns)
            self._queue.append(partial(self._server.broadcast_time, ns))
        if self._clock_ns is not None:
            counts = [self.stats().dropped, self._head]
            self._send("/live/dropped", FLOAT_ARRAY, partial(_array_msg, counts, "dropped,pushed"), self._clock_ns)

    def _send_signals(self, stream: _Stream, t: float, values: Mapping[str, Any], margin: Any, ns: int) -> None:
        if margin is not None and "passivity_margin" not in values:
            values = dict(values, passivity_margin=margin)
        shapes, texts = sample_signals(values)
        key = (tuple(shapes.items()), texts)
        buffers = self._maps.get(key)
        if buffers is None:  # about 1 ms of Python for ch4's 33 topics: a tick of its own, sent from the next
            self._maps[key] = [MessageBuffer(tp) for tp in topics_of(shapes, texts, self.settings.robots)]
            return
        for buf in buffers:
            self._send(f"/{stream.name}/{buf.topic.name}", buf.topic.msg_type, partial(buf.fill, t, values), ns)
        if math.isfinite(stream.margin_min):
            low, stream.margin_min = stream.margin_min, math.inf
            self._send(f"/{stream.name}/live/passivity_margin_min", FLOAT_ARRAY, partial(_array_msg, [low], "min"), ns)

    def _send_loop(self, stream: _Stream, ns: int) -> None:
        st = getattr(stream.source, "stats", stream.source)  # a loop's or a pacer's current record
        if not isinstance(st, LoopStats):
            return
        if st is not stream.seen:  # a new run of the loop, a new record
            stream.seen, stream.n_overrun, stream.read = st, 0, dict.fromkeys(stream.read, 0)
        read = stream.read
        for key, suffix in (("period_us", "period_us"), ("wake_us", "wake_latency_us"), ("exec_us", "exec_us")):
            series: list[float] = getattr(st, key)
            n = len(series)
            new, read[key] = series[read[key] : n], n
            if new:
                stat = [min(new), sum(new) / len(new), max(new)]
                self._send(f"/{stream.name}/loop/{suffix}", FLOAT_ARRAY, partial(_array_msg, stat, "min,mean,max"), ns)
        n = len(st.overrun)
        stream.n_overrun += sum(st.overrun[read["overrun"] : n])
        read["overrun"] = n
        counts = [stream.n_overrun, st.n_skipped]
        self._send(f"/{stream.name}/loop/overruns", FLOAT_ARRAY, partial(_array_msg, counts, "overran,skipped"), ns)

    def _send(self, topic: str, msg_type: str, build: Callable[[], Any], ns: int) -> None:
        """Queue the message of ``topic`` (:meth:`_log`), unless the topic is advertised and no
        client subscribes to it."""
        entry = self._channels.get(topic)
        if entry is None or entry[0].has_sinks():
            self._queue.append(partial(self._log, topic, msg_type, build, ns))

    def _log(self, topic: str, msg_type: str, build: Callable[[], Any], ns: int) -> None:
        """Advertise ``topic`` on first use; build and send the message only while a client subscribes."""
        entry = self._channels.get(topic)
        if entry is None:
            schema = self._fg.Schema(name=msg_type, encoding="ros2msg", data=msgdef(msg_type).encode())
            channel = self._fg.Channel(topic, schema=schema, message_encoding="cdr", context=self._context)
            entry = self._channels[topic] = (channel, msg_type)
        channel, advertised = entry
        if advertised != msg_type:
            self._errors += 1
            self._last_error = f"{topic}: a {msg_type} sample on a {advertised} topic"
        elif channel.has_sinks():
            channel.log(serialize(build()), log_time=ns)
            self._sent += 1
