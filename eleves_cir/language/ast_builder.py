"""The AST builder: lark's parse tree to the frozen dataclasses of :mod:`eleves_cir.language.syntax`.

:func:`statements` makes a file's statements (component definitions with their descriptions,
the ``*`` lines after the ``.component`` line), :func:`expression` one expression.  Spans keep
the user's positions: the parser reads a file with a newline put in front, which ``shift`` takes
off again.  The checks that need a whole statement (an unknown function, a value in the type's
place, SPICE's positional ``.tran``) are made here and reported together, as positioned errors.

A number literal keeps the letters the user wrote after it (``mH`` of ``10mH``) for the messages
that quote them: see :func:`written_suffix`.
"""

from __future__ import annotations

import decimal
import math
from decimal import Decimal

import lark
from lark import Token, Transformer_NonRecursive, v_args

from ..errors import Diagnostic, ModelError, Span, did_you_mean
from . import expr as E  # noqa: N812
from . import syntax as S  # noqa: N812
from .units import UnitError, split_suffix

# SPICE's ground: an instance's node written 0 is tied to the ground (its voltage is 0)
GROUND_NODE = "0"
_SPICE_TYPES = {"r": ("resistor", "R"), "c": ("capacitor", "C"), "l": ("inductor", "L"),
                "v": ("vsource", "V"), "i": ("isource", "I")}


# SPICE's source keywords, written before a value (V1 a 0 DC 5): no node, and no word here
_SPICE_KEYWORDS = {"dc", "ac"}


def _spice_value_error(name: str, words: list[str], numbers: list[bool],
                       span: Span) -> tuple[str, Span, str]:
    """SPICE's ``R1 a b 1k``: the value where this language puts the component's type.

    ``numbers`` says which of ``words`` (the tokens after the name) are numbers. The values are
    the trailing numbers; a name before several of them is a type given positional values
    (``V1 a 0 vsine 0 1 50``), and SPICE's ``DC``/``AC`` keyword is no node (``V1 a 0 DC 5``):
    the hints wrote both as nodes (``write V1 a 0 DC vsource V=5``, ``... vsine 0 1 vsource V=50``).
    """
    k = len(words)
    while k > 0 and numbers[k - 1]:
        k -= 1
    values = words[k:]
    head = [w for w in words[:k] if w.lower() not in _SPICE_KEYWORDS]
    keyword = len(head) < k
    value = words[-1]
    # a type needs a node before it: in 'R1 a 0 1k' the 0 is the ground, and 'a' a node
    typed = len(head) > 1 and k > 0 and not numbers[k - 1] and words[k - 1] == head[-1]
    if len(values) > 1 and typed:
        typ, nodes = head[-1], " ".join(head[:-1])
        named = " ".join(f"NAME={v}" for v in values)
        hint = (f"write {name} {nodes} {typ} {named}: values are named, in any order "
                f"(elevesc lib {typ} lists them)")
        return (f"instance '{name}': '{value}' stands where the component's type goes "
                f"({typ} is given values by position)", span, hint)
    nodes = " ".join(head + values[:-1])
    kind = _SPICE_TYPES.get(name[:1].lower())
    if kind is not None:
        hint = (f"write {name} {nodes} {kind[0]} {kind[1]}={value}: the type comes after the "
                "nodes, and values are named (elevesc lib " + kind[0] + " lists them)")
    else:
        hint = (f"write {name} {nodes} TYPE NAME={value}: the type comes after the nodes, and "
                "values are named (elevesc lib lists the types)")
    if keyword:
        hint += "; SPICE's DC or AC keyword is not written"
    elif typed and len(head) > 2:
        # 'V2 b 0 vsine 5': vsine may be the type, given its one value by position
        hint += (f"; or, if '{head[-1]}' is the type, name its value: {name} "
                 f"{' '.join(head)} NAME={value} (elevesc lib {head[-1]})")
    return (f"instance '{name}': '{value}' stands where the component's type goes", span, hint)

