"""The explicit first derivative of the cost (paper, Section V and Appendix).

For every impact ``k`` the system's slot derivatives give (eqs. 11-12)::

    alpha_k = Phi_{k-1} + f_{k-1}(x_k^-) D2 tau_k^T                      (n, n)
    beta_k  = f_{k-1}(x_k^-) D3 tau_k - Phi_{k-1} f_{k-1}(x_{k-1}^+)     (n,)
    Gamma_k = [[D1 Delta_k alpha_k, D1 Delta_k beta_k],
               [D2 tau_k^T,         D3 tau_k        ]]                   (n+1, n+1)
    Upsilon_k^k = [[D1 Delta_k f_{k-1}(x_k^-) D1 tau_k + D2 Delta_k],
                   [D1 tau_k                                      ]]    (n+1, m)  (eqs. 23-25)
    C_k = [D1 L_k, D2 L_k]                                               (n+1,)

``Upsilon_k^i = [D_{xi_i} x_k^+; D_{xi_i} tau_k]`` is the derivative of the ``k``-th post-impact
state and impact time with respect to the ``i``-th control: ``Gamma_k ... Gamma_{i+1}
Upsilon_i^i`` for ``k > i`` and 0 for ``k < i`` (eq. 11). The gradient is ``D_{xi_i} J =
sum_{k >= i} C_k Upsilon_k^i`` (eq. 12).

:func:`paper_gradient` evaluates eqs. (11)-(12) as written, O(N^2), and returns the whole
Jacobian too; :func:`adjoint_gradient` sums the same products from the last impact backward,
``lambda_N = C_N, lambda_{k-1} = C_{k-1} + lambda_k Gamma_k``, ``D_{xi_k} J = lambda_k
Upsilon_k^k``, in O(N).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from parkour_gym.rollout import Trajectory, as_controls
from parkour_gym.system import FlightDerivatives, ImpactMapDerivatives
from parkour_gym.tasks import Task


@dataclass(frozen=True, eq=False)
class Linearization:
    """The per-impact quantities of Section V along one trajectory.

    Attributes:
        trajectory: the rollout (its cost is ``task.trajectory_cost(trajectory)``).
        C: ``C_k``, shape ``(N, n+1)``.
        Gamma: ``Gamma_k``, shape ``(N, n+1, n+1)`` (``Gamma_1`` maps perturbations of the
            start, which are zero; it is kept for uniform indexing).
        Upsilon: ``Upsilon_k^k``, shape ``(N, n+1, m)``.
        flight: the system's slot derivatives of every flight, batched (leading axis ``N``).
        impact: the system's slot derivatives of every impact map, batched.
    """

    trajectory: Trajectory
    C: np.ndarray
    Gamma: np.ndarray
    Upsilon: np.ndarray
    flight: FlightDerivatives | None = None
    impact: ImpactMapDerivatives | None = None


def trajectory_starts(traj: Trajectory) -> tuple[np.ndarray, np.ndarray]:
    """``(x_{k-1}^+, tau_{k-1})`` of every flight ``k = 1..N``: shapes ``(N, n)`` and ``(N,)``."""
    x_prev = np.concatenate([traj.x0[None], traj.x_plus[:-1]])
    tau_prev = np.concatenate([[traj.tau0], traj.taus[:-1]])
    return x_prev, tau_prev


def flight_jacobian(fl: FlightDerivatives) -> np.ndarray:
    """``D G_k``, the Jacobian of every flight ``(x_{k-1}^+, tau_{k-1}, xi_k) -> (x_k^-, tau_k)``.

    Args:
        fl: the batched slot derivatives of ``N`` flights.

    Returns:
        Shape ``(N, n+1, n+1+m)``: ``[[alpha_k, beta_k, f_{k-1}(x_k^-) D1 tau_k^T], [D2 tau_k^T,
        D3 tau_k, D1 tau_k^T]]`` (eqs. 11, 22 and 25).
    """
    N, n = fl.f_end.shape
    m = fl.d_tau_d_control.shape[1]
    jac = np.empty((N, n + 1, n + 1 + m))
    jac[:, n, :n] = fl.d_tau_d_state
    jac[:, n, n] = fl.d_tau_d_time
    jac[:, n, n + 1:] = fl.d_tau_d_control
    # alpha_k, beta_k and f D1 tau_k are f_{k-1}(x_k^-) times the tau row, plus Phi [I, -f(x^+)].
    jac[:, :n] = fl.f_end[:, :, None] * jac[:, n][:, None, :]
    jac[:, :n, :n] += fl.phi
    jac[:, :n, n] -= (fl.phi @ fl.f_start[:, :, None])[:, :, 0]
    return jac


def linearize(task: Task, controls) -> Linearization:
    """Roll out ``controls`` and compute ``C_k``, ``Gamma_k`` and ``Upsilon_k^k`` for every k.

    The rollout is sequential; the slot derivatives of all impacts are then computed at once
    through the system's batched methods. A system with a compiled planner kernel
    (:meth:`~parkour_gym.system.HybridImpactSystem.compiled_planner`) does all of it in one
    compiled call, the same quantities to rounding. ``[Gamma_k, Upsilon_k^k]`` is the Jacobian of the
    step ``(x_{k-1}^+, tau_{k-1}, xi_k) -> (x_k^+, tau_k)``: ``[[D1 Delta_k, D2 Delta_k], [0,
    0]]`` applied to ``(x_k^-, xi_k)`` of the flight, with the impact time passed through.

    Raises:
        ImpactError: if the controls are infeasible.
    """
    system = task.system
    xi = as_controls(controls, task.n_impacts, system.control_dim)
    out = system.compiled_planner("linearize", task.x0, task.tau0, xi, *_stage_arrays(task))
    if out is not None and out[0] == 0:
        taus, x_minus, x_plus, C, Gamma, Upsilon, *parts = out[2:]
        N = len(taus)
        fl = FlightDerivatives(d_tau_d_state=parts[0], d_tau_d_control=parts[1],
                               d_tau_d_time=np.ones(N), phi=parts[2], f_start=parts[3],
                               f_end=parts[4])
        traj = Trajectory(x0=np.asarray(task.x0, dtype=float), tau0=float(task.tau0), controls=xi,
                          taus=taus, x_minus=x_minus, x_plus=x_plus)
        return Linearization(traj, C, Gamma, Upsilon, fl,
                             ImpactMapDerivatives(d_state=parts[5], d_control=parts[6]))
    traj = task.rollout(xi)  # the numpy path, or the rollout that raises the failure's error
    N, n = traj.n_impacts, system.state_dim
    k = np.arange(1, N + 1)
    x_prev, tau_prev = trajectory_starts(traj)
    xi, tau, x_plus = traj.controls, traj.taus, traj.x_plus
    step, fl, im = step_jacobians(system, k, x_prev, tau_prev, xi, tau, traj.x_minus)
    C = np.empty((N, n + 1))
    C[:, :n], C[:, n] = task.stage_cost_gradient(k, x_plus, tau)
    return Linearization(traj, C, step[:, :, :n + 1], step[:, :, n + 1:], fl, im)


def step_jacobians(system, k, x_prev, tau_prev, xi, tau, x_minus):
    """The Jacobians of rows of impact steps ``(x_{k-1}^+, tau_{k-1}, xi_k) -> (x_k^+, tau_k)``
    from the system's batched slot derivatives (one call each, any rows).

    Args:
        system: a :class:`~parkour_gym.system.HybridImpactSystem`.
        k, x_prev, tau_prev, xi, tau, x_minus: per row, the impact index ``(B,)``, the flight's
            start state ``(B, n)`` and time ``(B,)``, the impact inputs ``(B, m)``, the impact
            time ``(B,)`` and the pre-impact state ``(B, n)``.

    Returns:
        ``(step, fl, im)``: ``step`` shape ``(B, n+1, n+1+m)``, ``[Gamma_k, Upsilon_k^k]`` per
        row, and the flight's and impact map's slot derivatives it was made from.
    """
    n = system.state_dim
    fl = system.flight_derivatives_batch(k, x_prev, tau_prev, xi, tau, x_minus)
    im = system.impact_map_derivatives_batch(k, x_minus, xi)
    flight = flight_jacobian(fl)
    step = np.empty_like(flight)
    step[:, :n] = im.d_state @ flight[:, :n]
    step[:, :n, n + 1:] += im.d_control
    step[:, n] = flight[:, n]
    return step, fl, im


def _stage_arrays(task: Task) -> tuple:
    """``(weights, targets, time_weights, time_targets)`` of the task's stage costs."""
    return task.weights, task.targets, task.time_weights, task.time_targets


