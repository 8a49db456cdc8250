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
    """One setting: its statement (``tran`` or ``options``), unit, type, default, least value
    (``minimum``; ``positive``: strictly above it) and the :class:`RunOptions` field it sets."""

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
    Setting("locate_events", "options", None, int, 1, "1: a guard that turns true within a "
            "step fires at its instant, located on the step (0: at the end of the step)",
            "locate_events", positive=False),
)

KINDS = ("tran", "options")


def of_kind(kind: str) -> dict[str, Setting]:
    """The settings of one statement (``tran`` or ``options``), by name."""
    return {s.name: s for s in SETTINGS if s.kind == kind}


BY_NAME: dict[str, Setting] = {s.name: s for s in SETTINGS}
