"""Run one scenario on its backend: the one way a scenario is run (``postcrash run``, the
paper reproduction and the batch runner all come here)."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from postcrash.control import ControlSpec
from postcrash.impact import Body, Impact
from postcrash.outputs import output_dir, write_json, write_records, write_table
from postcrash.path import ReferencePath
from postcrash.scenario import CollisionSection, Scenario, model_impact
from postcrash.takeover import EgoState, Takeover, resolve

STATUS_NO_IMPACT = "no_impact"


@dataclass
class RunResult:
    scenario: Scenario
    metrics: dict[str, object]
    trajectory: dict[str, np.ndarray] | None
    # Host backends with several impacts: each struck vehicle's trajectory (its metrics are in
    # metrics["events"]).
    trajectories: dict[str, dict[str, np.ndarray]] = field(default_factory=dict)
    # The controller as run ("tuned" resolved to the law it found), when there is one run.
    control: ControlSpec | None = None
    # Every impact, the first included (DESIGN §3.9): the rows of collisions.parquet; None
    # where contacts are not resolved.
    collisions: list[dict[str, object]] | None = None


def _event(scenario: Scenario) -> CollisionSection:
    return scenario.collision if not isinstance(scenario.collision, list) else \
        scenario.collision[0]


def model_impact_of(scenario: Scenario) -> Impact | None:
    """The model backend's impact from a striker, if the scenario has one (and it is on)."""
    c = _event(scenario)
    return model_impact(scenario, c) if c.enabled and c.striker is not None else None


def model_start(scenario: Scenario) -> EgoState:
    """The model backend's start: the paper's set-up, x = y = ψ = 0 on the path Y = 0, from
    collision.vx0, vy0, wz0, or from the velocities a striker leaves (DESIGN §3.7). Without
    the impact (``collision.enabled = false``) the car starts straight, vy = wz = 0."""
    c = _event(scenario)
    struck = model_impact_of(scenario)
    if struck is not None:
        return EgoState(vx=struck.ego.vx, vy=struck.ego.vy, wz=struck.ego.wz, x=0.0, y=0.0,
                        psi=0.0)
    vy0, wz0 = (c.vy0, c.wz0) if c.enabled else (0.0, 0.0)
    return EgoState(vx=c.vx0, vy=vy0, wz=wz0, x=0.0, y=0.0, psi=0.0)


def resolve_control(scenario: Scenario, start: EgoState) -> ControlSpec:
    """The scenario's controller for a model-backend run from ``start`` ("tuned" tuned), as
    the run's Takeover resolves it."""
    return resolve(scenario.control.spec(), vehicle=scenario.vehicle.params(),
                   model=scenario.model.name, start=start, reference=ReferencePath.straight(),
                   duration=scenario.duration, thresholds=scenario.metrics.thresholds(),
                   min_speed=scenario.model.min_speed, tyres=scenario.model.tyres)[0]


def model_takeover(scenario: Scenario) -> Takeover:
    """The model backend's run, on the path Y = 0."""
    return Takeover(
        vehicle=scenario.vehicle.params(), model=scenario.model.name,
        control=scenario.control.spec(),
        start=model_start(scenario),
        substep=scenario.substep, log_interval=scenario.log_interval,
        duration=scenario.duration, reference=ReferencePath.straight(),
        thresholds=scenario.metrics.thresholds(), min_speed=scenario.model.min_speed,
        tyres=scenario.model.tyres)


def run_scenario(scenario: Scenario, folder: Path | None = None,
                 source: str = "scenario", progress=None,
                 warm_cache: Path | None = None, plot: bool = True,
                 near_outputs: bool = False, whole: bool = True) -> RunResult:
    """Run a scenario. Host backends write their own outputs into ``folder`` as they run;
    ``source`` names the scenario file in error messages; ``progress(t, duration, left_s)``
    hears from a long model run; a SUMO run with ``warm_cache`` starts from the saved state of
    its traffic at the impact, made once in that folder (sumo/warmup.py); ``plot`` false: no
    ``run.png`` (a batch run whose folder is not kept); ``near_outputs``: SUMO's FCD only
    within ``sumo.outputs_radius_m`` of the vehicles postcrash drives, from the impact on (a
    batch run); ``whole`` false: SUMO stops where nothing of the results can change, not at
    its end (a batch run whose folder is not kept: sumo.run.settled)."""
    if scenario.backend == "sumo":
        return _run_sumo(scenario, folder, source, warm_cache, plot, near_outputs, whole)
    if scenario.backend == "highway":
        return _run_highway(scenario, source)
    takeover = model_takeover(scenario)
    _advance(takeover, scenario, progress)
    metrics = takeover.metrics()
    struck = model_impact_of(scenario)
    collisions = None
    if struck is not None:
        metrics["impact"] = struck.record()
        collisions = [_model_collision(scenario, struck)]
    return RunResult(scenario, metrics, takeover.columns(), control=takeover.control,
                     collisions=collisions)


