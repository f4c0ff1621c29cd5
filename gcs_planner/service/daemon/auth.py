"""Bearer-token authentication of the daemon's API.

The token is created in the data directory on first start (``api-token``, file mode 0600,
32 random bytes as URL-safe text) and read back on later starts; the CLI prints it once, when it
is created.  Every request must carry ``Authorization: Bearer <token>``; the comparison is
constant-time.
"""

from __future__ import annotations

import hmac
import os
import secrets
import stat
from pathlib import Path

from gcs_planner.errors import ConfigError

TOKEN_FILE_NAME = "api-token"


def load_or_create_token(data_dir: Path) -> tuple[str, bool]:
    """The API token of ``data_dir`` and whether it was just created.

    Raises
    ------
    ConfigError
        When the token file exists but is readable by group or others, or is empty.
    """
    path = Path(data_dir) / TOKEN_FILE_NAME
    if path.exists():
        mode = stat.S_IMODE(path.stat().st_mode)
        if mode & 0o077:
            raise ConfigError(
                f"data dir: token file {path} has mode {mode:o}; expected 600 (chmod 600 it)"
            )
        token = path.read_text(encoding="ascii").strip()
        if not token:
            raise ConfigError(f"data dir: token file {path} is empty; delete it to make a new one")
        return token, False
    token = secrets.token_urlsafe(32)
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600)
    with os.fdopen(fd, "w", encoding="ascii") as fh:
        fh.write(token + "\n")
    os.chmod(path, 0o600)
    return token, True


def token_matches(expected: str, authorization: str | None) -> bool:
    """Whether an ``Authorization`` header value carries the expected bearer token."""
    if not authorization:
        return False
    scheme, _, value = authorization.partition(" ")
    if scheme.lower() != "bearer" or not value:
        return False
    return hmac.compare_digest(value.strip().encode(), expected.encode())
