"""The ``flight = "recovery"`` hook of a sweep: each sampled flight flown by
``sitl.recovery.fly`` (IMU-based detection, three-rotor recovery, landing), and the same case by
the nominal cascade alone beside it.

    fly_recovery(flight, config, vehicle)      -> (Metrics, RecoveryPair)
    recovery_summary(pairs)                    -> RecoverySummary (success, detection, false)

A flight without a sampled rotor failure (``[vary.rotor_failure] probability < 1``) is flown
for its scenario's duration (at most ``NOMINAL_MAX_S``) and counts only for false detections.
Scenarios whose trajectory is ``line`` fly ``sitl.recovery.FAST_LINE`` (the 5 m/s line).
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from flightcore.config import ControllerConfig
from flightcore.params import VehicleParams
from sitl.recovery import FAST_LINE, RecoveryResult, fly
from sitl.results import Metrics
from sitl.sweep.sample import Flight

RECOVER_MAX_S = 45.0       # a failure flight: the fault, the recovery and the landing [s]
NOMINAL_MAX_S = 15.0       # without a failure: long enough to see a false detection [s]
LOSS_MAX_S = 20.0          # the nominal cascade after a failure (it loses the vehicle) [s]


class RecoveryPair(NamedTuple):
    """One case flown with recovery, and (with a failure) by the nominal cascade alone."""

    recovered: RecoveryResult
    nominal: RecoveryResult | None


def fly_recovery(f: Flight, config: ControllerConfig, vehicle: VehicleParams
                 ) -> tuple[Metrics, RecoveryPair]:
    """Fly ``f`` with recovery (and without, when it has a failure); pure in ``f.seed``."""
    sc = f.scenario
    traj = FAST_LINE if sc.trajectory_name == "line" else None
    seed = f.seed & 0x7FFFFFFF
    if sc.rotor_failures:
        r = fly(sc, config, vehicle, trajectory=traj, seed=seed, max_s=RECOVER_MAX_S)
        n = fly(sc, config, vehicle, trajectory=traj, seed=seed, recover=False,
                max_s=LOSS_MAX_S)
    else:
        r = fly(sc, config, vehicle, trajectory=traj, seed=seed,
                max_s=min(sc.duration_s, NOMINAL_MAX_S))
        n = None
    m = Metrics(rmse_m=math.nan, max_error_m=r.landing_error_m, rmse_all_m=math.nan,
                max_tilt_deg=r.max_tilt_deg, saturation_s=0.0, sim_time_s=r.sim_time_s,
                wall_time_s=0.0, realtime_factor=0.0, exit_status=r.status, pulses=())
    return m, RecoveryPair(r, n)


def recovery_columns(p: RecoveryPair) -> dict[str, float | int | str | bool]:
    """Table columns of one case."""
    r, n = p.recovered, p.nominal
    return {"recovered": r.success if r.failed_rotor else False,
            "detected_rotor": r.detected_rotor,
            "detect_delay_s": r.detect_delay_s if r.detect_delay_s is not None else math.nan,
            "false_detection": r.false_detection, "landing_error_m": r.landing_error_m,
            "touchdown_speed_m_s": float(r.touchdown_speed_m_s),
            "nominal_status": n.status if n is not None else "",
            "nominal_recovered": bool(n is not None and n.success)}


@dataclass(frozen=True, slots=True)
class RecoverySummary:
    """The issue's figures over one controller's flights.

    ``success_rate`` is over the flights with a failure (lands upright within 1 m of the point
    at <= 2 m/s, detected within 0.2 s); ``false_detections`` over all flights (a detection
    before the fault, of the wrong rotor, or without one); ``nominal_*`` the same failure
    flights flown by the nominal cascade alone.
    """

    failure_flights: int
    nominal_flights: int
    success_rate: float
    detect_p50_s: float
    detect_p95_s: float
    detect_max_s: float
    missed: int
    false_detections: int
    landing_error_max_m: float
    touchdown_speed_max_m_s: float
    nominal_success_rate: float
    nominal_exits: tuple[tuple[str, int], ...]

    def to_json(self) -> dict[str, object]:
        out: dict[str, object] = {k: getattr(self, k) for k in self.__slots__}  # type: ignore
        out["nominal_exits"] = dict(self.nominal_exits)
        return {k: (None if isinstance(v, float) and not math.isfinite(v) else v)
                for k, v in out.items()}


def recovery_summary(pairs: Sequence[RecoveryPair]) -> RecoverySummary:
    fails = [p for p in pairs if p.recovered.failed_rotor]
    delays = np.array([p.recovered.detect_delay_s for p in fails
                       if p.recovered.detect_delay_s is not None], dtype=float)
    landed = [p.recovered for p in fails if p.recovered.landed]
    noms = [p.nominal for p in fails if p.nominal is not None]

    def pct(q: float) -> float:
        return float(np.percentile(delays, q)) if delays.size else math.nan

    return RecoverySummary(
        failure_flights=len(fails), nominal_flights=len(pairs) - len(fails),
        success_rate=sum(p.recovered.success for p in fails) / len(fails) if fails else math.nan,
        detect_p50_s=pct(50), detect_p95_s=pct(95),
        detect_max_s=float(delays.max()) if delays.size else math.nan,
        missed=sum(p.recovered.detect_delay_s is None for p in fails),
        false_detections=sum(p.recovered.false_detection for p in pairs),
        landing_error_max_m=max((r.landing_error_m for r in landed), default=math.nan),
        touchdown_speed_max_m_s=float(max((r.touchdown_speed_m_s for r in landed),
                                          default=math.nan)),
        nominal_success_rate=sum(n.success for n in noms) / len(noms) if noms else math.nan,
        nominal_exits=tuple(sorted(Counter(n.status for n in noms).items())))


def format_summary(s: RecoverySummary, controller: str) -> list[str]:
    """Report lines."""
    return [f"{controller}: rotor-loss recovery {s.success_rate * 100:.1f} % of "
            f"{s.failure_flights} failure flights (lands upright within 1 m at <= 2 m/s, "
            f"detected within 0.2 s); detection p50/p95/max {s.detect_p50_s * 1e3:.0f}/"
            f"{s.detect_p95_s * 1e3:.0f}/{s.detect_max_s * 1e3:.0f} ms, missed {s.missed}; "
            f"false detections {s.false_detections} (of {s.failure_flights + s.nominal_flights}"
            f" flights, {s.nominal_flights} without a failure); landing error max "
            f"{s.landing_error_max_m:.2f} m, touchdown max {s.touchdown_speed_max_m_s:.2f} m/s",
            f"{controller} alone (no recovery) on the same failures: "
            f"{s.nominal_success_rate * 100:.1f} % ("
            + ", ".join(f"{k} {v}" for k, v in s.nominal_exits) + ")"]
