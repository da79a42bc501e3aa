"""Scenarios: TOML files describing a flight (trajectory, plant changes, disturbances, wind)."""

from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass, field, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any

from flightcore.errors import ConfigError
from flightcore.params import VehicleParams, read_toml
from flightcore.trajectory import Trajectory, builtin
from sitl.disturbances import AXES, Profile, RotorFailure, Turbulence
from sitl.sensors.params import SensorSuite, load_suite

_TABLES = {"scenario", "plant", "uncertainty", "disturbance", "wind", "rotor_failure", "sensors"}
_SCENARIO_KEYS = {"description", "duration_s", "trajectory", "metrics_from_s", "plant_hz",
                  "initial_pos_ned_m"}
_UNCERTAINTY_KEYS = {"mass", "inertia", "thrust_coeff", "drag_coeff"}


@dataclass(frozen=True, slots=True)
class Scenario:
    """One flight to simulate.

    Attributes
    ----------
    uncertainty : dict-like tuple of (name, factor)
        Plant-only scale factors on mass, inertia, thrust_coeff (b), drag_coeff (d).
    linear_drag_n_s_m : float or None
        Airframe drag override for this scenario's vehicle, plant and controller model alike
        (None keeps the vehicle file's value).
    yaw_damping_nm_s_rad : float or None
        Aerodynamic yaw damping override, the same way (``[plant]``; None keeps the file's).
    """

    name: str
    description: str
    duration_s: float
    trajectory_name: str
    metrics_from_s: float
    plant_hz: int
    initial_pos_ned_m: tuple[float, float, float]
    uncertainty: tuple[tuple[str, float], ...]
    linear_drag_n_s_m: float | None
    disturbances: tuple[Profile, ...]
    wind_mean_ned_m_s: tuple[float, float, float]
    turbulence: Turbulence
    seed: int
    rotor_failures: tuple[RotorFailure, ...]
    sensors: SensorSuite = field(default_factory=SensorSuite)   # [sensors]: suite + overrides
    yaw_damping_nm_s_rad: float | None = None

    def trajectory(self) -> Trajectory:
        return builtin(self.trajectory_name, duration_s=self.duration_s)

    def vehicle(self, nominal: VehicleParams) -> VehicleParams:
        """The airframe this scenario flies (``[plant]`` overrides): the controller's model."""
        out = nominal
        if self.linear_drag_n_s_m is not None:
            out = replace(out, linear_drag_n_s_m=self.linear_drag_n_s_m)
        if self.yaw_damping_nm_s_rad is not None:
            out = replace(out, yaw_damping_nm_s_rad=self.yaw_damping_nm_s_rad)
        return out

    def plant_params(self, nominal: VehicleParams) -> VehicleParams:
        """The plant's parameters: the scenario's airframe with the plant-only uncertainty."""
        return self.vehicle(nominal).scaled(**dict(self.uncertainty))


def shipped_names() -> list[str]:
    """Names of the scenarios shipped in the package."""
    folder = resources.files("sitl").joinpath("scenarios")
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".toml"))


def load_scenario(name_or_path: str) -> Scenario:
    """Load a shipped scenario by name, or a user's TOML file by path."""
    path = Path(name_or_path)
    if name_or_path.endswith(".toml") or path.exists():
        data, name = read_toml(path), path.stem
    else:
        res = resources.files("sitl").joinpath(f"scenarios/{name_or_path}.toml")
        if not res.is_file():
            raise ConfigError(f"unknown scenario {name_or_path!r} "
                              f"(have: {', '.join(shipped_names())}, or a path to a .toml file)")
        data, name = tomllib.loads(res.read_text()), name_or_path
    try:
        return parse_scenario(name, data)
    except ConfigError as exc:
        raise ConfigError(f"scenario {name}: {exc}") from None


