"""Tracking error from the vehicle's own telemetry.

Each LOCAL_POSITION_NED sample is compared with the setpoint the commander was sending at the
sample's time. The sample time is the vehicle's ``time_boot_ms`` mapped onto our clock by the
smallest observed receive delay (removes our receive jitter); when the vehicle clock does not run
at wall rate (a faster-than-real-time SITL), receipt times are used instead.
"""

from __future__ import annotations

import itertools
import math
from collections import deque
from collections.abc import Callable, Sequence
from typing import NamedTuple

from tools.fly.link import ClockSample, PosSample

Vec3 = tuple[float, float, float]


class ErrorStats(NamedTuple):
    """Position tracking error [m] over ``samples`` telemetry samples spanning ``span_s`` [s]."""

    rmse_m: float
    max_error_m: float
    samples: int
    span_s: float
    clock: str            # "vehicle" or "receipt"

    @property
    def rate_hz(self) -> float:
        return (self.samples - 1) / self.span_s if self.samples > 1 and self.span_s > 0 else 0.0


EMPTY = ErrorStats(math.nan, math.nan, 0, 0.0, "none")


def sample_times(samples: Sequence[PosSample], window_s: float = 0.5,
                 clock: Sequence[ClockSample] = ()) -> tuple[list[float], str]:
    """Best estimate of each sample's time on our monotonic clock [s] and which clock it used.

    With TIMESYNC round trips (``clock``, RTT under 10 ms) the vehicle's ``time_boot_ms`` is
    mapped by the offset of the quickest round trip within 3 s ("timesync"). Otherwise by the
    smallest receive delay (t_rx - t_boot) among samples within ``window_s`` [s] of each one
    ("vehicle"): that removes our receive jitter and follows a drifting vehicle clock, but
    counts any constant delay between the vehicle's time stamp and its send as lag.
    """
    if len(samples) < 2:
        return [s.t_rx_s for s in samples], "receipt"
    rx_span = samples[-1].t_rx_s - samples[0].t_rx_s
    boot_span = samples[-1].t_boot_s - samples[0].t_boot_s
    if rx_span <= 0.5 or abs(boot_span / rx_span - 1.0) > 0.02:
        return [s.t_rx_s for s in samples], "receipt"
    good = sorted((c for c in clock if c.rtt_s < 0.01), key=lambda c: c.t_s)
    if good:
        out = []
        for s in samples:
            near = [c for c in good if abs(c.t_s - s.t_rx_s) <= 3.0] or good
            best = min(near, key=lambda c: c.rtt_s)
            out.append(s.t_boot_s - best.offset_s)
        return out, "timesync"
    delay = [s.t_rx_s - s.t_boot_s for s in samples]
    times: list[float] = []
    lo = hi = 0
    window: deque[int] = deque()          # indices with increasing delay (sliding minimum)
    n = len(samples)
    for s in samples:
        while hi < n and samples[hi].t_rx_s <= s.t_rx_s + window_s:
            while window and delay[window[-1]] >= delay[hi]:
                window.pop()
            window.append(hi)
            hi += 1
        while samples[lo].t_rx_s < s.t_rx_s - window_s:
            lo += 1
        while window[0] < lo:
            window.popleft()
        times.append(s.t_boot_s + delay[window[0]])
    return times, "vehicle"


def errors(samples: Sequence[PosSample], ref_at: Callable[[float], Vec3], t0_s: float,
           t1_s: float, clock_samples: Sequence[ClockSample] = ()
           ) -> tuple[list[float], list[float], str]:
    """(plan times [s], errors [m], clock) of samples whose time lies in [t0_s, t1_s].

    ``ref_at(plan_time_s)`` gives the commanded position; plan time = clock time - t0_s.
    """
    times, clock = sample_times(samples, clock=clock_samples)
    ts: list[float] = []
    errs: list[float] = []
    for s, t in zip(samples, times, strict=True):
        if t0_s <= t <= t1_s:
            ts.append(t - t0_s)
            errs.append(math.dist(s.pos_ned_m, ref_at(t - t0_s)))
    return ts, errs, clock


def stats(ts: Sequence[float], errs: Sequence[float], clock: str) -> ErrorStats:
    """RMSE and maximum of ``errs``."""
    if not errs:
        return EMPTY
    rmse = math.sqrt(sum(e * e for e in errs) / len(errs))
    return ErrorStats(rmse, max(errs), len(errs), ts[-1] - ts[0], clock)


def path_distance(p: Vec3, polyline: Sequence[Vec3]) -> float:
    """Shortest distance [m] from ``p`` to a polyline (cross-track error for missions)."""
    if len(polyline) == 1:
        return math.dist(p, polyline[0])
    best = math.inf
    for a, b in itertools.pairwise(polyline):
        ab = [bb - aa for aa, bb in zip(a, b, strict=True)]
        ap = [pp - aa for aa, pp in zip(a, p, strict=True)]
        den = sum(c * c for c in ab)
        u = 0.0 if den == 0 else min(max(sum(x * y for x, y in zip(ab, ap, strict=True)) / den,
                                         0.0), 1.0)
        q = tuple(aa + u * c for aa, c in zip(a, ab, strict=True))
        best = min(best, math.dist(p, q))
    return best


def against_targets(samples: Sequence[PosSample], targets: Sequence[PosSample]) -> ErrorStats:
    """Controller-only error: each POSITION_TARGET_LOCAL_NED against LOCAL_POSITION_NED
    linearly interpolated to the target's ``time_boot_ms`` (both on the vehicle's clock)."""
    if len(samples) < 2 or not targets:
        return EMPTY
    tb = [s.t_boot_s for s in samples]
    errs: list[float] = []
    ts: list[float] = []
    j = 0
    for tgt in targets:
        t = tgt.t_boot_s
        if not tb[0] <= t <= tb[-1]:
            continue
        while j + 1 < len(tb) - 1 and tb[j + 1] < t:
            j += 1
        a, b = samples[j], samples[j + 1]
        span = b.t_boot_s - a.t_boot_s
        u = 0.0 if span <= 0 else min(max((t - a.t_boot_s) / span, 0.0), 1.0)
        pos = tuple(pa + u * (pb - pa) for pa, pb in zip(a.pos_ned_m, b.pos_ned_m, strict=True))
        errs.append(math.dist(pos, tgt.pos_ned_m))
        ts.append(t)
    return stats(ts, errs, "vehicle")
