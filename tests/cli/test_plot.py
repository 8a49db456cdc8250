"""`elevesc plot` reads every format `run` writes, keeps the declared column order, draws
.png, .svg and .pdf, and says clearly what is wrong with a file it cannot draw."""

import numpy as np
import pytest
from click.testing import CliRunner

from eleves_cir.cli.main import main
from eleves_cir.results.formats import write_result
from eleves_cir.stepping.solver import Result
from tests.circuits import RC_ORDERED

FORMATS = (".csv", ".npz", ".mat", ".parquet")
NETLIST = RC_ORDERED + ".tran step=10u stop=1m interval=50u\n"
ORDER = ["vc", "i", "a_sum"]
MAGIC = {".png": b"\x89PNG", ".pdf": b"%PDF", ".svg": b"<?xml"}


@pytest.fixture(scope="module")
def results(tmp_path_factory):
    """The same run written by `elevesc run` in each format."""
    d = tmp_path_factory.mktemp("runs")
    cir = d / "order.cir"
    cir.write_text(NETLIST, encoding="utf-8")
    out = {}
    for suffix in FORMATS:
        p = d / f"r{suffix}"
        r = CliRunner().invoke(main, ["run", str(cir), "-o", str(p), "--backend", "numpy"])
        assert r.exit_code == 0, r.output
        out[suffix] = p
    return out


def _wrote(output: str) -> list[str]:
    return [ln.split("wrote ", 1)[1] for ln in output.splitlines() if ln.startswith("wrote ")]


@pytest.mark.parametrize("suffix", FORMATS)
def test_plot_reads_every_format_into_a_folder_in_declared_order(results, tmp_path, suffix):
    d = tmp_path / "figs"
    r = CliRunner().invoke(main, ["plot", str(results[suffix]), "-o", str(d)])
    assert r.exit_code == 0, r.output
    names = [p.rsplit("/", 1)[1] for p in _wrote(r.output)]
    assert names == ["01_vc.png", "02_i.png", "03_a_sum.png"]
    assert sorted(p.name for p in d.iterdir()) == names  # a file listing shows the same order
    assert all((d / n).read_bytes()[:4] == MAGIC[".png"] for n in names)


@pytest.mark.parametrize("suffix", FORMATS)
@pytest.mark.parametrize("fig", [".png", ".svg", ".pdf"])
def test_plot_one_file_of_chosen_columns(results, tmp_path, suffix, fig):
    out = tmp_path / f"f{fig}"
    r = CliRunner().invoke(main, ["plot", str(results[suffix]), "-y", "i", "-y", "vc", "-o",
                                  str(out)])
    assert r.exit_code == 0, r.output
    assert out.read_bytes()[:len(MAGIC[fig])] == MAGIC[fig]


@pytest.mark.parametrize("fmt", ["svg", "pdf"])
def test_plot_folder_in_another_format(results, tmp_path, fmt):
    d = tmp_path / "figs"
    r = CliRunner().invoke(main, ["plot", str(results[".parquet"]), "-o", str(d), "--format", fmt])
    assert r.exit_code == 0, r.output
    assert sorted(p.name for p in d.iterdir()) == [f"01_vc.{fmt}", f"02_i.{fmt}",
                                                    f"03_a_sum.{fmt}"]


def test_plot_one_file_without_y_stacks_every_column_in_order(results, tmp_path, monkeypatch):
    import eleves_cir.results.plot as P
    seen = []
    real = P._save

    def save(fig, path):
        seen.append([ax.get_ylabel() for ax in fig.axes])
        return real(fig, path)

    monkeypatch.setattr(P, "_save", save)
    out = tmp_path / "all.svg"
    r = CliRunner().invoke(main, ["plot", str(results[".npz"]), "-o", str(out)])
    assert r.exit_code == 0, r.output
    # the declared order, each axis with its unit where the net knows one
    assert seen == [["vc [V]", "i [A]", "a_sum"]] and [s.split(" [")[0] for s in seen[0]] == ORDER
    assert out.read_bytes()[:5] == MAGIC[".svg"]


def test_run_plot_keeps_the_declared_order(tmp_path):
    cir = tmp_path / "order.cir"
    cir.write_text(NETLIST, encoding="utf-8")
    r = CliRunner().invoke(main, ["run", str(cir), "-o", str(tmp_path / "r.csv"), "--backend",
                                  "numpy", "--plot", str(tmp_path / "figs")])
    assert r.exit_code == 0, r.output
    assert [p.rsplit("/", 1)[1] for p in _wrote(r.output)[1:]] == [
        "01_vc.png", "02_i.png", "03_a_sum.png"]


def test_plot_of_a_header_only_csv_is_a_clear_error(tmp_path):
    p = tmp_path / "h.csv"
    p.write_text("time,vc,i\n")
    r = CliRunner().invoke(main, ["plot", str(p), "-o", str(tmp_path / "f.png")])
    assert r.exit_code == 2
    assert "Traceback" not in r.output and isinstance(r.exception, SystemExit)
    assert "h.csv' has no samples to draw" in r.output
    assert not (tmp_path / "f.png").exists()


def test_plot_of_a_written_empty_result(tmp_path):
    p = write_result(Result({"time": np.zeros(0), "x": np.zeros(0)}, {"complete": False}),
                     tmp_path / "e.parquet")
    r = CliRunner().invoke(main, ["plot", str(p), "-o", str(tmp_path / "figs")])
    assert r.exit_code == 2 and "has no samples to draw" in r.output
    assert isinstance(r.exception, SystemExit)


@pytest.mark.parametrize("name,data,why", [
    ("e.csv", b"", "it is empty"),
    ("n.csv", b"a,b\n1.0,2.0\n", "has no 'time' column"),
    ("t.csv", b"time\n0.0\n1.0\n", "no columns to draw besides 'time'"),
    ("j.npz", b"junk", "not a zip archive"),
    ("j.mat", b"junk", "not a MAT file"),
    ("j.parquet", b"junk", "not a Parquet file"),
])
def test_plot_of_a_file_it_cannot_draw(tmp_path, name, data, why):
    p = tmp_path / name
    p.write_bytes(data)
    r = CliRunner().invoke(main, ["plot", str(p), "-o", str(tmp_path / "f.png")])
    assert r.exit_code == 2, r.output
    assert why in r.output and name in r.output
    assert isinstance(r.exception, SystemExit)


def test_plot_refuses_a_figure_name_it_cannot_write(results, tmp_path):
    r = CliRunner().invoke(main, ["plot", str(results[".csv"]), "-o", str(tmp_path / "f.jpg")])
    assert r.exit_code == 2 and "a figure's name ends in .png, .svg, .pdf" in r.output
    assert not (tmp_path / "f.jpg").exists()
    r = CliRunner().invoke(main, ["plot", str(results[".csv"]), "-y", "vc", "-o",
                                  str(tmp_path / "f.gif")])
    assert r.exit_code == 2 and "a figure's name ends in" in r.output


def test_plot_an_unknown_column(results, tmp_path):
    r = CliRunner().invoke(main, ["plot", str(results[".mat"]), "-y", "VC", "-o",
                                  str(tmp_path / "f.png")])
    assert r.exit_code == 2 and "no column 'VC'" in r.output and "did you mean 'vc'" in r.output
