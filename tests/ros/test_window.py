"""The idle window of the bridge's and the live view's threads, on a clock the test moves: open
for ``fraction`` of a period after each mark, the period the mean interval between marks, open
without marks; a wait that ends with the first mark after its ``after``; a watcher that takes the
marking thread's scheduling.

Mutations caught: a window that never closes (or never opens) after a mark, a window open
while a loop marks but its period is not measured yet (the watchers' start-up work then falls in
the loop's first periods), a period taken from
the shortest or the latest interval (a late mark and the next one, or the gap between two closed
loops, would shrink the window to nothing or stretch it into the loop's next spin), a wait that ends with any mark however soon, a watcher that
keeps its own scheduling (or takes the loop's own priority) or goes on asking for a thread that has ended.
"""

from __future__ import annotations

import threading
import types

import pytest

from bilateral.errors import InputError
from bilateral.ros import window as window_module
from bilateral.ros.window import IdleWindow

MS = 1_000_000  # [ns]


@pytest.fixture
def clock(monkeypatch):
    """A clock at 1 s that only the test moves (``clock.now`` [ns])."""
    fake = types.SimpleNamespace(now=10**9)
    fake.perf_counter_ns = lambda: fake.now
    monkeypatch.setattr(window_module, "time", fake)
    return fake


def _marks(win: IdleWindow, clock, n: int, period_ns: int) -> None:
    for _ in range(n):
        clock.now += period_ns
        win.mark()
        win.is_open()  # the watcher looks after each mark


def test_open_for_a_fraction_of_the_period_after_each_mark(clock):
    win = IdleWindow(fraction=0.4)
    assert win.is_open()  # no loop marks: always open
    _marks(win, clock, 5, 2 * MS)
    clock.now += int(0.39 * 2 * MS)
    assert win.is_open()
    clock.now += int(0.02 * 2 * MS)
    assert not win.is_open()  # the loop's next spin comes
    clock.now += 60 * MS  # no mark for longer than idle_s: the loop has ended
    assert win.is_open()


def test_shut_while_the_period_is_not_known(clock):
    """The first marks of a loop: shut (even long after a mark) until four intervals measure the
    period; then open after each mark as usual."""
    win = IdleWindow(fraction=0.4)
    win.mark()
    assert not win.is_open()
    _marks(win, clock, 3, 2 * MS)
    clock.now += int(0.1 * 2 * MS)
    assert not win.is_open()  # three intervals: the period is not known yet
    clock.now += int(0.9 * 2 * MS)
    win.mark()
    clock.now += int(0.1 * 2 * MS)
    assert win.is_open()  # four intervals: 2 ms


def test_the_period_is_the_mean_interval(clock):
    """A late mark (a period that overran) and the early one after it leave the 2 ms period; so
    does the gap between two closed loops (0.5 s), after which the period is measured anew."""
    win = IdleWindow(fraction=0.4)
    _marks(win, clock, 6, 2 * MS)
    _marks(win, clock, 1, 3 * MS)  # 1 ms late ...
    _marks(win, clock, 1, 1 * MS)  # ... and the next period on time
    clock.now += int(0.3 * 2 * MS)
    assert win.is_open()  # a window of 0.4 * 1 ms would have closed at 0.4 ms
    clock.now += int(0.2 * 2 * MS)
    assert not win.is_open()  # ... and one of 0.4 * 3 ms not yet
    clock.now += 500 * MS  # the next closed loop starts half a second later
    win.mark()
    clock.now += int(0.5 * 2 * MS)
    assert not win.is_open()  # the gap is no period
    _marks(win, clock, 6, 5 * MS)  # a loop of another period
    clock.now += int(0.3 * 5 * MS)
    assert win.is_open()
    clock.now += int(0.2 * 5 * MS)
    assert not win.is_open()


def test_a_wait_ends_with_the_first_mark_after_its_delay(clock):
    win = IdleWindow()
    _marks(win, clock, 3, 2 * MS)
    win._event.clear()
    win._wake_after_ns = clock.now + 5 * MS  # as wait(timeout, after=0.005) sets it
    win._waiting = True
    for _ in range(2):  # 2 and 4 ms later: too soon
        clock.now += 2 * MS
        win.mark()
        assert not win._event.is_set()
    clock.now += 2 * MS
    win.mark()
    assert win._event.is_set() and not win._waiting


def test_the_watcher_takes_the_loops_scheduling(monkeypatch, clock):
    """The policy of the thread that marks and one priority below its own (a watcher at the
    loop's priority cannot be preempted by the loop's wake), looked up by its native id; a
    thread that has ended is not asked again."""
    calls: list[tuple] = []
    fake_os = types.SimpleNamespace(
        SCHED_OTHER=0,
        SCHED_FIFO=1,
        SCHED_RR=2,
        sched_getscheduler=lambda tid: (calls.append(("get", tid)), 1)[1],  # SCHED_FIFO
        sched_getparam=lambda tid: types.SimpleNamespace(sched_priority=80),
        sched_setscheduler=lambda pid, policy, param: calls.append(("set", pid, policy, param.sched_priority)),
        sched_param=lambda p: types.SimpleNamespace(sched_priority=p),
    )
    monkeypatch.setattr(window_module, "os", fake_os)
    win = IdleWindow()
    win.follow_loop()
    assert calls == []  # no loop yet
    loop = threading.Thread(target=win.mark)
    loop.start()
    loop.join()
    clock.now += 200 * MS
    win.follow_loop()
    assert calls == [("get", loop.native_id), ("set", 0, 1, 79)]
    clock.now += 200 * MS
    win.follow_loop()
    assert calls[-1] == ("get", loop.native_id)  # the same: nothing set again

    def ended(tid):
        raise ProcessLookupError(tid)

    fake_os.sched_getscheduler = ended
    clock.now += 200 * MS
    win.follow_loop()
    n = len(calls)
    clock.now += 200 * MS
    win.follow_loop()
    assert len(calls) == n


def test_bad_settings_are_refused():
    for kwargs, field in (
        ({"fraction": 0.0}, "fraction"),
        ({"fraction": 1.0}, "fraction"),
        ({"idle_s": 0.0}, "idle_s"),
    ):
        with pytest.raises(InputError) as exc:
            IdleWindow(**kwargs)
        assert exc.value.field == field
