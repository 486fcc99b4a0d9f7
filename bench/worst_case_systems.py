"""Worst-case system requests: each expensive systems request at its limit (docs/security.md,
"Systems"), timed once against the app in this process.

The app is the service's own (``app.main.create_app``) behind FastAPI's ``TestClient``, on a
fresh SQLite database migrated by Alembic, with the default settings, as the tests build it.
Each request is sent once and its status checked; the time is the wall clock of the request,
as the client sees it. Rows:

* ``POST /v1/systems`` of a chain of ``MAX_SYSTEM_UNITS`` units; of ``MAX_SYSTEM_UNITS`` units
  with ``MAX_SYSTEM_COUPLINGS`` random couplings (the costliest analysis the limits allow: the
  betweenness grows with units × couplings); of the complete graph with the most couplings
  within ``MAX_SYSTEM_COUPLINGS`` (71 units, 4,970); and the refusals just past the limits
  (a chain of 2,000 units, the complete graph of 80 units), which answer before any work.
* ``POST /v1/systems/import`` of ``.xfmv`` files at the limits, of 5,000 functions (refused), and
  with ``options`` nested 100,000 deep (refused).
* ``GET /v1/systems/{id}/export`` and ``…/graph?format=graphml`` of the system at both limits.
* ``GET /ui/systems/{id}`` at the drawing limits (``UI_DRAWING_MAX_UNITS``,
  ``UI_DRAWING_MAX_COUPLINGS``: drawn) and past them, each rendered, then again from the cache;
  and of a complete graph of 300 units (89,700 couplings) stored with the size limits raised
  (as a system stored before them would be): its page must answer in under 2 s.

``python -m bench.worst_case_systems`` prints the table.
"""

from __future__ import annotations

import json
import os
import random
import tempfile
import time
from collections.abc import Iterator
from contextlib import contextmanager
from typing import Any

from bench.common import Section, table

#: the page of a complete graph of 300 units must answer within this (reported, never asserted)
PAGE_TARGET_S = 2.0
XML = {"Content-Type": "application/xml"}


def chain(n: int) -> dict[str, Any]:
    """``n`` units in a row, each feeding the next (``n − 1`` couplings)."""
    return {"name": f"chain-{n}", "units": [
        {"id": f"c{i}", "name": f"stage {i}", "input": [f"s{i - 1}"] if i else [], "output": [f"s{i}"]}
        for i in range(n)]}


def complete(n: int) -> dict[str, Any]:
    """``n`` units where every unit feeds every other (``n·(n − 1)`` couplings)."""
    return {"name": f"complete-{n}", "units": [
        {"id": f"u{i}", "name": f"u{i}", "output": [f"o{i}"], "input": [f"o{j}" for j in range(n) if j != i]}
        for i in range(n)]}


def random_couplings(n: int, couplings: int, seed: int = 7) -> dict[str, Any]:
    """``n`` units with exactly ``couplings`` distinct couplings between random pairs, each through
    the source's own output label entering a random aspect of the target."""
    if couplings > n * (n - 1):
        raise ValueError(f"{n} units have at most {n * (n - 1)} couplings, not {couplings}")
    rng = random.Random(seed)
    aspects = ("input", "precondition", "resource", "time", "control")
    units: list[dict[str, Any]] = [{"id": f"r{i}", "name": f"function {i}", "output": [f"out {i}"],
                                    **{a: [] for a in aspects}} for i in range(n)]
    pairs: set[tuple[int, int]] = set()
    while len(pairs) < couplings:
        s, t = rng.randrange(n), rng.randrange(n)
        if s != t and (s, t) not in pairs:
            pairs.add((s, t))
            units[t][rng.choice(aspects)].append(f"out {s}")
    return {"name": f"random-{n}-{couplings}", "units": units}


def largest_complete_within(couplings: int) -> int:
    """The most units a complete graph may have within ``couplings`` couplings."""
    n = 1
    while (n + 1) * n <= couplings:
        n += 1
    return n


def as_xfmv(body: dict[str, Any]) -> bytes:
    from app.fram.definition import SystemDefinition
    from app.fram.network import build_network
    from app.fram.xfmv import write_xfmv

    defn = SystemDefinition.model_validate(body)
    return write_xfmv(defn, build_network(defn))


def bare_functions(n: int) -> bytes:
    """An ``.xfmv`` document of ``n`` functions with no aspects."""
    functions = "".join(f"<Function><IDNr>{i}</IDNr><IDName>function {i}</IDName></Function>" for i in range(n))
    return f"<FM><Functions>{functions}</Functions></FM>".encode()


