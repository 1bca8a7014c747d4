"""The ROS 2 tap of a run (``--ros``): the topic map and the bridge built off the loop's thread,
in the loop's idle time, and no sample of a tick lost while they are built.

Mutations caught: a tap that builds the topic map or the bridge in the loop's ``push`` (the first
period of a 500 Hz loop then overran by 1.5-2 ms), a tap that drops the ticks pushed before its
bridge exists (a run's first messages missing), a build error swallowed instead of raised in the
loop.
"""

from __future__ import annotations

import threading
import warnings

import numpy as np
import pytest

from bilateral.errors import InputError
from bilateral.ros import RosSettings, RosWarning
from bilateral.ros import tap as tap_module
from bilateral.ros.tap import RosTap

from .conftest import free_port, wait_until

pytest.importorskip("zenoh", reason="eclipse-zenoh (the 'ros' extra) is not installed")


def _values(t: float) -> dict[str, object]:
    return {"t": t, "x_true": np.array([t, 0.0, 0.0, 0.0]), "u": np.zeros(2), "f_h": 0.0, "f_e": 0.0}


def _offline() -> RosSettings:
    return RosSettings(router=f"tcp/127.0.0.1:{free_port()}", rate_hz=100.0)  # nobody listens there


def test_built_by_another_thread_and_every_tick_handed_over(monkeypatch):
    """The loop's thread never builds the topic map; the ticks pushed while the builder works
    reach the bridge in order, with the later ones (100 ticks of a 1 s run at 1 kHz)."""
    builders: list[str] = []
    real = tap_module.TopicMap.from_signals

    def spy(*args, **kwargs):
        builders.append(threading.current_thread().name)
        return real(*args, **kwargs)

    monkeypatch.setattr(tap_module.TopicMap, "from_signals", spy)
    tap = RosTap(_offline())
    tap.begin("run", None)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RosWarning)
        tap.push(0.0, _values(0.0))
        assert tap.bridge is None  # the first push returns before anything is built
        assert wait_until(lambda: tap.bridge is not None, timeout=10.0)
        for k in range(1, 1000):
            tap.push(k * 1e-3, _values(k * 1e-3))
        tap.close()
    assert builders == ["bilateral-ros-build"]
    stats = tap.stats()
    assert stats["n_pushed"] == 100 and stats["n_pending_dropped"] == 0


def test_ticks_before_the_bridge_exists_are_kept(monkeypatch):
    """While the builder waits (held here by an event), the tap keeps each tick's sample and the
    bridge gets all of them at the first push after it exists; beyond ``PENDING_MAX`` they are
    counted, not kept."""
    gate = threading.Event()
    real = tap_module.TopicMap.from_signals

    def held(*args, **kwargs):
        gate.wait(10.0)
        return real(*args, **kwargs)

    monkeypatch.setattr(tap_module.TopicMap, "from_signals", held)
    monkeypatch.setattr(tap_module, "PENDING_MAX", 30)
    tap = RosTap(_offline())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RosWarning)
        for k in range(400):  # 40 ticks at 100 Hz, 30 kept
            tap.push(k * 1e-3, _values(k * 1e-3))
        assert tap.bridge is None
        gate.set()
        assert wait_until(lambda: tap.bridge is not None, timeout=10.0)
        tap.push(0.4, _values(0.4))
        assert tap.bridge.stats().n_pushed == 31
        tap.close()
    assert tap.stats()["n_pending_dropped"] == 10


def test_a_build_error_reaches_the_loop(monkeypatch):
    """A sample the topic map refuses is raised in the loop at its next tick, not lost in the
    builder's thread."""

    def refuse(*args, **kwargs):
        raise InputError("signals", "refused here")

    monkeypatch.setattr(tap_module.TopicMap, "from_signals", refuse)
    tap = RosTap(_offline())
    tap.push(0.0, _values(0.0))
    assert wait_until(lambda: tap._builder is not None and not tap._builder.is_alive(), timeout=10.0)
    with pytest.raises(InputError, match="refused here"):
        tap.push(0.02, _values(0.02))
    tap.close()
