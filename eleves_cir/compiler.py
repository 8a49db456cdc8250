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

import csv
import math
from dataclasses import dataclass, field
from pathlib import Path

from . import expr as E
from . import syntax as S
from .errors import DiagnosticBag, ModelError, Span, did_you_mean
from .net import Net, NetArc, NetEvent, NetMode, NetOutput, NetParam, NetPlace, NetTable, NetTransition
from .parser import Program, load_program
from .units import TABLE_UNIT, UnitError, convert, parse_unit

# domain -> (across name, through name, across unit, through unit); power = across x through
DOMAINS: dict[str, tuple[str, str | None, str, str | None]] = {
    "electrical": ("v", "i", "V", "A"),
    "rotational": ("w", "tau", "rad/s", "N*m"),
    "translational": ("v", "f", "m/s", "N"),
    "signal": ("", None, "1", None),
}
ANALYSIS_KEYS = {"step": "s", "stop": "s", "interval": "s", "start": "s"}
OPTION_KEYS = ("damp_steps", "rtol", "atol", "max_newton", "max_firings", "newton_tol")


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


@dataclass
class Relation:
    name: str
    lhs: E.Expr
    rhs: E.Expr
    modes: tuple[str, ...]
    span: Span | None


@dataclass
class InstanceInfo:
    path: str
    type_name: str
    flow_lines: int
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
    instances: list[InstanceInfo] = field(default_factory=list)
    deferred: list[tuple[E.Expr, str]] = field(default_factory=list)  # (expr, what) to check
    diags: DiagnosticBag = field(default_factory=DiagnosticBag)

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


def _literal_value(ir: IR, value: E.Expr, unit: str | None, what: str) -> E.Expr:
    """A parameter value: a bare literal with a unit word is converted; elsewhere unit words fail."""
    if isinstance(value, E.Num) and value.unit is not None:
        try:
            return E.Num(convert(value.value, value.unit, unit), span=value.span)
        except UnitError as exc:
            ir.diags.error(f"{what}: {exc}", value.span)
            return E.Num(value.value)
    for n in E.walk(value):
        if isinstance(n, E.Num) and n.unit is not None:
            ir.diags.error(f"{what}: a unit word ('{n.unit}') is allowed only on a bare value",
                           n.span, "write the number without its unit, or the whole value as "
                           "one literal")
    return value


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
            across, through, _, _ = DOMAINS.get(dom, DOMAINS["signal"])
            if dom == "signal":
                if tail:
                    ir.diags.error(f"{what}: signal port '{head}' is a value; write '{head}'", s.span)
                return E.Sym(node, s.span)
            if tail == across:
                return E.Sym(f"{node}.{across}", s.span)
            if tail == through:
                if scope.composite:
                    ir.diags.error(f"{what}: '{n}' is the through variable of a port of a composite "
                                   "component; it is defined only for leaf components", s.span)
                return E.Sym(f"{_join(scope.path, head)}.{through}", s.span)
            ir.diags.error(f"{what}: port '{head}' ({dom}) has variables '{across}' and "
                           f"'{through}', not '{tail}'", s.span,
                           did_you_mean(tail, [across, through]))
            return E.Sym(n, s.span)
        full = _join(scope.path, n)
        ir.deferred.append((E.Sym(full, s.span), what))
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
        if path == "":
            scope.tables = {name: name for name in ir.tables}
        scope.composite = any(isinstance(s, S.Instance) for s in comp.body)
        _elaborate_params(ir, scope, overrides, inst_span, parent_tables)
        _declare_locals(ir, scope)
        body_relations = 0
        for stmt in comp.body:
            if isinstance(stmt, S.Equation):
                body_relations += 1
                rel_name = _join(path, f"e{body_relations}")
                modes = ()
                if stmt.modes:
                    for m in stmt.modes:
                        if m not in scope.places or ir.places.get(scope.places[m]) is not None:
                            ir.diags.error(f"'.in {m}': component '{comp.name or 'top level'}' "
                                           f"has no mode '{m}'", stmt.span,
                                           did_you_mean(m, [k for k, v in scope.places.items()
                                                            if v in ir.modes]))
                    modes = tuple(scope.places.get(m, m) for m in stmt.modes)
                what = f"in {_describe(path, comp)}"
                ir.relations.append(Relation(rel_name, _resolve(ir, scope, stmt.lhs, what),
                                             _resolve(ir, scope, stmt.rhs, what), modes, stmt.span))
            elif isinstance(stmt, S.Fire):
                _declare_event(ir, scope, stmt)
            elif isinstance(stmt, S.Instance):
                item = _bind_instance(ir, scope, stmt, chain)
                if item is not None:
                    work.append(item)
            elif isinstance(stmt, S.Output):
                if path:
                    ir.diags.error("'.output' belongs to the top level of a system", stmt.span)
                    continue
                ir.outputs.append(NetOutput(stmt.name, _resolve(ir, scope, stmt.expr,
                                                                f"output '{stmt.name}'"),
                                            ir.origin(stmt.span)))
            elif isinstance(stmt, S.Analysis):
                if path:
                    ir.diags.error(f"'.{stmt.kind}' belongs to the top level of a system", stmt.span)
                    continue
                _analysis(ir, scope, stmt)
            elif isinstance(stmt, S.TableDecl) and path:
                ir.diags.error("'.table' belongs to the top level of a system", stmt.span)
        if path:
            ir.instances.append(InstanceInfo(path, comp.name, len(ports), inst_span))


