"""Stage 2: the compiler, a list of named passes over one IR, from a :class:`Program` to a Net.

Passes (Yosys style, each small and named):

1. ``instantiate`` - walk the hierarchy from the top (iteratively: depth 500 is fine), elaborate
   every instance's parameters (overrides in the parent's scope, defaults in the component's own,
   unit words checked against declared units), bind ports to nodes, emit leaf relations.
2. ``connect`` - flow lines become junction relations: the ports on a node share its across
   place; their through places sum to zero (``NODE.kcl``).  Signal nets have exactly one driver.
3. ``check`` - every name resolves, ``der()`` only of states, modes exist, units agree, the system
   is square in its initial marking (matching-based, naming places and relations).
4. ``lower`` - split each relation into G, D, f and H·S parts (:func:`expr.split_relation`) and
   write the :class:`~eleves_cir.net.Net`.

Every pass collects its problems and the compiler fails once with all of them.
"""

from __future__ import annotations

import contextlib
import csv
import gc
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

from ..errors import Diagnostic, DiagnosticBag, ModelError, SourceRegistry, Span, did_you_mean
from ..language import expr as E
from ..language import syntax as S
from ..language.parser import GROUND_NODE, Program, load_program
from ..language.sources import note_absent, read_source
from ..language.units import TABLE_UNIT, UnitError, convert, parse_unit
from ..net import (
    Net,
    NetArc,
    NetEvent,
    NetMetric,
    NetMode,
    NetOutput,
    NetParam,
    NetPlace,
    NetTable,
    NetTransition,
)
from .result import Compiled, InstanceInfo

# domain -> (across name, through name, across unit, through unit); power = across x through
DOMAINS: dict[str, tuple[str, str | None, str, str | None]] = {
    "electrical": ("v", "i", "V", "A"),
    "rotational": ("w", "tau", "rad/s", "N*m"),
    "translational": ("v", "f", "m/s", "N"),
    "signal": ("", None, "1", None),
}
# SPICE's node 0, the ground, wherever it is written (inside a component too, as in SPICE): one
# global node, named so that its places read back from the .net (_0.v)
GROUND_ID = "_0"
# what a node's through variable is, in words (for the warning on a node with one port)
_THROUGH_WORDS = {"electrical": "current", "rotational": "torque", "translational": "force"}
TABLE_SETTINGS = ("file", "x", "y", "xscale", "yscale")  # of a '.table' read from a CSV file


# ---------------------------------------------------------------------------------------------
# the IR shared by the passes

@dataclass
class PortUse:
    """One port of one leaf instance on a node."""

    instance: str
    port: S.Port
    span: Span


@dataclass
class Node:
    name: str
    uses: list[PortUse] = field(default_factory=list)
    span: Span | None = None
    fixed: E.Expr | None = None  # an open port's declared default: across = value, no KCL
    domain: str | None = None
    composite_uses: list[PortUse] = field(default_factory=list)  # ports of composites bound here
    ground: bool = False  # SPICE's node 0: its voltage is 0, as if a ground element were on it


@dataclass
class Relation:
    name: str
    lhs: E.Expr
    rhs: E.Expr
    modes: tuple[str, ...]
    span: Span | None


@dataclass
class IR:
    program: Program
    params: dict[str, NetParam] = field(default_factory=dict)
    param_units: dict[str, str | None] = field(default_factory=dict)
    tables: dict[str, NetTable] = field(default_factory=dict)
    places: dict[str, NetPlace] = field(default_factory=dict)
    states: set[str] = field(default_factory=set)
    nodes: dict[str, Node] = field(default_factory=dict)
    relations: list[Relation] = field(default_factory=list)
    modes: dict[str, NetMode] = field(default_factory=dict)
    events: list[NetEvent] = field(default_factory=list)
    outputs: list[NetOutput] = field(default_factory=list)
    analysis: dict[str, float] = field(default_factory=dict)
    metrics: list[tuple[S.Metric, NetMetric]] = field(default_factory=list)  # checked in pass 3
    instances: list[InstanceInfo] = field(default_factory=list)
    # names left for the check pass: (global symbol, what, local name, scope it was written in)
    deferred: list[tuple[E.Sym, str, str, _Scope]] = field(default_factory=list)
    diags: DiagnosticBag = field(default_factory=DiagnosticBag)
    spans: dict[str, Span] = field(default_factory=dict)  # place/param/relation -> where declared
    checked_types: set[str] = field(default_factory=set)  # components whose ports were checked
    # tables whose declaration failed (reported there): what names them reports nothing more
    failed_tables: set[str] = field(default_factory=set)
    # nodes of an instance whose component is unknown (reported there)
    unbound_nodes: set[str] = field(default_factory=set)
    warnings: list[Diagnostic] = field(default_factory=list)
    analysis_warnings: list[Diagnostic] = field(default_factory=list)

    def warn(self, message: str, span: Span | None, hint: str | None = None,
             notes: tuple[str, ...] = ()) -> None:
        self.warnings.append(Diagnostic(message, span, hint, tuple(notes), severity="warning"))

    def origin(self, span: Span | None) -> str | None:
        if span is None:
            return None
        name = self.program.origin_names.get(span.file, span.file)
        return f"{name}:{span.line}"


def _join(path: str, name: str) -> str:
    return f"{path}.{name}" if path else name


# ---------------------------------------------------------------------------------------------
# pass 1: instantiate (with parameter elaboration)

@dataclass
class _Scope:
    """How names resolve inside one instance of a component."""

    path: str
    comp: S.ComponentDef
    params: dict[str, str]       # local name -> global param name
    tables: dict[str, str]       # local name -> global table name
    places: dict[str, str]       # local state/var/mode name -> global place name
    ports: dict[str, str]        # port name -> node id
    composite: bool = False


def _written_suffix(n: E.Num) -> str:
    """The letters the user wrote after a literal (``mH`` in ``10mH``), which the parser keeps on
    the number (its unit word is ``H``)."""
    from ..language.ast_builder import written_suffix
    return written_suffix(n)


def _literal_value(ir: IR, value: E.Expr, unit: str | None, what: str) -> E.Expr:
    """A parameter value: a bare literal with a unit word is converted; elsewhere unit words fail."""
    if isinstance(value, E.Num) and value.unit is not None:
        try:
            converted = convert(value.value, value.unit, unit)
            if not math.isfinite(converted):
                raise UnitError(f"the value is too large in [{unit}]")
            return E.Num(converted, span=value.span)
        except UnitError as exc:
            msg = str(exc)
            written = _written_suffix(value)
            if written != value.unit:
                msg = msg.replace(f"unit '{value.unit}'", f"unit '{written}'", 1)
            ir.diags.error(f"{what}: {msg}", value.span)
            return E.Num(value.value)
    _no_unit_words(ir, value, what)
    return value


def _no_unit_words(ir: IR, value: E.Expr, what: str) -> None:
    """Unit words are allowed only as the whole value of a parameter with a declared unit."""
    for n in E.walk(value):
        if isinstance(n, E.Num) and n.unit is not None:
            ir.diags.error(f"{what}: a unit word ('{_written_suffix(n)}') is allowed only on a bare "
                           "value", n.span, "write the number without its unit (values are in the "
                           "declared unit), or give the whole value as one literal such as 10mH")


def _no_der(ir: IR, value: E.Expr, what: str, hint: str) -> None:
    """der() only in relations: an output or a guard is computed from the places at a point,
    where the derivatives are not at hand (the generated code had none and the run stopped on a
    traceback, "no code for der()")."""
    for n in E.walk(value):
        if isinstance(n, E.Call) and n.fn == "der":
            ir.diags.error(f"{what}: der() is not available here", n.span, hint)


