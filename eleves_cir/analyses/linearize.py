"""Linearisation (``elevesc linearize``): the state-space model around the operating point or
the state at a time of a transient,

    δx' = A·δx + B·δu,    δy = C·δx + D·δu,

from the same reduced system and the same Jacobians as the transient.

The descriptor form of the system at the point (x, x') is, with M = G + ∂f/∂x and the places
split into states s, algebraic places a and the held inputs u (below):

    D_s·δx_s' + M_s·δx_s + M_a·δx_a + M_u·δu + D_u·δu' = 0.

Its matrix K = [D_s | M_a] is the consistent initialisation's (index 1: square and regular); the
algebraic places leave through it, ``[δx_s'; δx_a] = -K⁻¹·(M_s·δx_s + M_u·δu)`` (one sparse LU
of K, solved for the columns of M_s and M_u; no inverse is formed).  A singular K is a
structural error naming the relations and the places they leave free.  The outputs are
expressions of the net's places; their derivatives (symbolic, :func:`eleves_cir.language.expr.diff`)
through the eliminated places give C and D.

Inputs:

- an independent source or a signal source (an instance whose relations with a source term
  have no nonlinear part: ``vsource``, ``isource``, ``vstep``, ``signal_const``, ``torque_source``
  ...): its small-signal perturbation, a held place ``@in.NAME`` added to the source of those
  relations (s + c·u, c = ±1: a current source's two relations carry ±I), held at 0 by the
  relation der(@in.NAME) = 0 (:func:`eleves_cir.stepping.numerics.augmented_net`); its column of
  M is ∂F/∂u, exactly;
- a parameter: ∂F/∂p by central differences (step 1e-6·|p|) of the relations and outputs of
  two systems built with p ± step, at the same point; the structure must not change with p.
"""

from __future__ import annotations

import dataclasses
import io
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field

import numpy as np
import scipy.sparse as sp

from ..errors import RunError, UsageError, did_you_mean
from ..language import expr as E
from ..stepping import numerics as N

PARAM_STEP = 1e-6   # relative step of a parameter's central difference


# ---------------------------------------------------------------------------------------------
# inputs and outputs

@dataclass(frozen=True)
class Input:
    """A small-signal input: ``kind`` is ``source`` (an instance, through its held place) or
    ``param`` (a parameter, by central differences)."""

    name: str
    kind: str
    unit: str | None = None
    injection: N.Injection | None = None


def source_rows(net) -> dict[str, list[tuple[str, E.Expr]]]:
    """Per instance, the relations of the instance itself (not of its sub-instances) that carry
    a source term and no nonlinear part: (name, source)."""
    out: dict[str, list[tuple[str, E.Expr]]] = {}
    for t in net.transitions:
        if t.source != E.ZERO and t.nonlinear == E.ZERO and not t.name.endswith(".kcl"):
            inst = t.name.rpartition(".")[0]
            if inst:
                out.setdefault(inst, []).append((t.name, t.source))
    return out


def _same_up_to_sign(a: E.Expr, b: E.Expr, net, pv: Mapping[str, float]) -> float | None:
    """+1 or -1 when a = ±b (compared at a few points of time and with the parameters' values
    ``pv``), else None."""
    tables = {t.name: (t.xs, t.ys) for t in net.tables}
    ok = {1.0: True, -1.0: True}
    for t in (0.0, 0.37, 1.9, 13.0):
        env = dict(pv)
        env[E.TIME] = t
        try:
            va, vb = E.evaluate(a, env, tables), E.evaluate(b, env, tables)
        except (E.ExprError, ArithmeticError, ValueError):
            return None
        for c in (1.0, -1.0):
            if not math.isclose(va, c * vb, rel_tol=1e-12, abs_tol=1e-300):
                ok[c] = False
    if ok[1.0]:
        return 1.0
    if ok[-1.0]:
        return -1.0
    if str(a) == str(b):
        return 1.0
    return None


