"""Python side of the compiled engine: pack flights into arrays, run the kernels in chunks,
unpack metrics and logs.

A flight is a scenario flown with one controller on one vehicle. Reference trajectories are
evaluated once per position tick by the trajectory object itself (exact, shared by every flight
with the same trajectory and timing); turbulence noise is drawn by each flight's own seeded
numpy Generator, chunk by chunk, in the order ``sitl.disturbances.Wind`` draws it.
"""

from __future__ import annotations

import math
import time
from collections.abc import Sequence
from dataclasses import dataclass
from functools import lru_cache
from typing import TYPE_CHECKING

import numpy as np

from flightcore.cascade import Rates
from flightcore.config import ControllerConfig
from flightcore.design import Gains, design
from flightcore.errors import ConfigError
from flightcore.fast.layout import N_CP, N_MEM, N_TGT, pack_controller
from flightcore.params import VehicleParams
from flightcore.stages import PositionTarget
from flightcore.trajectory import Trajectory
from sitl.disturbances import Kind, Shape, Turbulence, Wind, exogenous
from sitl.dynamics import hover_state
from sitl.fast import layout as lay
from sitl.plant import ExitStatus, SafetyLimits
from sitl.scenario import Scenario

if TYPE_CHECKING:                      # sitl.runner imports this module lazily
    from sitl.results import Metrics, RunResult

CHUNK_STEPS = 2000
"""Most plant ticks per kernel call when some flight has turbulence (48 kB of noise each)."""
NOISE_BUDGET_BYTES = 64 << 20
"""Bound on the turbulence noise held for one chunk of a whole batch; shortens the chunk."""
PARALLEL_CHUNK = 16
"""Vehicles per work item of the parallel loop: threads take items as they come free, so a
core stolen by other load does not hold the whole batch back (static halves would)."""
_SHAPES = {Shape.PULSE: lay.SHAPE_PULSE, Shape.STEP: lay.SHAPE_STEP, Shape.RAMP: lay.SHAPE_RAMP}
_STATUS = list(ExitStatus)


@lru_cache(maxsize=256)
def designed(config: ControllerConfig, model: VehicleParams) -> Gains:
    """``flightcore.design.design``, memoised (gains depend only on config and model)."""
    return design(config, model)


def reference_table(traj: Trajectory, n_steps: int, pos_every: int, dt: float) -> np.ndarray:
    """TGT rows of ``traj`` at every position tick ``k = j * pos_every`` (t = k dt) [SI]."""
    rows = []
    for k in range(0, n_steps, pos_every):
        r = PositionTarget.from_ref(traj(k * dt))
        rows.append((*r.pos_ned_m, *r.vel_ned_m_s, *r.acc_ned_m_s2, *r.jerk_ned_m_s3,
                     r.yaw_rad, r.yaw_rate_rad_s, 1.0, 1.0, 1.0, 1.0, 1.0))
    return np.array(rows, dtype=float).reshape(-1, N_TGT)


