"""Design-space sweeps: many runs of one or more models, one table of figures of merit.

``elevesc sweep`` and :func:`sweep` (``eleves_cir.sweep``) take models, a design (full-factorial
``grid`` axes, quasi-random ``sample`` points over boxes), metrics (:mod:`.metrics`) and the
options of ``elevesc run``, and give one tidy table, one row per run: ``run_id``, ``model``, each
swept parameter, each metric, ``status`` (``ok`` or the run error's message), ``steps``, ``wall_s``.

How it is laid out, and why:

* **Planning, before any run** (:func:`plan`): every model is loaded (a ``.cir`` compiled), every
  swept or ``--set`` name checked in every model (did you mean), the unit words of the values
  against the parameter's unit, the ranges, the metrics against each model's columns (their
  positions); the runs are listed in a fixed order (model, then the grid's axes in the order
  given, the first outermost, then the sample points), whatever runs them later.
* **A run is identified** by the digest of its model's canonical ``.net`` text (without its
  origin fields and metrics, which do not change a run) with its parameter values (swept and
  ``--set``) and its run options (step, stop, interval, backend and the net's settings): the
  ``run_id``, 16 hexadecimal digits.
* **What travels to a worker** is the ``.net`` text (once per worker and net) and, per run, the
  parameter values and options.  A worker reads a net once (:func:`eleves_cir.net.read_net`)
  and calls :func:`eleves_cir.stepping.solver.simulate` for each of its runs with the values as
  overrides, so whatever the solver reuses between runs of one net, a sweep reuses.
* **Nothing lost**: each finished run is appended to a journal beside the table
  (``STUDY.parquet.journal``, one JSON line a run, flushed and fsync'ed before the next) by the
  one process that collects the results.  A sweep killed at any instant loses at most the runs
  in flight; the same command again reads the journal, runs only the missing ones, and writes
  the table with each run once.  A torn last line (a kill in the middle of a write) is skipped.
  A journal record is reused only for the same metrics (their names and texts); with other
  metrics the run is made again.
* **Execution**: in this process (``jobs=1``), in ``jobs`` worker processes (spawned: a fresh
  interpreter each, safe whatever this process has loaded), or on a Dask cluster (``dask="local"``
  starts a ``LocalCluster``, an address ``tcp://HOST:PORT`` uses a running scheduler).  A Dask
  worker that dies mid-run has its run moved to another worker by the scheduler (it gives up
  after ``distributed.scheduler.allowed-failures`` deaths, 3 by default: the run is then a row
  with that error); a worker process of ``jobs`` that dies has its pool made again for the
  runs not done (a run in flight at three deaths is a row with that error).  The workers start
  with one thread each for OpenMP, OpenBLAS, MKL and numba: the processes are the parallelism.
  Ctrl-C stops the workers; the runs in flight are not recorded.  The table is the same, bit for
  bit but ``wall_s``, whatever ran it.
* **Failures are rows**: a run that fails (Newton, NaN, chattering, a parameter that does not
  evaluate) is a row with its message and NaN metrics, and the sweep goes on.
"""

from __future__ import annotations

import contextlib
import dataclasses
import hashlib
import itertools
import json
import math
import os
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..errors import ModelError, RunError, UsageError, did_you_mean
from . import metrics as M

RUN_ID_DIGITS = 16
JOURNAL_SUFFIX = ".journal"
JOURNAL_MAGIC = "eleves-cir sweep journal 1"
TABLE_SUFFIXES = (".parquet", ".csv")
METHODS = ("sobol", "lhs", "random")
FIXED_COLUMNS = ("run_id", "model")
TAIL_COLUMNS = ("status", "steps", "wall_s")


# ---------------------------------------------------------------------------------------------
# the plan

@dataclass(frozen=True)
class Model:
    """A model of the sweep: its label in the table, its net and the ``.net`` text a worker gets."""

    label: str
    path: str
    net: Any  # eleves_cir.net.Net
    text: str
    digest: str  # of the canonical text without origins and metrics: what a run depends on
    metrics: tuple[M.Metric, ...]  # the metrics of its rows (the sweep's, then its own)


@dataclass(frozen=True)
class Run:
    """One run: its id, its model (index into Plan.models), its parameter values (the swept ones
    in the table's order, then the ``--set`` ones), its options."""

    run_id: str
    model: int
    swept: tuple[tuple[str, float], ...]
    overrides: tuple[tuple[str, float], ...]
    options: Any  # eleves_cir.stepping.solver.RunOptions
    metrics_key: str


@dataclass(frozen=True)
class Plan:
    models: tuple[Model, ...]
    params: tuple[str, ...]          # the swept parameters: the table's columns after 'model'
    metrics: tuple[str, ...]         # the metrics' names: the columns after the parameters
    runs: tuple[Run, ...]
    units: dict[str, str] = field(default_factory=dict)
    design: dict = field(default_factory=dict)   # what was asked, for the table's metadata


def _value(text: str, unit: str | None, what: str) -> float:
    """One value as ``--set`` reads it: the netlist's number syntax or a constant expression; a
    unit word is converted to the parameter's unit (and must match it)."""
    from ..language.values import ValueProblem, constant_value
    try:
        v = constant_value(text, unit, what)
    except ValueProblem as p:
        if p.kind == "syntax":
            raise UsageError(f"{what}: '{text}': {p.detail}") from None
        if p.kind == "unit":
            raise UsageError(f"{what}: '{text}': {p.detail}",
                             hint=f"the parameter's unit is {unit}" if unit else
                             "the parameter declares no unit: give the bare number") from None
        if p.kind == "unit inside":
            raise UsageError(f"{what}: '{text}': a unit word is allowed only on a bare value"
                             ) from None
        raise UsageError(f"{what}: '{text}': the value must be a constant ({p.detail})") from None
    if not math.isfinite(v):
        raise UsageError(f"{what}: '{text}' is not a finite number")
    return v