def resolve_inputs(net, names: Sequence[str]) -> list[Input]:
    """Each name as an input: an instance with source relations, or a parameter.  A UsageError
    names what it is instead (a component that is not a source, an unknown name)."""
    from ..stepping.solver import param_values
    params = {p.name: p for p in net.params}
    instances = {t.name.rpartition(".")[0] for t in net.transitions if not t.name.endswith(".kcl")}
    by_instance = source_rows(net)
    sources = sorted(by_instance)
    pv = None
    out: list[Input] = []
    seen: set[str] = set()
    for nm in names:
        if nm in seen:
            raise UsageError(f"--in {nm}: given twice")
        seen.add(nm)
        rows = by_instance.get(nm, [])
        if rows:
            first = rows[0][1]
            weights = []
            if pv is None and len(rows) > 1:
                pv = param_values(net)
            for row, src in rows:
                c = 1.0 if src is first else _same_up_to_sign(src, first, net, pv)
                if c is None:
                    raise UsageError(
                        f"--in {nm}: its {len(rows)} relations with a source term ("
                        + ", ".join(r for r, _ in rows) + ") do not carry one value (up to its "
                        "sign): which one the input perturbs is not clear",
                        hint="give one of its parameters instead (--in " + nm + ".NAME)")
                weights.append((row, c))
            unit = _source_unit(net, nm, rows)
            out.append(Input(nm, "source", unit, N.Injection(nm, f"{N.HELD}in.{nm}",
                                                             tuple(weights), unit)))
        elif nm in params:
            out.append(Input(nm, "param", params[nm].unit))
        else:
            why = ""
            if nm in instances:
                why = (f": instance '{nm}' is not an independent source (no relation of it has a "
                       "source term without a nonlinear part)")
            elif any(p.name == nm for p in net.places):
                why = f": '{nm}' is a place; an input is a source instance or a parameter"
            raise UsageError(f"--in {nm}: no source instance or parameter of that name" + why,
                             hint=did_you_mean(nm, sources + list(params))
                             or ("sources: " + ", ".join(sources[:12]) if sources else None))
    return out


def _source_unit(net, instance: str, rows) -> str | None:
    """The unit of a source's value: that of the single place its first relation reads."""
    unit = {p.name: p.unit for p in net.places}
    arcs = [a for a in net.arcs if a.transition == rows[0][0] and a.kind == "lin"]
    us = {unit.get(a.place) for a in arcs} - {None}
    return us.pop() if len(us) == 1 else None


def output_expr(net, name: str) -> E.Expr:
    """The expression of an output: a ``.output``'s, or a place's own symbol; UsageError else."""
    for o in net.outputs:
        if o.name == name:
            return o.expr
    if any(p.name == name for p in net.places):
        return E.Sym(name)
    cands = [o.name for o in net.outputs] + [p.name for p in net.places]
    raise UsageError(f"--out {name}: no output or place of that name",
                     hint=did_you_mean(name, cands))


def output_unit(net, name: str) -> str | None:
    unit = {p.name: p.unit for p in net.places}
    e = output_expr(net, name)
    return unit.get(e.name) if isinstance(e, E.Sym) else None


# ---------------------------------------------------------------------------------------------
# the small-signal system at a point

@dataclass
class SmallSignal:
    """The descriptor system at a point: rows (active, held places' rows out), columns: the
    solved places but the held inputs, split into states and algebraic places.  ``M`` = G +
    ∂f/∂x and ``Dm`` = D on those; ``Mu``, ``Du`` the columns of the inputs (n_rows × n_inputs);
    ``H``, ``Hu``: the outputs' derivatives by the places and the inputs."""

    system: object
    x: np.ndarray
    xd: np.ndarray
    t: float
    at: str
    inputs: list[Input]
    outputs: list[str]
    rows: np.ndarray
    cols: np.ndarray
    M: sp.csr_matrix
    Dm: sp.csr_matrix
    Mu: np.ndarray
    Du: np.ndarray
    H: np.ndarray
    Hu: np.ndarray
    names: list[str]
    is_state: np.ndarray
    units: list[str | None]
    input_units: list[str | None]
    output_units: list[str | None]
    notes: list[str] = field(default_factory=list)


