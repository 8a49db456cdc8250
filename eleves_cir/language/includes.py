"""Loading a system: its file and everything it includes, with every error collected first.

An ``.include "name"`` is looked up next to the including file, then in the folders of
``$ELEVES_PATH``, then in the installed library; a file is read once however often it is
included, an include cycle is an error, and a component defined twice is one too.  Each file is
parsed by :func:`eleves_cir.language.parser.parse_text` (which keeps the library's parsed statements).
"""

from __future__ import annotations

import difflib
import os
from dataclasses import dataclass
from pathlib import Path

from ..errors import Diagnostic, ModelError, Span
from ..paths import library_dir
from . import syntax as S  # noqa: N812
from .sources import NotUTF8, normalize_source, note_absent, note_found, read_source


@dataclass(frozen=True)
class Program:
    """Everything a system needs: its definitions (by name) and its top-level statements."""

    root: str
    components: dict[str, S.ComponentDef]
    top: S.ComponentDef
    origin_names: dict[str, str]  # display path -> stable name used in the .net


def display_path(p: Path) -> str:
    try:
        return os.path.relpath(p)
    except ValueError:
        return str(p)


def default_search_path() -> list[Path]:
    """Extra include folders from ``$ELEVES_PATH``, then the installed library."""
    extra = [Path(x) for x in os.environ.get("ELEVES_PATH", "").split(os.pathsep) if x]
    return extra + [library_dir()]


def load_program(path: str | Path, search_path: list[Path] | None = None,
                 text: str | None = None) -> Program:
    """Parse ``path`` and everything it includes; collect every error before failing."""
    root = Path(path)
    search = list(search_path or []) + default_search_path()
    components: dict[str, S.ComponentDef] = {}
    origin_names: dict[str, str] = {}
    diags: list[Diagnostic] = []
    done: set[Path] = set()
    root_dir = root.resolve().parent
    lib = library_dir().resolve()

    def origin_of(p: Path) -> str:
        rp = p.resolve()
        try:
            return "lib/" + rp.relative_to(lib).as_posix()
        except ValueError:
            pass
        try:
            return rp.relative_to(root_dir).as_posix()
        except ValueError:
            return os.path.relpath(rp, root_dir).replace(os.sep, "/")

    from .parser import parse_text  # here: the parser imports this module (its load_program)

    def load(p: Path, chain: tuple[Path, ...], src_text: str | None = None) -> list:
        disp = display_path(p)
        origin_names[disp] = origin_of(p)
        try:  # a byte-order mark and mixed line endings are dropped there, in one place
            body = normalize_source(src_text) if src_text is not None else read_source(p)
        except OSError as exc:
            raise ModelError(f"cannot read '{disp}': {exc.strerror}", Span(disp, 1, 1)) from None
        except NotUTF8 as exc:
            raise ModelError(f"'{disp}' is not UTF-8 text (byte {exc.byte})",
                             Span(disp, exc.line, exc.col), "save the file as UTF-8") from None
        stmts = parse_text(body, disp)
        top: list = []
        for s in stmts:
            if isinstance(s, S.ComponentDef):
                for inner in s.body:
                    if isinstance(inner, S.Include):
                        diags.append(Diagnostic(
                            f"'.include' belongs to the top level of a file, not inside component "
                            f"'{s.name}'", inner.span, "move it before the '.component' line"))
            if isinstance(s, S.Include):
                target = _resolve_include(s, p, search)
                if target is None:
                    dirs = [p.parent, *search]
                    diags.append(Diagnostic(f"include file '{s.path}' not found", s.span,
                                            _include_hint(s.path, dirs)))
                    continue
                rt = target.resolve()
                if rt in chain:
                    names = " -> ".join(display_path(c) for c in chain + (rt,))
                    diags.append(Diagnostic(f"include cycle: {names}", s.span))
                    continue
                if rt in done:
                    continue
                done.add(rt)
                try:
                    top.extend(load(target, chain + (rt,)))
                except ModelError as exc:
                    diags.extend(exc.diagnostics)
            elif isinstance(s, S.ComponentDef):
                prev = components.get(s.name)
                if prev is not None:
                    diags.append(Diagnostic(f"component '{s.name}' is defined twice", s.span,
                                            notes=(f"first defined at {prev.span}",)))
                    continue
                components[s.name] = s
            else:
                top.append(s)
        return top

    rroot = root.resolve()
    done.add(rroot)
    top_stmts = load(root, (rroot,), text)
    if diags:
        raise ModelError(diags)
    disp = display_path(root)
    top = S.ComponentDef("", (), tuple(top_stmts), Span(disp, 1, 1), "", disp)
    return Program(disp, components, top, origin_names)


def _resolve_include(inc: S.Include, including: Path, search: list[Path]) -> Path | None:
    for base in [including.parent, *search]:
        try:
            cand = base / inc.path
            if cand.is_file():
                note_found(cand)
                return cand
            note_absent(cand)  # a file appearing here later would be the one included
        except (OSError, ValueError):  # a NUL in the name, a name too long
            return None
    return None


def _include_hint(name: str, dirs: list[Path]) -> str:
    """A "did you mean" among the .cir files of the searched folders, and where we looked."""
    files: set[str] = set()
    for d in dirs:
        try:
            files |= {f.name for f in d.glob("*.cir")}
        except OSError:
            pass
    close = difflib.get_close_matches(Path(name).name, sorted(files), n=2, cutoff=0.8) \
        if "\x00" not in name else []
    hint = "did you mean " + " or ".join(f"'{c}'" for c in close) + "?" if close else None
    where = "searched next to the including file, then: " + ", ".join(display_path(d)
                                                                         for d in dirs[1:])
    return f"{hint} ({where})" if hint else where
