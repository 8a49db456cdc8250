"""The operating point (``elevesc op``): the equilibrium of the net with every derivative zero and
the sources at their value at a time T, as SPICE's ``.op``.

The equations are the transient's (the same reduced system, :func:`build_system`) with D·x' = 0:
G·x + f(x, T) = s(T) over the relations of the initial marking, every solved place unknown.
Before any number, the structure of those equations (G's entries and the nonlinear parts'
derivatives) says what equilibrium can and cannot determine:

- a place that appears in no relation but under der() (a position, an integrator's output, the
  speed of a free inertia) is *free* at equilibrium: it is held at its initial value, and the
  relations that then outnumber the places (a maximum matching of the structure leaves them over)
  are checked after the solve.  When one of them does not hold, its states cannot settle: the
  error names them with the derivative the relation gives them (a free inertia under a constant
  torque: der(J1.w) = T/J);
- places that the relations leave free together (a node that only capacitors reach: no path for
  a direct current) are an error naming them.

Then Newton from the initial values; damped Newton (a line search on the residual norm); source
stepping and gmin stepping on the augmented net (:mod:`eleves_cir.stepping.numerics`), each
ending with Newton on the net itself.  The result says which stage got there.  A net whose steady
state is periodic (an abc-frame machine fed by sines) has no equilibrium: that is the error,
with a hint to linearize at a time of a transient instead.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from scipy.sparse.csgraph import maximum_bipartite_matching

from ..errors import RunError
from ..language import expr as E
from ..stepping import numerics as N

RESIDUAL_RTOL = 1e-7   # an over-determined relation holds within this fraction of its terms


@dataclass(frozen=True)
class OperatingPoint:
    """The equilibrium at ``time`` [s]: every place of the net (``names``, ``values``, ``units``),
    the ``.output`` values, the system's solved places ``x`` (in ``System.names`` order: a
    transient starts there), the stage that found it (``newton``, ``damped newton``, ``source
    stepping``, ``gmin stepping``) and its Newton iterations, the places held at their initial
    values (free at equilibrium), and notes."""

    time: float
    names: tuple[str, ...]
    values: np.ndarray
    units: tuple[str | None, ...]
    outputs: dict[str, float]
    x: np.ndarray
    stage: str
    iterations: int
    held: tuple[str, ...] = ()
    notes: tuple[str, ...] = ()
    source: str = ""
    groups_of: tuple[tuple[str, tuple[int, ...]], ...] = field(default=(), repr=False)

    def __getitem__(self, name: str) -> float:
        if name in self.outputs:
            return self.outputs[name]
        try:
            return float(self.values[self.names.index(name)])
        except ValueError:
            raise KeyError(name) from None

    def as_dict(self) -> dict:
        """The JSON form written by ``elevesc op -o``."""
        def num(v: float):
            return float(v) + 0.0 if math.isfinite(v) else None
        return {
            "analysis": "op", "source": self.source, "time": self.time, "stage": self.stage,
            "newton_iterations": self.iterations, "held": list(self.held),
            "notes": list(self.notes),
            "places": {nm: {"value": num(v), "unit": u, "group": g}
                       for g, idx in self.groups_of
                       for nm, v, u in ((self.names[i], float(self.values[i]), self.units[i])
                                        for i in idx)},
            "outputs": {k: num(v) for k, v in self.outputs.items()},
        }

    def to_json(self) -> str:
        return json.dumps(self.as_dict(), indent=1) + "\n"

    def text(self) -> str:
        """The report ``elevesc op`` prints: each place with its unit, grouped by instance."""
        lines = [f"operating point at t = {self.time:g} s: {self.stage}, {self.iterations} Newton "
                 f"iteration{'s' if self.iterations != 1 else ''}"]
        width = max((len(_shown(n)) for n in self.names), default=10)
        for g, idx in self.groups_of:
            lines.append(f"  {g}")
            for i in idx:
                u = self.units[i]
                held = "  (held: not determined at equilibrium)" if self.names[i] in self.held else ""
                lines.append(f"    {_shown(self.names[i]):<{width}}  {_fmt(self.values[i])}"
                             + (f" {u}" if u else "") + held)
        if self.outputs:
            lines.append("  outputs")
            w = max(len(k) for k in self.outputs)
            lines += [f"    {k:<{w}}  {_fmt(v)}" for k, v in self.outputs.items()]
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


def _shown(name: str) -> str:
    """A place as the report shows it: SPICE's node 0 (the net's ``_0``) as ``0``."""
    from ..compiler.passes import GROUND_ID
    return "0" + name[len(GROUND_ID):] if name.startswith(GROUND_ID + ".") else name


def _fmt(v: float) -> str:
    return f"{v + 0.0:.9g}" if math.isfinite(v) else str(v)  # + 0.0: no "-0"


def groups(net, names: list[str]) -> tuple[tuple[str, tuple[int, ...]], ...]:
    """The places grouped for the report: ``nodes`` (across places of a node), ``signals`` (signal
    nets), and each instance (by its path: ``D1``, ``X1.M1``), in the net's order."""
    kinds = {p.name: p.kind for p in net.places}
    instances = {t.name.rpartition(".")[0] for t in net.transitions if not t.name.endswith(".kcl")}
    out: dict[str, list[int]] = {}
    for i, nm in enumerate(names):
        kind = kinds.get(nm)
        if kind == "across":
            g = "nodes"
        elif kind == "signal":
            g = "signals"
        else:
            parts = nm.split(".")
            g = next((".".join(parts[:k]) for k in range(len(parts) - 1, 0, -1)
                      if ".".join(parts[:k]) in instances), parts[0] if len(parts) > 1 else "other")
        out.setdefault(g, []).append(i)
    order = sorted(out, key=lambda g: (g not in ("nodes", "signals"), g != "nodes", g))
    return tuple((g, tuple(out[g])) for g in order)


