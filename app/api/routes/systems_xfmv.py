"""``/v1/systems/import`` and ``/v1/systems/{id}/export``: FRAM Model Visualiser files over HTTP (SPEC §5).

Import takes an ``.xfmv`` document either as the raw body (``application/xml``,
``text/xml`` or ``application/octet-stream``) or as ``multipart/form-data`` with
a ``file`` part and an optional ``options`` part (a JSON object: name,
variability, components, ahp, aspect_weights, ...; see ``docs/xfmv.md``). The
body is read by hand, capped at :data:`app.fram.xfmv.MAX_XFMV_BYTES` while it
streams in, parsed by the hardened reader and stored like ``POST /v1/systems`` (201), or,
with ``?system_id=``, as the next revision of that system like
``PUT /v1/systems/{id}`` (200, SPEC §8.1); the answer adds ``defaulted``, the
notes on what was filled in. Nothing is stored when any step fails. Export
writes the stored definition and network (of ``?revision=n`` when given) back
as a file FMV opens; importing it again gives the same network.
"""

from __future__ import annotations

import json
import re
from collections.abc import AsyncGenerator
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Query, Request, Response, status
from fastapi.concurrency import run_in_threadpool
from fastapi.responses import JSONResponse
from sqlalchemy.orm import Session
from starlette.datastructures import UploadFile
from starlette.formparsers import MultiPartException, MultiPartParser

from app.api.deps import SessionDep, TenantDep
from app.api.openapi_extras import operation_id
from app.api.problems import problem_responses
from app.api.routes.system_revisions import revise_and_reidentify, revised_body
from app.api.routes.systems import at_revision
from app.fram.xfmv import MAX_XFMV_BYTES, write_xfmv
from app.schemas.common import RevisionQuery
from app.schemas.system_revisions import SystemRevisedImported
from app.schemas.systems import SystemImported
from app.services import systems as service
from app.services.errors import Invalid, PayloadTooLarge, UnsupportedMediaType

router = APIRouter(prefix="/v1/systems", tags=["systems"], responses=problem_responses(401),
                   generate_unique_id_function=operation_id)

XML_MEDIA_TYPE = "application/xml"
RAW_MEDIA_TYPES = (XML_MEDIA_TYPE, "text/xml", "application/octet-stream")
MULTIPART = "multipart/form-data"
#: Room for the ``options`` part and the multipart framing on top of the file itself; a part sent
#: without a filename (a plain form field) may be as large as the file limit.
MAX_OPTIONS_BYTES = 1024 * 1024
MAX_MULTIPART_BYTES = MAX_XFMV_BYTES + MAX_OPTIONS_BYTES + 64 * 1024
_UNSAFE_FILENAME = re.compile(r"[^A-Za-z0-9._ -]+")

_BINARY = {"schema": {"type": "string", "format": "binary"}}
IMPORT_BODY: dict[str, Any] = {
    "requestBody": {
        "required": True,
        "description": "An .xfmv file as the raw body, or multipart with the file and optional JSON options.",
        "content": {
            **{media: _BINARY for media in RAW_MEDIA_TYPES},
            MULTIPART: {
                "schema": {
                    "type": "object",
                    "required": ["file"],
                    "properties": {
                        "file": {"type": "string", "format": "binary", "description": "The .xfmv file."},
                        "options": {"type": "string", "description": (
                            "JSON object with name, description, variability, components, ahp, "
                            "aspect_weights, allow_inconsistent, centrality, couplings.")},
                    },
                },
                "encoding": {"options": {"contentType": "application/json"}},
            },
        },
    }
}


async def _read_capped(request: Request, limit: int, what: str) -> bytes:
    """The request body, refused with 413 as soon as it grows past ``limit`` bytes (chunked bodies too)."""
    chunks, size = [], 0
    async for chunk in request.stream():
        size += len(chunk)
        if size > limit:
            raise PayloadTooLarge(f"the {what} exceeds {limit} bytes")
        chunks.append(chunk)
    return b"".join(chunks)


async def _once(data: bytes) -> AsyncGenerator[bytes, None]:
    yield data


