"""``parkour-bench-train``: many seeds of PPO in JAX against one stable-baselines3 PPO run.

In one process, one after the other, on the same task, hyperparameter entry and env steps:
one SB3 PPO run (:func:`agents.training.train.train`, seed 0) and ``--seeds`` seeds of the JAX backend
trained at once (:func:`agents.training.jax_ppo.train_seeds`). It prints the device JAX ran on, both
wall times and their ratio (the aim: the seeds in at most one SB3 run's time, ratio <= 1; the
SB3 run with the project's one torch thread, the JAX seeds split among one XLA CPU device per
core, each the faster setting of its own library on this machine, :mod:`parkour_gym.threads`), the
planner's nominal cost of the task (:func:`planners.plan`, Gauss-Newton) and how many seeds'
final evaluation cost is within ``--within`` times it (the aim: 24 of 32 within 2x), and writes
the same as ``bench.json`` in ``--out`` with the run folders (``sb3/``, ``jax/seed-<s>/``).
"""

from __future__ import annotations

import argparse
import json
import time

from parkour_gym.cli import ArgumentParser, fail, task_id


def main(argv: list[str] | None = None) -> None:
    parser = ArgumentParser(prog="parkour-bench-train",
                            description="Many seeds of PPO in JAX against one stable-baselines3 "
                                        "PPO run, in one process: wall times, their ratio, and "
                                        "how many seeds come within --within of the planner.")
    parser.add_import_option()
    parser.add_argument("--task", default="climb", type=task_id, metavar="TASK",
                        help="the task both train on (default climb)")
    parser.add_argument("--timesteps", type=int, default=200_000, help="env steps per agent")
    parser.add_argument("--seeds", type=int, default=32, help="JAX seeds trained at once")
    parser.add_argument("--within", type=float, default=2.0,
                        help="count the seeds whose cost is within this factor of the planner's")
    parser.add_argument("--out", required=True, help="a new folder for the runs and bench.json")
    parser.add_force_option()
    args = parser.parse_args(argv)
    try:
        run(args)
    except (ValueError, FileExistsError) as exc:
        fail("parkour-bench-train", str(exc))


def run(args: argparse.Namespace) -> dict:
    import jax

    from agents.training.jax_ppo import train_seeds
    from agents.training.train import TrainConfig, train
    from parkour_gym.files import atomic_write, new_folder
    from parkour_gym.tasks import make_task
    from planners import plan

    if args.seeds < 1 or args.timesteps < 1 or not args.within > 0:
        raise ValueError("--seeds and --timesteps must be >= 1 and --within > 0")
    out = new_folder(args.out, args.force, kind="bench")
    planner = plan(make_task(args.task), method="gauss-newton").cost
    config = TrainConfig(task=args.task, algo="ppo", timesteps=args.timesteps, eval_freq=0)
    start = time.perf_counter()
    sb3_folder = train(TrainConfig(**{**config.__dict__, "seed": 0, "out": str(out / "sb3")}))
    sb3_wall = time.perf_counter() - start
    sb3_cost = json.loads((sb3_folder / "summary.json").read_text())["final_eval_cost"]
    start = time.perf_counter()
    folders = train_seeds(TrainConfig(**{**config.__dict__, "out": str(out / "jax")}),
                          list(range(args.seeds)))
    jax_wall = time.perf_counter() - start
    costs = [json.loads((f / "summary.json").read_text())["final_eval_cost"] for f in folders]
    within = sum(c <= args.within * planner for c in costs)
    result = {"task": args.task, "timesteps": args.timesteps, "device": jax.devices()[0].platform,
              "jax_devices": min(jax.local_device_count(), args.seeds),
              "sb3_wall_s": sb3_wall, "sb3_final_eval_cost": sb3_cost, "jax_seeds": args.seeds,
              "jax_wall_s": jax_wall, "ratio_jax_seeds_to_one_sb3": jax_wall / sb3_wall,
              "planner_cost": planner, "within": args.within, "seeds_within": within,
              "jax_final_eval_costs": costs}
    atomic_write(out / "bench.json", json.dumps(result, indent=2) + "\n")
    print(f"device (JAX): {result['device']} x {result['jax_devices']} (the seeds split among them)")
    print(f"one SB3 PPO run, {args.timesteps} env steps: {sb3_wall:.1f} s (final cost {sb3_cost:.4g})")
    print(f"{args.seeds} JAX PPO seeds at once, {args.timesteps} env steps each: {jax_wall:.1f} s, "
          f"{jax_wall / sb3_wall:.2f}x one SB3 run (aim <= 1: "
          f"{'met' if jax_wall <= sb3_wall else 'not met'})")
    print(f"planner's nominal cost {planner:.4g}; seeds within {args.within:g}x of it: {within} of "
          f"{args.seeds} (aim: 3/4 of them, {'met' if within >= 0.75 * args.seeds else 'not met'})")
    print(f"wrote {out / 'bench.json'}")
    return result


if __name__ == "__main__":
    main()
