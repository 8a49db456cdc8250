"""The analyses' commands: ``elevesc op``, ``elevesc linearize`` and ``elevesc ac``
(:mod:`eleves_cir.analyses`), registered on the ``elevesc`` group by :mod:`.main`.
"""

from __future__ import annotations

import math
from pathlib import Path

import click

from ..errors import UsageError
from .main import _load_net, _parse_sets, _Seconds, main


def parse_quantity(text: str, option: str, unit: str) -> float:
    """A number on the command line in the netlist's syntax (``1k``, ``10meg``, ``2.5e3``, a
    constant expression); a unit word must be one of ``unit`` (``1kHz`` -> 1000)."""
    from ..language.values import ValueProblem, constant_value
    what = f"{option} '{text}'"
    try:
        return constant_value(text, unit, option)
    except ValueProblem as p:
        if p.kind == "syntax":
            raise UsageError(f"{what}: {p.detail}") from None
        if p.kind == "unit":
            raise UsageError(f"{what}: '{p.unit_word}' is not a unit of {unit}") from None
        if p.kind == "unit inside":
            raise UsageError(f"{what}: a unit word is allowed only on a bare value") from None
        raise UsageError(f"{what}: the value must be a constant ({p.detail})") from None


def _at(text: str | None) -> str | float:
    """--at: 'op' or a time of a transient."""
    if text is None or text.strip().lower() == "op":
        return "op"
    from .main import parse_seconds
    t = parse_seconds(text, "--at")
    if not (math.isfinite(t) and t >= 0):
        raise UsageError(f"--at must be 'op' or a time >= 0 s (it is {t:g})")
    return t


def _names(values: tuple[str, ...]) -> list[str]:
    """Repeated options and comma lists: --out vc --out il, or --out vc,il."""
    out = []
    for v in values:
        out += [p.strip() for p in v.split(",") if p.strip()]
    return out


def _check_output(output: str | Path, what: str, suffixes: tuple[str, ...]) -> None:
    """-o OUTPUT: one of the ``suffixes`` and a file that may be written (``what`` it holds)."""
    from .destination import check_file
    if Path(output).suffix.lower() not in suffixes:
        raise UsageError(f"-o {output}: {what} is written as {' or '.join(suffixes)}")
    check_file(Path(output), what)


def _outputs(default: str = ""):
    """--out of linearize and ac (``default``: what the help says is taken when none is given)."""
    return click.option("--out", "outputs", multiple=True, metavar="NAME",
                        help="an output (repeatable, or comma separated): an .output name or a "
                             "place" + default)


_MODEL = click.argument("model", type=click.Path(dir_okay=False))
_SET = click.option("--set", "sets", multiple=True, metavar="NAME=VALUE",
                    help="override a parameter (repeatable), e.g. --set R1.R=20")
_TIME = click.option("--time", type=_Seconds(), default=None,
                     help="the time [s] at which the sources are taken for the operating point "
                          "(default 0; 10m, 5ms...)")
_INCLUDE = click.option("-I", "--include-dir", multiple=True,
                        help="extra folder searched by .include")
_AT = click.option("--at", "at", default="op", show_default=True,
                   help="'op' (the operating point) or a TIME of a transient from the initial "
                        "values (its state there; the net's .tran step)")


@main.command("op")
@_MODEL
@_SET
@_TIME
@click.option("-o", "--output", help="write the operating point to this .json file")
@_INCLUDE
def op_cmd(model, sets, time, output, include_dir):
    """The operating point of MODEL: every derivative zero, the sources at --time."""
    from ..analyses.op import operating_point
    from ..net import atomic_write
    if output:
        _check_output(output, "the operating point", (".json",))
    net = _load_net(model, include_dir)
    overrides = _parse_sets(sets, net)
    op = operating_point(net, overrides, time or 0.0)
    click.echo(op.text())
    if output:
        atomic_write(Path(output), op.to_json())
        click.echo(f"wrote {output}")


@main.command("linearize")
@_MODEL
@click.option("--in", "inputs", multiple=True, metavar="NAME",
              help="an input (repeatable, or comma separated): a source instance (its value's "
                   "small-signal perturbation: V1, a signal_const) or a parameter (R1.R)")
@_outputs()
@_AT
@_SET
@_TIME
@click.option("-o", "--output", help="write A, B, C, D, the names, units and modes to this .npz "
              "or .mat file")
@_INCLUDE
def linearize_cmd(model, inputs, outputs, at, sets, time, output, include_dir):
    """The linear state-space model of MODEL around the operating point or a transient's state."""
    from ..analyses.linearize import linearize
    if output:
        _check_output(output, "the linear model", (".npz", ".mat"))
    point = _at(at)
    net = _load_net(model, include_dir)
    overrides = _parse_sets(sets, net)
    model_ = linearize(net, _names(inputs), _names(outputs), point, overrides, time or 0.0)
    click.echo(model_.text())
    if output:
        model_.write(output)
        click.echo(f"wrote {output}")


@main.command("ac")
@_MODEL
@click.option("--in", "inp", metavar="NAME", help="the input: a source instance or a parameter "
              "(default: the netlist's .ac in=)")
@_outputs(" (default: the netlist's .ac out=)")
@click.option("--from", "f_from", metavar="F1", help="the first frequency [Hz] (1, 10k, 1meg)")
@click.option("--to", "f_to", metavar="F2", help="the last frequency [Hz]")
@click.option("--points-per-decade", "points", type=int, default=None,
              help="points a decade (default: the netlist's .ac, else 10)")
@_AT
@_SET
@_TIME
@click.option("-o", "--output", help="the table (.csv, its metadata in .csv.json); default: "
              "MODEL's name with _ac.csv")
@click.option("--plot", "plot_dir", type=click.Path(file_okay=False),
              help="also draw a Bode plot per output into this folder")
@_INCLUDE
def ac_cmd(model, inp, outputs, f_from, f_to, points, at, sets, time, output, plot_dir,
           include_dir):
    """The small-signal frequency response of MODEL's outputs to one input."""
    from ..analyses.ac import ac_options, ac_run
    from .destination import check_file, check_folder
    out = Path(output) if output else Path(Path(model).stem + "_ac.csv")
    _check_output(out, "the frequency response", (".csv",))
    check_file(out.with_name(out.name + ".json"), "its metadata")
    if plot_dir:
        check_folder(plot_dir, "the Bode plots")
    point = _at(at)
    f1 = parse_quantity(f_from, "--from", "Hz") if f_from is not None else None
    f2 = parse_quantity(f_to, "--to", "Hz") if f_to is not None else None
    if points is not None and points < 1:
        raise UsageError(f"--points-per-decade must be at least 1 (it is {points})")
    net = _load_net(model, include_dir)
    o = ac_options(net, fstart=f1, fstop=f2, points=points, inp=inp,
                   out=",".join(_names(outputs)) or None)
    overrides = _parse_sets(sets, net)
    r = ac_run(net, o, point, overrides, time or 0.0)
    written = r.write_csv(out)
    click.echo(f"wrote {written[0]} (metadata in {written[1].name}): {len(r.freq_hz)} frequencies "
               f"from {r.freq_hz[0]:g} to {r.freq_hz[-1]:g} Hz, {len(r.outputs)} output"
               f"{'s' if len(r.outputs) != 1 else ''} over {r.input}, at {r.at}")
    if plot_dir:
        for f in r.plot(plot_dir):
            click.echo(f"wrote {f}")
