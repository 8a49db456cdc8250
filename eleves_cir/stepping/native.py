"""The native stepping loop: machine code for :mod:`eleves_cir.stepping.native_loop`, made once
per machine by numba and then loaded by llvmlite alone.

Why: a small run spent most of its process loading numba (0.17 s) and numba's load of the
cached stepping kernel (0.09 s, which imports scipy.linalg's BLAS with it, 0.11 s), for 4 ms of
stepping (``elevesc run rc_step.cir``: 0.60 s, the target 0.5 s; issue 13). The loop here steps
the nets the kernel's machinery is not needed for (no events, one marking: :func:`eligible`)
and loads in milliseconds.

How the machine code is made and kept:

1. numba compiles the loop's two functions (``step_loop``, ``apply_rows``) as C-callable
   functions without its runtime (``cfunc``, ``_nrt=False``) and gives their LLVM IR. The IR
   must declare nothing but LLVM intrinsics, the C library's math and what numba's C wrapper
   calls on an exception, which the loop never raises (it raises nothing; ``error_model=
   "numpy"``): those two GIL functions of numba's get definitions that trap, the rest resolve in
   the Python process. Anything else is refused where the IR is made, never at a run's end.
2. The IR is kept in the cache folder (``native-loop``), by the SHA-256 of the loop's source,
   of :mod:`.tolerances` (its numbers are compiled in), llvmlite's version and the host CPU
   (numba's IR names it); a later process reads it without importing numba. A wheel carries
   it too (:data:`SHIPPED`, made by hatch_build.py on the machine ``pip install .`` builds on),
   used while its key holds.
3. codegen.llvm's module loader turns the IR into machine code and keeps that on disk too (by
   the IR's own digest): a warm process parses nothing and compiles nothing (3-4 ms).

Making the IR imports numba and takes a second or two, once per machine (or per new version of
the loop): the run says so while it happens, as for the kernel.
"""

from __future__ import annotations

import ctypes
import hashlib
import json
import re
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .. import paths

_HERE = Path(__file__).resolve().parent
SOURCES = (_HERE / "native_loop.py", _HERE / "native.py", _HERE / "tolerances.py")
FORMAT = "eleves-native-loop 1"
# the native loop steps dense nets of at most this many solved places (a dense LU per step of a
# linear net, per Newton iteration of a nonlinear one: 64 places is 87,000 multiply-adds, 40 µs;
# larger nets go to the kernel's sparse LU and chord Newton)
NATIVE_LIMIT = 64
# the symbols numba's IR may declare besides LLVM's intrinsics and the C library: its C
# wrapper's exception path (never taken: the loop raises nothing), the Python C API (in the
# process) and numba's GIL functions (given a trap below)
_WRAPPER_SYMBOLS = {"PyErr_Clear", "PyErr_SetString", "PyErr_SetNone", "PyErr_WriteUnraisable",
                    "PyUnicode_FromString", "Py_DecRef", "numba_gil_ensure", "numba_gil_release"}
_TRAPS = ("numba_gil_ensure", "numba_gil_release")
_C_MATH = {"exp", "log", "log10", "sqrt", "pow", "fabs", "floor", "ceil", "sin", "cos", "fmod",
           "round", "trunc"}

BEFORE = "making the native stepping loop (once per machine, a few seconds) ..."

_STEP = ctypes.CFUNCTYPE(ctypes.c_int64, ctypes.c_uint64, ctypes.c_uint64, ctypes.c_uint64)
_ROWS = ctypes.CFUNCTYPE(ctypes.c_int64, ctypes.c_uint64, ctypes.c_uint64, ctypes.c_uint64,
                         ctypes.c_uint64, ctypes.c_int64, ctypes.c_int64, ctypes.c_int64)


