"""Comparisons of result tables that more than one test module makes."""

from __future__ import annotations

import numpy as np
import pandas as pd


def assert_same_study(a: pd.DataFrame, b: pd.DataFrame) -> None:
    """Two sweeps' tables equal, bit for bit (NaN equal to NaN), but for the wall times."""
    a, b = a.drop(columns="wall_s"), b.drop(columns="wall_s")
    assert list(a.columns) == list(b.columns)
    for c in a.columns:
        if pd.api.types.is_numeric_dtype(a[c]):
            assert np.array_equal(a[c].to_numpy(), b[c].to_numpy(), equal_nan=True), c
        else:
            assert list(a[c]) == list(b[c]), c


def assert_columns_close(a, ref, tol: float) -> None:
    """Every column of the result ``a`` within ``tol`` of its scale (the largest |value| of the
    reference's column, at least 1) of the result ``ref``'s, on the same times."""
    assert a.names == ref.names
    np.testing.assert_array_equal(a["time"], ref["time"])
    for c in ref.names:
        scale = max(1.0, float(np.max(np.abs(ref[c]))))
        err = float(np.max(np.abs(a[c] - ref[c])))
        assert err <= tol * scale, f"{c}: {err:.3g} off (scale {scale:.3g})"
