"""Whether the places computed by explicit formulas are as accurate as the solved ones.

The compiler's explicit elimination (:mod:`eleves_cir.reduction.elimination`) computes a place
from the solved ones by a formula, ``v = (s - Σ w·x) / w_v``.  Its coefficients cannot tell
whether that formula is well conditioned: that depends on the values.  On a random switched net
(tests/validation/test_ill_conditioned.py, seed 97) a closed 1 pΩ switch across a 277 V source
carries 2.77e14 A, and a small current that a junction law computes from it (a difference of
terms of 1e14 A) comes out 0.03 A wrong, while the solver's pivoted, equilibrated LU on the same
net is right to 1e-8 A.

So after a run, at up to :data:`SAMPLES` of its samples, each formula is evaluated again with
the magnitude of its terms carried beside its value (|a ± b| ≤ |a| + |b|, |a·b|, |a|/|b|; a
function's magnitude is that of its value): the rounding of a formula is about
``eps · magnitude`` (one unit in the last place of its largest term), which also covers the
amplification of the solved places' own rounding by large coefficients (a node voltage computed
as 4.5e10 · v4 - 1.4e7).  A computed place whose bound ``eps · magnitude`` exceeds the run's
tolerance for it (``atol + rtol·|v|``, the test Newton applies to the solved places) is not
determined to that tolerance by its formula: the run is taken again with every place solved
(:func:`eleves_cir.stepping.solver.simulate` does it), or refused when the caller gave the
system.  Not covered: cancellation inside a function's argument (``sin(a - b)`` of large a, b).

Measured: on the paper's EV the largest
bound is 3e-5 of its tolerance and the check takes 3.3 ms for 64 samples (the formulas and
relations lowered once per build into tapes of shared operations: walking the trees took
25 ms per run, 3.6 % of the 0.69 s of stepping of a 35 s run); the random nets of the
wide family that came out wrong (seeds 97, 114, 150, 153) are each caught, and right once solved.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

from ..codegen.lowering import CONST, LOAD, PARAM, SQUARE, STORE, TIME, CodegenError, Program, lower
from ..language import expr as E

SAMPLES = 64            # samples checked: evenly spaced, the first and the last included
EPS = float(np.finfo(float).eps)


@dataclass(frozen=True)
class InexactPlace:
    """A computed place that its formula does not determine to the run's tolerance."""

    place: str          # the computed place
    time: float         # [s] the sample where its bound is largest against its tolerance
    bound: float        # eps · magnitude of the formula's terms there (the place's unit)
    tolerance: float    # atol + rtol·|value| there (the place's unit)

    @property
    def subject(self) -> str:
        return self.place

    def message(self) -> str:
        return (f"place '{self.place}' is computed by a formula that does not determine it to "
                f"the run's tolerance at t = {self.time:.9g} s: its terms' rounding is "
                f"{self.bound:.3g}, the tolerance {self.tolerance:.3g}")


def _compare(f):
    return lambda a, b: f(a, b).astype(float)


# every function of the language over arrays, each the scalar one's value (a NaN where the
# scalar one raises; 50 times faster than calling it per sample on the paper EV's formulas).
# Python's min(a, b) is b only if b < a, where numpy's minimum propagates a NaN either side;
# comparisons give 1.0/0.0, a NaN comparing false but for !=
_ARRAY = {"sin": np.sin, "cos": np.cos, "tan": np.tan, "atan": np.arctan, "atan2": np.arctan2,
          "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh, "exp": np.exp, "sqrt": np.sqrt,
          "abs": np.abs, "floor": np.floor, "^": np.power, "asin": np.arcsin,
          "acos": np.arccos, "log": np.log, "log10": np.log10, "mod": np.fmod,
          "min": lambda a, b: np.where(b < a, b, a), "max": lambda a, b: np.where(b > a, b, a),
          "clamp": lambda x, lo, hi: _clamp(x, lo, hi), "limit": lambda x, lo, hi: _clamp(x, lo, hi),
          "step": lambda x: np.where(x >= 0, 1.0, 0.0),
          "sign": lambda x: np.where(x > 0, 1.0, np.where(x < 0, -1.0, 0.0)),
          "<": _compare(np.less), "<=": _compare(np.less_equal), ">": _compare(np.greater),
          ">=": _compare(np.greater_equal), "==": _compare(np.equal),
          "!=": _compare(np.not_equal),
          "and": lambda a, b: ((a != 0) & (b != 0)).astype(float),
          "or": lambda a, b: ((a != 0) | (b != 0)).astype(float),
          "not": lambda a: (a == 0).astype(float)}


def _clamp(x, lo, hi):
    up = np.where(lo > x, lo, x)
    return np.where(hi < up, hi, up)


