# SAC hyperparameters in RL Baselines3 Zoo's format, one entry per environment id (see ppo.yml
# for the format: RL Zoo reads the entry of `--env`, else `default`, whole; `env_wrapper` and
# `env_kwargs` as there). Read as they are by `python -m rl_zoo3.train --algo sac --conf-file
# agents/hyperparams/sac.yml ...` and by `parkour-train --algo sac`.
#
# Chosen by the tuning study ("How the hyperparameters were chosen", docs/agents.md), on climb,
# seed 0, 40k env steps (one 64x64 update per 4 env steps: 4 envs, train_freq 1): learning
# rate 1e-3 (final J 0.108; 3e-4: 0.64), rewards unscaled (x100: 0.198, so no ScaleReward),
# default entropy target (-4: 0.225), training failure penalty 20 as for PPO. SAC learns (J from
# ~36 to ~0.1) but not the planner's precision in this budget. The other systems take the same
# settings in their agents' action mode (not tuned).
default: &default
  n_timesteps: 40000
  policy: MlpPolicy
  n_envs: 4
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
  env_wrapper:
    - agents.runs.AgentActions: {}
  env_kwargs:
    penalty: 20.0

ParkourBot-Climb-v0: &parkourbot
  <<: *default
  env_wrapper:
    - agents.runs.AgentActions: {action_mode: toward_wall}
ParkourBot-BounceTerminal-v0: *parkourbot
# Bounce: the best trial of the parkour-tune study bounce-sac (docs/hyperparameters.md, "Optuna
# studies": 8 trials of 40k steps, seed 0), final J 0.40, 0.36, 0.18 on seeds 0, 1, 2 where the
# entry above gives 0.74, 0.86, 0.58.
ParkourBot-Bounce-v0: &bounce
  <<: *parkourbot
  learning_rate: 0.0020925734022152094
  tau: 0.008139164075574508
  train_freq: 4
  ent_coef: auto
  policy_kwargs:
    net_arch: [400, 300]
  env_wrapper:
    - agents.runs.AgentActions: {action_mode: toward_wall}
    - agents.runs.ScaleReward: {scale: 10.0}
  env_kwargs:
    penalty: 1.0
# The -v1 ids (trainable defaults: this action mode, a failure penalty of 100) train the same.
ParkourBot-Climb-v1: *parkourbot
ParkourBot-Bounce-v1: *bounce
ParkourBot-BounceTerminal-v1: *parkourbot

Juggler-v0: *default
Juggler-Walk-v0: *default
Juggler-Height-v0: *default
Juggler-v1: *default
Juggler-Walk-v1: *default
Juggler-Height-v1: *default
Hopper-Stones-v0: *default
Hopper-Stones-v1: *default

# The -v2 ids (actions in [-1, 1] across the feasible set of the coming impact, rewards of order
# one) are made to learn with the clients' own defaults: their entries are SB3's defaults (what
# RL Zoo's own `default` entry gives) at 200k steps, with the agents' action wrapper (on -v2's
# Box(-1, 1) the identity) so that parkour-eval and agents.training.zoo's export rebuild the same chain.
ParkourBot-Climb-v2: &v2
  n_timesteps: 200000
  policy: MlpPolicy
  env_wrapper:
    - agents.runs.AgentActions: {}
ParkourBot-Bounce-v2: *v2
ParkourBot-BounceTerminal-v2: *v2
Juggler-v2: *v2
Juggler-Walk-v2: *v2
Juggler-Height-v2: *v2
Hopper-Stones-v2: *v2
