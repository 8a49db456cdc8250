"""eleves-cir: a netlist compiler and simulator for electric-vehicle powertrains.

Pipeline, a subpackage per stage (the README's "Architecture" section says the same):

- ``language/``: ``.cir`` text -> frozen syntax dataclasses (sources, the stored LALR parser with
  one-pass error recovery, the AST builder, errors in words, includes, the library's stored
  statements, units, expression trees with one table of functions);
- ``compiler/``: syntax -> the canonical :class:`net.Net` (named passes, the settings table, the
  library's descriptions, ``elevesc new``);
- :mod:`net` (top level, between stages): the canonical ``.net`` text, read and written atomically;
- ``reduction/``: alias, explicit and terminal elimination, index reduction (Pantelides, dummy
  derivatives), structural checks;
- ``codegen/``: one lowering of the trees into operations, printed as Python or LLVM IR;
- ``stepping/``: the system, the trapezoidal runs and the compiled kernel, its JIT cache, limits;
- ``analyses/``: the operating point (``elevesc op``), linearisation (``linearize``) and the
  small-signal frequency response (``ac``), on the numerics the runs share
  (``stepping/numerics.py``: residuals and Jacobians at a point, damped Newton, homotopies);
  figures of merit of a result (``metrics``) and design-space sweeps (``sweep``);
- ``results/``: formats (CSV + sidecar, NPZ, MAT, Parquet), summaries, plots;
- ``cli/``: the ``elevesc`` command and its output checks;
- :mod:`errors` and :mod:`paths` (top level): positioned diagnostics, data and cache paths.

The public names below are imported on first use (module ``__getattr__``), so that
``import eleves_cir`` (and the command line's ``--help``, ``lib`` and ``check``) does not pay for
numpy, scipy or numba until something needs them.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

__version__ = "0.1.0"

# public name -> the module that defines it
_LAZY = {
    "compile_file": "compiler.passes",
    "ModelError": "errors", "RunError": "errors", "UsageError": "errors",
    "read_net": "net", "write_net": "net",
    "RunOptions": "stepping.solver", "simulate": "stepping.solver",
    "operating_point": "analyses.op", "linearize": "analyses.linearize", "ac": "analyses.ac",
    "sweep": "analyses.sweep",
}

__all__ = ["compile_file", "ModelError", "RunError", "UsageError", "read_net", "write_net",
           "RunOptions", "simulate", "operating_point", "linearize", "ac", "sweep", "__version__"]

if TYPE_CHECKING:  # for type checkers and editors: the names as if imported eagerly
    from .analyses.ac import ac
    from .analyses.linearize import linearize
    from .analyses.op import operating_point
    from .analyses.sweep import sweep
    from .compiler.passes import compile_file
    from .errors import ModelError, RunError, UsageError
    from .net import read_net, write_net
    from .stepping.solver import RunOptions, simulate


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
