"""A fast encoder for the transmitted messages of the per-scan path, equal to cantools' ``encode``.

:func:`packer` returns, for a plain (not multiplexed, not container) message whose signals are all
little-endian (Intel) integers, a function ``values -> bytes`` that gives exactly what
``message.encode(values, scaling=True, strict=False)`` gives (raw = round((value - offset) /
scale), wrapped to the signal's bits), in about a tenth of its time; for any other message, a
function calling cantools. Values outside the raw range wrap as cantools' do: the device clamps
its outputs to the DBC range first.

:func:`layout` is the same encoding taken apart for the per-scan path of ``dbc.device``: the raw
bits of the signals that are not outputs (fixed values, encoded once) and, per output signal,
``(scale, offset, start, mask)``; the data is then ``base | sum((round((v - offset) / scale) & mask)
<< start)`` as little-endian bytes: no dictionary, no cantools call per scan. It is None for a
message :func:`packer` gives to cantools.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence

from cantools.database.can import Message

Field = tuple[float, float, int, int]
"""One output signal of a :func:`layout`: (scale, offset, start bit, mask of its length)."""


def _simple(message: Message) -> bool:
    return (not message.is_multiplexed() and not message.is_container
            and all(s.byte_order == "little_endian" and not s.is_float and isinstance(s.scale, int | float)
                    and isinstance(s.offset, int | float) and s.scale != 0 for s in message.signals))


def layout(message: Message, outputs: Sequence[str],
           fixed: Mapping[str, float]) -> tuple[int, tuple[Field, ...]] | None:
    """``(base, fields)`` of ``message`` with the signals ``outputs`` varying and every other signal at
    its ``fixed`` value, or None when the message is not simple (see the module docstring)."""
    if not _simple(message):
        return None
    base = 0
    fields = {}
    for s in message.signals:
        scale, offset, mask = float(s.scale), float(s.offset), (1 << s.length) - 1
        if s.name in outputs:
            fields[s.name] = (scale, offset, s.start, mask)
        else:
            base |= (round((fixed[s.name] - offset) / scale) & mask) << s.start
    return base, tuple(fields[name] for name in outputs)


def packer(message: Message) -> Callable[[Mapping[str, float]], bytes]:
    """``values -> data bytes`` of ``message`` (see the module docstring)."""
    if not _simple(message):
        def slow(values: Mapping[str, float]) -> bytes:
            return bytes(message.encode(dict(values), scaling=True, strict=False))
        return slow
    fields = tuple((s.name, float(s.scale), float(s.offset), s.start, (1 << s.length) - 1)
                   for s in message.signals)
    length = message.length

    def fast(values: Mapping[str, float]) -> bytes:
        raw = 0  # unused bits are 0, as cantools' encode without padding gives them
        for name, scale, offset, start, mask in fields:
            raw |= (round((values[name] - offset) / scale) & mask) << start
        return raw.to_bytes(length, "little")

    return fast
