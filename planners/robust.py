"""Planning under the per-impact noise a system declares: scenario costs and a noise margin.

An environment adds Gaussian noise ``N(0, sigma^2)`` to one impact input of its system at every
impact (the system's ``noise_input``: the ParkourBot's energy ``E``, the juggler's restitution
``e``). A plan made for the nominal input can sit on the edge of the feasible set (the
receding-horizon planner's last climb impact leaves almost no horizontal rebound, and a
below-nominal energy draw makes it ``rebound_into_wall``). This module plans the remaining
impacts of a task against that noise, with two ingredients that :func:`robust_plan` combines:

* **Scenario cost** (sample average with common random numbers): ``S`` fixed draws
  ``eps[s, k] ~ N(0, 1)`` (one row per scenario, one column per impact, drawn once, so the cost is
  a smooth deterministic function of the controls), each flown with the noise input
  ``u_k = nominal_k + sigma eps[s, k]``; the cost is ``J_bar(xi) = 1/S sum_s J(xi; eps_s)``.
  ``S = 0`` is the nominal cost (one scenario, ``eps = 0``).
  Optionally weighted (``weights``) and two-stage (``recourse``: the first impact's control
  shared, each scenario with its own later controls, over Gauss-Hermite nodes of the first
  impact's noise, :func:`recourse_draws`), which models the re-planning after the next impact.
* **Margin constraint**: a plan is admissible only if every cost scenario is feasible and no
  *margin scenario* fails at or before the impact it perturbs; the margin scenarios put
  ``+- margin * sigma`` on one impact at a time (``2 N`` of them), so no draw within ``margin``
  standard deviations at any single remaining impact, the last included, makes that impact
  fail. This is the feasibility-aware tail: the last impacts' rebound is checked against the
  noise even where the cost does not weigh it; what follows a perturbed impact is left to the
  re-planning after it.
* **Parameter scenarios** (optional, ``params``): each cost scenario ``s`` also flies its own
  parameter values (``system.with_params(**params[s])``: a draw of the uncertain parameters,
  fixed like the noise draws), so ``J_bar`` averages over the model's spread beside the noise;
  the margin scenarios are then flown on the nominal parameters and on every scenario's, so the
  margin holds across the parameter draws. The scenarios are grouped by parameter values: one
  ``step_batch`` (and one batched derivative call) per distinct system and impact.

Every ``J(xi; eps_s)`` is a sum of squares (:mod:`planners.least_squares`), so ``J_bar`` is one:
the residuals of all scenarios stacked and scaled by ``sqrt(w_s)``; and the scenarios flown side
by side are one chain of impacts (:meth:`ScenarioProblem.model`). The solver is
Levenberg-Marquardt on that stack, each step one Riccati recursion over the impacts
(:mod:`planners.riccati`, as :func:`planners.plan`'s), its trial points projected onto the control box
(:func:`planners.bounds.control_bounds`) and rejected where any scenario is infeasible, like the
planner's own line searches. All scenarios are flown together by the system's ``step_batch``,
and the exact slot derivatives of all ``S N`` impacts come from one call of the system's batched
derivatives (:func:`scenario_linearization`; the system's noise input becomes an extra control
of a twin system, whose derivative columns for it are dropped).
"""

from __future__ import annotations

import math
import time
import weakref
from dataclasses import dataclass

import numpy as np

from parkour_gym.errors import impact_error_type
from parkour_gym.tasks import Task
from planners import DEFAULT_TOL
from planners.bounds import control_bounds
from planners.derivatives import chain_gradient, step_jacobians
from planners.riccati import StageModel

#: Default number of cost scenarios: 0, the nominal cost (chosen by measurement against 16
#: scenarios: ``docs/planner-policy.md``).
DEFAULT_SCENARIOS = 0
#: Default margin, in standard deviations of the noise at one impact.
DEFAULT_MARGIN = 3.0


