"""Where the grammar and the component library live, in a checkout and in an installed wheel."""

from __future__ import annotations

from pathlib import Path

_PKG = Path(__file__).resolve().parent


def _first(*candidates: Path) -> Path:
    for c in candidates:
        if c.exists():
            return c
    return candidates[0]


def grammar_dir() -> Path:
    """``grammar/`` of the checkout, or its copy inside the installed package."""
    return _first(_PKG / "_data" / "grammar", _PKG.parent / "grammar")


def library_dir() -> Path:
    """``netlists/lib`` of the checkout, or its copy inside the installed package."""
    return _first(_PKG / "_data" / "lib", _PKG.parent / "netlists" / "lib")


def cache_root() -> Path:
    """The project's cache directory, not created here: ``ELEVES_CACHE`` if set, else
    ``$XDG_CACHE_HOME/eleves-cir``, else ``~/.cache/eleves-cir``."""
    import os
    base = os.environ.get("ELEVES_CACHE")
    if not base:
        xdg = os.environ.get("XDG_CACHE_HOME")
        if not xdg:
            try:
                xdg = os.path.join(Path.home(), ".cache")
            except (RuntimeError, KeyError):  # no home directory to be found
                import tempfile
                xdg = tempfile.gettempdir()
        base = os.path.join(xdg, "eleves-cir")
    return Path(base)


def cache_subdir(name: str) -> Path | None:
    """``cache_root() / name``, created if needed, or None when it cannot be (a read-only home,
    a file in the way, ...): a cache is an optimisation, and its absence is never an error."""
    d = cache_root() / name
    try:
        d.mkdir(parents=True, exist_ok=True)
    except (OSError, ValueError):  # ValueError: a NUL in ELEVES_CACHE
        return None
    return d if d.is_dir() else None


def write_cache_file(path: Path, data: bytes, prefix: str) -> None:
    """Write a cache file atomically (a temporary file in its folder, then a rename), quietly:
    a cache that cannot be written is no error, the work is just done again next time."""
    import contextlib
    import os
    import tempfile
    tmp = None
    try:
        fd, tmp = tempfile.mkstemp(prefix=prefix, dir=path.parent)
        with os.fdopen(fd, "wb") as f:
            f.write(data)
        os.replace(tmp, path)
        tmp = None
    except OSError:
        pass
    finally:
        if tmp is not None:
            with contextlib.suppress(OSError):
                os.unlink(tmp)
