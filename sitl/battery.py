"""The simulated battery pack: discharged by the electrical power the rotors draw, pure.

    rotor speeds [rad/s] -> shaft power sum(d |w|^3) (reaction torque x speed, the plant's d)
      -> electrical power P = shaft / efficiency + avionics
      -> pack current I from P = (OCV(soc) - I R) I, terminal voltage OCV - I R (sag)
      -> state of charge, and the flight controller's estimate of it (PX4 lib/battery:
         coulomb counting fused with the load-compensated voltage) and its time remaining

``step(state, power_w, dt_s, params, armed)`` advances the pack; ``report`` gives the fields of
MAVLink BATTERY_STATUS. Parameters: ``sitl/data/battery.toml`` (units and sources there).
"""

from __future__ import annotations

import bisect
import math
import tomllib
from dataclasses import dataclass, fields, replace
from importlib import resources
from itertools import pairwise
from pathlib import Path
from typing import Any, NamedTuple

from flightcore.errors import ConfigError
from flightcore.params import VehicleParams, check_finite


@dataclass(frozen=True, slots=True)
class BatteryParams:
    """A LiPo pack and the estimator's view of it (see ``sitl/data/battery.toml``)."""

    name: str
    cells: int
    capacity_mah: float
    r_internal_ohm: float
    propulsion_efficiency: float
    avionics_w: float
    ocv_soc: tuple[float, ...]
    ocv_cell_v: tuple[float, ...]
    v_empty_cell: float
    v_charged_cell: float
    avg_current_tau_s: float

    def __post_init__(self) -> None:
        for key in ("capacity_mah", "r_internal_ohm", "propulsion_efficiency", "avionics_w",
                    "v_empty_cell", "v_charged_cell", "avg_current_tau_s"):
            check_finite(f"battery.{key}", getattr(self, key), minimum=0.0)
        if self.cells < 1 or self.capacity_mah <= 0 or not 0 < self.propulsion_efficiency <= 1:
            raise ConfigError("battery: cells >= 1, capacity_mah > 0, 0 < efficiency <= 1")
        soc = self.ocv_soc
        if len(soc) < 2 or len(soc) != len(self.ocv_cell_v) or soc[0] != 0.0 or soc[-1] != 1.0 \
                or any(b <= a for a, b in pairwise(soc)):
            raise ConfigError("battery.ocv_soc must rise from 0 to 1, one voltage per point")
        if self.v_charged_cell <= self.v_empty_cell:
            raise ConfigError("battery.v_charged_cell must be above battery.v_empty_cell")

    @property
    def capacity_c(self) -> float:
        """Capacity [coulomb]."""
        return self.capacity_mah * 3.6

    def ocv_v(self, soc: float) -> float:
        """Open-circuit pack voltage at state of charge ``soc`` [V] (linear in the table)."""
        s = min(1.0, max(0.0, soc))
        i = min(len(self.ocv_soc) - 2, max(0, bisect.bisect_right(self.ocv_soc, s) - 1))
        s0, s1 = self.ocv_soc[i], self.ocv_soc[i + 1]
        v0, v1 = self.ocv_cell_v[i], self.ocv_cell_v[i + 1]
        return self.cells * (v0 + (v1 - v0) * (s - s0) / (s1 - s0))


def load_battery(path: Path | None = None) -> BatteryParams:
    """The shipped pack, or a TOML file with a ``[battery]`` table."""
    if path is None:
        text = resources.files("sitl").joinpath("data/battery.toml").read_text()
        where = "sitl/data/battery.toml"
    else:
        text, where = Path(path).read_text(), str(path)
    try:
        table: dict[str, Any] = tomllib.loads(text)["battery"]
    except (tomllib.TOMLDecodeError, KeyError) as exc:
        raise ConfigError(f"{where}: no valid [battery] table ({exc})") from None
    names = {f.name for f in fields(BatteryParams)}
    if set(table) != names:
        missing, unknown = names - set(table), set(table) - names
        raise ConfigError(f"{where}: missing {sorted(missing)}, unknown {sorted(unknown)}")
    table = dict(table, ocv_soc=tuple(table["ocv_soc"]), ocv_cell_v=tuple(table["ocv_cell_v"]))
    return BatteryParams(**table)


class BatteryState(NamedTuple):
    """The pack and the estimator (PX4 ``Battery``) after a step."""

    soc: float                   # true state of charge [0, 1]
    voltage_v: float             # terminal voltage (with sag) [V]
    current_a: float             # pack current [A]
    discharged_mah: float        # since the estimator started [mAh]
    remaining: float             # the estimator's state of charge [0, 1]
    avg_current_a: float         # PX4's current average (for the time remaining) [A], 0 = none
    energy_j: float = 0.0        # consumed energy [J]


def initial_state(params: BatteryParams, soc: float = 1.0) -> BatteryState:
    v = params.ocv_v(soc)
    return BatteryState(soc, v, 0.0, 0.0, _volt_soc(params, v, 0.0), 0.0)


def rotor_shaft_power_w(omega_rad_s: tuple[float, ...], vehicle: VehicleParams) -> float:
    """Mechanical power the rotors take [W]: reaction torque d w^2 times speed w, per rotor."""
    d = vehicle.drag_coeff_nm_s2
    return sum(d * abs(w) ** 3 for w in omega_rad_s)


