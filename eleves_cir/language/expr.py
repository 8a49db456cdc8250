"""Expression trees: the one representation of every formula from the ``.cir`` to the solver.

Expressions are parsed into these frozen trees (never ``eval``-ed as text).  This module folds
constants, differentiates symbolically (so the solver gets exact Jacobians), splits a relation into
its linear, derivative, nonlinear and source parts (G, D, f and H·S of the paper's G·I = H·S), and
prints trees in one canonical text form that the ``.net`` reader parses back to the same tree.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field

from ..errors import Span


@dataclass(frozen=True)
class Expr:
    """Base of the expression nodes; ``span`` is informative and ignored by equality."""


@dataclass(frozen=True)
class Num(Expr):
    """A number.  ``tree``: where it came from, when it depends on the net's parameters (a tree
    of parameter names and numbers, the folding operations that made ``value``, in their
    order): the solver builds a net once with the parameters as numbers and writes each such
    number into the generated code as a run-time value, computed again from its tree for other
    values of the parameters (:mod:`eleves_cir.reduction.params`).  None: a literal."""

    value: float
    unit: str | None = field(default=None, compare=False)  # a unit word written after a literal
    span: Span | None = field(default=None, compare=False, repr=False)
    tree: Expr | None = field(default=None, compare=False, repr=False)

    def __eq__(self, other: object) -> bool:
        if other.__class__ is not Num:
            return NotImplemented
        same = self.value == other.value  # type: ignore[attr-defined]
        if _RECORDER and (self.tree is not None or other.tree is not None):  # type: ignore[attr-defined]
            # a choice the build made on a parameter's value: kept, to be checked for others
            _RECORDER[-1].compared(self, other, same)  # type: ignore[arg-type]
        return same

    def __hash__(self) -> int:
        return hash(self.value)


@dataclass(frozen=True)
class Sym(Expr):
    name: str
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Neg(Expr):
    a: Expr
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Bin(Expr):
    op: str  # + - * / ^ < <= > >= == !=
    a: Expr
    b: Expr
    span: Span | None = field(default=None, compare=False, repr=False)


@dataclass(frozen=True)
class Call(Expr):
    fn: str
    args: tuple[Expr, ...]
    span: Span | None = field(default=None, compare=False, repr=False)


TIME = "time"
CONSTANTS = {"pi": math.pi, "e_": math.e}
COMPARISONS = ("<", "<=", ">", ">=", "==", "!=")


# ---------------------------------------------------------------------------------------------
# the functions and operators of the language: one row each
#
# Every part of the program that gives a function a meaning reads its row here: the parser (its
# name and arity), constant folding and evaluate() (its value), diff() (its derivative), the
# lowering (which operands it evaluates only under a condition) and the backends that print the
# lowered operations (eleves_cir/codegen/pysource.py: Python; eleves_cir/codegen/llvm.py: LLVM IR).  A C
# backend would add one column.  The backend columns hold only templates of indices and numbers:
# ``{0}``, ``{1}`` are the operands, ``{k}`` a table's index, ``{r0}``, ``{r1}`` the results of
# the row's earlier LLVM instructions (the value is the last instruction's).


@dataclass(frozen=True)
class Function:
    """One function or operator of the expression language.

    ``value``: its number from numbers (constant folding, :func:`evaluate`), None where it has
    none by itself (``der``; the tables take their values from the net).  ``dargs``: the
    operands whose derivatives ``rule(e, operands, derivatives)`` takes, in that order; None: a
    piecewise constant function, of derivative 0.  ``lazy``: ``(i, when)``, operand i is
    evaluated only when operand 0 is non-zero (``when`` True; NaN is non-zero) or zero (False):
    ``if(x > 0, sqrt(x), 0)`` never takes the root of a negative number.  ``python``: the text
    of the reference backend; ``llvm``: the instructions of the compiled one, ``llvm_decls`` the
    module-level lines they need and ``c_library`` the C functions they call.  ``kind``:
    "function" (a name the parser accepts), "operator" (infix, or "neg" for unary minus),
    "lowered" (an operation only the lowering makes).  ``table``: the first operand names a
    table and the lowering keeps its index (``{k}``), not a value."""

    name: str
    arity: int
    value: Callable[..., float] | None = None
    dargs: tuple[int, ...] | None = None
    rule: Callable[[Expr, tuple[Expr, ...], list[Expr]], Expr] | None = None
    lazy: tuple[tuple[int, bool], ...] = ()
    python: str = ""
    llvm: tuple[str, ...] = ()
    llvm_decls: tuple[str, ...] = ()
    c_library: tuple[str, ...] = ()
    kind: str = "function"
    table: bool = False


def _sign(x: float) -> float:
    """1.0, -1.0 or 0.0 (a NaN too), a float: the generated Python's ``_sign``."""
    return 1.0 if x > 0 else (-1.0 if x < 0 else 0.0)


# exact LLVM spellings of 0.0, 1.0 and -1.0 (IEEE bits in hex)
_L0, _L1, _LM1 = "0x0000000000000000", "0x3FF0000000000000", "0xBFF0000000000000"


def _truth(test: str) -> tuple[str, str]:
    """LLVM: 1.0 if the i1 ``test`` holds, else 0.0."""
    return test, f"select i1 {{r0}}, double {_L1}, double {_L0}"


