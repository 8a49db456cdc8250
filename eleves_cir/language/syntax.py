"""The source program as frozen dataclasses: what the parser's Transformer produces.

Each node keeps the :class:`~eleves_cir.errors.Span` it came from, so every later diagnostic can
point at the user's text.
"""

from __future__ import annotations

from dataclasses import dataclass, field

from ..errors import Span
from .expr import Expr


@dataclass(frozen=True)
class Include:
    path: str
    span: Span


@dataclass(frozen=True)
class ParamDecl:
    """``.param NAME = default [unit] "description"``; ``default`` is None when required."""

    name: str
    default: Expr | None
    unit: str | None
    doc: str | None
    span: Span


@dataclass(frozen=True)
class StateDecl:
    """``.state NAME = initial [unit] "description"``: a place that appears under ``der()``."""

    name: str
    init: Expr
    unit: str | None
    doc: str | None
    span: Span


@dataclass(frozen=True)
class VarDecl:
    """``.var NAME [= guess] [unit]``: an internal algebraic place (guess used at t = 0)."""

    name: str
    guess: Expr | None
    unit: str | None
    doc: str | None
    span: Span


@dataclass(frozen=True)
class Port:
    """A typed port; ``direction`` is ``in``/``out`` for signals, ``default`` for open ports."""

    name: str
    domain: str
    direction: str | None
    default: Expr | None
    span: Span


@dataclass(frozen=True)
class Override:
    name: str
    value: Expr
    span: Span


@dataclass(frozen=True)
class NodeRef:
    name: str
    span: Span


@dataclass(frozen=True)
class Instance:
    """``NAME node... TYPE key=value...``: nodes bind to the type's ports in order."""

    name: str
    nodes: tuple[NodeRef, ...]
    type_name: str
    type_span: Span
    overrides: tuple[Override, ...]
    span: Span


@dataclass(frozen=True)
class Equation:
    """``lhs = rhs``; ``modes`` lists the modes in which it holds (None: always)."""

    lhs: Expr
    rhs: Expr
    span: Span
    modes: tuple[str, ...] | None = None


@dataclass(frozen=True)
class ModeDecl:
    """``.mode a b c = a``: Petri-net places of one component, the named one holding the token."""

    names: tuple[str, ...]
    initial: str
    span: Span


@dataclass(frozen=True)
class Fire:
    """``.fire a -> b when guard``: a discrete transition from input to output modes."""

    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    guard: Expr
    span: Span


@dataclass(frozen=True)
class Output:
    name: str
    expr: Expr
    span: Span


@dataclass(frozen=True)
class Metric:
    """``.metric NAME = EXPR [UNIT] "doc"``: a figure of merit of a run, computed from its result
    (an expression with reductions such as ``final(vx)``; eleves_cir/analyses/metrics.py)."""

    name: str
    expr: Expr
    unit: str | None
    doc: str | None
    span: Span


@dataclass(frozen=True)
class Setting:
    name: str
    value: Expr | str
    span: Span


@dataclass(frozen=True)
class TableDecl:
    """A time table: inline ``points`` or a CSV ``file`` with named ``x``/``y`` columns."""

    name: str
    points: tuple[tuple[Expr, Expr], ...]
    settings: tuple[Setting, ...]
    span: Span


@dataclass(frozen=True)
class Analysis:
    """``.tran`` (step, stop, interval) or ``.options`` settings."""

    kind: str
    settings: tuple[Setting, ...]
    span: Span


Statement = (Include | ParamDecl | StateDecl | VarDecl | Instance | Equation | ModeDecl | Fire
             | Output | TableDecl | Analysis | Metric)


@dataclass(frozen=True)
class ComponentDef:
    """A component definition; the top level of a system file is one too (name ``""``)."""

    name: str
    ports: tuple[Port, ...]
    body: tuple[Statement, ...]
    span: Span
    doc: str = ""
    file: str = ""

    def of_type(self, cls) -> list:
        return [s for s in self.body if isinstance(s, cls)]


@dataclass(frozen=True)
class SourceFile:
    """One parsed file: its definitions and its top-level statements, in order."""

    path: str
    components: tuple[ComponentDef, ...]
    statements: tuple[Statement, ...]
    includes: tuple[Include, ...] = field(default=())
