"""A fast encoder for the transmitted messages of the per-scan path, equal to cantools' ``encode``.

:func:`packer` returns, for a plain (not multiplexed, not container) message whose signals are all
little-endian (Intel) integers, a function ``values -> bytes`` that gives exactly what
``message.encode(values, scaling=True, strict=False)`` gives (raw = round((value - offset) /
scale), wrapped to the signal's bits), in about a tenth of its time; for any other message, a
function calling cantools. Values outside the raw range wrap as cantools' do: the device clamps
its outputs to the DBC range first.
"""
from __future__ import annotations

from collections.abc import Callable, Mapping

from cantools.database.can import Message


def packer(message: Message) -> Callable[[Mapping[str, float]], bytes]:
    """``values -> data bytes`` of ``message`` (see the module docstring)."""
    simple = (not message.is_multiplexed() and not message.is_container
              and all(s.byte_order == "little_endian" and not s.is_float and isinstance(s.scale, int | float)
                      and isinstance(s.offset, int | float) and s.scale != 0 for s in message.signals))
    if not simple:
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
