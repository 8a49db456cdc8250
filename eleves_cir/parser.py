"""Stage 1: read ``.cir`` text into :mod:`eleves_cir.syntax` dataclasses, following ``.include``.

The grammar is ``grammar/cir.lark`` (LALR, strict).  Parse errors become a
:class:`~eleves_cir.errors.ModelError` at ``file:line:col`` saying what was expected in words.
"""

from __future__ import annotations

import functools
import os
from dataclasses import dataclass
from decimal import Decimal
from pathlib import Path

import lark
from lark import Token, Transformer, v_args

from . import expr as E
from . import syntax as S
from .errors import Diagnostic, ModelError, SourceRegistry, Span, did_you_mean
from .paths import grammar_dir, library_dir
from .units import UnitError, split_suffix


@functools.lru_cache(maxsize=1)
def _lark() -> lark.Lark:
    text = (grammar_dir() / "cir.lark").read_text(encoding="utf-8")
    return lark.Lark(text, parser="lalr", strict=True, propagate_positions=True,
                     start=["start", "expr"], maybe_placeholders=True)


# terminal names as a person would say them
_WORDS = {
    "NAME": "a name", "NUMBER": "a number", "STRING": "a quoted string", "UNIT": "a unit in brackets",
    "_NL": "the end of the line", "$END": "the end of the file", "EQUAL": "'='", "LPAR": "'('",
    "RPAR": "')'", "COMMA": "','", "COLON": "':'", "PLUS": "'+'", "MINUS": "'-'", "STAR": "'*'",
    "SLASH": "'/'", "CIRCUMFLEX": "'^'", "COMPARE": "a comparison", "WHEN": "'when'",
    "__ANON_0": "'->'",
}


def _expected_words(expected) -> str:
    words = []
    for name in sorted(expected):
        w = _WORDS.get(name)
        if w is None:
            try:
                w = "'" + _lark().get_terminal(name).pattern.value + "'"
            except KeyError:
                w = name.lower()
        if w not in words:
            words.append(w)
    if len(words) > 6:
        words = words[:6] + ["..."]
    return ", ".join(words)


