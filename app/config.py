"""Service configuration from the environment (pydantic-settings).

Every setting can be given as an environment variable of the same name in
upper case (``DATABASE_URL``, ``PHM_API_KEYS``, ``LOG_LEVEL``...) or in a
``.env`` file beside the working directory.
"""

from __future__ import annotations

import threading
from functools import lru_cache
from pathlib import Path

from pydantic import AliasChoices, BaseModel, ConfigDict, Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_DATABASE_URL = "sqlite:///./var/resonance.db"


class TenantQuota(BaseModel):
    """What one tenant may hold at most; a missing number is no limit."""

    model_config = ConfigDict(extra="forbid")

    assets: int | None = Field(default=None, ge=0, description="Assets the tenant may have.")
    particles: int | None = Field(default=None, ge=0,
                                  description="Particles over all the tenant's components.")


class Settings(BaseSettings):
    """Runtime settings of the Resonance service."""

    model_config = SettingsConfigDict(env_file=".env", extra="ignore")

    database_url: str = DEFAULT_DATABASE_URL
    phm_api_keys: str = Field(
        default="",
        description='Comma-separated "tenant:key" pairs; empty runs the service open as tenant "default".',
    )
    phm_api_keys_file: str = Field(
        default="",
        description="A file of \"tenant:key\" lines (or comma-separated pairs; # comments), added to "
                    "PHM_API_KEYS and read again whenever it changes, so keys rotate without a restart.",
    )
    log_level: str = "INFO"
    max_body_bytes: int = Field(default=5 * 1024 * 1024, ge=1024)
    max_stream_bytes: int = Field(
        default=64 * 1024 * 1024, ge=1024,
        description="Largest NDJSON measurement stream, in bytes of body; past it the stream ends with a "
                    "413 problem line (the lines answered before it stay applied).",
    )
    session_cache_size: int = Field(default=64, ge=0)
    session_cache_bytes: int = Field(
        default=2 * 1024**3, ge=0,
        description="Bytes of sessions each worker keeps in memory at most (least recently used go first).",
    )
    session_write_mode: str = Field(
        default="log", pattern="^(log|snapshot)$",
        description="log: a measurement's transaction stores the reading, not the session, and snapshots are "
                    "written every SNAPSHOT_EVERY records or SNAPSHOT_INTERVAL_S; snapshot: every write stores "
                    "the touched sessions whole (the earlier design, kept for comparison).",
    )
    snapshot_every: int = Field(
        default=32, ge=1,
        description="A component's snapshot is written once this many of its records came after the stored one.",
    )
    snapshot_interval_s: float = Field(
        default=60.0, gt=0,
        description="A component's snapshot is written once its oldest record after the stored one is this old.",
    )
    sqlite_synchronous: str = Field(default="FULL", pattern="^(OFF|NORMAL|FULL|EXTRA)$")
    db_pool_size: int = Field(default=5, ge=1, description="Connections each worker keeps open to PostgreSQL.")
    db_max_overflow: int = Field(default=10, ge=0,
                                 description="Connections a worker may open beyond DB_POOL_SIZE when busy.")
    db_pool_timeout_s: float = Field(default=30.0, gt=0,
                                     description="How long a request waits for a free connection before a 503.")
    fleet_fit_sync_max_measurements: int = Field(
        default=500, ge=0,
        description="A fleet fit over more stored measurements than this runs in the background (SPEC §6).",
    )
    fleet_fit_sync_max_work: int = Field(
        default=12_000, ge=0,
        description="A fleet fit whose stored measurements times the members its check scores exceed this "
                    "runs in the background.",
    )
    max_particles_per_component: int = Field(
        default=200_000, ge=10,
        description="Largest particle count of one component (a larger one is refused with 422).",
    )
    max_particles_per_asset: int = Field(
        default=500_000, ge=10,
        description="Largest particle count of an asset, summed over its components (422 beyond it).",
    )
    max_system_units: int = Field(
        default=500, ge=1,
        description="Most units (functions) a stored system may have, also the most functions of an .xfmv "
                    "import; a larger one is refused with 422 before its network is built.",
    )
    max_system_couplings: int = Field(
        default=5000, ge=0,
        description="Most couplings (network edges) a stored system may have (422 beyond it, found while "
                    "the labels are matched, before any index is computed).",
    )
    max_system_shared_labels: int = Field(
        default=25_000, ge=0,
        description="Most aspect labels the couplings of a system may share in all (each coupling stores "
                    "the labels it shares; 422 beyond it).",
    )
    ui_drawing_max_units: int = Field(
        default=200, ge=0,
        description="The dashboard draws the FRAM network of a system of at most this many units; a larger "
                    "one gets a summary and the index table instead (docs/ui.md).",
    )
    ui_drawing_max_couplings: int = Field(
        default=1000, ge=0,
        description="The dashboard draws the FRAM network of a system of at most this many couplings.",
    )
    max_stochastic_rul_particle_steps: int = Field(
        default=10_000_000, ge=1,
        description="Largest stochastic RUL of an asset: its simulation steps times particles, summed over its "
                    "components (422 beyond it).",
    )
    max_metropolis_moves: int = Field(
        default=20_000_000, ge=1,
        description="Largest metropolis_rounds times particles of a component that resamples by Metropolis "
                    "(pf_mh, or resampler metropolis); 422 beyond it.",
    )
    max_woa_evaluations: int = Field(
        default=3_000_000, ge=1,
        description="Largest woa.iterations times woa.window times particles of a coupling_aware component "
                    "(422 beyond it).",
    )
    tenant_quotas: dict[str, TenantQuota] = Field(
        default_factory=dict,
        description='Per-tenant quotas as JSON, e.g. {"acme": {"assets": 200, "particles": 2000000}, '
                    '"*": {"assets": 50}}; "*" applies to every tenant not named. Empty: no quotas.',
    )
    rebuild_budget_s: float = Field(
        default=10.0, ge=0,
        description="How long a request waits for a damaged session's rebuild before answering 503 "
                    "with Retry-After (the rebuild goes on in the background).",
    )
    outage_retry_after_s: int = Field(
        default=5, ge=1,
        description="Retry-After (seconds) of a 503 answered while the database cannot be used.",
    )
    gzip_minimum_bytes: int = Field(
        default=32 * 1024, ge=0,
        description="Responses of at least this many bytes are gzip-compressed for clients that accept it.",
    )

    @field_validator("log_level")
    @classmethod
    def _upper(cls, value: str) -> str:
        return value.upper()

    alert_rules_per_asset: int = Field(
        default=50, ge=1,
        description="Alert rules that may apply to one asset: its own plus every rule for all assets or a fleet "
                    "(each is evaluated on each of its readings); a creation beyond it is a 422.",
    )
    alert_rules_per_tenant: int = Field(
        default=1000, ge=1,
        description="Alert rules one tenant may hold (each worker caches them all); a creation beyond it is a 422.",
    )
    webhook_allowed_hosts: str = Field(
        default="",
        description="Comma-separated host names or addresses (optionally host:port) webhooks may post to; "
                    "empty: no webhook can be registered (docs/alerts.md).",
    )
    # seconds are ``_s`` in every setting; the ``_SECONDS`` names of the webhook settings are read too,
    # for one release (docs/alerts.md, "Settings")
    webhook_retry_base_s: float = Field(default=2.0, gt=0, description="First retry delay; doubles each time.",
                                        validation_alias=AliasChoices("webhook_retry_base_s",
                                                                      "webhook_retry_base_seconds"))
    webhook_retry_max_delay_s: float = Field(default=600.0, gt=0, description="Longest delay between tries.",
                                             validation_alias=AliasChoices("webhook_retry_max_delay_s",
                                                                           "webhook_retry_max_delay_seconds"))
    webhook_retry_for_s: float = Field(default=86400.0, gt=0,
                                       description="A delivery still failing this long after its event fails.",
                                       validation_alias=AliasChoices("webhook_retry_for_s",
                                                                     "webhook_retry_for_seconds"))
    webhook_timeout_s: float = Field(
        default=5.0, gt=0, le=60,
        description="Hard deadline of one delivery POST: name resolution, connect, send and the whole answer.",
        validation_alias=AliasChoices("webhook_timeout_s", "webhook_timeout_seconds"),
    )
    webhook_delivery_threads: int = Field(
        default=4, ge=1, le=64,
        description="Posts each worker process runs at once, each to a different webhook (docs/alerts.md).",
    )
    webhook_delivery: bool = Field(default=True, description="Run the delivery thread in each worker process.")

    def quota_for(self, tenant: str) -> TenantQuota | None:
        """The quota of ``tenant`` (its own, else ``"*"``), or None when it has none."""
        return self.tenant_quotas.get(tenant, self.tenant_quotas.get("*"))

    def api_keys(self) -> dict[str, str]:
        """Map each API key to its tenant: ``PHM_API_KEYS`` and, if set, ``PHM_API_KEYS_FILE``."""
        keys = parse_keys(self.phm_api_keys, "PHM_API_KEYS")
        if self.phm_api_keys_file:
            keys.update(_key_file(Path(self.phm_api_keys_file)))
        return keys


