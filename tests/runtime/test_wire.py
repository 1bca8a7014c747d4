"""The message format: what is sent is what is read, every message is authenticated before it is
decoded, and anything else is refused with a named cause, never run and never a crash."""

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from bilateral.runtime import wire
from bilateral.runtime.wire import (
    HEADER,
    MAGIC,
    MAX_BODY_BYTES,
    MAX_FIELD_VALUES,
    MAX_FIELDS,
    MAX_MESSAGE_BYTES,
    MAX_NAME_BYTES,
    MAX_REPORT_DEPTH,
    REORDER_WINDOW,
    SEQ_JUMP,
    TAG_BYTES,
    Hello,
    Kind,
    ReplayWindow,
    WireError,
    data_key,
    decode,
    encode,
    hello_key,
    hkdf_sha256,
    pairing_prk,
    session_id_hash,
)

ROOT = Path(__file__).resolve().parents[2]
KEY = bytes(range(32))
SESSION = session_id_hash("lab-a")


def message(payload=None, kind=Kind.STATE, seq=7, key=KEY, sender="leader"):
    return encode(key, kind=kind, sender=sender, session=SESSION, seq=seq, wall_ns=123456789, t=0.75,
                  payload={"x": np.arange(3.0)} if payload is None else payload)  # fmt: skip


def read(data, key=KEY, sender="leader"):
    return decode(data, key, session=SESSION, sender=sender)


def retag(data, key=KEY):
    """The message with its body length and tag made right again (what a peer holding the key could send)."""
    body = data[HEADER.size : -TAG_BYTES] if len(data) >= HEADER.size + TAG_BYTES else b""
    head = bytearray(data[: HEADER.size])
    head[48:52] = len(body).to_bytes(4, "little")
    signed = bytes(head) + body
    import hmac

    return signed + hmac.digest(key, signed, "sha256")


def refused(data, cause, **kw):
    with pytest.raises(WireError) as e:
        read(data, **kw)
    assert e.value.cause == cause, str(e.value)
    return str(e.value)


# ---------------------------------------------------------------------- round trips
def test_round_trip_keeps_names_shapes_and_values():
    """Catches: 0-d arrays sent as 1-d (numpy's ascontiguousarray), fields reordered or merged."""
    payload = {"x": np.arange(3.0), "U": np.array(0.25), "H": np.eye(3) * 2.0, "u_l": np.array([1.5])}
    m = read(encode(KEY, kind=Kind.COMMAND, sender="leader", session=SESSION, seq=42, wall_ns=123456789, t=0.75,
                    payload=payload))  # fmt: skip
    assert (m.kind, m.sender, m.session, m.seq, m.wall_ns, m.t) == (
        Kind.COMMAND,
        "leader",
        SESSION,
        42,
        123456789,
        0.75,
    )
    assert list(m.payload) == list(payload)
    for k, v in payload.items():
        assert m.payload[k].shape == v.shape and m.payload[k].dtype == np.float64
        np.testing.assert_array_equal(m.payload[k], v)


def test_report_is_json_and_hello_two_nonces():
    m = read(message({"loop": {"n": 3}, "ok": True, "s": "[[[{"}, Kind.REPORT))
    assert m.payload == {"loop": {"n": 3}, "ok": True, "s": "[[[{"}
    h = read(message(Hello(b"a" * 16, b"b" * 16), Kind.HELLO))
    assert h.payload == Hello(b"a" * 16, b"b" * 16)


