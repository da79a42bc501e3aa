"""Vectorised header parsing, checksum checks and per-type payload decoding of split frames."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from tools.logs.crc import x25, x25_rows
from tools.logs.dialect import Dialect, FieldKind, MessageSpec
from tools.logs.framing import V2, EventKind, FrameIndex, rows
from tools.logs.table import MessageTable


@dataclass(frozen=True)
class Headers:
    """Header fields of every event (zeros for BAD events).

    Attributes
    ----------
    frame : numpy.ndarray of bool
        Event is a complete frame (kind FRAME).
    version : numpy.ndarray of uint8
        1 or 2 (0 for non-frames).
    msgid : numpy.ndarray of int32
    payload_len, header_len : numpy.ndarray of int16
    seq, sysid, compid : numpy.ndarray of uint8
    signed : numpy.ndarray of bool
    """

    frame: np.ndarray
    version: np.ndarray
    msgid: np.ndarray
    payload_len: np.ndarray
    header_len: np.ndarray
    seq: np.ndarray
    sysid: np.ndarray
    compid: np.ndarray
    signed: np.ndarray


class Sources:
    """The byte sources of a :class:`FrameIndex`: the file and the auxiliary buffer."""

    def __init__(self, file_bytes: np.ndarray, aux: bytes) -> None:
        self.arrays = (file_bytes, np.frombuffer(aux, dtype=np.uint8))

    def rows(self, src: np.ndarray, starts: np.ndarray, width: int) -> np.ndarray:
        """``width`` bytes at ``starts`` in each event's source (zero past the end)."""
        out = np.zeros((starts.shape[0], width), dtype=np.uint8)
        for s, arr in enumerate(self.arrays):
            sel = src == s
            if sel.any():
                out[sel] = rows(arr, starts[sel], width)
        return out


def parse_headers(index: FrameIndex, sources: Sources) -> Headers:
    """Read the header of every frame event."""
    n = len(index)
    frame = index.kind == EventKind.FRAME
    h = sources.rows(index.src, index.off, 10)
    h[~frame] = 0
    v2 = frame & (h[:, 0] == V2)
    v1 = frame & ~v2
    msgid = np.where(v2, h[:, 7].astype(np.int64) | (h[:, 8].astype(np.int64) << 8)
                     | (h[:, 9].astype(np.int64) << 16), h[:, 5].astype(np.int64))
    pick = np.where(v2[:, None], h[:, 4:7], h[:, 2:5])
    return Headers(
        frame=frame,
        version=np.where(v2, 2, np.where(v1, 1, 0)).astype(np.uint8),
        msgid=np.where(frame, msgid, -1).astype(np.int32),
        payload_len=h[:, 1].astype(np.int16),
        header_len=np.where(v2, 10, 6).astype(np.int16),
        seq=np.ascontiguousarray(pick[:, 0]) if n else np.zeros(0, np.uint8),
        sysid=np.ascontiguousarray(pick[:, 1]) if n else np.zeros(0, np.uint8),
        compid=np.ascontiguousarray(pick[:, 2]) if n else np.zeros(0, np.uint8),
        signed=v2 & ((h[:, 2] & 1) == 1),
    )


def crc_extra_of(msgid: np.ndarray, dialect: Dialect) -> np.ndarray:
    """CRC_EXTRA per event (-1 for message ids the dialect does not know)."""
    ids, inverse = np.unique(msgid, return_inverse=True)
    table = np.array([dialect.by_id[i].crc_extra if i in dialect.by_id else -1
                      for i in ids.tolist()], dtype=np.int64)
    return table[inverse] if ids.shape[0] else np.zeros(0, np.int64)


def checksums_ok(index: FrameIndex, sources: Sources, hdr: Headers,
                 extra: np.ndarray) -> np.ndarray:
    """True for frames of known ids whose X.25 checksum (with CRC_EXTRA) matches."""
    ok = np.zeros(len(index), dtype=bool)
    known = hdr.frame & (extra >= 0)
    covered = hdr.header_len - 1 + hdr.payload_len
    for length in np.unique(covered[known]).tolist():
        sel = np.flatnonzero(known & (covered == length))
        body = sources.rows(index.src[sel], index.off[sel] + 1, int(length))
        want = x25_rows(body, extra[sel].astype(np.uint8))
        stored = sources.rows(index.src[sel], index.off[sel] + 1 + int(length), 2)
        got = stored[:, 0].astype(np.uint16) | (stored[:, 1].astype(np.uint16) << 8)
        ok[sel] = want == got
    return ok


def frame_decodes(dialect: Dialect) -> Callable[[bytes], bool]:
    """Scalar oracle for :func:`tools.logs.framing.split_frames`: does this frame decode?"""

    def oracle(frame: bytes) -> bool:
        v2 = frame[0] == V2
        hlen = 10 if v2 else 6
        msgid = (frame[7] | frame[8] << 8 | frame[9] << 16) if v2 else frame[5]
        spec = dialect.by_id.get(msgid)
        if spec is None:
            return True
        end = hlen + frame[1]
        return x25(frame[1:end], spec.crc_extra) == (frame[end] | frame[end + 1] << 8)

    return oracle


def _chars(col: np.ndarray) -> np.ndarray:
    out = np.empty(col.shape[0], dtype=object)
    for i, raw in enumerate(col.tolist()):
        out[i] = raw.split(b"\x00", 1)[0].decode("ascii", errors="replace")
    return out


def decode_type(spec: MessageSpec, sel: np.ndarray, index: FrameIndex, sources: Sources,
                hdr: Headers) -> MessageTable:
    """Decode all selected frames (one message type) into columns.

    MAVLink 2 payloads with trailing zeros removed are zero-padded to the full size, as
    pymavlink does.
    """
    size = spec.size
    starts = index.off[sel] + hdr.header_len[sel]
    payload = sources.rows(index.src[sel], starts, size)
    plen = hdr.payload_len[sel]
    if (plen < size).any():
        payload[np.arange(size)[None, :] >= plen[:, None]] = 0
    rec = payload.view(spec.wire_dtype)[:, 0] if sel.shape[0] else np.zeros(0, spec.wire_dtype)
    columns: dict[str, np.ndarray] = {}
    for field in spec.fields:
        raw = rec[field.name]
        if field.kind is FieldKind.CHARS:
            columns[field.name] = _chars(raw)
        else:
            columns[field.name] = np.ascontiguousarray(raw, dtype=raw.dtype.newbyteorder("="))
    return MessageTable(
        spec=spec, index=sel.astype(np.int64), t_us=index.t_us[sel], sysid=hdr.sysid[sel],
        compid=hdr.compid[sel], seq=hdr.seq[sel], version=hdr.version[sel],
        signed=hdr.signed[sel], columns=columns,
    )
