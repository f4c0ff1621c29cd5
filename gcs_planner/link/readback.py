"""Comparing an uploaded mission with what the vehicle reads back, within tolerances and the
firmware's storage rules (:mod:`gcs_planner.link.firmware_rules`).

degE7 coordinates to ±1 count (float32 rounding when the read-back came as legacy MISSION_ITEM),
floats to a relative 1e-5 of the value the firmware stores, frames by datum, ``current`` not
compared (the vehicle reports its own current item), ArduPilot's home item (seq 0 of a mission)
by command and frame only.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from gcs_planner.errors import LinkError
from gcs_planner.link.firmware_rules import expected_readback, rules_for
from gcs_planner.mission.items import GLOBAL_FRAMES, Firmware, MissionItem, VehicleKind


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


def _angles_close(a: float, b: float, tol: Tolerances) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    d = (a - b + 180.0) % 360.0 - 180.0
    return abs(d) <= max(1e-3, tol.rel * 360.0)


def compare_items(
    sent: Sequence[MissionItem],
    received: Sequence[MissionItem],
    *,
    firmware: Firmware | None = None,
    vehicle: VehicleKind | None = None,
    tolerances: Tolerances = Tolerances(),
    float32_xy: bool = False,
) -> list[ItemMismatch]:
    """Differences between an uploaded list and its read-back, within ``tolerances`` and the
    firmware's storage rules (:mod:`gcs_planner.link.firmware_rules`).

    Every item is compared with what the firmware *stores* for it (its frames, the parameters it
    keeps and their precision, seq 0 as home on ArduPilot), never with "anything goes": a moved
    waypoint, another command, another altitude datum or a changed kept parameter is a mismatch.
    Without a ``firmware`` the generic convention applies (fields as sent, frames by datum).
    ArduPilot rules depend on the vehicle; with ``vehicle`` None both are tried and the closer
    one is reported.

    ``float32_xy``: the read-back came as legacy MISSION_ITEM (x/y as float32 degrees), so x/y
    are compared to within the float32 rounding of the value.  ``current`` is not compared (the
    vehicle reports its own current item).
    """
    if firmware is Firmware.ARDUPILOT and vehicle is None:
        tries = [compare_items(sent, received, firmware=firmware, vehicle=v,
                               tolerances=tolerances, float32_xy=float32_xy)
                 for v in (VehicleKind.COPTER, VehicleKind.PLANE)]
        return min(tries, key=len)
    rules = rules_for(firmware, vehicle)
    out: list[ItemMismatch] = []
    if len(sent) != len(received):
        out.append(ItemMismatch(-1, "count", len(sent), len(received)))
    for a, b in zip(sent, received, strict=False):
        if b.seq != a.seq:
            out.append(ItemMismatch(a.seq, "seq", a.seq, b.seq))
        if b.command != a.command:
            out.append(ItemMismatch(a.seq, "command", a.command, b.command))
            continue
        exp = expected_readback(rules, a)
        want = exp.item
        # the frame the firmware stores, or exactly the one sent (as for every other field)
        if b.frame not in exp.frames and b.frame != a.frame:
            out.append(ItemMismatch(a.seq, "frame", a.frame, b.frame))
        if exp.home:
            continue
        # each field must be what the firmware stores, or exactly what was sent (a vehicle
        # that keeps more than the firmware does is not wrong); nothing else
        if b.autocontinue not in (a.autocontinue, want.autocontinue):
            out.append(ItemMismatch(a.seq, "autocontinue", a.autocontinue, b.autocontinue))
        if int(a.mission_type) != int(b.mission_type):
            out.append(ItemMismatch(a.seq, "mission_type", int(a.mission_type), int(b.mission_type)))
        for name in ("param1", "param2", "param3", "param4"):
            va, vw, vb = getattr(a, name), getattr(want, name), getattr(b, name)
            close = _angles_close if name in exp.yaw_params else _floats_close
            if not (close(vw, vb, tolerances) or close(va, vb, tolerances)):
                out.append(ItemMismatch(a.seq, name, va, vb))
        z_ok = _floats_close(a.z, b.z, tolerances) or _floats_close(want.z, b.z, tolerances) or (
            exp.z_tolerance_m > 0
            and abs(want.z - b.z) <= exp.z_tolerance_m + 1e-6 * max(1.0, abs(want.z)))
        if not z_ok:
            out.append(ItemMismatch(a.seq, "z", a.z, b.z))
        for name in ("x", "y"):
            va, vw, vb = getattr(a, name), getattr(want, name), getattr(b, name)
            tol = _xy_tolerance(va, a.frame, tolerances, float32_xy)
            if abs(va - vb) > tol and abs(vw - vb) > tol:
                out.append(ItemMismatch(a.seq, name, va, vb))
    return out


def storage_notes(sent: Sequence[MissionItem], *, firmware: Firmware | None,
                  vehicle: VehicleKind | None) -> list[str]:
    """What the firmware's storage changes in ``sent`` (a loiter radius in whole metres, a
    dropped parameter), one line per change, for the upload's notes."""
    rules = rules_for(firmware, vehicle)
    if rules is None:
        return []
    return [line for item in sent for line in expected_readback(rules, item).losses]
