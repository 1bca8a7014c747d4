"""The link between the sites: settings refused where they would expose a robot, certificates
checked before the link opens, the pairing handshake, messages of another session, secret or
without credentials never reach a device, refusals named by their cause, counts that add up."""

import dataclasses
import itertools
import shutil
import socket
import subprocess
import time

import numpy as np
import pytest

from bilateral.errors import InputError
from bilateral.runtime.link import (
    HELD_MESSAGES,
    Endpoint,
    LinkRefused,
    LinkSettings,
    LinkWarning,
    PeerTimeout,
    ZenohLink,
    check_certificates,
)
from bilateral.runtime.probe import handshake_refusal
from bilateral.runtime.wire import Kind, generate_secret, parse_header

SECRET = "a secret of 32 bytes, for tests."


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# ---------------------------------------------------------------------- settings
@pytest.fixture
def pem(tmp_path):
    for name in ("ca.pem", "c.pem", "c.key"):
        (tmp_path / name).write_text("-----BEGIN CERTIFICATE-----\n")
    return {"tls_root_ca": str(tmp_path / "ca.pem"), "tls_certificate": str(tmp_path / "c.pem"),
            "tls_private_key": str(tmp_path / "c.key")}  # fmt: skip


@pytest.mark.parametrize(
    "kwargs, field, reason",
    [
        ({"listen": ("tcp/127.0.0.1",)}, "--listen", "malformed endpoint"),
        ({"connect": ("http://x:1",)}, "--connect", "malformed endpoint"),
        ({"listen": ("tcp/127.0.0.1:70000",)}, "--listen", "malformed endpoint"),
        ({"listen": ("tcp/0.0.0.0:7447",)}, "--listen", "beyond localhost"),
        ({"connect": ("tcp/192.168.1.20:7447",)}, "--connect", "beyond localhost"),
        ({"connect": ("tcp/192.168.1.20:7447",), "user": "a", "password": "b"}, "--connect", "beyond localhost"),
        ({"listen": ("tls/127.0.0.1:7447",)}, "--listen", "tls endpoint needs"),
        ({"listen": ("quic/127.0.0.1:7447",)}, "--listen", "quic endpoint needs"),
        ({"tls_root_ca": "/nonexistent/ca.pem"}, "--tls-root-ca", "all three"),
        ({"user": "alice"}, "--user", "both the user and the password"),
        ({"user": "a", "password": "b", "credentials_file": "/nonexistent"}, "--credentials", "no such file"),
        ({"listen": ("tcp/127.0.0.1:7447",), "user": "a", "password": "b"}, "--user", "in clear"),
        ({"session": ""}, "--session", "empty"),
        ({"secret": "short"}, "--secret", "fewer than 16"),
        ({"peer_timeout_s": 0.0}, "peer_timeout_s", "must be"),
    ],
)
def test_settings_refused(kwargs, field, reason):
    with pytest.raises(InputError, match=reason) as e:
        LinkSettings(**kwargs)
    assert e.value.field == field


def test_tcp_beyond_localhost_is_refused_even_with_certificates(pem):
    """Catches: TLS files taken as enough while the endpoint itself is plain tcp (nothing encrypted)."""
    with pytest.raises(InputError, match="beyond localhost"):
        LinkSettings(connect=("tcp/10.0.0.2:7447",), secret=SECRET, **pem)


def test_beyond_localhost_needs_tls_and_a_secret(pem):
    with pytest.raises(LinkRefused, match="pre-shared secret") as e:
        LinkSettings(connect=("tls/10.0.0.2:7447",), **pem)
    assert e.value.cause == "authentication" and e.value.field == "--secret"
    LinkSettings(connect=("tls/10.0.0.2:7447",), secret=SECRET, user="a", password="b", **pem)
    LinkSettings(connect=("tcp/10.0.0.2:7447",), secret=SECRET, insecure_plaintext=True)
    LinkSettings(connect=("tcp/10.0.0.2:7447",), secret=SECRET, insecure=True)  # the older name


