"""One constant value written in the netlist's number syntax, outside a netlist: a command-line
option (``--stop 10m``, ``--from 1kHz``), a ``--set`` or a sweep's value.  The callers word the
errors for their option; what is wrong is found here, once."""

from __future__ import annotations

from ..errors import ModelError


class ValueProblem(ValueError):
    """Why a text is not a constant value: ``kind`` is "syntax" (``detail``: the parser's
    message), "unit" (``detail``: why the unit word does not convert; ``unit_word``: the word),
    "unit inside" (a unit word inside an expression, not on a bare value) or "not constant"
    (``detail``: what could not be evaluated)."""

    def __init__(self, kind: str, detail: str = "", unit_word: str | None = None):
        super().__init__(detail or kind)
        self.kind, self.detail, self.unit_word = kind, detail, unit_word


def constant_value(text: str, unit: str | None, where: str) -> float:
    """The value of ``text`` (a number with an SI suffix, a number and a unit word, or a constant
    expression such as ``1/50``), in ``unit`` when a unit word is given.  Raises
    :class:`ValueProblem`; ``where`` names the text in the parser's messages."""
    from . import expr as E
    from .parser import parse_expr
    from .units import UnitError, convert
    try:
        tree = parse_expr(text.strip(), where)
    except ModelError as exc:
        raise ValueProblem("syntax", exc.diagnostics[0].message) from None
    if isinstance(tree, E.Num) and tree.unit is not None:
        try:
            return convert(tree.value, tree.unit, unit)
        except UnitError as exc:
            raise ValueProblem("unit", str(exc), tree.unit) from None
    if any(isinstance(n, E.Num) and n.unit is not None for n in E.walk(tree)):
        raise ValueProblem("unit inside")
    try:
        return float(E.evaluate(E.fold(tree), {}))
    except (E.ExprError, ArithmeticError) as exc:
        raise ValueProblem("not constant", str(exc)) from None
