"""The world an episode flies, kept apart from the model its task is built on.

``gym.make(id, world={"m": 1.3})`` flies the task's system with those parameter values
(:meth:`~parkour_gym.system.HybridImpactSystem.with_params`: the same kernels, other
arguments) while the task (its targets, weights, energy schedule, and what a planner is given)
keeps the nominal model. ``parameter_noise={"m": 0.1}`` draws each episode's world at ``reset``:
a relative standard deviation per parameter around the world's value, ``value (1 + std z)``
with ``z`` standard normal, redrawn until the value lies in the parameter's domain (at most
:data:`MAX_REDRAWS` times; a truncated normal, not a clipped one). ``reset(options={"world":
{...}})`` sets one episode's world exactly (the env's world with those values; no parameter
noise that episode).

Any real-valued physical parameter of the definition may be named: those of
:attr:`~parkour_gym.system.HybridImpactSystem.world_parameters` (numbers, or functions of the
other parameters such as the ParkourBot's ``d``, not pairs such as an input's bounds), plus
those of the spec's :attr:`~parkour_gym.definition.SystemSpec.world_variant` (the ParkourBot's
``drag``: naming it flies the drag ParkourBot against the drag-free model).

This module is the one home of the checks and the draw: the Gymnasium envs, single and vector
(:mod:`parkour_gym.envs.impact`), call :func:`check_world`, :func:`check_parameter_noise`,
:func:`world_system` and :func:`draw_world`; the JAX twin (:mod:`parkour_gym.jax.env`) calls
the checks and :func:`world_system`, and draws the same law on arrays by the inverse CDF
(:func:`domain` bounds it).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping

from parkour_gym.arguments import check_std
from parkour_gym.definition import Parameter, _checked

#: The most draws of one parameter's value per episode; past them (probability below
#: ``2**-64`` for a relative std around a positive value, whatever the std) the value is the
#: world's own.
MAX_REDRAWS = 64


def _label(system) -> str:
    spec = getattr(system, "spec", None)
    return spec.name if spec is not None else type(system).__name__


def _names(system, values, what: str) -> dict:
    """``values`` as a dict whose keys are all world parameters of ``system``, else one line."""
    if not isinstance(values, Mapping):
        raise ValueError(f"{what} must be a dict of parameter names to numbers, got "
                         f"{type(values).__name__} {values!r}")
    known = system.world_parameters
    spec = getattr(system, "spec", None)
    pairs = {p.name for p in spec.parameters if not p.symbolic} if spec is not None else set()
    for name in values:
        if name in known:
            continue
        if name in pairs:
            raise ValueError(f"{what} names {name!r}, a pair (an input's bounds) of {_label(system)}"
                             ": a setting of the model, not a physical parameter a world can change")
        listed = ", ".join(known) if known else "none (it declares no world parameters)"
        raise ValueError(f"{what} names {name!r}, which is not a physical parameter of "
                         f"{_label(system)}; known: {listed}")
    return known


def check_world(system, world, what: str = "world") -> dict[str, float]:
    """``world`` (``None``: none) as ``{name: float}`` in the definition's order, each value
    checked as the definition checks that parameter (finite, within its domain).

    Args:
        system: the model (the task's system).
        world: ``{name: number}``; names from ``system.world_parameters``.
        what: the argument's name in the messages (``world``, ``reset option world``).

    Raises:
        ValueError: one line naming the parameter and why (unknown, a pair, not finite, outside
            its domain).
    """
    if world is None:
        return {}
    known = _names(system, world, what)
    return {name: _checked(what, p, world[name]) for name, p in known.items() if name in world}


def check_parameter_noise(system, noise, what: str = "parameter_noise") -> dict[str, float]:
    """``noise`` (``None``: none) as ``{name: std}`` in the definition's order: relative stds,
    finite numbers >= 0 (:func:`~parkour_gym.arguments.check_std`)."""
    if noise is None:
        return {}
    known = _names(system, noise, what)
    out = {}
    for name in known:
        if name in noise:
            check_std(f"{what}[{name!r}]", noise[name])
            out[name] = float(noise[name])
    return out


def world_system(model, world: dict[str, float], noise: dict[str, float]):
    """The system the env flies when no noise is drawn: ``model`` with ``world``'s values, and
    the world variant if ``world`` or ``noise`` names one of its parameters (``model`` itself
    when neither names anything)."""
    nominal = model.world_values()
    return model.with_params(**{**{name: nominal[name] for name in noise}, **world})


def domain(p: Parameter) -> tuple[float, bool]:
    """``(low, strict)``: ``p.check`` as a lower bound, the finite values ``> low`` (``strict``)
    or ``>= low`` (``(0, True)`` positive, ``(0, False)`` nonnegative, ``(-inf, False)``
    unchecked); the JAX twin's draw (:meth:`parkour_gym.jax.env.ImpactFuncEnv.draw_world`)
    tests it on arrays."""
    if p.check == "positive":
        return 0.0, True
    if p.check == "nonnegative":
        return 0.0, False
    return -math.inf, False


def in_domain(p: Parameter, value: float) -> bool:
    """Whether ``value`` is finite and within ``p``'s :func:`domain`."""
    low, strict = domain(p)
    return math.isfinite(value) and (value > low if strict else value >= low)


def draw_world(parameters: dict, values: dict[str, float], noise: dict[str, float],
               normal: Callable[[], float]) -> dict[str, float]:
    """One episode's world: ``values`` with each parameter named in ``noise`` drawn as
    ``value (1 + std z)``, ``z = normal()``, redrawn until in its domain (:data:`MAX_REDRAWS`).

    Args:
        parameters: name -> :class:`~parkour_gym.definition.Parameter` (the domains).
        values: the world's values (every parameter the draw may name).
        noise: name -> relative std, in the order of the draws (a std of 0 draws nothing).
        normal: one standard normal per call (the env's ``np_random``; the vector env's
            stream of that sub-environment), in the same order for single and vector envs.
    """
    out = dict(values)
    for name, std in noise.items():
        if std == 0:
            continue
        nominal = values[name]
        for _ in range(MAX_REDRAWS):
            value = nominal * (1.0 + std * normal())
            if in_domain(parameters[name], value):
                out[name] = value
                break
    return out