def parse_scenario(name: str, data: dict[str, Any]) -> Scenario:
    _no_unknown("top level", data, _TABLES)
    sc = data.get("scenario")
    if not isinstance(sc, dict):
        raise ConfigError("missing [scenario] table")
    _no_unknown("[scenario]", sc, _SCENARIO_KEYS)
    duration = _num(sc, "duration_s", "[scenario]", required=True)
    if duration <= 0:
        raise ConfigError("[scenario] duration_s must be > 0")
    traj = sc.get("trajectory", "paper-helix")
    builtin(traj)                                   # validates the name
    plant_hz = sc.get("plant_hz", 1000)
    if isinstance(plant_hz, bool) or not isinstance(plant_hz, int) or plant_hz <= 0:
        raise ConfigError("[scenario] plant_hz must be a positive integer")
    pos0 = _vec3(sc.get("initial_pos_ned_m", [0.0, 0.0, 0.0]), "[scenario] initial_pos_ned_m")
    if pos0[2] > 0:
        raise ConfigError("[scenario] initial_pos_ned_m: down must be <= 0 (above ground)")

    unc = data.get("uncertainty", {})
    _no_unknown("[uncertainty]", unc, _UNCERTAINTY_KEYS)
    factors = []
    for key in sorted(unc):
        v = _num(unc, key, "[uncertainty]", required=True)
        if v <= 0:
            raise ConfigError(f"[uncertainty] {key} must be > 0")
        factors.append((key, v))

    plant = data.get("plant", {})
    _no_unknown("[plant]", plant, {"linear_drag_n_s_m", "yaw_damping_nm_s_rad"})
    drag = _num(plant, "linear_drag_n_s_m", "[plant]") if "linear_drag_n_s_m" in plant else None
    yaw_damping = _num(plant, "yaw_damping_nm_s_rad", "[plant]") \
        if "yaw_damping_nm_s_rad" in plant else None

    dists = data.get("disturbance", [])
    if not isinstance(dists, list):
        raise ConfigError("[[disturbance]] must be an array of tables")
    profiles = tuple(Profile.from_mapping(d, f"[[disturbance]] #{i + 1}")
                     for i, d in enumerate(dists))

    wind = data.get("wind", {})
    _no_unknown("[wind]", wind, {"mean_ned_m_s", "turbulence", "seed"})
    mean = _vec3(wind.get("mean_ned_m_s", [0.0, 0.0, 0.0]), "[wind] mean_ned_m_s")
    try:
        turb = Turbulence(wind.get("turbulence", "none"))
    except ValueError:
        raise ConfigError(f"[wind] turbulence must be one of "
                          f"{[t.value for t in Turbulence]}") from None
    seed = wind.get("seed", 0)
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ConfigError("[wind] seed must be an integer")

    fails = []
    for i, rf in enumerate(data.get("rotor_failure", [])):
        _no_unknown(f"[[rotor_failure]] #{i + 1}", rf, {"rotor", "t_s"})
        rotor = rf.get("rotor")
        if rotor not in (1, 2, 3, 4):
            raise ConfigError(f"[[rotor_failure]] #{i + 1}: rotor must be 1..4")
        fails.append(RotorFailure(rotor, _num(rf, "t_s", "[[rotor_failure]]", required=True)))

    sensors = data.get("sensors", {})
    _no_unknown("[sensors]", sensors, {"suite", "home", "imu", "baro", "mag", "gps", "mocap",
                                       "estimator"})
    suite_name = sensors.get("suite", "ideal")
    if not isinstance(suite_name, str):
        raise ConfigError("[sensors] suite must be a name (ideal, mocap, gps) or a .toml path")
    suite = load_suite(suite_name, {k: v for k, v in sensors.items() if k != "suite"})

    return Scenario(
        name=name, description=str(sc.get("description", "")), duration_s=duration,
        trajectory_name=traj,
        metrics_from_s=_num(sc, "metrics_from_s", "[scenario]") if "metrics_from_s" in sc
        else 0.0,
        plant_hz=plant_hz, initial_pos_ned_m=pos0, uncertainty=tuple(factors),
        linear_drag_n_s_m=drag, disturbances=profiles, wind_mean_ned_m_s=mean,
        turbulence=turb, seed=seed, rotor_failures=tuple(fails), sensors=suite,
        yaw_damping_nm_s_rad=yaw_damping,
    )


