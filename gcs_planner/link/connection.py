"""Connection strings (pymavlink's forms), parsed and validated before any socket is opened.

Accepted forms (the ``CONN`` of the README's Command line section)::

    udpin:HOST:PORT     listen for UDP (the vehicle sends to us), e.g. udpin:0.0.0.0:14550
    udpout:HOST:PORT    send UDP to HOST:PORT, e.g. udpout:127.0.0.1:14550
    udp:HOST:PORT       pymavlink's alias of udpin
    tcp:HOST:PORT       connect to a TCP server, e.g. tcp:127.0.0.1:5760
    tcpin:HOST:PORT     accept one TCP client
    DEVICE,BAUD         a serial port, e.g. /dev/ttyUSB0,57600 or COM3,57600
"""

from __future__ import annotations

import re
from dataclasses import dataclass
from enum import Enum

from gcs_planner.errors import ConfigError

FORMS = ("udpin:HOST:PORT", "udpout:HOST:PORT", "tcp:HOST:PORT", "tcpin:HOST:PORT",
         "DEVICE,BAUD (e.g. /dev/ttyUSB0,57600)")

_HOST_RE = re.compile(r"^[A-Za-z0-9]([A-Za-z0-9.\-]*[A-Za-z0-9])?$")
_COMMON_BAUDS = (9600, 19200, 38400, 57600, 115200, 230400, 460800, 500000, 921600, 1500000)


class LinkKind(Enum):
    UDPIN = "udpin"
    UDPOUT = "udpout"
    TCP = "tcp"
    TCPIN = "tcpin"
    SERIAL = "serial"


@dataclass(frozen=True)
class ConnectionSpec:
    """A validated connection: ``kind`` with ``host``/``port``, or a serial ``device``/``baud``."""

    kind: LinkKind
    host: str = ""
    port: int = 0
    device: str = ""
    baud: int = 0

    def __post_init__(self) -> None:
        if self.kind is LinkKind.SERIAL:
            if not self.device:
                raise ConfigError("connection: serial device is empty")
            if self.baud <= 0:
                raise ConfigError(f"connection: serial baud must be > 0, got {self.baud}")
        else:
            if not self.host or not _HOST_RE.match(self.host):
                raise ConfigError(f"connection: bad host {self.host!r} in {self.kind.value}:")
            if not 1 <= self.port <= 65535:
                raise ConfigError(f"connection: port must be 1..65535, got {self.port}")

    @property
    def is_network(self) -> bool:
        return self.kind is not LinkKind.SERIAL

    def to_pymavlink(self) -> str:
        """The device string for ``pymavlink.mavutil.mavlink_connection``."""
        if self.kind is LinkKind.SERIAL:
            return self.device
        return f"{self.kind.value}:{self.host}:{self.port}"

    def __str__(self) -> str:
        if self.kind is LinkKind.SERIAL:
            return f"{self.device},{self.baud}"
        return self.to_pymavlink()


def _bad(text: str, why: str) -> ConfigError:
    return ConfigError(f"connection {text!r}: {why}; expected one of: {', '.join(FORMS)}")


def parse_connection(text: str) -> ConnectionSpec:
    """Parse and validate a connection string.

    Raises
    ------
    ConfigError
        Naming what is wrong and listing the accepted forms.
    """
    if not isinstance(text, str) or not text.strip():
        raise _bad(str(text), "empty")
    s = text.strip()
    scheme, sep, rest = s.partition(":")
    lowered = scheme.lower()
    if sep and lowered in ("udpin", "udpout", "udp", "tcp", "tcpin"):
        host, sep2, port_text = rest.rpartition(":")
        if not sep2:
            raise _bad(s, "missing :PORT")
        if host.startswith("[") and host.endswith("]"):
            raise _bad(s, "IPv6 addresses are not supported")
        try:
            port = int(port_text)
        except ValueError:
            raise _bad(s, f"port {port_text!r} is not a number") from None
        if not 1 <= port <= 65535:
            raise _bad(s, f"port {port} is outside 1..65535")
        if not host or not _HOST_RE.match(host):
            raise _bad(s, f"bad host {host!r}")
        kind = LinkKind.UDPIN if lowered == "udp" else LinkKind(lowered)
        return ConnectionSpec(kind, host=host, port=port)
    if "," in s:
        device, _, baud_text = s.rpartition(",")
        try:
            baud = int(baud_text)
        except ValueError:
            raise _bad(s, f"baud {baud_text!r} is not a number") from None
        if baud <= 0:
            raise _bad(s, f"baud must be > 0, got {baud}")
        if not device or ":" in device and not re.match(r"^[A-Za-z]:\\", device):
            raise _bad(s, f"bad serial device {device!r}")
        return ConnectionSpec(LinkKind.SERIAL, device=device, baud=baud)
    if sep:
        raise _bad(s, f"unknown scheme {scheme!r}")
    if s.startswith("/dev/") or re.match(r"^COM\d+$", s, re.IGNORECASE):
        raise _bad(s, "serial ports need a baud rate, e.g. /dev/ttyUSB0,57600")
    raise _bad(s, "not a connection string")


__all__ = ["ConnectionSpec", "LinkKind", "parse_connection", "FORMS"]
