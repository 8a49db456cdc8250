"""The small-signal frequency response (``elevesc ac``, ``.ac``), as SPICE's ``.ac``.

At each frequency f (ω = 2π·f) the descriptor system of :mod:`.linearize` at the point,

    (jω·D + G + ∂f/∂x)·δx = -(M_u + jω·D_u)·δu,   δy = H·δx + H_u·δu,   δu = 1,

is solved directly on the full sparse system (the algebraic places are not eliminated, no
inverse is formed): one sparse LU of the complex matrix a frequency, refactored in the pivot
order of an earlier frequency while that order holds (:mod:`.ac_lu`, as SPICE does; SuperLU
for the first frequency and where the order fails), a dense LU below 300 places.  An input that
enters through a derivative (a capacitor straight across the source) is exact here, where the
state-space form would need the input's derivative.  The response of each output is reported as
magnitude [dB], phase [degrees, unwrapped along the sweep], real and imaginary parts.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.sparse as sp

from ..errors import RunError, UsageError
from .linearize import SmallSignal, small_signal

DENSE_BELOW = 300   # places: a dense complex LU is faster than SuperLU below this


@dataclass(frozen=True)
class AcOptions:
    """The ``.ac`` settings: ``points`` a decade from ``fstart`` to ``fstop`` [Hz], the input
    (``inp``, a source instance or a parameter) and the outputs (``out``, comma separated)."""

    fstart: float
    fstop: float
    points: int = 10
    inp: str | None = None
    out: str | None = None


def ac_options(net, **given) -> AcOptions:
    """The ``.ac`` settings of the net (its ``[analysis]`` rows of kind ``ac``), overridden by
    the arguments that are not None."""
    from ..compiler.settings import SETTINGS
    a = {k: v for kind, k, v in net.analysis if kind == "ac"}
    fields = {s.name: s.field for s in SETTINGS if s.kind == "ac"}
    values = {fields[k]: v for k, v in a.items() if k in fields}
    values.update({k: v for k, v in given.items() if v is not None})
    for k in ("fstart", "fstop"):
        if k not in values:
            raise UsageError("no frequency range: give --from and --to, or add '.ac dec N F1 F2 "
                             "in=NAME out=NAME' to the netlist")
    o = AcOptions(float(values["fstart"]), float(values["fstop"]), int(values.get("points", 10)),
                  values.get("inp"), values.get("out"))
    check_range(o.fstart, o.fstop, o.points)
    return o


def check_range(f1: float, f2: float, points: int) -> None:
    """A UsageError for a sweep that is not one: a non-positive or reversed range, or fewer than
    one point a decade."""
    if not (math.isfinite(f1) and f1 > 0):
        raise UsageError(f"the sweep's start frequency must be positive (it is {f1:g} Hz)")
    if not (math.isfinite(f2) and f2 > f1):
        raise UsageError(f"the sweep's range is reversed or empty: from {f1:g} Hz to {f2:g} Hz",
                         hint="--from is the lower frequency, --to the higher")
    if not points >= 1:
        raise UsageError(f"at least one point a decade (it is {points})")


def frequencies(f1: float, f2: float, points_per_decade: int) -> np.ndarray:
    """SPICE's decade sweep: f1·10^(k/N) for k = 0, 1, ... up to f2 (f2 itself included when it
    falls on the grid, within 1e-9 of a step)."""
    check_range(f1, f2, points_per_decade)
    n = math.floor(points_per_decade * math.log10(f2 / f1) + 1e-9)
    f = f1 * 10.0 ** (np.arange(n + 1) / points_per_decade)
    if f[-1] < f2 * (1 - 1e-9):
        f = np.append(f, f2)
    return f


@dataclass(frozen=True)
class FrequencyResponse:
    """The response of each output to the input over ``freq_hz``: ``response[k, i]`` is output i
    over the input at frequency k (complex, in the outputs' units per the input's)."""

    freq_hz: np.ndarray
    input: str
    input_unit: str | None
    outputs: tuple[str, ...]
    output_units: tuple[str | None, ...]
    response: np.ndarray
    at: str
    notes: tuple[str, ...] = ()

    def mag_db(self) -> np.ndarray:
        with np.errstate(divide="ignore"):
            return 20.0 * np.log10(np.abs(self.response))

    def phase_deg(self) -> np.ndarray:
        """The phase in degrees, unwrapped along the sweep (the first point in (-180, 180])."""
        return np.degrees(np.unwrap(np.angle(self.response), axis=0))

    def columns(self) -> dict[str, np.ndarray]:
        """``freq_hz`` and, per output, ``<out>_mag_db, <out>_phase_deg, <out>_re, <out>_im``."""
        cols = {"freq_hz": self.freq_hz}
        mag, ph = self.mag_db(), self.phase_deg()
        for i, o in enumerate(self.outputs):
            cols[f"{o}_mag_db"] = mag[:, i]
            cols[f"{o}_phase_deg"] = ph[:, i]
            cols[f"{o}_re"] = self.response[:, i].real
            cols[f"{o}_im"] = self.response[:, i].imag
        return cols

    def meta(self) -> dict:
        return {"analysis": "ac", "input": self.input, "input_unit": self.input_unit,
                "outputs": list(self.outputs), "output_units": list(self.output_units),
                "at": self.at, "points": len(self.freq_hz), "notes": list(self.notes)}

    def csv_text(self) -> str:
        cols = self.columns()
        lines = [",".join(cols)]
        for k in range(len(self.freq_hz)):
            lines.append(",".join(repr(float(v[k])) for v in cols.values()))
        return "\n".join(lines) + "\n"

    def write_csv(self, path) -> list[Path]:
        """The table to ``path`` and its metadata to ``path.json``, each atomically."""
        from ..net import atomic_write
        path = Path(path)
        atomic_write(path, self.csv_text())
        side = path.with_name(path.name + ".json")
        atomic_write(side, json.dumps(self.meta(), indent=1) + "\n")
        return [path, side]

    def plot(self, folder) -> list[Path]:
        """A Bode plot per output (magnitude and phase against frequency) in ``folder``."""
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        from ..net import atomic_write
        folder = Path(folder)
        folder.mkdir(parents=True, exist_ok=True)
        out = []
        mag, ph = self.mag_db(), self.phase_deg()
        for i, o in enumerate(self.outputs):
            fig, (a1, a2) = plt.subplots(2, 1, sharex=True, figsize=(7, 5.5))
            a1.semilogx(self.freq_hz, mag[:, i])
            a1.set_ylabel("magnitude [dB]")
            a1.set_title(f"{o} / {self.input}" + (f"  [{self.output_units[i] or '1'}/"
                                                  f"{self.input_unit}]" if self.input_unit else ""))
            a1.grid(True, which="both", alpha=0.3)
            a2.semilogx(self.freq_hz, ph[:, i])
            a2.set_ylabel("phase [deg]")
            a2.set_xlabel("frequency [Hz]")
            a2.grid(True, which="both", alpha=0.3)
            fig.tight_layout()
            import io
            buf = io.BytesIO()
            fig.savefig(buf, format="png", dpi=110)
            plt.close(fig)
            f = folder / f"bode_{_file_name(o)}.png"
            atomic_write(f, buf.getvalue())
            out.append(f)
        return out


def _file_name(name: str) -> str:
    return "".join(c if c.isalnum() or c in "-_." else "_" for c in name)


def response(ssys: SmallSignal, freq_hz: np.ndarray, k: int = 0) -> np.ndarray:
    """The outputs' response to input k at each frequency (n_freq × n_outputs), from the
    descriptor system (module docstring)."""
    M, Dm = ssys.M.tocsc(), ssys.Dm.tocsc()
    n = M.shape[0]
    if M.shape[0] != M.shape[1]:
        raise RunError(f"the small-signal system is not square ({M.shape[0]} relations, "
                       f"{M.shape[1]} places)")
    mu, du = ssys.Mu[:, k], ssys.Du[:, k]
    H, hu = ssys.H, ssys.Hu[:, k]
    out = np.empty((len(freq_hz), H.shape[0]), complex)
    dense = n < DENSE_BELOW
    if dense:
        Md, Dd = M.toarray(), Dm.toarray()
    else:
        from .ac_lu import SweepLU
        sweep = SweepLU(M, Dm)
    for i, f in enumerate(freq_hz):
        w = 2.0 * math.pi * float(f)
        b = -(mu + 1j * w * du)
        if n == 0:
            x = np.zeros(0, complex)
        elif dense:
            try:
                x = np.linalg.solve(Md + 1j * w * Dd, b)
            except np.linalg.LinAlgError:
                raise _singular_at(ssys, f) from None
        else:
            try:
                x = sweep.solve(w, b)
            except RuntimeError:
                raise _singular_at(ssys, f) from None
        if not np.all(np.isfinite(x)):
            raise _singular_at(ssys, f)
        out[i] = H @ x + hu
    return out


def _singular_at(ssys: SmallSignal, f: float) -> RunError:
    return RunError(f"the small-signal system is singular at {f:.6g} Hz (at {ssys.at}): a pole "
                    "on the imaginary axis there (an undamped resonance, a pure integrator at "
                    "0 Hz), or places that the relations do not determine",
                    hint="move the sweep off that frequency, or add the damping the real part has")


def ac(net, input: str, outputs: Sequence[str], f_start: float | None = None,
       f_stop: float | None = None, points_per_decade: int = 10, at: str | float = "op",
       overrides: Mapping[str, float] | None = None, time: float = 0.0,
       freq_hz: Sequence[float] | None = None) -> FrequencyResponse:
    """The frequency response of ``outputs`` (``.output`` names or places) to ``input`` (a source
    instance or a parameter) at the operating point (``at`` = "op", sources at ``time``) or at a
    time of a transient, over a decade sweep from ``f_start`` to ``f_stop`` [Hz] or the given
    frequencies ``freq_hz``."""
    if isinstance(net, str):
        from ..compiler.passes import compile_file
        net = compile_file(net).net
    if freq_hz is None:
        if f_start is None or f_stop is None:
            raise UsageError("give the sweep's range (--from F1 --to F2)")
        freqs = frequencies(float(f_start), float(f_stop), int(points_per_decade))
    else:
        freqs = np.asarray(freq_hz, float)
        if not (np.all(np.isfinite(freqs)) and np.all(freqs >= 0)):
            raise UsageError("frequencies must be finite and not negative")
    ssys = small_signal(net, [input], list(outputs), at, overrides, time)
    resp = response(ssys, freqs, 0)
    return FrequencyResponse(freqs, input, ssys.input_units[0], tuple(outputs),
                             tuple(ssys.output_units), resp, ssys.at, tuple(ssys.notes))


def ac_run(net, o: AcOptions, at: str | float = "op", overrides: Mapping[str, float] | None = None,
           time: float = 0.0) -> FrequencyResponse:
    """:func:`ac` with the settings of ``o`` (:func:`ac_options`: the netlist's ``.ac``, overridden
    by the command line); a UsageError when the input or the outputs are missing."""
    if not o.inp:
        raise UsageError("no input: give --in NAME (or in=NAME on the netlist's .ac)")
    outs = [p.strip() for p in (o.out or "").split(",") if p.strip()]
    if not outs:
        raise UsageError("no output: give --out NAME (or out=NAME on the netlist's .ac)")
    return ac(net, o.inp, outs, o.fstart, o.fstop, o.points, at, overrides, time)


def descriptor_matrices(ssys: SmallSignal) -> tuple[sp.csr_matrix, sp.csr_matrix]:
    """(G + ∂f/∂x, D) of the small-signal system, rows × places (for callers that solve it
    themselves)."""
    return ssys.M, ssys.Dm