names = st.text(st.characters(codec="utf-8"), min_size=1, max_size=16).filter(lambda s: len(s.encode()) <= 64)
shapes = st.lists(st.integers(0, 4), min_size=0, max_size=4).map(tuple)
arrays = shapes.flatmap(lambda s: st.builds(lambda v: np.array(v, dtype=float).reshape(s),
                        st.lists(st.floats(allow_nan=False), min_size=int(np.prod(s)), max_size=int(np.prod(s)))))  # fmt: skip


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(names, arrays, max_size=6), st.integers(0, 2**64 - 1), st.sampled_from(["leader", "follower"]))
def test_any_payload_round_trips(payload, seq, sender):
    m = read(message(payload, seq=seq, sender=sender), sender=sender)
    assert m.seq == seq and list(m.payload) == list(payload)
    for k, v in payload.items():
        assert m.payload[k].shape == v.shape
        np.testing.assert_array_equal(m.payload[k], v)


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(names, arrays, max_size=6))
def test_a_second_body_of_a_known_layout_decodes_as_a_full_parse_would(payload):
    """The layout cache (:mod:`bilateral.runtime.fields`): a body with the layout of one that parsed is
    decoded without parsing, to what the full parse gives: the same names, shapes and values, also
    with other values, and a body of the same length with other header bytes (a shape transposed, a
    name changed) is parsed in full. Mutations caught: the header bytes not compared (the transposed
    shape or the other name would come back as the cached one), the values taken from the first body."""
    wire.LAYOUTS._layouts.clear()
    read(message(payload))  # parsed in full: its layout is kept
    other = {k: (v + 1.0 if v.size else v) for k, v in payload.items()}
    m = read(message(other))
    assert list(m.payload) == list(other)
    for k, v in other.items():
        assert m.payload[k].shape == v.shape and m.payload[k].dtype == np.float64
        np.testing.assert_array_equal(m.payload[k], v)
    changed = {}
    for k, v in payload.items():  # the same length: a 2-d shape transposed, or a name of the same length
        if v.ndim == 2 and v.shape[0] != v.shape[1]:
            changed[k] = v.T.copy()
        else:
            changed[k[::-1] if k[::-1] not in payload or k[::-1] == k else k] = v
    if len(changed) == len(payload):
        m = read(message(changed))
        assert list(m.payload) == list(changed)
        for k, v in changed.items():
            assert m.payload[k].shape == v.shape
            np.testing.assert_array_equal(m.payload[k], v)


@settings(max_examples=200, deadline=None)
@given(st.dictionaries(names, arrays, max_size=6), st.dictionaries(names, arrays, max_size=6))
def test_encoding_with_the_headers_kept_gives_the_bytes_of_a_fresh_encoding(first, second):
    """The encoder keeps each field's packed header by (name, shape): a message encoded after others
    has the bytes it has when encoded first. Mutation caught: headers kept by name alone (a field
    whose shape changed would go out with its old shape)."""
    wire._HEADS.clear()
    fresh = message(second)
    wire._HEADS.clear()
    message(first)
    message({k: v.reshape(-1) if v.ndim > 1 else v for k, v in second.items()})  # the same names, other shapes
    assert message(second) == fresh


def test_the_layout_cache_decodes_a_chapter_4_state_about_ten_times_faster():
    """Not a timing test (that is the benchmark's): the cached path is taken, once per layout."""
    payload = {f"f{i}": np.ones((3, 3) if i % 4 == 0 else 3) for i in range(16)}
    wire.LAYOUTS._layouts.clear()
    read(message(payload))
    assert len(wire.LAYOUTS._layouts) == 1
    for _ in range(5):
        read(message(payload))
    assert len(wire.LAYOUTS._layouts) == 1


# ---------------------------------------------------------------------- keys
def test_hkdf_matches_rfc5869():
    """RFC 5869 appendix A, test cases 1 and 3 (SHA-256)."""
    okm = hkdf_sha256(bytes.fromhex("0b" * 22), bytes.fromhex("000102030405060708090a0b0c"),
                      bytes.fromhex("f0f1f2f3f4f5f6f7f8f9"), 42)  # fmt: skip
    assert okm.hex() == "3cb25f25faacd57a90434f64d0362f2a2d2d0a90cf1a5a4c5db02d56ecc4c5bf34007208d5b887185865"
    okm = hkdf_sha256(bytes.fromhex("0b" * 22), b"", b"", 42)
    assert okm.hex() == "8da4e775a563c18f715f802a063c5a31b8a11f5c5ee1879ec3454e5f3c738d2d9d201395faa4b61a96c8"


@pytest.mark.skipif(shutil.which("openssl") is None, reason="openssl not available")
def test_hkdf_matches_openssl_on_long_inputs():
    """An independent implementation (openssl kdf) on RFC 5869 case 2's long inputs and 82 bytes out."""
    ikm, salt, info = bytes(range(0x50)), bytes(range(0x60, 0xB0)), bytes(range(0xB0, 0x100))
    r = subprocess.run(["openssl", "kdf", "-keylen", "82", "-kdfopt", "digest:SHA256", "-kdfopt", f"hexkey:{ikm.hex()}",
                        "-kdfopt", f"hexsalt:{salt.hex()}", "-kdfopt", f"hexinfo:{info.hex()}", "HKDF"],
                       capture_output=True, text=True)  # fmt: skip
    if r.returncode != 0:
        pytest.skip(f"openssl kdf unavailable: {r.stderr.strip()}")
    assert hkdf_sha256(ikm, salt, info, 82).hex() == r.stdout.strip().replace(":", "").lower()


