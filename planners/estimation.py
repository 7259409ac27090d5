"""The model's parameters fitted to the impacts an episode has shown: regularized Gauss-Newton.

Each observed impact ``j`` is a take-off state ``x_{j-1}^+``, the full inputs ``u_j`` applied
and the post-impact state ``x_j^+`` seen after it. With the parameters ``p`` (``P`` names of
the system's world parameters), the model predicts ``x_j^+(p)`` by one :meth:`step` of
``system.with_params(**p)`` from the observed take-off; the fit minimizes ::

    F(p) = sum_j r_j^T C_j^{-1} r_j + sum_i ((p_i - p0_i) / s_i)^2,    r_j = x_j^+ - x_j^+(p)

a weighted least squares with a Gaussian prior at the nominal model ``p0`` whose standard
deviation is ``s_i = spread_i |p0_i|`` (the declared relative spread; an absolute one where
``p0_i = 0``, such as a drag-free model's ``drag``). ``C_j`` is the covariance of what the
model cannot predict: the observation's float32 rounding (relative :data:`OBSERVATION_ERROR`
of the state's largest component, on the seen state and, through the flight, on the take-off
state) and, for a system with a noise input, the impact noise ``N(0, noise_std^2)`` on that
input. The Jacobians ``d x_j^+ / d p`` are the system's exact
:meth:`~parkour_gym.system.HybridImpactSystem.parameter_jacobian`; those of the take-off state
and the noise input (for ``C_j``) its slot derivatives (:func:`planners.derivatives.step_jacobians`
on the twin whose controls include the noise input, :func:`planners.robust.noisy_twin`), taken
once per fit at its start.

Each Gauss-Newton step solves ``(J^T W J + S^{-2}) dp = J^T W r - S^{-2} (p - p0)`` and is
halved (at most :data:`MAX_HALVINGS` times) until the trial lies in every parameter's domain
(:func:`parkour_gym.world.in_domain`: a mass stays positive), every impact flies, and ``F``
decreases. A noise-free world whose parameters differ from the model's is then recovered to
rounding after as few impacts as identify it (the prior's pull is the ratio of its precision
to the data's, ``1e-10`` for a mass on the climb).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from parkour_gym.errors import ImpactError
from parkour_gym.world import in_domain
from planners.derivatives import step_jacobians
from planners.robust import noisy_twin

#: The relative error of a float32 observation (``2**-24`` rounding, and its amplification
#: through the flight from a rounded take-off), per component, relative to the state's largest.
OBSERVATION_ERROR = 1e-7
#: Gauss-Newton iterations of one fit (warm-started from the previous impact's estimate, a
#: noise-free fit converges in one or two).
DEFAULT_ITERATIONS = 4
#: Step halvings tried before an iteration gives up.
MAX_HALVINGS = 8
#: A fit stops when a step moves no parameter by more than this fraction of its prior std.
STEP_TOLERANCE = 1e-6

_ERRORS = (ImpactError, ValueError, ArithmeticError, np.linalg.LinAlgError)


@dataclass(frozen=True)
class ObservedImpact:
    """One impact seen in an episode.

    Attributes:
        k: the impact (1-based).
        x: the take-off state ``x_{k-1}^+`` as observed, shape ``(n,)``.
        inputs: the full inputs ``u_k`` applied (``system.input_names`` order; the noise
            input at its scheduled value), shape ``(M,)``.
        x_plus: the post-impact state ``x_k^+`` as observed, shape ``(n,)``.
    """

    k: int
    x: np.ndarray
    inputs: np.ndarray
    x_plus: np.ndarray


def prior_scales(prior: dict[str, float], spread: dict[str, float]) -> np.ndarray:
    """The prior's standard deviations ``s_i`` (module docstring), shape ``(P,)``, in
    ``prior``'s order: ``spread_i |p0_i|``, or ``spread_i`` where ``p0_i = 0``."""
    return np.array([spread[name] * (abs(value) if value != 0 else 1.0)
                     for name, value in prior.items()])


