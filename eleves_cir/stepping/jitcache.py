"""Whether numba's cache holds the stepping kernel, and a word while it compiles.

The stepping kernel (:mod:`eleves_cir.stepping.kernel`) is compiled by numba once per machine and
installation (17-20 s on the 2-core development machine), then loaded from numba's on-disk cache
(under a second).  The first ``elevesc run`` after an install was silent through that compile.
:func:`load_kernel` tells, before importing the kernel, whether numba will find it in its cache,
says so on the given channel when it will not, and after the import says what it cost.

How the cache is read: numba keeps, per cached function, an index file
``kernel.kernel-<line>.py<major><minor><abiflags>.nbi`` in the folder its locator picks (the
``__pycache__`` beside kernel.py when writable, else ``NUMBA_CACHE_DIR`` or the user's cache).
The index is numba's version, then a pickle of (the source file's stamp, {key: data file}); an
entry is usable when the version and the stamp (numba >= 0.57: the SHA-256 of the source) match
and a key was made for this machine's code generator (its ``magic_tuple``: target triple, CPU
name and features).  This is what numba's own ``IndexDataCacheFile._load_index`` checks; the
key's signature and bytecode hash follow from the source, which the stamp covers.  After the
import, the dispatcher's ``stats.cache_misses`` tells for certain whether it compiled.
"""

from __future__ import annotations

import os
import pickle
import sys
import time
from collections.abc import Callable
from pathlib import Path
from types import SimpleNamespace

KERNEL_MODULE = "eleves_cir.stepping.kernel"
KERNEL_FILE = Path(__file__).with_name("kernel.py")
KERNEL_FUNCTION = "kernel"

# where the word goes (the command line sets it: standard error); None: nothing is said
_NOTICE: list[Callable[[str], None]] = []


def set_notice(channel: Callable[[str], None] | None) -> None:
    """Say the words of a first compile (the kernel's, the native loop's) on ``channel``."""
    _NOTICE[:] = [channel] if channel is not None else []


def notice() -> Callable[[str], None] | None:
    """The channel set by :func:`set_notice`, if any."""
    return _NOTICE[0] if _NOTICE else None


BEFORE = ("compiling the stepping kernel (numba does it once after an install, 15-35 s; later runs "
          "load it from its cache) ...")


def _first_line(path: Path, name: str) -> int | None:
    """The line numba names the cache of ``name`` by: the function's ``co_firstlineno``, which
    is its first decorator's line (Python >= 3.8).  A scan of the lines (``ast.parse`` of
    kernel.py takes 80 ms, a tenth of a warm run): the ``def`` at the start of a line and the
    one-line decorators right above it."""
    try:
        lines = path.read_text(encoding="utf-8").splitlines()
    except (OSError, UnicodeDecodeError):
        return None
    for k, line in enumerate(lines):
        if line.startswith(f"def {name}("):
            while k > 0 and lines[k - 1].startswith("@"):
                k -= 1
            return k + 1
    return None


def _locator(path: Path, line: int):
    """numba's cache locator for a function of ``path`` that starts at ``line``, found as numba
    finds it (the first of its locator classes that takes the file)."""
    from numba.core import caching
    stand_in = SimpleNamespace(__code__=SimpleNamespace(co_firstlineno=line),
                               __qualname__=KERNEL_FUNCTION, __name__=KERNEL_FUNCTION)
    impl = getattr(caching, "CacheImpl", None) or getattr(caching, "_CacheImpl", None)  # numba < 0.59
    for cls in getattr(impl, "_locator_classes", ()):
        try:
            loc = cls.from_function(stand_in, str(path))
        except Exception:  # noqa: BLE001 - a locator that cannot read the stand-in: the next
            continue
        if loc is not None:
            return loc
    return None


def _index(path: Path, name: str):
    """(the index file, the locator), or (None, None) when numba has no cache for the file."""
    line = _first_line(path, name)
    if line is None:
        return None, None
    loc = _locator(path, line)
    if loc is None:
        return None, None
    base = (f"{path.stem}.{name}-{loc.get_disambiguator()}.py{sys.version_info[0]}"
            f"{sys.version_info[1]}{getattr(sys, 'abiflags', '')}")
    return Path(loc.get_cache_path()) / f"{base}.nbi", loc


def index_path(path: Path = KERNEL_FILE, name: str = KERNEL_FUNCTION) -> Path | None:
    """Where numba keeps the cache index of the function ``name`` of ``path`` (None when numba
    has no cache for it: no locator takes the file)."""
    return _index(path, name)[0]


def kernel_cached(path: Path = KERNEL_FILE, name: str = KERNEL_FUNCTION) -> bool:
    """Whether importing the kernel will load it from numba's cache rather than compile it."""
    try:
        import numba
        from numba.core.registry import cpu_target
        index, loc = _index(path, name)
        if index is None or not index.is_file():
            return False
        with open(index, "rb") as f:
            version = pickle.load(f)
            data = f.read()
        if version != numba.__version__:
            return False
        stamp, overloads = pickle.loads(data)
        if stamp != loc.get_source_stamp() or not overloads:
            return False
        magic = cpu_target.target_context.codegen().magic_tuple()
        return any(isinstance(k, tuple) and len(k) > 1 and k[1] == magic for k in overloads)
    except Exception:  # noqa: BLE001 - an unreadable or foreign index: numba compiles
        return False


def _loaded() -> bool:
    return KERNEL_MODULE in sys.modules


def _import_kernel():
    import importlib
    return importlib.import_module(KERNEL_MODULE)


def _compiled(module) -> bool:
    """Whether loading ``module`` compiled its kernel (a cache miss) rather than loading it."""
    stats = getattr(getattr(module, KERNEL_FUNCTION, None), "stats", None)
    return bool(stats is not None and sum(stats.cache_misses.values()))


def load_kernel(notice: Callable[[str], None]) -> None:
    """Import the stepping kernel; when numba's cache does not hold it, say so through
    ``notice`` before the compile, and afterwards what it took and whether later runs load it.
    Nothing is said when the kernel is already imported or loads from the cache."""
    if _loaded():
        return
    cached = kernel_cached()
    if not cached:
        notice(BEFORE)
    t0 = time.perf_counter()
    module = _import_kernel()
    took = time.perf_counter() - t0
    if not _compiled(module):
        if not cached:
            notice(f"loaded the stepping kernel in {took:.1f} s")
        return
    if kernel_cached():
        notice(f"compiled the stepping kernel once in {took:.1f} s; later runs load it")
    else:
        where = index_path()
        notice(f"compiled the stepping kernel in {took:.1f} s; numba could not keep it in its "
               f"cache ({where.parent if where else 'no cache folder'}"
               f"{'' if where is None or os.access(where.parent, os.W_OK) else ': not writable'}"
               "), so every run compiles it (NUMBA_CACHE_DIR names a writable folder)")
