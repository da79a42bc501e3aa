"""MAVLink 2 framing of outgoing messages, unsigned, in about half pymavlink's time.

The I/O thread frames ~460 messages a second per vehicle (PX4's stream sets on two links).
pymavlink's ``MAVLink_message._pack`` (a header object, a bytearray grown three times, two CRC
objects) was a third of what sending one cost (profiled in a 10-vehicle host; the sendto system
call was half). ``pack_unsigned`` keeps pymavlink's generated ``pack`` for the payload (field
order, arrays, the CRC extra) and frames it directly: trailing zero bytes of the payload
stripped (MAVLink 2, at least one kept), the 10-byte header, CRC-16/MCRF4XX over header (without
the magic), payload and CRC extra. The bytes and the message's header, payload, CRC and buffer
afterwards are exactly pymavlink's (tests/unit/test_mavpack.py: every message of the common
dialect). An ATTITUDE here: 12.0 us with ``msg.pack``, 6.6 us with ``pack_unsigned`` (a loop of
20000, warm). Signed links keep pymavlink's path (``Link.pack``).
"""

from __future__ import annotations

import struct
from typing import Any

from pymavlink.dialects.v20 import common as mav

_mcrf4xx: Any = getattr(mav, "mcrf4xx", None)    # pymavlink's fastcrc, when installed

_HEADER = struct.Struct("<BBBBBBBHB")
_CRC = struct.Struct("<H")


def _crc(data: bytes) -> int:
    if _mcrf4xx is not None:
        return int(_mcrf4xx(data, 0xFFFF))
    return int(mav.x25crc(data).crc)


def pack_unsigned(msg: Any, link: Any) -> bytes:
    """Frame ``msg`` as MAVLink 2 with ``link``'s (a pymavlink ``MAVLink``, not signing)
    sequence number and identity, as ``msg.pack(link)`` would; returns the wire bytes."""
    def frame(_mav: Any, crc_extra: int, payload: bytes, force_mavlink1: bool = False) -> bytes:
        body = payload.rstrip(b"\0") or payload[:1]
        msgid = msg._header.msgId
        header = _HEADER.pack(253, len(body), 0, 0, link.seq, link.srcSystem,
                              link.srcComponent, msgid & 0xFFFF, msgid >> 16)
        crc = _crc(header[1:] + body + bytes((crc_extra,)))
        wire = header + body + _CRC.pack(crc)
        msg._header = mav.MAVLink_header(msgid, 0, 0, len(body), link.seq, link.srcSystem,
                                         link.srcComponent)
        msg._payload = body
        msg._crc = crc
        msg._msgbuf = bytearray(wire)
        return wire

    # the generated pack() builds the payload and hands it to self._pack: framed here instead
    msg._pack = frame
    try:
        return bytes(msg.pack(link))
    finally:
        del msg._pack
