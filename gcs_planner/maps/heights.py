"""Building heights from GeoJSON properties, in a documented order of precedence.

Order (the first property present and not ``null`` wins):

1. ``height`` -- a number is metres; a string may carry a unit: ``"167.6"``, ``"167.6 m"``,
   ``"550 ft"``, ``"550'"`` (any length unit :mod:`gcs_planner.units` knows);
2. ``height_m`` -- metres (number or numeric string);
3. ``height_ft`` -- feet;
4. ``height_roof_ft`` -- feet (roof height, as in some city datasets);
5. ``render_height`` -- metres (OpenStreetMap vector tiles);
6. storeys: ``building:levels``, ``levels``, ``stories``, ``floors`` (first present) × the
   level height (default 4.0 m; the median for Chicago towers is 4.14 m/storey).

A property that is present but unreadable (a word, a negative or non-finite number, a boolean)
is an error naming the field -- it is never silently skipped.  A building with none of these is
of *unknown* height; what happens to it is decided by ``UnknownHeight`` in
:mod:`gcs_planner.maps.obstacles`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum
from typing import Any

from gcs_planner.errors import ConfigError, GeodataError
from gcs_planner.units import M_PER_FT, parse_length_m

DEFAULT_LEVEL_HEIGHT_M = 4.0


class HeightSource(Enum):
    """Where a building's height came from (the summary counts each)."""

    HEIGHT = "height"
    HEIGHT_M = "height_m"
    HEIGHT_FT = "height_ft"
    HEIGHT_ROOF_FT = "height_roof_ft"
    RENDER_HEIGHT = "render_height"
    LEVELS = "levels"  # any of the storey keys × level height
    UNKNOWN = "unknown"


#: Direct height keys in precedence order, with the factor to metres (``None``: unit string ok).
HEIGHT_KEYS: tuple[tuple[str, HeightSource, float | None], ...] = (
    ("height", HeightSource.HEIGHT, None),
    ("height_m", HeightSource.HEIGHT_M, 1.0),
    ("height_ft", HeightSource.HEIGHT_FT, M_PER_FT),
    ("height_roof_ft", HeightSource.HEIGHT_ROOF_FT, M_PER_FT),
    ("render_height", HeightSource.RENDER_HEIGHT, 1.0),
)
#: Storey-count keys in precedence order.
LEVEL_KEYS: tuple[str, ...] = ("building:levels", "levels", "stories", "floors")


@dataclass(frozen=True)
class HeightInfo:
    """What the properties say about height, independent of the level height.

    Attributes
    ----------
    height_m : float or None
        A direct height in metres (from one of ``HEIGHT_KEYS``), if any.
    levels : float or None
        A storey count, used only when ``height_m`` is None.
    source : HeightSource
        The property the value came from (``LEVELS`` for storeys, ``UNKNOWN`` for neither).
    """

    height_m: float | None
    levels: float | None
    source: HeightSource

    def resolve_m(self, level_height_m: float) -> float | None:
        """Height in metres given a level height (m/storey); None when unknown."""
        if self.height_m is not None:
            return self.height_m
        if self.levels is not None:
            return self.levels * level_height_m
        return None


def _number(value: Any, *, field: str, index: int | None, path: str | None) -> float:
    """A finite, non-negative number from a JSON number or numeric string."""
    if isinstance(value, bool):
        raise GeodataError(f"expected a number, got {value!r}", path=path,
                           feature_index=index, field=field)
    if isinstance(value, (int, float)):
        try:
            number = float(value)
        except OverflowError:  # an integer of hundreds of digits
            raise GeodataError(f"number {str(value)[:20]}... is out of range", path=path,
                               feature_index=index, field=field) from None
    elif isinstance(value, str):
        try:
            number = float(value.strip())
        except ValueError:
            raise GeodataError(f"expected a number, got {value!r}", path=path,
                               feature_index=index, field=field) from None
    else:
        raise GeodataError(f"expected a number, got {type(value).__name__}", path=path,
                           feature_index=index, field=field)
    if not math.isfinite(number) or number < 0.0:
        raise GeodataError(f"expected a finite number >= 0, got {value!r}", path=path,
                           feature_index=index, field=field)
    return number


def _length_with_unit(value: Any, *, field: str, index: int | None, path: str | None) -> float:
    """``height``: a number (metres) or a string with an optional length unit."""
    if isinstance(value, str):
        try:
            number = parse_length_m(value, what=field)
        except ConfigError as exc:
            raise GeodataError(str(exc), path=path, feature_index=index, field=field) from None
        if number < 0.0:
            raise GeodataError(f"height must be >= 0, got {value!r}", path=path,
                               feature_index=index, field=field)
        return number
    return _number(value, field=field, index=index, path=path)


def read_height(
    properties: dict[str, Any] | None, *, index: int | None = None, path: str | None = None
) -> HeightInfo:
    """Read the height facts of one feature's properties, by the module's precedence.

    Parameters
    ----------
    properties : dict or None
        The GeoJSON feature's ``properties``.
    index, path : optional
        Feature index and file, for error messages.

    Raises
    ------
    GeodataError
        When the winning property is present but unreadable (names ``properties.<key>``).
    """
    if not properties:
        return HeightInfo(None, None, HeightSource.UNKNOWN)
    for key, source, factor in HEIGHT_KEYS:
        value = properties.get(key)
        if value is None:
            continue
        field = f"properties.{key}"
        if factor is None:
            metres = _length_with_unit(value, field=field, index=index, path=path)
        else:
            metres = _number(value, field=field, index=index, path=path) * factor
        return HeightInfo(metres, None, source)
    for key in LEVEL_KEYS:
        value = properties.get(key)
        if value is None:
            continue
        levels = _number(value, field=f"properties.{key}", index=index, path=path)
        return HeightInfo(None, levels, HeightSource.LEVELS)
    return HeightInfo(None, None, HeightSource.UNKNOWN)
