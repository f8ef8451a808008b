"""Run one scenario on its backend: the one way a scenario is run (``postcrash run``, the
paper reproduction and the batch runner all come here)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from postcrash.outputs import output_dir, write_json, write_table
from postcrash.path import ReferencePath
from postcrash.scenario import Scenario
from postcrash.takeover import EgoState, Takeover

TRAJECTORY_COLUMNS = ("t", "x", "y", "psi", "vx", "vy", "wz", "steer", "force",
                      "lateral_error", "heading_error")


@dataclass
class RunResult:
    scenario: Scenario
    metrics: dict[str, object]
    trajectory: dict[str, np.ndarray]


def model_takeover(scenario: Scenario) -> Takeover:
    """The model backend: the paper's set-up, on the path Y = 0 from x = y = ψ = 0."""
    c = scenario.collision
    return Takeover(
        vehicle=scenario.vehicle.params(), model=scenario.model.name, law=scenario.control.law(),
        start=EgoState(vx=c.vx0, vy=c.vy0, wz=c.wz0, x=0.0, y=0.0, psi=0.0),
        substep=scenario.substep, log_interval=scenario.log_interval,
        duration=scenario.duration, reference=ReferencePath.straight(),
        thresholds=scenario.metrics.thresholds(), min_speed=scenario.model.min_speed)


def run_scenario(scenario: Scenario) -> RunResult:
    takeover = model_takeover(scenario)
    takeover.advance(scenario.duration)
    trajectory = takeover.trajectory()
    return RunResult(scenario, takeover.metrics(),
                     {name: trajectory[name] for name in TRAJECTORY_COLUMNS})


def write_run(result: RunResult, folder: Path) -> None:
    """``metrics.json``, ``trajectory.parquet`` and ``scenario.json`` (as run, with the presets
    resolved to their numbers)."""
    write_json(folder / "metrics.json", result.metrics)
    write_table(folder / "trajectory.parquet", result.trajectory)
    sc = result.scenario
    write_json(folder / "scenario.json", {
        **sc.model_dump(mode="json"),
        "resolved": {"vehicle": sc.vehicle.params().to_dict(),
                     "control": sc.control.law().to_dict()},
    })


def run_to(scenario: Scenario, target: Path) -> RunResult:
    """Run and write the run folder at ``target``, all or nothing."""
    result = run_scenario(scenario)
    with output_dir(target) as folder:
        write_run(result, folder)
    return result
