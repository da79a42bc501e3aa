"""Sensor-model parameters: frozen dataclasses loaded from TOML (units in names, sources there).

A suite is one TOML file with a ``[suite]`` table and one table per sensor it has: ``[home]``,
``[imu]``, ``[baro]``, ``[mag]``, ``[gps]``, ``[mocap]`` and optional ``[estimator]`` overrides
(fields of ``flightcore.estimator.EstimatorParams``). ``ideal`` is the suite with no sensors:
the controller reads the plant's true state (the path every earlier number was flown on).
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field, fields
from importlib import resources
from pathlib import Path
from typing import Any

from flightcore.errors import ConfigError
from flightcore.frames import Vec3
from flightcore.params import build_dataclass, read_toml

PRESETS = ("ideal", "mocap", "gps")


def _check(obj: object, *, rates: tuple[str, ...] = ("rate_hz",)) -> None:
    """Every float field finite and >= 0, every rate a positive integer."""
    for f in fields(obj):  # type: ignore[arg-type]
        v = getattr(obj, f.name)
        if f.name in rates:
            if isinstance(v, bool) or not isinstance(v, int) or v <= 0:
                raise ConfigError(f"{f.name} must be a positive integer [Hz], got {v!r}")
        elif isinstance(v, int | float) and not isinstance(v, bool) and (
                not math.isfinite(v) or v < 0.0):
            raise ConfigError(f"{f.name} must be finite and >= 0, got {v!r}")


@dataclass(frozen=True, slots=True)
class HomeParams:
    """Where the vehicle's local NED origin is on the earth (PX4 SITL's default home)."""

    lat_deg: float = 47.397742
    lon_deg: float = 8.545594
    alt_m: float = 488.0

    def lla(self) -> Vec3:
        return (self.lat_deg, self.lon_deg, self.alt_m)


@dataclass(frozen=True, slots=True)
class ImuParams:
    """Gyro and accelerometer: white noise, bias random walk, turn-on bias, scale error.

    Discrete model at ``rate_hz``: ``y = (1 + s) x + b + sigma n`` with ``sigma = N sqrt(rate)``
    and ``b += B sqrt(dt) n`` (Kalibr / RotorS convention). Vibration adds a sinusoid at each
    rotor's speed whose amplitude scales with (Omega / Omega_hover)^2.
    """

    rate_hz: int = 1000
    gyro_noise_rad_s_rthz: float = 0.0
    gyro_bias_rw_rad_s2_rthz: float = 0.0
    gyro_turn_on_bias_rad_s: float = 0.0
    gyro_scale_error: float = 0.0                 # 1-sigma, drawn at start per axis [-]
    accel_noise_m_s2_rthz: float = 0.0
    accel_bias_rw_m_s3_rthz: float = 0.0
    accel_turn_on_bias_m_s2: float = 0.0
    accel_scale_error: float = 0.0
    vibration_accel_m_s2: float = 0.0             # amplitude at hover rotor speed
    vibration_gyro_rad_s: float = 0.0

    def __post_init__(self) -> None:
        _check(self)


@dataclass(frozen=True, slots=True)
class BaroParams:
    """Static pressure from the ISA atmosphere plus white noise and a random-walk drift."""

    rate_hz: int = 50
    noise_pa: float = 1.0
    drift_rw_pa_rts: float = 0.0                  # drift random walk [Pa/sqrt(s)]
    offset_pa: float = 0.0

    def __post_init__(self) -> None:
        _check(self)


@dataclass(frozen=True, slots=True)
class MagParams:
    """Earth field at home (declination/inclination/strength) in the body frame plus noise."""

    rate_hz: int = 50
    noise_gauss: Vec3 = (0.02, 0.02, 0.03)
    declination_deg: float = 0.0
    inclination_deg: float = 0.0
    strength_gauss: float = 0.5

    def __post_init__(self) -> None:
        _check(self)
        if len(self.noise_gauss) != 3 or min(self.noise_gauss) < 0.0:
            raise ConfigError("noise_gauss must be 3 numbers >= 0 [gauss]")


@dataclass(frozen=True, slots=True)
class GpsParams:
    """GNSS: first-order Gauss-Markov position/velocity errors, latency and fix-loss windows.

    Per fix: ``e = markov e + drive n`` per axis (down scaled by ``vertical_*``), the model of
    PX4's SensorGpsSim. ``outages_s`` lists ``[start, end]`` windows with no fix (fix_type 0).
    """

    rate_hz: int = 8
    latency_s: float = 0.15
    pos_markov: float = 0.76
    pos_drive_m: float = 0.016
    vel_markov: float = 0.54
    vel_drive_m_s: float = 0.02
    vertical_pos: float = 1.5
    vertical_vel: float = 1.2
    eph_m: float = 0.9
    epv_m: float = 1.78
    speed_accuracy_m_s: float = 0.4
    satellites: int = 10
    outages_s: tuple[tuple[float, float], ...] = ()

    def __post_init__(self) -> None:
        _check(self, rates=("rate_hz", "satellites"))
        if not (self.pos_markov < 1.0 and self.vel_markov < 1.0):
            raise ConfigError("pos_markov and vel_markov must be < 1")
        for w in self.outages_s:
            if len(w) != 2 or not w[0] < w[1]:
                raise ConfigError(f"outages_s: each window is [start_s, end_s], got {w!r}")

    def in_outage(self, t_s: float) -> bool:
        return any(a <= t_s < b for a, b in self.outages_s)

    def pos_sigma_m(self) -> float:
        """Stationary 1-sigma horizontal position error of the Gauss-Markov model [m]."""
        return self.pos_drive_m / math.sqrt(1.0 - self.pos_markov ** 2)


@dataclass(frozen=True, slots=True)
class MocapParams:
    """Motion-capture pose: position and attitude with white noise, optional latency."""

    rate_hz: int = 200
    latency_s: float = 0.0
    pos_noise_m: float = 5e-4
    att_noise_rad: float = 1e-3

    def __post_init__(self) -> None:
        _check(self)


@dataclass(frozen=True, slots=True)
class SensorSuite:
    """The sensors one run flies on; all ``None`` is the ideal (true-state) path."""

    name: str = "ideal"
    description: str = "the plant's true state (no sensor models, no estimator)"
    seed: int | None = None                       # None: the scenario's seed
    home: HomeParams = field(default_factory=HomeParams)
    imu: ImuParams | None = None
    baro: BaroParams | None = None
    mag: MagParams | None = None
    gps: GpsParams | None = None
    mocap: MocapParams | None = None
    estimator: tuple[tuple[str, Any], ...] = ()   # EstimatorParams overrides

    @property
    def is_ideal(self) -> bool:
        return self.imu is None

    def __post_init__(self) -> None:
        aided = (self.baro, self.mag, self.gps, self.mocap)
        if self.imu is None and any(s is not None for s in aided):
            raise ConfigError("a suite with sensors needs an [imu] (the estimator runs on it)")
        if self.imu is not None and self.gps is None and self.mocap is None:
            raise ConfigError("a suite with an [imu] needs [gps] or [mocap] for position")
        if self.imu is not None and self.mocap is None and self.mag is None:
            raise ConfigError("a suite without [mocap] needs a [mag] for heading")


_TABLES = {"suite": None, "home": HomeParams, "imu": ImuParams, "baro": BaroParams,
           "mag": MagParams, "gps": GpsParams, "mocap": MocapParams, "estimator": None}


def _tuples(v: Any) -> Any:
    return tuple(_tuples(x) for x in v) if isinstance(v, list) else v


def parse_suite(name: str, data: dict[str, Any]) -> SensorSuite:
    """A suite from parsed TOML, with errors that name the table and key."""
    unknown = sorted(set(data) - set(_TABLES))
    if unknown:
        raise ConfigError(f"unknown table(s): {', '.join(unknown)} (have: {', '.join(_TABLES)})")
    head = data.get("suite", {})
    if not isinstance(head, dict) or set(head) - {"description", "seed"}:
        raise ConfigError("[suite] takes only description and seed")
    seed = head.get("seed")
    if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int)):
        raise ConfigError("[suite] seed must be an integer")
    parts: dict[str, Any] = {}
    for key, cls in _TABLES.items():
        if cls is None or key not in data:
            continue
        table = data[key]
        if not isinstance(table, dict):
            raise ConfigError(f"[{key}] must be a table")
        try:
            parts[key] = build_dataclass(cls, {k: _tuples(v) for k, v in table.items()},
                                         where=key)
        except ConfigError as exc:
            msg = str(exc)
            raise ConfigError(msg if msg.startswith(f"[{key}]") else f"[{key}] {msg}") from None
    est = data.get("estimator", {})
    if not isinstance(est, dict):
        raise ConfigError("[estimator] must be a table")
    _check_estimator_keys(est)
    return SensorSuite(name=name, description=str(head.get("description", "")), seed=seed,
                       estimator=tuple(sorted((k, _tuples(v)) for k, v in est.items())), **parts)


def _check_estimator_keys(table: dict[str, Any]) -> None:
    from flightcore.estimator import EstimatorParams

    known = {f.name for f in fields(EstimatorParams)}
    unknown = sorted(set(table) - known)
    if unknown:
        raise ConfigError(f"[estimator] unknown key(s): {', '.join(unknown)}")


def load_suite(name_or_path: str, overrides: dict[str, Any] | None = None) -> SensorSuite:
    """``ideal``, a shipped preset (``mocap``, ``gps``) or a path to a suite TOML file.

    ``overrides`` maps table names to keys replacing the file's (a scenario's ``[sensors.gps]``).
    """
    if name_or_path == "ideal":
        if overrides:
            raise ConfigError("the ideal suite has no sensors to override")
        return SensorSuite()
    path = Path(name_or_path)
    if name_or_path.endswith(".toml") or path.exists():
        data, name = read_toml(path), path.stem
    else:
        res = resources.files("sitl").joinpath(f"sensors/presets/{name_or_path}.toml")
        if not res.is_file():
            raise ConfigError(f"unknown sensors {name_or_path!r} "
                              f"(have: {', '.join(PRESETS)}, or a path to a .toml file)")
        data, name = tomllib.loads(res.read_text()), name_or_path
    for table, keys in (overrides or {}).items():
        if not isinstance(keys, dict):
            raise ConfigError(f"sensors {name}: override [{table}] must be a table")
        data[table] = {**data.get(table, {}), **keys}
    try:
        return parse_suite(name, data)
    except ConfigError as exc:
        raise ConfigError(f"sensors {name}: {exc}") from None
