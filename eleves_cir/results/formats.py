"""Stage 5: a run's result on disk, by the output's suffix: ``.csv``, ``.npz``, ``.mat`` or
``.parquet``; and reading any of them back.

Every format holds the same table: ``time`` first, then the outputs in the order of the
``.output`` lines (every place of the net, sorted, when there are none), all float64; and the
same metadata, a JSON object (``complete``, ``steps``, ``t_end``, ``error`` of a failed run, ...).
Each format is laid out so that the usual tools read it with their default arguments:

``.csv``
    A plain table: one header line of column names, then one line of numbers a sample (each
    number in the shortest text that reads back to the same float64, whole numbers with
    ``.0``).  ``pandas.read_csv(path)`` and ``numpy.genfromtxt(path, delimiter=",",
    names=True)`` read it.  The metadata goes in a sidecar ``path.json`` (``result.csv`` ->
    ``result.csv.json``): ``{"table": "result.csv", "columns": [...], "rows": N, "sha256": ...,
    "meta": {...}}``; ``sha256`` is that of the CSV file, so a sidecar left beside another CSV
    (an edited table, a renamed file) is told apart rather than believed.
``.npz``
    One 1-d float64 entry a column and nothing else, in column order, so that
    ``pandas.DataFrame(dict(numpy.load(path)))`` is the table.  The metadata is the zip archive's
    comment, which ``numpy.load`` does not read: ``json.loads(zipfile.ZipFile(path).comment)``
    (metadata beyond the comment's 65,535 bytes is stored zlib-compressed there, and
    :func:`read_meta` reads both).
``.mat``
    One column vector a column, named for MATLAB (``M1.ia`` -> ``M1_ia``), ``eleves_names`` (the
    original names, in column order), ``eleves_vars`` (their MATLAB names) and ``eleves_meta``
    (the JSON text).
``.parquet``
    One float64 column a column, in column order (pyarrow); the metadata in the file's key-value
    metadata under ``eleves-cir``: ``json.loads(pyarrow.parquet.read_schema(path).metadata[
    b"eleves-cir"])``.

Every write is atomic: each file (the CSV and its sidecar together) goes to a temporary file in
the same folder, and only when all are written are they renamed into place; a write that fails
or is interrupted removes its temporary files and leaves any earlier result as it was.  A failed
or interrupted *run* is written whole up to its last good step and marked ``"complete": false``.
"""

from __future__ import annotations

import io
import json
import re
import warnings
from pathlib import Path

import numpy as np

from ..errors import UsageError
from ..net import atomic_files
from ..stepping.solver import Result

SUFFIXES = (".csv", ".npz", ".mat", ".parquet")
META_KEY = "eleves-cir"  # the parquet key-value metadata entry
SIDECAR_SUFFIX = ".json"
_ZIP_COMMENT_MAX = 65535
_CSV_CHUNK = 100_000  # rows formatted at a time (memory stays bounded on 7 M rows)
_CSV_ARROW_FROM = 2_000_000  # numbers in a CSV from which Arrow formats them
_CSV_ARROW_READ_FROM = 32 << 20  # bytes of a CSV from which Arrow parses it


def _meta_json(result: Result) -> str:
    return json.dumps(result.meta, sort_keys=True, default=str)


def sidecar(path: str | Path) -> Path:
    """The metadata file of a CSV result: ``result.csv`` -> ``result.csv.json``."""
    path = Path(path)
    return path.with_name(path.name + SIDECAR_SUFFIX)


def _columns(result: Result) -> list[tuple[str, np.ndarray]]:
    """The table in column order, time first, every column float64."""
    names = result.names
    if "time" in names:
        names = ["time"] + [n for n in names if n != "time"]
    return [(n, np.ascontiguousarray(result.columns[n], dtype=np.float64)) for n in names]


def _write_csv(cols: list[tuple[str, np.ndarray]], f) -> None:
    """The CSV table into the binary file ``f``: the header, then blocks of rows.

    Every number is the shortest text that reads back to the same float64, whole numbers with
    ``.0`` so that every column reads as floats (pandas takes a column of ``0`` and ``1`` for
    integers).  Small tables are formatted by Python (``repr``: ``1e-05``), large ones by Arrow,
    about 3x faster (``0.00001``): the two differ only in notation, and pyarrow's import (0.1-0.2
    s) is paid only where it is a small part of the write.
    """
    f.write((",".join(n for n, _ in cols) + "\n").encode("utf-8"))
    rows = len(cols[0][1]) if cols else 0
    if rows * len(cols) < _CSV_ARROW_FROM:
        for start in range(0, rows, _CSV_CHUNK):
            block = np.column_stack([c[start:start + _CSV_CHUNK] for _, c in cols]).tolist()
            f.write("".join(",".join(map(repr, row)) + "\n" for row in block).encode("utf-8"))
        return
    pa, _ = _pyarrow()
    import pyarrow.compute as pc
    import pyarrow.csv as pcsv
    options = pcsv.WriteOptions(include_header=False, quoting_style="none")
    dot0 = pa.scalar(".0")
    for start in range(0, rows, _CSV_CHUNK):
        texts = []
        for _, c in cols:
            t = pc.cast(pa.array(c[start:start + _CSV_CHUNK], pa.float64()), pa.string())
            whole = pc.match_substring_regex(t, r"^-?[0-9]+$")
            texts.append(pc.if_else(whole, pc.binary_join_element_wise(t, dot0, ""), t))
        pcsv.write_csv(pa.table(texts, names=[f"c{k}" for k in range(len(texts))]), f, options)


