"""Property test of issue 14 (index reduction): random series/parallel compositions either run and
agree with their hand-reduced equivalent, or fail with a structural error, never with "numerically
dependent".

The compositions:

- electrical: series/parallel trees of resistors, inductors and capacitors between a node ``top``
  and ground, driven by a sine voltage source (``vsine``) or a DC current source (``isource``)
  across the whole, sometimes loaded by a resistor across it, fed through a source resistor, or
  held between two resistors (then neither terminal of the tree is grounded);
- rotational: trees of shafts, each carrying inertias and dampers to the frame, joined by gears
  (a shaft's children hang behind a gear of ratio N, eta = 1, or eta = 0.9 where the power
  always flows from the driver to the loads), driven on the root shaft by a constant torque, a
  sine torque (``torque_signal``) or a speed source.

The hand-reduced equivalent combines what the textbook combines: siblings of one series node (R
add, L add, 1/C add) or of one parallel node (1/R add, 1/L add, C add), bottom-up; a capacitor then
straight across the voltage source is replaced by its current C·dV/dt, and an inductor in series
with the DC current source by a short (its voltage L·dI/dt = 0); all the inertias and dampers of a
rotational tree become one inertia and one damper on the root shaft, J/(N²·eta) and B/(N²·eta) along
each path, and on a speed source the inertia goes (its torque J·dW/dt = 0). Initial values are
zero, random but consistent (tied capacitors hold one voltage, tied inductors one current, a rigid
shaft tree one speed), or random whatever ties them: then the run must warn, and the merged
element takes the value of issue 14's stated rule (the projection in the metric of the derivative
weights: parallel capacitors share their charge, series inductors their flux, inertias their
momentum through the ratios; series capacitors add their voltages, parallel inductors their
currents). With consistent values the run must not warn.

Both nets are simulated with the numpy backend for 400 steps. They compute the same trapezoidal
recursion in other coordinates, so the source's current (torque) and the driven node's voltage
(speed) agree to rounding: the tolerance is 1e-6 of the column's peak. Where a capacitor across
the source is replaced by the exact C·dV/dt, the tolerance adds the trapezoidal rule's error on a
derivative, C·VA·ω·(ωh)²/6 (the amplitude factor tan(ωh/2)/(ωh/2) ≈ 1 + (ωh)²/12 plus a decaying
(-1)ⁿ term of the same size).

Each example also checks ``build_system``'s number of states: for the electrical net, n_C + n_L
less the independent loops of capacitors and voltage sources and the independent cut-sets of
inductors and current sources (both computed on the net's graph, by union-find ranks); for the
rotational net, 1 if there is an inertia and no speed source, else 0.  The original and the reduced
net are counted each on its own graph: series capacitors and parallel inductors stay two states
(no relation ties them, only a conserved combination), so the two counts may differ.

The truly singular compositions (an extra voltage source across the driving one, two current
sources in series around a subtree, an extra speed source on a shaft of the tree, a torque on a tree
with neither inertia nor damper) must raise a ``ModelError`` that reads as structural (it says
"determined", "singular" or names the relations: not some other error of a generated netlist) and
does not say "numerically dependent".

Besides the drawn examples: the issue's own cases by name (the hidden ties that a bug of the
reduction missed among them), two grids of values where the reduction was found to depend on the
numbers, and checks that the comparison fails when the reduced net is 1e-3 off.

Examples are derandomized (the same on every run, like ``tests/errors/test_fuzz.py``);
``ELEVES_FUZZ_RANDOM=1`` draws new ones and ``ELEVES_FUZZ_SCALE`` multiplies their number.
"""

from __future__ import annotations

import math
import os
import random
import re
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from eleves_cir.compiler.passes import compile_program
from eleves_cir.errors import ModelError
from eleves_cir.language.parser import load_program
from eleves_cir.stepping.solver import build_system, run_options, simulate

HERE = Path(__file__).resolve().parent
STEPS = 400
REL_TOL = 1e-6
_BASE = settings(deadline=None, suppress_health_check=[HealthCheck.too_slow,
                                                      HealthCheck.data_too_large],
                 derandomize=os.environ.get("ELEVES_FUZZ_RANDOM", "") != "1")
SCALE = float(os.environ.get("ELEVES_FUZZ_SCALE", "1"))


def examples(n: int) -> settings:
    return settings(_BASE, max_examples=max(1, int(n * SCALE)))


def fmt(x: float) -> str:
    return f"{x:.17g}"


def compile_text(text: str):
    return compile_program(load_program(HERE / "__index_property.cir", text=text)).net


# =============================================================================================
# electrical trees

@dataclass(frozen=True)
class El:
    """A leaf: R, L, C (and, in the singular cases, V or I); init is v0 (C) or i0 (L)."""

    kind: str
    value: float
    init: float = 0.0


@dataclass(frozen=True)
class Comp:
    op: str              # "S" series, "P" parallel
    children: tuple


@dataclass(frozen=True)
class Driver:
    kind: str            # "V": vsine VA sin(2π f t + phase); "I": isource I (into top)
    amp: float
    phase: float = 0.0
    f: float = 2e3