def test_keys_differ_by_direction_pairing_and_session():
    prk = pairing_prk(b"s" * 32, "lab-a")
    n1, n2, n3 = b"\x01" * 16, b"\x02" * 16, b"\x03" * 16
    keys = {hello_key(prk, "leader"), hello_key(prk, "follower"), data_key(prk, "leader", n1, n2),
            data_key(prk, "follower", n1, n2), data_key(prk, "leader", n1, n3),
            data_key(pairing_prk(b"s" * 32, "lab-b"), "leader", n1, n2),
            data_key(pairing_prk(b"t" * 32, "lab-a"), "leader", n1, n2)}  # fmt: skip
    assert len(keys) == 7 and all(len(k) == 32 for k in keys)
    assert session_id_hash("a") != session_id_hash("b") and len(session_id_hash("a")) == 16


def test_vectors_in_docs_wire_md():
    """The hex of docs/wire.md's test vectors is what this implementation computes (another
    implementation checks itself against the same page)."""
    text = (ROOT / "docs" / "wire.md").read_text()
    section = text.split("## Test vectors", 1)[1]
    v = dict(re.findall(r"^([a-z_()]+)\s+=\s+([0-9a-f]+)\s*$", section, re.MULTILINE))
    secret, session = bytes.fromhex(v["secret"]), bytes.fromhex(v["session_id"]).decode()
    n_l, n_f = bytes.fromhex(v["nonce_leader"]), bytes.fromhex(v["nonce_follower"])
    prk = pairing_prk(secret, session)
    assert session_id_hash(session).hex() == v["session_id_hash"]
    assert prk.hex() == v["prk"]
    assert hello_key(prk, "leader").hex() == v["hello_key(leader)"]
    assert hello_key(prk, "follower").hex() == v["hello_key(follower)"]
    assert data_key(prk, "leader", n_l, n_f).hex() == v["data_key(leader)"]
    assert data_key(prk, "follower", n_l, n_f).hex() == v["data_key(follower)"]
    state = encode(data_key(prk, "leader", n_l, n_f), kind=Kind.STATE, sender="leader",
                   session=session_id_hash(session), seq=5, wall_ns=1_700_000_000_000_000_000, t=0.25,
                   payload={"x": np.array([1.0, -2.0])})  # fmt: skip
    assert state.hex() == v["state_message"]
    hello = encode(hello_key(prk, "follower"), kind=Kind.HELLO, sender="follower", session=session_id_hash(session),
                   seq=0, wall_ns=1_700_000_000_000_000_000, t=0.0, payload=Hello(n_f, n_l))  # fmt: skip
    assert hello.hex() == v["hello_message"]
    m = decode(state, data_key(prk, "leader", n_l, n_f), session=session_id_hash(session), sender="leader")
    np.testing.assert_array_equal(m.payload["x"], [1.0, -2.0])


# ---------------------------------------------------------------------- refusals
def body(fields: bytes) -> bytes:
    """A STATE with a hand-made body, tagged correctly."""
    head = HEADER.pack(MAGIC, 0, 0, 0, SESSION, 1, 0, 0.0, len(fields))
    return retag(head + fields + bytes(TAG_BYTES))


def field(name: bytes, shape: tuple, values: bytes = b"") -> bytes:
    return len(name).to_bytes(2, "little") + name + bytes([len(shape)]) + b"".join(
        d.to_bytes(4, "little") for d in shape
    ) + values  # fmt: skip


def report(text: bytes) -> bytes:
    head = HEADER.pack(MAGIC, int(Kind.REPORT), 0, 0, SESSION, 1, 0, 0.0, len(text))
    return retag(head + text + bytes(TAG_BYTES))


