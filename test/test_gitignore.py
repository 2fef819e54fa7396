"""What the README's commands write into the checkout is ignored by git, so it is never committed by accident."""

import os
import re
import shutil
import subprocess

import pytest

ROOT = os.path.dirname(os.path.abspath(__file__)).rsplit(os.sep, 1)[0]
OUTPUT_OPTIONS = ("--out", "--record", "--bag", "--json", "--plot")


def readme_outputs():
    text = open(os.path.join(ROOT, "README.md"), encoding="utf-8").read()
    commands = "\n".join(re.findall(r"```(?:sh|bash)\n(.*?)```", text, re.DOTALL))
    found = set()
    for option in OUTPUT_OPTIONS:
        found.update(re.findall(rf"{option} (\S+)", commands))
    return sorted(p for p in found if not os.path.isabs(p) and not p.startswith(("$", "~", "docs/")))


def test_readme_outputs_are_ignored():
    if shutil.which("git") is None or not os.path.isdir(os.path.join(ROOT, ".git")) and not os.path.isfile(
            os.path.join(ROOT, ".git")):
        pytest.skip("not a git checkout")
    outputs = readme_outputs()
    assert {"paper_out", "runs/step", "report/", "m.json", "run.png"} <= set(outputs), outputs
    for path in outputs:
        probe = path.rstrip("/") + ("/x" if path.endswith("/") or "." not in os.path.basename(path) else "")
        p = subprocess.run(["git", "check-ignore", "-q", "--no-index", probe], cwd=ROOT)
        assert p.returncode == 0, f"{path} is not in .gitignore"
