"""``bilateral run --realtime --ros``: the run's signals on ROS 2 keys while it runs, through a
Zenoh router (here a Zenoh session on localhost standing in for rmw_zenohd); no router: the run
goes on; a bad namespace: exit 2 naming ``--ros-namespace``.

Mutations caught: the bridge not handed to the closed loop, the decimation dropped (one sample
per period instead of per tick) or inverted (nothing published), a blocking start without a
router, a namespace left unchecked, the bridge's counts missing from ``summary.json`` (or
counted before the bridge sent what it held).
"""

import json
import socket
import threading
import time

import numpy as np
import pytest
from click.testing import CliRunner

from bilateral.cli import main

zenoh = pytest.importorskip("zenoh")


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def run(tmp_path, *args):
    out = tmp_path / "r"
    r = CliRunner().invoke(main, ["run", "ch2-mpc", "--realtime", "--priority", "0", "--no-plots", "--quiet",
                                  "--out", str(out), "--set", "run.duration=1.0", *args])  # fmt: skip
    return r, out


def test_the_run_is_published_at_the_set_rate_through_a_router(tmp_path):
    port = free_port()
    conf = zenoh.Config()
    conf.insert_json5("mode", '"router"')
    conf.insert_json5("listen/endpoints", f'["tcp/127.0.0.1:{port}"]')
    conf.insert_json5("scouting/multicast/enabled", "false")
    got: dict[str, int] = {}
    lock = threading.Lock()

    def on_sample(sample):
        with lock:
            key = str(sample.key_expr)
            got[key] = got.get(key, 0) + 1

    router = zenoh.open(conf)
    sub = router.declare_subscriber("7/**", on_sample)
    try:
        r, out = run(
            tmp_path, "--ros", "--ros-router", f"tcp/127.0.0.1:{port}", "--ros-domain", "7", "--ros-rate", "50"
        )
        time.sleep(0.5)
    finally:
        sub.undeclare()
        router.close()
    assert r.exit_code == 0, r.output
    joint = [k for k in got if "leader/joint_states" in k and "sensor_msgs::msg::dds_::JointState_" in k]
    assert joint, sorted(got)
    n = got[joint[0]]
    duration = float(np.load(out / "run.npz")["t"][-1])
    assert 0.5 * 50 * duration <= n <= 50 * duration + 5, (n, duration)  # decimated to 50 Hz, not 500
    ros = json.loads((out / "summary.json").read_text())["watchers"]["ros"]
    assert ros["n_pushed"] == ros["n_published"] == n and ros["n_ring_dropped"] == ros["n_pending_dropped"] == 0


def test_without_a_router_the_run_goes_on(tmp_path):
    t0 = time.monotonic()
    r, out = run(tmp_path, "--ros", "--ros-router", f"tcp/127.0.0.1:{free_port()}")
    assert r.exit_code == 0, r.output
    assert (out / "run.npz").is_file() and time.monotonic() - t0 < 60
    ros = json.loads((out / "summary.json").read_text())["watchers"]["ros"]
    assert ros["n_published"] == 0 and ros["n_offline_dropped"] == ros["n_pushed"] > 0  # dropped, and counted


def test_a_bad_namespace_is_refused_naming_it(tmp_path):
    r, _ = run(tmp_path, "--ros", "--ros-namespace", "no slash")
    assert r.exit_code == 2 and "--ros-namespace" in r.output
