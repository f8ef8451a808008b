"""Batch collision-injection experiments: thousands of runs, locally or on Dask, none lost."""

from __future__ import annotations

import sys
from pathlib import Path

from postcrash.errors import InputError


def run_batch(path: Path, target: Path, workers: int = 1, dask: str | None = None,
              resume: bool = False, overwrite: bool = False) -> dict:
    """Run an experiment (what ``postcrash batch`` does).

    Model-backend runs go in chunks through the parallel batch kernel, host-backend runs one
    at a time in worker processes (or on Dask). Finished runs are written as they finish
    (``target/parts/``), so an interrupted experiment resumes without drawing anything twice.

    Args:
        path: The experiment file (TOML).
        target: The folder to write: ``results.parquet``, ``summary.json``, ``report.md``
            (the summary's tables with their intervals) and the figures.
        workers: numba threads (model backend) or worker processes (host backends), or the
            processes of a local Dask cluster.
        dask: A Dask scheduler's address (``tcp://HOST:PORT``), ``"local"`` for a
            LocalCluster of ``workers`` processes, or None for no Dask.
        resume: Finish an interrupted experiment in ``target`` rather than start afresh.
        overwrite: Start afresh in a folder that holds runs of a previous batch (only what
            postcrash wrote there is deleted).

    Returns:
        The summary, as ``summary.json`` has it.

    Raises:
        postcrash.errors.InputError: A bad experiment (naming the file and the key), or
            ``workers`` below 1.
    """
    # Imported here, not with the package: a worker process imports the package for its
    # tasks (batch.execute), and needs none of the figures, the summary or the store.
    from postcrash.batch.experiment import load_experiment

    experiment = load_experiment(path)
    if "backend" in experiment.keys:
        raise InputError(f"{path}: vary.backend: expected a fixed backend (the base's)")
    if experiment.spec.oracle != "none" and experiment.base.backend != "model":
        raise InputError(f"{path}: oracle = {experiment.spec.oracle!r}: the oracle solves the "
                         f"model backend's recovery, the base's backend is "
                         f"{experiment.base.backend!r} (expected oracle = \"none\")")
    if workers < 1:
        raise InputError(f"--workers {workers}: expected at least 1")
    from postcrash.batch import warm

    plan = experiment.plan()
    warm_dir, items = None, None
    if experiment.base.backend == "sumo":  # runs of one traffic together (batch/warm.py)
        warm_dir = warm.new_dir()
        items = {r.run_id: experiment.item(r) for r in plan}
        if dask in (None, "local"):  # the runs fork on this machine: its zygote starts now
            warm.prestart(warm_dir, list(items.values()), str(experiment.base_path.parent))
    try:
        return _run(experiment, plan, path, target, workers, dask, resume, overwrite,
                    warm_dir, items)
    finally:
        if warm_dir is not None:
            warm.end_all(warm_dir)


def _run(experiment, plan, path: Path, target: Path, workers: int, dask: str | None,
         resume: bool, overwrite: bool, warm_dir: str | None,
         sumo_items: dict | None) -> dict:
    """The batch after its start (``run_batch``); ``sumo_items``: a SUMO batch's work items by
    run id, drawn once for the zygote's start."""
    from postcrash.batch import execute, warm
    from postcrash.batch.figures import figures
    from postcrash.batch.oracle import add_oracle
    from postcrash.batch.progress import Progress
    from postcrash.batch.report import summary
    from postcrash.batch.store import ResultStore
    from postcrash.batch.tables import report_markdown
    from postcrash.outputs import write_json

    store = ResultStore(target, experiment.fingerprint(), experiment.key_types(), resume,
                        str(path), len(plan), overwrite)
    todo = [r for r in plan if r.run_id not in store.done]
    if resume:
        print(f"resuming: {len(plan) - len(todo)} of {len(plan)} runs done, {len(todo)} to run",
              file=sys.stderr)
    model = experiment.base.backend == "model"
    keep = str(target / "runs") if experiment.spec.keep_runs and not model else None
    # With sumo.warmup = "state", SUMO runs start from their traffic's saved state at the
    # impact (sumo/warmup.py), cached here.
    states = str((target / "warmup").resolve()) if experiment.base.backend == "sumo" else None
    progress = Progress(len(plan), len(plan) - len(todo))

    def on_rows(rows: list[dict]) -> None:
        progress.add(len(store.write(rows)))

    base = str(experiment.base_path.parent)
    size = experiment.spec.chunk_size if model else 1
    if model and dask is None:
        alone = []
        if workers > 1:
            # The planned kinds' runs (the MPC: the kernel cannot call its QP solver) run
            # alone, as single runs, on ``workers`` processes after the kernel's runs.
            from postcrash.batch.runs import planned

            items = [experiment.item(r) for r in todo]
            alone = [item for item in items if planned(item)]
            todo = [r for r, item in zip(todo, items, strict=True) if not planned(item)]
        # Runs are drawn and laid out chunk by chunk, in the pipeline.
        chunks = [todo[i:i + size] for i in range(0, len(todo), size)]
        execute.run_model_pipelined(chunks, experiment.item, str(path), base, workers, on_rows)
        if alone:
            execute.run_in_pool(execute.tasks_for(alone, 1),
                                execute.work(False, str(path), base, None, None), on_rows,
                                workers)
    else:
        items = [sumo_items[r.run_id] if sumo_items else experiment.item(r) for r in todo]
        if warm_dir is not None:
            items = warm.in_turn(items, warm.in_flight(workers) if dask is None else workers)
        tasks = execute.tasks_for(items, size)
        if dask is not None:
            fn = execute.work(model, str(path), base, keep, 1, states, warm_dir)
            execute.run_on_dask(tasks, fn, on_rows, dask, workers)
        elif warm_dir is not None:
            fn = execute.work(model, str(path), base, keep, None, states)
            execute.run_relayed(tasks, fn, on_rows, workers, str(path), base, keep, warm_dir)
        else:
            fn = execute.work(model, str(path), base, keep, None, states)
            execute.run_in_pool(tasks, fn, on_rows, workers)
    table = store.merge()
    if experiment.spec.oracle != "none":
        table = add_oracle(table, experiment.spec.oracle, _scenario_of(experiment, plan),
                           store.results)
    grid = {k: d.grid for k, d in experiment.spec.vary.items() if d.grid is not None}
    result = summary(table, grid, experiment.spec.seed, experiment.spec.runs)
    write_json(target / "summary.json", result)
    (target / "report.md").write_text(report_markdown(result, experiment.base.name),
                                      encoding="utf-8")
    figures(table, experiment.keys, target, experiment.base.name, grid)
    return result


def _scenario_of(experiment, plan):
    """A run's scenario by its id, as its worker validated it."""
    from postcrash.scenario import validate

    runs = {run.run_id: run for run in plan}

    def scenario(run_id: str):
        _, _, data, _ = experiment.item(runs[run_id])
        return validate(data, str(experiment.base_path), base=experiment.base_path.parent)

    return scenario
