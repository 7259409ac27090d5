"""How an environment's action sets a system's impact inputs: the one home of that convention.

A system's module declares an :class:`EnvConvention`: which inputs the action sets (its
controls, plus optional ones an environment keyword adds, such as the ParkourBot's energy with
``energy_action=True``), the action modes (each input's range and whether it is mirrored by the
side the system moves toward), the keyword of the impact noise, and the info keys that name
inputs. The environments (single and vector), the planner policies and the agents' wrappers all
convert through :class:`ActionLayout`, built from a convention and an environment's options.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from numbers import Real

import numpy as np

#: The largest magnitude a float32 observation holds: starts beyond it are refused.
FLOAT32_MAX = float(np.finfo(np.float32).max)


@dataclass(frozen=True)
class ActionMode:
    """One action component: its range and how it maps to its input.

    Attributes:
        low, high: the component's range. The action space's bounds are the float32 numbers
            nearest to them inside it (:func:`float32_bounds`), so an irrational bound such as
            ``pi/2`` becomes the largest float32 below it.
        mirror: the value the input is reflected about when the state component ``side`` is not
            positive (``input = mirror - a``); ``None``: the input is the component itself.
            The ParkourBot's ``toward_wall`` angle is ``theta = a`` moving right and ``pi - a``
            moving left (``mirror = pi``). The map is its own inverse.
        side: the state index whose sign picks the side (with ``mirror``).
    """

    low: float
    high: float
    mirror: float | None = None
    side: int = 0


@dataclass(frozen=True)
class EnvConvention:
    """What an environment needs to know of a system beyond :class:`HybridImpactSystem`.

    Attributes:
        modes: action mode name -> ``{input name: ActionMode}`` for the inputs every action
            sets; the first mode is the default.
        optional_inputs: environment keyword -> the input it adds to the action (its range the
            input's bounds as a control).
        noise_keyword: the keyword (and reset option) of the std of the Gaussian noise added to
            the system's ``noise_input`` at every impact.
        info_inputs: info key -> input name, for inputs reported under their own key.
        side: ``(info key, state index)``: the info key that reports the sign of that state
            component before the flight (the ParkourBot's ``wall``), or ``None``.
        title: the name the renderer shows.
        agent_mode: the action mode the project's agents train in (default: the first).
        evaluation_noise: ``(start std, impact-noise std)`` of the evaluation's noisy
            conditions (``parkour-eval``'s ``start``, ``energy`` and ``both``).
    """

    modes: dict[str, dict[str, ActionMode]]
    optional_inputs: dict[str, str] = field(default_factory=dict)
    noise_keyword: str = "impact_noise"
    info_inputs: dict[str, str] = field(default_factory=dict)
    side: tuple[str, int] | None = None
    title: str = "system"
    agent_mode: str | None = None
    evaluation_noise: tuple[float, float] = (0.05, 0.02)

    @property
    def default_mode(self) -> str:
        return next(iter(self.modes))

    @property
    def agents_mode(self) -> str:
        """:attr:`agent_mode`, or the default mode."""
        return self.agent_mode or self.default_mode


def check_feasible_range(convention: EnvConvention, mode: str | None, where: str) -> None:
    """The ``-v2`` feasible-action map (``feasible_actions=True``) searches the action mode's
    range: one ``ValueError`` line naming the first input of ``mode`` (``None``: the default)
    without finite bounds, and the fix. An unknown mode is left to the environment's check."""
    inputs = convention.modes.get(convention.default_mode if mode is None else mode, {})
    for name, action in inputs.items():
        if not (math.isfinite(action.low) and math.isfinite(action.high)):
            raise ValueError(f"{where}: feasible_actions maps the action onto the feasible range, "
                             f"which needs finite bounds; input {name!r} has [{action.low}, "
                             f"{action.high}] (give ImpactInput({name!r}, ..., bounds=(low, high)))")


def float32_bounds(low: float, high: float) -> tuple[float, float]:
    """``(low, high)`` rounded to float32 toward the inside of ``[low, high]``, as float64.

    ``float32(pi/2) = 1.5707964`` lies above ``pi/2``; a ``Box(0, pi/2, float32)`` would hold
    actions outside the range, where the ParkourBot's leg points away from the wall. Each bound
    that float32 rounds outward moves one float32 step inward (``numpy.nextafter``); bounds that
    float32 holds exactly (``0``, ``2``) and infinite ones stay. The action space is built from
    these numbers and the environments clip to the same numbers, so the top of the space is an
    action the environment applies as it is.
    """
    lo, hi = np.float32(low), np.float32(high)
    if float(lo) < low:
        lo = np.nextafter(lo, np.float32(np.inf))
    if float(hi) > high:
        hi = np.nextafter(hi, np.float32(-np.inf))
    if not lo <= hi:
        raise ValueError(f"no float32 action lies in [{low}, {high}]")
    return float(lo), float(hi)


class ActionLayout:
    """The action of one environment: which input each component sets, and the conversions.

    Args:
        convention: the system's :class:`EnvConvention`.
        system: the task's system (input names, bounds).
        mode: an action mode of the convention.
        optional: the enabled optional inputs' keywords (``{"energy_action": True}``).

    Attributes:
        inputs: the input index (into the system's full inputs ``u``) of each component.
        low, high: the action space's bounds, float64 tuples of float32 numbers inside each
            mode's range (:func:`float32_bounds`): the space's float32 bounds exactly, and the
            bounds every conversion clips to.
    """

    def __init__(self, convention: EnvConvention, system, mode: str, optional: dict):
        if mode not in convention.modes:
            raise ValueError(f"action_mode must be one of {tuple(convention.modes)}, got {mode!r}")
        names, modes = [], []
        for name, axis in convention.modes[mode].items():
            names.append(name)
            modes.append(axis)
        for keyword, name in convention.optional_inputs.items():
            if optional.get(keyword):
                names.append(name)
                bounds = system.input_bounds(name)
                modes.append(ActionMode(float(bounds[0]), float(bounds[1])))
        self.names = tuple(names)
        self.inputs = tuple(system.input_names.index(n) for n in names)
        self.modes = tuple(modes)
        bounds = [float32_bounds(m.low, m.high) for m in modes]
        self.low = tuple(lo for lo, _ in bounds)
        self.high = tuple(hi for _, hi in bounds)
        self._mirrored = tuple((j, m.mirror, m.side) for j, m in enumerate(modes)
                               if m.mirror is not None)

    def to_inputs(self, action: list[float], x) -> list[float]:
        """The input values of one action (clipped to the bounds) at state ``x`` (floats)."""
        out = [lo if a < lo else hi if a > hi else a
               for a, lo, hi in zip(action, self.low, self.high, strict=True)]
        for j, mirror, side in self._mirrored:
            if not x[side] > 0:
                out[j] = mirror - out[j]
        return out

    def to_inputs_batch(self, action: np.ndarray, x: np.ndarray) -> np.ndarray:
        """:meth:`to_inputs` of a batch: ``action (B, a)``, ``x (B, n)`` -> ``(B, a)``."""
        out = np.clip(action, self.low, self.high)
        for j, mirror, side in self._mirrored:
            out[:, j] = np.where(x[:, side] > 0, out[:, j], mirror - out[:, j])
        return out

    def from_inputs(self, values, x) -> np.ndarray:
        """The action (float64, unclipped) that applies the input ``values`` at state ``x``."""
        out = np.array(values, dtype=float)
        for j, mirror, side in self._mirrored:
            if not x[side] > 0:
                out[j] = mirror - out[j]
        return out



def real_array(value, shape: tuple[int, ...], what: str) -> np.ndarray:
    """``value`` as a float64 array of ``shape``, or a one-line ``ValueError`` naming ``what``.

    Accepted: numbers (Python ``int``/``float``, numpy integer and floating scalars) and
    sequences or arrays of them with any integer or floating dtype; a scalar where ``shape``
    holds one number (``()``, ``(1,)`` or ``(B, 1)`` with ``B = 1``), and a ``(B,)`` batch
    where ``shape`` is ``(B, 1)``. Refused, naming what is wrong: complex numbers, booleans,
    strings and other non-numbers, a wrong shape, NaN or infinite components.
    """
    arr = value if type(value) is np.ndarray else _as_array(value, what)
    if arr.dtype.kind not in "iuf":
        if arr.dtype.kind == "O" and all(isinstance(v, Real) and not isinstance(v, bool | np.bool_)
                                         for v in arr.ravel().tolist()):
            try:
                arr = arr.astype(float)
            except OverflowError:
                raise ValueError(f"{what} must be finite real numbers, got {_short(value)} "
                                 "(too large for a float)") from None
        else:
            kind = {"c": "complex", "b": "boolean", "U": "text", "S": "bytes"}.get(arr.dtype.kind,
                                                                                 str(arr.dtype))
            raise ValueError(f"{what} must be real numbers, got {_short(value)} ({kind})")
    size = math.prod(shape)
    if arr.shape != shape:
        if arr.size != size or not (arr.ndim <= 1 and (size == 1 or shape[-1:] == (1,))):
            raise ValueError(f"{what} must have shape {shape}, got shape {arr.shape}")
        arr = arr.reshape(shape)
    arr = arr.astype(np.float64, copy=False)
    if not np.isfinite(arr).all():
        bad = np.argwhere(~np.isfinite(arr))[0]
        at = f"[{', '.join(str(int(i)) for i in bad)}]" if shape else ""
        raise ValueError(f"{what} must be finite, got {_short(value)}: entry {at or 'value'} is "
                         f"{float(arr[tuple(bad)])!r}")
    return arr


def _as_array(value, what: str) -> np.ndarray:
    if isinstance(value, str | bytes | dict | set):
        raise ValueError(f"{what} must be real numbers, got {_short(value)} "
                         f"({type(value).__name__})")
    try:
        return np.asarray(value)
    except (TypeError, ValueError, OverflowError):
        raise ValueError(f"{what} must be real numbers of one shape, got {_short(value)}") from None


def _short(value) -> str:
    """``value`` on one line of at most 80 characters (an array as its list)."""
    text = repr(value.tolist()) if isinstance(value, np.ndarray) else repr(value)
    text = " ".join(text.split())
    return text if len(text) <= 80 else text[:77] + "..."
