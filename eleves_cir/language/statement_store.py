"""The library's parsed statements kept on disk (``ELEVES_CACHE/parsed``), so that a process does
not parse them again (0.15 s for the whole library, 0.13 s of the paper EV's compile).

A file is keyed on its name and text, the grammar (its parser's key) and the source of the
modules that make the statements; each is checksummed and written atomically; a missing, stale
or damaged file is parsed again.  A user's own netlists are always parsed: only files of the
library are kept (see :func:`eleves_cir.language.parser.parse_text`).  hashlib, pickle and tempfile are
imported where used, not at start-up.
"""

from __future__ import annotations

import contextlib
import functools
from pathlib import Path

from ..paths import cache_subdir, library_dir, write_cache_file

MAGIC = b"eleves-cir statements 1\n"
MAX_FILES = 256
MAX_TEXT = 256_000  # larger texts are not kept
# the modules whose code makes the statements: a change to one is a new key
STATEMENT_MODULES = ("language/parser.py", "language/ast_builder.py", "language/syntax.py",
                     "language/expr.py", "language/units.py", "errors.py", "language/sources.py")


@functools.lru_cache(maxsize=1)
def code_key(grammar_key: str) -> str | None:
    """What parsed statements depend on besides the text: the grammar (``grammar_key``, its
    parser's key) and the code that makes them."""
    import hashlib
    import sys
    h = hashlib.sha256(grammar_key.encode())
    h.update(repr(sys.version_info[:2]).encode())
    here = Path(__file__).resolve().parent.parent  # the package root
    try:
        for name in STATEMENT_MODULES:
            h.update(name.encode() + b"\0" + (here / name).read_bytes())
    except OSError:
        return None
    return h.hexdigest()


def store_path(file: str, text: str, grammar_key: str) -> Path | None:
    """Where the statements of ``file`` are kept, if it is one of the library's files."""
    if len(text) > MAX_TEXT:
        return None
    try:
        lib = library_dir().resolve()
        if not (file.startswith("lib/") or Path(file).resolve().is_relative_to(lib)):
            return None
    except (OSError, ValueError, RuntimeError):
        return None
    code = code_key(grammar_key)
    d = cache_subdir("parsed") if code is not None else None
    if d is None:
        return None
    import hashlib
    digest = hashlib.sha256(f"{code}\0{file}\0".encode() + text.encode("utf-8", "surrogatepass"))
    return d / f"{digest.hexdigest()[:40]}.pickle"


def load(path: Path) -> list | None:
    """The statements stored at ``path``, or None (missing, damaged or not a list)."""
    import hashlib
    import pickle
    try:
        data = path.read_bytes()
    except (OSError, ValueError):
        return None
    if not data.startswith(MAGIC):
        return None
    digest, _, payload = data[len(MAGIC):].partition(b"\n")
    if digest != hashlib.sha256(payload).hexdigest().encode():
        return None
    try:
        out = pickle.loads(payload)
    except Exception:  # noqa: BLE001 - whatever a damaged pickle raises: parse instead
        return None
    return out if isinstance(out, list) else None


def store(path: Path, out: list) -> None:
    """Keep ``out`` at ``path``, the oldest files beyond 256 removed; silently skipped when the
    cache cannot be written."""
    import hashlib
    import pickle
    try:
        payload = pickle.dumps(out, protocol=pickle.HIGHEST_PROTOCOL)
    except (pickle.PicklingError, TypeError, RecursionError):
        return
    blob = MAGIC + hashlib.sha256(payload).hexdigest().encode() + b"\n" + payload
    try:
        old = sorted(path.parent.glob("*.pickle"), key=lambda p: p.stat().st_mtime)
    except OSError:
        old = []
    for p in old[: max(0, len(old) - MAX_FILES + 1)]:  # the oldest go
        with contextlib.suppress(OSError):
            p.unlink()
    write_cache_file(path, blob, ".statements.")