def to_csv(result: Result) -> str:
    """The CSV table's text (no metadata: that goes in the sidecar)."""
    buf = io.BytesIO()
    _write_csv(_columns(result), buf)
    return buf.getvalue().decode("utf-8")


def write_csv_table(result: Result, f) -> None:
    """The CSV table (no metadata) into the binary stream ``f``, block by block (``elevesc run
    -o -``: standard output)."""
    _write_csv(_columns(result), f)


def mat_name(name: str) -> str:
    """A MATLAB-valid variable name for a column (``M1.ia`` -> ``M1_ia``)."""
    s = re.sub(r"[^A-Za-z0-9_]", "_", name)
    if not s or not s[0].isalpha():
        s = "v_" + s
    return s[:63]


def _mat_names(names: list[str]) -> dict[str, str]:
    """MATLAB name -> column name, unique, and never one of the metadata variables."""
    used: dict[str, str] = {}
    reserved = {"eleves_meta", "eleves_names", "eleves_vars"}
    for n in names:
        m = mat_name(n)
        k = 0
        while m in used or m in reserved:
            k += 1
            m = f"{mat_name(n)[:58]}_{k}"
        used[m] = n
    return used


def _zip_comment(meta: str) -> bytes:
    data = meta.encode("utf-8")
    if len(data) <= _ZIP_COMMENT_MAX:
        return data
    import zlib
    packed = zlib.compress(data, 9)
    if len(packed) > _ZIP_COMMENT_MAX:
        raise UsageError(f"the result's metadata ({len(data)} bytes) does not fit in an .npz",
                         hint="write a .csv, .mat or .parquet result")
    return packed


