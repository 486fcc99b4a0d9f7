"""Online re-identification: bound components take a revision's or a rebinding's allocation (SPEC §8.1).

When a FRAM system gets a new revision, every asset bound to it computes again what creation
would give its components under the new coupling losses (app.services.allocation): the
coupling-aware particle count and disturbance scale of each component bound to a unit. A
component whose settings change gets a *reconfiguration* record in its log, at its clock
(``as_of_cycles``): the session resamples to the new count and takes the new scale from there
on (app.estimation.lifecycle). The record, the component's new settings and its snapshot are
written in the revision's own transaction, for every bound asset at once, each under its
version check: either the revision and all its records are stored, or none is.

A component with an explicit ``estimator.n_particles`` keeps it (its disturbance scale, the
base σ_u the coupling scales, follows the revision as at creation). A component whose unit
the revision removes keeps its last settings and is flagged ``unit_removed``. Quotas and
particle limits apply to the new counts: a revision that would exceed them is a 422 naming
the component, and nothing changes. A rebinding (``PATCH`` of a component's ``unit_id``) is the
same computation for one asset, through the write unit.
"""

from __future__ import annotations

from collections.abc import Callable, Generator, Mapping, Sequence
from contextlib import ExitStack
from dataclasses import dataclass
from typing import Any

from sqlalchemy import select, text
from sqlalchemy.engine import Dialect, Engine
from sqlalchemy.orm import Session

from app.config import get_settings
from app.db import asset_reads
from app.db.asset_writes import AssetWrites, Rows, Write, snapshot_rows, statements
from app.db.asset_writes import write as write_asset
from app.db.driver import driver_cursor
from app.db.models import Asset, utcnow
from app.db.session import write_turn
from app.estimation import Estimator
from app.services import session_store, write_unit
from app.services.allocation import coupled_settings
from app.services.errors import Conflict, Invalid, NotFound
from app.services.locks import ASSET_LOCKS, COMPUTE_TURN
from app.services.participants import Step
from app.services.quotas import QuotaExceeded, tenant_usage
from app.services.rebuild import snapshot_of
from app.services.tenancy import owned
from app.services.write_unit import Applied, Start


@dataclass
class ComponentPlan:
    """What a revision or rebinding does to one component."""

    asset_id: str
    component: str
    unit_id: str | None
    before: tuple[int, float]
    after: tuple[int, float]
    #: an explicit estimator.n_particles won over the allocation
    kept: bool
    unit_removed: bool
    #: the stored configuration row (its ``initial`` and flags)
    row: Any

    @property
    def reconfigures(self) -> bool:
        return self.after != self.before

    @property
    def changes_row(self) -> bool:
        return self.reconfigures or self.unit_removed != bool(self.row.unit_removed) or self.unit_id != self.row.unit_id

    def public(self) -> dict[str, Any]:
        return {"asset_id": self.asset_id, "component": self.component, "unit_id": self.unit_id,
                "n_particles": {"before": self.before[0], "after": self.after[0]},
                "disturbance_scale": {"before": self.before[1], "after": self.after[1]},
                "kept": self.kept, "unit_removed": self.unit_removed}


def plan_asset(asset_id: str, budget: int | None, components: Sequence[Any], sessions: Mapping[str, Estimator],
               losses: Mapping[str, float], units: Mapping[str, str | None]) -> list[ComponentPlan]:
    """Each bound component's plan under ``losses`` (the system's units and their coupling losses), with
    ``units`` the component → unit binding after the change. Raises Invalid for two coupling-aware
    components on one unit or a budget below the allocation's minimum."""
    coupled: dict[str, str] = {}
    for c in components:
        unit = units.get(c.id)
        if unit is not None and unit in losses and c.method == "coupling_aware":
            if unit in coupled.values():
                raise Invalid.at(["body", "unit_id"], f"asset {asset_id!r}: two coupling-aware components would be "
                                                      f"bound to unit {unit!r}")
            coupled[c.id] = unit
    settings: dict[str, tuple[int, float]] = {}
    if coupled:
        by_id = {c.id: c for c in components}
        try:
            settings = coupled_settings(coupled, losses, budget,
                                        {cid: by_id[cid].estimator.get("n_particles") for cid in coupled},
                                        {cid: by_id[cid].estimator.get("disturbance_scale") for cid in coupled})
        except ValueError as exc:
            raise Invalid.at(["body"], f"asset {asset_id!r}: {exc}") from None
    plans = []
    for c in components:
        unit = units.get(c.id)
        if unit is None and c.unit_id is None:
            continue
        est = sessions[c.id]
        before = (est.n_particles, float(est.disturbance_scale))
        removed = unit is not None and unit not in losses
        after = settings.get(c.id, before)
        plans.append(ComponentPlan(asset_id, c.id, unit, before, after, c.estimator.get("n_particles") is not None,
                                   removed, c))
    return plans