EL_VALUES = {"R": (1.0, 2.2, 4.7, 10.0, 47.0), "L": (1e-4, 2.2e-4, 4.7e-4, 1e-3, 2.2e-3),
             "C": (1e-6, 2.2e-6, 4.7e-6, 1e-5, 2.2e-5)}
EL_STEP = 1e-6


def leaves(t):
    if isinstance(t, El):
        yield t
    else:
        for c in t.children:
            yield from leaves(c)


def has_cpath(t) -> bool:
    """A path of capacitors only between the two terminals (the port voltage is a sum of states)."""
    if isinstance(t, El):
        return t.kind == "C"
    if t.op == "S":
        return all(has_cpath(c) for c in t.children)
    return any(has_cpath(c) for c in t.children)


def has_lcut(t) -> bool:
    """A cut of inductors only between the terminals (the port current is a sum of states)."""
    if isinstance(t, El):
        return t.kind == "L"
    if t.op == "P":
        return all(has_lcut(c) for c in t.children)
    return any(has_lcut(c) for c in t.children)


def _split(total: float, k: int, rng: random.Random) -> list[float]:
    parts = [rng.uniform(-1, 1) * (abs(total) + 1) for _ in range(k - 1)]
    return parts + [total - sum(parts)]


def with_init(t, rng: random.Random | None, forced_v: float | None, forced_i: float | None):
    """Consistent initial values: a capacitor-only path with a forced voltage (the source's, or a
    sibling's) shares it out, a cut of inductors with a forced current likewise; free values are
    random (rng) or zero (rng None)."""

    def free(scale):
        return rng.uniform(-scale, scale) if rng is not None else 0.0

    def vpass(t, forced):
        if isinstance(t, El):
            if t.kind == "C":
                return replace(t, init=forced if forced is not None else free(2.0))
            return t
        if t.op == "P":
            if forced is None and has_cpath(t):
                forced = free(2.0)
            return Comp("P", tuple(vpass(c, forced if has_cpath(c) else None) for c in t.children))
        if forced is None:
            return Comp("S", tuple(vpass(c, None) for c in t.children))
        parts = _split(forced, len(t.children), rng) if rng is not None else \
            [forced / len(t.children)] * len(t.children)
        return Comp("S", tuple(vpass(c, x) for c, x in zip(t.children, parts)))

    def ipass(t, forced):
        if isinstance(t, El):
            if t.kind == "L":
                return replace(t, init=forced if forced is not None else free(0.5))
            return t
        if t.op == "S":
            if forced is None and has_lcut(t):
                forced = free(0.5)
            return Comp("S", tuple(ipass(c, forced if has_lcut(c) else None) for c in t.children))
        if forced is None:
            return Comp("P", tuple(ipass(c, None) for c in t.children))
        parts = _split(forced, len(t.children), rng) if rng is not None else \
            [forced / len(t.children)] * len(t.children)
        return Comp("P", tuple(ipass(c, x) for c, x in zip(t.children, parts)))

    return ipass(vpass(t, forced_v), forced_i)


def scrambled(t, rng: random.Random):
    """Every capacitor and inductor at a random initial value, whatever ties them."""
    if isinstance(t, El):
        if t.kind == "C":
            return replace(t, init=rng.uniform(-2, 2))
        return replace(t, init=rng.uniform(-0.5, 0.5)) if t.kind == "L" else t
    return Comp(t.op, tuple(scrambled(c, rng) for c in t.children))


def initialised(tree, drv: Driver, rng: random.Random | None, inconsistent: bool = False):
    if inconsistent:
        return scrambled(tree, rng or random.Random(0))
    if drv.kind == "V":
        v = drv.amp * math.sin(drv.phase)
        return with_init(tree, rng, v if has_cpath(tree) else None, None)
    return with_init(tree, rng, None, drv.amp if has_lcut(tree) else None)


def _combine(op: str, kind: str, group: list[El]) -> El:
    vals = [g.value for g in group]
    if kind == "R":
        return El("R", sum(vals) if op == "S" else 1 / sum(1 / x for x in vals))
    if (kind, op) in (("L", "S"), ("C", "P")):
        # tied: one current (voltage); declared values that disagree share their flux (charge),
        # the rule of issue 14's projection (and of an impulsive connection)
        return El(kind, sum(vals), sum(g.value * g.init for g in group) / sum(vals))
    return El(kind, 1 / sum(1 / x for x in vals), sum(g.init for g in group))  # L parallel, C series


def reduce_tree(t):
    """Combine the R, L, C siblings of each series and parallel node, bottom-up."""
    if isinstance(t, El):
        return t
    kids = []
    for c in t.children:
        r = reduce_tree(c)
        if isinstance(r, Comp) and r.op == t.op:
            kids.extend(r.children)
        else:
            kids.append(r)
    merged = []
    for kind in "RLC":
        group = [k for k in kids if isinstance(k, El) and k.kind == kind]
        if group:
            merged.append(group[0] if len(group) == 1 else _combine(t.op, kind, group))
    kids = merged + [k for k in kids if not (isinstance(k, El) and k.kind in "RLC")]
    return kids[0] if len(kids) == 1 else Comp(t.op, tuple(kids))


