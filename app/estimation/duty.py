"""Duty: the loads a component runs under, block by block (SPEC §7.2, §7.4).

A future duty is a list of blocks, each a number of cycles at one load or at a
spectrum of loads with cycle shares; the last block may be open-ended (run until
failure).  Loads are ranges of the kind the geometry takes: ``delta_sigma_mpa``
for the infinite plate, ``delta_p_n`` for ``ct``; ``mt`` takes either, as its
creation load does (a stress range is the force range Δσ·B·W, SPEC §3).

Every geometry has ΔK(a; L) = L·f(a) (SPEC §7), so the Paris rate under load L
is (L/L_ref)^m times the rate under the creation load L_ref, and a block of n
cycles is, per particle, n·Σ_j s_j (L_j/L_ref)^{m_i} cycles at the creation
load (:func:`equivalent_load_factor`).  The hitting times and the propagation
through a load history build on that identity
(:mod:`app.estimation.rul.under_duty`, :mod:`app.estimation.load_history`).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from typing import Any, Literal, get_args

import numpy as np
from numpy.typing import ArrayLike

from app.estimation.arrays import Array
from app.estimation.geometry import N_PER_MN
from app.estimation.paris import ParisModel

#: The two ways a load range is given (SPEC §3, §7).
LoadKind = Literal["delta_sigma_mpa", "delta_p_n"]
LOAD_KINDS: tuple[str, ...] = get_args(LoadKind)
#: The load kinds each geometry takes (``mt`` either, as at creation: ΔP = Δσ·B·W).
GEOMETRY_LOAD_KINDS: dict[str, tuple[str, ...]] = {
    "infinite_plate": ("delta_sigma_mpa",),
    "ct": ("delta_p_n",),
    "mt": ("delta_p_n", "delta_sigma_mpa"),
}
#: Most blocks a duty may have (SPEC §7.4): the hitting-time walk loops over them.
MAX_DUTY_BLOCKS = 1000
#: Most loads one spectrum block may mix (SPEC §7.2): each costs one power per particle.
MAX_SPECTRUM_LOADS = 100
#: Tolerance on a spectrum's shares summing to 1 (SPEC §7.2).
SHARE_TOLERANCE = 1e-9


def _number(value: Any, what: str) -> float:
    """``value`` as a float: an int or float (not a bool, not a string), else ValueError naming ``what``."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.integer, np.floating)):
        raise ValueError(f"{what} must be a number, got {value!r}")
    return float(value)


def _positive(value: Any, what: str) -> float:
    """A finite number > 0, else ValueError naming ``what``."""
    x = _number(value, what)
    if not (math.isfinite(x) and x > 0.0):
        raise ValueError(f"{what} must be a positive finite number, got {value!r}")
    return x


@dataclass(frozen=True)
class DutyBlock:
    """One block of a duty (SPEC §7.4): ``cycles`` at one ``load`` or at a ``spectrum``.

    ``cycles`` is > 0, or None for an open-ended block (only the last one of a duty).
    Give exactly one of ``load`` (a load range > 0) and ``spectrum``, a sequence of
    ``(share, load)`` with shares > 0 summing to 1 (within 1e-9) and loads > 0
    (SPEC §7.2).  Loads are in the unit of the duty's :data:`LoadKind`.
    """

    cycles: float | None
    load: float | None = None
    spectrum: tuple[tuple[float, float], ...] | None = None

    def __post_init__(self) -> None:
        if self.cycles is not None:
            object.__setattr__(self, "cycles", _positive(self.cycles, "cycles"))
        if (self.load is None) == (self.spectrum is None):
            raise ValueError("give exactly one of load or spectrum")
        if self.load is not None:
            object.__setattr__(self, "load", _positive(self.load, "load"))
            return
        entries = tuple(self.spectrum or ())
        if not entries:
            raise ValueError("spectrum must have at least one (share, load) entry")
        if len(entries) > MAX_SPECTRUM_LOADS:
            raise ValueError(f"spectrum has {len(entries)} entries; at most {MAX_SPECTRUM_LOADS} loads per block")
        checked = []
        for j, entry in enumerate(entries):
            if not (isinstance(entry, Sequence) and len(entry) == 2):
                raise ValueError(f"spectrum[{j}] must be a (share, load) pair, got {entry!r}")
            checked.append((_positive(entry[0], f"spectrum[{j}].share"), _positive(entry[1], f"spectrum[{j}].load")))
        total = math.fsum(s for s, _ in checked)
        if abs(total - 1.0) > SHARE_TOLERANCE:
            raise ValueError(f"spectrum shares must sum to 1 (within {SHARE_TOLERANCE:g}), got {total!r}")
        object.__setattr__(self, "spectrum", tuple(checked))

    @property
    def shares_and_loads(self) -> tuple[tuple[float, float], ...]:
        """The block as ``(share, load)`` pairs: ``((1.0, load),)`` for a single load."""
        if self.spectrum is not None:
            return self.spectrum
        return ((1.0, float(self.load)),)  # type: ignore[arg-type]

    @property
    def max_load(self) -> float:
        """The block's largest load: the one its toughness failure is judged at (SPEC §7.2)."""
        return max(load for _, load in self.shares_and_loads)


