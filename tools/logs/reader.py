"""Columnar tlog reader: :func:`read_tlog` returns every message type as numpy columns.

The message sequence (and so every count, including BAD_DATA) is pymavlink's ``recv_match``
loop's on the same file; field values equal pymavlink's decode with the same dialect.
"""

from __future__ import annotations

import contextlib
import mmap
from collections.abc import Callable, Iterable, Mapping
from dataclasses import dataclass, field
from enum import IntEnum
from pathlib import Path

import numpy as np

from tools.logs.decode import (
    Headers,
    Sources,
    checksums_ok,
    crc_extra_of,
    decode_type,
    frame_decodes,
    parse_headers,
)
from tools.logs.dialect import DEFAULT_DIALECT, Dialect, load_dialect
from tools.logs.errors import TlogError
from tools.logs.framing import (
    FrameIndex,
    ProgressFn,
    resync_decisions_ok,
    split_frames,
)
from tools.logs.table import MessageTable

_PLAUSIBLE_US = (631_152_000_000_000, 4_102_444_800_000_000)   # 1990-01-01 .. 2100-01-01


class Status(IntEnum):
    """What pymavlink returns for one event."""

    DECODED = 0    # a message of a known type
    UNKNOWN = 1    # UNKNOWN_<id>: a frame of an id the dialect does not define
    BAD_CRC = 2    # BAD_DATA: a known id with a wrong checksum
    BAD_BYTES = 3  # BAD_DATA: bytes before a start marker, or bad incompat flags


@dataclass(frozen=True)
class Events:
    """Every message of the log in pymavlink's order (decoded, unknown and BAD_DATA).

    Attributes
    ----------
    t_us : numpy.ndarray of uint64
        Log timestamp, microseconds since the Unix epoch.
    status : numpy.ndarray of uint8
        :class:`Status` per event.
    msgid : numpy.ndarray of int64
        Message id (-1 for BAD_BYTES).
    sysid, compid, seq, version : numpy.ndarray of uint8
        Header fields (0 for BAD_BYTES).
    nbytes : numpy.ndarray of int64
        Bytes of the frame or bad-data chunk.
    """

    t_us: np.ndarray
    status: np.ndarray
    msgid: np.ndarray
    sysid: np.ndarray
    compid: np.ndarray
    seq: np.ndarray
    version: np.ndarray
    nbytes: np.ndarray

    def __len__(self) -> int:
        return int(self.t_us.shape[0])


@dataclass(frozen=True)
class Tlog:
    """A decoded telemetry log.

    Attributes
    ----------
    path : Path
        The file read.
    dialect : Dialect
        Message definitions used.
    size : int
        File size in bytes.
    events : Events
        Every message in order, including unknown ids and BAD_DATA.
    tables : Mapping[str, MessageTable]
        Decoded messages by type name (only the requested types when filtered).
    trailing : int
        Bytes at the end of the file that did not complete a frame (truncation).
    warnings : tuple of str
        Human-readable notes on damage found (truncation, bad data, unknown ids).
    resplit : bool
        True when the fast split had to be redone with exact per-frame checksums.
    """

    path: Path
    dialect: Dialect
    size: int
    events: Events
    tables: Mapping[str, MessageTable]
    trailing: int
    warnings: tuple[str, ...] = field(default=())
    resplit: bool = False

    def __getitem__(self, name: str) -> MessageTable:
        try:
            return self.tables[name]
        except KeyError:
            raise TlogError(f"{self.path.name}: no {name} messages in the log") from None

    def __contains__(self, name: object) -> bool:
        return name in self.tables

    def get(self, name: str) -> MessageTable | None:
        """The table of ``name``, or None when the log has none."""
        return self.tables.get(name)

    @property
    def counts(self) -> dict[str, int]:
        """Message name -> count, exactly like a pymavlink ``recv_match`` loop (no BAD_DATA;
        unknown ids appear as ``UNKNOWN_<id>``)."""
        out: dict[str, int] = {}
        st = self.events.status
        for status, prefix in ((Status.DECODED, ""), (Status.UNKNOWN, "UNKNOWN_")):
            ids, n = np.unique(self.events.msgid[st == status], return_counts=True)
            for i, c in zip(ids.tolist(), n.tolist(), strict=True):
                name = self.dialect.by_id[i].name if status == Status.DECODED else f"{prefix}{i}"
                out[name] = c
        return dict(sorted(out.items()))

    @property
    def messages_total(self) -> int:
        """Messages pymavlink would return other than BAD_DATA (decoded + unknown ids)."""
        return int(np.count_nonzero(self.events.status <= Status.UNKNOWN))

    @property
    def bad_data(self) -> int:
        """BAD_DATA messages pymavlink would return (bad checksums and garbage bytes)."""
        return int(np.count_nonzero(self.events.status >= Status.BAD_CRC))

    @property
    def unknown(self) -> dict[int, int]:
        """Message id -> count of frames with ids the dialect does not define."""
        ids, n = np.unique(self.events.msgid[self.events.status == Status.UNKNOWN],
                           return_counts=True)
        return dict(zip(ids.tolist(), n.tolist(), strict=True))

    @property
    def time_range_us(self) -> tuple[int, int]:
        """First and last timestamp of decoded messages (µs since the epoch)."""
        t = self.events.t_us[self.events.status == Status.DECODED]
        return (int(t.min()), int(t.max())) if t.shape[0] else (0, 0)


def _status(index: FrameIndex, hdr: Headers, extra: np.ndarray, ok: np.ndarray) -> np.ndarray:
    status = np.full(len(index), Status.BAD_BYTES, dtype=np.uint8)
    status[hdr.frame & (extra < 0)] = Status.UNKNOWN
    status[hdr.frame & (extra >= 0)] = Status.BAD_CRC
    status[hdr.frame & ok] = Status.DECODED
    return status


