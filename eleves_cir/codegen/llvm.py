"""Native code for the hot loop: expression trees -> LLVM IR text -> machine code (llvmlite MCJIT).

A second back end beside :mod:`eleves_cir.codegen.pysource`: the same assignments ``out[k] = expr(x, t)``
are lowered (:func:`eleves_cir.codegen.lowering.lower`: one operation per distinct sub-expression), the
operations are printed as LLVM IR (each function's instructions come from its row of
:data:`eleves_cir.language.expr.TABLE`) and compiled in milliseconds, where numba needs seconds for the
Python text of a large Jacobian.  Each generated function has the C shape

    void f(uint64 x_addr, double t, uint64 out_addr)

(the addresses of two float64 arrays; they must not overlap) and comes back as a
:class:`NativeFunction`, which implements numba's Wrapper Address Protocol: an ``@njit`` function
whose explicit signature has an argument of type ``types.FunctionType(NATIVE_SIGNATURE)`` takes it
as a first-class function and calls it as ``f(x.ctypes.data, t, out.ctypes.data)``.  From plain
Python it is called like the generated Python functions: ``f(x, t, out)`` returns ``out``.

Semantics are those of the lazy Python reference (:mod:`eleves_cir.codegen.pysource`) in IEEE
double arithmetic: comparisons give 1.0/0.0 (ordered, so NaN compares false, except ``!=``),
``if(c, a, b)`` is ``a`` when ``c != 0.0`` (NaN included) and evaluates both branches (no FP op
traps, a division by zero gives an unused Inf/NaN), ``min``/``max`` keep Python's argument order,
``lookup`` is ``numpy.interp`` and ``lookup_slope`` the bisection of codegen's ``_slope``.  Where
Python raises (``1/0``, ``sqrt(-1)``, ``exp(1000)``, ``(-8)^(1/3)``) the native code yields the
IEEE result (Inf or NaN), as the numba back end does.

Only indices and numbers (written as exact IEEE hex) reach the IR text: the functions are named
``fn0, fn1, ...`` and the tables ``tx0, ty0, ...``, so no name from a netlist is ever written
into code.  Compiled modules are cached in-process by the hash of their IR text.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import hashlib
import math
import os
import struct
import threading
import weakref
from collections.abc import Callable, Collection, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import llvmlite
import llvmlite.binding as llvm
import numpy as np

from ..language import expr as E
from . import lowering as L
from .lowering import CodegenError


def native_signature():
    """numba's signature of the generated functions, void f(uint64 x_addr, double t, uint64
    out_addr) (numba's ``arr.ctypes.data`` is a uintp). numba is imported here, not at the top:
    a run stepped by the native loop (stepping/native.py) never loads it (0.3 s, issue 13)."""
    from numba.core import types
    return types.void(types.uintp, types.float64, types.uintp)

_CFUNC = ctypes.CFUNCTYPE(None, ctypes.c_uint64, ctypes.c_double, ctypes.c_uint64)

# the C library's functions the generated code may call (the rows of expr.TABLE, and those LLVM
# calls for its intrinsics), bound at start-up where the process does not have them already
_C_LIBRARY = (*sorted({c for f in E.TABLE.values() for c in f.c_library}),
              "sin", "cos", "sincos", "exp", "log", "log10", "fmod")

ONE = "0x3FF0000000000000"
ZERO = "0x0000000000000000"
# the global array of a module's run-time numbers (reduction/params.py): external, so that the
# optimiser does not take its zero initialiser for its value; written once the module is loaded
PARAMS = "params"


def _hex(v: float) -> str:
    """The exact LLVM spelling of a double (its IEEE bits in hex)."""
    return f"0x{struct.unpack('<Q', struct.pack('<d', float(v)))[0]:016X}"


def _const(v: float) -> str:
    v = float(v)
    if math.isnan(v) or math.isinf(v):
        raise CodegenError(f"non-finite constant {v}")
    return _hex(v)


# ---------------------------------------------------------------------------------------------
# LLVM set-up (once per process)

# optimisation level of the machine-code generator: 2 costs ~60 ms on the paper's functions
# (0: ~13 ms, with ~10 % slower code); the IR pipeline runs at O2 in any case
CODEGEN_OPT = 2

_lock = threading.Lock()
_ready = False
# by IR digest; a module lives as long as one of its NativeFunctions does (a parameter sweep in
# one process does not keep every net it compiled)
_cache: weakref.WeakValueDictionary[str, _Module] = weakref.WeakValueDictionary()
# the machine code of the modules made last (by _disk_key), so that a module with run-time
# numbers, which each set of values loads afresh, is never compiled twice in a process (6 ms to
# load the paper EV's functions, against 0.1 s to compile them)
_objects: dict[str, bytes] = {}
OBJECTS_KEPT = 64
# modules whose machine code this process made (LLVM's code generation), and those loaded from
# machine code made before (in this process or kept on disk)
stats = {"compiled": 0, "loaded": 0}


def _keep_object(key: str, obj: bytes | None) -> None:
    if obj is None:
        return
    _objects.pop(key, None)
    _objects[key] = obj
    while len(_objects) > OBJECTS_KEPT:
        del _objects[next(iter(_objects))]


def _init() -> None:
    global _ready
    if _ready:
        return
    llvm.initialize_native_target()
    llvm.initialize_native_asmprinter()
    # the math functions of the C library, for MCJIT's symbol resolution (they are normally in
    # the process already, through Python's math module; bind them explicitly when not)
    libm = None
    for name in _C_LIBRARY:
        if llvm.address_of_symbol(name) is None:
            if libm is None:
                libm = ctypes.CDLL(ctypes.util.find_library("m") or "libm.so.6")
            llvm.add_symbol(name, ctypes.cast(getattr(libm, name), ctypes.c_void_p).value)
    _ready = True


_HOST: list[tuple[str, str]] = []


def _host() -> tuple[str, str]:
    """The host CPU's name and features (asked once: 2.5 ms each time)."""
    if not _HOST:
        _HOST.append((llvm.get_host_cpu_name(), llvm.get_host_cpu_features().flatten()))
    return _HOST[0]


def _target_machine(opt: int = CODEGEN_OPT) -> llvm.TargetMachine:
    """A target machine for the host CPU (each execution engine owns its own)."""
    target = llvm.Target.from_default_triple()
    cpu, features = _host()
    return target.create_target_machine(cpu=cpu, features=features, opt=opt,
                                        codemodel="jitdefault")


# the on-disk cache of machine code: at most this many objects are kept (the oldest go first)
DISK_CACHE_ENTRIES = 512


def _disk_key(ir_text: str, optimize: bool, codegen_opt: int) -> str:
    """What the machine code depends on: the IR, the pipeline, the code generator and the CPU."""
    cpu = " ".join(_host())
    head = f"eleves-native 1\n{llvmlite.__version__}\n{cpu}\n{codegen_opt} {optimize:d}\n"
    return hashlib.sha256((head + ir_text).encode()).hexdigest()


def _disk_dir() -> Path | None:
    """codegen's cache directory (``ELEVES_CACHE``, else ~/.cache/eleves-cir), or None if it
    cannot be made: then nothing is cached on disk."""
    from .pysource import cache_dir
    try:
        d = cache_dir() / "native"
        d.mkdir(parents=True, exist_ok=True)
        return d
    except OSError:
        return None


def _disk_read(path: Path) -> bytes | None:
    """The object stored at path, if its checksum holds (a damaged file is ignored)."""
    try:
        data = path.read_bytes()
    except OSError:
        return None
    digest, obj = data[:32], data[32:]
    return obj if len(data) > 32 and hashlib.sha256(obj).digest() == digest else None


def _disk_write(path: Path, obj: bytes) -> None:
    """Store obj atomically (a temporary file, then a rename), then trim the cache."""
    try:
        tmp = path.with_suffix(f".{os.getpid()}.{threading.get_ident()}.tmp")
        tmp.write_bytes(hashlib.sha256(obj).digest() + obj)
        os.replace(tmp, path)
        kept = sorted(path.parent.glob("*.o"), key=lambda p: p.stat().st_mtime)
        for old in kept[:max(0, len(kept) - DISK_CACHE_ENTRIES)]:
            old.unlink(missing_ok=True)
    except OSError:
        pass  # a read-only or full cache costs a compile next time, nothing else


class _Module:
    """One compiled module: the execution engine (which owns the code) and function addresses.

    The machine code is kept on disk by the digest of the IR and of what else it depends on
    (the pipeline, llvmlite's version, the host CPU): a second process that builds the same net
    parses the IR and loads the object, skipping the optimisation and the code generation
    (``from_disk``). Objects carry a checksum; a damaged one is compiled again."""

    def __init__(self, ir_text: str, names: Sequence[str], optimize: bool = True,
                 codegen_opt: int = CODEGEN_OPT):
        tm = _target_machine(codegen_opt)
        key = _disk_key(ir_text, optimize, codegen_opt)
        folder = _disk_dir()
        path = folder / f"{key}.o" if folder is not None else None
        cached = _objects.get(key)
        if cached is None and path is not None:
            cached = _disk_read(path)
        if cached is not None:
            # machine code made from this very IR (in this process, or kept on disk): the
            # execution engine loads it in place of the module's (the object cache's answer),
            # so a stand-in module will do (parsing and verifying the paper EV's IR again took
            # 10 ms of the 24 of a load)
            mod = llvm.parse_assembly("")
        else:
            mod = llvm.parse_assembly(ir_text)
            mod.verify()
        if optimize and cached is None:
            pto = llvm.create_pipeline_tuning_options(speed_level=2)
            pb = llvm.create_pass_builder(tm, pto)
            pb.getModulePassManager().run(mod, pb)
        self.engine = llvm.create_mcjit_compiler(mod, tm)
        compiled: list[bytes] = []
        self.engine.set_object_cache(notify_func=lambda _m, obj: compiled.append(bytes(obj)),
                                     getbuffer_func=lambda _m: cached)
        self.engine.finalize_object()
        self.from_disk = cached is not None
        stats["compiled" if compiled else "loaded"] += 1
        if compiled and path is not None:
            _disk_write(path, compiled[0])
        _keep_object(key, compiled[0] if compiled else cached)
        self.ir = ir_text
        self.addresses = [self.engine.get_function_address(nm) for nm in names]
        if not all(self.addresses):
            raise CodegenError("the native module lacks a generated function")
        self.n_params = 0
        self.params_address = 0
        head = f"@{PARAMS} = global ["
        at = ir_text.find(head)
        if at >= 0:
            self.n_params = int(ir_text[at + len(head):ir_text.index(" ", at + len(head))])
            self.params_address = self.engine.get_global_value_address(PARAMS)

    def set_params(self, values: Sequence[float]) -> None:
        """Write the module's run-time numbers (its global ``@params``): the first entries of
        ``values``, whose indices are those of a vector shared by several modules."""
        if len(values) < self.n_params:
            raise CodegenError(f"{len(values)} run-time numbers for a vector of {self.n_params}")
        if self.n_params:
            (ctypes.c_double * self.n_params).from_address(self.params_address)[:] = [
                float(v) for v in values[:self.n_params]]


# ---------------------------------------------------------------------------------------------
# the public object


class NativeFunction:
    """A compiled ``out[k] = expr(x, t)`` function: a first-class function for numba (the
    stepping kernel registers this class as a virtual subclass of numba's
    ``WrapperAddressProtocol``, so that numba is imported only by what uses it), and a Python
    callable ``f(x, t, out) -> out`` on float64 arrays.

    It holds the execution engine that owns its machine code, so the address stays valid as long
    as this object lives.
    """

    def __init__(self, name: str, module: _Module, address: int, x_len: int, out_len: int):
        self.name = name
        self._module = module  # keeps the execution engine (and the code) alive
        self.address = address
        self.x_len = x_len      # x must have at least this many entries
        self.out_len = out_len  # out must have at least this many entries
        self._cfunc = _CFUNC(address)

    def __wrapper_address__(self) -> int:
        """Address of the native function (numba's Wrapper Address Protocol)."""
        return self.address

    def signature(self):
        """The numba signature of the native function: :func:`native_signature`."""
        return native_signature()

    @property
    def ir(self) -> str:
        """The LLVM IR text of the module this function was compiled in."""
        return self._module.ir

    def __call__(self, x: np.ndarray, t: float, out: np.ndarray) -> np.ndarray:
        """Evaluate from Python: ``out[k] = expr(x, t)``; returns ``out``."""
        for arr, need, what in ((x, self.x_len, "x"), (out, self.out_len, "out")):
            if (not isinstance(arr, np.ndarray) or arr.dtype != np.float64 or arr.ndim != 1
                    or not arr.flags.c_contiguous or arr.shape[0] < need):
                raise ValueError(f"{self.name}: {what} must be a contiguous 1-d float64 array of "
                                 f"at least {need} entries")
        if not out.flags.writeable:
            raise ValueError(f"{self.name}: out is read-only")
        if np.shares_memory(x, out):
            raise ValueError(f"{self.name}: x and out must not overlap")
        self._cfunc(x.ctypes.data, float(t), out.ctypes.data)
        return out

    def __repr__(self) -> str:
        return f"<NativeFunction {self.name} at {self.address:#x}>"


# ---------------------------------------------------------------------------------------------
# IR generation


class _Printer:
    """The instructions of one part of a function body: each value number once, in the order a
    post-order walk from the stores first needs it.

    An ``if()`` computes both branches and selects (native IEEE arithmetic does not trap, so the
    unused branch's Inf or NaN is harmless): the programs come from ``lower(..., lazy=False)``;
    a lazy one prints too, its regions flattened (the operations of equal value number in
    different regions are one instruction)."""

    def __init__(self, ops: Sequence[L.Op], n_tables: int, used_tables: set[int],
                 decls: set[str]):
        self.ops = ops
        self.n_tables = n_tables
        self.used_tables = used_tables
        self.decls = decls
        self.lines: list[str] = []
        self.named: dict[int, str] = {}  # value number -> its operand (%vN, or a constant)
        self.n = 0
        self.x_len = 0

    def op(self, text: str) -> str:
        """Emit ``%vN = text``; returns %vN."""
        self.n += 1
        name = f"%v{self.n}"
        self.lines.append(f"  {name} = {text}")
        return name

    def value(self, root: int) -> str:
        """The operand holding the value of operation ``root`` (iterative post-order)."""
        ops, named = self.ops, self.named
        stack: list[tuple[int, bool]] = [(root, False)]
        while stack:
            i, ready = stack.pop()
            op = ops[i]
            if op.vn in named:
                continue
            if not ready:
                stack.append((i, True))
                stack.extend((a, False) for a in reversed(op.args) if ops[a].vn not in named)
                continue
            named[op.vn] = self.emit(op)
        return named[ops[root].vn]

    def emit(self, op: L.Op) -> str:
        code = op.code
        if code == L.CONST:
            return _hex(op.value)  # type: ignore[arg-type]
        if code == L.TIME:
            return "%t"
        if code == L.PARAM:
            k = int(op.value)  # type: ignore[arg-type]
            p = self.op(f"getelementptr inbounds double, ptr @{PARAMS}, i64 {k}")
            # invariant: no store or call of the function changes it, so that the code
            # generator may load it where it is used, as it does a constant, rather than keep it
            # in a register across the calls (sincos, pow) or spill it: f_jac of the paper EV
            # took 363 ns a call against 252 ns with the numbers written in as constants
            return self.op(f"load double, ptr {p}, align 8, !invariant.load !0")
        if code == L.LOAD:
            j = int(op.value)  # type: ignore[arg-type]
            p = self.op(f"getelementptr inbounds double, ptr %x, i64 {j}")
            self.x_len = max(self.x_len, j + 1)
            return self.op(f"load double, ptr {p}, align 8")
        f = E.TABLE[code]
        if not f.llvm:
            raise CodegenError(f"no code for {code}()")
        a = [self.named[self.ops[j].vn] for j in op.args]
        k = op.value
        if f.table:
            k = int(k)  # type: ignore[arg-type]
            if not 0 <= k < self.n_tables:
                raise CodegenError(f"{code}(): table index {k} out of range")
            self.used_tables.add(k)
        self.decls.update(f.llvm_decls)
        results: dict[str, str] = {}
        name = ""
        for m, instr in enumerate(f.llvm):
            name = self.op(instr.format(*a, k=k, **results))
            results[f"r{m}"] = name
        return name


# a function whose body would pass this many IR lines is cut into parts, each a function of its
# own: LLVM's code generator is superlinear in the size of a basic block (the step residual of a
# 256-cell battery chain, 17,000 lines: 1.9 s in one block, 1.0 s in parts of 2,000 lines); the
# paper EV's functions (700 to 1,400 lines) stay whole, with their common sub-expressions shared
PART_LINES = 2000


def _function_ir(index: int, prog: L.Program, n_tables: int, used_tables: set[int],
                 decls: set[str]) -> tuple[str, int, int]:
    """IR of ``fn<index>``; returns (text, entries of x read, entries of out written).

    The stores are emitted in order; a body that grows past PART_LINES is closed as a part
    (``fn<index>.p<j>``, its own common sub-expressions, its stores at its end) and the next
    stores go to a new one, which computes again what it needs; ``fn<index>`` then calls the
    parts in order, so that the last store to an entry still wins."""
    head = ["entry:", "  %x = inttoptr i64 %xa to ptr", "  %o = inttoptr i64 %oa to ptr"]
    parts: list[list[str]] = []
    x_len = 0
    em: _Printer | None = None
    stores: list[tuple[int, str]] = []

    def close() -> None:
        nonlocal em, stores, x_len
        if em is None:
            return
        # all values first, then the stores in order (the last assignment to an entry wins)
        for k, v in stores:
            p = em.op(f"getelementptr inbounds double, ptr %o, i64 {k}")
            em.lines.append(f"  store double {v}, ptr {p}, align 8")
        parts.append(em.lines)
        x_len = max(x_len, em.x_len)
        em, stores = None, []

    for k, root in prog.stores:
        if em is None:
            em = _Printer(prog.ops, n_tables, used_tables, decls)
        stores.append((k, em.value(root)))
        if len(em.lines) > PART_LINES:
            close()
    close()
    out_len = prog.out_len
    sig = "(i64 %xa, double %t, i64 %oa) nounwind"
    if len(parts) <= 1:
        body = parts[0] if parts else []
        return "\n".join([f"define void @fn{index}{sig} {{", *head, *body, "  ret void", "}"]), x_len, out_len
    texts = [f"define internal void @fn{index}.p{j}{sig} noinline {{\n" + "\n".join(head + lines)
             + "\n  ret void\n}" for j, lines in enumerate(parts)]
    calls = [f"  call void @fn{index}.p{j}(i64 %xa, double %t, i64 %oa)" for j in range(len(parts))]
    texts.append("\n".join([f"define void @fn{index}{sig} {{", "entry:", *calls, "  ret void", "}"]))
    return "\n\n".join(texts), x_len, out_len


def _table_ir(k: int, xs: Sequence[float], ys: Sequence[float]) -> str:
    """Globals tx<k>, ty<k> and the helpers interp<k> (numpy.interp) and slope<k> (codegen's
    ``_slope``) for one table; x values increasing (the compiler checks they are)."""
    n = len(xs)
    if n != len(ys):
        raise CodegenError(f"table {k}: {n} x values but {len(ys)} y values")
    if n == 0:
        raise CodegenError(f"table {k} is empty")
    arr = f"[{n} x double]"

    def data(vals: Sequence[float]) -> str:
        return ", ".join(f"double {_const(v)}" for v in vals)

    def at(name: str, tab: str, j: str) -> list[str]:
        return [f"  %{name}.p = getelementptr inbounds double, ptr @{tab}{k}, i64 {j}",
                f"  %{name} = load double, ptr %{name}.p, align 8"]

    def bisect(label: str, done: str) -> list[str]:
        """Loop: lo = the largest j with xs[j] <= x (xs[0] <= x < xs[n-1]), hi = lo + 1; the
        comparisons are codegen's (a NaN x ends at lo = 0)."""
        return [
            f"  br label %{label}",
            f"{label}:",
            f"  %lo = phi i64 [0, %{label}.pre], [%lo.next, %{label}.body]",
            f"  %hi = phi i64 [{n - 1}, %{label}.pre], [%hi.next, %{label}.body]",
            "  %gap = sub i64 %hi, %lo",
            "  %more = icmp sgt i64 %gap, 1",
            f"  br i1 %more, label %{label}.body, label %{done}",
            f"{label}.body:",
            "  %sum = add i64 %lo, %hi",
            "  %mid = lshr i64 %sum, 1",
            *at("xm", "tx", "%mid"),
            "  %le = fcmp ole double %xm, %x",
            "  %lo.next = select i1 %le, i64 %mid, i64 %lo",
            "  %hi.next = select i1 %le, i64 %hi, i64 %mid",
            f"  br label %{label}",
        ]

    out = [f"@tx{k} = internal unnamed_addr constant {arr} [{data(xs)}], align 8",
           f"@ty{k} = internal unnamed_addr constant {arr} [{data(ys)}], align 8"]
    if n == 1:
        out.append(f"define internal double @interp{k}(double %x) nounwind {{\nentry:\n"
                   f"{chr(10).join(at('y0', 'ty', '0'))}\n  ret double %y0\n}}")
        out.append(f"define internal double @slope{k}(double %x) nounwind {{\nentry:\n"
                   f"  ret double {ZERO}\n}}")
        return "\n".join(out)
    interp = [
        f"define internal double @interp{k}(double %x) nounwind {{",
        "entry:",
        "  %isnan = fcmp uno double %x, %x",
        "  br i1 %isnan, label %nan, label %notnan",
        "nan:",
        "  ret double %x",
        "notnan:",
        *at("xlast", "tx", str(n - 1)),
        "  %right = fcmp oge double %x, %xlast",
        "  br i1 %right, label %ret.right, label %notright",
        "ret.right:",
        *at("ylast", "ty", str(n - 1)),
        "  ret double %ylast",
        "notright:",
        *at("xfirst", "tx", "0"),
        "  %left = fcmp olt double %x, %xfirst",
        "  br i1 %left, label %ret.left, label %search.pre",
        "ret.left:",
        *at("yfirst", "ty", "0"),
        "  ret double %yfirst",
        "search.pre:",
        *bisect("search", "found"),
        "found:",
        *at("xj", "tx", "%lo"),
        *at("yj", "ty", "%lo"),
        "  %knot = fcmp oeq double %xj, %x",
        "  br i1 %knot, label %ret.knot, label %between",
        "ret.knot:",
        "  ret double %yj",
        "between:",
        "  %j1 = add i64 %lo, 1",
        *at("xj1", "tx", "%j1"),
        *at("yj1", "ty", "%j1"),
        "  %dy = fsub double %yj1, %yj",
        "  %dx = fsub double %xj1, %xj",
        "  %s = fdiv double %dy, %dx",
        "  %u = fsub double %x, %xj",
        "  %su = fmul double %s, %u",
        "  %r = fadd double %su, %yj",
        # numpy: if NaN in one direction, try the other; then the flat segment's value
        "  %rnan = fcmp uno double %r, %r",
        "  br i1 %rnan, label %other, label %ret.r",
        "ret.r:",
        "  ret double %r",
        "other:",
        "  %u1 = fsub double %x, %xj1",
        "  %su1 = fmul double %s, %u1",
        "  %r1 = fadd double %su1, %yj1",
        "  %r1nan = fcmp uno double %r1, %r1",
        "  %flat = fcmp oeq double %yj, %yj1",
        "  %useyj = and i1 %r1nan, %flat",
        "  %r2 = select i1 %useyj, double %yj, double %r1",
        "  ret double %r2",
        "}",
    ]
    slope = [
        f"define internal double @slope{k}(double %x) nounwind {{",
        "entry:",
        *at("xfirst", "tx", "0"),
        *at("xlast", "tx", str(n - 1)),
        "  %out1 = fcmp ole double %x, %xfirst",
        "  %out2 = fcmp oge double %x, %xlast",
        "  %outside = or i1 %out1, %out2",
        "  br i1 %outside, label %zero, label %search.pre",
        "zero:",
        f"  ret double {ZERO}",
        "search.pre:",
        *bisect("search", "found"),
        "found:",
        *at("xl", "tx", "%lo"),
        *at("yl", "ty", "%lo"),
        *at("xh", "tx", "%hi"),
        *at("yh", "ty", "%hi"),
        "  %dy = fsub double %yh, %yl",
        "  %dx = fsub double %xh, %xl",
        "  %s = fdiv double %dy, %dx",
        "  ret double %s",
        "}",
    ]
    return "\n".join(out + interp + slope)


def native_ir(functions: Sequence[tuple[str, Sequence[tuple[int, E.Expr]]]],
              places: Mapping[str, int],
              tables: Sequence[tuple[Sequence[float], Sequence[float]]],
              table_index: Mapping[str, int],
              params: Callable[[E.Num], int] | None = None,
              n_params: int = 0) -> tuple[str, list[tuple[int, int]]]:
    """The LLVM IR text of :func:`compile_native`'s module, with (x length, out length) needed
    by each function.  ``params``: the index of a run-time number in the parameter vector (a
    number with a ``tree``, see :func:`eleves_cir.codegen.lowering.lower`); the module then holds
    the vector as the global array ``@params`` of ``n_params`` entries (at least what the
    functions read)."""
    decls: set[str] = set()
    used: set[int] = set()
    bodies: list[str] = []
    sizes: list[tuple[int, int]] = []
    p_len = 0
    for i, (_, assignments) in enumerate(functions):
        # both branches of an if() are computed (no FP op traps), so no regions
        prog = L.lower(assignments, places, table_index, lazy=False, params=params)
        p_len = max(p_len, prog.p_len)
        text, x_len, out_len = _function_ir(i, prog, len(tables), used, decls)
        bodies.append(text)
        sizes.append((x_len, out_len))
    parts = sorted(decls)
    n_params = max(n_params, p_len) if params is not None else 0
    if n_params:
        parts.append(f"@{PARAMS} = global [{n_params} x double] zeroinitializer, align 8")
    parts += [_table_ir(k, tables[k][0], tables[k][1]) for k in sorted(used)]
    parts += bodies
    if n_params:
        parts.append("!0 = !{}")
    return "\n\n".join(parts) + "\n", sizes


def _module_for(ir_text: str, names: Sequence[str], optimize: bool = True,
                codegen_opt: int = CODEGEN_OPT, private: bool = False) -> _Module:
    """The compiled module of this IR text: from the cache, or compiled now (once per process);
    ``optimize``: run LLVM's O2 pipeline on the IR before code generation; ``codegen_opt``: the
    code generator's level (0: fast instruction selection and register allocation).
    ``private``: a module of its own (its run-time numbers are its own), loaded from the machine
    code compiled before when there is some."""
    digest = hashlib.sha256(f"{optimize:d} {codegen_opt}\n{ir_text}".encode()).hexdigest()
    with _lock:
        _init()
        if private:
            return _Module(ir_text, names, optimize, codegen_opt)
        module = _cache.get(digest)
        if module is None:
            module = _Module(ir_text, names, optimize, codegen_opt)
            _cache[digest] = module
    return module


@dataclass(frozen=True)
class NativeCode:
    """The generated functions of :func:`native_code` as IR, one module per group (``groups``:
    (IR text, function names, (x length, out length) of each, the O2 pipeline or not, the code
    generator's level)); ``n_params``: the length of their vector of run-time numbers.  The
    machine code is made once per process (and kept on disk); :meth:`functions` gives callable
    functions for given values of the run-time numbers."""

    groups: tuple[tuple[str, tuple[str, ...], tuple[tuple[int, int], ...], bool, int], ...]
    n_params: int = 0

    def functions(self, values: Sequence[float] = ()) -> dict[str, NativeFunction]:
        """name -> NativeFunction; with run-time numbers, in modules of their own that hold
        ``values`` (about 6 ms a module once its machine code is made)."""
        out: dict[str, NativeFunction] = {}
        for ir_text, names, sizes, optimize, level in self.groups:
            private = f"@{PARAMS} = global" in ir_text
            module = _module_for(ir_text, [f"fn{i}" for i in range(len(names))], optimize, level,
                                 private)
            if private:
                module.set_params(values)
            for i, name in enumerate(names):
                out[name] = NativeFunction(name, module, module.addresses[i], *sizes[i])
        return out


def native_code(functions: Sequence[tuple[str, Sequence[tuple[int, E.Expr]]]],
                places: Mapping[str, int],
                tables: Sequence[tuple[Sequence[float], Sequence[float]]],
                table_index: Mapping[str, int],
                cold: Collection[str] = (),
                params: Callable[[E.Num], int] | None = None,
                n_params: int = 0) -> NativeCode:
    """The IR of :func:`compile_native`'s modules, not compiled yet (see there); ``params``: the
    index of a run-time number in the parameter vector (``n_params`` entries), which each module
    then holds (:func:`native_ir`)."""
    names = [name for name, _ in functions]
    if len(set(names)) != len(names):
        raise CodegenError("two generated functions with the same name")
    groups = []
    for group, optimize, level in (([f for f in functions if f[0] not in cold], True, CODEGEN_OPT),
                                   ([f for f in functions if f[0] in cold], False, 0)):
        if not group:
            continue
        ir_text, sizes = native_ir(group, places, tables, table_index, params, n_params)
        groups.append((ir_text, tuple(name for name, _ in group), tuple(sizes), optimize, level))
    n = 0
    for ir_text, *_ in groups:
        head = f"@{PARAMS} = global ["
        at = ir_text.find(head)
        if at >= 0:
            n = max(n, int(ir_text[at + len(head):ir_text.index(" ", at + len(head))]))
    return NativeCode(tuple(groups), n)


def compile_native(functions: Sequence[tuple[str, Sequence[tuple[int, E.Expr]]]],
                   places: Mapping[str, int],
                   tables: Sequence[tuple[Sequence[float], Sequence[float]]],
                   table_index: Mapping[str, int],
                   cold: Collection[str] = (),
                   params: Callable[[E.Num], int] | None = None,
                   values: Sequence[float] = ()) -> dict[str, NativeFunction]:
    """Compile ``[(name, [(k, expr), ...]), ...]`` to native functions ``out[k] = expr(x, t)``.

    ``places`` maps a place name to its index in x (``time`` is t; any other name is a
    :class:`~eleves_cir.codegen.pysource.CodegenError`), ``tables`` holds the net's tables as (xs, ys)
    and ``table_index`` maps a table name to its position there.  The functions go into one
    module, compiled once per process for a given IR text (and kept on disk), with LLVM's O2
    pipeline; the functions named in ``cold`` (evaluated rarely: the outputs and the full state
    at the recorded samples) go into a second module compiled without the pipeline and with
    fast code generation: the full state of a 256-cell battery chain compiles in 0.1 s instead
    of 2.5 s. Without fast-math flags the levels compute the same numbers, bit for bit.
    ``params``: the index of a number that depends on parameters (one with a ``tree``) in the
    vector of run-time numbers, whose ``values`` the modules then hold (their own modules, so
    that other values make other functions from the same machine code).
    Returns name -> NativeFunction.
    """
    code = native_code(functions, places, tables, table_index, cold, params, len(values))
    out = code.functions(values)
    return {name: out[name] for name, _ in functions}


# ---------------------------------------------------------------------------------------------
# sparse LU for a fixed row order
#
# The kernel factorises each Jacobian into a pattern fixed per slot (kernel._symbolic, then
# kernel._refactor row by row) and solves with kernel._solve_slot; both loop over index arrays.
# For one pattern the same arithmetic unrolls into code without loops or index arrays: the work
# row w lives in SSA registers, and the only branches are the kernel's skip of a zero multiplier.
# The operations are the kernel's, one for one and in its order, with no fast-math flag (LLVM
# neither reassociates nor contracts to FMA), so the results are bit-identical.
# Measured (n = 35, 240 terms, 274 LU non-zeros, 800 flops): factor 0.38 µs against 2.0 µs for
# _refactor, solve 0.16 µs against 0.45 µs; compiling takes 0.2 s for 1,500 flops, 2.7 s for
# 18,000 (mostly instruction selection and register allocation).

_Ints = Sequence[int] | np.ndarray
# the terms of one row of A: (column, kind, value), see compile_lu
_Row = Sequence[tuple[int, int, float]]

# +Inf, for the finiteness test of a pivot
_INF = "0x7FF0000000000000"


def _lu_rows(n: int, Lptr: _Ints, Uptr: _Ints,
             LUc: _Ints) -> tuple[list[list[int]], list[list[int]], list[int]]:
    """Per row of the pattern its L columns and its U columns, and Lptr; checked to be the
    row-compressed layout of kernel._symbolic (ascending columns, L left of the diagonal, U right)
    and closed under elimination (row k's U columns land in the pattern of any row that has an L
    entry in column k, as the symbolic factorisation ensures)."""
    lp = [int(v) for v in np.asarray(Lptr).ravel()]
    up = [int(v) for v in np.asarray(Uptr).ravel()]
    cols = [int(v) for v in np.asarray(LUc).ravel()]
    if n < 0 or len(lp) < n + 1 or len(up) < n:
        raise CodegenError(f"LU pattern: Lptr needs {n + 1} entries and Uptr {n}")
    if lp[0] != 0 or len(cols) < lp[n]:
        raise CodegenError("LU pattern: Lptr must start at 0 and end within LUc")
    L: list[list[int]] = []
    U: list[list[int]] = []
    for i in range(n):
        if not lp[i] <= up[i] <= lp[i + 1]:
            raise CodegenError(f"LU pattern: row {i}'s pointers are out of order")
        lc, uc = cols[lp[i]:up[i]], cols[up[i]:lp[i + 1]]
        if (any(a >= b for a, b in zip(lc, lc[1:])) or any(a >= b for a, b in zip(uc, uc[1:]))
                or (lc and (lc[0] < 0 or lc[-1] >= i)) or (uc and (uc[0] <= i or uc[-1] >= n))):
            raise CodegenError(f"LU pattern: row {i}'s columns are not L ascending < {i} < "
                               f"U ascending")
        L.append(lc)
        U.append(uc)
    for i in range(n):
        here = {i, *L[i], *U[i]}
        for k in L[i]:
            if not here.issuperset(U[k]):
                raise CodegenError(f"LU pattern: the fill of row {i} from row {k} is missing")
    return L, U, lp[:n + 1]


def lu_flops(Lptr: _Ints, Uptr: _Ints, LUc: _Ints) -> int:
    """Multiply-adds of the numeric factorisation of this pattern (to decide whether to generate
    it): one per L entry (i, k), its multiplier ``w[k] * dinv[k]``, plus one per update
    ``w[c] -= l(i, k) * u(k, c)``, i.e. the sum over the L entries (i, k) of 1 + (U entries of
    row k).  A dense n×n pattern has n(n-1)/2 + Σ_k (n-1-k)² = (n³ - n)/3.

    ``Lptr``, ``Uptr``, ``LUc``: one slot's pattern as kernel._symbolic writes it (n = len(Lptr)
    - 1).  Divisions, comparisons and the solve are not counted."""
    lp = np.asarray(Lptr, dtype=np.int64).ravel()
    up = np.asarray(Uptr, dtype=np.int64).ravel()
    cols = np.asarray(LUc, dtype=np.int64).ravel()
    n = lp.shape[0] - 1
    u_len = lp[1:n + 1] - up[:n]  # U entries per row
    total = 0
    for i in range(n):
        k = cols[lp[i]:up[i]]
        total += k.shape[0] + int(u_len[k].sum())
    return total


class _Lines:
    """A straight-line function body: ``op`` emits ``%vN = text`` and returns %vN."""

    def __init__(self):
        self.lines: list[str] = []
        self.n = 0

    def op(self, text: str) -> str:
        self.n += 1
        self.lines.append(f"  %v{self.n} = {text}")
        return f"%v{self.n}"

    def load(self, base: str, j: int) -> str:
        p = self.op(f"getelementptr inbounds double, ptr {base}, i64 {j}")
        return self.op(f"load double, ptr {p}, align 8")

    def store(self, base: str, j: int, v: str) -> None:
        p = self.op(f"getelementptr inbounds double, ptr {base}, i64 {j}")
        self.lines.append(f"  store double {v}, ptr {p}, align 8")

    def fabs(self, v: str) -> str:
        return self.op(f"call double @llvm.fabs.f64(double {v})")

    def function(self, name: str, args: str) -> str:
        head = [f"define void @{name}({args}) nounwind {{", "entry:",
                "  %x = inttoptr i64 %xa to ptr", "  %o = inttoptr i64 %oa to ptr"]
        return "\n".join(head + self.lines + ["  ret void", "}"])


def _factor_ir(n: int, rows: Sequence[_Row], L: list[list[int]], U: list[list[int]],
               lp: list[int], small: float, n_values: int = 0) -> tuple[str, int]:
    """IR of ``lufactor(jbuf, alpha, out)``: kernel._refactor unrolled; returns (text, entries
    of jbuf read).

    Each value is stored to out as soon as it is final; a U value is read back from out by the
    later rows that need it (as the kernel reads LUv) rather than held in a register across the
    function: the same numbers, and half the compile time of the register allocator's own
    spilling (it is the costly part of code generation here)."""
    nnz = lp[n]
    em = _Lines()
    jload: dict[int, str] = {}
    small_c = _const(small)
    dinv: list[str] = [ONE] * n
    colmax: list[str] = [ZERO] * n  # a constant until a row has an entry in the column
    good: list[str] = []            # i1 conditions whose conjunction is the ok flag
    block = "entry"                 # the current basic block (for the phis of a skip)
    for i in range(n):
        # assembly: the kernel's `w[c] += term` into a zeroed row, term by term in the given
        # order; a column without a term stays the constant +0.0
        w: dict[int, str] = {}
        for term in rows[i]:
            col, kind, value = term
            col = int(col)
            if col != i and col not in L[i] and col not in U[i]:
                raise CodegenError(f"LU: entry ({i}, {col}) is outside the pattern")
            if kind == 0:
                t = _const(value)
            elif kind == 1:
                t = em.op(f"fmul double %alpha, {_const(value)}")
            elif kind in (3, 4):
                j = int(value)
                if j != value or not 0 <= j < n_values:
                    raise CodegenError(f"LU: run-time number {value!r} out of range")
                p = em.op(f"getelementptr inbounds double, ptr @{PARAMS}, i64 {j}")
                t = em.op(f"load double, ptr {p}, align 8, !invariant.load !0")
                if kind == 4:
                    t = em.op(f"fmul double %alpha, {t}")
            elif kind == 2:
                j = int(value)
                if j != value or j < 0:
                    raise CodegenError(f"LU: jbuf index {value!r} is not a non-negative integer")
                if j not in jload:
                    jload[j] = em.load("%x", j)
                t = jload[j]
            else:
                raise CodegenError(f"LU: unknown term kind {kind!r}")
            w[col] = em.op(f"fadd double {w.get(col, ZERO)}, {t}")
        # column maxima of the assembled row (`if a > colmax: colmax = a`: a NaN is not taken);
        # a column without a term is +0.0 here and cannot raise its maximum
        for c in (i, *L[i], *U[i]):
            if c in w:
                a = em.fabs(w[c])
                gt = em.op(f"fcmp ogt double {a}, {colmax[c]}")
                colmax[c] = em.op(f"select i1 {gt}, double {a}, double {colmax[c]}")
        # elimination by the rows k of the L columns, ascending
        for p, k in enumerate(L[i], start=lp[i]):
            lv = em.op(f"fmul double {w.get(k, ZERO)}, {dinv[k]}")
            em.store("%o", p, lv)
            if not U[k]:
                continue
            # the kernel skips row k when lv == 0.0 (!=, so not for a NaN), and so does this
            # branch: an update by lv = ±0 leaves w as it is (w is never -0.0: sums from +0.0
            # round to +0.0) except through 0 * Inf = NaN, and an overflowed u(k, c) is an Inf
            # from finite input.  A select per update instead costs 1.6x the run time.
            nz = em.op(f"fcmp une double {lv}, {ZERO}")
            em.lines += [f"  br i1 {nz}, label %u{p}, label %s{p}", f"u{p}:"]
            new = []
            for p2, c in enumerate(U[k], start=lp[k + 1] - len(U[k])):
                m = em.op(f"fmul double {lv}, {em.load('%o', p2)}")
                new.append(em.op(f"fsub double {w.get(c, ZERO)}, {m}"))
            em.lines += [f"  br label %s{p}", f"s{p}:"]
            for c, v in zip(U[k], new):
                w[c] = em.op(f"phi double [{v}, %u{p}], [{w.get(c, ZERO)}, %{block}]")
            block = f"s{p}"
        for p, c in enumerate(U[i], start=lp[i + 1] - len(U[i])):
            em.store("%o", p, w.get(c, ZERO))
        # pivot: zero or not finite -> not ok, and 1.0 in its place
        d = w.get(i, ZERO)
        nonzero = em.op(f"fcmp one double {d}, {ZERO}")
        finite = em.op(f"fcmp olt double {em.fabs(d)}, {_INF}")
        g = em.op(f"and i1 {nonzero}, {finite}")
        good.append(g)
        d1 = em.op(f"select i1 {g}, double {d}, double {ONE}")
        dinv[i] = em.op(f"fdiv double {ONE}, {d1}")
        em.store("%o", nnz + i, dinv[i])
    # the kernel's final check, (small * colmax) * |dinv| < 1 (a NaN fails it)
    for i in range(n):
        sc = em.op(f"fmul double {small_c}, {colmax[i]}")
        r = em.op(f"fmul double {sc}, {em.fabs(dinv[i])}")
        good.append(em.op(f"fcmp ogt double {ONE}, {r}"))
    ok = "true"
    for g in good:
        ok = em.op(f"and i1 {ok}, {g}")
    em.store("%o", nnz + n, em.op(f"select i1 {ok}, double {ONE}, double {ZERO}"))
    return em.function("lufactor", "i64 %xa, double %alpha, i64 %oa"), max(jload, default=-1) + 1


def _solve_ir(n: int, perm: list[int], L: list[list[int]], U: list[list[int]],
              lp: list[int]) -> str:
    """IR of ``lusolve(b, t, lu)``: kernel._solve_slot unrolled, in place on b (all of b is
    loaded before the first store)."""
    nnz = lp[n]
    em = _Lines()
    b = [em.load("%x", j) for j in range(n)]
    tmp = [b[perm[i]] for i in range(n)]
    for i in range(n):
        s = tmp[i]
        for q, c in enumerate(L[i], start=lp[i]):
            m = em.op(f"fmul double {em.load('%o', q)}, {tmp[c]}")
            s = em.op(f"fsub double {s}, {m}")
        tmp[i] = s
    for i in range(n - 1, -1, -1):
        s = tmp[i]
        for q, c in enumerate(U[i], start=lp[i + 1] - len(U[i])):
            m = em.op(f"fmul double {em.load('%o', q)}, {tmp[c]}")
            s = em.op(f"fsub double {s}, {m}")
        tmp[i] = em.op(f"fmul double {s}, {em.load('%o', nnz + i)}")
    for i in range(n):
        em.store("%x", i, tmp[i])
    return em.function("lusolve", "i64 %xa, double %t, i64 %oa")


def lu_ir(n: int, perm: _Ints, rows: Sequence[_Row], Lptr: _Ints, Uptr: _Ints, LUc: _Ints,
          small: float = 1e-9, n_values: int = 0) -> tuple[str, int, int]:
    """The LLVM IR text of :func:`compile_lu`'s module, with the entries of jbuf f_factor reads
    and the pattern's non-zeros; ``n_values``: the length of its vector of run-time numbers."""
    pr = [int(v) for v in np.asarray(perm).ravel()]
    if sorted(pr) != list(range(n)):
        raise CodegenError(f"LU: perm is not a permutation of range({n})")
    if len(rows) != n:
        raise CodegenError(f"LU: {len(rows)} rows for n = {n}")
    L, U, lp = _lu_rows(n, Lptr, Uptr, LUc)
    factor, x_len = _factor_ir(n, rows, L, U, lp, small, n_values)
    parts = ["declare double @llvm.fabs.f64(double)"]
    if n_values:
        parts.append(f"@{PARAMS} = global [{n_values} x double] zeroinitializer, align 8")
    text = "\n\n".join(parts + [factor, _solve_ir(n, pr, L, U, lp)]
                        + (["!0 = !{}"] if n_values else [])) + "\n"
    return text, x_len, lp[n]


def compile_lu(n: int, perm: _Ints, rows: Sequence[_Row], Lptr: _Ints, Uptr: _Ints, LUc: _Ints,
               small: float = 1e-9,
               values: Sequence[float] = ()) -> tuple[NativeFunction, NativeFunction]:
    """(f_factor, f_solve) for the matrix A = P·J in row order perm, of pattern (Lptr, Uptr, LUc).

    ``perm[i]`` is the row of J that is row i of A; ``rows[i]`` lists the terms of row i of A as
    ``(col, kind, value)``: kind 0 the constant value, kind 1 ``alpha * value``, kind 2
    ``jbuf[int(value)]``, kind 3 ``values[int(value)]`` and kind 4 ``alpha * values[int(value)]``
    (run-time numbers: the module holds ``values``, so that the same code serves other values
    of the net's parameters); A(i, col) is the sum of its column's terms in the order given, from
    +0.0 (the kernel's ``_scatter_row``: G, then D, then the Jacobian entries).  ``Lptr``,
    ``Uptr``, ``LUc`` are one slot's pattern from kernel._symbolic (nnz = Lptr[n] positions); an
    entry of A outside it and off the diagonal is a CodegenError.

    ``f_factor(jbuf, alpha, out)`` does kernel._refactor's arithmetic (``small`` is its pivot
    threshold), bit for bit: ``out[p]`` (p < nnz) is the L or U value at pattern position p,
    ``out[nnz + i]`` is dinv[i] = 1 / U(i, i) (1 / 1.0 for a zero or non-finite pivot), and
    ``out[nnz + n]`` is 1.0 where _refactor returns True (every pivot non-zero and finite, and
    ``small * colmax[i] * |dinv[i]| < 1`` for every column i, colmax[i] the largest |A(r, i)|
    over the pattern), else 0.0; x_len = 1 + the largest jbuf index, out_len = nnz + n + 1.

    ``f_solve(b, t, lu)`` solves J·x = b (A·x = P·b) in place on b (x_len = n) with f_factor's
    output (out_len = nnz + n: the ok flag is not read), as kernel._solve_slot does; t is
    unused, and called from Python it returns lu (the NativeFunction convention).

    Both live in one module, compiled once per process for given pattern, terms and small.
    """
    ir_text, x_len, nnz = lu_ir(n, perm, rows, Lptr, Uptr, LUc, small, len(values))
    # no IR pipeline: the code is already what it should be (each operation the kernel's, once),
    # GVN would put the U values back into registers, and the pipeline costs a third of the
    # compile time; instruction selection still folds the constant operations (exactly)
    module = _module_for(ir_text, ["lufactor", "lusolve"], optimize=False, private=bool(values))
    if values:
        module.set_params(values)
    return (NativeFunction("lu_factor", module, module.addresses[0], x_len, nnz + n + 1),
            NativeFunction("lu_solve", module, module.addresses[1], n, nnz + n))
