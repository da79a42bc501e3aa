"""pymavlink's own tlog reading loop, the reference our reader is checked and timed against."""

from __future__ import annotations

import os
from collections import Counter
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any


@contextmanager
def _mavutil_v20() -> Iterator[Any]:
    """mavutil with the MAVLink 2 ardupilotmega dialect; restores the global state after.

    mavutil switches its global dialect (and sets ``MAVLINK20`` in the environment) the first
    time it sees a MAVLink 2 frame, so results would depend on what was read before.
    """
    from pymavlink import mavutil

    saved_env = os.environ.get("MAVLINK20")
    saved_mod, saved_dialect = mavutil.mavlink, mavutil.current_dialect
    os.environ["MAVLINK20"] = "1"
    mavutil.set_dialect("ardupilotmega")
    try:
        yield mavutil
    finally:
        mavutil.mavlink, mavutil.current_dialect = saved_mod, saved_dialect
        if saved_env is None:
            os.environ.pop("MAVLINK20", None)
        else:
            os.environ["MAVLINK20"] = saved_env


def pymavlink_messages(path: str | Path) -> list[Any]:
    """Every message of ``recv_match()`` until it returns None (BAD_DATA included)."""
    with _mavutil_v20() as mavutil:
        conn = mavutil.mavlink_connection(str(path))
        out = []
        try:
            while (msg := conn.recv_match()) is not None:
                out.append(msg)
        finally:
            conn.close()
        return out


def pymavlink_counts(path: str | Path) -> Counter[str]:
    """Message type -> count of pymavlink's ``recv_match`` loop (with ``BAD_DATA``)."""
    with _mavutil_v20() as mavutil:
        conn = mavutil.mavlink_connection(str(path))
        counts: Counter[str] = Counter()
        try:
            while (msg := conn.recv_match()) is not None:
                counts[msg.get_type()] += 1
        finally:
            conn.close()
        return counts


def _same(a: Any, b: Any) -> bool:
    if isinstance(a, float) and isinstance(b, float):
        return a == b or (a != a and b != b)   # NaN equals NaN here
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    return type(a) is type(b) and a == b


def compare_with_pymavlink(path: str | Path, log: Any, limit: int = 20) -> list[str]:
    """Differences between our :class:`~tools.logs.reader.Tlog` and pymavlink's loop.

    Checks, message by message in order: BAD_DATA / UNKNOWN / decoded classification, type,
    timestamp, sysid, compid, seq, and every field value with its Python type. Returns up to
    ``limit`` human-readable differences (empty when exact).
    """
    from tools.logs.reader import Status

    where: dict[int, tuple[Any, int]] = {}
    for table in log.tables.values():
        for row, i in enumerate(table.index.tolist()):
            where[i] = (table, row)
    msgs = pymavlink_messages(path)
    diffs: list[str] = []
    if len(msgs) != len(log.events):
        diffs.append(f"message count: pymavlink {len(msgs)}, ours {len(log.events)}")
    for k, msg in enumerate(msgs[: len(log.events)]):
        if len(diffs) >= limit:
            break
        status = int(log.events.status[k])
        mtype = msg.get_type()
        if mtype == "BAD_DATA":
            if status < Status.BAD_CRC:
                diffs.append(f"#{k}: pymavlink BAD_DATA, ours {Status(status).name}")
            continue
        if mtype.startswith("UNKNOWN_"):
            if status != Status.UNKNOWN or mtype != f"UNKNOWN_{int(log.events.msgid[k])}":
                diffs.append(f"#{k}: pymavlink {mtype}, ours {Status(status).name}")
            continue
        if k not in where:
            diffs.append(f"#{k}: pymavlink {mtype}, ours {Status(status).name}")
            continue
        table, row = where[k]
        if table.name != mtype:
            diffs.append(f"#{k}: pymavlink {mtype}, ours {table.name}")
            continue
        if table.t_us[row] * 1.0e-6 != msg._timestamp:
            diffs.append(f"#{k} {mtype}: time {msg._timestamp} vs {table.t_us[row] * 1e-6}")
        header = (msg.get_srcSystem(), msg.get_srcComponent(), msg.get_seq())
        ours = (int(table.sysid[row]), int(table.compid[row]), int(table.seq[row]))
        if header != ours:
            diffs.append(f"#{k} {mtype}: header {header} vs {ours}")
        values = table.row(row)
        for name in msg.get_fieldnames():
            if not _same(getattr(msg, name), values[name]):
                diffs.append(f"#{k} {mtype}.{name}: {getattr(msg, name)!r} vs {values[name]!r}")
    return diffs
