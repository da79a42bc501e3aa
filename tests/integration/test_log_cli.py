"""``flightcore log ...`` end to end: real logs, generated logs, damaged input, the report."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from tests.conftest import REPO, require_tool
from tools.cli import main
from tools.logs.synth import Protocol, write_synthetic_flight


@pytest.fixture(scope="module")
def flight(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("cli") / "px4_flight.tlog"
    write_synthetic_flight(path, protocol=Protocol.V2)
    return path


def _run(capsys: pytest.CaptureFixture[str], *args: str) -> tuple[int, str, str]:
    code = main(["log", *args])
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize(("name", "total"), [("dronekit_flight.tlog", 75_477),
                                              ("ardupilot_vtol.tlog", 23_894)])
def test_summary_json_on_real_logs(realdata_dir: Path, capsys: pytest.CaptureFixture[str],
                                   name: str, total: int) -> None:
    code, out, _ = _run(capsys, "summary", str(realdata_dir / name), "--json")
    data = json.loads(out)
    assert code == 0 and data["messages_total"] == total
    assert sum(data["counts"].values()) == total and data["duration_s"] > 100
    assert data["modes"] and {"t", "mode"} <= set(data["modes"][0])


@pytest.mark.parametrize(("name", "total"), [("dronekit_flight.tlog", 75_477),
                                              ("ardupilot_vtol.tlog", 23_894)])
def test_parquet_export_of_real_logs(realdata_dir: Path, tmp_path: Path,
                                     capsys: pytest.CaptureFixture[str], name: str,
                                     total: int) -> None:
    import pyarrow.parquet as pq

    code, out, _ = _run(capsys, "export", str(realdata_dir / name), "--format", "parquet",
                        "--out", str(tmp_path))
    assert code == 0
    rows = sum(pq.read_metadata(p).num_rows for p in tmp_path.glob("*.parquet"))
    assert rows == total and len(out.splitlines()) == len(list(tmp_path.glob("*.parquet")))


def test_csv_export_and_params_on_real_log(realdata_dir: Path, tmp_path: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    path = str(realdata_dir / "ardupilot_vtol.tlog")
    code, out, _ = _run(capsys, "export", path, "--format", "csv", "--types", "ATTITUDE",
                        "VFR_HUD", "--out", str(tmp_path))
    assert code == 0 and (tmp_path / "ardupilot_vtol.csv").stat().st_size > 10_000
    code, out, _ = _run(capsys, "params", path)
    assert code == 0 and len(out.splitlines()) == 1053
    code, out, _ = _run(capsys, "params", path, "--diff",
                        str(realdata_dir / "dronekit_flight.tlog"), "--json")
    diffs = json.loads(out)
    assert code == 0 and {"changed", "added", "removed"} == {d["change"] for d in diffs}


def test_report_on_generated_flight(flight: Path, tmp_path: Path,
                                    capsys: pytest.CaptureFixture[str]) -> None:
    code, out, _ = _run(capsys, "report", str(flight), "--out", str(tmp_path))
    assert code == 0 and "position" in out and "RMSE" in out
    page = (tmp_path / "report.html").read_text()
    assert page.count("data:image/png;base64,") == 5
    for name in ("position", "path3d", "attitude", "errors", "rates"):
        assert (tmp_path / f"{name}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert "OFFBOARD" in page and "AUTO.TAKEOFF" in page


def test_report_on_real_log_without_setpoints(realdata_dir: Path, tmp_path: Path,
                                              capsys: pytest.CaptureFixture[str]) -> None:
    code, out, err = _run(capsys, "report", str(realdata_dir / "dronekit_flight.tlog"),
                          "--out", str(tmp_path))
    assert code == 0 and "no setpoints" in out and "truncated" in err
    assert (tmp_path / "report.html").read_text().count("data:image/png;base64,") >= 4


def test_report_opens_in_a_browser(flight: Path, tmp_path: Path) -> None:
    """Headless chromium renders the report; the screenshot shows plots (many colours)."""
    browser = shutil.which("chromium") or shutil.which("chromium-browser")
    require_tool(browser is not None, "chromium (apt-get install chromium)")
    assert browser is not None
    from tools.logs.report import write_report

    report = write_report(flight, tmp_path)
    shot = tmp_path / "shot.png"
    subprocess.run([browser, "--headless", "--no-sandbox", "--disable-gpu",
                    "--disable-background-networking", "--window-size=1200,2600",
                    f"--screenshot={shot}", report.html.as_uri()],
                   capture_output=True, timeout=120, check=False)
    assert shot.is_file()
    from matplotlib.image import imread

    img = imread(shot)
    assert img.shape[0] >= 2000 and img.shape[1] >= 1000
    colours = {tuple(p) for p in (img[::7, ::7, :3] * 16).astype(int).reshape(-1, 3).tolist()}
    assert len(colours) > 50          # text-only pages have a handful of colours


def test_damaged_input_errors_are_one_line(tmp_path: Path, flight: Path,
                                           capsys: pytest.CaptureFixture[str]) -> None:
    missing = tmp_path / "missing.tlog"
    code, _, err = _run(capsys, "summary", str(missing))
    assert code == 2 and err.strip() == f"flightcore: error: {missing}: no such file"
    (tmp_path / "empty.tlog").write_bytes(b"")
    code, _, err = _run(capsys, "summary", str(tmp_path / "empty.tlog"))
    assert code == 2 and err.count("\n") == 1 and "empty file" in err
    (tmp_path / "junk.tlog").write_bytes(bytes(range(256)) * 50)
    code, _, err = _run(capsys, "summary", str(tmp_path / "junk.tlog"))
    assert code == 2 and "not a MAVLink telemetry log" in err
    data = flight.read_bytes()
    (tmp_path / "cut.tlog").write_bytes(data[: len(data) // 3 + 5])
    code, out, err = _run(capsys, "summary", str(tmp_path / "cut.tlog"), "--json")
    assert code == 0 and json.loads(out)["truncated"] is True
    assert "flightcore: warning:" in err and "truncated" in err


def test_console_script_exit_code(tmp_path: Path) -> None:
    exe = Path(sys.executable).parent / "flightcore"
    if not exe.exists():
        pytest.skip("console script not installed")
    res = subprocess.run([str(exe), "log", "summary", str(tmp_path / "nope.tlog")],
                         capture_output=True, text=True, cwd=REPO, timeout=60)
    assert res.returncode == 2 and res.stderr.startswith("flightcore: error:")


def test_progress_bar_when_forced(flight: Path, capsys: pytest.CaptureFixture[str]) -> None:
    code, _, err = _run(capsys, "summary", str(flight), "--progress", "always")
    assert code == 0 and "100.0%" in err and "reading px4_flight.tlog" in err
