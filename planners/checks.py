"""Derivative checks for a system and task (as trep's ``check_dcost`` / ``check_ddcost``).

A user adding a :class:`~parkour_gym.system.HybridImpactSystem` calls these at a few feasible
controls: :func:`check_gradient` compares the exact gradient (adjoint and the paper's eqs.
11-12) with central finite differences of ``J``; :func:`check_hessian` compares the exact
second derivative with central finite differences of the exact gradient. Both return the
largest *absolute* error over the entries (not a relative one: near an optimum the gradient
itself is near 0); a correct implementation gives errors of order ``eps^2`` times the third
derivative (about ``1e-8`` for the ParkourBot at the default ``eps``).
"""

from __future__ import annotations

import numpy as np

from parkour_gym.rollout import as_controls
from parkour_gym.tasks import Task
from planners.derivatives import adjoint_gradient, linearize, paper_gradient
from planners.hessian import hessian

#: Default finite-difference step (radians for leg angles).
DEFAULT_EPS = 1e-6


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
