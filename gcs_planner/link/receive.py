"""Receiving from one target vehicle: filter by source and target ids, wait on the transport clock.

Both the mission client and the command helpers wait the same way: read messages until one of
the wanted types arrives from the target system/component and addressed to us (or broadcast), or
until a deadline on the transport's clock passes.  Everything else is handed to an optional
``observer`` (telemetry, STATUSTEXT) and otherwise ignored.
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Collection
from typing import Any

from gcs_planner.link.transport import Transport

log = logging.getLogger(__name__)


def own_ids(transport: Transport) -> tuple[int, int]:
    """``(system, component)`` ids this transport sends with."""
    mav = transport.mav
    return int(mav.srcSystem), int(mav.srcComponent)


def is_from_target(msg: Any, target_system: int, target_component: int) -> bool:
    """True when ``msg`` comes from the target (component 0 = any component of that system)."""
    if msg.get_srcSystem() != target_system:
        return False
    return target_component == 0 or msg.get_srcComponent() == target_component


def is_addressed_to(msg: Any, system: int, component: int) -> bool:
    """True when ``msg`` has no target fields, or they name us or broadcast (0)."""
    target_system = getattr(msg, "target_system", 0)
    if target_system not in (0, system):
        return False
    target_component = getattr(msg, "target_component", 0)
    return target_component in (0, component)


class TargetReceiver:
    """Waits for messages of given types from one target on one transport.

    Parameters
    ----------
    transport : Transport
    target_system, target_component : int
        The vehicle (``target_component`` 0 accepts any component of ``target_system``).
    observer : callable, optional
        Called with every message read that is not returned (telemetry, other traffic).
    """

    def __init__(
        self,
        transport: Transport,
        target_system: int,
        target_component: int,
        *,
        observer: Callable[[Any], None] | None = None,
    ) -> None:
        self.transport = transport
        self.target_system = int(target_system)
        self.target_component = int(target_component)
        self.observer = observer
        self.own_system, self.own_component = own_ids(transport)

    def wait_for(
        self,
        types: Collection[str],
        deadline_s: float,
        accept: Callable[[Any], bool] | None = None,
    ) -> Any | None:
        """The first message of one of ``types`` from the target, addressed to us and passing
        ``accept``; ``None`` once the transport clock reaches ``deadline_s`` (s)."""
        clock = self.transport.clock
        while True:
            remaining_s = deadline_s - clock.monotonic()
            if remaining_s <= 0:
                return None
            msg = self.transport.recv(remaining_s)
            if msg is None:
                continue
            msg_type = msg.get_type()
            if msg_type == "BAD_DATA":
                continue
            wanted = (
                msg_type in types
                and is_from_target(msg, self.target_system, self.target_component)
                and is_addressed_to(msg, self.own_system, self.own_component)
                and (accept is None or accept(msg))
            )
            if wanted:
                return msg
            if self.observer is not None:
                self.observer(msg)
            if msg_type in types:
                log.debug("ignored %s (not ours or not accepted): %s", msg_type, msg)
