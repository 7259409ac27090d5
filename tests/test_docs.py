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


# --- Every measured figure in the hand-written pages is backed ------------------------------
#
# A measured figure (a number with a unit of time, a ratio "x", a size or a percentage) in the
# README or a hand-written page of docs/ must sit in a paragraph, table or list (a table or a list
# counts with the paragraph just before it, its caption) that either
#   * links a page `./run docs` writes (GENERATED) which holds the same number (as printed there,
#     or rounded to the digits the page shows), or
#   * carries the tag "(measured at <commit>: `<command>` ...)" naming the command and a commit of
#     this repository's history that measured it.
# Not measurements, and so not checked (ALLOWED): numbers in code (fenced blocks and `inline
# code`: commands, flags, the example's source), aims and bounds (a figure after <=, >=, <, >,
# "within", "under", "aim", "+-", "~"), and the few parameter phrases listed in ALLOWED_PHRASES.

#: The pages a person writes (the rest of docs/ is written by ./run docs or names its command).
HAND_WRITTEN = ("README.md", *(f"docs/{name}" for name in (
    "README.md", "agents.md", "benchmarks.md", "datasets.md", "environments.md",
    "hyperparameters.md", "jax.md", "planners.md", "results.md", "robust-mpc.md", "safety.md",
    "sweeps.md", "systems.md")))
#: What docs/regenerate.sh (./run docs) writes.
GENERATED = ("docs/bench-plan.md", "docs/bench-env.md", "docs/bench-startup.md",
             "docs/planner-policy.md", "docs/crash-rates.md", "docs/imitation.md",
             "docs/mpc-feedback.md", "docs/step-cap.md", "docs/replan-budget.md",
             "docs/dataset-example.txt",
             "docs/compare", "docs/compare-juggler", "docs/paper")
FIGURE = re.compile(
    r"(?<![\w.])(?P<numbers>\d+(?:\.\d+)?(?:e-?\d+)?(?:\s?(?:-|/|,|to)\s?\d+(?:\.\d+)?(?:e-?\d+)?)*)"
    r"\s?(?P<unit>ms|us|µs|μs|s|sec|seconds?|min|minutes?|h|hours?|x|GiB|GB|MiB|MB|KiB|kB|%)"
    r"(?![\w])")
BOUND = re.compile(r"(?:<=|>=|<|>|≤|≥|\+-|~|\bwithin|\bunder|\baim|\bat most|\bat least)\s*$",
                   re.I)
#: Phrases with a unit that state a parameter, not a measurement (regular expressions).
ALLOWED_PHRASES = (
    r"default \d+ s\b",                        # a flag's default (sweeps.md: --heartbeat)
    r"started \d+ s\s+apart",                  # how a measured run was set up (sweeps.md)
    r"flights?\s+of\s+1e-\d+ s",                # the impact-detection tests' inputs (systems.md)
    r"as\s+one\s+of\s+10 s",
    r"a 10\.2 ms flight",
    r"\b95% (?:confidence )?(?:bootstrap )?(?:bands?|intervals?)",  # a band's coverage (crossover)
)
TAG = re.compile(r"\bmeasured\s+at\s+(?P<commit>[0-9a-f]{7,40}):\s+`[^`]+`")


def _blocks(text):
    """Paragraphs, tables and lists of ``text`` (fenced code dropped), each with the text its
    backing may stand in: itself, and for a table or a list the paragraph before it (its caption)."""
    text = re.sub(r"^```.*?^```", "", text, flags=re.S | re.M)
    blocks = [b for b in re.split(r"\n\s*\n", text) if b.strip()]

    def is_table_or_list(block):
        return block.lstrip()[:2] in ("| ", "|-", "- ", "* ")

    out = []
    for i, block in enumerate(blocks):
        context = [block]
        j = i
        # A table or list reaches back over the tables, lists and one-line notes before it
        # ("Success: ...") to its caption, the first paragraph.
        while is_table_or_list(block) and j > 0:
            j -= 1
            context.append(blocks[j])
            if not is_table_or_list(blocks[j]) and "\n" in blocks[j].strip():
                break
        out.append((block, "\n".join(context)))
    return out


def _generated_text(target):
    path = ROOT / target
    files = sorted(p for p in path.rglob("*") if p.suffix in (".md", ".txt", ".json")) \
        if path.is_dir() else [path]
    return "\n".join(p.read_text() for p in files)


def _printed(number, text):
    """Whether ``text`` holds ``number`` as printed, or a number that rounds to it."""
    digits = None if "e" in number else len(number.split(".")[1]) if "." in number else 0
    for found in re.findall(r"\d+(?:\.\d+)?(?:e[-+]?\d+)?", text):
        if found == number:
            return True
        if digits is not None and "e" not in found and round(float(found), digits) == float(number):
            return True
    return False


def _unbacked_figures():
    generated = set(GENERATED)
    problems = []
    for page in HAND_WRITTEN:
        for block, context in _blocks((ROOT / page).read_text()):
            prose = re.sub(r"`[^`]*`", "``", block)
            for phrase in ALLOWED_PHRASES:
                prose = re.sub(phrase, "", prose)
            tags = TAG.findall(context)
            linked = []
            for target in re.findall(r"\]\(([^)#\s]+)(?:#[^)]*)?\)", context):
                rel = (ROOT / page).parent.joinpath(target).resolve().relative_to(ROOT)
                if str(rel) in generated:
                    linked.append(_generated_text(str(rel)))
                elif str(rel.parent) in generated:  # a file of a generated folder: all of it
                    linked.append(_generated_text(str(rel.parent)))
            for m in FIGURE.finditer(prose):
                if tags or BOUND.search(prose[:m.start()]):
                    continue
                numbers = re.findall(r"\d+(?:\.\d+)?(?:e-?\d+)?", m["numbers"])
                if linked and all(any(_printed(n, t) for t in linked) for n in numbers):
                    continue
                problems.append(f"{page}: {m.group(0)!r} in \"{block.strip().splitlines()[0][:60]}\"")
    return problems, {c for page in HAND_WRITTEN for c in TAG.findall((ROOT / page).read_text())}


def test_every_measured_figure_in_the_docs_comes_from_a_generated_page_or_names_its_run():
    problems, _ = _unbacked_figures()
    assert not problems, (f"{len(problems)} measured figures neither link a page ./run docs "
                          "writes that holds them nor say \"(measured at <commit>: `command`)\":\n"
                          + "\n".join(problems))


def test_the_generated_pages_are_what_regenerate_sh_writes():
    script = (DOCS / "regenerate.sh").read_text()
    for target in GENERATED:
        assert (ROOT / target).exists() and Path(target).name in script, target


def test_every_measurement_tag_names_a_commit_of_the_history():
    _, commits = _unbacked_figures()
    git = shutil.which("git")
    if git is None or not (ROOT / ".git").exists():
        pytest.skip("needs the git history")
    if (ROOT / ".git" / "shallow").exists():
        pytest.skip("a shallow clone lacks older commits")
    for commit in sorted(commits):
        known = subprocess.run([git, "cat-file", "-e", f"{commit}^{{commit}}"], cwd=ROOT,
                               capture_output=True)
        assert known.returncode == 0, f"a page says it was measured at {commit}, not a commit here"