def _resolver(ir: IR, scope: _Scope, what: str):
    """Resolve names of ``scope``; unknown dotted names are kept as places to check later."""

    def resolve(s: E.Sym) -> E.Expr | None:
        n = s.name
        if n == E.TIME:
            return None
        if n in E.CONSTANTS:
            return E.Num(E.CONSTANTS[n], span=s.span)
        if n in scope.params:
            return E.Sym(scope.params[n], s.span)
        if n in scope.tables:
            return E.Sym(scope.tables[n], s.span)
        if n in scope.places:
            return E.Sym(scope.places[n], s.span)
        head, _, tail = n.partition(".")
        if head in scope.ports:
            node = scope.ports[head]
            dom = _port(scope.comp, head).domain
            if dom not in DOMAINS:
                return E.Sym(n, s.span)  # reported once, at the port's declaration
            across, through, _, _ = DOMAINS[dom]
            if dom == "signal":
                if tail:
                    ir.diags.error(f"{what}: signal port '{head}' is a value; write '{head}', "
                                   f"not '{n}'", s.span)
                return E.Sym(node, s.span)
            if tail == across:
                return E.Sym(f"{node}.{across}", s.span)
            if tail == through:
                if scope.composite:
                    ir.diags.error(f"{what}: '{n}' is the through variable of a port of a composite "
                                   "component; it is defined only for leaf components", s.span)
                return E.Sym(f"{_join(scope.path, head)}.{through}", s.span)
            ir.diags.error(f"{what}: port '{head}' ({dom}) has variables '{across}' and "
                           f"'{through}', not '{tail or ''}'", s.span,
                           did_you_mean(tail, [across, through])
                           or f"write {head}.{across} or {head}.{through}")
            return E.Sym(n, s.span)
        full = _join(scope.path, n)
        ir.deferred.append((E.Sym(full, s.span), what, n, scope))
        return E.Sym(full, s.span)

    return resolve


def _port(comp: S.ComponentDef, name: str) -> S.Port:
    return next(p for p in comp.ports if p.name == name)


def _resolve(ir: IR, scope: _Scope, e: E.Expr, what: str) -> E.Expr:
    try:
        return E.substitute(e, _resolver(ir, scope, what))
    except E.ExprError as exc:
        ir.diags.error(f"{what}: {exc}", exc.span or getattr(e, "span", None))
        return E.ZERO


def instantiate(ir: IR) -> None:
    """Pass 1: flatten the hierarchy into places, parameters, relations and node uses."""
    prog = ir.program
    # work items: (component, path, port bindings, overrides already resolved, instance span)
    work: list[tuple[S.ComponentDef, str, dict[str, str], dict[str, tuple[E.Expr, S.Override]],
                     Span | None, tuple[str, ...], dict[str, str]]] = []
    work.append((prog.top, "", {}, {}, None, (), {}))
    _declare_tables(ir, prog.top)
    while work:
        comp, path, ports, overrides, inst_span, chain, parent_tables = work.pop()
        scope = _Scope(path, comp, {}, {}, {}, dict(ports))
        if path == "":  # a table whose declaration failed resolves too: reported once, there
            scope.tables = {name: name for name in (*ir.tables, *ir.failed_tables)}
        scope.composite = any(isinstance(s, S.Instance) for s in comp.body)
        _elaborate_params(ir, scope, overrides, inst_span, parent_tables)
        _declare_locals(ir, scope)
        body_relations = 0
        inst_names: dict[str, Span] = {}
        out_names: dict[str, Span] = {}
        for stmt in comp.body:
            if isinstance(stmt, S.Equation):
                body_relations += 1
                rel_name = _join(path, f"e{body_relations}")
                ir.spans[rel_name] = stmt.span
                modes = ()
                if stmt.modes:
                    for m in stmt.modes:
                        if m not in scope.places or ir.places.get(scope.places[m]) is not None:
                            owner = f"component '{comp.name}'" if comp.name else "the top level"
                            ir.diags.error(f"'.in {m}': {owner} has no mode '{m}'", stmt.span,
                                           did_you_mean(m, [k for k, v in scope.places.items()
                                                            if v in ir.modes]))
                    modes = tuple(scope.places.get(m, m) for m in stmt.modes)
                what = f"in {_describe(path, comp)}"
                _no_unit_words(ir, stmt.lhs, what)
                _no_unit_words(ir, stmt.rhs, what)
                ir.relations.append(Relation(rel_name, _resolve(ir, scope, stmt.lhs, what),
                                             _resolve(ir, scope, stmt.rhs, what), modes, stmt.span))
            elif isinstance(stmt, S.Fire):
                _declare_event(ir, scope, stmt)
            elif isinstance(stmt, S.Instance):
                first = inst_names.get(stmt.name)
                if first is not None:
                    ir.diags.error(f"instance name '{stmt.name}' is used twice in "
                                   f"{_describe(path, comp)}", stmt.span,
                                   "give each instance its own name",
                                   notes=(f"first used at {first}",))
                    continue
                inst_names[stmt.name] = stmt.span
                item = _bind_instance(ir, scope, stmt, chain)
                if item is not None:
                    work.append(item)
            elif isinstance(stmt, S.Output):
                if path:
                    ir.diags.error("'.output' belongs to the top level of a system", stmt.span)
                    continue
                # outputs name the result's columns, in their order: one column a name
                if stmt.name == "time":
                    ir.diags.error("an output cannot be named 'time': the result's first column "
                                   "is the time", stmt.span, "give the output another name")
                    continue
                first = out_names.get(stmt.name)
                if first is not None:
                    ir.diags.error(f"output '{stmt.name}' is defined twice", stmt.span,
                                   "give each output its own name",
                                   notes=(f"first defined at {first}",))
                    continue
                out_names[stmt.name] = stmt.span
                _no_unit_words(ir, stmt.expr, f"output '{stmt.name}'")
                _no_der(ir, stmt.expr, f"output '{stmt.name}'",
                        "an output is computed from the places at each sample: declare "
                        f"'.var d_{stmt.name}', relate it by an equation (d_{stmt.name} = "
                        f"der(...)), and output d_{stmt.name}")
                ir.outputs.append(NetOutput(stmt.name, _resolve(ir, scope, stmt.expr,
                                                                f"output '{stmt.name}'"),
                                            ir.origin(stmt.span)))
            elif isinstance(stmt, S.Analysis):
                if path:
                    ir.diags.error(f"'.{stmt.kind}' belongs to the top level of a system", stmt.span)
                    continue
                _analysis(ir, scope, stmt)
            elif isinstance(stmt, S.Metric):
                _declare_metric(ir, stmt, path)
            elif isinstance(stmt, S.TableDecl) and path:
                ir.diags.error("'.table' belongs to the top level of a system", stmt.span)
        if path:
            ir.instances.append(InstanceInfo(path, comp.name, len(ports), inst_span))


def _declare_metric(ir: IR, stmt: S.Metric, path: str) -> None:
    """A ``.metric``: at the top level, named once; its names are checked in pass 3, once every
    output is known."""
    from ..analyses.metrics import RESERVED
    if path:
        ir.diags.error("'.metric' belongs to the top level of a system", stmt.span)
        return
    first = next((m.span for m, _ in ir.metrics if m.name == stmt.name), None)
    if first is not None:
        ir.diags.error(f"metric '{stmt.name}' is defined twice", stmt.span,
                       "give each metric its own name", notes=(f"first defined at {first}",))
        return
    if stmt.name in RESERVED:
        ir.diags.error(f"a metric cannot be named '{stmt.name}': a study's table has a column "
                       "of that name", stmt.span, "give the metric another name")
        return
    _no_unit_words(ir, stmt.expr, f"metric '{stmt.name}'")
    expr = E.fold(E.substitute(stmt.expr, lambda s: E.Num(E.CONSTANTS[s.name], span=s.span)
                               if s.name in E.CONSTANTS else None))
    ir.metrics.append((stmt, NetMetric(stmt.name, expr, stmt.unit, ir.origin(stmt.span))))


def _check_metrics(ir: IR) -> None:
    """The names of each ``.metric``: the result's columns (the outputs; every place when
    there are none) inside reductions, the parameters anywhere."""
    if not ir.metrics:
        return
    from ..analyses.metrics import check
    columns = [o.name for o in ir.outputs] if ir.outputs else list(ir.places)
    for stmt, m in ir.metrics:
        for d in check(stmt.expr, columns, ir.params, ir.tables, f"metric '{m.name}'"):
            ir.diags.error(d.message, d.span or stmt.span, d.hint)


def _describe(path: str, comp: S.ComponentDef) -> str:
    return f"instance '{path}' ({comp.name})" if path else "the top level"


