"""Every shell command in README.md is classified, and the fast ones are run.

The rule, per line of a ```sh block (a `#` starts a comment):
- run: `drake-avic list`, any `drake-avic ... --help`, and every bad-input example, a line
  whose comment starts with `exit 2:` (it must exit 2 and print the quoted text on stderr);
- skip: `make ...` (sets up .venv, then minutes of simulation or a server), `source ...` (shell
  state), `drake-avic run|reproduce|export|sweep|plot` otherwise (simulations of minutes; an
  export or a plot needs a run: tests/sim/test_results_folders.py and test_sweep.py run them), `.venv/bin/python -m pytest` (this suite).
Any other line fails the test, so a new kind of command gets a rule here.
"""
import re
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
README = (ROOT / "README.md").read_text()
CLI = [sys.executable, "-m", "drake_avic.cli"]


def _commands() -> list[tuple[str, str]]:
    """(command, comment) for every line of every ```sh block."""
    out = []
    for block in re.findall(r"```sh\n(.*?)```", README, re.S):
        for line in block.splitlines():
            if line.strip():
                command, _, comment = line.partition(" #")
                out.append((command.strip(), comment.strip()))
    return out


def _classify(command: str, comment: str) -> str:
    words = shlex.split(command)
    words[0] = words[0].removeprefix(".venv/bin/")
    if words[0] == "drake-avic":
        if comment.startswith("exit 2:"):
            return "bad input"
        if words[1:] == ["list"] or "--help" in words:
            return "run"
        if words[1] in ("run", "reproduce", "export", "sweep", "plot"):
            return "skip"
    if words[0] in ("make", "source") or words[:4] == ["python", "-m", "pytest", "-m"]:
        return "skip"
    return "unclassified"


COMMANDS = _commands()


def test_every_readme_command_is_classified():
    assert len(COMMANDS) > 20
    unclassified = [c for c, comment in COMMANDS if _classify(c, comment) == "unclassified"]
    assert not unclassified, unclassified


@pytest.mark.parametrize("command, comment", [(c, m) for c, m in COMMANDS if _classify(c, m) != "skip"],
                         ids=lambda v: v[:60])
def test_the_fast_readme_commands_do_what_it_says(command, comment, tmp_path):
    words = shlex.split(command)
    done = subprocess.run(CLI + words[1:], capture_output=True, text=True, cwd=tmp_path)
    if _classify(command, comment) == "bad input":
        expected = re.fullmatch(r'exit 2: "(.*)"', comment).group(1)
        assert done.returncode == 2, done.stderr
        assert expected in done.stderr and len(done.stderr.strip().splitlines()) == 1, done.stderr
    else:
        assert done.returncode == 0, done.stderr
        assert done.stdout.strip()


def test_the_readme_links_nothing_outside_the_repository():
    links = re.findall(r"\]\(([^)]+)\)", README)
    local = [link for link in links if not re.match(r"https?://", link)]
    assert local and local == links, [link for link in links if link not in local]
    for link in local:
        target = (ROOT / link.split("#")[0]).resolve()
        assert ROOT in target.parents and target.exists(), link