def _chain(outer: Callable[[Expr], Expr]):
    """The chain rule of a function of one operand: ``outer(a) * da`` (0 when da is)."""
    def rule(e: Expr, args: tuple[Expr, ...], ds: list[Expr]) -> Expr:
        return ZERO if ds[0] == ZERO else binop("*", outer(args[0]), ds[0])
    return rule


def _math(name: str, outer: Callable[[Expr], Expr] | None, intrinsic: bool = False,
          arity: int = 1, rule=None) -> Function:
    """A function of Python's math module: an LLVM intrinsic (instructions, or a C library call
    LLVM chooses) or the C function of the same name."""
    if intrinsic:
        llvm = (f"call double @llvm.{name}.f64(double {{0}})",)
        decls: tuple[str, ...] = (f"declare double @llvm.{name}.f64(double)",)
        clib: tuple[str, ...] = ()
    else:
        params = ", ".join(["double"] * arity)
        llvm = (f"call double @{name}({', '.join(f'double {{{i}}}' for i in range(arity))})",)
        decls = (f"declare double @{name}({params}) nounwind",)
        clib = (name,)
    return Function(name, arity, getattr(math, name), tuple(range(arity)),
                    rule or _chain(outer),  # type: ignore[arg-type]
                    python=f"math.{name}({', '.join(f'{{{i}}}' for i in range(arity))})",
                    llvm=llvm, llvm_decls=decls, c_library=clib)


def _arith(op: str, value, instr: str, rule) -> Function:
    return Function(op, 2, value, (0, 1), rule, python=f"({{0}} {op} {{1}})",
                    llvm=(f"{instr} double {{0}}, {{1}}",), kind="operator")


def _compare(op: str, value, pred: str) -> Function:
    return Function(op, 2, value, python=f"(1.0 if {{0}} {op} {{1}} else 0.0)",
                    llvm=_truth(f"fcmp {pred} double {{0}}, {{1}}"), kind="operator")


def _d_div(e: Expr, args: tuple[Expr, ...], ds: list[Expr]) -> Expr:
    a, b = args
    da, db = ds
    if db == ZERO:
        return binop("/", da, b)
    return binop("/", binop("-", binop("*", da, b), binop("*", a, db)), binop("^", b, Num(2.0)))


def _d_pow(e: Expr, args: tuple[Expr, ...], ds: list[Expr]) -> Expr:
    a, b = args
    da, db = ds
    if db == ZERO:
        return binop("*", binop("*", b, binop("^", a, binop("-", b, ONE))), da)
    return binop("*", e, binop("+", binop("*", db, call("log", (a,))),
                               binop("/", binop("*", b, da), a)))


def _d_atan2(e: Expr, args: tuple[Expr, ...], ds: list[Expr]) -> Expr:
    y, xx = args
    dy, dxx = ds
    return binop("/", binop("-", binop("*", xx, dy), binop("*", y, dxx)),
                 binop("+", binop("*", xx, xx), binop("*", y, y)))


def _d_minmax(cmp: str):
    def rule(e: Expr, args: tuple[Expr, ...], ds: list[Expr]) -> Expr:
        return call("if", (binop(cmp, args[0], args[1]), ds[0], ds[1]))
    return rule


def _d_clamp(e: Expr, args: tuple[Expr, ...], ds: list[Expr]) -> Expr:
    v, lo, hi = args
    dv, dlo, dhi = ds
    return call("if", (binop("<", v, lo), dlo, call("if", (binop(">", v, hi), dhi, dv))))


def _clamp(x: float, lo: float, hi: float) -> float:
    return min(max(x, lo), hi)


def _sqrt_of_one_minus_square(a: Expr) -> Expr:
    return call("sqrt", (binop("-", ONE, binop("*", a, a)),))


# min(a, b) is Python's: b only if b < a (so min(NaN, 1) is NaN, min(1, NaN) is 1); clamp is
# min(max(x, lo), hi)
_MIN = ("fcmp olt double {1}, {0}", "select i1 {r0}, double {1}, double {0}")
_MAX = ("fcmp ogt double {1}, {0}", "select i1 {r0}, double {1}, double {0}")
_CLAMP = ("fcmp ogt double {1}, {0}", "select i1 {r0}, double {1}, double {0}",
          "fcmp olt double {2}, {r1}", "select i1 {r2}, double {2}, double {r1}")
_TWO = Num(2.0)

