"""The simulated vehicle: dynamics + integrator + ground contact + failure detection."""

from __future__ import annotations

import math
from dataclasses import dataclass
from enum import Enum

from flightcore.params import VehicleParams
from sitl.dynamics import NO_EXO, Rotors, State, make_derivative, rest_state
from sitl.integrators import STEPPERS, Integrator
from sitl.motors import motor_half_and_full_step

ZERO3 = (0.0, 0.0, 0.0)


class ExitStatus(Enum):
    """Why a run ended (``OK`` = it ran to its end)."""

    OK = "ok"
    NAN = "nan"                    # state became NaN/inf
    OVER_TILT = "over-tilt"        # tilt beyond the safety limit (flipped)
    FLY_AWAY = "fly-away"          # too far from the reference
    GROUND_CRASH = "ground-crash"  # hit the ground too fast or too tilted


@dataclass(frozen=True, slots=True)
class SafetyLimits:
    """Thresholds that end a run with a failure status."""

    max_tilt_deg: float = 85.0
    max_error_m: float = 100.0
    crash_speed_m_s: float = 3.0
    crash_tilt_deg: float = 30.0


class Plant:
    """Motors + ``sitl.dynamics.f`` integrated at a fixed step, with ground contact at down = 0.

    The ground is the plane down = 0. On contact the vehicle rests (no velocity, level, no body
    rates, yaw kept) while the rotors cannot lift it; hitting it faster than
    ``limits.crash_speed_m_s`` or more tilted than ``limits.crash_tilt_deg`` is a crash.
    """

    def __init__(self, params: VehicleParams, x0: State | None = None,
                 omega0: Rotors = (0.0, 0.0, 0.0, 0.0), *,
                 integrator: Integrator = Integrator.RK4,
                 limits: SafetyLimits | None = None) -> None:
        self.params = params
        self.x: State = x0 if x0 is not None else rest_state()
        self.omega: Rotors = omega0
        self._deriv = make_derivative(params)
        self.step_fn = STEPPERS[integrator]
        self.limits = limits or SafetyLimits()
        self._cos_max_tilt = math.cos(math.radians(self.limits.max_tilt_deg))
        self._cos_crash_tilt = math.cos(math.radians(self.limits.crash_tilt_deg))
        self.landed = self.x[4] >= 0.0
        self.status = ExitStatus.OK
        # What the ground did over the last step, for the IMU: the mean acceleration it applied
        # (NED) and the mean rate of the rotation it imposed (FRD). Zero in flight.
        self.contact_accel_ned: tuple[float, float, float] = ZERO3
        self.contact_rate_frd: tuple[float, float, float] = ZERO3

    def step(self, cmd: Rotors, w: tuple[float, ...], dt: float) -> ExitStatus:
        """Advance ``dt`` [s] with rotor speed commands ``cmd`` [rad/s] and exogenous ``w``."""
        P = self.params
        w0 = self.omega
        wm, w1 = motor_half_and_full_step(w0, cmd, dt, P)
        du = ((w1[0] - w0[0]) / dt, (w1[1] - w0[1]) / dt, (w1[2] - w0[2]) / dt,
              (w1[3] - w0[3]) / dt)
        x = self.step_fn(self._deriv, self.x, w0, wm, w1, du, w, dt)
        self.omega = w1
        if not math.isfinite(sum(x)):             # NaN/inf anywhere propagates
            self.status = ExitStatus.NAN
            return self.status
        cos_tilt = math.cos(x[6]) * math.cos(x[8])   # cosine of the tilt from level
        if cos_tilt < self._cos_max_tilt:
            self.status = ExitStatus.OVER_TILT
        if x[4] >= 0.0:                          # at or below the ground plane
            if not self.landed and (x[5] > self.limits.crash_speed_m_s
                                    or cos_tilt < self._cos_crash_tilt):
                self.status = ExitStatus.GROUND_CRASH
            az = self._deriv(x, w1, w, du)[5]
            v0 = self.x
            if az >= 0.0:                         # pushed into the ground: rest on it
                # Set level with the yaw kept and the rates stopped: what the gyro integrates
                # over this step is the rotation from the last step's attitude to level.
                self.contact_rate_frd = _rotation_rate(v0[6], v0[8], v0[10], x[10], dt)
                x = (x[0], 0.0, x[2], 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, x[10], 0.0)
                # The ground stopped the vehicle within this step: the mean acceleration it
                # applied beyond carrying the weight (what an accelerometer integrates).
                self.contact_accel_ned = (-v0[1] / dt, -v0[3] / dt, -v0[5] / dt)
            else:                                 # lifting off
                self.contact_rate_frd = ZERO3
                self.contact_accel_ned = (0.0, 0.0, -max(x[5], 0.0) / dt)
                x = (*x[:4], 0.0, min(x[5], 0.0), *x[6:])
            self.landed = az >= 0.0
        else:
            self.landed = False
            self.contact_accel_ned = ZERO3
            self.contact_rate_frd = ZERO3
        self.x = x
        return self.status

    def accel_frd(self, w: tuple[float, ...] = NO_EXO) -> tuple[float, float, float]:
        """What an accelerometer integrating over the last step reads [m/s^2], FRD: the
        specific force plus the ground's push when it stopped the vehicle on that step
        (``contact_accel_ned`` rotated into the body; zero in flight and at rest)."""
        return with_contact_accel(self.x, self.specific_force_frd(w), self.contact_accel_ned)

    def rate_frd(self) -> tuple[float, float, float]:
        """What an ideal gyro reads now [rad/s], FRD: the body rates, plus the rotation the
        ground imposed over the last step (it sets the vehicle level on contact)."""
        return with_contact_rate(self.x, self.contact_rate_frd)

    def specific_force_frd(self, w: tuple[float, ...] = NO_EXO) -> tuple[float, float, float]:
        """What an ideal accelerometer reads now: R^T (a - g z_NED) [m/s^2], FRD."""
        x = self.x
        P = self.params
        if self.landed:                            # the ground carries the weight
            return (0.0, 0.0, -P.gravity_m_s2)
        b, m, c = P.thrust_coeff_n_s2, P.mass_kg, P.linear_drag_n_s_m
        o = self.omega
        thrust = b * (w[9] * o[0] ** 2 + w[10] * o[1] ** 2 + w[11] * o[2] ** 2
                      + w[12] * o[3] ** 2)
        # Non-gravitational force in NED: drag and external force (thrust is along -z_FRD).
        fx = (-c * (x[1] - w[6]) + w[0]) / m
        fy = (-c * (x[3] - w[7]) + w[1]) / m
        fz = (-c * (x[5] - w[8]) + w[2]) / m
        cf, sf = math.cos(x[6]), math.sin(x[6])
        ct, st = math.cos(x[8]), math.sin(x[8])
        cp, sp = math.cos(x[10]), math.sin(x[10])
        # R^T rows are R's columns (R = Rz Ry Rx, body to NED).
        return (ct * cp * fx + ct * sp * fy - st * fz,
                (sf * st * cp - cf * sp) * fx + (sf * st * sp + cf * cp) * fy + sf * ct * fz,
                (cf * st * cp + sf * sp) * fx + (cf * st * sp - sf * cp) * fy + cf * ct * fz
                - thrust / m)


