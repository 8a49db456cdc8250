"""The compiler's result, in a module of its own that imports no parser and no pass: the compile
cache (:mod:`.cache`) pickles and loads these classes without importing lark or the passes.
:mod:`.passes` re-exports them (``from eleves_cir.compiler.passes import Compiled`` still works).
"""

from __future__ import annotations

from dataclasses import dataclass

from ..errors import Diagnostic, Span
from ..net import Net


@dataclass
class InstanceInfo:
    """One component instance, for ``--stats``: its path, its component, its flow lines."""

    path: str
    type_name: str
    flow_lines: int
    span: Span | None


@dataclass(frozen=True)
class Compiled:
    """The compiler's result: the net, and the per-instance statistics for ``--stats``."""

    net: Net
    instances: tuple[InstanceInfo, ...]
    # what compiles but is likely wrong (a node with one connection): printed, never fatal
    warnings: tuple[Diagnostic, ...] = ()
    # a '.tran' missing or incomplete: for check and compile (run says it when it matters)
    analysis_warnings: tuple[Diagnostic, ...] = ()


@dataclass(frozen=True)
class CheckSummary:
    """What ``elevesc check`` found beyond the compile, once the structural analysis and the
    index reduction of the reachable markings passed: the index reduction's warnings (as
    printed, without the ``warning:`` prefix) and the counts of its note."""

    warnings: tuple[str, ...]
    changed: bool
    differentiated: int
    demoted: int
