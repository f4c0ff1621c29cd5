"""gcs_planner.link — the MAVLink shell: connection strings, transports (pymavlink, in-memory,
replay), the mission protocol client, vehicle commands and the offboard streamer.

The main names are importable from here, lazily (importing this package does not import
pymavlink's ``mavutil`` or open anything)::

    from gcs_planner.link import open_transport, MemoryTransport, FakeClock, MissionClient
"""

from __future__ import annotations

import importlib
from typing import Any

_EXPORTS = {
    "open_transport": "gcs_planner.link.pymavlink_transport",
    "PymavlinkTransport": "gcs_planner.link.pymavlink_transport",
    "HeartbeatSender": "gcs_planner.link.pymavlink_transport",
    "parse_connection": "gcs_planner.link.connection",
    "ConnectionSpec": "gcs_planner.link.connection",
    "MemoryTransport": "gcs_planner.link.memory",
    "FakeClock": "gcs_planner.link.memory",
    "MissionClient": "gcs_planner.link.mission_client",
    "UploadResult": "gcs_planner.link.mission_client",
    "ReadbackMismatch": "gcs_planner.link.mission_client",
    "compare_items": "gcs_planner.link.mission_client",
    "OffboardStreamer": "gcs_planner.link.offboard",
    "VehicleCommander": "gcs_planner.link.vehicle",
    "MissionFollower": "gcs_planner.link.vehicle",
    "FlightMode": "gcs_planner.link.vehicle",
    "wait_vehicle": "gcs_planner.link.vehicle",
    "VehicleSession": "gcs_planner.link.session",
    "load_plan": "gcs_planner.link.plan_source",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        raise AttributeError(f"module 'gcs_planner.link' has no attribute {name!r}")
    return getattr(importlib.import_module(module), name)
