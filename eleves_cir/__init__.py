"""eleves-cir: a netlist compiler and simulator for electric-vehicle powertrains.

Pipeline (one module a stage): :mod:`parser` (.cir text -> syntax dataclasses) ->
:mod:`compiler` (named passes -> :class:`net.Net`) -> :mod:`net` (canonical .net text) ->
:mod:`solver` (trapezoidal integration) -> :mod:`results` (CSV / NPZ / MAT).

The public names below are imported on first use (module ``__getattr__``), so that
``import eleves_cir`` (and the command line's ``--help``, ``lib`` and ``check``) does not pay for
numpy, scipy or numba until something needs them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

__version__ = "0.1.0"

# public name -> the module that defines it
_LAZY = {
    "compile_file": "compiler",
    "ModelError": "errors", "RunError": "errors", "UsageError": "errors",
    "read_net": "net", "write_net": "net",
    "RunOptions": "solver", "simulate": "solver",
}

__all__ = ["compile_file", "ModelError", "RunError", "UsageError", "read_net", "write_net",
           "RunOptions", "simulate", "__version__"]

if TYPE_CHECKING:  # for type checkers and editors: the names as if imported eagerly
    from .compiler import compile_file
    from .errors import ModelError, RunError, UsageError
    from .net import read_net, write_net
    from .solver import RunOptions, simulate


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'eleves_cir' has no attribute '{name}'")
    import importlib
    value = getattr(importlib.import_module(f".{module}", __name__), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))
