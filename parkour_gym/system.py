"""The interface a hybrid dynamical system with impacts offers the planner (paper, Section V).

A system of the class in the paper's eq. (3) alternates flights and impacts. Given the
post-impact state ``x_{k-1}^+`` at time ``tau_{k-1}`` and the impact control ``xi_k``, it flies
to the pre-impact state ``x_k^-`` at the impact time ``tau_k`` (eqs. 6 and 8), and the impact map
gives ``x_k^+ = Delta_k(x_k^-, xi_k)`` (eq. 7). The planner needs these and their slot
derivatives; nothing else about the system. The ParkourBot (:mod:`parkour_gym.systems.parkourbot`)
is one implementation; another system is added by subclassing :class:`HybridImpactSystem`, without
touching the planner (:mod:`planners.checks` checks its derivatives). Optional: batched slot
derivatives (vectorized linearization), second slot derivatives (Newton's method and the exact
Hessian, :mod:`planners.hessian`), per-impact control bounds and one impact's derivatives with
respect to the system's parameters (:meth:`HybridImpactSystem.parameter_jacobian`).

Beyond the planner, the environments, the rollout, the evaluation's re-simulation and the
figures use only this interface too: the impact's full inputs ``u_k`` (the controls ``xi_k``
and the scheduled inputs, :meth:`HybridImpactSystem.impact_inputs`), one impact on Python
floats (:meth:`~HybridImpactSystem.step`), a batch of impacts that never raises
(:meth:`~HybridImpactSystem.step_batch`, failure codes indexing
:attr:`~HybridImpactSystem.failure_reasons`), and the drawing of the system. The usual way to
write a system is a definition in :mod:`parkour_gym.symbolic`, which provides all of it.

Conventions: states have shape ``(n,)`` with ``n = state_dim``, controls shape ``(m,)`` with
``m = control_dim``, times are scalars. Impacts are numbered from 1, as in the paper; the
start state and time are impact 0. Derivatives are Jacobians: ``d_state[i, j] = d out_i / d
x_j``. Methods raise a subclass of :class:`~parkour_gym.errors.ImpactError` naming the impact
when the impact cannot happen; they never return NaN.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np


@dataclass(frozen=True)
class FlightDerivatives:
    """Slot derivatives of one flight from ``(x_{k-1}^+, tau_{k-1})`` to ``(x_k^-, tau_k)``.

    Attributes:
        d_tau_d_control: ``D1 tau_k``, shape ``(m,)``: derivative of the impact time with
            respect to the impact control ``xi_k``.
        d_tau_d_state: ``D2 tau_k``, shape ``(n,)``: with respect to ``x_{k-1}^+``.
        d_tau_d_time: ``D3 tau_k``: with respect to ``tau_{k-1}``.
        phi: ``Phi_{k-1}(tau_k^-, tau_{k-1}^+)``, shape ``(n, n)``: the state transition matrix
            of the flight, ``d x(tau_k) / d x(tau_{k-1})`` at fixed times (eq. 19).
        f_start: ``f_{k-1}(x_{k-1}^+, tau_{k-1})``, shape ``(n,)``: the flow at take-off.
        f_end: ``f_{k-1}(x_k^-, tau_k)``, shape ``(n,)``: the flow just before impact.
    """

    d_tau_d_control: np.ndarray
    d_tau_d_state: np.ndarray
    d_tau_d_time: float
    phi: np.ndarray
    f_start: np.ndarray
    f_end: np.ndarray


@dataclass(frozen=True)
class ImpactMapDerivatives:
    """Slot derivatives of the impact map ``x_k^+ = Delta_k(x_k^-, xi_k)``.

    Attributes:
        d_state: ``D1 Delta_k``, shape ``(n, n)``.
        d_control: ``D2 Delta_k``, shape ``(n, m)``.
    """

    d_state: np.ndarray
    d_control: np.ndarray


class HybridImpactSystem(ABC):
    """A hybrid dynamical system with impacts whose impact controls are to be optimized.

    Subclasses set :attr:`state_dim` and :attr:`control_dim` and implement the four abstract
    methods. :meth:`sample_flight` (for plots) and :attr:`control_bounds` have defaults.
    """

    #: ``n``, the dimension of the state.
    state_dim: int
    #: ``m``, the dimension of one impact control ``xi_k``.
    control_dim: int
    #: The names of the ``M`` per-impact inputs ``u_k`` (controls and scheduled values).
    input_names: tuple[str, ...]
    #: The names of the controls, a subset of :attr:`input_names`, in ``xi_k``'s order.
    controls: tuple[str, ...]
    #: The failure reasons, in check order: failure code ``c > 0`` is ``failure_reasons[c - 1]``.
    failure_reasons: tuple[str, ...]
    #: The input an environment's impact noise perturbs (``None``: none).
    noise_input: str | None = None

    @abstractmethod
    def flight(
        self, k: int, x_prev: np.ndarray, tau_prev: float, xi: np.ndarray
    ) -> tuple[float, np.ndarray]:
        """Fly from the post-impact state of impact ``k-1`` to the pre-impact state of ``k``.

        Args:
            k: index of the coming impact, from 1.
            x_prev: ``x_{k-1}^+``, shape ``(n,)``.
            tau_prev: ``tau_{k-1}``.
            xi: the impact control ``xi_k``, shape ``(m,)``; it may move the impact time.

        Returns:
            ``(tau_k, x_k^-)``, the impact time (eq. 8) and the pre-impact state (eq. 6).
        """

    @abstractmethod
    def impact_map(self, k: int, x_minus: np.ndarray, xi: np.ndarray) -> np.ndarray:
        """``Delta_k(x_k^-, xi_k)`` (eq. 7): the post-impact state, shape ``(n,)``."""

    @abstractmethod
    def flight_derivatives(
        self,
        k: int,
        x_prev: np.ndarray,
        tau_prev: float,
        xi: np.ndarray,
        tau: float,
        x_minus: np.ndarray,
    ) -> FlightDerivatives:
        """Slot derivatives of the flight ending at ``(tau, x_minus)`` (from :meth:`flight`)."""

    @abstractmethod
    def impact_map_derivatives(
        self, k: int, x_minus: np.ndarray, xi: np.ndarray
    ) -> ImpactMapDerivatives:
        """Slot derivatives ``D1 Delta_k`` and ``D2 Delta_k`` at ``(x_minus, xi)``."""

    @abstractmethod
    def impact_inputs(self, k: int, xi) -> list[float]:
        """The full inputs ``u_k`` of impact ``k`` (``M`` floats): ``xi_k`` and the schedule."""

    @abstractmethod
    def impact_inputs_batch(self, k: np.ndarray, xi: np.ndarray) -> np.ndarray:
        """:meth:`impact_inputs` of ``B`` impacts: ``k`` ``(B,)``, ``xi`` ``(B, m)`` -> ``(B, M)``."""

    @abstractmethod
    def step(self, k: int, x, u) -> tuple[float, tuple, tuple]:
        """One flight and impact from ``x`` (``n`` floats) with the full inputs ``u``.

        Returns ``(duration, x_minus, x_plus)`` (tuples of floats); raises the
        :class:`~parkour_gym.errors.ImpactError` of the first failed condition, naming ``k``.
        """

    @abstractmethod
    def step_batch(self, x: np.ndarray, u: np.ndarray):
        """:meth:`step` of ``B`` rows that never raises: ``(duration (B,), x_minus (B, n),
        x_plus (B, n), failure (B,))``, ``failure`` 0 or a code of :attr:`failure_reasons`;
        failed rows hold ``duration = 0`` and ``x_minus = x_plus =`` the (finite) input."""

    #: The environments' :class:`~parkour_gym.actions.EnvConvention` (actions, noise, info).
    convention = None

    @property
    def result_keys(self) -> tuple[str | None, ...]:
        """For each control, the key of its column in a plan's JSON (``None``: only in
        ``controls``)."""
        return (None,) * self.control_dim

    @abstractmethod
    def input_bounds(self, name: str) -> tuple[float, float]:
        """The range of input ``name`` as a control (``(-inf, inf)``: unbounded)."""

    @property
    def state_names(self) -> tuple[str, ...]:
        """The names of the state's components (default ``x1 .. xn``), for messages."""
        return tuple(f"x{i + 1}" for i in range(self.state_dim))

    def start_failure(self, x) -> str | None:
        """Why the state ``x`` (``n`` finite floats) fails the next impact whatever its inputs,
        as ``"reason: message"``, or ``None`` (the default: nothing is known ahead).

        The environments refuse such a state as a ``reset`` option ``x0``.
        """
        return None

    def guard_failure(self, x, u) -> str | None:
        """Why the guard's sign at the take-off state ``x`` with the impact inputs ``u`` says
        the definition writes it reversed (a guard is negative in flight and 0 at the impact),
        or ``None`` (the default: no guard, or its sign is right). :func:`parkour_gym.tasks.
        build_task` asks it of every task's start."""
        return None

    def compiled_kernel(self, name: str):
        """A compiled kernel of the system by name (optional; default ``None``): the vector
        environment's fused ``vector_step`` (:class:`~parkour_gym.envs.impact.ImpactVectorEnv`
        documents its arguments)."""
        return None

    def compiled_planner(self, job: str, x0, tau0: float, xi, weights, targets, time_weights,
                         time_targets):
        """The planner's compiled kernel ``job`` (optional; default ``None``: not provided).

        ``job`` is ``"linearize"`` (the rollout, the slot derivatives and the per-impact
        ``C_k, Gamma_k, Upsilon_k^k`` of :func:`planners.derivatives.linearize` in one call) or
        ``"gradient"`` (the same and the adjoint sweep: ``D J``), for the stage costs ``L_k =
        1/2 (x - r_k)^T W_k (x - r_k) + 1/2 w_k (tau - t_k)^2`` with ``weights`` ``(N, n, n)``,
        ``targets`` ``(N, n)``, ``time_weights`` and ``time_targets`` ``(N,)``, controls ``xi``
        ``(N, m)``. Returns ``(code, k, ...)``: ``code`` 0, or the failure code of impact ``k``
        (the caller then re-runs the rollout for the error's message).
        """
        return None

    def compiled_planner_layout(self, n_impacts: int):
        """What planner code compiled against this system's kernels needs (optional; default
        ``None``: no compiled kernels): ``(module, inputs, columns, params)``, the name of the
        generated module whose ``_linearize``, ``_assemble`` and ``_adjoint`` are the parts of
        :meth:`compiled_planner`, the impact inputs ``u_k`` of ``n_impacts`` impacts with zero
        controls (shape ``(N, M)``, float64), the column of ``u_k`` that each control fills
        (shape ``(m,)``, int64) and the parameters passed to every kernel (a tuple of floats).
        :mod:`planners.compiled_solver` compiles its Levenberg-Marquardt loop against it."""
        return None

    def compiled_rollout(self, x0, tau0: float, xi):
        """The whole rollout in one compiled call (optional; default ``None``: not provided):
        ``(code, k, taus (N,), x_minus (N, n), x_plus (N, n))``, ``code`` 0 or the failure code
        of impact ``k`` (:func:`parkour_gym.rollout.rollout` then steps it in Python for the
        error). The same scalar kernels as :meth:`step`, so the same numbers."""
        return None

    def parameter_jacobian(self, x, inputs, names) -> tuple[np.ndarray, np.ndarray]:
        """The derivatives of one impact with respect to the system's parameters (optional).

        The impact is :meth:`step`'s: the flight from the post-impact state ``x`` (``n``
        floats, the previous impact's ``x_{k-1}^+``) and the impact with the full inputs
        ``inputs`` (``M`` floats in :attr:`input_names` order). Each named parameter is moved
        with every other parameter, the state and the inputs held fixed (a parameter whose
        default is a function of others, such as the ParkourBot's ``d``, does not follow them).

        Args:
            x: the take-off state, shape ``(n,)``.
            inputs: the impact's full inputs ``u_k``, shape ``(M,)``.
            names: the parameters, ``p`` names of real-valued parameters that the equations use.

        Returns:
            ``(d_duration, d_x_plus)``: ``d duration / d p_j``, shape ``(p,)`` (time per unit of
            ``p_j``: the duration is :meth:`step`'s, ``tau_k - tau_{k-1}``, so it is also ``d
            tau_k / d p_j`` at a fixed ``tau_{k-1}``), and ``d x_k^+[i] / d p_j``, shape ``(n,
            p)``, columns in the order of ``names``.

        Raises:
            ValueError: one line, for a name that is not a real-valued parameter of the
                equations (naming the known ones).
            ImpactError: the impact cannot happen (as :meth:`step`).
            NotImplementedError: the default (the system does not provide it).
        """
        raise NotImplementedError(f"{type(self).__name__} does not provide parameter_jacobian")

    def sliced(self, start: int, stop: int) -> HybridImpactSystem:
        """The system for impacts ``start+1 .. stop`` of a plan (per-impact schedules sliced)."""
        return self

    # -- the world: the same system with other parameter values (parkour_gym.world) -----

    @property
    def world_parameters(self) -> dict:
        """The physical parameters a world may set: name -> its
        :class:`~parkour_gym.definition.Parameter` (whose ``check`` is the value's domain), in
        the definition's order (default: none; a hand-written system flies only its model)."""
        return {}

    def world_values(self) -> dict[str, float]:
        """The value in this system of each of :attr:`world_parameters` (default: none)."""
        return {}

    def with_params(self, **values) -> HybridImpactSystem:
        """The same system with the parameters ``values`` (names of :attr:`world_parameters`)
        set and every other kept: the world an environment flies against this system as its
        model. Cheap: no kernel is generated again (the parameters are the kernels'
        arguments). Default: only ``with_params()`` (itself).

        Raises:
            ValueError: one line naming the parameter that is unknown or out of its domain.
        """
        if values:
            raise ValueError(f"{type(self).__name__} takes no other parameter values (it declares "
                             f"no world_parameters), got {sorted(values)}")
        return self

    def draw(self, ax, x_minus=None, u=None) -> None:  # noqa: B027 (optional: nothing drawn)
        """Draw the scene on a matplotlib ``ax`` (no arguments) or the system at one impact."""

    # -- optional: batches and second derivatives ---------------------------------------
    #
    # The batched methods take the quantities of several impacts at once, stacked along a
    # leading axis of length ``B``: ``k`` shape ``(B,)`` (ints), states ``(B, n)``, times
    # ``(B,)``, controls ``(B, m)``. The defaults loop over the scalar methods; a system whose
    # derivatives vectorize overrides them (the planner linearizes a whole trajectory at once).

    def flight_derivatives_batch(self, k, x_prev, tau_prev, xi, tau, x_minus) -> FlightDerivatives:
        """:meth:`flight_derivatives` of ``B`` flights, each field with a leading axis ``B``.

        ``d_tau_d_time`` has shape ``(B,)``, ``phi`` ``(B, n, n)``, the others ``(B, n)`` or
        ``(B, m)``.
        """
        parts = [
            self.flight_derivatives(int(k[b]), x_prev[b], float(tau_prev[b]), xi[b],
                                    float(tau[b]), x_minus[b])
            for b in range(len(k))
        ]
        return FlightDerivatives(**{
            name: np.array([getattr(part, name) for part in parts], dtype=float)
            for name in FlightDerivatives.__dataclass_fields__
        })

    def impact_map_derivatives_batch(self, k, x_minus, xi) -> ImpactMapDerivatives:
        """:meth:`impact_map_derivatives` of ``B`` impacts: ``d_state (B, n, n)``,
        ``d_control (B, n, m)``."""
        parts = [self.impact_map_derivatives(int(k[b]), x_minus[b], xi[b]) for b in range(len(k))]
        return ImpactMapDerivatives(
            d_state=np.array([part.d_state for part in parts]),
            d_control=np.array([part.d_control for part in parts]),
        )

    def flight_second_derivatives(self, k, x_prev, tau_prev, xi, tau, x_minus) -> np.ndarray:
        """Second slot derivatives of ``B`` flights (optional; needed by Newton's method).

        The flight is the map ``(x_{k-1}^+, tau_{k-1}, xi_k) -> (x_k^-, tau_k)`` (eqs. 6 and
        8), whose first derivatives are ``[[alpha_k, beta_k, f_{k-1}(x_k^-) D1 tau_k^T],
        [D2 tau_k^T, D3 tau_k, D1 tau_k^T]]``. Arguments are batched as above.

        Returns:
            ``H``, shape ``(B, n+1, p, p)`` with ``p = n + 1 + m``: ``H[b, i, a, c] =
            d^2 out_i / d in_a d in_c``, outputs ordered ``(x_k^-, tau_k)``, inputs
            ``(x_{k-1}^+, tau_{k-1}, xi_k)``; symmetric in its last two axes.

        Raises:
            NotImplementedError: the default; the system then supports only first-order and
                Gauss-Newton planning.
        """
        raise NotImplementedError(
            f"{type(self).__name__} does not provide flight_second_derivatives; use a "
            "first-order or Gauss-Newton method"
        )

    def impact_map_second_derivatives(self, k, x_minus, xi) -> np.ndarray:
        """Second slot derivatives of ``B`` impact maps (optional; needed by Newton's method).

        Returns:
            ``H``, shape ``(B, n, n+m, n+m)``: ``H[b, i, a, c] = d^2 Delta_i / d in_a d in_c``
            with inputs ordered ``(x_k^-, xi_k)``; symmetric in its last two axes.

        Raises:
            NotImplementedError: the default (see :meth:`flight_second_derivatives`).
        """
        raise NotImplementedError(
            f"{type(self).__name__} does not provide impact_map_second_derivatives; use a "
            "first-order or Gauss-Newton method"
        )

    @property
    def control_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        """Lower and upper bounds of one impact control, each shape ``(m,)`` (default: none)."""
        return np.full(self.control_dim, -np.inf), np.full(self.control_dim, np.inf)

    def impact_control_bounds(self, x0: np.ndarray, n_impacts: int) -> tuple[np.ndarray, np.ndarray]:
        """Bounds of every impact's control along a plan from ``x0``, each shape ``(N, m)``.

        The default repeats :attr:`control_bounds`; a system whose feasible controls depend on
        the impact (the ParkourBot's leg must point at the wall ahead) narrows them.
        """
        lo, hi = self.control_bounds
        return np.full((n_impacts, len(lo)), lo), np.full((n_impacts, len(hi)), hi)

    def feasible_controls(self, x, k: int = 1, lookahead: bool = False) -> np.ndarray:
        """Each control's interval that keeps impact ``k`` from state ``x`` feasible, ``(m, 2)``.

        Found from the system's own conditions by :mod:`parkour_gym.feasible`'s bracketing
        search (the exact boundary to 8e-6 of the range, less a margin of 1e-3 of it): with one
        control, every value in its row flies the impact; with several, row ``j`` holds control
        ``j``'s values that fly with the earlier controls at their rows' middles (the map of
        the ``-v2`` environments, component by component). ``lookahead``: impact ``k + 1`` must
        stay flyable from the post-impact state too. ``NaN`` rows: no value flies. Controls in
        their own units (the ParkourBot's ``theta``), searched over the agents' action range
        (its ``toward_wall`` side) or, without one, :attr:`control_bounds`.
        """
        from parkour_gym.feasible import controls_intervals

        return controls_intervals(self, x, k, lookahead)

    def sample_flight(
        self, x_prev: np.ndarray, tau_prev: float, tau: float, num: int = 50
    ) -> np.ndarray:
        """States along a flight at ``num`` evenly spaced times, shape ``(num, n)`` (plots).

        The default has only the end points' straight line; systems override it.
        """
        raise NotImplementedError(f"{type(self).__name__} does not sample its flights")