def grid_values(spec: str | Sequence, unit: str | None, what: str) -> tuple[float, ...]:
    """The values of a ``--grid`` axis: a list ``1200,1400,1600`` (unit words allowed:
    ``90A,100A``), a range ``LO:HI:N`` (N values, ends included) or ``LO:HI:N:log``
    (geometric); or a sequence of numbers (the Python API)."""
    if not isinstance(spec, str):
        vals = tuple(_value(v, unit, what) if isinstance(v, str) else float(v) for v in spec)
        if not vals:
            raise UsageError(f"{what}: no values")
        if not all(math.isfinite(v) for v in vals):
            raise UsageError(f"{what}: the values must be finite numbers")
        return vals
    text = spec.strip()
    if not text:
        raise UsageError(f"{what}: no values", hint="a list 1,2,3 or a range LO:HI:N")
    if ":" in text:
        parts, log = _fields(text, 3, what, "a range is LO:HI:N or LO:HI:N:log")
        lo, hi = _value(parts[0], unit, what), _value(parts[1], unit, what)
        try:
            n = int(parts[2])
        except ValueError:
            raise UsageError(f"{what}: '{text}': N, the number of values, must be a whole "
                             f"number (it is '{parts[2]}')") from None
        if n < 1:
            raise UsageError(f"{what}: '{text}': an empty range (N = {n})",
                             hint="N is the number of values, ends included: LO:HI:5")
        if hi < lo:
            raise UsageError(f"{what}: '{text}': a reversed range (HI = {hi:g} is below "
                             f"LO = {lo:g})", hint=f"write {parts[1]}:{parts[0]}:{n}")
        if hi == lo:
            raise UsageError(f"{what}: '{text}': an empty range (LO = HI = {lo:g})",
                             hint=f"for one value write {parts[0]}")
        if n == 1:
            raise UsageError(f"{what}: '{text}': a range of one value",
                             hint="N >= 2 (the ends are included), or write the value alone")
        import numpy as np
        if log:
            if lo <= 0:
                raise UsageError(f"{what}: '{text}': a log range needs LO > 0")
            vals = np.geomspace(lo, hi, n)
        else:
            vals = np.linspace(lo, hi, n)
        return tuple(float(v) for v in vals)
    items = [p for p in text.split(",")]
    if any(not p.strip() for p in items):
        raise UsageError(f"{what}: '{text}': an empty item in the list")
    return tuple(_value(p, unit, what) for p in items)


def _fields(text: str, n: int, what: str, form: str) -> tuple[list[str], bool]:
    """``text`` split at its colons into ``n`` fields, perhaps followed by ``log``: (the fields,
    whether ``log`` ends it); any other count is an error that says the ``form``."""
    parts = [p.strip() for p in text.split(":")]
    log = len(parts) == n + 1 and parts[n].lower() == "log"
    if len(parts) not in (n, n + 1) or (len(parts) == n + 1 and not log):
        raise UsageError(f"{what}: '{text}': {form}")
    return parts, log


def sample_box(spec: str | Sequence, unit: str | None, what: str) -> tuple[float, float, bool]:
    """``LO:HI`` or ``LO:HI:log`` of a ``--sample`` (or a pair of numbers): (lo, hi, log)."""
    if isinstance(spec, str):
        parts, log = _fields(spec, 2, what, "a box is LO:HI or LO:HI:log")
        lo, hi = _value(parts[0], unit, what), _value(parts[1], unit, what)
    else:
        vals = list(spec)
        log = len(vals) == 3 and vals[2] == "log"
        if len(vals) not in (2, 3) or (len(vals) == 3 and not log):
            raise UsageError(f"{what}: give (LO, HI) or (LO, HI, 'log')")
        lo, hi = (_value(v, unit, what) if isinstance(v, str) else float(v) for v in vals[:2])
    if not (math.isfinite(lo) and math.isfinite(hi)):
        raise UsageError(f"{what}: the bounds must be finite numbers")
    if hi < lo:
        raise UsageError(f"{what}: '{spec}': a reversed range (HI = {hi:g} is below LO = {lo:g})")
    if hi == lo:
        raise UsageError(f"{what}: '{spec}': an empty range (LO = HI = {lo:g})")
    if log and lo <= 0:
        raise UsageError(f"{what}: '{spec}': a log range needs LO > 0")
    return lo, hi, log


def sample_points(boxes: Sequence[tuple[float, float, bool]], n: int, method: str,
                  seed: int) -> list[tuple[float, ...]]:
    """``n`` points in the boxes: scipy.stats.qmc's scrambled Sobol or Latin hypercube, or
    uniform random, from ``seed`` (the same seed, the same points)."""
    import numpy as np
    d = len(boxes)
    if method == "sobol":
        import warnings

        from scipy.stats import qmc
        with warnings.catch_warnings():  # "not a power of 2": the balance is the user's choice
            warnings.simplefilter("ignore", UserWarning)
            u = qmc.Sobol(d, scramble=True, seed=seed).random(n)
    elif method == "lhs":
        from scipy.stats import qmc
        u = qmc.LatinHypercube(d, seed=seed).random(n)
    elif method == "random":
        u = np.random.default_rng(seed).random((n, d))
    else:
        raise UsageError(f"unknown sampling method '{method}'", hint=did_you_mean(method, METHODS)
                         or f"one of {', '.join(METHODS)}")
    pts = []
    for row in u:
        p = []
        for (lo, hi, log), x in zip(boxes, row):
            p.append(float(math.exp(math.log(lo) + x * (math.log(hi) - math.log(lo)))) if log
                     else float(lo + x * (hi - lo)))
        pts.append(tuple(p))
    return pts