def _elaborate_params(ir: IR, scope: _Scope, overrides: dict[str, tuple[E.Expr, S.Override]],
                      inst_span: Span | None, parent_tables: dict[str, str]) -> None:
    comp, path = scope.comp, scope.path
    decls = comp.of_type(S.ParamDecl)
    declared = {d.name for d in decls}
    for name, (_, ov) in overrides.items():
        if name not in declared:
            listed = ", ".join(d.name for d in decls)
            # SPICE's IC=: the parameters that give a state its initial value (capacitor v0);
            # a "did you mean" offered the capacitance 'C' for it
            initials = sorted({st.init.name for st in comp.of_type(S.StateDecl)
                               if isinstance(st.init, E.Sym) and st.init.name in declared})
            spice_ic = ("SPICE's IC= is the initial value here: "
                        + " or ".join(f"'{p}'" for p in initials)) if (
                name.lower() == "ic" and initials) else None
            hint = spice_ic or did_you_mean(name, declared) or (
                f"the parameters of '{comp.name}' are {listed}" if listed else
                f"'{comp.name}' has no parameters")
            ir.diags.error(f"component '{comp.name}' has no parameter '{name}' (instance "
                           f"'{path}')", ov.span, hint)
    seen: set[str] = set()
    for d in decls:
        if d.name in seen:
            ir.diags.error(f"parameter '{d.name}' is declared twice", d.span)
            continue
        seen.add(d.name)
        gname = _join(path, d.name)
        what = f"parameter '{gname}'"
        if d.unit is not None:
            try:
                parse_unit(d.unit)
            except UnitError as exc:
                ir.diags.error(f"{what}: {exc}", d.span)
        if d.unit == TABLE_UNIT:
            # a table that cannot be bound is reported here, once: the component's uses of
            # the parameter (inside the library, often) then say nothing more
            if d.name in overrides:
                value, ov = overrides[d.name]
                if not (isinstance(value, E.Sym) and value.name in parent_tables):
                    ir.diags.error(f"{what} names a table: give a table's name", ov.span,
                                   did_you_mean(getattr(value, "name", ""), parent_tables))
                    ir.failed_tables.add(gname)
                    scope.tables[d.name] = gname
                    continue
                scope.tables[d.name] = parent_tables[value.name]
            elif isinstance(d.default, E.Sym) and d.default.name in ir.tables:
                scope.tables[d.name] = d.default.name
            else:
                ir.diags.error(f"{what} names a table and has no value", inst_span or d.span,
                               f"give it on the instance line: {d.name}=TABLE, a table declared "
                               "with '.table' at the top level")
                ir.failed_tables.add(gname)
                scope.tables[d.name] = gname
            continue
        if d.name in overrides:
            value, ov = overrides[d.name]
            span = ov.span
            value = _literal_value(ir, value, d.unit, what)
        elif d.default is not None:
            span = d.span
            value = _literal_value(ir, d.default, d.unit, what)
            value = _resolve(ir, scope, value, what)
        else:
            ir.diags.error(f"{what} has no default and no value is given", inst_span or d.span,
                           f"give it on the instance line: {d.name}=...")
            continue
        for n in E.walk(value):
            if isinstance(n, E.Sym) and n.name == E.TIME:
                ir.diags.error(f"{what} depends on time; a parameter is a constant", n.span)
        ir.params[gname] = NetParam(gname, value, d.unit, ir.origin(span))
        ir.spans[gname] = span
        ir.param_units[gname] = d.unit
        scope.params[d.name] = gname


def _declare_locals(ir: IR, scope: _Scope) -> None:
    comp, path = scope.comp, scope.path
    for stmt in comp.body:
        if isinstance(stmt, (S.StateDecl, S.VarDecl)):
            gname = _join(path, stmt.name)
            if stmt.name in scope.places or stmt.name in scope.params:
                ir.diags.error(f"'{stmt.name}' is declared twice in {_describe(path, comp)}",
                               stmt.span)
                continue
            scope.places[stmt.name] = gname
        elif isinstance(stmt, S.ModeDecl):
            if stmt.initial not in stmt.names:
                ir.diags.error(f"initial mode '{stmt.initial}' is not one of the modes "
                               f"{', '.join(stmt.names)}", stmt.span)
            for m in stmt.names:
                gname = _join(path, m)
                if m in scope.places:
                    ir.diags.error(f"'{m}' is declared twice in {_describe(path, comp)}", stmt.span)
                    continue
                scope.places[m] = gname
                ir.modes[gname] = NetMode(gname, int(m == stmt.initial), ir.origin(stmt.span))
    for stmt in comp.body:
        what = f"in {_describe(path, comp)}"
        if isinstance(stmt, S.StateDecl):
            gname = scope.places[stmt.name]
            init = _resolve(ir, scope, _literal_value(ir, stmt.init, stmt.unit, what), what)
            ir.places[gname] = NetPlace(gname, "state", init, stmt.unit, ir.origin(stmt.span))
            ir.spans[gname] = stmt.span
            ir.states.add(gname)
        elif isinstance(stmt, S.VarDecl):
            gname = scope.places[stmt.name]
            guess = (_resolve(ir, scope, _literal_value(ir, stmt.guess, stmt.unit, what), what)
                     if stmt.guess is not None else E.ZERO)
            ir.places[gname] = NetPlace(gname, "var", guess, stmt.unit, ir.origin(stmt.span))
            ir.spans[gname] = stmt.span


def _declare_event(ir: IR, scope: _Scope, stmt: S.Fire) -> None:
    comp, path = scope.comp, scope.path
    k = sum(1 for e in ir.events if e.name.startswith(_join(path, "f"))) + 1
    name = _join(path, f"f{k}")
    ok = True
    for m in stmt.inputs + stmt.outputs:
        if scope.places.get(m) not in ir.modes:
            owner = f"component '{comp.name}'" if comp.name else "the top level"
            ir.diags.error(f"'.fire': {owner} has no mode '{m}'",
                           stmt.span, did_you_mean(m, [k for k, v in scope.places.items()
                                                      if v in ir.modes]))
            ok = False
    if not ok:
        return
    what = f"guard of '.fire' in {_describe(path, comp)}"
    _no_unit_words(ir, stmt.guard, what)  # 'when time > 1ms' would silently drop its unit
    _no_der(ir, stmt.guard, what, "a guard is evaluated on the places at a point: declare "
            "'.var dx', relate it by an equation (dx = der(...)), and compare dx")
    guard = _resolve(ir, scope, stmt.guard, what)
    ir.events.append(NetEvent(name, tuple(scope.places[m] for m in stmt.inputs),
                              tuple(scope.places[m] for m in stmt.outputs), guard,
                              ir.origin(stmt.span)))


