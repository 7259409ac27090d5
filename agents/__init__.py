"""Agents on every registered task (any system of the class) and the planner-vs-policy
evaluation. No module here names a concrete system: tasks come from the registry
(:func:`parkour_gym.tasks.task_ids`, read when used; ``--import`` adds a system's), actions and
noise from the system's :class:`~parkour_gym.actions.EnvConvention`, physics from its
:class:`~parkour_gym.system.HybridImpactSystem` interface.

Three parts over one shared floor, each a folder:

* :mod:`agents.common`, what the parts share:

  * :mod:`~agents.common.envs`: the environment every policy acts in
    (:func:`~agents.common.envs.make_env`: the convention's agent action mode, e.g. the
    ParkourBot's ``"toward_wall"``, actions rescaled to ``[-1, 1]``) and the action conversions
    through the env's layout; its wrappers are :mod:`~agents.common.wrappers`;
  * :mod:`~agents.common.run_folder`: the run-folder format, and :mod:`~agents.common.models`
    the SB3 model in it (:func:`~agents.common.models.save_run`,
    :func:`~agents.common.models.load_run`);
  * :mod:`~agents.common.safe_yaml`: the one bounded loader of YAML someone else wrote;
  * :mod:`~agents.common.stopping`: the long commands' stop on SIGINT/SIGTERM;

* :mod:`agents.training`, learning a policy:

  * :mod:`~agents.training.hyperparameters`: the per-task hyperparameter files
    ``agents/hyperparams/<algo>.yml`` (RL Zoo's format) and their translation into SB3's
    arguments;
  * :mod:`~agents.training.train`: stable-baselines3 PPO, SAC and TD3 training into one run
    folder, and :mod:`~agents.training.train_cli` its command line (``parkour-train``);
  * :mod:`~agents.training.jax_ppo`: PPO in JAX, many seeds at once (``--backend jax``), and
    :mod:`~agents.training.bench_train` (``parkour-bench-train``) its timing against SB3;
  * :mod:`~agents.training.tune` (``parkour-tune``): an Optuna study of the hyperparameters;
  * :mod:`~agents.training.zoo`: RL Baselines3 Zoo's runs on these environments
    (``python -m agents.training.zoo FOLDER``);

* :mod:`agents.evaluation`, judging policies:

  * :mod:`~agents.evaluation.planner_policy`: the open-loop (``planner``) and receding-horizon
    (``mpc``) planner behind an SB3-style ``predict``;
  * :mod:`~agents.evaluation.episodes`: the same seeded episodes for every policy under the
    conditions nominal, start, energy (the system's impact noise) and both, the one episode
    loop and the re-simulation of a record on the task's own system;
  * :mod:`~agents.evaluation.evaluate` (``parkour-eval``): the command line, writing the
    evaluation JSON, :mod:`~agents.evaluation.tables` and :mod:`~agents.evaluation.figures`;
  * :mod:`~agents.evaluation.compare` (``parkour-compare``): the main job, train + plan +
    evaluate, and :mod:`~agents.evaluation.crossover` its crossover curve over the noise level;
  * :mod:`~agents.evaluation.measure` (``python -m agents.evaluation.measure``): the planner
    policies' costs and decision times (the README's table), and
    :mod:`~agents.evaluation.crash_rates` (``python -m agents.evaluation.crash_rates``) how often
    episodes crash;

* :mod:`agents.data`, policies as data: :mod:`~agents.data.datasets` (``parkour-dataset``,
  Minari datasets of the policies) and :mod:`~agents.data.imitation` (``parkour-imitate``:
  behaviour cloning and DAgger from the planner into a PPO model).

:mod:`agents.cli` is the console scripts' one door; :mod:`agents.runs` the stable dotted path
of the wrappers that RL Zoo files name (``agents.runs.AgentActions``,
``agents.runs.ScaleReward``).

The names a script uses most are importable from this package too (``from agents import
make_env, PlannerPolicy, run_episode``), each loaded from its module when first asked.

The agents need the ``agents`` extra (torch, stable-baselines3, tqdm, rich, pyyaml,
matplotlib); importing this package alone needs none of them.
"""

import importlib

#: Name -> the module that defines it: ``agents.NAME`` imports that module on first use (PEP 562).
_HOMES = {
    **dict.fromkeys(("make_env", "wrap_env", "make_raw_env", "older_versions_quiet",
                     "action_from_inputs", "inputs_from_action", "resolve_env_kwargs"),
                    "agents.common.envs"),
    **dict.fromkeys(("AgentActions", "ScaleReward", "ActionModeWrapper"), "agents.common.wrappers"),
    **dict.fromkeys(("new_run_folder", "read_config", "read_summary", "load_evaluations",
                     "run_status", "RunFolderError"), "agents.common.run_folder"),
    **dict.fromkeys(("save_run", "load_run"), "agents.common.models"),
    **dict.fromkeys(("PlannerPolicy", "DEFAULT_REPLAN_MAXITER", "POLICY_NAMES"),
                    "agents.evaluation.planner_policy"),
    **dict.fromkeys(("condition_options", "run_episode", "evaluate", "load_policies", "resimulate",
                     "CONDITIONS"), "agents.evaluation.episodes"),
    **dict.fromkeys(("TrainConfig", "train"), "agents.training.train"),
}

__all__ = sorted(_HOMES)


def __getattr__(name: str):
    """``agents.NAME`` for a name of :data:`_HOMES`, imported from its module when first asked
    (so ``import agents`` alone needs no extra)."""
    home = _HOMES.get(name)
    if home is None:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(home), name)
    globals()[name] = value
    return value


def __dir__():
    return sorted({*globals(), *_HOMES})