def _open_bytes(path: Path) -> tuple[int, mmap.mmap | bytes]:
    if not path.exists():
        raise TlogError(f"{path}: no such file")
    if path.is_dir():
        raise TlogError(f"{path}: is a directory, not a tlog")
    size = path.stat().st_size
    if size == 0:
        raise TlogError(f"{path}: empty file")
    with path.open("rb") as f:
        try:
            return size, mmap.mmap(f.fileno(), 0, access=mmap.ACCESS_READ)
        except (OSError, ValueError):
            return size, f.read()


def _warnings(name: str, trailing: int, status: np.ndarray, unknown: Mapping[int, int],
              t_us: np.ndarray) -> tuple[str, ...]:
    notes: list[str] = []
    if trailing:
        notes.append(f"{name}: file ends inside a frame ({trailing} bytes ignored); "
                     "the log is truncated, results are partial")
    n_crc = int(np.count_nonzero(status == Status.BAD_CRC))
    n_bytes = int(np.count_nonzero(status == Status.BAD_BYTES))
    if n_crc or n_bytes:
        notes.append(f"{name}: skipped {n_crc + n_bytes} BAD_DATA ({n_crc} bad checksums, "
                     f"{n_bytes} runs of garbage bytes)")
    if unknown:
        ids = ", ".join(f"{k}×{v}" for k, v in sorted(unknown.items())[:10])
        notes.append(f"{name}: skipped {sum(unknown.values())} messages of unknown ids ({ids})")
    t = t_us[status == Status.DECODED]
    if t.shape[0] and not (_PLAUSIBLE_US[0] <= int(np.median(t)) <= _PLAUSIBLE_US[1]):
        notes.append(f"{name}: timestamps are not microseconds since 1970; is this a tlog?")
    return tuple(notes)


def read_tlog(path: str | Path, *, dialect: str = DEFAULT_DIALECT,
              types: Iterable[str] | None = None,
              progress: Callable[[float], None] | None = None) -> Tlog:
    """Read a tlog (MAVLink 1 and 2, signed or not) into columns.

    Parameters
    ----------
    path : str or Path
        The ``.tlog`` file.
    dialect : str
        pymavlink dialect for message definitions (default ``ardupilotmega``, as mavutil).
    types : iterable of str, optional
        Decode only these message types (all are still counted).
    progress : callable, optional
        ``progress(fraction)`` with the fraction of the work done (0..1).

    Returns
    -------
    Tlog

    Raises
    ------
    TlogError
        Missing, empty, or no valid MAVLink frame at all (not a tlog).
    """
    path = Path(path)
    dia = load_dialect(dialect)
    wanted = None if types is None else set(types)
    if wanted is not None:
        unknown_names = sorted(wanted - set(dia.by_name))
        if unknown_names:
            raise TlogError(f"unknown message type(s) for dialect {dia.name}: "
                            f"{', '.join(unknown_names)}")
    size, data = _open_bytes(path)
    split_progress: ProgressFn | None = None
    if progress is not None:
        report = progress

        def split_progress(done: int, total: int) -> None:
            report(0.75 * done / max(total, 1))
    try:
        file_bytes = np.frombuffer(data, dtype=np.uint8, count=size)
        known_ids = np.sort(np.fromiter(dia.by_id, dtype=np.int64))
        decodes = frame_decodes(dia)
        index = split_frames(data, size, decodes=decodes, known_ids=known_ids,
                             progress=split_progress)
        sources = Sources(file_bytes, index.aux)
        hdr = parse_headers(index, sources)
        extra = crc_extra_of(hdr.msgid, dia)
        ok = checksums_ok(index, sources, hdr, extra)
        status = _status(index, hdr, extra, ok)
        resplit = False
        if not resync_decisions_ok(index, status >= Status.BAD_CRC):
            resplit = True
            index = split_frames(data, size, decodes=decodes, known_ids=known_ids, exact=True,
                                 progress=split_progress, index_calls=index.index_calls)
            sources = Sources(file_bytes, index.aux)
            hdr = parse_headers(index, sources)
            extra = crc_extra_of(hdr.msgid, dia)
            ok = checksums_ok(index, sources, hdr, extra)
            status = _status(index, hdr, extra, ok)
        tables: dict[str, MessageTable] = {}
        decoded = status == Status.DECODED
        ids = np.unique(hdr.msgid[decoded]).tolist()
        for k, msgid in enumerate(ids):
            spec = dia.by_id[msgid]
            if wanted is not None and spec.name not in wanted:
                continue
            sel = np.flatnonzero(decoded & (hdr.msgid == msgid))
            tables[spec.name] = decode_type(spec, sel, index, sources, hdr)
            if progress is not None:
                progress(0.75 + 0.25 * (k + 1) / len(ids))
        del file_bytes, sources
    finally:
        if isinstance(data, mmap.mmap):
            with contextlib.suppress(BufferError):
                data.close()
    if not decoded.any():
        raise TlogError(f"{path}: not a MAVLink telemetry log (no valid frame in {size} bytes)")
    events = Events(t_us=index.t_us, status=status, msgid=hdr.msgid, sysid=hdr.sysid,
                    compid=hdr.compid, seq=hdr.seq, version=hdr.version, nbytes=index.length)
    unknown_ids = dict(zip(*(a.tolist() for a in np.unique(
        hdr.msgid[status == Status.UNKNOWN], return_counts=True)), strict=True))
    return Tlog(path=path, dialect=dia, size=size, events=events, tables=tables,
                trailing=index.trailing, resplit=resplit,
                warnings=_warnings(path.name, index.trailing, status, unknown_ids, index.t_us))
