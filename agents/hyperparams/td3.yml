default:
  n_timesteps: 20000
  policy: MlpPolicy
  n_envs: 1
  reward_scale: 1.0
  learning_rate: 1.0e-3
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