def check_limits(plans: Sequence[ComponentPlan], sessions: Mapping[str, Estimator]) -> None:
    """422 naming the component whose new count passes a particle or work limit (docs/security.md);
    ``plans`` are one asset's, ``sessions`` its sessions before them."""
    settings = get_settings()
    for p in plans:
        n = p.after[0]
        if n <= p.before[0]:  # a count that does not grow passes no limit it did not pass before
            continue
        where = f"asset {p.asset_id!r} component {p.component!r}"
        if n > settings.max_particles_per_component:
            raise Invalid.at(["body"], f"{where}: {n:,} particles would exceed the limit of "
                                       f"{settings.max_particles_per_component:,} per component "
                                       "(MAX_PARTICLES_PER_COMPONENT)")
        woa = sessions[p.component].estimator_cfg.woa
        if sessions[p.component].estimator_cfg.method == "coupling_aware":
            evaluations = woa.iterations * woa.window * n
            if evaluations > settings.max_woa_evaluations:
                raise Invalid.at(["body"], f"{where}: {evaluations:,} WOA evaluations per reading would exceed "
                                           f"the limit of {settings.max_woa_evaluations:,} (MAX_WOA_EVALUATIONS)")
    delta = sum(p.after[0] - p.before[0] for p in plans)
    if plans and delta > 0:  # one asset's plans: its total after them
        total = sum(est.n_particles for est in sessions.values()) + delta
        if total > settings.max_particles_per_asset:
            raise Invalid.at(["body"], f"asset {plans[0].asset_id!r}: {total:,} particles in all would exceed the "
                                       f"limit of {settings.max_particles_per_asset:,} per asset "
                                       "(MAX_PARTICLES_PER_ASSET)")


def apply_plans(plans: Sequence[ComponentPlan], sessions: Mapping[str, Estimator],
                after_cycles: Mapping[str, float | None]) -> None:
    """Reconfigure each planned session in memory (in its compute turn)."""
    for p in plans:
        if p.reconfigures:
            with COMPUTE_TURN:
                sessions[p.component].reconfigure(n_particles=p.after[0], disturbance_scale=p.after[1],
                                                   after_cycles=after_cycles[p.component])


def plan_writes(dialect: Dialect, plans: Sequence[ComponentPlan], sessions: Mapping[str, Estimator],
                after_cycles: Mapping[str, float | None], cause: dict[str, Any]) -> list[Write]:
    """The life records and component rows of one asset's applied plans (its snapshots apart)."""
    sql, now = statements(dialect), utcnow()
    records, rows = [], []
    for p in plans:
        if not p.changes_row:
            continue
        est, row = sessions[p.component], p.row
        if p.reconfigures:
            records.append({"asset_id": p.asset_id, "component_id": p.component, "kind": "reconfiguration",
                            "cycles": est.as_of_cycles, "after_cycles": after_cycles[p.component], "life": est.life,
                            "details": {"n_particles": {"before": p.before[0], "after": p.after[0]},
                                        "disturbance_scale": {"before": p.before[1], "after": p.after[1]},
                                        "unit_id": p.unit_id, **cause},
                            "created_at": now})
        initial = row.initial
        if initial is None and (p.reconfigures or p.unit_id != row.unit_id):
            initial = {"n_particles": int(row.n_particles), "disturbance_scale": float(row.disturbance_scale),
                       "unit_id": row.unit_id}
        rows.append({"b_asset": p.asset_id, "b_id": p.component, "b_n": p.after[0], "b_scale": p.after[1],
                     "b_unit": p.unit_id, "b_initial": initial, "b_removed": p.unit_removed})
    writes: list[Write] = []
    if records:
        writes.append(Rows.of(sql.insert_life_records, records))
    if rows:
        writes.append(Rows.of(sql.update_component_settings, rows))
    return writes


