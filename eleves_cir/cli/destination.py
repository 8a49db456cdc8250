"""Where the command line writes: checked before the work starts, and a place to keep a result
whose destination failed at the end.

A destination is checked by doing what the write will do, in its folder: create a temporary
file there and remove it (as :func:`net.atomic_write` creates its temporary file).  This finds a
missing folder, a file in the way, no permission, a read-only file system, whoever runs it
(root is not stopped by permission bits).
"""

from __future__ import annotations

import os
import stat
import tempfile
from pathlib import Path

from ..errors import UsageError


def _why(exc: OSError) -> str:
    return exc.strerror.lower() if exc.strerror else str(exc)


def _probe_folder(folder: Path) -> str | None:
    """None if a file can be created in ``folder``, else why not."""
    try:
        fd, tmp = tempfile.mkstemp(prefix=".eleves-probe.", suffix=".tmp", dir=folder)
    except OSError as exc:
        return f"cannot create a file in the folder '{folder}' ({_why(exc)})"
    except ValueError as exc:  # a NUL in the name
        return str(exc)
    os.close(fd)
    try:
        os.unlink(tmp)
    except OSError:
        pass
    return None


def _folder_problem(folder: Path) -> str | None:
    """Why ``folder`` (which should exist) cannot take a new file, or None."""
    try:
        st = folder.stat()
    except FileNotFoundError:
        return f"the folder '{folder}' does not exist"
    except NotADirectoryError:
        return f"'{_file_ancestor(folder)}' is a file, not a folder"
    except OSError as exc:
        return f"cannot reach the folder '{folder}' ({_why(exc)})"
    except ValueError as exc:
        return str(exc)
    if not stat.S_ISDIR(st.st_mode):
        return f"'{folder}' is a file, not a folder"
    return _probe_folder(folder)


def _file_ancestor(path: Path) -> Path:
    """The first ancestor of ``path`` that exists and is not a folder (for a message)."""
    for p in reversed(path.parents):
        if p.exists() and not p.is_dir():
            return p
    return path


def check_file(path: str | Path, what: str = "the output") -> Path:
    """``path`` can be written as a file: else a one-line ``UsageError`` naming it and why."""
    path = Path(path)
    try:
        st = os.stat(path)
    except (OSError, ValueError):
        st = None
    if st is not None:
        if stat.S_ISDIR(st.st_mode):
            raise UsageError(f"cannot write {what} '{path}': it is a folder",
                             hint=f"give a file name in it, such as '{path / 'result'}' with "
                             "the suffix of its format")
        if not stat.S_ISREG(st.st_mode):
            raise UsageError(f"cannot write {what} '{path}': it is not a regular file (a device, "
                             "a pipe or a socket)")
    problem = _folder_problem(path.parent)
    if problem is not None:
        raise UsageError(f"cannot write {what} '{path}': {problem}",
                         hint=_mkdir_hint(path.parent) if "does not exist" in problem else None)
    return path


def check_folder(path: str | Path, what: str = "the figures") -> Path:
    """``path`` is a folder that can take new files, or one that can be made (its first
    existing ancestor is a writable folder): else a one-line ``UsageError``."""
    path = Path(path)
    p = path
    while True:
        try:
            st = os.stat(p)
        except FileNotFoundError:
            if p.parent == p:
                break
            p = p.parent
            continue
        except (OSError, ValueError) as exc:
            why = _why(exc) if isinstance(exc, OSError) else str(exc)
            if isinstance(exc, NotADirectoryError):
                why = f"'{_file_ancestor(p)}' is a file, not a folder"
            raise UsageError(f"cannot write {what} into '{path}': {why}") from None
        if not stat.S_ISDIR(st.st_mode):
            where = "it" if p == path else f"'{p}'"
            raise UsageError(f"cannot write {what} into '{path}': {where} is a file, not a folder")
        problem = _probe_folder(p)
        if problem is not None:
            raise UsageError(f"cannot write {what} into '{path}': {problem}")
        break
    return path


def _mkdir_hint(folder: Path) -> str:
    return f"make it first (mkdir -p '{folder}'), or write elsewhere"


def keep_path(path: str | Path, suffix: str | None = None) -> Path:
    """A new file in the temporary folder to keep what could not go to ``path``
    (``/tmp/rc_step.k2j4x1.csv`` for ``out/rc_step.csv``); created empty."""
    path = Path(path)
    fd, tmp = tempfile.mkstemp(prefix=f"{path.stem or 'result'}.",
                               suffix=suffix if suffix is not None else path.suffix)
    os.close(fd)
    return Path(tmp)
