"""Metrics: figures of merit of a run, computed from its result.

A metric is an expression of the netlist's own language (parsed into a tree by
:func:`eleves_cir.language.parser.parse_metric`, never evaluated as text) over the result's
columns, with *reductions* that take a column, a series over time, to one number:

============================  ==================================================================
``final(x)``, ``initial(x)``  the last, the first sample
``max(x)``, ``min(x)``        the largest, the smallest sample
``mean(x)``                   the time-weighted mean: ``integral(x) / (t1 - t0)``
``rms(x)``                    the time-weighted root mean square: ``sqrt(integral(x^2) / (t1 - t0))``
``integral(x)``               ∫ x dt [unit of x · s]
``at(x, t)``                  the value at time ``t``
``time_to(x, level)``         the first time ``x`` reaches ``level`` [s]
============================  ==================================================================

Each but ``at`` takes an optional window after its own arguments, ``(x, t0, t1)`` or
``time_to(x, level, t0, t1)``: the series from ``t0`` to ``t1`` [s] only.  ``x`` is any
expression of the columns (``max(abs(ia1))``, ``integral(P_batt)/3600``); the window, the time
and the level are numbers, the net's parameters or other reductions (``time_to(vx, 0.9*final(vx))``).
Outside a reduction a metric holds numbers, parameters and reductions only: a column there (``vx``
alone) has no single value and is refused, as is an unknown name or function, with its position.
``max`` and ``min`` of two arguments are the language's functions of two values (``max(a, b)``).

How a series is read: the result's samples ``(t_k, x_k)`` joined by straight lines, the
function the trapezoidal rule integrates exactly; a window's ends are interpolated on it, so a
window need not fall on samples.  ``time_to`` finds the first sample at which ``x`` has reached
the level from the side it started on, and interpolates linearly between it and the sample
before.  A metric that a run does not define is NaN, never an error: a level never reached, a
window outside the run's time span (a run stopped early), a NaN sample, a division by zero.

A reduction sees the recorded samples only, so ``integral`` and ``mean`` of a column that varies
faster than the output interval are only as good as that interval: on the traction EV
(netlists/ev_traction.cir) the energy ``integral(P_batt)`` over 35 s is 4 % off with the
netlist's 10 ms interval and within 0.2 % of the 0.1 ms samples with ``--interval 1m`` (the
stepping is the same).  An energy that must be exact is best integrated by the net as a state
(``.state e = 0``, ``der(e) = P``) and read with ``final(e)``, as eleves_cir/results/summary.py advises.

The values are those of NumPy's float64 operations on the columns, in the same order in every
process: a sweep's row and ``elevesc run --summary`` of the same values give the same bits.
"""

from __future__ import annotations

import math
import re
from collections.abc import Collection, Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from ..errors import Diagnostic, ModelError, SourceRegistry, UsageError, did_you_mean
from ..language import expr as E

TIME_TOLERANCE = 1e-9  # relative to the run's span: a window end this close to it is the end
# columns of a study's table that a metric's name may not take
RESERVED = ("run_id", "model", "status", "steps", "wall_s", "time")
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_]*")


@dataclass(frozen=True)
class Metric:
    """A named figure of merit: ``expr`` (with reductions), its unit if known, and where it was
    written (``--metric t5`` or ``file:line``) for the messages."""

    name: str
    expr: E.Expr
    unit: str | None = None
    where: str = ""

    @property
    def text(self) -> str:
        """The canonical text of the expression (as the ``.net`` writes it)."""
        return E.to_text(self.expr)


# ---------------------------------------------------------------------------------------------
# reading

