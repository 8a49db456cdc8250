"""Metrics (eleves_cir/analyses/metrics.py): each reduction against its analytic value on
series whose exact answers are known, the windows, NaN where a run does not define a value,
the language's functions element by element, the checks with their positions, and the
``.metric`` directive through the compiler and the ``.net``."""

from __future__ import annotations

import math

import numpy as np
import pytest

from eleves_cir.analyses import metrics as M
from eleves_cir.compiler.passes import compile_file
from eleves_cir.errors import ModelError, UsageError
from eleves_cir.language import expr as E
from eleves_cir.language.parser import parse_expr, parse_metric
from eleves_cir.net import read_net, write_net
from eleves_cir.stepping.solver import Result

T = np.linspace(0.0, 10.0, 21)  # samples every 0.5 s


def _res(**cols) -> Result:
    return Result({"time": T, **{k: np.asarray(v, float) for k, v in cols.items()}})


def _v(text: str, res: Result, params=None) -> float:
    return M.evaluate(parse_metric(text), res, params or {})


RAMP = _res(x=T, y=10 - T, z=T * T)


@pytest.mark.parametrize("text, want", [
    ("final(x)", 10.0), ("initial(x)", 0.0), ("max(x)", 10.0), ("min(y)", 0.0),
    ("integral(x)", 50.0),            # ∫0^10 t dt
    ("mean(x)", 5.0),
    ("rms(x)", math.sqrt(sum(0.25 * (a * a + b * b) for a, b in zip(T[:-1], T[1:])) / 10)),
    ("at(x, 2.25)", 2.25),            # between samples: on the line
    ("at(z, 2.5)", 6.25),             # on a sample: the sample itself
    ("time_to(x, 3.3)", 3.3),
    ("time_to(y, 7.5)", 2.5),         # from above
    ("time_to(x, 0)", 0.0),           # at the level from the start
    ("integral(x, 2, 4)", 6.0),       # ∫2^4 t dt
    ("mean(x, 2.25, 4.75)", 3.5),     # window ends between samples
    ("final(x, 0, 7.2)", 7.2), ("initial(x, 1.1, 5)", 1.1),
    ("max(y, 2.2, 6)", 7.8), ("min(x, 2.2, 6)", 2.2),
    ("time_to(y, 3, 4, 10)", 7.0),
    ("max(final(x), 12)", 12.0),      # max of two values: the language's function
    ("final(x) - initial(x) + 2*pi", 10.0 + 2 * math.pi),
    ("max(x - mean(x))", 5.0),        # a reduction inside a series broadcasts
])
def test_reductions_on_a_ramp(text, want):
    assert _v(text, RAMP) == pytest.approx(want, rel=1e-12, abs=1e-12)


def test_rms_and_mean_of_a_sine_over_whole_periods():
    t = np.linspace(0.0, 2.0, 20001)
    res = Result({"time": t, "s": np.sin(2 * np.pi * 5 * t)})
    # the trapezoidal rule on 10,000 samples a period: exact to about 1e-8 for a smooth series
    assert M.evaluate(parse_metric("rms(s)"), res) == pytest.approx(1 / math.sqrt(2), rel=1e-8)
    assert abs(M.evaluate(parse_metric("mean(s)"), res)) < 1e-12
    assert M.evaluate(parse_metric("integral(s^2, 0.5, 1.5)"), res) == pytest.approx(0.5, rel=1e-7)


@pytest.mark.parametrize("text", [
    "time_to(x, 11)",           # never reached
    "time_to(x, 3, 4, 10)",     # beyond the level all through the window: no crossing in it
    "mean(x, 5, 12)",           # the window goes beyond the run (a run stopped early)
    "at(x, -1)", "at(x, 10.5)",
    "final(n)",                 # a NaN sample
    "max(n)",
    "final(x)/0 * 0",           # 0/0
    "mean(x, 3, 3)",            # a window of no length
])
def test_what_a_run_does_not_define_is_nan(text):
    res = _res(x=T, n=np.where(T > 5, np.nan, T))
    assert math.isnan(_v(text, res))


def test_parameters_and_tables_in_a_metric():
    res = _res(x=T)
    assert _v("final(x)/Mv", res, {"Mv": 4.0}) == 2.5
    assert _v("time_to(x, L)", res, {"L": 6.25}) == 6.25
    tab = {"tab": ((0.0, 10.0), (0.0, 100.0))}
    assert M.evaluate(parse_metric("final(lookup(tab, x))"), res, {}, tab) == 100.0


