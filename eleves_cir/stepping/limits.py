"""What a run may ask of the machine: its analysis numbers finite, its steps countable, its samples
held in memory.

Checked before anything is allocated, by the command line before the net is built and by the
solver before it allocates the record (:meth:`solver._Run._grid`), so that a ``.tran`` that cannot
run (``step=1e-12 stop=1e6``: 10^18 steps and as many samples) is refused with its numbers and
the fix, rather than failing in numpy's allocator after the compile.
"""

from __future__ import annotations

import math

from ..errors import UsageError

# the kernel counts steps and samples in 64-bit integers (and multiplies them by the step)
MAX_STEPS = 2 ** 62
BYTES_PER_VALUE = 8
# of the memory available, what a run's arrays may take at their peak (the estimate counts the
# record, every place and the outputs twice at each sample); the rest is for the process itself
MEMORY_SHARE = 0.9
# a step below this many units in the last place of the run's largest time is refused
TIME_ULPS = 16


def available_memory() -> int | None:
    """Bytes of memory available now (``MemAvailable`` of /proc/meminfo), else the physical
    memory, else None (then only the 64-bit counts are checked)."""
    try:
        with open("/proc/meminfo", encoding="ascii") as f:
            for line in f:
                if line.startswith("MemAvailable:"):
                    return int(line.split()[1]) * 1024
    except (OSError, ValueError, IndexError):
        pass
    try:
        import os
        return int(os.sysconf("SC_PHYS_PAGES") * os.sysconf("SC_PAGE_SIZE"))
    except (AttributeError, OSError, ValueError):
        return None


def human_bytes(n: float) -> str:
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.3g} {unit}"
    return f"{int(n)} bytes"


def _count(n: float) -> str:
    return f"{int(n):,}" if n < 1e12 else f"{n:.3g}"


def check_analysis(step, stop, start: float = 0.0, interval=None) -> None:
    """The analysis' numbers are finite and in order (``UsageError`` otherwise)."""
    for name, v in (("step", step), ("stop", stop), ("start", start)):
        if v is None or not math.isfinite(v):
            raise UsageError(f"the {name} time must be a finite number of seconds (it is {v})")
    if not step > 0:
        raise UsageError(f"the step must be positive (it is {step:g} s)")
    if not stop > start:
        raise UsageError(f"the stop time {stop:g} s must come after the start time {start:g} s")
    if interval and not (math.isfinite(interval) and interval > 0):  # None or 0: every step
        raise UsageError(f"the output interval must be a positive number of seconds (it is "
                         f"{interval})")


def _resolution(stop: float, start: float) -> float:
    return math.ulp(max(abs(start), abs(stop)))


def check_resolution(step: float, stop: float, start: float = 0.0) -> None:
    """The step is coarse enough for the run's times to be told apart in double precision:
    at least ``TIME_ULPS`` units in the last place of the largest time (``step=1e-12`` cannot
    advance a time of 10^6 s, whose resolution is 1.2e-10 s: the sources would be evaluated at
    wrong times)."""
    ulp = _resolution(stop, start)
    if step < TIME_ULPS * ulp:
        raise UsageError(f"the step {step:g} s is too fine for times up to {stop:g} s: a time "
                         f"there is only known to {ulp:.3g} s in double precision",
                         hint=f"take a step of at least {TIME_ULPS * ulp:.2g} s, or a shorter run")


def _nice_interval(span: float, step: float, max_samples: float) -> float | None:
    """The smallest 1, 2 or 5 x 10^k that is a whole number of steps and keeps the samples
    within ``max_samples``; None if there is none up to the whole span."""
    if max_samples < 3:
        return None
    least = span / (max_samples - 2)
    k = math.floor(math.log10(max(least, step)))
    for _ in range(40):
        for m in (1, 2, 5):
            cand = m * 10.0 ** k
            if cand < least or cand < step:
                continue
            if cand > span:
                return None
            every = round(cand / step)
            if every >= 1 and abs(every * step - cand) <= 1e-9 * cand:
                return cand
        k += 1
    return None


def check_run_size(nsteps: float, nrec: float, values: int, step: float, span: float,
                   available: int | None = -1, stop: float | None = None,
                   start: float = 0.0) -> None:
    """Refuse a run of ``nsteps`` steps recording ``nrec`` samples of ``values`` numbers each
    (time included) when it cannot be counted or its record cannot be held in memory.

    ``available`` is the memory in bytes (by default :func:`available_memory`; None: unknown).
    The error gives the numbers (steps, samples, bytes) and the fix (``--interval``, a larger
    ``--step``; with ``stop``, the least step the times allow when this one is finer)."""
    fine = ""
    if stop is not None and step < TIME_ULPS * _resolution(stop, start):
        fine = (f"; the step must be at least {TIME_ULPS * _resolution(stop, start):.2g} s for "
                f"times up to {stop:g} s anyway")
    if nsteps > MAX_STEPS:
        raise UsageError(f"the analysis asks for {_count(nsteps)} steps of {step:g} s over "
                         f"{span:g} s: more than a run can count ({MAX_STEPS:.3g})",
                         hint="take a larger step (--step), or a shorter run (--stop)" + fine)
    if available == -1:
        available = available_memory()
    need = float(nrec) * values * BYTES_PER_VALUE
    if nrec > MAX_STEPS or (available is not None and need > MEMORY_SHARE * available):
        have = (f"more than the {human_bytes(MEMORY_SHARE * available)} a run may take of the "
                f"{human_bytes(available)} of memory available" if available is not None
                else "more than a run can count")
        fix = "record fewer samples with --interval"
        if available is not None:
            cand = _nice_interval(span, step, MEMORY_SHARE * available / 4
                                  / (values * BYTES_PER_VALUE))
            if cand is not None:
                n2 = math.floor(span / cand + 1e-9) + 1
                fix += (f" (--interval {cand:g} records {_count(n2)} samples, "
                        f"{human_bytes(n2 * values * BYTES_PER_VALUE)})")
        raise UsageError(f"the analysis does not fit in memory: {_count(nsteps)} steps of "
                         f"{step:g} s, recording {_count(nrec)} samples of {values} values, "
                         f"{need:.3g} bytes ({human_bytes(need)}): {have}",
                         hint=f"{fix}, or take a larger step (--step){fine}")


def check_run(net, opts) -> None:
    """Refuse, before the net is built, a run whose steps cannot be counted or whose samples
    cannot be held in memory (the solver checks the exact numbers again before allocating).
    ``net``: the :class:`eleves_cir.net.Net`; ``opts``: its ``RunOptions``."""
    check_analysis(opts.step, opts.stop, opts.start, opts.interval)
    span = opts.stop - opts.start
    nsteps = span / opts.step
    every = max(1, round(opts.interval / opts.step)) if opts.interval else 1
    # at least the time, every place and the outputs (twice) at each sample
    check_run_size(nsteps, nsteps / every + 1, 1 + len(net.places) + 2 * len(net.outputs),
                   opts.step, span, stop=opts.stop, start=opts.start)
    check_resolution(opts.step, opts.stop, opts.start)
