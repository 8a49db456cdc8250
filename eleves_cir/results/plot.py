"""Figures from a result: chosen columns against time, and the paper's Fig. 8-17 for the EV.

matplotlib with the Agg backend (no display needed); a figure is a ``.png``, ``.svg`` or
``.pdf`` file, written atomically.  Columns are drawn in the result's order (the order of the
``.output`` lines): the figures of a folder are numbered in that order (``01_vc.png``,
``02_i.png``), and one file without ``-y`` stacks every column in that order.
"""

from __future__ import annotations

import io
from pathlib import Path

import numpy as np

from ..errors import UsageError, did_you_mean
from ..net import atomic_write
from ..stepping.solver import Result

# The paper's figures (ELEVES 2007, section 5): file name, title, y label, columns.
PAPER_FIGURES = (
    ("fig08_steering", "Steering angle (Fig. 8)", "δ [rad]", ("delta",)),
    ("fig09_vx", "Longitudinal velocity (Fig. 9)", "vx [m/s]", ("vx",)),
    ("fig10_vy", "Lateral velocity (Fig. 10)", "vy [m/s]", ("vy",)),
    ("fig11_r", "Angular (yaw) velocity (Fig. 11)", "r [rad/s]", ("r",)),
    ("fig12_forces", "Tractive forces (Fig. 12-13)", "Ft [N]", ("Ft1", "Ft2", "Ft3", "Ft4")),
    ("fig14_speeds", "Motor speeds (Fig. 14-15)", "ω [rad/s]", ("w1", "w2", "w3", "w4")),
    ("fig16_torques", "Resistant torques (Fig. 16)", "Γr [N·m]", ("Tr1", "Tr2", "Tr3", "Tr4")),
)


FIGURE_SUFFIXES = (".png", ".svg", ".pdf")
STACK_MAX = 12  # columns stacked in one figure file at most


def is_figure(path: Path) -> bool:
    return path.suffix.lower() in FIGURE_SUFFIXES


def _check_figure_name(path: Path) -> None:
    if not is_figure(path):
        raise UsageError(f"cannot draw '{path}': a figure's name ends in "
                         f"{', '.join(FIGURE_SUFFIXES)}")


def check_drawable(result: Result, source: str = "the result") -> None:
    """A result can be drawn: it has a time column and at least one sample."""
    if "time" not in result.columns:
        raise UsageError(f"{source} has no 'time' column (its columns: "
                         f"{', '.join(result.names) or 'none'})",
                         hint=did_you_mean("time", result.names))
    if len(result.columns["time"]) == 0:
        raise UsageError(f"{source} has no samples to draw (a header only)",
                         hint="the run that wrote it stopped before its first sample: "
                         "see its metadata" if result.meta else None)
    if len(result.names) < 2:
        raise UsageError(f"{source} has no columns to draw besides 'time'")


def _save(fig, path: Path) -> Path:
    suffix = path.suffix.lower()
    _check_figure_name(path)
    buf = io.BytesIO()
    fig.savefig(buf, format=suffix[1:], dpi=110)
    atomic_write(path, buf.getvalue())
    return path


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def _unit(result: Result, column: str) -> str | None:
    units = result.meta.get("units") if isinstance(result.meta, dict) else None
    return units.get(column) if isinstance(units, dict) else None


def _label(result: Result, column: str) -> str:
    """``vx [m/s]`` where the result's metadata knows the column's unit."""
    u = _unit(result, column)
    return f"{column} [{u}]" if u else column


def plot_columns(result: Result, columns: list[str], path: Path, title: str | None = None,
                 ylabel: str | None = None) -> Path:
    """One figure: the given columns against time; the y axis says the unit when the columns
    share one (the result's metadata has the units the net knows)."""
    _check_figure_name(path)
    check_drawable(result)
    for c in columns:
        if c not in result.columns:
            raise UsageError(f"the result has no column '{c}'",
                             hint=did_you_mean(c, result.names))
    plt = _plt()
    fig, ax = plt.subplots(figsize=(7, 4))
    t = result.columns["time"]
    for c in columns:
        ax.plot(t, result.columns[c], label=c, lw=1)
    ax.set_xlabel("time [s]")
    units = {_unit(result, c) for c in columns}
    if not ylabel and len(units) == 1 and None not in units:
        ylabel = _label(result, columns[0]) if len(columns) == 1 else f"[{units.pop()}]"
    if ylabel:
        ax.set_ylabel(ylabel)
    if title:
        ax.set_title(title)
    ax.grid(alpha=0.3)
    if len(columns) > 1 or not ylabel:
        ax.legend()
    fig.tight_layout()
    try:
        return _save(fig, path)
    finally:
        plt.close(fig)


