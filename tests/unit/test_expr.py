"""Expression trees: folding, symbolic derivatives, canonical text, relation splitting."""

import math

import pytest

from eleves_cir.language import expr as E
from eleves_cir.language.parser import parse_expr

FUNCS = ["sin(x)", "cos(x*y)", "tan(x/3)", "atan(x)", "atan2(y, x)", "exp(x)*y", "log(x + 3)",
         "sqrt(x*x + 1)", "abs(x - 0.1)", "min(x, y)", "max(x, y)", "tanh(2*x)", "x^3", "x^y",
         "clamp(3*x, -1, 1)", "if(x > y, x*y, y^2)", "-x/y + 2", "sign(x)*x", "(x - y)^2/(1 + y)"]


@pytest.mark.parametrize("text", FUNCS)
def test_symbolic_derivative_matches_finite_difference(text):
    e = parse_expr(text)
    env = {"x": 0.37, "y": 1.3}
    for var in ("x", "y"):
        d = E.diff(E.fold(e), var)
        h = 1e-6
        up = dict(env, **{var: env[var] + h})
        dn = dict(env, **{var: env[var] - h})
        fd = (E.evaluate(e, up) - E.evaluate(e, dn)) / (2 * h)
        assert E.evaluate(d, env) == pytest.approx(fd, rel=1e-6, abs=1e-8), (text, var)


@pytest.mark.parametrize("text", FUNCS + ["-(-x)", "2*3 + x", "x - (y - 1)", "x/(y/2)", "-x^2",
                                          "(-2)^x", "x < y", "(x < y) == 1"])
def test_canonical_text_parses_back_to_the_same_tree(text):
    e = E.fold(parse_expr(text))
    assert E.fold(parse_expr(E.to_text(e))) == e


def test_constant_folding():
    assert E.fold(parse_expr("2*3 + 4/2 - sqrt(16)")) == E.Num(4.0)
    assert E.fold(parse_expr("0*x + 1*y")) == E.Sym("y")
    assert E.fold(parse_expr("if(1 > 2, x, y)")) == E.Sym("y")


def test_division_by_zero_is_an_error():
    with pytest.raises(E.ExprError, match="division by zero"):
        E.fold(parse_expr("1/(2 - 2)"))
    with pytest.raises(E.ExprError):
        E.fold(parse_expr("sqrt(-1)"))


def test_split_relation_into_G_D_f_and_source():
    places = {"i", "v", "w"}
    e = E.fold(parse_expr("L*der(i) - (v - R*i - K*w*sin(w)) - 3*time - V0"))
    sp = E.split_relation(e, places.__contains__)
    assert set(sp.lin) == {"i", "v"}
    assert sp.lin["v"] == E.Num(-1.0)
    assert E.evaluate(sp.lin["i"], {"R": 2.0}) == 2.0
    assert E.evaluate(sp.der["i"], {"L": 0.5}) == 0.5
    assert E.symbols(sp.nonlinear) == {"K", "w"}
    assert E.evaluate(sp.source, {"time": 2.0, "V0": 1.0}) == pytest.approx(7.0)


def test_der_of_linear_combination_expands():
    sp = E.split_relation(E.fold(parse_expr("L*(-der(a) - der(b)) - v")), {"a", "b", "v"}.__contains__)
    assert E.evaluate(sp.der["a"], {"L": 2.0}) == -2.0
    assert E.evaluate(sp.der["b"], {"L": 2.0}) == -2.0


def test_der_entering_nonlinearly_is_refused():
    with pytest.raises(E.ExprError, match="linearly"):
        E.split_relation(E.fold(parse_expr("x*der(x)")), {"x"}.__contains__)


def test_number_format_is_stable():
    assert E.format_number(12.0) == "12"
    assert E.format_number(1e-5) == "1e-05"
    assert E.format_number(-0.0) == "0"
    assert E.format_number(math.pi) == repr(math.pi)
