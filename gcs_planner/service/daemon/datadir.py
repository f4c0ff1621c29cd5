"""File modes of the daemon's data directory: the directory and its sub-directories 700, every
file in it (database, WAL, SHM, ``daemon.json``, ``api-token``, tlogs) 600.

The data directory holds the API token, every plan and the recorded vehicle traffic: nobody but
its owner may read it.  Modes are set explicitly at creation (not left to the umask), and an
existing directory is tightened to 700.
"""

from __future__ import annotations

import contextlib
import os
from pathlib import Path

from gcs_planner.errors import ConfigError

DIR_MODE = 0o700
FILE_MODE = 0o600
#: umask of the serving process: whatever else it creates is private too.
PRIVATE_UMASK = 0o077


def private_dir(path: Path) -> Path:
    """Create ``path`` (and parents) if needed and make it mode 700."""
    path = Path(path)
    try:
        path.mkdir(parents=True, exist_ok=True, mode=DIR_MODE)
        os.chmod(path, DIR_MODE)
    except OSError as exc:
        raise ConfigError(f"data dir: cannot create {path}: {exc.strerror or exc}") from None
    return path


def private_file(path: Path) -> Path:
    """Create ``path`` if absent, and make it mode 600 (an existing file keeps its content)."""
    path = Path(path)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, FILE_MODE)
    os.close(fd)
    os.chmod(path, FILE_MODE)
    return path


def tighten(path: Path) -> None:
    """Mode 600 for a file someone else (SQLite's WAL/SHM) may have created, if it exists."""
    with contextlib.suppress(FileNotFoundError):
        os.chmod(path, FILE_MODE)


def write_private_text(path: Path, text: str) -> None:
    """Write ``text`` atomically (temp file + rename) to a mode-600 file."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, FILE_MODE)
    with os.fdopen(fd, "w", encoding="utf-8") as fh:
        fh.write(text)
    os.chmod(tmp, FILE_MODE)
    tmp.replace(path)


__all__ = ["DIR_MODE", "FILE_MODE", "PRIVATE_UMASK", "private_dir", "private_file", "tighten",
           "write_private_text"]