def _outputs_rows(net, s, outputs: Sequence[str], x: np.ndarray, t: float,
                  overrides: Mapping[str, float] | None, cols: np.ndarray,
                  held: dict[str, int], n_inputs: int) -> tuple[np.ndarray, np.ndarray]:
    """∂y/∂x over the columns ``cols`` and ∂y/∂u over the held inputs (by place name -> input
    index), symbolically through the eliminated places, at x."""
    from ..stepping.solver import param_values
    pv = param_values(net, overrides)
    pnum = {k: E.Num(v) for k, v in pv.items()}
    elim = s.functions.elim_exprs
    env = {nm: float(x[j]) for j, nm in enumerate(s.layout.names)}
    env[E.TIME] = t
    tables = {tb.name: (tb.xs, tb.ys) for tb in net.tables}
    H = np.zeros((len(outputs), len(cols)))
    Hu = np.zeros((len(outputs), n_inputs))
    pos = {int(c): k for k, c in enumerate(cols)}
    for i, name in enumerate(outputs):
        e = E.substitute(output_expr(net, name), lambda sym: pnum.get(sym.name))
        e = E.substitute(e, lambda sym: elim.get(sym.name))
        for nm in sorted(E.symbols(e) & s.layout.index.keys()):
            d = E.diff(e, nm)
            try:
                v = E.evaluate(d, env, tables)
            except (E.ExprError, ArithmeticError, ValueError):
                v = math.nan
            j = s.layout.index[nm]
            if nm in held:
                Hu[i, held[nm]] += v
            elif j in pos:
                H[i, pos[j]] += v
    return H, Hu


def _point(net, s, at, overrides, time: float):
    """(x, x', description) of the point: the operating point (``at`` = "op", sources at
    ``time``) or the state at time ``at`` of a transient from the net's initial values."""
    if at == "op":
        from .op import operating_point
        op = operating_point(net, overrides, time, system=s)
        return op.x, np.zeros(s.n), f"the operating point at t = {time:g} s ({op.stage})", list(op.notes)
    T = float(at)
    from ..stepping.solver import run_options, simulate
    try:
        o = run_options(net)
    except UsageError:
        o = run_options(net, step=1.0, stop=1.0) if T <= 0 else None
        if o is None:
            raise UsageError("--at TIME needs the transient's step: add '.tran step=... stop=...' "
                             "to the netlist") from None
    if T < o.start:
        raise UsageError(f"--at {T:g}: before the transient's start ({o.start:g} s)")
    ws = N.Workspace(s)
    act = s.active(s.layout.marking0)
    if T == o.start:
        Ga, Da = N.row_matrices(ws, act, sparse=True)
        nl = bool(len(s.layout.nl_rows) and np.any(act[s.layout.nl_rows]))
        residual, jacobian, z0, unpack = N.init_equations(ws, s.matrices.init.copy(), T, Ga, Da,
                                                          act, nl)
        z = N.damped_newton(residual, jacobian, z0, o.rtol, o.atol, N.DAMPED_ITERATIONS, ws)
        if z is None:
            raise RunError(f"the consistent initialisation at t = {T:g} s does not converge")
        x, xd = unpack(z)
        return x, xd, f"the initial point at t = {T:g} s", []
    # the run to T, every place recorded at its end (the outputs left out: the result's columns
    # are then the places); the marking followed through the firings
    bare = dataclasses.replace(net, outputs=())
    marking = [np.array(s.layout.marking0, int)]

    def on_fire(t, names, xb, xa):
        mk = marking[0].copy()
        for nm in names:
            k = s.layout.event_names.index(nm)
            for i in s.layout.event_in[k]:
                mk[i] -= 1
            for i in s.layout.event_out[k]:
                mk[i] += 1
        marking[0] = mk

    if s.layout.event_names:
        # the firings are followed by the Python loop (on_fire), on this system
        opts = run_options(net, stop=T, interval=T - o.start, backend="numpy")
        sb = dataclasses.replace(s, layout=dataclasses.replace(s.layout, net=bare, output_names=()))
        r = simulate(bare, overrides, opts, system=sb, on_fire=on_fire)
    else:
        # no events: the compiled kernel (the same reduction: the places by name)
        from ..stepping.solver import build_system
        opts = run_options(net, stop=T, interval=T - o.start, backend="numba")
        r = simulate(bare, overrides, opts, system=build_system(bare, overrides, "numba"))
    if r.meta.get("restructures"):
        raise RunError(f"the structure of the net changed before t = {T:g} s (a firing tied other "
                       "states): linearize before it")
    # a result records the net's places; the dummy derivatives of an index reduction (the
    # algebraic 'der(M1.wr)' of a rotor tied to an inertia) are not among them: their start
    # value is a guess, which the consistent solve below replaces (a KeyError before)
    x = np.array([r[nm][-1] if nm in r.columns else s.matrices.init[j]
                  for j, nm in enumerate(s.layout.names)])
    if np.any(marking[0] != s.layout.marking0):
        raise RunError(f"at t = {T:g} s the net is in another marking than its initial one: "
                       "linearize before the firing", hint="an event fired during the transient")
    # the derivatives there, from the consistent equations with the states held
    Ga, Da = N.row_matrices(ws, act, sparse=True)
    nl = bool(len(s.layout.nl_rows) and np.any(act[s.layout.nl_rows]))
    residual, jacobian, z0, unpack = N.init_equations(ws, x, T, Ga, Da, act, nl)
    z = N.damped_newton(residual, jacobian, z0, o.rtol, o.atol, N.DAMPED_ITERATIONS, ws)
    if z is None:
        raise RunError(f"the point at t = {T:g} s is not consistent")
    x, xd = unpack(z)
    return x, xd, f"the state at t = {T:g} s of the transient", []


