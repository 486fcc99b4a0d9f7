"""What the dashboard reads of the database (docs/ui.md): a system page's revision, an asset's duty and
lives, and the marks its event streams watch. Each function reads in a session of its own and returns
plain data; :mod:`app.ui.routes` renders it. Every read is the tenant's (:mod:`app.services.tenancy`):
another tenant's id is answered as one that does not exist.
"""

from __future__ import annotations

from collections.abc import Callable, Hashable
from dataclasses import asdict, dataclass
from datetime import datetime
from typing import Any

from sqlalchemy import func, select
from sqlalchemy.orm import Session, defer

from app.db.models import Asset, LifeRecord, LoadRecord, System, SystemRevision
from app.db.session import get_sessionmaker
from app.services import bound_assets, fleets, outlook, session_store
from app.services import life_records as life_records_service
from app.services.assets import get_asset
from app.services.errors import NotFound
from app.services.locks import ASSET_LOCKS
from app.services.systems import get_system

#: (revision, created_at, summary) of one revision the picker lists
RevisionListed = tuple[int, datetime | None, str | None]


@dataclass(frozen=True)
class SystemPageData:
    """What a system page shows of one revision: the system's id as stored, its name and number, the
    revisions the picker lists (newest first) and how many there are, the assets bound to the system's
    units, and either the page content rendered before (``cached``) or what the page is rendered from
    (``definition`` onwards)."""

    system_id: str
    name: str
    number: int
    current: int
    listed: list[RevisionListed]
    total: int
    bound: list[dict[str, Any]]
    key: Hashable
    cached: str | None
    definition: dict[str, Any] | None = None
    coupling: dict[str, Any] | None = None
    graph: dict[str, Any] | None = None
    n_couplings: int = 0
    changes: dict[str, Any] | None = None
    next_changes: dict[str, Any] | None = None


def _listed_revisions(session: Session, row: System, shown: int, listed_up_to: int) -> tuple[list[RevisionListed], int]:
    """The revisions the picker lists (the latest ``listed_up_to``, and the shown one), newest first, and how
    many the system has; only their numbers, dates and summaries are read."""
    columns = (SystemRevision.revision, SystemRevision.created_at, SystemRevision.changes["summary"].as_string())
    where = SystemRevision.system_id == row.id
    found = list(session.execute(select(*columns).where(where).order_by(SystemRevision.revision.desc())
                                 .limit(listed_up_to)).all())
    if found and shown < found[-1][0]:
        found += session.execute(select(*columns).where(where, SystemRevision.revision == shown)).all()
    total = int(session.scalar(select(func.count()).select_from(SystemRevision).where(where)) or 0)
    listed: list[RevisionListed] = [(int(r), at, summary) for r, at, summary in found]
    if not any(revision == row.revision for revision, _, _ in listed):  # stored before its revisions were
        listed.insert(0, (row.revision, row.created_at, None))
        total += 1
    return listed, total


def system_page_data(tenant: str, system_id: str, revision: int | None, *, limits: tuple[int, int],
                     neighbours_up_to: int, listed_up_to: int,
                     rendered: Callable[[Hashable], str | None]) -> SystemPageData:
    """Revision ``revision`` (None: the current one) of the tenant's system as its page shows it;
    NotFound naming what is missing (``This system``, ``Revision n of this system``).

    ``rendered`` gives the content rendered before for a key (the system, the revision, the drawing
    ``limits`` and whether a later revision exists); the definition, indices and changes are read only
    when it gives none, and the network only when the revision is drawn (within ``limits``) or has at
    most ``neighbours_up_to`` couplings."""
    heavy = [defer(System.definition), defer(System.coupling), defer(System.graph)]
    with get_sessionmaker()() as session:
        try:
            row = get_system(session, tenant, system_id, heavy)
        except NotFound:
            raise NotFound("This system") from None
        current = row.revision
        number = current if revision is None else revision
        if number > current:
            raise NotFound(f"Revision {number} of this system")
        rev_options = [defer(SystemRevision.definition), defer(SystemRevision.coupling),
                       defer(SystemRevision.graph), defer(SystemRevision.changes)]
        stored = session.get(SystemRevision, (row.id, number), options=rev_options)
        if stored is None and number != current:
            raise NotFound(f"Revision {number} of this system")
        listed, total = _listed_revisions(session, row, number, listed_up_to)
        key = (row.id, number, limits, number < current)
        cached = rendered(key)
        source: System | SystemRevision = row if number == current or stored is None else stored
        name = row.name if source is row else str(session.scalar(
            select(SystemRevision.definition["name"].as_string()).where(
                SystemRevision.system_id == row.id, SystemRevision.revision == number)))
        bound = [asdict(b) for b in bound_assets.bound_components(session, tenant, row.id)]
        page = SystemPageData(system_id=row.id, name=name, number=number, current=current, listed=listed,
                              total=total, bound=bound, key=key, cached=cached)
        if cached is not None:
            return page
        drawn = source.n_units <= limits[0] and source.n_couplings <= limits[1]
        graph = source.graph if drawn or source.n_couplings <= neighbours_up_to else None
        following = (session.scalar(select(SystemRevision.changes).where(
            SystemRevision.system_id == row.id, SystemRevision.revision == number + 1))
            if number < current else None)
        return SystemPageData(system_id=row.id, name=name, number=number, current=current, listed=listed,
                              total=total, bound=bound, key=key, cached=None, definition=source.definition,
                              coupling=source.coupling, graph=graph, n_couplings=source.n_couplings,
                              changes=stored.changes if stored is not None else None, next_changes=following)


