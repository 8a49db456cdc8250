"""Sub-steps inside a grid step when its Newton fails (issue 18; eleves_cir/stepping/solver.py,
_Run._to_grid, and the kernel's twin, kernel.SUBSTEP_HALVINGS), and the kernel's failed
initialisations after a firing handed to the robust path (KernelStatus.INIT_FAILED).

- A 10 V step at t = 0 through R = 1 kohm into C = 10 nF, across Rs = 10 kohm in series with a
  diode written as an exponential law, at a 10 us step (about the time constant C·(R || Rs)):
  the first step's Newton overshoots to exp(3.3 V / Vt) and does not converge (before the
  sub-steps: "Newton did not converge at t = 1e-05 s" on the reference, a derivative that is not
  a number in the kernel); in sub-steps of h/8 it does. Both backends: the run completes on the
  grid, one grid step sub-stepped in 8 sub-steps; at t = h the point is the one the run at the
  step h/8 reaches in its own 8 steps (the same trapezoidal equations: within 1e-9, measured
  2e-16 and 4e-11), within 2e-3 of the exact solution (measured 7.6e-4: a 1.25 us trapezoidal
  step); the whole run within 0.2 V of it (measured 0.131 V at t = 2h: the trapezoidal rule at a
  step of about the time constant, as the run at h/8 shows it falls to 4.6 mV) and the steady
  state to 1e-9. The exact solution: the ODE of the capacitor's voltage, the diode's node solved
  by root finding at each evaluation, integrated by DOP853 to 1e-12.
- A relation without a real solution after t = 15 us (y² + y + 1 = 0): every sub-step down to
  h/1024 fails, and the run error says so (both backends).
- A diode whose series resistance falls from 1 Mohm to 1 kohm at 35 us (within a step) or 30 us
  (on a grid point): plain Newton does not solve the re-initialisation after the firing; the
  kernel hands it to damped Newton (before: "Newton did not converge at t = 3.5e-05 s"), and the
  diode's voltage is the root of its law to 1e-9, the same on both backends.
- A firing within a sub-stepped step (the source's resistance changes at 3.3 us): located in its
  sub-step, the same as the run at h/8 at t = h to 1e-9.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.integrate import solve_ivp
from scipy.optimize import brentq

from eleves_cir.compiler.passes import compile_file
from eleves_cir.errors import RunError
from eleves_cir.stepping.solver import run_options, simulate

BACKENDS = ["numpy", "numba", "auto"]  # auto: the native loop where it steps the net

DIODE = """.component xdiode (p n : electrical)
* Shockley's law without series resistance: i = Is·(exp(v/Vt) - 1).
  .param Is = 1e-14 [A] "saturation current"
  .param Vt = 25.85m [V] "thermal voltage"
  p.i = Is*(exp((p.v - n.v)/Vt) - 1)
  n.i = -p.i
.ends
"""

V, R, RS, C, IS, VT = 10.0, 1e3, 10e3, 10e-9, 1e-14, 25.85e-3
H = 10e-6

STEP_INTO_DIODE = """* a 10 V step at t = 0 through R into C, across Rs in series with an exponential diode
.include "electrical.cir"
.include "switching.cir"
{diode}
V1 in gnd vstep V1=10
{source}
C1 d gnd capacitor C=10n
RS d m resistor R=10k
D1 m gnd xdiode
G0 gnd ground
.output v = d.v
.output vm = m.v
.tran step=10u stop=200u
"""


def _compile(tmp_path, name: str, text: str):
    path = tmp_path / f"{name}.cir"
    path.write_text(text, encoding="utf-8")
    return compile_file(path).net


def _vm(v: float) -> float:
    """The diode's node for the capacitor's voltage v: (v - vm)/Rs = Is·(exp(vm/Vt) - 1)."""
    if v <= 0.0:
        return 0.0
    return brentq(lambda u: (v - u) / RS - IS * np.expm1(min(u / VT, 700.0)), -1.0, v,
                  xtol=1e-15, rtol=1e-15)


@pytest.fixture(scope="module")
def exact():
    """The exact v(t): C·dv/dt = (V - v)/R - (v - vm(v))/Rs, from v(0) = 0."""
    sol = solve_ivp(lambda t, y: [((V - y[0]) / R - (y[0] - _vm(y[0])) / RS) / C], (0.0, 200e-6),
                    [0.0], method="DOP853", rtol=1e-12, atol=1e-14, dense_output=True)
    assert sol.success
    return lambda t: sol.sol(t)[0]


@pytest.fixture(scope="module")
def net(tmp_path_factory):
    return _compile(tmp_path_factory.mktemp("substeps"), "step_into_diode",
                    STEP_INTO_DIODE.format(diode=DIODE, source="R1 in d resistor R=1k"))


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_step_whose_newton_fails_is_taken_in_substeps(net, exact, backend):
    r = simulate(net, options=run_options(net, backend=backend))
    m = r.meta
    assert m["complete"], m.get("error")
    assert m["substepped_steps"] == 1 and m["substeps"] == 8
    assert np.array_equal(r["time"], np.arange(21) * H)  # the samples stay on the grid
    # the run at h/8 takes the sub-steps' own 8 steps to t = h, without sub-steps
    fine = simulate(net, options=run_options(net, step=H / 8, backend=backend))
    assert fine.meta["substeps"] == 0 and fine.meta["substepped_steps"] == 0
    assert fine["time"][8] == pytest.approx(H, rel=1e-12)
    assert r["v"][1] == pytest.approx(fine["v"][8], rel=1e-9)
    assert r["vm"][1] == pytest.approx(fine["vm"][8], rel=1e-7)
    ref = exact(r["time"])
    assert r["v"][1] == pytest.approx(ref[1], rel=2e-3)
    assert np.max(np.abs(r["v"] - ref)) < 0.2
    assert np.max(np.abs(fine["v"] - exact(fine["time"]))) < 0.01
    # the steady state
    v_end = brentq(lambda v: (V - v) / R - (v - _vm(v)) / RS, 5.0, 10.0, xtol=1e-14)
    assert r["v"][-1] == pytest.approx(v_end, rel=1e-9)


NO_SOLUTION = """* y² + y = a(t) = 2 - 3·t/15us: no real solution once a < -1/4, after 11.25 us (a smooth
* crossing, not a breakpoint)
.component nosolution (y : signal out)
  y*y + y = 2 - 3*time/15u