TABLE: dict[str, Function] = {f.name: f for f in (
    # operators; comparisons give 1.0/0.0, ordered (false with a NaN) except != (true)
    _arith("+", lambda a, b: a + b, "fadd", lambda e, ab, d: binop("+", d[0], d[1])),
    _arith("-", lambda a, b: a - b, "fsub", lambda e, ab, d: binop("-", d[0], d[1])),
    _arith("*", lambda a, b: a * b, "fmul",
           lambda e, ab, d: binop("+", binop("*", d[0], ab[1]), binop("*", ab[0], d[1]))),
    _arith("/", lambda a, b: a / b, "fdiv", _d_div),
    # the C pow, as Python's ** calls it: ``nobuiltin`` keeps LLVM from rewriting pow(2, y) as
    # exp2(y), which differs from pow in the last bit now and then
    Function("^", 2, lambda a, b: a ** b, (0, 1), _d_pow, python="({0}**{1})",
             llvm=("call double @pow(double {0}, double {1}) #0",),
             llvm_decls=("declare double @pow(double, double) nounwind",
                         "attributes #0 = { nobuiltin }"), c_library=("pow",), kind="operator"),
    _compare("<", lambda a, b: float(a < b), "olt"),
    _compare("<=", lambda a, b: float(a <= b), "ole"),
    _compare(">", lambda a, b: float(a > b), "ogt"),
    _compare(">=", lambda a, b: float(a >= b), "oge"),
    _compare("==", lambda a, b: float(a == b), "oeq"),
    _compare("!=", lambda a, b: float(a != b), "une"),
    Function("neg", 1, lambda a: -a, (0,), lambda e, a, d: neg(d[0]), python="(-{0})",
             llvm=("fneg double {0}",), kind="operator"),
    # a ^ 2 (the number 2) as the lowering writes it: a*a in both backends, where evaluate()
    # and constant folding call pow (which differs from a*a in the last bit for about 0.1 % of
    # the values of a)
    Function("square", 1, lambda a: a * a, python="({0}*{0})", llvm=("fmul double {0}, {0}",),
             kind="lowered"),
    # functions of one value; floor: Python's math.floor gives an integer, so floor(-0.0) is
    # +0 (the LLVM adds +0.0)
    _math("sin", lambda a: call("cos", (a,)), intrinsic=True),
    _math("cos", lambda a: neg(call("sin", (a,))), intrinsic=True),
    _math("tan", lambda a: binop("+", ONE, binop("^", call("tan", (a,)), _TWO))),
    _math("atan", lambda a: binop("/", ONE, binop("+", ONE, binop("*", a, a)))),
    _math("atan2", None, arity=2, rule=_d_atan2),
    _math("asin", lambda a: binop("/", ONE, _sqrt_of_one_minus_square(a))),
    _math("acos", lambda a: neg(binop("/", ONE, _sqrt_of_one_minus_square(a)))),
    _math("sinh", lambda a: call("cosh", (a,))),
    _math("cosh", lambda a: call("sinh", (a,))),
    _math("exp", lambda a: call("exp", (a,)), intrinsic=True),
    _math("log", lambda a: binop("/", ONE, a), intrinsic=True),
    _math("log10", lambda a: binop("/", ONE, binop("*", Num(math.log(10.0)), a)), intrinsic=True),
    _math("sqrt", lambda a: binop("/", ONE, binop("*", _TWO, call("sqrt", (a,)))), intrinsic=True),
    _math("tanh", lambda a: binop("-", ONE, binop("^", call("tanh", (a,)), _TWO))),
    Function("floor", 1, math.floor, python="math.floor({0})",
             llvm=("call double @llvm.floor.f64(double {0})", f"fadd double {{r0}}, {_L0}"),
             llvm_decls=("declare double @llvm.floor.f64(double)",)),
    Function("abs", 1, abs, (0,), _chain(lambda a: call("sign", (a,))), python="abs({0})",
             llvm=("call double @llvm.fabs.f64(double {0})",),
             llvm_decls=("declare double @llvm.fabs.f64(double)",)),
    Function("sign", 1, _sign, python="_sign({0})",
             llvm=(f"fcmp olt double {{0}}, {_L0}", f"select i1 {{r0}}, double {_LM1}, double {_L0}",
                   f"fcmp ogt double {{0}}, {_L0}", f"select i1 {{r2}}, double {_L1}, double {{r1}}")),
    Function("step", 1, lambda x: 1.0 if x >= 0 else 0.0, python="(1.0 if {0} >= 0.0 else 0.0)",
             llvm=_truth(f"fcmp oge double {{0}}, {_L0}")),
    Function("min", 2, min, (0, 1), _d_minmax("<="), python="min({0}, {1})", llvm=_MIN),
    Function("max", 2, max, (0, 1), _d_minmax(">="), python="max({0}, {1})", llvm=_MAX),
    Function("clamp", 3, _clamp, (0, 1, 2), _d_clamp, python="min(max({0}, {1}), {2})",
             llvm=_CLAMP),
    Function("limit", 3, _clamp, (0, 1, 2), _d_clamp, python="min(max({0}, {1}), {2})",
             llvm=_CLAMP),
    # mod is C's fmod (LLVM's frem); the Python reference prints numpy's, which gives NaN where
    # math.fmod raises
    Function("mod", 2, math.fmod, (0,), lambda e, a, d: d[0], python="np.fmod({0}, {1})",
             llvm=("frem double {0}, {1}",)),
    # the lazy ones: if(c, a, b) evaluates a only when c != 0 (NaN included), b only when not;
    # and/or their second operand only when the first does not decide.  The LLVM backend
    # computes both sides and selects (IEEE arithmetic does not trap: an unused side's Inf or
    # NaN is dropped), the Python one only the side it takes.
    Function("if", 3, lambda c, a, b: a if c != 0 else b, (1, 2),
             lambda e, a, d: call("if", (a[0], d[0], d[1])), lazy=((1, True), (2, False)),
             python="({1} if {0} != 0.0 else {2})",
             llvm=(f"fcmp une double {{0}}, {_L0}", "select i1 {r0}, double {1}, double {2}")),
    Function("and", 2, lambda a, b: float(bool(a) and bool(b)), lazy=((1, True),),
             python="(1.0 if ({0} != 0.0 and {1} != 0.0) else 0.0)",
             llvm=(f"fcmp une double {{0}}, {_L0}", f"fcmp une double {{1}}, {_L0}",
                   "and i1 {r0}, {r1}", f"select i1 {{r2}}, double {_L1}, double {_L0}")),
    Function("or", 2, lambda a, b: float(bool(a) or bool(b)), lazy=((1, False),),
             python="(1.0 if ({0} != 0.0 or {1} != 0.0) else 0.0)",
             llvm=(f"fcmp une double {{0}}, {_L0}", f"fcmp une double {{1}}, {_L0}",
                   "or i1 {r0}, {r1}", f"select i1 {{r2}}, double {_L1}, double {_L0}")),
    Function("not", 1, lambda a: float(not a), python="(1.0 if {0} == 0.0 else 0.0)",
             llvm=_truth(f"fcmp oeq double {{0}}, {_L0}")),
    # der(): the solver substitutes it before any value or derivative is asked of it
    Function("der", 1),
    # tables: lookup is numpy.interp, lookup_slope the slope of the interpolant (0 outside the
    # table, where it is held); the LLVM helpers interp<k>, slope<k> are codegen.llvm's
    Function("lookup", 2, dargs=(1,),
             rule=lambda e, a, d: binop("*", call("lookup_slope", a), d[0]),
             python="_interp({0}, TX{k}, TY{k})", llvm=("call double @interp{k}(double {0})",),
             table=True),
    Function("lookup_slope", 2, python="_slope({0}, TX{k}, TY{k})",
             llvm=("call double @slope{k}(double {0})",), table=True),
)}