def noisy_twin(system):
    """``(twin, columns, noise_column)``: a system whose controls include the noise input.

    The twin's controls are the system's, then the noise input unless it is one of them already
    (the ParkourBot with ``energy_as_control``). ``columns`` are the twin's control columns of the
    system's controls (shape ``(m,)``), ``noise_column`` that of the noise input. A system that
    declares no noise input (``noise_input`` ``None``) is its own twin, ``noise_column`` ``None``:
    its scenarios differ by their parameters alone.

    Raises:
        ValueError: if the system cannot be rebuilt with other controls (a system that is not a
            definition of :mod:`parkour_gym.symbolic`).
    """
    noise = system.noise_input
    controls = tuple(system.controls)
    if noise is None:
        return system, np.arange(len(controls)), None
    if noise in controls:
        return system, np.arange(len(controls)), controls.index(noise)
    state = getattr(system, "__getstate__", lambda: None)()
    if not isinstance(state, dict) or "controls" not in state:
        raise ValueError(f"{type(system).__name__} cannot be rebuilt with its noise input "
                         f"{noise!r} as a control; robust planning needs a symbolic system")
    twin = object.__new__(type(system))
    twin.__setstate__({**state, "controls": (*controls, noise)})
    return twin, np.arange(len(controls)), len(controls)


def recourse_draws(n_impacts: int, nodes: int) -> tuple[np.ndarray, np.ndarray]:
    """Gauss-Hermite scenarios of the first impact's noise: ``(draws (S, N), weights (S,))``.

    ``S = nodes`` points of the probabilists' Gauss-Hermite rule (exact expectations of
    polynomials of degree ``2 S - 1`` in a standard normal), the central one (0, for odd ``S``)
    first; the later impacts' noise is 0 (their re-planning will see it).
    """
    points, weights = np.polynomial.hermite_e.hermegauss(nodes)
    order = np.argsort(np.abs(points), kind="stable")
    draws = np.zeros((nodes, n_impacts))
    draws[:, 0] = points[order]
    return draws, weights[order] / weights.sum()


def margin_draws(n_impacts: int, margin: float) -> np.ndarray:
    """The margin scenarios: ``+-margin`` at one impact at a time, shape ``(2 N, N)`` (in units
    of the noise's standard deviation); none for ``margin = 0``."""
    if margin == 0:
        return np.zeros((0, n_impacts))
    eye = np.eye(n_impacts)
    return np.concatenate([-margin * eye, margin * eye])


@dataclass(frozen=True, eq=False)
class ScenarioFlight:
    """``S`` scenarios of one plan flown together.

    Attributes:
        controls: the twin system's controls per scenario and impact, shape ``(S, N, m')``.
        x_minus, x_plus: pre- and post-impact states, shape ``(S, N, n)``.
        taus: impact times, shape ``(S, N)``.
        failure: per scenario 0, or the failure code of its first infeasible impact, ``(S,)``.
        failed_at: per scenario 0, or the index (1-based) of that impact, ``(S,)``.
    """

    controls: np.ndarray
    x_minus: np.ndarray
    x_plus: np.ndarray
    taus: np.ndarray
    failure: np.ndarray
    failed_at: np.ndarray


