"""Stage 3: the flattened net (``.net``): its dataclasses, canonical writer and reader.

A ``.net`` is plain text, one fact a line, in sections::

    eleves-net 2
    [params]       NAME | EXPR | UNIT                     ; origin
    [tables]       NAME | X | Y                            (one point a line)
    [places]       NAME | KIND | INIT | UNIT                ; origin
    [modes]        NAME | TOKENS                           ; origin
    [transitions]  NAME | MODES | NONLINEAR | SOURCE       ; origin
    [arcs]         TRANSITION | PLACE | lin|der|nl | WEIGHT
    [events]       NAME | INPUTS | OUTPUTS | GUARD         ; origin   (after a '*' line: how the
                   run will place their instants)
    [outputs]      NAME | EXPR                             ; origin
    [analysis]     KIND | KEY | VALUE                       (KIND: tran, options or ac)
    [metrics]      NAME | EXPR | UNIT                      ; origin   (only when there are any)

Transition i reads: Σ lin·I + Σ der·I' + NONLINEAR(I, t) = SOURCE(t)  (the paper's G·I = H·S;
the arc weights are G and D, SOURCE is the row of H·S).  MODES is ``*`` (always) or the mode
places, comma separated, in which the relation holds.  Every section but ``[outputs]`` is sorted by
name and numbers have one text form, so the file is canonical: independent of the order of
instances, parameters and equations, and a change of one parameter changes the lines that carry it.
The ``; origin`` field names the source file and line.

``[outputs]`` keeps the order of the ``.output`` lines (with ``.include`` expanded where it
stands): that order is the order of the result's columns after ``time``, which a user chose, so it
is a fact of the model and belongs in the file that a run reads.  It is still canonical: one
source gives one text.  An ``ORDER`` field on sorted lines was the other way; it was not taken
because one output added at the top would renumber, and so change, every output line, where the
declared order changes one line, and moving two outputs shows as exactly that move.  Older files,
written sorted, read as before (their columns come out sorted, as they always did).  Output names
are unique and never ``time``.

``[metrics]`` holds the ``.metric`` lines: figures of merit computed from a run's result
(eleves_cir/analyses/metrics.py), in their declared order (the columns of a study's table, as the
outputs are the columns of a result).  The section is written only when a net has metrics, so a
net without any has the text it had before metrics existed, and a reader of format 2 that knows
no metrics still reads it; the format's version is unchanged (2).
"""

from __future__ import annotations

import contextlib
import math
import os
import stat
import tempfile
from dataclasses import dataclass, field
from pathlib import Path

from .errors import ModelError, Span
from .language import expr as E

FORMAT = "eleves-net"
VERSION = 2  # 2: [analysis] lines carry their kind (tran, options); version 1 is still read
PLACE_KINDS = ("across", "through", "state", "var", "signal")
ARC_KINDS = ("lin", "der", "nl")


@dataclass(frozen=True)
class NetParam:
    name: str
    expr: E.Expr
    unit: str | None = None
    origin: str | None = None


@dataclass(frozen=True)
class NetTable:
    name: str
    xs: tuple[float, ...]
    ys: tuple[float, ...]
    origin: str | None = None


@dataclass(frozen=True)
class NetPlace:
    """A scalar variable; ``init`` is a state's initial value or a variable's first guess."""

    name: str
    kind: str
    init: E.Expr = E.ZERO
    unit: str | None = None
    origin: str | None = None


@dataclass(frozen=True)
class NetMode:
    name: str
    tokens: int
    origin: str | None = None


@dataclass(frozen=True)
class NetTransition:
    name: str
    modes: tuple[str, ...]  # empty: holds in every marking
    nonlinear: E.Expr
    source: E.Expr
    origin: str | None = None


@dataclass(frozen=True)
class NetArc:
    transition: str
    place: str
    kind: str
    weight: E.Expr | None = None


@dataclass(frozen=True)
class NetEvent:
    """A discrete transition: fires when its inputs are marked and its guard is true."""

    name: str
    inputs: tuple[str, ...]
    outputs: tuple[str, ...]
    guard: E.Expr
    origin: str | None = None


@dataclass(frozen=True)
class NetOutput:
    name: str
    expr: E.Expr
    origin: str | None = None


@dataclass(frozen=True)
class NetMetric:
    """A ``.metric``: ``expr`` over the result's columns, with reductions (``final(vx)``)."""

    name: str
    expr: E.Expr
    unit: str | None = None
    origin: str | None = None


