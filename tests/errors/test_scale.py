"""Scale: deep hierarchies, long netlists and long expressions compile without recursion limits,
in time linear in their size.

The checks run under a recursion limit only a little above the current stack depth, so any pass
that recursed once per level of the hierarchy, per term of a sum or per line would fail here.
Timing is compared between two sizes with a loose ratio (linear: about 4 for 4 times the lines);
no absolute wall-time target is asserted.
"""

from __future__ import annotations

import cProfile
import math
import pstats
import sys
from contextlib import contextmanager
from pathlib import Path

from eleves_cir.compiler.passes import compile_program
from eleves_cir.language import expr as E
from eleves_cir.language.parser import _lark, load_program
from eleves_cir.net import read_net, write_net

HERE = Path(__file__).resolve().parent


def _frames() -> int:
    f, n = sys._getframe(), 0
    while f is not None:
        f, n = f.f_back, n + 1
    return n


@contextmanager
def shallow_stack(extra: int = 150):
    """Allow only ``extra`` Python frames above the caller's."""
    old = sys.getrecursionlimit()
    sys.setrecursionlimit(_frames() + extra)
    try:
        yield
    finally:
        sys.setrecursionlimit(old)


def _compile(text: str, name: str = "scale.cir"):
    return compile_program(load_program(HERE / name, text=text))


def deep_hierarchy(depth: int) -> str:
    """c0 is a resistor; c{k} contains one c{k-1}, passing its parameter down."""
    out = ['.include "electrical.cir"', ".component c0 (p n : electrical)", "  .param R = 1 [ohm]",
           "  p.v - n.v = R*p.i", "  n.i = -p.i", ".ends"]
    for k in range(1, depth + 1):
        out += [f".component c{k} (p n : electrical)", "  .param R = 1 [ohm]",
                f"  X p n c{k - 1} R=R", ".ends"]
    out += ["V1 a gnd vsource V=1", f"X a gnd c{depth} R=2", "G0 gnd ground", ".output i = V1.p.i",
            ".tran step=1u stop=10u"]
    return "\n".join(out) + "\n"