def small_signal(net, inputs: Sequence[str], outputs: Sequence[str], at: str | float = "op",
                 overrides: Mapping[str, float] | None = None, time: float = 0.0) -> SmallSignal:
    """The small-signal system of ``net`` at a point (``at``: "op" for the operating point with
    the sources at ``time``, or a time [s] of a transient), for the ``inputs`` (source instances
    or parameters) and ``outputs`` (``.output`` names or places)."""
    from ..stepping.solver import build_system, param_values
    if not inputs:
        raise UsageError("give at least one input (--in NAME): a source instance or a parameter")
    if not outputs:
        raise UsageError("give at least one output (--out NAME): an .output or a place")
    ins = resolve_inputs(net, inputs)
    for o in outputs:
        output_expr(net, o)
    if len(set(outputs)) != len(outputs):
        raise UsageError("an output is given twice")
    aug_net = N.augmented_net(net, injections=[i.injection for i in ins if i.injection])
    s = build_system(aug_net, overrides, "numpy")
    bad = N.check_held(s, [i.injection.place for i in ins if i.injection])
    if bad:
        names = [i.name for i in ins if i.injection and i.injection.place in bad]
        raise RunError("input " + ", ".join(names) + ": the index reduction ties this source to "
                       "a state (a capacitor straight across a voltage source): its small-signal "
                       "perturbation has no place of its own here")
    x, xd, where, notes = _point(aug_net, s, at, overrides, time)
    t = float(time) if at == "op" else float(at)
    ws = N.Workspace(s)
    act = s.active(np.asarray(s.layout.marking0))
    hold = set(N.hold_rows(s).tolist())
    rows = np.array([r for r in np.flatnonzero(act) if r not in hold], int)
    held = {i.injection.place: k for k, i in enumerate(ins) if i.injection}
    ucol = {s.layout.index[p]: k for p, k in held.items()}
    cols = np.array([j for j in range(s.n) if j not in ucol], int)
    Gs, Ds = ws.sparse()
    vals = ws.jac_values(x, t)
    J = sp.csr_matrix((vals, (s.layout.jac_rows, s.layout.jac_cols)), shape=(ws.m, ws.n)) if len(vals) else \
        sp.csr_matrix((ws.m, ws.n))
    Mfull = (Gs + J).tocsr()[rows]
    Dfull = Ds[rows]
    if not np.all(np.isfinite(Mfull.data)):
        raise RunError(f"the Jacobian is not finite at {where}",
                       hint="a function used where it has no derivative (sqrt at 0, abs at 0)")
    M, Dm = Mfull[:, cols].tocsr(), Dfull[:, cols].tocsr()
    Mu = np.zeros((len(rows), len(ins)))
    Du = np.zeros((len(rows), len(ins)))
    for j, k in ucol.items():
        Mu[:, k] = Mfull[:, j].toarray().ravel()
        Du[:, k] = Dfull[:, j].toarray().ravel()
    H, Hu = _outputs_rows(aug_net, s, outputs, x, t, overrides, cols, held, len(ins))
    # parameter inputs: central differences of the relations and outputs at the same point
    pv = param_values(net, overrides)
    for k, inp in enumerate(ins):
        if inp.kind != "param":
            continue
        p0 = pv[inp.name]
        h = PARAM_STEP * max(abs(p0), 1e-12) if p0 != 0 else PARAM_STEP
        cols_F, cols_H = [], []
        for sign in (1.0, -1.0):
            ov = dict(overrides or {})
            ov[inp.name] = p0 + sign * h
            s2 = build_system(aug_net, ov, "numpy")
            if (s2.layout.names != s.layout.names
                    or s2.layout.transition_names != s.layout.transition_names
                    or not np.array_equal(s2.layout.is_state, s.layout.is_state)):
                raise UsageError(f"--in {inp.name}: the net's structure changes with this "
                                 "parameter (a weight that is zero, an elimination that differs): "
                                 "it cannot be an input here")
            ws2 = N.Workspace(s2)
            G2, D2 = ws2.sparse()
            F = G2 @ x + D2 @ xd + ws2.f(x, t) - ws2.src(t)
            cols_F.append(F[rows])
            # the outputs' values at x with this parameter: through the expressions
            cols_H.append(_output_values(aug_net, s2, outputs, x, t, ov))
        Mu[:, k] = (cols_F[0] - cols_F[1]) / (2 * h)
        Hu[:, k] = (cols_H[0] - cols_H[1]) / (2 * h)
    st = s.layout.is_state[cols]
    units = {p.name: p.unit for p in net.places}
    return SmallSignal(s, x, xd, t, where, ins, list(outputs), rows, cols, M, Dm, Mu, Du, H, Hu,
                       [s.layout.names[j] for j in cols], st, [units.get(s.layout.names[j]) for j in cols],
                       [i.unit for i in ins], [output_unit(net, o) for o in outputs], notes)


