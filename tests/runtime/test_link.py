"""The link between the sites: settings refused where they would expose a robot, messages of
another session or without credentials never reach a device, counts that add up."""

import socket
import time

import numpy as np
import pytest

from bilateral.errors import InputError
from bilateral.runtime.link import LinkSettings, ZenohLink
from bilateral.runtime.wire import Kind, encode, session_token

zenoh = pytest.importorskip("zenoh")


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.parametrize(
    "kwargs, field, reason",
    [
        ({"listen": ("tcp/127.0.0.1",)}, "--listen", "malformed endpoint"),
        ({"connect": ("http://x:1",)}, "--connect", "malformed endpoint"),
        ({"listen": ("tcp/127.0.0.1:70000",)}, "--listen", "malformed endpoint"),
        ({"listen": ("tcp/0.0.0.0:7447",)}, "--listen", "beyond localhost"),
        ({"connect": ("tcp/192.168.1.20:7447",)}, "--connect", "beyond localhost"),
        ({"listen": ("tls/127.0.0.1:7447",)}, "--listen", "tls endpoint needs"),
        ({"tls_root_ca": "/nonexistent/ca.pem"}, "--tls-root-ca", "all three"),
        ({"user": "alice"}, "--user", "both the user and the password"),
        ({"user": "a", "password": "b", "credentials_file": "/nonexistent"}, "--credentials", "no such file"),
        ({"session": ""}, "--session", "empty"),
        ({"peer_timeout_s": 0.0}, "peer_timeout_s", "must be"),
    ],
)
def test_settings_refused(kwargs, field, reason):
    with pytest.raises(InputError, match=reason) as e:
        LinkSettings(**kwargs)
    assert e.value.field == field


def test_beyond_localhost_allowed_with_authentication_or_on_purpose():
    LinkSettings(listen=("tcp/0.0.0.0:7447",), user="a", password="b")
    LinkSettings(connect=("tcp/10.0.0.2:7447",), insecure=True)


def pair(port, session="s1", **kw):
    f = ZenohLink(LinkSettings(listen=(f"tcp/127.0.0.1:{port}",), session=session, **kw.get("f", {})), "follower", 1e-3)
    lead = ZenohLink(
        LinkSettings(connect=(f"tcp/127.0.0.1:{port}",), session=session, **kw.get("l", {})), "leader", 1e-3
    )
    return f, lead


def drain(link, seconds=0.5):
    end = time.monotonic() + seconds
    got = []
    while time.monotonic() < end:
        p = link.receive(0.0)
        if p is not None:
            got.append(p)
        time.sleep(0.005)
    return got


def test_messages_pass_and_counts_add_up():
    f, lead = pair(free_port())
    try:
        time.sleep(0.3)
        for i in range(20):
            lead.send(i * 1e-3, {"x": np.array([i, 0.0, 0.0])})
            time.sleep(0.002)
        got = drain(f)
        assert got and got[-1].payload["x"][0] == 19.0
        r = f.stats.received(peer_sent=lead.stats.n_sent)
        assert r["n_received"] == 20 and r["n_lost"] == 0 and r["n_refused"] == 0
        assert r["latency_us"]["p50"] is not None and r["latency_us"]["p50"] < 50_000
    finally:
        f.close()
        lead.close()


def test_another_session_is_refused_and_counted_and_never_delivered():
    """Catches: the token check dropped (the rogue's force command would reach the device)."""
    port = free_port()  # here the leader site listens, and both the follower and the rogue connect to it
    lead = ZenohLink(LinkSettings(listen=(f"tcp/127.0.0.1:{port}",), session="s1"), "leader", 1e-3)
    f = ZenohLink(LinkSettings(connect=(f"tcp/127.0.0.1:{port}",), session="s1"), "follower", 1e-3)
    rogue = ZenohLink(LinkSettings(connect=(f"tcp/127.0.0.1:{port}",), session="other"), "follower", 1e-3)
    try:
        time.sleep(0.3)
        for _ in range(10):
            rogue.send(0.0, {"u_l": np.array([99.0])}, Kind.COMMAND)
        rogue.send(0.0, {}, Kind.STOP)
        time.sleep(0.1)
        got = drain(lead)
        assert got == [] and lead.stats.n_refused == 11 and not lead.stopped
        # a raw publisher that writes garbage is counted as malformed
        pub = rogue.session.declare_publisher("bilateral/teleop/follower")
        pub.put(b"garbage")
        pub.put(encode(Kind.COMMAND, session_token("s1"), 0, 0, 0.0, {"u_l": np.array([1.0])})[:-3])
        drain(lead, 0.3)
        assert lead.stats.n_malformed == 2 and lead.stats.n_received == 0
        f.send(0.0, {"u_l": np.array([0.5])}, Kind.COMMAND)  # the paired follower still gets through
        got = drain(lead, 0.3)
        assert [p.payload["u_l"][0] for p in got] == [0.5]
    finally:
        for x in (f, lead, rogue):
            x.close()


