"""A system of the class served from its definition's generated kernels.

The definition (:class:`SystemSpec`, :class:`Equations`, :class:`ImpactInput`,
:class:`Parameter`, :class:`Symbols`) lives in :mod:`parkour_gym.definition` and is re-exported
here, the import every system module uses. :mod:`parkour_gym.codegen` derives the first and
second slot derivatives (the impact time's by the implicit function theorem when only the guard
is given, the variational equation for an integrated flight) and generates the kernels once;
:class:`SymbolicSystem` serves them through :class:`~parkour_gym.system.HybridImpactSystem`, so
the planners, the environments and the evaluation work on any such system unchanged.

Conventions: the flight is autonomous and does not depend on the inputs (the inputs act at the
impact and on when it happens, as in eq. 3); states ``x`` have the spec's order, inputs ``u`` the
spec's order, of which the ``controls`` (in the order given) form ``xi_k``. A guard is negative
in flight and 0 at the impact: the impact is its first crossing from below after take-off. A
condition holds where the system is feasible; its ``reason`` is what the
:class:`~parkour_gym.errors.ImpactError` carries, and the environments' ``info["failure"]`` is
its code (1 + its index in ``failure_reasons``). ``non_finite_input`` (a NaN or infinite state,
input or result) comes first, and a guard-only or integrated system also has ``no_impact`` (the
guard is not crossed within ``max_flight_time``).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from numbers import Real

import numpy as np

from parkour_gym import codegen, errors
from parkour_gym.definition import Equations, ImpactInput, Parameter, Symbols, SystemSpec
from parkour_gym.feasible import SEARCH_CACHE
from parkour_gym.system import FlightDerivatives, HybridImpactSystem, ImpactMapDerivatives

__all__ = ["Equations", "ImpactInput", "Parameter", "Params", "Symbols", "SymbolicSystem",
           "SystemSpec"]


class Params:
    """A system's parameter values as attributes (``params.g``), read-only."""

    def __init__(self, values: dict):
        object.__setattr__(self, "_values", dict(values))

    def __getattr__(self, name):
        try:
            return self._values[name]
        except KeyError:
            raise AttributeError(name) from None

    def __setattr__(self, name, value):
        raise AttributeError("parameters are read-only; build a new system")

    def to_dict(self) -> dict:
        """The values, JSON-serializable."""
        return {k: list(v) if isinstance(v, tuple) else v for k, v in self._values.items()}

    def __eq__(self, other):
        return isinstance(other, Params) and self._values == other._values

    def __hash__(self):
        return hash(tuple(self._values.items()))

    def __repr__(self):
        return "Params(" + ", ".join(f"{k}={v!r}" for k, v in self._values.items()) + ")"

    def __getstate__(self):
        return self._values

    def __setstate__(self, state):
        object.__setattr__(self, "_values", state)


#: Attributes other modules attach to a system as caches of work done with its parameter values
#: (:func:`parkour_gym.feasible.controls_intervals`' searches): not carried by :meth:`with_params`.
ATTACHED_CACHES = frozenset({SEARCH_CACHE})

#: The attributes :meth:`SymbolicSystem._use_kernels` sets.
_FROM_KERNELS = frozenset({"_kernels", "_messages", "_integrated", "_guard_only", "_closed_form",
                           "_inline_step"})

#: Tolerances of integrated flights and their variational equation.
INTEGRATION_RTOL, INTEGRATION_ATOL = 1e-11, 1e-12


