"""The ParkourBot's Gymnasium environments, single and vectorized (its user's manual).

The classes are :class:`~parkour_gym.envs.impact.ImpactEnv` and its vectorized twin, which
serve every system; this module gives them the ParkourBot's documentation and default task.
"""

from __future__ import annotations

from parkour_gym.envs.impact import DEFAULT_PENALTY, RENDER_SIZE, ImpactEnv, ImpactVectorEnv

__all__ = ["ACTION_MODES", "DEFAULT_PENALTY", "RENDER_SIZE", "ParkourBotEnv", "ParkourBotVectorEnv"]

#: Action conventions: the paper's leg angle, or the angle below horizontal toward the wall ahead.
ACTION_MODES = ("paper", "toward_wall")


class ParkourBotEnv(ImpactEnv):
    """
    ## Description

    The ParkourBot of Long, Murphey and Lynch (2011), Section VI: a point mass in ballistic
    flight in a vertical chute with walls at `q1 = ±d`, pushed off a wall at every impact by a
    springy leg of length `l`. One `step` is one ballistic flight plus one impact: the action
    chooses the leg angle of the coming impact. The physics is the ParkourBot's definition
    (`parkour_gym.systems.parkourbot`), stepped by the generic `parkour_gym.envs.impact.ImpactEnv`; the
    stage cost is the `parkour_gym.tasks.Task` the planner optimizes, so over a complete
    episode the return is exactly `-J` of the angles taken plus the failure penalty, if any.

    Registered ids, each in three versions (see Version History): `ParkourBot-Bounce-v0/v1/v2`
    (paper VI-B, tracking the mirrored start state at every impact),
    `ParkourBot-BounceTerminal-v0/v1/v2` (VI-A, only the last impact counts) and
    `ParkourBot-Climb-v0/v1/v2` (VI-C, climbing `h` per impact with `E = m g h`). The `-v0` ids
    keep the paper's convention (`action_mode="paper"`, `penalty=1`) so that earlier results
    reproduce; the `-v1` ids the angle toward the wall ahead (`action_mode="toward_wall"`,
    `penalty=100`); the `-v2` ids are the ones to train on with a client's own defaults: the
    action `Box(-1, 1)` across the feasible angles of the coming impact, rewards of order one.

    ## Action Space

    `Box(shape=(1,), float32)`: the leg angle of the coming impact in radians.

    - `action_mode="paper"` (v0's default): the paper's angle `theta`, clockwise from the +q1
      axis, in `[0, pi)`; the right wall needs `theta < pi/2`, the left wall `theta > pi/2`.
      Half of the range is infeasible at every impact and which half alternates with the wall,
      so every constant action fails by the second impact.
    - `action_mode="toward_wall"` (v1's default): the angle `phi` below the horizontal, toward
      the wall being approached, in `[0, pi/2)`; `theta = phi` at the right wall, `pi - phi` at
      the left. The same number bounces symmetrically off both walls and every action points
      the leg at the wall ahead. The training scripts (`agents/`) use this mode. From the
      default start every constant `phi` in `[0.13, 0.84]` flies all 6 impacts of bounce
      (`[0.11, 0.88]` on the climb), `pi/4` (`RescaleAction`'s 0) among them; flatter legs
      lose height at every bounce (`below_floor` from impact 3), steeper ones fly too long or,
      near the vertical, push the body up but not away from the wall (`rebound_into_wall`).

    The bounds are float32 numbers inside the mode's range (`parkour_gym.actions.float32_bounds`):
    `pi` and `pi/2` are not float32 numbers and the nearest ones lie above them, so the
    spaces' tops are the float32 numbers just below (`3.1415925`, `1.5707963`), and the
    environment clips to those same numbers. The top of a space, and `RescaleAction`'s `+1`,
    is therefore an action whose leg still points at its wall.

    With `energy_action=True` the action has shape `(2,)`: the angle, then the impact's energy
    input `E` in `energy_bounds` (default `[-0.5, 0.5]`), replacing the task's energy.

    The action is used at the precision it is given (a float64 array keeps float64). Actions
    outside the space are clipped to it, as Gymnasium's `Pendulum-v1` and
    `MountainCarContinuous-v0` clip theirs; a non-finite action raises `ValueError`.

    ## Observation Space

    `Box(shape=(9,), float32)`:

    | Num | Observation                                   | Min     | Max    |
    |-----|-----------------------------------------------|---------|--------|
    | 0   | `q1`, horizontal position after the impact    | -Inf    | Inf    |
    | 1   | `q2`, vertical position                       | -Inf    | Inf    |
    | 2   | `q1dot`, horizontal velocity                  | -Inf    | Inf    |
    | 3   | `q2dot`, vertical velocity                    | -Inf    | Inf    |
    | 4   | impacts done / `N`                            | 0       | 1      |
    | 5-8 | target post-impact state of the next impact   | -Inf    | Inf    |

    After `reset` the state is the start state. Entries 4-8 make the problem Markov: the
    stage cost depends on the impact index through its target and weight. After the last
    impact the target repeats the last one. `info["state"]` is the exact float64 state.
    `history=k` appends `k` blocks of 5 (`6` with `energy_action`): the start state and the
    clipped action of each of the last `k` impacts flown, newest first, zeros before
    (`docs/environments.md`, History in the observation).

    ## Rewards

    `-L_k(x_k^+, tau_k)`, the task's stage cost (`Task.stage_cost`, the definition the
    planner's `J` sums) of the impact just made; for `ParkourBot-BounceTerminal-v*` it is 0
    before the last impact. An infeasible impact `k` gives `-penalty * (N - k + 1)` (`penalty`
    per impact not flown: 1 in v0, 100 in v1). Rewards are not scaled: the return of a
    complete episode is `-J`.

    v1's penalty exceeds the stage cost of every feasible impact, so a failure at impact `k`
    costs more than any feasible way of flying impacts `k..N`: crashing is never cheaper than
    flying on, and failing at the first impact (600) costs more than any feasible episode. With
    the default parameters a feasible impact costs at most 63.2 on bounce and bounce-terminal
    and 52.6 on climb: the energy per unit mass `|v|^2/2 + g q2` is 1/2 after every bounce
    impact (`1/2 + 0.15 k` on the climb) and a feasible flight stays above `floor = -10`, so
    `|v|^2 <= 21` (22.8) and the height error is at most 9.5 (10.25). The largest stage cost
    found by searching (6 x 10^5 random toward-wall sequences, then the cross-entropy method)
    is 60.9 and 52.5: falling to the floor. v0's penalty of 1 is cheaper than many bad flights.

    ## Starting State

    `x0` (default the paper's `[-1, -0.5, 1, 1]`), plus Gaussian noise of standard deviation
    `start_noise` on each component, drawn from `self.np_random` (4 standard normals, only
    when `start_noise > 0`). With `energy_noise > 0` each impact's energy input gets Gaussian
    noise of that standard deviation (1 standard normal per step).

    ## Episode End

    Termination after the task's `N` impacts, or at an infeasible impact: then
    `info["failure"]` is the reason's code (table below), the reward the penalty above, the
    observation the last feasible state, and `env.unwrapped.last_failure_message` the model's
    message. There is no truncation.

    | `info["failure"]` | `failure_reasons[code - 1]` | the impact that cannot happen |
    |---|---|---|
    | 0 | (none) | |
    | 1 | `non_finite_input` | a state or input is NaN or infinite |
    | 2 | `no_horizontal_velocity` | `q1dot = 0`: no wall is ever reached |
    | 3 | `leg_points_away` | the leg does not point at the wall ahead |
    | 4 | `foot_cannot_reach` | the foot is already at or past the wall |
    | 5 | `flight_too_long` | the flight exceeds `max_flight_time` |
    | 6 | `below_floor` | the body falls below `floor` before the wall |
    | 7 | `leg_not_compressed` | the radial velocity at the impact is not negative |
    | 8 | `insufficient_energy` | `rdot^2 + 2 E / m < 0` |
    | 9 | `rebound_into_wall` | after the impact the body still moves into the wall |
    | 10 | `state_out_of_range` | the state after it exceeds float32's range (`world={"m": 1e-300}`) |

    `env.unwrapped.failure_reasons` is the column of names
    (`parkour_gym.errors.FAILURE_REASONS`, then the env's own `ENV_FAILURE_REASON`);
    `parkour_gym.envs.impact.failure_reason` turns a code into its name.

    ## Info

    The same keys, types and shapes at every `reset` and `step`, failure or not (a schema
    Minari's `DataCollector` can record):

    | Key | Type | Meaning |
    |---|---|---|
    | `state` | float64 `(4,)` | exact post-impact state |
    | `impact` | int | impacts done `k` |
    | `impact_time` | float | `tau_k` |
    | `flight_time` | float | duration of the flight just flown (0 after `reset`, failure); for semi-MDPs |
    | `wall` | int | +1 right, -1 left wall of the impact (0 after `reset`) |
    | `pre_impact_state` | float64 `(4,)` | `x_k^-` (after `reset`, failure: the current state) |
    | `angle` | float | paper-convention `theta` applied (NaN after `reset`) |
    | `energy` | float | energy input applied, noise included (NaN after `reset`) |
    | `inputs` | float64 `(2,)` | the impact's full inputs `[theta, E]` applied (NaN after `reset`) |
    | `stage_cost` | float | `L_k` (0 after `reset` or a failure) |
    | `failure` | int | 0, or the failure's code (Episode End) |

    The vector environment's info has the same keys as arrays of length `num_envs`: float64
    (`(num_envs, 4)` for the states, `(num_envs, 2)` for `inputs`), int64 for `impact`, `wall`
    and `failure`.

    ## Arguments

    Every argument is a keyword of `gym.make`; give them as JSON types (numbers, lists) so
    that `env.spec.to_json()` round-trips. The task's keywords and their defaults are those of
    `parkour_gym.systems.parkourbot.make_parkourbot_task` (the env passes them on, declaring
    none of them again); the others are the environment's.

    | Parameter | Default | Description |
    |---|---|---|
    | `task` | `"bounce"` | `"bounce"`, `"bounce-terminal"` or `"climb"` (set by the id) |
    | `n_impacts` | 6 | `N` |
    | `x0` | `[-1, -0.5, 1, 1]` | start state |
    | `h` | 0.15 | climb step |
    | `Q`, `targets`, `energy`, `time_weight` | task's | see `parkour_gym.tasks.make_task` |
    | `m`, `g`, `l`, `d`, `floor`, `max_flight_time`, `energy_bounds` | paper's | `parkourbot.SPEC` |
    | `penalty` | v0: 1.0, v1: 100.0 | reward per impact not flown after a failure (>= 0) |
    | `start_noise` | 0.0 | std of the start-state noise |
    | `energy_noise` | 0.0 | std of the noise added to each impact's energy input |
    | `action_mode` | v0: `"paper"`, v1: `"toward_wall"` | `"paper"` or `"toward_wall"` |
    | `energy_action` | `False` | add the energy input as a second action component |
    | `drag` | 0.0 | the model's quadratic air drag per unit mass; > 0 integrates each flight |
    | `world` | `None` | `{name: value}`: the parameters flown; the task keeps the model |
    | `parameter_noise` | `None` | `{name: std}`: each episode's world drawn (relative stds) |
    | `history` | 0 | `k` in 0..256: the last `k` impacts' (state, action) pairs (Observation Space) |
    | `render_mode` | `None` | `"rgb_array"` or `"human"` |

    The version's defaults are its registered keywords (`gym.spec(id).kwargs`); the class
    itself, built directly, has v0's. `reset(options=...)` accepts `x0`, `start_noise`,
    `energy_noise` and `world` for that episode.

    ## World and model

    `world={"m": 1.3}` flies the episodes with those parameter values (any of `m`, `g`, `l`,
    `d`, `floor`, `max_flight_time`, `drag`) while the task, its rewards (`-L_k` of the states
    flown), its energy `E = m g h` and the `-v2` map keep the model: `world={"drag": 0.05}`
    flies the drag ParkourBot against the drag-free model. `parameter_noise={"m": 0.1}` draws
    each episode's world at `reset` (relative std, redrawn into the domain, from `np_random`);
    `info["world"]` then reports the values flown (a dict of floats). Every bad name or value
    is a one-line `ValueError` at `gym.make`. Defaults unchanged: without these keywords the
    world is the model and the info has no `world` key. `docs/environments.md` (World and
    model) has the rules.

    ## Rendering

    matplotlib (the `plot` extra), imported on the first render: the chute walls, the
    ballistic arcs flown so far, the leg at each impact, the impact numbers and the targets,
    drawn by `parkour_gym.plotting.draw_configuration` like the paper's Figs. 3 and 4.
    `"rgb_array"` returns a `uint8` frame of shape `(480, 480, 3)`; `"human"` shows it in a
    window when matplotlib's backend is interactive and does nothing otherwise (headless).
    Without matplotlib `metadata["render_modes"]` is empty (so Gymnasium's `check_env` passes)
    and a `render_mode` raises `DependencyNotInstalled` naming the extra.

    ## Vectorized environment

    `gym.make_vec("ParkourBot-Bounce-v1", num_envs=n, vectorization_mode="vector_entry_point")`
    gives `ParkourBotVectorEnv`, batched in numpy, equal step by step to `n` of these.

    ```python
    >>> import math
    >>> import gymnasium as gym
    >>> import parkour_gym
    >>> env = gym.make("ParkourBot-Bounce-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs[:4]
    array([-1. , -0.5,  1. ,  1. ], dtype=float32)
    >>> obs, reward, terminated, truncated, info = env.step([math.pi / 4])
    >>> info["state"].round(12), abs(reward) < 1e-12
    (array([ 1. , -0.5, -1. ,  1. ]), True)
    >>> env = gym.make("ParkourBot-Bounce-v1")  # the angle toward the wall ahead
    >>> _ = env.reset(seed=0)
    >>> [round(env.step([math.pi / 4])[1], 12) for _ in range(6)]  # both walls: the same action
    [-0.0, -0.0, -0.0, -0.0, -0.0, -0.0]
    >>> _ = env.reset(seed=0)
    >>> obs, reward, terminated, truncated, info = env.step([1.5])  # a leg nearly vertical
    >>> reward, terminated, info["failure"], env.unwrapped.failure_reasons[info["failure"] - 1]
    (-600.0, True, 9, 'rebound_into_wall')

    ```

    ## Version History

    * v2: made to learn with any client's defaults (`feasible_actions=True`): the action is
      `Box(-1, 1, (1,))` (2 with `energy_action`) mapped onto the angles toward the wall ahead
      (`toward_wall`) that fly the coming impact and leave the next one flyable
      (`parkour_gym.feasible`: a bracketing search on the definition's compiled conditions),
      so every action flies the impact
      wherever some action does. With one action component (the angle) its interval is the
      conditions' exact feasible interval (to 8e-6 of the range) less a margin of 1e-3 of the
      range; with several, component by component (each over its values that the earlier
      ones leave feasible). The observation gains each component's interval (its ends, in
      the action mode's units; the whole range where none flies, or after the last impact).
      Rewards are `-reward_scale * L_k` (`env.unwrapped.reward_scale`; `info["stage_cost"]`
      stays the true `L_k`, and the evaluations divide the scale out: they report `J`). A crash
      is still possible where no action flies, beyond the one-impact lookahead, or from impact
      noise drawn after the action; how often, for a random policy and the planners, is
      `python -m agents.evaluation.crash_rates` (docs/crash-rates.md).
      Per task: `reward_scale` 0.1 (climb), 0.05 (bounce), 0.5 (bounce-terminal), about 1 /
      the median J of a uniform random v2 policy; `penalty` 30, 30, 10 per impact not flown,
      about 1 / N of the worst random v2 episode's J. Observation `Box(shape=(11,))`: entries
      0-8 as below, 9 and 10 the lower and upper end of the angle's interval (`phi`).
    * v1: trainable defaults: `action_mode="toward_wall"` (the angle toward the wall ahead) and
      `penalty=100` per impact not flown (above every feasible impact's stage cost); rewards
      unscaled. With every version: the info schema is fixed (Info), the float32 action
      bounds lie inside the feasible range, and bad reset options and actions are refused
      with a one-line `ValueError`, a start with `q1dot = 0` too (no action reaches a wall;
      it used to fail at the first step with `no_horizontal_velocity`).
    * v0: initial release (the paper's angle, `penalty=1`). Changed since, for every id: the
      info schema is fixed (`failure` an int code, 0 for none, where it was `None` or the reason
      string; `message` removed from `info`, kept as `env.unwrapped.last_failure_message`), and
      the float32 bounds of the action space moved one float32 step inside where float32
      rounded them out (`pi`: 3.1415927 -> 3.1415925; actions within 2e-7 of such a bound
      clip to it). The dynamics, rewards and other defaults are unchanged, and the evaluation
      records (`agents.evaluation.episodes`) keep reason strings, so earlier results reproduce.
    """

    default_task = "bounce"

    def angle_from_action(self, action_angle: float, v1: float) -> float:
        """The paper's ``theta`` (radians, clockwise from +q1) for an action angle moving with
        horizontal velocity ``v1`` (``action_mode`` ``"toward_wall"`` mirrors it at the left wall)."""
        return self.layout.to_inputs([action_angle, *self.layout.low[1:]], (0.0, 0.0, v1, 0.0))[0]

    def action_from_angle(self, theta: float, v1: float) -> float:
        """The action angle that applies the paper's ``theta`` when moving with ``v1``."""
        return float(self.layout.from_inputs([theta, *self.layout.low[1:]], (0.0, 0.0, v1, 0.0))[0])


class ParkourBotVectorEnv(ImpactVectorEnv):
    """``num_envs`` ParkourBots stepped together in numpy, one impact per ``step``.

    Each sub-environment is exactly :class:`ParkourBotEnv` with the same keyword arguments; the
    autoreset, seeding and info conventions are those of
    :class:`~parkour_gym.envs.impact.ImpactVectorEnv`.
    """

    single_env_class = ParkourBotEnv