class ScenarioProblem:
    """The scenario cost ``J_bar`` of a task's controls and its admissibility (module docstring).

    Args:
        task: the task (usually a receding-horizon tail, ``Task.with_start``).
        noise_std: ``sigma``, the standard deviation of the noise input at each impact (>= 0;
            0 for a system that declares no noise input, whose margin is then none: nothing of
            its impacts is perturbed).
        draws: cost scenarios ``eps``, shape ``(S, N)`` standard normal numbers (``S = 0``: the
            nominal cost).
        margin: the margin scenarios' size in standard deviations (>= 0; 0: none).
        weights: the cost scenarios' probabilities, shape ``(S,)`` summing to 1 (default equal:
            the sample average).
        recourse: two-stage: the first impact's control is shared, each scenario has its own
            controls for impacts ``2..N`` (the re-planning after the first impact, which sees
            the first impact's noise; pair it with draws that put the noise on the first
            impact, :func:`recourse_draws`). The margin scenarios fly scenario 0's controls.
        params: parameter scenarios: per cost scenario (``S'`` of them) the parameter values it
            flies (name -> value, for ``task.system.with_params``); ``None``: every scenario
            flies the task's system. Not with ``recourse``.

    Attributes:
        noise: the cost scenarios' noise, ``sigma eps``, shape ``(S', N)`` (``S' = max(S, 1)``).
        size: the number of variables ``z``: ``N m``, or ``m + S' (N - 1) m`` with recourse.
        nfev: scenario flights so far (each flies all scenarios).
        njev: linearizations so far.
        groups: per row of a flight (the cost scenarios, then the margin scenarios) which
            system it flies: 0 the task's, ``1 + s`` (with ``params``) cost scenario ``s``'s.

    Raises:
        ValueError: naming the argument that is wrong.
    """

    def __init__(self, task: Task, noise_std: float, draws, margin: float = 0.0, weights=None,
                 recourse: bool = False, params=None):
        N = task.n_impacts
        draws = np.asarray(draws, dtype=float)
        if draws.ndim != 2 or draws.shape[1] != N or not np.isfinite(draws).all():
            raise ValueError(f"draws must be finite with shape (S, {N}), got {draws.shape}")
        if not (math.isfinite(noise_std) and noise_std >= 0):
            raise ValueError(f"noise_std must be a finite number >= 0, got {noise_std!r}")
        if not (math.isfinite(margin) and margin >= 0):
            raise ValueError(f"margin must be a finite number >= 0, got {margin!r}")
        S = max(len(draws), 1)
        weights = np.full(S, 1.0 / S) if weights is None else np.asarray(weights, dtype=float)
        if weights.shape != (S,) or (weights < 0).any() or not math.isclose(weights.sum(), 1.0):
            raise ValueError(f"weights must be {S} probabilities summing to 1, got {weights.tolist()}")
        if params is not None and (recourse or len(params) != S):
            raise ValueError(f"params must give {S} scenarios' parameter values (one per cost "
                             f"scenario) and goes without recourse, got {len(params)}"
                             + (" with recourse" if recourse else ""))
        self.task = task
        self.weights = weights
        self.recourse = bool(recourse) and N > 1
        self.twin, self._columns, self._noise_column = _twin_of(task.system)
        if self._noise_column is None:
            if noise_std > 0:
                raise ValueError(f"noise_std = {noise_std!r}: the system of task {task.name!r} "
                                 "declares no noise input; plan it with noise_std 0")
            margin = 0.0  # (its margin scenarios would all be the nominal flight)
        self.noise = noise_std * (draws if len(draws) else np.zeros((1, N)))
        self._twins = [self.twin]
        margins = margin_draws(N, margin)
        if params is None:
            cost_groups = np.zeros(S, dtype=np.int64)
        else:  # margins on the nominal parameters and on each scenario's
            self._twins += [self.twin.with_params(**values) for values in params]
            cost_groups = np.arange(1, S + 1)
        copies = len(self._twins)
        self.groups = np.concatenate([cost_groups, np.repeat(np.arange(copies), len(margins))])
        margins = np.tile(margins, (copies, 1))
        self._all_noise = np.concatenate([self.noise, noise_std * margins])
        self._margin_impacts = 1 + np.argmax(margins != 0, axis=1) if len(margins) else np.zeros(0)
        self.shape = task.initial_guess.shape
        m = self.shape[1]
        lo, hi = (b.reshape(self.shape) for b in control_bounds(task))
        self.size = m + S * (N - 1) * m if self.recourse else N * m
        self.lo, self.hi = (self.variables(np.broadcast_to(b, (S, N, m))) for b in (lo, hi))
        self._nominal_noise = None
        if self._noise_column is not None:
            inputs = task.system.impact_inputs_batch(np.arange(1, N + 1), task.initial_guess)
            self._nominal_noise = inputs[:, task.system.input_names.index(task.system.noise_input)]
        eig, vec = np.linalg.eigh(task.weights)
        self._roots = vec * np.sqrt(np.clip(eig, 0.0, None))[:, None, :] @ np.swapaxes(vec, 1, 2)
        self._time_roots = np.sqrt(task.time_weights)
        self.nfev = self.njev = 0
        self._last: tuple[bytes, ScenarioFlight] | None = None

    def variables(self, controls) -> np.ndarray:
        """``z`` from per-scenario controls ``(S', N, m)``, or from one plan ``(N, m)`` that every
        scenario follows."""
        controls = np.asarray(controls, dtype=float)
        if controls.ndim == 2:
            controls = np.broadcast_to(controls, (len(self.noise), *controls.shape))
        if not self.recourse:
            return controls[0].ravel().copy()
        return np.concatenate([controls[0, 0], controls[:, 1:].ravel()])

    def scenario_controls(self, z) -> np.ndarray:
        """Each cost scenario's controls ``(S', N, m)`` of ``z`` (shape ``(size,)``)."""
        z = np.asarray(z, dtype=float)
        S, (N, m) = len(self.noise), self.shape
        if not self.recourse:
            return np.broadcast_to(z.reshape(N, m), (S, N, m))
        out = np.empty((S, N, m))
        out[:, 0] = z[:m]
        out[:, 1:] = z[m:].reshape(S, N - 1, m)
        return out

    def plan(self, z) -> np.ndarray:
        """The plan ``(N, m)`` of ``z``: scenario 0's controls (the first impact's are shared)."""
        return self.scenario_controls(z)[0].copy()

    def fly(self, z) -> ScenarioFlight:
        """Fly the controls ``z`` (shape ``(N m,)`` or ``(N, m)``) in every cost scenario (rows
        ``:S'``) and every margin scenario (rows ``S'..``); the last flight is kept."""
        key = np.asarray(z, dtype=float).tobytes()
        if self._last is None or self._last[0] != key:
            self._last = (key, self.fly_many(np.asarray(z, dtype=float)[None])[0])
        return self._last[1]

    def fly_many(self, zs) -> list[ScenarioFlight]:
        """:meth:`fly` of ``P`` points at once (``zs`` shape ``(P, size)``): all ``P`` times all
        scenarios in one batch per impact."""
        self.nfev += 1
        noise = self._all_noise
        S, N = noise.shape
        cost = np.array([self.scenario_controls(z) for z in np.asarray(zs, dtype=float)])
        P = len(cost)
        xi = np.concatenate([cost, np.repeat(cost[:, :1], S - cost.shape[1], axis=1)], axis=1)
        twin_controls = np.empty((P, S, N, self.twin.control_dim))
        twin_controls[..., self._columns] = xi
        if self._noise_column is None:  # no noise input: the scenarios differ by their parameters
            pass
        elif self._noise_column >= len(self._columns):
            twin_controls[..., self._noise_column] = self._nominal_noise + noise
        else:
            twin_controls[..., self._noise_column] += noise
        twin_controls = twin_controls.reshape(P * S, N, -1)
        n = self.task.system.state_dim
        B = P * S
        x = np.tile(np.asarray(self.task.x0, dtype=float), (B, 1))
        tau = np.full(B, float(self.task.tau0))
        x_minus, x_plus, taus = np.empty((B, N, n)), np.empty((B, N, n)), np.empty((B, N))
        failure = np.zeros(B, dtype=np.int64)
        failed_at = np.zeros(B, dtype=np.int64)
        groups = _grouped(self._twins, np.tile(self.groups, P))
        for k in range(N):
            u = self.twin.impact_inputs_batch(np.full(B, k + 1), twin_controls[:, k])
            duration, code = np.empty(B), np.empty(B, dtype=np.int64)
            for twin, rows in groups:
                duration[rows], x_minus[rows, k], x[rows], code[rows] = twin.step_batch(x[rows],
                                                                                       u[rows])
            failed_at = np.where((failure == 0) & (code > 0), k + 1, failed_at)
            failure = np.where(failure == 0, code, failure)
            tau = tau + duration
            x_plus[:, k], taus[:, k] = x, tau
        rows = [slice(p * S, (p + 1) * S) for p in range(P)]
        return [ScenarioFlight(twin_controls[r], x_minus[r], x_plus[r], taus[r], failure[r],
                               failed_at[r]) for r in rows]

    def scenario_costs(self, flight: ScenarioFlight) -> np.ndarray:
        """``J(xi_s; eps_s)`` of the cost scenarios, shape ``(S',)`` (``inf`` where one failed)."""
        S, N = self.noise.shape
        k = np.tile(np.arange(1, N + 1), S)
        stage = self.task.stage_cost_batch(k, flight.x_plus[:S].reshape(S * N, -1),
                                           flight.taus[:S].ravel()).reshape(S, N)
        return np.where(flight.failure[:S] == 0, stage.sum(axis=1), np.inf)

    def admissible(self, flight: ScenarioFlight) -> bool:
        """Whether every cost scenario is feasible and no margin scenario fails at or before the
        impact it perturbs (what happens after it is for the later re-planning)."""
        S = len(self.noise)
        return not flight.failure[:S].any() and not (
            (flight.failed_at[S:] > 0) & (flight.failed_at[S:] <= self._margin_impacts)).any()

    def value(self, z) -> float:
        """``J_bar(z)``, or ``inf`` unless ``z`` is :meth:`admissible`."""
        return self._value(self.fly(z))

    def values(self, zs) -> np.ndarray:
        """:meth:`value` of ``P`` control sequences (shape ``(P, N m)``), flown together; the
        flight of the lowest value is kept (as :meth:`fly` keeps its flight)."""
        zs = np.asarray(zs, dtype=float)
        flights = self.fly_many(zs)
        values = np.array([self._value(flight) for flight in flights])
        best = int(np.argmin(values))
        self._last = (zs[best].tobytes(), flights[best])
        return values

    def _value(self, flight: ScenarioFlight) -> float:
        if not self.admissible(flight):
            return math.inf
        return float(self.weights @ self.scenario_costs(flight))

    def cost_flight(self, z) -> ScenarioFlight:
        """The cost scenarios' part (rows ``:S'``) of :meth:`fly`.

        Raises:
            ImpactError: if a cost scenario is infeasible at ``z`` (naming the impact).
        """
        S = len(self.noise)
        full = self.fly(z)
        flight = ScenarioFlight(full.controls[:S], full.x_minus[:S], full.x_plus[:S], full.taus[:S],
                                full.failure[:S], full.failed_at[:S])
        if flight.failure.any():
            s = int(np.argmax(flight.failure > 0))
            reason = self.twin.failure_reasons[flight.failure[s] - 1]
            raise impact_error_type(reason)(int(flight.failed_at[s]),
                                            f"scenario {s} of the scenario cost fails")
        return flight

    def model(self, z) -> ScenarioModel:
        """The gradient and the Gauss-Newton model of ``J_bar`` at ``z`` as one chain of impacts.

        The cost scenarios are flown side by side, so ``J_bar`` is a chain over the impacts
        whose state stacks every scenario's ``y_k = [x_k^+; tau_k]`` (``S' (n+1)`` numbers):
        ``Gamma_k`` block diagonal over the scenarios, each stage cost weighted by ``w_s``, and
        the controls of impact ``k`` shared by every scenario (their ``Upsilon_k^k`` stacked)
        or, with recourse, each scenario's own after the first impact (block diagonal; the first
        impact's ``(S' - 1) m`` extra columns are zero and held). Its Gauss-Newton matrix is
        the dense ``R^T R`` of the stacked residuals (``tests/dense_models.py`` keeps that
        form as the cross-check), factored by the same Riccati recursion as
        :func:`planners.plan`'s (:mod:`planners.riccati`), O(N) per solve.

        Raises:
            ImpactError: if a cost scenario is infeasible at ``z`` (naming the impact).
        """
        self.njev += 1
        flight = self.cost_flight(z)
        Gamma, Upsilon = scenario_linearization(self.task, self._twins, flight, self._columns,
                                                self.groups[:len(self.noise)])
        S, N, n1, m = Upsilon.shape
        k = np.tile(np.arange(1, N + 1), S)
        d_state, d_time = self.task.stage_cost_gradient(
            k, flight.x_plus.reshape(S * N, -1), flight.taus.ravel())
        C = np.concatenate([d_state.reshape(S, N, n1 - 1), d_time.reshape(S, N, 1)], axis=2)
        C *= self.weights[:, None, None]
        stage = self.task.stage_cost_hessians()
        width = S * m if self.recourse else m
        chain_gamma = np.zeros((N, S * n1, S * n1))
        chain_upsilon = np.zeros((N, S * n1, width))
        chain_stage = np.zeros((N, S * n1, S * n1))
        for s in range(S):
            rows = slice(s * n1, (s + 1) * n1)
            chain_gamma[:, rows, rows] = Gamma[s]
            chain_stage[:, rows, rows] = self.weights[s] * stage
            if self.recourse:
                chain_upsilon[0, rows, :m] = Upsilon[s, 0]
                chain_upsilon[1:, rows, s * m:(s + 1) * m] = Upsilon[s, 1:]
            else:
                chain_upsilon[:, rows] = Upsilon[s]
        chain = StageModel(chain_gamma, chain_upsilon, chain_stage)
        stage_gradient = chain_gradient(np.swapaxes(C, 0, 1).reshape(N, S * n1), chain_gamma,
                                        chain_upsilon)
        return ScenarioModel(chain, self._layout(width), stage_gradient, self.size)

    def _layout(self, width: int) -> np.ndarray:
        """Where each of the chain's controls (``(N, width)``) sits in ``z``; -1 for the first
        impact's held extra columns under recourse."""
        N, m = self.shape
        if not self.recourse:
            return np.arange(N * m).reshape(N, m)
        S = width // m
        out = np.full((N, width), -1)
        out[0, :m] = np.arange(m)
        own = m + np.arange(S * (N - 1) * m).reshape(S, N - 1, m)
        out[1:] = np.swapaxes(own, 0, 1).reshape(N - 1, width)
        return out

    def gradient(self, z) -> np.ndarray:
        """``D J_bar(z)``, shape ``(size,)`` (the costates of :meth:`model`'s chain); raises like
        :meth:`cost_flight`."""
        return self.model(z).gradient


