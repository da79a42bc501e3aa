"""Python side of the compiled engine on sensor models: pack each flight's sensor rig and
estimator (built by ``sitl.sensing.Sensing``, so the seeds, the IMU turn-on draws and every
parameter check are the reference's own), run ``sitl.fast.sensed`` in chunks with the noise
blocks refilled between calls, unpack the estimation log and metrics.

Memory per flight: about 480 kB of pre-drawn noise (five streams x ``CHUNK_STEPS`` rows of 12),
the IMU queue behind the fusion horizon (264 B per IMU sample of delay), a few kB of queues and
state, plus the estimation log (120 B per 10 ms).
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from flightcore.config import ControllerConfig
from flightcore.estimator import NavState
from flightcore.fast import estlayout as el
from flightcore.params import VehicleParams
from flightcore.trajectory import Trajectory
from sitl.fast import engine as fe
from sitl.fast import layout as lay
from sitl.fast import senslayout as sl
from sitl.plant import SafetyLimits
from sitl.scenario import Scenario
from sitl.sensing import LOG_EVERY_S, Sensing, estimation_metrics
from sitl.sensors.params import SensorSuite

CHUNK_STEPS = 1000
"""Plant ticks per kernel call (bounds the pre-drawn sensor noise: 5 x 1002 x 12 floats)."""


@dataclass
class SensedPacked:
    """The sensor and estimator arrays of N flights (one row each) and their Generators."""

    rp: np.ndarray
    rs: np.ndarray
    z: np.ndarray
    outages: np.ndarray
    pend: np.ndarray
    ep: np.ndarray
    es: np.ndarray
    P: np.ndarray
    iq: np.ndarray
    mq: np.ndarray
    tr: np.ndarray
    elog: np.ndarray
    rngs: list[list[np.random.Generator]]
    suites: list[SensorSuite]

    def args(self) -> tuple[np.ndarray, ...]:
        return (self.rp, self.rs, self.z, self.outages, self.pend, self.ep, self.es, self.P,
                self.iq, self.mq, self.tr, self.elog)


def _queue_rows(suite: SensorSuite, delay_s: float) -> int:
    """Measurements that can wait at once in the latency queue or behind the horizon."""
    rates = [s.rate_hz for s in (suite.baro, suite.mag, suite.gps, suite.mocap) if s]
    lat = max((s.latency_s for s in (suite.gps, suite.mocap) if s is not None), default=0.0)
    return sum(math.ceil(r * (lat + delay_s)) + 2 for r in rates) + 8


def pack_sensed(scenarios: Sequence[Scenario], suites: Sequence[SensorSuite],
                vehicle: VehicleParams, p: fe.Packed) -> SensedPacked:
    """Sensor/estimator arrays for the flights packed in ``p`` (same order)."""
    n = len(scenarios)
    sensings = []
    for sc, suite in zip(scenarios, suites, strict=True):
        x0 = tuple(float(v) for v in p.vs[len(sensings), lay.VS_X:lay.VS_X + 12])
        sensings.append(Sensing(suite, sc.plant_params(vehicle), sc.plant_hz, x0, sc.seed))
    n_iq = max(el.iq_capacity(s.params, s.suite.imu.rate_hz) for s in sensings)
    n_mq = max(_queue_rows(s.suite, s.params.delay_s) for s in sensings)
    n_tr = max(math.ceil(s.params.delay_s * sc.plant_hz) + 4
               for s, sc in zip(sensings, scenarios, strict=True))
    n_out = max([len(s.gps.outages_s) for s in suites if s.gps is not None] + [1])
    log_every = [max(1, round(LOG_EVERY_S * sc.plant_hz)) for sc in scenarios]
    n_log = max(-(-round(sc.duration_s * sc.plant_hz) // e)
                for sc, e in zip(scenarios, log_every, strict=True))
    sp = SensedPacked(rp=np.zeros((n, sl.N_RP)), rs=np.zeros((n, sl.N_RS)),
                      z=np.zeros((n, 5, sl.noise_rows(CHUNK_STEPS), sl.N_Z)),
                      outages=np.zeros((n, n_out, 2)), pend=np.zeros((n, n_mq, el.N_MQ)),
                      ep=np.zeros((n, el.N_EP)), es=np.zeros((n, el.N_ES)),
                      P=np.zeros((n, 15, 15)), iq=np.zeros((n, n_iq, el.N_IQ)),
                      mq=np.zeros((n, n_mq, el.N_MQ)), tr=np.zeros((n, n_tr, 13)),
                      elog=np.full((n, max(n_log, 1), sl.N_ELOG), np.nan), rngs=[],
                      suites=list(suites))
    for i, s in enumerate(sensings):
        rig, est = s.rig, s.estimator
        g = s.suite.gps
        sp.rp[i], sp.rs[i], out = sl.pack_rig(s.suite, rig.imu_state, rig.hover_speed,
                                              scenarios[i].plant_hz, log_every[i])
        sp.outages[i, :out.shape[0]] = out
        nav0: NavState = est.core
        sp.ep[i], sp.es[i], sp.P[i] = el.pack_estimator(
            s.params, nav0, est.core_t, g.eph_m if g else 0.0, g.epv_m if g else 0.0,
            g.speed_accuracy_m_s if g else 0.0)
        # The rig's own Generators, after imu_init drew its turn-on biases (as the reference).
        sp.rngs.append([blocks._rng for blocks in (rig._imu_z, rig._baro_z, rig._mag_z,
                                                   rig._gps_z, rig._mocap_z)])
    return sp


def fly_sensed(p: fe.Packed, sp: SensedPacked, *, log: np.ndarray | None = None,
               parallel: bool = False) -> float:
    """Run every flight of ``p`` (all on sensor models) to its end; returns the wall time [s]."""
    from sitl.fast import sensed

    log_arr = log if log is not None else np.zeros((1, 1, lay.N_LOG))
    chunk = CHUNK_STEPS
    noise = np.zeros((max(len(p.winds), 1), chunk, 3))
    warm_sensed(parallel)
    wall0 = time.perf_counter()
    for k0 in range(0, p.n_steps_max, chunk):
        for row, wind in p.winds:
            noise[row] = wind.rng.standard_normal((chunk, 3))
        for i, rngs in enumerate(sp.rngs):
            if p.vs[i, lay.VS_DONE] == 0.0:
                sl.refill(sp.z[i], sp.rs[i], rngs)
        args = (k0, k0 + chunk, p.cp, p.mem, p.pp, p.sp, p.prof, p.fail, p.pulse, p.vs, p.acc,
                p.ref, noise, log_arr, log is not None, *sp.args())
        if parallel:
            sensed.fly_sensed_batch(*args)
        else:
            for v in range(p.n):
                sensed.fly_sensed(v, *args)
    return time.perf_counter() - wall0


_WARM: set[bool] = set()


def warm_sensed(parallel: bool = False) -> float:
    """Compile (first run) or load the sensed loop kernel; returns seconds."""
    from flightcore.fast import announce_compile
    from sitl.fast import sensed

    if parallel in _WARM:
        return 0.0
    t0 = time.perf_counter()
    kernel = sensed.fly_sensed_batch if parallel else sensed.fly_sensed
    announce_compile("sensor and estimator kernels", kernel)
    z = np.zeros
    vs = z((1, lay.N_VS))
    vs[0, lay.VS_DONE] = 1.0
    args = (0, 0, z((1, fe.N_CP)), z((1, fe.N_MEM)), z((1, lay.N_PP)), z((1, lay.N_SP)),
            z((1, 1, lay.N_PR)), z((1, 1, lay.N_FA)), z((1, 1, lay.N_PU)), vs, z((1, lay.N_AC)),
            z((1, fe.N_TGT)), z((1, 1, 3)), z((1, 1, lay.N_LOG)))
    rest = (z((1, sl.N_RP)), z((1, sl.N_RS)), z((1, 5, 1, sl.N_Z)), z((1, 1, 2)),
            z((1, 1, el.N_MQ)), z((1, el.N_EP)), z((1, el.N_ES)), z((1, 15, 15)),
            z((1, 1, el.N_IQ)), z((1, 1, el.N_MQ)), z((1, 1, 13)), z((1, 1, sl.N_ELOG)))
    for log_on in (False, True):
        if parallel:
            sensed.fly_sensed_batch(*args, log_on, *rest)
        else:
            sensed.fly_sensed(0, *args, log_on, *rest)
    _WARM.add(parallel)
    return time.perf_counter() - t0


def est_log(sp: SensedPacked, i: int) -> np.ndarray:
    """Flight ``i``'s estimation log (``sitl.sensing.EST_COLUMNS``)."""
    return sp.elog[i, :int(sp.rs[i, sl.RS_NLOG])].copy()