@dataclass(frozen=True)
class Net:
    """The global net G·I + D·I' + f(I, t) = H·S(t) with its discrete part."""

    params: tuple[NetParam, ...] = ()
    tables: tuple[NetTable, ...] = ()
    places: tuple[NetPlace, ...] = ()
    modes: tuple[NetMode, ...] = ()
    transitions: tuple[NetTransition, ...] = ()
    arcs: tuple[NetArc, ...] = ()
    events: tuple[NetEvent, ...] = ()
    outputs: tuple[NetOutput, ...] = ()
    # (kind, setting, value): eleves_cir/compiler/settings.py (a str for names: .ac in=, out=)
    analysis: tuple[tuple[str, str, float | str], ...] = ()
    source_name: str = field(default="", compare=False)
    metrics: tuple[NetMetric, ...] = ()  # the declared order: a study's column order

    def canonical(self) -> Net:
        """The same net with every section but the outputs sorted (the form that is written)."""
        return Net(
            tuple(sorted(self.params, key=lambda p: p.name)),
            tuple(sorted(self.tables, key=lambda t: t.name)),
            tuple(sorted(self.places, key=lambda p: p.name)),
            tuple(sorted(self.modes, key=lambda m: m.name)),
            tuple(sorted(self.transitions, key=lambda t: t.name)),
            tuple(sorted(self.arcs, key=lambda a: (a.transition, a.place, ARC_KINDS.index(a.kind)))),
            tuple(sorted(self.events, key=lambda e: e.name)),
            self.outputs,  # the declared order: the result's column order (see the docstring)
            tuple(sorted(self.analysis)),
            self.source_name,
            self.metrics,
        )

    @property
    def analysis_dict(self) -> dict[str, float | str]:
        """Setting name -> value (the names are unique across kinds)."""
        return {k: v for _, k, v in self.analysis}


# ---------------------------------------------------------------------------------------------
# writer

def _line(fields: list[str], origin: str | None) -> str:
    s = " | ".join(fields)
    return f"{s}  ; {origin}" if origin else s


def _fmt(e: E.Expr | None) -> str:
    return "-" if e is None else E.to_text(e)


def write_net(net: Net, origins: bool = True) -> str:
    """The canonical text of ``net``; ``origins=False`` leaves out the ``; file:line`` fields."""
    return _write(net.canonical(), origins)


def _event_summary(n: Net) -> list[str]:
    """A comment line (readers skip it): how the run will place the events' instants (issue 17):
    a guard of time and parameters alone exactly, one on places at the root of the step's
    interpolant, or on the step grid where ``locate_events`` is 0."""
    if not n.events:
        return []
    params = {p.name for p in n.params}
    on_time = sum(1 for e in n.events if E.symbols(e.guard) <= params | {E.TIME})
    grid = any(k == "locate_events" and not v for _, k, v in n.analysis)
    if grid:
        return [f"* {len(n.events)} event(s), fired on the step grid (locate_events = 0)"]
    return [f"* {len(n.events)} event(s), each located within its step: {on_time} with a guard of "
            f"time alone (exactly), {len(n.events) - on_time} with a guard on places (on the "
            "step's interpolant)"]


def _write(n: Net, origins: bool) -> str:
    out = [f"{FORMAT} {VERSION}"]
    if n.source_name:
        out.append(f"* compiled from {n.source_name} by elevesc; edit the .cir, not this file")

    def section(title: str, lines: list[str]) -> None:
        out.append("")
        out.append(f"[{title}]")
        out.extend(lines)

    def org(x) -> str | None:
        return x.origin if origins else None

    section("params", [_line([p.name, _fmt(p.expr), p.unit or "-"], org(p)) for p in n.params])
    section("tables", [f"{t.name} | {E.format_number(x)} | {E.format_number(y)}"
                       for t in n.tables for x, y in zip(t.xs, t.ys)])
    section("places", [_line([p.name, p.kind, _fmt(p.init), p.unit or "-"], org(p)) for p in n.places])
    section("modes", [_line([m.name, str(m.tokens)], org(m)) for m in n.modes])
    section("transitions", [_line([t.name, ",".join(t.modes) or "*", _fmt(t.nonlinear),
                                   _fmt(t.source)], org(t)) for t in n.transitions])
    section("arcs", [" | ".join([a.transition, a.place, a.kind, _fmt(a.weight)]) for a in n.arcs])
    section("events", _event_summary(n) + [
        _line([e.name, ",".join(e.inputs), ",".join(e.outputs), _fmt(e.guard)], org(e))
        for e in n.events])
    section("outputs", [_line([o.name, _fmt(o.expr)], org(o)) for o in n.outputs])
    section("analysis", [f"{kind} | {k} | {v if isinstance(v, str) else E.format_number(v)}"
                         for kind, k, v in n.analysis])
    if n.metrics:
        section("metrics", [_line([m.name, _fmt(m.expr), m.unit or "-"], org(m)) for m in n.metrics])
    return "\n".join(out) + "\n"