def test_missing_tls_file_is_a_certificate_refusal(pem, tmp_path):
    with pytest.raises(LinkRefused, match="no such file") as e:
        LinkSettings(**dict(pem, tls_certificate=str(tmp_path / "none.pem")))
    assert e.value.cause == "certificate" and e.value.field == "--tls-cert"


def test_secret_and_password_never_printed():
    s = LinkSettings(secret=SECRET, user="u", password="hunter2-hunter2", insecure_plaintext=True)
    assert SECRET not in repr(s) and "hunter2" not in repr(s)
    assert len(generate_secret()) == 64 and generate_secret() != generate_secret()


def test_exposures_name_what_is_exposed():
    assert LinkSettings(secret=SECRET).exposures() == []
    assert "no secret" in LinkSettings().exposures()[0]
    e = LinkSettings(connect=("tcp/10.0.0.2:7447",), secret=SECRET, user="u", password="p", insecure_plaintext=True)
    assert len(e.exposures()) == 2 and all("insecure_plaintext" in x for x in e.exposures())


# ---------------------------------------------------------------------- the handshake, without a transport
CLOCK = itertools.count(10**12, 10**9)  # a monotonic clock [ns] that moves on by 1 s at each reading


def exchange(a, b, rounds=4):
    """Deliver each end's due HELLO to the other, ``rounds`` times."""
    for _ in range(rounds):
        for x, y in ((a, b), (b, a)):
            h = x.hello(next(CLOCK))
            if h is not None:
                y.open(h, 0)


def test_endpoints_pair_and_only_a_verified_data_message_confirms():
    lead, fol = Endpoint(SECRET.encode(), "s", "leader"), Endpoint(SECRET.encode(), "s", "follower")
    assert lead.seal(Kind.STATE, 0.0, {}, 0) is None  # nothing is sent before the pairing
    exchange(lead, fol)
    assert lead.paired and fol.paired and lead.peer_nonce == fol.nonce and fol.peer_nonce == lead.nonce
    assert not lead.confirmed and lead.hello(next(CLOCK)) is not None  # the HELLOs go on ...
    seq, data = fol.seal(Kind.COMMAND, 0.5, {"u": np.array([1.0])}, 1)
    [(m, at)] = lead.open(data, 7)
    assert seq == 0 and m.seq == 0 and m.payload["u"][0] == 1.0 and at == 7
    assert lead.confirmed and lead.hello(next(CLOCK)) is None  # ... until the peer proved it is paired
    assert sum(lead.refused.values()) == sum(fol.refused.values()) == 0


def test_another_secret_or_session_never_pairs():
    for other, cause in ((Endpoint(b"another secret, 32 bytes long...", "s", "follower"), "tag"),
                         (Endpoint(SECRET.encode(), "t", "follower"), "session")):  # fmt: skip
        lead = Endpoint(SECRET.encode(), "s", "leader")
        exchange(lead, other)
        assert not lead.paired and lead.refused[cause] > 0


def test_messages_before_the_pairing_wait_and_are_checked_after():
    lead, fol = Endpoint(SECRET.encode(), "s", "leader"), Endpoint(SECRET.encode(), "s", "follower")
    fol.open(lead.hello(next(CLOCK)), 0)  # the follower has seen the leader's nonce
    lead.open(fol.hello(next(CLOCK)), 0)  # the leader pairs (the follower's HELLO echoes its nonce)
    assert lead.paired and not fol.paired
    sent = [lead.seal(Kind.STATE, 0.0, {"k": np.array(float(i))}, 0)[1] for i in range(HELD_MESSAGES + 3)]
    for data in sent:
        assert fol.open(data, 0) == []  # held, not yet checkable
    got = fol.open(lead.hello(next(CLOCK)), 0)  # the leader's next HELLO echoes the follower's nonce
    assert fol.paired and [m.payload["k"] for m, _ in got] == list(range(3, HELD_MESSAGES + 3))


