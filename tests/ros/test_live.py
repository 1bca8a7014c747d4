"""The live view: settings refused naming their field, CDR byte for byte what the MCAP export writes,
a push that never blocks and counts what the ring dropped, a port in use refused, and a run watched
by Foxglove's own WebSocket client (``@foxglove/ws-protocol``, decoding with
``@foxglove/rosmsg2-serialization``, as the Foxglove app does) seeing the export's topics and
schemas and, at each stamp, the values that were pushed.

Mutations caught: the live view encoding or mapping a sample otherwise than the export (bytes or
topics differ; the reference decoder reports trailing bytes), a topic or schema renamed (the channel sets
differ), a message stamped with the send time instead of the sample's ``t`` (no pushed sample at that
stamp), a push that waits on a lock the sender holds while it works (in most runs: it must meet a
tick), a ring that does not count what it dropped, a sender stuck on a sample it cannot read, the
passivity margin computed from another reference storage than the first sample's, a second
trajectory's loop topics computed over the first trajectory's periods too (wrong figures, and
one tick that read 3 500 periods at once made a 500 Hz loop overrun).
"""

import json
import resource
import shutil
import socket
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from bilateral.errors import InputError
from bilateral.ros.cdr import msgdef, serialize
from bilateral.ros.live import LiveSettings, LiveView
from bilateral.ros.messages import recorded_signals, sample_signals, topics_of
from bilateral.runtime import LoopSettings, RealtimeLoop
from bilateral.runtime.loop import LoopStats

from .conftest import plain

JS = Path(__file__).resolve().parent / "js"
LIVE_ONLY = ("live/passivity_margin_min", "loop/period_us", "loop/wake_latency_us", "loop/exec_us", "loop/overruns")


def sample_1dof(k: int, dt: float = 0.001) -> tuple[float, dict]:
    """The signals of one period of a 1-DoF run, as the closed loop records them."""
    t = k * dt
    return t, {
        "t": t,
        "x_true": np.array([np.sin(t), np.cos(t), 0.5 * np.sin(t), 0.1 * k]),
        "u": np.array([0.25 * t, -t]),
        "f_h": 0.3 * np.sin(3 * t),
        "f_e": -0.7 * np.sin(t),
        "f_e_meas": -0.7 * np.sin(t) + 1e-3,
        "status": "ok" if k % 2 else "degraded",
        "iterations": k % 5,
        "E_in": 0.01 * t + 0.002 * np.sin(t),
        "V": 0.5 + 0.003 * np.cos(t),
        "step_time_us": 12.5 + k % 3,
    }


def sample_3dof(k: int, dt: float = 0.002) -> tuple[float, dict]:
    t = k * dt
    x = np.array([0.1 * t, np.sin(t), np.cos(t)])
    return t, {
        "t": t,
        "x_l": x,
        "xd_l": 2 * x,
        "x_f": x + 0.01,
        "xd_f": 2 * x - 0.01,
        "f_h": np.array([0.1, 0.2, t]),
        "f_e": np.array([-t, 0.0, 1.0]),
        "K_f": np.diag([100.0 + k, 200.0, 300.0]),
        "zone": "free" if k % 3 else "wall",
        "passivity_margin": 1.0 - 0.01 * t,
    }


def as_record(samples: list[tuple[float, dict]]) -> dict[str, np.ndarray]:
    """The samples as the trajectory arrays ``(T, ...)`` the MCAP export reads."""
    rec = {name: np.array([np.asarray(v[name]) for _, v in samples]) for name in samples[0][1]}
    rec["t"] = np.array([t for t, _ in samples])
    for name, arr in rec.items():
        if arr.dtype.kind == "U":
            rec[name] = arr.astype("U16")
    return rec


# ---------------------------------------------------------------------------------------- settings
@pytest.mark.parametrize(
    "kwargs, field",
    [
        ({"port": -1}, "port"),
        ({"port": 70000}, "port"),
        ({"port": True}, "port"),
        ({"port": 8765.0}, "port"),
        ({"host": ""}, "host"),
        ({"rate_hz": 0.0}, "rate_hz"),
        ({"rate_hz": float("nan")}, "rate_hz"),
        ({"rate_hz": 5000.0}, "rate_hz"),
        ({"buffer": 8}, "buffer"),
        ({"trajectory": "two words"}, "trajectory"),
        ({"trajectory": "/run"}, "trajectory"),
    ],
)
def test_settings_refuse_bad_values_naming_the_field(kwargs, field):
    with pytest.raises(InputError) as exc:
        LiveSettings(**kwargs)
    assert exc.value.field == field


