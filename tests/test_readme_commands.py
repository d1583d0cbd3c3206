"""README's "Two commands" section and .ci/run stay in step: CI runs every line README gives a
newcomer, verbatim, and nothing README does not also tell them."""

from __future__ import annotations

import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _readme_lines() -> list[str]:
    text = (ROOT / "README.md").read_text()
    section = text.split("## Two commands", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```bash\n(.*?)```", section, flags=re.S)
    lines = [ln.strip() for b in blocks for ln in b.splitlines()]
    return [ln for ln in lines if ln and not ln.startswith("#")]


def _ci_commands() -> list[str]:
    body = (ROOT / ".ci" / "run").read_text()
    body = body.split("# --- README, verbatim ---", 1)[1].split("# --- end ---", 1)[0]
    return [ln.strip() for ln in body.splitlines() if ln.strip() and not ln.strip().startswith("#")]


def test_ci_runs_every_readme_command_verbatim():
    lines = _readme_lines()
    assert len(lines) == 4, lines  # EGL step, venv, main job, tests
    ci = _ci_commands()
    for line in lines:
        assert line in ci, f"README line not run verbatim by .ci/run: {line!r}"


def test_ci_runs_nothing_readme_does_not_say():
    readme = set(_readme_lines())
    control = re.compile(r"^(if |fi$|then$|else$|rc=|echo |exit )")
    for line in _ci_commands():
        assert line in readme or control.match(line), (
            f".ci/run runs a command README does not give: {line!r}")


def test_the_test_command_installs_what_the_tests_need():
    test_line = [ln for ln in _readme_lines() if "pytest" in ln][0]
    extras = re.search(r'\.\[([a-z,]+)\]', test_line).group(1).split(",")
    assert {"dev", "rl", "teleop", "datasets"} <= set(extras)
