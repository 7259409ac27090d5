"""Agents on every registered task (any system of the class) and the planner-vs-policy
evaluation. No module here names a concrete system: tasks come from the registry
(:func:`parkour_gym.tasks.task_ids`, read when used; ``--import`` adds a system's), actions and
noise from the system's :class:`~parkour_gym.actions.EnvConvention`, physics from its
:class:`~parkour_gym.system.HybridImpactSystem` interface.

* :mod:`agents.runs`: the environment every policy acts in (:func:`~agents.runs.make_env`:
  the convention's agent action mode, e.g. the ParkourBot's ``"toward_wall"``, actions rescaled
  to ``[-1, 1]``), the action conversions through the env's layout, and the run-folder format
  (:func:`~agents.runs.save_run`, :func:`~agents.runs.load_run`);
* :mod:`agents.hyperparameters`: the per-task hyperparameter files
  ``agents/hyperparams/<algo>.yml`` (RL Zoo's format) and their translation into SB3's arguments;
* :mod:`agents.train`: stable-baselines3 PPO, SAC and TD3 training into one run folder, and
  :mod:`agents.train_cli` its command line (``parkour-train``);
* :mod:`agents.planner_policy`: the open-loop (``planner``) and receding-horizon (``mpc``)
  planner behind an SB3-style ``predict``;
* :mod:`agents.imitation`: behaviour cloning and DAgger from the planner into a PPO model;
* :mod:`agents.episodes`: the same seeded episodes for every policy under the conditions
  nominal, start, energy (the system's impact noise) and both, the one episode loop and the
  re-simulation of a record on the task's own system;
* :mod:`agents.measure`: the planner policies' costs and decision times (the README's table);
* :mod:`agents.tables`: the evaluation's markdown tables and verdicts;
* :mod:`agents.evaluate` (``parkour-eval``): the command line, writing the evaluation JSON,
  tables and figures;
* :mod:`agents.figures`: trajectories, learning curves and cost distributions;
* :mod:`agents.compare` (``parkour-compare``): the main job, train + plan + evaluate.

The agents need the ``agents`` extra (torch, stable-baselines3, tqdm, rich, pyyaml,
matplotlib); importing this package alone needs none of them.
"""
