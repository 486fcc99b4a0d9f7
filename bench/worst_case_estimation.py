"""Worst-case requests of the estimation side: each expensive request sent at its limit.

The limits (docs/security.md, "Values and work per request") refuse, before any work starts, a
request whose work would exceed them; this section measures what a request just inside each one
costs, against the application in process (``TestClient`` on ``create_app()``, a fresh SQLite
database migrated by Alembic in a temporary directory, the limits at their defaults):

* a stochastic RUL at ``MAX_STOCHASTIC_RUL_PARTICLE_STEPS``: a ``ct`` component (whose steps
  sub-step the shape factor) of the most particles 2,000 steps allow, to its default horizon; and a plate
  of ``MAX_PARTICLES_PER_COMPONENT`` particles to the horizon the budget allows;
* a reading of a ``pf_mh`` component at ``MAX_METROPOLIS_MOVES`` (rounds × particles);
* a reading of a ``coupling_aware`` component at ``MAX_WOA_EVALUATIONS`` (iterations × window ×
  particles), migrating every particle at every reading (``trigger_ess`` 1, ``worst_fraction`` 1);
* the largest fleet fit the request runs itself (``FLEET_FIT_SYNC_MAX_MEASUREMENTS`` readings,
  readings × scored members at ``FLEET_FIT_SYNC_MAX_WORK``), with many short members and with few
  long ones;
* a history page of 1,000 items (the page limit).

Each row is one request's wall time (the setup before it is not counted).  ``python -m
bench.worst_case_estimation`` prints the table.
"""

from __future__ import annotations

import math
import os
import tempfile
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import numpy as np

from bench.common import Section, table

#: A compact-tension component whose transitions sub-step the shape factor (the costly geometry).
CT_MODEL: dict[str, Any] = {
    "geometry": {"type": "ct", "width_m": 0.05, "thickness_m": 0.01}, "load": {"delta_p_n": 4000.0},
    "critical_crack_m": 0.035, "measurement_noise_m": 0.0002,
    "prior": {"crack_m": {"mean": 0.012, "sd": 0.0005}, "log10_c": {"mean": -11.0, "sd": 0.3},
              "m": {"mean": 3.0, "sd": 0.2}},
}
#: The An–Choi–Kim plate of bench/common.py, as a component model.
PLATE_DELTA_SIGMA, PLATE_A0 = 75.0, 0.01
PLATE_MODEL: dict[str, Any] = {
    "geometry": {"type": "infinite_plate"}, "load": {"delta_sigma_mpa": PLATE_DELTA_SIGMA},
    "critical_crack_m": 0.05, "measurement_noise_m": 0.001,
    "prior": {"crack_m": {"mean": PLATE_A0, "sd": 0.0},
              "log10_c": {"mean": -23 / math.log(10), "sd": 1.1 / math.log(10)}, "m": {"mean": 4.0, "sd": 0.2}},
}
#: Fleet members: (log10 C, m) around the plate's constants, 0.1 mm reading noise.
FLEET_MEAN, FLEET_SD, FLEET_RHO, FLEET_NOISE_M = (math.log10(1.5e-10), 3.8), (0.08, 0.04), -0.9, 1e-4


@dataclass(frozen=True)
class WorstCase:
    """One request at its limit and its wall time."""

    request: str
    limit: str
    seconds: float


@contextmanager
def in_process_service() -> Iterator[Any]:
    """A ``TestClient`` on the application with a fresh, migrated SQLite database (limits at their defaults)."""
    from fastapi.testclient import TestClient

    from app.config import get_settings
    from app.db import session as db_session
    from app.db.migrations import upgrade_to_head

    saved = {k: os.environ.get(k) for k in ("DATABASE_URL", "WEBHOOK_DELIVERY", "PHM_API_KEYS", "LOG_LEVEL")}

    def reset() -> None:
        get_settings.cache_clear()
        db_session.get_engine.cache_clear()
        db_session.get_sessionmaker.cache_clear()

    with tempfile.TemporaryDirectory(prefix="resonance-worst-") as tmp:
        url = f"sqlite:///{tmp}/bench.db"
        upgrade_to_head(url)
        os.environ.update(DATABASE_URL=url, WEBHOOK_DELIVERY="false", LOG_LEVEL="WARNING")
        os.environ.pop("PHM_API_KEYS", None)
        reset()
        try:
            from app.main import create_app

            with TestClient(create_app()) as client:
                yield client
        finally:
            db_session.get_engine().dispose()
            for key, value in saved.items():
                if value is None:
                    os.environ.pop(key, None)
                else:
                    os.environ[key] = value
            reset()


def _ok(r: Any, status: int = 200) -> Any:
    if r.status_code != status:
        raise RuntimeError(f"{r.request.method} {r.request.url.path}: {r.status_code} {r.text[:500]}")
    return r.json()