def test_a_hello_recorded_earlier_cannot_pair_and_cannot_prevent_the_pairing():
    """Catches: pairing on any valid HELLO (without the echo of this end's fresh nonce): an
    earlier run's HELLO, replayed, would set keys that the real peer does not have."""
    old_leader = Endpoint(SECRET.encode(), "s", "leader")
    fol = Endpoint(SECRET.encode(), "s", "follower")
    recorded = old_leader.hello(next(CLOCK))
    old_follower = Endpoint(SECRET.encode(), "s", "follower")
    exchange(old_leader, old_follower)
    recorded_echoing = old_leader.hello(next(CLOCK))
    assert recorded_echoing is not None and old_leader.paired
    for h in (recorded, recorded_echoing):
        fol.open(h, 0)
    assert not fol.paired
    lead = Endpoint(SECRET.encode(), "s", "leader")
    exchange(lead, fol)
    fol.open(recorded_echoing, 0)
    assert fol.paired and fol.peer_nonce == lead.nonce and fol.refused["replay"] == 1


# ---------------------------------------------------------------------- over Zenoh on localhost
def pump(*links, until=lambda: True, seconds=5.0):
    end = time.monotonic() + seconds
    while time.monotonic() < end and not until():
        for x in links:
            x.poll()
        time.sleep(0.001)


def pair(port, session="s1", secret=SECRET, **kw):
    f = ZenohLink(LinkSettings(listen=(f"tcp/127.0.0.1:{port}",), session=session, secret=secret, **kw.get("f", {})),
                  "follower", 1e-3)  # fmt: skip
    lead = ZenohLink(LinkSettings(connect=(f"tcp/127.0.0.1:{port}",), session=session, secret=secret,
                                  **kw.get("l", {})), "leader", 1e-3)  # fmt: skip
    pump(f, lead, until=lambda: f.paired and lead.paired)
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
        assert f.paired and lead.paired
        for i in range(20):
            lead.send(i * 1e-3, {"x": np.array([i, 0.0, 0.0])})
            time.sleep(0.002)
        got = drain(f)
        assert got and got[-1].payload["x"][0] == 19.0
        r = f.stats.received(peer_sent=lead.stats.n_sent)
        assert r["n_received"] == 20 and r["n_lost"] == 0 and r["n_refused"] == 0
        assert r["n_refused_by_cause"] == dict.fromkeys(("tag", "session", "replay", "malformed", "size"), 0)
        assert r["latency_us"]["p50"] is not None and r["latency_us"]["p50"] < 50_000
    finally:
        f.close()
        lead.close()


def test_a_backlog_costs_one_decode_and_its_overtaken_messages_cannot_be_replayed(monkeypatch):
    """A hundred states that arrive together (a loop that was busy, a start-up) are each authenticated
    and counted, but only the newest is decoded: a loop that took them all would spend milliseconds
    in one period (80 us per chapter-4 state here). The overtaken ones are entered in the window,
    oldest first, so none is refused (more than the 64 of the reorder window lie below the newest)
    and a replay of one is. Mutations caught: every arrival decoded; the overtaken ones not entered
    in the window (the replayed copy would be taken as new); the newest entered first (the oldest
    36 then refused as replays, what a loaded machine showed)."""
    import bilateral.runtime.endpoint as ep

    f, lead = pair(free_port())
    try:
        drain(f, 0.2)
        raw: list[bytes] = []
        pub = lead._pub

        class Recording:  # the data messages sent (a HELLO may be sent between them: not kept)
            def put(self, data):
                head = parse_header(bytes(data), session=f.endpoint.session, sender="leader")
                if head.kind == Kind.STATE:
                    raw.append(bytes(data))
                pub.put(data)

            def undeclare(self):
                pub.undeclare()

        lead._pub = Recording()
        for i in range(100):
            lead.send(i * 1e-3, {"x": np.array([float(i)])})
        pump(f, until=lambda: len(f._pending) >= 100, seconds=3.0)
        assert len(f._pending) == 100 and len(raw) == 100
        calls = []
        real = ep.decode_body
        monkeypatch.setattr(ep, "decode_body", lambda kind, body: calls.append(kind) or real(kind, body))
        before = f.stats.n_received
        p = f.receive(0.0)
        assert p is not None and p.payload["x"][0] == 99.0
        assert len(calls) == 1 and f.stats.n_received - before == 100
        assert f.stats.n_refused_total == 0
        assert f.endpoint.open(raw[90], time.time_ns(), lazy=True) == []  # an overtaken one, again (in the window)
        assert f.endpoint.refused["replay"] == 1
    finally:
        f.close()
        lead.close()


