"""A controller's QP, double-buffered: the problem every step solves, and the next one, prepared off
the hot path and swapped in at a step boundary.

A new QP (the tube MPC's rows after its parameter set shrank, its cost after the LMS estimate moved,
the transparency MPC's cost after :meth:`~bilateral.control.transparency.mpc.TransparencyMPC.set_weights`)
and a solver workspace set up for it cost 0.3-1 ms, several times a step. A controller hands the work
to :class:`ProblemSwap` as a *build*: a generator that yields between its segments and returns the new
problem. ``step`` keeps solving the problem in use and asks :meth:`ProblemSwap.take` once per step,
before its solve, which problem that step solves: the step boundary. A build that completes during a
solve waits for the next boundary, so a step never mixes two problems.

Modes (:data:`RebuildMode`):

* ``"sync"``: the build runs to its end in the thread that requests it (the tube MPC's step, the
  caller of ``set_weights``); it lands at the step its request names (``due``).
* ``"deterministic"``: the build runs on the worker thread and lands exactly at its ``due`` step; a
  step that finds it unfinished finishes it itself, the only wait. Which problem each step solves then
  depends on the step count alone, and a run is reproducible from its seed: the mode of experiments
  and tests.
* ``"async"``: the build runs on the worker thread and lands at the first boundary at which it is
  finished; a step never waits for it. Which step that is depends on timing: two runs may differ.

The worker thread. One daemon thread per process, started by the first request (it takes the
scheduling policy of the thread that makes it: in a paced loop with real-time priority, the loop's).
It advances one build a segment at a time and only while no step of that buffer runs (``begin`` closes
a gate, ``end`` opens it) and, for paced steps, not in the last quarter of a period before the next
one, or in the last stretch as long as its recent segments where they took longer (up to three
quarters of the period): in CPython a thread holding the interpreter lock delays every other, so the
segments are short (a few hundred microseconds) and run between steps. For the same reason a request
made inside a step reaches the worker when the step ends: woken at once, the worker would take the
interpreter lock from the step only to find the gate closed. A step that finishes a build takes over
at the worker's next segment boundary. A replaced problem is released by the next build, not by the step
that swapped it out (freeing a solver workspace takes tens of microseconds).

A request replaces a build that has not landed yet (abandoned at its next segment boundary), except
in ``"async"`` mode once that build has started: the new request then waits for it to land and starts
next (a later request replaces a waiting one), so that requests faster than the builds still make
progress. A build that raises re-raises at the boundary where it would have landed (at once in
``"sync"``).
"""

from __future__ import annotations

import os
import queue
import threading
import time
from collections.abc import Callable, Generator
from typing import Any, Generic, Literal, TypeVar

from bilateral.errors import InputError

__all__ = ["REBUILD_MODES", "Build", "ProblemSwap", "RebuildMode", "check_rebuild_mode", "run_to_end"]

RebuildMode = Literal["sync", "deterministic", "async"]
"""How a controller prepares a new problem (see the module docstring)."""

REBUILD_MODES: tuple[str, ...] = ("sync", "deterministic", "async")

T = TypeVar("T")

Build = Generator[None, None, T]
"""A build: yields between its segments, returns the new problem."""


def run_to_end(build: Build[T]) -> T:
    """Run ``build``'s segments one after the other in the calling thread; return what it returns.

    Parameters
    ----------
    build : Build
        A generator that yields between its segments.
    """
    while True:
        try:
            next(build)
        except StopIteration as stop:
            return stop.value


def check_rebuild_mode(field: str, mode: str) -> str:
    """Return ``mode`` if it is one of :data:`REBUILD_MODES`, else raise :class:`InputError` naming ``field``."""
    if mode not in REBUILD_MODES:
        raise InputError(field, f"must be one of {list(REBUILD_MODES)}, got {mode!r}")
    return mode


class _Gate:
    """When the worker may run a segment of a buffer's build: no step of the buffer runs, and (given the
    steps' period) the next step is not expected before a segment started now would end: no segment
    starts in the last quarter of a period, or in the last ``longest`` seconds before the next step
    where the recent segments took longer (at most the last three quarters: the worker keeps the
    first quarter of every period). A loop that has not stepped for 1.25 periods is idle: the worker
    goes on."""

    DECAY = 0.9
    """Per segment, the remembered longest segment shrinks by this factor (one slow segment does not
    hold the worker back for long)."""

    def __init__(self, period: float | None) -> None:
        self.stepping = threading.Lock()  # held by a step (a lock: a tenth of an Event's cost per step)
        self.period = period
        self.began = -float("inf")  # when the last step began [perf_counter s]
        self.longest = 0.0  # the longest recent segment [s]

    def window(self) -> float:
        """How long before the next step no segment starts [s] (0 without a period)."""
        if self.period is None:
            return 0.0
        return min(max(0.25, 1.1 * self.longest / self.period), 0.75) * self.period

    def ran(self, seconds: float) -> None:
        """A segment took ``seconds``.

        Parameters
        ----------
        seconds : float
            Its wall time.
        """
        self.longest = max(seconds, self.DECAY * self.longest)

    def wait(self) -> None:
        """Block until a segment may run."""
        while True:
            with self.stepping:  # no step runs now
                pass
            if self.period is None:
                return
            since = time.perf_counter() - self.began
            if not self.period - self.window() <= since < 1.25 * self.period:
                return
            time.sleep(1.25 * self.period - since)


