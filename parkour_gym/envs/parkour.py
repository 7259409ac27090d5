"""The ParkourBot as a Gymnasium environment that steps impact to impact."""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from parkour_gym.errors import ImpactError
from parkour_gym.parkourbot import PAPER_X0, fly, rebound
from parkour_gym.tasks import PAPER_CLIMB_STEP, Task, make_task

#: Action conventions: the paper's leg angle, or the angle below horizontal toward the wall ahead.
ACTION_MODES = ("paper", "toward_wall")

#: Default reward, per impact not flown, of an episode that ends at an infeasible impact.
DEFAULT_PENALTY = 1.0


class ParkourBotEnv(gym.Env[np.ndarray, np.ndarray]):
    """
    ## Description

    The ParkourBot of Long, Murphey and Lynch (2011): a point mass in ballistic flight in a
    vertical chute with walls at `q1 = ±d`, pushed off a wall at every impact by a springy leg of
    length `l`. One `step` is one ballistic flight plus one impact: the action chooses the leg
    angle of the coming impact. The physics is `parkour_gym.parkourbot`; the stage cost is the
    `parkour_gym.tasks.Task` the planner optimizes, so an episode's return is exactly `-J` of
    the angles taken.

    Registered ids: `ParkourBot-Bounce-v0` (paper VI-B, tracking the mirrored start state at
    every impact), `ParkourBot-BounceTerminal-v0` (VI-A, only the last impact counts) and
    `ParkourBot-Climb-v0` (VI-C, climbing `h` per impact with `E = m g h`).

    ## Action Space

    `Box(shape=(1,), float32)`: the leg angle of the coming impact in radians.

    - `action_mode="paper"` (default): the paper's angle `theta`, clockwise from the +q1 axis,
      in `[0, pi]`; the right wall needs `theta < pi/2`, the left wall `theta > pi/2`.
    - `action_mode="toward_wall"`: the angle `phi` below the horizontal, toward the wall being
      approached, in `[0, pi/2]`; `theta = phi` at the right wall, `pi - phi` at the left.
      The same number bounces symmetrically off both walls.

    With `energy_action=True` the action has shape `(2,)`: the angle, then the impact's energy
    input `E` in `energy_bounds` (default `[-0.5, 0.5]`), replacing the task's energy.

    Actions outside the space are clipped to it, as Gymnasium's `Pendulum-v1` and
    `MountainCarContinuous-v0` do; a non-finite action raises `ValueError`.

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

    After `reset` the state is the start state. `info["state"]` is the exact float64 state.
    After the last impact the target repeats the last one.

    ## Rewards

    `-L_k(x_k^+, tau_k)`, the task's stage cost of the impact just made (0 before the last
    impact of the terminal task). An infeasible impact gives `-penalty * (N - k + 1)`
    (`penalty` per impact not flown, default 1).

    ## Starting State

    `x0` (default the paper's `[-1, -0.5, 1, 1]`), plus Gaussian noise of standard deviation
    `start_noise` on each component, drawn from `self.np_random`.

    ## Episode End

    Termination after the task's `N` impacts, or at an infeasible impact (then
    `info["failure"]` is the reason, e.g. `"leg_points_away"`, and the observation is the last
    feasible state). There is no truncation.

    ## Info

    `state` (float64 post-impact state), `impact` (impacts done), `impact_time`, `flight_time`
    (duration of the last flight, for semi-MDP discounting), `wall` (+1 right, -1 left, 0 after
    reset), `pre_impact_state`, `angle` (paper convention), `energy`, `stage_cost`, `failure`.

    ## Arguments

    | Parameter | Default | Description |
    |---|---|---|
    | `task` | `"bounce"` | `"bounce"`, `"bounce-terminal"` or `"climb"` |
    | `n_impacts` | 6 | `N` |
    | `x0` | `[-1, -0.5, 1, 1]` | start state |
    | `h` | 0.15 | climb step |
    | `Q`, `targets`, `energy`, `time_weight` | task's | see `parkour_gym.tasks.make_task` |
    | `m`, `g`, `l`, `d`, `floor`, `max_flight_time`, `energy_bounds` | paper's | model parameters |
    | `penalty` | 1.0 | reward per impact not flown after a failure (>= 0) |
    | `start_noise` | 0.0 | std of the start-state noise |
    | `energy_noise` | 0.0 | std of the noise added to each impact's energy input |
    | `action_mode` | `"paper"` | `"paper"` or `"toward_wall"` |
    | `energy_action` | `False` | add the energy input as a second action component |

    `reset(options=...)` accepts `x0`, `start_noise` and `energy_noise` overrides.

    ```python
    >>> import gymnasium as gym
    >>> import parkour_gym
    >>> env = gym.make("ParkourBot-Bounce-v0")
    >>> obs, info = env.reset(seed=0)
    >>> obs[:4]
    array([-1. , -0.5,  1. ,  1. ], dtype=float32)
    >>> obs, reward, terminated, truncated, info = env.step([math.pi / 4])
    >>> info["state"], float(reward)
    (array([ 1. , -0.5, -1. ,  1. ]), -0.0)

    ```

    ## Version History

    * v0: initial release.
    """

    metadata = {"render_modes": ["human", "rgb_array"], "render_fps": 2}

    def __init__(
        self,
        task: str = "bounce",
        n_impacts: int = 6,
        x0=PAPER_X0,
        h: float = PAPER_CLIMB_STEP,
        Q=None,
        targets=None,
        energy=None,
        time_weight: float = 0.0,
        m: float = 1.0,
        g: float = 1.0,
        l: float = 0.3,
        d: float | None = None,
        floor: float = -10.0,
        max_flight_time: float = 20.0,
        energy_bounds=(-0.5, 0.5),
        penalty: float = DEFAULT_PENALTY,
        start_noise: float = 0.0,
        energy_noise: float = 0.0,
        action_mode: str = "paper",
        energy_action: bool = False,
        render_mode: str | None = None,
    ):
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        for name, value in (("penalty", penalty), ("start_noise", start_noise),
                            ("energy_noise", energy_noise)):
            if not (isinstance(value, int | float) and math.isfinite(value) and value >= 0):
                raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        self.task: Task = make_task(
            task, n_impacts=n_impacts, x0=x0, h=h, Q=Q, targets=targets, energy=energy,
            time_weight=time_weight, m=m, g=g, l=l, d=d, floor=floor,
            max_flight_time=max_flight_time, energy_bounds=tuple(energy_bounds),
        )
        self.params = self.task.system.params
        self.penalty = float(penalty)
        self.start_noise = float(start_noise)
        self.energy_noise = float(energy_noise)
        self.action_mode = action_mode
        self.energy_action = bool(energy_action)
        self.render_mode = render_mode

        angle_high = math.pi if action_mode == "paper" else math.pi / 2
        low, high = [0.0], [angle_high]
        if self.energy_action:
            low.append(self.params.energy_bounds[0])
            high.append(self.params.energy_bounds[1])
        self.action_space = spaces.Box(np.array(low, np.float32), np.array(high, np.float32),
                                       dtype=np.float32)
        obs_low = np.full(9, -np.inf, np.float32)
        obs_high = np.full(9, np.inf, np.float32)
        obs_low[4], obs_high[4] = 0.0, 1.0
        self.observation_space = spaces.Box(obs_low, obs_high, dtype=np.float32)

        self._action_low = [float(v) for v in self.action_space.low]
        self._action_high = [float(v) for v in self.action_space.high]
        self._targets = self.task.targets
        self._state: tuple[float, float, float, float] = tuple(self.task.x0)
        self._tau = self.task.tau0
        self._k = 0
        self._done = False
        self._episode_energy_noise = self.energy_noise
        self._history: list[dict[str, Any]] = []
        self._renderer = None

    # -- conversions -------------------------------------------------------------------

    def angle_from_action(self, action_angle: float, v1: float) -> float:
        """The paper's ``theta`` for an action angle, given the horizontal velocity ``v1``."""
        if self.action_mode == "paper":
            return action_angle
        return action_angle if v1 > 0 else math.pi - action_angle

    def action_from_angle(self, theta: float, v1: float) -> float:
        """The action angle that applies the paper's ``theta`` when moving with ``v1``."""
        if self.action_mode == "paper":
            return theta
        return theta if v1 > 0 else math.pi - theta

    # -- Gymnasium API -----------------------------------------------------------------

    def _observation(self) -> np.ndarray:
        N = self.task.n_impacts
        target = self._targets[min(self._k, N - 1)]
        return np.array((*self._state, self._k / N, *target), dtype=np.float32)

    def _info(self, **extra) -> dict[str, Any]:
        info = {"state": np.array(self._state), "impact": self._k, "impact_time": self._tau}
        info.update(extra)
        return info

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = dict(options or {})
        unknown = set(options) - {"x0", "start_noise", "energy_noise"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; "
                             "use x0, start_noise, energy_noise")
        x0 = np.asarray(options.get("x0", self.task.x0), dtype=float)
        if x0.shape != (4,) or not np.isfinite(x0).all():
            raise ValueError(f"reset option x0 must be 4 finite numbers, got {x0.tolist()}")
        start_noise = float(options.get("start_noise", self.start_noise))
        self._episode_energy_noise = float(options.get("energy_noise", self.energy_noise))
        for name, value in (("start_noise", start_noise),
                            ("energy_noise", self._episode_energy_noise)):
            if not (math.isfinite(value) and value >= 0):
                raise ValueError(f"reset option {name} must be a finite number >= 0, got {value!r}")
        if start_noise > 0:
            x0 = x0 + start_noise * self.np_random.standard_normal(4)
        self._state = tuple(float(v) for v in x0)
        self._tau = self.task.tau0
        self._k = 0
        self._done = False
        self._episode_start = (np.array(self._state), self._tau)
        self._history = []
        if self.render_mode == "human":
            self.render()
        return self._observation(), self._info(flight_time=0.0, wall=0, failure=None)

    def step(self, action):
        if self._done:
            raise RuntimeError("step() called after the episode ended; call reset()")
        a = np.asarray(action, dtype=float).reshape(-1)
        if a.shape != self.action_space.shape:
            raise ValueError(f"action must have shape {self.action_space.shape}, got {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"action {a.tolist()} is not finite")
        k = self._k + 1
        q1, q2, v1, v2 = self._state
        angle = min(max(float(a[0]), self._action_low[0]), self._action_high[0])
        theta = self.angle_from_action(angle, v1)
        if self.energy_action:
            energy = min(max(float(a[1]), self._action_low[1]), self._action_high[1])
        else:
            energy = self.task.system.energy_at(k)
        if self._episode_energy_noise > 0:
            energy += self._episode_energy_noise * float(self.np_random.standard_normal())
        try:
            duration, *x_minus = fly(q1, q2, v1, v2, theta, self.params, k)
            x_plus = rebound(*x_minus, theta, energy, self.params, k)
        except ImpactError as err:
            self._done = True
            reward = -self.penalty * (self.task.n_impacts - k + 1)
            info = self._info(flight_time=0.0, wall=1 if v1 > 0 else -1, failure=err.reason,
                              pre_impact_state=np.array(self._state), angle=theta,
                              energy=energy, stage_cost=0.0, message=str(err))
            return self._observation(), reward, True, False, info
        tau = self._tau + duration
        stage = self.task.stage_cost(k, np.array(x_plus), tau)
        if self.render_mode is not None:
            self._history.append(dict(tau=tau, x_minus=x_minus, x_plus=x_plus, angle=theta))
        self._state, self._tau, self._k = x_plus, tau, k
        self._done = k == self.task.n_impacts
        info = self._info(flight_time=duration, wall=1 if v1 > 0 else -1, failure=None,
                          pre_impact_state=np.array(x_minus), angle=theta, energy=energy,
                          stage_cost=stage)
        if self.render_mode == "human":
            self.render()
        return self._observation(), -stage, self._done, False, info
