"""Golden files are data: every complete system under netlists/ has its .net committed beside it,
and compiling it gives that file byte for byte (regenerate with ``elevesc compile FILE.cir``)."""

import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.net import read_net, write_net

from ..conftest import NETLISTS


def systems():
    """A complete system is a .cir outside the library with a .tran analysis."""
    out = []
    for p in sorted(NETLISTS.rglob("*.cir")):
        if "lib" in p.relative_to(NETLISTS).parts:
            continue
        text = p.read_text(encoding="utf-8")
        if any(line.strip().lower().startswith(".tran") for line in text.splitlines()):
            out.append(p)
    return out


def test_there_are_golden_systems():
    assert len(systems()) >= 4


@pytest.mark.parametrize("cir", systems(), ids=lambda p: str(p.relative_to(NETLISTS)))
def test_golden_net_matches(cir):
    golden = cir.with_suffix(".net")
    assert golden.exists(), f"{golden.name} is missing: run elevesc compile {cir}"
    text = write_net(compile_file(cir).net)
    assert text == golden.read_text(encoding="utf-8"), f"{golden} is stale"


@pytest.mark.parametrize("cir", systems(), ids=lambda p: str(p.relative_to(NETLISTS)))
def test_read_then_write_is_identity(cir):
    text = cir.with_suffix(".net").read_text(encoding="utf-8")
    assert write_net(read_net(text)) == text
