"""Generated Python code from expression trees: the reference backend (``--backend numpy``),
and the outputs and full state computed from the samples after any run.

The trees are lowered first (:mod:`eleves_cir.codegen.lowering`: one operation per distinct
sub-expression, ``if()`` lazy); this module prints that list, one line per operation, with the
Python text of each function from its row of :data:`eleves_cir.language.expr.TABLE`.

Only indices and numbers reach the generated text (``x[12]``, ``2.5``): no name from the user's
netlist is ever written into code, so nothing in a ``.cir`` can inject code.  The source is
imported from a file under the cache, named by the hash of its text.  The compiled backend's
functions come from the same trees through :mod:`eleves_cir.codegen.llvm` (native code).
"""

from __future__ import annotations

import hashlib
import importlib.util
import math
import os
import sys
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path

from ..language import expr as E
from . import lowering as L
from .lowering import CodegenError as CodegenError  # raised here, and by the lowering

HELPERS = '''
import math
import numpy as np

def _sign(x):
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)

# the slope of a table: expr.table_slope, one definition for both
from eleves_cir.language.expr import table_slope

def _slope(x, xs, ys):
    return table_slope(xs, ys, x)

def _interp(x, xs, ys):
    return np.interp(x, xs, ys)
'''


def _num(v: float) -> str:
    if math.isnan(v) or math.isinf(v):
        raise CodegenError(f"non-finite constant {v}")
    return repr(float(v))


def _const(v: float) -> str:
    # a negative number, -0.0 included, in parentheses: -0.0**x would be -(0.0**x)
    return _num(v) if math.copysign(1.0, v) > 0 else f"({_num(v)})"


def program_source(name: str, prog: L.Program) -> str:
    """``def name(x, t, out):`` computing the operations of ``prog`` in order, one line each.

    Each operation is the Python template of its row of :data:`eleves_cir.language.expr.TABLE` with its
    operands as ``v<i>`` variables; a constant is written inline, ``x[j]`` inline where it is
    read once and loaded into a variable at the start otherwise.  A region (``when c`` ...
    ``end``) becomes ``g<i> = <its guard>`` and ``if g<i>:`` blocks: the guard of a nested region
    is the conjunction of its own test and its parent's guard, so the code is never more than two
    blocks deep, however deep the ``if()`` nest (CPython refuses 100 levels of indentation and 200
    of parentheses).  The operations whose operands are inside a region (the ``if()`` itself) then
    read them only when the region ran, as their templates are lazy too: ``(v5 if v3 != 0.0 else
    v7)`` reads v5 only when v3 != 0.0."""
    ops = prog.ops
    uses = prog.uses()
    table = E.TABLE
    ref: list[str] = [""] * len(ops)
    head = [f"def {name}(x, t, out):"]
    for i, op in enumerate(ops):
        if op.code == L.CONST:
            ref[i] = _const(op.value)  # type: ignore[arg-type]
        elif op.code == L.PARAM:
            ref[i] = f"p{int(op.value)}"  # type: ignore[arg-type]
        elif op.code == L.TIME:
            ref[i] = "t"
        elif op.code == L.LOAD:
            if uses[i] > 1:
                ref[i] = f"v{i}"
                head.append(f"    v{i} = x[{int(op.value)}]")  # type: ignore[arg-type]
            else:
                ref[i] = f"x[{int(op.value)}]"  # type: ignore[arg-type]
        elif op.code not in (L.STORE, L.WHEN, L.END):
            ref[i] = f"v{i}"
    body: list[str] = []
    guards: list[str] = []  # the guard variables of the open regions
    block = ""              # the guard of the ``if`` block the last line went into
    for i, op in enumerate(ops):
        code = op.code
        if code in L.LEAVES:
            continue
        if code == L.WHEN:
            test = f"{ref[op.args[0]]} {'!=' if op.value else '=='} 0.0"
            g = f"g{i}"
            body.append(f"    {g} = {test}" if not guards else f"    {g} = {guards[-1]} and {test}")
            guards.append(g)
            block = ""
            continue
        if code == L.END:
            guards.pop()
            continue
        if code == L.STORE:
            line = f"out[{int(op.value)}] = {ref[op.args[0]]}"  # type: ignore[arg-type]
        else:
            f = table[code]
            if not f.python:
                raise CodegenError(f"no code for {code}()")
            line = f"v{i} = " + f.python.format(*[ref[a] for a in op.args], k=op.value)
        if guards:
            if block != guards[-1]:
                block = guards[-1]
                body.append(f"    if {block}:")
            body.append(f"        {line}")
        else:
            block = ""
            body.append(f"    {line}")
    return "\n".join(head + body + ["    return out"]) + "\n"


def function_source(name: str, assignments: Sequence[tuple[int, E.Expr]],
                    places: Mapping[str, int], tables: Mapping[str, int],
                    params: Callable[[E.Num], int] | None = None) -> str:
    """``def name(x, t, out):`` assigning ``out[k] = expr`` for each (k, expr), from their
    lowering (:func:`eleves_cir.codegen.lowering.lower`); ``params``: the index of a run-time
    number in the parameter vector (it reads the variable ``p<k>``, see :func:`module_source`)."""
    return program_source(name, L.lower(assignments, places, tables, params=params))


def module_source(functions: Sequence[tuple[str, Sequence[tuple[int, E.Expr]]]],
                  places: Mapping[str, int],
                  tables: Sequence[tuple[Sequence[float], Sequence[float]]],
                  table_index: Mapping[str, int],
                  params: Callable[[E.Num], int] | None = None) -> tuple[str, int]:
    """The source of a module of generated functions, and the length of its parameter vector.

    Without run-time numbers the functions are defined at module level.  With them (``params``),
    the module defines ``_bind(P)``, which returns the functions (a tuple, in the order of
    ``functions``: the generated text holds no string) reading the numbers of the vector P
    (floats) as closure variables ``p<k>``: one module serves every value of the parameters,
    each call of ``_bind`` a set of functions of its own values."""
    src = HELPERS + table_source(tables)
    progs = [(name, L.lower(assign, places, table_index, params=params)) for name, assign in functions]
    n_params = max([prog.p_len for _, prog in progs] + [0])
    if not n_params:
        for name, prog in progs:
            src += "\n" + program_source(name, prog)
        return src, 0
    used = sorted({int(op.value) for _, prog in progs for op in prog.ops  # type: ignore[arg-type]
                   if op.code == L.PARAM})
    body = ["", "def _bind(P):"] + [f"    p{k} = P[{k}]" for k in used]
    for name, prog in progs:
        body += ["    " + line if line else line for line in program_source(name, prog).splitlines()]
    body.append("    return (" + "".join(f"{name}, " for name, _ in progs) + ")")
    return src + "\n".join(body) + "\n", n_params


def table_source(tables: Sequence[tuple[Sequence[float], Sequence[float]]]) -> str:
    lines = []
    for k, (xs, ys) in enumerate(tables):
        lines.append(f"TX{k} = np.array([{', '.join(_num(v) for v in xs)}])")
        lines.append(f"TY{k} = np.array([{', '.join(_num(v) for v in ys)}])")
    return "\n".join(lines) + "\n"


def cache_dir() -> Path:
    from ..paths import cache_root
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
