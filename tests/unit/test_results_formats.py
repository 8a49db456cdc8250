"""Result files as tools read them: CSV with a JSON sidecar, NPZ, MAT and Parquet; the declared
column order in each; atomic writes; old layouts still read."""

import hashlib
import json
import os
import zipfile

import numpy as np
import pandas as pd
import pyarrow.parquet as pq
import pytest
import scipy.io

from eleves_cir.compiler.passes import compile_file
from eleves_cir.errors import ModelError, UsageError
from eleves_cir.net import read_net, write_net
from eleves_cir.results import formats as R
from eleves_cir.results.formats import read_result, sidecar, write_result
from eleves_cir.stepping.solver import Result, run_options, simulate
from tests.circuits import RC_ORDERED

FORMATS = (".csv", ".npz", ".mat", ".parquet")

# outputs declared out of alphabetical order: the result must keep this order
DECLARED = ["vc", "i", "a_sum", "M.x"]
NETLIST = RC_ORDERED + ".output M.x = 2\n.tran step=10u stop=1m interval=50u\n"


@pytest.fixture(scope="module")
def declared_result(tmp_path_factory):
    p = tmp_path_factory.mktemp("net") / "order.cir"
    p.write_text(NETLIST, encoding="utf-8")
    net = compile_file(p).net
    return simulate(net, options=run_options(net, backend="numpy"))


def _special() -> Result:
    x = np.array([0.0, -0.0, 1e-5, 9.999999999999999e-06, 0.1 + 0.2, 1e300, -2.5e-310, 5e-324,
                  np.nan, np.inf, -np.inf, 1e16, 123.0, -7.0])
    return Result({"time": np.arange(len(x), dtype=float), "x": x, "whole": np.full(len(x), 3.0),
                   "switch": np.arange(len(x)) % 2.0,
                   "M1.ia": -x}, {"complete": True, "note": "µ Ω"})


# --------------------------------------------------------------------------------------------
# the declared order

def test_the_net_keeps_the_order_of_the_output_lines(declared_result, tmp_path):
    p = tmp_path / "order.cir"
    p.write_text(NETLIST, encoding="utf-8")
    net = compile_file(p).net
    assert [o.name for o in net.outputs] == DECLARED
    text = write_net(net)
    section = text.split("[outputs]\n")[1].split("\n\n")[0].splitlines()
    assert [ln.split(" | ")[0] for ln in section] == DECLARED
    assert [o.name for o in read_net(text).outputs] == DECLARED
    assert write_net(read_net(text)) == text
    assert declared_result.names == ["time", *DECLARED]


def test_other_sections_stay_sorted_whatever_the_output_order(tmp_path):
    swapped = NETLIST.replace(".output vc = out.v\n.output i = R1.p.i\n",
                              ".output i = R1.p.i\n.output vc = out.v\n")
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    a, b = tmp_path / "a" / "m.cir", tmp_path / "b" / "m.cir"
    a.write_text(NETLIST, encoding="utf-8")
    b.write_text(swapped, encoding="utf-8")
    ta = write_net(compile_file(a).net, origins=False)
    tb = write_net(compile_file(b).net, origins=False)
    assert ta != tb  # the column order is a fact of the model
    assert ta.split("[outputs]")[0] == tb.split("[outputs]")[0]
    assert sorted(ta.splitlines()) == sorted(tb.splitlines())


@pytest.mark.parametrize("suffix", FORMATS)
def test_declared_order_in_every_format(declared_result, tmp_path, suffix):
    out = write_result(declared_result, tmp_path / f"r{suffix}")
    assert read_result(out).names == ["time", *DECLARED]
    # and as the format's own readers see it
    if suffix == ".csv":
        assert list(pd.read_csv(out).columns) == ["time", *DECLARED]
    elif suffix == ".npz":
        assert list(np.load(out).files) == ["time", *DECLARED]
    elif suffix == ".parquet":
        assert pq.read_schema(out).names == ["time", *DECLARED]
    else:
        m = scipy.io.loadmat(out)
        assert [k for k in m if not k.startswith("__")][:5] == ["time", "vc", "i", "a_sum", "M_x"]
        assert [str(np.squeeze(n)) for n in np.ravel(m["eleves_names"])] == ["time", *DECLARED]