def electrical_power_w(omega_rad_s: tuple[float, ...], vehicle: VehicleParams,
                       params: BatteryParams) -> float:
    """Power the pack delivers [W]: shaft power / efficiency + avionics."""
    return rotor_shaft_power_w(omega_rad_s, vehicle) / params.propulsion_efficiency \
        + params.avionics_w


def pack_current_a(ocv_v: float, r_ohm: float, power_w: float) -> float:
    """Current [A] delivering ``power_w`` through ``r_ohm`` from ``ocv_v``: the smaller root
    of R I^2 - OCV I + P = 0 (past the maximum-power point, the maximum OCV / 2R)."""
    if power_w <= 0.0:
        return 0.0
    if r_ohm <= 0.0:
        return power_w / ocv_v if ocv_v > 0.0 else 0.0
    disc = ocv_v * ocv_v - 4.0 * r_ohm * power_w
    return (ocv_v - math.sqrt(max(disc, 0.0))) / (2.0 * r_ohm)


def _volt_soc(p: BatteryParams, voltage_v: float, current_a: float) -> float:
    """PX4 ``Battery::estimateStateOfCharge`` voltage part: load-compensated cell voltage mapped
    linearly from BAT1_V_EMPTY..BAT1_V_CHARGED (``math::gradual``)."""
    cell = voltage_v / p.cells + p.r_internal_ohm / p.cells * current_a
    return min(1.0, max(0.0, (cell - p.v_empty_cell) / (p.v_charged_cell - p.v_empty_cell)))


def step(s: BatteryState, power_w: float, dt_s: float, params: BatteryParams,
         armed: bool = True) -> BatteryState:
    """Advance the pack ``dt_s`` [s] at electrical load ``power_w`` [W].

    The estimate follows PX4 ``Battery::estimateStateOfCharge`` with a known capacity: the
    previous estimate pulled toward the voltage-based one by 3e-4 (1 - soc_v) per update,
    minus the charge drawn, never above the pure coulomb count.
    """
    if not (math.isfinite(power_w) and math.isfinite(dt_s)) or dt_s <= 0.0:
        return s
    ocv = params.ocv_v(s.soc)
    current = pack_current_a(ocv, params.r_internal_ohm, max(0.0, power_w))
    soc = max(0.0, s.soc - current * dt_s / params.capacity_c)
    voltage = max(0.0, params.ocv_v(soc) - current * params.r_internal_ohm)
    drawn_mah = current * dt_s / 3.6
    discharged = s.discharged_mah + drawn_mah
    soc_v = _volt_soc(params, voltage, current)
    w_v = 3e-4 * (1.0 - soc_v)
    remaining = max(0.0, (1.0 - w_v) * s.remaining + w_v * soc_v
                    - drawn_mah / params.capacity_mah)
    remaining = min(max(0.0, 1.0 - discharged / params.capacity_mah), remaining)
    avg = s.avg_current_a
    if armed:
        a = min(1.0, dt_s / params.avg_current_tau_s) if params.avg_current_tau_s > 0 else 1.0
        avg = current if avg <= 0.0 else avg + a * (current - avg)
    return BatteryState(soc, voltage, current, discharged, remaining, avg,
                        s.energy_j + voltage * current * dt_s)


def with_capacity(s: BatteryState, params: BatteryParams, capacity_mah: float
                  ) -> tuple[BatteryState, BatteryParams]:
    """A pack of another capacity at the same state of charge (the estimator restarts)."""
    if not (math.isfinite(capacity_mah) and capacity_mah > 0.0):
        raise ConfigError(f"battery capacity must be > 0 mAh, got {capacity_mah!r}")
    p = replace(params, capacity_mah=float(capacity_mah))
    return s._replace(discharged_mah=0.0, remaining=s.soc), p


class BatteryReport(NamedTuple):
    """MAVLink BATTERY_STATUS fields (units as the message: mV, cA, mAh, hJ, %, s)."""

    voltages_mv: tuple[int, ...]         # 10 cells, UINT16_MAX where absent
    current_ca: int
    current_consumed_mah: int
    energy_consumed_hj: int
    battery_remaining_pct: int
    time_remaining_s: int                # 0 = not known


def report(s: BatteryState, params: BatteryParams) -> BatteryReport:
    """BATTERY_STATUS fields, as PX4 fills them (the pack voltage spread evenly over its
    cells; time remaining = remaining capacity / average current, PX4
    ``Battery::computeRemainingTime``)."""
    cell_mv = min(65534, round(1000.0 * s.voltage_v / params.cells))
    cells = min(params.cells, 10)
    volts = (cell_mv,) * cells + (65535,) * (10 - cells)
    t_rem = 0
    if s.avg_current_a > 1e-6:
        t_rem = round(s.remaining * params.capacity_mah / (s.avg_current_a * 1000.0) * 3600.0)
    return BatteryReport(volts, min(32767, round(s.current_a * 100.0)),
                         round(s.discharged_mah), round(s.energy_j / 100.0),
                         max(0, min(100, round(s.remaining * 100.0))), max(0, t_rem))