def strip_across_source(red, drv: Driver):
    """The reduced tree without what the source fixes: a capacitor straight across the voltage
    source (returned, its current is C·dV/dt) or an inductor in series with the current source
    (its voltage is L·dI/dt = 0). The tree may become None (nothing left across the source)."""
    if drv.kind == "V":
        if isinstance(red, El) and red.kind == "C":
            return None, red.value
        if isinstance(red, Comp) and red.op == "P":
            cs = [k for k in red.children if isinstance(k, El) and k.kind == "C"]
            if cs:
                rest = [k for k in red.children if k is not cs[0]]
                return (rest[0] if len(rest) == 1 else Comp("P", tuple(rest))), cs[0].value
    elif isinstance(red, Comp) and red.op == "S":
        rest = [k for k in red.children if not (isinstance(k, El) and k.kind == "L")]
        if len(rest) < len(red.children):
            return (rest[0] if len(rest) == 1 else Comp("S", tuple(rest))), 0.0
    return red, 0.0


HEADER = "".join(f'.include "{lib}.cir"\n' for lib in ("electrical", "rotational", "mechanics", "signals"))


def emit_electrical(tree, drv: Driver) -> tuple[str, list[tuple[str, str, str]]]:
    """The netlist of ``tree`` between ``top`` and ground driven by ``drv``, and its graph (kind,
    node, node) per branch."""
    lines = [HEADER.rstrip("\n"), "G0 gnd ground"]
    edges: list[tuple[str, str, str]] = []
    count: dict[str, int] = {}
    nodes = [0]

    def name(kind):
        count[kind] = count.get(kind, 0) + 1
        return f"{kind}{count[kind]}"

    def node():
        nodes[0] += 1
        return f"n{nodes[0]}"

    if drv.kind == "V":
        lines.append(f"VS top gnd vsine VO=0 VA={fmt(drv.amp)} f={fmt(drv.f)} phase={fmt(drv.phase)}")
        edges.append(("V", "top", "gnd"))
    else:
        lines.append(f"IS gnd top isource I={fmt(drv.amp)}")
        edges.append(("I", "gnd", "top"))

    def place(t, p, n):
        if isinstance(t, El):
            nm = name(t.kind)
            edges.append((t.kind, p, n))
            if t.kind == "R":
                lines.append(f"{nm} {p} {n} resistor R={fmt(t.value)}")
            elif t.kind == "L":
                lines.append(f"{nm} {p} {n} inductor L={fmt(t.value)} i0={fmt(t.init)}")
            elif t.kind == "C":
                lines.append(f"{nm} {p} {n} capacitor C={fmt(t.value)} v0={fmt(t.init)}")
            elif t.kind == "V":
                lines.append(f"X{nm} {p} {n} vsine VA={fmt(t.value)} f={fmt(drv.f)}")
            else:
                lines.append(f"X{nm} {p} {n} isource I={fmt(t.value)}")
            return
        if t.op == "P":
            for c in t.children:
                place(c, p, n)
            return
        a = p
        for k, c in enumerate(t.children):
            b = n if k == len(t.children) - 1 else node()
            place(c, a, b)
            a = b

    if tree is not None:
        place(tree, "top", "gnd")
    lines += [".output i = VS.p.i" if drv.kind == "V" else ".output i = IS.p.i",
              ".output v = top.v", f".tran step={fmt(EL_STEP)} stop={fmt(STEPS * EL_STEP)}"]
    return "\n".join(lines) + "\n", edges


class _Ranks:
    """Union-find: rank(S) = number of nodes less number of components of the edges S."""

    def __init__(self, edges):
        self.parent: dict[str, str] = {}
        self.rank = 0
        for _, a, b in edges:
            ra, rb = self.find(a), self.find(b)
            if ra != rb:
                self.parent[ra] = rb
                self.rank += 1

    def find(self, x):
        self.parent.setdefault(x, x)
        while self.parent[x] != x:
            self.parent[x] = self.parent[self.parent[x]]
            x = self.parent[x]
        return x


def rank(edges) -> int:
    return _Ranks(edges).rank


def electrical_states(edges) -> int:
    """n_C + n_L less the independent C-V loops (beyond V-only ones) and L-I cut-sets (beyond
    I-only ones): the order of a linear RLC network for generic values."""
    def of(kinds):
        return [e for e in edges if e[0] in kinds]

    def loops(kinds):
        sub = of(kinds)
        return len(sub) - rank(sub)

    def cuts(kinds):
        return rank(edges) - rank([e for e in edges if e[0] not in kinds])

    n = len(of("C")) + len(of("L"))
    return n - (loops("CV") - loops("V")) - (cuts("LI") - cuts("I"))


# =============================================================================================
# rotational trees

@dataclass(frozen=True)
class Shaft:
    loads: tuple         # (kind, value[, w0]): "J" inertia (w0: its own initial speed, else the
                         # driver's through the ratios), "B" damper, "W" speed source (singular)
    gears: tuple = ()    # (N, eta, Shaft): a gear from this shaft (a) to the child (b), a.w = N·b.w


@dataclass(frozen=True)
class RDriver:
    kind: str            # "T" constant torque, "TS" sine torque, "W" speed source
    amp: float
    w0: float = 0.0      # speed of the root shaft at t = 0 (W for a speed source)
    f: float = 2.0


RO_VALUES = {"J": (0.01, 0.05, 0.2, 1.0), "B": (0.05, 0.2, 1.0, 3.0)}
RATIOS = (0.5, 2.0, 3.5, 10.0)
RO_STEP = 1e-3


