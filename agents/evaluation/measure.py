"""The planner policies' costs and decision times per impact (the README's table and
``docs/planner-policy.md``): ``python -m agents.evaluation.measure --tasks bounce climb``.

Episodes of :class:`agents.evaluation.planner_policy.PlannerPolicy` (``planner`` and ``mpc``) in
:func:`agents.common.envs.make_env`'s env, flown by :func:`agents.evaluation.episodes.run_episode`.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

import planners
from agents.common import envs
from agents.evaluation.episodes import DEFAULT_TASKS, condition_options, run_episode
from agents.evaluation.planner_policy import POLICY_NAMES, PlannerPolicy
from parkour_gym.cli import ArgumentParser, task_id, tasks_help


class ExactStateObservation(gym.Wrapper):
    """Observations with ``obs[:n]`` (the state) replaced by the exact float64 ``info["state"]``.

    Only for measuring what the float32 observation costs a planner policy; the observation is
    float64 and so outside the env's float32 observation space.
    """

    def _exact(self, obs, info):
        n = len(info["state"])
        return np.concatenate([info["state"], np.asarray(obs[n:], dtype=float)])

    def reset(self, **kwargs):
        obs, info = self.env.reset(**kwargs)
        return self._exact(obs, info), info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        return self._exact(obs, info), reward, terminated, truncated, info


def measure(task: str, mode: str, condition: str = "nominal", repeats: int = 1,
            exact_state: bool = False) -> dict:
    """Episodes of a planner policy in :func:`agents.common.envs.make_env`'s env.

    Args:
        task: task id.
        mode: policy mode (or CLI name).
        condition: a condition of :data:`CONDITIONS` (reset options).
        repeats: episodes, seeds ``0 .. repeats - 1``.
        exact_state: feed the policy ``info["state"]`` (float64) instead of the float32
            ``obs[:n]`` (:class:`ExactStateObservation`), to measure what the rounding costs.

    Returns:
        ``costs`` (``J = -return`` per episode), ``failures``, ``setup_s`` (the policy's
        nominal solve), ``fallbacks``, and :meth:`PlannerPolicy.timing_summary` over all
        episodes.
    """
    env = envs.make_env(task)
    policy = PlannerPolicy(env, mode)
    episodes = [run_episode(ExactStateObservation(env) if exact_state else env, policy, seed=seed,
                            options=condition_options(task, condition)) for seed in range(repeats)]
    return {"costs": [e["cost"] for e in episodes],
            "failures": sum(e["failure"] is not None for e in episodes),
            "setup_s": policy.setup_seconds, "fallbacks": dict(policy.fallbacks),
            **policy.timing_summary()}


def measure_main(argv: list[str] | None = None) -> int:
    """Print the README's table: cost and decision time per impact of both planner policies.

    ``python -m agents.evaluation.measure`` runs it.
    """
    parser = ArgumentParser(prog="python -m agents.evaluation.measure",
                                     description=measure_main.__doc__.splitlines()[0])
    parser.add_import_option()
    parser.add_argument("--tasks", nargs="+", default=list(DEFAULT_TASKS), type=task_id, metavar="TASK",
                        help=tasks_help())
    parser.add_argument("--episodes", type=int, default=20, help="start-noise episodes")
    args = parser.parse_args(argv)
    noise = {task: condition_options(task, "start")["start_noise"] for task in args.tasks}
    print(f"planner method: {planners.DEFAULT_METHOD}; timings over {args.episodes} episodes "
          "of the 'start' condition (start noise "
          + ", ".join(f"{task} {std:g}" for task, std in noise.items()) + ")\n")
    print("| task | policy | nominal J | `plan` J | float64 state: change of J | nominal solve "
          "(setup) | decision, impact 1 | decision, impacts 2-N | start-noise J (mean) | "
          "fallbacks |")
    print("|---|---|---|---|---|---|---|---|---|---|")
    measure(args.tasks[0], "mpc")  # warm-up: imports and first-call costs
    for task in args.tasks:
        reference = planners.plan(envs.make_env(task).unwrapped.task).cost
        for name, mode in POLICY_NAMES.items():
            nominal = measure(task, mode)["costs"][0]
            exact = measure(task, mode, exact_state=True)["costs"][0]
            start = measure(task, mode, "start", repeats=args.episodes)
            by_impact = start["mean_by_impact_s"]
            later = np.mean([t for k, t in by_impact.items() if k > 1])
            print(f"| {task} | `{name}` | {nominal:.3g} | {reference:.3g} | {exact - nominal:.1e} | "
                  f"{1e3 * start['setup_s']:.3g} ms | {1e3 * by_impact[1]:.3g} ms | "
                  f"{1e3 * later:.3g} ms | {np.mean(start['costs']):.3g} | "
                  f"{sum(start['fallbacks'].values())} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(measure_main())