# name -> (minimum args, maximum args): the names the parser accepts
FUNCTIONS: dict[str, tuple[int, int]] = {f.name: (f.arity, f.arity) for f in TABLE.values()
                                         if f.kind == "function"}
# functions whose first argument names a table rather than a value
TABLE_FUNCTIONS = tuple(f.name for f in TABLE.values() if f.table)
# Pure-number implementations, used by constant folding and the reference evaluator.
NUMERIC: dict[str, Callable[..., float]] = {f.name: f.value for f in TABLE.values()
                                            if f.kind == "function" and f.value is not None}
# The reductions of a metric (``.metric``, ``elevesc sweep --metric``): a result's column (a
# series over time) to one number.  Name -> the numbers of arguments it takes: the series alone,
# or with a time window ``t0, t1`` [s] (``at``: the series and the time; ``time_to``: the series
# and the level, then the window).  They are not functions of values: the parser accepts them in
# a metric only, and eleves_cir/analyses/metrics.py gives them their values.  ``max`` and ``min``
# of two arguments stay the functions of two values above (hence no window of one bound).
REDUCTIONS: dict[str, tuple[int, ...]] = {
    "final": (1, 3), "initial": (1, 3), "max": (1, 3), "min": (1, 3), "mean": (1, 3),
    "rms": (1, 3), "integral": (1, 3), "at": (2,), "time_to": (2, 4)}


def is_reduction(e: Expr) -> bool:
    """``e`` is a call of a reduction (``max(x)``, ``max(x, t0, t1)``; not ``max(a, b)``)."""
    if not isinstance(e, Call) or e.fn not in REDUCTIONS:
        return False
    arity = FUNCTIONS.get(e.fn)
    return arity is None or not arity[0] <= len(e.args) <= arity[1]


BINARY: dict[str, Callable[[float, float], float]] = {
    f.name: f.value for f in TABLE.values() if f.kind == "operator" and f.arity == 2}  # type: ignore[misc]
_NEG = TABLE["neg"]

ZERO = Num(0.0)
ONE = Num(1.0)
# the recorders of the value comparisons that parameters decide (innermost last; empty: none)
_RECORDER: list = []


class ExprError(ValueError):
    """A formula that cannot be evaluated or differentiated (division by zero, NaN, ...)."""

    def __init__(self, message: str, span: Span | None = None):
        super().__init__(message)
        self.span = span


# ---------------------------------------------------------------------------------------------
# traversal

def walk(e: Expr, once: bool = False) -> Iterable[Expr]:
    """All nodes of ``e``, iteratively (deep trees must not hit the recursion limit).

    ``once``: a sub-tree shared by several parents (substitution shares them: an eliminated
    place's definition in each of its users) is visited once, by identity."""
    stack = [e]
    seen: set[int] = set()
    while stack:
        n = stack.pop()
        if once and isinstance(n, (Neg, Bin, Call)):
            if id(n) in seen:
                continue
            seen.add(id(n))
        yield n
        if isinstance(n, Neg):
            stack.append(n.a)
        elif isinstance(n, Bin):
            stack.append(n.b)
            stack.append(n.a)
        elif isinstance(n, Call):
            stack.extend(reversed(n.args))


def symbols(e: Expr) -> set[str]:
    """Names used by ``e`` (table names given to ``lookup`` included); shared sub-trees are
    visited once."""
    return {n.name for n in walk(e, once=True) if isinstance(n, Sym)}


def der_targets(e: Expr) -> set[str]:
    """Names appearing directly inside ``der()``."""
    out: set[str] = set()
    for n in walk(e):
        if isinstance(n, Call) and n.fn == "der":
            out |= symbols(n.args[0])
    return out


def substitute(e: Expr, f: Callable[[Sym], Expr | None]) -> Expr:
    """Replace every symbol ``s`` for which ``f(s)`` is not None, then fold constants."""
    return _map(e, f)


