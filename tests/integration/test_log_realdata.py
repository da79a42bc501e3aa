"""The real ArduPilot tlogs in ../shared/realdata: exact to pymavlink, counts pinned."""

from __future__ import annotations

from pathlib import Path

import pytest

from tools.logs import read_tlog
from tools.logs.reference import compare_with_pymavlink, pymavlink_counts

# pymavlink 2.4.50 recv_match loop (../shared/realdata/SOURCES.md)
EXPECTED = {
    "dronekit_flight.tlog": (75_477, 1_314),
    "ardupilot_vtol.tlog": (23_894, 0),
}


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_counts_equal_pymavlink(realdata_dir: Path, name: str) -> None:
    path = realdata_dir / name
    log = read_tlog(path)
    decoded, bad = EXPECTED[name]
    assert (log.messages_total, log.bad_data) == (decoded, bad)
    ref = pymavlink_counts(path)
    assert ref.pop("BAD_DATA", 0) == bad
    assert log.counts == dict(ref)


@pytest.mark.parametrize("name", sorted(EXPECTED))
def test_every_field_of_every_message_equals_pymavlink(realdata_dir: Path, name: str) -> None:
    path = realdata_dir / name
    assert compare_with_pymavlink(path, read_tlog(path)) == []


def test_truncated_real_log_warns(realdata_dir: Path) -> None:
    log = read_tlog(realdata_dir / "dronekit_flight.tlog")
    assert log.trailing == 11 and any("truncated" in w for w in log.warnings)
