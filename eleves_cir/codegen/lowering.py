"""Lowering: the expression trees of one generated function -> one flat list of operations.

Every backend prints this list (:mod:`eleves_cir.codegen.pysource` as Python, :mod:`eleves_cir.codegen.llvm`
as LLVM IR) and nothing else: what each operation means is its row of
:data:`eleves_cir.language.expr.TABLE`, and the trees are walked once, here, iteratively (a 3000-deep
expression is a list of 3000 operations, not 3000 Python frames).

The list is SSA-like: operation ``i`` computes one value from the values of earlier operations
(``args``, indices into the list); an operation's code is the name of its row (``"+"``,
``"sin"``, ``"if"``, ``"neg"``, ``"square"``...) or one of

- ``const`` (``value``: the number), ``x`` (``value``: the index j of x[j]), ``t``, and
  ``param`` (``value``: the index k of a run-time number, the k-th entry of the parameter
  vector of the generated code: a number that depends on the net's parameters, see
  :mod:`eleves_cir.reduction.params`): the leaves.  They have no position: a backend writes
  them where it likes (inline, or loaded once);
- ``store`` (``value``: k): out[k] = the value of ``args[0]``, in the order of the assignments
  (the last store to an entry wins);
- ``when`` (``value``: True or False) ... ``end``: a region, whose operations are evaluated only
  when ``args[0]`` is non-zero (True; a NaN is non-zero) or zero (False).

**Shared sub-expressions** are computed once: operations are hash-consed on their structure
(code, value and the value numbers of their operands), so equal sub-trees, whether the same
object or not, give one operation.  ``vn`` is that value number: two operations with the same
``vn`` compute the same value from the same inputs, bit for bit (same operations, same operands,
same order: sharing never reassociates).  Constants are keyed by their bits (0.0 and -0.0 differ).
The one rewrite is ``a ^ 2`` (the number 2): ``square(a)``, a*a, as both backends computed it.

**Laziness.** The reference semantics evaluates only the taken branch of ``if(c, a, b)`` and the
second operand of ``and``/``or`` only when the first does not decide (the ``lazy`` column of the
table): ``if(x > 0, sqrt(x), 0)`` must not take the root of a negative number in Python, where it
raises.  So a lazy operand is lowered inside a region (``when c`` ... ``end``), and an
operation is shared only where it is available: computed before, in the same region or one that
encloses it.  A sub-expression first met inside a branch and again after the ``if`` is computed
twice (once in the branch, once after): never where the reference would not compute it.  The
Python backend prints the regions as ``if`` blocks.  A backend whose arithmetic cannot trap
asks for ``lower(..., lazy=False)``: no regions, both branches computed and one selected (IEEE
arithmetic drops an unused branch's Inf or NaN), every sub-expression once; codegen.llvm does, and
its IR is the one it wrote from the trees before this module existed, byte for byte.  (It could
also flatten a lazy list, merging the operations of equal ``vn``; the eager list avoids the
lazy one's limit, see :func:`lower`.)

A region holds at least one operation other than a leaf (an empty one is not written), and every
operation but a ``store`` is used: by a later operation, a ``when`` or a ``store``.

Only indices and numbers reach the list: a place is its index, a table its index, and names
never reach a backend.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import NamedTuple

from ..language import expr as E

CONST, LOAD, TIME, STORE, WHEN, END = "const", "x", "t", "store", "when", "end"
PARAM = "param"
LEAVES = (CONST, LOAD, TIME, PARAM)
SQUARE = "square"
_INF = math.inf
_TWO = E.Num(2.0)


def _is_two(b: E.Expr) -> bool:
    """Whether ``a ^ b`` is a square (b the number 2): compared as numbers, so that a run-time
    number's value 2 is a decision of the build (:mod:`eleves_cir.reduction.params`)."""
    return type(b) is E.Num and b == _TWO


class CodegenError(ValueError):
    """An expression no backend can write (an unresolved name, ``der()``, a non-finite number)."""


class Op(NamedTuple):
    code: str
    args: tuple[int, ...]
    value: float | int | bool | None
    vn: int  # value number (-1 for store, when and end)


@dataclass(frozen=True)
class Program:
    """The operations of one generated function ``f(x, t, out)``, in the order of evaluation.

    ``x_len``: entries of x read (1 + the largest index), ``out_len``: entries of out written,
    ``p_len``: entries of the parameter vector read."""

    ops: tuple[Op, ...]
    x_len: int
    out_len: int
    p_len: int = 0

    @property
    def stores(self) -> list[tuple[int, int]]:
        """(k, operation) of each ``out[k] = ...``, in order."""
        return [(int(op.value), op.args[0]) for op in self.ops  # type: ignore[arg-type]
                if op.code == STORE]

    def uses(self) -> list[int]:
        """How many operations (``when`` and ``store`` included) read each operation."""
        n = [0] * len(self.ops)
        for op in self.ops:
            for a in op.args:
                n[a] += 1
        return n

    def listing(self) -> str:
        """One line per operation (for tests and for reading)."""
        out, depth = [], 0
        for i, op in enumerate(self.ops):
            if op.code == END:
                depth -= 1
            args = ", ".join(f"%{a}" for a in op.args)
            val = "" if op.value is None else f" [{op.value!r}]"
            out.append(f"{'  ' * depth}%{i} = {op.code}({args}){val}")
            if op.code == WHEN:
                depth += 1
        return "\n".join(out)


