"""Figures of runs: the paper's Figs. 2-6 (inputs, states, paths)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np


def __getattr__(name: str):
    # ``plt``, pyplot on Agg, for figures drawn elsewhere (compare.py), imported on first use:
    # this module's own figures skip pyplot and its tenth of a second.
    if name == "plt":
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        return plt
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


@dataclass(frozen=True)
class Curve:
    label: str
    trajectory: dict[str, np.ndarray]
    style: str = "-"


def _figure(figsize: tuple[float, float], **subplots):
    """A figure and its axes (``Figure.subplots``' arguments), drawn by Agg without pyplot: no
    global figure to close."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    fig = Figure(figsize=figsize)
    FigureCanvasAgg(fig)
    return fig, fig.subplots(**subplots)


def _save(fig, path: Path, description: str | None = None) -> None:
    """``description``: the PNG's own Description text (what a figure marks, for a reader
    that cannot see it)."""
    fig.tight_layout()
    fig.savefig(path, dpi=120, metadata={"Description": description} if description else None)


def plot_inputs(curves: Sequence[Curve], title: str, path: Path) -> None:
    """Fig. 2: steering angle δs and tractive force F_xt against time."""
    fig, (ax_s, ax_f) = _figure((12, 4.5), nrows=1, ncols=2)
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
    fig, axes = _figure((12, 8), nrows=2, ncols=2)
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
    fig, ax = _figure((12, 4.5))
    x_max = max(float(c.trajectory["x"].max()) for c in curves)
    ax.plot([0.0, x_max], [0.0, 0.0], color="0.4", lw=0.8, ls=":", label="desired path Y = 0")
    for c in curves:
        ax.plot(c.trajectory["x"], c.trajectory["y"], c.style, label=c.label)
    ax.set(xlabel="X [m]", ylabel="Y [m]", title=title)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, path)


def plot_convergence(history: Sequence[float], cost_start: float, duration: float, title: str,
                     path: Path) -> None:
    """A tuning's search (``control.kind = "tuned"``): the best cost after each generation,
    against the starting law's cost. Below ``duration`` the run recovers and the cost is its
    time to recovery (s); above it, it does not."""
    fig, ax = _figure((8, 4.5))
    generations = np.arange(1, len(history) + 1)
    ax.plot(generations, history, "o-", ms=3, label="best cost")
    ax.axhline(cost_start, color="C1", ls="--", label=f"starting law ({cost_start:.2f})")
    ax.axhline(duration, color="0.4", lw=0.8, ls=":", label=f"duration ({duration:g} s): "
               "below, the time to recovery")
    ax.set(xlabel="generation", ylabel="cost [s]", title=title)
    ax.set_xlim(0, max(len(history), 1) + 1)
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    _save(fig, path)


def offset_polyline(polyline: np.ndarray, distance: float) -> np.ndarray:
    """The polyline moved ``distance`` to its left (a lane edge from its centreline)."""
    seg = np.diff(polyline, axis=0)
    normal = np.column_stack([-seg[:, 1], seg[:, 0]]) / np.hypot(*seg.T)[:, None]
    # At each vertex the mean of its segments' normals; the ends take their one segment's.
    at_vertex = np.vstack([normal[:1], 0.5 * (normal[:-1] + normal[1:]), normal[-1:]])
    return polyline + distance * at_vertex


def plot_sumo_run(fcd_path: Path, runs, path: Path, title: str, radius_m: float = 40.0,
                  collisions: Sequence[dict] | None = None) -> None:
    """Top-down view of a SUMO run: the lanes, each struck vehicle's path, the traces of the
    vehicles that came within ``radius_m`` of it while postcrash drove it, and postcrash's
    impacts: ``collisions`` (the rows of collisions.parquet, each at its contact point), or,
    where contacts are not resolved (None), each run's impact and the contacts it counted.
    SUMO's own collision warnings are not postcrash's contacts: they stay in collisions.xml."""
    t, codes, names, x, y = _fcd_positions(fcd_path)
    fig, ax = _figure((14, 4.5))
    first = runs[0]
    traj = first.takeover.trajectory()
    x_lo, x_hi = float(traj["x"].min()) - 60.0, float(traj["x"].max()) + 60.0
    for shape, width in first.road:
        centre = np.asarray(shape, dtype=float)
        ax.plot(*centre.T, color="0.75", lw=0.8, ls="--")
        for side in (-0.5, 0.5):
            ax.plot(*offset_polyline(centre, side * width).T, color="0.4", lw=0.6)
    # Each primary impact is a row where a striker made it; one given as the state after it
    # has none, and is marked where the recovery starts.
    with_row = {v for row in collisions or () if row["impact"] == "primary"
                for v in (row["vehicle_a"], row["vehicle_b"])}
    marked: list[str] = []
    for run in runs:
        tr = run.takeover.trajectory()
        t0, t1 = run.impact_time, run.impact_time + float(tr["t"][-1])
        window = (t >= t0 - 1e-9) & (t <= t1 + 1e-9)
        ego = names.index(run.vid) if run.vid in names else -1
        ego_rows = window & (codes == ego)
        ego_t, ego_x, ego_y = t[ego_rows], x[ego_rows], y[ego_rows]
        # Every other vehicle's rows in a step the ego has, each beside the ego's row.
        rows = np.flatnonzero(window & (codes != ego))
        rows = rows[np.isin(t[rows], ego_t)]
        k = np.searchsorted(ego_t, t[rows])
        d = np.hypot(x[rows] - ego_x[k], y[rows] - ego_y[k])
        near = {names[c] for c in np.unique(codes[rows[d <= radius_m]])}
        for vid in sorted(near):
            trace = window & (codes == names.index(vid))
            ax.plot(x[trace], y[trace], lw=0.8, alpha=0.7)
        ax.plot(tr["x"], tr["y"], color="red", lw=2.0, label=f"{run.vid} (CG, postcrash)")
        if run.vid not in with_row:  # an impact given as the state after it (vy0, wz0)
            _mark_impact(ax, marked, tr["x"][0], tr["y"][0], "primary", run.vid, None,
                         run.impact_time)
        if collisions is None:
            for vid, t_contact, cx, cy in run.neighbourhood.contacts.contacts:
                _mark_impact(ax, marked, cx, cy, "secondary", run.vid, vid, t_contact)
    for row in collisions or ():
        _mark_impact(ax, marked, row["contact_x"], row["contact_y"], row["impact"],
                     row["vehicle_a"], row["vehicle_b"], row["time_s"])
    ax.plot([], [], color="C0", lw=0.8, label=f"vehicles within {radius_m:g} m (front bumper)")
    ax.set_xlim(x_lo, x_hi)
    ax.set(xlabel="x [m]", ylabel="y [m]", title=f"{title}: top-down view, lanes and traces")
    ax.legend(fontsize=8, loc="upper right")
    _save(fig, path, "impacts marked: " + "; ".join(marked))


