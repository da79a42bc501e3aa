"""``flightcore log report``: tracking error, rates and a self-contained HTML report.

Callable from Python (the ``flightcore demo`` command uses it on its recorded tlog)::

    from tools.logs.report import tracking_error, write_report
    report = write_report("flight.tlog", Path("out/report"))
    report.tracking.position.stats("norm").rmse      # metres
"""

from __future__ import annotations

import base64
import html
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from tools.logs.plots import ErrorPanel, ModeBand, Track
from tools.logs.rates import RateStats, rate_over_time, rate_stats
from tools.logs.reader import Tlog, read_tlog
from tools.logs.summary import Summary, summarize
from tools.logs.tracking import Quantity, TrackingError, TrackingSeries, tracking_error

__all__ = ["Report", "tracking_error", "write_report"]

_EARTH_R = 6_378_137.0
_DEG_QUANTITIES = (Quantity.ATTITUDE, Quantity.RATES)


@dataclass(frozen=True)
class Figure:
    """One PNG of the report."""

    name: str
    caption: str
    png: bytes


@dataclass(frozen=True)
class Report:
    """What :func:`write_report` produced.

    Attributes
    ----------
    html : Path
        The self-contained report (PNG plots embedded).
    images : tuple of Path
        The same plots as files.
    summary : Summary
    tracking : TrackingError or None
        None when the log has no setpoints with their actuals.
    rates : tuple of RateStats
    """

    html: Path
    images: tuple[Path, ...]
    summary: Summary
    tracking: TrackingError | None
    rates: tuple[RateStats, ...]

    def text_lines(self) -> list[str]:
        """Tracking RMSE/max per quantity, for the terminal."""
        if self.tracking is None:
            return ["tracking error: no setpoints (POSITION_TARGET_LOCAL_NED, ATTITUDE_TARGET, "
                    "POSITION_TARGET_GLOBAL_INT) with their actuals in this log"]
        lines = []
        for s in self.tracking.series:
            scale, unit = _display(s)
            parts = [f"{a.axis} {a.rmse * scale:.4g}" for a in s.overall]
            norm = s.stats("norm")
            lines.append(f"{s.quantity.value:<10s} RMSE [{unit}]: {', '.join(parts)}; "
                         f"max |error| {norm.max_abs * scale:.4g} {unit} (n={norm.n})")
        return lines


def _display(s: TrackingSeries) -> tuple[float, str]:
    if s.quantity in _DEG_QUANTITIES:
        return 180.0 / math.pi, "deg" if s.quantity is Quantity.ATTITUDE else "deg/s"
    return 1.0, s.units


def _bands(summary: Summary, sysid: int | None) -> list[ModeBand]:
    modes = [m for m in summary.modes if sysid is None or m.sysid == sysid]
    if sysid is None and modes:
        modes = [m for m in modes if m.sysid == modes[0].sysid]
    return [ModeBand(m.t, modes[i + 1].t if i + 1 < len(modes) else summary.duration_s, m.mode)
            for i, m in enumerate(modes)]


def _local_from_global(log: Tlog) -> tuple[np.ndarray, np.ndarray] | None:
    gp = log.get("GLOBAL_POSITION_INT")
    if gp is None or len(gp) == 0:
        return None
    lat = gp["lat"] * 1e-7
    lon = gp["lon"] * 1e-7
    ok = (lat != 0) | (lon != 0)
    if not ok.any():
        return None
    lat0, lon0 = lat[ok][0], lon[ok][0]
    north = np.radians(lat - lat0) * _EARTH_R
    east = np.radians(lon - lon0) * _EARTH_R * math.cos(math.radians(lat0))
    down = -gp["relative_alt"] * 1e-3
    ned = np.stack([north, east, down], axis=1).astype(np.float64)
    ned[~ok] = np.nan
    return gp.t, ned


