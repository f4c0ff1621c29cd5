"""What a recorded log holds: the :class:`LogReport` data model (pure data, frozen).

Filled by :mod:`gcs_planner.replay.logread` (``.tlog``) and :mod:`gcs_planner.replay.logread_onboard`
(DataFlash ``.bin``, PX4 ``.ulg``); the transfers are
:class:`~gcs_planner.replay.transfers.MissionTransfer` and the tracks
:class:`~gcs_planner.replay.conformance.FlownTrack`.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum

from gcs_planner.frames import GeoPoint
from gcs_planner.replay.conformance import FlownTrack
from gcs_planner.replay.transfers import MissionTransfer, TransferDirection

AUTOPILOT_INVALID = 8
AUTOPILOT_ARDUPILOT = 3
AUTOPILOT_PX4 = 12
MAV_TYPE_GCS = 6


class LogFormat(Enum):
    TLOG = "tlog"
    DATAFLASH = "dataflash"
    ULOG = "ulog"


@dataclass(frozen=True)
class LogWarning:
    """Something wrong in the log; ``offset_byte`` says where (``None`` if unknown)."""

    message: str
    offset_byte: int | None = None

    def __str__(self) -> str:
        return self.message if self.offset_byte is None else \
            f"byte {self.offset_byte}: {self.message}"


@dataclass(frozen=True)
class SystemSeen:
    """One MAVLink system/component seen in the log.

    ``autopilot``/``vehicle_type`` are HEARTBEAT's MAV_AUTOPILOT/MAV_TYPE numbers (``None`` when
    it sent no heartbeat); ``mavlink_versions`` come from the packets' magic bytes.
    """

    system: int
    component: int
    autopilot: int | None
    autopilot_name: str | None
    vehicle_type: int | None
    vehicle_type_name: str | None
    vehicle_types: tuple[int, ...]
    mavlink_versions: tuple[int, ...]
    packets_v1: int
    packets_v2: int
    heartbeats: int
    firmware: str | None = None

    @property
    def is_gcs(self) -> bool:
        return self.vehicle_type == MAV_TYPE_GCS

    @property
    def is_vehicle(self) -> bool:
        return (self.autopilot is not None and self.autopilot != AUTOPILOT_INVALID
                and self.vehicle_type != MAV_TYPE_GCS)


@dataclass(frozen=True)
class ModeChange:
    """The vehicle's flight mode changed (decoded from its custom mode)."""

    t_s: float
    system: int
    component: int
    mode: str
    custom_mode: int
    base_mode: int


@dataclass(frozen=True)
class ArmingChange:
    t_s: float
    system: int
    armed: bool


@dataclass(frozen=True)
class ItemEvent:
    """A mission item reached (MISSION_ITEM_REACHED) or started (MISSION_CURRENT change, CMD)."""

    t_s: float
    system: int
    seq: int


@dataclass(frozen=True, eq=False)
class LogReport:
    """Everything read from one log (pure data; times are seconds from the log's first record).

    ``start_unix_s`` is the first record's wall-clock time. ``message_counts`` lists
    (message name, count) most frequent first. ``tracks`` holds one :class:`FlownTrack` per
    vehicle system.
    """

    path: str
    format: LogFormat
    size_bytes: int
    bytes_read: int
    start_unix_s: float | None
    duration_s: float
    packets: int
    packets_v1: int
    packets_v2: int
    message_counts: tuple[tuple[str, int], ...]
    systems: tuple[SystemSeen, ...]
    transfers: tuple[MissionTransfer, ...]
    mode_changes: tuple[ModeChange, ...]
    arming: tuple[ArmingChange, ...]
    items_reached: tuple[ItemEvent, ...]
    items_started: tuple[ItemEvent, ...]
    tracks: tuple[FlownTrack, ...]
    homes: tuple[tuple[int, GeoPoint], ...] = ()
    banners: tuple[str, ...] = ()
    warnings: tuple[LogWarning, ...] = ()
    unreadable_bytes: int = 0

    @property
    def mavlink_versions(self) -> tuple[int, ...]:
        return tuple(v for v, n in ((1, self.packets_v1), (2, self.packets_v2)) if n)

    def main_track(self) -> FlownTrack | None:
        """The track with the most samples (``None`` if there is none)."""
        return max(self.tracks, key=len) if self.tracks else None

    def downloads(self) -> tuple[MissionTransfer, ...]:
        return tuple(t for t in self.transfers if t.direction is TransferDirection.DOWNLOAD)

    def uploads(self) -> tuple[MissionTransfer, ...]:
        return tuple(t for t in self.transfers if t.direction is TransferDirection.UPLOAD)