# the language's functions of values, element by element, against the reference evaluator
_POINTS = np.array([-2.5, -1.0, -0.3, 0.0, 0.4, 1.0, 2.7])
_ARGS = {1: [(a,) for a in _POINTS], 2: [(a, b) for a in _POINTS for b in _POINTS[::3]],
         3: [(a, -0.5, 0.5) for a in _POINTS]}


@pytest.mark.parametrize("fn", sorted(set(E.FUNCTIONS) - {"der", "lookup", "lookup_slope"}))
def test_functions_of_values_agree_with_the_reference(fn):
    arity = E.FUNCTIONS[fn][0]
    names = ["a", "b", "c"][:arity]
    tree = E.Call(fn, tuple(E.Sym(n) for n in names))
    args = _ARGS[arity]
    cols = {n: np.array([a[k] for a in args]) for k, n in enumerate(names)}
    t = np.arange(len(args), dtype=float)
    env = M._Env(cols, t, {}, {})
    with np.errstate(all="ignore"):
        got = np.broadcast_to(env.value(tree, True), t.shape)
    for k, a in enumerate(args):
        try:
            want = E.evaluate(tree, dict(zip(names, a)))
        except E.ExprError:  # outside the domain: the metric gives NaN (or inf), never raises
            assert not math.isfinite(got[k]) or fn in ("mod",), (a, got[k])
            continue
        assert got[k] == pytest.approx(want, rel=1e-15, abs=0), (fn, a)


@pytest.mark.parametrize("op", ["+", "-", "*", "/", "^", "<", "<=", ">", ">=", "==", "!="])
def test_operators_agree_with_the_reference(op):
    a = np.array([0.5, 2.0, 3.0, -1.0])
    b = np.array([2.0, 2.0, 0.5, 3.0])
    env = M._Env({"a": a, "b": b}, np.arange(4.0), {}, {})
    got = env.value(E.Bin(op, E.Sym("a"), E.Sym("b")), True)
    for k in range(4):
        assert got[k] == E.evaluate(E.Bin(op, E.Sym("a"), E.Sym("b")), {"a": a[k], "b": b[k]})


# ---------------------------------------------------------------------------------------------
# checks

COLUMNS = ["time", "vx", "vy", "r"]


def _check(text: str, params=("Mv",)) -> list:
    return M.check(parse_metric(text, "m"), COLUMNS, params)


def test_check_accepts_good_metrics():
    for text in ("final(vx)", "mean(r, 20, 35)", "time_to(vx, 0.9*final(vx))", "final(vx)/Mv",
                 "max(abs(vy))", "integral(vx*r)", "max(final(vx), 0)", "at(vx, 7) - 1"):
        assert _check(text) == [], text


def test_check_names_an_unknown_column_where_it_is():
    (d,) = _check("mean(rr, 20, 35)")
    assert "unknown column or parameter 'rr'" in d.message and "'r'" in d.hint
    assert (d.span.line, d.span.col) == (1, 6)


def test_check_refuses_a_column_outside_a_reduction():
    (d,) = _check("final(vx) + vy")
    assert "the column 'vy' stands outside a reduction" in d.message
    assert d.span.col == 13 and "final(vy)" in d.hint


def test_check_refuses_der_and_a_reversed_window():
    assert "der() has no meaning" in _check("final(der(vx))")[0].message
    (d,) = _check("mean(r, 35, 20)")
    assert "the window ends before it starts" in d.message


def test_parse_refuses_an_unknown_reduction_and_a_wrong_count():
    with pytest.raises(ModelError) as exc:
        parse_metric("fnal(vx)", "m")
    d = exc.value.diagnostics[0]
    assert "unknown function 'fnal'" in d.message and "'final'" in d.hint and d.span.col == 1
    with pytest.raises(ModelError) as exc:
        parse_metric("mean(r, 20)", "m")
    assert "mean() takes 1 or 3 arguments" in exc.value.diagnostics[0].message


def test_reductions_are_refused_outside_a_metric():
    with pytest.raises(ModelError) as exc:
        parse_expr("final(vx) + 1")
    assert "reduction" in exc.value.diagnostics[0].message
    with pytest.raises(ModelError) as exc:
        parse_expr("max(vx)")
    d = exc.value.diagnostics[0]
    assert "max() takes 2 arguments, 1 given" in d.message and ".metric" in d.hint
    assert parse_expr("max(a, b)") == E.Call("max", (E.Sym("a"), E.Sym("b")))


