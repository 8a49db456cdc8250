"""Hostile input: names and expressions crafted to inject code are rejected or inert, never run.

Expressions are parsed into trees (never ``eval``-ed as text), and the generated code of the hot
loop (:mod:`eleves_cir.codegen.pysource`) writes only indices and numbers (``x[3]``, ``2.5``): no name of
the netlist reaches it.  Each test compiles and runs such netlists on a tiny stop time and checks
that a sentinel file the payloads would create never appears.
"""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from eleves_cir.codegen import pysource as codegen
from eleves_cir.compiler.passes import compile_program
from eleves_cir.errors import ModelError
from eleves_cir.language.parser import load_program
from eleves_cir.net import read_net, write_net
from eleves_cir.stepping.solver import build_system, simulate

EXAMPLES = Path(__file__).resolve().parents[2] / "netlists" / "examples"


@pytest.fixture
def sentinel(tmp_path):
    path = tmp_path / "pwned"
    yield path
    assert not path.exists(), "a payload was executed"


@pytest.fixture
def generated(monkeypatch):
    """The source text of every module the solver generates during the test."""
    sources: list[str] = []
    real = codegen.load_module

    def spy(source, tag):
        sources.append(source)
        return real(source, tag)

    monkeypatch.setattr(codegen, "load_module", spy)
    return sources


def _compile(text: str):
    return compile_program(load_program(EXAMPLES / "__hostile.cir", text=text)).net


def _payloads(sentinel: Path) -> list[str]:
    s = str(sentinel)
    return [
        f"__import__('os').system('touch {s}')",
        f'__import__("os").system("touch {s}")',
        f"eval(\"open('{s}', 'w')\")",
        f"exec('open(\\'{s}\\', \\'w\\')')",
        f"(lambda: open('{s}', 'w'))()",
        f"open('{s}', 'w').write('x')",
        f"1; import os; os.system('touch {s}')",
        f"1\n__import__('os').system('touch {s}')",
        f"getattr(__builtins__, 'open')('{s}', 'w')",
        "[c for c in ().__class__.__base__.__subclasses__()]",
        "__import__",
        f"x' + open('{s}','w') + '",
    ]


CIRCUIT = """\
.include "electrical.cir"
V1 a gnd vsource V=1
R1 a gnd resistor R=1k
G0 gnd ground
.tran step=1u stop=3u
"""


@pytest.mark.parametrize("where", ["param", "override", "equation", "output", "table", "setting"])
def test_code_in_expressions_is_rejected(where, sentinel, tmp_path):
    for payload in _payloads(sentinel):
        line = payload.replace("\n", " ")
        text = {
            "param": f".param k = {line}\n",
            "override": f"R2 a gnd resistor R={line}\n",
            "equation": f"a.v = {line}\n",
            "output": f".output o = {line}\n",
            "table": f".table t (0, {line}) (1, 2)\n",
            "setting": f".options rtol={line}\n",
        }[where]
        if "\n" in payload and where == "param":
            text = f".param k = {payload}\n"  # a newline ends the statement: two bad lines
        try:
            net = _compile(CIRCUIT + text)
        except ModelError as err:
            assert all(d.span is not None for d in err.diagnostics)
            assert "Traceback" not in err.render()
        else:
            # only what a comment (';') cut off can compile: then it is inert
            assert ";" in payload, f"{payload!r} in {where} compiled"
            simulate(net)
        assert not sentinel.exists(), f"executed: {payload!r} in {where}"


