"""Bounds of every number a component's model, its estimator and its readings may take (SPEC §3).

The degradation model is fed with lengths in metres, cycle counts, stress or force ranges
and log-scale noise levels.  Each is bounded here, by a named constant, to a range no real
crack, specimen, load or inspection leaves, and within which the engine's arithmetic
(squares of standard deviations, ``exp`` of log rates, ratios of lengths) stays finite;
docs/degradation_model.md ("Bounds of the inputs") gives the reasons and docs/security.md
lists them with the service's other limits.

The bounds refuse new input only.  A configuration stored before a bound existed is read
back as it was stored: validate it with ``context=STORED`` (:func:`stored`), and a value
outside a bound of this module is kept instead of refused, so stored sessions, their
replays and their rebuilds stay exactly what they were.  Types, finiteness and the older
rules still apply to stored data.

Numbers and booleans are strict, whatever the validation mode: a string is not a number
(``"700"`` is refused), a boolean is not a number (``true`` is not 1) and a number is not
a boolean.  Integers are accepted where a real number is asked for.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Annotated, Any

from pydantic import Field, ValidationError, ValidationInfo, WrapValidator
from pydantic_core import InitErrorDetails, PydanticCustomError

#: Shortest length (m) of a crack, a section, a critical crack or a plausible-reading limit: 1 µm,
#: below what a fatigue test or an inspection resolves.
MIN_LENGTH_M = 1e-6
#: Longest length (m) of those: larger than any specimen or structural section the geometries describe.
MAX_LENGTH_M = 10.0
#: Largest crack reading (m) let through to the guards.  Far beyond every geometry's limit, so a
#: reading given in millimetres or micrometres by mistake is refused by the guard that says so
#: ("values are in metres", docs/estimation.md "Bad readings") rather than by a bare bound.
MAX_READING_M = 1e6
#: Smallest and largest measurement-noise sd (m): 1 nm is below any crack gauge's resolution,
#: 1 m above any reading the geometries allow.
MIN_NOISE_M = 1e-9
MAX_NOISE_M = 1.0
#: Largest cycle count of a reading, a horizon or a memory: 1e12 is 300 years at 100 Hz.
MAX_CYCLES = 1e12
#: Smallest reference gap ΔN_ref (cycles) of the increment noise.
MIN_REFERENCE_CYCLES = 1.0
#: Largest reference gap: a tenth of MAX_CYCLES, so the disturbance memory a new component is
#: given (10·ΔN_ref, docs/estimation.md "A disturbance memory without a fleet") stays within it.
MAX_REFERENCE_CYCLES = MAX_CYCLES / 10.0
#: Shortest disturbance memory (cycles).
MIN_MEMORY_CYCLES = 1.0
#: Stress range Δσ (MPa): 1 kPa to 10 GPa, beyond the strength of any structural material.
MIN_STRESS_RANGE_MPA = 1e-3
MAX_STRESS_RANGE_MPA = 1e4
#: Force range ΔP (N): 1 mN to 1 GN, beyond the largest test frames.
MIN_FORCE_RANGE_N = 1e-3
MAX_FORCE_RANGE_N = 1e9
#: Fracture toughness K_IC (MPa·√m): from below brittle glass (≈ 0.7) to far above tough steels (≈ 300).
MIN_TOUGHNESS_MPA_SQRT_M = 1e-2
MAX_TOUGHNESS_MPA_SQRT_M = 1e4
#: Largest log-scale sd per reference gap: the increment noise σ_w, the disturbance scale σ_u and
#: the EM prior scale.  e^10 ≈ 22,000 is a factor on the growth rate no crack shows in one gap.
MAX_LOG_SD = 10.0
#: Largest prior sd of log10 C and of m: a hundred, against supports 18 and 9.5 wide
#: (:data:`PARAMETER_BOUNDS`), is already flat over them.
MAX_PARIS_SD = 100.0
#: Largest entry, in absolute value, of a joint (log10 C, m) prior covariance.
MAX_PARIS_VARIANCE = MAX_PARIS_SD**2
#: Largest Adam learning rate of the recursive EM (its step, in units of the disturbance, per iteration).
MAX_LEARNING_RATE = 1.0

#: Closed supports of the Paris parameters (SPEC §3): priors are truncated to them and kernel and
#: WOA moves stay inside.  log10 C in units of m/cycle per (MPa·√m)^m.
PARAMETER_BOUNDS: dict[str, tuple[float, float]] = {"log10_c": (-20.0, -2.0), "m": (0.5, 10.0)}

#: Validation context of a configuration read back from storage (see the module docstring).
STORED: dict[str, Any] = {"stored": True}
#: Errors of a bound alone; a stored value failing only these is kept.
_BOUND_ERRORS = frozenset({"greater_than", "greater_than_equal", "less_than", "less_than_equal"})


def stored(info: ValidationInfo) -> bool:
    """Whether this validation reads back a stored configuration (``context=STORED``)."""
    return isinstance(info.context, dict) and bool(info.context.get("stored"))


def _kept_when_stored(floor: Callable[[float], bool]) -> WrapValidator:
    """The bound's own check, except for a stored value that fails the bound alone and still keeps
    the rule it was stored under (``floor``: positive, non-negative, any)."""
    def check(value: Any, handler: Callable[[Any], Any], info: ValidationInfo) -> Any:
        try:
            return handler(value)
        except ValidationError as exc:
            if stored(info) and isinstance(value, (int, float)) and not isinstance(value, bool) \
                    and {e["type"] for e in exc.errors()} <= _BOUND_ERRORS and floor(float(value)):
                return float(value)
            raise

    return WrapValidator(check)


#: What a stored value must still be: the rules of the fields before their bounds.
_STORED_POSITIVE = _kept_when_stored(lambda x: x > 0.0)
_STORED_NON_NEGATIVE = _kept_when_stored(lambda x: x >= 0.0)
_STORED_FINITE = _kept_when_stored(lambda x: True)


def _bounded(*, ge: float | None = None, gt: float | None = None, le: float | None = None) -> Any:
    """A strict, finite float field between the given limits."""
    return Field(strict=True, allow_inf_nan=False, ge=ge, gt=gt, le=le)


#: Any finite real number (a bool or a string is not one).
Number = Annotated[float, Field(strict=True, allow_inf_nan=False)]
#: A strict boolean (0, 1 and "true" are not booleans).
Flag = Annotated[bool, Field(strict=True)]
#: A length in metres of a section or a crack: [MIN_LENGTH_M, MAX_LENGTH_M].
Length = Annotated[float, _bounded(ge=MIN_LENGTH_M, le=MAX_LENGTH_M), _STORED_POSITIVE]
#: The sd of a crack-length prior: [0, MAX_LENGTH_M].
LengthSd = Annotated[float, _bounded(ge=0.0, le=MAX_LENGTH_M), _STORED_NON_NEGATIVE]
#: A crack reading: [0, MAX_READING_M].
Reading = Annotated[float, _bounded(ge=0.0, le=MAX_READING_M), _STORED_NON_NEGATIVE]
#: A measurement-noise sd: [MIN_NOISE_M, MAX_NOISE_M].
NoiseSd = Annotated[float, _bounded(ge=MIN_NOISE_M, le=MAX_NOISE_M), _STORED_POSITIVE]
#: A cycle count of a reading: [0, MAX_CYCLES].
Cycles = Annotated[float, _bounded(ge=0.0, le=MAX_CYCLES), _STORED_NON_NEGATIVE]
#: The reference gap ΔN_ref: [MIN_REFERENCE_CYCLES, MAX_REFERENCE_CYCLES].
ReferenceCycles = Annotated[float, _bounded(ge=MIN_REFERENCE_CYCLES, le=MAX_REFERENCE_CYCLES), _STORED_POSITIVE]
#: A disturbance memory 1/κ: [MIN_MEMORY_CYCLES, MAX_CYCLES].
MemoryCycles = Annotated[float, _bounded(ge=MIN_MEMORY_CYCLES, le=MAX_CYCLES), _STORED_POSITIVE]
#: A stress range Δσ in MPa.
StressRange = Annotated[float, _bounded(ge=MIN_STRESS_RANGE_MPA, le=MAX_STRESS_RANGE_MPA), _STORED_POSITIVE]
#: A force range ΔP in N.
ForceRange = Annotated[float, _bounded(ge=MIN_FORCE_RANGE_N, le=MAX_FORCE_RANGE_N), _STORED_POSITIVE]
#: A fracture toughness K_IC in MPa·√m.
Toughness = Annotated[float, _bounded(ge=MIN_TOUGHNESS_MPA_SQRT_M, le=MAX_TOUGHNESS_MPA_SQRT_M), _STORED_POSITIVE]
#: A log-scale sd per reference gap, 0 allowed: [0, MAX_LOG_SD].
LogSd = Annotated[float, _bounded(ge=0.0, le=MAX_LOG_SD), _STORED_NON_NEGATIVE]
#: A positive log-scale sd: (0, MAX_LOG_SD].
PositiveLogSd = Annotated[float, _bounded(gt=0.0, le=MAX_LOG_SD), _STORED_POSITIVE]
#: The prior sd of log10 C or m: [0, MAX_PARIS_SD].
ParisSd = Annotated[float, _bounded(ge=0.0, le=MAX_PARIS_SD), _STORED_NON_NEGATIVE]
#: An entry of a joint (log10 C, m) covariance: [−MAX_PARIS_VARIANCE, MAX_PARIS_VARIANCE].
ParisCovariance = Annotated[float, _bounded(ge=-MAX_PARIS_VARIANCE, le=MAX_PARIS_VARIANCE), _STORED_FINITE]
#: The recursive EM's learning rate: (0, MAX_LEARNING_RATE].
LearningRate = Annotated[float, _bounded(gt=0.0, le=MAX_LEARNING_RATE), _STORED_POSITIVE]


def field_error(model: str, loc: Sequence[str | int], message: str, value: Any) -> ValidationError:
    """A validation error located at ``loc`` (inside the model being validated), for a rule that
    a model validator checks across fields but that belongs to one of them."""
    detail = InitErrorDetails(type=PydanticCustomError("value_error", "{reason}", {"reason": message}),
                              loc=tuple(loc), input=value)
    return ValidationError.from_exception_data(model, [detail])