def ladder(lines: int) -> str:
    """A resistor ladder of about ``lines`` lines: per section a comment, a series and a shunt."""
    out = ["* resistor ladder", '.include "electrical.cir"', "V1 n0 gnd vsource V=1", "G0 gnd ground"]
    for k in range(1, max(1, lines // 3) + 1):
        out.append(f"* section {k}")
        out.append(f"R{k} n{k - 1} n{k} resistor R=1")
        out.append(f"S{k} n{k} gnd resistor R=1k")
    out.append(".tran step=1u stop=10u")
    return "\n".join(out) + "\n"


def test_depth_500_hierarchy_compiles_on_a_shallow_stack():
    _lark()  # build the parser outside the limit
    text = deep_hierarchy(500)
    with shallow_stack():
        compiled = _compile(text)
        net_text = write_net(compiled.net)
        again = read_net(net_text)
    leaf = ".".join(["X"] * 501)
    names = {p.name for p in compiled.net.places}
    assert f"{leaf}.p.i" in names
    assert f"{leaf}.R" in {p.name for p in compiled.net.params}
    assert write_net(again) == net_text
    assert len(compiled.instances) == 503  # X and its 500 nested levels, V1, G0


def test_self_containing_hierarchy_at_depth_is_an_error_not_a_crash():
    text = deep_hierarchy(300).replace("  X p n c0 R=R", "  X p n c300 R=R")
    with shallow_stack():
        try:
            _compile(text)
        except Exception as exc:  # noqa: BLE001 - checked just below
            err = exc
    assert type(err).__name__ == "ModelError"
    assert "contains itself: c300 -> c299" in str(err)


def test_long_expressions_and_big_junctions_on_a_shallow_stack():
    _lark()
    terms = 5000
    long_sum = " + ".join(f"{k}*x" for k in range(1, terms + 1))
    nested = "(" * 2000 + "x" + ")" * 2000
    text = "\n".join([
        '.include "electrical.cir"',
        ".component sink (p : electrical)",
        "  .var x = 0 [1]",
        f"  x = {long_sum}",
        f"  p.i = {nested} + " + " + ".join(["sin(x)"] * 300),
        ".ends",
        "V1 hub gnd vsource V=1",
        "G0 gnd ground",
        *[f"R{k} hub gnd resistor R=1k" for k in range(3000)],  # a 3000-port junction
        "K1 hub sink",
        ".output s = K1.x",
    ]) + "\n"
    with shallow_stack():
        compiled = _compile(text)
        net_text = write_net(compiled.net)
        again = read_net(net_text)
        assert write_net(again) == net_text
        deep = E.Sym("y")
        for k in range(20000):  # a tree 20000 levels deep, as a long KCL sum makes
            deep = E.Bin("+", deep, E.Sym(f"z{k}"))
        assert E.to_text(E.fold(E.diff(deep, "y"))) == "1"
        assert E.evaluate(deep, {"y": 1.0, **{f"z{k}": 1.0 for k in range(20000)}}) == 20001.0
        assert len(E.to_text(deep)) > 20000
    kcl = [a for a in compiled.net.arcs if a.transition == "hub.kcl"]
    assert len(kcl) == 3000 + 2


def _work_of_compile(text: str) -> int:
    """The work of compiling and writing ``text``, counted: the Python and C function calls made
    (cProfile), a number that is the same on every run, where a wall time moves with the load of
    the machine."""
    pr = cProfile.Profile()
    pr.enable()
    try:
        compiled = _compile(text)
        write_net(compiled.net)
    finally:
        pr.disable()
    return sum(entry[1] for entry in pstats.Stats(pr).stats.values())


def test_long_netlist_compiles_in_linear_time():
    """2,500 and 10,000 lines (about 1,700 and 6,700 resistors, one 3,300-port ground node): four
    times the lines, at most 4.4 times the work (quadratic work would be 16 times)."""
    _lark()
    _compile(ladder(300))  # warm caches (the library parse, imports)
    # a different first line each run: the parse cache must not serve a repeated text
    with shallow_stack(300):
        small = _work_of_compile("* small\n" + ladder(2_500))
        large = _work_of_compile("* large\n" + ladder(10_000))
    ratio = large / small
    assert 3.6 < ratio < 4.4, f"compile work grows faster than linear: {small:,} -> {large:,} calls"


def test_a_3000_deep_relation_generates_code_and_runs_on_a_shallow_stack():
    """A nonlinear resistor whose law is 3000 levels deep (nested functions, products, sums):
    its relation, Jacobian and generated code (the Python reference and the LLVM IR) need no
    frame per level; the lowering (eleves_cir/codegen/lowering.py) is iterative and its operations are
    one line each. The Python reference once printed it by recursion (RecursionError)."""
    from eleves_cir.codegen import llvm as llvmgen
    from eleves_cir.stepping.solver import build_system, run_options, simulate
    _lark()
    inner = "p.v"
    for k in range(1000):  # three levels each: atan, +, *
        inner = f"atan(0.5*({inner}) + {k % 7}e-3)"
    text = "\n".join(['.include "electrical.cir"', ".component sink (p : electrical)",
                      f"  p.i = {inner}", ".ends", "V1 a gnd vsource V=1", "R1 a b resistor R=1",
                      "G0 gnd ground", "K1 b sink", ".output i = R1.p.i",
                      ".tran step=1u stop=3u"]) + "\n"
    with shallow_stack():
        net = _compile(text).net
        system = build_system(net, backend="numpy")
        result = simulate(net, options=run_options(net, backend="numpy"), system=system)
        tables = {t.name: k for k, t in enumerate(net.tables)}
        ir, _ = llvmgen.native_ir([("f_nl", system.functions.nl_exprs)], system.layout.index, [], tables)
    assert ir.count("call double @atan(") == 1000
    # i = atan(...) solves 1 - i = v_b with i = f(v_b): a point of the nested map, to 1e-12
    i = float(result["i"][-1])
    v = 1.0 - i
    for k in range(1000):
        v = math.atan(0.5 * v + (k % 7) * 1e-3)
    assert abs(v - i) < 1e-12
