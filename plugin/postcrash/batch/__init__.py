"""Batch collision-injection experiments: thousands of runs, locally or on Dask, none lost."""

from __future__ import annotations

import sys
from pathlib import Path

from postcrash.batch import execute
from postcrash.batch.experiment import load_experiment, plan_values_schema
from postcrash.batch.progress import Progress
from postcrash.batch.report import figures, summary
from postcrash.batch.store import ResultStore
from postcrash.errors import InputError
from postcrash.outputs import write_json


def run_batch(path: Path, target: Path, workers: int = 1, dask: str | None = None,
              resume: bool = False) -> dict:
    """Run an experiment into ``target``; returns its summary."""
    experiment = load_experiment(path)
    if "backend" in experiment.keys:
        raise InputError(f"{path}: vary.backend: expected a fixed backend (the base's)")
    if workers < 1:
        raise InputError(f"--workers {workers}: expected at least 1")
    plan = experiment.plan()
    key_types = plan_values_schema(plan, experiment.keys)
    store = ResultStore(target, experiment.fingerprint(), key_types, resume, str(path))
    todo = [r for r in plan if r.run_id not in store.done]
    if resume:
        print(f"resuming: {len(plan) - len(todo)} of {len(plan)} runs done, {len(todo)} to run",
              file=sys.stderr)
    model = experiment.base.backend == "model"
    values = {r.run_id: {k: r.values[k] for k in experiment.keys} for r in plan}
    items = [(r.index, r.run_id, experiment.scenario_data(r)) for r in todo]
    tasks = execute.tasks_for(items, model, experiment.spec.chunk_size)
    keep = str(target / "runs") if experiment.spec.keep_runs and not model else None
    progress = Progress(len(plan), len(plan) - len(todo))

    def on_rows(rows: list[dict]) -> None:
        progress.add(len(store.write(rows, values)))

    base = str(experiment.base_path.parent)
    if dask is not None:
        fn = execute.work(model, str(path), base, keep, threads=1)
        execute.run_on_dask(tasks, fn, on_rows, dask, workers)
    elif model:
        execute.run_model_pipelined(tasks, str(path), base, workers, on_rows)
    else:
        execute.run_in_pool(tasks, execute.work(model, str(path), base, keep, None), on_rows,
                            workers)
    table = store.merge()
    result = summary(table)
    write_json(target / "summary.json", result)
    figures(table, experiment.keys, target, experiment.base.name)
    return result
