"""Split a tlog into MAVLink frames exactly as pymavlink's ``mavlogfile.recv_msg`` loop does.

pymavlink reads a tlog as a stream: before every message it reads 8 bytes as the big-endian
microsecond timestamp, then feeds the parser as many bytes as it asks for. Garbage in front of
a start marker becomes one BAD_DATA message (only as far as the bytes already read); after a
BAD_DATA it resynchronises by sliding the timestamp window byte by byte until the timestamp is
within 3 days of the last good message. A frame with a bad checksum is skipped whole.

We emulate that state machine byte for byte, so message counts and BAD_DATA counts equal
pymavlink's on any input, but without decoding: the common case (a timestamp followed by one
complete frame) runs in a tight loop that only records the frame offset. The one decision that
depends on a checksum (whether to resynchronise after a frame) is taken optimistically and
verified afterwards with vectorised checksums (see :mod:`tools.logs.decode`); the rare file
where the guess was wrong is re-split with exact per-frame checksums.

``mavutil.mavlink_connection(file)`` returns a ``mavmmaplog``, whose constructor first indexes
the file and calls ``recv_msg`` once at the first message of every type it finds; the parser
state those calls leave (buffer, expected length, last message) carries into the real loop,
which then starts again at offset 0. We emulate that too (:func:`mmap_index_calls`).
"""

from __future__ import annotations

import struct
from array import array
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import IntEnum

import numpy as np

from tools.logs.wire import V1, V2, ByteSource

RESYNC_WINDOW_S = 3 * 24 * 60 * 60    # pymavlink's scan_timestamp plausibility window
_CHUNK = 1 << 20                      # bytes between progress callbacks

_BE_U64 = struct.Struct(">Q")

FrameOracle = Callable[[bytes], bool]        # True when a frame decodes (not BAD_DATA)
ProgressFn = Callable[[int, int], None]      # (bytes done, bytes total)


class EventKind(IntEnum):
    """What one step of pymavlink's receive loop returned."""

    FRAME = 0   # a complete frame: a message, an UNKNOWN_<id>, or BAD_DATA if its CRC is bad
    BAD = 1     # BAD_DATA for sure: bytes before a start marker, or bad incompat flags


@dataclass(frozen=True)
class FrameIndex:
    """Every message pymavlink's loop would return, in order (before checksum checks).

    Attributes
    ----------
    kind : numpy.ndarray of uint8
        :class:`EventKind` per event.
    src : numpy.ndarray of uint8
        0 when the frame bytes are ``file[off:off+length]``, 1 when they are in :attr:`aux`
        (a frame pymavlink assembled from non-contiguous bytes around a misread timestamp).
    off, length : numpy.ndarray of int64
        Where the event's bytes are, and how many.
    t_us : numpy.ndarray of uint64
        Timestamp pymavlink gives the message, microseconds since the Unix epoch.
    tbuf_us : numpy.ndarray of uint64
        The timestamp read before the message (before any resynchronising scan).
    has_tbuf : numpy.ndarray of bool
        False when the file ended inside the timestamp.
    scanned : numpy.ndarray of bool
        True when pymavlink resynchronised the timestamp before this message.
    aux : bytes
        Bytes of frames with ``src == 1``.
    size : int
        File size in bytes.
    trailing : int
        Bytes at the end of the file that made no message (a truncated last record).
    initial_bad, initial_good_t : bool, float or None
        Parser state before the first event (left by ``mavmmaplog``'s indexing reads): was the
        last message BAD_DATA, and the time of the last good one.
    index_calls : numpy.ndarray of int64
        Offsets where ``mavmmaplog`` read a message while indexing (see
        :func:`tools.logs.mmapindex.mmap_index_calls`).
    """

    kind: np.ndarray
    src: np.ndarray
    off: np.ndarray
    length: np.ndarray
    t_us: np.ndarray
    tbuf_us: np.ndarray
    has_tbuf: np.ndarray
    scanned: np.ndarray
    aux: bytes
    size: int
    trailing: int
    initial_bad: bool = False
    initial_good_t: float | None = None
    index_calls: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def __len__(self) -> int:
        return int(self.kind.shape[0])


