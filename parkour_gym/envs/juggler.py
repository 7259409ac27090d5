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
    along the normal. The impact keeps the position and sets `v+ = v - (1 + e) (v . n - u) n`
    with the restitution `e` (0.8). The physics is the definition
    `parkour_gym.systems.juggler`; the stage cost is the `parkour_gym.tasks.Task` the planner
    optimizes, so over a complete episode the return is exactly `-J` of the controls taken.

    Registered ids: `Juggler-v0` (`juggle`: a steady 1 m juggle, targets `[0, 0, 0, v*]`,
    `v* = sqrt(2 g)`), `Juggler-Walk-v0` (`juggle-walk`: carry the ball to `p1 = 0.2 sin(pi
    (k-1)/(N-1))` and back) and `Juggler-Height-v0` (`juggle-height`: raise the apex by 0.1 m
    per impact).

    ## Action Space

    `Box(shape=(2,), float32)`: `[phi, u]`, the tilt in radians in `[-pi/6, pi/6]` and the
    paddle speed in m/s in `[-2, 2]`. With `height_action=True` a third component sets the
    paddle height `h` in `height_bounds` (default `[-0.5, 0.5]` m). Actions outside the space
    are clipped to it; a non-finite action raises `ValueError`.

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

    `info["state"]` is the exact float64 state.

    ## Rewards

    `-L_k(x_k^+)`, the task's stage cost of the impact just made. An infeasible impact gives
    `-penalty * (N - k + 1)` (`penalty` per impact not flown, default 1).

    ## Starting State

    `x0` (default `[0, 1, 0, 0]`: dropped from 1 m), plus Gaussian noise of standard deviation
    `start_noise` on each component. With `restitution_noise > 0` each impact's restitution
    gets Gaussian noise of that standard deviation (1 standard normal per step).

    ## Episode End

    Termination after the task's `N` impacts, or at an infeasible impact: `info["failure"]` is
    then one of `never_reaches_paddle`, `flight_too_long`, `outside_workspace` (`|p1| > 1` at
    the impact), `paddle_not_approaching` (`v . n - u >= 0`) or `non_finite_input`, and
    `info["message"]` the model's message. There is no truncation.

    ## Info

    `state`, `impact`, `impact_time`, `flight_time`, `pre_impact_state`, `stage_cost`,
    `failure` as the ParkourBot's environments, `inputs` (the impact's full inputs `[phi, u,
    e, h]` applied, noise included; NaN after `reset`) and the same by name: `tilt`,
    `paddle_speed`, `restitution`, `paddle_height`.

    ## Arguments

    | Parameter | Default | Description |
    |---|---|---|
    | `task` | `"juggle"` | `"juggle"`, `"juggle-walk"` or `"juggle-height"` (set by the id) |
    | `n_impacts`, `x0`, `H`, `walk`, `rise`, `Q`, `targets`, `e`, `h` | task's | `make_juggler_task` |
    | `g`, `workspace`, `max_flight_time`, `height_bounds` | 9.81, 1, 10, (-0.5, 0.5) | parameters |
    | `penalty` | 1.0 | reward per impact not flown after a failure (>= 0) |
    | `start_noise` | 0.0 | std of the start-state noise |
    | `restitution_noise` | 0.0 | std of the noise added to each impact's restitution |
    | `height_action` | `False` | add the paddle height as a third action component |
    | `render_mode` | `None` | `"rgb_array"` or `"human"` |

    `reset(options=...)` accepts `x0`, `start_noise` and `restitution_noise` for that episode.

    ## Rendering

    matplotlib (the `plot` extra): the ball's arcs, the tilted paddle at each impact, the
    impact numbers and the targets. `"rgb_array"` returns a `uint8` frame `(480, 480, 3)`.

    ## Vectorized environment

    `gym.make_vec("Juggler-v0", num_envs=n, vectorization_mode="vector_entry_point")` gives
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

    ```

    ## Version History

    * v0: initial release.
    """

    default_task = "juggle"


class JugglerVectorEnv(ImpactVectorEnv):
    """``num_envs`` jugglers stepped together in numpy, one impact per ``step`` (see
    :class:`~parkour_gym.envs.impact.ImpactVectorEnv` for autoreset, seeds and info)."""

    single_env_class = JugglerEnv
