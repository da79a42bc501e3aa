"""``flightcore log summary``: what is in a log, who sent it, how it flew, what it said."""

from __future__ import annotations

import datetime as dt
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from bridge.modenames import (
    AUTOPILOT_NAMES,
    MAV_MODE_FLAG_SAFETY_ARMED,
    MAV_TYPE_NAMES,
    is_vehicle,
    mode_name,
)
from tools.logs.reader import Status, Tlog

_SEVERITY = ("EMERGENCY", "ALERT", "CRITICAL", "ERROR", "WARNING", "NOTICE", "INFO", "DEBUG")
_RADIO = (ord("3"), ord("D"))     # SiK radio status source, not counted for loss by pymavlink


@dataclass(frozen=True)
class Vehicle:
    """One HEARTBEAT source."""

    sysid: int
    compid: int
    autopilot: int
    autopilot_name: str
    mav_type: int
    type_name: str
    heartbeats: int
    is_vehicle: bool


@dataclass(frozen=True)
class TypeStats:
    """Count and mean rate of one message type (rate over the type's own time span)."""

    name: str
    count: int
    rate_hz: float


@dataclass(frozen=True)
class LinkLoss:
    """Sequence-number loss of one (sysid, compid) source, as pymavlink counts it."""

    sysid: int
    compid: int
    received: int
    lost: int

    @property
    def loss_pct(self) -> float:
        """Lost / (received + lost), percent."""
        total = self.received + self.lost
        return 100.0 * self.lost / total if total else 0.0


@dataclass(frozen=True)
class ModeChange:
    """A flight-mode change of a vehicle (t in seconds from the log start)."""

    t: float
    sysid: int
    mode: str


@dataclass(frozen=True)
class ArmEvent:
    """An arm or disarm of a vehicle (t in seconds from the log start)."""

    t: float
    sysid: int
    armed: bool


@dataclass(frozen=True)
class StatusText:
    """One STATUSTEXT (t in seconds from the log start)."""

    t: float
    sysid: int
    severity: str
    text: str


@dataclass(frozen=True)
class Summary:
    """Everything ``log summary`` reports."""

    file: str
    size_bytes: int
    start_utc: str
    duration_s: float
    messages_total: int
    bad_data: int
    unknown: dict[int, int]
    truncated: bool
    counts: dict[str, int]
    types: tuple[TypeStats, ...]
    vehicles: tuple[Vehicle, ...]
    links: tuple[LinkLoss, ...]
    modes: tuple[ModeChange, ...]
    arming: tuple[ArmEvent, ...]
    statustext: tuple[StatusText, ...]
    warnings: tuple[str, ...]

    def to_json(self) -> dict[str, Any]:
        """A JSON-ready dict (``messages_total``, ``counts``, ``duration_s``, ``modes``, ...)."""
        out = asdict(self)
        out["unknown"] = {str(k): v for k, v in self.unknown.items()}
        out["links"] = [{**asdict(x), "loss_pct": round(x.loss_pct, 3)} for x in self.links]
        return out


def _vehicles(log: Tlog) -> tuple[Vehicle, ...]:
    hb = log.get("HEARTBEAT")
    if hb is None:
        return ()
    out = []
    keys = np.unique(np.stack([hb.sysid, hb.compid], axis=1), axis=0)
    for sysid, compid in keys.tolist():
        sel = (hb.sysid == sysid) & (hb.compid == compid)
        ap = int(np.bincount(hb["autopilot"][sel]).argmax())
        ty = int(np.bincount(hb["type"][sel]).argmax())
        out.append(Vehicle(sysid=sysid, compid=compid, autopilot=ap,
                           autopilot_name=AUTOPILOT_NAMES.get(ap, f"autopilot {ap}"),
                           mav_type=ty, type_name=MAV_TYPE_NAMES.get(ty, f"type {ty}"),
                           heartbeats=int(sel.sum()), is_vehicle=is_vehicle(ap, ty, compid)))
    return tuple(out)


def _links(log: Tlog) -> tuple[LinkLoss, ...]:
    ev = log.events
    ok = ev.status == Status.DECODED     # pymavlink skips BAD_DATA and unknown ids
    ok &= ~((ev.sysid == _RADIO[0]) & (ev.compid == _RADIO[1]))
    out = []
    src = ev.sysid.astype(np.int64) * 256 + ev.compid
    for key in np.unique(src[ok]).tolist():
        seq = ev.seq[ok & (src == key)].astype(np.int64)
        lost = int(((seq[1:] - seq[:-1] - 1) % 256).sum()) if seq.shape[0] > 1 else 0
        out.append(LinkLoss(sysid=key // 256, compid=key % 256, received=int(seq.shape[0]),
                            lost=lost))
    return tuple(out)


