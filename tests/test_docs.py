"""The README is a front door and the docs are true: links resolve, every measured figure has a
source, and the results the docs print (costs, iterations, crash counts) are what the code gives."""

from __future__ import annotations

import contextlib
import functools
import io
import json
import re
import shutil
import subprocess
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"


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


# --- Every result the docs print is what the code gives now ---------------------------------
#
# The docs print two kinds of figure. Timings (ms, s, x an env.step, CartPole's step) depend on
# the machine and its load: they carry their commit and the machine's CartPole step, may be older
# than the code, and `./run docs` refreshes them. Results (a cost J, an iteration count, a crash
# count, a success share) are deterministic given the code and the seeds: the tests below fly or
# solve a representative subset of them again with the code as it is and fail, naming the page and
# the figure, when it no longer gives what the page prints (compared at the digits printed: a
# printed 1.59e-14 matches any value that rounds to it). They read the code through its public
# entry points; the agents' are in _agents() alone.


def _agents():
    """The agents entry points these checks use (the only agents imports of this file)."""
    from agents.evaluation import crash_rates
    from agents.evaluation.episodes import evaluate, load_policies
    return evaluate, load_policies, crash_rates


def _agrees(printed: str, value: float) -> bool:
    """Whether ``value`` rounds to ``printed`` at the digits printed (``1.59e-14``, ``0.000156``,
    ``2864``, ``6e+03``): within half a unit of its last digit."""
    mantissa, _, exponent = printed.strip().lower().partition("e")
    decimals = len(mantissa.split(".")[1]) if "." in mantissa else 0
    half = 0.5 * 10.0 ** (int(exponent or 0) - decimals)
    return abs(float(value) - float(printed)) <= half * (1 + 1e-9)


def _tables(text: str) -> list[list[dict[str, str]]]:
    """The markdown tables of ``text``, each a list of rows (header -> cell)."""
    tables, lines = [], text.splitlines()
    for i in range(len(lines) - 1):
        if lines[i].startswith("|") and re.match(r"^\|(-+\|)+$", lines[i + 1].replace(" ", "")) \
                and (i == 0 or not lines[i - 1].startswith("|")):
            header = [c.strip() for c in lines[i].strip("|").split("|")]
            rows = []
            for line in lines[i + 2:]:
                if not line.startswith("|"):
                    break
                rows.append(dict(zip(header, (c.strip() for c in line.strip("|").split("|")), strict=False)))
            tables.append(rows)
    return tables


def _row(page: str, where: dict[str, str], table: int = 0) -> dict[str, str]:
    """The row of ``page``'s ``table``-th table whose cells hold ``where`` (asserting one)."""
    rows = [r for r in _tables((ROOT / page).read_text())[table]
            if all(r.get(k) == v for k, v in where.items())]
    assert len(rows) == 1, f"{page}: {len(rows)} rows with {where} (expected one)"
    return rows[0]


class _Figures:
    """The mismatches of one page's figures against the code's values, for one assertion."""

    def __init__(self, page: str):
        self.page, self.problems = page, []

    def number(self, figure: str, printed: str, value: float) -> None:
        if not _agrees(printed, value):
            self.problems.append(f"{self.page}: {figure} is printed {printed}, the code gives "
                                 f"{value:.6g}")

    def same(self, figure: str, printed, value) -> None:
        if printed != value:
            self.problems.append(f"{self.page}: {figure} is printed {printed!r}, the code gives "
                                 f"{value!r}")

    def check(self) -> None:
        assert not self.problems, "the code no longer gives what the docs print " \
            "(a change meant to move a result comes with ./run docs):\n" + "\n".join(self.problems)


@functools.cache
def _plan(task: str, method: str | None = None, n_impacts: int | None = None):
    from parkour_gym.tasks import make_task
    from planners import plan

    kwargs = {} if n_impacts is None else {"n_impacts": n_impacts}
    task_ = make_task(task, **kwargs)
    return task_, (plan(task_) if method is None else plan(task_, method))


@functools.cache
def _metrics(task: str, policy: str, conditions: tuple[str, ...], n_episodes: int) -> dict:
    """Condition -> the evaluation's metrics row for a planner policy (seeds 0.., no env
    keywords: the main job's evaluation)."""
    evaluate, load_policies, _ = _agents()
    result = evaluate(load_policies([policy]), [task], list(conditions), n_episodes=n_episodes)
    return {row["condition"]: row for row in result["metrics"]}


def _failures_text(failures: dict) -> str:
    return ", ".join(f"{k} {v}" for k, v in sorted(failures.items())) or "0"


# (a) The paper's three cases: parkour-paper's own call, plan(make_task(case), "steepest").
PAPER_CASES = ("bounce-terminal", "bounce", "climb")


