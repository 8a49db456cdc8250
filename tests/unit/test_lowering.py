"""The lowering (eleves_cir/codegen/lowering.py) and the one table of the language's functions.

Trees are lowered once into a flat list of operations that both backends print: shared
sub-expressions are computed once, the branches of ``if()`` (and the second operand of
``and``/``or``) only where the reference evaluates them, a 3000-deep tree is 3000 operations and no
recursion, every function the parser accepts has its row, and both backends compute what
``expr.evaluate`` computes, bit for bit, on random trees.
"""

from __future__ import annotations

import math
import re
import struct

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eleves_cir.codegen import llvm as llvmgen
from eleves_cir.codegen import lowering as L
from eleves_cir.codegen import pysource as codegen
from eleves_cir.errors import ModelError
from eleves_cir.language import expr as E
from eleves_cir.language.parser import parse_expr

from .test_llvmgen import TABLE_DATA, TABLE_INDEX, TABLES, points, trees

A, B, C, T = E.Sym("a"), E.Sym("b"), E.Sym("c"), E.Sym(E.TIME)
PLACES = {"a": 0, "b": 1, "c": 2}


def call(fn, *args):
    return E.Call(fn, tuple(args))


def bop(op, a, b):
    return E.Bin(op, a, b)


def python_module(functions, places=PLACES, tables=TABLE_DATA, table_index=TABLE_INDEX):
    """The generated Python functions, executed with the real math module (it raises)."""
    src = codegen.HELPERS + codegen.table_source(tables)
    for name, assign in functions:
        src += "\n" + codegen.function_source(name, assign, places, table_index)
    ns: dict = {}
    exec(compile(src, "<generated>", "exec"), ns)
    return ns


def native(functions, places=PLACES, tables=TABLE_DATA, table_index=TABLE_INDEX):
    return llvmgen.compile_native(functions, places, tables, table_index)


def _bits(v: float) -> int:
    return struct.unpack("<q", struct.pack("<d", float(v)))[0]


def count(prog: L.Program, code: str) -> int:
    return sum(op.code == code for op in prog.ops)


# ---------------------------------------------------------------------------------------------
# sharing


def test_equal_subtrees_are_one_operation_whether_the_same_object_or_not():
    s1 = call("exp", bop("*", A, B))
    s2 = call("exp", bop("*", A, B))  # equal, another object
    assign = [(0, bop("+", s1, E.Num(1.0))), (1, bop("*", s2, s1)), (2, s2)]
    prog = L.lower(assign, PLACES)
    assert count(prog, "exp") == 1 and count(prog, "*") == 2 and count(prog, L.LOAD) == 2
    assert prog.stores == [(0, 5), (1, 7), (2, 3)]  # x, x, *, exp, 1.0, +, store, *, ...
    assert (prog.x_len, prog.out_len) == (2, 3)
    src = codegen.function_source("f", assign, PLACES, {})
    assert src.count("math.exp") == 1
    ir, _ = llvmgen.native_ir([("f", assign)], PLACES, [], {})
    assert ir.count("call double @llvm.exp.f64") == 1
    x = np.array([0.3, 1.7, 0.0])
    want = [math.exp(0.3 * 1.7) + 1.0, math.exp(0.3 * 1.7) ** 2, math.exp(0.3 * 1.7)]
    got_py = python_module([("f", assign)])["f"](x, 0.0, np.zeros(3))
    got_ll = native([("f", assign)])["f"](x, 0.0, np.zeros(3))
    assert [_bits(v) for v in got_py] == [_bits(v) for v in got_ll] == [_bits(v) for v in want]


def test_signed_zeros_and_different_tables_are_not_merged():
    assign = [(0, bop("/", E.Num(1.0), bop("*", A, E.Num(0.0)))),
              (1, bop("/", E.Num(1.0), bop("*", A, E.Num(-0.0)))),
              (2, call("lookup", E.Sym("T"), A)), (3, call("lookup", E.Sym("big"), A))]
    prog = L.lower(assign, PLACES, TABLE_INDEX)
    assert count(prog, L.CONST) == 3 and count(prog, "/") == 2 and count(prog, "lookup") == 2
    assert sorted(op.value for op in prog.ops if op.code == "lookup") == [0, 3]
    with np.errstate(divide="ignore"):
        out = python_module([("f", assign)])["f"](np.array([1.0, 0.0, 0.0]), 0.0, np.zeros(4))
    assert list(out[:2]) == [math.inf, -math.inf]