class ScenarioModel:
    """:meth:`ScenarioProblem.model`: ``D J_bar`` and the Gauss-Newton model on ``z``.

    Attributes:
        gradient: ``D J_bar(z)``, shape ``(size,)``.
        diagonal: the Gauss-Newton matrix's diagonal on ``z``, shape ``(size,)``.
    """

    def __init__(self, chain: StageModel, layout: np.ndarray, stage_gradient: np.ndarray,
                 size: int):
        self._chain, self._layout = chain, layout
        self._real = layout >= 0
        self.gradient = self._to_z(stage_gradient, size)
        self.diagonal = self._to_z(chain.diagonal(), size)

    def _to_z(self, values: np.ndarray, size: int) -> np.ndarray:
        out = np.zeros(size)
        out[self._layout[self._real]] = values[self._real]
        return out

    def _to_chain(self, z: np.ndarray) -> np.ndarray:
        out = np.zeros(self._layout.shape)
        out[self._real] = z[self._layout[self._real]]
        return out

    def quadratic(self, p: np.ndarray) -> float:
        """``p.(R^T R).p`` for a step ``p`` on ``z``."""
        return self._chain.quadratic(self._to_chain(p).ravel())

    def step(self, mu: float, scale: np.ndarray) -> np.ndarray | None:
        """``p = -(R^T R + mu diag(scale))^{-1} g`` on ``z`` (``scale > 0``, shape ``(size,)``),
        or ``None`` where that matrix is not positive definite to rounding.

        Solved as ``(D R^T R D + mu I) q = -D g`` with ``p = D q``, ``D = diag(scale)^{-1/2}``:
        the scaling multiplies the columns of each impact's ``Upsilon_k^k``, so the chain and its
        recursion stay as they are.
        """
        root = self._to_chain(1.0 / np.sqrt(scale))
        chain = self._chain
        scaled = StageModel(chain.Gamma, chain.Upsilon * root[:, None, :], chain.stage_hessians)
        factor = scaled.factor(mu, self._real.ravel())
        if factor is None:
            return None
        g = self._to_chain(self.gradient)
        q = factor.step((root * g).ravel())[0]
        return self._to_z(root * q, len(self.gradient))


