"""The ParkourBot as a Gymnasium environment that steps impact to impact, single and vectorized.

One file holds the environment and its vectorized twin, as Gymnasium's ``cartpole.py`` does.
Neither holds physics or costs: :class:`ParkourBotEnv` calls the scalar
:func:`~parkour_gym.parkourbot.fly` and :func:`~parkour_gym.parkourbot.rebound` and
:meth:`Task.stage_cost <parkour_gym.tasks.Task.stage_cost>`; :class:`ParkourBotVectorEnv` calls
:func:`~parkour_gym.parkourbot.fly_and_rebound_batch` and
:meth:`Task.stage_cost_batch <parkour_gym.tasks.Task.stage_cost_batch>`.
"""

from __future__ import annotations

import math
from numbers import Real
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from parkour_gym.drag import fly_and_rebound_rows
from parkour_gym.errors import FAILURE_REASONS, ImpactError
from parkour_gym.parkourbot import PAPER_X0, ParkourBot, fly, fly_and_rebound_batch, rebound
from parkour_gym.tasks import PAPER_CLIMB_STEP, Task, make_task

#: Action conventions: the paper's leg angle, or the angle below horizontal toward the wall ahead.
ACTION_MODES = ("paper", "toward_wall")

#: Default reward, per impact not flown, of an episode that ends at an infeasible impact.
DEFAULT_PENALTY = 1.0

#: Size in pixels (width, height) of the ``rgb_array`` frames.
RENDER_SIZE = (480, 480)


