"""MAVLink's X.25 checksum (CRC-16/MCRF4XX), scalar and vectorised over many frames."""

from __future__ import annotations

import numpy as np


def _table() -> np.ndarray:
    table = np.zeros(256, dtype=np.uint16)
    for byte in range(256):
        crc = byte
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
        table[byte] = crc
    return table


TABLE = _table()
_TABLE_LIST: list[int] = [int(v) for v in TABLE]


def x25(data: bytes | bytearray | memoryview, extra: int | None = None) -> int:
    """Checksum of ``data`` (then ``extra``, the CRC_EXTRA byte, if given), as MAVLink sends it.

    Parameters
    ----------
    data : bytes-like
        The bytes after the start marker up to the checksum.
    extra : int, optional
        CRC_EXTRA byte of the message.

    Returns
    -------
    int
        16-bit checksum.
    """
    crc = 0xFFFF
    table = _TABLE_LIST
    for b in data:
        crc = (crc >> 8) ^ table[(crc ^ b) & 0xFF]
    if extra is not None:
        crc = (crc >> 8) ^ table[(crc ^ extra) & 0xFF]
    return crc


def x25_rows(rows: np.ndarray, extra: np.ndarray) -> np.ndarray:
    """Checksum of every row of a byte matrix, each followed by its own CRC_EXTRA.

    Parameters
    ----------
    rows : numpy.ndarray of uint8, shape (n, L)
        One frame's checksummed bytes per row.
    extra : numpy.ndarray of uint8, shape (n,)
        CRC_EXTRA byte per row.

    Returns
    -------
    numpy.ndarray of uint16, shape (n,)
    """
    crc = np.full(rows.shape[0], 0xFFFF, dtype=np.uint16)
    cols = np.ascontiguousarray(rows.T)
    for col in cols:
        crc = (crc >> 8) ^ TABLE[(crc ^ col) & 0xFF]
    return (crc >> 8) ^ TABLE[(crc ^ extra) & 0xFF]
