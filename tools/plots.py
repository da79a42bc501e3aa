"""Figures of offline runs (the paper's figures 2-4) with matplotlib's Agg backend."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from sitl.results import RunResult


def _pyplot() -> Any:  # lazy: matplotlib costs ~0.3 s to import
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def paper_figures(runs: Sequence[RunResult], out: Path, tag: str) -> list[Path]:
    """Figures 2 (3-D path), 3 (positions vs reference) and 4 (attitude) overlaying ``runs``.

    Altitude is plotted up (-down) as in the paper. Returns the written PNG paths.
    """
    plt = _pyplot()
    out.mkdir(parents=True, exist_ok=True)
    paths = []

    fig = plt.figure(figsize=(7, 6))
    ax = fig.add_subplot(projection="3d")
    ref = runs[0]
    ax.plot(ref.column("x_ref"), ref.column("y_ref"), -ref.column("z_ref"), "k--", lw=1,
            label="reference")
    for r in runs:
        ax.plot(r.column("x"), r.column("y"), -r.column("z"), lw=1, label=r.scenario)
    ax.set_xlabel("north x [m]")
    ax.set_ylabel("east y [m]")
    ax.set_zlabel("altitude [m]")
    ax.set_title(f"Fig. 2 - 3-D trajectory ({tag})")
    ax.legend(fontsize=7)
    paths.append(_save(fig, out / f"fig2_trajectory_3d_{tag}.png", plt))

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, (col, label, sign) in zip(axes, (("x", "north x [m]", 1), ("y", "east y [m]", 1),
                                             ("z", "altitude [m]", -1)), strict=True):
        ax.plot(ref.column("t"), sign * ref.column(col + "_ref"), "k--", lw=1, label="reference")
        for r in runs:
            ax.plot(r.column("t"), sign * r.column(col), lw=1, label=r.scenario)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=3)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(f"Fig. 3 - positions vs reference ({tag})")
    paths.append(_save(fig, out / f"fig3_positions_{tag}.png", plt))

    fig, axes = plt.subplots(3, 1, figsize=(8, 7), sharex=True)
    for ax, (col, label) in zip(axes, (("roll", "roll phi [deg]"), ("pitch", "pitch theta [deg]"),
                                       ("yaw", "yaw psi [deg]")), strict=True):
        for r in runs:
            ax.plot(r.column("t"), np.degrees(r.column(col)), lw=1, label=r.scenario)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7, ncol=4)
    axes[-1].set_xlabel("time [s]")
    axes[0].set_title(f"Fig. 4 - attitude angles ({tag})")
    paths.append(_save(fig, out / f"fig4_attitude_{tag}.png", plt))
    return paths


def error_figure(run: RunResult, out: Path) -> Path:
    """Tracking error per axis and 3-D over time for one run."""
    plt = _pyplot()
    out.mkdir(parents=True, exist_ok=True)
    t = run.column("t")
    err = run.log[:, 1:4] - run.log[:, 13:16]
    fig, ax = plt.subplots(figsize=(8, 4))
    for i, name in enumerate("xyz"):
        ax.plot(t, err[:, i] * 1e3, lw=1, label=f"{name} (NED)")
    ax.plot(t, np.linalg.norm(err, axis=1) * 1e3, "k", lw=1, label="3-D")
    ax.set_xlabel("time [s]")
    ax.set_ylabel("position error [mm]")
    ax.set_title(f"Tracking error - {run.scenario} / {run.controller}")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return _save(fig, out / f"error_{run.scenario}_{run.controller}.png", plt)


def _save(fig: Any, path: Path, plt: Any) -> Path:
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
