"""Text in messages: the characters a station may not hold, and values shown on one line.

Contract: pure functions of their arguments (no I/O); used by the station loader
(:mod:`hilsplc.station.yamlsrc`), the parameter checks (:mod:`hilsplc.contract.params`) and the
commands, so that every message shows a value the same way.
"""
from __future__ import annotations

import re
import unicodedata
from typing import Any

BAD_CHAR = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\x7f-\x9f\ud800-\udfff\ufffe\uffff]")
"""Characters refused anywhere: C0/C1 controls except tab, LF and CR; surrogates; non-characters."""
BAD_KEY_CHAR = re.compile("[\x00-\x1f\x7f-\x9f\ud800-\udfff\ufffe\uffff\u2028\u2029]")
"""Characters refused in a key: those of :data:`BAD_CHAR`, and tab, LF, CR and the line separators."""


def char_name(ch: str) -> str:
    """``U+0007 (BEL)``-style name of one character, for messages."""
    name = unicodedata.name(ch, "")
    if not name and ch in "\x00\x07\x08\x0b\x0c\x1b\x7f":
        name = {"\x00": "NUL", "\x07": "BEL", "\x08": "BS", "\x0b": "VT", "\x0c": "FF", "\x1b": "ESC",
                "\x7f": "DEL"}[ch]
    return f"U+{ord(ch):04X}" + (f" ({name})" if name else "")


def bad_char(text: str, *, key: bool = False) -> str | None:
    """Why ``text`` may not appear in a station (its first bad character), or None.

    Refused everywhere: control characters other than tab, LF and CR, surrogates and the
    non-characters U+FFFE/U+FFFF; in a key (``key=True``) also tab, LF, CR and line separators."""
    m = (BAD_KEY_CHAR if key else BAD_CHAR).search(text)
    if m is None:
        return None
    ch = m.group()
    what = "surrogate" if "\ud800" <= ch <= "\udfff" else "non-character" if ch in "\ufffe\uffff" else \
        "line separator" if ch in "\u2028\u2029" else "control character"
    return f"{what} {char_name(ch)} is not allowed"


def shown(value: Any, limit: int = 60) -> str:
    """``value`` as a one-line, printable repr, cut to about ``limit`` characters (for messages)."""
    if isinstance(value, str) and len(value) > limit:
        r = repr(value[:limit]) + f"... ({len(value)} characters)"
    else:
        r = repr(value)
        if len(r) > limit + 20:
            r = r[:limit] + "..."
    return r.encode("ascii", "backslashreplace").decode("ascii")
