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
non-ideal ``Scenario.sensors``) have no compiled path yet: they fly the reference loop.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from flightcore.config import ControllerConfig
from flightcore.params import VehicleParams
from sitl.plant import SafetyLimits
from sitl.runner import (
    DEFAULT_LIMITS,
    LOG_COLUMNS,
    Engine,
    Metrics,
    RunResult,
    _metrics,
    resolve_engine,
    run,
)
from sitl.scenario import Scenario


def run_batch(scenarios: Sequence[Scenario], config: ControllerConfig, vehicle: VehicleParams,
              *, engine: str = "fast", limits: SafetyLimits = DEFAULT_LIMITS) -> list[Metrics]:
    """Fly every scenario with ``config`` on ``vehicle``; one Metrics per scenario, in order.

    Metrics have ``sitl.runner.Metrics``' fields and definitions (accumulated per position
    tick, so RMSEs may differ from a log-based computation in the last bits). ``wall_time_s``
    is each flight's share of the batch's wall time (batch wall time / N) and
    ``realtime_factor`` its simulated time over that share.
    """
    if not scenarios:
        return []
    fast = [i for i, sc in enumerate(scenarios) if sc.sensors.is_ideal]
    if resolve_engine(engine) is Engine.REFERENCE or not fast:
        return [run(sc, config, vehicle, limits=limits).metrics for sc in scenarios]
    from sitl.fast import engine as fe

    p = fe.pack([scenarios[i] for i in fast], config, vehicle, limits=limits)
    wall = fe.fly(p)
    share = wall / len(fast)
    out: list[Metrics | None] = [None] * len(scenarios)
    for j, i in enumerate(fast):
        out[i] = fe.metrics(p, j, share)
    for i, sc in enumerate(scenarios):              # sensor models: the reference loop
        if out[i] is None:
            out[i] = run(sc, config, vehicle, limits=limits).metrics
    return out  # type: ignore[return-value]


def run_batch_logs(scenarios: Sequence[Scenario], config: ControllerConfig,
                   vehicle: VehicleParams, *, engine: str = "fast",
                   limits: SafetyLimits = DEFAULT_LIMITS) -> list[RunResult]:
    """``run_batch`` keeping each flight's position-rate log: RunResults as ``sitl.runner.run``
    returns them (metrics computed from the logs, exactly as the single-vehicle runner does)."""
    if not scenarios:
        return []
    if resolve_engine(engine) is Engine.REFERENCE or \
            not all(sc.sensors.is_ideal for sc in scenarios):
        return [run(sc, config, vehicle, limits=limits, engine=engine) for sc in scenarios]
    from sitl.fast import engine as fe
    from sitl.fast import layout as lay

    p = fe.pack(scenarios, config, vehicle, limits=limits)
    rows = max(-(-int(n) // int(e)) for n, e in zip(p.sp[:, lay.SP_N_STEPS],
                                                     p.sp[:, lay.SP_POS_EVERY], strict=True))
    log = np.zeros((p.n, max(rows, 1), len(LOG_COLUMNS)))
    wall = fe.fly(p, log=log) / len(scenarios)
    out = []
    for i, sc in enumerate(scenarios):
        li = log[i, :int(p.acc[i, lay.AC_N_ALL])].copy()
        log_dt = int(p.sp[i, lay.SP_POS_EVERY]) * p.pp[i, lay.PP_DT]
        m = _metrics(li, sc, fe.status_of(p, i), fe.sim_time_s(p, i), wall, log_dt,
                     fe.saturation_s(p, i))
        out.append(RunResult(sc.name, config.kind.value, li, m))
    return out
