"""Policies, the one episode loop, evaluation on the same seeded episodes under four conditions.

A policy is a run folder (PPO, SAC, TD3, BC, DAgger: :func:`agents.common.models.load_run`), ``planner``
(the open-loop planner, :class:`agents.evaluation.planner_policy.PlannerPolicy`), ``mpc`` (the
receding-horizon planner) or ``robust-mpc`` (the receding-horizon planner that plans against
the system's declared impact noise, :mod:`planners.robust`). Every policy acts in the env of
:func:`agents.common.envs.make_env` (no reward scaling) and answers ``predict(obs, deterministic=True)``.

* :class:`Policy`, :func:`load_policies`: the policies under evaluation;
* :func:`run_episode`: the project's one episode loop;
* :func:`evaluate`: every policy on the same seeded episodes of every task and condition, the
  evaluation JSON that ``parkour-eval`` (:mod:`agents.evaluation.evaluate`) writes and
  :mod:`agents.evaluation.tables` and :mod:`agents.evaluation.figures` read;
* :func:`resimulate`: a recorded episode rolled through the model again;
* the planner policies' costs and decision times (the README's table) are measured by
  :mod:`agents.evaluation.measure` (``python -m agents.evaluation.measure``), on this loop.

Conditions (the env's reset options, from the task's system convention
:class:`~parkour_gym.actions.EnvConvention`: ``(s, e) = convention.evaluation_noise`` and its
``noise_keyword``, see :func:`condition_options`; the noise is Gaussian, drawn from the env's
seeded ``np_random``, so every policy meets the same start states and, impact for impact, the
same noise draws):

=========  =====================================================================================
nominal    the task's start ``x0``, no noise (deterministic: one episode)
start      start state + ``N(0, s^2)`` on each component (``{"start_noise": s}``)
energy     each impact's noise input + ``N(0, e^2)`` (``{convention.noise_keyword: e}``: the
           ParkourBot's energy ``E``, ``energy_noise``; the juggler's restitution,
           ``restitution_noise``)
both       both of the above
=========  =====================================================================================

For the ParkourBot ``(s, e) = (0.05, 0.02)``. A system that declares no impact-noise input
(``noise_input`` ``None``) has only its start noise: ``energy`` and ``both`` are ``start``'s
options there, and ``parkour-eval`` and ``parkour-compare`` say so in one line before any work
(:func:`noise_note`). The options each task's conditions used are in the
evaluation JSON's ``meta.conditions`` (condition -> task -> options).

Episode ``i`` of every condition uses seed ``seed + i``. The episode cost is ``J = -return``:
the sum of the task's stage costs over the impacts flown, plus, for an episode that ends at an
infeasible impact ``k``, the env's penalty ``penalty * (N - k + 1)``
(:func:`parkour_gym.envs.impact.failure_penalty`; recorded separately as ``penalty`` with the
``failure`` reason). Success: no failure and ``J`` under the task's success threshold
(:func:`success_threshold`: the registered task's ``success_threshold``, else twice the cost of
the task's own optimal plan, at least ``1e-3``).

Re-simulating a recorded episode
--------------------------------
Each episode of the JSON records the start state ``x0`` after the start noise and the full
inputs ``inputs[k]`` (``info["inputs"]``: every per-impact input of the system, noise included)
actually applied at every impact, the failed one included. :func:`resimulate` rebuilds the task
from ``gym.make(env_id, **env_kwargs)`` (the evaluation's ``meta.env_kwargs``, so the same
physics: drag, parameters, horizon), steps its own system's ``step(k, x, u)`` with those inputs
and sums ``Task.stage_cost`` (the targets are the nominal task's: the start noise moves the
start, not the targets), adding the penalty for a failed episode; it reproduces ``cost`` to
rounding. (Equivalently: ``env.reset(seed=seed, options=...)`` and step the same actions.)
``actions`` (the first input of every impact, e.g. the ParkourBot's paper angle ``theta``) and
``energies`` (the values of the system's noise input, the ParkourBot's energy) are kept for
readers of those keys.
"""

