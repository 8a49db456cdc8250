"""eleves_cir/compiler/settings.py: one table of the analysis settings.

Every row reaches the solver (its RunOptions field, read by the run loops) or the netlist is
refused at the setting's position; the .net carries each setting with its kind (format 2) and a
version-1 file still reads.
"""

from __future__ import annotations

import dataclasses
import inspect

import pytest

from eleves_cir.compiler.passes import compile_file
from eleves_cir.compiler.settings import BY_NAME, SETTINGS
from eleves_cir.errors import ModelError
from eleves_cir.net import read_net, write_net
from eleves_cir.stepping import solver
from eleves_cir.stepping.solver import RunOptions, run_options

NET = """.include "electrical.cir"
V1 a gnd vstep V1=1
R1 a b resistor R=1
C1 b gnd capacitor C=1m
G0 gnd ground
.output v = b.v
"""


def compile_text(tmp_path, text):
    p = tmp_path / "s.cir"
    p.write_text(text, encoding="utf-8")
    return compile_file(p).net


def test_every_setting_sets_a_field_the_solver_reads():
    from eleves_cir.analyses import ac
    readers = {"tran": (RunOptions, solver), "options": (RunOptions, solver),
               "ac": (ac.AcOptions, ac)}
    for s in SETTINGS:
        options, module = readers[s.kind]
        fields = {f.name for f in dataclasses.fields(options)}
        assert s.field in fields, s.name
        # read by the run loops (o.step, self.o.rtol, opts.start ...), not only stored
        assert f"o.{s.field}" in inspect.getsource(module), \
            f"no code reads {options.__name__}.{s.field}"


def test_each_setting_travels_from_the_netlist_to_the_run_options(tmp_path):
    values = {"step": 1e-4, "stop": 0.02, "start": 0.01, "interval": 2e-4, "damp_steps": 3,
              "rtol": 1e-7, "atol": 1e-9, "max_newton": 7, "max_firings": 9, "from_op": 1}
    assert set(values) == {k for k, s in BY_NAME.items() if s.kind != "ac"}
    tran = " ".join(f"{k}={v}" for k, v in values.items() if BY_NAME[k].kind == "tran")
    opts = " ".join(f"{k}={v}" for k, v in values.items() if BY_NAME[k].kind == "options")
    net = compile_text(tmp_path, NET + f".tran {tran}\n.options {opts}\n")
    ro = run_options(net)
    for k, v in values.items():
        got = getattr(ro, BY_NAME[k].field)
        assert got == v and type(got) is BY_NAME[k].type, k
    # and the .net says which statement each came from
    text = write_net(net)
    assert "options | max_newton | 7" in text and "tran | step | 0.0001" in text
    assert text.splitlines()[0] == "eleves-net 2"


@pytest.mark.parametrize("line, message", [
    (".options newton_tol=1e-3", "'.options' has no setting 'newton_tol'"),
    (".tran step=1u stop=1m rtol=1e-3", "'.tran' has no setting 'rtol'"),
    (".options max_newton=2.5", "is a whole number"),
    (".options rtol=0", "must be positive"),
    (".options damp_steps=-1", "must be >= 0"),
])
def test_a_setting_outside_the_table_is_refused_at_its_position(tmp_path, line, message):
    with pytest.raises(ModelError) as exc:
        compile_text(tmp_path, NET + ".tran step=1u stop=1m\n" + line + "\n")
    text = exc.value.render()
    assert message in text
    assert "s.cir:8:" in text  # the line of the setting


def test_version_one_nets_still_read(tmp_path):
    net = compile_text(tmp_path, NET + ".tran step=1u stop=1m\n.options rtol=1e-7\n")
    v2 = write_net(net)
    body = v2.replace("eleves-net 2", "eleves-net 1", 1)
    head, _, tail = body.partition("[analysis]\n")
    old_lines = [ln.split(" | ", 1)[1] for ln in tail.splitlines() if ln.strip()]
    v1 = head + "[analysis]\n" + "\n".join(old_lines) + "\n"
    old = read_net(v1, "old.net")
    assert old.analysis == net.analysis
    assert write_net(old) == v2
    with pytest.raises(ModelError) as exc:
        read_net(v1.replace("rtol | ", "newton_tol | "), "old.net")
    assert "has no setting 'newton_tol'" in exc.value.render()