def compiled_gradient(task: Task, controls: np.ndarray) -> np.ndarray | None:
    """``D J`` (shape ``(N, m)``) by the system's compiled rollout, linearization and adjoint
    sweep in one call; ``None`` where the system has none or an impact fails (the caller's
    :func:`linearize` then raises the model's error)."""
    out = task.system.compiled_planner("gradient", task.x0, task.tau0, controls,
                                       *_stage_arrays(task))
    return out[2] if out is not None and out[0] == 0 else None


def prepared_gradient(task: Task):
    """:func:`compiled_gradient` of one task with its fixed arguments made once: a function of
    the controls ``(N, m)`` returning ``D J`` ``(N, m)`` or ``None`` (an impact fails), the same
    numbers; ``None`` where the system has no compiled ``gradient`` kernel and layout
    (:meth:`~parkour_gym.system.HybridImpactSystem.compiled_planner_layout`).

    The kernel is the one :meth:`~parkour_gym.system.HybridImpactSystem.compiled_planner`
    calls, on the layout's inputs (the schedule, the controls' columns filled per call), the
    task's stage arrays and the layout's parameters: what that call builds each time (the
    impact inputs, the arrays' checks), about half of a 6-impact gradient's time, is built here
    once (:meth:`planners.objective.Objective.gradient` calls it)."""
    system = task.system
    layout = system.compiled_planner_layout(task.n_impacts)
    kernel = system.compiled_kernel("gradient")
    if layout is None or kernel is None:
        return None
    _, inputs, columns, params = layout
    U = inputs.copy()  # the layout's is shared and read-only; this one is the call's
    first = int(columns[0]) if len(columns) else 0
    if np.array_equal(columns, np.arange(first, first + len(columns))):
        columns = slice(first, first + len(columns))  # a slice writes 3x faster than an index
    # Writable C-contiguous float64 copies: the array type the kernels are compiled for.
    x0, tau0 = np.array(task.x0, dtype=float, order="C"), float(task.tau0)
    stage = tuple(np.array(a, dtype=float, order="C") for a in _stage_arrays(task))

    def gradient(controls: np.ndarray) -> np.ndarray | None:
        U[:, columns] = controls
        out = kernel(x0, tau0, U, *stage, params)
        return out[2] if out[0] == 0 else None

    return gradient