# The loop's arguments (native_loop.step_loop): the slots of its three arrays.
# int64 slots -------------------------------------------------------------------------------
I_N = 0          # solved places (= rows: one marking, every row active)
I_NSTEPS = 1     # steps of this call
I_STEP0 = 2      # the grid index of the point the call starts from
I_EVERY = 3      # steps between samples
I_LAST = 4       # the grid index of the run's last step (always sampled)
I_MAXNEWTON = 5  # Newton's iteration limit
I_NL = 6         # 1: the net has nonlinear parts (Newton), 0: one solve per step
I_NJAC = 7       # entries of ∂f/∂x
I_KREC = 8       # in: the next sample's index; out: after this call's samples
I_DONE = 9       # out: the steps done
I_NEWTON = 10    # out: Newton iterations (solves), added to
I_FACTORS = 11   # out: factorisations, added to
I_FAILSTEP = 12  # out: the grid index of the step that failed
I_FAILIDX = 13   # out: the place (or row) it failed on, -1 if none
I_LEN = 14

# float64 slots -----------------------------------------------------------------------------
F_START = 0      # [s] the run's start time: the grid's times are start + k·grid step
F_GRID = 1       # [s] the grid step
F_H = 2          # [s] the step length of this call (the grid step, or the shorter last one)
F_T1 = 3         # [s] the end time of a one-step call of its own (the last step), else NaN
F_ATOL = 4
F_RTOL = 5
F_FAILT = 6      # out: [s] the time of the failing step
F_FAILSIZE = 7   # out: its update, refinement or growth figure
F_LEN = 8

# addresses ---------------------------------------------------------------------------------
P_G = 0          # n x n, the weights of the places (row-major)
P_D = 1          # n x n, the weights of their derivatives [1/s]
P_X = 2          # n, in/out: the point
P_XD = 3         # n, in/out: its derivatives
P_FSRC = 4       # the generated functions, void f(x, t, out)
P_FNL = 5
P_FJAC = 6
P_JROWS = 7      # int64 x njac: row of each derivative entry
P_JCOLS = 8      # int64 x njac: its column
P_RECT = 9       # the samples' times
P_RECX = 10      # the samples' points (rows of n)
P_WORK = 11      # float64 workspace of WORK(n, njac) entries
P_PIV = 12       # int64 x 2n: the row swaps of the factors, and the row order they make
P_LEN = 13

# statuses (the return value) ---------------------------------------------------------------
OK = 0
NOT_CONVERGED = 1
NOT_FINITE = 2
SINGULAR = 3
GROWN = 4        # the factors of the step's matrix grew beyond GROWTH_VERIFY (equilibrated)
UNSETTLED = 5    # a linear solve's refinement did not settle within MAX_REFINE corrections


# what each status leaves to the kernel, for the run's metadata
STATUS_WHY = {NOT_CONVERGED: "Newton did not converge", NOT_FINITE: "a value became non-finite",
              SINGULAR: "a pivot of the step's matrix was lost",
              GROWN: "the factors of the step's matrix grew beyond GROWTH_VERIFY (linear) or "
                     "GROWTH_MAX (a Newton iteration's)",
              UNSETTLED: "the refinement of a linear solve did not settle"}


def work_size(n: int, njac: int) -> int:
    """The float64 workspace the loop needs: A, its LU (n² each), nine n-vectors, ∂f/∂x."""
    return 2 * n * n + 9 * n + njac


class NativeLoopError(RuntimeError):
    """The loop's IR is not what this module can load (a numba that declares another symbol)."""


def _key() -> str:
    import llvmlite

    from ..codegen.llvm import _host, _init
    _init()
    h = hashlib.sha256(f"{FORMAT}\n{llvmlite.__version__}\n{' '.join(_host())}\n".encode())
    for p in SOURCES:
        h.update(p.read_bytes())
    return h.hexdigest()


def _declared(ir_text: str) -> set[str]:
    return set(re.findall(r'^declare[^@]*@"?([\w.$]+)"?\(', ir_text, re.M))


