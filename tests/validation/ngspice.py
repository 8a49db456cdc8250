"""A small harness to check eleves-cir against ngspice (batch mode), for the validation tests.

``run(circuit, vectors, step=..., stop=...)`` writes a deck in a temporary folder: the circuit's
element lines, the accuracy options, ``.tran`` with a small maximum step (``UIC``: the initial
state is the one the elements' ``IC=`` give, as in eleves-cir, with no operating point), and a
``.control`` block that runs it and writes the vectors with ``wrdata``.  It runs ``ngspice -b``,
parses the file into numpy arrays and returns them with ngspice's own time points.
``Waves.at(name, t)`` interpolates one vector linearly onto a time grid (ours); it refuses times
outside what ngspice computed.  With ``UIC``, ngspice 39 does not store its t = 0 point: its first
point is the end of its first step (a tenth of the maximum step), so a sample at t = 0 has no
ngspice value; ``Waves.covers`` says which samples do.  A run that fails, or whose log warns of
a singular matrix or a too small step (ngspice may still exit 0), raises ``NgspiceError``.

When ngspice is not on PATH, ``require()`` skips the calling test with a visible reason; nothing
is ever faked.

Integration: the trapezoidal rule (``method=trap``, ngspice's default, said explicitly), a maximum
step of 1/20 of the given step (ours) unless given, ``reltol=1e-6 abstol=1e-12 vntol=1e-9``: far
tighter than the comparisons need, so that the difference measured is ours (the tests check each
deck against an exact solution).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

SKIP_REASON = "ngspice not on PATH: apt-get install -y ngspice"
OPTIONS = ".options method=trap reltol=1e-6 abstol=1e-12 vntol=1e-9"
# before ``wrdata``: one time (or frequency) column, the vectors' names as a header, 15 digits
_WRDATA = ("set wr_singlescale", "set wr_vecnames", "option numdgt=15")

# log lines that mean the run is not to be trusted, whatever the exit status
_BAD = re.compile(r"error|timestep too small|singular matrix|aborted|no convergence|"
                  r"unknown|could not|can't find", re.I)


class NgspiceError(RuntimeError):
    """ngspice failed or said something that makes its result unusable."""


def executable() -> str | None:
    return shutil.which("ngspice")


def require() -> str:
    """The path of ngspice, or skip the calling test with the reason (never a silent pass)."""
    exe = executable()
    if exe is None:
        import pytest
        pytest.skip(SKIP_REASON)
    return exe


@dataclass(frozen=True)
class Waves:
    """ngspice's vectors at its own time points (``time`` included)."""

    time: np.ndarray
    columns: dict[str, np.ndarray]
    deck: str = field(repr=False)
    log: str = field(repr=False)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]

    def covers(self, t: np.ndarray) -> np.ndarray:
        """Which of the times ``t`` lie within ngspice's computed interval."""
        t = np.asarray(t, dtype=float)
        return (t >= self.time[0]) & (t <= self.time[-1])

    def at(self, name: str, t: np.ndarray) -> np.ndarray:
        """Vector ``name`` interpolated linearly at the times ``t`` (all within ngspice's run)."""
        t = np.asarray(t, dtype=float)
        if not np.all(self.covers(t)):
            raise ValueError(f"times outside ngspice's run [{self.time[0]:.3g}, {self.time[-1]:.3g}] s")
        return np.interp(t, self.time, self.columns[name])


def deck_text(circuit: str, vectors: Mapping[str, str], step: float, stop: float,
              max_step: float | None = None, uic: bool = True, out: str = "waves.txt") -> str:
    """The full deck: title, ``circuit``'s element lines, options, ``.tran`` and the control block.

    ``vectors`` maps our names to ngspice expressions (``v(bus)``, ``i(vsense)``).
    """
    max_step = step / 20 if max_step is None else max_step
    names = list(vectors)
    lines = ["* eleves-cir validation deck (tests/validation/ngspice.py)",
             circuit.strip("\n"),
             OPTIONS,
             f".tran {step:.12g} {stop:.12g} 0 {max_step:.12g}" + (" UIC" if uic else ""),
             ".control",
             *_WRDATA,
             "run",
             f"wrdata {out} " + " ".join(vectors[n] for n in names),
             "quit 0",
             ".endc",
             ".end", ""]
    return "\n".join(lines)


def _run_deck(deck: str, out: str | None, timeout: float = 120) -> tuple[str, str | None]:
    """Run a whole deck in a temporary folder: (the log, the text of the file ``out`` it wrote)."""
    exe = require()
    with tempfile.TemporaryDirectory(prefix="eleves-ngspice-") as d:
        path = Path(d) / "deck.cir"
        path.write_text(deck, encoding="utf-8")
        p = subprocess.run([exe, "-b", str(path)], capture_output=True, text=True,
                           timeout=timeout, cwd=d)
        log = p.stdout + p.stderr
        bad = [ln for ln in log.splitlines() if _BAD.search(ln)]
        text = (Path(d) / out).read_text(encoding="utf-8") if out and (Path(d) / out).exists() \
            else None
        if p.returncode != 0 or bad or (out and text is None):
            raise NgspiceError(f"ngspice exit {p.returncode}: " + "; ".join(bad[:5]) +
                               f"\n--- deck\n{deck}\n--- log\n{log[-3000:]}")
    return log, text


