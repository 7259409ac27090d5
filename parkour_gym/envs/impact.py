"""One Gymnasium environment for every system of the class, single and vectorized.

Neither class holds physics, costs or a system's name: :class:`ImpactEnv` steps the world's
system (``task.system`` itself unless ``world`` or ``parameter_noise`` is given:
:mod:`parkour_gym.world`) with ``step`` (one flight and impact on Python floats) and takes its
reward from :meth:`Task.stage_cost <parkour_gym.tasks.Task.stage_cost>`, the model's task;
:class:`ImpactVectorEnv` steps ``step_batch`` with :meth:`Task.stage_cost_batch
<parkour_gym.tasks.Task.stage_cost_batch>`. What a system's environment looks like (its actions,
noise keyword, extra info keys) is its :class:`~parkour_gym.actions.EnvConvention`. Each
system's environment module subclasses these two with its user's manual as the docstring
(:mod:`parkour_gym.envs.parkour`, :mod:`parkour_gym.envs.juggler`).

The info schema, the same for every system and id, is :class:`ImpactEnv`'s.
"""

from __future__ import annotations

import importlib.util
import math
import os
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.error import DependencyNotInstalled
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from parkour_gym.actions import FLOAT32_MAX, ActionLayout, check_feasible_range, real_array
from parkour_gym.arguments import (
    NOISE_SIGMAS,
    check_history,
    check_non_negative,
    check_reward_scale,
    check_std,
)
from parkour_gym.errors import ENV_FAILURE_REASON, ImpactError, StateOutOfRange
from parkour_gym.feasible import FeasibleActions
from parkour_gym.tasks import Task, make_task, task_entry
from parkour_gym.world import (
    check_parameter_noise,
    check_world,
    draw_world,
    world_system,
)

#: Default reward, per impact not flown, of an episode that ends at an infeasible impact (the
#: classes' default, which the ``-v0`` ids keep; the ``-v1`` ids register their own).
DEFAULT_PENALTY = 1.0

#: Action dtypes the single env's fast path takes as they are.
_FLOAT_DTYPES = (np.dtype(np.float32), np.dtype(np.float64))

#: The render modes an environment with matplotlib (the ``plot`` extra) offers.
RENDER_MODES = ("human", "rgb_array")

#: Size in pixels (width, height) of the ``rgb_array`` frames.
RENDER_SIZE = (480, 480)


def failure_penalty(penalty: float, n_impacts: int, impacts_done):
    """The cost of an episode's failure: ``penalty`` per impact not flown, ``N - k + 1`` for a
    failure at impact ``k`` (``impacts_done = k - 1``); numbers or arrays."""
    return penalty * (n_impacts - impacts_done)


def out_of_range_detail(system, x_plus) -> str:
    """The message of a :class:`~parkour_gym.errors.StateOutOfRange` at ``x_plus`` (n,)."""
    i = int(np.argmax(np.abs(np.asarray(x_plus, dtype=float))))
    return (f"{system.state_names[i]} = {float(x_plus[i])!r} after the impact exceeds float32's "
            f"range ({FLOAT32_MAX:.4g}) of the observation")


def out_of_range_rows(x_plus: np.ndarray, failure: np.ndarray) -> np.ndarray:
    """The rows of ``x_plus`` (B, n) that flew (``failure == 0``) to a state beyond float32's
    range (B,) bool: the vector env's :class:`~parkour_gym.errors.StateOutOfRange` failures."""
    return (failure == 0) & ~(np.abs(x_plus) <= FLOAT32_MAX).all(axis=1)


def failure_reason(failure_reasons: tuple[str, ...], code: int) -> str | None:
    """The name of ``info["failure"]``'s ``code`` (``None`` for 0): ``failure_reasons[code - 1]``,
    with ``failure_reasons`` the environment's (``env.unwrapped.failure_reasons``)."""
    code = int(code)
    return None if code == 0 else failure_reasons[code - 1]


def available_render_modes() -> list[str]:
    """:data:`RENDER_MODES` if matplotlib can be imported, else none (found without importing it).

    The environments' ``metadata["render_modes"]``: Gymnasium's ``check_env`` renders every mode
    the metadata lists, so without the ``plot`` extra the metadata lists none and ``check_env``
    passes; asking for a ``render_mode`` then raises ``DependencyNotInstalled`` naming the extra.
    """
    try:
        found = importlib.util.find_spec("matplotlib") is not None
    except (ImportError, ValueError):
        found = False
    return list(RENDER_MODES) if found else []


