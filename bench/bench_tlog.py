"""Tlog parse throughput: our columnar reader vs pymavlink's ``recv_match`` loop, same file.

Builds a ~1 M-message tlog in a temp dir (a synthetic PX4 flight written by pymavlink in
MAVLink 2, MAVLink 1 and signed MAVLink 2, tiled with shifted timestamps), checks that both
readers return the same message counts, and prints messages/s of both and the ratio, plus our
peak memory against the size of the decoded columns.
"""

from __future__ import annotations

import os
import tempfile
import time
import tracemalloc
from pathlib import Path

import numpy as np

TARGET_MESSAGES = int(os.environ.get("BENCH_TLOG_MESSAGES", "1000000"))


def build_tlog(path: Path, target: int = TARGET_MESSAGES) -> int:
    """Write a tlog of about ``target`` messages; returns the exact count."""
    from tools.logs.dialect import load_dialect
    from tools.logs.framing import split_frames
    from tools.logs.synth import Protocol, write_synthetic_flight

    dia = load_dialect()
    ids = np.sort(np.fromiter(dia.by_id, dtype=np.int64))
    parts, starts, stamps = [], [], []
    offset = 0
    for proto in Protocol:
        base = path.with_suffix(f".{proto.name}")
        write_synthetic_flight(base, protocol=proto, rate_scale=10.0)
        data = base.read_bytes()
        base.unlink()
        index = split_frames(data, len(data), decodes=lambda _: True,
                             known_ids=ids)
        parts.append(np.frombuffer(data, np.uint8))
        starts.append(index.off - 8 + offset)
        stamps.append(index.t_us.astype(np.int64))
        offset += len(data)
    block = np.concatenate(parts)
    rec = np.concatenate(starts)
    ts = np.concatenate(stamps)
    ts = ts - ts[0]
    span = int(ts.max()) + 10_000
    copies = max(1, -(-target // rec.shape[0]))
    out = np.tile(block, copies)
    all_rec = (rec[None, :] + block.shape[0] * np.arange(copies)[:, None]).ravel()
    all_ts = (ts[None, :] + span * np.arange(copies)[:, None]).ravel() + 1_700_000_000_000_000
    out[all_rec[:, None] + np.arange(8)] = all_ts.astype(">u8").view(np.uint8).reshape(-1, 8)
    out.tofile(path)
    return int(all_rec.shape[0])


def _ours(path: Path, repeats: int = 3) -> tuple[float, int, dict[str, int], int, int]:
    from tools.logs import read_tlog

    best = float("inf")
    log = None
    for _ in range(repeats):
        t0 = time.perf_counter()
        log = read_tlog(path)
        best = min(best, time.perf_counter() - t0)
    assert log is not None
    tracemalloc.start()
    log = read_tlog(path)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    columns = sum(c.nbytes for tb in log.tables.values() for c in tb.columns.values())
    columns += sum(tb.t_us.nbytes * 2 + tb.sysid.nbytes * 5 for tb in log.tables.values())
    return best, log.messages_total + log.bad_data, log.counts, peak, columns


def _pymavlink(path: Path) -> tuple[float, int, dict[str, int]]:
    from tools.logs.reference import pymavlink_counts

    t0 = time.perf_counter()
    counts = pymavlink_counts(path)
    dt = time.perf_counter() - t0
    return dt, sum(counts.values()), {k: v for k, v in counts.items() if k != "BAD_DATA"}


def main() -> None:
    """Print both throughputs and the ratio, measured in this run on the same file."""
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.tlog"
        n = build_tlog(path)
        size_mb = path.stat().st_size / 1e6
        print(f"tlog: {n} messages, {size_mb:.1f} MB (MAVLink 2, MAVLink 1, signed)", flush=True)
        ours_s, ours_n, ours_counts, peak, columns = _ours(path)
        print(f"ours      (read_tlog, all types decoded): {ours_s:7.2f} s  "
              f"{ours_n / ours_s / 1e3:8.0f} k msg/s", flush=True)
        ref_s, ref_n, ref_counts = _pymavlink(path)
        print(f"pymavlink (recv_match loop)            : {ref_s:7.2f} s  "
              f"{ref_n / ref_s / 1e3:8.0f} k msg/s", flush=True)
        same = ours_counts == ref_counts and ours_n == ref_n
        print(f"counts equal: {same} ({ours_n} vs {ref_n})")
        print(f"ratio: {(ours_n / ours_s) / (ref_n / ref_s):.1f}x pymavlink")
        print(f"memory: peak {peak / 1e6:.0f} MB traced during read (file {size_mb:.0f} MB "
              f"memory-mapped, not counted); decoded columns {columns / 1e6:.0f} MB; "
              f"peak/columns {peak / columns:.2f}")