def make_ir() -> tuple[str, dict[str, str]]:
    """Compile the loop with numba and return its IR (one module: both functions, the traps)
    and the C names of its functions. Imports numba; raises NativeLoopError on IR it cannot
    load."""
    import warnings

    import numba
    from numba import types
    from numba.core.errors import NumbaExperimentalFeatureWarning

    from . import native_loop as NL
    u64, i64 = types.uint64, types.int64
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", NumbaExperimentalFeatureWarning)
        step = numba.cfunc(i64(u64, u64, u64), _nrt=False, error_model="numpy")(NL.step_loop)
        rows = numba.cfunc(i64(u64, u64, u64, u64, i64, i64, i64), _nrt=False,
                           error_model="numpy")(NL.apply_rows)
    import llvmlite.binding as llvm

    from ..codegen.llvm import _init
    _init()
    texts = [step._library.get_llvm_str(), rows._library.get_llvm_str()]
    for text in texts:
        bad = {s for s in _declared(text) if not s.startswith("llvm.")} - _WRAPPER_SYMBOLS - _C_MATH
        if bad:
            raise NativeLoopError(f"the native loop's IR declares {sorted(bad)}, which it cannot "
                                  f"load without numba")
    # one module: link the two, then define the traps
    mod = llvm.parse_assembly(texts[0])
    mod.link_in(llvm.parse_assembly(texts[1]))
    text = str(mod)
    for name in _TRAPS:
        if re.search(rf"^declare[^@]*@{name}\(", text, re.M):
            text = re.sub(rf"^declare[^\n]*@{name}\([^\n]*$",
                          f"define void @{name}(ptr %p) {{\n  call void @llvm.trap()\n"
                          "  unreachable\n}", text, flags=re.M)
    if "declare void @llvm.trap()" not in text:
        text += "\ndeclare void @llvm.trap()\n"
    llvm.parse_assembly(text).verify()
    return text, {"step": step.native_name, "rows": rows.native_name}


# the IR a wheel carries (hatch_build.py writes it while it builds, on the machine it installs
# on): used when its key is this process's (the same sources, llvmlite and CPU)
SHIPPED = _HERE / "__pycache__" / "native_loop.ll"


def _entry(text: str, key: str, names: dict[str, str]) -> str:
    return json.dumps(dict(names, key=key)) + "\n" + text


def _read_entry(path: Path, key: str) -> tuple[str, dict[str, str]] | None:
    """An IR entry (a JSON line of names and key, then the IR) if it holds for ``key``."""
    try:
        head, text = path.read_text(encoding="utf-8").split("\n", 1)
        names = json.loads(head)
    except (OSError, ValueError, UnicodeDecodeError):
        return None  # no entry, or a damaged one
    if not isinstance(names, dict) or names.pop("key", None) != key or \
            {"step", "rows"} - names.keys():
        return None
    return text, names


def write_shipped_ir() -> None:
    """Make the IR and write it where a wheel carries it (:data:`SHIPPED`): hatch_build.py."""
    text, names = make_ir()
    SHIPPED.parent.mkdir(exist_ok=True)
    tmp = SHIPPED.with_suffix(".tmp")
    tmp.write_text(_entry(text, _key(), names), encoding="utf-8")
    tmp.replace(SHIPPED)


def loop_ir(notice: Callable[[str], None] | None = None) -> tuple[str, dict[str, str]]:
    """The loop's IR and function names: the wheel's, the cache folder's, or made (numba) and
    kept in the cache folder."""
    key = _key()
    found = _read_entry(SHIPPED, key)
    if found is not None:
        return found
    folder = paths.cache_subdir("native-loop")
    path = folder / f"{key}.ll" if folder is not None else None
    if path is not None:
        found = _read_entry(path, key)
        if found is not None:
            return found
    if notice is not None:
        notice(BEFORE)
    text, names = make_ir()
    if path is not None:
        paths.write_cache_file(path, _entry(text, key, names).encode(), ".native-loop")
    return text, names


@dataclass(frozen=True)
class NativeLoop:
    """The loaded loop: ``step(iv, fv, pv)`` and ``rows(f, xs, ts, out)`` on numpy arrays."""

    module: object          # codegen.llvm's module (it owns the machine code)
    step_fn: Callable
    rows_fn: Callable

    def step(self, iv: np.ndarray, fv: np.ndarray, pv: np.ndarray) -> int:
        """One call of ``native_loop.step_loop`` (the arrays by address: they must stay alive
        and contiguous, which the caller's own references ensure)."""
        return int(self.step_fn(iv.ctypes.data, fv.ctypes.data, pv.ctypes.data))

    def rows(self, f, xs: np.ndarray, ts: np.ndarray, out: np.ndarray) -> np.ndarray:
        """out[k] = f(xs[k], ts[k]) for each sample (f a codegen.llvm NativeFunction)."""
        xs = np.ascontiguousarray(xs, float)
        ts = np.ascontiguousarray(ts, float)
        if len(ts):
            if out.shape[0] != len(ts) or not out.flags.c_contiguous or out.dtype != np.float64:
                raise ValueError("rows: out must be a contiguous float64 array of a row a sample")
            if xs.shape[1] < f.x_len or out.shape[1] < f.out_len:
                raise ValueError(f"rows: {f.name} needs rows of {f.x_len} in, {f.out_len} out")
            self.rows_fn(f.address, xs.ctypes.data, ts.ctypes.data, out.ctypes.data, len(ts),
                         xs.shape[1], out.shape[1])
        return out