def test_hostile_names_compile_and_run_inertly(sentinel, generated):
    """Names that are Python builtins, dunders and module paths are just names."""
    doc = f"'); __import__('os').system('touch {sentinel}'); ('"
    text = f"""\
.include "electrical.cir"
.component __import__ (os system : electrical)
* {doc}
  .param exec = 1k [ohm] "{doc}"
  .param eval = 0 [A] "{doc}"
  .var __builtins__ = 0 [V] "{doc}"
  __builtins__ = os.v - system.v
  __builtins__ = exec*os.i + eval
  system.i = -os.i
.ends
.param __class__ = 2 [V] "{doc}"
.param globals = 1 [1]
V1 os.path gnd vsource V=__class__*globals
__subclasses__ os.path gnd __import__ exec=500
G0 gnd ground
.output __import__ = os.path.v
.output os.system = __subclasses__.__builtins__
.tran step=1u stop=3u
"""
    net = _compile(text)
    result = simulate(net)
    assert result["__import__"][-1] == pytest.approx(2.0)
    assert result["os.system"][-1] == pytest.approx(2.0)
    text_net = write_net(net)
    assert read_net(text_net, "hostile.net") is not None
    assert generated, "the solver generated no code"
    for src in generated:
        for word in ("__import__", "__builtins__", "__class__", "__subclasses__", "globals",
                     "exec", "eval", "os.", "system", str(sentinel)):
            assert word not in src, f"the netlist name {word!r} reached generated code"


_NUMBER = re.compile(r"(?<![A-Za-z_])\d+\.?\d*(?:[eE][+-]?\d+)?")
_CODE_WORDS = {"out", "abs", "min", "max", "def", "return", "math", "import", "numpy", "numba"}


def _net_words(net) -> set[str]:
    names = ([p.name for p in net.places] + [p.name for p in net.params]
             + [t.name for t in net.transitions] + [o.name for o in net.outputs]
             + [m.name for m in net.modes] + [t.name for t in net.tables])
    words = set(names)
    for n in names:
        words |= {w for w in n.split(".") if len(w) >= 3 and w not in _CODE_WORDS}
    return words


def test_generated_code_holds_only_indices_and_numbers(generated):
    """No string literal and no name of the netlist in the generated code: indices and numbers."""
    nets = []
    for name in ("dc_motor.cir", "hysteresis_rl.cir", "buck_switched.cir", "rc_step.cir"):
        path = EXAMPLES / name
        if path.exists():
            nets.append(compile_program(load_program(path)).net)
            build_system(nets[-1])
    assert generated
    words = set().union(*(_net_words(n) for n in nets))
    for src in generated:
        body = src.replace(codegen.HELPERS, "")
        assert "'" not in body and '"' not in body, "a string literal in generated code"
        idents = set(re.findall(r"[A-Za-z_][A-Za-z0-9_.]*", _NUMBER.sub(" ", body)))
        leaked = {w for i in idents for w in (i, *i.split(".")) if w in words}
        assert not leaked, f"netlist names in generated code: {sorted(leaked)[:5]}"
        for sub in re.findall(r"\b(?:x|out)\[([^\]]*)\]", body):
            assert sub.strip().isdigit(), f"a subscript that is not an index: [{sub}]"


def test_hostile_net_file_is_rejected_or_inert(sentinel):
    """A hand-edited .net with code in names, units, origins and expressions."""
    net = _compile(CIRCUIT + ".output va = a.v\n")
    text = write_net(net)
    payload = f"__import__('os').system('touch {sentinel}')"
    # inert: names, units and origins are data
    inert = (text.replace("R1.R | 1000 | ohm", f"R1.R | 1000 | {payload}")
             .replace("; lib/electrical.cir", f"; {payload}"))
    result = simulate(read_net(inert, "inert.net"))
    assert result["va"][-1] == pytest.approx(1.0)
    # rejected: code where an expression is expected (an output, an arc weight, a parameter)
    lines = text.splitlines()
    tried = 0
    for k, line in enumerate(lines):
        if line.startswith(("va | ", "R1.e1 | R1.p.i | lin | ", "R1.R | ")):
            fields = line.split("|")
            where = 1 if line.startswith(("va", "R1.R")) else 3
            fields[where] = f" {payload} "
            bad = "\n".join(lines[:k] + ["|".join(fields)] + lines[k + 1:]) + "\n"
            with pytest.raises(ModelError) as info:
                simulate(read_net(bad, "bad.net"))
            assert info.value.diagnostics[0].span is not None
            assert info.value.diagnostics[0].span.line == k + 1
            tried += 1
    assert tried == 3