def test_duplicate_or_time_outputs_are_errors(tmp_path):
    p = tmp_path / "dup.cir"
    p.write_text(NETLIST.replace(".output M.x = 2", ".output vc = 2\n.output time = 3"),
                 encoding="utf-8")
    with pytest.raises(ModelError) as info:
        compile_file(p)
    msgs = [d.message for d in info.value.diagnostics]
    assert "output 'vc' is defined twice" in msgs
    assert any("cannot be named 'time'" in m for m in msgs)
    assert [d.span.line for d in info.value.diagnostics] == [10, 11]


def test_the_net_reader_refuses_a_repeated_output(declared_result, tmp_path):
    p = tmp_path / "order.cir"
    p.write_text(NETLIST, encoding="utf-8")
    text = write_net(compile_file(p).net)
    bad = text.replace("i | R1.p.i", "vc | R1.p.i")
    with pytest.raises(ModelError, match="output 'vc' appears twice"):
        read_net(bad, "x.net")


# --------------------------------------------------------------------------------------------
# CSV: a plain table, the metadata beside it

def test_pandas_and_numpy_read_the_csv_with_default_arguments(declared_result, tmp_path):
    out = write_result(declared_result, tmp_path / "r.csv")
    df = pd.read_csv(out)
    assert list(df.columns) == ["time", *DECLARED]
    assert len(df) == len(declared_result["time"])
    assert all(df[c].dtype == np.float64 for c in df.columns)  # "M.x" is all 2.0: still floats
    for c in df.columns:
        assert np.array_equal(df[c].to_numpy(), declared_result[c])
    a = np.genfromtxt(out, delimiter=",", names=True)
    assert a.dtype.names == ("time", "vc", "i", "a_sum", "Mx")  # numpy drops '.' from names
    assert np.array_equal(a["vc"], declared_result["vc"])
    assert np.array_equal(a["Mx"], declared_result["M.x"])
    plain = np.loadtxt(out, delimiter=",", skiprows=1)
    assert plain.shape == (len(declared_result["time"]), 5)


@pytest.mark.parametrize("arrow", [False, True], ids=["python", "arrow"])
def test_csv_numbers_read_back_exactly_and_as_floats(tmp_path, monkeypatch, arrow):
    if arrow:  # the large-table paths, taken here on a small table
        monkeypatch.setattr(R, "_CSV_ARROW_FROM", 0)
        monkeypatch.setattr(R, "_CSV_ARROW_READ_FROM", 0)
    res = _special()
    out = write_result(res, tmp_path / "s.csv")
    header, first = out.read_text().splitlines()[:2]
    row = dict(zip(header.split(","), first.split(",")))
    assert row["whole"] == "3.0" and row["switch"] == "0.0" and row["time"] == "0.0"
    back = read_result(out)
    df = pd.read_csv(out)
    for c in res.names:
        assert np.array_equal(back[c], res[c], equal_nan=True), c
        assert df[c].dtype == np.float64, c
        assert np.array_equal(df[c].to_numpy(), res[c], equal_nan=True), c
    assert np.signbit(back["x"][1])  # -0.0 stays negative


def test_the_two_csv_writers_give_the_same_numbers(tmp_path, monkeypatch):
    rng = np.random.default_rng(1)
    res = Result({"time": np.linspace(0, 1, 500), "a": rng.standard_normal(500) * 1e-7,
                  "b": np.round(rng.standard_normal(500) * 100)}, {})
    small = np.loadtxt(write_result(res, tmp_path / "p.csv"), delimiter=",", skiprows=1)
    monkeypatch.setattr(R, "_CSV_ARROW_FROM", 0)
    big = np.loadtxt(write_result(res, tmp_path / "a.csv"), delimiter=",", skiprows=1)
    assert np.array_equal(small, big)


