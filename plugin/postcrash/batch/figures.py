"""An experiment's figures, from its results table: recovery maps over the varied keys, the
grid points side by side on the same axes and colour scale, histograms, and recovery and
impacts by delta-V (the statistics they draw: report.py)."""

from __future__ import annotations

import math
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402
from matplotlib.colors import Normalize  # noqa: E402
from matplotlib.lines import Line2D  # noqa: E402

from postcrash.batch.report import (  # noqa: E402
    DELTA_V_BIN_MPS,
    Grid,
    at_point,
    delta_v,
    delta_v_edges,
    finished_runs,
    floats,
    grid_points,
    percent,
    point_label,
)

_CMAP = "viridis"
_NOT_RECOVERED = "lightgray"


def _axis(column: pa.ChunkedArray) -> tuple[np.ndarray, list[str] | None]:
    """Numbers as they are; words (presets) as positions 0, 1, ... with their labels."""
    if pa.types.is_integer(column.type) or pa.types.is_floating(column.type):
        return column.to_numpy().astype(float), None
    values = [str(v) for v in column.to_pylist()]
    labels = sorted(set(values))
    return np.asarray([labels.index(v) for v in values], dtype=float), labels


def _map_axes(finished: pa.Table, keys: list[str], peak: np.ndarray
              ) -> tuple[np.ndarray, np.ndarray, list[str] | None, list[str] | None, str, str]:
    """The recovery map's x and y: the first two keys, or the first and the peak deviation."""
    x, x_labels = _axis(finished[keys[0]])
    y, y_labels = _axis(finished[keys[1]]) if len(keys) > 1 else (peak, None)
    rng = np.random.default_rng(0)  # spread categories so their points do not hide each other
    if x_labels:
        x = x + rng.uniform(-0.25, 0.25, len(x))
    if y_labels:
        y = y + rng.uniform(-0.25, 0.25, len(y))
    y_name = keys[1] if len(keys) > 1 else "peak lateral deviation [m]"
    return x, y, x_labels, y_labels, keys[0], y_name


def _categories(ax: plt.Axes, x_labels: list[str] | None, y_labels: list[str] | None) -> None:
    if x_labels:
        ax.set_xticks(range(len(x_labels)), x_labels, rotation=15)
    if y_labels:
        ax.set_yticks(range(len(y_labels)), y_labels)


def _recovery_map(finished: pa.Table, keys: list[str], ok: np.ndarray, ttr: np.ndarray,
                  peak: np.ndarray, path: Path, title: str) -> Path:
    fig, ax = plt.subplots(figsize=(8, 6))
    fig.subplots_adjust(left=0.12, right=0.98, bottom=0.1, top=0.93)
    x, y, x_labels, y_labels, x_name, y_name = _map_axes(finished, keys, peak)
    ax.scatter(x[~ok], y[~ok], s=6, c=_NOT_RECOVERED, marker="s", linewidths=0,
               label="not recovered")
    if ok.any():
        sc = ax.scatter(x[ok], y[ok], s=12, c=ttr[ok], cmap=_CMAP, label="recovered")
        fig.colorbar(sc, ax=ax, label="time to recovery [s]", pad=0.01)
    ax.set(xlabel=x_name, ylabel=y_name,
           title=f"{title}: recovery map ({ok.sum()} of {len(ok)} recovered)")
    _categories(ax, x_labels, y_labels)
    ax.legend(fontsize=8, loc="upper right")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _panel_shape(count: int) -> tuple[int, int]:
    """Rows and columns for ``count`` panels: a row up to 3, then near square (12 in 4 x 3)."""
    columns = count if count <= 3 else math.ceil(math.sqrt(count))
    return math.ceil(count / columns), columns