def _origin(s, row: int) -> str:
    o = s.layout.transition_origins[row]
    return f" ({o})" if o else ""


def _periodic_hint(s) -> str:
    """The hint of an equilibrium not found: a periodic steady state when the net has sources
    that depend on time or an angle (a state inside sin or cos), else a transient's point."""
    timed = any(E.TIME in E.symbols(e) for _, e in s.functions.src_exprs + s.functions.nl_exprs)
    states = {nm for nm, st in zip(s.layout.names, s.layout.is_state) if st}
    angle = any(isinstance(n, E.Call) and n.fn in ("sin", "cos")
                and E.symbols(n) & states for _, e in s.functions.nl_exprs for n in E.walk(e))
    if not (timed or angle):
        return ("linearize at a time of a transient instead (elevesc linearize --at TIME), or "
                "check the initial values the search starts from")
    return ("a net whose steady state is periodic (an abc-frame machine, sources that are sines) "
            "has no equilibrium: linearize it at a time of a transient (elevesc linearize --at "
            "TIME), or use a dq-frame model" + ("; the sources here depend on time, and are "
            "taken at their value at --time" if timed else ""))


def _structure(ws, rows: np.ndarray, cols: np.ndarray):
    """What the equilibrium's structure determines: (free places, over-determined rows, the
    rows matched to places, places left free together)."""
    # free places: those in no relation but under der() (an empty column), and the states of a
    # relation that reads nothing else with every derivative zero (an empty row: der(th) = p·w
    # with w held, an integrator of a constant); repeated, since holding them empties others
    Ds = (abs(ws.sparse()[1]) > 0).tocsr()
    free_list: list[int] = []
    rest = np.array(cols)
    while True:
        P = N.dc_pattern(ws, rows, rest)
        counts = np.asarray(P.getnnz(axis=0)).ravel()
        out = set(rest[counts == 0].tolist())
        empty = rows[np.asarray(P.getnnz(axis=1)).ravel() == 0]
        if len(empty):
            integrated = set(Ds[empty].indices.tolist()) & set(rest.tolist())
            out |= integrated
        if not out:
            break
        free_list += sorted(out)
        rest = np.array([c for c in rest if c not in out], int)
    free = np.array(sorted(free_list), int)
    P2 = N.dc_pattern(ws, rows, rest)
    match = np.asarray(maximum_bipartite_matching(P2.tocsr(), perm_type="column")) if len(rows) else \
        np.zeros(0, int)
    over = rows[match < 0] if len(rows) else rows
    matched = np.zeros(len(rest), bool)
    matched[match[match >= 0]] = True
    loose: list[int] = []
    if not matched.all():
        # the under-determined block: from the unmatched places, alternate through the rows that
        # read them and the places matched to those rows
        Pc = P2.tocsc()
        seen = set(np.flatnonzero(~matched).tolist())
        work = list(seen)
        while work:
            c = work.pop()
            for r in Pc.indices[Pc.indptr[c]:Pc.indptr[c + 1]]:
                c2 = int(match[r])
                if c2 >= 0 and c2 not in seen:
                    seen.add(c2)
                    work.append(c2)
        loose = sorted(int(rest[c]) for c in seen)
    keep_rows = rows[match >= 0] if len(rows) else rows
    return free, over, keep_rows, loose


