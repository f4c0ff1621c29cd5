"""Headless Chromium for the page's end-to-end tests and ``bench/web.py`` (Selenium).

Uses Debian's ``/usr/bin/chromium`` and ``/usr/bin/chromedriver`` through a Selenium
``Service`` (so Selenium never tries to download a driver), a fresh profile directory, and flags
that keep the browser off the network (the machine's closed network refuses other connections).
Selenium is a test dependency (``pip install -e '.[test]'``); importing this module without it
raises ``ImportError``.
"""

from __future__ import annotations

import os
import shutil
import tempfile
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

CHROMIUM = os.environ.get("GCS_PLANNER_CHROMIUM", "/usr/bin/chromium")
CHROMEDRIVER = os.environ.get("GCS_PLANNER_CHROMEDRIVER", "/usr/bin/chromedriver")

FLAGS = ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
         "--disable-background-networking", "--disable-component-update", "--disable-sync",
         "--disable-default-apps", "--disable-extensions", "--disable-dev-shm-usage",
         "--no-default-browser-check", "--metrics-recording-only", "--mute-audio",
         "--force-device-scale-factor=1")


def browser_available() -> str | None:
    """``None`` when Chromium and its driver are installed, else what is missing."""
    missing = [p for p in (CHROMIUM, CHROMEDRIVER) if not Path(p).exists()]
    return None if not missing else f"not installed: {', '.join(missing)} (make test installs them)"


class Browser:
    """One headless Chromium with its own profile directory (removed at close)."""

    def __init__(self, *, width: int = 1400, height: int = 900) -> None:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service

        self.profile_dir = Path(tempfile.mkdtemp(prefix="gcs-chromium-"))
        opts = webdriver.ChromeOptions()
        opts.binary_location = CHROMIUM
        for flag in FLAGS:
            opts.add_argument(flag)
        opts.add_argument(f"--user-data-dir={self.profile_dir}")
        opts.add_argument(f"--window-size={width},{height}")
        opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
        self.driver = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER),
                                       options=opts)
        self.driver.set_script_timeout(60)
        self._console: list[dict[str, Any]] = []

    def js(self, script: str, *args: Any) -> Any:
        return self.driver.execute_script(script, *args)

    def wait_for(self, predicate: Callable[[], Any], timeout_s: float, what: str,
                 poll_s: float = 0.1) -> Any:
        """Poll until ``predicate()`` is truthy; ``TimeoutError`` saying what was awaited."""
        deadline = time.monotonic() + timeout_s
        last_exc = None
        while time.monotonic() < deadline:
            try:
                value = predicate()
                if value:
                    return value
            except Exception as exc:  # the page may still be loading
                last_exc = exc
            time.sleep(poll_s)
        raise TimeoutError(f"waited {timeout_s} s for {what}"
                           + (f" (last error: {last_exc})" if last_exc else ""))

    def console(self) -> list[dict[str, Any]]:
        """Every console entry so far (the driver hands each out once; kept here)."""
        self._console.extend(self.driver.get_log("browser"))
        return list(self._console)

    def console_errors(self) -> list[dict[str, Any]]:
        return [e for e in self.console() if e.get("level") in ("SEVERE", "ERROR")]

    def close(self) -> None:
        try:
            self.driver.quit()
        finally:
            shutil.rmtree(self.profile_dir, ignore_errors=True)

    def __enter__(self) -> Browser:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def one_time_url(log_text: str) -> str:
    """The page's one-time link from ``serve``'s output."""
    for line in log_text.splitlines():
        if line.startswith("Operator page (one-time link): "):
            return line.split(": ", 1)[1].strip()
    raise LookupError("serve printed no one-time link")