from __future__ import annotations

import math
import time
import weakref
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

import planners
from agents.common import envs, models, run_folder
from agents.evaluation.planner_policy import POLICY_NAMES, PlannerPolicy, check_robust_spread
from parkour_gym.envs.impact import failure_penalty, failure_reason
from parkour_gym.errors import ImpactError
from parkour_gym.rollout import Trajectory
from parkour_gym.tasks import Task, TaskEntry, make_task
from parkour_gym.world import check_parameter_noise, check_world

#: Condition name -> ``(start noise on, impact noise on)``; the amounts and the impact noise's
#: keyword are the task's (:func:`condition_options`).
CONDITIONS = {
    "nominal": (False, False),
    "start": (True, False),
    "energy": (False, True),
    "both": (True, True),
}
#: Tasks the planner policies are evaluated on when neither tasks nor run folders say.
DEFAULT_TASKS = ("bounce", "climb")
#: The most episodes one count may ask for (``parkour-eval --n-episodes``, ``parkour-dataset
#: --episodes``): a million episodes are days of flying; a count past it is a typo (``1e13``),
#: refused before any work.
MAX_EPISODES = 10**6

#: The smallest success threshold the default rule gives (:func:`success_threshold`).
MIN_SUCCESS_THRESHOLD = 1e-3

#: Task -> the threshold :func:`success_threshold` computed for it (while the task lives).
_DEFAULT_THRESHOLDS: weakref.WeakKeyDictionary[Task, float] = weakref.WeakKeyDictionary()


def success_threshold(task: Task) -> float:
    """The cost under which an episode of ``task`` counts as a success.

    ``task.success_threshold`` when it is set (every built-in task's, from its
    :class:`~parkour_gym.tasks.TaskEntry`); otherwise (a task registered with
    ``success_threshold=None``, the default) ``max(1e-3, 2 J*)``, with ``J*`` the cost of
    ``planners.plan(task)`` (the default method, from the task's initial guess): the task's own
    optimal plan always succeeds, and a policy succeeds within twice its cost. Computed on first
    use, once per task object (the evaluation's env's); ``1e-3`` if the plan fails.
    """
    if task.success_threshold is not None:
        return float(task.success_threshold)
    if task not in _DEFAULT_THRESHOLDS:
        try:
            cost = planners.plan(task).cost
        except (ImpactError, ValueError, np.linalg.LinAlgError):
            cost = math.nan
        _DEFAULT_THRESHOLDS[task] = (max(MIN_SUCCESS_THRESHOLD, 2.0 * cost) if math.isfinite(cost)
                                     else MIN_SUCCESS_THRESHOLD)
    return _DEFAULT_THRESHOLDS[task]


def condition_options(task: str | TaskEntry, condition: str) -> dict[str, float]:
    """The ``env.reset`` options of ``condition`` for ``task``, from its system's convention.

    ``{"start_noise": s or 0, convention.noise_keyword: e or 0}`` with ``(s, e) =
    convention.evaluation_noise``: for the ParkourBot ``{"start_noise": 0.05, "energy_noise":
    0.0}`` under ``start``. A system that declares no impact-noise input (``noise_input``
    ``None``) has no impact noise to draw: its options are ``{"start_noise": s or 0}``, with
    ``s`` under every noisy condition (``energy`` and ``both`` are then its start noise, as
    ``start``; :func:`noise_note` says so).

    Raises:
        ValueError: for an unknown condition or task.
    """
    if condition not in CONDITIONS:
        raise ValueError(f"unknown condition {condition!r}; choose from {', '.join(CONDITIONS)}")
    entry = envs.entry_of(task)
    start_std, noise_std = entry.convention.evaluation_noise
    start, noise = CONDITIONS[condition]
    if not has_impact_noise(entry):
        return {"start_noise": float(start_std) if start or noise else 0.0}
    return {"start_noise": float(start_std) if start else 0.0,
            entry.convention.noise_keyword: float(noise_std) if noise else 0.0}