def test_the_option_parser_keeps_the_position_and_the_unit():
    m = M.parse_option("E=integral(P)/3.6e6 [kWh]")
    assert (m.name, m.unit, m.text) == ("E", "kWh", "integral(P)/3600000")
    with pytest.raises(UsageError) as exc:
        M.parse_option("t5=time_to(vx, 5) +")
    text = exc.value.render()
    assert text.startswith("--metric t5:1:") and "time_to(vx, 5) +" in text and "^" in text
    for bad in ("t5", "=final(vx)", "a.b=final(vx)", "status=final(vx)"):
        with pytest.raises(UsageError):
            M.parse_option(bad)


def test_units_of_metrics():
    cu = {"vx": "m/s", "P": "W", "time": "s"}
    assert M.unit_of(M.parse_option("a=final(vx)"), cu) == "m/s"
    assert M.unit_of(M.parse_option("a=time_to(vx, 5)"), cu) == "s"
    assert M.unit_of(M.parse_option("a=integral(P)"), cu) == "J"
    assert M.unit_of(M.parse_option("a=integral(P)/3.6e6"), cu) is None
    assert M.unit_of(M.parse_option("a=integral(P)/3.6e6 [kWh]"), cu) == "kWh"


# ---------------------------------------------------------------------------------------------
# the directive

RC = """* rc with metrics
.include "electrical.cir"
.param V = 10 [V]
V1 in gnd vstep V1=V
R1 in out resistor R=1k
C1 out gnd capacitor C=1u
G0 gnd ground
.output vc = out.v
.output i = R1.p.i
.metric v_end = final(vc)
.metric t63 = time_to(vc, 0.632*V) [s] "time constant"
.metric q = integral(i, 0, 2*pi*1m)
.tran step=10u stop=5m interval=10u
"""


def test_the_directive_reaches_the_net_and_reads_back(tmp_path):
    p = tmp_path / "rc.cir"
    p.write_text(RC, encoding="utf-8")
    net = compile_file(p).net
    assert [m.name for m in net.metrics] == ["v_end", "t63", "q"]  # their declared order
    text = write_net(net)
    assert "[metrics]\nv_end | final(vc) | -  ; rc.cir:10\nt63 | time_to(vc, 0.632*V) | s" in text
    back = read_net(text, "rc.net")
    assert back == net and back.metrics == net.metrics
    assert write_net(back) == text  # canonical: one net, one text


def test_a_net_without_metrics_has_no_metrics_section(tmp_path):
    p = tmp_path / "rc.cir"
    p.write_text("\n".join(ln for ln in RC.splitlines() if not ln.startswith(".metric")),
                 encoding="utf-8")
    text = write_net(compile_file(p).net)
    assert "[metrics]" not in text and read_net(text).metrics == ()


@pytest.mark.parametrize("line, message", [
    (".metric bad = final(vcc)", "metric 'bad': unknown column or parameter 'vcc'"),
    (".metric bad = vc*2", "the column 'vc' stands outside a reduction"),
    (".metric v_end = max(vc)", "metric 'v_end' is defined twice"),
    (".metric steps = max(vc)", "a metric cannot be named 'steps'"),
    (".metric bad = max(vc, 1ms, 2ms)", "a unit word"),
])
def test_the_directive_is_checked_where_it_is_written(tmp_path, line, message):
    p = tmp_path / "rc.cir"
    p.write_text(RC + line + "\n", encoding="utf-8")
    with pytest.raises(ModelError) as exc:
        compile_file(p)
    d = next(d for d in exc.value.diagnostics if message in d.message)
    assert d.span.file.endswith("rc.cir") and d.span.line == RC.count("\n") + 1


def test_the_directive_belongs_to_the_top_level(tmp_path):
    p = tmp_path / "c.cir"
    p.write_text(RC + ".component two (p n : electrical)\n  .metric m = final(vc)\n"
                 "  p.i = 0\n  n.i = 0\n.ends\nX1 out gnd two\n", encoding="utf-8")
    with pytest.raises(ModelError) as exc:
        compile_file(p)
    assert any("'.metric' belongs to the top level" in d.message for d in exc.value.diagnostics)