@dataclass(frozen=True)
class Duty:
    """A future duty (SPEC §7.4): at most :data:`MAX_DUTY_BLOCKS` blocks, loads of one ``kind``.

    Every block but the last has a cycle count; the last may be open-ended
    (``cycles=None``, run until failure).  A duty whose last block is finite ends:
    a particle that has not failed by then is censored (+inf).
    """

    blocks: tuple[DutyBlock, ...]
    kind: LoadKind

    def __post_init__(self) -> None:
        if self.kind not in LOAD_KINDS:
            raise ValueError(f"the load kind must be one of {', '.join(LOAD_KINDS)}, got {self.kind!r}")
        blocks = tuple(self.blocks)
        if not blocks:
            raise ValueError("a duty needs at least one block")
        if len(blocks) > MAX_DUTY_BLOCKS:
            raise ValueError(f"a duty has at most {MAX_DUTY_BLOCKS} blocks, got {len(blocks)}")
        for i, block in enumerate(blocks):
            if not isinstance(block, DutyBlock):
                raise ValueError(f"duty[{i}] must be a DutyBlock, got {type(block).__name__}")
            if block.cycles is None and i < len(blocks) - 1:
                raise ValueError(f"duty[{i}].cycles is missing: only the last block may be open-ended")
        object.__setattr__(self, "blocks", blocks)

    @classmethod
    def constant(cls, load: float, kind: LoadKind) -> "Duty":
        """One open-ended block at ``load``: the default duty, the latest load until failure (SPEC §7.4)."""
        return cls((DutyBlock(None, load=load),), kind)

    @property
    def open_ended(self) -> bool:
        """True when the last block runs until failure (no particle is censored by the duty's end)."""
        return self.blocks[-1].cycles is None

    @property
    def total_cycles(self) -> float:
        """Cycles the duty covers: +inf when open-ended."""
        if self.open_ended:
            return math.inf
        return math.fsum(float(b.cycles) for b in self.blocks)  # type: ignore[arg-type]

    @classmethod
    def from_dicts(cls, items: Any, geometry_type: str) -> "Duty":
        """A duty from its JSON form (SPEC §7.4), checked against the geometry's load kinds.

        Each block is ``{"cycles": n, "load": {"delta_sigma_mpa": x}}`` or
        ``{"cycles": n, "spectrum": [{"share": s, "load": {...}}, ...]}``; ``cycles``
        may be null or absent in the last block.  Every load of a duty has the same
        kind, one the geometry takes (:data:`GEOMETRY_LOAD_KINDS`).  ValueError
        naming the place (``duty[i].spectrum[j].load``) otherwise.
        """
        allowed = GEOMETRY_LOAD_KINDS.get(geometry_type)
        if allowed is None:
            raise ValueError(f"unknown geometry {geometry_type!r}")
        if isinstance(items, (str, bytes, Mapping)) or not isinstance(items, Sequence):
            raise ValueError("a duty must be a list of blocks")
        if len(items) > MAX_DUTY_BLOCKS:
            raise ValueError(f"a duty has at most {MAX_DUTY_BLOCKS} blocks, got {len(items)}")
        kinds: list[str] = []
        blocks = []
        for i, item in enumerate(items):
            where = f"duty[{i}]"
            if not isinstance(item, Mapping):
                raise ValueError(f"{where} must be an object with cycles and load or spectrum")
            unknown = sorted(set(item) - {"cycles", "load", "spectrum"})
            if unknown:
                raise ValueError(f"{where} has unknown field(s) {', '.join(map(str, unknown))}")
            load = spectrum = None
            if "load" in item:
                load = _load_from_dict(item["load"], f"{where}.load", geometry_type, allowed, kinds)
            if "spectrum" in item:
                spectrum = _spectrum_from_dicts(item["spectrum"], f"{where}.spectrum", geometry_type, allowed, kinds)
            try:
                blocks.append(DutyBlock(item.get("cycles"), load=load, spectrum=spectrum))
            except ValueError as exc:
                raise ValueError(f"{where}: {exc}") from None
        if not blocks:
            raise ValueError("a duty needs at least one block")
        return cls(tuple(blocks), kinds[0])  # type: ignore[arg-type]

    def as_dicts(self) -> list[dict[str, Any]]:
        """The JSON form :meth:`from_dicts` reads (an open-ended block has ``"cycles": None``)."""
        out: list[dict[str, Any]] = []
        for b in self.blocks:
            if b.spectrum is not None:
                out.append({"cycles": b.cycles,
                            "spectrum": [{"share": s, "load": {self.kind: x}} for s, x in b.spectrum]})
            else:
                out.append({"cycles": b.cycles, "load": {self.kind: b.load}})
        return out


