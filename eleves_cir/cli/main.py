"""The ``elevesc`` command: a thin layer over the library functions.

Exit status: 0 ok, 1 model or run error, 2 usage error.  User errors are printed as
``file:line:col: error: ...`` with the source line and a caret, never as a traceback.
"""

from __future__ import annotations

import contextlib
import difflib
import functools
import math
import sys
import time
from pathlib import Path

import click

from .. import __version__
from ..errors import ModelError, RunError, UsageError

# Deep hierarchies and long sums recurse in the expression code: allow it.
sys.setrecursionlimit(max(sys.getrecursionlimit(), 20000))


def _fail(err: ModelError) -> None:
    click.echo(err.render(), err=True)
    raise SystemExit(err.exit_code)


def _started_as_command() -> bool:
    """This process is the ``elevesc`` command (its console script, or ``python -m
    eleves_cir.cli.main``), not a Python program that called :func:`main`."""
    main_mod = sys.modules.get("__main__")
    spec = getattr(main_mod, "__spec__", None)
    if spec is not None:
        return spec.name in ("eleves_cir.cli.main", "eleves_cir.__main__", "eleves_cir")
    return Path(sys.argv[0]).name.lower().startswith("elevesc") if sys.argv else False


def _exit(code) -> None:
    """End the command's process without the interpreter's teardown.

    Once numba is loaded, Python's finalization frees every module and about 110,000 objects one
    by one, and LLVM's with them: 0.1-0.3 s of a warm run's half second, for a process that is
    ending anyway.  What of the teardown matters is done first: the exit handlers (atexit:
    numba's, llvmlite's, logging's, temporary folders) and the standard streams flushed.  With
    another thread alive, the usual exit (which waits for it)."""
    import atexit
    import os
    import threading
    if code is None:
        code = 0
    elif not isinstance(code, int):
        click.echo(str(code), err=True)
        code = 1
    if threading.active_count() > 1:
        raise SystemExit(code)
    atexit._run_exitfuncs()
    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe, a closed stream
            pass
    os._exit(code)


# the cyclic garbage collector's first threshold in the command's own process: the imports (numpy,
# scipy, numba and its target registries) and the build make some 10^6 objects that live to the
# end, which collections every 700 allocations only scan again (numpy, scipy, numba and the
# kernel imported: 0.67 s with the default, 0.62 s with this, 0.59 s without a collector; the
# fastest of 6 processes). Garbage is still collected, 140 times less often.
GC_THRESHOLD = 100_000


class _Group(click.Group):
    def main(self, args=None, *a, **kw):
        if args is not None or not _started_as_command():  # CliRunner, or a caller's own process
            return super().main(args, *a, **kw)
        import gc
        gc.set_threshold(GC_THRESHOLD, *gc.get_threshold()[1:])
        try:
            super().main(args, *a, **kw)
            code = 0
        except SystemExit as exc:
            code = exc.code
        _exit(code)

    def invoke(self, ctx):
        try:
            return super().invoke(ctx)
        except ModelError as err:
            _fail(err)
        except MemoryError:
            _fail(RunError("out of memory", hint="a shorter run, a larger --interval or a "
                           "smaller net"))
        except OSError as exc:  # what the filesystem does that a command did not foresee
            name = f"'{exc.filename}': " if exc.filename else ""
            _fail(RunError(f"{name}{exc.strerror or exc}"))


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="elevesc")
def main() -> None:
    """eleves-cir: compile .cir netlists to canonical .net files and simulate them."""


def _search(include_dirs: tuple[str, ...]) -> list[Path]:
    return [Path(d) for d in include_dirs]


def _load_net(model: str, include_dirs: tuple[str, ...], analysis_warnings: bool = False):
    return _load_entry(model, include_dirs, analysis_warnings)[0]


def _load_entry(model: str, include_dirs: tuple[str, ...], analysis_warnings: bool = False):
    """``(net, the compile cache's entry)`` of MODEL: a .net read (no entry), a .cir compiled
    or loaded from the compile cache (its warnings printed)."""
    from ..net import load_net
    p = Path(model)
    if not p.exists():
        raise UsageError(f"no such file: '{model}'")
    if p.suffix == ".net":
        return load_net(p), None
    if p.suffix == ".cir":
        if _compiled_already(p):
            raise UsageError(f"'{model}' holds a compiled .net, not a netlist",
                             hint="give it the suffix .net (a .net's first line is 'eleves-net')")
        from ..compiler.cache import lookup
        entry = lookup(p, _search(include_dirs))
        _print_warnings(entry.compiled, analysis_warnings)
        return entry.compiled.net, entry
    raise UsageError(f"'{model}': give a .cir netlist or a compiled .net")