def run_one_sensed(scenario: Scenario, config: ControllerConfig, vehicle: VehicleParams,
                   suite: SensorSuite, *, controller_name: str | None, limits: SafetyLimits,
                   trajectory: Trajectory | None):
    """``sitl.runner.run`` with a sensor suite, on the compiled engine: the same RunResult."""
    from sitl.results import LOG_COLUMNS, RunResult, metrics_of

    fe.designed(config, scenario.vehicle(vehicle))
    warm_sensed()
    wall0 = time.perf_counter()
    p = fe.pack([scenario], config, vehicle, limits=limits, trajectory=trajectory)
    sp = pack_sensed([scenario], [suite], vehicle, p)
    n_rows = max(-(-p.n_steps_max // int(p.sp[0, lay.SP_POS_EVERY])), 1)
    log = np.zeros((1, n_rows, len(LOG_COLUMNS)))
    fly_sensed(p, sp, log=log)
    wall = time.perf_counter() - wall0
    rows = log[0, :int(p.acc[0, lay.AC_N_ALL])].copy()
    dt = p.pp[0, lay.PP_DT]
    metrics = metrics_of(rows, scenario, fe.status_of(p, 0), fe.sim_time_s(p, 0), wall,
                       int(p.sp[0, lay.SP_POS_EVERY]) * dt, fe.saturation_s(p, 0))
    elog = est_log(sp, 0)
    return RunResult(scenario.name, controller_name or config.kind.value, rows, metrics,
                     suite.name, estimation_metrics(suite.name, elog, scenario.metrics_from_s),
                     elog)
