"""Losing a rotor in flight: the vehicle's own detector and its three-rotor controller.

    IMU sample + last rotor command  -> RotorFailureMonitor.update -> failed rotor (latched)
    failed rotor                     -> ThreeRotorControl (reduced attitude, yaw given up)
    PositionTarget of the mode       -> ThreeRotorControl.position -> .rotors

The detector (``flightcore.faultdetect``) sees only what the vehicle measures: the IMU model of
the simulator (``SimulatorPort.imu_sample``) and the commands the vehicle sent. On detection the
commander raises PX4's ``fd_motor_failure`` (failsafe action COM_ACT_FAIL_ACT) and control
switches to the three-rotor controller (``flightcore.rotorloss``), which flies the setpoints of
the mode the failsafe selects (Hold, then Land: it lands where it is; RTL: at home; in
OFFBOARD with COM_ACT_FAIL_ACT = 0: the offboard setpoints, then NAV_LAND at the point) and
lands as PX4's navigator does.

While it flies, the attitude failure detector (FD_FAIL_R/P) watches the tilt of the thrust axis
it controls (it swings to ~54 deg while the spin builds up, below FD_FAIL_R/P's 60), not the
Euler roll/pitch of the spinning body (57-77 deg in the recovery transient, which would
terminate); a vehicle that cannot be held on three rotors (two lost) still terminates.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING, NamedTuple

from flightcore.estimator.measurements import ImuSample
from flightcore.faultdetect import DetectorConfig, DetectorMemory, detect_step
from flightcore.frames import euler_to_dcm
from flightcore.params import VehicleParams
from flightcore.rotorloss import (
    FtConfig,
    FtMemory,
    ThreeRotorMixer,
    ft_attitude,
    ft_position,
    relaxed_hover,
)
from flightcore.stages import Estimate, PositionTarget

if TYPE_CHECKING:
    from flightcore.fast.faultdetect import FastDetector

Rotors = tuple[float, float, float, float]
AIRBORNE_S = 0.5               # the detector runs from this long after liftoff on [s]
CONTACT_VZ_M_S = 0.1           # touchdown: commanded descent but no descent ...
CONTACT_LAG_M = 0.15           # ... while the setpoint is this far below ...
CONTACT_HOLD_S = 0.2           # ... for this long: thrust off (PX4: landing thrust limit)
DESCENT_VZ_M_S = 0.25          # a setpoint descending faster than this is a landing descent


class RotorFailureMonitor:
    """The detector's memory, reset while on the ground and for ``AIRBORNE_S`` after liftoff.

    Parameters
    ----------
    model : VehicleParams
        The vehicle's model of itself (inertia, rotor constants, motor lag).
    config : DetectorConfig or None
        Thresholds (default ``DetectorConfig()``).
    fast : bool
        Run the compiled step (``flightcore.fast.faultdetect``, same numbers) instead of
        ``detect_step`` (the vehicle's fast engine).
    """

    def __init__(self, model: VehicleParams, config: DetectorConfig | None = None, *,
                 fast: bool = False) -> None:
        self.model = model
        self.config = config or DetectorConfig()
        self._fast: FastDetector | None = None
        if fast:
            from flightcore.fast.faultdetect import FastDetector
            self._fast = FastDetector(self.config, model)
        self._mem = DetectorMemory()
        self.air_since_s: float | None = None

    @property
    def memory(self) -> DetectorMemory:
        """The detector's memory (``detect_step``'s)."""
        return self._fast.memory if self._fast is not None else self._mem

    @property
    def failed(self) -> int:
        """The rotor declared failed (1..4), 0 for none."""
        return self._fast.failed if self._fast is not None else self._mem.failed

    @property
    def detected_at_s(self) -> float | None:
        return self._fast.detected_at_s if self._fast is not None else self._mem.detected_at_s

    def reset(self) -> None:
        self.reset_memory()
        self.air_since_s = None

    def update(self, sample: ImuSample, rotor_cmd_rad_s: Rotors, in_air: bool) -> int:
        """One sample; returns the rotor newly declared failed now (0 otherwise)."""
        if self.failed:
            return 0
        if not in_air:
            self.reset()
            return 0
        if self.air_since_s is None:
            self.air_since_s = sample.t_s
        if sample.t_s - self.air_since_s < AIRBORNE_S:
            self.reset_memory()
            return 0
        if self._fast is not None:
            return self._fast.step(sample, rotor_cmd_rad_s)
        self._mem = detect_step(sample, rotor_cmd_rad_s, self._mem, self.config, self.model)
        return self._mem.failed

    def reset_memory(self) -> None:
        """Forget the samples (not the time of liftoff)."""
        self._mem = DetectorMemory()
        if self._fast is not None:
            self._fast.reset()


class Touchdown(NamedTuple):
    """Ground-contact memory of the three-rotor landing."""

    since_s: float | None = None
    down: bool = False


class ThreeRotorControl:
    """The three-rotor controller selected on detection of rotor ``failed``.

    Parameters
    ----------
    model : VehicleParams
        Needs ``yaw_damping_nm_s_rad`` > 0 (the spin settles on it).
    failed : int
        The lost rotor 1..4.
    hold_ned_m : tuple
        Where to hold until a position setpoint arrives (the position at detection) [m].
    thrust_per_mass : float or None
        The cascade's adapted thrust/mass (1/kg) at detection, None = 1 / model mass.
    engaged_t_s : float
        Vehicle time of the switch [s].
    """

    def __init__(self, model: VehicleParams, failed: int, hold_ned_m: tuple[float, float, float],
                 thrust_per_mass: float | None = None, config: FtConfig | None = None,
                 engaged_t_s: float = 0.0) -> None:
        self.model = model
        self.engaged_t_s = engaged_t_s
        self.failed = failed
        self.config = config or FtConfig()
        self.eq = relaxed_hover(model, failed, self.config.rho)
        self.mixer = ThreeRotorMixer(model, failed)
        self.hold_ned_m = hold_ned_m
        self.tpm = thrust_per_mass
        self.mem = FtMemory()
        self.f_des_ned: tuple[float, float, float] = (0.0, 0.0, -model.gravity_m_s2)
        self.touch = Touchdown()

    def position(self, target: PositionTarget | None, est: Estimate, t: float, dt: float
                 ) -> None:
        """One position step on the mode's setpoint (axes without a position hold where the
        vehicle is and follow the velocity); None or an attitude target: hold."""
        p, v = est.pos_ned_m, est.vel_ned_m_s
        sp = list(self.hold_ned_m)
        vel = [0.0, 0.0, 0.0]
        if target is not None:
            for i in range(3):
                pos_i = target.pos_ned_m[i] if target.pos_ned_m is not None else math.nan
                vel_i = target.vel_ned_m_s[i] if target.vel_ned_m_s is not None else math.nan
                sp[i] = pos_i if math.isfinite(pos_i) else p[i]
                vel[i] = vel_i if math.isfinite(vel_i) else 0.0
        self.touch = _touchdown(self.touch, t, sp[2] - p[2], vel[2], v[2])
        self.f_des_ned, self.mem = ft_position((sp[0], sp[1], sp[2]), (vel[0], vel[1], vel[2]),
                                               p, v, self.mem, self.config, self.model, dt)

    def rotors(self, est: Estimate, last_rad_s: Rotors) -> Rotors:
        """Rotor speeds for this attitude period [rad/s] (the lost rotor commanded to 0; all
        off once on the ground)."""
        if self.touch.down:
            return (0.0, 0.0, 0.0, 0.0)
        spinning = tuple(0.0 if i == self.failed - 1 else w for i, w in enumerate(last_rad_s))
        thrust, tx, ty = ft_attitude(self.f_des_ned, est.euler_rad, est.rate_frd_rad_s,
                                     (spinning[0], spinning[1], spinning[2], spinning[3]),
                                     self.eq, self.config, self.model, self.tpm)
        u, _ = self.mixer.mix(thrust, tx, ty)
        return u

    def axis_tilt_rad(self, est: Estimate) -> float:
        """Angle of the thrust axis (primary axis n) from the world's up [rad]."""
        R = euler_to_dcm(*est.euler_rad)
        n = self.eq.axis_frd
        down = R[6] * n[0] + R[7] * n[1] + R[8] * n[2]     # (R n) . z_NED
        return math.acos(max(-1.0, min(1.0, down)))


def _touchdown(s: Touchdown, t: float, lag_m: float, vz_sp: float, vz: float) -> Touchdown:
    """On the ground when a landing descent is commanded (the navigator's LAND, RTL's last
    leg), the setpoint has run ``CONTACT_LAG_M`` below the vehicle and it does not descend,
    for ``CONTACT_HOLD_S``. (An offboard landing point: fly there, then NAV_LAND, as PX4's
    land detector needs a commanded descent too.)"""
    if s.down:
        return s
    stuck = vz_sp > DESCENT_VZ_M_S and lag_m > CONTACT_LAG_M and abs(vz) < CONTACT_VZ_M_S
    if not stuck:
        return Touchdown()
    since = t if s.since_s is None else s.since_s
    return Touchdown(since, t - since >= CONTACT_HOLD_S)
