#!/usr/bin/env bash
# Re-measure every figure and table in docs/ (./run docs calls this inside .venv). Each block
# says what it writes; results/regenerate/ holds the full outputs (run folders, evaluation JSON).
# On this project's 2-core machine the whole script took 17 minutes at ce80eca (47 at 2281c86, on a
# machine whose CartPole step took twice as long).
set -euo pipefail
cd "$(dirname "$0")/.."
out=results/regenerate
mkdir -p "$out"

# docs/paper/: the paper's three cases (table, results.json, figures).
parkour-paper --out docs/paper --force

# docs/bench-plan.md, docs/bench-env.md, docs/bench-startup.md: the benchmarks, as printed.
parkour-bench-plan > docs/bench-plan.md
parkour-bench-env --repeats 5 > docs/bench-env.md
parkour-bench-startup --repeats 3 > docs/bench-startup.md

# docs/compare/ and docs/compare-juggler/: the main job and the juggler's comparison.
for job in "compare:" "compare-juggler:--tasks juggle-walk juggle-height"; do
    name="${job%%:*}"; args="${job#*:}"
    rm -rf "$out/$name"
    # shellcheck disable=SC2086
    parkour-compare $args --out "$out/$name" --no-progress
    mkdir -p "docs/$name"
    cp "$out/$name"/{table.md,compare.json} "$out/$name"/*.png "docs/$name/"
done

# docs/planner-policy.md: the planner policies' costs and decision times.
python -m agents.evaluation.measure --tasks bounce climb juggle-walk juggle-height > docs/planner-policy.md

# docs/mpc-feedback.md: mpc re-solving at every impact against following its plan's gains.
python docs/examples/mpc_feedback.py > docs/mpc-feedback.md

# docs/replan-budget.md: mpc's re-solves with the default iteration budget against none.
python docs/examples/replan_budget.py > docs/replan-budget.md

# docs/step-cap.md: Gauss-Newton's iterations for each max_step (the default's choice).
python docs/examples/step_cap.py > docs/step-cap.md

# docs/crash-rates.md: how often episodes crash per env version (random policy, planners on -v2).
python -m agents.evaluation.crash_rates > docs/crash-rates.md

# docs/imitation.md: behaviour cloning and DAgger from the mpc expert, two seeds, evaluated.
rm -rf "$out/imitate" "$out/imitate-eval"
for s in 0 1; do for t in bounce climb; do for a in bc dagger; do
    parkour-imitate --task "$t" --algo "$a" --episodes 40 --seed "$s" --out "$out/imitate/$t-$a-s$s"
done; done; done
parkour-eval planner mpc "$out"/imitate/* --conditions nominal start --n-episodes 20 \
    --out "$out/imitate-eval" --no-figures --quiet > /dev/null
cp "$out/imitate-eval/table.md" docs/imitation.md

# docs/dataset-example.txt: a Minari dataset of the mpc expert, its replay check, BC from it.
rm -rf "$out/minari" "$out/climb-bc-data"
minari_path="$(pwd)/$out/minari"  # absolute: Minari doubles a relative path
{
    MINARI_DATASETS_PATH="$minari_path" parkour-dataset --env ParkourBot-Climb-v1 --policy mpc \
        --episodes 100 --condition start --dataset-id parkourbot/climb/mpc-v0 --check 2>&1 | tail -2
    MINARI_DATASETS_PATH="$minari_path" parkour-imitate --task climb \
        --dataset parkourbot/climb/mpc-v0 --out "$out/climb-bc-data" 2>&1 | tail -1
} > docs/dataset-example.txt

# Which commit these measured: the timings' date stamp. tests/test_docs.py does not compare it
# with the code; it re-derives the results (costs, iterations, crash counts) itself.
python - <<'PY'
import json, subprocess, datetime
commit = subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True).stdout.strip()
json.dump({"commit": commit, "date": datetime.date.today().isoformat()}, open("docs/measured.json", "w"), indent=1)
PY
echo "docs re-measured at $(git rev-parse --short HEAD)"
