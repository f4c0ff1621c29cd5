"""KML (Google Earth) of a plan: the flown path, the seed, the waypoints.

Altitudes: lines and waypoints are drawn at their altitude relative to home with
``altitudeMode`` ``relativeToGround`` (Google Earth has no "relative to home"; over flat ground
the two agree); the ArduPilot home item is drawn at ground level.
"""

from __future__ import annotations

import logging
import re
from os import PathLike
from pathlib import Path
from xml.sax.saxutils import escape as _xml_escape

import numpy as np
from numpy.typing import ArrayLike

from gcs_planner.frames import LocalFrame
from gcs_planner.mission.geojson import POSITION_COMMANDS
from gcs_planner.mission.items import Firmware, MavCmd, MissionPlan

log = logging.getLogger(__name__)

_COMMAND_NAMES = {int(c): c.name for c in MavCmd}
# characters XML 1.0 cannot hold at all (C0 controls but tab/newline/return, surrogates,
# U+FFFE/U+FFFF): dropped from names rather than written as an ill-formed document
_XML_INVALID = re.compile("[\x00-\x08\x0b\x0c\x0e-\x1f\ud800-\udfff\ufffe\uffff]")


def escape(text: str) -> str:
    """XML-escaped text with the characters XML cannot carry removed."""
    return _xml_escape(_XML_INVALID.sub("", str(text)))


def _coords(frame: LocalFrame, xy: ArrayLike, alt_m: float) -> str:
    arr = np.asarray(xy, float).reshape(-1, 2)
    lat, lon, _ = frame.enu_to_geodetic(arr[:, 0], arr[:, 1], 0.0)
    return " ".join(f"{float(b):.8f},{float(a):.8f},{alt_m:.2f}"
                    for a, b in zip(np.atleast_1d(lat), np.atleast_1d(lon), strict=True))


def _line(name: str, style: str, coords: str, mode: str) -> str:
    return (f"<Placemark><name>{escape(name)}</name><styleUrl>#{style}</styleUrl>"
            f"<LineString><tessellate>1</tessellate><altitudeMode>{mode}</altitudeMode>"
            f"<coordinates>{coords}</coordinates></LineString></Placemark>")


def kml_document(
    mission: MissionPlan | None = None,
    *,
    frame: LocalFrame,
    path_xy_m: ArrayLike | None = None,
    seed_xy_m: ArrayLike | None = None,
    alt_rel_home_m: float | None = None,
    name: str = "gcs-planner",
) -> str:
    """The KML text (see the module docstring).

    Parameters
    ----------
    mission : MissionPlan, optional
        Positioned items become placemarks, joined by a "mission legs" line.
    frame : LocalFrame
        ENU frame of the ``*_xy_m`` arrays.
    path_xy_m, seed_xy_m : array (N, 2), optional
        Flown path / seed, ENU metres.
    alt_rel_home_m : float, optional
        Altitude of the path lines; default the mission's first waypoint altitude (else 0,
        clamped to ground).
    name : str
        Document name.
    """
    points = []
    legs = []
    if mission is not None:
        for item in mission.items:
            if not item.is_global or item.command not in POSITION_COMMANDS:
                continue
            is_home = mission.firmware is Firmware.ARDUPILOT and item.seq == 0
            alt = 0.0 if is_home else item.z
            label = "home" if is_home else f"{item.seq} {_COMMAND_NAMES.get(item.command, item.command)}"
            points.append(
                f"<Placemark><name>{escape(label)}</name><styleUrl>#wp</styleUrl><Point>"
                f"<altitudeMode>relativeToGround</altitudeMode><coordinates>"
                f"{item.lon_deg:.7f},{item.lat_deg:.7f},{alt:.2f}</coordinates></Point></Placemark>")
            if not is_home:
                legs.append(f"{item.lon_deg:.7f},{item.lat_deg:.7f},{item.z:.2f}")
            if alt_rel_home_m is None and not is_home and item.command == int(MavCmd.NAV_WAYPOINT):
                alt_rel_home_m = item.z
    mode = "relativeToGround" if alt_rel_home_m else "clampToGround"
    alt = float(alt_rel_home_m or 0.0)
    body = []
    if path_xy_m is not None:
        body.append(_line("flown path", "path", _coords(frame, path_xy_m, alt), mode))
    if seed_xy_m is not None:
        body.append(_line("seed path", "seed", _coords(frame, seed_xy_m, alt), mode))
    if len(legs) >= 2:
        body.append(_line("mission legs", "legs", " ".join(legs), "relativeToGround"))
    if points:
        body.append("<Folder><name>waypoints</name>" + "".join(points) + "</Folder>")
    styles = (
        '<Style id="path"><LineStyle><color>ff0000ff</color><width>3</width></LineStyle></Style>'
        '<Style id="seed"><LineStyle><color>ffff8800</color><width>2</width></LineStyle></Style>'
        '<Style id="legs"><LineStyle><color>ff00ffff</color><width>2</width></LineStyle></Style>'
        '<Style id="wp"><IconStyle><scale>0.8</scale></IconStyle></Style>'
    )
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            '<kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
            f"<name>{escape(name)}</name>{styles}{''.join(body)}</Document></kml>\n")


def write_kml(
    path: str | PathLike,
    mission: MissionPlan | None = None,
    *,
    frame: LocalFrame,
    path_xy_m: ArrayLike | None = None,
    seed_xy_m: ArrayLike | None = None,
    alt_rel_home_m: float | None = None,
    name: str = "gcs-planner",
) -> Path:
    """Write :func:`kml_document` to ``path``; returns the path."""
    path = Path(path)
    path.write_text(kml_document(mission, frame=frame, path_xy_m=path_xy_m, seed_xy_m=seed_xy_m,
                                 alt_rel_home_m=alt_rel_home_m, name=name), encoding="utf-8")
    log.info("wrote %s", path)
    return path