# ------------------------------------------------------------------ revisions
def bound_assets(db: Session, tenant: str, system_id: str) -> list[str]:
    """The tenant's assets bound to the system, in a fixed order (their locks are taken in it)."""
    return sorted(db.scalars(select(Asset.id).where(Asset.tenant == tenant, Asset.system_id == system_id)).all())


def revise(db: Session, tenant: str, system_id: str, store: Callable[[Callable[..., Any]], Any]) -> Any:
    """Store a revision with ``store(hook)`` (app.services.systems.revise_system with ``on_revision=hook``)
    and re-identify every bound component in its transaction; what ``store`` answers.

    The bound assets' locks and the write turn are held from the read of their sessions to the
    commit; afterwards their cached sessions are dropped, so the next request reads what was stored.
    """
    asset_ids = bound_assets(db, tenant, system_id)
    db.rollback()  # the read above ends; the revision's transaction starts under the locks
    with ExitStack() as stack:
        for aid in asset_ids:
            stack.enter_context(ASSET_LOCKS.hold(aid))
        stack.enter_context(write_turn(db.get_bind()))
        try:
            return store(lambda s, row, before, after: reidentify(s, tenant, asset_ids, after, row.id, row.revision))
        finally:
            cache = session_store.session_cache()
            for aid in asset_ids:
                cache.drop(aid)


def reidentify(db: Session, tenant: str, asset_ids: Sequence[str], coupling: Mapping[str, Any],
               system_id: str, revision: int | None) -> list[dict]:
    """In the revision's transaction: every bound asset's components reconfigured to ``coupling``'s losses,
    their records, settings and snapshots written under each asset's version check. The plans, as the
    answer's ``reidentified``."""
    if bound_assets(db, tenant, system_id) != list(asset_ids):
        raise Conflict(f"an asset was bound to system {system_id!r} or left it while the revision was being "
                       "stored; retry the revision")
    conn = db.connection()
    dialect = conn.dialect
    losses = {u["id"]: float(u["coupling_loss"]) for u in coupling["units"]}
    all_plans: list[ComponentPlan] = []
    staged = []
    for aid in asset_ids:
        version, sessions, retracted = session_store.load(conn, tenant, aid, lock_row=True)
        components = asset_reads.components(conn, aid)
        budget = asset_reads.budget(conn, aid).particle_budget
        plans = plan_asset(aid, budget, components, sessions, losses, {c.id: c.unit_id for c in components})
        check_limits(plans, sessions)
        all_plans += plans
        staged.append((aid, version, retracted, sessions, plans))
    _within_quota(db, tenant, all_plans)
    for aid, version, retracted, sessions, plans in staged:
        if not any(p.changes_row for p in plans):
            continue
        after = {p.component: asset_reads.last_reading_cycles(conn, aid, p.component) for p in plans}
        apply_plans(plans, sessions, after)
        cause = {"cause": "revision", "system_id": system_id, "revision": revision}
        writes = plan_writes(dialect, plans, sessions, after, cause)
        head = asset_reads.last_seq(conn, aid)
        with COMPUTE_TURN:
            snaps = [snapshot_of(p.component, sessions[p.component], head) for p in plans if p.reconfigures]
        if snaps:
            writes += snapshot_rows(dialect, aid, snaps)
        plan = AssetWrites.prepare(dialect, aid, version, retracted, writes)
        if not write_asset(driver_cursor(conn), plan):
            raise Conflict(f"asset {aid!r} was written meanwhile; retry the revision")
    return [p.public() for p in all_plans]


def _within_quota(db: Session, tenant: str, plans: Sequence[ComponentPlan]) -> None:
    """422 naming the quota when the new counts would take the tenant past its particle quota."""
    quota = get_settings().quota_for(tenant)
    delta = sum(p.after[0] - p.before[0] for p in plans)
    if quota is None or quota.particles is None or delta <= 0:
        return
    if db.get_bind().dialect.name == "postgresql":
        db.execute(text("SELECT pg_advisory_xact_lock(hashtextextended(:key, 0))"),
                        {"key": f"resonance-quota:{tenant}"})
    _, particles = tenant_usage(db, tenant)
    if particles + delta > quota.particles:
        grown = max(plans, key=lambda p: p.after[0] - p.before[0])
        raise QuotaExceeded.at(["body"], f"the new particle counts (+{delta:,}, most for asset {grown.asset_id!r} "
                                         f"component {grown.component!r}) would bring tenant {tenant!r} to "
                                         f"{particles + delta:,}, over its quota (TENANT_QUOTAS particles) of "
                                         f"{quota.particles:,}")


