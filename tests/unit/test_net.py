"""atomic_write (eleves_cir/net.py): a new file gets the permissions open() would give it, a
replaced file keeps its own, and a failed write leaves neither a file nor a temporary."""

import os
import stat

import pytest

from eleves_cir.net import atomic_write


def _mode(path):
    return stat.S_IMODE(path.stat().st_mode)


def test_a_new_file_gets_the_umask_permissions_not_mkstemps(tmp_path):
    mask = os.umask(0o022)
    try:
        atomic_write(tmp_path / "out.csv", "a,b\n")
        assert _mode(tmp_path / "out.csv") == 0o644
    finally:
        os.umask(mask)


def test_a_replaced_file_keeps_its_permissions(tmp_path):
    path = tmp_path / "model.net"
    path.write_text("old\n")
    path.chmod(0o640)
    atomic_write(path, b"new\n")
    assert path.read_bytes() == b"new\n"
    assert _mode(path) == 0o640


def test_a_failed_write_leaves_nothing(tmp_path):
    with pytest.raises(TypeError):
        atomic_write(tmp_path / "x.txt", 12345)  # not text, not bytes
    assert list(tmp_path.iterdir()) == []


def _events_header(text: str) -> list[str]:
    lines = text.splitlines()
    k = lines.index("[events]")
    return [ln for ln in lines[k + 1:k + 2] if ln.startswith("*")]


def test_the_net_says_how_its_events_will_be_located(tmp_path):
    """[events] opens with a comment (readers skip it) counting the events whose guard is of
    time alone (located exactly) and on places (on the step's interpolant); with
    locate_events = 0, fired on the grid.  The net reads back the same."""
    from eleves_cir.compiler.passes import compile_file
    from eleves_cir.net import load_net, write_net
    src = tmp_path / "m.cir"
    base = """.include "electrical.cir"
.include "switching.cir"
V1 a gnd vsource V=1
S1 a b fault_open t_fault=1m
R1 b gnd resistor R=1k
C1 b gnd capacitor C=1u
G0 gnd ground
.tran step=10u stop=2m
"""
    src.write_text(base, encoding="utf-8")
    net = compile_file(src).net
    text = write_net(net)
    assert _events_header(text) == [
        "* 1 event(s), each located within its step: 1 with a guard of time alone (exactly), "
        "0 with a guard on places (on the step's interpolant)"]
    path = tmp_path / "m.net"
    path.write_text(text, encoding="utf-8")
    assert write_net(load_net(path)) == text
    src.write_text(base + ".options locate_events=0\n", encoding="utf-8")
    grid = write_net(compile_file(src).net)
    assert _events_header(grid) == ["* 1 event(s), fired on the step grid (locate_events = 0)"]