def _recovery_panels(finished: pa.Table, sampled: list[str], at: list[tuple[dict, np.ndarray]],
                     ok: np.ndarray, ttr: np.ndarray, peak: np.ndarray, path: Path,
                     title: str) -> Path:
    """One recovery map a grid point, on the same axes and colour scale."""
    x, y, x_labels, y_labels, x_name, y_name = _map_axes(finished, sampled, peak)
    rows, columns = _panel_shape(len(at))
    lines = len(at[0][0])  # a title line a grid key, then the count
    fig, axes = plt.subplots(rows, columns,
                             figsize=(1.0 + 3.4 * columns, 0.9 + (2.8 + 0.18 * lines) * rows),
                             sharex=True, sharey=True, squeeze=False, layout="constrained")
    norm = Normalize(*(np.percentile(ttr[ok], [0, 100]) if ok.any() else (0.0, 1.0)))
    for ax, (point, here) in zip(axes.flat, at, strict=False):
        good, bad = here & ok, here & ~ok
        ax.scatter(x[bad], y[bad], s=5, c=_NOT_RECOVERED, marker="s", linewidths=0)
        ax.scatter(x[good], y[good], s=7, c=ttr[good], cmap=_CMAP, norm=norm, linewidths=0)
        n = int(here.sum())
        share = f" ({percent(int(good.sum()), n)} %)" if n else ""
        ax.set_title("\n".join(f"{k}={v}" for k, v in point.items())
                     + f"\n{good.sum()} of {n} recovered{share}", fontsize=9)
        ax.tick_params(labelsize=8)
    for ax in axes.flat[len(at):]:
        ax.set_visible(False)
    for ax in axes.flat[:len(at)]:
        row, column = divmod(list(axes.flat).index(ax), columns)
        # The lowest panel of each column carries the x axis (the last row may be short).
        if (row + 1) * columns + column >= len(at):
            ax.xaxis.set_tick_params(labelbottom=True)
            ax.set_xlabel(x_name, fontsize=9)
        if column == 0:
            ax.set_ylabel(y_name, fontsize=9)
    _categories(axes.flat[0], x_labels, y_labels)
    if ok.any():
        fig.colorbar(plt.cm.ScalarMappable(norm=norm, cmap=_CMAP), ax=axes,
                     label="time to recovery [s]", shrink=min(1.0, 0.5 + 0.25 * rows))
    legend = [Line2D([], [], ls="", marker="s", ms=5, color=_NOT_RECOVERED, label="not recovered"),
              Line2D([], [], ls="", marker="o", ms=5, color=plt.get_cmap(_CMAP)(0.6),
                     label="recovered (colour: time to recovery)")]
    fig.legend(handles=legend, loc="outside lower center", ncols=2, fontsize=8, frameon=False)
    fig.suptitle(f"{title}: recovery map by {', '.join(at[0][0])}")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _fraction_bars(at: list[tuple[dict, np.ndarray]], ok: np.ndarray, ttr: np.ndarray,
                   path: Path, title: str) -> Path:
    """The recovered fraction a grid point, its median time to recovery written on the bar."""
    keys = list(at[0][0])
    names = [str(p[keys[0]]) if len(keys) == 1 else point_label(p) for p, _ in at]
    # Wide enough for the labels and a data area of about 6.5 in for the bars and their notes.
    width = 7.3 + 0.075 * max(len(name) for name in names)
    fig, ax = plt.subplots(figsize=(width, 1.2 + 0.4 * len(at)), layout="constrained")
    for i, (_, here) in enumerate(at):
        n, good = int(here.sum()), here & ok
        k = int(good.sum())
        share = 100.0 * k / n if n else 0.0
        ax.barh(i, share, color="C0", height=0.7)
        note = (f"{percent(k, n)} % ({k} of {n})" if n else "no finished run") + (
            f", median {np.median(ttr[good]):.1f} s" if k else "")
        inside = share > 50.0  # long bars carry their note, short ones have it after them
        ax.annotate(note, (share, i), xytext=(-6 if inside else 6, 0), textcoords="offset points",
                    ha="right" if inside else "left", va="center", fontsize=8,
                    color="white" if inside else "black")
    ax.set_yticks(range(len(at)), names, fontsize=9)
    ax.set_ylim(len(at) - 0.5, -0.5)  # the file's first grid point on top
    ax.set_xlim(0.0, 100.0)
    ax.grid(axis="x", color="0.9")
    ax.set_axisbelow(True)
    ax.set(xlabel="recovered runs [%]", ylabel=keys[0] if len(keys) == 1 else None,
           title=f"{title}: recovered runs by {', '.join(keys)}")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _histograms(ok: np.ndarray, ttr: np.ndarray, peak: np.ndarray,
                at: list[tuple[dict, np.ndarray]], path: Path, title: str) -> Path:
    """Time to recovery and peak deviation; a grid point a line when there are a few."""
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.12, top=0.86, wspace=0.2)
    if 1 < len(at) <= 10:
        ttr_bins = np.histogram_bin_edges(ttr[ok], bins=30) if ok.any() else 30
        peak_bins = np.histogram_bin_edges(peak, bins=30)
        for i, (point, here) in enumerate(at):
            a.hist(ttr[here & ok], bins=ttr_bins, histtype="step", lw=1.4, color=f"C{i}",
                   label=point_label(point))
            b.hist(peak[here], bins=peak_bins, histtype="step", lw=1.4, color=f"C{i}")
        a.legend(fontsize=8)
    else:
        a.hist(ttr[ok], bins=30, color="C0")
        b.hist(peak, bins=30, color="C1")
    a.set(xlabel="time to recovery [s]", ylabel="runs", title=f"recovered runs ({ok.sum()})")
    b.set(xlabel="peak lateral deviation [m]", ylabel="runs", title=f"all runs ({len(peak)})")
    fig.suptitle(title)
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def figures(table: pa.Table, keys: list[str], folder: Path, title: str,
            grid: Grid | None = None) -> list[Path]:
    """The recovery map and histograms; with grid keys, the map a panel a grid point (axes: the
    first two sampled keys) and ``recovered_fraction.png``, a bar a grid point."""
    finished = finished_runs(table)
    if not finished.num_rows:
        return []
    ok = finished["recovered"].to_numpy(zero_copy_only=False).astype(bool)
    ttr = floats(finished, "time_to_recovery_s")
    peak = floats(finished, "peak_lateral_deviation_m")
    at = [(p, at_point(finished, p).to_numpy(zero_copy_only=False).astype(bool))
          for p in grid_points(grid)] if grid else []
    sampled = [k for k in keys if k not in (grid or {})]
    written = []
    if at and sampled:
        written.append(_recovery_panels(finished, sampled, at, ok, ttr, peak,
                                        folder / "recovery_map.png", title))
    elif keys:
        # Without sampled keys the grid itself is the map.
        written.append(_recovery_map(finished, keys, ok, ttr, peak, folder / "recovery_map.png",
                                     title))
    if at:
        written.append(_fraction_bars(at, ok, ttr, folder / "recovered_fraction.png", title))
    written.append(_histograms(ok, ttr, peak, at, folder / "histograms.png", title))
    dv = delta_v(finished)
    if dv is not None:
        written.append(_delta_v_curves(dv, ok, at, folder / "recovery_by_delta_v.png", title))
    if "impacts" in finished.column_names and finished["impacts"].null_count < finished.num_rows:
        written.append(_impact_bars(finished, at, folder / "multiple_events.png", title))
    return written


