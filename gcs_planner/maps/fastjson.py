"""A GeoJSON file's bytes decoded by orjson where that gives what :func:`json.loads` gives.

orjson decodes a 60K-segment city's 4 MB in about half the time of the standard library.  It
is used only where its result is the standard decoder's: UTF-8 (an optional BOM dropped), and
no run of 20 or more digits (an integer beyond 64 bits, which orjson reads as a float and the
standard library as an int).  Anything orjson refuses (bad JSON, bad UTF-8, NaN/Infinity, a
number that overflows to infinity, a lone surrogate) is left to the standard decoder, so every
error message stays the loader's own (file, line, column).  Known difference: a document nested
between about 990 and 1024 levels deep is decoded here, where the standard library stops with
a recursion error; the loader then names the first feature or field that is wrong instead.
"""

from __future__ import annotations

from typing import Any

#: every ASCII digit to "0", every other byte to itself (a run of digits: a run of "0")
_DIGITS_TO_ZERO = bytes(48 if 48 <= b <= 57 else b for b in range(256))
_LONG_INTEGER = b"0" * 20
#: returned when the standard decoder must decide
FALLBACK = object()


def decode(raw: bytes) -> Any:
    """The decoded document, or :data:`FALLBACK` (use :func:`json.loads`)."""
    try:
        import orjson
    except ImportError:  # an environment installed before orjson was a dependency
        return FALLBACK
    if raw.startswith(b"\xef\xbb\xbf"):
        raw = raw[3:]
    if raw.translate(_DIGITS_TO_ZERO).find(_LONG_INTEGER) >= 0:
        return FALLBACK
    try:
        return orjson.loads(raw)
    except orjson.JSONDecodeError:
        return FALLBACK
