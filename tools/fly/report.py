"""The end-of-flight summary: a text table and the ``--json`` document."""

from __future__ import annotations

import math
from typing import Any

from tools.fly.commander import FlightResult


def _num(v: float, nd: int | None = None) -> float | None:
    """JSON number: None for NaN/inf; rounded to ``nd`` digits when given (metres never are)."""
    if not math.isfinite(v):
        return None
    return v if nd is None else round(v, nd)


def to_json(r: FlightResult) -> dict[str, Any]:
    """Machine-readable summary: ``ok``, ``rmse_m``, ``max_error_m``, ``duration_s``, ..."""
    e = r.error
    return {
        "ok": r.ok, "reason": r.reason, "trajectory": r.label, "mode": r.mode,
        "rmse_m": _num(e.rmse_m), "max_error_m": _num(e.max_error_m),
        "error_kind": "cross_track" if r.mode == "mission" else "position",
        "error_samples": e.samples, "telemetry_rate_hz": _num(e.rate_hz, 1),
        "error_clock": e.clock, "duration_s": round(r.duration_s, 2),
        "phases_s": dict(r.phases), "landed": r.landed, "tlog": r.tlog,
        "setpoints_sent": r.setpoints_sent, **{k: _num(v) for k, v in r.extra.items()},
    }


def render_text(r: FlightResult) -> str:
    """Human summary table."""
    e = r.error
    what = "cross-track error" if r.mode == "mission" else "tracking error"
    lines = [f"flight {'OK' if r.ok else 'FAILED'}: {r.label} ({r.mode})"
             + ("" if r.ok else f" - {r.reason}")]
    if e.samples:
        lines.append(f"  {what}: RMSE {e.rmse_m:.3f} m, max {e.max_error_m:.3f} m "
                     f"({e.samples} LOCAL_POSITION_NED samples at {e.rate_hz:.0f} Hz, "
                     f"{e.clock} clock)")
    if "target_rmse_m" in r.extra:
        lines.append(f"  vs the vehicle's own POSITION_TARGET_LOCAL_NED (controller only): RMSE "
                     f"{r.extra['target_rmse_m']:.3f} m, max {r.extra['target_max_error_m']:.3f} m"
                     f" ({r.extra['target_samples']:.0f} samples)")
    lines.append("  phase        time [s]")
    lines += [f"  {name:<12} {t:8.2f}" for name, t in r.phases]
    lines.append(f"  {'total':<12} {r.duration_s:8.2f}")
    armed = any(name == "arm" for name, _ in r.phases)
    state = ("yes" if r.landed else "NO") if armed else "vehicle never armed"
    lines.append(f"  landed and disarmed: {state}; setpoints sent: {r.setpoints_sent}")
    if r.tlog:
        lines.append(f"  tlog: {r.tlog}")
    return "\n".join(lines)