def walk(shaft: Shaft, ratio=1.0, eta=1.0):
    """(shaft, speed ratio root/shaft, product of the efficiencies from the root)."""
    yield shaft, ratio, eta
    for N, e, child in shaft.gears:
        yield from walk(child, ratio * N, eta * e)


def reduce_shaft(root: Shaft, drv: RDriver) -> Shaft:
    """One inertia and one damper on the root; declared speeds that disagree share their
    momentum (through the ratios: minimise Σ J·(w - w0)² with w = w_root/r)."""
    J = sum(ld[1] / (r * r * e) for s, r, e in walk(root) for ld in s.loads if ld[0] == "J")
    B = sum(ld[1] / (r * r * e) for s, r, e in walk(root) for ld in s.loads if ld[0] == "B")
    loads = []
    if J > 0 and drv.kind != "W":
        own = [(ld[1], r, ld[2]) for s, r, _ in walk(root) for ld in s.loads if ld[0] == "J" and len(ld) > 2]
        if own:
            w0 = sum(j * w / r for j, r, w in own) / sum(j / (r * r) for j, r, _ in own)
            loads.append(("J", J, w0))
        else:
            loads.append(("J", J))
    if B > 0:
        loads.append(("B", B))
    return Shaft(tuple(loads))


def rotational_states(root: Shaft, drv: RDriver) -> int:
    if drv.kind == "W":
        return 0
    return int(any(ld[0] == "J" for s, _, _ in walk(root) for ld in s.loads))


def emit_rotational(root: Shaft, drv: RDriver) -> str:
    lines = [HEADER.rstrip("\n")]
    count: dict[str, int] = {}
    shafts = [0]

    def name(kind):
        count[kind] = count.get(kind, 0) + 1
        return f"{kind}{count[kind]}"

    if drv.kind == "T":
        lines.append(f"DRV s0 torque_source T={fmt(drv.amp)}")
    elif drv.kind == "TS":
        lines += [f"SIG tsig signal_sine amp={fmt(drv.amp)} f={fmt(drv.f)}", "DRV s0 tsig torque_signal"]
    else:
        lines.append(f"DRV s0 speed_source W={fmt(drv.amp)}")

    def place(shaft: Shaft, node: str, ratio: float):
        for kind, v, *own in shaft.loads:
            if kind == "J":
                w0 = own[0] if own else drv.w0 / ratio
                lines.append(f"{name('J')} {node} inertia J={fmt(v)} w0={fmt(w0)}")
            elif kind == "B":
                lines.append(f"{name('B')} {node} damper B={fmt(v)}")
            else:
                lines.append(f"{name('W')} {node} speed_source W={fmt(v)}")
        for N, eta, child in shaft.gears:
            shafts[0] += 1
            sub = f"s{shafts[0]}"
            lines.append(f"{name('X')} {node} {sub} gear N={fmt(N)} eta={fmt(eta)}")
            place(child, sub, ratio * N)

    place(root, "s0", 1.0)
    lines += [".output w = s0.w", ".output tau = DRV.flange.tau",
              f".tran step={fmt(RO_STEP)} stop={fmt(STEPS * RO_STEP)}"]
    return "\n".join(lines) + "\n"


# =============================================================================================
# running and comparing

def run(text: str, step: float, expect_states: int | None, warn: bool | None = False):
    """Build (check the number of states and, unless warn is None, whether the user is warned of
    tied initial values that disagree) and simulate."""
    net = compile_text(text)
    sysm = build_system(net, backend="numpy")
    n_states = int(sysm.layout.is_state.sum())
    if expect_states is not None:
        assert n_states == expect_states, \
            f"{n_states} states, expected {expect_states}:\n{text}"
    if warn is not None:
        assert bool(sysm.diagnostics.warnings) == warn, \
            f"warnings {list(sysm.diagnostics.warnings)}, expected {'some' if warn else 'none'}:\n{text}"
    res = simulate(net, options=run_options(net, step=step, stop=STEPS * step, interval=step,
                                            backend="numpy"), system=sysm)
    assert res.meta.get("complete", True), res.meta
    if warn is not None:
        assert list(res.meta.get("warnings", [])) == list(sysm.diagnostics.warnings), res.meta
    return res


def mismatches(a, b, cols, extra_tol=None) -> list[str]:
    """Columns of results a and b farther apart than REL_TOL of their peak (plus extra_tol)."""
    out = []
    assert np.allclose(a["time"], b["time"], rtol=0, atol=1e-12)
    for c in cols:
        x, y = np.asarray(a[c]), np.asarray(b[c])
        peak = max(float(np.max(np.abs(x))), float(np.max(np.abs(y))))
        tol = REL_TOL * peak + 1e-12 + (extra_tol or {}).get(c, 0.0)
        err = float(np.max(np.abs(x - y)))
        if not err <= tol:
            k = int(np.argmax(np.abs(x - y)))
            out.append(f"{c}: max |diff| {err:.3g} > tol {tol:.3g} (peak {peak:.3g}) at "
                       f"t = {a['time'][k]:.6g}: {x[k]:.12g} vs {y[k]:.12g}")
    return out


