# TD3's search space for parkour-tune (agents/training/tune.py), after RL Zoo's sample_td3_params (format:
# search/sac.yml). noise_std is the Gaussian exploration noise of noise_type normal (the entry's).
learning_rate: {float: [1.0e-5, 3.0e-3], log: true}
batch_size: {categorical: [64, 128, 256, 512]}
tau: {float: [0.001, 0.08], log: true}
train_freq: {int: [1, 8]}
learning_starts: {categorical: [200, 1000, 5000]}
noise_std: {float: [0.01, 0.5], log: true}
target_policy_noise: {float: [0.02, 0.3], log: true}
reward_scale: {categorical: [1, 10, 100]}
env_kwargs.penalty: {categorical: [1.0, 20.0]}
policy_kwargs.net_arch: {categorical: {small: [64, 64], medium: [256, 256], big: [400, 300]}}
