"""Text as editors and spreadsheets save it (design §9.7): UTF-8 with or without a byte-order
mark, UTF-16 (Windows' "Unicode", with a BOM or without), and Latin-1 for the rest.

Used by every reader of a user's text (configurations, campaigns, records), so that a file
saved by Notepad or Excel reads like one written by hand.
"""

from __future__ import annotations

import codecs


class NotText(ValueError):
    """Bytes that are no text this project reads; the message says what they look like."""


def _utf16_without_bom(raw: bytes) -> str | None:
    """``raw`` as UTF-16 when every other byte is NUL (ASCII text saved as UTF-16)."""
    if len(raw) < 2 or len(raw) % 2:
        return None
    for encoding, zeros in (("utf-16-le", raw[1::2]), ("utf-16-be", raw[0::2])):
        if zeros.count(0) >= 0.9 * len(zeros):
            try:
                return raw.decode(encoding)
            except UnicodeDecodeError:
                return None
    return None


def decode(raw: bytes, latin1: bool = True) -> str:
    """The text of ``raw``; :class:`NotText` for binary content (or, without ``latin1``,
    for bytes that are not UTF-8/UTF-16)."""
    if raw.startswith(codecs.BOM_UTF8):
        raw = raw[len(codecs.BOM_UTF8):]
    elif raw.startswith((codecs.BOM_UTF16_LE, codecs.BOM_UTF16_BE)):
        try:
            return raw.decode("utf-16")
        except UnicodeDecodeError:
            raise NotText("starts as UTF-16 text but is not valid UTF-16") from None
    elif b"\0" in raw:
        text = _utf16_without_bom(raw)
        if text is None:
            raise NotText("is not a text file (binary content)")
        return text
    try:
        return raw.decode("utf-8")
    except UnicodeDecodeError:
        if not latin1:
            raise NotText("is not UTF-8 or UTF-16 text (save it as UTF-8)") from None
        return raw.decode("latin-1")
