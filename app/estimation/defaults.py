"""The creation defaults of a component, by version (docs/estimation.md, "Defaults by version").

:data:`DEFAULTS_VERSION` is the version a new component is stored with;
:func:`new_component_estimator` writes the creation defaults into its estimator, and
:func:`resolved_model` and :func:`resolved_estimator` give the model and estimator as the
component stores them (SPEC §3, §4), so a stored component replays as it was created.
"""

from __future__ import annotations

from typing import Any

from app.estimation.config import ModelConfig
from app.estimation.estimator_config import EstimatorConfig, ShiftConfig

DEFAULT_N_PARTICLES = 5000
DEFAULT_DISTURBANCE_SCALE = 0.1

#: Methods that carry a disturbance u (SPEC §4): a fleet member copies the fit's disturbance
#: settings, and a new component gets a memory, only for these.
DISTURBANCE_METHODS = ("pf_upi", "coupling_aware")

#: Memory of a new component's disturbance, in reference gaps ΔN_ref
#: (docs/estimation.md "A disturbance memory without a fleet").
NEW_COMPONENT_MEMORY_REFERENCES = 10.0


#: The version of the creation defaults a new component is stored with (docs/estimation.md,
#: "Defaults by version"). A change of a default the engine or the creation fills in (a field's
#: default, a creation default of :func:`new_component_estimator`) takes a new version; a stored
#: component keeps the values resolved when it was created, so it replays as it did.
DEFAULTS_VERSION = 3
#: The model's settings whose absence means a default behaviour: stored as explicit nulls, so that a
#: later default for one of them cannot reach a component stored without it.
_MODEL_OPTIONAL_SETTINGS = ("max_plausible_m", "rate_correction")


def resolved_model(model: ModelConfig) -> dict[str, Any]:
    """The model as a component stores it (SPEC §3): every setting written in, its defaults resolved,
    and the settings whose absence means a default stated as null (the independent prior's ``paris``
    too)."""
    out = model.model_dump(mode="json", exclude_none=True)
    for key in _MODEL_OPTIONAL_SETTINGS:
        out.setdefault(key, None)
    out["prior"].setdefault("paris", None)
    return out


#: Settings a component resolves into fields of its own (``n_particles``, ``disturbance_scale``): its
#: estimator keeps them only as they were asked for, so a rebuild makes the estimator it was created as.
_COMPONENT_FIELDS = ("n_particles", "disturbance_scale")


def resolved_estimator(estimator: EstimatorConfig) -> dict[str, Any]:
    """The estimator as a component stores it (SPEC §4): every setting, nulls included (a null is a
    choice: no disturbance memory, the EM's prior at σ_u). The particle count and disturbance scale
    are resolved into the component's own fields and appear here only when they were given; the
    engine-only ``shift`` only when it is on."""
    out = estimator.stored_dump()
    for key in _COMPONENT_FIELDS:
        if out.get(key) is None:
            out.pop(key, None)
    return out


#: The undeclared-shift option a new ``coupling_aware`` component with independent priors gets from
#: version 2 on, and the gate a new component's jump mode gets (docs/estimation.md "Undeclared shifts":
#: measured on the synthetic steps and the real data with independent and fleet priors).
NEW_COMPONENT_SHIFT: dict[str, Any] = {"jump_gate": 1.0, "jump_probability": 0.1}
SHIFT_METHODS = ("coupling_aware",)

#: The Liu–West discount a new ``coupling_aware`` component with independent priors and the shift option
#: gets from version 3 on (the engine's own default, 0.98, stays that of every other component): measured on the bench's
#: Virkler protocol over twelve filter seeds, on Lu–Meeker and in the coupling scenario
#: (docs/estimation.md "The kernel of a new component (defaults version 3)").
NEW_COMPONENT_LIU_WEST_DELTA = 0.995


def new_component_estimator(estimator: EstimatorConfig, model: ModelConfig) -> EstimatorConfig:
    """The estimator a component is created with: ``estimator`` with its creation defaults written in.

    A new component of a method with a disturbance (``pf_upi``, ``coupling_aware``) that does not
    say otherwise gets a disturbance memory of ``NEW_COMPONENT_MEMORY_REFERENCES`` · ΔN_ref cycles:
    SPEC §6's mean-reverting disturbance, whose memory does not follow the inspection cadence.
    The memory is written into the stored configuration rather than made the engine's default:
    a component stored without one keeps the random walk of ``pf_upi`` or the per-reading decay
    of ``coupling_aware`` (SPEC §4), and so do its replays.  An explicit
    ``"disturbance_memory_cycles": null`` keeps those dynamics for a new component too.

    Likewise (version 2) a new ``coupling_aware`` component with independent priors of the Paris
    constants that does not mention ``shift`` gets the undeclared-shift option with the gated jumps of
    :data:`NEW_COMPONENT_SHIFT`, and a jump-mode ``shift`` given without ``jump_gate`` or
    ``jump_probability`` gets those; ``"shift": null`` keeps it off.  A component whose constants take
    a joint prior (``prior.paris``: what a fleet member gets) is not given the option unasked: its
    disturbance was fitted to the fleet's own variation, and a level on top of it cost accuracy late
    in life on the real data (docs/estimation.md "Undeclared shifts").  The engine's own defaults (no
    gate) stay those a component stored before had.

    And (version 3) such a component, ``coupling_aware`` with independent priors and the shift option on,
    that does not give ``liu_west_delta`` gets :data:`NEW_COMPONENT_LIU_WEST_DELTA`: a smaller kernel
    jitter, since its disturbance already carries the rate's wandering and the shift option its sustained
    steps, which the kernel's jitter stands in for in ``pf``.  With ``"shift": null`` the jitter is what
    follows a sustained step, and a fleet member measured better with it, so both keep the engine's 0.98.
    """
    update: dict[str, Any] = {}
    fields = estimator.model_fields_set
    if estimator.method in DISTURBANCE_METHODS and "disturbance_memory_cycles" not in fields:
        update["disturbance_memory_cycles"] = NEW_COMPONENT_MEMORY_REFERENCES * model.reference_cycles
    independent = model.prior.paris is None
    shift = estimator.shift
    if shift is None and "shift" not in fields and estimator.method in SHIFT_METHODS and independent:
        update["shift"] = shift = ShiftConfig(**NEW_COMPONENT_SHIFT)
    elif shift is not None and shift.mode == "jump":
        unset = {k: v for k, v in NEW_COMPONENT_SHIFT.items() if k not in shift.model_fields_set}
        if unset:
            update["shift"] = shift.model_copy(update=unset)
    if estimator.method in SHIFT_METHODS and independent and shift is not None and "liu_west_delta" not in fields:
        update["liu_west_delta"] = NEW_COMPONENT_LIU_WEST_DELTA
    return estimator.model_copy(update=update) if update else estimator