def parse_option(item: str, option: str = "--metric") -> Metric:
    """``NAME=EXPR`` or ``NAME=EXPR [UNIT]`` of the command line; errors at the position in the
    expression (``--metric t5:1:9: error: ...``, the text quoted with a caret): UsageError."""
    from ..language.parser import parse_metric
    name, eq, text = item.partition("=")
    name = name.strip()
    if not eq or not name or not text.strip():
        raise UsageError(f"{option} '{item}': write NAME=EXPR, for instance "
                         "t5='time_to(vx, 5)'")
    if not _NAME.fullmatch(name):
        raise UsageError(f"{option} '{item}': a metric's name is a plain name (letters, digits, "
                         f"'_'), not '{name}'")
    if name in RESERVED:
        raise UsageError(f"{option} {name}: '{name}' is a column of the study's table",
                         hint="give the metric another name")
    unit = None
    m = re.fullmatch(r"(.*?)\s*\[([^\[\]]*)\]\s*", text, re.S)
    if m:
        text, unit = m.group(1), m.group(2).strip() or None
    text = text.strip()
    where = f"{option} {name}"
    SourceRegistry.add(where, text)
    try:
        tree = parse_metric(text, where)
    except ModelError as exc:  # the parser's diagnostics, as a usage error (exit status 2)
        raise UsageError(list(exc.diagnostics)) from None
    return Metric(name, _constants(tree), unit, where)


def from_net(net) -> list[Metric]:
    """The metrics a net carries (its ``.metric`` lines)."""
    return [Metric(m.name, m.expr, m.unit, m.origin or "") for m in net.metrics]


def _constants(e: E.Expr) -> E.Expr:
    """``pi`` and ``e_`` as numbers, then folded (as the compiler resolves them)."""
    return E.substitute(e, lambda s: E.Num(E.CONSTANTS[s.name], span=s.span)
                        if s.name in E.CONSTANTS else None)


def result_columns(net) -> list[str]:
    """The columns of a run's result: ``time``, then the outputs (every place when there are
    none), as :func:`eleves_cir.stepping.solver.simulate` makes them."""
    if net.outputs:
        return ["time"] + [o.name for o in net.outputs]
    return ["time"] + sorted(p.name for p in net.places)


# ---------------------------------------------------------------------------------------------
# checking

def check(expr: E.Expr, columns: Collection[str], params: Collection[str],
          tables: Collection[str] = (), what: str = "metric") -> list[Diagnostic]:
    """What is wrong with a metric's expression, each at its position: an unknown name or
    function, a column outside a reduction, a reduction with the wrong arguments, der(), a
    window whose ends are numbers in the wrong order.  ``columns`` are the result's (``time``
    included), ``params`` the net's parameters."""
    out: list[Diagnostic] = []
    columns = set(columns) | {E.TIME}
    params = set(params)
    tables = set(tables)

    def visit(e: E.Expr, series: bool) -> None:
        stack = [(e, series)]
        while stack:
            n, ser = stack.pop()
            if isinstance(n, E.Num):
                continue
            if isinstance(n, E.Sym):
                name = n.name
                if name in columns and name not in params:
                    if not ser:
                        out.append(Diagnostic(
                            f"{what}: the column '{name}' stands outside a reduction (a series "
                            "has no single value)", n.span,
                            f"reduce it to a number: final({name}), max({name}), "
                            f"mean({name}), at({name}, t), time_to({name}, level)"))
                elif name not in params and name not in E.CONSTANTS:
                    kind = "column or parameter" if ser else "parameter"
                    pool = (columns | params) if ser else (params | columns)
                    out.append(Diagnostic(f"{what}: unknown {kind} '{name}'", n.span,
                                          did_you_mean(name, pool)
                                          or _column_list(columns)))
                continue
            if isinstance(n, E.Neg):
                stack.append((n.a, ser))
                continue
            if isinstance(n, E.Bin):
                stack.append((n.b, ser))
                stack.append((n.a, ser))
                continue
            if not isinstance(n, E.Call):
                continue
            if E.is_reduction(n):
                counts = E.REDUCTIONS[n.fn]
                if len(n.args) not in counts:  # the parser says so first; a tree made in code
                    out.append(Diagnostic(f"{what}: {n.fn}() takes "
                                          f"{' or '.join(map(str, counts))} arguments, "
                                          f"{len(n.args)} given", n.span))
                    continue
                stack.append((n.args[0], True))
                stack.extend((a, False) for a in n.args[1:])
                window = n.args[-2:] if len(n.args) == max(counts) and len(counts) > 1 else ()
                if (len(window) == 2 and all(isinstance(a, E.Num) for a in window)
                        and window[1].value < window[0].value):
                    out.append(Diagnostic(f"{what}: {n.fn}(): the window ends before it starts "
                                          f"(t0 = {window[0].value:g} s, t1 = "
                                          f"{window[1].value:g} s)", window[1].span or n.span,
                                          "write the window (x, t0, t1) with t0 <= t1"))
                continue
            if n.fn == "der":
                out.append(Diagnostic(f"{what}: der() has no meaning in a metric", n.span,
                                      "a metric reads the result's columns: output the "
                                      "derivative (a '.var' equal to der(...) in an equation, "
                                      "and its '.output'), or write its integral"))
                continue
            if n.fn not in E.FUNCTIONS or n.fn == "lookup_slope":
                out.append(Diagnostic(f"{what}: unknown function '{n.fn}'", n.span,
                                      did_you_mean(n.fn, [*E.FUNCTIONS, *E.REDUCTIONS])))
                continue
            if n.fn in E.TABLE_FUNCTIONS:
                head = n.args[0] if n.args else None
                if not (isinstance(head, E.Sym) and head.name in tables):
                    out.append(Diagnostic(f"{what}: {n.fn}(): the first argument must name a "
                                          "table of the net", getattr(head, "span", None) or n.span,
                                          did_you_mean(getattr(head, "name", ""), tables)))
                stack.extend((a, ser) for a in n.args[1:])
                continue
            stack.extend((a, ser) for a in n.args)

    visit(expr, False)
    return out