class SymbolicSystem(HybridImpactSystem):
    """A :class:`~parkour_gym.system.HybridImpactSystem` served from a spec's generated kernels.

    Args:
        spec: the system's :class:`SystemSpec`.
        controls: the inputs that are impact controls (default ``spec.controls``).
        schedule: values of the other inputs: ``{name: number}`` for every impact, or ``{name:
            sequence}`` indexed by impact (entry ``k-1`` for impact ``k``). Missing: the
            input's default.
        **params: parameter values (the rest take their defaults).

    Raises:
        ValueError: naming the parameter, control or schedule entry that is wrong.
    """

    def __init__(self, spec: SystemSpec, *, controls: Sequence[str] | None = None,
                 schedule: dict | None = None, **params):
        controls = tuple(spec.controls if controls is None else controls)
        bad = [c for c in controls if c not in spec.input_names]
        if bad or len(set(controls)) != len(controls) or not controls:
            raise ValueError(f"{spec.name}: controls must be distinct names among "
                             f"{spec.input_names}, got {controls}")
        self.spec = spec
        self.controls = controls
        self.params = Params(spec.resolve_parameters(params))
        self.schedule = self._checked_schedule(schedule or {})
        self._setup()

    def _checked_schedule(self, schedule: dict) -> dict:
        out = {}
        for name, value in schedule.items():
            if name not in self.spec.input_names:
                raise ValueError(f"{self.spec.name}: schedule names unknown input {name!r}")
            if name in self.controls:
                continue  # a control's value comes from the plan
            if isinstance(value, Sequence | np.ndarray):
                value = tuple(float(v) for v in value)
                bad = [i + 1 for i, v in enumerate(value) if not math.isfinite(v)]
            else:
                if isinstance(value, bool) or not isinstance(value, Real):
                    raise ValueError(f"{self.spec.name}: {name} must be a number or one per "
                                     f"impact, got {value!r}")
                value = float(value)
                bad = [] if math.isfinite(value) else [1]
            if bad:
                raise ValueError(f"{self.spec.name}: {name} must be finite; impact {bad[0]} has "
                                 f"{schedule[name]!r}")
            out[name] = value
        return out

    def _setup(self):
        spec = self.spec
        #: The numpy kernels; their scalar ``impact`` and ``start_state``, and a closed-form
        #: flight's ``flight`` (plain Python on floats, close to numba's through its
        #: dispatcher), fly :meth:`step`, so that stepping one environment of a closed-form
        #: system never imports numba. A guard-only flight's root solve and an integrated
        #: flight's integrator are numba's (:meth:`_fly`): several times faster than Python's;
        #: their impact then is numba's too (:meth:`_impact`).
        #: (Loaded here when the cache holds them; else generated on first use,
        #: :meth:`__getattr__`, so that a task's own checks, such as the guard's sign at its
        #: start, come before sympy's generation.)
        kernels = codegen.load_kernels(spec, self.controls, generate=False)
        if kernels is not None:
            self._use_kernels(kernels)
        #: numba's compiled kernels once :attr:`_fast` loaded them.
        self._compiled = None
        #: An integrated flight's second-order module, once a second-order method asked for it
        #: (:meth:`flight_second_derivatives`).
        self._flow_hessian = None
        self._control_index = tuple(spec.input_names.index(c) for c in self.controls)
        self._scheduled = tuple((spec.input_names.index(i.name), self.schedule.get(i.name, i.default))
                                for i in spec.inputs if i.name not in self.controls)
        #: The inputs with the scalar schedules filled in, and the per-impact schedules.
        self._template = [0.0] * len(spec.inputs)
        self._per_impact = []
        for i, value in self._scheduled:
            if isinstance(value, tuple):
                self._per_impact.append((i, value))
            else:
                self._template[i] = value
        self._control_pairs = tuple(enumerate(self._control_index))
        self._set_values()

    def _use_kernels(self, kernels):
        """Serve the numpy kernel module ``kernels``, and what follows from it."""
        self._kernels = kernels
        self._messages = dict(kernels.FLIGHT_MESSAGES + kernels.IMPACT_MESSAGES)
        if hasattr(kernels, "MISS_MESSAGE"):
            self._messages.setdefault(*kernels.MISS_MESSAGE)
        self._integrated = kernels.INTEGRATED
        self._guard_only = not kernels.HAS_DURATION and not self._integrated
        self._closed_form = bool(kernels.HAS_DURATION)
        #: Whether :meth:`step` may call the closed-form flight's kernels itself (a subclass
        #: that flies or impacts its own way has its methods called).
        self._inline_step = self._closed_form and all(
            getattr(type(self), method) is getattr(SymbolicSystem, method)
            for method in ("_fly", "_impact"))

    def __getattr__(self, name):
        """The kernels and what follows from them, generated on first use where the cache did
        not hold them (:meth:`_setup`)."""
        if name in _FROM_KERNELS and "spec" in self.__dict__:
            self._use_kernels(codegen.load_kernels(self.spec, self.controls))
            return self.__dict__[name]
        raise AttributeError(f"{type(self).__name__!r} object has no attribute {name!r}")

    def _set_values(self):
        """What follows the parameters' values (the kernels do not): :meth:`_setup`'s end, and
        all of :meth:`with_params` keeping the spec."""
        self._P = tuple(self.params._values[p.name] for p in self.spec.parameters if p.symbolic)
        #: :attr:`control_bounds` as rows ``(low, high)``, shape ``(m, 2)`` (read at every plan).
        self._control_box = np.array([self.input_bounds(c) for c in self.controls],
                                     dtype=float).reshape(-1, 2)
        #: :meth:`compiled_planner_layout` by ``n_impacts`` (made once: a receding-horizon
        #: decision asks for it at every re-solve).
        self._layouts: dict = {}

    @property
    def _fast(self):
        """The kernels of the batched, derivative and planner paths: numba's compiled ones,
        loaded on first use, else the numpy ones (the same expressions;
        :func:`parkour_gym.codegen.load_compiled` says when)."""
        if self._compiled is None:
            self._compiled = codegen.load_compiled(self.spec, self.controls) or self._kernels
        return self._compiled

    @_fast.setter
    def _fast(self, kernels):
        self._compiled = kernels

    def __getstate__(self):
        return {"spec": self.spec, "controls": self.controls, "params": self.params,
                "schedule": self.schedule}

    def __setstate__(self, state):
        self.__dict__.update(state)
        self._setup()

    @property
    def second_order(self) -> bool:
        """Whether the second slot derivatives exist (Newton's method, the exact Hessian): for
        every kind of flight (an integrated one's from the second-order variational equation,
        :mod:`parkour_gym.codegen.flow_hessian`)."""
        return True

    @property
    def second_order_on_demand(self) -> bool:
        """Whether the second slot derivatives cost a module and integrations of their own
        (an integrated flight's, made when first asked for): the plan's feedback law then uses
        them only after a method that did (:func:`planners.plan`)."""
        return self._integrated

    def __repr__(self):
        return (f"SymbolicSystem({self.spec.name}, controls={self.controls}, "
                f"schedule={self.schedule}, params={self.params})")

    # -- what the system declares ------------------------------------------------------

    @property
    def state_dim(self) -> int:  # type: ignore[override]
        return len(self.spec.state)

    @property
    def state_names(self) -> tuple[str, ...]:
        return self.spec.state

    @property
    def control_dim(self) -> int:  # type: ignore[override]
        return len(self.controls)

    @property
    def input_names(self) -> tuple[str, ...]:
        return self.spec.input_names

    @property
    def failure_reasons(self) -> tuple[str, ...]:
        return self._kernels.FAILURE_REASONS

    @property
    def result_keys(self) -> tuple[str | None, ...]:
        """Each control's :attr:`ImpactInput.result_key`."""
        return tuple(self.spec.inputs[i].result_key for i in self._control_index)

    @property
    def noise_input(self) -> str | None:
        return self.spec.noise_input

    @property
    def convention(self):
        """The environments' :class:`~parkour_gym.actions.EnvConvention` of this system."""
        return self.spec.env_convention()

    @property
    def kernel_path(self) -> str:
        """The generated source file of this system's kernels."""
        return self._kernels.__file__

    def input_bounds(self, name: str) -> tuple[float, float]:
        """The range of input ``name`` as a control (``(-inf, inf)`` when unbounded)."""
        bounds = self.spec.inputs[self.spec.input_names.index(name)].bounds
        if isinstance(bounds, str):
            bounds = getattr(self.params, bounds)
        return (-math.inf, math.inf) if bounds is None else (float(bounds[0]), float(bounds[1]))

    @property
    def control_bounds(self) -> tuple[np.ndarray, np.ndarray]:
        return self._control_box[:, 0].copy(), self._control_box[:, 1].copy()

    def impact_control_bounds(self, x0, n_impacts):
        if self.spec.impact_bounds is not None:
            return self.spec.impact_bounds(self, x0, n_impacts)
        return super().impact_control_bounds(x0, n_impacts)

    def start_failure(self, x) -> str | None:
        """The first flight condition in the state and the parameters alone (no input, no
        flight time) that ``x`` fails, as ``"reason: message"``; ``None`` if it fails none."""
        try:
            code = self._kernels.start_state(*(float(v) for v in x), *self._P)[0]
        except (OverflowError, ZeroDivisionError, ValueError):
            code = self.failure_reasons.index("non_finite_input") + 1
        if not code:
            return None
        reason = self.failure_reasons[code - 1]
        return f"{reason}: {self._messages.get(reason, 'a state or result is not finite')}"

    def guard_failure(self, x, u) -> str | None:
        """The guard at take-off, when it is positive (the impact is the guard's first crossing
        from below: a positive guard at the start is the convention reversed or a start past
        the impact surface)."""
        x, u = [float(v) for v in x], [float(v) for v in u]
        if "_kernels" not in self.__dict__:
            # not generated yet (a task's builder asks first): from the equations, so that a
            # reversed guard is said before sympy's generation
            from parkour_gym.codegen.derivation import guard_at

            start = guard_at(self.spec, x, u, self._P)
            if start is None:
                return None
        elif self._kernels.HAS_DURATION:
            return None
        else:
            with np.errstate(all="ignore"):
                if self._integrated:
                    start = float(self._kernels.guard(*x, *u, *self._P))
                else:
                    start = float(self._kernels.guard(_c([x]), _c([u]), np.zeros(1), self._P)[0])
        if not start > 0:
            return None
        return (f"the guard is positive at take-off ({start:.6g}, state {x}): a guard is negative "
                "in flight and 0 at the impact (is its sign reversed, or the start past the "
                "impact surface?)")

    def compiled_kernel(self, name: str):
        """The compiled kernel ``name`` of the generated module (``None``: numpy kernels, a
        system without it, or a subclass that flies or impacts its own way: its kernels are
        the spec's, not the subclass's)."""
        cls = type(self)
        if self._fast is self._kernels or any(
                getattr(cls, method) is not getattr(SymbolicSystem, method)
                for method in ("step", "_fly", "_impact")):
            return None
        return getattr(self._fast, name, None)

    def compiled_planner(self, job, x0, tau0, xi, weights, targets, time_weights, time_targets):
        """The generated module's compiled ``linearize`` or ``gradient`` (with numba, for every
        kind of flight; else ``None``)."""
        kernel = self.compiled_kernel(job)
        if kernel is None:
            return None
        U = self.impact_inputs_batch(np.arange(1, len(xi) + 1), xi)
        return kernel(_c(x0), float(tau0), U, _c(weights), _c(targets), _c(time_weights),
                      _c(time_targets), self._P)

    def compiled_planner_layout(self, n_impacts: int):
        """See :meth:`HybridImpactSystem.compiled_planner_layout` (``None`` without the compiled
        planner kernels)."""
        if n_impacts in self._layouts:
            return self._layouts[n_impacts]
        kernel = self.compiled_kernel("linearize")
        layout = None
        if kernel is not None:
            inputs = self.impact_inputs_batch(np.arange(1, n_impacts + 1),
                                              np.zeros((n_impacts, len(self._control_index))))
            columns = np.asarray(self._control_index, dtype=np.int64)
            inputs.flags.writeable = columns.flags.writeable = False  # shared by every call
            layout = (kernel.py_func.__module__, inputs, columns, self._P)
        self._layouts[n_impacts] = layout
        return layout

    def compiled_rollout(self, x0, tau0, xi):
        """The generated module's compiled ``rollout`` (``None`` without numba): ``(code, k,
        taus, x_minus, x_plus)``."""
        kernel = self.compiled_kernel("rollout")
        if kernel is None:
            return None
        U = self.impact_inputs_batch(np.arange(1, len(xi) + 1), xi)
        return kernel(_c(x0), float(tau0), U, self._P)

    def sliced(self, start: int, stop: int) -> SymbolicSystem:
        """The same system for impacts ``start+1 .. stop`` (per-impact schedules sliced)."""
        if not any(isinstance(v, tuple) for v in self.schedule.values()):
            return self
        out = object.__new__(type(self))
        out.__setstate__({**self.__getstate__(), "schedule": {
            k: v[start:stop] if isinstance(v, tuple) else v for k, v in self.schedule.items()}})
        return out

    # -- the world: other parameter values ---------------------------------------------

    @property
    def world_parameters(self) -> dict:
        """The spec's real-valued parameters (:attr:`Parameter.symbolic`: a number or a
        function of the others, not a pair such as an input's bounds), then its
        :attr:`~parkour_gym.definition.SystemSpec.world_variant`'s extra ones."""
        out = {p.name: p for p in self.spec.parameters if p.symbolic}
        variant = self.spec.world_variant
        if variant is not None:
            out.update({p.name: p for p in variant.parameters
                        if p.symbolic and p.name not in out})
        return out

    def world_values(self) -> dict[str, float]:
        """This system's value of each of :attr:`world_parameters` (a world variant's extra
        ones at their defaults, which reduce the variant to this system)."""
        values = self.params._values
        return {name: float(values[name] if name in values else p.default)
                for name, p in self.world_parameters.items()}

    def with_params(self, **values) -> SymbolicSystem:
        """This system with ``values`` set, every other parameter, the controls and the
        schedule kept: a derived parameter keeps this system's value unless named (setting the
        ParkourBot's ``l`` leaves its walls at ``d``). Naming an extra parameter of the spec's
        :attr:`~parkour_gym.definition.SystemSpec.world_variant` gives the variant's system
        (the drag ParkourBot). The kernels are the loaded ones (``with_params()`` is the system
        itself): with the same spec only the values are set (:meth:`_set_values`, some
        microseconds: adaptive-mpc's fit asks for one per trial), with the variant's
        :meth:`__setstate__`.

        Raises:
            ValueError: one line naming an unknown parameter or a value outside its domain.
        """
        if not values:
            return self
        spec = self.spec
        if spec.world_variant is not None and set(values) - {p.name for p in spec.parameters}:
            spec = spec.world_variant
        params = spec.resolve_parameters({**self.params._values, **values})
        out = object.__new__(type(self))
        if spec is self.spec:
            # Everything _setup made but what follows the values; not the caches other modules
            # attach to a system (feasible.py's searches), which were made with these values.
            out.__dict__.update({key: value for key, value in self.__dict__.items()
                                 if key not in ATTACHED_CACHES})
            out.params = Params(params)
            out._set_values()
        else:
            out.__setstate__({**self.__getstate__(), "spec": spec, "params": Params(params)})
        return out

    # -- inputs of an impact -----------------------------------------------------------

    def scheduled_value(self, name: str, k: int) -> float:
        """The scheduled value of input ``name`` at impact ``k`` (1-based)."""
        value = self.schedule.get(name, self.spec.inputs[self.spec.input_names.index(name)].default)
        if isinstance(value, tuple):
            if not 1 <= k <= len(value):
                raise ValueError(f"impact {k}: the schedule of {name} has only {len(value)} entries")
            return value[k - 1]
        return value

    def impact_inputs(self, k: int, xi) -> tuple[float, ...]:
        """The full inputs ``u_k`` of impact ``k``: the controls ``xi`` and the scheduled values."""
        u = self._template[:]
        xi = xi.tolist() if isinstance(xi, np.ndarray) else xi
        for j, i in self._control_pairs:
            u[i] = float(xi[j])
        for i, value in self._per_impact:
            if not 1 <= k <= len(value):
                raise ValueError(f"impact {k}: the schedule of {self.spec.input_names[i]} has "
                                 f"only {len(value)} entries")
            u[i] = value[k - 1]
        return u

    def impact_inputs_batch(self, k: np.ndarray, xi: np.ndarray) -> np.ndarray:
        """:meth:`impact_inputs` of a batch: ``k`` shape ``(B,)``, ``xi`` ``(B, m)`` -> ``(B, M)``."""
        U = np.empty((len(k), len(self._template)))
        U[:] = self._template
        for j, i in self._control_pairs:
            U[:, i] = xi[:, j]
        if self._per_impact:
            k = np.asarray(k)
            for i, value in self._per_impact:
                if k.min() < 1 or k.max() > len(value):
                    raise ValueError(f"impact {int(k.max())}: the schedule of "
                                     f"{self.spec.input_names[i]} has only {len(value)} entries")
                U[:, i] = np.asarray(value)[k - 1]
        return U

    # -- one impact on Python floats -----------------------------------------------------

    def _raise(self, k: int, code: int, x, u) -> None:
        reason = self.failure_reasons[code - 1]
        detail = self._messages.get(reason, "a state, input or result is not finite")
        problem = self.guard_failure(x, u) if code == self._kernels.NO_IMPACT else None
        if problem:
            detail += f"; {problem}"
        names = self.spec.input_names
        raise errors.impact_error_type(reason)(
            k, f"{detail} (state {[float(v) for v in x]}, "
               f"{', '.join(f'{n} = {float(v):.6g}' for n, v in zip(names, u, strict=True))})")

    def _fly(self, k: int, x: Sequence[float], u: Sequence[float]) -> tuple[float, tuple]:
        kernels = self._kernels
        if not self._closed_form:  # a root solve or an integrator: numba's, loaded on first use
            kernels = self._fast
            if self._integrated and kernels is self._kernels:  # no compiled integrator: scipy's
                return self._integrated_fly(k, x, u)
        try:
            code, T, x_minus = kernels.flight(*x, *u, *self._P)
        except (OverflowError, ZeroDivisionError, ValueError):
            code = 1  # math raises where numpy gives inf or NaN
        if code:
            self._raise(k, code, x, u)
        return T, x_minus

    def _impact(self, k: int, x_minus: Sequence[float], u: Sequence[float]) -> tuple:
        kernels = self._kernels if self._closed_form else self._fast  # numba's with its flight
        try:
            code, _, x_plus = kernels.impact(*x_minus, *u, *self._P)
        except (OverflowError, ZeroDivisionError, ValueError):
            code = 1
        if code:
            self._raise(k, code, x_minus, u)
        return x_plus

    def step(self, k: int, x: Sequence[float], u: Sequence[float]) -> tuple[float, tuple, tuple]:
        """One flight and impact on Python floats: ``(duration, x_minus, x_plus)`` as tuples.

        Args:
            k: the impact's index (1-based), for the error message.
            x: the take-off state ``x_{k-1}^+``, ``n`` floats.
            u: the impact's full inputs (:meth:`impact_inputs`), ``M`` floats.

        Raises:
            ImpactError: the first failed condition's type.
        """
        if self._inline_step:  # the hot path: both kernels without the methods' calls
            kernels, P = self._kernels, self._P
            try:
                code, T, x_minus = kernels.flight(*x, *u, *P)
                if not code:
                    code, _, x_plus = kernels.impact(*x_minus, *u, *P)
                    if not code:
                        return T, x_minus, x_plus
            except (OverflowError, ZeroDivisionError, ValueError):
                pass  # a failure: _fly and _impact below say which
        T, x_minus = self._fly(k, x, u)
        return T, x_minus, self._impact(k, x_minus, u)

    def flight(self, k, x_prev, tau_prev, xi):
        x = x_prev.tolist() if isinstance(x_prev, np.ndarray) else [float(v) for v in x_prev]
        T, x_minus = self._fly(k, x, self.impact_inputs(k, xi))
        return float(tau_prev) + T, np.array(x_minus)

    def impact_map(self, k, x_minus, xi):
        x = x_minus.tolist() if isinstance(x_minus, np.ndarray) else [float(v) for v in x_minus]
        u = self.impact_inputs(k, xi)
        # The impact kernel trusts its inputs (in step, the flight has checked them).
        if not all(map(math.isfinite, (*x, *u))):
            self._raise(k, self.failure_reasons.index("non_finite_input") + 1, x, u)
        return np.array(self._impact(k, x, u))

    # -- batches -------------------------------------------------------------------------

    def step_batch(self, x: np.ndarray, u: np.ndarray):
        """One flight and impact of each row, without raising.

        Args:
            x: take-off states, shape ``(B, n)``.
            u: full impact inputs, shape ``(B, M)``.

        Returns:
            ``(duration, x_minus, x_plus, failure)``, shapes ``(B,)``, ``(B, n)``, ``(B, n)``,
            ``(B,)``: ``failure`` is 0 or ``1 +`` the index of the reason in
            :attr:`failure_reasons`, the same as :meth:`step` would raise. Failed rows hold
            finite placeholders (``x_minus = x_plus = x``, ``duration = 0``).
        """
        if self._integrated and self._fast is self._kernels:
            return self._integrated_step_batch(x, u)
        with np.errstate(all="ignore"):
            out = self._fast.step_batch(_c(x), _c(u), self._P)
        duration, x_minus, x_plus, failure = out
        if failure.any():
            bad = failure > 0
            duration = np.where(bad, 0.0, duration)
            safe = np.nan_to_num(x[bad])
            x_minus[bad] = safe
            x_plus[bad] = safe
        return duration, x_minus, x_plus, failure

    def flight_derivatives_batch(self, k, x_prev, tau_prev, xi, tau, x_minus):
        if self._integrated and self._fast is self._kernels:
            return self._integrated_flight_derivatives(k, x_prev, tau_prev, xi, tau, x_minus)
        U = self.impact_inputs_batch(k, xi)
        d_state, d_control, phi, f_start, f_end = self._fast.flight_jacobian(
            _c(x_prev), U, _c(np.asarray(tau) - np.asarray(tau_prev)), self._P)
        return FlightDerivatives(d_tau_d_control=d_control, d_tau_d_state=d_state,
                                 d_tau_d_time=np.ones(len(k)), phi=phi, f_start=f_start,
                                 f_end=f_end)

    def impact_map_derivatives_batch(self, k, x_minus, xi):
        d_state, d_control = self._fast.impact_jacobian(
            _c(x_minus), self.impact_inputs_batch(k, xi), self._P)
        return ImpactMapDerivatives(d_state=d_state, d_control=d_control)

    def flight_derivatives(self, k, x_prev, tau_prev, xi, tau, x_minus):
        return _single(self.flight_derivatives_batch(
            np.array([k]), np.asarray(x_prev, dtype=float)[None], np.array([tau_prev], dtype=float),
            np.asarray(xi, dtype=float)[None], np.array([tau], dtype=float),
            np.asarray(x_minus, dtype=float)[None]))

    def impact_map_derivatives(self, k, x_minus, xi):
        return _single(self.impact_map_derivatives_batch(
            np.array([k]), np.asarray(x_minus, dtype=float)[None], np.asarray(xi, dtype=float)[None]))

    def flight_second_derivatives(self, k, x_prev, tau_prev, xi, tau, x_minus):
        """See :meth:`HybridImpactSystem.flight_second_derivatives`; an integrated flight's from
        the second-order variational equation and the implicit function theorem on the guard,
        in a module generated and compiled on the first call
        (:mod:`parkour_gym.codegen.flow_hessian`)."""
        kernels = self._fast
        if self._integrated:
            if self._flow_hessian is None:
                self._flow_hessian = codegen.load_flow_hessian(
                    self.spec, self.controls, self._kernels.__name__,
                    compiled=kernels is not self._kernels)
            kernels = self._flow_hessian
        return kernels.flight_hessian(_c(x_prev), self.impact_inputs_batch(k, xi),
                                      _c(np.asarray(tau) - np.asarray(tau_prev)), self._P)

    def impact_map_second_derivatives(self, k, x_minus, xi):
        return self._fast.impact_hessian(_c(x_minus), self.impact_inputs_batch(k, xi), self._P)

    @property
    def parameter_names(self) -> tuple[str, ...]:
        """The real-valued parameters the equations use (the kernels' ``p_1..``), in the
        specification's order: those :meth:`parameter_jacobian` differentiates by."""
        return tuple(p.name for p in self.spec.parameters if p.symbolic)

    def parameter_jacobian(self, x, inputs, names) -> tuple[np.ndarray, np.ndarray]:
        """See :meth:`HybridImpactSystem.parameter_jacobian`: from the generated kernel
        ``parameter_jacobian`` over every parameter (the same derivation as the control
        derivatives: closed form, the implicit function theorem for a guard-only flight), or for
        an integrated flight the variational equation of the parameter sensitivities ``S' = Df
        S + Df/Dp``, ``S(0) = 0``, integrated to the impact with scipy's DOP853 at the flight's
        tolerances; then the named columns."""
        known = self.parameter_names
        names = (names,) if isinstance(names, str) else tuple(names)
        bad = [name for name in names if name not in known]
        if bad:
            raise ValueError(f"{self.spec.name}: {bad[0]!r} is not a real-valued parameter of the "
                             f"equations; known: {', '.join(known)}")
        columns = [known.index(name) for name in names]
        x, u = [float(v) for v in x], [float(v) for v in inputs]
        T, x_minus, _ = self.step(1, x, u)
        if self._integrated:
            d_T, d_x_plus = self._integrated_parameter_jacobian(x, u, T, x_minus)
        else:
            d_T, d_x_plus = self._fast.parameter_jacobian(_c([x]), _c([u]), _c([T]), self._P)
            d_T, d_x_plus = d_T[0], d_x_plus[0]
        return d_T[columns], d_x_plus[:, columns]

    def _integrated_parameter_jacobian(self, x, u, T, x_minus):
        """``(dT/dp (P,), dx^+/dp (n, P))`` of an integrated flight of duration ``T`` ending at
        ``x_minus``: ``S = dx(T)/dp`` at fixed ``T`` from ``S' = Df S + Df/Dp``; by the implicit
        function theorem on the guard ``dT/dp = -(D_x phi S + D_p phi) / (D_x phi f(x^-))``;
        ``dx^-/dp = S + f(x^-) dT/dp``; ``dx^+/dp = D_p Delta + D_x Delta dx^-/dp``."""
        from scipy.integrate import solve_ivp

        K, P = self._kernels, self._P
        n, p = self.state_dim, len(P)

        def variational(t, y):
            A = np.reshape(K.flow_jacobian(*y[:n], *P), (n, n))
            f_p = np.reshape(K.flow_parameter_jacobian(*y[:n], *P), (n, p))
            return np.concatenate([K.flow(*y[:n], *P), (A @ y[n:].reshape(n, p) + f_p).ravel()])

        sol = solve_ivp(variational, (0.0, float(T)), np.concatenate([x, np.zeros(n * p)]),
                        method="DOP853", rtol=INTEGRATION_RTOL, atol=INTEGRATION_ATOL)
        S = sol.y[n:, -1].reshape(n, p)
        f_end = np.array(K.flow(*x_minus, *P))
        g_x = np.array(K.guard_gradient(*x_minus, *u, *P)[0])
        g_p = np.array(K.guard_parameter_gradient(*x_minus, *u, *P))
        d_T = -(g_x @ S + g_p) / (g_x @ f_end)
        d_x_minus = S + np.outer(f_end, d_T)
        X, U = _c([x_minus]), _c([u])
        D_x = K.impact_jacobian(X, U, P)[0][0]
        D_p = K.impact_parameter_jacobian(X, U, P)[0]
        return d_T, D_p + D_x @ d_x_minus

    def sample_flight(self, x_prev, tau_prev, tau, num=50):
        t = np.linspace(0.0, float(tau) - float(tau_prev), num)
        if self._integrated:
            from scipy.integrate import solve_ivp

            sol = solve_ivp(self._flow, (0.0, t[-1]), np.asarray(x_prev, dtype=float),
                            method="DOP853", t_eval=t, rtol=INTEGRATION_RTOL, atol=INTEGRATION_ATOL)
            return sol.y.T
        X = np.tile(np.asarray(x_prev, dtype=float), (num, 1))
        return self._fast.flight_at(X, _c(t), self._P)

    def jax_step(self, x: list, u: list):
        """:meth:`torch_step` on JAX arrays (the generated ``step_jax`` kernel)."""
        if self._guard_only or self._integrated:
            raise NotImplementedError(f"{self.spec.name} has no closed-form impact time")
        return self._kernels.step_jax(*x, *u, *self._P)

    def checked_jax_step(self):
        """``(step, P)``: ``step(x (n,), u (M,), P (p,)) -> (code, T, x_minus (n,), x_plus (n,))``
        on JAX arrays, the generated ``step_checked_jax`` kernel
        (:mod:`parkour_gym.codegen.jax_kernels`) with the failure codes of :meth:`step_batch`,
        and this system's parameters ``P`` in the specification's order. ``x`` and ``u`` may
        be sequences of scalars (each entry its own value: under ``vmap`` one that is the same
        in every row stays unbatched, so the kernel's work on it alone is done once).

        Raises:
            ValueError: one line, for a subclass that flies or impacts its own way (its kernels
                are not its step).
        """
        cls = type(self)
        if any(getattr(cls, method) is not getattr(SymbolicSystem, method)
               for method in ("step", "_fly", "_impact")):
            raise ValueError(f"{self.spec.name}: {cls.__name__} flies or impacts its own way, so "
                             "the kernels printed from its definition are not its step; no JAX "
                             "kernel")
        kernel, n, M, p = self._kernels.step_checked_jax, self.state_dim, len(self.input_names), \
            len(self._P)

        def step(x, u, P):
            import jax

            # XLA folds constant parameters into other roundings (a division by g becomes a
            # product by 1/g): the barrier keeps them operands, as in the numba kernels.
            P = jax.lax.optimization_barrier(P)
            return kernel(*(x[i] for i in range(n)), *(u[i] for i in range(M)),
                          *(P[i] for i in range(p)))

        return step, np.array(self._P, dtype=float)

    def torch_step(self, x: list, u: list):
        """One flight and impact on torch tensors (no checks): ``(duration, x_plus list)``.

        The generated ``step_torch`` kernel; for the autograd peer of ``parkour-bench-plan``.
        """
        if self._guard_only or self._integrated:
            raise NotImplementedError(f"{self.spec.name} has no closed-form impact time")
        return self._kernels.step_torch(*x, *u, *self._P)

    # -- integrated flights (Equations.flow) ----------------------------------------------

    def _flow(self, t, y):
        return self._kernels.flow(*y, *self._P)

    def _integrated_fly(self, k, x, u):
        """Take-off conditions, the integration to the guard's event, landing conditions, with
        scipy's ``solve_ivp``: the fallback of the compiled integrator
        (:mod:`parkour_gym.codegen.integrator`, the same method, tolerances and codes)."""
        from scipy.integrate import solve_ivp

        K, P = self._kernels, self._P
        x = [float(v) for v in x]
        try:
            code = K.takeoff(*x, *u, *P)[0]
        except (OverflowError, ZeroDivisionError, ValueError):
            code = 1
        if code:
            self._raise(k, code, x, u)

        def event(t, y):
            return K.guard(*y, *u, *P)

        event.terminal, event.direction = True, 1.0
        sol = solve_ivp(self._flow, (0.0, float(self.params.max_flight_time)), x, method="DOP853",
                        events=event, rtol=INTEGRATION_RTOL, atol=INTEGRATION_ATOL)
        if not sol.t_events[0].size:
            self._raise(k, K.NO_IMPACT, x, u)
        T = float(sol.t_events[0][0])
        x_minus = tuple(float(v) for v in sol.y_events[0][0])
        try:
            code = K.landing(*x_minus, *u, *P, T)[0]
        except (OverflowError, ZeroDivisionError, ValueError):
            code = 1
        if code:
            self._raise(k, code, x_minus, u)
        return T, x_minus

    def _integrated_step_batch(self, x, u):
        """The rows one at a time (each an integration): the batch contract and codes."""
        n = len(x)
        duration, x_minus, x_plus = np.zeros(n), np.nan_to_num(x), np.nan_to_num(x)
        failure = np.zeros(n, dtype=np.int64)
        for i in range(n):
            try:
                duration[i], x_minus[i], x_plus[i] = self.step(1, x[i].tolist(), u[i].tolist())
            except errors.ImpactError as err:
                failure[i] = self.failure_reasons.index(err.reason) + 1
                x_minus[i] = x_plus[i] = np.nan_to_num(x[i])
        return duration, x_minus, x_plus, failure

    def _integrated_flight_derivatives(self, k, x_prev, tau_prev, xi, tau, x_minus):
        """``Phi`` from the variational equation ``Phi' = Df Phi``, ``Phi(0) = I``; the impact
        time's derivatives by the implicit function theorem on the guard: ``D tau = -(dphi/dx
        Phi, dphi/dxi) / (dphi/dx f(x^-))``."""
        from scipy.integrate import solve_ivp

        K, P = self._kernels, self._P
        B, n = len(k), self.state_dim
        U = self.impact_inputs_batch(k, xi)
        out = {name: [] for name in ("d_tau_d_control", "d_tau_d_state", "phi", "f_start", "f_end")}

        def variational(t, y):
            jac = np.reshape(K.flow_jacobian(*y[:n], *P), (n, n))
            return np.concatenate([K.flow(*y[:n], *P), (jac @ y[n:].reshape(n, n)).ravel()])

        for b in range(B):
            start = np.asarray(x_prev[b], dtype=float)
            sol = solve_ivp(variational, (0.0, float(tau[b]) - float(tau_prev[b])),
                            np.concatenate([start, np.eye(n).ravel()]), method="DOP853",
                            rtol=INTEGRATION_RTOL, atol=INTEGRATION_ATOL)
            phi = sol.y[n:, -1].reshape(n, n)
            f_end = np.array(K.flow(*x_minus[b], *P))
            g_x, g_xi = (np.array(v) for v in K.guard_gradient(*x_minus[b], *U[b], *P))
            rate = g_x @ f_end
            out["d_tau_d_state"].append(-(g_x @ phi) / rate)
            out["d_tau_d_control"].append(-g_xi / rate)
            out["phi"].append(phi)
            out["f_start"].append(K.flow(*start, *P))
            out["f_end"].append(f_end)
        return FlightDerivatives(d_tau_d_time=np.ones(B),
                                 **{name: np.array(v, dtype=float) for name, v in out.items()})

    def draw(self, ax, x_minus=None, u=None) -> None:
        """Draw the scene (no arguments) or the system at one impact (``spec.draw``)."""
        if self.spec.draw is not None:
            self.spec.draw(ax, self, x_minus, u)


def _c(array) -> np.ndarray:
    """``array`` as a writable C-contiguous float64 array, the one type the compiled kernels
    are compiled for (a read-only array is copied)."""
    array = np.ascontiguousarray(array, dtype=np.float64)
    return array if array.flags.writeable else array.copy()


def _single(batch):
    """The only entry of a batched derivative dataclass, as the unbatched dataclass."""
    return type(batch)(**{name: getattr(batch, name)[0] for name in batch.__dataclass_fields__})