class _ToAst(Transformer_NonRecursive):
    """Lark tree -> frozen dataclasses, keeping spans (line numbers shifted by the lead newline)."""

    def __init__(self, file: str, shift: int = 1):
        super().__init__()
        self.file = file
        self.shift = shift  # parse_text puts a newline in front of the text
        self.diags: list[Diagnostic] = []
        # id of a reduction's call -> the error it is outside a metric (see _reduction)
        self.reductions: dict[int, Diagnostic] = {}

    def _error(self, message: str, span: Span, hint: str | None = None) -> None:
        self.diags.append(Diagnostic(message, span, hint))

    def _span(self, meta_or_token) -> Span:
        m = meta_or_token
        line = getattr(m, "line", None) or 1 + self.shift
        col = getattr(m, "column", None) or 1
        end_line = getattr(m, "end_line", None) or line
        end_col = getattr(m, "end_column", None) or col + 1
        return Span(self.file, max(1, line - self.shift), col, max(1, end_line - self.shift), end_col)

    def _tok(self, t: Token) -> Span:
        return self._span(t)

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
            self._error(str(exc), self._tok(tok))
            mult, unit = 1.0, None
        # decimal arithmetic keeps 10u exactly 1e-05 (float(10)*1e-6 is not)
        try:
            value = float(Decimal(mantissa) * Decimal(repr(mult)))
        except (decimal.DecimalException, ValueError):
            value = math.inf
        if not math.isfinite(value):
            self._error(f"number '{text}' is too large", self._tok(tok))
            value = 0.0
        num = E.Num(value, unit, span=self._tok(tok))
        if unit is not None:  # 'mH' of 10mH, which the messages about its unit quote
            _set_written(num, suffix)
        return num

    def name(self, children):
        (tok,) = children
        return E.Sym(str(tok), span=self._tok(tok))

    @v_args(meta=True)
    def call(self, meta, children):
        fn, *args = children
        args = tuple(a for a in args if a is not None)
        span = self._span(meta)
        if str(fn) in E.REDUCTIONS:
            node = E.Call(str(fn), args, span=span)
            if E.is_reduction(node):
                return self._reduction(node, self._tok(fn))
        if str(fn) not in E.FUNCTIONS:
            self._error(f"unknown function '{fn}'", self._tok(fn),
                        did_you_mean(str(fn), [*E.FUNCTIONS, *E.REDUCTIONS])
                        or "functions: " + ", ".join(sorted(E.FUNCTIONS)))
            return E.Call(str(fn), args, span=span)
        lo, hi = E.FUNCTIONS[str(fn)]
        if not lo <= len(args) <= hi:
            want = str(lo) if lo == hi else f"{lo} to {hi}"
            self._error(f"{fn}() takes {want} argument{'s' if hi > 1 else ''}, "
                        f"{len(args)} given", span)
        return E.Call(str(fn), args, span=span)

    def _reduction(self, node: E.Call, at: Span) -> E.Call:
        """A reduction (``final(vx)``, ``max(x, t0, t1)``): its number of arguments is checked
        now; that it stands in a metric, by the statement that holds it (:meth:`metric`: the
        error kept here for it is dropped; :func:`_build` reports the others)."""
        counts = E.REDUCTIONS[node.fn]
        if len(node.args) not in counts:
            self._error(f"{node.fn}() takes {_counts(node.fn, counts)}, {len(node.args)} given",
                        node.span)
            return node
        arity = E.FUNCTIONS.get(node.fn)
        if arity is not None:  # max, min: the functions of two values outside a metric
            msg = f"{node.fn}() takes {arity[0]} arguments, {len(node.args)} given"
        else:
            msg = f"{node.fn}() is a reduction of a result's column over time"
        self.reductions[id(node)] = Diagnostic(
            msg, at, f"{node.fn}({'x' if len(node.args) == 1 else 'x, ...'}) reduces a series "
            "to a number: it is allowed only in a '.metric' (or elevesc sweep --metric)")
        return node

    @v_args(meta=True)
    def metric(self, meta, children):
        self.accept_reductions(children[1])
        return self._declaration(S.Metric, meta, children, children[1])

    def accept_reductions(self, expr: E.Expr) -> None:
        """The reductions of ``expr`` stand in a metric, where they are allowed."""
        for n in E.walk(expr):
            self.reductions.pop(id(n), None)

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

    def _declaration(self, cls, meta, children, value):
        """``cls(name, value, unit, doc, span)``: a ``.param``, ``.state``, ``.var`` or
        ``.metric`` (its name the first child; its unit and description where written)."""
        return cls(str(children[0]), value, self._unit(children), self._doc(children),
                   self._span(meta))

    @v_args(meta=True)
    def include(self, meta, children):
        return S.Include(str(children[0])[1:-1], self._span(meta))

    @v_args(meta=True)
    def param_decl(self, meta, children):
        return self._declaration(S.ParamDecl, meta, children, children[1])

    @v_args(meta=True)
    def param_required(self, meta, children):
        return self._declaration(S.ParamDecl, meta, children, None)

    @v_args(meta=True)
    def state_decl(self, meta, children):
        return self._declaration(S.StateDecl, meta, children, children[1])

    @v_args(meta=True)
    def var_decl(self, meta, children):
        guess = next((c for c in children[1:] if isinstance(c, E.Expr)), None)
        return self._declaration(S.VarDecl, meta, children, guess)

    @v_args(meta=True)
    def mode_decl(self, meta, children):
        names = tuple(str(c) for c in children)
        return S.ModeDecl(names[:-1], names[-1], self._span(meta))

    def names(self, children):
        return tuple(str(c) for c in children)

    @v_args(meta=True)
    def fire(self, meta, children):
        ins, outs, guard = children[0], children[1], children[-1]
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
            self._error(f"'.ends {end_name}' closes component '{name}'", self._tok(end_name),
                        f"write '.ends {name}' (or a bare '.ends')")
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
        if type_tok.type == "NUMBER":  # SPICE's 'R1 a b 1k': a value where the type goes
            self._error(*_spice_value_error(str(name), [str(t) for t in toks],
                                            [t.type == "NUMBER" for t in toks], self._tok(type_tok)))
        for t in toks[:-1]:
            if t.type == "NUMBER" and str(t) != GROUND_NODE:
                self._error(f"node '{t}': a node's name starts with a letter or '_'; the only "
                            f"number that is a node is {GROUND_NODE}, the ground", self._tok(t),
                            f"write n{t} (for instance) for SPICE's node {t}")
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

    def tran_value(self, children):
        (tok,) = children
        value = self.number([tok]) if tok.type == "NUMBER" else self.name([tok])
        return (value, str(tok))  # the text as written, for the hints that quote it

    @v_args(meta=True)
    def tran(self, meta, children):
        values = [c for c in children if isinstance(c, tuple)]
        settings = [c for c in children if isinstance(c, S.Setting)]
        if values:
            settings = self._positional_tran(values, settings, self._span(meta)) + settings
        return S.Analysis("tran", tuple(settings), self._span(meta))

    def _positional_tran(self, written: list[tuple[E.Expr, str]], named: list, span: Span) -> list:
        """SPICE's ``.tran TSTEP TSTOP [TSTART] [UIC]`` as named settings.  ``uic`` (use the
        initial conditions) is what every run does: it is accepted and changes nothing.  A fourth
        number is SPICE's TMAX, which a fixed-step solver reads otherwise: refused, with the named
        form that says what is meant.  ``written``: each value with its text as written."""
        values = [v for v, _ in written]
        texts = [t for _, t in written]
        if isinstance(values[-1], E.Sym) and values[-1].name.lower() == "uic":
            values, texts = values[:-1], texts[:-1]
        for v in values:
            if isinstance(v, E.Sym):  # values in order are numbers: a name is a setting's
                if v.name.lower() in ("step", "stop", "start", "interval"):
                    self._error(f"syntax error in '.tran': '{v.name}' without '='", v.span or span,
                                f"settings are written name=value, for instance {v.name}=10u")
                else:
                    self._error(f"'.tran': '{v.name}' where a number goes; values in order are "
                                "numbers (.tran 10u 5m)", v.span or span,
                                f"a parameter goes in a named setting: step={v.name}"
                                + (" ('uic' may only come last)" if v.name.lower() == "uic" else ""))
                return []
        if len(values) > 3:
            step, stop, start, tmax = texts[:4]
            finer = (f".tran step={tmax} stop={stop} start={start} interval={step} (steps of "
                     "TMAX, a sample every TSTEP)")
            plain = f".tran {step} {stop} {start} (TMAX is not smaller than the step)"
            v4 = values[:4]
            if len(values) > 4:
                hint = "write .tran step=... stop=... start=... interval=..."
            elif all(isinstance(v, E.Num) for v in v4) and v4[3].value >= v4[0].value:
                hint = f"write {plain}"
            elif all(isinstance(v, E.Num) for v in v4):
                hint = f"write {finer}"
            else:
                hint = f"write {finer}, or {plain}"
            self._error("'.tran' takes at most three values in order (step stop start); a fourth "
                        "is SPICE's TMAX, the largest internal step, which this fixed-step solver "
                        "does not have", values[3].span or span, hint)
            values, texts = values[:3], texts[:3]
        if len(values) < 2 and not any(st.name == "stop" for st in named):
            self._error("'.tran' with values in order needs the step and the stop time: "
                        ".tran step stop [start]", values[0].span if values else span,
                        f"for instance: .tran {texts[0] if values else '10u'} 5m, "
                        "or .tran step=10u stop=5m")
        keys = ("step", "stop", "start")
        return [S.Setting(k, v, v.span or span) for k, v in zip(keys, values)]

    @v_args(meta=True)
    def options(self, meta, children):
        return S.Analysis("options", tuple(children), self._span(meta))

    @v_args(meta=True)
    def ac_setting(self, meta, children):
        key, *values = children
        if len(values) == 1:
            value = values[0]
            if isinstance(value, Token):
                value = str(value)[1:-1]
            return S.Setting(str(key), value, self._span(meta))
        # a comma list (out=vc,il): names only
        bad = next((v for v in values if not isinstance(v, E.Sym)), None)
        if bad is not None:
            self._error(f"'.ac {key}=': a list holds names separated by commas",
                        getattr(bad, "span", None) or self._span(meta),
                        "for instance out=vc,il")
            return S.Setting(str(key), values[0] if isinstance(values[0], E.Expr) else "",
                             self._span(meta))
        return S.Setting(str(key), ",".join(v.name for v in values), self._span(meta))

    @v_args(meta=True)
    def ac(self, meta, children):
        values = [c for c in children if isinstance(c, tuple)]
        settings = [c for c in children if isinstance(c, S.Setting)]
        if values:
            settings = self._positional_ac(values, self._span(meta)) + settings
        return S.Analysis("ac", tuple(settings), self._span(meta))

    def _positional_ac(self, written: list[tuple[E.Expr, str]], span: Span) -> list:
        """SPICE's ``.ac dec N FSTART FSTOP`` as named settings (points, fstart, fstop); the
        decade sweep is the only one (``lin`` and ``oct`` are refused with the form to write)."""
        values = [v for v, _ in written]
        first = values[0]
        if not (isinstance(first, E.Sym) and first.name.lower() == "dec"):
            word = first.name if isinstance(first, E.Sym) else None
            self._error("'.ac' sweeps by decades: write '.ac dec N FSTART FSTOP'",
                        first.span or span,
                        f"'{word}' sweeps are not supported" if word in ("lin", "oct", "LIN", "OCT")
                        else "for instance: .ac dec 20 1 100k in=V1 out=vc")
            return []
        rest = values[1:]
        if len(rest) != 3 or any(isinstance(v, E.Sym) for v in rest):
            self._error("'.ac dec' takes three values in order: points a decade, the first and the "
                        "last frequency", span, "for instance: .ac dec 20 1 100k in=V1 out=vc")
            return []
        keys = ("points", "fstart", "fstop")
        return [S.Setting(k, v, v.span or span) for k, v in zip(keys, rest)]

    def end(self, children):
        return None  # SPICE's '.end': nothing follows it (the grammar allows comments only)

    def start(self, children):
        return [c for c in children if c is not None]


