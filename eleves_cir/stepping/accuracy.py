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
bound is 3e-5 of its tolerance and the check takes 0.02 s for 64 samples; the random nets of the
wide family that came out wrong (seeds 97, 114, 150, 153) are each caught, and right once solved.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import dataclass

import numpy as np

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


# numpy's versions of the common functions (a NaN where the scalar one raises: the same
# answer as _elementwise, 50 times faster on the paper EV's formulas)
_VECTOR = {"sin": np.sin, "cos": np.cos, "tan": np.tan, "atan": np.arctan, "atan2": np.arctan2,
           "sinh": np.sinh, "cosh": np.cosh, "tanh": np.tanh, "exp": np.exp, "sqrt": np.sqrt,
           "abs": np.abs, "min": np.minimum, "max": np.maximum, "floor": np.floor}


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
              memo: dict | None = None, nums: Callable[[E.Num], float] | None = None) -> tuple:
    """(value, magnitude) of a tree over arrays of samples (iterative: deep trees are fine).
    ``memo`` (id of a node -> its pair) shares the sub-trees that several formulas hold: the
    explicit elimination substitutes one definition into many (3,826 nodes, 1,964 distinct,
    in the paper EV's formulas).  ``nums``: the values of the numbers that depend on
    parameters, for other values than the build's (:func:`eleves_cir.language.expr.evaluate`)."""
    vals: list[tuple[np.ndarray, np.ndarray]] = []
    stack: list[tuple[E.Expr, int]] = [(e, 0)]
    n_samples = len(next(iter(env.values())))
    memo = {} if memo is None else memo
    with np.errstate(all="ignore"):
        while stack:
            n, phase = stack.pop()
            if phase == 0 and id(n) in memo:
                vals.append(memo[id(n)][1])
                continue
            if isinstance(n, E.Num):
                v = np.full(n_samples, n.value if nums is None or n.tree is None else nums(n))
                vals.append((v, np.abs(v)))
            elif isinstance(n, E.Sym):
                v = np.asarray(env[n.name], float)
                vals.append((v, np.abs(v)))
            elif isinstance(n, (E.Neg, E.Bin, E.Call)):
                args = (n.a,) if isinstance(n, E.Neg) else (n.a, n.b) if isinstance(n, E.Bin) else n.args
                fn = (E.TABLE["neg"] if isinstance(n, E.Neg) else
                      E.TABLE[n.op] if isinstance(n, E.Bin) else E.TABLE.get(n.fn))
                if fn is not None and fn.table:  # lookup(table, x): the table is a name
                    args = args[1:]
                if phase == 0:
                    stack.append((n, 1))
                    for a in reversed(args):
                        stack.append((a, 0))
                    continue
                got = vals[len(vals) - len(args):]
                del vals[len(vals) - len(args):]
                xs = [g[0] for g in got]
                ms = [g[1] for g in got]
                op = fn.name if fn is not None else None
                if op in ("+", "-"):
                    v = xs[0] + xs[1] if op == "+" else xs[0] - xs[1]
                    m = ms[0] + ms[1]
                elif op == "*":
                    v, m = xs[0] * xs[1], ms[0] * ms[1]
                elif op == "/":
                    v, m = xs[0] / xs[1], ms[0] / np.abs(xs[1])
                elif op == "neg":
                    v, m = -xs[0], ms[0]
                elif op == "if":
                    take = (xs[0] != 0) | np.isnan(xs[0])
                    v, m = np.where(take, xs[1], xs[2]), np.where(take, ms[1], ms[2])
                elif fn is not None and fn.table:
                    xt, yt = tables[n.args[0].name]  # type: ignore[union-attr]
                    v = (np.interp(xs[0], xt, yt) if op == "lookup" else
                         _elementwise(lambda x, a=xt, b=yt: E.table_slope(a, b, x), xs))
                    m = np.abs(v)
                elif op in _VECTOR:
                    v = _VECTOR[op](*xs)
                    m = np.abs(v)
                elif fn is not None and fn.value is not None:
                    v = _elementwise(fn.value, xs)
                    m = np.abs(v)
                else:  # no value by itself (der): not in a computed place's formula
                    v = m = np.full(n_samples, np.nan)
                vals.append((v, m))
                memo[id(n)] = (n, (v, m))  # the node is kept alive with its id
            else:
                raise TypeError(n)
    return vals[0]


def inexact_place(formulas: Mapping[str, E.Expr], names: list[str], ts: np.ndarray,
                  xs: np.ndarray, rtol: float, atol: float,
                  tables: Mapping[str, tuple] | None = None,
                  nums: Callable[[E.Num], float] | None = None) -> InexactPlace | None:
    """The worst computed place of a run, if one is not determined to the tolerance.

    ``formulas``: computed place -> its formula in the solved places ``names`` (the columns of
    ``xs``, samples × solved places) and time."""
    if not formulas or not len(ts):
        return None
    pick = np.unique(np.linspace(0, len(ts) - 1, min(SAMPLES, len(ts))).round().astype(int))
    env = {nm: xs[pick, j] for j, nm in enumerate(names)}
    env[E.TIME] = ts[pick]
    worst, found = 1.0, None
    memo: dict = {}
    for place, formula in formulas.items():
        v, m = magnitude(formula, env, tables or {}, memo, nums)
        with np.errstate(invalid="ignore", divide="ignore"):
            ratio = EPS * m / (atol + rtol * np.abs(v))
        ratio = np.where(np.isfinite(ratio), ratio, 0.0)
        k = int(np.argmax(ratio))
        if ratio[k] > worst:
            worst = float(ratio[k])
            found = InexactPlace(place, float(ts[pick][k]), float(EPS * m[k]),
                                 float(atol + rtol * abs(v[k])))
    return found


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
    pick = np.unique(np.linspace(0, len(ts) - 1, min(SAMPLES, len(ts))).round().astype(int))
    col = {nm: j for j, nm in enumerate(names_all)}
    values = full[pick]
    env = {nm: values[:, j] for j, nm in enumerate(names_all)}
    env[E.TIME] = ts[pick]
    worst, found = 1.0, None
    for row in rows:
        if row.der or row.modes:
            continue
        res = np.zeros(len(pick))
        terms = np.zeros(len(pick))
        coef = 0.0
        for p, w in row.lin.items():
            w = w if not isinstance(w, E.Num) else (w.value if nums is None or w.tree is None
                                                    else nums(w))
            res += w * values[:, col[p]]
            terms += np.abs(w * values[:, col[p]])
            coef += abs(w)
        for e, sign in ((row.nonlinear, 1.0), (row.source, -1.0)):
            if e != E.ZERO:
                v, m = magnitude(e, env, tables or {}, None, nums)
                res += sign * v
                terms += m
        with np.errstate(invalid="ignore", divide="ignore"):
            bound = SLACK * (rtol * terms + atol * coef)
            ratio = np.abs(res) / bound
        ratio = np.where(np.isfinite(ratio), ratio, 0.0)
        k = int(np.argmax(ratio))
        if ratio[k] > worst:
            worst = float(ratio[k])
            found = UnmetRelation(row.name, row.origin, float(ts[pick][k]), float(abs(res[k])),
                                  float(bound[k]))
    return found