def paper_gradient(lin: Linearization) -> tuple[np.ndarray, np.ndarray]:
    """The gradient by eqs. (11)-(12) as written, and the full Jacobian.

    Returns:
        ``(gradient, jacobian)``: ``gradient[i-1] = D_{xi_i} J``, shape ``(N, m)``;
        ``jacobian[k-1, :, i-1, :] = Upsilon_k^i``, shape ``(N, n+1, N, m)``: rows ``:n`` are
        ``d x_k^+ / d xi_i``, row ``n`` is ``d tau_k / d xi_i``.
    """
    N, n1, m = lin.Upsilon.shape
    jac = np.zeros((N, n1, N, m))
    grad = np.zeros((N, m))
    for i in range(N):
        U = lin.Upsilon[i]  # Upsilon_i^i (eq. 11b)
        for k in range(i, N):
            if k > i:
                U = lin.Gamma[k] @ U  # eq. (11a), one factor at a time
            jac[k, :, i, :] = U
            grad[i] += lin.C[k] @ U  # eq. (12)
    return grad, jac


def adjoints(lin: Linearization) -> np.ndarray:
    """The costates ``lambda_k = d J / d [x_k^+; tau_k]`` of the backward sweep, shape ``(N, n+1)``.

    ``lambda_N = C_N`` and ``lambda_{k-1} = C_{k-1} + lambda_k Gamma_k``: the sum of every
    ``C_j Gamma_j ... Gamma_{k+1}`` of eq. (11a) with ``j >= k``.
    """
    return costates(lin.C, lin.Gamma)


def costates(C: np.ndarray, Gamma: np.ndarray) -> np.ndarray:
    """:func:`adjoints` of any chain: stage gradients ``C`` (shape ``(N, n1)``) and step
    Jacobians ``Gamma`` (``(N, n1, n1)``); one compiled sweep
    (:func:`planners.riccati_kernels.costates`)."""
    from planners.riccati_kernels import costates as sweep

    C = np.ascontiguousarray(C, dtype=float)
    lam = np.empty_like(C)
    sweep(C, np.ascontiguousarray(Gamma, dtype=float), lam)
    return lam


def adjoint_gradient(lin: Linearization) -> np.ndarray:
    """The same gradient as :func:`paper_gradient` by one backward sweep, O(N); shape ``(N, m)``.

    ``D_{xi_k} J = lambda_k Upsilon_k^k`` with the costates of :func:`adjoints`.
    """
    return chain_gradient(lin.C, lin.Gamma, lin.Upsilon)


def chain_gradient(C: np.ndarray, Gamma: np.ndarray, Upsilon: np.ndarray) -> np.ndarray:
    """:func:`adjoint_gradient` of any chain (stage gradients ``C (N, n1)``, step Jacobians
    ``Gamma (N, n1, n1)`` and ``Upsilon (N, n1, m)``): ``lambda_k Upsilon_k``, shape ``(N, m)``."""
    return (costates(C, Gamma)[:, None, :] @ Upsilon)[:, 0]


def state_jacobian(lin: Linearization) -> np.ndarray:
    """``d [x_k^+; tau_k] / d xi`` as a matrix of shape ``(N (n+1), N m)`` (Gauss-Newton).

    The same ``Upsilon_k^i`` as :func:`paper_gradient`'s Jacobian, by eq. (11) as a forward
    sweep: row block ``k`` is ``Gamma_k`` times row block ``k-1``, plus ``Upsilon_k^k`` in the
    columns of ``xi_k``; ``N`` matrix products instead of ``N^2 / 2``.
    """
    N, n1, m = lin.Upsilon.shape
    jac = np.zeros((N, n1, N * m))
    for k in range(N):
        if k > 0:
            jac[k, :, : k * m] = lin.Gamma[k] @ jac[k - 1, :, : k * m]
        jac[k, :, k * m:(k + 1) * m] = lin.Upsilon[k]
    return jac.reshape(N * n1, N * m)
