"""The bytes of a message between the two sites: a fixed header, then named float64 arrays.

    header  = magic "BLT1" | session token (16 bytes) | kind (u8) | sequence (u64)
              | sender's wall clock [ns] (i64) | sender's run time t [s] (f64)
    body    = for each field: name length (u16) | name (UTF-8) | ndim (u8) | shape (u32 each)
              | values (float64, C order)
    report  = the body is UTF-8 JSON instead (end-of-run statistics)

Nothing in a message is executed or unpickled: a malformed message raises :class:`WireError`
and the receiver counts it. The session token is a hash of the session id that both sites were
started with; it pairs the sites (a message of another session is refused and counted), it does
not authenticate them: that is the transport's job (TLS with client certificates, or Zenoh's
user/password authentication, see ``docs/realtime.md``).
"""

from __future__ import annotations

import hashlib
import json
import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np

from bilateral.errors import BilateralError

MAGIC = b"BLT1"
HEADER = struct.Struct("<4s16sBQqd")
MAX_FIELDS = 64
MAX_NDIM = 4


class Kind(IntEnum):
    """What a message carries."""

    STATE = 0  # a site's measured state, every period
    COMMAND = 1  # the follower site's command for the leader device, every period
    STOP = 2  # the follower site ends the run
    REPORT = 3  # a site's end-of-run statistics (JSON body)


class WireError(BilateralError):
    """A message that is not a well-formed ``bilateral`` message."""


def session_token(session_id: str) -> bytes:
    """The 16-byte token of a session id."""
    return hashlib.blake2b(session_id.encode(), digest_size=16, person=b"bilateral-sess").digest()


@dataclass(frozen=True, slots=True)
class Message:
    kind: Kind
    token: bytes
    seq: int
    wall_ns: int
    t: float
    payload: Any  # dict of arrays, or the decoded JSON of a report


def encode(kind: Kind, token: bytes, seq: int, wall_ns: int, t: float, payload: Any) -> bytes:
    """The bytes of one message (``payload``: a dict of floats/arrays, or JSON data for a report)."""
    head = HEADER.pack(MAGIC, token, int(kind), seq, wall_ns, t)
    if kind == Kind.REPORT:
        return head + json.dumps(payload).encode()
    parts = [head]
    for name, value in (payload or {}).items():
        a = np.asarray(value, dtype=np.float64, order="C")  # (ascontiguousarray would make 0-d 1-d)
        key = name.encode()
        parts.append(struct.pack(f"<H{len(key)}sB{a.ndim}I", len(key), key, a.ndim, *a.shape))
        parts.append(a.tobytes())
    return b"".join(parts)


def decode(data: bytes) -> Message:
    """Parse one message; raise :class:`WireError` if it is malformed."""
    if len(data) < HEADER.size:
        raise WireError(f"message of {len(data)} bytes is shorter than the header")
    magic, token, kind, seq, wall_ns, t = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise WireError("not a bilateral message (bad magic)")
    try:
        k = Kind(kind)
    except ValueError:
        raise WireError(f"unknown message kind {kind}") from None
    body = memoryview(data)[HEADER.size :]
    if k == Kind.REPORT:
        try:
            return Message(k, token, seq, wall_ns, t, json.loads(bytes(body).decode()))
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise WireError(f"report is not JSON: {exc}") from None
    payload: dict[str, np.ndarray] = {}
    pos = 0
    try:
        while pos < len(body):
            if len(payload) >= MAX_FIELDS:
                raise WireError("too many fields")
            (n,) = struct.unpack_from("<H", body, pos)
            name = bytes(body[pos + 2 : pos + 2 + n]).decode()
            pos += 2 + n
            (ndim,) = struct.unpack_from("<B", body, pos)
            if ndim > MAX_NDIM:
                raise WireError(f"field {name!r} has {ndim} dimensions")
            shape = struct.unpack_from(f"<{ndim}I", body, pos + 1)
            pos += 1 + 4 * ndim
            size = int(np.prod(shape)) * 8
            if pos + size > len(body):
                raise WireError(f"field {name!r} runs past the end of the message")
            payload[name] = np.frombuffer(body[pos : pos + size], dtype=np.float64).reshape(shape).copy()
            pos += size
    except (struct.error, UnicodeDecodeError) as exc:
        raise WireError(f"malformed body: {exc}") from None
    return Message(k, token, seq, wall_ns, t, payload)
