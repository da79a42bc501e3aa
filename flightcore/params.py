"""Vehicle parameters: frozen dataclasses loaded from TOML with strict validation.

All values are SI. The shipped Hummingbird set (``data/hummingbird.toml``) is the paper's
table 1 plus rotor constants from ETH ASL RotorS, each with its source in the file.
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, fields, replace
from importlib import resources
from pathlib import Path
from typing import Any, Self, TypeVar

from flightcore.errors import ConfigError

__all__ = ["ConfigError", "VehicleParams", "load_vehicle"]

T = TypeVar("T")


@dataclass(frozen=True, slots=True)
class VehicleParams:
    """Rigid-body, rotor and motor parameters of a '+' quadrotor (eq. 1/4 of the paper).

    Rotor layout follows eq. (4) read in FRD: rotor 1 aft, 2 right, 3 front, 4 left; rotors 1/3
    spin clockwise seen from above (spin vector +z_FRD), 2/4 counter-clockwise.

    Attributes
    ----------
    mass_kg : float
        Vehicle mass m [kg].
    gravity_m_s2 : float
        Gravitational acceleration g [m/s^2], +down in NED.
    arm_length_m : float
        Rotor arm length l [m].
    rotor_inertia_kg_m2 : float
        Rotor inertia I_r about its spin axis [kg m^2].
    ixx_kg_m2, iyy_kg_m2, izz_kg_m2 : float
        Principal body inertias about FRD x, y, z [kg m^2].
    thrust_coeff_n_s2 : float
        b: rotor thrust = b * Omega^2 [N/(rad/s)^2].
    drag_coeff_nm_s2 : float
        d: rotor reaction torque = d * Omega^2 [N m/(rad/s)^2].
    omega_min_rad_s, omega_max_rad_s : float
        Rotor speed limits [rad/s].
    motor_tau_up_s, motor_tau_down_s : float
        First-order motor lag time constants when speeding up / slowing down [s].
    linear_drag_n_s_m : float
        Airframe drag F = -c (v - v_wind) [N/(m/s)]; 0 reproduces the paper's drag-free model.
    yaw_damping_nm_s_rad : float
        Aerodynamic yaw damping gamma: yaw torque -gamma r [N m/(rad/s)] (Mueller & D'Andrea
        2014's model); 0 (the default) is the paper's undamped yaw.
    """

    name: str
    mass_kg: float
    gravity_m_s2: float
    arm_length_m: float
    rotor_inertia_kg_m2: float
    ixx_kg_m2: float
    iyy_kg_m2: float
    izz_kg_m2: float
    thrust_coeff_n_s2: float
    drag_coeff_nm_s2: float
    omega_min_rad_s: float
    omega_max_rad_s: float
    motor_tau_up_s: float
    motor_tau_down_s: float
    linear_drag_n_s_m: float
    yaw_damping_nm_s_rad: float = 0.0

    def __post_init__(self) -> None:
        for f in fields(self):
            if f.name == "name":
                continue
            value = getattr(self, f.name)
            check_finite(f"vehicle.{f.name}", value, minimum=0.0)
        for key in ("mass_kg", "gravity_m_s2", "arm_length_m", "ixx_kg_m2", "iyy_kg_m2",
                    "izz_kg_m2", "thrust_coeff_n_s2", "omega_max_rad_s",
                    "motor_tau_up_s", "motor_tau_down_s"):
            if getattr(self, key) <= 0.0:
                raise ConfigError(f"vehicle.{key} must be > 0, got {getattr(self, key)!r}")
        if self.omega_min_rad_s >= self.omega_max_rad_s:
            raise ConfigError("vehicle.omega_min_rad_s must be below vehicle.omega_max_rad_s")

    @property
    def hover_omega_rad_s(self) -> float:
        """Rotor speed at which four rotors carry the weight [rad/s]."""
        return math.sqrt(self.mass_kg * self.gravity_m_s2 / (4.0 * self.thrust_coeff_n_s2))

    @property
    def max_thrust_n(self) -> float:
        """Total thrust with all rotors at omega_max [N]."""
        return 4.0 * self.thrust_coeff_n_s2 * self.omega_max_rad_s**2

    def scaled(self, *, mass: float = 1.0, inertia: float = 1.0, thrust_coeff: float = 1.0,
               drag_coeff: float = 1.0) -> Self:
        """Copy with mass, inertias (including I_r), b and d multiplied by the given factors."""
        return replace(
            self,
            mass_kg=self.mass_kg * mass,
            ixx_kg_m2=self.ixx_kg_m2 * inertia,
            iyy_kg_m2=self.iyy_kg_m2 * inertia,
            izz_kg_m2=self.izz_kg_m2 * inertia,
            rotor_inertia_kg_m2=self.rotor_inertia_kg_m2 * inertia,
            thrust_coeff_n_s2=self.thrust_coeff_n_s2 * thrust_coeff,
            drag_coeff_nm_s2=self.drag_coeff_nm_s2 * drag_coeff,
        )

    @classmethod
    def from_mapping(cls, table: dict[str, Any], *, where: str = "vehicle") -> Self:
        """Build from a TOML table, rejecting unknown and missing keys with one clear message."""
        return build_dataclass(cls, table, where=where)


def check_finite(name: str, value: object, *, minimum: float | None = None) -> float:
    """Return ``value`` as float or raise ConfigError naming ``name`` (NaN, inf, non-number)."""
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ConfigError(f"{name} must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ConfigError(f"{name} must be finite, got {value!r}")
    if minimum is not None and value < minimum:
        raise ConfigError(f"{name} must be >= {minimum}, got {value!r}")
    return float(value)


def build_dataclass(cls: type[T], table: dict[str, Any], *, where: str) -> T:
    """Instantiate dataclass ``cls`` from ``table`` with unknown/missing-key checks."""
    if not isinstance(table, dict):
        raise ConfigError(f"[{where}] must be a table")
    names = {f.name for f in fields(cls)}  # type: ignore[arg-type]
    unknown = sorted(set(table) - names)
    if unknown:
        raise ConfigError(f"[{where}] unknown key(s): {', '.join(unknown)}")
    required = {f.name for f in fields(cls)  # type: ignore[arg-type]
                if f.default is f.default_factory}  # both MISSING
    missing = sorted(required - set(table))
    if missing:
        raise ConfigError(f"[{where}] missing key(s): {', '.join(missing)}")
    try:
        return cls(**table)
    except TypeError as exc:
        raise ConfigError(f"[{where}] {exc}") from None


def read_toml(path: str | Path) -> dict[str, Any]:
    """Parse a TOML file, turning I/O and syntax errors into one-line ConfigErrors."""
    p = Path(path)
    try:
        with p.open("rb") as fh:
            return tomllib.load(fh)
    except FileNotFoundError:
        raise ConfigError(f"{p}: no such file") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"{p}: invalid TOML: {exc}") from None
    except OSError as exc:
        raise ConfigError(f"{p}: {exc.strerror}") from None


def read_config(path: str | Path | None, shipped: str) -> tuple[dict[str, Any], str]:
    """TOML from ``path``, or the package's ``flightcore/data/<shipped>`` when ``path`` is None;
    with the name to use in error messages."""
    if path is None:
        raw = resources.files("flightcore").joinpath(f"data/{shipped}").read_bytes()
        return tomllib.loads(raw.decode()), shipped
    return read_toml(path), str(path)


def load_vehicle(path: str | Path | None = None) -> VehicleParams:
    """Load vehicle parameters from ``path`` (default: the shipped Hummingbird)."""
    data, where = read_config(path, "hummingbird.toml")
    unknown = sorted(set(data) - {"vehicle"})
    if unknown:
        raise ConfigError(f"{where}: unknown table(s): {', '.join(unknown)}")
    if "vehicle" not in data:
        raise ConfigError(f"{where}: missing [vehicle] table")
    try:
        return VehicleParams.from_mapping(data["vehicle"])
    except ConfigError as exc:
        raise ConfigError(f"{where}: {exc}") from None
