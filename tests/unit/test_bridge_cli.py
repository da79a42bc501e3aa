"""`flightcore sitl` option handling (no sockets are opened here)."""

from __future__ import annotations

import argparse

import pytest

from flightcore.errors import FlightcoreError
from tools.sitl_cli import register
from tools.sitl_setup import build_options


def _parse(*argv: str) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    register(p.add_subparsers())
    return p.parse_args(["sitl", *argv])


def test_defaults_are_px4_sitl() -> None:
    o = build_options(_parse())
    assert o.gcs_bind == ("127.0.0.1", 18570) and o.gcs_remote == ("127.0.0.1", 14550)
    assert o.api_bind == ("127.0.0.1", 14580) and o.api_remote == ("127.0.0.1", 14540)
    assert o.setup.sysid == 1 and o.setup.compid == 1
    assert tuple(o.setup.home) == (47.397742, 8.545594, 488.0)
    assert o.speed == 1.0 and o.log_path is None


def test_instance_offsets_ports_and_sysid() -> None:
    o = build_options(_parse("--instance", "3"))
    assert o.gcs_bind[1] == 18573 and o.gcs_remote[1] == 14553
    assert o.api_bind[1] == 14583 and o.api_remote[1] == 14543
    assert o.setup.sysid == 4


def test_explicit_ports_remotes_and_home() -> None:
    o = build_options(_parse("--sysid", "42", "--bind", "0.0.0.0", "--gcs-port", "1234",
                             "--api-remote", "10.0.0.2:5000", "--home", "1", "2", "3",
                             "--speed", "4", "--controller", "paper", "--attitude-hz", "250",
                             "--position-hz", "50"))
    assert o.setup.sysid == 42 and o.gcs_bind == ("0.0.0.0", 1234)
    assert o.api_remote == ("10.0.0.2", 5000) and tuple(o.setup.home) == (1.0, 2.0, 3.0)
    assert o.speed == 4.0 and o.setup.controller.kind.value == "paper"
    assert o.setup.controller.attitude_hz == 250 and o.setup.controller.position_hz == 50


def test_scenario_sets_the_plant() -> None:
    o = build_options(_parse("--scenario", "paper-plus10"))
    assert o.setup.plant is not None and o.setup.plant != o.setup.airframe


def test_sitl_models_yaw_damping_and_a_scenarios_rotor_failures() -> None:
    """The SITL vehicle carries the aerodynamic yaw damping (plant and model) so a lost rotor
    can be flown; a scenario's [[rotor_failure]] entries are scheduled after liftoff."""
    o = build_options(_parse())
    assert o.setup.airframe.yaw_damping_nm_s_rad > 0.0 and o.setup.rotor_failures == ()
    o = build_options(_parse("--scenario", "rotor-loss-hover"))
    assert [(f.rotor, f.t_s) for f in o.setup.rotor_failures] == [(1, 3.0)]
    assert o.setup.plant_params.yaw_damping_nm_s_rad == o.setup.airframe.yaw_damping_nm_s_rad


@pytest.mark.parametrize("argv", [
    ("--sysid", "0"), ("--sysid", "300"), ("--speed", "0"), ("--speed", "nan"),
    ("--home", "91", "0", "0"), ("--home", "0", "0", "inf"), ("--api-remote", "nohost"),
    ("--gcs-remote", "h:99999"), ("--gcs-port", "70000"), ("--duration", "-1"),
    ("--controller", "nope"), ("--attitude-hz", "333"), ("--scenario", "no-such-scenario"),
])
def test_bad_options_are_user_errors(argv: tuple[str, ...]) -> None:
    with pytest.raises(FlightcoreError):
        build_options(_parse(*argv))
