# PPO's search space for parkour-tune (agents/training/tune.py), after RL Zoo's sample_ppo_params (format:
# search/sac.yml). batch_size must divide n_steps x n_envs (8 envs in the entry): every pair
# here does. learning_rate: constants or RL Zoo's linear decays lin_<value>.
n_steps: {categorical: [32, 64, 128, 256]}
batch_size: {categorical: [32, 64, 128, 256]}
n_epochs: {categorical: [5, 10, 20]}
learning_rate: {categorical: [lin_1e-3, lin_3e-4, 1.0e-3, 3.0e-4, 1.0e-4]}
gae_lambda: {categorical: [0.8, 0.9, 0.95, 0.99, 1.0]}
clip_range: {categorical: [0.1, 0.2, 0.3]}
ent_coef: {categorical: [0.0, 1.0e-4, 1.0e-3, 1.0e-2]}
reward_scale: {categorical: [1, 10, 100]}
env_kwargs.penalty: {categorical: [1.0, 20.0]}
policy_kwargs.net_arch: {categorical: {small: [64, 64], medium: [256, 256]}}
policy_kwargs.log_std_init: {float: [-3.0, 0.0]}