def _describe(path: str, comp: S.ComponentDef) -> str:
    return f"instance '{path}' ({comp.name})" if path else "the top level"


def _elaborate_params(ir: IR, scope: _Scope, overrides: dict[str, tuple[E.Expr, S.Override]],
                      inst_span: Span | None, parent_tables: dict[str, str]) -> None:
    comp, path = scope.comp, scope.path
    decls = comp.of_type(S.ParamDecl)
    declared = {d.name for d in decls}
    for name, (_, ov) in overrides.items():
        if name not in declared:
            ir.diags.error(f"component '{comp.name}' has no parameter '{name}' (instance "
                           f"'{path}')", ov.span, did_you_mean(name, declared))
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
            if d.name in overrides:
                value, ov = overrides[d.name]
                if not (isinstance(value, E.Sym) and value.name in parent_tables):
                    ir.diags.error(f"{what} names a table: give a table's name", ov.span,
                                   did_you_mean(getattr(value, "name", ""), parent_tables))
                    continue
                scope.tables[d.name] = parent_tables[value.name]
            elif isinstance(d.default, E.Sym) and d.default.name in ir.tables:
                scope.tables[d.name] = d.default.name
            else:
                ir.diags.error(f"{what} names a table and has no value", inst_span or d.span)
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
            ir.states.add(gname)
        elif isinstance(stmt, S.VarDecl):
            gname = scope.places[stmt.name]
            guess = (_resolve(ir, scope, _literal_value(ir, stmt.guess, stmt.unit, what), what)
                     if stmt.guess is not None else E.ZERO)
            ir.places[gname] = NetPlace(gname, "var", guess, stmt.unit, ir.origin(stmt.span))


def _declare_event(ir: IR, scope: _Scope, stmt: S.Fire) -> None:
    comp, path = scope.comp, scope.path
    k = sum(1 for e in ir.events if e.name.startswith(_join(path, "f"))) + 1
    name = _join(path, f"f{k}")
    ok = True
    for m in stmt.inputs + stmt.outputs:
        if scope.places.get(m) not in ir.modes:
            ir.diags.error(f"'.fire': component '{comp.name or 'top level'}' has no mode '{m}'",
                           stmt.span, did_you_mean(m, [k for k, v in scope.places.items()
                                                      if v in ir.modes]))
            ok = False
    if not ok:
        return
    guard = _resolve(ir, scope, stmt.guard, f"guard of '.fire' in {_describe(path, comp)}")
    ir.events.append(NetEvent(name, tuple(scope.places[m] for m in stmt.inputs),
                              tuple(scope.places[m] for m in stmt.outputs), guard,
                              ir.origin(stmt.span)))


