"""An experiment's summary and figures, from its results table (by columns: tens of thousands
of rows)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402
import pyarrow.compute as pc  # noqa: E402


def _percentiles(values: np.ndarray) -> dict[str, float | None]:
    if not len(values):
        return {"p50": None, "p90": None, "p99": None}
    p50, p90, p99 = np.percentile(values, [50, 90, 99])
    return {"p50": float(p50), "p90": float(p90), "p99": float(p99)}


def _finished(table: pa.Table) -> pa.Table:
    return table.filter(pc.not_equal(table["status"], "error"))


def _floats(table: pa.Table, name: str) -> np.ndarray:
    return table[name].to_numpy(zero_copy_only=False).astype(float)


def summary(table: pa.Table) -> dict:
    finished = _finished(table)
    recovered = finished.filter(finished["recovered"])
    peak = _floats(finished, "peak_lateral_deviation_m")
    worst = int(np.argmax(peak)) if len(peak) else None
    statuses = pc.value_counts(table["status"]).to_pylist()
    return {
        "runs": table.num_rows,
        "finished": finished.num_rows,
        "errors": table.num_rows - finished.num_rows,
        "recovered": recovered.num_rows,
        "recovered_fraction": recovered.num_rows / finished.num_rows if finished.num_rows
        else None,
        "time_to_recovery_s": _percentiles(_floats(recovered, "time_to_recovery_s")),
        "peak_lateral_deviation_m": _percentiles(peak),
        "worst_run_id": finished["run_id"][worst].as_py() if worst is not None else None,
        "worst_peak_lateral_deviation_m": float(peak[worst]) if worst is not None else None,
        "statuses": {s["values"]: s["counts"] for s in sorted(statuses,
                                                              key=lambda s: s["values"])},
    }


def _axis(column: pa.ChunkedArray) -> tuple[np.ndarray, list[str] | None]:
    """Numbers as they are; words (presets) as positions 0, 1, ... with their labels."""
    if pa.types.is_integer(column.type) or pa.types.is_floating(column.type):
        return column.to_numpy().astype(float), None
    values = [str(v) for v in column.to_pylist()]
    labels = sorted(set(values))
    return np.asarray([labels.index(v) for v in values], dtype=float), labels


def figures(table: pa.Table, keys: list[str], folder: Path, title: str) -> list[Path]:
    finished = _finished(table)
    written = []
    if not finished.num_rows:
        return written
    ok = finished["recovered"].to_numpy(zero_copy_only=False).astype(bool)
    ttr = _floats(finished, "time_to_recovery_s")
    peak = _floats(finished, "peak_lateral_deviation_m")
    if keys:
        fig, ax = plt.subplots(figsize=(8, 6))
        fig.subplots_adjust(left=0.12, right=0.98, bottom=0.1, top=0.93)
        x, x_labels = _axis(finished[keys[0]])
        y, y_labels = _axis(finished[keys[1]]) if len(keys) > 1 else (peak, None)
        rng = np.random.default_rng(0)  # spread categories so their points do not hide each other
        if x_labels:
            x = x + rng.uniform(-0.25, 0.25, len(x))
        if y_labels:
            y = y + rng.uniform(-0.25, 0.25, len(y))
        ax.scatter(x[~ok], y[~ok], s=6, c="lightgray", marker="s", linewidths=0,
                   label="not recovered")
        if ok.any():
            sc = ax.scatter(x[ok], y[ok], s=12, c=ttr[ok], cmap="viridis", label="recovered")
            fig.colorbar(sc, ax=ax, label="time to recovery [s]", pad=0.01)
        ax.set(xlabel=keys[0], ylabel=keys[1] if len(keys) > 1 else "peak lateral deviation [m]",
               title=f"{title}: recovery map ({ok.sum()} of {len(ok)} recovered)")
        if x_labels:
            ax.set_xticks(range(len(x_labels)), x_labels, rotation=15)
        if y_labels:
            ax.set_yticks(range(len(y_labels)), y_labels)
        ax.legend(fontsize=8, loc="upper right")
        written.append(folder / "recovery_map.png")
        fig.savefig(written[-1], dpi=120)
        plt.close(fig)
    fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
    fig.subplots_adjust(left=0.06, right=0.98, bottom=0.12, top=0.86, wspace=0.2)
    a.hist(ttr[ok], bins=30, color="C0")
    a.set(xlabel="time to recovery [s]", ylabel="runs", title=f"recovered runs ({ok.sum()})")
    b.hist(peak, bins=30, color="C1")
    b.set(xlabel="peak lateral deviation [m]", ylabel="runs", title=f"all runs ({len(peak)})")
    fig.suptitle(title)
    written.append(folder / "histograms.png")
    fig.savefig(written[-1], dpi=120)
    plt.close(fig)
    return written