def _clear_caches() -> None:
    from app.config import get_settings
    from app.db import session as db_session

    get_settings.cache_clear()
    if db_session.get_engine.cache_info().currsize:
        db_session.get_engine().dispose()
    db_session.get_engine.cache_clear()
    db_session.get_sessionmaker.cache_clear()


@contextmanager
def _environment(database: bool = False, **values: str) -> Iterator[None]:
    """Environment variables set inside (the settings read again; with ``database`` the engines
    too), restored after."""
    from app.config import get_settings

    forget = _clear_caches if database else get_settings.cache_clear
    old = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    forget()
    try:
        yield
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
        forget()


@contextmanager
def in_process_client() -> Iterator[Any]:
    """A ``TestClient`` on the service's app over a fresh, migrated SQLite database (open mode)."""
    from fastapi.testclient import TestClient

    from app.db.migrations import upgrade_to_head

    with tempfile.TemporaryDirectory(prefix="resonance-worst-case-") as tmp:
        url = f"sqlite:///{tmp}/bench.db"
        upgrade_to_head(url)
        keys = os.environ.pop("PHM_API_KEYS", None)
        try:
            with _environment(database=True, DATABASE_URL=url, LOG_LEVEL="WARNING"):
                from app.main import create_app

                with TestClient(create_app()) as client:
                    yield client
        finally:
            if keys is not None:
                os.environ["PHM_API_KEYS"] = keys


def _json(body: dict[str, Any]) -> dict[str, Any]:
    """A JSON body encoded beforehand, so its time is not the client's."""
    return {"content": json.dumps(body).encode(), "headers": {"Content-Type": "application/json"}}


def _timed(client: Any, method: str, path: str, expect: int, **kwargs: Any) -> tuple[float, Any]:
    """Seconds of one request (its body already encoded) and its response, of status ``expect``."""
    start = time.perf_counter()
    r = client.request(method, path, **kwargs)
    seconds = time.perf_counter() - start
    if r.status_code != expect:
        raise RuntimeError(f"{method} {path}: {r.status_code}, expected {expect}: {r.text[:300]}")
    return seconds, r