def scenario_linearization(task: Task, twins, flight: ScenarioFlight, columns,
                           groups=None) -> tuple[np.ndarray, np.ndarray]:
    """``Gamma_k`` and ``Upsilon_k^k`` (:mod:`planners.derivatives`) of every scenario and impact.

    The slot derivatives of all ``S N`` impacts come from one call each of the twin systems'
    ``flight_derivatives_batch`` and ``impact_map_derivatives_batch`` per system (``twins``, of
    :func:`noisy_twin` and their ``with_params``; ``groups``, shape ``(S,)``, the index of each
    scenario's, default all the first) at its controls (the noise input a control, set to the
    scenario's value); ``columns`` pick the task's own controls.

    Returns:
        ``(Gamma, Upsilon)``: shapes ``(S, N, n+1, n+1)`` and ``(S, N, n+1, m)``.
    """
    S, N, m_twin = flight.controls.shape
    n = task.system.state_dim
    x_prev = np.concatenate([np.broadcast_to(np.asarray(task.x0, float), (S, 1, n)),
                             flight.x_plus[:, :-1]], axis=1).reshape(S * N, n)
    tau_prev = np.concatenate([np.full((S, 1), float(task.tau0)), flight.taus[:, :-1]],
                              axis=1).ravel()
    k = np.tile(np.arange(1, N + 1), S)
    xi = flight.controls.reshape(S * N, m_twin)
    x_minus = flight.x_minus.reshape(S * N, n)
    tau = flight.taus.ravel()
    groups = np.zeros(S, dtype=np.int64) if groups is None else np.asarray(groups)
    step = np.empty((S * N, n + 1, n + 1 + m_twin))
    for twin, rows in _grouped(twins, np.repeat(groups, N)):
        step[rows] = step_jacobians(twin, k[rows], x_prev[rows], tau_prev[rows], xi[rows],
                                    tau[rows], x_minus[rows])[0]
    cols = n + 1 + np.asarray(columns)
    return (step[:, :, :n + 1].reshape(S, N, n + 1, n + 1),
            step[:, :, cols].reshape(S, N, n + 1, len(columns)))


