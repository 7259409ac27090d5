"""Derivative checks for a system and task (as trep's ``check_dcost`` / ``check_ddcost``).

A user adding a :class:`~parkour_gym.system.HybridImpactSystem` calls these at a few feasible
controls: :func:`check_gradient` compares the exact gradient (adjoint and the paper's eqs.
11-12) with central finite differences of ``J``; :func:`check_hessian` compares the exact
second derivative with central finite differences of the exact gradient. Both return the
largest *absolute* error over the entries (not a relative one: near an optimum the gradient
itself is near 0); a correct implementation gives errors of order ``eps^2`` times the third
derivative (about ``1e-8`` for the ParkourBot at the default ``eps``).

:func:`check_parameter_jacobian` compares the system's parameter derivatives of each impact
(:meth:`~parkour_gym.system.HybridImpactSystem.parameter_jacobian`) along a rollout with
Richardson-extrapolated central differences of ``step`` with one parameter moved, and returns
the largest *relative* error (the error over an impact's whole Jacobian divided by its largest
entry): about ``1e-12`` for closed-form and guard-only flights, ``1e-8`` for integrated ones
(the integrator's tolerance divided by the step). ``parkour-plan --check`` prints all three.
"""

from __future__ import annotations

import numpy as np

from parkour_gym.rollout import as_controls
from parkour_gym.tasks import Task
from planners.derivatives import adjoint_gradient, linearize, paper_gradient
from planners.hessian import hessian

#: Default finite-difference step (radians for leg angles).
DEFAULT_EPS = 1e-6
#: Default finite-difference step of a parameter, relative to its size (at least 1).
PARAMETER_STEP = 1e-3


def _controls(task: Task, controls) -> np.ndarray:
    guess = task.initial_guess if controls is None else controls
    return as_controls(guess, task.n_impacts, task.system.control_dim).ravel()


def _exact_gradient(task: Task, z: np.ndarray) -> np.ndarray:
    return adjoint_gradient(linearize(task, z.reshape(task.initial_guess.shape))).ravel()


def finite_difference_gradient(task: Task, controls=None, eps: float = DEFAULT_EPS) -> np.ndarray:
    """Central differences ``(J(z + eps e_i) - J(z - eps e_i)) / (2 eps)``, shape ``(N m,)``.

    Raises:
        ImpactError: when a perturbed control is infeasible (take a smaller ``eps``).
    """
    z = _controls(task, controls)
    shape = task.initial_guess.shape
    out = np.empty(len(z))
    for i in range(len(z)):
        e = np.zeros(len(z))
        e[i] = eps
        out[i] = (task.cost((z + e).reshape(shape)) - task.cost((z - e).reshape(shape))) / (2 * eps)
    return out


def check_gradient(task: Task, controls=None, eps: float = DEFAULT_EPS) -> float:
    """Largest ``|exact - finite difference|`` over the gradient's entries, for both the adjoint
    and the paper-form gradient.

    Args:
        task: the task.
        controls: where to check, shape ``(N, m)`` or ``(N,)``; default the task's guess.
        eps: finite-difference step.
    """
    z = _controls(task, controls)
    lin = linearize(task, z.reshape(task.initial_guess.shape))
    fd = finite_difference_gradient(task, z, eps)
    return float(max(np.abs(adjoint_gradient(lin).ravel() - fd).max(),
                     np.abs(paper_gradient(lin)[0].ravel() - fd).max()))


def check_hessian(task: Task, controls=None, eps: float = DEFAULT_EPS) -> float:
    """Largest ``|exact - finite difference|`` over the Hessian's entries, the finite
    differences taken of the exact gradient.

    Raises:
        NotImplementedError: when the system has no second slot derivatives.
    """
    z = _controls(task, controls)
    exact = hessian(task, linearize(task, z.reshape(task.initial_guess.shape)))
    fd = np.empty_like(exact)
    for i in range(len(z)):
        e = np.zeros(len(z))
        e[i] = eps
        fd[:, i] = (_exact_gradient(task, z + e) - _exact_gradient(task, z - e)) / (2 * eps)
    return float(np.abs(exact - fd).max())


def finite_difference_parameter_jacobian(system, x, inputs, names,
                                         h: float = PARAMETER_STEP) -> np.ndarray:
    """``d (duration, x^+) / d p`` of one impact (:meth:`step` from ``x`` with the full
    ``inputs``) by central differences with one Richardson step, ``(4 D(s/2) - D(s)) / 3``,
    ``s = h max(1, |p|)``, each parameter moved through ``system.with_params``; shape
    ``(1 + n, p)``. Raises :class:`~parkour_gym.errors.ImpactError` where a neighbour cannot fly."""
    values = system.world_values()
    x, inputs = [float(v) for v in x], [float(v) for v in inputs]

    def outputs(name, value):
        duration, _, x_plus = system.with_params(**{name: value}).step(1, x, inputs)
        return np.array([duration, *x_plus])

    columns = []
    for name in names:
        p0 = float(values[name])
        s = h * max(1.0, abs(p0))

        def central(step, name=name, p0=p0):
            return (outputs(name, p0 + step) - outputs(name, p0 - step)) / (2 * step)

        columns.append((4 * central(s / 2) - central(s)) / 3)
    return np.array(columns).T


def check_parameter_jacobian(task: Task, controls=None, names=None,
                             h: float = PARAMETER_STEP) -> float:
    """Largest relative error of ``task.system.parameter_jacobian`` against
    :func:`finite_difference_parameter_jacobian` over the impacts of the rollout of ``controls``
    (default the task's guess): per impact ``max |exact - fd| / max |exact|`` over the
    ``(1 + n, p)`` Jacobian of the duration and the post-impact state.

    Args:
        task: the task whose system and rollout give the points.
        controls: shape ``(N, m)`` or ``(N,)``.
        names: the parameters (default every real-valued parameter the equations use,
            ``system.parameter_names``).
        h: the relative finite-difference step.

    Raises:
        NotImplementedError: when the system has no parameter derivatives.
    """
    system = task.system
    names = tuple(getattr(system, "parameter_names", ()) if names is None else names)
    z = _controls(task, controls).reshape(task.initial_guess.shape)
    trajectory = task.rollout(z)
    worst = 0.0
    x = np.asarray(trajectory.x0, dtype=float)
    for k in range(1, task.n_impacts + 1):
        inputs = system.impact_inputs(k, z[k - 1])
        d_duration, d_x_plus = system.parameter_jacobian(x, inputs, names)
        exact = np.vstack([d_duration[None, :], d_x_plus])
        fd = finite_difference_parameter_jacobian(system, x, inputs, names, h)
        error, scale = float(np.abs(exact - fd).max()), float(np.abs(exact).max())
        worst = max(worst, error / scale if scale > 0 else error)
        x = trajectory.x_plus[k - 1]
    return worst
