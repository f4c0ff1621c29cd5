"""One-time login codes of the operator page (as Jupyter's start-up link, but single use).

``serve`` prints ``http://HOST:PORT/#code=CODE`` once.  The code sits in the URL *fragment*, so
it never reaches a server log or a ``Referer``; the page posts it to ``/ui/session``, receives the
API token in the response body, keeps it in ``sessionStorage`` and removes the fragment with
``history.replaceState`` — neither the code nor the token stays in the browser's history.  A
redeemed or expired code is refused (403).  Relative URLs only, so the page works the same
through an SSH tunnel to 127.0.0.1.
"""

from __future__ import annotations

import hmac
import secrets
import threading
import time
from dataclasses import dataclass

#: how long a printed code stays valid (s)
CODE_LIFETIME_S = 24 * 3600.0


@dataclass(frozen=True)
class _Code:
    value: str
    expires_mono: float


class LoginCodes:
    """Single-use codes exchanged for the API token."""

    def __init__(self, lifetime_s: float = CODE_LIFETIME_S) -> None:
        if not lifetime_s > 0:
            raise ValueError(f"lifetime_s must be positive, got {lifetime_s!r}")
        self.lifetime_s = float(lifetime_s)
        self._codes: list[_Code] = []
        self._lock = threading.Lock()

    def new_code(self) -> str:
        code = secrets.token_urlsafe(24)
        with self._lock:
            self._codes.append(_Code(code, time.monotonic() + self.lifetime_s))
        return code

    def redeem(self, code: str) -> bool:
        """True once for a valid code (it is used up); False for anything else."""
        if not isinstance(code, str) or not code:
            return False
        now = time.monotonic()
        with self._lock:
            self._codes = [c for c in self._codes if c.expires_mono > now]
            for c in self._codes:
                if hmac.compare_digest(c.value.encode(), code.encode()):
                    self._codes.remove(c)
                    return True
        return False

    def url(self, host: str, port: int) -> str:
        """A fresh one-time URL of the page (loopback name for a wildcard listen address)."""
        shown = "127.0.0.1" if host in ("", "0.0.0.0") else ("[::1]" if host == "::" else host)
        if ":" in shown and not shown.startswith("["):
            shown = f"[{shown}]"
        return f"http://{shown}:{port}/#code={self.new_code()}"
