"""The README's quick start stays true: .ci/run runs its test command verbatim."""

import re

from .conftest import ROOT


def quick_start_commands():
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    section = text.split("## Quick start", 1)[1].split("\n## ", 1)[0]
    return re.findall(r"```bash\n(.*?)\n```", section, flags=re.S)


def test_two_quick_start_commands():
    cmds = quick_start_commands()
    assert len(cmds) == 2
    assert "pip install ." in cmds[0] and "elevesc run" in cmds[0]
    assert '".[test]"' in cmds[1] and "pytest" in cmds[1]


def test_ci_runs_the_readme_test_command():
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    assert quick_start_commands()[1] in ci


def test_main_example_exists():
    cmd = quick_start_commands()[0]
    target = re.search(r"elevesc run (\S+)", cmd).group(1)
    assert (ROOT / target).exists()


# The printed examples of *Operating point, linearisation, frequency response*: each block of
# the README is what the command prints on the circuit it describes (an excerpt where it ends
# in "...": its lines in order).

def _readme_block(first_line: str) -> list[str]:
    """The indented (4-space) block of the README whose first line starts with first_line."""
    lines = (ROOT / "README.md").read_text(encoding="utf-8").splitlines()
    start = next(i for i, ln in enumerate(lines) if ln.startswith("    " + first_line))
    block = []
    for ln in lines[start:]:
        if not ln.startswith("    "):
            break
        block.append(ln[4:].rstrip())
    return block


def _cli(*args):
    from click.testing import CliRunner

    from eleves_cir.cli.main import main
    return CliRunner().invoke(main, [str(a) for a in args])


def _in_order(shown: list[str], printed: list[str]) -> bool:
    it = iter(ln.rstrip() for ln in printed)
    return all(any(ln == p for p in it) for ln in shown)


def test_readme_op_example_is_what_op_prints():
    shown = _readme_block("operating point at t = 0 s:")
    assert shown[-1].strip() == "..."
    r = _cli("op", ROOT / "netlists" / "examples" / "dc_motor.cir")
    assert r.exit_code == 0, r.output
    assert _in_order(shown[:-1], r.output.splitlines()), (shown, r.output)


def test_readme_linearize_example_is_what_linearize_prints():
    shown = _readme_block("linear model at the operating point")
    r = _cli("linearize", ROOT / "netlists" / "examples" / "dc_motor.cir", "--in", "Vs",
             "--out", "w,ia")
    assert r.exit_code == 0, r.output
    assert [ln.rstrip() for ln in r.output.splitlines()][:len(shown)] == shown


def test_readme_no_equilibrium_example_is_what_op_prints(tmp_path):
    # a free inertia J1 (J = 0.5) under a 2 N·m torque: der(J1.w) = 4 rad/s/s
    shown = _readme_block("error: no equilibrium at t = 0 s:")
    p = tmp_path / "free.cir"
    p.write_text('.include "rotational.cir"\nJ1 s inertia J=0.5\nT1 s torque_source T=2\n'
                 ".tran step=1m stop=1\n")
    r = _cli("op", p)
    assert r.exit_code == 1
    assert _in_order(shown, r.output.splitlines()), (shown, r.output)


def test_readme_tran_refusal_numbers(tmp_path):
    # *The command line*: rc_step with --step 1e-12 --stop 1e6 asks for 10^18 steps and 10^11
    # samples of 16 values (1.3e13 bytes), refused with exit status 2
    r = _cli("run", ROOT / "netlists" / "examples" / "rc_step.cir", "--step", "1e-12", "--stop",
             "1e6", "-o", tmp_path / "r.csv")
    assert r.exit_code == 2
    for part in ("1e+18 steps", "100,000,000,001 samples of 16 values", "1.28e+13 bytes",
                 "--interval", "--step"):
        assert part in r.output, r.output


def test_readme_paper_ev_solved_places():
    # *Before stepping*: "these passes cut the solved system from N places to M"
    from eleves_cir.compiler import compile_file
    from eleves_cir.stepping.solver import build_system
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    n, m = map(int, re.search(r"cut the solved system from (\d+) places to (\d+)", text).groups())
    net = compile_file(ROOT / "netlists" / "ev4wd_paper.cir").net
    assert (len(net.places), build_system(net, backend="numpy").n) == (n, m)


def test_readme_paper_ev_linearized_at_20_s():
    # "The paper's EV at 20 s, from the steering to the yaw rate (22 states, ...)": the command
    # as the README writes it
    text = " ".join((ROOT / "README.md").read_text(encoding="utf-8").split())
    cmd = re.search(r"`elevesc (linearize netlists/ev4wd_paper\.cir [^`]*--at 20)`", text).group(1)
    n = int(re.search(r"steering to the yaw rate \((\d+) states", text).group(1))
    args = cmd.split()
    args[1] = str(ROOT / args[1])
    r = _cli(*args)
    assert r.exit_code == 0, r.output
    assert f"at t = 20 s of the transient: {n} states, 1 input, 2 outputs" in r.output


def test_readme_study_row_is_the_sweep_of_its_values():
    # *Studies*: the row of the paper's Iref and the nearest mass, from the README's own command
    # (its metrics and --interval), to the printed digits
    import eleves_cir
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    block = re.search(r"```bash\n(elevesc sweep netlists/ev4wd_paper\.cir .*?)\n```", text,
                      flags=re.S).group(1)
    metrics = dict(m.split("=", 1) for m in re.findall(r"--metric '([^']*)'", block))
    assert "--interval 1m" in block and list(metrics) == ["t5", "v35", "r_turn", "E_bus"]
    df = eleves_cir.sweep(str(ROOT / "netlists" / "ev4wd_paper.cir"),
                          grid={"Iref": [100], "Mv": [1600]}, metrics=metrics, interval=1e-3,
                          jobs=1)
    r = df.iloc[0]
    row = (f"| integral traction | 100 A | 1600 kg | {r.t5:.3f} s | {r.v35:.3f} m/s | "
           f"{r.r_turn:.4f} rad/s | {r.E_bus:.1f} Wh |")
    assert row in text, row