class _Job(Generic[T]):
    """One requested problem: its build, where it stands, and what it returned or raised."""

    __slots__ = (
        "abandoned", "done", "due", "error", "gate", "gen", "id", "lock", "result", "retired", "spec", "started",
    )  # fmt: skip

    def __init__(self, pid: int, spec: Any, due: int, gen: Build[T], gate: _Gate) -> None:
        self.id, self.spec, self.due, self.gen, self.gate = pid, spec, due, gen, gate
        self.lock = threading.Lock()  # one segment at a time, whichever thread runs it
        self.done = self.abandoned = self.started = False
        self.retired: Any = None  # a problem replaced earlier, released by whoever runs this job
        self.result: T | None = None
        self.error: BaseException | None = None

    def advance(self) -> None:
        """Run one segment (the caller holds ``lock``)."""
        self.started = True
        try:
            next(self.gen)
        except StopIteration as stop:
            self.result, self.done = stop.value, True
        except BaseException as exc:  # kept for the boundary where the problem would have landed
            self.error, self.done = exc, True

    def finish(self) -> None:
        """Run the remaining segments in the calling thread."""
        with self.lock:
            while not self.done:
                self.advance()


class _Worker:
    """The process's worker thread: builds jobs one segment at a time, each while its buffer's gate is open."""

    def __init__(self) -> None:
        self._after_fork()

    def _after_fork(self) -> None:
        self._queue: queue.SimpleQueue[_Job[Any]] = queue.SimpleQueue()
        self._thread: threading.Thread | None = None
        self._start_lock = threading.Lock()

    def submit(self, job: _Job[Any]) -> None:
        with self._start_lock:
            if self._thread is None or not self._thread.is_alive():
                self._thread = threading.Thread(target=self._run, name="bilateral-rebuild", daemon=True)
                self._thread.start()
        self._queue.put(job)

    def _run(self) -> None:
        while True:
            job = self._queue.get()
            while True:
                job.gate.wait()  # no step of this buffer runs now
                job.retired = None  # the problem it replaces next released here, between steps
                with job.lock:
                    if job.done or job.abandoned:
                        break
                    t0 = time.perf_counter()
                    job.advance()
                    job.gate.ran(time.perf_counter() - t0)
            job = None  # type: ignore[assignment]  # the build's objects are not kept alive here


_WORKER = _Worker()
if hasattr(os, "register_at_fork"):  # a forked child has no worker thread: start a new one there
    os.register_at_fork(after_in_child=_WORKER._after_fork)