_LOADED: list[NativeLoop] = []


def loop(notice: Callable[[str], None] | None = None) -> NativeLoop:
    """The native loop, loaded once per process."""
    if not _LOADED:
        from ..codegen.llvm import _Module
        text, names = loop_ir(notice)
        mod = _Module(text, [names["step"], names["rows"]])
        _LOADED.append(NativeLoop(mod, _STEP(mod.addresses[0]), _ROWS(mod.addresses[1])))
    return _LOADED[0]


# the stepping the native loop takes on (auto): at most this many seconds by its cost model, a
# budget below what loading the kernel costs (numba and the kernel: 0.3 s, warm), beyond which
# the kernel's sparse factors and chord Newton (factors kept across iterations and steps) are
# the faster way: the paper EV, 350,000 steps of 33 places, would take the native loop's full
# Newton about 6 s (35 times its first second, 0.17 s), the kernel 0.7 s
NATIVE_BUDGET_S = 0.2
# the cost model [s]: a step's fixed cost (the sources' call, the history, the loop), a Newton
# iteration's (the nonlinear parts' and their derivatives' calls), a multiply-add of the dense
# loops, and the Newton iterations of a nonlinear step; fitted on the nets of
# `benchmarks/run.py --only native` (measured against predicted, the least of 5 runs: pmsm_sine
# 0.0032 s / 0.0034 s, vehicle_coast_wheels 0.0159 / 0.0165, the paper EV's first second
# 0.173 / 0.188, rlc_series' million steps 0.030 / 0.105)
STEP_S = 1e-7
ITERATION_S = 2e-7
FLOP_S = 3e-10
NEWTON_ITERATIONS = 3


def predicted_seconds(n: int, njac: int, nonlinear: bool, nsteps: int) -> float:
    """The native loop's stepping time [s] by its cost model: per step, a solve of the dense
    factors and the history (4·n² multiply-adds) for a linear net; for a nonlinear one, at each
    of NEWTON_ITERATIONS iterations, the functions' calls, a dense LU (n³/3), the residual and
    the solve (4·n²), the factors' growth (3.5·n²) and the Jacobian's entries."""
    if nonlinear:
        per_step = NEWTON_ITERATIONS * (ITERATION_S + FLOP_S * (n ** 3 / 3.0 + 7.5 * n * n + njac))
    else:
        per_step = FLOP_S * 4.0 * n * n
    return nsteps * (STEP_S + per_step)


def eligible(system, n_active_rows: int, nsteps: int | None = None) -> str | None:
    """Why the native loop cannot step ``system`` (None: it can): it steps nets without events,
    whose every relation is active in the one marking, of 1 to NATIVE_LIMIT solved places, with
    native generated functions; and, given ``nsteps``, within NATIVE_BUDGET_S by its cost model
    (:func:`predicted_seconds`)."""
    lay = system.layout
    if system.functions.backend != "numba":
        return "its functions are Python (the numpy backend)"
    if lay.event_names:
        return "it has events (the kernel locates and fires them)"
    if not 0 < system.n <= NATIVE_LIMIT:
        return f"it has {system.n} solved places (the native loop takes 1 to {NATIVE_LIMIT})"
    if n_active_rows != len(lay.transition_names) or n_active_rows != system.n:
        return "not every relation is active in its marking"
    if nsteps is not None:
        cost = predicted_seconds(system.n, len(lay.jac_rows), len(lay.nl_rows) > 0, nsteps)
        if cost > NATIVE_BUDGET_S:
            return (f"its {nsteps} steps would take the native loop about {cost:.2g} s (its "
                    f"dense LU and full Newton), more than the kernel's load and its steps")
    return None
