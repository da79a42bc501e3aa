"""Connection URLs of the usual forms, normalised to pymavlink device strings.

Accepted: ``udpin:HOST:PORT`` / ``udpin://HOST:PORT`` (listen; ``udp:`` and MAVSDK's ``udp://``
mean the same), ``udpout:HOST:PORT`` (send first; the vehicle learns us from our heartbeats),
``tcp:HOST:PORT`` (connect), ``tcpin:HOST:PORT`` (listen), ``serial:DEVICE[:BAUD]`` or a bare
device path ``/dev/ttyUSB0[:BAUD]`` / ``COM3[:BAUD]`` (``,BAUD`` also accepted).
"""

from __future__ import annotations

import re
from enum import Enum
from typing import NamedTuple

from flightcore.errors import ConfigError

DEFAULT_URL = "udpin:0.0.0.0:14540"
DEFAULT_BAUD = 57600


class Transport(Enum):
    """How the link is opened."""

    UDP_IN = "udpin"
    UDP_OUT = "udpout"
    TCP = "tcp"
    TCP_IN = "tcpin"
    SERIAL = "serial"


class Endpoint(NamedTuple):
    """A parsed connection URL: ``device`` and ``baud`` go to ``mavutil.mavlink_connection``."""

    transport: Transport
    host: str          # empty for serial
    port: int          # 0 for serial
    device: str        # serial device path for serial
    baud: int

    @property
    def pymavlink_device(self) -> str:
        if self.transport is Transport.SERIAL:
            return self.device
        return f"{self.transport.value}:{self.host}:{self.port}"

    def __str__(self) -> str:
        if self.transport is Transport.SERIAL:
            return f"serial:{self.device}:{self.baud}"
        return self.pymavlink_device


_SCHEMES = {"udpin": Transport.UDP_IN, "udp": Transport.UDP_IN, "udpout": Transport.UDP_OUT,
            "tcp": Transport.TCP, "tcpout": Transport.TCP, "tcpin": Transport.TCP_IN,
            "serial": Transport.SERIAL}
_SERIAL_RE = re.compile(r"^(?P<dev>(/dev/\S+?|COM\d+))(?:[:,@](?P<baud>\d+))?$", re.IGNORECASE)


def parse_url(url: str) -> Endpoint:
    """Parse a connection URL (see the module docstring); raises ConfigError with the reason."""
    text = url.strip()
    if not text:
        raise ConfigError("empty connection URL")
    m = _SERIAL_RE.match(text)
    if m:
        return _serial(m.group("dev"), m.group("baud"), url)
    scheme, sep, rest = text.partition(":")
    if not sep or scheme.lower() not in _SCHEMES:
        names = ", ".join(sorted(_SCHEMES))
        raise ConfigError(f"connection URL {url!r}: unknown scheme (use {names} or a serial "
                          "device such as /dev/ttyUSB0:57600)")
    transport = _SCHEMES[scheme.lower()]
    rest = rest.removeprefix("//")
    if transport is Transport.SERIAL:
        dev, _, baud = _split_baud(rest)
        if not dev:
            raise ConfigError(f"connection URL {url!r}: missing serial device")
        return _serial(dev, baud or None, url)
    host, sep, port_text = rest.rpartition(":")
    if not sep:
        raise ConfigError(f"connection URL {url!r}: expected {scheme}:HOST:PORT")
    port = _port(port_text, url)
    if not host:
        if transport in (Transport.UDP_IN, Transport.TCP_IN):
            host = "0.0.0.0"
        else:
            raise ConfigError(f"connection URL {url!r}: {scheme} needs a host to send to")
    if any(c.isspace() for c in host):
        raise ConfigError(f"connection URL {url!r}: bad host {host!r}")
    return Endpoint(transport, host, port, "", 0)


def _split_baud(rest: str) -> tuple[str, str, str]:
    for sep in (",", "@", ":"):
        dev, s, baud = rest.rpartition(sep)
        if s and baud.isdigit() and dev:
            return dev, s, baud
    return rest, "", ""


def _serial(dev: str, baud: str | None, url: str) -> Endpoint:
    rate = DEFAULT_BAUD if baud is None else int(baud)
    if rate <= 0:
        raise ConfigError(f"connection URL {url!r}: bad baud rate {baud}")
    return Endpoint(Transport.SERIAL, "", 0, dev, rate)


def _port(text: str, url: str) -> int:
    if not text.isdigit() or not 1 <= int(text) <= 65535:
        raise ConfigError(f"connection URL {url!r}: port must be 1..65535, got {text!r}")
    return int(text)
