"""A number literal keeps the letters written after it (``mH`` of ``10mH``) on its node: the
compiler's messages about its unit quote them from there, not from the source text."""

from __future__ import annotations

import pytest

from eleves_cir.compiler.passes import compile_program
from eleves_cir.errors import ModelError, SourceRegistry
from eleves_cir.language import parser as P
from eleves_cir.language.ast_builder import written_suffix


def test_a_number_keeps_the_suffix_written(tmp_path):
    n = P.parse_expr("10mH")
    assert (n.value, n.unit, written_suffix(n)) == (0.01, "H", "mH")
    assert n == P.parse_expr("0.01")
    assert written_suffix(P.parse_expr("7deg")) == "deg"
    # the compiler's messages quote it from the node: the source text is not read again
    file = tmp_path / "l.cir"
    program = P.load_program(file, text='.include "electrical.cir"\n.param L = 1.5kohm [H]\n'
                                        "V1 a gnd vsource V=1\nR1 a gnd resistor R=1k\n")
    SourceRegistry.add(P.display_path(file), "\n\n")
    with pytest.raises(ModelError, match="unit 'kohm' does not match"):
        compile_program(program)