def _grouped(systems: list, groups: np.ndarray) -> list[tuple]:
    """``(system, rows)`` for each of ``systems`` that a row of ``groups`` (indices into
    ``systems``) names: with one system, every row (``slice(None)``: the batch as it is)."""
    if len(systems) == 1:
        return [(systems[0], slice(None))]
    pairs = [(system, np.flatnonzero(groups == g)) for g, system in enumerate(systems)]
    return [(system, rows) for system, rows in pairs if len(rows)]


_TWINS: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()


def _twin_of(system):
    """:func:`noisy_twin` of ``system``, made once per system object (its kernels load once)."""
    try:
        return _TWINS[system]
    except (KeyError, TypeError):
        twin = noisy_twin(system)
    try:
        _TWINS[system] = twin
    except TypeError:
        pass  # a system that cannot be weakly referenced is rebuilt every time
    return twin


@dataclass(frozen=True)
class RobustResult:
    """What :func:`robust_plan` found.

    Attributes:
        x: the controls, shape ``(N, m)``.
        cost: ``J_bar(x)`` (``inf`` if no admissible start was found; then ``x`` is the best
            start by nominal cost).
        margin: the margin, in standard deviations, that ``x`` keeps (the requested one, or the
            largest of the tried fractions of it that some start met).
        iterations: accepted Levenberg-Marquardt steps.
        nfev: scenario flights.
        success: the projected gradient fell under ``tol`` or no step could lower the cost.
        seconds: wall time.
    """

    x: np.ndarray
    cost: float
    margin: float
    iterations: int
    nfev: int
    success: bool
    seconds: float


