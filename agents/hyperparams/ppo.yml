# PPO hyperparameters in RL Baselines3 Zoo's format, read as they are by both
#   python -m rl_zoo3.train --algo ppo --env ParkourBot-Climb-v0 --gym-packages parkour_gym \
#       --conf-file agents/hyperparams/ppo.yml
#   parkour-train --task climb --algo ppo
# One entry per environment id: RL Zoo reads the entry of `--env`, else `default`, whole (it does
# not merge `default` into an id's entry); the entries share their values through YAML anchors
# and merge keys (`<<: *default`). Besides SB3's arguments (and RL Zoo's n_timesteps, n_envs,
# policy): `env_wrapper`, applied in order outside the env's Monitor, names
# agents.runs.AgentActions (the agents' action mode, actions rescaled to [-1, 1]) and
# agents.runs.ScaleReward (training rewards times `scale`; the evaluations read the true returns);
# `env_kwargs` are the training envs' gym.make keywords (RL Zoo's evaluation env does not get
# them, nor does parkour-train's: evaluations report the task's true J with its own penalty).
#
# Chosen by the tuning study ("How the hyperparameters were chosen", docs/agents.md): SB3's
# defaults with a 64x64 net learn the nominal tasks only to J ~ 1e-2 in 100k steps; what got
# both tasks to the planner's cost in 200k steps was a smaller initial action std
# (log_std_init -2), a linearly decaying learning rate from 1e-3, rewards scaled by 100, and a
# training failure penalty of 20 per impact not flown (with the env's default penalty of 1 a
# crash after the first impact costs less than a poor surviving bounce, and PPO settled there).
# `default` (and the hopper, which has no tuned entry) take the same settings in the system's
# agents' action mode.
default: &default
  n_timesteps: 200000
  policy: MlpPolicy
  n_envs: 8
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
  env_wrapper:
    - agents.runs.AgentActions: {}
    - agents.runs.ScaleReward: {scale: 100.0}
  env_kwargs:
    penalty: 20.0

# The ParkourBot: the leg angle toward the wall ahead (one number bounces off both walls).
ParkourBot-Climb-v0: &parkourbot
  <<: *default
  env_wrapper:
    - agents.runs.AgentActions: {action_mode: toward_wall}
    - agents.runs.ScaleReward: {scale: 100.0}
ParkourBot-Bounce-v0: *parkourbot
ParkourBot-BounceTerminal-v0: *parkourbot
# The -v1 ids (trainable defaults: this action mode, a failure penalty of 100) train the same.
ParkourBot-Climb-v1: *parkourbot
ParkourBot-Bounce-v1: *parkourbot
ParkourBot-BounceTerminal-v1: *parkourbot

# The juggler's costs per impact are O(1) where the ParkourBot's are O(1e-3): rewards scaled by
# 10 instead of 100, and a wider first action std (log_std_init -1: 0.37 of the half-range) to
# find the paddle speed; measured in the README (juggle-height: J = 0.0023 at 100k steps, where
# the ParkourBot's settings gave J = 24 at 200k steps).
Juggler-v0: &juggler
  <<: *default
  policy_kwargs:
    net_arch: [64, 64]
    log_std_init: -1.0
  env_wrapper:
    - agents.runs.AgentActions: {action_mode: direct}
    - agents.runs.ScaleReward: {scale: 10.0}
# juggle-walk (the id the crossover and mismatch curves train) learns from 5e-4: at 1e-3 a seed's
# training return fell, after some 20-40 of its 391 updates, from about -15 to the crash's -100,
# its action mean pushed past the box's edge (raw means such as [2.5, 1.8]), where every sampled
# action clips to the same corner and PPO has no gradient back. 32 seeds of the curve's `ppo`
# group at 200k steps, nominal crashes (median final-evaluation J over the 32): lin_1e-3 17 (4.5;
# 2.3e-4 over the 15 that fly), n_steps 256 21, max_grad_norm 0.1 18, clip_range 0.1 9, n_epochs
# 4 6, lin_7e-4 3 (5.2e-4), lin_5e-4 0 (0.0023), lin_3e-4 0 (1.0: too slow for the budget)
# (measured at 5291d5b: `train_seeds` of the group with `--hyperparams`, `nominal_crashes`).
# With 5e-4 the mismatch curve's groups ppo, ppo-dr, ppo-dr-h4 crash 0, 1, 0 of 32 (measured at
# 058d0ea: `parkour-compare --backend jax --tasks juggle-walk --seeds 0-31 --mismatch g:0,0.3
# --n-episodes 10`, 244 s wall); seeds 32-63 of the `ppo` group: 1 crash, median J 0.0045
# (measured at 837a18d: `train_seeds`, `nominal_crashes`).
Juggler-Walk-v0:
  <<: *juggler
  learning_rate: lin_5e-4
Juggler-Height-v0: *juggler
Juggler-v1: *juggler
Juggler-Walk-v1: *juggler
Juggler-Height-v1: *juggler

# The stepping-stone hopper: the generic entry (not tuned).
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