def test_states_sent_before_the_run_began_are_used_but_not_counted():
    """A backlog of states sent while this site was starting up (the peer waiting for it) arrives
    after :meth:`begin`: the newest is still this site's first state, but the backlog's latencies
    are this site's start-up, not the link's, and are left out of the run's counts (``n_late``, the
    latency percentiles, ``n_received``). Mutation caught: counting them (five late arrivals of a
    second each, in a run that had none)."""
    f, lead = pair(free_port())
    try:
        drain(f, 0.2)
        f.begin()
        past = time.time_ns() - 1_000_000_000  # sent a second before the run began
        for i in range(5):
            sealed = lead.endpoint.seal(Kind.STATE, i * 1e-3, {"x": np.array([float(i)])}, past + i)
            assert sealed is not None
            lead._pub.put(sealed[1])
        got = drain(f, 0.5)
        assert got and got[-1].payload["x"][0] == 4.0
        assert f.stats.n_received == 0 and f.stats.n_late == 0 and not f.stats.latency_us
        lead.send(1.0, {"x": np.array([9.0])})
        got = drain(f, 0.5)
        assert got and got[-1].payload["x"][0] == 9.0
        assert f.stats.n_received == 1 and f.stats.n_late == 0
    finally:
        f.close()
        lead.close()


def test_another_session_never_pairs_and_is_counted():
    """Catches: the session check dropped (a site of another session would pair and command)."""
    port = free_port()  # here the leader site listens, and both the follower and the rogue connect to it
    lead = ZenohLink(LinkSettings(listen=(f"tcp/127.0.0.1:{port}",), session="s1", secret=SECRET), "leader", 1e-3)
    f = ZenohLink(LinkSettings(connect=(f"tcp/127.0.0.1:{port}",), session="s1", secret=SECRET), "follower", 1e-3)
    rogue = ZenohLink(LinkSettings(connect=(f"tcp/127.0.0.1:{port}",), session="other", secret=SECRET),
                      "follower", 1e-3)  # fmt: skip
    try:
        pump(lead, f, rogue, until=lambda: lead.paired and f.paired, seconds=5.0)
        assert [rogue.send(0.0, {"u_l": np.array([99.0])}, Kind.COMMAND) for _ in range(3)] == [-1] * 3
        assert rogue.send(0.0, {}, Kind.STOP) == -1 and not rogue.paired
        f.send(0.0, {"u_l": np.array([0.5])}, Kind.COMMAND)
        got = drain(lead, 0.3)
        assert [p.payload["u_l"][0] for p in got] == [0.5] and not lead.stopped
        assert lead.stats.n_refused["session"] > 0 and lead.stats.n_refused_total == lead.stats.n_refused["session"]
        assert lead.endpoint.peer_nonce == f.endpoint.nonce
    finally:
        for x in (f, lead, rogue):
            x.close()


@pytest.mark.parametrize(
    "leader, cause, text",
    [({"secret": "another secret of 32 bytes......"}, "authentication", "tag did not verify"),
     ({"session": "other"}, "session", "another session")],
)  # fmt: skip
def test_waiting_for_a_peer_names_why_nothing_arrived(leader, cause, text):
    port = free_port()
    f = ZenohLink(LinkSettings(listen=(f"tcp/127.0.0.1:{port}",), session="s", secret=SECRET), "follower", 1e-3)
    lead = ZenohLink(LinkSettings(**{"connect": (f"tcp/127.0.0.1:{port}",), "session": "s", "secret": SECRET,
                                     **leader}), "leader", 1e-3)  # fmt: skip
    try:
        end = time.monotonic() + 0.6
        while time.monotonic() < end:
            lead.send(0.0, {"x": np.ones(1)})
            f.poll()
            time.sleep(0.002)
        with pytest.raises(LinkRefused, match=text) as e:
            f.wait_for_peer(0.1)
        assert e.value.cause == cause and "no message from the leader site" in str(e.value)
    finally:
        f.close()
        lead.close()