class _ToAst(Transformer):
    """Lark tree -> frozen dataclasses, keeping spans (line numbers shifted by the lead newline)."""

    def __init__(self, file: str):
        super().__init__()
        self.file = file

    def _span(self, meta_or_token) -> Span:
        m = meta_or_token
        line = getattr(m, "line", 1)
        col = getattr(m, "column", 1)
        end_line = getattr(m, "end_line", line)
        end_col = getattr(m, "end_column", col + 1)
        return Span(self.file, line - 1, col, end_line - 1, end_col)

    def _tok(self, t: Token) -> Span:
        return Span(self.file, t.line - 1, t.column, t.end_line - 1, t.end_column)

    # ----- expressions
    def number(self, children):
        (tok,) = children
        text = str(tok)
        i = len(text)
        while i > 0 and (text[i - 1].isalpha() or text[i - 1] in "µΩ"):
            i -= 1
        # an exponent such as 1e3 is digits after 'e': keep it in the mantissa
        mantissa, suffix = text[:i], text[i:]
        try:
            mult, unit = split_suffix(suffix)
        except UnitError as exc:
            raise ModelError(str(exc), self._tok(tok)) from None
        # decimal arithmetic keeps 10u exactly 1e-05 (float(10)*1e-6 is not)
        value = float(Decimal(mantissa) * Decimal(repr(mult)))
        return E.Num(value, unit, span=self._tok(tok))

    def name(self, children):
        (tok,) = children
        return E.Sym(str(tok), span=self._tok(tok))

    @v_args(meta=True)
    def call(self, meta, children):
        fn, *args = children
        args = tuple(a for a in args if a is not None)
        span = self._span(meta)
        if str(fn) not in E.FUNCTIONS:
            raise ModelError(f"unknown function '{fn}'", self._tok(fn),
                             did_you_mean(str(fn), E.FUNCTIONS))
        lo, hi = E.FUNCTIONS[str(fn)]
        if not lo <= len(args) <= hi:
            want = str(lo) if lo == hi else f"{lo} to {hi}"
            raise ModelError(f"{fn}() takes {want} argument{'s' if hi > 1 else ''}, "
                             f"{len(args)} given", span)
        return E.Call(str(fn), args, span=span)

    def _bin(op):  # noqa: N805 - a factory of methods
        @v_args(meta=True)
        def f(self, meta, children):
            a, b = children
            return E.Bin(op, a, b, span=self._span(meta))
        return f

    add, sub, mul, div, pow = _bin("+"), _bin("-"), _bin("*"), _bin("/"), _bin("^")

    @v_args(meta=True)
    def compare(self, meta, children):
        a, op, b = children
        return E.Bin(str(op), a, b, span=self._span(meta))

    @v_args(meta=True)
    def neg(self, meta, children):
        return E.Neg(children[0], span=self._span(meta))

    # ----- statements
    @staticmethod
    def _opt(children, kind):
        return next((c for c in children if isinstance(c, Token) and c.type == kind), None)

    def _unit(self, children):
        u = self._opt(children, "UNIT")
        return str(u)[1:-1].strip() if u is not None else None

    def _doc(self, children):
        s = self._opt(children, "STRING")
        return str(s)[1:-1] if s is not None else None

    @v_args(meta=True)
    def include(self, meta, children):
        return S.Include(str(children[0])[1:-1], self._span(meta))

    @v_args(meta=True)
    def param_decl(self, meta, children):
        return S.ParamDecl(str(children[0]), children[1], self._unit(children), self._doc(children),
                           self._span(meta))

    @v_args(meta=True)
    def param_required(self, meta, children):
        return S.ParamDecl(str(children[0]), None, self._unit(children), self._doc(children),
                           self._span(meta))

    @v_args(meta=True)
    def state_decl(self, meta, children):
        return S.StateDecl(str(children[0]), children[1], self._unit(children), self._doc(children),
                           self._span(meta))

    @v_args(meta=True)
    def var_decl(self, meta, children):
        guess = children[1] if isinstance(children[1], E.Expr) else None
        return S.VarDecl(str(children[0]), guess, self._unit(children), self._doc(children),
                         self._span(meta))

    @v_args(meta=True)
    def mode_decl(self, meta, children):
        names = tuple(str(c) for c in children)
        return S.ModeDecl(names[:-1], names[-1], self._span(meta))

    def names(self, children):
        return tuple(str(c) for c in children)

    @v_args(meta=True)
    def fire(self, meta, children):
        ins, outs, _when, guard = children
        return S.Fire(ins, outs, guard, self._span(meta))

    @v_args(meta=True)
    def in_equation(self, meta, children):
        modes, lhs, rhs = children
        return S.Equation(lhs, rhs, self._span(meta), modes)

    @v_args(meta=True)
    def equation(self, meta, children):
        return S.Equation(children[0], children[1], self._span(meta))

    @v_args(meta=True)
    def port_group(self, meta, children):
        *port_toks, domain_tok, direction, default = children
        ports = tuple(S.Port(str(p), str(domain_tok), str(direction) if direction else None,
                             default, self._tok(p)) for p in port_toks)
        return ("ports", ports)

    @v_args(meta=True)
    def component(self, meta, children):
        name = children[0]
        ports: list[S.Port] = []
        body = []
        end_name = None
        for c in children[1:]:
            if isinstance(c, tuple) and c and c[0] == "ports":
                ports.extend(c[1])
            elif c is None:
                continue
            elif isinstance(c, Token) and c.type == "NAME":
                end_name = c
            else:
                body.append(c)
        if end_name is not None and str(end_name) != str(name):
            raise ModelError(f"'.ends {end_name}' closes component '{name}'", self._tok(end_name))
        return S.ComponentDef(str(name), tuple(ports), tuple(body), self._span(meta), "", self.file)

    @v_args(meta=True)
    def override(self, meta, children):
        return S.Override(str(children[0]), children[1], self._span(meta))

    @v_args(meta=True)
    def instance(self, meta, children):
        name, *rest = children
        toks = [c for c in rest if isinstance(c, Token)]
        overrides = tuple(c for c in rest if isinstance(c, S.Override))
        type_tok = toks[-1]
        nodes = tuple(S.NodeRef(str(t), self._tok(t)) for t in toks[:-1])
        return S.Instance(str(name), nodes, str(type_tok), self._tok(type_tok), overrides,
                          self._span(meta))

    @v_args(meta=True)
    def output(self, meta, children):
        return S.Output(str(children[0]), children[1], self._span(meta))

    @v_args(meta=True)
    def point(self, meta, children):
        return (children[0], children[1])

    @v_args(meta=True)
    def setting(self, meta, children):
        key, value = children
        if isinstance(value, Token):
            value = str(value)[1:-1]
        return S.Setting(str(key), value, self._span(meta))

    @v_args(meta=True)
    def table_points(self, meta, children):
        return S.TableDecl(str(children[0]), tuple(children[1:]), (), self._span(meta))

    @v_args(meta=True)
    def table_file(self, meta, children):
        return S.TableDecl(str(children[0]), (), tuple(children[1:]), self._span(meta))

    @v_args(meta=True)
    def tran(self, meta, children):
        return S.Analysis("tran", tuple(children), self._span(meta))

    @v_args(meta=True)
    def options(self, meta, children):
        return S.Analysis("options", tuple(children), self._span(meta))

    def start(self, children):
        return list(children)