def operating_point(net, overrides: Mapping[str, float] | None = None, time: float = 0.0,
                    system=None, rtol: float | None = None, atol: float | None = None,
                    max_newton: int | None = None) -> OperatingPoint:
    """The equilibrium of ``net`` at ``time`` [s] (module docstring).  ``system``: the built
    system (:func:`~eleves_cir.stepping.solver.build_system`; numpy backend by default).  The
    tolerances default to the net's ``.options`` (rtol, atol, max_newton).  Raises
    :class:`RunError` naming the places that cannot settle when there is no equilibrium."""
    from ..stepping.solver import build_system, run_options
    if isinstance(net, str):
        from ..compiler.passes import compile_file
        net = compile_file(net).net
    try:
        o = run_options(net, step=1.0, stop=1.0)
    except Exception:  # noqa: BLE001 - the options only; a .net without .tran has none
        o = None
    rtol = rtol if rtol is not None else (o.rtol if o else 1e-8)
    atol = atol if atol is not None else (o.atol if o else 1e-8)
    max_newton = max_newton if max_newton is not None else (o.max_newton if o else 50)
    s = system if system is not None else build_system(net, overrides, "numpy")
    ws = N.Workspace(s)
    t = float(time)
    marking = np.asarray(s.layout.marking0)
    act = s.active(marking)
    # the held places of an augmented net (small-signal inputs, numerics.augmented_net) keep
    # their values, and their relations der(@...) = 0 are not equations of the equilibrium
    fixed = N.held_columns(s)
    rows = np.setdiff1d(np.flatnonzero(act), N.hold_rows(s))
    cols = np.setdiff1d(np.arange(s.n), fixed)
    free, over, keep_rows, loose = _structure(ws, rows, cols)
    if loose:
        named = ", ".join(f"'{s.layout.names[j]}'" for j in loose[:12]) + (" ..." if len(loose) > 12 else "")
        raise RunError(f"no equilibrium at t = {t:g} s: the relations with every derivative zero "
                       f"do not determine {named}",
                       hint="a node that only capacitors reach (no path for a direct current), or "
                       "a shaft that only inertias hold: add a leak (a large resistor to ground, a "
                       "small damper), or linearize at a time of a transient (--at TIME)")
    x0 = np.array(s.matrices.init, float)
    held = np.zeros(s.n, bool)
    held[free] = True
    held[fixed] = True
    eq = N.DCEquations(ws, t, x0.copy(), keep_rows, np.flatnonzero(~held))
    count = [0]
    notes: list[str] = []
    z = N.damped_newton(eq.residual, eq.jacobian, x0[~held], rtol, atol, max_newton, ws, count,
                        damped=False)
    stage = "newton"
    if z is None:
        notes.append(f"Newton from the initial values did not converge ({count[0]} iterations)")
        z = N.damped_newton(eq.residual, eq.jacobian, x0[~held], rtol, atol, N.DAMPED_ITERATIONS,
                            ws, count)
        stage = "damped newton"
    if z is None:
        notes.append("damped Newton did not converge either")
        values = {nm: float(v) for nm, v in zip(s.layout.names, x0)}
        got, stage, hnotes, iters = N.homotopy_path(
            net, overrides, marking, t, "dc", values, rtol, atol,
            held_places=[s.layout.names[j] for j in np.concatenate([free, fixed])],
            drop_relations=[s.layout.transition_names[r] for r in over])
        count[0] += iters
        notes += hnotes
        if got is not None:
            z1 = np.array([got.get(nm, v) for nm, v in zip(s.layout.names, x0)])[~held]
            z = N.damped_newton(eq.residual, eq.jacobian, z1, rtol, atol, N.DAMPED_ITERATIONS,
                                ws, count)
            if z is None:
                notes.append(f"{stage} arrived, but Newton on the net itself did not converge "
                             "from there")
    if z is None:
        F = eq.residual(x0[~held])
        worst = np.argsort(-np.abs(np.where(np.isfinite(F), F, np.inf)))[:3]
        rel = [f"relation '{s.layout.transition_names[keep_rows[k]]}'{_origin(s, keep_rows[k])}"
               for k in worst if len(F)]
        msg = (f"no equilibrium found at t = {t:g} s: Newton, damped Newton, source stepping "
               f"and gmin stepping did not converge ({count[0]} iterations)")
        if len(free):
            # what the structure says: these only integrate, so their relations ask that what
            # they integrate vanish at equilibrium
            Ds = ws.sparse()[1].tocsc()
            rels = sorted({int(r) for j in free for r in Ds[:, j].indices})
            held_names = sorted(f"'{s.layout.names[j]}'" for j in free)
            msg += (":\n  " + ", ".join(held_names) + " only integrate (relation"
                    + ("s " if len(rels) > 1 else " ") + ", ".join(
                        f"'{s.layout.transition_names[r]}'{_origin(s, r)}" for r in rels)
                    + "): an equilibrium needs what they integrate to be zero, and none was found "
                    "where it is; they cannot settle otherwise")
        sing = _singular_start(s, eq, x0[~held])
        if sing:
            msg += ((":" if not len(free) else "") + "\n  the equilibrium's Jacobian is singular at "
                    "the initial values: " + "\n  ".join(sing))
        raise RunError(msg, hint=_periodic_hint(s) + "; " + "; ".join(notes)
                       + ("; the largest residuals at the initial values: " + ", ".join(rel)
                          if rel else ""))
    x = eq.point(z)
    # the relations the structure left over must hold at the solution
    if len(over):
        chk = N.DCEquations(ws, t, x.copy(), over, np.zeros(0, int))
        F = chk.residual(np.zeros(0))
        Gs, Ds = ws.sparse()
        terms = (abs(Gs[over]) @ np.abs(x) + np.abs(ws.f(x, t)[over]) + np.abs(ws.src(t)[over]))
        J = chk.full_jacobian(x)
        scale = np.asarray(abs(J).max(axis=1).todense()).ravel() if J.shape[1] else np.zeros(len(over))
        bad = np.flatnonzero(~(np.abs(F) <= RESIDUAL_RTOL * terms + atol * np.maximum(scale, 1.0)))
        if len(bad):
            raise _no_equilibrium(s, t, over[bad], F[bad], Ds, free)
    held_names = tuple(s.layout.names[j] for j in free)
    if held_names:
        notes.append("held at the initial value (the equilibrium does not determine it: it only "
                     "integrates, and what it integrates is zero there): " + ", ".join(held_names))
    # the events whose guard holds there
    if s.layout.event_names:
        g = np.zeros(len(s.layout.event_names))
        try:
            g = s.functions.f_guard(x, t, g)
        except (ArithmeticError, ValueError):
            g = np.zeros(len(s.layout.event_names))
        on = [s.layout.event_names[k] for k in range(len(g))
              if g[k] != 0.0 and all(marking[i] > 0 for i in s.layout.event_in[k])]
        if on:
            notes.append("in the initial marking; these events are enabled there (a transient from "
                         "it fires them at once): " + ", ".join(on))
    full = ws.all_values(x, t)
    outs: dict[str, float] = {}
    if s.layout.output_names:
        buf = np.zeros(len(s.layout.output_names))
        try:
            vals = s.functions.f_out(np.ascontiguousarray(x), t, buf)
        except (ArithmeticError, ValueError):
            vals = np.full(len(s.layout.output_names), np.nan)
        outs = {nm: float(v) for nm, v in zip(s.layout.output_names, vals)}
    unit = {p.name: p.unit for p in net.places}
    names = list(s.layout.all_names)
    for k, nm in enumerate(names):
        if not math.isfinite(full[k]):
            raise RunError(f"at the operating point the value of place '{nm}' is {full[k]}",
                           hint="a division by zero or a function outside its domain there")
    return OperatingPoint(t, tuple(names), full, tuple(unit.get(n) for n in names), outs, x,
                          stage, count[0], held_names, tuple(notes), net.source_name,
                          groups(net, names))


