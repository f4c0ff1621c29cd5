"""Coordinate reference systems of a map file: a GeoJSON ``crs`` member naming anything but
WGS84 lon/lat, or coordinates that cannot be lon/lat, are refused with how to convert them
(used by :mod:`gcs_planner.maps.citymap`)."""

from __future__ import annotations

from typing import Any

from gcs_planner.errors import GeodataError

#: ``crs`` names accepted as WGS84 longitude/latitude.
WGS84_CRS_NAMES = frozenset({
    "urn:ogc:def:crs:ogc:1.3:crs84", "urn:ogc:def:crs:ogc::crs84", "ogc:crs84", "crs84",
    "epsg:4326", "urn:ogc:def:crs:epsg::4326", "urn:ogc:def:crs:epsg:6.6:4326",
    "http://www.opengis.net/def/crs/ogc/1.3/crs84", "http://www.opengis.net/def/crs/epsg/0/4326",
})


#: How to convert a file to WGS84 lon/lat (the message of a projected or non-WGS84 file).
CONVERT_HINT = ("convert it to WGS84 lon/lat first, e.g. `ogr2ogr -t_srs EPSG:4326 out.geojson "
                "in.geojson` (GDAL) or geopandas' `to_crs(4326)`")


def describe_crs(crs_name: str) -> str:
    """``'urn:ogc:def:crs:EPSG::2263'`` → ``"'urn:ogc:def:crs:EPSG::2263' (EPSG:2263, NAD83 /
    New York Long Island (ftUS), units US survey foot)"`` when pyproj knows it, else the name
    as given."""
    try:
        from pyproj import CRS
        from pyproj.exceptions import CRSError

        try:
            crs = CRS.from_user_input(crs_name)
        except CRSError:
            return repr(crs_name)
        code = crs.to_epsg()
        axis = crs.axis_info[0] if crs.axis_info else None
        units = f", units {axis.unit_name}" if axis is not None and axis.unit_name else ""
        epsg = f"EPSG:{code}, " if code and crs_name.upper() != f"EPSG:{code}" else ""
        return f"{crs_name!r} ({epsg}{crs.name}{units})"
    except Exception:  # noqa: BLE001 - naming the CRS is best effort; the error stands anyway
        return repr(crs_name)


def _check_crs(crs: Any, *, path: str | None, index: int | None) -> None:
    if crs is None:
        return
    crs_name = None
    if isinstance(crs, dict) and isinstance(crs.get("properties"), dict):
        crs_name = crs["properties"].get("name")
    if not isinstance(crs_name, str) or crs_name.strip().lower() not in WGS84_CRS_NAMES:
        what = describe_crs(crs_name.strip()) if isinstance(crs_name, str) else repr(crs)
        raise GeodataError(
            f"the file's coordinates are in {what}, not WGS84 lon/lat (RFC 7946 GeoJSON); "
            f"{CONVERT_HINT}", path=path, feature_index=index, field="crs")


#: Beyond these magnitudes a coordinate is no angle at all: projected metres or feet.
PROJECTED_MIN_ABS = 360.0


def _out_of_range_hint(lon: float, lat: float) -> str:
    """Why a position is not lon/lat: projected (metres or feet), swapped, or just out of range."""
    shown = f"[{lon:.10g}, {lat:.10g}]"
    if abs(lon) > PROJECTED_MIN_ABS or abs(lat) > PROJECTED_MIN_ABS:
        return (f"coordinate {shown} is not lon/lat: the file looks projected (metres or feet, "
                f"for example EPSG:2263 NY State Plane feet in New York City open data) and "
                f"names no 'crs'; {CONVERT_HINT} (with -s_srs EPSG:NNNN, the file's own CRS)")
    if -90.0 <= lon <= 90.0 and -180.0 <= lat <= 180.0:
        return (f"coordinate {shown} has latitude {lat:.10g} outside [-90, 90] but would be "
                f"valid swapped: GeoJSON positions are [lon, lat], is the file [lat, lon]?")
    return (f"coordinate {shown} out of range (lon within [-180, 180], lat within [-90, 90]; "
            f"is the file projected, or lat/lon swapped?)")