def test_association_order_is_kept():
    # (a + b) + c and a + (b + c) round differently: they are two computations
    left, right = bop("+", bop("+", A, B), C), bop("+", A, bop("+", B, C))
    prog = L.lower([(0, left), (1, right)], PLACES)
    assert count(prog, "+") == 4
    x = np.array([1e16, 1.0, 1.0])
    out = python_module([("f", [(0, left), (1, right)])])["f"](x, 0.0, np.zeros(2))
    assert out[0] == (1e16 + 1.0) + 1.0 and out[1] == 1e16 + (1.0 + 1.0) and out[0] != out[1]


def test_a_square_is_a_times_a_in_both_backends():
    e = bop("^", bop("+", A, B), E.Num(2.0))
    prog = L.lower([(0, e)], PLACES)
    assert [op.code for op in prog.ops] == ["x", "x", "+", "square", "store"]
    src = codegen.function_source("f", [(0, e)], PLACES, {})
    assert "**" not in src
    rng = np.random.default_rng(2)
    f_py, f_ll = python_module([("f", [(0, e)])])["f"], native([("f", [(0, e)])])["f"]
    for a, b in rng.normal(size=(500, 2)):
        s = a + b
        assert _bits(f_py(np.array([a, b, 0.0]), 0.0, np.zeros(1))[0]) == _bits(s * s)
        assert _bits(f_ll(np.array([a, b, 0.0]), 0.0, np.zeros(1))[0]) == _bits(s * s)


# ---------------------------------------------------------------------------------------------
# laziness


def test_if_evaluates_only_the_taken_branch_in_python():
    guarded = call("if", bop(">", A, E.Num(0.0)), call("sqrt", A), E.Num(0.0))
    both = call("and", bop(">", A, E.Num(0.0)), bop(">", call("log", A), E.Num(1.0)))
    either = call("or", bop("<=", A, E.Num(0.0)), bop(">", call("log", A), E.Num(1.0)))
    nested = call("if", bop(">", A, E.Num(-1.0)),
                  call("if", bop(">", A, E.Num(0.0)), call("log", A), call("asin", A)),
                  call("acos", bop("/", E.Num(1.0), A)))
    assign = [(0, guarded), (1, both), (2, either), (3, nested)]
    prog = L.lower(assign, PLACES)
    listing = prog.listing()
    assert re.search(r"when\(%\d+\) \[True\]\n  %\d+ = sqrt", listing), listing
    f_py, f_ll = python_module([("f", assign)])["f"], native([("f", assign)])["f"]
    for a in (-3.0, -0.5, 0.0, 0.5, 4.0, 1e-300):
        x = np.array([a, 0.0, 0.0])
        want = [math.sqrt(a) if a > 0 else 0.0,
                float(a > 0 and math.log(a) > 1), float(a <= 0 or math.log(a) > 1),
                (math.log(a) if a > 0 else math.asin(a)) if a > -1 else math.acos(1 / a)]
        got = f_py(x, 0.0, np.zeros(4))  # the real math module: a branch not taken would raise
        assert [_bits(v) for v in got] == [_bits(v) for v in want], a
        assert [_bits(v) for v in f_ll(x, 0.0, np.zeros(4))] == [_bits(v) for v in want], a
        assert [E.evaluate(e, {"a": a}) for _, e in assign] == want


def test_sharing_never_moves_a_computation_out_of_its_branch():
    root = call("sqrt", A)
    inside = call("if", bop(">", A, E.Num(0.0)), root, E.Num(0.0))
    # met in the branch first, then after the if: computed twice, the second time unguarded
    after = [(0, inside), (1, bop("+", inside, call("sqrt", A)))]
    prog = L.lower(after, PLACES)
    assert count(prog, "sqrt") == 2
    assert python_module([("f", after)])["f"](np.array([4.0, 0, 0]), 0.0, np.zeros(2))[1] == 4.0
    with pytest.raises(ValueError):  # the reference raises where the tree asks for sqrt(-1)
        python_module([("f", after)])["f"](np.array([-4.0, 0, 0]), 0.0, np.zeros(2))
    only = [(0, inside)]
    assert python_module([("f", only)])["f"](np.array([-4.0, 0, 0]), 0.0, np.zeros(1))[0] == 0.0
    # computed first: the branch reads it, and the LLVM backend merges the two of `after`
    before = [(0, call("sqrt", A)), (1, inside)]
    assert count(L.lower(before, PLACES), "sqrt") == 1
    ir, _ = llvmgen.native_ir([("f", after)], PLACES, [], {})
    assert ir.count("call double @llvm.sqrt.f64") == 1