def _impact_bars(finished: pa.Table, at: list[tuple[dict, np.ndarray]], path: Path,
                 title: str) -> Path:
    """Multiple-event crashes a grid point: the share of impacts followed by another, the
    vehicles involved, the largest secondary delta-V and the expected MAIS 3+ occupants."""
    groups = at or [({}, np.ones(finished.num_rows, dtype=bool))]
    keys = list(groups[0][0])
    names = [str(p[keys[0]]) if len(keys) == 1 else point_label(p) or "all"
             for p, _ in groups]
    secondary = floats(finished, "secondary_impacts") >= 1
    involved = floats(finished, "vehicles_involved")
    dv = floats(finished, "secondary_max_delta_v_mps")
    risk = floats(finished, "expected_mais3_occupants")
    panels = [
        ("followed by a secondary impact [%]", [100.0 * secondary[h].mean() for _, h in groups]),
        ("vehicles involved (mean)", [np.nanmean(involved[h]) for _, h in groups]),
        ("largest secondary delta-V, median [m/s]",
         [np.nanmedian(dv[h]) if np.isfinite(dv[h]).any() else 0.0 for _, h in groups]),
        ("expected MAIS 3+ occupants an impact", [np.nanmean(risk[h]) for _, h in groups]),
    ]
    fig, axes = plt.subplots(1, 4, figsize=(14, 1.6 + 0.4 * len(groups)), sharey=True,
                             layout="constrained")
    for ax, (label, values) in zip(axes, panels, strict=True):
        ax.barh(range(len(groups)), values, color="C3", height=0.7)
        for i, value in enumerate(values):
            ax.annotate(f"{value:.2f}" if value < 10 else f"{value:.0f}", (value, i),
                        xytext=(4, 0), textcoords="offset points", va="center", fontsize=8)
        ax.set(xlabel=label)
        ax.grid(axis="x", color="0.9")
        ax.set_axisbelow(True)
        ax.margins(x=0.25)
    axes[0].set_yticks(range(len(groups)), names, fontsize=9)
    axes[0].set_ylim(len(groups) - 0.5, -0.5)
    fig.suptitle(f"{title}: multiple-event crashes, {finished.num_rows} runs")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path


def _delta_v_curves(dv: np.ndarray, ok: np.ndarray, at: list[tuple[dict, np.ndarray]],
                    path: Path, title: str) -> Path:
    """The recovered fraction against delta-V, a line a grid point, and the runs a bin."""
    edges = delta_v_edges(dv)
    centres = 0.5 * (edges[:-1] + edges[1:])
    groups = at or [({}, np.ones(len(dv), dtype=bool))]
    fig, (a, b) = plt.subplots(2, 1, figsize=(9, 6.5), sharex=True, layout="constrained",
                               gridspec_kw={"height_ratios": [3, 1]})
    for i, (point, here) in enumerate(groups):
        n = np.histogram(dv[here], bins=edges)[0]
        k = np.histogram(dv[here & ok], bins=edges)[0]
        share = np.where(n > 0, 100.0 * k / np.maximum(n, 1), np.nan)
        label = point_label(point) if point else "all runs"
        a.plot(centres, share, marker="o", ms=4, lw=1.6, color=f"C{i}", label=label)
        if i == 0:
            b.bar(centres, n, width=0.9 * DELTA_V_BIN_MPS, color="0.6")
    a.set(ylabel="recovered runs [%]", ylim=(-2, 102),
          title=f"{title}: recovery against the impact's delta-V")
    a.grid(color="0.9")
    a.legend(fontsize=8)
    b.set(xlabel=f"delta-V [m/s] (bins of {DELTA_V_BIN_MPS:g} m/s = "
          f"{DELTA_V_BIN_MPS * 3.6:g} km/h)", ylabel="runs a bin" + (" (each)" if at else ""))
    # km/h along the top, as crash statistics give it.
    top = a.secondary_xaxis("top", functions=(lambda v: v * 3.6, lambda v: v / 3.6))
    top.set_xlabel("delta-V [km/h]")
    fig.savefig(path, dpi=120)
    plt.close(fig)
    return path
