"""Markdown tables of an evaluation (the results of :func:`agents.evaluation.episodes.evaluate`).

* :func:`markdown_table`: one row per (task, policy, condition), the ``table.md`` of
  ``parkour-eval``, followed by the two tables below where they apply;
* :func:`versus_table`: every learned policy against each planner policy on the same episodes;
* :func:`seed_table`: the learned groups trained with several seeds, aggregated over seeds.
"""

from __future__ import annotations

import math

import numpy as np

from agents.evaluation.planner_policy import POLICY_NAMES


def _cell(value, digits: int = 3) -> str:
    """``value`` to ``digits`` significant digits; an empty cell for ``None``."""
    return "" if value is None else f"{value:.{digits}g}"


def markdown_table(results: dict) -> str:
    """One row per (task, policy, condition), then :func:`versus_table` and :func:`seed_table`
    where they apply (a planner evaluated; a group with several seeds)."""
    thresholds = results["meta"]["success_thresholds"]
    lines = [
        "| task | policy | condition | episodes | mean J | median J | IQR J | success | failures "
        "| decision ms/impact | train env steps | train wall s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for m in results["metrics"]:
        failures = ", ".join(f"{k} {v}" for k, v in sorted(m["failures"].items())) or "0"
        lines.append(
            f"| {m['task']} | {m['policy']} | {m['condition']} | {m['n']} | {_cell(m['mean'])} "
            f"| {_cell(m['median'])} | {_cell(m['q25'])}..{_cell(m['q75'])} | {m['success_rate']:.0%} "
            f"| {failures} | {m['decision_ms']:.2g} | {_cell(m['train_env_steps'], 6)} "
            f"| {_cell(m['train_wall_time'])} |"
        )
    text = "\n".join(lines) + "\n"
    text += "\nSuccess: no failure and J < " + ", ".join(
        f"{t} {v:g}" for t, v in thresholds.items()) + ".\n"
    for extra in (versus_table(results), seed_table(results)):
        if extra:
            text += "\n" + extra
    return text


def versus_table(results: dict) -> str:
    """Every learned policy against each planner on the same episodes, with a verdict in words.

    For each planner policy evaluated (``planner``, ``mpc``, ``robust-mpc``: a column pair each):
    the ratios of the mean and of the median costs (policy / planner), and ``wins``, the share of
    episodes (same seed) where the policy's ``J`` is lower. The verdict says "beats" only when
    the mean is lower and the policy wins most episodes, "worse" when neither, "mixed" otherwise.
    """
    by_key = {(m["task"], m["policy"], m["condition"]): m for m in results["metrics"]}
    costs: dict[tuple, dict[int, float]] = {}
    for e in results["episodes"]:
        costs.setdefault((e["task"], e["policy"], e["condition"]), {})[e["seed"]] = e["cost"]
    planners = [p for p in POLICY_NAMES if any(m["policy"] == p for m in results["metrics"])]
    header = "".join(f" x {p} mean / median | wins vs {p} |" for p in planners)
    lines = [f"| task | condition | policy | mean J | median J |{header} verdict |",
             "|---" * (6 + 2 * len(planners)) + "|"]
    for m in results["metrics"]:
        if m["kind"] != "learned":
            continue
        own = costs[(m["task"], m["policy"], m["condition"])]
        cells, verdicts = [], []
        for planner in planners:
            other = by_key.get((m["task"], planner, m["condition"]))
            if other is None:
                cells += ["", ""]
                continue
            theirs = costs[(m["task"], planner, m["condition"])]
            wins = float(np.mean([own[s] < theirs[s] for s in own]))
            ratio = m["mean"] / other["mean"] if other["mean"] > 0 else math.inf
            median = m["median"] / other["median"] if other["median"] > 0 else math.inf
            cells += [f"{ratio:.3g} / {median:.3g}", f"{wins:.0%}"]
            word = ("beats" if ratio < 1 and wins > 0.5 else
                    "worse than" if ratio >= 1 and wins <= 0.5 else "mixed vs")
            verdicts.append(f"{word} {planner}")
        head = (f"| {m['task']} | {m['condition']} | {m['policy']} | {_cell(m['mean'])} "
                f"| {_cell(m['median'])} | ")
        lines.append(head + " | ".join(cells) + f" | {'; '.join(verdicts)} |")
    return "\n".join(lines) + "\n" if len(lines) > 2 and any(
        m["kind"] == "planner" for m in results["metrics"]) else ""


def seed_table(results: dict) -> str:
    """Learned groups with several seeds: per-seed means' mean and range, pooled success."""
    groups: dict[tuple, list[dict]] = {}
    for m in results["metrics"]:
        if m["kind"] == "learned":
            groups.setdefault((m["task"], m["group"], m["condition"]), []).append(m)
    if not any(len(rows) > 1 for rows in groups.values()):
        return ""
    lines = ["| task | algo | condition | seeds | mean J (mean over seeds) | min..max over seeds "
             "| best seed | success | train env steps |", "|---|---|---|---|---|---|---|---|---|"]
    for (task, group, condition), rows in groups.items():
        means = [r["mean"] for r in rows]
        success = sum(r["success_rate"] * r["n"] for r in rows) / sum(r["n"] for r in rows)
        lines.append(f"| {task} | {group} | {condition} | {len(rows)} | {_cell(np.mean(means))} "
                     f"| {_cell(min(means))}..{_cell(max(means))} | {_cell(min(means))} | {success:.0%} "
                     f"| {_cell(rows[0]['train_env_steps'], 6)} |")
    return "\n".join(lines) + "\n"
