"""Parquet and dense CSV export; parameter dump and diff."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from tools.logs import TlogError, read_tlog
from tools.logs.export import ExportFormat, dense_frame, export
from tools.logs.params import Change, diff, parameters, render_params
from tools.logs.synth import TlogWriter, write_synthetic_flight

T0 = 1_700_000_000_000_000


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("export") / "flight.tlog"
    write_synthetic_flight(path)
    return path


def test_parquet_tables_round_trip(flight: Path, tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    log = read_tlog(flight)
    result = export(log, ExportFormat.PARQUET, tmp_path)
    assert {p.stem for p in result.files} == set(log.tables)
    assert sum(result.rows) == log.messages_total
    att = pq.read_table(tmp_path / "ATTITUDE_TARGET.parquet")
    np.testing.assert_array_equal(np.stack(att.column("q").to_numpy(zero_copy_only=False)),
                                  log["ATTITUDE_TARGET"]["q"])
    np.testing.assert_array_equal(att.column("t_us").to_numpy(), log["ATTITUDE_TARGET"].t_us)
    text = pq.read_table(tmp_path / "STATUSTEXT.parquet").column("text").to_pylist()
    assert text == ["Armed by external command", "Disarmed"]
    lp = pq.read_table(tmp_path / "LOCAL_POSITION_NED.parquet")
    assert lp.schema.metadata[b"unit.x"] == b"m"


def test_dense_csv_has_no_empty_cells(flight: Path, tmp_path: Path) -> None:
    log = read_tlog(flight)
    result = export(log, ExportFormat.CSV, tmp_path, ["ATTITUDE", "LOCAL_POSITION_NED"])
    with result.files[0].open() as f:
        rows = list(csv.reader(f))
    header, body = rows[0], rows[1:]
    assert header[:2] == ["time_s", "t_rel_s"] and "ATTITUDE.roll" in header
    assert "LOCAL_POSITION_NED.vz" in header
    assert len(body) == result.rows[0] and all(all(c != "" for c in r) for r in body)
    t, cols, _ = dense_frame(log, ["ATTITUDE", "LOCAL_POSITION_NED"])
    # last value at or before each row time (no look-ahead)
    lp_t = log["LOCAL_POSITION_NED"].t_us.astype(np.int64)
    idx = np.searchsorted(lp_t, t, side="right") - 1
    np.testing.assert_array_equal(cols["LOCAL_POSITION_NED.x"], log["LOCAL_POSITION_NED"]["x"][idx])


def test_dense_csv_fixed_rate_and_arrays(flight: Path) -> None:
    t, cols, notes = dense_frame(read_tlog(flight), ["ATTITUDE_TARGET", "HEARTBEAT"], 10.0)
    assert np.allclose(np.diff(t), 100_000)
    assert "ATTITUDE_TARGET.q[3]" in cols
    assert any("HEARTBEAT: 2 sources, CSV uses 1/1" in n for n in notes)


def test_export_errors(flight: Path, tmp_path: Path) -> None:
    log = read_tlog(flight)
    with pytest.raises(TlogError, match="needs --types"):
        export(log, ExportFormat.CSV, tmp_path)
    with pytest.raises(TlogError, match="no GPS_RAW_INT"):
        export(log, ExportFormat.PARQUET, tmp_path, ["GPS_RAW_INT"])


def _param_log(path: Path, autopilot: int, values: dict[str, tuple[float, int]]) -> None:
    with TlogWriter(path) as w:
        w.write(T0, 1, 1, "HEARTBEAT", type=2, autopilot=autopilot, base_mode=1, custom_mode=0,
                system_status=4, mavlink_version=3)
        for i, (name, (value, ptype)) in enumerate(values.items()):
            w.write(T0 + i, 1, 1, "PARAM_VALUE", param_id=name.encode(), param_value=value,
                    param_type=ptype, param_count=len(values), param_index=i)


def test_params_dump_decodes_integers_per_autopilot(tmp_path: Path) -> None:
    import struct

    bytewise = struct.unpack("<f", struct.pack("<i", 1234))[0]
    _param_log(tmp_path / "px4.tlog", 12, {"MPC_XY_P": (0.95, 9), "SYS_AUTOSTART": (bytewise, 6)})
    _param_log(tmp_path / "ap.tlog", 3, {"ATC_RAT_RLL_P": (0.135, 9), "FRAME_CLASS": (1.0, 2)})
    px4 = parameters(read_tlog(tmp_path / "px4.tlog"))
    assert px4["SYS_AUTOSTART"].value == 1234 and px4["MPC_XY_P"].text() == "0.95"
    ap = parameters(read_tlog(tmp_path / "ap.tlog"))
    assert ap["FRAME_CLASS"].value == 1 and ap["ATC_RAT_RLL_P"].text() == "0.135"
    assert render_params(ap).splitlines() == ["ATC_RAT_RLL_P 0.135", "FRAME_CLASS   1"]


def test_params_diff(tmp_path: Path) -> None:
    _param_log(tmp_path / "a.tlog", 3, {"A": (1.0, 9), "B": (2.0, 9), "C": (3.0, 9)})
    _param_log(tmp_path / "b.tlog", 3, {"A": (1.0, 9), "B": (2.5, 9), "D": (4.0, 9)})
    d = diff(parameters(read_tlog(tmp_path / "a.tlog")), parameters(read_tlog(tmp_path / "b.tlog")))
    assert [(x.name, x.change, x.old, x.new) for x in d] == [
        ("B", Change.CHANGED, "2.0", "2.5"), ("C", Change.REMOVED, "3.0", ""),
        ("D", Change.ADDED, "", "4.0")]


def test_params_missing_is_a_clear_error(flight: Path, tmp_path: Path) -> None:
    path = tmp_path / "noparams.tlog"
    with TlogWriter(path) as w:
        w.write(T0, 1, 1, "HEARTBEAT", type=2, autopilot=12, base_mode=1, custom_mode=0,
                system_status=4, mavlink_version=3)
    with pytest.raises(TlogError, match="no PARAM_VALUE"):
        parameters(read_tlog(path))
    assert len(parameters(read_tlog(flight))) == 3
