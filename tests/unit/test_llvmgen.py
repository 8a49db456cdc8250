"""The LLVM back end (llvmgen) computes what the lazy Python reference of codegen computes.

The reference is ``codegen.function_source`` executed as Python on numpy
float64 scalars, with the math functions falling back to numpy's IEEE value where Python's
``math`` raises (``sqrt(-1)``, ``exp(1000)``): the native code has no exceptions and gives the
IEEE Inf/NaN there, as the numba back end does.  Results must agree to 1e-15 relative (NaN where
NaN, the same sign of zero), which in practice is bit for bit.
"""

from __future__ import annotations

import math
import struct
import time

import numba
import numpy as np
import pytest
from hypothesis import HealthCheck, given, reject, settings
from hypothesis import strategies as st
from numba import types

from eleves_cir.codegen import llvm as llvmgen
from eleves_cir.codegen import pysource as codegen
from eleves_cir.language import expr as E
from eleves_cir.net import load_net
from eleves_cir.stepping.kernel import NATIVE_FUNCTION_TYPE, NATIVE_SIGNATURE
from eleves_cir.stepping.solver import build_system

from ..conftest import NETLISTS

A, B, C, T = E.Sym("a"), E.Sym("b"), E.Sym("c"), E.Sym(E.TIME)
PLACES = {"a": 0, "b": 1, "c": 2}
NAN, INF = math.nan, math.inf

# tables: increasing x; a flat segment; one point; many points (deep bisection)
_RNG = np.random.default_rng(7)
_BIG_X = np.cumsum(_RNG.uniform(0.01, 1.0, 40)) - 5.0
TABLES = {
    "T": ([-1.0, 0.0, 0.5, 2.0, 3.0], [2.0, -1.0, 4.0, 4.0, 0.5]),
    "one": ([1.0], [7.0]),
    "two": ([0.0, 1.0], [-3.0, 1e300]),
    "big": (list(_BIG_X), list(_RNG.normal(size=40))),
}
TABLE_NAMES = list(TABLES)
TABLE_INDEX = {nm: k for k, nm in enumerate(TABLE_NAMES)}
TABLE_DATA = [TABLES[nm] for nm in TABLE_NAMES]
KNOTS = sorted({v for xs, _ in TABLE_DATA for v in xs})


class _IEEEMath:
    """``math`` for the reference: Python's value, or numpy's IEEE one where Python raises."""

    _NP = {"asin": "arcsin", "acos": "arccos", "atan": "arctan", "atan2": "arctan2"}

    def __getattr__(self, name):
        f = getattr(math, name)
        g = getattr(np, self._NP.get(name, name))

        def call(*args):
            try:
                v = f(*args)
            except (ValueError, OverflowError, ZeroDivisionError):
                v = g(*args)
            # math.floor gives an int: keep its value as a float (floor(-0.0) is then +0.0)
            return float(v)
        return call


def reference(functions, places=PLACES, tables=TABLE_DATA, table_index=TABLE_INDEX):
    """The lazy Python functions of codegen, as a namespace."""
    src = codegen.HELPERS + codegen.table_source(tables)
    for name, assign in functions:
        src += "\n" + codegen.function_source(name, assign, places, table_index)
    ns: dict = {}
    exec(compile(src, "<reference>", "exec"), ns)
    ns["math"] = _IEEEMath()
    return ns


def run_ref(ns, name, x, t, n):
    out = np.zeros(n)
    with np.errstate(all="ignore"):
        ns[name](np.asarray(x, float), np.float64(t), out)
    return out


def native(functions, places=PLACES, tables=TABLE_DATA, table_index=TABLE_INDEX):
    return llvmgen.compile_native(functions, places, tables, table_index)


def run_native(f, x, t, n):
    return f(np.array(x, float), t, np.zeros(n))


def _bits(v: float) -> int:
    return struct.unpack("<q", struct.pack("<d", v))[0]


def assert_same(ref, nat, rel=1e-15, what=""):
    for k, (r, n) in enumerate(zip(ref, nat)):
        r, n = float(r), float(n)
        if math.isnan(r) or math.isnan(n):
            assert math.isnan(r) and math.isnan(n), f"{what}[{k}]: reference {r!r}, native {n!r}"
        elif r == n:
            assert math.copysign(1, r) == math.copysign(1, n), f"{what}[{k}]: {r!r} vs {n!r}"
        else:
            assert abs(r - n) <= rel * abs(r), f"{what}[{k}]: reference {r!r}, native {n!r}"