def _fcd_positions(path: Path) -> tuple[np.ndarray, np.ndarray, list[str], np.ndarray,
                                         np.ndarray]:
    """The FCD's rows with a vehicle: time, the vehicle as an index into the names, x, y."""
    import pyarrow.compute as pc
    import pyarrow.parquet as pq

    # Read as a dictionary, the vehicle is a number to compare, not a string. Neither
    # pq.read_table nor to_numpy: the one imports pyarrow.dataset, both import pandas (0.15 s);
    # DLPack hands numpy the columns as they are.
    table = pq.ParquetFile(path, read_dictionary=["vehicle_id"]).read(
        columns=["timestep_time", "vehicle_id", "vehicle_x", "vehicle_y"])
    # A time step without vehicles is a row of nulls but for the time.
    table = table.filter(pc.is_valid(table["vehicle_id"])).unify_dictionaries().combine_chunks()
    t, ids, x, y = (table[name].chunk(0) for name in table.column_names)
    return (np.from_dlpack(t), np.from_dlpack(ids.indices), ids.dictionary.to_pylist(),
            np.from_dlpack(x), np.from_dlpack(y))


def _mark_impact(ax, marked: list[str], x: float, y: float, kind: str, a: str,
                 b: str | None, t: float) -> None:
    """One impact of a SUMO run, between ``a`` and ``b`` (None: a state given) at t: the
    injected one a cross, a later one a ring; ``marked`` gets its line."""
    label = "injected impact" if kind == "primary" else "secondary impact"
    if label in ax.get_legend_handles_labels()[1]:
        label = None
    if kind == "primary":
        ax.plot(x, y, "kx", ms=8, label=label)
    else:
        ax.plot(x, y, "o", mfc="none", mec="k", ms=9, label=label)
    ax.annotate(f"{a}–{b} {t:.2f} s" if b else f"{a} {t:.2f} s", (x, y),
                textcoords="offset points", xytext=(4, -12), fontsize=7)
    marked.append(f"{kind} {a} {b or '-'} {t:.3f} s")


def plot_optimal(optimum: dict[str, np.ndarray], controller: dict[str, np.ndarray],
                 controller_label: str, title: str, path: Path) -> None:
    """The optimal-control oracle's optimum beside the scenario's own controller: lateral
    error, yaw rate, steering, and the brakes (the four wheel brakes, or a negative axle force)
    against time."""
    fig, axes = _figure((12, 8), nrows=2, ncols=2, sharex=True)
    (ax_ey, ax_wz), (ax_d, ax_b) = axes
    for tr, label, style in ((controller, controller_label, "--"), (optimum, "oracle", "-")):
        ax_ey.plot(tr["t"], tr["lateral_error"], style, label=label)
        ax_wz.plot(tr["t"], tr["wz"], style, label=label)
        ax_d.plot(tr["t"], np.degrees(tr["steer"]), style, label=label)
        ax_b.plot(tr["t"], np.maximum(-tr["force"], 0.0), style, label=f"{label}: axle brake")
    for name in ("brake_fl", "brake_fr", "brake_rl", "brake_rr"):
        if name in optimum:
            ax_b.plot(optimum["t"], optimum[name], lw=0.9, label=f"oracle: {name[6:]}")
    ax_ey.set(ylabel="e_y [m]", title="(a) Lateral error")
    ax_wz.set(ylabel="wz [rad/s]", title="(b) Yaw rate")
    ax_d.set(xlabel="t [s]", ylabel="δ [deg]", title="(c) Steering angle")
    ax_b.set(xlabel="t [s]", ylabel="brake [N]", title="(d) Brakes")
    for ax in axes.flat:
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    fig.suptitle(title)
    _save(fig, path)
