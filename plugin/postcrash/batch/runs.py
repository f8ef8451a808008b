"""Executing runs of an experiment and turning them into result rows.

Model-backend runs go in chunks through the parallel batch kernel (no process a run); host
backends run one scenario at a time through ``run_scenario``, the one way a scenario is run.
Both are plain functions of picklable arguments, so a local process pool and Dask workers
call the very same code.
"""

from __future__ import annotations

import json
import math
import shutil
import tempfile
import time
import traceback
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from postcrash import costs, integrate
from postcrash.control import N_CONTROL, N_CSTATE, pack
from postcrash.control.layout import PLANNED_KINDS
from postcrash.errors import InputError
from postcrash.metrics import Thresholds, recovery_metrics, verdict
from postcrash.models import model_id
from postcrash.path import ReferencePath
from postcrash.runner import (
    model_impact_of,
    model_start,
    resolve_control,
    run_scenario,
    write_run,
)
from postcrash.scenario import Scenario, validate
from postcrash.takeover import (
    STATUS_DIVERGED,
    STATUS_LOW_SPEED,
    STATUS_OK,
    diverged_message,
    slide_bound,
    steps_in,
)
from postcrash.vehicle import N_PARAMS

STATUS_ERROR = "error"

# One item of work: (run index, run id, scenario data, the varied keys' values).
Item = tuple[int, str, dict, dict]


def _scenario(data: dict, source: str, base: str) -> Scenario:
    return validate(data, source, base=Path(base))


def error_row(item: Item, message: str, wall_s: float = 0.0) -> dict:
    index, run_id, _, values = item
    return {**values, "index": index, "run_id": run_id, "status": STATUS_ERROR,
            "error": message, "wall_s": wall_s}


IMPACT_COLUMNS = ("delta_v_mps", "pdof_deg", "impulse_ns", "energy_loss_j")


def _scalars(metrics: dict) -> dict:
    """The metrics that are one number, flag or word (lists and nested events stay in the run
    folder), and an impact's severity."""
    row = {k: v for k, v in metrics.items() if v is None or isinstance(v, int | float | str)}
    impact = metrics.get("impact") or {}
    row.update({k: impact.get(k) for k in IMPACT_COLUMNS})
    return row


def _collisions(result) -> dict:
    """A run's impact records, whole, for the batch's own checks and summaries."""
    if result.collisions is None:
        return {}
    return {"collisions_json": json.dumps(result.collisions, allow_nan=False)}


def run_host_item(item: Item, source: str, base: str, keep: str | None,
                  warm_cache: str | None = None) -> dict:
    """One host-backend run (SUMO, highway-env) in this process; never raises. A SUMO run
    starts from its traffic's saved state in ``sumo.warmup_cache``, or else ``warm_cache``."""
    index, run_id, data, values = item
    start = time.perf_counter()
    try:
        scenario = _scenario(data, f"{source} run {run_id}", base)
        cache = None
        if scenario.backend == "sumo" and warm_cache is not None:
            cache = Path(scenario.sumo.warmup_cache or warm_cache)
        with costs.measured() as clock:
            if keep is not None:
                folder = Path(keep) / run_id
                shutil.rmtree(folder, ignore_errors=True)
                folder.mkdir(parents=True)
                result = run_scenario(scenario, folder, f"{source} run {run_id}",
                                      warm_cache=cache, near_outputs=True)
                write_run(result, folder)
            else:
                with tempfile.TemporaryDirectory(prefix="postcrash-run-") as tmp:
                    result = run_scenario(scenario, Path(tmp), f"{source} run {run_id}",
                                          warm_cache=cache, plot=False, near_outputs=True,
                                          whole=False)
        row = {**values, "index": index, "run_id": run_id, **_scalars(result.metrics),
               **_collisions(result), **clock.columns(scenario.backend == "sumo"),
               "error": None}
    except Exception as e:  # a run that raises is a result, not the batch's end
        message = str(e) if isinstance(e, InputError) else traceback.format_exc(limit=3)
        return error_row(item, message.strip(), time.perf_counter() - start)
    row["wall_s"] = time.perf_counter() - start
    return row


def run_model_chunk(items: list[Item], source: str, base: str,
                    threads: int | None = None) -> list[dict]:
    """Model-backend runs through the batch kernel; never raises for a bad run (its row says
    why). ``threads`` caps numba's threads."""
    return finish_chunk(integrate_chunk(prepare_chunk(items, source, base), threads))