def test_an_equal_lazy_expression_is_shared_and_an_empty_branch_leaves_no_region():
    def guarded():
        return call("if", bop(">", A, E.Num(0.0)), call("sqrt", A), B)
    prog = L.lower([(0, guarded()), (1, bop("*", guarded(), guarded()))], PLACES)
    assert count(prog, "if") == 1 and count(prog, "sqrt") == 1 and count(prog, L.WHEN) == 1
    assert count(prog, L.END) == 1  # the else branch is a leaf: no region
    prog = L.lower([(0, call("if", A, B, C))], PLACES)
    assert count(prog, L.WHEN) == 0
    src = codegen.function_source("f", [(0, call("if", A, B, C))], PLACES, {})
    assert "if " not in src.replace(" if ", "")  # a conditional expression, no block


# ---------------------------------------------------------------------------------------------
# depth


def _deep(depth: int, both: bool = False) -> E.Expr:
    """A tree ``depth`` levels deep: a chain of operations, functions and nested ifs whose
    first branch holds the level below (``both``: the second too, the same object: a DAG of
    ``depth`` nodes standing for a tree of 2^(depth/4) of them)."""
    e: E.Expr = A
    for k in range(depth):
        m = k % 4
        if m == 0:
            e = bop("+", e, E.Num(1.0 + k))
        elif m == 1:
            e = bop("*", E.Num(0.5), e)
        elif m == 2:
            e = call("atan", e)
        else:
            e = call("if", bop(">", B, E.Num(float(k))), call("sqrt", call("abs", e)),
                     e if both else bop("-", B, E.Num(1.0)))
    return e


def test_a_3000_deep_expression_is_lowered_and_printed_without_recursion():
    from ..errors.test_scale import shallow_stack
    deep = _deep(3000)
    dag = _deep(3000, both=True)
    env = {"a": 0.75, "b": 1500.5, "c": 0.0}
    x = np.array([0.75, 1500.5, 0.0])
    assign = [(0, deep), (1, bop("-", deep, A)), (2, dag)]
    with shallow_stack():
        prog = L.lower(assign[:2], PLACES)
        src = codegen.function_source("f", assign[:2], PLACES, {})
        ns: dict = {}
        exec(compile(src, "<deep>", "exec"), ns)
        got = ns["f"](x, 0.0, np.zeros(2))
        eager = L.lower(assign, PLACES, lazy=False)
        ir, _ = llvmgen.native_ir([("f", assign)], PLACES, [], {})
        want = [E.evaluate(deep, env), E.evaluate(dag, env)]
    assert count(prog, "atan") == 750 and count(prog, L.WHEN) == 2 * 750
    # the first atan, below every if, is the same sub-expression in both trees: shared
    assert count(eager, "atan") == 2 * 750 - 1 and count(eager, L.WHEN) == 0
    assert max(len(line) - len(line.lstrip()) for line in src.splitlines()) == 8  # 2 blocks
    assert got[0] == want[0] and got[1] == want[0] - 0.75
    assert ir.count("call double @atan(") >= 1500 and "fn0.p1" in ir  # cut into parts
    f = llvmgen.compile_native([("f", assign)], PLACES, [], {})["f"]
    assert list(f(x, 0.0, np.zeros(3))) == [got[0], got[1], want[1]]


def test_lazy_lowering_repeats_what_both_branches_hold_no_more_often_than_the_tree():
    # the documented limit: the lazy list computes a sub-expression of both branches in each
    # (the old Python backend wrote every tree out whole, shared or not)
    dag = _deep(4 * 6, both=True)
    in_tree = sum(isinstance(n, E.Call) and n.fn == "atan" for n in E.walk(dag))
    assert in_tree == 2 + 4 + 8 + 16 + 32 + 64
    assert count(L.lower([(0, dag)], PLACES), "atan") == in_tree
    assert count(L.lower([(0, dag)], PLACES, lazy=False), "atan") == 6
    x = np.array([0.75, 20.5, 0.0])
    got = python_module([("f", [(0, dag)])])["f"](x, 0.0, np.zeros(1))[0]
    assert got == E.evaluate(dag, {"a": 0.75, "b": 20.5})