def _load_from_dict(value: Any, where: str, geometry_type: str, allowed: tuple[str, ...], kinds: list[str]) -> float:
    """The number of a ``{"<kind>": x}`` load; its kind must fit the geometry and the duty's first load."""
    if not isinstance(value, Mapping) or len(value) != 1:
        raise ValueError(f"{where} must be an object with exactly one of {', '.join(LOAD_KINDS)}")
    ((kind, x),) = value.items()
    if kind not in LOAD_KINDS:
        raise ValueError(f"{where} has unknown load kind {kind!r}; give one of {', '.join(LOAD_KINDS)}")
    if kind not in allowed:
        raise ValueError(f"{where}.{kind} does not fit geometry {geometry_type!r}, which takes its load as "
                         f"{' or '.join(allowed)}")
    if kinds and kind != kinds[0]:
        raise ValueError(f"{where}.{kind}: every load of a duty has the same kind, and the first is {kinds[0]}")
    kinds.append(kind)
    return _positive(x, f"{where}.{kind}")


def _spectrum_from_dicts(value: Any, where: str, geometry_type: str, allowed: tuple[str, ...],
                         kinds: list[str]) -> tuple[tuple[float, float], ...]:
    if isinstance(value, (str, bytes, Mapping)) or not isinstance(value, Sequence):
        raise ValueError(f"{where} must be a list of {{share, load}} entries")
    if len(value) > MAX_SPECTRUM_LOADS:
        raise ValueError(f"{where} has {len(value)} entries; at most {MAX_SPECTRUM_LOADS} loads per block")
    out = []
    for j, entry in enumerate(value):
        here = f"{where}[{j}]"
        if not isinstance(entry, Mapping) or set(entry) != {"share", "load"}:
            raise ValueError(f"{here} must be an object with exactly share and load")
        share = _positive(entry["share"], f"{here}.share")
        out.append((share, _load_from_dict(entry["load"], f"{here}.load", geometry_type, allowed, kinds)))
    return tuple(out)


def equivalent_load_factor(block: DutyBlock, m: ArrayLike, load_ref: float) -> Array:
    """Per particle, Σ_j s_j (L_j/L_ref)^{m_i}: the block's rate multiplier (SPEC §7.2).

    It is (L_eq,i/L_ref)^{m_i} with the particle's own Paris-equivalent load; a block
    of n cycles is n times it cycles at the reference load ``load_ref`` (same unit as
    the block's loads).  A single load, and a one-share spectrum, give (L/L_ref)^m
    bit for bit; a block at the reference load gives exactly 1.
    """
    ref = _positive(load_ref, "load_ref")
    mm = np.asarray(m, dtype=float)
    (share, load), *rest = block.shares_and_loads
    with np.errstate(over="ignore", under="ignore"):
        total = _share_term(share, load / ref, mm)
        for share, load in rest:
            total += _share_term(share, load / ref, mm)
    return total


def _share_term(share: float, ratio: float, m: Array) -> Array:
    """s·(L/L_ref)^m per particle; the power alone for a share of 1 (bit-identical to a single load)."""
    term = np.power(ratio, m)
    if share != 1.0:
        term *= share
    return term


def reference_load(model: ParisModel, kind: str) -> float:
    """The creation load L_ref of ``model`` in the unit of ``kind`` (SPEC §7: it holds until the first record).

    The creation load's own number when ``kind`` is the one it was given in (so a duty at the
    creation load runs at a factor of exactly 1); for ``mt`` the other kind through ΔP = Δσ·B·W.
    """
    geometry = model.geometry
    allowed = GEOMETRY_LOAD_KINDS.get(geometry.kind, ())
    if kind not in allowed:
        raise ValueError(f"load kind {kind!r} does not fit geometry {geometry.kind!r}, which takes "
                         f"{' or '.join(allowed)}")
    given = getattr(model.cfg.load, kind, None)
    if given is not None:
        return float(given)
    delta_p, thickness, width = geometry.delta_p_mn, geometry.thickness_m, geometry.width_m
    if delta_p is None or thickness is None or width is None:
        raise ValueError(f"geometry {geometry.kind!r} has no force range to convert to {kind}")
    if kind == "delta_p_n":  # an mt created with a stress range
        return delta_p * N_PER_MN
    return delta_p / (thickness * width)


def load_ratio(model: ParisModel, kind: str, value: float) -> float:
    """``value`` (a load of ``kind``) as the ratio L/L_ref to the creation load (SPEC §7.1).

    Exactly 1.0 for the creation load's own number in its own kind, so a usage report at the
    creation load leaves the transition on its constant-load path.  ValueError for a kind the
    geometry does not take or a load that is not positive and finite.
    """
    x = _positive(value, kind)
    ref = reference_load(model, kind)
    return 1.0 if x == ref else x / ref