def planned(item: Item) -> bool:
    """Whether a run's controller is planned outside the kernels (``control.layout.
    PLANNED_KINDS``, the MPC): it runs alone, as a single run does, not in the batch
    kernel."""
    control = item[2].get("control")
    return isinstance(control, dict) and control.get("kind") in PLANNED_KINDS


@dataclass
class Group:
    """Runs that share their time grid and thresholds: one kernel call, vectorized metrics."""

    h: float
    thresholds: Thresholds
    runs: list[Item]
    arrays: tuple
    scenarios: list[Scenario]
    out: np.ndarray | None = None
    first_kinematic: np.ndarray | None = None
    diverged: np.ndarray | None = None


@dataclass
class Chunk:
    groups: list[Group]
    errors: list[dict]  # the rows made before the kernel: bad runs, and planned kinds' runs
    size: int
    start: float
    kernel_s: float = 0.0  # the kernel's calls, all the chunk's runs


def prepare_chunk(items: list[Item], source: str, base: str) -> Chunk:
    """Validate the runs' scenarios and lay out the kernel's arrays (Python, holds the GIL)."""
    start = time.perf_counter()
    errors: list[dict] = []
    by_key: dict[tuple, list[tuple[Item, Scenario]]] = {}
    for item in items:
        index, run_id, data, _ = item
        if planned(item):  # as a single run: its row is made here
            errors.append(run_host_item(item, source, base, None))
            continue
        try:
            scenario = _scenario(data, f"{source} run {run_id}", base)
            if scenario.backend != "model":
                raise InputError(f"{source} run {run_id}: backend = {scenario.backend!r}: "
                                 "expected 'model' in a model-backend batch")
        except InputError as e:
            errors.append(error_row(item, str(e)))
            continue
        key = (scenario.substep, scenario.duration, scenario.log_interval,
               scenario.metrics.thresholds())
        by_key.setdefault(key, []).append((item, scenario))
    groups = [_layout(group, *key) for key, group in by_key.items()]
    return Chunk(groups, errors, len(items), start)


def _layout(group, h: float, duration: float, log_interval: float, thresholds) -> Group:
    n = len(group)
    steps = steps_in(duration, h, "duration")
    per_log = steps_in(log_interval, h, "log_interval")
    states = np.empty((n, 6))
    params = np.empty((n, N_PARAMS))
    controls = np.empty((n, N_CONTROL))
    cstates = np.empty((n, N_CSTATE))
    models = np.empty(n, dtype=np.int64)
    min_speed = np.empty(n)
    path = ReferencePath.straight()
    for i, (_, scenario) in enumerate(group):
        start = model_start(scenario)  # as a single run of the scenario starts
        states[i] = start.as_array()
        vehicle = scenario.vehicle.params()
        params[i] = vehicle.as_array()
        spec = resolve_control(scenario, start)
        controls[i], cstates[i] = pack(spec, vehicle=vehicle, model=scenario.model.name,
                                       vx0=start.vx, substep=h, path=path,
                                       tyres=scenario.model.tyres)
        models[i] = model_id(scenario.model.name, scenario.model.tyres)
        min_speed[i] = scenario.model.min_speed
    return Group(h, thresholds, [item for item, _ in group],
                 (states, steps, h, models, params, controls, cstates, path.table(), min_speed,
                  per_log), [scenario for _, scenario in group])


