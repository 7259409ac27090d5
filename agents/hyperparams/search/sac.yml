# SAC's search space for parkour-tune (agents/training/tune.py), after RL Zoo's sample_sac_params: one key
# per hyperparameter of agents/hyperparams/sac.yml's entry (dotted: a key inside a mapping of the
# entry; reward_scale: the ScaleReward wrapper's scale), each {float|int: [low, high], log: bool}
# or {categorical: [choices] | {name: value}}. Every key not here keeps the entry's value (gamma
# stays 1: the tasks' episodes are a few impacts long and J is their undiscounted sum).
learning_rate: {float: [1.0e-5, 3.0e-3], log: true}
batch_size: {categorical: [64, 128, 256, 512]}
tau: {float: [0.001, 0.08], log: true}
train_freq: {int: [1, 8]}
learning_starts: {categorical: [200, 1000, 5000]}
ent_coef: {categorical: [auto, auto_0.1, auto_0.01]}
reward_scale: {categorical: [1, 10, 100]}
env_kwargs.penalty: {categorical: [1.0, 20.0]}
policy_kwargs.net_arch: {categorical: {small: [64, 64], medium: [256, 256], big: [400, 300]}}
