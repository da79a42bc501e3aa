"""Parameter and scenario files: clear errors for bad input; CLI exit codes."""

from __future__ import annotations

from pathlib import Path

import pytest

from flightcore.config import load_controller
from flightcore.errors import ConfigError
from flightcore.params import load_vehicle
from sitl.scenario import load_scenario, shipped_names
from tools.cli import main

VEHICLE_OK = Path(__file__).resolve().parents[2] / "flightcore" / "data" / "hummingbird.toml"


def _vehicle_text(**changes: str) -> str:
    lines = []
    for line in VEHICLE_OK.read_text().splitlines():
        key = line.split("=")[0].strip()
        if key in changes:
            value = changes.pop(key)
            if value is None:
                continue
            line = f"{key} = {value}"
        lines.append(line)
    lines += [f"{k} = {v}" for k, v in changes.items() if v is not None]
    return "\n".join(lines) + "\n"


def test_shipped_files_load() -> None:
    v = load_vehicle()
    assert v.mass_kg == 0.5 and v.ixx_kg_m2 == 0.0044 and v.rotor_inertia_kg_m2 == 4.4e-5
    assert load_controller("paper").kind.value == "paper"
    assert {"paper-nominal", "paper-disturbance", "paper-plus10", "paper-minus10"} <= set(
        shipped_names())
    for name in shipped_names():
        load_scenario(name)


@pytest.mark.parametrize("changes,message", [
    ({"mass_kg": "nan"}, "must be finite"),
    ({"mass_kg": "-1.0"}, "must be >= 0"),
    ({"ixx_kg_m2": None}, "missing key"),
    ({"colour": '"red"'}, "unknown key"),
    ({"mass_kg": '"heavy"'}, "must be a number"),
])
def test_bad_vehicle_files(tmp_path: Path, changes: dict, message: str) -> None:
    path = tmp_path / "v.toml"
    path.write_text(_vehicle_text(**changes))
    with pytest.raises(ConfigError, match=message):
        load_vehicle(path)


def test_broken_toml_and_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "broken.toml"
    path.write_text("[vehicle\nmass_kg = ")
    with pytest.raises(ConfigError, match="invalid TOML"):
        load_vehicle(path)
    with pytest.raises(ConfigError, match="no such file"):
        load_vehicle(tmp_path / "nope.toml")


def test_bad_scenarios(tmp_path: Path) -> None:
    with pytest.raises(ConfigError, match="unknown scenario"):
        load_scenario("no-such-scenario")
    bad = tmp_path / "s.toml"
    bad.write_text('[scenario]\nduration_s = 10.0\ntrajectory = "spiral"\n')
    with pytest.raises(ConfigError, match="unknown trajectory"):
        load_scenario(str(bad))
    bad.write_text('[scenario]\nduration_s = 10.0\n[[disturbance]]\naxis = "w"\nshape = "pulse"'
                   '\nstart_s = 1.0\nmagnitude = 1.0\nduration_s = 0.1\n')
    with pytest.raises(ConfigError, match="disturbance"):
        load_scenario(str(bad))
    bad.write_text('[scenario]\nduration_s = 10.0\n[uncertainty]\nmass = nan\n')
    with pytest.raises(ConfigError, match="finite"):
        load_scenario(str(bad))


def test_cli_errors_are_one_line_and_nonzero(tmp_path: Path, capsys: pytest.CaptureFixture[str],
                                             ) -> None:
    assert main(["sim", "no-such-scenario"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith("flightcore: error: unknown scenario")
    broken = tmp_path / "broken.toml"
    broken.write_text("[scenario\n")
    assert main(["sim", str(broken)]) == 2
    assert "invalid TOML" in capsys.readouterr().err
    nan_vehicle = tmp_path / "v.toml"
    nan_vehicle.write_text(_vehicle_text(mass_kg="nan"))
    assert main(["sim", "paper-nominal", "--vehicle", str(nan_vehicle)]) == 2
    assert "mass_kg must be finite" in capsys.readouterr().err
    assert main(["sim", "paper-nominal", "--controller", "pid"]) == 2
    assert "unknown controller" in capsys.readouterr().err