def _column_list(columns: set[str]) -> str:
    names = sorted(columns - {E.TIME})
    shown = ", ".join(names[:12]) + (", ..." if len(names) > 12 else "")
    return f"the result's columns: time, {shown}" if names else "the result has only 'time'"


def check_metrics(metrics: Iterable[Metric], net, where: str | None = None) -> list[Diagnostic]:
    """:func:`check` of each metric against ``net`` (its result's columns, its parameters and
    tables).  A metric read from a ``.net`` has positions in its one field only: its errors are
    given at its origin line (``where``: the model's name, for the messages)."""
    columns = result_columns(net)
    params = [p.name for p in net.params]
    tables = [t.name for t in net.tables]
    out = []
    for m in metrics:
        what = f"metric '{m.name}'" + (f" of {where}" if where else "")
        for d in check(m.expr, columns, params, tables, what):
            if not m.where.startswith("--"):  # read from a .net: its .cir line, not the field's
                d = Diagnostic(f"{d.message} (at {m.where or 'the .net'})", None, d.hint)
            out.append(d)
    return out


# ---------------------------------------------------------------------------------------------
# units

def unit_of(m: Metric, column_units: Mapping[str, str]) -> str | None:
    """The metric's unit: as written (``[s]``), else what its form tells: a reduction of one
    column has the column's unit (``integral``: times s), ``time_to`` is in s; else None."""
    if m.unit:
        return m.unit
    e = m.expr
    while isinstance(e, E.Neg):
        e = e.a
    if not E.is_reduction(e):
        return None
    if e.fn == "time_to":
        return "s"
    x = e.args[0]
    u = column_units.get(x.name) if isinstance(x, E.Sym) else None
    if u is None:
        return None
    if e.fn == "integral":
        return {"W": "J", "A": "C", "1": "s", "m/s": "m"}.get(u, f"{u}*s")
    return u


# ---------------------------------------------------------------------------------------------
# values

def evaluate(m: Metric | E.Expr, result, params: Mapping[str, float] | None = None,
             tables: Mapping[str, tuple] | None = None) -> float:
    """The value of a metric on ``result`` (a :class:`~eleves_cir.stepping.solver.Result`);
    ``params``: the values of the net's parameters in that run; ``tables``: name -> (xs, ys).
    NaN where the run does not define it (see the module's docstring)."""
    expr = m.expr if isinstance(m, Metric) else m
    t = np.asarray(result.columns["time"], dtype=np.float64)
    env = _Env(result.columns, t, dict(params or {}), dict(tables or {}))
    with np.errstate(all="ignore"):
        try:
            v = env.value(expr, False)
        except _Undefined:
            return math.nan
    v = np.asarray(v, dtype=np.float64)
    if v.ndim != 0:  # check() refuses a series outside a reduction; a tree made in code
        raise ValueError("a metric's value is a series, not a number")
    return float(v)


