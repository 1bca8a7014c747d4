"""The double buffer of the controllers' problems (:mod:`bilateral.control.swap`), on stand-in builds.

Mutations caught:

* ``swap-early``: in ``"deterministic"`` mode a finished build lands before its due step (the landing
  step would then depend on the worker's speed): the due-step test;
* ``swap-no-wait``: in ``"deterministic"`` mode an unfinished build is skipped at its due step instead
  of finished there: the due-step test (the gate keeps the worker out, so only the step can finish it);
* ``swap-at-completion``: a finished build replaces the problem in use at once, from the thread that
  finishes it, not at the next boundary: the boundary test;
* ``swap-request-dropped``: a request while another is pending is dropped (the older one lands): the
  replacement test;
* ``swap-async-starves``: in ``"async"`` mode a request abandons a started build too (a stream of
  requests faster than the builds never lands one): the started-build test;
* ``swap-error-lost``: a build that raises is dropped silently: the error test;
* ``swap-gate-unpaced``: the worker ignores the steps' period and starts a segment just before the
  next step is due (where it would hold the interpreter lock into that step): the period test;
* ``swap-gate-fixed-quarter``: the window before the next step ignores how long the segments take
  (a segment longer than a quarter period started at 0.6 periods runs into the next step): the
  window test;
* ``swap-wake-in-step``: a request made inside a step wakes the worker at once (which then takes the
  interpreter lock from that step only to find the gate closed): the hand-over test.
"""

import threading
import time

import pytest

from bilateral.control import swap as swap_module
from bilateral.control.swap import ProblemSwap, _Gate, run_to_end
from bilateral.errors import InputError


def segments(value, n, log=None, hold=None):
    """A build of ``n`` segments returning ``value``; each segment appends its thread's name to ``log``
    and, with ``hold``, first waits for that event."""

    def build(pid):
        for _ in range(n):
            if hold is not None:
                hold.wait(5.0)
            if log is not None:
                log.append(threading.current_thread().name)
            yield
        return (value, pid)

    return build


def wait_until(predicate, timeout=5.0):
    end = time.monotonic() + timeout
    while not predicate():
        if time.monotonic() > end:
            raise AssertionError("timed out")
        time.sleep(1e-3)


def test_sync_builds_in_the_callers_thread_and_lands_at_its_due_step():
    sw = ProblemSwap("sync", "first")
    log = []
    pid = sw.request(segments("second", 3, log), due=2)
    assert log == [threading.current_thread().name] * 3 and sw.pending_done
    assert sw.current == "first"  # built, not yet in use
    assert sw.take(1) == ("first", False)
    assert sw.take(2) == (("second", pid), True)
    assert sw.current_id == pid and sw.take(3) == (("second", pid), False)


@pytest.mark.parametrize("ready", [True, False], ids=["built-by-the-worker", "finished-by-the-step"])
def test_deterministic_lands_exactly_at_the_due_step(ready):
    sw = ProblemSwap("deterministic", "first")
    log = []
    if not ready:
        sw.begin()  # a step is running: the worker may not advance the build
    pid = sw.request(segments("second", 4, log), due=3)
    if ready:
        wait_until(lambda: sw.pending_done)
        assert all(name == "bilateral-rebuild" for name in log)
    for k in range(3):
        assert sw.take(k) == ("first", False), k  # not before the due step, even when built
    if not ready:
        time.sleep(0.02)
        assert log == []  # the gate kept the worker out
    assert sw.take(3) == (("second", pid), True)
    assert len(log) == 4
    if not ready:
        assert set(log) == {threading.current_thread().name}  # the step finished the whole build
    sw.end()


def test_async_never_waits_and_lands_at_the_first_boundary_after_it_is_built():
    sw = ProblemSwap("async", "first")
    hold = threading.Event()
    pid = sw.request(segments("second", 2, hold=hold), due=0)
    for k in range(5):
        assert sw.take(k) == ("first", False)  # the build is held: the steps go on without it
    hold.set()
    wait_until(lambda: sw.pending_done)
    assert sw.take(5) == (("second", pid), True)


def test_a_build_that_completes_during_a_step_lands_at_the_next_boundary():
    """The step has taken its problem; a build finished while it runs (here by another thread) must not
    replace it: the problem in use changes at the next ``take``, which reports the swap."""
    sw = ProblemSwap("async", "first")
    sw.begin()
    p, swapped = sw.take(0)
    pid = sw.request(segments("second", 2), due=0)
    finisher = threading.Thread(target=sw.finish)
    finisher.start()
    finisher.join(5.0)
    assert sw.pending_done
    assert (p, swapped) == ("first", False) and sw.current == "first" and sw.current_id == 0
    sw.end()
    sw.begin()
    assert sw.take(1) == (("second", pid), True)
    sw.end()


def test_a_request_replaces_the_pending_one():
    sw = ProblemSwap("deterministic", "first")
    sw.begin()
    sw.request(segments("second", 2), due=1)
    pid = sw.request(segments("third", 2), due=1)
    assert sw.take(1) == (("third", pid), True)
    assert sw.take(2) == (("third", pid), False)  # the abandoned one never lands
    sw.end()