@pytest.mark.parametrize(
    "data, cause, reason",
    [
        (b"short", "malformed", "shorter than the header"),
        (b"XXXX" + bytes(HEADER.size + TAG_BYTES - 4), "malformed", "bad magic"),
        (retag(HEADER.pack(MAGIC, 9, 0, 0, SESSION, 0, 0, 0.0, 0) + bytes(32)), "malformed", "unknown kind"),
        (retag(HEADER.pack(MAGIC, 0, 0, 1, SESSION, 0, 0, 0.0, 0) + bytes(32)), "malformed", "reserved"),
        (bytes(MAX_MESSAGE_BYTES + 1), "size", "longer than"),
        (message()[:-1], "malformed", "says"),
        (message() + b"\x00", "malformed", "says"),
        (message()[:-1] + bytes([message()[-1] ^ 1]), "tag", "does not verify"),
        (retag(message()[: -TAG_BYTES - 8] + bytes(TAG_BYTES)), "malformed", "runs past the end"),  # values cut
        (body(field(b"x", (65536,) * 4)), "size", "values"),  # 2**64 values: no overflow to 0
        (body(field(b"x", (2**32 - 1, 2**32 - 1))), "size", "values"),
        (body(field(b"x", (MAX_FIELD_VALUES + 1,))), "size", "values"),
        (body(field(b"x", (5, 0, 2**32 - 1))), "size", "values"),  # no values, yet no array numpy can make
        (body(field(b"x", (1,) * 5, bytes(8))), "size", "dimensions"),
        (body(field(b"x" * (MAX_NAME_BYTES + 1), ())), "size", "name of"),
        (body(field(b"", (), bytes(8))), "malformed", "name of 0"),
        (body(field(b"\xff\xfe", (), bytes(8))), "malformed", "UTF-8"),
        (body(field(b"x", (), bytes(8)) * 2), "malformed", "twice"),
        (body(b"".join(field(f"f{i}".encode(), (), bytes(8)) for i in range(MAX_FIELDS + 1))), "size", "fields"),
        (body(b"\x05\x00ab"), "malformed", "runs past the end"),
        (body(field(b"x", (3,))[:-4]), "malformed", "shape"),
        (report(b"{not json"), "malformed", "not JSON"),
        (report(b"[1, 2]"), "malformed", "not a JSON object"),
        (report(b"\xff"), "malformed", "UTF-8"),
        (report(b"[" * 60_000), "malformed", "nested deeper"),  # RecursionError in json.loads
        (report(b'{"a": ' * 33 + b"1" + b"}" * 33), "malformed", "nested deeper"),
        (report(b'{"a": "' + b"x" * 10), "malformed", "does not end"),
        (report(b'{"n": ' + b"9" * 10_000 + b"}"), "malformed", "not JSON"),  # beyond int's digit limit
        (report(b"{}" + b" " * MAX_BODY_BYTES), "size", "longer than"),
        (
            retag(HEADER.pack(MAGIC, int(Kind.HELLO), 0, 0, SESSION, 0, 0, 0.0, 3) + b"abc" + bytes(32)),
            "malformed",
            "HELLO",
        ),  # fmt: skip
    ],
)
def test_malformed_messages_are_refused_with_their_cause(data, cause, reason):
    assert re.search(reason, refused(data, cause))


def test_session_and_sender_are_checked_before_the_tag():
    other = encode(b"k" * 32, kind=Kind.STATE, sender="leader", session=session_id_hash("other"), seq=0, wall_ns=0,
                   t=0.0, payload={})  # fmt: skip
    assert "another session" in refused(other, "session")
    assert "from the leader site" in refused(message(), "session", sender="follower")  # a reflected message


def test_report_depth_limit_is_exact_and_ignores_brackets_in_strings():
    deep = {"a": 1}
    for _ in range(MAX_REPORT_DEPTH - 1):
        deep = {"a": deep}
    assert read(message(dict(deep, s='[{"\\"[[['), Kind.REPORT)).payload["s"] == '[{"\\"[[['
    with pytest.raises(WireError, match="nested deeper"):
        message({"a": deep}, Kind.REPORT)  # the sender refuses what the receiver would


def test_encode_refuses_what_decode_would():
    with pytest.raises(WireError) as e:
        message({"x": np.zeros(MAX_FIELD_VALUES + 1)})
    assert e.value.cause == "size"
    with pytest.raises(WireError, match="5 dimensions|beyond"):
        message({"x": np.zeros((1,) * 5)})
    with pytest.raises(WireError, match="Hello"):
        message(b"x" * 32, Kind.HELLO)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.data())
