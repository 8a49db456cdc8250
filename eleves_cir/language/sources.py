"""Reading text files as people have them: the one place where ``.cir``, ``.net`` and table CSV
text comes in.

A file may start with a UTF-8 byte-order mark (Windows editors write one) and may mix ``\\r\\n``,
``\\r`` and ``\\n`` line endings (a file edited on two systems, or pasted together).  The text
handed on has neither: the mark is dropped and every line ending is ``\\n``.  Each of the three
endings ends one line, so ``file:line:col`` positions count lines as an editor does, and columns
start after the mark (editors do not show it).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator
from pathlib import Path

BOM = "\ufeff"


class NotUTF8(ValueError):
    """The file's bytes are not UTF-8; ``line``, ``col`` and ``byte`` (1-based) say where."""

    def __init__(self, path: str, byte: int, line: int, col: int):
        super().__init__(f"'{path}' is not UTF-8 text (byte {byte})")
        self.byte, self.line, self.col = byte, line, col


def normalize_source(text: str) -> str:
    """``text`` without a leading byte-order mark and with every line ending as ``\\n``."""
    if text.startswith(BOM):
        text = text[1:]
    if "\r" in text:
        text = text.replace("\r\n", "\n").replace("\r", "\n")
    return text


def read_source(path: str | Path) -> str:
    """The text of ``path``, decoded as UTF-8 and normalized (:func:`normalize_source`).

    Raises ``OSError`` when the file cannot be read and :class:`NotUTF8` when it is not text.
    """
    data = Path(path).read_bytes()
    if _LOGS:
        import hashlib
        digest = hashlib.sha256(data).hexdigest()
        for log in _LOGS:
            log.read[os.fspath(path)] = digest
    try:
        text = data.decode("utf-8")
    except UnicodeDecodeError as exc:
        before = normalize_source(data[:exc.start].decode("utf-8", errors="replace"))
        line = before.count("\n") + 1
        col = len(before) - (before.rfind("\n") + 1) + 1
        raise NotUTF8(str(path), exc.start + 1, line, col) from None
    return normalize_source(text)


# ---------------------------------------------------------------------------------------------
# what a compile read, for the compile cache (eleves_cir/compiler/cache.py)

class ReadLog:
    """What the files read while it was open depend on (the compile cache's manifest): each file
    read (its path as the reader used it, and the SHA-256 of its bytes), each candidate looked
    for and not found before the file that was used (an include's earlier folders, a table's
    first place), and each include found (its path, and the file it resolves to: the loader
    reads a file once however it is reached)."""

    def __init__(self) -> None:
        self.read: dict[str, str] = {}
        self.absent: dict[str, None] = {}  # ordered, no repeats
        self.found: dict[str, str] = {}


_LOGS: list[ReadLog] = []


@contextlib.contextmanager
def recording() -> Iterator[ReadLog]:
    """A :class:`ReadLog` of every :func:`read_source`, :func:`note_absent` and
    :func:`note_found` until the block ends."""
    log = ReadLog()
    _LOGS.append(log)
    try:
        yield log
    finally:
        _LOGS.remove(log)


def note_absent(path: str | Path) -> None:
    """``path`` was looked for and is not a file (a later candidate was used instead)."""
    for log in _LOGS:
        log.absent[os.fspath(path)] = None


def note_found(path: str | Path) -> None:
    """``path`` was looked for and found (an include): what it resolves to is recorded."""
    if _LOGS:
        real = os.path.realpath(path)
        for log in _LOGS:
            log.found[os.fspath(path)] = real
