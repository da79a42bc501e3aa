"""Parameter protocol: PARAM_REQUEST_LIST / PARAM_REQUEST_READ / PARAM_SET -> PARAM_VALUE.

A PARAM_SET is answered with the stored value: the new one when accepted, the old one when
refused (out of range, not finite, read-only, or a controller change whose redesign fails).
Controller changes redesign the cascade through ``Parameters.designer`` (off the control thread
in the real-time runner) and are answered when the design is done.
"""

from __future__ import annotations

import struct
import zlib
from collections import Counter
from collections.abc import Callable
from typing import Any

from pymavlink.dialects.v20 import common as mav

from bridge.control import Control
from bridge.params import Apply, ParamStore, ParamType, config_with, decode_value, encode_value
from bridge.topics import Outbox
from flightcore.cascade import Cascade
from flightcore.config import ControllerConfig
from flightcore.errors import ConfigError

READ_ONLY = frozenset({"MAV_SYS_ID"})
HASH_PARAM = "_HASH_CHECK"
Designer = Callable[[Cascade, ControllerConfig, Callable[[Exception | None], None]], None]


class Parameters:
    """The parameter owner: the store, the controller configuration it is the source of, and
    the redesigns in flight (PX4's parameter server with the controller's update hook).

    ``designer(cascade, config, done)`` redesigns gains for a change and calls
    ``done(error_or_None)``; ``deferred`` jobs run when the first design is done.
    """

    def __init__(self, store: ParamStore, config: ControllerConfig, outbox: Outbox,
                 stats: Counter[str], control: Control, designer: Designer,
                 ids: tuple[int, int]) -> None:
        self.params = store
        self.config = config
        self.outbox = outbox
        self.stats = stats
        self.control = control
        self.designer = designer
        self.sysid, self.compid = ids
        self.pending_params: set[int] = set()
        self.deferred: list[Callable[[], None]] = []

    @property
    def cascade(self) -> Cascade | None:
        return self.control.cascade

    def send(self, msg: Any, link: int | None) -> None:
        self.outbox.send(msg, link)

    def statustext(self, severity: int, text: str) -> None:
        self.outbox.statustext(severity, text)

    def attached(self) -> None:
        """The first design is done: run what waited for it."""
        pending, self.deferred = self.deferred, []
        for job in pending:
            job()


def _name(raw: Any) -> str:
    if isinstance(raw, bytes):
        raw = raw.decode("ascii", "replace")
    return str(raw).split("\x00", 1)[0]


def value_msg(v: Parameters, i: int) -> Any:
    store = v.params
    d = store.defs[i]
    return mav.MAVLink_param_value_message(d.name.encode(), encode_value(d.ptype,
                                                                         store.values[i]),
                                           int(d.ptype), len(store), i)


def _for_us(v: Parameters, msg: Any) -> bool:
    """Our system id and our component or all (MavlinkParametersManager::handle_message)."""
    return msg.target_system == v.sysid and msg.target_component in (0, v.compid)


def on_request_list(v: Parameters, msg: Any, link: int) -> None:
    if not _for_us(v, msg):
        return
    for i in range(len(v.params)):
        v.send(value_msg(v, i), link)


def hash_check(store: ParamStore) -> int:
    """CRC-32 of every parameter's name and value (PX4 param_hash_check, for GCS caches)."""
    crc = 0
    for d, value in zip(store.defs, store.values, strict=True):
        crc = zlib.crc32(d.name.encode(), crc)
        crc = zlib.crc32(struct.pack("<f", encode_value(d.ptype, value)), crc)
    return crc


def hash_msg(v: Parameters) -> Any:
    """PARAM_VALUE "_HASH_CHECK" (UINT32, index -1 = 65535 on the wire) as PX4 answers it."""
    wire = struct.unpack("<f", struct.pack("<I", hash_check(v.params)))[0]
    return mav.MAVLink_param_value_message(HASH_PARAM.encode(), wire, mav.MAV_PARAM_TYPE_UINT32,
                                           len(v.params), 0xFFFF)


def on_request_read(v: Parameters, msg: Any, link: int) -> None:
    """MavlinkParametersManager PARAM_REQUEST_READ: by name (index < 0; "_HASH_CHECK" gives
    the hash) or by index; an unknown name gets no answer, an unknown index a STATUSTEXT."""
    if not _for_us(v, msg):
        return
    name, index = _name(msg.param_id), int(msg.param_index)
    if index < 0 and name == HASH_PARAM:
        v.send(hash_msg(v), link)
        return
    i = v.params.lookup(name, index)
    if i is None:
        v.stats["param_unknown"] += 1
        if index >= 0:
            v.statustext(mav.MAV_SEVERITY_INFO, f"[pm] unknown param ID: {index}")
        return
    v.send(value_msg(v, i), link)


def on_set(v: Parameters, msg: Any, link: int) -> None:
    """MavlinkParametersManager PARAM_SET: an unknown name or a type that is not the
    parameter's is announced ("[pm] ...") and not answered; "_HASH_CHECK" is ignored."""
    if not _for_us(v, msg):
        return
    name = _name(msg.param_id)
    if name == HASH_PARAM:
        return
    i = v.params.index.get(name)
    if i is None:
        v.stats["param_unknown"] += 1
        v.statustext(mav.MAV_SEVERITY_INFO, f"[pm] unknown param: {name}")
        return
    d = v.params.defs[i]
    if int(msg.param_type) != int(d.ptype):
        v.stats["bad_input"] += 1
        v.stats["param_type_mismatch"] += 1
        v.statustext(mav.MAV_SEVERITY_INFO, f"[pm] param types mismatch param: {name}")
        return
    value = decode_value(d.ptype, float(msg.param_value))
    if value is None or not d.minimum <= value <= d.maximum or name in READ_ONLY:
        v.stats["bad_input"] += 1
        v.stats["param_refused"] += 1
        v.statustext(4, f"Param {name}: value refused")
        v.send(value_msg(v, i), None)
        return
    if d.ptype is ParamType.INT32:
        value = float(int(value))
    if d.apply is Apply.STORE:
        v.params.set(i, value)
        v.send(value_msg(v, i), None)
        return
    _set_controller(v, i, value)


def _set_controller(v: Parameters, i: int, value: float) -> None:
    d = v.params.defs[i]
    cascade = v.cascade
    try:
        new_cfg = config_with(v.config, d, value)
    except (ConfigError, ValueError, TypeError) as exc:
        _refuse(v, i, str(exc))
        return
    if cascade is None:                          # answered once the first design is done
        v.deferred.append(lambda: _set_controller(v, i, value))
        return
    if i in v.pending_params:
        return                                   # a repeat while the design runs
    v.pending_params.add(i)

    def done(err: Exception | None) -> None:
        v.pending_params.discard(i)
        if err is not None:
            _refuse(v, i, str(err))
            return
        v.config = new_cfg
        v.params.set(i, value)
        v.statustext(6, f"Param {d.name}: gains redesigned")
        v.send(value_msg(v, i), None)

    v.designer(cascade, new_cfg, done)


def _refuse(v: Parameters, i: int, why: str) -> None:
    v.stats["param_refused"] += 1
    v.statustext(4, f"{v.params.defs[i].name} refused: {why}"[:50])
    v.send(value_msg(v, i), None)
