"""Lockstep runner: plant and cascade at their fixed rates, as fast as the CPU allows.

Loop order on plant tick k (time t = k / plant_hz):
  1. sense -> estimate: the plant's true state (``ideal`` sensors), or the sensor models feeding
     the estimator every tick (``sitl.sensing``; the cascade then flies on the estimate)
  2. position stage, when k is a multiple of plant_hz / position_hz
  3. attitude stage + mixer, when k is a multiple of plant_hz / attitude_hz
  4. exogenous input (disturbances, wind, failures) at t
  5. plant step t -> t + dt; stop on a failure ExitStatus
  (the log is written at the position rate)
"""

from __future__ import annotations

import math
import time
from enum import Enum

import numpy as np

from flightcore.cascade import Cascade, Rates
from flightcore.config import ControllerConfig
from flightcore.errors import ConfigError
from flightcore.params import VehicleParams
from flightcore.stages import Estimate, PositionTarget
from flightcore.trajectory import Trajectory
from sitl.disturbances import Turbulence, Wind, exogenous
from sitl.dynamics import Rotors, State, hover_rotors, hover_state
from sitl.plant import ExitStatus, Plant, SafetyLimits
from sitl.results import LOG_COLUMNS, RunResult, metrics_of
from sitl.scenario import Scenario
from sitl.sensing import Sensing
from sitl.sensors.params import SensorSuite

DEFAULT_LIMITS = SafetyLimits()
def estimate(x: State, omega: Rotors, sf: tuple[float, float, float]) -> Estimate:
    """Ideal sensing of the plant state, rotor speeds (ESC telemetry) and accelerometer."""
    return Estimate((x[0], x[2], x[4]), (x[1], x[3], x[5]), (x[6], x[8], x[10]),
                    (x[7], x[9], x[11]), sf, omega)


class Engine(Enum):
    """Which implementation runs the loop: compiled kernels or the plain-Python reference."""

    FAST = "fast"
    REFERENCE = "reference"


def resolve_engine(engine: Engine | str) -> Engine:
    """``engine`` as an Engine; FAST falls back to REFERENCE (one warning) without numba."""
    try:
        chosen = Engine(engine)
    except ValueError:
        raise ConfigError(f"engine must be one of {[e.value for e in Engine]}, "
                          f"got {engine!r}") from None
    if chosen is Engine.FAST:
        from flightcore.fast import available

        if not available():
            return Engine.REFERENCE
    return chosen


def fast_supports(config: ControllerConfig) -> bool:
    """Whether the compiled cascade implements ``config`` (not the measured-acceleration loop)."""
    return config.accel_feedback_tau_s == 0.0


