"""eleves-cir: a netlist compiler and simulator for electric-vehicle powertrains.

Pipeline (one module a stage): :mod:`parser` (.cir text -> syntax dataclasses) ->
:mod:`compiler` (named passes -> :class:`net.Net`) -> :mod:`net` (canonical .net text) ->
:mod:`solver` (trapezoidal integration) -> :mod:`results` (CSV / NPZ / MAT).
"""

__version__ = "0.1.0"

from .compiler import compile_file  # noqa: E402
from .errors import ModelError, RunError, UsageError  # noqa: E402
from .net import read_net, write_net  # noqa: E402
from .solver import RunOptions, simulate  # noqa: E402

__all__ = ["compile_file", "ModelError", "RunError", "UsageError", "read_net", "write_net",
           "RunOptions", "simulate", "__version__"]