def _bind_instance(ir: IR, scope: _Scope, stmt: S.Instance, chain: tuple[str, ...]):
    prog = ir.program
    comp = prog.components.get(stmt.type_name)
    gname = _join(scope.path, stmt.name)
    if comp is None:
        ir.diags.error(f"unknown component '{stmt.type_name}' (instance '{gname}')", stmt.type_span,
                       _unknown_component_hint(stmt.type_name, prog.components))
        # its nodes miss what it would have brought (a driver, a path to ground): not reported
        ir.unbound_nodes.update(GROUND_ID if r.name == GROUND_NODE else
                                scope.ports.get(r.name) or _join(scope.path, r.name)
                                for r in stmt.nodes)
        return None
    if stmt.type_name in chain:
        key = f"cycle {stmt.span}"
        if key in ir.checked_types:
            return None  # one error per instance line, not per path that reaches it
        ir.checked_types.add(key)
        cycle = chain[chain.index(stmt.type_name):] + (stmt.type_name,)
        ir.diags.error(f"component '{stmt.type_name}' contains itself: " + " -> ".join(cycle),
                       stmt.span, f"instance '{gname}' of '{stmt.type_name}' inside "
                       f"'{scope.comp.name}' closes the loop; a hierarchy must end in leaf "
                       "components")
        return None
    _check_ports(ir, comp)
    if stmt.name in scope.places or stmt.name in scope.params:
        ir.diags.error(f"instance name '{stmt.name}' is already used in "
                       f"{_describe(scope.path, scope.comp)}", stmt.span)
    if len(stmt.nodes) > len(comp.ports):
        ir.diags.error(f"instance '{gname}': component '{comp.name}' has {len(comp.ports)} "
                       f"port{'s' if len(comp.ports) != 1 else ''} "
                       f"({', '.join(p.name for p in comp.ports)}), {len(stmt.nodes)} nodes given",
                       stmt.nodes[len(comp.ports)].span)
    bindings: dict[str, str] = {}
    flow_lines = 0
    leaf = not any(isinstance(s, S.Instance) for s in comp.body)
    for i, port in enumerate(comp.ports):
        if i < len(stmt.nodes):
            ref = stmt.nodes[i]
            node_id = GROUND_ID if ref.name == GROUND_NODE else (
                scope.ports.get(ref.name) or _join(scope.path, ref.name))
            flow_lines += 1
            node = ir.nodes.setdefault(node_id, Node(node_id, span=ref.span))
            if ref.name == GROUND_NODE:
                node.ground = True
            elif ref.name == GROUND_ID and not scope.path:
                ir.diags.error(f"node '{GROUND_ID}' is the name the ground node {GROUND_NODE} takes "
                               "in the .net", ref.span, "give the node another name")
        else:
            node_id = _join(gname, port.name)
            node = ir.nodes.setdefault(node_id, Node(node_id, span=stmt.span))
            if port.default is not None:
                what = f"the default of port '{port.name}' of component '{comp.name}'"
                node.fixed = _resolve(ir, scope, _literal_value(ir, port.default, None, what), what)
            elif not (port.domain == "signal" and port.direction == "out"):
                ir.diags.error(f"port '{port.name}' of instance '{gname}' ({comp.name}) is not "
                               "connected", stmt.span,
                               "connect it, or give the port a default in the component's "
                               f"definition ({port.name} : {port.domain} = value)")
            ref = None
        bindings[port.name] = node_id
        use = PortUse(gname, port, ref.span if ref else stmt.span)
        if leaf:
            node.uses.append(use)
        else:
            # a composite's port is its inner node: keep its domain for the connect pass
            node.composite_uses.append(use)
    overrides: dict[str, tuple[E.Expr, S.Override]] = {}
    decls = {d.name: d for d in comp.of_type(S.ParamDecl)}
    for ov in stmt.overrides:
        if ov.name in overrides:
            ir.diags.error(f"parameter '{ov.name}' given twice (instance '{gname}')", ov.span,
                           notes=(f"first given at {overrides[ov.name][1].span}",))
            continue
        decl = decls.get(ov.name)
        if decl is not None and decl.unit == TABLE_UNIT:
            overrides[ov.name] = (ov.value, ov)
            continue
        value = ov.value
        if not (isinstance(value, E.Num) and value.unit is not None):
            what = f"parameter '{gname}.{ov.name}'"
            _no_unit_words(ir, value, what)
            value = _resolve(ir, scope, value, what)
        overrides[ov.name] = (value, ov)
    parent_tables = dict(scope.tables)
    return (comp, gname, bindings, overrides, stmt.span, chain + (stmt.type_name,), parent_tables)


def _unknown_component_hint(name: str, known) -> str:
    """The library file that defines ``name`` (or a close name) and the '.include' to add; else a
    "did you mean" among the components loaded."""
    try:
        from .library import library_index
        lib = library_index()
    except (ModelError, OSError, ValueError):  # a broken installed library: no help from it
        lib = {}
    if name in lib:
        return f"'{name}' is in {lib[name]}: add .include \"{lib[name]}\""
    near = did_you_mean(name, set(known) | set(lib))
    if near is None:
        return ("no component of that name is loaded or in the library (elevesc lib lists the "
                "library); is its '.include' missing?")
    missing = [c for c in re.findall(r"'([^']*)'", near) if c in lib and c not in known]
    if missing:
        c = missing[0]
        near += f" ('{c}' is in {lib[c]}: add .include \"{lib[c]}\")"
    return near


def _check_ports(ir: IR, comp: S.ComponentDef) -> None:
    """A component's port declarations, checked once per component type."""
    if comp.name in ir.checked_types:
        return
    ir.checked_types.add(comp.name)
    seen: dict[str, Span] = {}
    for p in comp.ports:
        if p.name in seen:
            ir.diags.error(f"component '{comp.name}' declares port '{p.name}' twice", p.span,
                           notes=(f"first declared at {seen[p.name]}",))
        seen.setdefault(p.name, p.span)
        if p.domain not in DOMAINS:
            ir.diags.error(f"port '{p.name}' of component '{comp.name}' has unknown domain "
                           f"'{p.domain}'", p.span, did_you_mean(p.domain, DOMAINS)
                           or "domains: " + ", ".join(DOMAINS))
            continue
        if p.direction is not None and p.direction not in ("in", "out"):
            ir.diags.error(f"port '{p.name}' of component '{comp.name}': the direction is 'in' or "
                           f"'out', not '{p.direction}'", p.span,
                           did_you_mean(p.direction, ("in", "out")))
        elif p.domain == "signal" and p.direction is None:
            ir.diags.error(f"signal port '{p.name}' of component '{comp.name}' needs a direction: "
                           "'in' or 'out'", p.span, f"write '{p.name} : signal in' or "
                           f"'{p.name} : signal out'")
        elif p.domain != "signal" and p.direction is not None:
            ir.diags.error(f"port '{p.name}' of component '{comp.name}': only signal ports have a "
                           "direction", p.span, f"write '{p.name} : {p.domain}'")


def _declare_tables(ir: IR, top: S.ComponentDef) -> None:
    base = Path(ir.program.root).parent
    for stmt in top.of_type(S.TableDecl):
        if stmt.name in ir.tables:
            ir.diags.error(f"table '{stmt.name}' is defined twice", stmt.span,
                           notes=(f"first defined at {ir.spans.get(stmt.name)}",))
            continue
        where: list[str] = []
        spans: list[Span | None] = []
        if stmt.points:
            xs, ys = [], []
            ok = True
            for k, (px, py) in enumerate(stmt.points, start=1):
                for v in (px, py):
                    _no_unit_words(ir, v, f"table '{stmt.name}'")
                try:
                    x, y = _const(ir, px), _const(ir, py)
                except E.ExprError as exc:
                    ir.diags.error(f"table '{stmt.name}', point {k}: {exc}", exc.span or stmt.span)
                    ok = False
                    continue
                if not (math.isfinite(x) and math.isfinite(y)):
                    ir.diags.error(f"table '{stmt.name}', point {k} is not finite ({x:g}, {y:g})",
                                   getattr(px, "span", None) or stmt.span)
                    ok = False
                    continue
                xs.append(x)
                ys.append(y)
                where.append(f"point {k}")
                spans.append(getattr(px, "span", None) or stmt.span)
            if not ok:
                ir.failed_tables.add(stmt.name)
                continue
        else:
            xs, ys, where = _read_csv_table(ir, stmt, base)
            if xs is None:
                ir.failed_tables.add(stmt.name)
                continue
            spans = [stmt.span] * len(xs)
        bad = next((i for i in range(1, len(xs)) if not xs[i] > xs[i - 1]), None)
        if bad is not None:
            ir.diags.error(f"table '{stmt.name}' is not increasing in time (its x values): "
                           f"{where[bad]} has x = {E.format_number(xs[bad])} after x = "
                           f"{E.format_number(xs[bad - 1])}", spans[bad] or stmt.span,
                           "the x values of a table must increase strictly from point to point")
            ir.failed_tables.add(stmt.name)
            continue
        if len(xs) < 1:
            ir.diags.error(f"table '{stmt.name}' has no points", stmt.span)
            ir.failed_tables.add(stmt.name)
            continue
        ir.tables[stmt.name] = NetTable(stmt.name, tuple(xs), tuple(ys), ir.origin(stmt.span))
        ir.spans[stmt.name] = stmt.span


def _const(ir: IR, e: E.Expr) -> float:
    """Evaluate a compile-time constant (top-level parameters allowed)."""
    env = {}
    for name, p in ir.params.items():
        try:
            env[name] = E.evaluate(p.expr, env)
        except (E.ExprError, ArithmeticError):
            pass
    return E.evaluate(e, env)