def _output_values(net, s, outputs, x, t, overrides) -> np.ndarray:
    from ..stepping.solver import param_values
    pv = param_values(net, overrides)
    pnum = {k: E.Num(v) for k, v in pv.items()}
    env = {nm: float(x[j]) for j, nm in enumerate(s.layout.names)}
    env[E.TIME] = t
    tables = {tb.name: (tb.xs, tb.ys) for tb in net.tables}
    out = np.zeros(len(outputs))
    for i, name in enumerate(outputs):
        e = E.substitute(output_expr(net, name), lambda sym: pnum.get(sym.name))
        e = E.substitute(e, lambda sym: s.functions.elim_exprs.get(sym.name))
        out[i] = E.evaluate(e, env, tables)
    return out


# ---------------------------------------------------------------------------------------------
# the state-space model

@dataclass(frozen=True)
class LinearModel:
    """δx' = A·δx + B·δu, δy = C·δx + D·δu, with the names and units of the states, inputs and
    outputs; the eigenvalues of A [1/s], their frequencies [Hz] (|Im λ|/2π), damping ratios
    (-Re λ/|λ|) and participation factors (states × modes, each mode's column summing to 1)."""

    A: np.ndarray
    B: np.ndarray
    C: np.ndarray
    D: np.ndarray
    states: tuple[str, ...]
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    state_units: tuple[str | None, ...]
    input_units: tuple[str | None, ...]
    output_units: tuple[str | None, ...]
    at: str
    eigenvalues: np.ndarray
    frequencies_hz: np.ndarray
    damping: np.ndarray
    participation: np.ndarray
    notes: tuple[str, ...] = ()

    @property
    def ss(self):
        """The model as a ``control.StateSpace`` (python-control), or None without it.  Its
        signal names are ours with each '.' written '_' (python-control refuses dots)."""
        try:
            import control
        except ImportError:
            return None

        def names(v):
            return [n.replace(".", "_") for n in v]
        return control.ss(self.A, self.B, self.C, self.D, states=names(self.states),
                          inputs=names(self.inputs), outputs=names(self.outputs))

    def transfer(self, s: complex | np.ndarray) -> np.ndarray:
        """C·(sI - A)⁻¹·B + D at s (outputs × inputs), or an array of them over s."""
        ss = np.atleast_1d(np.asarray(s, complex))
        n = self.A.shape[0]
        out = np.empty((len(ss), self.C.shape[0], self.B.shape[1]), complex)
        for k, z in enumerate(ss):
            out[k] = self.C @ np.linalg.solve(z * np.eye(n) - self.A, self.B) + self.D if n else self.D
        return out[0] if np.ndim(s) == 0 else out

    def modes(self) -> list[dict]:
        """One row a mode: the eigenvalue, frequency, damping ratio and the states that take part
        most (at least a tenth of the largest factor, at most four)."""
        out = []
        for k, lam in enumerate(self.eigenvalues):
            p = self.participation[:, k]
            order = [int(i) for i in np.argsort(-p) if p[i] >= 0.1 * p.max()][:4]
            out.append({"eigenvalue": complex(lam), "frequency_hz": float(self.frequencies_hz[k]),
                        "damping": float(self.damping[k]),
                        "states": [(self.states[i], float(p[i])) for i in order]})
        return out

    def text(self) -> str:
        lines = [f"linear model at {self.at}: {len(self.states)} states, {len(self.inputs)} "
                 f"input{'s' if len(self.inputs) != 1 else ''}, {len(self.outputs)} "
                 f"output{'s' if len(self.outputs) != 1 else ''}"]
        lines.append("  inputs:  " + ", ".join(_named(n, u) for n, u in zip(self.inputs, self.input_units)))
        lines.append("  outputs: " + ", ".join(_named(n, u) for n, u in zip(self.outputs, self.output_units)))
        lines.append("  states:  " + (", ".join(_named(n, u) for n, u in zip(self.states, self.state_units))
                                      or "none (a static gain: D)"))
        if self.states:
            lines.append(f"  {'eigenvalue [1/s]':<34} {'frequency [Hz]':>14} {'damping':>9}  "
                         "states taking part")
        for m in self.modes():
            lam = m["eigenvalue"]
            ev = f"{lam.real:.6g}" + (f" {'+' if lam.imag >= 0 else '-'} {abs(lam.imag):.6g}j"
                                      if lam.imag != 0 else "")
            zeta = "" if not math.isfinite(m["damping"]) else f"{m['damping']:.4g}"
            part = ", ".join(f"{n} {p:.2f}" for n, p in m["states"])
            lines.append(f"  {ev:<34} {m['frequency_hz']:>14.6g} {zeta:>9}  {part}")
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)

    def arrays(self) -> dict[str, np.ndarray]:
        """What the file holds: the matrices, the names and units (strings), the modes."""
        def strs(v):
            return np.array([x if x is not None else "" for x in v], dtype=str)
        return {"A": self.A, "B": self.B, "C": self.C, "D": self.D,
                "states": strs(self.states), "inputs": strs(self.inputs),
                "outputs": strs(self.outputs), "state_units": strs(self.state_units),
                "input_units": strs(self.input_units), "output_units": strs(self.output_units),
                "eigenvalues": self.eigenvalues, "frequencies_hz": self.frequencies_hz,
                "damping": self.damping, "participation": self.participation,
                "at": np.array(self.at)}

    def write(self, path) -> None:
        """Write the model to ``path`` (.npz or .mat), atomically."""
        from pathlib import Path

        from ..net import atomic_write
        path = Path(path)
        buf = io.BytesIO()
        arrays = self.arrays()
        if path.suffix.lower() == ".npz":
            np.savez(buf, **arrays)
        elif path.suffix.lower() == ".mat":
            import scipy.io
            mat = {k: (v if v.dtype.kind != "U" or v.ndim == 0 else np.array(list(v), dtype=object))
                   for k, v in arrays.items()}
            scipy.io.savemat(buf, mat, oned_as="column")
        else:
            raise UsageError(f"-o {path}: the linear model's file ends in .npz or .mat")
        atomic_write(path, buf.getvalue())


