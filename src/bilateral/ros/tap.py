"""The ROS 2 bridge as a watcher of a run (``bilateral run|teleop ... --ros``).

:class:`RosTap` has the interface the experiment driver and
:class:`~bilateral.teleoperation.session.Teleoperation` hand every recorded period to
(``begin(name, loop)``, ``push(t, values)``). The topic map follows the signals' shapes (the
MCAP export's, :mod:`bilateral.ros.messages`), which the first sample of a closed loop shows:
building it and the :class:`~bilateral.ros.bridge.RosBridge` takes 1.5-2 ms of Python, more than
a 500 Hz loop's idle time, so the first sample starts a builder thread instead, which waits for
the loop's idle window (:class:`~bilateral.ros.window.IdleWindow`, shared with the bridge), builds
both and starts the bridge, handing it the Zenoh session that the tap opened when it was made,
before the run (``zenoh.open`` holds the interpreter lock for about 1 ms; without a router the
bridge's thread retries). The samples of the ticks
before the bridge exists are kept (references, at most ``PENDING_MAX``; beyond that counted in
``n_pending_dropped``) and handed to the bridge at the first push after it exists, so a run's
first messages are published too. rosbags is loaded when the tap is made, before the run. Each
period the tap writes the signals into one preallocated frame and pushes it only when a
publication tick of ``rate_hz`` fell since the last one: a period between ticks costs one
comparison and no copy.
"""

from __future__ import annotations

import dataclasses
import math
import threading
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from bilateral.ros.bridge import RosBridge
from bilateral.ros.cdr import warm_up
from bilateral.ros.messages import ROBOTS, TopicMap, sample_signals, topics_of
from bilateral.ros.settings import RosSettings
from bilateral.ros.window import IdleWindow

__all__ = ["PENDING_MAX", "RosTap"]

PENDING_MAX = 256
"""The most samples kept for the bridge while its builder works (2.5 s at 100 Hz)."""


class RosTap:
    """Publish a run's signals on ROS 2 topics while it runs.

    Parameters
    ----------
    settings : RosSettings
        Domain, namespace, router, rate and the optional input topics.
    robots : iterable of {"leader", "follower"}
        The robots whose joint states and wrenches are published (a teleoperation site its own).

    Raises
    ------
    InputError
        Naming ``--ros`` if rosbags (the ``ros`` extra) is missing.
    """

    watcher = "ros"
    """Its name in ``summary.json``'s ``watchers``."""

    def __init__(self, settings: RosSettings, robots: Iterable[str] = ROBOTS) -> None:
        warm_up("--ros")
        self.settings = settings
        self.robots = tuple(robots)
        topics_of({}, (), self.robots)  # an unknown robot is refused here, before the run
        self.bridge: RosBridge | None = None
        self._names: tuple[str, ...] = ()
        self._texts: tuple[str, ...] = ()
        self._views: dict[str, np.ndarray] = {}
        self._frame = np.zeros(0)
        self._rate = float(settings.rate_hz)
        self._last_tick = -1
        self.window = IdleWindow()
        self._pending: list[tuple[float, Mapping[str, object]]] = []
        self._n_pending_dropped = 0
        self._builder: threading.Thread | None = None
        self._build_error: BaseException | None = None
        self._session: Any = None  # opened now, before the run: zenoh.open holds the interpreter ~1 ms
        self._opener = threading.Thread(target=self._open_session, name="bilateral-ros-open", daemon=True)
        self._opener.start()

    def _open_session(self) -> None:
        """Open the Zenoh session before the loop starts; a failure (no router) leaves it to the
        bridge's thread, which warns, counts and retries."""
        try:
            import zenoh

            self._session = zenoh.open(self.settings.zenoh_config())
        except Exception:  # noqa: BLE001 - the bridge reports it when it tries again
            self._session = None

    def begin(self, name: str, loop: Any) -> None:
        """A closed loop called ``name`` starts (``loop``: its statistics).

        Parameters
        ----------
        name : str
            The closed loop's name (its trajectory's).
        loop : LoopStats or None
            The paced loop's statistics (unused).
        """
        self._last_tick = -1

    def _build(self, values: Mapping[str, object]) -> None:
        """The builder thread: in the loop's idle time, the topic map, the frame and the bridge."""
        try:
            self._next_window()
            self.window.follow_loop()
            shapes, texts = sample_signals(values)
            topics = TopicMap.from_signals(shapes, texts, self.robots)  # about 1 ms for ch4's 32 topics
            self._next_window()
            frame = topics.frame()
            self._views = topics.views(frame)
            self._names, self._texts, self._frame = tuple(self._views), topics.texts, frame
            self._opener.join()
            self._next_window()
            bridge = RosBridge(self.settings, topics, self.window, self._session)  # about 1 ms too
            self._session = None  # the bridge's now
            self._next_window()
            self.bridge = bridge.start()  # last: the loop reads it
        except BaseException as exc:  # raised in the loop at its next push
            self._build_error = exc

    def _next_window(self) -> None:
        """Return at the start of the loop's next idle window (a whole one for the next step of
        the build; at once when no loop marks)."""
        self.window.wait(0.05)
        while not self.window.is_open():
            self.window.wait(0.05)

    def _send(self, bridge: RosBridge, t: float, values: Mapping[str, object]) -> None:
        for name in self._names:
            self._views[name][...] = values[name]
        for name in self._texts:
            bridge.set_text(name, str(values[name]))
        bridge.push(t, self._frame)

    def push(self, t: float, values: Mapping[str, object]) -> None:
        """One period's recorded ``values`` at time ``t`` [s]: copied into the frame and queued
        on a publication tick, else nothing.

        Parameters
        ----------
        t : float
            The loop's time [s].
        values : mapping
            The period's recorded signals.
        """
        tick = math.floor(t * self._rate + 1e-9)
        bridge = self.bridge
        if tick == self._last_tick:
            self.window.mark()  # the watchers' threads run after the period, not during it
            return
        self._last_tick = tick
        if bridge is None:
            if self._build_error is not None:
                raise self._build_error
            if self._builder is None:
                self._builder = threading.Thread(target=self._build, args=(values,), name="bilateral-ros-build",
                                                 daemon=True)  # fmt: skip
                self._builder.start()
            if len(self._pending) < PENDING_MAX:
                self._pending.append((t, values))
            else:
                self._n_pending_dropped += 1
            self.window.mark()
            return
        if self._pending:
            self._hand_over(bridge)
        self._send(bridge, t, values)

    def _hand_over(self, bridge: RosBridge) -> None:
        """Give ``bridge`` the ticks kept while it was being built, in order."""
        for t_kept, kept in self._pending:
            self._send(bridge, t_kept, kept)
        self._pending.clear()

    def stats(self) -> dict[str, Any]:
        """What the bridge did (published, dropped, refused), as plain values ({} before it started)."""
        if self.bridge is None:
            return {}
        return dataclasses.asdict(self.bridge.stats()) | {"n_pending_dropped": self._n_pending_dropped}

    def close(self) -> None:
        """Wait for the builder, hand the bridge what it has not had yet, and stop the bridge's
        thread (which publishes what is left and closes the session)."""
        self.window.wake()
        if self._builder is not None:
            self._builder.join(5.0)
        self._opener.join(5.0)
        if self._session is not None:  # no bridge was built (no sample came): the session is ours to close
            self._session.close()
            self._session = None
        bridge = self.bridge
        if bridge is not None:
            self._hand_over(bridge)
            bridge.close()
