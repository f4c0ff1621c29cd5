"""An optional basemap under the page's buildings: a tile URL or a local MBTiles file.

``serve --basemap`` takes either an ``http(s)://`` template with ``{z}``, ``{x}``, ``{y}`` (the
browser fetches those tiles itself) or the path of a local MBTiles or PMTiles (v3) file of raster
tiles (PNG, JPEG or WebP; served by the daemon at ``/v1/basemap/{z}/{x}/{y}``, behind the
token; PMTiles read with the ``pmtiles`` package).  Without one the
page draws on a plain background and is fully usable offline.
"""

from __future__ import annotations

import sqlite3
import threading
from dataclasses import dataclass
from pathlib import Path
from urllib.parse import urlsplit

from gcs_planner.errors import ConfigError

_MEDIA = {"png": "image/png", "jpg": "image/jpeg", "jpeg": "image/jpeg", "webp": "image/webp"}


@dataclass(frozen=True)
class Basemap:
    """What the page is told about the basemap (``kind`` is ``"url"`` or ``"mbtiles"``)."""

    kind: str
    url: str
    attribution: str = ""
    origin: str = ""  # scheme://host of a URL basemap (for the page's CSP)
    min_zoom: int = 0
    max_zoom: int = 22
    path: Path | None = None
    media_type: str = "image/png"

    def __post_init__(self) -> None:
        if self.kind not in ("url", "mbtiles", "pmtiles"):
            raise ConfigError(f"basemap kind: expected 'url', 'mbtiles' or 'pmtiles', "
                              f"got {self.kind!r}")

    def to_json(self) -> dict:
        return {"kind": self.kind, "url": self.url, "attribution": self.attribution,
                "min_zoom": self.min_zoom, "max_zoom": self.max_zoom}


def parse_basemap(spec: str) -> Basemap:
    """``--basemap`` value → :class:`Basemap`; ``ConfigError`` naming what is wrong."""
    if spec.startswith(("http://", "https://")):
        missing = [k for k in ("{z}", "{x}", "{y}") if k not in spec]
        if missing:
            raise ConfigError(f"--basemap: tile URL lacks {', '.join(missing)}: {spec}")
        parts = urlsplit(spec)
        return Basemap("url", spec, origin=f"{parts.scheme}://{parts.netloc}")
    path = Path(spec)
    if path.suffix.lower() not in (".mbtiles", ".pmtiles"):
        raise ConfigError(f"--basemap: expected a tile URL (http...{{z}}/{{x}}/{{y}}) or an "
                          f".mbtiles / .pmtiles file, got {spec}")
    if not path.is_file():
        raise ConfigError(f"--basemap: no such file {spec}")
    if path.suffix.lower() == ".pmtiles":
        return _parse_pmtiles(path, spec)
    try:
        with _open(path) as db:
            meta = dict(db.execute("SELECT name, value FROM metadata").fetchall())
            zooms = db.execute("SELECT MIN(zoom_level), MAX(zoom_level) FROM tiles").fetchone()
    except sqlite3.Error as exc:
        raise ConfigError(f"--basemap: {spec} is not a readable MBTiles file: {exc}") from None
    fmt = str(meta.get("format", "png")).lower()
    if fmt not in _MEDIA:
        raise ConfigError(f"--basemap: {spec} holds {fmt!r} tiles; only raster png/jpg/webp "
                          f"MBTiles are drawn")
    if zooms is None or zooms[0] is None:
        raise ConfigError(f"--basemap: {spec} has no tiles")
    return Basemap("mbtiles", "v1/basemap/{z}/{x}/{y}", attribution=str(meta.get("attribution", "")),
                   min_zoom=int(zooms[0]), max_zoom=int(zooms[1]), path=path.resolve(),
                   media_type=_MEDIA[fmt])


#: PMTiles tile types drawn by the page (raster only)
_PMTILES_MEDIA = {2: "image/png", 3: "image/jpeg", 4: "image/webp"}


def _parse_pmtiles(path: Path, spec: str) -> Basemap:
    from pmtiles.reader import MmapSource, Reader

    try:
        with open(path, "rb") as fh:
            header = Reader(MmapSource(fh)).header()
    except Exception as exc:  # the pmtiles package raises its own errors for a bad file
        raise ConfigError(f"--basemap: {spec} is not a readable PMTiles v3 file: "
                          f"{type(exc).__name__}: {exc}") from None
    tile_type = int(header["tile_type"].value if hasattr(header["tile_type"], "value")
                    else header["tile_type"])
    if tile_type not in _PMTILES_MEDIA:
        raise ConfigError(f"--basemap: {spec} holds tile type {tile_type} (not raster); only "
                          f"png/jpeg/webp PMTiles are drawn")
    compression = header.get("tile_compression")
    if int(getattr(compression, "value", compression) or 1) not in (0, 1):
        raise ConfigError(f"--basemap: {spec}: compressed raster tiles are not supported")
    return Basemap("pmtiles", "v1/basemap/{z}/{x}/{y}", min_zoom=int(header["min_zoom"]),
                   max_zoom=int(header["max_zoom"]), path=path.resolve(),
                   media_type=_PMTILES_MEDIA[tile_type])


class PMTilesReader:
    """Reads tiles (XYZ) from one PMTiles v3 file (memory-mapped)."""

    def __init__(self, path: Path) -> None:
        from pmtiles.reader import MmapSource, Reader

        self._fh = open(path, "rb")  # noqa: SIM115 - kept open for the daemon's lifetime
        self._reader = Reader(MmapSource(self._fh))
        self._lock = threading.Lock()

    def tile(self, z: int, x: int, y: int) -> bytes | None:
        if z < 0 or z > 30 or not (0 <= x < 2 ** z and 0 <= y < 2 ** z):
            return None
        with self._lock:
            return self._reader.get(z, x, y)


def open_tiles(basemap: Basemap):
    """The tile reader of a local basemap (``None`` for a URL basemap)."""
    if basemap.kind == "mbtiles":
        return MBTilesReader(basemap.path)
    if basemap.kind == "pmtiles":
        return PMTilesReader(basemap.path)
    return None


def _open(path: Path) -> sqlite3.Connection:
    return sqlite3.connect(f"file:{path}?mode=ro", uri=True, check_same_thread=False)


class MBTilesReader:
    """Reads tiles (XYZ addressing; MBTiles rows are TMS, flipped here) from one file."""

    def __init__(self, path: Path) -> None:
        self._db = _open(path)
        self._lock = threading.Lock()

    def tile(self, z: int, x: int, y: int) -> bytes | None:
        if z < 0 or z > 30 or not (0 <= x < 2 ** z and 0 <= y < 2 ** z):
            return None
        with self._lock:
            row = self._db.execute(
                "SELECT tile_data FROM tiles WHERE zoom_level=? AND tile_column=? AND tile_row=?",
                (z, x, (2 ** z - 1) - y)).fetchone()
        return None if row is None else bytes(row[0])
