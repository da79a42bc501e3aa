"""Batch Monte-Carlo: N flights stepped together, each with its own scenario.

Every flight carries its own plant parameters (the scenario's uncertainty), disturbances,
rotor failures, wind and turbulence seed; all share one controller configuration and nominal
vehicle. On the ``fast`` engine the flights run in parallel over the machine's cores (numba
``prange``), each exactly as ``sitl.runner.run(..., engine="fast")`` flies it alone, so the
trajectories are bit-identical to the single-vehicle runner's (and those to the reference's).

Memory per flight: about 1.3 kB of state and parameters (plus 40 B per disturbance profile),
plus at most 48 kB of turbulence noise for a turbulent flight (less in large batches: the
noise of one chunk is bounded by ``sitl.fast.engine.NOISE_BUDGET_BYTES`` for the whole batch),
plus the reference trajectory tables shared by all flights with the same trajectory and timing
(152 B per position tick). Metrics are accumulated on the fly: no log unless asked
(``run_batch_logs``, 208 B per flight and position tick). Flights on sensor models (a
non-ideal ``Scenario.sensors``) run the compiled sensor rig and estimator
(``sitl.fast.sensed``) as their own parallel batch, each exactly as the single-vehicle runner
flies it (about 0.5 MB more per flight, ``sitl.fast.sensed_engine``).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from flightcore.config import ControllerConfig
from flightcore.params import VehicleParams
from sitl.plant import SafetyLimits
from sitl.results import LOG_COLUMNS, Metrics, RunResult, metrics_of
from sitl.runner import DEFAULT_LIMITS, Engine, fast_supports, resolve_engine, run
from sitl.scenario import Scenario


def _groups(scenarios: Sequence[Scenario]) -> list[list[int]]:
    """Indices of the ideal-sensor flights and of the flights on sensor models (non-empty)."""
    ideal = [i for i, sc in enumerate(scenarios) if sc.sensors.is_ideal]
    sensed = [i for i, sc in enumerate(scenarios) if not sc.sensors.is_ideal]
    return [g for g in (ideal, sensed) if g]


def _fly_group(scs: list[Scenario], config: ControllerConfig, vehicle: VehicleParams,
               limits: SafetyLimits, log: bool):
    """Pack and fly one group on the compiled engine: (packed, sensed packed or None, wall,
    log array or None)."""
    from sitl.fast import engine as fe
    from sitl.fast import layout as lay

    p = fe.pack(scs, config, vehicle, limits=limits)
    arr = None
    if log:
        rows = max(-(-int(n) // int(e)) for n, e in zip(p.sp[:, lay.SP_N_STEPS],
                                                         p.sp[:, lay.SP_POS_EVERY], strict=True))
        arr = np.zeros((p.n, max(rows, 1), len(LOG_COLUMNS)))
    if scs[0].sensors.is_ideal:
        return p, None, fe.fly(p, log=arr), arr
    from sitl.fast import sensed_engine as se

    sp = se.pack_sensed(scs, [sc.sensors for sc in scs], vehicle, p)
    return p, sp, se.fly_sensed(p, sp, log=arr, parallel=True), arr


def run_batch(scenarios: Sequence[Scenario], config: ControllerConfig, vehicle: VehicleParams,
              *, engine: str = "fast", limits: SafetyLimits = DEFAULT_LIMITS) -> list[Metrics]:
    """Fly every scenario with ``config`` on ``vehicle``; one Metrics per scenario, in order.

    Metrics have ``sitl.runner.Metrics``' fields and definitions (accumulated per position
    tick, so RMSEs may differ from a log-based computation in the last bits). ``wall_time_s``
    is each flight's share of its group's wall time (group wall time / its N; ideal-sensor
    flights and flights on sensor models are two groups) and ``realtime_factor`` its simulated
    time over that share.
    """
    if not scenarios:
        return []
    if resolve_engine(engine) is Engine.REFERENCE or not fast_supports(config):
        return [run(sc, config, vehicle, limits=limits).metrics for sc in scenarios]
    from sitl.fast import engine as fe

    out: list[Metrics | None] = [None] * len(scenarios)
    for group in _groups(scenarios):
        p, _, wall, _ = _fly_group([scenarios[i] for i in group], config, vehicle, limits,
                                   False)
        for j, i in enumerate(group):
            out[i] = fe.metrics(p, j, wall / len(group))
    return out  # type: ignore[return-value]


def run_batch_logs(scenarios: Sequence[Scenario], config: ControllerConfig,
                   vehicle: VehicleParams, *, engine: str = "fast",
                   limits: SafetyLimits = DEFAULT_LIMITS) -> list[RunResult]:
    """``run_batch`` keeping each flight's position-rate log: RunResults as ``sitl.runner.run``
    returns them (metrics computed from the logs, exactly as the single-vehicle runner does;
    flights on sensor models with their estimation log and metrics)."""
    if not scenarios:
        return []
    if resolve_engine(engine) is Engine.REFERENCE or not fast_supports(config):
        return [run(sc, config, vehicle, limits=limits, engine=engine) for sc in scenarios]
    from sitl.fast import engine as fe
    from sitl.fast import layout as lay
    from sitl.sensing import estimation_metrics

    out: list[RunResult | None] = [None] * len(scenarios)
    for group in _groups(scenarios):
        scs = [scenarios[i] for i in group]
        p, sp, wall, log = _fly_group(scs, config, vehicle, limits, True)
        wall /= len(group)
        for j, (i, sc) in enumerate(zip(group, scs, strict=True)):
            li = log[j, :int(p.acc[j, lay.AC_N_ALL])].copy()
            log_dt = int(p.sp[j, lay.SP_POS_EVERY]) * p.pp[j, lay.PP_DT]
            m = metrics_of(li, sc, fe.status_of(p, j), fe.sim_time_s(p, j), wall, log_dt,
                         fe.saturation_s(p, j))
            if sp is None:
                out[i] = RunResult(sc.name, config.kind.value, li, m)
                continue
            from sitl.fast.sensed_engine import est_log

            el = est_log(sp, j)
            out[i] = RunResult(sc.name, config.kind.value, li, m, sc.sensors.name,
                               estimation_metrics(sc.sensors.name, el, sc.metrics_from_s), el)
    return out  # type: ignore[return-value]
