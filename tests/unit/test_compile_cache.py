"""The compile cache (eleves_cir/compiler/cache.py): a hit is the compile it replaces, and every
change the compile could see is a miss: the top file, an included file, a table's CSV file, a
file appearing earlier on the include search path, the compiler, the -I folders.  Damaged
entries and caches that cannot be written are quiet; ELEVES_NO_COMPILE_CACHE switches it off."""

from __future__ import annotations

import hashlib
import os
from types import SimpleNamespace

import pytest

from eleves_cir.compiler import cache
from eleves_cir.compiler.passes import compile_file
from eleves_cir.errors import ModelError
from eleves_cir.net import write_net
from tests.conftest import EXAMPLES, NETLISTS

RC = EXAMPLES / "rc_step.cir"

CELL = """.include "electrical.cir"
.component cell (p n : electrical)
  .param R = 1k [ohm]
  R1 p n resistor R=R
.ends
"""

TOP = """.include "cell.cir"
V1 a gnd vsource V=2
X1 a gnd cell
G0 gnd ground
.output i = X1.R1.p.i
.tran step=1u stop=1m
"""


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    """A cache of this test's own, switched on, and a counter of the compiles that ran."""
    d = tmp_path / "cache"
    monkeypatch.setenv("ELEVES_CACHE", str(d))
    monkeypatch.delenv("ELEVES_NO_COMPILE_CACHE", raising=False)
    monkeypatch.delenv("ELEVES_PATH", raising=False)
    calls = []
    real = cache._compile

    def counting(path, search):
        calls.append(path)
        return real(path, search)

    monkeypatch.setattr(cache, "_compile", counting)
    return SimpleNamespace(path=d, calls=calls)


def entries(c) -> list:
    folder = c.path / "compiled"
    return sorted(folder.glob("*.pickle")) if folder.is_dir() else []


def compiles(c, path, search=None) -> int:
    """How many compiles :func:`cache.compile_cached` ran for ``path`` (0: a hit)."""
    before = len(c.calls)
    cache.compile_cached(path, search)
    return len(c.calls) - before


def _project(tmp_path):
    """A top file including cell.cir from the -I folder lib/."""
    lib = tmp_path / "lib"
    lib.mkdir()
    (lib / "cell.cir").write_text(CELL, encoding="utf-8")
    top = tmp_path / "top.cir"
    top.write_text(TOP, encoding="utf-8")
    return top, lib


@pytest.mark.parametrize("model", [RC, NETLISTS / "ev4wd_paper.cir"], ids=["rc_step", "ev"])
def test_a_hit_is_the_compile(cache_dir, model):
    direct = compile_file(model)
    first = cache.compile_cached(model)
    assert len(cache_dir.calls) == 1 and len(entries(cache_dir)) == 1
    hit = cache.compile_cached(model)
    assert len(cache_dir.calls) == 1  # no second compile
    assert write_net(hit.net) == write_net(first.net) == write_net(direct.net)
    assert hit.net == direct.net
    assert hit.instances == direct.instances
    assert hit.warnings == direct.warnings
    assert hit.analysis_warnings == direct.analysis_warnings


def test_editing_the_top_file_is_a_miss(cache_dir, tmp_path):
    top, lib = _project(tmp_path)
    assert compiles(cache_dir, top, [lib]) == 1
    assert compiles(cache_dir, top, [lib]) == 0
    top.write_text(TOP.replace("V=2", "V=3"), encoding="utf-8")
    assert compiles(cache_dir, top, [lib]) == 1
    assert "3" in write_net(cache.compile_cached(top, [lib]).net)
    assert compiles(cache_dir, top, [lib]) == 0


def test_editing_an_included_file_is_a_miss(cache_dir, tmp_path):
    top, lib = _project(tmp_path)
    before = write_net(cache.compile_cached(top, [lib]).net)
    assert compiles(cache_dir, top, [lib]) == 0
    (lib / "cell.cir").write_text(CELL.replace("R = 1k", "R = 2k"), encoding="utf-8")
    assert compiles(cache_dir, top, [lib]) == 1
    after = write_net(cache.compile_cached(top, [lib]).net)
    assert after != before
    assert after == write_net(compile_file(top, [lib]).net)