def integrate_chunk(chunk: Chunk, threads: int | None = None) -> Chunk:
    """The kernel on every group (without the GIL)."""
    if threads is not None:
        import numba

        numba.set_num_threads(min(threads, numba.config.NUMBA_NUM_THREADS))
    start = time.perf_counter()
    for g in chunk.groups:
        states, steps, h, models, params, controls, cstates, path, min_speed, per_log = g.arrays
        g.out = np.empty((len(states), steps // per_log + 1, integrate.N_LOG))
        g.first_kinematic = np.empty(len(states), dtype=np.int64)
        g.diverged = np.empty(len(states), dtype=np.int64)
        integrate.integrate_batch(states, steps, h, models, params, controls, cstates, path,
                                  min_speed, per_log, g.out, g.first_kinematic, g.diverged)
    chunk.kernel_s = time.perf_counter() - start
    return chunk


def _diverged(g: Group) -> dict[int, str]:
    """The runs of a group that diverged, with their messages. Their logs end at the
    divergence: the rows after it hold the last sound state (as a Takeover's vehicle stays
    where it was), not sliding, so the measures see the run up to its end."""
    messages = {}
    states, _, h, _, params, _, _, _, min_speed, per_log = g.arrays
    for r in np.flatnonzero(g.diverged >= 0).tolist():
        k = int(g.diverged[r])
        last = k // per_log  # the last row logged
        g.out[r, last + 1:, 1:] = g.out[r, last, 1:]
        g.out[r, last + 1:, integrate.SLIDING] = 0.0
        scenario = g.scenarios[r]
        messages[r] = diverged_message(k * h, h, float(g.out[r, last, integrate.VX]),
                                       scenario.vehicle.params(),
                                       model_id(scenario.model.name, scenario.model.tyres),
                                       float(min_speed[r]))
    return messages


def finish_chunk(chunk: Chunk) -> list[dict]:
    """Metrics and rows from the kernel's logs, as a single run measures itself."""
    rows = list(chunk.errors)
    for g in chunk.groups:
        messages = _diverged(g)
        col = {name: g.out[:, :, i] for i, name in enumerate(integrate.LOG_NAMES)}
        e_y, e_psi = ReferencePath.straight().errors(col["x"], col["y"], col["psi"])
        metrics = recovery_metrics(col["t"], col["vx"], col["vy"], col["wz"], col["steer"],
                                   col["force"], e_y, e_psi, g.thresholds, None,
                                   col["lateral_accel"], col["tyre_use"], col["sliding"])
        # No recovery is NaN in the arrays and null in the rows.
        ttr = metrics["time_to_recovery_s"]
        columns = {key: values.tolist() for key, values in metrics.items()}
        columns["time_to_recovery_s"] = [None if math.isnan(v) else v for v in ttr.tolist()]
        # Recovered, not, or unknown (a window too short to show the hold), as a single run
        # of the same scenario says it (Takeover.metrics).
        verdicts = [verdict(ok, held, scenario.duration, g.thresholds, (ey, epsi, wz))
                    for ok, held, scenario, ey, epsi, wz in zip(
                        columns["recovered"], columns["held_s"], g.scenarios,
                        e_y[:, -1].tolist(), e_psi[:, -1].tolist(), col["wz"][:, -1].tolist(),
                        strict=True)]
        columns["recovered"] = [v for v, _ in verdicts]
        columns["recovered_reason"] = [why for _, why in verdicts]
        low = g.first_kinematic >= 0
        columns["status"] = np.where(low, STATUS_LOW_SPEED, STATUS_OK).tolist()
        columns["message"] = [None] * len(g.runs)
        columns["lateral_slide_bound_m"] = [
            slide_bound(model_start(scenario).vy, scenario.vehicle.params())
            for scenario in g.scenarios]
        for r, message in messages.items():
            columns["status"][r], columns["message"][r] = STATUS_DIVERGED, message
            columns["recovered"][r], columns["time_to_recovery_s"][r] = False, None
            columns["recovered_reason"][r] = "diverged"
        impacts = [model_impact_of(scenario) for scenario in g.scenarios]
        for key in IMPACT_COLUMNS:
            columns[key] = [None if i is None else i.record()[key] for i in impacts]
        columns["kinematic_from_s"] = [float(k * g.h) if k >= 0 else None
                                       for k in g.first_kinematic.tolist()]
        columns["index"] = [index for index, _, _, _ in g.runs]
        columns["run_id"] = [run_id for _, run_id, _, _ in g.runs]
        columns["error"] = [None] * len(g.runs)
        keys = list(columns)
        rows.extend({**item[3], **dict(zip(keys, values, strict=True))}
                    for item, values in zip(g.runs, zip(*columns.values(), strict=True),
                                            strict=True))
        g.out = None  # the logs are large; the rows are all that is kept
    wall = (time.perf_counter() - chunk.start) / max(chunk.size, 1)
    kernel = chunk.kernel_s / max(chunk.size, 1)  # a run's share of the chunk's calls
    for row in rows:
        row["wall_s"] = row.get("wall_s") or wall
        if row["status"] != STATUS_ERROR and row.get("kernel_s") is None:
            row["kernel_s"] = kernel
    return rows
