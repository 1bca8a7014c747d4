"""Attacks on the link, run for real: two paired sites over Zenoh on localhost, and a foreign
process on the same machine that connects to both, subscribes to every key and publishes what it
crafts. Each attack is refused with its cause, never reaches a device, and leaves the real
peer's messages getting through.

Each test's docstring names the defence whose removal it catches (each was checked by removing
that defence and seeing the test fail).
"""

import hmac
import socket
import time

import numpy as np
import pytest

from bilateral.runtime.link import LinkSettings, ZenohLink
from bilateral.runtime.wire import (
    MAX_MESSAGE_BYTES,
    Kind,
    data_key,
    encode,
    hello_key,
    pairing_prk,
    session_id_hash,
)

zenoh = pytest.importorskip("zenoh")

SECRET = "7f3c9a0e5b2d4c6e8f1a3b5c7d9e0f21"
SESSION = "lab-7-attack"
FORGED = 99.0


def free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class Net:
    """The follower listens on one port, the leader on another and connects to the follower; the
    attacker connects to both, subscribes to ``bilateral/teleop/**`` and can publish on either
    site's key."""

    def __init__(self) -> None:
        p_f, p_l = free_port(), free_port()
        common = {"session": SESSION, "secret": SECRET, "peer_timeout_s": 0.3}
        conf = zenoh.Config()
        for key, value in {"mode": '"peer"', "scouting/multicast/enabled": "false",
                           "connect/endpoints": f'["tcp/127.0.0.1:{p_f}", "tcp/127.0.0.1:{p_l}"]'}.items():  # fmt: skip
            conf.insert_json5(key, value)
        self.captured: list[bytes] = []
        self.f = ZenohLink(LinkSettings(listen=(f"tcp/127.0.0.1:{p_f}",), **common), "follower", 1e-3)
        self.lead = ZenohLink(LinkSettings(listen=(f"tcp/127.0.0.1:{p_l}",), connect=(f"tcp/127.0.0.1:{p_f}",),
                                           **common), "leader", 1e-3)  # fmt: skip
        self.attacker = zenoh.open(conf)
        self.sub = self.attacker.declare_subscriber(
            "bilateral/teleop/**", lambda s: self.captured.append(s.payload.to_bytes())
        )
        block = zenoh.CongestionControl.BLOCK  # the attacker's messages are never dropped on its side
        self.to_follower = self.attacker.declare_publisher("bilateral/teleop/leader", congestion_control=block)
        self.to_leader = self.attacker.declare_publisher("bilateral/teleop/follower", congestion_control=block)
        time.sleep(0.5)  # the attacker's links and interest are in place before the sites pair
        self.pump(lambda: self.f.endpoint.confirmed and self.lead.endpoint.confirmed, seconds=10.0, traffic=True)
        assert self.f.endpoint.confirmed and self.lead.endpoint.confirmed, "the sites did not pair"
        self.t = 0.0

    def pump(self, until, seconds=2.0, traffic=False):
        end = time.monotonic() + seconds
        while time.monotonic() < end and not until():
            if traffic:
                self.lead.send(0.0, {"x": np.array([0.0])})
                if self.f.receive(0.0) is not None:
                    self.f.send(0.0, {"u_l": np.array([0.0]), "answers": np.array(0.0)}, Kind.COMMAND)
                self.lead.receive(0.0)
            else:  # receive: a state's body is decoded (and a malformed one refused) when it is taken
                self.f.receive(0.0)
                self.lead.receive(0.0)
            time.sleep(0.002)

    def keys(self):
        """The real keys of this pairing (the test knows the secret; the attacker does not)."""
        prk = pairing_prk(SECRET.encode(), SESSION)
        n_l, n_f = self.lead.endpoint.nonce, self.f.endpoint.nonce
        return {"prk": prk, "hello_leader": hello_key(prk, "leader"), "hello_follower": hello_key(prk, "follower"),
                "leader": data_key(prk, "leader", n_l, n_f), "follower": data_key(prk, "follower", n_l, n_f)}  # fmt: skip

    def forge(self, key, seq, payload=None, kind=Kind.STATE, sender="leader", session=SESSION):
        return encode(key, kind=kind, sender=sender, session=session_id_hash(session), seq=seq,
                      wall_ns=time.time_ns(), t=0.0, payload={"x": np.array([FORGED])} if payload is None else payload)  # fmt: skip

    def real_gets_through(self, value):
        """The real leader's next state reaches the follower site's receive(), and nothing forged ever did."""
        self.t += 1e-3
        seq = self.lead.send(self.t, {"x": np.array([value])})
        got = self.collect(lambda xs: value in xs)
        assert value in got and FORGED not in got, got
        return seq

    def collect(self, done, seconds=2.0):
        seen: list[float] = []
        end = time.monotonic() + seconds
        while time.monotonic() < end and not done(seen):
            p = self.f.receive(0.0)
            if p is not None:
                seen.append(float(p.payload["x"][0]))
                assert p.payload["x"][0] != FORGED, "a forged state reached the follower site"
            time.sleep(0.002)
        return seen

    def wait_refused(self, link, cause, n):
        self.pump(lambda: link.stats.n_refused[cause] >= n, seconds=5.0)
        return link.stats.n_refused[cause]

    def captured_kind(self, kind, sender):
        return [m for m in self.captured if len(m) > 6 and m[4] == kind and m[5] == (0 if sender == "leader" else 1)]

    def close(self):
        self.sub.undeclare()
        self.attacker.close()
        self.f.close()
        self.lead.close()


