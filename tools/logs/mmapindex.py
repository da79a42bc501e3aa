"""Where pymavlink's ``mavmmaplog`` reads messages while it indexes a tlog.

``mavutil.mavlink_connection("x.tlog")`` returns a ``mavmmaplog``. Its ``init_arrays`` walks the
file: at ``ofs``, if ``file[ofs+8]`` is a start marker it takes the record length from the
header and jumps over it, otherwise it steps one byte. At the first record of every message
type the dialect knows it calls ``recv_msg`` there, which leaves parser state behind for the
real loop. This module finds those offsets quickly: through runs of back-to-back clean records
(found by the fast split) it jumps a whole run at once, and only walks the rest step by step.
"""

from __future__ import annotations

import numpy as np

from tools.logs.wire import V1, V2, ByteSource


def _record_layout(arr: np.ndarray, fast_off: np.ndarray) -> tuple[np.ndarray, np.ndarray,
                                                                   np.ndarray]:
    """Record start, record length and message id of each fast-path frame."""
    if fast_off.shape[0] == 0:
        z = np.zeros(0, np.int64)
        return z, z, z
    size = arr.shape[0]
    safe = int(fast_off[-1]) + 10 <= size       # offsets increase; the last is the largest
    at = (lambda k: arr[fast_off + k]) if safe else (
        lambda k: arr[np.minimum(fast_off + k, size - 1)])
    v2 = at(0) == V2
    length = at(1).astype(np.int64)
    length += np.where(v2, 20 + 13 * (at(2) & 1), 16)
    msgid = at(5).astype(np.int64)
    if v2.any():
        hi = at(7).astype(np.int64) | at(8).astype(np.int64) << 8 | at(9).astype(np.int64) << 16
        np.copyto(msgid, hi, where=v2)
    return fast_off - 8, length, msgid


def _first_known(offsets: np.ndarray, types: np.ndarray, known_ids: np.ndarray) -> np.ndarray:
    """Offsets of the first record of every known type (``offsets`` in walk order)."""
    pos = np.minimum(np.searchsorted(known_ids, types), known_ids.shape[0] - 1)
    keep = known_ids[pos] == types
    slot, where = pos[keep][::-1], offsets[keep][::-1]
    first = np.full(known_ids.shape[0], -1, dtype=np.int64)
    first[slot] = where            # reversed: the earliest record is written last and wins
    return np.sort(first[first >= 0])


def mmap_index_calls(data: ByteSource, size: int, fast_off: np.ndarray,
                     known_ids: np.ndarray) -> np.ndarray:
    """Offsets where ``mavmmaplog.init_arrays`` calls ``recv_msg``, in call order.

    Parameters
    ----------
    data : bytes-like
        The file.
    size : int
        File size.
    fast_off : numpy.ndarray of int64
        Frame offsets found by the fast split (any set of well-formed records helps; the
        result does not depend on it).
    known_ids : numpy.ndarray of int64
        Sorted message ids the dialect defines.

    Returns
    -------
    numpy.ndarray of int64
    """
    arr = np.frombuffer(data, dtype=np.uint8, count=size)
    start, length, msgid = _record_layout(arr, fast_off)
    n = start.shape[0]
    end = start + length
    if n:
        breaks = np.flatnonzero(end[:-1] != start[1:])      # run j ends at a break
        run_last = np.repeat(np.append(breaks, n - 1),
                             np.diff(np.concatenate(([-1], breaks, [n - 1]))))
    else:
        run_last = np.zeros(0, np.int64)
    cands: np.ndarray | None = None
    segments: list[tuple[int, int]] = []
    single_ofs: list[int] = []
    single_type: list[int] = []
    ofs = 0
    while ofs + 14 < size:
        k = int(np.searchsorted(start, ofs))
        if k < n and start[k] == ofs:                       # jump over a run of records
            last = int(run_last[k])
            segments.append((k, last))
            ofs = int(end[last])
            continue
        marker = data[ofs + 8]
        if marker == V1:
            single_ofs.append(ofs)
            single_type.append(data[ofs + 13])
            ofs += data[ofs + 9] + 16
        elif marker == V2:
            if ofs + 18 > size:
                break
            single_ofs.append(ofs)
            single_type.append(data[ofs + 15] | data[ofs + 16] << 8 | data[ofs + 17] << 16)
            ofs += data[ofs + 9] + 20 + (13 if data[ofs + 10] & 1 else 0)
        else:                                               # step to the next start marker
            if cands is None:
                body = arr[8: max(8, size - 6)]
                cands = np.flatnonzero((body == V1) | (body == V2)).astype(np.int64)
            j = int(np.searchsorted(cands, ofs + 1))
            if j >= cands.shape[0]:
                break
            ofs = int(cands[j])
    parts_ofs = [np.asarray(single_ofs, dtype=np.int64)]
    parts_type = [np.asarray(single_type, dtype=np.int64)]
    for k0, k1 in segments:
        parts_ofs.append(start[k0: k1 + 1])
        parts_type.append(msgid[k0: k1 + 1])
    offsets = np.concatenate(parts_ofs)
    types = np.concatenate(parts_type)
    if single_ofs and segments:
        order = np.argsort(offsets, kind="stable")          # the walk only moves forward
        offsets, types = offsets[order], types[order]
    return _first_known(offsets, types, known_ids)