def check(assignments, points, n_out=None):
    """Native and reference agree on every point (x = (a, b, c), t)."""
    funcs = [("f", assignments)]
    n_out = n_out or (max(k for k, _ in assignments) + 1)
    ns = reference(funcs)
    f = native(funcs)["f"]
    for *x, t in points:
        try:
            ref = run_ref(ns, "f", x, t, n_out)
        except (ZeroDivisionError, OverflowError, TypeError):
            # only an operation on two Python constants raises here (x and t are numpy
            # scalars): the folded trees of a real net never hold one
            reject()
        assert_same(ref, run_native(f, x, t, n_out), what=f"f{tuple(x)}, t={t}")


def call(fn, *args):
    return E.Call(fn, tuple(args))


def bop(op, a, b):
    return E.Bin(op, a, b)


SPECIAL = [NAN, INF, -INF, 0.0, -0.0, 1.0, -1.0, 0.5, -0.5, 2.0, 3.0, 1e308, -1e308, 5e-324, 1e-300,
           710.0, -710.0, 1e16]


# ---------------------------------------------------------------------------------------------
# hand-written cases


def test_arithmetic_and_ieee_specials():
    exprs = [bop("+", A, B), bop("-", A, B), bop("*", A, B), bop("/", A, B), E.Neg(A),
             bop("^", A, E.Num(2.0)), bop("^", A, B), bop("^", A, E.Num(0.5)),
             bop("^", A, E.Num(-1.0)), bop("/", E.Num(1.0), A), bop("-", E.Num(0.0), A),
             bop("^", E.Num(-8.0), B), bop("*", E.Num(2.5), T)]
    pts = [(a, b, 0.0, 0.25) for a in SPECIAL for b in (NAN, INF, -INF, 0.0, -0.0, 1.0, -2.5, 3.0, 0.5)]
    check(list(enumerate(exprs)), pts)


