"""Benchmarks of eleves-cir: compile, code generation + JIT, stepping; references; scaling.

    python benchmarks/run.py            # default run (about 4-6 minutes on 2 CPUs)
    python benchmarks/run.py --quick    # shorter horizons, N <= 64, no new-net process (about 2 minutes)
    python benchmarks/run.py --full     # the hysteresis paper run over its whole 35 s (7 M steps)

Everything is measured in this one run and printed as tables (docs/benchmarks.md explains them):

1. Cases (netlists of the repository). Each case runs in three fresh subprocesses: cold (a new,
   empty code cache ``ELEVES_CACHE`` and numba cache ``NUMBA_CACHE_DIR``: numba compiles the
   package's stepping kernel and the net's generated module), warm (the same caches, now filled:
   numba loads the machine code from disk) and new net (the filled numba cache but a new code
   cache: the kernel is loaded, the net's module is compiled, as for a first run of a new or
   edited net). Per process: compile (.cir -> net), code generation + JIT (``build_system`` and a
   10-step run), then, in the warm process, the stepping of the whole horizon
   (``result.meta['wall_time_s']``). "total" = compile + codegen+JIT + the stepping (with the
   result's assembly), everything from the .cir to the result but the imports (shown in a note).
2. References: scipy ``solve_ivp`` (LSODA, rtol 1e-6, atol 1e-6) on hand-written numba RHS
   (benchmarks/handcoded.py), ngspice (batch mode, trapezoidal, 10 ns maximum step) on the
   RLC circuit when ``ngspice`` is on PATH, and NREL's fastsim on UDDS, for a car of the same
   road load (benchmarks/fastsim_ref.py), when ``fastsim`` is importable.
3. Scaling: two generated families (benchmarks/generate.py), N = 1 .. 256: compile time,
   codegen + JIT time, time per step, and the log-log least-squares exponents; then the
   compile time of a 10,000-component netlist.
4. The targets of issue 6 next to the measured values (reported, never asserted).
4b. The analyses (issue 18): the operating point of the 10,000-component chain and a 1,000-
   frequency small-signal sweep of its impedance, with ngspice's .ac of the same chain, and the
   targets of issue 18 (reported, never asserted).
5. Run-time parameters (issue 15): in one process, a build of the paper EV for a new mass (with
   and without LLVM's code generation), a rebind of the kept build to a new mass, 2 s of its
   stepping, and a sweep of masses with a build each against one build reused.
6. Start-up: the whole-process wall time (the fastest of 5, after a warm-up that fills the caches)
   of ``elevesc --help``, ``lib``, ``check`` and ``run`` on rc_step, rlc_series and the paper EV
   (its time but the stepping beside it), against ``ngspice -b`` on equivalent decks when ngspice
   is on PATH; and the targets of issue 13 (reported, never asserted).
6. Sweeps: the paper EV (35 s; 7 s with --quick), 64 values of Iref: one warm run after the
   other in one process, then ``elevesc sweep``'s engine with 2 worker processes and with a
   Dask LocalCluster of 2 workers; the speed-up, the per-run overhead, and the targets of
   issue 16 (reported, never asserted).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import platform
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
if str(HERE) not in sys.path:
    sys.path.insert(0, str(HERE))


# ---------------------------------------------------------------------------------------------
# the cases


@dataclass
class Case:
    name: str
    path: str                       # relative to the repository
    step: float | None = None       # None: the netlist's .tran
    stop: float | None = None
    horizon: float | None = None    # the horizon the figures are reported for (extrapolated)
    note: str = ""
    outputs: tuple[str, ...] = ()   # final values compared with the reference
    options: dict | None = None     # RunOptions beyond the netlist's (locate_events=0)


def cases(args) -> list[Case]:
    # the hysteresis EV at its step of 125 us (located switching instants) takes its whole 35 s;
    # at the 5 us of the grid it fired on before (issue 17), 1 s extrapolated unless --full
    hyst_stop = 2.0 if args.quick else 35.0
    grid_stop = 35.0 if args.full else (0.2 if args.quick else 1.0)
    out = [
        Case("rlc_series", "netlists/examples/rlc_series.cir", step=1e-8, stop=1e-2,
             note="1 M steps of 10 ns over the example's 10 ms", outputs=("il", "vc")),
        Case("dc_motor", "netlists/examples/dc_motor.cir", outputs=("ia", "w")),
        Case("buck_switched", "netlists/examples/buck_switched.cir"),
        Case("paper_avg", "netlists/ev4wd_paper.cir", stop=7.0 if args.quick else None,
             horizon=35.0 if args.quick else None, note="35 s at 1e-4", outputs=("vx", "vy", "r", "w1")),
        Case("paper_hysteresis", "netlists/ev4wd_paper_hysteresis.cir", stop=hyst_stop,
             horizon=35.0, note="35 s at 125 us = 280 k steps, switching instants located"),
        Case("paper_hysteresis_grid", "netlists/ev4wd_paper_hysteresis.cir", step=5e-6,
             stop=grid_stop, horizon=35.0, options={"locate_events": 0},
             note="35 s at 5e-6 = 7 M steps, firing on the step grid (before issue 17)"),
    ]
    udds = ROOT / "netlists" / "ev_udds.cir"
    if udds.exists():
        out.append(Case("ev_udds", "netlists/ev_udds.cir", stop=100.0 if args.quick else None,
                        horizon=1369.0 if args.quick else None,
                        note="UDDS cycle, 1369 s, pmsm_dq at 1 ms steps"))
    else:
        print("skip: netlists/ev_udds.cir does not exist (no UDDS case)")
    return out


# ---------------------------------------------------------------------------------------------
# the worker: one case in one process (its code cache given by ELEVES_CACHE)


def worker(spec: dict) -> dict:
    t0 = time.perf_counter()
    from eleves_cir.compiler.passes import compile_file
    from eleves_cir.stepping.solver import build_system, run_options, simulate
    out: dict = {"import_s": time.perf_counter() - t0}

    t = time.perf_counter()
    net = compile_file(ROOT / spec["path"]).net
    out["compile_s"] = time.perf_counter() - t

    t = time.perf_counter()
    system = build_system(net, backend="numba")
    out["codegen_s"] = time.perf_counter() - t
    extra = spec.get("options") or {}
    full = run_options(net, step=spec["step"], stop=spec["stop"], backend="numba", **extra)
    tiny = run_options(net, step=full.step, stop=full.start + 10 * full.step, backend="numba",
                       **extra)
    t = time.perf_counter()
    simulate(net, options=tiny, system=system)
    out["jit_s"] = time.perf_counter() - t
    out["codegen_jit_s"] = out["codegen_s"] + out["jit_s"]
    out["places_solved"] = system.n
    out["places"] = len(system.layout.all_names)
    out["step"] = full.step
    out["path"] = _path(system)

    if spec.get("run", True):
        # the same run REPEATS times: the least disturbed one is reported (min), the spread beside
        # it; the steps are the same to the bit each time (the kernel does not depend on timing)
        runs = []
        for _ in range(spec.get("repeat", 1)):
            c, t = time.process_time(), time.perf_counter()
            res = simulate(net, options=full, system=system)
            runs.append((time.perf_counter() - t, time.process_time() - c, res.meta["wall_time_s"]))
        best = min(runs)
        out["run_s"], out["run_cpu_s"] = best[0], best[1]
        m = res.meta
        out["stepping_s"] = best[2]
        out["stepping_runs_s"] = [r[2] for r in runs]
        out["generated_lu_from_step"] = m.get("generated_lu_from_step")
        for k in ("steps", "newton_iterations", "factorisations", "firings", "markings"):
            out[k] = m[k]
        if spec.get("summary"):
            from eleves_cir.results.summary import summarize
            out["wh_per_km"] = summarize(res).get("Wh_per_km")
        out["final"] = {nm: float(res[nm][-1]) for nm in res.names if nm != "time"}
        out["peak"] = {nm: float(abs(res[nm]).max()) for nm in res.names if nm != "time"}
        out["total_s"] = out["compile_s"] + out["codegen_jit_s"] + out["run_s"]
    return out


def _path(system) -> str:
    """Which stepping loop simulate() takes: the compiled kernel, or the Python reference loop
    (above solver.KERNEL_LIMIT places the numba backend falls back to it, with sparse LU)."""
    from eleves_cir.stepping import solver
    limit = getattr(solver, "KERNEL_LIMIT", None)
    if system.functions.kernel is not None and system.n > 0 and (limit is None or system.n <= limit):
        return "kernel"
    return "python"


def run_worker(spec: dict, cache: str, numba_cache: str | None = None, timeout: float = 3600) -> dict:
    """Run a worker in a fresh process with the given code cache (ELEVES_CACHE) and numba cache
    (NUMBA_CACHE_DIR: where numba keeps the machine code of the package's own kernel)."""
    env = dict(os.environ, ELEVES_CACHE=cache, NUMBA_CACHE_DIR=numba_cache or os.path.join(cache, "numba"))
    if numba_cache == "":  # numba's own choice: the kernel's cache beside kernel.py, as a user has it
        env.pop("NUMBA_CACHE_DIR")
    cmd = [sys.executable, str(Path(__file__).resolve()), "--worker", json.dumps(spec)]
    p = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=timeout, cwd=ROOT)
    if p.returncode != 0:
        lines = [ln for ln in p.stderr.strip().splitlines() if ln.strip()]
        raise RuntimeError(lines[-1] if lines else f"exit status {p.returncode}")
    out = json.loads(p.stdout.strip().splitlines()[-1])
    if "error" in out:
        raise RuntimeError(out["error"])
    return out


# ---------------------------------------------------------------------------------------------
# formatting