class ParkourBotEnv(gym.Env[np.ndarray, np.ndarray]):
    """
    ## Description

    The ParkourBot of Long, Murphey and Lynch (2011), Section VI: a point mass in ballistic
    flight in a vertical chute with walls at `q1 = ±d`, pushed off a wall at every impact by a
    springy leg of length `l`. One `step` is one ballistic flight plus one impact: the action
    chooses the leg angle of the coming impact. The physics is `parkour_gym.parkourbot`; the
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
    | `stage_cost` | `L_k` (0 after `reset` or a failure) |
    | `failure` | `None`, or the failure reason |

    ## Arguments

    Every argument is a keyword of `gym.make`; give them as JSON types (numbers, lists) so
    that `env.spec.to_json()` round-trips.

    | Parameter | Default | Description |
    |---|---|---|
    | `task` | `"bounce"` | `"bounce"`, `"bounce-terminal"` or `"climb"` (set by the id) |
    | `n_impacts` | 6 | `N` |
    | `x0` | `[-1, -0.5, 1, 1]` | start state |
    | `h` | 0.15 | climb step |
    | `Q`, `targets`, `energy`, `time_weight` | task's | see `parkour_gym.tasks.make_task` |
    | `m`, `g`, `l`, `d`, `floor`, `max_flight_time`, `energy_bounds` | paper's | `ParkourBotParams` |
    | `penalty` | 1.0 | reward per impact not flown after a failure (>= 0) |
    | `start_noise` | 0.0 | std of the start-state noise |
    | `energy_noise` | 0.0 | std of the noise added to each impact's energy input |
    | `action_mode` | `"paper"` | `"paper"` or `"toward_wall"` |
    | `energy_action` | `False` | add the energy input as a second action component |
    | `drag` | 0.0 | quadratic air drag per unit mass; > 0 integrates each flight (`parkour_gym.drag`) |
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
        drag: float = 0.0,
        render_mode: str | None = None,
    ):
        if action_mode not in ACTION_MODES:
            raise ValueError(f"action_mode must be one of {ACTION_MODES}, got {action_mode!r}")
        for name, value in (("penalty", penalty), ("start_noise", start_noise),
                            ("energy_noise", energy_noise)):
            _check_non_negative(name, value)
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be one of {self.metadata['render_modes']}, "
                             f"got {render_mode!r}")
        self.task: Task = make_task(
            task, n_impacts=n_impacts, x0=x0, h=h, Q=Q, targets=targets, energy=energy,
            time_weight=time_weight, m=m, g=g, l=l, d=d, floor=floor,
            max_flight_time=max_flight_time, energy_bounds=tuple(energy_bounds), drag=drag,
        )
        self.params = self.task.system.params
        #: The flight of one step: the closed form, or the drag system's integration.
        self._fly = fly if isinstance(self.task.system, ParkourBot) else self._integrated_flight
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

        # The hot path works on Python floats, precomputed here.
        N = self.task.n_impacts
        self._n_impacts = N
        self._action_shape = self.action_space.shape
        #: Bounds the action is clipped to (float64, the space's float32 bounds).
        self._action_low = tuple(float(v) for v in self.action_space.low)
        self._action_high = tuple(float(v) for v in self.action_space.high)
        #: Observation entries 4..8 after ``k`` impacts, ``k = 0..N``.
        self._context = tuple(
            (k / N, *(float(v) for v in self.task.targets[min(k, N - 1)])) for k in range(N + 1)
        )
        #: The task's energy input of impact ``k`` at index ``k - 1``.
        self._task_energy = tuple(self.task.system.energy_at(k) for k in range(1, N + 1))
        self._x0 = tuple(float(v) for v in self.task.x0)
        self._state: tuple[float, ...] = self._x0
        self._tau = self.task.tau0
        self._k = 0
        self._done = True
        self._episode_energy_noise = self.energy_noise
        self._episode_start = (self._state, self._tau)
        #: ``(tau_k, x_k^-, x_k^+, theta_k)`` of the impacts so far, kept only for rendering.
        self._history: list[tuple[float, tuple, tuple, float]] = []
        self._figure = None
        self._window = None

    # -- conversions -------------------------------------------------------------------

    def angle_from_action(self, action_angle: float, v1: float) -> float:
        """The paper's ``theta`` (radians, clockwise from +q1) for an action angle.

        Args:
            action_angle: the action's angle in this env's ``action_mode`` (radians).
            v1: horizontal velocity ``q1dot`` before the flight (its sign picks the wall).
        """
        if self.action_mode == "paper":
            return action_angle
        return action_angle if v1 > 0 else math.pi - action_angle

    def action_from_angle(self, theta: float, v1: float) -> float:
        """The action angle that applies the paper's ``theta`` when moving with ``v1``.

        The inverse of :meth:`angle_from_action` (the map ``phi <-> pi - phi`` is its own
        inverse).
        """
        return self.angle_from_action(theta, v1)

    def _integrated_flight(self, q1, q2, v1, v2, theta, params, k):
        """:func:`~parkour_gym.parkourbot.fly`'s contract for the drag system (``drag > 0``)."""
        tau, x_minus = self.task.system.flight(k, np.array((q1, q2, v1, v2)), 0.0, (theta,))
        return (tau, *x_minus.tolist())

    # -- Gymnasium API -----------------------------------------------------------------

    def episode_options(self, options: dict | None) -> tuple[tuple[float, ...], float, float]:
        """Validate ``reset`` options: ``(x0, start_noise, energy_noise)`` of the episode.

        Raises:
            ValueError: for an unknown option or a value out of range.
        """
        if not options:
            return self._x0, self.start_noise, self.energy_noise
        unknown = set(options) - {"x0", "start_noise", "energy_noise"}
        if unknown:
            raise ValueError(f"unknown reset options {sorted(unknown)}; "
                             "use x0, start_noise, energy_noise")
        x0 = np.asarray(options.get("x0", self.task.x0), dtype=float)
        if x0.shape != (4,) or not np.isfinite(x0).all():
            raise ValueError(f"reset option x0 must be 4 finite numbers, got {x0.tolist()}")
        start_noise = options.get("start_noise", self.start_noise)
        energy_noise = options.get("energy_noise", self.energy_noise)
        for name, value in (("start_noise", start_noise), ("energy_noise", energy_noise)):
            _check_non_negative(f"reset option {name}", value)
        return tuple(x0.tolist()), float(start_noise), float(energy_noise)

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        x0, start_noise, self._episode_energy_noise = self.episode_options(options)
        if start_noise > 0:
            x0 = tuple((np.asarray(x0) + start_noise * self.np_random.standard_normal(4)).tolist())
        self._state = x0
        self._tau = self.task.tau0
        self._k = 0
        self._done = False
        self._episode_start = (x0, self._tau)
        self._history = []
        states = np.array(x0 + x0)
        info = {"state": states[:4], "impact": 0, "impact_time": self._tau, "flight_time": 0.0,
                "wall": 0, "pre_impact_state": states[4:], "angle": math.nan,
                "energy": math.nan, "stage_cost": 0.0, "failure": None}
        if self.render_mode == "human":
            self.render()
        return np.array(x0 + self._context[0], dtype=np.float32), info

    def step(self, action):
        if self._done:
            raise RuntimeError("step() called before reset() or after the episode ended; "
                               "call reset()")
        if type(action) is np.ndarray and action.shape == self._action_shape:
            a = action.tolist()
        else:
            a = np.asarray(action, dtype=float).reshape(-1).tolist()
            if len(a) != self._action_shape[0]:
                raise ValueError(f"action must have shape {self.action_space.shape}, got "
                                 f"{np.shape(action)}")
        angle = float(a[0])
        if not math.isfinite(angle):
            raise ValueError(f"action {a} is not finite: the leg angle must be a finite number")
        low, high = self._action_low, self._action_high
        angle = low[0] if angle < low[0] else high[0] if angle > high[0] else angle
        k = self._k + 1
        q1, q2, v1, v2 = self._state
        theta = angle if self.action_mode == "paper" else self.angle_from_action(angle, v1)
        if self.energy_action:
            energy = float(a[1])
            if not math.isfinite(energy):
                raise ValueError(f"action {a} is not finite: the energy input must be a finite "
                                 "number")
            energy = low[1] if energy < low[1] else high[1] if energy > high[1] else energy
        else:
            energy = self._task_energy[k - 1]
        if self._episode_energy_noise > 0:
            energy += self._episode_energy_noise * self.np_random.standard_normal()
        wall = 1 if v1 > 0 else -1
        try:
            duration, q1, q2, v1, v2 = self._fly(q1, q2, v1, v2, theta, self.params, k)
            x_plus = rebound(q1, q2, v1, v2, theta, energy, self.params, k)
        except ImpactError as err:
            self._done = True
            states = np.array(self._state + self._state)
            info = {"state": states[:4], "impact": self._k, "impact_time": self._tau,
                    "flight_time": 0.0, "wall": wall, "pre_impact_state": states[4:],
                    "angle": theta, "energy": energy, "stage_cost": 0.0, "failure": err.reason,
                    "message": str(err)}
            reward = -self.penalty * (self._n_impacts - k + 1)
            return np.array(self._state + self._context[self._k], dtype=np.float32), reward, \
                True, False, info
        x_minus = (q1, q2, v1, v2)
        tau = self._tau + duration
        stage = self.task.stage_cost(k, x_plus, tau)
        self._state, self._tau, self._k = x_plus, tau, k
        self._done = k == self._n_impacts
        states = np.array(x_plus + x_minus)
        info = {"state": states[:4], "impact": k, "impact_time": tau, "flight_time": duration,
                "wall": wall, "pre_impact_state": states[4:], "angle": theta, "energy": energy,
                "stage_cost": stage, "failure": None}
        if self.render_mode is not None:
            self._history.append((tau, x_minus, x_plus, theta))
            if self.render_mode == "human":
                self.render()
        return np.array(x_plus + self._context[k], dtype=np.float32), -stage, self._done, False, info

    # -- rendering ---------------------------------------------------------------------

    def render(self) -> np.ndarray | None:
        """The frame (``"rgb_array"``: uint8 ``(H, W, 3)``), or show it (``"human"``)."""
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                'You can specify the render_mode at initialization, e.g. gym.make("'
                f'{self.spec.id if self.spec else "ParkourBot-Bounce-v0"}", render_mode="rgb_array")'
            )
            return None
        if self.render_mode == "rgb_array":
            return self._draw()
        self._show()
        return None

    def _draw(self) -> np.ndarray:
        """Draw the episode so far with :func:`~parkour_gym.plotting.draw_configuration`."""
        from parkour_gym.plotting import draw_configuration

        if self._figure is None:
            Figure, FigureCanvasAgg = _agg_figure_classes()
            width, height = RENDER_SIZE
            self._figure = Figure(figsize=(width / 100, height / 100), dpi=100)
            FigureCanvasAgg(self._figure)
            self._figure.add_subplot()
        ax = self._figure.axes[0]
        ax.clear()
        x0, tau0 = self._episode_start
        taus = [h[0] for h in self._history]
        x_minus = np.array([h[1] for h in self._history]).reshape(-1, 4)
        x_plus = np.array([h[2] for h in self._history]).reshape(-1, 4)
        draw_configuration(ax, self.task.system, np.array(x0), tau0, taus, x_minus, x_plus,
                           [h[3] for h in self._history], targets=self.task.targets)
        ax.plot(self._state[0], self._state[1], "o", color="C3", ms=6)
        ax.set_title(f"{self.task.name}: impact {self._k} of {self._n_impacts}")
        self._figure.tight_layout()
        self._figure.canvas.draw()
        return np.asarray(self._figure.canvas.buffer_rgba())[:, :, :3].copy()

    def _show(self) -> None:
        """Show the frame in a pyplot window if the backend is interactive, else do nothing."""
        _agg_figure_classes()  # raises DependencyNotInstalled without matplotlib
        import matplotlib.pyplot as plt

        if not _interactive_backend(plt.get_backend()):
            return
        frame = self._draw()
        if self._window is None or not plt.fignum_exists(self._window[0].number):
            window = plt.figure("ParkourBot")
            axes = window.add_axes((0, 0, 1, 1))
            axes.set_axis_off()
            self._window = (window, axes.imshow(frame))
        else:
            self._window[1].set_data(frame)
        plt.pause(1 / self.metadata["render_fps"])

    def close(self) -> None:
        if self._window is not None:
            import matplotlib.pyplot as plt

            plt.close(self._window[0])
        self._window = None
        self._figure = None

    def __getstate__(self):
        state = self.__dict__.copy()
        state["_figure"] = state["_window"] = None  # matplotlib objects are redrawn on demand
        return state