#: The fractions of the requested margin tried, in order, when no start meets it.
MARGIN_FRACTIONS = (1.0, 0.5, 0.25, 0.0)


def robust_plan(task: Task, noise_std: float, draws, starts, margin: float = DEFAULT_MARGIN,
                tol: float = DEFAULT_TOL, maxiter: int = 4, weights=None,
                recourse: bool = False, params=None) -> RobustResult:
    """Minimize the scenario cost of ``task`` subject to the margin constraint.

    Args:
        task: the task.
        noise_std: the noise's standard deviation per impact (0 for a system that declares no
            noise input: :class:`ScenarioProblem`).
        draws: the cost scenarios, shape ``(S, N)`` of standard normal numbers (common random
            numbers: pass the same draws for every solve; ``S = 0`` for the nominal cost).
        starts: candidate starting controls, each ``(N, m)`` (a warm start, the nominal plan, a
            cold guess); the admissible one (clipped to the box) of lowest ``J_bar`` is the start.
        margin: the margin in standard deviations (:func:`margin_draws`). If no start meets it,
            the largest of :data:`MARGIN_FRACTIONS` of it that one meets is used.
        weights, recourse, params: of :class:`ScenarioProblem`.
        tol: stop when the projected gradient's norm is below ``tol`` (the planner's test, so a
            start that :func:`planners.plan` solved and that meets the margin is kept as it is).
        maxiter: most accepted steps.

    Returns:
        A :class:`RobustResult`.
    """
    begin = time.perf_counter()
    starts = [np.asarray(s, dtype=float).reshape(task.initial_guess.shape) for s in starts]
    nfev = 0
    for fraction in MARGIN_FRACTIONS:
        problem = ScenarioProblem(task, noise_std, draws, margin * fraction, weights, recourse,
                                  params)
        clipped = np.clip([problem.variables(start) for start in starts], problem.lo, problem.hi)
        values = problem.values(clipped)
        best = int(np.argmin(values))
        if math.isfinite(values[best]):
            z, f, iterations, success = _levenberg_marquardt(problem, clipped[best], values[best],
                                                             tol, maxiter)
            return RobustResult(problem.plan(z), f, margin * fraction, iterations,
                                nfev + problem.nfev, success, time.perf_counter() - begin)
        nfev += problem.nfev
    return RobustResult(starts[0].copy(), math.inf, 0.0, 0, nfev, False, time.perf_counter() - begin)


