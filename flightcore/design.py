"""Gain design on the hover-linearised model with python-control (imported lazily).

Gains are designed once at start-up or when a weight changes, never inside the loop. The LQR
gains python-control returns are memoised on disk (``flightcore.lqr_cache``): importing
python-control costs seconds of CPU, the design itself ~0.1 s.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from flightcore import lqr_cache
from flightcore.config import ControllerConfig, ControllerKind
from flightcore.errors import ConfigError
from flightcore.linearize import axis_model, integral_axis_model
from flightcore.params import VehicleParams


@dataclass(frozen=True, slots=True)
class Gains:
    """Designed gains of one cascade.

    Attributes
    ----------
    k_x, k_y, k_z : tuple of float
        State-feedback gains u = -K e per axis: (position, velocity) for ``paper`` with u a tilt
        angle [rad] (x, y) or vertical acceleration [m/s^2] (z); (integral, position, velocity)
        with u an acceleration [m/s^2] for ``default``.
    """

    config: ControllerConfig
    k_x: tuple[float, ...]
    k_y: tuple[float, ...]
    k_z: tuple[float, ...]


def lqr(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    """Continuous LQR gain with python-control; ConfigError if the design has no solution.

    A problem solved before by the same python-control, SciPy and NumPy is answered from the
    on-disk memo (bit-identical) without importing python-control.
    """
    k = lqr_cache.key(A, B, Q, R)
    cached = lqr_cache.load(k)
    if cached is not None:
        return cached
    K = _lqr_control(A, B, Q, R)
    lqr_cache.store(k, K)
    return K


def _lqr_control(A: np.ndarray, B: np.ndarray, Q: np.ndarray, R: np.ndarray) -> np.ndarray:
    import control  # lazy: ~4.5 s of CPU on a 2-core machine

    try:
        K, _, _ = control.lqr(A, B, Q, R)
    except Exception as exc:  # python-control raises several types for bad weights
        raise ConfigError(f"LQR design failed: {exc}") from None
    K = np.asarray(K, dtype=float)
    if not np.all(np.isfinite(K)):
        raise ConfigError("LQR design produced non-finite gains")
    return K


def design(config: ControllerConfig, params: VehicleParams) -> Gains:
    """Design the position-loop gains of ``config`` on ``params``' hover model.

    ``paper``: eq. (13) for z (u_z = g - U1/m) and eq. (14) in NED for x (x'' = -g theta) and
    y (y'' = g phi). ``default``: LQI on a triple integrator per axis (acceleration input).
    """
    g = params.gravity_m_s2
    if config.kind is ControllerKind.PAPER:
        models = {"x": axis_model(-g), "y": axis_model(g), "z": axis_model(1.0)}
    else:
        m3 = integral_axis_model()
        models = {"x": m3, "y": m3, "z": m3}
    weights = {"x": (config.lqr_q_x, config.lqr_r_xy), "y": (config.lqr_q_y, config.lqr_r_xy),
               "z": (config.lqr_q_z, config.lqr_r_z)}
    gains = {}
    for axis, (A, B) in models.items():
        q, r = weights[axis]
        K = lqr(A, B, np.diag(q), np.array([[r]]))
        if np.max(np.linalg.eigvals(A - B @ K).real) >= 0.0:
            raise ConfigError(f"LQR design for {axis} is not stabilising (check lqr_q_{axis})")
        gains[axis] = tuple(float(v) for v in K.ravel())
    check_discrete_attitude(config, params)
    return Gains(config, gains["x"], gains["y"], gains["z"])


def check_discrete_attitude(config: ControllerConfig, params: VehicleParams) -> None:
    """Reject attitude gains whose sampled PD loop is unstable at ``attitude_hz``.

    A PD loop on I theta'' = tau sampled at T is stable only if kd*T/I < 2 (the derivative
    pole). This is the condition the paper's gains fail when read as torques.
    """
    T = 1.0 / config.attitude_hz
    for kd, inertia, name in ((config.kd_roll, params.ixx_kg_m2, "kd_roll"),
                              (config.kd_pitch, params.iyy_kg_m2, "kd_pitch"),
                              (config.kd_yaw, params.izz_kg_m2, "kd_yaw")):
        kd_acc = kd / inertia if config.pd_in_torque_units else kd
        if kd_acc * T >= 2.0:
            raise ConfigError(
                f"{name}={kd} gives an unstable sampled attitude loop at {config.attitude_hz} Hz "
                f"(kd*T/I = {kd_acc * T:.2f} >= 2); raise attitude_hz or lower {name}")
    if not all(math.isfinite(v) for v in (config.kp_roll, config.kp_pitch, config.kp_yaw)):
        raise ConfigError("attitude gains must be finite")