def _print_warnings(compiled, analysis: bool = True) -> None:
    """The compiler's warnings (``file:line:col: warning: ...``), on standard error."""
    for w in compiled.warnings + (compiled.analysis_warnings if analysis else ()):
        click.echo(w.render(), err=True)


def _compiled_already(src: Path) -> bool:
    """``src`` is a compiled .net (its suffix, or the first line every .net starts with)."""
    if src.suffix.lower() == ".net":
        return True
    try:
        with open(src, "rb") as f:
            return f.read(14).lstrip(b"\xef\xbb\xbf").startswith(b"eleves-net ")
    except OSError:
        return False


# ---------------------------------------------------------------------------------------------
@main.command("compile")
@click.argument("source", type=click.Path(dir_okay=False))
@click.option("-o", "--output", help="the .net to write (default: beside the source; '-' for "
              "standard output)")
@click.option("--check", is_flag=True, help="do not write: exit 1 with a diff if the .net is stale")
@click.option("--stats", is_flag=True, help="print each component instance with its number and "
              "its count of flow lines")
@click.option("--explain", is_flag=True, help="print what the index reduction does in each "
              "reachable marking: the relations differentiated, the states made algebraic")
@click.option("--no-origins", is_flag=True, help="leave out the '; file:line' origin fields")
@click.option("-I", "--include-dir", multiple=True, help="extra folder searched by .include")
def compile_cmd(source: str, output: str | None, check: bool, stats: bool, no_origins: bool,
                include_dir: tuple[str, ...], explain: bool = False) -> None:
    """Compile SOURCE (.cir) to its flattened, canonical .net."""
    from ..compiler.cache import compile_cached
    from ..net import atomic_write, write_net
    src = Path(source)
    if not src.exists():
        raise UsageError(f"no such file: '{source}'")
    if _compiled_already(src):
        raise UsageError(f"'{source}' is already compiled: run it with 'elevesc run {source}'",
                         hint="compile takes the .cir netlist it was compiled from")
    if not check and output != "-":
        from .destination import check_file
        check_file(Path(output) if output else src.with_suffix(".net"), "the .net")
    compiled = compile_cached(src, _search(include_dir))
    _print_warnings(compiled)
    text = write_net(compiled.net, origins=not no_origins)
    target = Path(output) if output and output != "-" else src.with_suffix(".net")
    if stats:
        _print_stats(compiled)
    if explain:
        _print_explain(compiled.net, err=output == "-")
    if check:
        try:
            old = target.read_text(encoding="utf-8")
        except FileNotFoundError:
            click.echo(f"{target}: missing (compile it with: elevesc compile {source})", err=True)
            raise SystemExit(1) from None
        except (OSError, UnicodeDecodeError) as exc:
            why = exc.strerror if isinstance(exc, OSError) and exc.strerror else "not UTF-8 text"
            raise UsageError(f"cannot read the committed .net '{target}': {why}") from None
        if old == text:
            click.echo(f"{target}: up to date")
            return
        diff = difflib.unified_diff(old.splitlines(True), text.splitlines(True),
                                    f"{target} (committed)", f"{target} (compiled)")
        sys.stdout.writelines(diff)
        click.echo(f"{target}: stale", err=True)
        raise SystemExit(1)
    if output == "-":
        sys.stdout.write(text)
        return
    atomic_write(target, text)
    net = compiled.net
    if not stats:
        click.echo(f"wrote {target}: {len(net.places)} places, {len(net.transitions)} transitions, "
                   f"{len(net.arcs)} arcs, {len(net.modes)} modes, {len(net.events)} events")


def _print_explain(net, limit: int = 64, err: bool = False) -> None:
    """The index reduction of each marking reachable from the initial one (at most ``limit``);
    on standard error when the .net goes to standard output."""
    echo = functools.partial(click.echo, err=err)
    from ..stepping.system import index_analysis, reachable_markings
    markings, more = reachable_markings(net, limit)
    plain = 0
    for (report, warnings) in index_analysis(net, markings=markings):
        if report.changed or len(markings) == 1:
            for line in report.lines():
                echo(line)
        else:
            plain += 1
        for w in warnings:
            echo(f"  warning: {w}")
    if plain:
        echo(f"{plain} of the {len(markings)} markings shown need no index reduction")
    if more:
        echo(f"(the first {len(markings)} reachable markings are shown; there are more)")