def scenario_to_toml(sc: Scenario) -> str:
    """TOML text that ``load_scenario`` reads back into ``sc`` exactly (its name is the file's).

    Floats are written with ``repr`` (the shortest text that round-trips), so a flight sampled
    by a sweep and saved this way is reproduced bit for bit by ``flightcore sim FILE.toml``.
    """
    lines = ["[scenario]", f"description = {json.dumps(sc.description)}",
             f"duration_s = {sc.duration_s!r}", f"trajectory = {json.dumps(sc.trajectory_name)}",
             f"metrics_from_s = {sc.metrics_from_s!r}", f"plant_hz = {sc.plant_hz}",
             f"initial_pos_ned_m = {_toml_list(sc.initial_pos_ned_m)}"]
    plant = [f"{k} = {v!r}" for k, v in (("linear_drag_n_s_m", sc.linear_drag_n_s_m),
                                         ("yaw_damping_nm_s_rad", sc.yaw_damping_nm_s_rad))
             if v is not None]
    if plant:
        lines += ["", "[plant]", *plant]
    if sc.uncertainty:
        lines += ["", "[uncertainty]", *(f"{k} = {v!r}" for k, v in sc.uncertainty)]
    lines += ["", "[wind]", f"mean_ned_m_s = {_toml_list(sc.wind_mean_ned_m_s)}",
              f"turbulence = {json.dumps(sc.turbulence.value)}", f"seed = {sc.seed}"]
    axis_name = {v: k for k, v in AXES.items()}
    for p in sc.disturbances:
        lines += ["", "[[disturbance]]", f"kind = {json.dumps(p.kind.value)}",
                  f"axis = {json.dumps(axis_name[p.axis])}", f"shape = {json.dumps(p.shape.value)}",
                  f"start_s = {p.start_s!r}", f"duration_s = {p.duration_s!r}",
                  f"magnitude = {p.magnitude!r}"]
    for f in sc.rotor_failures:
        lines += ["", "[[rotor_failure]]", f"rotor = {f.rotor}", f"t_s = {f.t_s!r}"]
    lines += _sensors_toml(sc.sensors)
    return "\n".join(lines) + "\n"


def _sensors_toml(suite: SensorSuite) -> list[str]:
    """``[sensors]``: the suite by name, every sensor it has written out in full as overrides
    (checked: a suite that does not read back the same is an error, not a silent change)."""
    if suite == SensorSuite():
        return []
    lines = ["", "[sensors]", f"suite = {json.dumps(suite.name)}"]
    for key in ("home", "imu", "baro", "mag", "gps", "mocap"):
        part = getattr(suite, key)
        if part is not None:
            lines += ["", f"[sensors.{key}]",
                      *(f"{f.name} = {_toml_value(getattr(part, f.name))}" for f in fields(part))]
    if suite.estimator:
        lines += ["", "[sensors.estimator]",
                  *(f"{k} = {_toml_value(v)}" for k, v in suite.estimator)]
    tables = tomllib.loads("\n".join(lines))["sensors"]
    try:
        back = load_suite(suite.name, {k: v for k, v in tables.items() if k != "suite"})
    except ConfigError:
        back = None
    if back != suite:
        raise ConfigError(f"sensor suite {suite.name!r} cannot be written as a scenario's "
                          f"[sensors] table (it does not read back the same)")
    return lines


def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int | float):
        return repr(v)
    if isinstance(v, str):
        return json.dumps(v)
    return "[" + ", ".join(_toml_value(x) for x in v) + "]"


def _toml_list(v: tuple[float, ...]) -> str:
    return "[" + ", ".join(repr(float(c)) for c in v) + "]"


def _no_unknown(where: str, table: Any, allowed: set[str]) -> None:
    if not isinstance(table, dict):
        raise ConfigError(f"{where} must be a table")
    unknown = sorted(set(table) - allowed)
    if unknown:
        raise ConfigError(f"{where}: unknown key(s): {', '.join(unknown)}")


def _num(table: dict[str, Any], key: str, where: str, *, required: bool = False) -> float:
    if key not in table:
        if required:
            raise ConfigError(f"{where} missing key {key}")
        return 0.0
    v = table[key]
    if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v):
        raise ConfigError(f"{where} {key} must be a finite number, got {v!r}")
    return float(v)


def _vec3(v: Any, where: str) -> tuple[float, float, float]:
    if not isinstance(v, list) or len(v) != 3 or not all(
            isinstance(c, int | float) and not isinstance(c, bool) and math.isfinite(c)
            for c in v):
        raise ConfigError(f"{where} must be a list of 3 finite numbers")
    return (float(v[0]), float(v[1]), float(v[2]))
