"""The bytes of a message between the two sites: a fixed header, a body, an HMAC-SHA256 tag.

The exact layout, the handshake that derives the keys, the limits and test vectors are written
down in ``docs/wire.md``; in short (all integers little-endian)::

    header = magic "BLT2" | kind u8 | sender u8 | reserved u16 (0) | session id hash (16 bytes)
             | seq u64 | sender's wall clock [ns] i64 | sender's run time t [s] f64 | body length u32
    body   = STATE, COMMAND, STOP: for each field, name length u16 | name (UTF-8) | ndim u8
             | shape (u32 each) | values (float64, C order)
             REPORT: UTF-8 JSON (an object); HELLO: the sender's nonce | the nonce it echoes
    tag    = HMAC-SHA256(key, header | body), 32 bytes

A receiver looks at the fixed header only to find the key (kind, sender, session id hash, body
length), checks the tag with :func:`hmac.compare_digest`, and only then reads the sequence number
and decodes the body. Every check raises :class:`WireError` with a ``cause`` of
:data:`REFUSAL_CAUSES`; nothing received is executed or unpickled, and every size is checked with
exact integer arithmetic against the limits below before anything is allocated.

The keys come from a pre-shared secret through HKDF-SHA256 (RFC 5869, :func:`hkdf_sha256`): a
HELLO key per direction that authenticates the handshake, and, once both sites' nonces are
known, a data key per direction and per pairing (:func:`hello_key`, :func:`data_key`). The
secret, the keys and the session id itself never travel; only the session id's hash, the
nonces and the tags do.
"""

from __future__ import annotations

import hmac
import json
import math
import re
import struct
from dataclasses import dataclass
from enum import IntEnum
from typing import Any

import numpy as np

from bilateral.runtime.fields import FieldSlot, LayoutCache
from bilateral.runtime.keys import (
    MIN_SECRET_BYTES,
    NONCE_BYTES,
    REFUSAL_CAUSES,
    REORDER_WINDOW,
    ROLES,
    SEQ_JUMP,
    SESSION_HASH_BYTES,
    ReplayWindow,
    Role,
    WireError,
    data_key,
    generate_secret,
    hello_key,
    hkdf_expand,
    hkdf_extract,
    hkdf_sha256,
    pairing_prk,
    role_number,
    session_id_hash,
)

__all__ = ["HEADER", "MAGIC", "MAX_BODY_BYTES", "MAX_FIELDS", "MAX_FIELD_VALUES", "MAX_MESSAGE_BYTES"]
__all__ += ["MAX_NAME_BYTES", "MAX_NDIM", "MAX_REPORT_DEPTH", "MIN_SECRET_BYTES", "NONCE_BYTES", "REFUSAL_CAUSES"]
__all__ += ["REORDER_WINDOW", "ROLES", "SEQ_JUMP", "SESSION_HASH_BYTES", "TAG_BYTES", "Header", "Hello", "Kind"]
__all__ += ["Message", "ReplayWindow", "Role", "Undecoded", "WireError", "check_tag", "data_key", "decode"]
__all__ += ["decode_body", "encode", "generate_secret", "hello_key", "hkdf_expand", "hkdf_extract", "hkdf_sha256"]
__all__ += ["pairing_prk", "parse_header", "session_id_hash"]

MAGIC = b"BLT2"
HEADER = struct.Struct("<4sBBH16sQqdI")
"""magic, kind, sender, reserved, session id hash, seq, wall clock [ns], t [s], body length (52 bytes)."""
TAG_BYTES = 32
"""Length of the HMAC-SHA256 tag that ends every message."""
MAX_MESSAGE_BYTES = 65536
"""The largest message, header and tag included [bytes]; a longer one is refused (``size``)."""
MAX_BODY_BYTES = MAX_MESSAGE_BYTES - HEADER.size - TAG_BYTES
"""The largest body [bytes] (65452)."""
MAX_FIELDS = 64
"""The most fields in one message."""
MAX_NAME_BYTES = 64
"""The longest field name [bytes of UTF-8]."""
MAX_NDIM = 4
"""The most dimensions of one field."""
MAX_FIELD_VALUES = MAX_BODY_BYTES // 8
"""The most float64 values in one field, and the longest dimension (8181: all that fits in a body)."""
MAX_REPORT_DEPTH = 32
"""The deepest nesting of arrays and objects in a report."""
LAYOUTS = LayoutCache()
"""The field layouts decoded so far (:mod:`~bilateral.runtime.fields`)."""