@pytest.fixture
def net():
    n = Net()
    try:
        yield n
    finally:
        n.close()


def test_a_foreign_subscriber_learns_no_secret(net):
    """Defence: the secret, the keys and the session id never travel (only the session id's hash,
    the nonces and the tags). Removal caught: a header that carries the session id or a token
    derived from the secret (the attacker's capture would contain it)."""
    for i in range(20):
        net.real_gets_through(float(i + 1))
    net.f.send(0.0, {"u_l": np.array([0.1]), "answers": np.array(1.0)}, Kind.COMMAND)
    net.lead.send(0.0, {"loop": {"n_periods": 3}}, Kind.REPORT)
    net.pump(lambda: net.f.reports)
    time.sleep(0.2)
    kinds = {(m[4], m[5]) for m in net.captured if len(m) > 6}
    assert {(Kind.HELLO, 0), (Kind.HELLO, 1), (Kind.STATE, 0), (Kind.COMMAND, 1), (Kind.REPORT, 0)} <= kinds
    secrets_ = [SECRET.encode(), SESSION.encode(), *net.keys().values()]
    secrets_ += [s.hex().encode() for s in secrets_]
    for payload in net.captured:
        for s in secrets_:
            assert s not in payload


@pytest.mark.parametrize("seq", [0, 1, 500, 2**16, 2**16 + 1, 2**63 - 1, 2**64 - 1])
def test_a_forged_state_with_any_seq_is_refused_as_tag(net, seq):
    """Defence: the HMAC tag, checked before the sequence number is looked at. Removal caught: no
    tag check (the forged state would reach the follower site, and a seq of 2**63 - 1 would make
    every real message stale: the attack that was found)."""
    before = net.f.stats.n_refused["tag"]
    n_l, n_f = net.lead.endpoint.nonce, net.f.endpoint.nonce
    guesses = [b"\x00" * 32, data_key(pairing_prk(SESSION.encode(), SESSION), "leader", n_l, n_f),
               data_key(pairing_prk(b"", SESSION), "leader", n_l, n_f)]  # fmt: skip
    for key in guesses:  # the nonces and the session id hash are public: the keys a guesser can make
        net.to_follower.put(net.forge(key, seq))
    assert net.wait_refused(net.f, "tag", before + len(guesses)) == before + len(guesses)
    seq_real = net.real_gets_through(1.5)
    assert net.f.endpoint.window.highest == seq_real  # the window stands at the real message, no further


def test_a_replayed_message_is_refused_as_replay(net):
    """Defence: the sequence window (each seq accepted once). Removal caught: no window (the
    replayed state would be accepted again, counted as received)."""
    net.real_gets_through(2.5)
    time.sleep(0.1)
    state = net.captured_kind(Kind.STATE, "leader")[-1]
    received = net.f.stats.n_received
    for _ in range(3):
        net.to_follower.put(state)
    assert net.wait_refused(net.f, "replay", 3) == 3
    assert net.f.stats.n_received == received
    net.real_gets_through(3.5)


def test_a_valid_session_with_a_wrong_tag_is_refused_as_tag(net):
    """Defence: the tag covers the header and the body, compared in full. Removal caught: no tag
    check (a captured state with its value changed, or its tag's last bit flipped, would pass)."""
    net.real_gets_through(4.5)
    time.sleep(0.1)
    state = bytearray(net.captured_kind(Kind.STATE, "leader")[-1])
    flipped = bytes(state[:-1]) + bytes([state[-1] ^ 1])
    value = bytes(state[:-40]) + np.array([FORGED]).tobytes() + bytes(state[-32:])  # x's value, same tag
    seq_pushed = bytes(state[:24]) + (2**63 - 1).to_bytes(8, "little") + bytes(state[32:])
    for m in (flipped, value, seq_pushed):
        net.to_follower.put(m)
    assert net.wait_refused(net.f, "tag", 3) == 3
    net.real_gets_through(5.5)


