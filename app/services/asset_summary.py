"""The ranking figures of every asset of a tenant, for the overview (``GET /v1/assets/summary``).

An asset's figures are read from its sessions as the alert evaluator reads them (one quadrature RUL
distribution per component, under its default duty, no horizon: app.services.alert_evaluator
``Values``), and the asset's as the RUL read gives them (app.services.readouts ``asset_rul``: the
component's own distribution, or the series system of several drawn with the same generator), so
the summary's quantiles and probabilities are those of ``GET /v1/assets/{id}/rul``:

* ``rul_q05_cycles`` and ``rul_median_cycles``: the system RUL's 5 % and 50 % quantiles (null when
  that quantile never fails: the crack does not reach its critical length);
* ``failure_probability``: P(RUL ≤ ``horizon_cycles``) of the system;
* ``driving_component``: the component of smallest RUL 5 % quantile, and ``crack_ratio`` its
  posterior-mean crack over its critical crack length.

The asset's labels narrow the rows (``label``: every one of them, ``exclude_label``: none of them;
``test-record`` marks a run-to-failure test record): the ranking, the default horizon and the share
of saturated rows are of the assets kept, and ``excluded`` counts the others.

Each asset's figures come from :mod:`app.services.asset_figures`, which computes, keeps and stores
them.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from sqlalchemy import select
from sqlalchemy.orm import Session

from app.db.models import Asset, Component
from app.services.asset_figures import FIGURES, STORER, AssetFigures, asset_figures, stored_figures
from app.services.errors import Invalid

#: the horizon (cycles) the summary uses when it is asked for none and no asset has a finite RUL median
FALLBACK_HORIZON = 100_000.0
#: a failure probability at most this far from 0 or 1 reads "0.0 %" or "100.0 %": it says nothing
SATURATED_WITHIN = 0.001


def nice_horizon(cycles: float) -> float:
    """``cycles`` to two significant digits (23,456 → 23,000), at least one cycle."""
    if not cycles > 1:
        return 1.0
    magnitude = 10 ** (math.floor(math.log10(cycles)) - 1)
    return float(max(1.0, round(cycles / magnitude) * magnitude))


@dataclass(frozen=True)
class Row:
    asset_id: str
    name: str
    system_id: str | None
    fleet: str | None
    figures: AssetFigures
    #: each component's unit and fleet label (the effective one: its own, else the asset's)
    labels: dict[str, tuple[str | None, str | None]]
    #: the asset's own labels, sorted
    tags: tuple[str, ...] = ()

    @property
    def sort_key(self) -> tuple[int, int, float, str, str]:
        f = self.figures
        return (0 if f.inspected else 1, 0 if f.rul_q05 is not None else 1,
                f.rul_q05 if f.rul_q05 is not None else 0.0, self.name, self.asset_id)


def default_horizon(rows: Sequence[Row]) -> float:
    """The median over the inspected assets of their RUL median, to two significant digits (the
    :data:`FALLBACK_HORIZON` when none has a finite one): about half the fleet fails within it, so the
    failure probabilities spread rather than all read 0 or 100 %."""
    medians = [r.figures.rul_median for r in rows if r.figures.inspected and r.figures.rul_median is not None]
    if not medians:
        return FALLBACK_HORIZON
    return nice_horizon(float(np.median(medians)))


def kept_by(tags: Sequence[str], label: Sequence[str], exclude_label: Sequence[str]) -> bool:
    """Whether an asset of labels ``tags`` carries every one of ``label`` and none of ``exclude_label``."""
    return set(label) <= set(tags) and not set(exclude_label) & set(tags)


def summary(db: Session, tenant: str, horizon: float | None, limit: int, offset: int,
            label: Sequence[str] = (), exclude_label: Sequence[str] = ()) -> dict[str, Any]:
    """The tenant's assets ranked by RUL 5 % quantile, paged, with each one's figures, those the label
    filters keep (module docstring)."""
    both = sorted(set(label) & set(exclude_label))
    if both:
        raise Invalid.at(["query", "exclude_label"], f"label {both[0]!r} is both asked for and excluded")
    every = db.execute(select(Asset.id, Asset.name, Asset.version, Asset.seed, Asset.system_id, Asset.fleet,
                                   Asset.labels).where(Asset.tenant == tenant)).all()
    heads = [h for h in every if kept_by(h[6] or (), label, exclude_label)]
    labels: dict[str, dict[str, tuple[str | None, str | None]]] = {}
    for aid, cid, unit, fleet_label in db.execute(
            select(Component.asset_id, Component.id, Component.unit_id, Component.fleet)
            .join(Asset, Asset.id == Component.asset_id).where(Asset.tenant == tenant)):
        labels.setdefault(aid, {})[cid] = (unit, fleet_label)
    kept = {h[0]: FIGURES.get(h[0], tenant, int(h[2])) for h in heads}
    missing = [aid for aid, f in kept.items() if f is None]
    stored = stored_figures(db, tenant, missing) if missing else {}
    rows, computed = [], []
    for aid, name, version, seed, system_id, fleet, tags in heads:
        figures = kept[aid]
        if figures is None and aid in stored and stored[aid].version == int(version):
            figures = stored[aid]  # kept across a restart: no restore, no RUL
            FIGURES.put(aid, tenant, figures)
        if figures is None:
            figures = asset_figures(db, tenant, aid, int(version), int(seed))
            if figures is not None:
                computed.append((aid, figures))
        if figures is not None:
            rows.append(Row(aid, name, system_id, fleet, figures, labels.get(aid, {}), tuple(sorted(tags or ()))))
    if computed:
        STORER.submit(db.get_bind(), computed)  # type: ignore[arg-type]
    rows.sort(key=lambda r: r.sort_key)
    chosen = horizon if horizon is not None else default_horizon(rows)
    probabilities = [r.figures.failure_probability(chosen) for r in rows]
    saturated = sum(1 for p in probabilities if p <= SATURATED_WITHIN or p >= 1 - SATURATED_WITHIN)
    medians = [r.figures.rul_median for r in rows if r.figures.inspected and r.figures.rul_median is not None]
    items = [_item(r, p) for r, p in zip(rows[offset:offset + limit], probabilities[offset:offset + limit],
                                         strict=True)]
    return {"items": items, "total": len(rows), "excluded": len(every) - len(heads), "horizon_cycles": chosen,
            "horizon_default": horizon is None,
            "median_rul_cycles": float(np.median(medians)) if medians else None,
            "saturated_fraction": saturated / len(rows) if rows else 0.0}


def _item(r: Row, p: float) -> dict[str, Any]:
    f = r.figures
    drive = f.driving
    return {
        "asset_id": r.asset_id, "name": r.name, "rul_q05_cycles": f.rul_q05, "rul_median_cycles": f.rul_median,
        "failure_probability": p, "driving_component": drive.id, "crack_ratio": drive.crack_ratio,
        "inspected": f.inspected, "rul_q95_cycles": f.rul_q95, "version": f.version, "system_id": r.system_id,
        "fleet": r.fleet, "labels": list(r.tags), "as_of_cycles": max(c.as_of_cycles for c in f.components),
        "components": [{"id": c.id, "unit_id": r.labels.get(c.id, (None, None))[0],
                        "fleet": r.labels.get(c.id, (None, None))[1], "rul_q05_cycles": c.rul_q05,
                        "rul_median_cycles": c.rul_median, "crack_m": c.crack_m, "critical_crack_m": c.critical_crack_m,
                        "crack_ratio": c.crack_ratio, "inspected": c.inspected} for c in f.components],
    }
