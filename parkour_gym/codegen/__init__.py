"""From a system's equations (sympy) to plain Python kernels, generated once and cached.

:mod:`parkour_gym.definition` states a system as expressions; this package turns them into
kernels, in layers that import only downward:

* :mod:`~parkour_gym.codegen.derivation`: the definition's checks and the derivation (sympy):
  the slot derivatives, the implicit function theorem for an impact time given only by its
  guard, the guard along the flight as a polynomial in ``t`` where it is one;
* :mod:`~parkour_gym.codegen.printers`: one ``sympy.cse`` per stage, printed as scalar
  :mod:`math` code, numpy columns, torch or JAX;
* one backend a module: :mod:`~parkour_gym.codegen.numpy_kernels` (scalar and batched, the
  fallback), :mod:`~parkour_gym.codegen.numba_kernels` (compiled with ``@njit``, the whole step,
  the planner's linearization and adjoint, the fused vector step),
  :mod:`~parkour_gym.codegen.autograd` (torch and JAX steps without checks),
  :mod:`~parkour_gym.codegen.jax_kernels` (the checked JAX step of the JAX environments), and
  :mod:`~parkour_gym.codegen.integrated` (a flight given by its vector field);
* :mod:`~parkour_gym.codegen.roots`: the exact first crossing of a polynomial guard;
  :mod:`~parkour_gym.codegen.smooth_roots`: the certified first crossing of any other smooth
  guard, on the interval enclosures of its rate printed by
  :mod:`~parkour_gym.codegen.intervals`;
  :mod:`~parkour_gym.codegen.integrator`: the compiled DOP853 with event location of an
  integrated flight (both copied into the generated modules);
* :mod:`~parkour_gym.codegen.sources`: one derivation to the sources of every backend's module;
* :mod:`~parkour_gym.codegen.cache`: the cache folder, the key and the loading
  (:mod:`~parkour_gym.codegen.numba_blas`: numba's SciPy BLAS check deferred off the env's path).

Kernel signatures (``n`` states, ``M`` impact inputs of which ``m`` are controls, ``p`` the
parameters in the order of the specification; batched arguments are ``(B, n)`` / ``(B, M)``
arrays, scalars are Python floats):

* ``flight(x_1..x_n, u_1..u_M, p_1..) -> (code, T, (x_minus...))``; ``code`` 0 or the 1-based
  index of the first failed condition in ``FAILURE_REASONS`` (for a guard-only flight ``T`` is
  the guard's first crossing from below within ``max_flight_time``, else ``no_impact``);
* ``impact(x_1..x_n, u_1..u_M, p_1..) -> (code, (x_plus...))``;
* ``start_state(x_1..x_n, p_1..) -> (code, 0.0, None)``: the flight conditions in the state
  and the parameters alone (a start that fails one fails whatever the inputs);
* ``step_batch(X, U, P) -> (T, X_minus, X_plus, code)``;
* ``flight_jacobian(X, U, T, P) -> (dT/dx (B, n), dT/dxi (B, m), Phi (B, n, n), f(x) (B, n),
  f(x_minus) (B, n))``;
* ``impact_jacobian(X_minus, U, P) -> (D1 Delta (B, n, n), D2 Delta (B, n, m))``;
* ``flight_hessian(X, U, T, P) -> (B, n+1, n+1+m, n+1+m)`` over ``(x, tau, xi)`` (an
  integrated flight's in a module of its own, made on first use:
  :mod:`~parkour_gym.codegen.flow_hessian`);
* ``impact_hessian(X_minus, U, P) -> (B, n, n+m, n+m)`` over ``(x_minus, xi)``;
* ``parameter_jacobian(X, U, T, P) -> (dT/dp (B, p), dx_plus/dp (B, n, p))``: one flight of
  duration ``T`` from ``X`` and its impact, differentiated with respect to every parameter
  (:meth:`~parkour_gym.codegen.derivation.Derivation.parameter_derivatives`); an integrated
  flight has instead the scalar ``flow_parameter_jacobian(x..., p...)`` (``Df/Dp``, row-major
  ``n * p``) and ``guard_parameter_gradient(x..., u..., p...)`` and the batched
  ``impact_parameter_jacobian(X_minus, U, P) -> (B, n, p)`` for the variational equation;
* ``flight_at(X, t, P) -> (B, n)``: the state ``t`` after take-off (plots);
* guard-only systems also ``guard(X, U, t, P)`` and ``guard_rate(X, U, t, P)`` along the flight;
* closed-form systems also ``step_torch(x..., u..., p...) -> (T, [x_plus...])`` on torch
  tensors and ``step_jax`` on JAX arrays, without the checks (the autograd peers of
  ``parkour-bench-plan``);
* every system also ``step_checked_jax(x..., u..., p...) -> (code, T, x_minus (n,), x_plus
  (n,))`` on JAX scalars, with the failure codes (closed-form, guard-only and integrated
  flights; :mod:`~parkour_gym.codegen.jax_kernels`).
"""

from __future__ import annotations

from parkour_gym.codegen.cache import (
    COMPILE_FAILURES,
    FORMAT_VERSION,
    NO_NUMBA_VARIABLE,
    cache_folder,
    cache_key,
    load_compiled,
    load_generated,
    load_kernels,
)
from parkour_gym.codegen.flow_hessian import load_flow_hessian
from parkour_gym.codegen.sources import generate_source, generate_sources

__all__ = ["COMPILE_FAILURES", "FORMAT_VERSION", "NO_NUMBA_VARIABLE", "cache_folder", "cache_key",
           "generate_source", "generate_sources", "load_compiled", "load_flow_hessian",
           "load_generated", "load_kernels"]
