"""Settings of the ground-station daemon (``gcs-planner serve``), validated at the edge."""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass, field
from pathlib import Path

from gcs_planner.errors import ConfigError

DEFAULT_LISTEN = "127.0.0.1:8765"


def parse_listen(text: str) -> tuple[str, int]:
    """``HOST:PORT`` → (host, port); IPv6 hosts in brackets (``[::1]:8765``)."""
    host, sep, port_text = str(text).rpartition(":")
    if not sep or not host:
        raise ConfigError(f"--listen: expected HOST:PORT such as {DEFAULT_LISTEN}, got {text!r}")
    host = host.strip("[]")
    try:
        port = int(port_text)
    except ValueError:
        raise ConfigError(f"--listen: port must be an integer, got {port_text!r}") from None
    if not 0 <= port <= 65535:
        raise ConfigError(f"--listen: port must be within 0..65535, got {port}")
    return host, port


def parse_signing_key(text: str | None) -> bytes | None:
    """A MAVLink 2 signing key: 64 hex digits (32 bytes)."""
    if text is None:
        return None
    try:
        key = bytes.fromhex(text.strip())
    except ValueError:
        raise ConfigError("--signing-key: expected 64 hex digits (a 32-byte key)") from None
    if len(key) != 32:
        raise ConfigError(f"--signing-key: expected 32 bytes (64 hex digits), got {len(key)} bytes")
    return key


def is_loopback(host: str) -> bool:
    """Whether ``host`` is a loopback address (``localhost`` counts)."""
    if host == "localhost":
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class DaemonSettings:
    """Everything ``serve`` is configured with.

    Parameters
    ----------
    map_path : Path
        City map loaded once at start (the plan context: map + navigation mesh).
    connections : tuple of str
        MAVLink connection strings (pymavlink syntax), one vehicle session manager each.
    data_dir : Path
        Database, API token, plan output folders and tlogs live here.
    host, port : str, int
        Where the HTTP API listens (127.0.0.1 by default).
    auto_upload_system_id : int or None
        Upload every plan that finishes verified to this vehicle.
    inbox_dir : Path or None
        Watched folder of request JSON files.
    signing_key : bytes or None
        MAVLink 2 signing key for the vehicle links (32 bytes).
    vehicle_system_ids : tuple of int
        When not empty, only these vehicle system ids join a session (others, and on UDP any
        other address, are ignored).
    workers : int
        Planning processes.
    preset : str or None
        Default preset of requests that name none.
    heartbeat_period_s, link_timeout_s : float
        GCS heartbeat period and silence after which a link is reopened.
    inbox_poll_s : float
        Inbox scan period.
    vehicle_wait_s : float
        How long an upload waits for its vehicle's heartbeat before failing.
    """

    map_path: Path
    connections: tuple[str, ...] = ()
    data_dir: Path = Path("gcs-planner-data")
    host: str = "127.0.0.1"
    port: int = 8765
    auto_upload_system_id: int | None = None
    inbox_dir: Path | None = None
    signing_key: bytes | None = field(default=None, repr=False)
    vehicle_system_ids: tuple[int, ...] = ()
    workers: int = 2
    preset: str | None = None
    heartbeat_period_s: float = 1.0
    link_timeout_s: float = 5.0
    inbox_poll_s: float = 0.5
    vehicle_wait_s: float = 10.0

    def __post_init__(self) -> None:
        if not isinstance(self.connections, tuple):
            raise ConfigError(f"connections: expected a tuple of strings, got {self.connections!r}")
        if self.auto_upload_system_id is not None and not 1 <= self.auto_upload_system_id <= 255:
            raise ConfigError(
                f"--auto-upload: system id must be within 1..255, got {self.auto_upload_system_id}"
            )
        for sysid in self.vehicle_system_ids:
            if isinstance(sysid, bool) or not isinstance(sysid, int) or not 1 <= sysid <= 255:
                raise ConfigError(f"--vehicle-id: system id must be within 1..255, got {sysid!r}")
        if self.workers < 1:
            raise ConfigError(f"workers: expected at least 1, got {self.workers}")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ConfigError("signing_key: expected 32 bytes")
        if not (0 < self.heartbeat_period_s <= 10):
            raise ConfigError(f"heartbeat_period_s: expected (0, 10], got {self.heartbeat_period_s}")
        if self.link_timeout_s <= self.heartbeat_period_s:
            raise ConfigError("link_timeout_s: must exceed heartbeat_period_s")

    @property
    def plans_dir(self) -> Path:
        return self.data_dir / "plans"

    @property
    def tlog_dir(self) -> Path:
        return self.data_dir / "tlogs"
