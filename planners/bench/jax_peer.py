"""A peer of the compiled gradient: the ParkourBot's cost written by hand in ``jax.numpy``.

What a JAX user writes for the paper's ParkourBot (:mod:`parkour_gym.systems.parkourbot`)
without the project's generated kernels: the closed-form flight and impact map of its
equations, one impact per step of a ``lax.scan`` (the dynamics only), the task's stage costs
summed over its stacked states at once, and ``jax.jit(jax.grad(cost))``; timed as JAX users
time it, the controls already on the device and the result waited for
(``block_until_ready``), no host copies. From the take-off state
``x = [q1, q2, q1dot, q2dot]`` (length, length per time) with the leg angle ``theta``
(radians) and the energy ``E``::

    wall = sign(q1dot)                      (evaluated, not differentiated: jnp.sign's
                                             derivative is 0, as in the project's kernels)
    T    = (wall d - q1 - l cos theta) / q1dot
    x^-  = [q1 + q1dot T, q2 + q2dot T - g T^2 / 2, q1dot, q2dot - g T]
    n    = sin theta q1dot^- + cos theta q2dot^-,   r = -cos theta q1dot^- + sin theta q2dot^-
    x^+  = [q1^-, q2^-, sin theta n - cos theta sqrt(r^2 + 2 E / m),
                        cos theta n + sin theta sqrt(r^2 + 2 E / m)]
    tau_k = tau_{k-1} + T,   J = sum_k 1/2 e_k^T Q_k e_k + 1/2 w_k (tau_k - tau_{k,d})^2

with ``e_k = x_k^+ - x_{k,d}``. The feasibility conditions are not checked (a JAX user's
rollout has none); at a feasible point the cost and gradient are the project's
(``tests/test_bench_plan.py`` holds them to ``1e-10``). float64 (``jax_enable_x64``).

Needs jax (``pip install -e .[bench]``), imported on first use: this module imports without.
"""

from __future__ import annotations

import numpy as np

from parkour_gym.tasks import Task


def parkourbot_cost(task: Task):
    """``z -> J(z)`` written in ``jax.numpy`` for a task on the closed-form ParkourBot.

    Args:
        task: a task whose system is the ParkourBot without drag (``bounce``, ``climb``,
            ``bounce-terminal``), the leg angle a control and the energy a control or a
            schedule.

    Returns:
        A function of a float64 array of shape ``(N m,)`` (the flat controls, the task's
        order) returning the scalar cost.

    Raises:
        ImportError: without jax.
        NotImplementedError: for another system (this rollout is the ParkourBot's only).
    """
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)
    system = task.system
    name = getattr(getattr(system, "spec", None), "name", type(system).__name__)
    if name != "parkourbot":
        raise NotImplementedError(f"the hand-written JAX rollout is the ParkourBot's; {name!r} "
                                  "has none")
    p = system.params
    mass, g, leg, d = float(p.m), float(p.g), float(p.l), float(p.d)
    N, m = task.initial_guess.shape
    theta_col = system.controls.index("theta")
    energy_col = system.controls.index("E") if "E" in system.controls else None
    schedule = system.impact_inputs_batch(np.arange(1, N + 1), np.zeros((N, m)))
    scheduled_energy = jnp.asarray(schedule[:, system.input_names.index("E")])
    W, targets, time_weights, time_targets = (jnp.asarray(a) for a in (
        task.weights, task.targets, task.time_weights, task.time_targets))
    start = (jnp.asarray(task.x0, dtype=jnp.float64), jnp.asarray(task.tau0, dtype=jnp.float64))

    def impact(carry, row):
        (x, tau), (theta, energy) = carry, row
        q1, q2, v1, v2 = x[0], x[1], x[2], x[3]
        s, c = jnp.sin(theta), jnp.cos(theta)
        T = (jnp.sign(v1) * d - q1 - leg * c) / v1
        v2_minus = v2 - g * T
        normal, radial = s * v1 + c * v2_minus, -c * v1 + s * v2_minus
        rebound = jnp.sqrt(radial**2 + 2.0 * energy / mass)
        x_plus = jnp.stack([q1 + v1 * T, q2 + v2 * T - 0.5 * g * T**2,
                            s * normal - c * rebound, c * normal + s * rebound])
        return (x_plus, tau + T), (x_plus, tau + T)

    def cost(z):
        controls = z.reshape(N, m)
        energy = scheduled_energy if energy_col is None else controls[:, energy_col]
        _, (X, taus) = jax.lax.scan(impact, start, (controls[:, theta_col], energy))
        e = X - targets
        return (0.5 * jnp.einsum("ki,kij,kj->", e, W, e)
                + 0.5 * jnp.sum(time_weights * (taus - time_targets) ** 2))

    return cost


def hand_written_gradient(task: Task):
    """``jax.jit(jax.grad(parkourbot_cost(task)))``: a function of a device array ``(N m,)``
    returning ``D J`` as a device array ``(N m,)`` (call ``.block_until_ready()`` to wait).

    Raises:
        ImportError: without jax.
        NotImplementedError: for a system other than the closed-form ParkourBot.
    """
    import jax

    return jax.jit(jax.grad(parkourbot_cost(task)))
