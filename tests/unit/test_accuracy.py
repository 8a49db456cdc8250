"""eleves_cir/stepping/accuracy.py: the magnitude of a formula's terms and the relations an
accepted point leaves unmet (the checks after a run whose places explicit formulas compute)."""

import numpy as np

from eleves_cir.language import expr as E
from eleves_cir.language.parser import parse_expr
from eleves_cir.reduction.elimination import Row
from eleves_cir.stepping import accuracy as A


def test_magnitude_carries_the_terms_beside_the_value():
    """(a - b) of two large terms: the value is small, the magnitude the sum of the terms; a
    product multiplies magnitudes, a quotient divides by the divisor's value, if() takes the
    branch its test selects and a function's magnitude is that of its value."""
    env = {"a": np.array([1e14, 3.0]), "b": np.array([1e14 - 2.0, 1.0]), "time": np.zeros(2)}
    v, m = A.magnitude(parse_expr("a - b"), env, {})
    np.testing.assert_allclose(v, [2.0, 2.0])
    np.testing.assert_allclose(m, [2e14 - 2.0, 4.0])
    v, m = A.magnitude(parse_expr("(a - b) * 2 / (-4)"), env, {})
    np.testing.assert_allclose(v, [-1.0, -1.0])
    np.testing.assert_allclose(m, (np.array([2e14 - 2.0, 4.0]) * 2) / 4)
    v, m = A.magnitude(parse_expr("if(a > 10, sqrt(a), -a)"), env, {})
    np.testing.assert_allclose(v, [1e7, -3.0])
    np.testing.assert_allclose(m, [1e7, 3.0])


def test_a_formula_that_cancels_is_found_and_one_that_does_not_is_not():
    """i = (v1 - v2) / 1e-12 with v1 and v2 near 277 V: 277·eps/1e-12 = 0.06 A of rounding
    against a tolerance of 1e-8 A; i = (v1 - v2) / 1000 is determined to it."""
    names = ["v1", "v2"]
    ts = np.linspace(0, 1, 5)
    xs = np.column_stack([np.full(5, 277.0), np.full(5, 277.0 - 1e-11)])
    bad = {"i": E.binop("/", parse_expr("v1 - v2"), E.Num(1e-12))}
    found = A.inexact_place(bad, names, ts, xs, rtol=1e-8, atol=1e-8)
    assert found is not None and found.place == "i"
    assert found.bound > 1e3 * found.tolerance
    assert "i" in found.message() and "tolerance" in found.message()
    good = {"i": E.binop("/", parse_expr("v1 - v2"), E.Num(1e3))}
    assert A.inexact_place(good, names, ts, xs, rtol=1e-8, atol=1e-8) is None


def test_an_unmet_relation_is_named_with_its_line():
    """v - R·i = 0 met to rounding passes; the same relation off by 1e-3 (a current wrong by
    1e-3 A through 1 Ω) is named with its line; relations with a derivative are left out."""
    rows = [Row("R1.e1", (), {"v": 1.0, "i": -1.0}, {}, E.ZERO, E.ZERO, "lib/electrical.cir:8"),
            Row("C1.e1", (), {"i": 1.0}, {"v": 1e-6}, E.ZERO, E.ZERO, "lib/electrical.cir:20")]
    names = ["v", "i"]
    ts = np.linspace(0, 1, 4)
    ok = np.column_stack([np.full(4, 5.0), np.full(4, 5.0)])
    assert A.unmet_relation(rows, names, ts, ok, rtol=1e-8, atol=1e-8) is None
    off = ok.copy()
    off[2, 1] += 1e-3
    found = A.unmet_relation(rows, names, ts, off, rtol=1e-8, atol=1e-8)
    assert found is not None and found.relation == "R1.e1" and found.time == ts[2]
    assert "lib/electrical.cir:8" in found.message()


def _tape_pairs(texts, env, tables=None):
    names = [n for n in env if n != "time"]
    x = np.array([env[n] for n in names])
    formulas = {f"p{k}": parse_expr(t) for k, t in enumerate(texts)}
    tape = A._tape(formulas, names, tables or {})
    assert tape is not None
    got = A._run_tape(tape, x, env["time"], tables or {}, None)
    return [got[k] for k in range(len(texts))]


def _reference(text, env, tables):
    """The language's reference evaluator (expr.evaluate) at each sample; NaN where it fails."""
    e = parse_expr(text)
    out = []
    for k in range(len(env["time"])):
        try:
            out.append(float(E.evaluate(e, {n: float(v[k]) for n, v in env.items()}, tables)))
        except (E.ExprError, ArithmeticError, ValueError, TypeError):
            out.append(np.nan)
    return np.array(out)


