"""Stage 7, results: :mod:`.formats` (CSV + sidecar, NPZ, MAT, Parquet, atomic writes),
:mod:`.summary` (figures of a run), :mod:`.plot` (figures)."""
