"""eleves_cir/analyses: the operating point's structure, the linear model's inputs, outputs and
files, the frequency response's sweep and columns, and each bad input's error."""

from __future__ import annotations

import json

import numpy as np
import pytest
import scipy.io

import eleves_cir
from eleves_cir.analyses.ac import ac, frequencies
from eleves_cir.analyses.linearize import linearize, small_signal
from eleves_cir.analyses.op import operating_point
from eleves_cir.compiler.passes import compile_file
from eleves_cir.errors import RunError, UsageError
from eleves_cir.stepping import numerics as N
from eleves_cir.stepping.solver import build_system

from ..conftest import EXAMPLES

RLC = """.include "electrical.cir"
V1 in gnd vsource V=2
R1 in a resistor R=10
L1 a b inductor L=1m
C1 b gnd capacitor C=10u
G0 gnd ground
.output vc = C1.v
.output il = L1.i
.output p = R1.R*L1.i^2
.tran step=1u stop=1m
"""


def compile_text(tmp_path, text, name="c.cir"):
    p = tmp_path / name
    p.write_text(text, encoding="utf-8")
    return compile_file(p).net


# ---------------------------------------------------------------------------------------------
# operating point

def test_op_of_an_rlc_groups_places_by_instance(tmp_path):
    op = operating_point(compile_text(tmp_path, RLC))
    assert op.stage == "newton" and op.held == ()
    assert op["vc"] == pytest.approx(2.0) and op["b.v"] == pytest.approx(2.0)
    assert op["L1.i"] == 0.0
    groups = dict(op.groups_of)
    assert list(groups)[0] == "nodes"
    assert {op.names[i] for i in groups["L1"]} == {"L1.i", "L1.p.i", "L1.n.i"}
    d = json.loads(op.to_json())
    assert d["places"]["C1.v"] == {"value": 2.0, "unit": "V", "group": "C1"}
    assert d["outputs"]["vc"] == 2.0 and d["stage"] == "newton"
    text = op.text()
    assert "C1.v" in text and " V" in text and "-0" not in text


def test_op_at_a_time_takes_the_sources_there(tmp_path):
    net = compile_text(tmp_path, RLC.replace("vsource V=2", "vstep V0=1 V1=3 t0=1m"))
    assert operating_point(net, time=0.0)["vc"] == pytest.approx(1.0)  # V0 before t0
    assert operating_point(net, time=2e-3)["vc"] == pytest.approx(3.0)  # V1 from t0 on


def test_op_overrides(tmp_path):
    op = operating_point(compile_text(tmp_path, RLC), {"V1.V": 5.0})
    assert op["vc"] == pytest.approx(5.0)


FREE = """.include "rotational.cir"
J1 shaft inertia J=0.5 w0=3
T1 shaft torque_source T={T}
.tran step=1m stop=10m
"""


def test_a_free_inertia_under_a_torque_cannot_settle(tmp_path):
    with pytest.raises(RunError) as exc:
        operating_point(compile_text(tmp_path, FREE.format(T=2)))
    text = exc.value.render()
    assert "'J1.w' cannot settle" in text and "der(J1.w) = 4 rad/s/s" in text
    assert "rotational.cir" in text  # the relation's line


def test_a_free_inertia_without_torque_is_held_at_its_speed(tmp_path):
    op = operating_point(compile_text(tmp_path, FREE.format(T=0)))
    assert op.held == ("J1.w",) and op["J1.w"] == 3.0
    assert any("held at the initial value" in n for n in op.notes)


def test_series_capacitors_keep_their_charges(tmp_path):
    net = compile_text(tmp_path, """.include "electrical.cir"
V1 in gnd vsource V=5
C1 in m capacitor C=1u
C2 m gnd capacitor C=2u
G0 gnd ground
.tran step=1u stop=10u
""")
    op = operating_point(net)
    assert op["C1.v"] + op["C2.v"] == pytest.approx(5.0)
    assert len(op.held) == 1