def _figures(log: Tlog, summary: Summary, tracking: TrackingError | None,
             t0: float) -> list[Figure]:
    from tools.logs import plots

    sysid = tracking.sysid if tracking is not None else None
    bands = _bands(summary, sysid)
    figs: list[Figure] = []
    pos = tracking.position if tracking is not None else None
    glob = tracking.global_position if tracking is not None else None
    ned_labels = ("north", "east", "down")
    if pos is not None:
        track = Track("position vs setpoint (LOCAL_NED)", pos.t - t0, pos.actual, pos.target,
                      ned_labels, "m")
    elif glob is not None:
        track = Track("position vs navigation target (GLOBAL_POSITION_INT vs "
                      "POSITION_TARGET_GLOBAL_INT, NED from first fix)", glob.t - t0,
                      glob.actual, glob.target, ned_labels, "m")
    elif (lp := log.get("LOCAL_POSITION_NED")) is not None and len(lp):
        actual = np.stack([lp[k].astype(np.float64) for k in ("x", "y", "z")], axis=1)
        track = Track("position (LOCAL_POSITION_NED; no setpoints in log)", lp.t - t0, actual,
                      None, ned_labels, "m")
    elif (g := _local_from_global(log)) is not None:
        track = Track("position from GLOBAL_POSITION_INT (local NED from first fix)",
                      g[0] - t0, g[1], None, ned_labels, "m")
    else:
        track = None
    if track is not None:
        figs.append(Figure("position", track.title, plots.plot_track(track, bands)))
        figs.append(Figure("path3d", "3-D path", plots.plot_path3d(
            track.actual, track.target, "3-D path (up = −down)")))
    att = tracking.attitude if tracking is not None else None
    deg = 180.0 / math.pi
    if att is not None:
        figs.append(Figure("attitude", "attitude vs setpoint", plots.plot_track(Track(
            "attitude vs setpoint (ATTITUDE vs ATTITUDE_TARGET)", att.t - t0,
            att.actual * deg, att.target * deg, att.axes, "deg"), bands)))
    elif (a := log.get("ATTITUDE")) is not None and len(a):
        actual = np.stack([a[k].astype(np.float64) for k in ("roll", "pitch", "yaw")], axis=1)
        figs.append(Figure("attitude", "attitude", plots.plot_track(Track(
            "attitude (ATTITUDE; no setpoints in log)", a.t - t0, actual * deg, None,
            ("roll", "pitch", "yaw"), "deg"), bands)))
    panels = []
    for s in (tracking.series if tracking is not None else ()):
        scale, unit = _display(s)
        panels.append(ErrorPanel(s.quantity.value, s.t - t0, s.error * scale, s.norm * scale,
                                 s.axes, unit))
    if not panels and (nav := log.get("NAV_CONTROLLER_OUTPUT")) is not None and len(nav):
        err = np.stack([nav[k].astype(np.float64) for k in
                        ("alt_error", "xtrack_error", "aspd_error")], axis=1)
        panels.append(ErrorPanel("autopilot-reported (NAV_CONTROLLER_OUTPUT)", nav.t - t0, err,
                                 np.full(len(nav), np.nan), ("alt m", "xtrack m", "aspd m/s"),
                                 "m, m/s"))
    if panels:
        figs.append(Figure("errors", "tracking error over time", plots.plot_errors(panels,
                                                                                   bands)))
    top = sorted(log.tables.values(), key=lambda tb: -len(tb))[:8]
    bin_s = max(1.0, round(summary.duration_s / 150.0))
    series = [(tb.name, *rate_over_time(tb, int(t0 * 1e6), bin_s)) for tb in top]
    intervals = [(tb.name, np.diff(tb.t_us.astype(np.int64)) * 1e-3) for tb in top
                 if len(tb) > 2]
    figs.append(Figure("rates", "message rates and arrival jitter",
                       plots.plot_rates(series, intervals, bin_s)))
    return figs


def _table(headers: list[str], rows: list[list[str]]) -> str:
    head = "".join(f"<th>{html.escape(h)}</th>" for h in headers)
    body = "".join("<tr>" + "".join(f"<td>{html.escape(c)}</td>" for c in r) + "</tr>"
                   for r in rows)
    return f"<table><thead><tr>{head}</tr></thead><tbody>{body}</tbody></table>"


def _fmt(x: float, scale: float = 1.0) -> str:
    return "–" if not math.isfinite(x) else f"{x * scale:.4g}"


def _tracking_html(tracking: TrackingError | None) -> str:
    if tracking is None:
        return ("<p>No setpoints with their actuals in this log (needs POSITION_TARGET_LOCAL_NED"
                " with LOCAL_POSITION_NED, ATTITUDE_TARGET with ATTITUDE, or "
                "POSITION_TARGET_GLOBAL_INT with GLOBAL_POSITION_INT).</p>")
    parts = [f"<p>Vehicle system {tracking.sysid}. Error = actual − setpoint, setpoint "
             "interpolated to each actual sample on the vehicle clock.</p>"]
    for s in tracking.series:
        scale, unit = _display(s)
        names = [*s.axes, "norm"]
        headers = ["mode", "n"] + [f"{a} {k}" for a in names for k in ("RMSE", "max")]
        rows = []
        for mode, n, stats in (("all", s.overall[0].n, s.overall),
                               *((m.mode, m.n, m.axes) for m in s.by_mode)):
            rows.append([mode, str(n)] + [_fmt(v, scale) for a in stats
                                          for v in (a.rmse, a.max_abs)])
        parts.append(f"<h3>{html.escape(s.quantity.value)} [{unit}]</h3>")
        parts.append(_table(headers, rows))
    return "".join(parts)


