"""Units and SI suffixes: meg is not m, unit words are checked, never dropped."""

import pytest

from eleves_cir.language.parser import parse_expr
from eleves_cir.language.units import UnitError, convert, parse_unit, split_suffix


@pytest.mark.parametrize("text,value", [("1f", 1e-15), ("2p", 2e-12), ("3n", 3e-9), ("4u", 4e-6),
                                        ("5m", 5e-3), ("6k", 6e3), ("7meg", 7e6), ("7MEG", 7e6),
                                        ("8g", 8e9), ("9t", 9e12), ("10u", 1e-5), ("1.5e3k", 1.5e6)])
def test_si_suffixes(text, value):
    assert parse_expr(text).value == pytest.approx(value, rel=1e-15)


def test_capital_m_is_refused_as_ambiguous():
    with pytest.raises(Exception, match="ambiguous"):
        parse_expr("1M")
    with pytest.raises(UnitError, match="ambiguous"):
        split_suffix("MH")


def test_unit_words_are_kept_and_converted():
    n = parse_expr("10mH")
    assert n.unit == "H" and n.value == pytest.approx(0.01)
    assert convert(n.value, n.unit, "H") == pytest.approx(0.01)
    assert convert(1.0, "ms", "s") == pytest.approx(1e-3)
    with pytest.raises(UnitError, match="does not match"):
        convert(0.01, "H", "ohm")
    with pytest.raises(UnitError, match="declares no unit"):
        convert(0.01, "H", None)


def test_unit_expressions():
    assert parse_unit("V*s/rad").dim == parse_unit("N*m/A").dim
    assert parse_unit("kg*m^2").dim == (2, 1, 0, 0, 0, 0, 0)
    assert parse_unit("A*h").scale == pytest.approx(3600.0)
    with pytest.raises(UnitError):
        parse_unit("furlong")