def test_an_integrator_fed_a_constant_cannot_settle(tmp_path):
    net = compile_text(tmp_path, """.include "controls.cir"
.include "signals.cir"
S1 u signal_const value=1
P1 u y pi kp=1 ki=10 kaw=0
.tran step=1m stop=10m
""")
    with pytest.raises(RunError, match=r"'P1.xi' cannot settle: .* der\(P1.xi\) = 10 per second"):
        operating_point(net)


def test_the_transient_from_the_op_stays_there(tmp_path):
    from eleves_cir.stepping.solver import run_options, simulate
    net = compile_text(tmp_path, RLC)
    for backend in ("numpy", "numba"):
        r = simulate(net, options=run_options(net, backend=backend, from_op=1))
        assert np.allclose(r["vc"], 2.0, rtol=0, atol=1e-12) and np.allclose(r["il"], 0, atol=1e-15)
        assert r.meta["initial_point"].startswith("the operating point at t = 0 s")
        r0 = simulate(net, options=run_options(net, backend=backend))
        assert r0["vc"][0] == 0.0 and "initial_point" not in r0.meta


def test_tran_start_op_in_the_netlist(tmp_path):
    from eleves_cir.net import read_net, write_net
    from eleves_cir.stepping.solver import run_options, simulate
    net = compile_text(tmp_path, RLC.replace(".tran step=1u stop=1m", ".tran step=1u stop=1m start=op"))
    text = write_net(net)
    assert "tran | from_op | 1" in text and "tran | start" not in text
    o = run_options(read_net(text, "x.net"))
    assert o.from_op == 1 and o.start == 0.0
    r = simulate(net, options=o)
    assert r["vc"][0] == pytest.approx(2.0)


# ---------------------------------------------------------------------------------------------
# linearize

def test_the_linear_model_and_its_files(tmp_path):
    net = compile_text(tmp_path, RLC)
    m = linearize(net, ["V1"], ["vc", "il", "b.v"])
    assert m.states == ("L1.i", "C1.v") or set(m.states) == {"L1.i", "C1.v"}
    assert m.input_units == ("V",) and m.output_units == ("V", "A", "V")
    s = 2j * np.pi * np.array([10.0, 1e3, 1e5])
    h = m.transfer(s)[:, 0, 0]
    assert np.allclose(h, 1 / (1e-3 * 10e-6 * s ** 2 + 10 * 10e-6 * s + 1), rtol=1e-12)
    assert np.allclose(m.frequencies_hz, 1378.3222, rtol=1e-6) and np.allclose(m.damping, 0.5)
    assert np.allclose(m.participation.sum(axis=0), 1.0)
    m.write(tmp_path / "lin.npz")
    z = np.load(tmp_path / "lin.npz")
    assert np.array_equal(z["A"], m.A) and list(z["outputs"]) == ["vc", "il", "b.v"]
    assert list(z["state_units"]) == ["A", "V"] or set(z["state_units"]) == {"A", "V"}
    m.write(tmp_path / "lin.mat")
    mat = scipy.io.loadmat(tmp_path / "lin.mat")
    assert np.allclose(mat["A"], m.A) and np.allclose(mat["eigenvalues"].ravel(), m.eigenvalues)
    with pytest.raises(UsageError):
        m.write(tmp_path / "lin.csv")


def test_the_model_as_a_python_control_state_space(tmp_path):
    control = pytest.importorskip("control")
    m = eleves_cir.linearize(compile_text(tmp_path, RLC), ["V1"], ["vc"])
    sys = m.ss
    assert isinstance(sys, control.StateSpace)
    assert sys.output_labels == ["vc"] and set(sys.state_labels) == {"L1_i", "C1_v"}
    assert np.allclose(np.sort_complex(sys.poles()), np.sort_complex(m.eigenvalues))
    assert control.dcgain(sys) == pytest.approx(1.0)


