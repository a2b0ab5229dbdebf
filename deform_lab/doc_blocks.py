"""Generated blocks in hand-written documents: the text between ``<!-- NAME:begin -->`` and
``<!-- NAME:end -->`` is made by code, everything outside the markers is kept as it is.

A document that lacks the markers (or has them twice, or in the wrong order) is an error
(:class:`ValueError`), never silently appended to: the markers say where the block belongs,
and only a person can choose that place.
"""

from __future__ import annotations

import os
from pathlib import Path

__all__ = ["markers", "replace_block", "write_block", "read_block"]


def markers(name: str) -> tuple[str, str]:
    """The begin and end markers of the block ``name``: ``<!-- name:begin -->``, ``<!-- name:end -->``."""
    return f"<!-- {name}:begin -->", f"<!-- {name}:end -->"


def _span(text: str, name: str) -> tuple[int, int]:
    """Character offsets ``(i, j)``: ``text[i:j]`` is the content between the markers of ``name``."""
    begin, end = markers(name)
    if text.count(begin) != 1 or text.count(end) != 1:
        raise ValueError(f"expected one {begin} and one {end}; found {text.count(begin)} and {text.count(end)}")
    i, j = text.index(begin) + len(begin), text.index(end)
    if j < i:
        raise ValueError(f"{end} comes before {begin}")
    return i, j


def replace_block(text: str, name: str, content: str) -> str:
    """``text`` with the content between the markers of ``name`` replaced by ``content``
    (on its own lines: a newline after the begin marker and before the end marker)."""
    i, j = _span(text, name)
    return text[:i] + "\n" + content.strip("\n") + "\n" + text[j:]


def read_block(path: str | os.PathLike, name: str) -> str:
    """The content between the markers of ``name`` in the file ``path``, without the newlines
    next to the markers."""
    text = Path(path).read_text()
    i, j = _span(text, name)
    return text[i:j].strip("\n")


def write_block(path: str | os.PathLike, name: str, content: str) -> bool:
    """Replace the block ``name`` of the file ``path`` by ``content`` (atomically: a temporary
    file renamed over it); True if the file changed.  ``ValueError`` if the markers are missing."""
    path = Path(path)
    old = path.read_text()
    try:
        new = replace_block(old, name, content)
    except ValueError as e:
        raise ValueError(f"{path}: {e}") from None
    if new == old:
        return False
    tmp = path.with_name(path.name + ".tmp")
    tmp.write_text(new)
    tmp.replace(path)
    return True