# ---------------------------------------------------------------------------------------------
# the table


def test_the_table_covers_every_function_and_operator_the_parser_accepts():
    for name, (lo, hi) in E.FUNCTIONS.items():
        f = E.TABLE[name]
        assert f.kind == "function" and lo == hi == f.arity
        operands = ["T", "a"] if f.table else ["a", "b", "c"][:f.arity]
        tree = parse_expr(f"{name}({', '.join(operands)})")
        assert isinstance(tree, E.Call) and tree.fn == name
        if name == "der":
            assert not f.python and not f.llvm and f.value is None
            with pytest.raises(L.CodegenError, match="no code for der"):
                L.lower([(0, tree)], PLACES, TABLE_INDEX)
            continue
        assert f.python and f.llvm, name
        assert (f.value is None) == f.table, name  # a value for every function but tables
        tables = {"T": 0}
        ns = python_module([("f", [(0, tree)])], tables=[TABLES["T"]], table_index=tables)
        nf = native([("f", [(0, tree)])], tables=[TABLES["T"]], table_index=tables)["f"]
        x = np.array([0.3, 0.2, 0.9])
        assert _bits(ns["f"](x, 0.0, np.zeros(1))[0]) == _bits(nf(x, 0.0, np.zeros(1))[0]), name
    with pytest.raises(ModelError):
        parse_expr("frobnicate(a)")
    operators = {"+": "a + b", "-": "a - b", "*": "a*b", "/": "a/b", "^": "a^b", "neg": "-a",
                 **{op: f"a {op} b" for op in E.COMPARISONS}}
    assert {f.name for f in E.TABLE.values() if f.kind == "operator"} == set(operators)
    for name, text in operators.items():
        tree = parse_expr(text)
        assert (tree.op if isinstance(tree, E.Bin) else "neg") == name
        assert E.TABLE[name].python and E.TABLE[name].llvm and E.TABLE[name].value


def test_every_template_reads_its_operands_and_earlier_results_only():
    for f in E.TABLE.values():
        if not f.python:
            continue
        for m, instr in enumerate(f.llvm):
            fields = set(re.findall(r"\{(\w+)\}", instr))
            assert fields <= {*map(str, range(f.arity)), "k", *(f"r{i}" for i in range(m))}, f.name
        fields = set(re.findall(r"\{(\w+)\}", f.python))
        operands = {str(i) for i in range(1 if f.table else f.arity)}
        assert fields - {"k"} == operands, f.name
        assert ("k" in fields) == f.table
        for lazy, _ in f.lazy:  # the condition is operand 0 and is evaluated first
            assert 0 < lazy < f.arity


def test_the_parser_names_come_from_the_table():
    assert set(E.FUNCTIONS) == {f.name for f in E.TABLE.values() if f.kind == "function"}
    assert E.TABLE_FUNCTIONS == ("lookup", "lookup_slope")
    assert set(E.NUMERIC) == {n for n, f in E.TABLE.items()
                              if f.kind == "function" and f.value is not None}


@pytest.mark.parametrize("name", list(TABLES))
def test_evaluate_slope_is_the_generated_bisection(name):
    xs, ys = TABLES[name]
    ns = python_module([])
    mids = [(p + q) / 2 for p, q in zip(xs, xs[1:])]
    for v in [*xs, *mids, xs[0] - 1.0, xs[-1] + 1.0, math.nan, math.inf, -math.inf]:
        want = ns["_slope"](v, np.array(xs), np.array(ys))
        assert _bits(E.table_slope(xs, ys, v)) == _bits(want), v


# ---------------------------------------------------------------------------------------------
# random trees: both backends compute what expr.evaluate computes