def _singular_start(s, eq, z0: np.ndarray) -> list[str]:
    """Notes naming the dependent relations and the places they leave undetermined when the
    equilibrium's Jacobian at z0 is singular (nets up to 1000 places), else []."""
    from ..reduction.index import singular_matrix, singular_notes
    if len(z0) == 0 or len(z0) > 1000:
        return []
    try:
        J = eq.jacobian(z0).toarray()
    except (ArithmeticError, ValueError):
        return []
    if not np.all(np.isfinite(J)) or not singular_matrix(J):
        return []
    rel = [(s.layout.transition_names[r], s.layout.transition_origins[r]) for r in eq.rows]
    notes = singular_notes(J, rel, [s.layout.names[j] for j in eq.cols], set())
    return [n.replace(" (a trailing ' is the derivative of a state)", "") for n in notes]


def _no_equilibrium(s, t: float, rows: np.ndarray, F: np.ndarray, Ds, free) -> RunError:
    """The error for relations that cannot hold at equilibrium: the states they integrate and the
    derivative they give them."""
    unit = {p.name: p.unit for p in s.layout.net.places}
    notes = []
    settle = []
    for r, f in zip(rows, F):
        d = Ds[r].tocoo()
        states = [(int(c), float(w)) for c, w in zip(d.col, d.data) if w != 0]
        name = f"relation '{s.layout.transition_names[r]}'{_origin(s, r)}"
        if len(states) == 1:
            c, w = states[0]
            nm = s.layout.names[c]
            u = unit.get(nm)
            settle.append(nm)
            notes.append(f"'{nm}' cannot settle: {name} gives der({nm}) = {-f / w:.6g}"
                         + (f" {u}/s" if u and u != "1" else " per second")
                         + " with every other derivative zero")
        elif states:
            nms = [s.layout.names[c] for c, _ in states]
            settle += nms
            notes.append(f"{', '.join(nms)} cannot all settle: {name} keeps a residual of {f:.6g}")
        else:
            notes.append(f"{name} cannot hold with the others at equilibrium: its residual is {f:.6g}")
    if len(free):
        notes.append("no relation holds " + ", ".join(f"'{s.layout.names[j]}'" for j in free)
                     + " at equilibrium (it only integrates)")
    who = ", ".join(f"'{n}'" for n in dict.fromkeys(settle)) or "the relations below"
    return RunError(f"no equilibrium at t = {t:g} s: {who} cannot settle:\n  " + "\n  ".join(notes),
                    hint="a free inertia under a torque, an integrator fed a constant, a mass "
                    "pushed by an unbalanced force: hold it (a damper, a load, a controller), or "
                    "linearize at a time of a transient (elevesc linearize --at TIME)")
