"""One MAVLink 2 UDP link: a bound socket, pymavlink framing and peer learning.

Like PX4 SITL the link binds its own port and sends to a default remote until somebody talks
to it; the first sender becomes its partner and keeps it (PX4 MavlinkReceiver::run,
``set_client_source_initialized``): a second client on the same link is heard, but the
telemetry stays with the partner.
"""

from __future__ import annotations

import errno
import socket
import struct
import sys
import time
from collections import Counter
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mav

from bridge.mavpack import pack_unsigned
from bridge.streams import LinkKind, StreamTable

MAX_DATAGRAMS_PER_POLL = 16        # parsed per call (each one a unit between two ticks)
RX_RATE_HZ = 2000.0                # datagrams parsed per second per link (a GCS sends < 300)
RX_BURST = 200                     # token-bucket depth [datagrams]
DISCARD_PER_POLL = 32              # over the limit: read and drop (unparsed) at most this many
MAX_DATAGRAM = 2048                # bytes parsed per datagram (a MAVLink 2 frame is <= 280)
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
        self.partner_set = False            # the first sender is the partner from then on
        self.mav = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
        self.mav.robust_parsing = True
        self.streams = StreamTable(kind)
        self.stats: Counter[str] = Counter()
        self.tokens = float(RX_BURST)
        self.t_tokens = time.perf_counter()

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

    def _take_token(self) -> bool:
        """Token bucket: RX_RATE_HZ datagrams/s parsed, bursts of RX_BURST."""
        now = time.perf_counter()
        self.tokens = min(float(RX_BURST), self.tokens + (now - self.t_tokens) * RX_RATE_HZ)
        self.t_tokens = now
        if self.tokens < 1.0:
            return False
        self.tokens -= 1.0
        return True

    def _discard(self) -> None:
        """Over the rate limit: drop waiting datagrams unparsed (counted), so a flood costs a
        syscall per datagram and leaves the newest traffic, not a stale backlog, queued."""
        for _ in range(DISCARD_PER_POLL):
            try:
                self.sock.recv(1)
            except BlockingIOError:
                return
            except OSError:
                continue
            self.stats["rx_rate_limited"] += 1

    def recv(self, budget: int = MAX_DATAGRAMS_PER_POLL,
             before_each: Callable[[], None] | None = None) -> list[Any]:
        """Parse up to ``budget`` waiting datagrams within the link's rate limit; returns the
        messages (bad data included). Datagrams over the limit are dropped and counted.

        Each message gets ``fc_arrival``: its datagram's arrival on the ``time.perf_counter``
        clock [s] (the kernel's receive stamp when available, else the time it was read).
        ``before_each`` is called before each datagram is read and parsed (the vehicle's
        ``between_ticks``: one datagram is the unit of work that may run up to a deadline).
        """
        out: list[Any] = []
        for _ in range(budget):
            if before_each is not None:
                before_each()
            if not self._take_token():
                self._discard()
                break
            try:
                data, anc, flags, addr = self.sock.recvmsg(MAX_DATAGRAM, 64)
                arrival = time.perf_counter()
                for level, kind, cdata in anc:
                    if (level == socket.SOL_SOCKET and kind == SO_TIMESTAMPNS
                            and len(cdata) >= _TIMESPEC.size):
                        sec, nsec = _TIMESPEC.unpack_from(cdata)
                        age = time.time() - (sec + nsec * 1e-9)
                        arrival -= min(max(age, 0.0), 1.0)
            except BlockingIOError:
                self.tokens += 1.0           # nothing read: give the token back
                break
            except OSError as exc:           # ICMP port unreachable from an earlier send
                if exc.errno in (errno.ECONNREFUSED, errno.ECONNRESET):
                    continue
                raise
            self.stats["rx_datagrams"] += 1
            if flags & socket.MSG_TRUNC:
                self.stats["rx_oversize"] += 1       # the rest of the datagram is dropped
            try:
                msgs = self.mav.parse_buffer(data) or []
            except Exception:                # pymavlink raises MAVError on garbage
                self.stats["rx_garbage"] += 1
                msgs = []
            finally:
                self._end_datagram()
            self.tokens -= max(0, len(msgs) - 1)    # the limit counts messages, not datagrams
            if not msgs:
                continue
            if not self.partner_set and any(m.get_type() != "BAD_DATA" for m in msgs):
                self.peer = (addr[0], addr[1])     # rejected (e.g. unsigned) traffic does not
                self.partner_set = True            # pick the partner
            elif (addr[0], addr[1]) != self.peer:
                self.stats["rx_not_partner"] += 1
            for m in msgs:
                m.fc_arrival = arrival
            out.extend(msgs)
        return out

    def _end_datagram(self) -> None:
        """A MAVLink frame never spans UDP datagrams: drop a partial frame at the end of one
        (a truncated or lying length field) so it cannot swallow the start of the next."""
        m = self.mav
        if m.buf_len() > 0:
            self.stats["rx_partial_frame"] += 1
            m.buf = bytearray()
            m.buf_index = 0
            m.expected_length = mav.HEADER_LEN_V1 + 2
            m.have_prefix_error = False

    def pack(self, msg: Any) -> bytes:
        if self.mav.signing.sign_outgoing:
            buf = bytes(msg.pack(self.mav))
        else:
            buf = pack_unsigned(msg, self.mav)      # the same bytes, about half the time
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
