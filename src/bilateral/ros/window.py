"""When a watcher's thread may run Python without delaying the control loop (:class:`IdleWindow`).

The bridge's and the live view's threads share the interpreter lock with the control loop. A
paced loop holds it while it spins before each deadline and while it works; a thread that wants
it then makes the loop wait (up to the interpreter's switch interval, 100 us in a paced run) and
takes it for as long again. So the watchers work in the loop's idle time instead: the loop marks
each period when its work is (nearly) done (``push``, O(1): a clock read and two stores), and a
watcher's thread, woken by the mark, works from it for at most ``fraction`` of a period, one
message at a time, then sleeps until a later mark. The period ``P`` is the mean interval between
marks over the last seconds (a late mark, and the next one early after it, do not change it; the
gap between two closed loops starts a new measure); without marks for ``idle_s`` (no loop, or a
loop that has ended) the window is always open. While a loop marks but its period is not measured
yet (its first ``_MIN_MARKS`` periods), the window stays shut: a watcher's start-up work (the
Zenoh session and its declarations, the live view's channels) would otherwise fall into the loop's
first periods and make some of them overrun (measured: periods of 3-10 ms at 500 Hz).

The window ends before the loop's next spin when the period's work up to the mark ``W_m`` and
the spin ``S`` before each deadline (300 us by default) leave room: ``W_m + fraction P < P - S``;
at the default 0.4, ``W_m`` up to ``0.6 P - S`` (900 us at 500 Hz, 300 us at 1 kHz). The loop's
work after the mark (the experiment driver's closed loop marks, then advances the plant) shares
the interpreter with the watcher at the window's start: it takes longer, the deadlines do not
move. (A window placed after the loop's whole work by its statistics, ``W`` to ``P - S - W``
after the mark, was measured too: shorter work per period, but later wakes.)

A watcher's thread also takes the loop's scheduling policy, one priority below the loop's
(:meth:`follow_loop`: ``SCHED_FIFO`` at the loop's priority less one while a paced loop runs,
the loop's normal policy after): a thread that holds the interpreter lock and is preempted by
another process would make the loop wait for it, however short its work; and a watcher at the
loop's own priority could not be preempted by the loop's wake (``SCHED_FIFO`` threads of one
priority run until they block), which measured wakes 1.3-1.6 ms late at 500 Hz on two cores.
"""

from __future__ import annotations

import os
import threading
import time

from bilateral.errors import InputError

__all__ = ["IdleWindow"]

_FOLLOW_NS = 100_000_000  # how often a watcher looks at the loop's scheduling
_BASELINE_NS = 2_000_000_000  # the period is the mean interval between marks over up to 2 s ...
_MIN_MARKS = 4  # ... and at least this many intervals


