"""Figures of runs: the paper's Figs. 2-6 (inputs, states, paths)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


@dataclass(frozen=True)
class Curve:
    label: str
    trajectory: dict[str, np.ndarray]
    style: str = "-"


def _save(fig, path: Path) -> None:
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def plot_inputs(curves: Sequence[Curve], title: str, path: Path) -> None:
    """Fig. 2: steering angle δs and tractive force F_xt against time."""
    fig, (ax_s, ax_f) = plt.subplots(1, 2, figsize=(12, 4.5))
    for c in curves:
        t = c.trajectory["t"]
        ax_s.plot(t, np.degrees(c.trajectory["steer"]), c.style, label=c.label)
        ax_f.plot(t, c.trajectory["force"], c.style, label=c.label)
    ax_s.set(xlabel="t [s]", ylabel="δs [deg]", title="(a) Steering angle δs")
    ax_f.set(xlabel="t [s]", ylabel="F_xt [N]", title="(b) Tractive force F_xt")
    for ax in (ax_s, ax_f):
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    _save(fig, path)


def plot_states(curves: Sequence[Curve], title: str, path: Path) -> None:
    """Figs. 3 and 5: vx, vy, wz and ψ against time."""
    fig, axes = plt.subplots(2, 2, figsize=(12, 8))
    panels = [("vx", "(a) Longitudinal velocity vx", "vx [m/s]"),
              ("vy", "(b) Lateral velocity vy", "vy [m/s]"),
              ("wz", "(c) Angular velocity wz", "wz [rad/s]"),
              ("psi", "(d) Orientation angle ψ", "ψ [rad]")]
    for ax, (key, panel_title, ylabel) in zip(axes.flat, panels, strict=True):
        for c in curves:
            ax.plot(c.trajectory["t"], c.trajectory[key], c.style, label=c.label)
        ax.set(xlabel="t [s]", ylabel=ylabel, title=panel_title)
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    _save(fig, path)


def plot_paths(curves: Sequence[Curve], title: str, path: Path) -> None:
    """Figs. 4 and 6: the X-Y path of the CG, with the desired path Y = 0."""
    fig, ax = plt.subplots(figsize=(12, 4.5))
    x_max = max(float(c.trajectory["x"].max()) for c in curves)
    ax.plot([0.0, x_max], [0.0, 0.0], color="0.4", lw=0.8, ls=":", label="desired path Y = 0")
    for c in curves:
        ax.plot(c.trajectory["x"], c.trajectory["y"], c.style, label=c.label)
    ax.set(xlabel="X [m]", ylabel="Y [m]", title=title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, path)
