"""The results of an experiment on disk: a part file per finished chunk or run, written
atomically as they finish, merged into ``results.parquet`` at the end. A crash loses only the
runs in flight; ``--resume`` reads what is there and runs the rest."""

from __future__ import annotations

import json
import os
import shutil
from pathlib import Path
from typing import Any

import pyarrow as pa
import pyarrow.parquet as pq

from postcrash.errors import InputError
from postcrash.outputs import claim, write_marker

# Every column a row may have, in order after run_id, index and the varied keys.
METRIC_COLUMNS: dict[str, pa.DataType] = {
    "recovered": pa.bool_(),  # null: the window cannot show the hold (recovered_reason)
    "recovered_reason": pa.string(),
    "held_s": pa.float64(),
    "duration_s": pa.float64(),
    "window_s": pa.float64(),
    "time_to_recovery_s": pa.float64(),
    "peak_lateral_deviation_m": pa.float64(),
    "final_lateral_error_m": pa.float64(),
    "final_heading_error_rad": pa.float64(),
    "peak_yaw_rate_rad_s": pa.float64(),
    "peak_sideslip_rad": pa.float64(),
    "min_speed_mps": pa.float64(),
    "max_steer_rad": pa.float64(),
    "max_steer_rate_rad_s": pa.float64(),
    "max_tractive_force_n": pa.float64(),
    "peak_lateral_accel_mps2": pa.float64(),
    "peak_tyre_utilization": pa.float64(),
    "saturated_s": pa.float64(),
    "lateral_slide_bound_m": pa.float64(),
    "kinematic_from_s": pa.float64(),
    "back_in_original_lane": pa.bool_(),
    "secondary_collisions": pa.int64(),
    "min_gap_m": pa.float64(),
    "min_ttc_s": pa.float64(),
    "max_neighbour_decel_mps2": pa.float64(),
    # An impact from a striker (DESIGN §3.7): its severity.
    "delta_v_mps": pa.float64(),
    "pdof_deg": pa.float64(),
    "impulse_ns": pa.float64(),
    "energy_loss_j": pa.float64(),
    # Every contact an impact (DESIGN §3.9): the run's impacts, and each one's record.
    "impacts": pa.int64(),
    "secondary_impacts": pa.int64(),
    "vehicles_involved": pa.int64(),
    "max_delta_v_mps": pa.float64(),
    "secondary_max_delta_v_mps": pa.float64(),
    "expected_mais3_occupants": pa.float64(),
    "peak_impact_accel_g": pa.float64(),
    "max_penetration_m": pa.float64(),
    "outcome": pa.string(),
    "collisions_json": pa.string(),  # the run's collisions.parquet rows, as a JSON list
    # A model-predictive controller's updates (DESIGN §3.12): the planning's and a QP's wall
    # time (ms), the updates, those that kept the last plan's input, handed the period to the
    # feedback law or were inside the terminal band; the impact's search (control.search).
    "mpc_solve_ms_p50": pa.float64(),
    "mpc_solve_ms_p99": pa.float64(),
    "mpc_qp_ms_p50": pa.float64(),
    "mpc_qp_ms_p99": pa.float64(),
    "mpc_updates": pa.int64(),
    "mpc_fallbacks": pa.int64(),
    "mpc_handed": pa.int64(),
    "mpc_terminal": pa.int64(),
    "mpc_search_ms": pa.float64(),  # the impact's search, wall time (0: none made)
    "mpc_search_hold_s": pa.float64(),  # how long the manoeuvre it chose held (0: none)
    "status": pa.string(),
    "message": pa.string(),  # why a run ended as it did (a diverged run: the sub-step it needs)
    "error": pa.string(),
    "wall_s": pa.float64(),
    # Where the wall time went (postcrash.costs): SUMO, the kernel, the contacts, the rest of
    # the SUMO adapter's step; null where a host has none (the model backend: the kernel only).
    "sumo_s": pa.float64(),
    "kernel_s": pa.float64(),
    "contacts_s": pa.float64(),
    "adapter_s": pa.float64(),
}
# The columns that differ from one execution of the same runs to another.
TIMING_COLUMNS = ("wall_s", "sumo_s", "kernel_s", "contacts_s", "adapter_s", "mpc_solve_ms_p50",
                  "mpc_solve_ms_p99", "mpc_qp_ms_p50", "mpc_qp_ms_p99", "mpc_search_ms")
_ARROW = {float: pa.float64(), int: pa.int64(), str: pa.string(), bool: pa.bool_()}


def schema(key_types: dict[str, type]) -> pa.Schema:
    fields = [pa.field("run_id", pa.string()), pa.field("index", pa.int64())]
    fields += [pa.field(k, _ARROW[t]) for k, t in key_types.items()]
    fields += [pa.field(k, t) for k, t in METRIC_COLUMNS.items()]
    return pa.schema(fields)