@pytest.mark.parametrize("case", PAPER_CASES, ids=lambda c: f"paper/table.md+results.json:{c}")
def test_the_paper_cases_give_the_costs_and_iterations_printed(case):
    task, result = _plan(case, "steepest")
    figures = _Figures("docs/paper/table.md")
    row = next(r for r in _tables((DOCS / "paper/table.md").read_text())[0]
               if r["case"].startswith(f"{case} (") and r["source"] == "ours (steepest)")
    for column, value in (("initial cost", result.initial_cost), ("final cost", result.cost),
                          ("grad norm", result.grad_norm), ("iterations", result.iterations)):
        figures.number(f"{case}'s {column}", row[column], value)
    angles = row["angles"].strip("[]").split(",")
    figures.same(f"{case}'s number of angles", len(angles), len(result.angles))
    for k, (printed, value) in enumerate(zip(angles, result.angles, strict=False), 1):
        figures.number(f"{case}'s angle {k}", printed, value)
    figures.check()
    saved = json.loads((DOCS / "paper/results.json").read_text())[case]
    figures = _Figures("docs/paper/results.json")
    figures.same(f"{case}'s iterations", saved["iterations"], result.iterations)
    for key, value in (("cost", result.cost), ("initial_cost", result.initial_cost),
                       ("grad_norm", result.grad_norm)):  # full precision: to 6 digits
        figures.number(f"{case}'s {key}", f"{saved[key]:.5e}", value)
    figures.check()


# (b) Each shipped task's planner optimum, plan(make_task(task)) (parkour-plan --task T), as the
# pages print it: systems.md's task tables, planner-policy.md, step-cap.md's default row.
JUGGLER_TASKS = ("juggle", "juggle-walk", "juggle-height")


@pytest.mark.parametrize("task", JUGGLER_TASKS, ids=lambda t: f"systems.md:{t}")
def test_the_juggler_tasks_optima_are_as_printed(task):
    task_, result = _plan(task)
    row = _row("docs/systems.md", {"id": f"`{task}`"}, table=[
        i for i, t in enumerate(_tables((DOCS / "systems.md").read_text()))
        if t and "initial cost (guess)" in t[0]][0])
    figures = _Figures("docs/systems.md")
    figures.number(f"{task}'s initial cost", row["initial cost (guess)"],
                   task_.cost(task_.initial_guess))
    optimum = row["optimum"]
    figures.number(f"{task}'s optimal J", re.search(r"`J = ([^`]+)`", optimum)[1], result.cost)
    if (iterations := re.search(r"(\d+) iterations", optimum)) is not None:
        figures.same(f"{task}'s iterations", int(iterations[1]), result.iterations)
    if (u := re.search(r"v\* = ([\d.]+)`", optimum)) is not None:  # juggle: the paddle speed
        for k, value in enumerate(result.x[:, 1], 1):
            figures.number(f"{task}'s u at impact {k}", u[1], value)
    figures.check()


@pytest.mark.parametrize("figure", ["costs", "iterations"],
                         ids=lambda f: f"systems.md:hop-{f}")
def test_the_hoppers_optimum_is_as_printed(figure):
    task_, result = _plan("hop")
    text = " ".join((DOCS / "systems.md").read_text().split())
    found = re.search(r"Gauss-Newton brings `J` from ([\d.]+) to ([\d.]+) in (\d+) iterations", text)
    assert found, "docs/systems.md: the hop task's optimum sentence is gone"
    figures = _Figures("docs/systems.md")
    if figure == "costs":
        figures.number("hop's initial cost", found[1], task_.cost(task_.initial_guess))
        figures.number("hop's optimal J", found[2], result.cost)
    else:
        figures.same("hop's iterations", int(found[3]), result.iterations)
    figures.check()


PLANNER_POLICY_TASKS = ("bounce", "climb", "juggle-walk", "juggle-height")
PLANNER_POLICIES = ("planner", "mpc", "robust-mpc")


@pytest.mark.parametrize("task", PLANNER_POLICY_TASKS, ids=lambda t: f"planner-policy.md:{t}")
def test_the_planner_policies_costs_are_as_printed(task):
    _, result = _plan(task)
    episodes = int(re.search(r"timings over (\d+) episodes",
                             (DOCS / "planner-policy.md").read_text())[1])
    figures = _Figures("docs/planner-policy.md")
    for policy in PLANNER_POLICIES:
        row = _row("docs/planner-policy.md", {"task": task, "policy": f"`{policy}`"})
        figures.number(f"{task} {policy}'s `plan` J", row["`plan` J"], result.cost)
        nominal = _metrics(task, policy, ("nominal",), 1)["nominal"]
        figures.number(f"{task} {policy}'s nominal J", row["nominal J"], nominal["mean"])
        start = _metrics(task, policy, ("start",), episodes)["start"]
        figures.number(f"{task} {policy}'s start-noise J (mean)", row["start-noise J (mean)"],
                       start["mean"])
    figures.check()