def fmt_s(v: float | None) -> str:
    if v is None or (isinstance(v, float) and math.isnan(v)):
        return "-"
    if v >= 100:
        return f"{v:.0f}"
    if v >= 10:
        return f"{v:.1f}"
    if v >= 0.1:
        return f"{v:.2f}"
    return f"{v:.3f}"


def fmt_us(v: float) -> str:
    return f"{v:.3g}"


def table(head: list[str], rows: list[list[str]]) -> str:
    """A Markdown table, columns padded so that it also reads as plain text."""
    w = [max(len(h), *(len(r[k]) for r in rows)) if rows else len(h) for k, h in enumerate(head)]
    line = lambda cells: "| " + " | ".join(c.ljust(w[k]) for k, c in enumerate(cells)) + " |"  # noqa: E731
    sep = "|" + "|".join("-" * (x + 2) for x in w) + "|"
    return "\n".join([line(head), sep] + [line(r) for r in rows])


def fit_exponent(ns: list[float], ys: list[float]) -> float:
    """Least-squares slope of log(y) against log(N)."""
    pts = [(math.log(n), math.log(y)) for n, y in zip(ns, ys) if n > 0 and y > 0]
    if len(pts) < 2:
        return float("nan")
    mx = sum(p[0] for p in pts) / len(pts)
    my = sum(p[1] for p in pts) / len(pts)
    sxx = sum((p[0] - mx) ** 2 for p in pts)
    return sum((p[0] - mx) * (p[1] - my) for p in pts) / sxx


# ---------------------------------------------------------------------------------------------
# 1. the cases


@dataclass
class CaseResult:
    case: Case
    cold: dict
    warm: dict
    scale: float = 1.0              # horizon / simulated time (extrapolation factor)
    new: dict = field(default_factory=dict)
    error: str | None = None


# the warm process steps each case this many times and reports the fastest (a shared VM: the
# same steps have taken up to 1.7 times longer from one run to the next)
REPEATS = 3


def bench_cases(args, sel: list[Case]) -> list[CaseResult]:
    """Per case three processes: cold (empty caches), new net (the package's kernel cached, the
    net's generated module not: a user's first run of a new net), warm (everything cached)."""
    results = []
    for c in sel:
        print(f"  {c.name} ...", end="", flush=True)
        spec = {"path": c.path, "step": c.step, "stop": c.stop, "summary": c.name == "ev_udds",
                "repeat": REPEATS, "options": c.options}
        tmp = tempfile.mkdtemp(prefix="eleves-bench-")
        cache, numba_cache = os.path.join(tmp, "a"), os.path.join(tmp, "numba")
        try:
            cold = run_worker(dict(spec, run=False), cache, numba_cache)
            warm = run_worker(spec, cache, numba_cache)
            new = ({} if args.quick else
                   run_worker(dict(spec, run=False), os.path.join(tmp, "b"), numba_cache))
        except (RuntimeError, subprocess.TimeoutExpired) as exc:
            print(f" failed: {exc}", flush=True)
            results.append(CaseResult(c, {}, {}, error=str(exc)))
            continue
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
        sim_time = warm["steps"] * warm["step"]
        scale = (c.horizon / sim_time) if c.horizon else 1.0
        # the cold process stops after the JIT (the stepping does not depend on the caches):
        # its total takes the warm process's stepping
        cold["run_s"] = warm["run_s"]
        cold["total_s"] = cold["compile_s"] + cold["codegen_jit_s"] + warm["run_s"]
        results.append(CaseResult(c, cold, warm, scale, new=new))
        spread = "/".join(f"{v:.2f}" for v in warm["stepping_runs_s"])
        print(f" stepping {warm['stepping_s']:.2f} s (runs {spread}); "
              f"codegen+JIT cold {cold['codegen_jit_s']:.1f} s, "
              f"new net {new.get('codegen_jit_s', float('nan')):.1f} s, warm {warm['codegen_jit_s']:.2f} s",
              flush=True)
    return results


def print_cases(res: list[CaseResult], quick: bool) -> str:
    head = ["case", "steps", "compile s", "codegen+JIT s: cold / new net / warm", "stepping s",
            "µs/step", "total cold s", "total new net s", "total warm s"]
    rows = []
    notes = []
    for r in res:
        c, w, k = r.case, r.warm, r.scale
        if r.error:
            rows.append([c.name + " (failed)", "-", "-", r.error[:150]] + ["-"] * (len(head) - 4))
            continue
        label = c.name
        if k != 1.0:
            label += " (extrap.)"
            notes.append(f"{c.name}: {c.note}; measured over {w['steps']:,} steps, stepping and totals "
                         f"extrapolated x{k:.4g} (stepping scaled linearly, compile and JIT as measured)")
        stepping = w["run_s"] * k

        def total(d):
            return d["compile_s"] + d["codegen_jit_s"] + stepping if d else None

        rows.append([
            label,
            f"{round(w['steps'] * k):,}",
            fmt_s(w["compile_s"]),
            " / ".join(fmt_s(d.get("codegen_jit_s")) for d in (r.cold, r.new, w)),
            fmt_s(w["stepping_s"] * k),
            fmt_us(w["stepping_s"] / w["steps"] * 1e6),
            fmt_s(r.cold["compile_s"] + r.cold["codegen_jit_s"] + r.cold["run_s"] * k),
            fmt_s(total(r.new)),
            fmt_s(total(w)),
        ])
    out = [table(head, rows), ""]
    head2 = ["case", "places solved / all", "stepping", "Newton it./step", "factorisations", "firings",
             "markings", "cpu/wall stepping", "compile cold s"]
    rows2 = []
    for r in res:
        if r.error:
            continue
        w = r.warm
        rows2.append([r.case.name, f"{w['places_solved']} / {w['places']}", w.get("path", "?"),
                      f"{w['newton_iterations'] / max(w['steps'], 1):.2f}", f"{w['factorisations']:,}",
                      f"{w['firings']:,}", "-" if w["markings"] is None else f"{w['markings']:,}",
                      f"{w['run_cpu_s'] / w['run_s']:.2f}",
                      fmt_s(r.cold["compile_s"])])
    out += [table(head2, rows2), ""]
    notes.append("cold: empty code cache and numba cache; new net: the package's kernel in numba's "
                 "cache, the net's generated module not (a first run of a new or modified net); "
                 "warm: both cached. total = compile + codegen+JIT + stepping (with result assembly)")
    imp = [r.warm["import_s"] for r in res if not r.error]
    if imp:
        notes.append(f"Python + numba + eleves_cir import, per process, not in the totals: "
                     f"{min(imp):.2f}-{max(imp):.2f} s")
    notes.append(f"stepping: the fastest of {REPEATS} runs in the warm process (the same steps each "
                 "time; the references are timed the same way)")
    notes.append("the cold and new-net processes stop after the JIT; their totals add the warm "
                 "process's stepping (the same work)" + ("; --quick: no new-net process" if quick else ""))
    out += ["- " + n for n in notes]
    return "\n".join(out)


# ---------------------------------------------------------------------------------------------
# 2. references


NGSPICE_DECK = """* rlc_series.cir for ngspice: 10 V step into R = 10 ohm, L = 1 mH, C = 10 uF, zero state
V1 in 0 DC 10
R1 in a 10
L1 a b 1m IC=0
C1 b 0 10u IC=0
.options method=trap interp acct
.tran 10u 10m 0 10n UIC
.print tran v(b) i(L1)
.end
"""


def run_ngspice() -> dict | None:
    exe = shutil.which("ngspice")
    if exe is None:
        return None
    d = tempfile.mkdtemp(prefix="eleves-ngspice-")
    try:
        deck = Path(d) / "rlc.cir"
        deck.write_text(NGSPICE_DECK)
        before = os.times()
        t = time.perf_counter()
        p = subprocess.run([exe, "-b", str(deck)], capture_output=True, text=True, timeout=600, cwd=d)
        wall = time.perf_counter() - t
        after = os.times()
    finally:
        shutil.rmtree(d, ignore_errors=True)
    cpu = (after.children_user - before.children_user) + (after.children_system - before.children_system)
    info = {"wall_s": wall, "cpu_s": cpu, "returncode": p.returncode}
    last = None
    for ln in p.stdout.splitlines():
        s = ln.strip()
        if s.startswith("Transient analysis time"):
            info["analysis_s"] = float(s.split("=")[1])
        elif s.startswith("Transient timepoints"):
            info["timepoints"] = int(s.split("=")[1])
        elif s[:1].isdigit():
            parts = s.split()
            if len(parts) == 4:
                last = parts
    if last is not None:
        info["final"] = {"vc": float(last[2]), "il": float(last[3])}
    version = subprocess.run([exe, "--version"], capture_output=True, text=True).stdout
    info["version"] = next((ln.strip("* ").split()[0] for ln in version.splitlines() if "ngspice" in ln),
                           "ngspice")
    return info


