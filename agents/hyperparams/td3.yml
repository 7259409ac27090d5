# TD3 hyperparameters in RL Baselines3 Zoo's format, one entry per environment id (see ppo.yml
# for the format: RL Zoo reads the entry of `--env`, else `default`, whole; `env_wrapper` and
# `env_kwargs` as there). Read as they are by `python -m rl_zoo3.train --algo td3 --conf-file
# agents/hyperparams/td3.yml ...` and by `parkour-train --algo td3`.
#
# Chosen by the tuning study ("How the hyperparameters were chosen", docs/agents.md), on climb,
# seed 0, 40k env steps (one 64x64 update per 4 env steps: 4 envs, train_freq 1): learning
# rate 3e-4 (final J 0.092; 1e-3: 0.44, best 0.04 at 16k then drifting up), rewards unscaled
# (x100: 8.5, stuck failing; so no ScaleReward), Gaussian exploration noise 0.1 and SB3's target
# smoothing (0.02 / 0.05 with noise 0.05: 0.26), training failure penalty 20 as for PPO. TD3
# learns (J from ~36 to ~0.1) but not the planner's precision in this budget. The other systems
# take the same settings in their agents' action mode (not tuned).
default: &default
  n_timesteps: 40000
  policy: MlpPolicy
  n_envs: 4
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
  env_wrapper:
    - agents.runs.AgentActions: {}
  env_kwargs:
    penalty: 20.0

ParkourBot-Climb-v0: &parkourbot
  <<: *default
  env_wrapper:
    - agents.runs.AgentActions: {action_mode: toward_wall}
ParkourBot-BounceTerminal-v0: *parkourbot
# Bounce: the best trial of the parkour-tune study bounce-td3 (docs/hyperparameters.md, "Optuna
# studies": 8 trials of 40k steps, seed 0), final J 0.31, 0.42, 0.12 on seeds 0, 1, 2 where the
# entry above gives 0.74, 0.91, 1.41. On climb the same values gave 0.051, 0.022 and a crash
# (4.0) against 0.068, 0.196, 0.089: not adopted there.
ParkourBot-Bounce-v0: &bounce
  <<: *parkourbot
  learning_rate: 0.0026555610849989405
  learning_starts: 200
  batch_size: 64
  tau: 0.016513049705262805
  train_freq: 2
  noise_std: 0.02814958842683492
  target_policy_noise: 0.16277941009083055
  policy_kwargs:
    net_arch: [256, 256]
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
