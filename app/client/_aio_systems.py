"""The systems operations of :class:`~app.client.AsyncResonanceClient` (docs/client.md), a base of it
so that ``aio.py`` stays one page; each method sends the :class:`~app.client._core.Call` of
:mod:`app.client._endpoints` named after it."""

from __future__ import annotations

from collections.abc import Iterable, Mapping
from typing import TYPE_CHECKING, Any, Literal, TypeVar, overload

from app.client import _core as c
from app.client import _endpoints as ops

if TYPE_CHECKING:
    from app.client import models as m

T = TypeVar("T")


class AsyncSystemCalls:
    """The systems operations of :class:`~app.client.AsyncResonanceClient`."""

    async def send(self, call: c.Call[T]) -> T:
        """Send ``call`` and read its answer: :meth:`AsyncResonanceClient.send`."""
        raise NotImplementedError

    # --- systems ---------------------------------------------------------------------------
    async def create_system(self, definition: c.Body) -> m.SystemCreated:
        """``POST /v1/systems`` with a FRAM definition (a dict or ``SystemDefinition``)."""
        return await self.send(ops.create_system(definition))

    async def list_systems(self, limit: int = 50, offset: int = 0) -> m.SystemsPublic:
        return await self.send(ops.list_systems(limit, offset))

    async def read_system(self, system_id: str, revision: int | None = None) -> m.SystemPublic:
        """A stored system; of revision ``revision`` when given (SPEC §8.1), else the current one."""
        return await self.send(ops.read_system(system_id, revision))

    async def revise_system(self, system_id: str, definition: c.Body) -> m.SystemRevised:
        """``PUT /v1/systems/{id}``: a new full definition as the system's next revision, with what
        changed. Not retried (a repeat would store another revision)."""
        return await self.send(ops.revise_system(system_id, definition))

    async def list_system_revisions(self, system_id: str, limit: int = 50,
                                    offset: int = 0) -> m.SystemRevisionsPublic:
        """The system's revisions, newest first."""
        return await self.send(ops.list_system_revisions(system_id, limit, offset))

    async def delete_system(self, system_id: str) -> None:
        """Delete a system no asset uses (409 otherwise). Not retried (see docs/client.md)."""
        await self.send(ops.delete_system(system_id))

    async def read_system_coupling(self, system_id: str, revision: int | None = None) -> m.CouplingPublic:
        return await self.send(ops.read_system_coupling(system_id, revision))

    @overload
    async def read_system_graph(self, system_id: str, format: Literal["json"] = "json",
                                revision: int | None = None) -> m.GraphPublic: ...
    @overload
    async def read_system_graph(self, system_id: str, format: Literal["graphml", "dot"],
                                revision: int | None = None) -> str: ...

    async def read_system_graph(self, system_id: str, format: str = "json",
                                revision: int | None = None) -> m.GraphPublic | str:
        """The coupling network (of revision ``revision`` when given): node-link JSON as a model,
        GraphML or DOT as text."""
        return await self.send(ops.read_system_graph(system_id, format, revision))

    async def read_system_allocation(self, system_id: str, budget: int,
                               units: Iterable[str] | str | None = None) -> m.AllocationPublic:
        return await self.send(ops.read_system_allocation(system_id, budget, units))

    @overload
    async def import_system(self, xfmv: bytes, options: Mapping[str, Any] | None = None,
                            filename: str = "model.xfmv", system_id: None = None) -> m.SystemImported: ...
    @overload
    async def import_system(self, xfmv: bytes, options: Mapping[str, Any] | None = None,
                            filename: str = "model.xfmv", *, system_id: str) -> m.SystemRevisedImported: ...

    async def import_system(self, xfmv: bytes, options: Mapping[str, Any] | None = None, filename: str = "model.xfmv",
                            system_id: str | None = None) -> m.SystemImported | m.SystemRevisedImported:
        """``POST /v1/systems/import``: an ``.xfmv`` file, with optional JSON options (multipart), as a
        new system; with ``system_id``, as that system's next revision (SPEC §8.1)."""
        return await self.send(ops.import_system(xfmv, options, filename, system_id))

    async def export_system(self, system_id: str, revision: int | None = None) -> bytes:
        """The stored system (of revision ``revision`` when given) as an ``.xfmv`` file."""
        return await self.send(ops.export_system(system_id, revision))