def test_another_session_or_a_reflected_message_is_refused_as_session(net):
    """Defence: the session id hash and the sender are checked first. Removal caught: no session
    or sender check (the messages would be refused by their tag instead, or a key shared across
    sessions would let them in)."""
    other = pairing_prk(SECRET.encode(), "another session")
    net.to_follower.put(net.forge(data_key(other, "leader", bytes(16), bytes(16)), 0, session="another session"))
    time.sleep(0.1)
    command = net.captured_kind(Kind.COMMAND, "follower")[-1]
    net.to_follower.put(command)  # the follower's own message, reflected back to it
    assert net.wait_refused(net.f, "session", 2) == 2
    assert net.f.stats.n_refused["tag"] == 0
    net.real_gets_through(6.5)


def test_an_oversized_message_or_field_is_refused_as_size(net):
    """Defence: sizes checked in exact integers before anything is allocated. Removal caught: a
    shape product in fixed-width integers, or none (a field of shape (65536,) * 4 overflows to 0
    values, and reshape raises a ValueError out of receive(): the follower site's run failed)."""
    key = net.keys()["leader"]  # even a peer holding the key (a compromised or broken site) cannot crash it
    seq = net.f.endpoint.window.highest + 1000  # ahead of any real state still on its way, within the window
    head = net.forge(key, seq, payload={})[:52]
    body = (1).to_bytes(2, "little") + b"x" + bytes([4]) + (65536).to_bytes(4, "little") * 4
    signed = head[:48] + len(body).to_bytes(4, "little") + body
    net.to_follower.put(signed + hmac.digest(key, signed, "sha256"))
    net.to_follower.put(bytes(MAX_MESSAGE_BYTES + 1))  # dropped before it is copied
    assert net.wait_refused(net.f, "size", 2) == 2
    net.real_gets_through(7.5)


def test_a_deeply_nested_report_is_refused_as_malformed(net):
    """Defence: the report's nesting depth is checked before json.loads. Removal caught: no depth
    limit (a report 500 deep would be accepted; deeper, json.loads raises RecursionError out of
    the follower site's end of the run, which then loses its record)."""
    key = net.keys()["leader"]
    seq = net.f.endpoint.window.highest + 1000  # ahead of any real state still on its way, within the window
    text = ('{"a": ' * 499 + '{"v": 1}' + "}" * 499).encode()
    assert len(text) < MAX_MESSAGE_BYTES
    head = net.forge(key, seq, payload={}, kind=Kind.REPORT)[:48] + len(text).to_bytes(4, "little")
    net.to_follower.put(head + text + hmac.digest(key, head + text, "sha256"))
    assert net.wait_refused(net.f, "malformed", 1) == 1
    assert net.f.wait_for_report(0.2) is None
    net.real_gets_through(8.5)


def test_a_forged_stop_does_not_stop_the_leader(net):
    """Defence: a STOP is authenticated like any message before it takes effect. Removal caught:
    no tag check (a foreign process could end the run, or stop the leader device, at will)."""
    n_l, n_f = net.lead.endpoint.nonce, net.f.endpoint.nonce
    fake = data_key(pairing_prk(SESSION.encode(), SESSION), "follower", n_l, n_f)
    for seq in (0, 10**6, 2**63 - 1):
        net.to_leader.put(net.forge(fake, seq, payload={}, kind=Kind.STOP, sender="follower"))
    assert net.wait_refused(net.lead, "tag", 3) == 3
    assert not net.lead.stopped
    net.f.send(0.0, {"u_l": np.array([0.2]), "answers": np.array(0.0)}, Kind.COMMAND)
    net.pump(lambda: net.lead.receive(0.0) is not None)
    assert net.lead.stats.n_received > 0


def test_refused_messages_do_not_keep_a_silent_peer_alive(net):
    """Defence: silent_for() counts from the last accepted message only. Removal caught: silence
    measured from any arrival (a flood of forged states would hide a dead leader, and the
    follower device would go on tracking a reference that no longer comes)."""
    net.real_gets_through(9.5)
    end = time.monotonic() + 0.6  # the leader is gone; the attacker floods for twice the peer timeout
    seq = 0
    while time.monotonic() < end:
        net.to_follower.put(net.forge(b"\x01" * 32, seq))
        seq += 1
        assert net.f.receive(0.0) is None
        time.sleep(0.002)
    assert net.f.stats.n_refused["tag"] > 50
    assert net.f.silent_for() > net.f.settings.peer_timeout_s
