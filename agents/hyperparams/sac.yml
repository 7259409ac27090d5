# SAC hyperparameters per task (RL Baselines3 Zoo style: a task's entry updates `default`;
# a task without an entry, such as another system's, trains with `default` alone).
# Chosen by the tuning study in the README ("How the hyperparameters were chosen"), on climb,
# seed 0, 40k env steps (one 64x64 update per 4 env steps: 4 envs, train_freq 1): learning
# rate 1e-3 (final J 0.108; 3e-4: 0.64), rewards unscaled (x100: 0.198), default entropy target
# (-4: 0.225), training failure penalty 20 as for PPO. SAC learns (J from ~36 to ~0.1) but not
# the planner's precision in this budget.
default:
  n_timesteps: 40000
  policy: MlpPolicy
  n_envs: 4
  reward_scale: 1.0
  train_env_kwargs:
    penalty: 20.0
  learning_rate: 1.0e-3
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  gamma: 1.0
  tau: 0.01
  train_freq: 1
  gradient_steps: 1
  policy_kwargs:
    net_arch: [64, 64]
bounce: {}
climb: {}