def test_the_option_foxglove_port():
    assert LiveSettings.from_option("foxglove") == LiveSettings()
    s = LiveSettings.from_option("foxglove:9001", host="0.0.0.0")
    assert (s.port, s.host, s.rate_hz) == (9001, "0.0.0.0", 60.0)
    for bad in ("rviz", "foxglove:", "foxglove:http", "foxglove:99999"):
        with pytest.raises(InputError) as exc:
            LiveSettings.from_option(bad)
        assert exc.value.field == "--live", bad


def test_begin_refuses_a_name_that_cannot_prefix_a_topic():
    with pytest.raises(InputError) as exc:
        LiveView().begin("run 2")
    assert exc.value.field == "trajectory"


# ---------------------------------------------------------------------------------------- CDR
@pytest.mark.parametrize("make", [sample_1dof, sample_3dof], ids=["1dof", "3dof"])
def test_the_mcap_export_holds_the_messages_of_the_pushed_samples(tmp_path, make):
    """The export of a recording of the samples, read back raw: the topics and schemas the live
    view advertises and, for each sample, the bytes it sends for that sample (the live view reads
    one period's values, the export the recorded arrays)."""
    pytest.importorskip("mcap")
    from mcap.reader import make_reader

    from bilateral.export.mcap import export_mcap

    samples = [make(k) for k in range(7)]
    np.savez(tmp_path / "run.npz", **as_record(samples))
    path, _ = export_mcap(tmp_path)
    with open(path, "rb") as f:
        written = [(c.topic, s.name, s.data.decode(), m.data) for s, c, m in make_reader(f).iter_messages()]
    ours = []
    for t, values in samples:
        for topic in topics_of(*sample_signals(values)):
            data = serialize(topic.message(t, values))
            ours.append((f"/run/{topic.name}", topic.msg_type, msgdef(topic.msg_type), data))
    assert sorted(written) == sorted(ours)


# ---------------------------------------------------------------------------------------- the ring
def test_a_second_trajectory_on_the_same_loop_record_reads_its_own_periods():
    """Two closed loops paced by one record (the driver's pacer): the second trajectory's
    ``loop/exec_us`` and ``loop/overruns`` cover its periods only."""
    st = LoopStats(0.002)
    live = LiveView(LiveSettings(port=0))
    live.begin("first", st)
    st.exec_us.extend([5000.0] * 3500)
    st.overrun.extend([True] * 3500)
    live.begin("second", st)
    st.exec_us.extend([100.0, 300.0])
    st.overrun.extend([False, False])
    sent: dict[str, list[float]] = {}
    live._send = lambda topic, msg_type, build, ns: sent.__setitem__(topic, list(build().data))
    live._send_loop(live._stream, 0)
    assert sent["/second/loop/exec_us"] == [100.0, 200.0, 300.0]
    assert sent["/second/loop/overruns"] == [0.0, 0.0]


def test_a_view_that_has_not_started_keeps_the_newest_and_counts_the_dropped():
    live = LiveView(LiveSettings(port=0, buffer=1000))
    for k in range(10_000):
        live.push(k * 1e-3, {"q": float(k)})
    s = live.stats()
    assert (s.pushed, s.dropped) == (10_000, 9_000)


