"""What a hybrid system with impacts is, as a definition: plain Python and sympy expressions.

A system of the paper's class (eq. 3) is written once, as expressions, the way the paper derived
its own in Mathematica:

* a :class:`SystemSpec`: the names of the state components, of the per-impact inputs (each
  either an impact control ``xi_k`` or a scheduled value such as an energy input or a
  restitution), the parameters with their defaults and checks: plain Python, no sympy;
* an ``equations(s)`` function that receives the sympy symbols (:class:`Symbols`: ``s.q1``,
  ``s.theta``, ``s.g``, the flight time ``s.t`` and the flight duration ``s.T``) and returns
  :class:`Equations`: the closed-form flight ``x(t)`` from the take-off state (or its vector
  field ``flow``), the flight's duration ``T(x, u)`` or only the impact surface as a guard
  ``phi(x, u)``, negative in flight and 0 at the impact, the impact map ``Delta(x, u)``, and the
  named feasibility conditions, in the order they are checked, that become the typed failure
  reasons.

:mod:`parkour_gym.codegen` derives every derivative from these and prints the kernels;
:class:`parkour_gym.symbolic.SymbolicSystem` serves them. This module imports neither.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from numbers import Real
from typing import Any

from parkour_gym.errors import UnknownParameter


@dataclass(frozen=True)
class Parameter:
    """A constant of the system.

    Attributes:
        name: its symbol's name in the equations and its keyword.
        default: a number, a pair (a setting that is not in the equations, such as an input's
            bounds), or a function of the other parameters' values (a dict) returning a number.
        doc: meaning and units.
        check: ``"positive"``, ``"nonnegative"`` or ``None``.
    """

    name: str
    default: float | tuple[float, float] | Callable[[dict], float]
    doc: str = ""
    check: str | None = None

    @property
    def symbolic(self) -> bool:
        """Whether it appears in the equations (pairs do not)."""
        return not isinstance(self.default, tuple)


@dataclass(frozen=True)
class ImpactInput:
    """One per-impact input ``u_k``: an impact control, or a scheduled value.

    Attributes:
        name: its symbol's name and its keyword in schedules.
        doc: meaning and units.
        default: its value at every impact when it is not a control (and the initial guess).
        bounds: its range as a control: a pair of numbers, the name of a pair parameter, or
            ``None`` (unbounded).
        result_key: the key of its column in a plan's JSON (``parkour-plan --json``) beside
            ``controls``, e.g. the ParkourBot's ``angles``; ``None``: none.
    """

    name: str
    doc: str = ""
    default: float = 0.0
    bounds: tuple[float, float] | str | None = None
    result_key: str | None = None


@dataclass(frozen=True)
class Equations:
    """The equations of a system, as sympy expressions (returned by a spec's ``equations``).

    Attributes:
        flight: ``x(t)``, ``n`` expressions of the take-off state and the time ``t`` since it.
        impact_map: ``Delta(x, u)``, ``n`` expressions of the pre-impact state and the inputs.
        duration: the flight's duration ``T(x, u)`` in closed form; or ``None`` with a guard.
        guard: ``phi(x, u)``, negative in flight, 0 at the impact (when ``duration`` is None).
        flight_conditions: ``(reason, condition, message)`` of the flight, in check order; the
            condition is a sympy relational of the take-off state, the inputs, ``T`` and
            expressions built from them.
        impact_conditions: the same for the impact, in the pre-impact state and the inputs.
        constants: ``{symbol: expression}``, quantities constant where the system is feasible
            (the sign of a velocity that picks a wall): evaluated, but not differentiated.
        flow: instead of ``flight``, the vector field ``f(x)`` (``n`` expressions of the state):
            the flight is integrated numerically (``scipy.integrate.solve_ivp``, DOP853) to the
            guard's event; ``Phi`` comes from the variational equation and the impact time's
            derivatives from the implicit function theorem; the second derivatives from the
            second-order variational equation, made when first asked for
            (:mod:`parkour_gym.codegen.flow_hessian`). Its
            ``flight_conditions`` are checked at take-off (the state and inputs only).
        landing_conditions: ``(reason, condition, message)`` in the pre-impact state (the state
            symbols), the inputs and ``T``, checked after the flight.
        no_impact_reason: the reason when the guard is not crossed within ``max_flight_time``.
    """

    flight: Sequence[Any] | None
    impact_map: Sequence[Any]
    duration: Any = None
    guard: Any = None
    flight_conditions: Sequence[tuple[str, Any, str]] = ()
    impact_conditions: Sequence[tuple[str, Any, str]] = ()
    constants: dict = field(default_factory=dict)
    flow: Sequence[Any] | None = None
    landing_conditions: Sequence[tuple[str, Any, str]] = ()
    no_impact_reason: str = "no_impact"


@dataclass(frozen=True)
class SystemSpec:
    """What a system is, without its equations' algebra (importing it needs no sympy).

    Attributes:
        name: short id (file names of the generated kernels).
        state: names of the state components, in order.
        inputs: the per-impact inputs, in order.
        parameters: the constants.
        equations: ``equations(symbols) -> Equations``.
        controls: the default impact controls (input names).
        noise_input: the input an environment's impact noise perturbs (``None``: none).
        impact_bounds: optional ``impact_bounds(system, x0, n_impacts) -> (lo, hi)`` (each
            ``(N, m)``), for controls whose feasible range changes from impact to impact.
        draw: optional ``draw(ax, system, x_minus, u)`` drawing the system at one impact
            (``u`` the impact's full inputs), and ``draw(ax, system, None, None)`` its scene.
        convention: the environments' :class:`~parkour_gym.actions.EnvConvention` (actions,
            noise keyword, info keys); ``None``: the controls themselves, unbounded.
        world_variant: optional, the same system with more physical parameters, each of which
            at its default reduces it to this one (the drag ParkourBot, whose ``drag = 0`` is
            the closed-form ParkourBot): a world (:mod:`parkour_gym.world`) that names one of
            its extra parameters flies the variant against this spec's model. Same state and
            inputs; every parameter of this spec is one of its own.
    """

    name: str
    state: tuple[str, ...]
    inputs: tuple[ImpactInput, ...]
    parameters: tuple[Parameter, ...]
    equations: Callable[[Symbols], Equations]
    controls: tuple[str, ...]
    noise_input: str | None = None
    impact_bounds: Callable | None = None
    draw: Callable | None = None
    convention: Any = None
    world_variant: SystemSpec | None = None

    def __post_init__(self):
        names = [*self.state, *self.input_names, *(p.name for p in self.parameters)]
        reserved = {"t", "T", "B", "P", "X", "U", "numpy", "math", "torch"}
        clash = ({n for n in names if names.count(n) > 1} | (reserved & set(names))
                 | {n for n in names if not n.isidentifier() or n.startswith("_")})
        if clash:
            raise ValueError(f"system {self.name!r}: names {sorted(clash)} repeat or are reserved")
        variant = self.world_variant
        if variant is not None:
            theirs = {p.name: p for p in variant.parameters}
            missing = [p.name for p in self.parameters if p.name not in theirs
                       or theirs[p.name].symbolic != p.symbolic]
            if (variant.state != self.state or variant.input_names != self.input_names
                    or missing):
                raise ValueError(f"system {self.name!r}: its world_variant {variant.name!r} must "
                                 "have the same state, inputs and parameters (and more)"
                                 + (f"; it lacks {missing}" if missing else ""))

    @property
    def input_names(self) -> tuple[str, ...]:
        return tuple(i.name for i in self.inputs)

    def env_convention(self):
        """:attr:`convention`, or by default: the action is the default controls, each within
        its bounds, the impact noise keyword ``impact_noise``."""
        if self.convention is not None:
            return self.convention
        from parkour_gym.actions import ActionMode, EnvConvention

        defaults = self.resolve_parameters({})
        modes = {}
        for name in self.controls:
            bounds = self.inputs[self.input_names.index(name)].bounds
            bounds = defaults[bounds] if isinstance(bounds, str) else bounds
            modes[name] = ActionMode(*(bounds or (-math.inf, math.inf)))
        return EnvConvention(modes={"direct": modes}, title=self.name)

    def resolve_parameters(self, values: dict) -> dict:
        """Defaults filled in and every value checked; raises ``ValueError`` naming the first bad one
        (:class:`~parkour_gym.errors.UnknownParameter`, also a ``TypeError``, for an unknown name)."""
        known = {p.name for p in self.parameters}
        unknown = set(values) - known
        if unknown:
            # Python's own words for the first name, which clients match: TorchRL's GymEnv
            # passes ``frameskip`` and drops it only on a TypeError whose message holds
            # "unexpected keyword argument 'frameskip'".
            raise UnknownParameter(f"{self.name}: unknown parameter(s) {sorted(unknown)}; "
                                   f"known: {', '.join(sorted(known))}; "
                                   f"got an unexpected keyword argument {min(unknown)!r}")
        out: dict[str, Any] = {}
        derived = []
        for p in self.parameters:
            value = values.get(p.name)
            if value is None:
                if callable(p.default):
                    derived.append(p)
                    continue
                value = p.default
            out[p.name] = _checked(self.name, p, value)
        for p in derived:
            out[p.name] = _checked(self.name, p, p.default(out))
        return {p.name: out[p.name] for p in self.parameters}


def _checked(system: str, p: Parameter, value):
    if not p.symbolic:
        try:
            pair = tuple(float(v) for v in value)
        except (TypeError, ValueError):
            pair = ()
        if len(pair) != 2 or not all(math.isfinite(v) for v in pair) or pair[0] > pair[1]:
            raise ValueError(f"{system} parameter {p.name!r} must be two finite numbers (low, high) "
                             f"with low <= high, got {value!r}")
        return pair
    if isinstance(value, bool) or not isinstance(value, Real) or not math.isfinite(value):
        raise ValueError(f"{system} parameter {p.name!r} must be a finite number, got {value!r}")
    value = float(value)
    if p.check == "positive" and not value > 0:
        raise ValueError(f"{system} parameter {p.name!r} must be > 0, got {value!r}")
    if p.check == "nonnegative" and not value >= 0:
        raise ValueError(f"{system} parameter {p.name!r} must be >= 0, got {value!r}")
    return value


class Symbols:
    """The sympy symbols of a spec, by name (``s.q1``, ``s.theta``, ``s.g``), plus ``t`` and ``T``.

    Attributes:
        state: the state symbols, in order.
        inputs: the input symbols, in order.
        params: the symbols of the numeric parameters, in order.
        t: time since take-off; T: the flight's duration.
    """

    def __init__(self, spec: SystemSpec):
        import sympy as sp

        self.state = tuple(sp.Symbol(n, real=True) for n in spec.state)
        self.inputs = tuple(sp.Symbol(i.name, real=True) for i in spec.inputs)
        self.params = tuple(sp.Symbol(p.name, real=True) for p in spec.parameters if p.symbolic)
        self.t = sp.Symbol("t", real=True)
        self.T = sp.Symbol("T", real=True)
        for s in (*self.state, *self.inputs, *self.params):
            setattr(self, s.name, s)