def _named(name: str, unit: str | None) -> str:
    return f"{name} [{unit}]" if unit else name


def state_space(ssys: SmallSignal) -> LinearModel:
    """Eliminate the algebraic places through K = [D_s | M_a] (module docstring)."""
    st = ssys.is_state
    Ms, Ma = ssys.M[:, st], ssys.M[:, ~st]
    Ds = ssys.Dm[:, st]
    K = sp.hstack([Ds, Ma]).tocsc()
    ns = int(st.sum())
    n = K.shape[0]
    if K.shape[0] != K.shape[1]:
        raise RunError(f"the linearisation's algebraic part is not square ({K.shape[0]} relations, "
                       f"{K.shape[1]} unknowns)")
    names = np.array(ssys.names)
    order = list(names[st]) + list(names[~st])
    if n:
        try:
            fac = N.factorise(K if n > 300 else K.toarray())
        except np.linalg.LinAlgError:
            raise _singular(ssys, K, order, ns) from None
        rhs = np.hstack([Ms.toarray(), ssys.Mu, ssys.Du])
        X = -fac.solve(rhs) if rhs.shape[1] else np.zeros((n, 0))
        if not np.all(np.isfinite(X)):
            raise _singular(ssys, K, order, ns)
    else:
        X = np.zeros((0, ns + 2 * len(ssys.inputs)))
    ni = len(ssys.inputs)
    Xs, Xu, Xdu = X[:, :ns], X[:, ns:ns + ni], X[:, ns + ni:]
    if np.any(np.abs(Xdu) > 0):
        bad = [ssys.inputs[k].name for k in range(ni) if np.any(Xdu[:, k] != 0)]
        raise RunError("input " + ", ".join(bad) + " enters through a derivative (a capacitor "
                       "straight across the source, an inductor in series with a current source): "
                       "the state-space form would need the input's derivative",
                       hint="elevesc ac handles it (the descriptor form at each frequency)")
    A, B = Xs[:ns] + 0.0, Xu[:ns] + 0.0  # + 0.0: no -0 in the printed matrices
    Ha, Hs = ssys.H[:, ~st], ssys.H[:, st]
    C = Hs + Ha @ Xs[ns:] + 0.0
    Dd = ssys.Hu + Ha @ Xu[ns:] + 0.0
    eig, freq, zeta, part = modal(A)
    return LinearModel(A, B, C, Dd, tuple(names[st]), tuple(i.name for i in ssys.inputs),
                       tuple(ssys.outputs), tuple(np.array(ssys.units, dtype=object)[st]),
                       tuple(ssys.input_units), tuple(ssys.output_units), ssys.at, eig, freq, zeta,
                       part, tuple(ssys.notes))