def _syntax_error(exc: lark.exceptions.UnexpectedInput, file: str) -> ModelError:
    line = max(exc.line - 1, 1) if exc.line and exc.line > 0 else 1
    col = exc.column if exc.column and exc.column > 0 else 1
    span = Span(file, line, col, line, col + 1)
    if isinstance(exc, lark.exceptions.UnexpectedCharacters):
        char = exc.char if exc.char != "\n" else "end of line"
        return ModelError(f"syntax error: unexpected character '{char}'", span)
    if isinstance(exc, lark.exceptions.UnexpectedToken):
        tok = exc.token
        if tok.type == "$END":
            what = "end of file"
        elif tok.type == "_NL":
            what = "end of line"
            # point at the end of the line rather than the next one
        else:
            what = f"'{tok}'"
        expected = _expected_words(exc.expected)
        if tok.type == "_NL":
            prev = SourceRegistry.line(file, line)
            if prev is not None and tok.line - 1 == line:
                span = Span(file, line, len(prev) + 1, line, len(prev) + 2)
        msg = f"syntax error: unexpected {what}"
        hint = None
        if tok.type == "$END" and _open_component(file):
            msg = "syntax error: component definition not closed: '.ends' is missing"
        else:
            hint = f"expected {expected}"
        return ModelError(msg, span, hint)
    return ModelError(f"syntax error: {exc}", span)


def _open_component(file: str) -> bool:
    """Whether the file ends inside a component definition (a missing ``.ends``)."""
    depth = 0
    n = 1
    while (ln := SourceRegistry.line(file, n)) is not None:
        word = ln.strip().split(" ")[0].lower() if ln.strip() else ""
        depth += word == ".component"
        depth -= word == ".ends"
        n += 1
    return depth > 0


def parse_text(text: str, file: str) -> list:
    """Parse one file's text into a list of statements (component definitions included)."""
    SourceRegistry.add(file, text)
    try:
        tree = _lark().parse("\n" + text, start="start")
    except lark.exceptions.UnexpectedInput as exc:
        raise _syntax_error(exc, file) from None
    try:
        stmts = _ToAst(file).transform(tree)
    except lark.exceptions.VisitError as exc:
        if isinstance(exc.orig_exc, ModelError):
            raise exc.orig_exc from None
        raise
    lines = text.splitlines()
    out = []
    for s in stmts:
        if isinstance(s, S.ComponentDef):
            s = S.ComponentDef(s.name, s.ports, s.body, s.span, _doc_after(lines, s.span.line), s.file)
        out.append(s)
    return out


def parse_expr(text: str, file: str = "<expr>") -> E.Expr:
    """Parse one expression (used by the ``.net`` reader and ``--set``)."""
    try:
        tree = _lark().parse(text, start="expr")
    except lark.exceptions.UnexpectedInput as exc:
        exc.line += 1  # parse_text's lead newline shift does not apply here
        raise _syntax_error(exc, file) from None
    try:
        return _ToAst(file).transform(tree)
    except lark.exceptions.VisitError as exc:
        if isinstance(exc.orig_exc, ModelError):
            raise exc.orig_exc from None
        raise


def _doc_after(lines: list[str], header_line: int) -> str:
    """The ``*`` comment lines right after a ``.component`` line: the component's description."""
    doc = []
    for ln in lines[header_line:]:
        s = ln.strip()
        if not s.startswith("*"):
            break
        doc.append(s[1:].strip())
    return "\n".join(doc).strip()


# ---------------------------------------------------------------------------------------------
# loading a system with its includes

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

    def load(p: Path, chain: tuple[Path, ...], src_text: str | None = None) -> list:
        disp = display_path(p)
        origin_names[disp] = origin_of(p)
        try:
            body = src_text if src_text is not None else p.read_text(encoding="utf-8")
        except OSError as exc:
            raise ModelError(f"cannot read '{disp}': {exc.strerror}") from None
        stmts = parse_text(body, disp)
        top: list = []
        for s in stmts:
            if isinstance(s, S.Include):
                target = _resolve_include(s, p, search)
                if target is None:
                    diags.append(Diagnostic(f"include file '{s.path}' not found", s.span,
                                            "searched next to the including file, then: "
                                            + ", ".join(display_path(d) for d in search)))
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
        cand = base / inc.path
        if cand.is_file():
            return cand
    return None