def lower(assignments: Sequence[tuple[int, E.Expr]], places: Mapping[str, int],
          tables: Mapping[str, int] | None = None, lazy: bool = True,
          params: Callable[[E.Num], int] | None = None) -> Program:
    """The :class:`Program` of ``out[k] = expr`` for each (k, expr), in order.

    ``places`` maps a place's name to its index in x (``time`` is t; another name is a
    :class:`CodegenError`), ``tables`` a table's name to its index.  Iterative throughout;
    sub-trees shared by several parents (as substitution shares them) are walked once.

    ``params``: the index in the parameter vector of a number that depends on parameters (one
    with a ``tree``); without it such a number is a constant like the others.

    ``lazy=False`` is for a backend whose arithmetic does not trap (LLVM's IEEE operations): no
    regions, every operand of ``if``, ``and``, ``or`` computed, every sub-expression once.  It
    is the list such a backend would make by flattening the lazy one, in the same order, but
    it also stays linear where the lazy one is not: a sub-expression that can raise, met under
    both branches of nested ifs (``if(c1, sqrt(e), e)`` with e an ``if`` of the same shape), is
    lowered once per branch, so as many times as the tree (not the DAG) holds it."""
    tables = tables or {}
    table = E.TABLE
    Num, Sym, Bin, Neg, Call = E.Num, E.Sym, E.Bin, E.Neg, E.Call
    copysign = math.copysign
    ops: list[Op] = []
    vns: list[int] = []             # ops[i].vn
    classes: dict[tuple, int] = {}  # structure -> value number (in every region)
    avail: dict[int, int] = {}      # value number -> the operation computing it, where available
    added: list[int] = []           # the value numbers made available, in order (undone at a
    #                                 region's end)
    seen: dict[int, int] = {}       # id(tree node) -> its operation (valid while available)
    leaves: dict = {}               # name, number or None (time) -> its leaf (in every region)
    # the open regions: [condition, when, index of its ``when`` or None, mark in added]; a
    # region is written at its first operation that is not a leaf, so an empty one leaves none
    regions: list[list] = []
    x_len = out_len = p_len = 0

    def new_leaf(n: E.Expr, key) -> int:
        nonlocal x_len, p_len
        if type(n) is Num:
            v = float(n.value)
            if v - v != 0.0:
                raise CodegenError(f"non-finite constant {v}")
            if type(key) is tuple and key[0] == PARAM:
                k = key[1]
                p_len = max(p_len, k + 1)
                op = Op(PARAM, (), k, classes.setdefault(key, len(classes)))
            else:
                op = Op(CONST, (), v, classes.setdefault((CONST, v, copysign(1.0, v)), len(classes)))
        elif type(n) is not Sym:
            raise CodegenError(f"cannot generate code for {n!r}")
        elif n.name == E.TIME:
            op = Op(TIME, (), None, classes.setdefault((TIME,), len(classes)))
        else:
            j = places.get(n.name)
            if j is None:
                raise CodegenError(f"unresolved name '{n.name}'")
            j = int(j)
            if j < 0:
                raise CodegenError(f"negative place index {j}")
            x_len = max(x_len, j + 1)
            op = Op(LOAD, (), j, classes.setdefault((LOAD, j), len(classes)))
        leaves[key] = len(ops)
        ops.append(op)
        vns.append(op.vn)
        return len(ops) - 1

    def forget(n_ops: int, n_added: int) -> None:
        """Drop the operations from n_ops on (a lazy expression found available after all)."""
        nonlocal seen, leaves
        while len(added) > n_added:
            del avail[added.pop()]
        del ops[n_ops:], vns[n_ops:]
        seen = {key: i for key, i in seen.items() if i < n_ops}
        leaves = {key: i for key, i in leaves.items() if i < n_ops}
        for r in regions:  # an enclosing region written by what is forgotten is not
            if r[2] is not None and r[2] >= n_ops:
                r[2] = None

    for k, root in assignments:
        k = int(k)
        if k < 0:
            raise CodegenError(f"negative output index {k}")
        vals: list[int] = []
        # (node, phase, marks): phase 0 first visit; for a lazy call, phase p: operands 0..p-1
        # are done, and marks = (lengths of ops and added at its start)
        stack: list[tuple[E.Expr, int, tuple | None]] = [(root, 0, None)]
        while stack:
            n, phase, marks = stack.pop()
            tn = type(n)
            if phase == 0:
                if tn is Sym or tn is Num:
                    if tn is Sym:
                        key = n.name
                    elif params is not None and n.tree is not None:
                        slot = int(params(n))
                        if slot < 0:
                            raise CodegenError(f"negative parameter index {slot}")
                        key = (PARAM, slot)
                    else:
                        v = n.value
                        key = v if v else (v, copysign(1.0, v))  # 0.0 and -0.0 differ
                    i = leaves.get(key)
                    vals.append(new_leaf(n, key) if i is None else i)
                    continue
                i = seen.get(id(n))
                if i is not None and avail.get(vns[i]) == i:
                    vals.append(i)
                    continue
                if tn is Bin:
                    f = table.get(n.op)
                    if f is None or f.kind != "operator":
                        raise CodegenError(f"cannot generate code for the operator '{n.op}'")
                    stack.append((n, 1, None))
                    b = n.b
                    if not (n.op == "^" and _is_two(b)):
                        stack.append((b, 0, None))
                    stack.append((n.a, 0, None))
                elif tn is Neg:
                    stack.append((n, 1, None))
                    stack.append((n.a, 0, None))
                elif tn is Call:
                    f = table.get(n.fn)
                    if f is None or f.kind != "function" or not (f.python or f.llvm):
                        raise CodegenError(f"no code for {n.fn}()")
                    args = n.args
                    if f.table:
                        head = args[0] if args else None
                        if len(args) != 2 or type(head) is not Sym or head.name not in tables:
                            raise CodegenError(f"{n.fn}() of an unknown table")
                        stack.append((n, 1, None))
                        stack.append((args[1], 0, None))
                        continue
                    if len(args) != f.arity:
                        raise CodegenError(f"{n.fn}() takes {f.arity} argument(s), not {len(args)}")
                    if f.lazy and lazy:
                        stack.append((n, 1, (len(ops), len(added))))
                        stack.append((args[0], 0, None))
                        continue
                    stack.append((n, 1, None))
                    stack.extend((a, 0, None) for a in reversed(args))
                else:
                    new_leaf(n, None)  # raises: not an expression node
                continue
            # every operand is done (phase 1), or a lazy call's operand phase - 1 is
            value = None
            if tn is Bin:
                code = n.op
                if code == "^" and _is_two(n.b):
                    code, args = SQUARE, (vals.pop(),)
                else:
                    b = vals.pop()
                    args = (vals.pop(), b)
            elif tn is Neg:
                code, args = "neg", (vals.pop(),)
            else:
                code = n.fn
                f = table[code]
                if f.table:
                    value = int(tables[n.args[0].name])
                    args = (vals.pop(),)
                elif not f.lazy or not lazy:
                    m = len(n.args)
                    args = tuple(vals[len(vals) - m:])
                    del vals[len(vals) - m:]
                else:
                    lazy = dict(f.lazy)
                    if phase >= 2 and phase - 1 in lazy:  # the region of operand phase - 1 ends
                        r = regions.pop()
                        if r[2] is not None:
                            ops.append(Op(END, (), None, -1))
                            vns.append(-1)
                        while len(added) > r[3]:
                            del avail[added.pop()]
                    if phase < f.arity:
                        when = lazy.get(phase)
                        if when is not None:
                            regions.append([vals[len(vals) - phase], when, None, len(added)])
                        stack.append((n, phase + 1, marks))
                        stack.append((n.args[phase], 0, None))
                        continue
                    m = f.arity
                    args = tuple(vals[len(vals) - m:])
                    del vals[len(vals) - m:]
                    vn = classes.get((code, None, *[vns[a] for a in args]))
                    if vn is not None and vn in avail:
                        # the same lazy expression is available: forget what this one made
                        forget(*marks)  # type: ignore[misc]
                        vals.append(avail[vn])
                        continue
            # hash-consing: one operation per structure, where it is available
            if len(args) == 2:
                key = (code, value, vns[args[0]], vns[args[1]])
            elif len(args) == 1:
                key = (code, value, vns[args[0]])
            else:
                key = (code, value, *[vns[a] for a in args])
            vn = classes.get(key)
            if vn is None:
                vn = classes[key] = len(classes)
                i = -1
            else:
                i = avail.get(vn, -1)
            if i < 0:
                if regions and regions[-1][2] is None:
                    for r in regions:
                        if r[2] is None:
                            r[2] = len(ops)
                            ops.append(Op(WHEN, (r[0],), r[1], -1))
                            vns.append(-1)
                i = len(ops)
                ops.append(Op(code, args, value, vn))
                vns.append(vn)
                avail[vn] = i
                added.append(vn)
            seen[id(n)] = i
            vals.append(i)
        ops.append(Op(STORE, (vals.pop(),), k, -1))
        vns.append(-1)
        out_len = max(out_len, k + 1)
    return Program(tuple(ops), x_len, out_len, p_len)