def has_impact_noise(task: str | TaskEntry) -> bool:
    """Whether ``task``'s system declares an impact-noise input (its ``noise_input``)."""
    return envs.entry_of(task).spec.noise_input is not None


def noise_note(task: str | TaskEntry, conditions=(), policies=(), noise_agents=()) -> str | None:
    """The one line ``parkour-eval`` and ``parkour-compare`` say before any work on a task whose
    system declares no impact-noise input, naming what each of ``conditions``, ``policies``
    (names) and ``noise_agents`` (the labels trained under the ``both`` condition's noise) means
    there; ``None`` for a task with impact noise, or when none of them is touched.

    On such a system ``energy`` and ``both`` fly its start noise alone (:func:`condition_options`),
    ``robust-mpc`` plans against no impact noise (mpc's re-plans refined on the nominal cost; with
    a parameter spread, against its parameter scenarios) and meets the start noise, and the
    ``-noise`` agents train under the start noise.
    """
    entry = envs.entry_of(task)
    if has_impact_noise(entry):
        return None
    start = condition_options(entry, "start")["start_noise"]
    parts = []
    noisy = [c for c in conditions if c in ("energy", "both")]
    if noisy:
        parts.append(f"{' and '.join(noisy)} fly its start noise alone (start_noise {start:g}, "
                     "as start)")
    if "robust-mpc" in policies:
        parts.append("robust-mpc plans against no impact noise (mpc's re-plans refined on the "
                     "nominal cost; with --parameter-spread, its parameter scenarios) and meets "
                     "the start noise")
    if noise_agents:
        parts.append(f"{', '.join(noise_agents)} train{'s' if len(noise_agents) == 1 else ''} "
                     f"under its start noise alone (start_noise {start:g})")
    if not parts:
        return None
    return f"{entry.name}: its system declares no impact-noise input: {'; '.join(parts)}"


@dataclass
class Policy:
    """One policy under evaluation.

    Attributes:
        name: its label in the tables (``planner``, ``mpc``, ``ppo``, ``ppo-s1``, ...).
        kind: ``planner`` or ``learned``.
        source: a planner policy name (a key of
            :data:`~agents.evaluation.planner_policy.POLICY_NAMES`) or the run folder.
        task: the task it was trained on (``None``: any task).
        group: what several seeds of it share (the algo), for the seed-aggregated table.
        model: the SB3 model (learned policies).
        summary: the run's ``summary.json`` (learned policies).
        config: the run's ``config.yaml`` (learned policies loaded from a run folder).
    """

    name: str
    kind: str
    source: str
    task: str | None = None
    group: str | None = None
    model: Any = None
    summary: dict = field(default_factory=dict)
    config: dict | None = None

    def actor(self, env: gym.Env, model: dict | None = None, parameter_spread: dict | None = None):
        """An object with an SB3-style ``predict`` acting in ``env``; a planner plans on
        ``model`` (parameter values; default the task's nominal model), robust-mpc and
        adaptive-mpc with ``parameter_spread`` (default the env's ``parameter_noise``)."""
        if self.kind == "learned":
            return self.model
        mode = POLICY_NAMES[self.source]
        spread = ({"parameter_spread": parameter_spread} if parameter_spread is not None
                  and mode in ("robust_receding_horizon", "adaptive_receding_horizon") else {})
        return PlannerPolicy(env, mode=mode, model=model, **spread)