_CSS = """body{font-family:system-ui,sans-serif;margin:2em;max-width:1150px;color:#222}
table{border-collapse:collapse;margin:.5em 0 1.5em;font-size:13px}
td,th{border:1px solid #ccc;padding:3px 8px;text-align:right}th{background:#f2f2f2}
td:first-child,th:first-child{text-align:left}img{max-width:100%;border:1px solid #ddd}
figure{margin:1.5em 0}.warn{color:#a40}"""


def _html(log: Tlog, s: Summary, tracking: TrackingError | None, rates: tuple[RateStats, ...],
          figs: list[Figure]) -> str:
    overview = _table(["item", "value"], [
        ["file", s.file], ["start (UTC)", s.start_utc], ["duration", f"{s.duration_s:.1f} s"],
        ["messages", f"{s.messages_total} (+ {s.bad_data} BAD_DATA)"],
        ["sources", "; ".join(f"{v.sysid}/{v.compid} {v.autopilot_name} {v.type_name}"
                              for v in s.vehicles)],
        ["link loss", "; ".join(f"{x.sysid}/{x.compid}: {x.lost} ({x.loss_pct:.2f} %)"
                                for x in s.links)],
        ["modes", " → ".join(f"{m.mode} ({m.t:.1f} s)" for m in s.modes) or "–"],
        ["arming", ", ".join(f"{'armed' if a.armed else 'disarmed'} {a.t:.1f} s"
                             for a in s.arming) or "–"],
    ])
    rate_rows = [[r.name, f"{r.sysid}/{r.compid}", str(r.count), _fmt(r.rate_hz),
                  _fmt(r.median_dt_ms), _fmt(r.jitter_ms), _fmt(r.p99_dt_ms), _fmt(r.max_gap_s)]
                 for r in rates]
    images = "".join(
        f'<figure><img alt="{html.escape(f.caption)}" src="data:image/png;base64,'
        f'{base64.b64encode(f.png).decode()}"><figcaption>{html.escape(f.caption)}'
        f"</figcaption></figure>" for f in figs)
    texts = _table(["t [s]", "sys", "severity", "text"],
                   [[f"{x.t:.2f}", str(x.sysid), x.severity, x.text] for x in s.statustext])
    warnings = "".join(f'<p class="warn">{html.escape(w)}</p>' for w in s.warnings)
    return (f"<!DOCTYPE html><html><head><meta charset='utf-8'><title>flightcore log report: "
            f"{html.escape(log.path.name)}</title><style>{_CSS}</style></head><body>"
            f"<h1>Log report: {html.escape(log.path.name)}</h1>{warnings}"
            f"<h2>Overview</h2>{overview}<h2>Tracking error</h2>{_tracking_html(tracking)}"
            f"<h2>Plots</h2>{images}<h2>Message rates and jitter</h2>"
            + _table(["type", "source", "count", "rate Hz", "median dt ms", "jitter ms",
                      "p99 dt ms", "max gap s"], rate_rows)
            + f"<h2>Status text</h2>{texts}</body></html>")


def write_report(log: Tlog | str | Path, out_dir: str | Path, *,
                 sysid: int | None = None) -> Report:
    """Analyse a log and write ``report.html`` (plots embedded) and the PNGs into ``out_dir``.

    Parameters
    ----------
    log : Tlog, str or Path
        A decoded log, or the path of a tlog to read.
    out_dir : str or Path
        Output directory (created).
    sysid : int, optional
        Vehicle to analyse (default: the one sending setpoints).

    Returns
    -------
    Report
    """
    if not isinstance(log, Tlog):
        log = read_tlog(log)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    summary = summarize(log)
    tracking = tracking_error(log, sysid)
    rates = rate_stats(log)
    t0 = log.time_range_us[0] * 1e-6
    figs = _figures(log, summary, tracking, t0)
    images = []
    for f in figs:
        path = out / f"{f.name}.png"
        path.write_bytes(f.png)
        images.append(path)
    page = out / "report.html"
    page.write_text(_html(log, summary, tracking, rates, figs), encoding="utf-8")
    return Report(html=page, images=tuple(images), summary=summary, tracking=tracking,
                  rates=rates)