def _file_mode(path: Path) -> int:
    """The permissions a written file gets: those of the file it replaces, else what open()
    would give a new file (0o666 less the umask; mkstemp's own 0o600 would surprise)."""
    try:
        return stat.S_IMODE(path.stat().st_mode)
    except OSError:
        mask = os.umask(0)
        os.umask(mask)
        return 0o666 & ~mask


def atomic_write(path: str | Path, data: str | bytes) -> None:
    """Write through a temporary file in the same folder, then rename: never a half file."""
    path = Path(path)
    mode = "wb" if isinstance(data, bytes) else "w"
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent or ".")
    try:
        with os.fdopen(fd, mode, **({} if mode == "wb" else {"encoding": "utf-8", "newline": "\n"})) as f:
            f.write(data)
        os.chmod(tmp, _file_mode(path))
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except OSError:
            pass
        raise


@contextlib.contextmanager
def atomic_files(*paths: str | Path):
    """Write several files as one: yields a temporary path beside each of ``paths`` (created
    empty); when the block succeeds, each gets its permissions and all are renamed into place,
    one after the other, only after every one is written.  When the block fails or is
    interrupted, the temporary files are removed and ``paths`` are left as they were."""
    targets = [Path(p) for p in paths]
    tmps: list[Path] = []
    try:
        for p in targets:
            fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=p.parent)
            os.close(fd)
            tmps.append(Path(tmp))
        yield tuple(tmps)
        for p, tmp in zip(targets, tmps):
            os.chmod(tmp, _file_mode(p))
        for p, tmp in zip(targets, tmps):
            os.replace(tmp, p)
    except BaseException:
        for tmp in tmps:
            try:
                os.unlink(tmp)
            except OSError:
                pass
        raise


# ---------------------------------------------------------------------------------------------
# reader

_SECTIONS = ("params", "tables", "places", "modes", "transitions", "arcs", "events", "outputs",
             "analysis", "metrics")
_FIELDS = {"params": 3, "tables": 3, "places": 4, "modes": 2, "transitions": 4, "arcs": 4,
           "events": 4, "outputs": 2, "analysis": 3, "metrics": 3}


