"""Files as people have them: a UTF-8 byte-order mark and mixed line endings, in a .cir, an
included file, a .net and a table's CSV; error positions stay right with them."""

import pytest
from click.testing import CliRunner

from eleves_cir.cli.main import main
from eleves_cir.compiler.passes import compile_file
from eleves_cir.errors import ModelError
from eleves_cir.language.sources import NotUTF8, normalize_source, read_source
from eleves_cir.net import load_net, write_net

from ..conftest import EXAMPLES

BOM = b"\xef\xbb\xbf"
RC = (EXAMPLES / "rc_step.cir").read_bytes()


def _mixed(data: bytes) -> bytes:
    """The same lines, ended in turn by \\r, \\r\\n and \\n (never a \\r then an empty line's
    \\n, which would read as one \\r\\n)."""
    lines = data.split(b"\n")
    ends = (b"\r", b"\r\n", b"\n")
    return b"".join(ln + ends[k % 3] for k, ln in enumerate(lines[:-1])) + lines[-1]


def _net(path):
    return write_net(compile_file(path).net, origins=False)


def test_normalize_source():
    assert normalize_source("\ufeffa\r\nb\rc\nd") == "a\nb\nc\nd"
    assert normalize_source("a\r\r\nb") == "a\n\nb"  # \r then \r\n: two line ends
    assert normalize_source("x\ufeffy") == "x\ufeffy"  # only a leading mark is dropped


def test_read_source_reports_where_bytes_are_not_utf8(tmp_path):
    p = tmp_path / "bad.cir"
    p.write_bytes(b"a\rbb\r\ncc\xffd")
    with pytest.raises(NotUTF8) as info:
        read_source(p)
    assert (info.value.line, info.value.col, info.value.byte) == (3, 3, 9)


@pytest.mark.parametrize("variant", ["bom", "mixed", "bom+mixed", "crlf", "cr"])
def test_a_cir_as_editors_write_it_compiles_to_the_same_net(tmp_path, variant):
    data = RC
    if "mixed" in variant:
        data = _mixed(data)
    if variant == "crlf":
        data = data.replace(b"\n", b"\r\n")
    if variant == "cr":
        data = data.replace(b"\n", b"\r")
    if "bom" in variant:
        data = BOM + data
    p = tmp_path / "rc_step.cir"
    p.write_bytes(data)
    ref = tmp_path / "ref" / "rc_step.cir"
    ref.parent.mkdir()
    ref.write_bytes(RC)
    assert _net(p) == _net(ref)


def test_an_included_file_with_a_bom_and_mixed_endings(tmp_path):
    (tmp_path / "part.cir").write_bytes(BOM + _mixed(b"* a part\r\n.param tau = 1m [s]\n"
                                                     b".param V = 10 [V]\n"))
    main_text = RC.replace(b'.include "electrical.cir"', b'.include "electrical.cir"\r\n'
                           b'.include "part.cir"')
    main_text = b"\n".join(ln for ln in main_text.split(b"\n") if not ln.startswith(b".param"))
    (tmp_path / "m.cir").write_bytes(BOM + main_text)
    net = compile_file(tmp_path / "m.cir").net
    assert {p.name for p in net.params} >= {"tau", "V"}


@pytest.mark.parametrize("bom", [False, True])
def test_error_position_with_mixed_line_endings(tmp_path, bom):
    # line 1 ends in \r\n, line 2 in \r, line 3 in \n; the error is on line 4, column 13
    text = (b"* a comment\r\n.param a = 1\r.param b = 2\n.param c = = 3\r\n")
    p = tmp_path / "m.cir"
    p.write_bytes((BOM if bom else b"") + text)
    with pytest.raises(ModelError) as info:
        compile_file(p)
    d = info.value.diagnostics[0]
    assert (d.span.line, d.span.col) == (4, 12)
    rendered = info.value.render()
    assert ".param c = = 3" in rendered
    # the caret sits under the second '=' of the quoted line
    lines = rendered.splitlines()
    quoted = next(k for k, ln in enumerate(lines) if ".param c = = 3" in ln)
    assert lines[quoted + 1].index("^") == lines[quoted].index("= 3")


def test_error_position_on_the_first_line_after_a_bom(tmp_path):
    p = tmp_path / "m.cir"
    p.write_bytes(BOM + b".param x = = 1\r\n")
    with pytest.raises(ModelError) as info:
        compile_file(p)
    assert str(info.value.diagnostics[0].span).endswith("m.cir:1:12")


def test_a_net_with_a_bom_and_crlf_reads_the_same(tmp_path):
    text = (EXAMPLES / "rc_step.net").read_bytes()
    p = tmp_path / "rc_step.net"
    p.write_bytes(BOM + _mixed(text))
    assert load_net(p) == load_net(EXAMPLES / "rc_step.net")


def test_error_position_in_a_net_with_mixed_endings(tmp_path):
    text = (EXAMPLES / "rc_step.net").read_bytes()
    lines = text.split(b"\n")
    k = lines.index(b"[params]") + 1
    lines[k] = b"V | 10 * * 2 | V"
    p = tmp_path / "m.net"
    p.write_bytes(BOM + _mixed(b"\n".join(lines)))
    with pytest.raises(ModelError) as info:
        load_net(p)
    span = info.value.diagnostics[0].span
    assert (span.line, span.col) == (k + 1, 10)


def test_a_net_that_is_not_text_is_an_error_not_a_traceback(tmp_path):
    p = tmp_path / "x.net"
    p.write_bytes(b"\xff\xfe\x00")
    r = CliRunner().invoke(main, ["check", str(p)])
    assert r.exit_code == 1
    assert "x.net:1:1: error:" in r.output and "not UTF-8" in r.output
    assert "Traceback" not in r.output


def test_a_table_csv_with_a_bom_and_crlf(tmp_path):
    (tmp_path / "t.csv").write_bytes(BOM + b"time_s,speed\r\n0,0\r1,2\n2,4\r\n")
    (tmp_path / "m.cir").write_text(
        '.include "electrical.cir"\n.table tab file="t.csv" x=time_s y=speed\n'
        "V1 a gnd vpwl table=tab\nR1 a gnd resistor R=1\nG0 gnd ground\n"
        ".output v = a.v\n.tran step=1m stop=2 interval=1m\n", encoding="utf-8")
    net = compile_file(tmp_path / "m.cir").net
    assert net.tables[0].xs == (0.0, 1.0, 2.0) and net.tables[0].ys == (0.0, 2.0, 4.0)


def test_the_cli_accepts_a_bom_cir(tmp_path):
    p = tmp_path / "rc.cir"
    p.write_bytes(BOM + _mixed(RC))
    r = CliRunner().invoke(main, ["check", str(p)])
    assert r.exit_code == 0, r.output
