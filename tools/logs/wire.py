"""What the tlog framer (``framing``) and its mmap emulation (``mmapindex``) share: the
MAVLink start-of-frame markers and the kinds of byte buffer a log is read from."""

from __future__ import annotations

import mmap

V1, V2 = 0xFE, 0xFD                  # MAVLink 1 and MAVLink 2 start-of-frame markers

ByteSource = bytes | bytearray | memoryview | mmap.mmap
