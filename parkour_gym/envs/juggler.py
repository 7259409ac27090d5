"""The bat juggler's Gymnasium environments, single and vectorized (its user's manual).

The classes are :class:`~parkour_gym.envs.impact.ImpactEnv` and its vectorized twin, which
serve every system; this module gives them the juggler's documentation and default task.
"""

from __future__ import annotations

from parkour_gym.envs.impact import ImpactEnv, ImpactVectorEnv

__all__ = ["JugglerEnv", "JugglerVectorEnv"]


class JugglerEnv(ImpactEnv):
    """
    ## Description

    Single-ball bat juggling (Long, Murphey and Lynch, Section III): a ball in ballistic flight
    under gravity `g = 9.81` is batted by a paddle at height `h` at every impact. One `step` is
    one flight (until the ball comes down to the paddle height) plus one impact: the action
    chooses the paddle's tilt `phi` (its normal is `[sin phi, cos phi]`) and its speed `u`
    along the normal. The impact keeps `p1`, puts the ball at the paddle's height (`p2 = h`
    exactly) and sets `v+ = v - (1 + e) (v . n - u) n` with the restitution `e` (0.8). The
    physics is the definition `parkour_gym.systems.juggler`; the stage cost is the
    `parkour_gym.tasks.Task` the planner optimizes, so over a complete episode the return is
    exactly `-J` of the controls taken plus the failure penalty, if any.

    Registered ids, each in three versions (see Version History): `Juggler-v0/v1/v2` (`juggle`:
    a steady 1 m juggle, targets `[0, 0, 0, v*]`, `v* = sqrt(2 g)`), `Juggler-Walk-v0/v1/v2`
    (`juggle-walk`: carry the ball to `p1 = 0.2 sin(pi (k-1)/(N-1))` and back) and
    `Juggler-Height-v0/v1/v2` (`juggle-height`: raise the apex by 0.1 m per impact). v0 and v1
    differ in the failure penalty only: 1 (v0), 100 (v1); v2 maps `Box(-1, 1)` onto the
    feasible tilts and speeds and scales the rewards.

    ## Action Space

    `Box(shape=(2,), float32)`: `[phi, u]`, the tilt in radians in `[-pi/6, pi/6]` and the
    paddle speed in m/s in `[-2, 2]`. With `height_action=True` a third component sets the
    paddle height `h` in `height_bounds` (default `[-0.5, 0.5]` m). The bounds are the float32
    numbers inside these ranges (`pi/6` is not one: the tilt's bounds are `±0.52359873`, one
    float32 step inside), and actions outside the space are clipped to those same numbers; a
    non-finite action raises `ValueError`. Every corner of the space is a feasible first
    impact from the default start.

    ## Observation Space

    `Box(shape=(9,), float32)`:

    | Num | Observation                                      | Min  | Max |
    |-----|--------------------------------------------------|------|-----|
    | 0   | `p1`, the ball's horizontal position after impact (m) | -Inf | Inf |
    | 1   | `p2`, vertical position (m)                      | -Inf | Inf |
    | 2   | `v1`, horizontal velocity (m/s)                  | -Inf | Inf |
    | 3   | `v2`, vertical velocity (m/s)                    | -Inf | Inf |
    | 4   | impacts done / `N`                               | 0    | 1   |
    | 5-8 | target post-impact state of the next impact      | -Inf | Inf |

    `info["state"]` is the exact float64 state. `history=k` appends `k` blocks of 6 (7 with
    `height_action`): the start state and the clipped action of each of the last `k` impacts
    flown, newest first, zeros before (`docs/environments.md`, History in the observation).

    ## Rewards

    `-L_k(x_k^+)`, the task's stage cost of the impact just made. An infeasible impact `k`
    gives `-penalty * (N - k + 1)` (`penalty` per impact not flown: 1 in v0, 100 in v1).
    Rewards are not scaled: the return of a complete episode is `-J`.

    v1's penalty exceeds the stage cost of every feasible impact found, so a failure at impact
    `k` costs more than flying impacts `k..N` in any way found: crashing is not cheaper than
    flying on, and failing at the first impact (600) costs more than any feasible episode
    found (at most 162). The largest stage cost found with the default parameters is 50.4
    (juggle-height: 48.2), the ball batted up at full paddle speed at every impact (14.4 m/s
    after the sixth, against `v* = 4.4`), searching 10^6 random control sequences per task,
    then the cross-entropy method and Powell ascent from the best. This is a measurement, not
    a bound: the paddle's speed limit bounds the ball's speed after impact 6 by 15.2 m/s and
    the stage cost by 213, far above what the search reaches. v0's penalty of 1 is cheaper
    than many bad impacts.

    ## Starting State

    `x0` (default `[0, 1, 0, 0]`: dropped from 1 m), plus Gaussian noise of standard deviation
    `start_noise` on each component. With `restitution_noise > 0` each impact's restitution
    gets Gaussian noise of that standard deviation (1 standard normal per step).

    ## Episode End

    Termination after the task's `N` impacts, or at an infeasible impact: `info["failure"]` is
    then the reason's code, the observation the last feasible state and
    `env.unwrapped.last_failure_message` the model's message. There is no truncation.

    | `info["failure"]` | `failure_reasons[code - 1]` | the impact that cannot happen |
    |---|---|---|
    | 0 | (none) | |
    | 1 | `non_finite_input` | a state or input is NaN or infinite |
    | 2 | `never_reaches_paddle` | the ball does not come down to the paddle height |
    | 3 | `flight_too_long` | the flight exceeds `max_flight_time` |
    | 4 | `outside_workspace` | `abs(p1) > workspace` at the impact |
    | 5 | `paddle_not_approaching` | `v . n - u >= 0`: the paddle does not meet the ball |
    | 6 | `state_out_of_range` | the state after it exceeds float32's range, the observation's |

    ## Info

    The same keys, types and shapes at every `reset` and `step`, failure or not:

    | Key | Type | Meaning |
    |---|---|---|
    | `state` | float64 `(4,)` | exact post-impact state |
    | `impact` | int | impacts done `k` |
    | `impact_time` | float | `tau_k` |
    | `flight_time` | float | duration of the flight just flown (0 after `reset`, failure) |
    | `pre_impact_state` | float64 `(4,)` | `x_k^-` (after `reset`, failure: the current state) |
    | `tilt`, `paddle_speed` | float | the inputs applied (NaN after `reset`) |
    | `restitution`, `paddle_height` | float | the same, noise included (NaN after `reset`) |
    | `inputs` | float64 `(4,)` | the same as one array `[phi, u, e, h]` |
    | `stage_cost` | float | `L_k` (0 after `reset` or a failure) |
    | `failure` | int | 0, or the failure's code (Episode End) |

    The vector environment's info has the same keys as arrays of length `num_envs` (float64;
    int64 for `impact` and `failure`).

    ## Arguments

    | Parameter | Default | Description |
    |---|---|---|
    | `task` | `"juggle"` | `"juggle"`, `"juggle-walk"` or `"juggle-height"` (set by the id) |
    | `n_impacts`, `x0`, `H`, `walk`, `rise`, `Q`, `targets`, `e`, `h` | task's | `make_juggler_task` |
    | `g`, `workspace`, `max_flight_time`, `height_bounds` | 9.81, 1, 10, (-0.5, 0.5) | parameters |
    | `penalty` | v0: 1.0, v1: 100.0 | reward per impact not flown after a failure (>= 0) |
    | `start_noise` | 0.0 | std of the start-state noise |
    | `restitution_noise` | 0.0 | std of the noise added to each impact's restitution |
    | `height_action` | `False` | add the paddle height as a third action component |
    | `world` | `None` | `{name: value}` (`g`, `workspace`, `max_flight_time`): the world flown |
    | `parameter_noise` | `None` | `{name: std}`: each episode's world drawn (relative stds) |
    | `history` | 0 | `k` in 0..256: the last `k` impacts' (state, action) pairs (Observation Space) |
    | `render_mode` | `None` | `"rgb_array"` or `"human"` |

    A version's defaults are its registered keywords (`gym.spec(id).kwargs`); the class itself,
    built directly, has v0's. `reset(options=...)` accepts `x0`, `start_noise`,
    `restitution_noise` and `world` for that episode. With `world` or `parameter_noise`,
    `info["world"]` reports the parameters flown (`docs/environments.md`, World and model).

    ## Rendering

    matplotlib (the `plot` extra): the ball's arcs, the tilted paddle at each impact, the
    impact numbers and the targets. `"rgb_array"` returns a `uint8` frame `(480, 480, 3)`.
    Without matplotlib `metadata["render_modes"]` is empty and a `render_mode` raises
    `DependencyNotInstalled` naming the extra.

    ## Vectorized environment

    `gym.make_vec("Juggler-v1", num_envs=n, vectorization_mode="vector_entry_point")` gives
    `JugglerVectorEnv`, batched in numpy, equal step by step to `n` of these.

    ```python
    >>> import gymnasium as gym
    >>> import parkour_gym
    >>> env = gym.make("Juggler-v0")
    >>> obs, info = env.reset(seed=0)
    >>> v_star = (2 * 9.81) ** 0.5
    >>> obs, reward, terminated, truncated, info = env.step([0.0, 0.2 / 1.8 * v_star])
    >>> info["state"].round(6).tolist(), abs(reward) < 1e-12
    ([0.0, 0.0, 0.0, 4.429447], True)
    >>> info["failure"], env.unwrapped.failure_reasons[0]
    (0, 'non_finite_input')

    ```

    ## Version History

    * v2: made to learn with any client's defaults (`feasible_actions=True`): the action is
      `Box(-1, 1, (2,))` mapped onto the tilts and speeds that fly the coming impact (the
      paddle approaches the ball) and leave the next one flyable (the ball comes down inside
      the workspace): the tilt over every tilt some speed completes, the speed over the speeds
      feasible with that tilt (the feasible set is a cross, which no box fits), so every
      action flies the impact wherever some action does; the intervals, the reward scale
      and the crashes are as in the ParkourBot's v2 (`ParkourBotEnv`'s Version History).
      `reward_scale` 0.03, `penalty` 10 per impact not flown. Observation `Box(shape=(13,))`:
      entries 0-8 as below, 9-12 the tilt's and the speed's lower ends, then their upper ends
      (the speed's at the tilt's middle).
    * v1: a failure penalty of 100 per impact not flown (above every feasible impact's stage
      cost found, 50.4); rewards unscaled. With every version: the info schema is fixed, the
      float32 action bounds lie inside the ranges, and bad reset options and actions are
      refused with a one-line ``ValueError``.
    * v0: initial release (`penalty=1`). Changed since, for every id: the info schema is fixed
      (`failure` an int code, 0 for none, where it was `None` or the reason string; `message`
      removed from `info`, kept as `env.unwrapped.last_failure_message`), and the tilt's float32
      bounds moved one float32 step inside `[-pi/6, pi/6]` (actions within 5e-8 of them clip
      to them). The dynamics, rewards and other defaults are unchanged, and the evaluation
      records (`agents.evaluation.episodes`) keep reason strings, so earlier results reproduce.
    * Fixed for every version: the impact puts the ball exactly at the paddle's height. It kept
      the flight's `p2(T)`, which is `h` only to rounding, so a ball that left the paddle moving
      down (the paddle moving down faster than the ball) failed its next flight when `p2(T)`
      rounded to `h` or below it and, when it rounded above, flew a second impact after some
      1e-14 s. It now always fails there (`never_reaches_paddle`). In v2 this had made the
      feasible map jump with the state's last digits: under a uniform random v2 policy, a state
      moved by 1e-9 moved an interval's end by more than 5e-5 of the range at 38% of the
      states reached. Episodes that never send the ball down are unchanged up to rounding.
    """

    default_task = "juggle"


class JugglerVectorEnv(ImpactVectorEnv):
    """``num_envs`` jugglers stepped together in numpy, one impact per ``step`` (see
    :class:`~parkour_gym.envs.impact.ImpactVectorEnv` for autoreset, seeds and info)."""

    single_env_class = JugglerEnv