def test_a_current_source_enters_both_its_relations(tmp_path):
    """isource's two relations carry +I and -I: its input is one value, v/I = R/(1 + sRC)."""
    net = compile_text(tmp_path, """.include "electrical.cir"
I1 gnd a isource I=1m
R1 a gnd resistor R=1k
C1 a gnd capacitor C=1u
G0 gnd ground
.output v = a.v
.tran step=1u stop=1m
""")
    m = linearize(net, ["I1"], ["v"])
    s = 2j * np.pi * np.array([1.0, 159.15, 1e4])
    assert np.allclose(m.transfer(s)[:, 0, 0], 1e3 / (1 + s * 1e-3), rtol=1e-12)
    assert m.input_units == ("A",)


def test_a_parameter_input_at_a_point_of_a_transient(tmp_path):
    """B's column of R1.R at t = 0.5 ms: the derivatives' sensitivity d(x')/dR at the same x,
    against the consistent derivatives of two systems built with R ± 1e-4."""
    net = compile_text(tmp_path, RLC)
    ssys = small_signal(net, ["R1.R"], ["vc"], at=0.5e-3)
    m = linearize(net, ["R1.R"], ["vc", "p"], at=0.5e-3)
    x = {nm: v for nm, v in zip(ssys.system.layout.names, ssys.x)}

    def xdot(R):
        s = build_system(N.augmented_net(net), {"R1.R": R})
        ws = N.Workspace(s)
        act = s.active(s.layout.marking0)
        xx = np.array([x[nm] for nm in s.layout.names])
        Ga, Da = N.row_matrices(ws, act)
        res, jac, z0, unpack = N.init_equations(ws, xx, 0.5e-3, Ga, Da, act, False)
        _, xd = unpack(N.damped_newton(res, jac, z0, 1e-12, 1e-14, 20, ws))
        return np.array([xd[s.layout.index[nm]] for nm in m.states])

    fd = (xdot(10 + 1e-4) - xdot(10 - 1e-4)) / 2e-4
    assert np.allclose(m.B[:, 0], fd, rtol=1e-6)
    # the inductor's current changes with R away from equilibrium: L·di/dR' = -i
    k = m.states.index("L1.i")
    assert m.B[k, 0] == pytest.approx(-x["L1.i"] / 1e-3, rel=1e-6) and abs(m.B[k, 0]) > 1
    # the output p = R·i² reads the parameter itself: D = i²
    i = x["L1.i"]
    assert m.D[1, 0] == pytest.approx(i ** 2, rel=1e-6)


def test_the_state_at_a_time_of_a_transient(tmp_path):
    net = compile_text(tmp_path, RLC)
    a = linearize(net, ["V1"], ["vc"], at=0.3e-3)
    b = linearize(net, ["V1"], ["vc"])  # linear: the same model anywhere
    assert "t = 0.0003 s of the transient" in a.at
    assert np.allclose(a.A, b.A) and np.allclose(a.B, b.B)


def test_an_input_through_a_derivative(tmp_path):
    """A capacitor straight across the source: the state-space form would need u', the
    frequency response does not (ic/V = jωC)."""
    net = compile_file(EXAMPLES.parent.parent / "tests" / "validation" / "circuits"
                       / "cap_across_sine.cir").net
    with pytest.raises(RunError, match="enters through a derivative"):
        linearize(net, ["V1"], ["ic"])
    r = ac(net, "V1", ["ic"], freq_hz=[10.0, 1e3])
    assert np.allclose(r.response[:, 0], 2j * np.pi * np.array([10.0, 1e3]) * 10e-6, rtol=1e-12)


@pytest.mark.parametrize("inputs, outputs, message", [
    (["R1"], ["vc"], "instance 'R1' is not an independent source"),
    (["V2"], ["vc"], "no source instance or parameter of that name"),
    (["a.v"], ["vc"], "'a.v' is a place"),
    (["V1"], ["vcc"], "--out vcc: no output or place"),
    (["V1", "V1"], ["vc"], "given twice"),
    ([], ["vc"], "at least one input"),
    (["V1"], [], "at least one output"),
])
def test_bad_inputs_and_outputs(tmp_path, inputs, outputs, message):
    net = compile_text(tmp_path, RLC)
    with pytest.raises(UsageError, match=message) as exc:
        linearize(net, inputs, outputs)
    assert exc.value.exit_code == 2