def mode_timeline(log: Tlog, t0_us: int) -> tuple[tuple[ModeChange, ...], tuple[ArmEvent, ...]]:
    """Mode changes and arm/disarm events from vehicle HEARTBEATs."""
    hb = log.get("HEARTBEAT")
    if hb is None:
        return (), ()
    modes: list[ModeChange] = []
    arming: list[ArmEvent] = []
    last: dict[int, tuple[str, bool]] = {}
    cols = (hb["autopilot"], hb["type"], hb["base_mode"], hb["custom_mode"])
    for i, (ap, ty, base, custom) in enumerate(zip(*(c.tolist() for c in cols), strict=True)):
        sysid, compid = int(hb.sysid[i]), int(hb.compid[i])
        if not is_vehicle(ap, ty, compid):
            continue
        t = (int(hb.t_us[i]) - t0_us) * 1e-6
        mode = mode_name(ap, ty, base, custom)
        armed = bool(base & MAV_MODE_FLAG_SAFETY_ARMED)
        prev = last.get(sysid)
        if prev is None or prev[0] != mode:
            modes.append(ModeChange(t=round(t, 6), sysid=sysid, mode=mode))
        if (prev is None and armed) or (prev is not None and prev[1] != armed):
            arming.append(ArmEvent(t=round(t, 6), sysid=sysid, armed=armed))
        last[sysid] = (mode, armed)
    return tuple(modes), tuple(arming)


def summarize(log: Tlog) -> Summary:
    """Build the summary of a decoded log."""
    t0, t1 = log.time_range_us
    types = []
    for name, n in log.counts.items():
        table = log.get(name)
        span = (int(table.t_us[-1]) - int(table.t_us[0])) * 1e-6 if table is not None else 0.0
        types.append(TypeStats(name=name, count=n,
                               rate_hz=round((n - 1) / span, 3) if span > 0 else 0.0))
    modes, arming = mode_timeline(log, t0)
    texts: list[StatusText] = []
    st = log.get("STATUSTEXT")
    if st is not None:
        for i in range(len(st)):
            sev = int(st["severity"][i])
            texts.append(StatusText(t=round((int(st.t_us[i]) - t0) * 1e-6, 6),
                                    sysid=int(st.sysid[i]),
                                    severity=_SEVERITY[sev] if sev < 8 else str(sev),
                                    text=str(st["text"][i])))
    try:
        start = dt.datetime.fromtimestamp(t0 * 1e-6, tz=dt.UTC).isoformat(timespec="seconds")
    except (ValueError, OverflowError, OSError):     # garbage timestamps (see warnings)
        start = f"invalid ({t0} µs)"
    return Summary(
        file=str(log.path), size_bytes=log.size, start_utc=start,
        duration_s=round((t1 - t0) * 1e-6, 6), messages_total=log.messages_total,
        bad_data=log.bad_data, unknown=log.unknown, truncated=log.trailing > 0,
        counts=log.counts, types=tuple(types), vehicles=_vehicles(log), links=_links(log),
        modes=modes, arming=arming, statustext=tuple(texts), warnings=log.warnings,
    )


def render_text(s: Summary) -> str:
    """Human-readable summary."""
    lines = [
        f"{s.file}: {s.size_bytes / 1e6:.2f} MB, start {s.start_utc}, "
        f"duration {s.duration_s:.1f} s",
        f"messages {s.messages_total} (+ {s.bad_data} BAD_DATA"
        + (f", {sum(s.unknown.values())} unknown ids" if s.unknown else "") + ")"
        + (", TRUNCATED" if s.truncated else ""),
        "",
        "sources:",
    ]
    for v in s.vehicles:
        kind = "vehicle" if v.is_vehicle else "other"
        lines.append(f"  {v.sysid:3d}/{v.compid:<3d} {v.autopilot_name:<20s} {v.type_name:<18s}"
                     f" {v.heartbeats:6d} heartbeats  ({kind})")
    lines += ["", "link loss (sequence gaps):"]
    for link in s.links:
        lines.append(f"  {link.sysid:3d}/{link.compid:<3d} received {link.received:8d}  "
                     f"lost {link.lost:6d}  ({link.loss_pct:.2f} %)")
    lines += ["", f"{'message':<32s} {'count':>8s} {'rate Hz':>9s}"]
    for ts in s.types:
        lines.append(f"{ts.name:<32s} {ts.count:8d} {ts.rate_hz:9.2f}")
    lines += ["", "modes:"]
    lines += [f"  {m.t:9.2f} s  sys {m.sysid}  {m.mode}" for m in s.modes] or ["  (none)"]
    lines += ["", "arming:"]
    lines += [f"  {a.t:9.2f} s  sys {a.sysid}  {'ARMED' if a.armed else 'disarmed'}"
              for a in s.arming] or ["  (none)"]
    lines += ["", "status text:"]
    lines += [f"  {x.t:9.2f} s  sys {x.sysid}  {x.severity:<9s} {x.text}"
              for x in s.statustext] or ["  (none)"]
    if s.warnings:
        lines += ["", *(f"warning: {w}" for w in s.warnings)]
    return "\n".join(lines)
