"""The paced loop: absolute deadlines, the overrun policies, the real-time options and their
fallbacks, and a real-time run of a shipped scenario. Figures here are loose structural limits;
the exact latencies are measured by ``bilateral bench loop``."""

import gc
import json
import os
import time
import warnings

import numpy as np
import pytest
from click.testing import CliRunner

from bilateral.cli import main
from bilateral.errors import InputError
from bilateral.runtime import LoopSettings, Pacer, RealtimeLoop, RealtimeWarning
from bilateral.sim.simulator import run_closed_loop


def busy(seconds: float) -> None:
    end = time.perf_counter() + seconds
    while time.perf_counter() < end:
        pass


@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"period": 0.0}, "period"),
        ({"period": -1e-3}, "period"),
        ({"period": float("nan")}, "period"),
        ({"period": 1e-6}, "period"),
        ({"priority": 100}, "priority"),
        ({"cpu": 10_000}, "cpu"),
        ({"gc": "sometimes"}, "gc"),
        ({"overrun": "panic"}, "overrun"),
        ({"spin_us": -1.0}, "spin_us"),
    ],
)
def test_bad_settings_name_the_field(kwargs, field):
    with pytest.raises(InputError, match=field):
        LoopSettings(**kwargs)


def test_deadlines_are_absolute():
    """Catches: a deadline taken relative to the wake (now + period) instead of t0 + k period,
    which drifts by the work of every period (here 0.3 ms of 1 ms, 150 ms over the run)."""
    n, period = 500, 1e-3
    stats = RealtimeLoop(LoopSettings(period, priority=0), lambda k: busy(3e-4)).run(n)
    assert stats.n_periods + stats.n_skipped == n
    first_to_last_wake = np.sum(stats.period_us) * 1e-6
    assert first_to_last_wake < (n - 1) * period * 1.03  # a relative schedule takes 1.3x
    assert abs(np.median(stats.period_us) - 1000.0) < 100.0


def test_skip_policy_drops_missed_periods_and_counts_them():
    """Catches: overruns not counted, skipped periods run anyway, the consecutive count off."""
    ran = []

    def step(k):
        ran.append(k)
        if k == 5:
            busy(3.5e-3)  # overruns: periods 6, 7, 8 are missed

    stats = RealtimeLoop(LoopSettings(1e-3, priority=0, overrun="skip"), step).run(20)
    s = stats.summary()
    assert s["n_overruns"] >= 1 and s["n_skipped_periods"] >= 2
    assert 6 not in ran and 7 not in ran
    assert len(ran) == 20 - s["n_skipped_periods"] and s["max_consecutive_overruns"] >= 1
    assert s["overrun_fraction"] == s["n_overruns"] / s["n_periods"]


def test_late_policy_runs_every_period():
    ran = []

    def step(k):
        ran.append(k)
        if k == 5:
            busy(3.5e-3)

    stats = RealtimeLoop(LoopSettings(1e-3, priority=0, overrun="late"), step).run(20)
    assert ran == list(range(20)) and stats.n_skipped == 0
    assert sum(stats.overrun) >= 1
    assert max(stats.wake_us) > 1000.0  # the missed periods ran late, back to back


def test_step_returning_false_stops():
    stats = RealtimeLoop(LoopSettings(1e-3, priority=0), lambda k: k < 3).run(100)
    assert stats.n_periods == 4


def test_refused_priority_falls_back_with_one_warning(monkeypatch):
    def refuse(*a):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    with pytest.warns(RealtimeWarning, match="priority") as caught:
        stats = RealtimeLoop(LoopSettings(1e-3, priority=50), lambda k: None).run(5)
    assert len(caught) == 1
    assert stats.scheduler["policy"] == "SCHED_OTHER" and "priority" in stats.scheduler["refused"][0]


def test_options_are_undone():
    """Catches: gc left frozen or disabled, the scheduler or affinity left changed after the loop."""
    policy, affinity = os.sched_getscheduler(0), os.sched_getaffinity(0)
    for mode in ("freeze", "disable"):
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", RealtimeWarning)
            with Pacer(LoopSettings(1e-3, gc=mode, cpu=0)):
                assert gc.get_freeze_count() > 0 if mode == "freeze" else not gc.isenabled()
        assert gc.get_freeze_count() == 0 and gc.isenabled()
    assert os.sched_getscheduler(0) == policy and os.sched_getaffinity(0) == affinity


class CountingSystem:
    Ts = 1e-3

    def __init__(self):
        self.t = 0.0
        self.advances = 0

    def observe(self):
        return np.array([self.t])

    def advance(self, u):
        self.advances += 1
        self.t += self.Ts

    def signals(self):
        return {"t": self.t}


class SlowOnce:
    def __init__(self):
        self.k = 0

    def step(self, obs):
        self.k += 1
        if self.k == 3:
            busy(2.6e-3)
        return np.zeros(1)


def test_paced_closed_loop_holds_the_command_over_skipped_periods():
    """Catches: skipped periods not advanced (the plant's clock would fall behind the wall clock)."""
    sys_ = CountingSystem()
    with Pacer(LoopSettings(1e-3, priority=0, overrun="skip")) as pacer:
        rec = run_closed_loop(sys_, SlowOnce(), 20, pacer=pacer)
    assert pacer.stats.n_skipped >= 1
    assert sys_.advances == 20  # every period of the plant ran
    assert rec.k == 20 - pacer.stats.n_skipped  # the skipped ones were not recorded
    t = rec.trajectory()["t"]
    assert np.max(np.diff(t)) > 1.5e-3  # the gap shows in the recorded time


def test_realtime_run_of_ch2_mpc(tmp_path):
    """A 2 s real-time run: the loop record is complete, the deadlines loosely kept, and the metric
    close to the offline run's (identical when no period was skipped)."""
    args = ["--set", "run.duration=1.5", "--set", "run.transient=0.5", "--set", "mpc.Ts=0.001", "--quiet"]
    r = CliRunner()
    off = r.invoke(main, ["run", "ch2-mpc", "--out", str(tmp_path / "off"), "--no-plots", *args])
    on = r.invoke(main, ["run", "ch2-mpc", "--realtime", "--out", str(tmp_path / "rt"), "--no-plots", *args])
    assert off.exit_code == 0 and on.exit_code == 0, on.output
    s_off = json.loads((tmp_path / "off" / "summary.json").read_text())
    s_rt = json.loads((tmp_path / "rt" / "summary.json").read_text())
    loop = s_rt["loop"]
    assert set(loop) >= {"wake_latency_us", "exec_us", "period_us", "n_periods", "n_overruns", "overrun_fraction",
                         "max_consecutive_overruns", "scheduler"}  # fmt: skip
    assert loop["n_periods"] + loop["n_skipped_periods"] == 2000
    assert loop["overrun_fraction"] < 0.2 and abs(loop["period_us"]["median"] - 1000.0) < 100.0
    assert s_rt["status"] in ("ok", "deadlines_missed")
    assert s_rt["metric"] < 2.0 * s_off["metric"]
    assert "loop" not in s_off


def test_realtime_refused_for_an_offline_only_experiment(tmp_path):
    out = CliRunner().invoke(main, ["run", "ch3-sim1", "--realtime", "--out", str(tmp_path), "--quiet"])
    assert out.exit_code == 2 and "--realtime" in out.output