def bench_refs(args, res: list[CaseResult]) -> tuple[str, dict]:
    import handcoded
    by = {r.case.name: r for r in res if not r.error}
    rows = []
    data: dict = {}
    for name, fn in handcoded.RUNS.items():
        if name not in by:
            continue
        r = by[name]
        stop = r.warm["steps"] * r.warm["step"]
        print(f"  scipy {name} ...", end="", flush=True)
        # the fastest of REPEATS runs, as for our own stepping
        wall, cpu, final, nfev = min((fn(stop) for _ in range(REPEATS)), key=lambda v: v[0])
        print(f" {wall:.2f} s", flush=True)
        ours = r.warm["stepping_s"]
        dev = _deviation(r.warm, final)
        data[f"scipy_{name}"] = {"wall_s": wall, "cpu_s": cpu, "nfev": nfev, "final": final}
        rows.append([name, f"{stop:g}", "scipy solve_ivp LSODA rtol=atol=1e-6, numba RHS", fmt_s(wall),
                     f"{nfev:,} RHS calls", fmt_s(ours), f"{wall / ours:.3g}",
                     fmt_s(r.warm["total_s"]), f"{wall / r.warm['total_s']:.3g}", dev])
    ng = run_ngspice()
    if ng is not None:
        for _ in range(REPEATS - 1):
            again = run_ngspice()
            if again is not None and (again.get("analysis_s", again["wall_s"])
                                      < ng.get("analysis_s", ng["wall_s"])):
                ng = again
    if ng is None:
        print("skip: ngspice is not on PATH (apt-get install -y ngspice); no ngspice comparison")
    elif "rlc_series" in by:
        r = by["rlc_series"]
        t_ng = ng.get("analysis_s", ng["wall_s"])
        ours = r.warm["stepping_s"]
        data["ngspice_rlc"] = ng
        dev = _deviation(r.warm, ng.get("final", {}))
        rows.append(["rlc_series", "0.01", f"{ng['version']} -b, trap, tmax 10 ns (cpu {ng['cpu_s']:.2f} s)",
                     fmt_s(t_ng), f"{ng.get('timepoints', 0):,} time points", fmt_s(ours),
                     f"{t_ng / ours:.3g}", fmt_s(r.warm["total_s"]),
                     f"{ng['wall_s'] / r.warm['total_s']:.3g}", dev])
    fs = _fastsim_row(by.get("ev_udds"))
    if fs is not None:
        row, data["fastsim_udds"] = fs
        rows.append(row)
    head = ["case", "horizon s", "reference", "ref s", "ref work", "ours stepping s", "ref/ours stepping",
            "ours warm total s", "ref/ours total", "final values: max |diff| / peak"]
    return table(head, rows), data


def _fastsim_row(r) -> tuple[list[str], dict] | None:
    """NREL's fastsim on a car of the same road load over UDDS (benchmarks/fastsim_ref.py), when
    fastsim is installed and the UDDS case ran its whole cycle."""
    if r is None:
        return None
    import fastsim_ref
    print("  fastsim ev_udds ...", end="", flush=True)
    fs = fastsim_ref.run_fastsim()
    if fs is None:
        print(" not installed")
        print("skip: fastsim is not installed (pip install fastsim==3.1.0, docs/fastsim.md); "
              "no fastsim comparison")
        return None
    print(f" {fs['wall_time_s']:.3f} s", flush=True)
    ours = r.warm["stepping_s"] * r.scale
    total = r.warm["compile_s"] + r.warm["codegen_jit_s"] + r.warm["run_s"] * r.scale
    whkm = r.warm.get("wh_per_km")
    dev = (f"Wh/km: ours {whkm:.2f}, fastsim {fs['wh_per_km']:.2f}" if whkm is not None and r.scale == 1.0
           else f"Wh/km: fastsim {fs['wh_per_km']:.2f} (ours: full cycle only)")
    row = ["ev_udds", f"{fs['distance_km']:.3f} km", f"fastsim {fs['version']} (quasi-static, 1 s steps)",
           fmt_s(fs["wall_time_s"]), "1,370 time steps", fmt_s(ours), f"{fs['wall_time_s'] / ours:.3g}",
           fmt_s(total), f"{fs['wall_time_s'] / total:.3g}", dev]
    return row, fs


def _deviation(ours: dict, ref: dict) -> str:
    """The largest difference of the final values, relative to the peak of each column (ours)."""
    fin, peak = ours.get("final", {}), ours.get("peak", {})
    common = [k for k in ref if k in fin]
    if not common:
        return "-"

    def rel(k):
        return abs(fin[k] - ref[k]) / max(peak.get(k, 0.0), abs(ref[k]), 1e-12)

    worst = max(common, key=rel)
    return f"{rel(worst):.1e} ({worst})"


# ---------------------------------------------------------------------------------------------
# 3. scaling


def scaling_worker(spec: dict) -> dict:
    """One generated net (written to spec['path']): compile, codegen + JIT, two run lengths."""
    from eleves_cir.compiler.passes import compile_file
    from eleves_cir.stepping.solver import build_system, run_options, simulate
    out: dict = {}
    t = time.perf_counter()
    compile_file(spec["warmup"])  # the grammar and the library files, loaded once per process
    out["compile_first_s"] = time.perf_counter() - t
    t = time.perf_counter()
    net = compile_file(spec["path"]).net
    out["compile_s"] = time.perf_counter() - t
    t = time.perf_counter()
    system = build_system(net, backend="numba")
    h = float(net.analysis_dict["step"])
    simulate(net, options=run_options(net, stop=10 * h, backend="numba"), system=system)
    out["codegen_jit_s"] = time.perf_counter() - t
    out["places_solved"] = system.n
    out["places"] = len(system.layout.all_names)
    out["path"] = _path(system)
    walls = []
    for ns in spec["steps"]:
        r = simulate(net, options=run_options(net, stop=ns * h, interval=None, backend="numba"),
                     system=system)
        walls.append(r.meta["wall_time_s"])
        out["factorisations"] = r.meta["factorisations"]
        out["newton_per_step"] = r.meta["newton_iterations"] / r.meta["steps"]
    n1, n2 = spec["steps"]
    out["us_per_step"] = walls[1] / n2 * 1e6
    out["marginal_us_per_step"] = max(walls[1] - walls[0], 1e-12) / (n2 - n1) * 1e6
    out["setup_s"] = max(walls[1] - out["marginal_us_per_step"] * 1e-6 * n2, 0.0)
    out["steps"] = [n1, n2]
    return out


