"""The component library as documentation: ``elevesc lib`` lists it, ``elevesc lib NAME`` shows one."""

from __future__ import annotations

import functools
from dataclasses import dataclass

from ..errors import UsageError, did_you_mean
from ..language import syntax as S
from ..language.expr import to_text
from ..language.parser import parse_text
from ..language.sources import read_source
from ..paths import library_dir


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


@functools.lru_cache(maxsize=1)
def _index(lib: str) -> dict[str, str]:
    return {c.name: c.file for c in list_components()}


def library_index() -> dict[str, str]:
    """Component name -> the library file that defines it (its name in ``.include``)."""
    return dict(_index(str(library_dir())))


def describe(name: str, comps: list[ComponentDoc] | None = None) -> str:
    """One component as its user needs it: how to write an instance (the nodes bind to the
    ports in the order listed), the ports with their variables, the parameters (unit, default,
    description), the states and internal variables (what ``.output`` can read as
    ``INSTANCE.NAME``), the modes and events, and the parts of a composite."""
    comps = comps if comps is not None else list_components()
    by_name = {c.name: c for c in comps}
    if name not in by_name:
        raise UsageError(f"no component '{name}' in the library", hint=did_you_mean(name, by_name))
    c = by_name[name]
    d = c.definition
    lines = [f"{c.name}  (.include \"{c.file}\")", ""]
    if c.doc:
        lines += [f"  {ln}" for ln in c.doc.splitlines()] + [""]
    usage = " ".join(["X1", *(p.name for p in d.ports), c.name])
    lines += ["usage (the nodes bind to the ports in this order; parameters follow as NAME=value):",
              f"  {usage}", ""]
    lines.append("ports (in order):")
    for p in d.ports:
        extra = f" {p.direction}" if p.direction else ""
        default = f" = {to_text(p.default)}" if p.default is not None else ""
        lines.append(f"  {p.name:<10} {p.domain + extra + default:<22} {_port_variables(p)}"
                     .rstrip())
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
    variables = d.of_type(S.VarDecl)
    if variables:
        lines.append("variables:")
        for v in variables:
            guess = f" (guess {to_text(v.guess)})" if v.guess is not None else ""
            lines.append(f"  {v.name:<10}{guess} [{v.unit or '-'}]  {v.doc or ''}".rstrip())
    modes = d.of_type(S.ModeDecl)
    for m in modes:
        lines.append(f"modes: {' '.join(m.names)} (initially {m.initial})")
    for f in d.of_type(S.Fire):
        lines.append(f"  .fire {', '.join(f.inputs)} -> {', '.join(f.outputs)} when "
                     f"{to_text(f.guard)}")
    parts = d.of_type(S.Instance)
    if parts:
        lines.append("parts:")
        for inst in parts:
            nodes = " ".join(n.name for n in inst.nodes)
            lines.append(f"  {inst.name} {nodes} {inst.type_name}".rstrip())
    readable = [x.name for x in (*states, *variables)]
    if readable:
        shown = ", ".join(f"X1.{n}" for n in readable)
        lines += ["", f"An .output reads the states and variables of an instance X1 as {shown} "
                      f"(.output {readable[-1]} = X1.{readable[-1]})."]
    through = next((p for p in d.ports if p.domain in _VARIABLES and _VARIABLES[p.domain][1]),
                   None)
    if through is not None:
        across, thr = (n for n, _ in _VARIABLES[through.domain])
        lines.append(f"A port's {thr} is X1.{through.name}.{thr}; its node's {across} is "
                     f"NODE.{across}, the node named on the instance line (or "
                     f"X1.{through.name}.{across}).")
    return "\n".join(lines)


# domain -> its variables (name, unit): the across one, then the through one
_VARIABLES = {"electrical": (("v", "V"), ("i", "A")),
              "rotational": (("w", "rad/s"), ("tau", "N*m")),
              "translational": (("v", "m/s"), ("f", "N"))}


def _port_variables(p: S.Port) -> str:
    if p.domain == "signal":
        return "its value is NODE, the name of the signal net on the instance line"
    pair = _VARIABLES.get(p.domain)
    if pair is None:
        return ""
    (a, au), (t, tu) = pair
    return f"NODE.{a} [{au}], X1.{p.name}.{t} [{tu}] into the component"
