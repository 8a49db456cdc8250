"""eleves-cir: a netlist compiler and simulator for electric-vehicle powertrains.

Pipeline, stage by stage (the modules are still flat; the move into one subpackage a stage is
part of the architecture issue):

- language: :mod:`sources` (reading text: BOM, line ends), :mod:`parser` (the stored LALR
  parser, one-pass error recovery), :mod:`ast_builder` (-> the frozen dataclasses of
  :mod:`syntax`), :mod:`syntax_errors` (errors in words), :mod:`includes` and
  :mod:`statement_store` (the include loader, the library's parsed statements on disk),
  :mod:`units`, :mod:`expr` (expression trees, one table of functions);
- compiler: :mod:`compiler` (named passes -> :class:`net.Net`), :mod:`settings` (the table of
  analysis settings), :mod:`library`, :mod:`builder` (``elevesc new``);
- the net: :mod:`net` (canonical ``.net`` text, atomic writes);
- structure and reduction: :mod:`reduce` (alias, explicit and terminal elimination),
  :mod:`index` (index reduction: Pantelides, dummy derivatives, hidden constraints, tied
  initial values), :mod:`structure` (matching, what is over- or under-determined);
- code generation: :mod:`lowering` (trees -> one list of operations), :mod:`codegen` (Python),
  :mod:`llvmgen` (native code through llvmlite);
- stepping: :mod:`solver` (the system, the runs, the segments a firing may start),
  :mod:`kernel` (the compiled time loop), :mod:`jitcache`, :mod:`limits`;
- results: :mod:`results` (CSV + sidecar, NPZ, MAT, Parquet), :mod:`summary`, :mod:`plot`;
- command line: :mod:`cli`, :mod:`destination`, :mod:`errors`, :mod:`paths`.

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