def load_policies(specs: list[str], allow_pickle: bool = False) -> list[Policy]:
    """Planner policy names (:data:`~agents.evaluation.planner_policy.POLICY_NAMES`: ``planner``, ``mpc``,
    ``robust-mpc``, ``adaptive-mpc``), run folders or ``LABEL=FOLDER`` -> :class:`Policy` objects.

    A run folder is labelled by its algo (``ppo``, ``bc``, ...), or ``LABEL``; labels that
    repeat on a task get ``-s<seed>`` appended (several seeds of one algo). Its model is rebuilt
    from its ``config.yaml`` and weights, never unpickled, unless ``allow_pickle``
    (:func:`agents.common.models.load_run`).

    Raises:
        ValueError: for a spec that is neither a planner name nor a run folder.
        agents.common.run_folder.RunFolderError: for a run folder with a missing or corrupt piece (named).
    """
    policies = []
    for spec in specs:
        if spec in POLICY_NAMES:
            policies.append(Policy(name=spec, kind="planner", source=spec, group=spec))
            continue
        label, sep, path = spec.partition("=")
        if not sep:
            label, path = None, spec
        if not path:  # Path("") would be the working directory
            raise ValueError(f"{spec!r} names no run folder" + (f" after {label}=" if sep else "")
                             + f" (give LABEL=FOLDER, a run folder or one of {', '.join(POLICY_NAMES)})")
        if not Path(path).is_dir():
            raise ValueError(f"{spec!r} is neither one of {', '.join(POLICY_NAMES)} nor a run folder "
                             f"(with {run_folder.MODEL_FILE} and {run_folder.CONFIG_FILE})")
        model, config, summary = models.load_run(path, allow_pickle=allow_pickle)
        label = label or config["algo"]
        policies.append(Policy(name=label, kind="learned", source=str(path), task=config["task"],
                               group=label, model=model, summary={**summary, "seed": config.get("seed")},
                               config=config))
    names = Counter((p.task, p.name) for p in policies)
    for p in policies:
        if names[(p.task, p.name)] > 1:
            p.name = f"{p.name}-s{p.summary.get('seed')}"
    names = Counter((p.task, p.name) for p in policies)
    for i, p in enumerate(policies):
        if names[(p.task, p.name)] > 1:
            p.name = f"{p.name}-{i}"
    return policies


# -- the one episode loop ------------------------------------------------------------------------


def run_episode(env: gym.Env, policy, seed: int | None = None, options: dict | None = None) -> dict[str, Any]:
    """Roll one episode of ``policy`` in ``env``: the project's one evaluation loop.

    Args:
        env: the environment (without reward scaling: its return is ``-J``).
        policy: anything with an SB3 ``predict(obs, state, episode_start, deterministic)``;
            called with ``episode_start=[True]`` at the first impact and deterministic actions.
        seed: ``env.reset`` seed.
        options: ``env.reset`` options (``x0``, ``start_noise``, the impact noise keyword;
            :func:`condition_options`).

    Returns:
        ``x0`` (start state after the noise), ``inputs`` (the full inputs ``u_k`` applied at
        every impact, noise included, the failed impact's too: ``info["inputs"]``),
        ``actions`` (the first input of every impact, e.g. the ParkourBot's paper angle),
        ``energies`` (the system's noise input per impact, when it has one), ``stage_costs``,
        ``cost`` (``-return``), ``stage_cost``, ``penalty``, ``impacts`` (made), ``failure``
        (reason or ``None``), ``failure_impact``, ``decision_times`` (seconds of ``predict``
        per impact), ``step_times`` (seconds of ``env.step`` per impact, the yardstick of a
        decision's time), and where they apply ``world`` (``info["world"]``: the parameters this
        episode flew, with ``world`` or ``parameter_noise``) and ``estimates`` (adaptive-mpc's
        parameter estimates after 0, 1, ... impacts, :attr:`PlannerPolicy.estimates`).
    """
    system = env.unwrapped.task.system
    reasons = env.unwrapped.failure_reasons  # info["failure"] is a code; the record names it
    noise = None if system.noise_input is None else system.input_names.index(system.noise_input)
    obs, first_info = env.reset(seed=seed, options=options)
    x0 = first_info["state"].tolist()
    inputs, stage_costs, decision_times, step_times = [], [], [], []
    total_reward, failure, failure_impact, penalty = 0.0, None, None, 0.0
    scale = getattr(env.unwrapped, "reward_scale", 1.0)  # a -v2 id's rewards are -scale L_k
    done, first = False, True
    while not done:
        start = time.perf_counter()
        action, _ = policy.predict(obs, episode_start=np.array([first]), deterministic=True)
        decision_times.append(time.perf_counter() - start)
        first = False
        start = time.perf_counter()
        obs, reward, terminated, truncated, info = env.step(action)
        step_times.append(time.perf_counter() - start)
        total_reward += float(reward)
        inputs.append(np.asarray(info["inputs"], dtype=float).tolist())
        stage_costs.append(float(info["stage_cost"]))
        if info["failure"]:
            failure, failure_impact = failure_reason(reasons, info["failure"]), len(inputs)
            penalty = -float(reward) / scale
        done = terminated or truncated
    record = {
        "x0": x0, "inputs": inputs, "actions": [u[0] for u in inputs],
        "stage_costs": stage_costs, "cost": -total_reward / scale, "stage_cost": float(sum(stage_costs)),
        "penalty": penalty, "impacts": len(inputs) - (failure is not None), "failure": failure,
        "failure_impact": failure_impact, "decision_times": decision_times,
        "step_times": step_times,
    }
    if noise is not None:
        record["energies"] = [u[noise] for u in inputs]
    if "world" in first_info:
        record["world"] = dict(first_info["world"])
    if getattr(policy, "estimates", None):
        record["estimates"] = [dict(e) for e in policy.estimates.get(0, [])]
    return record


