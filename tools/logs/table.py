"""Columnar containers: one :class:`MessageTable` per message type."""

from __future__ import annotations

from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from tools.logs.dialect import FieldKind, MessageSpec


@dataclass(frozen=True)
class MessageTable:
    """All messages of one type, one numpy column per field.

    Attributes
    ----------
    spec : MessageSpec
        The message layout (name, id, fields).
    index : numpy.ndarray of int64
        Position of each message in the log's message order (pymavlink's order).
    t_us : numpy.ndarray of uint64
        Log timestamp, microseconds since the Unix epoch.
    sysid, compid, seq : numpy.ndarray of uint8
        Header fields.
    version : numpy.ndarray of uint8
        1 or 2 (MAVLink protocol of the frame).
    signed : numpy.ndarray of bool
        True when the frame carried a MAVLink 2 signature.
    columns : Mapping[str, numpy.ndarray]
        Field name -> column: 1-D for scalars, (n, k) for arrays, object array of ``str`` for
        char fields.
    """

    spec: MessageSpec
    index: np.ndarray
    t_us: np.ndarray
    sysid: np.ndarray
    compid: np.ndarray
    seq: np.ndarray
    version: np.ndarray
    signed: np.ndarray
    columns: Mapping[str, np.ndarray]

    @property
    def name(self) -> str:
        """Message name."""
        return self.spec.name

    @property
    def t(self) -> np.ndarray:
        """Log timestamp in seconds since the Unix epoch (float64)."""
        return self.t_us.astype(np.float64) * 1.0e-6

    @property
    def field_names(self) -> tuple[str, ...]:
        """Field names in pymavlink's order."""
        return tuple(f.name for f in self.spec.fields)

    def __len__(self) -> int:
        return int(self.t_us.shape[0])

    def __getitem__(self, field: str) -> np.ndarray:
        return self.columns[field]

    def __contains__(self, field: object) -> bool:
        return field in self.columns

    def take(self, mask_or_idx: np.ndarray) -> MessageTable:
        """A table with the selected rows (boolean mask or integer indices)."""
        return MessageTable(
            spec=self.spec, index=self.index[mask_or_idx], t_us=self.t_us[mask_or_idx],
            sysid=self.sysid[mask_or_idx], compid=self.compid[mask_or_idx],
            seq=self.seq[mask_or_idx], version=self.version[mask_or_idx],
            signed=self.signed[mask_or_idx],
            columns={k: v[mask_or_idx] for k, v in self.columns.items()},
        )

    def source(self, sysid: int, compid: int | None = None) -> MessageTable:
        """Only the messages from one system (and component)."""
        mask = self.sysid == sysid
        if compid is not None:
            mask &= self.compid == compid
        return self.take(mask)

    def value(self, field: str, i: int) -> Any:
        """Field ``field`` of row ``i`` as pymavlink gives it (int, float, list or str)."""
        col = self.columns[field]
        kind = next(f.kind for f in self.spec.fields if f.name == field)
        if kind is FieldKind.ARRAY:
            return col[i].tolist()
        if kind is FieldKind.CHARS:
            return col[i]
        return col[i].item()

    def row(self, i: int) -> dict[str, Any]:
        """Row ``i`` as ``{field: value}`` with pymavlink's value types."""
        return {f.name: self.value(f.name, i) for f in self.spec.fields}

    def rows(self) -> Iterator[dict[str, Any]]:
        """All rows as dictionaries (slow; for tests and small tables)."""
        for i in range(len(self)):
            yield self.row(i)