.ends
.include "electrical.cir"
N1 y nosolution
V1 in gnd vsource V=1
R1 in a resistor R=1k
C1 a gnd capacitor C=10n
G0 gnd ground
.output y = y
.output va = a.v
.tran step=10u stop=50u
"""


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_step_that_fails_at_every_substep_is_a_run_error(tmp_path, backend):
    net = _compile(tmp_path, "nosolution", NO_SOLUTION)
    with pytest.raises(RunError) as info:
        simulate(net, options=run_options(net, backend=backend))
    msg = str(info.value.diagnostics[0].message)
    assert "Newton did not converge" in msg
    assert "the step was halved 10 times, to a sub-step of 9.77e-09 s, and that failed too" in msg
    part = info.value.partial
    assert part is not None and not part.meta["complete"]
    assert list(part["time"]) == pytest.approx([0.0, H])  # the samples before the failing step
    assert part["y"][0] == pytest.approx(1.0, rel=1e-9)  # y² + y = 2 at 0
    assert part["y"][-1] == pytest.approx(0.0, abs=1e-9)  # y² + y = 0 at 10 us: from y = 1, 0


FAULT = """* a diode whose series resistance falls from 1 Mohm to 1 kohm at t_fault
.include "electrical.cir"
.include "switching.cir"
{diode}
V1 in gnd vsource V=10
F1 in m fault Rh=1meg Rf=1k t_fault={t_fault}
D1 m gnd xdiode
R2 in a resistor R=1k
C2 a gnd capacitor C=10n
G0 gnd ground
.output vm = m.v
.output va = a.v
.tran step=10u stop=100u
"""


def _diode_node(rs: float) -> float:
    """The diode's voltage behind rs from 10 V: (10 - v)/rs = Is·(exp(v/Vt) - 1)."""
    return brentq(lambda v: (V - v) / rs - IS * np.expm1(v / VT), 0.0, 1.0, xtol=1e-15, rtol=1e-15)


@pytest.mark.parametrize("t_fault", ["35u", "30u"])
def test_a_reinitialisation_newton_does_not_solve_is_handed_to_damped_newton(tmp_path, t_fault):
    net = _compile(tmp_path, "fault", FAULT.format(diode=DIODE, t_fault=t_fault))
    runs = {be: simulate(net, options=run_options(net, backend=be)) for be in BACKENDS}
    tf = float(t_fault[:-1]) * 1e-6
    for be, r in runs.items():
        assert r.meta["complete"], (be, r.meta.get("error"))
        assert r.meta["firings"] == 1
        stages = r.meta["initialisation"]
        assert any(s.startswith(f"t = {tf:.9g} s: damped newton") for s in stages), (be, stages)
        after = r["time"] >= tf
        assert np.allclose(r["vm"][after], _diode_node(1e3), rtol=1e-9, atol=0)
        assert np.allclose(r["vm"][~after], _diode_node(1e6), rtol=1e-9, atol=0)
        assert np.array_equal(r["time"], np.arange(11) * H)
    assert np.allclose(runs["numba"]["vm"], runs["numpy"]["vm"], rtol=1e-9, atol=0)
    assert np.allclose(runs["numba"]["va"], runs["numpy"]["va"], rtol=1e-9, atol=1e-12)


@pytest.mark.parametrize("backend", BACKENDS)
def test_a_firing_within_a_substepped_step_is_located_in_its_substep(tmp_path, backend):
    """The source's resistance falls from 1 kohm to 500 ohm at 3.3 us, within the first grid
    step, which is taken in sub-steps of 1.25 us: the firing is located in the third, the rest
    of that sub-step follows, then the sub-steps on their grid, as the run at h/8 does on its
    own grid (measured: the same point at t = h to 6e-16 and 3e-12)."""
    source = "F1 in d fault Rh=1k Rf=500 t_fault=3.3u"
    net = _compile(tmp_path, "fault_within", STEP_INTO_DIODE.format(diode=DIODE, source=source))
    r = simulate(net, options=run_options(net, backend=backend))
    assert r.meta["complete"], r.meta.get("error")
    assert r.meta["firings"] == 1 and r.meta["events_located"] == 1
    assert r.meta["substepped_steps"] == 1 and r.meta["substeps"] >= 8
    assert np.array_equal(r["time"], np.arange(21) * H)
    fine = simulate(net, options=run_options(net, step=H / 8, backend=backend))
    assert fine.meta["substeps"] == 0
    # the same instants to t = h (0, 1.25, 2.5, 3.3, 3.75, 5, ... us): the same point there
    assert r["v"][1] == pytest.approx(fine["v"][8], rel=1e-9)
    assert r["v"][-1] == pytest.approx(fine["v"][-1], rel=1e-9)
