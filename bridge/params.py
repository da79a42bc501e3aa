"""The parameter table: PX4-named vehicle settings plus the controller's gains and weights.

Values are held as Python floats/ints; PARAM_VALUE carries REAL32 values as float and INT32
values bytewise (MAV_PROTOCOL_CAPABILITY_PARAM_ENCODE_BYTEWISE), as PX4 does.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass
from enum import Enum, IntEnum

from flightcore.config import ControllerConfig, ControllerKind
from flightcore.params import VehicleParams


class ParamType(IntEnum):
    """MAV_PARAM_TYPE values used here."""

    INT32 = 6
    REAL32 = 9


class Apply(Enum):
    """What a change does: stored only, or a controller field (redesign)."""

    STORE = "store"
    CONTROLLER = "controller"


@dataclass(frozen=True, slots=True)
class ParamDef:
    """One parameter: MAVLink name (<= 16 chars), type, default, bounds and effect."""

    name: str
    ptype: ParamType
    default: float
    minimum: float
    maximum: float
    apply: Apply = Apply.STORE
    field: str = ""            # ControllerConfig field (tuple fields: "name[i]")
    description: str = ""


VEHICLE_PARAMS: tuple[ParamDef, ...] = (
    ParamDef("MIS_TAKEOFF_ALT", ParamType.REAL32, 2.5, 0.0, 100.0,
             description="takeoff altitude above home [m]"),
    ParamDef("RTL_RETURN_ALT", ParamType.REAL32, 60.0, 0.0, 150.0,
             description="RTL return altitude above home [m] (PX4 default 60)"),
    ParamDef("RTL_DESCEND_ALT", ParamType.REAL32, 30.0, 0.0, 100.0,
             description="RTL: altitude above home from which it lands [m]"),
    ParamDef("COM_OF_LOSS_T", ParamType.REAL32, 1.0, 0.0, 60.0,
             description="offboard setpoint loss timeout [s]"),
    ParamDef("COM_OBL_RC_ACT", ParamType.INT32, 0, 0, 7,
             description="offboard loss: 0 Position, 1 Altitude, 2 Stabilized (no RC here:"
             " NAV_RCL_ACT), 3 Return, 4 Land, 5 Hold, 6 Terminate, 7 Disarm"),
    ParamDef("COM_DISARM_LAND", ParamType.REAL32, 2.0, -1.0, 20.0,
             description="auto-disarm after landing [s] (<0 off)"),
    ParamDef("COM_DISARM_PRFLT", ParamType.REAL32, 10.0, -1.0, 30.0,
             description="auto-disarm when armed without takeoff [s] (<0 off)"),
    ParamDef("MPC_TKO_SPEED", ParamType.REAL32, 1.5, 0.1, 5.0,
             description="takeoff climb rate [m/s]"),
    ParamDef("MPC_Z_V_AUTO_UP", ParamType.REAL32, 3.0, 0.1, 8.0,
             description="auto climb rate [m/s]"),
    ParamDef("MPC_Z_V_AUTO_DN", ParamType.REAL32, 1.5, 0.1, 4.0,
             description="auto descent rate [m/s]"),
    ParamDef("MPC_LAND_SPEED", ParamType.REAL32, 0.7, 0.1, 3.0,
             description="landing descent rate [m/s]"),
    ParamDef("MPC_XY_CRUISE", ParamType.REAL32, 5.0, 0.1, 20.0,
             description="auto horizontal speed [m/s]"),
    ParamDef("MPC_ACC_HOR", ParamType.REAL32, 3.0, 0.5, 15.0,
             description="auto horizontal acceleration [m/s^2]"),
    ParamDef("MPC_JERK_MAX", ParamType.REAL32, 8.0, 0.5, 500.0,
             description="jerk limit of velocity setpoints (offboard velocity shaping) [m/s^3]"),
    ParamDef("NAV_ACC_RAD", ParamType.REAL32, 2.0, 0.05, 200.0,
             description="mission acceptance radius when the item gives none [m]"),
    ParamDef("MAV_SYS_ID", ParamType.INT32, 1, 1, 250, description="system id (read-only)"),
    ParamDef("SYS_AUTOSTART", ParamType.INT32, 10016, 0, 9999999,
             description="airframe (PX4 SITL iris)"),
)

def airframe_params(airframe: VehicleParams) -> tuple[ParamDef, ...]:
    """Parameters PX4 derives from the airframe: MPC_THR_HOVER = hover thrust / full
    collective thrust (PX4's normalised thrust, the SET_ATTITUDE_TARGET thrust that hovers)."""
    hover = airframe.mass_kg * airframe.gravity_m_s2 / airframe.max_thrust_n
    return (ParamDef("MPC_THR_HOVER", ParamType.REAL32, hover, min(0.1, hover),
                     max(0.8, hover), description="hover thrust, normalised (1 = full thrust)"),)

# PX4's failsafe, battery, geofence and failure-detector parameters (names and defaults from
# commander_params.yaml, lib/battery, navigator geofence_params, failure_detector_params.c).
FAILSAFE_PARAMS: tuple[ParamDef, ...] = (
    ParamDef("COM_FAIL_ACT_T", ParamType.REAL32, 5.0, 0.0, 25.0,
             description="Hold this long before a failsafe's action [s] (0 off)"),
    ParamDef("COM_SPOOLUP_TIME", ParamType.REAL32, 1.0, 0.0, 30.0,
             description="arming to takeoff allowed [s]; failures within it + 3 s disarm"),
    ParamDef("NAV_DLL_ACT", ParamType.INT32, 0, 0, 6,
             description="GCS link loss: 0 off, 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm"),
    ParamDef("COM_DL_LOSS_T", ParamType.INT32, 10, 5, 300,
             description="no GCS HEARTBEAT this long = link lost [s]"),
    ParamDef("COM_DLL_EXCEPT", ParamType.INT32, 0, 0, 31,
             description="GCS loss ignored in: bit 0 Mission, 1 auto modes, 2 Offboard"),
    ParamDef("NAV_RCL_ACT", ParamType.INT32, 2, 1, 7,
             description="manual control loss: 1 Hold, 2 Return, 3 Land, 5 Terminate, 6 Disarm"
             " (the fallback of Position/Altitude/Stabilized without RC)"),
    ParamDef("GF_ACTION", ParamType.INT32, 2, 0, 5,
             description="geofence breach: 0 none, 1 warn, 2 Hold, 3 Return, 4 Terminate, 5 Land"),
    ParamDef("GF_MAX_HOR_DIST", ParamType.REAL32, 0.0, 0.0, 10000.0,
             description="max horizontal distance from home [m] (0 off)"),
    ParamDef("GF_MAX_VER_DIST", ParamType.REAL32, 0.0, 0.0, 10000.0,
             description="max altitude above home [m] (0 off)"),
    ParamDef("COM_LOW_BAT_ACT", ParamType.INT32, 0, 0, 3,
             description="battery: 0 warn, 2 Land, 3 Return at critical / Land at emergency"),
    ParamDef("BAT_LOW_THR", ParamType.REAL32, 0.15, 0.12, 0.5,
             description="low battery warning below this charge [0-1]"),
    ParamDef("BAT_CRIT_THR", ParamType.REAL32, 0.07, 0.05, 0.25,
             description="critical battery below this charge [0-1]"),
    ParamDef("BAT_EMERGEN_THR", ParamType.REAL32, 0.05, 0.03, 0.1,
             description="emergency battery below this charge [0-1]"),
    ParamDef("BAT1_CAPACITY", ParamType.REAL32, 2100.0, 1.0, 100000.0,
             description="pack capacity [mAh]; here it also resizes the simulated pack at its"
             " present state of charge"),
    ParamDef("BAT1_N_CELLS", ParamType.INT32, 3, 1, 16, description="cells in series"),
    ParamDef("FD_FAIL_R", ParamType.INT32, 60, 0, 180,
             description="attitude failure: max roll [deg] (0 off)"),
    ParamDef("FD_FAIL_P", ParamType.INT32, 60, 0, 180,
             description="attitude failure: max pitch [deg] (0 off)"),
    ParamDef("FD_FAIL_R_TTRI", ParamType.REAL32, 0.3, 0.02, 5.0,
             description="roll beyond FD_FAIL_R this long = failure [s]"),
    ParamDef("FD_FAIL_P_TTRI", ParamType.REAL32, 0.3, 0.02, 5.0,
             description="pitch beyond FD_FAIL_P this long = failure [s]"),
    ParamDef("CBRK_FLIGHTTERM", ParamType.INT32, 121212, 0, 121212,
             description="121212 = flight termination disabled (attitude failure only warns)"),
    ParamDef("SYS_FAILURE_EN", ParamType.INT32, 0, 0, 1,
             description="allow MAV_CMD_INJECT_FAILURE"),
    ParamDef("COM_ACT_FAIL_ACT", ParamType.INT32, 2, 0, 4,
             description="motor failure: 0 warn, 1 Hold, 2 Land, 3 Return, 4 Terminate"
             " (PX4 default 0; here 2: on three rotors, land)"),
    ParamDef("LNDMC_TRIG_TIME", ParamType.REAL32, 1.0, 0.1, 10.0,
             description="land detector: each of its three stages holds a third of this [s]"),
    ParamDef("LNDMC_Z_VEL_MAX", ParamType.REAL32, 0.25, 0.0, 5.0,
             description="landed: vertical speed below this [m/s]"),
    ParamDef("LNDMC_XY_VEL_MAX", ParamType.REAL32, 1.5, 0.0, 10.0,
             description="landed: horizontal speed below this [m/s]"),
    ParamDef("LNDMC_ROT_MAX", ParamType.REAL32, 20.0, 0.0, 360.0,
             description="landed: roll/pitch rate below this [deg/s]"),
    ParamDef("MPC_THR_MIN", ParamType.REAL32, 0.12, 0.05, 0.5,
             description="minimum collective thrust in flight (1 = full thrust)"),
)

_CONTROLLER_SCALARS: tuple[tuple[str, str, float, float], ...] = (
    ("FC_LQR_R_XY", "lqr_r_xy", 1e-6, 1e6),
    ("FC_LQR_R_Z", "lqr_r_z", 1e-6, 1e6),
    ("FC_KP_ROLL", "kp_roll", 0.0, 1e5),
    ("FC_KD_ROLL", "kd_roll", 0.0, 1e4),
    ("FC_KP_PITCH", "kp_pitch", 0.0, 1e5),
    ("FC_KD_PITCH", "kd_pitch", 0.0, 1e4),
    ("FC_KP_YAW", "kp_yaw", 0.0, 1e5),
    ("FC_KD_YAW", "kd_yaw", 0.0, 1e4),
    ("FC_TILT_MAX", "tilt_max_deg", 1.0, 89.0),
    ("FC_RATE_MAX", "rate_max_deg_s", 0.0, 2000.0),
    ("FC_INT_MAX", "integral_max_m_s2", 0.0, 20.0),
    ("FC_ERR_MAX", "error_max_m", 0.0, 100.0),
    ("FC_INT_BAND", "integral_band_m", 0.0, 100.0),
    ("FC_MASS_TAU", "mass_adapt_tau_s", 0.0, 100.0),
)


def controller_params(cfg: ControllerConfig) -> tuple[ParamDef, ...]:
    """Parameters for the controller's weights and gains (defaults from ``cfg``)."""
    slots = ("P", "V") if cfg.kind is ControllerKind.PAPER else ("I", "P", "V")
    out: list[ParamDef] = []
    for axis in ("x", "y", "z"):
        weights = getattr(cfg, f"lqr_q_{axis}")
        for i, slot in enumerate(slots):
            out.append(ParamDef(f"FC_LQR_Q{axis.upper()}_{slot}", ParamType.REAL32,
                                float(weights[i]), 0.0, 1e9, Apply.CONTROLLER,
                                f"lqr_q_{axis}[{i}]", f"LQR weight on the {axis} axis"))
    for name, fld, lo, hi in _CONTROLLER_SCALARS:
        out.append(ParamDef(name, ParamType.REAL32, float(getattr(cfg, fld)), lo, hi,
                            Apply.CONTROLLER, fld))
    return tuple(out)


def config_with(cfg: ControllerConfig, pdef: ParamDef, value: float) -> ControllerConfig:
    """``cfg`` with the field of ``pdef`` set to ``value`` (ConfigError if invalid)."""
    fld = pdef.field
    if "[" in fld:
        name, idx = fld[:-1].split("[")
        seq = list(getattr(cfg, name))
        seq[int(idx)] = value
        return cfg.with_values(**{name: tuple(seq)})
    return cfg.with_values(**{fld: value})


def encode_value(ptype: ParamType, value: float) -> float:
    """The float that goes on the wire (INT32 bytewise)."""
    if ptype is ParamType.INT32:
        return float(struct.unpack("<f", struct.pack("<i", int(value)))[0])
    return float(value)


def decode_value(ptype: ParamType, wire: float) -> float | None:
    """Value of a PARAM_SET payload, or None when it cannot be read as this type.

    INT32 arrives bytewise (PX4, MAVSDK); a plain float cast of a small integer (some GCSs) is
    accepted too.
    """
    if ptype is ParamType.REAL32:
        return float(wire) if math.isfinite(wire) else None
    try:
        as_int = struct.unpack("<i", struct.pack("<f", wire))[0]
    except (OverflowError, struct.error):
        return None
    if math.isfinite(wire) and wire == int(wire) and abs(wire) >= 1.0 and abs(as_int) > 1 << 24:
        return float(int(wire))                     # float-cast integer
    return float(as_int)


class ParamStore:
    """Ordered parameter values with lookup by name and index."""

    def __init__(self, defs: tuple[ParamDef, ...]) -> None:
        self.defs = defs
        self.index = {d.name: i for i, d in enumerate(defs)}
        self.values: list[float] = [d.default for d in defs]

    def __len__(self) -> int:
        return len(self.defs)

    def get(self, name: str) -> float:
        return self.values[self.index[name]]

    def lookup(self, name: str, index: int) -> int | None:
        """Index of a parameter by name (when index < 0 or name given) or index."""
        if index >= 0:
            return index if index < len(self.defs) else None
        return self.index.get(name)

    def set(self, i: int, value: float) -> None:
        self.values[i] = value