class Kind(IntEnum):
    """What a message carries."""

    STATE = 0  # a site's measured state, every period
    COMMAND = 1  # the follower site's command for the leader device, every period
    STOP = 2  # the follower site ends the run
    REPORT = 3  # a site's end-of-run statistics (JSON body)
    HELLO = 4  # the handshake: the sender's nonce and the peer's nonce it has seen


# ====================================================================== records
@dataclass(frozen=True, slots=True)
class Hello:
    """The body of a HELLO message.

    Attributes
    ----------
    nonce : (16,) bytes
        The sender's nonce, drawn afresh when its link opened.
    echo : (16,) bytes
        The receiver's nonce as the sender last saw it (16 zero bytes: none seen yet).
    """

    nonce: bytes
    echo: bytes


@dataclass(frozen=True, slots=True)
class Header:
    """The fixed header of a message, as read before its tag is checked.

    Attributes
    ----------
    kind : Kind
        What the message carries.
    sender : {"leader", "follower"}
        The site that sent it.
    session : (16,) bytes
        :func:`session_id_hash` of the sender's session id.
    seq : int
        The sender's sequence number (not to be trusted before the tag is checked).
    wall_ns : int
        The sender's wall clock when it sent the message [ns since the epoch].
    t : float
        The sender's run time [s].
    body_length : int
        Bytes of body.
    """

    kind: Kind
    sender: Role
    session: bytes
    seq: int
    wall_ns: int
    t: float
    body_length: int


@dataclass(frozen=True, slots=True)
class Message:
    """A decoded, authenticated message.

    Attributes
    ----------
    kind : Kind
        What it carries.
    sender : {"leader", "follower"}
        The site that sent it.
    session : (16,) bytes
        :func:`session_id_hash` of its session id.
    seq : int
        The sender's sequence number.
    wall_ns : int
        The sender's wall clock when it sent the message [ns since the epoch].
    t : float
        The sender's run time [s].
    payload : dict of str to ndarray, dict, or Hello
        The fields (STATE, COMMAND, STOP), the decoded JSON object (REPORT), or a :class:`Hello`.
    """

    kind: Kind
    sender: Role
    session: bytes
    seq: int
    wall_ns: int
    t: float
    payload: Any


@dataclass(frozen=True, slots=True)
class Undecoded:
    """An authenticated STATE or COMMAND's ``body`` (memoryview: the bytes between the header and the
    tag), not decoded yet (:meth:`~bilateral.runtime.endpoint.Endpoint.take`)."""

    body: memoryview


