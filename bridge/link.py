"""One MAVLink 2 UDP link: a bound socket, pymavlink framing and peer learning.

Like PX4 SITL the link binds its own port and sends to a default remote until somebody talks
to it; from then on it answers whoever sent the last datagram.
"""

from __future__ import annotations

import errno
import socket
from collections import Counter
from typing import Any

from pymavlink.dialects.v20 import common as mav

from bridge.streams import LinkKind, StreamTable

MAX_DATAGRAMS_PER_POLL = 256
Addr = tuple[str, int]


class Link:
    """A UDP MAVLink endpoint.

    Parameters
    ----------
    name : str
        "gcs" or "api" (for messages and stats).
    kind : LinkKind
        Which PX4 stream set it runs.
    bind, remote : (host, port)
        Local address to bind and the default peer to send to.
    sysid, compid : int
        Our MAVLink identity.
    """

    def __init__(self, name: str, kind: LinkKind, bind: Addr, remote: Addr, sysid: int,
                 compid: int) -> None:
        self.name = name
        self.kind = kind
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
        self.sock.bind(bind)
        self.sock.setblocking(False)
        self.bind_addr: Addr = self.sock.getsockname()[:2]
        self.peer: Addr = remote
        self.default_remote: Addr = remote
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.streams = StreamTable(kind)
        self.stats: Counter[str] = Counter()

    def fileno(self) -> int:
        return self.sock.fileno()

    def recv(self) -> list[Any]:
        """Parse every waiting datagram; returns the messages (bad data included)."""
        out: list[Any] = []
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, addr = self.sock.recvfrom(65535)
            except BlockingIOError:
                break
            except OSError as exc:           # ICMP port unreachable from an earlier send
                if exc.errno in (errno.ECONNREFUSED, errno.ECONNRESET):
                    continue
                raise
            self.stats["rx_datagrams"] += 1
            try:
                msgs = self.mav.parse_buffer(data) or []
            except Exception:                # pymavlink raises MAVError on garbage
                self.stats["rx_garbage"] += 1
                continue
            if msgs:
                self.peer = (addr[0], addr[1])
            out.extend(msgs)
        return out

    def pack(self, msg: Any) -> bytes:
        buf = bytes(msg.pack(self.mav))
        self.mav.seq = (self.mav.seq + 1) % 256
        return buf

    def send(self, msg: Any) -> bytes:
        """Pack and send ``msg`` to the current peer; returns the packet (for the tlog)."""
        buf = self.pack(msg)
        try:
            self.sock.sendto(buf, self.peer)
            self.stats["tx"] += 1
        except OSError:                      # nobody listening yet, or buffer full
            self.stats["tx_error"] += 1
        return buf

    def close(self) -> None:
        self.sock.close()