def test_comparisons_with_nan_and_signed_zero():
    exprs = [bop(op, A, B) for op in E.COMPARISONS]
    vals = [NAN, INF, -INF, 0.0, -0.0, 1.0, -1.0]
    check(list(enumerate(exprs)), [(a, b, 0.0, 0.0) for a in vals for b in vals])
    f = native([("f", list(enumerate(exprs)))])["f"]
    # Python: ordered comparisons are false with a NaN, != is true
    assert list(run_native(f, [NAN, 1.0, 0.0], 0.0, 6)) == [0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    assert list(run_native(f, [0.0, -0.0, 0.0], 0.0, 6)) == [0.0, 1.0, 0.0, 1.0, 1.0, 0.0]


def test_if_min_max_keep_python_semantics():
    exprs = [call("if", A, B, C), call("min", A, B), call("max", A, B), call("min", B, A),
             call("max", B, A), call("clamp", A, B, C), call("limit", A, C, B),
             call("and", A, B), call("or", A, B), call("not", A), call("step", A), call("sign", A),
             call("abs", A)]
    vals = [NAN, 0.0, -0.0, 1.0, -1.0, INF]
    check(list(enumerate(exprs)), [(a, b, c, 0.0) for a in vals for b in vals for c in (2.0, NAN, -0.0)])
    f = native([("f", list(enumerate(exprs)))])["f"]
    out = run_native(f, [NAN, 1.0, 2.0], 0.0, 13)
    assert out[0] == 1.0                              # if(NaN, ...) takes the first branch
    assert math.isnan(out[1]) and math.isnan(out[2])  # min(NaN, 1), max(NaN, 1): the first
    assert out[3] == 1.0 and out[4] == 1.0            # min(1, NaN), max(1, NaN): the first
    assert out[11] == 0.0                             # sign(NaN)
    out = run_native(f, [0.0, -0.0, 2.0], 0.0, 13)
    assert math.copysign(1, out[1]) == 1.0 and math.copysign(1, out[3]) == -1.0  # min keeps a


def test_math_functions():
    fns = ["sin", "cos", "tan", "atan", "asin", "acos", "sinh", "cosh", "exp", "log", "log10",
           "sqrt", "tanh", "floor", "abs"]
    exprs = [call(fn, A) for fn in fns] + [call("atan2", A, B), call("mod", A, B)]
    vals = SPECIAL + [0.3, -0.7, 12.5, -3.75, 100.0, 1e-8, 0.999999]
    check(list(enumerate(exprs)), [(a, b, 0.0, 0.0) for a in vals for b in (1.0, -0.0, 0.0, -2.5, NAN, INF)])


def test_pow_is_the_c_pow_bit_for_bit():
    # LLVM would rewrite pow(2, y) as exp2(y), 1 ulp off now and then: the call is kept as pow
    f = native([("f", [(0, bop("^", E.Num(2.0), A)), (1, bop("^", C, B)),
                       (2, bop("^", E.Num(10.0), A))])])["f"]
    rng = np.random.default_rng(3)
    out = np.zeros(3)
    for a, b in zip(rng.uniform(-60.0, 60.0, 20000), rng.uniform(-4.0, 4.0, 20000)):
        f(np.array([a, b, abs(a)]), 0.0, out)
        ref = [2.0 ** a, abs(a) ** b, 10.0 ** a]
        assert [_bits(v) for v in out] == [_bits(v) for v in ref], (a, b)


def test_negative_zero_as_a_base_is_a_number_not_a_negation():
    # the Python reference once wrote Num(-0.0) ^ a as -0.0**a, which Python reads -(0.0**a)
    # (found by the random trees: -1.0 against pow(-0.0, 0) = 1.0)
    check([(0, bop("^", E.Num(-0.0), A)), (1, bop("+", A, bop("^", E.Num(-0.0), A)))],
          [(a, 0.0, 0.0, 0.0) for a in (0.0, 1.0, 2.0, -1.0, INF, -INF, 0.5)])


def test_floor_of_negative_zero_is_positive_zero_like_python():
    f = native([("f", [(0, call("floor", A))])])["f"]
    assert _bits(run_native(f, [-0.0, 0, 0], 0.0, 1)[0]) == 0
    assert run_native(f, [-0.5, 0, 0], 0.0, 1)[0] == -1.0


@pytest.mark.parametrize("name", TABLE_NAMES)
def test_tables_at_between_and_outside_knots(name):
    xs, _ = TABLES[name]
    tb = E.Sym(name)
    exprs = [call("lookup", tb, A), call("lookup_slope", tb, A)]
    mids = [(p + q) / 2 for p, q in zip(xs, xs[1:])]
    near = [math.nextafter(v, d) for v in xs for d in (-INF, INF)]
    vals = list(xs) + mids + near + [xs[0] - 1.0, xs[-1] + 1.0, -INF, INF, NAN, 0.0, -0.0, 1e308]
    check(list(enumerate(exprs)), [(a, 0.0, 0.0, 0.0) for a in vals])
    f = native([("f", list(enumerate(exprs)))])["f"]
    for v in vals:  # lookup is numpy.interp
        got = run_native(f, [v, 0.0, 0.0], 0.0, 2)[0]
        want = float(np.interp(v, *TABLES[name]))
        assert got == want or (math.isnan(got) and math.isnan(want)), (name, v)


def test_signed_zeros_are_not_merged_by_the_common_subexpression_memo():
    # Num(0.0) == Num(-0.0) for the trees' own equality, but 1/0 and 1/-0 differ
    assign = [(0, bop("/", E.Num(1.0), bop("*", A, E.Num(0.0)))),
              (1, bop("/", E.Num(1.0), bop("*", A, E.Num(-0.0))))]
    f = native([("f", assign)])["f"]
    assert list(run_native(f, [1.0, 0, 0], 0.0, 2)) == [INF, -INF]
    check(assign, [(1.0, 0.0, 0.0, 0.0), (-2.0, 0.0, 0.0, 0.0)])


def test_common_subexpressions_are_emitted_once():
    shared = call("exp", bop("*", A, B))
    assign = [(0, bop("+", shared, E.Num(1.0))), (1, bop("*", shared, shared)), (2, shared)]
    ir, _ = llvmgen.native_ir([("f", assign)], PLACES, [], {})
    assert ir.count("call double @llvm.exp.f64") == 1
    assert ir.count("load double") == 2
    check(assign, [(0.3, 1.7, 0.0, 0.0), (NAN, 1.0, 0.0, 0.0)])


def test_last_assignment_to_an_entry_wins_and_others_are_untouched():
    f = native([("f", [(1, A), (3, B), (1, C)])])["f"]
    out = f(np.array([1.0, 2.0, 3.0]), 0.0, np.full(5, -9.0))
    assert list(out) == [-9.0, 3.0, -9.0, 2.0, -9.0]


def test_errors_and_no_names_in_the_ir():
    with pytest.raises(codegen.CodegenError):
        native([("f", [(0, E.Sym("nowhere"))])])
    with pytest.raises(codegen.CodegenError):
        native([("f", [(0, call("der", A))])])
    with pytest.raises(codegen.CodegenError):
        native([("f", [(0, call("frobnicate", A))])])
    with pytest.raises(codegen.CodegenError):
        native([("f", [(0, call("lookup", E.Sym("missing"), A))])])
    with pytest.raises(codegen.CodegenError):
        native([("f", [(0, call("lookup", E.Num(1.0), A))])])
    with pytest.raises(codegen.CodegenError):
        native([("f", [(0, E.Num(math.inf))])])
    with pytest.raises(codegen.CodegenError):
        native([("f", [(0, call("sin", A, B))])])
    evil = 'a"} declare void @system(ptr) ; '
    places = {evil: 0}
    tab = {"tab\"; evil": 0}
    fns = [("f_nl", [(0, call("lookup", E.Sym("tab\"; evil"), E.Sym(evil)))])]
    ir, _ = llvmgen.native_ir(fns, places, [([0.0, 1.0], [0.0, 2.0])], tab)
    assert "evil" not in ir and "system" not in ir and "f_nl" not in ir
    f = llvmgen.compile_native(fns, places, [([0.0, 1.0], [0.0, 2.0])], tab)["f_nl"]
    assert f(np.array([0.25]), 0.0, np.zeros(1))[0] == 0.5


def test_same_ir_is_compiled_once_and_python_calls_are_checked():
    fns = [("g", [(0, call("sin", bop("*", A, T)))])]
    f1 = native(fns)["g"]
    f2 = native(fns)["g"]
    assert f1.address == f2.address and f1._module is f2._module
    assert f1.signature() == NATIVE_SIGNATURE
    assert f1.__wrapper_address__() == f1.address
    with pytest.raises(ValueError):
        f1(np.zeros(1, np.float32), 0.0, np.zeros(1))
    with pytest.raises(ValueError):
        f1(np.zeros(3), 0.0, np.zeros(0))
    x = np.zeros(3)
    with pytest.raises(ValueError):
        f1(x, 0.0, x)
    assert f1(np.array([0.5, 0.0, 0.0]), 2.0, np.zeros(1))[0] == math.sin(1.0)


def test_machine_code_is_kept_on_disk_and_a_damaged_object_is_compiled_again(tmp_path, monkeypatch):
    """A second process building the same net loads its machine code from the cache directory
    instead of compiling it; a damaged file there is not loaded but compiled and written again."""
    monkeypatch.setenv("ELEVES_CACHE", str(tmp_path))
    # a constant no other test uses, so that the IR (and its digest) is this test's own
    fns = [("g", [(0, bop("+", call("sin", bop("*", A, T)), E.Num(0.123456789)))])]
    x = np.array([0.5, 0.0, 0.0])
    want = math.sin(1.0) + 0.123456789
    f = native(fns)["g"]
    assert not f._module.from_disk
    files = list((tmp_path / "native").glob("*.o"))
    assert len(files) == 1 and files[0].stat().st_size > 32
    del f
    llvmgen._cache.clear()  # as in a new process (neither modules nor machine code kept)
    llvmgen._objects.clear()
    g = native(fns)["g"]
    assert g._module.from_disk
    assert g(x, 2.0, np.zeros(1))[0] == want
    del g
    llvmgen._cache.clear()
    llvmgen._objects.clear()
    data = bytearray(files[0].read_bytes())
    data[40] ^= 0xFF  # one flipped byte of the object
    files[0].write_bytes(bytes(data))
    h = native(fns)["g"]
    assert not h._module.from_disk
    assert h(x, 2.0, np.zeros(1))[0] == want
    assert llvmgen._disk_read(files[0]) is not None  # written again, whole


def test_a_disk_hit_does_not_parse_the_ir_and_a_truncated_object_is_rewritten(tmp_path,
                                                                              monkeypatch):
    """Machine code found on disk is loaded with a stand-in module: the IR is neither parsed nor
    verified again (10 ms of the paper EV's 24 ms load).  A file cut short is no hit."""
    monkeypatch.setenv("ELEVES_CACHE", str(tmp_path))
    fns = [("g", [(0, bop("*", call("cos", bop("+", A, T)), E.Num(0.987654321)))])]
    x = np.array([0.25, 0.0, 0.0])
    want = math.cos(2.25) * 0.987654321
    f = native(fns)["g"]
    assert not f._module.from_disk and f(x, 2.0, np.zeros(1))[0] == want
    (path,) = (tmp_path / "native").glob("*.o")
    del f
    parsed = []
    real_parse = llvmgen.llvm.parse_assembly
    monkeypatch.setattr(llvmgen.llvm, "parse_assembly",
                        lambda text: parsed.append(len(text)) or real_parse(text))
    for damage in (None, "truncated"):
        llvmgen._cache.clear()  # as in a new process
        llvmgen._objects.clear()
        parsed.clear()
        if damage:
            path.write_bytes(path.read_bytes()[:20])
        g = native(fns)["g"]
        assert g(x, 2.0, np.zeros(1))[0] == want
        if damage is None:
            assert g._module.from_disk and parsed == [0]  # the stand-in only
        else:
            assert not g._module.from_disk and parsed and parsed[0] > 0  # the IR, compiled
            assert llvmgen._disk_read(path) is not None  # and written again, whole
        del g


# ---------------------------------------------------------------------------------------------
# random trees (hypothesis)

_LEAF_NUMS = [0.0, -0.0, 1.0, -1.0, 2.0, 0.5, -1.5, 3.0, 1e300, 1e-300, 0.1]
_FN1 = ["sin", "cos", "tan", "atan", "asin", "acos", "sinh", "cosh", "exp", "log", "log10",
        "sqrt", "tanh", "floor", "abs", "sign", "not", "step"]
_FN2 = ["atan2", "min", "max", "and", "or", "mod"]
_FN3 = ["if", "clamp", "limit"]
_OPS = ["+", "-", "*", "/", "^", *E.COMPARISONS]

leaves = st.one_of(st.sampled_from([A, B, C, T]),
                   st.builds(E.Num, st.sampled_from(_LEAF_NUMS)),
                   st.builds(E.Num, st.floats(-50, 50, allow_nan=False)))


def _extend(ch):
    return st.one_of(
        st.builds(E.Neg, ch),
        st.builds(E.Bin, st.sampled_from(_OPS), ch, ch),
        st.builds(lambda a: E.Bin("^", a, E.Num(2.0)), ch),
        st.builds(lambda fn, a: E.Call(fn, (a,)), st.sampled_from(_FN1), ch),
        st.builds(lambda fn, a, b: E.Call(fn, (a, b)), st.sampled_from(_FN2), ch, ch),
        st.builds(lambda fn, a, b, c: E.Call(fn, (a, b, c)), st.sampled_from(_FN3), ch, ch, ch),
        st.builds(lambda fn, tb, a: E.Call(fn, (E.Sym(tb), a)), st.sampled_from(E.TABLE_FUNCTIONS),
                  st.sampled_from(TABLE_NAMES), ch),
    )


trees = st.recursive(leaves, _extend, max_leaves=14)
values = st.one_of(st.sampled_from(SPECIAL + KNOTS), st.floats(allow_nan=True, allow_infinity=True),
                   st.floats(-10, 10))
points = st.lists(st.tuples(values, values, values, values), min_size=1, max_size=4)


@pytest.mark.filterwarnings("ignore::hypothesis.errors.HypothesisWarning")
# derandomize: the same 300 examples on every run, so that CI cannot fail by chance on a case
# no one has looked at (widen max_examples locally to explore)
@settings(max_examples=300, deadline=None, derandomize=True,
          suppress_health_check=[HealthCheck.too_slow, HealthCheck.filter_too_much])
@given(st.lists(trees, min_size=1, max_size=4), points)
def test_random_trees_match_the_python_reference(exprs, pts):
    # a shared sub-tree across the outputs exercises the common-subexpression memo too
    assign = list(enumerate(exprs)) + [(len(exprs), E.Bin("+", exprs[0], exprs[-1]))]
    check(assign, pts)


# ---------------------------------------------------------------------------------------------
# numba: the kernel calls a NativeFunction as a first-class function

@numba.njit(types.float64(NATIVE_FUNCTION_TYPE, types.float64[::1], types.float64,
                          types.float64[::1], types.int64), cache=False)
def _numba_caller(f, x, t, out, reps):
    acc = 0.0
    for _ in range(reps):
        f(x.ctypes.data, t, out.ctypes.data)  # the arrays go in by address (uintp)
        acc += out[0]
    return acc


def test_numba_calls_native_functions():
    assign = [(0, bop("*", call("exp", A), call("lookup", E.Sym("T"), B))), (1, bop("/", A, T)),
              (2, call("if", bop("<", A, B), call("sqrt", A), E.Num(-1.0)))]
    f = native([("f", assign)])["f"]
    x = np.array([0.3, 0.7, 1.5])
    out = np.zeros(3)
    acc = _numba_caller(f, x, 2.0, out, 3)
    want = run_native(f, x, 2.0, 3)
    assert list(out) == list(want)
    assert acc == 3 * want[0]
    assert_same(run_ref(reference([("f", assign)]), "f", x, 2.0, 3), out)
    # the untyped entry point takes it too: numba types it from its signature()
    assert numba.typeof(f) == NATIVE_FUNCTION_TYPE


# ---------------------------------------------------------------------------------------------
# real nets


def _jacobian(system):
    jac = []
    for _, f in system.functions.nl_exprs:
        for p in sorted(E.symbols(f) & system.layout.index.keys()):
            d = E.diff(f, p)
            if d != E.ZERO:
                jac.append((len(jac), d))
    return jac


@pytest.mark.parametrize("net_name", ["ev4wd_paper.net", "ev_udds.net"])
def test_real_net_matches_the_python_system(net_name):
    net = load_net(NETLISTS / net_name)
    s = build_system(net, backend="numpy")
    jac = _jacobian(s)
    assert len(jac) == len(s.layout.jac_rows)
    funcs = [("f_src", s.functions.src_exprs), ("f_nl", s.functions.nl_exprs), ("f_jac", jac)]
    tables = [(tb.xs, tb.ys) for tb in net.tables]
    tindex = {tb.name: k for k, tb in enumerate(net.tables)}
    t0 = time.perf_counter()
    ir, _ = llvmgen.native_ir(funcs, s.layout.index, tables, tindex)
    llvmgen._cache.clear()  # not compiled in this process (the disk cache may still serve it)
    nf = llvmgen.compile_native(funcs, s.layout.index, tables, tindex)
    dt = time.perf_counter() - t0
    print(f"\n{net_name}: native compile of f_src, f_nl, f_jac ({len(s.functions.nl_exprs)} + {len(jac)} "
          f"expressions, {len(ir.splitlines())} IR lines): {dt * 1e3:.1f} ms")
    # (the compile time is measured by benchmarks/run.py, not asserted here) the same net a
    # second time reuses the compiled module while the first is alive
    again = llvmgen.compile_native(funcs, s.layout.index, tables, tindex)
    assert [again[k].address for k in nf] == [nf[k].address for k in nf]
    rng = np.random.default_rng(1)
    sizes = {"f_src": s.n, "f_nl": s.n, "f_jac": len(jac)}
    checked = 0
    for _ in range(40):
        x = s.matrices.init + rng.normal(size=s.n) * (1.0 + np.abs(s.matrices.init))
        t = float(rng.uniform(0.0, 100.0))
        for name in ("f_src", "f_nl", "f_jac"):
            try:
                ref = getattr(s.functions, name)(x, t, np.zeros(sizes[name]))
            except (ValueError, OverflowError, ZeroDivisionError):
                continue  # Python raised (e.g. sqrt of a negative): no reference value
            got = nf[name](x, t, np.zeros(sizes[name]))
            assert_same(ref, got, rel=1e-13, what=f"{net_name} {name}")
            checked += 1
    assert checked >= 60
