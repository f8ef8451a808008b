"""The optimal-control oracle in a batch (DESIGN §3.11): an experiment's ``oracle = "failed"``
or ``"all"`` solves it for those runs (model backend) after they are stored, adds its columns to
``results.parquet``, and the summary gives each controller's recovered share of the impacts a
recovery exists for and its peak deviation against the oracle's."""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
import pyarrow as pa
import pyarrow.compute as pc
import pyarrow.parquet as pq

ORACLE_COLUMNS: dict[str, pa.DataType] = {
    "oracle_converged": pa.bool_(),
    "oracle_peak_lateral_deviation_m": pa.float64(),
    "oracle_recoverable": pa.bool_(),
    "oracle_time_to_recovery_s": pa.float64(),
    "oracle_status": pa.string(),
    "oracle_solve_s": pa.float64(),
}


def chosen(table: pa.Table, mode: str) -> list[int]:
    """The rows the oracle solves: every finished run ("all"), or those that did not recover
    ("failed"); none for "none"."""
    if mode == "none":
        return []
    finished = pc.fill_null(pc.is_valid(table["recovered"]), False).to_numpy(
        zero_copy_only=False)
    recovered = pc.fill_null(table["recovered"], False).to_numpy(zero_copy_only=False)
    rows = finished if mode == "all" else finished & ~recovered
    return [int(i) for i in np.flatnonzero(rows)]


def add_oracle(table: pa.Table, mode: str, scenario_of: Callable[[str], object],
               path) -> pa.Table:
    """The table with the oracle's columns (null where it was not solved), written to
    ``path`` (results.parquet) atomically. ``scenario_of(run_id)`` is the run's scenario."""
    from postcrash.optimal import solve

    values = {name: [None] * table.num_rows for name in ORACLE_COLUMNS}
    run_ids = table["run_id"].to_pylist()
    for row in chosen(table, mode):
        try:
            record = solve(scenario_of(run_ids[row])).record
        except Exception as e:  # one run's failure is its row's, as a run's error is
            values["oracle_status"][row] = f"error: {type(e).__name__}: {e}"
            continue
        for name in ORACLE_COLUMNS:
            values[name][row] = record[name.removeprefix("oracle_")]
    for name, kind in ORACLE_COLUMNS.items():
        table = table.append_column(pa.field(name, kind), pa.array(values[name], type=kind))
    tmp = path.with_suffix(".tmp")
    pq.write_table(table, tmp)
    tmp.rename(path)
    return table


def oracle_statistics(table: pa.Table) -> dict:
    """Over the runs of a table (a grid point's: one controller): the impacts a recovery
    exists for (the run recovered, or the oracle found one), the share of those the run
    recovered, and where the oracle was solved and converged, its peak lateral deviation
    against the run's (median and p90 of run − oracle, m)."""
    recovered = pc.fill_null(table["recovered"], False).to_numpy(zero_copy_only=False)
    found = pc.fill_null(table["oracle_recoverable"], False).to_numpy(zero_copy_only=False)
    recoverable = recovered | found
    solved = pc.fill_null(table["oracle_converged"], False).to_numpy(zero_copy_only=False)
    unknown = (pc.is_valid(table["oracle_status"]).to_numpy(zero_copy_only=False)
               & pc.is_null(table["oracle_recoverable"]).to_numpy(zero_copy_only=False))
    peak = pc.fill_null(table["peak_lateral_deviation_m"], np.nan).to_numpy()
    oracle = pc.fill_null(table["oracle_peak_lateral_deviation_m"], np.nan).to_numpy()
    gap = (peak - oracle)[solved]
    count = int(recoverable.sum())
    return {
        "oracle_solved": int(pc.sum(pc.is_valid(table["oracle_status"])).as_py() or 0),
        "oracle_converged": int(solved.sum()),
        "recoverable": count,
        "recoverability_unknown": int(unknown.sum()),
        "recovered_of_recoverable": (float((recovered & recoverable).sum() / count)
                                     if count else None),
        "peak_minus_oracle_m": {"p50": float(np.median(gap)) if len(gap) else None,
                                "p90": float(np.percentile(gap, 90)) if len(gap) else None},
    }