class _Splitter:
    """pymavlink's mavlogfile + MAVLink parser state, with a fast path for clean records."""

    def __init__(self, data: ByteSource, size: int, oracle: FrameOracle | None,
                 progress: ProgressFn | None, resolve: FrameOracle | None = None) -> None:
        self.data = data
        self.size = size
        self.oracle = oracle          # exact mode: check every frame
        self.resolve = resolve        # optimistic mode: check the last frame when it matters
        self.progress = progress
        self.pos = 0                 # file position
        self.buf = bytearray()       # parser buffer (bytes read, not yet consumed)
        self.buf_start: int | None = None   # file offset of buf[0] while buf is contiguous
        self.expected = 8            # parser's expected_length
        self.last_bad: bool | None = None   # None before the first message
        self.last_good_t: float | None = None
        self.tus: int | None = None         # current timestamp (pymavlink's _timestamp)
        self.fast = array("q")              # offsets of fast-path frames
        # optimistic mode: the last message is a frame assumed good (not checked yet)
        self.last_pending = False
        self.resolved_upto = (-1, -1)       # (fast, slow) index up to which goodness is exact
        self.resolved_good_t: float | None = None
        # slow events: (number of fast frames before, kind, src, off, length, t, tbuf, has, scan)
        self.slow: list[tuple[int, int, int, int, int, int, int, bool, bool]] = []
        self.aux = bytearray()
        self._chunk = b""
        self.short_ts = 0
        self.initial_bad: bool | None = None     # state left by mavmmaplog's indexing
        self.initial_good_t: float | None = None

    # -- fast path ---------------------------------------------------------------------------
    def run_fast(self) -> None:
        """Consume records ``timestamp + complete frame`` while nothing unusual happens."""
        data, size, fast = self.data, self.size, self.fast
        append = fast.append
        pos, E = self.pos, self.expected
        n0 = len(fast)
        if pos + 8 > size:
            return
        # Top two timestamp bytes of the last good message: a record whose timestamp differs
        # there (garbage read as a timestamp) goes to the slow path, which decides exactly
        # whether pymavlink resynchronises.
        if self.last_good_t is None:
            r0, r1 = data[pos], data[pos + 1]
        else:
            top = int(self.last_good_t * 1e6) >> 48
            r0, r1 = top >> 8, top & 0xFF
        while True:
            lim = min(size, pos + _CHUNK)
            while pos + 8 + E <= lim:
                if data[pos] != r0 or data[pos + 1] != r1:
                    break
                p = pos + 8
                b0 = data[p]
                if b0 == V2:
                    flags = data[p + 2]
                    if flags > 1:
                        break
                    L = data[p + 1] + (25 if flags else 12)
                    En = 12
                elif b0 == V1:
                    L = data[p + 1] + 8
                    En = 8
                else:
                    break
                if L < E or p + L > size:
                    break
                append(p)
                pos = p + L
                E = En
            else:
                if lim < size:
                    if self.progress is not None:
                        self.progress(pos, size)
                    continue
            break
        if len(fast) > n0:
            last = fast[-1]
            self.tus = _BE_U64.unpack_from(data, last - 8)[0]
            self.last_good_t = self.tus * 1.0e-6
            self.last_bad = False
            self.last_pending = True
        self.pos, self.expected = pos, E

    def _frame_bytes(self, src: int, off: int) -> bytes:
        raw = self.data if src == 0 else self.aux
        length = raw[off + 1] + (12 + (13 if raw[off + 2] & 1 else 0) if raw[off] == V2 else 8)
        return bytes(raw[off: off + length])

    def _walk_back(self) -> tuple[float | None, bool]:
        """Check recent frames, newest first, down to the last exactly known point.

        Returns the time of the newest message that decodes (pymavlink's ``_last_timestamp``)
        and whether that message is the newest of all.
        """
        assert self.resolve is not None
        fi, si = len(self.fast) - 1, len(self.slow) - 1
        stop_f, stop_s = self.resolved_upto
        newest = True
        found: float | None = self.resolved_good_t
        while fi > stop_f or si > stop_s:
            if si > stop_s and self.slow[si][0] > fi:        # the slow event is newer
                _, kind, src, off, _, t, _, _, _ = self.slow[si]
                si -= 1
                good = kind == EventKind.FRAME and self.resolve(self._frame_bytes(src, off))
            else:
                off = self.fast[fi]
                fi -= 1
                good = self.resolve(self._frame_bytes(0, off))
                t = _BE_U64.unpack_from(self.data, off - 8)[0] if good else 0
            if good:
                found = t * 1.0e-6
                break
            newest = False
        else:
            newest = False
        self.resolved_upto = (len(self.fast) - 1, len(self.slow) - 1)
        self.resolved_good_t = found
        return found, newest

    def _resolve_last(self, t: float) -> None:
        """Before a timestamp far from the optimistic last good time, find the exact one
        (pymavlink rescans when the last message is BAD_DATA and the time is 3 days away)."""
        if self.resolve is None or self.last_good_t is None or self.last_bad is None:
            return
        if not (self.last_pending or self.last_bad) or abs(t - self.last_good_t) <= \
                RESYNC_WINDOW_S:
            return
        self.last_good_t, newest_good = self._walk_back()
        self.last_bad = not newest_good
        self.last_pending = False

    # -- slow path: one call of mavlogfile.recv_msg ------------------------------------------
    def _read(self, n: int) -> int:
        """``f.read(n)`` into the parser buffer; returns the number of bytes read."""
        start = self.pos
        end = min(self.size, start + n)
        if end <= start:
            return 0
        if not self.buf:
            self.buf_start = start
        elif self.buf_start is not None and self.buf_start + len(self.buf) != start:
            self.buf_start = None
        self.buf += self.data[start:end]
        self.pos = end
        return end - start

    def _consume(self, n: int) -> tuple[int, int]:
        """Drop ``n`` bytes from the buffer front; returns (src, off) of those bytes."""
        chunk = bytes(self.buf[:n])
        del self.buf[:n]
        if self.buf_start is not None:
            where = (0, self.buf_start)
            self.buf_start = self.buf_start + n if self.buf else None
        else:
            where = (1, len(self.aux))
            self.aux += chunk
        self._chunk = chunk
        return where

    def _pre_message(self) -> tuple[int, bool, bool]:
        """Read the timestamp; returns (tbuf, has_tbuf, scanned)."""
        data, size = self.data, self.size
        if self.pos + 8 > size:
            self.short_ts += size - self.pos     # the short read is consumed
            self.pos = size
            return 0, False, False
        tbuf = _BE_U64.unpack_from(data, self.pos)[0]
        self.pos += 8
        tus = tbuf
        scanned = False
        self._resolve_last(tbuf * 1.0e-6)
        last_t = self.last_good_t
        if last_t is not None and self.last_bad and abs(tbuf * 1.0e-6 - last_t) > RESYNC_WINDOW_S:
            scanned = True
            while abs(tus * 1.0e-6 - last_t) > RESYNC_WINDOW_S and self.pos < size:
                self.pos += 1
                tus = _BE_U64.unpack_from(data, self.pos - 8)[0]
        self.tus = tus
        return tbuf, True, scanned

    def _parse(self) -> tuple[EventKind, int] | None:
        """One ``__parse_char_legacy`` call; returns (kind, byte count) of a message or None."""
        buf = self.buf
        n = len(buf)
        if n >= 1 and buf[0] != V1 and buf[0] != V2:
            i = 1
            while i < n and buf[i] != V1 and buf[i] != V2:
                i += 1
            self.expected = 8
            return EventKind.BAD, i
        header_len = 10 if n >= 1 and buf[0] == V2 else 6
        magic = flags = 0
        if n >= 3:
            magic, length, flags = buf[0], buf[1], buf[2]
            self.expected = length + (13 if magic == V2 and flags & 1 else 0) + header_len + 2
        if self.expected >= header_len + 2 and n >= self.expected:
            total = self.expected
            self.expected = header_len + 2
            if magic == V2 and flags & ~1:
                return EventKind.BAD, total
            return EventKind.FRAME, total
        return None

    def run_slow(self) -> bool:
        """One ``recv_msg``; records its message. Returns False at end of file (no message)."""
        tbuf, has_tbuf, scanned = self._pre_message()
        while True:
            n = self.expected - len(self.buf)
            got = self._read(n if n > 0 else 1)
            result = self._parse()
            if result is not None:
                break
            if got == 0:
                return False
        kind, count = result
        src, off = self._consume(count)
        if kind == EventKind.FRAME:
            good = self.oracle(self._chunk) if self.oracle is not None else True
        else:
            good = False
        tus = self.tus if self.tus is not None else 0
        self.slow.append((len(self.fast), int(kind), src, off, count, tus, tbuf, has_tbuf,
                          scanned))
        self.last_bad = not good
        self.last_pending = good and self.oracle is None
        if good:
            self.last_good_t = tus * 1.0e-6
        return True

    def fast_frames(self) -> np.ndarray:
        """Offsets of the frames taken by the fast path (each right after its timestamp)."""
        return np.frombuffer(self.fast, dtype=np.int64).copy() if len(self.fast) else np.zeros(
            0, np.int64)

    def first_is_fast(self) -> bool:
        """True when the first message was a fast-path frame right after offset 0's timestamp."""
        return len(self.fast) > 0 and self.fast[0] == 8 and (
            not self.slow or self.slow[0][0] > 0)

    def fast_allowed(self) -> bool:
        return self.oracle is None and not self.buf and not self.last_bad

    def finish(self, index_calls: np.ndarray) -> FrameIndex:
        fast_off = np.frombuffer(self.fast, dtype=np.int64) if len(self.fast) else np.zeros(
            0, np.int64)
        nf, ns = fast_off.shape[0], len(self.slow)
        src_bytes = np.frombuffer(self.data, dtype=np.uint8, count=self.size)
        if nf:
            ts = rows(src_bytes, fast_off - 8, 8).view(">u8")[:, 0].astype(np.uint64)
            first = src_bytes[fast_off + 1].astype(np.int64)
            magic = src_bytes[fast_off]
            flags = np.where(magic == V2, src_bytes[fast_off + 2], 0)
            fast_len = first + np.where(magic == V2, 12 + 13 * (flags & 1), 8)
        else:
            ts = np.zeros(0, np.uint64)
            fast_len = np.zeros(0, np.int64)
        slow = np.array(self.slow, dtype=np.dtype([
            ("before", np.int64), ("kind", np.uint8), ("src", np.uint8), ("off", np.int64),
            ("length", np.int64), ("t", np.uint64), ("tbuf", np.uint64), ("has", bool),
            ("scan", bool)])) if ns else None
        total = nf + ns
        kind = np.zeros(total, np.uint8)
        src = np.zeros(total, np.uint8)
        off = np.zeros(total, np.int64)
        length = np.zeros(total, np.int64)
        t_us = np.zeros(total, np.uint64)
        tbuf = np.zeros(total, np.uint64)
        has = np.ones(total, bool)
        scanned = np.zeros(total, bool)
        if slow is not None:
            slow_pos = slow["before"] + np.arange(ns)
            fast_pos = np.arange(nf) + np.searchsorted(slow["before"], np.arange(nf),
                                                       side="right")
            kind[slow_pos] = slow["kind"]
            src[slow_pos] = slow["src"]
            off[slow_pos] = slow["off"]
            length[slow_pos] = slow["length"]
            t_us[slow_pos] = slow["t"]
            tbuf[slow_pos] = slow["tbuf"]
            has[slow_pos] = slow["has"]
            scanned[slow_pos] = slow["scan"]
        else:
            fast_pos = np.arange(nf)
        off[fast_pos] = fast_off
        length[fast_pos] = fast_len
        t_us[fast_pos] = ts
        tbuf[fast_pos] = ts
        return FrameIndex(kind=kind, src=src, off=off, length=length, t_us=t_us, tbuf_us=tbuf,
                          has_tbuf=has, scanned=scanned, aux=bytes(self.aux), size=self.size,
                          trailing=len(self.buf) + self.short_ts,
                          initial_bad=bool(self.initial_bad),
                          initial_good_t=self.initial_good_t, index_calls=index_calls)


