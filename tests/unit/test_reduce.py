"""Explicit elimination (eleves_cir/reduction/elimination.py) and the order of the solved places (solver).

A chain of explicit definitions, each using the next place, must not grow along the chain: every
eliminated place's expression stays within GROWN_SIZE times the size bound.  The solved places
of a chain of cells come out banded."""

import numpy as np

from eleves_cir.compiler.passes import compile_file
from eleves_cir.language import expr as E
from eleves_cir.reduction import elimination as R
from eleves_cir.stepping.solver import band_order, build_system


def _chain_rows(n):
    """y_k = y_{k+1} + sin(s) * y_{k+1} for k < n, and a state s: each definition uses the next
    place twice, so substituting the chain would double the tree at each link."""
    rows = []
    for k in range(n):
        nxt = E.Sym(f"y{k + 1}")
        nl = E.binop("*", E.call("sin", (E.Sym("s"),)), nxt)
        rows.append(R.Row(f"r{k}", (), {f"y{k}": 1.0, f"y{k + 1}": -1.0}, {}, E.neg(nl), E.ZERO))
    rows.append(R.Row("last", (), {f"y{n}": 1.0, "s": -1.0}, {}, E.ZERO, E.ZERO))
    rows.append(R.Row("ode", (), {"s": 1.0}, {"s": 1.0}, E.ZERO, E.Num(1.0)))
    return rows


def test_a_chain_of_definitions_stays_bounded():
    n = 200
    rows = _chain_rows(n)
    names = [f"y{k}" for k in range(n + 1)] + ["s"]
    red = R.Reduction(rows, names, {}, [])
    out = R.eliminate_explicit(red, {"s"}, max_size=20, max_uses=4)
    assert out.eliminated, "the chain's definitions are eliminated where they fit"
    biggest = max(R._size(e) for e in out.eliminated.values())
    assert biggest <= R.GROWN_SIZE * 20, biggest
    # every eliminated place is written in kept places only
    kept = set(out.kept)
    for e in out.eliminated.values():
        assert E.symbols(e) <= kept | {E.TIME}
    # and the kept rows still determine the places: as many rows as kept places
    assert len(out.rows) == len(out.kept)


CHAIN = """* a ladder of 40 RC cells
.include "electrical.cir"
V1 n0 gnd vstep V1=1
{cells}
G0 gnd ground
.tran step=1m stop=10m
"""


def test_solved_places_of_a_ladder_are_banded(tmp_path):
    cells = "\n".join(f"R{k} n{k} n{k + 1} resistor R=1\nC{k} n{k + 1} gnd capacitor C=1m"
                      for k in range(40))
    path = tmp_path / "ladder.cir"
    path.write_text(CHAIN.format(cells=cells), encoding="utf-8")
    net = compile_file(path).net
    s = build_system(net)
    rows, cols = np.nonzero((s.matrices.G != 0) | (s.matrices.D != 0))
    # the rows are the relations in their own order: measure the coupling of columns instead
    coupled = max(abs(int(a) - int(b)) for r in set(rows.tolist())
                  for a in cols[rows == r] for b in cols[rows == r])
    assert coupled <= 4, coupled
    # against the alphabetical order (n0, n1, n10, n11, ...), which spreads neighbours apart
    alpha = sorted(s.layout.names)
    pos = {nm: j for j, nm in enumerate(alpha)}
    spread = max(abs(pos[s.layout.names[a]] - pos[s.layout.names[b]]) for r in set(rows.tolist())
                 for a in cols[rows == r] for b in cols[rows == r])
    assert spread > 4 * coupled
    assert band_order([], []) == []


def test_terminal_places_leave_the_system_in_a_chain():
    """s' = 1 - s; a = s^2 + sin(s) (read by b's row only); b = a + cos(s) (read by nobody);
    c = s + d, d = 2 c (read by each other: an algebraic loop, kept)."""
    s = E.Sym("s")
    rows = [
        R.Row("ode", (), {"s": 1.0}, {"s": 1.0}, E.ZERO, E.Num(1.0)),
        R.Row("ra", (), {"a": 1.0}, {}, E.neg(E.binop("+", E.binop("^", s, E.Num(2.0)),
                                                       E.call("sin", (s,)))), E.ZERO),
        R.Row("rb", (), {"b": 2.0, "a": -2.0}, {}, E.neg(E.call("cos", (s,))), E.ZERO),
        R.Row("rc", (), {"c": 1.0, "s": -1.0, "d": -1.0}, {}, E.ZERO, E.ZERO),
        R.Row("rd", (), {"d": 1.0, "c": -2.0}, {}, E.ZERO, E.ZERO),
    ]
    red = R.Reduction(rows, ["s", "a", "b", "c", "d"], {}, [])
    out = R.eliminate_terminal(red, {"s"})
    assert out.kept == ["s", "c", "d"]
    assert [r.name for r in out.rows] == ["ode", "rc", "rd"]
    assert sorted(out.removed_rows) == ["ra", "rb"]
    # b is written in kept places only (a's definition substituted), and has the right value
    for p in ("a", "b"):
        assert E.symbols(out.eliminated[p]) <= {"s"}
    v = 0.7
    b = E.evaluate(out.eliminated["b"], {"s": v})
    assert abs(b - (v ** 2 + np.sin(v) + 0.5 * np.cos(v))) < 1e-15


def test_a_state_or_a_place_in_its_own_nonlinear_part_is_not_terminal():
    s = E.Sym("s")
    rows = [
        R.Row("ode", (), {"s": 1.0}, {"s": 1.0}, E.ZERO, E.Num(1.0)),
        # y + y^3 = s: y is read only here, but implicitly
        R.Row("ry", (), {"y": 1.0, "s": -1.0}, {}, E.binop("^", E.Sym("y"), E.Num(3.0)), E.ZERO),
    ]
    red = R.Reduction(rows, ["s", "y"], {}, [])
    out = R.eliminate_terminal(red, {"s"})
    assert out is red
    assert s.name in out.kept
