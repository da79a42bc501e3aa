"""`flightcore sim` and `flightcore paper` as a user runs them."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

KEYS = {"rmse_m", "max_error_m", "rmse_all_m", "max_tilt_deg", "saturation_s", "sim_time_s",
        "wall_time_s", "realtime_factor", "exit_status"}


def _flightcore(*args: str, timeout: float = 240) -> subprocess.CompletedProcess[str]:
    return subprocess.run([sys.executable, "-m", "tools.cli", *args], capture_output=True,
                          text=True, timeout=timeout)


def test_sim_json_and_out(tmp_path: Path) -> None:
    sc = tmp_path / "short.toml"
    sc.write_text('[scenario]\ndescription = "short circle"\nduration_s = 8.0\n'
                  'trajectory = "circle"\nmetrics_from_s = 4.0\n'
                  'initial_pos_ned_m = [2.0, 0.0, -2.0]\n')
    out = _flightcore("sim", str(sc), "--json", "--out", str(tmp_path / "o"))
    assert out.returncode == 0, out.stderr
    row = json.loads(out.stdout)
    assert set(row) >= KEYS and row["exit_status"] == "ok"
    assert row["rmse_m"] < 0.01 and abs(row["sim_time_s"] - 8.0) < 1e-6
    files = {p.name for p in (tmp_path / "o").iterdir()}
    assert "short_default.csv" in files and any(n.endswith(".png") for n in files)
    header = (tmp_path / "o" / "short_default.csv").read_text().splitlines()[0]
    assert header.startswith("t,x,y,z")


def test_sim_parquet_series(tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    out = _flightcore("sim", "wind-hover", "--out", str(tmp_path), "--format", "parquet")
    assert out.returncode == 0, out.stderr
    table = pq.read_table(tmp_path / "wind-hover_default.parquet")
    assert table.num_rows == 3000 and table.column_names[:4] == ["t", "x", "y", "z"]


def test_sim_table_for_humans() -> None:
    out = _flightcore("sim", "rotor-failure", "--controller", "default")
    assert out.returncode == 1                              # a failure exit is not success
    assert "rotor-failure" in out.stdout and "rmse[mm]" in out.stdout


def test_paper_table_json_and_figures(tmp_path: Path) -> None:
    out = _flightcore("paper", "--json", "--out", str(tmp_path))
    assert out.returncode == 0, out.stderr
    rows = json.loads(out.stdout)
    assert len(rows) == 8
    assert {(r["scenario"], r["controller"]) for r in rows} == {
        (s, c) for s in ("paper-nominal", "paper-disturbance", "paper-plus10", "paper-minus10")
        for c in ("paper", "default")}
    for r in rows:
        assert set(r) >= KEYS
    for c in ("paper", "default"):
        for fig in ("fig2_trajectory_3d", "fig3_positions", "fig4_attitude"):
            assert (tmp_path / f"{fig}_{c}.png").stat().st_size > 10_000


def test_sim_on_sensor_models(tmp_path: Path) -> None:
    # A scenario that sets [sensors] itself; --sensors on the command line wins over it.
    sc = tmp_path / "loss.toml"
    sc.write_text('[scenario]\nduration_s = 14.0\ntrajectory = "paper-helix"\n'
                  'metrics_from_s = 3.0\n[sensors]\nsuite = "gps"\n'
                  '[sensors.gps]\noutages_s = [[2.0, 9.0]]\n')
    row = json.loads(_flightcore("sim", str(sc), "--json").stdout)
    assert row["sensors"] == "gps" and row["exit_status"] == "ok"
    est = row["estimator"]
    assert 0.5 < est["pos_valid_frac"] < 1.0          # invalid from 7 s (5 s without a fix)
    row = json.loads(_flightcore("sim", str(sc), "--json", "--sensors", "mocap").stdout)
    assert row["sensors"] == "mocap" and row["estimator"]["pos_valid_frac"] == 1.0
    table = _flightcore("sim", str(sc), "--sensors", "mocap").stdout
    assert "est[mm]" in table and "nees" in table
    bad = _flightcore("sim", str(sc), "--sensors", "sonar")
    assert bad.returncode != 0 and "unknown sensors 'sonar'" in bad.stderr


def test_console_script_runs() -> None:
    out = subprocess.run([sys.executable, "-m", "tools.cli", "scenarios"], capture_output=True,
                         text=True, timeout=60, check=True)
    assert "paper-nominal" in out.stdout