def rows(arr: np.ndarray, starts: np.ndarray, width: int) -> np.ndarray:
    """Rows ``arr[s:s+width]`` for every start (zero-filled past the end of ``arr``).

    Parameters
    ----------
    arr : numpy.ndarray of uint8
        Source bytes.
    starts : numpy.ndarray of int64
        Start offset of each row.
    width : int
        Row length in bytes.

    Returns
    -------
    numpy.ndarray of uint8, shape (len(starts), width)
    """
    out = np.zeros((starts.shape[0], width), dtype=np.uint8)
    if width == 0 or starts.shape[0] == 0:
        return out
    size = arr.shape[0]
    inside = starts + width <= size
    if size >= width:
        win = np.lib.stride_tricks.sliding_window_view(arr, width)
        out[inside] = win[starts[inside]]
    for i in np.flatnonzero(~inside):
        s = int(starts[i])
        chunk = arr[s:size]
        out[i, : chunk.shape[0]] = chunk
    return out


def _run(data: ByteSource, size: int, init: _Splitter | None, oracle: FrameOracle | None,
         resolve: FrameOracle, progress: ProgressFn | None) -> _Splitter:
    """The main ``recv_match`` loop from offset 0, starting from ``init``'s parser state."""
    s = _Splitter(data, size, oracle, progress, resolve)
    if init is not None:
        s.buf, s.buf_start, s.expected = bytearray(init.buf), init.buf_start, init.expected
        s.last_bad, s.last_good_t, s.tus = init.last_bad, init.last_good_t, init.tus
        s.resolved_good_t = init.last_good_t
    else:
        s.expected = 12     # the usual state after mavmmaplog's reads (checked by the caller)
    s.initial_bad, s.initial_good_t = s.last_bad, s.last_good_t
    while True:
        if s.fast_allowed():
            s.run_fast()
        if not s.run_slow():
            break
    if progress is not None:
        progress(size, size)
    return s