def run(scenario: Scenario, config: ControllerConfig, vehicle: VehicleParams, *,
        controller_name: str | None = None, limits: SafetyLimits = DEFAULT_LIMITS,
        trajectory: Trajectory | None = None, sensors: SensorSuite | None = None,
        engine: Engine | str = Engine.REFERENCE) -> RunResult:
    """Fly ``scenario`` with ``config`` in lockstep and return the log and metrics.

    ``sensors`` (default: the scenario's, else ideal) other than ideal runs the sensor models
    and the estimator every tick.
    ``engine`` ``"fast"`` runs the compiled kernels (``sitl.fast``; with sensor models
    ``sitl.fast.sensed``), which give the same trajectory as this plain-Python loop (the
    reference): bit for bit on ideal sensors, to 1e-9 (bit for bit in practice) on sensor
    models; ``wall_time_s`` then includes evaluating the reference trajectory at every position
    tick. The measured-acceleration option (``accel_feedback_tau_s`` > 0) has no compiled path
    yet: it flies this loop.
    """
    suite = sensors if sensors is not None else scenario.sensors
    if fast_supports(config) and resolve_engine(engine) is Engine.FAST:
        if suite.is_ideal:
            from sitl.fast.engine import run_one

            return run_one(scenario, config, vehicle, controller_name=controller_name,
                           limits=limits, trajectory=trajectory)
        from sitl.fast.sensed_engine import run_one_sensed

        return run_one_sensed(scenario, config, vehicle, suite, controller_name=controller_name,
                              limits=limits, trajectory=trajectory)
    rates = Rates(scenario.plant_hz, config.position_hz, config.attitude_hz)
    traj = trajectory or scenario.trajectory()
    cascade = Cascade(config, scenario.vehicle(vehicle))
    plant_params = scenario.plant_params(vehicle)
    x0 = hover_state(plant_params, pos_ned_m=scenario.initial_pos_ned_m)
    plant = Plant(plant_params, x0, hover_rotors(plant_params), limits=limits)
    wind = Wind(scenario.wind_mean_ned_m_s, scenario.turbulence,
                np.random.default_rng(scenario.seed))
    dt = 1.0 / rates.plant_hz
    n_steps = round(scenario.duration_s * rates.plant_hz)
    pos_every, att_every = rates.position_every, rates.attitude_every
    profiles, failures = scenario.disturbances, scenario.rotor_failures
    rows: list[tuple[float, ...]] = []
    u = cascade.rotor_cmd
    w_exo = exogenous(0.0, profiles, wind.sample(dt), failures)
    ref = traj(0.0)
    max_error = limits.max_error_m
    status = ExitStatus.OK
    wall0 = time.perf_counter()
    sat_ticks = 0
    disturbed = bool(profiles or failures or wind.turbulence is not Turbulence.NONE
                     or any(wind.mean_ned_m_s))
    # ---- sense -> estimate seam: None = ideal (true state); else sensor models + estimator ----
    sensing = None if suite.is_ideal else Sensing(suite, plant_params, rates.plant_hz, x0,
                                                  scenario.seed)
    # ---- end of seam setup ----
    for k in range(n_steps):
        t = k * dt
        if sensing is not None:                       # seam: the sensors sample every tick
            sensing.tick(t, plant.x, plant.omega, plant.specific_force_frd(w_exo))
        if k % att_every == 0:
            x = plant.x
            if k % pos_every == 0:
                # The accelerometer feeds only the position stage (thrust/mass estimate).
                est = (estimate(x, plant.omega, plant.specific_force_frd(w_exo))
                       if sensing is None else sensing.estimate(plant.omega))  # seam
                ref = traj(t)
                cascade.position_step(PositionTarget.from_ref(ref), est, t)
                a = cascade.att_target
                rp = ref.pos_ned_m
                rows.append((t, x[0], x[2], x[4], x[1], x[3], x[5], x[6], x[8], x[10], x[7],
                             x[9], x[11], rp[0], rp[1], rp[2], ref.yaw_rad, *_euler(a.q_ned_frd),
                             a.thrust_n, *plant.omega, float(cascade.saturated)))
                if math.dist((x[0], x[2], x[4]), rp) > max_error:
                    status = ExitStatus.FLY_AWAY
                    break
            else:
                est = (estimate(x, plant.omega, (0.0, 0.0, 0.0))
                       if sensing is None else sensing.estimate(plant.omega))  # seam
            u = cascade.attitude_step(est, t)
            sat_ticks += cascade.saturated
        if disturbed:
            w_exo = exogenous(t, profiles, wind.sample(dt), failures)
        status = plant.step(u, w_exo, dt)
        if status is not ExitStatus.OK:
            break
    wall = time.perf_counter() - wall0
    log = np.array(rows, dtype=float).reshape(-1, len(LOG_COLUMNS))
    sim_time = (k + 1) * dt if n_steps else 0.0
    return RunResult(scenario.name, controller_name or config.kind.value, log,
                     metrics_of(log, scenario, status, sim_time, wall, pos_every * dt,
                              sat_ticks * att_every * dt), suite.name,
                     None if sensing is None else sensing.metrics(scenario.metrics_from_s),
                     None if sensing is None else sensing.log())


def _euler(q: tuple[float, float, float, float] | None) -> tuple[float, float, float]:
    if q is None:
        return (math.nan, math.nan, math.nan)
    from flightcore.frames import quat_to_euler
    return quat_to_euler(q)
