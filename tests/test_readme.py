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
