"""Learning a policy: SB3 training (:mod:`~agents.training.train`, ``parkour-train`` in
:mod:`~agents.training.train_cli`), its hyperparameter files (:mod:`~agents.training.hyperparameters`),
PPO in JAX (:mod:`~agents.training.jax_ppo`, timed by :mod:`~agents.training.bench_train`), the
Optuna study (:mod:`~agents.training.tune`) and RL Baselines3 Zoo's runs
(:mod:`~agents.training.zoo`)."""