# ====================================================================== encoding
def encode(
    key: bytes, *, kind: Kind, sender: Role, session: bytes, seq: int, wall_ns: int, t: float, payload: Any
) -> bytes:
    """The bytes of one tagged message.

    Parameters
    ----------
    key : bytes
        The sender's key (:func:`hello_key` for a HELLO, :func:`data_key` otherwise).
    kind : Kind
        What the message carries.
    sender : {"leader", "follower"}
        The sending site.
    session : (16,) bytes
        :func:`session_id_hash` of the session id.
    seq : int
        Sequence number, 0 to 2**64 - 1.
    wall_ns : int
        The sender's wall clock [ns since the epoch].
    t : float
        The sender's run time [s].
    payload : dict of str to array_like, dict, or Hello
        For STATE, COMMAND, STOP: named arrays (each converted to float64, at most
        :data:`MAX_NDIM` dimensions and :data:`MAX_FIELD_VALUES` values, names of at most
        :data:`MAX_NAME_BYTES` bytes; None is no field); for REPORT: a JSON object; for HELLO: a
        :class:`Hello`.

    Returns
    -------
    bytes
        Header, body and tag, at most :data:`MAX_MESSAGE_BYTES`.

    Raises
    ------
    WireError
        The payload does not fit the format or its limits.
    """
    kind = Kind(kind)
    if len(session) != SESSION_HASH_BYTES:
        raise WireError("malformed", f"the session id hash has {SESSION_HASH_BYTES} bytes, not {len(session)}")
    if kind == Kind.HELLO:
        if not isinstance(payload, Hello) or len(payload.nonce) != NONCE_BYTES or len(payload.echo) != NONCE_BYTES:
            raise WireError("malformed", f"a HELLO carries a Hello of two {NONCE_BYTES}-byte nonces")
        body = payload.nonce + payload.echo
    elif kind == Kind.REPORT:
        body = _encode_report(payload)
    else:
        body = _encode_fields(payload or {})
    if len(body) > MAX_BODY_BYTES:
        raise WireError("size", f"a body of {len(body)} bytes is longer than {MAX_BODY_BYTES}")
    try:
        head = HEADER.pack(MAGIC, int(kind), role_number(sender), 0, session, seq, wall_ns, t, len(body))
    except struct.error as exc:
        raise WireError("malformed", f"header out of range: {exc}") from None
    signed = head + body
    return signed + hmac.digest(key, signed, "sha256")


def _encode_fields(payload: dict[str, Any]) -> bytes:
    if len(payload) > MAX_FIELDS:
        raise WireError("size", f"{len(payload)} fields, more than {MAX_FIELDS}")
    parts = []
    heads = _HEADS
    for name, value in payload.items():
        a = np.asarray(value, dtype="<f8", order="C")  # (ascontiguousarray would make 0-d 1-d)
        head = heads.get((name, a.shape))  # a field header this process encoded before: checked then
        if head is not None:
            parts.append(head)
            parts.append(a.tobytes())
            continue
        key = str(name).encode()
        if not 0 < len(key) <= MAX_NAME_BYTES:
            raise WireError("size", f"field name {name!r} has {len(key)} bytes (1 to {MAX_NAME_BYTES})")
        if a.ndim > MAX_NDIM or a.size > MAX_FIELD_VALUES or max(a.shape, default=0) > MAX_FIELD_VALUES:
            raise WireError("size", f"field {name!r} of shape {a.shape} is beyond {MAX_NDIM} dimensions or "
                            f"{MAX_FIELD_VALUES} values")  # fmt: skip
        head = struct.pack(f"<H{len(key)}sB{a.ndim}I", len(key), key, a.ndim, *a.shape)
        if len(heads) >= 256:  # bounded: a sender of ever new names keeps only the newest
            heads.clear()
        if type(name) is str:
            heads[(name, a.shape)] = head
        parts.append(head)
        parts.append(a.tobytes())
    return b"".join(parts)


_HEADS: dict[tuple[str, tuple[int, ...]], bytes] = {}
"""The field headers :func:`_encode_fields` has packed, by (name, shape)."""


def _encode_report(payload: Any) -> bytes:
    if not isinstance(payload, dict):
        raise WireError("malformed", "a report is a JSON object (a dict)")
    try:
        text = json.dumps(payload)
    except (TypeError, ValueError) as exc:
        raise WireError("malformed", f"report is not JSON data: {exc}") from None
    _check_depth(text)
    return text.encode()