def worst_case_rows() -> list[tuple[str, str, float]]:
    """(request, limit, seconds) for each expensive systems request at its limit (module docstring)."""
    from app.config import get_settings
    from app.ui.routes import SYSTEM_PAGES

    rows: list[tuple[str, str, float]] = []

    def add(request: str, limit: str, seconds: float) -> None:
        rows.append((request, limit, seconds))
        print(f"   {request} [{limit}]: {seconds:.2f} s", flush=True)

    with in_process_client() as client:
        s = get_settings()
        units, couplings = s.max_system_units, s.max_system_couplings
        draw_units, draw_couplings = s.ui_drawing_max_units, s.ui_drawing_max_couplings
        both = f"{units:,} units, {couplings:,} couplings"
        k = largest_complete_within(couplings)

        t, _ = _timed(client, "POST", "/v1/systems", 201, **_json(chain(units)))
        add(f"POST /v1/systems, chain of {units:,} units", f"MAX_SYSTEM_UNITS = {units:,}", t)
        t, r = _timed(client, "POST", "/v1/systems", 201, **_json(random_couplings(units, couplings)))
        at_limits = r.json()["id"]
        add(f"POST /v1/systems, {units:,} units with {couplings:,} random couplings", both, t)
        t, r = _timed(client, "POST", "/v1/systems", 201, **_json(complete(k)))
        dense = r.json()["id"]
        add(f"POST /v1/systems, complete graph of {k} units ({k * (k - 1):,} couplings)",
            f"MAX_SYSTEM_COUPLINGS = {couplings:,}", t)
        t, _ = _timed(client, "POST", "/v1/systems", 422, **_json(chain(2000)))
        add("POST /v1/systems, chain of 2,000 units (refused)", f"MAX_SYSTEM_UNITS = {units:,}", t)
        t, _ = _timed(client, "POST", "/v1/systems", 422, **_json(complete(80)))
        add("POST /v1/systems, complete graph of 80 units (6,320 couplings, refused)",
            f"MAX_SYSTEM_COUPLINGS = {couplings:,}", t)

        t, _ = _timed(client, "POST", "/v1/systems/import", 201, content=as_xfmv(chain(units)), headers=XML)
        add(f"POST /v1/systems/import, .xfmv chain of {units:,} functions", f"MAX_SYSTEM_UNITS = {units:,}", t)
        t, _ = _timed(client, "POST", "/v1/systems/import", 201,
                      content=as_xfmv(random_couplings(units, couplings)), headers=XML)
        add(f"POST /v1/systems/import, .xfmv of {units:,} functions and {couplings:,} couplings", both, t)
        t, _ = _timed(client, "POST", "/v1/systems/import", 422, content=bare_functions(5000), headers=XML)
        add("POST /v1/systems/import, .xfmv of 5,000 functions (refused)", f"MAX_SYSTEM_UNITS = {units:,}", t)
        files = {"file": ("c.xfmv", as_xfmv(chain(3)), "application/xml"),
                 "options": ("options.json", b"[" * 100_000, "application/json")}
        t, _ = _timed(client, "POST", "/v1/systems/import", 422, files=files)
        add("POST /v1/systems/import, options nested 100,000 deep (refused)", "options part ≤ 1 MiB", t)

        t, _ = _timed(client, "GET", f"/v1/systems/{at_limits}/export", 200)
        add("GET /v1/systems/{id}/export (.xfmv)", both, t)
        t, _ = _timed(client, "GET", f"/v1/systems/{at_limits}/graph?format=graphml", 200)
        add("GET /v1/systems/{id}/graph?format=graphml", both, t)
        t, _ = _timed(client, "GET", f"/v1/systems/{dense}/export", 200)
        add(f"GET /v1/systems/{{id}}/export (.xfmv), complete graph of {k} units", f"{k * (k - 1):,} couplings", t)
        t, _ = _timed(client, "GET", f"/v1/systems/{dense}/graph?format=graphml", 200)
        add(f"GET /v1/systems/{{id}}/graph?format=graphml, complete graph of {k} units",
            f"{k * (k - 1):,} couplings", t)

        t, r = _timed(client, "POST", "/v1/systems", 201, **_json(random_couplings(draw_units, draw_couplings, seed=3)))
        drawn = r.json()["id"]
        drawing = f"UI_DRAWING_MAX_UNITS = {draw_units:,}, UI_DRAWING_MAX_COUPLINGS = {draw_couplings:,}"
        for when in ("rendered", "cached"):
            t, r = _timed(client, "GET", f"/ui/systems/{drawn}", 200)
            if "<svg" not in r.text:
                raise RuntimeError("the system at the drawing limits was not drawn")
            add(f"GET /ui/systems/{{id}}, {draw_units:,} units and {draw_couplings:,} couplings, drawn ({when})",
                drawing, t)
        for when in ("rendered", "cached"):
            t, _ = _timed(client, "GET", f"/ui/systems/{at_limits}", 200)
            add(f"GET /ui/systems/{{id}}, {units:,} units with {couplings:,} couplings, summary ({when})", both, t)

        raised = {"MAX_SYSTEM_UNITS": "300", "MAX_SYSTEM_COUPLINGS": "89700", "MAX_SYSTEM_SHARED_LABELS": "89700"}
        with _environment(**raised):
            t, r = _timed(client, "POST", "/v1/systems", 201, **_json(complete(300)))
        huge = r.json()["id"]
        add("POST /v1/systems, complete graph of 300 units (89,700 couplings; limits raised)",
            "past the limits", t)
        target = f"target < {PAGE_TARGET_S:g} s"
        for path in (f"/ui/systems/{huge}", f"/ui/fragments/systems/{huge}"):
            SYSTEM_PAGES.clear()
            for when in ("rendered", "cached"):
                t, _ = _timed(client, "GET", path, 200)
                add(f"GET {path.replace(huge, '{id}')}, complete graph of 300 units, summary ({when})", target, t)
    return rows


def run(quick: bool = False) -> Section:
    """The rows as a report section (each request is sent once, quick or not)."""
    rows = worst_case_rows()
    body = "\n\n".join([
        "Each expensive systems request at its limit, sent once to the app in this process "
        "(`TestClient`, fresh SQLite, default settings); seconds as the client sees them.",
        table(["request", "limit", "seconds"], [[r, lim, f"{s:.2f}"] for r, lim, s in rows]),
    ])
    slowest = max(rows, key=lambda row: row[2])
    summary = [f"worst-case systems: slowest {slowest[0]} {slowest[2]:.2f} s"]
    return Section("Worst-case requests: systems", body, summary)


if __name__ == "__main__":
    section = run()
    print()
    print(section.body)
