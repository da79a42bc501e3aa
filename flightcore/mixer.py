"""Mixer: invert eq. (4) from (thrust, roll/pitch/yaw torque) to rotor speeds, with saturation.

Priority when the rotors cannot deliver the wrench, as PX4's allocator with air mode off
(MC_AIRMODE 0, ``ControlAllocationSequentialDesaturation::mixAirmodeDisabled``): roll/pitch
torque first, for which the collective thrust may be lowered but never raised; roll/pitch
scaled down together when lowering it is not enough; yaw torque in the room that is left.
Raising the collective to make room for a torque (air mode) turns every saturated tilt into a
climb: at T/W 4.9 the middle of the rotors' range is 2.4 g.
"""

from __future__ import annotations

import math

from flightcore.params import VehicleParams

# s_i = Omega_i^2 = A/4 + CX_i X + CY_i Y + CZ_i Z with A = T/b, X = tau_x/(l b), Y = tau_y/(l b),
# Z = tau_z/d (eq. 4: rotor 1 aft, 2 right, 3 front, 4 left).
_CX = (0.0, -0.5, 0.0, 0.5)
_CY = (-0.5, 0.0, 0.5, 0.0)
_CZ = (-0.25, 0.25, -0.25, 0.25)


def mix(thrust_n: float, torque_frd_nm: tuple[float, float, float], params: VehicleParams,
        ) -> tuple[tuple[float, float, float, float], bool]:
    """Rotor speed commands [rad/s] for a wrench, and whether it had to be saturated.

    Parameters
    ----------
    thrust_n : float
        Collective thrust U1 along -z_FRD [N].
    torque_frd_nm : tuple of 3 float
        Body torques (roll, pitch, yaw) [N m].
    params : VehicleParams
        The controller's model (b, d, l, rotor limits).
    """
    b, d, arm = params.thrust_coeff_n_s2, params.drag_coeff_nm_s2, params.arm_length_m
    lo, hi = params.omega_min_rad_s ** 2, params.omega_max_rad_s ** 2
    a4 = thrust_n / b / 4.0
    X = torque_frd_nm[0] / (arm * b)
    Y = torque_frd_nm[1] / (arm * b)
    Z = torque_frd_nm[2] / d
    z4 = 0.25 * Z
    s1, s2, s3, s4 = a4 - 0.5 * Y - z4, a4 - 0.5 * X + z4, a4 + 0.5 * Y - z4, a4 + 0.5 * X + z4
    if lo <= s1 <= hi and lo <= s2 <= hi and lo <= s3 <= hi and lo <= s4 <= hi:
        return (math.sqrt(s1), math.sqrt(s2), math.sqrt(s3), math.sqrt(s4)), False
    diff = [cx * X + cy * Y for cx, cy in zip(_CX, _CY, strict=True)]

    # 1. Roll/pitch: the largest share k <= 1 of the differential that fits between the limits
    #    with a collective no higher than commanded (the differential sums to zero: dmin <= 0).
    dmin, dmax = min(diff), max(diff)
    k = 1.0
    if dmax - dmin > hi - lo:
        k = (hi - lo) / (dmax - dmin)
    if dmin < 0.0 and a4 + k * dmin < lo:
        k = min(k, max(0.0, (a4 - lo) / -dmin))
    a4 = min(a4, hi - k * dmax)                     # 2. lower the collective to fit the top
    diff = [k * di for di in diff]
    # 3. Yaw: shrink Z towards 0 (never past it) until every rotor fits, if that is possible.
    z_lo, z_hi = -math.inf, math.inf
    for di, cz in zip(diff, _CZ, strict=True):
        base = a4 + di
        bounds = sorted(((lo - base) / cz, (hi - base) / cz))
        z_lo, z_hi = max(z_lo, bounds[0]), min(z_hi, bounds[1])
    Z = min(max(Z, z_lo), z_hi) if z_lo <= 0.0 <= z_hi else 0.0
    diff = [di + cz * Z for di, cz in zip(diff, _CZ, strict=True)]
    s = [min(max(a4 + di, lo), hi) for di in diff]
    return _sqrt4(s), True


def _sqrt4(s: list[float]) -> tuple[float, float, float, float]:
    return (math.sqrt(max(s[0], 0.0)), math.sqrt(max(s[1], 0.0)),
            math.sqrt(max(s[2], 0.0)), math.sqrt(max(s[3], 0.0)))
