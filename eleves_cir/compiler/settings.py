"""The analysis settings: one table for every setting a netlist may give.

Before this table a setting was spelled in four places (the compiler's key lists, the ``.net``'s
flat ``[analysis]`` list that merged ``.tran`` and ``.options``, ``run_options`` and the solver),
and it showed: ``.options newton_tol=1e-3`` compiled, reached the ``.net`` and was silently
ignored.  Now the compiler accepts exactly the names below (anything else is an error at its
position, with a "did you mean"), the ``.net`` writes each with its kind, and
:func:`eleves_cir.stepping.solver.run_options` fills
:class:`eleves_cir.stepping.solver.RunOptions` from the field each one names;
a test holds every row to a field the solver reads.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Setting:
    """One setting: its statement (``tran``, ``options`` or ``ac``), unit, type (``str``: a name or
    names), default, least value (``minimum``; ``positive``: strictly above it) and the field it
    sets (:class:`RunOptions`'s for tran and options, :class:`~eleves_cir.analyses.ac.AcOptions`'s
    for ac)."""

    name: str
    kind: str
    unit: str | None
    type: type
    default: float | None
    doc: str
    field: str
    minimum: float = 0.0
    positive: bool = True


SETTINGS: tuple[Setting, ...] = (
    Setting("step", "tran", "s", float, None, "the fixed step of the trapezoidal rule", "step"),
    Setting("stop", "tran", "s", float, None, "the end of the run", "stop"),
    Setting("start", "tran", "s", float, 0.0, "the time of the first point", "start",
            positive=False),
    Setting("interval", "tran", "s", float, None, "the time between recorded samples (a "
            "whole number of steps; every step when absent)", "interval"),
    Setting("damp_steps", "options", None, int, 2, "backward-Euler steps after a firing "
            "(0: none)", "damp_steps", positive=False),
    Setting("rtol", "options", None, float, 1e-8, "Newton's relative tolerance", "rtol"),
    Setting("atol", "options", None, float, 1e-8, "Newton's absolute tolerance", "atol"),
    Setting("max_newton", "options", None, int, 50, "Newton iterations a step at most",
            "max_newton"),
    Setting("max_firings", "options", None, int, 50, "firings in one step at most (more is "
            "chattering)", "max_firings"),
    Setting("from_op", "tran", None, int, 0, "1: the run starts from the operating point (written "
            "'.tran ... start=op'), 0: from the initial values", "from_op", positive=False),
    # the small-signal sweep (eleves_cir/analyses/ac.py, AcOptions): '.ac dec N F1 F2 in=... out=...'
    Setting("points", "ac", None, int, 10, "points a decade of the sweep", "points"),
    Setting("fstart", "ac", "Hz", float, None, "the sweep's first frequency", "fstart"),
    Setting("fstop", "ac", "Hz", float, None, "the sweep's last frequency", "fstop"),
    Setting("in", "ac", None, str, None, "the input: a source instance or a parameter", "inp"),
    Setting("out", "ac", None, str, None, "the outputs: .output names or places, comma "
            "separated", "out"),
)

KINDS = ("tran", "options", "ac")
RUN_KINDS = ("tran", "options")  # the kinds that fill RunOptions (the others: their analysis)


def of_kind(kind: str) -> dict[str, Setting]:
    """The settings of one statement (``tran``, ``options`` or ``ac``), by name."""
    return {s.name: s for s in SETTINGS if s.kind == kind}


BY_NAME: dict[str, Setting] = {s.name: s for s in SETTINGS}