def _read_csv_table(ir: IR, stmt: S.TableDecl, base: Path):
    """Columns ``x=`` and ``y=`` of a CSV file: (xs, ys, "row N" of each point) or Nones."""
    fail = (None, None, [])
    settings = {s.name: s for s in stmt.settings}
    allowed = TABLE_SETTINGS
    for s in stmt.settings:
        if s.name not in allowed:
            ir.diags.error(f"table '{stmt.name}': unknown setting '{s.name}'", s.span,
                           did_you_mean(s.name, allowed) or f"settings: {', '.join(allowed)}")
            return fail
    for key in ("file", "x", "y"):
        if key not in settings:
            ir.diags.error(f"table '{stmt.name}': '{key}=' is required for a table read from a "
                           "file", stmt.span, 'for instance: .table drive file="cycle.csv" x=time '
                           "y=speed")
            return fail

    def text(s: S.Setting) -> str:
        v = s.value
        return v if isinstance(v, str) else (v.name if isinstance(v, E.Sym) else E.to_text(v))

    span = stmt.span
    path = Path(text(settings["file"]))
    src_dir = Path(span.file).parent
    full = path if path.is_absolute() else src_dir / path
    try:
        if not full.is_file() and (base / path).is_file():
            note_absent(full)  # for the compile cache: a file appearing there would be read
            full = base / path
        raw = read_source(full)
    except (OSError, ValueError):  # ValueError: not UTF-8, or a NUL in the name
        ir.diags.error(f"table '{stmt.name}': cannot read CSV file '{path}'", settings["file"].span,
                       f"looked in {display_dir(src_dir)}" + (
                           f" and {display_dir(base)}" if base != src_dir else ""))
        return fail
    rows: list[tuple[int, list[str]]] = []
    for lineno, line in enumerate(raw.splitlines(), start=1):
        try:
            row = next(csv.reader([line]), [])
        except csv.Error:
            row = [line]
        if row and "".join(row).strip() and not row[0].lstrip().startswith("#"):
            rows.append((lineno, row))
    if not rows:
        ir.diags.error(f"table '{stmt.name}': CSV file '{path}' is empty", settings["file"].span)
        return fail
    header = [h.strip() for h in rows[0][1]]
    cols = []
    for key in ("x", "y"):
        col = text(settings[key])
        if col not in header:
            ir.diags.error(f"table '{stmt.name}': CSV file '{path}' has no column '{col}' "
                           f"(columns: {', '.join(header)})", settings[key].span,
                           did_you_mean(col, header))
            return fail
        cols.append(header.index(col))
    scales = []
    for key in ("xscale", "yscale"):
        if key not in settings:
            scales.append(1.0)
            continue
        if isinstance(settings[key].value, str):
            ir.diags.error(f"table '{stmt.name}': '{key}' takes a number", settings[key].span)
            return fail
        try:
            scales.append(_const(ir, settings[key].value))
        except E.ExprError as exc:
            ir.diags.error(f"table '{stmt.name}': {exc}", exc.span or settings[key].span)
            return fail
    xs, ys, where = [], [], []
    for lineno, row in rows[1:]:
        try:
            x = float(row[cols[0]]) * scales[0]
            y = float(row[cols[1]]) * scales[1]
        except (ValueError, IndexError):
            x = y = math.nan
        if not (math.isfinite(x) and math.isfinite(y)):
            ir.diags.error(f"table '{stmt.name}': row {lineno} of '{path}' is not two numbers in "
                           f"columns '{header[cols[0]]}' and '{header[cols[1]]}'", stmt.span)
            return fail
        xs.append(x)
        ys.append(y)
        where.append(f"row {lineno} of '{path}'")
    return xs, ys, where


def display_dir(p: Path) -> str:
    from ..language.parser import display_path
    return display_path(p) or "."


def _analysis(ir: IR, scope: _Scope, stmt: S.Analysis) -> None:
    """A ``.tran``, ``.options`` or ``.ac`` statement: each setting checked against its row of
    eleves_cir/compiler/settings.py (name, unit, type, least value); ``.tran start=op`` sets
    ``from_op``."""
    from .settings import of_kind
    keys = of_kind(stmt.kind)
    given: dict[str, Span] = {}
    for s in stmt.settings:
        if s.name not in keys:
            ir.diags.error(f"'.{stmt.kind}' has no setting '{s.name}'", s.span,
                           did_you_mean(s.name, keys) or f"settings: {', '.join(keys)}")
            continue
        if s.name in given:  # in one statement (SPICE's values in order count as their names)
            ir.diags.error(f"'.{stmt.kind} {s.name}' is given twice", s.span,
                           notes=(f"first given at {given[s.name]}",))
            continue
        given[s.name] = s.span
        setting = keys[s.name]
        if setting.type is str:
            # a name or names (.ac in=V1 out=vc,il): checked against the net when the analysis runs
            if isinstance(s.value, E.Sym):
                ir.analysis[s.name] = s.value.name
            elif isinstance(s.value, str) and s.value and "|" not in s.value and ";" not in s.value:
                ir.analysis[s.name] = s.value
            else:
                ir.diags.error(f"'.{stmt.kind} {s.name}' takes a name (or names separated by "
                               "commas)", s.span)
            continue
        if stmt.kind == "tran" and s.name == "start" and isinstance(s.value, E.Sym) \
                and s.value.name.lower() == "op":
            # .tran ... start=op: the run starts from the operating point (at t = 0)
            ir.analysis["from_op"] = 1.0
            continue
        if isinstance(s.value, str):
            ir.diags.error(f"'.{stmt.kind} {s.name}' takes a number", s.span)
            continue
        value = _literal_value(ir, s.value, setting.unit, f"'{s.name}'")
        try:
            v = _const(ir, _resolve(ir, scope, value, f"'{s.name}'"))
        except E.ExprError as exc:
            ir.diags.error(f"'.{stmt.kind} {s.name}': {exc}", s.span)
            continue
        low = setting.minimum
        if not math.isfinite(v) or v < low or (setting.positive and v <= low):
            ir.diags.error(f"'.{stmt.kind} {s.name}' must be "
                           + ("positive" if setting.positive and low == 0 else f">= {low:g}")
                           + f", got {v:g}", s.span)
            continue
        if setting.type is int and v != int(v):
            ir.diags.error(f"'.{stmt.kind} {s.name}' is a whole number, got {v:g}", s.span)
            continue
        ir.analysis[s.name] = v


# ---------------------------------------------------------------------------------------------
# pass 2: connect

def connect(ir: IR) -> None:
    """Pass 2: nodes become across places; physical nodes get a junction relation (KCL)."""
    for node_id, node in sorted(ir.nodes.items()):
        uses = node.uses + node.composite_uses
        if any(u.port.domain not in DOMAINS for u in uses):
            continue  # reported once, at the port's declaration
        if node.ground and _ground_domains(ir, node, uses):
            continue
        domains = {u.port.domain for u in uses}
        if len(domains) > 1:
            dom0 = uses[0].port.domain
            odd = next(u for u in uses if u.port.domain != dom0)
            same = [f"{u.instance}.{u.port.name}" for u in uses if u.port.domain == dom0]
            ir.diags.error(f"node '{node_id}' connects ports of different domains: "
                           f"{odd.instance}.{odd.port.name} is {odd.port.domain}, but "
                           f"{', '.join(same)} {'is' if len(same) == 1 else 'are'} {dom0}",
                           odd.span, "a flow line joins ports of one domain; put a component "
                           "that converts (a motor, a sensor, a controlled source) between domains",
                           notes=tuple(f"{u.instance}.{u.port.name} ({u.port.domain}) at {u.span}"
                                       for u in uses[:10]))
            continue
        if not domains:
            continue
        dom = domains.pop()
        node.domain = dom
        across, through, aunit, tunit = DOMAINS[dom]
        place = node_id if dom == "signal" else f"{node_id}.{across}"
        if place in ir.places:
            ir.diags.error(f"node '{node_id}' has the name of a variable already declared",
                           node.span, f"rename the node or the variable; the variable is declared "
                           f"at {ir.spans.get(place, '?')}")
            continue
        ir.places[place] = NetPlace(place, "signal" if dom == "signal" else "across", E.ZERO, aunit)
        if node.span is not None:
            ir.spans.setdefault(place, node.span)
        if node.ground and node.fixed is None and not _has_reference(ir, place):
            node.fixed = E.ZERO  # 0 V, and no junction law: the ground takes what flows in
        if not node.uses and node.fixed is None:
            if dom != "signal":
                names = ", ".join(f"'{u.port.name}' of instance '{u.instance}'"
                                  for u in node.composite_uses)
                ir.diags.error(f"node '{node_id}' reaches no leaf component: port {names} is "
                               "connected to nothing inside its component", node.composite_uses[0].span)
            continue
        if dom == "signal":
            drivers = [u for u in node.uses if u.port.direction == "out"]
            if node.fixed is not None:
                ir.relations.append(Relation(f"{node_id}.default", E.Sym(place), node.fixed, (),
                                             node.span))
                if drivers:
                    ir.diags.error(f"signal '{node_id}' is driven by {drivers[0].instance}."
                                   f"{drivers[0].port.name} and has a default value", drivers[0].span)
                continue
            if not drivers and node_id in ir.unbound_nodes:
                continue  # its driver may be the instance of an unknown component
            if not drivers:
                readers = ", ".join(f"{u.instance}.{u.port.name}" for u in node.uses)
                ir.diags.error(f"signal '{node_id}' has no driver (read by {readers})",
                               node.uses[0].span if node.uses else node.span,
                               "connect an output port ('signal out') to it")
            elif len(drivers) > 1:
                names = ", ".join(f"{u.instance}.{u.port.name}" for u in drivers)
                ir.diags.error(f"signal '{node_id}' is driven by several outputs: {names}",
                               drivers[1].span, "a signal net has exactly one driver",
                               notes=tuple(f"{u.instance}.{u.port.name} drives it at {u.span}"
                                           for u in drivers[:10]))
            continue
        for u in node.uses:
            tname = f"{u.instance}.{u.port.name}.{through}"
            ir.places[tname] = NetPlace(tname, "through", E.ZERO, tunit, ir.origin(u.port.span))
            ir.spans.setdefault(tname, u.span)
        if node.fixed is not None:
            rel = f"{node_id}.ground" if node.ground else f"{node_id}.default"
            ir.relations.append(Relation(rel, E.Sym(place), node.fixed, (), node.span))
            if node.span is not None:
                ir.spans.setdefault(rel, node.span)
            continue
        total: E.Expr = E.ZERO
        for u in sorted(node.uses, key=lambda u: u.instance):
            total = E.binop("+", total, E.Sym(f"{u.instance}.{u.port.name}.{through}"))
        ir.relations.append(Relation(f"{node_id}.kcl", total, E.ZERO, (), node.span))
        if node.span is not None:
            ir.spans.setdefault(f"{node_id}.kcl", node.span)
    _port_across_names(ir)