def _timed(call: Callable[..., Any], *args: Any, **kwargs: Any) -> tuple[float, Any]:
    """(wall seconds, result) of one call."""
    t0 = time.perf_counter()
    result = call(*args, **kwargs)
    return time.perf_counter() - t0, result


def _rul_seconds(client: Any, aid: str, params: dict[str, Any]) -> float:
    seconds, r = _timed(client.get, f"/v1/assets/{aid}/rul", params=params)
    _ok(r)
    return seconds


def _asset(client: Any, model: dict[str, Any], estimator: dict[str, Any], name: str = "worst",
           fleet: str | None = None, components: int = 1) -> str:
    body = {"name": name, "seed": 1, "fleet": fleet,
            "components": [{"id": f"c{i}", "model": model, "estimator": estimator} for i in range(components)]}
    return _ok(client.post("/v1/assets", json=body), 201)["id"]


def _ct_readings(n: int, gap: float = 2000.0) -> list[tuple[float, float]]:
    """Readings of the ct component's mean path (its own deterministic growth)."""
    from app.estimation.config import ModelConfig
    from app.estimation.paris import ParisModel

    model = ParisModel(ModelConfig.model_validate(CT_MODEL))
    a, cycles, out = np.array([0.012]), 0.0, []
    for _ in range(n):
        cycles += gap
        a = model.deterministic_growth(a, -11.0, 3.0, 0.0, gap)
        out.append((cycles, round(float(a[0]), 7)))
    return out


def _post(client: Any, aid: str, readings: list[tuple[float, float]], component: str = "c0") -> None:
    batch = [{"component": component, "cycles": c, "value": v, "force": True} for c, v in readings]
    _ok(client.post(f"/v1/assets/{aid}/measurements", json={"measurements": batch}))


