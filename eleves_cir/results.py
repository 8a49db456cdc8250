"""Stage 5: writing a run's result, by the output's suffix: ``.csv``, ``.npz`` or MATLAB ``.mat``.

Every file is written atomically (a temporary file in the same folder, then a rename), so a failed
or interrupted run never leaves half a file; a partial result is written whole and marked
``"complete": false`` in its metadata.
"""

from __future__ import annotations

import io
import json
import re
from pathlib import Path

import numpy as np

from .errors import UsageError
from .net import atomic_write
from .solver import Result

SUFFIXES = (".csv", ".npz", ".mat")


def _meta_json(result: Result) -> str:
    return json.dumps(result.meta, sort_keys=True, default=str)


def to_csv(result: Result) -> str:
    """CSV text: a ``# eleves-cir {metadata}`` comment line, a header, one row a sample."""
    names = result.names
    data = np.column_stack([result.columns[n] for n in names]) if names else np.zeros((0, 0))
    buf = io.StringIO()
    buf.write(f"# eleves-cir {_meta_json(result)}\n")
    buf.write(",".join(names) + "\n")
    for row in data:
        buf.write(",".join(repr(float(v)) for v in row) + "\n")
    return buf.getvalue()


def mat_name(name: str) -> str:
    """A MATLAB-valid variable name for a column (``M1.ia`` -> ``M1_ia``)."""
    s = re.sub(r"[^A-Za-z0-9_]", "_", name)
    if not s or not s[0].isalpha():
        s = "v_" + s
    return s[:63]


def write_result(result: Result, path: str | Path) -> Path:
    """Write ``result`` to ``path``; the format follows the suffix."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in SUFFIXES:
        raise UsageError(f"cannot write '{path}': the output's suffix must be one of "
                         f"{', '.join(SUFFIXES)}")
    if suffix == ".csv":
        atomic_write(path, to_csv(result))
    elif suffix == ".npz":
        buf = io.BytesIO()
        np.savez(buf, **{n: result.columns[n] for n in result.names},
                 __meta__=np.array(_meta_json(result)), __names__=np.array(result.names))
        atomic_write(path, buf.getvalue())
    else:
        import scipy.io
        buf = io.BytesIO()
        used: dict[str, str] = {}
        for n in result.names:
            m = mat_name(n)
            while m in used:
                m = m[:60] + f"_{len(used)}"
            used[m] = n
        scipy.io.savemat(buf, {**{m: result.columns[n] for m, n in used.items()},
                               "eleves_meta": _meta_json(result),
                               "eleves_names": np.array(list(used.values()), dtype=object),
                               "eleves_vars": np.array(list(used), dtype=object)},
                         do_compression=True, oned_as="column")
        atomic_write(path, buf.getvalue())
    return path


def read_result(path: str | Path) -> Result:
    """Read a result written by :func:`write_result` (CSV or NPZ; MAT through scipy)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix == ".csv":
        with open(path, encoding="utf-8") as f:
            first = f.readline()
            meta = {}
            if first.startswith("# eleves-cir "):
                meta = json.loads(first[len("# eleves-cir "):])
                header = f.readline()
            else:
                header = first
            names = header.strip().split(",")
            data = np.loadtxt(f, delimiter=",", ndmin=2)
        cols = {n: data[:, k] if data.size else np.zeros(0) for k, n in enumerate(names)}
        return Result(cols, meta)
    if suffix == ".npz":
        with np.load(path, allow_pickle=False) as z:
            names = [str(n) for n in z["__names__"]]
            return Result({n: z[n] for n in names}, json.loads(str(z["__meta__"])))
    if suffix == ".mat":
        import scipy.io
        m = scipy.io.loadmat(path)
        names = [str(np.squeeze(n)) for n in np.ravel(m["eleves_names"])]
        vars_ = [str(np.squeeze(n)) for n in np.ravel(m["eleves_vars"])]
        return Result({n: np.ravel(m[v]) for n, v in zip(names, vars_)},
                      json.loads(str(np.squeeze(m["eleves_meta"]))))
    raise UsageError(f"cannot read '{path}': unknown suffix")
