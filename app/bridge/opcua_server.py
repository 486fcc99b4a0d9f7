"""Results out to OPC UA (docs/bridge.md, "Results out", ``[publish.opcua]``): an OPC UA server the
bridge exposes, whose variables hold each mapped component's RUL summary and crack estimate, written
after each reading the service stored (by the results thread, as the broker's RUL summaries are).

The address space: ``Objects/Resonance/{asset}/{component}/`` with the Double variables of
:data:`VARIABLES` (NaN until the first reading of the component is stored), each with the string
node id ``Resonance.{asset}.{component}.{name}`` in the mapping's namespace. They are read-only to
clients. The server is asyncua's (``asyncua.sync.Server``: its event loop in a thread of its own,
so the results thread writes with plain calls); security mode None, anonymous, as the bridge's
OPC UA client (docs/bridge.md, "OPC UA"). asyncua builds its standard address space in seconds
(5 s measured on the bench machine, 20 s when it was loaded), so the server is built in a thread
of its own and the readings' path does not wait for it; the results due meanwhile stay due.
"""

from __future__ import annotations

import logging
import math
import threading
from collections.abc import Iterable
from datetime import datetime, timezone
from typing import TYPE_CHECKING, Any

from app.bridge.results import QUANTILES, quantile_of

if TYPE_CHECKING:
    from app.bridge.mapping import OpcUaServerSettings
    from app.client import models as m

log = logging.getLogger("app.bridge.opcua_server")

#: the variables of each component: name → what it holds
VARIABLES = {
    "RulMedian": "the RUL's median, cycles from the component's clock",
    "RulQ05": "the RUL's 5 % quantile, cycles",
    "RulQ95": "the RUL's 95 % quantile, cycles",
    "CyclesNow": "the component's cycles now (the RUL's clock)",
    "AsOfCycles": "the cycles of the last reading the estimate has taken in",
    "CrackLength": "the crack length estimate (the posterior median), m",
    "CrackLengthQ025": "the crack length's 2.5 % quantile, m",
    "CrackLengthQ975": "the crack length's 97.5 % quantile, m",
}


def node_id(namespace_index: int, asset: str, component: str, name: str) -> str:
    """The node id of one component's variable (``ns=…;s=Resonance.{asset}.{component}.{name}``)."""
    return f"ns={namespace_index};s=Resonance.{asset}.{component}.{name}"


def values_of(rul: m.ComponentRul, state: m.ComponentState | None) -> dict[str, float]:
    """The variables' values for one component: its RUL summary and, when given, its crack state."""
    stats = rul.rul_cycles
    named = {name: quantile_of(stats, q) for q, name in QUANTILES.items()}
    values = {"RulMedian": stats.median, "RulQ05": named["q05"], "RulQ95": named["q95"],
              "CyclesNow": rul.cycles_now, "AsOfCycles": rul.as_of_cycles}
    if state is not None:
        values.update(CrackLength=state.crack_m.q50, CrackLengthQ025=state.crack_m.q025,
                      CrackLengthQ975=state.crack_m.q975)
    return {k: math.nan if v is None else float(v) for k, v in values.items()}


class ResultsServer:
    """The OPC UA server of ``[publish.opcua]``, with a folder per mapped asset and component."""

    def __init__(self, settings: OpcUaServerSettings, components: Iterable[tuple[str, str]]) -> None:
        self.settings = settings
        self.components = tuple(dict.fromkeys(components))
        self.namespace_index: int | None = None
        self._server: Any = None
        self._nodes: dict[tuple[str, str, str], Any] = {}
        self.updated_at: datetime | None = None
        self._ready = threading.Event()
        self.failed: BaseException | None = None
        self._thread = threading.Thread(target=self._build, name="bridge-opcua-server", daemon=True)

    def start(self) -> None:
        """Build the server and listen, in a thread of its own (:attr:`ready` once it listens)."""
        self._thread.start()

    @property
    def ready(self) -> bool:
        return self._ready.is_set()

    @property
    def alive(self) -> bool:
        return self.failed is None

    def wait_ready(self, timeout: float) -> bool:
        return self._ready.wait(timeout)

    def _build(self) -> None:
        try:
            self._serve()
        except BaseException as exc:  # logged, and /healthz turns 503
            self.failed = exc
            log.exception("the OPC UA server of [publish.opcua] cannot serve at %s", self.settings.endpoint)
            self._stop_server()

    def _serve(self) -> None:
        """Build the address space and listen on the endpoint."""
        from asyncua import ua
        from asyncua.sync import Server

        server = self._server = Server()
        server.set_endpoint(self.settings.endpoint)
        server.set_server_name("Resonance bridge")
        server.set_security_policy([ua.SecurityPolicyType.NoSecurity])
        index = server.register_namespace(self.settings.namespace)
        root = server.nodes.objects.add_folder(f"ns={index};s=Resonance", f"{index}:Resonance")
        assets: dict[str, Any] = {}
        for asset, component in self.components:
            if asset not in assets:
                assets[asset] = root.add_folder(f"ns={index};s=Resonance.{asset}", f"{index}:{asset}")
            folder = assets[asset].add_folder(f"ns={index};s=Resonance.{asset}.{component}", f"{index}:{component}")
            for name, what in VARIABLES.items():
                var = folder.add_variable(node_id(index, asset, component, name), f"{index}:{name}", math.nan,
                                          varianttype=ua.VariantType.Double)
                var.write_attribute(ua.AttributeIds.Description,
                                    ua.DataValue(ua.Variant(ua.LocalizedText(what), ua.VariantType.LocalizedText)))
                self._nodes[(asset, component, name)] = var
        server.start()
        self.namespace_index = index
        self._ready.set()
        log.info("serving results over OPC UA at %s (namespace %s, index %d)", self.settings.endpoint,
                 self.settings.namespace, index, extra={"fields": {"endpoint": self.settings.endpoint}})

    def write(self, asset: str, component: str, rul: m.ComponentRul, state: m.ComponentState | None) -> bool:
        """Write one component's variables; ``False`` for a component the server has no folder of (or
        before the server is :attr:`ready`)."""
        if not self.ready or (asset, component, "RulMedian") not in self._nodes:
            return False
        for name, value in values_of(rul, state).items():
            self._nodes[(asset, component, name)].write_value(value)
        self.updated_at = datetime.now(timezone.utc)
        return True

    def stop(self, timeout: float = 60.0) -> None:
        """Stop serving (after the build, if it is still going)."""
        if self._thread.is_alive():
            self._thread.join(timeout)
        self._stop_server()

    def _stop_server(self) -> None:
        server, self._server = self._server, None
        if server is not None:
            try:
                server.stop()
            except Exception:  # never started, or half built: its loop is stopped all the same
                server.tloop.stop()