def check_mismatch(tasks, world: dict | None, model: dict | None,
                   parameter_noise: dict | None, parameter_spread: dict | None = None,
                   planners=()) -> None:
    """One line before any work if ``--world``, ``--model``, ``--parameter-noise`` or
    ``--parameter-spread`` (name -> number) does not fit every task's system: an unknown name, a
    value outside its domain (:func:`parkour_gym.world.check_world`), a std below 0 or too large
    (:func:`~parkour_gym.world.check_parameter_noise`), or, where ``planners`` (policy names)
    include robust-mpc, a spread (``--parameter-spread``, else ``--parameter-noise``, as the
    policy defaults to) around a model value of 0
    (:func:`~agents.evaluation.planner_policy.check_robust_spread`)."""
    for task in tasks:
        system = make_task(task).system
        check_world(system, world, "--world")
        checked_model = check_world(system, model, "--model")
        check_parameter_noise(system, parameter_noise, "--parameter-noise")
        check_parameter_noise(system, parameter_spread, "--parameter-spread")
        if "robust-mpc" in planners:
            option, spread = (("--parameter-spread", parameter_spread) if parameter_spread is not None
                              else ("--parameter-noise", parameter_noise))
            values = system.with_params(**checked_model).world_values()
            check_robust_spread(values, spread, option)


