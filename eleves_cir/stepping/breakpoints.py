"""Source breakpoints: the instants where a net's relations jump in time alone.

A ``vstep`` at t0 (``if(time >= t0, V1, V0)``), a ``signal_step``, any comparison of ``time``
with a number in a source or a nonlinear part, makes the relations discontinuous at that
instant. Inside a trapezoidal step (or at its end, where the step takes the value after the jump
as if it held over the whole step) such a jump costs the rule its order: an RL current driven
by a vstep at 1 ms erred by 5.0e-3 of its peak at 10 µs steps, halving with the step. SPICE
makes such instants breakpoints; so do the three loops here (solver._Run, the kernel's driver
solver._CompiledRun, the native loop's solver._NativeRun), the same way:

- the grid step containing a breakpoint b (b in (t_n, t_n+1]) is taken as a step to b, with the
  relations evaluated at the instant just before b (``left``: the largest double below b), of
  length b - t_n;
- at b the algebraic places and the states' derivatives are solved again with the states held,
  the relations evaluated just after b (``right``), as after a firing;
- then the rest of the grid step, from b to t_n+1 (nothing when b is the grid point itself:
  the point solved at b's right limit is that sample's).

Each piece is a trapezoidal step of a smooth stretch, so the run keeps second order (the RL:
3e-6 of its peak; tests/validation/test_breakpoints.py). Only comparisons whose one side is
``time`` and whose other side is a number (parameters and literals: no place, no table) count;
a jump the solver cannot see that way (``floor(time/T)``, a table of time with a vertical
step) steps as before. Events' guards are not breakpoints: their instants are located and fired
by the event machinery.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

from ..language import expr as E

_COMPARISONS = ("<", "<=", ">", ">=")


def instants(exprs: Iterable[E.Expr], nums=None) -> list[float]:
    """The sorted, distinct instants [s] at which a comparison of ``time`` with a number in
    ``exprs`` changes its value; ``nums``: the value of a number that depends on parameters
    (the system's, :attr:`~eleves_cir.stepping.system.Functions.nums`)."""
    found: set[float] = set()
    for e in exprs:
        for node in E.walk(e):
            if not isinstance(node, E.Bin) or node.op not in _COMPARISONS:
                continue
            for side, other in ((node.a, node.b), (node.b, node.a)):
                if isinstance(side, E.Sym) and side.name == E.TIME and not E.symbols(other):
                    try:
                        v = float(E.evaluate(other, {}, None, nums))
                    except (E.ExprError, ArithmeticError, ValueError, TypeError):
                        continue
                    if math.isfinite(v):
                        found.add(v)
    return sorted(found)


def of_system(system, start: float, stop: float) -> list[float]:
    """The breakpoints of a system in (start, stop] [s]: from its sources and nonlinear parts."""
    fn = system.functions
    exprs = [e for _row, e in fn.src_exprs] + [e for _row, e in fn.nl_exprs]
    return [b for b in instants(exprs, fn.nums) if start < b <= stop]


def left(b: float) -> float:
    """The instant just before b: the largest double below it."""
    return math.nextafter(b, -math.inf)


def right(b: float) -> float:
    """The instant just after b: the smallest double above it."""
    return math.nextafter(b, math.inf)


def pieces(t_prev: float, t1: float, breaks: list[tuple[float, bool]]):
    """The grid step (t_prev, t1] cut at its breakpoints ((instant, whether it is the grid point
    t1 itself) in time order, solver._Run._breaks_in): per breakpoint b, (start, length, end, b),
    a step from start of that length [s] with its relations taken at end (just before b, or t1
    when b lies a rounding after it), after which the places are solved again at right(b); then
    the rest of the step, (start, length), or None when the last breakpoint is t1 itself."""
    cuts = []
    for b, at_end in breaks:
        cuts.append((t_prev, (t1 if at_end else b) - t_prev, min(left(b), t1), b))
        t_prev = b
    rest = None if breaks and breaks[-1][1] else (t_prev, t1 - t_prev)
    return cuts, rest
