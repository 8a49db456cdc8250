"""Property-based fuzzing of the compiler and the ``.net`` reader (hypothesis).

Every input either compiles (reads) or fails with a :class:`ModelError` whose diagnostics all carry
a position (``file:line:col``) and render; any other exception (a Python traceback for a user
error) fails the test.  Inputs: the example netlists mutated by characters and by tokens, random
token soup, and ``.net`` texts written by ``write_net`` and then mutated.

About 2,700 examples in all (``max_examples`` below; ``ELEVES_FUZZ_SCALE=10`` for a deeper
local run), in about ten seconds. The examples are derandomized (the same ones on every run, so
that CI judges the change, not the draw); ``ELEVES_FUZZ_RANDOM=1`` draws new ones.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eleves_cir.compiler.passes import compile_program
from eleves_cir.errors import ModelError
from eleves_cir.language.parser import load_program
from eleves_cir.net import read_net, write_net

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "netlists" / "examples"
SOURCES = {p.name: p.read_text(encoding="utf-8") for p in sorted(EXAMPLES.glob("*.cir"))}
NAMES = sorted(SOURCES)
_BASE = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                      HealthCheck.data_too_large],
                 derandomize=os.environ.get("ELEVES_FUZZ_RANDOM", "") != "1")


SCALE = float(os.environ.get("ELEVES_FUZZ_SCALE", "1"))  # more examples for a deep local run


def fuzz(n: int) -> settings:
    return settings(_BASE, max_examples=max(1, int(n * SCALE)))


def _check_error(err: ModelError) -> None:
    assert err.diagnostics, "a ModelError without a diagnostic"
    for d in err.diagnostics:
        assert d.span is not None, f"a diagnostic without a position: {d.message}"
        assert d.span.line >= 1 and d.span.col >= 1, d.span
    text = err.render()
    assert text.startswith(f"{err.diagnostics[0].span}: error: ")


def compile_text(text: str, name: str = "fuzz.cir") -> None:
    """Compile ``text`` as if it were a file of netlists/examples (its includes resolve)."""
    try:
        compile_program(load_program(EXAMPLES / f"__{name}", text=text))
    except ModelError as err:
        _check_error(err)


# ---------------------------------------------------------------------------------------------
# the examples, mutated

ALPHABET = list("()=,.;*+-/^[]\"':@#_\n\t ") + list("aeimMruvxVR019") + ["µ", "Ω", "\r", "\x00", "é"]
TOKEN_RE = re.compile(r"\s+|[A-Za-z_][A-Za-z0-9_.]*|\d+\.?\d*(?:[eE][+-]?\d+)?[A-Za-z]*|\S")


@st.composite
def char_mutants(draw):
    name = draw(st.sampled_from(NAMES))
    text = SOURCES[name]
    for _ in range(draw(st.integers(1, 4))):
        if not text:
            break
        i = draw(st.integers(0, len(text) - 1))
        op = draw(st.sampled_from(["delete", "duplicate", "swap", "insert", "replace"]))
        if op == "delete":
            text = text[:i] + text[i + 1:]
        elif op == "duplicate":
            text = text[:i] + text[i] + text[i:]
        elif op == "swap" and i + 1 < len(text):
            text = text[:i] + text[i + 1] + text[i] + text[i + 2:]
        elif op == "insert":
            text = text[:i] + draw(st.sampled_from(ALPHABET)) + text[i:]
        else:
            text = text[:i] + draw(st.sampled_from(ALPHABET)) + text[i + 1:]
    return name, text


@st.composite
def token_mutants(draw):
    name = draw(st.sampled_from(NAMES))
    toks = TOKEN_RE.findall(SOURCES[name])
    words = [t for t in toks if not t.isspace()]
    for _ in range(draw(st.integers(1, 3))):
        if not toks:
            break
        i = draw(st.integers(0, len(toks) - 1))
        op = draw(st.sampled_from(["delete", "duplicate", "swap", "replace", "newline"]))
        if op == "delete":
            del toks[i]
        elif op == "duplicate":
            toks.insert(i, toks[i])
        elif op == "swap" and i + 2 < len(toks):
            toks[i], toks[i + 2] = toks[i + 2], toks[i]
        elif op == "replace":
            toks[i] = draw(st.sampled_from(words))
        else:
            toks.insert(i, "\n")
    return name, "".join(toks)


@fuzz(900)
@given(char_mutants())
def test_char_mutations_compile_or_fail_cleanly(case):
    name, text = case
    compile_text(text, name)


@fuzz(700)
@given(token_mutants())
def test_token_mutations_compile_or_fail_cleanly(case):
    name, text = case
    compile_text(text, name)


# ---------------------------------------------------------------------------------------------
# token soup

VOCAB = [
    ".include", '"electrical.cir"', '"basic.cir"', '"nofile.cir"', ".param", ".state", ".var", ".mode",
    ".fire", ".in", ".component", ".ends", ".output", ".table", ".tran", ".options", "->", "when",
    "=", "==", "<=", ">", "(", ")", ",", ":", "+", "-", "*", "/", "^", "[V]", "[ohm]", "[table]",
    "[", "]", '"doc"', "1", "0", "1k", "10u", "2.5e-3", "1M", "1meg", "3mH", "12V", ".5", "1e400",
    "R1", "C1", "G0", "X1", "a", "b", "gnd", "p", "n", "p.v", "p.i", "n.i", "x", "y", "u",
    "electrical", "rotational", "signal", "in", "out", "resistor", "capacitor", "ground",
    "vsource", "inductor", "R", "C", "V", "L", "step", "stop", "file", "der", "sin", "lookup",
    "if", "time", "on", "off", "\n", "\n", "\n", "\n+", ";", "*",
]


@fuzz(600)
@given(st.lists(st.sampled_from(VOCAB), min_size=1, max_size=40),
       st.lists(st.sampled_from([" ", " ", "", "\t"]), min_size=40, max_size=40))
def test_token_soup_compiles_or_fails_cleanly(tokens, seps):
    text = "".join(t + s for t, s in zip(tokens, seps))
    compile_text(text)


# ---------------------------------------------------------------------------------------------
# the .net reader

def _nets() -> list[str]:
    out = []
    for name in NAMES:
        try:
            out.append(write_net(compile_program(load_program(EXAMPLES / name)).net))
        except ModelError:  # an example being edited by someone else: skip it
            continue
    return out


NETS = _nets()


def read_text(text: str) -> None:
    try:
        net = read_net(text, "fuzz.net")
    except ModelError as err:
        _check_error(err)
        return
    write_net(net)  # what was read can be written


@st.composite
def net_mutants(draw):
    text = draw(st.sampled_from(NETS))
    lines = text.split("\n")
    for _ in range(draw(st.integers(1, 4))):
        i = draw(st.integers(0, len(lines) - 1))
        op = draw(st.sampled_from(["delete", "duplicate", "swap", "char", "field"]))
        if op == "delete":
            del lines[i]
        elif op == "duplicate":
            lines.insert(i, lines[i])
        elif op == "swap" and i + 1 < len(lines):
            lines[i], lines[i + 1] = lines[i + 1], lines[i]
        elif op == "char" and lines[i]:
            j = draw(st.integers(0, len(lines[i]) - 1))
            lines[i] = lines[i][:j] + draw(st.sampled_from(ALPHABET + ["|", "nan", "inf"])) \
                + lines[i][j + 1:]
        elif op == "field" and "|" in lines[i]:
            fields = lines[i].split("|")
            k = draw(st.integers(0, len(fields) - 1))
            fields[k] = draw(st.sampled_from([" ", " - ", " nan ", " 1e999 ", " x( ", " lin ",
                                              " 1/0 ", " sqrt(-1) ", " foo(1) ", " * ", " 3 "]))
            lines[i] = "|".join(fields)
        if not lines:
            lines = [""]
    return "\n".join(lines)


@pytest.mark.skipif(not NETS, reason="no example compiles")
@fuzz(500)
@given(net_mutants())
def test_net_reader_reads_or_fails_cleanly(text):
    read_text(text)