def _map(e: Expr, f: Callable[[Sym], Expr | None]) -> Expr:
    """Rebuild ``e`` bottom-up with ``f`` applied to its symbols (iterative: deep trees are fine).

    A sub-tree shared by several parents is rebuilt once and its result shared (memo by
    identity; the nodes live as long as ``e``): the work is the size of the DAG, not of the
    tree it stands for."""
    out: list[Expr] = []
    memo: dict[int, Expr] = {}
    stack: list[tuple[Expr, bool]] = [(e, False)]
    while stack:
        n, done = stack.pop()
        if not done and id(n) in memo:
            out.append(memo[id(n)])
            continue
        if isinstance(n, Sym):
            r = f(n)
            out.append(n if r is None else r)
            continue
        if isinstance(n, Num):
            out.append(n)
            continue
        if not done:
            stack.append((n, True))
            if isinstance(n, Neg):
                stack.append((n.a, False))
            elif isinstance(n, Bin):
                stack.append((n.b, False))
                stack.append((n.a, False))
            elif isinstance(n, Call):
                kids = n.args[1:] if n.fn in TABLE_FUNCTIONS and n.args else n.args
                stack.extend((a, False) for a in reversed(kids))
            else:
                raise TypeError(n)
            continue
        if isinstance(n, Neg):
            out.append(neg(out.pop(), n.span))
        elif isinstance(n, Bin):
            b = out.pop()
            a = out.pop()
            out.append(binop(n.op, a, b, n.span))
        else:
            assert isinstance(n, Call)
            table = n.fn in TABLE_FUNCTIONS and bool(n.args)
            k = len(n.args) - 1 if table else len(n.args)
            args = tuple(out[len(out) - k:]) if k else ()
            del out[len(out) - k:]
            if table:
                head = n.args[0]
                if isinstance(head, Sym):
                    r = f(head)
                    head = head if r is None else r
                args = (head, *args)
            out.append(call(n.fn, args, n.span))
        memo[id(n)] = out[-1]
    return out[0]


def rename(e: Expr, mapping: Mapping[str, str]) -> Expr:
    return _map(e, lambda s: Sym(mapping[s.name], s.span) if s.name in mapping else None)


# ---------------------------------------------------------------------------------------------
# smart constructors: constant folding and the simplifications that keep Jacobians small

def _num(v: float, span: Span | None = None, tree: Expr | None = None) -> Num:
    if v != v or v in (math.inf, -math.inf):
        raise ExprError(f"the expression evaluates to {v}", span)
    return Num(0.0 if v == 0 else float(v), span=span, tree=tree)


def _leaf(a: Num) -> Expr:
    """The tree of a number: its own, or the number itself (a literal, without unit or span)."""
    return a.tree if a.tree is not None else (a if a.unit is None and a.span is None else Num(a.value))


def neg(a: Expr, span: Span | None = None) -> Expr:
    if isinstance(a, Num):
        return _num(-a.value, span, None if a.tree is None else Neg(a.tree))
    if isinstance(a, Neg):
        return a.a
    return Neg(a, span)


def binop(op: str, a: Expr, b: Expr, span: Span | None = None) -> Expr:
    if isinstance(a, Num) and isinstance(b, Num):
        if op == "/" and b.value == 0:
            raise ExprError("division by zero", span)
        tree = (None if a.tree is None and b.tree is None
                else Bin(op, _leaf(a), _leaf(b)))
        try:
            return _num(BINARY[op](a.value, b.value), span, tree)
        except (OverflowError, ZeroDivisionError, TypeError) as exc:
            raise ExprError(f"cannot evaluate {a.value} {op} {b.value}: {exc}", span) from None
    if op == "+":
        if a == ZERO:
            return b
        if b == ZERO:
            return a
        if isinstance(b, Neg):
            return binop("-", a, b.a, span)
    elif op == "-":
        if b == ZERO:
            return a
        if a == ZERO:
            return neg(b, span)
        if isinstance(b, Neg):
            return binop("+", a, b.a, span)
    elif op == "*":
        if a == ZERO or b == ZERO:
            return ZERO
        if a == ONE:
            return b
        if b == ONE:
            return a
        if a == Num(-1.0):
            return neg(b, span)
        if b == Num(-1.0):
            return neg(a, span)
        if isinstance(a, Neg) and isinstance(b, Neg):
            return binop("*", a.a, b.a, span)
        if isinstance(b, Num) and not isinstance(a, Num):
            return Bin("*", b, a, span)  # constants first: one canonical form
    elif op == "/":
        if b == ONE:
            return a
        if a == ZERO and b != ZERO:
            return ZERO
    elif op == "^":
        if b == ONE:
            return a
        if b == ZERO:
            return ONE
    return Bin(op, a, b, span)


def call(fn: str, args: tuple[Expr, ...], span: Span | None = None) -> Expr:
    if fn == "if":
        c, a, b = args
        if isinstance(c, Num):
            return a if c != ZERO else b  # (a comparison that a parameter's value decides is kept)
        if a == b:
            return a
        return Call(fn, args, span)
    # of its own arity only: max(x) and max(x, t0, t1) are a metric's reductions (REDUCTIONS)
    if fn in NUMERIC and len(args) == TABLE[fn].arity and all(isinstance(a, Num) for a in args):
        tree = (None if all(a.tree is None for a in args)  # type: ignore[union-attr]
                else Call(fn, tuple(_leaf(a) for a in args)))  # type: ignore[arg-type]
        try:
            return _num(NUMERIC[fn](*(a.value for a in args)), span, tree)  # type: ignore[union-attr]
        except (ValueError, OverflowError, ZeroDivisionError) as exc:
            vals = ", ".join(f"{a.value:g}" for a in args)  # type: ignore[union-attr]
            raise ExprError(f"cannot evaluate {fn}({vals}): {exc}", span) from None
    return Call(fn, args, span)


