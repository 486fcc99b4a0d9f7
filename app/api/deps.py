"""Shared request dependencies as ``Annotated`` aliases.

``SessionDep`` gives a database session per request; ``TenantDep`` resolves
the caller's tenant from ``Authorization: Bearer <key>`` or ``X-API-Key``
against ``PHM_API_KEYS`` (SPEC §5). With no keys configured the service runs
open and every caller is the tenant ``default``.
"""

from __future__ import annotations

import hashlib
import hmac
from dataclasses import dataclass
from typing import Annotated

from fastapi import Depends, HTTPException, status
from fastapi.security import APIKeyHeader, HTTPAuthorizationCredentials, HTTPBearer
from sqlalchemy.engine import Engine
from sqlalchemy.orm import Session, sessionmaker

from app.config import get_settings
from app.db.session import get_db, get_engine, get_sessionmaker

OPEN_TENANT = "default"

SessionDep = Annotated[Session, Depends(get_db)]


def database() -> Engine:
    """The database engine, for a service that runs its own transactions (the write path, SPEC §5).

    The routes reach the database only through services; this module is the one of the web layer that
    knows where the database is."""
    return get_engine()


def session_factory() -> sessionmaker[Session]:
    """The factory of database sessions, for work that outlives the request's session (a background fit,
    a stream, a replay)."""
    return get_sessionmaker()


def _match_key(candidate: str, keys: dict[str, str]) -> str | None:
    tenant = None
    for key, owner in keys.items():
        if hmac.compare_digest(candidate.encode(), key.encode()):
            tenant = owner
    return tenant


@dataclass(frozen=True)
class Caller:
    """Who asked: the tenant, and the name of the key presented (its fingerprint, never the key)."""

    tenant: str
    key_name: str


def key_name(key: str) -> str:
    """A key's name for audit records: ``key-`` and the first 12 hex digits of its SHA-256."""
    return "key-" + hashlib.sha256(key.encode()).hexdigest()[:12]


def resolve_caller(authorization: str | None, api_key: str | None) -> Caller:
    """The tenant owning the presented key and that key's name; ``open`` when no keys are configured."""
    keys = get_settings().api_keys()
    if not keys:
        return Caller(OPEN_TENANT, "open")
    candidate = _candidate(authorization, api_key)
    return Caller(resolve_tenant(authorization, api_key), key_name(candidate or ""))


def _candidate(authorization: str | None, api_key: str | None) -> str | None:
    candidate = api_key
    if authorization:
        scheme, _, token = authorization.partition(" ")
        if scheme.lower() == "bearer" and token.strip():
            candidate = token.strip()
    return candidate


def resolve_tenant(authorization: str | None, api_key: str | None) -> str:
    """The tenant owning the presented key; raises 401 when keys are configured
    and none or a wrong one is presented."""
    keys = get_settings().api_keys()
    if not keys:
        return OPEN_TENANT
    candidate = _candidate(authorization, api_key)
    tenant = _match_key(candidate, keys) if candidate else None
    if tenant is None:
        raise HTTPException(
            status_code=status.HTTP_401_UNAUTHORIZED,
            detail="A valid API key is required (Authorization: Bearer <key> or X-API-Key).",
            headers={"WWW-Authenticate": "Bearer"},
        )
    return tenant


_bearer = HTTPBearer(auto_error=False, description="An API key from PHM_API_KEYS.")
_api_key_header = APIKeyHeader(name="X-API-Key", auto_error=False,
                               description="An API key from PHM_API_KEYS.")


async def get_tenant(
    bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)] = None,
    x_api_key: Annotated[str | None, Depends(_api_key_header)] = None,
) -> str:
    """The caller's tenant. ``async`` although it awaits nothing: it does no I/O, and a
    plain function dependency would cost every request a hop through the thread pool."""
    authorization = f"Bearer {bearer.credentials}" if bearer else None
    return resolve_tenant(authorization, x_api_key)


TenantDep = Annotated[str, Depends(get_tenant)]


async def get_caller(
    bearer: Annotated[HTTPAuthorizationCredentials | None, Depends(_bearer)] = None,
    x_api_key: Annotated[str | None, Depends(_api_key_header)] = None,
) -> Caller:
    """The caller's tenant and key name (for audit records); ``async`` as :func:`get_tenant`."""
    authorization = f"Bearer {bearer.credentials}" if bearer else None
    return resolve_caller(authorization, x_api_key)


CallerDep = Annotated[Caller, Depends(get_caller)]