@dataclass(frozen=True)
class _Tape:
    """Formulas lowered once into one list of operations (shared sub-expressions once), to
    evaluate over samples: ``params`` the numbers that depend on parameters (PARAM k),
    ``tables`` the tables' names (a table operation's index)."""

    program: Program
    params: tuple[E.Num, ...]
    tables: tuple[str, ...]


_TAPES: dict[tuple, tuple[object, object]] = {}  # the last builds' tapes (_tape, _relations)
_TAPES_KEPT = 16


def _elementwise(fn, args: list[np.ndarray]) -> np.ndarray:
    """A scalar function of the language over arrays; NaN where it fails (a branch of if()
    that is not taken, a domain error)."""
    out = np.empty(len(args[0]) if args else 0)
    for k in range(len(out)):
        try:
            out[k] = fn(*(float(a[k]) for a in args))
        except (ArithmeticError, ValueError, TypeError):
            out[k] = np.nan
    return out


def magnitude(e: E.Expr, env: Mapping[str, np.ndarray], tables: Mapping[str, tuple],
              nums: Callable[[E.Num], float] | None = None) -> tuple:
    """(value, magnitude) of one tree over arrays of samples (``env``: name -> samples, time
    included): the tape of that tree alone (:func:`_run_tape`); NaN where the tree has no code
    (``der()``).  ``nums``: the values of the numbers that depend on parameters, for other
    values than the build's (:func:`eleves_cir.language.expr.evaluate`)."""
    names = [nm for nm in env if nm != E.TIME]
    ts = np.asarray(env.get(E.TIME, np.zeros(len(next(iter(env.values()))))), float)
    tape = _lower_tape([(0, e)], names, tables)
    got = {} if tape is None else _run_tape(
        tape, np.array([np.asarray(env[nm], float) for nm in names]).reshape(len(names), len(ts)),
        ts, tables, nums)
    return got.get(0, _no_value(len(ts)))


def _no_value(n: int) -> tuple[np.ndarray, np.ndarray]:
    """The pair of an expression the tape could not take: NaN, which no check flags."""
    return np.full(n, np.nan), np.full(n, np.nan)


def _keep(key: tuple, owner: object, value: object) -> None:
    """Keep ``value`` for ``key`` (which holds ``id(owner)``: owner is kept with it, so that the
    id is not reused while the entry lives), dropping the oldest entry beyond _TAPES_KEPT."""
    if len(_TAPES) >= _TAPES_KEPT:
        _TAPES.pop(next(iter(_TAPES)))
    _TAPES[key] = (owner, value)


def _lower_tape(items: list[tuple[int, E.Expr]], names: list[str],
                tables: Mapping[str, tuple]) -> _Tape | None:
    """The :class:`_Tape` of ``out[k] = e`` for (k, e) in items over the places ``names``.  An
    item the lowering cannot write is left out (its ``out[k]`` is missing: no value, NaN); None
    when none is left."""
    params: list[E.Num] = []
    slots: dict[int, int] = {}

    def slot(n: E.Num) -> int:
        k = slots.get(id(n))
        if k is None:
            k = slots[id(n)] = len(params)
            params.append(n)
        return k

    places = {nm: j for j, nm in enumerate(names)}
    tindex = {nm: k for k, nm in enumerate(tables)}
    try:
        program = lower(items, places, tindex, lazy=False, params=slot)
    except CodegenError:
        # one of them has no code (der() in a relation's nonlinear part): the others without it
        kept = []
        for item in items:
            try:
                lower([item], places, tindex, lazy=False)
                kept.append(item)
            except CodegenError:
                pass
        if not kept:
            return None
        params.clear()
        slots.clear()
        program = lower(kept, places, tindex, lazy=False, params=slot)
    return _Tape(program, tuple(params), tuple(tables))


def _tape(formulas: Mapping[str, E.Expr], names: list[str],
          tables: Mapping[str, tuple]) -> _Tape | None:
    """The tape of the computed places' formulas (out k: the k-th formula), kept for the next
    run of the same build: the formulas are the build's, the same object for every run (only
    the samples and the parameters' values change)."""
    key = ("formulas", id(formulas), tuple(names), tuple(tables))
    hit = _TAPES.get(key)
    if hit is not None and hit[0] is formulas:
        return hit[1]  # type: ignore[return-value]
    tape = _lower_tape(list(enumerate(formulas.values())), names, tables)
    _keep(key, formulas, tape)
    return tape