@dataclass(frozen=True)
class ElCase:
    tree: object
    drv: Driver
    seed: int | None = None      # random initial values (None: zero)
    inconsistent: bool = False   # random initial values that disregard the ties (projected)


def electrical_report(case: ElCase, perturb: tuple[str, float] | None = None
                      ) -> tuple[list[str], str, str]:
    """Run the composition and its reduced equivalent; the mismatches (and both netlists).
    ``perturb`` = (kind, factor) multiplies the value of the reduced net's first element of that
    kind, or of the capacitor taken off the source (a check of the check)."""
    rng = random.Random(case.seed) if case.seed is not None else None
    tree = initialised(case.tree, case.drv, rng, case.inconsistent)
    red, c_across = strip_across_source(reduce_tree(tree), case.drv)
    if perturb is not None:
        kind, factor = perturb
        if kind == "C" and c_across:
            c_across *= factor
        else:
            first = next(x for x in leaves(red) if x.kind == kind)
            red = _replace_leaf(red, first, replace(first, value=first.value * factor))
    text_o, edges_o = emit_electrical(tree, case.drv)
    text_r, edges_r = emit_electrical(red, case.drv)
    n_o = electrical_states(edges_o)
    tied = n_o < sum(1 for e in edges_o if e[0] in "LC")
    res_o = run(text_o, EL_STEP, n_o, warn=case.inconsistent and tied)
    res_r = run(text_r, EL_STEP, electrical_states(edges_r), warn=None)
    extra = {}
    if c_across:
        w = 2 * math.pi * case.drv.f
        t = res_r["time"]
        # the source delivers C·dV/dt: its current into p is minus that
        res_r = {"time": t, "v": res_r["v"],
                 "i": res_r["i"] - c_across * case.drv.amp * w * np.cos(w * t + case.drv.phase)}
        extra["i"] = c_across * abs(case.drv.amp) * w * (w * EL_STEP) ** 2 / 6 * 1.5
    return mismatches(res_o, res_r, ("i", "v"), extra), text_o, text_r


def _replace_leaf(t, old, new):
    if t is old:
        return new
    if isinstance(t, El):
        return t
    return Comp(t.op, tuple(_replace_leaf(c, old, new) for c in t.children))


@dataclass(frozen=True)
class RoCase:
    root: Shaft
    drv: RDriver


def rotational_report(case: RoCase, perturb: float = 1.0) -> tuple[list[str], str, str]:
    """As electrical_report; ``perturb`` multiplies the reduced net's first load (its inertia)."""
    red = reduce_shaft(case.root, case.drv)
    if perturb != 1.0:
        (k, v, *own), *rest = red.loads
        red = Shaft(((k, v * perturb, *own), *rest))
    text_o = emit_rotational(case.root, case.drv)
    text_r = emit_rotational(red, case.drv)
    n_o = rotational_states(case.root, case.drv)
    n_j = sum(1 for s, _, _ in walk(case.root) for ld in s.loads if ld[0] == "J")
    scrambled = any(len(ld) > 2 for s, _, _ in walk(case.root) for ld in s.loads)
    res_o = run(text_o, RO_STEP, n_o, warn=scrambled and n_j > n_o)
    res_r = run(text_r, RO_STEP, rotational_states(red, case.drv), warn=None)
    return mismatches(res_o, res_r, ("w", "tau")), text_o, text_r


def check_regular(report) -> None:
    bad, text_o, text_r = report
    assert not bad, "\n".join(bad) + f"\n--- composition:\n{text_o}--- reduced:\n{text_r}"


def check_singular(text: str) -> None:
    try:
        net = compile_text(text)
        sysm = build_system(net, backend="numpy")
        simulate(net, options=run_options(net, step=1e-6, stop=10e-6, backend="numpy"), system=sysm)
    except ModelError as err:
        msg = err.render()
        assert "numerically dependent" not in msg, f"not a structural error:\n{msg}\n---\n{text}"
        # and not some other error of the netlist (a typo of this generator's)
        assert re.search(r"determine|singular|relation", msg), f"not a structural error:\n{msg}\n---\n{text}"
        return
    pytest.fail(f"a singular composition ran:\n{text}")


# =============================================================================================
# strategies

el_leaf = st.builds(lambda k, i: El(k, EL_VALUES[k][i]), st.sampled_from("RLC"), st.integers(0, 4))
el_tree = st.recursive(el_leaf, lambda kids: st.builds(lambda op, cs: Comp(op, tuple(cs)),
                                                       st.sampled_from("SP"),
                                                       st.lists(kids, min_size=2, max_size=3)),
                       max_leaves=7)


@st.composite
def el_drivers(draw):
    if draw(st.booleans()):
        return Driver("V", draw(st.sampled_from((1.0, 5.0, -3.0))), draw(st.sampled_from((0.0, 0.0, 0.7))))
    return Driver("I", draw(st.sampled_from((1.0, 0.2, -0.5))))