class ParkourBotVectorEnv(VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """``num_envs`` ParkourBots stepped together in numpy, one impact per ``step``.

    Each sub-environment is exactly :class:`ParkourBotEnv` with the same keyword arguments
    (the vector env keeps one as its template for the task, spaces and options), stepped by
    :func:`~parkour_gym.parkourbot.fly_and_rebound_batch` with rewards from
    :meth:`~parkour_gym.tasks.Task.stage_cost_batch`.

    Autoreset: ``metadata["autoreset_mode"] = AutoresetMode.NEXT_STEP``, like Gymnasium's
    ``CartPoleVectorEnv``: the step that ends a sub-environment's episode returns its last
    observation; the next ``step`` ignores that sub-environment's action, resets it (to the
    task's ``x0`` with the constructor's noise, as ``ParkourBotEnv.reset()`` without options)
    and returns its start observation with reward 0 and ``terminated = truncated = False``.

    Seeds: ``reset(seed=s)`` seeds sub-environment ``i`` with ``s + i`` (a list of seeds
    seeds them one by one), as ``SyncVectorEnv`` does; each sub-environment has its own
    ``numpy.random.Generator`` made by ``gymnasium.utils.seeding.np_random``, the function
    ``Env.reset`` uses, and draws from it the same standard normals in the same order as a
    :class:`ParkourBotEnv` (4 at a reset when ``start_noise > 0``, 1 per step when
    ``energy_noise > 0``). So sub-environment ``i`` under seed ``s`` equals ``ParkourBotEnv``
    reset with seed ``s + i``, step by step, under the same actions. The draws are taken in
    blocks per sub-environment (:class:`_NormalStreams`) and nothing is drawn without noise.

    ``reset(options=...)`` takes the single env's options and applies them to every
    sub-environment until its next autoreset. ``info`` is a dict of arrays of length
    ``num_envs`` with the single env's keys (``failure`` an object array of ``None`` or reason
    strings; no ``message``); its arrays are read-only and fresh at every step.

    Rendering is not supported (``render_modes`` is empty).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, num_envs: int = 1, **kwargs: Any):
        """Args:
            num_envs: number of sub-environments (>= 1).
            **kwargs: the keyword arguments of :class:`ParkourBotEnv` (no ``render_mode``).
        """
        if not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if kwargs.get("render_mode") is not None:
            raise ValueError("ParkourBotVectorEnv does not render; use ParkourBotEnv with "
                             "render_mode")
        kwargs.pop("render_mode", None)
        template = ParkourBotEnv(**kwargs)
        self._template = template
        self.task: Task = template.task
        self.params = template.params
        self.penalty = template.penalty
        self.start_noise = template.start_noise
        self.energy_noise = template.energy_noise
        self.action_mode = template.action_mode
        self.energy_action = template.energy_action
        self.render_mode = None
        self.num_envs = int(num_envs)
        self.single_action_space = template.action_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.single_observation_space = template.observation_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)

        N = self.task.n_impacts
        self._n_impacts = N
        self._action_low = np.array(template._action_low)
        self._action_high = np.array(template._action_high)
        #: Row ``k``: the observation after ``k`` impacts, entries 4..8 (0..3 are overwritten
        #: by the state), float32 ``(N + 1, 9)``.
        self._observation_rows = np.array([(0.0,) * 4 + c for c in template._context],
                                          dtype=np.float32)
        #: Task energy of impact ``k`` at index ``k - 1``; index ``N`` pads autoreset rows.
        self._task_energy = np.array((*template._task_energy, 0.0))
        self._noisy = False  # whether some sub-environment has energy noise
        #: ``info["failure"]`` by failure code of ``fly_and_rebound_batch``.
        self._reasons = np.array((None, *FAILURE_REASONS), dtype=object)
        self._no_failure = np.full(self.num_envs, None, dtype=object)  # shared: it is read-only
        self._streams: _NormalStreams | None = None
        n = self.num_envs
        self._x = np.tile(self.task.x0, (n, 1))
        self._tau = np.full(n, self.task.tau0)
        self._k = np.zeros(n, dtype=np.int64)
        self._energy_noise = np.full(n, self.energy_noise)
        self._prev_done = np.zeros(n, dtype=bool)

    def angle_from_action(self, action_angle: np.ndarray, v1: np.ndarray) -> np.ndarray:
        """:meth:`ParkourBotEnv.angle_from_action` of a batch, shapes ``(num_envs,)``."""
        if self.action_mode == "paper":
            return action_angle
        return np.where(v1 > 0, action_angle, math.pi - action_angle)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        n = self.num_envs
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, int | np.integer):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"reset(seed=...) needs one seed per sub-environment ({n}), "
                                 f"got {len(seeds)}")
        if self._streams is None or seed is not None:
            self._streams = _NormalStreams(seeds)
        x0, start_noise, energy_noise = self._template.episode_options(options)
        self._x = np.tile(np.array(x0)[:, None], (1, n)).T  # column-contiguous, as steps give
        self._start_rows(np.arange(n), start_noise)
        self._tau = np.full(n, self.task.tau0)
        self._k = np.zeros(n, dtype=np.int64)
        self._energy_noise = np.full(n, energy_noise)
        self._prev_done = np.zeros(n, dtype=bool)
        self._noisy = energy_noise > 0
        self._x.flags.writeable = False
        info = self._info(self._x, self._x, np.full(n, np.nan), np.full(n, np.nan),
                          np.zeros(n), np.zeros(n), np.zeros(n, dtype=np.int64),
                          np.zeros(n, dtype=np.int64))
        return self._observation(), info

    def step(self, actions):
        if self._streams is None:
            raise RuntimeError("step() called before reset(); call reset()")
        a = np.asarray(actions, dtype=np.float64)
        if a.shape != self.action_space.shape:
            if a.size != self.num_envs * self.single_action_space.shape[0]:
                raise ValueError(f"actions must have shape {self.action_space.shape}, got "
                                 f"{a.shape}")
            a = a.reshape(self.action_space.shape)
        if not np.isfinite(a).all():
            bad = np.flatnonzero(~np.isfinite(a).all(axis=1)).tolist()
            raise ValueError(f"actions of sub-environments {bad} are not finite: leg angles "
                             "(and energy inputs) must be finite numbers")
        a = np.clip(a, self._action_low, self._action_high)
        x, k, reset_rows, N = self._x, self._k, self._prev_done, self._n_impacts
        theta = self.angle_from_action(a[:, 0], x[:, 2])
        energy = a[:, 1] if self.energy_action else np.take(self._task_energy, k)
        if self._noisy:
            noisy = np.flatnonzero(~reset_rows & (self._energy_noise > 0))
            energy[noisy] += self._energy_noise[noisy] * self._streams.take(noisy, 1)[:, 0]
        if isinstance(self.task.system, ParkourBot):
            duration, x_minus, x_plus, failure = fly_and_rebound_batch(x, theta, energy, self.params)
        else:
            duration, x_minus, x_plus, failure = fly_and_rebound_rows(self.task.system, x, theta,
                                                                      energy)
        # Failed rows come back with x_plus = x and duration = 0 (x is finite here), so the
        # state, time and impact count need no masking.
        ok = failure == 0
        self._k = k + ok
        self._tau = self._tau + duration
        stage = self.task.stage_cost_batch(np.clip(self._k, 1, N), x_plus, self._tau)
        if failure.any():
            stage[~ok] = 0.0
            reward = np.where(ok, -stage, -self.penalty * (N - k))
            terminated = ~ok | (self._k == N)
        else:
            reward = -stage
            terminated = self._k == N
        wall = np.where(x[:, 2] > 0, 1, -1)
        if reset_rows.any():
            x_plus[reset_rows] = self.task.x0
            self._start_rows(np.flatnonzero(reset_rows), self.start_noise, x_plus)
            x_minus[reset_rows] = x_plus[reset_rows]
            self._k[reset_rows] = 0
            self._tau[reset_rows] = self.task.tau0
            self._energy_noise[reset_rows] = self.energy_noise
            self._noisy = bool(self._energy_noise.any())
            theta[reset_rows] = energy[reset_rows] = np.nan
            reward[reset_rows] = stage[reset_rows] = duration[reset_rows] = 0.0
            wall[reset_rows] = failure[reset_rows] = 0
            terminated[reset_rows] = False
        self._x = x_plus
        self._prev_done = terminated
        info = self._info(x_plus, x_minus, theta, energy, stage, duration, wall, failure)
        return self._observation(), reward, terminated, np.zeros(self.num_envs, dtype=bool), info

    def _start_rows(self, rows: np.ndarray, start_noise: float, x: np.ndarray | None = None):
        """Add the start-state noise to ``x[rows]`` (default ``self._x``), drawn per row."""
        if start_noise > 0 and len(rows):
            x = self._x if x is None else x
            x[rows] += start_noise * self._streams.take(rows, 4)

    def _observation(self) -> np.ndarray:
        obs = np.take(self._observation_rows, self._k, axis=0)
        obs[:, :4] = self._x
        return obs

    def _info(self, state, x_minus, theta, energy, stage, duration, wall, failure):
        info = {"state": state, "impact": self._k, "impact_time": self._tau,
                "flight_time": duration, "wall": wall, "pre_impact_state": x_minus,
                "angle": theta, "energy": energy, "stage_cost": stage,
                "failure": np.take(self._reasons, failure) if failure.any() else self._no_failure}
        for value in info.values():
            value.flags.writeable = False
        return info


class _NormalStreams:
    """One standard-normal stream per sub-environment, drawn from its own generator in blocks.

    Stream ``i`` comes from ``gymnasium.utils.seeding.np_random(seeds[i])``, the generator
    ``Env.reset(seed=seeds[i])`` makes, created when first needed (nothing is made or drawn for
    an env without noise). ``Generator.standard_normal(b)`` yields the same numbers as ``b``
    successive scalar draws, so row ``i`` of :meth:`take` continues exactly the sequence a
    single environment with that generator would draw, while each generator is asked only
    once per block.
    """

    def __init__(self, seeds: list[int | None], block: int = 64):
        self.seeds = seeds
        self.generators: list[np.random.Generator | None] = [None] * len(seeds)
        self.block = block
        self.buffer = np.empty((len(seeds), block))
        self.cursor = np.full(len(seeds), block)

    def take(self, rows: np.ndarray, count: int) -> np.ndarray:
        """The next ``count`` draws of each stream in ``rows``: shape ``(len(rows), count)``."""
        for i in rows[self.cursor[rows] + count > self.block].tolist():
            if self.generators[i] is None:
                self.generators[i] = seeding.np_random(self.seeds[i])[0]
            left = self.buffer[i, self.cursor[i]:]
            fresh = self.generators[i].standard_normal(self.block - len(left))
            self.buffer[i] = np.concatenate([left, fresh])
            self.cursor[i] = 0
        columns = self.cursor[rows, None] + np.arange(count)
        self.cursor[rows] += count
        return self.buffer[rows[:, None], columns]


def _check_non_negative(name: str, value) -> None:
    if isinstance(value, bool) or not (isinstance(value, Real) and math.isfinite(value)
                                       and value >= 0):
        raise ValueError(f"{name} must be a finite number >= 0, got {value!r}")


def _agg_figure_classes():
    """``(Figure, FigureCanvasAgg)``, imported lazily, without touching pyplot's backend."""
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        from parkour_gym.plotting import require_matplotlib

        require_matplotlib()  # raises DependencyNotInstalled naming the "plot" extra
        raise
    return Figure, FigureCanvasAgg


def _interactive_backend(name: str) -> bool:
    """Whether matplotlib's backend ``name`` can open a window."""
    from matplotlib.backends import BackendFilter, backend_registry

    return name.lower() in backend_registry.list_builtin(BackendFilter.INTERACTIVE)