def fold(e: Expr) -> Expr:
    """Constant-fold a tree (the constructors fold as they go)."""
    return _map(e, lambda s: None)


# ---------------------------------------------------------------------------------------------
# symbolic differentiation

def diff(e: Expr, x: str) -> Expr:
    """d e / d x, folded.  ``der(y)`` is treated as an independent symbol (``der(y)`` of y).

    The rules are the rows of :data:`TABLE`.  Iterative (an explicit stack): the derivative of
    a very deep tree does not hit the recursion limit.
    """
    out: list[Expr] = []
    # (node, its row and operands once its operands' derivatives are on ``out``)
    stack: list[tuple[Expr, Function | None, tuple[Expr, ...]]] = [(e, None, ())]
    table = TABLE
    while stack:
        n, f, args = stack.pop()
        if f is not None:
            k = len(f.dargs)  # type: ignore[arg-type]
            ds = out[len(out) - k:]
            del out[len(out) - k:]
            out.append(f.rule(n, args, ds))  # type: ignore[misc]
            continue
        t = type(n)
        if t is Bin:
            f = table.get(n.op)  # type: ignore[attr-defined]
            args = (n.a, n.b)  # type: ignore[attr-defined]
            if f is None or f.kind != "operator":
                raise ExprError(f"cannot differentiate the operator '{n.op}'", n.span)  # type: ignore[attr-defined]
        elif t is Call:
            f = table.get(n.fn)  # type: ignore[attr-defined]
            args = n.args  # type: ignore[attr-defined]
            if f is None or f.kind != "function":
                f = _unknown_function(n)  # type: ignore[arg-type]
        elif t is Neg:
            f = _NEG
            args = (n.a,)  # type: ignore[attr-defined]
        elif isinstance(n, (Num, Sym)):
            out.append(ONE if isinstance(n, Sym) and n.name == x else ZERO)
            continue
        else:
            raise TypeError(n)
        if f.dargs is None:
            # piecewise constant; der(): the solver substitutes it before differentiating
            out.append(ZERO)
            continue
        if len(args) != f.arity:
            raise ExprError(f"cannot differentiate {f.name}() of {len(args)} arguments", n.span)  # type: ignore[attr-defined]
        stack.append((n, f, args))
        stack.extend((args[i], None, ()) for i in reversed(f.dargs))
    return out[0]


def _unknown_function(e: Call) -> Function:
    """A row for a function the table does not know: only a constant one of one operand has a
    derivative (0)."""
    if len(e.args) != 1:
        raise ExprError(f"cannot differentiate {e.fn}()", e.span)

    def rule(n: Expr, args: tuple[Expr, ...], ds: list[Expr]) -> Expr:
        if ds[0] == ZERO:
            return ZERO
        raise ExprError(f"cannot differentiate {e.fn}()", e.span)
    return Function(e.fn, 1, dargs=(0,), rule=rule)


# ---------------------------------------------------------------------------------------------
# splitting a relation into the parts of G·I + D·I' + f(I, t) = H·S(t)

@dataclass(frozen=True)
class Split:
    """A residual ``lhs - rhs`` split into its parts (paper: G·I = H·S).

    residual = Σ lin[p]·p + Σ der[p]·der(p) + nonlinear - source
    The coefficients depend on parameters only; ``source`` on parameters and time only.
    """

    lin: dict[str, Expr]
    der: dict[str, Expr]
    nonlinear: Expr
    source: Expr