def _model_collision(scenario: Scenario, struck: Impact) -> dict[str, object]:
    """The model backend's one impact as collisions.parquet records every impact (DESIGN
    §3.9): the ego at the origin heading along x, the striker virtual."""
    from postcrash.scene import Scene, primary_record

    event = _event(scenario)
    params = scenario.vehicle.params()
    before = Body(params.m, params.iz, 0.0, 0.0, event.vx0, 0.0, 0.0)
    scene = Scene()
    scene.impact(primary_record(struck, event.striker, 0.0, 0.0, 0.0, before, "ego", "striker",
                                *scenario.vehicle.dimensions()), 0.0, kind="primary")
    return scene.records[0]


# A model run of more sub-steps than this reports its progress (some seconds of RK4).
PROGRESS_SUBSTEPS = 5e7
_PROGRESS_CHUNKS = 20


def _advance(takeover: Takeover, scenario: Scenario, progress) -> None:
    """The whole recovery; a long one in chunks, calling ``progress(t, duration, left_s)``
    after each with an estimate of the wall time left."""
    steps = scenario.duration / scenario.substep
    if progress is None or steps <= PROGRESS_SUBSTEPS:
        takeover.advance(scenario.duration)
        return
    logs = round(scenario.duration / scenario.log_interval)
    chunk = max(1, logs // _PROGRESS_CHUNKS) * scenario.log_interval
    start = time.perf_counter()
    while not takeover.finished:
        takeover.advance(min(chunk, scenario.duration - takeover.t))
        done = takeover.t / scenario.duration
        elapsed = time.perf_counter() - start
        progress(takeover.t, scenario.duration, elapsed * (1.0 - done) / max(done, 1e-12))


def _run_sumo(scenario: Scenario, folder: Path, source: str,
              warm_cache: Path | None = None, plot: bool = True,
              near_outputs: bool = False, whole: bool = True) -> RunResult:
    from postcrash.sumo.run import run_sumo

    recoveries = run_sumo(scenario, folder, source, warm_cache, near_outputs, whole)
    if not recoveries:
        return RunResult(scenario, {"status": STATUS_NO_IMPACT, "events": []}, None)
    events = [r.metrics() for r in recoveries]
    trajectories = {r.vehicle: r.trajectory() for r in recoveries}
    trajectories.update({r.striker.vid: r.striker_trajectory() for r in recoveries
                         if r.striker is not None})
    metrics = dict(events[0])
    if len(events) > 1:
        metrics["events"] = events
    for r in recoveries:
        trajectories.update({run.vid: run.trajectory() for run in r.struck.values()})
    collisions = [c for r in recoveries for c in r.collisions()] \
        if scenario.contacts.enabled else None
    result = RunResult(scenario, metrics, trajectories[recoveries[0].vehicle], trajectories,
                       collisions=collisions)
    if not plot:
        return result
    from postcrash.plots import plot_sumo_run

    plot_sumo_run(folder / "fcd.parquet", [r.run for r in recoveries], folder / "run.png",
                  scenario.name, collisions=collisions)
    return result


def _run_highway(scenario: Scenario, source: str) -> RunResult:
    from postcrash.highway.run import highway_section, make_env, run_episode

    env = make_env(scenario, source=source)
    try:
        info = run_episode(env, highway_section(scenario).seed)
        takeover, striker = env.takeover, env.striker
        struck = dict(getattr(env, "struck", {}))
        collisions = env.collisions() if takeover is not None else None
    finally:
        env.close()
    if takeover is None:
        return RunResult(scenario, {"status": STATUS_NO_IMPACT}, None)
    ego = takeover.columns()
    # A striker vehicle's trajectory beside the ego's (trajectory_striker.parquet), and each
    # vehicle's struck (trajectory_vehicle_<n>.parquet).
    trajectories = {"ego": ego, "striker": striker.takeover.columns()} if striker else {}
    if struck:
        trajectories = {"ego": ego, **trajectories}
        trajectories.update({name: s.takeover.columns() for name, s in struck.items()})
    return RunResult(scenario, info["recovery"], ego, trajectories, collisions=collisions)


def write_run(result: RunResult, folder: Path) -> None:
    """``metrics.json``, ``trajectory.parquet`` and ``scenario.json`` (as run, with the presets
    resolved to their numbers); with several impacts, ``trajectory_<vehicle>.parquet`` too."""
    write_json(folder / "metrics.json", result.metrics)
    if result.trajectory is not None:
        write_table(folder / "trajectory.parquet", result.trajectory)
    for vid, trajectory in list(result.trajectories.items())[1:]:
        write_table(folder / f"trajectory_{vid}.parquet", trajectory)
    if result.collisions is not None:
        write_records(folder / "collisions.parquet", result.collisions)
    sc = result.scenario
    write_json(folder / "scenario.json", {
        **sc.model_dump(mode="json"),
        "resolved": {"vehicle": sc.vehicle.params().to_dict(),
                     "control": (result.control or sc.control.spec()).to_dict()},
    })


def run_to(scenario: Scenario, target: Path, source: str = "scenario",
           progress=None, overwrite: bool = False) -> RunResult:
    """Run and write the run folder at ``target``, all or nothing (``outputs.claim`` says
    what it may replace)."""
    with output_dir(target, "run", overwrite) as folder:
        result = run_scenario(scenario, folder, source, progress)
        write_run(result, folder)
    return result