def test_silent_peer_times_out():
    with pytest.warns(LinkWarning, match="no secret"):
        f = ZenohLink(LinkSettings(listen=(f"tcp/127.0.0.1:{free_port()}",), session="s"), "follower", 1e-3)
    try:
        with pytest.raises(PeerTimeout, match="no message from the leader site") as e:
            f.wait_for_peer(0.3)
        assert e.value.cause == "peer_absent" and isinstance(e.value, InputError)
        assert f.silent_for() == float("inf")
    finally:
        f.close()


def test_a_peer_without_the_credentials_never_gets_through(tmp_path):
    """User/password authentication (here in clear, said on purpose, which warns): the listening
    site knows one user; a peer with the wrong password is not admitted, so nothing it publishes
    arrives (and no force reaches the robot)."""
    creds = tmp_path / "users.txt"
    creds.write_text("leader:s3cret\n")
    port = free_port()
    common = {"session": "s", "secret": SECRET, "insecure_plaintext": True}
    with pytest.warns(LinkWarning, match="user/password over tcp/127.0.0.1"):
        f = ZenohLink(LinkSettings(listen=(f"tcp/127.0.0.1:{port}",), user="follower", password="x",
                                   credentials_file=str(creds), **common), "follower", 1e-3)  # fmt: skip
    with pytest.warns(LinkWarning):
        good = ZenohLink(LinkSettings(connect=(f"tcp/127.0.0.1:{port}",), user="leader", password="s3cret",
                                      **common), "leader", 1e-3)  # fmt: skip
        bad = ZenohLink(LinkSettings(connect=(f"tcp/127.0.0.1:{port}",), user="leader", password="guess",
                                     **common), "leader", 1e-3)  # fmt: skip
    try:
        pump(f, good, bad, until=lambda: f.paired and good.paired)
        assert not bad.paired
        bad.send(0.0, {"x": np.array([-1.0])})
        good.send(0.0, {"x": np.array([1.0])})
        got = drain(f)
        assert [p.payload["x"][0] for p in got] == [1.0]
        assert f.stats.n_received == 1
    finally:
        for x in (f, good, bad):
            x.close()


# ---------------------------------------------------------------------- TLS
def make_certs(tmp_path):
    """A CA with site certificates as docs/wire.md makes them (openssl), one without an IP SAN,
    and a rogue certificate from another CA."""
    if shutil.which("openssl") is None:
        pytest.skip("openssl not available")

    def run(*args):
        subprocess.run(["openssl", *args], check=True, capture_output=True, cwd=tmp_path)

    ec = ["-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes"]
    for ca in ("ca", "rogue_ca"):
        run("req", "-x509", *ec, "-keyout", f"{ca}.key", "-out", f"{ca}.pem", "-days", "1", "-subj", f"/CN={ca}",
            "-addext", "basicConstraints=critical,CA:TRUE", "-addext", "keyUsage=critical,keyCertSign,cRLSign")  # fmt: skip
    usage = "basicConstraints=critical,CA:FALSE\nkeyUsage=critical,digitalSignature\nextendedKeyUsage=serverAuth,clientAuth\n"
    for name, ca, san in (("leader", "ca", "IP:127.0.0.1"), ("follower", "ca", "IP:127.0.0.1"),
                          ("nosan", "ca", "DNS:example.org"), ("rogue", "rogue_ca", "IP:127.0.0.1")):  # fmt: skip
        (tmp_path / f"{name}.ext").write_text(f"subjectAltName={san}\n{usage}")
        run("req", *ec, "-keyout", f"{name}.key", "-out", f"{name}.csr", "-subj", f"/CN=bilateral {name}")
        run("x509", "-req", "-in", f"{name}.csr", "-CA", f"{ca}.pem", "-CAkey", f"{ca}.key", "-CAcreateserial",
            "-out", f"{name}.pem", "-days", "1", "-extfile", f"{name}.ext")  # fmt: skip

    def tls(name, ca="ca", key=None):
        return {"tls_root_ca": str(tmp_path / f"{ca}.pem"), "tls_certificate": str(tmp_path / f"{name}.pem"),
                "tls_private_key": str(tmp_path / f"{key or name}.key"), "secret": SECRET}  # fmt: skip

    return tls


