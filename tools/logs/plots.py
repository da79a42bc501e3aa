"""PNG plots for the log report (matplotlib's object API, no pyplot global state)."""

from __future__ import annotations

import io
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

_ACTUAL, _TARGET = "#1f77b4", "#d62728"


@dataclass(frozen=True)
class ModeBand:
    """A flight-mode interval, seconds from the log start."""

    start: float
    end: float
    mode: str


@dataclass(frozen=True)
class Track:
    """Three axes of one quantity over time (seconds from the log start).

    Attributes
    ----------
    title : str
    t : numpy.ndarray
    actual : numpy.ndarray, shape (n, 3)
    target : numpy.ndarray or None, shape (n, 3)
    labels : tuple of str
    unit : str
        Display unit (values already scaled to it).
    """

    title: str
    t: np.ndarray
    actual: np.ndarray
    target: np.ndarray | None
    labels: tuple[str, ...]
    unit: str


@dataclass(frozen=True)
class ErrorPanel:
    """Error components (and norm) of one quantity over time."""

    title: str
    t: np.ndarray
    error: np.ndarray
    norm: np.ndarray
    labels: tuple[str, ...]
    unit: str


def _figure(width: float, height: float) -> Any:
    from matplotlib.figure import Figure

    return Figure(figsize=(width, height), dpi=100, layout="constrained")


def _png(fig: Any) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png")
    return buf.getvalue()


def _mode_colors(bands: Sequence[ModeBand]) -> dict[str, Any]:
    from matplotlib import colormaps

    cmap = colormaps["tab10"]
    return {m: cmap(i % 10) for i, m in enumerate(dict.fromkeys(b.mode for b in bands))}


def _bands(ax: Any, bands: Sequence[ModeBand], legend: bool) -> None:
    from matplotlib.patches import Patch

    colors = _mode_colors(bands)
    for b in bands:
        ax.axvspan(b.start, b.end, color=colors[b.mode], alpha=0.13, lw=0)
    if legend and colors:
        handles = [Patch(color=c, alpha=0.35, label=m) for m, c in colors.items()]
        # add_artist keeps this legend when the axes gets a second one for its lines
        ax.add_artist(ax.legend(handles=handles, loc="upper right", fontsize=7,
                                ncols=min(len(handles), 4), title="mode", title_fontsize=7))


def plot_track(track: Track, bands: Sequence[ModeBand]) -> bytes:
    """Actual (and target) of three axes against time, with mode bands."""
    fig = _figure(10, 6.5)
    axes = fig.subplots(3, 1, sharex=True)
    for i, ax in enumerate(axes):
        _bands(ax, bands, legend=i == 0)
        ax.plot(track.t, track.actual[:, i], color=_ACTUAL, lw=1.2, label="actual")
        if track.target is not None:
            ax.plot(track.t, track.target[:, i], color=_TARGET, lw=1.0, ls="--",
                    label="setpoint")
        ax.set_ylabel(f"{track.labels[i]} [{track.unit}]")
        ax.grid(alpha=0.3)
    handles, labels = axes[-1].get_legend_handles_labels()
    axes[-1].legend(handles, labels, loc="lower right", fontsize=8)
    axes[-1].set_xlabel("time from log start [s]")
    fig.suptitle(track.title)
    return _png(fig)


def plot_path3d(actual_ned: np.ndarray, target_ned: np.ndarray | None, title: str) -> bytes:
    """3-D path (north, east, up) of the actual position and the setpoint."""
    fig = _figure(7.5, 6.5)
    ax = fig.add_subplot(projection="3d")
    ok = np.all(np.isfinite(actual_ned), axis=1)
    a = actual_ned[ok]
    ax.plot(a[:, 0], a[:, 1], -a[:, 2], color=_ACTUAL, lw=1.2, label="actual")
    if a.shape[0]:
        ax.scatter(*a[0, :2], -a[0, 2], color="green", s=25, label="start")
    if target_ned is not None:
        okt = np.all(np.isfinite(target_ned), axis=1)
        tg = target_ned[okt]
        ax.plot(tg[:, 0], tg[:, 1], -tg[:, 2], color=_TARGET, lw=1.0, ls="--",
                label="setpoint")
    ax.set_xlabel("north [m]")
    ax.set_ylabel("east [m]")
    ax.set_zlabel("up [m]")
    ax.legend(fontsize=8)
    ax.set_title(title)
    return _png(fig)


def plot_errors(panels: Sequence[ErrorPanel], bands: Sequence[ModeBand]) -> bytes:
    """Tracking error components and norm over time, one panel per quantity."""
    fig = _figure(10, 2.6 * len(panels) + 0.6)
    axes = np.atleast_1d(fig.subplots(len(panels), 1, sharex=True, squeeze=False)[:, 0])
    for i, (ax, p) in enumerate(zip(axes, panels, strict=True)):
        _bands(ax, bands, legend=i == 0)
        for k, label in enumerate(p.labels):
            ax.plot(p.t, p.error[:, k], lw=0.9, label=label)
        ax.plot(p.t, p.norm, color="black", lw=1.0, alpha=0.7, label="norm")
        ax.set_ylabel(f"{p.title} [{p.unit}]")
        ax.grid(alpha=0.3)
        ax.legend(loc="lower right", fontsize=7, ncols=len(p.labels) + 1)
    axes[-1].set_xlabel("time from log start [s]")
    fig.suptitle("tracking error (actual − setpoint)")
    return _png(fig)


def plot_rates(series: Sequence[tuple[str, np.ndarray, np.ndarray]],
               intervals: Sequence[tuple[str, np.ndarray]], bin_s: float = 1.0) -> bytes:
    """Message rate over time (left) and arrival-interval distribution (right, jitter)."""
    fig = _figure(11, 5)
    left, right = fig.subplots(1, 2, width_ratios=(1.6, 1))
    for name, t, rate in series:
        left.step(t, rate, where="mid", lw=1.0, label=name)
    left.set_xlabel("time from log start [s]")
    left.set_ylabel("rate [Hz]")
    left.set_title(f"message rate ({bin_s:g} s bins)")
    left.grid(alpha=0.3)
    left.legend(fontsize=7, ncols=2)
    if intervals:
        right.boxplot([np.clip(dt, 1e-3, None) for _, dt in intervals], orientation="horizontal",
                      tick_labels=[n for n, _ in intervals], showfliers=True,
                      flierprops={"markersize": 2, "alpha": 0.3})
        right.set_xscale("log")
    right.set_xlabel("arrival interval [ms]")
    right.set_title("arrival jitter")
    right.tick_params(axis="y", labelsize=7)
    right.grid(alpha=0.3, which="both")
    return _png(fig)
