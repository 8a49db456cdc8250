"""The kernel's interface by name (eleves_cir/stepping/kernel.py): every status the kernel can
return is a member of KernelStatus, every member but DONE is returned somewhere and decoded by
the solver by its name, and the groups the solver passes have the numba types of the kernel's
signature (a group typed otherwise would find no compiled kernel to call)."""

import ast
import inspect
import textwrap

import numba
import numpy as np
import pytest

from eleves_cir.stepping import kernel as K
from eleves_cir.stepping import solver


def _function(module, qualname: str) -> ast.FunctionDef:
    """The syntax tree of a function of a module, found by its qualified name."""
    tree = ast.parse(inspect.getsource(module))
    node: ast.AST = tree
    for part in qualname.split("."):
        node = next(n for n in ast.iter_child_nodes(node)
                    if isinstance(n, (ast.FunctionDef, ast.ClassDef)) and n.name == part)
    return node


def _member(node: ast.AST) -> str | None:
    """The member named by ``KernelStatus.NAME`` (None for anything else)."""
    if (isinstance(node, ast.Attribute) and isinstance(node.value, ast.Name)
            and node.value.id == "KernelStatus"):
        return node.attr
    return None


def _status_values(fn: ast.FunctionDef) -> list[ast.AST]:
    """What the kernel assigns to ``status`` and the first element of each of its returns."""
    out = []
    for node in ast.walk(fn):
        if isinstance(node, ast.Assign) and any(isinstance(t, ast.Name) and t.id == "status"
                                                for t in node.targets):
            out.append(node.value)
        elif isinstance(node, ast.Return) and node.value is not None:
            assert isinstance(node.value, ast.Tuple), ast.unparse(node)
            out.append(node.value.elts[0])
    return out


def test_every_status_the_kernel_returns_is_a_named_member():
    fn = _function(K, "kernel")
    values = _status_values(fn)
    assert values, "no status found in the kernel"
    produced = set()
    for v in values:
        if isinstance(v, ast.Name) and v.id == "status":
            continue  # the variable itself, returned at the end
        name = _member(v)
        assert name is not None, f"a status that is not a KernelStatus member: {ast.unparse(v)}"
        assert name in K.KernelStatus.__members__, name
        produced.add(name)
    # and each member is a status some path returns (no dead codes in the enum)
    assert produced == set(K.KernelStatus.__members__), produced


def test_the_status_codes_are_the_documented_numbers():
    # the values are what numba returns as integers; the solver converts them back
    assert [int(m) for m in K.KernelStatus] == list(range(len(K.KernelStatus)))
    for m in K.KernelStatus:
        assert K.KernelStatus(int(m)) is m
    with pytest.raises(ValueError):
        K.KernelStatus(len(K.KernelStatus))


def test_the_solver_decodes_every_failure_by_name():
    fn = _function(solver, "_CompiledRun._kernel_error")
    named = {_member(n) for n in ast.walk(fn)} - {None}
    assert named == set(K.KernelStatus.__members__) - {"DONE"}, named
    # no status compared with a bare number anywhere in the solver's compiled run
    run = _function(solver, "_CompiledRun")
    for node in ast.walk(run):
        if isinstance(node, ast.Compare) and isinstance(node.left, ast.Name) and node.left.id == "status":
            for c in node.comparators:
                parts = c.elts if isinstance(c, ast.Tuple) else [c]
                for p in parts:
                    assert not isinstance(p, ast.Constant), \
                        f"status decoded by number: {textwrap.shorten(ast.unparse(node), 80)}"


def test_the_failure_account_is_read_by_name():
    rec = K.records(2, 3)
    rec.failure[[K.F_TIME, K.F_ROW, K.F_SIZE, K.F_ITERATIONS, K.F_PLACE, K.F_NONFINITE]] = (
        0.25, 4, 1e3, 7, 2, 1.0)
    assert K.failure(rec) == K.Failure(time=0.25, row=4, size=1e3, iterations=7, place=2,
                                       nonfinite=True)
    # a step that failed in sub-steps: how often it was halved, the sub-step's length
    rec.failure[[K.F_HALVINGS, K.F_SUBSTEP]] = (10, 1e-8)
    f = K.failure(rec)
    assert (f.halvings, f.substep) == (10, 1e-8)
    assert len(K.Failure._fields) == K.F_LEN and len(rec.stats) == K.ST_LEN


def test_the_groups_have_the_signatures_types():
    """numba.typeof of each group as the solver builds it is the type in KERNEL_SIGNATURE."""
    from eleves_cir.codegen.llvm import compile_native
    from eleves_cir.language import expr as E
    f = compile_native((("f_a", [(0, E.Sym("x"))]),), {"x": 0}, [], {})["f_a"]
    n, modes = 3, 2
    iv, v, bv = np.zeros(2, np.int64), np.zeros(2), np.zeros(2, np.bool_)
    groups = {
        "MODEL_TYPE": K.Model(f, f, f, f, f),
        "GENERATED_TYPE": K.GeneratedLU(f, f, iv, iv),
        "PATTERN_TYPE": K.Pattern(bv, iv, iv, v, iv, iv, v, iv, iv, iv, iv, iv, bv),
        "EVENTS_TYPE": K.Events(iv, iv, iv, iv),
        "OPTIONS_TYPE": K.Options(rtol=1e-8, atol=1e-8, max_newton=50, max_firings=50,
                                  damp_steps=2, every=1, locate=1, href=1e-5),
        "SPAN_TYPE": K.Span(h=1e-5, tstart=0.0, step0=0, nsteps=10, nsteps_total=10,
                            do_init=True, predict=False),
        "SLOTS_TYPE": K.workspace(n, modes, 2),
        "CARRIED_TYPE": K.carried(np.zeros(n), np.zeros(modes, np.int64)),
        "RECORDS_TYPE": K.records(5, n),
    }
    for name, g in groups.items():
        assert numba.typeof(g) == getattr(K, name), name
    assert list(K.KERNEL_SIGNATURE.args) == [K.MODEL_TYPE, K.GENERATED_TYPE, K.PATTERN_TYPE,
                                             K.EVENTS_TYPE, K.OPTIONS_TYPE, K.SPAN_TYPE,
                                             K.SLOTS_TYPE, K.CARRIED_TYPE, K.RECORDS_TYPE]