def test_the_tape_gives_the_reference_values_and_magnitudes_for_every_function():
    """Each function and operator of the language, lowered once into the tape the check runs
    per build, gives over the samples the value of the language's reference evaluator (to
    1e-14 relative: numpy's sin may differ from math's in the last bit; no finite value where
    the scalar function fails, e.g. sqrt of a negative number or an overflow), and a
    function's magnitude is that of its value (the operators' own rules: the test above);
    a ^ 2, which the lowering writes as a square, carries the product's magnitude, |a|·|a|."""
    env = {"a": np.array([1e14, 3.0, -2.0, 0.0, 0.5]), "b": np.array([1e14 - 2.0, 1.0, 4.0, -1.5, 0.5]),
           "time": np.linspace(0.0, 1.0, 5)}
    tables = {"tb": (np.array([0.0, 1.0, 2.0]), np.array([0.0, 10.0, 5.0]))}
    texts = ["a + b", "a - b", "a * b", "a / b", "a ^ 3", "a ^ 0.5", "-a", "a < b", "a <= b",
             "a > b", "a >= b", "a == b", "a != b", "if(a > b, a - b, b * 2)", "and(a, b)",
             "or(a, b)", "not(a)", "min(a, b)", "max(a, b)", "clamp(a, -1, 1)",
             "limit(b, 0, 2)", "step(b)", "sign(a - b)", "abs(a - b)", "floor(b)", "mod(a, 3)",
             "sin(a)", "cos(b)", "tan(b)", "atan(a)", "atan2(a, b)", "asin(b / 5)",
             "acos(b / 5)", "sinh(b)", "cosh(b)", "tanh(a)", "exp(b)", "log(b)", "log10(b)",
             "sqrt(b)", "lookup(tb, b)", "lookup_slope(tb, b)", "time * a"]
    functions = {f.name for f in E.TABLE.values() if f.kind != "lowered" and f.name != "der"}
    used = {n for t in texts for n in functions if n in t.replace(" ", "")}
    assert functions - used - {"neg"} == set()  # every function has its case
    operators = {"a + b", "a - b", "a * b", "a / b", "-a", "if(a > b, a - b, b * 2)", "time * a"}
    for text, (v, m) in zip(texts, _tape_pairs(texts, env, tables)):
        # no finite value either way (math.sinh raises on overflow where numpy gives inf)
        finite = np.where(np.isfinite(v), v, np.nan)
        np.testing.assert_allclose(finite, _reference(text, env, tables), rtol=1e-14, atol=0,
                                   err_msg=text)
        if text not in operators:
            np.testing.assert_allclose(m, np.abs(v), rtol=0, atol=0, err_msg=text)
    (v, m), = _tape_pairs(["(a - b) ^ 2"], env)
    np.testing.assert_array_equal(v, (env["a"] - env["b"]) ** 2)
    np.testing.assert_array_equal(m, (np.abs(env["a"]) + np.abs(env["b"])) ** 2)


def test_the_tape_is_lowered_once_per_build_and_reads_the_runs_parameter_values():
    """The same formulas (one build) give the same tape at the next run; a number that depends
    on a parameter is read through ``nums`` (the values a system is bound to), not the build's."""
    r = E.Num(1e3, tree=E.Sym("R"))
    formulas = {"i": E.binop("/", parse_expr("v1 - v2"), r)}
    names = ["v1", "v2"]
    assert A._tape(formulas, names, {}) is A._tape(formulas, names, {})
    ts = np.linspace(0, 1, 5)
    xs = np.column_stack([np.full(5, 277.0), np.full(5, 277.0 - 1e-11)])
    assert A.inexact_place(formulas, names, ts, xs, rtol=1e-8, atol=1e-8) is None
    found = A.inexact_place(formulas, names, ts, xs, rtol=1e-8, atol=1e-8,
                            nums=lambda n: 1e-12 if n is r else n.value)
    assert found is not None and found.place == "i"


def test_an_expression_without_code_is_left_out_and_the_others_kept():
    """der() has no code: its entry of the tape is missing (no value, NaN, which no check
    flags) and the other entries are computed."""
    tape = A._lower_tape([(0, parse_expr("der(a) + 1")), (1, parse_expr("a * 2"))], ["a"], {})
    got = A._run_tape(tape, np.array([[1.0, 2.0]]), np.zeros(2), {}, None)
    assert 0 not in got
    np.testing.assert_array_equal(got[1][0], [2.0, 4.0])
    v, m = A.magnitude(parse_expr("der(a)"), {"a": np.ones(3), "time": np.zeros(3)}, {})
    assert np.isnan(v).all() and np.isnan(m).all()