@dataclass
class Packed:
    """The arrays of N flights (see ``sitl.fast.layout``) and what unpacking needs."""

    cp: np.ndarray
    mem: np.ndarray
    pp: np.ndarray
    sp: np.ndarray
    prof: np.ndarray
    fail: np.ndarray
    pulse: np.ndarray
    vs: np.ndarray
    acc: np.ndarray
    ref: np.ndarray
    winds: list[tuple[int, Wind]]          # (noise row, wind) of the turbulent flights
    n_steps_max: int

    @property
    def n(self) -> int:
        return self.vs.shape[0]

    def bytes_per_vehicle(self) -> int:
        """Memory of one flight's arrays (without the shared reference tables) [bytes]."""
        per = sum(a[0].nbytes for a in (self.cp, self.mem, self.pp, self.sp, self.prof,
                                         self.fail, self.pulse, self.vs, self.acc))
        return per + 8 * 3 * self.chunk_steps() * len(self.winds) // max(self.n, 1)

    def chunk_steps(self) -> int:
        """Plant ticks per kernel call (the noise of all turbulent flights fits the budget)."""
        if not self.winds:
            return max(self.n_steps_max, 1)
        return max(1, min(CHUNK_STEPS, NOISE_BUDGET_BYTES // (24 * len(self.winds))))


def pack(scenarios: Sequence[Scenario], config: ControllerConfig, vehicle: VehicleParams, *,
         limits: SafetyLimits, trajectory: Trajectory | None = None) -> Packed:
    """Arrays for flying each scenario with ``config`` on ``vehicle`` (``sitl.runner.run``)."""
    n = len(scenarios)
    max_prof = max([len(s.disturbances) for s in scenarios] + [1])
    max_fail = max([len(s.rotor_failures) for s in scenarios] + [1])
    p = Packed(cp=np.zeros((n, N_CP)), mem=np.zeros((n, N_MEM)), pp=np.zeros((n, lay.N_PP)),
               sp=np.zeros((n, lay.N_SP)), prof=np.zeros((n, max_prof, lay.N_PR)),
               fail=np.zeros((n, max_fail, lay.N_FA)), pulse=np.zeros((n, max_prof, lay.N_PU)),
               vs=np.zeros((n, lay.N_VS)), acc=np.zeros((n, lay.N_AC)), ref=np.zeros((0, N_TGT)),
               winds=[], n_steps_max=0)
    tables: dict[tuple, int] = {}
    chunks: list[np.ndarray] = []
    n_rows = 0
    # By the scenario's airframe ([plant] overrides: drag, yaw damping).
    cp_cache: dict[tuple[float | None, float | None], np.ndarray] = {}
    pp_cache: dict[tuple[tuple[float | None, float | None], float], np.ndarray] = {}
    for i, sc in enumerate(scenarios):
        rates = Rates(sc.plant_hz, config.position_hz, config.attitude_hz)
        dt = 1.0 / rates.plant_hz
        n_steps = round(sc.duration_s * rates.plant_hz)
        p.n_steps_max = max(p.n_steps_max, n_steps)
        drag = (sc.linear_drag_n_s_m, sc.yaw_damping_nm_s_rad)
        if drag not in cp_cache:
            model = sc.vehicle(vehicle)
            cp_cache[drag] = pack_controller(designed(config, model), model)
        p.cp[i] = cp_cache[drag]
        if (drag, dt) not in pp_cache:
            pp_cache[drag, dt] = lay.pack_plant(sc.vehicle(vehicle), dt, limits)
        p.pp[i], omega0 = scaled_plant(pp_cache[drag, dt], sc.uncertainty)

        key = (id(trajectory), sc.duration_s) if trajectory is not None else \
            (sc.trajectory_name, sc.duration_s)
        key = (*key, n_steps, rates.position_every, dt)
        if key not in tables:
            traj = trajectory or sc.trajectory()
            table = reference_table(traj, n_steps, rates.position_every, dt)
            tables[key] = n_rows
            chunks.append(table)
            n_rows += table.shape[0]
        sp = p.sp[i]
        sp[lay.SP_N_STEPS], sp[lay.SP_POS_EVERY] = n_steps, rates.position_every
        sp[lay.SP_ATT_EVERY] = rates.attitude_every
        sp[lay.SP_REF_ROW] = tables[key]
        sp[lay.SP_MAX_ERROR] = limits.max_error_m
        sp[lay.SP_METRICS_FROM] = sc.metrics_from_s

        profiles, failures = sc.disturbances, sc.rotor_failures
        for j, pr in enumerate(profiles):
            p.prof[i, j] = (pr.axis + (0 if pr.kind is Kind.FORCE else 3), _SHAPES[pr.shape],
                            pr.start_s, pr.magnitude, pr.duration_s)
        for j, rf in enumerate(failures):
            p.fail[i, j] = (rf.rotor - 1, rf.t_s)
        pulses = [pr for pr in profiles if pr.shape is Shape.PULSE]
        for j, pr in enumerate(pulses):
            nxt = min([q.start_s for q in profiles if q.start_s > pr.start_s] + [math.inf])
            p.pulse[i, j, lay.PU_START], p.pulse[i, j, lay.PU_END] = pr.start_s, nxt
            p.pulse[i, j, lay.PU_LAST_ABOVE] = math.nan
        sp[lay.SP_N_PROF], sp[lay.SP_N_FAIL], sp[lay.SP_N_PULSE] = (len(profiles), len(failures),
                                                              len(pulses))

        rng = np.random.default_rng(sc.seed) if sc.turbulence is not Turbulence.NONE else None
        wind = Wind(sc.wind_mean_ned_m_s, sc.turbulence, rng)  # type: ignore[arg-type]
        w0 = exogenous(0.0, profiles, wind.sample(dt), failures)     # draws as the reference
        disturbed = bool(profiles or failures or wind.turbulence is not Turbulence.NONE
                         or any(wind.mean_ned_m_s))
        sp[lay.SP_DISTURBED] = float(disturbed)
        sp[lay.SP_WIND:lay.SP_WIND + 3] = wind.mean_ned_m_s
        if wind.turbulence is not Turbulence.NONE:
            a, scale = wind_constants(wind, dt)
            sp[lay.SP_TURB], sp[lay.SP_WIND_A], sp[lay.SP_WIND_S] = 1.0, a, scale
            sp[lay.SP_NOISE_ROW] = len(p.winds)
            p.winds.append((len(p.winds), wind))
            p.vs[i, lay.VS_GUST:lay.VS_GUST + 3] = wind._gust

        x0 = hover_state(vehicle, pos_ned_m=sc.initial_pos_ned_m)
        vs = p.vs[i]
        vs[lay.VS_X:lay.VS_X + 12] = x0
        vs[lay.VS_OMEGA:lay.VS_OMEGA + 4] = omega0
        vs[lay.VS_W:lay.VS_W + 13] = w0
        vs[lay.VS_LANDED] = float(x0[4] >= 0.0)
        vs[lay.VS_K_END] = -1.0
        if n_steps == 0:
            vs[lay.VS_DONE] = 1.0
    p.ref = np.concatenate(chunks) if chunks else p.ref
    return p


_FACTORS = ("mass", "inertia", "thrust_coeff", "drag_coeff")


def scaled_plant(base: np.ndarray, uncertainty: tuple[tuple[str, float], ...],
                 ) -> tuple[np.ndarray, tuple[float, float, float, float]]:
    """PP row with ``Scenario.plant_params``' scale factors applied to ``base``, and the hover
    rotor speeds of that plant; the same products as ``VehicleParams.scaled`` (and its
    checks), without building a VehicleParams per flight."""
    f = dict(uncertainty)
    unknown = sorted(set(f) - set(_FACTORS))
    if unknown:
        raise ConfigError(f"unknown uncertainty factor(s): {', '.join(unknown)}")
    fm, fi = f.get("mass", 1.0), f.get("inertia", 1.0)
    fb, fd = f.get("thrust_coeff", 1.0), f.get("drag_coeff", 1.0)
    for name, v in (("mass", fm), ("inertia", fi), ("thrust_coeff", fb), ("drag_coeff", fd)):
        if isinstance(v, bool) or not isinstance(v, int | float) or not math.isfinite(v) \
                or v <= 0.0:
            raise ConfigError(f"uncertainty {name} must be a finite number > 0, got {v!r}")
    pp = base.copy()
    pp[lay.PP_M] = base[lay.PP_M] * fm
    pp[lay.PP_IXX] = base[lay.PP_IXX] * fi
    pp[lay.PP_IYY] = base[lay.PP_IYY] * fi
    pp[lay.PP_IZZ] = base[lay.PP_IZZ] * fi
    pp[lay.PP_IR] = base[lay.PP_IR] * fi
    pp[lay.PP_B] = base[lay.PP_B] * fb
    pp[lay.PP_D] = base[lay.PP_D] * fd
    wh = math.sqrt(float(pp[lay.PP_M]) * float(pp[lay.PP_G]) / (4.0 * float(pp[lay.PP_B])))
    return pp, (wh, wh, wh, wh)


def wind_constants(wind: Wind, dt: float) -> tuple[float, float]:
    """Gust decay per step and noise scale of ``Wind.sample``, computed as it does."""
    from sitl.disturbances import _SIGMA_M_S

    sigma = _SIGMA_M_S[wind.turbulence]
    m = wind.mean_ned_m_s
    speed = max(1.0, math.sqrt(m[0] ** 2 + m[1] ** 2 + m[2] ** 2))
    a = math.exp(-dt * speed / wind.length_m)
    return a, sigma * math.sqrt(1.0 - a * a)


def fly(p: Packed, *, log: np.ndarray | None = None, parallel: bool = True) -> float:
    """Run every flight of ``p`` to its end, in chunks; returns the wall time [s].

    ``log`` (shape (n, rows, N_LOG)) receives the position-rate log when given.
    """
    from sitl.fast import loop

    log_arr = log if log is not None else np.zeros((1, 1, lay.N_LOG))
    chunk = p.chunk_steps()
    noise = np.zeros((max(len(p.winds), 1), chunk, 3))
    warm(parallel)
    wall0 = time.perf_counter()
    for k0 in range(0, p.n_steps_max, chunk):
        for row, wind in p.winds:
            noise[row] = wind.rng.standard_normal((chunk, 3))
        args = (k0, k0 + chunk, p.cp, p.mem, p.pp, p.sp, p.prof, p.fail, p.pulse, p.vs, p.acc,
                p.ref, noise, log_arr, log is not None)
        if parallel:
            import numba

            with numba.parallel_chunksize(PARALLEL_CHUNK):
                loop.fly_batch(*args)
        else:
            for v in range(p.n):
                loop.fly(v, *args)
    return time.perf_counter() - wall0


_WARM: set[bool] = set()


def warm(parallel: bool = False) -> float:
    """Compile (first run) or load from the on-disk cache the loop kernel; returns seconds.

    Runs the kernel once on a finished one-vehicle batch, so timing a flight afterwards
    measures the flight only.
    """
    from sitl.fast import loop

    if parallel in _WARM:
        return 0.0
    t0 = time.perf_counter()
    from flightcore.fast import announce_compile

    announce_compile("parallel batch kernel" if parallel else "simulation kernels",
                     loop.fly_batch if parallel else loop.fly)
    vs = np.zeros((1, lay.N_VS))
    vs[0, lay.VS_DONE] = 1.0
    z = np.zeros
    args = (0, 0, z((1, N_CP)), z((1, N_MEM)), z((1, lay.N_PP)), z((1, lay.N_SP)),
            z((1, 1, lay.N_PR)), z((1, 1, lay.N_FA)), z((1, 1, lay.N_PU)), vs, z((1, lay.N_AC)),
            z((1, N_TGT)), z((1, 1, 3)), z((1, 1, lay.N_LOG)))
    for log_on in (False, True):
        if parallel:
            loop.fly_batch(*args, log_on)
        else:
            loop.fly(0, *args, log_on)
    _WARM.add(parallel)
    return time.perf_counter() - t0


def status_of(p: Packed, i: int) -> ExitStatus:
    return _STATUS[int(p.vs[i, lay.VS_STATUS])]


def sim_time_s(p: Packed, i: int) -> float:
    n_steps = int(p.sp[i, lay.SP_N_STEPS])
    return (int(p.vs[i, lay.VS_K_END]) + 1) * p.pp[i, lay.PP_DT] if n_steps else 0.0


def saturation_s(p: Packed, i: int) -> float:
    return p.vs[i, lay.VS_SAT_TICKS] * int(p.sp[i, lay.SP_ATT_EVERY]) * p.pp[i, lay.PP_DT]


def run_one(scenario: Scenario, config: ControllerConfig, vehicle: VehicleParams, *,
            controller_name: str | None, limits: SafetyLimits,
            trajectory: Trajectory | None) -> RunResult:
    """``sitl.runner.run`` on the compiled engine: the same RunResult (log and metrics)."""
    from sitl.results import LOG_COLUMNS, RunResult, metrics_of

    designed(config, scenario.vehicle(vehicle))            # gain design is not loop time
    warm()                                                 # nor compiling / cache loading
    wall0 = time.perf_counter()
    p = pack([scenario], config, vehicle, limits=limits, trajectory=trajectory)
    n_rows = max(-(-p.n_steps_max // int(p.sp[0, lay.SP_POS_EVERY])), 1)
    log = np.zeros((1, n_rows, len(LOG_COLUMNS)))
    fly(p, log=log, parallel=False)
    wall = time.perf_counter() - wall0
    rows = log[0, :int(p.acc[0, lay.AC_N_ALL])].copy()
    dt = p.pp[0, lay.PP_DT]
    pos_every = int(p.sp[0, lay.SP_POS_EVERY])
    metrics = metrics_of(rows, scenario, status_of(p, 0), sim_time_s(p, 0), wall,
                       pos_every * dt, saturation_s(p, 0))
    return RunResult(scenario.name, controller_name or config.kind.value, rows, metrics)


def metrics(p: Packed, i: int, wall_s: float) -> Metrics:
    """``sitl.runner.Metrics`` of flight ``i`` from the accumulators (no log needed).

    Same definitions as ``sitl.results.metrics_of``; the sums run in tick order where numpy sums
    pairwise, so RMSEs can differ from the log-based ones in the last bits.
    """
    from sitl.results import Metrics

    acc = p.acc[i]
    nan = math.nan
    n_sel, n_all = acc[lay.AC_N_SEL], acc[lay.AC_N_ALL]
    log_dt = int(p.sp[i, lay.SP_POS_EVERY]) * p.pp[i, lay.PP_DT]
    pulses = []
    for j in range(int(p.sp[i, lay.SP_N_PULSE])):
        pu = p.pulse[i, j]
        if pu[lay.PU_N] == 0.0:
            continue
        above = pu[lay.PU_LAST_ABOVE]
        recovery = float(above + log_dt - pu[lay.PU_START]) if above == above else 0.0
        pulses.append((float(pu[lay.PU_START]), float(pu[lay.PU_PEAK]), recovery))
    sim = sim_time_s(p, i)
    return Metrics(
        rmse_m=math.sqrt(acc[lay.AC_SUMSQ_SEL] / n_sel) if n_sel else nan,
        max_error_m=float(acc[lay.AC_MAX_SEL]) if n_sel else nan,
        rmse_all_m=math.sqrt(acc[lay.AC_SUMSQ_ALL] / n_all) if n_all else nan,
        max_tilt_deg=float(acc[lay.AC_MAX_TILT]) if n_all else nan,
        saturation_s=saturation_s(p, i), sim_time_s=sim, wall_time_s=wall_s,
        realtime_factor=sim / wall_s if wall_s > 0 else nan,
        exit_status=status_of(p, i).value, pulses=tuple(pulses))