def split_frames(data: ByteSource, size: int, *, decodes: FrameOracle,
                 known_ids: np.ndarray, exact: bool = False,
                 progress: ProgressFn | None = None,
                 index_calls: np.ndarray | None = None) -> FrameIndex:
    """Split tlog bytes into the messages pymavlink's ``recv_match`` loop would return.

    Parameters
    ----------
    data : bytes-like
        The whole file (``bytes`` or an ``mmap``).
    size : int
        Number of bytes of ``data`` to use.
    decodes : callable
        ``decodes(frame_bytes) -> bool``: does a frame decode (known id with a good checksum,
        or an unknown id)? Used for ``mavmmaplog``'s indexing reads, and for every frame when
        ``exact``.
    known_ids : numpy.ndarray of int64
        Sorted message ids the dialect defines.
    exact : bool
        Check every frame with ``decodes`` (slow). Otherwise every frame is assumed to decode,
        which is exact unless a bad frame is followed by an implausible timestamp; see
        :func:`resync_decisions_ok`.
    progress : callable, optional
        Called as ``progress(bytes_done, bytes_total)`` every megabyte.
    index_calls : numpy.ndarray, optional
        Offsets of ``mavmmaplog``'s indexing reads if already known (see
        :attr:`FrameIndex.index_calls`).

    Returns
    -------
    FrameIndex
    """
    from tools.logs.mmapindex import mmap_index_calls

    oracle = decodes if exact else None
    guess: _Splitter | None = None
    if index_calls is None:
        guess = _run(data, size, None, oracle, decodes, progress)
        index_calls = mmap_index_calls(data, size, guess.fast_frames(), known_ids)
    init = _Splitter(data, size, decodes, None)
    for ofs in index_calls.tolist():
        init.pos = int(ofs)
        init.run_slow()
    clean = not init.buf and not init.last_bad
    if guess is not None and clean and guess.first_is_fast():
        guess.initial_bad, guess.initial_good_t = init.last_bad, init.last_good_t
        main = guess
    else:
        main = _run(data, size, init, oracle, decodes, progress)
    return main.finish(index_calls)