def test_a_source_with_two_different_values(tmp_path):
    net = compile_text(tmp_path, """.include "electrical.cir"
.component two (p n : electrical, q m : electrical)
  .param A = 1 [V]
  .param B = 2 [A]
  p.v - n.v = A
  n.i = -p.i
  q.i = B
  m.i = -B
.ends
X1 a gnd b gnd two
R1 a gnd resistor R=1
R2 b gnd resistor R=1
G0 gnd ground
.tran step=1u stop=1m
""")
    with pytest.raises(UsageError, match="its 3 relations with a source term .* do not carry one"):
        linearize(net, ["X1"], ["a.v"])


# ---------------------------------------------------------------------------------------------
# ac

def test_the_decade_sweep_is_spice_s():
    f = frequencies(10, 1e5, 10)
    assert len(f) == 41 and f[0] == 10 and f[-1] == pytest.approx(1e5)
    assert np.allclose(np.diff(np.log10(f)), 0.1)
    assert frequencies(1, 5, 1).tolist() == [1.0, 5.0]  # the end is included


@pytest.mark.parametrize("f1, f2, message", [(10, 1, "reversed"), (0, 10, "positive"),
                                            (-1, 10, "positive"), (1, 1, "reversed")])
def test_a_bad_range(f1, f2, message):
    with pytest.raises(UsageError, match=message):
        frequencies(f1, f2, 10)


def test_the_phase_is_unwrapped_and_the_columns(tmp_path):
    """A third-order low-pass: the phase goes to -270 degrees (wrapped it would jump to +90)."""
    net = compile_text(tmp_path, """.include "electrical.cir"
V1 in gnd vsource V=0
R1 in a resistor R=1k
C1 a gnd capacitor C=1u
R2 a b resistor R=1k
C2 b gnd capacitor C=1u
R3 b c resistor R=1k
C3 c gnd capacitor C=1u
G0 gnd ground
.output vc = c.v
.tran step=1u stop=1m
""")
    r = ac(net, "V1", ["vc"], 0.1, 1e6, 20)
    ph = r.phase_deg()[:, 0]
    assert ph[0] == pytest.approx(0, abs=0.5) and ph[-1] == pytest.approx(-270, abs=1)
    assert np.all(np.diff(ph) < 0)
    cols = r.columns()
    assert list(cols) == ["freq_hz", "vc_mag_db", "vc_phase_deg", "vc_re", "vc_im"]
    assert np.allclose(10 ** (cols["vc_mag_db"] / 20), np.abs(cols["vc_re"] + 1j * cols["vc_im"]))
    files = r.write_csv(tmp_path / "ac.csv")
    head = (tmp_path / "ac.csv").read_text().splitlines()
    assert head[0] == "freq_hz,vc_mag_db,vc_phase_deg,vc_re,vc_im" and len(head) == len(r.freq_hz) + 1
    meta = json.loads(files[1].read_text())
    assert meta["input"] == "V1" and meta["outputs"] == ["vc"] and meta["input_unit"] == "V"


def test_a_large_net_is_solved_sparsely(tmp_path):
    """Above 300 places the sweep factorises sparse matrices (a 200-section ladder, 600 places)."""
    lines = ['.include "electrical.cir"', "V1 in gnd vsource V=0", "RS in n0 resistor R=31.6"]
    for k in range(1, 201):
        lines += [f"L{k} n{k - 1} n{k} inductor L=1m", f"C{k} n{k} gnd capacitor C=1u"]
    lines += ["RL n200 gnd resistor R=31.6", "G0 gnd ground", ".output v = n200.v",
              ".tran step=1u stop=1m"]
    net = compile_text(tmp_path, "\n".join(lines) + "\n")
    ssys = small_signal(net, ["V1"], ["v"])
    assert ssys.M.shape[0] > 300
    r = ac(net, "V1", ["v"], freq_hz=[1.0, 100.0])
    assert np.allclose(np.abs(r.response[:, 0]), 0.5, rtol=1e-3)  # matched: half the source