def write_result(result: Result, path: str | Path) -> Path:
    """Write ``result`` to ``path``; the format follows the suffix (see the module's docstring)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise UsageError(f"cannot write '{path}': the output's suffix must be one of "
                         f"{', '.join(SUFFIXES)}")
    cols = _columns(result)
    meta = _meta_json(result)
    if suffix == ".csv":
        side = sidecar(path)
        with atomic_files(path, side) as (tmp, tmp_side):
            with open(tmp, "wb") as f:
                _write_csv(cols, f)
            info = {"table": path.name, "columns": [n for n, _ in cols],
                    "rows": len(cols[0][1]) if cols else 0, "sha256": _file_digest(tmp),
                    "meta": json.loads(meta)}
            tmp_side.write_text(json.dumps(info, indent=1, sort_keys=False) + "\n",
                                encoding="utf-8")
    elif suffix == ".npz":
        comment = _zip_comment(meta)
        import zipfile
        with atomic_files(path) as (tmp,):
            with zipfile.ZipFile(tmp, "w", zipfile.ZIP_STORED, allowZip64=True) as z:
                for n, c in cols:
                    with z.open(n + ".npy", "w", force_zip64=True) as f:
                        np.lib.format.write_array(f, c, allow_pickle=False)
                z.comment = comment
    elif suffix == ".mat":
        import scipy.io
        used = _mat_names([n for n, _ in cols])
        by_name = dict(cols)
        with atomic_files(path) as (tmp,):
            scipy.io.savemat(tmp, {**{m: by_name[n] for m, n in used.items()},
                                   "eleves_meta": meta,
                                   "eleves_names": np.array(list(used.values()), dtype=object),
                                   "eleves_vars": np.array(list(used), dtype=object)},
                             do_compression=True, oned_as="column")
    else:
        pa, pq = _pyarrow()
        # the pages carry checksums; the footer's key-value metadata has none, so it carries
        # its own digest (a damaged metadata string is refused, not read as other metadata)
        table = pa.table({n: pa.array(c, type=pa.float64()) for n, c in cols},
                         metadata={META_KEY: meta, META_KEY + "-sha256": _digest(meta)})
        with atomic_files(path) as (tmp,):
            # zstd without dictionaries: samples of a float seldom repeat (a dictionary only
            # costs), and zstd is read by every Parquet reader in use (arrow, pandas, polars,
            # duckdb, Spark): 204 against 288 bytes a row on the hysteresis EV, 6x faster
            pq.write_table(table, tmp, compression="zstd", use_dictionary=False,
                           write_page_checksum=True)  # a damaged page is found on reading
    return path


def _pyarrow():
    try:
        import pyarrow as pa
        import pyarrow.parquet as pq
    except ImportError:  # pragma: no cover - a dependency of the package
        raise UsageError("Parquet results need pyarrow", hint="pip install pyarrow") from None
    return pa, pq


# ---------------------------------------------------------------------------------------------
# reading

def _bad(path: Path, why: str, hint: str | None = None) -> UsageError:
    return UsageError(f"cannot read '{path}': {why}", hint=hint)


def read_meta(path: str | Path) -> dict:
    """The metadata of a result file of any format (``{}`` when it has none)."""
    return read_result(path).meta


def read_result(path: str | Path) -> Result:
    """Read a result written by :func:`write_result`, in any of its formats.

    Columns come back in the file's order.  A file that is not such a result raises
    :class:`~eleves_cir.errors.UsageError` naming the file and what is wrong with it.
    """
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise UsageError(f"cannot read '{path}': the result's suffix must be one of "
                         f"{', '.join(SUFFIXES)}")
    if not path.is_file():
        raise _bad(path, "no such file" if not path.exists() else "not a file")
    reader = {".csv": _read_csv, ".npz": _read_npz, ".mat": _read_mat,
              ".parquet": _read_parquet}[suffix]
    try:
        return reader(path)
    except UsageError:
        raise
    except OSError as exc:
        raise _bad(path, exc.strerror or str(exc)) from None
    except (ValueError, KeyError, TypeError, EOFError) as exc:
        raise _bad(path, f"not an eleves-cir {suffix} result ({exc})") from None
    except Exception as exc:  # whatever else a damaged file makes a third-party reader raise
        raise _bad(path, f"a damaged {suffix} file ({type(exc).__name__}: {str(exc)[:120]})") \
            from None


def _read_csv(path: Path) -> Result:
    # utf-8-sig drops a byte-order mark, newline=None reads \r\n, \r and \n alike
    with open(path, encoding="utf-8-sig", newline=None) as f:
        try:
            first = f.readline()
            meta: dict = {}
            if first.startswith("# eleves-cir "):  # the layout before the sidecar: still read
                meta = json.loads(first[len("# eleves-cir "):])
                first = f.readline()
            if not first.strip():
                raise _bad(path, "it is empty: a result's first line names its columns")
            names = [n.strip().strip('"') for n in first.rstrip("\n").split(",")]
            if len(set(names)) != len(names):
                seen: set[str] = set()
                dup = next(n for n in names if n in seen or seen.add(n))
                raise _bad(path, f"the column '{dup}' appears twice in its header")
            if path.stat().st_size >= _CSV_ARROW_READ_FROM:
                columns = _read_csv_arrow(path, names, 2 if meta else 1)
            else:
                with warnings.catch_warnings():
                    warnings.simplefilter("ignore", UserWarning)  # "empty input": a header only
                    table = np.loadtxt(f, delimiter=",", ndmin=2, dtype=np.float64)
                if table.size and table.shape[1] != len(names):
                    raise _bad(path, f"its rows have {table.shape[1]} values, its header "
                               f"{len(names)} names")
                columns = ([table[:, k].copy() for k in range(len(names))] if table.size
                           else [np.zeros(0) for _ in names])
        except UnicodeDecodeError as exc:
            raise _bad(path, f"not UTF-8 text ({exc.reason})") from None
        except ValueError as exc:
            raise _bad(path, f"its rows must be {len(names)} numbers separated by commas "
                       f"({exc})") from None
    rows = len(columns[0])
    cols = dict(zip(names, columns))
    side = sidecar(path)
    if not meta and side.is_file():
        meta = _sidecar_meta(side, path, names, rows)
    return Result(cols, meta)


def _read_csv_arrow(path: Path, names: list[str], skip: int) -> list[np.ndarray]:
    """The columns of a large CSV, parsed by Arrow (multi-threaded, faster than loadtxt)."""
    pa, _ = _pyarrow()
    import pyarrow.csv as pcsv
    table = pcsv.read_csv(path, read_options=pcsv.ReadOptions(skip_rows=skip, column_names=names),
                          convert_options=pcsv.ConvertOptions(
                              null_values=[], column_types=dict.fromkeys(names, pa.float64())))
    return [table.column(k).to_numpy().astype(np.float64, copy=False) for k in range(len(names))]


def _file_digest(path: Path) -> str:
    import hashlib
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _sidecar_meta(side: Path, path: Path, names: list[str], rows: int) -> dict:
    try:
        info = json.loads(side.read_text(encoding="utf-8"))
        if isinstance(info, dict) and info.get("analysis") == "ac" and "meta" not in info:
            # elevesc ac's own table and sidecar: "delete it" was the hint for that too
            raise _bad(path, "it is the frequency response that 'elevesc ac' wrote (its "
                       f"metadata in '{side.name}'), not a transient result",
                       "draw its Bode plots with 'elevesc ac MODEL ... --plot DIR'; pandas reads "
                       f"the table as it is: pandas.read_csv('{path.name}')")
        meta, columns, digest = info["meta"], info["columns"], info["sha256"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise _bad(side, f"not the metadata of an eleves-cir CSV result ({exc})",
                   f"delete it to read '{path.name}' without metadata") from None
    if columns != names or info.get("rows") != rows or digest != _file_digest(path):
        raise _bad(side, f"it describes another table than '{path.name}' (its columns, rows or "
                   "checksum differ: the CSV was edited, or the two files come from different "
                   "runs)", f"delete it to read '{path.name}' without metadata, or run again")
    return meta


def _read_npz(path: Path) -> Result:
    import zipfile
    import zlib
    try:
        return _read_npz_zip(path)
    except (zipfile.BadZipFile, zlib.error) as exc:
        raise _bad(path, f"a damaged .npz ({exc})") from None


def _read_npz_zip(path: Path) -> Result:
    import zipfile
    import zlib
    if not zipfile.is_zipfile(path):
        raise _bad(path, "not a zip archive (an .npz is one)")
    with np.load(path, allow_pickle=False) as z:
        files = list(z.files)
        if "__names__" in files:  # the layout before the zip comment: still read
            names = [str(n) for n in z["__names__"]]
            return Result({n: np.asarray(z[n], dtype=np.float64) for n in names},
                          json.loads(str(z["__meta__"])))
        cols = {}
        for n in files:
            arr = z[n]
            if not isinstance(arr, np.ndarray) or arr.ndim != 1:
                raise _bad(path, f"its entry '{n}' is not a column (a 1-d array)")
            cols[n] = np.asarray(arr, dtype=np.float64)
    with zipfile.ZipFile(path) as zf:
        comment = zf.comment
    meta = {}
    if comment:
        meta = json.loads(comment if comment[:1] == b"{" else zlib.decompress(comment))
    return Result(cols, meta)


def _read_mat(path: Path) -> Result:
    import zlib

    import scipy.io
    try:
        m = scipy.io.loadmat(path)
    except scipy.io.matlab.MatReadError as exc:
        raise _bad(path, f"not a MAT file ({exc})") from None
    except zlib.error as exc:  # a variable's compressed bytes are damaged
        raise _bad(path, f"a damaged MAT file ({exc})") from None
    if "eleves_names" not in m:
        raise _bad(path, "it has no 'eleves_names' (not written by elevesc)")
    names = [str(np.squeeze(n)) for n in np.ravel(m["eleves_names"])]
    vars_ = [str(np.squeeze(n)) for n in np.ravel(m["eleves_vars"])]
    return Result({n: np.ravel(m[v]).astype(np.float64) for n, v in zip(names, vars_)},
                  json.loads(str(np.squeeze(m["eleves_meta"]))))


def _digest(text: str) -> str:
    import hashlib
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def _read_parquet(path: Path) -> Result:
    _, pq = _pyarrow()
    import pyarrow as pa
    try:
        table = pq.read_table(path, page_checksum_verification=True)
    except pa.ArrowException as exc:
        raise _bad(path, f"not a Parquet file ({exc})") from None
    kv = table.schema.metadata or {}
    raw = kv.get(META_KEY.encode())
    # the metadata stands twice: in the Arrow schema (what read_table returns) and in the
    # footer's key-value list; both must match their digest
    try:
        footer = pq.read_metadata(path).metadata or {}
    except pa.ArrowException as exc:
        raise _bad(path, f"not a Parquet file ({exc})") from None
    for where in (kv, footer):
        text, digest = where.get(META_KEY.encode()), where.get((META_KEY + "-sha256").encode())
        if text is not None and digest is not None and _digest(
                text.decode("utf-8", "replace")) != digest.decode("ascii", "replace"):
            raise _bad(path, "its metadata does not match its checksum (the file is damaged)")
    try:
        meta = json.loads(raw) if raw is not None else {}
    except ValueError:
        raise _bad(path, "its metadata is not readable JSON (the file is damaged)") from None
    cols = {}
    for n in table.column_names:
        col = table.column(n)
        if not (pa.types.is_floating(col.type) or pa.types.is_integer(col.type)):
            raise _bad(path, f"its column '{n}' is not numeric ({col.type})")
        cols[n] = col.to_numpy().astype(np.float64, copy=False)
    return Result(cols, meta)