def evaluate_all(metrics: Iterable[Metric], result, params: Mapping[str, float] | None = None,
                 tables: Mapping[str, tuple] | None = None) -> dict[str, float]:
    """Name -> value of each metric (in their order)."""
    return {m.name: evaluate(m, result, params, tables) for m in metrics}


class _Undefined(Exception):
    """The run does not define the metric (its value is NaN)."""


def _where(c, a, b):
    return np.where(np.asarray(c) != 0, a, b)


def _min(a, b):  # the language's min: b if b < a else a (a NaN in b gives a), as the kernels
    return np.where(np.asarray(b) < a, b, a)


def _max(a, b):
    return np.where(np.asarray(b) > a, b, a)


def _f(x) -> np.ndarray:
    return np.asarray(x, dtype=np.float64) * 1.0


# elementwise values of the language's functions, as the generated code gives them
_ELEMENTWISE = {
    "sin": np.sin, "cos": np.cos, "tan": np.tan, "atan": np.arctan, "atan2": np.arctan2,
    "asin": np.arcsin, "acos": np.arccos, "sinh": np.sinh, "cosh": np.cosh, "exp": np.exp,
    "log": np.log, "log10": np.log10, "sqrt": np.sqrt, "tanh": np.tanh,
    "floor": lambda a: np.floor(a) + 0.0, "abs": np.abs,
    "sign": lambda a: np.where(np.asarray(a) > 0, 1.0, np.where(np.asarray(a) < 0, -1.0, 0.0)),
    "step": lambda a: np.where(np.asarray(a) >= 0, 1.0, 0.0),
    "min": _min, "max": _max,
    "clamp": lambda x, lo, hi: _min(_max(x, lo), hi), "limit": lambda x, lo, hi: _min(_max(x, lo), hi),
    "mod": np.fmod, "if": _where,
    "and": lambda a, b: np.where((np.asarray(a) != 0) & (np.asarray(b) != 0), 1.0, 0.0),
    "or": lambda a, b: np.where((np.asarray(a) != 0) | (np.asarray(b) != 0), 1.0, 0.0),
    "not": lambda a: np.where(np.asarray(a) == 0, 1.0, 0.0),
}
_BINARY = {
    "+": np.add, "-": np.subtract, "*": np.multiply, "/": np.divide, "^": np.power,
    "<": lambda a, b: _f(np.less(a, b)), "<=": lambda a, b: _f(np.less_equal(a, b)),
    ">": lambda a, b: _f(np.greater(a, b)), ">=": lambda a, b: _f(np.greater_equal(a, b)),
    "==": lambda a, b: _f(np.equal(a, b)), "!=": lambda a, b: _f(np.not_equal(a, b)),
}


