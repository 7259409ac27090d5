"""Typed errors for impacts that cannot happen.

Every way an impact of the ParkourBot (or any :class:`~parkour_gym.system.HybridImpactSystem`)
can fail raises a subclass of :class:`ImpactError`. The error carries the 1-based impact
index ``impact``, a short machine-readable ``reason`` (the environments report it as the code
``info["failure"] = 1 +`` its index in the system's ``failure_reasons``) and a message that names
both, so that no NaN ever leaves the model.

A keyword that a system, task or environment does not take raises :class:`UnknownParameter`.
"""

from __future__ import annotations


class UnknownParameter(TypeError, ValueError):
    """A keyword that names no parameter (``gym.make(id, frameskip=4)`` on a ParkourBot id).

    A ``TypeError``, as Python raises for an unexpected keyword argument: TorchRL's ``GymEnv``
    and other clients pass optional keywords and fall back on that. Also a ``ValueError``, as
    every other bad value of a system or task raises, so ``except ValueError`` still catches it.
    """


class ImpactError(ValueError):
    """An impact that cannot happen.

    Attributes:
        impact: 1-based index of the impact that failed (``k`` in the paper).
        reason: short identifier of the failure, one of :data:`FAILURE_REASONS`.
        detail: human-readable explanation with the offending values.
    """

    reason: str = "impact_failed"

    def __init__(self, impact: int, detail: str):
        self.impact = int(impact)
        self.detail = detail
        super().__init__(f"impact {self.impact}: {self.reason}: {detail}")

    def __reduce__(self):
        return (_rebuild, (self.reason, self.impact, self.detail))


def _rebuild(reason: str, impact: int, detail: str) -> ImpactError:
    return impact_error_type(reason)(impact, detail)


class NoHorizontalVelocity(ImpactError):
    """The body has no horizontal velocity, so it never reaches a wall."""

    reason = "no_horizontal_velocity"


class LegPointsAway(ImpactError):
    """The leg does not point toward the wall ahead: the body would reach the wall first."""

    reason = "leg_points_away"


class FootCannotReach(ImpactError):
    """The foot is already at or past the wall ahead: the impact time is not after the last."""

    reason = "foot_cannot_reach"


class LegNotCompressed(ImpactError):
    """The pre-impact radial velocity is not negative: the spring leg is not compressed."""

    reason = "leg_not_compressed"


class InsufficientEnergy(ImpactError):
    """``rdot**2 + 2 E / m < 0``: the energy removed exceeds the radial kinetic energy."""

    reason = "insufficient_energy"


class ReboundIntoWall(ImpactError):
    """After the impact the body still moves toward (or along) the wall it just hit."""

    reason = "rebound_into_wall"


class BelowFloor(ImpactError):
    """The body falls below the chute's floor before reaching the wall."""

    reason = "below_floor"


class FlightTooLong(ImpactError):
    """The flight lasts longer than the chute's maximum flight time."""

    reason = "flight_too_long"


class NonFiniteInput(ImpactError):
    """A state, time or control entering an impact is NaN or infinite."""

    reason = "non_finite_input"


class StateOutOfRange(ImpactError):
    """The post-impact state leaves float32's range, the observation's: each of the world's
    values is valid, but together they fly the state past what the observation can hold (a
    ParkourBot of mass ``1e-300`` takes off at ``1e150``). The model's states are float64, so
    the environments raise this one, not the model: their ``failure_reasons`` are the system's
    and then :data:`ENV_FAILURE_REASON`."""

    reason = "state_out_of_range"


#: The environments' own failure reason, after the system's (:class:`StateOutOfRange`).
ENV_FAILURE_REASON: str = StateOutOfRange.reason

#: Every failure class, in the order the model checks them.
FAILURE_TYPES: tuple[type[ImpactError], ...] = (
    NonFiniteInput,
    NoHorizontalVelocity,
    LegPointsAway,
    FootCannotReach,
    FlightTooLong,
    BelowFloor,
    LegNotCompressed,
    InsufficientEnergy,
    ReboundIntoWall,
)

#: The ``reason`` strings, in check order; index + 1 is the batched physics' failure code.
FAILURE_REASONS: tuple[str, ...] = tuple(t.reason for t in FAILURE_TYPES)


_TYPES: dict[str, type[ImpactError]] = {t.reason: t
                                         for t in (*FAILURE_TYPES, StateOutOfRange)}


def impact_error_type(reason: str) -> type[ImpactError]:
    """The :class:`ImpactError` subclass of a failure ``reason`` (made on first use).

    A system defined in :mod:`parkour_gym.symbolic` names its own failure reasons; each gets a
    class here (``"paddle_not_approaching"`` -> ``PaddleNotApproaching``), so every system's
    failures are caught, typed and pickled alike.
    """
    if reason not in _TYPES:
        name = "".join(part.capitalize() for part in reason.split("_"))
        cls = type(name, (ImpactError,), {"reason": reason, "__module__": __name__,
                                          "__doc__": f"Failure ``{reason}``."})
        _TYPES[reason] = cls
        globals().setdefault(name, cls)
    return _TYPES[reason]