def _print_stats(compiled) -> None:
    from collections import Counter
    click.echo(f"{'no.':>5}  {'instance':<28} {'component':<22} flow lines")
    for k, inst in enumerate(compiled.instances, start=1):
        click.echo(f"{k:>5}  {inst.path:<28} {inst.type_name:<22} {inst.flow_lines}")
    counts = Counter(i.type_name for i in compiled.instances)
    lines = Counter()
    for i in compiled.instances:
        lines[i.type_name] += i.flow_lines
    click.echo("")
    click.echo(f"{'component':<22} {'instances':>9} {'flow lines':>10}")
    for name in sorted(counts):
        click.echo(f"{name:<22} {counts[name]:>9} {lines[name]:>10}")
    click.echo(f"{'total':<22} {sum(counts.values()):>9} {sum(lines.values()):>10}")


# ---------------------------------------------------------------------------------------------
def _parse_sets(sets: tuple[str, ...], net) -> dict[str, float]:
    if not sets:
        return {}  # (and no parser loaded: 25 ms of a run's start-up)
    from ..language import expr as E
    from ..language.parser import parse_expr
    from ..language.units import UnitError, convert
    units = {p.name: p.unit for p in net.params}
    out = {}
    for item in sets:
        name, eq, value = item.partition("=")
        name = name.strip()
        if not eq or not name:
            raise UsageError(f"--set '{item}': write NAME=VALUE")
        try:
            tree = parse_expr(value.strip(), "--set")
        except ModelError as exc:
            raise UsageError(f"--set {item}: {exc.diagnostics[0].message}") from None
        if isinstance(tree, E.Num) and tree.unit is not None:
            try:
                tree = E.Num(convert(tree.value, tree.unit, units.get(name)))
            except UnitError as exc:
                raise UsageError(f"--set {item}: {exc}") from None
        try:
            out[name] = E.evaluate(E.fold(tree), {})
        except E.ExprError as exc:
            raise UsageError(f"--set {item}: the value must be a constant ({exc})") from None
    return out


def parse_seconds(text: str, option: str = "--stop") -> float:
    """A time on the command line, in the netlist's number syntax: ``10m``, ``5ms``, ``2.5e-6``,
    ``10u``, a constant expression (``1/50``); a unit word must be one of time and is converted
    to seconds (``5ms`` -> 0.005; ``10V`` is refused).  UsageError when it is not."""
    from ..language.values import ValueProblem, constant_value
    what = f"{option} '{text}'"
    try:
        return constant_value(text, "s", option)
    except ValueProblem as p:
        if p.kind == "syntax":
            raise UsageError(f"{what}: {p.detail}") from None
        if p.kind == "unit":
            why = f"'{p.unit_word}' is not a unit of time" if "does not match" in p.detail else p.detail
            raise UsageError(f"{what}: {why}", hint="a time: 5ms, 10us, 2.5m or 2.5e-3 (seconds)"
                             ) from None
        if p.kind == "unit inside":
            raise UsageError(f"{what}: a unit word is allowed only on a bare value",
                             hint="write 5ms, or the number of seconds") from None
        raise UsageError(f"{what}: the value must be a constant ({p.detail})") from None


class _Seconds(click.ParamType):
    """A click type for --stop, --step and --interval: :func:`parse_seconds`."""

    name = "SECONDS"

    def convert(self, value, param, ctx):
        if isinstance(value, float):
            return value
        option = f"--{param.name}" if param is not None and param.name else "--stop"
        try:
            return parse_seconds(str(value), option)
        except UsageError as exc:
            msg = exc.diagnostics[0].message.removeprefix(f"{option} ")
            hint = exc.diagnostics[0].hint
            self.fail(msg + (f" ({hint})" if hint else ""), param, ctx)


class _Progress:
    """A progress bar on standard error, shown once a run has taken more than a second."""

    def __init__(self, enabled: bool):
        self.enabled = enabled
        self.start = time.perf_counter()
        self.shown = False

    def __call__(self, fraction: float) -> None:
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.start
        if elapsed < 1.0 and not self.shown:
            return
        self.shown = True
        width = 30
        done = int(width * fraction)
        eta = elapsed / fraction * (1 - fraction) if fraction > 0 else 0
        sys.stderr.write(f"\r[{'#' * done}{'.' * (width - done)}] {100 * fraction:5.1f}%  "
                         f"{elapsed:6.1f} s, about {eta:5.1f} s left ")
        sys.stderr.flush()

    def close(self) -> None:
        if self.shown:
            sys.stderr.write("\n")