def bench_scaling(args) -> tuple[str, dict]:
    import generate
    ns = [1, 4, 16, 64] if args.quick else [1, 4, 16, 64, 256]

    def steps_for(n: int) -> list[int]:  # about the same work per run, at least a few thousand steps
        hi = min(max(int((2.5e5 if args.quick else 1e6) / n), 1000), 40000 if args.quick else 100000)
        return [hi // 4, hi]

    tmp = tempfile.mkdtemp(prefix="eleves-scaling-")
    cache = os.path.join(tmp, "cache")
    blocks = []
    data: dict = {}
    try:
        # compile the package's kernel once into this run's caches, so that the codegen+JIT column
        # is what a new net costs (its generated module), the same for every N
        prime = os.path.join(tmp, "prime.cir")
        Path(prime).write_text(generate.motor_bus(2))
        run_worker({"scaling": True, "path": prime, "warmup": prime, "steps": [10, 20]}, cache)
        for fam, gen in generate.FAMILIES.items():
            rows, per = [], []
            for n in ns:
                text = gen(n)
                path = os.path.join(tmp, f"{fam}_{n}.cir")
                Path(path).write_text(text)
                warmup = os.path.join(tmp, f"{fam}_warmup.cir")
                Path(warmup).write_text(gen(1))
                print(f"  {fam} N={n} ...", end="", flush=True)
                try:
                    r = run_worker({"scaling": True, "path": path, "warmup": warmup, "steps": steps_for(n)},
                                   cache)
                except (RuntimeError, subprocess.TimeoutExpired) as exc:
                    print(f" failed: {exc}", flush=True)
                    rows.append([str(n), f"failed: {str(exc)[:80]}"] + ["-"] * 11)
                    continue
                r["components"] = generate.components(text)
                per.append((n, r))
                ncap = 4  # the kernel's factorisation slots for a net without modes
                dense_mb = (ncap * (r["places_solved"] ** 2 + 1) * 16 + r["places_solved"] ** 2 * 8) / 1e6
                rows.append([str(n), f"{r['components']:,}", f"{r['places_solved']:,} / {r['places']:,}",
                             r["path"], f"{r['steps'][1]:,}",
                             fmt_s(r["compile_s"]), fmt_s(r["codegen_jit_s"]), fmt_us(r["us_per_step"]),
                             fmt_us(r["marginal_us_per_step"]), fmt_s(r["setup_s"]),
                             f"{r['newton_per_step']:.2f}", str(r["factorisations"]), f"{dense_mb:,.1f}"])
                print(f" {r['us_per_step']:.3g} us/step", flush=True)
            xs = [n for n, _ in per]
            e_step = fit_exponent(xs, [r["us_per_step"] for _, r in per])
            e_marg = fit_exponent(xs, [r["marginal_us_per_step"] for _, r in per])
            e_comp = fit_exponent(xs, [r["compile_s"] for _, r in per])
            tail = [(n, r) for n, r in per if n >= 16]
            e_step_t = fit_exponent([n for n, _ in tail], [r["us_per_step"] for _, r in tail])
            e_comp_t = fit_exponent([n for n, _ in tail], [r["compile_s"] for _, r in tail])
            e_jit = fit_exponent(xs, [r["codegen_jit_s"] for _, r in per])
            fst = [r["compile_first_s"] for _, r in per] or [float("nan")]
            data[fam] = {"runs": {str(n): r for n, r in per}, "exp_step": e_step, "exp_marginal": e_marg,
                         "exp_compile": e_comp, "exp_step_tail": e_step_t, "exp_compile_tail": e_comp_t,
                         "exp_jit": e_jit}
            head = ["N", "components", "places solved / all", "stepping", "steps", "compile s*",
                    "codegen+JIT new net s",
                    "µs/step", "marginal µs/step", "setup s", "Newton it./step", "factorisations",
                    "kernel dense MB"]
            title = {"chain": "battery chain (N cells, 5 components each)",
                     "bus": "motor bus (N DC drives with fan loads on one bus)"}[fam]
            blocks.append(f"{title}\n\n" + table(head, rows)
                          + f"\n\n- exponent of µs/step vs N: {e_step:.2f} over all N, {e_step_t:.2f} "
                          f"for N >= 16 (marginal µs/step: {e_marg:.2f})"
                          + f"\n- exponent of compile time vs N: {e_comp:.2f} over all N, {e_comp_t:.2f} "
                          f"for N >= 16; codegen+JIT: {e_jit:.2f}"
                          + "\n- stepping: 'kernel' is the compiled numba loop; 'python' the reference loop "
                          "(sparse LU), which simulate() takes above solver.KERNEL_LIMIT places"
                          + "\n- *compile s: after a warm-up compile in the same process; the first compile "
                          f"of a process (grammar, library) took {min(fst):.2f}-{max(fst):.2f} s")
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return "\n\n".join(blocks), data


def bench_big(args) -> tuple[str, dict]:
    """Compile time against size, up to a 10,000-component netlist (battery chain of 2000 cells),
    in one process after a warm-up compile (the grammar and the library loaded once), the fastest
    of REPEATS compiles of each; in the
    default run also build the numeric system of the largest (numpy backend) to show where the
    size goes."""
    import generate
    sizes = [2000] if args.quick else [250, 500, 1000, 2000]
    tmp = tempfile.mkdtemp(prefix="eleves-big-")
    try:
        paths = []
        for n in [1] + sizes:
            text = generate.battery_chain(n)
            path = os.path.join(tmp, f"chain_{n}.cir")
            Path(path).write_text(text)
            paths.append((n, generate.components(text), path))
        spec = {"big": True, "paths": paths, "build": not args.quick}
        print(f"  compile {', '.join(f'{c:,}' for _, c, _ in paths[1:])} components ...", end="", flush=True)
        r = run_worker(spec, os.path.join(tmp, "cache"), timeout=1800)
        print(" " + ", ".join(f"{x['compile_s']:.1f} s" for x in r["compiles"]), flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    rows = [[f"{x['cells']:,}", f"{x['components']:,}", f"{x['places']:,}", f"{x['transitions']:,}",
             fmt_s(x["compile_s"]), f"{x['compile_s'] / x['components'] * 1e3:.2f}"] for x in r["compiles"]]
    big = r["compiles"][-1]
    r["compile_s"] = big["compile_s"]
    r["components"] = big["components"]
    lines = [table(["cells", "components", "places", "relations", "compile s", "ms/component"], rows), ""]
    if len(sizes) > 1:
        e = fit_exponent([x["components"] for x in r["compiles"][1:]],
                         [x["compile_s"] for x in r["compiles"][1:]])
        r["exp_compile"] = e
        lines.append(f"- exponent of compile time vs components ({sizes[0] * 5:,} to {sizes[-1] * 5:,}): "
                     f"{e:.2f}")
    if "build_s" in r:
        nsol = r["places_solved"]
        lines.append(f"- build_system of the largest (numpy backend: reduction, dense G and D, code "
                     f"generation): {r['build_s']:.1f} s, {nsol:,} places solved, peak memory "
                     f"{r['maxrss_mb']:,.0f} MB")
        kernel_gb = (4 * (nsol ** 2 + 1) * 16 + nsol ** 2 * 8) / 1e9
        lines.append(f"- beyond the kernel (its dense slots would take {kernel_gb:.1f} GB at n = {nsol:,}): "
                     f"{r['big_steps']:,} steps in the {r['big_path']} path, "
                     f"{r['big_stepping_s'] / max(r['big_steps'], 1) * 1e3:.2f} ms/step "
                     "(sparse matrices and LU; the run includes the first factorisation)")
    return "\n".join(lines), r


def big_worker(spec: dict) -> dict:
    import resource

    from eleves_cir.compiler.passes import compile_file
    from eleves_cir.stepping.solver import build_system
    out: dict = {"compiles": []}
    net = None
    from eleves_cir.language import parser
    for k, (cells, comps, path) in enumerate(spec["paths"]):
        if k == 0:
            t = time.perf_counter()
            net = compile_file(path).net
            out["warmup_compile_s"] = time.perf_counter() - t
            continue
        # the fastest of REPEATS compiles, each parsing the netlist afresh (the parser keeps
        # the statements of texts it has read: the library's, and here the netlist's)
        dt = math.inf
        text = Path(path).read_text()
        for _ in range(REPEATS):
            for key in [key for key in parser._PARSED if key[1] == text]:
                del parser._PARSED[key]
            t = time.perf_counter()
            net = compile_file(path).net
            dt = min(dt, time.perf_counter() - t)
        out["compiles"].append({"cells": cells, "components": comps, "compile_s": dt,
                                "places": len(net.places), "transitions": len(net.transitions)})
    if spec.get("build"):
        t = time.perf_counter()
        s = build_system(net, backend="numpy")
        out["build_s"] = time.perf_counter() - t
        out["places_solved"] = s.n
        out["maxrss_mb"] = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
        # beyond the kernel's limit: the reference loop with sparse matrices and LU
        from eleves_cir.stepping.solver import run_options, simulate
        o = run_options(net, backend="numpy")
        res = simulate(net, options=run_options(net, stop=o.start + 200 * o.step, backend="numpy"),
                       system=s)
        out["big_steps"] = res.meta["steps"]
        out["big_stepping_s"] = res.meta["wall_time_s"]
        out["big_path"] = res.meta["stepping"]
    return out


# ---------------------------------------------------------------------------------------------
# 4b. run-time parameters: one build of the paper EV for many values of its mass (issue 15)

REBIND_VALUES = [1200.0 + 25.0 * k for k in range(16)]  # kg: the sweep's masses (Mv)


def bench_rebind(args) -> tuple[str, dict]:
    """In one process (the stepping kernel compiled in a warm-up): a build of the paper EV for a
    new mass, with LLVM's code generation (no machine code kept) and with the machine code of
    an earlier build (the IR no longer depends on the values); a rebind of the kept build to a
    new mass; the stepping of 2 s; and a sweep of masses run with and without the reuse."""
    tmp = tempfile.mkdtemp(prefix="eleves-rebind-")
    try:
        spec = {"rebind": True, "sweep": 4 if args.quick else len(REBIND_VALUES)}
        print("  paper EV: build, rebind, sweep ...", end="", flush=True)
        r = run_worker(spec, os.path.join(tmp, "cache"), os.path.join(tmp, "numba"), timeout=1800)
        print(f" build {r['build_compile_s']:.2f} s, rebind {r['rebind_s'] * 1e3:.1f} ms", flush=True)
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    rows = [
        ["build the paper EV (reduction, code generation, LLVM)", f"{r['build_compile_s']:.3f}", ""],
        ["build the paper EV, its machine code made before", f"{r['build_cached_s']:.3f}", ""],
        ["rebind a parameter of the paper EV (Mv)", f"{r['rebind_s']:.4f}",
         f"{r['build_compile_s'] / r['rebind_s']:.0f}x faster than a build"],
        ["step 2 s of the paper EV", f"{r['step_2s_s']:.3f}", ""],
        [f"sweep of {r['sweep']} masses x 2 s, a build with LLVM each (as before)",
         f"{r['sweep_compile_s']:.2f}", ""],
        [f"sweep of {r['sweep']} masses x 2 s, a build each", f"{r['sweep_build_s']:.2f}",
         "the machine code of the first"],
        [f"sweep of {r['sweep']} masses x 2 s, one build reused", f"{r['sweep_reuse_s']:.2f}",
         f"{r['sweep_compiled']} modules compiled after the first run"],
    ]
    lines = [table(["what", "time [s]", ""], rows), "",
             f"- the fastest of {r['repeats']} for the builds and rebinds; the build's "
             f"{r['runtime_numbers']} run-time numbers, {r['decisions']} decisions checked per rebind"]
    return "\n".join(lines), r


def rebind_worker(spec: dict) -> dict:
    from eleves_cir.codegen import llvm
    from eleves_cir.compiler.passes import compile_file
    from eleves_cir.stepping import build as B
    from eleves_cir.stepping.solver import build_system, run_options, simulate
    net = compile_file(ROOT / "netlists" / "ev4wd_paper.cir").net
    B.system_for(net, None, "numba")  # warm-up: the kernel, the parser, a first build
    out: dict = {"repeats": REPEATS}
    values = iter(v + 0.5 for v in range(1000, 2000))

    def best(f) -> float:
        dt = math.inf
        for _ in range(REPEATS):
            t = time.perf_counter()
            f()
            dt = min(dt, time.perf_counter() - t)
        return dt

    def compiled_build():
        llvm._objects.clear()
        disk = llvm._disk_dir
        llvm._disk_dir = lambda: None  # no machine code from disk either
        try:
            B.build(net, {"Mv": next(values)}, "numba")
        finally:
            llvm._disk_dir = disk
    out["build_compile_s"] = best(compiled_build)
    out["build_cached_s"] = best(lambda: B.build(net, {"Mv": next(values)}, "numba"))
    out["rebind_s"] = best(lambda: B.system_for(net, {"Mv": next(values)}, "numba"))
    s = B.system_for(net, {"Mv": 1562.0}, "numba")
    out["runtime_numbers"] = s.diagnostics.build["runtime_numbers"]
    out["decisions"] = s.diagnostics.build["decisions"]
    opts = run_options(net, stop=2.0, backend="numba")
    out["step_2s_s"] = min(simulate(net, options=opts).meta["wall_time_s"] for _ in range(REPEATS))
    sweep = REBIND_VALUES[:spec["sweep"]]
    out["sweep"] = len(sweep)
    disk = llvm._disk_dir
    t = time.perf_counter()
    try:
        llvm._disk_dir = lambda: None
        for mv in sweep:
            llvm._objects.clear()
            simulate(net, {"Mv": mv}, options=opts, system=build_system(net, {"Mv": mv}, "numba"))
    finally:
        llvm._disk_dir = disk
    out["sweep_compile_s"] = time.perf_counter() - t
    t = time.perf_counter()
    for mv in sweep:
        simulate(net, {"Mv": mv}, options=opts, system=build_system(net, {"Mv": mv}, "numba"))
    out["sweep_build_s"] = time.perf_counter() - t
    B.clear()
    simulate(net, {"Mv": sweep[0]}, options=opts)
    compiled = llvm.stats["compiled"]
    t = time.perf_counter()
    for mv in sweep:
        simulate(net, {"Mv": mv}, options=opts)
    out["sweep_reuse_s"] = time.perf_counter() - t
    out["sweep_compiled"] = llvm.stats["compiled"] - compiled
    return out


# ---------------------------------------------------------------------------------------------
# the analyses (issue 18): the operating point and a small-signal sweep of the large net

ANALYSES_CELLS = 2000        # the 10,000-component chain (plus its probe source)
AC_POINTS = 1000             # frequencies of the sweep, 1 mHz to 1 kHz
AC_DECADE = 167              # ngspice's reference: .ac dec 167 1m 1k (1,003 points)


def bench_analyses(args) -> tuple[str, dict]:
    """``op`` of the 10,000-component battery chain (benchmarks/generate.py, with a 0 A current
    source across the load as the small-signal input) and an ``ac`` sweep of 1,000 frequencies
    of its impedance, numpy backend, in one process: compile, build_system, the operating
    point's solve; the small-signal system (the augmented net's build and its operating point)
    and the sweep (one sparse LU a frequency); ngspice's ``.ac`` of the same chain beside it."""
    import generate
    cells = 250 if args.quick else ANALYSES_CELLS
    tmp = tempfile.mkdtemp(prefix="eleves-analyses-")
    try:
        path = os.path.join(tmp, f"chain_{cells}.cir")
        text = generate.battery_chain(cells, probe=True)
        Path(path).write_text(text)
        spec = {"analyses": True, "path": path, "points": AC_POINTS}
        print(f"  op and ac of {generate.components(text):,} components ...", end="", flush=True)
        r = run_worker(spec, os.path.join(tmp, "cache"), timeout=3600)
        r["components"] = generate.components(text)
        print(f" op {r['op_solve_s']:.2f} s, sweep {r['ac_sweep_s']:.1f} s", flush=True)
        exe = shutil.which("ngspice")
        if exe:
            deck = os.path.join(tmp, "chain.sp")
            Path(deck).write_text(generate.battery_chain_spice(cells, AC_DECADE, 1e-3, 1e3))
            t = time.perf_counter()
            p = subprocess.run([exe, "-b", deck], capture_output=True, text=True, cwd=tmp,
                               timeout=3600)
            r["ngspice_ac_s"] = time.perf_counter() - t if p.returncode == 0 else None
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    rows = [["op", f"{r['compile_s']:.1f}", f"{r['build_s']:.1f}", f"{r['op_solve_s']:.2f}", "",
             f"{r['places_solved']:,} places solved, {r['op_stage']}, {r['op_iterations']} "
             "Newton iterations"],
            [f"ac, {r['points']:,} frequencies", "", f"{r['ss_setup_s']:.1f}", "",
             f"{r['ac_sweep_s']:.2f}", f"{r['ac_sweep_s'] / r['points'] * 1e3:.1f} ms a frequency "
             f"(n = {r['ac_n']:,}, {r['ac_lu_nnz']:,} non-zeros in L + U)"]]
    lines = [table(["analysis", "compile s", "build s", "op solve s", "sweep s", "note"], rows), ""]
    lines.append(f"- {r['components']:,} components; 'build' of the sweep is its small-signal "
                 "system: the augmented net's build_system (numpy backend) and its operating point")
    lines.append(f"- the sweep refactors in one pivot order (analyses/ac_lu.py, numba: compiled "
                 f"once a machine, {r['sweep_jit_s']:.1f} s here with an empty cache, not in the "
                 "sweep's time)")
    if r.get("ngspice_ac_s") is not None:
        lines.append(f"- ngspice -b, .ac dec {AC_DECADE} 1m 1k ({6 * AC_DECADE + 1:,} points) of the "
                     f"same chain, the whole process: {r['ngspice_ac_s']:.2f} s")
    return "\n".join(lines), r


def analyses_worker(spec: dict) -> dict:
    import numpy as np

    from eleves_cir.analyses import ac as AC
    from eleves_cir.analyses.linearize import small_signal
    from eleves_cir.analyses.op import operating_point
    from eleves_cir.compiler.passes import compile_file
    from eleves_cir.stepping.solver import build_system
    out: dict = {}
    t = time.perf_counter()
    net = compile_file(spec["path"]).net
    out["compile_s"] = time.perf_counter() - t
    t = time.perf_counter()
    s = build_system(net, backend="numpy")
    out["build_s"] = time.perf_counter() - t
    out["places_solved"] = s.n
    t = time.perf_counter()
    op = operating_point(net, system=s)
    out["op_solve_s"] = time.perf_counter() - t
    out["op_stage"], out["op_iterations"] = op.stage, op.iterations
    del s
    t = time.perf_counter()
    ss = small_signal(net, ["IP"], ["vstring"], "op")
    out["ss_setup_s"] = time.perf_counter() - t
    f = np.logspace(-3, 3, spec["points"])
    # the sweep's refactorisation is numba code: compiled once a machine into numba's cache (a
    # fresh cache here), measured apart from the sweep
    import scipy.sparse as sp

    from eleves_cir.analyses.ac_lu import SweepLU
    t = time.perf_counter()
    warm = SweepLU(sp.eye(2, format="csc"), sp.eye(2, format="csc"))
    warm.solve(1.0, np.ones(2))   # SuperLU: the order
    warm.solve(2.0, np.ones(2))   # the refactorisation: compiled (or loaded) here
    out["sweep_jit_s"] = time.perf_counter() - t
    t = time.perf_counter()
    resp = AC.response(ss, f)
    out["ac_sweep_s"] = time.perf_counter() - t
    out["points"] = len(f)
    out["ac_n"] = ss.M.shape[0]
    import scipy.sparse.linalg as spla
    lu = spla.splu((ss.M + 1j * ss.Dm).tocsc())
    out["ac_lu_nnz"] = int(lu.L.nnz + lu.U.nnz)
    out["impedance_1mHz_ohm"] = abs(complex(resp[0, 0]))
    return out


# ---------------------------------------------------------------------------------------------
# 5. start-up: whole processes, as a user runs them


NGSPICE_RC_DECK = """* rc_step.cir for ngspice: 10 V step into R = 1 kohm, C = 1 uF (tau = 1 ms), zero state
V1 in 0 DC 10
R1 in out 1k
C1 out 0 1u IC=0
.options method=trap
.tran 10u 10m 0 1u UIC
.print tran v(out) i(V1)
.end
"""

NGSPICE_RLC_DECK = """* rlc_series.cir for ngspice: 10 V step into R = 10 ohm, L = 1 mH, C = 10 uF, zero state
V1 in 0 DC 10
R1 in a 10
L1 a b 1m IC=0
C1 b 0 10u IC=0
.options method=trap
.tran 10u 10m 0 0.5u UIC
.print tran v(b) i(L1)
.end
"""

# (label, elevesc arguments, the ngspice deck of the same circuit and analysis or None)
STARTUP = [
    ("elevesc --help", ["--help"], None),
    ("elevesc lib", ["lib"], None),
    ("elevesc check rc_step.cir", ["check", "netlists/examples/rc_step.cir"], None),
    ("elevesc run rc_step.cir", ["run", "netlists/examples/rc_step.cir", "-o", "rc_step.csv"],
     NGSPICE_RC_DECK),
    ("elevesc run rlc_series.cir", ["run", "netlists/examples/rlc_series.cir", "-o", "rlc.csv"],
     NGSPICE_RLC_DECK),
    ("elevesc run ev4wd_paper.cir", ["run", "netlists/ev4wd_paper.cir", "-o", "ev4wd.csv"], None),
]
STARTUP_REPEATS = 5


def _elevesc() -> list[str]:
    """The console script installed beside this Python, else the module."""
    exe = Path(sys.executable).with_name("elevesc")
    return [str(exe)] if exe.exists() else [sys.executable, "-m", "eleves_cir.cli.main"]


def _wall(cmd: list[str], env: dict, cwd: str) -> tuple[float, subprocess.CompletedProcess]:
    """The wall time of a process (its CPU time, user + system, in ``p.cpu_s``)."""
    r0 = os.times()
    t = time.perf_counter()
    p = subprocess.run(cmd, env=env, cwd=cwd, capture_output=True, text=True, timeout=900)
    wall = time.perf_counter() - t
    r1 = os.times()
    p.cpu_s = (r1.children_user - r0.children_user) + (r1.children_system - r0.children_system)
    return wall, p


NATIVE_CASES = (("rc_step", "netlists/examples/rc_step.cir", None, None),
                ("rlc_series, 1 M steps", "netlists/examples/rlc_series.cir", 1e-8, 1e-2),
                ("dc_motor", "netlists/examples/dc_motor.cir", None, None),
                ("vehicle_coast_wheels", "netlists/examples/validation/vehicle_coast_wheels.cir",
                 None, None),
                ("pmsm_sine", "netlists/examples/validation/pmsm_sine.cir", None, None),
                ("paper EV, first 1 s", "netlists/ev4wd_paper.cir", None, 1.0))


def native_worker(spec: dict) -> dict:
    """Stepping of one net in the native loop and in the kernel (the least of 5 runs each, in
    this process, both loaded first), and the native loop's cost model."""
    from eleves_cir.compiler.passes import compile_file
    from eleves_cir.stepping import native as N
    from eleves_cir.stepping.solver import build_system, run_options, simulate
    net = compile_file(ROOT / spec["path"]).net
    system = build_system(net, backend="numba")
    out = {"n": system.n, "nonlinear": bool(len(system.layout.nl_rows))}
    for backend in ("native", "numba"):
        opts = run_options(net, step=spec["step"], stop=spec["stop"], backend=backend)
        simulate(net, options=opts, system=system)  # loaded, warm
        best = min(simulate(net, options=opts, system=system).meta["wall_time_s"]
                   for _ in range(5))
        res = simulate(net, options=opts, system=system)
        out[backend] = {"stepping_s": best, "newton": res.meta["newton_iterations"],
                        "stepping": res.meta["stepping"]}
        out["steps"] = res.meta["steps"]
    out["predicted_s"] = N.predicted_seconds(system.n, len(system.layout.jac_rows),
                                             out["nonlinear"], out["steps"])
    return out


def bench_native(args) -> tuple[str, dict]:
    """The native loop (stepping/native.py) against the kernel, stepping only, and its cost
    model's prediction (what backend auto weighs against NATIVE_BUDGET_S)."""
    from eleves_cir.stepping import native as N
    data, rows = {}, []
    tmp = tempfile.mkdtemp(prefix="eleves-bench-")  # one code cache for the section
    for name, path, step, stop in NATIVE_CASES:
        try:
            r = run_worker({"native": True, "path": path, "step": step, "stop": stop},
                           os.path.join(tmp, "a"), numba_cache="")
        except (RuntimeError, subprocess.TimeoutExpired) as exc:
            rows.append([name, "failed: " + str(exc)[:100]] + ["-"] * 6)
            continue
        data[name] = r
        if "error" in r:
            rows.append([name, r["error"][:100]] + ["-"] * 6)
            continue
        nat, ker = r["native"], r["numba"]
        auto = "native" if r["predicted_s"] <= N.NATIVE_BUDGET_S else "kernel"
        rows.append([name, str(r["n"]), f"{r['steps']:,}", f"{nat['stepping_s']:.4f}",
                     f"{ker['stepping_s']:.4f}", f"{r['predicted_s']:.3g}", auto,
                     f"{nat['newton']:,} / {ker['newton']:,}"])
    shutil.rmtree(tmp, ignore_errors=True)
    head = ["net", "places", "steps", "native loop s", "kernel s", "predicted s", "auto steps in",
            "Newton solves native / kernel"]
    text = table(head, rows) + (
        f"\n\n- stepping only, the least of 5 runs each in one process (both loaded first); "
        f"'predicted': the native loop's cost model (stepping/native.py), against its budget of "
        f"{N.NATIVE_BUDGET_S} s; a warm process pays about 0.3 s more to load the kernel than the "
        f"native loop (numba, the kernel's cache and the scipy.linalg it imports)")
    return text, data


def bench_startup(args) -> tuple[str, dict]:
    """Whole-process wall time of each command: the fastest of STARTUP_REPEATS processes after one
    warm-up process that fills this run's caches (the stepping kernel, the net's code, the stored
    parser, Python's bytecode), so that the figures are a user's second and later runs."""
    tmp = tempfile.mkdtemp(prefix="eleves-startup-")
    # this run's caches; bytecode kept (under the run's folder) even if the environment says not
    # to write it: an installed package has its .pyc, and a checkout writes them on first use.
    # With PYTHONDONTWRITEBYTECODE=1 (set in some shells and CI) every process would compile the
    # package's 40-odd modules from source again, 0.12 s of each command that no user pays
    env = {k: v for k, v in os.environ.items() if k != "PYTHONDONTWRITEBYTECODE"}
    env.update(ELEVES_CACHE=os.path.join(tmp, "cache"), NUMBA_CACHE_DIR=os.path.join(tmp, "numba"),
               PYTHONPYCACHEPREFIX=os.path.join(tmp, "pycache"))
    ngspice = shutil.which("ngspice")
    rows, data = [], {}
    try:
        for label, argv, deck in STARTUP:
            cmd = _elevesc() + [str(ROOT / a) if a.startswith("netlists/") else a for a in argv]
            print(f"  {label} ...", end="", flush=True)
            best, cpu = None, math.inf
            try:
                _wall(cmd, env, tmp)  # warm-up: the caches of this command
                for _ in range(STARTUP_REPEATS):
                    wall, p = _wall(cmd, env, tmp)
                    if p.returncode != 0:
                        lines = [ln for ln in (p.stderr or p.stdout).splitlines() if ln.strip()]
                        raise RuntimeError(f"exit {p.returncode}: {lines[-1] if lines else ''}")
                    stepping = _stepping_of(argv, p.stdout)
                    if best is None or wall < best[0]:
                        best = (wall, stepping)
                    cpu = min(cpu, p.cpu_s)
            except (RuntimeError, subprocess.TimeoutExpired) as exc:  # the other rows go on
                print(f" failed: {exc}", flush=True)
                rows.append([label + " (failed)", str(exc)[:120]] + ["-"] * 5)
                continue
            d = {"wall_s": best[0], "stepping_s": best[1], "cpu_s": cpu}
            ng = None
            if deck is not None and ngspice:
                deck_path = Path(tmp) / f"{argv[1].rsplit('/', 1)[-1]}.sp"
                deck_path.write_text(deck)
                ng = min(_wall([ngspice, "-b", str(deck_path)], env, tmp)[0]
                         for _ in range(STARTUP_REPEATS))
                d["ngspice_wall_s"] = ng
            data[label] = d
            print(f" {best[0]:.3f} s" + (f" (ngspice {ng:.3f} s)" if ng is not None else ""), flush=True)
            rest = best[0] - best[1] if best[1] is not None else None
            rows.append([label, f"{best[0]:.3f}", f"{cpu:.3f}",
                         "-" if best[1] is None else f"{best[1]:.3f}",
                         "-" if rest is None else f"{rest:.3f}",
                         "-" if ng is None else f"{ng:.3f}",
                         "-" if ng is None else f"{best[0] / ng:.3g}"])
        shares = _startup_shares(env, tmp)  # with the caches the rows above filled
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    head = ["command (warm)", "wall s", "cpu s", "stepping s", "all but the stepping s",
            "ngspice -b s", "ours / ngspice"]
    notes = [f"the fastest of {STARTUP_REPEATS} processes after a warm-up one (caches filled: kernel, "
             "the net's code, the stored parser, bytecode); a whole process, as a user starts it; "
             "cpu: the least CPU time (user + system) of the same processes, less disturbed than the "
             "wall time by other work on a shared machine",
             "ngspice: the same circuit and analysis (trapezoidal, the same maximum step, UIC), its "
             "values printed to standard output" + ("" if ngspice else "; not on PATH here")]
    lines = [table(head, rows), ""] + ["- " + n for n in notes]
    lines += ["", "Targets (issue 13, whole process, warm)", "", _startup_targets(data)]
    if shares:
        data["shares"] = shares
        lines += ["", "Where the time of a command goes (one warm process under python -X "
                  "importtime, its own figures; 'work': the rest of the process, the compile, "
                  "the build, the stepping and the writing)", "", _shares_table(shares),
                  "", "- " + SHARES_NOTE]
    return "\n".join(lines), data


# the commands whose import costs the start-up row breaks down, and the groups of modules
SHARE_COMMANDS = [("elevesc check rc_step.cir", ["check", "netlists/examples/rc_step.cir"]),
                  ("elevesc run rc_step.cir", ["run", "netlists/examples/rc_step.cir", "-o",
                                               "rc_step.csv"]),
                  ("elevesc run ev4wd_paper.cir", ["run", "netlists/ev4wd_paper.cir", "-o",
                                                   "ev4wd.csv"])]
SHARE_GROUPS = [("numpy", ("numpy",)), ("scipy", ("scipy",)),
                ("numba, llvmlite", ("numba", "llvmlite")),
                ("kernel load", ("eleves_cir.stepping.kernel",)), ("eleves_cir", ("eleves_cir",))]
SHARES_NOTE = ("each module's own import time (python -X importtime's 'self'), summed by package, "
               "whoever imported it: scipy.linalg comes with numba (numba.np.arraymath checks for "
               "BLAS by importing scipy.linalg.cython_blas) and scipy 1.17's array-API layer "
               "imports numpy.f2py and numpy.testing with it; 'kernel load' is the kernel module's "
               "own time, numba loading the kernel from its cache (its target context's refresh, "
               "which registers every numba implementation, then the object code); "
               "'eleves_cir': the package's own modules; 'other': the standard library, click, "
               "lark. Loading numpy.f2py and numpy.testing lazily (importlib.util.LazyLoader) was "
               "tried: 0.05 s less in scipy, 0.02 s more in numba, 0.03 s in all")


def _startup_shares(env: dict, cwd: str) -> dict:
    """Per command of SHARE_COMMANDS, seconds: the wall time of one warm process under
    ``python -X importtime`` (the least of 3), the import time of each group of SHARE_GROUPS,
    the other imports and the rest ('work').  Empty when a command fails so."""
    out = {}
    for label, argv in SHARE_COMMANDS:
        cmd = [sys.executable, "-X", "importtime", "-m", "eleves_cir"] + [
            str(ROOT / a) if a.startswith("netlists/") else a for a in argv]
        best = None
        for _ in range(3):
            wall, p = _wall(cmd, env, cwd)
            if p.returncode != 0:
                return {}
            if best is None or wall < best[0]:
                best = (wall, p.stderr)
        wall, err = best
        own: dict[str, float] = {}
        for ln in err.splitlines():
            if not ln.startswith("import time:") or "|" not in ln:
                continue
            parts = ln[len("import time:"):].split("|")
            try:
                self_us = int(parts[0])
            except ValueError:  # the header line
                continue
            name = parts[2].strip()
            group = next((g for g, prefixes in SHARE_GROUPS if any(
                name == p or name.startswith(p + ".") for p in prefixes)), "other")
            own[group] = own.get(group, 0.0) + self_us * 1e-6
        d = {"wall_s": wall, **{g: own.get(g, 0.0) for g, _ in SHARE_GROUPS},
             "other": own.get("other", 0.0)}
        d["work"] = wall - sum(own.values())
        out[label] = d
    return out


def _shares_table(shares: dict) -> str:
    cols = [g for g, _ in SHARE_GROUPS] + ["other", "work"]
    rows = [[label, f"{d['wall_s']:.3f}"] + [f"{d[c]:.3f}" for c in cols]
            for label, d in shares.items()]
    return table(["command", "wall s"] + [f"{c} s" for c in cols], rows)


def bench_firstrun(args) -> tuple[str, dict]:
    """The first run of the paper's EV after a fresh install (issue 13: under 5 s, whole
    process): build the wheel, install it into a new virtual environment, and time the first
    ``elevesc run`` there with empty caches (no HOME cache, numba's own cache only what the
    wheel brought).  With the wheel's kernel cache (hatch_build.py), and without it
    (``ELEVES_NO_PRECOMPILE=1``) for comparison.  Not in the default sections: it builds two
    wheels (about 2 minutes)."""
    import venv
    rows, data = [], {}
    for label, extra in (("wheel with the kernel's cache", {}),
                         ("wheel without it (ELEVES_NO_PRECOMPILE=1)", {"ELEVES_NO_PRECOMPILE": "1"})):
        tmp = Path(tempfile.mkdtemp(prefix="eleves-firstrun-"))
        try:
            print(f"  {label} ...", end="", flush=True)
            env = {k: v for k, v in os.environ.items()
                   if k not in ("PYTHONPATH", "NUMBA_CACHE_DIR", "ELEVES_CACHE")}
            env.update(extra)
            subprocess.run([sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "-w",
                            str(tmp / "dist"), str(ROOT)], check=True, env=env)
            venv.EnvBuilder(with_pip=True).create(tmp / "venv")
            subprocess.run([str(tmp / "venv" / "bin" / "pip"), "install", "-q",
                            str(next((tmp / "dist").glob("*.whl")))], check=True, env=env)
            home = tmp / "home"
            home.mkdir()
            run_env = dict(env, HOME=str(home), XDG_CACHE_HOME=str(home / ".cache"))
            cmd = [str(tmp / "venv" / "bin" / "elevesc"), "run", str(ROOT / "netlists/ev4wd_paper.cir"),
                   "-o", str(tmp / "ev.csv")]
            wall, p = _wall(cmd, run_env, str(tmp))
            if p.returncode != 0:
                raise RuntimeError(p.stderr.strip().splitlines()[-1:])
            stepping = _stepping_of(["run"], p.stdout)
            data[label] = {"wall_s": wall, "stepping_s": stepping}
            print(f" {wall:.2f} s", flush=True)
            rows.append([label, f"{wall:.2f}", f"{stepping:.2f}" if stepping else "-",
                         "yes" if wall <= 5.0 else "NO"])
        except (RuntimeError, subprocess.CalledProcessError, StopIteration) as exc:
            print(f" failed: {exc}", flush=True)
            rows.append([label + " (failed)", str(exc)[:100], "-", "-"])
        finally:
            shutil.rmtree(tmp, ignore_errors=True)
    text = table(["first run of the paper's EV after an install", "wall s", "stepping s",
                  "<= 5 s"], rows)
    return text + "\n\n- a whole process, empty caches but what the wheel carries", data


def _stepping_of(argv: list[str], stdout: str) -> float | None:
    """The stepping time a run reports ("wrote ...: N steps in T s", its metadata's wall_time_s),
    None for other commands."""
    if argv[0] != "run":
        return None
    import re
    m = re.search(r"steps in ([0-9.eE+-]+) s", stdout)
    return float(m.group(1)) if m else None


def _startup_targets(data: dict) -> str:
    rows = []

    def row(target, label, limit, key="wall_s"):
        d = data.get(label)
        if d is None:
            return
        v = d["wall_s"] - (d["stepping_s"] or 0.0) if key == "rest" else d[key]
        rows.append([target, f"{v:.3f} s", "yes" if v <= limit else "NO"])

    row("elevesc run rc_step.cir <= 0.5 s", "elevesc run rc_step.cir", 0.5)
    for label in ("elevesc --help", "elevesc lib", "elevesc check rc_step.cir"):
        row(f"{label} <= 0.3 s", label, 0.3)
    row("paper EV: all but the stepping <= 0.8 s", "elevesc run ev4wd_paper.cir", 0.8, "rest")
    return table(["target", "measured", "met"], rows)


# ---------------------------------------------------------------------------------------------
# 6. sweeps (issue 16)

SWEEP_RUNS = 64


def sweep_worker(spec: dict) -> dict:
    """In a fresh process: the paper EV, SWEEP_RUNS values of Iref, (a) one warm run after the
    other in this process (the baseline: simulate() in a loop, nothing of a sweep), then the
    same runs as sweeps (b) with --jobs 2 and (c) on a LocalCluster of 2 Dask workers, each
    from its plan to its table, the worker processes' start included."""
    import statistics
    import tempfile as _tf

    from eleves_cir.analyses.sweep import execute, plan
    from eleves_cir.compiler.passes import compile_file
    from eleves_cir.stepping.solver import run_options, simulate
    cir = str(ROOT / "netlists" / "ev4wd_paper.cir")
    stop = spec["stop"]
    values = [60.0 + 60.0 * k / (SWEEP_RUNS - 1) for k in range(SWEEP_RUNS)]
    net = compile_file(cir).net
    opts = run_options(net, stop=stop, backend="numba")
    simulate(net, {"Iref": 100.0}, opts)  # warm: the net's code compiled and cached
    out: dict = {"runs": SWEEP_RUNS, "stop": stop}
    t = time.perf_counter()
    stepping = []
    for v in values:
        stepping.append(simulate(net, {"Iref": v}, opts).meta["wall_time_s"])
    out["serial_s"] = time.perf_counter() - t
    out["serial_stepping_s"] = sum(stepping)
    p = plan([cir], grid={"Iref": values}, metrics=["v=final(vx)"], stop=stop, backend="numba")
    for label, kw in (("jobs2", {"jobs": 2}), ("dask_local", {"dask": "local", "jobs": 2})):
        if label == "dask_local":
            try:
                import distributed  # noqa: F401
            except ImportError:
                out[label] = None
                continue
        with _tf.TemporaryDirectory() as d:
            t = time.perf_counter()
            df = execute(p, output=Path(d) / "s.parquet", **kw)
            wall = time.perf_counter() - t
        st = [df.attrs["stepping_s"][r] for r in df["run_id"]]
        # per run in the worker: simulate() (the build and the stepping) and the metrics,
        # against its stepping; the first run of each worker (its imports, the net read, the
        # kernel loaded) apart from the others
        over = [(w - s_) / s_ for w, s_ in zip(df["wall_s"], st)]
        out[label] = {"wall_s": wall, "stepping_s": sum(st), "failed": df.attrs["failed"],
                      "overhead_median": statistics.median(over),
                      "overhead_cached": statistics.median(sorted(over)[:-2]),
                      "worker_s": float(df["wall_s"].sum())}
    return out


def bench_sweep(args) -> tuple[str, dict]:
    stop = 7.0 if args.quick else None
    tmp = tempfile.mkdtemp(prefix="eleves-sweep-")
    try:
        d = run_worker({"sweep": True, "stop": stop}, os.path.join(tmp, "cache"),
                       timeout=3600)
    except (RuntimeError, subprocess.TimeoutExpired) as exc:
        return f"failed: {exc}", {}
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    n, serial = d["runs"], d["serial_s"]
    rows = [[f"{n} x one warm run (simulate() in a loop, one process)", fmt_s(serial),
             fmt_s(d["serial_stepping_s"]), "1", "-"]]
    for label, name in (("jobs2", "sweep --jobs 2"), ("dask_local", "sweep --dask local (2 workers)")):
        r = d.get(label)
        if not r:
            rows.append([name, "-", "-", "-", "dask.distributed not installed"])
            continue
        rows.append([name, fmt_s(r["wall_s"]), fmt_s(r["stepping_s"]), f"{serial / r['wall_s']:.2f}",
                     f"{100 * r['overhead_median']:.1f} % (median run; "
                     f"{100 * (2 * r['wall_s'] - r['stepping_s']) / r['stepping_s']:.0f} % whole sweep)"])
    head = ["what", "wall s", "stepping s (sum)", "speed-up", "per-run overhead"]
    lines = [table(head, rows), ""]
    horizon = f"{d['stop']:g} s" if d["stop"] else "35 s"
    lines.append(f"- the paper EV over {horizon}, Iref from 60 to 120 A ({n} values); the sweeps "
                 "from their plan to their table, the worker processes' start included")
    lines.append("- per-run overhead: in the worker, (run time - stepping) / stepping, where the "
                 "run time is simulate() (the system's build: code generation, loaded from the "
                 "cache) and the metrics; whole sweep: (2 x wall - stepping) / stepping")
    j, k = d.get("jobs2"), d.get("dask_local")
    trows = []
    if j:
        sp = serial / j["wall_s"]
        trows.append(["--jobs 2 at least 1.8x faster than one warm run after the other",
                      f"{sp:.2f}x", "yes" if sp >= 1.8 else "NO"])
        ov = j["overhead_median"]
        trows.append(["per-run overhead < 5 % of the stepping (net's code cached)",
                      f"{100 * ov:.1f} %", "yes" if ov < 0.05 else "NO"])
    if j and k:
        ratio = k["wall_s"] / j["wall_s"]
        trows.append(["--dask local within 10 % of --jobs 2", f"{ratio:.3f}",
                      "yes" if ratio <= 1.10 else "NO"])
    lines += ["", "Targets (issue 16)", "", table(["target", "measured", "met"], trows)]
    return "\n".join(lines), d


# ---------------------------------------------------------------------------------------------
# 4. targets


def targets(res: list[CaseResult], scaling: dict, big: dict, full: bool) -> str:
    by = {r.case.name: r for r in res if not r.error}
    rows = []

    def row(target, value, ok, note=""):
        rows.append([target, value, "yes" if ok else "NO", note])

    if "paper_avg" in by:
        r = by["paper_avg"]
        k = r.scale
        note = "" if k == 1.0 else f"extrapolated from {r.warm['steps']:,} steps"
        st = r.warm["stepping_s"] * k
        row("paper avg, 35 s at 1e-4: stepping < 1 s", f"{st:.2f} s", st < 1.0, note)
        cold = r.cold["compile_s"] + r.cold["codegen_jit_s"] + r.cold["run_s"] * k
        row("paper avg: cold, all included < 15 s", f"{cold:.2f} s", cold < 15.0, note)
        warm = r.warm["compile_s"] + r.warm["codegen_jit_s"] + r.warm["run_s"] * k
        row("paper avg: warm, all included < 3 s", f"{warm:.2f} s", warm < 3.0, note)
    if "paper_hysteresis" in by:
        r = by["paper_hysteresis"]
        w = r.warm["compile_s"] + r.warm["codegen_jit_s"] + r.warm["run_s"] * r.scale
        note = ("" if r.scale == 1.0
                else f"extrapolated from {r.warm['steps']:,} steps (--full runs it)")
        row("paper hysteresis, 35 s at its step: warm, all included < 15 s", f"{w:.1f} s", w < 15.0,
            note)
    if "rlc_series" in by:
        r = by["rlc_series"]
        us = r.warm["stepping_s"] / r.warm["steps"] * 1e6
        row("rlc_series, 1e6 steps: < 1 µs/step", f"{us:.3f} µs", us < 1.0)
    for fam, d in scaling.items():
        row(f"scaling ({fam}): exponent of time/step <= ~1.5 (judged for N >= 16)",
            f"{d['exp_step']:.2f} (N >= 16: {d['exp_step_tail']:.2f})", d["exp_step_tail"] <= 1.55)
        row(f"scaling ({fam}): compile time linear", f"exponent {d['exp_compile']:.2f} (N >= 16: "
            f"{d['exp_compile_tail']:.2f})", d["exp_compile_tail"] <= 1.15)
    if big and "exp_compile" in big:
        row("compile time linear (1,250 to 10,000 components)", f"exponent {big['exp_compile']:.2f}",
            big["exp_compile"] <= 1.15)
    if big:
        row("10,000 components: compile < 30 s", f"{big['compile_s']:.1f} s", big["compile_s"] < 30.0)
    return table(["target", "measured", "met", "note"], rows)


def analyses_targets(a: dict) -> str:
    """The targets of issue 18, set from a first measurement (reported, never asserted): on this
    2-CPU machine, loaded (load average 4.5), the op's solve of the 10,000-component chain took
    1.2-1.5 s, the 1,000-frequency sweep 10.6-13.1 s with SuperLU at each frequency (10.6-13.1 ms
    a frequency; 3.2 s since it keeps one pivot order), and the op after the compile 41-64 s,
    nearly all of it build_system's dense G and D and code generation."""
    rows = []
    quick = a.get("components", 0) < 10000
    note = "(--quick: 1,252 components)" if quick else ""
    v = a["op_solve_s"]
    rows.append(["op of the 10,000-component net: the solve < 3 s", f"{v:.2f} s",
                 "yes" if v < 3.0 else "NO", note])
    v = a["ac_sweep_s"]
    rows.append(["ac of 1,000 frequencies on it: the sweep < 20 s", f"{v:.1f} s",
                 "yes" if v < 20.0 else "NO", note])
    v = a["build_s"] + a["op_solve_s"]
    rows.append(["op, all after the compile (build_system + solve) < 90 s", f"{v:.1f} s",
                 "yes" if v < 90.0 else "NO", note])
    return table(["target", "measured", "met", "note"], rows)


# ---------------------------------------------------------------------------------------------


def code_digest() -> str:
    """A digest of the code that the figures depend on: the package and the netlists."""
    import hashlib
    h = hashlib.sha1()
    for f in sorted([*ROOT.glob("eleves_cir/**/*.py"), *ROOT.glob("netlists/**/*.cir")]):
        h.update(str(f.relative_to(ROOT)).encode())
        h.update(f.read_bytes())
    return h.hexdigest()[:8]


def code_state() -> str:
    """The commit, whether the package or the netlists have uncommitted changes, and the digest
    of their content (the solver may be edited while a benchmark runs: it is checked at the end)."""
    try:
        commit = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True, text=True,
                                cwd=ROOT).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "--", "eleves_cir", "netlists"],
                               capture_output=True, text=True, cwd=ROOT).stdout.strip()
    except OSError:
        commit, dirty = "?", ""
    return f"{commit}{' + uncommitted changes' if dirty else ''}, code digest {code_digest()}"


