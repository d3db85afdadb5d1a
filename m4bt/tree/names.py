"""Names as a terminal shows them: escaped, bounded, and compared the way a reader compares them.

A name in a file may hold a newline (which would forge a line of output), a bidirectional
override, a zero-width space, or a Cyrillic letter that looks Latin. :func:`escaped` prints every
character that is not plainly visible as an escape; :func:`skeleton` maps a name to what a reader
sees, so that two sibling names that only differ invisibly can be refused.
"""

from __future__ import annotations

import reprlib
import unicodedata
from typing import Any

_LOOK_ALIKES = str.maketrans(
    {
        # Cyrillic letters that look like Latin ones
        "а": "a", "в": "b", "е": "e", "к": "k", "м": "m", "н": "h", "о": "o", "р": "p", "с": "c",
        "т": "t", "у": "y", "х": "x", "ѕ": "s", "і": "i", "ј": "j", "ԁ": "d", "ԛ": "q", "ԝ": "w",
        "ӏ": "l",
        # Greek letters that look like Latin ones
        "α": "a", "β": "b", "ε": "e", "ι": "i", "κ": "k", "ν": "v", "ο": "o", "ρ": "p", "τ": "t",
        "υ": "u", "χ": "x", "γ": "y", "ϲ": "c",
        # capitals
        "А": "A", "В": "B", "Е": "E", "К": "K", "М": "M", "Н": "H", "О": "O", "Р": "P", "С": "C",
        "Т": "T", "Х": "X", "І": "I", "Ј": "J", "Ѕ": "S",
        "Α": "A", "Β": "B", "Ε": "E", "Ζ": "Z", "Η": "H", "Ι": "I", "Κ": "K", "Μ": "M", "Ν": "N",
        "Ο": "O", "Ρ": "P", "Τ": "T", "Υ": "Y", "Χ": "X",
    }
)  # fmt: skip

_BOUNDED = reprlib.Repr()
_BOUNDED.maxstring = 80
_BOUNDED.maxother = 80
_BOUNDED.maxlist = _BOUNDED.maxtuple = _BOUNDED.maxdict = _BOUNDED.maxset = 6
_BOUNDED.maxlevel = 3


def _is_visible(char: str) -> bool:
    return char == " " or (char.isprintable() and unicodedata.category(char) not in ("Cf", "Zl", "Zp"))


def escaped(text: str) -> str:
    r"""``text`` with each character that is not plainly visible written as ``\n``, ``\t`` or ``\uXXXX``."""
    if all(_is_visible(char) for char in text):
        return text
    parts = []
    for char in text:
        if _is_visible(char):
            parts.append(char)
        elif char in "\n\r\t":
            parts.append(repr(char)[1:-1])
        else:
            parts.append(f"\\u{ord(char):04x}" if ord(char) <= 0xFFFF else f"\\U{ord(char):08x}")
    return "".join(parts)


def bounded_repr(value: Any) -> str:
    """A ``repr`` of ``value`` that stays short however large or deep the value is, escaped."""
    return escaped(_BOUNDED.repr(value))


def skeleton(name: str) -> str:
    """What a reader sees of ``name``: compatibility-normalised, invisible characters dropped,
    spaces at the ends dropped and runs of spaces merged, look-alike letters merged (Cyrillic and
    Greek letters that look Latin)."""
    folded = unicodedata.normalize("NFKC", name)
    visible = "".join(char for char in folded if _is_visible(char) and not unicodedata.combining(char))
    return " ".join(visible.split()).translate(_LOOK_ALIKES)  # runs of spaces read as one
