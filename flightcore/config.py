"""Controller configuration: which cascade, its loop rates and its design weights."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace
from enum import Enum
from pathlib import Path
from typing import Any, Self

from flightcore.errors import ConfigError
from flightcore.params import build_dataclass, check_finite, read_config


class ControllerKind(Enum):
    """The two cascades: ``paper`` as published, ``default`` ours."""

    PAPER = "paper"
    DEFAULT = "default"


@dataclass(frozen=True, slots=True)
class ControllerConfig:
    """Loop rates, LQR weights and attitude PD gains of one cascade.

    Attributes
    ----------
    kind : ControllerKind
        Which stage functions run.
    position_hz, attitude_hz : int
        Loop rates [Hz]; each must divide the plant rate.
    lqr_q_x, lqr_q_y, lqr_q_z : tuple of float
        LQR state weights per axis: (position, velocity) for ``paper``; (integral, position,
        velocity) for ``default``.
    lqr_r_xy, lqr_r_z : float
        LQR input weights (input: tilt angle [rad] for paper x/y, acceleration [m/s^2] otherwise).
    kp_roll, kd_roll, kp_pitch, kd_pitch, kp_yaw, kd_yaw : float
        Attitude PD gains on angular acceleration [1/s^2], [1/s] (or torque units, see below).
    pd_in_torque_units : bool
        Read the PD gains as torque gains [N m/rad], [N m s/rad] (the paper's literal eq. 15).
    tilt_max_deg : float
        Largest commanded tilt [deg].
    rate_max_deg_s : float
        Largest body-rate setpoint the attitude error may ask for [deg/s] (PX4
        MC_ROLLRATE_MAX = 220); 0 = no limit (``paper``).
    integral_max_m_s2 : float
        Clamp on the LQI integral contribution [m/s^2] (``default``).
    error_max_m : float
        Clamp on the 3-D position error fed to the loop [m], which bounds the approach speed
        after a large step (PX4 limits its velocity setpoint the same way); the integral only
        runs below it. 0 = no clamp (``paper``).
    integral_band_m : float
        The integral only accumulates while the 3-D position error is below this [m], so a
        large approach does not wind it up (``default``).
    mass_adapt_tau_s : float
        Time constant of the thrust/mass estimate [s]; 0 disables it (``default``).
    accel_feedback_tau_s : float
        Measured-acceleration (INDI-style) outer loop: the accelerometer's acceleration minus
        what the rotors' thrust and the drag model explain is an external acceleration, low-passed
        with this time constant [s] and subtracted from the command (``default``); 0 = off.
    """

    kind: ControllerKind
    position_hz: int
    attitude_hz: int
    lqr_q_x: tuple[float, ...]
    lqr_q_y: tuple[float, ...]
    lqr_q_z: tuple[float, ...]
    lqr_r_xy: float
    lqr_r_z: float
    kp_roll: float
    kd_roll: float
    kp_pitch: float
    kd_pitch: float
    kp_yaw: float
    kd_yaw: float
    pd_in_torque_units: bool
    tilt_max_deg: float
    rate_max_deg_s: float
    integral_max_m_s2: float
    error_max_m: float
    integral_band_m: float
    mass_adapt_tau_s: float
    accel_feedback_tau_s: float = 0.0

    def __post_init__(self) -> None:
        if not isinstance(self.kind, ControllerKind):
            try:
                object.__setattr__(self, "kind", ControllerKind(self.kind))
            except ValueError:
                raise ConfigError(f"controller kind must be one of "
                                  f"{[k.value for k in ControllerKind]}, got {self.kind!r}"
                                  ) from None
        n_q = 2 if self.kind is ControllerKind.PAPER else 3
        for name in ("lqr_q_x", "lqr_q_y", "lqr_q_z"):
            value = getattr(self, name)
            if not isinstance(value, list | tuple) or len(value) != n_q:
                raise ConfigError(f"{name} must be a list of {n_q} weights for "
                                  f"{self.kind.value}, got {value!r}")
            object.__setattr__(self, name, tuple(check_finite(name, v, minimum=0.0)
                                                 for v in value))
        for name in ("position_hz", "attitude_hz"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value <= 0:
                raise ConfigError(f"{name} must be a positive integer, got {value!r}")
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, float | int) and not isinstance(value, bool) \
                    and not f.name.endswith("_hz"):
                check_finite(f.name, value, minimum=0.0)
        for name in ("lqr_r_xy", "lqr_r_z"):
            if getattr(self, name) <= 0.0:
                raise ConfigError(f"{name} must be > 0")
        if not 0.0 < self.tilt_max_deg < 90.0:
            raise ConfigError(f"tilt_max_deg must be in (0, 90), got {self.tilt_max_deg!r}")
        if not isinstance(self.pd_in_torque_units, bool):
            raise ConfigError("pd_in_torque_units must be true or false")

    @property
    def tilt_max_rad(self) -> float:
        return math.radians(self.tilt_max_deg)

    @property
    def rate_max_rad_s(self) -> float:
        return math.radians(self.rate_max_deg_s)

    def with_values(self, **changes: Any) -> Self:
        """Validated copy with some fields changed (used by live parameter changes)."""
        return replace(self, **changes)

    @classmethod
    def from_mapping(cls, table: dict[str, Any], *, where: str) -> Self:
        return build_dataclass(cls, table, where=where)


def load_controller(name: str = "default", path: str | Path | None = None) -> ControllerConfig:
    """Controller ``name`` from ``path`` (default: the shipped ``controllers.toml``)."""
    data, where = read_config(path, "controllers.toml")
    if name not in data:
        raise ConfigError(f"unknown controller {name!r} (have: {', '.join(sorted(data))})")
    try:
        return ControllerConfig.from_mapping(data[name], where=f"{where} [{name}]")
    except ConfigError as exc:
        raise ConfigError(f"{where} [{name}]: {exc}") from None
