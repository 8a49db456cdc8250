"""The component library as documentation: ``elevesc lib`` lists it, ``elevesc lib NAME`` shows one."""

from __future__ import annotations

from dataclasses import dataclass

from . import syntax as S
from .errors import UsageError, did_you_mean
from .expr import to_text
from .parser import parse_text
from .paths import library_dir
from .sources import read_source


@dataclass(frozen=True)
class ComponentDoc:
    name: str
    file: str
    doc: str
    definition: S.ComponentDef


def list_components() -> list[ComponentDoc]:
    """Every component defined in the installed library, sorted by name."""
    out = []
    lib = library_dir()
    for path in sorted(lib.rglob("*.cir")):
        rel = path.relative_to(lib).as_posix()
        for stmt in parse_text(read_source(path), f"lib/{rel}"):
            if isinstance(stmt, S.ComponentDef):
                out.append(ComponentDoc(stmt.name, rel, stmt.doc, stmt))
    return sorted(out, key=lambda c: c.name)


def describe(name: str, comps: list[ComponentDoc] | None = None) -> str:
    """Ports, parameters (unit, default, description), states and description of one component."""
    comps = comps if comps is not None else list_components()
    by_name = {c.name: c for c in comps}
    if name not in by_name:
        raise UsageError(f"no component '{name}' in the library", hint=did_you_mean(name, by_name))
    c = by_name[name]
    d = c.definition
    lines = [f"{c.name}  (include \"{c.file}\")", ""]
    if c.doc:
        lines += [f"  {ln}" for ln in c.doc.splitlines()] + [""]
    lines.append("ports:")
    for p in d.ports:
        extra = f" {p.direction}" if p.direction else ""
        default = f" = {to_text(p.default)}" if p.default is not None else ""
        lines.append(f"  {p.name:<10} {p.domain}{extra}{default}")
    params = d.of_type(S.ParamDecl)
    if params:
        lines.append("parameters:")
        for p in params:
            default = to_text(p.default) if p.default is not None else "(required)"
            lines.append(f"  {p.name:<10} = {default:<14} [{p.unit or '-'}]  {p.doc or ''}".rstrip())
    states = d.of_type(S.StateDecl)
    if states:
        lines.append("states:")
        for s in states:
            lines.append(f"  {s.name:<10} (initial {to_text(s.init)}) [{s.unit or '-'}]  "
                         f"{s.doc or ''}".rstrip())
    modes = d.of_type(S.ModeDecl)
    for m in modes:
        lines.append(f"modes: {' '.join(m.names)} (initially {m.initial})")
    return "\n".join(lines)