def _provenance(model: str, sets: tuple[str, ...], overrides: dict[str, float], net) -> dict:
    """What a result records of its run beyond the solver's metadata: the model file as given
    and the SHA-256 of its content, and each --set override as given (with its unit word, if
    any), its value in the parameter's declared unit and that unit."""
    import hashlib
    h = hashlib.sha256()
    with open(model, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    units = {p.name: p.unit for p in net.params}
    given = {}
    for item in sets:
        name, _, value = item.partition("=")
        given[name.strip()] = value.strip()  # a later --set of the same name wins, as in the run
    return {"model": {"path": model, "sha256": h.hexdigest()},
            "overrides": {name: {"given": given.get(name), "value": value,
                                 "unit": units.get(name)} for name, value in overrides.items()}}


def _write_stdout(result, out: str = "standard output") -> str:
    """``run -o -``: the CSV table to standard output (no sidecar), and its metadata to standard
    error as one line ``# eleves-cir {...}`` (the line a CSV result may start with, which
    :func:`eleves_cir.results.formats.read_result` reads).  Returns what was written to, for the
    messages."""
    import json

    from ..results.formats import write_csv_table
    click.echo("# eleves-cir " + json.dumps(result.meta, sort_keys=True, default=str), err=True)
    sys.stdout.flush()
    try:
        stream = getattr(sys.stdout, "buffer", None)
        if stream is None:  # a text-only stream (a caller's own): the table as text
            from ..results.formats import to_csv
            sys.stdout.write(to_csv(result))
        else:
            write_csv_table(result, stream)
            stream.flush()
    except BrokenPipeError:
        raise RunError("standard output was closed before the whole result was written",
                       hint="the reader (head, a pager) stopped reading") from None
    return out


def _write_kept(write_result, result, out: Path) -> tuple[Path, str | None]:
    """Write ``result`` to ``out``: ``(out, None)``.  When that fails at the end of a run (the
    folder went away, the disk is full), keep the result in a new file of the temporary folder:
    ``(that file, the message saying so)``.  A run is never thrown away for its destination."""
    from .destination import keep_path
    try:
        write_result(result, out)
        return out, None
    except (OSError, UsageError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(
            exc.diagnostics[0].message if isinstance(exc, UsageError) else exc)
    tried = []
    for suffix in dict.fromkeys((out.suffix.lower(), ".csv")):
        kept = None
        try:
            kept = keep_path(out, suffix)
            write_result(result, kept)
            return kept, f"cannot write the result to '{out}' ({why}): it is kept in '{kept}'"
        except (OSError, UsageError) as exc:
            tried.append(f"{kept or suffix}: {exc}")
            if kept is not None:
                with contextlib.suppress(OSError):
                    kept.unlink()
    raise RunError(f"cannot write the result to '{out}' ({why}), nor to the temporary folder "
                   f"({'; '.join(tried)}): the result is lost")


def _check_size(net, opts) -> None:
    from ..stepping.limits import check_run
    check_run(net, opts)


def _read_result(read_result, path: str):
    """A result file read back; a file that is not one is a one-line error naming it."""
    try:
        return read_result(path)
    except (ModelError, OSError, MemoryError):
        raise
    except Exception as exc:  # noqa: BLE001 - whatever an odd file makes a reader raise
        raise UsageError(f"cannot read '{path}': not a result file ({type(exc).__name__}: "
                         f"{str(exc)[:120]})") from None


@main.command("run")
@click.argument("model", type=click.Path(dir_okay=False))
@click.option("-o", "--output", help="result file: .csv (with its metadata in .csv.json), .npz, "
              ".mat or .parquet (default: MODEL's name with .csv, in the current folder); '-' "
              "writes the CSV table to standard output, with no sidecar: its metadata goes to "
              "standard error as one line '# eleves-cir {...}' (JSON), the line a CSV result "
              "may start with")
@click.option("--set", "sets", multiple=True, metavar="NAME=VALUE",
              help="override a parameter (repeatable), e.g. --set M1.R=0.2 or --set V=24")
@click.option("--stop", type=_Seconds(), help="stop time [s] (overrides .tran); numbers as in "
              "the netlist: 10m, 5ms, 2.5e-3")
@click.option("--step", type=_Seconds(), help="time step [s] (overrides .tran); a stop time that "
              "is not a whole number of steps ends on a shorter last step (a warning says so)")
@click.option("--interval", type=_Seconds(), help="output interval [s] (overrides .tran); rounded "
              "to a whole number of steps (a warning says so)")
@click.option("--backend", type=click.Choice(["auto", "native", "numba", "numpy"]),
              default="auto", show_default=True,
              help="auto: the native loop for a net without events of at most 64 solved places, "
              "else the compiled kernel; native: that loop only; numba: the compiled kernel "
              "(cached); numpy: the Python reference")
@click.option("--progress/--no-progress", default=None,
              help="progress bar (default: on a terminal, after one second)")
@click.option("--plot", "plot_dir", type=click.Path(file_okay=False),
              help="also draw the result's figures into this folder")
@click.option("--summary", is_flag=True, help="print the energy summary of a drive-cycle run "
              "(distance, battery energy, Wh/km, state of charge, tracking, losses) and store it "
              "in the result's metadata; see eleves_cir/results/summary.py for the output names it reads")
@click.option("--from-op", is_flag=True, help="start from the operating point at the start time "
              "(every derivative zero, as SPICE without UIC; the netlist's '.tran ... start=op' "
              "does the same) instead of the initial values")
@click.option("-I", "--include-dir", multiple=True, help="extra folder searched by .include")
def run_cmd(model, output, sets, stop, step, interval, backend, progress, plot_dir, include_dir,
            summary=False, from_op=False):
    """Simulate MODEL (a .net, or a .cir compiled on the fly) and write its result."""
    from ..results.formats import SUFFIXES, write_result
    from ..stepping.solver import run_options, simulate
    from .destination import check_file, check_folder
    to_stdout = output == "-"
    out = Path(output) if output and not to_stdout else Path(Path(model).stem + ".csv")
    if to_stdout:
        write_result = functools.partial(_write_stdout, out="standard output")
    if out.is_dir() and not to_stdout:
        check_file(out, "the result")
    if out.suffix.lower() not in SUFFIXES:
        raise UsageError(f"-o {out}: the output's suffix must be one of {', '.join(SUFFIXES)}")
    for v, nm in ((stop, "--stop"), (step, "--step"), (interval, "--interval")):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise UsageError(f"{nm} must be a positive number of seconds (it is {v})")
    # the destinations before the work: a result that cannot be written is known now
    if not to_stdout:
        check_file(out, "the result")
        if out.suffix.lower() == ".csv":
            check_file(out.with_name(out.name + ".json"), "the result's metadata")
    if plot_dir:
        check_folder(plot_dir, "the figures")
    net = _load_net(model, include_dir)
    overrides = _parse_sets(sets, net)
    opts = run_options(net, step=step, stop=stop, interval=interval, backend=backend,
                       **({"from_op": 1} if from_op else {}))
    _check_size(net, opts)
    provenance = _provenance(model, sets, overrides, net)
    from ..stepping.jitcache import set_notice
    set_notice(functools.partial(click.echo, err=True))  # a word if code is compiled first
    bar = _Progress(sys.stderr.isatty() if progress is None else progress)
    try:
        result = simulate(net, overrides, opts, progress=bar)
    except RunError as err:
        bar.close()
        if err.partial is not None:
            err.partial.meta.update(provenance)
            kept, why = ((write_result(err.partial), None) if to_stdout
                         else _write_kept(write_result, err.partial, out))
            if why:
                click.echo(f"error: {why}", err=True)
            click.echo(f"wrote the result up to t = {err.partial.meta['t_end']:.9g} s to {kept} "
                       "(marked incomplete)", err=True)
        _fail(err)
    bar.close()
    result.meta.update(provenance)
    for w in result.meta.get("warnings", ()):
        click.echo(f"warning: {w}", err=True)
    if summary:
        from ..results.summary import format_summary, summarize
        try:
            result.meta["summary"] = summarize(result)
            if net.metrics:  # the net's own figures of merit (.metric), as a sweep computes them
                result.meta["summary"].update(_metric_summary(net, overrides, result))
        except ModelError as err:  # the result is still written, without its summary
            kept, why = ((write_result(result), None) if to_stdout
                         else _write_kept(write_result, result, out))
            click.echo(f"{'error: ' + why if why else 'wrote ' + str(kept)} (without a summary)",
                       err=True)
            _fail(err)
    if to_stdout:
        kept, why = write_result(result), None
    else:
        kept, why = _write_kept(write_result, result, out)
    if why:
        _fail(RunError(why))
    n = len(result.columns["time"])
    side = f" (metadata in {out.name}.json)" if out.suffix.lower() == ".csv" and not to_stdout else ""
    # with -o -, standard output is the table alone: the messages go to standard error
    located = result.meta.get("events_located") or 0
    events = (f" ({result.meta['firings']} firings, {located} of their instants located within "
              f"a step)" if result.meta.get("firings") else "")
    # grid steps whose Newton failed, taken in sub-steps (said only when there were some)
    subs = result.meta.get("substepped_steps") or 0
    substeps = (f" ({subs} of them in {result.meta['substeps']} sub-steps, where Newton failed "
                f"at the full step)" if subs else "")
    click.echo(f"wrote {kept}{side}: {n} samples of {len(result.names) - 1} columns, t = "
               f"{opts.start:g} to {result.meta['t_end']:g} s, {result.meta['steps']} steps"
               f"{substeps}{events} in {result.meta['wall_time_s']:.3g} s", err=to_stdout)
    if summary:
        click.echo(format_summary(result.meta["summary"], f"summary of {model}"), err=to_stdout)
    if plot_dir:
        from ..results.plot import plot_result
        for f in plot_result(result, Path(plot_dir)):
            click.echo(f"wrote {f}", err=to_stdout)


def _metric_summary(net, overrides: dict[str, float], result) -> dict:
    """``{"metrics": name -> value, "metric_units": name -> unit}`` of the net's ``.metric``
    lines on ``result`` (the values a sweep's row of the same parameters holds)."""
    from ..analyses import metrics as M
    from ..stepping.solver import _column_units, param_values
    ms = M.from_net(net)
    values = M.evaluate_all(ms, result, param_values(net, overrides),
                            {t.name: (t.xs, t.ys) for t in net.tables})
    cu = _column_units(net, result.names)
    units = {m.name: u for m in ms if (u := M.unit_of(m, cu))}
    return {"metrics": values, "metric_units": units}


# ---------------------------------------------------------------------------------------------
@main.command("sweep")
@click.argument("models", nargs=-1, required=True, type=click.Path(dir_okay=False))
@click.option("--grid", "grids", multiple=True, metavar="NAME=SPEC",
              help="a full-factorial axis (repeatable; several give their product): a list "
              "1200,1400,1600 (unit words as --set takes them: 90A,100A), a range LO:HI:N (N "
              "values, ends included) or LO:HI:N:log")
@click.option("--sample", "samples_", multiple=True, metavar="NAME=LO:HI",
              help="a quasi-random axis over [LO, HI] (LO:HI:log: geometric); with --samples")
@click.option("--samples", type=int, help="the number of --sample points")
@click.option("--method", type=click.Choice(["sobol", "lhs", "random"]), default="sobol",
              show_default=True, help="how the --sample points are drawn (scipy.stats.qmc)")
@click.option("--seed", type=int, default=0, show_default=True,
              help="the seed of the --sample points (the same seed, the same study)")
@click.option("--metric", "metrics", multiple=True, metavar="NAME=EXPR",
              help="a figure of merit of each run (repeatable), e.g. t5='time_to(vx, 5)' or "
              "r_turn='mean(r, 20, 35)'; a unit may follow in brackets: 'integral(P_batt)/3.6e6 "
              "[kWh]'.  Each model's .metric lines are added")
@click.option("-o", "--output", required=True, help="the study's table: .parquet or .csv (with "
              "its metadata in .csv.json); its journal STUDY.journal beside it keeps every "
              "finished run, so the same command again runs only the missing ones")
@click.option("--series", type=click.Path(file_okay=False),
              help="also keep each run's full result in this folder, as RUN_ID.parquet")
@click.option("--jobs", "-j", type=int, help="worker processes on this machine (default: every "
              "core; 1: in this process)")
@click.option("--dask", metavar="local|ADDRESS", help="run on Dask: 'local' starts a "
              "LocalCluster of --jobs workers, tcp://HOST:PORT uses a running scheduler")
@click.option("--set", "sets", multiple=True, metavar="NAME=VALUE",
              help="a parameter fixed for every run (repeatable)")
@click.option("--stop", type=_Seconds(), help="stop time [s] of every run (overrides .tran)")
@click.option("--step", type=_Seconds(), help="time step [s] of every run (overrides .tran)")
@click.option("--interval", type=_Seconds(), help="output interval [s] (overrides .tran)")
@click.option("--backend", type=click.Choice(["auto", "native", "numba", "numpy"]),
              default="auto", show_default=True,
              help="auto: the native loop for a net without events of at most 64 solved places, "
              "else the compiled kernel; native: that loop only; numba: the compiled kernel "
              "(cached); numpy: the Python reference")
@click.option("--progress/--no-progress", default=None,
              help="progress bar (default: on a terminal)")
@click.option("-I", "--include-dir", multiple=True, help="extra folder searched by .include")
def sweep_cmd(models, grids, samples_, samples, method, seed, metrics, output, series, jobs,
              dask, sets, stop, step, interval, backend, progress, include_dir):
    """Run MODELS over a design of parameter values; write one table, a row a run.

    Columns: run_id, model, each swept parameter, each metric, status ('ok' or the run's
    error), steps, wall_s.  Exit status 1 when a run failed (its row says why)."""
    from ..analyses.sweep import execute, journal_path, plan
    from .destination import check_file
    out = Path(output)
    if out.suffix.lower() not in (".parquet", ".csv"):
        raise UsageError(f"-o {output}: a study's table is a .parquet or a .csv file")
    check_file(out, "the study's table")
    check_file(journal_path(out), "the study's journal")
    if out.suffix.lower() == ".csv":
        check_file(out.with_name(out.name + ".json"), "the table's metadata")
    echo = functools.partial(click.echo, err=True)
    p = plan(list(models), grid=list(grids), sample=list(samples_), samples=samples,
             method=method, seed=seed, metrics=list(metrics), sets=list(sets), stop=stop,
             step=step, interval=interval, backend=backend, include_dirs=include_dir,
             notice=echo)
    echo(f"{len(p.runs)} runs: {len(p.models)} model(s)"
         + (f" x {', '.join(p.params)}" if p.params else "")
         + (f"; metrics {', '.join(p.metrics)}" if p.metrics else "; no metrics"))
    t0 = time.perf_counter()
    try:
        df = execute(p, output=out, series=series, jobs=jobs, dask=dask,
                     progress=sys.stderr.isatty() if progress is None else progress, notice=echo)
    except KeyboardInterrupt:
        echo(f"interrupted: the finished runs are kept in {journal_path(out)}; the same command "
             "again runs the others")
        raise SystemExit(130) from None
    failed = df.attrs["failed"]
    side = f" (metadata in {out.name}.json)" if out.suffix.lower() == ".csv" else ""
    click.echo(f"wrote {out}{side}: {len(df)} runs ({df.attrs['computed']} run now, "
               f"{df.attrs['reused']} from the journal) in {time.perf_counter() - t0:.1f} s")
    if failed:
        first = df.loc[df["status"] != "ok", "status"].iloc[0]
        echo(f"error: {failed} of {len(df)} runs failed (their status in the table; the first: "
             f"{first})")
        raise SystemExit(1)


# ---------------------------------------------------------------------------------------------
@main.command("new")
@click.argument("target", type=click.Path(dir_okay=False))
@click.option("--config", type=click.Choice(["integral", "traction", "propulsion"]),
              default="traction", show_default=True,
              help="driven wheels: all four (integral), the front (traction) or the rear (propulsion)")
@click.option("--motor", type=click.Choice(["pmsm", "dc", "induction"]), default="pmsm",
              show_default=True, help="the motor of each driven wheel, with its drive")
@click.option("--supply", type=click.Choice(["battery", "fuel_cell", "ultracapacitor",
                                             "fuel_cell+ultracapacitor"]),
              default="battery", show_default=True, help="the energy supply on the DC bus")
@click.option("--body", type=click.Choice(["planar", "longitudinal"]), default="longitudinal",
              show_default=True, help="vehicle body: planar (with lateral and yaw motion) or "
              "longitudinal")
@click.option("--force", is_flag=True, help="overwrite TARGET if it exists")
def new_cmd(target: str, config: str, motor: str, supply: str, body: str, force: bool) -> None:
    """Write TARGET (.cir), a commented vehicle netlist built from the library."""
    from ..compiler.builder import build_netlist
    from ..net import atomic_write
    path = Path(target)
    if path.suffix != ".cir":
        raise UsageError(f"'{target}': the netlist's name must end in .cir")
    if path.exists() and not force:
        raise UsageError(f"'{target}' exists", hint="give another name, or --force to overwrite it")
    from .destination import check_file
    check_file(path, "the netlist")
    atomic_write(path, build_netlist(path.name, config, motor, supply, body))
    click.echo(f"wrote {path} ({config}, {motor}, {supply}, {body}); run it with: "
               f"elevesc run {path} --summary")


# ---------------------------------------------------------------------------------------------
@main.command("check")
@click.argument("source", type=click.Path(dir_okay=False))
@click.option("-I", "--include-dir", multiple=True, help="extra folder searched by .include")
def check_cmd(source: str, include_dir: tuple[str, ...]) -> None:
    """Report every problem of SOURCE (.cir or .net) without running it."""
    net, entry = _load_entry(source, include_dir, analysis_warnings=True)
    # what the structural analysis and the index reduction found is kept with a .cir's compile
    # (the compile cache): a second check of it imports neither numpy nor scipy
    summary = entry.check if entry is not None else None
    if summary is None:
        summary = _check_structure(net)
        if entry is not None:
            entry.remember_check(summary)
    for w in summary.warnings:
        click.echo(f"warning: {w}", err=True)
    note = ""
    if summary.changed:
        note = (f"; index reduced: {summary.differentiated} relation(s) differentiated, "
                f"{summary.demoted} state(s) made algebraic (elevesc compile --explain)")
    click.echo(f"{source}: ok ({len(net.places)} places, {len(net.transitions)} transitions, "
               f"{len(net.modes)} modes{note})")


def _check_structure(net):
    """The structural analysis of ``net`` and the index reduction of every reachable marking (at
    most 16): what is singular however the relations are differentiated is an error here, not
    at t = 0 of a run.  ModelError, or what check prints of them."""
    from ..compiler.result import CheckSummary
    from ..reduction.structure import structural_problems
    problems = structural_problems(net)
    if problems:
        from ..errors import Diagnostic
        raise ModelError([Diagnostic(m, None, notes=n) for m, n in problems])
    from ..stepping.system import index_analysis, reachable_markings
    (reduced, warnings), *_ = index_analysis(net, markings=reachable_markings(net, 16)[0])
    return CheckSummary(tuple(str(w) for w in warnings), bool(reduced.changed),
                        len(reduced.differentiated), len(reduced.demoted))


# ---------------------------------------------------------------------------------------------
@main.command("lib")
@click.argument("name", required=False)
def lib_cmd(name: str | None) -> None:
    """List the component library, or show the component NAME."""
    from ..compiler.library import describe, list_components
    comps = list_components()
    if name is None:
        width = max((len(c.name) for c in comps), default=10)
        for c in comps:
            first = c.doc.splitlines()[0] if c.doc else ""
            click.echo(f"{c.name:<{width}}  {c.file:<18} {first}")
        return
    click.echo(describe(name, comps))


# ---------------------------------------------------------------------------------------------
@main.command("plot")
@click.argument("result", type=click.Path(exists=True, dir_okay=False))
@click.option("-o", "--output", required=True, help="a .png, .svg or .pdf file, or a folder for "
              "the standard figures")
@click.option("-y", "columns", multiple=True, help="columns to draw against time (repeatable); "
              "without -y: every column, stacked in one file or one figure each in a folder")
@click.option("--format", "fmt", type=click.Choice(["png", "svg", "pdf"]), default="png",
              show_default=True, help="the figures' format in a folder")
@click.option("-x", "x", help="a study's table (elevesc sweep): the column along x (a swept "
              "parameter), -y a metric; -z METRIC with -y a second parameter: a contour map")
@click.option("-z", "z", help="a study's table: the metric of a contour map over -x and -y")
@click.option("--hue", help="a study's table: one line a value of this column (default: model, "
              "when there are several)")
def plot_cmd(result: str, output: str, columns: tuple[str, ...], fmt: str = "png",
             x: str | None = None, z: str | None = None, hue: str | None = None) -> None:
    """Draw columns of a result file (CSV, NPZ, MAT or Parquet), in the result's column order;
    or a study's table (elevesc sweep): -y METRIC against -x PARAM, or a contour map of -z
    METRIC over -x PARAM and -y PARAM."""
    from ..analyses.sweep import study_file_meta
    if study_file_meta(result) is not None:
        _plot_study(result, output, columns, x, z, hue)
        return
    if x or z or hue:
        raise UsageError(f"-x, -z and --hue draw a study's table; '{result}' is a run's result",
                         hint="draw its columns against time with -y")
    from ..results.formats import read_result
    from ..results.plot import (
        FIGURE_SUFFIXES,
        check_drawable,
        is_figure,
        plot_columns,
        plot_result,
        plot_stack,
    )
    res = _read_result(read_result, result)
    check_drawable(res, f"'{result}'")
    out = Path(output)
    if not columns and out.suffix and not is_figure(out) and not out.is_dir():
        raise UsageError(f"cannot draw '{output}': a figure's name ends in "
                         f"{', '.join(FIGURE_SUFFIXES)}", hint="or give a folder (without a "
                         "suffix) for one figure a column")
    from .destination import check_file, check_folder
    if columns or is_figure(out):
        check_file(out, "the figure")
    else:
        check_folder(out, "the figures")
    if columns:
        f = plot_columns(res, list(columns), out)
    elif is_figure(out):
        f = plot_stack(res, out)
    else:
        for f in plot_result(res, out, fmt):
            click.echo(f"wrote {f}")
        return
    click.echo(f"wrote {f}")


def _plot_study(result: str, output: str, columns: tuple[str, ...], x, z, hue) -> None:
    from ..analyses.sweep import read_study
    from ..results.plot import is_figure, plot_study
    from .destination import check_file
    if x is None or len(columns) != 1:
        raise UsageError(f"'{result}' is a study's table: draw it with -x PARAM -y METRIC (or "
                         "-x PARAM -y PARAM -z METRIC for a contour map)")
    out = Path(output)
    if not is_figure(out):
        raise UsageError(f"cannot draw '{output}': a figure's name ends in .png, .svg or .pdf")
    check_file(out, "the figure")
    df, meta = read_study(result)
    click.echo(f"wrote {plot_study(df, meta, x, columns[0], out, hue=hue, z=z)}")


# the analyses' commands (op, linearize, ac) register themselves on the group
from . import analyses as _analyses  # noqa: E402,F401

if __name__ == "__main__":  # pragma: no cover
    main()