def _run_tape(tape: _Tape, x: np.ndarray, ts: np.ndarray, tables: Mapping[str, tuple],
              nums: Callable[[E.Num], float] | None) -> dict[int, tuple[np.ndarray, np.ndarray]]:
    """(value, magnitude) over the samples of each output of the tape (``out`` index ->
    pair); ``x``: places × samples.  The rules are :func:`magnitude`'s; ``a ^ 2``, which the
    lowering writes as a square, carries the product's magnitude |a|·|a| (as ``a * a``)."""
    vals: list = [None] * len(tape.program.ops)
    mags: list = [None] * len(tape.program.ops)
    out: dict[int, tuple[np.ndarray, np.ndarray]] = {}
    n = len(ts)
    with np.errstate(all="ignore"):
        for i, op in enumerate(tape.program.ops):
            code, a = op.code, op.args
            if code == LOAD:
                v = x[op.value]
                m = np.abs(v)
            elif code == CONST:
                v = np.full(n, op.value)
                m = np.abs(v)
            elif code == PARAM:
                p = tape.params[op.value]
                v = np.full(n, p.value if nums is None else nums(p))
                m = np.abs(v)
            elif code == TIME:
                v = ts
                m = np.abs(v)
            elif code == STORE:
                out[int(op.value)] = (vals[a[0]], mags[a[0]])
                continue
            elif code == "+":
                v, m = vals[a[0]] + vals[a[1]], mags[a[0]] + mags[a[1]]
            elif code == "-":
                v, m = vals[a[0]] - vals[a[1]], mags[a[0]] + mags[a[1]]
            elif code == "*":
                v, m = vals[a[0]] * vals[a[1]], mags[a[0]] * mags[a[1]]
            elif code == "/":
                v = vals[a[0]] / vals[a[1]]
                m = mags[a[0]] / np.abs(vals[a[1]])
            elif code == "neg":
                v, m = -vals[a[0]], mags[a[0]]
            elif code == SQUARE:
                v, m = vals[a[0]] * vals[a[0]], mags[a[0]] * mags[a[0]]
            elif code == "if":
                take = vals[a[0]] != 0  # NaN != 0: the first branch, as the generated code
                v = np.where(take, vals[a[1]], vals[a[2]])
                m = np.where(take, mags[a[1]], mags[a[2]])
            else:
                fn = E.TABLE[code]
                xs_ = [vals[j] for j in a]
                if fn.table:
                    xt, yt = tables[tape.tables[int(op.value)]]
                    v = (np.interp(xs_[0], xt, yt) if code == "lookup" else
                         _elementwise(lambda u, p=xt, q=yt: E.table_slope(p, q, u), xs_))
                elif code in _ARRAY:
                    v = _ARRAY[code](*xs_)
                else:
                    v = _elementwise(fn.value, xs_)
                m = np.abs(v)
            vals[i], mags[i] = v, m
    return out


def inexact_place(formulas: Mapping[str, E.Expr], names: list[str], ts: np.ndarray,
                  xs: np.ndarray, rtol: float, atol: float,
                  tables: Mapping[str, tuple] | None = None,
                  nums: Callable[[E.Num], float] | None = None) -> InexactPlace | None:
    """The worst computed place of a run, if one is not determined to the tolerance.

    ``formulas``: computed place -> its formula in the solved places ``names`` (the columns of
    ``xs``, samples × solved places) and time.  The formulas are lowered once per build into
    one list of operations with their shared sub-expressions (:mod:`eleves_cir.codegen.lowering`),
    then evaluated over the samples: 1.8 ms per run of the paper EV, where walking the trees
    took 19 ms."""
    if not formulas or not len(ts):
        return None
    tables = tables or {}
    pick = np.unique(np.linspace(0, len(ts) - 1, min(SAMPLES, len(ts))).round().astype(int))
    tp = ts[pick]
    tape = _tape(formulas, names, tables)
    got = {} if tape is None else _run_tape(tape, np.ascontiguousarray(xs[pick].T), tp, tables,
                                            nums)
    pairs = [got[k] if k in got else _no_value(len(tp)) for k in range(len(formulas))]
    v = np.array([p[0] for p in pairs])
    m = np.array([p[1] for p in pairs])
    with np.errstate(invalid="ignore", divide="ignore"):
        ratio = EPS * m / (atol + rtol * np.abs(v))
    ratio = np.where(np.isfinite(ratio), ratio, 0.0)
    r, k = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    if ratio[r, k] <= 1.0:
        return None
    return InexactPlace(list(formulas)[r], float(tp[k]), float(EPS * m[r, k]),
                        float(atol + rtol * abs(v[r, k])))


SLACK = 100.0  # what the residual may exceed Newton's own bound by before it says the point is wrong