def _set_written(num: E.Num, suffix: str) -> None:
    """Keep ``suffix`` on ``num`` (an attribute beside the dataclass's fields: E.Num has no field
    for it, and equality, printing and the .net ignore it)."""
    try:
        object.__setattr__(num, "written", suffix)
    except AttributeError:  # a Num with __slots__: the messages fall back to its unit word
        pass


def written_suffix(num: E.Num) -> str:
    """The letters the user wrote after a literal: ``mH`` of ``10mH``, where ``num.unit`` is the
    unit word ``H`` (and the value 0.01, the prefix applied).  A number not read from a source
    text has only its unit word."""
    return getattr(num, "written", None) or num.unit or ""


def _counts(fn: str, counts: tuple[int, ...]) -> str:
    """``1 or 3 arguments (the series, or the series and a window t0, t1)``."""
    words = {"at": "the series and the time", "time_to": "the series and the level"}
    first = words.get(fn, "the series")
    window = ", then optionally a window t0, t1" if len(counts) > 1 else ""
    return f"{' or '.join(map(str, counts))} arguments ({first}{window})"


def _build(tree, file: str, shift: int, metric: bool = False):
    t = _ToAst(file, shift)
    try:
        out = t.transform(tree)
    except lark.exceptions.VisitError as exc:
        if isinstance(exc.orig_exc, ModelError):
            raise ModelError(t.diags + list(exc.orig_exc.diagnostics)) from None
        raise
    if metric:
        t.accept_reductions(out)
    if t.reductions:  # reductions outside a metric, in the order of their positions
        t.diags.extend(sorted(t.reductions.values(), key=lambda d: (d.span.line, d.span.col)))
    if t.diags:
        raise ModelError(t.diags)
    return out


def statements(tree, file: str, text: str) -> list:
    """The statements of a file parsed from ``"\\n" + text`` (its definitions included, each
    with its description)."""
    lines = text.splitlines()
    out = []
    for s in _build(tree, file, 1):
        if isinstance(s, S.ComponentDef):
            s = S.ComponentDef(s.name, s.ports, s.body, s.span, doc_after(lines, s.span.line), s.file)
        out.append(s)
    return out


def expression(tree, file: str, metric: bool = False) -> E.Expr:
    """One expression parsed from its text as it is (no newline in front); ``metric``: a
    metric's, where the reductions (``final(vx)``) are allowed."""
    return _build(tree, file, 0, metric)


def doc_after(lines: list[str], header_line: int) -> str:
    """The ``*`` comment lines right after a ``.component`` line: the component's description."""
    doc = []
    for ln in lines[header_line:]:
        s = ln.strip()
        if not s.startswith("*"):
            break
        doc.append(s[1:].strip())
    return "\n".join(doc).strip()
