"""Agents on every registered task (any system of the class) and the planner-vs-policy
evaluation. No module here names a concrete system: tasks come from the registry
(:data:`parkour_gym.tasks.TASK_IDS`), actions and noise from the system's
:class:`~parkour_gym.actions.EnvConvention`, physics from its
:class:`~parkour_gym.system.HybridImpactSystem` interface.

* :mod:`agents.runs`: the environment every policy acts in (:func:`~agents.runs.make_env`:
  the convention's agent action mode, e.g. the ParkourBot's ``"toward_wall"``, actions rescaled
  to ``[-1, 1]``), the action conversions through the env's layout, and the run-folder format
  (:func:`~agents.runs.save_run`, :func:`~agents.runs.load_run`);
* :mod:`agents.train` (``parkour-train``): stable-baselines3 PPO, SAC and TD3 with the
  per-task hyperparameter files ``agents/hyperparams/<algo>.yml``;
* :mod:`agents.planner_policy`: the open-loop (``planner``) and receding-horizon (``mpc``)
  planner behind an SB3-style ``predict``;
* :mod:`agents.imitation`: behaviour cloning and DAgger from the planner into a PPO model;
* :mod:`agents.episodes`: the same seeded episodes for every policy under the conditions
  nominal, start, energy (the system's impact noise) and both, the one episode loop and the
  re-simulation of a record on the task's own system;
* :mod:`agents.tables`: the evaluation's markdown tables and verdicts;
* :mod:`agents.evaluate` (``parkour-eval``): the command line, writing the evaluation JSON,
  tables and figures;
* :mod:`agents.figures`: trajectories, learning curves and cost distributions;
* :mod:`agents.compare` (``parkour-compare``): the main job, train + plan + evaluate.

The agents need the ``agents`` extra (torch, stable-baselines3, tqdm, rich, pyyaml,
matplotlib); importing this package alone needs none of them.
"""