def test_the_sidecar_describes_its_csv(declared_result, tmp_path):
    out = write_result(declared_result, tmp_path / "r.csv")
    side = tmp_path / "r.csv.json"
    assert sidecar(out) == side
    info = json.loads(side.read_text(encoding="utf-8"))
    assert info["table"] == "r.csv"
    assert info["columns"] == ["time", *DECLARED]
    assert info["rows"] == len(declared_result["time"])
    assert info["sha256"] == hashlib.sha256(out.read_bytes()).hexdigest()
    assert info["meta"] == json.loads(json.dumps(declared_result.meta, default=str))
    assert info["meta"]["complete"] is True
    assert read_result(out).meta == info["meta"]


def test_a_csv_without_its_sidecar_reads_without_metadata(declared_result, tmp_path):
    out = write_result(declared_result, tmp_path / "r.csv")
    sidecar(out).unlink()
    back = read_result(out)
    assert back.meta == {} and back.names == ["time", *DECLARED]


def test_a_sidecar_beside_another_table_is_not_believed(declared_result, tmp_path):
    out = write_result(declared_result, tmp_path / "r.csv")
    lines = out.read_text().splitlines(True)
    out.write_text("".join(lines[:-1]))  # an edited table: one row fewer
    with pytest.raises(UsageError, match="describes another table"):
        read_result(out)


def test_the_old_csv_layout_is_still_read(tmp_path):
    p = tmp_path / "old.csv"
    p.write_text('# eleves-cir {"complete": true, "steps": 3}\ntime,b,a\n0.0,1.0,2.0\n1.0,3.0,4.0\n')
    back = read_result(p)
    assert back.names == ["time", "b", "a"] and back.meta == {"complete": True, "steps": 3}
    assert back["a"].tolist() == [2.0, 4.0]


# --------------------------------------------------------------------------------------------
# atomic writes

def _earlier(tmp_path):
    (tmp_path / "r.csv").write_text("time,x\n0.0,1.0\n")
    (tmp_path / "r.csv.json").write_text('{"earlier": true}\n')
    return {p.name: p.read_bytes() for p in tmp_path.iterdir()}


@pytest.mark.parametrize("where", ["table", "between", "sidecar"])
@pytest.mark.parametrize("error", [OSError, KeyboardInterrupt])
def test_a_failed_write_leaves_neither_file_half_written(declared_result, tmp_path, monkeypatch,
                                                         where, error):
    before = _earlier(tmp_path)
    if where == "table":  # half the table written, then the disk fills or Ctrl-C
        def half(cols, f):
            f.write(b"time,vc\n0.0,")
            raise error("disk full")

        monkeypatch.setattr(R, "_write_csv", half)
    elif where == "between":  # the table written whole, the sidecar not yet begun
        def digest(path):
            raise error("stopped")

        monkeypatch.setattr(R, "_file_digest", digest)
    else:  # the sidecar's own write fails
        real_write_text = type(tmp_path).write_text

        def write_text(self, *a, **k):
            if self.name.endswith(".tmp"):
                raise error("no space")
            return real_write_text(self, *a, **k)

        monkeypatch.setattr(type(tmp_path), "write_text", write_text)
    with pytest.raises(error):
        write_result(declared_result, tmp_path / "r.csv")
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert after == before  # the earlier pair untouched, no temporary file left