# ====================================================================== decoding
def parse_header(data: bytes, *, session: bytes, sender: Role) -> Header:
    """Read and check the fixed header of a message, before its tag is checked.

    Parameters
    ----------
    data : bytes
        The whole message as it arrived.
    session : (16,) bytes
        :func:`session_id_hash` of this site's session id.
    sender : {"leader", "follower"}
        The site the message must come from (the peer).

    Returns
    -------
    Header
        Its fields; nothing in it is authenticated yet.

    Raises
    ------
    WireError
        ``size`` (longer than :data:`MAX_MESSAGE_BYTES`), ``malformed`` (too short, bad magic,
        unknown kind, reserved bits set, body length that does not match), ``session`` (another
        session, or a message from the wrong side).
    """
    n = len(data)
    if n > MAX_MESSAGE_BYTES:
        raise WireError("size", f"a message of {n} bytes is longer than {MAX_MESSAGE_BYTES}")
    if n < HEADER.size + TAG_BYTES:
        raise WireError("malformed", f"a message of {n} bytes is shorter than the header and the tag")
    magic, kind, who, reserved, sess, seq, wall_ns, t, length = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise WireError("malformed", "not a bilateral/2 message (bad magic)")
    if kind > max(Kind) or who > 1 or reserved != 0:
        raise WireError("malformed", f"unknown kind {kind}, sender {who} or reserved bits {reserved:#x}")
    if length != n - HEADER.size - TAG_BYTES:
        raise WireError("malformed", f"the header says {length} bytes of body, the message holds "
                        f"{n - HEADER.size - TAG_BYTES}")  # fmt: skip
    if not hmac.compare_digest(sess, session):
        raise WireError("session", "a message of another session")
    role: Role = "leader" if who == 0 else "follower"
    if role != sender:
        raise WireError("session", f"a message from the {role} site where the {sender} site's was expected")
    return Header(Kind(kind), role, sess, seq, wall_ns, t, length)


def check_tag(data: bytes, key: bytes) -> None:
    """Check a message's HMAC-SHA256 tag in constant time.

    Parameters
    ----------
    data : bytes
        The whole message (at least the tag's 32 bytes long, as :func:`parse_header` checks).
    key : bytes
        The sender's key.

    Raises
    ------
    WireError
        ``tag``: the tag is not the one of ``key`` over the header and the body.
    """
    view = memoryview(data)
    if len(view) < TAG_BYTES or not hmac.compare_digest(
        hmac.digest(key, view[:-TAG_BYTES], "sha256"), view[-TAG_BYTES:]
    ):
        raise WireError("tag", "the tag does not verify")


def decode_body(kind: Kind, body: bytes | memoryview) -> Any:
    """Decode the body of an authenticated message.

    Parameters
    ----------
    kind : Kind
        The message's kind.
    body : bytes or memoryview
        The bytes between the header and the tag (at most :data:`MAX_BODY_BYTES`).

    Returns
    -------
    dict of str to ndarray, dict, or Hello
        The fields (float64 arrays of their shapes), the report's JSON object, or a
        :class:`Hello`.

    Raises
    ------
    WireError
        ``size`` (beyond a limit), ``malformed`` (anything else that is not the format).
    """
    if len(body) > MAX_BODY_BYTES:
        raise WireError("size", f"a body of {len(body)} bytes is longer than {MAX_BODY_BYTES}")
    if kind == Kind.HELLO:
        if len(body) != 2 * NONCE_BYTES:
            raise WireError("malformed", f"a HELLO body has {2 * NONCE_BYTES} bytes, not {len(body)}")
        return Hello(bytes(body[:NONCE_BYTES]), bytes(body[NONCE_BYTES:]))
    if kind == Kind.REPORT:
        return _decode_report(bytes(body))
    return _decode_fields(memoryview(body))


