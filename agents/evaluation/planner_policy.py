"""The planner as a policy: open-loop replay and receding-horizon re-planning.

Both policies answer ``predict(obs, state=None, episode_start=None, deterministic=True)`` the
way a stable-baselines3 policy does, so an evaluation loop (``evaluate_policy``, ``parkour-eval``)
treats a planner and a learned policy alike.

* ``mode="open_loop"`` (policy name ``"planner"``, :data:`POLICY_NAMES`): at the start of an
  episode, solve the task from the observed start state ``x_0`` over all ``N`` impacts, then
  replay the planned controls whatever happens.
* ``mode="receding_horizon"`` (policy name ``"mpc"``): after every impact ``k`` (``k`` impacts
  done), solve the tail ``task.with_start(x_k^+, first_impact=k+1)`` over the remaining
  ``N - k`` impacts, warm-started from the previous plan's tail, and apply its first control;
  each such re-solve has at most ``replan_maxiter`` iterations (:data:`DEFAULT_REPLAN_MAXITER`).
  With ``replan_threshold > 0`` it re-solves only when it must: while the observed state stays
  within ``replan_threshold`` of the last plan's prediction, it applies that plan's feedback law
  ``xi_{k+1} = xi*_{k+1} + K_{k+1} (x_k - x*_k)`` (the Riccati gains of
  :attr:`planners.PlanResult.gains`), checked to fly by the system's step. The default, 0,
  re-solves at every impact: on the climb the law is poor near its last impacts, whose optimum
  lies near the rebound's boundary (measured in ``docs/mpc-feedback.md``).
* ``mode="robust_receding_horizon"`` (policy name ``"robust-mpc"``): the same re-planning, then
  the tail is planned against the impact noise the environment's system declares
  (``system.noise_input``: the ParkourBot's energy, the juggler's restitution; its standard
  deviation ``noise_std``, by default the system convention's ``evaluation_noise``) by
  :func:`planners.robust.robust_plan`: the nominal cost (``scenarios=0``, the default), or the
  average over ``scenarios`` fixed standard-normal draws (common random numbers, seeded by
  ``seed``), or with ``recourse`` a two-stage average over ``scenarios`` Gauss-Hermite nodes of
  the next impact's noise with each node's own later controls; every plan must survive
  ``+-margin`` standard deviations of the noise at each remaining impact (default 3), the last
  included, so no tail is planned without looking at what its last impacts leave. With a
  ``parameter_spread`` (name -> relative std; default the env's ``parameter_noise`` where it
  declares one, else none) each cost scenario also flies its own draw of those parameters
  around the model's values (drawn once, seeded by ``seed``, as
  :func:`parkour_gym.world.draw_world` draws a world; :data:`DEFAULT_PARAMETER_SCENARIOS` of
  them unless ``scenarios`` says), and the margin must hold on the model and on every draw. It starts
  from the best admissible of its previous plan, mpc's plan and the cold guess; if none is
  admissible, from smaller margins (``fallbacks["reduced_margin"]``), else mpc's plan
  (``fallbacks["no_admissible_start"]``). Measured in ``docs/planner-policy.md``. On a system
  that declares no noise input nothing of an impact is uncertain (``noise_std`` 0, no margin):
  robust-mpc refines mpc's re-plans on the nominal cost, or with a ``parameter_spread`` plans
  against its parameter scenarios; what it meets is the start noise (and any world).
* ``mode="adaptive_receding_horizon"`` (policy name ``"adaptive-mpc"``): mpc on a model it
  corrects from what it sees. After every impact it fits the parameters it adapts
  (``parameter_spread``: name -> relative prior std) to every impact of the episode so far
  (:func:`planners.estimation.fit_parameters`: regularized Gauss-Newton on the predicted
  post-impact states, from each observed take-off and the inputs applied, with the exact
  parameter Jacobians and a prior at the given model), then re-plans the remaining impacts as
  mpc does (same solver, budget and warm start) on ``task.with_params(**estimate)``. Its
  estimates per impact are :attr:`PlannerPolicy.estimates` (in ``parkour-eval``'s episode
  records). Measured in ``docs/adaptive-mpc.md``.

Every policy plans on ``model`` (default the task's own nominal values): the env's task with
those parameter values (:meth:`Task.with_params <parkour_gym.tasks.Task.with_params>`), while the
env may fly another world (``gym.make(id, world=...)``); ``model`` equal to the env's world is
the planner that knows the world.

None knows which system it plans for: everything comes from the env's task and its
system's interface. What a policy reads from an observation (the layout of every
:class:`~parkour_gym.envs.impact.ImpactEnv`, ``n = task.system.state_dim``): ``obs[:n]`` the
post-impact state (float32), ``obs[n]`` impacts done ``/ N``, so ``k = round(obs[n] * N)``;
``obs[n] == 0`` (or ``episode_start``) starts a new episode. The float32 state carries a
relative error of about ``1e-7``; its effect on the cost is far below the planner's tolerance
(measured in the README, by ``python -m agents.evaluation.measure``), so ``info["state"]`` is not needed.

Actions come back in the convention of the environment the policy was built for: the planned
controls of impact ``k`` become its full inputs ``task.system.impact_inputs(k, controls)`` (the
scheduled inputs filled in), the components the env's action sets are picked out
(``layout.inputs``) and converted by :func:`agents.common.envs.action_from_inputs`: the layout's
``from_inputs`` (its action mode, e.g. the ParkourBot's mirroring toward the wall ahead), then
the affine map of any action-rescaling wrapper.

>>> import gymnasium as gym
>>> import parkour_gym
>>> env = gym.make("ParkourBot-Bounce-v0")
>>> policy = PlannerPolicy(env, mode="receding_horizon")
>>> obs, _ = env.reset(seed=0)
>>> action, _ = policy.predict(obs)
>>> action.shape, action.dtype
((1,), dtype('float32'))
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

import planners
from agents.common.envs import action_from_inputs, inputs_from_action
from parkour_gym.errors import ImpactError
from parkour_gym.tasks import Task
from parkour_gym.threads import limited_blas
from parkour_gym.world import check_parameter_noise, check_world, draw_world
from planners.bounds import control_bounds
from planners.estimation import ObservedImpact, fit_parameters
from planners.hessian import has_second_derivatives
from planners.robust import DEFAULT_MARGIN, DEFAULT_SCENARIOS, recourse_draws, robust_plan

#: Policy modes.
MODES = ("open_loop", "receding_horizon", "robust_receding_horizon", "adaptive_receding_horizon")
#: The planner policies' names (on the command line, in the tables) -> their modes.
POLICY_NAMES = {"planner": "open_loop", "mpc": "receding_horizon",
                "robust-mpc": "robust_receding_horizon", "adaptive-mpc": "adaptive_receding_horizon"}
#: The modes that re-plan after every impact as mpc does.
_RECEDING = ("receding_horizon", "adaptive_receding_horizon")
#: adaptive-mpc's relative prior std of each parameter it adapts by default (every world
#: parameter of the model's own definition, when the env declares no ``parameter_noise``).
DEFAULT_ADAPT_SPREAD = 0.3
#: robust-mpc's cost scenarios when it has a parameter spread and ``scenarios`` is not given.
DEFAULT_PARAMETER_SCENARIOS = 8

#: mpc's default ``replan_threshold``: the feedback law between re-solves while the state is
#: within this of the plan's prediction (m, m/s; docs/mpc-feedback.md).
DEFAULT_REPLAN_THRESHOLD = 0.0
#: The iteration budget of each re-solve after an impact (mpc, and robust-mpc's nominal tail):
#: a warm-started re-solve converges in 2-3 iterations; the ones that do not are the tails whose
#: optimum lies on the edge of the feasible set, which the solve creeps toward for 60-85
#: iterations (docs/replan-budget.md measures the choice).
DEFAULT_REPLAN_MAXITER = 15
#: Levenberg-Marquardt steps of robust-mpc's scenario plan from the task's own start (setup).
SETUP_ITERATIONS = 50

#: What a failed solve may raise; the policy falls back instead of crashing.
_SOLVE_ERRORS = (ImpactError, ValueError, ArithmeticError)


@dataclass
class _EpisodeMemory:
    """What one environment's policy remembers within an episode.

    Attributes:
        controls: the current plan for impacts ``1..N``, shape ``(N, m)`` (the system's
            controls ``xi_k``); rows ``k..N-1`` are the plan for the impacts still to come.
        impact: impacts done when the plan was last made or used.
        next_tau: predicted time of the next impact (tracked only for tasks with an
            impact-time cost, else ``None``).
        nominal: robust-mpc only: the nominal-cost plan beside the scenario plan ``controls``
            (mpc's plan, warm-started from its own previous tail), shape ``(N, m)``.
        states: mpc only: the last solve's predicted post-impact states, row ``k-1`` after
            impact ``k``, shape ``(N, n)`` (rows before that solve's impact unused).
        gains: mpc only: that solve's feedback gains ``K_k`` (:attr:`planners.PlanResult.gains`),
            shape ``(N, m, n)``; ``None`` where it gave none.
    """

    controls: np.ndarray
    impact: int
    next_tau: float | None = None
    nominal: np.ndarray | None = None
    states: np.ndarray | None = None
    gains: np.ndarray | None = None


def _single_env(env):
    """The gym env behind ``env`` (a gym env, or a ``DummyVecEnv``'s first env)."""
    if isinstance(env, gym.Env):
        return env
    envs = getattr(env, "envs", None)
    if envs:
        return envs[0]
    raise TypeError(f"PlannerPolicy needs a gymnasium env or a DummyVecEnv, got {type(env).__name__}")


def action_for_controls(env: gym.Env, task: Task, k: int, controls, x) -> np.ndarray:
    """The action of ``env`` (possibly wrapped) that applies the controls ``xi_k`` at impact ``k``.

    Args:
        env: an :class:`~parkour_gym.envs.impact.ImpactEnv` of ``task``, possibly wrapped by
            action-rescaling wrappers.
        task: the task whose system the controls are for.
        k: the impact (1-based).
        controls: ``xi_k``, shape ``(m,)``.
        x: the state before the flight, ``n`` numbers.

    Returns:
        float32 action of shape ``env.action_space.shape``: the full inputs
        ``task.system.impact_inputs(k, controls)``, the components the action sets
        (``env.unwrapped.layout.inputs``; an input that is scheduled, not planned, takes its
        scheduled value, e.g. the task's energy for a ParkourBot env with ``energy_action``),
        through :func:`agents.common.envs.action_from_inputs`.
    """
    u = task.system.impact_inputs(k, controls)
    return action_from_inputs(env, [u[i] for i in env.unwrapped.layout.inputs], x)



def check_robust_spread(values: dict[str, float], spread: dict[str, float] | None,
                        option: str) -> None:
    """``ValueError`` if robust-mpc's ``spread`` (name -> relative std, ``option`` the name it
    was given by) names a parameter whose model value (``values``, name -> value) is 0: a
    relative spread around 0 draws no scenario. Shared by the policy and the commands' checks
    before any work (:func:`agents.evaluation.episodes.check_mismatch`)."""
    zero = [name for name, std in (spread or {}).items() if std > 0 and values.get(name) == 0]
    if zero:
        raise ValueError(f"{option} names {', '.join(zero)}, whose model value is 0: a relative "
                         "spread around 0 draws no robust-mpc scenario")


class PlannerPolicy:
    """A planner behind an SB3-style ``predict``.

    Args:
        env: the environment the actions are for (an
            :class:`~parkour_gym.envs.impact.ImpactEnv` of any system, possibly wrapped, or a
            ``DummyVecEnv`` of them); its ``unwrapped.task`` is the objective.
        mode: one of :data:`MODES` (or its name in :data:`POLICY_NAMES`, ``"planner"``,
            ``"mpc"``, ``"robust-mpc"``, ``"adaptive-mpc"``).
        method: planner method for :func:`planners.plan`; ``None`` uses
            :data:`planners.DEFAULT_METHOD` at call time.
        tol: gradient-norm tolerance (``None``: the planner's default).
        maxiter: iteration limit of the nominal solve made here (``None``: the planner's
            default).
        replan_maxiter: mpc, robust-mpc: iteration budget of each re-solve after an impact
            (:data:`DEFAULT_REPLAN_MAXITER`; ``None``: as ``maxiter``; an episode's first plan,
            from its start state, is solved as the nominal one). A re-solve that uses it up
            without converging counts as not converged (a cold start is tried, the lower cost
            wins).
        scenarios: robust-mpc: cost scenarios (0: the nominal cost), or Gauss-Hermite nodes
            with ``recourse``; ``None``: :data:`~planners.robust.DEFAULT_SCENARIOS`, or
            :data:`DEFAULT_PARAMETER_SCENARIOS` with a parameter spread.
        margin: robust-mpc: the margin in standard deviations of the noise (>= 0).
        noise_std: robust-mpc: the noise input's standard deviation per impact (``None``: the
            system convention's ``evaluation_noise[1]``, what the evaluation's noisy conditions
            use, a planner does not see an episode's reset options; 0, and only 0, for a system
            that declares no noise input). adaptive-mpc: the impact
            noise its fit weighs the residuals by (``None``: 0, the observation's float32
            rounding alone; the noise input is confounded with a parameter it scales, such as
            the ParkourBot's ``E / m``, so weighing a noise that is not there keeps the estimate
            near the prior: docs/adaptive-mpc.md).
        model: the parameter values the planner is given (name -> value, names of
            ``task.system.world_parameters``; :func:`parkour_gym.world.check_world`); ``None``:
            the task's nominal model.
        parameter_spread: the declared uncertain parameters, name -> relative std around the
            model's value (:func:`parkour_gym.world.check_parameter_noise`; zero stds dropped);
            ``None``: the env's ``parameter_noise`` where it declares one (the spread its
            worlds are drawn with), else adaptive-mpc's default below and none for robust-mpc.
            adaptive-mpc: the parameters it fits and their prior (an absolute std where the
            model's value is 0; default every world parameter of the model's own definition at
            :data:`DEFAULT_ADAPT_SPREAD`). robust-mpc: each cost scenario's parameter draw
            (the model's value must not be 0). Not for planner and mpc.
        seed: robust-mpc: seed of the scenario draws (noise, then parameters).
        recourse: robust-mpc: plan the two-stage average (:class:`planners.robust.ScenarioProblem`).
        replan_threshold: mpc: between re-solves, the plan's feedback law (see below) is applied
            while the observed state stays within this of the plan's prediction (largest
            component, the state's units: m, m/s); ``0`` re-solves at every impact.
        replan_newton: mpc, robust-mpc, with ``gauss-newton`` and a ``replan_maxiter``: a
            re-solve hands over to Newton after ``newton_after`` iterations as a plan does
            (the default); ``False`` spends the budget on Levenberg-Marquardt alone, which
            halved the climb's decisions under energy noise at the same costs but planned the
            hop under both noises worse (docs/replan-budget.md).

    Attributes:
        nominal_controls: the plan from the task's own start ``task.x0``, shape ``(N, m)``,
            solved once here; the warm start of every episode's first solve.
        robust_controls: robust-mpc: the scenario plan from ``task.x0`` (the warm start of every
            episode's first scenario solve; ``None`` for the other modes).
        scenario_draws: robust-mpc: the cost scenarios' draws, shape ``(scenarios, N)``
            (``(0, N)`` with ``recourse``).
        parameter_draws: robust-mpc: each cost scenario's parameter values (name -> value, the
            names of ``parameter_spread``); ``None`` without a spread.
        setup_seconds: seconds that nominal solve (and the scenario plan) took, with loading
            the compiled Newton loop the re-solves hand over to.
        decision_times: seconds spent in ``predict`` per decision (one per observation row,
            i.e. one per impact), in call order.
        decision_impacts: the impact (1-based) each entry of ``decision_times`` decided.
        model: the checked ``model`` (name -> value; empty: the nominal model).
        parameter_spread: the checked ``parameter_spread`` (adaptive-mpc, robust-mpc; empty
            for the other modes and where none is declared).
        estimates: adaptive-mpc: per env row, the current episode's estimates: entry ``k`` the
            parameter values (name -> value) after ``k`` impacts, the model impact ``k + 1``
            was planned on (entry 0 the prior, the model's values).
        fallbacks: how often a solve failed and what was used instead
            (``"cold_start"``, ``"previous_plan"``, ``"default_guess"``; robust-mpc's
            ``"reduced_margin"``, ``"no_admissible_start"``).

    A solve first tries the warm start: the previous plan's tail, or at an episode's start the
    nominal plan (so a perturbed start stays on the nominal solution's branch of the local
    optima). If that raises (infeasible guess) or does not converge, a cold start from the task's
    guess for that start state (:meth:`Task.guess_from <parkour_gym.tasks.Task.guess_from>`:
    the ParkourBot's angles alternating from the wall the state moves toward); the lower-cost
    result wins. If no solve succeeds at all, the previous plan's controls for this impact are
    applied, or the cold guess's if there is none.
    """

    def __init__(
        self,
        env,
        mode: str = "open_loop",
        method: str | None = None,
        tol: float | None = None,
        maxiter: int | None = None,
        replan_maxiter: int | None = DEFAULT_REPLAN_MAXITER,
        scenarios: int | None = None,
        margin: float = DEFAULT_MARGIN,
        noise_std: float | None = None,
        seed: int = 0,
        recourse: bool = False,
        replan_threshold: float = DEFAULT_REPLAN_THRESHOLD,
        replan_newton: bool = True,
        model: dict | None = None,
        parameter_spread: dict | None = None,
    ):
        mode = POLICY_NAMES.get(mode, mode)
        if mode not in MODES:
            raise ValueError(f"mode must be one of {MODES + tuple(POLICY_NAMES)}, got {mode!r}")
        if scenarios is not None and (isinstance(scenarios, bool) or not isinstance(scenarios, int)
                                      or scenarios < 0):
            raise ValueError(f"scenarios must be an integer >= 0 or None, got {scenarios!r}")
        if not (isinstance(margin, int | float) and math.isfinite(margin) and margin >= 0):
            raise ValueError(f"margin must be a finite number >= 0, got {margin!r}")
        self.env = _single_env(env)
        self.mode = mode
        self.method = method
        nominal = self.env.unwrapped.task
        self.model = check_world(nominal.system, model, "model")
        self.task: Task = nominal.with_params(**self.model)
        self.parameter_spread = self._spread(parameter_spread)
        values = self.task.system.world_values()
        self._adapting = mode == "adaptive_receding_horizon" and bool(self.parameter_spread)
        self._prior = {name: values[name] for name in self.parameter_spread} if self._adapting else {}
        self.estimates: dict[int, list[dict[str, float]]] = {}
        self._seen: dict[int, list[ObservedImpact]] = {}
        self._applied: dict[int, tuple[int, np.ndarray, np.ndarray]] = {}
        noiseless = self.task.system.noise_input is None
        if noise_std is None:
            noise_std = (0.0 if mode == "adaptive_receding_horizon" or noiseless
                         else self.env.unwrapped.convention.evaluation_noise[1])
        if not (isinstance(noise_std, int | float) and math.isfinite(noise_std) and noise_std >= 0):
            raise ValueError(f"noise_std must be a finite number >= 0, got {noise_std!r}")
        if noiseless and noise_std > 0 and mode == "robust_receding_horizon":
            raise ValueError(f"noise_std = {noise_std!r}: the system of task {self.task.name!r} "
                             "declares no impact-noise input; robust-mpc plans it with noise_std 0")
        self.noise_std = float(noise_std)
        self.margin = float(margin)
        if not (isinstance(replan_threshold, int | float) and math.isfinite(replan_threshold)
                and replan_threshold >= 0):
            raise ValueError(f"replan_threshold must be a finite number >= 0, got "
                             f"{replan_threshold!r}")
        self.replan_threshold = float(replan_threshold)
        self.recourse = bool(recourse)
        robust_spread = self.parameter_spread if mode == "robust_receding_horizon" else {}
        if scenarios is None:
            scenarios = DEFAULT_PARAMETER_SCENARIOS if robust_spread else DEFAULT_SCENARIOS
        if self.recourse and scenarios < 1:
            raise ValueError(f"recourse needs scenarios >= 1 (Gauss-Hermite nodes), got {scenarios}")
        if robust_spread and (self.recourse or scenarios < 1):
            raise ValueError(f"a parameter_spread ({robust_spread}) needs scenarios >= 1 to fly its "
                             f"draws in, and goes without recourse; got scenarios={scenarios}"
                             + (", recourse" if self.recourse else ""))
        rng = np.random.default_rng(seed)
        self.scenario_draws = rng.standard_normal((0 if self.recourse else scenarios,
                                                   self.task.n_impacts))
        self.parameter_draws = None
        if robust_spread:  # after the noise draws, so those stay what they are without a spread
            domains = self.task.system.world_parameters
            self.parameter_draws = [
                {name: draw[name] for name in robust_spread}
                for draw in (draw_world(domains, values, robust_spread, rng.standard_normal)
                             for _ in range(scenarios))]
        self._nodes = scenarios
        self._n = self.task.system.state_dim
        self.observation_space = self.env.observation_space
        self.action_space = self.env.action_space
        if replan_maxiter is not None and (isinstance(replan_maxiter, bool) or not isinstance(
                replan_maxiter, int) or replan_maxiter < 0):
            raise ValueError(f"replan_maxiter must be an integer >= 0 or None, got {replan_maxiter!r}")
        self._plan_kwargs = {
            key: value
            for key, value in (("method", method), ("tol", tol), ("maxiter", maxiter))
            if value is not None
        }
        self._replan_kwargs = dict(self._plan_kwargs)
        if replan_maxiter is not None:
            self._replan_kwargs["maxiter"] = replan_maxiter
            if not replan_newton and (method or planners.DEFAULT_METHOD) == "gauss-newton":
                self._replan_kwargs["options"] = {"newton_after": replan_maxiter}
        self._track_time = bool(np.any(self.task.time_weights))
        self._memory: dict[int, _EpisodeMemory] = {}
        self.decision_times: list[float] = []
        self.decision_impacts: list[int] = []
        self.fallbacks: dict[str, int] = {}
        self.feedback_decisions = 0
        self._wants_gains = mode in _RECEDING and self.replan_threshold > 0.0
        lo, hi = control_bounds(self.task)
        self._bounds = (lo.reshape(self.task.initial_guess.shape),
                        hi.reshape(self.task.initial_guess.shape))
        begin = time.perf_counter()
        guess = np.array(self.task.initial_guess, dtype=float)
        nominal = self._solve(self.task, None, self._plan_kwargs, cold=guess)
        self.nominal_controls = guess if nominal is None else nominal.x
        self._load_newton()
        self._load_fit()
        self.robust_controls = None
        if mode == "robust_receding_horizon":  # the episodes' warm start: the scenario plan
            robust = robust_plan(self.task, self.noise_std, self.scenario_draws,
                                 [self.nominal_controls, guess], self.margin, maxiter=SETUP_ITERATIONS,
                                 params=self.parameter_draws)
            self.robust_controls = robust.x if math.isfinite(robust.cost) else self.nominal_controls
        self.setup_seconds = time.perf_counter() - begin

    def _spread(self, spread: dict | None) -> dict[str, float]:
        """``parameter_spread`` checked (:func:`parkour_gym.world.check_parameter_noise`: known
        names, finite stds >= 0; the zero ones dropped), or the mode's default."""
        adaptive, robust = (self.mode == m for m in ("adaptive_receding_horizon",
                                                      "robust_receding_horizon"))
        if not (adaptive or robust):
            if spread is not None:
                raise ValueError(f"parameter_spread is for robust-mpc and adaptive-mpc, not "
                                 f"{self.mode!r}")
            return {}
        if spread is None:
            spread = getattr(self.env.unwrapped, "parameter_noise", None) or {}
            if not spread and adaptive:
                own = {p.name for p in self.task.system.spec.parameters if p.symbolic}
                spread = {name: DEFAULT_ADAPT_SPREAD
                          for name in self.task.system.world_parameters if name in own}
        checked = {name: std for name, std in check_parameter_noise(
            self.task.system, spread, "parameter_spread").items() if std > 0}
        if robust:
            check_robust_spread(self.task.system.world_values(), checked, "parameter_spread")
        return checked

    def _load_newton(self) -> None:
        """Load the Newton loop the re-solves hand over to, as part of the setup: a compiled
        loop is read from numba's cache at its first call (about 0.2 s), which would otherwise
        fall on the first decision that hands over (one iteration-free solve from the
        nominal plan)."""
        if ((self.method or planners.DEFAULT_METHOD) != "gauss-newton"
                or "options" in self._replan_kwargs
                or not has_second_derivatives(self.task.system)):
            return
        try:
            planners.plan(self.task, "newton", initial_guess=self.nominal_controls, maxiter=0,
                          feedback=False)
        except _SOLVE_ERRORS:
            pass

    def _load_fit(self) -> None:
        """adaptive-mpc: load the fit's kernels (the model's ``parameter_jacobian`` and the
        slot derivatives its weights use) as part of the setup, by one fit to the nominal plan's
        first impact as the model flies it: read from numba's cache (about 0.05 s) or compiled
        into it (seconds, once per cache) at their first call, which would otherwise fall on
        the episode's first decision after an impact (docs/adaptive-mpc.md)."""
        if not self._adapting:
            return
        system, x0 = self.task.system, np.array(self.task.x0, dtype=float)
        inputs = np.array(system.impact_inputs(1, self.nominal_controls[0]), dtype=float)
        try:
            x_plus = np.array(system.step(1, x0.tolist(), inputs.tolist())[2])
            fit_parameters(system, [ObservedImpact(1, x0, inputs, x_plus)], self._prior,
                           self.parameter_spread, noise_std=self.noise_std)
        except _SOLVE_ERRORS:
            pass

    # -- SB3 interface --------------------------------------------------------------------

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        """Actions for one observation ``(2 n + 1,)`` or a batch ``(B, 2 n + 1)``.

        Args:
            obs: observation(s) of the env (float32 as the env returns them).
            state: ignored (SB3's recurrent state); returned unchanged.
            episode_start: optional ``(B,)`` booleans marking the first observation of an
                episode (as SB3's ``evaluate_policy`` passes them); ``obs[n] == 0`` marks it too.
            deterministic: ignored; the planner is deterministic.

        Returns:
            ``(action, state)``: action float32 of shape ``env.action_space.shape`` for one
            observation, ``(B, *shape)`` for a batch.
        """
        obs = np.asarray(obs, dtype=float)
        single = obs.ndim == 1
        batch = obs.reshape(1, -1) if single else obs
        starts = (np.zeros(len(batch), bool) if episode_start is None
                  else np.broadcast_to(np.asarray(episode_start, bool).reshape(-1), (len(batch),)))
        actions = np.empty((len(batch), *self.action_space.shape), np.float32)
        with limited_blas():  # once for the batch: the solves inside change no thread count
            for row, (o, start) in enumerate(zip(batch, starts, strict=True)):
                begin = time.perf_counter()
                actions[row], impact = self._decide(row, o, bool(start))
                self.decision_times.append(time.perf_counter() - begin)
                self.decision_impacts.append(impact)
        return (actions[0] if single else actions), state

    def reset(self) -> None:
        """Forget every episode's plan, estimates and the timings."""
        self._memory.clear()
        self.estimates.clear()
        self._seen.clear()
        self._applied.clear()
        self.decision_times.clear()
        self.decision_impacts.clear()
        self.fallbacks.clear()
        self.feedback_decisions = 0

    def timing_summary(self) -> dict:
        """Decision time per impact, seconds: overall mean/median/max and the mean per impact."""
        times = np.asarray(self.decision_times)
        impacts = np.asarray(self.decision_impacts)
        if times.size == 0:
            return {"decisions": 0}
        return {
            "decisions": int(times.size),
            "mean_s": float(times.mean()),
            "median_s": float(np.median(times)),
            "max_s": float(times.max()),
            "mean_by_impact_s": {int(k): float(times[impacts == k].mean()) for k in np.unique(impacts)},
        }

    # -- decisions ------------------------------------------------------------------------

    def _decide(self, row: int, obs: np.ndarray, episode_start: bool) -> tuple[np.ndarray, int]:
        """The action for one observation of env ``row`` and the impact (1-based) it decides."""
        N, n = self.task.n_impacts, self._n
        k = min(max(int(round(obs[n] * N)), 0), N - 1)  # impacts done
        x = obs[:n].astype(float)
        memory = None if (episode_start or k == 0) else self._memory.get(row)
        if memory is not None and memory.impact not in (k - 1, k):
            memory = None  # an observation out of sequence: re-plan
        task = self._estimated(row, x, k, memory is None) if self._adapting else self.task
        if memory is not None and self.mode in _RECEDING and self._follow(task, memory, x, k):
            self.feedback_decisions += 1
        elif memory is None or self.mode != "open_loop":
            memory = self._replan(task, x, k, memory)
            self._memory[row] = memory
        memory.impact = k
        action = action_for_controls(self.env, task, k + 1, memory.controls[k], x)
        if self._adapting:  # the impact this action makes: its take-off and inputs
            self._applied[row] = (k + 1, x, self._applied_inputs(task, k + 1, memory.controls[k],
                                                                 action, x))
        return action, k + 1

    def _estimated(self, row: int, x: np.ndarray, k: int, new_episode: bool) -> Task:
        """adaptive-mpc: the task on the estimate after ``k`` impacts of env ``row``'s episode,
        fitted (:func:`planners.estimation.fit_parameters`, from the last estimate) to every
        impact seen since its start, the one that led to ``x`` included; appended to
        :attr:`estimates`. An observation out of sequence starts the episode over."""
        impact, take_off, inputs = self._applied.get(row, (None, None, None))
        if new_episode or impact not in (k, k + 1):
            self._seen[row], self.estimates[row] = [], [dict(self._prior)]
        elif impact == k:  # the impact the last action made: observed now
            seen = self._seen[row]
            seen.append(ObservedImpact(k, take_off, inputs, x))
            self.estimates[row].append(fit_parameters(
                self.task.system, seen, self._prior, self.parameter_spread, start=self.estimates[row][-1],
                noise_std=self.noise_std))
        return self.task.with_params(**self.estimates[row][-1])

    def _applied_inputs(self, task: Task, k: int, controls, action, x) -> np.ndarray:
        """The full inputs ``u_k`` the env applies for ``action`` (its float32 rounding
        included: :func:`agents.common.envs.inputs_from_action`), the others the schedule's."""
        u = np.array(task.system.impact_inputs(k, controls), dtype=float)
        u[list(self.env.unwrapped.layout.inputs)] = inputs_from_action(self.env, action, x)
        return u

    def _follow(self, task: Task, memory: _EpisodeMemory, x: np.ndarray, k: int) -> bool:
        """mpc between re-solves: set ``memory.controls[k]`` by the last plan's feedback law
        ``xi_{k+1} = xi*_{k+1} + K_{k+1} (x - x*_k)``, clipped to the controls' box, and say
        whether that was done: not after the first impact of a plan's prediction fails, when
        the state is more than ``replan_threshold`` from the prediction or the control would
        not fly (the system's own step checks it), and never at the plan's own first impact."""
        if (self.replan_threshold == 0.0 or memory.gains is None or memory.states is None
                or memory.impact != k - 1 or k == 0):
            return False
        deviation = x - memory.states[k - 1]
        if not np.abs(deviation).max() <= self.replan_threshold:
            return False
        lo, hi = self._bounds
        xi = np.clip(memory.controls[k] + memory.gains[k] @ deviation, lo[k], hi[k])
        system = task.system
        try:
            duration = system.step(k + 1, x.tolist(), system.impact_inputs(k + 1, xi))[0]
        except _SOLVE_ERRORS:
            return False
        memory.controls[k] = xi
        if memory.next_tau is not None:
            memory.next_tau += duration
        return True

    def _replan(self, task: Task, x: np.ndarray, k: int,
                memory: _EpisodeMemory | None) -> _EpisodeMemory:
        """Solve impacts ``k+1..N`` of ``task`` (the model planned on) from post-impact state
        ``x``; the full-horizon plan."""
        tau0 = memory.next_tau if (memory is not None and memory.next_tau is not None) else None
        tail = task.with_start(x, first_impact=k + 1, tau0=tau0)
        robust = self.mode == "robust_receding_horizon"
        if memory is None:
            previous, nominal = None, self.nominal_controls.copy()
            controls = (self.robust_controls if robust else self.nominal_controls).copy()
        else:
            previous, controls = memory.controls, memory.controls.copy()
            nominal = controls if memory.nominal is None else memory.nominal.copy()
        result = self._solve(tail, nominal[k:], self._plan_kwargs if k == 0 else self._replan_kwargs)
        gains = None if result is None or robust else result.gains
        if robust:
            if result is not None:
                nominal[k:] = result.x
            result = self._robust(tail, [controls[k:], nominal[k:], tail.guess_from(x)])
        if result is not None:
            controls[k:] = result.x
        elif previous is not None:
            self._count("previous_plan")
        else:
            controls[k:] = tail.guess_from(x)
            self._count("default_guess")
        next_tau = states = full_gains = None
        if self._track_time or gains is not None:
            try:
                trajectory = tail.rollout(controls[k:])
            except _SOLVE_ERRORS:
                trajectory = gains = None
            if trajectory is not None and self._track_time:
                next_tau = float(trajectory.taus[0])
            if gains is not None:
                states = np.empty((self.task.n_impacts, self._n))
                states[k:] = trajectory.x_plus
                full_gains = np.zeros((self.task.n_impacts, *gains.shape[1:]))
                full_gains[k:] = gains
        return _EpisodeMemory(controls=controls, impact=k, next_tau=next_tau,
                              nominal=nominal if robust else None, states=states,
                              gains=full_gains)

    def _robust(self, tail: Task, starts: list[np.ndarray]):
        """The scenario plan of ``tail`` (:func:`planners.robust.robust_plan`) from the best
        admissible of ``starts``, or ``None`` if none is admissible even without a margin."""
        first = self.task.n_impacts - tail.n_impacts
        draws, weights = (recourse_draws(tail.n_impacts, self._nodes) if self.recourse
                          else (self.scenario_draws[:, first:], None))
        robust = robust_plan(tail, self.noise_std, draws, starts, self.margin, weights=weights,
                             recourse=self.recourse, params=self.parameter_draws)
        if not math.isfinite(robust.cost):
            self._count("no_admissible_start")
            return None
        if robust.margin < self.margin:
            self._count("reduced_margin")
        return robust

    def _solve(self, task: Task, warm: np.ndarray | None, kwargs: dict,
               cold: np.ndarray | None = None):
        """The best of a warm-started and (if needed) a cold-started solve with :func:`planners.plan`'s
        ``kwargs``, or ``None``; the cold start is ``cold``, else the task's guess from its own
        start (``task.guess_from(task.x0)``, made only when it is needed)."""
        best = None
        for guess in ((warm, cold) if warm is not None else (cold,)):
            if guess is None:
                guess = task.guess_from(task.x0)
            try:
                result = planners.plan(task, initial_guess=guess, **kwargs,
                                       feedback=self._wants_gains)
            except _SOLVE_ERRORS:
                result = None
            if result is not None and math.isfinite(result.cost):
                if best is None or result.cost < best.cost:
                    best = result
                if result.success:
                    break
            if guess is warm:
                self._count("cold_start")
        return best

    def _count(self, what: str) -> None:
        self.fallbacks[what] = self.fallbacks.get(what, 0) + 1

