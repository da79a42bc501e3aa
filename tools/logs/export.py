"""``flightcore log export``: one Parquet table per message type, or a dense CSV.

Parquet keeps every message with its header (``t_us``, ``time``, ``sysid``, ``compid``,
``seq``); arrays become fixed-size lists and char fields strings. The CSV has one time base
(the union of the chosen types' timestamps, or a fixed rate) and one column per field
(``TYPE.field``, arrays as ``TYPE.field[i]``), each sampled at the last value received at or
before the row time, so no cell is empty.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import Enum
from pathlib import Path
from typing import Any

import numpy as np

from tools.logs.dialect import FieldKind
from tools.logs.errors import TlogError
from tools.logs.reader import Tlog
from tools.logs.table import MessageTable


class ExportFormat(Enum):
    """Output format."""

    PARQUET = "parquet"
    CSV = "csv"


@dataclass(frozen=True)
class ExportResult:
    """Files written and rows per file."""

    files: tuple[Path, ...]
    rows: tuple[int, ...]
    notes: tuple[str, ...]


def _pyarrow() -> Any:
    try:
        import pyarrow as pa
        import pyarrow.parquet  # registers pa.parquet
    except ImportError as exc:
        raise TlogError("Parquet export needs pyarrow: pip install 'flightcore[parquet]'") from exc
    return pa


def _arrow_table(table: MessageTable) -> Any:
    pa = _pyarrow()
    cols: dict[str, Any] = {
        "t_us": pa.array(table.t_us, pa.uint64()),
        "time": pa.array(table.t_us.astype(np.int64), pa.timestamp("us", tz="UTC")),
        "sysid": pa.array(table.sysid), "compid": pa.array(table.compid),
        "seq": pa.array(table.seq),
    }
    for field in table.spec.fields:
        col = table[field.name]
        if field.kind is FieldKind.ARRAY:
            cols[field.name] = pa.FixedSizeListArray.from_arrays(pa.array(col.reshape(-1)),
                                                                 field.length)
        elif field.kind is FieldKind.CHARS:
            cols[field.name] = pa.array(col.tolist(), pa.string())
        else:
            cols[field.name] = pa.array(col)
    meta = {f"unit.{f.name}".encode(): f.units.encode() for f in table.spec.fields if f.units}
    meta[b"mavlink.msgid"] = str(table.spec.msgid).encode()
    return pa.table(cols).replace_schema_metadata(meta)


def _select(log: Tlog, types: list[str] | None) -> list[MessageTable]:
    if types is None:
        return list(log.tables.values())
    missing = [t for t in types if t not in log.tables]
    if missing:
        raise TlogError(f"{log.path.name}: no {', '.join(missing)} messages in the log "
                        f"(have: {', '.join(sorted(log.tables))})")
    return [log.tables[t] for t in types]


def export_parquet(log: Tlog, out_dir: Path, types: list[str] | None = None) -> ExportResult:
    """Write ``OUT_DIR/<TYPE>.parquet`` for every (chosen) message type."""
    pq = _pyarrow().parquet
    out_dir.mkdir(parents=True, exist_ok=True)
    files, rows = [], []
    for table in _select(log, types):
        path = out_dir / f"{table.name}.parquet"
        pq.write_table(_arrow_table(table), path, compression="zstd")
        files.append(path)
        rows.append(len(table))
    return ExportResult(tuple(files), tuple(rows), ())


def _dominant_source(log: Tlog, table: MessageTable) -> tuple[MessageTable, str | None]:
    """The source of ``table`` that sends the most messages in the whole log (the vehicle)."""
    keys = table.sysid.astype(np.int64) * 256 + table.compid
    uniq, counts = np.unique(keys, return_counts=True)
    if uniq.shape[0] <= 1:
        return table, None
    ev = log.events
    overall = [int(np.count_nonzero((ev.sysid == k // 256) & (ev.compid == k % 256)))
               for k in uniq.tolist()]
    best = int(np.argmax(overall))
    key = int(uniq[best])
    note = (f"{table.name}: {uniq.shape[0]} sources, CSV uses {key // 256}/{key % 256} "
            f"({counts[best]} of {counts.sum()} messages)")
    return table.source(key // 256, key % 256), note


def dense_frame(log: Tlog, types: list[str], rate_hz: float | None = None) -> tuple[
        np.ndarray, dict[str, np.ndarray], tuple[str, ...]]:
    """Sample the chosen types on one time base (last value at or before each row).

    Returns
    -------
    t_us : numpy.ndarray of int64
        Row times, µs since the epoch (from the time every type has a value).
    columns : dict
        ``TYPE.field`` -> values per row.
    notes : tuple of str
        Which source was used for types sent by several systems.
    """
    tables, notes = [], []
    for table in _select(log, types):
        chosen, note = _dominant_source(log, table)
        tables.append(chosen)
        if note:
            notes.append(note)
    start = max(int(t.t_us[0]) for t in tables)
    end = max(int(t.t_us[-1]) for t in tables)
    if rate_hz is not None:
        if rate_hz <= 0:
            raise TlogError(f"--rate must be positive, got {rate_hz}")
        base = np.arange(start, end + 1, 1e6 / rate_hz).astype(np.int64)
    else:
        base = np.unique(np.concatenate([t.t_us.astype(np.int64) for t in tables]))
        base = base[base >= start]
    columns: dict[str, np.ndarray] = {}
    for table in tables:
        idx = np.searchsorted(table.t_us.astype(np.int64), base, side="right") - 1
        for field in table.spec.fields:
            col = table[field.name][idx]
            if field.kind is FieldKind.ARRAY:
                for k in range(field.length):
                    columns[f"{table.name}.{field.name}[{k}]"] = col[:, k]
            else:
                columns[f"{table.name}.{field.name}"] = col
    return base, columns, tuple(notes)


def export_csv(log: Tlog, out_dir: Path, types: list[str] | None,
               rate_hz: float | None = None) -> ExportResult:
    """Write ``OUT_DIR/<stem>.csv``: the chosen types densely on one time base."""
    if not types:
        raise TlogError("CSV export needs --types (e.g. --types ATTITUDE LOCAL_POSITION_NED)")
    base, columns, notes = dense_frame(log, types, rate_hz)
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / f"{log.path.stem}.csv"
    t0 = base[0] if base.shape[0] else 0
    header = {"time_s": base * 1e-6, "t_rel_s": (base - t0) * 1e-6}
    try:
        pa = _pyarrow()
        import pyarrow.csv as pacsv

        cols = {k: pa.array(v) for k, v in {**header, **columns}.items()}
        pacsv.write_csv(pa.table(cols), path)
    except TlogError:   # no pyarrow: the csv module
        import csv

        names = [*header, *columns]
        data = [np.asarray(v).tolist() for v in (*header.values(), *columns.values())]
        with path.open("w", newline="") as f:
            writer = csv.writer(f)
            writer.writerow(names)
            writer.writerows(zip(*data, strict=True))
    return ExportResult((path,), (int(base.shape[0]),), notes)


def export(log: Tlog, fmt: ExportFormat, out_dir: Path, types: list[str] | None = None,
           rate_hz: float | None = None) -> ExportResult:
    """Export in ``fmt`` (see :func:`export_parquet`, :func:`export_csv`)."""
    if fmt is ExportFormat.PARQUET:
        return export_parquet(log, out_dir, types)
    return export_csv(log, out_dir, types, rate_hz)