def test_async_lets_a_started_build_land_before_a_newer_request():
    """Requests faster than the builds: the started one still lands, then the newest waiting one (an
    intermediate one is replaced); without this a stream of requests would never swap."""
    sw = ProblemSwap("async", "first")
    hold, log = threading.Event(), []
    first = sw.request(segments("second", 2, log, hold), due=0)
    wait_until(lambda: sw._job.started)
    sw.request(segments("third", 1), due=0)
    newest = sw.request(segments("fourth", 1), due=0)
    hold.set()
    wait_until(lambda: sw.pending_done)
    assert sw.take(0) == (("second", first), True)
    wait_until(lambda: sw.pending_done)
    assert sw.take(1) == (("fourth", newest), True)
    assert sw.pending is None


def test_land_now_brings_a_deterministic_build_forward():
    sw = ProblemSwap("deterministic", "first")
    pid = sw.request(segments("second", 2), due=10)
    sw.land_now(4)
    assert sw.take(4) == (("second", pid), True)


def failing(pid):
    yield
    raise InputError("Q", "refused by the build")


@pytest.mark.parametrize("mode", ["deterministic", "async"])
def test_a_build_that_raises_raises_at_its_boundary_and_keeps_the_problem_in_use(mode):
    sw = ProblemSwap(mode, "first")
    sw.request(failing, due=0)
    wait_until(lambda: sw.pending_done)
    with pytest.raises(InputError, match="^Q"):
        sw.take(0)
    assert sw.take(1) == ("first", False)


def test_sync_raises_at_the_request():
    sw = ProblemSwap("sync", "first")
    with pytest.raises(InputError, match="^Q"):
        sw.request(failing, due=0)
    assert sw.take(0) == ("first", False) and sw.pending is None


def test_install_abandons_the_pending_build_and_restarts_the_ids():
    sw = ProblemSwap("deterministic", "first")
    sw.request(segments("second", 2), due=0)
    sw.install("fresh")
    assert sw.take(0) == ("fresh", False) and sw.current_id == 0
    assert sw.request(segments("third", 1), due=0) == 1


def test_an_unknown_mode_is_refused_by_name():
    with pytest.raises(InputError, match="^rebuild"):
        ProblemSwap("later", "first")


def test_the_worker_starts_no_segment_in_the_last_quarter_of_a_period():
    """Steps every 1 s: a build asked for 0.8 s after a step began waits for the next step (or, with
    none, for 1.25 periods of idleness) before its first segment."""
    sw = ProblemSwap("async", "first", period=1.0)
    sw.begin()
    sw.end()
    began = time.perf_counter()
    time.sleep(0.8)
    sw.request(segments("second", 1), due=0)
    time.sleep(0.1)
    if time.perf_counter() - began < 1.2:  # (a loaded machine may have slept past the window)
        assert not sw._job.started
    wait_until(lambda: sw.pending_done, timeout=10.0)
    assert time.perf_counter() - began >= 1.25
    assert sw.take(0)[1]


def test_the_window_before_a_step_grows_with_the_segments():
    """Steps every 1 s: before any segment, a segment may start 0.6 s after a step; once one took
    0.5 s, one that would start there waits for the next step (1.25 s idle here), and however long the
    segments, the first quarter of a period stays the worker's."""
    gate = _Gate(1.0)
    assert gate.window() == pytest.approx(0.25)
    gate.began = time.perf_counter() - 0.6
    t0 = time.perf_counter()
    gate.wait()
    assert time.perf_counter() - t0 < 0.2
    gate.ran(0.5)
    assert gate.window() == pytest.approx(0.55)
    gate.began = time.perf_counter() - 0.6
    t0 = time.perf_counter()
    gate.wait()
    assert time.perf_counter() - t0 >= 0.6  # (until 1.25 s after the step began)
    gate.ran(5.0)
    assert gate.window() == pytest.approx(0.75)
    for _ in range(60):  # one slow segment is forgotten as faster ones run
        gate.ran(0.01)
    assert gate.window() == pytest.approx(0.25)


@pytest.mark.parametrize("mode", ["async", "deterministic"])
def test_a_request_made_in_a_step_reaches_the_worker_when_the_step_ends(mode, monkeypatch):
    handed = []
    monkeypatch.setattr(swap_module._WORKER, "submit", lambda job: handed.append(job.id))
    sw = ProblemSwap(mode, "p0")
    sw.begin()
    pid = sw.request(segments("p1", 2), due=3)
    assert handed == []  # not while the step runs
    sw.end()
    assert handed == [pid]
    sw.end()  # (an end without a step hands nothing over twice)
    assert handed == [pid]
    pid2 = sw.request(segments("p2", 2), due=3)  # outside a step: at once
    assert handed == [pid, pid2]


def test_run_to_end_returns_what_the_build_returns():
    log = []
    assert run_to_end(segments("p", 3, log)(7)) == ("p", 7)
    assert log == ["MainThread"] * 3
