"""Gauss-Newton's step cap ``max_step`` swept: iterations on the paper's cases and long climbs.

    python docs/examples/step_cap.py [--caps 0.05,0.075,0.1,0.15] [--starts 40]

``max_step`` (``planners.second_order.Damping``) is the largest change of any one control in a
Levenberg-Marquardt step. For each cap: the iterations of ``plan(task, "gauss-newton")`` on the
paper's three cases and on climbs of N = 100, 1000 and 10000 impacts from the paper's guess,
with the final cost of the longest climb; and over ``--starts`` climbs from start states
perturbed by standard-normal noise of 0.05 (seed 0), the mean and largest iteration count and
the solves that did not succeed. The default (0.075) is the cap this table chose.
"""

import argparse

import numpy as np

from parkour_gym.tasks import make_task
from planners import REGISTRY, plan

parser = argparse.ArgumentParser()
parser.add_argument("--caps", default="0.05,0.075,0.1,0.15")
parser.add_argument("--starts", type=int, default=40)
args = parser.parse_args()

cases = [("bounce-terminal", None), ("bounce", None), ("climb", None), ("climb", 100),
         ("climb", 1000), ("climb", 10000)]
tasks = [(name, make_task(name) if n is None else make_task(name, n_impacts=n), n)
         for name, n in cases]
base = make_task("climb")
rng = np.random.default_rng(0)
starts = [base.with_start(base.x0 + rng.normal(0.0, 0.05, size=base.x0.shape))
          for _ in range(args.starts)]
default = REGISTRY["gauss-newton"].options["max_step"].default

heads = [name if n is None else f"climb N = {n}" for name, _, n in tasks]
print("| max_step | " + " | ".join(f"{h} iterations" for h in heads)
      + " | climb N = 10000 cost | perturbed climbs: mean / most iterations | not succeeded |")
print("|---" * (len(heads) + 4) + "|")
for cap in (float(v) for v in args.caps.split(",")):
    options = {"max_step": cap}
    results = [plan(task, "gauss-newton", options=options, feedback=False) for _, task, _ in tasks]
    perturbed = [plan(task, "gauss-newton", options=options, feedback=False) for task in starts]
    iterations = [r.iterations for r in perturbed]
    label = f"{cap:g} (default)" if cap == default else f"{cap:g}"
    print(f"| {label} | " + " | ".join(str(r.iterations) for r in results)
          + f" | {results[-1].cost:.10e} | {np.mean(iterations):.2f} / {max(iterations)} | "
          f"{sum(not r.success for r in perturbed)} |", flush=True)
