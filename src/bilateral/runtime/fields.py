"""The layouts of the field bodies a site has decoded, so that the next body of the same layout is
decoded without parsing it again (:func:`~bilateral.runtime.wire.decode_body`).

A site receives the same message fifty to a thousand times a second, each with the same fields of
the same shapes. Parsing a body field by field (name length, name, dimensions, shape, the size
checks) costs about 5 us a field in Python, 80 us for a chapter-4 state of 16 fields, in every
period. The parse depends on the fields' header bytes alone (the values are copied, never read),
so a body of the same length whose header bytes equal, at the same offsets, those of a body that
parsed is decoded to the same fields: :meth:`LayoutCache.decode` checks each header's bytes and
copies the values. Any other body is parsed in full, with every check, and its layout kept.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["FieldSlot", "LayoutCache"]


@dataclass(frozen=True, slots=True)
class FieldSlot:
    """One field of a layout: its header's bytes and where they and the values sit in the body.

    Attributes
    ----------
    head : bytes
        The header bytes (name length, name, dimensions, shape).
    start : int
        Where the header begins in the body.
    name : str
        The field's name.
    shape : tuple of int
        Its shape.
    count : int
        Its number of values (float64, following the header).
    """

    head: bytes
    start: int
    name: str
    shape: tuple[int, ...]
    count: int


class LayoutCache:
    """The layouts of the last ``size`` bodies that parsed, by body length.

    A layout is kept as two gathers over the body's bytes: the header bytes (compared at once with
    the ones that parsed) and the value bytes (copied at once into one float64 array, which each
    field is a view of).

    Parameters
    ----------
    size : int
        How many layouts are kept (a site decodes one or two kinds of message).
    """

    def __init__(self, size: int = 8) -> None:
        self.size = size
        self._layouts: dict[int, tuple[np.ndarray, bytes, np.ndarray, tuple[tuple[str, int, int, tuple], ...]]] = {}

    def decode(self, body: memoryview) -> dict[str, np.ndarray] | None:
        """The fields of ``body`` if it has the layout of one that parsed (else None: parse it)."""
        layout = self._layouts.get(len(body))
        if layout is None:
            return None
        heads_at, heads, values_at, fields = layout
        raw = np.frombuffer(body, dtype=np.uint8)
        if raw[heads_at].tobytes() != heads:
            return None
        values = raw[values_at].view("<f8").astype(np.float64, copy=False)
        return {name: values[a:b].reshape(shape) for name, a, b, shape in fields}

    def remember(self, length: int, slots: tuple[FieldSlot, ...]) -> None:
        """Keep the layout of a body of ``length`` bytes that parsed, from its fields' ``slots`` (the
        oldest layout goes first)."""
        if self.size <= 0:
            return
        heads_at, values_at, fields, k = [], [], [], 0
        for slot in slots:
            end = slot.start + len(slot.head)
            heads_at.append(np.arange(slot.start, end))
            values_at.append(np.arange(end, end + 8 * slot.count))
            fields.append((slot.name, k, k + slot.count, slot.shape))
            k += slot.count
        empty = np.zeros(0, dtype=np.intp)
        layout = (
            np.concatenate(heads_at) if heads_at else empty,
            b"".join(slot.head for slot in slots),
            np.concatenate(values_at) if values_at else empty,
            tuple(fields),
        )
        if length not in self._layouts and len(self._layouts) >= self.size:
            self._layouts.pop(next(iter(self._layouts)))
        self._layouts[length] = layout