def _singular(ssys: SmallSignal, K, order: list[str], ns: int) -> RunError:
    from ..reduction.index import singular_notes
    s = ssys.system
    rel = [(s.layout.transition_names[r], s.layout.transition_origins[r]) for r in ssys.rows]
    notes = []
    if K.shape[0] <= 1000:
        notes = singular_notes(K.toarray(), rel, order, set(order[:ns]))
    return RunError(f"the linearisation's algebraic part is singular at {ssys.at}: the relations "
                    "do not determine the algebraic places and the state derivatives"
                    + (":\n  " + "\n  ".join(notes) if notes else ""))


def modal(A: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Eigenvalues of A (sorted by |λ|, then by the imaginary part), their frequencies [Hz],
    damping ratios (NaN for λ = 0) and participation factors |v_ki·w_ki| normalized per mode
    (v right, w left eigenvectors with w_i^H·v_i = 1)."""
    import scipy.linalg as sla
    n = A.shape[0]
    if n == 0:
        return np.zeros(0, complex), np.zeros(0), np.zeros(0), np.zeros((0, 0))
    lam, W, V = sla.eig(A, left=True, right=True)
    order = np.lexsort((lam.imag, np.abs(lam)))
    lam, W, V = lam[order], W[:, order], V[:, order]
    P = np.abs(V * W.conj())
    s = P.sum(axis=0)
    P = np.where(s > 0, P / np.where(s > 0, s, 1.0), 1.0 / n)
    freq = np.abs(lam.imag) / (2 * np.pi)
    mag = np.abs(lam)
    with np.errstate(invalid="ignore", divide="ignore"):
        zeta = np.where(mag > 0, -lam.real / mag, np.nan)
    return lam, freq, zeta, P


def linearize(net, inputs: Sequence[str], outputs: Sequence[str], at: str | float = "op",
              overrides: Mapping[str, float] | None = None, time: float = 0.0) -> LinearModel:
    """The linear state-space model of ``net`` (module docstring): ``at`` = "op" (the operating
    point, sources at ``time`` [s]) or a time [s] of a transient; ``inputs``: source instances or
    parameters; ``outputs``: ``.output`` names or places.  ``model.ss`` is the
    ``control.StateSpace`` when python-control is installed."""
    if isinstance(net, str):
        from ..compiler.passes import compile_file
        net = compile_file(net).net
    return state_space(small_signal(net, inputs, outputs, at, overrides, time))
