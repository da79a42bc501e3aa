"""From flown flights to the sweep's results table, distributions and worst cases.

Everything here is deterministic: results are ordered by (controller, flight index) whatever
order they arrived in, and the per-flight wall-clock fields of ``Metrics`` are left out of the
table, so one spec and seed give the same table on one process, a LocalCluster or a cluster.
"""

from __future__ import annotations

import math
from collections import Counter
from collections.abc import Sequence
from dataclasses import dataclass, fields

import numpy as np

from sitl.results import Metrics
from sitl.scenario import Scenario
from sitl.sweep.chunks import FlightResult
from sitl.sweep.recovery_hook import RecoverySummary, recovery_columns, recovery_summary
from sitl.sweep.spec import UNCERTAINTY_KEYS

QUANTILES = (50, 95, 99)
# Metrics fields that measure the machine, not the flight (left out of the results table).
WALL_CLOCK_FIELDS = frozenset({"wall_time_s", "realtime_factor"})
METRIC_COLUMNS = tuple(f.name for f in fields(Metrics)
                       if f.name not in WALL_CLOCK_FIELDS and f.name != "pulses")


@dataclass(frozen=True, slots=True)
class Distribution:
    """Percentiles of one metric over the flights that ran to their end [the metric's unit]."""

    n: int
    p50: float
    p95: float
    p99: float
    max: float

    @classmethod
    def of(cls, values: np.ndarray) -> Distribution:
        v = values[np.isfinite(values)]
        if v.size == 0:
            return cls(0, math.nan, math.nan, math.nan, math.nan)
        p50, p95, p99 = (float(q) for q in np.percentile(v, QUANTILES))
        return cls(int(v.size), p50, p95, p99, float(v.max()))


@dataclass(frozen=True, slots=True)
class ControllerSummary:
    controller: str
    flights: int
    exit_status: tuple[tuple[str, int], ...]      # (status, count), most frequent first
    failure_rate: float                           # fraction of flights not "ok"
    rmse_m: Distribution
    max_error_m: Distribution
    worst: tuple[FlightResult, ...]               # worst first
    recovery: RecoverySummary | None = None       # the "recovery" flight hook's figures


def sort_results(results: Sequence[FlightResult], controllers: Sequence[str]
                 ) -> list[FlightResult]:
    """Results in (controller as listed, flight index) order."""
    rank = {c: i for i, c in enumerate(controllers)}
    return sorted(results, key=lambda r: (rank[r.controller], r.index))


def scenario_columns(sc: Scenario) -> dict[str, float | int | str]:
    """The sampled parameters of a flight as flat table columns (SI units)."""
    unc = dict(sc.uncertainty)
    first_fail = sc.rotor_failures[0] if sc.rotor_failures else None
    return {
        **{k: unc.get(k, 1.0) for k in UNCERTAINTY_KEYS},
        "wind_north_m_s": sc.wind_mean_ned_m_s[0], "wind_east_m_s": sc.wind_mean_ned_m_s[1],
        "wind_down_m_s": sc.wind_mean_ned_m_s[2], "turbulence": sc.turbulence.value,
        "disturbances": len(sc.disturbances),
        "disturbance_max_abs": max((abs(p.magnitude) for p in sc.disturbances), default=0.0),
        "failed_rotor": first_fail.rotor if first_fail else 0,
        "rotor_failure_t_s": first_fail.t_s if first_fail else math.nan,
        "trajectory": sc.trajectory_name,
    }


def result_columns(results: Sequence[FlightResult]) -> dict[str, list]:
    """Column name -> values, one row per result (in the given order)."""
    rows = []
    for r in results:
        m = r.metrics
        peaks = [p[1] for p in m.pulses]
        recov = [p[2] for p in m.pulses]
        rows.append({
            "flight": r.index, "seed": r.seed, "controller": r.controller,
            "scenario": r.base,
            **scenario_columns(r.scenario),
            **{k: getattr(m, k) for k in METRIC_COLUMNS},
            "pulse_peak_max_m": max(peaks, default=math.nan),
            "pulse_recovery_max_s": max(recov, default=math.nan),
            **(recovery_columns(r.recovery) if r.recovery is not None else {}),
        })
    return {k: [row[k] for row in rows] for k in (rows[0] if rows else {})}


def summarize(results: Sequence[FlightResult], controllers: Sequence[str], worst: int
              ) -> list[ControllerSummary]:
    """Per controller: exit-status counts, error distributions and the ``worst`` flights.

    The distributions are over flights that ran to their end ("ok"); the worst flights are
    the failures first, then the largest max error, then the shortest flight.
    """
    out = []
    for c in controllers:
        rs = [r for r in results if r.controller == c]
        ok = [r for r in rs if r.metrics.exit_status == "ok"]
        counts = Counter(r.metrics.exit_status for r in rs)
        ranked = sorted(rs, key=_badness, reverse=True)
        out.append(ControllerSummary(
            controller=c, flights=len(rs),
            exit_status=tuple(sorted(counts.items(), key=lambda kv: (-kv[1], kv[0]))),
            failure_rate=(len(rs) - len(ok)) / len(rs) if rs else math.nan,
            rmse_m=Distribution.of(np.array([r.metrics.rmse_m for r in ok], dtype=float)),
            max_error_m=Distribution.of(np.array([r.metrics.max_error_m for r in ok],
                                                 dtype=float)),
            worst=tuple(ranked[:worst]),
            recovery=recovery_summary([r.recovery for r in rs])
            if rs and all(r.recovery is not None for r in rs) else None))
    return out


def _badness(r: FlightResult) -> tuple[int, float, float, int]:
    """Failures first; then the larger max error (NaN: failed before the metrics window),
    then the shorter flight; the lower index breaks ties."""
    m = r.metrics
    err = m.max_error_m if math.isfinite(m.max_error_m) else math.inf
    return (int(m.exit_status != "ok"), err, -m.sim_time_s, -r.index)