def read_net(text: str, file: str = "<net>") -> Net:
    """Parse a ``.net``; errors are :class:`ModelError` at ``file:line:col``."""
    from .errors import SourceRegistry
    from .language.parser import parse_expr, parse_metric
    from .language.sources import normalize_source

    text = normalize_source(text)
    SourceRegistry.add(file, text)
    lines = text.splitlines()
    if not lines or not lines[0].startswith(FORMAT + " "):
        raise ModelError(f"not an eleves net: the first line must be '{FORMAT} {VERSION}'",
                         Span(file, 1, 1))
    try:
        version = int(lines[0].split()[1])
    except (IndexError, ValueError):
        raise ModelError("cannot read the format version", Span(file, 1, 1)) from None
    if version not in (1, VERSION):
        raise ModelError(f"net format version {version} is not supported (this elevesc reads "
                         f"version {VERSION})", Span(file, 1, 1))
    data: dict[str, list] = {s: [] for s in _SECTIONS}
    section = None
    seen: set[str] = set()
    out_names: set[str] = set()
    for lineno, raw in enumerate(lines[1:], start=2):
        body, _, origin = raw.partition(";")
        body = body.rstrip()
        origin = origin.strip() or None
        if not body.strip() or body.lstrip().startswith("*"):
            continue
        if body.startswith("["):
            name = body.strip()[1:-1]
            if not body.strip().endswith("]") or name not in _SECTIONS:
                raise ModelError(f"unknown section '{body.strip()}'", Span(file, lineno, 1))
            if name in seen:
                raise ModelError(f"section [{name}] appears twice", Span(file, lineno, 1))
            seen.add(name)
            section = name
            continue
        if section is None:
            raise ModelError("a line before the first section", Span(file, lineno, 1))
        fields = [f.strip() for f in body.split("|")]
        want = _FIELDS[section] - (1 if section == "analysis" and version == 1 else 0)
        if len(fields) != want:
            raise ModelError(f"[{section}] lines have {want} fields separated by '|', "
                             f"this one has {len(fields)}", Span(file, lineno, 1))
        cols = []
        c = 1
        for f in body.split("|"):
            cols.append(c + len(f) - len(f.lstrip()))
            c += len(f) + 1

        def ex(i: int, allow_none: bool = False) -> E.Expr | None:
            if fields[i] == "-" and allow_none:
                return None
            try:
                if section == "metrics":
                    return E.fold(parse_metric(fields[i], file))
                return E.fold(parse_expr(fields[i], file))
            except ModelError as exc:
                d = exc.diagnostics[0]
                col = cols[i] + (d.span.col - 1 if d.span else 0)
                raise ModelError(d.message, Span(file, lineno, col), d.hint) from None
            except E.ExprError as exc:
                raise ModelError(str(exc), Span(file, lineno, cols[i])) from None

        def num(i: int) -> float:
            try:
                v = float(fields[i])
            except ValueError:
                raise ModelError(f"'{fields[i]}' is not a number", Span(file, lineno, cols[i])) from None
            if not math.isfinite(v):
                raise ModelError(f"'{fields[i]}' is not a finite number", Span(file, lineno, cols[i]))
            return v

        def unit(i: int) -> str | None:
            return None if fields[i] == "-" else fields[i]

        if section == "params":
            data[section].append(NetParam(fields[0], ex(0 + 1), unit(2), origin))
        elif section == "tables":
            data[section].append((fields[0], num(1), num(2), lineno))
        elif section == "places":
            if fields[1] not in PLACE_KINDS:
                raise ModelError(f"unknown place kind '{fields[1]}'", Span(file, lineno, cols[1]))
            data[section].append(NetPlace(fields[0], fields[1], ex(2), unit(3), origin))
        elif section == "modes":
            data[section].append(NetMode(fields[0], int(num(1)), origin))
        elif section == "transitions":
            modes = () if fields[1] == "*" else tuple(m.strip() for m in fields[1].split(","))
            data[section].append(NetTransition(fields[0], modes, ex(2), ex(3), origin))
        elif section == "arcs":
            if fields[2] not in ARC_KINDS:
                raise ModelError(f"unknown arc kind '{fields[2]}'", Span(file, lineno, cols[2]))
            data[section].append(NetArc(fields[0], fields[1], fields[2], ex(3, allow_none=True)))
        elif section == "events":
            data[section].append(NetEvent(fields[0], tuple(fields[1].split(",")),
                                          tuple(fields[2].split(",")), ex(3), origin))
        elif section == "outputs":
            if fields[0] == "time" or fields[0] in out_names:
                why = "is the time column" if fields[0] == "time" else "appears twice"
                raise ModelError(f"output '{fields[0]}' {why}: an output names one column",
                                 Span(file, lineno, cols[0]))
            out_names.add(fields[0])
            data[section].append(NetOutput(fields[0], ex(1), origin))
        elif section == "analysis":
            from .compiler.settings import BY_NAME, KINDS
            kind, key = (None, fields[0]) if version == 1 else (fields[0], fields[1])
            setting = BY_NAME.get(key)
            if setting is None or (kind is not None and kind != setting.kind):
                from .errors import did_you_mean
                k = 0 if version == 1 else 1
                if kind is not None and kind not in KINDS:
                    raise ModelError(f"[analysis]: no kind '{kind}' (tran, options or ac)",
                                     Span(file, lineno, cols[0]))
                names = [s.name for s in BY_NAME.values() if kind in (None, s.kind)]
                raise ModelError(f"[analysis]: '{kind or 'the analysis'}' has no setting '{key}'",
                                 Span(file, lineno, cols[k]), hint=did_you_mean(key, names))
            value = fields[-1] if setting.type is str else num(len(fields) - 1)
            data[section].append((setting.kind, key, value))
        elif section == "metrics":
            if fields[0] in {m.name for m in data[section]}:
                raise ModelError(f"metric '{fields[0]}' appears twice", Span(file, lineno, cols[0]))
            data[section].append(NetMetric(fields[0], ex(1), unit(2), origin))
    tables: dict[str, tuple[list, list]] = {}
    for name, x, y, _ in data["tables"]:
        xs, ys = tables.setdefault(name, ([], []))
        xs.append(x)
        ys.append(y)
    net = Net(tuple(data["params"]),
              tuple(NetTable(k, tuple(v[0]), tuple(v[1])) for k, v in tables.items()),
              tuple(data["places"]), tuple(data["modes"]), tuple(data["transitions"]),
              tuple(data["arcs"]), tuple(data["events"]), tuple(data["outputs"]),
              tuple(data["analysis"]))
    src = next((ln[len("* compiled from "):].split(" by elevesc")[0] for ln in lines[1:3]
                if ln.startswith("* compiled from ")), "")
    return Net(*[getattr(net, f) for f in ("params", "tables", "places", "modes", "transitions",
                                           "arcs", "events", "outputs", "analysis")], src,
               tuple(data["metrics"]))


def load_net(path: str | Path) -> Net:
    from .language.parser import display_path
    from .language.sources import NotUTF8, read_source
    p = Path(path)
    try:
        text = read_source(p)
    except OSError as exc:
        raise ModelError(f"cannot read '{path}': {exc.strerror}") from None
    except NotUTF8 as exc:
        raise ModelError(f"'{display_path(p)}' is not UTF-8 text (byte {exc.byte})",
                         Span(display_path(p), exc.line, exc.col)) from None
    return read_net(text, display_path(p))