def test_tls_with_client_certificates_admits_only_the_paired_sites(tmp_path):
    """Mutual TLS: a peer whose certificate another CA signed (same session id, same secret) gets
    nothing through, a plain-TCP peer cannot even connect to the tls endpoint; the paired site's
    messages arrive."""
    tls = make_certs(tmp_path)
    port = free_port()
    ep = f"tls/127.0.0.1:{port}"
    f = ZenohLink(LinkSettings(listen=(ep,), session="s", **tls("follower")), "follower", 1e-3)
    good = ZenohLink(LinkSettings(connect=(ep,), session="s", **tls("leader")), "leader", 1e-3)
    rogue = ZenohLink(LinkSettings(connect=(ep,), session="s", **tls("rogue", "rogue_ca")), "leader", 1e-3)
    plain = ZenohLink(LinkSettings(connect=(f"tcp/127.0.0.1:{port}",), session="s", secret=SECRET), "leader", 1e-3)
    try:
        pump(f, good, rogue, plain, until=lambda: f.paired and good.paired, seconds=10.0)
        assert not rogue.paired and not plain.paired
        rogue.send(0.0, {"x": np.array([-1.0])})
        plain.send(0.0, {"x": np.array([-2.0])})
        good.send(0.0, {"x": np.array([1.0])})
        got = drain(f)
        assert [p.payload["x"][0] for p in got] == [1.0] and f.stats.n_received == 1
    finally:
        for x in (f, good, rogue, plain):
            x.close()


def test_certificates_checked_before_the_link_opens(tmp_path):
    """Each unfit file is named with what is missing, as a ``certificate`` refusal."""
    tls = make_certs(tmp_path)
    ep = (f"tls/127.0.0.1:{free_port()}",)
    check_certificates(LinkSettings(listen=ep, **tls("follower")))
    check_certificates(LinkSettings(listen=("tls/0.0.0.0:7447",), **tls("nosan")))  # no address to check
    (tmp_path / "junk.pem").write_text("not a certificate\n")
    cases = [
        (tls("nosan"), "--tls-cert", r"nosan.pem does not name 127.0.0.1.*subjectAltName IP:127.0.0.1"),
        (tls("follower", key="leader"), "--tls-key", r"leader.key is not the key of the certificate .*follower.pem"),
        (tls("rogue"), "--tls-cert", r"rogue.pem is refused .* against the CA .*ca.pem"),
        (dict(tls("follower"), tls_certificate=str(tmp_path / "junk.pem")), "--tls-cert", r"junk.pem is not PEM"),
        (dict(tls("follower"), tls_root_ca=str(tmp_path / "junk.pem")), "--tls-root-ca", r"junk.pem is not PEM"),
    ]
    for kwargs, flag, reason in cases:
        with pytest.raises(LinkRefused, match=reason) as e:
            ZenohLink(LinkSettings(listen=ep, session="s", **kwargs), "follower", 1e-3)
        assert e.value.cause == "certificate" and e.value.field == flag


# ---------------------------------------------------------------------- refused at the transport
# Zenoh refuses a wrong user/password or a certificate from another CA inside its own handshake,
# and the application only sees silence. The connecting site looks at the endpoint after its start
# timed out (bilateral.runtime.probe.handshake_refusal) and names the cause; the listening site
# reports the peer absent and says that a running peer names the cause.
# Mutations caught: the probe dropped from peer_refusal (every case reads peer_absent), the TLS
# check skipped (a foreign CA reads authentication or peer_absent), the user/password case
# reported whatever the credentials (an absent peer reads authentication).


