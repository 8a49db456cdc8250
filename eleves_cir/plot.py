"""Figures from a result: chosen columns against time, and the paper's Fig. 8-17 for the EV.

matplotlib with the Agg backend (no display needed); files are written atomically.
"""

from __future__ import annotations

import io
from pathlib import Path

from .errors import UsageError, did_you_mean
from .net import atomic_write
from .solver import Result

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


def _save(fig, path: Path) -> Path:
    suffix = path.suffix.lower()
    if suffix not in (".png", ".svg"):
        raise UsageError(f"cannot draw '{path}': use a .png or .svg name")
    buf = io.BytesIO()
    fig.savefig(buf, format=suffix[1:], dpi=110)
    atomic_write(path, buf.getvalue())
    return path


def _plt():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_columns(result: Result, columns: list[str], path: Path, title: str | None = None,
                 ylabel: str | None = None) -> Path:
    """One figure: the given columns against time."""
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


def plot_result(result: Result, folder: Path) -> list[Path]:
    """The paper's figures if the result has their columns, else one figure of every column."""
    folder.mkdir(parents=True, exist_ok=True)
    out = []
    paper = [f for f in PAPER_FIGURES if all(c in result.columns for c in f[3])]
    if paper:
        for name, title, ylabel, cols in paper:
            out.append(plot_columns(result, list(cols), folder / f"{name}.png", title, ylabel))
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
                out.append(_save(fig, folder / "fig17_path.png"))
            finally:
                plt.close(fig)
        return out
    cols = [c for c in result.names if c != "time"]
    if not cols:
        raise UsageError("the result has no columns to draw")
    for c in cols:
        safe = "".join(ch if ch.isalnum() or ch in "._-" else "_" for ch in c)
        out.append(plot_columns(result, [c], folder / f"{safe}.png", c, c))
    return out
