"""The compile cache: a second ``check``, ``run`` or ``compile`` of an unchanged netlist loads
the compiled result instead of compiling it again (as ccache does for C, or lark's ``cache=``
for its parsers).

Where: ``ELEVES_CACHE/compiled`` (:func:`eleves_cir.paths.cache_subdir`), one file an entry,
written atomically; when that folder cannot be made there is no caching, and never an error.
``ELEVES_NO_COMPILE_CACHE=1`` switches the cache off.  Only the command line uses it
(:func:`compile_cached`); the Python API's :func:`~eleves_cir.compiler.passes.compile_file`
always compiles.

The key of an entry is the SHA-256 of:

- a format version (:data:`MAGIC`);
- the compiler's fingerprint (:func:`compiler_fingerprint`): the contents of every ``.py`` file
  of the package, the grammar's ``.lark`` files, the package's version, Python's version, and
  the ``version.py`` of numpy and scipy (the structural analysis that ``check`` keeps is
  theirs).  It costs 2-3 ms a process (measured warm: the 55 files, 0.9 MB, walked, read and
  hashed in 1.2 ms; ``pathlib``'s ``rglob`` took 7 ms), so it is the files' contents, not
  their modification times;
- the current folder and the top-level file as given (the diagnostics name files by their path
  relative to the current folder), its resolved path and its bytes;
- the include search path (the ``-I`` folders, ``$ELEVES_PATH``, the library), each as given and
  resolved.

An entry holds a MANIFEST, then the payload.  The manifest is everything else the compile read
(:class:`eleves_cir.language.sources.ReadLog`): each file read (the includes, the library's
files, the CSV files of ``.table`` statements) with the SHA-256 of its bytes; each candidate
looked for and not found before the file used (an include's earlier folders on the search path,
the first place a table's CSV file is looked for), which must still be absent; each include
found, with the file it resolved to.  A lookup re-hashes those files and re-checks those
absences: any difference is a miss, and the compile runs again and replaces the entry.  The
payload is the :class:`~eleves_cir.compiler.result.Compiled` result (net, instances, warnings)
and, once ``elevesc check`` has passed on it, what the structural analysis and the index
reduction found (:class:`~eleves_cir.compiler.result.CheckSummary`), pickled.

Only successful compiles are stored: a failing one raises as without the cache and stores
nothing.  A damaged, unreadable or other-version entry is a quiet miss.  At most
:data:`MAX_ENTRIES` entries are kept, the least recently used removed first.  The module is
light: a hit imports no parser (lark), no compiler pass and no numpy or scipy (the paper EV's
hit: 15 ms, its entry 136 kB; a warm ``elevesc check`` 0.08 s against 0.34 s cold on rc_step).
The entries are pickles, trusted as the user's own files (as the library's stored statements
and the stored parser are): the folder is the user's cache, written with the user's permissions.
"""

from __future__ import annotations

import contextlib
import functools
import hashlib
import os
import sys
from dataclasses import dataclass
from pathlib import Path

from .. import paths
from .result import CheckSummary, Compiled

MAGIC = b"eleves-cir compiled 1\n"
MAX_ENTRIES = 256
DISABLE = "ELEVES_NO_COMPILE_CACHE"


def enabled() -> bool:
    """False when ``ELEVES_NO_COMPILE_CACHE`` is set (to anything but ``0`` or nothing)."""
    return os.environ.get(DISABLE, "") in ("", "0")


def _package_files() -> list[tuple[str, str]]:
    """(name, path) of every ``.py`` file of the package and of the grammar's ``.lark`` files,
    in a fixed order."""
    pkg = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    out = []
    for folder, dirs, files in os.walk(pkg):
        dirs[:] = sorted(d for d in dirs if d != "__pycache__")
        rel = os.path.relpath(folder, pkg)
        out += [(os.path.join(rel, f), os.path.join(folder, f)) for f in sorted(files)
                if f.endswith(".py")]
    grammar = str(paths.grammar_dir())
    with contextlib.suppress(OSError):
        out += [("grammar/" + f, os.path.join(grammar, f)) for f in sorted(os.listdir(grammar))
                if f.endswith(".lark")]
    return out


@functools.lru_cache(maxsize=1)
def compiler_fingerprint() -> str | None:
    """What every compiled result depends on besides its files: the compiler's code and grammar
    (their contents), the package's and Python's versions, and numpy's and scipy's versions
    (their ``version.py``, found without importing them).  None when a file cannot be read."""
    import importlib.util

    from .. import __version__
    h = hashlib.sha256(MAGIC)
    h.update(f"{__version__}\0{sys.version}\0".encode())
    try:
        for name, path in _package_files():
            with open(path, "rb") as f:
                h.update(name.encode() + b"\0" + f.read() + b"\0")
        for mod in ("numpy", "scipy"):
            spec = importlib.util.find_spec(mod)
            origin = spec.origin if spec is not None else None
            version = os.path.join(os.path.dirname(origin), "version.py") if origin else None
            if version and os.path.isfile(version):
                with open(version, "rb") as f:
                    h.update(mod.encode() + b"\0" + f.read() + b"\0")
            else:
                h.update(mod.encode() + b"\0" + str(origin).encode() + b"\0")
    except (OSError, ImportError, ValueError):
        return None
    return h.hexdigest()