def test_a_peer_without_the_credentials_never_gets_through(tmp_path):
    """User/password authentication: the listening site knows one user; a peer with the wrong
    password is not admitted, so nothing it publishes arrives (and no force reaches the robot)."""
    creds = tmp_path / "users.txt"
    creds.write_text("leader:s3cret\n")
    port = free_port()
    f = ZenohLink(LinkSettings(listen=(f"tcp/127.0.0.1:{port}",), session="s", user="follower", password="x",
                               credentials_file=str(creds)), "follower", 1e-3)  # fmt: skip
    good = ZenohLink(LinkSettings(connect=(f"tcp/127.0.0.1:{port}",), session="s", user="leader",
                                  password="s3cret"), "leader", 1e-3)  # fmt: skip
    bad = ZenohLink(LinkSettings(connect=(f"tcp/127.0.0.1:{port}",), session="s", user="leader",
                                 password="guess"), "leader", 1e-3)  # fmt: skip
    try:
        time.sleep(0.5)
        bad.send(0.0, {"x": np.array([-1.0])})
        time.sleep(0.1)
        good.send(0.0, {"x": np.array([1.0])})
        got = drain(f)
        assert [p.payload["x"][0] for p in got] == [1.0]
        assert f.stats.n_received == 1
    finally:
        for x in (f, good, bad):
            x.close()


def test_silent_peer_times_out():
    f = ZenohLink(LinkSettings(listen=(f"tcp/127.0.0.1:{free_port()}",), session="s"), "follower", 1e-3)
    try:
        with pytest.raises(InputError, match="no message from the leader site"):
            f.wait_for_peer(0.3)
        assert f.silent_for() == float("inf")
    finally:
        f.close()


def make_certs(tmp_path):
    """A CA with two site certificates, and a rogue certificate from another CA (openssl)."""
    import shutil
    import subprocess

    if shutil.which("openssl") is None:
        pytest.skip("openssl not available")

    def run(*args):
        subprocess.run(["openssl", *args], check=True, capture_output=True, cwd=tmp_path)

    ext = tmp_path / "ext.cnf"
    ext.write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    for ca in ("ca", "rogue_ca"):
        run("req", "-x509", *ec, "-keyout", f"{ca}.key", "-out", f"{ca}.pem", "-days", "1", "-subj", f"/CN={ca}")
    for name, ca in (("leader", "ca"), ("follower", "ca"), ("rogue", "rogue_ca")):
        run("req", *ec, "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", "/CN=localhost")
        run("x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key", "-CAcreateserial",
            "-out", f"{name}.pem", "-days", "1", "-extfile", "ext.cnf")  # fmt: skip

    def tls(name, ca="ca"):
        return {"tls_root_ca": str(tmp_path / f"{ca}.pem"), "tls_certificate": str(tmp_path / f"{name}.pem"),
                "tls_private_key": str(tmp_path / f"{name}.key")}  # fmt: skip

    return tls


def test_tls_with_client_certificates_admits_only_the_paired_sites(tmp_path):
    """Mutual TLS: a peer whose certificate another CA signed (same session id) gets nothing through,
    a plain-TCP peer cannot even connect to the tls endpoint; the paired site's messages arrive."""
    tls = make_certs(tmp_path)
    port = free_port()
    ep = f"tls/127.0.0.1:{port}"
    f = ZenohLink(LinkSettings(listen=(ep,), session="s", **tls("follower")), "follower", 1e-3)
    good = ZenohLink(LinkSettings(connect=(ep,), session="s", **tls("leader")), "leader", 1e-3)
    rogue = ZenohLink(LinkSettings(connect=(ep,), session="s", **tls("rogue", "rogue_ca")), "leader", 1e-3)
    plain = ZenohLink(LinkSettings(connect=(f"tcp/127.0.0.1:{port}",), session="s"), "leader", 1e-3)
    try:
        time.sleep(1.0)
        rogue.send(0.0, {"x": np.array([-1.0])})
        plain.send(0.0, {"x": np.array([-2.0])})
        time.sleep(0.1)
        good.send(0.0, {"x": np.array([1.0])})
        got = drain(f)
        assert [p.payload["x"][0] for p in got] == [1.0] and f.stats.n_received == 1
    finally:
        for x in (f, good, rogue, plain):
            x.close()