def evaluate(
    policies: list[Policy],
    tasks: list[str] | None = None,
    conditions: list[str] | None = None,
    n_episodes: int = 20,
    seed: int = 0,
    env_kwargs: dict | None = None,
    progress=None,
    done: dict[str, list[dict]] | None = None,
    saved=None,
    world: dict | None = None,
    model: dict | None = None,
    parameter_noise: dict | None = None,
    parameter_spread: dict | None = None,
) -> dict[str, Any]:
    """Evaluate every policy on every task it applies to, under every condition.

    Every policy is built on every task it applies to (a planner's setup, with its own checks)
    before the first episode, so one that cannot act is refused before any work.

    Args:
        policies: from :func:`load_policies`.
        tasks: tasks for the planners (default: the learned policies' tasks, else
            :data:`DEFAULT_TASKS`); a learned policy is evaluated on its own task only.
        conditions: names of :data:`CONDITIONS` (default all).
        n_episodes: episodes per noisy condition (``nominal`` has one: it is deterministic).
        seed: episode ``i`` uses seed ``seed + i``.
        env_kwargs: extra ``gym.make`` keywords of the evaluation env (same for all policies
            and tasks, on top of each task's :func:`agents.common.envs.base_env_kwargs`).
        progress: ``progress(message)`` called after each (policy, task, condition).
        done: batches already flown (an interrupted evaluation's, :func:`batch_key` -> its
            episodes), used as they are instead of flying them again.
        saved: ``saved(key, episodes)`` called after each batch flown now (``parkour-eval``
            keeps them, so that an interrupted evaluation resumes).
        world: the parameter values the episodes fly (``gym.make(..., world=)``; default the
            task's model).
        model: the parameter values the planners are given (default the task's nominal
            model; equal to ``world``: the planner that knows the world).
        parameter_noise: relative std per parameter of each episode's world
            (``gym.make(..., parameter_noise=)``).
        parameter_spread: the uncertain parameters robust-mpc and adaptive-mpc are given
            (name -> relative std, :class:`~agents.evaluation.planner_policy.PlannerPolicy`'s
            ``parameter_spread``; default the env's ``parameter_noise``).

    Returns:
        ``{"meta", "policies", "metrics", "episodes"}`` (the evaluation JSON). ``meta`` holds
        ``tasks``, ``conditions`` (condition -> task -> the reset options used),
        ``n_episodes``, ``seed``, ``env_kwargs`` (the keywords given, which
        :func:`resimulate` takes), ``task_env_kwargs`` (task -> the env's resolved keywords),
        ``success_thresholds``, and ``world``, ``model``, ``parameter_noise`` (empty when not
        given), and ``parameter_spread`` when given.
    """
    conditions = list(CONDITIONS) if conditions is None else list(conditions)
    for name in conditions:
        if name not in CONDITIONS:
            raise ValueError(f"unknown condition {name!r}; choose from {', '.join(CONDITIONS)}")
    if n_episodes < 1:
        raise ValueError(f"n_episodes must be >= 1, got {n_episodes}")
    if n_episodes > MAX_EPISODES:
        raise ValueError(f"n_episodes must be at most {MAX_EPISODES} (10**6), got {n_episodes}")
    tasks = evaluation_tasks(policies, tasks)
    entries = {task: envs.entry_of(task) for task in tasks}  # each id looked up once, here
    check_mismatch(tasks, world, model, parameter_noise, parameter_spread)
    world, model, parameter_noise = dict(world or {}), dict(model or {}), dict(parameter_noise or {})
    env_kwargs = dict(env_kwargs or {})
    flown = {**env_kwargs, **({"world": world} if world else {}),
             **({"parameter_noise": parameter_noise} if parameter_noise else {})}
    for policy in policies:
        check_compatible(policy, entries, env_kwargs)
    options = {task: {c: condition_options(entry, c) for c in conditions} for task, entry in entries.items()}
    episodes, metrics, thresholds = [], [], {}
    made = {task: envs.make_env(entries[task], flown) for task in tasks}
    try:
        # every policy is built on every task before the first episode: one that cannot act is
        # refused before any work (a planner's own checks, e.g. a parameter spread around 0)
        actors = {(task, id(policy)): policy.actor(made[task], model, parameter_spread)
                  for task in tasks for policy in policies if policy.task in (None, task)}
        for task in tasks:
            env = made[task]
            thresholds[task] = success_threshold(env.unwrapped.task)
            for policy in policies:
                if policy.task not in (None, task):
                    continue
                actor = actors[(task, id(policy))]
                for condition in conditions:
                    count = 1 if condition == "nominal" else n_episodes
                    start = time.perf_counter()
                    key = batch_key(policy.name, task, condition)
                    batch = (done or {}).get(key)
                    if batch is None:
                        batch = []
                        for i in range(count):
                            record = run_episode(env, actor, seed + i, options[task][condition])
                            batch.append({"policy": policy.name, "task": task, "condition": condition,
                                          "seed": seed + i, **record})
                        if saved is not None:
                            saved(key, batch)
                    episodes += batch
                    row = summarize(batch, thresholds[task])
                    row.update(policy=policy.name, group=policy.group, kind=policy.kind, task=task,
                               condition=condition,
                               train_env_steps=policy.summary.get("env_steps"),
                               train_wall_time=policy.summary.get("wall_time"))
                    metrics.append(row)
                    if progress is not None:
                        progress(f"{task:7s} {policy.name:10s} {condition:8s} {count:3d} episodes "
                                 f"mean J {row['mean']:.3g}  ({time.perf_counter() - start:.1f} s)")
    finally:
        for env in made.values():
            env.close()
    return {
        "meta": {
            "tasks": list(tasks),
            "conditions": {c: {task: options[task][c] for task in tasks} for c in conditions},
            "n_episodes": n_episodes, "seed": seed,
            "env_kwargs": env_kwargs,
            "task_env_kwargs": {task: envs.resolve_env_kwargs(entry, env_kwargs)
                                for task, entry in entries.items()},
            "success_thresholds": thresholds,
            "world": world, "model": model, "parameter_noise": parameter_noise,
            **({"parameter_spread": dict(parameter_spread)} if parameter_spread is not None else {}),
        },
        "policies": [{"name": p.name, "kind": p.kind, "source": p.source, "task": p.task,
                      "group": p.group, "summary": p.summary} for p in policies],
        "metrics": metrics,
        "episodes": episodes,
    }