def entry_key(path: str | Path, search_path: list[Path]) -> str | None:
    """The key of the entry of ``path`` compiled with the ``-I`` folders ``search_path``, or
    None (no fingerprint, or the file cannot be read: then the compile says why)."""
    from ..language.includes import default_search_path
    fingerprint = compiler_fingerprint()
    if fingerprint is None:
        return None
    try:
        with open(path, "rb") as f:
            data = f.read()
        search = [(os.fspath(d), os.path.realpath(d)) for d in
                  [*search_path, *default_search_path()]]
        where = (os.getcwd(), os.fspath(path), os.path.realpath(path), search)
    except (OSError, ValueError):
        return None
    h = hashlib.sha256(MAGIC + fingerprint.encode() + b"\0")
    h.update(repr(where).encode("utf-8", "surrogatepass") + b"\0")
    h.update(data)
    return h.hexdigest()


# the manifest: (files read -> SHA-256, candidates that must stay absent, includes -> resolved)
Manifest = tuple[dict[str, str], tuple[str, ...], dict[str, str]]


def _manifest_holds(manifest: Manifest) -> bool:
    """The files of ``manifest`` are as they were when it was made."""
    read, absent, found = manifest
    for p, digest in read.items():
        try:
            with open(p, "rb") as f:
                if hashlib.sha256(f.read()).hexdigest() != digest:
                    return False
        except (OSError, ValueError):
            return False
    if any(os.path.isfile(p) for p in absent):
        return False
    return all(os.path.realpath(p) == real for p, real in found.items())


def _read_entry(file: Path, key: str) -> tuple[Manifest, Compiled, CheckSummary | None] | None:
    """The entry stored at ``file`` for ``key`` if it is intact and its manifest holds, else
    None (missing, damaged, another version or key, stale)."""
    import io
    import pickle
    try:
        with open(file, "rb") as f:
            data = f.read()
    except (OSError, ValueError):
        return None
    head = MAGIC + key.encode() + b"\n"
    if not data.startswith(head):
        return None
    digest, _, payload = data[len(head):].partition(b"\n")
    if digest != hashlib.sha256(payload).hexdigest().encode():
        return None
    try:
        stream = io.BytesIO(payload)
        manifest = pickle.load(stream)  # the manifest first: a stale entry unpickles no net
        if not _manifest_holds(manifest):
            return None
        compiled, check = pickle.load(stream)
    except Exception:  # noqa: BLE001 - whatever a damaged pickle raises: compile instead
        return None
    if not isinstance(compiled, Compiled) or not (check is None or isinstance(check, CheckSummary)):
        return None
    return manifest, compiled, check


@dataclass
class Entry:
    """One compile's result, from the cache or just compiled (``file`` None: not cached)."""

    compiled: Compiled
    check: CheckSummary | None = None
    file: Path | None = None
    key: str = ""
    manifest: Manifest | None = None

    def store(self) -> None:
        """Write the entry (atomically; quietly skipped when it cannot be written)."""
        import pickle
        if self.file is None or self.manifest is None:
            return
        try:
            payload = (pickle.dumps(self.manifest, protocol=pickle.HIGHEST_PROTOCOL)
                       + pickle.dumps((self.compiled, self.check), protocol=pickle.HIGHEST_PROTOCOL))
        except (pickle.PicklingError, TypeError, AttributeError, RecursionError):
            return
        _evict(self.file.parent)
        blob = MAGIC + self.key.encode() + b"\n" + hashlib.sha256(payload).hexdigest().encode()
        paths.write_cache_file(self.file, blob + b"\n" + payload, ".compiled.")

    def remember_check(self, summary: CheckSummary) -> None:
        """Keep what ``elevesc check`` found on this net in the entry, for the next check."""
        self.check = summary
        self.store()


def _evict(folder: Path) -> None:
    """Make room for one entry: the least recently used beyond :data:`MAX_ENTRIES` go."""
    try:
        old = sorted(folder.glob("*.pickle"), key=lambda p: p.stat().st_mtime)
    except OSError:
        return
    for p in old[: max(0, len(old) - MAX_ENTRIES + 1)]:
        with contextlib.suppress(OSError):
            p.unlink()


def lookup(path: str | Path, search_path: list[Path] | None = None) -> Entry:
    """The compiled ``path`` (with the ``-I`` folders ``search_path``): the cache's entry when
    one holds, else compiled (:func:`~eleves_cir.compiler.passes.compile_file`) and stored.
    A compile error raises :class:`~eleves_cir.errors.ModelError` and stores nothing."""
    search = list(search_path or [])
    folder = paths.cache_subdir("compiled") if enabled() else None
    key = entry_key(path, search) if folder is not None else None
    if folder is None or key is None:
        return Entry(_compile(path, search))
    file = folder / f"{key}.pickle"
    hit = _read_entry(file, key)
    if hit is not None:
        manifest, compiled, check = hit
        _quote_from_disk(compiled)
        with contextlib.suppress(OSError):
            os.utime(file)  # recently used: evicted last
        return Entry(compiled, check, file, key, manifest)
    from ..language.sources import recording
    with recording() as log:
        compiled = _compile(path, search)
    entry = Entry(compiled, None, file, key, (dict(log.read), tuple(log.absent), dict(log.found)))
    entry.store()
    return entry


def _quote_from_disk(compiled: Compiled) -> None:
    """The warnings of a hit quote their lines from the files, which the manifest has just
    checked: not from a text this process may have kept of another version of a file."""
    from ..errors import SourceRegistry
    for d in compiled.warnings + compiled.analysis_warnings:
        if d.span is not None:
            SourceRegistry.forget(d.span.file)


def _compile(path: str | Path, search: list[Path]) -> Compiled:
    from .passes import compile_file
    return compile_file(path, search)


def compile_cached(path: str | Path, search_path: list[Path] | None = None) -> Compiled:
    """:func:`~eleves_cir.compiler.passes.compile_file` through the compile cache (the command
    line's compile: ``run``, ``op``, ``compile``, ``check``, ``sweep``...)."""
    return lookup(path, search_path).compiled