def split_relation(residual: Expr, is_place: Callable[[str], bool]) -> Split:
    """Split ``residual`` into linear, derivative, nonlinear and source terms."""
    lin: dict[str, Expr] = {}
    dcoef: dict[str, Expr] = {}
    nl: list[Expr] = []
    src: list[Expr] = []

    def depends(e: Expr) -> tuple[bool, bool]:
        has_place = has_time = False
        for n in walk(e):
            if isinstance(n, Sym):
                if n.name == TIME:
                    has_time = True
                elif is_place(n.name):
                    has_place = True
            elif isinstance(n, Call) and n.fn == "der":
                has_place = True
        return has_place, has_time

    def constant(e: Expr) -> bool:
        p, t = depends(e)
        return not p and not t

    # explicit work stack of (coefficient, expression) keeps deep sums off the Python stack
    stack: list[tuple[Expr, Expr]] = [(ONE, residual)]
    while stack:
        c, e = stack.pop()
        if isinstance(e, Bin) and e.op in "+-":
            stack.append((c, e.a))
            stack.append((c if e.op == "+" else neg(c), e.b))
            continue
        if isinstance(e, Neg):
            stack.append((neg(c), e.a))
            continue
        if isinstance(e, Bin) and e.op == "*":
            if constant(e.a):
                stack.append((binop("*", c, e.a), e.b))
                continue
            if constant(e.b):
                stack.append((binop("*", c, e.b), e.a))
                continue
        if isinstance(e, Bin) and e.op == "/" and constant(e.b):
            stack.append((binop("/", c, e.b), e.a))
            continue
        if isinstance(e, Sym) and e.name != TIME and is_place(e.name):
            lin[e.name] = binop("+", lin.get(e.name, ZERO), c)
            continue
        if isinstance(e, Call) and e.fn == "der":
            inner = e.args[0]
            # der() of a linear combination of places: expand it term by term
            sub = split_relation(inner, is_place)
            if sub.der or sub.nonlinear != ZERO or depends(sub.source)[1]:
                raise ExprError("der() applies to places combined linearly with constant "
                                "coefficients", e.span)
            for p, k in sub.lin.items():
                dcoef[p] = binop("+", dcoef.get(p, ZERO), binop("*", c, k))
            continue
        has_place, _ = depends(e)
        term = binop("*", c, e)
        if has_place:
            nl.append(term)
        else:
            src.append(neg(term))
    nonlinear = _sum(nl)
    source = _sum(src)
    for n in walk(nonlinear):
        if isinstance(n, Call) and n.fn == "der":
            raise ExprError("der() must enter its relation linearly (multiplied by constants only)",
                            n.span)
    lin = {k: v for k, v in lin.items() if v != ZERO}
    dcoef = {k: v for k, v in dcoef.items() if v != ZERO}
    return Split(lin, dcoef, nonlinear, source)


def _sum(terms: list[Expr]) -> Expr:
    out: Expr = ZERO
    for t in terms:
        out = binop("+", out, t)
    return out


# ---------------------------------------------------------------------------------------------
# canonical printing (parsed back by the expression rule of grammar/cir.lark)

_PREC = {"<": 1, "<=": 1, ">": 1, ">=": 1, "==": 1, "!=": 1, "+": 2, "-": 2, "*": 3, "/": 3, "^": 5}


def format_number(v: float) -> str:
    """One stable text for a float: integers without a point, else the shortest round-trip form."""
    if v == 0:
        return "0"
    if v == int(v) and abs(v) < 1e15:
        return str(int(v))
    return repr(float(v))


def to_text(e: Expr) -> str:
    """Canonical infix text of ``e``; ``parse_expr(to_text(e)) == e`` for folded trees."""
    return _text(e, 0)


def _text(e: Expr, ctx: int) -> str:
    """Emit the pieces in order from an explicit stack: linear time, no recursion limit."""
    parts: list[str] = []
    stack: list[str | tuple[Expr, int]] = [(e, ctx)]
    while stack:
        item = stack.pop()
        if isinstance(item, str):
            parts.append(item)
            continue
        n, c = item
        if isinstance(n, Num):
            s = format_number(n.value)
            parts.append(f"({s})" if n.value < 0 and c > 0 else s)
            continue
        if isinstance(n, Sym):
            parts.append(n.name)
            continue
        seq: list[str | tuple[Expr, int]]
        if isinstance(n, Neg):
            seq = ["-", (n.a, 4)]
            if c > 2:
                seq = ["(", *seq, ")"]
        elif isinstance(n, Bin):
            p = _PREC[n.op]
            if n.op == "^":
                seq = [(n.a, 6), "^", (n.b, 4)]
            else:
                # left-associative: the right operand needs brackets at equal precedence
                seq = [(n.a, p), _sep(n.op), (n.b, p + 1)]
            if p < c or (p == 1 and c == 1):
                seq = ["(", *seq, ")"]
        elif isinstance(n, Call):
            seq = [f"{n.fn}("]
            for k, a in enumerate(n.args):
                if k:
                    seq.append(", ")
                seq.append((a, 0))
            seq.append(")")
        else:
            raise TypeError(n)
        stack.extend(reversed(seq))
    return "".join(parts)


def _sep(op: str) -> str:
    return op if op in "*/^" else f" {op} "


def tree_value(tree: Expr, params: Mapping[str, float],
               memo: dict[int, tuple[Expr, float]] | None = None) -> float:
    """The value of a number's ``tree`` (:class:`Num`) for the parameter values ``params``: the
    folding operations that made it, the same float operations in the same order (so the
    parameters' own values give the number's value to the bit, -0.0 folded to 0.0 as folding
    does).  ``memo`` (node identity -> (node, value): it keeps the nodes alive, so that an
    identity is never reused while it is in the memo) shares the work of common sub-trees.  A
    division by zero, or a value that is not finite, is an :class:`ExprError`."""
    memo = {} if memo is None else memo
    stack: list[tuple[Expr, bool]] = [(tree, False)]
    while stack:
        n, ready = stack.pop()
        key = id(n)
        if key in memo:
            continue
        t = type(n)
        if t is Num:
            memo[key] = (n, n.value)  # type: ignore[attr-defined]
            continue
        if t is Sym:
            if n.name not in params:  # type: ignore[attr-defined]
                raise ExprError(f"unknown parameter '{n.name}'")  # type: ignore[attr-defined]
            memo[key] = (n, params[n.name])  # type: ignore[attr-defined]
            continue
        kids = (n.a,) if t is Neg else (n.a, n.b) if t is Bin else n.args  # type: ignore[attr-defined]
        if not ready:
            stack.append((n, True))
            stack.extend((k, False) for k in kids if id(k) not in memo)
            continue
        vals = [memo[id(k)][1] for k in kids]
        try:
            if t is Neg:
                v = -vals[0]
            elif t is Bin:
                if n.op == "/" and vals[1] == 0:  # type: ignore[attr-defined]
                    raise ExprError("division by zero")
                v = BINARY[n.op](vals[0], vals[1])  # type: ignore[attr-defined]
            else:
                v = NUMERIC[n.fn](*vals)  # type: ignore[attr-defined]
            if v != v or v in (math.inf, -math.inf):
                raise ExprError(f"{to_text(n)} evaluates to {v}")
            memo[key] = (n, 0.0 if v == 0 else float(v))  # as _num folds
        except (ArithmeticError, ValueError, TypeError) as exc:
            if isinstance(exc, ExprError):
                raise
            raise ExprError(f"cannot evaluate {to_text(n)}: {exc}") from None
    return memo[id(tree)][1]