def stochastic_rul(client: Any, settings: Any) -> list[WorstCase]:
    """The stochastic RUL at its budget: ct at 10,000 particles and 2,000 steps; the plate at the most
    particles a component may have, with as many steps of ΔN_ref as the budget allows."""
    from app.estimation.rul.hitting import MAX_STOCHASTIC_STEPS, STEP_COST_PARTICLES

    budget = settings.max_stochastic_rul_particle_steps
    limit = f"MAX_STOCHASTIC_RUL_PARTICLE_STEPS = {budget:,}"
    rows = []
    n = max(STEP_COST_PARTICLES, budget // MAX_STOCHASTIC_STEPS)  # the most particles at 2,000 steps
    aid = _asset(client, CT_MODEL, {"method": "pf", "n_particles": n})
    _post(client, aid, _ct_readings(3))
    rows.append(WorstCase(f"stochastic RUL, ct, N = {n:,}, default horizon ({MAX_STOCHASTIC_STEPS:,} steps)", limit,
                          _rul_seconds(client, aid, {"mode": "stochastic"})))
    n = settings.max_particles_per_component
    steps = budget // n
    aid = _asset(client, PLATE_MODEL, {"method": "pf", "n_particles": n})
    _post(client, aid, [(100.0, 0.0101)])
    params = {"mode": "stochastic", "horizon_cycles": steps * 1000.0}
    rows.append(WorstCase(f"stochastic RUL, plate, N = {n:,}, {steps:,} steps", limit,
                          _rul_seconds(client, aid, params)))
    return rows


def metropolis(client: Any, settings: Any) -> list[WorstCase]:
    """One reading of pf_mh at MAX_METROPOLIS_MOVES: the most particles with the rounds they allow,
    and the most rounds (1,000) with the particles they allow."""
    budget = settings.max_metropolis_moves
    rows = []
    for n in (settings.max_particles_per_component, budget // 1000):
        rounds = min(1000, budget // n)
        aid = _asset(client, CT_MODEL, {"method": "pf_mh", "n_particles": n, "metropolis_rounds": rounds})
        readings = _ct_readings(2)
        _post(client, aid, readings[:1])
        seconds, _ = _timed(_post, client, aid, readings[1:])
        rows.append(WorstCase(f"reading, pf_mh, N = {n:,}, {rounds:,} rounds", f"MAX_METROPOLIS_MOVES = {budget:,}",
                              seconds))
    return rows


def woa(client: Any, settings: Any, quick: bool) -> list[WorstCase]:
    """One reading of coupling_aware at MAX_WOA_EVALUATIONS, every particle migrated, the window full."""
    budget = settings.max_woa_evaluations
    shapes = [(100, 50), (100, 3), (5, 3)] if not quick else [(100, 3)]
    rows = []
    for iterations, window in shapes:
        n = min(settings.max_particles_per_component, budget // (iterations * window))
        estimator = {"method": "coupling_aware", "n_particles": n,
                     "woa": {"iterations": iterations, "window": window, "trigger_ess": 1.0, "worst_fraction": 1.0}}
        aid = _asset(client, CT_MODEL, estimator)
        readings = _ct_readings(window + 1)
        _post(client, aid, readings[:window])
        seconds, _ = _timed(_post, client, aid, readings[window:])
        rows.append(WorstCase(f"reading, coupling_aware, N = {n:,}, WOA {iterations} iterations × window {window}",
                              f"MAX_WOA_EVALUATIONS = {budget:,}", seconds))
    return rows


def _member_readings(rng: np.random.Generator, readings: int) -> list[tuple[float, float]]:
    """A plate member's readings from 0 to a 40 mm crack (closed-form Paris growth plus noise)."""
    cov = [[FLEET_SD[0] ** 2, FLEET_RHO * FLEET_SD[0] * FLEET_SD[1]],
           [FLEET_RHO * FLEET_SD[0] * FLEET_SD[1], FLEET_SD[1] ** 2]]
    log10_c, m = rng.multivariate_normal(FLEET_MEAN, cov)
    k = 1.0 - m / 2.0
    rate = k * 10.0 ** log10_c * (PLATE_DELTA_SIGMA * math.sqrt(math.pi)) ** m
    end = (0.04 ** k - PLATE_A0 ** k) / rate
    cycles = [round(end * (i + 1) / readings) for i in range(readings)]
    return [(float(c), round((PLATE_A0 ** k + rate * c) ** (1.0 / k) + FLEET_NOISE_M * float(rng.standard_normal()), 8))
            for c in cycles]


def fleet_fit(client: Any, settings: Any, quick: bool) -> list[WorstCase]:
    """The largest fit run in the request: all the readings it may have, as many members scored as the
    work limit allows (the default max_scored_components), spread over many short or a few long members."""
    total = settings.fleet_fit_sync_max_measurements
    scored = min(24, settings.fleet_fit_sync_max_work // max(total, 1))
    shapes = [(total // 8, 8), (scored, total // scored)] if not quick else [(scored, total // scored)]
    rows = []
    for members, readings in shapes:
        name = f"worst-{members}x{readings}"
        rng = np.random.default_rng(members)
        for start in range(0, members, 64):
            count = min(64, members - start)
            aid = _asset(client, PLATE_MODEL, {"method": "pf", "n_particles": 100}, name=f"{name}-{start}",
                         fleet=name, components=count)
            batch = [{"component": f"c{i}", "cycles": c, "value": v}
                     for i in range(count) for c, v in _member_readings(rng, readings)]
            _ok(client.post(f"/v1/assets/{aid}/measurements", json={"measurements": batch}))
        seconds, response = _timed(client.post, f"/v1/fleets/{name}/prior")
        if response.status_code != 201:
            raise RuntimeError(f"the fit at the limit did not run in the request: {response.text[:300]}")
        rows.append(WorstCase(f"fleet fit in the request, {members} members × {readings} readings, "
                              f"{min(members, 24)} scored",
                              f"FLEET_FIT_SYNC_MAX_MEASUREMENTS = {total:,}, "
                              f"FLEET_FIT_SYNC_MAX_WORK = {settings.fleet_fit_sync_max_work:,}", seconds))
    return rows


def history_page(client: Any) -> list[WorstCase]:
    """A full page (1,000 items) of an asset's history."""
    from app.schemas.common import MAX_PAGE

    aid = _asset(client, PLATE_MODEL, {"method": "pf", "n_particles": 100})
    readings = [(10.0 * (i + 1), round(PLATE_A0 * (1 + 1e-6 * i), 9)) for i in range(MAX_PAGE)]
    _post(client, aid, readings)
    seconds, response = _timed(client.get, f"/v1/assets/{aid}/history", params={"limit": MAX_PAGE})
    body = _ok(response)
    if len(body["items"]) != MAX_PAGE:
        raise RuntimeError(f"expected {MAX_PAGE} history items, got {len(body['items'])}")
    return [WorstCase(f"history page of {MAX_PAGE:,} items", f"page limit {MAX_PAGE:,}", seconds)]


def measure(quick: bool = False) -> list[WorstCase]:
    """Send each expensive request at its limit against the in-process application; one row per request."""
    from app.config import get_settings

    with in_process_service() as client:
        settings = get_settings()
        return [*stochastic_rul(client, settings), *metropolis(client, settings), *woa(client, settings, quick),
                *fleet_fit(client, settings, quick), *history_page(client)]


def run(quick: bool) -> Section:
    rows = measure(quick)
    body = "\n\n".join([
        "Each expensive request at its limit (docs/security.md, \"Values and work per request\"), sent to the "
        "application in process with a fresh SQLite database and the limits at their defaults; the wall time "
        "of the one request, its setup not counted:",
        table(["request", "limit", "seconds"], [[r.request, r.limit, f"{r.seconds:.2f}"] for r in rows]),
    ])
    return Section("Worst-case requests (estimation)", body,
                   [f"worst case: {r.request}: {r.seconds:.2f} s" for r in rows])


if __name__ == "__main__":
    for row in measure():
        print(f"{row.seconds:7.2f} s  {row.request}  [{row.limit}]", flush=True)