def _port_across_names(ir: IR) -> None:
    """``R1.p.v`` read from outside R1 (Modelica's spelling): the across variable of the node
    that port p of R1 is on.  A name written that way and used (it is among the names left to
    check) becomes a variable with the relation ``R1.p.v = node.v``, which the reduction
    removes; a signal port ``X1.u`` reads its net the same way."""
    wanted = {sym.name for sym, _, _, _ in ir.deferred if sym.name not in ir.places}
    if not wanted:
        return
    for name, place, unit, use in _port_across(ir):
        if name in wanted and name not in ir.places:
            ir.places[name] = NetPlace(name, "var", E.ZERO, unit, ir.origin(use.span))
            ir.relations.append(Relation(f"{name}.port", E.Sym(name), E.Sym(place), (), use.span))


def _port_across(ir: IR):
    """(``R1.p.v``, the node's place, its unit, the port's use) of every port on a node."""
    for node_id, node in sorted(ir.nodes.items()):
        if node.domain not in DOMAINS:
            continue
        across, _, aunit, _ = DOMAINS[node.domain]
        signal = node.domain == "signal"
        place = node_id if signal else f"{node_id}.{across}"
        if place not in ir.places:
            continue
        for u in node.uses + node.composite_uses:
            yield (f"{u.instance}.{u.port.name}" if signal
                   else f"{u.instance}.{u.port.name}.{across}"), place, aunit, u


def _ground_domains(ir: IR, node: Node, uses: list[PortUse]) -> bool:
    """Node 0 is the electrical ground: a port of another domain on it is an error (True)."""
    refs = {"rotational": "a 'fixed' element on a named node (F0 hub fixed)",
            "translational": "a 'velocity_source' with V=0 on a named node (F0 frame "
                             "velocity_source V=0)",
            "signal": "a named signal driven by 'signal_const' (S0 zero signal_const value=0), "
                      "or the input left open when its port has a default"}
    odd = [u for u in uses if u.port.domain != "electrical"]
    for u in odd:
        ir.diags.error(f"node {GROUND_NODE} is the electrical ground (SPICE's node 0); port "
                       f"{u.instance}.{u.port.name} is {u.port.domain}", u.span,
                       f"for a {u.port.domain} reference write {refs[u.port.domain]}")
    return bool(odd)


def _has_reference(ir: IR, place: str) -> bool:
    """A relation (in every mode) that fixes ``place`` alone: a ground element on node 0."""
    skip = set(ir.params) | set(ir.tables) | {E.TIME}
    for rel in ir.relations:
        if rel.modes:
            continue
        syms = (E.symbols(rel.lhs) | E.symbols(rel.rhs)) - skip
        if syms == {place}:
            return True
    return False


# ---------------------------------------------------------------------------------------------
# pass 3: check

def check(ir: IR) -> None:
    """Pass 3: names resolve, der() only of states, parameters evaluate, no floating node."""
    _check_names(ir)
    paths = {i.path: i for i in ir.instances}

    def where(rel: Relation) -> str:
        path = rel.name.rpartition(".")[0]
        info = paths.get(path)
        return f"instance '{path}' ({info.type_name})" if info else "the top level"

    def local(name: str, rel: Relation) -> str:
        path = rel.name.rpartition(".")[0]
        return name[len(path) + 1:] if path and name.startswith(path + ".") else name

    under_der: set[str] = set()
    for rel in ir.relations:
        for side in (rel.lhs, rel.rhs):
            for n in E.walk(side):
                if isinstance(n, E.Call) and n.fn == "der":
                    targets = E.symbols(n.args[0])
                    under_der |= targets
                    for s in sorted(targets):
                        if s in ir.places and s not in ir.states:
                            ls = local(s, rel)
                            ir.diags.error(f"der({ls}) in {where(rel)}: '{ls}' is not a state",
                                           n.span or rel.span,
                                           f"declare it with '.state {ls} = initial value'"
                                           if "." not in ls else
                                           "der() applies to a state: declare '.state x', relate "
                                           f"x = {ls}, and write der(x)")
                        elif s in ir.params:
                            ir.diags.error(f"der({local(s, rel)}) in {where(rel)}: a parameter is a "
                                           "constant, its derivative is 0", n.span or rel.span)
                if isinstance(n, E.Call) and n.fn in E.TABLE_FUNCTIONS:
                    head = n.args[0]
                    if isinstance(head, E.Sym) and head.name in ir.failed_tables:
                        continue  # reported where the table failed
                    if not (isinstance(head, E.Sym) and head.name in ir.tables):
                        ir.diags.error(f"{n.fn}(): the first argument must name a table "
                                       f"(in {where(rel)})", n.span or rel.span,
                                       did_you_mean(local(getattr(head, "name", ""), rel),
                                                    ir.tables) or
                                       "declare one with '.table NAME (x, y) ...' at the top level")
    _check_params(ir)
    for st in sorted(ir.states - under_der):
        ir.diags.error(f"state '{st}' never appears under der()", ir.spans.get(st),
                       "a state is a place whose derivative enters a relation; declare it with "
                       "'.var' if it is algebraic")
    floating_nodes(ir)
    one_port_nodes(ir)
    _missing_analysis(ir)
    _check_metrics(ir)


def one_port_nodes(ir: IR) -> None:
    """Warn on a node that one port alone touches (SPICE warns too): its junction law holds that
    port's through variable at 0, so a typo (``GND`` beside ``gnd``) silently cuts the circuit
    there.  Named with the port, and a similar node name.

    Electrical nodes are all checked.  A free mechanical end is ordinary physics (the shaft of an
    undriven wheel, a motor's shaft on a no-load test): a rotational or translational node is
    warned only when another node of its scope differs from it by case alone.  A node that an
    ``.output`` reads is taken as meant (an open-circuit voltage, a free wheel's speed).
    """
    by_scope: dict[tuple[str, str], list[str]] = {}
    for nid, node in ir.nodes.items():
        if node.domain in _THROUGH_WORDS and (node.uses or node.composite_uses):
            by_scope.setdefault((nid.rpartition(".")[0], node.domain), []).append(nid)
    read: set[str] = set()
    for out in ir.outputs:
        read |= E.symbols(out.expr)
    for nid, node in sorted(ir.nodes.items(), key=lambda kv: _span_key(kv[1].span) + (kv[0],)):
        if node.domain not in _THROUGH_WORDS or node.fixed is not None or len(node.uses) != 1:
            continue
        if f"{nid}.{DOMAINS[node.domain][0]}" in read:
            continue
        peers = [n for n in by_scope.get((nid.rpartition(".")[0], node.domain), []) if n != nid]
        if node.domain != "electrical" and not any(p.lower() == nid.lower() for p in peers):
            continue
        # the names it may have meant: nodes that more than one port touches, if there are any
        joined = [n for n in peers if len(ir.nodes[n].uses) > 1 or ir.nodes[n].fixed is not None]
        peers = [GROUND_NODE if n == GROUND_ID else n for n in joined or peers]
        # the port as the user wrote it: the outermost composite's, else the leaf's
        use = min(node.composite_uses + node.uses, key=lambda u: (u.instance.count("."), u.instance))
        port = f"{use.instance}.{use.port.name}"
        shown = GROUND_NODE if nid == GROUND_ID else nid
        what = _THROUGH_WORDS[node.domain]
        hint = did_you_mean(shown, peers)
        ir.warn(f"node '{shown}' has only one connection, port {port}: no {what} can flow "
                "through it", use.span if use.span.file == (node.span or use.span).file
                else node.span or use.span,
                hint or f"connect another port to '{shown}', or check the node's name")


