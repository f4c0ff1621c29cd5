"""Comparing an uploaded mission with what the vehicle reads back, within tolerances.

degE7 coordinates to ±1 count (float32 rounding when the read-back came as legacy MISSION_ITEM),
floats to a relative 1e-5, frames by datum, ``current`` not compared (the vehicle reports its own
current item), ArduPilot's home item (seq 0 of a mission) by command only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gcs_planner.errors import LinkError
from gcs_planner.mission.items import GLOBAL_FRAMES, Firmware, MissionItem, MissionType

#: Frames that mean the same datum (the _INT variant only changes the x/y encoding).
_FRAME_CLASS = {0: 0, 5: 0, 3: 3, 6: 3, 10: 10, 11: 10}


class ReadbackMismatch(LinkError):
    """The mission read back from the vehicle differs from what was uploaded."""

    def __init__(self, message: str, *, mismatches: Sequence[ItemMismatch] = (),
                 endpoint: str | None = None) -> None:
        self.mismatches = tuple(mismatches)
        super().__init__(message, endpoint=endpoint)


@dataclass(frozen=True)
class ItemMismatch:
    """One difference between an uploaded item and its read-back (``seq`` -1: the count)."""

    seq: int
    field: str
    sent: object
    received: object

    def __str__(self) -> str:
        if self.seq < 0:
            return f"item count: sent {self.sent}, vehicle has {self.received}"
        return f"item {self.seq} {self.field}: sent {self.sent!r}, vehicle has {self.received!r}"


@dataclass(frozen=True)
class Tolerances:
    """Read-back comparison tolerances: degE7 x/y (counts), floats relative (and absolute)."""

    dege7: int = 1
    rel: float = 1e-5
    abs: float = 1e-6


def _floats_close(a: float, b: float, tol: Tolerances) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    return abs(a - b) <= max(tol.abs, tol.rel * max(abs(a), abs(b)))


def _xy_tolerance(value: int, frame: int, tol: Tolerances, float32_xy: bool) -> float:
    if not float32_xy:
        return tol.dege7
    scale = 1e7 if frame in GLOBAL_FRAMES else 1.0
    spacing = float(np.spacing(np.float32(abs(value) / scale))) * scale
    return max(tol.dege7, math.ceil(spacing))


def compare_items(
    sent: Sequence[MissionItem],
    received: Sequence[MissionItem],
    *,
    firmware: Firmware | None = None,
    tolerances: Tolerances = Tolerances(),
    float32_xy: bool = False,
) -> list[ItemMismatch]:
    """Differences between an uploaded list and its read-back, within ``tolerances``.

    ``float32_xy``: the read-back came as legacy MISSION_ITEM (x/y as float32 degrees), so x/y
    are compared to within the float32 rounding of the value.

    ``current`` is not compared (the vehicle reports its own current item).  Frames compare by
    datum (``GLOBAL_RELATIVE_ALT`` equals ``GLOBAL_RELATIVE_ALT_INT``).  For ArduPilot missions
    the home item (seq 0) is compared by command only: the firmware rewrites it with its home.
    """
    out: list[ItemMismatch] = []
    if len(sent) != len(received):
        out.append(ItemMismatch(-1, "count", len(sent), len(received)))
    for a, b in zip(sent, received, strict=False):
        home = (
            firmware is Firmware.ARDUPILOT and a.mission_type == MissionType.MISSION and a.seq == 0
        )
        if b.seq != a.seq:
            out.append(ItemMismatch(a.seq, "seq", a.seq, b.seq))
        if b.command != a.command:
            out.append(ItemMismatch(a.seq, "command", a.command, b.command))
            continue
        if home:
            continue
        if _FRAME_CLASS.get(a.frame, a.frame) != _FRAME_CLASS.get(b.frame, b.frame):
            out.append(ItemMismatch(a.seq, "frame", a.frame, b.frame))
        if a.autocontinue != b.autocontinue:
            out.append(ItemMismatch(a.seq, "autocontinue", a.autocontinue, b.autocontinue))
        if int(a.mission_type) != int(b.mission_type):
            out.append(ItemMismatch(a.seq, "mission_type", int(a.mission_type), int(b.mission_type)))
        for name in ("param1", "param2", "param3", "param4", "z"):
            va, vb = getattr(a, name), getattr(b, name)
            if not _floats_close(va, vb, tolerances):
                out.append(ItemMismatch(a.seq, name, va, vb))
        for name in ("x", "y"):
            va, vb = getattr(a, name), getattr(b, name)
            if abs(va - vb) > _xy_tolerance(va, a.frame, tolerances, float32_xy):
                out.append(ItemMismatch(a.seq, name, va, vb))
    return out