@dataclass(frozen=True)
class UnmetRelation:
    """A relation of the net that the run's accepted point does not satisfy."""

    relation: str          # the relation's name
    origin: str | None     # its line
    time: float            # [s] the worst sample
    residual: float        # its residual there
    bound: float           # SLACK × Newton's bound on it there

    @property
    def subject(self) -> str:
        return self.relation

    def message(self) -> str:
        where = f" ({self.origin})" if self.origin else ""
        return (f"the result does not satisfy relation '{self.relation}'{where} at t = "
                f"{self.time:.9g} s: residual {self.residual:.3g}, where the solver's tolerance "
                f"allows {self.bound / SLACK:.3g}; the places computed from the others lost "
                f"accuracy on this net's values")


def unmet_relation(rows, names_all: list[str], ts: np.ndarray, full: np.ndarray, rtol: float,
                   atol: float, tables: Mapping[str, tuple] | None = None,
                   nums: Callable[[E.Num], float] | None = None) -> UnmetRelation | None:
    """The relation of the net (``rows``: the relations with values in, before any reduction)
    that the accepted points (``full``: samples × every place of ``names_all``) satisfy worst,
    if one fails ``|r| <= SLACK · (rtol · Σ|terms| + atol · Σ|coefficients|)``: the bound a
    Newton step within the tolerance (``|δp| <= atol + rtol·|p|``) leaves on a relation.

    The backward error of the original relations, whatever the reduction did: a place computed
    by a formula that lost accuracy (a difference of terms of 1e14 A) leaves the relations that
    read it unmet, where the relations the formula came from hide it.  Relations with a
    derivative (the samples do not record the derivatives) or a mode (nor the marking) are left
    out: the explicit elimination only uses, and mostly feeds, the others."""
    if not len(ts):
        return None
    tables = tables or {}
    pick = np.unique(np.linspace(0, len(ts) - 1, min(SAMPLES, len(ts))).round().astype(int))
    tp = ts[pick]
    rel = _relations(rows, names_all, tables)
    if not rel.rows:
        return None
    values = np.ascontiguousarray(full[pick].T)  # places × samples
    w = np.array([float(x) if not isinstance(x, E.Num) else
                  (x.value if nums is None or x.tree is None else nums(x)) for x in rel.weights])
    prod = w[:, None] * values[rel.cols]
    res = np.zeros((len(rel.rows), len(pick)))
    terms = np.zeros_like(res)
    np.add.at(res, rel.lin_rows, prod)
    np.add.at(terms, rel.lin_rows, np.abs(prod))
    coef = np.bincount(rel.lin_rows, np.abs(w), minlength=len(rel.rows))
    parts = {} if rel.tape is None else _run_tape(rel.tape, values, tp, tables, nums)
    with np.errstate(invalid="ignore"):
        for k, (v, m) in parts.items():
            res[k // 2] += v if k % 2 == 0 else -v
            terms[k // 2] += m
    with np.errstate(invalid="ignore", divide="ignore"):
        bound = SLACK * (rtol * terms + atol * coef[:, None])
        ratio = np.abs(res) / bound
    ratio = np.where(np.isfinite(ratio), ratio, 0.0)
    r, k = np.unravel_index(int(np.argmax(ratio)), ratio.shape)
    if ratio[r, k] <= 1.0:
        return None
    row = rel.rows[r]
    return UnmetRelation(row.name, row.origin, float(tp[k]), float(abs(res[r, k])),
                         float(bound[r, k]))


@dataclass(frozen=True)
class _Checked:
    """The relations :func:`unmet_relation` checks, prepared once per build: their linear
    parts as (row, place, weight) entries, their nonlinear parts and sources lowered into one
    tape (out 2·row: the nonlinear part, 2·row + 1: the source)."""

    rows: tuple
    lin_rows: np.ndarray
    cols: np.ndarray
    weights: tuple
    tape: _Tape | None


def _relations(rows, names_all: list[str], tables: Mapping[str, tuple]) -> _Checked:
    key = ("rows", id(rows), tuple(names_all), tuple(tables))
    hit = _TAPES.get(key)
    if hit is not None and hit[0] is rows:
        return hit[1]  # type: ignore[return-value]
    col = {nm: j for j, nm in enumerate(names_all)}
    kept = tuple(row for row in rows if not row.der and not row.modes)
    lin_rows, cols, weights, parts = [], [], [], {}
    for r, row in enumerate(kept):
        for p, w in row.lin.items():
            lin_rows.append(r)
            cols.append(col[p])
            weights.append(w)
        for k, e in ((2 * r, row.nonlinear), (2 * r + 1, row.source)):
            if e != E.ZERO:
                parts[k] = e
    checked = _Checked(kept, np.array(lin_rows, int), np.array(cols, int), tuple(weights),
                       _lower_tape(list(parts.items()), names_all, tables) if parts else None)
    _keep(key, rows, checked)
    return checked