def test_a_file_shadowing_an_include_earlier_on_the_search_path_is_a_miss(cache_dir, tmp_path):
    top, lib = _project(tmp_path)
    first = tmp_path / "first"
    first.mkdir()
    assert compiles(cache_dir, top, [first, lib]) == 1
    assert compiles(cache_dir, top, [first, lib]) == 0
    (first / "cell.cir").write_text(CELL.replace("R = 1k", "R = 5k"), encoding="utf-8")
    assert compiles(cache_dir, top, [first, lib]) == 1
    assert write_net(cache.compile_cached(top, [first, lib]).net) == \
        write_net(compile_file(top, [first, lib]).net)
    # and next to the top file, looked in before any -I folder
    (tmp_path / "cell.cir").write_text(CELL.replace("R = 1k", "R = 7k"), encoding="utf-8")
    assert compiles(cache_dir, top, [first, lib]) == 1


def test_another_search_path_is_another_entry(cache_dir, tmp_path):
    top, lib = _project(tmp_path)
    other = tmp_path / "other"
    other.mkdir()
    assert compiles(cache_dir, top, [lib]) == 1
    assert compiles(cache_dir, top, [other, lib]) == 1
    assert compiles(cache_dir, top, [lib]) == 0 and compiles(cache_dir, top, [other, lib]) == 0
    assert len(entries(cache_dir)) == 2


def test_a_changed_compiler_is_a_miss(cache_dir, monkeypatch):
    assert compiles(cache_dir, RC) == 1
    assert compiles(cache_dir, RC) == 0
    monkeypatch.setattr(cache, "compiler_fingerprint", lambda: "another compiler")
    assert compiles(cache_dir, RC) == 1
    assert compiles(cache_dir, RC) == 0


def test_the_fingerprint_is_the_code():
    """The fingerprint reads every .py file of the package and the grammar."""
    names = [name for name, _ in cache._package_files()]
    assert os.path.join("compiler", "passes.py") in names
    assert os.path.join(".", "net.py") in names
    assert "grammar/cir.lark" in names
    fp = cache.compiler_fingerprint()
    assert fp is not None and len(fp) == 64


TABLE_TOP = """.include "electrical.cir"
.table prof file="prof.csv" x=t y=v
V1 a gnd vpwl table=prof
R1 a gnd resistor R=1k
G0 gnd ground
.output va = a.v
.tran step=0.1m stop=2m
"""


def test_editing_a_table_file_is_a_miss(cache_dir, tmp_path):
    (tmp_path / "prof.csv").write_text("t,v\n0,0\n1e-3,2\n", encoding="utf-8")
    top = tmp_path / "t.cir"
    top.write_text(TABLE_TOP, encoding="utf-8")
    assert compiles(cache_dir, top) == 1 and compiles(cache_dir, top) == 0
    (tmp_path / "prof.csv").write_text("t,v\n0,0\n1e-3,3\n", encoding="utf-8")
    assert compiles(cache_dir, top) == 1
    table = cache.compile_cached(top).net.tables[0]
    assert table.ys == (0.0, 3.0)


def test_a_table_file_appearing_where_it_is_looked_for_first_is_a_miss(cache_dir, tmp_path):
    """A '.table' of an included file reads its CSV next to that file, else next to the top
    file: a CSV file appearing next to the included file is the one read from then on."""
    sub = tmp_path / "sub"
    sub.mkdir()
    (sub / "part.cir").write_text('.table prof file="prof.csv" x=t y=v\n', encoding="utf-8")
    (tmp_path / "prof.csv").write_text("t,v\n0,0\n1e-3,2\n", encoding="utf-8")
    top = tmp_path / "t.cir"
    top.write_text('.include "sub/part.cir"\n' + TABLE_TOP.replace(
        '.table prof file="prof.csv" x=t y=v\n', ""), encoding="utf-8")
    assert cache.compile_cached(top).net.tables[0].ys == (0.0, 2.0)
    assert compiles(cache_dir, top) == 0
    (sub / "prof.csv").write_text("t,v\n0,0\n1e-3,4\n", encoding="utf-8")
    assert compiles(cache_dir, top) == 1
    assert cache.compile_cached(top).net.tables[0].ys == (0.0, 4.0)


@pytest.mark.parametrize("damage", ["garbage", "truncated", "other version", "bad pickle",
                                    "empty"])
