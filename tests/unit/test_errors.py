"""eleves_cir/errors.py: the "did you mean" hints."""

from eleves_cir.errors import did_you_mean


def test_a_close_spelling_is_suggested():
    assert did_you_mean("tua", ["tau", "V", "R1.R"]) == "did you mean 'tau'?"
    assert did_you_mean("gnd", ["GND", "a"]) == "did you mean 'GND'?"


def test_a_name_inside_an_instance_is_suggested_by_its_last_part():
    """'R' for the parameter R1.R of instance R1 (difflib alone finds 'R' and 'R1.R' too far
    apart); every instance that has one is named, exact matches of the whole name first."""
    assert did_you_mean("R", ["R1.R", "V", "tau"]) == "did you mean 'R1.R'?"
    hint = did_you_mean("J", ["J1.J", "J2.J", "M1.R"])
    assert hint is not None and "'J1.J'" in hint and "'J2.J'" in hint


def test_nothing_close_gives_no_hint():
    assert did_you_mean("zzz", ["R1.R", "V"]) is None
    assert did_you_mean("", ["R1.R"]) is None