def test_the_default_step_caps_iterations_are_as_printed():
    row = _row("docs/step-cap.md", {"max_step": "0.075 (default)"})
    figures = _Figures("docs/step-cap.md")
    for task in ("bounce-terminal", "bounce", "climb"):
        figures.number(f"the default's {task} iterations", row[f"{task} iterations"],
                       _plan(task)[1].iterations)
    for n in (100, 1000, 10000):
        figures.number(f"the default's climb N = {n} iterations", row[f"climb N = {n} iterations"],
                       _plan("climb", None, n)[1].iterations)
    figures.number("the default's climb N = 10000 cost", row["climb N = 10000 cost"],
                   _plan("climb", None, 10000)[1].cost)
    figures.check()


# (c) The main job's and the juggler's planner rows: every seeded episode of `planner`, `mpc` and
# `robust-mpc` flown again (parkour-compare's evaluation of them, from its compare.json's
# episodes and conditions; the learned policies' rows need the trained run folders, not shipped).
COMPARE_PAGES = ("compare", "compare-juggler")


def _compare_cases():
    for name in COMPARE_PAGES:
        settings = json.loads((DOCS / name / "compare.json").read_text())
        for task in settings["tasks"]:
            for policy in settings["planners"]:
                yield pytest.param(name, task, policy, id=f"{name}/table.md:{task}-{policy}")


@pytest.mark.parametrize(("name", "task", "policy"), list(_compare_cases()))
def test_the_comparisons_planner_rows_are_what_the_code_flies(name, task, policy):
    settings = json.loads((DOCS / name / "compare.json").read_text())
    metrics = _metrics(task, policy, tuple(settings["conditions"]), settings["n_episodes"])
    figures = _Figures(f"docs/{name}/table.md")
    for condition in settings["conditions"]:
        m, row = metrics[condition], _row(f"docs/{name}/table.md",
                                          {"task": task, "policy": policy, "condition": condition})
        what = f"{task} {policy} {condition}'s"
        figures.same(f"{what} episodes", int(row["episodes"]), m["n"])
        for column, key in (("mean J", "mean"), ("median J", "median")):
            figures.number(f"{what} {column}", row[column], m[key])
        low, high = row["IQR J"].split("..")
        figures.number(f"{what} IQR J (low)", low, m["q25"])
        figures.number(f"{what} IQR J (high)", high, m["q75"])
        figures.number(f"{what} success", row["success"].rstrip("%"), 100 * m["success_rate"])
        figures.same(f"{what} failures", row["failures"], _failures_text(m["failures"]))
    figures.check()


def _readme_cases():
    settings = json.loads((DOCS / "compare/compare.json").read_text())
    for row in _tables((ROOT / "README.md").read_text())[0]:
        yield pytest.param(row["task"], row["condition"], settings["planners"],
                           id=f"README.md:{row['task']}-{row['condition']}")


@pytest.mark.parametrize(("task", "condition", "planners_"), list(_readme_cases()))
def test_the_readmes_planner_columns_are_what_the_code_flies(task, condition, planners_):
    settings = json.loads((DOCS / "compare/compare.json").read_text())
    row = _row("README.md", {"task": task, "condition": condition})
    figures = _Figures("README.md")
    for policy in planners_:
        m = _metrics(task, policy, tuple(settings["conditions"]), settings["n_episodes"])[condition]
        printed = re.fullmatch(r"(\S+)(?: \((\d+) failed\))?", row[policy])
        figures.number(f"{task} {condition}'s {policy} J", printed[1], m["mean"])
        figures.same(f"{task} {condition}'s {policy} failed episodes", int(printed[2] or 0),
                     sum(m["failures"].values()))
    figures.check()


# Crash shares: docs/crash-rates.md is python -m agents.crash_rates's output; its rows (the random
# policy's 1000 episodes per version, the planners' on -v2) are flown again, a task at a time.
CRASH_TASKS = ("climb", "bounce", "juggle-walk")


@functools.cache
def _crash_rows(task: str) -> tuple[dict, ...]:
    *_, crash_rates = _agents()
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        crash_rates.main(["--tasks", task])
    return tuple(_tables(out.getvalue())[0])