def test_a_first_write_that_fails_leaves_no_file(declared_result, tmp_path, monkeypatch):
    def digest(path):
        raise OSError("stopped")

    monkeypatch.setattr(R, "_file_digest", digest)
    with pytest.raises(OSError):
        write_result(declared_result, tmp_path / "r.csv")
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("suffix", [".npz", ".mat", ".parquet"])
def test_a_failed_binary_write_leaves_the_earlier_file(declared_result, tmp_path, monkeypatch,
                                                       suffix):
    target = tmp_path / f"r{suffix}"
    target.write_bytes(b"earlier")

    def boom(*a, **k):
        raise KeyboardInterrupt

    if suffix == ".npz":
        monkeypatch.setattr(np.lib.format, "write_array", boom)
    elif suffix == ".mat":
        monkeypatch.setattr(scipy.io, "savemat", boom)
    else:
        monkeypatch.setattr(pq, "write_table", boom)
    with pytest.raises(KeyboardInterrupt):
        write_result(declared_result, target)
    assert [p.name for p in tmp_path.iterdir()] == [target.name]
    assert target.read_bytes() == b"earlier"


def test_written_files_get_ordinary_permissions(declared_result, tmp_path):
    mask = os.umask(0o022)
    os.umask(mask)
    out = write_result(declared_result, tmp_path / "r.csv")
    for p in (out, sidecar(out)):
        assert p.stat().st_mode & 0o777 == 0o666 & ~mask


# --------------------------------------------------------------------------------------------
# NPZ, MAT, Parquet

def test_npz_is_a_dict_of_columns_for_pandas(declared_result, tmp_path):
    out = write_result(declared_result, tmp_path / "r.npz")
    df = pd.DataFrame(dict(np.load(out)))
    assert list(df.columns) == ["time", *DECLARED]
    for c in df.columns:
        assert np.array_equal(df[c].to_numpy(), declared_result[c])
    with np.load(out) as z:
        assert all(z[n].ndim == 1 and z[n].dtype == np.float64 for n in z.files)
    meta = json.loads(zipfile.ZipFile(out).comment)  # the documented way to its metadata
    assert meta["complete"] is True and meta == read_result(out).meta


def test_npz_metadata_beyond_the_zip_comment_is_compressed(tmp_path):
    res = Result({"time": np.zeros(2), "x": np.ones(2)},
                 {"complete": True, "big": [f"loss of component {k}" for k in range(5000)]})
    assert len(json.dumps(res.meta)) > 65535
    out = write_result(res, tmp_path / "r.npz")
    assert read_result(out).meta == res.meta
    assert pd.DataFrame(dict(np.load(out))).shape == (2, 2)


def test_the_old_npz_layout_is_still_read(tmp_path):
    p = tmp_path / "old.npz"
    np.savez(p, time=np.arange(2.0), b=np.ones(2), __meta__=np.array('{"complete": false}'),
             __names__=np.array(["time", "b"]))
    back = read_result(p)
    assert back.names == ["time", "b"] and back.meta == {"complete": False}


def test_parquet_round_trip_with_its_metadata(declared_result, tmp_path):
    out = write_result(declared_result, tmp_path / "r.parquet")
    schema = pq.read_schema(out)
    assert schema.names[0] == "time" and schema.names == ["time", *DECLARED]
    assert all(str(t) == "double" for t in schema.types)
    meta = json.loads(schema.metadata[b"eleves-cir"])
    assert meta == json.loads(json.dumps(declared_result.meta, default=str))
    back = read_result(out)
    assert back.meta == meta
    for c in declared_result.names:
        assert np.array_equal(back[c], declared_result[c])
    df = pd.read_parquet(out)
    assert list(df.columns) == ["time", *DECLARED] and all(df.dtypes == np.float64)


@pytest.mark.parametrize("suffix", FORMATS)
def test_every_format_round_trips_special_values(tmp_path, suffix):
    res = _special()
    back = read_result(write_result(res, tmp_path / f"s{suffix}"))
    assert back.names == res.names and back.meta == res.meta
    for c in res.names:
        assert back[c].dtype == np.float64
        assert np.array_equal(back[c], res[c], equal_nan=True), c


