"""eleves_cir/stepping/numerics.py: the numerics the runs and the analyses share.

The transient's consistent initialisation falls back on damped Newton and the homotopies when its
Newton does not converge (issue 18: a diode written as an exponential law behind a resistor fed
by 5 V failed at t = 0 with "Newton did not converge ... 50 iterations"), on both backends;
source stepping and gmin stepping each reach the same point on their own; nets whose Newton
converges are untouched (their bits: tests/unit/test_backends.py and the paper EV invariant).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.language import expr as E
from eleves_cir.stepping import numerics as N
from eleves_cir.stepping.solver import build_system, run_options, simulate

CIRCUITS = Path(__file__).parent.parent / "validation" / "circuits"
DIODE = CIRCUITS / "op_diode.cir"
VD = 0.6928875986034535  # the diode's voltage (ngspice: 0.6928875985993175)


@pytest.fixture(scope="module")
def net():
    return compile_file(DIODE).net


@pytest.mark.parametrize("backend", ["numpy", "numba"])
def test_the_diode_that_failed_at_t0_now_runs(net, backend):
    r = simulate(net, options=run_options(net, backend=backend))
    assert r.meta["complete"]
    assert r["vd"][0] == pytest.approx(VD, rel=1e-12)
    assert r["vd"][-1] == pytest.approx(VD, rel=1e-12)
    (stage,) = r.meta["initialisation"]
    assert stage.startswith("t = 0 s: damped newton")


def test_plain_newton_fails_and_damped_newton_converges(net):
    s = build_system(net)
    ws = N.Workspace(s)
    act = s.active(s.layout.marking0)
    Ga, Da = N.row_matrices(ws, act)
    res, jac, z0, unpack = N.init_equations(ws, s.matrices.init.copy(), 0.0, Ga, Da, act, True)
    assert N.damped_newton(res, jac, z0, 1e-8, 1e-8, 50, ws, damped=False) is None
    count = [0]
    z = N.damped_newton(res, jac, z0, 1e-8, 1e-8, 50, ws, count)
    assert z is not None and count[0] < 20
    x, xd = unpack(z)
    assert x[s.layout.index["a.v"]] == pytest.approx(VD, rel=1e-12)


@pytest.mark.parametrize("mode", ["init", "dc"])
@pytest.mark.parametrize("stage", ["source", "gmin"])
def test_each_homotopy_reaches_the_point_on_its_own(net, mode, stage):
    values, name, notes, iters = N.homotopy_path(net, None, np.zeros(0), 0.0, mode, {}, 1e-8,
                                                 1e-8, stages=(stage,))
    assert name == f"{stage} stepping", notes
    assert values["a.v"] == pytest.approx(VD, rel=1e-7)
    assert iters > 5


def test_the_augmented_net_holds_lambda_and_gmin(net):
    aug = N.augmented_net(net, homotopy=True)
    s = build_system(aug)
    assert N.check_held(s, (N.LAMBDA, N.GMIN)) == []
    assert {s.layout.transition_names[r] for r in N.hold_rows(s)} == {"@lambda.hold", "@gmin.hold"}
    # every source moved into the nonlinear parts, times @lambda
    assert all(t.source == E.ZERO for t in aug.transitions)
    kcl = {t.name: t for t in aug.transitions}["a.kcl"]
    assert "@gmin" in str(kcl.nonlinear) and "a.v" in str(kcl.nonlinear)


def test_an_injection_is_a_held_place_of_its_own(net):
    inj = N.Injection("V1", "@in.V1", (("V1.e1", 1.0),), "V")
    s = build_system(N.augmented_net(net, injections=[inj]))
    assert N.check_held(s, ["@in.V1"]) == []
    j = s.layout.index["@in.V1"]
    assert s.layout.is_state[j] and np.count_nonzero(s.matrices.D[:, j]) == 1


def test_a_failure_names_what_was_tried(tmp_path):
    """A relation with no real solution at t = 0: the run's error says the fallbacks failed too
    and lists them."""
    p = tmp_path / "bad.cir"
    p.write_text(""".include "electrical.cir"
.component bad (p n : electrical)
  .var x = 1 [1]
  x*x + 1 = p.v - n.v
  p.i = 0
  n.i = 0
.ends
V1 a gnd vsource V=0.5
X1 a gnd bad
G0 gnd ground
.output x = X1.x
.tran step=0.1m stop=1m
""")
    net = compile_file(p).net
    from eleves_cir.errors import RunError
    for backend in ("numpy", "numba"):
        with pytest.raises(RunError) as exc:
            simulate(net, options=run_options(net, backend=backend))
        text = exc.value.render()
        assert "fallbacks failed too" in text and "damped Newton" in text
        assert "source stepping" in text and "gmin stepping" in text