def _missing_analysis(ir: IR) -> None:
    """A system without a complete '.tran' compiles and checks, and ``run`` needs --step and
    --stop: say so (a warning: the command line may give them)."""
    missing = [k for k in ("step", "stop") if k not in ir.analysis]
    if not missing:
        return
    trans = [s for s in ir.program.top.body if isinstance(s, S.Analysis) and s.kind == "tran"]
    root = ir.program.root
    if trans:
        span = trans[-1].span
        msg = f"'.tran' has no {' and no '.join(missing)}"
    else:
        lines = SourceRegistry.lines(root) or []
        last = max((k + 1 for k, ln in enumerate(lines) if ln.strip()), default=1)
        text = lines[last - 1] if 1 <= last <= len(lines) else ""
        col = len(text) - len(text.lstrip()) + 1
        span = Span(root, last, col, last, max(col + 1, len(text) + 1))
        msg = f"no '.tran' analysis in '{root}'"
    flags = " and ".join(f"--{k}" for k in missing)
    ir.analysis_warnings.append(Diagnostic(
        f"{msg}: 'elevesc run' will need {flags}", span,
        "add a line such as '.tran step=10u stop=5m' (or SPICE's '.tran 10u 5m')",
        severity="warning"))


def _check_names(ir: IR) -> None:
    """Names that resolved to no parameter, table or place: one error per written name."""
    known = set(ir.places) | set(ir.params) | set(ir.tables) | set(ir.modes) | {E.TIME}
    reported: set[tuple[str, Span | None]] = set()
    hints: set[str] | None = None  # the names to suggest, with the ports' across names
    for sym, what, written, scope in ir.deferred:
        if sym.name in known or (written, sym.span) in reported:
            continue
        reported.add((written, sym.span))
        if hints is None:  # R1.p.v for R1.q.v: only where a name is unknown
            hints = known | {name for name, _, _, _ in _port_across(ir)}
        where = what if what.startswith("in ") else f"in {what}"
        ir.diags.error(f"unknown name '{written}' {where}", sym.span,
                       did_you_mean(written, _scope_names(ir, scope, hints))
                       or (f"in a component, names are its parameters, states, variables, modes "
                           f"and port variables ({_port_vars_text(scope.comp)})"
                           if scope.path else None))


def _port_vars_text(comp: S.ComponentDef) -> str:
    out = []
    for p in comp.ports[:4]:
        across, through, _, _ = DOMAINS.get(p.domain, DOMAINS["signal"])
        out.append(p.name if p.domain == "signal" or p.domain not in DOMAINS
                   else f"{p.name}.{across}, {p.name}.{through}")
    return ", ".join(out) + (", ..." if len(comp.ports) > 4 else "") if out else "none"


def _scope_names(ir: IR, scope: _Scope, known: set[str]) -> set[str]:
    """The names one could write in ``scope``: local ones, plus global ones at the top level."""
    names = set(scope.params) | set(scope.tables) | set(scope.places) | set(E.CONSTANTS) | {E.TIME}
    for p in scope.comp.ports:
        if p.domain == "signal":
            names.add(p.name)
        elif p.domain in DOMAINS:
            across, through, _, _ = DOMAINS[p.domain]
            names |= {f"{p.name}.{across}", f"{p.name}.{through}"}
    if not scope.path:
        names |= known
    return names


def _check_params(ir: IR) -> None:
    """Every parameter evaluates to a finite number; no cycle (iterative: long chains are fine)."""
    values: dict[str, float] = {}
    state: dict[str, int] = {}  # 1: on the stack, 2: done (or failed)
    deps = {name: sorted(s for s in E.symbols(p.expr) if s in ir.params)
            for name, p in ir.params.items()}
    cycles = 0
    for root in ir.params:
        if root in state:
            continue
        stack: list[tuple[str, int]] = [(root, 0)]
        state[root] = 1
        while stack:
            name, k = stack[-1]
            if k < len(deps[name]):
                stack[-1] = (name, k + 1)
                dep = deps[name][k]
                st = state.get(dep)
                if st is None:
                    state[dep] = 1
                    stack.append((dep, 0))
                elif st == 1:
                    chain = [n for n, _ in stack]
                    chain = chain[chain.index(dep):] + [dep]
                    if cycles < 5:
                        ir.diags.error(f"parameters depend on each other: {' -> '.join(chain)}",
                                       ir.spans.get(chain[0]), "break the cycle: give one of them "
                                       "a value that does not depend on the others")
                    cycles += 1
                    for n in chain:
                        state[n] = 2
                    values.pop(dep, None)
                continue
            stack.pop()
            state[name] = 2
            if any(d not in values for d in deps[name]):
                continue  # a dependency failed: reported there
            expr = ir.params[name].expr
            try:
                v = E.evaluate(expr, {d: values[d] for d in deps[name]})
            except E.ExprError as exc:
                ir.diags.error(f"parameter '{name}': {exc}", exc.span or ir.spans.get(name))
                continue
            except (ArithmeticError, ValueError, TypeError) as exc:
                ir.diags.error(f"parameter '{name}' cannot be evaluated: {exc}",
                               getattr(expr, "span", None) or ir.spans.get(name))
                continue
            if not math.isfinite(v):
                ir.diags.error(f"parameter '{name}' evaluates to {v}",
                               getattr(expr, "span", None) or ir.spans.get(name))
                continue
            values[name] = v


def floating_nodes(ir: IR) -> None:
    """Electrical nodes with no path to a reference (a relation fixing one node's voltage).

    Nodes are joined by every relation that involves the voltages of several nodes, and by every
    leaf component (its electrical ports); a group of nodes none of which has a reference (a
    ``ground`` instance: ``p.v = 0``; an open port's default) is floating: its voltages are
    defined up to a constant, so the system is singular.
    """
    enodes = {f"{nid}.v": nid for nid, n in ir.nodes.items()
              if n.domain == "electrical" and f"{nid}.v" in ir.places}
    if not enodes:
        return
    parent = {nid: nid for nid in enodes.values()}

    def find(x: str) -> str:
        root = x
        while parent[root] != root:
            root = parent[root]
        while parent[x] != root:
            parent[x], x = root, parent[x]
        return root

    def union(a: str, b: str) -> None:
        ra, rb = find(a), find(b)
        if ra != rb:
            parent[ra] = rb

    by_instance: dict[str, str] = {}
    for nid, node in ir.nodes.items():
        if nid not in parent:
            continue
        for u in node.uses:
            first = by_instance.setdefault(u.instance, nid)
            if first != nid:
                union(first, nid)
    referenced: set[str] = set()
    for rel in ir.relations:
        if rel.name.endswith(".kcl"):
            continue
        syms = E.symbols(rel.lhs) | E.symbols(rel.rhs)
        places = {s for s in syms if s in ir.places}
        volts = [enodes[s] for s in places if s in enodes]
        if not volts:
            continue
        for v in volts[1:]:
            union(volts[0], v)
        if len(places) == 1 and len(volts) == 1:
            referenced.add(volts[0])
    groups: dict[str, list[str]] = {}
    for nid in parent:
        groups.setdefault(find(nid), []).append(nid)
    grounded = {find(n) for n in referenced}
    for root, members in sorted(groups.items(), key=lambda kv: min(kv[1])):
        if root in grounded or ir.unbound_nodes.intersection(members):
            continue  # grounded, or maybe through the instance of an unknown component
        members.sort(key=lambda n: _span_key(ir.nodes[n].span) + (n,))
        shown = ", ".join(f"'{n}'" for n in members[:10]) + (
            f" and {len(members) - 10} more" if len(members) > 10 else "")
        first = members[0]
        notes = []
        for n in members[:10]:
            ports = ", ".join(f"{u.instance}.{u.port.name}" for u in ir.nodes[n].uses[:6])
            notes.append(f"node '{n}': {ports or 'no leaf port'}")
        ir.diags.error(f"floating electrical node{'s' if len(members) > 1 else ''} {shown}: "
                       "no path to a ground or voltage reference", ir.nodes[first].span,
                       f"connect one of them to a reference, for instance 'G0 {first} ground'",
                       notes=notes)