# ------------------------------------------------------------------ rebinding
def rebind(engine: Engine, tenant: str, asset_id: str, component_id: str, unit_id: str | None,
           system_id: str | None = None) -> dict[str, Any]:
    """Bind the component to another unit of its asset's system (None: to none), or with ``system_id`` move
    the asset to another system, and re-identify the asset's components (SPEC §8.1), through the write
    unit. The plans and the component's state."""
    result: dict[str, Any] = write_unit.run(engine, tenant, asset_id, Rebinding(component_id, unit_id, system_id))
    return result


@dataclass
class Rebinding:
    component_id: str
    unit_id: str | None
    system_id: str | None = None
    reads_sessions = True

    def from_cache(self, sessions: dict[str, Estimator]) -> bool:
        return False

    def prepare(self, start: Start) -> None:
        conn = start.conn
        if conn is None:
            raise RuntimeError("a rebinding reads the asset and never starts from the cache")
        cid = self.component_id
        if cid not in start.sessions:
            raise NotFound(f"asset {start.asset_id!r} has no component {cid!r}")
        head = asset_reads.budget(conn, start.asset_id)
        components = asset_reads.components(conn, start.asset_id)
        system_id = head.system_id
        self._moves = self.system_id is not None and self.system_id != head.system_id
        if self._moves:
            system_id = self.system_id
            others = [c.id for c in components if c.id != cid and c.unit_id is not None]
            if others:
                raise Conflict(f"components {', '.join(others)} of asset {start.asset_id!r} are bound to units of "
                               f"system {head.system_id}; an asset has one system: unbind them first",
                               errors=[{"loc": ["body", "system_id"], "msg": "other components are bound"}])
        losses: dict[str, float] = {}
        revision = None
        if system_id is not None:
            system = owned(asset_reads.system_coupling(conn, system_id), start.tenant)
            if system is None:
                raise Invalid.at(["body", "system_id"], f"system {system_id!r} does not exist")
            losses = {u["id"]: float(u["coupling_loss"]) for u in system.coupling["units"]}
            revision = system.revision
        if self.unit_id is not None:
            if system_id is None:
                raise Invalid.at(["body", "unit_id"], "unit_id needs the asset to name a system_id")
            if self.unit_id not in losses:
                raise Invalid.at(["body", "unit_id"], f"unit {self.unit_id!r} is not a unit of system {system_id}")
        self._system_id = system_id
        units = {c.id: c.unit_id for c in components}
        units[cid] = self.unit_id
        plans = plan_asset(start.asset_id, head.particle_budget, components, start.sessions, losses, units)
        if not any(p.component == cid for p in plans):  # unbound before and after: nothing to do
            plans.append(ComponentPlan(start.asset_id, cid, None, (start.sessions[cid].n_particles,
                                                                   start.sessions[cid].disturbance_scale),
                                       (start.sessions[cid].n_particles, start.sessions[cid].disturbance_scale),
                                       False, False, next(c for c in components if c.id == cid)))
        check_limits(plans, start.sessions)
        self._plans = plans
        self._after = {p.component: asset_reads.last_reading_cycles(conn, start.asset_id, p.component) for p in plans}
        self._cause = {"cause": "rebinding", "system_id": system_id, "revision": revision}
        self._head = asset_reads.last_seq(conn, start.asset_id)
        return None

    def steps(self, start: Start) -> Generator[Step, None, None]:
        apply_plans(self._plans, start.sessions, self._after)
        yield from ()

    def applied(self, start: Start) -> Applied:
        writes = plan_writes(start.engine.dialect, self._plans, start.sessions, self._after, self._cause)
        if self._moves:
            writes.append(Rows.of(statements(start.engine.dialect).update_asset_system,
                                  [{"b_asset": start.asset_id, "b_system": self._system_id}]))
        rebuilt = {p.component: start.sessions[p.component] for p in self._plans if p.reconfigures}
        result = {"reidentified": [p.public() for p in self._plans],
                  "state": {"id": self.component_id, **start.sessions[self.component_id].state()}}
        if not writes:
            return Applied(result)
        # a binding changed without a new setting stores its rows alone, no snapshot
        return Applied(result, log=writes, rebuilt=rebuilt, retracted=start.retracted, head=self._head)

    def committed(self, result: dict[str, Any]) -> None:
        pass