def _options_from_text(raw: bytes | str) -> dict[str, Any]:
    """The ``options`` part as a JSON object; 422 at ``options`` when it is not one (malformed, or
    nested too deeply for the decoder: Python's parser recurses once per level)."""
    try:
        options = json.loads(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise Invalid.at(["body", "options"], f"options is not valid JSON: {exc}") from None
    except RecursionError:
        raise Invalid.at(["body", "options"], "options is JSON nested too deeply to decode") from None
    if not isinstance(options, dict):
        raise Invalid.at(["body", "options"], f"options must be a JSON object, got {type(options).__name__}")
    return options


async def _read_multipart(request: Request) -> tuple[bytes, dict[str, Any] | None]:
    """The ``file`` part and the decoded ``options`` part (None when absent) of a multipart body."""
    body = await _read_capped(request, MAX_MULTIPART_BYTES, "multipart body")
    parser = MultiPartParser(request.headers, _once(body), max_files=2, max_fields=2,
                             max_part_size=MAX_XFMV_BYTES)
    try:
        form = await parser.parse()
    except MultiPartException as exc:
        raise Invalid.at(["body"], f"malformed multipart body: {exc.message}") from None
    try:
        unknown = sorted(set(form.keys()) - {"file", "options"})
        if unknown:
            raise Invalid.at(["body", unknown[0]], f"unknown part {unknown[0]!r}; the parts are file and options")
        if len(form.getlist("file")) > 1 or len(form.getlist("options")) > 1:
            raise Invalid.at(["body"], "send one file part and at most one options part")
        part = form.get("file")
        if part is None:
            raise Invalid.at(["body", "file"], "the multipart body has no 'file' part")
        data = await part.read() if isinstance(part, UploadFile) else part.encode()
        if len(data) > MAX_XFMV_BYTES:
            raise PayloadTooLarge(f"the .xfmv file exceeds {MAX_XFMV_BYTES} bytes")
        given = form.get("options")
        raw = await given.read() if isinstance(given, UploadFile) else given
        return data, (None if raw is None or raw == "" else _options_from_text(raw))
    finally:
        await form.close()


def _store(session: Session, tenant: str, data: bytes, options: dict[str, Any] | None,
           system_id: str | None) -> SystemImported | SystemRevisedImported:
    if system_id is not None:
        service.get_system(session, tenant, system_id)  # an unknown system is a 404 before the file is read
    defn, notes = service.read_xfmv(data, options)
    if system_id is not None:
        revised = revise_and_reidentify(session, tenant, system_id, defn)
        return SystemRevisedImported(**revised_body(revised).model_dump(), defaulted=notes)
    row = service.create_system(session, tenant, defn)
    return SystemImported(**service.system_created(row).model_dump(), defaulted=notes)


SystemIdQuery = Annotated[str | None, Query(min_length=1, description=(
    "Store the file as the next revision of this system (SPEC §8.1; 200 with the changes) instead "
    "of as a new system (201)."))]


@router.post("/import", status_code=status.HTTP_201_CREATED, response_model=SystemImported,
             summary="Store a FRAM Model Visualiser (.xfmv) file as a system, or as a system's next revision",
             openapi_extra=IMPORT_BODY,
             responses={200: {"model": SystemRevisedImported,
                              "description": "Stored as the next revision of the system `system_id`."},
                        **problem_responses(404, 409, 413, 415, 422)})
async def import_system(request: Request, session: SessionDep, tenant: TenantDep, response: Response,
                        system_id: SystemIdQuery = None) -> SystemImported | JSONResponse:
    """Parse an ``.xfmv`` upload (hardened, SPEC §5), fill in what FMV cannot store, store it: as a new
    system (201), or with ``system_id`` as that system's next revision (200)."""
    media = request.headers.get("content-type", "").split(";", 1)[0].strip().lower()
    if media in RAW_MEDIA_TYPES:
        data, options = await _read_capped(request, MAX_XFMV_BYTES, ".xfmv body"), None
    elif media == MULTIPART:
        data, options = await _read_multipart(request)
    else:
        accepted = ", ".join((*RAW_MEDIA_TYPES, MULTIPART))
        raise UnsupportedMediaType(f"content type {media or '(none)'!r} is not accepted; send one of {accepted}")
    body = await run_in_threadpool(_store, session, tenant, data, options, system_id)
    if isinstance(body, SystemRevisedImported):
        return JSONResponse(body.model_dump(mode="json"), status_code=status.HTTP_200_OK)
    response.headers["Location"] = f"/v1/systems/{body.id}"
    return body


def export_filename(name: str) -> str:
    """A file name for ``Content-Disposition``: the system name with unsafe characters replaced, + ``.xfmv``."""
    safe = _UNSAFE_FILENAME.sub("_", name).strip(" ._")[:100].strip(" ._")
    return f"{safe or 'system'}.xfmv"


@router.get(
    "/{system_id}/export",
    summary="Download a stored system as a FRAM Model Visualiser (.xfmv) file",
    response_class=Response,
    responses={
        200: {"description": "The .xfmv file.", "content": {XML_MEDIA_TYPE: _BINARY}},
        **problem_responses(404, 422),
    },
)
def export_system(system_id: str, session: SessionDep, tenant: TenantDep,
                  format: Annotated[Literal["xfmv"], Query()] = "xfmv",  # noqa: A002
                  revision: RevisionQuery = None) -> Response:
    """The stored definition and its network as ``.xfmv`` (the inverse of the import); of
    revision ``revision`` when given (SPEC §8.1)."""
    _, stored = at_revision(session, tenant, system_id, revision)
    data = write_xfmv(service.system_definition(stored), service.system_network(stored))
    disposition = f'attachment; filename="{export_filename(stored.name)}"'
    return Response(content=data, media_type=XML_MEDIA_TYPE, headers={"Content-Disposition": disposition})
