"""``log summary``: counts, sources, link loss, mode timeline, arming, status text."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from tools.logs import read_tlog
from tools.logs.reference import pymavlink_counts
from tools.logs.summary import render_text, summarize
from tools.logs.synth import Protocol, TlogWriter, write_synthetic_flight

T0 = 1_700_000_000_000_000


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("summary") / "flight.tlog"
    write_synthetic_flight(path, protocol=Protocol.V2_SIGNED)
    return path


@pytest.mark.slow
def test_summary_of_synthetic_px4_flight(flight: Path) -> None:
    s = summarize(read_tlog(flight))
    ref = pymavlink_counts(flight)
    assert s.counts == dict(ref) and s.messages_total == sum(ref.values()) and s.bad_data == 0
    assert s.duration_s == pytest.approx(22.0, abs=0.05)
    assert [(m.t, m.mode) for m in s.modes] == [
        (0.0, "POSCTL"), (2.0, "AUTO.TAKEOFF"), (6.0, "OFFBOARD"), (16.0, "AUTO.LAND")]
    assert [(a.t, a.armed) for a in s.arming] == [(2.0, True), (20.0, False)]
    assert [x.text for x in s.statustext] == ["Armed by external command", "Disarmed"]
    vehicles = {(v.sysid, v.compid): v for v in s.vehicles}
    assert vehicles[(1, 1)].autopilot_name == "PX4" and vehicles[(1, 1)].is_vehicle
    assert not vehicles[(255, 190)].is_vehicle
    rates = {t.name: t.rate_hz for t in s.types}
    assert rates["ATTITUDE"] == pytest.approx(100.0, rel=0.01)
    assert rates["LOCAL_POSITION_NED"] == pytest.approx(30.0, rel=0.01)
    assert all(link.lost == 0 for link in s.links)


def test_json_has_the_documented_keys(flight: Path) -> None:
    data = json.loads(json.dumps(summarize(read_tlog(flight)).to_json()))
    assert {"messages_total", "counts", "duration_s", "modes"} <= set(data)
    assert data["modes"][0] == {"t": 0.0, "sysid": 1, "mode": "POSCTL"}
    assert isinstance(data["counts"]["HEARTBEAT"], int)


def test_sequence_gaps_are_counted_per_link(tmp_path: Path) -> None:
    path = tmp_path / "loss.tlog"
    with TlogWriter(path) as w:
        for i in range(300):          # 300 packed, every 10th not written: 30 lost
            w.write(T0 + i * 10_000, 1, 1, "ATTITUDE", skip=i % 10 == 5, time_boot_ms=i * 10,
                    roll=0, pitch=0, yaw=0, rollspeed=0, pitchspeed=0, yawspeed=0)
            w.write(T0 + i * 10_000, 2, 1, "ATTITUDE", time_boot_ms=i * 10, roll=0, pitch=0,
                    yaw=0, rollspeed=0, pitchspeed=0, yawspeed=0)
    links = {(x.sysid, x.compid): x for x in summarize(read_tlog(path)).links}
    assert (links[(1, 1)].received, links[(1, 1)].lost) == (270, 30)
    assert links[(1, 1)].loss_pct == pytest.approx(10.0)
    assert links[(2, 1)].lost == 0


def test_text_rendering_mentions_the_essentials(flight: Path) -> None:
    text = render_text(summarize(read_tlog(flight)))
    for needle in ("PX4", "OFFBOARD", "ARMED", "ATTITUDE", "link loss"):
        assert needle in text


def test_ardupilot_real_log_summary(realdata_dir: Path) -> None:
    s = summarize(read_tlog(realdata_dir / "dronekit_flight.tlog"))
    assert s.messages_total == 75_477 and s.bad_data == 1_314 and s.truncated
    assert s.modes[0].mode == "STABILIZE" and {"LOITER", "AUTO", "RTL"} <= {m.mode for m in s.modes}
    assert sum(a.armed for a in s.arming) == 7
    assert any("PreArm" in x.text for x in s.statustext)