def evaluation_tasks(policies: list[Policy], tasks: list[str] | None = None) -> list[str]:
    """The tasks :func:`evaluate` flies: ``tasks``, else the learned policies' tasks, else
    :data:`DEFAULT_TASKS`."""
    if tasks is not None:
        return list(tasks)
    return sorted({p.task for p in policies if p.task}) or list(DEFAULT_TASKS)


def batch_key(policy: str, task: str, condition: str) -> str:
    """The name of one (policy, task, condition) batch of :func:`evaluate`."""
    return f"{task}__{policy}__{condition}"


#: Env keywords a policy may have been trained with that do not change what it observes or does
#: (with the task's impact noise keyword, :func:`training_only_kwargs`): ``world`` and
#: ``parameter_noise`` change the world flown (``ppo-dr``'s domain randomization), not the spaces.
TRAINING_ONLY_KWARGS = frozenset({"penalty", "start_noise", "reward_scale", "world", "parameter_noise"})


def training_only_kwargs(task: str | TaskEntry) -> frozenset[str]:
    """:data:`TRAINING_ONLY_KWARGS` and the impact noise keyword of ``task``'s system."""
    return TRAINING_ONLY_KWARGS | {envs.entry_of(task).convention.noise_keyword}


def check_compatible(policy: Policy, tasks: dict[str, TaskEntry], env_kwargs: dict) -> None:
    """Raise ``ValueError`` if a learned policy cannot act in the evaluation env.

    Its task must be one of ``tasks`` (id -> entry), and its training env keywords must agree with the
    evaluation's except for :func:`training_only_kwargs` (a run trained with another
    ``n_impacts``, ``action_mode`` or optional action input would see other observations or act
    in another space).
    """
    if policy.kind != "learned" or policy.config is None:
        return
    if policy.task not in tasks:
        raise ValueError(f"{policy.source} was trained on {policy.task}, which is not among the "
                         f"tasks evaluated ({', '.join(tasks)})")
    entry = tasks[policy.task]
    trained = envs.resolve_env_kwargs(entry, policy.config.get("env_kwargs"))
    evaluated = envs.resolve_env_kwargs(entry, env_kwargs)
    for key in sorted((set(trained) | set(evaluated)) - training_only_kwargs(entry)):
        if trained.get(key) != evaluated.get(key):
            raise ValueError(f"{policy.source} was trained with {key}={trained.get(key)!r}, the "
                             f"evaluation env has {key}={evaluated.get(key)!r}; pass --env-kwargs")