def _bind_instance(ir: IR, scope: _Scope, stmt: S.Instance, chain: tuple[str, ...]):
    prog = ir.program
    comp = prog.components.get(stmt.type_name)
    gname = _join(scope.path, stmt.name)
    if comp is None:
        ir.diags.error(f"unknown component '{stmt.type_name}' (instance '{gname}')", stmt.type_span,
                       did_you_mean(stmt.type_name, prog.components) or
                       "is its '.include' missing?")
        return None
    if stmt.type_name in chain:
        ir.diags.error(f"component '{stmt.type_name}' contains itself: "
                       + " -> ".join(chain + (stmt.type_name,)), stmt.span)
        return None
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
            node_id = scope.ports.get(ref.name) or _join(scope.path, ref.name)
            flow_lines += 1
            node = ir.nodes.setdefault(node_id, Node(node_id, span=ref.span))
        else:
            node_id = _join(gname, port.name)
            node = ir.nodes.setdefault(node_id, Node(node_id, span=stmt.span))
            if port.default is not None:
                node.fixed = _resolve(ir, scope, _literal_value(ir, port.default, None, "port default"),
                                      "port default")
            elif not (port.domain == "signal" and port.direction == "out"):
                ir.diags.error(f"port '{port.name}' of instance '{gname}' ({comp.name}) is not "
                               "connected", stmt.span,
                               "connect it, or give the port a default in the component's "
                               f"definition ({port.name} : {port.domain} = value)")
            ref = None
        bindings[port.name] = node_id
        if leaf:
            node.uses.append(PortUse(gname, port, ref.span if ref else stmt.span))
        elif port.domain != "signal" or True:
            # a composite's port is its inner node; record the domain for the check pass
            node.uses.append(PortUse(gname, port, ref.span if ref else stmt.span)) if False else None
            if node.domain is None:
                node.domain = port.domain
    overrides: dict[str, tuple[E.Expr, S.Override]] = {}
    for ov in stmt.overrides:
        if ov.name in overrides:
            ir.diags.error(f"parameter '{ov.name}' given twice", ov.span)
        decl = next((d for d in comp.of_type(S.ParamDecl) if d.name == ov.name), None)
        if decl is not None and decl.unit == TABLE_UNIT:
            overrides[ov.name] = (ov.value, ov)
            continue
        value = ov.value
        if not (isinstance(value, E.Num) and value.unit is not None):
            value = _resolve(ir, scope, value, f"parameter '{gname}.{ov.name}'")
        overrides[ov.name] = (value, ov)
    parent_tables = dict(scope.tables)
    return (comp, gname, bindings, overrides, stmt.span, chain + (stmt.type_name,), parent_tables)


