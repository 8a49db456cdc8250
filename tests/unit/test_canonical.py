"""The .net is canonical: stable bytes, order-independent, local to a parameter change."""

import difflib

from eleves_cir.compiler.passes import compile_file
from eleves_cir.net import read_net, write_net

from ..conftest import EXAMPLES


def _compile_text(tmp_path, text, name="model.cir", origins=True):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return write_net(compile_file(p).net, origins=origins)


def test_compiling_twice_gives_the_same_bytes():
    a = write_net(compile_file(EXAMPLES / "dc_motor.cir").net)
    b = write_net(compile_file(EXAMPLES / "dc_motor.cir").net)
    assert a == b


def test_read_write_round_trip():
    text = write_net(compile_file(EXAMPLES / "rlc_series.cir").net)
    assert write_net(read_net(text)) == text


def test_instance_order_does_not_matter(tmp_path):
    lines = (EXAMPLES / "dc_motor.cir").read_text().splitlines()
    inst = [i for i, ln in enumerate(lines) if ln[:1].isalpha()]
    shuffled = list(lines)
    for i, j in zip(inst, reversed(inst)):
        shuffled[i] = lines[j]
    assert shuffled != lines
    # the facts are the same bytes; only the "; file:line" origin fields follow the moved lines
    a = _compile_text(tmp_path, "\n".join(lines) + "\n", origins=False)
    b = _compile_text(tmp_path, "\n".join(shuffled) + "\n", origins=False)
    assert a == b
    with_origins = [_compile_text(tmp_path, "\n".join(x) + "\n").splitlines()
                    for x in (lines, shuffled)]
    strip = [[ln.split("  ; ")[0] for ln in w] for w in with_origins]
    assert strip[0] == strip[1]


def test_one_parameter_change_changes_only_its_line(tmp_path):
    text = (EXAMPLES / "dc_motor.cir").read_text()
    changed = text.replace("K=0.05", "K=0.06")
    assert changed != text
    a = _compile_text(tmp_path, text).splitlines()
    b = _compile_text(tmp_path, changed).splitlines()
    diff = [d for d in difflib.unified_diff(a, b, lineterm="", n=0)
            if d[:1] in "+-" and not d.startswith(("+++", "---"))]
    assert diff == ["-M1.K | 0.05 | V*s/rad  ; model.cir:7", "+M1.K | 0.06 | V*s/rad  ; model.cir:7"]