def parse_keys(text: str, source: str) -> dict[str, str]:
    """``{key: tenant}`` from "tenant:key" pairs separated by commas or new lines (# starts a comment)."""
    keys: dict[str, str] = {}
    for line in text.splitlines() or [""]:
        for item in line.split("#", 1)[0].split(","):
            item = item.strip()
            if not item:
                continue
            tenant, sep, key = item.partition(":")
            if not sep or not tenant.strip() or not key.strip():
                raise ValueError(f'{source} entry {item!r} is not of the form "tenant:key"')
            keys[key.strip()] = tenant.strip()
    return keys


_key_files: dict[Path, tuple[tuple[int, int, int], dict[str, str]]] = {}
_key_files_lock = threading.Lock()


def _key_file(path: Path) -> dict[str, str]:
    """The keys of ``path``, read again only when its modification time, size or inode changed.

    A file that cannot be read after it was read once keeps its last keys (and the change is
    retried at the next request); one that was never read raises ValueError.
    """
    with _key_files_lock:
        known = _key_files.get(path)
        try:
            st = path.stat()
            stamp = (st.st_mtime_ns, st.st_size, st.st_ino)
            if known is not None and known[0] == stamp:
                return dict(known[1])
            keys = parse_keys(path.read_text(encoding="utf-8"), f"PHM_API_KEYS_FILE {path}")
        except (OSError, ValueError):
            if known is not None:
                return dict(known[1])
            raise
        _key_files[path] = (stamp, keys)
        return dict(keys)


@lru_cache
def get_settings() -> Settings:
    """The process-wide settings, read once."""
    return Settings()


def sqlite_path(url: str) -> Path | None:
    """The file behind a ``sqlite:///`` URL, or None for other databases or memory."""
    prefix = "sqlite:///"
    if not url.startswith(prefix):
        return None
    path = url[len(prefix):]
    if not path or path == ":memory:":
        return None
    return Path(path)