@pytest.mark.parametrize("suffix", [*FORMATS, ".csv-arrow"])
def test_an_empty_result_round_trips(tmp_path, monkeypatch, suffix):
    if suffix == ".csv-arrow":
        monkeypatch.setattr(R, "_CSV_ARROW_READ_FROM", 0)
        suffix = ".csv"
    res = Result({"time": np.zeros(0), "x": np.zeros(0)}, {"complete": False})
    back = read_result(write_result(res, tmp_path / f"e{suffix}"))
    assert back.names == ["time", "x"] and len(back["time"]) == 0
    assert back.meta == {"complete": False}


def test_mat_names_never_take_the_metadata_variables(tmp_path):
    res = Result({"time": np.zeros(2), "eleves_meta": np.ones(2), "a.b": np.ones(2),
                  "a_b": np.zeros(2)}, {"complete": True})
    back = read_result(write_result(res, tmp_path / "m.mat"))
    assert back.names == res.names and back.meta == {"complete": True}
    assert back["a_b"].tolist() == [0.0, 0.0] and back["eleves_meta"].tolist() == [1.0, 1.0]


# --------------------------------------------------------------------------------------------
# files that are not results

@pytest.mark.parametrize("name,data,why", [
    ("e.csv", b"", "it is empty"),
    ("t.csv", b"a,b\n1,x\n", "numbers separated by commas"),
    ("s.csv", b"a,b\n1,2\n3\n", "numbers separated by commas"),
    ("d.csv", b"time,a,a\n1,2,3\n", "appears twice"),
    ("j.npz", b"junk", "not a zip archive"),
    ("j.mat", b"junk", "not a MAT file"),
    ("j.parquet", b"junk", "not a Parquet file"),
    ("x.xlsx", b"", "suffix must be one of"),
])
@pytest.mark.parametrize("arrow", [False, True], ids=["numpy", "arrow"])
def test_a_file_that_is_not_a_result_is_a_clear_error(tmp_path, monkeypatch, name, data, why,
                                                      arrow):
    if arrow:
        monkeypatch.setattr(R, "_CSV_ARROW_READ_FROM", 0)
    p = tmp_path / name
    p.write_bytes(data)
    with pytest.raises(UsageError) as info:
        read_result(p)
    assert why in str(info.value) and name in str(info.value)


@pytest.mark.parametrize("arrow", [False, True], ids=["numpy", "arrow"])
def test_a_csv_with_a_bom_and_crlf_reads(tmp_path, monkeypatch, arrow):
    if arrow:
        monkeypatch.setattr(R, "_CSV_ARROW_READ_FROM", 0)
    p = tmp_path / "w.csv"
    p.write_bytes(b"\xef\xbb\xbftime,x\r\n0.0,1.0\r1.0,2.0\n")  # mixed line ends
    back = read_result(p)
    assert back.names == ["time", "x"] and back["x"].tolist() == [1.0, 2.0]


@pytest.mark.parametrize("suffix", FORMATS)
@pytest.mark.parametrize("damage", ["truncated", "flipped"])
def test_a_damaged_result_is_a_clear_error(declared_result, tmp_path, suffix, damage):
    out = write_result(declared_result, tmp_path / f"r{suffix}")
    data = bytearray(out.read_bytes())
    if damage == "truncated":
        data = data[:len(data) // 2]
    else:
        mid = len(data) // 2
        data[mid:mid + 64] = bytes(b ^ 0x5A for b in data[mid:mid + 64])
    out.write_bytes(bytes(data))
    try:
        back = read_result(out)
    except UsageError as exc:
        assert f"r{suffix}" in str(exc)
        return
    # a damage no reader can see (raw float64 bytes of an .npz) still gives whole columns
    assert suffix == ".npz" and damage == "flipped"
    assert back.names == ["time", *DECLARED]