def _declare_tables(ir: IR, top: S.ComponentDef) -> None:
    base = Path(ir.program.root).parent
    for stmt in top.of_type(S.TableDecl):
        if stmt.name in ir.tables:
            ir.diags.error(f"table '{stmt.name}' is defined twice", stmt.span)
            continue
        if stmt.points:
            xs, ys = [], []
            for px, py in stmt.points:
                try:
                    xs.append(_const(ir, px))
                    ys.append(_const(ir, py))
                except E.ExprError as exc:
                    ir.diags.error(f"table '{stmt.name}': {exc}", exc.span or stmt.span)
                    return
        else:
            xs, ys = _read_csv_table(ir, stmt, base)
            if xs is None:
                continue
        bad = next((i for i in range(1, len(xs)) if not xs[i] > xs[i - 1]), None)
        if bad is not None:
            ir.diags.error(f"table '{stmt.name}' is not increasing in x: point {bad + 1} "
                           f"(x = {E.format_number(xs[bad])}) does not follow x = "
                           f"{E.format_number(xs[bad - 1])}", stmt.span)
            continue
        if len(xs) < 1:
            ir.diags.error(f"table '{stmt.name}' has no points", stmt.span)
            continue
        ir.tables[stmt.name] = NetTable(stmt.name, tuple(xs), tuple(ys), ir.origin(stmt.span))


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
    settings = {s.name: s for s in stmt.settings}
    allowed = ("file", "x", "y", "xscale", "yscale")
    for s in stmt.settings:
        if s.name not in allowed:
            ir.diags.error(f"table '{stmt.name}': unknown setting '{s.name}'", s.span,
                           did_you_mean(s.name, allowed))
            return None, None
    for key in ("file", "x", "y"):
        if key not in settings:
            ir.diags.error(f"table '{stmt.name}': '{key}=' is required for a table read from a "
                           "file", stmt.span)
            return None, None

    def text(s: S.Setting) -> str:
        v = s.value
        return v if isinstance(v, str) else (v.name if isinstance(v, E.Sym) else E.to_text(v))

    span = stmt.span
    path = Path(text(settings["file"]))
    src_dir = Path(span.file).parent
    full = path if path.is_absolute() else src_dir / path
    if not full.is_file() and (base / path).is_file():
        full = base / path
    try:
        rows = list(csv.reader(full.read_text(encoding="utf-8").splitlines()))
    except OSError:
        ir.diags.error(f"table '{stmt.name}': cannot read CSV file '{path}'", settings["file"].span)
        return None, None
    rows = [r for r in rows if r and not r[0].lstrip().startswith("#")]
    if not rows:
        ir.diags.error(f"table '{stmt.name}': CSV file '{path}' is empty", settings["file"].span)
        return None, None
    header = [h.strip() for h in rows[0]]
    cols = []
    for key in ("x", "y"):
        col = text(settings[key])
        if col not in header:
            ir.diags.error(f"table '{stmt.name}': CSV file '{path}' has no column '{col}' "
                           f"(columns: {', '.join(header)})", settings[key].span,
                           did_you_mean(col, header))
            return None, None
        cols.append(header.index(col))
    scales = []
    for key in ("xscale", "yscale"):
        if key in settings and not isinstance(settings[key].value, str):
            try:
                scales.append(_const(ir, settings[key].value))
            except E.ExprError as exc:
                ir.diags.error(f"table '{stmt.name}': {exc}", settings[key].span)
                return None, None
        else:
            scales.append(1.0)
    xs, ys = [], []
    for k, row in enumerate(rows[1:], start=2):
        try:
            xs.append(float(row[cols[0]]) * scales[0])
            ys.append(float(row[cols[1]]) * scales[1])
        except (ValueError, IndexError):
            ir.diags.error(f"table '{stmt.name}': row {k} of '{path}' is not two numbers in columns "
                           f"'{header[cols[0]]}' and '{header[cols[1]]}'", stmt.span)
            return None, None
    return xs, ys


def _analysis(ir: IR, scope: _Scope, stmt: S.Analysis) -> None:
    keys = ANALYSIS_KEYS if stmt.kind == "tran" else OPTION_KEYS
    for s in stmt.settings:
        if s.name not in keys:
            ir.diags.error(f"'.{stmt.kind}' has no setting '{s.name}'", s.span,
                           did_you_mean(s.name, keys) or f"settings: {', '.join(keys)}")
            continue
        if isinstance(s.value, str):
            ir.diags.error(f"'.{stmt.kind} {s.name}' takes a number", s.span)
            continue
        value = _literal_value(ir, s.value, ANALYSIS_KEYS.get(s.name), f"'{s.name}'")
        try:
            v = _const(ir, _resolve(ir, scope, value, f"'{s.name}'"))
        except E.ExprError as exc:
            ir.diags.error(f"'.{stmt.kind} {s.name}': {exc}", s.span)
            continue
        if not math.isfinite(v) or (v <= 0 and s.name not in ("start", "damp_steps")):
            ir.diags.error(f"'.{stmt.kind} {s.name}' must be positive, got {v:g}", s.span)
            continue
        ir.analysis[s.name] = v