def plot_stack(result: Result, path: Path, columns: list[str] | None = None) -> Path:
    """One figure file: each column (all, in the result's order, by default) in its own panel
    against a shared time axis."""
    _check_figure_name(path)
    check_drawable(result)
    cols = columns if columns is not None else [c for c in result.names if c != "time"]
    if len(cols) > STACK_MAX:
        raise UsageError(f"the result has {len(cols)} columns, too many for one figure",
                         hint=f"choose up to {STACK_MAX} with -y, or give a folder for one "
                         "figure a column")
    plt = _plt()
    fig, axes = plt.subplots(len(cols), 1, sharex=True, squeeze=False,
                             figsize=(7, 1.2 + 1.6 * len(cols)))
    t = result.columns["time"]
    for ax, c in zip(axes[:, 0], cols):
        ax.plot(t, result.columns[c], lw=1)
        ax.set_ylabel(_label(result, c))
        ax.grid(alpha=0.3)
    axes[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    try:
        return _save(fig, path)
    finally:
        plt.close(fig)


def plot_result(result: Result, folder: Path, fmt: str = "png") -> list[Path]:
    """The paper's figures if the result has their columns, else one figure of every column,
    numbered in the result's column order; ``fmt`` is png, svg or pdf."""
    check_drawable(result)
    ext = "." + fmt.lower().lstrip(".")
    if ext not in FIGURE_SUFFIXES:
        raise UsageError(f"unknown figure format '{fmt}': use one of "
                         f"{', '.join(s[1:] for s in FIGURE_SUFFIXES)}")
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"cannot make the folder '{folder}': {exc.strerror or exc}") from None
    out = []
    paper = [f for f in PAPER_FIGURES if all(c in result.columns for c in f[3])]
    if paper:
        for name, title, ylabel, cols in paper:
            out.append(plot_columns(result, list(cols), folder / f"{name}{ext}", title, ylabel))
        if "X" in result.columns and "Y" in result.columns:
            plt = _plt()
            fig, ax = plt.subplots(figsize=(6, 6))
            ax.plot(result.columns["X"], result.columns["Y"], lw=1)
            ax.set_xlabel("X [m]")
            ax.set_ylabel("Y [m]")
            ax.set_title("Path X-Y (Fig. 17)")
            ax.set_aspect("equal", adjustable="datalim")
            ax.grid(alpha=0.3)
            fig.tight_layout()
            try:
                out.append(_save(fig, folder / f"fig17_path{ext}"))
            finally:
                plt.close(fig)
        return out
    cols = [c for c in result.names if c != "time"]
    width = max(2, len(str(len(cols))))
    for k, c in enumerate(cols, start=1):
        safe = "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in c)
        out.append(plot_columns(result, [c], folder / f"{k:0{width}d}_{safe}{ext}", c, c))
    return out


# ---------------------------------------------------------------------------------------------
# a study's table (elevesc sweep)

def _study_label(meta: dict, column: str) -> str:
    u = (meta.get("units") or {}).get(column)
    return f"{column} [{u}]" if u else column


def _study_column(df, meta: dict, name: str, what: str) -> None:
    if name not in df.columns:
        cols = [c for c in df.columns if c not in ("run_id", "status")]
        raise UsageError(f"the study has no column '{name}' ({what})",
                         hint=did_you_mean(name, cols) or "its columns: " + ", ".join(cols))