def summarize(episodes: list[dict], threshold: float) -> dict[str, Any]:
    """Mean, median, quartiles of ``J``, success rate, failures by reason, decision time."""
    costs = np.array([e["cost"] for e in episodes])
    q25, median, q75 = np.percentile(costs, [25, 50, 75])
    successes = [e["failure"] is None and e["cost"] < threshold for e in episodes]
    times = [t for e in episodes for t in e["decision_times"]]
    return {
        "n": len(episodes), "mean": float(costs.mean()), "median": float(median),
        "q25": float(q25), "q75": float(q75), "iqr": float(q75 - q25),
        "success_rate": float(np.mean(successes)),
        "failures": dict(Counter(e["failure"] for e in episodes if e["failure"] is not None)),
        "decision_ms": 1e3 * float(np.mean(times)), "decision_ms_max": 1e3 * float(np.max(times)),
    }


# -- re-simulation ---------------------------------------------------------------------------


def resimulate(episode: dict, env_kwargs: dict | None = None) -> tuple[float, Trajectory]:
    """Re-fly a recorded episode on its task's own system: ``(J, trajectory of the impacts flown)``.

    Uses only ``task``, ``x0``, ``inputs`` (the full inputs applied, noise included),
    ``failure`` and ``world`` (the parameters flown, where recorded) of the record, and the
    task of ``gym.make(env_id, **env_kwargs)`` (the evaluation's ``meta.env_kwargs``, resolved
    for the task by
    :func:`agents.common.envs.resolve_env_kwargs`): its system's ``step(k, x, u)`` impact by impact
    (the env's own physics: with ``drag`` the integrated flight), its ``Task.stage_cost`` and
    its penalty (:func:`parkour_gym.envs.impact.failure_penalty`). The trajectory's ``controls``
    are the system's control columns of the inputs.

    Raises:
        ValueError: for a record without ``inputs`` (written before they were recorded).
        AssertionError: if a recorded failure does not happen at the recorded impact with the
            recorded reason, or an impact the record flew fails.
    """
    if "inputs" not in episode:
        raise ValueError("the episode records no 'inputs' (an evaluation from before they were "
                         "recorded); evaluate again to re-simulate it")
    entry = envs.entry_of(episode["task"])
    env = envs.make_raw_env(entry.env_id, **envs.resolve_env_kwargs(entry, env_kwargs))
    base = env.unwrapped
    task, system = base.task, base.task.system.with_params(**episode.get("world", {}))
    env.close()
    inputs = [[float(v) for v in u] for u in episode["inputs"]]
    failed = episode["failure"] is not None
    flown = len(inputs) - failed
    n = system.state_dim
    x = [float(v) for v in episode["x0"]]
    tau, cost = float(task.tau0), 0.0
    taus, x_minus, x_plus = np.empty(flown), np.empty((flown, n)), np.empty((flown, n))
    for k, u in enumerate(inputs[:flown], start=1):
        try:
            duration, x_minus[k - 1], x = system.step(k, x, u)
        except ImpactError as err:
            raise AssertionError(f"impact {k} of the record fails on re-simulation: {err}") from err
        tau += duration
        taus[k - 1], x_plus[k - 1] = tau, x
        cost += task.stage_cost(k, x, tau)
    if failed:
        try:
            system.step(flown + 1, x, inputs[flown])
        except ImpactError as err:
            assert err.reason == episode["failure"], (err.reason, episode["failure"])
        else:
            raise AssertionError(f"recorded failure {episode['failure']} does not happen")
        cost += failure_penalty(base.penalty, task.n_impacts, flown)
    columns = [system.input_names.index(c) for c in system.controls]
    controls = np.asarray(inputs[:flown], dtype=float).reshape(flown, len(system.input_names))[:, columns]
    trajectory = Trajectory(x0=np.asarray(episode["x0"], dtype=float), tau0=float(task.tau0),
                            controls=controls, taus=taus, x_minus=x_minus, x_plus=x_plus)
    return cost, trajectory