class IdleWindow:
    """The part of each control period after the loop's work, in which a watcher may run.

    Parameters
    ----------
    fraction : float
        How much of a period after each mark the window stays open, in (0, 1).
    idle_s : float
        Without a mark for this long [s], the window is open (no loop is pacing).
    """

    def __init__(self, fraction: float = 0.4, idle_s: float = 0.05) -> None:
        if not 0.0 < fraction < 1.0:
            raise InputError("fraction", f"must lie in (0, 1), got {fraction!r}")
        if not idle_s > 0.0:
            raise InputError("idle_s", f"must be positive [s], got {idle_s!r}")
        self.fraction = float(fraction)
        self._idle_ns = int(idle_s * 1e9)
        self._event = threading.Event()
        self._waiting = False
        self._wake_after_ns = 0
        self._mark_ns = 0  # the loop's side: the latest mark and the count of marks
        self._marks = 0
        self._loop_tid = 0  # the marking thread's (the loop's) native id
        # the watcher's side
        self._followed: tuple[int, int] | None = None  # the policy and priority taken from the loop
        self._looked_ns = 0
        self._seen_ns, self._seen_marks = 0, 0  # the mark it saw last
        self._ref_ns, self._ref_marks = 0, 0  # the mark the period is measured from
        self._period_ns = 0

    # ------------------------------------------------------------ the loop's side
    def mark(self) -> None:
        """The loop's period has reached its mark (the loop calls it once per period)."""
        now = self._mark_ns = time.perf_counter_ns()
        self._marks += 1
        if not self._loop_tid:
            self._loop_tid = threading.get_native_id()
        if self._waiting and now >= self._wake_after_ns:  # a watcher sleeps until this mark
            self._waiting = False
            self._event.set()

    # ------------------------------------------------------------ the watcher's side
    def follow_loop(self) -> None:
        """Give the calling (watcher's) thread the scheduling policy of the thread that marks and
        the priority below its own (a real-time loop at priority 1: the normal policy), looked up
        at most every 0.1 s; where the system refuses or has no such call, nothing changes."""
        now = time.perf_counter_ns()
        if not self._loop_tid or now - self._looked_ns < _FOLLOW_NS:
            return
        self._looked_ns = now
        try:
            policy = os.sched_getscheduler(self._loop_tid)
            priority = os.sched_getparam(self._loop_tid).sched_priority
            if self._followed != (policy, priority):
                mine = (policy, priority - 1)
                if policy in (os.SCHED_FIFO, os.SCHED_RR) and priority <= 1:
                    mine = (os.SCHED_OTHER, 0)
                os.sched_setscheduler(0, mine[0], os.sched_param(mine[1]))  # Linux: this thread only
                self._followed = (policy, priority)
        except (OSError, AttributeError):  # the loop's thread has ended, not permitted, or not Linux
            self._loop_tid = 0

    def wake(self) -> None:
        """End a :meth:`wait` now (the watcher is being stopped)."""
        self._event.set()

    def wait(self, timeout: float, after: float = 0.0) -> None:
        """Sleep until the first mark at least ``after`` [s] from now, or :meth:`wake`. While a loop
        marks, the wake comes with a mark (never at some instant of the loop's spin or work);
        without marks, after ``timeout`` [s].

        Parameters
        ----------
        timeout : float
            The longest sleep without marks [s].
        after : float
            The shortest sleep [s] (0: the next mark).
        """
        now = time.perf_counter_ns()
        self._event.clear()
        looping = self._marks > 0 and now - self._mark_ns < self._idle_ns
        self._wake_after_ns = now + int(after * 1e9)
        self._waiting = True
        self._event.wait(max(timeout, after + self._idle_ns * 1e-9) if looping else timeout)
        self._waiting = False

    def is_open(self) -> bool:
        """Whether the watcher may run now (the module's docstring).

        Returns
        -------
        bool
            True while the window is open.
        """
        n = self._marks  # the count first: a mark read after it is as new or newer
        mark, now = self._mark_ns, time.perf_counter_ns()
        if n == 0 or now - mark > self._idle_ns:
            return True
        self._measure(mark, n, now)
        if not self._period_ns:
            return False  # a loop marks but its period is not known yet: its first periods are its own
        return now - mark < self.fraction * self._period_ns

    def _measure(self, mark: int, n: int, now: int) -> None:
        """The period: the mean interval between marks since a reference mark, the reference
        renewed every ``_BASELINE_NS`` and after a gap between two closed loops (no marks for
        ``idle_s``)."""
        if n <= self._seen_marks:
            return
        if not self._ref_marks or mark - self._seen_ns > self._idle_ns:
            self._ref_ns, self._ref_marks = mark, n  # the first marks, or a new closed loop
        elif n - self._ref_marks >= _MIN_MARKS:
            self._period_ns = (mark - self._ref_ns) // (n - self._ref_marks)
            if mark - self._ref_ns > _BASELINE_NS:
                self._ref_ns, self._ref_marks = mark, n
        self._seen_ns, self._seen_marks = mark, n