def test_any_flip_or_truncation_is_refused(data):
    """Every bit of a message is covered: a flip in the fields read before the tag is refused by
    their own check, a flip anywhere else (seq, clocks, body length excepted, body, tag) by the tag;
    a truncation by the body length, and a truncation with the length rewritten by the tag."""
    msg = message({"x": np.arange(3.0), "u": np.array(1.0)}, seq=data.draw(st.integers(0, 2**64 - 1)))
    bit = data.draw(st.integers(0, 8 * len(msg) - 1))
    flipped = bytearray(msg)
    flipped[bit // 8] ^= 1 << (bit % 8)
    byte, value = bit // 8, flipped[bit // 8]
    if byte < 4 or 6 <= byte < 8 or 48 <= byte < 52:  # magic, reserved, body length
        expected = "malformed"
    elif byte == 4:  # the kind: another known kind is caught by the tag
        expected = "tag" if value <= max(Kind) else "malformed"
    elif byte == 5:  # the sender: the other side's messages are refused as another session's
        expected = "session" if value == 1 else "malformed"
    elif byte < 24:  # the session id hash
        expected = "session"
    else:  # seq, clocks, body, tag
        expected = "tag"
    with pytest.raises(WireError) as e:
        read(bytes(flipped))
    assert e.value.cause == expected
    cut = data.draw(st.integers(0, len(msg) - 1))
    with pytest.raises(WireError) as e:
        read(msg[:cut])
    assert e.value.cause == "malformed"
    if cut >= HEADER.size + TAG_BYTES:
        shortened = bytearray(msg[:cut])
        shortened[48:52] = (cut - HEADER.size - TAG_BYTES).to_bytes(4, "little")
        with pytest.raises(WireError) as e:
            read(bytes(shortened))
        assert e.value.cause == "tag"


@settings(max_examples=500, deadline=None)
@given(st.binary(max_size=400))
def test_any_bytes_decode_or_raise_wire_error_only(raw):
    for data in (raw, MAGIC + raw, message()[:24] + raw):
        with pytest.raises(WireError):
            read(data)


@settings(max_examples=500, deadline=None)
@given(st.sampled_from(list(Kind)), st.binary(max_size=600))
def test_any_body_under_a_valid_tag_decodes_or_raises_wire_error_only(kind, raw):
    """What a peer holding the key could send: the body decoder alone, past the tag."""
    head = HEADER.pack(MAGIC, int(kind), 0, 0, SESSION, 1, 0, 0.0, len(raw))
    try:
        m = read(retag(head + raw + bytes(TAG_BYTES)))
    except WireError:
        return
    assert m.kind == kind


# ---------------------------------------------------------------------- the window
def test_window_accepts_each_number_once_within_its_bounds():
    w = ReplayWindow()
    with pytest.raises(WireError, match="jumps"):
        w.check(SEQ_JUMP)  # the first number of a pairing lies below SEQ_JUMP
    for s in (0, 1, 5, 3):
        w.check(s)
        w.accept(s)
    assert w.highest == 5
    for s in (0, 1, 3, 5):
        with pytest.raises(WireError, match="accepted already"):
            w.check(s)
    assert w.check(4) is False and w.check(6) is True
    w.check(5 + SEQ_JUMP)
    with pytest.raises(WireError) as e:
        w.check(6 + SEQ_JUMP)
    assert e.value.cause == "replay"
    w.accept(5 + REORDER_WINDOW)
    with pytest.raises(WireError, match="too old"):
        w.check(5)  # 64 behind: out of the bitmap
    w.check(6)
    with pytest.raises(WireError):
        w.check(2**63 - 1)


@settings(max_examples=300, deadline=None)
@given(st.lists(st.integers(0, 300), max_size=200))
def test_window_agrees_with_a_reference_set(seqs):
    """A model: accept s iff unseen, within SEQ_JUMP above the highest, within REORDER_WINDOW below."""
    w, seen, hi = ReplayWindow(), set(), -1
    for s in seqs:
        ok = s not in seen and s - hi <= SEQ_JUMP and hi - s < REORDER_WINDOW
        try:
            w.check(s)
            w.accept(s)
            accepted = True
        except WireError:
            accepted = False
        assert accepted == ok
        if ok:
            seen.add(s)
            hi = max(hi, s)


# ---------------------------------------------------------------------- the fuzzer
def test_fuzzer_short_run_finds_nothing():
    """scripts/fuzz_wire.py, 20k mutated inputs: every one decodes or raises WireError."""
    r = subprocess.run([sys.executable, str(ROOT / "scripts" / "fuzz_wire.py"), "--n", "20000", "--seed", "1",
                        "--json"], capture_output=True, text=True, timeout=300)  # fmt: skip
    assert r.returncode == 0, r.stdout + r.stderr
    out = json.loads(r.stdout.strip().splitlines()[-1])
    assert out["n"] == 20000 and out["crashes"] == 0
    assert out["accepted"] > 0 and all(out["refused"][c] > 0 for c in ("tag", "session", "malformed", "size"))