def environment() -> str:
    import numba
    import numpy
    import scipy
    commit = code_state()
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),) * 3
    return (f"{platform.platform()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, "
            f"numpy {numpy.__version__}, scipy {scipy.__version__}, numba {numba.__version__}, "
            f"commit {commit}, load average at start {load[0]:.2f}")


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0],
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--quick", action="store_true", help="shorter horizons, N <= 64 (about 3 min)")
    ap.add_argument("--full", action="store_true", help="hysteresis paper run over 35 s (7 M steps)")
    ap.add_argument("--only", help="comma-separated sections: cases,refs,scaling,big,analyses,"
                    "rebind,native,startup,sweep (default: all of these), firstrun (a fresh install's first "
                    "run; builds wheels)")
    ap.add_argument("--json", help="also write the raw measurements to this JSON file")
    ap.add_argument("--cases", help="comma-separated case names (default: all)")
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.worker:
        spec = json.loads(args.worker)
        fn = (scaling_worker if spec.get("scaling") else big_worker if spec.get("big")
              else analyses_worker if spec.get("analyses")
              # before "sweep": the rebind spec carries a "sweep" count too
              else rebind_worker if spec.get("rebind")
              else native_worker if spec.get("native")
              else sweep_worker if spec.get("sweep") else worker)
        try:
            out = fn(spec)
        except Exception as exc:  # reported in the table, the other cases go on
            diags = getattr(exc, "diagnostics", None)
            msg = diags[0].message if diags else str(exc)
            out = {"error": f"{type(exc).__name__}: {msg}"}
        print(json.dumps(out))
        return 0
    sections = set((args.only or "cases,refs,scaling,big,analyses,rebind,native,startup,sweep")
                   .split(","))
    t_start = time.perf_counter()
    digest0 = code_digest()
    mode = "--full" if args.full else "--quick" if args.quick else "default"
    print(f"eleves-cir benchmarks ({mode}): {environment()}\n", flush=True)
    report: list[str] = []
    raw: dict = {"mode": mode, "environment": environment()}

    def section(name: str, doing: str, bench, heading: str) -> dict:
        """Run one section if it is asked for: its figures (empty when not run), its table in
        the report."""
        if name not in sections:
            return {}
        print(doing)
        text, raw[name] = bench(args)
        report.append(f"## {heading}\n\n" + text)
        return raw[name]

    res: list[CaseResult] = []
    if sections & {"cases", "refs"}:
        print("cases (each in a cold and a warm process):")
        want = set(args.cases.split(",")) if args.cases else None
        res = bench_cases(args, [c for c in cases(args) if want is None or c.name in want])
        report.append("## Cases\n\n" + print_cases(res, args.quick))
        raw["cases"] = {r.case.name: {"cold": r.cold, "warm": r.warm, "scale": r.scale} for r in res}
    section("refs", "references:", lambda a: bench_refs(a, res),
            "References (same model, same horizon)")
    scaling = section("scaling", "scaling:", bench_scaling, "Scaling")
    big = section("big", "large netlist:", bench_big, "A 10,000-component netlist")
    analyses = section("analyses", "analyses (op, ac):", bench_analyses,
                       "Operating point and small-signal sweep of the large net")
    report.append("## Targets (issue 6)\n\n" + targets(res, scaling, big, args.full))
    if analyses:
        report.append("## Targets (issue 18)\n\n" + analyses_targets(analyses))
    # the sections after the targets, in their order: (name, what is printed, bench, heading)
    for row in (("rebind", "run-time parameters:", bench_rebind, "Run-time parameters (issue 15)"),
                ("native", "the native loop against the kernel:", bench_native,
                 "The native loop (issue 13)"),
                ("startup", "start-up (whole processes):", bench_startup,
                 "Start-up (whole processes)"),
                ("sweep", "sweeps (the paper EV, 64 runs):", bench_sweep, "Sweeps (issue 16)"),
                ("firstrun", "first run after an install:", bench_firstrun,
                 "First run after an install")):
        section(*row)
    elapsed = time.perf_counter() - t_start
    if code_digest() != digest0:
        report.append(f"WARNING: the code changed during the run (now at {code_state()}): the figures "
                      "mix versions")
    load = os.getloadavg() if hasattr(os, "getloadavg") else (float("nan"),)
    report.append(f"load average at the end: {load[0]:.2f} (other processes share the {os.cpu_count()} CPUs)")
    print("\n" + "\n\n".join(report))
    print(f"\nbenchmark wall time: {elapsed:.0f} s")
    if args.json:
        raw["elapsed_s"] = elapsed
        Path(args.json).write_text(json.dumps(raw, indent=1, default=str))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