@dataclass(frozen=True)
class AssetDutyData:
    """An asset's duty and lives as its page shows them: each component's configuration, its count of load
    records and its latest ones, its lives (settings now and as created, life records) and its future."""

    components: list[tuple[str, dict[str, Any]]]
    records: dict[str, list[dict[str, Any]]]
    totals: dict[str, int]
    lives: dict[str, dict[str, Any]]
    outlooks: dict[str, Any]


def asset_duty_data(tenant: str, asset_id: str, listed_load_records: int) -> AssetDutyData | None:
    """The tenant's asset's duty and lives, read in one database transaction, or None when it has no such asset: its
    latest ``listed_load_records`` load records per component, its life records and each component's
    future (:func:`app.services.outlook.outlook`, from its session at the asset's stored version)."""
    with get_sessionmaker()() as db:
        try:
            asset = get_asset(db, tenant, asset_id)
        except NotFound:
            return None
        with ASSET_LOCKS.hold(asset_id):
            _, sessions, _ = session_store.load(db.connection(), tenant, asset_id)
            outlooks = {cid: outlook.outlook(est) for cid, est in sessions.items()}
        components = [(c.id, dict(c.model or {})) for c in asset.components]
        life_records: dict[str, list[dict[str, Any]]] = {}
        for r in db.scalars(select(LifeRecord).where(LifeRecord.asset_id == asset_id).order_by(LifeRecord.id)):
            life_records.setdefault(r.component_id, []).append(life_records_service.public(r))
        lives = {c.id: {"unit_id": c.unit_id, "n_particles": int(c.n_particles),
                        "disturbance_scale": float(c.disturbance_scale), "unit_removed": bool(c.unit_removed),
                        "initial": dict(c.initial) if c.initial else None, "records": life_records.get(c.id, [])}
                 for c in asset.components}
        totals = {cid: int(n) for cid, n in db.execute(
            select(LoadRecord.component_id, func.count()).where(LoadRecord.asset_id == asset_id)
            .group_by(LoadRecord.component_id)).all()}
        records: dict[str, list[dict[str, Any]]] = {}
        for cid, _ in components:
            if not totals.get(cid):
                continue
            rows = db.scalars(
                select(LoadRecord).where(LoadRecord.asset_id == asset_id, LoadRecord.component_id == cid)
                .order_by(LoadRecord.cycles.desc()).limit(listed_load_records)).all()
            records[cid] = [{"record_id": r.id, "id": r.client_id, "cycles": r.cycles, "kind": r.kind,
                             "value": r.value, "stress_ratio": r.stress_ratio, "received_at": r.received_at}
                            for r in reversed(rows)]
    return AssetDutyData(components, records, totals, lives, outlooks)


def asset_version(tenant: str, asset_id: str) -> int | None:
    """The stored version of the tenant's asset; None when it has no such asset."""
    with get_sessionmaker()() as session:
        return session.scalar(select(Asset.version).where(Asset.id == asset_id, Asset.tenant == tenant))


def tenant_mark(tenant: str) -> tuple[Any, ...]:
    """What changes whenever one of the tenant's assets is written, created or deleted: one aggregate row
    (versions only grow; a deletion lowers the count, a creation raises the latest creation time)."""
    with get_sessionmaker()() as session:
        row = session.execute(select(func.count(), func.coalesce(func.sum(Asset.version), 0),
                                     func.max(Asset.created_at)).where(Asset.tenant == tenant)).one()
    return tuple(row)


def tenant_versions(tenant: str) -> dict[str, int]:
    """The stored version of each of the tenant's assets, by id."""
    with get_sessionmaker()() as session:
        rows = session.execute(select(Asset.id, Asset.version).where(Asset.tenant == tenant))
        return {aid: int(v) for aid, v in rows}


def fleet_known(tenant: str, name: str) -> bool:
    """Whether the tenant has a fleet ``name`` (:func:`app.services.fleets.fleet_known`)."""
    with get_sessionmaker()() as session:
        return fleets.fleet_known(session, tenant, name)
