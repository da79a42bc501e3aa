"""Message definitions taken from pymavlink's generated MAVLink 2 dialect modules.

For every message id we keep what a columnar decoder needs: the CRC_EXTRA byte, the payload
layout as a little-endian numpy structured dtype in wire order, and the fields in pymavlink's
``fieldnames`` order with their kind (scalar, array, char string).
"""

from __future__ import annotations

import importlib
import re
from dataclasses import dataclass
from enum import Enum
from functools import cache
from types import MappingProxyType
from typing import Any

import numpy as np

from tools.logs.errors import TlogError

DEFAULT_DIALECT = "ardupilotmega"   # pymavlink's default for mavutil

_STRUCT_TO_NUMPY: dict[str, str] = {
    "B": "u1", "b": "i1", "H": "<u2", "h": "<i2", "I": "<u4", "i": "<i4",
    "Q": "<u8", "q": "<i8", "f": "<f4", "d": "<f8",
}


class FieldKind(Enum):
    """How pymavlink presents a field's value."""

    SCALAR = "scalar"   # int or float
    ARRAY = "array"     # list of int or float
    CHARS = "chars"     # str (char[N], cut at the first NUL, ASCII with replacement)


@dataclass(frozen=True)
class FieldSpec:
    """One field of a message.

    Attributes
    ----------
    name : str
        pymavlink's attribute name.
    kind : FieldKind
        Scalar, array or char string.
    length : int
        Array length, or string length in bytes for CHARS; 1 for scalars.
    mavtype : str
        MAVLink type name (``float``, ``uint16_t``, ``char``, ...).
    units : str
        Units from the XML definition, ``""`` when none.
    enum : str
        Name of the MAVLink enum the value belongs to, ``""`` when none.
    """

    name: str
    kind: FieldKind
    length: int
    mavtype: str
    units: str
    enum: str


@dataclass(frozen=True)
class MessageSpec:
    """Layout of one MAVLink message.

    Attributes
    ----------
    msgid : int
        Message id (0 .. 2**24 - 1).
    name : str
        Message name, e.g. ``"ATTITUDE"``.
    crc_extra : int
        CRC_EXTRA seed byte appended to the checksum.
    wire_dtype : numpy.dtype
        Packed little-endian structured dtype of the full (untruncated) payload in wire order.
    fields : tuple of FieldSpec
        Fields in pymavlink's ``fieldnames`` order.
    """

    msgid: int
    name: str
    crc_extra: int
    wire_dtype: np.dtype
    fields: tuple[FieldSpec, ...]

    @property
    def size(self) -> int:
        """Full payload length in bytes (what truncated MAVLink 2 payloads are padded to)."""
        return int(self.wire_dtype.itemsize)


@dataclass(frozen=True)
class Dialect:
    """All messages of one dialect, by id and by name."""

    name: str
    by_id: MappingProxyType[int, MessageSpec]
    by_name: MappingProxyType[str, MessageSpec]
    module: Any

    def enum_name(self, enum: str, value: int) -> str:
        """Name of ``value`` in MAVLink enum ``enum`` (``"<enum>_<value>"`` when unknown)."""
        entries = self.module.enums.get(enum, {})
        entry = entries.get(int(value))
        return str(entry.name) if entry is not None else f"{enum}_{int(value)}"


def _message_spec(cls: Any) -> MessageSpec:
    tokens = re.findall(r"(\d*)([a-zA-Z])", cls.unpacker.format[1:])
    if len(tokens) != len(cls.ordered_fieldnames):
        raise TlogError(f"cannot map struct format of {cls.msgname}: {cls.unpacker.format}")
    types = dict(zip(cls.fieldnames, cls.fieldtypes, strict=True))
    wire: list[tuple[str, Any]] = []
    kinds: dict[str, tuple[FieldKind, int]] = {}
    for (count, code), name in zip(tokens, cls.ordered_fieldnames, strict=True):
        n = int(count) if count else 1
        if code == "s":
            wire.append((name, f"S{n}"))
            kinds[name] = (FieldKind.CHARS, n)
        elif n > 1:
            wire.append((name, _STRUCT_TO_NUMPY[code], (n,)))
            kinds[name] = (FieldKind.ARRAY, n)
        else:
            wire.append((name, _STRUCT_TO_NUMPY[code]))
            kinds[name] = (FieldKind.SCALAR, 1)
    dtype = np.dtype(wire)
    if dtype.itemsize != cls.unpacker.size:
        raise TlogError(f"payload size mismatch for {cls.msgname}")
    fields = tuple(
        FieldSpec(name=name, kind=kinds[name][0], length=kinds[name][1], mavtype=types[name],
                  units=cls.fieldunits_by_name.get(name, ""),
                  enum=cls.fieldenums_by_name.get(name, ""))
        for name in cls.fieldnames
    )
    return MessageSpec(msgid=int(cls.id), name=str(cls.msgname), crc_extra=int(cls.crc_extra),
                       wire_dtype=dtype, fields=fields)


@cache
def load_dialect(name: str = DEFAULT_DIALECT) -> Dialect:
    """Load a pymavlink MAVLink 2 dialect (``ardupilotmega``, ``common``, ``all``, ...).

    Parameters
    ----------
    name : str
        Module name under ``pymavlink.dialects.v20``.

    Returns
    -------
    Dialect
        Message layouts by id and by name.
    """
    if not re.fullmatch(r"[A-Za-z0-9_]+", name):
        raise TlogError(f"bad dialect name {name!r}")
    try:
        module = importlib.import_module(f"pymavlink.dialects.v20.{name}")
    except ModuleNotFoundError as exc:
        raise TlogError(f"unknown MAVLink dialect {name!r}") from exc
    specs = [_message_spec(cls) for cls in module.mavlink_map.values()]
    return Dialect(
        name=name,
        by_id=MappingProxyType({s.msgid: s for s in specs}),
        by_name=MappingProxyType({s.name: s for s in specs}),
        module=module,
    )
