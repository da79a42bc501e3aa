"""Connection URL parsing for ``flightcore fly``."""

from __future__ import annotations

import pytest

from flightcore.errors import ConfigError
from tools.fly.urls import Transport, parse_url


@pytest.mark.parametrize(("url", "transport", "device"), [
    ("udpin:127.0.0.1:14540", Transport.UDP_IN, "udpin:127.0.0.1:14540"),
    ("udpin://0.0.0.0:14550", Transport.UDP_IN, "udpin:0.0.0.0:14550"),
    ("udp://:14540", Transport.UDP_IN, "udpin:0.0.0.0:14540"),
    ("udp:127.0.0.1:14550", Transport.UDP_IN, "udpin:127.0.0.1:14550"),
    ("udpout:127.0.0.1:18570", Transport.UDP_OUT, "udpout:127.0.0.1:18570"),
    ("udpout://10.0.0.2:14555", Transport.UDP_OUT, "udpout:10.0.0.2:14555"),
    ("tcp:127.0.0.1:5760", Transport.TCP, "tcp:127.0.0.1:5760"),
    ("tcp://localhost:5760", Transport.TCP, "tcp:localhost:5760"),
    ("tcpin:0.0.0.0:5760", Transport.TCP_IN, "tcpin:0.0.0.0:5760"),
])
def test_network_urls(url: str, transport: Transport, device: str) -> None:
    ep = parse_url(url)
    assert ep.transport is transport
    assert ep.pymavlink_device == device


@pytest.mark.parametrize(("url", "device", "baud"), [
    ("serial:/dev/ttyUSB0:921600", "/dev/ttyUSB0", 921600),
    ("serial:///dev/ttyACM0", "/dev/ttyACM0", 57600),
    ("/dev/ttyUSB1:115200", "/dev/ttyUSB1", 115200),
    ("/dev/ttyUSB1,115200", "/dev/ttyUSB1", 115200),
    ("/dev/serial/by-id/usb-PX4_FMU-if00", "/dev/serial/by-id/usb-PX4_FMU-if00", 57600),
    ("COM3:57600", "COM3", 57600),
])
def test_serial_urls(url: str, device: str, baud: int) -> None:
    ep = parse_url(url)
    assert ep.transport is Transport.SERIAL
    assert (ep.pymavlink_device, ep.baud) == (device, baud)


@pytest.mark.parametrize(("url", "needle"), [
    ("", "empty"),
    ("http://x:1", "unknown scheme"),
    ("udpin:127.0.0.1", "HOST:PORT"),
    ("udpin:127.0.0.1:0", "port"),
    ("udpin:127.0.0.1:70000", "port"),
    ("udpin:127.0.0.1:abc", "port"),
    ("udpout::14540", "needs a host"),
    ("serial:", "missing serial device"),
])
def test_bad_urls_are_one_clear_error(url: str, needle: str) -> None:
    with pytest.raises(ConfigError, match=needle):
        parse_url(url)