def fit_parameters(system, impacts: list[ObservedImpact], prior: dict[str, float],
                   spread: dict[str, float], start: dict[str, float] | None = None,
                   noise_std: float = 0.0, iterations: int = DEFAULT_ITERATIONS) -> dict[str, float]:
    """The regularized Gauss-Newton fit of the parameters to ``impacts`` (module docstring).

    Args:
        system: the model (a system with ``with_params`` and ``parameter_jacobian``).
        impacts: the impacts seen so far (any number; none gives ``start``).
        prior: the nominal value ``p0_i`` of each fitted parameter (name -> value).
        spread: the relative prior std of each (name -> std > 0; absolute where ``p0_i = 0``).
        start: where the iterations start (default ``prior``): the previous estimate.
        noise_std: the std of the system's noise input per impact (0: none).
        iterations: the most Gauss-Newton steps.

    Returns:
        name -> value, in ``prior``'s order, each within its parameter's domain. Where no step
        can lower ``F`` (an impact the estimate cannot fly), the last estimate that could.
    """
    names = list(prior)
    p0 = np.array([prior[name] for name in names], dtype=float)
    scale = prior_scales(prior, spread)
    p = np.array([(start or prior)[name] for name in names], dtype=float)
    if not impacts or not names:
        return dict(zip(names, p.tolist(), strict=True))
    domains = system.world_parameters

    def model_at(values: np.ndarray):
        return system.with_params(**dict(zip(names, values.tolist(), strict=True)))

    def residuals(model, jacobian: bool):
        """The whitened residuals ``(J n,)`` (and their Jacobian ``(J n, P)``) of ``model``."""
        r, d = [], []
        for impact, root in zip(impacts, roots, strict=True):
            x_plus = model.step(impact.k, impact.x.tolist(), impact.inputs.tolist())[2]
            r.append(root @ (impact.x_plus - np.asarray(x_plus)))
            if jacobian:
                d.append(root @ model.parameter_jacobian(impact.x, impact.inputs, names)[1])
        return np.concatenate(r), (np.concatenate(d) if jacobian else None)

    def objective(values: np.ndarray, r: np.ndarray) -> float:
        return float(r @ r + np.sum(((values - p0) / scale) ** 2))

    model = model_at(p)
    roots = _whitening(model, impacts, noise_std)
    try:
        r, d = residuals(model, True)
    except _ERRORS:
        return dict(zip(names, p.tolist(), strict=True))
    f = objective(p, r)
    precision = np.diag(scale ** -2.0)
    for _ in range(iterations):
        step = np.linalg.solve(d.T @ d + precision, d.T @ r - (p - p0) / scale ** 2)
        if np.max(np.abs(step) / scale) < STEP_TOLERANCE:
            break
        for _ in range(MAX_HALVINGS):
            trial = p + step
            if all(in_domain(domains[name], value) for name, value in zip(names, trial, strict=True)):
                model = model_at(trial)
                try:
                    r_trial = residuals(model, False)[0]
                except _ERRORS:
                    r_trial = None
                if r_trial is not None and objective(trial, r_trial) < f:
                    break
            step = step / 2.0
        else:
            break  # no decrease along the step: the estimate stays
        p = trial
        try:
            r, d = residuals(model, True)
        except _ERRORS:
            break
        f = objective(p, r)
    return dict(zip(names, p.tolist(), strict=True))


def _whitening(model, impacts: list[ObservedImpact], noise_std: float) -> list[np.ndarray]:
    """Per impact ``L_j^{-1}`` with ``C_j = L_j L_j^T`` (module docstring), at ``model``: the
    take-off state's and the noise input's derivatives from the slot derivatives of all the
    impacts in one batched call; without a noise input (or one the system cannot make a
    control of), the observation error alone, propagated through the flight's state Jacobian
    where the system gives it."""
    n = len(impacts[0].x)
    sizes = [OBSERVATION_ERROR * max(np.max(np.abs(i.x_plus)), np.max(np.abs(i.x)), 1e-300)
             for i in impacts]
    try:
        noisy = noise_std > 0 and model.noise_input is not None  # (the twin costs a setup)
        twin, _, column = noisy_twin(model) if noisy else (model, None, None)
        k = np.array([i.k for i in impacts])
        x = np.array([i.x for i in impacts])
        inputs = np.array([i.inputs for i in impacts])
        xi = inputs[:, [twin.input_names.index(c) for c in twin.controls]]
        flights = [model.step(i.k, i.x.tolist(), i.inputs.tolist()) for i in impacts]
        durations = np.array([f[0] for f in flights])
        x_minus = np.array([f[1] for f in flights])
        step = step_jacobians(twin, k, x, np.zeros(len(k)), xi, durations, x_minus)[0]
    except (*_ERRORS, NotImplementedError):
        return [np.eye(n) / size for size in sizes]
    roots = []
    for j, size in enumerate(sizes):
        G = step[j, :n, :n]
        C = size ** 2 * (np.eye(n) + G @ G.T)
        if column is not None:
            g = step[j, :n, n + 1 + column]
            C = C + noise_std ** 2 * np.outer(g, g)
        roots.append(np.linalg.inv(np.linalg.cholesky(C)))
    return roots