def plot_study(df, meta: dict, x: str, y: str, path: Path, hue: str | None = None,
               z: str | None = None) -> Path:
    """A figure of a study's table (:func:`eleves_cir.analyses.sweep.read_study`).

    Without ``z``: ``y`` against ``x``, one line a group of runs that share ``hue`` (``model``
    by default when there are several) and the values of the other swept parameters.  With
    ``z``: a contour map of ``z`` over the swept parameters ``x`` and ``y``, one panel a model
    (filled contours through the runs' points, which are marked).  Failed runs (NaN) are left
    out."""
    _check_figure_name(path)
    for name, what in ((x, "-x"), (y, "-y"), (z, "-z"), (hue, "--hue")):
        if name is not None:
            _study_column(df, meta, name, what)
    ok = df[df["status"] == "ok"] if "status" in df.columns else df
    if ok.empty:
        raise UsageError("the study has no successful run to draw (every status is an error)")
    params = [p for p in meta.get("parameters", []) if p in df.columns]
    plt = _plt()
    if z is not None:
        for name, opt in ((x, "-x"), (y, "-y")):
            if name not in params:
                raise UsageError(f"a contour map is drawn over two swept parameters: {opt} "
                                 f"{name} is not one (the swept ones: {', '.join(params) or 'none'})")
        groups = list(ok.groupby("model", sort=False)) if "model" in ok.columns else [("", ok)]
        fig, axes = plt.subplots(1, len(groups), figsize=(5.2 * len(groups), 4.2), squeeze=False)
        for ax, (label, g) in zip(axes[0], groups):
            g = g[np.isfinite(g[z].to_numpy(float))]
            xs, ys, zs = (g[c].to_numpy(float) for c in (x, y, z))
            if len(set(xs)) < 2 or len(set(ys)) < 2 or len(g) < 3:
                raise UsageError(f"a contour map needs at least two values of {x} and of {y} "
                                 f"with results{f' (model {label})' if label else ''}")
            cs = ax.tricontourf(xs, ys, zs, levels=12, cmap="viridis")
            ax.tricontour(xs, ys, zs, levels=12, colors="k", linewidths=0.4)
            ax.plot(xs, ys, "k.", ms=3)
            fig.colorbar(cs, ax=ax, label=_study_label(meta, z))
            ax.set_xlabel(_study_label(meta, x))
            ax.set_ylabel(_study_label(meta, y))
            if label:
                ax.set_title(str(label))
    else:
        if hue is None and "model" in ok.columns and ok["model"].nunique() > 1:
            hue = "model"
        keys = ([hue] if hue else []) + [p for p in params if p not in (x, hue)]
        fig, ax = plt.subplots(figsize=(7, 4.2))
        groups = list(ok.groupby(keys, sort=False)) if keys else [((), ok)]
        # a colour a value of the hue, a line style and marker a value of the other parameters
        hues = list(dict.fromkeys(k[0] if isinstance(k, tuple) else k for k, _ in groups)) \
            if hue else []
        rest = list(dict.fromkeys((k if isinstance(k, tuple) else (k,))[1 if hue else 0:]
                                  for k, _ in groups))
        styles = ("-", "--", ":", "-.")
        markers = ("o", "s", "^", "D", "v", "P", "X", "*")
        colours = plt.rcParams["axes.prop_cycle"].by_key().get("color", ["C0"])
        for n, (key, g) in enumerate(groups):
            key = key if isinstance(key, tuple) else (key,)
            g = g.sort_values(x)
            label = ", ".join(f"{k}={v:g}" if isinstance(v, float) else f"{v}"
                              for k, v in zip(keys, key))
            if hue:
                colour = colours[hues.index(key[0]) % len(colours)]
                r = rest.index(key[1:])
            else:
                colour, r = colours[n % len(colours)], n // len(colours)
            ax.plot(g[x].to_numpy(float), g[y].to_numpy(float), lw=1, ms=3.5, color=colour,
                    ls=styles[r % len(styles)], marker=markers[r % len(markers)],
                    label=label or None)
        ax.set_xlabel(_study_label(meta, x))
        ax.set_ylabel(_study_label(meta, y))
        ax.grid(alpha=0.3)
        if keys and len(groups) <= 24:
            ax.legend(fontsize=7, ncol=2 if len(groups) > 8 else 1)
    fig.tight_layout()
    try:
        return _save(fig, path)
    finally:
        plt.close(fig)
