"""The README is a front door and the docs are true: links resolve, measurements are current."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
#: What the measurements in docs/ depend on (docs/README.md, "Keeping them current").
MEASURED_CODE = ("parkour_gym", "planners", "agents", "pyproject.toml")


def test_the_readme_is_a_front_door():
    text = (ROOT / "README.md").read_text()
    assert text.count("\n") <= 250
    for command in ("./run compare", "./run test", "pytest -n 2"):
        assert command in text


@pytest.mark.parametrize("page", [ROOT / "README.md", *sorted(DOCS.glob("*.md"))],
                         ids=lambda p: p.name)
def test_every_relative_link_resolves(page):
    for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", page.read_text()):
        if "://" in target:
            continue
        assert (page.parent / target).exists(), f"{page.name} links to missing {target}"


def test_the_measured_docs_are_not_older_than_the_code_they_measure():
    stamp = DOCS / "measured.json"
    git = shutil.which("git")
    if git is None or not (ROOT / ".git").exists():
        pytest.skip("needs the git history")
    commit = json.loads(stamp.read_text())["commit"]
    known = subprocess.run([git, "cat-file", "-e", f"{commit}^{{commit}}"], cwd=ROOT,
                           capture_output=True)
    if known.returncode != 0:
        pytest.skip(f"commit {commit} is not in this clone's history (shallow clone)")
    changed = subprocess.run([git, "diff", "--name-only", commit, "HEAD", "--", *MEASURED_CODE],
                             cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    assert not changed, (f"docs/ was measured at {commit[:10]}, and since then {len(changed)} "
                         f"files it measures changed (e.g. {changed[:3]}): run ./run docs")