def evaluate(e: Expr, env: Mapping[str, float], tables: Mapping[str, tuple] | None = None,
             nums: Callable[[Num], float] | None = None) -> float:
    """Reference (slow) evaluation of a tree, for elaboration and tests.  ``nums``: the value of
    each number that depends on parameters (one with a ``tree``), where the parameters take
    other values than those the tree was built with.

    Iterative, and lazy where the generated code is (the ``lazy`` operands of :data:`TABLE`:
    the branches of ``if()``, the second operand of ``and()`` and ``or()``).  Every failure (an
    unknown name, a division by zero, a math domain error, a table without its values) is an
    :class:`ExprError` carrying the span of the sub-expression at fault.
    """
    vals: list = []
    stack: list[tuple[Expr, int]] = [(e, 0)]
    while stack:
        n, phase = stack.pop()
        if isinstance(n, Num):
            vals.append(n.value if nums is None or n.tree is None else nums(n))
        elif isinstance(n, Sym):
            if n.name not in env:
                raise ExprError(f"unknown name '{n.name}'", n.span)
            vals.append(env[n.name])
        elif isinstance(n, Neg):
            if phase == 0:
                stack.append((n, 1))
                stack.append((n.a, 0))
            else:
                vals[-1] = -vals[-1]
        elif isinstance(n, Bin):
            if phase == 0:
                stack.append((n, 1))
                stack.append((n.b, 0))
                stack.append((n.a, 0))
                continue
            b = vals.pop()
            a = vals.pop()
            if n.op == "/" and b == 0:
                raise ExprError("division by zero", n.span)
            try:
                v = BINARY[n.op](a, b)
            except (ArithmeticError, ValueError, TypeError) as exc:
                raise ExprError(f"cannot evaluate {a:g} {n.op} {b:g}: {exc}", n.span) from None
            if isinstance(v, complex):
                raise ExprError(f"cannot evaluate {a:g} {n.op} {b:g}: not a real number", n.span)
            vals.append(v)
        elif isinstance(n, Call):
            fn, args = n.fn, n.args
            f = TABLE.get(fn)
            if f is not None and f.table:
                if phase == 0:
                    if tables is None or not isinstance(args[0], Sym) or args[0].name not in tables:
                        raise ExprError(f"{fn}() of a table has no constant value here", n.span)
                    stack.append((n, 1))
                    stack.append((args[1], 0))
                    continue
                import numpy as np
                xs, ys = tables[args[0].name]  # type: ignore[index, union-attr]
                xv = vals.pop()
                vals.append(float(np.interp(xv, xs, ys)) if fn == "lookup" else table_slope(xs, ys, xv))
                continue
            if f is None or f.kind != "function" or f.value is None:
                raise ExprError(f"{fn}() has no value here", n.span)
            k = len(args)
            if phase < k:
                # operand `phase` next; a lazy one whose condition on operand 0 fails is not
                # evaluated (None in its place: the function does not read it)
                if phase and f.lazy:
                    when = dict(f.lazy).get(phase)
                    if when is not None and (vals[len(vals) - phase] != 0) != when:
                        vals.append(None)
                        stack.append((n, phase + 1))
                        continue
                stack.append((n, phase + 1))
                stack.append((args[phase], 0))
                continue
            xs_ = vals[len(vals) - k:] if k else []
            del vals[len(vals) - k:]
            try:
                v = f.value(*xs_)
            except (ArithmeticError, ValueError, TypeError) as exc:
                shown = ", ".join("-" if a is None else f"{a:g}" for a in xs_)
                raise ExprError(f"cannot evaluate {fn}({shown}): {exc}", n.span) from None
            vals.append(v)
        else:
            raise TypeError(n)
    return vals[0]


def table_slope(xs, ys, x: float) -> float:
    """Slope of the piecewise-linear interpolant at x (0 outside the table, where it is held).

    The bisection of the generated code's ``_slope`` (codegen.pysource.HELPERS, codegen.llvm's slope<k>):
    the segment [xs[lo], xs[lo + 1]] with lo the last index where xs[lo] <= x (a NaN x takes
    the first segment)."""
    n = len(xs)
    if n < 2 or x <= xs[0] or x >= xs[n - 1]:
        return 0.0
    lo, hi = 0, n - 1
    while hi - lo > 1:
        mid = (lo + hi) // 2
        if xs[mid] <= x:
            lo = mid
        else:
            hi = mid
    return (ys[hi] - ys[lo]) / (xs[hi] - xs[lo])
