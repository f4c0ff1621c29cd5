"""The plain one-ring polygons of a FeatureCollection, validated together.

Most footprint files are one ring of plain ``[lon, lat]`` number pairs per feature.  Checking
each ring's positions in its own Python call cost most of the loader's time on a 60K-segment
city; here the type, length, range, closure and distinct-position checks run once over every
such ring (C-level set tests and numpy).  A feature is *plain* when the per-feature path of
:mod:`gcs_planner.maps.citymap` would accept its ring and defer its polygon to the vectorised
build without raising; anything else (holes, several polygons, a bad position, a ring out of
range or with fewer than 3 distinct positions, a ``crs`` member) is left to that path, which
names the fault exactly as before.  Float conversion can only merge positions, never split
them, and only in-range coordinates are accepted here (where integers convert exactly), so a
ring accepted here is one the per-feature path accepts with the same closure flag.
"""

from __future__ import annotations

from collections import Counter
from itertools import chain
from typing import Any

import numpy as np

_LIST = {list}
_PAIR = {2}
_NUMBERS = frozenset({float, int})


def _ring_of(feature: Any) -> list | None:
    """The ring of a feature that is a plain one-ring Polygon (or MultiPolygon of one)."""
    if not isinstance(feature, dict) or feature.get("type") != "Feature":
        return None
    if feature.get("crs") is not None:
        return None
    props = feature.get("properties")
    if props is not None and not isinstance(props, dict):
        return None
    geometry = feature.get("geometry")
    if not isinstance(geometry, dict):
        return None
    gtype = geometry.get("type")
    coords = geometry.get("coordinates")
    if not isinstance(coords, list) or not coords:
        return None
    if gtype == "Polygon":
        rings = coords
    elif gtype == "MultiPolygon":
        if len(coords) != 1:
            return None
        rings = coords[0]
    else:
        return None
    if not isinstance(rings, list) or len(rings) != 1:
        return None
    ring = rings[0]
    return ring if isinstance(ring, list) and ring else None


def _plain(ring: list) -> bool:
    """Every position a list of exactly two ints or floats (no bool, no string, no z)."""
    if set(map(type, ring)) != _LIST or set(map(len, ring)) != _PAIR:
        return False
    return set(map(type, chain.from_iterable(ring))) <= _NUMBERS


def plain_rings(features: list) -> dict[int, tuple[list, np.ndarray, bool]]:
    """``{feature index: (ring as in the file, closed (n, 2) float array, was unclosed)}`` of
    the plain one-ring polygon features of ``features`` (see the module docstring)."""
    idx: list[int] = []
    rings: list[list] = []
    for k, feature in enumerate(features):
        ring = _ring_of(feature)
        if ring is not None:
            idx.append(k)
            rings.append(ring)
    if not rings:
        return {}
    if not _plain(list(chain.from_iterable(rings))):  # some ring is not plain: find which
        keep = [k for k, r in enumerate(rings) if _plain(r)]
        idx = [idx[k] for k in keep]
        rings = [rings[k] for k in keep]
        if not rings:
            return {}
    counts = np.fromiter(map(len, rings), np.int64, len(rings))
    try:
        xy = np.fromiter(chain.from_iterable(chain.from_iterable(rings)), float,
                         2 * int(counts.sum())).reshape(-1, 2)
    except (OverflowError, ValueError):  # an integer of hundreds of digits
        return {}
    n = len(rings)
    owner = np.repeat(np.arange(n), counts)
    first = np.cumsum(counts) - counts
    last = first + counts - 1
    in_range = (np.isfinite(xy).all(axis=1) & (np.abs(xy[:, 0]) <= 180.0)
                & (np.abs(xy[:, 1]) <= 90.0))
    ok = np.bincount(owner[~in_range], minlength=n) == 0
    # at least 3 distinct positions: one differs from the first (q), and one from both
    rows = np.arange(len(xy))
    d0 = (xy != xy[first][owner]).any(axis=1)
    q = np.minimum.reduceat(np.where(d0, rows, len(xy)), first)
    ok &= q < len(xy)
    q = np.minimum(q, len(xy) - 1)
    third = d0 & (xy != xy[q][owner]).any(axis=1)
    ok &= np.bincount(owner[third], minlength=n) > 0
    closed = (xy[first] == xy[last]).all(axis=1)
    # the closed coordinates: each ring, and its first position again when it was open
    out_counts = counts + ~closed
    start = np.cumsum(out_counts) - out_counts
    j = np.arange(int(out_counts.sum())) - np.repeat(start, out_counts)
    src = np.repeat(first, out_counts) + j
    src = np.where(j < np.repeat(counts, out_counts), src, np.repeat(first, out_counts))
    out = xy[src]
    stop = (start + out_counts).tolist()
    start = start.tolist()
    unclosed = (~closed).tolist()
    return {idx[k]: (rings[k], out[start[k]:stop[k]], unclosed[k])
            for k in np.flatnonzero(ok).tolist()}


def property_key_counts(features: list) -> dict[str, int]:
    """Property key -> number of features whose ``properties`` have it with a non-null value
    (counted in C for the property objects without a null value)."""
    dicts = [p for f in features if isinstance(f, dict)
             and isinstance(p := f.get("properties"), dict)]
    counts = Counter(chain.from_iterable(p for p in dicts if None not in p.values()))
    for p in dicts:
        if None in p.values():
            counts.update(k for k, v in p.items() if v is not None)
    return dict(counts)