def run(circuit: str, vectors: Mapping[str, str], step: float, stop: float,
        max_step: float | None = None, uic: bool = True, timeout: float = 120) -> Waves:
    """Simulate ``circuit`` (element lines only) in ngspice and return the named vectors."""
    deck = deck_text(circuit, vectors, step, stop, max_step, uic, out="waves.txt")
    log, text = _run_deck(deck, "waves.txt", timeout)
    text = text.splitlines()
    header = text[0].split()
    data = np.loadtxt(text[1:], ndmin=2)
    if header[0] != "time" or data.shape[1] != len(vectors) + 1:
        raise NgspiceError(f"unexpected wrdata layout: {header}")
    t = data[:, 0]
    # a time point written twice (ngspice does at some breakpoints, and at the stop time of a
    # switched circuit): the later values, the right limit, are kept
    keep = np.append(np.diff(t) != 0, True)
    data, t = data[keep], t[keep]
    if not np.all(np.diff(t) > 0) or t[-1] < stop * (1 - 1e-9):
        raise NgspiceError(f"ngspice stopped at {t[-1]:.6g} s of {stop:.6g} s\n{log[-3000:]}")
    cols = {name: data[:, k + 1] for k, name in enumerate(vectors)}
    return Waves(t, cols, deck, log)


def peak_error(ours: np.ndarray, ref: np.ndarray) -> float:
    """max |ours - ref| over the reference's peak |ref| (the comparisons' measure)."""
    ours, ref = np.asarray(ours, dtype=float), np.asarray(ref, dtype=float)
    peak = float(np.max(np.abs(ref)))
    return float(np.max(np.abs(ours - ref))) / peak if peak > 0 else float(np.max(np.abs(ours)))


# ---------------------------------------------------------------------------------------------
# .op and .ac (the analyses of eleves_cir/analyses: tests/validation/test_analyses_ngspice.py)

OP_OPTIONS = ".options reltol=1e-9 abstol=1e-15 vntol=1e-12"


def run_op(circuit: str, vectors: Mapping[str, str], timeout: float = 120) -> dict[str, float]:
    """ngspice's operating point (``op``, tolerances 1e-9 relative, 1e-15 A, 1e-12 V) of
    ``circuit``: our name -> the value of its ngspice expression, printed with 15 digits."""
    names = list(vectors)
    deck = "\n".join(["* eleves-cir validation deck (tests/validation/ngspice.py, op)",
                      circuit.strip("\n"), OP_OPTIONS, ".control", "option numdgt=15", "op",
                      "print " + " ".join(vectors[n] for n in names), "quit 0", ".endc", ".end", ""])
    log, _ = _run_deck(deck, None, timeout)
    out = {}
    for n in names:
        expr = vectors[n].lower()
        m = re.search(r"^" + re.escape(expr) + r"\s*=\s*(\S+)\s*$", log, re.M | re.I)
        if m is None:
            raise NgspiceError(f"no value of {vectors[n]} in the log:\n{log[-2000:]}")
        out[n] = float(m.group(1))
    return out


@dataclass(frozen=True)
class AcWaves:
    """ngspice's small-signal response: frequencies [Hz] and complex vectors."""

    freq: np.ndarray
    columns: dict[str, np.ndarray]
    deck: str = field(repr=False)

    def __getitem__(self, name: str) -> np.ndarray:
        return self.columns[name]


def run_ac(circuit: str, vectors: Mapping[str, str], points: int, f1: float, f2: float,
           timeout: float = 120) -> AcWaves:
    """ngspice's ``ac dec points f1 f2`` of ``circuit`` (its AC source written ``AC 1``): the
    complex value of each vector at ngspice's frequencies."""
    names = list(vectors)
    deck = "\n".join(["* eleves-cir validation deck (tests/validation/ngspice.py, ac)",
                      circuit.strip("\n"), ".control", *_WRDATA,
                      f"ac dec {points} {f1:.12g} {f2:.12g}",
                      "wrdata ac.txt " + " ".join(vectors[n] for n in names), "quit 0", ".endc",
                      ".end", ""])
    _, text = _run_deck(deck, "ac.txt", timeout)
    lines = text.splitlines()
    data = np.loadtxt(lines[1:], ndmin=2)
    if data.shape[1] != 1 + 2 * len(names):
        raise NgspiceError(f"unexpected wrdata layout: {lines[0]}")
    cols = {n: data[:, 1 + 2 * k] + 1j * data[:, 2 + 2 * k] for k, n in enumerate(names)}
    return AcWaves(data[:, 0], cols, deck)