def _levenberg_marquardt(problem: ScenarioProblem, z, f: float, tol: float, maxiter: int):
    """Levenberg-Marquardt on the stacked residuals from an admissible ``z`` of cost ``f``:
    ``(z, f, accepted steps, converged)``.

    Trial points are clipped to the box; a trial that is inadmissible or does not lower
    ``J_bar`` is rejected and the damping raised (to at least 1, then tenfold; the damping is
    relative to the diagonal of ``R^T R``), at most :data:`MAX_REJECTIONS` times in a row.
    Converged: the projected gradient's norm is under ``tol``, or the model predicts a decrease
    under :data:`RELATIVE_DECREASE` times ``J_bar``, or no trial is accepted.
    """
    mu, iterations = 1e-3, 0
    lo, hi = problem.lo, problem.hi
    while iterations < maxiter:
        model = problem.model(z)
        g = model.gradient
        free = ~(((z <= lo) & (g > 0)) | ((z >= hi) & (g < 0)))
        if np.linalg.norm(g[free]) < tol:
            return z, f, iterations, True
        scale = np.maximum(model.diagonal, 1e-12)
        for _ in range(MAX_REJECTIONS):
            p = model.step(mu, scale)
            if p is None:  # R^T R + mu D singular to rounding: damp more
                mu = max(10.0 * mu, 1.0)
                continue
            step = np.clip(z + p, lo, hi) - z
            predicted = -(g @ step + 0.5 * model.quadratic(step))
            if predicted <= RELATIVE_DECREASE * f:
                return z, f, iterations, True
            f_trial = problem.value(z + step)
            if f_trial < f:
                z, f, mu = z + step, f_trial, max(mu / 10.0, 1e-6)
                iterations += 1
                break
            mu = max(10.0 * mu, 1.0)
        else:
            return z, f, iterations, True  # at the margin constraint: no admissible decrease
    return z, f, iterations, False


#: Rejected trials in a row after which :func:`_levenberg_marquardt` stops.
MAX_REJECTIONS = 6
#: :func:`_levenberg_marquardt` stops when the model's predicted decrease is below this
#: fraction of the cost.
RELATIVE_DECREASE = 1e-6
