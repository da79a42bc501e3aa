"""What a lockstep run returns: the log's columns, the run's summary numbers and the result,
shared by the reference runner (``sitl.runner``) and the compiled engines (``sitl.fast``)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from sitl.disturbances import Shape
from sitl.plant import ExitStatus
from sitl.scenario import Scenario
from sitl.sensing import EstimationMetrics

LOG_COLUMNS = ("t", "x", "y", "z", "vx", "vy", "vz", "roll", "pitch", "yaw", "p", "q", "r",
               "x_ref", "y_ref", "z_ref", "yaw_ref", "roll_cmd", "pitch_cmd", "yaw_cmd",
               "thrust_cmd", "w1", "w2", "w3", "w4", "saturated")


@dataclass(frozen=True, slots=True)
class Metrics:
    """Summary numbers of one run (3-D position error against the reference at the same t)."""

    rmse_m: float              # over t >= metrics_from_s
    max_error_m: float         # over t >= metrics_from_s
    rmse_all_m: float          # whole run
    max_tilt_deg: float
    saturation_s: float        # time the mixer had to saturate
    sim_time_s: float
    wall_time_s: float
    realtime_factor: float
    exit_status: str
    pulses: tuple[tuple[float, float, float], ...]   # (start_s, peak_error_m, recovery_s)


@dataclass(frozen=True, slots=True)
class RunResult:
    scenario: str
    controller: str
    log: np.ndarray            # shape (n, len(LOG_COLUMNS)), columns as LOG_COLUMNS
    metrics: Metrics
    sensors: str = "ideal"
    estimation: EstimationMetrics | None = None    # None on the ideal path
    est_log: np.ndarray | None = None              # columns as sitl.sensing.EST_COLUMNS

    def column(self, name: str) -> np.ndarray:
        return self.log[:, LOG_COLUMNS.index(name)]

    def to_json(self) -> dict[str, object]:
        m = self.metrics
        return {
            "scenario": self.scenario, "controller": self.controller,
            "rmse_m": m.rmse_m, "max_error_m": m.max_error_m, "rmse_all_m": m.rmse_all_m,
            "max_tilt_deg": m.max_tilt_deg, "saturation_s": m.saturation_s,
            "sim_time_s": m.sim_time_s, "wall_time_s": m.wall_time_s,
            "realtime_factor": m.realtime_factor, "exit_status": m.exit_status,
            "pulses": [{"start_s": a, "peak_error_m": b, "recovery_s": c}
                       for a, b, c in m.pulses],
            "sensors": self.sensors,
            "estimator": None if self.estimation is None else self.estimation.to_json(),
        }


def metrics_of(log: np.ndarray, sc: Scenario, status: ExitStatus, sim_time: float, wall: float,
               log_dt: float, saturation_s: float) -> Metrics:
    """Summary numbers of a run's ``log`` (columns as LOG_COLUMNS) against ``sc``'s
    reference and pulses."""
    t = log[:, 0]
    err = np.linalg.norm(log[:, 1:4] - log[:, 13:16], axis=1)
    tilt = np.degrees(np.arccos(np.clip(np.cos(log[:, 7]) * np.cos(log[:, 8]), -1, 1)))
    sel = t >= sc.metrics_from_s
    nan = float("nan")
    pulses = []
    for p in sc.disturbances:
        if p.shape is not Shape.PULSE:
            continue
        nxt = min([q.start_s for q in sc.disturbances if q.start_s > p.start_s] + [t[-1] + 1])
        win = (t >= p.start_s) & (t < nxt)
        if not win.any():
            continue
        peak = float(err[win].max())
        above = np.nonzero(win & (err >= 0.01))[0]
        recovery = float(t[above[-1]] + log_dt - p.start_s) if above.size else 0.0
        pulses.append((p.start_s, peak, recovery))
    return Metrics(
        rmse_m=float(np.sqrt(np.mean(err[sel] ** 2))) if sel.any() else nan,
        max_error_m=float(err[sel].max()) if sel.any() else nan,
        rmse_all_m=float(np.sqrt(np.mean(err ** 2))) if err.size else nan,
        max_tilt_deg=float(tilt.max()) if tilt.size else nan,
        saturation_s=saturation_s,
        sim_time_s=sim_time, wall_time_s=wall,
        realtime_factor=sim_time / wall if wall > 0 else nan,
        exit_status=status.value, pulses=tuple(pulses),
    )
