"""Why a long bounce plans so much slower than a long climb: the two side by side.

    python docs/examples/long_plans.py [--sizes 100,1000,10000] [--maxiter 300] [--repeats 3]
        [--ilqr] [--perturbed-climbs K]

For each horizon ``N``, interleaved in one process (best of ``--repeats`` wall times): the
default plan (``plan(task)``: Gauss-Newton, handing over after 10 iterations to ``ilqr`` where
the gradient norm grew, else to trust-region Newton) of the climb and of the bounce from their
guesses (the paper's alternating angles), the bounce's plan by Levenberg-Marquardt alone
(``newton_after`` past ``--maxiter``), and the gradient norm at the guess. Every solve stops
after ``--maxiter`` iterations. Then the bounce from its optimum tiled over ``N`` (the
10-impact plan's two angles repeated): how far its gradient norm falls before the solve stops.
With ``--ilqr`` the bounce's plan by ``ilqr`` (the Riccati step flown with its feedback law)
joins each horizon's rows; with ``--perturbed-climbs K`` the six-impact climb from ``K``
perturbed starts (those of ``tests/test_methods.py``'s perturbation, seed 0; infeasible ones
skipped) by ``gauss-newton`` and by ``ilqr``: how many succeed, and where ``ilqr`` ends above
``gauss-newton``'s cost. """

import argparse
import time

import numpy as np

from parkour_gym.tasks import make_task
from planners import plan
from planners.objective import Objective

parser = argparse.ArgumentParser()
parser.add_argument("--sizes", default="100,1000,10000")
parser.add_argument("--maxiter", type=int, default=300)
parser.add_argument("--repeats", type=int, default=3)
parser.add_argument("--ilqr", action="store_true")
parser.add_argument("--perturbed-climbs", type=int, default=0)
args = parser.parse_args()
sizes = [int(n) for n in args.sizes.split(",")]
lm_only = {"newton_after": args.maxiter + 1}


def timed(task, **kwargs):
    result = plan(task, maxiter=args.maxiter, feedback=False, **kwargs)
    return result, result.seconds


def plans(climb, bounce):
    """``(label, task, plan keywords)`` of each horizon's rows."""
    rows = [("climb", climb, {}), ("bounce", bounce, {}),
            ("bounce, LM only", bounce, {"options": lm_only})]
    return rows + [("bounce, ilqr", bounce, {"method": "ilqr"})] if args.ilqr else rows


def row(label, N, result, seconds, guess_norm=None):
    ended = "succeeded" if result.success else result.message
    norm = "" if guess_norm is None else f"{guess_norm:.3g}"
    return (f"| {label} | {N} | {result.iterations} | {seconds:.3f} | {result.initial_cost:.4g} | "
            f"{result.cost:.3g} | {result.grad_norm:.2g} | {norm} | {ended} |")


print("| plan | N | iterations | seconds (best) | initial cost | final cost | grad norm | "
      "grad norm at the guess | ended |")
print("|---|---|---|---|---|---|---|---|---|")
for N in sizes:
    climb, bounce = make_task("climb", n_impacts=N), make_task("bounce", n_impacts=N)
    best = {}
    for _ in range(args.repeats):  # interleaved: the machine's load falls on all three alike
        for label, task, options in plans(climb, bounce):
            result, seconds = timed(task, **options)
            if label not in best or seconds < best[label][1]:
                best[label] = (result, seconds)
    for label, task, _ in plans(climb, bounce):
        norm = float(np.linalg.norm(Objective(task).gradient(task.initial_guess.ravel())))
        print(row(label, N, *best[label], norm))
    print(f"|  | bounce / climb | | {best['bounce'][1] / best['climb'][1]:.1f}x | | | | | |")

two = plan(make_task("bounce", n_impacts=10)).x[:2]
for N in sizes:
    task = make_task("bounce", n_impacts=N)
    start = time.perf_counter()
    result = plan(task, initial_guess=np.tile(two, (N // 2 + 1, 1))[:N], options=lm_only,
                  maxiter=args.maxiter, feedback=False)
    print(row("bounce from its tiled optimum, LM only", N, result, time.perf_counter() - start))

if args.perturbed_climbs:
    from parkour_gym.errors import ImpactError

    rng = np.random.default_rng(0)
    succeeded, higher, feasible = {"gauss-newton": 0, "ilqr": 0}, 0, 0
    for _ in range(args.perturbed_climbs):
        x0 = np.array([-1.0, -0.5, 1.0, 1.0]) + rng.normal(0.0, [0.05, 0.2, 0.2, 0.3])
        task = make_task("climb", x0=x0)
        try:
            results = {m: plan(task, m, maxiter=2000, feedback=False) for m in succeeded}
        except ImpactError:  # the guess is infeasible from this start
            continue
        feasible += 1
        for m, result in results.items():
            succeeded[m] += result.success
        higher += results["ilqr"].cost > results["gauss-newton"].cost * (1 + 1e-6)
    print(f"perturbed climbs: {feasible} feasible of {args.perturbed_climbs}; succeeded: "
          f"gauss-newton {succeeded['gauss-newton']}, ilqr {succeeded['ilqr']}; ilqr ended above "
          f"gauss-newton's cost on {higher}")
