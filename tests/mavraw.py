"""Raw MAVLink frames for tests: fields newer than the installed pymavlink dialect."""

from __future__ import annotations

import struct
from typing import Any

from pymavlink.generator.mavcrc import x25crc


def with_extension(msg: Any, mavlink: Any, extension: bytes) -> bytes:
    """``msg`` packed as MAVLink 2 with ``extension`` bytes after its base payload (fields
    newer than this pymavlink's dialect, e.g. SET_ATTITUDE_TARGET.thrust_body)."""
    buf = bytearray(msg.pack(mavlink))
    mavlink.seq = (mavlink.seq + 1) % 256
    base = type(msg).unpacker.size                    # the base (non-extension) payload
    payload = bytes(buf[10:10 + buf[1]]).ljust(base, b"\0") + extension
    header = bytes([0xFD, len(payload)]) + bytes(buf[2:10])
    crc = x25crc(header[1:] + payload)
    crc.accumulate(bytes([msg.crc_extra]))
    return header + payload + struct.pack("<H", crc.crc)