def _labels(paths: Sequence[str]) -> list[str]:
    """A model's name in the table: its file's stem, or the path as given when two stems clash."""
    stems = [Path(p).stem for p in paths]
    return [s if stems.count(s) == 1 else p for s, p in zip(stems, paths)]


def net_digest(net) -> str:
    """The digest of what a run of ``net`` depends on: its canonical text without the origin
    fields (file:line), the source's name and the metrics."""
    from ..net import write_net
    text = write_net(dataclasses.replace(net, source_name="", metrics=()), origins=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


def run_id(digest: str, overrides: Iterable[tuple[str, float]], options) -> str:
    """The id of a run: a digest of its net's, its parameter values and its options."""
    opts = {k: v for k, v in sorted(dataclasses.asdict(options).items())}
    body = json.dumps({"net": digest, "values": sorted((k, float(v)) for k, v in overrides),
                       "options": opts}, sort_keys=True, allow_nan=True)
    return hashlib.sha256(("eleves-cir run 1\n" + body).encode("utf-8")).hexdigest()[:RUN_ID_DIGITS]


def metrics_key(metrics: Iterable[M.Metric]) -> str:
    body = json.dumps([[m.name, m.text] for m in metrics])
    return hashlib.sha256(body.encode("utf-8")).hexdigest()[:RUN_ID_DIGITS]


def _as_items(spec, option: str) -> list[tuple[str, Any]]:
    """``NAME=SPEC`` strings (the command line) or a mapping (the API) as (name, spec) pairs."""
    if spec is None:
        return []
    if isinstance(spec, Mapping):
        return [(str(k), v) for k, v in spec.items()]
    out = []
    for item in spec:
        if not isinstance(item, str):
            raise UsageError(f"{option}: give NAME=SPEC items or a mapping")
        name, eq, value = item.partition("=")
        if not eq or not name.strip():
            raise UsageError(f"{option} '{item}': write NAME=SPEC")
        out.append((name.strip(), value))
    return out


def plan(models: Sequence[str], grid=None, sample=None, samples: int | None = None,
         method: str = "sobol", seed: int = 0, metrics=None, sets=None,
         stop: float | None = None, step: float | None = None, interval: float | None = None,
         backend: str = "auto", include_dirs: Sequence[str] = (),
         notice: Callable[[str], None] | None = None) -> Plan:
    """Check everything and list the runs (see the module's docstring); UsageError or
    ModelError, with their positions, on bad input, before any run."""
    from ..stepping.solver import _column_units, run_options
    if not models:
        raise UsageError("no model: give one or more .cir or .net files")
    if method not in METHODS:
        raise UsageError(f"--method {method}: unknown sampling method",
                         hint=did_you_mean(method, METHODS) or f"one of {', '.join(METHODS)}")
    for v, nm in ((stop, "--stop"), (step, "--step"), (interval, "--interval")):
        if v is not None and not (math.isfinite(v) and v > 0):
            raise UsageError(f"{nm} must be a positive number of seconds (it is {v})")
    paths = [str(m) for m in models]
    loaded = [_load(p, include_dirs, notice) for p in paths]
    labels = _labels(paths)
    digests = [net_digest(n) for n in loaded]
    for i, d in enumerate(digests):
        j = digests.index(d)
        if j != i:
            raise UsageError(f"'{paths[i]}' is the same model as '{paths[j]}'",
                             hint="give each model once")

    grid_items = _as_items(grid, "--grid")
    sample_items = _as_items(sample, "--sample")
    set_items = _as_items(sets, "--set")
    if sample_items and not samples:
        raise UsageError("--sample needs --samples N, the number of points")
    if samples is not None and not sample_items:
        raise UsageError("--samples needs at least one --sample NAME=LO:HI")
    if samples is not None and samples < 1:
        raise UsageError(f"--samples {samples}: the number of points must be at least 1")

    seen: dict[str, str] = {}
    for opt, items in (("--grid", grid_items), ("--sample", sample_items), ("--set", set_items)):
        for name, _ in items:
            if name in seen:
                raise UsageError(f"{opt} {name}: '{name}' is already given by {seen[name]}",
                                 hint="give each parameter once")
            seen[name] = opt

    # every name in every model, with one unit across them
    units: dict[str, str | None] = {}
    for name, opt in seen.items():
        have = [{p.name: p.unit for p in n.params} for n in loaded]
        if not any(name in h for h in have):
            which = f"'{paths[0]}' has no" if len(loaded) == 1 else "none of the models has a"
            raise UsageError(f"{opt} {name}: {which} parameter '{name}'",
                             hint=did_you_mean(name, set().union(*have)))
        for p, h in zip(paths, have):
            if name not in h:
                raise UsageError(f"{opt} {name}: '{p}' has no parameter '{name}' (the other "
                                 "models have it)", hint=did_you_mean(name, h)
                                 or "sweep the models that have it, or add the parameter")
        us = {h[name] for h in have}
        if len(us) > 1:
            raise UsageError(f"{opt} {name}: the models declare it in different units ("
                             + ", ".join(f"{p}: {h[name] or 'none'}" for p, h in zip(paths, have))
                             + ")", hint="sweep models whose parameter has one unit")
        units[name] = us.pop()

    axes = [(name, grid_values(spec, units[name], f"--grid {name}")) for name, spec in grid_items]
    boxes = [(name, sample_box(spec, units[name], f"--sample {name}")) for name, spec in sample_items]
    fixed_vals = tuple((name, _value(spec, units[name], f"--set {name}") if isinstance(spec, str)
                        else float(spec)) for name, spec in set_items)

    # the metrics: the sweep's, then each model's own (a sweep's metric of the same name wins)
    sweep_metrics = [m if isinstance(m, M.Metric) else M.parse_option(m) for m in
                     (_metric_items(metrics))]
    names = [m.name for m in sweep_metrics]
    dup = next((n for n in names if names.count(n) > 1), None)
    if dup:
        raise UsageError(f"--metric {dup}: given twice", hint="give each metric its own name")
    swept = [n for n, _ in axes] + [n for n, _ in boxes]
    per_model: list[tuple[M.Metric, ...]] = []
    diags = []
    for p, net in zip(paths, loaded):
        own = [m for m in M.from_net(net) if m.name not in names]
        ms = tuple(sweep_metrics + own)
        diags += M.check_metrics([m for m in ms if m.where.startswith("--")], net,
                                 p if len(paths) > 1 else None)
        diags += M.check_metrics([m for m in ms if not m.where.startswith("--")], net, p)
        per_model.append(ms)
    if diags:
        raise UsageError(diags)
    all_metrics = list(dict.fromkeys(m.name for ms in per_model for m in ms))
    for n in all_metrics:
        if n in swept:
            raise UsageError(f"the metric '{n}' has the name of a swept parameter",
                             hint="give the metric another name")

    # run options per model, checked (a run that cannot be held in memory is refused now)
    options = []
    for net in loaded:
        opts = run_options(net, step=step, stop=stop, interval=interval, backend=backend)
        _check_size(net, opts)
        options.append(opts)

    points = ([()] if not boxes else
              sample_points([b for _, b in boxes], int(samples), method, int(seed)))
    runs = []
    for k in range(len(loaded)):
        mkey = metrics_key(per_model[k])
        for combo in itertools.product(*(vals for _, vals in axes)):
            for pt in points:
                sw = tuple(zip(swept, (*combo, *pt)))
                over = sw + fixed_vals
                runs.append(Run(run_id(digests[k], over, options[k]), k, sw, over, options[k],
                                mkey))
    unit_map = {n: u for n, u in units.items() if u and n in swept}
    for k, net in enumerate(loaded):
        cu = _column_units(net, M.result_columns(net))
        for m in per_model[k]:
            u = M.unit_of(m, cu)
            if u and m.name not in unit_map:
                unit_map[m.name] = u
    unit_map.update(wall_s="s")
    model_objs = tuple(Model(labels[k], paths[k], loaded[k], _net_text(loaded[k]), digests[k],
                             per_model[k]) for k in range(len(loaded)))
    design = {"grid": {n: list(v) for n, v in axes},
              "sample": ({n: list(b) for n, b in boxes} if boxes else {}),
              "samples": samples, "method": method if boxes else None,
              "seed": seed if boxes else None, "set": dict(fixed_vals),
              "stop": stop, "step": step, "interval": interval, "backend": backend}
    return Plan(model_objs, tuple(swept), tuple(all_metrics), tuple(runs), unit_map, design)


def _metric_items(metrics) -> list:
    if metrics is None:
        return []
    if isinstance(metrics, Mapping):
        return [f"{k}={v}" for k, v in metrics.items()]
    if isinstance(metrics, str):
        return [metrics]
    return list(metrics)


def _net_text(net) -> str:
    from ..net import write_net
    return write_net(net)


def _load(path: str, include_dirs: Sequence[str], notice):
    """A model's net: a .net read, a .cir compiled (its warnings said through ``notice``)."""
    from ..compiler.cache import compile_cached
    from ..net import load_net
    p = Path(path)
    if not p.exists():
        raise UsageError(f"no such file: '{path}'")
    if p.suffix == ".net":
        return load_net(p)
    if p.suffix != ".cir":
        raise UsageError(f"'{path}': give a .cir netlist or a compiled .net")
    compiled = compile_cached(p, [Path(d) for d in include_dirs])
    if notice is not None:
        for w in compiled.warnings:
            notice(w.render())
    return compiled.net


def _check_size(net, opts) -> None:
    from ..stepping.limits import check_run
    check_run(net, opts)


# ---------------------------------------------------------------------------------------------
# the worker

@dataclass(frozen=True)
class Task:
    """What a worker gets for one run (the .net text comes once per net)."""

    run_id: str
    digest: str
    label: str
    overrides: tuple[tuple[str, float], ...]
    options: Any
    metrics: tuple[M.Metric, ...]
    series: bool


_NETS: dict[str, Any] = {}   # digest -> Net, in each worker process
_TEXTS: dict[str, str] = {}  # digest -> .net text (given to the worker processes at their start)


def _init_worker(texts: dict[str, str]) -> None:
    """A worker process's start: the nets' texts, Ctrl-C left to the parent (which stops the
    workers), the solver imported."""
    import signal
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    sys.setrecursionlimit(max(sys.getrecursionlimit(), 20000))
    _TEXTS.update(texts)
    from ..stepping import solver  # noqa: F401 - the imports, before the first run


def _net_of(task: Task, text: str | None):
    net = _NETS.get(task.digest)
    if net is None:
        from ..net import read_net
        net = read_net(text if text is not None else _TEXTS[task.digest], f"{task.label}.net")
        _NETS[task.digest] = net
    return net


def run_task(task: Task, text: str | None = None) -> dict:
    """One run in a worker: simulate, then the metrics; a failure is a record with its message
    (never an exception: the sweep goes on)."""
    import numpy as np
    t0 = time.perf_counter()
    rec: dict[str, Any] = {"run_id": task.run_id, "status": "ok", "steps": 0}
    values = {m.name: math.nan for m in task.metrics}
    result = None
    try:
        sys.setrecursionlimit(max(sys.getrecursionlimit(), 20000))
        from ..stepping.solver import param_values, simulate
        net = _net_of(task, text)
        over = dict(task.overrides)
        result = simulate(net, over, task.options)
        rec["steps"] = int(result.meta.get("steps", 0))
        rec["stepping_s"] = float(result.meta.get("wall_time_s", math.nan))
        params = param_values(net, over)
        tables = {t.name: (t.xs, t.ys) for t in net.tables}
        values = M.evaluate_all(task.metrics, result, params, tables)
    except RunError as err:
        if _interrupted(err):  # Ctrl-C in this process: the sweep stops, the run is not recorded
            raise KeyboardInterrupt from None
        rec["status"] = _one_line(err)
        if err.partial is not None:
            rec["steps"] = _steps_made(err.partial.meta, task.options)
            result = err.partial
    except ModelError as err:  # a parameter that does not evaluate, a usage problem of the run
        rec["status"] = _one_line(err)
    except MemoryError:
        rec["status"] = "out of memory"
    except Exception as exc:  # noqa: BLE001 - a bug is a failed row, not a lost sweep
        rec["status"] = f"internal error: {type(exc).__name__}: {str(exc)[:200]}"
    rec["metrics"] = {k: float(v) for k, v in values.items()}
    rec["wall_s"] = time.perf_counter() - t0
    if task.series and result is not None:
        rec["series"] = ({k: np.asarray(v) for k, v in result.columns.items()}, dict(result.meta))
    return rec


def _interrupted(err: RunError) -> bool:
    """The solver's error for a Ctrl-C during a run (it ends the run with its partial result)."""
    return bool(err.diagnostics) and err.diagnostics[0].message.startswith("interrupted at t = ")


def _steps_made(meta: dict, options) -> int:
    """The steps a failed run made: up to its last good point (its ``steps`` are those it was
    to make)."""
    try:
        return max(0, int(round((float(meta["t_end"]) - options.start) / float(meta["step"]))))
    except (KeyError, TypeError, ValueError, ZeroDivisionError):
        return 0


def _one_line(err: ModelError) -> str:
    d = err.diagnostics[0] if err.diagnostics else None
    msg = d.message if d is not None else str(err)
    msg = " ".join(msg.split())
    return (f"{d.span}: {msg}" if d is not None and d.span is not None else msg) or "failed"


# ---------------------------------------------------------------------------------------------
# the journal

class Journal:
    """The durable record of finished runs: one JSON line each, appended, flushed and fsync'ed.

    Only the process that collects the results writes; a lock (``flock``) keeps a second sweep
    from writing the same journal at the same time."""

    def __init__(self, path: Path):
        self.path = path
        self.records: dict[str, dict] = {}
        self._f = None

    def open(self) -> Journal:
        import fcntl
        exists = self.path.exists()
        self._f = open(self.path, "a+", encoding="utf-8", newline="\n")
        try:
            fcntl.flock(self._f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError:
            self._f.close()
            self._f = None
            raise UsageError(f"another sweep is writing '{self.path}'",
                             hint="wait for it to end, or give another -o") from None
        self._f.seek(0)
        text = self._f.read()
        lines = text.split("\n")
        if exists and lines and lines[0] and lines[0] != JOURNAL_MAGIC:
            self._f.close()
            raise UsageError(f"'{self.path}' is not a sweep's journal (its first line)",
                             hint="move it away, or give another -o")
        for line in lines[1:]:
            try:
                rec = json.loads(line)
            except ValueError:  # the torn end of a write that was killed, or a blank line
                continue
            if isinstance(rec, dict) and isinstance(rec.get("run_id"), str):
                self.records[rec["run_id"]] = rec
        if not text:
            self._write(JOURNAL_MAGIC)
        elif not text.endswith("\n"):  # a torn last line: the next record starts on its own
            self._write("")
        return self

    def _write(self, line: str) -> None:
        self._f.write(line + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())

    def add(self, rec: dict) -> None:
        self.records[rec["run_id"]] = rec
        if self._f is not None:
            self._write(json.dumps(rec, allow_nan=True, sort_keys=True))

    def close(self) -> None:
        if self._f is not None:
            self._f.close()
            self._f = None


# ---------------------------------------------------------------------------------------------
# progress

class Progress:
    """A line on standard error, redrawn: runs done, failed, left, and the time left."""

    def __init__(self, total: int, enabled: bool, stream=None):
        self.total, self.enabled = total, enabled
        self.stream = stream or sys.stderr
        self.done = self.failed = 0
        self.start = time.perf_counter()
        self.shown = False

    def update(self, done: int, failed: int) -> None:
        self.done, self.failed = done, failed
        if not self.enabled:
            return
        elapsed = time.perf_counter() - self.start
        frac = done / self.total if self.total else 1.0
        left = elapsed / done * (self.total - done) if done else math.nan
        width = 30
        bar = "#" * int(width * frac) + "." * (width - int(width * frac))
        eta = "" if math.isnan(left) else f", about {_duration(left)} left"
        self.stream.write(f"\r[{bar}] {done}/{self.total} runs, {failed} failed, "
                          f"{self.total - done} to go{eta} ")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            self.stream.write("\n")
            self.stream.flush()


def _duration(s: float) -> str:
    if s < 60:
        return f"{s:.0f} s"
    if s < 3600:
        return f"{int(s // 60)} min {int(s % 60):02d} s"
    return f"{int(s // 3600)} h {int(s % 3600 // 60):02d} min"


# ---------------------------------------------------------------------------------------------
# execution

def default_jobs() -> int:
    """Every core this process may use."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except (AttributeError, OSError):
        return max(1, os.cpu_count() or 1)


def _tasks(plan: Plan, todo: Sequence[Run], series: bool) -> list[Task]:
    return [Task(r.run_id, plan.models[r.model].digest, plan.models[r.model].label, r.overrides,
                 r.options, plan.models[r.model].metrics, series) for r in todo]


def _in_process(tasks, texts, on_done) -> None:
    for t in tasks:
        on_done(run_task(t, texts[t.digest]))


def _processes(tasks, texts, jobs: int, on_done) -> None:
    """``jobs`` spawned worker processes; a pool whose process died (killed, out of memory) is
    made again for the runs not done, and a run in flight at three such deaths is a failed row."""
    pending = {t.run_id: t for t in tasks}
    deaths: dict[str, int] = {}
    with _one_thread_each():  # the environment the workers start in (spawned on demand)
        while pending:
            before = len(pending)
            broken = _pool_round(pending, deaths, texts, jobs, on_done)
            if broken and len(pending) == before == len(tasks):
                raise RunError(
                    "the sweep's worker processes died before they finished any run",
                    hint="from a Python script, call eleves_cir.sweep(..., jobs=N) under "
                    "'if __name__ == \"__main__\":' (the workers are spawned processes, which "
                    "import the script); else --jobs 1 shows what ends them")


def _pool_round(pending: dict, deaths: dict, texts, jobs: int, on_done) -> bool:
    """One pool for the runs pending, until they are all done or the pool broke (True)."""
    import multiprocessing as mp
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
    from concurrent.futures.process import BrokenProcessPool
    pool = ProcessPoolExecutor(max_workers=min(jobs, len(pending)),
                               mp_context=mp.get_context("spawn"),
                               initializer=_init_worker, initargs=(texts,))
    broken = False
    try:
        futs = {pool.submit(run_task, t): t for t in pending.values()}
        while futs:
            done, _ = wait(futs, return_when=FIRST_COMPLETED)
            for f in done:
                t = futs.pop(f)
                try:
                    rec = f.result()
                except BrokenProcessPool:
                    broken = True
                    deaths[t.run_id] = deaths.get(t.run_id, 0) + 1
                    if deaths[t.run_id] >= 3:
                        pending.pop(t.run_id)
                        on_done(_lost(t, "the worker process running it died 3 times"))
                    continue
                pending.pop(t.run_id, None)
                on_done(rec)
    except BaseException:
        _stop_pool(pool)
        raise
    if broken:
        _stop_pool(pool)
    else:
        pool.shutdown(wait=True)
    return broken


# The worker processes are the parallelism: a thread pool of the linear algebra in each would
# only compete for the same cores (Dask's nanny sets the same variables for its workers).
_THREAD_VARIABLES = ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS",
                     "NUMBA_NUM_THREADS")


@contextlib.contextmanager
def _one_thread_each():
    """The environment the spawned workers start in: one thread each for OpenMP, OpenBLAS, MKL
    and numba, unless this process's environment says otherwise; restored afterwards."""
    added = [v for v in _THREAD_VARIABLES if v not in os.environ]
    for v in added:
        os.environ[v] = "1"
    try:
        yield
    finally:
        for v in added:
            os.environ.pop(v, None)


def _stop_pool(pool) -> None:
    """Stop the workers now (a run in flight is lost, not recorded: the next sweep makes it)."""
    procs = list(getattr(pool, "_processes", {}).values())
    for p in procs:
        try:
            p.terminate()
        except (OSError, AttributeError):
            pass
    pool.shutdown(wait=False, cancel_futures=True)


def _lost(t: Task, why: str) -> dict:
    return {"run_id": t.run_id, "status": why, "steps": 0, "wall_s": math.nan,
            "metrics": {m.name: math.nan for m in t.metrics}}


def _dask(tasks, texts, address: str, jobs: int, on_done, notice) -> None:
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError:
        raise UsageError("--dask needs dask.distributed",
                         hint='pip install "eleves-cir[dask]" (or "dask[distributed]")') from None
    import logging
    cluster = None
    if address == "local":
        cluster = LocalCluster(n_workers=jobs, threads_per_worker=1, processes=True,
                               dashboard_address=":0", silence_logs=logging.ERROR)
        client = Client(cluster)
    else:
        try:
            client = Client(address, timeout="20s")
        except (OSError, TimeoutError, ValueError) as exc:
            raise UsageError(f"--dask {address}: cannot reach the Dask scheduler ({exc})",
                             hint="start one with 'dask scheduler' and workers with "
                             "'dask worker tcp://HOST:PORT'") from None
    try:
        if notice is not None:
            link = getattr(client, "dashboard_link", None)
            n = len(client.scheduler_info().get("workers", {}))
            notice(f"dask: {n} worker(s) at {client.scheduler.address}"
                   + (f", dashboard {link}" if link else ""))
        shared = {d: client.scatter(text, broadcast=True, hash=False) for d, text in texts.items()}
        futs = {}
        for t in tasks:
            f = client.submit(run_task, t, shared[t.digest], key=f"elevesc-run-{t.run_id}",
                              pure=False)
            futs[f] = t
        for f in as_completed(list(futs)):
            t = futs[f]
            try:
                rec = f.result()
            except Exception as exc:  # noqa: BLE001 - KilledWorker, a worker without eleves_cir
                why = f"{type(exc).__name__}: {str(exc)[:200]}"
                if type(exc).__name__ == "KilledWorker":
                    why = "the Dask workers running it died (KilledWorker)"
                rec = _lost(t, why)
            on_done(rec)
    finally:
        client.close()
        if cluster is not None:
            cluster.close()


# ---------------------------------------------------------------------------------------------
# the whole sweep

def journal_path(output: str | Path) -> Path:
    output = Path(output)
    return output.with_name(output.name + JOURNAL_SUFFIX)


def execute(p: Plan, output: str | Path | None = None, series: str | Path | None = None,
            jobs: int | None = None, dask: str | None = None, progress: bool = False,
            notice: Callable[[str], None] | None = None):
    """Run what the journal does not hold yet, then write the table; the table as a DataFrame
    (its ``attrs``: ``failed``, ``computed``, ``reused``, ``meta``)."""
    jobs = default_jobs() if jobs is None else int(jobs)
    if jobs < 1:
        raise UsageError(f"--jobs {jobs}: at least 1")
    out = Path(output) if output is not None else None
    if out is not None and out.suffix.lower() not in TABLE_SUFFIXES:
        raise UsageError(f"-o {out}: a study's table is a .parquet or a .csv file")
    series_dir = Path(series) if series is not None else None
    if series_dir is not None:
        try:
            series_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise UsageError(f"--series {series_dir}: cannot make the folder ({exc.strerror})") \
                from None
    journal = Journal(journal_path(out)).open() if out is not None else Journal(Path("-"))
    try:
        todo = []
        for r in p.runs:
            rec = journal.records.get(r.run_id)
            if rec is not None and rec.get("metrics_key") == r.metrics_key and (
                    series_dir is None or (series_dir / f"{r.run_id}.parquet").exists()):
                continue
            todo.append(r)
        reused = len(p.runs) - len(todo)
        if notice is not None and reused:
            notice(f"{reused} of the {len(p.runs)} runs are in {journal.path} already: "
                   f"{len(todo)} to run")
        bar = Progress(len(p.runs), progress)
        again = {r.run_id for r in todo}
        state = {"done": reused, "failed": sum(
            1 for r in p.runs if r.run_id not in again
            and journal.records[r.run_id]["status"] != "ok")}
        keys = {r.run_id: r.metrics_key for r in todo}
        labels = {r.run_id: p.models[r.model].label for r in todo}

        def on_done(rec: dict) -> None:
            s = rec.pop("series", None)
            if s is not None and series_dir is not None:
                _write_series(series_dir, rec["run_id"], labels[rec["run_id"]], s)
            rec["metrics_key"] = keys[rec["run_id"]]
            journal.add(rec)
            state["done"] += 1
            state["failed"] += rec["status"] != "ok"
            bar.update(state["done"], state["failed"])

        tasks = _tasks(p, todo, series_dir is not None)
        texts = {m.digest: m.text for m in p.models}
        backend = p.design.get("backend", "numba")
        if tasks and backend in ("numba", "auto"):
            from ..stepping.jitcache import kernel_cached, load_kernel
            if not kernel_cached():  # once here, not in every worker at the same time
                load_kernel(notice or (lambda s: None))
        # (the native loop's code, when no cache holds it, is made by the first run that
        # steps in it: auto may send none there, and making it costs numba's import and 3 s)
        bar.update(state["done"], state["failed"])
        try:
            if not tasks:
                pass
            elif dask:
                _dask(tasks, texts, dask, jobs, on_done, notice)
            elif jobs == 1 or len(tasks) == 1:
                _in_process(tasks, texts, on_done)
            else:
                _processes(tasks, texts, jobs, on_done)
        finally:
            bar.close()
        missing = [r.run_id for r in p.runs if r.run_id not in journal.records]
        if missing:  # pragma: no cover - every path above records each run
            raise RunError(f"{len(missing)} runs have no record")
        df = table(p, journal.records)
        meta = study_meta(p, df)
        if out is not None:
            write_table(df, out, meta)
        df.attrs.update(failed=int((df["status"] != "ok").sum()), computed=len(todo),
                        reused=reused, meta=meta,
                        stepping_s={r.run_id: journal.records[r.run_id].get("stepping_s")
                                    for r in p.runs})
        return df
    finally:
        journal.close()


def _write_series(folder: Path, rid: str, label: str, s) -> None:
    from ..results.formats import write_result
    from ..stepping.solver import Result
    cols, meta = s
    meta = dict(meta, run_id=rid, model=label)
    write_result(Result(cols, meta), folder / f"{rid}.parquet")


def table(p: Plan, records: Mapping[str, dict]):
    """The tidy table: one row per run of the plan, in its order."""
    import numpy as np
    import pandas as pd
    cols: dict[str, list] = {c: [] for c in (*FIXED_COLUMNS, *p.params, *p.metrics, *TAIL_COLUMNS)}
    for r in p.runs:
        rec = records[r.run_id]
        cols["run_id"].append(r.run_id)
        cols["model"].append(p.models[r.model].label)
        sw = dict(r.swept)
        for n in p.params:
            cols[n].append(sw[n])
        vals = rec.get("metrics", {})
        for n in p.metrics:
            v = vals.get(n)
            cols[n].append(math.nan if v is None else float(v))
        cols["status"].append(str(rec["status"]))
        cols["steps"].append(int(rec.get("steps") or 0))
        w = rec.get("wall_s")
        cols["wall_s"].append(math.nan if w is None else float(w))
    data = {}
    for c, v in cols.items():
        if c in ("run_id", "model", "status"):
            data[c] = pd.Series(v, dtype=object)
        elif c == "steps":
            data[c] = pd.Series(v, dtype=np.int64)
        else:
            data[c] = pd.Series(v, dtype=np.float64)
    return pd.DataFrame(data)


def study_meta(p: Plan, df) -> dict:
    """The table's metadata: units, the metrics' texts, the models, the design."""
    metrics: dict[str, dict] = {}
    for m in p.models:
        for x in m.metrics:
            metrics.setdefault(x.name, {})[m.label] = x.text
    return {"kind": "study", "columns": list(df.columns), "parameters": list(p.params),
            "metrics": {n: metrics.get(n, {}) for n in p.metrics}, "units": dict(p.units),
            "models": {m.label: {"path": m.path, "net_sha256": m.digest} for m in p.models},
            "design": p.design, "runs": len(df), "failed": int((df["status"] != "ok").sum())}


def write_table(df, path: Path, meta: dict) -> Path:
    """Write the table atomically: Parquet with the metadata under ``eleves-cir`` (and its
    digest), or CSV (each float in its shortest exact text) with the sidecar ``STUDY.csv.json``,
    as :mod:`eleves_cir.results.formats` lays out results."""
    from ..net import atomic_files
    from ..results.formats import META_KEY, _digest, _file_digest, sidecar
    text = json.dumps(meta, sort_keys=True, default=str)
    if path.suffix.lower() == ".parquet":
        import pyarrow as pa
        import pyarrow.parquet as pq
        t = pa.Table.from_pandas(df, preserve_index=False)
        kv = dict(t.schema.metadata or {})
        kv[META_KEY.encode()] = text.encode()
        kv[(META_KEY + "-sha256").encode()] = _digest(text).encode()
        t = t.replace_schema_metadata(kv)
        with atomic_files(path) as (tmp,):
            pq.write_table(t, tmp, compression="zstd", write_page_checksum=True)
        return path
    side = sidecar(path)
    with atomic_files(path, side) as (tmp, tmp_side):
        with open(tmp, "w", encoding="utf-8", newline="\n") as f:
            f.write(",".join(df.columns) + "\n")
            for row in df.itertuples(index=False):
                f.write(",".join(_csv_cell(v) for v in row) + "\n")
        info = {"table": path.name, "columns": list(df.columns), "rows": len(df),
                "sha256": _file_digest(tmp), "meta": json.loads(text)}
        tmp_side.write_text(json.dumps(info, indent=1) + "\n", encoding="utf-8")
    return path


def _csv_cell(v) -> str:
    if isinstance(v, str):
        if any(c in v for c in ',"\n\r') or v != v.strip():
            return '"' + v.replace('"', '""') + '"'
        return v
    if isinstance(v, (int,)) and not isinstance(v, bool):
        return str(v)
    try:
        import numpy as np
        if isinstance(v, np.integer):
            return str(int(v))
    except ImportError:  # pragma: no cover
        pass
    return repr(float(v))


def read_study(path: str | Path):
    """A study's table and its metadata: ``(DataFrame, meta)``; UsageError if ``path`` is not one."""
    import pandas as pd
    path = Path(path)
    meta = study_file_meta(path)
    if meta is None:
        raise UsageError(f"'{path}' is not a study's table (elevesc sweep writes them)")
    if path.suffix.lower() == ".parquet":
        import pyarrow.parquet as pq
        df = pq.read_table(path).to_pandas()
    else:
        text_cols = ("run_id", "model", "status")
        na = {c: ["nan", "NaN", ""] for c in meta.get("columns", []) if c not in text_cols}
        # exact floats: pandas 3 parses them so by default (and deprecates the option)
        exact = {"float_precision": "round_trip"} if int(pd.__version__.split(".")[0]) < 3 else {}
        df = pd.read_csv(path, dtype=dict.fromkeys(text_cols, str), keep_default_na=False,
                         na_values=na, **exact)
    return df, meta


def study_file_meta(path: str | Path) -> dict | None:
    """The metadata of a study's table, or None when the file is not one (a run's result)."""
    path = Path(path)
    try:
        if path.suffix.lower() == ".parquet":
            import pyarrow.parquet as pq

            from ..results.formats import META_KEY
            kv = pq.read_schema(path).metadata or {}
            raw = kv.get(META_KEY.encode())
            meta = json.loads(raw) if raw else None
        elif path.suffix.lower() == ".csv":
            from ..results.formats import sidecar
            side = sidecar(path)
            meta = json.loads(side.read_text(encoding="utf-8")).get("meta") if side.is_file() else None
        else:
            return None
    except (OSError, ValueError, AttributeError):
        return None
    except Exception:  # noqa: BLE001 - a damaged file: not a study's (read_result says why)
        return None
    return meta if isinstance(meta, dict) and meta.get("kind") == "study" else None


def sweep(models: str | Sequence[str], *, grid=None, sample=None, samples: int | None = None,
          method: str = "sobol", seed: int = 0, metrics=None, sets=None,
          stop: float | None = None, step: float | None = None, interval: float | None = None,
          backend: str = "auto", output: str | Path | None = None,
          series: str | Path | None = None, jobs: int | None = None, dask: str | None = None,
          progress: bool = False, include_dirs: Sequence[str] = ()):
    """Run a sweep and return its table (a pandas DataFrame), as ``elevesc sweep`` does.

    ``models``: paths of ``.cir`` or ``.net`` files.  ``grid``: ``{name: values}`` (a list of
    numbers in the parameter's unit, or a string ``"1200,1400"``, ``"60:120:4"``,
    ``"1:100:3:log"``); ``sample``: ``{name: (lo, hi)}`` or ``"LO:HI"`` with ``samples`` points
    by ``method`` (sobol, lhs, random) from ``seed``; ``metrics``: ``{name: "final(vx)"}`` or
    ``["t5=time_to(vx, 5)"]`` (each model's ``.metric`` lines are added); ``sets``: fixed
    values ``{name: value}``; ``stop``, ``step``, ``interval`` [s] and ``backend``: as for
    ``elevesc run``.  ``output``: the table's file (``.parquet`` or ``.csv``) and its journal,
    which makes the sweep resumable; ``series``: a folder for each run's full result
    (``<run_id>.parquet``); ``jobs``: worker processes (default: every core; 1 runs in this
    process); ``dask``: ``"local"`` or a scheduler's address.  Failed runs are rows (their
    ``status``); ``df.attrs["failed"]`` counts them.

    With ``jobs`` > 1 the workers are spawned processes, which import the calling script: as for
    any multiprocessing code, a script calls this under ``if __name__ == "__main__":``.
    """
    if isinstance(models, (str, Path)):
        models = [str(models)]
    p = plan(list(models), grid=grid, sample=sample, samples=samples, method=method, seed=seed,
             metrics=metrics, sets=sets, stop=stop, step=step, interval=interval,
             backend=backend, include_dirs=include_dirs)
    return execute(p, output=output, series=series, jobs=jobs, dask=dask, progress=progress)
