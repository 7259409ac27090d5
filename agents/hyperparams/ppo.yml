# PPO hyperparameters per task (RL Baselines3 Zoo style: a task's entry updates `default`;
# a task without an entry, such as another system's, trains with `default` alone).
# Chosen by the tuning study in the README ("How the hyperparameters were chosen"): SB3's
# defaults with a 64x64 net learn the nominal tasks only to J ~ 1e-2 in 100k steps; what got
# both tasks to the planner's cost in 200k steps was a smaller initial action std
# (log_std_init -2), a linearly decaying learning rate from 1e-3, rewards scaled by 100, and a
# training failure penalty of 20 per impact not flown (with the env's default penalty of 1 a
# crash after the first impact costs less than a poor surviving bounce, and PPO settled there).
default:
  n_timesteps: 200000
  policy: MlpPolicy
  n_envs: 8
  reward_scale: 100.0
  train_env_kwargs:
    penalty: 20.0
  n_steps: 64
  batch_size: 128
  n_epochs: 10
  gamma: 1.0
  gae_lambda: 0.95
  learning_rate: lin_1e-3
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -2.0
bounce: {}
climb: {}
# The juggler's costs per impact are O(1) where the ParkourBot's are O(1e-3): rewards scaled by
# 10 instead of 100, and a wider first action std (log_std_init -1: 0.37 of the half-range) to
# find the paddle speed; measured in the README (juggle-height: J = 0.0023 at 100k steps, where
# the default entry's settings gave J = 24 at 200k steps).
juggle: &juggler
  reward_scale: 10.0
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -1.0
juggle-walk: *juggler
juggle-height: *juggler

