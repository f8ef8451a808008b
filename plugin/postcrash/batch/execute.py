"""Where the runs execute: this process and a local process pool, or a Dask cluster.

A local SUMO batch whose runs fork from warm processes (batch/warm.py) needs no process of
its own for them: threads of this one hand each run to its key's warm process and wait for
its row, and only the runs that cannot be forked go to a process pool.

Every finished task hands its rows to ``on_rows`` at once, so they are stored as they finish.
A worker process that dies takes only its runs in flight: a local pool is rebuilt and those
runs go again (at most ``MAX_ATTEMPTS`` times each); Dask reschedules them itself.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, ThreadPoolExecutor, wait
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from functools import partial

from postcrash.batch import warm
from postcrash.batch.runs import (
    Chunk,
    Item,
    error_row,
    finish_chunk,
    integrate_chunk,
    prepare_chunk,
    run_model_chunk,
)

MAX_ATTEMPTS = 3


@dataclass(frozen=True)
class Task:
    items: list[Item]


def tasks_for(items: list[Item], size: int) -> list[Task]:
    """Tasks of ``size`` runs: chunks for the batch kernel, one run for a host backend."""
    return [Task(items[i:i + size]) for i in range(0, len(items), size)]


def work(model: bool, source: str, base: str, keep: str | None, threads: int | None,
         warm_cache: str | None = None, warm_dir: str | None = None
         ) -> Callable[[Task], list[dict]]:
    """What a worker does with a task. ``warm_cache``: a folder of SUMO's saved states
    (``sumo.warmup = "state"``); ``warm_dir``: the batch's folder of warm processes
    (``"fork"``, batch/warm.py)."""
    if model:
        return partial(_model_task, source=source, base=base, threads=threads)
    return partial(_host_task, source=source, base=base, keep=keep, warm_cache=warm_cache,
                   warm_dir=warm_dir)


def _model_task(task: Task, source: str, base: str, threads: int | None) -> list[dict]:
    return run_model_chunk(task.items, source, base, threads)


def _host_task(task: Task, source: str, base: str, keep: str | None,
               warm_cache: str | None = None, warm_dir: str | None = None) -> list[dict]:
    return [warm.run_item(item, source, base, keep, warm_cache, warm_dir)
            for item in task.items]


def run_model_pipelined(chunks: list[list], make_item, source: str, base: str, threads: int,
                        on_rows) -> None:
    """Model-backend chunks in this process: the next chunk is drawn, validated and integrated
    (the kernel without the GIL, on ``threads`` numba threads) while this thread measures and
    stores the last one. ``make_item`` turns a chunk's runs into work items."""
    def prepare_and_integrate(runs: list) -> Chunk:
        items = [make_item(run) for run in runs]
        return integrate_chunk(prepare_chunk(items, source, base), threads)

    if not chunks:  # a finished batch resumed: nothing to run
        return
    with ThreadPoolExecutor(max_workers=1) as ahead:
        future = ahead.submit(prepare_and_integrate, chunks[0])
        for following in [*chunks[1:], None]:
            chunk = future.result()
            future = ahead.submit(prepare_and_integrate, following) if following else None
            on_rows(finish_chunk(chunk))


def run_in_pool(tasks: list[Task], fn, on_rows, workers: int) -> None:
    """A pool of ``workers`` processes, each running one task at a time and reused. No more
    tasks are given to the pool than it runs at once, so a worker that dies breaks only the
    tasks it and the others were running: those go again, the rest were never started."""
    attempts = {id(t): 0 for t in tasks}
    pending = list(reversed(tasks))  # popped from the end: in order
    context = multiprocessing.get_context("spawn")
    while pending:
        pool = ProcessPoolExecutor(max_workers=workers, mp_context=context)
        futures = {}
        broken = []
        try:
            while pending or futures:
                while pending and len(futures) < workers and not broken:
                    task = pending.pop()
                    attempts[id(task)] += 1
                    futures[pool.submit(fn, task)] = task
                if not futures:
                    break
                done, _ = wait(futures, return_when=FIRST_COMPLETED)
                for future in done:
                    task = futures.pop(future)
                    try:
                        on_rows(future.result())
                    except BrokenProcessPool:
                        broken.append(task)
            pool.shutdown()
        except BaseException:
            _stop(pool)
            raise
        # A dead worker breaks the pool and every task in it: run them again, up to a limit.
        for task in broken:
            if attempts[id(task)] >= MAX_ATTEMPTS:
                on_rows([error_row(item, f"a worker process died running it {MAX_ATTEMPTS} "
                                         "times") for item in task.items])
            else:
                pending.append(task)


def run_relayed(tasks: list[Task], fn, on_rows, workers: int, source: str, base: str,
                keep: str | None, warm_dir: str) -> None:
    """SUMO runs on this machine: threads hand them to their keys' warm processes
    (``warm.run_forked``), ``warm.in_flight(workers)`` at once; the runs that cannot be
    forked (another warm-up, or no warm process) then go to a pool of ``workers`` processes
    running ``fn``."""
    flight = warm.in_flight(workers)
    cold: list[Task] = []
    pending = list(reversed(tasks))

    def forked(task: Task) -> list[dict] | None:
        rows = []
        for item in task.items:
            row = warm.run_forked(item, source, base, keep, warm_dir)
            if row is None:
                return None
            rows.append(row)
        return rows

    with ThreadPoolExecutor(max_workers=flight, thread_name_prefix="postcrash-relay") as relay:
        try:
            futures = {}
            while pending or futures:
                while pending and len(futures) < flight:
                    task = pending.pop()
                    futures[relay.submit(forked, task)] = task
                done, _ = wait(futures, return_when=FIRST_COMPLETED)
                for future in done:
                    task = futures.pop(future)
                    rows = future.result()
                    if rows is None:
                        cold.append(task)
                    else:
                        on_rows(rows)
        finally:
            pending.clear()
    warm.close_connections()
    if cold:
        run_in_pool(cold, fn, on_rows, workers)


def _stop(pool: ProcessPoolExecutor) -> None:
    """Stop a pool now, its workers mid-run included (on Ctrl-C): the standard shutdown would
    wait for the runs in flight."""
    processes = list((getattr(pool, "_processes", None) or {}).values())
    pool.shutdown(wait=False, cancel_futures=True)
    for process in processes:
        process.terminate()


def run_on_dask(tasks: list[Task], fn, on_rows, address: str, workers: int) -> None:
    """``address`` "local" starts a LocalCluster of ``workers`` single-threaded processes;
    otherwise the scheduler at that address (tcp://HOST:PORT)."""
    from dask.distributed import Client, LocalCluster, as_completed

    cluster = None
    if address == "local":
        cluster = LocalCluster(n_workers=workers, threads_per_worker=1, processes=True,
                               dashboard_address=None)
        client = Client(cluster)
    else:
        client = Client(address)
    try:
        futures = [client.submit(fn, task, pure=False, retries=MAX_ATTEMPTS - 1)
                   for task in tasks]
        owner = {f.key: t for f, t in zip(futures, tasks, strict=True)}
        for future in as_completed(futures):
            try:
                on_rows(future.result())
            except Exception as e:  # the task failed on every attempt (KilledWorker, ...)
                task = owner[future.key]
                on_rows([error_row(item, f"{type(e).__name__}: {e}") for item in task.items])
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