def _decode_fields(body: memoryview) -> dict[str, np.ndarray]:
    fast = LAYOUTS.decode(body)  # the layout of a body that parsed: the same fields (runtime.fields)
    if fast is not None:
        return fast
    payload: dict[str, np.ndarray] = {}
    slots: list[FieldSlot] = []
    n, pos = len(body), 0
    while pos < n:
        start = pos
        if len(payload) >= MAX_FIELDS:
            raise WireError("size", f"more than {MAX_FIELDS} fields")
        if n - pos < 2:
            raise WireError("malformed", "a field name length runs past the end of the body")
        (length,) = struct.unpack_from("<H", body, pos)
        pos += 2
        if length == 0 or length > MAX_NAME_BYTES:
            cause = "malformed" if length == 0 else "size"
            raise WireError(cause, f"a field name of {length} bytes (1 to {MAX_NAME_BYTES})")
        if n - pos < length + 1:
            raise WireError("malformed", "a field name runs past the end of the body")
        try:
            name = bytes(body[pos : pos + length]).decode("utf-8")
        except UnicodeDecodeError:
            raise WireError("malformed", "a field name is not UTF-8") from None
        if name in payload:
            raise WireError("malformed", f"field {name!r} appears twice")
        pos += length
        ndim = body[pos]
        pos += 1
        if ndim > MAX_NDIM:
            raise WireError("size", f"field {name!r} has {ndim} dimensions (at most {MAX_NDIM})")
        if n - pos < 4 * ndim:
            raise WireError("malformed", f"the shape of field {name!r} runs past the end of the body")
        shape = struct.unpack_from(f"<{ndim}I", body, pos)
        pos += 4 * ndim
        count = math.prod(shape)  # exact: Python integers do not overflow
        if count > MAX_FIELD_VALUES or max(shape, default=0) > MAX_FIELD_VALUES:  # (0, 2**32 - 1): no array
            raise WireError("size", f"field {name!r} of shape {shape} has {count} values (at most "
                            f"{MAX_FIELD_VALUES}, and as many along any dimension)")  # fmt: skip
        if n - pos < 8 * count:
            raise WireError("malformed", f"field {name!r} runs past the end of the body")
        slots.append(FieldSlot(bytes(body[start:pos]), start, name, shape, count))
        values = np.frombuffer(body, dtype="<f8", count=count, offset=pos)
        payload[name] = values.astype(np.float64).reshape(shape)
        pos += 8 * count
    LAYOUTS.remember(n, tuple(slots))
    return payload


_SPECIAL = re.compile(r'["\[\]{}]')
_STRING_REST = re.compile(r'[^"\\]*(?:\\.[^"\\]*)*"', re.DOTALL)


def _check_depth(text: str) -> None:
    """Refuse JSON nested deeper than :data:`MAX_REPORT_DEPTH`, in one linear scan (strings skipped)."""
    depth, pos = 0, 0
    while (m := _SPECIAL.search(text, pos)) is not None:
        ch = m.group()
        if ch == '"':
            rest = _STRING_REST.match(text, m.end())
            if rest is None:
                raise WireError("malformed", "report: a string that does not end")
            pos = rest.end()
            continue
        pos = m.end()
        if ch in "[{":
            depth += 1
            if depth > MAX_REPORT_DEPTH:
                raise WireError("malformed", f"report nested deeper than {MAX_REPORT_DEPTH}")
        else:
            depth -= 1


def _decode_report(body: bytes) -> dict[str, Any]:
    try:
        text = body.decode("utf-8")
    except UnicodeDecodeError:
        raise WireError("malformed", "report is not UTF-8") from None
    _check_depth(text)
    try:
        value = json.loads(text)
    except (ValueError, RecursionError) as exc:  # JSONDecodeError, and integers beyond int's digit limit
        raise WireError("malformed", f"report is not JSON: {exc}") from None
    if not isinstance(value, dict):
        raise WireError("malformed", "report is not a JSON object")
    return value


def decode(data: bytes, key: bytes, *, session: bytes, sender: Role) -> Message:
    """Check and decode one message: the header, then the tag, then the body.

    This checks no sequence number (:class:`ReplayWindow` does, between the tag and the body).

    Parameters
    ----------
    data : bytes
        The whole message as it arrived.
    key : bytes
        The sender's key for the message's kind (:func:`hello_key` for a HELLO).
    session : (16,) bytes
        :func:`session_id_hash` of this site's session id.
    sender : {"leader", "follower"}
        The site the message must come from.

    Returns
    -------
    Message
        The authenticated message.

    Raises
    ------
    WireError
        Whatever is wrong with it (its ``cause`` says which check refused it).
    """
    head = parse_header(data, session=session, sender=sender)
    check_tag(data, key)
    body = memoryview(data)[HEADER.size : HEADER.size + head.body_length]
    payload = decode_body(head.kind, body)
    return Message(head.kind, head.sender, head.session, head.seq, head.wall_ns, head.t, payload)
