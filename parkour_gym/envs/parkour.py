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
    episode the return is exactly `-J` of the angles taken.

    Registered ids: `ParkourBot-Bounce-v0` (paper VI-B, tracking the mirrored start state at
    every impact), `ParkourBot-BounceTerminal-v0` (VI-A, only the last impact counts) and
    `ParkourBot-Climb-v0` (VI-C, climbing `h` per impact with `E = m g h`).

    ## Action Space

    `Box(shape=(1,), float32)`: the leg angle of the coming impact in radians.

    - `action_mode="paper"` (default): the paper's angle `theta`, clockwise from the +q1 axis,
      in `[0, pi]`; the right wall needs `theta < pi/2`, the left wall `theta > pi/2`.
    - `action_mode="toward_wall"`: the angle `phi` below the horizontal, toward the wall being
      approached, in `[0, pi/2]`; `theta = phi` at the right wall, `pi - phi` at the left.
      The same number bounces symmetrically off both walls. The training scripts (`agents/`)
      use this mode: every action in it points the leg at the wall ahead, whereas half of the
      paper-mode range is infeasible at each impact and which half alternates with the wall.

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

    ## Rewards

    `-L_k(x_k^+, tau_k)`, the task's stage cost (`Task.stage_cost`, the definition the
    planner's `J` sums) of the impact just made; for `ParkourBot-BounceTerminal-v0` it is 0
    before the last impact. An infeasible impact gives `-penalty * (N - k + 1)` (`penalty`
    per impact not flown, default 1).

    ## Starting State

    `x0` (default the paper's `[-1, -0.5, 1, 1]`), plus Gaussian noise of standard deviation
    `start_noise` on each component, drawn from `self.np_random` (4 standard normals, only
    when `start_noise > 0`). With `energy_noise > 0` each impact's energy input gets Gaussian
    noise of that standard deviation (1 standard normal per step).

    ## Episode End

    Termination after the task's `N` impacts, or at an infeasible impact: then
    `info["failure"]` is the reason (one of `parkour_gym.errors.FAILURE_REASONS`, e.g.
    `"leg_points_away"`), `info["message"]` the model's error message, the reward the penalty
    above, and the observation the last feasible state. There is no truncation.

    ## Info

    | Key | Meaning |
    |---|---|
    | `state` | exact post-impact state, float64 `(4,)` |
    | `impact` | impacts done `k` |
    | `impact_time` | `tau_k` |
    | `flight_time` | duration of the flight just flown (0 after `reset`, failure); for semi-MDPs |
    | `wall` | +1 right, -1 left wall of the impact (0 after `reset`) |
    | `pre_impact_state` | `x_k^-`, float64 `(4,)` (after `reset`, failure: the current state) |
    | `angle` | paper-convention `theta` applied (NaN after `reset`) |
    | `energy` | energy input applied, noise included (NaN after `reset`) |
    | `inputs` | the impact's full inputs `[theta, E]` applied (NaN after `reset`) |
    | `stage_cost` | `L_k` (0 after `reset` or a failure) |
    | `failure` | `None`, or the failure reason |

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
    | `penalty` | 1.0 | reward per impact not flown after a failure (>= 0) |
    | `start_noise` | 0.0 | std of the start-state noise |
    | `energy_noise` | 0.0 | std of the noise added to each impact's energy input |
    | `action_mode` | `"paper"` | `"paper"` or `"toward_wall"` |
    | `energy_action` | `False` | add the energy input as a second action component |
    | `drag` | 0.0 | quadratic air drag per unit mass; > 0 integrates each flight (`DRAG_SPEC`) |
    | `render_mode` | `None` | `"rgb_array"` or `"human"` |

    `reset(options=...)` accepts `x0`, `start_noise` and `energy_noise` for that episode.

    ## Rendering

    matplotlib (the `plot` extra), imported on the first render: the chute walls, the
    ballistic arcs flown so far, the leg at each impact, the impact numbers and the targets,
    drawn by `parkour_gym.plotting.draw_configuration` like the paper's Figs. 3 and 4.
    `"rgb_array"` returns a `uint8` frame of shape `(480, 480, 3)`; `"human"` shows it in a
    window when matplotlib's backend is interactive and does nothing otherwise (headless).

    ## Vectorized environment

    `gym.make_vec("ParkourBot-Bounce-v0", num_envs=n, vectorization_mode="vector_entry_point")`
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

    ```

    ## Version History

    * v0: initial release.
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