@st.composite
def el_cases(draw):
    tree = draw(el_tree)
    load = draw(st.sampled_from(("none", "none", "shunt", "series", "floating")))
    r = st.sampled_from(EL_VALUES["R"])
    if load == "shunt":
        tree = Comp("P", (tree, El("R", draw(r))))
    elif load == "series":
        tree = Comp("S", (El("R", draw(r)), tree))
    elif load == "floating":       # between two resistors: neither terminal of the tree grounded
        tree = Comp("S", (El("R", draw(r)), tree, El("R", draw(r))))
    init = draw(st.sampled_from(("zero", "consistent", "consistent", "inconsistent")))
    seed = None if init == "zero" else draw(st.integers(0, 2**16))
    return ElCase(tree, draw(el_drivers()), seed, init == "inconsistent")


def subtrees(t, path=()):
    yield path, t
    if isinstance(t, Comp):
        for k, c in enumerate(t.children):
            yield from subtrees(c, path + (k,))


def at(t, path, new):
    if not path:
        return new
    kids = list(t.children)
    kids[path[0]] = at(kids[path[0]], path[1:], new)
    return Comp(t.op, tuple(kids))


@st.composite
def el_singular(draw):
    """A regular composition with a defect that no reduction can mend."""
    case = draw(el_cases())
    tree = case.tree
    defect = draw(st.sampled_from(("vloop", "vloop3", "iseries", "icut")))
    if defect == "vloop":      # a second voltage source across the driving one
        return ElCase(Comp("P", (tree, El("V", 2.0))), Driver("V", 1.0))
    if defect == "vloop3":     # two voltage sources in series across the driving one
        return ElCase(Comp("P", (tree, Comp("S", (El("V", 1.0), El("V", 0.5))))), Driver("V", 1.0))
    if defect == "iseries":    # a current source in series with the driving one
        return ElCase(Comp("S", (tree, El("I", 0.3))), Driver("I", 1.0))
    # two current sources in series around some subtree, whatever drives the whole
    paths = [p for p, _ in subtrees(tree)]
    path = paths[draw(st.integers(0, len(paths) - 1))]
    sub = dict(subtrees(tree))[path]
    return ElCase(at(tree, path, Comp("S", (El("I", 0.3), sub, El("I", 0.7)))), case.drv)


ro_load = st.tuples(st.sampled_from("JB"), st.integers(0, 3)).map(lambda p: (p[0], RO_VALUES[p[0]][p[1]]))
ro_loads = st.lists(ro_load, max_size=3).map(tuple)


@st.composite
def ro_cases(draw, singular: bool = False):
    lossy = draw(st.booleans())          # eta = 0.9 gears: constant positive torque from rest

    def extend(kids):
        gear = st.tuples(st.sampled_from(RATIOS), st.sampled_from((1.0, 0.9) if lossy else (1.0,)), kids)
        return st.builds(Shaft, ro_loads, st.lists(gear, min_size=1, max_size=2).map(tuple))

    root = draw(st.recursive(st.builds(Shaft, ro_loads), extend, max_leaves=5))
    if lossy:
        drv = RDriver("T", draw(st.sampled_from((1.0, 0.3))), 0.0)
    else:
        kind = draw(st.sampled_from(("T", "TS", "W")))
        amp = draw(st.sampled_from((1.0, -2.0, 0.5)))
        w0 = amp if kind == "W" else draw(st.sampled_from((0.0, 3.0, -1.0)))
        drv = RDriver(kind, amp, w0)
    has_load = any(ld[0] in "JB" for s, _, _ in walk(root) for ld in s.loads)
    if singular:
        shafts = list(walk(root))
        target = shafts[draw(st.integers(0, len(shafts) - 1))][0]
        if drv.kind == "W" or draw(st.booleans()):   # a second speed source somewhere on the tree
            drv = RDriver("W", 1.0, 1.0)
            root = _add_load(root, target, ("W", draw(st.sampled_from((1.0, 2.0)))))
        else:                                        # a torque on nothing: the speed is free
            root = _strip(root)
            drv = RDriver("T", 1.0, 0.0)
        return RoCase(root, drv)
    if not has_load and drv.kind != "W":
        root = Shaft(root.loads + (("B", 1.0),), root.gears)   # a torque needs something to drive
    if lossy:
        # the reduced lossy gear holds while the power flows from the driver (from rest, w and
        # dw/dt >= 0): the trapezoidal rule keeps w monotone only for J/B > h/2, else it rings
        # and the gears' efficiency branches switch (a real difference, not the reduction's)
        red = dict((ld[0], ld[1]) for ld in reduce_shaft(root, drv).loads)
        if 0 < red.get("J", 0) < 2 * RO_STEP * red.get("B", 0):
            root = Shaft(root.loads + (("J", 2 * RO_STEP * red["B"]),), root.gears)
    if not lossy and draw(st.booleans()):      # declared speeds that disregard the gears
        rng = random.Random(draw(st.integers(0, 2**16)))
        root = _scramble(root, rng)
    return RoCase(root, drv)


def _scramble(shaft: Shaft, rng: random.Random) -> Shaft:
    loads = tuple((k, v, rng.uniform(-3, 3)) if k == "J" else (k, v) for k, v in shaft.loads)
    return Shaft(loads, tuple((N, e, _scramble(c, rng)) for N, e, c in shaft.gears))


def _add_load(shaft: Shaft, target: Shaft, load) -> Shaft:
    if shaft is target:
        return Shaft(shaft.loads + (load,), shaft.gears)
    return Shaft(shaft.loads, tuple((N, e, _add_load(c, target, load)) for N, e, c in shaft.gears))


