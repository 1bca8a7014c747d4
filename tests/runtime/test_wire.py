"""The message format: what is sent is what is read, and anything else is refused, never run."""

import numpy as np
import pytest

from bilateral.runtime.wire import HEADER, Kind, WireError, decode, encode, session_token


def test_round_trip_keeps_names_shapes_and_values():
    """Catches: 0-d arrays sent as 1-d (numpy's ascontiguousarray), fields reordered or merged."""
    payload = {"x": np.arange(3.0), "U": np.array(0.25), "H": np.eye(3) * 2.0, "u_l": np.array([1.5])}
    tok = session_token("lab-a")
    m = decode(encode(Kind.COMMAND, tok, 42, 123456789, 0.75, payload))
    assert m.kind == Kind.COMMAND and m.token == tok and m.seq == 42 and m.wall_ns == 123456789 and m.t == 0.75
    assert list(m.payload) == list(payload)
    for k, v in payload.items():
        assert m.payload[k].shape == v.shape
        np.testing.assert_array_equal(m.payload[k], v)


def test_report_is_json():
    m = decode(encode(Kind.REPORT, session_token("s"), 0, 0, 0.0, {"loop": {"n": 3}, "ok": True}))
    assert m.payload == {"loop": {"n": 3}, "ok": True}


def test_tokens_differ_between_sessions():
    assert session_token("a") != session_token("b") and len(session_token("a")) == 16


@pytest.mark.parametrize(
    "data, reason",
    [
        (b"short", "shorter than the header"),
        (b"XXXX" + bytes(HEADER.size - 4), "bad magic"),
        (HEADER.pack(b"BLT1", bytes(16), 9, 0, 0, 0.0), "unknown message kind"),
        (encode(Kind.STATE, bytes(16), 0, 0, 0.0, {"x": np.ones(4)})[:-8], "runs past the end"),
        (HEADER.pack(b"BLT1", bytes(16), 3, 0, 0, 0.0) + b"{not json", "not JSON"),
        (HEADER.pack(b"BLT1", bytes(16), 0, 0, 0, 0.0) + b"\x05\x00ab", "malformed"),
    ],
)
def test_malformed_messages_raise(data, reason):
    with pytest.raises(WireError, match=reason):
        decode(data)