# ---------------------------------------------------------------------------------------------
# pass 2: connect

def connect(ir: IR) -> None:
    """Pass 2: nodes become across places; physical nodes get a junction relation (KCL)."""
    for node_id, node in sorted(ir.nodes.items()):
        domains = {u.port.domain for u in node.uses}
        if node.domain is not None:
            domains.add(node.domain)
        unknown = [u for u in node.uses if u.port.domain not in DOMAINS]
        for u in unknown:
            ir.diags.error(f"port '{u.port.name}' of '{u.instance}' has unknown domain "
                           f"'{u.port.domain}'", u.port.span, did_you_mean(u.port.domain, DOMAINS))
        if unknown:
            continue
        if len(domains) > 1:
            desc = "; ".join(f"{u.instance}.{u.port.name} is {u.port.domain}" for u in node.uses)
            ir.diags.error(f"node '{node_id}' connects ports of different domains: {desc}",
                           node.span)
            continue
        if not domains:
            continue
        dom = domains.pop()
        node.domain = dom
        across, through, aunit, tunit = DOMAINS[dom]
        place = node_id if dom == "signal" else f"{node_id}.{across}"
        if place in ir.places:
            ir.diags.error(f"node '{node_id}' has the name of a variable already declared", node.span)
            continue
        ir.places[place] = NetPlace(place, "signal" if dom == "signal" else "across", E.ZERO, aunit)
        if dom == "signal":
            for u in node.uses:
                if u.port.direction not in ("in", "out"):
                    ir.diags.error(f"signal port '{u.port.name}' of '{u.instance}' needs a "
                                   "direction: 'in' or 'out'", u.port.span)
            drivers = [u for u in node.uses if u.port.direction == "out"]
            if node.fixed is not None:
                ir.relations.append(Relation(f"{node_id}.default", E.Sym(place), node.fixed, (),
                                             node.span))
                drivers.append(None)  # type: ignore[arg-type]
            if not drivers:
                readers = ", ".join(f"{u.instance}.{u.port.name}" for u in node.uses)
                ir.diags.error(f"signal '{node_id}' has no driver (read by {readers})", node.span,
                               "connect an output port to it")
            elif len(drivers) > 1:
                names = ", ".join(f"{u.instance}.{u.port.name}" for u in drivers if u is not None)
                ir.diags.error(f"signal '{node_id}' is driven by several outputs: {names}",
                               node.span)
            continue
        for u in node.uses:
            tname = f"{u.instance}.{u.port.name}.{through}"
            ir.places[tname] = NetPlace(tname, "through", E.ZERO, tunit, ir.origin(u.port.span))
        if node.fixed is not None:
            ir.relations.append(Relation(f"{node_id}.default", E.Sym(place), node.fixed, (), node.span))
            continue
        total: E.Expr = E.ZERO
        for u in sorted(node.uses, key=lambda u: u.instance):
            total = E.binop("+", total, E.Sym(f"{u.instance}.{u.port.name}.{through}"))
        ir.relations.append(Relation(f"{node_id}.kcl", total, E.ZERO, (), node.span))


# ---------------------------------------------------------------------------------------------
# pass 3: check

