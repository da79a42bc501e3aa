"""Message rates and arrival jitter per message type (on the log's receive clock)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from tools.logs.reader import Tlog
from tools.logs.table import MessageTable


@dataclass(frozen=True)
class RateStats:
    """Arrival statistics of one message type from one source.

    Attributes
    ----------
    name : str
        Message type.
    sysid, compid : int
        Source.
    count : int
    rate_hz : float
        Mean rate over the type's time span.
    median_dt_ms, jitter_ms, p99_dt_ms : float
        Median, standard deviation and 99th percentile of the arrival interval, milliseconds.
    max_gap_s : float
        Longest interval without the message, seconds.
    """

    name: str
    sysid: int
    compid: int
    count: int
    rate_hz: float
    median_dt_ms: float
    jitter_ms: float
    p99_dt_ms: float
    max_gap_s: float


def _stats(table: MessageTable, sysid: int, compid: int) -> RateStats:
    t = table.t_us.astype(np.int64)
    dt = np.diff(t) * 1e-3
    nan = float("nan")
    span = (t[-1] - t[0]) * 1e-6 if t.shape[0] > 1 else 0.0
    return RateStats(
        name=table.name, sysid=sysid, compid=compid, count=int(t.shape[0]),
        rate_hz=(t.shape[0] - 1) / span if span > 0 else nan,
        median_dt_ms=float(np.median(dt)) if dt.shape[0] else nan,
        jitter_ms=float(np.std(dt)) if dt.shape[0] else nan,
        p99_dt_ms=float(np.percentile(dt, 99)) if dt.shape[0] else nan,
        max_gap_s=float(dt.max() * 1e-3) if dt.shape[0] else nan,
    )


def rate_stats(log: Tlog) -> tuple[RateStats, ...]:
    """Per type and source, sorted by count (largest first)."""
    out = []
    for table in log.tables.values():
        keys = np.unique(table.sysid.astype(np.int64) * 256 + table.compid)
        for key in keys.tolist():
            sub = table.source(key // 256, key % 256) if keys.shape[0] > 1 else table
            out.append(_stats(sub, key // 256, key % 256))
    return tuple(sorted(out, key=lambda r: (-r.count, r.name)))


def rate_over_time(table: MessageTable, t0_us: int, bin_s: float = 1.0) -> tuple[np.ndarray,
                                                                                  np.ndarray]:
    """Messages per second in consecutive bins: (bin centre s from ``t0_us``, rate Hz)."""
    t = (table.t_us.astype(np.int64) - t0_us) * 1e-6
    if t.shape[0] == 0:
        return np.zeros(0), np.zeros(0)
    edges = np.arange(np.floor(t.min()), t.max() + bin_s, bin_s)
    if edges.shape[0] < 2:
        edges = np.array([t.min(), t.min() + bin_s])
    counts, _ = np.histogram(t, edges)
    return 0.5 * (edges[:-1] + edges[1:]), counts / bin_s
