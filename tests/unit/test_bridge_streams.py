"""Stream rate tables, message builders and the tlog writer."""

from __future__ import annotations

import struct
from pathlib import Path

import pytest

from bridge.lockstep import Lockstep
from bridge.streams import BUILDERS, LinkKind, StreamTable
from bridge.tlog import TlogWriter


def _count(table: StreamTable, seconds: float, start: float = 0.0, step: float = 0.001
           ) -> dict[int, int]:
    out: dict[int, int] = {}
    t = start
    while t < start + seconds:
        for mid in table.due(t):
            out[mid] = out.get(mid, 0) + 1
        t += step
    return out


def test_px4_rates_per_link() -> None:
    api = _count(StreamTable(LinkKind.API), 10.0)
    gcs = _count(StreamTable(LinkKind.GCS), 10.0)
    assert abs(api[30] - 1000) <= 2 and abs(gcs[30] - 150) <= 2      # ATTITUDE 100 / 15 Hz
    assert abs(api[32] - 300) <= 2 and abs(gcs[32] - 10) <= 1        # LOCAL_POSITION 30 / 1
    assert abs(api[0] - 10) <= 1 and abs(gcs[0] - 10) <= 1           # HEARTBEAT 1 Hz
    assert abs(api[242] - 5) <= 1                                    # HOME 0.5 Hz


def test_set_message_interval_semantics() -> None:
    t = StreamTable(LinkKind.GCS)
    t.set_interval(30, 10_000)                                        # 100 Hz
    t.set_interval(141, -1)                                           # off
    t.set_interval(0, 0)                                              # default
    n = _count(t, 2.0)
    assert abs(n[30] - 200) <= 2 and 141 not in n and abs(n[0] - 2) <= 1
    t.set_interval(30, 0)
    assert abs(_count(t, 2.0, start=2.0).get(30, 0) - 30) <= 2


def test_every_builder_packs() -> None:
    sim = Lockstep()
    sim.run(0.1)
    snap = sim.vehicle.snapshot
    for mid, build in BUILDERS.items():
        msg = build(snap)
        assert msg.get_msgId() == mid
        buf = msg.pack(sim.gcs)
        assert sim.parser.parse_buffer(bytes(buf))[0].get_type() == msg.get_type()


def test_tlog_format(tmp_path: Path) -> None:
    path = tmp_path / "x.tlog"
    w = TlogWriter(path)
    w.write(b"\xfd\x01", 1_700_000_000.25)
    w.close()
    data = path.read_bytes()
    assert struct.unpack(">Q", data[:8])[0] == 1_700_000_000_250_000 and data[8:] == b"\xfd\x01"


def test_tlog_on_a_full_disk_reports_once_and_never_raises() -> None:
    import io

    from bridge.tlog import FLUSH_BYTES

    err = io.StringIO()
    w = TlogWriter("/dev/full", err=err)          # every write: ENOSPC
    for _ in range(2 * FLUSH_BYTES // 40):
        w.write(b"\xfd" + bytes(31))
    w.maybe_flush()
    w.close()
    assert w.failed == "No space left on device"
    assert err.getvalue().count("write failed") == 1 and "flight continues" in err.getvalue()
    assert w.dropped == w.records and w.stats()["bytes"] == 0


def test_every_builder_packs_at_rest_and_in_flight() -> None:
    """Each stream builds a message that packs (field ranges), at rest and hovering."""
    from pymavlink.dialects.v20 import common as mav

    from bridge.lockstep import Lockstep
    from bridge.streams import BUILDERS
    sim = Lockstep()
    gcs = mav.MAVLink(None)
    for phase in ("rest", "air"):
        if phase == "air":
            sim.command(400, 1)
            sim.command(22, *[float("nan")] * 7)
            sim.run(5.0)
        for msgid, build in BUILDERS.items():
            msg = build(sim.vehicle.snapshot)
            assert msg.get_msgId() == msgid
            msg.pack(gcs)


def test_imu_messages_read_the_plant() -> None:
    """HIGHRES_IMU at rest: the accelerometer reads -g on z (FRD), gyros 0, ISA pressure."""
    from bridge.lockstep import Lockstep
    from bridge.sensor_streams import highres_imu
    sim = Lockstep()
    sim.run(0.5)
    m = highres_imu(sim.vehicle.snapshot)
    assert m.zacc == pytest.approx(-9.80665, abs=0.05) and abs(m.xacc) < 0.05
    assert abs(m.xgyro) < 1e-6
    assert 950.0 < m.abs_pressure < 960.0                 # 488 m AMSL