def test_a_damaged_entry_is_a_quiet_miss_then_replaced(cache_dir, damage):
    good = cache.compile_cached(RC)
    (entry,) = entries(cache_dir)
    data = entry.read_bytes()
    if damage == "garbage":
        entry.write_bytes(b"\x00\x01 not an entry")
    elif damage == "truncated":
        entry.write_bytes(data[: len(data) // 2])
    elif damage == "other version":
        entry.write_bytes(data.replace(b"compiled 1\n", b"compiled 0\n", 1))
    elif damage == "bad pickle":  # an intact checksum over a pickle that does not load
        head, key = data.split(b"\n", 2)[:2]
        payload = b"\x80\x05not a pickle"
        digest = hashlib.sha256(payload).hexdigest().encode()
        entry.write_bytes(head + b"\n" + key + b"\n" + digest + b"\n" + payload)
    else:
        entry.write_bytes(b"")
    assert compiles(cache_dir, RC) == 1
    assert write_net(cache.compile_cached(RC).net) == write_net(good.net)
    assert compiles(cache_dir, RC) == 0  # the entry was written again
    assert entry.read_bytes() == data


def test_a_cache_that_cannot_be_written_is_no_error(cache_dir, tmp_path, monkeypatch):
    blocker = tmp_path / "a file"
    blocker.write_text("in the way", encoding="utf-8")
    monkeypatch.setenv("ELEVES_CACHE", str(blocker))
    assert compiles(cache_dir, RC) == 1
    assert compiles(cache_dir, RC) == 1  # compiled each time, never an error
    assert write_net(cache.compile_cached(RC).net) == write_net(compile_file(RC).net)


def test_a_read_only_cache_folder_is_no_error(cache_dir):
    cache.compile_cached(RC)
    folder = cache_dir.path / "compiled"
    for p in entries(cache_dir):
        p.unlink()
    folder.chmod(0o500)
    try:
        if os.access(folder, os.W_OK):  # root writes anyway: nothing to test
            pytest.skip("the folder stays writable (running as root)")
        assert compiles(cache_dir, RC) == 1 and compiles(cache_dir, RC) == 1
    finally:
        folder.chmod(0o700)


def test_the_variable_switches_it_off(cache_dir, monkeypatch):
    monkeypatch.setenv("ELEVES_NO_COMPILE_CACHE", "1")
    assert compiles(cache_dir, RC) == 1 and compiles(cache_dir, RC) == 1
    assert entries(cache_dir) == []
    monkeypatch.setenv("ELEVES_NO_COMPILE_CACHE", "0")
    assert compiles(cache_dir, RC) == 1 and compiles(cache_dir, RC) == 0


def test_a_failing_compile_stores_nothing(cache_dir, tmp_path):
    bad = tmp_path / "bad.cir"
    bad.write_text('.include "electrical.cir"\nR1 a gnd resistr R=1k\n', encoding="utf-8")
    for _ in range(2):
        with pytest.raises(ModelError, match="resistr"):
            cache.compile_cached(bad)
    assert entries(cache_dir) == [] and len(cache_dir.calls) == 2


def test_the_python_api_is_not_cached(cache_dir):
    compile_file(RC)
    assert entries(cache_dir) == []


def test_the_check_summary_is_kept_with_its_entry(cache_dir):
    from eleves_cir.compiler.result import CheckSummary
    entry = cache.lookup(RC)
    assert entry.check is None
    entry.remember_check(CheckSummary(("w",), True, 2, 1))
    again = cache.lookup(RC)
    assert again.check == CheckSummary(("w",), True, 2, 1)
    assert write_net(again.compiled.net) == write_net(entry.compiled.net)


WARNED = """.include "electrical.cir"
V1 a gnd vsource V=1
R1 a Gnd resistor R=1k
R2 a gnd resistor R=1k
G0 gnd ground
"""


def test_a_hit_quotes_its_warnings_from_the_files(cache_dir, tmp_path, monkeypatch):
    """A hit's warnings render as the compile's, source line and caret included, even where this
    process read another text of the file in between."""
    monkeypatch.chdir(tmp_path)
    top = tmp_path / "w.cir"
    top.write_text(WARNED, encoding="utf-8")
    rendered = [w.render() for w in compile_file(top).warnings + compile_file(top).analysis_warnings]
    assert any("^" in r and "R1 a Gnd resistor" in r for r in rendered), rendered
    cache.compile_cached(top)
    top.write_text("* another text\n" + WARNED, encoding="utf-8")
    cache.compile_cached(top)  # a miss: this process now holds the other text
    top.write_text(WARNED, encoding="utf-8")
    before = len(cache_dir.calls)
    hit = cache.compile_cached(top)
    assert len(cache_dir.calls) == before  # the first entry again
    assert [w.render() for w in hit.warnings + hit.analysis_warnings] == rendered