def refusal(listener: LinkSettings, connector: LinkSettings, seconds=2.0):
    """What each side says after waiting ``seconds`` for the other."""
    f = ZenohLink(listener, "follower", 1e-3)
    lead = ZenohLink(connector, "leader", 1e-3)
    out = []
    try:
        for link in (lead, f):
            with pytest.raises(LinkRefused) as e:
                link.wait_for_peer(seconds / 2)
            out.append(e.value)
    finally:
        f.close()
        lead.close()
    return out


@pytest.mark.filterwarnings("ignore::bilateral.runtime.link.LinkWarning")
def test_a_wrong_password_is_named_authentication_by_the_connecting_site(tmp_path):
    port = free_port()
    creds = tmp_path / "credentials.txt"
    creds.write_text("leader:right-password\nfollower:right-password\n")
    common = {"session": "s", "secret": SECRET, "insecure_plaintext": True}
    listener = LinkSettings(listen=(f"tcp/127.0.0.1:{port}",), user="follower", password="right-password",
                            credentials_file=str(creds), **common)  # fmt: skip
    wrong = LinkSettings(connect=(f"tcp/127.0.0.1:{port}",), user="leader", password="wrong-password", **common)
    lead_err, f_err = refusal(listener, wrong)
    assert lead_err.cause == "authentication" and lead_err.field == "--user", lead_err
    assert "user/password" in str(lead_err)
    assert isinstance(f_err, PeerTimeout) and "names the cause" in str(f_err)


def test_a_certificate_of_another_ca_is_named_certificate_by_the_connecting_site(tmp_path):
    tls = make_certs(tmp_path)
    port = free_port()
    ep = f"tls/127.0.0.1:{port}"
    listener = LinkSettings(listen=(ep,), session="s", **tls("follower"))
    rogue = LinkSettings(connect=(ep,), session="s", **tls("rogue", "rogue_ca"))
    lead_err, f_err = refusal(listener, rogue)
    assert lead_err.cause == "certificate" and lead_err.field == "--tls-root-ca", lead_err
    assert "rogue_ca.pem refuses" in str(lead_err)
    assert isinstance(f_err, PeerTimeout)


def test_a_site_whose_certificate_the_peer_refuses_is_told_so(tmp_path):
    """The peer trusts another CA than the one that signed this site's certificate, while this
    site trusts the peer's: only the peer's alert after the handshake says so."""
    tls = make_certs(tmp_path)
    port = free_port()
    ep = f"tls/127.0.0.1:{port}"
    listener = LinkSettings(listen=(ep,), session="s", **tls("follower"))
    mine = LinkSettings(connect=(ep,), session="s", **tls("rogue", "rogue_ca"))
    trusting = dataclasses.replace(mine, tls_root_ca=tls("follower")["tls_root_ca"])
    f = ZenohLink(listener, "follower", 1e-3)
    try:
        r = handshake_refusal(trusting)
    finally:
        f.close()
    assert r is not None and r.cause == "certificate" and r.field == "--tls-cert", r
    assert "refused this site's certificate" in str(r)


def test_an_absent_peer_stays_peer_absent():
    port = free_port()
    s = LinkSettings(connect=(f"tcp/127.0.0.1:{port}",), session="s", secret=SECRET)
    assert handshake_refusal(s) is None
    lead = ZenohLink(s, "leader", 1e-3)
    try:
        with pytest.raises(PeerTimeout):
            lead.wait_for_peer(0.3)
    finally:
        lead.close()


def test_silence_counts_from_the_start_of_the_run():
    """A site whose start-up outlasts the peer timeout after the last message (the leader waits for
    its first command) does not take the peer for silent at its first period: ``begin`` starts the
    silence count; later silence counts as before (catches the silence counted from the start-up's
    last message, which stopped a follower at t = 0 on a loaded machine)."""
    f, lead = pair(free_port())
    try:
        lead.send(0.0, {"x": np.ones(1)})
        assert drain(f, 0.3)
        time.sleep(0.4)
        assert f.silent_for() > 0.4
        f.begin()
        assert f.silent_for() < 0.1
        time.sleep(0.3)
        assert 0.3 <= f.silent_for() < 0.6
    finally:
        f.close()
        lead.close()