def _strip(shaft: Shaft) -> Shaft:
    return Shaft((), tuple((N, e, _strip(c)) for N, e, c in shaft.gears))


# =============================================================================================
# named cases (the list) and the tests

P, S = "P", "S"


def R(x):
    return El("R", x)


def L(x):
    return El("L", x)


def C(x):
    return El("C", x)


NAMED_EL = {
    "series_rc": ElCase(Comp(S, (R(10), C(1e-5))), Driver("V", 1.0)),
    "parallel_rl": ElCase(Comp(S, (R(4.7), Comp(P, (R(10), L(1e-3))))), Driver("V", 1.0)),
    "stores_apart": ElCase(Comp(S, (R(2.2), Comp(P, (C(1e-5), Comp(S, (R(4.7), L(1e-3))))))),
                           Driver("I", 1.0), seed=1),
    "series_c_no_loop": ElCase(Comp(S, (R(10), C(1e-5), C(2.2e-5))), Driver("V", 1.0), seed=2),
    "parallel_l_no_cut": ElCase(Comp(P, (R(10), L(1e-3), L(2.2e-4))), Driver("V", 1.0), seed=3),
    "dc_link_parallel_c": ElCase(Comp(S, (R(1), Comp(P, (C(2.2e-5), C(1e-6))))), Driver("V", 5.0), seed=4),
    "series_l": ElCase(Comp(S, (R(10), L(1e-3), L(2.2e-4))), Driver("V", 1.0), seed=5),
    "c_across_v": ElCase(C(1e-5), Driver("V", 1.0, 0.7)),
    "c_across_v_with_load": ElCase(Comp(P, (C(1e-5), Comp(S, (R(10), L(1e-3))))), Driver("V", 1.0, 0.7),
                                   seed=6),
    "series_c_across_v": ElCase(Comp(S, (C(1e-5), C(2.2e-6))), Driver("V", 1.0, 0.7), seed=7),
    "l_in_series_with_i": ElCase(Comp(S, (L(1e-3), Comp(P, (R(10), C(1e-5))))), Driver("I", 1.0), seed=8),
    "parallel_l_on_i": ElCase(Comp(P, (L(1e-3), L(2.2e-4))), Driver("I", 1.0), seed=9),
    "parallel_c_charge_shared": ElCase(Comp(S, (R(1), Comp(P, (C(2.2e-5), C(1e-6),
                                                               Comp(S, (C(4.7e-6), C(1e-5))))))),
                                       Driver("V", 1.0), seed=10, inconsistent=True),
    "series_l_flux_shared": ElCase(Comp(S, (R(10), L(1e-3), L(2.2e-4), Comp(P, (R(4.7), C(1e-5))))),
                                   Driver("V", 1.0), seed=11, inconsistent=True),
    # the tie L1.i = L2.i is the sum of the two junctions around the R-C block (no single relation)
    "series_l_apart": ElCase(Comp(S, (R(10), L(1e-3), Comp(P, (R(4.7), C(1e-5))), L(2.2e-4))),
                             Driver("V", 1.0)),
    # C1.v = C2.v is the difference of their two voltage relations (neither node is grounded)
    "floating_parallel_c": ElCase(Comp(S, (R(2.2), Comp(P, (C(1e-5), C(2.2e-5))), R(4.7))), Driver("V", 1.0)),
    # L.i = I through two resistors in parallel (the sum of two junctions)
    "l_behind_parallel_r_on_i": ElCase(Comp(S, (Comp(P, (R(2.2), R(2.2))), L(1e-4), R(1))), Driver("I", 0.2)),
}

NAMED_RO = {
    "inertia_and_damper": RoCase(Shaft((("J", 0.05), ("B", 0.2))), RDriver("T", 1.0)),
    "two_inertias_one_shaft": RoCase(Shaft((("J", 0.05), ("J", 0.2), ("B", 0.2))), RDriver("T", 1.0)),
    "inertia_each_side_of_gear": RoCase(Shaft((("J", 0.05),), ((3.5, 1.0, Shaft((("J", 1.0), ("B", 1.0)))),)),
                                        RDriver("TS", 1.0, 2.0)),
    "lossy_gear_both_sides": RoCase(Shaft((("J", 0.05),), ((2.0, 0.9, Shaft((("J", 0.2), ("B", 0.2)))),)),
                                    RDriver("T", 1.0)),
    "gear_chain": RoCase(Shaft((("J", 0.01),), ((2.0, 1.0, Shaft((("J", 0.05),), ((3.5, 1.0, Shaft(
        (("J", 0.2), ("B", 1.0)))),))),)), RDriver("T", 1.0, 1.0)),
    "inertia_on_speed_source": RoCase(Shaft((("J", 0.2), ("B", 0.2))), RDriver("W", 2.0, 2.0)),
    "gear_momentum_shared": RoCase(Shaft((("J", 0.05, 1.0),),
                                         ((3.5, 1.0, Shaft((("J", 1.0, -2.0), ("B", 1.0)))),)),
                                   RDriver("T", 1.0)),
}