def resync_decisions_ok(index: FrameIndex, bad: np.ndarray) -> bool:
    """Check the optimistic split: was every resync decision the one pymavlink takes?

    Parameters
    ----------
    index : FrameIndex
        Result of :func:`split_frames` without an oracle.
    bad : numpy.ndarray of bool
        Per event, True when pymavlink returns BAD_DATA for it (known kind BAD, or a frame
        whose checksum fails).

    Returns
    -------
    bool
        True when the split equals pymavlink's; False when it must be redone with an oracle.
    """
    n = len(index)
    if n == 0 or not (bad.any() or index.initial_bad):
        return True
    good_idx = np.where(~bad, np.arange(n), -1)
    last_good = np.maximum.accumulate(good_idx)
    prev_good = np.concatenate(([-1], last_good[:-1]))      # last good strictly before i
    prev_bad = np.concatenate(([index.initial_bad], bad[:-1]))
    init_t = index.initial_good_t
    t_good = np.where(prev_good >= 0, index.t_us[np.maximum(prev_good, 0)] * 1.0e-6,
                      0.0 if init_t is None else init_t)
    has_good = (prev_good >= 0) | (init_t is not None)
    far = np.abs(index.tbuf_us * 1.0e-6 - t_good) > RESYNC_WINDOW_S
    should = prev_bad & has_good & index.has_tbuf & far
    return bool(np.array_equal(should, index.scanned))
