# TD3 hyperparameters per task (RL Baselines3 Zoo style: a task's entry updates `default`;
# a task without an entry, such as another system's, trains with `default` alone).
# Chosen by the tuning study in the README ("How the hyperparameters were chosen"), on climb,
# seed 0, 40k env steps (one 64x64 update per 4 env steps: 4 envs, train_freq 1): learning
# rate 3e-4 (final J 0.092; 1e-3: 0.44, best 0.04 at 16k then drifting up), rewards unscaled
# (x100: 8.5, stuck failing), Gaussian exploration noise 0.1 and SB3's target smoothing (0.02 /
# 0.05 with noise 0.05: 0.26), training failure penalty 20 as for PPO. TD3 learns (J from ~36
# to ~0.1) but not the planner's precision in this budget.
default:
  n_timesteps: 40000
  policy: MlpPolicy
  n_envs: 4
  reward_scale: 1.0
  train_env_kwargs:
    penalty: 20.0
  learning_rate: 3.0e-4
  buffer_size: 100000
  learning_starts: 1000
  batch_size: 256
  gamma: 1.0
  tau: 0.01
  train_freq: 1
  gradient_steps: 1
  noise_type: normal
  noise_std: 0.1
  policy_kwargs:
    net_arch: [64, 64]
bounce: {}
climb: {}