def test_push_never_blocks_with_no_client_and_builds_nothing():
    """10 000 pushes with the server running and no client: none takes more than 5 ms, unless the
    OS took the CPU away from the pushing thread meanwhile (an involuntary context switch: on a
    shared machine no code can prevent it). A push that waits for a lock or for the interpreter
    while the sender works is a voluntary switch, and fails."""
    samples = [sample_1dof(k) for k in range(10_000)]
    slow = []
    with LiveView(LiveSettings(port=0, buffer=1024, rate_hz=1000)) as live:  # the sender busy throughout
        for t, values in samples:
            preempted = resource.getrusage(resource.RUSAGE_THREAD).ru_nivcsw
            t0 = time.perf_counter_ns()
            live.push(t, values)
            took = time.perf_counter_ns() - t0
            if took > 5_000_000 and resource.getrusage(resource.RUSAGE_THREAD).ru_nivcsw == preempted:
                slow.append(took / 1e6)
    s = live.stats()
    assert not slow, f"pushes of {slow} ms"
    assert s.pushed == 10_000
    # close drains the last buffer-full at once, so at most the others were dropped
    assert 0 <= s.dropped <= 10_000 - 1024
    assert s.sent == 0 and s.errors == 0 and s.ticks >= 1


def test_a_sample_the_sender_cannot_read_is_counted_and_skipped():
    """A value that is no number where the margin needs one costs that sample only: the sender
    goes on taking the later ones off the ring (a stuck sender would let it overflow)."""
    with LiveView(LiveSettings(port=0, buffer=1024, rate_hz=200)) as live:
        live.push(0.0, {"E_in": 0.0, "V": "not a number"})
        for k in range(1, 2000):
            live.push(k * 1e-3, {"E_in": 0.0, "V": 1.0, "note": None})  # an object: no topic, no error
            if k % 10 == 0:
                time.sleep(0.005)
    s = live.stats()
    assert (s.errors, s.dropped) == (1, 0) and "ValueError" in s.last_error


def test_a_port_in_use_is_refused_at_start():
    with socket.socket() as other:
        other.bind(("127.0.0.1", 0))
        other.listen()
        port = other.getsockname()[1]
        with pytest.raises(InputError) as exc:
            LiveView(LiveSettings(port=port)).start()
    assert exc.value.field == "--live" and exc.value.reason == f"port {port} is in use"
    with LiveView(LiveSettings(port=0)) as first:
        with pytest.raises(InputError, match=f"port {first.port} is in use"):
            LiveView(LiveSettings(port=first.port)).start()


# ---------------------------------------------------------------------------------------- the client
@pytest.fixture(scope="module")
def node_client() -> Path:
    """``tests/ros/js`` with its packages installed (``npm ci`` once, when ``node_modules`` is missing)."""
    if shutil.which("node") is None or shutil.which("npm") is None:
        pytest.skip("node and npm are needed to run Foxglove's reference client")
    if not (JS / "node_modules").is_dir():
        r = subprocess.run(["npm", "ci", "--prefix", str(JS), "--no-audit", "--no-fund"],
                           capture_output=True, text=True, timeout=300)  # fmt: skip
        if r.returncode != 0:
            pytest.skip(f"npm ci --prefix tests/ros/js failed: {r.stderr.strip()[-300:]}")
    return JS / "client.js"


def watch(client: Path, url: str, seconds: float, per_topic: int) -> dict:
    r = subprocess.run(["node", str(client), url, str(seconds), str(per_topic)],
                       capture_output=True, text=True, timeout=seconds + 30)  # fmt: skip
    assert r.returncode == 0, r.stderr
    return json.loads(r.stdout)