def test_the_public_names():
    assert eleves_cir.operating_point is operating_point
    assert eleves_cir.linearize is linearize and eleves_cir.ac is ac


def test_the_sweep_keeps_one_pivot_order_and_renews_it_where_it_fails():
    """eleves_cir/analyses/ac_lu.py: a random sparse pencil over a sweep against SuperLU at each
    frequency; a pivot that vanishes (jω on the diagonal, ω going to 0) takes a new order."""
    import scipy.sparse as sp
    import scipy.sparse.linalg as spla

    from eleves_cir.analyses.ac_lu import SweepLU
    rng = np.random.default_rng(7)
    n = 400
    M = sp.random(n, n, density=0.01, random_state=rng, format="csc") + sp.eye(n) * 0.5
    D = sp.random(n, n, density=0.005, random_state=rng, format="csc") + sp.eye(n) * 1e-3
    b = rng.standard_normal(n) + 0j
    sw = SweepLU(M, D)
    for w in np.logspace(-2, 4, 60):
        x = sw.solve(w, b)
        ref = spla.splu((M + 1j * w * D).tocsc()).solve(b)
        assert np.max(np.abs(x - ref)) <= 1e-9 * np.max(np.abs(ref))
    assert sw.refactored + sw.fresh == 60 and sw.refactored >= 30
    # [[jω, 1], [1, 0]] ... made larger: its first pivot is jω, chosen at high ω, too small at low ω
    A0 = sp.csc_matrix(np.array([[0.0, 1.0], [1.0, 0.0]]))
    D0 = sp.csc_matrix(np.array([[1.0, 0.0], [0.0, 0.0]]))
    M2 = sp.block_diag([A0] * 200, format="csc")
    D2 = sp.block_diag([D0] * 200, format="csc")
    b2 = np.ones(400, complex)
    sw = SweepLU(M2, D2)
    for w in (1e3, 1.0, 1e-3, 1e-9, 1e-12):
        x = sw.solve(w, b2)
        assert np.allclose((M2 + 1j * w * D2) @ x, b2, rtol=0, atol=1e-12)
    assert sw.fresh == 2 and sw.refactored == 3


def test_the_ac_directive_in_the_net(tmp_path):
    from eleves_cir.analyses.ac import ac_options
    from eleves_cir.net import read_net, write_net
    net = compile_text(tmp_path, RLC + ".ac dec 20 10 100k in=V1 out=vc,il\n")
    text = write_net(net)
    for line in ("ac | points | 20", "ac | fstart | 10", "ac | fstop | 100000", "ac | in | V1",
                 "ac | out | vc,il"):
        assert line in text
    o = ac_options(read_net(text, "x.net"))
    assert (o.points, o.fstart, o.fstop, o.inp, o.out) == (20, 10.0, 1e5, "V1", "vc,il")
    named = compile_text(tmp_path, RLC + ".ac points=5 fstart=1k fstop=10k in=V1 out=vc\n")
    assert ac_options(named).fstart == 1000.0
    assert ac_options(named, fstart=2000.0).fstart == 2000.0


@pytest.mark.parametrize("line, message", [
    (".ac lin 10 1 1k in=V1 out=vc", "sweeps by decades"),
    (".ac dec 10 1 in=V1 out=vc", "three values in order"),
    (".ac dec 10 1 1k in=V1 out=1,2", "a list holds names"),
    (".ac dec 10 1 1k in=V1 out=vc freq=3", "'.ac' has no setting 'freq'"),
    (".ac dec 0 1 1k in=V1 out=vc", "'.ac points' must be positive"),
])
def test_a_bad_ac_directive_is_an_error_at_its_line(tmp_path, line, message):
    from eleves_cir.errors import ModelError
    with pytest.raises(ModelError) as exc:
        compile_text(tmp_path, RLC + line + "\n")
    text = exc.value.render()
    assert message in text and "c.cir:11:" in text