class ImpactEnv(gym.Env[np.ndarray, np.ndarray]):
    """A task of any system, one impact per ``step`` (see the system's environment class).

    The ParkourBot's and the juggler's subclasses (:mod:`parkour_gym.envs.parkour`,
    :mod:`parkour_gym.envs.juggler`) are their manuals; a system without one, such as the
    stepping-stone hopper (``Hopper-Stones-v0/v1``), is served by this class as it is: its
    action is its controls within their bounds (the hopper's touchdown angle in ``[-0.8, 0.8]``
    rad and energy in ``[-2, 2]`` J), its observation the state, ``k / N`` and the next target
    (then, with ``history=k``, the last ``k`` impacts' start states and clipped actions,
    newest first, zeros before: ``docs/environments.md``, History in the observation),
    its reward ``-L_k``, and an infeasible impact ``k`` ends the episode with
    ``-penalty * (N - k + 1)``. ``world={name: value}`` and ``parameter_noise={name: std}`` (any
    system's) fly other parameter values than the model's, the task keeping the model
    (:mod:`parkour_gym.world`; ``docs/environments.md``, World and model): the episode flies
    :attr:`world_system`, the ``-v2`` map stays the model's, and ``info["world"]`` (only with these
    keywords, then at every ``reset`` and ``step``) is the dict of the values flown. The class's
    keyword defaults are the ``-v0`` ids'; each later version's id registers the keywords it
    changes (:attr:`parkour_gym.tasks.TaskEntry.versions`).

    Info schema. Every ``reset`` and ``step`` of every id returns the same keys with the same
    types and shapes, whether the impact failed or not (Minari's ``DataCollector`` and other
    recorders need a fixed schema: no ``None``, no object arrays, no key that comes and goes):

    ========================  =========================  ==========================================
    key                       single env                 vector env (``num_envs = B``)
    ========================  =========================  ==========================================
    ``state``                 float64 ``(n,)``           float64 ``(B, n)``
    ``impact``                int                        int64 ``(B,)``
    ``impact_time``           float                      float64 ``(B,)``
    ``flight_time``           float                      float64 ``(B,)``
    ``pre_impact_state``      float64 ``(n,)``           float64 ``(B, n)``
    side key (``wall``)       int (+1, -1; 0 at reset)   int64 ``(B,)``
    named inputs              float (NaN at reset)       float64 ``(B,)``
    ``inputs``                float64 ``(m,)``           float64 ``(B, m)``
    ``stage_cost``            float                      float64 ``(B,)``
    ``failure``               int                        int64 ``(B,)``
    ========================  =========================  ==========================================

    ``n`` is the state's length, ``m`` the number of the system's impact inputs; the side key
    and the named inputs are the system's :class:`~parkour_gym.actions.EnvConvention` (the
    ParkourBot's ``wall``, ``angle``, ``energy``). ``failure`` is a code: 0 for no failure, else
    ``1 + i`` for the reason ``failure_reasons[i]`` (the env attribute ``failure_reasons``, the
    system's reasons in the order its model checks them, the same codes as the system's
    ``step_batch``; then the env's own ``state_out_of_range``: a flown state beyond float32's
    range, the observation's, such as ``world={"m": 1e-300}`` gives,
    :class:`~parkour_gym.errors.StateOutOfRange`). :func:`failure_reason` turns a code back
    into its name. There is no ``message`` key: the single env keeps the model's message of
    its last failure as ``last_failure_message`` (``""`` until an episode of it fails; ``reset`` clears it).

    The hopper's failure codes: 1 ``non_finite_input``, 2 ``no_impact`` (the foot never reaches
    the stone), 3 ``leg_not_compressed``, 4 ``insufficient_energy``, 5 ``no_lift_off``,
    6 ``state_out_of_range``.

    The action space's bounds are float32 numbers inside each component's range
    (:func:`parkour_gym.actions.float32_bounds`; the hopper's ``0.8`` becomes ``0.79999995``)
    and the environment clips actions to those same numbers.

    Rendering needs matplotlib (the ``plot`` extra); without it ``metadata["render_modes"]`` is
    empty, so Gymnasium's ``check_env`` passes, and a ``render_mode`` raises
    ``DependencyNotInstalled`` naming the extra (nothing else needs matplotlib).

    Attributes:
        failure_reasons: the names of the failure codes: ``info["failure"] = c > 0`` is
            ``failure_reasons[c - 1]`` (the system's ``failure_reasons``).
        world: the env's world before parameter noise: every physical parameter's value.
        parameter_noise: the relative std of each parameter drawn at ``reset``.
        world_system: the system the current episode flies (``task.system``, the model, by
            default); episode_world: its parameters' values.
        last_failure_message: the model's message of the last failed impact (``""`` if the
            episode has not failed).

    Version History (``Hopper-Stones``; the other systems' are in their classes):

    * v2: made to learn with any client's defaults (``feasible_actions=True``): the action is
      ``Box(-1, 1, (2,))`` mapped onto the touchdown angles and energies that fly the coming
      impact and leave the next one flyable (:mod:`parkour_gym.feasible`), component by
      component; the observation gains the intervals (angle's and energy's lower ends, then
      upper ends); rewards ``-0.05 L_k`` (``info["stage_cost"]`` the true ``L_k``), a penalty
      of 15 per impact not flown. The ParkourBot's Version History says the rest.
    * v1: a failure penalty of 200 per impact not flown, above every feasible impact's stage
      cost found (at most 84.1, at the sixth impact, hopping far from the stones: 10^6
      random control sequences, then the cross-entropy method and Powell ascent; a
      measurement, not a bound), so crashing is not cheaper than hopping on and failing at
      the first impact (1200) costs more than any feasible episode found (at most 165);
      rewards unscaled. With every version: the info schema is fixed, the float32 action
      bounds lie inside the ranges, and bad reset options and actions are refused with a
      one-line ``ValueError`` (``docs/environments.md``).
    * v0: initial release (``penalty=1``). Changed since: the info schema is fixed
      (``failure`` an int code, 0 for none, where it was ``None`` or the reason string;
      ``message`` removed from ``info``, kept as ``last_failure_message``), and the angle's
      float32 bounds moved one float32 step inside ``[-0.8, 0.8]``. The dynamics, rewards and
      other defaults are unchanged; the evaluation records keep reason strings.
    """

    metadata = {"render_modes": available_render_modes(), "render_fps": 2}

    #: The task an id without ``task=`` uses (subclasses set their own).
    default_task = "bounce"

    def __init__(self, task: str | None = None, *, penalty: float = DEFAULT_PENALTY,
                 start_noise: float = 0.0, action_mode: str | None = None,
                 feasible_actions: bool = False, reward_scale: float = 1.0,
                 world: dict | None = None, parameter_noise: dict | None = None,
                 history: int = 0, render_mode: str | None = None, **kwargs):
        task = self.default_task if task is None else task
        convention = task_entry(task).convention
        noise_std = kwargs.pop(convention.noise_keyword, 0.0)
        optional = {key: kwargs.pop(key, False) for key in convention.optional_inputs}
        for name, value in (("penalty", penalty), ("start_noise", start_noise),
                            (convention.noise_keyword, noise_std)):
            check_non_negative(name, value)
        check_reward_scale("reward_scale", reward_scale)
        #: The impacts the observation stacks: its last ``history`` (state, action) pairs.
        self.history: int = check_history("history", history)
        if not isinstance(feasible_actions, bool | np.bool_):
            raise ValueError(f"feasible_actions must be True or False, got {feasible_actions!r}")
        if render_mode is not None and render_mode not in RENDER_MODES:
            raise ValueError(f"render_mode must be one of {list(RENDER_MODES)}, got {render_mode!r}")
        # The modes this process can render (none without matplotlib), read at construction.
        self.metadata = {**type(self).metadata, "render_modes": available_render_modes()}
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise DependencyNotInstalled(f"render_mode={render_mode!r} needs matplotlib, which is "
                                         'not installed; run `pip install "parkour-gym[plot]"`')
        if feasible_actions:  # before make_task generates any kernel
            check_feasible_range(convention, action_mode, f"task {task!r}")
        self.task: Task = make_task(task, **kwargs)
        system = self.task.system
        # The world flown, apart from the model (the task's system): parkour_gym.world's checks.
        named = check_world(system, world)
        #: The relative std of each parameter drawn at every reset (``parameter_noise``).
        self.parameter_noise: dict[str, float] = check_parameter_noise(system, parameter_noise)
        self._world_base = world_system(system, named, self.parameter_noise)
        #: The world's value of every physical parameter (the model's where ``world`` names
        #: none), around which ``parameter_noise`` draws.
        self.world: dict[str, float] = self._world_base.world_values()
        self._world_parameters = system.world_parameters
        #: Whether ``info`` reports ``"world"`` (``world`` or ``parameter_noise`` given).
        self._reports_world = world is not None or parameter_noise is not None
        #: The system the current episode flies, and its parameters' values.
        self.world_system = self._world_base
        self.episode_world: dict[str, float] = self.world
        self.convention = convention
        self.params = system.params
        self.penalty = float(penalty)
        self.start_noise = float(start_noise)
        self.noise_keyword = convention.noise_keyword
        self.impact_noise = float(noise_std)
        self.action_mode = convention.default_mode if action_mode is None else action_mode
        self.optional_actions = {k: bool(v) for k, v in optional.items()}
        self.layout = ActionLayout(convention, system, self.action_mode, optional)
        self.feasible_actions = bool(feasible_actions)
        self.reward_scale = float(reward_scale)
        #: The feasible-action map (:mod:`parkour_gym.feasible`) with ``feasible_actions``.
        self.feasible = FeasibleActions(system, self.layout) if self.feasible_actions else None
        # The convention's own keywords as attributes too (the ParkourBot's ``energy_noise``,
        # ``energy_action``).
        self.__dict__[convention.noise_keyword] = self.impact_noise
        self.__dict__.update(self.optional_actions)
        self.render_mode = render_mode

        a = len(self.layout.inputs)
        if self.feasible_actions:
            self.action_space = spaces.Box(-1.0, 1.0, (a,), dtype=np.float32)
        else:
            self.action_space = spaces.Box(np.array(self.layout.low, np.float32),
                                           np.array(self.layout.high, np.float32), dtype=np.float32)
        n = system.state_dim
        size = 2 * n + 1 + (2 * a if self.feasible_actions else 0)
        obs_low = np.full(size, -np.inf, np.float32)
        obs_high = np.full(size, np.inf, np.float32)
        obs_low[n], obs_high[n] = 0.0, 1.0
        if self.feasible_actions:  # the box's ends, each within the action mode's range
            obs_low[2 * n + 1:] = np.tile(np.array(self.layout.low, np.float32), 2)
            obs_high[2 * n + 1:] = np.tile(np.array(self.layout.high, np.float32), 2)
        # The history's pairs: the state's bounds, then the action box's (widened to hold 0,
        # the fill before the episode's first impacts: no shipped box needs it).
        pair_low = np.concatenate([obs_low[:n], np.minimum(self.action_space.low, 0)])
        pair_high = np.concatenate([obs_high[:n], np.maximum(self.action_space.high, 0)])
        self.observation_space = spaces.Box(
            np.concatenate([obs_low, np.tile(pair_low, self.history)]),
            np.concatenate([obs_high, np.tile(pair_high, self.history)]), dtype=np.float32)
        #: The action box's bounds as Python floats, which the history's actions are clipped to.
        self._action_bounds = tuple(zip(self.action_space.low.tolist(),
                                        self.action_space.high.tolist(), strict=True))
        #: The history's entries, ``history * (n + a)`` Python floats: the pairs ``(x_{k-i}^+,
        #: a_{k-i+1})``, ``i = 1..history``, newest first, zeros where ``k < i``.
        self._recent: tuple[float, ...] = (0.0,) * (self.history * (n + a))

        # The hot path works on Python floats, precomputed here.
        N = self.task.n_impacts
        self._n_impacts = N
        self._action_shape = self.action_space.shape
        #: Observation entries n.. after ``k`` impacts, ``k = 0..N``.
        self._context = tuple(
            (k / N, *(float(v) for v in self.task.targets[min(k, N - 1)])) for k in range(N + 1)
        )
        #: Impact ``k``'s full inputs before the action (the schedule; the controls the
        #: action does not set take the task's guess), at index ``k - 1``.
        self._base_inputs = tuple(tuple(system.impact_inputs(k, self.task.initial_guess[k - 1]))
                                  for k in range(1, N + 1))
        #: The feasible map's arguments for the coming impact after ``k`` impacts
        #: (:meth:`FeasibleActions.one_state`), made at its first use.
        self._feasible_calls: dict[int, tuple] = {}
        self._noise_index = (None if system.noise_input is None
                             else system.input_names.index(system.noise_input))
        self.check_impact_noise(convention.noise_keyword, self.impact_noise)
        self._info_inputs = tuple((key, system.input_names.index(name))
                                  for key, name in convention.info_inputs.items())
        self._side = convention.side
        reasons = tuple(system.failure_reasons)
        self.failure_reasons: tuple[str, ...] = (
            reasons if ENV_FAILURE_REASON in reasons else (*reasons, ENV_FAILURE_REASON))
        self._failure_codes = {reason: i + 1 for i, reason in enumerate(self.failure_reasons)}
        self.last_failure_message = ""
        # the x0 keyword passes the same checks as the reset option, before any episode
        self._x0 = self.check_start(self.task.x0, self.start_noise, "x0")
        self._state: tuple[float, ...] = self._x0
        self._tau = self.task.tau0
        self._k = 0
        self._done = True
        self._episode_noise = self.impact_noise
        self._episode_start = (self._state, self._tau)
        #: The whole action range as intervals ``(1, a, 2)`` (fractions): the map's after the
        #: last impact, and the observation's where no value flies.
        self._whole = np.tile([0.0, 1.0], (1, len(self.layout.inputs), 1))
        #: The current intervals' rows ``[[lo, hi], ...]`` as floats (``_intervals``), the
        #: whole range's, and the ends the observation shows (``feasible_actions``).
        self._interval_rows = self._whole_rows = self._whole[0].tolist()
        if self.feasible_actions:
            self._set_rows(self._whole_rows)
        #: ``(x0, (rows, shown))`` of the last start state seen: every reset without start
        #: noise starts there, and its map is the same (the model's, fixed per env).
        self._start_intervals: tuple = (None, None)
        #: ``(tau_k, x_k^-, x_k^+, u_k)`` of the impacts so far, kept only for rendering.
        self._history: list[tuple[float, tuple, tuple, tuple]] = []
        self._figure = None
        self._window = None

    # -- conversions -------------------------------------------------------------------

    def inputs_from_action(self, action, x) -> list[float]:
        """The input values (the layout's, e.g. the paper's ``theta``) an action applies at ``x``
        (with ``feasible_actions``: at the coming impact, through the feasible map at ``x``)."""
        a = [float(v) for v in np.ravel(action)]
        x = tuple(float(v) for v in np.ravel(x))
        if self.feasible_actions:
            a = self._feasible_action(a, x)
        return self.layout.to_inputs(a, x)

    def action_from_inputs(self, values, x) -> np.ndarray:
        """The action that applies the input ``values`` (the layout's inputs) at state ``x``
        (unclipped). With ``feasible_actions`` the inverse of the feasible map at the coming
        impact: outside ``[-1, 1]`` where a value lies outside its feasible interval (the
        components one by one, each interval given the earlier values)."""
        if not self.feasible_actions:
            return self.layout.from_inputs(values, x)
        x = tuple(float(v) for v in np.ravel(x))
        action = self.layout.from_inputs(values, x)
        f = self.feasible
        target = (action - f.low) / (f.high - f.low)
        args = self._feasible_args(x, self._k)
        unit = np.zeros(len(action))
        for j in range(len(action)):
            # the interval of component j given the earlier ones: map with them fixed
            box = f.intervals(*args) if j == 0 else self._intervals_given(args, unit, j)
            lo, hi = box[0, j]
            unit[j] = 0.0 if not hi > lo else 2.0 * (target[j] - lo) / (hi - lo) - 1.0
        return unit

    def _intervals_given(self, args, unit, j):
        """The intervals with components ``< j`` at the actions ``unit[:j]`` (clipped)."""
        f = self.feasible
        return f._run(*args, np.clip(unit, -1.0, 1.0)[None, :])[1]

    # -- the feasible map ----------------------------------------------------------------

    def _feasible_args(self, x, impacts_done: int):
        """``(x, base, next_base, look)`` of the coming impact after ``impacts_done`` impacts."""
        call = self._feasible_call(impacts_done)
        return np.array([x], dtype=float), call[1], call[2], call[3]

    def _feasible_call(self, impacts_done: int) -> tuple:
        """The feasible map's arguments (:meth:`FeasibleActions.one_state`) for the coming impact
        after ``impacts_done`` impacts."""
        call = self._feasible_calls.get(impacts_done)
        if call is None:
            k, N = impacts_done, self._n_impacts
            call = self.feasible.one_state(self._base_inputs[k],
                                           self._base_inputs[min(k + 1, N - 1)], k + 1 < N)
            self._feasible_calls[impacts_done] = call
        return call

    def feasible_intervals(self, x, impacts_done: int) -> np.ndarray:
        """Each action component's feasible interval at the coming impact from ``x`` after
        ``impacts_done`` impacts (:mod:`parkour_gym.feasible`), as fractions of the action
        mode's range, ``(1, a, 2)``: ``NaN`` where no value flies, the whole range after the
        last impact."""
        if impacts_done >= self._n_impacts:
            return self._whole
        return np.array([self.feasible.interval_of(x, self._feasible_call(impacts_done))])

    def _feasible_action(self, a, x) -> list[float]:
        """The layout action (``a`` floats) the unit action ``a`` (floats) maps to at ``x``."""
        f = self.feasible
        if self._k >= self._n_impacts:
            return f.to_actions(0.5 * (np.clip(a, -1, 1) + 1.0)).tolist()
        if f.m > 1:
            fractions = f.fractions(*self._feasible_args(x, self._k), np.array([a]))
            return f.to_actions(fractions)[0].tolist()
        if x is self._state or tuple(float(v) for v in x) == self._state:
            return f.action_on(a, self._interval_rows)
        return f.action_on(a, f.interval_of(x, self._feasible_call(self._k)))

    def _observe(self, x, k: int) -> np.ndarray:
        """The observation after ``k`` impacts at state ``x`` (and, with ``feasible_actions``,
        the intervals of the coming impact, computed here), then the history's pairs."""
        if not self.feasible_actions:
            return np.array(x + self._context[k] + self._recent, dtype=np.float32)
        if self._done:
            self._set_rows(self._whole_rows)
        elif k == 0 and x == self._start_intervals[0]:  # a reset to the last start state
            self._interval_rows, self._shown = self._start_intervals[1]
        else:  # feasible_intervals(x, k), without the array
            call = self._feasible_calls.get(k) or self._feasible_call(k)
            self._set_rows(self.feasible.interval_of(x, call))
            if k == 0:
                self._start_intervals = (x, (self._interval_rows, self._shown))
        return self._with_intervals(x, k)

    @property
    def _intervals(self) -> np.ndarray:
        """The feasible intervals at the current state (``feasible_actions``), fractions of the
        range ``(1, a, 2)`` (NaN: none; after the last impact: the whole range); fresh."""
        return np.array([self._interval_rows])

    def _set_rows(self, rows: list) -> None:
        """The current state's intervals as rows of floats (the step maps its action on them)
        and the ends the observation shows."""
        self._interval_rows = rows
        self._shown = self.feasible.shown_ends(rows)

    def _with_intervals(self, x, k: int) -> np.ndarray:
        lows, highs = self._shown
        return np.array(x + self._context[k] + lows + highs + self._recent, dtype=np.float32)

    def _remember(self, x, action) -> None:
        """Stack the pair of the impact just flown (its start state ``x`` and the ``action``
        given, clipped to the action box) in front of the history, dropping the oldest."""
        clipped = tuple(min(max(v, lo), hi) for v, (lo, hi) in zip(action, self._action_bounds,
                                                                     strict=True))
        kept = len(self._recent) - len(x) - len(clipped)
        self._recent = (*x, *clipped, *self._recent[:kept])

    # -- Gymnasium API -----------------------------------------------------------------

    def episode_options(self, options: dict | None) -> tuple[tuple[float, ...], float, float]:
        """Validate ``reset`` options: ``(x0, start_noise, impact noise std)`` of the episode.

        Options: ``x0`` (the start state, ``n`` real numbers), ``start_noise`` and the impact
        noise keyword (the convention's, e.g. ``energy_noise``; stds, finite numbers >= 0), and
        ``world`` (:meth:`world_option`). ``x0``'s conditions are the model's.
        ``x0`` must be finite, within float32's range (the observation holds it) and pass
        every flight condition of the system that depends on the state alone (the ParkourBot's
        ``q1dot != 0``: :meth:`~parkour_gym.system.HybridImpactSystem.start_failure`), and
        ``x0`` plus 40 start-noise stds must stay within float32's range too. Nothing of the
        env changes before the options are accepted.

        Raises:
            ValueError: one line naming the option and the value that is wrong.
        """
        if options is None:
            return self._x0, self.start_noise, self.impact_noise
        if not isinstance(options, dict):
            raise ValueError(f"reset options must be a dict, got {type(options).__name__}")
        names = {"x0", "start_noise", self.noise_keyword, "world"}
        unknown = [key for key in options if key not in names]
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown!r}; use {', '.join(sorted(names))}")
        start_noise = options.get("start_noise", self.start_noise)
        noise = options.get(self.noise_keyword, self.impact_noise)
        for name, value in (("start_noise", start_noise), (self.noise_keyword, noise)):
            check_std(f"reset option {name}", value)
        self.check_impact_noise(f"reset option {self.noise_keyword}", noise)
        self.world_option(options)
        if "x0" not in options:
            return self._x0, float(start_noise), float(noise)
        return self.check_start(options["x0"], start_noise, "reset option x0"), float(start_noise), \
            float(noise)

    def check_impact_noise(self, name: str, std: float) -> None:
        """A one-line ``ValueError`` naming ``name`` if ``std > 0`` on a system that declares no
        impact-noise input (``noise_input`` ``None``: nothing of its impacts to add noise to; a
        std of 0 is the absence of noise and passes)."""
        if std > 0 and self._noise_index is None:
            raise ValueError(f"{name} = {std!r}: the system of task {self.task.name!r} declares no "
                             "impact-noise input (its noise_input is None): nothing to add impact "
                             "noise to; give 0 or leave it out (start_noise still applies)")

    def world_option(self, options: dict | None) -> dict[str, float] | None:
        """The reset option ``world`` checked (:func:`parkour_gym.world.check_world`), or
        ``None`` when not given: that episode flies the env's world with these values, exactly
        (no ``parameter_noise`` is drawn for it)."""
        if not isinstance(options, dict) or "world" not in options:
            return None
        return check_world(self.task.system, options["world"], "reset option world")

    def _standard_normal(self) -> float:
        return float(self.np_random.standard_normal())

    def _start_world(self, option: dict[str, float] | None) -> None:
        """Set the episode's world: the option's, else drawn with ``parameter_noise`` (from
        ``np_random``, before the start noise), else the env's."""
        if option is not None:
            self.episode_world = {**self.world, **option}
            self.world_system = self._world_base.with_params(**option)
        elif self.parameter_noise:
            values = draw_world(self._world_parameters, self.world, self.parameter_noise,
                                self._standard_normal)
            self.episode_world = values
            self.world_system = self._world_base.with_params(
                **{name: values[name] for name in self.parameter_noise})
        else:
            self.episode_world, self.world_system = self.world, self._world_base

    def check_start(self, value, start_noise: float, what: str) -> tuple[float, ...]:
        """``value`` as a start state :meth:`episode_options` accepts, else one-line
        ``ValueError`` starting with ``what`` (the reset option, or the ``x0`` keyword)."""
        x0 = real_array(value, (self.task.system.state_dim,), what)
        reach = float(np.abs(x0).max()) + NOISE_SIGMAS * float(start_noise)
        if not reach <= FLOAT32_MAX:
            i = int(np.argmax(np.abs(x0)))
            name = self.task.system.state_names[i]
            raise ValueError(f"{what} = {x0.tolist()} is out of range: {name} = "
                             f"{float(x0[i])!r}{' plus the start noise' if start_noise else ''} exceeds "
                             f"float32's range ({FLOAT32_MAX:.4g}) of the observation")
        failure = self.task.system.start_failure(x0.tolist())
        if failure is not None:
            raise ValueError(f"{what} = {x0.tolist()} cannot start an impact whatever "
                             f"the action ({failure})")
        return tuple(x0.tolist())

    def _info(self, state, x_minus, impact, tau, duration, side, u, stage, failure):
        """The info dict (the module's schema): Python ints and floats, float64 arrays (``state``,
        ``x_minus`` and ``u`` hold Python floats, so ``np.array`` makes float64 arrays)."""
        n = len(state)
        arrays = np.array((*state, *x_minus, *u))  # one array, three views (the hot path)
        info = {"state": arrays[:n], "impact": impact, "impact_time": float(tau),
                "flight_time": float(duration), "pre_impact_state": arrays[n:2 * n]}
        if self._side is not None:
            info[self._side[0]] = side
        for key, i in self._info_inputs:
            info[key] = float(u[i])
        info["inputs"] = arrays[2 * n:]
        info["stage_cost"] = float(stage)
        info["failure"] = failure
        if self._reports_world:
            info["world"] = dict(self.episode_world)
        return info

    def _failure_code(self, err: ImpactError) -> int:
        """``info["failure"]`` of an error: ``1 +`` its reason's index in ``failure_reasons``."""
        try:
            return self._failure_codes[err.reason]
        except KeyError:
            raise ValueError(f"the system raised the failure {err.reason!r}, which its "
                             f"failure_reasons {self.failure_reasons} do not list") from err

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=None if seed is None else _check_seed(seed))
        x0, start_noise, self._episode_noise = self.episode_options(options)
        self._start_world(self.world_option(options))
        n = len(x0)
        if start_noise > 0:
            x0 = tuple((np.asarray(x0) + start_noise * self.np_random.standard_normal(n)).tolist())
        self._state = x0
        self._tau = self.task.tau0
        self._k = 0
        self._done = False
        self._episode_start = (x0, self._tau)
        self._history = []
        self._recent = (0.0,) * len(self._recent)
        self.last_failure_message = ""
        info = self._info(x0, x0, 0, self._tau, 0.0, 0, (math.nan,) * len(self._base_inputs[0]),
                          0.0, 0)
        if self.render_mode == "human":
            self.render()
        return self._observe(x0, 0), info

    def step(self, action):
        if self._done:
            raise RuntimeError("step() called before reset() or after the episode ended; "
                               "call reset()")
        if (type(action) is np.ndarray and action.shape == self._action_shape
                and action.dtype in _FLOAT_DTYPES):
            a = action.tolist()
            if not math.isfinite(sum(a)) and not all(math.isfinite(v) for v in a):
                real_array(action, self._action_shape, "action")  # raises, naming the entry
        else:
            a = real_array(action, self._action_shape, "action").tolist()
        k = self._k + 1
        x = self._state
        u = list(self._base_inputs[k - 1])
        given = a
        if self.feasible_actions:  # _feasible_action at the state, one call less for one component
            a = (self.feasible.action_on(a, self._interval_rows) if self.feasible.m == 1
                 else self._feasible_action(a, x))
        for i, value in zip(self.layout.inputs, self.layout.to_inputs(a, x), strict=True):
            u[i] = value
        if self._episode_noise > 0:
            u[self._noise_index] += self._episode_noise * float(self.np_random.standard_normal())
        side = (1 if x[self._side[1]] > 0 else -1) if self._side is not None else 0
        try:
            duration, x_minus, x_plus = self.world_system.step(k, x, u)
            if not all(-FLOAT32_MAX <= v <= FLOAT32_MAX for v in x_plus):  # NaN too
                raise StateOutOfRange(k, out_of_range_detail(self.task.system, x_plus))
        except ImpactError as err:
            self._done = True
            self.last_failure_message = str(err)
            info = self._info(x, x, self._k, self._tau, 0.0, side, u, 0.0, self._failure_code(err))
            reward = -self.reward_scale * failure_penalty(self.penalty, self._n_impacts, self._k)
            if self.feasible_actions:  # the episode is over: no coming impact
                self._set_rows(self._whole_rows)
                obs = self._with_intervals(x, self._k)
            else:
                obs = np.array(x + self._context[self._k] + self._recent, dtype=np.float32)
            return obs, reward, True, False, info
        tau = self._tau + duration
        stage = self.task.stage_cost(k, x_plus, tau)
        self._state, self._tau, self._k = x_plus, tau, k
        self._done = k == self._n_impacts
        if self.history:
            self._remember(x, given)
        info = self._info(x_plus, x_minus, k, tau, duration, side, u, stage, 0)
        if self.render_mode is not None:
            self._history.append((tau, x_minus, x_plus, tuple(u)))
            if self.render_mode == "human":
                self.render()
        return self._observe(x_plus, k), -self.reward_scale * stage, self._done, False, info

    # -- rendering ---------------------------------------------------------------------

    def render(self) -> np.ndarray | None:
        """The frame (``"rgb_array"``: uint8 ``(H, W, 3)``), or show it (``"human"``)."""
        if self.render_mode is None:
            gym.logger.warn(
                "You are calling render method without specifying any render mode. "
                'You can specify the render_mode at initialization, e.g. gym.make("'
                f'{self.spec.id if self.spec else task_entry(self.task.name).env_id}", '
                'render_mode="rgb_array")'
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
        n = len(x0)
        draw_configuration(ax, self.world_system, np.array(x0), tau0, [h[0] for h in self._history],
                           np.array([h[1] for h in self._history]).reshape(-1, n),
                           np.array([h[2] for h in self._history]).reshape(-1, n),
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
            window = plt.figure(self.convention.title)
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


#: The most sub-environments a vector env may have (``PARKOUR_GYM_MAX_ENVS`` overrides it),
#: checked from the argument before anything is made: each takes about :data:`ENV_BYTES`.
MAX_NUM_ENVS = 2**20
#: Bytes one sub-environment of a vector env holds about (its state, noise streams, info rows).
ENV_BYTES = 1024


def check_num_envs(num_envs) -> int:
    """``num_envs`` as a positive int at most :data:`MAX_NUM_ENVS` (or
    ``PARKOUR_GYM_MAX_ENVS``), else a one-line ``ValueError`` naming the argument, the estimate
    and the cap."""
    if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
        raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
    text = os.environ.get("PARKOUR_GYM_MAX_ENVS", "").strip()
    if text and (not text.isdigit() or int(text) < 1):
        raise ValueError(f"PARKOUR_GYM_MAX_ENVS={text!r}: expected a positive integer")
    cap = int(text) if text else MAX_NUM_ENVS
    if num_envs > cap:
        raise ValueError(f"num_envs = {int(num_envs)} exceeds the cap of {cap} sub-environments "
                         f"(they would take about {int(num_envs) * ENV_BYTES / 2**30:.3g} GiB; "
                         "PARKOUR_GYM_MAX_ENVS raises the cap)")
    return int(num_envs)


def _check_seed(seed) -> int:
    """A seed as an int >= 0 (Gymnasium's rule), else a one-line ``ValueError``."""
    if isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0:
        raise ValueError(f"a seed must be an integer >= 0 or None, got {seed!r}")
    return int(seed)


class ImpactVectorEnv(VectorEnv[np.ndarray, np.ndarray, np.ndarray]):
    """``num_envs`` copies of :class:`ImpactEnv` stepped together, one impact per step.

    Each sub-environment is exactly the single environment with the same keyword arguments
    (the vector env keeps one as its template for the task, spaces and options). A system with
    a compiled ``vector_step`` (every system with numba) is stepped by it: one compiled
    pass over the rows doing the action's inputs, the impact noise, the flight and impact (the
    scalar kernels the single env steps), the failure code, the stage cost, the reward, the
    autoreset and the observation. Otherwise the system's ``step_batch`` with rewards from
    :meth:`~parkour_gym.tasks.Task.stage_cost_batch` (numpy). Both give the single env's
    numbers bit for bit.

    Autoreset: ``metadata["autoreset_mode"] = AutoresetMode.NEXT_STEP``, like Gymnasium's
    ``CartPoleVectorEnv``: the step that ends a sub-environment's episode returns its last
    observation; the next ``step`` ignores that sub-environment's action, resets it (to the
    task's ``x0`` with the constructor's noise, as the single env's ``reset()`` without options)
    and returns its start observation with reward 0 and ``terminated = truncated = False``.

    Seeds: ``reset(seed=s)`` seeds sub-environment ``i`` with ``s + i`` (a list of seeds
    seeds them one by one), as ``SyncVectorEnv`` does; each sub-environment has its own
    ``numpy.random.Generator`` made by ``gymnasium.utils.seeding.np_random``, the function
    ``Env.reset`` uses, and draws from it the same standard normals in the same order as a
    single environment (``n`` at a reset when ``start_noise > 0``, 1 per step with impact
    noise). So sub-environment ``i`` under seed ``s`` equals the single env reset with seed
    ``s + i``, step by step, under the same actions. The draws are taken in blocks per
    sub-environment (:class:`_NormalStreams`) and nothing is drawn without noise.

    ``reset(options=...)`` takes the single env's options and applies them to every
    sub-environment until its next autoreset (``world`` too).

    Worlds (``world``, ``parameter_noise``: :mod:`parkour_gym.world`): each sub-environment
    draws its own world at every reset and autoreset from its own stream, before its start
    noise, as the single env does from ``np_random``; ``info["world"]`` is then a dict of
    read-only float64 arrays ``(num_envs,)``, one per parameter. Rows that fly one world are
    stepped by the compiled pass with that world's parameters; rows in different worlds by
    each world's ``step_batch`` (one call per world). ``info`` has the single env's keys, each an array
    of length ``num_envs`` (:class:`ImpactEnv`'s schema, its vector column: float64, or int64
    for ``impact``, the side key and ``failure``, the failure codes of ``failure_reasons``); its
    arrays are read-only and fresh at every step. A sub-environment reset by the autoreset
    reports its start (``failure`` 0, NaN inputs), as the single env's ``reset``.

    Rendering is not supported (``render_modes`` is empty).
    """

    metadata = {"render_modes": [], "autoreset_mode": AutoresetMode.NEXT_STEP}

    #: The single environment class each sub-environment equals.
    single_env_class = ImpactEnv

    def __init__(self, num_envs: int = 1, **kwargs: Any):
        """Args:
            num_envs: number of sub-environments (>= 1).
            **kwargs: the keyword arguments of the single environment (no ``render_mode``).
        """
        check_num_envs(num_envs)
        if kwargs.get("render_mode") is not None:
            raise ValueError(f"{type(self).__name__} does not render; use the single env with "
                             "render_mode")
        kwargs.pop("render_mode", None)
        template = self.single_env_class(**kwargs)
        self._template = template
        self.task: Task = template.task
        self.params = template.params
        self.penalty = template.penalty
        self.start_noise = template.start_noise
        self.impact_noise = template.impact_noise
        self.action_mode = template.action_mode
        self.layout = template.layout
        self.feasible_actions = template.feasible_actions
        self.reward_scale = template.reward_scale
        self.feasible = template.feasible
        self.world = template.world
        self.parameter_noise = template.parameter_noise
        self.history = template.history
        self.__dict__[template.noise_keyword] = template.impact_noise
        self.__dict__.update(template.optional_actions)
        self.render_mode = None
        self.num_envs = int(num_envs)
        self.single_action_space = template.action_space
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.single_observation_space = template.observation_space
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)

        N, n = self.task.n_impacts, self.task.system.state_dim
        self._n_impacts, self._n = N, n
        #: Row ``k``: the observation after ``k`` impacts, entries n.. (0..n-1 are overwritten
        #: by the state), float32 ``(N + 1, 2 n + 1)``.
        self._observation_rows = np.array([(0.0,) * n + c for c in template._context],
                                          dtype=np.float32)
        #: Impact ``k``'s inputs before the action at row ``k - 1``; row ``N`` pads reset rows.
        base = np.array(template._base_inputs)
        self._base_inputs = np.vstack([base, base[-1:]])
        self._noise_index = template._noise_index
        self._noisy = False  # whether some sub-environment has impact noise
        #: The names of ``info["failure"]``'s codes (the single env's, the system's).
        self.failure_reasons: tuple[str, ...] = template.failure_reasons
        self._range_code = template._failure_codes[ENV_FAILURE_REASON]
        self._streams: _NormalStreams | None = None
        self._fused = self._fused_arguments(template)
        self._x = np.tile(self.task.x0, (self.num_envs, 1))
        self._tau = np.full(self.num_envs, self.task.tau0)
        self._k = np.zeros(self.num_envs, dtype=np.int64)
        self._noise = np.full(self.num_envs, self.impact_noise)
        self._prev_done = np.zeros(self.num_envs, dtype=bool)
        #: Each row's feasible intervals of its coming impact (``feasible_actions``), fractions
        #: of the range ``(B, a, 2)`` (the single env's ``_intervals``).
        self._intervals = np.tile(template._whole, (self.num_envs, 1, 1))
        #: Each row's world: the system it flies, its parameters' values ``(B, p)`` (columns
        #: ``template.world``'s names) and whether it is not the env's own world.
        self._world_names = tuple(template.world)
        self._world_row = np.array([template.world[name] for name in self._world_names])
        self._row_systems = [template._world_base] * self.num_envs
        self._row_world = np.tile(self._world_row, (self.num_envs, 1))
        self._off_base = np.zeros(self.num_envs, dtype=bool)
        #: ``(system, kernel, P)`` of the last world the fused step flew.
        self._fused_world = None
        #: Each row's history entries (the single env's ``_recent``), float32
        #: ``(B, history * (n + a))``.
        self._recent = np.zeros((self.num_envs, len(template._recent)), dtype=np.float32)

    def reset(self, *, seed: int | list[int | None] | None = None, options: dict | None = None):
        n = self.num_envs
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, int | np.integer) and not isinstance(seed, bool):
            _check_seed(seed)
            seeds = [int(seed) + i for i in range(n)]
        elif isinstance(seed, list | tuple | np.ndarray):
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"reset(seed=...) needs one seed per sub-environment ({n}), "
                                 f"got {len(seeds)}")
            seeds = [None if s is None else _check_seed(s) for s in seeds]
        else:
            raise ValueError(f"reset(seed=...) must be an integer >= 0, a list of one per "
                             f"sub-environment or None, got {seed!r}")
        x0, start_noise, noise = self._template.episode_options(options)
        option = self._template.world_option(options)
        if self._streams is None or seed is not None:
            self._streams = _NormalStreams(seeds)
        self._x = np.tile(np.array(x0), (n, 1))
        self._start_worlds(np.arange(n), option)
        self._start_rows(np.arange(n), start_noise)
        self._tau = np.full(n, self.task.tau0)
        self._k = np.zeros(n, dtype=np.int64)
        self._noise = np.full(n, noise)
        self._prev_done = np.zeros(n, dtype=bool)
        self._noisy = noise > 0
        self._x.flags.writeable = False
        u = np.full((n, self._base_inputs.shape[1]), np.nan)
        info = self._info(self._x, self._x, u, np.zeros(n), np.zeros(n),
                          np.zeros(n, dtype=np.int64), np.zeros(n, dtype=np.int64))
        self._recent = np.zeros_like(self._recent)
        return self._with_history(self._with_intervals(self._observation(), self._prev_done)), info

    def step(self, actions):
        if self._streams is None:
            raise RuntimeError("step() called before reset(); call reset()")
        a = real_array(actions, self.action_space.shape, "actions")
        x, reset_rows, given = self._x, self._prev_done, a
        if self.feasible_actions:
            a = self._feasible_actions(a)
        world = self._flying_world()
        fused = self._fused is not None and world is not None and self._fused_kernel(world)
        if fused:
            obs, reward, terminated, truncated, info = self._fused_step(np.ascontiguousarray(a))
        else:
            obs, reward, terminated, truncated, info = self._numpy_step(a, world)
        if self.reward_scale != 1.0:
            reward = self.reward_scale * reward
        if self.history:
            self._remember(x, given, reset_rows, info["failure"])
        return (self._with_history(self._with_intervals(obs, terminated)), reward, terminated,
                truncated, info)

    def _remember(self, x: np.ndarray, actions: np.ndarray, reset_rows: np.ndarray,
                  failure: np.ndarray) -> None:
        """The single env's ``_remember`` for every row: the rows that flew an impact stack
        ``(x, actions)`` of it (clipped to the action box) in front of their history; the rows
        the autoreset reset start theirs again with zeros; a failed row keeps its own."""
        space = self.single_action_space
        flown = np.flatnonzero(~reset_rows & (failure == 0))
        pair = np.hstack([x[flown], np.clip(actions[flown], space.low, space.high)])
        recent = self._recent
        recent[flown] = np.hstack([pair, recent[flown, :recent.shape[1] - pair.shape[1]]])
        recent[reset_rows] = 0.0

    def _with_history(self, obs: np.ndarray) -> np.ndarray:
        """The observation with each row's history after it (as it is without ``history``)."""
        return np.hstack([obs, self._recent]) if self.history else obs

    # -- the rows' worlds (parkour_gym.world) ----------------------------------------------

    def _flying_world(self):
        """The system every row that flies this step flies (``None``: they fly different
        worlds, and the numpy path groups them)."""
        if not self._off_base.any():
            return self._template._world_base
        systems = self._row_systems
        rows = np.flatnonzero(~self._prev_done).tolist()
        first = systems[rows[0]] if rows else self._template._world_base
        return first if all(systems[r] is first for r in rows) else None

    def _fused_kernel(self, world) -> bool:
        """Make ``world``'s compiled ``vector_step`` and parameters the fused step's; ``False``
        if it has none."""
        if self._fused_world is None or self._fused_world[0] is not world:
            kernel = world.compiled_kernel("vector_step")
            self._fused_world = (world, kernel, getattr(world, "_P", ()))
        return self._fused_world[1] is not None

    def _start_worlds(self, rows: np.ndarray, option: dict | None = None) -> None:
        """Each row's world for its new episode, as the single env's ``reset``: ``option``'s,
        else drawn with ``parameter_noise`` from the row's stream (before its start noise),
        else the env's."""
        template = self._template
        base = template._world_base
        if option is None and not template.parameter_noise:
            if self._off_base[rows].any():
                for r in rows.tolist():
                    self._row_systems[r] = base
                self._row_world[rows] = self._world_row
                self._off_base[rows] = False
            return
        if option is not None:
            system = base.with_params(**option)
            values = {**template.world, **option}
            for r in rows.tolist():
                self._row_systems[r] = system
            self._row_world[rows] = [values[name] for name in self._world_names]
            self._off_base[rows] = system is not base
            return
        streams = self._streams
        for r in rows.tolist():
            row = np.array([r])
            values = draw_world(template._world_parameters, template.world,
                                template.parameter_noise,
                                lambda row=row: float(streams.take(row, 1)[0, 0]))
            self._row_systems[r] = base.with_params(
                **{name: values[name] for name in template.parameter_noise})
            self._row_world[r] = [values[name] for name in self._world_names]
            self._off_base[r] = True

    def _step_batch(self, x: np.ndarray, u: np.ndarray, world):
        """``step_batch`` of each row in its world (``world``: the one they all fly)."""
        if world is not None:
            return world.step_batch(x, u)
        groups: dict[int, tuple[Any, list[int]]] = {}
        for r, system in enumerate(self._row_systems):
            groups.setdefault(id(system), (system, []))[1].append(r)
        B, n = x.shape
        duration, x_minus, x_plus = np.zeros(B), np.empty((B, n)), np.empty((B, n))
        failure = np.zeros(B, dtype=np.int64)
        for system, rows in groups.values():
            out = system.step_batch(x[rows], u[rows])
            duration[rows], x_minus[rows], x_plus[rows], failure[rows] = out
        return duration, x_minus, x_plus, failure

    def _feasible_rows(self, rows: np.ndarray):
        """``(x, base, next_base, look)`` of the coming impacts of ``rows``."""
        N, k = self._n_impacts, self._k[rows]
        return (self._x[rows], self._base_inputs[k], self._base_inputs[np.minimum(k + 1, N)],
                k + 1 < N)

    def _feasible_actions(self, a: np.ndarray) -> np.ndarray:
        """The unit actions ``(B, a)`` mapped onto each row's feasible set (the single env's
        map; rows the autoreset resets, whose actions are ignored, across the whole range)."""
        f = self.feasible
        frac = 0.5 * (np.clip(a, -1.0, 1.0) + 1.0)
        rows = np.flatnonzero(~self._prev_done & (self._k < self._n_impacts))
        if len(rows):
            frac[rows] = f.fractions(*self._feasible_rows(rows), a[rows],
                                     intervals=self._intervals[rows])
        return f.to_actions(frac)

    def _with_intervals(self, obs: np.ndarray, terminated: np.ndarray) -> np.ndarray:
        """The observation with each row's feasible intervals of its coming impact (computed
        here; the whole range for an ended row), or as it is without ``feasible_actions``."""
        if not self.feasible_actions:
            return obs
        whole = self._template._whole
        intervals = np.tile(whole, (self.num_envs, 1, 1))
        rows = np.flatnonzero(~terminated & (self._k < self._n_impacts))
        if len(rows):
            intervals[rows] = self.feasible.intervals(*self._feasible_rows(rows))
        self._intervals = intervals
        shown = self.feasible.to_actions(np.where(np.isnan(intervals), whole, intervals))
        return np.hstack([obs, shown.transpose(0, 2, 1).reshape(self.num_envs, -1)]).astype(
            np.float32)

    def _numpy_step(self, a: np.ndarray, world=None):
        """:meth:`step` by the system's ``step_batch`` and numpy (no compiled ``vector_step``,
        or rows in different worlds), ``a`` in the layout's coordinates; ``world``: the
        system every flying row flies (``None``: each row's own)."""
        x, k, reset_rows, N = self._x, self._k, self._prev_done, self._n_impacts
        u = np.take(self._base_inputs, k, axis=0)
        u[:, list(self.layout.inputs)] = self.layout.to_inputs_batch(a, x)
        if self._noisy:
            noisy = np.flatnonzero(~reset_rows & (self._noise > 0))
            u[noisy, self._noise_index] += self._noise[noisy] * self._streams.take(noisy, 1)[:, 0]
        duration, x_minus, x_plus, failure = self._step_batch(x, u, world)
        failure = np.array(failure, dtype=np.int64)  # ours: made read-only in info
        far = out_of_range_rows(x_plus, failure)
        if far.any():  # failed as the single env fails them: x_plus = x, duration 0
            failure[far] = self._range_code
            duration[far] = 0.0
            x_minus[far] = x_plus[far] = x[far]
        # Failed rows come back with x_plus = x and duration = 0 (x is finite here), so the
        # state, time and impact count need no masking.
        ok = failure == 0
        self._k = k + ok
        self._tau = self._tau + duration
        stage = self.task.stage_cost_batch(np.clip(self._k, 1, N), x_plus, self._tau)
        if failure.any():
            stage[~ok] = 0.0
            reward = np.where(ok, -stage, -failure_penalty(self.penalty, N, k))
            terminated = ~ok | (self._k == N)
        else:
            reward = -stage
            terminated = self._k == N
        side = self._template._side
        sides = (np.where(x[:, side[1]] > 0, 1, -1) if side is not None
                 else np.zeros(self.num_envs, dtype=np.int64))
        if reset_rows.any():
            x_plus[reset_rows] = self.task.x0
            if self.parameter_noise or self._off_base.any():
                self._start_worlds(np.flatnonzero(reset_rows))
            self._start_rows(np.flatnonzero(reset_rows), self.start_noise, x_plus)
            x_minus[reset_rows] = x_plus[reset_rows]
            self._k[reset_rows] = 0
            self._tau[reset_rows] = self.task.tau0
            self._noise[reset_rows] = self.impact_noise
            self._noisy = bool(self._noise.any())
            u[reset_rows] = np.nan
            reward[reset_rows] = stage[reset_rows] = duration[reset_rows] = 0.0
            sides[reset_rows] = failure[reset_rows] = 0
            terminated[reset_rows] = False
        self._x = x_plus
        self._prev_done = terminated
        info = self._info(x_plus, x_minus, u, stage, duration, sides, failure)
        return self._observation(), reward, terminated, np.zeros(self.num_envs, dtype=bool), info

    def _fused_arguments(self, template: ImpactEnv) -> dict | None:
        """The constant arguments of the system's compiled ``vector_step`` (``None``: the system
        has none, e.g. numba missing or PARKOUR_GYM_NO_NUMBA set; :meth:`step` then runs
        ``step_batch`` and numpy). The kernel and the parameters ``P`` are the world's, taken
        at each step (:meth:`_fused_kernel`)."""
        kernel = self.task.system.compiled_kernel("vector_step")
        if kernel is None:
            return None
        task, layout = self.task, self.layout
        terms = task._batch_terms
        mirror = np.full(len(layout.inputs), np.nan)
        mirror_side = np.zeros(len(layout.inputs), dtype=np.int64)
        for j, value, side in layout._mirrored:
            mirror[j], mirror_side[j] = value, side
        return dict(
            BASE=np.ascontiguousarray(self._base_inputs),
            LIN=np.array(layout.inputs, dtype=np.int64), LO=np.array(layout.low),
            HI=np.array(layout.high), MIRROR=mirror, MSIDE=mirror_side,
            NOISE_INDEX=-1 if self._noise_index is None else self._noise_index,
            X0=np.array(task.x0, dtype=float), TAU0=float(task.tau0), N=int(task.n_impacts),
            PENALTY=float(self.penalty), TI=np.array([t[0] for t in terms], dtype=np.int64),
            TJ=np.array([t[1] for t in terms], dtype=np.int64),
            TQ=np.ascontiguousarray(np.column_stack([np.broadcast_to(t[2], task.n_impacts)
                                                     for t in terms]).reshape(task.n_impacts, -1)),
            TARGETS=np.ascontiguousarray(task.targets, dtype=float),
            TW=np.ascontiguousarray(task.time_weights, dtype=float),
            TT=np.ascontiguousarray(task.time_targets, dtype=float),
            OBS_ROWS=self._observation_rows,
            SIDE=-1 if template._side is None else int(template._side[1]))

    def _fused_step(self, a: np.ndarray):
        """:meth:`step` as one compiled pass over the rows (the system's ``vector_step``): the
        same numbers as the numpy path and the single env. The impact and start noise are
        drawn here first, from each row's stream in the single env's order."""
        f = self._fused
        B, n = self.num_envs, self._n
        reset_rows = self._prev_done
        du = np.zeros(B)
        noisy = np.zeros(B, dtype=bool)
        if self._noisy:
            noisy = ~reset_rows & (self._noise > 0)
            rows = np.flatnonzero(noisy)
            du[rows] = self._noise[rows] * self._streams.take(rows, 1)[:, 0]
        dx0 = np.zeros((B, n))
        any_reset = bool(reset_rows.any())
        _, kernel, P = self._fused_world
        if any_reset and (self.parameter_noise or self._off_base.any()):
            self._start_worlds(np.flatnonzero(reset_rows))  # before their start noise
        if any_reset and self.start_noise > 0:
            rows = np.flatnonzero(reset_rows)
            dx0[rows] = self.start_noise * self._streams.take(rows, n)
        M = f["BASE"].shape[1]
        x_out, x_minus, u = np.empty((B, n)), np.empty((B, n)), np.empty((B, M))
        k, tau, duration = np.empty(B, dtype=np.int64), np.empty(B), np.empty(B)
        stage, reward, terminated = np.empty(B), np.empty(B), np.empty(B, dtype=bool)
        sides, failure = np.empty(B, dtype=np.int64), np.empty(B, dtype=np.int64)
        obs = np.empty((B, self._observation_rows.shape[1]), dtype=np.float32)
        kernel(self._x, self._k, self._tau, reset_rows, a, f["BASE"], f["LIN"], f["LO"],
                    f["HI"], f["MIRROR"], f["MSIDE"], noisy, du, f["NOISE_INDEX"], f["X0"], dx0,
                    f["TAU0"], f["N"], f["PENALTY"], f["TI"], f["TJ"], f["TQ"], f["TARGETS"],
                    f["TW"], f["TT"], f["OBS_ROWS"], f["SIDE"], P, x_out, x_minus, u, k, tau,
                    duration, stage, reward, terminated, sides, failure, obs)
        far = out_of_range_rows(x_out, failure) & ~reset_rows
        if far.any():  # the numpy path's failure: the row's state, time and count kept
            rows, k_prev = np.flatnonzero(far), self._k[far]
            failure[rows] = self._range_code
            x_out[rows] = x_minus[rows] = self._x[rows]
            k[rows], tau[rows], duration[rows], stage[rows] = k_prev, self._tau[rows], 0.0, 0.0
            reward[rows] = -failure_penalty(self.penalty, self._n_impacts, k_prev)
            terminated[rows] = True
            obs[rows] = self._observation_rows[k_prev]
            obs[rows, :n] = x_out[rows]
        if any_reset:
            self._noise = self._noise.copy()
            self._noise[reset_rows] = self.impact_noise
            self._noisy = bool(self._noise.any())
        self._x, self._k, self._tau, self._prev_done = x_out, k, tau, terminated.copy()
        info = self._info(x_out, x_minus, u, stage, duration, sides, failure)
        return obs, reward, terminated, np.zeros(B, dtype=bool), info

    def _start_rows(self, rows: np.ndarray, start_noise: float, x: np.ndarray | None = None):
        """Add the start-state noise to ``x[rows]`` (default ``self._x``), drawn per row."""
        if start_noise > 0 and len(rows):
            x = self._x if x is None else x
            x[rows] += start_noise * self._streams.take(rows, self._n)

    def _observation(self) -> np.ndarray:
        obs = np.take(self._observation_rows, self._k, axis=0)
        obs[:, :self._n] = self._x
        return obs

    def _info(self, state, x_minus, u, stage, duration, sides, failure):
        template = self._template
        info = {"state": state, "impact": self._k, "impact_time": self._tau,
                "flight_time": duration, "pre_impact_state": x_minus}
        if template._side is not None:
            info[template._side[0]] = sides
        for key, i in template._info_inputs:
            info[key] = u[:, i].copy()
        info["inputs"] = u
        info["stage_cost"] = stage
        info["failure"] = failure
        for value in info.values():
            value.flags.writeable = False
        if template._reports_world:
            world = {name: self._row_world[:, j].copy() for j, name in enumerate(self._world_names)}
            for value in world.values():
                value.flags.writeable = False
            info["world"] = world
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