def with_contact_accel(x: State, f: tuple[float, float, float],
                       a: tuple[float, float, float]) -> tuple[float, float, float]:
    """The specific force ``f`` [m/s^2] (FRD) plus the ground's mean acceleration ``a`` (NED)
    rotated into the body of state ``x`` (``Plant.accel_frd``; the compiled plant's too)."""
    if a == ZERO3:
        return f
    cf, sf = math.cos(x[6]), math.sin(x[6])
    ct, st = math.cos(x[8]), math.sin(x[8])
    cp, sp = math.cos(x[10]), math.sin(x[10])
    return (f[0] + ct * cp * a[0] + ct * sp * a[1] - st * a[2],
            f[1] + (sf * st * cp - cf * sp) * a[0] + (sf * st * sp + cf * cp) * a[1]
            + sf * ct * a[2],
            f[2] + (cf * st * cp + sf * sp) * a[0] + (cf * st * sp - sf * cp) * a[1]
            + cf * ct * a[2])


def with_contact_rate(x: State, c: tuple[float, float, float]) -> tuple[float, float, float]:
    """The body rates of ``x`` plus the ground's mean rotation rate ``c`` [rad/s] (FRD)."""
    return (x[7] + c[0], x[9] + c[1], x[11] + c[2])


def _rotation_rate(roll: float, pitch: float, yaw0: float, yaw1: float,
                   dt: float) -> tuple[float, float, float]:
    """Mean body rate [rad/s] of the rotation from ZYX (roll, pitch, yaw0) to (0, 0, yaw1) in
    ``dt`` [s]: log(q0^-1 q1) / dt."""
    from flightcore.estimator.nav import qconj, qmul, quat_to_rotvec
    from flightcore.frames import euler_to_quat

    v = quat_to_rotvec(qmul(qconj(euler_to_quat(roll, pitch, yaw0)),
                            euler_to_quat(0.0, 0.0, yaw1)))
    return (v[0] / dt, v[1] / dt, v[2] / dt)
