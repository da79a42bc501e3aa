"""Lockstep flights with a rotor failure: detection from the IMU, three-rotor recovery, landing.

Loop order on plant tick k (t = k / plant_hz), as ``sitl.runner`` plus the detector:
  1. IMU sample (seeded noise and bias) -> rotor-failure detector (with the last rotor commands)
  2. before detection: the nominal cascade; after: ``flightcore.rotorloss`` (position at the
     position rate, reduced attitude + three-rotor mixer at the attitude rate), with the phases
     HOLD (settle over the landing point) -> DESCEND (PX4's land speeds) -> motors off on touchdown
  3. plant step with the exogenous input (the failure is only there)

``recover=False`` flies the same case with the nominal cascade only (what happens without it).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

import numpy as np

from flightcore.cascade import Cascade, Rates
from flightcore.config import ControllerConfig
from flightcore.faultdetect import DetectorConfig, DetectorMemory, detect_step
from flightcore.params import VehicleParams
from flightcore.rotorloss import (
    FtConfig,
    FtMemory,
    ThreeRotorMixer,
    ft_attitude,
    ft_position,
    relaxed_hover,
)
from flightcore.stages import PositionTarget
from flightcore.trajectory import Line, Trajectory
from sitl.disturbances import Wind, exogenous
from sitl.dynamics import hover_rotors, hover_state
from sitl.plant import ExitStatus, Plant
from sitl.runner import estimate
from sitl.scenario import Scenario
from sitl.sensors import load_suite
from sitl.sensors.models import IMU_NORMALS, imu_init, imu_sample
from sitl.sensors.noise import GaussianBlocks
from sitl.sensors.params import ImuParams


class LandAt(Enum):
    """Where the vehicle lands after a rotor failure."""

    HERE = "here"          # the position at detection
    HOME = "home"          # the scenario's initial position
    POINT = "point"        # an offboard setpoint (``land_point_ne_m``)


@dataclass(frozen=True, slots=True)
class RecoveryResult:
    """One flight's outcome.

    ``detect_delay_s`` is None when nothing was detected; ``false_detection`` is a detection
    before the fault (or with none). ``landing_error_m`` is the horizontal distance from the
    landing point at touchdown; ``touchdown_speed_m_s`` the descent rate at contact.
    """

    status: str
    failed_rotor: int
    detected_rotor: int
    detect_delay_s: float | None
    false_detection: bool
    landed: bool
    landing_error_m: float
    touchdown_speed_m_s: float
    max_tilt_deg: float
    sim_time_s: float

    @property
    def success(self) -> bool:
        """Landed upright (no crash), within 1 m of the point, at <= 2 m/s, detected in 0.2 s."""
        return (self.landed and self.status == ExitStatus.OK.value
                and self.landing_error_m <= 1.0 and self.touchdown_speed_m_s <= 2.0
                and self.detect_delay_s is not None and self.detect_delay_s <= 0.2
                and not self.false_detection)


FAST_LINE = Line((0.0, 0.0, -2.0), (40.0, 0.0, -2.0), 15.0)
"""Minimum-jerk line with a 5 m/s peak (1.875 x 40 m / 15 s) at 7.5 s."""

LAND_SPEED_M_S = 0.7        # PX4 MPC_LAND_SPEED default
LAND_SPEED_LOW_M_S = 0.4    # below LAND_ALT2_M (PX4 MPC_LAND_ALT2 ramps to MPC_LAND_CRWL-ish)
LAND_ALT2_M = 1.0
HOLD_S = 1.5
AIRBORNE_S = 0.5            # the detector waits this long after liftoff (ground contact)


def fly(scenario: Scenario, config: ControllerConfig, vehicle: VehicleParams, *,
        trajectory: Trajectory | None = None, recover: bool = True,
        land_at: LandAt = LandAt.HERE, land_point_ne_m: tuple[float, float] = (0.0, 0.0),
        ft: FtConfig | None = None, detector: DetectorConfig | None = None,
        imu_params: ImuParams | None = None, seed: int = 0, max_s: float = 30.0) -> RecoveryResult:
    """Fly ``scenario`` (its ``rotor_failure`` entries are the fault) to touchdown or ``max_s``.

    The detector sees the IMU model of ``sitl.sensors`` (default: the ``gps`` preset's
    consumer-grade IMU, PX4 SITL noise levels, turn-on bias and bias random walk), seeded.
    """
    ft = ft or FtConfig()
    det_cfg = detector or DetectorConfig()
    imu_p = imu_params or _default_imu()
    model = scenario.vehicle(vehicle)
    rates = Rates(scenario.plant_hz, config.position_hz, config.attitude_hz)
    traj = trajectory or scenario.trajectory()
    cascade = Cascade(config, model)
    pp = scenario.plant_params(vehicle)
    plant = Plant(pp, hover_state(pp, pos_ned_m=scenario.initial_pos_ned_m), hover_rotors(pp))
    rng = np.random.default_rng(seed)
    imu_state, normals = imu_init(imu_p, rng), GaussianBlocks(rng, IMU_NORMALS)
    hover_speed = model.hover_omega_rad_s
    wind = Wind(scenario.wind_mean_ned_m_s, scenario.turbulence,
                np.random.default_rng(scenario.seed + seed))
    dt = 1.0 / rates.plant_hz
    pos_every, att_every = rates.position_every, rates.attitude_every
    if imu_p.rate_hz != rates.plant_hz:
        raise ValueError(f"IMU rate {imu_p.rate_hz} Hz must equal plant_hz {rates.plant_hz}")
    fault = scenario.rotor_failures[0] if scenario.rotor_failures else None
    det = DetectorMemory()
    u = hover_rotors(model)
    w_exo = exogenous(0.0, scenario.disturbances, wind.sample(dt), scenario.rotor_failures)
    mixer = eq = None
    ft_mem = FtMemory()
    f_des = (0.0, 0.0, -model.gravity_m_s2)
    land = (0.0, 0.0)
    hold_alt = 0.0
    descending = False
    air_since: float | None = None
    tpm: float | None = None
    t_switch = 0.0
    status = ExitStatus.OK
    max_tilt = 0.0
    touchdown_speed, landed, land_err = math.nan, False, math.nan
    n_steps = round(max_s * rates.plant_hz)
    k = 0
    for k in range(n_steps):
        t = k * dt
        x = plant.x
        # 1. IMU + detector (measured signals and own commands only).
        sf = plant.specific_force_frd(w_exo)
        imu, imu_state = imu_sample(imu_p, imu_state, t, (x[7], x[9], x[11]), sf, plant.omega,
                                    hover_speed, normals.next())
        # The land detector's view: the detector runs from AIRBORNE_S after liftoff on.
        air_since = None if plant.landed else (t if air_since is None else air_since)
        if air_since is None or t - air_since < AIRBORNE_S:
            det = DetectorMemory()
        elif not det.failed:
            det = detect_step(imu, u, det, det_cfg, model)
            if det.failed and recover:
                eq = relaxed_hover(model, det.failed, ft.rho)
                mixer = ThreeRotorMixer(model, det.failed)
                p0 = (x[0], x[2])
                land = {LandAt.HERE: p0, LandAt.HOME: scenario.initial_pos_ned_m[:2],
                        LandAt.POINT: land_point_ne_m}[land_at]
                hold_alt, t_switch, descending = x[4], t, False
                ft_mem = FtMemory()
                tpm = cascade.memory.thrust_per_mass      # adapted in nominal flight
        # 2. control.
        if mixer is None or eq is None:
            if k % att_every == 0:
                est = estimate(x, plant.omega, sf if k % pos_every == 0 else (0.0, 0.0, 0.0))
                if k % pos_every == 0:
                    cascade.position_step(PositionTarget.from_ref(traj(t)), est, t)
                u = cascade.attitude_step(est, t)
        elif k % att_every == 0:
            if k % pos_every == 0:
                descending = descending or _over_point(t - t_switch, x, land)
                sp_d, vel_d = (x[4], _land_speed(x[4])) if descending else (hold_alt, 0.0)
                f_des, ft_mem = ft_position((land[0], land[1], sp_d), (0.0, 0.0, vel_d),
                                            (x[0], x[2], x[4]), (x[1], x[3], x[5]), ft_mem, ft,
                                            model, pos_every * dt)
            thrust, tx, ty = ft_attitude(f_des, (x[6], x[8], x[10]), (x[7], x[9], x[11]),
                                         plant.omega, eq, ft, model, tpm)
            u, _ = mixer.mix(thrust, tx, ty)
        # 3. plant.
        w_exo = exogenous(t, scenario.disturbances, wind.sample(dt), scenario.rotor_failures)
        vz_before = x[5]
        status = plant.step(u, w_exo, dt)
        max_tilt = max(max_tilt, math.degrees(math.acos(min(1.0, math.cos(plant.x[6])
                                                            * math.cos(plant.x[8])))))
        if status is not ExitStatus.OK:
            break
        if plant.x[4] >= 0.0 and math.isnan(touchdown_speed) and t > 0.5:
            touchdown_speed = vz_before                  # first contact
        if plant.landed and t > 0.5 and (mixer is not None or fault is not None):
            landed = True
            land_err = math.hypot(plant.x[0] - land[0], plant.x[2] - land[1])
            break
    t_fault = fault.t_s if fault else math.inf
    t_det = det.detected_at_s
    delay = t_det - t_fault if t_det is not None and t_det >= t_fault else None
    return RecoveryResult(
        status=status.value, failed_rotor=fault.rotor if fault else 0,
        detected_rotor=det.failed, detect_delay_s=delay,
        false_detection=t_det is not None and (t_det < t_fault or det.failed != (
            fault.rotor if fault else 0)),
        landed=landed, landing_error_m=land_err, touchdown_speed_m_s=touchdown_speed,
        max_tilt_deg=max_tilt, sim_time_s=(k + 1) * dt)


def _over_point(t_since_s: float, x: tuple[float, ...], land: tuple[float, float]) -> bool:
    """HOLD ends after ``HOLD_S`` once over the landing point (0.3 m) and slow (0.3 m/s)."""
    return (t_since_s >= HOLD_S and math.hypot(x[0] - land[0], x[2] - land[1]) < 0.3
            and math.hypot(x[1], x[3]) < 0.3)


def _land_speed(down_m: float) -> float:
    """Descent rate [m/s]: PX4's MPC_LAND_SPEED, slower below ``LAND_ALT2_M``."""
    return LAND_SPEED_M_S if down_m < -LAND_ALT2_M else LAND_SPEED_LOW_M_S


def _default_imu() -> ImuParams:
    imu = load_suite("gps").imu
    assert imu is not None
    return imu