def test_foxglove_reference_client_sees_the_export_topics_and_the_pushed_values(node_client):
    pushed: dict[int, dict] = {}
    stop = threading.Event()
    live = LiveView(LiveSettings(port=0, rate_hz=60.0)).start()

    def period(k: int) -> bool:
        t, values = sample_1dof(k)
        pushed[round(t * 1e9)] = values
        live.push(t, values)
        return not stop.is_set()

    loop = RealtimeLoop(LoopSettings.plain(0.001), period)
    live.begin("run", loop)  # before its run: the sender reads the loop's current statistics
    runner = threading.Thread(target=loop.run, args=(60_000,))
    runner.start()
    try:
        seen = watch(node_client, live.url, seconds=20, per_topic=5)
    finally:
        stop.set()
        runner.join()
        live.close()
    # the channels: the export's topics and schemas for these signals, and the live-only ones
    record = as_record([sample_1dof(k) for k in range(2)])
    expected = {f"/run/{topic.name}": topic.msg_type for topic in topics_of(*recorded_signals(record))}
    expected["/run/signals/passivity_margin"] = "std_msgs/msg/Float64MultiArray"
    expected.update({f"/run/{s}": "std_msgs/msg/Float64MultiArray" for s in LIVE_ONLY})
    expected["/live/dropped"] = "std_msgs/msg/Float64MultiArray"
    channels = {c["topic"]: c for c in seen["channels"]}
    assert {t: c["schemaName"] for t, c in channels.items()} == expected
    for c in channels.values():
        assert (c["encoding"], c["schemaEncoding"], c["schema"]) == ("cdr", "ros2msg", msgdef(c["schemaName"]))
    assert "time" in seen["serverInfo"]["capabilities"] and seen["times"] > 0
    # the messages: decoded by the reference decoder, each the pushed sample at its stamp
    by_topic: dict[str, list] = {}
    for m in seen["messages"]:
        assert not m["trailingBytes"], m["topic"]
        by_topic.setdefault(m["topic"], []).append(m)
    assert set(by_topic) == set(expected), "every channel delivered"
    V0 = pushed[min(pushed)]["V"]  # the first sample pushed (the loop may have skipped period 0)
    exported = {f"/run/{topic.name}": topic for topic in topics_of(*recorded_signals(record))}
    for topic, msgs in by_topic.items():
        for m in msgs:
            ns = int(m["timestamp"])
            assert ns in pushed, f"{topic}: no sample pushed at {ns} ns"
            values, msg = pushed[ns], m["message"]
            if topic in exported:  # the message the export writes for this sample
                assert msg == json.loads(json.dumps(plain(exported[topic].message(ns * 1e-9, values)))), topic
            elif topic.endswith("signals/passivity_margin"):
                assert msg["data"] == [values["E_in"] - (values["V"] - V0)]
            elif topic.endswith("live/passivity_margin_min"):
                assert msg["data"][0] <= values["E_in"] - (values["V"] - V0)
            elif topic.endswith("_us"):
                lo, mean, hi = msg["data"]
                assert 0 <= lo <= mean <= hi and msg["layout"]["dim"][0]["label"] == "min,mean,max"
            elif topic.endswith("loop/overruns"):  # counts so far, of this run's record
                assert 0 <= msg["data"][0] <= sum(loop.stats.overrun) and msg["data"][1] <= loop.stats.n_skipped
            else:  # /live/dropped
                assert msg["data"][1] >= len([s for s in pushed if s <= ns])
    js = by_topic["/run/leader/joint_states"][0]
    x = pushed[int(js["timestamp"])]["x_true"]
    assert js["message"]["position"] == [x[0]] and js["message"]["velocity"] == [x[1]]
    assert live.stats().errors == 0, live.stats().last_error


def test_a_second_trajectory_gets_its_own_topics_and_a_new_session(node_client):
    """The second closed loop of a run starts its time again at 0: its samples go to ``/second``
    and the server starts a new session, so that a viewer does not draw them before the first's."""
    switch, stop = threading.Event(), threading.Event()
    live = LiveView(LiveSettings(port=0)).start()
    live.begin("first")

    def pusher() -> None:
        k, name = 0, "first"
        while not stop.is_set():
            if name == "first" and switch.is_set():
                k, name = 0, "second"
                live.begin(name)
            live.push(*sample_1dof(k))
            k += 1
            time.sleep(0.001)

    thread = threading.Thread(target=pusher)
    thread.start()
    client = subprocess.Popen(
        ["node", str(node_client), live.url, "20", "3", "/second/leader/joint_states"],
        stdout=subprocess.PIPE,
        text=True,
    )
    try:
        time.sleep(1.5)
        switch.set()
        out, _ = client.communicate(timeout=30)
    finally:
        stop.set()
        thread.join()
        live.close()
    assert client.returncode == 0
    seen = json.loads(out)
    assert len(seen["sessions"]) >= 2
    stamps = {}
    for m in seen["messages"]:
        stamps.setdefault(m["topic"].split("/")[1], []).append(int(m["timestamp"]))
    assert {"first", "second"} <= set(stamps)
    assert min(stamps["second"]) < max(stamps["first"]), "the second trajectory's time starts again"
