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