# What a batch writes into its folder: all postcrash deletes there on --overwrite.
BATCH_ENTRIES = ("experiment.json", "parts", "runs", "results.parquet", "results.tmp",
                 "summary.json", "recovery_map.png", "recovered_fraction.png", "histograms.png",
                 "recovery_by_delta_v.png", "multiple_events.png", "report.md", "warmup")
# What stays on --overwrite: SUMO's saved states, named by a hash of what they hold.
KEPT_ENTRIES = ("warmup",)


def runs_done(folder: Path) -> int:
    """How many runs a batch folder holds (its parts and its merged results)."""
    files = [*sorted((folder / "parts").glob("*.parquet")), folder / "results.parquet"]
    ids: set[str] = set()
    for path in files:
        if path.is_file():
            ids.update(pq.read_table(path, columns=["run_id"]).column("run_id").to_pylist())
    return len(ids)


class ResultStore:
    def __init__(self, folder: Path, fingerprint: str, key_types: dict[str, type],
                 resume: bool, source: str, total: int, overwrite: bool = False) -> None:
        self.folder = folder
        self.parts = folder / "parts"
        self.results = folder / "results.parquet"
        self.schema = schema(key_types)
        experiment = folder / "experiment.json"
        # Foreign files, or another command's output without --overwrite, are refused here.
        found = claim(folder, "batch", overwrite)
        ours = found is not None and found["command"] == "batch" and experiment.exists()
        before = json.loads(experiment.read_text()) if ours else {}
        if resume:
            if not ours:
                raise InputError(f"{source}: --resume: {folder} holds no experiment to resume")
            if before["fingerprint"] != fingerprint:
                raise InputError(f"{source}: --resume: {folder} holds another experiment (or "
                                 "this one was edited since); --overwrite starts again")
            # A folder of an older postcrash lists fewer entries (no report.md): this one's too.
            listed = found["files"]
            if any(name not in listed for name in BATCH_ENTRIES):
                write_marker(folder, "batch",
                             [*listed, *(n for n in BATCH_ENTRIES if n not in listed)])
        else:
            done = runs_done(folder) if ours else 0
            if done and not overwrite:
                if before["fingerprint"] == fingerprint:
                    raise InputError(f"-o {folder}: {done} of {before.get('runs', total)} runs "
                                     "done here: --resume continues, --overwrite "
                                     "starts again")
                raise InputError(f"-o {folder}: {done} runs of another experiment (or this "
                                 "one before an edit) done here: --overwrite starts again, or "
                                 "choose another folder")
            for name in (found or {}).get("files", []):
                if name in KEPT_ENTRIES:
                    continue
                path = folder / name
                if path.is_dir() and not path.is_symlink():
                    shutil.rmtree(path)
                elif path.exists() or path.is_symlink():
                    path.unlink()
            folder.mkdir(parents=True, exist_ok=True)
            experiment.write_text(json.dumps({"fingerprint": fingerprint, "runs": total})
                                  + "\n")
            write_marker(folder, "batch", list(BATCH_ENTRIES))
        self.parts.mkdir(exist_ok=True)
        self.done: set[str] = set(self._table().column("run_id").to_pylist())
        self._count = len(list(self.parts.glob("part-*.parquet")))

    def _table(self) -> pa.Table:
        parts = sorted(self.parts.glob("*.parquet"))
        tables = [pq.read_table(p, schema=self.schema) for p in parts]
        if self.results.exists():
            tables.append(pq.read_table(self.results, schema=self.schema))
        return pa.concat_tables(tables) if tables else self.schema.empty_table()

    def write(self, rows: list[dict[str, Any]]) -> list[dict]:
        """Write finished runs as one part, atomically; runs already stored are dropped (a
        task a scheduler ran twice). Returns the rows written."""
        fresh = [r for r in rows if r["run_id"] not in self.done]
        if not fresh:
            return []
        table = pa.Table.from_pylist(fresh, schema=self.schema)
        self._count += 1
        path = self.parts / f"part-{os.getpid()}-{self._count:06d}.parquet"
        tmp = path.with_suffix(".tmp")
        pq.write_table(table, tmp)
        tmp.rename(path)
        self.done.update(r["run_id"] for r in fresh)
        return fresh

    def merge(self) -> pa.Table:
        """All results in one file, by run index; the parts go."""
        table = self._table().sort_by("index")
        tmp = self.results.with_suffix(".tmp")
        pq.write_table(table, tmp)
        tmp.rename(self.results)
        shutil.rmtree(self.parts)
        return table
