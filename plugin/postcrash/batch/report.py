"""An experiment's summary and figures, from its results table."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pyarrow as pa  # noqa: E402


def _percentiles(values: list[float]) -> dict[str, float | None]:
    if not values:
        return {"p50": None, "p90": None, "p99": None}
    p50, p90, p99 = np.percentile(np.asarray(values, dtype=float), [50, 90, 99])
    return {"p50": float(p50), "p90": float(p90), "p99": float(p99)}


def summary(table: pa.Table) -> dict:
    rows = table.to_pylist()
    finished = [r for r in rows if r["status"] != "error"]
    recovered = [r for r in finished if r["recovered"]]
    worst = max(finished, key=lambda r: r["peak_lateral_deviation_m"], default=None)
    return {
        "runs": len(rows),
        "finished": len(finished),
        "errors": len(rows) - len(finished),
        "recovered": len(recovered),
        "recovered_fraction": len(recovered) / len(finished) if finished else None,
        "time_to_recovery_s": _percentiles([r["time_to_recovery_s"] for r in recovered]),
        "peak_lateral_deviation_m": _percentiles(
            [r["peak_lateral_deviation_m"] for r in finished]),
        "worst_run_id": worst["run_id"] if worst else None,
        "worst_peak_lateral_deviation_m": worst["peak_lateral_deviation_m"] if worst else None,
        "statuses": {s: sum(r["status"] == s for r in rows) for s in sorted({r["status"]
                                                                              for r in rows})},
    }


def _axis(values: list) -> tuple[np.ndarray, list[str] | None]:
    """Numbers as they are; words (presets) as positions 0, 1, ... with their labels."""
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return np.asarray(values, dtype=float), None
    labels = sorted({str(v) for v in values})
    return np.asarray([labels.index(str(v)) for v in values], dtype=float), labels


def figures(table: pa.Table, keys: list[str], folder: Path, title: str) -> list[Path]:
    rows = [r for r in table.to_pylist() if r["status"] != "error"]
    written = []
    if rows and keys:
        fig, ax = plt.subplots(figsize=(8, 6))
        x, x_labels = _axis([r[keys[0]] for r in rows])
        if len(keys) > 1:
            y, y_labels = _axis([r[keys[1]] for r in rows])
        else:
            y, y_labels = np.asarray([r["peak_lateral_deviation_m"] for r in rows]), None
        rng = np.random.default_rng(0)  # spread categories so their points do not hide each other
        if x_labels:
            x = x + rng.uniform(-0.25, 0.25, len(x))
        if y_labels:
            y = y + rng.uniform(-0.25, 0.25, len(y))
        ok = np.array([bool(r["recovered"]) for r in rows])
        ttr = np.array([r["time_to_recovery_s"] if r["recovered"] else np.nan for r in rows])
        ax.scatter(x[~ok], y[~ok], s=6, c="lightgray", marker="s", linewidths=0,
                   label="not recovered")
        if ok.any():
            sc = ax.scatter(x[ok], y[ok], s=12, c=ttr[ok], cmap="viridis", label="recovered")
            fig.colorbar(sc, ax=ax, label="time to recovery [s]")
        ax.set(xlabel=keys[0], ylabel=keys[1] if len(keys) > 1 else "peak lateral deviation [m]",
               title=f"{title}: recovery map ({ok.sum()} of {len(rows)} recovered)")
        if x_labels:
            ax.set_xticks(range(len(x_labels)), x_labels, rotation=15)
        if y_labels:
            ax.set_yticks(range(len(y_labels)), y_labels)
        ax.legend(fontsize=8, loc="upper right")
        fig.tight_layout()
        written.append(folder / "recovery_map.png")
        fig.savefig(written[-1], dpi=120)
        plt.close(fig)
    if rows:
        fig, (a, b) = plt.subplots(1, 2, figsize=(12, 4.5))
        ttr = [r["time_to_recovery_s"] for r in rows if r["recovered"]]
        a.hist(ttr, bins=30, color="C0")
        a.set(xlabel="time to recovery [s]", ylabel="runs",
              title=f"recovered runs ({len(ttr)})")
        b.hist([r["peak_lateral_deviation_m"] for r in rows], bins=30, color="C1")
        b.set(xlabel="peak lateral deviation [m]", ylabel="runs", title=f"all runs ({len(rows)})")
        fig.suptitle(title)
        fig.tight_layout()
        written.append(folder / "histograms.png")
        fig.savefig(written[-1], dpi=120)
        plt.close(fig)
    return written
