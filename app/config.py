"""Service configuration from the environment (pydantic-settings).

Every setting can be given as an environment variable of the same name in
upper case (``DATABASE_URL``, ``PHM_API_KEYS``, ``LOG_LEVEL``...) or in a
``.env`` file beside the working directory.
"""

from __future__ import annotations

from functools import lru_cache
from pathlib import Path

from pydantic import Field, field_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

DEFAULT_DATABASE_URL = "sqlite:///./var/resonance.db"


class Settings(BaseSettings):
    """Runtime settings of the Resonance service."""

    model_config = SettingsConfigDict(env_file=".env", extra="ignore")

    database_url: str = DEFAULT_DATABASE_URL
    phm_api_keys: str = Field(
        default="",
        description='Comma-separated "tenant:key" pairs; empty runs the service open as tenant "default".',
    )
    log_level: str = "INFO"
    max_body_bytes: int = Field(default=5 * 1024 * 1024, ge=1024)
    session_cache_size: int = Field(default=64, ge=0)
    sqlite_synchronous: str = Field(default="FULL", pattern="^(OFF|NORMAL|FULL|EXTRA)$")
    fleet_fit_sync_max_measurements: int = Field(
        default=4000, ge=0,
        description="A fleet fit over more stored measurements than this runs in the background (SPEC §6).",
    )

    @field_validator("log_level")
    @classmethod
    def _upper(cls, value: str) -> str:
        return value.upper()

    def api_keys(self) -> dict[str, str]:
        """Map each API key to its tenant, parsed from ``PHM_API_KEYS``."""
        keys: dict[str, str] = {}
        for item in self.phm_api_keys.split(","):
            item = item.strip()
            if not item:
                continue
            tenant, sep, key = item.partition(":")
            if not sep or not tenant.strip() or not key.strip():
                raise ValueError(f'PHM_API_KEYS entry {item!r} is not of the form "tenant:key"')
            keys[key.strip()] = tenant.strip()
        return keys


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