NAMED_SINGULAR = {
    "two_voltage_sources": ElCase(Comp(P, (R(10), El("V", 2.0))), Driver("V", 1.0)),
    "current_sources_in_series": ElCase(Comp(S, (R(10), El("I", 0.3))), Driver("I", 1.0)),
    # the same cut of current sources around two resistors in parallel (the node voltages then
    # enter only as differences: no single relation is short of a place)
    "current_sources_around_parallel_r": ElCase(Comp(S, (Comp(P, (R(1), R(2.2))), El("I", 0.3))),
                                                Driver("I", 1.0)),
    "two_speed_sources": RoCase(Shaft((("J", 0.2), ("W", 1.0))), RDriver("W", 1.0, 1.0)),
    "torque_on_nothing": RoCase(Shaft((), ((2.0, 1.0, Shaft(())),)), RDriver("T", 1.0)),
    "torque_on_nothing_lossy_gear": RoCase(Shaft((), ((2.0, 0.9, Shaft(())),)), RDriver("T", 1.0)),
}


def singular_text(case) -> str:
    if isinstance(case, ElCase):
        return emit_electrical(case.tree, case.drv)[0]
    return emit_rotational(case.root, case.drv)


@pytest.mark.parametrize("name", sorted(NAMED_EL))
def test_named_electrical(name):
    check_regular(electrical_report(NAMED_EL[name]))


@pytest.mark.parametrize("c1, c2", [(1e-6, 1e-6), (4.7e-6, 1e-5), (1e-5, 2.2e-5)])
@pytest.mark.parametrize("r1, r2", [(r1, r2) for r1 in (1.0, 2.2, 10.0) for r2 in (1.0, 4.7, 47.0)])
def test_floating_parallel_c_whatever_the_values(r1, r2, c1, c2):
    """The hidden tie of two capacitors in parallel between two ungrounded nodes, on a grid of
    values (at 1dd6482 it was found for 4 of these 27 and refused as singular for the others)."""
    check_regular(electrical_report(ElCase(Comp(S, (R(r1), Comp(P, (C(c1), C(c2))), R(r2))),
                                           Driver("V", 1.0))))


@pytest.mark.parametrize("r1, r2", [(r1, r2) for r1 in (1.0, 2.2, 4.7, 47.0) for r2 in (1.0, 2.2, 4.7, 47.0)])
def test_current_sources_in_series_around_parallel_r_whatever_the_values(r1, r2):
    """A cut of two current sources around two resistors in parallel, on a grid of values (at
    8fa7ff2-8fe9c68, R = 2.2 and 4.7 ran to completion with node voltages of -6.3e15 V)."""
    check_singular(singular_text(ElCase(Comp(S, (Comp(P, (R(r1), R(r2))), El("I", 0.3))),
                                        Driver("I", 1.0))))


@pytest.mark.parametrize("name", sorted(NAMED_RO))
def test_named_rotational(name):
    check_regular(rotational_report(NAMED_RO[name]))


@pytest.mark.parametrize("name", sorted(NAMED_SINGULAR))
def test_named_singular(name):
    check_singular(singular_text(NAMED_SINGULAR[name]))


@pytest.mark.parametrize("name, kind", [("series_rc", "C"), ("dc_link_parallel_c", "C"), ("series_l", "L"),
                                        ("parallel_l_no_cut", "L"), ("series_c_no_loop", "C"),
                                        ("c_across_v_with_load", "C")])
def test_perturbed_electrical_equivalent_is_caught(name, kind):
    """The check can fail: the reduced net with its merged element 1e-3 off disagrees."""
    bad, _, _ = electrical_report(NAMED_EL[name], perturb=(kind, 1.001))
    assert bad


@pytest.mark.parametrize("name", ["two_inertias_one_shaft", "inertia_each_side_of_gear",
                                  "lossy_gear_both_sides"])
def test_perturbed_rotational_equivalent_is_caught(name):
    bad, _, _ = rotational_report(NAMED_RO[name], perturb=1.001)
    assert bad


def test_state_count_formula():
    """The counting rule on small graphs, by hand."""
    assert electrical_states([("V", "t", "g"), ("C", "t", "g")]) == 0
    assert electrical_states([("V", "t", "g"), ("C", "t", "a"), ("C", "a", "g")]) == 1
    assert electrical_states([("V", "t", "g"), ("R", "t", "a"), ("C", "a", "g"), ("C", "a", "g")]) == 1
    assert electrical_states([("I", "g", "t"), ("L", "t", "g")]) == 0
    assert electrical_states([("I", "g", "t"), ("L", "t", "g"), ("L", "t", "g")]) == 1
    assert electrical_states([("V", "t", "g"), ("R", "t", "a"), ("L", "a", "b"), ("L", "b", "g")]) == 1
    assert electrical_states([("V", "t", "g"), ("L", "t", "g"), ("L", "t", "g")]) == 2


@examples(150)
@given(el_cases())
def test_electrical_compositions_agree_with_reduced(case):
    check_regular(electrical_report(case))


@examples(60)
@given(ro_cases())
def test_rotational_compositions_agree_with_reduced(case):
    check_regular(rotational_report(case))


@examples(40)
@given(el_singular())
def test_singular_electrical_compositions_fail_structurally(case):
    check_singular(singular_text(case))


@examples(25)
@given(ro_cases(singular=True))
def test_singular_rotational_compositions_fail_structurally(case):
    check_singular(singular_text(case))