class _Env:
    def __init__(self, columns, t: np.ndarray, params: dict, tables: dict):
        self.columns = columns
        self.t = t
        self.params = params
        self.tables = tables

    def value(self, e: E.Expr, series: bool):
        if isinstance(e, E.Num):
            return np.float64(e.value)
        if isinstance(e, E.Sym):
            if e.name in self.params:
                return np.float64(self.params[e.name])
            if e.name in E.CONSTANTS:
                return np.float64(E.CONSTANTS[e.name])
            if e.name == E.TIME:
                return self.t
            col = self.columns.get(e.name)
            if col is None:
                raise KeyError(f"unknown name '{e.name}'")
            return np.asarray(col, dtype=np.float64)
        if isinstance(e, E.Neg):
            return np.negative(self.value(e.a, series))
        if isinstance(e, E.Bin):
            return _BINARY[e.op](self.value(e.a, series), self.value(e.b, series))
        if isinstance(e, E.Call):
            if E.is_reduction(e):
                return self.reduce(e)
            if e.fn in E.TABLE_FUNCTIONS:
                xs, ys = self.tables[e.args[0].name]  # type: ignore[union-attr]
                return np.interp(self.value(e.args[1], series), np.asarray(xs), np.asarray(ys))
            return _ELEMENTWISE[e.fn](*(self.value(a, series) for a in e.args))
        raise TypeError(e)

    def scalar(self, e: E.Expr) -> float:
        v = np.asarray(self.value(e, False), dtype=np.float64)
        if v.ndim != 0:
            raise ValueError("a series where a number goes")
        return float(v)

    def reduce(self, e: E.Call) -> np.float64:
        t = self.t
        if len(t) == 0:
            raise _Undefined
        x = np.broadcast_to(np.asarray(self.value(e.args[0], True), dtype=np.float64), t.shape)
        fn, rest = e.fn, [self.scalar(a) for a in e.args[1:]]
        if fn == "at":
            return np.float64(_interp(rest[0], t, x))
        level = rest.pop(0) if fn == "time_to" else None
        full = not rest
        t0, t1 = (t[0], t[-1]) if full else (rest[0], rest[1])
        if not full:
            tol = TIME_TOLERANCE * max(abs(t[-1] - t[0]), abs(t[-1]), 1e-300)
            if not (math.isfinite(t0) and math.isfinite(t1)) or t1 < t0 or t0 < t[0] - tol \
                    or t1 > t[-1] + tol:
                raise _Undefined
            t0, t1 = max(t0, t[0]), min(t1, t[-1])
            tw, xw = _window(t, x, t0, t1)
        else:
            tw, xw = t, x
        if fn == "final":
            return np.float64(xw[-1])
        if fn == "initial":
            return np.float64(xw[0])
        if fn == "max":
            return np.max(xw)
        if fn == "min":
            return np.min(xw)
        if fn == "integral":
            return _trapz(xw, tw)
        if fn == "mean":
            return _trapz(xw, tw) / (tw[-1] - tw[0]) if tw[-1] > tw[0] else np.float64(np.nan)
        if fn == "rms":
            return (np.sqrt(_trapz(xw * xw, tw) / (tw[-1] - tw[0])) if tw[-1] > tw[0]
                    else np.float64(np.nan))
        if fn == "time_to":
            return np.float64(_time_to(tw, xw, level))
        raise TypeError(fn)


def _trapz(x: np.ndarray, t: np.ndarray) -> np.float64:
    if len(t) < 2:
        return np.float64(0.0)
    return np.sum(0.5 * (x[1:] + x[:-1]) * np.diff(t))


def _interp(tq: float, t: np.ndarray, x: np.ndarray) -> float:
    """x at time tq on the line through the samples; NaN outside the run's span."""
    tol = TIME_TOLERANCE * max(abs(t[-1] - t[0]), abs(t[-1]), 1e-300)
    if not math.isfinite(tq) or tq < t[0] - tol or tq > t[-1] + tol:
        return math.nan
    tq = min(max(tq, t[0]), t[-1])
    k = int(np.searchsorted(t, tq, side="left"))
    if k < len(t) and t[k] == tq:
        return float(x[k])  # on a sample: its value, not an interpolation of it
    return float(np.interp(tq, t, x))


def _window(t: np.ndarray, x: np.ndarray, t0: float, t1: float) -> tuple[np.ndarray, np.ndarray]:
    """The samples strictly inside [t0, t1] with the ends interpolated (a sample on an end is
    that end)."""
    inside = (t > t0) & (t < t1)
    tw = np.concatenate(([t0], t[inside], [t1])) if t1 > t0 else np.array([t0])
    xw = np.concatenate(([_interp(t0, t, x)], x[inside], [_interp(t1, t, x)])) if t1 > t0 \
        else np.array([_interp(t0, t, x)])
    return tw, xw


def _time_to(t: np.ndarray, x: np.ndarray, level: float) -> float:
    """The first time x reaches ``level`` from the side it starts on (its first sample on the
    level: that time), linear between samples; NaN when it never does."""
    if not math.isfinite(level) or np.isnan(x[0]):
        return math.nan
    d = x - level
    if d[0] == 0:
        return float(t[0])
    side = np.sign(d[0])
    reached = np.flatnonzero((np.sign(d) != side) & ~np.isnan(d))
    if len(reached) == 0:
        return math.nan
    k = int(reached[0])
    if d[k] == 0:
        return float(t[k])
    # between samples k-1 and k: the line's crossing
    return float(t[k - 1] + (level - x[k - 1]) * (t[k] - t[k - 1]) / (x[k] - x[k - 1]))