def check(ir: IR) -> None:
    """Pass 3: names resolve, der() only of states, the system is square (matching)."""
    known = set(ir.places) | set(ir.params) | set(ir.tables) | set(ir.modes) | {E.TIME}
    reported: set[tuple[str, Span | None]] = set()
    for sym, what in ir.deferred:
        if sym.name not in known and (sym.name, sym.span) not in reported:
            reported.add((sym.name, sym.span))
            local = sym.name.rsplit(".", 1)[-1]
            ir.diags.error(f"{what}: unknown name '{sym.name.split('.', 1)[-1] if False else local}'"
                           if "." not in sym.name.split(".", 1)[-1] else
                           f"{what}: unknown name '{sym.name}'", sym.span,
                           did_you_mean(sym.name, known) or did_you_mean(local, {k.rsplit('.', 1)[-1]
                                                                                  for k in known}))
    for rel in ir.relations:
        for side in (rel.lhs, rel.rhs):
            for n in E.walk(side):
                if isinstance(n, E.Call) and n.fn == "der":
                    for s in E.symbols(n.args[0]):
                        if s in ir.places and s not in ir.states:
                            ir.diags.error(f"der({s}): '{s}' is not a state; declare it with "
                                           "'.state'", n.span or rel.span)
                if isinstance(n, E.Call) and n.fn in E.TABLE_FUNCTIONS:
                    head = n.args[0]
                    if not (isinstance(head, E.Sym) and head.name in ir.tables):
                        ir.diags.error(f"{n.fn}(): the first argument must name a table",
                                       n.span or rel.span, did_you_mean(getattr(head, "name", ""),
                                                                        ir.tables))
    for name in ir.params:
        try:
            _param_value(ir, name, {}, ())
        except E.ExprError as exc:
            ir.diags.error(f"parameter '{name}': {exc}", exc.span)
        except _ParamCycle as exc:
            ir.diags.error(f"parameters depend on each other: {' -> '.join(exc.chain)}", None)
            break
    for st in ir.states:
        if not any(st in E.der_targets(r.lhs) | E.der_targets(r.rhs) for r in ir.relations):
            p = ir.places[st]
            ir.diags.error(f"state '{st}' never appears under der()", None,
                           f"declared at {p.origin}; declare it with '.var' if it is algebraic")


class _ParamCycle(Exception):
    def __init__(self, chain):
        self.chain = chain


def _param_value(ir: IR, name: str, cache: dict[str, float], chain: tuple[str, ...]) -> float:
    if name in cache:
        return cache[name]
    if name in chain:
        raise _ParamCycle(chain + (name,))
    env = {}
    for s in E.symbols(ir.params[name].expr):
        if s in ir.params:
            env[s] = _param_value(ir, s, cache, chain + (name,))
    value = E.evaluate(ir.params[name].expr, env)
    if not math.isfinite(value):
        raise E.ExprError(f"evaluates to {value}", ir.params[name].expr.span
                          if hasattr(ir.params[name].expr, "span") else None)
    cache[name] = value
    return value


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
        for p in sorted(E.symbols(sp.nonlinear) & set(ir.places)):
            arcs.append(NetArc(rel.name, p, "nl", None))
    analysis = dict(ir.analysis)
    return Net(tuple(ir.params.values()), tuple(ir.tables.values()), tuple(ir.places.values()),
               tuple(ir.modes.values()), tuple(transitions), tuple(arcs), tuple(ir.events),
               tuple(ir.outputs), tuple(analysis.items()),
               ir.program.origin_names.get(ir.program.root, ir.program.root)).canonical()


def square_check(ir: IR, net: Net) -> None:
    """Structural check: one relation per place in the initial marking (bipartite matching)."""
    from .structure import structural_problems
    for msg, notes in structural_problems(net):
        ir.diags.error(msg, None, notes=notes)


PASSES = (("instantiate", instantiate), ("connect", connect), ("check", check))


@dataclass(frozen=True)
class Compiled:
    """The compiler's result: the net, and the per-instance statistics for ``--stats``."""

    net: Net
    instances: tuple[InstanceInfo, ...]


def compile_program(prog: Program) -> Compiled:
    ir = IR(prog)
    for _name, run in PASSES:
        run(ir)
    ir.diags.raise_if_any()
    net = lower(ir)
    ir.diags.raise_if_any()
    square_check(ir, net)
    ir.diags.raise_if_any()
    return Compiled(net, tuple(sorted(ir.instances, key=lambda i: i.path)))


def compile_file(path: str | Path, search_path: list[Path] | None = None) -> Compiled:
    """Parse and compile a ``.cir`` file (and its includes) to a net."""
    return compile_program(load_program(path, search_path))


__all__ = ["compile_file", "compile_program", "Compiled", "ModelError", "DOMAINS"]