@pytest.mark.parametrize("task", CRASH_TASKS, ids=lambda t: f"crash-rates.md:{t}")
def test_the_crash_rates_are_what_the_code_flies(task):
    figures = _Figures("docs/crash-rates.md")
    for computed in _crash_rows(task):
        key = {k: computed[k] for k in ("env id", "policy", "condition")}
        row = _row("docs/crash-rates.md", key)
        for column, text in computed.items():
            figure = f"{' '.join(key.values())}'s {column}"
            numbers = re.findall(r"\d+(?:\.\d+)?(?:e[-+]?\d+)?", row[column])
            values = re.findall(r"\d+(?:\.\d+)?(?:e[-+]?\d+)?", text)
            shape = re.sub(r"\d+(?:\.\d+)?(?:e[-+]?\d+)?", "#", row[column])
            if shape != re.sub(r"\d+(?:\.\d+)?(?:e[-+]?\d+)?", "#", text) or len(numbers) != len(values):
                figures.same(figure, row[column], text)
                continue
            for printed, value in zip(numbers, values, strict=True):
                figures.number(figure, printed, float(value))
    figures.check()


# (d) The -v2 map at fixed states: environments.md's table of the inputs that the actions -1, 0
# and +1 (every component) apply at each -v2 id's start state, from env.unwrapped.inputs_from_action.
V2_IDS = ("ParkourBot-BounceTerminal-v2", "ParkourBot-Bounce-v2", "ParkourBot-Climb-v2",
          "Juggler-v2", "Juggler-Walk-v2", "Juggler-Height-v2", "Hopper-Stones-v2")
V2_ACTIONS = (-1.0, 0.0, 1.0)


def _v2_map(env_id: str) -> tuple[list[float], tuple[str, ...], dict[float, list[float]]]:
    """``(start state, input names, action -> the inputs it applies there)`` of ``env_id``."""
    import gymnasium as gym
    import numpy as np

    import parkour_gym  # noqa: F401  (registers the ids)

    env = gym.make(env_id)
    _, info = env.reset(seed=0)
    base, x = env.unwrapped, info["state"]
    applied = {a: base.inputs_from_action(np.full(env.action_space.shape, a), x) for a in V2_ACTIONS}
    names = tuple(base.layout.names)
    env.close()
    return [float(v) for v in x], names, applied


def _v2_map_row(env_id: str) -> str:
    """The row of environments.md's table for ``env_id``, as the code gives it (4 digits)."""
    x, names, applied = _v2_map(env_id)
    cells = [f"`{env_id}`", "`[" + ", ".join(f"{v:.4g}" for v in x) + "]`",
             ", ".join(f"`{n}`" for n in names),
             *(", ".join(f"{v:.4g}" for v in applied[a]) for a in V2_ACTIONS)]
    return "| " + " | ".join(cells) + " |"


@pytest.mark.parametrize("env_id", V2_IDS, ids=lambda e: f"environments.md:{e}")
def test_the_v2_maps_values_at_the_start_states_are_as_printed(env_id):
    text = (DOCS / "environments.md").read_text()
    printed = [line for line in text.splitlines() if line.startswith(f"| `{env_id}` | `[")]
    assert len(printed) == 1, f"docs/environments.md: no row for {env_id} in the -v2 map's table"
    computed = _v2_map_row(env_id)
    figures = _Figures("docs/environments.md")
    number = r"-?\d+(?:\.\d+)?(?:e[-+]?\d+)?"
    columns = ("start state", "inputs", "action -1", "action 0", "action +1")
    for column, p_cell, c_cell in zip(columns, printed[0].strip("|").split("|")[1:],
                                      computed.strip("|").split("|")[1:], strict=False):
        p_numbers, c_numbers = re.findall(number, p_cell), re.findall(number, c_cell)
        if re.sub(number, "#", p_cell) != re.sub(number, "#", c_cell) or \
                len(p_numbers) != len(c_numbers):
            figures.same(f"{env_id}'s {column}", p_cell.strip(), c_cell.strip())
            continue
        for k, (p, c) in enumerate(zip(p_numbers, c_numbers, strict=True), 1):
            figures.number(f"{env_id}'s {column} (value {k})", p, float(c))
    figures.check()


def test_every_test_safety_md_names_is_defined_where_it_says():
    """docs/safety.md's promises name their tests as ``file.py::test`` (a bare ``::test`` is in
    the file named last before it): each must be a test function of that file, so the map of
    promises to tests cannot rot."""
    import ast

    named, problems = 0, []
    for line in (DOCS / "safety.md").read_text().splitlines():
        current = None
        for file, test in re.findall(r"`(test_\w+\.py)?(?:::(test_\w+))?`", line):
            current = file or current
            if not test:
                continue
            named += 1
            source = ROOT / "tests" / (current or "")
            defined = source.is_file() and test in {
                node.name for node in ast.walk(ast.parse(source.read_text()))
                if isinstance(node, ast.FunctionDef)}
            if not defined:
                problems.append(f"{current}::{test}")
    assert named >= 30, f"docs/safety.md names only {named} tests"
    assert not problems, f"docs/safety.md names tests that do not exist: {problems}"
