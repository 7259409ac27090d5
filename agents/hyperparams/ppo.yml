default:
  n_timesteps: 100000
  policy: MlpPolicy
  n_envs: 8
  reward_scale: 1.0
  n_steps: 64
  batch_size: 128
  n_epochs: 10
  gamma: 1.0
  gae_lambda: 0.95
  learning_rate: 3.0e-4
  clip_range: 0.2
  ent_coef: 0.0
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -1.0
bounce: {}
climb: {}