def _squares(e: E.Expr) -> E.Expr:
    """``e`` as the backends compute it, for evaluate(): a ^ 2 is a*a there (evaluate and
    constant folding call pow, which differs from a*a in the last bit for about 0.1 % of a)."""
    out: list[E.Expr] = []
    stack: list[tuple[E.Expr, bool]] = [(e, False)]
    while stack:
        n, done = stack.pop()
        kids = (n.a,) if isinstance(n, E.Neg) else (n.a, n.b) if isinstance(n, E.Bin) else \
            n.args if isinstance(n, E.Call) else ()
        if not kids:
            out.append(n)
            continue
        if not done:
            stack.append((n, True))
            stack.extend((k, False) for k in reversed(kids))
            continue
        new = out[len(out) - len(kids):]
        del out[len(out) - len(kids):]
        if isinstance(n, E.Neg):
            out.append(E.Neg(new[0]))
        elif isinstance(n, E.Bin):
            sq = n.op == "^" and isinstance(n.b, E.Num) and n.b.value == 2
            out.append(E.Bin("*", new[0], new[0]) if sq else E.Bin(n.op, new[0], new[1]))
        else:
            out.append(E.Call(n.fn, tuple(new)))
    return out[0]


def _same(ref: float, got: float, floor: bool) -> bool:
    if math.isnan(ref) or math.isnan(got):
        return math.isnan(ref) and math.isnan(got)
    # math.floor gives an integer, whose zero has no sign: -floor(0.5) is 0 for evaluate and the
    # Python backend, -0.0 in the native code (which computes in floats)
    return _bits(ref) == _bits(got) or (floor and ref == got == 0.0)


@pytest.mark.filterwarnings("ignore::hypothesis.errors.HypothesisWarning")
# derandomize: the same examples on every run (widen max_examples locally to explore)
@settings(max_examples=300, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(st.lists(trees, min_size=1, max_size=4), points)
def test_random_trees_both_backends_compute_what_evaluate_computes(exprs, pts):
    # a sub-tree shared by two outputs, and the same lazy one twice, exercise the sharing
    assign = list(enumerate(exprs)) + [(len(exprs), E.Bin("+", exprs[0], exprs[-1])),
                                       (len(exprs) + 1, E.Call("if", (A, exprs[-1], exprs[0])))]
    n = len(assign)
    ns = python_module([("f", assign)])
    nf = native([("f", assign)])["f"]
    refs = [_squares(e) for _, e in assign]
    floors = [any(isinstance(m, E.Call) and m.fn == "floor" for m in E.walk(e)) for _, e in assign]
    for *xv, t in pts:
        env = {"a": float(xv[0]), "b": float(xv[1]), "c": float(xv[2]), E.TIME: float(t)}
        x = np.array(xv, float)
        with np.errstate(all="ignore"):
            try:
                py = ns["f"](x, np.float64(t), np.zeros(n))
            except (ArithmeticError, ValueError, TypeError):
                py = None  # the reference raises (a domain error): evaluate must too, somewhere
            ll = nf(x, float(t), np.zeros(n))
        failed = False
        for k, ref_tree in enumerate(refs):
            try:
                with np.errstate(all="ignore"):
                    ref = float(E.evaluate(ref_tree, env, TABLES))
            except (E.ExprError, OverflowError):
                failed = True
                continue  # no value (a division by zero, a domain error): nothing to compare
            if py is not None:
                assert _same(ref, float(py[k]), floors[k]), (k, xv, t, ref, py[k])
            assert _same(ref, float(ll[k]), floors[k]), (k, xv, t, ref, ll[k])
        # the Python function raises only where the reference raises for one of its outputs
        assert py is not None or failed, (xv, t)


@pytest.mark.filterwarnings("ignore::hypothesis.errors.HypothesisWarning")
@settings(max_examples=150, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow])
@given(st.lists(trees, min_size=1, max_size=4))
def test_value_numbers_flatten_a_lazy_list_into_the_eager_one(exprs):
    """Operations of equal value number compute the same value: printed without its regions
    (an operation per value number), the lazy list is the eager one, instruction for
    instruction."""
    assign = list(enumerate(exprs)) + [(len(exprs), E.Call("if", (A, exprs[-1], exprs[0])))]
    texts = []
    for lazy in (True, False):
        prog = L.lower(assign, PLACES, TABLE_INDEX, lazy=lazy)
        texts.append(llvmgen._function_ir(0, prog, len(TABLE_DATA), set(), set()))
    assert texts[0] == texts[1]
