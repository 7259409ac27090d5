"""A peer of the project's planners: Crocoddyl's FDDP and box-FDDP on the impact-to-impact map.

The same task (system, start, stage costs, control box, initial guess) written as a Crocoddyl
user writes a system Crocoddyl does not ship: a ``crocoddyl.ShootingProblem`` of action models
in Python (:class:`ImpactActionModel`, ``crocoddyl.ActionModelAbstract`` subclasses with
``calc`` and ``calcDiff``) on the project's own kernels, solved by ``crocoddyl.SolverFDDP`` and
``crocoddyl.SolverBoxFDDP`` (:data:`SOLVERS`).

One node per impact. Crocoddyl's state is ``y_k = [x_k^+; tau_k]`` ``(n+1,)`` (the state's
units, then time), so a time weight ``w_k`` is costed as the project costs it; node ``k = 1..N``
is the running model of impact ``k`` with the control ``u = xi_k`` ``(m,)``, node ``N+1`` the
terminal model (no control)::

    y_k    = F_k(y_{k-1}, xi_k) = [Delta(flight(x_{k-1}^+, T_k), u_k); tau_{k-1} + T_k]
    cost_k = L_{k-1}(y_{k-1})                (k = 2..N+1; 0 at k = 1, whose y_0 is the start)

with ``L_k`` the task's stage cost (:meth:`~parkour_gym.tasks.Task.stage_cost`, ``1/2 e^T
blockdiag(Q_k, w_k) e``, ``e = y_k - [x_{k,d}; tau_{k,d}]``): Crocoddyl's running cost of a
node is the cost of the state it starts from, so the cost of impact ``k`` is paid at node
``k+1`` and the terminal node pays ``L_N``. The sum is ``J`` (:meth:`ShootingPeer.cost` checks
it against ``task.cost``). ``calc`` steps the system's compiled scalar step
(:meth:`~parkour_gym.system.HybridImpactSystem.step`, the environments' and the rollout's);
``calcDiff`` gives ``Fx = Gamma_k`` ``(n+1, n+1)`` and ``Fu = Upsilon_k^k`` ``(n+1, m)`` from
the system's compiled linearization of the one impact (the kernel that
:func:`planners.derivatives.linearize` calls for a whole trajectory, called with ``N = 1`` on
the system sliced to impact ``k``; 4x faster per node than the batched slot derivatives of
:func:`planners.derivatives.step_jacobians`, its fallback without numba), ``Lx = C_{k-1}``,
``Lxx = blockdiag(Q, w)``, ``Lu = Luu = Lxu = 0``. As Crocoddyl's protocol allows
(``calcDiff`` follows ``calc`` at the same point), ``calc`` keeps the flight's end in the
node's data for the fallback. An impact
that cannot happen (an :class:`~parkour_gym.errors.ImpactError`) sets the cost and the next
state to NaN, which Crocoddyl's line search rejects as it rejects a diverged rollout.

FDDP (Mastalli et al. 2020) is a Gauss-Newton method on the same chain (the dynamics'
second derivatives are dropped, as :func:`planners.least_squares.gauss_newton` drops them):
Riccati backward pass, regularized, a nonlinear rollout with a backtracking line search.
``SolverBoxFDDP`` projects its controls onto ``model.u_lb .. model.u_ub``, here the box of
:func:`planners.bounds.control_bounds` (the ParkourBot's leg-angle bounds); ``SolverFDDP``
takes no bounds (the conditions' NaN are its only barrier). Both start from the task's guess
rolled out (``is_feasible = True``, no gaps) with Crocoddyl's default first regularization
``1e-9``, and stop at :data:`TH_STOP`: Crocoddyl's stopping test is the expected reduction
of the cost by the next step, ``|d_1 + d_2 / 2|`` of its quadratic model (not a gradient norm),
and ``1e-14`` is below ``1e-9`` of the climb's cost (about ``1.6e-4``), the margin within which
the benchmark compares costs (Crocoddyl's default ``1e-9`` stops the unbounded FDDP on the
6-impact climb with ``||D J|| = 3e-4`` and its cost ``4e-7`` relative above its minimum; at
``N = 100`` and ``1000`` the two thresholds take the same iterations but one).
The returned controls are checked by the
project's rollout (:meth:`~parkour_gym.tasks.Task.cost`).

Needs crocoddyl (``pip install -e .[bench]``), imported with this module.
"""

from __future__ import annotations

import math
import time

import crocoddyl
import numpy as np

from parkour_gym.errors import ImpactError
from parkour_gym.tasks import Task
from planners.bounds import control_bounds
from planners.derivatives import step_jacobians