class ProblemSwap(Generic[T]):
    """The problem in use and the one being prepared, for one controller.

    Parameters
    ----------
    mode : RebuildMode
        ``"sync"``, ``"deterministic"`` or ``"async"`` (see the module docstring).
    initial : T
        The problem in use until the first swap; its id is 0.
    period : float, optional
        The steps' period [s], when they are paced: the worker then starts no segment in the last
        quarter of a period before the next step is expected.

    Notes
    -----
    A step calls :meth:`begin`, then :meth:`take` before its solve, and :meth:`end` when it returns
    (also when it raises). :meth:`request` may be called from any thread.
    """

    def __init__(self, mode: RebuildMode, initial: T, period: float | None = None) -> None:
        self.mode = check_rebuild_mode("rebuild", mode)
        self._lock = threading.Lock()
        self._gate = _Gate(period)
        self.install(initial)

    @property
    def current(self) -> T:
        """The problem in use: the one the last boundary chose."""
        return self._current

    @property
    def current_id(self) -> int:
        """Id of the problem in use (0: the one installed last, by :meth:`install`)."""
        return self._current_id

    @property
    def pending(self) -> Any:
        """The ``spec`` of the newest requested problem that has not landed yet (``None``: none)."""
        job = self._queued or self._job
        return None if job is None else job.spec

    @property
    def pending_done(self) -> bool:
        """Whether the requested problem is built (it still lands only at a boundary)."""
        job = self._job
        return job is not None and job.done

    def install(self, problem: T) -> None:
        """Use ``problem`` from now on, as id 0, and abandon any request (a new run: ``reset``)."""
        with self._lock:
            for old in (getattr(self, "_job", None), getattr(self, "_queued", None)):
                if old is not None:
                    old.abandoned = True
            self._job: _Job[T] | None = None
            self._queued: _Job[T] | None = None  # async: the next request, after the started one
            self._retired: T | None = None
            self._deferred: list[_Job[T]] = []  # requested during a step: handed to the worker at its end
            self._current, self._current_id, self._next_id = problem, 0, 1

    def request(self, build: Callable[[int], Build[T]], due: int, spec: Any = None, now: bool = False) -> int:
        """Ask for a new problem; return its id.

        Parameters
        ----------
        build : callable
            ``build(id)`` returns the build (a generator that yields between segments and returns
            the problem); it is called here, in the calling thread.
        due : int
            The step at whose boundary the problem lands in ``"deterministic"`` and ``"sync"`` modes
            (``"async"``: the first boundary at which it is built).
        spec : object, optional
            What the problem is built for, readable as :attr:`pending` until it lands.
        now : bool
            Build it here and now whatever the mode, replacing any other request (a step that
            needs it at its own boundary).
        """
        with self._lock:
            pid = self._next_id
            self._next_id += 1
            job: _Job[T] = _Job(pid, spec, due, build(pid), self._gate)
            job.retired, self._retired = self._retired, None
            old, queued = self._job, self._queued
            if queued is not None:
                queued.abandoned = True
                self._queued = None
            if self.mode == "async" and not now and old is not None and old.started:
                self._queued = job  # the started one lands first
                return pid
            if old is not None:
                old.abandoned = True
            self._job = job
        if now or self.mode == "sync":
            job.retired = None
            job.finish()
            if job.error is not None:
                with self._lock:
                    if self._job is job:
                        self._job = None
                raise job.error
        else:
            self._submit(job)
        return pid

    def _submit(self, job: _Job[T]) -> None:
        """Hand ``job`` to the worker, or, while a step runs, to that step's :meth:`end`: woken inside a
        step, the worker would take the interpreter lock from it (for up to a switch interval) only to
        find the gate closed."""
        with self._lock:
            if self._gate.stepping.locked():
                self._deferred.append(job)
                return
        _WORKER.submit(job)

    def finish(self) -> None:
        """Finish the requested problem now, in the calling thread (it still lands at a boundary)."""
        job = self._job
        if job is not None:
            job.finish()

    def land_now(self, k: int) -> None:
        """Finish the requested problem in the calling thread and let it land at step ``k``'s boundary
        (in ``"deterministic"`` mode too, where it was due later).

        Parameters
        ----------
        k : int
            The step whose boundary it lands at.
        """
        with self._lock:
            if self._queued is not None:  # the newest request is the one wanted now
                if self._job is not None:
                    self._job.abandoned = True
                self._job, self._queued = self._queued, None
            job = self._job
        if job is not None:
            job.due = min(job.due, k)
            job.finish()

    def begin(self) -> None:
        """A step starts: the worker stops at its next segment boundary."""
        gate = self._gate
        gate.stepping.acquire(blocking=False)  # (held already: a step began and did not end; still closed)
        gate.began = time.perf_counter()

    def end(self) -> None:
        """The step is over: the worker may go on (nothing to do when no step had begun)."""
        stepping = self._gate.stepping
        with self._lock:  # (with _submit's test: a job deferred to this step is handed over here)
            if stepping.locked():
                stepping.release()
            deferred, self._deferred = self._deferred, []
        for job in deferred:
            _WORKER.submit(job)

    def take(self, k: int) -> tuple[T, bool]:
        """The boundary of step ``k``: the problem that step solves, and whether it landed here.

        Parameters
        ----------
        k : int
            The step's index (the count of the steps before it).
        """
        job = self._job
        if job is None:
            return self._current, False
        if self.mode == "async":
            if not job.done:
                return self._current, False
        elif job.due > k:
            return self._current, False
        else:
            job.finish()
        with self._lock:
            if self._job is not job:  # replaced meanwhile: the newer one lands at a later boundary
                return self._current, False
            self._job, queued, self._queued = self._queued, self._queued, None
        if queued is not None:
            self._submit(queued)
        if job.error is not None:
            raise job.error
        self._retire(self._current)
        self._current, self._current_id = job.result, job.id  # type: ignore[assignment]
        return self._current, True

    def _retire(self, old: T) -> None:
        """Keep the replaced problem until the next request: freeing a solver workspace costs tens of
        microseconds, so it is released by that request's build (on the worker thread, between
        steps), not by the step that swapped."""
        self._retired = old