def _span_key(span: Span | None) -> tuple:
    if span is None:
        return ("\uffff", 0, 0)
    return (span.file, span.line, span.col)


# ---------------------------------------------------------------------------------------------
# pass 4: lower

def lower(ir: IR) -> Net:
    """Pass 4: split relations into arcs (G, D), nonlinear parts (f) and sources (H·S)."""
    transitions, arcs = [], []
    is_place = ir.places.__contains__
    for rel in ir.relations:
        try:
            residual = E.binop("-", rel.lhs, rel.rhs)
            sp = E.split_relation(residual, is_place)
        except E.ExprError as exc:
            ir.diags.error(f"relation '{rel.name}': {exc}", exc.span or rel.span)
            continue
        transitions.append(NetTransition(rel.name, tuple(sorted(rel.modes)), sp.nonlinear,
                                         sp.source, ir.origin(rel.span)))
        for p, w in sp.lin.items():
            arcs.append(NetArc(rel.name, p, "lin", w))
        for p, w in sp.der.items():
            arcs.append(NetArc(rel.name, p, "der", w))
        for p in sorted(s for s in E.symbols(sp.nonlinear) if s in ir.places):
            arcs.append(NetArc(rel.name, p, "nl", None))
    from .settings import BY_NAME
    analysis = tuple((BY_NAME[k].kind, k, v) for k, v in ir.analysis.items())
    return Net(tuple(ir.params.values()), tuple(ir.tables.values()), tuple(ir.places.values()),
               tuple(ir.modes.values()), tuple(transitions), tuple(arcs), tuple(ir.events),
               tuple(ir.outputs), analysis,
               ir.program.origin_names.get(ir.program.root, ir.program.root),
               tuple(m for _, m in ir.metrics)).canonical()


def _across_word(place: str) -> str:
    """'voltage' for ``a.v``, 'speed' for ``shaft.w``: the across variable of a node, in words."""
    var = place.rpartition(".")[2]
    return {"v": "voltage", "w": "speed"}.get(var, f"'{var}'")


def square_check(ir: IR, net: Net) -> None:
    """Structural check: one relation per place in the initial marking (bipartite matching).

    Each problem is reported at a source line of the block involved (a line of the user's own
    files rather than of the library when there is one), naming its places and relations.
    """
    from ..reduction.structure import structural_issues
    lib = {f for f, o in ir.program.origin_names.items() if o.startswith("lib/")}

    def where(name: str) -> str:
        sp = ir.spans.get(name)
        return f"  ({sp})" if sp is not None else ""

    inst_span = {i.path: i.span for i in ir.instances if i.span is not None}

    def pick(names: list[str]) -> Span | None:
        spans = [ir.spans[n] for n in names if n in ir.spans]
        own = [sp for sp in spans if sp.file not in lib]
        if not own:  # a library's line: the line of the instance it belongs to, outermost first
            for n in names:
                parts = n.split(".")
                own += [inst_span[p] for p in (".".join(parts[:k]) for k in range(1, len(parts)))
                        if p in inst_span and inst_span[p].file not in lib][:1]
        return min(own or spans, key=_span_key, default=None)

    kind = {p.name: p.kind for p in net.places}
    for issue in structural_issues(net):
        places = [net.places[j].name for j in issue.places]
        rels = [net.transitions[i].name for i in issue.relations]
        if issue.kind == "under":
            free = [net.places[j].name for j in issue.free_places]
            if not free:
                ir.diags.error(issue.message, Span(ir.program.root, 1, 1),
                               "a system needs instances of components (or equations)")
                continue
            msg = (f"{issue.message}: {', '.join(free[:8])}" + (" ..." if len(free) > 8 else ""))
            notes = [f"place {n}{where(n)}" for n in free[:12]]
            others = [n for n in rels if n not in free]
            if others:
                notes.append(f"{len(rels)} relation(s) share these places: " + ", ".join(
                    f"{n}{where(n)}" for n in others[:8]) + (" ..." if len(others) > 8 else ""))
            span = pick(free) or pick(places) or pick(rels)
            hint = ("every place needs a relation that determines it: add the missing equation, "
                    "or remove the variable")
            nodes = [n.rpartition(".")[0] for n in free if kind.get(n) == "across"]
            if nodes:
                hint = (f"nothing fixes the {_across_word(free[0])} of node(s) "
                        f"{', '.join(map(repr, nodes[:6]))}: every element on it imposes its "
                        "through variable (current sources in series, or alone on a node, do); "
                        "connect an element that takes it from the node's own value (a "
                        "resistance, a capacitance, a damper) or a source of the across variable")
        else:
            free = [net.transitions[i].name for i in issue.free_relations]
            msg = (f"{issue.message}: {', '.join(free[:8])}" + (" ..." if len(free) > 8 else ""))
            block = sorted(set(rels) - set(free))
            notes = [f"relation {n}{where(n)}" for n in free[:12]]
            if block:
                notes.append("competing with: " + ", ".join(f"{n}{where(n)}" for n in block[:8])
                             + (" ..." if len(block) > 8 else ""))
            if places:
                notes.append(f"for the place(s) {', '.join(places[:12])}"
                             + (" ..." if len(places) > 12 else ""))
            span = pick(free) or pick(rels)
            hint = ("these relations determine the same places twice: remove one, or turn a "
                    "variable into a parameter")
            across = [n for n in places if kind.get(n) == "across"]
            if across and len(across) == len(places):
                imposing = sorted({n.rpartition(".")[0] for n in rels if "." in n
                                   and not n.endswith((".kcl", ".ground", ".default"))})
                hint = (f"the {_across_word(across[0])} of node(s) "
                        f"{', '.join(repr(n.rpartition('.')[0]) for n in across[:6])} is imposed "
                        f"more than once, by {', '.join(imposing[:6])}: a loop of elements that "
                        "each impose it (ideal voltage sources in parallel, two speed sources "
                        "on one shaft); put a resistance in series with one, or remove one")
        ir.diags.error(msg, span or Span(ir.program.root, 1, 1), hint, notes=notes)


PASSES = (("instantiate", instantiate), ("connect", connect), ("check", check))


@contextlib.contextmanager
def _gc_paused():
    """The parser and the passes build millions of small objects and free few of them before the
    end: the cyclic garbage collector would only rescan them, more often the larger the net
    (with it, compile time grew as N^1.07 from 1,250 to 10,000 components, parsing included;
    without, N^1.00). It is switched back on as it was, whatever happens."""
    was_enabled = gc.isenabled()
    gc.disable()
    try:
        yield
    finally:
        if was_enabled:
            gc.enable()


def compile_program(prog: Program) -> Compiled:
    """Run the compiler's passes on a parsed program and lower it to a net."""
    with _gc_paused():
        ir = IR(prog)
        for _name, run in PASSES:
            run(ir)
        ir.diags.sort()
        ir.diags.raise_if_any()
        net = lower(ir)
        ir.diags.raise_if_any()
        square_check(ir, net)
        ir.diags.raise_if_any()
        return Compiled(net, tuple(sorted(ir.instances, key=lambda i: i.path)),
                        tuple(ir.warnings), tuple(ir.analysis_warnings))


def compile_file(path: str | Path, search_path: list[Path] | None = None) -> Compiled:
    """Parse and compile a ``.cir`` file (and its includes) to a net.

    Always compiles: this Python API uses no cache, so a library user or a test sees every
    pass run.  The command line goes through :func:`eleves_cir.compiler.cache.compile_cached`,
    which loads the result of an earlier compile of the same files instead."""
    with _gc_paused():
        return compile_program(load_program(path, search_path))


__all__ = ["compile_file", "compile_program", "Compiled", "InstanceInfo", "ModelError", "DOMAINS"]