#: Crocoddyl's ``th_stop``: the expected cost reduction of the next step below which it stops.
TH_STOP = 1e-14
#: Crocoddyl's iteration cap (``solve(..., maxiter)``).
MAX_ITERATIONS = 500
#: The solvers, by the name the benchmark prints.
SOLVERS = {"FDDP": crocoddyl.SolverFDDP, "BoxFDDP": crocoddyl.SolverBoxFDDP}


class ImpactActionModel(crocoddyl.ActionModelAbstract):
    """Node ``k`` of the shooting problem (module docstring): impact ``k``'s step from
    ``y_{k-1}`` with ``u = xi_k`` (``k <= N``) or the terminal node (``k = N+1``, no control),
    costing ``L_{k-1}(y_{k-1})`` (nothing at ``k = 1``).

    Args:
        task: the task.
        k: the node, ``1 .. N+1``.
        hessians: ``task.stage_cost_hessians()`` ``(N, n+1, n+1)``, made once for every node
            (default: made here; a node keeps only its own row).

    Attributes:
        calls: ``[calc, calcDiff]`` calls so far (Crocoddyl's callbacks into Python).
        seconds: ``[calc, calcDiff]`` wall seconds inside them so far.
    """

    def __init__(self, task: Task, k: int, hessians: np.ndarray | None = None):
        system, N = task.system, task.n_impacts
        if not 1 <= k <= N + 1:
            raise ValueError(f"node k must be in 1..{N + 1}, got {k}")
        self.n = system.state_dim
        super().__init__(crocoddyl.StateVector(self.n + 1), system.control_dim if k <= N else 0, 0)
        self.task, self.system, self.k = task, system, k
        self.running = k <= N
        if k >= 2:  # blockdiag(Q, w) of impact k-1, a copy (not a view that keeps all N alive)
            hessians = task.stage_cost_hessians() if hessians is None else hessians
            self.hessian = hessians[k - 2].copy()
        else:
            self.hessian = None
        self.target = (np.append(task.targets[k - 2], task.time_targets[k - 2]) if k >= 2
                       else None)
        self.calls = [0, 0]
        self.seconds = [0.0, 0.0]
        impact = system.sliced(k - 1, k) if self.running else None
        layout = impact.compiled_planner_layout(1) if impact is not None else None
        if layout is not None:  # the compiled linearization of this one impact
            _, inputs, self._columns, self._params = layout
            self._inputs = inputs.copy()
            self._kernel = impact.compiled_kernel("linearize")
            self._no_costs = (np.zeros((1, self.n, self.n)), np.zeros((1, self.n)), np.zeros(1),
                              np.zeros(1))
        else:
            self._kernel = None

    def createData(self):  # noqa: N802 (Crocoddyl's name)
        """The node's :class:`ImpactActionData`."""
        return ImpactActionData(self)

    def calc(self, data, y, u=None):
        """Cost and next state at ``y`` ``(n+1,)`` and ``u`` ``(m,)``; NaN where impact ``k``
        cannot happen."""
        start = time.perf_counter()
        self.calls[0] += 1
        n = self.n
        data.cost = 0.0 if self.hessian is None else self.task.stage_cost(
            self.k - 1, y[:n].tolist(), float(y[n]))
        if u is not None and self.running:
            try:
                duration, x_minus, x_plus = self.system.step(
                    self.k, y[:n].tolist(), self.system.impact_inputs(self.k, u))
            except ImpactError:
                data.cost = math.nan
                data.xnext[:] = math.nan
            else:
                data.xnext[:n] = x_plus
                data.xnext[n] = y[n] + duration
                data.x_minus = x_minus  # the flight's end, for calcDiff at the same point
        self.seconds[0] += time.perf_counter() - start

    def calcDiff(self, data, y, u=None):  # noqa: N802 (Crocoddyl's name)
        """``Lx, Lxx`` of the node's cost and ``Fx, Fu`` of impact ``k``'s step at the point of
        the last :meth:`calc`: the system's compiled linearization of the one impact (the
        kernel of :func:`planners.derivatives.linearize`), else its batched slot derivatives
        (:func:`planners.derivatives.step_jacobians`)."""
        start = time.perf_counter()
        self.calls[1] += 1
        if self.hessian is not None:
            data.Lx[:] = self.hessian @ (y - self.target)
            data.Lxx[:, :] = self.hessian
        if u is not None and self.running:
            n = self.n
            if self._kernel is not None:
                self._inputs[0, self._columns] = u
                out = self._kernel(y[:n].copy(), float(y[n]), self._inputs, *self._no_costs,
                                   self._params)
                gamma, upsilon = out[6][0], out[7][0]
            else:
                step, _, _ = step_jacobians(self.system, np.array([self.k]), y[None, :n], y[n:],
                                            np.asarray(u, dtype=float)[None], data.xnext[n:],
                                            np.asarray(data.x_minus, dtype=float)[None])
                gamma, upsilon = step[0, :, :n + 1], step[0, :, n + 1:]
            data.Fx[:, :] = gamma
            data.Fu[:] = upsilon.reshape(data.Fu.shape)
        self.seconds[1] += time.perf_counter() - start


