"""One MAVLink 2 UDP link: a bound socket, pymavlink framing and peer learning.

Like PX4 SITL the link binds its own port and sends to a default remote until somebody talks
to it; from then on it answers whoever sent the last datagram.
"""

from __future__ import annotations

import errno
import socket
import struct
import sys
import time
from collections import Counter
from typing import Any

from pymavlink.dialects.v20 import common as mav

from bridge.streams import LinkKind, StreamTable

MAX_DATAGRAMS_PER_POLL = 256
Addr = tuple[str, int]
SIGNING_EPOCH_UNIX_S = 1420070400           # MAVLink 2 signing time starts 2015-01-01
UNSIGNED_ALLOWED = frozenset({0, 109})      # HEARTBEAT, RADIO_STATUS


def signing_key(text: str) -> bytes:
    """32-byte key from 64 hex digits, else SHA-256 of the passphrase (as MAVProxy does)."""
    import hashlib
    t = text.strip()
    if len(t) == 64:
        try:
            return bytes.fromhex(t)
        except ValueError:
            pass
    return hashlib.sha256(t.encode()).digest()
# Linux SO_TIMESTAMPNS (== SCM_TIMESTAMPNS): the kernel stamps each datagram on arrival with
# CLOCK_REALTIME (struct timespec), so setpoint arrival times carry no I/O-thread wake-up, GIL
# or parsing delay (each 0.1-1 ms here, i.e. mm of error at helix speeds). Not in `socket`.
SO_TIMESTAMPNS = 35 if sys.platform == "linux" else None
_TIMESPEC = struct.Struct("@qq")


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
        self.kernel_stamps = False
        if SO_TIMESTAMPNS is not None:
            try:
                self.sock.setsockopt(socket.SOL_SOCKET, SO_TIMESTAMPNS, 1)
                self.kernel_stamps = True
            except OSError:
                pass
        self.bind_addr: Addr = self.sock.getsockname()[:2]
        self.peer: Addr = remote
        self.default_remote: Addr = remote
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.streams = StreamTable(kind)
        self.stats: Counter[str] = Counter()

    def enable_signing(self, key: bytes, link_id: int) -> None:
        """MAVLink 2 signing: sign what we send; accept only correctly signed messages (and
        unsigned HEARTBEAT/RADIO_STATUS); pymavlink rejects replays. Rejections count."""
        import time

        sig = self.mav.signing
        sig.secret_key = key
        sig.sign_outgoing = True
        sig.link_id = link_id
        sig.timestamp = int((max(time.time(), SIGNING_EPOCH_UNIX_S) - SIGNING_EPOCH_UNIX_S)
                            * 100_000)

        def allow_unsigned(_mav: Any, msgid: int) -> bool:
            ok = msgid in UNSIGNED_ALLOWED
            if not ok:
                self.stats["rx_rejected_unsigned"] += 1
            return ok
        sig.allow_unsigned_callback = allow_unsigned

    def signing_stats(self) -> dict[str, int]:
        sig = self.mav.signing
        return {"goodsig": sig.goodsig_count, "badsig": sig.badsig_count,
                "unsigned_accepted": sig.unsigned_count, "rejected": sig.reject_count}

    def fileno(self) -> int:
        return self.sock.fileno()

    def recv(self) -> list[Any]:
        """Parse every waiting datagram; returns the messages (bad data included).

        Each message gets ``fc_arrival``: its datagram's arrival on the ``time.perf_counter``
        clock [s] (the kernel's receive stamp when available, else the time it was read).
        """
        out: list[Any] = []
        for _ in range(MAX_DATAGRAMS_PER_POLL):
            try:
                data, anc, _flags, addr = self.sock.recvmsg(65535, 64)
                arrival = time.perf_counter()
                for level, kind, cdata in anc:
                    if (level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS
                            and len(cdata) >= _TIMESPEC.size):
                        sec, nsec = _TIMESPEC.unpack_from(cdata)
                        age = time.time() - (sec + nsec * 1e-9)
                        arrival -= min(max(age, 0.0), 1.0)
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
            if any(m.get_type() != "BAD_DATA" for m in msgs):
                self.peer = (addr[0], addr[1])     # rejected (e.g. unsigned) traffic does not
                                                   # redirect the link
            for m in msgs:
                m.fc_arrival = arrival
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
