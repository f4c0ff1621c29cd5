"""Building heights from GeoJSON properties, in a documented order of precedence.

Order (the first property present and not ``null`` wins):

0. the user's ``--height-field NAME[:UNIT]`` properties, in the order given (metres unless a
   unit is given; strings may carry their own unit);
1. ``height`` -- OpenStreetMap / Overture Maps: a number is metres; a string is read as OSM
   documents it (wiki "Key:height"): ``"245"`` and ``"245 m"`` metres, ``"800 ft"`` /
   ``"800'"`` feet, ``"12'6\""`` feet and inches (any length unit :mod:`gcs_planner.units`
   knows);
2. ``height_m`` -- metres (number or numeric string);
3. ``height_ft`` -- feet;
4. ``height_roof_ft`` -- feet (roof height, as in some city datasets);
5. ``height_roof`` / ``heightroof`` -- NYC DoITT building footprints (NYC Open Data dataset
   5zhs-2jue): roof height above ground in feet, often a numeric string; its
   ``ground_elevation`` / ``groundelev`` (feet AMSL) is not a height and is not used;
6. ``render_height`` / ``render_height_m`` -- metres (OpenStreetMap vector tiles: OpenMapTiles,
   Mapbox Streets);
7. storeys: ``building:levels`` (OSM), ``num_floors`` (Overture), ``levels``, ``stories``,
   ``floors`` (first present) × the level height (default 4.0 m; the median for Chicago towers
   is 4.14 m/storey), plus OSM ``roof:height`` / Overture ``roof_height`` (metres) when given.

OSM's and Overture's ``min_height`` (the bottom of a raised building part) is not used: a part
is an obstacle from the ground up (the safe side).

A property that is present but unreadable (a word, a negative or non-finite number, a boolean)
is an error naming the field -- it is never silently skipped.  A building with none of these is
of *unknown* height; what happens to it is decided by ``UnknownHeight`` in
:mod:`gcs_planner.maps.obstacles`.
"""

from __future__ import annotations

import math
import re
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
    HEIGHT_ROOF = "height_roof"  # NYC DoITT height_roof / heightroof, feet
    RENDER_HEIGHT_M = "render_height_m"
    FIELD = "field"  # a --height-field property
    LEVELS = "levels"  # any of the storey keys × level height
    UNKNOWN = "unknown"


#: Direct height keys in precedence order, with the factor to metres (``None``: unit string ok).
HEIGHT_KEYS: tuple[tuple[str, HeightSource, float | None], ...] = (
    ("height", HeightSource.HEIGHT, None),
    ("height_m", HeightSource.HEIGHT_M, 1.0),
    ("height_ft", HeightSource.HEIGHT_FT, M_PER_FT),
    ("height_roof_ft", HeightSource.HEIGHT_ROOF_FT, M_PER_FT),
    ("height_roof", HeightSource.HEIGHT_ROOF, M_PER_FT),
    ("heightroof", HeightSource.HEIGHT_ROOF, M_PER_FT),
    ("render_height", HeightSource.RENDER_HEIGHT, 1.0),
    ("render_height_m", HeightSource.RENDER_HEIGHT_M, 1.0),
)
#: Storey-count keys in precedence order.
LEVEL_KEYS: tuple[str, ...] = ("building:levels", "levels", "stories", "floors", "num_floors")
#: Roof heights (m) added to a storey-count height.
ROOF_KEYS: tuple[str, ...] = ("roof:height", "roof_height")
#: Every property key this module reads (``--height-field`` adds more).
KNOWN_HEIGHT_KEYS: tuple[str, ...] = tuple(k for k, _, _ in HEIGHT_KEYS) + LEVEL_KEYS


@dataclass(frozen=True)
class HeightField:
    """A user-named height property (``--height-field NAME[:UNIT]``).

    ``factor_m`` converts a bare number to metres (1 for metres); strings may carry a unit.
    """

    name: str
    factor_m: float = 1.0

    @classmethod
    def parse(cls, text: str) -> HeightField:
        """``"ref_height_m"``, ``"height_roof:ft"``, ``"h:m"`` (unit: any length unit)."""
        from gcs_planner.units import LENGTH_UNITS

        if not isinstance(text, str) or not text.strip():
            raise ConfigError(f"--height-field: expected NAME or NAME:UNIT, got {text!r}")
        name, sep, unit = text.strip().rpartition(":")
        if not sep or unit.strip().lower() not in LENGTH_UNITS or not unit.strip():
            return cls(text.strip(), 1.0)  # a name with a colon ("building:height")
        if not name:
            raise ConfigError(f"--height-field: empty property name in {text!r}")
        return cls(name, LENGTH_UNITS[unit.strip().lower()])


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
    roof_m: float = 0.0  #: roof height added to a storey-count height (OSM roof:height)

    def resolve_m(self, level_height_m: float) -> float | None:
        """Height in metres given a level height (m/storey); None when unknown."""
        if self.height_m is not None:
            return self.height_m
        if self.levels is not None:
            return self.levels * level_height_m + self.roof_m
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


_FEET_INCHES = re.compile(r"""^\s*(\d+(?:\.\d+)?)\s*'\s*(\d+(?:\.\d+)?)\s*"\s*$""")


def _length_with_unit(value: Any, *, field: str, index: int | None, path: str | None,
                      factor: float = 1.0) -> float:
    """A number (times ``factor`` to metres) or a string with an optional length unit
    (OSM: ``"245"``, ``"245 m"``, ``"800 ft"``, ``"12'6\""``)."""
    if isinstance(value, str):
        fi = _FEET_INCHES.match(value)
        if fi:
            return (float(fi.group(1)) + float(fi.group(2)) / 12.0) * M_PER_FT
        try:
            bare = float(value.strip())
        except ValueError:
            bare = None
        if bare is not None and math.isfinite(bare):
            if bare < 0.0:
                raise GeodataError(f"height must be >= 0, got {value!r}", path=path,
                                   feature_index=index, field=field)
            return bare * factor
        try:
            number = parse_length_m(value, what=field)
        except ConfigError as exc:
            raise GeodataError(str(exc), path=path, feature_index=index, field=field) from None
        if number < 0.0:
            raise GeodataError(f"height must be >= 0, got {value!r}", path=path,
                               feature_index=index, field=field)
        return number
    return _number(value, field=field, index=index, path=path) * factor


#: The height facts of a feature without any height property (frozen: one object serves all)
_NO_HEIGHT = HeightInfo(None, None, HeightSource.UNKNOWN)
#: Every property read here (a feature with none of them has no height: one set test).
_KNOWN_KEY_SET = frozenset(KNOWN_HEIGHT_KEYS)


def read_height(
    properties: dict[str, Any] | None, *, index: int | None = None, path: str | None = None,
    fields: tuple[HeightField, ...] = (),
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
    if not properties or (not fields and _KNOWN_KEY_SET.isdisjoint(properties)):
        return _NO_HEIGHT  # no height property at all
    for f in fields:
        value = properties.get(f.name)
        if value is None:
            continue
        metres = _length_with_unit(value, field=f"properties.{f.name}", index=index, path=path,
                                   factor=f.factor_m)
        return HeightInfo(metres, None, HeightSource.FIELD)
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
        roof = 0.0
        for rkey in ROOF_KEYS:
            if properties.get(rkey) is not None:
                roof = _length_with_unit(properties[rkey], field=f"properties.{rkey}",
                                         index=index, path=path)
                break
        return HeightInfo(None, levels, HeightSource.LEVELS, roof_m=roof)
    return HeightInfo(None, None, HeightSource.UNKNOWN)
