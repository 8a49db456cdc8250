"""Generated Python code from expression trees: the reference backend (``--backend numpy``),
and the outputs and full state computed from the samples after any run.

Only indices and numbers reach the generated text (``x[12]``, ``2.5``): no name from the user's
netlist is ever written into code, so nothing in a ``.cir`` can inject code.  The source is
imported from a file under the cache, named by the hash of its text.  The compiled backend's
functions come from the same trees through :mod:`eleves_cir.llvmgen` (native code).
"""

from __future__ import annotations

import hashlib
import importlib.util
import math
import os
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path

from . import expr as E

HELPERS = '''
import math
import numpy as np

def _sign(x):
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)

def _slope(x, xs, ys):
    n = xs.shape[0]
    if n < 2 or x <= xs[0] or x >= xs[n - 1]:
        return 0.0
    lo = 0
    hi = n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xs[mid] <= x:
            lo = mid
        else:
            hi = mid
    return (ys[hi] - ys[lo]) / (xs[hi] - xs[lo])

def _interp(x, xs, ys):
    return np.interp(x, xs, ys)
'''

_MATH = {"sin", "cos", "tan", "atan", "atan2", "asin", "acos", "sinh", "cosh", "exp", "log",
         "log10", "sqrt", "tanh", "floor"}


class CodegenError(ValueError):
    pass


def _num(v: float) -> str:
    if math.isnan(v) or math.isinf(v):
        raise CodegenError(f"non-finite constant {v}")
    return repr(float(v))


def emit(e: E.Expr, places: Mapping[str, int], tables: Mapping[str, int]) -> str:
    """Python text of ``e`` with places as ``x[i]``, time as ``t``, tables as ``TXk``/``TYk``.

    ``if()`` stays lazy (``a if c else b``), so that a guarded ``sqrt`` is never evaluated out of
    its domain.
    """
    if isinstance(e, E.Num):
        # a negative number, -0.0 included, in parentheses: -0.0**x would be -(0.0**x)
        return _num(e.value) if math.copysign(1.0, e.value) > 0 else f"({_num(e.value)})"
    if isinstance(e, E.Sym):
        if e.name == E.TIME:
            return "t"
        if e.name in places:
            return f"x[{places[e.name]}]"
        raise CodegenError(f"unresolved name '{e.name}'")
    if isinstance(e, E.Neg):
        return f"(-{emit(e.a, places, tables)})"
    if isinstance(e, E.Bin):
        a, b = emit(e.a, places, tables), emit(e.b, places, tables)
        if e.op in E.COMPARISONS:
            return f"(1.0 if {a} {e.op} {b} else 0.0)"
        return _arith(e, a, b)
    if isinstance(e, E.Call):
        fn = e.fn
        if fn in E.TABLE_FUNCTIONS:
            head = e.args[0]
            if not isinstance(head, E.Sym) or head.name not in tables:
                raise CodegenError(f"{fn}() of an unknown table")
            k = tables[head.name]
            arg = emit(e.args[1], places, tables)
            f = "_interp" if fn == "lookup" else "_slope"
            return f"{f}({arg}, TX{k}, TY{k})"
        args = [emit(a, places, tables) for a in e.args]
        if fn == "if":
            return f"({args[1]} if {args[0]} != 0.0 else {args[2]})"
        if fn in _MATH:
            return f"math.{fn}({', '.join(args)})"
        if fn == "abs":
            return f"abs({args[0]})"
        if fn == "sign":
            return f"_sign({args[0]})"
        if fn in ("min", "max"):
            return f"{fn}({args[0]}, {args[1]})"
        if fn in ("clamp", "limit"):
            return f"min(max({args[0]}, {args[1]}), {args[2]})"
        if fn == "and":
            return f"(1.0 if ({args[0]} != 0.0 and {args[1]} != 0.0) else 0.0)"
        if fn == "or":
            return f"(1.0 if ({args[0]} != 0.0 or {args[1]} != 0.0) else 0.0)"
        if fn == "not":
            return f"(1.0 if {args[0]} == 0.0 else 0.0)"
        if fn == "step":
            return f"(1.0 if {args[0]} >= 0.0 else 0.0)"
        if fn == "mod":
            return f"np.fmod({args[0]}, {args[1]})"
        raise CodegenError(f"no code for {fn}()")
    raise CodegenError(f"cannot generate code for {e!r}")


def _arith(e: E.Bin, a: str, b: str) -> str:
    """Text of an arithmetic operator whose operands are already written."""
    if e.op == "^":
        if isinstance(e.b, E.Num) and e.b.value == 2:
            return f"({a}*{a})"
        return f"({a}**{b})"
    return f"({a} {e.op} {b})"


def function_source(name: str, assignments: Sequence[tuple[int, E.Expr]],
                    places: Mapping[str, int], tables: Mapping[str, int]) -> str:
    """``def name(x, t, out):`` assigning ``out[k] = expr`` for each (k, expr)."""
    lines = [f"def {name}(x, t, out):"]
    for k, e in assignments:
        lines.append(f"    out[{int(k)}] = {emit(e, places, tables)}")
    lines.append("    return out")
    return "\n".join(lines) + "\n"


def table_source(tables: Sequence[tuple[Sequence[float], Sequence[float]]]) -> str:
    lines = []
    for k, (xs, ys) in enumerate(tables):
        lines.append(f"TX{k} = np.array([{', '.join(_num(v) for v in xs)}])")
        lines.append(f"TY{k} = np.array([{', '.join(_num(v) for v in ys)}])")
    return "\n".join(lines) + "\n"


def cache_dir() -> Path:
    from .paths import cache_root
    p = cache_root()
    p.mkdir(parents=True, exist_ok=True)
    return p


_PRIVATE_DIR: list[Path] = []


def _private_dir() -> Path:
    """A folder of this process for generated modules when the cache cannot take them (a
    read-only home, ELEVES_CACHE naming a file): removed when the process ends."""
    if not _PRIVATE_DIR:
        import atexit
        import shutil
        import tempfile
        d = Path(tempfile.mkdtemp(prefix="eleves-gen-"))
        atexit.register(shutil.rmtree, d, True)
        _PRIVATE_DIR.append(d)
    return _PRIVATE_DIR[0]


def _store_source(name: str, source: str) -> Path:
    """The file holding ``source`` under the cache (written once, atomically), or under the
    process's private folder when the cache cannot be written: a cache is never required."""
    try:
        path = cache_dir() / name
        if not path.exists():
            tmp = path.with_suffix(f".{os.getpid()}.tmp")
            tmp.write_text(source, encoding="utf-8")
            os.replace(tmp, path)
        return path
    except (OSError, ValueError, RuntimeError):  # ValueError: a NUL; RuntimeError: no home
        path = _private_dir() / name
        path.write_text(source, encoding="utf-8")
        return path


def load_module(source: str, tag: str):
    """Import generated ``source`` as a module stored under the cache, named by its hash."""
    digest = hashlib.sha256(source.encode()).hexdigest()[:24]
    modname = f"eleves_gen_{tag}_{digest}"
    if modname in sys.modules:
        return sys.modules[modname]
    path = _store_source(f"{modname}.py", source)
    spec = importlib.util.spec_from_file_location(modname, path)
    assert spec and spec.loader
    mod = importlib.util.module_from_spec(spec)
    sys.modules[modname] = mod
    spec.loader.exec_module(mod)
    return mod
