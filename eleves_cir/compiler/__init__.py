"""Stage 2, the compiler: syntax -> the flattened, canonical :class:`eleves_cir.net.Net`.

:mod:`.passes` (the named passes: flatten, bind ports, check units, number places),
:mod:`.result` (what a compile returns), :mod:`.cache` (the command line's compile cache),
:mod:`.settings` (the one table of analysis settings), :mod:`.library` (what ``elevesc lib``
shows), :mod:`.builder` (``elevesc new``).  ``compile_file`` is imported on first use, so that
importing a sibling (the settings table) does not load the passes.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from .passes import Compiled, compile_file

__all__ = ["Compiled", "compile_file"]


def __getattr__(name: str):
    if name in __all__:
        from . import passes
        return getattr(passes, name)
    raise AttributeError(f"module 'eleves_cir.compiler' has no attribute '{name}'")