class ImpactActionData(crocoddyl.ActionDataAbstract):
    """Crocoddyl's data of a node, and the pre-impact state ``x_minus`` (``n`` floats) of its
    last :meth:`ImpactActionModel.calc`."""

    def __init__(self, model: ImpactActionModel):
        super().__init__(model)
        self.x_minus = (math.nan,) * model.n


class ShootingPeer:
    """The task's shooting problem, built once, solved by :data:`SOLVERS` (module docstring).

    Args:
        task: the task.

    Attributes:
        problem: the ``crocoddyl.ShootingProblem`` (``N`` running nodes, one terminal).
        models: the running :class:`ImpactActionModel` nodes, then the terminal one.
        build_seconds: wall time of building the models and the problem.
    """

    def __init__(self, task: Task):
        start = time.perf_counter()
        N, m = task.n_impacts, task.system.control_dim
        self.task = task
        hessians = task.stage_cost_hessians()
        self.models = [ImpactActionModel(task, k, hessians) for k in range(1, N + 2)]
        lo, hi = control_bounds(task)
        for model, low, high in zip(self.models, lo.reshape(N, m), hi.reshape(N, m), strict=False):
            model.u_lb, model.u_ub = low, high
        self.y0 = np.append(np.asarray(task.x0, dtype=float), float(task.tau0))
        self.problem = crocoddyl.ShootingProblem(self.y0, self.models[:-1], self.models[-1])
        self.build_seconds = time.perf_counter() - start

    def trajectory(self, controls) -> tuple[list, list]:
        """``(xs, us)`` of the controls ``(N, m)`` rolled out by the project: ``N+1`` states
        ``[x_k^+; tau_k]`` from ``y_0`` and ``N`` controls, Crocoddyl's warm start.

        Raises:
            ImpactError: if the controls are infeasible.
        """
        traj = self.task.rollout(controls)
        xs = [self.y0] + [np.append(x, tau) for x, tau in zip(traj.x_plus, traj.taus, strict=True)]
        return xs, [np.array(u, dtype=float) for u in traj.controls]

    def cost(self, controls) -> float:
        """The shooting problem's total cost at the rollout of ``controls`` (``problem.calc``):
        ``task.cost(controls)`` to rounding."""
        xs, us = self.trajectory(controls)
        return float(self.problem.calc(xs, us))

    def solve(self, solver: str, initial_guess=None) -> dict:
        """Solve from ``initial_guess`` (controls ``(N, m)``; default the task's) by ``solver``
        (a key of :data:`SOLVERS`).

        Returns:
            ``x`` (controls ``(N, m)``), ``cost`` (``task.cost(x)``, the project's rollout; NaN
            if infeasible, then ``error`` says why), ``crocoddyl_cost`` (the solver's),
            ``iterations``, ``seconds`` (the ``solve`` call only), ``build_seconds``,
            ``success`` (Crocoddyl's: its stopping test met), ``stop`` (its last stopping
            value), ``callbacks`` (``calc`` and ``calcDiff`` calls of the solve) and
            ``callback_seconds`` (their wall seconds, inside the solve's, the two apart).
        """
        if solver not in SOLVERS:
            raise ValueError(f"solver must be one of {', '.join(SOLVERS)}, got {solver!r}")
        guess = self.task.initial_guess if initial_guess is None else initial_guess
        xs, us = self.trajectory(guess)
        ddp = SOLVERS[solver](self.problem)
        ddp.th_stop = TH_STOP
        before = self._callbacks()
        start = time.perf_counter()
        success = ddp.solve(xs, us, MAX_ITERATIONS, True, 1e-9)
        seconds = time.perf_counter() - start
        calls, inside = (np.array(after) - np.array(now)
                         for after, now in zip(self._callbacks(), before, strict=True))
        controls = np.array(ddp.us, dtype=float).reshape(self.task.n_impacts, -1)
        out = {"x": controls, "crocoddyl_cost": float(ddp.cost), "iterations": int(ddp.iter),
               "seconds": seconds, "build_seconds": self.build_seconds, "success": bool(success),
               "stop": float(ddp.stop), "callbacks": tuple(int(c) for c in calls),
               "callback_seconds": tuple(float(t) for t in inside)}
        try:
            out["cost"] = float(self.task.cost(controls))
        except ImpactError as exc:
            out["cost"], out["error"] = math.nan, str(exc)
        return out

    def _callbacks(self) -> tuple[list[int], list[float]]:
        """The nodes' ``calc`` and ``calcDiff`` calls and seconds so far, summed."""
        return ([sum(model.calls[i] for model in self.models) for i in (0, 1)],
                [sum(model.seconds[i] for model in self.models) for i in (0, 1)])
