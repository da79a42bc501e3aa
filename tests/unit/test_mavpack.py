"""``bridge.mavpack.pack_unsigned`` frames exactly as pymavlink does: every message of the
common dialect, random, zero and zero-tailed field values, every sequence number edge."""

from __future__ import annotations

import copy
import random
from typing import Any

import pytest
from pymavlink.dialects.v20 import common as mav

from bridge.mavpack import pack_unsigned

INT_RANGES = {"uint8_t": (0, 255), "int8_t": (-128, 127), "uint16_t": (0, 65535),
              "int16_t": (-32768, 32767), "uint32_t": (0, 2**32 - 1),
              "int32_t": (-2**31, 2**31 - 1), "uint64_t": (0, 2**64 - 1),
              "int64_t": (-2**63, 2**63 - 1)}


def _value(ftype: str, length: int, rng: random.Random, mode: str) -> Any:
    if ftype == "char":
        n = 0 if mode == "zero" else rng.randrange(length + 1)
        return "".join(rng.choice("abcXYZ019 _") for _ in range(n)).encode()

    def one() -> Any:
        if mode == "zero":
            return 0
        if ftype in ("float", "double"):
            return rng.choice([0.0, -1.5, 3.25e-3, rng.uniform(-1e4, 1e4)])
        lo, hi = INT_RANGES[ftype]
        return rng.choice([0, lo, hi, rng.randint(lo, hi)])
    return [one() for _ in range(length)] if length > 1 else one()


def _message(cls: Any, rng: random.Random, mode: str) -> Any:
    lengths = dict(zip(cls.ordered_fieldnames, cls.lengths, strict=True))
    char_lengths = dict(zip(cls.ordered_fieldnames, cls.array_lengths, strict=True))
    args = []
    for i, (name, ftype) in enumerate(zip(cls.fieldnames, cls.fieldtypes, strict=True)):
        tail = mode == "zero_tail" and i >= len(cls.fieldnames) // 2
        length = char_lengths[name] if ftype == "char" else lengths[name]
        args.append(_value(ftype, length, rng, "zero" if tail else mode))
    return cls(*args)


def _pymavlink(msg: Any, link: Any) -> bytes:
    return bytes(msg.pack(link))


@pytest.mark.parametrize("mode", ["random", "zero", "zero_tail"])
def test_every_common_message_frames_as_pymavlink_does(mode: str) -> None:
    rng = random.Random(11)
    for _msgid, cls in sorted(mav.mavlink_map.items()):
        for seq, sysid, compid in ((0, 1, 1), (255, 42, 190), (rng.randrange(256), 255, 0)):
            msg = _message(cls, rng, mode)
            twin = copy.copy(msg)
            ours = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
            theirs = mav.MAVLink(None, srcSystem=sysid, srcComponent=compid)
            ours.seq = theirs.seq = seq
            wire = pack_unsigned(msg, ours)
            assert wire == _pymavlink(twin, theirs), (cls.msgname, mode, seq)
            assert bytes(msg.get_msgbuf()) == wire
            assert msg.get_payload() == twin.get_payload()
            assert msg.get_crc() == twin.get_crc()
            h, t = msg.get_header(), twin.get_header()
            assert (h.msgId, h.mlen, h.seq, h.srcSystem, h.srcComponent, h.incompat_flags) \
                == (t.msgId, t.mlen, t.seq, t.srcSystem, t.srcComponent, t.incompat_flags)
            assert "_pack" not in vars(msg)          # the message is left as pymavlink's
            assert ours.seq == theirs.seq           # the caller advances the sequence


def test_the_frame_parses_back_to_the_same_fields() -> None:
    msg = mav.MAVLink_attitude_message(123456, 0.1, -0.2, 3.0, 0.0, 0.0, 0.0)
    wire = pack_unsigned(msg, mav.MAVLink(None, srcSystem=7, srcComponent=1))
    back = mav.MAVLink(None).parse_char(wire)
    assert back is not None and back.get_type() == "ATTITUDE"
    assert back.time_boot_ms == 123456 and back.get_srcSystem() == 7
    assert back.roll == pytest.approx(0.1) and back.yaw == pytest.approx(3.0)
